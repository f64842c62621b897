//! The executor as a real process against a module simulated in the test (its states published
//! on real shared memory): a trajectory counts as done only when the measured state reaches the
//! goal, fails with the reason when it does not, its clock stops while a module holds by itself
//! (e-stop), and waits for a module that lags behind.

use pbt_ipc::{Node, Publisher, Subscriber};
use pbt_msgs::{
    fault, Clutch, Event, ModuleCommand, ModuleState, Namespace, TrajectorySegment,
    CODE_TRAJECTORY_DONE, CODE_TRAJECTORY_FAILED, MODE_PRISMATIC,
};
use pbt_test_support::{namespace, root, shm_files, WATCHDOG};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

struct Planner(Child);

impl Planner {
    /// An orderly stop (SIGTERM), so that the planner's node leaves nothing in shared memory.
    fn stop(&mut self) {
        let _ = Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        let _ = self.0.wait();
    }
}

impl Drop for Planner {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

struct Rig {
    ns: String,
    _node: Node,
    state: Publisher<ModuleState>,
    commands: Subscriber<ModuleCommand>,
    events: Subscriber<Event>,
    trajectory: Publisher<TrajectorySegment>,
    _planner: Planner,
}

impl Rig {
    fn start(tag: &str, settle_s: f64) -> Rig {
        let ns = Namespace::new(&namespace(tag)).unwrap();
        let node = Node::new(&ns, "test-module").unwrap();
        let state = node.publisher(&ns.module_state(1).unwrap()).unwrap();
        let commands = node.subscriber(&ns.module_command(1).unwrap()).unwrap();
        let events = node.subscriber(&ns.events()).unwrap();
        let trajectory = node.publisher(&ns.trajectory()).unwrap();
        let config = root().join("configs/single_large.toml");
        let planner = Command::new(env!("CARGO_BIN_EXE_pbt-planner-node"))
            .arg("--config")
            .arg(&config)
            .args(["--namespace", ns.arm(), "--goal-tolerance-rad", "0.02"])
            .args(["--settle-timeout-s", &settle_s.to_string()])
            .spawn()
            .expect("start pbt-planner-node");
        Rig {
            ns: ns.arm().to_string(),
            _node: node,
            state,
            commands,
            events,
            trajectory,
            _planner: Planner(planner),
        }
    }

    fn publish_state(&self, theta: f64, flags: u32) {
        let s = ModuleState {
            module: 1,
            mode: MODE_PRISMATIC,
            clutch: Clutch::Released as u8,
            theta_rad: theta,
            fault_flags: flags,
            ..ModuleState::default()
        };
        self.state.publish(&s).unwrap();
    }

    /// A 0.2 s move of θ from `from` to `to` (φ stays 0), trajectory `id`.
    fn send_move(&self, id: u64, from: f64, to: f64) {
        let mut seg = TrajectorySegment {
            trajectory_id: id,
            segment_index: 0,
            segment_count: 1,
            n_joints: 2,
            modes: 0,
            duration_ns: 200_000_000,
            ..TrajectorySegment::default()
        };
        seg.q_start[1] = from;
        seg.q_end[1] = to;
        self.trajectory.publish(&seg).unwrap();
    }

    /// Runs the simulated module in 2 ms steps for at most `until`: `theta(last commanded θ)`
    /// is what it measures.
    /// Returns the outcome event of trajectory `id` if one came, and the commanded θs seen.
    fn run(
        &self,
        id: u64,
        until: Duration,
        flags: u32,
        mut theta: impl FnMut(Option<f64>) -> f64,
    ) -> (Option<Event>, Vec<f64>) {
        let end = Instant::now() + until;
        let mut last_cmd = None;
        let mut seen = Vec::new();
        while Instant::now() < end {
            while let Some(c) = self.commands.next().unwrap() {
                last_cmd = Some(c.value().theta_rad);
                seen.push(c.value().theta_rad);
            }
            self.publish_state(theta(last_cmd), flags);
            while let Some(e) = self.events.next().unwrap() {
                let e = *e.value();
                if e.value == id as i64
                    && (e.code == CODE_TRAJECTORY_DONE || e.code == CODE_TRAJECTORY_FAILED)
                {
                    return (Some(e), seen);
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        (None, seen)
    }

    /// Stops the planner in order, closes the test's own ports and checks that the arm left
    /// nothing in shared memory.
    fn finish(self) {
        let Rig {
            ns,
            _node,
            state,
            commands,
            events,
            trajectory,
            mut _planner,
        } = self;
        _planner.stop();
        drop((state, commands, events, trajectory, _node));
        let left = shm_files(&ns);
        assert!(left.is_empty(), "left in shared memory: {left:?}");
    }

    /// Publishes states until the planner's executor commands the module.
    fn wait_for_planner(&self) {
        let end = Instant::now() + WATCHDOG;
        while self.commands.next().unwrap().is_none() {
            assert!(
                Instant::now() < end,
                "the planner never commanded the module"
            );
            self.publish_state(0.5, 0);
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

#[test]
fn a_move_is_done_only_when_the_measured_state_reaches_the_goal() {
    let rig = Rig::start("exec-done", 30.0);
    rig.wait_for_planner();
    rig.send_move(7, 0.5, 0.8);
    // The module follows its commands one cycle late: it reaches the goal.
    let (e, _) = rig.run(7, WATCHDOG, 0, |cmd| cmd.unwrap_or(0.5));
    let e = e.expect("an outcome");
    assert_eq!(e.code, CODE_TRAJECTORY_DONE, "{}", e.text.as_str());
    // "done 7: max X rms Y goal Z mrad, held N ms": the RMS tracking error is at most the max.
    let text = e.text.as_str();
    let number_after = |key: &str| -> f64 {
        text.split(key)
            .nth(1)
            .and_then(|t| t.split_whitespace().next())
            .and_then(|t| t.parse().ok())
            .unwrap_or_else(|| panic!("no `{key}` in {text}"))
    };
    let (max, rms, goal) = (
        number_after("max "),
        number_after("rms "),
        number_after("goal "),
    );
    assert!(rms > 0.0 && rms <= max, "{text}");
    assert!(goal >= 0.0, "{text}");
    rig.finish();
}

#[test]
fn a_move_that_does_not_arrive_fails_with_the_reason() {
    let rig = Rig::start("exec-stuck", 0.5);
    rig.wait_for_planner();
    rig.send_move(8, 0.5, 0.8);
    // The module follows but sticks at 0.775, inside the lag bound (0.03 rad; the clock slows but
    // runs) of the end: the trajectory's time runs out, and the goal is 0.025 rad away (tolerance
    // 0.02).
    let (e, _) = rig.run(8, WATCHDOG, 0, |c| c.unwrap_or(0.5).min(0.775));
    let e = e.expect("an outcome");
    assert_eq!(e.code, CODE_TRAJECTORY_FAILED, "{}", e.text.as_str());
    assert!(
        e.text.as_str().contains("goal not reached"),
        "{}",
        e.text.as_str()
    );
    rig.finish();
}

#[test]
fn the_trajectory_clock_stops_while_a_module_is_e_stopped() {
    let rig = Rig::start("exec-estop", 30.0);
    rig.wait_for_planner();
    // The module is e-stopped before the move arrives (so the executor never saw it free).
    let _ = rig.run(0, Duration::from_millis(100), fault::ESTOP, |_| 0.5);
    rig.send_move(9, 0.5, 0.8);
    // E-stopped for 1 s (five times the move's duration): no outcome, and the commanded θ stays
    // at the start (a running clock would have reached 0.8).
    let (e, seen) = rig.run(9, Duration::from_secs(1), fault::ESTOP, |_| 0.5);
    assert!(e.is_none(), "{:?}", e.map(|e| e.text.as_str().to_string()));
    assert!(!seen.is_empty());
    assert!(
        seen.iter().all(|t| (t - 0.5).abs() < 1e-6),
        "commands moved during the e-stop: {:?}",
        &seen[..seen.len().min(10)]
    );
    // After the reset the move goes on from where it paused and completes.
    let (e, _) = rig.run(9, WATCHDOG, 0, |cmd| cmd.unwrap_or(0.5));
    assert_eq!(e.expect("an outcome").code, CODE_TRAJECTORY_DONE);
    rig.finish();
}

#[test]
fn after_an_e_stop_the_move_resumes_from_the_measured_state() {
    let rig = Rig::start("exec-resume", 30.0);
    rig.wait_for_planner();
    rig.send_move(11, 0.5, 0.8);
    // Free until it is under way (20 ms at a time, however slow the machine): the module
    // follows its commands.
    let start = std::time::Instant::now();
    let mut last = 0.5;
    while last <= 0.52 && start.elapsed() < WATCHDOG {
        let (_, seen) = rig.run(11, Duration::from_millis(20), 0, |c| c.unwrap_or(last));
        last = seen.last().copied().unwrap_or(last);
    }
    assert!(last > 0.52 && last < 0.79, "mid-move: {last}");
    // E-stop: the module holds 0.05 rad short of its last command.
    let held = last - 0.05;
    let _ = rig.run(11, Duration::from_millis(300), fault::ESTOP, |_| held);
    // After the reset the module stays where it held until a command starts there: the
    // executor must resume from the measured state (a step back to the paused setpoint would
    // never be followed, and the move would not finish in time).
    let mut following = false;
    let (e, seen) = rig.run(11, Duration::from_secs(5), 0, |c| match c {
        Some(c) if following || (c - held).abs() < 0.01 => {
            following = true;
            c
        }
        _ => held,
    });
    assert!(
        seen.iter().any(|c| (c - held).abs() < 0.01),
        "no command near the held θ {held}: {:?}",
        &seen[..seen.len().min(10)]
    );
    assert_eq!(
        e.map(|e| e.code),
        Some(CODE_TRAJECTORY_DONE),
        "the resumed move completes"
    );
    rig.finish();
}

#[test]
fn the_clock_waits_for_a_module_that_lags_behind() {
    let rig = Rig::start("exec-lag", 30.0);
    rig.wait_for_planner();
    rig.send_move(12, 0.5, 0.8);
    // The module moves at most 0.5 rad/s toward its command (the move's quintic peaks at
    // 1.875 × 0.3 rad / 0.2 s = 2.8 rad/s): a clock that ran on would command 0.8 while the
    // module is still near 0.6. The executor's bound is 0.03 rad; one 1 ms cycle of the
    // quintic is at most 2.8 mrad, and the state is up to 2 ms old.
    let mut theta = 0.5_f64;
    let mut last = Instant::now();
    let mut lead = 0.0_f64;
    let (e, seen) = rig.run(12, WATCHDOG, 0, |cmd| {
        let dt = last.elapsed().as_secs_f64();
        last = Instant::now();
        if let Some(c) = cmd {
            lead = lead.max(c - theta);
            theta += (c - theta).clamp(-0.5 * dt, 0.5 * dt);
        }
        theta
    });
    let e = e.expect("an outcome");
    assert_eq!(e.code, CODE_TRAJECTORY_DONE, "{}", e.text.as_str());
    assert!(seen.len() > 100, "{} commands", seen.len());
    assert!(
        lead < 0.03 + 0.01,
        "the setpoint ran {lead:.4} rad ahead of the module"
    );
    // 0.27 rad (to within the bound of the end) at 0.5 rad/s take 0.54 s, 0.34 s longer than the
    // move: the clock was held (cycles the planner missed under load are not counted).
    let held: f64 = e
        .text
        .as_str()
        .split("held ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("{}", e.text.as_str()));
    assert!(held > 100.0, "{}", e.text.as_str());
    rig.finish();
}

#[test]
fn a_module_that_stops_following_fails_the_move_with_the_joint() {
    let rig = Rig::start("exec-lag-stuck", 0.5);
    rig.wait_for_planner();
    rig.send_move(13, 0.5, 0.8);
    // The module follows until 0.6 and sticks there: the clock waits 0.5 s, then the move
    // fails naming the joint (θ is joint 1) instead of waiting for ever.
    let (e, _) = rig.run(13, WATCHDOG, 0, |c| c.unwrap_or(0.5).min(0.6));
    let e = e.expect("an outcome");
    assert_eq!(e.code, CODE_TRAJECTORY_FAILED, "{}", e.text.as_str());
    assert!(
        e.text.as_str().contains("stopped following: joint 1"),
        "{}",
        e.text.as_str()
    );
    rig.finish();
}
