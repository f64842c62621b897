//! Identification of a PBT arm's dynamics from its recorded motion: the standard tool chain
//! excite → record → identify → validate.
//!
//! - [`BaseParameters`]: which combinations of the regressor's parameters
//!   ([`pbt_dynamics::Regressor`]) the measured joints' torques determine (column-pivoted QR of
//!   regressors stacked at random states).
//! - [`Recording::prepare`]: zero-phase filtering ([`Butterworth`]) and differentiation.
//! - [`identify`]: the stacked base regressor solved by (weighted) least squares with faer,
//!   with standard deviations, the condition number and the residual per joint; [`payload`]
//!   estimates a payload alone.
//! - [`optimise`]: a periodic excitation ([`Fourier`]) within joint, velocity, acceleration
//!   and the caller's torque and collision limits, for a well-conditioned regressor.
#![deny(missing_docs)]

mod base;
mod error;
mod excite;
mod filter;
mod payload;
mod solve;

pub use base::BaseParameters;
pub use error::IdentError;
pub use excite::{
    optimise, trajectory_condition, Accept, Excitation, ExcitationFile, Fourier, Limits, Search,
};
pub use filter::{derivative, Butterworth};
pub use payload::{payload, PayloadEstimate};
pub use solve::{
    condition, identify, identify_stack, stack, Identification, Options, Prepared, Recording, Stack,
};
