//! Commands cross a bridge only when both sides allow them: a far host's module commands (a
//! replayed recording, on `PBT_IPC_HOST=far`) reach the arm's command topic with their own
//! sequence numbers through `--allow 'module/*/command'`, and not without it.

use pbt_ipc::Node;
use pbt_mcap::McapWriter;
use pbt_msgs::{ModuleCommand, ModuleState, Namespace};
use pbt_test_support::StopOnDrop as Kid;
use pbt_test_support::{bin_dir, free_port, namespace, shm_files};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The two bridges of `ns` (the far one on host `far`), both with `allow`, logging verbosely
/// into `logs` (`arm.log`, `far.log`).
fn bridges(ns: &str, allow: &[&str], logs: &std::path::Path) -> (Kid, Kid) {
    let (a, f) = (free_port(), free_port());
    let spawn = |remote: bool| {
        let (listen, connect) = if remote { (f, a) } else { (a, f) };
        let mut c = Command::new(bin_dir().join("pbt-bridge"));
        c.args(["--namespace", ns])
            .args(["--listen", &format!("tcp/127.0.0.1:{listen}")])
            .args(["--connect", &format!("tcp/127.0.0.1:{connect}")])
            .arg("-v")
            .stdout(Stdio::null())
            .stderr(
                std::fs::File::create(logs.join(if remote { "far.log" } else { "arm.log" }))
                    .unwrap(),
            );
        for g in allow {
            c.args(["--allow", g]);
        }
        if remote {
            c.arg("--remote").env("PBT_IPC_HOST", "far");
        }
        Kid(c.spawn().expect("pbt-bridge"))
    };
    (spawn(false), spawn(true))
}

/// Replays `file` on the far host in a loop.
fn far_replay(ns: &str, file: &std::path::Path) -> Kid {
    Kid(Command::new(bin_dir().join("pbt"))
        .arg("replay")
        .arg(file)
        .args(["--namespace", ns, "--loop"])
        .env("PBT_IPC_HOST", "far")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("pbt replay"))
}

/// Both bridges' logs, for a failure's message.
fn logs(dir: &std::path::Path) -> String {
    ["arm.log", "far.log"]
        .iter()
        .map(|f| {
            format!(
                "--- {f}\n{}",
                std::fs::read_to_string(dir.join(f)).unwrap_or_default()
            )
        })
        .collect()
}

/// The sequence numbers of the commands that arrived within `wait`.
fn commands_within(sub: &pbt_ipc::Subscriber<ModuleCommand>, wait: Duration) -> Vec<u64> {
    let end = Instant::now() + wait;
    let mut seen = Vec::new();
    while Instant::now() < end {
        while let Some(r) = sub.next().unwrap() {
            seen.push(r.value().header.sequence);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    seen
}

#[test]
fn far_commands_reach_the_arm_only_when_allowed() {
    let ns_name = namespace("bridge-allow");
    let ns = Namespace::new(&ns_name).unwrap();
    let dir = std::env::temp_dir().join(&ns_name);
    std::fs::create_dir_all(&dir).unwrap();
    // 200 commands for module 1, sequence numbers 1001…1200, 1 ms apart.
    let file = dir.join("commands.mcap");
    let mut w = McapWriter::create(&file, ns.arm()).unwrap();
    let ch = w.channel::<ModuleCommand>("module/1/command").unwrap();
    for i in 0..200u64 {
        let mut c = ModuleCommand {
            module: 1,
            theta_rad: 0.001 * i as f64,
            ..ModuleCommand::default()
        };
        c.header.sequence = 1001 + i;
        c.header.stamp_ns = 1_000_000 * (i + 1);
        w.write(ch, &c, 1_000_000 * (i + 1)).unwrap();
    }
    w.finish().unwrap();
    // The arm: a module's state (so the bridge has something to export) and a reader of its
    // commands (so the command topic exists with its type).
    let node = Node::new(&ns, "test-arm").unwrap();
    let state = node.publisher(&ns.module_state(1).unwrap()).unwrap();
    let commands = node.subscriber(&ns.module_command(1).unwrap()).unwrap();
    state.publish(&ModuleState::default()).unwrap();
    {
        // Without --allow: the far host's commands stay there.
        let _b = bridges(&ns_name, &[], &dir);
        let _r = far_replay(&ns_name, &file);
        let seen = commands_within(&commands, Duration::from_secs(6));
        assert!(
            seen.is_empty(),
            "{} commands crossed: {:?}\n{}",
            seen.len(),
            &seen[..seen.len().min(5)],
            logs(&dir)
        );
    }
    {
        let (arm, _far) = bridges(&ns_name, &["module/*/command"], &dir);
        let _r = far_replay(&ns_name, &file);
        // Zenoh's session and the far side's look for the replay's new service take a few
        // seconds on a loaded machine: wait for the first command, then for 100. (How fast they
        // cross is the bridge bench's to measure.)
        let end = Instant::now() + Duration::from_secs(30);
        let mut seen = Vec::new();
        while seen.is_empty() && Instant::now() < end {
            seen = commands_within(&commands, Duration::from_millis(100));
        }
        let first = Instant::now();
        while seen.len() < 100 && Instant::now() < end + Duration::from_secs(30) {
            seen.extend(commands_within(&commands, Duration::from_millis(100)));
        }
        eprintln!(
            "{} commands crossed in {:.1} s from the first one on",
            seen.len(),
            first.elapsed().as_secs_f64()
        );
        assert!(
            seen.len() >= 100,
            "{} commands crossed\n{}",
            seen.len(),
            logs(&dir)
        );
        assert!(
            seen.iter().all(|s| (1001..=1200).contains(s)),
            "sequence numbers not the far host's: {:?}",
            &seen[..seen.len().min(5)]
        );
        // The arm's bridge stopped three times for 150 ms while the far host keeps sending:
        // each time it resumes, a carrier inbox full of commands (64) arrives at once, more
        // than a reader of the command topic holds (32). The commands must keep crossing after
        // it (they once did not: the tunnel waited for room only its own stopped loop makes).
        for _ in 0..3 {
            pbt_test_support::suspend(arm.0.id());
            std::thread::sleep(Duration::from_millis(150));
            pbt_test_support::resume(arm.0.id());
            std::thread::sleep(Duration::from_millis(300));
        }
        let _ = commands_within(&commands, Duration::from_millis(100));
        let resumed = Instant::now();
        let end = resumed + Duration::from_secs(30);
        let mut after = Vec::new();
        while after.len() < 100 && Instant::now() < end {
            after.extend(commands_within(&commands, Duration::from_millis(100)));
        }
        assert!(
            after.len() >= 100,
            "{} commands crossed after the arm's bridge stopped three times\n{}",
            after.len(),
            logs(&dir)
        );
        drop((arm, _far));
        let log = std::fs::read_to_string(dir.join("arm.log")).unwrap_or_default();
        eprintln!(
            "after three stops, {} commands in {:.1} s; the arm's relay: {}",
            after.len(),
            resumed.elapsed().as_secs_f64(),
            log.lines()
                .find(|l| l.contains("in  module/1/command") && l.contains("relayed"))
                .unwrap_or("(no summary)")
                .trim()
        );
    }
    drop((state, commands, node));
    // Sweep the far host's files too (the bridges stopped in order, a replay may not have).
    let _ = Command::new(bin_dir().join("pbt"))
        .args(["nodes", "--namespace", &ns_name, "--cleanup"])
        .env("PBT_IPC_HOST", "far")
        .output();
    assert!(shm_files(&ns_name).is_empty(), "{:?}", shm_files(&ns_name));
    std::fs::remove_dir_all(&dir).unwrap();
}
