//! Start lateness of a 1 kHz `Node::run_cycle` loop: the old relative sleep (remainder through
//! iceoryx2's `node.wait`, the thread's default timer slack) against the absolute one
//! (`clock_nanosleep(TIMER_ABSTIME)`, timer slack 1 ns), and the two mixed settings to tell the
//! effects apart, in one run. Modes alternate in rounds, so a change of load hits all of them.
//!
//! `cargo bench -p pbt-ipc --bench cycle_sleep -- [--duration-s 10] [--rounds 2] [--rt-priority 50]`

use std::time::Duration;

use pbt_ipc::{realtime, CycleOptions, CycleStats, Flow, Node, SleepMode};
use pbt_msgs::Namespace;

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[derive(Clone, Copy)]
struct Mode {
    name: &'static str,
    sleep: SleepMode,
    min_slack: bool,
}

const MODES: [Mode; 4] = [
    Mode {
        name: "old: relative, default slack",
        sleep: SleepMode::Relative,
        min_slack: false,
    },
    Mode {
        name: "new: absolute, slack 1 ns",
        sleep: SleepMode::Absolute,
        min_slack: true,
    },
    Mode {
        name: "relative, slack 1 ns",
        sleep: SleepMode::Relative,
        min_slack: true,
    },
    Mode {
        name: "absolute, default slack",
        sleep: SleepMode::Absolute,
        min_slack: false,
    },
];

#[derive(Default)]
struct Totals {
    lateness_ns: Vec<u64>,
    cycles: u64,
    missed_late_wakeup: u64,
    missed_overrun: u64,
    slack_ns: u64,
    rt: String,
}

/// One run of `cycles` cycles on a fresh thread (so it starts with the default timer slack).
fn run(
    ns: &Namespace,
    mode: Mode,
    cycles: u64,
    rt_priority: Option<i32>,
) -> (Vec<u64>, CycleStats, u64, String) {
    let ns = ns.clone();
    std::thread::spawn(move || {
        let rt = match rt_priority {
            Some(p) => match realtime::try_fifo(p) {
                Ok(()) => format!("SCHED_FIFO {p}"),
                Err(e) => format!("SCHED_FIFO {p} refused ({e})"),
            },
            None => "SCHED_OTHER".to_string(),
        };
        let node = Node::new(&ns, "bench-loop").expect("node");
        let mut o = CycleOptions::new(Duration::from_millis(1));
        o.max_cycles = Some(cycles);
        o.sleep = mode.sleep;
        o.min_timer_slack = mode.min_slack;
        let mut late = Vec::with_capacity(cycles as usize);
        let mut slack = 0;
        let summary = node
            .run_cycle(&o, |cy| {
                late.push(cy.lateness_ns);
                if cy.index == 0 {
                    slack = realtime::timer_slack_ns().unwrap_or(0);
                }
                Ok::<_, std::convert::Infallible>(Flow::Continue)
            })
            .expect("loop");
        (late, summary.stats, slack, rt)
    })
    .join()
    .expect("loop thread")
}

fn pct(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64 / 1e3
}

fn main() {
    let duration = arg("--duration-s", 10.0);
    let rounds = arg("--rounds", 2.0).max(1.0) as u64;
    let rt_priority = Some(arg("--rt-priority", 0.0) as i32).filter(|&p| p > 0);
    let per_run = ((duration * 1000.0) as u64 / rounds).max(1);
    let ns = Namespace::new(&format!("bench-sleep-{}", std::process::id())).expect("namespace");
    let mut totals: Vec<Totals> = MODES.iter().map(|_| Totals::default()).collect();
    for _ in 0..rounds {
        for (m, t) in MODES.iter().zip(totals.iter_mut()) {
            let (late, s, slack, rt) = run(&ns, *m, per_run, rt_priority);
            t.lateness_ns.extend(late);
            t.cycles += s.cycles;
            t.missed_late_wakeup += s.missed_late_wakeup;
            t.missed_overrun += s.missed_overrun;
            t.slack_ns = slack;
            t.rt = rt;
        }
    }
    println!(
        "1 kHz run_cycle, empty work, {duration} s per mode in {rounds} rounds, {}",
        totals[0].rt
    );
    println!();
    println!("| mode | timer slack | cycles | missed (late wake-up / overrun) | start lateness p50 / p99 / p99.9 / max [µs] |");
    println!("|---|---|---|---|---|");
    let mut p = Vec::new();
    for (m, t) in MODES.iter().zip(totals.iter_mut()) {
        t.lateness_ns.sort_unstable();
        let l = &t.lateness_ns;
        let slots = t.cycles + t.missed_late_wakeup + t.missed_overrun;
        println!(
            "| {} | {} ns | {} | {} / {} ({:.3} %) | {:.1} / {:.1} / {:.1} / {:.1} |",
            m.name,
            t.slack_ns,
            t.cycles,
            t.missed_late_wakeup,
            t.missed_overrun,
            100.0 * (t.missed_late_wakeup + t.missed_overrun) as f64 / slots.max(1) as f64,
            pct(l, 0.5),
            pct(l, 0.99),
            pct(l, 0.999),
            l.last().copied().unwrap_or(0) as f64 / 1e3,
        );
        p.push((pct(l, 0.5), pct(l, 0.99)));
    }
    println!();
    println!(
        "old / new: p50 {:.2}×, p99 {:.2}×",
        p[0].0 / p[1].0.max(1e-3),
        p[0].1 / p[1].1.max(1e-3)
    );
}
