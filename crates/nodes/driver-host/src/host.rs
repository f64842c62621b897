//! The driver host's loop: one module, one plugin, on pbt-ipc.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use pbt_ipc::{
    error_chain, CycleOptions, CycleSummary, Flow, IncomingRequest, Node, Publisher, SeqStatus,
    Server, Subscriber,
};
use pbt_model::{ArmSpec, Mode};
use pbt_msgs::REQUEST_RELEASE;
use pbt_msgs::{
    DriverReply, DriverRequest, Event, EventKind, FixedStr, ModuleCommand, ModuleState, Namespace,
    REQUEST_RESET, REQUEST_STATUS, REQUEST_SWAP,
};
use pbt_plugin_loader::{
    prepare_now_with, resolve_plugin, switch, DriverInstance, PendingPrepare, PluginPolicy,
    Preparer, ProcStat,
};
use pbt_plugin_sdk::{Commands, CycleTime, Feedback, HandOver, Lifecycle};

use crate::control::{Controller, ControllerConfig, Notice};
use crate::error::HostError;
use crate::params::ModuleParams;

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
    /// Run the loop thread under SCHED_FIFO at this priority (1–99; needs root, CAP_SYS_NICE or
    /// an RLIMIT_RTPRIO; a refusal is reported, in the log and the heartbeats, and the loop runs
    /// normally). By default, `None` (the `pbt-driver-host` command asks for 50).
    pub rt_priority: Option<i32>,
    /// Start with the e-stop latched (a restart of a host whose module was e-stopped: the
    /// latch survives the restart until a reset). By default, `false`.
    pub start_estopped: bool,
    /// Resume at `(φ, θ, mode)`, the module's last state as its supervisor saw it (a restart);
    /// otherwise from the kinematics process's newest sample when the arm runs. By default,
    /// `None`.
    pub resume_from: Option<(f64, f64, Mode)>,
    /// Take part in a lockstep run (`pbt launch --lockstep`): one cycle per turn of the world
    /// process, on its clock; the run's end reports a digest of every state published. By
    /// default, `false`.
    pub lockstep: bool,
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
            start_estopped: false,
            resume_from: None,
            verbose: true,
            rt_priority: None,
            lockstep: false,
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
    /// Commands not followed (another source, stale, backward, stamped in the future).
    pub commands_dropped: u64,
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
    /// FNV-1a over every state published (each field's bits), and their count (lockstep
    /// runs).
    digest: Option<(u64, u64)>,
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
    /// A reset is replacing the failed plugin instance with a fresh one (answered when done).
    recovering: bool,
    /// Why swaps are off for this module (`driver.swaps`), or `None` when they are allowed.
    swaps_refused: Option<String>,
    /// The one publisher port whose commands this module follows (see [`State::admit`]).
    source: Option<u128>,
    /// Commands not followed: another source, stale, backward or in the future.
    dropped: u64,
    /// Whether the previous command was dropped (a run of drops is reported once).
    dropping: bool,
    last_index: u64,
    verbose: bool,
    events: Vec<Event>,
    outcome: Option<(bool, String, u64, u64)>,
    watch: Option<FileWatch>,
    /// The sequence number of the last module state published (0: none yet).
    published_seq: u64,
    /// Cycles after a published state, by the feed-forward they applied.
    ff: FeedForwardCount,
}

/// Whether each cycle's feed-forward was computed from the state the module published the
/// cycle before: a state whose feed-forward never came is a miss of the pipeline.
#[derive(Debug, Default, Clone, Copy)]
struct FeedForwardCount {
    /// Computed from the previous cycle's state.
    matched: u64,
    /// From an older state (the previous one's never came in time).
    older: u64,
    /// None fit (stale, another mode, no dynamics process).
    none: u64,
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
            pbt_ipc::say!("pbt-driver-host[module {}]: {text}", self.module);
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
        if let Some(why) = &self.swaps_refused {
            return Err(why.clone());
        }
        self.prepare_swap(path, requested)
    }

    /// Starts loading and configuring `path` on the worker; it takes over at a later cycle
    /// boundary (a swap, or a reset's fresh instance of the same plugin).
    fn prepare_swap(&mut self, path: PathBuf, requested: bool) -> Result<(), String> {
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
            Err(e) => return self.refuse(&job.path, error_chain(&e), job.requested),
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
                self.refuse(&job.path, error_chain(&r.error), job.requested);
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

/// Why a command is not followed.
#[derive(Debug, Clone, Copy, thiserror::Error)]
enum Refusal {
    #[error("addressed to module {0}")]
    OtherModule(u16),
    #[error("its sequence went back (after {previous})")]
    Backward { previous: u64 },
    #[error(
        "from source {origin:032x}, but module {module} follows {locked:032x} \
         (hand over with `pbt driver release --module {module}`)"
    )]
    OtherSource {
        origin: u128,
        locked: u128,
        module: usize,
    },
    #[error(transparent)]
    Stamp(crate::control::Dropped),
}

/// The loop's IPC ports.
struct Ports {
    state: Publisher<ModuleState>,
    commands: Subscriber<ModuleCommand>,
    events_in: Subscriber<Event>,
    dynamics: Subscriber<pbt_msgs::DynamicsOutput>,
    events_out: Publisher<Event>,
    server: Server<DriverRequest, DriverReply>,
}

/// The benchmark's periodic swaps between plugin files.
struct BenchSwaps {
    next: Option<Instant>,
    every: Option<Duration>,
    plugins: Vec<PathBuf>,
    i: usize,
}

/// The steps of one cycle, in the order `run` calls them.
impl State {
    /// The cycle's time for the plugin, counting the slots since the last cycle.
    fn cycle_time(
        &mut self,
        index: u64,
        lateness_ns: u64,
        period_ns: u64,
        record: bool,
    ) -> (u64, CycleTime) {
        let now = pbt_msgs::monotonic_ns();
        let slots = (index - self.last_index).max(1);
        self.last_index = index;
        if record {
            self.lateness.push(lateness_ns);
        }
        let t = CycleTime {
            now_ns: now,
            period_ns: period_ns * slots,
            cycle: index,
        };
        (now, t)
    }

    /// Reads the plugin's feedback into the controller; the error text if the read failed.
    fn read(&mut self, t: &CycleTime, now: u64) -> Option<String> {
        let mut fb = self.fb;
        let failure = self.current.read(t, &mut fb).err().map(|e| error_chain(&e));
        if failure.is_none() {
            self.fb = fb;
        }
        self.ctl.update(&self.fb, now);
        failure
    }

    /// Takes every new command and the e-stop events addressed to this module. Commands are
    /// judged against the clock when they are taken, not the cycle's start: a plugin whose read
    /// waits for its bus (CAN replies take milliseconds) would otherwise see commands published
    /// meanwhile as stamped in the future.
    fn receive(&mut self, ports: &Ports, cycle_now: u64) {
        let k = self.module;
        while let Ok(Some(c)) = ports.commands.next() {
            // The clock read after the sample was taken: a command published while this thread
            // was preempted between a clock read and the take would otherwise be ahead of it.
            let now = pbt_msgs::monotonic_ns().max(cycle_now);
            self.commands += 1;
            if let SeqStatus::Gap { missed } = c.status() {
                self.missed += missed;
                self.ctl.note_gap();
            }
            if usize::from(c.module) != k {
                self.drop_command(Refusal::OtherModule(c.module));
                continue;
            }
            let taken = self
                .admit(ports, c.origin_id(), c.status())
                .and_then(|()| self.ctl.on_command(&c, now).map_err(Refusal::Stamp));
            match taken {
                Ok(()) => self.dropping = false,
                Err(why) => self.drop_command(why),
            }
        }
        while let Ok(Some(e)) = ports.events_in.next() {
            let mine = e.module == 0 || usize::from(e.module) == k;
            match e.kind() {
                Some(EventKind::EStop) if mine => {
                    if !self.ctl.estopped() {
                        self.say(&format!("e-stop from {}: holding", e.source));
                    }
                    self.ctl.estop();
                }
                _ => {}
            }
        }
    }

    /// Whether a command from publisher port `origin` may drive this module. The first source
    /// locks the module; another one is refused while the locked one is still registered at the
    /// topic, and takes over once it is gone (its process ended or was cleaned away after a
    /// crash) or after an explicit release through the driver service.
    fn admit(&mut self, ports: &Ports, origin: u128, status: SeqStatus) -> Result<(), Refusal> {
        match self.source {
            None => {
                self.source = Some(origin);
                self.say(&format!("following commands from source {origin:032x}"));
            }
            Some(s) if s == origin => {
                if let SeqStatus::Restarted { previous } = status {
                    return Err(Refusal::Backward { previous });
                }
            }
            Some(s) => {
                if ports.commands.has_publisher(s) {
                    return Err(Refusal::OtherSource {
                        origin,
                        locked: s,
                        module: self.module,
                    });
                }
                self.source = Some(origin);
                self.say(&format!(
                    "command source {s:032x} is gone: following {origin:032x}"
                ));
            }
        }
        Ok(())
    }

    /// Counts a command that is not followed; the first of a run is reported (only then is
    /// the reason formatted: a stream of refused commands allocates nothing in the loop).
    fn drop_command(&mut self, why: Refusal) {
        self.dropped += 1;
        self.ctl.note_dropped();
        if !self.dropping {
            self.dropping = true;
            let text = format!("command dropped: {why}");
            self.say(&text);
            self.event(EventKind::Fault, pbt_msgs::fault::COMMAND_DROPPED, 0, &text);
        }
    }

    /// Feed-forward from the dynamics process: only a fresh one computed in this mode.
    fn apply_feed_forward(
        &mut self,
        ports: &Ports,
        newest: &mut Option<pbt_msgs::DynamicsOutput>,
        now: u64,
        (j_phi, j_theta): (usize, usize),
    ) {
        if let Ok(Some(d)) = ports.dynamics.latest_value() {
            *newest = Some(d);
        }
        let k = self.module;
        let mode_bit = u8::from(self.ctl.mode() == Mode::Bending);
        let ff = newest.filter(|d| {
            now.saturating_sub(d.header.stamp_ns) < 20_000_000
                && (d.modes >> (k - 1)) & 1 == mode_bit
                && usize::from(d.n_joints) > j_theta
        });
        if self.published_seq > 0 {
            match ff {
                Some(d) if d.source_state_seq.get(k - 1) == Some(&self.published_seq) => {
                    self.ff.matched += 1
                }
                Some(_) => self.ff.older += 1,
                None => self.ff.none += 1,
            }
        }
        self.ctl
            .set_feed_forward(ff.map(|d| [d.joint_torque_nm[j_phi], d.joint_torque_nm[j_theta]]));
    }

    /// A failed read or write: a plugin on probation hands back to the old one (which drives
    /// this very cycle); otherwise the module faults and holds.
    fn handle_failure(
        &mut self,
        failure: Option<String>,
        t: &CycleTime,
        commands: &Commands,
        cycle: u64,
    ) {
        if let Some(why) = failure {
            if self.probation.is_some() {
                self.roll_back(cycle, why);
                let mut fb = self.fb;
                if self.current.read(t, &mut fb).is_ok() {
                    self.fb = fb;
                }
                let _ = self.current.write(t, commands);
                self.ctl.set_driver_fault(None);
            } else if self.driver_failed_at.is_none() {
                // Latched: the module holds, and the plugin is not recovered (nor its brakes
                // released) until someone resets the module through the driver service.
                self.driver_failed_at = Some(cycle);
                self.say(&format!("driver error, holding until reset: {why}"));
                self.event(EventKind::Fault, pbt_msgs::fault::DRIVER, 0, &why);
                self.ctl.latch_fault(pbt_msgs::fault::DRIVER, &why);
            }
        }
    }

    /// Counts down a new plugin's probation; at its end the swap is done and reported.
    fn end_probation(&mut self) {
        let Some(p) = self.probation.as_mut() else {
            return;
        };
        p.left = p.left.saturating_sub(1);
        if p.left > 0 {
            return;
        }
        let p = self.probation.take().expect("checked above");
        self.report_swaps += 1;
        self.switch_ns.push(p.switch_ns);
        self.prepare_ns.push(p.prepare_ns);
        self.preparer.dispose(p.old);
        let info = *self.current.plugin().info();
        let text = format!(
            "swapped to {} {} ({}): switch {:.1} µs in the loop, prepared in {:.2} ms",
            info.name(),
            info.version(),
            self.current_path.display(),
            p.switch_ns as f64 / 1e3,
            p.prepare_ns as f64 / 1e6
        );
        self.say(&text);
        let swaps = self.report_swaps as i64;
        self.event(EventKind::PluginSwapped, 0, swaps, &text);
        self.outcome = Some((true, text, p.switch_ns, p.prepare_ns));
    }

    /// The controller's notices (mode switched, refusals, clutch timeouts) as events.
    fn notices_to_events(&mut self) {
        for n in self.ctl.take_notices() {
            match n {
                Notice::ModeSwitched(m) => self.event(
                    EventKind::ModeSwitchDone,
                    0,
                    i64::from(m == Mode::Bending),
                    "mode switch done",
                ),
                Notice::Refused(why) => {
                    self.say(&why);
                    self.event(EventKind::Fault, pbt_msgs::fault::CLUTCH, 0, &why)
                }
                Notice::ClutchTimeout(_) => self.event(
                    EventKind::Fault,
                    pbt_msgs::fault::CLUTCH,
                    0,
                    "clutch timeout",
                ),
            }
        }
    }

    /// Publishes the module state and the cycle's events.
    fn publish(&mut self, ports: &Ports) {
        let mut s = *self.ctl.state();
        if let Ok(r) = ports.state.publish_stamped(&s, s.header.stamp_ns) {
            self.published_seq = r.sequence;
            if let Some((hash, n)) = &mut self.digest {
                s.header.sequence = r.sequence;
                *hash = fold_state(*hash, &s);
                *n += 1;
            }
        }
        for e in std::mem::take(&mut self.events) {
            let _ = ports.events_out.publish(&e);
        }
    }

    /// Answers the driver service: a swap is answered once it is done or refused, a reset and
    /// a status at once.
    fn serve<'a>(
        &mut self,
        server: &'a Server<DriverRequest, DriverReply>,
        waiting: &mut Option<IncomingRequest<'a, DriverRequest, DriverReply>>,
        cycle: u64,
        now: u64,
    ) {
        if waiting.is_none() {
            if let Ok(Some(req)) = server.try_next() {
                let r = *req.request();
                match r.kind {
                    REQUEST_SWAP => {
                        let path = resolve_plugin(r.path.as_str());
                        match path
                            .map_err(|e| error_chain(&e))
                            .and_then(|p| self.start_swap(p, true))
                        {
                            Ok(()) => *waiting = Some(req),
                            Err(why) => {
                                self.report_refused += 1;
                                let _ = req.reply(&reply(self, false, &why, 0, 0, cycle));
                            }
                        }
                    }
                    REQUEST_RESET => match self.reset(now) {
                        Some((ok, text)) => {
                            let _ = req.reply(&reply(self, ok, &text, 0, 0, cycle));
                        }
                        None => *waiting = Some(req),
                    },
                    REQUEST_RELEASE => {
                        let text = match self.source.take() {
                            Some(s) => format!(
                                "released command source {s:032x}: the next source takes over"
                            ),
                            None => "no command source was locked".to_string(),
                        };
                        self.say(&text);
                        let _ = req.reply(&reply(self, true, &text, 0, 0, cycle));
                    }
                    REQUEST_STATUS => {
                        let text = format!("driving with {}", self.current_path.display());
                        let _ = req.reply(&reply(self, true, &text, 0, 0, cycle));
                    }
                    other => {
                        let why = format!("unknown request kind {other}");
                        let _ = req.reply(&reply(self, false, &why, 0, 0, cycle));
                    }
                }
            }
        }
        if let Some((mut ok, mut text, sw, pr)) = self.outcome.take() {
            if std::mem::take(&mut self.recovering) {
                if ok {
                    self.release(now);
                    text = format!("reset: {text}");
                } else {
                    text = format!("reset refused: the plugin could not be started again: {text}");
                    self.say(&text);
                    ok = false;
                }
            }
            if let Some(req) = waiting.take() {
                let _ = req.reply(&reply(self, ok, &text, sw, pr, cycle));
            }
        }
    }

    /// A reset through the driver service: releases the e-stop and the latched faults, `Some`
    /// with `(ok, what happened)` at once. A plugin in its error state is not recovered in the
    /// 1 kHz loop: a fresh instance of it is loaded and configured on the worker thread and
    /// takes over at a cycle boundary like a swap (`None`: answered once that is done or
    /// refused; the latch holds meanwhile). Each reset is one attempt, so retries are bounded
    /// by the operator.
    fn reset(&mut self, now: u64) -> Option<(bool, String)> {
        if self.current.state() == Lifecycle::Error {
            let path = self.current_path.clone();
            return match self.prepare_swap(path, true) {
                Ok(()) => {
                    self.recovering = true;
                    self.say("reset: starting a fresh instance of the failed plugin");
                    None
                }
                Err(why) => Some((false, format!("reset refused: {why}"))),
            };
        }
        self.release(now);
        Some((true, "reset".to_string()))
    }

    /// Releases the e-stop and every latched fault.
    fn release(&mut self, now: u64) {
        if self.driver_failed_at.take().is_some() {
            self.say("driver fault released by reset");
        }
        self.ctl.reset(now);
        self.event(EventKind::EStopCleared, 0, 0, "reset by request");
    }

    /// `--watch`: swaps when the plugin file changed and then stayed the same for one more
    /// check; the benchmark's periodic swaps.
    fn automatic_swaps(&mut self, cycle: u64, bench: &mut BenchSwaps) {
        if cycle % 250 == 0 {
            if let Some(w) = self.watch.as_mut() {
                let id = file_id(&w.path);
                if id.is_some() && id != w.id {
                    if w.changed {
                        w.id = id;
                        w.changed = false;
                        let p = w.path.clone();
                        let _ = self.start_swap(p, false);
                    } else {
                        w.changed = true;
                    }
                }
            }
        }
        if let Some(at) = bench.next {
            if Instant::now() >= at && !bench.plugins.is_empty() {
                let p = bench.plugins[bench.i % bench.plugins.len()].clone();
                if self.start_swap(p, false).is_ok() {
                    bench.i += 1;
                }
                bench.next = bench.every.map(|d| at + d);
            }
        }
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
    let mode = if kin.modes >> (k - 1) & 1 == 1 {
        Mode::Bending
    } else {
        Mode::Prismatic
    };
    Some(handover_at(p, kin.q[jp], kin.q[jt], mode))
}

/// A hand-over that puts the module at `(φ, θ)` in `mode`, at rest, holding there.
fn handover_at(p: &ModuleParams, phi: f64, theta: f64, mode: Mode) -> HandOver {
    let mut fb = Feedback {
        stamp_ns: pbt_msgs::monotonic_ns(),
        n_motors: p.n_motors() as u32,
        clutch: if mode == Mode::Bending {
            pbt_plugin_sdk::clutch::ENGAGED
        } else {
            pbt_plugin_sdk::clutch::RELEASED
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
        commands.motors[i].mode = pbt_plugin_sdk::motor_mode::POSITION;
    }
    HandOver {
        feedback: fb,
        commands,
        mode: u32::from(mode == Mode::Bending),
        clutch: fb.clutch,
        cycle: 0,
        now_ns: fb.stamp_ns,
    }
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// `hash` continued over a published state's bytes (`pbt_msgs::plain_bytes`: every field,
/// floats by their bits, so −0.0 and 0.0 differ), without allocating: the driver's loop calls
/// it every cycle.
fn fold_state(hash: u64, s: &ModuleState) -> u64 {
    fnv1a(hash, pbt_msgs::plain_bytes(s).unwrap_or_default())
}

/// 64-bit FNV-1a of `bytes`, continuing from `hash`.
fn fnv1a(mut hash: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        hash ^= u64::from(*b);
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
    hash
}

fn wake_ns(rate_hz: f64) -> u64 {
    (1e9 / rate_hz.clamp(1.0, 100_000.0)) as u64
}

/// Runs module `opts.module`'s driver host until SIGINT/SIGTERM or `opts.max_cycles`.
pub fn run(opts: HostOptions) -> Result<RunReport, HostError> {
    pbt_ipc::init_logging();
    let k = opts.module;
    let mut params = ModuleParams::new(&opts.arm, k)?;
    let world = pbt_world_link::socket_path(&pbt_ipc::arm_root(&opts.namespace));
    params.description.world_socket = Some(world.display().to_string());
    params.description.rate_hz = Some(opts.rate_hz);
    let plugin = opts.plugin.clone().unwrap_or_else(|| params.plugin.clone());
    let path = resolve_plugin(&plugin)?;
    let config_text = params.config_text();
    let mut policy = PluginPolicy::default();
    policy.allow_dirs(opts.arm.plugin_dirs.iter().cloned());
    let prepared =
        prepare_now_with(&path, &config_text, &policy).map_err(|source| HostError::Plugin {
            module: k,
            path: path.clone(),
            source,
        })?;
    let mut current = prepared.instance;
    let loaded = current.plugin().info().name().to_string();
    let swaps = pbt_model::DriverSpec {
        swaps: params.swaps,
        ..pbt_model::DriverSpec::default()
    };
    let swaps_refused = (!swaps.swaps_allowed(&loaded)).then(|| {
        format!(
            "swaps are off for module {k}: {loaded} drives real motors \
             (set driver.swaps = true in the arm config to allow them)"
        )
    });
    if let (true, Some(why)) = (opts.watch, &swaps_refused) {
        return Err(HostError::WatchRefused {
            module: k,
            why: why.clone(),
        });
    }
    let ns = opts.namespace.clone();
    let node = Node::new(&ns, &format!("driver-{k}"))?;
    // A host restarted inside a running arm resumes where its module was: the kinematics
    // process still holds the arm's newest joint vector. Real hardware ignores the hand-over
    // (its encoders know); the simulator continues from it instead of from q0.
    // The supervisor's record of the module's last state wins: the kinematics process may
    // itself have been restarted and hold an older joint vector.
    let resume = match opts.resume_from {
        Some((phi, theta, mode)) => {
            Some((handover_at(&params, phi, theta, mode), "its last state"))
        }
        None => {
            resume_handover(&node, &ns, &opts.arm, &params, k).map(|h| (h, "the arm's last state"))
        }
    };
    if let Some((h, from)) = resume {
        if current.takeover(&h).is_ok() && opts.verbose {
            pbt_ipc::say!("pbt-driver-host[module {k}]: resuming from {from}");
        }
    }
    let period_ns = wake_ns(opts.rate_hz);
    let mut cycle_opts = CycleOptions::new(Duration::from_nanos(period_ns));
    cycle_opts.max_cycles = opts.max_cycles;
    // Every module's driver ticks on one grid, as the motors of one bus would: the module
    // states of a period come out together, and the kinematics and dynamics processes compute
    // once for all of them instead of once per module.
    cycle_opts.phase = Some(Duration::ZERO);
    if opts.lockstep {
        node.set_lockstep(pbt_msgs::STAGE_DRIVERS);
    }
    let mut st = State {
        module: k,
        digest: opts.lockstep.then_some((FNV_OFFSET, 0)),
        ctl: Controller::new(params, opts.controller),
        current,
        current_path: path.clone(),
        preparer: Preparer::with_policy(policy),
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
        swaps_refused,
        recovering: false,
        source: None,
        dropped: 0,
        dropping: false,
        last_index: 0,
        verbose: opts.verbose,
        events: Vec::new(),
        outcome: None,
        watch: opts.watch.then(|| FileWatch {
            id: file_id(&path),
            path: path.clone(),
            changed: false,
        }),
        published_seq: 0,
        ff: FeedForwardCount::default(),
    };
    if opts.start_estopped {
        st.ctl.estop();
        st.say("restarted with the e-stop latched: holding until `pbt estop --clear`");
    }
    let info = *st.current.plugin().info();
    st.say(&format!(
        "{} {} driving at {} Hz ({})",
        info.name(),
        info.version(),
        opts.rate_hz,
        path.display()
    ));
    if let Some(prio) = opts.rt_priority {
        match pbt_ipc::realtime::try_fifo(prio) {
            Ok(()) => st.say(&format!("loop thread under SCHED_FIFO priority {prio}")),
            Err(e) => st.say(&format!("SCHED_FIFO refused ({e}); running without")),
        }
    }
    let start = ProcStat::now();
    let ports = Ports {
        state: node.publisher(&ns.module_state(k)?)?,
        commands: node.subscriber(&ns.module_command(k)?)?,
        events_in: node.subscriber(&ns.events())?,
        dynamics: node.subscriber(&ns.dynamics())?,
        events_out: node.publisher(&ns.events())?,
        server: node.server(&ns.module_driver(k)?)?,
    };
    let joints = (opts.arm.phi_index(k - 1), opts.arm.theta_index(k - 1));
    let mut dynamics: Option<pbt_msgs::DynamicsOutput> = None;
    let mut waiting: Option<IncomingRequest<'_, DriverRequest, DriverReply>> = None;
    let mut bench = BenchSwaps {
        next: opts.swap_every.map(|d| Instant::now() + d),
        every: opts.swap_every,
        plugins: opts.swap_plugins.clone(),
        i: 0,
    };
    // Activation arms the motors' comm-loss watchdogs: the first cycle must follow at once,
    // so every port is open and the thread's priority set before (opening six services took
    // over 100 ms on a loaded machine, and a CAN module's motors braked before its first cycle).
    st.current
        .activate()
        .map_err(|source| HostError::Activate { module: k, source })?;
    let summary = node.run_cycle(&cycle_opts, |cy| -> Result<Flow, HostError> {
        let (now, t) = st.cycle_time(cy.index, cy.lateness_ns, period_ns, opts.record_lateness);
        // 1. Cycle boundary: a prepared plugin takes over.
        st.boundary(cy.index, opts.probation_cycles);
        // 2. Read.
        let mut failure = st.read(&t, now);
        // 3. Commands, events and the dynamics process's feed-forward.
        st.receive(&ports, now);
        st.apply_feed_forward(&ports, &mut dynamics, now, joints);
        node.report_inputs(st.ff.matched, st.ff.older, st.ff.none);
        // 4. Limits, interlock, watchdog → motor commands → write.
        let commands = st.ctl.commands(now);
        if failure.is_none() {
            failure = st
                .current
                .write(&t, &commands)
                .err()
                .map(|e| error_chain(&e));
        }
        st.last_commands = commands;
        // 5. Probation and driver faults.
        st.handle_failure(failure, &t, &commands, cy.index);
        st.end_probation();
        st.notices_to_events();
        // 6. Publish the state and events.
        st.publish(&ports);
        // 7. Requests.
        st.serve(&ports.server, &mut waiting, cy.index, now);
        // 8. Automatic swaps: a changed plugin file, or the benchmark's period.
        st.automatic_swaps(cy.index, &mut bench);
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
    let ff = st.ff;
    let counted = ff.matched + ff.older + ff.none;
    if counted > 0 {
        st.say(&format!(
            "feed-forward from the previous cycle's state in {} of {counted} cycles ({:.2} %), from an older one in {}, none fit in {}",
            ff.matched,
            100.0 * ff.matched as f64 / counted as f64,
            ff.older,
            ff.none
        ));
    }
    if let Some((hash, n)) = st.digest {
        st.say(&format!(
            "lockstep: {n} states published, digest {hash:016x}"
        ));
    }
    Ok(RunReport {
        summary,
        swaps: st.report_swaps,
        refused: st.report_refused,
        switch_ns: st.switch_ns,
        prepare_ns: st.prepare_ns,
        lateness_ns: st.lateness,
        commands: st.commands,
        commands_missed: st.missed,
        commands_dropped: st.dropped,
        start,
        end: ProcStat::now(),
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_state_digest_sees_every_field_down_to_the_sign_of_zero() {
        let base = ModuleState::default();
        let d = fold_state(FNV_OFFSET, &base);
        assert_eq!(d, fold_state(FNV_OFFSET, &base));
        let mut changes: Vec<ModuleState> = Vec::new();
        let mut s = base;
        s.theta_rad = -0.0;
        changes.push(s);
        let mut s = base;
        s.header.stamp_ns = 1;
        changes.push(s);
        let mut s = base;
        s.motors[5].temperature_c = 25.000_002;
        changes.push(s);
        let mut s = base;
        s.fault_text = FixedStr::new("x");
        changes.push(s);
        for c in &changes {
            assert_ne!(fold_state(FNV_OFFSET, c), d, "{c:?}");
        }
    }
}
