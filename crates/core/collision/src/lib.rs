//! Collision checking of PBT arms (and their UR5 host) against scenes: every straight piece of
//! the arm is a capsule, and a configuration collides when a capsule's axis comes within its
//! radius of an obstacle, by exact segment distances (closed form for boxes, posed boxes,
//! spheres, capsules; numerically exact for cylinders; parry3d's GJK for convex hulls).
//!
//! Build a [`CollisionModel`] once (obstacles prepared, broad phase built), then query through
//! a [`Checker`], which keeps its buffers so the hot path does not allocate:
//! ```
//! use pbt_collision::{CollisionModel, ModelOptions, PieceKind};
//! let scene = pbt_scene::reference("table")?;
//! let arm = pbt_model::ArmSpec::demo_two_units();
//! let model = CollisionModel::new(&arm, &scene, ModelOptions::for_scene(&scene))?;
//! let mut checker = model.checker();
//! // Stretched straight up, unit 2's lower link ends at z = 0.53, 2 cm under the shelf: r = 0.03.
//! let hit = checker.collides(&[0.0, 0.0, 0.0, 0.0], &"BB".parse()?)?.unwrap();
//! assert_eq!(model.object_name(hit.object), "shelf");
//! assert_eq!((hit.piece.unit, hit.piece.kind), (2, PieceKind::Lower));
//! // Folded in its box: clear; nearest is the table top, 3.5 cm under the base, less r.
//! let folded = [0.0, std::f64::consts::PI, 0.0, std::f64::consts::PI];
//! assert!(checker.collides(&folded, &"PP".parse()?)?.is_none());
//! let gap = checker.clearance(&folded, &"PP".parse()?)?.unwrap();
//! assert_eq!(model.object_name(gap.object), "table");
//! assert!((gap.distance - 0.005).abs() < 1e-12);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//! Lengths `[m]`, angles `[rad]`; pieces and radii: `shared/CONVENTIONS.md`, "Reference scenes".
#![deny(missing_docs)]

mod bvh;
mod capsules;
pub mod distance;
mod error;
mod ik;
mod model;
mod obstacle;
mod touch;

pub use capsules::{ArmCapsule, Piece, PieceKind, ScissorModel};
pub use error::CollisionError;
pub use ik::{ClearIkError, ClearIkOptions, ClearSolution, UNIT_SEEDS};
pub use model::{
    Checker, CheckerBuffers, Clearance, CollisionModel, Contact, ModelOptions, SelfClearance,
    SelfContact, Survey, UR5_LINK_RADII,
};
pub use obstacle::Obstacle;
pub use touch::Touch;
