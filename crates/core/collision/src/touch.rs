//! Where a capsule touches an obstacle: the point of its axis deepest in it and the obstacle's
//! outward normal there, what a contact force and a contact marker need.

use crate::capsules::{ArmCapsule, Piece};
use crate::obstacle::Obstacle;
use nalgebra::Vector3;

type V3 = Vector3<f64>;

/// A piece of the arm touching an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touch {
    /// The arm's piece.
    pub piece: Piece,
    /// Its index in [`crate::Checker::capsules`] (the same for every `q` of one mode string).
    pub capsule: usize,
    /// The obstacle: its index in the scene's objects.
    pub object: usize,
    /// How far the capsule's surface goes into the obstacle `[m]` (≥ 0).
    pub depth: f64,
    /// Where along the capsule's axis, from `a` (0) to `b` (1).
    pub along: f64,
    /// The point of the capsule's surface deepest in the obstacle, world `[m]`.
    pub point: V3,
    /// Unit normal out of the obstacle at that point: the direction that pushes the arm out.
    pub normal: V3,
}

/// Signed distance of a point to the obstacle (negative inside for the shapes that know it).
fn point_distance(o: &Obstacle, p: &V3) -> f64 {
    o.signed_distance(p, p)
}

/// The touch of capsule `c` (index `capsule`) with obstacle `o` (index `object`), `None` when
/// they are apart.
///
/// The signed distance of a convex obstacle is convex along a line, so a golden-section search
/// over the axis finds the deepest point; the normal is the distance's central-difference
/// gradient there (the direction from the obstacle's centre where the gradient vanishes, as it
/// does inside a hull whose depth is not known).
pub fn touch(c: &ArmCapsule, capsule: usize, o: &Obstacle, object: usize) -> Option<Touch> {
    let at = |s: f64| c.a + (c.b - c.a) * s;
    let (s, d) = crate::distance::minimum_on_unit(|s| point_distance(o, &at(s)), 1e-10);
    let depth = c.radius - d;
    if depth < 0.0 {
        return None;
    }
    let p = at(s);
    let e = 1e-6;
    let grad = V3::new(
        point_distance(o, &(p + V3::x() * e)) - point_distance(o, &(p - V3::x() * e)),
        point_distance(o, &(p + V3::y() * e)) - point_distance(o, &(p - V3::y() * e)),
        point_distance(o, &(p + V3::z() * e)) - point_distance(o, &(p - V3::z() * e)),
    );
    let normal = if grad.norm() > 1e-9 {
        grad.normalize()
    } else {
        let b = o.bounds();
        let away = p - (b.lo + b.hi) * 0.5;
        if away.norm() > 1e-12 {
            away.normalize()
        } else {
            V3::z()
        }
    };
    Some(Touch {
        piece: c.piece,
        capsule,
        object,
        depth,
        along: s,
        point: p - normal * c.radius,
        normal,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capsules::PieceKind;
    use pbt_scene::{Aabb, Shape};

    fn capsule(a: V3, b: V3, radius: f64) -> ArmCapsule {
        ArmCapsule {
            piece: Piece {
                unit: 1,
                kind: PieceKind::Upper,
            },
            a,
            b,
            radius,
            along: [0.0, 1.0],
        }
    }

    fn table() -> Obstacle {
        Obstacle::new(&Shape::Box(Aabb {
            lo: V3::new(-1.0, -1.0, -1.0),
            hi: V3::new(1.0, 1.0, 0.0),
        }))
        .unwrap()
    }

    #[test]
    fn a_slanted_capsule_into_a_table_touches_at_its_low_end_pushed_up() {
        // Axis from (0, 0, 0.5) down to (0.3, 0, −0.1), radius 0.05: the low end is 0.1 deep,
        // the surface 0.15; the nearest face is the top, so the push is +z.
        let c = capsule(V3::new(0.0, 0.0, 0.5), V3::new(0.3, 0.0, -0.1), 0.05);
        let t = touch(&c, 3, &table(), 7).expect("touches");
        assert_eq!((t.capsule, t.object), (3, 7));
        assert!((t.depth - 0.15).abs() < 1e-9, "{t:?}");
        assert!((t.along - 1.0).abs() < 1e-9, "{t:?}");
        assert!((t.normal - V3::z()).norm() < 1e-6, "{t:?}");
        assert!((t.point - V3::new(0.3, 0.0, -0.15)).norm() < 1e-6, "{t:?}");
    }

    #[test]
    fn a_horizontal_capsule_grazing_a_sphere_touches_at_the_nearest_point() {
        // Sphere of radius 0.1 at the origin; axis along x at z = 0.12, radius 0.03: the
        // surfaces overlap by 0.01 at x = 0, pushed along +z.
        let ball = Obstacle::new(&Shape::Sphere {
            center: V3::zeros(),
            radius: 0.1,
        })
        .unwrap();
        let c = capsule(V3::new(-0.4, 0.0, 0.12), V3::new(0.2, 0.0, 0.12), 0.03);
        let t = touch(&c, 0, &ball, 0).expect("touches");
        assert!((t.depth - 0.01).abs() < 1e-7, "{t:?}");
        assert!((t.along - 0.4 / 0.6).abs() < 1e-6, "{t:?}");
        assert!((t.normal - V3::z()).norm() < 1e-5, "{t:?}");
        // Apart: no touch.
        let far = capsule(V3::new(-0.4, 0.0, 0.2), V3::new(0.2, 0.0, 0.2), 0.03);
        assert!(touch(&far, 0, &ball, 0).is_none());
    }
}
