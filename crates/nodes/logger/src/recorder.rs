//! [`Recorder`]: turns samples into rerun rows (time series, 3D, text) and flushes them in
//! columns.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use pbt_ipc::SeqStatus;
use pbt_kinematics::Arm;
use pbt_model::{ArmSpec, Mode, ModeString};
use pbt_msgs::{
    mode_from_code, monotonic_ns, ArmKinematics, Clutch, Control, DynamicsOutput, Event, EventKind,
    Heartbeat, ModuleCommand, ModuleState, NodeRunState, MAX_MOTORS, SEVERITY_CRITICAL,
    SEVERITY_WARNING,
};
use rerun::RecordingStream;

use crate::columns::{
    Level, Precision, Rate, RecordSeries, RowTime, ScalarSeries, StateSeries, TextSeries,
};
use crate::entity;
use crate::error::LogError;
use crate::geometry::{Geometry, GeometryOptions};
use crate::receiver::{Counters, Sample, Source, KINDS};
use crate::stats::Histogram;

/// The message type names the full-rate records are stored under (`ARCHETYPE:FIELD`).
pub const STATE_ARCHETYPE: &str = "pbt.ModuleState";
/// See [`STATE_ARCHETYPE`].
pub const COMMAND_ARCHETYPE: &str = "pbt.ModuleCommand";
/// See [`STATE_ARCHETYPE`].
pub const DYNAMICS_ARCHETYPE: &str = "pbt.DynamicsOutput";
/// See [`STATE_ARCHETYPE`].
pub const KINEMATICS_ARCHETYPE: &str = "pbt.ArmKinematics";

struct ModuleSeries {
    /// `q` [φ, θ], `q_rate`, `motor_current` of every state.
    state: RecordSeries,
    temperature: ScalarSeries,
    mode: StateSeries,
    clutch: StateSeries,
    fault_flags: ScalarSeries,
    /// `q`, `q_rate`, `torque_ff` setpoints of every command.
    cmd: RecordSeries,
    cmd_control: StateSeries,
    cmd_mode_request: StateSeries,
    torque_limit: ScalarSeries,
    restarts: ScalarSeries,
    missed: ScalarSeries,
    motor_names: Vec<String>,
    peak_torque_nm: Vec<f64>,
    fault_text: String,
    restarts_n: u64,
    missed_n: u64,
    last_state: Option<ModuleState>,
    last_seen: Option<Instant>,
    last_dynamics: Option<RowTime>,
}

impl ModuleSeries {
    fn new(k: usize, spec: &ArmSpec) -> Self {
        let m = |leaf: &str| entity::module(k, leaf);
        let (motor_names, peak) = motors_of(spec, k);
        let names: Vec<&str> = motor_names.iter().map(String::as_str).collect();
        Self {
            state: RecordSeries::new(
                m("state"),
                STATE_ARCHETYPE,
                &[
                    ("q", Precision::F64),
                    ("q_rate", Precision::F32),
                    ("motor_current", Precision::F32),
                ],
            ),
            temperature: ScalarSeries::new(m("motor_temperature"), &names, Rate::OnChange, true),
            mode: StateSeries::new(m("mode")),
            clutch: StateSeries::new(m("clutch")),
            fault_flags: ScalarSeries::new(m("fault_flags"), &["fault bits"], Rate::OnChange, true),
            cmd: RecordSeries::new(
                m("cmd"),
                COMMAND_ARCHETYPE,
                &[
                    ("q", Precision::F32),
                    ("q_rate", Precision::F32),
                    ("torque_ff", Precision::F32),
                ],
            )
            .without_seq(),
            cmd_control: StateSeries::new(m("cmd/control")),
            cmd_mode_request: StateSeries::new(m("cmd/mode_request")),
            torque_limit: ScalarSeries::new(
                m("motor_torque_limit"),
                &names
                    .iter()
                    .map(|n| format!("{n} peak"))
                    .collect::<Vec<_>>()
                    .iter()
                    .map(String::as_str)
                    .collect::<Vec<_>>(),
                Rate::Full,
                true,
            ),
            restarts: ScalarSeries::new(
                m("restarts"),
                &["publisher restarts"],
                Rate::OnChange,
                true,
            ),
            missed: ScalarSeries::new(m("missed"), &["state samples missed"], Rate::OnChange, true),
            motor_names,
            peak_torque_nm: peak,
            fault_text: String::new(),
            restarts_n: 0,
            missed_n: 0,
            last_state: None,
            last_seen: None,
            last_dynamics: None,
        }
    }

    fn records(&mut self) -> [&mut RecordSeries; 2] {
        [&mut self.state, &mut self.cmd]
    }

    /// The series that change slowly or are logged at the 3D rate at most.
    fn scalars(&mut self) -> [&mut ScalarSeries; 5] {
        [
            &mut self.temperature,
            &mut self.fault_flags,
            &mut self.torque_limit,
            &mut self.restarts,
            &mut self.missed,
        ]
    }

    fn states(&mut self) -> [&mut StateSeries; 4] {
        [
            &mut self.mode,
            &mut self.clutch,
            &mut self.cmd_control,
            &mut self.cmd_mode_request,
        ]
    }
}

/// The arm's dynamics record: the smallest margin, then each module's joint and motor torques.
fn dynamics_record(n_units: usize) -> RecordSeries {
    let names: Vec<(String, String)> = (1..=n_units)
        .map(|k| (format!("joint_torque_{k}"), format!("motor_torque_{k}")))
        .collect();
    let mut fields = vec![("min_torque_margin", Precision::F32)];
    for (joint, motor) in &names {
        fields.push((joint.as_str(), Precision::F32));
        fields.push((motor.as_str(), Precision::F32));
    }
    RecordSeries::new(entity::arm("dynamics"), DYNAMICS_ARCHETYPE, &fields).without_seq()
}

/// Motor names and peak torques of unit `k` in `ModuleState` order: base, linear…, bending….
pub(crate) fn motors_of(spec: &ArmSpec, k: usize) -> (Vec<String>, Vec<f64>) {
    let Some(u) = spec.units.get(k - 1) else {
        return (Vec::new(), Vec::new());
    };
    let mut names = vec!["base".to_string()];
    let mut refs = vec![&u.motors.base];
    let lin = u.motors.linear.len();
    for (i, r) in u.motors.linear.iter().enumerate() {
        names.push(if lin == 1 {
            "linear".into()
        } else {
            format!("linear{}", i + 1)
        });
        refs.push(r);
    }
    let ben = u.motors.bending.len();
    for (i, r) in u.motors.bending.iter().enumerate() {
        names.push(if ben == 1 {
            "bending".into()
        } else {
            format!("bending{}", i + 1)
        });
        refs.push(r);
    }
    let peak = refs
        .iter()
        .map(|r| {
            spec.motor_spec(&r.model)
                .map_or(f64::NAN, |m| m.peak_torque_nm)
        })
        .collect();
    (names, peak)
}

struct NodeSeries {
    state: StateSeries,
    jitter: ScalarSeries,
    exec: ScalarSeries,
    period: ScalarSeries,
    missed: ScalarSeries,
    restarts: ScalarSeries,
    pid: u32,
    restarts_n: u64,
}

impl NodeSeries {
    fn new(name: &str) -> Self {
        let n = |metric: &str| entity::node(name, metric);
        let l = |what: &str| format!("{name} {what}");
        Self {
            state: StateSeries::new(n("state")),
            jitter: ScalarSeries::new(n("jitter_us"), &[&l("mean"), &l("max")], Rate::Full, false),
            exec: ScalarSeries::new(n("exec_us"), &[&l("mean"), &l("max")], Rate::Full, false),
            period: ScalarSeries::new(
                n("period_us"),
                &[&l("configured"), &l("measured")],
                Rate::Full,
                false,
            ),
            missed: ScalarSeries::new(
                n("missed_cycles"),
                &[&l("missed cycles"), &l("overruns")],
                Rate::OnChange,
                true,
            ),
            restarts: ScalarSeries::new(n("restarts"), &[&l("restarts")], Rate::OnChange, true),
            pid: 0,
            restarts_n: 0,
        }
    }
}

/// What the recorder did, for the summary and the tests.
#[derive(Debug, Clone, Default)]
pub struct RecorderStats {
    /// Samples ingested per kind of topic (`receiver::KINDS` order).
    pub ingested: [u64; 8],
    /// Samples that never arrived (gaps in the sequence numbers) per kind.
    pub missed: [u64; 8],
    /// Publisher restarts seen (a sequence starting over, a new publisher after the first).
    pub restarts: u64,
    /// Lag from a sample's stamp to the writer taking it `[ns]`.
    pub ingest_lag: Histogram,
    /// Lag from a sample's stamp to its rows being handed to rerun `[ns]` (per flush: the
    /// oldest row's).
    pub flush_lag: Histogram,
    /// 3D frames logged.
    pub geometry_frames: u64,
    /// Rows per entity path (time series and transforms).
    pub rows: BTreeMap<String, u64>,
}

impl RecorderStats {
    /// All samples ingested.
    pub fn ingested_total(&self) -> u64 {
        self.ingested.iter().sum()
    }

    /// All samples missed upstream.
    pub fn missed_total(&self) -> u64 {
        self.missed.iter().sum()
    }
}

/// Settings of a [`Recorder`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecorderOptions {
    /// The 3D part.
    pub geometry: GeometryOptions,
    /// How often the slow series (3D, health, temperatures, the logger's own counters) go to
    /// rerun; the full-rate records, events and notes go at every flush. Each hand-over is a
    /// chunk of ~1 kB of framing per entity, which at 10–50 rows a second outweighs the rows.
    pub slow_flush: Duration,
}

/// Turns samples into rerun data.
pub struct Recorder {
    rec: RecordingStream,
    spec: ArmSpec,
    geometry: Geometry,
    planned: crate::geometry::PlannedPaths,
    modules: Vec<ModuleSeries>,
    /// `ee_position` and `manipulability` of every valid kinematics output.
    kinematics: RecordSeries,
    kin_valid: ScalarSeries,
    /// `min_torque_margin`, and per module `joint_torque_K` [τφ, τθ] and `motor_torque_K`, of
    /// every dynamics output.
    dynamics: RecordSeries,
    nodes: BTreeMap<String, NodeSeries>,
    events: TextSeries,
    log: TextSeries,
    logger_samples: ScalarSeries,
    logger_dropped: ScalarSeries,
    logger_missed: ScalarSeries,
    logger_lag: ScalarSeries,
    logger_queue: ScalarSeries,
    counters: Arc<Counters>,
    host_q: Vec<f64>,
    stats: RecorderStats,
    tick: i64,
    slow_flush: Duration,
    last_slow_flush: Instant,
    interval_lag: Histogram,
    oldest_unflushed_ns: Option<u64>,
    last_log_ns: [u64; 8],
    suppressed: u64,
    seen: BTreeSet<Source>,
    world: crate::world::WorldView,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("arm", &self.spec.name)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Recorder {
    /// A recorder for `spec` writing to `rec`; logs the static scene setup at once.
    pub fn new(
        rec: RecordingStream,
        spec: &ArmSpec,
        opts: RecorderOptions,
        counters: Arc<Counters>,
    ) -> Result<Self, LogError> {
        rec.log_static(entity::WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
            .map_err(|e| LogError::rerun(entity::WORLD, e))?;
        if let Some(name) = &spec.scene {
            // The launch checked the scene already; a logger started alone says why it cannot.
            let scene = pbt_scene::resolve(name).map_err(|e| LogError::Scene {
                name: name.clone(),
                reason: e.to_string(),
            })?;
            crate::scene::log_scene(&rec, &scene)?;
        }
        let modules = (1..=spec.n_units())
            .map(|k| ModuleSeries::new(k, spec))
            .collect();
        let host_dof = spec.host_dof();
        let host_q = spec.q0.iter().take(host_dof).copied().collect::<Vec<_>>();
        let host_q = if host_q.len() == host_dof {
            host_q
        } else {
            vec![0.0; host_dof]
        };
        let geometry = Geometry::new(Arm::new(spec), opts.geometry);
        let geometry_period_ns = geometry.period_ns();
        Ok(Self {
            geometry,
            planned: crate::geometry::PlannedPaths::new(Arm::new(spec)),
            modules,
            kinematics: RecordSeries::new(
                entity::arm("kinematics"),
                KINEMATICS_ARCHETYPE,
                &[
                    ("ee_position", Precision::F32),
                    ("manipulability", Precision::F32),
                ],
            )
            .without_seq(),
            kin_valid: ScalarSeries::new(
                entity::arm("kinematics_valid"),
                &["valid"],
                Rate::OnChange,
                true,
            ),
            dynamics: dynamics_record(spec.n_units()),
            nodes: BTreeMap::new(),
            events: TextSeries::new(entity::EVENTS),
            log: TextSeries::new(entity::LOGGER_LOG),
            logger_samples: ScalarSeries::new(
                entity::logger("samples"),
                &["received", "ingested"],
                Rate::Full,
                false,
            ),
            logger_dropped: ScalarSeries::new(
                entity::logger("dropped"),
                &["queue full", "missed upstream"],
                Rate::Full,
                true,
            ),
            logger_missed: ScalarSeries::new(
                entity::logger("missed_by_topic"),
                &KINDS,
                Rate::OnChange,
                true,
            ),
            logger_lag: ScalarSeries::new(
                entity::logger("lag_ms"),
                &["mean", "max"],
                Rate::Full,
                false,
            ),
            logger_queue: ScalarSeries::new(
                entity::logger("queue"),
                &["queued"],
                Rate::Full,
                false,
            ),
            counters,
            host_q,
            stats: RecorderStats::default(),
            tick: 0,
            slow_flush: opts.slow_flush,
            last_slow_flush: Instant::now(),
            interval_lag: Histogram::default(),
            oldest_unflushed_ns: None,
            last_log_ns: [0; 8],
            suppressed: 0,
            seen: BTreeSet::new(),
            world: crate::world::WorldView::new(geometry_period_ns),
            spec: spec.clone(),
            rec,
        })
    }

    /// The recording stream.
    pub fn stream(&self) -> &RecordingStream {
        &self.rec
    }

    /// Statistics so far.
    pub fn stats(&self) -> RecorderStats {
        let mut s = self.stats.clone();
        s.geometry_frames = self.geometry.frames_logged();
        s.rows = self.rows();
        s
    }

    fn rows(&self) -> BTreeMap<String, u64> {
        let mut rows = self.geometry.rows();
        let mut add = |path: &str, n: u64| {
            rows.insert(path.to_string(), n);
        };
        for m in &self.modules {
            for s in [&m.state, &m.cmd] {
                add(s.path(), s.rows());
            }
            for s in [&m.temperature, &m.fault_flags] {
                add(s.path(), s.rows());
            }
        }
        add(self.kinematics.path(), self.kinematics.rows());
        add(self.dynamics.path(), self.dynamics.rows());
        for (i, m) in self.modules.iter().enumerate() {
            rows.insert(entity::module(i + 1, "mode"), m.mode.rows());
            rows.insert(entity::module(i + 1, "clutch"), m.clutch.rows());
        }
        rows.insert(entity::EVENTS.to_string(), self.events.rows());
        rows.insert("world".to_string(), self.world.rows());
        rows
    }

    /// Takes one sample.
    pub fn ingest(&mut self, sample: Sample) -> Result<(), LogError> {
        let now = monotonic_ns();
        let h = *sample.header();
        let source = sample.source();
        let kind = kind_index(source);
        self.stats.ingested[kind] += 1;
        let lag = now.saturating_sub(h.stamp_ns);
        self.stats.ingest_lag.record(lag);
        self.interval_lag.record(lag);
        self.oldest_unflushed_ns = Some(
            self.oldest_unflushed_ns
                .map_or(h.stamp_ns, |o| o.min(h.stamp_ns)),
        );
        let t = RowTime::of(&h);
        match sample {
            Sample::State(k, s, st) => {
                self.sequence(source, t, st);
                self.state(k, t, &s)?;
            }
            Sample::Command(k, c, st) => {
                self.sequence(source, t, st);
                self.command(k, t, &c)?;
            }
            Sample::Kinematics(k, st) => {
                self.sequence(source, t, st);
                self.kinematics(t, &k)?;
            }
            Sample::Dynamics(d, st) => {
                self.sequence(source, t, st);
                self.dynamics(t, &d)?;
            }
            Sample::Heartbeat(hb, st) => {
                // Every node publishes here: a new publisher is a new process, not a restart of
                // the topic; the heartbeat's pid tells restarts apart.
                if let SeqStatus::Gap { missed } = st {
                    self.stats.missed[kind] += missed;
                }
                self.heartbeat(t, &hb)?;
            }
            Sample::Trajectory(seg, st) => {
                if let SeqStatus::Gap { missed } = st {
                    self.stats.missed[kind] += missed;
                }
                if let Some(path) = self.planned.add(&seg) {
                    self.geometry.log_planned_path(&self.rec, t, path)?;
                }
            }
            Sample::World(w, _) => {
                // Latest value: the logger takes the newest of each poll, so gaps are expected.
                self.world.log(&self.rec, t, &w)?;
            }
            Sample::Event(e, st) => {
                if let SeqStatus::Gap { missed } = st {
                    self.stats.missed[kind] += missed;
                    self.note(
                        t,
                        Level::Warn,
                        format!("events: {missed} event(s) lost before this one"),
                    );
                }
                self.event(t, &e);
            }
        }
        Ok(())
    }

    fn sequence(&mut self, source: Source, t: RowTime, st: SeqStatus) {
        let kind = kind_index(source);
        match st {
            SeqStatus::Gap { missed } => {
                self.stats.missed[kind] += missed;
                if let Source::State(k) = source {
                    if let Some(m) = self.modules.get_mut(usize::from(k).wrapping_sub(1)) {
                        m.missed_n += missed;
                    }
                }
                self.note_limited(
                    kind,
                    t,
                    Level::Warn,
                    format!(
                        "{}: {missed} sample(s) missed before seq {}",
                        source.topic(),
                        t.seq
                    ),
                );
            }
            SeqStatus::Restarted { previous } => {
                self.stats.restarts += 1;
                self.restarted(source);
                self.note(
                    t,
                    Level::Warn,
                    format!(
                        "{}: publisher restarted (seq {previous} → {})",
                        source.topic(),
                        t.seq
                    ),
                );
            }
            SeqStatus::NewPublisher => {
                if !self.seen.insert(source) {
                    // A new publisher port on a topic that had one: its process restarted.
                    self.stats.restarts += 1;
                    self.restarted(source);
                    self.note(
                        t,
                        Level::Warn,
                        format!(
                            "{}: new publisher (restarted process) at seq {}",
                            source.topic(),
                            t.seq
                        ),
                    );
                } else if t.seq > 1 {
                    self.note(
                        t,
                        Level::Info,
                        format!("{}: joined at seq {} (earlier samples were sent before the logger subscribed)", source.topic(), t.seq),
                    );
                }
            }
            _ => {}
        }
    }

    fn restarted(&mut self, source: Source) {
        if let Source::State(k) = source {
            if let Some(m) = self.modules.get_mut(usize::from(k).wrapping_sub(1)) {
                m.restarts_n += 1;
            }
        }
    }

    fn state(&mut self, k: u8, t: RowTime, s: &ModuleState) -> Result<(), LogError> {
        let i = usize::from(k).wrapping_sub(1);
        let Some(m) = self.modules.get_mut(i) else {
            return Ok(());
        };
        let rec = &self.rec;
        let motors = s.motors();
        if motors.len() != m.motor_names.len() {
            let names: Vec<String> = (0..motors.len())
                .map(|j| {
                    m.motor_names
                        .get(j)
                        .cloned()
                        .unwrap_or_else(|| format!("motor{}", j + 1))
                })
                .collect();
            m.temperature.set_names(names);
        }
        let mut buf = [0.0f64; MAX_MOTORS];
        for (b, mo) in buf.iter_mut().zip(motors) {
            *b = f64::from(mo.current_a);
        }
        m.state.push(
            rec,
            t,
            &[
                &[s.phi_rad, s.theta_rad],
                &[s.phi_rate_rad_s, s.theta_rate_rad_s],
                &buf[..motors.len()],
            ],
        )?;
        // At 0.1 °C, on change: the motors report whole degrees; a simulated thermal model's
        // drift would otherwise be a row per state.
        for (b, mo) in buf.iter_mut().zip(motors) {
            *b = (f64::from(mo.temperature_c) * 10.0).round() / 10.0;
        }
        m.temperature.push(rec, t, &buf[..motors.len()])?;
        m.mode.push(
            t,
            mode_from_code(s.mode).map_or("?", |md| if md == Mode::Bending { "B" } else { "P" }),
        );
        m.clutch.push(t, Clutch::from_code(s.clutch).name());
        m.fault_flags.push(rec, t, &[f64::from(s.fault_flags)])?;
        m.restarts.push(rec, t, &[m.restarts_n as f64])?;
        m.missed.push(rec, t, &[m.missed_n as f64])?;
        let text = s.fault_text.as_str();
        if text != m.fault_text {
            let line = if text.is_empty() {
                format!("module {k}: fault cleared")
            } else {
                format!("module {k}: fault 0x{:x}: {text}", s.fault_flags)
            };
            m.fault_text = text.to_string();
            self.events.push(
                t,
                if text.is_empty() {
                    Level::Info
                } else {
                    Level::Warn
                },
                line,
            );
        }
        m.last_state = Some(*s);
        let now = Instant::now();
        m.last_seen = Some(now);
        if self.geometry.due(t.stamp_ns) && self.triggers_geometry(i, now) {
            self.emit_geometry(t)?;
        }
        Ok(())
    }

    /// 3D frames are triggered by the lowest-numbered module that is publishing (a sample
    /// taken within the last 0.5 s of the logger's clock): normally module 1, so that a frame's
    /// `stamp` and `seq` are those of one module-1 sample, whatever order the topics are read
    /// in and however the publishers stall. The fallback keeps the 3D view alive when module 1's
    /// driver is down.
    fn triggers_geometry(&self, index: usize, now: Instant) -> bool {
        let first_alive = self.modules.iter().position(|m| {
            m.last_seen.is_some_and(|seen| {
                now.saturating_duration_since(seen) < Duration::from_millis(500)
            })
        });
        first_alive.is_none_or(|f| f == index)
    }

    /// Logs a 3D frame at `at` (the triggering sample's stamp and sequence number) from the newest
    /// state of every module (host joints from the newest kinematics, or `q0`).
    fn emit_geometry(&mut self, at: RowTime) -> Result<(), LogError> {
        let mut q = self.host_q.clone();
        let mut modes = Vec::with_capacity(self.modules.len());
        let host = self.spec.host_dof();
        for (i, m) in self.modules.iter().enumerate() {
            match &m.last_state {
                Some(s) => {
                    q.push(s.phi_rad);
                    q.push(s.theta_rad);
                    modes.push(mode_from_code(s.mode).unwrap_or(Mode::Prismatic));
                }
                None => {
                    q.push(self.spec.q0.get(host + 2 * i).copied().unwrap_or(0.0));
                    q.push(self.spec.q0.get(host + 2 * i + 1).copied().unwrap_or(0.0));
                    modes.push(self.spec.modes.get(i).unwrap_or(Mode::Prismatic));
                }
            }
        }
        let Ok(modes) = ModeString::new(modes) else {
            return Ok(());
        };
        if !self.geometry.emit(&self.rec, at, &q, &modes)? {
            let (n, why) = self.geometry.refused();
            if n == 1 || n % 1000 == 0 {
                let why = why.unwrap_or("").to_string();
                self.note(
                    at,
                    Level::Warn,
                    format!("3D: kinematics refused the joint vector ({n}×): {why}"),
                );
            }
        }
        Ok(())
    }

    fn command(&mut self, k: u8, t: RowTime, c: &ModuleCommand) -> Result<(), LogError> {
        let Some(m) = self.modules.get_mut(usize::from(k).wrapping_sub(1)) else {
            return Ok(());
        };
        let rec = &self.rec;
        m.cmd.push(
            rec,
            t,
            &[
                &[c.phi_rad, c.theta_rad],
                &[c.phi_rate_rad_s, c.theta_rate_rad_s],
                &[c.phi_torque_ff_nm, c.theta_torque_ff_nm],
            ],
        )?;
        m.cmd_control.push(t, Control::from_code(c.control).name());
        m.cmd_mode_request.push(
            t,
            match c.mode_request() {
                None => "keep",
                Some(Mode::Prismatic) => "P",
                Some(Mode::Bending) => "B",
            },
        );
        Ok(())
    }

    fn kinematics(&mut self, t: RowTime, k: &ArmKinematics) -> Result<(), LogError> {
        let rec = &self.rec;
        self.kin_valid.push(rec, t, &[f64::from(k.valid)])?;
        if k.valid == 0 {
            return Ok(());
        }
        self.kinematics
            .push(rec, t, &[&k.ee.position_m, &[k.manipulability]])?;
        let host = self.spec.host_dof();
        if host > 0 && usize::from(k.n_joints) >= host {
            self.host_q.clear();
            self.host_q.extend_from_slice(&k.q[..host]);
        }
        Ok(())
    }

    fn dynamics(&mut self, t: RowTime, d: &DynamicsOutput) -> Result<(), LogError> {
        let host = self.spec.host_dof();
        let units = usize::from(d.n_units).min(self.modules.len());
        let mut fields: Vec<&[f64]> = Vec::with_capacity(1 + 2 * self.modules.len());
        let margin = [d.min_margin];
        fields.push(&margin);
        for (i, m) in self.modules.iter_mut().enumerate() {
            let j = host + 2 * i;
            if i < units && j + 1 < d.joint_torque_nm.len() {
                let n = m.motor_names.len().min(MAX_MOTORS);
                fields.push(&d.joint_torque_nm[j..j + 2]);
                fields.push(&d.motor_torque_nm[i][..n]);
                m.last_dynamics = Some(t);
            } else {
                fields.push(&[]);
                fields.push(&[]);
            }
        }
        self.dynamics.push(&self.rec, t, &fields)
    }

    fn heartbeat(&mut self, t: RowTime, hb: &Heartbeat) -> Result<(), LogError> {
        let name = hb.node_name.as_str().to_string();
        let rec = &self.rec;
        let n = self
            .nodes
            .entry(name.clone())
            .or_insert_with(|| NodeSeries::new(&name));
        let mut restarted = None;
        if n.pid != 0 && hb.pid != n.pid {
            n.restarts_n += 1;
            restarted = Some((n.pid, hb.pid));
        }
        n.pid = hb.pid;
        n.state.push(t, NodeRunState::from_code(hb.state).name());
        let us = |ns: u64| ns as f64 / 1e3;
        n.jitter
            .push(rec, t, &[us(hb.jitter_mean_ns), us(hb.jitter_max_ns)])?;
        n.exec
            .push(rec, t, &[us(hb.exec_mean_ns), us(hb.exec_max_ns)])?;
        n.period
            .push(rec, t, &[us(hb.period_ns), us(hb.measured_period_ns)])?;
        n.missed
            .push(rec, t, &[hb.missed_cycles as f64, hb.overruns as f64])?;
        n.restarts.push(rec, t, &[n.restarts_n as f64])?;
        if let Some((old, new)) = restarted {
            self.stats.restarts += 1;
            self.events.push(
                t,
                Level::Warn,
                format!("node {name} restarted: pid {old} → {new}"),
            );
        }
        Ok(())
    }

    fn event(&mut self, t: RowTime, e: &Event) {
        let level = match e.severity {
            SEVERITY_CRITICAL => Level::Critical,
            SEVERITY_WARNING => Level::Warn,
            _ => Level::Info,
        };
        let kind = e.kind().map_or("unknown", EventKind::name);
        let mut line = format!("[{}] {kind}", e.source.as_str());
        if e.module != 0 {
            line.push_str(&format!(" module {}", e.module));
        }
        let text = e.text.as_str();
        if !text.is_empty() {
            line.push_str(": ");
            line.push_str(text);
        }
        if e.code != 0 || e.value != 0 {
            line.push_str(&format!(" (code 0x{:x}, value {})", e.code, e.value));
        }
        self.events.push(t, level, line);
    }

    fn note(&mut self, t: RowTime, level: Level, text: String) {
        self.log.push(t, level, text);
    }

    /// A note at most once per second of sample time per kind of topic (gaps can come in
    /// floods); the suppressed ones are counted in the next note.
    fn note_limited(&mut self, kind: usize, t: RowTime, level: Level, text: String) {
        let stamp = t.stamp_ns.max(0) as u64;
        if self.last_log_ns[kind] != 0 && stamp < self.last_log_ns[kind] + 1_000_000_000 {
            self.suppressed += 1;
            return;
        }
        self.last_log_ns[kind] = stamp;
        let text = if self.suppressed > 0 {
            let s = std::mem::take(&mut self.suppressed);
            format!("{text} (and {s} similar notes suppressed)")
        } else {
            text
        };
        self.note(t, level, text);
    }

    /// Hands the buffered full-rate rows, events and notes to rerun, and the slow series too
    /// when [`RecorderOptions::slow_flush`] has passed since they last went (every row with
    /// `all`); logs the logger's own counters (on the logger's monotonic clock, `seq` = flush
    /// count).
    pub fn flush(&mut self, all: bool) -> Result<(), LogError> {
        let now = monotonic_ns();
        self.tick += 1;
        let t = RowTime {
            stamp_ns: i64::try_from(now).unwrap_or(i64::MAX),
            seq: self.tick,
        };
        let c = &self.counters;
        let received = c.received_total() as f64;
        let dropped = c.dropped_total() as f64;
        let rec = &self.rec;
        self.logger_samples
            .push(rec, t, &[received, self.stats.ingested_total() as f64])?;
        self.logger_dropped
            .push(rec, t, &[dropped, self.stats.missed_total() as f64])?;
        let missed: Vec<f64> = self.stats.missed.iter().map(|&m| m as f64).collect();
        self.logger_missed.push(rec, t, &missed)?;
        if self.interval_lag.count() > 0 {
            let ms = |ns: u64| ns as f64 / 1e6;
            self.logger_lag.push(
                rec,
                t,
                &[ms(self.interval_lag.mean()), ms(self.interval_lag.max())],
            )?;
            self.interval_lag = Histogram::default();
        }
        self.logger_queue.push(rec, t, &[c.queued() as f64])?;
        let dropped_now = c
            .dropped
            .iter()
            .map(|d| d.load(Ordering::Relaxed))
            .sum::<u64>();
        if dropped_now > 0 && self.tick % 10 == 0 {
            // Visible in the text log too, at most every 10 flushes.
            let per_kind: Vec<String> = KINDS
                .iter()
                .zip(&c.dropped)
                .filter(|(_, d)| d.load(Ordering::Relaxed) > 0)
                .map(|(k, d)| format!("{k} {}", d.load(Ordering::Relaxed)))
                .collect();
            self.log.push(
                t,
                Level::Warn,
                format!("logger queue full: dropped so far: {}", per_kind.join(", ")),
            );
        }
        for m in &mut self.modules {
            for s in m.records() {
                s.flush(&self.rec)?;
            }
            // State lanes have a row per change only: no chunk without one.
            for s in m.states() {
                s.flush(&self.rec)?;
            }
        }
        self.kinematics.flush(&self.rec)?;
        self.dynamics.flush(&self.rec)?;
        self.events.flush(&self.rec)?;
        self.log.flush(&self.rec)?;
        if all || self.last_slow_flush.elapsed() >= self.slow_flush {
            self.last_slow_flush = Instant::now();
            self.flush_slow()?;
        }
        if let Some(oldest) = self.oldest_unflushed_ns.take() {
            self.stats
                .flush_lag
                .record(monotonic_ns().saturating_sub(oldest));
        }
        Ok(())
    }

    fn flush_slow(&mut self) -> Result<(), LogError> {
        for m in &mut self.modules {
            // One limit row per slow flush at the newest dynamics sample: the limit lines span
            // the plot.
            if let (Some(tl), false) = (m.last_dynamics.take(), m.peak_torque_nm.is_empty()) {
                let peak = m.peak_torque_nm.clone();
                m.torque_limit.push(&self.rec, tl, &peak)?;
            }
            for s in m.scalars() {
                s.flush(&self.rec)?;
            }
        }
        for s in [
            &mut self.kin_valid,
            &mut self.logger_samples,
            &mut self.logger_dropped,
            &mut self.logger_missed,
            &mut self.logger_lag,
            &mut self.logger_queue,
        ] {
            s.flush(&self.rec)?;
        }
        for n in self.nodes.values_mut() {
            n.state.flush(&self.rec)?;
            for s in [
                &mut n.jitter,
                &mut n.exec,
                &mut n.period,
                &mut n.missed,
                &mut n.restarts,
            ] {
                s.flush(&self.rec)?;
            }
        }
        self.geometry.flush(&self.rec)?;
        self.world.flush(&self.rec)?;
        Ok(())
    }

    /// The counters shared with the receiving thread.
    pub fn counters(&self) -> Arc<Counters> {
        self.counters.clone()
    }
}

fn kind_index(s: Source) -> usize {
    match s {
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
