//! `pbt record`, `pbt replay` and `pbt replay --rerun` on launched arms: what crossed the
//! shared memory into MCAP, read back by the official reader, sent back bit for bit, and the
//! pure nodes re-run on a lockstep recording.

use pbt_mcap::Recording;
use pbt_test_support::{bin_dir, namespace, python, root, shm_files, Launcher};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const ARM: &str = "configs/two_module_arm.toml";

fn pbt(args: &[&str]) -> std::process::Output {
    Command::new(bin_dir().join("pbt"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("pbt")
}

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// `(recorded, missed, dropped)` per topic from the recorder's table in a launch's output.
fn recorder_table(out: &str) -> BTreeMap<String, (u64, u64, u64)> {
    out.lines()
        .skip_while(|l| !l.starts_with("TOPIC") || !l.contains("RECORDED"))
        .skip(1)
        .take_while(|l| l.contains("Hz"))
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (
                f[0].to_string(),
                (
                    f[1].parse().unwrap(),
                    f[2].parse().unwrap(),
                    f[3].parse().unwrap(),
                ),
            )
        })
        .collect()
}

/// Every sample of `topic` in a recording, as bytes, in file order.
fn samples(path: &Path, topic: &str) -> Vec<Vec<u8>> {
    Recording::open(path)
        .unwrap()
        .samples()
        .map(|s| s.unwrap())
        .filter(|s| s.topic == topic)
        .map(|s| s.data.to_vec())
        .collect()
}

/// What the official `mcap` reader found (`crates/nodes/recorder/python/read_mcap.py`).
fn official_read(path: &Path) -> serde_json::Value {
    let o = Command::new(python())
        .arg(root().join("crates/nodes/recorder/python/read_mcap.py"))
        .arg(path)
        .output()
        .expect("python3 with mcap (run the tests with tools/test, which provisions it)");
    assert!(o.status.success(), "{}", text(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// Reads `stream` until a line containing `needle` (panics at its end); the rest of the stream
/// is drained on a thread, so that the writer never blocks on a full pipe.
fn wait_for_line(stream: std::process::ChildStderr, needle: &str) -> String {
    use std::io::BufRead;
    let mut lines = std::io::BufReader::new(stream).lines();
    let mut seen = String::new();
    for l in lines.by_ref().map_while(Result::ok) {
        seen += &l;
        seen.push('\n');
        if l.contains(needle) {
            std::thread::spawn(move || for _ in lines {});
            return seen;
        }
    }
    panic!("no line with {needle:?}:\n{seen}");
}

fn temp_dir(ns: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(ns);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn a_launch_records_every_topic_into_mcap_that_the_official_reader_reads_and_a_replay_sends_back_bit_for_bit(
) {
    let ns = namespace("mcap");
    let dir = temp_dir(&ns);
    let run = dir.join("run.mcap");
    let task = root().join("tests/e2e/tasks/unfold_half.toml");
    let mut l = Launcher::start(
        ARM,
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--task",
            task.to_str().unwrap(),
            "--record-ipc",
            run.to_str().unwrap(),
        ],
    );
    // A second recorder beside the launch's, stopped by SIGTERM: its file is complete too.
    l.wait_for("all 7 processes ready");
    let side = dir.join("side.mcap");
    let mut side_rec = Command::new(bin_dir().join("pbt"))
        .args(["record", "--namespace", &ns, "-o", side.to_str().unwrap()])
        .args(["--topics", "module/*/state"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Once it polls (its subscribers open), a second of states.
    let _said = wait_for_line(side_rec.stderr.take().unwrap(), "pbt record: polling");
    std::thread::sleep(std::time::Duration::from_millis(1000));
    pbt_test_support::term(side_rec.id());
    assert!(side_rec.wait().unwrap().success());
    let (code, out) = l.finish();
    // What follows (recorders, a flat-out replay) loads the machine like a launch.
    let _slot = pbt_test_support::load_slot(false);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("task: 1/1 steps"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));

    // The recorder's own count: every topic, nothing lost on the 1 kHz ones.
    let table = recorder_table(&out);
    for topic in [
        "module/1/state",
        "module/2/state",
        "module/1/command",
        "kinematics",
        "dynamics",
        "trajectory",
        "world/state",
    ] {
        let (recorded, missed, dropped) = table
            .get(topic)
            .copied()
            .unwrap_or_else(|| panic!("{topic} not recorded:\n{out}"));
        assert!(recorded > 0, "{topic}:\n{out}");
        // At normal priority on a loaded 2-core machine the recorder may miss samples, under 3 %
        // (a CI run: 61 of 5 158; the zero-loss figures are the benchmark's); what it misses it
        // counts, and the file's own sequence gaps must say the same (below). The writer's queue
        // never fills.
        assert_eq!(dropped, 0, "{topic}:\n{out}");
        if topic.starts_with("module/") {
            assert!(
                missed * 100 < 3 * recorded,
                "{topic}: {missed} missed of {recorded}:\n{out}"
            );
        }
    }
    assert!(table["module/1/state"].0 > 2000, "{out}");
    // The launch's first trajectory was sent to a topic the recorder had subscribed to.
    assert!(table["trajectory"].0 >= 1, "{out}");

    // The official reader reads every record, and the file's own statistics agree.
    let read = official_read(&run);
    assert_eq!(read["problems"], serde_json::json!([]), "{read}");
    assert_eq!(read["profile"], "pbt");
    let total: u64 = table.values().map(|t| t.0).sum();
    assert_eq!(read["messages"].as_u64(), Some(total), "{read}\n{out}");
    assert_eq!(read["statistics_messages"].as_u64(), Some(total));
    for (topic, (recorded, _, _)) in &table {
        if *recorded > 0 {
            assert_eq!(
                read["topics"][topic]["count"].as_u64(),
                Some(*recorded),
                "{topic}: {read}"
            );
        }
    }
    assert_eq!(
        read["topics"]["module/1/state"]["schema"],
        "pbt::ModuleState.v1"
    );
    assert_eq!(
        read["topics"]["dynamics"]["schema"],
        "pbt::DynamicsOutput.v2"
    );
    // `pbt record --info` says the same.
    let info = pbt(&["record", "--info", run.to_str().unwrap(), "--json"]);
    assert!(info.status.success(), "{}", text(&info));
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(info["messages"].as_u64(), Some(total));
    let topics = info["topics"].as_array().unwrap();
    let m1 = topics
        .iter()
        .find(|t| t["topic"] == "module/1/state")
        .unwrap();
    assert_eq!(
        m1["gaps"].as_u64(),
        Some(table["module/1/state"].1),
        "{info}\n{out}"
    );
    let rate = m1["rate_hz"].as_f64().unwrap();
    assert!((500.0..1100.0).contains(&rate), "{rate} Hz");
    // The SIGTERMed recorder closed its file: readable, its states a part of the launch's.
    let side_read = official_read(&side);
    assert_eq!(side_read["problems"], serde_json::json!([]), "{side_read}");
    let side_states = samples(&side, "module/1/state");
    assert!(side_states.len() > 500, "{}", side_states.len());
    let all_states = samples(&run, "module/1/state");
    let absent = side_states
        .iter()
        .filter(|s| !all_states.contains(s))
        .count() as u64;
    assert!(
        absent <= table["module/1/state"].1,
        "{absent} side states not in the launch's file"
    );

    // A replay into another namespace, recorded there: the same bytes, at the recorded pace.
    let ns2 = namespace("mcap-replay");
    let again = dir.join("again.mcap");
    let config = root().join(ARM);
    let mut rec = Command::new(bin_dir().join("pbt"))
        .args(["record", "--namespace", &ns2, "-o", again.to_str().unwrap()])
        .args([
            "--config",
            config.to_str().unwrap(),
            "--topics",
            "module/*/state",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The recorder subscribes (the arm's topics from its config) before the replay starts.
    let _said = wait_for_line(rec.stderr.take().unwrap(), "pbt record: polling");
    let started = std::time::Instant::now();
    let replay = pbt(&[
        "replay",
        run.to_str().unwrap(),
        "--namespace",
        &ns2,
        "--topics",
        "module/*/state",
        "--json",
    ]);
    let took = started.elapsed().as_secs_f64();
    assert!(replay.status.success(), "{}", text(&replay));
    let report: serde_json::Value = serde_json::from_slice(&replay.stdout).unwrap();
    let span = report["recorded_seconds"].as_f64().unwrap();
    // Timing kept: not faster than recorded.
    assert!(
        took >= 0.95 * span,
        "replayed in {took} s, recorded {span} s"
    );
    assert_eq!(
        report["published"]["module/1/state"].as_u64(),
        Some(all_states.len() as u64)
    );
    std::thread::sleep(std::time::Duration::from_millis(500));
    pbt_test_support::term(rec.id());
    assert!(rec.wait().unwrap().success());
    // The replayed bytes are recorded ones, in their order (the second recorder, at normal
    // priority, may miss some under load: at most 1 %).
    let replayed = samples(&again, "module/1/state");
    let mut rest = all_states.iter();
    assert!(
        replayed.iter().all(|r| rest.any(|a| a == r)),
        "the replayed states differ from the recorded ones"
    );
    assert!(
        replayed.len() * 100 >= all_states.len() * 99,
        "{} of {}",
        replayed.len(),
        all_states.len()
    );
    // Flat out and in a loop until SIGTERM: several passes, each the whole file.
    let looping = Command::new(bin_dir().join("pbt"))
        .args([
            "replay",
            run.to_str().unwrap(),
            "--namespace",
            &ns2,
            "--rate",
            "max",
            "--loop",
        ])
        .args(["--topics", "module/1/state", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    pbt_test_support::term(looping.id());
    let looped = looping.wait_with_output().unwrap();
    assert!(looped.status.success(), "{}", text(&looped));
    let v: serde_json::Value = serde_json::from_slice(&looped.stdout).unwrap();
    let passes = v["passes"].as_u64().unwrap();
    assert!(passes >= 2 && v["interrupted"] == true, "{v}");
    let sent = v["published"]["module/1/state"].as_u64().unwrap();
    let n = all_states.len() as u64;
    assert!(
        sent >= n && sent <= passes * n,
        "{sent} states in {passes} passes of {n}"
    );
    // A recording of a free-running launch cannot drive a deterministic re-run.
    let e = pbt(&[
        "replay",
        run.to_str().unwrap(),
        "--rerun",
        "--config",
        config.to_str().unwrap(),
    ]);
    assert!(!e.status.success());
    assert!(
        text(&e).contains("no lockstep turns of a recorder"),
        "{}",
        text(&e)
    );
    assert!(shm_files(&ns2).is_empty(), "{:?}", shm_files(&ns2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_lockstep_recording_re_runs_kinematics_and_dynamics_bit_for_bit_and_another_arm_differs() {
    let ns = namespace("rerun");
    let dir = temp_dir(&ns);
    let run = dir.join("lockstep.mcap");
    let task = root().join("tests/e2e/tasks/unfold_half.toml");
    let mut l = Launcher::start_alone(
        ARM,
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--lockstep",
            "--task",
            task.to_str().unwrap(),
            "--record-ipc",
            run.to_str().unwrap(),
        ],
    );
    let (code, out) = l.finish();
    // The re-runs go flat out, as the lockstep launch did: alone too.
    let _slot = pbt_test_support::load_slot(true);
    assert_eq!(code, 0, "{out}");
    let table = recorder_table(&out);
    let lost: u64 = table.values().map(|t| t.1 + t.2).sum();
    assert_eq!(lost, 0, "a lockstep recorder takes every sample:\n{out}");
    let config = root().join(ARM);
    let r = pbt(&[
        "replay",
        run.to_str().unwrap(),
        "--rerun",
        "--config",
        config.to_str().unwrap(),
        "--json",
    ]);
    assert!(r.status.success(), "{}", text(&r));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["identical"], true, "{v}");
    let ticks = v["ticks"].as_u64().unwrap();
    assert!(ticks > 1000, "{v}");
    for t in v["topics"].as_array().unwrap() {
        // One kinematics and one dynamics output per tick, each bit for bit the recorded one.
        assert_eq!(t["identical"].as_u64(), Some(ticks), "{t}");
        assert_eq!(t["recorded"], t["rerun"], "{t}");
    }
    assert_eq!(
        v["topics"][0]["recorded"].as_u64(),
        Some(samples(&run, v["topics"][0]["topic"].as_str().unwrap()).len() as u64)
    );
    // The same inputs on an arm with another tool offset: the kinematics' end effector (and so
    // the check) differs, and the command says where.
    let other = dir.join("other_tool.toml");
    let text_cfg = std::fs::read_to_string(&config).unwrap();
    assert!(
        text_cfg.contains("tool_offset = 0.06"),
        "the demo's tool offset moved"
    );
    std::fs::write(
        &other,
        text_cfg.replace("tool_offset = 0.06", "tool_offset = 0.07"),
    )
    .unwrap();
    let r = pbt(&[
        "replay",
        run.to_str().unwrap(),
        "--rerun",
        "--config",
        other.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1), "{}", text(&r));
    let t = text(&r);
    assert!(
        t.contains("DIFFERENT") && t.contains("first difference: sequence 1: field ee"),
        "{t}"
    );
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
    let _ = std::fs::remove_dir_all(&dir);
}
