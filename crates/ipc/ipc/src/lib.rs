//! Zero-copy IPC for pbt on iceoryx2: every pbt process (driver host, kinematics, dynamics,
//! planner, logger, launcher) is a [`Node`] of one arm and exchanges `pbt_msgs` messages through
//! shared memory.
//!
//! - [`Node::new`] joins an arm ([`pbt_msgs::Namespace`]): its own iceoryx2 domain, so arms and
//!   test runs never meet, and a start-up cleanup of dead nodes (after `kill -9` a restarted
//!   process just works).
//! - [`Node::publisher`] / [`Node::subscriber`] / [`Node::waking_subscriber`]: typed ports;
//!   every service is built in one place with the QoS of `pbt_msgs::qos`, so opening order never
//!   matters. Samples carry sequence numbers: [`Subscriber::latest`] reads the newest value,
//!   [`Subscriber::next`] reads everything and reports gaps ([`SeqStatus`]).
//! - [`Node::client`] / [`Node::server`]: request-response (the planner).
//! - [`Node::run_cycle`]: fixed-rate loop on an absolute schedule with deadline accounting
//!   (missed slots by cause) in the heartbeat; ends in order on SIGINT/SIGTERM.
//!   [`realtime::try_fifo`] asks for `SCHED_FIFO`; the heartbeat says whether it was granted.
//!   [`HeartbeatMonitor`] and [`list_nodes`] give liveness.
//! - A process opening a service with another version of a message gets
//!   [`OpenError::IncompatibleVersion`] ("incompatible message version … uses
//!   pbt::ModuleState.v2, the service carries pbt::ModuleState.v1").
//! - [`introspect`]: `topics`, `echo`, `hz`, `nodes` as functions taking a writer.
//! - [`lockstep`]: runs in which the world process is every node's clock (`--lockstep`).
//! - [`bytes`]: ports of a message type named at run time that move samples as bytes (the
//!   recorder, the replay, the bridge's relays).
//! - [`say!`]: `eprintln!` in one write, so the lines of a launch's processes never interleave.
//!
//! ```no_run
//! use pbt_ipc::{Flow, CycleOptions, Node};
//! use pbt_msgs::{ModuleState, Namespace};
//! let ns = Namespace::new("demo")?;
//! let node = Node::new(&ns, "driver-2")?;
//! let state = node.publisher(&ns.module_state(2)?)?;
//! node.run_cycle(&CycleOptions::new(std::time::Duration::from_millis(1)), |_cycle| {
//!     state.publish(&ModuleState { module: 2, ..Default::default() })?;
//!     Ok::<_, pbt_ipc::SendError>(Flow::Continue)
//! })?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Files of an arm live in `/dev/shm` and in the arm's private root `/tmp/pbt-<uid>/<arm>/`
//! (0700; `$PBT_IPC_ROOT/<arm>/` when set), every one starting with
//! [`pbt_msgs::Namespace::domain`]; they disappear when the arm's last node leaves.
#![deny(missing_docs)]

pub mod args;
pub mod arm;
pub mod bytes;
mod cycle;
pub mod driver;
mod error;
mod health;
pub mod introspect;
pub mod lockstep;
mod node;
mod pubsub;
pub mod realtime;
mod rpc;
mod services;
mod signals;
pub mod stderr;
mod sweep;
pub mod wait;

pub use args::{ArmArgs, ArmArgsError, NamespaceArgError, NamespaceArgs};
pub use cycle::{
    Cycle, CycleOptions, CycleStats, CycleSummary, Flow, HeartbeatSender, SleepMode, StopReason,
};
pub use error::{
    error_chain, IntrospectError, Iox2Error, NodeError, OpenError, ReceiveError, RunError,
    SendError,
};
pub use health::process_alive;
pub use health::{HeartbeatMonitor, Liveness};
pub use node::{
    arm_root, cleanup_dead_nodes, domain_config, domain_prefix, host_tag, init_logging, list_nodes,
    CleanupReport, Node, NodeInfo, NodeLife, NodeOptions,
};
pub use pubsub::{Publisher, Received, SendReport, SeqStatus, Subscriber, SubscriberStats};
pub use rpc::{Client, Detached, IncomingRequest, PendingReply, Reply, Server};
pub use sweep::namespace_files;
pub use wait::WaitStrategy;

/// The iceoryx2 crate this layer is built on (same version for every user).
pub use iceoryx2;
