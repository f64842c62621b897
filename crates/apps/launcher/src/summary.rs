//! What a launch reports at its end.

use std::path::PathBuf;
use std::time::Duration;

/// Per process, what happened.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessSummary {
    /// Name.
    pub name: String,
    /// Times restarted.
    pub restarts: u32,
    /// Cycles and missed cycles from its last heartbeat.
    pub cycles: u64,
    /// Missed cycles from its last heartbeat.
    pub missed_cycles: u64,
    /// Of those, slots missed because the loop woke up late.
    pub missed_late_wakeup: u64,
    /// Of those, slots missed because the work ran past them.
    pub missed_overrun: u64,
    /// Scheduling of its loop thread (`fifo 50`, `other`), from its last heartbeat.
    pub scheduling: String,
    /// Share of its cycles whose input was the freshest possible (a driver host: the
    /// feed-forward from its previous state), from its last heartbeat; `None` where not counted.
    pub fresh_inputs: Option<f64>,
    /// SCHED_FIFO was asked for and refused, with the errno's name.
    pub rt_refused: Option<String>,
    /// How it ended.
    pub ended: String,
}

/// The result of a launch.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Wall time from start to the end of shutdown.
    pub elapsed: Duration,
    /// Per process.
    pub processes: Vec<ProcessSummary>,
    /// Shared-memory files of the namespace left after shutdown (should be none).
    pub leftover_files: Vec<PathBuf>,
}
