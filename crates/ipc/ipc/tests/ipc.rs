//! Process-level tests of pbt-ipc: every test spawns real processes (`pbt-ipc-testnode`,
//! `pbt topics|echo|nodes`) in a namespace of its own and checks that the arm leaves no files behind.

mod common;

use common::{arm_files, assert_no_files, eventually, tool_output, unique_arm, Proc};
use serde_json::Value;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn pubsub_across_processes() {
    let arm = unique_arm("pubsub");
    let mut publisher = Proc::testnode(&arm, &["publish-state", "--module", "2", "--rate", "200"]);
    publisher.ready();
    let mut sub = Proc::testnode(&arm, &["subscribe-state", "--module", "2", "--count", "20"]);
    sub.ready();
    let mut last = 0;
    for i in 0..20 {
        let v = sub.json();
        let seq = v["seq"].as_u64().unwrap();
        assert!(seq > last, "sequence must grow: {last} then {seq}");
        if i > 0 {
            assert_eq!(v["status"], "in_order", "{v}");
        }
        last = seq;
        let s = &v["state"];
        assert_eq!(s["module"], 2);
        assert_eq!(f(&s["theta_rad"]), 0.5);
        assert_eq!(f(&s["theta_rate_rad_s"]), seq as f64);
        assert_eq!(s["motors"].as_array().unwrap().len(), 5);
        assert_eq!(f(&s["motors"][4]["temperature_c"]), 34.0);
        assert_eq!(s["fault_text"], "ok");
    }
    sub.success();
    // SIGTERM: orderly shutdown through the cycle loop.
    publisher.signal("TERM");
    let end = publisher.json();
    assert_eq!(end["reason"], "Signal", "{end}");
    publisher.success();
    assert_no_files(&arm);
}

#[test]
fn late_subscriber_gets_the_newest_sample_not_a_backlog() {
    let arm = unique_arm("late");
    let mut publisher = Proc::testnode(
        &arm,
        &[
            "publish-state",
            "--rate",
            "500",
            "--count",
            "25",
            "--linger",
        ],
    );
    publisher.ready();
    // Connect only after the publisher sent its last sample.
    assert_eq!(publisher.json()["lingering"], 25);
    let mut sub = Proc::testnode(
        &arm,
        &[
            "subscribe-state",
            "--count",
            "1",
            "--latest",
            "--timeout",
            "30",
        ],
    );
    sub.ready();
    let v = sub.json();
    assert_eq!(v["seq"], 25, "a late reader gets the newest sample: {v}");
    sub.success();
    publisher.signal("INT");
    publisher.json();
    publisher.success();
    assert_no_files(&arm);
}

#[test]
fn request_response_across_processes() {
    let arm = unique_arm("rpc");
    let mut server = Proc::testnode(&arm, &["planner-server", "--requests", "3"]);
    server.ready();
    let mut client = Proc::testnode(&arm, &["planner-client", "--requests", "3"]);
    client.ready();
    for id in 1..=3u64 {
        let v = client.json();
        assert_eq!(v["request_id"], id);
        assert_eq!(v["trajectory_id"], 1000 + id);
        assert_eq!(v["message"], "planned");
        let q_end = v["q_end"].as_array().unwrap();
        for (j, q) in q_end.iter().enumerate() {
            let expected = 2.0 * (id as f64 + j as f64 * 0.1);
            assert!((f(q) - expected).abs() < 1e-12, "{v}");
        }
        assert_eq!(v["reply_seq"], id, "replies are sequenced too");
    }
    client.success();
    assert_eq!(server.json()["served"], 3);
    server.success();
    assert_no_files(&arm);
}

#[test]
fn publisher_killed_with_sigkill_and_restarted_on_the_same_service() {
    let arm = unique_arm("sigkill");
    let mut sub = Proc::testnode(
        &arm,
        &[
            "subscribe-state",
            "--until-publishers",
            "2",
            "--timeout",
            "60",
        ],
    );
    sub.ready();
    let mut first = Proc::testnode(&arm, &["publish-state", "--rate", "200"]);
    first.ready();
    let v = sub.json();
    assert_eq!(v["status"], "new_publisher");
    let first_origin = v["origin"].clone();
    for _ in 0..3 {
        sub.json();
    }
    first.kill9();
    assert!(
        !arm_files(&arm).is_empty(),
        "a SIGKILLed node leaves stale files"
    );
    // The same service again: the new node removes the dead one's resources on start.
    let mut second = Proc::testnode(
        &arm,
        &["publish-state", "--rate", "200", "--theta-offset", "1.0"],
    );
    let ready = second.ready();
    assert_eq!(
        ready["cleaned"], 1,
        "the dead publisher node is cleaned up: {ready}"
    );
    let lines: Vec<Value> = sub
        .rest()
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    sub.success();
    let last = lines.last().expect("samples from the restarted publisher");
    assert_eq!(last["status"], "new_publisher", "{last}");
    assert_ne!(last["origin"], first_origin);
    assert_eq!(f(&last["state"]["theta_rad"]), 1.5);
    // Nothing dead is left in the arm.
    let nodes: Value = serde_json::from_str(&tool_output(&arm, &["nodes", "--json"])).unwrap();
    for n in nodes.as_array().unwrap() {
        assert_eq!(n["state"], "alive", "{nodes}");
    }
    second.signal("TERM");
    second.json();
    second.success();
    assert_no_files(&arm);
}

fn assert_version_error(p: &mut Proc, ours: &str, theirs: &str) {
    let status = p.wait();
    let err = p.stderr();
    assert_eq!(
        status.code(),
        Some(3),
        "expected the version-mismatch exit code; stderr: {err}"
    );
    assert!(err.contains("incompatible message version"), "{err}");
    let ours_at = err
        .find(ours)
        .unwrap_or_else(|| panic!("{ours} missing: {err}"));
    let theirs_at = err
        .find(theirs)
        .unwrap_or_else(|| panic!("{theirs} missing: {err}"));
    assert!(ours_at < theirs_at, "ours first, then theirs: {err}");
}

#[test]
fn subscriber_with_a_mismatched_message_version_gets_a_clear_error() {
    let arm = unique_arm("version");
    // A v1 publisher; a v2 reader must fail and name both versions.
    let mut v1 = Proc::testnode(&arm, &["publish-state", "--rate", "100"]);
    v1.ready();
    let mut v2_reader = Proc::testnode(&arm, &["subscribe-state-v2"]);
    assert_version_error(&mut v2_reader, "pbt::ModuleState.v2", "pbt::ModuleState.v1");
    v1.signal("TERM");
    v1.json();
    v1.success();
    assert_no_files(&arm);

    // And the other way round: the service was made by v2, a v1 reader fails.
    let mut v2 = Proc::testnode(&arm, &["publish-state-v2"]);
    v2.ready();
    let mut v1_reader = Proc::testnode(&arm, &["subscribe-state", "--count", "1"]);
    assert_version_error(&mut v1_reader, "pbt::ModuleState.v1", "pbt::ModuleState.v2");
    v2.signal("TERM");
    v2.success();
    assert_no_files(&arm);
}

#[test]
fn namespaces_isolate_arms_running_side_by_side() {
    let left = unique_arm("left");
    let right = unique_arm("right");
    let mut pl = Proc::testnode(
        &left,
        &["publish-state", "--rate", "200", "--theta-offset", "1.0"],
    );
    let mut pr = Proc::testnode(
        &right,
        &["publish-state", "--rate", "200", "--theta-offset", "2.0"],
    );
    pl.ready();
    pr.ready();
    let mut sl = Proc::testnode(&left, &["subscribe-state", "--count", "10"]);
    let mut sr = Proc::testnode(&right, &["subscribe-state", "--count", "10"]);
    sl.ready();
    sr.ready();
    for _ in 0..10 {
        assert_eq!(f(&sl.json()["state"]["theta_rad"]), 1.5);
        assert_eq!(f(&sr.json()["state"]["theta_rad"]), 2.5);
    }
    sl.success();
    sr.success();
    // Each arm's topic list only has its own services.
    let topics: Value = serde_json::from_str(&tool_output(&left, &["topics", "--json"])).unwrap();
    for t in topics.as_array().unwrap() {
        assert!(
            t["service"]
                .as_str()
                .unwrap()
                .starts_with(&format!("pbt/{left}/")),
            "{t}"
        );
    }
    pl.signal("TERM");
    pr.signal("TERM");
    pl.json();
    pr.json();
    pl.success();
    pr.success();
    assert_no_files(&left);
    assert_no_files(&right);
}

#[test]
fn commands_are_never_dropped_silently() {
    let arm = unique_arm("commands");
    let buffer = pbt_msgs::qos::LOSSLESS.subscriber_buffer as u64;
    // The receiver holds off reading, so the burst overflows its buffer.
    let mut rx = Proc::testnode(
        &arm,
        &[
            "receive-commands",
            "--expect",
            "201",
            "--hold",
            "--idle",
            "30",
        ],
    );
    rx.ready();
    let mut tx = Proc::testnode(
        &arm,
        &["send-commands", "--count", "200", "--then-one-more"],
    );
    tx.ready();
    let burst = tx.json();
    assert_eq!(burst["sent"], 200);
    let undelivered = burst["undelivered"].as_u64().unwrap();
    assert_eq!(
        undelivered,
        200 - buffer,
        "the sender learns what did not fit: {burst}"
    );
    rx.send_line("go");
    assert_eq!(
        rx.json()["drained"],
        buffer,
        "the receiver read its full buffer"
    );
    tx.send_line("one more");
    let last = tx.json();
    assert_eq!(last["delivered"], 1, "{last}");
    tx.success();
    let report = rx.json();
    rx.success();
    // The receiver sees every delivered command and one gap of exactly the undelivered ones.
    assert_eq!(report["received"], buffer + 1, "{report}");
    assert_eq!(report["gaps"], 1, "{report}");
    assert_eq!(report["missed"], undelivered, "{report}");
    assert_eq!(report["gap_reports"][0]["at"], 201, "{report}");
    assert_no_files(&arm);
}

#[test]
fn commands_account_for_every_sequence_number() {
    let arm = unique_arm("cmd-stream");
    let mut rx = Proc::testnode(
        &arm,
        &["receive-commands", "--expect", "300", "--idle", "5"],
    );
    rx.ready();
    let mut tx = Proc::testnode(
        &arm,
        &["send-commands", "--count", "300", "--pause-us", "100"],
    );
    tx.ready();
    let sent = tx.json();
    tx.success();
    let report = rx.json();
    rx.success();
    let (received, missed) = (
        report["received"].as_u64().unwrap(),
        report["missed"].as_u64().unwrap(),
    );
    let tail = 300 - report["last_seq"].as_u64().unwrap();
    // Whatever the scheduling: received + reported gaps (+ an unobserved tail) = sent, and the
    // sender's undelivered count matches.
    assert_eq!(received + missed + tail, 300, "{report}");
    assert_eq!(
        missed + tail,
        sent["undelivered"].as_u64().unwrap(),
        "{report} vs {sent}"
    );
    assert_no_files(&arm);
}

#[test]
fn sleeping_subscribers_wake_on_samples() {
    for wait in ["waitset", "listener", "poll"] {
        let arm = unique_arm(&format!("wake-{wait}"));
        let mut publisher = Proc::testnode(&arm, &["publish-state", "--rate", "100"]);
        publisher.ready();
        let mut sub = Proc::testnode(&arm, &["subscribe-state", "--count", "5", "--wait", wait]);
        sub.ready();
        let mut last = 0;
        for _ in 0..5 {
            let seq = sub.json()["seq"].as_u64().unwrap();
            assert!(seq > last);
            last = seq;
        }
        sub.success();
        publisher.signal("TERM");
        publisher.json();
        publisher.success();
        assert_no_files(&arm);
    }
}

#[test]
fn cycle_node_publishes_heartbeats_and_stops_on_sigterm() {
    let arm = unique_arm("cycle");
    let mut node = Proc::testnode(&arm, &["cycle", "--name", "kin", "--period-us", "1000"]);
    node.ready();
    let mut echo = Proc::tool(
        &arm,
        &[
            "echo",
            "heartbeat",
            "--json",
            "--count",
            "3",
            "--timeout",
            "30",
        ],
    );
    let mut last_cycles = 0;
    for _ in 0..3 {
        let hb: Value = serde_json::from_str(&echo.line()).unwrap();
        assert_eq!(hb["node_name"], "kin");
        assert_eq!(hb["period_ns"], 1_000_000);
        let cycles = hb["cycles"].as_u64().unwrap();
        assert!(cycles >= last_cycles);
        last_cycles = cycles;
        let hist: u64 = hb["jitter_hist"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b.as_u64().unwrap())
            .sum();
        assert_eq!(hist, cycles, "every cycle is in the jitter histogram: {hb}");
        assert!(["starting", "running", "degraded"].contains(&hb["state"].as_str().unwrap()));
    }
    echo.success();
    // Watch the last heartbeat while stopping the node.
    let mut watch = Proc::tool(&arm, &["echo", "heartbeat", "--json", "--timeout", "3"]);
    eventually("the watcher to subscribe", || {
        let t: Value = serde_json::from_str(&tool_output(&arm, &["topics", "--json"])).ok()?;
        let hb = t
            .as_array()?
            .iter()
            .find(|t| t["topic"] == "heartbeat")?
            .clone();
        (hb["subscribers"].as_u64()? >= 1).then_some(())
    });
    node.signal("TERM");
    let summary = node.json();
    assert_eq!(summary["reason"], "Signal");
    assert!(summary["cycles"].as_u64().unwrap() >= last_cycles);
    node.success();
    let lines = watch.rest();
    watch.success();
    let last: Value = serde_json::from_str(lines.last().expect("heartbeats")).unwrap();
    assert_eq!(
        last["state"], "stopping",
        "the last heartbeat says so: {last}"
    );
    assert_no_files(&arm);
}

#[test]
fn introspection_lists_decodes_and_measures() {
    let arm = unique_arm("introspect");
    let mut publisher = Proc::testnode(&arm, &["publish-state", "--module", "3", "--rate", "200"]);
    publisher.ready();
    let mut server = Proc::testnode(
        &arm,
        &["planner-server", "--requests", "1", "--timeout", "60"],
    );
    server.ready();

    let topics: Value = serde_json::from_str(&tool_output(&arm, &["topics", "--json"])).unwrap();
    let list = topics.as_array().unwrap();
    let state = list
        .iter()
        .find(|t| t["topic"] == "module/3/state")
        .expect("state topic");
    assert_eq!(state["type"], "pbt::ModuleState.v1");
    assert_eq!(state["publishers"], 1);
    assert_eq!(state["pattern"], "pubsub");
    let planner = list
        .iter()
        .find(|t| t["topic"] == "planner")
        .expect("planner");
    assert_eq!(planner["pattern"], "rpc");
    assert_eq!(
        planner["type"],
        "pbt::PlannerRequest.v1 -> pbt::PlannerReply.v2"
    );
    assert_eq!(planner["publishers"], 1, "one server: {planner}");
    let table = tool_output(&arm, &["topics"]);
    assert!(
        table.contains("module/3/state") && table.contains("pbt::ModuleState.v1"),
        "{table}"
    );

    let echo = tool_output(&arm, &["echo", "module/3/state", "--json", "--count", "2"]);
    let samples: Vec<Value> = echo
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(samples.len(), 2);
    assert_eq!(samples[0]["module"], 3);
    let text = tool_output(
        &arm,
        &["echo", &format!("pbt/{arm}/module/3/state"), "--count", "1"],
    );
    assert!(
        text.contains("theta_rad: 0.5") && text.contains("clutch: engaged"),
        "{text}"
    );

    let hz: Value = serde_json::from_str(&tool_output(
        &arm,
        &["hz", "module/3/state", "--duration", "1", "--json"],
    ))
    .unwrap();
    assert!(hz["samples"].as_u64().unwrap() > 1, "{hz}");
    assert!(f(&hz["rate_hz"]) > 0.0, "{hz}");
    assert_eq!(hz["publishers"], 1);

    let nodes: Value = serde_json::from_str(&tool_output(&arm, &["nodes", "--json"])).unwrap();
    let names: Vec<&str> = nodes
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["name"].as_str().unwrap())
        .collect();
    assert!(
        names.contains(&"test-pub-3") && names.contains(&"test-planner"),
        "{nodes}"
    );

    let missing = Proc::tool(&arm, &["echo", "module/8/state", "--timeout", "0.2"]).wait();
    assert_eq!(missing.code(), Some(2), "a missing topic is an error");

    publisher.signal("TERM");
    publisher.json();
    publisher.success();
    server.signal("TERM");
    server.wait();
    assert_no_files(&arm);
}

#[test]
fn dead_nodes_are_listed_and_cleaned() {
    let arm = unique_arm("dead");
    let mut publisher = Proc::testnode(&arm, &["publish-state", "--rate", "100"]);
    publisher.ready();
    publisher.kill9();
    let nodes: Value = serde_json::from_str(&tool_output(&arm, &["nodes", "--json"])).unwrap();
    assert_eq!(nodes[0]["name"], "test-pub-1");
    assert_eq!(nodes[0]["state"], "dead", "{nodes}");
    assert!(!arm_files(&arm).is_empty());
    let cleaned: Value =
        serde_json::from_str(&tool_output(&arm, &["nodes", "--json", "--cleanup"])).unwrap();
    assert_eq!(cleaned[0]["state"], "cleaned", "{cleaned}");
    assert_no_files(&arm);
    let after = tool_output(&arm, &["nodes", "--json"]);
    assert_eq!(after.trim(), "[]");
    assert_no_files(&arm);
}

#[test]
fn sigkill_at_any_moment_of_start_up_leaves_a_usable_arm() {
    // Killed while creating its node, services or ports, a process can leave half-made files
    // (a service "hanging in creation", a tag iceoryx2 cannot list). The next process must
    // still get a working arm, and a cleanup must leave nothing behind.
    let arm = unique_arm("kill-anytime");
    for i in 0..12u64 {
        let mut p = Proc::testnode(&arm, &["publish-state", "--rate", "500"]);
        std::thread::sleep(std::time::Duration::from_micros(i * 700));
        p.kill9();
    }
    assert_the_arm_works_and_cleans_up(&arm);
}

/// A new publisher and subscriber work in `arm`, and a cleanup then leaves nothing behind.
fn assert_the_arm_works_and_cleans_up(arm: &str) {
    let mut publisher = Proc::testnode(arm, &["publish-state", "--rate", "200"]);
    publisher.ready();
    let mut sub = Proc::testnode(arm, &["subscribe-state", "--count", "3"]);
    sub.ready();
    for _ in 0..3 {
        assert_eq!(f(&sub.json()["state"]["theta_rad"]), 0.5);
    }
    sub.success();
    publisher.signal("TERM");
    publisher.json();
    publisher.success();
    // Half-made files younger than iceoryx2's creation timeout might still be finished by
    // their creator, so the cleanup leaves them for a later round.
    eventually("the cleanup to remove everything", || {
        tool_output(arm, &["nodes", "--cleanup"]);
        arm_files(arm).is_empty().then_some(())
    });
    assert_no_files(arm);
}

#[test]
fn an_empty_segment_left_by_a_kill_does_not_hang_the_next_process() {
    // A process killed between creating a shared-memory segment and sizing it leaves an empty
    // one; iceoryx2 0.10's opener waits for such a segment to grow, forever. Made here by hand:
    // the dead publisher's service's dynamic config, emptied and marked in creation.
    use std::os::unix::fs::PermissionsExt as _;
    let arm = unique_arm("empty-segment");
    let mut publisher = Proc::testnode(&arm, &["publish-state", "--rate", "100"]);
    publisher.ready();
    publisher.kill9();
    let emptied: Vec<_> = arm_files(&arm)
        .into_iter()
        .filter(|f| f.starts_with("/dev/shm") && f.to_string_lossy().ends_with(".dynamic"))
        .collect();
    assert!(!emptied.is_empty(), "{:?}", arm_files(&arm));
    for f in &emptied {
        std::fs::OpenOptions::new()
            .write(true)
            .open(f)
            .unwrap()
            .set_len(0)
            .unwrap();
        std::fs::set_permissions(f, std::fs::Permissions::from_mode(0o200)).unwrap();
    }
    // Without the wait for empty segments, this publisher never started.
    assert_the_arm_works_and_cleans_up(&arm);
}

#[test]
fn a_launcher_sees_a_killed_node_go_stale_and_a_stopped_one_leave() {
    let arm = unique_arm("liveness");
    let mut watch = Proc::testnode(
        &arm,
        &["watch-heartbeats", "--name", "dyn", "--stale-ms", "500"],
    );
    watch.ready();
    let mut node = Proc::testnode(&arm, &["cycle", "--name", "dyn", "--period-us", "2000"]);
    node.ready();
    let seen = watch.json();
    assert_eq!(seen["seen"], "dyn");
    assert_eq!(seen["pid"], node.pid());
    node.kill9();
    let stale = watch.json();
    assert_eq!(stale["stale"], "dyn", "{stale}");
    watch.success();

    // Restarted and stopped in order: the monitor sees it say goodbye.
    // iceoryx2 nodes clean dead ones when they leave too: the watcher removed the killed node.
    let nodes: Value = serde_json::from_str(&tool_output(&arm, &["nodes", "--json"])).unwrap();
    assert_eq!(nodes, Value::Array(vec![]), "no dead node is left: {nodes}");
    let mut watch = Proc::testnode(&arm, &["watch-heartbeats", "--name", "dyn"]);
    watch.ready();
    let mut node = Proc::testnode(&arm, &["cycle", "--name", "dyn", "--period-us", "2000"]);
    node.ready();
    assert_eq!(watch.json()["seen"], "dyn");
    node.signal("INT");
    node.json();
    node.success();
    assert_eq!(watch.json()["stopping"], "dyn");
    watch.success();
    assert_no_files(&arm);
}

#[test]
fn ports_outliving_their_node_still_leave_the_arm_clean() {
    let arm = unique_arm("drop-order");
    let mut p = Proc::testnode(&arm, &["drop-node-first"]);
    p.ready();
    assert_eq!(p.json()["received"], true);
    p.success();
    assert_no_files(&arm);
}

#[test]
fn each_arm_has_a_private_root_and_a_private_node_counter() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let arm = unique_arm("private");
    let ns = pbt_msgs::Namespace::new(&arm).unwrap();
    let node = pbt_ipc::Node::new(&ns, "private-test").unwrap();
    let _p = node.publisher(&ns.module_state(1).unwrap()).unwrap();
    // Our effective uid: the owner of what this process creates.
    let probe = std::env::temp_dir().join(format!("pbt-uid-{}", std::process::id()));
    std::fs::write(&probe, b"").unwrap();
    let euid = std::fs::metadata(&probe).unwrap().uid();
    let _ = std::fs::remove_file(&probe);
    let root = pbt_ipc::arm_root(&ns);
    for d in [root.parent().unwrap(), root.as_path()] {
        let md = std::fs::metadata(d).unwrap();
        assert_eq!(
            (md.uid(), md.mode() & 0o777),
            (euid, 0o700),
            "{}",
            d.display()
        );
    }
    // The node and service files are in it, not in the shared /tmp/iceoryx2.
    let files = arm_files(&arm);
    assert!(files.iter().any(|f| f.starts_with(&root)), "{files:?}");
    assert!(
        !files.iter().any(|f| f.starts_with("/tmp/iceoryx2")),
        "{files:?}"
    );
    // iceoryx2 makes the domain's node counter world-writable; pbt-ipc takes that back.
    let counter: Vec<_> = files
        .iter()
        .filter(|f| f.to_string_lossy().ends_with(".global_mgmt"))
        .collect();
    assert_eq!(counter.len(), 1, "{files:?}");
    let mode = std::fs::metadata(counter[0]).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600, "{}", counter[0].display());
    drop(_p);
    drop(node);
    assert_no_files(&arm);
    assert!(
        !root.exists(),
        "the empty root is removed with the arm's last node"
    );
}

#[test]
fn a_root_open_to_others_is_refused_with_its_path() {
    use std::os::unix::fs::PermissionsExt;
    let base = std::env::temp_dir().join(format!("pbt-open-root-{}", std::process::id()));
    std::fs::create_dir_all(&base).unwrap();
    std::fs::set_permissions(&base, std::fs::Permissions::from_mode(0o777)).unwrap();
    let out = std::process::Command::new(common::pbt_command())
        .args(["topics", "--namespace", "openroot"])
        .env("PBT_IPC_ROOT", &base)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("unsafe iceoryx2 root")
            && err.contains(&base.display().to_string())
            && err.contains("0777"),
        "{err}"
    );
    // Made private, the same root is used.
    std::fs::set_permissions(&base, std::fs::Permissions::from_mode(0o700)).unwrap();
    let out = std::process::Command::new(common::pbt_command())
        .args(["topics", "--namespace", "openroot"])
        .env("PBT_IPC_ROOT", &base)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&base);
}
