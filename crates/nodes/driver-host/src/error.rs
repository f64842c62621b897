//! Error types.

use std::path::PathBuf;

/// Why the driver host could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HostError {
    /// The arm has no such module.
    #[error("module {module} does not exist: the arm has {units} unit(s), numbered from 1")]
    NoSuchModule {
        /// The requested module.
        module: usize,
        /// Units of the arm.
        units: usize,
    },
    /// A motor model is not in the catalogue.
    #[error("module {module}: motor model {model:?} is not in the catalogue (add it under [motor_specs])")]
    UnknownMotor {
        /// The module.
        module: usize,
        /// The model.
        model: String,
    },
    /// The module's motors do not fit the driver ABI.
    #[error("module {module}: {reason}")]
    MotorLayout {
        /// The module.
        module: usize,
        /// What is wrong.
        reason: String,
    },
    /// The plugin could not be found.
    #[error(transparent)]
    Resolve(#[from] pbt_plugin_loader::ResolveError),
    /// The plugin could not be loaded or configured.
    #[error("module {module}: plugin {}", path.display())]
    Plugin {
        /// The module.
        module: usize,
        /// The library.
        path: PathBuf,
        /// Why.
        source: pbt_plugin_loader::PrepareError,
    },
    /// `--watch` asked for a module whose swaps are off.
    #[error("module {module}: --watch refused: {why}")]
    WatchRefused {
        /// Module number.
        module: usize,
        /// Why swaps are off.
        why: String,
    },
    /// The plugin refused to activate.
    #[error("module {module}: the plugin refused to activate")]
    Activate {
        /// The module.
        module: usize,
        /// Why.
        source: pbt_plugin_loader::CallError,
    },
    /// A name was refused.
    #[error(transparent)]
    Name(#[from] pbt_msgs::NameError),
    /// The IPC node could not be created.
    #[error(transparent)]
    Node(#[from] pbt_ipc::NodeError),
    /// A service could not be opened.
    #[error(transparent)]
    Open(#[from] pbt_ipc::OpenError),
    /// The cycle loop failed.
    #[error(transparent)]
    Run(#[from] pbt_ipc::RunError),
}
