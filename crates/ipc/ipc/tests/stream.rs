//! A reader of every sample (`Node::stream_subscriber`) holds a quarter of a second of module
//! states; an ordinary reader the newest 32 (`pbt_msgs::qos::STATE_STREAM`).

mod common;

use common::{assert_no_files, unique_arm};
use pbt_ipc::Node;
use pbt_msgs::{qos, ModuleState, Namespace};

fn sequences(sub: &pbt_ipc::Subscriber<ModuleState>) -> Vec<u64> {
    let mut seen = Vec::new();
    while let Some(r) = sub.next().unwrap() {
        seen.push(r.value().header.sequence);
    }
    seen
}

#[test]
fn a_stream_reader_keeps_256_module_states_an_ordinary_one_the_newest_32() {
    assert_eq!(
        (
            qos::STATE_STREAM.subscriber_buffer,
            qos::STATE_STREAM.subscriber_max_buffer
        ),
        (32, 256)
    );
    let arm = unique_arm("stream");
    {
        let ns = Namespace::new(&arm).unwrap();
        let node = Node::new(&ns, "stream-test").unwrap();
        let topic = ns.module_state(1).unwrap();
        let publisher = node.publisher(&topic).unwrap();
        let ordinary = node.subscriber(&topic).unwrap();
        let stream = node.stream_subscriber(&topic, false).unwrap();
        // 200 states while neither reads (a 200 ms stall at 1 kHz).
        for _ in 0..200 {
            publisher.publish(&ModuleState::default()).unwrap();
        }
        let first: Vec<u64> = (1..=200).collect();
        assert_eq!(sequences(&stream), first, "every state, in order");
        assert_eq!(
            sequences(&ordinary),
            (169..=200).collect::<Vec<u64>>(),
            "the newest 32"
        );
        // 300 more: beyond the stream reader's 256 the oldest go, and it counts them.
        for _ in 0..300 {
            publisher.publish(&ModuleState::default()).unwrap();
        }
        assert_eq!(sequences(&stream), (245..=500).collect::<Vec<u64>>());
        assert_eq!(stream.stats().missed, 44, "{:?}", stream.stats());
    }
    assert_no_files(&arm);
}

/// A long arm name makes the listener's Unix socket path too long: the error says so, and what
/// to do, instead of iceoryx2's "resource creation failed".
#[test]
fn a_socket_path_too_long_for_a_listener_is_named() {
    let arm = format!("{}-{}", unique_arm("socket"), "x".repeat(30));
    {
        let ns = Namespace::new(&arm).unwrap();
        let node = Node::new(&ns, "socket-test").unwrap();
        let topic = ns.module_state(1).unwrap();
        let err = node.waking_subscriber(&topic).unwrap_err().to_string();
        assert!(
            err.contains("more than the 107 a Unix socket takes")
                && err.contains("use a shorter arm name"),
            "{err}"
        );
        // Without a listener the same topic works.
        let sub = node.subscriber(&topic).unwrap();
        let publisher = node.publisher(&topic).unwrap();
        publisher.publish(&ModuleState::default()).unwrap();
        assert!(sub.next().unwrap().is_some());
    }
    assert_no_files(&arm);
}
