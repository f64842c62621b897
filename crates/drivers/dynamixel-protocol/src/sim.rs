//! Simulated X-series servos on one bus, at the byte level: instruction packets in, status
//! packets out, each servo with its whole control table (factory defaults), its own position
//! loop and the protocol's errors. Pure: the caller moves bytes (`pbt dxl sim` puts this on a
//! pseudo-terminal) and time.

use crate::control_table::{model, table, Access, Item};
use crate::packet::{encode_into, Decoder, ErrorKind, Id, Instruction, Packet, StatusError};

/// Bytes of the control table modelled (addresses 0–146).
pub const TABLE_LEN: usize = 147;

/// One simulated servo.
#[derive(Debug, Clone)]
pub struct SimServo {
    model: u16,
    items: Vec<Item>,
    table: [u8; TABLE_LEN],
    registered: Option<(u16, Vec<u8>)>,
    /// Position in counts, continuous.
    position: f64,
    /// Velocity in counts per second.
    velocity: f64,
    /// Moved from outside ([`SimServo::set_measured`]) instead of by its own position loop.
    external: bool,
}

fn put(t: &mut [u8], address: usize, size: usize, value: i64) {
    t[address..address + size].copy_from_slice(&value.to_le_bytes()[..size]);
}

fn get(t: &[u8], address: usize, size: usize) -> i64 {
    let mut v = 0u64;
    for k in 0..size {
        v |= u64::from(t[address + k]) << (8 * k);
    }
    let shift = 64 - 8 * size as u32;
    ((v << shift) as i64) >> shift
}

impl SimServo {
    /// A servo of `model_number` (XM430-W350 or XL430-W250) at its factory defaults with `id`,
    /// its shaft at `position` counts.
    pub fn new(model_number: u16, id: Id, position: i32) -> Option<SimServo> {
        let items = table(model_number)?;
        let mut s = SimServo {
            model: model_number,
            items,
            table: [0; TABLE_LEN],
            registered: None,
            position: f64::from(position),
            velocity: 0.0,
            external: false,
        };
        s.factory_reset(false, false);
        s.table[7] = id.get();
        s.sync_present();
        Some(s)
    }

    /// Its ID.
    pub fn id(&self) -> u8 {
        self.table[7]
    }

    /// The raw value of the item at `address` (its size from the table).
    pub fn value(&self, address: u16) -> Option<i64> {
        let i = self.items.iter().find(|i| i.address == address)?;
        Some(get(&self.table, address.into(), i.size.into()))
    }

    /// Puts the shaft at `position` counts, at rest (a simulation that starts where a running
    /// module is).
    pub fn place(&mut self, position: f64) {
        self.position = position;
        self.velocity = 0.0;
        self.sync_present();
    }

    /// Writes `bytes` into the table from `address` as a setup tool would have before (the
    /// Baud Rate, the Return Delay Time…): no torque lock, no reply. Bytes past the modelled
    /// table are dropped.
    pub fn preset(&mut self, address: u16, bytes: &[u8]) {
        for (k, b) in bytes.iter().enumerate() {
            if let Some(t) = self.table.get_mut(usize::from(address) + k) {
                *t = *b;
            }
        }
    }

    /// Hands the motion to someone else (a physics simulation): [`SimServo::advance`] no
    /// longer moves the shaft, [`SimServo::set_measured`] does; the protocol stays the servo's.
    pub fn set_external(&mut self, external: bool) {
        self.external = external;
    }

    /// The shaft measured from outside: position in counts, velocity in counts per second,
    /// Present Current in mA (the XM430's; the XL430 reports load instead, left at 0) and
    /// temperature in °C.
    pub fn set_measured(&mut self, position: f64, velocity: f64, current_ma: f64, temp_c: f64) {
        self.position = position;
        self.velocity = velocity;
        if self.model == crate::control_table::model::XM430_W350 {
            let raw = (current_ma / crate::control_table::CURRENT_MA).round();
            put(&mut self.table, 126, 2, raw.clamp(-32768.0, 32767.0) as i64);
        }
        self.table[146] = temp_c.round().clamp(0.0, 255.0) as u8;
        self.sync_present();
    }

    /// What its own position loop would do: `Some((goal, velocity limit))` in counts and counts
    /// per second while the torque is on in position mode (the limit: Profile Velocity, else
    /// Velocity Limit), `None` with the torque off.
    pub fn position_target(&self) -> Option<(i64, f64)> {
        if self.table[64] != 1 || !matches!(self.table[11], 3 | 4) {
            return None;
        }
        let goal = get(&self.table, 116, 4);
        let profile = get(&self.table, 112, 4);
        let limit = if profile > 0 {
            profile
        } else {
            get(&self.table, 44, 4)
        };
        Some((goal, limit as f64 * 0.229 * 4096.0 / 60.0))
    }

    /// Sets Hardware Error Status (address 70) bits, e.g. 0x04 overheating; the servo turns its
    /// torque off, as the real one does on a shutdown condition.
    pub fn raise_hardware_error(&mut self, bits: u8) {
        self.table[70] |= bits;
        if self.table[63] & bits != 0 {
            self.table[64] = 0;
        }
    }

    fn factory_reset(&mut self, keep_id: bool, keep_baud: bool) {
        let (id, baud) = (self.table[7], self.table[8]);
        let t = &mut self.table;
        *t = [0; TABLE_LEN];
        put(t, 0, 2, i64::from(self.model));
        t[6] = 46;
        t[7] = 1;
        t[8] = 1; // 57 600 baud
        t[9] = 250; // 500 µs
        t[11] = 3; // position control
        t[12] = 255;
        t[13] = 2;
        put(t, 24, 4, 10);
        t[31] = 80;
        put(t, 32, 2, 160);
        put(t, 34, 2, 95);
        put(t, 36, 2, 885);
        if self.model == model::XM430_W350 {
            put(t, 38, 2, 1193);
            put(t, 44, 4, 200);
        } else {
            put(t, 44, 4, 265);
        }
        put(t, 48, 4, 4095);
        t[63] = 52;
        t[68] = 2;
        put(t, 76, 2, 1920);
        put(t, 78, 2, 100);
        put(t, 84, 2, 800);
        put(t, 144, 2, 120);
        t[146] = 30;
        if keep_id {
            t[7] = id;
        }
        if keep_baud {
            t[8] = baud;
        }
        let p = self.position.round() as i64;
        put(&mut self.table, 116, 4, p);
        self.sync_present();
    }

    fn sync_present(&mut self) {
        let p = self.position.round() as i64;
        put(&mut self.table, 132, 4, p);
        let v = (self.velocity * 60.0 / 4096.0 / 0.229).round() as i64;
        put(&mut self.table, 128, 4, v);
        self.table[122] = u8::from(self.velocity.abs() > 1.0);
    }

    /// Advances the servo's own position loop by `dt` `[s]`: with torque on it goes to Goal
    /// Position at Profile Velocity (Velocity Limit when 0).
    pub fn advance(&mut self, dt: f64) {
        if self.external {
            return;
        }
        let on = self.table[64] == 1;
        if on && matches!(self.table[11], 3 | 4) {
            let goal = get(&self.table, 116, 4) as f64;
            let profile = get(&self.table, 112, 4);
            let limit = if profile > 0 {
                profile
            } else {
                get(&self.table, 44, 4)
            };
            // rev/min → counts/s.
            let vmax = limit as f64 * 0.229 * 4096.0 / 60.0;
            let err = goal - self.position;
            let v = (err * 20.0).clamp(-vmax, vmax);
            self.position += v * dt;
            if (goal - self.position).signum() != err.signum() {
                self.position = goal;
            }
            self.velocity = v;
        } else {
            self.velocity = 0.0;
        }
        self.sync_present();
    }

    fn item_at(&self, address: usize) -> Option<&Item> {
        self.items.iter().find(|i| {
            usize::from(i.address) <= address
                && address < usize::from(i.address) + usize::from(i.size)
        })
    }

    /// Bytes of the table from `address`, refused where no item is.
    fn read(&self, address: u16, length: u16) -> Result<Vec<u8>, ErrorKind> {
        let (a, n) = (usize::from(address), usize::from(length));
        if n == 0 || a + n > TABLE_LEN {
            return Err(ErrorKind::Access);
        }
        Ok(self.table[a..a + n].to_vec())
    }

    fn write(&mut self, address: u16, data: &[u8]) -> Result<(), ErrorKind> {
        let a = usize::from(address);
        if data.is_empty() || a + data.len() > TABLE_LEN {
            return Err(ErrorKind::Access);
        }
        // Every byte must belong to a writable item, written whole.
        let mut k = a;
        while k < a + data.len() {
            let item = *self.item_at(k).ok_or(ErrorKind::Access)?;
            let (ia, is) = (usize::from(item.address), usize::from(item.size));
            if item.access == Access::R {
                return Err(ErrorKind::Access);
            }
            if ia < a || ia + is > a + data.len() {
                return Err(ErrorKind::DataLength);
            }
            if ia < 64 && self.table[64] == 1 {
                // EEPROM is locked while the torque is on.
                return Err(ErrorKind::Access);
            }
            let v = get(data, ia - a, is);
            if ia == 116 {
                let (min, max) = (get(&self.table, 52, 4), get(&self.table, 48, 4));
                if self.table[11] == 3 && !(min..=max).contains(&v) {
                    return Err(ErrorKind::DataLimit);
                }
            }
            if ia == 7 && v > 252 {
                return Err(ErrorKind::DataRange);
            }
            k = ia + is;
        }
        self.table[a..a + data.len()].copy_from_slice(data);
        Ok(())
    }
}

/// Servos sharing one bus.
#[derive(Debug, Default)]
pub struct SimBus {
    servos: Vec<SimServo>,
    decoder: Decoder,
    /// Instruction packets handled.
    pub handled: u64,
}

impl SimBus {
    /// An empty bus.
    pub fn new() -> SimBus {
        SimBus::default()
    }

    /// Puts a servo on the bus.
    pub fn add(&mut self, servo: SimServo) {
        self.servos.push(servo);
    }

    /// Takes the servo with `id` off the bus (it falls silent).
    pub fn remove(&mut self, id: u8) -> Option<SimServo> {
        let i = self.servos.iter().position(|s| s.id() == id)?;
        Some(self.servos.remove(i))
    }

    /// The servo with `id`.
    pub fn servo(&mut self, id: u8) -> Option<&mut SimServo> {
        self.servos.iter_mut().find(|s| s.id() == id)
    }

    /// Advances every servo by `dt` `[s]`.
    pub fn advance(&mut self, dt: f64) {
        for s in &mut self.servos {
            s.advance(dt);
        }
    }

    /// Takes bytes from the line; returns the bytes the servos send back (status packets in
    /// the order the protocol has them answer).
    pub fn receive(&mut self, bytes: &[u8]) -> Vec<u8> {
        self.decoder.push(bytes);
        let mut out = Vec::new();
        while let Some(p) = self.decoder.next_packet() {
            if let Ok(Packet::Instruction { id, instruction }) = p {
                self.handled += 1;
                self.handle(id, &instruction, &mut out);
            }
        }
        out
    }

    fn handle(&mut self, to: Id, ins: &Instruction, out: &mut Vec<u8>) {
        let answer = |out: &mut Vec<u8>, id: u8, r: Result<Vec<u8>, ErrorKind>, alert: bool| {
            let (error, params) = match r {
                Ok(p) => (StatusError { alert, kind: None }, p),
                Err(k) => (
                    StatusError {
                        alert,
                        kind: Some(k),
                    },
                    Vec::new(),
                ),
            };
            let id = Id::new(id).expect("a servo's ID is valid");
            encode_into(&Packet::Status { id, error, params }, out);
        };
        match ins {
            Instruction::SyncRead {
                address,
                length,
                ids,
            } => {
                for want in ids {
                    if let Some(s) = self.servos.iter().find(|s| s.id() == want.get()) {
                        let alert = s.table[70] != 0;
                        answer(out, s.id(), s.read(*address, *length), alert);
                    }
                }
                return;
            }
            Instruction::BulkRead { reads } => {
                for (want, a, l) in reads {
                    if let Some(s) = self.servos.iter().find(|s| s.id() == want.get()) {
                        let alert = s.table[70] != 0;
                        answer(out, s.id(), s.read(*a, *l), alert);
                    }
                }
                return;
            }
            Instruction::SyncWrite { address, data, .. } => {
                for (id, d) in data {
                    if let Some(s) = self.servos.iter_mut().find(|s| s.id() == id.get()) {
                        let _ = s.write(*address, d);
                    }
                }
                return;
            }
            Instruction::BulkWrite { writes } => {
                for (id, a, d) in writes {
                    if let Some(s) = self.servos.iter_mut().find(|s| s.id() == id.get()) {
                        let _ = s.write(*a, d);
                    }
                }
                return;
            }
            _ => {}
        }
        for s in self
            .servos
            .iter_mut()
            .filter(|s| to.is_broadcast() || s.id() == to.get())
        {
            let id = s.id();
            let r = match ins {
                Instruction::Ping => {
                    let m = s.model.to_le_bytes();
                    Ok(vec![m[0], m[1], s.table[6]])
                }
                Instruction::Read { address, length } => s.read(*address, *length),
                Instruction::Write { address, data } => s.write(*address, data).map(|_| vec![]),
                Instruction::RegWrite { address, data } => {
                    s.registered = Some((*address, data.clone()));
                    s.table[69] = 1;
                    Ok(vec![])
                }
                Instruction::Action => match s.registered.take() {
                    Some((a, d)) => {
                        s.table[69] = 0;
                        s.write(a, &d).map(|_| vec![])
                    }
                    None => Err(ErrorKind::Instruction),
                },
                Instruction::FactoryReset(k) => {
                    use crate::packet::FactoryReset as F;
                    let (keep_id, keep_baud) = match k {
                        F::All => (false, false),
                        F::KeepId => (true, false),
                        F::KeepIdAndBaud => (true, true),
                    };
                    s.factory_reset(keep_id, keep_baud);
                    Ok(vec![])
                }
                Instruction::Reboot => {
                    s.table[64] = 0;
                    s.table[70] = 0;
                    Ok(vec![])
                }
                _ => Err(ErrorKind::Instruction),
            };
            // Broadcast: only PING is answered; Status Return Level 1 answers PING and READ,
            // 0 only PING.
            let level = s.table[68];
            let reply = matches!(ins, Instruction::Ping)
                || (!to.is_broadcast()
                    && (level >= 2 || (level == 1 && matches!(ins, Instruction::Read { .. }))));
            let alert = s.table[70] != 0;
            if reply {
                answer(out, id, r, alert);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::packet::{decode, encode};

    fn bus() -> SimBus {
        let mut b = SimBus::new();
        b.add(SimServo::new(model::XM430_W350, Id::new(1).unwrap(), 2048).unwrap());
        b.add(SimServo::new(model::XL430_W250, Id::new(2).unwrap(), 1000).unwrap());
        b
    }

    fn ask(b: &mut SimBus, id: u8, ins: Instruction) -> Vec<Packet> {
        let bytes = b.receive(&encode(&Packet::Instruction {
            id: Id::new(id).unwrap(),
            instruction: ins,
        }));
        let mut out = Vec::new();
        let mut at = 0;
        while at < bytes.len() {
            let (p, n) = decode(&bytes[at..]).unwrap();
            out.push(p);
            at += n;
        }
        out
    }

    fn params(p: &Packet) -> (StatusError, Vec<u8>) {
        match p {
            Packet::Status { error, params, .. } => (*error, params.clone()),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn ping_read_write_and_the_position_loop() {
        let mut b = bus();
        let r = ask(&mut b, 0xFE, Instruction::Ping);
        assert_eq!(r.len(), 2, "both answer a broadcast ping");
        assert_eq!(params(&r[0]).1, vec![0xFC, 0x03, 46]);
        let r = ask(
            &mut b,
            1,
            Instruction::Read {
                address: 132,
                length: 4,
            },
        );
        assert_eq!(params(&r[0]).1, 2048i32.to_le_bytes());
        // Goal with torque off: stays.
        ask(
            &mut b,
            1,
            Instruction::Write {
                address: 116,
                data: 3000i32.to_le_bytes().to_vec(),
            },
        );
        b.advance(0.5);
        assert_eq!(b.servo(1).unwrap().value(132), Some(2048));
        ask(
            &mut b,
            1,
            Instruction::Write {
                address: 64,
                data: vec![1],
            },
        );
        for _ in 0..2000 {
            b.advance(0.001);
        }
        assert_eq!(b.servo(1).unwrap().value(132), Some(3000));
        // EEPROM locked with torque on; read-only items refused; past the limit refused.
        let e = |r: Vec<Packet>| params(&r[0]).0.kind;
        assert_eq!(
            e(ask(
                &mut b,
                1,
                Instruction::Write {
                    address: 11,
                    data: vec![1]
                }
            )),
            Some(ErrorKind::Access)
        );
        assert_eq!(
            e(ask(
                &mut b,
                1,
                Instruction::Write {
                    address: 132,
                    data: vec![0; 4]
                }
            )),
            Some(ErrorKind::Access)
        );
        assert_eq!(
            e(ask(
                &mut b,
                1,
                Instruction::Write {
                    address: 116,
                    data: 5000i32.to_le_bytes().to_vec()
                }
            )),
            Some(ErrorKind::DataLimit)
        );
        assert_eq!(
            e(ask(
                &mut b,
                1,
                Instruction::Write {
                    address: 116,
                    data: vec![0; 2]
                }
            )),
            Some(ErrorKind::DataLength)
        );
        assert_eq!(
            e(ask(&mut b, 1, Instruction::Action)),
            Some(ErrorKind::Instruction)
        );
    }

    #[test]
    fn sync_and_bulk_reads_answer_in_order() {
        let mut b = bus();
        let r = ask(
            &mut b,
            0xFE,
            Instruction::SyncRead {
                address: 132,
                length: 4,
                ids: vec![Id::new(2).unwrap(), Id::new(1).unwrap()],
            },
        );
        assert_eq!(r.len(), 2);
        assert_eq!(params(&r[0]).1, 1000i32.to_le_bytes());
        assert_eq!(params(&r[1]).1, 2048i32.to_le_bytes());
        ask(
            &mut b,
            0xFE,
            Instruction::SyncWrite {
                address: 64,
                length: 1,
                data: vec![
                    (Id::new(1).unwrap(), vec![1]),
                    (Id::new(2).unwrap(), vec![1]),
                ],
            },
        );
        assert_eq!(b.servo(2).unwrap().value(64), Some(1));
        let r = ask(
            &mut b,
            0xFE,
            Instruction::BulkRead {
                reads: vec![(Id::new(1).unwrap(), 0, 2), (Id::new(2).unwrap(), 146, 1)],
            },
        );
        assert_eq!(params(&r[0]).1, 1020u16.to_le_bytes());
        assert_eq!(params(&r[1]).1, vec![30]);
        // A hardware error shows as the alert bit in every answer.
        b.servo(2).unwrap().raise_hardware_error(0x04);
        let r = ask(
            &mut b,
            2,
            Instruction::Read {
                address: 70,
                length: 1,
            },
        );
        assert!(params(&r[0]).0.alert);
        assert_eq!(params(&r[0]).1, vec![0x04]);
        assert_eq!(
            b.servo(2).unwrap().value(64),
            Some(0),
            "overheating shuts the torque off"
        );
    }
}
