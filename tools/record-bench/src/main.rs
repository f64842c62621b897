//! `pbt-record-bench`: the traffic of an 8-module arm at 1 kHz — every module's state and
//! command, kinematics, dynamics and the world's state each millisecond, heartbeats at 10 Hz —
//! from a publisher process, recorded by `pbt-recorder` for `--duration` seconds once per
//! compression (zstd, lz4, none) in the same run. Prints per run: samples, lost (sequence gaps
//! plus queue drops), file bytes per sample, the recorder's CPU, and the ratios to the
//! uncompressed run.
//!
//!     cargo run --release -p pbt-record-bench -- --duration 10

use anyhow::{Context, Result};
use clap::Parser;
use pbt_ipc::{CycleOptions, Flow, Node};
use pbt_msgs::{
    ArmKinematics, DynamicsOutput, Heartbeat, ModuleCommand, ModuleState, Namespace, WorldState,
};
use pbt_recorder::{record, RecordOptions, TopicFilter};
use std::time::Duration;

#[derive(Parser)]
struct Args {
    /// Seconds recorded per compression.
    #[arg(long, default_value_t = 10.0)]
    duration: f64,
    /// Modules of the simulated traffic.
    #[arg(long, default_value_t = 8)]
    modules: usize,
    /// Run as the publisher of `--namespace` (started by the bench itself).
    #[arg(long, hide = true)]
    publish: Option<String>,
    /// SCHED_FIFO priority of the recorder's polling thread (0: none).
    #[arg(long, default_value_t = 30)]
    rt_priority: u8,
}

fn publish(ns: &Namespace, modules: usize) -> Result<()> {
    let node = Node::new(ns, "traffic")?;
    let states = (1..=modules)
        .map(|k| Ok(node.publisher(&ns.module_state(k)?)?))
        .collect::<Result<Vec<_>>>()?;
    let commands = (1..=modules)
        .map(|k| Ok(node.publisher(&ns.module_command(k)?)?))
        .collect::<Result<Vec<_>>>()?;
    let kin = node.publisher(&ns.kinematics())?;
    let dynamics = node.publisher(&ns.dynamics())?;
    let world = node.publisher(&ns.world_state())?;
    let beat = node.publisher(&ns.heartbeat())?;
    println!("READY");
    node.run_cycle(&CycleOptions::new(Duration::from_millis(1)), |c| {
        let t = c.index as f64 * 1e-3;
        for (k, p) in states.iter().enumerate() {
            p.publish(&ModuleState {
                module: k as u16 + 1,
                phi_rad: (t + k as f64).sin(),
                theta_rad: 1.0 + 0.5 * (0.7 * t).cos(),
                ..Default::default()
            })?;
        }
        for p in &commands {
            p.publish(&ModuleCommand {
                phi_rate_rad_s: t.cos(),
                ..Default::default()
            })?;
        }
        let mut k = ArmKinematics {
            n_units: modules.min(pbt_msgs::MAX_UNITS) as u8,
            n_joints: (2 * modules).min(pbt_msgs::MAX_JOINTS) as u8,
            ..Default::default()
        };
        k.q[0] = t.sin();
        kin.publish(&k)?;
        let mut d = DynamicsOutput::default();
        d.joint_torque_nm[0] = t.cos();
        dynamics.publish(&d)?;
        world.publish(&WorldState::default())?;
        if c.index % 100 == 0 {
            beat.publish(&Heartbeat::default())?;
        }
        Ok::<_, pbt_ipc::SendError>(Flow::Continue)
    })?;
    Ok(())
}

fn cpu_seconds() -> f64 {
    // utime + stime of this process (every thread), in clock ticks of 10 ms.
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn main() -> Result<()> {
    let args = Args::parse();
    if let Some(ns) = &args.publish {
        return publish(&Namespace::new(ns)?, args.modules);
    }
    let ns = Namespace::new(&format!("record-bench-{}", std::process::id()))?;
    let exe = std::env::current_exe()?;
    let mut child = std::process::Command::new(exe)
        .args([
            "--publish",
            ns.arm(),
            "--modules",
            &args.modules.to_string(),
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .context("starting the publisher")?;
    {
        use std::io::BufRead;
        let out = child.stdout.take().context("publisher stdout")?;
        let mut line = String::new();
        std::io::BufReader::new(out).read_line(&mut line)?;
        anyhow::ensure!(line.trim() == "READY", "publisher said {line:?}");
    }
    println!(
        "{} modules at 1 kHz: {} samples/s ({} topics), {:.0} s per run",
        args.modules,
        (2 * args.modules + 3) * 1000 + 10,
        2 * args.modules + 4,
        args.duration
    );
    let dir = std::env::temp_dir();
    let mut rows = Vec::new();
    for (name, c) in [
        ("none", pbt_mcap::Compression::None),
        ("lz4", pbt_mcap::Compression::Lz4),
        ("zstd", pbt_mcap::Compression::Zstd),
    ] {
        let path = dir.join(format!("{}-{name}.mcap", ns.arm()));
        let mut opts = RecordOptions::new(&path);
        opts.filter = TopicFilter::default();
        opts.duration = Some(Duration::from_secs_f64(args.duration));
        opts.compression = c;
        opts.rt_priority = args.rt_priority;
        // As measured for the README: every millisecond.
        opts.poll = Duration::from_millis(1);
        opts.node_name = format!("bench-{name}");
        let cpu0 = cpu_seconds();
        let r = record(&ns, &opts, &mut |_| {})?;
        let cpu = cpu_seconds() - cpu0;
        std::fs::remove_file(&path).ok();
        rows.push((name, r, cpu));
    }
    pbt_ipc::say!("");
    println!(
        "{:<6} {:>9} {:>6} {:>11} {:>9} {:>10} {:>8} {:>9}",
        "codec", "samples", "lost", "file MB", "B/sample", "CPU %core", "size ×", "CPU ×"
    );
    let (base_size, base_cpu) = (
        rows[0].1.file.file_bytes as f64,
        rows[0].2 / rows[0].1.seconds,
    );
    for (name, r, cpu) in &rows {
        let cpu_share = cpu / r.seconds;
        println!(
            "{:<6} {:>9} {:>6} {:>11.2} {:>9.1} {:>9.1}% {:>8.3} {:>9.2}",
            name,
            r.file.messages,
            r.lost(),
            r.file.file_bytes as f64 / 1e6,
            r.bytes_per_sample(),
            100.0 * cpu_share,
            r.file.file_bytes as f64 / base_size,
            cpu_share / base_cpu.max(1e-9)
        );
    }
    println!(
        "payload before compression: {:.1} B/sample; polls late: {}",
        rows[0].1.file.payload_bytes as f64 / rows[0].1.file.messages.max(1) as f64,
        rows.iter()
            .map(|r| r.1.missed_cycles.to_string())
            .collect::<Vec<_>>()
            .join(" / ")
    );
    for (name, r, _) in &rows {
        let lossy: Vec<String> = r
            .topics
            .iter()
            .filter(|t| t.missed + t.dropped > 0)
            .map(|t| format!("{} {}+{}", t.topic, t.missed, t.dropped))
            .collect();
        println!(
            "{name}: longest poll {:.2} ms; lost (gaps+drops) on {}",
            r.longest_poll_ns as f64 * 1e-6,
            if lossy.is_empty() {
                "none".to_string()
            } else {
                lossy.join(", ")
            }
        );
    }
    let _ = child.kill();
    let _ = child.wait();
    Ok(())
}
