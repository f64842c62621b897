//! One wrist cycle on the bus for 3 servos: a SYNC_WRITE of every goal position and a SYNC_READ
//! of every present position (the request and the 3 status packets); what encoding and decoding
//! cost, against the CRC of the same bytes alone (the part no codec avoids; baseline, same run),
//! and how long the bus needs at 1, 2, 3 and 4 Mbit/s (10 bits a byte; each servo answers after
//! its Return Delay Time, 500 µs by factory default, which a 1 kHz driver must set to 0).

use criterion::Criterion;
use pbt_dynamixel_protocol::{decode, encode_into, Id, Instruction, Packet, StatusError};
use std::hint::black_box;
use std::time::Instant;

fn ids() -> Vec<Id> {
    (1..=3).map(|i| Id::new(i).unwrap()).collect()
}

fn sync_write(goals: &[i32; 3]) -> Packet {
    Packet::Instruction {
        id: pbt_dynamixel_protocol::BROADCAST,
        instruction: Instruction::SyncWrite {
            address: 116,
            length: 4,
            data: ids()
                .into_iter()
                .zip(goals)
                .map(|(id, g)| (id, g.to_le_bytes().to_vec()))
                .collect(),
        },
    }
}

fn sync_read() -> Packet {
    Packet::Instruction {
        id: pbt_dynamixel_protocol::BROADCAST,
        instruction: Instruction::SyncRead {
            address: 132,
            length: 4,
            ids: ids(),
        },
    }
}

fn statuses() -> Vec<u8> {
    let mut out = Vec::new();
    for (k, id) in ids().into_iter().enumerate() {
        encode_into(
            &Packet::Status {
                id,
                error: StatusError::default(),
                params: (2048 + 100 * k as i32).to_le_bytes().to_vec(),
            },
            &mut out,
        );
    }
    out
}

/// Encodes the two requests and decodes the three answers; the bytes on the bus.
fn cycle(buf: &mut Vec<u8>, replies: &[u8], goals: &[i32; 3]) -> usize {
    buf.clear();
    encode_into(&sync_write(goals), buf);
    encode_into(&sync_read(), buf);
    let mut at = 0;
    let mut sum = 0i64;
    while at < replies.len() {
        let (p, used) = decode(&replies[at..]).expect("a status packet");
        if let Packet::Status { params, .. } = p {
            sum += i64::from(i32::from_le_bytes(params[..4].try_into().unwrap()));
        }
        at += used;
    }
    black_box(sum);
    buf.len() + replies.len()
}

fn best_ns(mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..20_000 {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e9 / 20_000.0);
    }
    best
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    let replies = statuses();
    let goals = [2048, 1024, 3072];
    let mut buf = Vec::with_capacity(64);
    c.bench_function(
        "dynamixel cycle: encode sync write + sync read, decode 3 statuses",
        |b| b.iter(|| cycle(&mut buf, black_box(&replies), black_box(&goals))),
    );
    c.final_summary();
    let bytes = cycle(&mut buf, &replies, &goals);
    let ours = best_ns(|| {
        cycle(&mut buf, black_box(&replies), black_box(&goals));
    });
    let all: Vec<u8> = buf.iter().chain(&replies).copied().collect();
    let baseline = best_ns(|| {
        black_box(pbt_dynamixel_protocol::crc::crc16(black_box(&all)));
    });
    println!("\nsummary (best of 5 × 20 000, same run):");
    println!(
        "  one cycle for 3 servos: {bytes} bytes on the bus; encode + decode {ours:.0} ns \
         (the CRC of the same bytes alone {baseline:.0} ns, {:.1}x)",
        ours / baseline
    );
    for mbps in [1.0, 2.0, 3.0, 4.0] {
        let wire_us = bytes as f64 * 10.0 / mbps;
        println!(
            "  {mbps} Mbit/s: {wire_us:.0} µs of bytes ({:.0} % of a 1 ms cycle); with the factory \
             Return Delay Time (500 µs × 3 answers) {:.0} µs",
            wire_us / 10.0,
            wire_us + 1500.0
        );
    }
}
