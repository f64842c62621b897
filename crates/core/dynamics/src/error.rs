/// Why a dynamics query was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DynamicsError {
    /// The mode string covers a different number of units than the arm has.
    #[error("mode string {modes} has {} letters, the arm has {units} units", modes.len())]
    ModeCount {
        /// The modes given.
        modes: String,
        /// Units of the arm.
        units: usize,
    },
    /// More units than [`pbt_model::MAX_UNITS`].
    #[error("the arm has {units} units; at most {max} are supported")]
    TooManyUnits {
        /// Units of the arm.
        units: usize,
        /// The limit.
        max: usize,
    },
    /// A vector (q, q̇, q̈, τ, …) has the wrong length.
    #[error("{what} has {got} values, the arm has {expected} joints")]
    Length {
        /// Which vector (`q`, `qd`, `qdd`, `tau`, `motor torques`, …).
        what: &'static str,
        /// Values given.
        got: usize,
        /// Values expected.
        expected: usize,
    },
    /// A NaN or infinite input.
    #[error("{what}[{index}] is not finite ({value})")]
    NonFinite {
        /// Which vector.
        what: &'static str,
        /// Index in it.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The mass matrix is not positive definite (a massless joint, e.g. a P unit of zero mass at θ = 0).
    #[error("mass matrix not positive definite: pivot {pivot} is {value:e}")]
    NotPositiveDefinite {
        /// Row of the failing Cholesky pivot.
        pivot: usize,
        /// The pivot value.
        value: f64,
    },
    /// A motor model that is not in the arm's motor catalogue.
    #[error("unit {unit}: motor model {model:?} is not in the motor catalogue")]
    UnknownMotor {
        /// Unit (1-based).
        unit: usize,
        /// The model name.
        model: String,
    },
    /// A unit index outside the arm.
    #[error("unit {unit} does not exist (the arm has units 1–{units})")]
    NoSuchUnit {
        /// Unit asked for (1-based).
        unit: usize,
        /// Units of the arm.
        units: usize,
    },
    /// An identified parameter set that does not fit this arm in this mode string.
    #[error("identified parameters for {modes}: {reason}")]
    Identified {
        /// The mode string.
        modes: String,
        /// What does not fit.
        reason: String,
    },
    /// A time step that is not positive and finite, or another bad parameter.
    #[error("invalid {what}: {value}")]
    Invalid {
        /// Which parameter.
        what: &'static str,
        /// The value.
        value: f64,
    },
}
