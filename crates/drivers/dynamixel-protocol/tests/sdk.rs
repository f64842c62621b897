//! Our codec against ROBOTIS' official Dynamixel SDK (`dynamixel-sdk` 4.1.0 from PyPI, its own
//! CRC table and stuffing): every packet the SDK sends for ping, read, write, reg-write,
//! action, reboot, factory reset, sync write, sync read, bulk read and bulk write is byte for
//! byte what we encode for the same instruction, decodes to it, and the SDK parses the status
//! packets we encode (the data, the error byte, stuffed data). Fails, not skips, without the SDK
//! (`tools/requirements.txt`).
//!
//! One difference, the SDK's: its `txPacket` does not stuff. `addStuffing` builds the stuffed
//! packet in a new list when the length changes and returns it, and `txPacket` drops the return
//! value, so a packet whose parameters hold `FF FF FD` goes out unstuffed, with the unstuffed
//! length (a servo would see a header inside it). For those packets the test checks that the
//! SDK sent exactly our packet without its stuffing byte.

use pbt_dynamixel_protocol::{
    decode, encode, ErrorKind, FactoryReset, Id, Instruction, Packet, StatusError, BROADCAST,
};
use std::io::Write;
use std::process::{Command, Stdio};

fn id(n: u8) -> Id {
    Id::new(n).unwrap()
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// `packet` with its stuffing removed (length and CRC recomputed): what the SDK sends.
fn unstuffed(packet: &[u8]) -> Vec<u8> {
    let mut body = packet[..packet.len() - 2].to_vec();
    let mut i = 7;
    while i + 3 < body.len() {
        if body[i..i + 4] == [0xFF, 0xFF, 0xFD, 0xFD] {
            body.remove(i + 3);
        }
        i += 1;
    }
    let len = (body.len() - 7 + 2) as u16;
    body[5..7].copy_from_slice(&len.to_le_bytes());
    let crc = pbt_dynamixel_protocol::crc::crc16(&body);
    body.extend_from_slice(&crc.to_le_bytes());
    body
}

fn status(n: u8, error: StatusError, params: &[u8]) -> Vec<u8> {
    encode(&Packet::Status {
        id: id(n),
        error,
        params: params.to_vec(),
    })
}

#[test]
fn the_official_sdk_sends_what_we_encode_and_reads_what_we_answer() {
    let ok = StatusError::default();
    let limit = StatusError {
        alert: true,
        kind: Some(ErrorKind::DataLimit),
    };
    let present = (-1234i32).to_le_bytes();
    let second = 4000i32.to_le_bytes();
    let mut sync_replies = status(1, ok, &present);
    sync_replies.extend(status(2, ok, &second));
    let replies = serde_json::json!({
        // XM430-W350 (1020 = 0x03FC), firmware 46.
        "ping": hex(&status(1, ok, &[0xFC, 0x03, 46])),
        "read": hex(&status(1, ok, &present)),
        "read_stuffed": hex(&status(1, ok, &[0xFF, 0xFF, 0xFD, 0x00])),
        "write": hex(&status(1, limit, &[])),
        "reboot": hex(&status(1, ok, &[])),
        "factory_reset": hex(&status(1, ok, &[])),
        "sync_read": hex(&sync_replies),
    });
    let mut child = Command::new(pbt_test_support::python())
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/sdk_packets.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 with dynamixel-sdk==4.1.0 (tools/requirements.txt)");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(replies.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let expect = [
        ("ping", id(1), Instruction::Ping),
        (
            "read",
            id(1),
            Instruction::Read {
                address: 132,
                length: 4,
            },
        ),
        (
            "write",
            id(1),
            Instruction::Write {
                address: 116,
                data: 3000u32.to_le_bytes().to_vec(),
            },
        ),
        (
            "torque",
            id(1),
            Instruction::Write {
                address: 64,
                data: vec![1],
            },
        ),
        (
            "stuffed",
            id(1),
            Instruction::Write {
                address: 116,
                data: vec![0xFF, 0xFF, 0xFD, 0x00],
            },
        ),
        (
            "reg_write",
            id(3),
            Instruction::RegWrite {
                address: 104,
                data: vec![0x10, 0, 0, 0],
            },
        ),
        ("action", BROADCAST, Instruction::Action),
        ("reboot", id(1), Instruction::Reboot),
        (
            "factory_reset",
            id(1),
            Instruction::FactoryReset(FactoryReset::KeepId),
        ),
        (
            "sync_write",
            BROADCAST,
            Instruction::SyncWrite {
                address: 116,
                length: 4,
                data: vec![
                    (id(1), vec![0x00, 0x08, 0x00, 0x00]),
                    (id(2), vec![0xFF, 0xFF, 0xFD, 0x00]),
                ],
            },
        ),
        (
            "sync_read",
            BROADCAST,
            Instruction::SyncRead {
                address: 132,
                length: 4,
                ids: vec![id(1), id(2)],
            },
        ),
        (
            "bulk_read",
            BROADCAST,
            Instruction::BulkRead {
                reads: vec![(id(1), 132, 4), (id(2), 126, 2)],
            },
        ),
        (
            "bulk_write",
            BROADCAST,
            Instruction::BulkWrite {
                writes: vec![
                    (id(1), 116, vec![0x00, 0x08, 0x00, 0x00]),
                    (id(2), 64, vec![1]),
                ],
            },
        ),
    ];
    for (name, to, instruction) in expect {
        let packet = Packet::Instruction {
            id: to,
            instruction,
        };
        let ours = encode(&packet);
        let sent = v[name]["tx"].as_str().unwrap();
        if matches!(name, "stuffed" | "sync_write") {
            // The SDK's missing stuffing (see the module docs): the rest is ours byte for byte.
            assert_ne!(unstuffed(&ours), ours, "{name} needs stuffing");
            assert_eq!(sent, hex(&unstuffed(&ours)), "{name}: the SDK sent {sent}");
            continue;
        }
        assert_eq!(sent, hex(&ours), "{name}: the SDK sent {sent}");
        let bytes: Vec<u8> = (0..sent.len() / 2)
            .map(|i| u8::from_str_radix(&sent[2 * i..2 * i + 2], 16).unwrap())
            .collect();
        assert_eq!(decode(&bytes).unwrap(), (packet, bytes.len()), "{name}");
    }
    // Our stuffed status packet, unstuffed by the SDK's reader: 0x00FDFFFF.
    assert_eq!(
        v["read_stuffed"]["result"],
        serde_json::json!([0x00FD_FFFFu32, 0, 0])
    );
    // What the SDK made of our status packets (COMM_SUCCESS = 0).
    assert_eq!(v["ping"]["result"], serde_json::json!([1020, 0, 0]));
    assert_eq!(
        v["read"]["result"],
        serde_json::json!([(-1234i32) as u32, 0, 0])
    );
    assert_eq!(v["write"]["result"], serde_json::json!([0, 0x86]));
    assert_eq!(v["reboot"]["result"], serde_json::json!([0, 0]));
    assert_eq!(
        v["sync_read"]["result"],
        serde_json::json!([0, (-1234i32) as u32, 4000])
    );
}
