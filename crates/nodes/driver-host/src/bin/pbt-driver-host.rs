//! `pbt-driver-host`: one module's driver process, and the client commands that talk to it.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use pbt_driver_host::HostOptions;
use pbt_ipc::driver::{request_reset, request_swap};

#[derive(Parser)]
#[command(
    name = "pbt-driver-host",
    about = "Runs one module's driver loop through a plugin; `swap`/`reset` talk to a running host"
)]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Args)]
struct RunArgs {
    /// Arm config (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Module number k (1 = at the base).
    #[arg(long)]
    module: Option<usize>,
    #[command(flatten)]
    namespace: pbt_ipc::NamespaceArgs,
    /// Loop rate [Hz].
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Plugin name or library path instead of the config's.
    #[arg(long)]
    plugin: Option<String>,
    /// Hold position when the newest command is older than this [ms].
    #[arg(long, default_value_t = 100)]
    watchdog_ms: u64,
    /// Swap automatically when the plugin file changes (e.g. after `cargo build`).
    #[arg(long)]
    watch: bool,
    /// Run the loop under SCHED_FIFO at this priority (1-99; 0 = do not ask). Needs root,
    /// CAP_SYS_NICE or an RLIMIT_RTPRIO; when refused the loop runs normally and says so.
    #[arg(long, default_value_t = 50)]
    rt_priority: i32,
    /// Start with the e-stop latched (the launcher restarts an e-stopped module's host so).
    #[arg(long)]
    start_estopped: bool,
    /// Resume at this state after a restart: `PHI,THETA,MODE` [rad, rad, P|B] (the launcher
    /// passes the module's last state).
    #[arg(long, value_parser = parse_resume, allow_hyphen_values = true)]
    resume_from: Option<(f64, f64, pbt_model::Mode)>,
    /// Stop after this many seconds.
    #[arg(long)]
    duration_s: Option<f64>,
    /// Take part in a lockstep run (`pbt launch --lockstep`): one cycle per turn of the world
    /// process, on its simulated clock.
    #[arg(long)]
    lockstep: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Run the driver loop (the default when no subcommand is given).
    Run(RunArgs),
    /// Ask a running host to swap its plugin; waits for the outcome.
    Swap {
        #[command(flatten)]
        namespace: pbt_ipc::NamespaceArgs,
        /// Module number.
        #[arg(long)]
        module: usize,
        /// Plugin library (or plugin name).
        #[arg(long)]
        plugin: PathBuf,
        /// Wait at most this long [s].
        #[arg(long, default_value = "10", value_parser = pbt_ipc::args::seconds, allow_hyphen_values = true)]
        timeout_s: Duration,
    },
    /// Release a latched e-stop on a running host.
    Reset {
        #[command(flatten)]
        namespace: pbt_ipc::NamespaceArgs,
        /// Module number.
        #[arg(long)]
        module: usize,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            pbt_ipc::say!("pbt-driver-host: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        None => host(cli.run),
        Some(Command::Run(a)) => host(a),
        Some(Command::Swap {
            namespace,
            module,
            plugin,
            timeout_s,
        }) => {
            let ns = namespace.resolve(None)?;
            let r = request_swap(&ns, module, &plugin, timeout_s)?;
            println!("{}", r.message);
            Ok(())
        }
        Some(Command::Reset { namespace, module }) => {
            let ns = namespace.resolve(None)?;
            let r = request_reset(&ns, module, Duration::from_secs(5))?;
            println!("module {module}: {}", r.message);
            Ok(())
        }
    }
}

fn host(a: RunArgs) -> Result<()> {
    let config = a
        .config
        .context("--config is required to run a driver host")?;
    let module = a
        .module
        .context("--module is required to run a driver host")?;
    anyhow::ensure!(
        a.rate_hz.is_finite() && a.rate_hz > 0.0 && a.rate_hz <= 100_000.0,
        "--rate-hz {}: give a loop rate in (0, 100000] Hz",
        a.rate_hz
    );
    if let Some(d) = a.duration_s {
        pbt_ipc::args::checked_seconds(d).map_err(|why| anyhow::anyhow!("--duration-s {why}"))?;
    }
    let arm = pbt_model::load(&config)?;
    let ns = a.namespace.resolve(Some(&arm.name))?;
    let mut opts = HostOptions::new(ns, arm, module);
    opts.rate_hz = a.rate_hz;
    opts.plugin = a.plugin;
    opts.watch = a.watch;
    opts.rt_priority = (a.rt_priority != 0).then_some(a.rt_priority);
    opts.start_estopped = a.start_estopped;
    opts.resume_from = a.resume_from;
    opts.lockstep = a.lockstep;
    opts.controller.watchdog = Duration::from_millis(a.watchdog_ms);
    opts.max_cycles = a.duration_s.map(|s| (s * a.rate_hz).ceil() as u64);
    pbt_driver_host::run(opts)?;
    Ok(())
}

/// `PHI,THETA,MODE`, e.g. `0.5,-1.2,B`.
fn parse_resume(s: &str) -> Result<(f64, f64, pbt_model::Mode), String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [phi, theta, mode] = parts[..] else {
        return Err(format!("{s:?}: give PHI,THETA,MODE, e.g. 0.5,-1.2,B"));
    };
    let num = |t: &str| {
        t.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{t:?} is not a finite angle [rad]"))
    };
    let mode = match mode {
        "P" | "p" => pbt_model::Mode::Prismatic,
        "B" | "b" => pbt_model::Mode::Bending,
        other => return Err(format!("mode {other:?}: P or B")),
    };
    Ok((num(phi)?, num(theta)?, mode))
}
