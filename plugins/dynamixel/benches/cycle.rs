//! One cycle of the Dynamixel driver for the wrist's 3 servos: `start_cycle` (the SYNC_WRITE of
//! the goals and the SYNC_READ of the state) and `poll` until the 3 answers are in, through the
//! pseudo-terminal of the simulated servos, against the same bytes handled in memory by the
//! codec and the simulated servos without a terminal (baseline, same run). The difference is
//! what the kernel's tty layer costs (and adds in latency) per cycle.
//!
//! `cargo bench -p pbt-plugin-dynamixel` (`-- --cycles N`).

use std::hint::black_box;
use std::time::Instant;

use pbt_dynamixel_protocol::control_table::model;
use pbt_dynamixel_protocol::sim::{SimBus, SimServo};
use pbt_dynamixel_protocol::{decode, encode_into, Id, Instruction, Packet, BROADCAST};
use pbt_plugin_dynamixel::config::DriverConfig;
use pbt_plugin_dynamixel::line::{Line, SimLine};
use pbt_plugin_dynamixel::servos::{
    Goal, Servos, GOAL_ADDRESS, GOAL_LEN, STATE_ADDRESS, STATE_LEN,
};
use pbt_plugin_sdk::Config;

#[path = "../tests/common.rs"]
mod common;

fn bus() -> SimBus {
    let mut b = SimBus::new();
    for id in 1..=3 {
        let mut s = SimServo::new(model::XM430_W350, Id::new(id).unwrap(), 2048).unwrap();
        s.preset(8, &[6]);
        s.preset(9, &[0]);
        b.add(s);
    }
    b
}

fn config() -> DriverConfig {
    let text = common::config_text("port = \"sim\"\nbaud = 4000000\n");
    DriverConfig::parse(&Config::parse(&text).unwrap()).unwrap()
}

/// The exchange's bytes in memory: encode both requests, the servos answer, decode the answers.
fn in_memory(bus: &mut SimBus, buf: &mut Vec<u8>, k: i32) -> i64 {
    let ids: Vec<Id> = (1..=3).map(|i| Id::new(i).unwrap()).collect();
    buf.clear();
    let goal = |i: i32| {
        let mut d = 0i32.to_le_bytes().to_vec();
        d.extend_from_slice(&(2048 + (k + i) % 64).to_le_bytes());
        d
    };
    encode_into(
        &Packet::Instruction {
            id: BROADCAST,
            instruction: Instruction::SyncWrite {
                address: GOAL_ADDRESS,
                length: GOAL_LEN,
                data: ids.iter().zip(0..).map(|(id, i)| (*id, goal(i))).collect(),
            },
        },
        buf,
    );
    encode_into(
        &Packet::Instruction {
            id: BROADCAST,
            instruction: Instruction::SyncRead {
                address: STATE_ADDRESS,
                length: STATE_LEN,
                ids,
            },
        },
        buf,
    );
    let replies = bus.receive(buf);
    let (mut at, mut sum) = (0, 0i64);
    while at < replies.len() {
        let (p, used) = decode(&replies[at..]).unwrap();
        if let Packet::Status { params, .. } = p {
            sum += i64::from(params[6]);
        }
        at += used;
    }
    sum
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let cycles = args
        .iter()
        .position(|a| a == "--cycles")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000usize);
    // Baseline: bytes in memory.
    let mut b = bus();
    let mut buf = Vec::with_capacity(256);
    let t = Instant::now();
    for k in 0..cycles {
        black_box(in_memory(&mut b, &mut buf, k as i32));
    }
    let mem_ns = t.elapsed().as_nanos() as f64 / cycles as f64;

    // The driver through the pseudo-terminal.
    let cfg = config();
    let line = Line::Sim(Box::new(SimLine::new(bus(), cfg.baud).unwrap()));
    let mut s = Servos::configure(cfg, line).unwrap();
    s.activate().unwrap();
    let mut latency = Vec::with_capacity(cycles);
    let mut polls = 0u64;
    let t = Instant::now();
    for k in 0..cycles {
        let goals: Vec<Goal> = (0..3)
            .map(|i| Goal::Position {
                angle_rad: ((k + i) % 64) as f64 * 1e-3,
                max_velocity_rad_s: 0.0,
            })
            .collect();
        let start = Instant::now();
        s.start_cycle(&goals).unwrap();
        while !s.poll().unwrap() {
            polls += 1;
        }
        latency.push(start.elapsed().as_nanos() as f64);
    }
    let pty_ns = t.elapsed().as_nanos() as f64 / cycles as f64;
    println!("dynamixel cycle, 3 servos, {cycles} cycles (debug/release as built):");
    println!(
        "  in memory (codec + simulated servos, baseline): {:>9.0} ns/cycle",
        mem_ns
    );
    println!(
        "  driver through the pty (start_cycle + poll):    {:>9.0} ns/cycle  ({:.1}× the baseline)",
        pty_ns,
        pty_ns / mem_ns
    );
    println!(
        "  request → all answers in: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; {:.1} empty polls a cycle",
        percentile(&mut latency, 0.5) / 1e3,
        percentile(&mut latency, 0.99) / 1e3,
        percentile(&mut latency, 1.0) / 1e3,
        polls as f64 / cycles as f64
    );
}
