//! Loop-period jitter and missed cycles of the driver host at 1 kHz, with and without a hot swap
//! every second; swap times; resources over many swaps.
//!
//! `cargo bench -p pbt-driver-host --bench driver_loop -- [--duration-s 60] [--swaps 1000]`
//! (build the plugins first: `cargo build --workspace --release`).

use std::time::Duration;

use pbt_driver_host::{run, HostOptions, RunReport};
use pbt_model::ArmSpec;
use pbt_msgs::Namespace;

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn rt_priority() -> Option<i32> {
    let p = arg("--rt-priority", 0.0) as i32;
    (p > 0).then_some(p)
}

fn pct(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64 / 1e3
}

fn phase(
    name: &str,
    duration_s: f64,
    swap_every: Option<Duration>,
    libs: &[std::path::PathBuf],
) -> RunReport {
    let ns = Namespace::new(&format!("bench-{}-{name}", std::process::id())).expect("namespace");
    let mut o = HostOptions::new(ns, ArmSpec::demo_two_units(), 1);
    o.plugin = Some(libs[0].display().to_string());
    o.max_cycles = Some((duration_s * 1000.0) as u64);
    o.record_lateness = true;
    o.swap_every = swap_every;
    o.swap_plugins = libs[1..].iter().chain(libs[..1].iter()).cloned().collect();
    o.verbose = false;
    o.rt_priority = rt_priority();
    run(o).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn print(name: &str, r: &RunReport) {
    let s = &r.summary.stats;
    let mut late = r.lateness_ns.clone();
    late.sort_unstable();
    let slots = s.cycles + s.missed_cycles;
    println!(
        "| {name} | {} | {} ({:.4} %) | {} | {:.1} / {:.1} / {:.1} / {:.1} | {} |",
        s.cycles,
        s.missed_cycles,
        100.0 * s.missed_cycles as f64 / slots.max(1) as f64,
        s.overruns,
        pct(&late, 0.5),
        pct(&late, 0.99),
        pct(&late, 0.999),
        s.jitter_max_ns as f64 / 1e3,
        r.swaps,
    );
}

fn swaps_line(r: &RunReport) {
    let mut sw = r.switch_ns.clone();
    sw.sort_unstable();
    let mut pr = r.prepare_ns.clone();
    pr.sort_unstable();
    println!(
        "swap: {} done, {} refused; in-loop switch p50 {:.1} µs, max {:.1} µs; off-loop prepare p50 {:.2} ms, max {:.2} ms",
        r.swaps,
        r.refused,
        pct(&sw, 0.5),
        sw.last().copied().unwrap_or(0) as f64 / 1e3,
        pct(&pr, 0.5) / 1e3,
        pr.last().copied().unwrap_or(0) as f64 / 1e6,
    );
}

fn main() {
    let duration = arg("--duration-s", 20.0);
    let n_swaps = arg("--swaps", 1000.0) as u64;
    let sim = pbt_plugin_loader::built_plugin("sim").unwrap_or_else(|e| panic!("{e}"));
    // A second build of the sim (another file), so each swap maps a library again; beside the
    // first, in a directory plugins may be loaded from.
    let copy = sim.with_file_name(format!("libpbt_plugin_sim_b.{}.so", std::process::id()));
    std::fs::copy(&sim, &copy).expect("copy the sim plugin");
    let libs = vec![sim, copy.clone()];
    println!(
        "driver host, module 1 of the two-module arm on the sim plugin ({}), 1 kHz, {duration} s per run, SCHED_FIFO {:?}",
        libs[0].display(),
        rt_priority()
    );
    println!();
    println!("| run | cycles | missed | overruns | start lateness p50 / p99 / p99.9 / max [µs] | swaps |");
    println!("|---|---|---|---|---|---|");
    let quiet = phase("steady", duration, None, &libs[..1]);
    print("no swap", &quiet);
    let swapping = phase("swap1s", duration, Some(Duration::from_secs(1)), &libs);
    print("swap every 1 s", &swapping);
    println!();
    swaps_line(&swapping);
    // Many swaps: every 20 ms.
    let many = phase(
        "many",
        n_swaps as f64 * 0.02 + 1.0,
        Some(Duration::from_millis(20)),
        &libs,
    );
    swaps_line(&many);
    println!(
        "{} swaps: start {} -> end {}",
        many.swaps, many.start, many.end
    );
    let _ = std::fs::remove_file(copy);
}
