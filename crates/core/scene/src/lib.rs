//! Scenes around a PBT arm: named obstacles (boxes, posed boxes, spheres, capsules, cylinders,
//! convex hulls) and named regions for workspace statistics, read from TOML files whose errors
//! name file, line and field.
//!
//! The conventions' reference scenes (`free`, `tunnel`, `table`, `cavity_compact`,
//! `cavity_open`) live in `configs/scenes/` and are built in:
//! ```
//! let table = pbt_scene::reference("table")?;
//! let wall = table.object("front wall").unwrap();
//! assert_eq!(wall.shape, pbt_scene::Shape::Box(pbt_scene::Aabb::new([0.18, -0.25, -0.035], [0.24, 0.25, 0.30])));
//! assert!(table.region("beyond wall").unwrap().contains(&[0.5, 0.0, 0.1].into()));
//!
//! let mine = pbt_scene::parse(r#"
//!     [[object]]
//!     name = "ball"
//!     sphere = { center = [0.3, 0, 0.2], radius = 0.05 }
//! "#, "mine.toml")?;
//! assert_eq!(mine.name, "mine");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//! Lengths `[m]`, world frame (base at the origin, z up); conventions: `shared/CONVENTIONS.md`.
#![deny(missing_docs)]

mod file;
mod reference;
mod shape;

pub use file::{load, parse};
pub use pbt_model::ConfigError;
pub use reference::{reference, resolve, REFERENCE_SCENES};
pub use shape::{Aabb, Nominal, Object, Region, Scene, Shape};
