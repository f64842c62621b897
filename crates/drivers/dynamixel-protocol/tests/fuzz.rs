//! The decoder on a million random and mutated packets: it never panics, every failure is a
//! typed error, and whatever it accepts encodes back to the same bytes.

use pbt_dynamixel_protocol::{
    decode, encode, DecodeError, Decoder, Id, Instruction, Packet, StatusError,
};

/// SplitMix64: reproducible without a dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }

    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next() as u8).collect()
    }
}

fn some_packet(r: &mut Rng) -> Packet {
    let id = Id::new(r.below(253) as u8).unwrap();
    let data = |r: &mut Rng| {
        let n = 1 + r.below(6) as usize;
        // Now and then the run that needs stuffing.
        if r.below(4) == 0 {
            vec![0xFF, 0xFF, 0xFD, 0x00]
        } else {
            r.bytes(n)
        }
    };
    let instruction = match r.below(9) {
        0 => Instruction::Ping,
        1 => Instruction::Read {
            address: r.below(200) as u16,
            length: 1 + r.below(8) as u16,
        },
        2 => Instruction::Write {
            address: r.below(200) as u16,
            data: data(r),
        },
        3 => Instruction::Action,
        4 => Instruction::SyncRead {
            address: 132,
            length: 4,
            ids: (1..=1 + r.below(4) as u8)
                .map(|i| Id::new(i).unwrap())
                .collect(),
        },
        5 => Instruction::SyncWrite {
            address: 116,
            length: 4,
            data: (1..=1 + r.below(3) as u8)
                .map(|i| (Id::new(i).unwrap(), r.bytes(4)))
                .collect(),
        },
        6 => Instruction::BulkRead {
            reads: vec![(id, 132, 4), (Id::new(2).unwrap(), 126, 2)],
        },
        7 => Instruction::BulkWrite {
            writes: vec![(id, 116, data(r))],
        },
        _ => {
            return Packet::Status {
                id,
                error: StatusError::from_byte(r.next() as u8),
                params: data(r),
            }
        }
    };
    Packet::Instruction { id, instruction }
}

#[test]
fn a_million_random_and_mutated_packets_decode_or_fail_typed() {
    let mut r = Rng(20240607);
    let (mut accepted, mut rejected) = (0u64, 0u64);
    let mut kinds = std::collections::BTreeMap::new();
    let mut stream = Decoder::new();
    for i in 0..1_000_000u64 {
        let good = encode(&some_packet(&mut r));
        let bytes = match i % 5 {
            // Whole random noise, with a header now and then.
            0 => {
                let n = r.below(24) as usize;
                let mut b = r.bytes(n);
                if r.below(2) == 0 && b.len() >= 4 {
                    b[..4].copy_from_slice(&[0xFF, 0xFF, 0xFD, 0x00]);
                }
                b
            }
            // A flipped byte.
            1 => {
                let mut b = good.clone();
                let k = r.below(b.len() as u64) as usize;
                b[k] ^= 1 << r.below(8);
                b
            }
            // Cut short, or with bytes added.
            2 => {
                let mut b = good.clone();
                if r.below(2) == 0 {
                    b.truncate(r.below(b.len() as u64) as usize);
                } else {
                    let n = 1 + r.below(4) as usize;
                    b.extend(r.bytes(n));
                }
                b
            }
            // A byte of the ID or the instruction field changed and the CRC made right again:
            // the parser behind the CRC sees it.
            3 => {
                let mut b = good.clone();
                let body = b.len() - 2;
                let k = 4 + r.below(body as u64 - 4) as usize;
                if k == 5 || k == 6 {
                    // Keep the length field, or the CRC would be looked for elsewhere.
                    b[7] = r.next() as u8;
                } else {
                    b[k] = r.next() as u8;
                }
                let crc = pbt_dynamixel_protocol::crc::crc16(&b[..body]);
                b[body..].copy_from_slice(&crc.to_le_bytes());
                b
            }
            // Untouched.
            _ => good.clone(),
        };
        match decode(&bytes) {
            Ok((p, used)) => {
                accepted += 1;
                assert_eq!(encode(&p), bytes[..used], "accepted bytes re-encode");
            }
            Err(e) => {
                rejected += 1;
                let kind = match e {
                    DecodeError::Incomplete { .. } => "incomplete",
                    DecodeError::Header(_) => "header",
                    DecodeError::Length(_) => "length",
                    DecodeError::Crc { .. } => "crc",
                    DecodeError::Stuffing(_) => "stuffing",
                    DecodeError::Id(_) => "id",
                    DecodeError::Instruction(_) => "instruction",
                    DecodeError::Parameters { .. } => "parameters",
                };
                *kinds.entry(kind).or_insert(0u64) += 1;
            }
        }
        if i % 100 == 0 {
            stream.push(&bytes);
            while let Some(_p) = stream.next_packet() {}
        }
    }
    println!("accepted {accepted}, rejected {rejected}: {kinds:?}");
    assert!(
        accepted > 250_000 && rejected > 450_000,
        "{accepted} / {rejected}"
    );
    for k in [
        "incomplete",
        "header",
        "crc",
        "instruction",
        "parameters",
        "id",
        "stuffing",
    ] {
        assert!(kinds.contains_key(k), "no {k} error seen: {kinds:?}");
    }
}
