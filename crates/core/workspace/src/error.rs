//! Why an analysis cannot run.

/// A workspace analysis that cannot run as asked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorkspaceError {
    /// The mode string does not fit the arm.
    #[error("modes {modes} do not fit the arm: it has {units} PBT unit(s)")]
    Modes {
        /// The modes asked for.
        modes: String,
        /// Units of the arm.
        units: usize,
    },
    /// The host arm alone was asked of an arm without one.
    #[error("the arm has no host arm to analyse alone")]
    NoHost,
    /// A nominal configuration longer than the arm.
    #[error("nominal configuration `{name}` has {len} joints, the arm {dof}")]
    Nominal {
        /// Its name.
        name: String,
        /// Its joints.
        len: usize,
        /// The arm's joints.
        dof: usize,
    },
    /// The voxel size or histogram bin is not positive.
    #[error("`{field}` = {value} must be positive and finite")]
    NotPositive {
        /// Which option.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// Kinematics refused a sample (cannot happen for a well-formed arm).
    #[error(transparent)]
    Kinematics(#[from] pbt_kinematics::KinematicsError),
}
