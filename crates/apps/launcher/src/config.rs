//! The optional `[launch]` table of an arm config.

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Which processes a launch starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProcessKind {
    /// The rerun logger (starts first so it records everything).
    Logger,
    /// The simulated world (`pbt-sim-world`), before the drivers whose physics it is; started
    /// only when every module uses the sim plugin.
    World,
    /// One driver host per module.
    Drivers,
    /// The host arm's driver (`pbt-host-driver`), for an arm on a host arm whose world runs.
    Host,
    /// The kinematics process.
    Kinematics,
    /// The dynamics process.
    Dynamics,
    /// The planner and executor.
    Planner,
}

impl ProcessKind {
    /// Every kind, in start order.
    pub const ALL: [ProcessKind; 7] = [
        ProcessKind::Logger,
        ProcessKind::World,
        ProcessKind::Drivers,
        ProcessKind::Host,
        ProcessKind::Kinematics,
        ProcessKind::Dynamics,
        ProcessKind::Planner,
    ];

    /// The program this kind runs; its cargo package has the same name.
    pub fn program(self) -> &'static str {
        match self {
            ProcessKind::Logger => "pbt-logger",
            ProcessKind::World => "pbt-sim-world",
            ProcessKind::Drivers => "pbt-driver-host",
            ProcessKind::Host => "pbt-host-driver",
            ProcessKind::Kinematics => "pbt-kinematics-node",
            ProcessKind::Dynamics => "pbt-dynamics-node",
            ProcessKind::Planner => "pbt-planner-node",
        }
    }
}

/// When a process that ended is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never.
    Never,
    /// When it exits with an error, is killed by a signal or stops sending heartbeats.
    OnFailure,
    /// Whenever it ends before the launch does.
    Always,
}

/// Restart settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RestartConfig {
    /// Policy. By default, `on-failure`.
    pub policy: RestartPolicy,
    /// Restarts per process before the launch fails. By default, 5.
    pub max_restarts: u32,
    /// Delay before the first restart, doubled each time `[ms]`. By default, 100 ms.
    pub backoff_ms: u64,
}

impl Default for RestartConfig {
    fn default() -> Self {
        RestartConfig {
            policy: RestartPolicy::OnFailure,
            max_restarts: 5,
            backoff_ms: 100,
        }
    }
}

/// Where the logger sends the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RerunSink {
    /// No logger.
    Off,
    /// Save an `.rrd` file.
    Save,
    /// Spawn a viewer.
    Spawn,
    /// Connect to a running viewer.
    Connect,
}

/// The `[launch]` table: every field optional.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LaunchConfig {
    /// Processes to start. By default, all.
    pub processes: Vec<ProcessKind>,
    /// Driver loop rate `[Hz]`. By default, 1000.
    pub rate_hz: u32,
    /// SCHED_FIFO priority the driver hosts ask for (0 = none); the summary says where it was
    /// not granted. By default, 50.
    pub rt_priority: u8,
    /// Time a process has to report ready `[s]`. By default, 20 s.
    pub ready_timeout_s: f64,
    /// Heartbeat silence after which a process counts as hung `[s]`. By default, 1 s.
    pub heartbeat_timeout_s: f64,
    /// Time a hung process has to stop after SIGTERM (a driver host brakes and holds in its
    /// orderly stop) before it gets SIGKILL `[s]`. By default, 2 s.
    pub stop_grace_s: f64,
    /// Restart policy for every process.
    pub restart: RestartConfig,
    /// Recording sink. By default, `save`.
    pub rerun: RerunSink,
    /// Recording path for `save`. By default, `<arm>.rrd`.
    pub record: Option<PathBuf>,
    /// Record every IPC topic into this MCAP file (the `pbt-recorder` process, `pbt record`).
    /// By default, `None`.
    pub record_ipc: Option<PathBuf>,
    /// Viewer address for `connect`.
    pub connect_url: Option<String>,
    /// Run a bridge (`pbt-bridge`, the arm side) that makes the arm's state reachable from
    /// another machine over Zenoh. By default, none.
    pub bridge: Option<BridgeConfig>,
    /// A task step is done only when every measured joint is this close to the step's goal
    /// `[rad]`. By default, 0.02 rad.
    pub goal_tolerance_rad: f64,
    /// Time the arm has after a trajectory ends to come within the goal tolerance before the
    /// step fails `[s]`. By default, 3 s.
    pub settle_timeout_s: f64,
    /// Most a measured joint may trail the executor's setpoint `[rad]`: past half of it the
    /// trajectory's clock slows, at it the clock stops until the arm caught up (and the step
    /// fails when the arm does not for `settle_timeout_s`). By default, 0.03 rad.
    pub max_lag_rad: f64,
    /// The task `pbt launch` runs without `--task` (a task file, relative to the arm config's
    /// directory). By default, the built-in demonstration ([`crate::task::Task::demo`]).
    pub task: Option<PathBuf>,
    /// Run in lockstep: the world process is the clock, and every process in the loop takes
    /// its turn each step, so that a run is reproducible bit for bit on any machine load
    /// (every module on the sim plugin). By default, `false` (free-running real time).
    pub lockstep: bool,
    /// A config of the same arm whose masses the simulated world runs instead of this one's
    /// (`pbt-sim-world --truth`; relative to the arm config). By default, none: the world is
    /// the model.
    pub world_truth: Option<PathBuf>,
    /// How the sample-woken processes wait, by process name (`kinematics`, `dynamics`):
    /// `"event"`, `"spin"` or `"hybrid[:µs]"` ([`pbt_ipc::WaitStrategy`]). By default, every
    /// one `"event"`.
    pub wait: BTreeMap<String, String>,
    /// CPUs a process is pinned to, by process name (`driver-1`, `dynamics`, `world`, …; the
    /// launcher sets the affinity before the program starts). By default, none: the kernel
    /// places every process.
    pub cpus: BTreeMap<String, Vec<usize>>,
}

/// Whether `name` names a process a launch can have.
fn is_process_name(name: &str) -> bool {
    matches!(
        name,
        "logger" | "world" | "host" | "kinematics" | "dynamics" | "planner" | "recorder" | "bridge"
    ) || name
        .strip_prefix("driver-")
        .and_then(|k| k.parse::<usize>().ok())
        .is_some_and(|k| k >= 1)
}

impl Default for LaunchConfig {
    fn default() -> Self {
        LaunchConfig {
            processes: vec![
                ProcessKind::Logger,
                ProcessKind::World,
                ProcessKind::Drivers,
                ProcessKind::Host,
                ProcessKind::Kinematics,
                ProcessKind::Dynamics,
                ProcessKind::Planner,
            ],
            rate_hz: 1000,
            rt_priority: 50,
            ready_timeout_s: 20.0,
            heartbeat_timeout_s: 1.0,
            stop_grace_s: 2.0,
            restart: RestartConfig::default(),
            rerun: RerunSink::Save,
            record: None,
            record_ipc: None,
            connect_url: None,
            bridge: None,
            goal_tolerance_rad: 0.02,
            settle_timeout_s: 3.0,
            max_lag_rad: 0.03,
            task: None,
            lockstep: false,
            world_truth: None,
            wait: BTreeMap::new(),
            cpus: BTreeMap::new(),
        }
    }
}

/// `[launch] bridge = { … }`: the arm side of a link to other machines (`pbt bridge`).
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// Zenoh endpoints to listen on (e.g. `tcp/0.0.0.0:7447`). By default, none.
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to. By default, none (with neither, Zenoh scouts the LAN).
    pub connect: Vec<String>,
    /// Topics that cross besides the state topics (globs relative to the arm): a command topic
    /// among them lets the other machine command the arm. By default, none.
    pub allow: Vec<String>,
    /// A Zenoh configuration file (JSON5, relative to the arm config). By default, none.
    pub zenoh_config: Option<PathBuf>,
}

#[derive(Deserialize)]
struct File {
    #[serde(default)]
    launch: LaunchConfig,
}

impl LaunchConfig {
    /// The `[launch]` table of the arm config text (defaults when absent), errors with line.
    pub fn parse(text: &str, path: &Path) -> Result<Self, pbt_model::ConfigError> {
        let mut c = pbt_model::parse_as::<File>(text, path)?.launch;
        if let Some(t) = &c.task {
            c.task = Some(path.parent().unwrap_or(Path::new(".")).join(t));
        }
        if let Some(t) = &c.world_truth {
            c.world_truth = Some(path.parent().unwrap_or(Path::new(".")).join(t));
        }
        if let Some(z) = c.bridge.as_mut().and_then(|b| b.zenoh_config.as_mut()) {
            *z = path.parent().unwrap_or(Path::new(".")).join(&*z);
        }
        let bad = |field: &str, reason: String| pbt_model::ConfigError::Invalid {
            path: path.to_path_buf(),
            line: None,
            unit: None,
            field: format!("launch.{field}"),
            reason,
        };
        if !(1..=10_000).contains(&c.rate_hz) {
            return Err(bad(
                "rate_hz",
                format!("must be 1–10000 Hz, got {}", c.rate_hz),
            ));
        }
        // At most a million seconds: `Duration::from_secs_f64` panics on larger values.
        for (f, v) in [
            ("ready_timeout_s", c.ready_timeout_s),
            ("heartbeat_timeout_s", c.heartbeat_timeout_s),
            ("stop_grace_s", c.stop_grace_s),
            ("settle_timeout_s", c.settle_timeout_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1e6) {
                return Err(bad(
                    f,
                    format!("must be a positive number of seconds up to 1e6, got {v}"),
                ));
            }
        }
        if !(c.goal_tolerance_rad.is_finite() && c.goal_tolerance_rad > 0.0) {
            return Err(bad(
                "goal_tolerance_rad",
                format!(
                    "must be a positive angle [rad], got {}",
                    c.goal_tolerance_rad
                ),
            ));
        }
        if !(c.max_lag_rad.is_finite() && c.max_lag_rad > 0.0) {
            return Err(bad(
                "max_lag_rad",
                format!("must be a positive angle [rad], got {}", c.max_lag_rad),
            ));
        }
        for (name, w) in &c.wait {
            let field = format!("wait.{name}");
            if !matches!(name.as_str(), "kinematics" | "dynamics") {
                return Err(bad(
                    &field,
                    "only the kinematics and dynamics processes are woken by samples".into(),
                ));
            }
            if let Err(e) = w.parse::<pbt_ipc::WaitStrategy>() {
                return Err(bad(&field, e.to_string()));
            }
        }
        // SAFETY: sysconf has no preconditions.
        #[allow(unsafe_code)]
        let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as usize;
        for (name, cpus) in &c.cpus {
            let field = format!("cpus.{name}");
            if !is_process_name(name) {
                return Err(bad(
                    &field,
                    "no such process (logger, world, host, driver-<k>, kinematics, dynamics, planner, recorder, bridge)".into(),
                ));
            }
            if cpus.is_empty() {
                return Err(bad(&field, "give at least one CPU".into()));
            }
            if let Some(cpu) = cpus.iter().find(|&&cpu| cpu >= online) {
                return Err(bad(
                    &field,
                    format!("CPU {cpu} is not online here (CPUs 0–{})", online - 1),
                ));
            }
        }
        if c.rerun == RerunSink::Connect && c.connect_url.is_none() {
            return Err(bad(
                "connect_url",
                "rerun = \"connect\" needs connect_url".into(),
            ));
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_overrides() {
        let c =
            LaunchConfig::parse("units = [{ size = \"large\" }]\n", Path::new("a.toml")).unwrap();
        assert_eq!(c, LaunchConfig::default());
        let c = LaunchConfig::parse(
            "units = []\n[launch]\nprocesses = [\"drivers\"]\nrestart = { policy = \"never\" }\n",
            Path::new("a.toml"),
        )
        .unwrap();
        assert_eq!(c.processes, [ProcessKind::Drivers]);
        assert_eq!(c.restart.policy, RestartPolicy::Never);
        assert_eq!(c.restart.max_restarts, 5);
    }

    #[test]
    fn wait_strategies_and_cpus_are_checked_by_name() {
        let c = LaunchConfig::parse(
            "units = []\n[launch]\nwait = { dynamics = \"hybrid:150\", kinematics = \"spin\" }\ncpus = { dynamics = [0], driver-2 = [0] }\n",
            Path::new("a.toml"),
        )
        .unwrap();
        assert_eq!(c.wait["dynamics"], "hybrid:150");
        assert_eq!(c.cpus["driver-2"], [0]);
        for (text, field, says) in [
            (
                "wait = { planner = \"spin\" }",
                "launch.wait.planner",
                "woken by samples",
            ),
            (
                "wait = { dynamics = \"busy\" }",
                "launch.wait.dynamics",
                "no wait strategy",
            ),
            (
                "cpus = { dynamo = [0] }",
                "launch.cpus.dynamo",
                "no such process",
            ),
            (
                "cpus = { driver-0 = [0] }",
                "launch.cpus.driver-0",
                "no such process",
            ),
            ("cpus = { world = [] }", "launch.cpus.world", "at least one"),
            (
                "cpus = { world = [4096] }",
                "launch.cpus.world",
                "not online",
            ),
        ] {
            let e = LaunchConfig::parse(
                &format!("units = []\n[launch]\n{text}\n"),
                Path::new("a.toml"),
            )
            .unwrap_err()
            .to_string();
            assert!(e.contains(field) && e.contains(says), "{text}: {e}");
        }
    }

    #[test]
    fn the_default_task_is_found_beside_the_config() {
        let c = LaunchConfig::parse(
            "units = []\n[launch]\ntask = \"tasks/demo.toml\"\n",
            Path::new("/arms/configs/a.toml"),
        )
        .unwrap();
        assert_eq!(c.task, Some(PathBuf::from("/arms/configs/tasks/demo.toml")));
    }

    #[test]
    fn huge_or_infinite_timeouts_and_bad_tolerances_are_refused() {
        for bad in [
            "heartbeat_timeout_s = 1e300",
            "ready_timeout_s = inf",
            "settle_timeout_s = -1.0",
            "goal_tolerance_rad = 0.0",
            "max_lag_rad = -0.1",
        ] {
            let text = format!("units = []\n[launch]\n{bad}\n");
            let e = LaunchConfig::parse(&text, Path::new("a.toml"))
                .unwrap_err()
                .to_string();
            let field = bad.split(' ').next().unwrap();
            assert!(e.contains(&format!("launch.{field}")), "{bad}: {e}");
        }
    }

    #[test]
    fn errors_name_line_and_field() {
        let e = LaunchConfig::parse("units = []\n[launch]\nprocesses = [\"drivers\"]\nrestart = { policy = \"sometimes\" }\n", Path::new("a.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("a.toml:4:"), "{e}");
        let e = LaunchConfig::parse("units = []\n[launch]\nrate = 5\n", Path::new("a.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.toml:3:") && e.contains("`rate`"), "{e}");
        let e = LaunchConfig::parse("units = []\n[launch]\nrate_hz = 0\n", Path::new("a.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("launch.rate_hz"), "{e}");
    }
}
