//! `pbt replay`: a recording published back into a namespace with its timing.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use pbt_ipc::{Node, NodeOptions};
use pbt_mcap::{McapError, Recording};
use pbt_msgs::Namespace;

use pbt_ipc::bytes::BytesOut;

use crate::TopicFilter;

/// How fast a replay goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// This many times the recorded speed (1.0: as recorded).
    Times(f64),
    /// As fast as the publishers take the samples.
    Max,
}

/// What to replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// The MCAP file.
    pub input: PathBuf,
    /// The topics sent. By default, everything but `heartbeat` and `lockstep/*` (a replayed
    /// heartbeat would show dead processes alive, replayed turns would drive a lockstep run).
    pub filter: TopicFilter,
    /// By default, this is [`Rate::Times`]`(1.0)`.
    pub rate: Rate,
    /// Start again at the end, until SIGINT/SIGTERM. By default, this is `false`.
    pub looped: bool,
    /// The replayer's node name. By default, this is `replay`.
    pub node_name: String,
}

/// The topics a replay leaves out unless asked for.
pub const NOT_REPLAYED: [&str; 2] = ["heartbeat", "lockstep/*"];

impl ReplayOptions {
    /// Replays `input` as recorded.
    pub fn new(input: impl Into<PathBuf>) -> Self {
        let exclude: Vec<String> = NOT_REPLAYED.iter().map(|s| s.to_string()).collect();
        Self {
            input: input.into(),
            filter: TopicFilter::new(&[], &exclude).unwrap_or_default(),
            rate: Rate::Times(1.0),
            looped: false,
            node_name: "replay".into(),
        }
    }
}

/// What a replay sent.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayReport {
    /// Samples published, per topic.
    pub published: BTreeMap<String, u64>,
    /// Passes through the file (more than one with `looped`).
    pub passes: u32,
    /// Wall time `[s]`.
    pub seconds: f64,
    /// The replayed samples' span in the recording (first to last log time) `[s]`.
    pub recorded_seconds: f64,
    /// True when SIGINT/SIGTERM ended it.
    pub interrupted: bool,
}

impl ReplayReport {
    /// Samples published over every topic.
    pub fn total(&self) -> u64 {
        self.published.values().sum()
    }
}

/// Why a replay failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The file could not be read.
    #[error(transparent)]
    File(#[from] McapError),
    /// The node or a publisher could not be created, or a sample not sent.
    #[error("{0}")]
    Ipc(String),
}

/// The publishers of a replay, opened on first use.
pub(crate) struct Sinks<'n> {
    node: &'n Node,
    ns: Namespace,
    open: BTreeMap<String, Box<dyn BytesOut>>,
}

impl<'n> Sinks<'n> {
    pub(crate) fn new(node: &'n Node) -> Self {
        Self {
            node,
            ns: node.namespace().clone(),
            open: BTreeMap::new(),
        }
    }

    /// Sends `bytes` on `topic` (relative to the arm) as a `type_name`.
    pub(crate) fn send(
        &mut self,
        topic: &str,
        type_name: &str,
        bytes: &[u8],
    ) -> Result<(), String> {
        if !self.open.contains_key(topic) {
            let service = self.ns.resolve(topic);
            let sink = pbt_ipc::bytes::publish(self.node, &service, type_name)
                .map_err(|e| format!("topic {topic}: {e}"))?;
            self.open.insert(topic.to_string(), sink);
        }
        self.open[topic]
            .send(bytes)
            .map_err(|e| format!("topic {topic}: {e}"))
    }
}

/// Publishes the samples of `opts.input` that `opts.filter` takes into `ns`, each with its
/// recorded header (sequence and stamp), at its recorded time after the first (scaled by the
/// rate); ends at the end of the file (or on SIGINT/SIGTERM with `looped`).
pub fn replay(
    ns: &Namespace,
    opts: &ReplayOptions,
    notice: &mut dyn FnMut(&str),
) -> Result<ReplayReport, ReplayError> {
    let recording = Recording::open(&opts.input)?;
    let node = Node::with_options(
        ns,
        &opts.node_name,
        NodeOptions {
            handle_signals: true,
            cleanup_dead_nodes: false,
        },
    )
    .map_err(|e| ReplayError::Ipc(e.to_string()))?;
    let mut sinks = Sinks::new(&node);
    let mut report = ReplayReport::default();
    let start = Instant::now();
    let mut span = (u64::MAX, 0u64);
    'passes: loop {
        report.passes += 1;
        let pass_start = Instant::now();
        let mut t0: Option<u64> = None;
        for s in recording.samples() {
            let s = s?;
            if !opts.filter.takes(&s.topic) {
                continue;
            }
            span = (span.0.min(s.log_time_ns), span.1.max(s.log_time_ns));
            if opts.rate == Rate::Max && node.shutdown_requested() {
                report.interrupted = true;
                break 'passes;
            }
            if let Rate::Times(rate) = opts.rate {
                let first = *t0.get_or_insert(s.log_time_ns);
                let due = Duration::from_secs_f64(
                    s.log_time_ns.saturating_sub(first) as f64 * 1e-9 / rate.max(1e-6),
                );
                let now = pass_start.elapsed();
                if due > now + Duration::from_micros(100) && !node.wait(due - now) {
                    report.interrupted = true;
                    break 'passes;
                }
            }
            if !report.published.contains_key(&s.topic) {
                notice(&format!("replaying {} ({})", s.topic, s.type_name));
            }
            sinks
                .send(&s.topic, &s.type_name, &s.data)
                .map_err(ReplayError::Ipc)?;
            *report.published.entry(s.topic.clone()).or_default() += 1;
        }
        if !opts.looped || node.shutdown_requested() {
            report.interrupted |= node.shutdown_requested();
            break;
        }
    }
    report.seconds = start.elapsed().as_secs_f64();
    report.recorded_seconds = span.1.saturating_sub(span.0) as f64 * 1e-9;
    Ok(report)
}
