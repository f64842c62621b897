//! A bridge stopped for longer than an ordinary subscriber's buffer lasts (32 module states)
//! catches up when it resumes: its relay holds 256 (`pbt_msgs::qos::STATE_STREAM`) and loses
//! none of the arm's 1 kHz module states; it feeds the tunnel in slices, and the far host's
//! recording is in order (what the tunnel's stages lost on the way is printed).

use pbt_ipc::Node;
use pbt_mcap::Recording;
use pbt_msgs::{ModuleState, Namespace};
use pbt_test_support::StopOnDrop as Kid;
use pbt_test_support::{bin_dir, free_port, namespace, shm_files};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[test]
fn a_stopped_bridge_catches_up_without_losing_a_module_state() {
    let ns_name = namespace("stall");
    let ns = Namespace::new(&ns_name).unwrap();
    let dir = std::env::temp_dir().join(&ns_name);
    std::fs::create_dir_all(&dir).unwrap();
    // Module 1's state at 1 kHz on the arm's host, from a thread of this test.
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = {
        let (stop, ns) = (stop.clone(), ns.clone());
        std::thread::spawn(move || {
            let node = Node::new(&ns, "test-arm").unwrap();
            let state = node.publisher(&ns.module_state(1).unwrap()).unwrap();
            let start = Instant::now();
            let mut k = 0u32;
            while !stop.load(Ordering::Relaxed) {
                k += 1;
                let s = ModuleState {
                    module: 1,
                    theta_rad: f64::from(k) * 1e-3,
                    ..ModuleState::default()
                };
                state.publish(&s).unwrap();
                let due = start + Duration::from_millis(u64::from(k));
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
            }
        })
    };
    // An arm of one unit: with its config the far bridge opens the state topics at once
    // instead of looking for them every so often (a look stalls a debug bridge's relays).
    let cfg = dir.join("one_unit.toml");
    std::fs::write(
        &cfg,
        "name = \"one_unit\"\nunits = [{ size = \"large\" }]\nmodes = \"P\"\nq0 = [0.0, 3.14]\n",
    )
    .unwrap();
    let (a, f) = (free_port(), free_port());
    let bridge = |remote: bool| {
        let (listen, connect) = if remote { (f, a) } else { (a, f) };
        let log = dir.join(if remote { "far.log" } else { "arm.log" });
        let mut c = Command::new(bin_dir().join("pbt-bridge"));
        c.args(["--namespace", &ns_name])
            .args(["--listen", &format!("tcp/127.0.0.1:{listen}")])
            .args(["--connect", &format!("tcp/127.0.0.1:{connect}")])
            .arg("-v")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log).unwrap());
        if remote {
            c.arg("--remote")
                .arg("--config")
                .arg(&cfg)
                .env("PBT_IPC_HOST", "far");
        }
        Kid(c.spawn().expect("pbt-bridge"))
    };
    let arm = bridge(false);
    let far = bridge(true);
    let far_pbt = |args: &[&str]| {
        let mut c = Command::new(bin_dir().join("pbt"));
        c.args(args).env("PBT_IPC_HOST", "far");
        c
    };
    let logs = || {
        ["arm.log", "far.log"]
            .iter()
            .map(|f| {
                format!(
                    "--- {f}\n{}",
                    std::fs::read_to_string(dir.join(f)).unwrap_or_default()
                )
            })
            .collect::<String>()
    };
    // The link is up once a state arrived on the far host (the far topic exists once the far
    // bridge opened its relay: until then `pbt echo` says there is no such topic).
    let end = Instant::now() + Duration::from_secs(30);
    loop {
        let first = far_pbt(&["echo", "module/1/state", "--namespace", &ns_name, "--json"])
            .args(["--count", "1", "--timeout", "10"])
            .output()
            .unwrap();
        if first.status.success() {
            break;
        }
        eprintln!("echo: {}", String::from_utf8_lossy(&first.stderr).trim());
        assert!(
            Instant::now() < end,
            "no state crossed: {}\n{}",
            String::from_utf8_lossy(&first.stderr),
            logs()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    // The far host records 4 s; meanwhile the arm's bridge is stopped three times for 150 ms:
    // 150 states arrive each time while it sleeps, more than the 32 an ordinary subscriber
    // keeps.
    let file = dir.join("far.mcap");
    let recorder = far_pbt(&["record", "--namespace", &ns_name])
        .args(["--topics", "module/1/state", "--duration", "4", "-o"])
        .arg(&file)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(700));
    for _ in 0..3 {
        pbt_test_support::suspend(arm.0.id());
        std::thread::sleep(Duration::from_millis(150));
        pbt_test_support::resume(arm.0.id());
        std::thread::sleep(Duration::from_millis(700));
    }
    let said = recorder.wait_with_output().unwrap();
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&said.stdout),
        String::from_utf8_lossy(&said.stderr)
    );
    stop.store(true, Ordering::Relaxed);
    publisher.join().unwrap();
    drop((arm, far));
    let seqs: Vec<u32> = Recording::open(&file)
        .unwrap_or_else(|e| panic!("{e}: {said}"))
        .samples()
        .map(|s| s.unwrap())
        .filter(|s| s.topic == "module/1/state")
        .map(|s| s.sequence)
        .collect();
    assert!(seqs.len() >= 3000, "{} states recorded: {said}", seqs.len());
    // The arm's relay lost nothing: its report (at SIGTERM) counts the gaps it saw in the
    // arm's stream, ~118 per stop with an ordinary subscriber's 32.
    let arm_log = std::fs::read_to_string(dir.join("arm.log")).unwrap();
    let missed: u64 = arm_log
        .lines()
        .find(|l| l.contains("out module/1/state") && l.contains("relayed"))
        .and_then(|l| l.split_whitespace().rev().nth(1))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no report of the module state relay: {}", logs()));
    assert_eq!(missed, 0, "{}", logs());
    // On the far host, in order; gaps there are the tunnel's stages (64 frames each), counted
    // and printed.
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "out of order: {said}");
    let lost: u32 = seqs.windows(2).map(|w| w[1] - w[0] - 1).sum();
    eprintln!(
        "far host: {} states in 4 s across three 150 ms stops of the arm's bridge, {lost} lost",
        seqs.len()
    );
    let _ = Command::new(bin_dir().join("pbt"))
        .args(["nodes", "--namespace", &ns_name, "--cleanup"])
        .env("PBT_IPC_HOST", "far")
        .output();
    assert!(shm_files(&ns_name).is_empty(), "{:?}", shm_files(&ns_name));
    std::fs::remove_dir_all(&dir).unwrap();
}
