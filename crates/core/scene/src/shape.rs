//! What a scene is made of: obstacle shapes, named objects and named regions.

use nalgebra::{Isometry3, Point3, Vector3};
use std::path::PathBuf;

/// An axis-aligned box `[lo, hi]` (closed); region boxes may be unbounded (`±inf`) on any side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Lower corner `[m]`.
    pub lo: Vector3<f64>,
    /// Upper corner `[m]`, `hi ≥ lo` in every axis.
    pub hi: Vector3<f64>,
}

impl Aabb {
    /// The box between two corners (as given, not reordered).
    pub fn new(lo: [f64; 3], hi: [f64; 3]) -> Self {
        Aabb {
            lo: Vector3::from(lo),
            hi: Vector3::from(hi),
        }
    }

    /// Whether `p` lies in the closed box (the boundary counts as inside).
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|i| self.lo[i] <= p[i] && p[i] <= self.hi[i])
    }

    /// Whether every bound is finite.
    pub fn is_bounded(&self) -> bool {
        self.lo.iter().chain(self.hi.iter()).all(|v| v.is_finite())
    }

    /// The smallest box holding both.
    pub fn union(&self, other: &Aabb) -> Aabb {
        Aabb {
            lo: self.lo.inf(&other.lo),
            hi: self.hi.sup(&other.hi),
        }
    }
}

/// An obstacle's solid shape, world frame `[m]`.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Axis-aligned box.
    Box(Aabb),
    /// A box with its own orientation: `pose` maps box coordinates (centred) to the world.
    PosedBox {
        /// Box centre and orientation.
        pose: Isometry3<f64>,
        /// Half the edge lengths along the box's own axes.
        half_extents: Vector3<f64>,
    },
    /// A ball.
    Sphere {
        /// Centre.
        center: Vector3<f64>,
        /// Radius.
        radius: f64,
    },
    /// The points within `radius` of the segment `a → b`.
    Capsule {
        /// One end of the axis.
        a: Vector3<f64>,
        /// The other end.
        b: Vector3<f64>,
        /// Radius.
        radius: f64,
    },
    /// A solid cylinder with flat caps at `a` and `b`.
    Cylinder {
        /// Centre of one cap.
        a: Vector3<f64>,
        /// Centre of the other cap.
        b: Vector3<f64>,
        /// Radius.
        radius: f64,
    },
    /// The convex hull of at least four points not all in one plane.
    Hull {
        /// The points (interior ones are allowed).
        points: Vec<Point3<f64>>,
    },
}

impl Shape {
    /// The smallest axis-aligned box holding the shape.
    pub fn bounding_box(&self) -> Aabb {
        match self {
            Shape::Box(b) => *b,
            Shape::PosedBox { pose, half_extents } => {
                let r = pose.rotation.to_rotation_matrix();
                let extent = r.matrix().abs() * half_extents;
                let c = pose.translation.vector;
                Aabb {
                    lo: c - extent,
                    hi: c + extent,
                }
            }
            Shape::Sphere { center, radius } => Aabb {
                lo: center.add_scalar(-radius),
                hi: center.add_scalar(*radius),
            },
            Shape::Capsule { a, b, radius } => Aabb {
                lo: a.inf(b).add_scalar(-radius),
                hi: a.sup(b).add_scalar(*radius),
            },
            Shape::Cylinder { a, b, radius } => {
                // A disc of radius r perpendicular to unit u spans r·sqrt(1 − u_i²) along axis i.
                let u = (b - a).normalize();
                let extent = u.map(|ui| radius * (1.0 - ui * ui).max(0.0).sqrt());
                Aabb {
                    lo: a.inf(b) - extent,
                    hi: a.sup(b) + extent,
                }
            }
            Shape::Hull { points } => {
                let first = points.first().map_or(Vector3::zeros(), |p| p.coords);
                points.iter().fold(
                    Aabb {
                        lo: first,
                        hi: first,
                    },
                    |acc, p| Aabb {
                        lo: acc.lo.inf(&p.coords),
                        hi: acc.hi.sup(&p.coords),
                    },
                )
            }
        }
    }

    /// The kind as written in scene files (`box`, `posed_box`, …).
    pub fn kind(&self) -> &'static str {
        match self {
            Shape::Box(_) => "box",
            Shape::PosedBox { .. } => "posed_box",
            Shape::Sphere { .. } => "sphere",
            Shape::Capsule { .. } => "capsule",
            Shape::Cylinder { .. } => "cylinder",
            Shape::Hull { .. } => "hull",
        }
    }
}

/// A named object: an obstacle, or with a `mass` a movable one a gripper can pick up (the
/// bottle), which is no obstacle to the arm.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// Name, unique in its scene (e.g. `front wall`).
    pub name: String,
    /// Its solid shape.
    pub shape: Shape,
    /// Mass `[kg]` of a movable object; `None` for a fixed obstacle.
    pub mass: Option<f64>,
}

impl Object {
    /// True for an object with a mass (a gripper can pick it up; it is no obstacle).
    pub fn is_movable(&self) -> bool {
        self.mass.is_some()
    }
}

/// A named set of points (a union of closed, possibly unbounded boxes) that workspace
/// statistics count end-effector points in; e.g. `deep` = |x| ≥ 0.25 is two half-spaces.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    /// Name, unique in its scene.
    pub name: String,
    /// The boxes whose union is the region.
    pub boxes: Vec<Aabb>,
}

impl Region {
    /// Whether `p` lies in the region (on a boundary counts as inside).
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        self.boxes.iter().any(|b| b.contains(p))
    }
}

/// A named configuration with a spread per joint: focused workspace sampling draws joint `j`
/// uniformly in `q[j] ± spread[j]` (e.g. the UR5 poses of the cavity scenes).
#[derive(Debug, Clone, PartialEq)]
pub struct Nominal {
    /// Name, unique in its scene (e.g. `over_gap`).
    pub name: String,
    /// The nominal joint values `[rad]`, the first joints of the arm (a host arm's).
    pub q: Vec<f64>,
    /// Half-width of the sampling interval per joint `[rad]`.
    pub spread: Vec<f64>,
}

/// Obstacles and regions around an arm, world frame (base at the origin, z up).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Scene name (the file's `name`, or its stem).
    pub name: String,
    /// One line on what the scene is for.
    pub description: Option<String>,
    /// `capsule_radius`: the radius every PBT capsule uses in this scene's reference counts
    /// `[m]`; `None` = each unit's own radius.
    pub capsule_radius: Option<f64>,
    /// Obstacles.
    pub objects: Vec<Object>,
    /// Regions for workspace statistics.
    pub regions: Vec<Region>,
    /// Named nominal configurations that focused sampling draws around.
    pub nominals: Vec<Nominal>,
    /// File it was read from.
    pub source: Option<PathBuf>,
}

impl Scene {
    /// The object of that name.
    pub fn object(&self, name: &str) -> Option<&Object> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// The nominal configuration of that name.
    pub fn nominal(&self, name: &str) -> Option<&Nominal> {
        self.nominals.iter().find(|n| n.name == name)
    }

    /// The region of that name.
    pub fn region(&self, name: &str) -> Option<&Region> {
        self.regions.iter().find(|r| r.name == name)
    }
}
