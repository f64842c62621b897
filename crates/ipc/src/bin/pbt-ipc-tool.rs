/*! `pbt-ipc-tool`: introspection of a pbt arm (`topics`, `echo`, `hz`, `nodes`), the same
functions the `pbt` CLI exposes. */

use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use pbt_ipc::introspect::{self, EchoOptions, HzOptions, NodesOptions, TopicsOptions};
use pbt_msgs::Namespace;

#[derive(Parser)]
#[command(about = "Inspect the IPC of a pbt arm")]
struct Args {
    /// Arm namespace (the `<arm>` in `pbt/<arm>/…`).
    #[arg(long, env = "PBT_ARM", default_value = "default")]
    arm: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List services with type, publishers and subscribers.
    Topics {
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Also list the wake-up event services.
        #[arg(long)]
        all: bool,
    },
    /// Print decoded samples of a topic.
    Echo {
        /// Topic relative to the arm (`module/2/state`) or a full service name.
        topic: String,
        /// One JSON object per line.
        #[arg(long)]
        json: bool,
        /// Stop after this many samples.
        #[arg(long)]
        count: Option<u64>,
        /// Stop after this many seconds without a sample.
        #[arg(long)]
        timeout: Option<f64>,
    },
    /// Measure the rate and jitter of a topic.
    Hz {
        /// Topic relative to the arm or a full service name.
        topic: String,
        /// Measuring time (s).
        #[arg(long, default_value_t = 5.0)]
        duration: f64,
        /// Stop after this many samples.
        #[arg(long)]
        count: Option<u64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// List the arm's nodes (alive, dead, cleaned).
    Nodes {
        /// Remove the stale resources of dead nodes.
        #[arg(long)]
        cleanup: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`| head`) is a normal end, not an error.
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pbt-ipc-tool: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

fn run(args: Args) -> anyhow::Result<()> {
    let ns = Namespace::new(&args.arm)?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match args.command {
        Command::Topics { json, all } => {
            let opts = TopicsOptions {
                json,
                include_wake_events: all,
            };
            introspect::topics(&ns, &mut out, &opts)?;
        }
        Command::Echo {
            topic,
            json,
            count,
            timeout,
        } => {
            let opts = EchoOptions {
                topic,
                json,
                count,
                idle_timeout: timeout.map(Duration::from_secs_f64),
            };
            introspect::echo(&ns, &mut out, &opts)?;
        }
        Command::Hz {
            topic,
            duration,
            count,
            json,
        } => {
            let mut opts = HzOptions::new(&topic);
            opts.duration = Duration::from_secs_f64(duration);
            opts.count = count;
            opts.json = json;
            introspect::hz(&ns, &mut out, &opts)?;
        }
        Command::Nodes { cleanup, json } => {
            introspect::nodes(&ns, &mut out, &NodesOptions { cleanup, json })?;
        }
    }
    Ok(())
}
