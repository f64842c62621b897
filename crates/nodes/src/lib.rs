//! What the arm's computation processes share: their command line, reading the modules' states
//! into a joint vector, and the event-driven loop that wakes on new samples.
#![deny(missing_docs)]

use anyhow::{Context, Result};
use pbt_ipc::iceoryx2::prelude::CallbackProgression;
use pbt_ipc::{CycleStats, Node, Subscriber};
use pbt_model::{ArmSpec, Mode, ModeString};
use pbt_msgs::{ModuleState, Namespace, NodeRunState};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The command line every arm process takes.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// Arm config (TOML).
    #[arg(long, short = 'c')]
    pub config: PathBuf,
    /// IPC namespace. By default, the arm's name.
    #[arg(long)]
    pub namespace: Option<String>,
}

impl NodeArgs {
    /// The arm and its namespace.
    pub fn load(&self) -> Result<(ArmSpec, Namespace)> {
        let spec = pbt_model::load(&self.config)?;
        let ns = Namespace::for_arm(self.namespace.as_deref().unwrap_or(&spec.name))
            .context("namespace")?;
        Ok((spec, ns))
    }
}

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
    /// Host-arm joints (held at the config's q0: no host driver yet).
    pub host_q: Vec<f64>,
}

impl ArmState {
    /// Nothing received yet.
    pub fn new(spec: &ArmSpec) -> Self {
        ArmState {
            modules: vec![None; spec.n_units()],
            host_q: spec.q0[..spec.host_dof()].to_vec(),
        }
    }

    /// q, q̇, the modes and the source sequence numbers, once every module reported.
    pub fn joint_state(&self) -> Option<JointState> {
        let mut q = self.host_q.clone();
        let mut qd = vec![0.0; q.len()];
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

/// Waking subscribers to every module's state.
pub fn module_state_subscribers(
    node: &Node,
    ns: &Namespace,
    n: usize,
) -> Result<Vec<Subscriber<ModuleState>>> {
    (1..=n)
        .map(|k| Ok(node.waking_subscriber(&ns.module_state(k)?)?))
        .collect()
}

/// Sleeps until any of `triggers` has a sample (or `idle` passes), then calls `step`; publishes
/// heartbeats every 100 ms with the step's run-time statistics; returns on SIGINT/SIGTERM.
pub fn run_on_samples<T: pbt_msgs::Message>(
    node: &Node,
    triggers: &[Subscriber<T>],
    idle: Duration,
    mut step: impl FnMut() -> Result<bool>,
) -> Result<CycleStats> {
    let waitset = node.waitset()?;
    let mut guards = Vec::new();
    for s in triggers {
        if let Some(l) = s.listener() {
            guards.push(
                waitset
                    .attach_notification(l)
                    .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?,
            );
        }
    }
    let mut hb = node.heartbeat_sender()?;
    let mut stats = CycleStats::new(Duration::from_millis(1));
    hb.send(NodeRunState::Running, &stats)?;
    let mut next_hb = Instant::now() + Duration::from_millis(100);
    loop {
        let awake = node.wait_events(&waitset, idle, |_| CallbackProgression::Continue);
        if !awake {
            break;
        }
        let start = pbt_msgs::monotonic_ns();
        if step()? {
            stats.record(start, 0, pbt_msgs::monotonic_ns().saturating_sub(start));
        }
        if Instant::now() >= next_hb {
            hb.send(NodeRunState::Running, &stats)?;
            next_hb += Duration::from_millis(100);
        }
    }
    hb.send(NodeRunState::Stopping, &stats)?;
    drop(guards);
    Ok(stats)
}
