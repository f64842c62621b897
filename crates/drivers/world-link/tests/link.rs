//! The link between real sockets: a plugin that stops reading cannot cut the world off from the
//! others, and a world restarted at the same path is reached again.

use std::path::{Path, PathBuf};
use std::time::Duration;

use pbt_world_link::{Command, State, WorldClient, WorldServer};

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pbt-link-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn state(module: u16, step: u64) -> State {
    State {
        module,
        step,
        sim_time_ns: step * 1_000_000,
        clutch: pbt_world::ClutchState::Released,
        stopped: false,
        fault_flags: 0,
        motors: vec![Default::default(); 5],
        fault_text: String::new(),
    }
}

/// Connects module `k` while the world answers hellos from this thread.
fn connect(server: &mut WorldServer, path: &Path, k: u16) -> WorldClient {
    let path = path.to_path_buf();
    let plugin = std::thread::spawn(move || {
        WorldClient::connect(&path, k, Duration::from_secs(5))
            .unwrap()
            .expect("a world answered")
            .0
    });
    while !plugin.is_finished() {
        server.poll(|_| {}).unwrap();
        for m in 1..=2 {
            server.send_state(&state(m, 1)).unwrap();
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    plugin.join().unwrap()
}

#[test]
fn a_plugin_that_stops_reading_does_not_cut_the_others_off() {
    let d = dir("stalled");
    let path = d.join("world.sock");
    let mut server = WorldServer::bind(&path, 2).unwrap();
    let _stalled = connect(&mut server, &path, 1);
    let mut reader = connect(&mut server, &path, 2);
    let mut latest = state(2, 0);
    // Ten seconds of a 1 kHz world that module 1 never reads: module 2 gets every step's news.
    for step in 2..10_000 {
        server.send_state(&state(1, step)).unwrap();
        server.send_state(&state(2, step)).unwrap();
        assert!(
            reader.latest_into(&mut latest).unwrap(),
            "step {step}: module 2 got nothing"
        );
        assert_eq!(latest.step, step);
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_world_restarted_at_the_same_path_is_reached_again() {
    let d = dir("restart");
    let path = d.join("world.sock");
    let mut server = WorldServer::bind(&path, 2).unwrap();
    let mut client = connect(&mut server, &path, 1);
    drop(server);
    // The world is gone: the plugin's send says so.
    let c = Command {
        module: 1,
        cycle: 5,
        ..Command::default()
    };
    assert!(matches!(
        client.send(&c),
        Err(pbt_world_link::LinkError::Gone(_))
    ));
    // A new world at the path learns the plugin from its next command and answers it.
    let mut server = WorldServer::bind(&path, 2).unwrap();
    client.send(&c).unwrap();
    let mut cycles = Vec::new();
    server.poll(|c| cycles.push(c.cycle)).unwrap();
    assert_eq!(cycles, [5]);
    assert!(server.connected(1));
    server.send_state(&state(1, 77)).unwrap();
    let mut latest = state(1, 0);
    assert!(client.latest_into(&mut latest).unwrap());
    assert_eq!(latest.step, 77);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_feed_says_when_the_world_went_silent() {
    let d = dir("silent");
    let path = d.join("world.sock");
    let mut server = WorldServer::bind(&path, 1).unwrap();
    let client = connect(&mut server, &path, 1);
    let mut feed = pbt_world_link::WorldFeed::new(client, state(1, 1));
    let t0 = 1_000_000_000u64;
    server.send_state(&state(1, 2)).unwrap();
    std::thread::sleep(Duration::from_millis(5));
    assert_eq!(feed.refresh(t0).unwrap().step, 2);
    assert_eq!(pbt_world_link::WORLD_SILENT_MS, 1000);
    // A driver that itself did not run for 1.5 s (the whole machine stalled) sees no silence
    // on its first polls after it: the world had no chance to step either.
    let polls = pbt_world_link::WORLD_SILENT_POLLS as u64;
    for i in 1..polls {
        assert!(feed.refresh(t0 + 1_500_000_000 + i).is_ok(), "poll {i}");
    }
    // The world steps as soon as the machine runs again: the silence starts over.
    server.send_state(&state(1, 3)).unwrap();
    std::thread::sleep(Duration::from_millis(5));
    let t0 = t0 + 2_000_000_000;
    assert_eq!(feed.refresh(t0).unwrap().step, 3);
    // Polled every millisecond: 1000 ms without a new step (a vCPU taken away from the world
    // while the driver runs) is still within WORLD_SILENT_MS; 1001 ms is not.
    for ms in 1..=1000 {
        assert!(feed.refresh(t0 + ms * 1_000_000 - 1).is_ok(), "{ms} ms");
    }
    let e = feed.refresh(t0 + 1_001_000_000).unwrap_err();
    assert!(
        matches!(e, pbt_world_link::LinkError::Silent { ms: 1001, step: 3 }),
        "{e}"
    );
    assert_eq!(
        e.to_string(),
        "the world process has been silent for 1001 ms (last step 3)"
    );
    // A new step ends the silence.
    server.send_state(&state(1, 4)).unwrap();
    std::thread::sleep(Duration::from_millis(5));
    assert_eq!(feed.refresh(t0 + 2_000_000_000).unwrap().step, 4);
    std::fs::remove_dir_all(&d).unwrap();
}
