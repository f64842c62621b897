//! Mode-aware, time-parameterized joint trajectories for PBT arms.
//!
//! A [`Planner`] turns a joint-space goal or a Cartesian target (solved with the IK of
//! `pbt-kinematics`, a mode string given or searched) into a [`Trajectory`]: quintic segments
//! within the velocity and acceleration limits, and within the motors' torque limits when a
//! [`TorqueLimit`] is given. Mode transitions are planned: to go from P to B a unit is first
//! extended to θ = 0, the clutch engages during a dwell segment, then it bends; B to P the reverse.
//! ```
//! use pbt_planning::{Planner, Goal};
//! let arm = pbt_kinematics::Arm::new(&pbt_model::ArmSpec::demo_two_units());
//! let planner = Planner::new(arm);
//! let start = pbt_planning::State { q: vec![0.0, 3.0, 0.0, 3.0], modes: "PP".parse()? };
//! let goal = Goal::Joint { q: vec![0.5, 0.6, 0.0, 0.4], modes: "BP".parse()? };
//! let traj = planner.plan(&start, &goal)?;
//! assert_eq!(traj.segments().len(), 3); // extend, engage the clutch, bend
//! assert!((traj.sample(traj.duration()).q[1] - 0.6).abs() < 1e-12);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//! Among obstacles, [`plan_path`] finds a collision-free [`GeometricPath`] across mode strings
//! (RRT-Connect per mode string, switches at θ = 0, see [`modal`]) and [`Planner::time_path`]
//! turns it into a trajectory under the same velocity, acceleration and torque limits.
#![deny(missing_docs)]

pub mod modal;
mod quintic;
mod torque;

pub use modal::{plan_path, GeometricPath, PathError, PathOptions, PathStats};
pub use quintic::{rest_to_rest_duration, JointQuintics, Quintic};
pub use torque::MotorTorqueLimit;

use nalgebra::Vector3;
use pbt_kinematics::{Arm, IkError, IkSolution, NumericIkOptions};
use pbt_model::{Mode, ModeString};
use std::f64::consts::PI;

/// Where the arm is: joint vector and modes.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// Joint vector `[rad]`.
    pub q: Vec<f64>,
    /// Modes.
    pub modes: ModeString,
}

/// What to reach.
#[derive(Debug, Clone, PartialEq)]
pub enum Goal {
    /// A joint vector in the given modes.
    Joint {
        /// Goal joint vector `[rad]`.
        q: Vec<f64>,
        /// Goal modes.
        modes: ModeString,
    },
    /// An end-effector position; `modes: None` searches every mode string.
    Position {
        /// Target `[m]`.
        target: Vector3<f64>,
        /// Modes to reach it in, or `None` for any.
        modes: Option<ModeString>,
    },
}

/// What a segment does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SegmentKind {
    /// Joint motion in fixed modes.
    Move,
    /// The arm holds still at θ = 0 of `unit` (0-based) while its clutch engages (P → B).
    ClutchEngage {
        /// Unit, 0-based.
        unit: usize,
    },
    /// The arm holds still at θ = 0 of `unit` while its clutch releases (B → P).
    ClutchRelease {
        /// Unit, 0-based.
        unit: usize,
    },
}

/// One piece of a trajectory: quintics per joint, constant modes.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// What it does.
    pub kind: SegmentKind,
    /// Modes during the segment (for a clutch segment: the modes after it).
    pub modes: ModeString,
    /// Duration `[s]`.
    pub duration: f64,
    /// Joint values at the start.
    pub q_start: Vec<f64>,
    /// Joint values at the end.
    pub q_end: Vec<f64>,
    motion: JointQuintics,
}

impl Segment {
    fn new(
        kind: SegmentKind,
        modes: ModeString,
        q_start: Vec<f64>,
        q_end: Vec<f64>,
        duration: f64,
    ) -> Self {
        let motion = JointQuintics::rest_to_rest(&q_start, &q_end, duration);
        Segment {
            kind,
            modes,
            duration,
            q_start,
            q_end,
            motion,
        }
    }

    /// Position, velocity and acceleration at `t` ∈ [0, duration].
    pub fn eval(&self, t: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        self.motion.eval(t)
    }
}

/// A setpoint sampled from a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Joint values `[rad]`.
    pub q: Vec<f64>,
    /// Joint velocities `[rad/s]`.
    pub qd: Vec<f64>,
    /// Joint accelerations `[rad/s²]`.
    pub qdd: Vec<f64>,
    /// Modes in force.
    pub modes: ModeString,
    /// Index of the segment sampled.
    pub segment: usize,
}

/// A time-parameterized joint trajectory: segments back to back from t = 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    segments: Vec<Segment>,
    /// How much the torque limit stretched the time (1 = not at all).
    pub time_scale: f64,
}

impl Trajectory {
    /// The segments in order.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Total duration `[s]`.
    pub fn duration(&self) -> f64 {
        self.segments.iter().map(|s| s.duration).sum()
    }

    /// The setpoint at time `t` (clamped to the trajectory).
    pub fn sample(&self, t: f64) -> Sample {
        let mut t0 = 0.0;
        let mut index = self.segments.len().saturating_sub(1);
        for (i, s) in self.segments.iter().enumerate() {
            if t <= t0 + s.duration {
                index = i;
                break;
            }
            t0 += s.duration;
        }
        if index + 1 == self.segments.len() && t > self.duration() {
            t0 = self.duration() - self.segments[index].duration;
        }
        let s = &self.segments[index];
        let (q, qd, qdd) = s.eval(t - t0);
        Sample {
            q,
            qd,
            qdd,
            modes: s.modes,
            segment: index,
        }
    }
}

/// What [`Planner::plan_among`] found: the timed trajectory, the geometric path it follows and
/// what the search did.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedAmong {
    /// The trajectory.
    pub trajectory: Trajectory,
    /// The collision-free path.
    pub path: GeometricPath,
    /// Sequences, samples, checks and time of the search.
    pub stats: PathStats,
}

/// A waypoint of a densely sampled trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Waypoint {
    /// Time from the start `[s]`.
    pub t: f64,
    /// Modes in force.
    pub modes: ModeString,
    /// Joint values `[rad]`.
    pub q: Vec<f64>,
}

impl Trajectory {
    /// Waypoints dense enough to replay: along each motion no joint moves more than
    /// `resolution` between consecutive waypoints; a clutch segment is two waypoints with the
    /// same q, before (old modes) and after (new modes) its dwell.
    pub fn waypoints(&self, resolution: f64) -> Vec<Waypoint> {
        let mut out: Vec<Waypoint> = Vec::new();
        let mut t0 = 0.0;
        let mut modes_before = self.segments.first().map(|s| s.modes);
        for seg in &self.segments {
            match seg.kind {
                SegmentKind::Move => {
                    let d = seg
                        .q_start
                        .iter()
                        .zip(&seg.q_end)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max);
                    let n = (d / resolution.max(1e-9)).ceil().max(1.0) as usize;
                    let first = usize::from(!out.is_empty());
                    for k in first..=n {
                        let s = k as f64 / n as f64;
                        let q = seg
                            .q_start
                            .iter()
                            .zip(&seg.q_end)
                            .map(|(a, b)| a + (b - a) * s)
                            .collect();
                        out.push(Waypoint {
                            t: t0 + seg.duration * quintic::time_of_progress(s),
                            modes: seg.modes,
                            q,
                        });
                    }
                }
                SegmentKind::ClutchEngage { .. } | SegmentKind::ClutchRelease { .. } => {
                    if out.is_empty() {
                        out.push(Waypoint {
                            t: t0,
                            modes: modes_before.unwrap_or(seg.modes),
                            q: seg.q_start.clone(),
                        });
                    }
                    out.push(Waypoint {
                        t: t0 + seg.duration,
                        modes: seg.modes,
                        q: seg.q_end.clone(),
                    });
                }
            }
            modes_before = Some(seg.modes);
            t0 += seg.duration;
        }
        out
    }
}

/// Torque check used for time scaling: the largest |motor torque| / peak over all motors.
pub trait TorqueLimit {
    /// Load ratio at one state (≤ 1 is feasible).
    fn load(&self, q: &[f64], qd: &[f64], qdd: &[f64], modes: &ModeString) -> f64;
}

/// A check on sampled states: collisions plug in here.
pub trait Validity {
    /// `Err(reason)` when the arm must not be at `q`.
    fn check(&self, q: &[f64], modes: &ModeString) -> Result<(), String>;
}

/// Why no trajectory was planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// Bad start or goal.
    #[error("{which}: {source}")]
    Input {
        /// `start` or `goal`.
        which: &'static str,
        /// Why.
        source: pbt_kinematics::KinematicsError,
    },
    /// No IK solution for the target.
    #[error("target unreachable: {0}")]
    Unreachable(#[from] IkError),
    /// The motors cannot carry the arm along the path even when slowed down.
    #[error("infeasible torque: load {load:.2}× the peak torque at t = {at_s:.3} s even with time scaled {scale:.1}×")]
    Torque {
        /// Worst load ratio.
        load: f64,
        /// Where `[s]`.
        at_s: f64,
        /// Time scale tried.
        scale: f64,
    },
    /// No collision-free path among the obstacles (or its goal is in collision).
    #[error(transparent)]
    Path(#[from] PathError),
    /// A sampled state was refused by the validity check.
    #[error("invalid state at t = {at_s:.3} s: {reason}")]
    Invalid {
        /// Where `[s]`.
        at_s: f64,
        /// Why.
        reason: String,
    },
}

/// Planner settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerOptions {
    /// Fraction of the velocity limits to use, (0, 1]. By default, 1.
    pub velocity_scale: f64,
    /// Acceleration limit of every PBT joint `[rad/s²]`. By default, 4.
    pub acceleration: f64,
    /// Nominal time for a clutch to engage or release `[s]`. By default, 0.25 s.
    pub clutch_time: f64,
    /// States checked per segment for torque and validity. By default, 50.
    pub checks_per_segment: usize,
    /// Numeric IK settings for Cartesian goals.
    pub ik: NumericIkOptions,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        PlannerOptions {
            velocity_scale: 1.0,
            acceleration: 4.0,
            clutch_time: 0.25,
            checks_per_segment: 50,
            ik: NumericIkOptions::default(),
        }
    }
}

/// Plans trajectories for one arm.
pub struct Planner {
    arm: Arm,
    /// Settings.
    pub options: PlannerOptions,
    torque: Option<Box<dyn TorqueLimit + Send + Sync>>,
    validity: Option<Box<dyn Validity + Send + Sync>>,
}

impl Planner {
    /// A planner with default options, no torque limit and no validity check.
    pub fn new(arm: Arm) -> Self {
        Planner {
            arm,
            options: PlannerOptions::default(),
            torque: None,
            validity: None,
        }
    }

    /// Scales time so that every motor stays within its peak torque.
    pub fn with_torque_limit(mut self, t: impl TorqueLimit + Send + Sync + 'static) -> Self {
        self.torque = Some(Box::new(t));
        self
    }

    /// Refuses paths through states the check rejects (e.g. collisions).
    pub fn with_validity(mut self, v: impl Validity + Send + Sync + 'static) -> Self {
        self.validity = Some(Box::new(v));
        self
    }

    /// The arm planned for.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    fn vmax(&self) -> Vec<f64> {
        let spec = self.arm.spec();
        let mut v = vec![1.0; spec.host_dof()];
        for u in &spec.units {
            v.push(u.phi_rate_max);
            v.push(u.theta_rate_max);
        }
        v.iter()
            .map(|x| x * self.options.velocity_scale.clamp(1e-3, 1.0))
            .collect()
    }

    fn amax(&self) -> Vec<f64> {
        let spec = self.arm.spec();
        let mut a = vec![2.0; spec.host_dof()];
        a.extend(std::iter::repeat_n(
            self.options.acceleration,
            2 * spec.n_units(),
        ));
        a
    }

    fn move_segment(&self, modes: ModeString, from: &[f64], to: &[f64]) -> Segment {
        let (vmax, amax) = (self.vmax(), self.amax());
        let t = from
            .iter()
            .zip(to)
            .enumerate()
            .map(|(j, (a, b))| rest_to_rest_duration(b - a, vmax[j], amax[j]))
            .fold(0.0, f64::max);
        Segment::new(SegmentKind::Move, modes, from.to_vec(), to.to_vec(), t)
    }

    /// Plans from `start` to `goal`.
    pub fn plan(&self, start: &State, goal: &Goal) -> Result<Trajectory, PlanError> {
        self.arm
            .check_limits(&start.q, &start.modes)
            .map_err(|source| PlanError::Input {
                which: "start",
                source,
            })?;
        let (q_goal, modes_goal) = match goal {
            Goal::Joint { q, modes } => (q.clone(), *modes),
            Goal::Position { target, modes } => {
                let s = self.choose_ik(start, target, modes.as_ref())?;
                (s.q, s.modes)
            }
        };
        self.arm
            .check_limits(&q_goal, &modes_goal)
            .map_err(|source| PlanError::Input {
                which: "goal",
                source,
            })?;
        let q_goal = self.unwrap_phis(&start.q, &q_goal);
        let mut segments = Vec::new();
        let switching: Vec<usize> = (0..self.arm.spec().n_units())
            .filter(|&i| start.modes.get(i) != modes_goal.get(i))
            .collect();
        if switching.is_empty() {
            segments.push(self.move_segment(start.modes, &start.q, &q_goal));
        } else {
            // 1. Everything that does not switch goes to its goal; switching units straighten.
            let mut q_mid = q_goal.clone();
            for &i in &switching {
                q_mid[self.arm.spec().theta_index(i)] = 0.0;
            }
            segments.push(self.move_segment(start.modes, &start.q, &q_mid));
            // 2. Clutches, one unit after the other.
            let mut modes = start.modes;
            for &i in &switching {
                let mut m = modes.modes().to_vec();
                m[i] = modes_goal.modes()[i];
                modes = ModeString::new(m).unwrap_or(modes);
                let kind = match modes_goal.modes()[i] {
                    Mode::Bending => SegmentKind::ClutchEngage { unit: i },
                    Mode::Prismatic => SegmentKind::ClutchRelease { unit: i },
                };
                segments.push(Segment::new(
                    kind,
                    modes,
                    q_mid.clone(),
                    q_mid.clone(),
                    self.options.clutch_time,
                ));
            }
            // 3. The switched units move in their new modes.
            segments.push(self.move_segment(modes_goal, &q_mid, &q_goal));
        }
        segments.retain(|s| s.duration > 0.0 || !matches!(s.kind, SegmentKind::Move));
        if segments.is_empty() {
            segments.push(Segment::new(
                SegmentKind::Move,
                start.modes,
                start.q.clone(),
                q_goal.clone(),
                0.0,
            ));
        }
        let mut traj = Trajectory {
            segments,
            time_scale: 1.0,
        };
        self.scale_for_torque(&mut traj)?;
        self.check_validity(&traj)?;
        Ok(traj)
    }

    /// Plans from `start` to `goal` among the obstacles of `model`: a joint goal directly, an
    /// end-effector goal to any of its collision-free IK solutions (the start and `ik_guesses`
    /// first, e.g. a scene's nominal poses), then [`plan_path`] and [`Planner::time_path`]. The one place the
    /// `pbt plan` command and the planner process plan among a scene.
    pub fn plan_among(
        &self,
        model: &pbt_collision::CollisionModel,
        start: &State,
        goal: &Goal,
        ik_guesses: &[Vec<f64>],
        options: &PathOptions,
    ) -> Result<PlannedAmong, PlanError> {
        let goals = match goal {
            Goal::Joint { q, modes } => vec![State {
                q: q.clone(),
                modes: *modes,
            }],
            Goal::Position { target, modes } => {
                // The start itself first: a target near where the arm is is found there.
                let mut initial_guesses = vec![start.q.clone()];
                initial_guesses.extend(ik_guesses.iter().cloned());
                let ik = pbt_collision::ClearIkOptions {
                    initial_guesses,
                    ..Default::default()
                };
                let sols = model
                    .ik_clear(target, modes.as_ref(), &ik)
                    .map_err(|e| match e {
                        pbt_collision::ClearIkError::Blocked { .. } => PathError::GoalInCollision {
                            what: e.to_string(),
                        },
                        _ => PathError::GoalUnreachable(e.to_string()),
                    })?;
                sols.into_iter()
                    .map(|s| State {
                        q: s.solution.q,
                        modes: s.solution.modes,
                    })
                    .collect()
            }
        };
        let (path, stats) = plan_path(model, start, &goals, options)?;
        let trajectory = self.time_path(&path)?;
        Ok(PlannedAmong {
            trajectory,
            path,
            stats,
        })
    }

    /// Times a collision-free path: a rest-to-rest quintic along each straight edge (the arm
    /// stays on the checked line), a clutch segment at each switch, then the torque scaling
    /// and the validity check of [`Planner::plan`].
    pub fn time_path(&self, path: &GeometricPath) -> Result<Trajectory, PlanError> {
        let mut segments = Vec::new();
        for w in path.states.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            if a.modes == b.modes {
                segments.push(self.move_segment(a.modes, &a.q, &b.q));
                continue;
            }
            // One clutch segment per switching unit.
            let mut modes = a.modes;
            for i in 0..a.modes.len() {
                if a.modes.get(i) == b.modes.get(i) {
                    continue;
                }
                let mut m = modes.modes().to_vec();
                m[i] = b.modes.modes()[i];
                modes = ModeString::new(m).unwrap_or(modes);
                let kind = match b.modes.modes()[i] {
                    Mode::Bending => SegmentKind::ClutchEngage { unit: i },
                    Mode::Prismatic => SegmentKind::ClutchRelease { unit: i },
                };
                segments.push(Segment::new(
                    kind,
                    modes,
                    a.q.clone(),
                    a.q.clone(),
                    self.options.clutch_time,
                ));
            }
        }
        if segments.is_empty() {
            let s = path.states.first().ok_or(PlanError::Invalid {
                at_s: 0.0,
                reason: "empty path".into(),
            })?;
            segments.push(Segment::new(
                SegmentKind::Move,
                s.modes,
                s.q.clone(),
                s.q.clone(),
                0.0,
            ));
        }
        let mut traj = Trajectory {
            segments,
            time_scale: 1.0,
        };
        self.scale_for_torque(&mut traj)?;
        self.check_validity(&traj)?;
        Ok(traj)
    }

    /// φ goals moved by whole turns so that each base motor takes the short way.
    fn unwrap_phis(&self, start: &[f64], goal: &[f64]) -> Vec<f64> {
        let spec = self.arm.spec();
        let mut g = goal.to_vec();
        for (i, u) in spec.units.iter().enumerate() {
            let k = spec.phi_index(i);
            if u.phi_max - u.phi_min >= 2.0 * PI - 1e-9 {
                let d = pbt_kinematics::wrap_angle(goal[k] - start[k]);
                let candidate = start[k] + d;
                if candidate >= u.phi_min - 1e-9 && candidate <= u.phi_max + 1e-9 {
                    g[k] = candidate;
                }
            }
        }
        g
    }

    /// The IK solution cheapest to reach: joint distance plus a penalty per mode switch.
    fn choose_ik(
        &self,
        start: &State,
        target: &Vector3<f64>,
        modes: Option<&ModeString>,
    ) -> Result<IkSolution, PlanError> {
        let opts = NumericIkOptions {
            initial: Some(start.q.clone()),
            ..self.options.ik.clone()
        };
        let sols = self.arm.ik(target, modes, None, &opts)?;
        let cost = |s: &IkSolution| {
            let q = self.unwrap_phis(&start.q, &s.q);
            let dist: f64 = q.iter().zip(&start.q).map(|(a, b)| (a - b).abs()).sum();
            let switches = (0..start.modes.len())
                .filter(|&i| start.modes.get(i) != s.modes.get(i))
                .count();
            dist + 2.0 * switches as f64
        };
        sols.into_iter()
            .min_by(|a, b| cost(a).total_cmp(&cost(b)))
            .ok_or(PlanError::Unreachable(IkError::NoClosedForm {
                units: start.modes.len(),
                host: "",
            }))
    }

    fn samples(&self, traj: &Trajectory) -> Vec<(f64, Sample)> {
        let mut out = Vec::new();
        let mut t0 = 0.0;
        let n = self.options.checks_per_segment.max(2);
        for (i, s) in traj.segments.iter().enumerate() {
            for k in 0..=n {
                let t = s.duration * k as f64 / n as f64;
                let (q, qd, qdd) = s.eval(t);
                out.push((
                    t0 + t,
                    Sample {
                        q,
                        qd,
                        qdd,
                        modes: s.modes,
                        segment: i,
                    },
                ));
            }
            t0 += s.duration;
        }
        out
    }

    fn scale_for_torque(&self, traj: &mut Trajectory) -> Result<(), PlanError> {
        let Some(torque) = &self.torque else {
            return Ok(());
        };
        let mut scale = 1.0;
        loop {
            let worst = self
                .samples(traj)
                .into_iter()
                .map(|(t, s)| (t, torque.load(&s.q, &s.qd, &s.qdd, &s.modes)))
                .fold((0.0, 0.0), |acc, x| if x.1 > acc.1 { x } else { acc });
            if worst.1 <= 1.0 {
                traj.time_scale = scale;
                return Ok(());
            }
            if scale >= 16.0 {
                return Err(PlanError::Torque {
                    load: worst.1,
                    at_s: worst.0,
                    scale,
                });
            }
            scale *= 1.25;
            for s in &mut traj.segments {
                if matches!(s.kind, SegmentKind::Move) {
                    *s = Segment::new(
                        s.kind,
                        s.modes,
                        s.q_start.clone(),
                        s.q_end.clone(),
                        s.duration * 1.25,
                    );
                }
            }
        }
    }

    fn check_validity(&self, traj: &Trajectory) -> Result<(), PlanError> {
        let Some(v) = &self.validity else {
            return Ok(());
        };
        for (t, s) in self.samples(traj) {
            v.check(&s.q, &s.modes)
                .map_err(|reason| PlanError::Invalid { at_s: t, reason })?;
        }
        Ok(())
    }
}
