//! Instruction and status packets: `FF FF FD 00 | ID | LEN (2) | INST | params… | CRC (2)`,
//! little-endian, `LEN` counting the instruction, the (stuffed) parameters and the CRC. Inside
//! the instruction field every `FF FF FD` is followed by a stuffing `FD`, so that a header
//! never appears inside a packet.

use crate::crc::crc16;
use crate::error::{DecodeError, IdError};

/// The packet header.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];

/// The broadcast ID: every servo acts, none answers (except to PING and the sync/bulk reads).
pub const BROADCAST: Id = Id(0xFE);

/// A servo ID (0–252) or [`BROADCAST`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Id(u8);

impl Id {
    /// The ID `id`, refused when reserved (253, 255) or 253–255 other than broadcast.
    pub fn new(id: u8) -> Result<Id, IdError> {
        match id {
            0..=252 | 0xFE => Ok(Id(id)),
            _ => Err(IdError(id)),
        }
    }

    /// Its byte.
    pub fn get(self) -> u8 {
        self.0
    }

    /// True for the broadcast ID.
    pub fn is_broadcast(self) -> bool {
        self.0 == 0xFE
    }
}

/// What FACTORY_RESET keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FactoryReset {
    /// Everything to factory values (0xFF).
    All,
    /// All but the ID (0x01).
    KeepId,
    /// All but the ID and the baud rate (0x02).
    KeepIdAndBaud,
}

/// An instruction packet's instruction with its parameters.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Instruction {
    /// 0x01: is a servo there? It answers with its model number and firmware version.
    Ping,
    /// 0x02: `length` bytes of the control table from `address`.
    Read {
        /// First address.
        address: u16,
        /// Bytes.
        length: u16,
    },
    /// 0x03: write `data` from `address`.
    Write {
        /// First address.
        address: u16,
        /// The bytes.
        data: Vec<u8>,
    },
    /// 0x04: write later, on ACTION.
    RegWrite {
        /// First address.
        address: u16,
        /// The bytes.
        data: Vec<u8>,
    },
    /// 0x05: carry out the registered write.
    Action,
    /// 0x06: reset the control table.
    FactoryReset(FactoryReset),
    /// 0x08: restart the servo.
    Reboot,
    /// 0x82: the same `length` bytes from `address` of every servo in `ids`, each answering in
    /// turn.
    SyncRead {
        /// First address.
        address: u16,
        /// Bytes per servo.
        length: u16,
        /// The servos, in the order they answer.
        ids: Vec<Id>,
    },
    /// 0x83: `length` bytes from `address` to each servo, its own data.
    SyncWrite {
        /// First address.
        address: u16,
        /// Bytes per servo.
        length: u16,
        /// (servo, its `length` bytes).
        data: Vec<(Id, Vec<u8>)>,
    },
    /// 0x92: each servo its own address and length.
    BulkRead {
        /// (servo, address, length), in the order they answer.
        reads: Vec<(Id, u16, u16)>,
    },
    /// 0x93: each servo its own address and data.
    BulkWrite {
        /// (servo, address, data).
        writes: Vec<(Id, u16, Vec<u8>)>,
    },
}

impl Instruction {
    /// The instruction byte.
    pub fn code(&self) -> u8 {
        match self {
            Instruction::Ping => 0x01,
            Instruction::Read { .. } => 0x02,
            Instruction::Write { .. } => 0x03,
            Instruction::RegWrite { .. } => 0x04,
            Instruction::Action => 0x05,
            Instruction::FactoryReset(_) => 0x06,
            Instruction::Reboot => 0x08,
            Instruction::SyncRead { .. } => 0x82,
            Instruction::SyncWrite { .. } => 0x83,
            Instruction::BulkRead { .. } => 0x92,
            Instruction::BulkWrite { .. } => 0x93,
        }
    }

    /// The instruction's name as ROBOTIS writes it.
    pub fn name(&self) -> &'static str {
        name_of(self.code())
    }

    fn params(&self, out: &mut Vec<u8>) {
        let le = |out: &mut Vec<u8>, v: u16| out.extend_from_slice(&v.to_le_bytes());
        match self {
            Instruction::Ping | Instruction::Action | Instruction::Reboot => {}
            Instruction::Read { address, length } => {
                le(out, *address);
                le(out, *length);
            }
            Instruction::Write { address, data } | Instruction::RegWrite { address, data } => {
                le(out, *address);
                out.extend_from_slice(data);
            }
            Instruction::FactoryReset(k) => out.push(match k {
                FactoryReset::All => 0xFF,
                FactoryReset::KeepId => 0x01,
                FactoryReset::KeepIdAndBaud => 0x02,
            }),
            Instruction::SyncRead {
                address,
                length,
                ids,
            } => {
                le(out, *address);
                le(out, *length);
                out.extend(ids.iter().map(|i| i.0));
            }
            Instruction::SyncWrite {
                address,
                length,
                data,
            } => {
                le(out, *address);
                le(out, *length);
                for (id, d) in data {
                    out.push(id.0);
                    out.extend_from_slice(d);
                }
            }
            Instruction::BulkRead { reads } => {
                for (id, a, l) in reads {
                    out.push(id.0);
                    le(out, *a);
                    le(out, *l);
                }
            }
            Instruction::BulkWrite { writes } => {
                for (id, a, d) in writes {
                    out.push(id.0);
                    le(out, *a);
                    le(out, d.len() as u16);
                    out.extend_from_slice(d);
                }
            }
        }
    }
}

fn name_of(code: u8) -> &'static str {
    match code {
        0x01 => "PING",
        0x02 => "READ",
        0x03 => "WRITE",
        0x04 => "REG_WRITE",
        0x05 => "ACTION",
        0x06 => "FACTORY_RESET",
        0x08 => "REBOOT",
        0x55 => "STATUS",
        0x82 => "SYNC_READ",
        0x83 => "SYNC_WRITE",
        0x92 => "BULK_READ",
        0x93 => "BULK_WRITE",
        _ => "?",
    }
}

/// The error numbers of a status packet's error byte (its low 7 bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// 0x01: the instruction failed.
    ResultFail,
    /// 0x02: an undefined instruction, or ACTION without REG_WRITE.
    Instruction,
    /// 0x03: the packet's CRC was wrong.
    Crc,
    /// 0x04: data out of the address's range.
    DataRange,
    /// 0x05: data shorter than the address needs.
    DataLength,
    /// 0x06: data beyond the limit (e.g. past Max Position Limit).
    DataLimit,
    /// 0x07: a read-only address written, a write-only one read, or EEPROM written with torque on.
    Access,
    /// Another number.
    Other(u8),
}

impl ErrorKind {
    fn from_number(n: u8) -> Option<ErrorKind> {
        Some(match n {
            0 => return None,
            1 => ErrorKind::ResultFail,
            2 => ErrorKind::Instruction,
            3 => ErrorKind::Crc,
            4 => ErrorKind::DataRange,
            5 => ErrorKind::DataLength,
            6 => ErrorKind::DataLimit,
            7 => ErrorKind::Access,
            n => ErrorKind::Other(n),
        })
    }

    fn number(self) -> u8 {
        match self {
            ErrorKind::ResultFail => 1,
            ErrorKind::Instruction => 2,
            ErrorKind::Crc => 3,
            ErrorKind::DataRange => 4,
            ErrorKind::DataLength => 5,
            ErrorKind::DataLimit => 6,
            ErrorKind::Access => 7,
            ErrorKind::Other(n) => n & 0x7F,
        }
    }
}

impl std::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = match self {
            ErrorKind::ResultFail => "result fail",
            ErrorKind::Instruction => "instruction error",
            ErrorKind::Crc => "CRC error",
            ErrorKind::DataRange => "data range error",
            ErrorKind::DataLength => "data length error",
            ErrorKind::DataLimit => "data limit error",
            ErrorKind::Access => "access error",
            ErrorKind::Other(_) => "unknown error",
        };
        write!(f, "{what} (0x{:02X})", self.number())
    }
}

/// A status packet's error byte: the alert bit (read Hardware Error Status, address 70, for the
/// cause) and the error number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StatusError {
    /// Bit 7: the servo has a hardware error.
    pub alert: bool,
    /// Bits 0–6, `None` for 0.
    pub kind: Option<ErrorKind>,
}

impl StatusError {
    /// From the byte.
    pub fn from_byte(b: u8) -> StatusError {
        StatusError {
            alert: b & 0x80 != 0,
            kind: ErrorKind::from_number(b & 0x7F),
        }
    }

    /// The byte.
    pub fn byte(self) -> u8 {
        u8::from(self.alert) << 7 | self.kind.map_or(0, ErrorKind::number)
    }

    /// No error and no alert.
    pub fn is_ok(self) -> bool {
        !self.alert && self.kind.is_none()
    }
}

/// A Protocol 2.0 packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Packet {
    /// From the controller to servo `id` (or [`BROADCAST`]).
    Instruction {
        /// The addressee.
        id: Id,
        /// What to do.
        instruction: Instruction,
    },
    /// A servo's answer (instruction 0x55).
    Status {
        /// The servo answering.
        id: Id,
        /// Its error byte.
        error: StatusError,
        /// The data (a read's bytes; PING: model number (2) and firmware version (1)).
        params: Vec<u8>,
    },
}

/// The packet as bytes, stuffed, with its CRC.
pub fn encode(p: &Packet) -> Vec<u8> {
    let mut out = Vec::with_capacity(16);
    encode_into(p, &mut out);
    out
}

/// [`encode`] appending to `out` (a cycle's buffer reused without allocating).
pub fn encode_into(p: &Packet, out: &mut Vec<u8>) {
    let start = out.len();
    out.extend_from_slice(&HEADER);
    let (id, first) = match p {
        Packet::Instruction { id, instruction } => (id.0, instruction.code()),
        Packet::Status { id, .. } => (id.0, 0x55),
    };
    out.push(id);
    out.extend_from_slice(&[0, 0]);
    let field = out.len();
    out.push(first);
    match p {
        Packet::Instruction { instruction, .. } => instruction.params(out),
        Packet::Status { error, params, .. } => {
            out.push(error.byte());
            out.extend_from_slice(params);
        }
    }
    stuff_in_place(out, field);
    let len = (out.len() - field + 2) as u16;
    out[start + 5..start + 7].copy_from_slice(&len.to_le_bytes());
    let crc = crc16(&out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
}

/// Inserts the stuffing `FD` after every `FF FF FD` of `buf[from..]`.
fn stuff_in_place(buf: &mut Vec<u8>, from: usize) {
    let mut i = from;
    while i + 2 < buf.len() {
        if buf[i] == 0xFF && buf[i + 1] == 0xFF && buf[i + 2] == 0xFD {
            buf.insert(i + 3, 0xFD);
            i += 4;
        } else {
            i += 1;
        }
    }
}

/// The instruction field without its stuffing; the offset of a lone `FF FF FD` if there is one.
fn unstuff(field: &[u8]) -> Result<Vec<u8>, DecodeError> {
    let mut out = Vec::with_capacity(field.len());
    let mut i = 0;
    while i < field.len() {
        if i + 2 < field.len() && field[i] == 0xFF && field[i + 1] == 0xFF && field[i + 2] == 0xFD {
            if field.get(i + 3) != Some(&0xFD) {
                return Err(DecodeError::Stuffing(i));
            }
            out.extend_from_slice(&[0xFF, 0xFF, 0xFD]);
            i += 4;
        } else {
            out.push(field[i]);
            i += 1;
        }
    }
    Ok(out)
}

/// The packet at the start of `bytes` and how many bytes it took.
pub fn decode(bytes: &[u8]) -> Result<(Packet, usize), DecodeError> {
    if bytes.len() < 7 {
        if !HEADER.starts_with(&bytes[..bytes.len().min(4)]) {
            return Err(DecodeError::Header(bytes[..bytes.len().min(4)].to_vec()));
        }
        return Err(DecodeError::Incomplete {
            have: bytes.len(),
            need: 10,
        });
    }
    if bytes[..4] != HEADER {
        return Err(DecodeError::Header(bytes[..4].to_vec()));
    }
    let len = u16::from_le_bytes([bytes[5], bytes[6]]);
    if len < 3 {
        return Err(DecodeError::Length(len));
    }
    let total = 7 + usize::from(len);
    if bytes.len() < total {
        return Err(DecodeError::Incomplete {
            have: bytes.len(),
            need: total,
        });
    }
    let received = u16::from_le_bytes([bytes[total - 2], bytes[total - 1]]);
    let computed = crc16(&bytes[..total - 2]);
    if received != computed {
        return Err(DecodeError::Crc { received, computed });
    }
    let id = Id::new(bytes[4]).map_err(|e| DecodeError::Id(e.0))?;
    let field = unstuff(&bytes[7..total - 2])?;
    let (code, params) = (field[0], &field[1..]);
    let packet = if code == 0x55 {
        let (&err, data) = params.split_first().ok_or(DecodeError::Parameters {
            instruction: "STATUS",
            reason: "no error byte".into(),
        })?;
        Packet::Status {
            id,
            error: StatusError::from_byte(err),
            params: data.to_vec(),
        }
    } else {
        Packet::Instruction {
            id,
            instruction: parse_instruction(code, params)?,
        }
    };
    Ok((packet, total))
}

fn parse_instruction(code: u8, p: &[u8]) -> Result<Instruction, DecodeError> {
    let name = name_of(code);
    let bad = |reason: String| DecodeError::Parameters {
        instruction: name,
        reason,
    };
    let u16_at = |i: usize| u16::from_le_bytes([p[i], p[i + 1]]);
    let exactly = |n: usize| {
        if p.len() == n {
            Ok(())
        } else {
            Err(bad(format!("{} parameter bytes, {n} expected", p.len())))
        }
    };
    let at_least = |n: usize| {
        if p.len() >= n {
            Ok(())
        } else {
            Err(bad(format!(
                "{} parameter bytes, at least {n} expected",
                p.len()
            )))
        }
    };
    let id = |b: u8| Id::new(b).map_err(|e| bad(e.to_string()));
    Ok(match code {
        0x01 => {
            exactly(0)?;
            Instruction::Ping
        }
        0x05 => {
            exactly(0)?;
            Instruction::Action
        }
        0x08 => {
            exactly(0)?;
            Instruction::Reboot
        }
        0x02 => {
            exactly(4)?;
            Instruction::Read {
                address: u16_at(0),
                length: u16_at(2),
            }
        }
        0x03 | 0x04 => {
            at_least(3)?;
            let (address, data) = (u16_at(0), p[2..].to_vec());
            if code == 0x03 {
                Instruction::Write { address, data }
            } else {
                Instruction::RegWrite { address, data }
            }
        }
        0x06 => {
            exactly(1)?;
            Instruction::FactoryReset(match p[0] {
                0xFF => FactoryReset::All,
                0x01 => FactoryReset::KeepId,
                0x02 => FactoryReset::KeepIdAndBaud,
                other => return Err(bad(format!("reset option {other:#04x}"))),
            })
        }
        0x82 => {
            at_least(5)?;
            Instruction::SyncRead {
                address: u16_at(0),
                length: u16_at(2),
                ids: p[4..].iter().map(|&b| id(b)).collect::<Result<_, _>>()?,
            }
        }
        0x83 => {
            at_least(4)?;
            let (address, length) = (u16_at(0), u16_at(2));
            let per = 1 + usize::from(length);
            let rest = &p[4..];
            if length == 0 || rest.is_empty() || rest.len() % per != 0 {
                return Err(bad(format!(
                    "{} data bytes are not whole records of 1 + {length}",
                    rest.len()
                )));
            }
            Instruction::SyncWrite {
                address,
                length,
                data: rest
                    .chunks(per)
                    .map(|c| Ok((id(c[0])?, c[1..].to_vec())))
                    .collect::<Result<_, DecodeError>>()?,
            }
        }
        0x92 => {
            if p.is_empty() || p.len() % 5 != 0 {
                return Err(bad(format!(
                    "{} parameter bytes are not whole records of 5",
                    p.len()
                )));
            }
            Instruction::BulkRead {
                reads: p
                    .chunks(5)
                    .map(|c| {
                        Ok((
                            id(c[0])?,
                            u16::from_le_bytes([c[1], c[2]]),
                            u16::from_le_bytes([c[3], c[4]]),
                        ))
                    })
                    .collect::<Result<_, DecodeError>>()?,
            }
        }
        0x93 => {
            let mut writes = Vec::new();
            let mut i = 0;
            while i < p.len() {
                if p.len() - i < 5 {
                    return Err(bad(format!("a record cut short at byte {i}")));
                }
                let (a, l) = (
                    u16::from_le_bytes([p[i + 1], p[i + 2]]),
                    usize::from(u16::from_le_bytes([p[i + 3], p[i + 4]])),
                );
                if p.len() - i - 5 < l {
                    return Err(bad(format!("record at byte {i} wants {l} data bytes")));
                }
                writes.push((id(p[i])?, a, p[i + 5..i + 5 + l].to_vec()));
                i += 5 + l;
            }
            if writes.is_empty() {
                return Err(bad("no records".into()));
            }
            Instruction::BulkWrite { writes }
        }
        other => return Err(DecodeError::Instruction(other)),
    })
}

/// Packets out of a byte stream (a serial port's reads in any pieces): bytes before a header
/// and packets that fail their CRC are skipped, and counted.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    skipped: u64,
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// Appends bytes read from the line.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes thrown away so far (garbage, broken packets).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// The next whole packet, or an error for bytes that are not one (they are dropped), or
    /// `None` until more bytes come.
    pub fn next_packet(&mut self) -> Option<Result<Packet, DecodeError>> {
        let start = (0..self.buf.len())
            .find(|&i| HEADER.starts_with(&self.buf[i..(i + 4).min(self.buf.len())]));
        match start {
            Some(0) => {}
            Some(i) => {
                self.skipped += i as u64;
                self.buf.drain(..i);
            }
            None => {
                self.skipped += self.buf.len() as u64;
                self.buf.clear();
                return None;
            }
        }
        match decode(&self.buf) {
            Ok((p, used)) => {
                self.buf.drain(..used);
                Some(Ok(p))
            }
            Err(DecodeError::Incomplete { .. }) => None,
            Err(e) => {
                // Not a packet here: resynchronise on the next header.
                self.skipped += 1;
                self.buf.drain(..1);
                Some(Err(e))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(n: u8) -> Id {
        Id::new(n).unwrap()
    }

    #[test]
    fn the_manuals_examples() {
        // ROBOTIS e-Manual, Protocol 2.0: PING to ID 1 and a servo's answer (model 1030, v38).
        assert_eq!(
            encode(&Packet::Instruction {
                id: id(1),
                instruction: Instruction::Ping
            }),
            [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E]
        );
        let status = [
            0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26, 0x65, 0x5D,
        ];
        let (p, n) = decode(&status).unwrap();
        assert_eq!(n, status.len());
        assert_eq!(
            p,
            Packet::Status {
                id: id(1),
                error: StatusError::default(),
                params: vec![0x06, 0x04, 0x26]
            }
        );
        assert_eq!(encode(&p), status);
    }

    #[test]
    fn stuffing_is_added_counted_in_the_length_and_removed() {
        let p = Packet::Instruction {
            id: id(1),
            instruction: Instruction::Write {
                address: 116,
                data: vec![0xFF, 0xFF, 0xFD, 0x00],
            },
        };
        let b = encode(&p);
        // INST, 2 address bytes, 4 data bytes + 1 stuffing byte, 2 CRC bytes.
        assert_eq!(u16::from_le_bytes([b[5], b[6]]), 1 + 2 + 5 + 2);
        assert_eq!(&b[10..15], &[0xFF, 0xFF, 0xFD, 0xFD, 0x00]);
        assert_eq!(decode(&b).unwrap().0, p);
        // A lone FF FF FD inside is refused (after a correct CRC over it).
        let mut bad = b[..b.len() - 2].to_vec();
        bad.remove(13);
        bad[5] -= 1;
        let crc = crc16(&bad);
        bad.extend_from_slice(&crc.to_le_bytes());
        assert_eq!(decode(&bad), Err(DecodeError::Stuffing(3)));
    }

    #[test]
    fn the_error_byte() {
        let e = StatusError::from_byte(0x84);
        assert!(e.alert);
        assert_eq!(e.kind, Some(ErrorKind::DataRange));
        assert_eq!(e.byte(), 0x84);
        assert!(StatusError::from_byte(0).is_ok());
        assert_eq!(StatusError::from_byte(0x07).kind, Some(ErrorKind::Access));
    }

    #[test]
    fn the_decoder_skips_garbage_and_waits_for_the_rest() {
        let ping = encode(&Packet::Instruction {
            id: id(7),
            instruction: Instruction::Ping,
        });
        let mut d = Decoder::new();
        d.push(&[0x00, 0x12, 0xFF]);
        d.push(&ping[..5]);
        assert!(d.next_packet().is_none());
        d.push(&ping[5..]);
        assert!(matches!(
            d.next_packet(),
            Some(Ok(Packet::Instruction {
                instruction: Instruction::Ping,
                ..
            }))
        ));
        assert_eq!(d.skipped(), 3);
        let mut broken = ping.clone();
        broken[8] ^= 1;
        d.push(&broken);
        d.push(&ping);
        assert!(matches!(
            d.next_packet(),
            Some(Err(DecodeError::Crc { .. }))
        ));
        assert!(matches!(d.next_packet(), Some(Ok(_))));
        assert!(d.next_packet().is_none());
    }
}
