//! The IPC stream of an arm in a file: [`record`] subscribes to every topic of a namespace and
//! writes MCAP (`pbt-mcap`); [`replay`] publishes a recording back with its timing; [`rerun`]
//! replays a lockstep recording into the kinematics and dynamics processes as their clock and
//! compares what they publish with what they published then, bit for bit.
//!
//! `pbt record`, `pbt replay` and the launcher's `--record-ipc` (the `pbt-recorder` process)
//! are thin shells around these.
#![deny(missing_docs)]

pub mod cli;
mod filter;
mod record;
mod replay;
mod rerun;

pub use filter::{TopicFilter, TopicFilterError};
pub use pbt_ipc::arm::arm_topics;
pub use record::{record, RecordError, RecordOptions, RecordReport, TopicCount};
pub use replay::{replay, Rate, ReplayError, ReplayOptions, ReplayReport};
pub use rerun::{rerun, RerunError, RerunOptions, RerunReport, TopicMatch};
