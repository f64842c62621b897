//! `pbt-bridge`: one side of an arm's link to another machine (see the library).

use clap::Parser;
use pbt_bridge::{BridgeOptions, Side};
use pbt_msgs::Message as _;
use std::path::PathBuf;
use std::time::Duration;

/// One side of a link between an arm and another machine over iceoryx2's Zenoh tunnel: the
/// arm's state topics go out read-only; commands cross only when allowed.
#[derive(Parser)]
#[command(name = "pbt-bridge")]
struct Args {
    #[command(flatten)]
    namespace: pbt_ipc::NamespaceArgs,
    /// The arm config: its name is the namespace when `--namespace` is not given, and a remote
    /// bridge opens the arm's state topics from it at once (without it, it looks for them every
    /// few seconds, and loses samples while it looks).
    #[arg(long, short = 'c', env = "PBT_CONFIG")]
    config: Option<PathBuf>,
    /// This machine reaches the arm (imports its state) instead of running it.
    #[arg(long)]
    remote: bool,
    /// A topic (glob relative to the arm) that crosses besides the state topics; a command
    /// topic (`module/*/command`, `host/command`, `trajectory`) then goes to the arm.
    #[arg(long = "allow", value_name = "GLOB")]
    allow: Vec<String>,
    /// A Zenoh configuration (JSON5); by default Zenoh's own (peer mode, scouting on the LAN).
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// A Zenoh endpoint to listen on (e.g. tcp/0.0.0.0:7447); turns multicast scouting off.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// A Zenoh endpoint to connect to (e.g. tcp/arm-pc:7447); turns multicast scouting off.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// How often the relays and the tunnel are serviced [µs].
    #[arg(long, default_value_t = 1000)]
    poll_us: u64,
    /// Run the bridge (its loop and Zenoh's threads) under SCHED_FIFO at this priority: on a
    /// remote machine of its own, where a stall of the bridge longer than 64 ms overflows the
    /// tunnel's inbox (a fixed 64 frames per topic). Not beside an arm on the same machine:
    /// there its control processes come first (tried here: a FIFO far bridge on the arm's two
    /// cores starved the arm's own bridge into hanging). 0: ordinary scheduling.
    #[arg(long, value_name = "PRIORITY", default_value_t = 0)]
    rt_priority: i32,
    /// Print a line per topic when its relay opens.
    #[arg(long, short)]
    verbose: bool,
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            pbt_ipc::say!("pbt-bridge: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    // The tunnel warns once per sample its inbox dropped (thousands a second when the loop
    // stalls): those are counted as gaps by the far side's relays instead, and a full stderr
    // pipe must not block the loop. `IOX2_LOG_LEVEL` still chooses.
    pbt_ipc::init_logging();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let ns = args.namespace.resolve_with_config(args.config.as_deref())?;
    // Before Zenoh's session starts its threads: they inherit the policy.
    let priority = args.rt_priority;
    if priority > 0 {
        match pbt_ipc::realtime::try_fifo(priority) {
            Ok(()) => pbt_ipc::say!("pbt-bridge: under SCHED_FIFO priority {priority}"),
            Err(e) => pbt_ipc::say!(
                "pbt-bridge: SCHED_FIFO {priority} refused ({e}); relaying at normal priority"
            ),
        }
    }
    let zenoh =
        pbt_bridge::zenoh_config(args.zenoh_config.as_deref(), &args.listen, &args.connect)?;
    let upfront = match &args.config {
        Some(c) => {
            let spec = pbt_model::load(c)?;
            let mut topics = pbt_ipc::arm::arm_topics(&ns, &spec);
            for (topic, type_name) in [
                (
                    ns.world_state().name().to_string(),
                    pbt_msgs::WorldState::TYPE_NAME,
                ),
                (
                    ns.gripper_state().name().to_string(),
                    pbt_msgs::GripperState::TYPE_NAME,
                ),
            ] {
                let rel = ns.relative(&topic).unwrap_or(&topic).to_string();
                topics.push((rel, topic, type_name.to_string()));
            }
            topics
        }
        None => Vec::new(),
    };
    let opts = BridgeOptions {
        upfront,
        side: if args.remote { Side::Remote } else { Side::Arm },
        allow: args.allow.clone(),
        poll: Duration::from_micros(args.poll_us.clamp(50, 100_000)),
        verbose: args.verbose,
        ..BridgeOptions::default()
    };
    let side = if args.remote { "remote" } else { "arm" };
    pbt_ipc::say!(
        "pbt-bridge: arm {} ({side} side{}), state topics out{}",
        ns.arm(),
        pbt_ipc::host_tag()
            .map(|h| format!(", host {h}"))
            .unwrap_or_default(),
        if args.allow.is_empty() {
            String::new()
        } else {
            format!(", also {}", args.allow.join(" "))
        }
    );
    let report = pbt_bridge::run(&ns, zenoh, &opts, &mut |line| {
        pbt_ipc::say!("pbt-bridge: {line}");
    })?;
    let moved: u64 = report.topics.values().map(|v| v.0).sum();
    let missed: u64 = report.topics.values().map(|v| v.1).sum();
    pbt_ipc::say!(
        "pbt-bridge: stopped after {} cycles: {} topic(s), {moved} samples relayed, {missed} missed upstream",
        report.cycles,
        report.topics.len()
    );
    for ((dir, topic), (n, lost)) in &report.topics {
        pbt_ipc::say!("pbt-bridge:   {dir:<3} {topic:<24} {n:>9} relayed {lost:>6} missed");
    }
    Ok(())
}
