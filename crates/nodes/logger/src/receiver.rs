//! The IPC side: one subscriber per topic of the arm, drained every poll into a bounded queue.
//!
//! This runs on its own thread and does nothing but copy samples, so that a slow rerun sink
//! never makes the logger miss samples in iceoryx2's small per-subscriber buffers. When the
//! queue is full the sample is dropped and counted ([`Counters`]): publishers are never blocked
//! (iceoryx2 overwrites or discards on their side, see `pbt_msgs::qos`).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::sync::Arc;

use pbt_ipc::{Node, ReceiveError, SeqStatus, Subscriber};

use crate::error::SubscribeError;
use pbt_msgs::{
    ArmKinematics, DynamicsOutput, Event, Heartbeat, Message, ModuleCommand, ModuleState,
    Namespace, TrajectorySegment, WorldState,
};

/// Which topic a sample came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Source {
    /// `module/<k>/state`.
    State(u8),
    /// `module/<k>/command`.
    Command(u8),
    /// `kinematics`.
    Kinematics,
    /// `dynamics`.
    Dynamics,
    /// `heartbeat`.
    Heartbeat,
    /// `events`.
    Events,
    /// `trajectory` (segments the executor is given).
    Trajectory,
    /// `world/state` (the simulated world, latest value: the newest of each poll).
    World,
}

impl Source {
    /// The topic relative to the arm (`module/2/state`).
    pub fn topic(self) -> String {
        match self {
            Source::State(k) => format!("module/{k}/state"),
            Source::Command(k) => format!("module/{k}/command"),
            Source::Kinematics => "kinematics".into(),
            Source::Dynamics => "dynamics".into(),
            Source::Heartbeat => "heartbeat".into(),
            Source::Events => "events".into(),
            Source::Trajectory => "trajectory".into(),
            Source::World => "world/state".into(),
        }
    }

    fn kind(self) -> usize {
        match self {
            Source::State(_) => 0,
            Source::Command(_) => 1,
            Source::Kinematics => 2,
            Source::Dynamics => 3,
            Source::Heartbeat => 4,
            Source::Events => 5,
            Source::Trajectory => 6,
            Source::World => 7,
        }
    }
}

/// A copied sample with how it followed its publisher's previous one.
///
/// States (the 1 kHz traffic) travel by value, so the hot path allocates nothing; the queue's
/// memory is fixed at `capacity × size_of::<Sample>()` (≈ 330 B per slot).
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum Sample {
    /// A module state.
    State(u8, ModuleState, SeqStatus),
    /// A module command.
    Command(u8, ModuleCommand, SeqStatus),
    /// The arm's kinematics.
    Kinematics(Box<ArmKinematics>, SeqStatus),
    /// The arm's dynamics.
    Dynamics(Box<DynamicsOutput>, SeqStatus),
    /// A heartbeat of any node.
    Heartbeat(Box<Heartbeat>, SeqStatus),
    /// An event of any node.
    Event(Box<Event>, SeqStatus),
    /// A segment of a planned trajectory.
    Trajectory(Box<TrajectorySegment>, SeqStatus),
    /// The simulated world after a step.
    World(Box<WorldState>, SeqStatus),
}

impl Sample {
    /// The topic it came from.
    pub fn source(&self) -> Source {
        match self {
            Sample::State(k, ..) => Source::State(*k),
            Sample::Command(k, ..) => Source::Command(*k),
            Sample::Kinematics(..) => Source::Kinematics,
            Sample::Dynamics(..) => Source::Dynamics,
            Sample::Heartbeat(..) => Source::Heartbeat,
            Sample::Event(..) => Source::Events,
            Sample::Trajectory(..) => Source::Trajectory,
            Sample::World(..) => Source::World,
        }
    }

    /// The sample's header.
    pub fn header(&self) -> &pbt_msgs::Header {
        match self {
            Sample::State(_, s, _) => s.header(),
            Sample::Command(_, c, _) => c.header(),
            Sample::Kinematics(k, _) => k.header(),
            Sample::Dynamics(d, _) => d.header(),
            Sample::Heartbeat(h, _) => h.header(),
            Sample::Event(e, _) => e.header(),
            Sample::Trajectory(t, _) => t.header(),
            Sample::World(w, _) => w.header(),
        }
    }
}

/// Kinds of topic in [`Counters`].
pub const KINDS: [&str; 8] = [
    "state",
    "command",
    "kinematics",
    "dynamics",
    "heartbeat",
    "events",
    "trajectory",
    "world",
];

/// Counters shared between the receiving thread and the writer.
#[derive(Debug, Default)]
pub struct Counters {
    /// Samples taken from iceoryx2, per kind of topic.
    pub received: [AtomicU64; 8],
    /// Samples dropped because the queue to the writer was full, per kind.
    pub dropped: [AtomicU64; 8],
    /// Samples the writer has taken from the queue.
    pub dequeued: AtomicU64,
    /// Polls of all subscribers.
    pub polls: AtomicU64,
}

impl Counters {
    /// Total over kinds of `received`.
    pub fn received_total(&self) -> u64 {
        self.received
            .iter()
            .map(|c| c.load(Ordering::Relaxed))
            .sum()
    }

    /// Total over kinds of `dropped`.
    pub fn dropped_total(&self) -> u64 {
        self.dropped.iter().map(|c| c.load(Ordering::Relaxed)).sum()
    }

    /// Samples in the queue right now (sent, not yet taken).
    pub fn queued(&self) -> u64 {
        (self.received_total() - self.dropped_total())
            .saturating_sub(self.dequeued.load(Ordering::Relaxed))
    }
}

/// Every subscriber of one arm.
pub struct Receiver {
    states: Vec<Subscriber<ModuleState>>,
    commands: Vec<Subscriber<ModuleCommand>>,
    kinematics: Subscriber<ArmKinematics>,
    dynamics: Subscriber<DynamicsOutput>,
    heartbeat: Subscriber<Heartbeat>,
    events: Subscriber<Event>,
    trajectory: Subscriber<TrajectorySegment>,
    world: Subscriber<WorldState>,
    counters: Arc<Counters>,
    disconnected: bool,
}

impl std::fmt::Debug for Receiver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Receiver")
            .field("modules", &self.states.len())
            .finish_non_exhaustive()
    }
}

impl Receiver {
    /// Subscribes to the states and commands of modules 1..=`modules` and to the arm's
    /// kinematics, dynamics, heartbeat and events.
    pub fn open(
        node: &Node,
        ns: &Namespace,
        modules: usize,
        counters: Arc<Counters>,
    ) -> Result<Self, SubscribeError> {
        let mut states = Vec::with_capacity(modules);
        let mut commands = Vec::with_capacity(modules);
        for k in 1..=modules {
            states.push(node.stream_subscriber(&ns.module_state(k)?, false)?);
            commands.push(node.stream_subscriber(&ns.module_command(k)?, false)?);
        }
        Ok(Self {
            states,
            commands,
            kinematics: node.stream_subscriber(&ns.kinematics(), false)?,
            dynamics: node.stream_subscriber(&ns.dynamics(), false)?,
            heartbeat: node.stream_subscriber(&ns.heartbeat(), false)?,
            events: node.stream_subscriber(&ns.events(), false)?,
            trajectory: node.stream_subscriber(&ns.trajectory(), false)?,
            world: node.stream_subscriber(&ns.world_state(), false)?,
            counters,
            disconnected: false,
        })
    }

    /// Topics subscribed to.
    pub fn topics(&self) -> usize {
        2 * self.states.len() + 6
    }

    /// True once the writer went away (the queue's receiving end was dropped).
    pub fn writer_gone(&self) -> bool {
        self.disconnected
    }

    /// Takes every waiting sample of every topic into the queue; returns how many were taken.
    pub fn poll(&mut self, tx: &SyncSender<Sample>) -> Result<usize, ReceiveError> {
        let mut n = 0;
        for (i, sub) in self.states.iter_mut().enumerate() {
            let k = (i + 1) as u8;
            n += drain(sub, tx, &self.counters, &mut self.disconnected, |v, st| {
                Sample::State(k, *v, st)
            })?;
        }
        for (i, sub) in self.commands.iter_mut().enumerate() {
            let k = (i + 1) as u8;
            n += drain(sub, tx, &self.counters, &mut self.disconnected, |v, st| {
                Sample::Command(k, *v, st)
            })?;
        }
        n += drain(
            &mut self.kinematics,
            tx,
            &self.counters,
            &mut self.disconnected,
            |v, st| Sample::Kinematics(Box::new(*v), st),
        )?;
        n += drain(
            &mut self.dynamics,
            tx,
            &self.counters,
            &mut self.disconnected,
            |v, st| Sample::Dynamics(Box::new(*v), st),
        )?;
        n += drain(
            &mut self.heartbeat,
            tx,
            &self.counters,
            &mut self.disconnected,
            |v, st| Sample::Heartbeat(Box::new(*v), st),
        )?;
        n += drain(
            &mut self.events,
            tx,
            &self.counters,
            &mut self.disconnected,
            |v, st| Sample::Event(Box::new(*v), st),
        )?;
        n += drain(
            &mut self.trajectory,
            tx,
            &self.counters,
            &mut self.disconnected,
            |v, st| Sample::Trajectory(Box::new(*v), st),
        )?;
        n += drain(
            &mut self.world,
            tx,
            &self.counters,
            &mut self.disconnected,
            |v, st| Sample::World(Box::new(*v), st),
        )?;
        self.counters.polls.fetch_add(1, Ordering::Relaxed);
        Ok(n)
    }
}

fn drain<T: Message>(
    sub: &mut Subscriber<T>,
    tx: &SyncSender<Sample>,
    counters: &Counters,
    disconnected: &mut bool,
    wrap: impl Fn(&T, SeqStatus) -> Sample,
) -> Result<usize, ReceiveError> {
    let mut n = 0;
    while let Some(r) = sub.next()? {
        let sample = wrap(r.value(), r.status());
        drop(r);
        let kind = sample.source().kind();
        counters.received[kind].fetch_add(1, Ordering::Relaxed);
        match tx.try_send(sample) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                counters.dropped[kind].fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Disconnected(_)) => {
                counters.dropped[kind].fetch_add(1, Ordering::Relaxed);
                *disconnected = true;
            }
        }
        n += 1;
    }
    Ok(n)
}

/// The names of the topics of an arm the logger reads, for messages.
pub fn topic_names(ns: &Namespace, modules: usize) -> Vec<String> {
    let mut v: Vec<String> = (1..=modules)
        .flat_map(|k| {
            [
                ns.resolve(&Source::State(k as u8).topic()),
                ns.resolve(&Source::Command(k as u8).topic()),
            ]
        })
        .collect();
    for t in [
        ns.kinematics().name().to_string(),
        ns.dynamics().name().to_string(),
        ns.heartbeat().name().to_string(),
        ns.events().name().to_string(),
        ns.trajectory().name().to_string(),
        ns.world_state().name().to_string(),
    ] {
        v.push(t);
    }
    v
}
