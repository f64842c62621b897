//! The simulated world's physics: every module of an arm coupled on one rigid-body model
//! (`pbt-dynamics`) in the modes its clutches give, the host arm's joints, each motor's own
//! model (internal loops, current limit, encoder, thermal model, friction, rotor inertia), the
//! clutches with their switching time, contacts with the scene (`pbt-collision`), and a
//! parallel gripper that picks up the scene's movable objects (their mass then loads the arm).
//!
//! Pure: no I/O, no clock. The world process (`pbt-sim-world`) steps one [`World`] at 1 kHz
//! and serves it to the sim plugins over `pbt-world-link`; the sim plugin alone steps a
//! one-module world (the unit on a fixed base, its load a point mass).
//!
//! A substep of length h (default 4 per millisecond): the motors' loops give torques, held over
//! the substep; the drives map them onto the joints (`α = r_lin θ/2` in P, `α = r_rev θ` in B,
//! rotor inertias `k² J` on the diagonal, viscous friction); θ of a module whose clutch is
//! switching is locked; `(M(q) + diag J) q̈ = τ − h(q, q̇)` over the free joints; semi-implicit
//! Euler. Contacts are checked at the end of each step.
//! ```
//! use pbt_world::{MotorMode, Setpoint, Settings, World, WorldOptions};
//! let mut spec = pbt_model::ArmSpec::from_units("one", vec![pbt_model::UnitSpec::from_size(pbt_model::Size::Large)]);
//! spec.q0 = vec![0.0, 1.0];
//! let mut world = World::new(&spec, &[Settings::default()], WorldOptions::default())?;
//! // Every motor unpowered: the scissor folds under its own weight.
//! let off = [Setpoint { mode: MotorMode::Off, ..Setpoint::default() }; 5];
//! world.command_module(1, &off, pbt_world::ClutchRequest::Keep)?;
//! let theta0 = world.q()[1];
//! for _ in 0..100 { world.step(1e-3)?; }
//! assert!(world.q()[1] > theta0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod error;
mod gripper;
mod module;
mod motor;
mod settings;
mod world;

pub use error::WorldError;
pub use gripper::{rest_height, GripperSpec, GripperState, Movable};
pub use module::{ClutchRequest, ClutchState, JointDrive, ModuleSim};
pub use motor::{MotorMode, MotorSim, Reading, Setpoint, MAX_TEMPERATURE_C};
pub use settings::{ContactKind, ContactSettings, MotorSettings, Noise, Settings, WorldLink};
pub use world::{
    host_joint_motors, ContactResponse, ModuleReading, Touched, World, WorldContact, WorldOptions,
};

/// The project's reproducible generator (`shared/CONVENTIONS.md`), for the sensor noise.
pub use pbt_model::sampling::SplitMix64;
