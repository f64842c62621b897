//! What the arm's computation processes (kinematics, dynamics, planner) share: reading the
//! modules' states into a joint vector, and the event-driven loop that wakes on new samples.

use crate::iceoryx2::prelude::CallbackProgression;
use crate::{CycleStats, Node, NodeError, OpenError, SendError, Subscriber};
use pbt_model::{ArmSpec, Mode, ModeString};
use pbt_msgs::{HostState, Message, ModuleState, Namespace, NodeRunState, Topic};
use std::time::{Duration, Instant};

/// The arm's measured joint state.
#[derive(Debug, Clone, PartialEq)]
pub struct JointState {
    /// Joint vector `[rad]`.
    pub q: Vec<f64>,
    /// Joint velocities `[rad/s]`.
    pub qd: Vec<f64>,
    /// Modes reported by the modules.
    pub modes: ModeString,
    /// `header.sequence` of each module state used.
    pub seqs: Vec<u64>,
}

/// The newest state of every module, turned into the joint vector of the kinematics.
#[derive(Debug, Clone)]
pub struct ArmState {
    /// Newest state per module (index = unit, 0-based); `None` until one arrived.
    pub modules: Vec<Option<ModuleState>>,
    /// Host-arm joints: the config's q0 until the host driver's first state.
    pub host_q: Vec<f64>,
    /// Host-arm joint velocities.
    pub host_qd: Vec<f64>,
    /// When the host driver's newest state was taken (its header stamp) `[ns]`; 0 before one.
    pub host_stamp_ns: u64,
}

impl ArmState {
    /// Nothing received yet.
    pub fn new(spec: &ArmSpec) -> Self {
        ArmState {
            modules: vec![None; spec.n_units()],
            host_q: spec.q0[..spec.host_dof()].to_vec(),
            host_qd: vec![0.0; spec.host_dof()],
            host_stamp_ns: 0,
        }
    }

    /// Takes the host arm's joints from its driver's state.
    pub fn set_host(&mut self, s: &HostState) {
        for (o, v) in self.host_q.iter_mut().zip(s.q()) {
            *o = *v;
        }
        for (o, v) in self.host_qd.iter_mut().zip(s.qd()) {
            *o = *v;
        }
        self.host_stamp_ns = s.header.stamp_ns;
    }

    /// Reads the newest host state from `sub`, when the arm has a host.
    pub fn update_host(
        &mut self,
        sub: Option<&Subscriber<HostState>>,
    ) -> Result<(), crate::ReceiveError> {
        if let Some(r) = sub.map(Subscriber::latest).transpose()?.flatten() {
            self.set_host(r.value());
        }
        Ok(())
    }

    /// q, q̇, the modes and the source sequence numbers, once every module reported.
    pub fn joint_state(&self) -> Option<JointState> {
        let mut q = self.host_q.clone();
        let mut qd = self.host_qd.clone();
        let mut modes = Vec::with_capacity(self.modules.len());
        let mut seqs = Vec::with_capacity(self.modules.len());
        for m in &self.modules {
            let s = m.as_ref()?;
            q.push(s.phi_rad);
            q.push(s.theta_rad);
            qd.push(s.phi_rate_rad_s);
            qd.push(s.theta_rate_rad_s);
            modes.push(s.mode().unwrap_or(Mode::Prismatic));
            seqs.push(s.header.sequence);
        }
        Some(JointState {
            q,
            qd,
            modes: ModeString::new(modes).ok()?,
            seqs,
        })
    }

    /// Newest stamp over the modules `[ns]`.
    pub fn newest_stamp_ns(&self) -> u64 {
        self.modules
            .iter()
            .flatten()
            .map(|s| s.header.stamp_ns)
            .max()
            .unwrap_or(0)
    }
}

/// Why the sample loop of a computation process could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum SampleLoopError {
    /// A module number has no topic name.
    #[error(transparent)]
    Name(#[from] pbt_msgs::NameError),
    /// A port could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The node's wait set could not be built.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// A subscriber's wake-up could not join the wait set.
    #[error("cannot attach a subscriber's wake-up to the wait set: {0:?}")]
    Attach(crate::iceoryx2::waitset::WaitSetAttachmentError),
    /// A heartbeat could not be sent.
    #[error(transparent)]
    Send(#[from] SendError),
    /// The lockstep turns failed.
    #[error("lockstep: {0}")]
    Lockstep(crate::lockstep::LockstepError),
}

/// Waking subscribers to every module's state.
pub fn module_state_subscribers(
    node: &Node,
    ns: &Namespace,
    n: usize,
) -> Result<Vec<Subscriber<ModuleState>>, SampleLoopError> {
    (1..=n)
        .map(|k| Ok(node.waking_subscriber(&ns.module_state(k)?)?))
        .collect()
}

/// A subscriber to the host arm's state, when `spec` has a host arm.
pub fn host_state_subscriber(
    node: &Node,
    ns: &Namespace,
    spec: &ArmSpec,
) -> Result<Option<Subscriber<HostState>>, SampleLoopError> {
    if spec.host.is_none() {
        return Ok(None);
    }
    Ok(Some(node.subscriber(&ns.host_state())?))
}

/// Waits until any of `triggers` has a sample (or `idle` passes), the node's
/// [`crate::WaitStrategy`] deciding how, then calls `step`; publishes heartbeats every 100 ms
/// with the step's run-time statistics; returns on SIGINT/SIGTERM.
pub fn run_on_samples<T: pbt_msgs::Message, E: From<SampleLoopError>>(
    node: &Node,
    triggers: &[Subscriber<T>],
    idle: Duration,
    mut step: impl FnMut() -> Result<bool, E>,
) -> Result<CycleStats, E> {
    let waitset = node.waitset().map_err(SampleLoopError::from)?;
    let mut guards = Vec::new();
    for s in triggers {
        if let Some(l) = s.listener() {
            guards.push(
                waitset
                    .attach_notification(l)
                    .map_err(SampleLoopError::Attach)?,
            );
        }
    }
    let mut hb = node.heartbeat_sender().map_err(SampleLoopError::from)?;
    let mut stats = CycleStats::new(Duration::from_millis(1));
    let beat = |hb: &mut crate::HeartbeatSender, state, stats: &CycleStats| {
        hb.send(state, stats).map_err(SampleLoopError::from)
    };
    beat(&mut hb, NodeRunState::Running, &stats)?;
    let mut next_hb = Instant::now() + Duration::from_millis(100);
    if let Some(stage) = node.lockstep() {
        // Lockstep: one step per turn, after the stages that feed this one.
        let mut turns =
            crate::lockstep::Participant::join(node, stage).map_err(SampleLoopError::Lockstep)?;
        loop {
            match turns
                .wait_turn(node, Duration::from_millis(100))
                .map_err(SampleLoopError::Lockstep)?
            {
                crate::lockstep::Wait::Turn(t) => {
                    let start = Instant::now();
                    if step()? {
                        stats.record(t.sim_time_ns, 0, start.elapsed().as_nanos() as u64);
                    }
                    turns.done(t.tick).map_err(SampleLoopError::Lockstep)?;
                }
                crate::lockstep::Wait::Timeout => {}
                crate::lockstep::Wait::Shutdown => break,
            }
            if Instant::now() >= next_hb {
                beat(&mut hb, NodeRunState::Running, &stats)?;
                next_hb = Instant::now() + Duration::from_millis(100);
            }
        }
        drop(turns);
        beat(&mut hb, NodeRunState::Stopping, &stats)?;
        drop(guards);
        return Ok(stats);
    }
    use crate::wait::{poll, Polled, WaitStrategy};
    loop {
        let sleep =
            |node: &Node| node.wait_events(&waitset, idle, |_| CallbackProgression::Continue);
        let awake = match node.wait_strategy() {
            WaitStrategy::Event => sleep(node),
            WaitStrategy::Spin => !matches!(poll(node, triggers, idle), Polled::Stop),
            WaitStrategy::Hybrid { spin } => match poll(node, triggers, spin) {
                Polled::Sample => true,
                Polled::Nothing => sleep(node),
                Polled::Stop => false,
            },
        };
        if !awake {
            break;
        }
        let start = pbt_msgs::monotonic_ns();
        if step()? {
            stats.record(start, 0, pbt_msgs::monotonic_ns().saturating_sub(start));
        }
        if Instant::now() >= next_hb {
            beat(&mut hb, NodeRunState::Running, &stats)?;
            next_hb += Duration::from_millis(100);
        }
    }
    beat(&mut hb, NodeRunState::Stopping, &stats)?;
    drop(guards);
    Ok(stats)
}

/// The topics every launch of `spec` has (module states and commands, kinematics, dynamics,
/// trajectory, heartbeat, events, and the host arm's when it has one) as (topic, service,
/// type name), for a recorder or a bridge to open before any process has sent on them.
pub fn arm_topics(ns: &Namespace, spec: &pbt_model::ArmSpec) -> Vec<(String, String, String)> {
    fn entry<T: Message>(ns: &Namespace, t: &Topic<T>) -> (String, String, String) {
        let service = t.name().to_string();
        let topic = ns.relative(&service).unwrap_or(&service).to_string();
        (topic, service, T::TYPE_NAME.to_string())
    }
    let mut out = Vec::new();
    for k in 1..=spec.n_units() {
        if let (Ok(s), Ok(c)) = (ns.module_state(k), ns.module_command(k)) {
            out.push(entry(ns, &s));
            out.push(entry(ns, &c));
        }
    }
    out.push(entry(ns, &ns.kinematics()));
    out.push(entry(ns, &ns.dynamics()));
    out.push(entry(ns, &ns.trajectory()));
    out.push(entry(ns, &ns.heartbeat()));
    out.push(entry(ns, &ns.events()));
    if spec.host.is_some() {
        out.push(entry(ns, &ns.host_state()));
        out.push(entry(ns, &ns.host_command()));
    }
    out
}
