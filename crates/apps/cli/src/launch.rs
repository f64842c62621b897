//! `pbt launch`: the whole arm as processes, with a task, supervision and a summary.

use anyhow::{Context, Result};
use pbt_launcher::task::{Task, TaskRunner};
use pbt_launcher::{Launch, LaunchOptions, ProcessKind, RerunSink};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// Arguments of `pbt launch`.
#[derive(Debug, clap::Args)]
pub struct LaunchArgs {
    /// Arm config (TOML); its optional `[launch]` table sets processes, rates, restart policy.
    pub config: PathBuf,
    #[command(flatten)]
    pub namespace: pbt_ipc::NamespaceArgs,
    /// Stop after this many seconds (by default, when the task is done).
    #[arg(long, value_parser = pbt_ipc::args::seconds, allow_hyphen_values = true)]
    pub duration: Option<Duration>,
    /// Task file (`[[step]]` tables). By default, the config's `[launch] task`, else the
    /// paper's demonstration.
    #[arg(long)]
    pub task: Option<PathBuf>,
    /// Work among this scene (a reference name or a scene file) instead of the config's or the
    /// task file's `scene`: the planner plans around it.
    #[arg(long)]
    pub scene: Option<String>,
    /// Run no task: bring the arm up and hold (until --duration or Ctrl-C).
    #[arg(long, conflicts_with = "task")]
    pub idle: bool,
    /// Save the recording to this `.rrd` file.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Also record every IPC topic into this MCAP file (`pbt record`; `pbt replay` plays it
    /// back, `pbt replay --rerun` re-runs the pure nodes on a lockstep one).
    #[arg(long, value_name = "FILE")]
    pub record_ipc: Option<PathBuf>,
    /// Where the logger sends its recording.
    #[arg(long, value_enum)]
    pub rerun: Option<Sink>,
    /// Viewer address for `--rerun connect`.
    #[arg(long)]
    pub connect: Option<String>,
    /// Processes to start (comma-separated: logger, drivers, kinematics, dynamics, planner).
    #[arg(long, value_delimiter = ',')]
    pub processes: Option<Vec<Proc>>,
    /// Do not build missing programs first (when run through cargo, `pbt launch` builds them).
    #[arg(long)]
    pub no_build: bool,
    /// Lockstep: the world steps only once every driver, the kinematics, dynamics and planner
    /// processes and the task have had their turn, all on the world's clock, so that a run is
    /// reproducible bit for bit on any machine load (every module on the sim plugin).
    #[arg(long)]
    pub lockstep: bool,
}

/// Recording sink.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Sink {
    /// Save an .rrd file.
    Save,
    /// Spawn a viewer.
    Spawn,
    /// Connect to a running viewer.
    Connect,
    /// No logger.
    Off,
}

/// Process kinds for `--processes`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Proc {
    /// The rerun logger.
    Logger,
    /// The simulated world (when every module uses the sim plugin).
    World,
    /// One driver host per module.
    Drivers,
    /// The host arm's driver (arms on a host arm).
    Host,
    /// Kinematics.
    Kinematics,
    /// Dynamics.
    Dynamics,
    /// Planner and executor.
    Planner,
}

/// Under `cargo run`, builds the programs and plugins a launch needs with the same profile.
fn build_programs(config: &Path) -> Result<()> {
    let Ok(cargo) = std::env::var("CARGO") else {
        return Ok(());
    };
    let exe = std::env::current_exe()?;
    let profile = exe
        .parent()
        .and_then(|p| p.file_name())
        .and_then(|n| n.to_str())
        .unwrap_or("debug");
    let spec = pbt_model::load(config)?;
    let text = std::fs::read_to_string(config)?;
    let cfg = pbt_launcher::LaunchConfig::parse(&text, config)?;
    let pkgs = pbt_launcher::required_packages(&spec, &cfg);
    let mut cmd = std::process::Command::new(cargo);
    cmd.arg("build").arg("--quiet");
    if profile == "release" {
        cmd.arg("--release");
    }
    for p in &pkgs {
        cmd.args(["-p", p]);
    }
    eprintln!("pbt launch: building {}", pkgs.join(", "));
    let status = cmd.status().context("running cargo build")?;
    anyhow::ensure!(
        status.success(),
        "cargo build of {} failed",
        pkgs.join(", ")
    );
    Ok(())
}

pub fn launch(a: &LaunchArgs) -> Result<ExitCode> {
    if !a.no_build {
        build_programs(&a.config)?;
    }
    let opts = LaunchOptions {
        config: a.config.clone(),
        namespace: a.namespace.namespace.clone(),
        rerun: a.rerun.map(|s| match s {
            Sink::Save => RerunSink::Save,
            Sink::Spawn => RerunSink::Spawn,
            Sink::Connect => RerunSink::Connect,
            Sink::Off => RerunSink::Off,
        }),
        record: a.record.clone(),
        record_ipc: a.record_ipc.clone(),
        connect_url: a.connect.clone(),
        processes: a.processes.as_ref().map(|v| {
            v.iter()
                .map(|p| match p {
                    Proc::Logger => ProcessKind::Logger,
                    Proc::World => ProcessKind::World,
                    Proc::Drivers => ProcessKind::Drivers,
                    Proc::Host => ProcessKind::Host,
                    Proc::Kinematics => ProcessKind::Kinematics,
                    Proc::Dynamics => ProcessKind::Dynamics,
                    Proc::Planner => ProcessKind::Planner,
                })
                .collect()
        }),
        bin_dir: std::env::var_os("PBT_BIN_DIR").map(PathBuf::from),
        scene: match (&a.scene, &a.task) {
            (Some(s), _) => Some(s.clone()),
            (None, Some(task)) if !a.idle => Task::scene_of(task)?,
            _ => None,
        },
        lockstep: a.lockstep,
        runs_task: !a.idle,
    };
    let mut launch = Launch::prepare(&opts, Box::new(std::io::stdout()))?;
    let task = if a.idle || !launch.config().processes.contains(&ProcessKind::Planner) {
        None
    } else {
        Some(match &a.task {
            Some(path) => Task::load(path, launch.spec())?,
            None => match &launch.config().task {
                Some(path) => Task::load(path, launch.spec())?,
                None => Task::demo(launch.spec()),
            },
        })
    };
    let record = match launch.config().rerun {
        RerunSink::Save if launch.config().processes.contains(&ProcessKind::Logger) => Some(
            launch
                .config()
                .record
                .clone()
                .unwrap_or_else(|| PathBuf::from(format!("{}.rrd", launch.spec().name))),
        ),
        _ => None,
    };
    if let Err(e) = launch.start() {
        let summary = launch.shutdown(Duration::from_secs(2));
        print_summary(&summary, None, None);
        return Err(e.into());
    }
    let mut runner = match task {
        Some(t) => Some(TaskRunner::new(launch.node(), launch.spec(), t)?),
        None => None,
    };
    if let (true, Some(r)) = (launch.config().lockstep, runner.as_mut()) {
        r.join_lockstep(launch.node())?;
        // The runner waits for its turns itself.
        launch.set_pace(Duration::ZERO);
    }
    let duration = a.duration;
    let mut stdout = std::io::stdout();
    let result = launch.run(duration, |l| match runner.as_mut() {
        Some(r) => {
            r.advance(l.node(), &mut stdout, Duration::from_millis(10));
            r.finished()
        }
        None => false,
    });
    // The runner's ports live on the launcher's node: close them before checking shared memory.
    let report = runner.take().map(|r| r.report().clone());
    let summary = launch.shutdown(Duration::from_secs(3));
    print_summary(&summary, report.as_ref(), record.as_deref());
    let interrupted = matches!(result, Ok(false));
    let ok = result.is_ok()
        && !interrupted
        && report
            .as_ref()
            .is_none_or(|r| r.failure.is_none() && r.completed == r.total)
        && summary.leftover_files.is_empty();
    if let Err(e) = result {
        eprintln!("pbt launch: {}", pbt_ipc::error_chain(&e));
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn print_summary(
    s: &pbt_launcher::Summary,
    task: Option<&pbt_launcher::task::TaskReport>,
    record: Option<&Path>,
) {
    println!("summary: {:.2} s", s.elapsed.as_secs_f64());
    println!(
        "  {:<12} {:>9} {:>8} {:>13} {:>9} {:>9}  {:<9} ended",
        "process", "cycles", "missed", "late/overrun", "restarts", "fresh ff", "sched"
    );
    for p in &s.processes {
        println!(
            "  {:<12} {:>9} {:>8} {:>13} {:>9} {:>9}  {:<9} {}",
            p.name,
            p.cycles,
            p.missed_cycles,
            format!("{}/{}", p.missed_late_wakeup, p.missed_overrun),
            p.restarts,
            p.fresh_inputs
                .map_or("-".to_string(), |r| format!("{:.2} %", 100.0 * r)),
            p.scheduling,
            p.ended
        );
    }
    for p in &s.processes {
        if let Some(e) = &p.rt_refused {
            println!(
                "  SCHED_FIFO not granted to {} ({e}): its loop ran at normal priority",
                p.name
            );
        }
    }
    let restarts: u32 = s.processes.iter().map(|p| p.restarts).sum();
    let missed: u64 = s.processes.iter().map(|p| p.missed_cycles).sum();
    println!("  restarts {restarts}, missed deadlines {missed}");
    if let Some(t) = task {
        println!(
            "  task: {}/{} steps, max tracking error {:.3} mrad, max goal error {:.3} mrad, clock held {:.2} s for lag{}",
            t.completed,
            t.total,
            t.max_tracking_error * 1e3,
            t.max_goal_error * 1e3,
            t.lag_hold_s,
            t.failure
                .as_ref()
                .map(|f| format!(", FAILED: {f}"))
                .unwrap_or_default()
        );
    }
    if s.leftover_files.is_empty() {
        println!("  shared memory: clean");
    } else {
        println!(
            "  shared memory: {} file(s) left: {:?}",
            s.leftover_files.len(),
            s.leftover_files
        );
    }
    if let Some(r) = record {
        if r.exists() {
            println!(
                "  recording: {} (open it with `rerun {}`)",
                r.display(),
                r.display()
            );
        }
    }
}
