//! Exact distances from a segment (a capsule's axis) to points, segments, boxes and cylinders.
//!
//! Every function is closed form except [`segment_cylinder_signed`], which minimises the convex
//! point–cylinder signed distance along the segment by golden-section search to a bracket
//! below 1e-13 of the segment (exact to rounding for practical purposes, never conservative).

use nalgebra::Vector3;

type V3 = Vector3<f64>;

/// Squared distance from `p` to the segment `a → b` (a point when `a == b`).
#[inline]
pub fn point_segment_sq(p: &V3, a: &V3, b: &V3) -> f64 {
    let d = b - a;
    let dd = d.norm_squared();
    let t = if dd > 0.0 {
        ((p - a).dot(&d) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * t - p).norm_squared()
}

/// Distance between the segments `a0 → a1` and `b0 → b1`: the convex quadratic's interior
/// minimum when it lies in the unit square, else the best of the four endpoint–segment distances.
#[inline]
pub fn segment_segment(a0: &V3, a1: &V3, b0: &V3, b1: &V3) -> f64 {
    segment_segment_sq(a0, a1, b0, b1).sqrt()
}

/// Squared [`segment_segment`].
#[inline]
pub fn segment_segment_sq(a0: &V3, a1: &V3, b0: &V3, b1: &V3) -> f64 {
    let (u, v, w) = (a1 - a0, b1 - b0, a0 - b0);
    let (uu, uv, vv) = (u.dot(&u), u.dot(&v), v.dot(&v));
    let (uw, vw) = (u.dot(&w), v.dot(&w));
    let det = uu * vv - uv * uv;
    let mut best = f64::INFINITY;
    if det > 1e-14 * uu * vv {
        let s = (uv * vw - vv * uw) / det;
        let t = (uu * vw - uv * uw) / det;
        if (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&t) {
            best = (w + u * s - v * t).norm_squared();
        }
    }
    best.min(point_segment_sq(a0, b0, b1))
        .min(point_segment_sq(a1, b0, b1))
        .min(point_segment_sq(b0, a0, a1))
        .min(point_segment_sq(b1, a0, a1))
}

/// Squared distance from `p` to the closed box `[lo, hi]`.
#[inline]
pub fn point_aabb_sq(p: &V3, lo: &V3, hi: &V3) -> f64 {
    let mut sq = 0.0;
    for i in 0..3 {
        let e = (lo[i] - p[i]).max(p[i] - hi[i]).max(0.0);
        sq += e * e;
    }
    sq
}

/// Squared distance from the segment `a → b` to the closed box `[lo, hi]`, exact.
///
/// Along `p(t) = a + t (b − a)` the squared distance is a sum of per-axis terms, each zero inside
/// the axis' slab and a square outside: piecewise quadratic between the parameters where the
/// segment crosses a slab plane, and convex. Each piece is minimised analytically, in order,
/// until the pieces' minima start to rise (or a piece lies inside the box: 0).
#[inline]
pub fn segment_aabb_sq(a: &V3, b: &V3, lo: &V3, hi: &V3) -> f64 {
    let d = b - a;
    let mut ts = [0.0f64; 8];
    let mut n = 1;
    for i in 0..3 {
        if d[i] != 0.0 {
            for bound in [lo[i], hi[i]] {
                let t = (bound - a[i]) / d[i];
                if t > 0.0 && t < 1.0 {
                    ts[n] = t;
                    n += 1;
                }
            }
        }
    }
    ts[n] = 1.0;
    n += 1;
    for k in 2..n - 1 {
        let mut j = k;
        while j > 1 && ts[j - 1] > ts[j] {
            ts.swap(j - 1, j);
            j -= 1;
        }
    }
    let mut best = f64::INFINITY;
    for k in 0..n - 1 {
        let (t0, t1) = (ts[k], ts[k + 1]);
        let tm = 0.5 * (t0 + t1);
        // On (t0, t1) the squared distance is qa·t² + 2·qb·t + const over the axes outside.
        let (mut qa, mut qb) = (0.0, 0.0);
        for i in 0..3 {
            let x = a[i] + tm * d[i];
            let c = if x < lo[i] {
                a[i] - lo[i]
            } else if x > hi[i] {
                a[i] - hi[i]
            } else {
                continue;
            };
            qa += d[i] * d[i];
            qb += c * d[i];
        }
        // qa = 0: constant on the piece (only axes the segment does not move along are outside).
        let t = if qa > 0.0 {
            (-qb / qa).clamp(t0, t1)
        } else {
            tm
        };
        let here = point_aabb_sq(&(a + d * t), lo, hi);
        // Convex: once a piece's minimum is above the best so far, the rest only rise.
        if here > best {
            break;
        }
        best = here;
        if best == 0.0 {
            break;
        }
    }
    best
}

/// Distance from the segment `a → b` to the closed box `[lo, hi]` (0 when they meet), exact.
#[inline]
pub fn segment_aabb(a: &V3, b: &V3, lo: &V3, hi: &V3) -> f64 {
    segment_aabb_sq(a, b, lo, hi).sqrt()
}

/// Signed distance from the segment to the box: the distance when apart, else minus the depth
/// of the segment's deepest point below the box's surface (the minimum over the segment of the
/// point's signed distance), exact.
pub fn segment_aabb_signed(a: &V3, b: &V3, lo: &V3, hi: &V3) -> f64 {
    let sq = segment_aabb_sq(a, b, lo, hi);
    if sq > 0.0 {
        return sq.sqrt();
    }
    let d = b - a;
    // The part of the segment inside the box (Liang–Barsky).
    let (mut te, mut tx) = (0.0f64, 1.0f64);
    for i in 0..3 {
        if d[i] != 0.0 {
            let (t_lo, t_hi) = ((lo[i] - a[i]) / d[i], (hi[i] - a[i]) / d[i]);
            te = te.max(t_lo.min(t_hi));
            tx = tx.min(t_lo.max(t_hi));
        }
    }
    if te > tx {
        return 0.0;
    }
    // Inside, the signed distance is max of six linear functions of t (one per face): convex
    // and piecewise linear, so its minimum is at an end or where two faces' lines cross.
    let lines: [(f64, f64); 6] = [
        (lo.x - a.x, -d.x),
        (a.x - hi.x, d.x),
        (lo.y - a.y, -d.y),
        (a.y - hi.y, d.y),
        (lo.z - a.z, -d.z),
        (a.z - hi.z, d.z),
    ];
    let h = |t: f64| {
        lines
            .iter()
            .fold(f64::NEG_INFINITY, |m, (c, s)| m.max(c + s * t))
    };
    let mut best = h(te).min(h(tx));
    for i in 0..6 {
        for j in i + 1..6 {
            let ds = lines[i].1 - lines[j].1;
            if ds != 0.0 {
                let t = (lines[j].0 - lines[i].0) / ds;
                if t > te && t < tx {
                    best = best.min(h(t));
                }
            }
        }
    }
    best.min(0.0)
}

/// Signed distance from a point to the solid cylinder with cap centres `c0`, `c1` and radius
/// `radius` (negative inside).
#[inline]
pub fn point_cylinder_signed(p: &V3, c0: &V3, c1: &V3, radius: f64) -> f64 {
    let axis = c1 - c0;
    let len = axis.norm();
    let u = axis / len;
    let rel = p - 0.5 * (c0 + c1);
    let h = rel.dot(&u);
    let rho = (rel - u * h).norm();
    let (dr, dh) = (rho - radius, h.abs() - 0.5 * len);
    dr.max(dh).min(0.0) + (dr.max(0.0).powi(2) + dh.max(0.0).powi(2)).sqrt()
}

/// Signed distance from the segment `a → b` to a solid cylinder (see the module docs).
pub fn segment_cylinder_signed(a: &V3, b: &V3, c0: &V3, c1: &V3, radius: f64) -> f64 {
    minimum_on_unit(
        |t| point_cylinder_signed(&(a + (b - a) * t), c0, c1, radius),
        1e-13,
    )
    .1
}

/// The minimum of a convex `f` on `[0, 1]` as `(t, f(t))`: golden-section search down to an
/// interval of `tolerance`, then the ends (where a convex function on a segment often has it).
/// Distances to a convex set are convex along a line, which is what the callers minimise.
pub fn minimum_on_unit(f: impl Fn(f64) -> f64, tolerance: f64) -> (f64, f64) {
    let inv_phi = 0.5 * (5f64.sqrt() - 1.0);
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let (mut x1, mut x2) = (hi - inv_phi * (hi - lo), lo + inv_phi * (hi - lo));
    let (mut f1, mut f2) = (f(x1), f(x2));
    while hi - lo > tolerance.max(1e-15) {
        if f1 <= f2 {
            hi = x2;
            (x2, f2) = (x1, f1);
            x1 = hi - inv_phi * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + inv_phi * (hi - lo);
            f2 = f(x2);
        }
    }
    [(x1, f1), (x2, f2), (0.0, f(0.0)), (1.0, f(1.0))]
        .into_iter()
        .fold(
            (0.5, f64::INFINITY),
            |best, c| if c.1 < best.1 { c } else { best },
        )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> V3 {
        V3::new(x, y, z)
    }

    #[test]
    fn segment_box_cases_worked_by_hand() {
        let (lo, hi) = (v(0.0, 0.0, 0.0), v(1.0, 1.0, 1.0));
        // Parallel to the top face, 0.5 above it.
        assert_eq!(
            segment_aabb(&v(-1.0, 0.5, 1.5), &v(2.0, 0.5, 1.5), &lo, &hi),
            0.5
        );
        // On the line x + y = 2.2, passing the edge x = y = 1: closest at (1.1, 1.1), 0.1·√2 away.
        let d = segment_aabb(&v(1.4, 0.8, 0.5), &v(0.8, 1.4, 0.5), &lo, &hi);
        assert!((d - 0.1 * std::f64::consts::SQRT_2).abs() < 1e-15, "{d}");
        // Towards the corner (1, 1, 1) and stopping short: endpoint distance.
        let d = segment_aabb(&v(3.0, 3.0, 3.0), &v(2.0, 2.0, 2.0), &lo, &hi);
        assert!((d - 3f64.sqrt()).abs() < 1e-15);
        // Through the box.
        assert_eq!(
            segment_aabb(&v(-1.0, 0.5, 0.5), &v(2.0, 0.5, 0.5), &lo, &hi),
            0.0
        );
        // Vertical, beside the edge x = y = 0 (only z moves: the other axes' terms are flat).
        let d = segment_aabb(&v(-0.5, -0.5, 0.2), &v(-0.5, -0.5, 0.8), &lo, &hi);
        assert!((d - 0.5f64.sqrt()).abs() < 1e-15, "{d}");
        // Degenerate segment: a point.
        assert_eq!(
            segment_aabb(&v(0.5, 0.5, 3.0), &v(0.5, 0.5, 3.0), &lo, &hi),
            2.0
        );
    }

    #[test]
    fn signed_depth_worked_by_hand() {
        let (lo, hi) = (v(0.0, 0.0, 0.0), v(1.0, 1.0, 1.0));
        // Through the centre: the deepest point is the centre, 0.5 below every face.
        let s = segment_aabb_signed(&v(-1.0, 0.5, 0.5), &v(2.0, 0.5, 0.5), &lo, &hi);
        assert!((s + 0.5).abs() < 1e-15, "{s}");
        // Dipping 0.1 into the top face, 0.3 from the side faces.
        let s = segment_aabb_signed(&v(0.3, 0.5, 0.9), &v(0.7, 0.5, 0.9), &lo, &hi);
        assert!((s + 0.1).abs() < 1e-15, "{s}");
        let s = segment_aabb_signed(&v(0.3, 0.5, 1.2), &v(0.7, 0.5, 1.2), &lo, &hi);
        assert!((s - 0.2).abs() < 1e-15, "{s}");
    }

    #[test]
    fn cylinder_cases_worked_by_hand() {
        let (c0, c1) = (v(0.0, 0.0, 0.0), v(0.0, 0.0, 2.0));
        // Beside the mantle.
        let d = segment_cylinder_signed(&v(1.5, -1.0, 1.0), &v(1.5, 1.0, 1.0), &c0, &c1, 0.5);
        assert!((d - 1.0).abs() < 1e-12, "{d}");
        // Above the cap's rim, diagonally: distance to the rim circle.
        let d = segment_cylinder_signed(&v(0.8, 0.0, 2.4), &v(0.8, 0.0, 2.4), &c0, &c1, 0.5);
        assert!((d - 0.5).abs() < 1e-12, "{d}");
        // Along the axis, inside: deepest at the middle, 0.5 from the mantle.
        let d = segment_cylinder_signed(&v(0.0, 0.0, -1.0), &v(0.0, 0.0, 3.0), &c0, &c1, 0.5);
        assert!((d + 0.5).abs() < 1e-12, "{d}");
    }

    #[test]
    fn segment_segment_cases_worked_by_hand() {
        // Skew lines crossing at distance 1 within both segments.
        let d = segment_segment(
            &v(-1.0, 0.0, 0.0),
            &v(1.0, 0.0, 0.0),
            &v(0.0, -1.0, 1.0),
            &v(0.0, 1.0, 1.0),
        );
        assert!((d - 1.0).abs() < 1e-15);
        // Parallel, overlapping: the gap between the lines.
        let d = segment_segment(
            &v(0.0, 0.0, 0.0),
            &v(2.0, 0.0, 0.0),
            &v(1.0, 0.3, 0.0),
            &v(3.0, 0.3, 0.0),
        );
        assert!((d - 0.3).abs() < 1e-15);
        // Collinear, apart: the gap between the ends.
        let d = segment_segment(
            &v(0.0, 0.0, 0.0),
            &v(1.0, 0.0, 0.0),
            &v(1.5, 0.0, 0.0),
            &v(3.0, 0.0, 0.0),
        );
        assert!((d - 0.5).abs() < 1e-15);
    }
}
