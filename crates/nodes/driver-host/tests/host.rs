//! The driver host as a real process, driven by a test client over pbt-ipc.

mod support;

use std::time::Duration;

use pbt_ipc::driver::{request, request_reset, request_swap, RequestError};
use pbt_msgs::{
    fault, Clutch, Event, EventKind, MODE_BENDING, MODE_PRISMATIC, MODE_REQUEST_BENDING,
};
use pbt_msgs::{DriverRequest, REQUEST_STATUS};
use support::*;

fn status(h: &Host) -> pbt_msgs::DriverReply {
    request(
        &h.ns,
        1,
        &DriverRequest {
            kind: REQUEST_STATUS,
            ..DriverRequest::default()
        },
        WAIT,
    )
    .expect("status")
}

#[test]
fn follows_a_commanded_trajectory() {
    let mut h = Host::start("trajectory", &[]);
    let s0 = h.latest();
    assert!((s0.theta_rad - 0.6).abs() < 0.02, "starts at q0: {s0:?}");
    assert_eq!(s0.mode, MODE_PRISMATIC);
    let mut worst: f64 = 0.0;
    let mut last_seq = 0;
    let traj = |t: f64| {
        let s = (t / 1.5).min(1.0);
        (0.3 * s, 0.6 - 0.3 * s)
    };
    h.stream(Duration::from_millis(1500), 0, traj, |s, sp| {
        assert!(s.header.sequence > last_seq, "state sequence goes forward");
        last_seq = s.header.sequence;
        worst = worst.max((s.theta_rad - sp.1).abs());
    });
    let end = h.wait_for("the end of the trajectory", |s| {
        (s.theta_rad - 0.3).abs() < 0.01 && (s.phi_rad - 0.3).abs() < 0.01
    });
    assert_eq!(end.n_motors, 5);
    assert!(
        (end.motors[1].position_rad - end.motors[2].position_rad).abs() < 1e-6,
        "pair in sync"
    );
    assert!(worst < 0.1, "tracking error {worst} rad");
    eprintln!("largest tracking error {worst:.4} rad");
}

#[test]
fn interlock_refuses_an_early_clutch_switch() {
    let mut h = Host::start("interlock", &[]);
    h.send(0.0, 0.6, MODE_REQUEST_BENDING);
    let s = h.wait_for("the refusal", |s| s.fault_flags & fault::CLUTCH != 0);
    assert!(
        s.fault_text.as_str().contains("refused"),
        "{}",
        s.fault_text
    );
    assert_eq!(s.mode, MODE_PRISMATIC);
    assert_eq!(s.clutch(), Clutch::Released);
    // Stretch to θ = 0 first, then the switch goes through.
    h.stream(Duration::from_millis(1500), 0, |_| (0.0, 0.0), |_, _| {});
    h.wait_for("θ at 0 and at rest", |s| {
        s.theta_rad.abs() < 0.005 && s.theta_rate_rad_s.abs() < 0.02
    });
    h.stream(
        Duration::from_millis(300),
        MODE_REQUEST_BENDING,
        |_| (0.0, 0.0),
        |_, _| {},
    );
    let s = h.wait_for("bending mode", |s| s.mode == MODE_BENDING);
    assert_eq!(s.clutch(), Clutch::Engaged);
    // Now it bends.
    h.stream(
        Duration::from_millis(1200),
        0,
        |t| (0.0, -0.4 * (t / 0.8).min(1.0)),
        |_, _| {},
    );
    h.wait_for("θ = -0.4 in B", |s| (s.theta_rad + 0.4).abs() < 0.02);
}

#[test]
fn watchdog_holds_on_stale_commands() {
    let mut h = Host::start("watchdog", &["--watchdog-ms", "100"]);
    h.stream(
        Duration::from_millis(800),
        0,
        |t| (0.0, 0.6 - 0.2 * (t / 0.5).min(1.0)),
        |_, _| {},
    );
    // The client goes silent.
    let s = h.wait_for("the watchdog", |s| s.fault_flags & fault::COMMAND_LATE != 0);
    assert!(
        s.fault_text.as_str().contains("watchdog"),
        "{}",
        s.fault_text
    );
    let held = s.theta_rad;
    std::thread::sleep(Duration::from_millis(500));
    let later = h.latest();
    assert!(
        (later.theta_rad - held).abs() < 0.01,
        "drifted from {held} to {}",
        later.theta_rad
    );
    assert!(later.fault_flags & fault::COMMAND_LATE != 0);
    // Fresh commands clear it.
    h.stream(Duration::from_millis(200), 0, |_| (0.0, 0.4), |_, _| {});
    h.wait_for("the watchdog to clear", |s| {
        s.fault_flags & fault::COMMAND_LATE == 0
    });
}

#[test]
fn latched_estop_holds_until_reset() {
    let mut h = Host::start("estop", &[]);
    h.stream(Duration::from_millis(300), 0, |_| (0.0, 0.6), |_, _| {});
    h.events
        .publish(&Event::new(EventKind::EStop, "test", "button"))
        .unwrap();
    let s = h.wait_for("the e-stop", |s| s.fault_flags & fault::ESTOP != 0);
    let held = s.theta_rad;
    // Commands keep coming and are ignored.
    h.stream(Duration::from_millis(600), 0, |_| (0.0, 0.2), |_, _| {});
    let s = h.latest();
    assert!(
        (s.theta_rad - held).abs() < 0.01 && s.fault_flags & fault::ESTOP != 0,
        "{s:?}"
    );
    // Anyone may stop the arm, but an event on the shared topic does not release it: only a
    // reset through the driver service does.
    h.events
        .publish(&Event::new(EventKind::EStopCleared, "test", "not a reset"))
        .unwrap();
    h.stream(Duration::from_millis(300), 0, |_| (0.0, 0.2), |_, _| {});
    let s = h.latest();
    assert!(
        (s.theta_rad - held).abs() < 0.01 && s.fault_flags & fault::ESTOP != 0,
        "released by an event: {s:?}"
    );
    request_reset(&h.ns, 1, WAIT).expect("reset");
    h.stream(Duration::from_millis(1500), 0, |_| (0.0, 0.2), |_, _| {});
    h.wait_for("motion after the reset", |s| {
        (s.theta_rad - 0.2).abs() < 0.02 && s.fault_flags & fault::ESTOP == 0
    });
}

#[test]
fn swap_under_way_keeps_sequences_and_commands() {
    let mut h = Host::start("swap", &[]);
    let template = lib("template");
    let ns = h.ns.clone();
    let swapper = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        request_swap(&ns, 1, &template, WAIT)
    });
    let mut seqs = Vec::new();
    let mut thetas = Vec::new();
    let sent = h.stream(
        Duration::from_millis(1200),
        0,
        |t| (0.1 * t, 0.6 - 0.1 * t),
        |s, _| {
            seqs.push(s.header.sequence);
            thetas.push(s.theta_rad);
        },
    );
    let reply = swapper.join().unwrap().expect("swap accepted");
    assert_eq!(reply.plugin.as_str(), "template");
    eprintln!(
        "swap: {} µs in the loop, prepared in {:.2} ms",
        reply.switch_ns / 1000,
        reply.prepare_ns as f64 / 1e6
    );
    // One publisher, strictly increasing sequence numbers across the swap.
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "state sequence not monotonic"
    );
    let stats = h.state.stats();
    assert_eq!(stats.publishers_seen, 1, "{stats:?}");
    assert_eq!(stats.restarts, 0, "{stats:?}");
    // No jump in the motion.
    let jump = thetas
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    assert!(jump < 0.01, "θ jumped by {jump} rad");
    // Every command arrived, none lost in a gap.
    let st = status(&h);
    assert_eq!(st.plugin.as_str(), "template");
    assert_eq!(st.commands_missed, 0);
    assert_eq!(st.commands, sent, "host received every command");
}

#[test]
fn broken_plugins_are_refused_while_the_arm_holds() {
    let mut h = Host::start("broken", &[]);
    h.stream(Duration::from_millis(300), 0, |_| (0.1, 0.5), |_, _| {});
    let before = h.wait_for("the hold position", |s| (s.theta_rad - 0.5).abs() < 0.02);
    for (name, expect) in [
        ("testing-wrong-abi", "ABI version 999"),
        ("testing-missing-symbol", "pbt_driver_vtable"),
        ("testing-panic-configure", "deliberate panic in configure"),
        ("testing-panic-write", "deliberate panic in write"),
    ] {
        match request_swap(&h.ns, 1, &lib(name), WAIT) {
            Err(RequestError::Refused { message, .. }) => {
                assert!(message.contains(expect), "{name}: {message}")
            }
            other => panic!("{name}: expected a refusal, got {other:?}"),
        }
        let s = h.latest();
        assert!(
            (s.theta_rad - before.theta_rad).abs() < 0.01,
            "{name}: arm moved: {s:?}"
        );
    }
    let st = status(&h);
    assert_eq!(st.plugin.as_str(), "sim", "the sim kept driving");
    assert_eq!(st.swaps, 0);
}

#[test]
fn watch_swaps_when_the_plugin_file_changes() {
    let dir = std::env::temp_dir().join(format!("pbt-driver-watch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("libpbt_plugin_dev.so");
    std::fs::copy(lib("template"), &file).unwrap();
    // Plugins load from the build's own directories and those the arm config allows.
    let allow = format!("plugin_dirs = [{:?}]", dir.display().to_string());
    let mut h = Host::start_arm("watch", &file, &["--watch"], &allow);
    assert_eq!(status(&h).plugin.as_str(), "template");
    // A "rebuild": new content at the same path (a new file, as cargo writes it).
    let tmp = dir.join("next.so");
    std::fs::copy(lib("sim"), &tmp).unwrap();
    std::fs::rename(&tmp, &file).unwrap();
    let t0 = std::time::Instant::now();
    while status(&h).plugin.as_str() != "sim" {
        assert!(
            t0.elapsed() < WAIT,
            "no swap after the file changed\n{}",
            h.log()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = h.latest();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plugins_outside_the_allowed_directories_are_refused_while_the_arm_runs() {
    let dir = std::env::temp_dir().join(format!("pbt-driver-elsewhere-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let stray = dir.join("libpbt_plugin_template.so");
    std::fs::copy(lib("template"), &stray).unwrap();
    let mut h = Host::start("allow_list", &[]);
    h.stream(Duration::from_millis(200), 0, |_| (0.0, 0.5), |_, _| {});
    let e = request_swap(&h.ns, 1, &stray, WAIT).unwrap_err();
    match e {
        RequestError::Refused { message, .. } => {
            assert!(message.contains("allowed"), "{message}")
        }
        other => panic!("{other}"),
    }
    assert_eq!(
        status(&h).plugin.as_str(),
        "sim",
        "the running plugin keeps the arm"
    );
    h.stream(Duration::from_millis(1000), 0, |_| (0.0, 0.7), |_, _| {});
    h.wait_for("still following", |s| (s.theta_rad - 0.7).abs() < 0.01);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn swaps_and_watch_are_refused_where_the_config_turns_them_off() {
    let arm = "[driver]\nplugin = \"sim\"\nswaps = false\n";
    let mut h = Host::start_arm("no_swaps", &lib("sim"), &[], arm);
    let e = request_swap(&h.ns, 1, &lib("template"), WAIT).unwrap_err();
    match e {
        RequestError::Refused { message, .. } => {
            assert!(message.contains("swaps are off"), "{message}")
        }
        other => panic!("{other}"),
    }
    assert_eq!(status(&h).plugin.as_str(), "sim");
    let _ = h.latest();
    drop(h);
    // `--watch` on such a module: the host refuses to start, saying why.
    let dir = std::env::temp_dir().join(format!("pbt-driver-nowatch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("arm.toml");
    std::fs::write(&config, format!("units = [{{ size = \"large\" }}]\n{arm}")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_pbt-driver-host"))
        .args([
            "--config",
            config.to_str().unwrap(),
            "--module",
            "1",
            "--watch",
        ])
        .args(["--namespace", &format!("t{}-nowatch", std::process::id())])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--watch refused"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A second command publisher for module 1 (another tool on the same arm).
fn second_source(h: &Host) -> (pbt_ipc::Node, pbt_ipc::Publisher<pbt_msgs::ModuleCommand>) {
    let node = pbt_ipc::Node::with_options(
        &h.ns,
        "second-source",
        pbt_ipc::NodeOptions {
            handle_signals: false,
            cleanup_dead_nodes: false,
        },
    )
    .unwrap();
    let p = node.publisher(&h.ns.module_command(1).unwrap()).unwrap();
    (node, p)
}

fn position(theta: f64) -> pbt_msgs::ModuleCommand {
    pbt_msgs::ModuleCommand {
        module: 1,
        control: pbt_msgs::Control::Position as u8,
        theta_rad: theta,
        ..pbt_msgs::ModuleCommand::default()
    }
}

#[test]
fn one_command_source_at_a_time_until_it_is_gone_or_released() {
    let mut h = Host::start("source_lock", &[]);
    // Source A (the rig's publisher) drives to 0.6; B sends 0.2 in between and is refused.
    h.stream(Duration::from_millis(200), 0, |_| (0.0, 0.6), |_, _| {});
    let (node_b, b) = second_source(&h);
    let mut dropped_seen = false;
    for _ in 0..3 {
        h.stream(
            Duration::from_millis(200),
            0,
            |_| {
                let _ = b.publish(&position(0.2));
                (0.0, 0.6)
            },
            |s, _| dropped_seen |= s.fault_flags & fault::COMMAND_DROPPED != 0,
        );
    }
    let s = h.latest();
    assert!((s.theta_rad - 0.6).abs() < 0.01, "B moved the arm: {s:?}");
    assert!(dropped_seen, "no state showed the dropped commands");
    assert!(
        h.log().contains("command dropped: from source"),
        "{}",
        h.log()
    );
    // An explicit hand-over: after the release, B (now alone) takes over.
    pbt_ipc::driver::request_release(&h.ns, 1, WAIT).expect("release");
    for _ in 0..1500 {
        b.publish(&position(0.2)).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    h.wait_for("B driving after the release", |s| {
        (s.theta_rad - 0.2).abs() < 0.01
    });
    // B's process goes away: A takes over without a release.
    drop(b);
    drop(node_b);
    h.stream(Duration::from_millis(1500), 0, |_| (0.0, 0.5), |_, _| {});
    h.wait_for("A driving once B is gone", |s| {
        (s.theta_rad - 0.5).abs() < 0.01
    });
    assert!(h.log().contains("is gone: following"), "{}", h.log());
}

#[test]
fn a_host_started_estopped_holds_until_reset() {
    let mut h = Host::start("start_estopped", &["--start-estopped"]);
    let s = h.latest();
    assert_ne!(s.fault_flags & fault::ESTOP, 0, "{s:?}");
    h.stream(Duration::from_millis(300), 0, |_| (0.0, 0.3), |_, _| {});
    let s = h.latest();
    assert!(
        (s.theta_rad - 0.6).abs() < 0.01,
        "moved while latched: {s:?}"
    );
    request_reset(&h.ns, 1, WAIT).expect("reset");
    h.stream(Duration::from_millis(1500), 0, |_| (0.0, 0.3), |_, _| {});
    h.wait_for("motion after the reset", |s| {
        (s.theta_rad - 0.3).abs() < 0.01
    });
}

#[test]
fn a_driver_fault_latches_a_hold_until_reset() {
    // The plugin fails its 300th read once and works again after it.
    let mut h = Host::start_with("transient", &lib("testing-transient-fault"), &[]);
    h.stream(Duration::from_millis(600), 0, |_| (0.0, 0.6), |_, _| {});
    let faulted = h.wait_for("the driver fault", |s| s.fault_flags & fault::DRIVER != 0);
    assert!(
        faulted.fault_text.as_str().contains("read failed"),
        "{:?}",
        faulted.fault_text.as_str()
    );
    // The plugin works again, but the module holds: a new goal is not followed.
    h.stream(Duration::from_millis(400), 0, |_| (0.0, 0.9), |_, _| {});
    let s = h.latest();
    assert!(
        (s.theta_rad - 0.6).abs() < 0.01,
        "moved while faulted: {s:?}"
    );
    assert_ne!(s.fault_flags & fault::DRIVER, 0, "the fault stays latched");
    // The reset does not recover the failed instance inside the 1 kHz loop: a fresh one is
    // prepared on the loader thread and takes over at a cycle boundary.
    let r = request_reset(&h.ns, 1, WAIT).expect("reset");
    assert!(
        r.ok == 1
            && r.message
                .as_str()
                .starts_with("reset: swapped to testing-transient-fault"),
        "{:?}",
        r.message.as_str()
    );
    assert!(
        h.log().contains("reset: starting a fresh instance"),
        "{}",
        h.log()
    );
    h.stream(Duration::from_millis(400), 0, |_| (0.0, 0.9), |_, _| {});
    let s = h.wait_for("following after the reset", |s| {
        (s.theta_rad - 0.9).abs() < 0.01
    });
    assert_eq!(s.fault_flags & fault::DRIVER, 0);
}

#[test]
fn a_restarted_host_resumes_at_the_state_it_is_given() {
    // The launcher passes the module's last state; the simulator continues from it, not q0.
    let mut h = Host::start("resume_from", &["--resume-from", "0.3,1.1,P"]);
    let s = h.latest();
    assert!(
        (s.phi_rad - 0.3).abs() < 1e-3 && (s.theta_rad - 1.1).abs() < 1e-3,
        "{s:?}"
    );
    assert!(
        h.log().contains("resuming from its last state"),
        "{}",
        h.log()
    );
}
