//! Lockstep runs: every stage of a tick reads what the stages before it published in the same
//! tick, whatever the load; a participant that leaves holds the clock until it is back.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread;
use std::time::Duration;

use common::{assert_no_files, unique_arm};
use pbt_ipc::lockstep::{Coordinator, Participant, Stages, Wait};
use pbt_ipc::{CycleOptions, Flow, Node, NodeOptions};
use pbt_msgs::{ModuleState, Namespace};

fn quiet_node(ns: &Namespace, name: &str) -> Node {
    let opts = NodeOptions {
        handle_signals: false,
        ..NodeOptions::default()
    };
    Node::with_options(ns, name, opts).unwrap()
}

const TICKS: u64 = 400;

#[test]
fn each_stage_reads_the_stages_before_it_of_the_same_tick_under_load() {
    let arm = unique_arm("lockstep-order");
    let ns = Namespace::new(&arm).unwrap();
    let coordinator_node = quiet_node(&ns, "world");
    let expected: Vec<String> = ["first", "second", "beside", "third"]
        .map(String::from)
        .into();
    let mut coordinator = Coordinator::new(&coordinator_node, &expected).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    // Two busy threads: the participants are preempted at random points of their turns.
    let busy: Vec<_> = (0..2)
        .map(|_| {
            let stop = stop.clone();
            thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_add(1));
                }
            })
        })
        .collect();
    // Stage 1 (a cycle loop): publishes module 1's φ = tick.
    let ns1 = ns.clone();
    let first = thread::spawn(move || {
        let node = quiet_node(&ns1, "first");
        node.set_lockstep(1);
        let out = node.publisher(&ns1.module_state(1).unwrap()).unwrap();
        let mut opts = CycleOptions::new(Duration::from_millis(1));
        opts.max_cycles = Some(TICKS);
        node.run_cycle(&opts, |c| {
            out.publish(&ModuleState {
                phi_rad: c.index as f64,
                ..ModuleState::default()
            })?;
            Ok::<_, pbt_ipc::SendError>(Flow::Continue)
        })
        .unwrap();
    });
    // Stage 2 (a sample loop): module 2's φ = module 1's φ + 0.5.
    let ns2 = ns.clone();
    let second = thread::spawn(move || {
        let node = quiet_node(&ns2, "second");
        node.set_lockstep(2);
        let input = node
            .waking_subscriber(&ns2.module_state(1).unwrap())
            .unwrap();
        let out = node.publisher(&ns2.module_state(2).unwrap()).unwrap();
        let triggers = [node
            .waking_subscriber(&ns2.module_state(1).unwrap())
            .unwrap()];
        let mut turns = 0;
        let _ = pbt_ipc::arm::run_on_samples::<_, pbt_ipc::arm::SampleLoopError>(
            &node,
            &triggers,
            Duration::from_millis(100),
            || {
                turns += 1;
                if turns == TICKS {
                    node.request_shutdown();
                }
                if let Some(v) = input.latest_value().unwrap() {
                    out.publish(&ModuleState {
                        phi_rad: v.phi_rad + 0.5,
                        ..ModuleState::default()
                    })?;
                }
                Ok(true)
            },
        );
    });
    // Stage 2 too, beside `second` (as the dynamics process beside the kinematics): module 3's
    // φ = module 1's φ + 0.25.
    let ns2b = ns.clone();
    let beside = thread::spawn(move || {
        let node = quiet_node(&ns2b, "beside");
        let input = node.subscriber(&ns2b.module_state(1).unwrap()).unwrap();
        let out = node.publisher(&ns2b.module_state(3).unwrap()).unwrap();
        let mut turns = Participant::join(&node, 2).unwrap();
        for _ in 0..TICKS {
            match turns.wait_turn(&node, Duration::from_secs(10)).unwrap() {
                Wait::Turn(t) => {
                    if let Some(v) = input.latest_value().unwrap() {
                        out.publish(&ModuleState {
                            phi_rad: v.phi_rad + 0.25,
                            ..ModuleState::default()
                        })
                        .unwrap();
                    }
                    turns.done(t.tick).unwrap();
                }
                other => panic!("no turn: {other:?}"),
            }
        }
    });
    // Stage 3 (a participant of its own): what it saw of modules 2 and 3 at each turn.
    let ns3 = ns.clone();
    let (tx, rx) = mpsc::channel();
    let third = thread::spawn(move || {
        let node = quiet_node(&ns3, "third");
        let input = node.subscriber(&ns3.module_state(2).unwrap()).unwrap();
        let input_b = node.subscriber(&ns3.module_state(3).unwrap()).unwrap();
        let mut turns = Participant::join(&node, 3).unwrap();
        let mut seen = Vec::new();
        while seen.len() < TICKS as usize {
            match turns.wait_turn(&node, Duration::from_secs(10)).unwrap() {
                Wait::Turn(t) => {
                    let v = input.latest_value().unwrap().map(|v| v.phi_rad);
                    let b = input_b.latest_value().unwrap().map(|v| v.phi_rad);
                    seen.push((t.tick, t.sim_time_ns, v, b));
                    // The process clock reads the turn's time.
                    assert_eq!(pbt_msgs::monotonic_ns(), t.sim_time_ns.max(1));
                    turns.done(t.tick).unwrap();
                }
                other => panic!("no turn: {other:?}"),
            }
        }
        tx.send(seen).unwrap();
        // Leaving holds the clock.
    });
    let mut notices = Vec::new();
    let mut notice = |t: String| notices.push(t);
    while !coordinator.missing().is_empty() {
        coordinator.poll(&mut notice).unwrap();
        coordinator.wait(Duration::from_millis(5)).unwrap();
    }
    let mut idle = || Ok(());
    let mut tick = 0;
    let mut held = 0;
    while tick < TICKS + 50 && held == 0 {
        coordinator.poll(&mut notice).unwrap();
        if coordinator.holding() {
            held = tick;
            break;
        }
        tick += 1;
        let t_ns = 1_000_000_000 + tick * 1_000_000;
        match coordinator
            .run_stages(&coordinator_node, tick, t_ns, &mut idle, &mut notice)
            .unwrap()
        {
            Stages::Done => {}
            other => panic!("tick {tick}: {other:?}"),
        }
    }
    let seen = rx.recv_timeout(Duration::from_secs(30)).unwrap();
    third.join().unwrap();
    first.join().unwrap();
    // Every turn of stage 3 saw both stage-2 values of its own tick: φ = tick + 0.5 and + 0.25.
    assert_eq!(seen.len(), TICKS as usize);
    for (i, (t, ns, v, b)) in seen.iter().enumerate() {
        assert_eq!(*t, i as u64 + 1);
        assert_eq!(*ns, 1_000_000_000 + t * 1_000_000);
        assert_eq!(*v, Some(*t as f64 + 0.5), "tick {t}");
        assert_eq!(*b, Some(*t as f64 + 0.25), "tick {t}");
    }
    // Stage 1 ran its 400 cycles and left: the clock held at the next tick (the others' turns
    // of tick 400 had been given).
    let end = (0..200)
        .find_map(|_| {
            coordinator.poll(&mut notice).unwrap();
            if coordinator.holding() {
                Some(())
            } else {
                coordinator.wait(Duration::from_millis(10)).unwrap();
                None
            }
        })
        .is_some();
    assert!(end, "{notices:?}");
    assert_eq!(held, TICKS, "{notices:?}");
    assert!(
        notices
            .iter()
            .any(|n| n.contains("left at tick") && n.contains("the clock holds")),
        "{notices:?}"
    );
    second.join().unwrap();
    beside.join().unwrap();
    stop.store(true, Ordering::Relaxed);
    for b in busy {
        b.join().unwrap();
    }
    drop(coordinator);
    drop(coordinator_node);
    assert_no_files(&arm);
}

/// A join repeated by the same participant (it had seen no turn yet) that is read after the
/// first tick began is not a restart; the first join of a new publisher under the same name is.
#[test]
fn a_repeated_join_is_not_a_restart_but_a_new_process_is() {
    use pbt_msgs::{FixedStr, LockstepDone, LockstepReport};
    let arm = unique_arm("lockstep-rejoin");
    let ns = Namespace::new(&arm).unwrap();
    let world = quiet_node(&ns, "world");
    let mut coordinator = Coordinator::new(&world, &["kinematics".to_string()]).unwrap();
    let report = |report: LockstepReport, tick: u64| LockstepDone {
        tick,
        stage: 2,
        report: report as u8,
        participant: FixedStr::new("kinematics"),
        ..LockstepDone::default()
    };
    let first = quiet_node(&ns, "kinematics");
    let reports = first.publisher(&ns.lockstep_done()).unwrap();
    let notices = std::cell::RefCell::new(Vec::new());
    let mut notice = |n: String| notices.borrow_mut().push(n);
    reports.publish(&report(LockstepReport::Join, 0)).unwrap();
    while !coordinator.missing().is_empty() {
        coordinator.poll(&mut notice).unwrap();
        coordinator.wait(Duration::from_millis(5)).unwrap();
    }
    // The repeat of its join, sent before it saw tick 1, then its turn of tick 1.
    reports.publish(&report(LockstepReport::Join, 0)).unwrap();
    reports.publish(&report(LockstepReport::Done, 1)).unwrap();
    let mut idle = || Ok(());
    let ran = coordinator
        .run_stages(&world, 1, 1_000_000, &mut idle, &mut notice)
        .unwrap();
    assert_eq!(ran, Stages::Done);
    assert!(notices.borrow().is_empty(), "{notices:?}");
    // A process the run does not expect repeats its join (no turn of its stage ever comes):
    // the world says so once.
    let stranger = quiet_node(&ns, "stranger");
    let stranger_reports = stranger.publisher(&ns.lockstep_done()).unwrap();
    for _ in 0..3 {
        stranger_reports
            .publish(&LockstepDone {
                participant: FixedStr::new("stranger"),
                ..report(LockstepReport::Join, 0)
            })
            .unwrap();
    }
    coordinator.poll(&mut notice).unwrap();
    let told: Vec<String> = notices
        .borrow()
        .iter()
        .filter(|n| n.contains("stranger asked to join"))
        .cloned()
        .collect();
    assert_eq!(told.len(), 1, "{notices:?}");
    notices.borrow_mut().clear();
    drop(stranger_reports);
    drop(stranger);
    // The process restarts: a new publisher, whose first join carries sequence 1.
    drop(reports);
    drop(first);
    let second = quiet_node(&ns, "kinematics");
    let reports = second.publisher(&ns.lockstep_done()).unwrap();
    reports.publish(&report(LockstepReport::Join, 0)).unwrap();
    reports.publish(&report(LockstepReport::Done, 2)).unwrap();
    coordinator
        .run_stages(&world, 2, 2_000_000, &mut idle, &mut notice)
        .unwrap();
    assert!(
        notices
            .borrow()
            .iter()
            .any(|n| n.contains("kinematics joined again at tick 2")),
        "{notices:?}"
    );
    drop(reports);
    drop(second);
    drop(coordinator);
    drop(world);
    assert_no_files(&arm);
}
