//! `pbt-fault-soak`: runs the default launch N times and, in each, injects random faults —
//! SIGKILL of a random process (a driver host, kinematics, dynamics, planner, logger or the
//! launcher itself), a hot swap to a broken plugin, an e-stop and its release — then checks what
//! the measured state shows:
//!
//! - no orphan: every process the launch started has ended;
//! - nothing of the namespace left in shared memory or in its iceoryx2 root (after a killed
//!   launcher, once `pbt nodes --cleanup` ran, as the next launch would do);
//! - every restarted driver resumed without a jump: |Δθ|, |Δφ| between the module's last state
//!   before the kill and the first state of its new host ≤ `--max-jump-rad`;
//! - no joint outside its limits in any module state received;
//! - a swap to a broken plugin was refused and the arm kept publishing; `pbt estop` and
//!   `pbt estop --clear` each reported success (verified by the module states).
//!
//! One line per trial, then the totals. Needs a debug or release build of the workspace
//! (`cargo build --workspace`): it runs the binaries beside its own.

use anyhow::{bail, Context, Result};
use clap::Parser;
use pbt_msgs::{ModuleState, Namespace, MODE_BENDING};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(about = "Random faults against real launches, each run checked")]
struct Args {
    /// Launches to run.
    #[arg(long, default_value_t = 100)]
    trials: u32,
    /// Seed of the fault schedule (the same seed injects the same faults at the same times).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Arm config.
    #[arg(long, default_value = "configs/two_module_arm.toml")]
    config: PathBuf,
    /// Length of each launch [s].
    #[arg(long, default_value_t = 8.0)]
    duration: f64,
    /// Largest |Δθ| or |Δφ| across a driver restart that counts as no jump [rad].
    #[arg(long, default_value_t = 0.05)]
    max_jump_rad: f64,
    /// Run only this trial of the seed's sequence (the same faults at the same times).
    #[arg(long)]
    only: Option<u32>,
    /// Where the launch output of a trial with a problem is written.
    #[arg(long, default_value = "/tmp")]
    log_dir: PathBuf,
}

/// xorshift64*: a fixed, dependency-free generator, so a seed reproduces a schedule.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Fault {
    Kill(String),
    KillLauncher,
    BrokenSwap(usize, &'static str),
    EStop,
}

impl Fault {
    fn label(&self) -> String {
        match self {
            Fault::Kill(p) => format!("kill {p}"),
            Fault::KillLauncher => "kill launcher".into(),
            Fault::BrokenSwap(k, p) => format!("swap module {k} to {p}"),
            Fault::EStop => "e-stop + clear".into(),
        }
    }
}

const BROKEN: [&str; 3] = [
    "testing-panic-configure",
    "testing-wrong-abi",
    "testing-missing-symbol",
];

fn schedule(rng: &mut Rng, n_units: usize, duration: f64) -> Vec<(f64, Fault)> {
    let mut procs: Vec<String> = (1..=n_units).map(|k| format!("driver-{k}")).collect();
    procs.extend(["kinematics", "dynamics", "planner", "logger"].map(String::from));
    let n = 1 + rng.below(3) as usize;
    let mut out = Vec::new();
    for _ in 0..n {
        let at = 0.5 + rng.unit() * (duration - 3.0).max(0.5);
        let f = match rng.below(20) {
            0 => Fault::KillLauncher,
            1..=10 => Fault::Kill(procs[rng.below(procs.len() as u64) as usize].clone()),
            11..=15 => Fault::BrokenSwap(
                1 + rng.below(n_units as u64) as usize,
                BROKEN[rng.below(BROKEN.len() as u64) as usize],
            ),
            _ => Fault::EStop,
        };
        out.push((at, f));
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Once the launcher is gone nothing else can happen.
    if let Some(i) = out.iter().position(|(_, f)| *f == Fault::KillLauncher) {
        out.truncate(i + 1);
    }
    out
}

/// A module state as received, with its publisher (a restarted host is a new publisher).
struct Sample {
    at: Instant,
    origin: u128,
    state: ModuleState,
}

struct Trial {
    ns: String,
    child: Child,
    lines: Receiver<(Instant, String)>,
    seen: Vec<(Instant, String)>,
    pids: BTreeMap<String, Vec<u32>>,
}

impl Trial {
    fn pump(&mut self) {
        while let Ok((t, l)) = self.lines.try_recv() {
            if let Some((name, pid)) = ready_line(&l) {
                self.pids.entry(name).or_default().push(pid);
            }
            self.seen.push((t, l));
        }
    }

    fn wait_for(&mut self, needle: &str, timeout: Duration) -> Result<()> {
        let end = Instant::now() + timeout;
        loop {
            self.pump();
            if self.seen.iter().any(|(_, l)| l.contains(needle)) {
                return Ok(());
            }
            if Instant::now() > end {
                bail!("no {needle:?} within {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn pid(&self, name: &str) -> Option<u32> {
        self.pids.get(name).and_then(|v| v.last().copied())
    }
}

/// `("driver-1", 1234)` from `  ready  driver-1     pid 1234    in   12 ms`.
fn ready_line(l: &str) -> Option<(String, u32)> {
    let rest = l.trim_start().strip_prefix("ready")?;
    let mut it = rest.split_whitespace();
    let name = it.next()?.to_string();
    (it.next()? == "pid").then_some(())?;
    Some((name, it.next()?.parse().ok()?))
}

fn kill9(pid: u32) {
    #[allow(unsafe_code)]
    // SAFETY: kill(2) on a pid read from the launcher's own output.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGKILL);
    }
}

/// `close_range` flag: mark the descriptors close-on-exec instead of closing them now (Linux 5.11).
const CLOSE_RANGE_CLOEXEC: u32 = 1 << 2;

fn pbt(bin: &Path, args: &[&str]) -> std::process::Output {
    use std::os::unix::process::CommandExt as _;
    let mut cmd = Command::new(bin.join("pbt"));
    cmd.args(args).stdin(Stdio::null());
    // This process holds an iceoryx2 node: its descriptors must not leak into the command (an
    // inherited copy made `pbt estop` miss the module states, see the launcher's `spawn`).
    #[allow(unsafe_code)]
    // SAFETY: close_range between fork and exec is a plain syscall, async-signal-safe.
    unsafe {
        cmd.pre_exec(|| {
            libc::syscall(libc::SYS_close_range, 3u32, u32::MAX, CLOSE_RANGE_CLOEXEC);
            Ok(())
        });
    }
    cmd.output().unwrap_or_else(|e| panic!("pbt: {e}"))
}

struct Outcome {
    faults: Vec<String>,
    problems: Vec<String>,
    max_jump: f64,
    restarts_checked: usize,
}

/// One trial; `None` when `--only` skips it (its schedule is drawn all the same).
fn run_trial(args: &Args, bin: &Path, i: u32, rng: &mut Rng) -> Result<Option<Outcome>> {
    let spec = pbt_model::load(&args.config)?;
    let n = spec.n_units();
    let plan = schedule(rng, n, args.duration);
    if args.only.is_some_and(|o| o != i) {
        return Ok(None);
    }
    let ns_name = format!("soak{}-{i}", args.seed);
    let ns = Namespace::new(&ns_name)?;
    let rec = std::env::temp_dir().join(format!("pbt-soak-{}-{i}.rrd", std::process::id()));
    let mut child = Command::new(bin.join("pbt"))
        .arg("launch")
        .arg(&args.config)
        .args(["--no-build", "--namespace", &ns_name, "--record"])
        .arg(&rec)
        .args(["--duration", &args.duration.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("start pbt launch")?;
    let (tx, rx) = channel();
    for stream in [
        Box::new(child.stdout.take().expect("stdout")) as Box<dyn std::io::Read + Send>,
        Box::new(child.stderr.take().expect("stderr")),
    ] {
        let tx = tx.clone();
        std::thread::spawn(move || {
            for l in BufReader::new(stream).lines().map_while(Result::ok) {
                let _ = tx.send((Instant::now(), l));
            }
        });
    }
    let mut t = Trial {
        ns: ns_name.clone(),
        child,
        lines: rx,
        seen: Vec::new(),
        pids: BTreeMap::new(),
    };
    let mut problems = Vec::new();
    let ready = t.wait_for("processes ready", Duration::from_secs(120));
    if let Err(e) = ready {
        let _ = t.child.kill();
        let _ = t.child.wait();
        bail!("launch never became ready: {e}");
    }
    // The monitor: every module state, with its publisher.
    let node = pbt_ipc::Node::with_options(
        &ns,
        "soak-monitor",
        pbt_ipc::NodeOptions {
            handle_signals: false,
            cleanup_dead_nodes: false,
        },
    )?;
    let subs = (1..=n)
        .map(|k| Ok(node.subscriber(&ns.module_state(k)?)?))
        .collect::<Result<Vec<_>>>()?;
    let mut samples: Vec<Vec<Sample>> = (0..n).map(|_| Vec::new()).collect();

    let faults: Vec<String> = plan.iter().map(|(_, f)| f.label()).collect();
    let start = Instant::now();
    let mut next = 0;
    let mut kills: Vec<(usize, Instant)> = Vec::new();
    let mut launcher_killed = false;
    let config = args.config.display().to_string();
    let poll = |subs: &[pbt_ipc::Subscriber<ModuleState>], samples: &mut Vec<Vec<Sample>>| {
        for (k, s) in subs.iter().enumerate() {
            while let Ok(Some(r)) = s.next() {
                samples[k].push(Sample {
                    at: Instant::now(),
                    origin: r.origin_id(),
                    state: *r.value(),
                });
            }
        }
    };
    loop {
        poll(&subs, &mut samples);
        t.pump();
        if let Ok(Some(_)) = t.child.try_wait() {
            break;
        }
        if next < plan.len() && start.elapsed().as_secs_f64() >= plan[next].0 {
            match &plan[next].1 {
                Fault::Kill(name) => {
                    if let Some(pid) = t.pid(name) {
                        kill9(pid);
                        if let Some(k) = name
                            .strip_prefix("driver-")
                            .and_then(|k| k.parse::<usize>().ok())
                        {
                            kills.push((k, Instant::now()));
                        }
                    }
                }
                Fault::KillLauncher => {
                    kill9(t.child.id());
                    launcher_killed = true;
                }
                Fault::BrokenSwap(k, plugin) => {
                    let before = samples[k - 1].len();
                    let out = pbt(
                        bin,
                        &[
                            "driver",
                            "swap",
                            "--namespace",
                            &t.ns,
                            "--module",
                            &k.to_string(),
                            "--plugin",
                            plugin,
                        ],
                    );
                    if out.status.code() != Some(1) {
                        problems.push(format!(
                            "swap to {plugin} not refused: {:?} {}",
                            out.status.code(),
                            String::from_utf8_lossy(&out.stderr).trim()
                        ));
                    }
                    let until = Instant::now() + Duration::from_millis(300);
                    while Instant::now() < until {
                        poll(&subs, &mut samples);
                        std::thread::sleep(Duration::from_millis(5));
                    }
                    if samples[k - 1].len() <= before {
                        problems.push(format!(
                            "module {k} stopped publishing after the refused swap"
                        ));
                    }
                }
                Fault::EStop => {
                    for extra in [&[][..], &["--clear"][..]] {
                        let mut a = vec![
                            "estop",
                            "--namespace",
                            &t.ns,
                            "--config",
                            &config,
                            "--timeout",
                            "5",
                        ];
                        a.extend_from_slice(extra);
                        let out = pbt(bin, &a);
                        // A module whose host is restarting cannot answer: that is not a fault.
                        let restarting = t
                            .seen
                            .iter()
                            .rev()
                            .take(5)
                            .any(|(_, l)| l.contains("ended"));
                        if !out.status.success() && !restarting {
                            problems.push(format!(
                                "pbt {}: {}",
                                a.join(" "),
                                String::from_utf8_lossy(&out.stderr).trim()
                            ));
                        }
                    }
                }
            }
            next += 1;
        }
        if start.elapsed() > Duration::from_secs_f64(args.duration + 90.0) {
            problems.push("the launch did not end".into());
            let _ = t.child.kill();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let _ = t.child.wait();
    poll(&subs, &mut samples);
    drop(subs);
    drop(node);
    t.pump();
    // No orphan (give the kernel a moment to deliver PR_SET_PDEATHSIG).
    std::thread::sleep(Duration::from_millis(500));
    for (name, pids) in &t.pids {
        for &pid in pids {
            if pbt_ipc::process_alive(pid) {
                problems.push(format!("orphan: {name} pid {pid} still alive"));
                kill9(pid);
            }
        }
    }
    if launcher_killed {
        let _ = pbt(bin, &["nodes", "--namespace", &t.ns, "--cleanup"]);
    }
    let left = pbt_ipc::namespace_files(&ns);
    if !left.is_empty() {
        problems.push(format!(
            "{} file(s) left, e.g. {}",
            left.len(),
            left[0].display()
        ));
    }
    let _ = std::fs::remove_file(&rec);
    // Jumps across driver restarts.
    let mut max_jump: f64 = 0.0;
    let mut restarts_checked = 0;
    for (k, at) in &kills {
        let s = &samples[k - 1];
        let before = s.iter().rev().find(|x| x.at <= *at);
        let after = before.and_then(|b| s.iter().find(|x| x.at > *at && x.origin != b.origin));
        if let (Some(b), Some(a)) = (before, after) {
            restarts_checked += 1;
            let jump = (a.state.theta_rad - b.state.theta_rad)
                .abs()
                .max((a.state.phi_rad - b.state.phi_rad).abs());
            max_jump = max_jump.max(jump);
            if jump > args.max_jump_rad {
                problems.push(format!(
                    "module {k} jumped {jump:.3} rad across its restart"
                ));
            }
        }
    }
    // Limits, in every state received.
    for (k, s) in samples.iter().enumerate() {
        let u = &spec.units[k];
        for x in s {
            let mode = if x.state.mode == MODE_BENDING {
                pbt_model::Mode::Bending
            } else {
                pbt_model::Mode::Prismatic
            };
            let (lo, hi) = u.theta_range(mode);
            let tol = 0.02;
            let (th, ph) = (x.state.theta_rad, x.state.phi_rad);
            if th < lo - tol || th > hi + tol || ph < u.phi_min - tol || ph > u.phi_max + tol {
                problems.push(format!(
                    "module {} outside its limits: θ {th:.3}, φ {ph:.3}",
                    k + 1
                ));
                break;
            }
        }
    }
    if !problems.is_empty() {
        let log = args.log_dir.join(format!("pbt-soak-{}-{i}.log", args.seed));
        let text: String = t
            .seen
            .iter()
            .map(|(at, l)| format!("{:>8.3} {l}\n", at.duration_since(start).as_secs_f64()))
            .collect();
        if std::fs::write(&log, text).is_ok() {
            problems.push(format!("launch output in {}", log.display()));
        }
    }
    Ok(Some(Outcome {
        faults,
        problems,
        max_jump,
        restarts_checked,
    }))
}

fn main() -> Result<()> {
    let args = Args::parse();
    let bin = std::env::current_exe()?
        .parent()
        .map(Path::to_path_buf)
        .context("where am I")?;
    if !bin.join("pbt").is_file() {
        bail!(
            "no {} : build the workspace first (cargo build --workspace)",
            bin.join("pbt").display()
        );
    }
    let mut rng = Rng(args.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let (mut clean, mut jumps, mut restarts, mut ran) = (0, 0.0f64, 0, 0u32);
    let mut kinds: BTreeMap<String, u32> = BTreeMap::new();
    let t0 = Instant::now();
    for i in 0..args.trials {
        match run_trial(&args, &bin, i, &mut rng) {
            Ok(None) => {}
            Ok(Some(o)) => {
                ran += 1;
                for f in &o.faults {
                    let kind = f
                        .split(" module")
                        .next()
                        .unwrap_or(f)
                        .split(" to ")
                        .next()
                        .unwrap_or(f)
                        .to_string();
                    *kinds.entry(kind).or_default() += 1;
                }
                jumps = jumps.max(o.max_jump);
                restarts += o.restarts_checked;
                let ok = o.problems.is_empty();
                clean += u32::from(ok);
                println!(
                    "trial {i:>3}: {} [{}]{}",
                    if ok { "clean" } else { "PROBLEM" },
                    o.faults.join(", "),
                    if ok {
                        String::new()
                    } else {
                        format!(": {}", o.problems.join("; "))
                    }
                );
            }
            Err(e) => {
                ran += 1;
                println!("trial {i:>3}: PROBLEM: {e:#}");
            }
        }
    }
    println!(
        "{clean}/{ran} trials clean in {:.0} s (seed {}); faults: {}; {restarts} driver restarts checked, largest jump {:.4} rad",
        t0.elapsed().as_secs_f64(),
        args.seed,
        kinds.iter().map(|(k, n)| format!("{k} ×{n}")).collect::<Vec<_>>().join(", "),
        jumps
    );
    if clean == ran {
        Ok(())
    } else {
        std::process::exit(1)
    }
}
