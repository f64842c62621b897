//! The driver host's loop: one module, one plugin, on pbt-ipc.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use pbt_driver_sdk::{Commands, CycleTime, Feedback, HandOver, Lifecycle};
use pbt_ipc::{CycleOptions, CycleSummary, Flow, IncomingRequest, Node, SeqStatus};
use pbt_model::{ArmSpec, Mode};
use pbt_msgs::{Event, EventKind, FixedStr, Namespace};
use pbt_plugin_host::{
    prepare_now, resolve_plugin, switch, DriverInstance, PendingPrepare, Preparer, ProcStat,
};

use crate::control::{Controller, ControllerConfig, Notice};
use crate::error::HostError;
use crate::params::ModuleParams;
use crate::service::{
    driver_service, DriverReply, DriverRequest, REQUEST_RESET, REQUEST_STATUS, REQUEST_SWAP,
};

/// How to run one module's driver host.
#[derive(Debug, Clone)]
pub struct HostOptions {
    /// The arm's IPC namespace.
    pub namespace: Namespace,
    /// Module number k, 1-based.
    pub module: usize,
    /// The arm.
    pub arm: ArmSpec,
    /// Plugin name or path instead of the one in the arm config. By default, `None`.
    pub plugin: Option<String>,
    /// Loop rate `[Hz]`. By default, 1000.
    pub rate_hz: f64,
    /// Interlock, watchdog and tolerances.
    pub controller: ControllerConfig,
    /// Swap when the plugin file changes. By default, `false`.
    pub watch: bool,
    /// Stop after this many cycles. By default, `None`.
    pub max_cycles: Option<u64>,
    /// Cycles a new plugin must run without an error before the old one is let go; an error
    /// in that window rolls back to the old one. By default, 10.
    pub probation_cycles: u64,
    /// For benchmarks: swap every period, round robin over [`HostOptions::swap_plugins`].
    /// By default, `None`.
    pub swap_every: Option<Duration>,
    /// Libraries for `swap_every`.
    pub swap_plugins: Vec<PathBuf>,
    /// Keep every cycle's start lateness in the report. By default, `false`.
    pub record_lateness: bool,
    /// Print progress lines on stderr. By default, `true`.
    pub verbose: bool,
    /// Run the loop thread under SCHED_FIFO at this priority (1–99; needs root or
    /// CAP_SYS_NICE; a refusal is reported and the loop runs normally). By default, `None`.
    pub rt_priority: Option<i32>,
}

impl HostOptions {
    /// Options with every default for module `module` of `arm` in `namespace`.
    pub fn new(namespace: Namespace, arm: ArmSpec, module: usize) -> Self {
        Self {
            namespace,
            module,
            arm,
            plugin: None,
            rate_hz: 1000.0,
            controller: ControllerConfig::default(),
            watch: false,
            max_cycles: None,
            probation_cycles: 10,
            swap_every: None,
            swap_plugins: Vec::new(),
            record_lateness: false,
            verbose: true,
            rt_priority: None,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Deadline statistics of the loop.
    pub summary: CycleSummary,
    /// Swaps completed.
    pub swaps: u64,
    /// Swaps refused (load, configure, activate or probation failures).
    pub refused: u64,
    /// Loop time of each completed switch `[ns]`.
    pub switch_ns: Vec<u64>,
    /// Off-loop preparation time of each completed swap `[ns]`.
    pub prepare_ns: Vec<u64>,
    /// Each cycle's start lateness `[ns]` when recorded.
    pub lateness_ns: Vec<u64>,
    /// Module commands received.
    pub commands: u64,
    /// Commands missing in gaps of the sequence.
    pub commands_missed: u64,
    /// Process resources after start-up.
    pub start: ProcStat,
    /// Process resources at the end.
    pub end: ProcStat,
}

struct SwapJob {
    pending: PendingPrepare,
    path: PathBuf,
    requested: bool,
}

struct Probation {
    old: DriverInstance,
    left: u64,
    switch_ns: u64,
    prepare_ns: u64,
    path: PathBuf,
}

/// The mutable state of the loop, apart from the IPC ports.
struct State {
    module: usize,
    ctl: Controller,
    current: DriverInstance,
    current_path: PathBuf,
    preparer: Preparer,
    config_text: String,
    fb: Feedback,
    last_commands: Commands,
    swap: Option<SwapJob>,
    probation: Option<Probation>,
    driver_failed_at: Option<u64>,
    report_swaps: u64,
    report_refused: u64,
    switch_ns: Vec<u64>,
    prepare_ns: Vec<u64>,
    lateness: Vec<u64>,
    commands: u64,
    missed: u64,
    last_index: u64,
    verbose: bool,
    events: Vec<Event>,
    outcome: Option<(bool, String, u64, u64)>,
    watch: Option<FileWatch>,
}

struct FileWatch {
    path: PathBuf,
    id: Option<(u64, u64, i64, i64)>,
    changed: bool,
}

fn file_id(p: &Path) -> Option<(u64, u64, i64, i64)> {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(p).ok()?;
    Some((m.ino(), m.size(), m.mtime(), m.mtime_nsec()))
}

impl State {
    fn say(&self, text: &str) {
        if self.verbose {
            eprintln!("pbt-driver-host[module {}]: {text}", self.module);
        }
    }

    fn event(&mut self, kind: EventKind, code: u32, value: i64, text: &str) {
        let mut e = Event::new(kind, &format!("driver-{}", self.module), text);
        e.module = self.module as u16;
        e.code = code;
        e.value = value;
        self.events.push(e);
    }

    fn start_swap(&mut self, path: PathBuf, requested: bool) -> Result<(), String> {
        if self.swap.is_some() || self.probation.is_some() {
            return Err("a swap is already under way".to_string());
        }
        self.say(&format!("preparing {}", path.display()));
        let pending = self.preparer.prepare(&path, &self.config_text);
        self.swap = Some(SwapJob {
            pending,
            path,
            requested,
        });
        Ok(())
    }

    fn handover(&self, cycle: u64) -> HandOver {
        HandOver {
            feedback: self.fb,
            commands: self.last_commands,
            mode: u32::from(self.ctl.mode() == Mode::Bending),
            clutch: self.fb.clutch,
            cycle,
            now_ns: pbt_msgs::monotonic_ns(),
        }
    }

    fn refuse(&mut self, path: &Path, why: String, requested: bool) {
        self.report_refused += 1;
        let text = format!("swap to {} refused: {why}", path.display());
        self.say(&text);
        self.event(EventKind::Fault, pbt_msgs::fault::DRIVER, 0, &text);
        if requested {
            self.outcome = Some((false, text, 0, 0));
        }
    }

    /// The cycle boundary: switch to a prepared plugin, if one is ready.
    fn boundary(&mut self, cycle: u64, probation: u64) {
        let Some(job) = self.swap.as_ref() else {
            return;
        };
        let Some(result) = job.pending.try_take() else {
            return;
        };
        let job = self.swap.take().expect("checked above");
        let prepared = match result {
            Ok(p) => p,
            Err(e) => return self.refuse(&job.path, e.to_string(), job.requested),
        };
        let prepare_ns = (prepared.load_time + prepared.configure_time).as_nanos() as u64;
        let t0 = Instant::now();
        let h = self.handover(cycle);
        match switch(&mut self.current, prepared.instance, &h) {
            Ok(old) => {
                let switch_ns = t0.elapsed().as_nanos() as u64;
                self.probation = Some(Probation {
                    old,
                    left: probation.max(1),
                    switch_ns,
                    prepare_ns,
                    path: std::mem::replace(&mut self.current_path, job.path.clone()),
                });
            }
            Err(r) => {
                self.preparer.dispose(r.instance);
                self.refuse(&job.path, r.error.to_string(), job.requested);
            }
        }
    }

    /// Rolls back to the old plugin after the new one failed in probation.
    fn roll_back(&mut self, cycle: u64, why: String) {
        let Some(p) = self.probation.take() else {
            return;
        };
        let h = self.handover(cycle);
        let failed_path = std::mem::replace(&mut self.current_path, p.path.clone());
        match switch(&mut self.current, p.old, &h) {
            Ok(failed) => self.preparer.dispose(failed),
            Err(r) => {
                // The old one cannot take back over either: keep the failed one, faulted.
                self.current_path = failed_path.clone();
                self.preparer.dispose(r.instance);
            }
        }
        self.refuse(
            &failed_path,
            format!("failed in its first cycles: {why}"),
            true,
        );
    }
}

/// The hand-over that puts module `k` where the arm's newest kinematics sample says it is, if
/// the arm is running (a restart); `None` on a fresh start.
fn resume_handover(
    node: &Node,
    ns: &Namespace,
    arm: &ArmSpec,
    p: &ModuleParams,
    k: usize,
) -> Option<HandOver> {
    let sub = node.subscriber(&ns.kinematics()).ok()?;
    if sub.publishers() == 0 {
        return None;
    }
    let deadline = Instant::now() + Duration::from_millis(200);
    let kin = loop {
        if let Ok(Some(v)) = sub.latest_value() {
            break v;
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    if kin.valid == 0 || usize::from(kin.n_units) != arm.n_units() {
        return None;
    }
    let (jp, jt) = (arm.phi_index(k - 1), arm.theta_index(k - 1));
    let (phi, theta) = (kin.q[jp], kin.q[jt]);
    let mode = if kin.modes >> (k - 1) & 1 == 1 {
        Mode::Bending
    } else {
        Mode::Prismatic
    };
    let mut fb = Feedback {
        stamp_ns: pbt_msgs::monotonic_ns(),
        n_motors: p.n_motors() as u32,
        clutch: if mode == Mode::Bending {
            pbt_driver_sdk::clutch::ENGAGED
        } else {
            pbt_driver_sdk::clutch::RELEASED
        },
        ..Feedback::default()
    };
    fb.motors[p.base].position_rad = phi;
    let (drive, ratio) = p.drive(mode);
    for &i in drive {
        fb.motors[i].position_rad = ratio * theta;
    }
    let mut commands = Commands {
        n_motors: fb.n_motors,
        ..Commands::default()
    };
    for i in 0..p.n_motors() {
        commands.motors[i].position_rad = fb.motors[i].position_rad;
        commands.motors[i].mode = pbt_driver_sdk::motor_mode::POSITION;
    }
    Some(HandOver {
        feedback: fb,
        commands,
        mode: u32::from(mode == Mode::Bending),
        clutch: fb.clutch,
        cycle: 0,
        now_ns: fb.stamp_ns,
    })
}

fn wake_ns(rate_hz: f64) -> u64 {
    (1e9 / rate_hz.clamp(1.0, 100_000.0)) as u64
}

/// Runs module `opts.module`'s driver host until SIGINT/SIGTERM or `opts.max_cycles`.
pub fn run(opts: HostOptions) -> Result<RunReport, HostError> {
    pbt_ipc::init_logging();
    let k = opts.module;
    let params = ModuleParams::new(&opts.arm, k)?;
    let plugin = opts.plugin.clone().unwrap_or_else(|| params.plugin.clone());
    let path = resolve_plugin(&plugin)?;
    let config_text = params.config_text();
    let prepared = prepare_now(&path, &config_text).map_err(|source| HostError::Plugin {
        module: k,
        path: path.clone(),
        source,
    })?;
    let mut current = prepared.instance;
    let ns = opts.namespace.clone();
    let node = Node::new(&ns, &format!("driver-{k}"))?;
    // A host restarted inside a running arm resumes where its module was: the kinematics
    // process still holds the arm's newest joint vector. Real hardware ignores the hand-over
    // (its encoders know); the simulator continues from it instead of from q0.
    if let Some(h) = resume_handover(&node, &ns, &opts.arm, &params, k) {
        if current.takeover(&h).is_ok() && opts.verbose {
            eprintln!("pbt-driver-host[module {k}]: resuming from the arm's last state");
        }
    }
    current
        .activate()
        .map_err(|source| HostError::Activate { module: k, source })?;
    let state_pub = node.publisher(&ns.module_state(k)?)?;
    let cmd_sub = node.subscriber(&ns.module_command(k)?)?;
    let ev_sub = node.subscriber(&ns.events())?;
    let dyn_sub = node.subscriber(&ns.dynamics())?;
    let mut dynamics: Option<pbt_msgs::DynamicsOutput> = None;
    let (j_phi, j_theta) = (opts.arm.phi_index(k - 1), opts.arm.theta_index(k - 1));
    let ev_pub = node.publisher(&ns.events())?;
    let server = node.server(&driver_service(&ns, k)?)?;
    let period_ns = wake_ns(opts.rate_hz);
    let mut cycle_opts = CycleOptions::new(Duration::from_nanos(period_ns));
    cycle_opts.max_cycles = opts.max_cycles;
    let mut st = State {
        module: k,
        ctl: Controller::new(params, opts.controller),
        current,
        current_path: path.clone(),
        preparer: Preparer::new(),
        config_text,
        fb: Feedback::default(),
        last_commands: Commands::default(),
        swap: None,
        probation: None,
        driver_failed_at: None,
        report_swaps: 0,
        report_refused: 0,
        switch_ns: Vec::new(),
        prepare_ns: Vec::new(),
        lateness: Vec::with_capacity(if opts.record_lateness {
            opts.max_cycles.unwrap_or(600_000).min(10_000_000) as usize
        } else {
            0
        }),
        commands: 0,
        missed: 0,
        last_index: 0,
        verbose: opts.verbose,
        events: Vec::new(),
        outcome: None,
        watch: opts.watch.then(|| FileWatch {
            id: file_id(&path),
            path: path.clone(),
            changed: false,
        }),
    };
    let info = *st.current.plugin().info();
    st.say(&format!(
        "{} {} driving at {} Hz ({})",
        info.name(),
        info.version(),
        opts.rate_hz,
        path.display()
    ));
    if let Some(prio) = opts.rt_priority {
        match set_realtime(prio) {
            Ok(()) => st.say(&format!("loop thread under SCHED_FIFO priority {prio}")),
            Err(e) => st.say(&format!("SCHED_FIFO refused ({e}); running without")),
        }
    }
    let start = ProcStat::now();
    let mut waiting: Option<IncomingRequest<'_, DriverRequest, DriverReply>> = None;
    let mut next_bench_swap = opts.swap_every.map(|d| Instant::now() + d);
    let mut bench_i = 0usize;
    let probation_len = opts.probation_cycles;
    let summary = node.run_cycle(&cycle_opts, |cy| -> Result<Flow, HostError> {
        let now = pbt_msgs::monotonic_ns();
        let slots = (cy.index - st.last_index).max(1);
        st.last_index = cy.index;
        if opts.record_lateness {
            st.lateness.push(cy.lateness_ns);
        }
        let t = CycleTime {
            now_ns: now,
            period_ns: period_ns * slots,
            cycle: cy.index,
        };
        // 1. Cycle boundary: a prepared plugin takes over.
        st.boundary(cy.index, probation_len);
        // 2. Read.
        let mut fb = st.fb;
        let read = st.current.read(&t, &mut fb);
        let mut failure = read.err().map(|e| e.to_string());
        if failure.is_none() {
            st.fb = fb;
        }
        st.ctl.update(&st.fb, now);
        // 3. Commands and events.
        while let Ok(Some(c)) = cmd_sub.next() {
            st.commands += 1;
            if let SeqStatus::Gap { missed } = c.status() {
                st.missed += missed;
                st.ctl.note_gap();
            }
            if usize::from(c.module) == k || c.module == 0 {
                st.ctl.on_command(&c);
            }
        }
        while let Ok(Some(e)) = ev_sub.next() {
            let mine = e.module == 0 || usize::from(e.module) == k;
            match e.kind() {
                Some(EventKind::EStop) if mine => {
                    if !st.ctl.estopped() {
                        st.say(&format!("e-stop from {}: holding", e.source));
                    }
                    st.ctl.estop();
                }
                Some(EventKind::EStopCleared) if mine => {
                    st.say("e-stop cleared");
                    st.ctl.reset(now);
                }
                _ => {}
            }
        }
        // Feed-forward from the dynamics process: only a fresh one computed in this mode.
        if let Ok(Some(d)) = dyn_sub.latest_value() {
            dynamics = Some(d);
        }
        let mode_bit = u8::from(st.ctl.mode() == Mode::Bending);
        let ff = dynamics.filter(|d| {
            now.saturating_sub(d.header.stamp_ns) < 20_000_000
                && (d.modes >> (k - 1)) & 1 == mode_bit
                && usize::from(d.n_joints) > j_theta
        });
        st.ctl
            .set_feed_forward(ff.map(|d| [d.joint_torque_nm[j_phi], d.joint_torque_nm[j_theta]]));
        // 4. Limits, interlock, watchdog → motor commands → write.
        let commands = st.ctl.commands(now);
        if failure.is_none() {
            if let Err(e) = st.current.write(&t, &commands) {
                failure = Some(e.to_string());
            }
        }
        st.last_commands = commands;
        // 5. Probation and driver faults.
        if let Some(why) = failure {
            if st.probation.is_some() {
                st.roll_back(cy.index, why);
                // The old plugin drives this very cycle.
                let mut fb = st.fb;
                if st.current.read(&t, &mut fb).is_ok() {
                    st.fb = fb;
                }
                let _ = st.current.write(&t, &commands);
                st.ctl.set_driver_fault(None);
            } else {
                if st.driver_failed_at.is_none() {
                    st.say(&format!("driver error: {why}"));
                    st.event(EventKind::Fault, pbt_msgs::fault::DRIVER, 0, &why);
                }
                st.ctl.set_driver_fault(Some(&why));
                let since = *st.driver_failed_at.get_or_insert(cy.index);
                if (cy.index - since) % 100 == 99 && st.current.state() == Lifecycle::Error {
                    let _ = st.current.recover().and_then(|()| st.current.activate());
                }
            }
        } else if st.driver_failed_at.take().is_some() {
            st.ctl.set_driver_fault(None);
            st.say("driver recovered");
        }
        if let Some(p) = st.probation.as_mut() {
            p.left = p.left.saturating_sub(1);
            if p.left == 0 {
                let p = st.probation.take().expect("checked above");
                st.report_swaps += 1;
                st.switch_ns.push(p.switch_ns);
                st.prepare_ns.push(p.prepare_ns);
                st.preparer.dispose(p.old);
                let info = *st.current.plugin().info();
                let text = format!(
                    "swapped to {} {} ({}): switch {:.1} µs in the loop, prepared in {:.2} ms",
                    info.name(),
                    info.version(),
                    st.current_path.display(),
                    p.switch_ns as f64 / 1e3,
                    p.prepare_ns as f64 / 1e6
                );
                st.say(&text);
                let swaps = st.report_swaps as i64;
                st.event(EventKind::PluginSwapped, 0, swaps, &text);
                st.outcome = Some((true, text, p.switch_ns, p.prepare_ns));
            }
        }
        for n in st.ctl.take_notices() {
            match n {
                Notice::ModeSwitched(m) => st.event(
                    EventKind::ModeSwitchDone,
                    0,
                    i64::from(m == Mode::Bending),
                    "mode switch done",
                ),
                Notice::Refused(why) => {
                    st.say(&why);
                    st.event(EventKind::Fault, pbt_msgs::fault::CLUTCH, 0, &why)
                }
                Notice::ClutchTimeout(_) => st.event(
                    EventKind::Fault,
                    pbt_msgs::fault::CLUTCH,
                    0,
                    "clutch timeout",
                ),
            }
        }
        // 6. Publish the state.
        let s = *st.ctl.state();
        let _ = state_pub.publish_stamped(&s, s.header.stamp_ns);
        for e in std::mem::take(&mut st.events) {
            let _ = ev_pub.publish(&e);
        }
        // 7. Requests.
        if waiting.is_none() {
            if let Ok(Some(req)) = server.try_next() {
                let r = *req.request();
                match r.kind {
                    REQUEST_SWAP => {
                        let path = resolve_plugin(r.path.as_str());
                        match path
                            .map_err(|e| e.to_string())
                            .and_then(|p| st.start_swap(p, true))
                        {
                            Ok(()) => waiting = Some(req),
                            Err(why) => {
                                st.report_refused += 1;
                                let _ = req.reply(&reply(&st, false, &why, 0, 0, cy.index));
                            }
                        }
                    }
                    REQUEST_RESET => {
                        st.ctl.reset(now);
                        st.event(EventKind::EStopCleared, 0, 0, "reset by request");
                        let _ = req.reply(&reply(&st, true, "reset", 0, 0, cy.index));
                    }
                    REQUEST_STATUS => {
                        let text = format!("driving with {}", st.current_path.display());
                        let _ = req.reply(&reply(&st, true, &text, 0, 0, cy.index));
                    }
                    other => {
                        let why = format!("unknown request kind {other}");
                        let _ = req.reply(&reply(&st, false, &why, 0, 0, cy.index));
                    }
                }
            }
        }
        if let Some((ok, text, sw, pr)) = st.outcome.take() {
            if let Some(req) = waiting.take() {
                let _ = req.reply(&reply(&st, ok, &text, sw, pr, cy.index));
            }
        }
        // 8. Automatic swaps: a changed plugin file, or the benchmark's period.
        if cy.index % 250 == 0 {
            if let Some(w) = st.watch.as_mut() {
                let id = file_id(&w.path);
                if id.is_some() && id != w.id {
                    if w.changed {
                        // Stable for one more check: the build is done.
                        w.id = id;
                        w.changed = false;
                        let p = w.path.clone();
                        let _ = st.start_swap(p, false);
                    } else {
                        w.changed = true;
                    }
                }
            }
        }
        if let Some(at) = next_bench_swap {
            if Instant::now() >= at && !opts.swap_plugins.is_empty() {
                let p = opts.swap_plugins[bench_i % opts.swap_plugins.len()].clone();
                if st.start_swap(p, false).is_ok() {
                    bench_i += 1;
                }
                next_bench_swap = opts.swap_every.map(|d| at + d);
            }
        }
        Ok(Flow::Continue)
    })?;
    if let Some(p) = st.probation.take() {
        st.preparer.dispose(p.old);
    }
    let _ = st.current.shutdown();
    st.preparer.flush(Duration::from_secs(5));
    st.say(&format!(
        "stopped after {} cycles ({} missed), {} swaps, {} refused",
        summary.stats.cycles, summary.stats.missed_cycles, st.report_swaps, st.report_refused
    ));
    Ok(RunReport {
        summary,
        swaps: st.report_swaps,
        refused: st.report_refused,
        switch_ns: st.switch_ns,
        prepare_ns: st.prepare_ns,
        lateness_ns: st.lateness,
        commands: st.commands,
        commands_missed: st.missed,
        start,
        end: ProcStat::now(),
    })
}

/// Puts the calling thread under SCHED_FIFO at `priority`.
#[allow(unsafe_code)]
fn set_realtime(priority: i32) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority.clamp(1, 99),
    };
    // SAFETY: plain syscall on the calling thread with a valid parameter block.
    let r = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::from_raw_os_error(r))
    }
}

fn reply(st: &State, ok: bool, text: &str, sw: u64, pr: u64, cycle: u64) -> DriverReply {
    let info = st.current.plugin().info();
    DriverReply {
        ok: u8::from(ok),
        plugin: FixedStr::new(info.name()),
        version: FixedStr::new(info.version()),
        message: FixedStr::new(text),
        switch_ns: sw,
        prepare_ns: pr,
        swaps: st.report_swaps,
        cycle,
        commands: st.commands,
        commands_missed: st.missed,
        ..DriverReply::default()
    }
}
