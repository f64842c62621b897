//! The cycle loop's timing: the absolute schedule, missed slots by cause, timer slack, signals
//! during the absolute sleep and the real-time fields of the heartbeat. Loops run in this
//! process where only the loop is under test, in `pbt-ipc-testnode` processes where a signal or
//! a stop must hit them; heartbeats are read back through iceoryx2 shared memory.
//!
//! No test asserts a duration: they assert counts, causes and orderings.

mod common;

use std::time::Duration;

use common::{assert_no_files, eventually, unique_arm, Proc};
use pbt_ipc::{realtime, CycleOptions, CycleStats, Flow, HeartbeatMonitor, Node, NodeOptions};
use pbt_msgs::{Heartbeat, Message, Namespace, NodeRunState, RtPolicy};

const MS: u64 = 1_000_000;

/// A node in this process that does not take over the test binary's signals.
fn quiet_node(ns: &Namespace, name: &str) -> Node {
    let opts = NodeOptions {
        handle_signals: false,
        ..NodeOptions::default()
    };
    Node::with_options(ns, name, opts).unwrap()
}

/// What the cycle function saw of one cycle.
#[derive(Debug, Clone, Copy)]
struct Seen {
    index: u64,
    scheduled_ns: u64,
    entered_ns: u64,
    lateness_ns: u64,
}

/// Runs `cycles` cycles of a 1 ms loop on a fresh thread (default timer slack, like a new
/// process) with `work` in each; returns what the cycles saw and the statistics.
fn run_loop(
    test: &str,
    cycles: u64,
    opts: impl FnOnce(&mut CycleOptions) + Send + 'static,
    work: impl FnMut(&Seen) + Send + 'static,
) -> (Vec<Seen>, CycleStats) {
    let arm = unique_arm(test);
    let ns = Namespace::new(&arm).unwrap();
    let out = std::thread::spawn(move || {
        let mut work = work;
        let node = quiet_node(&ns, "loop");
        let mut o = CycleOptions::new(Duration::from_millis(1));
        o.max_cycles = Some(cycles);
        opts(&mut o);
        let mut seen = Vec::new();
        let summary = node
            .run_cycle(&o, |cy| {
                let s = Seen {
                    index: cy.index,
                    scheduled_ns: cy.scheduled_ns,
                    entered_ns: pbt_msgs::monotonic_ns(),
                    lateness_ns: cy.lateness_ns,
                };
                work(&s);
                seen.push(s);
                Ok::<_, std::convert::Infallible>(Flow::Continue)
            })
            .unwrap();
        (seen, summary.stats)
    })
    .join()
    .unwrap();
    assert_no_files(&arm);
    out
}

#[test]
fn loops_with_a_phase_started_apart_run_on_one_grid() {
    // Two loops at phase 0, the second started 2.4 ms after the first: every slot of both is a
    // multiple of the period on the monotonic clock, so their cycles begin together.
    let on_grid = |o: &mut CycleOptions| o.phase = Some(Duration::ZERO);
    let a = std::thread::spawn(move || run_loop("align-a", 20, on_grid, |_| {}));
    std::thread::sleep(Duration::from_micros(2_400));
    let b = run_loop("align-b", 20, on_grid, |_| {});
    let a = a.join().unwrap();
    for (seen, _) in [&a, &b] {
        assert_eq!(seen.len(), 20);
        for s in seen {
            assert_eq!(s.scheduled_ns % MS, 0, "{s:?}");
        }
    }
    let slots: std::collections::HashSet<u64> = a.0.iter().map(|s| s.scheduled_ns).collect();
    assert!(
        b.0.iter().any(|s| slots.contains(&s.scheduled_ns)),
        "no common slot: {:?} / {:?}",
        a.0.first(),
        b.0.first()
    );
    // A loop at phase 0.3 ms keeps 0.3 ms after that grid.
    let (c, _) = run_loop(
        "align-c",
        5,
        |o| o.phase = Some(Duration::from_micros(300)),
        |_| {},
    );
    for s in &c {
        assert_eq!(s.scheduled_ns % MS, 300_000, "{s:?}");
    }
}

/// Slots that had begun when cycle `s` started: what the loop must count as late wake-ups.
fn begun_before_start(s: &Seen) -> u64 {
    s.lateness_ns / MS
}

#[test]
fn the_absolute_schedule_keeps_its_grid() {
    // Work of 0–400 µs, varying from cycle to cycle: the slots stay on the grid of the first
    // one, whatever the work took.
    let (seen, stats) = run_loop(
        "grid",
        300,
        |_| {},
        |s| std::thread::sleep(Duration::from_micros(s.index % 5 * 100)),
    );
    assert_eq!(seen.len(), 300);
    assert_eq!(stats.cycles, 300);
    let first = seen[0].scheduled_ns;
    let mut gaps = 0;
    for (k, s) in seen.iter().enumerate() {
        // Slot `index` is due exactly index periods after slot 0 …
        assert_eq!(s.scheduled_ns, first + s.index * MS, "cycle {k}: {s:?}");
        // … and no cycle starts before its slot.
        assert!(
            s.entered_ns >= s.scheduled_ns,
            "cycle {k} started early: {s:?}"
        );
        assert!(s.entered_ns >= s.scheduled_ns + s.lateness_ns, "{s:?}");
        if k > 0 {
            assert!(s.index > seen[k - 1].index, "indices only move forward");
            gaps += s.index - seen[k - 1].index - 1;
        }
    }
    // k-th cycle at or after start + k·period, whatever was missed.
    let last = seen.last().unwrap();
    assert!(last.entered_ns >= first + 299 * MS);
    assert!(gaps <= stats.missed_cycles, "{gaps} gaps, stats {stats:?}");
    assert_eq!(
        stats.missed_cycles,
        stats.missed_late_wakeup + stats.missed_overrun
    );
}

#[test]
fn work_longer_than_the_period_counts_overrun_misses_not_late_wakeups() {
    let (seen, stats) = run_loop(
        "overrun",
        20,
        |_| {},
        |_| std::thread::sleep(Duration::from_micros(2_500)),
    );
    assert_eq!(stats.cycles, 20);
    // Every cycle worked ≥ 2.5 ms: an overrun each …
    assert_eq!(stats.overruns, 20, "{stats:?}");
    // … and at least two slot starts fell within each cycle's work.
    assert!(stats.missed_overrun >= 2 * 20, "{stats:?}");
    // Late wake-ups are only the slots that had begun before a cycle started (each cycle
    // reported its own lateness); on a quiet machine there are none.
    let begun: u64 = seen.iter().map(begun_before_start).sum();
    assert_eq!(stats.missed_late_wakeup, begun, "{stats:?}");
    assert_eq!(
        stats.missed_cycles,
        stats.missed_late_wakeup + stats.missed_overrun
    );
    // The loop resumed at a future slot after each overrun: no two cycles share a slot window.
    for w in seen.windows(2) {
        assert!(w[1].index >= w[0].index + 3, "{w:?}");
    }
}

#[test]
fn the_loop_runs_with_one_nanosecond_timer_slack() {
    let (before, inside) = std::thread::spawn(|| {
        let before = realtime::timer_slack_ns().unwrap();
        let inside = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = inside.clone();
        let arm = unique_arm("slack");
        let ns = Namespace::new(&arm).unwrap();
        let node = quiet_node(&ns, "loop");
        let mut o = CycleOptions::new(Duration::from_millis(1));
        o.max_cycles = Some(5);
        node.run_cycle(&o, |_| {
            sink.lock()
                .unwrap()
                .push(realtime::timer_slack_ns().unwrap());
            Ok::<_, std::convert::Infallible>(Flow::Continue)
        })
        .unwrap();
        drop(node);
        assert_no_files(&arm);
        let v = inside.lock().unwrap().clone();
        (before, v)
    })
    .join()
    .unwrap();
    assert_ne!(before, 1, "a new thread starts with the default slack");
    assert_eq!(inside, vec![1; 5]);

    // Turned off, the loop leaves the thread's slack alone.
    let (before, inside) = std::thread::spawn(|| {
        let before = realtime::timer_slack_ns().unwrap();
        let mut inside = 0;
        let arm = unique_arm("slack-off");
        let ns = Namespace::new(&arm).unwrap();
        let node = quiet_node(&ns, "loop");
        let mut o = CycleOptions::new(Duration::from_millis(1));
        o.max_cycles = Some(2);
        o.min_timer_slack = false;
        node.run_cycle(&o, |_| {
            inside = realtime::timer_slack_ns().unwrap();
            Ok::<_, std::convert::Infallible>(Flow::Continue)
        })
        .unwrap();
        drop(node);
        assert_no_files(&arm);
        (before, inside)
    })
    .join()
    .unwrap();
    assert_eq!(inside, before);
}

/// Polls `monitor` until `name` said `Stopping`; returns that heartbeat.
fn stopping_heartbeat(monitor: &mut HeartbeatMonitor, name: &str) -> Heartbeat {
    eventually("the stopping heartbeat", || {
        monitor.poll().unwrap();
        monitor
            .get(name)
            .filter(|l| l.last.state() == NodeRunState::Stopping)
            .map(|l| l.last)
    })
}

/// Polls `monitor` until `name` has run at least `cycles` cycles.
fn heartbeat_after(monitor: &mut HeartbeatMonitor, name: &str, cycles: u64) -> Heartbeat {
    eventually("a heartbeat", || {
        monitor.poll().unwrap();
        monitor
            .get(name)
            .filter(|l| l.last.cycles >= cycles)
            .map(|l| l.last)
    })
}

#[test]
fn a_stopped_process_counts_late_wakeups_and_keeps_cycling_after_sigcont() {
    let arm = unique_arm("stopped");
    let ns = Namespace::new(&arm).unwrap();
    let watcher = quiet_node(&ns, "watcher");
    let mut monitor = HeartbeatMonitor::new(&watcher).unwrap();
    let mut node = Proc::testnode(&arm, &["cycle", "--name", "drv", "--period-us", "1000"]);
    node.ready();
    heartbeat_after(&mut monitor, "drv", 50);
    // Three stops of 30 ms: the loop thread is asleep for all but a few µs of each 1 ms cycle,
    // so (nearly always) it is its wake-up that comes ~30 slots late, not its work.
    for _ in 0..3 {
        node.signal("STOP");
        std::thread::sleep(Duration::from_millis(30));
        node.signal("CONT");
        std::thread::sleep(Duration::from_millis(100));
    }
    // Still cycling after SIGCONT (iceoryx2's handler interrupts the sleep; that is not a
    // shutdown).
    let after = heartbeat_after(&mut monitor, "drv", 0).cycles;
    let later = heartbeat_after(&mut monitor, "drv", after + 50);
    assert_ne!(later.state(), NodeRunState::Stopping);
    node.signal("TERM");
    let summary = node.json();
    node.success();
    assert_eq!(summary["reason"], "Signal", "{summary}");
    let late = summary["missed_late_wakeup"].as_u64().unwrap();
    let overrun = summary["missed_overrun"].as_u64().unwrap();
    assert_eq!(summary["missed"].as_u64().unwrap(), late + overrun);
    assert!(
        late >= 25,
        "a 30 ms stop in the sleep misses ≥ 25 slots: {summary}"
    );

    // The same counts through shared memory.
    let hb = stopping_heartbeat(&mut monitor, "drv");
    assert_eq!(hb.missed_late_wakeup, late);
    assert_eq!(hb.missed_overrun, overrun);
    assert_eq!(hb.missed_cycles, late + overrun);
    let j = hb.to_json();
    assert_eq!(j["missed_late_wakeup"], late);
    assert_eq!(j["missed_overrun"], overrun);
    drop(monitor);
    drop(watcher);
    assert_no_files(&arm);
}

/// A SIGTERM sent while the process is stopped arrives with the SIGCONT that resumes it
/// (SIGTERM first): iceoryx2's handler then holds SIGCONT, the latch of `pbt-ipc` still holds
/// the request, and the loop ends in order.
#[test]
fn a_sigterm_sent_while_stopped_ends_the_loop_once_continued() {
    let arm = unique_arm("term-stopped");
    // Which thread takes which signal varies; the loss needs SIGCONT's handler to run last.
    for _ in 0..10 {
        let mut node = Proc::testnode(
            &arm,
            &[
                "cycle",
                "--name",
                "drv",
                "--period-us",
                "1000",
                "--threads",
                "4",
            ],
        );
        node.ready();
        node.signal("STOP");
        std::thread::sleep(Duration::from_millis(20));
        node.signal("TERM");
        std::thread::sleep(Duration::from_millis(20));
        node.signal("CONT");
        let summary = node.json();
        node.success();
        assert_eq!(summary["reason"], "Signal", "{summary}");
    }
    assert_no_files(&arm);
}

#[test]
fn sigterm_ends_a_long_absolute_sleep_and_other_signals_do_not() {
    let arm = unique_arm("long-sleep");
    let ns = Namespace::new(&arm).unwrap();
    let watcher = quiet_node(&ns, "watcher");
    let mut monitor = HeartbeatMonitor::new(&watcher).unwrap();
    // A 60 s period: after cycle 0 the loop sleeps far beyond the tests' 30 s watchdog.
    let mut node = Proc::testnode(
        &arm,
        &["cycle", "--name", "slow", "--period-us", "60000000"],
    );
    node.ready();
    heartbeat_after(&mut monitor, "slow", 1);
    // SIGUSR1 is caught by iceoryx2's handler and interrupts the sleep: the loop sleeps on
    // (the default action would have killed the process).
    node.signal("USR1");
    std::thread::sleep(Duration::from_millis(200));
    assert!(pbt_ipc::process_alive(node.pid()));
    assert_eq!(monitor.get("slow").unwrap().last.cycles, 1);
    node.signal("TERM");
    let summary = node.json();
    node.success();
    assert_eq!(summary["reason"], "Signal");
    assert_eq!(summary["cycles"], 1, "slot 1 was never reached: {summary}");
    let hb = stopping_heartbeat(&mut monitor, "slow");
    assert_eq!(hb.cycles, 1);
    drop(monitor);
    drop(watcher);
    assert_no_files(&arm);
}

/// `(policy, rt_priority)` of a process's main thread from `/proc/<pid>/stat` (fields 41, 40).
fn proc_sched(pid: u32) -> (i64, i64) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let rest: Vec<&str> = stat
        .rsplit_once(')')
        .unwrap()
        .1
        .split_whitespace()
        .collect();
    // `rest[0]` is field 3 (state).
    (rest[41 - 3].parse().unwrap(), rest[40 - 3].parse().unwrap())
}

#[test]
fn the_heartbeat_reports_the_scheduling_in_force_and_a_refusal() {
    let arm = unique_arm("rt");
    let ns = Namespace::new(&arm).unwrap();
    let watcher = quiet_node(&ns, "watcher");
    let mut monitor = HeartbeatMonitor::new(&watcher).unwrap();

    // Priority 10: granted with CAP_SYS_NICE or RLIMIT_RTPRIO, refused otherwise; either way the
    // heartbeat must say what the kernel says.
    let mut asked = Proc::testnode(
        &arm,
        &[
            "cycle",
            "--name",
            "asked",
            "--period-us",
            "1000",
            "--rt-priority",
            "10",
        ],
    );
    let rt = asked.json();
    asked.ready();
    let hb = heartbeat_after(&mut monitor, "asked", 1);
    let (policy, prio) = proc_sched(asked.pid());
    assert_eq!(hb.rt_requested, 10);
    if rt["rt"]["granted"] == true {
        assert_eq!((policy, prio), (1, 10), "SCHED_FIFO 10 per /proc");
        assert_eq!((hb.rt_policy(), hb.rt_priority), (RtPolicy::Fifo, 10));
        assert_eq!(hb.rt_refused(), None);
    } else {
        let errno = rt["rt"]["errno"].as_u64().unwrap() as u32;
        assert_eq!((policy, prio), (0, 0), "SCHED_OTHER per /proc");
        assert_eq!((hb.rt_policy(), hb.rt_priority), (RtPolicy::Other, 0));
        assert_eq!(hb.rt_refused(), Some(errno));
    }
    asked.signal("TERM");
    asked.json();
    asked.success();

    // Priority 100 is out of range for everyone: refused with EINVAL, and the heartbeat says so.
    let mut bad = Proc::testnode(
        &arm,
        &[
            "cycle",
            "--name",
            "bad",
            "--period-us",
            "1000",
            "--rt-priority",
            "100",
        ],
    );
    let rt = bad.json();
    assert_eq!(rt["rt"]["granted"], false);
    bad.ready();
    let hb = heartbeat_after(&mut monitor, "bad", 1);
    assert_eq!(proc_sched(bad.pid()), (0, 0));
    assert_eq!((hb.rt_policy(), hb.rt_priority), (RtPolicy::Other, 0));
    assert_eq!(hb.rt_requested, 100);
    let errno = hb.rt_refused().expect("refused");
    assert_eq!(u64::from(errno), rt["rt"]["errno"].as_u64().unwrap());
    assert_eq!(realtime::errno_name(errno), "EINVAL");
    let j = hb.to_json();
    assert_eq!(j["realtime"]["policy"], "other");
    assert_eq!(j["realtime"]["requested"], 100);
    assert_eq!(j["realtime"]["errno"], errno);
    bad.signal("TERM");
    bad.json();
    bad.success();

    // Nothing asked: plain SCHED_OTHER, no request, no refusal.
    let mut plain = Proc::testnode(&arm, &["cycle", "--name", "plain", "--period-us", "1000"]);
    plain.ready();
    let hb = heartbeat_after(&mut monitor, "plain", 1);
    assert_eq!(
        (hb.rt_policy(), hb.rt_requested, hb.rt_refused()),
        (RtPolicy::Other, 0, None)
    );
    plain.signal("TERM");
    plain.json();
    plain.success();
    drop(monitor);
    drop(watcher);
    assert_no_files(&arm);
}

/// What a loop reports of its inputs' freshness reaches its heartbeats: counted per cycle,
/// read back through shared memory, the last one (stopping) with the final counts.
#[test]
fn the_heartbeat_carries_the_freshness_of_the_loops_inputs() {
    let arm = unique_arm("inputs");
    let ns = Namespace::new(&arm).unwrap();
    let watcher = quiet_node(&ns, "watcher");
    let mut monitor = HeartbeatMonitor::new(&watcher).unwrap();
    let ns2 = ns.clone();
    // The node stays until its stopping heartbeat was read (its publisher goes with it).
    let (done, wait_done) = std::sync::mpsc::channel::<()>();
    let counting = std::thread::spawn(move || {
        let node = quiet_node(&ns2, "counting");
        let mut o = CycleOptions::new(Duration::from_millis(1));
        o.max_cycles = Some(300);
        let (mut fresh, mut older, mut missing) = (0, 0, 0);
        // Counted per call: a slot the loop missed under load skips an index.
        let mut calls = 0u64;
        node.run_cycle(&o, |_| {
            calls += 1;
            match calls % 4 {
                0 => missing += 1,
                1 => older += 1,
                _ => fresh += 1,
            }
            node.report_inputs(fresh, older, missing);
            Ok::<_, pbt_ipc::SendError>(Flow::Continue)
        })
        .unwrap();
        let _ = wait_done.recv();
    });
    let hb = stopping_heartbeat(&mut monitor, "counting");
    done.send(()).unwrap();
    counting.join().unwrap();
    assert_eq!(
        (hb.inputs_fresh, hb.inputs_older, hb.inputs_missing),
        (150, 75, 75)
    );
    assert_eq!(hb.fresh_input_ratio(), Some(0.5));
    assert_eq!(Heartbeat::default().fresh_input_ratio(), None);
    drop(monitor);
    drop(watcher);
    assert_no_files(&arm);
}
