//! Lockstep runs: the world process is the clock. It steps once per tick, then hands out the
//! tick's turns stage by stage (`pbt_msgs::STAGE_*`), each on its own `lockstep/turn/<stage>`,
//! and moves on only when every participant of the stage has reported its turn over on
//! `lockstep/done`. A participant's clock ([`pbt_model::clock::monotonic_ns`]) is the tick's
//! simulated time during its turn, so stamps, ages and timeouts are those of the simulation, not
//! of the machine: two runs with the same inputs publish the same samples bit for bit, however
//! loaded the machine is.
//!
//! A participant is any node whose loop runs through [`Node::run_cycle`] or
//! [`crate::arm::run_on_samples`] after [`Node::set_lockstep`]; the task runner of `pbt launch`
//! uses [`Participant`] directly. The world uses [`Coordinator`].

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use pbt_msgs::{FixedStr, LockstepDone, LockstepReport, LockstepTurn, LAST_STAGE};

use crate::error::{OpenError, ReceiveError, SendError};
use crate::node::Node;
use crate::pubsub::{Publisher, Subscriber};

/// Offset of every lockstep clock `[ns]`: tick t of period p reads `EPOCH_NS + t·p`, so that no
/// lockstep time is 0 (which [`pbt_model::clock::set_lockstep_ns`] reads as "no lockstep").
pub const EPOCH_NS: u64 = 1_000_000_000;

/// What went wrong in a lockstep run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LockstepError {
    /// A lockstep topic could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// A report or a turn could not be sent.
    #[error(transparent)]
    Send(#[from] SendError),
    /// A report or a turn could not be received.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
}

/// One turn: the tick and its simulated time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Turn {
    /// World step, from 1.
    pub tick: u64,
    /// The clock during the turn `[ns]`.
    pub sim_time_ns: u64,
}

/// What [`Participant::wait_turn`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Our turn: the process clock now reads its time.
    Turn(Turn),
    /// Nothing within the timeout (send a heartbeat, look again).
    Timeout,
    /// SIGINT/SIGTERM.
    Shutdown,
}

/// A process in the loop of a lockstep run: waits for its stage's turn, reports it over.
#[derive(Debug)]
pub struct Participant {
    turns: Subscriber<LockstepTurn>,
    reports: Publisher<LockstepDone>,
    name: FixedStr<48>,
    stage: u8,
    last_tick: u64,
    /// When the last join was sent, until the first turn of its stage is seen.
    joined_at: Option<Instant>,
}

/// How often a participant repeats its join while no turn has come: a join sent before the
/// coordinator subscribed is lost (the reports keep no history).
const REJOIN_EVERY: Duration = Duration::from_millis(250);

impl Participant {
    /// Joins the run as `node`'s name at `stage` (announces itself to the world).
    pub fn join(node: &Node, stage: u8) -> Result<Self, LockstepError> {
        let ns = node.namespace();
        let p = Self {
            turns: node.waking_subscriber(&ns.lockstep_turn(stage))?,
            reports: node.publisher(&ns.lockstep_done())?,
            name: FixedStr::new(node.name()),
            stage,
            last_tick: 0,
            joined_at: Some(Instant::now()),
        };
        p.report(LockstepReport::Join, 0)?;
        Ok(p)
    }

    fn report(&self, report: LockstepReport, tick: u64) -> Result<(), LockstepError> {
        self.reports.publish(&LockstepDone {
            tick,
            stage: self.stage,
            report: report as u8,
            participant: self.name,
            ..LockstepDone::default()
        })?;
        Ok(())
    }

    /// Waits up to `timeout` for the next turn of this stage; on [`Wait::Turn`] the process
    /// clock reads the turn's time until the next one.
    pub fn wait_turn(&mut self, node: &Node, timeout: Duration) -> Result<Wait, LockstepError> {
        let deadline = Instant::now() + timeout;
        loop {
            let turn = self.turns.latest_value()?;
            if turn.is_some() {
                self.joined_at = None;
            } else if self
                .joined_at
                .is_some_and(|at| at.elapsed() >= REJOIN_EVERY)
            {
                self.report(LockstepReport::Join, 0)?;
                self.joined_at = Some(Instant::now());
            }
            if let Some(t) = turn {
                if t.stage == self.stage && t.tick > self.last_tick {
                    self.last_tick = t.tick;
                    pbt_model::clock::set_lockstep_ns(t.sim_time_ns.max(1));
                    return Ok(Wait::Turn(Turn {
                        tick: t.tick,
                        sim_time_ns: t.sim_time_ns,
                    }));
                }
            }
            if node.shutdown_requested() {
                return Ok(Wait::Shutdown);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(Wait::Timeout);
            }
            self.turns
                .wait_for_sample((deadline - now).min(Duration::from_millis(50)))?;
        }
    }

    /// Reports the turn of `tick` over: the world moves on once the whole stage has.
    pub fn done(&self, tick: u64) -> Result<(), LockstepError> {
        self.report(LockstepReport::Done, tick)
    }
}

impl Drop for Participant {
    fn drop(&mut self) {
        let _ = self.report(LockstepReport::Leave, self.last_tick);
    }
}

/// One expected participant, as the world sees it.
#[derive(Debug, Clone, Default)]
struct Member {
    stage: Option<u8>,
    joined: bool,
    left: bool,
    done_tick: u64,
}

/// What [`Coordinator::run_stages`] ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stages {
    /// Every stage of the tick had its turn.
    Done,
    /// SIGINT/SIGTERM while waiting.
    Shutdown,
}

/// The world's side: knows who takes part, hands out the turns, waits for the reports.
#[derive(Debug)]
pub struct Coordinator {
    /// One per stage from 1: a turn wakes only its own stage's processes (one topic for all
    /// woke every participant at every stage, 24 wake-ups a tick for 6 useful ones).
    turns: Vec<Publisher<LockstepTurn>>,
    reports: Subscriber<LockstepDone>,
    members: BTreeMap<String, Member>,
    /// Names that asked to join without being expected: told once (they repeat their join
    /// until a turn of their stage comes, which for them is never).
    strangers: std::collections::BTreeSet<String>,
    tick: u64,
    /// How long a stage may take before [`Coordinator::run_stages`] names who it waits for.
    pub report_after: Duration,
}

impl Coordinator {
    /// The run of the participants named `expected` (node names).
    pub fn new(node: &Node, expected: &[String]) -> Result<Self, LockstepError> {
        let ns = node.namespace();
        Ok(Self {
            turns: (1..=LAST_STAGE)
                .map(|stage| node.publisher(&ns.lockstep_turn(stage)))
                .collect::<Result<_, _>>()?,
            reports: node.waking_subscriber(&ns.lockstep_done())?,
            members: expected
                .iter()
                .map(|n| (n.clone(), Member::default()))
                .collect(),
            strangers: Default::default(),
            tick: 0,
            report_after: Duration::from_secs(5),
        })
    }

    /// Takes every report; `notice` gets a line for what a user should know (a re-join, an
    /// unexpected participant, one that left).
    pub fn poll(&mut self, notice: &mut dyn FnMut(String)) -> Result<(), LockstepError> {
        while let Some(r) = self.reports.next()? {
            let r = *r.value();
            let holding = self.holding();
            let name = r.participant.as_str().to_string();
            let tick = self.tick;
            let Some(m) = self.members.get_mut(&name) else {
                if r.report() == Some(LockstepReport::Join) && self.strangers.insert(name.clone()) {
                    notice(format!(
                        "{name} asked to join, but it is not one of the run's participants: ignored"
                    ));
                }
                continue;
            };
            match r.report() {
                Some(LockstepReport::Join) => {
                    // A participant repeats its join until it sees a turn, so a repeat can
                    // arrive after the first tick began; only a new publisher's first join
                    // (sequence 1) is a restart.
                    let restarted = r.header.sequence <= 1;
                    if m.joined && tick > 0 && restarted {
                        notice(format!(
                            "{name} joined again at tick {tick} (restarted): it lost its turn, and this run is no longer reproducible"
                        ));
                        m.done_tick = tick;
                    }
                    m.joined = true;
                    m.left = false;
                    m.stage = Some(r.stage);
                }
                Some(LockstepReport::Done) => m.done_tick = m.done_tick.max(r.tick),
                Some(LockstepReport::Leave) => {
                    if !m.left && tick > 0 && !holding {
                        notice(format!(
                            "{name} left at tick {tick}: the clock holds (the run is over unless it joins again)"
                        ));
                    }
                    m.left = true;
                }
                None => {}
            }
        }
        Ok(())
    }

    /// The expected participants that have not joined yet.
    pub fn missing(&self) -> Vec<String> {
        self.members
            .iter()
            .filter(|(_, m)| !m.joined)
            .map(|(n, _)| n.clone())
            .collect()
    }

    /// True while a participant that joined has left: the caller then holds the clock (steps
    /// no more, gives no turn) until it is back, so that every run ends at the tick its task
    /// ended, whenever the processes are stopped.
    pub fn holding(&self) -> bool {
        self.members.values().any(|m| m.left)
    }

    /// Waits up to `timeout` for reports (sleeping on their wake-up).
    pub fn wait(&self, timeout: Duration) -> Result<(), LockstepError> {
        self.reports.wait_for_sample(timeout)?;
        Ok(())
    }

    /// Runs the turns of tick `tick` at simulated time `sim_time_ns`, stage after stage;
    /// `idle` runs every few milliseconds while a stage works (heartbeats, the link).
    pub fn run_stages(
        &mut self,
        node: &Node,
        tick: u64,
        sim_time_ns: u64,
        idle: &mut dyn FnMut() -> Result<(), Box<dyn std::error::Error + Send + Sync>>,
        notice: &mut dyn FnMut(String),
    ) -> Result<Stages, Box<dyn std::error::Error + Send + Sync>> {
        self.tick = tick;
        for stage in 1..=LAST_STAGE {
            let in_stage = |m: &Member| m.stage == Some(stage) && m.joined && !m.left;
            if !self.members.values().any(in_stage) {
                continue;
            }
            self.turns[usize::from(stage - 1)].publish_stamped(
                &LockstepTurn {
                    tick,
                    sim_time_ns,
                    stage,
                    ..LockstepTurn::default()
                },
                sim_time_ns,
            )?;
            let started = Instant::now();
            let mut told = started;
            loop {
                self.poll(notice)?;
                let waiting: Vec<&String> = self
                    .members
                    .iter()
                    .filter(|(_, m)| in_stage(m) && m.done_tick < tick)
                    .map(|(n, _)| n)
                    .collect();
                if waiting.is_empty() {
                    break;
                }
                if node.shutdown_requested() {
                    return Ok(Stages::Shutdown);
                }
                if told.elapsed() >= self.report_after {
                    notice(format!(
                        "tick {tick}: stage {stage} has waited {:.1} s for {}",
                        started.elapsed().as_secs_f64(),
                        waiting
                            .iter()
                            .map(|s| s.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ));
                    told = Instant::now();
                }
                self.wait(Duration::from_millis(5))?;
                idle()?;
            }
        }
        Ok(Stages::Done)
    }
}
