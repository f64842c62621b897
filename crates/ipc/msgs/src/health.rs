//! Health messages: [`Heartbeat`] (one per node, periodic) and [`Event`] (things that happen once).

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{json, Value};

use crate::message::{json, message};
use crate::{qos, FixedStr, Header};

/// Buckets of [`Heartbeat::jitter_hist`].
pub const JITTER_BUCKETS: usize = 16;

/// Upper edges `[ns]` of the jitter buckets; bucket i counts cycles whose start was late by less
/// than `JITTER_BUCKET_EDGES_NS[i]` (and at least the previous edge); the last bucket is open.
pub const JITTER_BUCKET_EDGES_NS: [u64; JITTER_BUCKETS - 1] = [
    1_000, 2_000, 5_000, 10_000, 20_000, 50_000, 100_000, 200_000, 500_000, 1_000_000, 2_000_000,
    5_000_000, 10_000_000, 20_000_000, 50_000_000,
];

/// The bucket for a lateness of `jitter_ns`.
pub fn jitter_bucket(jitter_ns: u64) -> usize {
    JITTER_BUCKET_EDGES_NS
        .iter()
        .position(|&edge| jitter_ns < edge)
        .unwrap_or(JITTER_BUCKETS - 1)
}

/// Life-cycle state of a node, [`Heartbeat::state`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum NodeRunState {
    /// Setting up; not cycling yet.
    Starting = 0,
    /// Cycling normally.
    Running = 1,
    /// Cycling, but with a fault or missed deadlines.
    Degraded = 2,
    /// Shutting down in order (last heartbeat).
    Stopping = 3,
}

impl NodeRunState {
    /// Decodes a wire code; unknown codes read as [`NodeRunState::Degraded`].
    pub fn from_code(code: u8) -> Self {
        match code {
            0 => Self::Starting,
            1 => Self::Running,
            3 => Self::Stopping,
            _ => Self::Degraded,
        }
    }

    /// Lower-case name for logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Starting => "starting",
            Self::Running => "running",
            Self::Degraded => "degraded",
            Self::Stopping => "stopping",
        }
    }
}

/// Scheduling policy of the thread that sends a node's heartbeats (its cycle loop),
/// [`Heartbeat::rt_policy`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum RtPolicy {
    /// `SCHED_OTHER` (the default time-sharing policy).
    Other = 0,
    /// `SCHED_FIFO`.
    Fifo = 1,
    /// `SCHED_RR`.
    RoundRobin = 2,
    /// Anything else (`SCHED_BATCH`, `SCHED_IDLE`, `SCHED_DEADLINE`, or not known).
    Unknown = 255,
}

impl RtPolicy {
    /// Decodes a wire code; unknown codes read as [`RtPolicy::Unknown`].
    pub fn from_code(code: u8) -> Self {
        match code {
            0 => Self::Other,
            1 => Self::Fifo,
            2 => Self::RoundRobin,
            _ => Self::Unknown,
        }
    }

    /// Lower-case name for logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Other => "other",
            Self::Fifo => "fifo",
            Self::RoundRobin => "rr",
            Self::Unknown => "unknown",
        }
    }
}

message! {
    /// Liveness and cycle statistics of one node on `pbt/<arm>/heartbeat` (every node publishes
    /// there; the launcher watches it). Statistics are totals since the node started.
    ///
    /// v2 (after v1): missed slots split by cause ([`Heartbeat::missed_late_wakeup`],
    /// [`Heartbeat::missed_overrun`]) and the real-time scheduling of the loop thread.
    /// v3: how fresh each cycle's input was ([`Heartbeat::inputs_fresh`] and after it).
    pub struct Heartbeat = "pbt::Heartbeat.v3", qos = qos::HEARTBEAT;
    {
        /// Sequence and send time.
        pub header: Header,
        /// The node's name (also its iceoryx2 node name).
        pub node_name: FixedStr<48>,
        /// Process id.
        pub pid: u32,
        /// [`NodeRunState`] code.
        pub state: u8,
        /// Always zero.
        pub pad0: [u8; 3],
        /// Configured cycle period `[ns]`; 0 for nodes that only react to events.
        pub period_ns: u64,
        /// Mean measured period between cycle starts `[ns]`.
        pub measured_period_ns: u64,
        /// Cycles run.
        pub cycles: u64,
        /// Cycle slots skipped because a cycle ran past the next start.
        pub missed_cycles: u64,
        /// Cycles whose work took longer than the period.
        pub overruns: u64,
        /// Largest lateness of a cycle start `[ns]`.
        pub jitter_max_ns: u64,
        /// Mean lateness of a cycle start `[ns]`.
        pub jitter_mean_ns: u64,
        /// Longest cycle work `[ns]`.
        pub exec_max_ns: u64,
        /// Mean cycle work `[ns]`.
        pub exec_mean_ns: u64,
        /// Time since the node started `[ns]`.
        pub uptime_ns: u64,
        /// Lateness histogram, edges in [`JITTER_BUCKET_EDGES_NS`].
        pub jitter_hist: [u64; JITTER_BUCKETS],
        /// Missed slots that had begun before the loop thread woke up, although the previous
        /// cycle's work had ended in time (the thread was not running when its timer expired).
        pub missed_late_wakeup: u64,
        /// Missed slots that began while a cycle's work was running (the work ran past them).
        /// `missed_late_wakeup + missed_overrun == missed_cycles`.
        pub missed_overrun: u64,
        /// [`RtPolicy`] code of the loop thread, read when the heartbeat was sent.
        pub rt_policy: u8,
        /// Real-time priority in force (1–99 under `SCHED_FIFO`/`SCHED_RR`, 0 otherwise).
        pub rt_priority: u8,
        /// Priority the process asked for (`pbt_ipc::realtime::try_fifo`), 0 = none asked;
        /// the request is refused when `rt_errno` is not zero.
        pub rt_requested: u8,
        /// Always zero.
        pub pad1: u8,
        /// `errno` of the refused request (`EPERM` = 1), 0 when granted or none asked.
        pub rt_errno: u32,
        /// Cycles whose input from upstream was the freshest possible (a driver host: the
        /// feed-forward computed from the state it published the cycle before). The three
        /// `inputs_*` are 0 in a process that does not count them.
        pub inputs_fresh: u64,
        /// Cycles whose input was older than that (the fresh one did not come in time).
        pub inputs_older: u64,
        /// Cycles with no input that fit (stale, or for another mode).
        pub inputs_missing: u64,
    }
}

impl Default for Heartbeat {
    fn default() -> Self {
        Self {
            header: Header::default(),
            node_name: FixedStr::EMPTY,
            pid: 0,
            state: NodeRunState::Starting as u8,
            pad0: [0; 3],
            period_ns: 0,
            measured_period_ns: 0,
            cycles: 0,
            missed_cycles: 0,
            overruns: 0,
            jitter_max_ns: 0,
            jitter_mean_ns: 0,
            exec_max_ns: 0,
            exec_mean_ns: 0,
            uptime_ns: 0,
            jitter_hist: [0; JITTER_BUCKETS],
            missed_late_wakeup: 0,
            missed_overrun: 0,
            rt_policy: RtPolicy::Other as u8,
            rt_priority: 0,
            rt_requested: 0,
            pad1: 0,
            rt_errno: 0,
            inputs_fresh: 0,
            inputs_older: 0,
            inputs_missing: 0,
        }
    }
}

impl Heartbeat {
    /// The node's state.
    pub fn state(&self) -> NodeRunState {
        NodeRunState::from_code(self.state)
    }

    /// The scheduling policy of the loop thread.
    pub fn rt_policy(&self) -> RtPolicy {
        RtPolicy::from_code(self.rt_policy)
    }

    /// The share of cycles with the freshest input `[0, 1]`; `None` where none were counted.
    pub fn fresh_input_ratio(&self) -> Option<f64> {
        let all = self.inputs_fresh + self.inputs_older + self.inputs_missing;
        (all > 0).then(|| self.inputs_fresh as f64 / all as f64)
    }

    /// `Some(errno)` when the node asked for real-time scheduling and did not get it (for the
    /// launcher's "SCHED_FIFO not granted to driver-1 (EPERM)").
    pub fn rt_refused(&self) -> Option<u32> {
        (self.rt_errno != 0).then_some(self.rt_errno)
    }

    fn json_value(&self) -> Value {
        json!({
            "header": json::header(&self.header),
            "node_name": self.node_name.as_str(),
            "pid": self.pid,
            "state": self.state().name(),
            "period_ns": self.period_ns,
            "measured_period_ns": self.measured_period_ns,
            "cycles": self.cycles,
            "missed_cycles": self.missed_cycles,
            "overruns": self.overruns,
            "jitter_max_ns": self.jitter_max_ns,
            "jitter_mean_ns": self.jitter_mean_ns,
            "exec_max_ns": self.exec_max_ns,
            "exec_mean_ns": self.exec_mean_ns,
            "uptime_ns": self.uptime_ns,
            "jitter_hist": self.jitter_hist,
            "missed_late_wakeup": self.missed_late_wakeup,
            "missed_overrun": self.missed_overrun,
            "realtime": {
                "policy": self.rt_policy().name(),
                "priority": self.rt_priority,
                "requested": self.rt_requested,
                "errno": self.rt_errno,
            },
        })
    }
}

/// What an [`Event`] reports: [`Event::kind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum EventKind {
    /// Emergency stop triggered; every driver holds or disables.
    EStop = 1,
    /// Emergency stop released.
    EStopCleared = 2,
    /// A module finished a mode switch; `value` holds the new mode bits of the arm.
    ModeSwitchDone = 3,
    /// A node came back after a crash; `value` holds the new pid.
    NodeRestarted = 4,
    /// A driver plugin was swapped at run time.
    PluginSwapped = 5,
    /// A fault; `code` holds fault bits.
    Fault = 6,
    /// Anything else worth a log line.
    Info = 7,
}

impl EventKind {
    /// Decodes a wire code.
    pub fn from_code(code: u16) -> Option<Self> {
        Some(match code {
            1 => Self::EStop,
            2 => Self::EStopCleared,
            3 => Self::ModeSwitchDone,
            4 => Self::NodeRestarted,
            5 => Self::PluginSwapped,
            6 => Self::Fault,
            7 => Self::Info,
            _ => return None,
        })
    }

    /// Snake-case name for logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::EStop => "estop",
            Self::EStopCleared => "estop_cleared",
            Self::ModeSwitchDone => "mode_switch_done",
            Self::NodeRestarted => "node_restarted",
            Self::PluginSwapped => "plugin_swapped",
            Self::Fault => "fault",
            Self::Info => "info",
        }
    }
}

/// [`Event::code`] of an `Info` event from the executor: a trajectory started
/// ([`Event::value`] = trajectory id).
pub const CODE_TRAJECTORY_STARTED: u32 = 0x100;
/// [`Event::code`]: a trajectory finished; the text has the max tracking error.
pub const CODE_TRAJECTORY_DONE: u32 = 0x101;
/// [`Event::code`]: a trajectory was aborted; the text says why.
pub const CODE_TRAJECTORY_FAILED: u32 = 0x102;
/// [`Event::code`]: the gripper closed (value 1) or opened (value 0).
pub const CODE_GRIPPER: u32 = 0x110;

/// [`Event::severity`]: informational.
pub const SEVERITY_INFO: u8 = 0;
/// [`Event::severity`]: needs attention.
pub const SEVERITY_WARNING: u8 = 1;
/// [`Event::severity`]: motion stopped or unsafe.
pub const SEVERITY_CRITICAL: u8 = 2;

message! {
    /// A one-off occurrence on `pbt/<arm>/events` (lossless, any node may publish).
    pub struct Event = "pbt::Event.v1", qos = qos::EVENTS;
    {
        /// Sequence and time of the occurrence.
        pub header: Header,
        /// [`EventKind`] code.
        pub kind: u16,
        /// [`SEVERITY_INFO`], [`SEVERITY_WARNING`] or [`SEVERITY_CRITICAL`].
        pub severity: u8,
        /// Always zero.
        pub pad0: u8,
        /// Module number k concerned (1-based), 0 = the whole arm.
        pub module: u16,
        /// Always zero.
        pub pad1: u16,
        /// Kind-specific code (fault bits for [`EventKind::Fault`]).
        pub code: u32,
        /// Always zero.
        pub pad2: u32,
        /// Kind-specific value (see [`EventKind`]).
        pub value: i64,
        /// Name of the node that reports it.
        pub source: FixedStr<48>,
        /// Human-readable text.
        pub text: FixedStr<64>,
    }
}

impl Default for Event {
    fn default() -> Self {
        Self {
            header: Header::default(),
            kind: EventKind::Info as u16,
            severity: SEVERITY_INFO,
            pad0: 0,
            module: 0,
            pad1: 0,
            code: 0,
            pad2: 0,
            value: 0,
            source: FixedStr::EMPTY,
            text: FixedStr::EMPTY,
        }
    }
}

impl Event {
    /// An event of `kind` from `source` with `text`, other fields zero.
    pub fn new(kind: EventKind, source: &str, text: &str) -> Self {
        let severity = match kind {
            EventKind::EStop => SEVERITY_CRITICAL,
            EventKind::Fault | EventKind::NodeRestarted => SEVERITY_WARNING,
            _ => SEVERITY_INFO,
        };
        Self {
            kind: kind as u16,
            severity,
            source: FixedStr::new(source),
            text: FixedStr::new(text),
            ..Self::default()
        }
    }

    /// The kind, `None` for a code from a newer pbt.
    pub fn kind(&self) -> Option<EventKind> {
        EventKind::from_code(self.kind)
    }

    fn json_value(&self) -> Value {
        json!({
            "header": json::header(&self.header),
            "kind": self.kind().map_or("unknown", |k| k.name()),
            "severity": self.severity,
            "module": self.module,
            "code": self.code,
            "value": self.value,
            "source": self.source.as_str(),
            "text": self.text.as_str(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Message;

    #[test]
    fn jitter_buckets_cover_everything() {
        assert_eq!(jitter_bucket(0), 0);
        assert_eq!(jitter_bucket(999), 0);
        assert_eq!(jitter_bucket(1_000), 1);
        assert_eq!(jitter_bucket(49_999_999), JITTER_BUCKETS - 2);
        assert_eq!(jitter_bucket(u64::MAX), JITTER_BUCKETS - 1);
    }

    #[test]
    fn heartbeat_json_has_the_causes_and_the_scheduling() {
        let hb = Heartbeat {
            missed_cycles: 5,
            missed_late_wakeup: 3,
            missed_overrun: 2,
            rt_policy: RtPolicy::Other as u8,
            rt_requested: 50,
            rt_errno: 1,
            ..Heartbeat::default()
        };
        let j = hb.to_json();
        assert_eq!(j["missed_late_wakeup"], 3);
        assert_eq!(j["missed_overrun"], 2);
        assert_eq!(j["realtime"]["policy"], "other");
        assert_eq!(j["realtime"]["requested"], 50);
        assert_eq!(j["realtime"]["errno"], 1);
        assert_eq!(hb.rt_refused(), Some(1));
        let granted = Heartbeat {
            rt_policy: RtPolicy::Fifo as u8,
            rt_priority: 50,
            rt_requested: 50,
            ..Heartbeat::default()
        };
        assert_eq!(granted.rt_policy(), RtPolicy::Fifo);
        assert_eq!(granted.rt_refused(), None);
        assert_eq!(RtPolicy::from_code(7), RtPolicy::Unknown);
    }
}
