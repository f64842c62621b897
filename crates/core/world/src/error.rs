//! What can go wrong in the world.

/// An error of the simulated world.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The arm or the options cannot be simulated as given.
    #[error("world: {0}")]
    Config(String),
    /// A module's motor model is in no catalogue.
    #[error("world: module {module}: unknown motor model {model:?}")]
    UnknownMotor {
        /// Module number, 1-based.
        module: usize,
        /// The model name.
        model: String,
    },
    /// A module number outside the arm.
    #[error("world: no module {module} (the arm has {modules})")]
    NoSuchModule {
        /// The number asked for.
        module: usize,
        /// Modules of the arm.
        modules: usize,
    },
    /// The physics left the finite numbers.
    #[error("world: physics diverged at t = {at_s:.4} s: {what}")]
    Diverged {
        /// Simulated time `[s]`.
        at_s: f64,
        /// What was not finite.
        what: String,
    },
    /// The rigid-body model refused.
    #[error("world: dynamics: {0}")]
    Dynamics(#[from] pbt_dynamics::DynamicsError),
    /// The collision model refused.
    #[error("world: contacts: {0}")]
    Kinematics(#[from] pbt_kinematics::KinematicsError),
}
