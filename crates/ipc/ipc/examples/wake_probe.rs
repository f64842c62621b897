//! Why a benchmark's publisher must not time its slots with a WaitSet: a 1 kHz publisher of
//! module states, and in another process an event-woken reader (`run_on_samples`) that answers
//! each state with a dynamics output. The publisher waits out each slot either asleep on the
//! answers' WaitSet (`waitset`, what the first pipeline bench did) or in `thread::sleep`
//! (`sleep`); the reader counts the states it never saw (taken over by a newer one).
//!
//! ```text
//! cargo run --release -p pbt-ipc --example wake_probe -- waitset
//! cargo run --release -p pbt-ipc --example wake_probe -- sleep
//! ```

use pbt_ipc::iceoryx2::prelude::CallbackProgression;
use pbt_ipc::{Node, NodeOptions};
use pbt_msgs::{DynamicsOutput, ModuleState, Namespace};
use std::time::{Duration, Instant};

const STATES: u64 = 5000;

fn quiet(ns: &Namespace, name: &str) -> Node {
    let opts = NodeOptions {
        handle_signals: false,
        ..NodeOptions::default()
    };
    Node::with_options(ns, name, opts).expect("node")
}

/// The reader: answers every state it takes, counts the ones it never saw.
fn read(ns: &Namespace) {
    let node = quiet(ns, "reader");
    let states = [node
        .waking_subscriber(&ns.module_state(1).unwrap())
        .unwrap()];
    let answers = node.publisher(&ns.dynamics()).unwrap();
    let (mut seen, mut superseded, mut last) = (0u64, 0u64, 0u64);
    let _ = pbt_ipc::arm::run_on_samples::<_, pbt_ipc::arm::SampleLoopError>(
        &node,
        &states,
        Duration::from_millis(100),
        || {
            if let Some(r) = states[0].latest().unwrap() {
                let seq = r.value().header.sequence;
                if last > 0 && seq > last + 1 {
                    superseded += seq - last - 1;
                }
                last = seq;
                seen += 1;
                answers.publish(&DynamicsOutput::default()).unwrap();
                if seq >= STATES {
                    node.request_shutdown();
                }
            }
            Ok(true)
        },
    );
    println!("reader: {seen} states taken, {superseded} superseded");
}

fn main() {
    let mode = std::env::args().nth(1).unwrap_or_else(|| "waitset".into());
    if mode == "reader" {
        read(&Namespace::new(&std::env::args().nth(2).unwrap()).unwrap());
        return;
    }
    assert!(
        mode == "waitset" || mode == "sleep",
        "give waitset or sleep"
    );
    let name = format!("wake-probe-{}", std::process::id());
    let ns = Namespace::new(&name).unwrap();
    let mut reader = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["reader", &name])
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let node = quiet(&ns, "writer");
    let states = node.publisher(&ns.module_state(1).unwrap()).unwrap();
    let answers = node.waking_subscriber(&ns.dynamics()).unwrap();
    let waitset = node.waitset().unwrap();
    let _guard = answers
        .listener()
        .map(|l| waitset.attach_notification(l).unwrap());
    let (mut late, mut bursts) = (0u64, 0u64);
    let mut next = Instant::now();
    let mut sent_at = next;
    for i in 0..STATES {
        let now = Instant::now();
        late += u64::from(now > next + Duration::from_micros(500));
        bursts += u64::from(i > 0 && now - sent_at < Duration::from_micros(500));
        sent_at = now;
        states.publish(&ModuleState::default()).unwrap();
        next += Duration::from_millis(1);
        loop {
            while answers.next().unwrap().is_some() {}
            let now = Instant::now();
            if now >= next {
                break;
            }
            if mode == "sleep" {
                std::thread::sleep(next - now);
            } else {
                node.wait_events(&waitset, next - now, |_| CallbackProgression::Continue);
            }
        }
    }
    reader.wait().unwrap();
    println!(
        "writer ({mode}): {late} of {STATES} slots more than 0.5 ms late, {bursts} states out less than 0.5 ms after the one before"
    );
}
