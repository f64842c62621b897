//! The arm description of a PBT manipulator: units, sizes, modes, limits, motors, host arm.
//!
//! An arm is read from one TOML file; the common case is a line per unit:
//! ```
//! let arm = pbt_model::parse("units = [{ size = \"large\" }, { size = \"medium\" }]", "arm.toml")?;
//! assert_eq!(arm.n_units(), 2);
//! assert_eq!(arm.units[0].l, 0.16);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//! Lengths are `[m]`, angles `[rad]`, masses `[kg]`. Conventions: `shared/CONVENTIONS.md`.
#![deny(missing_docs)]

pub mod clock;
mod config;
mod drive;
mod identified;
pub mod mass;
mod mode;
mod motor;
pub mod sampling;
mod size;
mod spec;

pub use clock::monotonic_ns;
pub use config::{
    load, names_scene_file, parse, parse_as, scene_relative_to, ConfigError, UnitLabel,
};
pub use drive::{
    fault, wrap_angle, Transmission, CLUTCH_TOLERANCE_RAD, MAX_MOTORS, PAIR_TOLERANCE_RAD,
};
pub use identified::{identified_text, load_identified, IdentifiedSet};
pub use mode::{Mode, ModeString, ModeStringError, MAX_UNITS};
pub use motor::{MotorRef, MotorSpec, UnitMotors};
pub use size::{Size, SizePreset};
pub use spec::{isometry_xyz_rpy, ArmSpec, DhTable, DriverSpec, HostArm, UnitSpec};
