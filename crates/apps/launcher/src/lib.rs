//! Brings up a whole arm as separate processes on the IPC layer — the rerun logger, one driver
//! host per module, the kinematics, dynamics and planner processes — in dependency order, waits
//! for each to report ready, supervises them (heartbeats, restart policy with backoff) and shuts
//! them down in order: planner first, drivers to a safe hold, the logger last.
//!
//! Children never outlive the launcher, even when it is killed with SIGKILL (see [`process`]).
#![deny(missing_docs)]

pub mod config;
mod error;
mod plan;
mod prepare;
pub mod process;
mod shutdown;
mod summary;
mod supervise;
pub mod task;

pub use config::{
    BridgeConfig, LaunchConfig, ProcessKind, RerunSink, RestartConfig, RestartPolicy,
};
pub use error::LaunchError;
pub use pbt_ipc::namespace_files;
pub use plan::{plugin_path, required_packages, world_serves};
pub use process::ProcessSpec;
pub use summary::{ProcessSummary, Summary};

use pbt_ipc::{HeartbeatMonitor, Node, Publisher};
use pbt_model::ArmSpec;
use pbt_msgs::{Event, Heartbeat, Namespace};
use std::io::Write;
use std::path::PathBuf;
use std::process::Child;
use std::time::Instant;

/// What the caller chooses besides the config.
#[derive(Debug, Clone, Default)]
pub struct LaunchOptions {
    /// The arm config.
    pub config: PathBuf,
    /// IPC namespace; by default, the arm's name.
    pub namespace: Option<String>,
    /// Overrides `[launch] rerun`.
    pub rerun: Option<RerunSink>,
    /// Overrides `[launch] record`.
    pub record: Option<PathBuf>,
    /// Overrides `[launch] record_ipc`.
    pub record_ipc: Option<PathBuf>,
    /// Overrides `[launch] connect_url`.
    pub connect_url: Option<String>,
    /// Overrides `[launch] processes`.
    pub processes: Option<Vec<ProcessKind>>,
    /// Where the pbt binaries and plugins are; by default, beside the running executable.
    pub bin_dir: Option<PathBuf>,
    /// The scene to work among, instead of the config's `scene` (a reference name or a file).
    pub scene: Option<String>,
    /// Run in lockstep (`[launch] lockstep = true` does too).
    pub lockstep: bool,
    /// The caller runs a task on the launcher's node ([`task::TaskRunner`]): in a lockstep
    /// run the world waits for its turns too.
    pub runs_task: bool,
}

struct Managed {
    spec: ProcessSpec,
    child: Option<Child>,
    pid: u32,
    restarts: u32,
    backoff_until: Option<Instant>,
    started_at: Instant,
    last_failure: String,
    last_heartbeat: Option<Heartbeat>,
    ended: String,
    /// A (re)start waiting for its first heartbeat, since then; supervision goes on meanwhile.
    starting: Option<Instant>,
    /// SIGTERM sent to a hung process at that time, and why; SIGKILL follows after the grace.
    stopping: Option<(Instant, String)>,
    /// The module a driver host drives.
    module: Option<usize>,
    /// The module's newest state showed the e-stop: a restart keeps it latched.
    estopped: bool,
    /// The module's newest state `(φ, θ, bending)`: a restarted host resumes there.
    last_state: Option<(f64, f64, bool)>,
}

/// A running launch.
pub struct Launch {
    spec: ArmSpec,
    cfg: LaunchConfig,
    ns: Namespace,
    node: Node,
    monitor: HeartbeatMonitor,
    events: Publisher<Event>,
    procs: Vec<Managed>,
    /// Each module's state, read to carry an e-stop latch across a driver host's restart.
    states: Vec<(usize, pbt_ipc::Subscriber<pbt_msgs::ModuleState>)>,
    started: Instant,
    out: Box<dyn Write + Send>,
    /// How long [`Launch::run`] sleeps between supervision passes.
    pace: std::time::Duration,
}
