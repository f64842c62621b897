//! The rerun logger process of pbt: subscribes to every topic of one arm over pbt-ipc and
//! records the arm in 3D, every time series and the events into a `.rrd` file and/or a live
//! rerun viewer.
//!
//! - [`run::run`] is the process: a receiving thread drains iceoryx2 every 2 ms into a
//!   bounded queue (full queue: the sample is dropped and counted, a publisher is never
//!   blocked), a writer thread turns samples into rerun rows ([`recorder::Recorder`]) and hands
//!   them over in columns (`send_columns`) every flush interval.
//! - Time series at the samples' full rate; the 3D arm decimated by the samples' own time
//!   ([`geometry::Geometry`], 50 Hz by default); static geometry logged once, transforms per
//!   step. Two timelines: `stamp` (the samples' monotonic time) and `seq` (their sequence
//!   numbers) — never the logger's clock, except for the logger's own counters.
//! - [`entity`] lists every entity path; [`sink`] opens files and viewers with the checks that
//!   make an absent viewer a clear error.
//!
//! The only crate of the workspace that depends on rerun (`tools/check-layers`).
#![deny(missing_docs)]

pub mod blueprint;
pub mod columns;
pub mod entity;
mod error;
pub mod geometry;
pub mod receiver;
pub mod recorder;
pub mod run;
pub mod scene;
pub mod sink;
pub mod stats;
pub mod world;

pub use error::{LogError, SinkError, SubscribeError};
