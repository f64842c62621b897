//! Brings up a whole arm as separate processes on the IPC layer — the rerun logger, one driver
//! host per module, the kinematics, dynamics and planner processes — in dependency order, waits
//! for each to report ready, supervises them (heartbeats, restart policy with backoff) and shuts
//! them down in order: planner first, drivers to a safe hold, the logger last.
//!
//! Children never outlive the launcher, even when it is killed with SIGKILL (see [`process`]).
#![deny(missing_docs)]

pub mod config;
pub mod process;
pub mod task;

pub use config::{LaunchConfig, ProcessKind, RerunSink, RestartConfig, RestartPolicy};
pub use process::ProcessSpec;

use pbt_ipc::{HeartbeatMonitor, Node, Publisher};
use pbt_model::ArmSpec;
use pbt_msgs::{Event, EventKind, Heartbeat, Namespace};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::{Duration, Instant};

/// Why a launch could not start or failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LaunchError {
    /// The arm config or its `[launch]` table is wrong.
    #[error(transparent)]
    Config(#[from] pbt_model::ConfigError),
    /// A program or plugin is not built.
    #[error("{what} not found at {}: {hint}", path.display())]
    Missing {
        /// What is missing.
        what: String,
        /// Where it was looked for.
        path: PathBuf,
        /// How to get it.
        hint: String,
    },
    /// The IPC layer failed.
    #[error("IPC: {0}")]
    Ipc(String),
    /// A process did not start or did not report ready.
    #[error("{name}: {reason}")]
    Start {
        /// Process name.
        name: String,
        /// Why.
        reason: String,
    },
    /// A process failed more often than the restart policy allows.
    #[error("{name} failed {restarts} time(s) ({last}); giving up")]
    GaveUp {
        /// Process name.
        name: String,
        /// Restarts done.
        restarts: u32,
        /// The last failure.
        last: String,
    },
}

fn ipc(e: impl std::fmt::Display) -> LaunchError {
    LaunchError::Ipc(e.to_string())
}

/// What the caller chooses besides the config.
#[derive(Debug, Clone, Default)]
pub struct LaunchOptions {
    /// The arm config.
    pub config: PathBuf,
    /// IPC namespace; by default, the arm's name.
    pub namespace: Option<String>,
    /// Overrides `[launch] rerun`.
    pub rerun: Option<RerunSink>,
    /// Overrides `[launch] record`.
    pub record: Option<PathBuf>,
    /// Overrides `[launch] connect_url`.
    pub connect_url: Option<String>,
    /// Overrides `[launch] processes`.
    pub processes: Option<Vec<ProcessKind>>,
    /// Where the pbt binaries and plugins are; by default, beside the running executable.
    pub bin_dir: Option<PathBuf>,
}

/// Per process, what happened.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessSummary {
    /// Name.
    pub name: String,
    /// Times restarted.
    pub restarts: u32,
    /// Cycles and missed cycles from its last heartbeat.
    pub cycles: u64,
    /// Missed cycles from its last heartbeat.
    pub missed_cycles: u64,
    /// How it ended.
    pub ended: String,
}

/// The result of a launch.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Wall time from start to the end of shutdown.
    pub elapsed: Duration,
    /// Per process.
    pub processes: Vec<ProcessSummary>,
    /// Shared-memory files of the namespace left after shutdown (should be none).
    pub leftover_files: Vec<PathBuf>,
}

struct Managed {
    spec: ProcessSpec,
    child: Option<Child>,
    pid: u32,
    restarts: u32,
    backoff_until: Option<Instant>,
    started_at: Instant,
    last_failure: String,
    last_heartbeat: Option<Heartbeat>,
    ended: String,
}

/// A running launch.
pub struct Launch {
    spec: ArmSpec,
    cfg: LaunchConfig,
    ns: Namespace,
    node: Node,
    monitor: HeartbeatMonitor,
    events: Publisher<Event>,
    procs: Vec<Managed>,
    started: Instant,
    out: Box<dyn Write + Send>,
}

/// The library file of a plugin name (`sim` → `libpbt_plugin_sim.so`) or the path given.
pub fn plugin_path(bin_dir: &Path, plugin: &str) -> PathBuf {
    if plugin.contains('/') || plugin.ends_with(".so") {
        PathBuf::from(plugin)
    } else {
        bin_dir.join(format!("libpbt_plugin_{}.so", plugin.replace('-', "_")))
    }
}

/// The package that builds a plugin name.
fn plugin_package(plugin: &str) -> String {
    format!("pbt-plugin-{plugin}")
}

/// Files of a namespace under /dev/shm and /tmp/iceoryx2.
pub fn namespace_files(ns: &Namespace) -> Vec<PathBuf> {
    let domain = ns.domain();
    let mut out = Vec::new();
    for dir in [
        "/dev/shm",
        "/tmp/iceoryx2",
        "/tmp/iceoryx2/services",
        "/tmp/iceoryx2/nodes",
    ] {
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().contains(&domain) {
                    out.push(e.path());
                }
            }
        }
    }
    out.sort();
    out
}

impl Launch {
    /// Reads and checks everything (config, `[launch]`, programs, plugins) and cleans the
    /// resources of dead nodes of an earlier crashed run; starts nothing.
    pub fn prepare(
        opts: &LaunchOptions,
        out: Box<dyn Write + Send>,
    ) -> Result<Launch, LaunchError> {
        let spec = pbt_model::load(&opts.config)?;
        let text =
            std::fs::read_to_string(&opts.config).map_err(|source| pbt_model::ConfigError::Io {
                path: opts.config.clone(),
                source,
            })?;
        let mut cfg = LaunchConfig::parse(&text, &opts.config)?;
        if let Some(r) = opts.rerun {
            cfg.rerun = r;
        }
        if let Some(r) = &opts.record {
            cfg.record = Some(r.clone());
            if opts.rerun.is_none() {
                cfg.rerun = RerunSink::Save;
            }
        }
        if let Some(u) = &opts.connect_url {
            cfg.connect_url = Some(u.clone());
        }
        if let Some(p) = &opts.processes {
            cfg.processes.clone_from(p);
        }
        let ns =
            Namespace::for_arm(opts.namespace.as_deref().unwrap_or(&spec.name)).map_err(ipc)?;
        let bin_dir = match &opts.bin_dir {
            Some(d) => d.clone(),
            None => std::env::current_exe()
                .ok()
                .and_then(|p| p.parent().map(Path::to_path_buf))
                .unwrap_or_else(|| PathBuf::from(".")),
        };
        let specs = process_specs(&spec, &cfg, &ns, &opts.config, &bin_dir)?;
        let report = pbt_ipc::cleanup_dead_nodes(&ns).map_err(ipc)?;
        let node = Node::new(&ns, "launcher").map_err(ipc)?;
        let monitor = HeartbeatMonitor::new(&node).map_err(ipc)?;
        let events = node.publisher(&ns.events()).map_err(ipc)?;
        let mut launch = Launch {
            spec,
            cfg,
            ns,
            node,
            monitor,
            events,
            procs: specs
                .into_iter()
                .map(|spec| Managed {
                    spec,
                    child: None,
                    pid: 0,
                    restarts: 0,
                    backoff_until: None,
                    started_at: Instant::now(),
                    last_failure: String::new(),
                    last_heartbeat: None,
                    ended: "not started".into(),
                })
                .collect(),
            started: Instant::now(),
            out,
        };
        let cleaned = match (report.cleaned.len(), report.failed.len()) {
            (0, 0) => "no dead nodes to clean".to_string(),
            (c, 0) => format!("cleaned {c} dead node(s) of an earlier run"),
            (c, f) => format!("cleaned {c} dead node(s), {f} could not be cleaned"),
        };
        launch.say(&format!(
            "pbt launch: arm {} in namespace {} ({} processes); {cleaned}",
            launch.spec.name,
            launch.ns.arm(),
            launch.procs.len()
        ));
        Ok(launch)
    }

    fn say(&mut self, line: &str) {
        let _ = writeln!(self.out, "{line}");
    }

    /// The arm.
    pub fn spec(&self) -> &ArmSpec {
        &self.spec
    }

    /// The namespace.
    pub fn namespace(&self) -> &Namespace {
        &self.ns
    }

    /// The launcher's own IPC node (for task clients).
    pub fn node(&self) -> &Node {
        &self.node
    }

    /// The effective `[launch]` settings.
    pub fn config(&self) -> &LaunchConfig {
        &self.cfg
    }

    /// Pid of a managed process by name.
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.procs
            .iter()
            .find(|p| p.spec.name == name && p.child.is_some())
            .map(|p| p.pid)
    }

    /// Names of the managed processes in start order.
    pub fn process_names(&self) -> Vec<String> {
        self.procs.iter().map(|p| p.spec.name.clone()).collect()
    }

    /// Starts every process in order, each after the previous reported ready.
    pub fn start(&mut self) -> Result<(), LaunchError> {
        for i in 0..self.procs.len() {
            self.start_one(i)?;
            self.wait_ready(i)?;
        }
        let n = self.procs.len();
        self.say(&format!(
            "pbt launch: all {n} processes ready in {:.2} s",
            self.started.elapsed().as_secs_f64()
        ));
        Ok(())
    }

    fn start_one(&mut self, i: usize) -> Result<(), LaunchError> {
        let p = &mut self.procs[i];
        let child = process::spawn(&p.spec).map_err(|e| LaunchError::Start {
            name: p.spec.name.clone(),
            reason: format!("cannot start {}: {e}", p.spec.program.display()),
        })?;
        p.pid = child.id();
        p.child = Some(child);
        p.started_at = Instant::now();
        p.ended = "running".into();
        Ok(())
    }

    fn wait_ready(&mut self, i: usize) -> Result<(), LaunchError> {
        let timeout = Duration::from_secs_f64(self.cfg.ready_timeout_s);
        let t0 = Instant::now();
        loop {
            self.monitor.poll().map_err(ipc)?;
            let pid = self.procs[i].pid;
            if let Some(hb) = self
                .monitor
                .nodes()
                .values()
                .find(|l| l.last.pid == pid)
                .map(|l| l.last)
            {
                self.procs[i].last_heartbeat = Some(hb);
                let name = self.procs[i].spec.name.clone();
                self.say(&format!(
                    "  ready  {name:<12} pid {pid:<7} in {:>5} ms",
                    t0.elapsed().as_millis()
                ));
                return Ok(());
            }
            let name = self.procs[i].spec.name.clone();
            if let Some(child) = self.procs[i].child.as_mut() {
                if let Ok(Some(status)) = child.try_wait() {
                    self.procs[i].child = None;
                    self.procs[i].ended = format!("{} during start-up", process::describe(status));
                    return Err(LaunchError::Start {
                        name,
                        reason: format!("exited during start-up ({})", process::describe(status)),
                    });
                }
            }
            if t0.elapsed() > timeout {
                return Err(LaunchError::Start {
                    name,
                    reason: format!("no heartbeat within {:.1} s", timeout.as_secs_f64()),
                });
            }
            if !self.node.wait(Duration::from_millis(5)) {
                return Err(LaunchError::Start {
                    name,
                    reason: "interrupted by a signal".into(),
                });
            }
        }
    }

    /// One supervision pass: reaps ended processes, detects hung ones, restarts by policy.
    pub fn supervise(&mut self) -> Result<(), LaunchError> {
        self.monitor.poll().map_err(ipc)?;
        let hb_timeout = Duration::from_secs_f64(self.cfg.heartbeat_timeout_s);
        let policy = self.cfg.restart.clone();
        for i in 0..self.procs.len() {
            let pid = self.procs[i].pid;
            if let Some(l) = self.monitor.nodes().values().find(|l| l.last.pid == pid) {
                let hung = l.received_at.elapsed() > hb_timeout
                    && l.last.state() != pbt_msgs::NodeRunState::Stopping;
                self.procs[i].last_heartbeat = Some(l.last);
                if hung && self.procs[i].child.is_some() {
                    let name = self.procs[i].spec.name.clone();
                    self.say(&format!(
                        "  hung   {name:<12} pid {pid:<7} no heartbeat for {:.2} s: killing it",
                        l.received_at.elapsed().as_secs_f64()
                    ));
                    if let Some(c) = &self.procs[i].child {
                        process::signal(c, libc::SIGKILL);
                    }
                }
            }
            let exited = match self.procs[i].child.as_mut() {
                Some(c) => c.try_wait().ok().flatten(),
                None => None,
            };
            if let Some(status) = exited {
                let name = self.procs[i].spec.name.clone();
                let how = process::describe(status);
                self.procs[i].child = None;
                self.procs[i].last_failure.clone_from(&how);
                self.procs[i].ended.clone_from(&how);
                let failed = !status.success();
                let restart = match policy.policy {
                    RestartPolicy::Never => false,
                    RestartPolicy::OnFailure => failed,
                    RestartPolicy::Always => true,
                };
                self.say(&format!(
                    "  ended  {name:<12} pid {pid:<7} {how}{}",
                    if restart { "; restarting" } else { "" }
                ));
                let mut ev = Event::new(
                    EventKind::Fault,
                    "launcher",
                    &format!("{name} ended: {how}"),
                );
                ev.value = i64::from(pid);
                let _ = self.events.publish(&ev);
                if restart {
                    if self.procs[i].restarts >= policy.max_restarts {
                        return Err(LaunchError::GaveUp {
                            name,
                            restarts: self.procs[i].restarts,
                            last: how,
                        });
                    }
                    let backoff = policy
                        .backoff_ms
                        .saturating_mul(1 << self.procs[i].restarts.min(10));
                    self.procs[i].backoff_until =
                        Some(Instant::now() + Duration::from_millis(backoff));
                } else if failed {
                    return Err(LaunchError::GaveUp {
                        name,
                        restarts: self.procs[i].restarts,
                        last: how,
                    });
                }
            }
            if let Some(until) = self.procs[i].backoff_until {
                if Instant::now() >= until {
                    self.procs[i].backoff_until = None;
                    self.procs[i].restarts += 1;
                    let n = self.procs[i].restarts;
                    rename_recording(&mut self.procs[i].spec, n);
                    self.start_one(i)?;
                    self.wait_ready(i)?;
                    let name = self.procs[i].spec.name.clone();
                    let n = self.procs[i].restarts;
                    self.say(&format!("  restarted {name} (restart {n})"));
                    let mut ev = Event::new(
                        EventKind::NodeRestarted,
                        "launcher",
                        &format!("{name} restarted ({n})"),
                    );
                    ev.value = i64::from(self.procs[i].pid);
                    let _ = self.events.publish(&ev);
                }
            }
        }
        Ok(())
    }

    /// Supervises until `done` returns true, `duration` passed or a signal arrived; `false` on a
    /// signal.
    pub fn run(
        &mut self,
        duration: Option<Duration>,
        mut done: impl FnMut(&mut Launch) -> bool,
    ) -> Result<bool, LaunchError> {
        let t0 = Instant::now();
        loop {
            self.supervise()?;
            if done(self) || duration.is_some_and(|d| t0.elapsed() >= d) {
                return Ok(true);
            }
            if !self.node.wait(Duration::from_millis(10)) {
                self.say("pbt launch: signal received, shutting down");
                return Ok(false);
            }
        }
    }

    /// Stops everything in reverse start order (the logger, started first, ends last): SIGTERM,
    /// then SIGKILL after `grace`; checks that the namespace left nothing in shared memory.
    pub fn shutdown(mut self, grace: Duration) -> Summary {
        let order: Vec<usize> = (0..self.procs.len()).rev().collect();
        for i in order {
            let Some(mut child) = self.procs[i].child.take() else {
                continue;
            };
            process::signal(&child, libc::SIGTERM);
            let t0 = Instant::now();
            let status = loop {
                if let Ok(Some(s)) = child.try_wait() {
                    break Some(s);
                }
                if t0.elapsed() > grace {
                    process::signal(&child, libc::SIGKILL);
                    break child.wait().ok();
                }
                std::thread::sleep(Duration::from_millis(5));
            };
            let _ = self.monitor.poll();
            let pid = self.procs[i].pid;
            if let Some(l) = self.monitor.nodes().values().find(|l| l.last.pid == pid) {
                self.procs[i].last_heartbeat = Some(l.last);
            }
            let how = status.map_or("unknown".into(), process::describe);
            let name = self.procs[i].spec.name.clone();
            self.say(&format!(
                "  stopped {name:<11} {how} after {:.1} s",
                t0.elapsed().as_secs_f64()
            ));
            self.procs[i].ended = how;
        }
        let processes = self
            .procs
            .iter()
            .map(|p| ProcessSummary {
                name: p.spec.name.clone(),
                restarts: p.restarts,
                cycles: p.last_heartbeat.map_or(0, |h| h.cycles),
                missed_cycles: p.last_heartbeat.map_or(0, |h| h.missed_cycles),
                ended: p.ended.clone(),
            })
            .collect();
        let ns = self.ns.clone();
        let elapsed = self.started.elapsed();
        drop(self.events);
        drop(self.monitor);
        drop(self.node);
        let _ = pbt_ipc::cleanup_dead_nodes(&ns);
        Summary {
            elapsed,
            processes,
            leftover_files: namespace_files(&ns),
        }
    }
}

/// A restarted logger must not overwrite the recording of its first life: `run.rrd` becomes
/// `run.restart1.rrd`, and so on.
fn rename_recording(spec: &mut ProcessSpec, restart: u32) {
    if let Some(k) = spec.args.iter().position(|a| a == "--save") {
        if let Some(path) = spec.args.get_mut(k + 1) {
            let p = PathBuf::from(path.as_str());
            let base = p.file_stem().and_then(|s| s.to_str()).unwrap_or("run");
            let base = base.split(".restart").next().unwrap_or(base).to_string();
            let name = format!("{base}.restart{restart}.rrd");
            *path = p.with_file_name(name).display().to_string();
        }
    }
}

/// The program and arguments of every process of the launch, after checking they exist.
fn process_specs(
    spec: &ArmSpec,
    cfg: &LaunchConfig,
    ns: &Namespace,
    config: &Path,
    bin: &Path,
) -> Result<Vec<ProcessSpec>, LaunchError> {
    let build_hint =
        |pkg: &str| format!("build it with `cargo build -p {pkg}` (or `cargo build --workspace`)");
    let program = |name: &str, pkg: &str| -> Result<PathBuf, LaunchError> {
        let p = bin.join(name);
        if p.is_file() {
            Ok(p)
        } else {
            Err(LaunchError::Missing {
                what: format!("program {name}"),
                path: p,
                hint: build_hint(pkg),
            })
        }
    };
    let base = vec![
        "--config".to_string(),
        config.display().to_string(),
        "--namespace".to_string(),
        ns.arm().to_string(),
    ];
    let mut kinds = cfg.processes.clone();
    kinds.sort();
    kinds.dedup();
    let mut out = Vec::new();
    for kind in kinds {
        match kind {
            ProcessKind::Logger => {
                let mut args = base.clone();
                match cfg.rerun {
                    RerunSink::Off => continue,
                    RerunSink::Save => {
                        let path = cfg
                            .record
                            .clone()
                            .unwrap_or_else(|| PathBuf::from(format!("{}.rrd", spec.name)));
                        args.extend(["--save".to_string(), path.display().to_string()]);
                    }
                    RerunSink::Spawn => args.push("--spawn".into()),
                    RerunSink::Connect => args.extend([
                        "--connect".to_string(),
                        cfg.connect_url.clone().unwrap_or_default(),
                    ]),
                }
                out.push(ProcessSpec {
                    name: "logger".into(),
                    program: program("pbt-logger", "pbt-node-logger")?,
                    args,
                    heartbeats: true,
                });
            }
            ProcessKind::Drivers => {
                let host = program("pbt-driver-host", "pbt-node-driver")?;
                for (i, u) in spec.units.iter().enumerate() {
                    let lib = plugin_path(bin, &u.driver.plugin);
                    if !lib.is_file() {
                        return Err(LaunchError::Missing {
                            what: format!(
                                "driver plugin {:?} of module {}",
                                u.driver.plugin,
                                i + 1
                            ),
                            path: lib,
                            hint: build_hint(&plugin_package(&u.driver.plugin)),
                        });
                    }
                    let mut args = base.clone();
                    args.extend([
                        "--module".to_string(),
                        (i + 1).to_string(),
                        "--rate-hz".to_string(),
                        cfg.rate_hz.to_string(),
                        "--plugin".to_string(),
                        lib.display().to_string(),
                    ]);
                    out.push(ProcessSpec {
                        name: format!("driver-{}", i + 1),
                        program: host.clone(),
                        args,
                        heartbeats: true,
                    });
                }
            }
            ProcessKind::Kinematics => out.push(ProcessSpec {
                name: "kinematics".into(),
                program: program("pbt-kinematics-node", "pbt-nodes")?,
                args: base.clone(),
                heartbeats: true,
            }),
            ProcessKind::Dynamics => out.push(ProcessSpec {
                name: "dynamics".into(),
                program: program("pbt-dynamics-node", "pbt-nodes")?,
                args: base.clone(),
                heartbeats: true,
            }),
            ProcessKind::Planner => out.push(ProcessSpec {
                name: "planner".into(),
                program: program("pbt-planner-node", "pbt-nodes")?,
                args: base.clone(),
                heartbeats: true,
            }),
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restarted_logger_writes_a_new_file() {
        let mut spec = ProcessSpec {
            name: "logger".into(),
            program: PathBuf::from("pbt-logger"),
            args: vec!["--save".into(), "/tmp/x/run.rrd".into()],
            heartbeats: true,
        };
        rename_recording(&mut spec, 1);
        assert_eq!(spec.args[1], "/tmp/x/run.restart1.rrd");
        rename_recording(&mut spec, 2);
        assert_eq!(spec.args[1], "/tmp/x/run.restart2.rrd");
    }
}
