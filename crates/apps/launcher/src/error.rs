//! Why a launch could not start or failed.

use std::path::PathBuf;

/// Why a launch could not start or failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LaunchError {
    /// The arm config or its `[launch]` table is wrong.
    #[error(transparent)]
    Config(#[from] pbt_model::ConfigError),
    /// A program or plugin is not built.
    #[error("{what} not found at {}: {hint}", path.display())]
    Missing {
        /// What is missing.
        what: String,
        /// Where it was looked for.
        path: PathBuf,
        /// How to get it.
        hint: String,
    },
    /// No usable IPC namespace.
    #[error(transparent)]
    Namespace(#[from] pbt_ipc::NamespaceArgError),
    /// The launcher's IPC node could not be created or the dead nodes not cleaned.
    #[error(transparent)]
    Node(#[from] pbt_ipc::NodeError),
    /// A service of the launcher could not be opened.
    #[error(transparent)]
    Open(#[from] pbt_ipc::OpenError),
    /// A topic name could not be formed (an arm or module number out of range).
    #[error(transparent)]
    Name(#[from] pbt_msgs::NameError),
    /// Heartbeats could not be read.
    #[error(transparent)]
    Receive(#[from] pbt_ipc::ReceiveError),
    /// A program could not be executed.
    #[error("{name}: cannot start {}", program.display())]
    Spawn {
        /// Process name.
        name: String,
        /// The program.
        program: PathBuf,
        /// What the OS said.
        #[source]
        cause: std::io::Error,
    },
    /// A process did not report ready.
    #[error("{name}: {reason}")]
    Start {
        /// Process name.
        name: String,
        /// Why.
        reason: String,
    },
    /// A process failed more often than the restart policy allows.
    #[error("{name}: giving up after {restarts} restart(s); last end: {last}")]
    GaveUp {
        /// Process name.
        name: String,
        /// Restarts done.
        restarts: u32,
        /// The last failure.
        last: String,
    },
    /// A lockstep run cannot be set up.
    #[error("lockstep: {0}")]
    Lockstep(String),
}
