//! One module's servos on one line: configure (PING each servo, check its model and limits
//! against the config, check that a cycle's exchange fits the cycle), activate (position
//! control, goal = present, torque on), the non-blocking cycle, deactivate (torque off).
//!
//! Each cycle is one exchange on the half-duplex bus: `write` sends one SYNC_WRITE of every
//! servo's profile velocity and goal position (addresses 112–119) and one SYNC_READ of its
//! present state (126–146: current, velocity, position, input voltage, temperature); `read`
//! takes the answers that have arrived. Nothing is sent while answers are still due (the servos
//! own the line then): the next command waits for the exchange to end. A servo that has not
//! answered within the reply timeout is a fault. A status packet with the alert bit makes the
//! next exchange a SYNC_READ of Hardware Error Status (70), whose bits are the fault's reason.

use std::time::{Duration, Instant};

use pbt_dynamixel_protocol::{
    encode_into, Decoder, Id, Instruction, Packet, StatusError, BROADCAST,
};

use crate::config::{model_name, DriverConfig, Servo};
use crate::line::{Line, LineError};

/// First address of the state block each cycle reads.
pub const STATE_ADDRESS: u16 = 126;
/// Its length: Present Current (126) to Present Temperature (146).
pub const STATE_LEN: u16 = 21;
/// First address each cycle writes: Profile Velocity (112) and Goal Position (116).
pub const GOAL_ADDRESS: u16 = 112;
/// Its length.
pub const GOAL_LEN: u16 = 8;
/// Torque Enable.
pub const TORQUE_ENABLE: u16 = 64;
/// Hardware Error Status.
pub const HARDWARE_ERROR: u16 = 70;
/// Operating Mode.
pub const OPERATING_MODE: u16 = 11;
/// Position control mode (one turn, 0–4095, within the position limits).
pub const POSITION_MODE: u8 = 3;

/// Radians per position count.
pub const RAD_PER_COUNT: f64 = std::f64::consts::TAU / 4096.0;
/// Radians per second per velocity unit (0.229 rev/min).
pub const RAD_S_PER_UNIT: f64 = 0.229 * std::f64::consts::TAU / 60.0;
/// Amperes per current unit (2.69 mA).
pub const A_PER_UNIT: f64 = 2.69e-3;

/// Why the servos refused or failed.
#[derive(Debug, thiserror::Error)]
pub enum ServoError {
    /// The configuration does not match the servos, or the bus cannot carry the cycle.
    #[error("{0}")]
    Config(String),
    /// A servo did not answer.
    #[error("{0}")]
    NoReply(String),
    /// A servo reported an error (status error byte, hardware error status, temperature).
    #[error("{0}")]
    Hardware(String),
    /// A command the servos cannot carry out.
    #[error("{0}")]
    Command(String),
    /// The line failed.
    #[error(transparent)]
    Line(#[from] LineError),
}

/// What a servo last reported.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ServoState {
    /// Present Position `[counts]`.
    pub position: i64,
    /// Present Velocity `[0.229 rev/min]`.
    pub velocity: i64,
    /// Present Current `[2.69 mA]` (XL430: Present Load `[0.1 %]`).
    pub current: i64,
    /// Present Input Voltage `[0.1 V]`.
    pub voltage: i64,
    /// Present Temperature `[°C]`.
    pub temperature: i64,
    /// Hardware Error Status bits, once read.
    pub hardware_error: u8,
    /// Torque on (as this driver last set it).
    pub torque_on: bool,
}

/// What one servo is told this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Goal {
    /// Torque off.
    Off,
    /// Go to this motor angle `[rad]`, at most this fast (`0`: the servo's velocity limit).
    Position {
        /// Target.
        angle_rad: f64,
        /// Speed limit `[rad/s]`.
        max_velocity_rad_s: f64,
    },
}

/// Limits a servo reported at configure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoLimits {
    /// Min Position Limit `[counts]`.
    pub min_position: i64,
    /// Max Position Limit `[counts]`.
    pub max_position: i64,
    /// Velocity Limit `[0.229 rev/min]`.
    pub velocity: i64,
    /// Return Delay Time `[2 µs]`.
    pub return_delay: i64,
    /// Firmware version.
    pub firmware: u8,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Asked {
    State,
    HardwareError,
}

#[derive(Debug)]
struct Exchange {
    asked: Asked,
    sent: Instant,
    /// Servo indices whose answer is still due, in answer order.
    due: Vec<usize>,
}

/// Bytes of an instruction packet with `params` parameter bytes (no stuffing).
pub fn instruction_bytes(params: usize) -> usize {
    // Header 4, ID, length 2, instruction, parameters, CRC 2.
    10 + params
}

/// Bytes of a status packet carrying `data` bytes.
pub fn status_bytes(data: usize) -> usize {
    11 + data
}

/// The time one exchange takes on the bus for `n` servos at `baud`, with each servo's return
/// delay `[s]`: the SYNC_WRITE, the SYNC_READ and the `n` answers, 10 bits a byte.
pub fn exchange_time_s(n: usize, baud: u32, return_delay_s: f64) -> f64 {
    let write = instruction_bytes(4 + n * (1 + usize::from(GOAL_LEN)));
    let read = instruction_bytes(4 + n);
    let answers = n * status_bytes(usize::from(STATE_LEN));
    (write + read + answers) as f64 * 10.0 / f64::from(baud) + n as f64 * return_delay_s
}

/// One module's servos.
#[derive(Debug)]
pub struct Servos {
    cfg: DriverConfig,
    line: Line,
    decoder: Decoder,
    rx: Vec<u8>,
    tx: Vec<u8>,
    exchange: Option<Exchange>,
    limits: Vec<ServoLimits>,
    state: Vec<ServoState>,
    alert: bool,
}

fn id(s: &Servo) -> Id {
    Id::new(s.id).unwrap_or(BROADCAST)
}

fn le(b: &[u8], at: usize, n: usize, signed: bool) -> i64 {
    let mut v: u64 = 0;
    for k in 0..n {
        v |= u64::from(b.get(at + k).copied().unwrap_or(0)) << (8 * k);
    }
    if signed {
        let shift = 64 - 8 * n as u32;
        ((v << shift) as i64) >> shift
    } else {
        v as i64
    }
}

/// The hardware error bits' meaning (Hardware Error Status, address 70).
pub fn describe_hardware_error(bits: u8) -> String {
    const NAMES: [(u8, &str); 5] = [
        (0x01, "input voltage"),
        (0x04, "overheating"),
        (0x08, "motor encoder"),
        (0x10, "electrical shock"),
        (0x20, "overload"),
    ];
    let names: Vec<&str> = NAMES
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, n)| *n)
        .collect();
    if names.is_empty() {
        format!("0x{bits:02X}")
    } else {
        format!("0x{bits:02X} ({})", names.join(", "))
    }
}

impl Servos {
    /// Finds every configured servo on `line`, checks model, limits and bus time; the servos
    /// are left as they were (torque untouched).
    pub fn configure(cfg: DriverConfig, line: Line) -> Result<Servos, ServoError> {
        let n = cfg.servos.len();
        let mut s = Servos {
            cfg,
            line,
            decoder: Decoder::new(),
            rx: Vec::with_capacity(1024),
            tx: Vec::with_capacity(256),
            exchange: None,
            limits: Vec::with_capacity(n),
            state: vec![ServoState::default(); n],
            alert: false,
        };
        s.line.discard();
        for i in 0..n {
            let servo = s.cfg.servos[i].clone();
            let ping = s.ask(i, Instruction::Ping)?;
            let model = le(&ping, 0, 2, false) as u16;
            if model != servo.model_number {
                return Err(ServoError::Config(format!(
                    "servo {} (ID {}) is an {} (model {model}), the config says {} (model {})",
                    i,
                    servo.id,
                    model_name(model),
                    servo.model,
                    servo.model_number
                )));
            }
            let firmware = ping.get(2).copied().unwrap_or(0);
            let delay = s.ask(
                i,
                Instruction::Read {
                    address: 9,
                    length: 1,
                },
            )?;
            let lim = s.ask(
                i,
                Instruction::Read {
                    address: 44,
                    length: 12,
                },
            )?;
            let limits = ServoLimits {
                velocity: le(&lim, 0, 4, false),
                max_position: le(&lim, 4, 4, false),
                min_position: le(&lim, 8, 4, false),
                return_delay: le(&delay, 0, 1, false),
                firmware,
            };
            if !(limits.min_position..=limits.max_position).contains(&servo.zero_counts) {
                return Err(ServoError::Config(format!(
                    "servo {i} (ID {}): its zero ({} counts) is outside its position limits {}–{}",
                    servo.id, servo.zero_counts, limits.min_position, limits.max_position
                )));
            }
            s.limits.push(limits);
        }
        s.check_bus_time()?;
        Ok(s)
    }

    fn check_bus_time(&self) -> Result<(), ServoError> {
        let n = self.cfg.servos.len();
        let delay = self
            .limits
            .iter()
            .map(|l| l.return_delay as f64 * 2e-6)
            .fold(0.0, f64::max);
        let bus = exchange_time_s(n, self.cfg.baud, delay);
        let period = 1.0 / self.cfg.rate_hz;
        if bus > period {
            return Err(ServoError::Config(format!(
                "one cycle's exchange with {n} servos takes {:.0} µs on the bus at {} baud \
                 (SYNC_WRITE, SYNC_READ, {n} answers; return delay {:.0} µs each), longer than \
                 the host's {:.0} µs cycle: raise the servos' baud rate (`pbt dxl write --id N \
                 baud_rate 6` = 4 Mbps) and `baud` here, lower their Return Delay Time (9), or \
                 the cycle rate",
                bus * 1e6,
                self.cfg.baud,
                delay * 1e6,
                period * 1e6
            )));
        }
        let latency = self.cfg.latency_timer_ms * 1e-3;
        let timeout = self.cfg.reply_timeout_ms as f64 * 1e-3;
        if bus + latency > timeout {
            return Err(ServoError::Config(format!(
                "an exchange takes {:.0} µs on the bus plus the adapter's {:.1} ms latency, \
                 more than reply_timeout_ms = {}: every cycle would time out",
                bus * 1e6,
                self.cfg.latency_timer_ms,
                self.cfg.reply_timeout_ms
            )));
        }
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &DriverConfig {
        &self.cfg
    }

    /// The limits each servo reported.
    pub fn limits(&self) -> &[ServoLimits] {
        &self.limits
    }

    /// What each servo last reported.
    pub fn state(&self) -> &[ServoState] {
        &self.state
    }

    /// The line.
    pub fn line(&mut self) -> &mut Line {
        &mut self.line
    }

    /// Servo `i`'s motor angle for `counts` `[rad]`.
    pub fn angle_of(&self, i: usize, counts: i64) -> f64 {
        let s = &self.cfg.servos[i];
        s.direction * (counts - s.zero_counts) as f64 * RAD_PER_COUNT
    }

    /// The counts for servo `i`'s motor angle `angle_rad`.
    pub fn counts_of(&self, i: usize, angle_rad: f64) -> i64 {
        let s = &self.cfg.servos[i];
        s.zero_counts + (s.direction * angle_rad / RAD_PER_COUNT).round() as i64
    }

    /// Position control, goal = present position, torque on: the servos hold where they are.
    pub fn activate(&mut self) -> Result<(), ServoError> {
        self.end_exchange();
        for i in 0..self.cfg.servos.len() {
            self.write_one(i, TORQUE_ENABLE, &[0])?;
            let mode = self.ask(
                i,
                Instruction::Read {
                    address: OPERATING_MODE,
                    length: 1,
                },
            )?;
            if mode.first() != Some(&POSITION_MODE) {
                self.write_one(i, OPERATING_MODE, &[POSITION_MODE])?;
            }
            let st = self.ask(
                i,
                Instruction::Read {
                    address: STATE_ADDRESS,
                    length: STATE_LEN,
                },
            )?;
            self.take_state(i, &st);
            let goal = self.state[i].position;
            let mut data = 0i32.to_le_bytes().to_vec();
            data.extend_from_slice(&(goal as i32).to_le_bytes());
            self.write_one(i, GOAL_ADDRESS, &data)?;
            self.write_one(i, TORQUE_ENABLE, &[1])?;
            self.state[i].torque_on = true;
        }
        Ok(())
    }

    /// Torque off on every servo (when `make_safe`; a hot swap leaves them holding).
    pub fn deactivate(&mut self, make_safe: bool) -> Result<(), ServoError> {
        self.end_exchange();
        if !make_safe {
            return Ok(());
        }
        let data = self.cfg.servos.iter().map(|s| (id(s), vec![0u8])).collect();
        self.send(&Packet::Instruction {
            id: BROADCAST,
            instruction: Instruction::SyncWrite {
                address: TORQUE_ENABLE,
                length: 1,
                data,
            },
        })?;
        for s in &mut self.state {
            s.torque_on = false;
        }
        Ok(())
    }

    /// Waits for (at most the reply timeout) and drops an exchange in progress.
    fn end_exchange(&mut self) {
        if self.exchange.is_some() {
            let until = Instant::now() + Duration::from_millis(self.cfg.reply_timeout_ms);
            while self.exchange.is_some() && Instant::now() < until {
                if self.poll().is_err() {
                    break;
                }
                std::thread::sleep(Duration::from_micros(100));
            }
        }
        self.exchange = None;
        self.line.discard();
        self.decoder = Decoder::new();
    }

    /// Sends this cycle's goals and the state request, unless the previous exchange is still
    /// due (then the goals wait for the next cycle; returns `false`).
    pub fn start_cycle(&mut self, goals: &[Goal]) -> Result<bool, ServoError> {
        if self.exchange.is_some() {
            return Ok(false);
        }
        let n = self.cfg.servos.len();
        let mut torque_off = Vec::new();
        let mut torque_on = Vec::new();
        let mut moves = Vec::with_capacity(n);
        for (i, g) in goals.iter().enumerate().take(n) {
            let sid = id(&self.cfg.servos[i]);
            match *g {
                Goal::Off => {
                    if self.state[i].torque_on {
                        torque_off.push((sid, vec![0u8]));
                    }
                }
                Goal::Position {
                    angle_rad,
                    max_velocity_rad_s,
                } => {
                    if !angle_rad.is_finite() || !max_velocity_rad_s.is_finite() {
                        return Err(ServoError::Command(format!(
                            "servo {i}: goal {angle_rad} rad at {max_velocity_rad_s} rad/s is not a number"
                        )));
                    }
                    let counts = self.counts_of(i, angle_rad);
                    let l = self.limits[i];
                    if !(l.min_position..=l.max_position).contains(&counts) {
                        return Err(ServoError::Command(format!(
                            "servo {i} (ID {}): goal {angle_rad:.4} rad = {counts} counts is \
                             outside its position limits {}–{}",
                            sid.get(),
                            l.min_position,
                            l.max_position
                        )));
                    }
                    let profile = (max_velocity_rad_s.abs() / RAD_S_PER_UNIT).round() as i64;
                    let profile = if profile > 0 {
                        profile.clamp(1, l.velocity.max(1))
                    } else {
                        0
                    };
                    let mut d = (profile as i32).to_le_bytes().to_vec();
                    d.extend_from_slice(&(counts as i32).to_le_bytes());
                    moves.push((sid, d));
                    if !self.state[i].torque_on {
                        torque_on.push((sid, vec![1u8]));
                    }
                }
            }
        }
        self.tx.clear();
        let mut packets = Vec::with_capacity(4);
        if !torque_off.is_empty() {
            packets.push(Instruction::SyncWrite {
                address: TORQUE_ENABLE,
                length: 1,
                data: torque_off,
            });
        }
        if !moves.is_empty() {
            packets.push(Instruction::SyncWrite {
                address: GOAL_ADDRESS,
                length: GOAL_LEN,
                data: moves,
            });
        }
        if !torque_on.is_empty() {
            packets.push(Instruction::SyncWrite {
                address: TORQUE_ENABLE,
                length: 1,
                data: torque_on,
            });
        }
        let asked = if self.alert {
            Asked::HardwareError
        } else {
            Asked::State
        };
        let ids: Vec<Id> = self.cfg.servos.iter().map(id).collect();
        packets.push(match asked {
            Asked::State => Instruction::SyncRead {
                address: STATE_ADDRESS,
                length: STATE_LEN,
                ids,
            },
            Asked::HardwareError => Instruction::SyncRead {
                address: HARDWARE_ERROR,
                length: 1,
                ids,
            },
        });
        for instruction in packets {
            encode_into(
                &Packet::Instruction {
                    id: BROADCAST,
                    instruction,
                },
                &mut self.tx,
            );
        }
        self.line.send(&self.tx)?;
        for (i, g) in goals.iter().enumerate().take(n) {
            match g {
                Goal::Off => self.state[i].torque_on = false,
                Goal::Position { .. } => self.state[i].torque_on = true,
            }
        }
        self.exchange = Some(Exchange {
            asked,
            sent: Instant::now(),
            due: (0..n).collect(),
        });
        Ok(true)
    }

    /// Takes the answers that arrived. `Ok(true)` when the exchange is complete (the state is
    /// this cycle's), `Ok(false)` while answers are still due; an error for a servo silent past
    /// the reply timeout, an error status, a hardware error or a temperature over the limit.
    pub fn poll(&mut self) -> Result<bool, ServoError> {
        let Some(ex) = self.exchange.as_ref() else {
            return Ok(true);
        };
        let asked = ex.asked;
        self.rx.clear();
        self.line.receive(&mut self.rx)?;
        self.decoder.push(&self.rx);
        while let Some(p) = self.decoder.next_packet() {
            let Ok(Packet::Status { id, error, params }) = p else {
                continue;
            };
            let Some(ex) = self.exchange.as_mut() else {
                break;
            };
            let Some(k) = ex
                .due
                .iter()
                .position(|&i| self.cfg.servos[i].id == id.get())
            else {
                continue;
            };
            let i = ex.due.remove(k);
            self.check_status(i, error)?;
            match asked {
                Asked::State => self.take_state(i, &params),
                Asked::HardwareError => {
                    let bits = params.first().copied().unwrap_or(0);
                    self.state[i].hardware_error = bits;
                }
            }
        }
        let ex = self.exchange.as_ref().expect("still in the exchange");
        if ex.due.is_empty() {
            self.exchange = None;
            if asked == Asked::HardwareError {
                self.alert = false;
                if let Some((i, s)) = self
                    .state
                    .iter()
                    .enumerate()
                    .find(|(_, s)| s.hardware_error != 0)
                {
                    return Err(ServoError::Hardware(format!(
                        "servo {i} (ID {}): hardware error {}; it turned its torque off (reboot it once the cause is gone)",
                        self.cfg.servos[i].id,
                        describe_hardware_error(s.hardware_error)
                    )));
                }
            }
            if let Some((i, s)) = self
                .state
                .iter()
                .enumerate()
                .find(|(_, s)| s.temperature as f64 > self.cfg.max_temperature_c)
            {
                return Err(ServoError::Hardware(format!(
                    "servo {i} (ID {}): {} °C, over max_temperature_c = {}",
                    self.cfg.servos[i].id, s.temperature, self.cfg.max_temperature_c
                )));
            }
            return Ok(true);
        }
        if ex.sent.elapsed() > Duration::from_millis(self.cfg.reply_timeout_ms) {
            let silent: Vec<String> = ex
                .due
                .iter()
                .map(|&i| format!("{} (ID {})", i, self.cfg.servos[i].id))
                .collect();
            self.exchange = None;
            return Err(ServoError::NoReply(format!(
                "servo {} did not answer the SYNC_READ within {} ms on {}",
                silent.join(", servo "),
                self.cfg.reply_timeout_ms,
                self.line.path()
            )));
        }
        Ok(false)
    }

    fn check_status(&mut self, i: usize, error: StatusError) -> Result<(), ServoError> {
        if error.alert {
            self.alert = true;
        }
        if let Some(kind) = error.kind {
            return Err(ServoError::Hardware(format!(
                "servo {i} (ID {}) answered with error: {kind}",
                self.cfg.servos[i].id
            )));
        }
        Ok(())
    }

    fn take_state(&mut self, i: usize, b: &[u8]) {
        let s = &mut self.state[i];
        s.current = le(b, 0, 2, true);
        s.velocity = le(b, 2, 4, true);
        s.position = le(b, 6, 4, true);
        s.voltage = le(b, 18, 2, false);
        s.temperature = le(b, 20, 1, false);
    }

    fn send(&mut self, p: &Packet) -> Result<(), ServoError> {
        self.tx.clear();
        encode_into(p, &mut self.tx);
        self.line.send(&self.tx)?;
        Ok(())
    }

    fn write_one(&mut self, i: usize, address: u16, data: &[u8]) -> Result<(), ServoError> {
        self.ask(
            i,
            Instruction::Write {
                address,
                data: data.to_vec(),
            },
        )
        .map(|_| ())
    }

    /// One instruction to servo `i` and its status packet's data, waiting up to the reply
    /// timeout (configure and activate only: they may block).
    fn ask(&mut self, i: usize, instruction: Instruction) -> Result<Vec<u8>, ServoError> {
        let servo = self.cfg.servos[i].clone();
        let name = instruction.name();
        self.send(&Packet::Instruction {
            id: id(&servo),
            instruction,
        })?;
        // Configure and activate wait longer than a cycle: a USB adapter's latency included.
        let wait = Duration::from_millis(self.cfg.reply_timeout_ms)
            + Duration::from_secs_f64(self.cfg.latency_timer_ms * 1e-3)
            + Duration::from_millis(20);
        let until = Instant::now() + wait;
        loop {
            self.rx.clear();
            self.line.receive(&mut self.rx)?;
            self.decoder.push(&self.rx);
            while let Some(p) = self.decoder.next_packet() {
                if let Ok(Packet::Status { id, error, params }) = p {
                    if id.get() == servo.id {
                        self.check_status(i, error)?;
                        return Ok(params);
                    }
                }
            }
            if Instant::now() >= until {
                return Err(ServoError::NoReply(format!(
                    "servo {i} (ID {}) did not answer {name} within {} ms on {} at {} baud \
                     (is it powered, is the baud rate right? `pbt dxl scan --port {}`)",
                    servo.id,
                    wait.as_millis(),
                    self.line.path(),
                    self.cfg.baud,
                    self.line.path()
                )));
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }
}
