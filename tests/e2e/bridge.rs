//! `pbt bridge` between two "hosts" on this machine (two iceoryx2 domains, `PBT_IPC_HOST`),
//! connected through Zenoh over the loopback: the far side sees the arm's states with their
//! sequence numbers, nothing it publishes reaches the arm, and killing a bridge stops neither
//! the arm nor a far reader (the launcher restarts the arm's, and the far side reads on).

use pbt_mcap::Recording;
use pbt_test_support::{bin_dir, free_port, namespace, root, shm_files, Launcher};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// `pbt ARGS` on the far host.
fn far(args: &[&str]) -> Command {
    let mut c = Command::new(bin_dir().join("pbt"));
    c.args(args).env("PBT_IPC_HOST", "far").current_dir(root());
    c
}

/// `(sequence, bytes)` of every sample of `topic` in a recording.
fn samples(path: &Path, topic: &str) -> Vec<(u32, Vec<u8>)> {
    Recording::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .samples()
        .map(|s| s.unwrap())
        .filter(|s| s.topic == topic)
        .map(|s| (s.sequence, s.data.to_vec()))
        .collect()
}

/// Kills a process when a failing assertion unwinds past it (a far bridge left running would
/// outlive the test).
struct KillOnDrop(Option<u32>);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Some(pid) = self.0 {
            pbt_test_support::kill9(pid);
        }
    }
}

fn output(c: Child) -> String {
    let o = c.wait_with_output().unwrap();
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The two-module arm (`configs/two_module_arm.toml`) with the arm side of a bridge in its
/// launch, written to `dir/name`; also the Zenoh ports of the arm's and the far side.
fn bridged_arm(dir: &Path, name: &str) -> (std::path::PathBuf, u16, u16) {
    let (arm_port, far_port) = (free_port(), free_port());
    let configs = root().join("configs");
    let text = std::fs::read_to_string(configs.join("two_module_arm.toml"))
        .unwrap()
        .replace("\"scenes/", &format!("\"{}/scenes/", configs.display()))
        .replace("\"tasks/", &format!("\"{}/tasks/", configs.display()))
        .replace(
            "[launch]\n",
            &format!(
                "[launch]\nbridge = {{ listen = [\"tcp/127.0.0.1:{arm_port}\"], connect = [\"tcp/127.0.0.1:{far_port}\"] }}\n"
            ),
        );
    let cfg = dir.join(name);
    std::fs::write(&cfg, text).unwrap();
    (cfg, arm_port, far_port)
}

/// `pbt bridge --remote` on the far host, to the arm of `cfg` in `ns`.
fn far_bridge_command(ns: &str, cfg: &Path, (arm_port, far_port): (u16, u16)) -> Command {
    let mut c = far(&["bridge", "--namespace", ns, "--remote"]);
    c.arg("--config")
        .arg(cfg)
        .args(["--listen", &format!("tcp/127.0.0.1:{far_port}")])
        .args(["--connect", &format!("tcp/127.0.0.1:{arm_port}")])
        .stdout(Stdio::null());
    c
}

#[test]
fn a_far_host_sees_the_arms_states_through_the_bridge_bit_for_bit_and_cannot_write_them() {
    let ns = namespace("bridge");
    let dir = std::env::temp_dir().join(&ns);
    std::fs::create_dir_all(&dir).unwrap();
    let (cfg, arm_port, far_port) = bridged_arm(&dir, "bridged.toml");
    let configs = root().join("configs");
    // Alone: two bridges, two recorders and a logger beside the arm load two cores like a
    // second launch, and a relay not served for 32 ms loses samples.
    // The demo, then a hold that keeps the arm up while its own bridge is killed too.
    let task = dir.join("demo_then_hold.toml");
    std::fs::write(
        &task,
        std::fs::read_to_string(configs.join("tasks/two_module_demo.toml")).unwrap()
            + "\n[[step]]\nname = \"hold in the box\"\nwait = 15.0\n",
    )
    .unwrap();
    let mut l = Launcher::start_alone(
        cfg.to_str().unwrap(),
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--task",
            task.to_str().unwrap(),
        ],
    );
    l.wait_for("all 7 processes ready");
    let mut far_bridge = far_bridge_command(&ns, &cfg, (arm_port, far_port))
        .arg("-v")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut far_guard = KillOnDrop(Some(far_bridge.id()));
    // Its lines, read as they come (a full pipe would block it).
    let bridge_lines = {
        use std::io::BufRead as _;
        let stderr = far_bridge.stderr.take().unwrap();
        std::thread::spawn(move || {
            std::io::BufReader::new(stderr)
                .lines()
                .map_while(Result::ok)
                .collect::<Vec<_>>()
                .join("\n")
        })
    };
    // The far side's first relayed state: the link is up.
    let first = far(&["echo", "module/2/state", "--namespace", &ns, "--json"])
        .args(["--count", "1", "--timeout", "30"])
        .output()
        .unwrap();
    assert!(
        first.status.success() && String::from_utf8_lossy(&first.stdout).contains("\"module\":2"),
        "{}{}",
        String::from_utf8_lossy(&first.stdout),
        String::from_utf8_lossy(&first.stderr)
    );
    // Two recorders of the module states, one per host; the arm's spans the far one.
    let (near, far_file) = (dir.join("near.mcap"), dir.join("far.mcap"));
    let rec = |c: &mut Command, file: &Path, seconds: &str| {
        c.args(["--topics", "module/*/state", "--duration", seconds])
            .arg("-o")
            .arg(file)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let near_rec = rec(
        Command::new(bin_dir().join("pbt")).args(["record", "--namespace", &ns]),
        &near,
        "12",
    );
    std::thread::sleep(Duration::from_millis(1000));
    let far_rec = rec(&mut far(&["record", "--namespace", &ns]), &far_file, "4");
    let far_said = output(far_rec);
    assert!(far_said.contains("module/1/state"), "{far_said}");
    // The far logger sees them too (3 s, after the recording: both at once in a debug build
    // starve the bridges).
    let far_rrd = dir.join("far.rrd");
    let far_logger = Command::new(bin_dir().join("pbt-logger"))
        .arg("--config")
        .arg(&cfg)
        .args(["--namespace", &ns, "--duration", "3", "--save"])
        .arg(&far_rrd)
        .env("PBT_IPC_HOST", "far")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let logger_said = output(far_logger);
    // Then the far host publishes module states of its own: a replay of its recording (old
    // sequence numbers), which must never reach the arm.
    let replay = far(&["replay"])
        .arg(&far_file)
        .args(["--namespace", &ns, "--rate", "max"])
        .output()
        .unwrap();
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let near_said = output(near_rec);
    // Killing the arm's own bridge: the launcher reports and restarts it, the arm runs on, and
    // the far side reads the states published after the restart.
    let arm_bridge = l.ready_pid("bridge");
    pbt_test_support::kill9(arm_bridge);
    let ended = l.wait_for("ended  bridge");
    assert!(
        ended.contains("SIGKILL") && ended.contains("restarting"),
        "{ended}"
    );
    l.wait_for("restarted bridge");
    assert_ne!(l.ready_pid("bridge"), arm_bridge);
    let sequence = |json_line: &str| -> u64 {
        let v: serde_json::Value =
            serde_json::from_str(json_line).unwrap_or_else(|e| panic!("{e}: {json_line}"));
        v["header"]["sequence"].as_u64().unwrap()
    };
    let near_now = Command::new(bin_dir().join("pbt"))
        .args(["echo", "module/1/state", "--namespace", &ns, "--json"])
        .args(["--count", "1", "--timeout", "10"])
        .output()
        .unwrap();
    let restarted_at = sequence(String::from_utf8_lossy(&near_now.stdout).trim());
    let far_again = far(&["echo", "module/1/state", "--namespace", &ns, "--json"])
        .args(["--count", "100", "--timeout", "30"])
        .output()
        .unwrap();
    let far_again_text = String::from_utf8_lossy(&far_again.stdout).to_string();
    let newest = far_again_text
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(sequence)
        .max()
        .unwrap_or(0);
    assert!(
        newest > restarted_at,
        "after the arm's bridge restarted (at module 1's state {restarted_at}) the far side's newest state is {newest}: {}{}",
        far_again_text,
        String::from_utf8_lossy(&far_again.stderr)
    );
    // A far reader of the relayed states while its bridge is killed: once it has printed 200
    // states, the bridge goes; the reader keeps running and ends on its own idle timeout (10 s:
    // on a loaded machine the first relayed state can come seconds late).
    let mut far_echo = far(&["echo", "module/1/state", "--namespace", &ns, "--json"])
        .args(["--timeout", "10"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let echo_out = far_echo.stdout.take().unwrap();
    let echo_lines = std::thread::spawn(move || {
        use std::io::BufRead as _;
        let mut n = 0u64;
        for line in std::io::BufReader::new(echo_out)
            .lines()
            .map_while(Result::ok)
        {
            if line.contains("\"module\":1") {
                n += 1;
                if n == 200 {
                    let _ = tx.send(());
                }
            }
        }
        n
    });
    let echoing = rx.recv_timeout(Duration::from_secs(20)).is_ok();
    // Killing the far bridge leaves the arm running: its task completes.
    far_guard.0 = None;
    pbt_test_support::kill9(far_bridge.id());
    let _ = far_bridge.wait();
    let echoed = far_echo.wait_with_output().unwrap();
    let echo_lines = echo_lines.join().unwrap();
    let bridge_said = bridge_lines.join().unwrap();
    assert!(
        echoing && echoed.status.success(),
        "the far echo across the bridge's kill: {:?}, {echo_lines} states: {}\n{bridge_said}",
        echoed.status,
        String::from_utf8_lossy(&echoed.stderr)
    );
    assert!(bridge_said.contains("out module/1/state"), "{bridge_said}");
    let (code, out) = l.finish();
    // Every state the far host recorded is the arm's state of that sequence number, byte for
    // byte, in order.
    for topic in ["module/1/state", "module/2/state"] {
        let far_s = samples(&far_file, topic);
        let near_s: BTreeMap<u32, Vec<u8>> = samples(&near, topic).into_iter().collect();
        // Losses across the tunnel are reported, not asserted: idle none are lost, but under a
        // CI machine's load the debug bridges starve (a run here: the far side got 33 samples in
        // 4 s). What must hold whatever the load: states arrive, in order, bit for bit.
        assert!(
            far_s.len() >= 30,
            "{topic}: {} far samples: {far_said}\n{bridge_said}\n{out}",
            far_s.len()
        );
        let mut lost = 0;
        for w in far_s.windows(2) {
            assert!(
                w[1].0 > w[0].0,
                "{topic}: far sequence went back after {}",
                w[0].0
            );
            lost += u64::from(w[1].0 - w[0].0 - 1);
        }
        eprintln!(
            "{topic}: {} far samples, {lost} lost across the bridge",
            far_s.len()
        );
        let compared = far_s
            .iter()
            .filter(|(seq, bytes)| {
                near_s
                    .get(seq)
                    .map(|b| {
                        assert_eq!(b, bytes, "{topic} sequence {seq} differs across the bridge");
                    })
                    .is_some()
            })
            .count();
        assert!(
            compared * 100 >= far_s.len() * 97,
            "{topic}: only {compared} of {} far samples found on the arm: {near_said}",
            far_s.len()
        );
        // The arm's own recording went on in order: no replayed (older) state got in.
        let seqs: Vec<u32> = near_s.keys().copied().collect();
        assert!(near_said.contains(topic), "{near_said}");
        assert!(seqs.len() > 5000, "{topic}: {} arm samples", seqs.len());
        let backwards = samples(&near, topic)
            .windows(2)
            .filter(|w| w[1].0 <= w[0].0)
            .count();
        assert_eq!(backwards, 0, "{topic}: a far state reached the arm");
    }
    // The far logger read the relayed topics. Its losses are not held against the bridge: the
    // recorders above are the lossless readers, and a debug logger beside a debug arm and two
    // bridges on two loaded cores falls behind its 32-sample buffers (a run here: 1 237 of
    // 13 074 missed, its lag up to 4.8 s).
    let number_before = |key: &str| -> u64 {
        logger_said
            .split(key)
            .next()
            .and_then(|t| t.split_whitespace().last())
            .and_then(|t| t.parse().ok())
            .unwrap_or_else(|| panic!("no `{key}` in {logger_said}"))
    };
    let (read, missed) = (
        number_before(" samples in"),
        number_before(" missed upstream"),
    );
    eprintln!("far logger: {read} samples read, {missed} missed upstream");
    assert!(read > 3000, "{logger_said}");
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("task: 8/8 steps"), "{out}");
    assert_eq!(crate::restarts_of(&out, "bridge"), "1", "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
    // The far host's files of the killed bridge are swept by its next node.
    let _ = far(&["nodes", "--namespace", &ns, "--cleanup"]).output();
    std::fs::remove_dir_all(&dir).unwrap();
}
