//! Structural checks of the general implementation: Newton–Euler equals Euler–Lagrange from the
//! energies, M is symmetric positive definite and consistent with RNEA, forward dynamics inverts
//! inverse dynamics, and P and B descriptions agree at θ = 0.

mod common;

use common::{arm, cases, max_abs_diff, modes, random_state, ur5_arm};
use pbt_dynamics::{Dynamics, DynamicsError};
use pbt_model::sampling::SplitMix64;
use pbt_model::{Mode, ModeString};

/// τ from the Euler–Lagrange equations, every derivative of T and U by finite differences.
fn euler_lagrange(d: &Dynamics, q: &[f64], v: &[f64], a: &[f64]) -> Vec<f64> {
    let n = q.len();
    let t = |q: &[f64], v: &[f64]| d.kinetic_energy(q, v).unwrap();
    let u = |q: &[f64]| d.potential_energy(q).unwrap();
    // ∂T/∂q̇: T is quadratic in q̇, so a central difference of any step is exact.
    let momentum = |q: &[f64], v: &[f64], i: usize| {
        let (mut vp, mut vm) = (v.to_vec(), v.to_vec());
        vp[i] += 1.0;
        vm[i] -= 1.0;
        0.5 * (t(q, &vp) - t(q, &vm))
    };
    let h = 1e-4;
    let at = |s: f64| -> (Vec<f64>, Vec<f64>) {
        let qs = (0..n)
            .map(|j| q[j] + v[j] * s + 0.5 * a[j] * s * s)
            .collect();
        let vs = (0..n).map(|j| v[j] + a[j] * s).collect();
        (qs, vs)
    };
    let (qp, vp) = at(h);
    let (qm, vm) = at(-h);
    let (qp2, vp2) = at(2.0 * h);
    let (qm2, vm2) = at(-2.0 * h);
    let e = 1e-5;
    (0..n)
        .map(|i| {
            // d/dt p_i, fourth-order central difference along the trajectory.
            let dp = (8.0 * (momentum(&qp, &vp, i) - momentum(&qm, &vm, i))
                - (momentum(&qp2, &vp2, i) - momentum(&qm2, &vm2, i)))
                / (12.0 * h);
            let (mut qa, mut qb) = (q.to_vec(), q.to_vec());
            qa[i] += e;
            qb[i] -= e;
            let dt = (t(&qa, v) - t(&qb, v)) / (2.0 * e);
            let du = (u(&qa) - u(&qb)) / (2.0 * e);
            dp - dt + du
        })
        .collect()
}

#[test]
fn newton_euler_equals_euler_lagrange() {
    let mut rng = SplitMix64::new(21);
    for (spec, m) in cases() {
        let d = Dynamics::new(&spec, &m).unwrap();
        for _ in 0..4 {
            let (q, v, a) = random_state(&spec, &m, &mut rng);
            let ne = d.inverse_dynamics(&q, &v, &a).unwrap();
            let el = euler_lagrange(&d, &q, &v, &a);
            let scale = ne.iter().fold(1.0f64, |s, x| s.max(x.abs()));
            let err = max_abs_diff(&ne, &el);
            assert!(
                err < 2e-7 * scale,
                "{m} host={}: NE {ne:?} vs EL {el:?} (err {err:e})",
                spec.host.is_some()
            );
        }
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite_and_consistent_with_rnea() {
    let mut rng = SplitMix64::new(5);
    for (spec, m) in cases().into_iter().chain(
        ModeString::enumerate(4)
            .into_iter()
            .map(|m| (arm(4, 0.0), m)),
    ) {
        let d = Dynamics::new(&spec, &m).unwrap();
        let n = d.dof();
        for _ in 0..5 {
            let (q, v, a) = random_state(&spec, &m, &mut rng);
            let mm = d.mass_matrix(&q).unwrap();
            assert!((&mm - mm.transpose()).amax() == 0.0, "{m}: M symmetric");
            let eig = mm.clone().symmetric_eigen().eigenvalues;
            assert!(
                eig.min() > 0.0,
                "{m}: M positive definite, eigenvalues {eig}"
            );
            // M q̈ = τ(q, q̇, q̈) − h(q, q̇).
            let tau = d.inverse_dynamics(&q, &v, &a).unwrap();
            let h = d.nonlinear_effects(&q, &v).unwrap();
            let ma = &mm * nalgebra::DVector::from_column_slice(&a);
            let diff: Vec<f64> = (0..n).map(|i| tau[i] - h[i]).collect();
            assert!(
                max_abs_diff(ma.as_slice(), &diff) < 1e-10,
                "{m}: M q̈ vs RNEA"
            );
            // h = C q̇ + g.
            let c = d.coriolis(&q, &v).unwrap();
            let g = d.gravity_torques(&q).unwrap();
            let cg: Vec<f64> = (0..n).map(|i| c[i] + g[i]).collect();
            assert!(max_abs_diff(&h, &cg) < 1e-10);
            // T = ½ q̇ᵀ M q̇ (the energy pass is independent of CRBA).
            let vv = nalgebra::DVector::from_column_slice(&v);
            let t = 0.5 * vv.dot(&(&mm * &vv));
            let e = d.energy(&q, &v).unwrap();
            assert!(
                (e.kinetic - t).abs() < 1e-10 * t.max(1.0),
                "{m}: T {} vs ½ q̇ᵀMq̇ {t}",
                e.kinetic
            );
            // Forward dynamics inverts inverse dynamics.
            let back = d.forward_dynamics(&q, &v, &tau).unwrap();
            assert!(max_abs_diff(&back, &a) < 1e-8, "{m}: FD(ID(q̈)) = q̈");
        }
    }
}

#[test]
fn p_and_b_agree_at_full_stretch_for_the_shared_coordinates() {
    // At θ = 0 the rhombus is exactly the two half-links: every M entry and gravity torque that
    // does not involve the switched unit's θ is the same in P and B, and so is the kinetic energy
    // for θ̇ = 0.
    let mut rng = SplitMix64::new(9);
    for n in 1..=3 {
        for m in ModeString::enumerate(n) {
            for (k, _) in m
                .modes()
                .iter()
                .enumerate()
                .filter(|(_, x)| **x == Mode::Prismatic)
            {
                let mut other = m.modes().to_vec();
                other[k] = Mode::Bending;
                let mb = ModeString::new(other).unwrap();
                for spec in [arm(n, 1.0), ur5_arm(n, 0.2)] {
                    let dp = Dynamics::new(&spec, &m).unwrap();
                    let db = Dynamics::new(&spec, &mb).unwrap();
                    let (mut q, mut v, _) = random_state(&spec, &m, &mut rng);
                    let ti = spec.theta_index(k);
                    q[ti] = 0.0;
                    v[ti] = 0.0;
                    let (mp, mbm) = (dp.mass_matrix(&q).unwrap(), db.mass_matrix(&q).unwrap());
                    let (gp, gb) = (
                        dp.gravity_torques(&q).unwrap(),
                        db.gravity_torques(&q).unwrap(),
                    );
                    for i in (0..q.len()).filter(|&i| i != ti) {
                        assert!((gp[i] - gb[i]).abs() < 1e-12, "{m} vs {mb}: g[{i}]");
                        for j in (0..q.len()).filter(|&j| j != ti) {
                            assert!(
                                (mp[(i, j)] - mbm[(i, j)]).abs() < 1e-12,
                                "{m} vs {mb}: M[{i},{j}]"
                            );
                        }
                    }
                    let (ep, eb) = (dp.energy(&q, &v).unwrap(), db.energy(&q, &v).unwrap());
                    assert!(
                        (ep.kinetic - eb.kinetic).abs() < 1e-12
                            && (ep.potential - eb.potential).abs() < 1e-12
                    );
                }
            }
        }
    }
}

#[test]
fn inputs_are_checked() {
    let spec = arm(2, 0.0);
    assert!(matches!(
        Dynamics::new(&spec, &modes("P")),
        Err(DynamicsError::ModeCount { .. })
    ));
    let d = Dynamics::new(&spec, &modes("PB")).unwrap();
    assert_eq!(d.dof(), 4);
    assert!(matches!(
        d.inverse_dynamics(&[0.0; 3], &[0.0; 4], &[0.0; 4]),
        Err(DynamicsError::Length { what: "q", .. })
    ));
    assert!(matches!(
        d.forward_dynamics(&[0.0; 4], &[0.0, f64::NAN, 0.0, 0.0], &[0.0; 4]),
        Err(DynamicsError::NonFinite {
            what: "qd",
            index: 1,
            ..
        })
    ));
    let mut tau = [0.0; 3];
    assert!(d
        .inverse_dynamics_into(&[0.0; 4], &[0.0; 4], &[0.0; 4], &mut tau)
        .is_err());
    // A massless P unit at full stretch has no inertia in θ: forward dynamics refuses.
    let mut massless = arm(1, 0.0);
    massless.units[0].mass = 0.0;
    let d = Dynamics::new(&massless, &modes("P")).unwrap();
    assert!(matches!(
        d.forward_dynamics(&[0.0; 2], &[0.0; 2], &[0.0; 2]),
        Err(DynamicsError::NotPositiveDefinite { .. })
    ));
}

#[test]
fn gravity_can_be_changed() {
    let spec = arm(2, 1.0);
    let mut d = Dynamics::new(&spec, &modes("BB")).unwrap();
    let q = [0.1, 0.7, -0.4, 0.9];
    let g1 = d.gravity_torques(&q).unwrap();
    d.set_gravity(nalgebra::Vector3::new(0.0, 0.0, -2.0 * 9.81));
    let g2 = d.gravity_torques(&q).unwrap();
    for (a, b) in g1.iter().zip(&g2) {
        assert!((2.0 * a - b).abs() < 1e-12);
    }
}
