//! Segment distances against two independent references: dense sampling of the segment (with
//! its Lipschitz bound) and parry3d 0.31's GJK on the same pairs, to 1e-9.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::query::distance;
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, Segment, Shape as ParryShape};
use pbt_collision::distance::{segment_aabb, segment_segment};
use pbt_collision::Obstacle;
use pbt_scene::{Aabb, Shape};
use proptest::prelude::*;

type V3 = Vector3<f64>;

const SAMPLES: usize = 10_000;

fn v3() -> impl Strategy<Value = V3> {
    (-2.0..2.0f64, -2.0..2.0f64, -2.0..2.0f64).prop_map(|(x, y, z)| V3::new(x, y, z))
}

fn half_extents() -> impl Strategy<Value = V3> {
    (0.01..1.0f64, 0.01..1.0f64, 0.01..1.0f64).prop_map(|(x, y, z)| V3::new(x, y, z))
}

fn rotation() -> impl Strategy<Value = UnitQuaternion<f64>> {
    (-3.2..3.2f64, -1.6..1.6f64, -3.2..3.2f64)
        .prop_map(|(r, p, y)| UnitQuaternion::from_euler_angles(r, p, y))
}

/// Distance from a point to a box by clamping, written independently of the crate.
fn clamp_distance(p: &V3, lo: &V3, hi: &V3) -> f64 {
    (p - p.sup(lo).inf(hi)).norm()
}

/// min over SAMPLES + 1 evenly spaced points of the segment of `f`.
fn sampled_min(a: &V3, b: &V3, f: impl Fn(&V3) -> f64) -> f64 {
    (0..=SAMPLES)
        .map(|k| f(&(a + (b - a) * (k as f64 / SAMPLES as f64))))
        .fold(f64::INFINITY, f64::min)
}

fn pv(v: &V3) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

fn pose(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation;
    Pose::from_parts(
        pv(&iso.translation.vector),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

fn parry_distance(a: &V3, b: &V3, at: &Pose, shape: &dyn ParryShape) -> f64 {
    let seg = Segment::new(pv(a), pv(b));
    distance(&Pose::IDENTITY, &seg, at, shape)
        .expect("parry supports segment pairs")
        .distance
}

fn close(ours: f64, reference: f64, what: &str) -> Result<(), TestCaseError> {
    prop_assert!(
        (ours - reference).abs() <= 1e-9,
        "{what}: ours {ours:.15}, reference {reference:.15}, off by {:.3e}",
        (ours - reference).abs()
    );
    Ok(())
}

/// Both are upper bounds of the true distance (measured between real points); parry's GJK on
/// round shapes stops early, up to a few 1e-6 above (measured here), so ours must not be above
/// it and within 1e-5 below.
fn within_gjk(ours: f64, gjk: f64, what: &str) -> Result<(), TestCaseError> {
    prop_assert!(
        ours <= gjk + 1e-12,
        "{what}: ours {ours:.15} above GJK {gjk:.15}"
    );
    prop_assert!(gjk - ours <= 1e-5, "{what}: ours {ours:.15}, GJK {gjk:.15}");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// The exact distance lies between the sampled minimum and that minus the most the distance
    /// can fall between two samples (half a step times the segment's length).
    #[test]
    fn segment_box_matches_dense_sampling(a in v3(), b in v3(), c in v3(), h in half_extents()) {
        let (lo, hi) = (c - h, c + h);
        let exact = segment_aabb(&a, &b, &lo, &hi);
        let sampled = sampled_min(&a, &b, |p| clamp_distance(p, &lo, &hi));
        let step = (b - a).norm() / SAMPLES as f64;
        prop_assert!(exact <= sampled + 1e-12, "exact {exact} above sampled {sampled}");
        prop_assert!(exact >= sampled - 0.5 * step - 1e-12, "exact {exact} far below {sampled}");
    }

    /// Segments that end near the box or run along a face: the cases a sloppy slab split misses.
    #[test]
    fn segment_box_near_faces_matches_dense_sampling(
        c in v3(), h in half_extents(), s in (-1.2..1.2f64, -1.2..1.2f64), len in 0.0..1.5f64,
        axis in 0usize..3, dir in v3(),
    ) {
        let (lo, hi) = (c - h, c + h);
        let mut a = c;
        a[axis] = hi[axis] + 0.001;
        a[(axis + 1) % 3] += s.0 * h[(axis + 1) % 3];
        a[(axis + 2) % 3] += s.1 * h[(axis + 2) % 3];
        let mut d = dir.try_normalize(1e-9).unwrap_or(V3::x());
        d[axis] *= 0.01;
        let b = a + d * len;
        let exact = segment_aabb(&a, &b, &lo, &hi);
        let sampled = sampled_min(&a, &b, |p| clamp_distance(p, &lo, &hi));
        let step = (b - a).norm() / SAMPLES as f64;
        prop_assert!(exact <= sampled + 1e-12 && exact >= sampled - 0.5 * step - 1e-12,
            "exact {exact}, sampled {sampled}");
    }

    /// Segments along a coordinate axis (the arm's vertical motors): two axes stay constant,
    /// so whole pieces of the squared distance are flat.
    #[test]
    fn axis_aligned_segment_box_matches_dense_sampling(
        a in v3(), len in -2.0..2.0f64, axis in 0usize..3, c in v3(), h in half_extents(),
    ) {
        let (lo, hi) = (c - h, c + h);
        let mut b = a;
        b[axis] += len;
        let exact = segment_aabb(&a, &b, &lo, &hi);
        let sampled = sampled_min(&a, &b, |p| clamp_distance(p, &lo, &hi));
        let step = (b - a).norm() / SAMPLES as f64;
        prop_assert!(exact <= sampled + 1e-12 && exact >= sampled - 0.5 * step - 1e-12,
            "exact {exact}, sampled {sampled}");
        let theirs = parry_distance(&a, &b, &Pose::from_translation(pv(&c)), &Cuboid::new(pv(&h)));
        close(exact, theirs, "axis-aligned segment-box")?;
    }

    #[test]
    fn segment_box_matches_parry(a in v3(), b in v3(), c in v3(), h in half_extents()) {
        let ours = segment_aabb(&a, &b, &(c - h), &(c + h));
        let theirs = parry_distance(&a, &b, &Pose::from_translation(pv(&c)), &Cuboid::new(pv(&h)));
        close(ours, theirs, "segment-box")?;
    }

    #[test]
    fn segment_posed_box_matches_parry(
        a in v3(), b in v3(), c in v3(), h in half_extents(), r in rotation(),
    ) {
        let iso = Isometry3::from_parts(c.into(), r);
        let o = Obstacle::new(&Shape::PosedBox { pose: iso, half_extents: h }).unwrap();
        let theirs = parry_distance(&a, &b, &pose(&iso), &Cuboid::new(pv(&h)));
        close(o.distance(&a, &b), theirs, "segment-posed box")?;
    }

    #[test]
    fn segment_sphere_matches_parry(a in v3(), b in v3(), c in v3(), radius in 0.01..1.0f64) {
        let o = Obstacle::new(&Shape::Sphere { center: c, radius }).unwrap();
        let theirs = parry_distance(&a, &b, &Pose::from_translation(pv(&c)), &Ball::new(radius));
        close(o.distance(&a, &b), theirs, "segment-sphere")?;
    }

    #[test]
    fn segment_segment_matches_parry(a in v3(), b in v3(), c in v3(), d in v3()) {
        let theirs = parry_distance(&a, &b, &Pose::IDENTITY, &Segment::new(pv(&c), pv(&d)));
        close(segment_segment(&a, &b, &c, &d), theirs, "segment-segment")?;
    }

    /// parry's capsule is GJK on a round shape (see the cylinder); its segment–segment pair is
    /// the reference here, less the radius.
    #[test]
    fn segment_capsule_matches_parry(a in v3(), b in v3(), c in v3(), d in v3(), radius in 0.01..1.0f64) {
        let o = Obstacle::new(&Shape::Capsule { a: c, b: d, radius }).unwrap();
        let axis = parry_distance(&a, &b, &Pose::IDENTITY, &Segment::new(pv(&c), pv(&d)));
        close(o.distance(&a, &b), (axis - radius).max(0.0), "segment-capsule")?;
        let round = parry_distance(&a, &b, &Pose::IDENTITY, &Capsule::new(pv(&c), pv(&d), radius));
        within_gjk(o.distance(&a, &b), round, "segment-capsule (GJK)")?;
    }

    /// parry measures a cylinder by GJK (see `within_gjk`); the tight check is the next test.
    #[test]
    fn segment_cylinder_matches_parry(
        a in v3(), b in v3(), c0 in v3(), c1 in v3(), radius in 0.01..1.0f64,
    ) {
        let axis = c1 - c0;
        prop_assume!(axis.norm() > 1e-3);
        let o = Obstacle::new(&Shape::Cylinder { a: c0, b: c1, radius }).unwrap();
        // parry's cylinder stands on its local y axis, centred.
        let turn = UnitQuaternion::rotation_between(&V3::y(), &axis)
            .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&V3::x_axis(), std::f64::consts::PI));
        let iso = Isometry3::from_parts((0.5 * (c0 + c1)).into(), turn);
        let theirs = parry_distance(&a, &b, &pose(&iso), &Cylinder::new(0.5 * axis.norm(), radius));
        within_gjk(o.distance(&a, &b), theirs, "segment-cylinder")?;
    }

    /// The cylinder against dense sampling of the exact point–cylinder distance (computed here),
    /// refined: the distance along the segment is convex, so its minimum lies within one step
    /// of the best sample, where a second 10 000 samples bound it to ~1e-8 of the length.
    #[test]
    fn segment_cylinder_matches_dense_sampling(
        a in v3(), b in v3(), c0 in v3(), c1 in v3(), radius in 0.01..1.0f64,
    ) {
        let axis = c1 - c0;
        prop_assume!(axis.norm() > 1e-3);
        let o = Obstacle::new(&Shape::Cylinder { a: c0, b: c1, radius }).unwrap();
        let u = axis.normalize();
        let point = |p: &V3| {
            let h = (p - c0).dot(&u).clamp(0.0, axis.norm());
            let radial = p - c0 - u * (p - c0).dot(&u);
            let rho = radial.norm();
            let foot = c0 + u * h + if rho > radius { radial * (radius / rho) } else { radial };
            (p - foot).norm()
        };
        let exact = o.distance(&a, &b);
        let n = SAMPLES as f64;
        let at = |t: f64| a + (b - a) * t;
        let best = (0..=SAMPLES)
            .min_by(|&i, &j| point(&at(i as f64 / n)).total_cmp(&point(&at(j as f64 / n))))
            .unwrap() as f64 / n;
        let (t0, t1) = ((best - 1.0 / n).max(0.0), (best + 1.0 / n).min(1.0));
        let fine = (0..=SAMPLES)
            .map(|k| point(&at(t0 + (t1 - t0) * k as f64 / n)))
            .fold(f64::INFINITY, f64::min);
        let step = (b - a).norm() * (t1 - t0) / n;
        prop_assert!(exact <= fine + 1e-12 && exact >= fine - 0.5 * step - 1e-12,
            "exact {exact}, sampled {fine}");
    }

    /// A hull of a posed box's eight corners is that box: the hull path (parry) and the exact
    /// box path must agree.
    #[test]
    fn hull_of_box_corners_is_the_box(
        a in v3(), b in v3(), c in v3(), h in half_extents(), r in rotation(),
    ) {
        let iso = Isometry3::from_parts(c.into(), r);
        let corners: Vec<Point3<f64>> = (0..8)
            .map(|k| {
                let s = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
                iso * Point3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z)
            })
            .collect();
        let hull = Obstacle::new(&Shape::Hull { points: corners }).unwrap();
        let posed = Obstacle::new(&Shape::PosedBox { pose: iso, half_extents: h }).unwrap();
        close(hull.distance(&a, &b), posed.distance(&a, &b), "hull vs box")?;
    }

    /// Signed distances of a box: positive part equals the distance; when the segment enters,
    /// the value is minus the largest depth of a sampled segment point (to the sample spacing).
    #[test]
    fn box_signed_distance_matches_sampled_depth(a in v3(), b in v3(), c in v3(), h in half_extents()) {
        let (lo, hi) = (c - h, c + h);
        let o = Obstacle::new(&Shape::Box(Aabb { lo, hi })).unwrap();
        let signed = o.signed_distance(&a, &b);
        let depth = |p: &V3| (0..3).map(|i| (p[i] - lo[i]).min(hi[i] - p[i])).fold(f64::INFINITY, f64::min);
        let sampled = sampled_min(&a, &b, |p| {
            let d = clamp_distance(p, &lo, &hi);
            if d > 0.0 { d } else { -depth(p) }
        });
        let step = (b - a).norm() / SAMPLES as f64;
        prop_assert!(signed <= sampled + 1e-12 && signed >= sampled - 0.5 * step - 1e-12,
            "signed {signed}, sampled {sampled}");
    }
}
