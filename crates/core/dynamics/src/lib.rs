//! Rigid-body dynamics of PBT arms: inverse dynamics (recursive Newton–Euler), mass matrix
//! (composite rigid bodies), gravity, Coriolis/centrifugal terms, forward dynamics, energies,
//! integrators for the simulator, the motor mapping and torque feasibility.
//!
//! The physical model is the one fixed in `shared/CONVENTIONS.md` (not the paper's Lagrangian,
//! erratum 4): every rigid body is simulated exactly — base motors, half-links, the four rods of
//! each P unit's rhombus and the payload point mass — on any mode string, any number of units
//! (up to 8) and on a host arm (UR5). B units are two revolutes φ, θ. In a P unit θ is the
//! scissor coordinate: the rods turn by ±θ/2 about their hinges and the distal chain slides by
//! `2 l cos(θ/2)` along the unit axis, so its load acts through `d(2l cos(θ/2))/dθ = −l sin(θ/2)`.
//!
//! Main types: [`Dynamics`] (built once per arm and mode string), [`Simulator`] /
//! [`Integrator`], [`MotorMap`], and the reports of [`torque_report`] and [`torque_map`].
//! Units are SI: `[rad]`, `[m]`, `[kg]`, `[N·m]`; `q = [q_host(6)?, φ₁, θ₁, φ₂, θ₂, …]`.
//! ```
//! use pbt_dynamics::Dynamics;
//! let mut spec = pbt_model::ArmSpec::from_units("one", vec![pbt_model::UnitSpec::from_size(pbt_model::Size::Large)]);
//! spec.payload = 9.0;
//! let dynamics = Dynamics::new(&spec, &"P".parse()?)?;
//! // Folded (θ = π), holding still: −(m_scissor/2 + M) g l = −16.48 N·m.
//! let tau = dynamics.gravity_torques(&[0.0, std::f64::consts::PI])?;
//! assert!((tau[1] + 16.48).abs() < 0.01);
//! let qdd = dynamics.forward_dynamics(&[0.0, 1.0], &[0.0, 0.0], &[0.0, 0.0])?;
//! assert!(qdd[1] > 0.0); // unpowered, the load pushes the scissor to fold further
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod algo;
mod dynamics;
mod error;
mod feasibility;
mod integrate;
mod model;
mod motor;
mod regressor;

pub use dynamics::{BaseMotion, Dynamics, Energy, GRAVITY};
pub use error::DynamicsError;
pub use feasibility::{
    torque_map, torque_report, JointLoad, MotorLoad, MotorStatus, TorqueMap, TorqueMapRow,
    TorqueReport,
};
pub use integrate::{Integrator, IntegratorParseError, Simulator};
pub use motor::{MotorInfo, MotorMap, MotorRole};
pub use regressor::{JointTerms, Parameter, ParameterKind, Regressor};
