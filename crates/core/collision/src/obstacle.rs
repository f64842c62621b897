//! Scene shapes prepared for distance queries against a segment.

use crate::distance::{
    point_segment_sq, segment_aabb_signed, segment_aabb_sq, segment_cylinder_signed,
    segment_segment_sq,
};
use crate::error::CollisionError;
use nalgebra::{Matrix3, Vector3};
use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::shape::{ConvexPolyhedron, Segment};
use pbt_scene::{Aabb, Shape};

type V3 = Vector3<f64>;

#[derive(Debug, Clone)]
enum Geometry {
    Aabb {
        lo: V3,
        hi: V3,
    },
    PosedBox {
        center: V3,
        to_box: Matrix3<f64>,
        half: V3,
    },
    Sphere {
        center: V3,
        radius: f64,
    },
    Capsule {
        a: V3,
        b: V3,
        radius: f64,
    },
    Cylinder {
        a: V3,
        b: V3,
        radius: f64,
    },
    Hull(Box<ConvexPolyhedron>),
}

/// One obstacle ready for queries: its exact geometry and its bounding box (the broad phase).
#[derive(Debug, Clone)]
pub struct Obstacle {
    geometry: Geometry,
    bounds: Aabb,
}

impl Obstacle {
    /// Prepares a scene shape; a hull is built once here (parry3d's convex hull).
    pub fn new(shape: &Shape) -> Result<Self, CollisionError> {
        let geometry = match shape {
            Shape::Box(b) => Geometry::Aabb { lo: b.lo, hi: b.hi },
            Shape::PosedBox { pose, half_extents } => Geometry::PosedBox {
                center: pose.translation.vector,
                to_box: pose.rotation.to_rotation_matrix().matrix().transpose(),
                half: *half_extents,
            },
            Shape::Sphere { center, radius } => Geometry::Sphere {
                center: *center,
                radius: *radius,
            },
            Shape::Capsule { a, b, radius } => Geometry::Capsule {
                a: *a,
                b: *b,
                radius: *radius,
            },
            Shape::Cylinder { a, b, radius } => Geometry::Cylinder {
                a: *a,
                b: *b,
                radius: *radius,
            },
            Shape::Hull { points } => {
                let pts: Vec<Vector> = points.iter().map(|p| Vector::new(p.x, p.y, p.z)).collect();
                let hull = ConvexPolyhedron::from_convex_hull(&pts).ok_or(
                    CollisionError::DegenerateHull {
                        points: points.len(),
                    },
                )?;
                Geometry::Hull(Box::new(hull))
            }
        };
        Ok(Obstacle {
            geometry,
            bounds: shape.bounding_box(),
        })
    }

    /// The smallest axis-aligned box holding the obstacle.
    pub fn bounds(&self) -> &Aabb {
        &self.bounds
    }

    /// Distance from the segment `a → b` to the obstacle (0 when they meet) `[m]`.
    pub fn distance(&self, a: &V3, b: &V3) -> f64 {
        self.signed_distance(a, b).max(0.0)
    }

    /// Signed distance from the segment to the obstacle `[m]`: the distance when apart; when
    /// they meet, minus the depth of the segment's deepest point (boxes, spheres, capsules,
    /// cylinders), or 0 (hulls).
    pub fn signed_distance(&self, a: &V3, b: &V3) -> f64 {
        match &self.geometry {
            Geometry::Aabb { lo, hi } => segment_aabb_signed(a, b, lo, hi),
            Geometry::PosedBox {
                center,
                to_box,
                half,
            } => {
                let (la, lb) = (to_box * (a - center), to_box * (b - center));
                segment_aabb_signed(&la, &lb, &-half, half)
            }
            Geometry::Sphere { center, radius } => point_segment_sq(center, a, b).sqrt() - radius,
            Geometry::Capsule {
                a: c0,
                b: c1,
                radius,
            } => segment_segment_sq(a, b, c0, c1).sqrt() - radius,
            Geometry::Cylinder {
                a: c0,
                b: c1,
                radius,
            } => segment_cylinder_signed(a, b, c0, c1, *radius),
            Geometry::Hull(hull) => {
                let seg = Segment::new(Vector::new(a.x, a.y, a.z), Vector::new(b.x, b.y, b.z));
                parry3d_f64::query::distance(&Pose::IDENTITY, hull.as_ref(), &Pose::IDENTITY, &seg)
                    .map_or(0.0, |d| d.distance)
            }
        }
    }

    /// Whether the capsule of axis `a → b` and radius `r` touches the obstacle (distance ≤ r).
    #[inline]
    pub fn touches(&self, a: &V3, b: &V3, r: f64) -> bool {
        match &self.geometry {
            Geometry::Aabb { lo, hi } => segment_aabb_sq(a, b, lo, hi) <= r * r,
            Geometry::PosedBox {
                center,
                to_box,
                half,
            } => {
                let (la, lb) = (to_box * (a - center), to_box * (b - center));
                segment_aabb_sq(&la, &lb, &-half, half) <= r * r
            }
            Geometry::Sphere { center, radius } => {
                point_segment_sq(center, a, b) <= (r + radius) * (r + radius)
            }
            Geometry::Capsule {
                a: c0,
                b: c1,
                radius,
            } => segment_segment_sq(a, b, c0, c1) <= (r + radius) * (r + radius),
            _ => self.signed_distance(a, b) <= r,
        }
    }
}
