//! The recursive algorithms on the compiled chain: Newton–Euler (RNEA), composite rigid bodies
//! (CRBA), and energies. Inputs are checked by the callers in `dynamics.rs`.
//!
//! RNEA works in link frames: a forward recursion carries the angular velocity ω, angular
//! acceleration ω̇ and the linear acceleration `a` of each link origin (gravity enters as a base
//! acceleration −g); on the way back each link adds its body wrench and its child's, and the
//! joint torque is the wrench's projection on the joint's motion. The scissor of a P unit moves
//! its distal frame by `ρ θ̇ ẑ` (ρ = −l sin(θ/2)) and each rod by its own θ-dependent motion; the
//! rods' wrenches go to the scissor's parent link and their projections to τ_θ. The recursion
//! keeps every intermediate on the call stack, so no buffer is filled or cleared.

use crate::model::{Axis, Chain, Inertia, Joint, Link, Scissor, M3, V3};
use pbt_kinematics::Pose;

/// Most coordinates of an arm.
pub(crate) const MAX_DOF: usize = pbt_kinematics::MAX_DOF;

/// Motion of a link frame, in its own axes: ω, ω̇, and the acceleration of its origin.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Mot {
    pub w: V3,
    pub dw: V3,
    pub a: V3,
}

impl Axis {
    /// `Rᵀ x` for the joint rotation R about the axis by the angle with cosine c, sine s.
    #[inline(always)]
    fn rot_t(self, c: f64, s: f64, x: &V3) -> V3 {
        match self {
            Axis::Z => V3::new(c * x.x + s * x.y, c * x.y - s * x.x, x.z),
            Axis::Y => V3::new(c * x.x - s * x.z, x.y, s * x.x + c * x.z),
        }
    }

    /// `R x`.
    #[inline(always)]
    fn rot(self, c: f64, s: f64, x: &V3) -> V3 {
        match self {
            Axis::Z => V3::new(c * x.x - s * x.y, s * x.x + c * x.y, x.z),
            Axis::Y => V3::new(c * x.x + s * x.z, x.y, c * x.z - s * x.x),
        }
    }

    /// `x × e·v` for the axis e.
    #[inline(always)]
    fn cross_axis(self, x: &V3, v: f64) -> V3 {
        match self {
            Axis::Z => V3::new(x.y * v, -x.x * v, 0.0),
            Axis::Y => V3::new(-x.z * v, 0.0, x.x * v),
        }
    }

    #[inline(always)]
    fn add(self, x: &mut V3, v: f64) {
        match self {
            Axis::Z => x.z += v,
            Axis::Y => x.y += v,
        }
    }

    #[inline(always)]
    fn pick(self, x: &V3) -> f64 {
        match self {
            Axis::Z => x.z,
            Axis::Y => x.y,
        }
    }
}

#[inline(always)]
fn rot_t(r: &Option<M3>, x: &V3) -> V3 {
    match r {
        Some(r) => r.tr_mul(x),
        None => *x,
    }
}

#[inline(always)]
fn rot(r: &Option<M3>, x: &V3) -> V3 {
    match r {
        Some(r) => r * x,
        None => *x,
    }
}

/// `p × x` for p = (0, 0, z).
#[inline(always)]
fn zcross(z: f64, x: &V3) -> V3 {
    V3::new(-z * x.y, z * x.x, 0.0)
}

/// Acceleration of a point fixed at `p` in a frame moving with `m`.
#[inline(always)]
fn point_accel(m: &Mot, p: &V3) -> V3 {
    m.a + m.dw.cross(p) + m.w.cross(&m.w.cross(p))
}

/// The body wrench (force, moment about the link origin) of a rigid body moving with `m`.
#[inline(always)]
fn body_wrench(b: &Inertia, m: &Mot) -> (V3, V3) {
    let wh = m.w.cross(&b.h);
    let f = m.a * b.m + m.dw.cross(&b.h) + m.w.cross(&wh);
    let iw = b.i * m.w;
    let n = b.i * m.dw + m.w.cross(&iw) + b.h.cross(&m.a);
    (f, n)
}

impl Chain {
    /// τ for (q, q̇, q̈) with the base moving as `base` (gravity already folded into `base.a`).
    pub(crate) fn rnea(&self, q: &[f64], qd: &[f64], qdd: &[f64], base: &Mot, tau: &mut [f64]) {
        if !self.links.is_empty() {
            self.rnea_link(0, base, q, qd, qdd, tau);
        }
    }

    fn rnea_link(
        &self,
        k: usize,
        par: &Mot,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        tau: &mut [f64],
    ) -> (V3, V3) {
        let link = &self.links[k];
        let qi = link.qi;
        match &link.joint {
            Joint::Revolute(axis) => {
                let axis = *axis;
                let (s, c) = q[qi].sin_cos();
                let (v, dv) = (qd[qi], qdd[qi]);
                let p = &link.fixed_p;
                let at = point_accel(par, p);
                let wr = axis.rot_t(c, s, &rot_t(&link.fixed_r, &par.w));
                let mut w = wr;
                axis.add(&mut w, v);
                let mut dw =
                    axis.rot_t(c, s, &rot_t(&link.fixed_r, &par.dw)) + axis.cross_axis(&wr, v);
                axis.add(&mut dw, dv);
                let me = Mot {
                    w,
                    dw,
                    a: axis.rot_t(c, s, &rot_t(&link.fixed_r, &at)),
                };
                let (mut f, mut n) = body_wrench(&link.body, &me);
                if k + 1 < self.links.len() {
                    let (fc, nc) = self.rnea_link(k + 1, &me, q, qd, qdd, tau);
                    f += fc;
                    n += nc;
                }
                tau[qi] = axis.pick(&n);
                let fp = rot(&link.fixed_r, &axis.rot(c, s, &f));
                let np = rot(&link.fixed_r, &axis.rot(c, s, &n)) + p.cross(&fp);
                (fp, np)
            }
            Joint::Scissor(sc) => self.rnea_scissor(k, link, sc, par, q, qd, qdd, tau),
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn rnea_scissor(
        &self,
        k: usize,
        link: &Link,
        sc: &Scissor,
        par: &Mot,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        tau: &mut [f64],
    ) -> (V3, V3) {
        let qi = link.qi;
        let (s, c) = (0.5 * q[qi]).sin_cos();
        let (v, dv) = (qd[qi], qdd[qi]);
        let l = sc.l;
        let rho = -l * s;
        let drho = -0.5 * l * c;
        let zj = sc.t;
        let zc = sc.t + 2.0 * l * c;
        let aj = point_accel(par, &V3::new(0.0, 0.0, zj));
        // Distal frame: same axes, origin sliding along z at ρ θ̇.
        let mut ac = point_accel(par, &V3::new(0.0, 0.0, zc))
            + par.w.cross(&V3::new(0.0, 0.0, 2.0 * rho * v));
        ac.z += rho * dv + drho * v * v;
        let me = Mot {
            w: par.w,
            dw: par.dw,
            a: ac,
        };
        // (A body of zero mass may still have a first moment or an inertia: a regressor's.)
        let (mut f, mut n) = if link.body != Inertia::zero() {
            body_wrench(&link.body, &me)
        } else {
            (V3::zeros(), V3::zeros())
        };
        if k + 1 < self.links.len() {
            let (fc, nc) = self.rnea_link(k + 1, &me, q, qd, qdd, tau);
            f += fc;
            n += nc;
        }
        let mut t = rho * f.z;
        // The rods, in the motor_top frame J (axes of the parent).
        let (mut fj, mut nj) = (V3::zeros(), V3::zeros());
        let wcross_dw = par.w.cross(&V3::y());
        for rod in &sc.rods {
            let st = rod.state(l, s, c);
            let half = 0.5 * rod.sigma;
            let mut wb = par.w;
            wb.y += half * v;
            let mut dwb = par.dw + wcross_dw * (half * v);
            dwb.y += half * dv;
            let acom = point_accel(&Mot { a: aj, ..*par }, &st.c)
                + par.w.cross(&st.dc) * (2.0 * v)
                + st.dc * dv
                + st.ddc * (v * v);
            let fr = acom * rod.m;
            let iw = rod.ic_mul(&st.d, &wb);
            let nc = rod.ic_mul(&st.d, &dwb) + wb.cross(&iw);
            t += st.dc.dot(&fr) + half * nc.y;
            fj += fr;
            nj += nc + st.c.cross(&fr);
        }
        tau[qi] = t;
        let fp = f + fj;
        let np = n + zcross(zc, &f) + nj + zcross(zj, &fj);
        (fp, np)
    }

    /// The joint-space mass matrix, row-major with stride `n` (both triangles written).
    pub(crate) fn crba(&self, q: &[f64], out: &mut [f64]) {
        let n = self.dof;
        // Force columns F_j = I_j S_j of the joints below, moved up link by link.
        let mut len = 0;
        if self.links.is_empty() {
            return;
        }
        let zero = (0usize, V3::zeros(), V3::zeros());
        if n <= 8 {
            self.crba_link(0, q, n, out, &mut [zero; 8], &mut len);
        } else {
            self.crba_link(0, q, n, out, &mut [zero; MAX_DOF], &mut len);
        }
    }

    /// Returns the composite inertia of links k.. in the parent frame of link k.
    fn crba_link(
        &self,
        k: usize,
        q: &[f64],
        n: usize,
        out: &mut [f64],
        forces: &mut [(usize, V3, V3)],
        len: &mut usize,
    ) -> Inertia {
        let link = &self.links[k];
        let qi = link.qi;
        let mut ic = link.body;
        if k + 1 < self.links.len() {
            ic.add(&self.crba_link(k + 1, q, n, out, forces, len));
        }
        match &link.joint {
            Joint::Revolute(axis) => {
                let axis = *axis;
                let (s, c) = q[qi].sin_cos();
                for &(j, _, ref nj) in forces[..*len].iter() {
                    let m = axis.pick(nj);
                    out[qi * n + j] = m;
                    out[j * n + qi] = m;
                }
                // F = (e × h, I e).
                let (fe, ne) = match axis {
                    Axis::Z => (V3::new(-ic.h.y, ic.h.x, 0.0), ic.i.column(2).into_owned()),
                    Axis::Y => (V3::new(ic.h.z, 0.0, -ic.h.x), ic.i.column(1).into_owned()),
                };
                out[qi * n + qi] = axis.pick(&ne);
                forces[*len] = (qi, fe, ne);
                *len += 1;
                let p = &link.fixed_p;
                for (_, f, m) in forces[..*len].iter_mut() {
                    let fp = rot(&link.fixed_r, &axis.rot(c, s, f));
                    *m = rot(&link.fixed_r, &axis.rot(c, s, m)) + p.cross(&fp);
                    *f = fp;
                }
                // Composite in the parent frame: R = fixed_r · R_joint.
                match &link.fixed_r {
                    Some(fr) => ic.moved_to_parent(Some(&(fr * joint_matrix(axis, c, s))), p),
                    None => shift(&rotate_inertia(&ic, axis, c, s), p),
                }
            }
            Joint::Scissor(sc) => {
                let (s, c) = (0.5 * q[qi]).sin_cos();
                let l = sc.l;
                let rho = -l * s;
                let (zj, zc) = (sc.t, sc.t + 2.0 * l * c);
                for &(j, ref fj, _) in forces[..*len].iter() {
                    let m = rho * fj.z;
                    out[qi * n + j] = m;
                    out[j * n + qi] = m;
                }
                for (_, f, m) in forces[..*len].iter_mut() {
                    *m += zcross(zc, f);
                }
                // F_θ = I_d S_d + Σ I_r S_r in the parent frame; M_θθ = Σ s_bᵀ I_b s_b.
                let fd = V3::new(0.0, 0.0, ic.m * rho);
                let mut f = fd;
                let mut m = ic.h.cross(&V3::new(0.0, 0.0, rho)) + zcross(zc, &fd);
                let mut mtt = rho * rho * ic.m;
                let mut rigid = Inertia::zero();
                for rod in &sc.rods {
                    let st = rod.state(l, s, c);
                    let half = 0.5 * rod.sigma;
                    let fr = st.dc * rod.m;
                    let nr = rod.ic_mul(&st.d, &V3::new(0.0, half, 0.0)) + st.c.cross(&fr);
                    f += fr;
                    m += nr + zcross(zj, &fr);
                    mtt += rod.m * st.dc.norm_squared() + half * half * rod.perp;
                    rigid.add(&Inertia::from_body(&pbt_model::mass::Body {
                        mass: rod.m,
                        com: st.c,
                        inertia: rod.ic_matrix(&st.d),
                    }));
                }
                out[qi * n + qi] = mtt;
                forces[*len] = (qi, f, m);
                *len += 1;
                let mut total = shift(&ic, &V3::new(0.0, 0.0, zc));
                total.add(&shift(&rigid, &V3::new(0.0, 0.0, zj)));
                total
            }
        }
    }

    /// Kinetic and potential energy (potential `−Σ m gᵀ c`, zero at the world origin).
    pub(crate) fn energy(&self, q: &[f64], qd: &[f64], g: &V3) -> (f64, f64) {
        let mut pose = Pose::identity();
        let (mut w, mut v) = (V3::zeros(), V3::zeros());
        let (mut kin, mut pot) = (0.0, 0.0);
        let body_energy = |b: &Inertia, pose: &Pose, w: &V3, v: &V3| -> (f64, f64) {
            let t = 0.5 * b.m * v.norm_squared() + v.dot(&w.cross(&b.h)) + 0.5 * w.dot(&(b.i * w));
            let u = -g.dot(&(pose.p * b.m + pose.r * b.h));
            (t, u)
        };
        for link in &self.links {
            let qi = link.qi;
            match &link.joint {
                Joint::Revolute(axis) => {
                    let p = link.fixed_p;
                    let vp = v + w.cross(&p);
                    pose.p += pose.r * p;
                    if let Some(fr) = &link.fixed_r {
                        pose.r *= fr;
                    }
                    let (s, c) = q[qi].sin_cos();
                    match axis {
                        Axis::Z => pose.rz(q[qi]),
                        Axis::Y => pose.ry(q[qi]),
                    }
                    w = axis.rot_t(c, s, &rot_t(&link.fixed_r, &w));
                    axis.add(&mut w, qd[qi]);
                    v = axis.rot_t(c, s, &rot_t(&link.fixed_r, &vp));
                }
                Joint::Scissor(sc) => {
                    let (s, c) = (0.5 * q[qi]).sin_cos();
                    let th_d = qd[qi];
                    let pj = V3::new(0.0, 0.0, sc.t);
                    let vj = v + w.cross(&pj);
                    for rod in &sc.rods {
                        let st = rod.state(sc.l, s, c);
                        let vc = vj + w.cross(&st.c) + st.dc * th_d;
                        let mut wb = w;
                        wb.y += 0.5 * rod.sigma * th_d;
                        kin +=
                            0.5 * rod.m * vc.norm_squared() + 0.5 * wb.dot(&rod.ic_mul(&st.d, &wb));
                        pot -= rod.m * g.dot(&pose.point(pj + st.c));
                    }
                    let pc = V3::new(0.0, 0.0, sc.t + 2.0 * sc.l * c);
                    v += w.cross(&pc) + V3::new(0.0, 0.0, -sc.l * s * th_d);
                    pose.p += pose.r * pc;
                }
            }
            let (t, u) = body_energy(&link.body, &pose, &w, &v);
            kin += t;
            pot += u;
        }
        (kin, pot)
    }
}

/// `R I Rᵀ` (and `R h`) for the joint rotation R about the axis, without a matrix product.
#[inline(always)]
fn rotate_inertia(b: &Inertia, axis: Axis, c: f64, s: f64) -> Inertia {
    let a = &b.i;
    let (a00, a01, a02, a11, a12, a22) = (
        a[(0, 0)],
        a[(0, 1)],
        a[(0, 2)],
        a[(1, 1)],
        a[(1, 2)],
        a[(2, 2)],
    );
    let (cc, ss, cs) = (c * c, s * s, c * s);
    let (i00, i01, i02, i11, i12, i22) = match axis {
        Axis::Z => (
            cc * a00 - 2.0 * cs * a01 + ss * a11,
            cs * (a00 - a11) + (cc - ss) * a01,
            c * a02 - s * a12,
            ss * a00 + 2.0 * cs * a01 + cc * a11,
            s * a02 + c * a12,
            a22,
        ),
        Axis::Y => (
            cc * a00 + 2.0 * cs * a02 + ss * a22,
            c * a01 + s * a12,
            cs * (a22 - a00) + (cc - ss) * a02,
            a11,
            c * a12 - s * a01,
            ss * a00 - 2.0 * cs * a02 + cc * a22,
        ),
    };
    Inertia {
        m: b.m,
        h: axis.rot(c, s, &b.h),
        i: M3::new(i00, i01, i02, i01, i11, i12, i02, i12, i22),
    }
}

/// The inertia moved to a frame whose origin is at −p from its own (same axes).
#[inline(always)]
fn shift(b: &Inertia, p: &V3) -> Inertia {
    if p.x != 0.0 || p.y != 0.0 {
        return b.moved_to_parent(None, p);
    }
    let (z, h) = (p.z, &b.h);
    let d = b.m * z * z + 2.0 * z * h.z;
    let mut i = b.i;
    i[(0, 0)] += d;
    i[(1, 1)] += d;
    i[(0, 2)] -= z * h.x;
    i[(2, 0)] -= z * h.x;
    i[(1, 2)] -= z * h.y;
    i[(2, 1)] -= z * h.y;
    Inertia {
        m: b.m,
        h: V3::new(h.x, h.y, h.z + b.m * z),
        i,
    }
}

fn joint_matrix(axis: Axis, c: f64, s: f64) -> M3 {
    match axis {
        Axis::Z => M3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
        Axis::Y => M3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
    }
}

/// In-place Cholesky `M = L Lᵀ` of a row-major n×n matrix (lower triangle overwritten).
/// Returns the failing pivot and its value when M is not positive definite.
pub(crate) fn cholesky(m: &mut [f64], n: usize) -> Result<(), (usize, f64)> {
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= m[j * n + k] * m[j * n + k];
        }
        if d.is_nan() || d <= 0.0 || d.is_infinite() {
            return Err((j, d));
        }
        let d = d.sqrt();
        m[j * n + j] = d;
        let inv = 1.0 / d;
        for i in j + 1..n {
            let mut x = m[i * n + j];
            for k in 0..j {
                x -= m[i * n + k] * m[j * n + k];
            }
            m[i * n + j] = x * inv;
        }
    }
    Ok(())
}

/// Solves `L Lᵀ x = b` in place, L from [`cholesky`].
pub(crate) fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut x = b[i];
        for k in 0..i {
            x -= l[i * n + k] * b[k];
        }
        b[i] = x / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut x = b[i];
        for k in i + 1..n {
            x -= l[k * n + i] * b[k];
        }
        b[i] = x / l[i * n + i];
    }
}
