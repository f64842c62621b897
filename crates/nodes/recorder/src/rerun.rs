//! Deterministic re-run of the pure nodes: a lockstep recording's inputs, tick by tick, into
//! the kinematics and dynamics processes, with this process as their clock.
//!
//! In a lockstep run every sample of a tick carries the tick's simulated time, and the
//! recorder (the last stage) took them all at that tick. The re-run hands out the same ticks:
//! before the kinematics' turn of tick t it publishes what the world and the drivers published
//! in tick t (module, host, world and gripper states) and what the later stages published in
//! tick t − 1 (commands, trajectories, events), each with its recorded header (and before
//! tick 1, what the recorder took before the first turn); then it gives
//! the kinematics and dynamics their turns and takes what they publish. Same inputs in the same
//! order at the same clock: the outputs must be the recorded ones, bit for bit.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use pbt_ipc::lockstep::{Coordinator, Stages, EPOCH_NS};
use pbt_ipc::{Node, NodeOptions};
use pbt_mcap::{McapError, Recording};
use pbt_msgs::{visit_type, LockstepTurn, Message, Namespace, TypeVisitor, STAGE_RECORDER};

use crate::replay::{Sinks, NOT_REPLAYED};
use crate::TopicFilter;
use pbt_ipc::bytes::BytesIn;

/// Topics published before the kinematics' turn (by the world and the drivers).
const EARLY: [&str; 4] = [
    "module/*/state",
    "host/state",
    "world/state",
    "gripper/state",
];

/// What to re-run.
#[derive(Debug, Clone)]
pub struct RerunOptions {
    /// A recording of a lockstep run (`pbt launch --lockstep --record-ipc …`).
    pub input: PathBuf,
    /// The node names taking part (they must join the namespace's lockstep run). By default,
    /// `kinematics` and `dynamics`.
    pub participants: Vec<String>,
    /// The topics they publish: compared with the recording, never replayed. By default,
    /// `kinematics` and `dynamics`.
    pub outputs: Vec<String>,
    /// How long the participants may take to join. By default, this is 60 s.
    pub join_timeout: Duration,
}

impl RerunOptions {
    /// The kinematics and dynamics processes on `input`.
    pub fn new(input: impl Into<PathBuf>) -> Self {
        Self {
            input: input.into(),
            participants: vec!["kinematics".into(), "dynamics".into()],
            outputs: vec!["kinematics".into(), "dynamics".into()],
            join_timeout: Duration::from_secs(60),
        }
    }
}

/// How one output topic compared.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicMatch {
    /// The topic.
    pub topic: String,
    /// Samples in the recording.
    pub recorded: u64,
    /// Samples the re-run published.
    pub rerun: u64,
    /// Recorded samples the re-run published bit for bit (same sequence number, same bytes).
    pub identical: u64,
    /// The first sequence number whose bytes differ or that is missing, with the first
    /// differing field.
    pub first_difference: Option<String>,
}

/// The end of a re-run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RerunReport {
    /// Ticks handed out.
    pub ticks: u64,
    /// Input samples published.
    pub inputs: u64,
    /// Per output topic.
    pub topics: Vec<TopicMatch>,
    /// Wall time `[s]`.
    pub seconds: f64,
}

impl RerunReport {
    /// True when every recorded output came back bit for bit and nothing else was published.
    pub fn identical(&self) -> bool {
        !self.topics.is_empty()
            && self
                .topics
                .iter()
                .all(|t| t.recorded > 0 && t.identical == t.recorded && t.rerun == t.recorded)
    }
}

/// Why a re-run could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RerunError {
    /// The file could not be read.
    #[error(transparent)]
    File(#[from] McapError),
    /// Not a recording of a lockstep run taken by a lockstep recorder.
    #[error("{path}: {why}")]
    NotLockstep {
        /// The file.
        path: String,
        /// What is missing.
        why: String,
    },
    /// A participant did not join, or the IPC failed.
    #[error("{0}")]
    Ipc(String),
    /// SIGINT/SIGTERM.
    #[error("interrupted at tick {0}")]
    Interrupted(u64),
}

fn ipc(e: impl std::fmt::Display) -> RerunError {
    RerunError::Ipc(e.to_string())
}

/// An output topic: its name, its subscriber and what the re-run published on it.
type Output = (String, Box<dyn BytesIn>, Vec<Vec<u8>>);

struct Input {
    topic: String,
    type_name: String,
    bytes: Vec<u8>,
    early: bool,
}

/// The first field whose bytes differ between two samples of `type_name`.
fn first_field(type_name: &str, a: &[u8], b: &[u8]) -> String {
    struct Fields;
    impl TypeVisitor for Fields {
        type Output = &'static [pbt_msgs::FieldLayout];
        fn visit<T: Message>(self) -> Self::Output {
            T::fields()
        }
    }
    let fields = visit_type(type_name, Fields).unwrap_or(&[]);
    fields
        .iter()
        .find(|f| a.get(f.offset..f.offset + f.size) != b.get(f.offset..f.offset + f.size))
        .map_or("length".to_string(), |f| f.name.to_string())
}

/// Re-runs the participants of `ns` (started with `--lockstep` in that namespace, no world)
/// on the inputs of `opts.input` and compares their outputs with the recorded ones.
pub fn rerun(
    ns: &Namespace,
    opts: &RerunOptions,
    notice: &mut dyn FnMut(&str),
) -> Result<RerunReport, RerunError> {
    let started = Instant::now();
    let recording = Recording::open(&opts.input)?;
    let path = opts.input.display().to_string();
    let outputs = TopicFilter::new(&opts.outputs, &[]).map_err(ipc)?;
    let skipped: Vec<String> = NOT_REPLAYED.iter().map(|s| s.to_string()).collect();
    let inputs_filter = TopicFilter::new(&[], &skipped).map_err(ipc)?;
    let early = TopicFilter::new(&EARLY.map(String::from), &[]).map_err(ipc)?;
    // Ticks (from the recorder's own turns), inputs by the tick that took them, and the
    // recorded outputs.
    let mut ticks: BTreeMap<u64, u64> = BTreeMap::new();
    let recorder_turns = format!("lockstep/turn/{STAGE_RECORDER}");
    let mut by_time: BTreeMap<u64, Vec<Input>> = BTreeMap::new();
    let mut recorded: BTreeMap<String, (String, Vec<Vec<u8>>)> = BTreeMap::new();
    for s in recording.samples() {
        let s = s?;
        // `lockstep/turn/<stage>` (recordings before the turns had a topic per stage: one
        // `lockstep/turn` of every stage).
        if s.topic == recorder_turns || s.topic == "lockstep/turn" {
            let t: LockstepTurn = s.decode()?;
            if t.stage == STAGE_RECORDER {
                ticks.insert(t.tick, t.sim_time_ns);
            }
        } else if outputs.takes(&s.topic) {
            let e = recorded
                .entry(s.topic.clone())
                .or_insert_with(|| (s.type_name.clone(), Vec::new()));
            e.1.push(s.data.to_vec());
        } else if inputs_filter.takes(&s.topic) {
            by_time.entry(s.log_time_ns).or_default().push(Input {
                early: early.takes(&s.topic),
                topic: s.topic,
                type_name: s.type_name,
                bytes: s.data.into_owned(),
            });
        }
    }
    if ticks.is_empty() {
        return Err(RerunError::NotLockstep {
            path,
            why: "no lockstep turns of a recorder: record a lockstep run (`pbt launch --lockstep --record-ipc FILE`, or `pbt record --lockstep` among the run's participants)".into(),
        });
    }
    for o in &opts.outputs {
        if !recorded
            .keys()
            .any(|t| glob::Pattern::new(o).is_ok_and(|p| p.matches(t)))
        {
            return Err(RerunError::NotLockstep {
                path,
                why: format!("no samples of the output topic {o}"),
            });
        }
    }
    let node = Node::with_options(
        ns,
        "rerun",
        NodeOptions {
            handle_signals: true,
            cleanup_dead_nodes: false,
        },
    )
    .map_err(ipc)?;
    let mut collect: Vec<Output> = Vec::new();
    for (topic, (type_name, _)) in &recorded {
        let service = ns.resolve(topic);
        let c = pbt_ipc::bytes::subscribe(&node, &service, type_name).map_err(ipc)?;
        collect.push((topic.clone(), c, Vec::new()));
    }
    let mut coordinator = Coordinator::new(&node, &opts.participants).map_err(ipc)?;
    let mut say = |s: String| notice(&s);
    let joined = Instant::now();
    loop {
        coordinator.poll(&mut say).map_err(ipc)?;
        let missing = coordinator.missing();
        if missing.is_empty() {
            break;
        }
        if joined.elapsed() > opts.join_timeout {
            return Err(ipc(format!(
                "{} did not join the lockstep run of {} within {:.0} s",
                missing.join(", "),
                ns.arm(),
                opts.join_timeout.as_secs_f64()
            )));
        }
        if node.shutdown_requested() {
            return Err(RerunError::Interrupted(0));
        }
        coordinator.wait(Duration::from_millis(20)).map_err(ipc)?;
    }
    say(format!(
        "{} joined; re-running {} ticks",
        opts.participants.join(", "),
        ticks.len()
    ));
    let mut sinks = Sinks::new(&node);
    let mut report = RerunReport::default();
    // What the recorder took before the first turn (logged at the epoch, tick 0) goes first.
    for i in by_time.get(&EPOCH_NS).into_iter().flatten() {
        sinks.send(&i.topic, &i.type_name, &i.bytes).map_err(ipc)?;
        report.inputs += 1;
    }
    let mut previous: Option<u64> = None;
    let empty = Vec::new();
    for (&tick, &time) in &ticks {
        let late = previous.and_then(|p| by_time.get(&p)).unwrap_or(&empty);
        let now = by_time.get(&time).unwrap_or(&empty);
        let due = late
            .iter()
            .filter(|i| !i.early)
            .chain(now.iter().filter(|i| i.early));
        for i in due {
            sinks.send(&i.topic, &i.type_name, &i.bytes).map_err(ipc)?;
            report.inputs += 1;
        }
        let mut idle = || Ok(());
        match coordinator
            .run_stages(&node, tick, time, &mut idle, &mut say)
            .map_err(ipc)?
        {
            Stages::Done => {}
            Stages::Shutdown => return Err(RerunError::Interrupted(tick)),
        }
        for (_, c, got) in collect.iter_mut() {
            c.drain(&mut |bytes, _| {
                got.push(bytes.to_vec());
                Ok(())
            })
            .map_err(ipc)?;
        }
        report.ticks += 1;
        previous = Some(time);
    }
    for (topic, _, got) in &collect {
        let (type_name, want) = &recorded[topic];
        let seq = |b: &[u8]| pbt_msgs::Header::from_bytes(b).map_or(0, |h| h.sequence);
        let by_seq: BTreeMap<u64, &Vec<u8>> = got.iter().map(|b| (seq(b), b)).collect();
        let mut m = TopicMatch {
            topic: topic.clone(),
            recorded: want.len() as u64,
            rerun: got.len() as u64,
            ..TopicMatch::default()
        };
        for w in want {
            match by_seq.get(&seq(w)) {
                Some(g) if g.as_slice() == w.as_slice() => m.identical += 1,
                Some(g) => {
                    m.first_difference.get_or_insert_with(|| {
                        format!(
                            "sequence {}: field {}",
                            seq(w),
                            first_field(type_name, w, g)
                        )
                    });
                }
                None => {
                    m.first_difference
                        .get_or_insert_with(|| format!("sequence {}: not published", seq(w)));
                }
            }
        }
        report.topics.push(m);
    }
    report.seconds = started.elapsed().as_secs_f64();
    Ok(report)
}
