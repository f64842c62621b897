/// Why an identification step was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IdentError {
    /// The dynamics refused an input (a length, a non-finite value).
    #[error(transparent)]
    Dynamics(#[from] pbt_dynamics::DynamicsError),
    /// A filter whose cutoff is not below the Nyquist frequency, or not positive.
    #[error("cutoff {cutoff_hz} Hz is not in (0, {nyquist_hz}) Hz (half the sample rate)")]
    Cutoff {
        /// Cutoff asked for.
        cutoff_hz: f64,
        /// Half the sample rate.
        nyquist_hz: f64,
    },
    /// Fewer rows than base parameters: the system is underdetermined.
    #[error("{rows} rows of data for {params} base parameters: record longer or more joints")]
    TooFewRows {
        /// Rows stacked.
        rows: usize,
        /// Base parameters to estimate.
        params: usize,
    },
    /// Samples whose lengths or times do not fit together.
    #[error("samples: {0}")]
    Samples(String),
    /// A bad option.
    #[error("{what}: {why}")]
    Invalid {
        /// The option.
        what: &'static str,
        /// What is wrong with it.
        why: String,
    },
    /// No excitation met every limit.
    #[error("no excitation trajectory met the limits: {0}")]
    Infeasible(String),
}
