//! `pbt driver swap | reset` (a running driver host, through the IPC layer) and `pbt can …`.

use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// `pbt driver …`.
#[derive(Debug, clap::Subcommand)]
pub enum DriverCommand {
    /// Replace a running module's driver plugin without stopping the arm.
    Swap {
        #[command(flatten)]
        arm: crate::ipc::ArmNs,
        /// Module number (1 = at the base).
        #[arg(long)]
        module: usize,
        /// Plugin library (`path/to/libpbt_plugin_x.so`) or plugin name (`sim`).
        #[arg(long)]
        plugin: PathBuf,
        /// Wait at most this long for the outcome [s].
        #[arg(long, default_value = "10", value_parser = pbt_ipc::args::seconds, allow_hyphen_values = true)]
        timeout: Duration,
    },
    /// Release a latched e-stop on a module.
    Reset {
        #[command(flatten)]
        arm: crate::ipc::ArmNs,
        /// Module number.
        #[arg(long)]
        module: usize,
    },
    /// Hand a module over: release its command-source lock so that the next publisher of
    /// module commands (another executor, a teleoperation tool) takes over.
    Release {
        #[command(flatten)]
        arm: crate::ipc::ArmNs,
        /// Module number.
        #[arg(long)]
        module: usize,
    },
}

pub fn driver(cmd: &DriverCommand) -> Result<ExitCode> {
    let result = match cmd {
        DriverCommand::Swap {
            arm,
            module,
            plugin,
            timeout,
        } => pbt_ipc::driver::request_swap(&arm.ns()?, *module, plugin, *timeout),
        DriverCommand::Reset { arm, module } => {
            pbt_ipc::driver::request_reset(&arm.ns()?, *module, Duration::from_secs(5))
        }
        DriverCommand::Release { arm, module } => {
            pbt_ipc::driver::request_release(&arm.ns()?, *module, Duration::from_secs(5))
        }
    };
    let reply = match result {
        Ok(r) => r,
        Err(pbt_ipc::driver::RequestError::Refused { module, message }) => {
            eprintln!(
                "pbt driver: module {module} refused: {message}; the running plugin keeps driving"
            );
            return Ok(ExitCode::from(1));
        }
        Err(e) => return Err(e.into()),
    };
    let text = reply.message.as_str();
    if reply.ok != 0 {
        println!(
            "ok: {} {} ({text}; switch {:.1} µs, prepared in {:.2} ms, {} swaps so far)",
            reply.plugin.as_str(),
            reply.version.as_str(),
            reply.switch_ns as f64 / 1e3,
            reply.prepare_ns as f64 / 1e6,
            reply.swaps
        );
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "pbt driver: refused: {text} (still driving: {} {})",
            reply.plugin.as_str(),
            reply.version.as_str()
        );
        Ok(ExitCode::from(1))
    }
}

pub fn can(cmd: &pbt_myactuator_protocol::cli::CanCommand) -> Result<ExitCode> {
    use pbt_myactuator_protocol::cli::{run, RunError};
    match run(cmd, std::io::stdin().lock(), std::io::stdout().lock()) {
        // Frames that could not be decoded: exit 1, after printing every line.
        Ok(Some(s)) if s.failed() => Ok(ExitCode::from(1)),
        Ok(_) => Ok(ExitCode::SUCCESS),
        // The I/O error itself, so that `main` sees a broken pipe (`pbt can decode | head`).
        Err(RunError::Io(e)) => Err(e.into()),
        Err(e) => Err(e.into()),
    }
}

/// `pbt estop`.
#[derive(Debug, clap::Args)]
pub struct EStopArgs {
    #[command(flatten)]
    arm: crate::ipc::ArmNs,
    /// Only this module (by default every module of the arm config).
    #[arg(long)]
    module: Option<usize>,
    /// Release the e-stop (and latched faults) through each module's driver service instead.
    #[arg(long)]
    clear: bool,
    /// Wait at most this long for the modules to report the new state [s].
    #[arg(long, default_value = "5", value_parser = pbt_ipc::args::seconds, allow_hyphen_values = true)]
    timeout: Duration,
}

/// Latches (or with `--clear` releases) the e-stop of a running arm's modules, and counts it
/// done only when each module's state reports it.
pub fn estop(a: &EStopArgs) -> Result<ExitCode> {
    use pbt_msgs::{fault, Event, EventKind};
    let ns = a.arm.ns()?;
    let modules: Vec<usize> = match (a.module, &a.arm.config) {
        (Some(k), _) => vec![k],
        (None, Some(c)) => (1..=pbt_model::load(c)?.n_units()).collect(),
        (None, None) => anyhow::bail!(
            "which modules? give --module K, or the arm config (--config / PBT_CONFIG)"
        ),
    };
    let timeout = a.timeout;
    let node = pbt_ipc::Node::with_options(
        &ns,
        &format!("estop-{}", std::process::id()),
        pbt_ipc::NodeOptions {
            handle_signals: false,
            cleanup_dead_nodes: false,
        },
    )?;
    let states = modules
        .iter()
        .map(|&k| Ok(node.subscriber(&ns.module_state(k)?)?))
        .collect::<Result<Vec<_>>>()?;
    if a.clear {
        for &k in &modules {
            pbt_ipc::driver::request_reset(&ns, k, timeout)?;
        }
    }
    let events = node.publisher(&ns.events())?;
    let start = std::time::Instant::now();
    let mut pending: Vec<usize> = modules.clone();
    let mut next_send = start;
    while !pending.is_empty() && start.elapsed() < timeout {
        if !a.clear && std::time::Instant::now() >= next_send {
            // Repeated until every module shows it: an event is not a delivery receipt.
            for &k in &pending {
                let mut e = Event::new(EventKind::EStop, "pbt estop", "e-stop from pbt estop");
                e.module = k as u16;
                events.publish(&e)?;
            }
            next_send += Duration::from_millis(100);
        }
        pending.retain(|&k| {
            let i = modules.iter().position(|&m| m == k).expect("listed");
            let latched = states[i]
                .latest()
                .ok()
                .flatten()
                .map(|s| s.value().fault_flags & fault::ESTOP != 0);
            !matches!(latched, Some(l) if l != a.clear)
        });
        std::thread::sleep(Duration::from_millis(5));
    }
    let what = if a.clear { "released" } else { "latched" };
    for &k in &modules {
        if pending.contains(&k) {
            eprintln!(
                "pbt estop: module {k}: no state reported the e-stop {what} within {timeout:?}"
            );
        } else {
            println!("module {k}: e-stop {what}");
        }
    }
    Ok(if pending.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
