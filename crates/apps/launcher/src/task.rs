//! Scripted goals run against a launched arm: each step is planned by the planner process
//! (request-response) and executed by its executor; progress comes back as events.

use crate::LaunchError;
use pbt_ipc::{Client, Detached, Node, Publisher, Subscriber};
use pbt_model::{ArmSpec, Mode, ModeString};
use pbt_msgs::{
    Event, EventKind, PlannerReply, PlannerRequest, ReplyStatus, RequestKind, CODE_GRIPPER,
    CODE_TRAJECTORY_DONE, CODE_TRAJECTORY_FAILED, MAX_JOINTS,
};
use serde::Deserialize;
use std::path::Path;
use std::time::{Duration, Instant};

/// One step of a task file (`[[step]]` tables).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// A name for progress lines.
    #[serde(default)]
    pub name: Option<String>,
    /// Joint goal `[rad]` (needs `modes`).
    #[serde(default)]
    pub joint: Option<Vec<f64>>,
    /// End-effector target: `[x, y, z]` `[m]`, or the name of an object of the scene (the
    /// tool goes `above` its bounding box's top centre).
    #[serde(default)]
    pub target: Option<Target>,
    /// For an object target: how far above the object's top the tool goes `[m]`. By default
    /// 0.05 m.
    #[serde(default)]
    pub above: Option<f64>,
    /// Modes of the goal; for a target, `any` searches every mode string.
    #[serde(default)]
    pub modes: Option<String>,
    /// Switch modes in place (each switching unit straightens to θ = 0 first).
    #[serde(default)]
    pub switch: Option<String>,
    /// `close` or `open`.
    #[serde(default)]
    pub gripper: Option<String>,
    /// Put what the gripper holds down with its bottom centre at this point `[m]` (world
    /// frame; `z` is the surface it stands on): move there, open, and check that the world
    /// shows it resting within [`PLACE_TOLERANCE_M`] of the point.
    #[serde(default)]
    pub place: Option<[f64; 3]>,
    /// Pause `[s]`.
    #[serde(default)]
    pub wait: Option<f64>,
    /// Run an excitation trajectory (`pbt excite -o FILE`, relative to the task file) for
    /// identification: a planned move to its start, then the trajectory itself, executed as
    /// it is (it was checked against limits, torques and the scene when it was made).
    #[serde(default)]
    pub excite: Option<std::path::PathBuf>,
    /// The trajectory an `excite` step became (filled when the task is read).
    #[serde(skip)]
    pub play: Option<Vec<pbt_msgs::TrajectorySegment>>,
}

/// Where a step sends the tool.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Target {
    /// A point, world frame `[m]`.
    Point([f64; 3]),
    /// An object of the scene, by name (`"bottle"`).
    Object(String),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskFile {
    scene: Option<String>,
    step: Vec<Step>,
}

/// A sequence of steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// The steps in order (object targets already turned into points).
    pub steps: Vec<Step>,
}

/// How far a placed object may rest from its place step's point `[m]`.
pub const PLACE_TOLERANCE_M: f64 = 0.01;

/// How far above its surface a placed object is let go `[m]` (it then drops onto it).
pub const PLACE_DROP_M: f64 = 0.005;

/// Default height of the tool over an object target's top `[m]`.
pub const ABOVE_OBJECT_M: f64 = 0.05;

/// A task file's `scene` as the launch needs it: a file path made relative to the task file's
/// directory.
fn scene_from(raw: Option<String>, path: &Path) -> Option<String> {
    raw.map(|s| pbt_model::scene_relative_to(&s, path.parent().unwrap_or(Path::new("."))))
}

impl Task {
    /// Reads a task file; errors name file, line and field.
    pub fn load(path: &Path, spec: &ArmSpec) -> Result<Task, pbt_model::ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| pbt_model::ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let f: TaskFile = pbt_model::parse_as(&text, path)?;
        let scene_name = scene_from(f.scene, path).or_else(|| spec.scene.clone());
        let mut task = Task { steps: f.step };
        let invalid = |i: usize, field: &str, reason: String| pbt_model::ConfigError::Invalid {
            path: path.to_path_buf(),
            line: None,
            unit: None,
            field: format!("step[{i}].{field}"),
            reason,
        };
        task.check(spec)
            .map_err(|(i, field, reason)| invalid(i, field, reason))?;
        // Excite steps: a move to the excitation's start, then the excitation itself.
        let base = path.parent().unwrap_or(Path::new("."));
        let mut expanded = Vec::with_capacity(task.steps.len());
        for (i, step) in std::mem::take(&mut task.steps).into_iter().enumerate() {
            let Some(file) = step.excite.clone() else {
                expanded.push(step);
                continue;
            };
            let file = base.join(file);
            let text = std::fs::read_to_string(&file).map_err(|e| {
                invalid(i, "excite", format!("cannot read {}: {e}", file.display()))
            })?;
            let ex = pbt_identification::ExcitationFile::parse(&text, &file)?;
            let (start, segments) = excitation_segments(&ex, spec)
                .map_err(|why| invalid(i, "excite", format!("{}: {why}", file.display())))?;
            let name = step
                .name
                .clone()
                .unwrap_or_else(|| format!("excite {}", file.display()));
            expanded.push(Step {
                name: Some(format!("{name}: to its start")),
                joint: Some(start),
                modes: Some(ex.modes.clone()),
                excite: None,
                ..step.clone()
            });
            expanded.push(Step {
                name: Some(name),
                excite: None,
                play: Some(segments),
                ..step
            });
        }
        task.steps = expanded;
        // Object targets become points over the object.
        let mut scene = None;
        for (i, step) in task.steps.iter_mut().enumerate() {
            let Some(Target::Object(name)) = &step.target else {
                continue;
            };
            let Some(scene_name) = &scene_name else {
                let reason = format!("target {name:?} names an object, but neither the task nor the arm config names a scene");
                return Err(invalid(i, "target", reason));
            };
            if scene.is_none() {
                scene = Some(pbt_scene::resolve(scene_name)?);
            }
            let sc = scene.as_ref().expect("loaded above");
            let Some(object) = sc.object(name) else {
                let known: Vec<&str> = sc.objects.iter().map(|o| o.name.as_str()).collect();
                let reason = format!(
                    "scene `{}` has no object {name:?} (it has: {})",
                    sc.name,
                    known.join(", ")
                );
                return Err(invalid(i, "target", reason));
            };
            let above = step.above.unwrap_or(ABOVE_OBJECT_M);
            if !(above.is_finite() && above >= 0.0) {
                return Err(invalid(
                    i,
                    "above",
                    format!("{above}: must be finite and ≥ 0"),
                ));
            }
            let b = object.shape.bounding_box();
            let c = (b.lo + b.hi) * 0.5;
            step.target = Some(Target::Point([c.x, c.y, b.hi.z + above]));
        }
        Ok(task)
    }

    /// The `scene` a task file names, if any (read before the launch starts its processes).
    pub fn scene_of(path: &Path) -> Result<Option<String>, pbt_model::ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| pbt_model::ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let f: TaskFile = pbt_model::parse_as(&text, path)?;
        Ok(scene_from(f.scene, path))
    }

    fn check(&self, spec: &ArmSpec) -> Result<(), (usize, &'static str, String)> {
        for (i, s) in self.steps.iter().enumerate() {
            let kinds = [
                s.joint.is_some(),
                s.target.is_some(),
                s.switch.is_some(),
                s.gripper.is_some(),
                s.wait.is_some(),
                s.place.is_some(),
                s.excite.is_some() || s.play.is_some(),
            ];
            if kinds.iter().filter(|k| **k).count() != 1 {
                return Err((
                    i,
                    "joint",
                    "a step has exactly one of joint, target, switch, gripper, place, wait, excite"
                        .into(),
                ));
            }
            if let Some(p) = s.place {
                if !p.iter().all(|x| x.is_finite()) {
                    return Err((i, "place", format!("{p:?}: must be finite")));
                }
            }
            if let Some(w) = s.wait {
                pbt_ipc::args::checked_seconds(w).map_err(|why| (i, "wait", why))?;
            }
            if let Some(q) = &s.joint {
                if q.len() != spec.dof() {
                    return Err((
                        i,
                        "joint",
                        format!("has {} values, the arm has {} joints", q.len(), spec.dof()),
                    ));
                }
                let m = s.modes.as_deref().ok_or((
                    i,
                    "modes",
                    "a joint goal needs modes".to_string(),
                ))?;
                m.parse::<ModeString>()
                    .map_err(|e| (i, "modes", e.to_string()))?;
            }
            for m in [&s.modes, &s.switch].into_iter().flatten() {
                if !m.eq_ignore_ascii_case("any") {
                    let parsed = m
                        .parse::<ModeString>()
                        .map_err(|e| (i, "modes", e.to_string()))?;
                    if parsed.len() != spec.n_units() {
                        return Err((
                            i,
                            "modes",
                            format!(
                                "{m} has {} letters, the arm has {} units",
                                parsed.len(),
                                spec.n_units()
                            ),
                        ));
                    }
                }
            }
            if let Some(g) = &s.gripper {
                if g != "close" && g != "open" {
                    return Err((i, "gripper", format!("{g:?}: use \"close\" or \"open\"")));
                }
            }
        }
        Ok(())
    }

    /// The paper's demonstration for an arm without host: start folded in the box, unfold,
    /// transform into bending, reach the bottle, close the gripper, fold back into the box.
    pub fn demo(spec: &ArmSpec) -> Task {
        let n = spec.n_units();
        let h = spec.host_dof();
        let letters = |m: Mode| std::iter::repeat_n(m.letter(), n).collect::<String>();
        let mut stretched = spec.q0.clone();
        let mut folded = spec.q0.clone();
        for i in 0..n {
            stretched[h + 2 * i] = 0.0;
            stretched[h + 2 * i + 1] = 0.0;
            folded[h + 2 * i] = 0.0;
            folded[h + 2 * i + 1] = spec.units[i].fold_max;
        }
        // The bottle stands where the bent arm reaches with unit 1 turned 0.6 rad.
        let mut reach = stretched.clone();
        for i in 0..n {
            reach[h + 2 * i] = if i == 0 { 0.6 } else { 0.0 };
            reach[h + 2 * i + 1] = if i == 0 { 0.5 } else { 0.7 };
        }
        let bending = ModeString::all(Mode::Bending, n).unwrap_or(spec.modes);
        let arm = pbt_kinematics::Arm::new(spec)
            .ee(&reach, &bending)
            .map_or([0.0, 0.0, 0.5], |p| [p.x, p.y, p.z]);
        let step = |name: &str| Step {
            name: Some(name.to_string()),
            joint: None,
            target: None,
            above: None,
            modes: None,
            switch: None,
            gripper: None,
            place: None,
            wait: None,
            excite: None,
            play: None,
        };
        Task {
            steps: vec![
                Step {
                    joint: Some(stretched.clone()),
                    modes: Some(letters(Mode::Prismatic)),
                    ..step("unfold")
                },
                Step {
                    switch: Some(letters(Mode::Bending)),
                    ..step("transform to bending")
                },
                Step {
                    target: Some(Target::Point(arm)),
                    modes: Some(letters(Mode::Bending)),
                    ..step("reach the bottle")
                },
                Step {
                    gripper: Some("close".into()),
                    ..step("close the gripper")
                },
                Step {
                    joint: Some(folded),
                    modes: Some(letters(Mode::Prismatic)),
                    ..step("fold back into the box")
                },
            ],
        }
    }
}

/// Result of a task run.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskReport {
    /// Steps completed.
    pub completed: usize,
    /// Steps in the task.
    pub total: usize,
    /// Largest tracking error reported by the executor `[rad]`.
    pub max_tracking_error: f64,
    /// How long the executor held the trajectories' clocks while the arm lagged behind `[s]`.
    pub lag_hold_s: f64,
    /// Largest distance of the measured state from a step's goal when the step was counted
    /// done `[rad]` (each is within the launch's `goal_tolerance_rad`).
    pub max_goal_error: f64,
    /// Why it stopped early.
    pub failure: Option<String>,
}

enum Phase {
    Next,
    /// A plan request is out; its reply becomes a trajectory to execute.
    Planning {
        pending: Detached<PlannerRequest, PlannerReply>,
        name: String,
        sent: Instant,
        place: Option<[f64; 3]>,
    },
    Executing {
        id: u64,
        since_ns: u64,
        timeout: Duration,
        /// A place step: where the object goes once the tool is there.
        place: Option<[f64; 3]>,
    },
    Waiting {
        until_ns: u64,
    },
    Gripper {
        close: bool,
        since_ns: u64,
        place: Option<[f64; 3]>,
    },
    /// A place step's object let go: waiting for the world to show where it rests.
    Placed {
        at: [f64; 3],
        since_ns: u64,
    },
    Done,
}

impl Phase {
    /// Executing trajectory `id` of `dur` seconds from now: it has three times as long, and
    /// 10 s more, to report done.
    fn executing(id: u64, dur: f64, place: Option<[f64; 3]>) -> Phase {
        Phase::Executing {
            id,
            since_ns: pbt_msgs::monotonic_ns(),
            timeout: pbt_ipc::args::checked_seconds(dur * 3.0 + 10.0)
                .unwrap_or(Duration::from_secs(1_000_000)),
            place,
        }
    }
}

/// How long a gripper step may take before it fails.
const GRIPPER_TIMEOUT: Duration = Duration::from_secs(3);

/// How long the planner may take to answer a request (wall time: a plan holds a lockstep
/// run's clock).
const PLANNER_TIMEOUT: Duration = Duration::from_secs(10);

/// Time since `since_ns` on the arm's clock (simulated in a lockstep run).
fn elapsed(since_ns: u64) -> Duration {
    Duration::from_nanos(pbt_msgs::monotonic_ns().saturating_sub(since_ns))
}

/// Runs a task step by step from the launcher's supervision loop.
pub struct TaskRunner {
    task: Task,
    spec: ArmSpec,
    client: Client<PlannerRequest, PlannerReply>,
    trajectory: Publisher<pbt_msgs::TrajectorySegment>,
    events_in: Subscriber<Event>,
    events_out: Publisher<Event>,
    gripper_out: Publisher<pbt_msgs::GripperCommand>,
    gripper_in: Subscriber<pbt_msgs::GripperState>,
    gripper: Option<pbt_msgs::GripperState>,
    world_in: Subscriber<pbt_msgs::WorldState>,
    world: Option<Box<pbt_msgs::WorldState>>,
    phase: Phase,
    index: usize,
    report: TaskReport,
    next_request: u64,
    /// The runner's turns in a lockstep run.
    turns: Option<pbt_ipc::lockstep::Participant>,
    /// The largest tracking error the executor reported for the current step's trajectories.
    step_error: Option<f64>,
    /// The RMS tracking error of the step's trajectories (the largest, if several).
    step_rms: Option<f64>,
}

impl TaskRunner {
    /// Opens the planner client and the trajectory and event topics on `node`.
    pub fn new(node: &Node, spec: &ArmSpec, task: Task) -> Result<Self, LaunchError> {
        let ns = node.namespace().clone();
        let total = task.steps.len();
        Ok(TaskRunner {
            client: node.client(&ns.planner())?,
            trajectory: node.publisher(&ns.trajectory())?,
            events_in: node.subscriber(&ns.events())?,
            events_out: node.publisher(&ns.events())?,
            gripper_out: node.publisher(&ns.gripper_command())?,
            gripper_in: node.subscriber(&ns.gripper_state())?,
            gripper: None,
            world_in: node.subscriber(&ns.world_state())?,
            world: None,
            spec: spec.clone(),
            task,
            phase: Phase::Next,
            index: 0,
            report: TaskReport {
                completed: 0,
                total,
                max_tracking_error: 0.0,
                lag_hold_s: 0.0,
                max_goal_error: 0.0,
                failure: None,
            },
            next_request: 1,
            turns: None,
            step_error: None,
            step_rms: None,
        })
    }

    /// Takes part in a lockstep run (stage `STAGE_TASKS`): from now on
    /// [`TaskRunner::advance`] polls once per turn, on the world's clock.
    pub fn join_lockstep(&mut self, node: &Node) -> Result<(), LaunchError> {
        self.turns = Some(
            pbt_ipc::lockstep::Participant::join(node, pbt_msgs::STAGE_TASKS)
                .map_err(|e| LaunchError::Lockstep(pbt_ipc::error_chain(&e)))?,
        );
        Ok(())
    }

    /// What the launcher's loop calls: [`TaskRunner::poll`] once, or in a lockstep run once
    /// per turn for up to `budget` of wall time (the launcher supervises in between).
    pub fn advance(&mut self, node: &Node, out: &mut dyn std::io::Write, budget: Duration) {
        let Some(mut turns) = self.turns.take() else {
            self.poll(out);
            return;
        };
        let until = Instant::now() + budget;
        while !self.finished() {
            let left = until.saturating_duration_since(Instant::now());
            match turns.wait_turn(node, left) {
                Ok(pbt_ipc::lockstep::Wait::Turn(t)) => {
                    self.poll(out);
                    // The last turn ends with leaving, not done: the world then holds its
                    // clock after this tick in every run, not whenever the report arrives.
                    if self.finished() {
                        break;
                    }
                    if let Err(e) = turns.done(t.tick) {
                        self.fail(format!("lockstep: {}", pbt_ipc::error_chain(&e)));
                    }
                }
                Ok(_) => break,
                Err(e) => self.fail(format!("lockstep: {}", pbt_ipc::error_chain(&e))),
            }
        }
        // A finished runner leaves the run (the world stops waiting for it).
        if !self.finished() {
            self.turns = Some(turns);
        }
    }

    /// The report so far.
    pub fn report(&self) -> &TaskReport {
        &self.report
    }

    /// True once every step ran or one failed.
    pub fn finished(&self) -> bool {
        matches!(self.phase, Phase::Done)
    }

    fn fail(&mut self, why: String) {
        self.report.failure = Some(why);
        self.phase = Phase::Done;
    }

    /// Advances the task; `out` gets one line per step.
    pub fn poll(&mut self, out: &mut dyn std::io::Write) {
        let mut done_id = None;
        while let Ok(Some(ev)) = self.events_in.next() {
            let ev = *ev.value();
            match ev.code {
                CODE_TRAJECTORY_DONE => {
                    let number_after = |key: &str| {
                        ev.text
                            .as_str()
                            .split(key)
                            .nth(1)
                            .and_then(|t| t.split_whitespace().next())
                            .and_then(|t| t.parse::<f64>().ok())
                    };
                    if let Some(v) = number_after("max ") {
                        self.report.max_tracking_error =
                            self.report.max_tracking_error.max(v * 1e-3);
                        self.step_error = Some(self.step_error.unwrap_or(0.0).max(v * 1e-3));
                    }
                    if let Some(v) = number_after("rms ") {
                        // A step of several trajectories: their cycle-weighted RMS is not in
                        // the events, the largest of theirs is reported.
                        self.step_rms = Some(self.step_rms.unwrap_or(0.0).max(v * 1e-3));
                    }
                    if let Some(v) = number_after("goal ") {
                        self.report.max_goal_error = self.report.max_goal_error.max(v * 1e-3);
                    }
                    if let Some(v) = number_after("held ") {
                        self.report.lag_hold_s += v * 1e-3;
                    }
                    done_id = Some((ev.value as u64, Ok(())));
                }
                CODE_TRAJECTORY_FAILED => {
                    done_id = Some((ev.value as u64, Err(ev.text.as_str().to_string())))
                }
                _ => {}
            }
        }
        if let Ok(Some(g)) = self.gripper_in.latest_value() {
            self.gripper = Some(g);
        }
        if let Ok(Some(w)) = self.world_in.latest_value() {
            self.world = Some(Box::new(w));
        }
        match &self.phase {
            Phase::Done => {}
            Phase::Planning { .. } => self.poll_planning(),
            Phase::Placed { at, since_ns } => {
                let (at, since_ns) = (*at, *since_ns);
                let fresh = self
                    .world
                    .as_deref()
                    .filter(|w| w.header.stamp_ns > since_ns);
                let object = self
                    .gripper
                    .map(|g| g.object.as_str().to_string())
                    .unwrap_or_default();
                match fresh.and_then(|w| w.object(&object)) {
                    Some(o) if o.held == 0 => {
                        let rest = [o.center_m[0], o.center_m[1], o.bottom_z()];
                        let off = (0..3)
                            .map(|i| (rest[i] - at[i]).powi(2))
                            .sum::<f64>()
                            .sqrt();
                        if off <= PLACE_TOLERANCE_M {
                            let _ = writeln!(
                                out,
                                "  task   {}/{} {object} rests at ({:.3}, {:.3}, {:.3}), {:.1} mm from the place",
                                self.index + 1,
                                self.task.steps.len(),
                                rest[0],
                                rest[1],
                                rest[2],
                                off * 1e3
                            );
                            self.step_done(out);
                        } else {
                            self.fail(format!(
                                "step {}: {object} came to rest at ({:.3}, {:.3}, {:.3}), {:.0} mm from the place ({:.3}, {:.3}, {:.3}; tolerance {:.0} mm): no surface under it there?",
                                self.index + 1,
                                rest[0],
                                rest[1],
                                rest[2],
                                off * 1e3,
                                at[0],
                                at[1],
                                at[2],
                                PLACE_TOLERANCE_M * 1e3
                            ));
                        }
                    }
                    _ if elapsed(since_ns) > GRIPPER_TIMEOUT => self.fail(format!(
                        "step {}: the world did not show {object:?} let go within {} s",
                        self.index + 1,
                        GRIPPER_TIMEOUT.as_secs()
                    )),
                    _ => {}
                }
            }
            Phase::Gripper {
                close,
                since_ns,
                place,
            } => {
                let (close, since_ns, place) = (*close, *since_ns, *place);
                // Only a state measured after the command counts.
                let fresh = self.gripper.filter(|g| g.header.stamp_ns > since_ns);
                match fresh {
                    Some(g) if close && g.holding == 1 => {
                        let _ = writeln!(
                            out,
                            "  task   {}/{} holding {} ({:.2} kg) at {:.1} mm",
                            self.index + 1,
                            self.task.steps.len(),
                            g.object.as_str(),
                            g.held_mass_kg,
                            g.width_m * 1e3
                        );
                        self.step_done(out);
                    }
                    Some(g) if close && g.width_m <= 1e-4 => self.fail(format!(
                        "step {}: the gripper closed on nothing (no movable object within reach of the tool)",
                        self.index + 1
                    )),
                    Some(g) if !close && g.holding == 0 && (g.width_m - g.target_m).abs() < 1e-6 => {
                        match place {
                            Some(at) => {
                                self.phase = Phase::Placed {
                                    at,
                                    since_ns: pbt_msgs::monotonic_ns(),
                                }
                            }
                            None => self.step_done(out),
                        }
                    }
                    None if elapsed(since_ns) > GRIPPER_TIMEOUT => self.fail(format!(
                        "step {}: no gripper answered within {} s (the world process simulates it; this launch has no world)",
                        self.index + 1,
                        GRIPPER_TIMEOUT.as_secs()
                    )),
                    Some(g) if elapsed(since_ns) > GRIPPER_TIMEOUT => self.fail(format!(
                        "step {}: the gripper stayed at {:.1} mm, not {:.1} mm, for {} s (a world stopped by a contact ignores commands)",
                        self.index + 1,
                        g.width_m * 1e3,
                        g.target_m * 1e3,
                        GRIPPER_TIMEOUT.as_secs()
                    )),
                    _ => {}
                }
            }
            Phase::Waiting { until_ns } => {
                if pbt_msgs::monotonic_ns() >= *until_ns {
                    self.step_done(out);
                }
            }
            Phase::Executing {
                id,
                since_ns,
                timeout,
                place,
            } => {
                let (id, since_ns, timeout, place) = (*id, *since_ns, *timeout, *place);
                match done_id {
                    Some((d, Ok(()))) if d == id => match place {
                        Some(at) => self.gripper_step(false, Some(at)),
                        None => self.step_done(out),
                    },
                    Some((d, Err(why))) if d == id => {
                        self.fail(format!("step {}: {why}", self.index + 1))
                    }
                    _ if elapsed(since_ns) > timeout => self.fail(format!(
                        "step {}: trajectory {id} not done after {:.1} s",
                        self.index + 1,
                        timeout.as_secs_f64()
                    )),
                    _ => {}
                }
            }
            Phase::Next => {
                if self.index >= self.task.steps.len() {
                    self.phase = Phase::Done;
                    return;
                }
                let step = self.task.steps[self.index].clone();
                let name = step
                    .name
                    .clone()
                    .unwrap_or_else(|| format!("step {}", self.index + 1));
                let _ = writeln!(
                    out,
                    "  task   {}/{} {name}",
                    self.index + 1,
                    self.task.steps.len()
                );
                if let Some(segments) = &step.play {
                    match self.play(segments) {
                        Ok((id, dur)) => self.phase = Phase::executing(id, dur, None),
                        Err(why) => self.fail(format!("{name}: {why}")),
                    }
                } else if let Some(w) = step.wait {
                    let wait = pbt_ipc::args::checked_seconds(w).unwrap_or_default();
                    self.phase = Phase::Waiting {
                        until_ns: pbt_msgs::monotonic_ns().saturating_add(wait.as_nanos() as u64),
                    };
                } else if let Some(g) = &step.gripper {
                    self.gripper_step(g == "close", None);
                } else {
                    let (step, place) = match step.place {
                        Some(at) => match self.place_target(at) {
                            Ok(tool) => (
                                Step {
                                    target: Some(Target::Point(tool)),
                                    place: None,
                                    ..step
                                },
                                Some(at),
                            ),
                            Err(why) => {
                                self.fail(format!("{name}: {why}"));
                                return;
                            }
                        },
                        None => (step, None),
                    };
                    match self.request(&step) {
                        Ok(pending) => {
                            self.phase = Phase::Planning {
                                pending,
                                name,
                                sent: Instant::now(),
                                place,
                            };
                        }
                        Err(why) => self.fail(format!("{name}: {why}")),
                    }
                }
            }
        }
    }

    /// Commands the gripper closed or open and waits for its state to show it.
    fn gripper_step(&mut self, close: bool, place: Option<[f64; 3]>) {
        let what = if close { "close" } else { "open" };
        let mut ev = Event::new(EventKind::Info, "task", &format!("gripper {what}"));
        ev.code = CODE_GRIPPER;
        ev.value = i64::from(close);
        let _ = self.events_out.publish(&ev);
        let _ = self.gripper_out.publish(&pbt_msgs::GripperCommand {
            // Open as wide as the gripper goes (the world clamps it).
            width_m: if close { 0.0 } else { 1.0 },
            ..Default::default()
        });
        self.phase = Phase::Gripper {
            close,
            since_ns: pbt_msgs::monotonic_ns(),
            place,
        };
    }

    /// Where the tool goes for the held object's bottom centre to be [`PLACE_DROP_M`] over
    /// `at`: the object keeps its offset from the tool, as the world measures it now.
    fn place_target(&self, at: [f64; 3]) -> Result<[f64; 3], String> {
        let g = self
            .gripper
            .filter(|g| g.holding == 1)
            .ok_or("the gripper holds nothing to place")?;
        let name = g.object.as_str();
        let w = self
            .world
            .as_deref()
            .ok_or("no world state: placing needs the simulated world")?;
        let o = w
            .object(name)
            .ok_or_else(|| format!("the world does not show the held object {name:?}"))?;
        let modes = ModeString::from_bits(w.modes, usize::from(w.n_units))
            .map_err(|e| pbt_ipc::error_chain(&e))?;
        let ee = pbt_kinematics::Arm::new(&self.spec)
            .ee(w.q(), &modes)
            .map_err(|e| pbt_ipc::error_chain(&e))?;
        let d = [
            o.center_m[0] - ee.x,
            o.center_m[1] - ee.y,
            o.center_m[2] - ee.z,
        ];
        Ok([
            at[0] - d[0],
            at[1] - d[1],
            at[2] + o.half_height_m + PLACE_DROP_M - d[2],
        ])
    }

    fn step_done(&mut self, out: &mut dyn std::io::Write) {
        let rms = self
            .step_rms
            .take()
            .map(|e| format!(", RMS {:.2} mrad", e * 1e3))
            .unwrap_or_default();
        let tracking = self
            .step_error
            .take()
            .map(|e| format!(" (max tracking error {:.2} mrad{rms})", e * 1e3))
            .unwrap_or_default();
        let _ = writeln!(
            out,
            "  task   {}/{} done{tracking}",
            self.index + 1,
            self.task.steps.len()
        );
        self.index += 1;
        self.report.completed = self.index;
        self.phase = Phase::Next;
    }

    /// Sends the planner the step's request ([`TaskRunner::poll_planning`] takes the answer).
    fn request(&mut self, step: &Step) -> Result<Detached<PlannerRequest, PlannerReply>, String> {
        let n = self.spec.n_units();
        let bits = |m: &str| -> Result<u8, String> {
            if m.eq_ignore_ascii_case("any") {
                Ok(0xFF)
            } else {
                m.parse::<ModeString>()
                    .map(|m| m.to_bits())
                    .map_err(|e| pbt_ipc::error_chain(&e))
            }
        };
        let mut req = PlannerRequest {
            request_id: self.next_request,
            ..Default::default()
        };
        self.next_request += 1;
        if let Some(q) = &step.joint {
            req.kind = RequestKind::JointGoal as u8;
            req.modes_goal = bits(step.modes.as_deref().unwrap_or(""))?;
            for (j, v) in q.iter().enumerate().take(MAX_JOINTS) {
                req.q_goal[j] = *v;
            }
        } else if let Some(t) = &step.target {
            let Target::Point(t) = t else {
                return Err(format!("target {t:?} was not resolved to a point"));
            };
            req.kind = RequestKind::PositionGoal as u8;
            req.modes_goal = bits(step.modes.as_deref().unwrap_or("any"))?;
            req.ee_goal.position_m = *t;
        } else if let Some(m) = &step.switch {
            req.kind = RequestKind::ModeSwitch as u8;
            req.modes_goal = bits(m)?;
        }
        let _ = n;
        self.client
            .request_detached(&req)
            .map_err(|e| pbt_ipc::error_chain(&e))
    }

    /// Looks for the planner's answer; a plan becomes the trajectory to execute.
    fn poll_planning(&mut self) {
        let Phase::Planning { pending, sent, .. } = &self.phase else {
            return;
        };
        let outcome = match pending.try_receive() {
            Ok(Some(reply)) => Some(self.execute(&reply)),
            Ok(None) if sent.elapsed() > PLANNER_TIMEOUT => Some(Err(format!(
                "the planner did not answer within {} s",
                PLANNER_TIMEOUT.as_secs()
            ))),
            Ok(None) if !pending.is_connected() => {
                Some(Err("the planner dropped the request".to_string()))
            }
            Ok(None) => None,
            Err(e) => Some(Err(pbt_ipc::error_chain(&e))),
        };
        let Some(outcome) = outcome else {
            return;
        };
        let Phase::Planning { name, place, .. } = std::mem::replace(&mut self.phase, Phase::Next)
        else {
            return;
        };
        match outcome {
            Ok((id, dur)) => self.phase = Phase::executing(id, dur, place),
            Err(why) => self.fail(format!("{name}: {why}")),
        }
    }

    /// Publishes an excitation's segments for execution under a trajectory id of the runner's
    /// own (`0xE` in the top byte: never one of the planner's): its id and duration `[s]`.
    fn play(&mut self, segments: &[pbt_msgs::TrajectorySegment]) -> Result<(u64, f64), String> {
        let id = (0xE_u64 << 56) | (u64::from(std::process::id()) << 20) | self.next_request;
        self.next_request += 1;
        let mut duration = 0.0;
        for seg in segments {
            let mut seg = *seg;
            seg.trajectory_id = id;
            duration += seg.duration_ns as f64 * 1e-9;
            self.trajectory
                .publish(&seg)
                .map_err(|e| pbt_ipc::error_chain(&e))?;
        }
        Ok((id, duration))
    }

    /// Publishes a planner reply's trajectory for execution: its id and duration `[s]`.
    fn execute(&self, reply: &PlannerReply) -> Result<(u64, f64), String> {
        if reply.status() != ReplyStatus::Ok {
            return Err(format!(
                "planner: {} ({})",
                reply.message.as_str(),
                reply.status().name()
            ));
        }
        let mut duration = 0.0;
        for seg in reply.segments() {
            duration += seg.duration_ns as f64 * 1e-9;
            self.trajectory
                .publish(seg)
                .map_err(|e| pbt_ipc::error_chain(&e))?;
        }
        Ok((reply.trajectory_id, duration))
    }
}

/// An excitation as the executor's quintic segments (at most [`pbt_msgs::MAX_SEGMENTS`]), each
/// matching the Fourier series' q, q̇, q̈ at both ends, and its start `q(0)` (where it also
/// ends, at rest).
pub fn excitation_segments(
    ex: &pbt_identification::ExcitationFile,
    spec: &ArmSpec,
) -> Result<(Vec<f64>, Vec<pbt_msgs::TrajectorySegment>), String> {
    let f = &ex.fourier;
    let modes: ModeString = ex.modes.parse().map_err(|e| format!("modes: {e}"))?;
    if modes.len() != spec.n_units() {
        return Err(format!(
            "modes {modes}: the arm has {} units",
            spec.n_units()
        ));
    }
    let n = spec.dof();
    if f.q0.len() != n {
        return Err(format!("{} joints, the arm has {n}", f.q0.len()));
    }
    if n > MAX_JOINTS {
        return Err(format!(
            "{n} joints; a trajectory carries at most {MAX_JOINTS}"
        ));
    }
    let count = pbt_msgs::MAX_SEGMENTS;
    let total = ex.duration_s();
    let h = total / count as f64;
    let mut segments = Vec::with_capacity(count);
    for k in 0..count {
        let (t0, t1) = (k as f64 * h, (k + 1) as f64 * h);
        let (q0, qd0, qdd0) = f.eval(t0);
        let (q1, qd1, qdd1) = f.eval(t1);
        let mut seg = pbt_msgs::TrajectorySegment {
            segment_index: k as u32,
            segment_count: count as u32,
            n_joints: n as u8,
            modes: modes.to_bits(),
            duration_ns: (h * 1e9).round() as u64,
            ..Default::default()
        };
        seg.q_start[..n].copy_from_slice(&q0);
        seg.qd_start[..n].copy_from_slice(&qd0);
        seg.qdd_start[..n].copy_from_slice(&qdd0);
        seg.q_end[..n].copy_from_slice(&q1);
        seg.qd_end[..n].copy_from_slice(&qd1);
        seg.qdd_end[..n].copy_from_slice(&qdd1);
        segments.push(seg);
    }
    Ok((f.eval(0.0).0, segments))
}
