//! `pbt-pipeline-bench`: the cost of splitting the arm into processes. Starts the real
//! kinematics and dynamics processes, plays every module's driver itself (publishing module
//! states at the loop rate), and measures, per state, the time until the dynamics output
//! computed from that very state (matched by sequence number) arrives back — the feed-forward a
//! driver adds to its next command.
//!
//! Two paths in one run, in alternating rounds: the dynamics process woken by the module states
//! (the default, two hops: state → dynamics → driver) and, as the baseline, woken by the
//! kinematics process's output (three hops, the path before `DynamicsOutput.v2`). A state whose
//! feed-forward never arrives (superseded before the process took it) is a miss, and every
//! percentile is over all states, misses counted as never arriving.
//!
//! `cargo build --release --workspace && target/release/pbt-pipeline-bench --duration 120`

use anyhow::{bail, Context, Result};
use clap::Parser;
use pbt_ipc::iceoryx2::prelude::CallbackProgression;
use pbt_ipc::Node;
use pbt_msgs::{monotonic_ns, ModuleState, Namespace, MODE_BENDING};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

#[derive(Parser)]
#[command(
    about = "Latency driver state → dynamics → driver, with real processes, against the \
                   three-hop path through the kinematics process"
)]
struct Args {
    /// Arm config.
    #[arg(long, default_value = "configs/two_module_arm.toml")]
    config: PathBuf,
    /// Measuring time per path [s] (split into `--rounds` alternating rounds).
    #[arg(long, default_value_t = 30.0)]
    duration: f64,
    /// Rounds per path, alternating between the paths.
    #[arg(long, default_value_t = 3)]
    rounds: u32,
    /// Module state rate [Hz].
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Wait strategies of the dynamics process on the two-hop path, each measured as a path
    /// of its own (`event`, `spin`, `hybrid[:µs]`); the baseline always sleeps on events.
    #[arg(long, value_delimiter = ',', default_value = "event")]
    wait: Vec<pbt_ipc::WaitStrategy>,
    /// Also measure the two-hop path (`event`) without the kinematics process beside it: on a
    /// launch every module state wakes it too, and on two cores it competes with the path.
    #[arg(long)]
    alone: bool,
    /// Where the node programs are (default: beside this program).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
}

struct Kill(Vec<Child>);
impl Drop for Kill {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// What one path measured over its rounds.
#[derive(Default)]
struct Measured {
    produced: u64,
    /// State to feed-forward back, per matched state `[ns]`.
    total: Vec<u64>,
    /// State stamp to the dynamics process taking it `[ns]` (its `woke_ns`).
    to_process: Vec<u64>,
    /// The process's own time `[ns]` (`computed_ns − woke_ns`).
    compute: Vec<u64>,
    /// Published to received back `[ns]`.
    back: Vec<u64>,
}

impl Measured {
    fn matched_ratio(&self) -> f64 {
        self.total.len() as f64 / self.produced.max(1) as f64
    }

    /// Percentile `p` over every produced state, a missed one counted as never arriving:
    /// `None` when the percentile falls among the misses.
    fn over_all(&self, p: f64) -> Option<f64> {
        let mut v = self.total.clone();
        v.sort_unstable();
        let i = ((self.produced.max(1) - 1) as f64 * p).round() as usize;
        v.get(i).map(|ns| *ns as f64 / 1e3)
    }
}

fn pct(v: &[u64], p: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_unstable();
    v.get(((v.len().max(1) - 1) as f64 * p) as usize)
        .map_or(f64::NAN, |ns| *ns as f64 / 1e3)
}

fn show(v: Option<f64>) -> String {
    v.map_or("missed".to_string(), |us| format!("{us:.1} µs"))
}

fn main() -> Result<()> {
    let args = Args::parse();
    let spec = pbt_model::load(&args.config)?;
    let bin = match &args.bin_dir {
        Some(b) => b.clone(),
        None => std::env::current_exe()?
            .parent()
            .context("exe dir")?
            .to_path_buf(),
    };
    for prog in ["pbt-kinematics-node", "pbt-dynamics-node"] {
        if !bin.join(prog).is_file() {
            bail!(
                "{} not found: build it with `cargo build --release -p pbt-kinematics-node -p pbt-dynamics-node`",
                bin.join(prog).display()
            );
        }
    }
    let rounds = args.rounds.max(1);
    let round_s = args.duration / f64::from(rounds);
    // The paths: each wait strategy on the two-hop path, then the three-hop baseline.
    let mut paths: Vec<(&str, pbt_ipc::WaitStrategy, Measured)> = args
        .wait
        .iter()
        .map(|w| ("states", *w, Measured::default()))
        .collect();
    if args.alone {
        paths.push((
            "states-alone",
            pbt_ipc::WaitStrategy::Event,
            Measured::default(),
        ));
    }
    paths.push((
        "kinematics",
        pbt_ipc::WaitStrategy::Event,
        Measured::default(),
    ));
    for r in 0..rounds {
        for (i, (trigger, wait, into)) in paths.iter_mut().enumerate() {
            // Short: the namespace ends up in the event sockets' paths (at most 108 bytes).
            let ns = Namespace::new(&format!("pipeline-{}-{r}-{i}", std::process::id()))?;
            measure(&args, &spec, &bin, &ns, (trigger, *wait), round_s, into)?;
        }
    }
    println!(
        "pipeline, {} modules at {:.0} Hz, {:.0} s per path in {rounds} alternating rounds; \
         percentiles over every state (a missed one never arrives):",
        spec.n_units(),
        args.rate_hz,
        args.duration
    );
    for (trigger, wait, m) in &paths {
        let name = if *trigger == "states" {
            format!("state → dynamics → back (2 hops, --wait {wait})")
        } else if *trigger == "states-alone" {
            format!("state → dynamics → back (2 hops, --wait {wait}, no kinematics process)")
        } else {
            "state → kinematics → dynamics → back (3 hops, baseline, event)".to_string()
        };
        println!("  {name}:");
        println!(
            "    matched {} of {} states ({:.2} %)",
            m.total.len(),
            m.produced,
            100.0 * m.matched_ratio()
        );
        println!(
            "    p50 {}  p99 {}  p99.9 {}  (matched {:.2} %)",
            show(m.over_all(0.5)),
            show(m.over_all(0.99)),
            show(m.over_all(0.999)),
            100.0 * m.matched_ratio()
        );
        if !m.total.is_empty() {
            println!(
                "    of the matched: to the process p50 {:.1} / p99 {:.1} µs, its compute {:.1} / {:.1} µs, \
                 back {:.1} / {:.1} µs",
                pct(&m.to_process, 0.5),
                pct(&m.to_process, 0.99),
                pct(&m.compute, 0.5),
                pct(&m.compute, 0.99),
                pct(&m.back, 0.5),
                pct(&m.back, 0.99)
            );
        }
    }
    let baseline = &paths[paths.len() - 1].2;
    for (trigger, wait, m) in &paths[..paths.len() - 1] {
        let alone = if *trigger == "states-alone" {
            ", no kinematics process"
        } else {
            ""
        };
        if let (Some(a), Some(b)) = (m.over_all(0.5), baseline.over_all(0.5)) {
            let p99 = match (m.over_all(0.99), baseline.over_all(0.99)) {
                (Some(a), Some(b)) => format!("{:.2}×", b / a),
                _ => "n/a (a path missed more than 1 %)".to_string(),
            };
            println!(
                "  baseline / 2 hops with {wait}{alone}: p50 {:.2}×, p99 {p99}",
                b / a
            );
        }
    }
    Ok(())
}

/// One dynamics output as the receiving thread took it: the state sequence of unit 1 it was
/// computed from, when it arrived, and the process's own stamps `[ns]`.
struct Arrival {
    seq: u64,
    at_ns: u64,
    woke_ns: u64,
    computed_ns: u64,
}

/// One round of one path: its own namespace and processes, `seconds` of states after a warm-up.
///
/// The states go out on an exact 1/`rate_hz` schedule (`clock_nanosleep` to each slot, as a
/// driver host's loop does), and a second thread sleeps on the outputs' wake-up and stamps each
/// as it arrives. (A first version published from the thread that also waited for the outputs on
/// an iceoryx2 WaitSet, whose timeout wakes up to a millisecond late: half of its slots were
/// more than 0.5 ms late and one in nine came less than 0.5 ms after the one before, a burst the
/// event-woken processes took as one state; those were the "superseded" 10 %.)
fn measure(
    args: &Args,
    spec: &pbt_model::ArmSpec,
    bin: &Path,
    ns: &Namespace,
    (trigger, wait): (&str, pbt_ipc::WaitStrategy),
    seconds: f64,
    into: &mut Measured,
) -> Result<()> {
    let node = Node::new(ns, "pipeline-bench")?;
    let states = (1..=spec.n_units())
        .map(|k| Ok(node.publisher(&ns.module_state(k)?)?))
        .collect::<Result<Vec<_>>>()?;
    let mut children = Kill(Vec::new());
    let alone = trigger == "states-alone";
    let trigger = if alone { "states" } else { trigger };
    for (prog, extra) in [
        ("pbt-kinematics-node", None),
        ("pbt-dynamics-node", Some(trigger)),
    ] {
        if alone && extra.is_none() {
            continue;
        }
        let path = bin.join(prog);
        let mut c = Command::new(&path);
        c.args([
            "--config",
            &args.config.display().to_string(),
            "--namespace",
            ns.arm(),
        ]);
        if let Some(t) = extra {
            c.args(["--trigger", t, "--wait", &wait.to_string()]);
        }
        children.0.push(
            c.stdin(Stdio::null())
                .spawn()
                .with_context(|| format!("starting {}", path.display()))?,
        );
    }
    // The receiving thread: its own node, asleep on the outputs' wake-up.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel::<Arrival>();
    let receiver = {
        let (ns, stop) = (ns.clone(), stop.clone());
        std::thread::spawn(move || -> Result<()> {
            let opts = pbt_ipc::NodeOptions {
                handle_signals: false,
                ..pbt_ipc::NodeOptions::default()
            };
            let node = Node::with_options(&ns, "pipeline-bench-rx", opts)?;
            let dynamics = node.waking_subscriber(&ns.dynamics())?;
            let waitset = node.waitset()?;
            let _guard = dynamics
                .listener()
                .map(|l| waitset.attach_notification(l))
                .transpose()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                while let Some(out) = dynamics.next()? {
                    let at_ns = monotonic_ns();
                    let d = out.value();
                    let _ = tx.send(Arrival {
                        seq: d.source_state_seq[0],
                        at_ns,
                        woke_ns: d.woke_ns,
                        computed_ns: d.computed_ns,
                    });
                }
                node.wait_events(&waitset, Duration::from_millis(10), |_| {
                    CallbackProgression::Continue
                });
            }
            Ok(())
        })
    };
    let period_ns = (1e9 / args.rate_hz).round() as u64;
    let mut sent: HashMap<u64, u64> = HashMap::new();
    let warmup_ns = 2_000_000_000u64;
    let t0 = monotonic_ns();
    let end = t0 + warmup_ns + (seconds * 1e9) as u64;
    let mut slot = t0;
    let mut k = 0u64;
    let mut produced = 0u64;
    while slot < end {
        if !node.sleep_until_ns(slot) {
            bail!("interrupted");
        }
        // One module state per module per period; unit 1 carries the sequence we match on.
        let stamp = monotonic_ns();
        let th = 0.3 + 0.2 * ((k as f64) * 1e-3).sin();
        let measuring = stamp > t0 + warmup_ns;
        for (i, p) in states.iter().enumerate() {
            let s = ModuleState {
                module: (i + 1) as u16,
                mode: MODE_BENDING,
                phi_rad: 0.1,
                theta_rad: th,
                ..Default::default()
            };
            p.publish_stamped(&s, stamp)?;
            if i == 0 && measuring {
                sent.insert(p.sequence(), stamp);
                produced += 1;
            }
        }
        k += 1;
        // The next slot after now: a slot this thread overslept is skipped, not sent late in a
        // burst (a driver host's loop does the same).
        slot += period_ns;
        let now = monotonic_ns();
        if now > slot {
            slot += (now - slot).div_ceil(period_ns) * period_ns;
        }
    }
    // The last states' outputs: 20 ms more.
    std::thread::sleep(Duration::from_millis(20));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    receiver
        .join()
        .map_err(|_| anyhow::anyhow!("the receiving thread panicked"))??;
    drop(children);
    let mut matched = 0u64;
    for a in rx.try_iter() {
        // The first output computed from a state is the one a driver would use.
        if let Some(t) = sent.remove(&a.seq) {
            matched += 1;
            into.total.push(a.at_ns.saturating_sub(t));
            into.to_process.push(a.woke_ns.saturating_sub(t));
            into.compute.push(a.computed_ns.saturating_sub(a.woke_ns));
            into.back.push(a.at_ns.saturating_sub(a.computed_ns));
        }
    }
    if produced > 0 && matched == 0 {
        bail!("no dynamics output matched a state ({trigger}): are the nodes running?");
    }
    into.produced += produced;
    Ok(())
}
