//! `pbt-bridge-bench`: what crossing machines costs a module state. One run, two paths of the
//! same 1 kHz stream of `ModuleState` bytes between two "hosts" on this machine:
//!
//! - **bridge**: published on the arm's shared memory, relayed by the arm-side `pbt-bridge`,
//!   through iceoryx2's Zenoh tunnel (TCP on the loopback), relayed by the remote `pbt-bridge`
//!   into the far host's shared memory, read there;
//! - **zenoh**: the same bytes put on a plain Zenoh publisher and taken by a Zenoh subscriber
//!   (TCP on the loopback) — the baseline.
//!
//! One-way latency is the receiver's `CLOCK_MONOTONIC` minus the stamp in the sample's header
//! (one clock: one machine). Then a flat-out phase gives the throughput of each path.
//!
//! ```text
//! cargo run --release -p pbt-bridge-bench -- --seconds 10
//! ```

use anyhow::{anyhow, Context, Result};
use clap::Parser;
use pbt_msgs::{plain_bytes, Header, ModuleState, Namespace};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait as _;

#[derive(Parser)]
struct Args {
    /// Seconds of the 1 kHz stream.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Rate of the stream [Hz].
    #[arg(long, default_value_t = 1000)]
    rate_hz: u32,
    /// Seconds of the flat-out phase.
    #[arg(long, default_value_t = 2.0)]
    burst_seconds: f64,
    /// The bridges' poll period [µs].
    #[arg(long, default_value_t = 1000)]
    poll_us: u64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Internal: run as the far host's receiver of this namespace.
    #[arg(long, hide = true)]
    receive: Option<String>,
    /// Internal: the plain-Zenoh endpoint the receiver connects to.
    #[arg(long, hide = true)]
    zenoh_connect: Option<String>,
}

const KEY: &str = "pbt-bench/module-state";

fn zenoh_session(listen: Option<&str>, connect: Option<&str>) -> Result<zenoh::Session> {
    let listen: Vec<String> = listen.into_iter().map(str::to_string).collect();
    let connect: Vec<String> = connect.into_iter().map(str::to_string).collect();
    let config = pbt_bridge::zenoh_config(None, &listen, &connect)?;
    zenoh::open(config)
        .wait()
        .map_err(|e| anyhow!("zenoh: {e}"))
}

fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// Latencies in µs per phase tag (`s`: stream, `b`: burst), per path.
#[derive(Default)]
struct Seen {
    stream: Vec<f64>,
    burst: u64,
}

fn record(seen: &Mutex<Seen>, bytes: &[u8]) {
    let now = pbt_msgs::monotonic_ns();
    let Some(h) = Header::from_bytes(bytes) else {
        return;
    };
    let mut s = seen
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    // The burst's samples carry module id 99 in their first word after the header: counted.
    if bytes.get(std::mem::size_of::<Header>()) == Some(&99) {
        s.burst += 1;
    } else {
        s.stream.push(now.saturating_sub(h.stamp_ns) as f64 * 1e-3);
    }
}

/// The far host: reads both paths until SIGTERM, then prints what it saw as JSON.
fn receive(ns: &str, zenoh_connect: &str) -> Result<()> {
    let ns = Namespace::new(ns)?;
    let node = pbt_ipc::Node::new(&ns, "bench-receiver")?;
    let sub = node.subscriber(&ns.module_state(1)?)?;
    let bridge = Arc::new(Mutex::new(Seen::default()));
    let plain = Arc::new(Mutex::new(Seen::default()));
    let session = zenoh_session(None, Some(zenoh_connect))?;
    let p = plain.clone();
    let _z = session
        .declare_subscriber(KEY)
        .callback(move |sample| record(&p, &sample.payload().to_bytes()))
        .wait()
        .map_err(|e| anyhow!("zenoh subscriber: {e}"))?;
    eprintln!("bench receiver: ready");
    while !node.shutdown_requested() {
        while let Some(r) = sub.next()? {
            if let Some(b) = plain_bytes(r.value()) {
                record(&bridge, b);
            }
        }
        std::thread::sleep(Duration::from_micros(20));
    }
    let out = |s: &Mutex<Seen>| {
        let s = s.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        serde_json::json!({ "stream_us": s.stream, "burst": s.burst })
    };
    println!(
        "{}",
        serde_json::json!({ "bridge": out(&bridge), "zenoh": out(&plain) })
    );
    Ok(())
}

/// A child killed when the bench ends early.
struct Kid(Option<Child>);

impl Kid {
    /// SIGTERM, then what it printed.
    #[allow(unsafe_code)]
    fn finish(mut self) -> Result<std::process::Output> {
        let c = self.0.take().context("finished twice")?;
        // SAFETY: kill(2) on a child of this process that has not been waited for.
        unsafe {
            libc::kill(c.id() as libc::pid_t, libc::SIGTERM);
        }
        Ok(c.wait_with_output()?)
    }
}

impl Drop for Kid {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() -> Result<()> {
    let args = Args::parse();
    if let Some(ns) = &args.receive {
        return receive(
            ns,
            args.zenoh_connect.as_deref().context("--zenoh-connect")?,
        );
    }
    let exe = std::env::current_exe()?;
    let bin = exe.parent().context("the programs' folder")?;
    let ns = Namespace::new(&format!("bench-bridge-{}", std::process::id()))?;
    let (p_arm, p_far, p_zenoh) = (free_port()?, free_port()?, free_port()?);
    // A one-module arm config: both bridges open its topics at once (as `pbt launch` and a
    // remote with `--config` do) instead of looking for them.
    let config = std::env::temp_dir().join(format!("{}.toml", ns.arm()));
    std::fs::write(
        &config,
        "name = \"bench\"\nunits = [{ size = \"large\" }]\n",
    )?;
    let bridge = |remote: bool| -> Result<Kid> {
        let (listen, connect) = if remote {
            (p_far, p_arm)
        } else {
            (p_arm, p_far)
        };
        let mut c = Command::new(bin.join("pbt-bridge"));
        c.args([
            "--namespace",
            ns.arm(),
            "--poll-us",
            &args.poll_us.to_string(),
        ])
        .arg("--config")
        .arg(&config)
        .args(["--listen", &format!("tcp/127.0.0.1:{listen}")])
        .args(["--connect", &format!("tcp/127.0.0.1:{connect}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
        if remote {
            c.arg("--remote").env("PBT_IPC_HOST", "far");
        }
        Ok(Kid(Some(
            c.spawn()
                .context("pbt-bridge (build the workspace first)")?,
        )))
    };
    let node = pbt_ipc::Node::new(&ns, "bench-sender")?;
    let publisher = node.publisher(&ns.module_state(1)?)?;
    let session = zenoh_session(Some(&format!("tcp/127.0.0.1:{p_zenoh}")), None)?;
    let zpub = session
        .declare_publisher(KEY)
        .wait()
        .map_err(|e| anyhow!("zenoh publisher: {e}"))?;
    let arm = bridge(false)?;
    let far = bridge(true)?;
    let receiver = Command::new(&exe)
        .args(["--receive", ns.arm()])
        .args(["--zenoh-connect", &format!("tcp/127.0.0.1:{p_zenoh}")])
        .env("PBT_IPC_HOST", "far")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()?;
    let receiver = Kid(Some(receiver));
    // Until the first state arrives through the tunnel (discovery on both sides).
    let mut state = ModuleState {
        module: 1,
        ..ModuleState::default()
    };
    let send = |state: &ModuleState, publisher: &pbt_ipc::Publisher<ModuleState>| -> Result<()> {
        let now = pbt_msgs::monotonic_ns();
        let report = publisher.publish_stamped(state, now)?;
        let mut stamped = *state;
        stamped.header.sequence = report.sequence;
        stamped.header.stamp_ns = now;
        let bytes = plain_bytes(&stamped).context("ModuleState bytes")?;
        zpub.put(bytes.to_vec())
            .wait()
            .map_err(|e| anyhow!("zenoh put: {e}"))?;
        Ok(())
    };
    std::thread::sleep(Duration::from_secs(3));
    let period = Duration::from_secs_f64(1.0 / f64::from(args.rate_hz.max(1)));
    let start = Instant::now();
    let mut sent = 0u64;
    let mut next = start;
    while start.elapsed().as_secs_f64() < args.seconds {
        send(&state, &publisher)?;
        sent += 1;
        next += period;
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    std::thread::sleep(Duration::from_millis(500));
    state.module = 99;
    let burst_start = Instant::now();
    let mut burst_sent = 0u64;
    while burst_start.elapsed().as_secs_f64() < args.burst_seconds {
        send(&state, &publisher)?;
        burst_sent += 1;
    }
    let burst_s = burst_start.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(1000));
    let out = receiver.finish()?;
    // Stopped in order (SIGTERM, then waited for), so that each bridge removes its shared
    // memory: a SIGKILL left 59 files of the far host's bridge behind per run.
    far.finish()?;
    arm.finish()?;
    let _ = std::fs::remove_file(&config);
    let seen: serde_json::Value = serde_json::from_slice(&out.stdout)
        .with_context(|| format!("receiver said {:?}", String::from_utf8_lossy(&out.stdout)))?;
    let mut rows = Vec::new();
    for path in ["zenoh", "bridge"] {
        let mut l: Vec<f64> = seen[path]["stream_us"]
            .as_array()
            .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect())
            .unwrap_or_default();
        l.sort_by(f64::total_cmp);
        let burst = seen[path]["burst"].as_u64().unwrap_or(0);
        rows.push(serde_json::json!({
            "path": path,
            "sent": sent,
            "received": l.len(),
            "p50_us": percentile(&l, 0.5),
            "p90_us": percentile(&l, 0.9),
            "p99_us": percentile(&l, 0.99),
            "max_us": l.last().copied().unwrap_or(f64::NAN),
            "burst_sent_per_s": burst_sent as f64 / burst_s,
            "burst_received_per_s": burst as f64 / burst_s,
        }));
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "poll_us": args.poll_us, "rate_hz": args.rate_hz, "paths": rows })
        );
        return Ok(());
    }
    println!(
        "{} Hz of ModuleState ({} B) for {:.0} s, bridges polling every {} µs; one-way latency [µs]:",
        args.rate_hz,
        std::mem::size_of::<ModuleState>(),
        args.seconds,
        args.poll_us
    );
    println!(
        "  {:<7} {:>7} {:>9} {:>8} {:>8} {:>8} {:>8} {:>14} {:>14}",
        "path", "sent", "received", "p50", "p90", "p99", "max", "flat-out sent/s", "received/s"
    );
    let base = rows[0]["p50_us"].as_f64().unwrap_or(f64::NAN);
    for r in &rows {
        println!(
            "  {:<7} {:>7} {:>9} {:>8.0} {:>8.0} {:>8.0} {:>8.0} {:>14.0} {:>14.0}",
            r["path"].as_str().unwrap_or(""),
            r["sent"],
            r["received"],
            r["p50_us"].as_f64().unwrap_or(f64::NAN),
            r["p90_us"].as_f64().unwrap_or(f64::NAN),
            r["p99_us"].as_f64().unwrap_or(f64::NAN),
            r["max_us"].as_f64().unwrap_or(f64::NAN),
            r["burst_sent_per_s"].as_f64().unwrap_or(f64::NAN),
            r["burst_received_per_s"].as_f64().unwrap_or(f64::NAN),
        );
    }
    let bridge_p50 = rows[1]["p50_us"].as_f64().unwrap_or(f64::NAN);
    println!("  bridge / zenoh p50: ×{:.2}", bridge_p50 / base);
    Ok(())
}
