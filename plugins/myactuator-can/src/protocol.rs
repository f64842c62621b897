//! The MyActuator "Motor Motion Protocol" (V3.x / V4.2) on CAN: typed requests and replies.
//!
//! Every frame is a classic data frame with a standard ID and 8 data bytes, little endian; byte 0
//! is the command. Requests go to `0x140 + id` (id 1–32) or to the broadcast ID `0x280` (every
//! motor executes it and answers from its own ID); replies come from `0x240 + id` and echo the
//! command byte.
//!
//! Values keep their wire units in the field names (`angle_centideg` is 0.01°, `iq_centiamps`
//! 0.01 A, `voltage_decivolts` 0.1 V); helpers convert to plain units.
//!
//! The PID commands 0x30–0x32 changed between firmware generations: V3 packs six `u8` gains in one
//! frame (byte 1 = 0), V4 carries one `f32` gain per frame selected by an index in byte 1 (1–9).
//! Decoding tells them apart by byte 1; encoding needs a [`PidLayout`], which the driver picks from
//! the motor's firmware (sending a V4 write to a V3 motor would overwrite its gains with the bytes of
//! a float).

use crate::frame::{Frame, MAX_STANDARD_ID};
use std::fmt;

/// Requests to motor `id` go to `0x140 + id`.
pub const REQUEST_BASE_ID: u16 = 0x140;
/// Replies from motor `id` come from `0x240 + id`.
pub const REPLY_BASE_ID: u16 = 0x240;
/// Requests to every motor on the bus; each answers from its own reply ID.
pub const BROADCAST_ID: u16 = 0x280;

/// Why a value is not a motor ID.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("motor ID {id} is outside 1–32")]
pub struct InvalidMotorId {
    /// The value given.
    pub id: u32,
}

/// A MyActuator motor ID, 1–32.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MotorId(u8);

impl MotorId {
    /// Lowest ID.
    pub const MIN: u8 = 1;
    /// Highest ID.
    pub const MAX: u8 = 32;

    /// A checked motor ID.
    pub fn new(id: u32) -> Result<MotorId, InvalidMotorId> {
        if (u32::from(Self::MIN)..=u32::from(Self::MAX)).contains(&id) {
            Ok(MotorId(id as u8))
        } else {
            Err(InvalidMotorId { id })
        }
    }

    /// The number, 1–32.
    pub fn get(self) -> u8 {
        self.0
    }

    /// CAN ID of requests to this motor (`0x140 + id`).
    pub fn request_id(self) -> u16 {
        REQUEST_BASE_ID + u16::from(self.0)
    }

    /// CAN ID of this motor's replies (`0x240 + id`).
    pub fn reply_id(self) -> u16 {
        REPLY_BASE_ID + u16::from(self.0)
    }
}

impl fmt::Display for MotorId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// Where a request goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Address {
    /// One motor.
    Motor(MotorId),
    /// Every motor on the bus (`0x280`).
    Broadcast,
}

impl Address {
    /// The CAN ID requests to this address use.
    pub fn request_id(self) -> u16 {
        match self {
            Address::Motor(m) => m.request_id(),
            Address::Broadcast => BROADCAST_ID,
        }
    }
}

impl fmt::Display for Address {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Address::Motor(m) => write!(f, "motor {m}"),
            Address::Broadcast => write!(f, "all motors (broadcast)"),
        }
    }
}

/// The command byte (byte 0) of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
#[non_exhaustive]
pub enum Command {
    /// 0x30: read PID gains.
    ReadPid = 0x30,
    /// 0x31: write PID gains to RAM (lost at power-off).
    WritePidRam = 0x31,
    /// 0x32: write PID gains to ROM (kept; wears the flash).
    WritePidRom = 0x32,
    /// 0x77: release the holding brake.
    BrakeRelease = 0x77,
    /// 0x78: lock the holding brake.
    BrakeLock = 0x78,
    /// 0x80: shut the motor down (output off, state cleared).
    Shutdown = 0x80,
    /// 0x81: stop the motor (stops motion, keeps the state).
    Stop = 0x81,
    /// 0x92: read the multi-turn angle (0.01°).
    ReadMultiTurnAngle = 0x92,
    /// 0x9A: read status 1: temperature, brake, voltage, error flags.
    ReadStatus1 = 0x9A,
    /// 0x9C: read status 2: temperature, current, speed, angle.
    ReadStatus2 = 0x9C,
    /// 0xA1: torque (current) closed loop.
    Torque = 0xA1,
    /// 0xA2: speed closed loop.
    Speed = 0xA2,
    /// 0xA4: absolute position closed loop with a speed limit.
    Position = 0xA4,
    /// 0xB2: read the firmware date.
    ReadFirmwareDate = 0xB2,
    /// 0xB3: set the communication-loss watchdog.
    CommWatchdog = 0xB3,
    /// 0xB5: read the model string.
    ReadModel = 0xB5,
}

impl Command {
    /// Every command this codec knows.
    pub const ALL: [Command; 16] = [
        Command::ReadPid,
        Command::WritePidRam,
        Command::WritePidRom,
        Command::BrakeRelease,
        Command::BrakeLock,
        Command::Shutdown,
        Command::Stop,
        Command::ReadMultiTurnAngle,
        Command::ReadStatus1,
        Command::ReadStatus2,
        Command::Torque,
        Command::Speed,
        Command::Position,
        Command::ReadFirmwareDate,
        Command::CommWatchdog,
        Command::ReadModel,
    ];

    /// The command for a byte, if known.
    pub fn from_byte(b: u8) -> Option<Command> {
        Command::ALL.into_iter().find(|c| *c as u8 == b)
    }

    /// The byte.
    pub fn byte(self) -> u8 {
        self as u8
    }

    /// A short name, e.g. `position`.
    pub fn name(self) -> &'static str {
        match self {
            Command::ReadPid => "read PID",
            Command::WritePidRam => "write PID to RAM",
            Command::WritePidRom => "write PID to ROM",
            Command::BrakeRelease => "brake release",
            Command::BrakeLock => "brake lock",
            Command::Shutdown => "shutdown",
            Command::Stop => "stop",
            Command::ReadMultiTurnAngle => "multi-turn angle",
            Command::ReadStatus1 => "status 1",
            Command::ReadStatus2 => "status 2",
            Command::Torque => "torque",
            Command::Speed => "speed",
            Command::Position => "position",
            Command::ReadFirmwareDate => "firmware date",
            Command::CommWatchdog => "comm-loss watchdog",
            Command::ReadModel => "model",
        }
    }
}

/// `0xA4 position`.
impl fmt::Display for Command {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:#04X} {}", self.byte(), self.name())
    }
}

/// The error flags of status 1 (0x9A), by bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ErrorFlags(pub u16);

impl ErrorFlags {
    /// No error.
    pub const NONE: ErrorFlags = ErrorFlags(0);
    /// 0x0002: motor stall.
    pub const STALL: u16 = 0x0002;
    /// 0x0004: supply voltage too low.
    pub const LOW_VOLTAGE: u16 = 0x0004;
    /// 0x0008: supply voltage too high.
    pub const OVER_VOLTAGE: u16 = 0x0008;
    /// 0x0010: phase current too high.
    pub const OVER_CURRENT: u16 = 0x0010;
    /// 0x0040: power overrun.
    pub const POWER_OVERRUN: u16 = 0x0040;
    /// 0x0100: over-speed.
    pub const OVER_SPEED: u16 = 0x0100;
    /// 0x1000: motor over-temperature.
    pub const OVER_TEMPERATURE: u16 = 0x1000;
    /// 0x2000: encoder calibration error.
    pub const ENCODER_CALIBRATION: u16 = 0x2000;

    /// The named bits with their names.
    pub const NAMED: [(u16, &'static str); 8] = [
        (Self::STALL, "stall"),
        (Self::LOW_VOLTAGE, "low voltage"),
        (Self::OVER_VOLTAGE, "over-voltage"),
        (Self::OVER_CURRENT, "over-current"),
        (Self::POWER_OVERRUN, "power overrun"),
        (Self::OVER_SPEED, "over-speed"),
        (Self::OVER_TEMPERATURE, "over-temperature"),
        (Self::ENCODER_CALIBRATION, "encoder calibration"),
    ];

    /// True when no bit is set.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// True when `bit` is set.
    pub fn contains(self, bit: u16) -> bool {
        self.0 & bit == bit && bit != 0
    }

    /// Names of the set bits, unknown bits as `unknown 0x0080`.
    pub fn names(self) -> Vec<String> {
        let mut out = Vec::new();
        let mut known = 0u16;
        for (bit, name) in Self::NAMED {
            known |= bit;
            if self.0 & bit != 0 {
                out.push(name.to_string());
            }
        }
        let unknown = self.0 & !known;
        for i in 0..16 {
            let bit = 1u16 << i;
            if unknown & bit != 0 {
                out.push(format!("unknown {bit:#06x}"));
            }
        }
        out
    }
}

/// `0x1004 [low voltage, over-temperature]`, or `none`.
impl fmt::Display for ErrorFlags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return write!(f, "none");
        }
        write!(f, "{:#06x} [{}]", self.0, self.names().join(", "))
    }
}

/// Which PID frame layout a motor's firmware speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PidLayout {
    /// Protocol V3.x: six `u8` gains (current, speed, position loop; KP and KI each) in one frame.
    V3,
    /// Protocol V4.x: one `f32` gain per frame, chosen by a [`PidIndex`].
    V4,
}

impl fmt::Display for PidLayout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            PidLayout::V3 => "v3 (six u8 gains per frame)",
            PidLayout::V4 => "v4 (one f32 gain per frame, by index)",
        })
    }
}

/// Gains of a V3 motor, all in one frame (firmware units, 0–255).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct PidGainsV3 {
    /// Current loop KP.
    pub current_kp: u8,
    /// Current loop KI.
    pub current_ki: u8,
    /// Speed loop KP.
    pub speed_kp: u8,
    /// Speed loop KI.
    pub speed_ki: u8,
    /// Position loop KP.
    pub position_kp: u8,
    /// Position loop KI.
    pub position_ki: u8,
}

/// Which gain a V4 PID frame carries (byte 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum PidIndex {
    /// Current loop KP.
    CurrentKp = 1,
    /// Current loop KI.
    CurrentKi = 2,
    /// Current loop KD.
    CurrentKd = 3,
    /// Speed loop KP.
    SpeedKp = 4,
    /// Speed loop KI.
    SpeedKi = 5,
    /// Speed loop KD.
    SpeedKd = 6,
    /// Position loop KP.
    PositionKp = 7,
    /// Position loop KI.
    PositionKi = 8,
    /// Position loop KD.
    PositionKd = 9,
}

impl PidIndex {
    /// All nine, in index order.
    pub const ALL: [PidIndex; 9] = [
        PidIndex::CurrentKp,
        PidIndex::CurrentKi,
        PidIndex::CurrentKd,
        PidIndex::SpeedKp,
        PidIndex::SpeedKi,
        PidIndex::SpeedKd,
        PidIndex::PositionKp,
        PidIndex::PositionKi,
        PidIndex::PositionKd,
    ];

    /// The index for a byte 1–9.
    pub fn from_byte(b: u8) -> Option<PidIndex> {
        PidIndex::ALL.into_iter().find(|i| *i as u8 == b)
    }

    /// Config-style name, e.g. `speed_kp`.
    pub fn name(self) -> &'static str {
        match self {
            PidIndex::CurrentKp => "current_kp",
            PidIndex::CurrentKi => "current_ki",
            PidIndex::CurrentKd => "current_kd",
            PidIndex::SpeedKp => "speed_kp",
            PidIndex::SpeedKi => "speed_ki",
            PidIndex::SpeedKd => "speed_kd",
            PidIndex::PositionKp => "position_kp",
            PidIndex::PositionKi => "position_ki",
            PidIndex::PositionKd => "position_kd",
        }
    }

    /// The index named `name` (as [`PidIndex::name`] spells it).
    pub fn from_name(name: &str) -> Option<PidIndex> {
        PidIndex::ALL.into_iter().find(|i| i.name() == name)
    }
}

/// What a PID read asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PidQuery {
    /// V3: all six gains.
    V3All,
    /// V4: one gain.
    V4(PidIndex),
}

impl PidQuery {
    /// The layout this query is written in.
    pub fn layout(self) -> PidLayout {
        match self {
            PidQuery::V3All => PidLayout::V3,
            PidQuery::V4(_) => PidLayout::V4,
        }
    }
}

/// PID gains in one frame's layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PidParam {
    /// V3: all six gains.
    V3(PidGainsV3),
    /// V4: one gain.
    V4 {
        /// Which gain.
        index: PidIndex,
        /// Its value.
        value: f32,
    },
}

impl PidParam {
    /// The layout this value is written in.
    pub fn layout(&self) -> PidLayout {
        match self {
            PidParam::V3(_) => PidLayout::V3,
            PidParam::V4 { .. } => PidLayout::V4,
        }
    }

    /// Bit-exact equality (a V4 value may be NaN on the wire).
    pub fn bit_eq(&self, other: &PidParam) -> bool {
        match (self, other) {
            (PidParam::V3(a), PidParam::V3(b)) => a == b,
            (PidParam::V4 { index: i, value: a }, PidParam::V4 { index: j, value: b }) => {
                i == j && a.to_bits() == b.to_bits()
            }
            _ => false,
        }
    }
}

/// Where a PID write goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PidMemory {
    /// 0x31: RAM, lost at power-off.
    Ram,
    /// 0x32: ROM, kept.
    Rom,
}

impl PidMemory {
    fn command(self) -> Command {
        match self {
            PidMemory::Ram => Command::WritePidRam,
            PidMemory::Rom => Command::WritePidRom,
        }
    }
}

/// Why a value cannot be put in a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// NaN or infinite.
    #[error("{field} must be a finite number, got {value}")]
    NotFinite {
        /// The field, with its unit.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// Outside what the wire format holds.
    #[error("{field} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// The field, with its unit.
        field: &'static str,
        /// The value given.
        value: f64,
        /// Smallest value the frame holds.
        min: f64,
        /// Largest value the frame holds.
        max: f64,
    },
}

fn scaled<T: TryFrom<i64>>(
    field: &'static str,
    value: f64,
    scale: f64,
    min: i64,
    max: i64,
) -> Result<T, EncodeError> {
    if !value.is_finite() {
        return Err(EncodeError::NotFinite { field, value });
    }
    let raw = (value * scale).round();
    if raw < min as f64 || raw > max as f64 {
        return Err(EncodeError::OutOfRange {
            field,
            value,
            min: min as f64 / scale,
            max: max as f64 / scale,
        });
    }
    // In range by the check above.
    T::try_from(raw as i64).map_err(|_| EncodeError::OutOfRange {
        field,
        value,
        min: min as f64 / scale,
        max: max as f64 / scale,
    })
}

/// A request to a motor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// 0x9A: read temperature, brake, voltage and error flags.
    ReadStatus1,
    /// 0x9C: read temperature, current, speed and angle.
    ReadStatus2,
    /// 0x92: read the multi-turn angle.
    ReadMultiTurnAngle,
    /// 0xA1: torque control.
    Torque {
        /// q-axis current `[0.01 A]`.
        iq_centiamps: i16,
    },
    /// 0xA2: speed control.
    Speed {
        /// Output-shaft speed `[0.01 °/s]`.
        speed_centidps: i32,
    },
    /// 0xA4: absolute position with a speed limit.
    Position {
        /// Speed limit `[°/s]`.
        max_speed_dps: u16,
        /// Output-shaft multi-turn angle `[0.01 °]`.
        angle_centideg: i32,
    },
    /// 0x80: shut down.
    Shutdown,
    /// 0x81: stop.
    Stop,
    /// 0x77: release the brake.
    BrakeRelease,
    /// 0x78: lock the brake.
    BrakeLock,
    /// 0xB3: stop the motor when no frame arrives for this long; 0 disables.
    SetCommWatchdog {
        /// Timeout `[ms]`.
        timeout_ms: u32,
    },
    /// 0xB5: read the model string.
    ReadModel,
    /// 0xB2: read the firmware date.
    ReadFirmwareDate,
    /// 0x30: read PID gains.
    ReadPid(PidQuery),
    /// 0x31/0x32: write PID gains.
    WritePid {
        /// RAM or ROM.
        memory: PidMemory,
        /// The gains.
        param: PidParam,
    },
}

impl Request {
    /// 0xA4 to `angle_deg` `[°]` at most `max_speed_dps` `[°/s]`.
    pub fn position(angle_deg: f64, max_speed_dps: f64) -> Result<Request, EncodeError> {
        Ok(Request::Position {
            angle_centideg: scaled(
                "angle_deg",
                angle_deg,
                100.0,
                i64::from(i32::MIN),
                i64::from(i32::MAX),
            )?,
            max_speed_dps: scaled("max_speed_dps", max_speed_dps, 1.0, 0, i64::from(u16::MAX))?,
        })
    }

    /// 0xA2 at `speed_dps` `[°/s]`.
    pub fn speed(speed_dps: f64) -> Result<Request, EncodeError> {
        Ok(Request::Speed {
            speed_centidps: scaled(
                "speed_dps",
                speed_dps,
                100.0,
                i64::from(i32::MIN),
                i64::from(i32::MAX),
            )?,
        })
    }

    /// 0xA1 with q-axis current `iq_a` `[A]`.
    pub fn torque(iq_a: f64) -> Result<Request, EncodeError> {
        Ok(Request::Torque {
            iq_centiamps: scaled(
                "iq_a",
                iq_a,
                100.0,
                i64::from(i16::MIN),
                i64::from(i16::MAX),
            )?,
        })
    }

    /// The command byte.
    pub fn command(&self) -> Command {
        match self {
            Request::ReadStatus1 => Command::ReadStatus1,
            Request::ReadStatus2 => Command::ReadStatus2,
            Request::ReadMultiTurnAngle => Command::ReadMultiTurnAngle,
            Request::Torque { .. } => Command::Torque,
            Request::Speed { .. } => Command::Speed,
            Request::Position { .. } => Command::Position,
            Request::Shutdown => Command::Shutdown,
            Request::Stop => Command::Stop,
            Request::BrakeRelease => Command::BrakeRelease,
            Request::BrakeLock => Command::BrakeLock,
            Request::SetCommWatchdog { .. } => Command::CommWatchdog,
            Request::ReadModel => Command::ReadModel,
            Request::ReadFirmwareDate => Command::ReadFirmwareDate,
            Request::ReadPid(_) => Command::ReadPid,
            Request::WritePid { memory, .. } => memory.command(),
        }
    }

    /// The 8 data bytes.
    pub fn to_bytes(&self) -> [u8; 8] {
        let mut d = [0u8; 8];
        d[0] = self.command().byte();
        match *self {
            Request::Torque { iq_centiamps } => {
                d[4..6].copy_from_slice(&iq_centiamps.to_le_bytes())
            }
            Request::Speed { speed_centidps } => {
                d[4..8].copy_from_slice(&speed_centidps.to_le_bytes())
            }
            Request::Position {
                max_speed_dps,
                angle_centideg,
            } => {
                d[2..4].copy_from_slice(&max_speed_dps.to_le_bytes());
                d[4..8].copy_from_slice(&angle_centideg.to_le_bytes());
            }
            Request::SetCommWatchdog { timeout_ms } => {
                d[4..8].copy_from_slice(&timeout_ms.to_le_bytes())
            }
            Request::ReadPid(PidQuery::V4(index)) => d[1] = index as u8,
            Request::WritePid { param, .. } => put_pid(&mut d, &param),
            Request::ReadStatus1
            | Request::ReadStatus2
            | Request::ReadMultiTurnAngle
            | Request::Shutdown
            | Request::Stop
            | Request::BrakeRelease
            | Request::BrakeLock
            | Request::ReadModel
            | Request::ReadFirmwareDate
            | Request::ReadPid(PidQuery::V3All) => {}
        }
        d
    }

    /// The frame carrying this request to `to`.
    pub fn encode(&self, to: Address) -> Frame {
        Frame::new8(to.request_id(), self.to_bytes())
    }
}

fn put_pid(d: &mut [u8; 8], p: &PidParam) {
    match *p {
        PidParam::V3(g) => {
            d[1] = 0;
            d[2..8].copy_from_slice(&[
                g.current_kp,
                g.current_ki,
                g.speed_kp,
                g.speed_ki,
                g.position_kp,
                g.position_ki,
            ]);
        }
        PidParam::V4 { index, value } => {
            d[1] = index as u8;
            d[4..8].copy_from_slice(&value.to_le_bytes());
        }
    }
}

/// Status 2, also the reply to torque, speed and position commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Feedback {
    /// Motor temperature `[°C]`.
    pub temperature_c: i8,
    /// q-axis current `[0.01 A]`.
    pub iq_centiamps: i16,
    /// Output-shaft speed `[°/s]`.
    pub speed_dps: i16,
    /// Output-shaft angle `[°]` (1° resolution; 0x92 gives 0.01°).
    pub angle_deg: i16,
}

impl Feedback {
    /// q-axis current `[A]`.
    pub fn iq_a(&self) -> f64 {
        f64::from(self.iq_centiamps) / 100.0
    }
}

/// Status 1 (0x9A).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Status1 {
    /// Motor temperature `[°C]`.
    pub temperature_c: i8,
    /// True when the brake is released (byte 3 = 1).
    pub brake_released: bool,
    /// Supply voltage `[0.1 V]`.
    pub voltage_decivolts: u16,
    /// Error flags.
    pub errors: ErrorFlags,
}

impl Status1 {
    /// Supply voltage `[V]`.
    pub fn voltage_v(&self) -> f64 {
        f64::from(self.voltage_decivolts) / 10.0
    }
}

/// The 7-byte model string of 0xB5 (ASCII, NUL-padded; kept as sent).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ModelName(pub [u8; 7]);

impl ModelName {
    /// A model string from text (truncated to 7 bytes, NUL-padded).
    pub fn from_text(s: &str) -> ModelName {
        let mut b = [0u8; 7];
        for (d, s) in b.iter_mut().zip(s.bytes()) {
            *d = s;
        }
        ModelName(b)
    }

    /// The text, trailing NULs and spaces removed, non-printable bytes as `\xNN`.
    pub fn text(&self) -> String {
        let end = self
            .0
            .iter()
            .rposition(|b| *b != 0 && *b != b' ')
            .map_or(0, |i| i + 1);
        let mut s = String::new();
        for b in &self.0[..end] {
            if b.is_ascii_graphic() || *b == b' ' {
                s.push(char::from(*b));
            } else {
                s.push_str(&format!("\\x{b:02X}"));
            }
        }
        s
    }
}

impl fmt::Display for ModelName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text())
    }
}

/// The firmware date of 0xB2, as the decimal number `YYYYMMDD` the motor sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct FirmwareDate(pub u32);

impl FirmwareDate {
    /// Year, month, day, when the number is a plausible date.
    pub fn ymd(self) -> Option<(u32, u32, u32)> {
        let (y, m, d) = (self.0 / 10_000, self.0 / 100 % 100, self.0 % 100);
        ((2000..=2099).contains(&y) && (1..=12).contains(&m) && (1..=31).contains(&d))
            .then_some((y, m, d))
    }
}

/// `2022-01-06`, or the raw number when it is no date.
impl fmt::Display for FirmwareDate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.ymd() {
            Some((y, m, d)) => write!(f, "{y:04}-{m:02}-{d:02}"),
            None => write!(f, "{} (not a date)", self.0),
        }
    }
}

/// A motor's reply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reply {
    /// 0x9A.
    Status1(Status1),
    /// 0x9C.
    Status2(Feedback),
    /// 0xA1.
    Torque(Feedback),
    /// 0xA2.
    Speed(Feedback),
    /// 0xA4.
    Position(Feedback),
    /// 0x92.
    MultiTurnAngle {
        /// Output-shaft multi-turn angle `[0.01 °]`.
        angle_centideg: i32,
    },
    /// 0x80 echo.
    Shutdown,
    /// 0x81 echo.
    Stop,
    /// 0x77 echo.
    BrakeRelease,
    /// 0x78 echo.
    BrakeLock,
    /// 0xB3 echo.
    CommWatchdog {
        /// Timeout now set `[ms]`; 0 = disabled.
        timeout_ms: u32,
    },
    /// 0xB5.
    Model(ModelName),
    /// 0xB2.
    FirmwareDate(FirmwareDate),
    /// 0x30.
    Pid(PidParam),
    /// 0x31/0x32 echo.
    PidWritten {
        /// RAM or ROM.
        memory: PidMemory,
        /// The gains written.
        param: PidParam,
    },
}

impl Reply {
    /// The command byte.
    pub fn command(&self) -> Command {
        match self {
            Reply::Status1(_) => Command::ReadStatus1,
            Reply::Status2(_) => Command::ReadStatus2,
            Reply::Torque(_) => Command::Torque,
            Reply::Speed(_) => Command::Speed,
            Reply::Position(_) => Command::Position,
            Reply::MultiTurnAngle { .. } => Command::ReadMultiTurnAngle,
            Reply::Shutdown => Command::Shutdown,
            Reply::Stop => Command::Stop,
            Reply::BrakeRelease => Command::BrakeRelease,
            Reply::BrakeLock => Command::BrakeLock,
            Reply::CommWatchdog { .. } => Command::CommWatchdog,
            Reply::Model(_) => Command::ReadModel,
            Reply::FirmwareDate(_) => Command::ReadFirmwareDate,
            Reply::Pid(_) => Command::ReadPid,
            Reply::PidWritten { memory, .. } => memory.command(),
        }
    }

    /// The feedback of a 0x9C, 0xA1, 0xA2 or 0xA4 reply.
    pub fn feedback(&self) -> Option<&Feedback> {
        match self {
            Reply::Status2(f) | Reply::Torque(f) | Reply::Speed(f) | Reply::Position(f) => Some(f),
            _ => None,
        }
    }

    /// The 8 data bytes.
    pub fn to_bytes(&self) -> [u8; 8] {
        let mut d = [0u8; 8];
        d[0] = self.command().byte();
        match *self {
            Reply::Status1(s) => {
                d[1] = s.temperature_c as u8;
                d[3] = u8::from(s.brake_released);
                d[4..6].copy_from_slice(&s.voltage_decivolts.to_le_bytes());
                d[6..8].copy_from_slice(&s.errors.0.to_le_bytes());
            }
            Reply::Status2(f) | Reply::Torque(f) | Reply::Speed(f) | Reply::Position(f) => {
                d[1] = f.temperature_c as u8;
                d[2..4].copy_from_slice(&f.iq_centiamps.to_le_bytes());
                d[4..6].copy_from_slice(&f.speed_dps.to_le_bytes());
                d[6..8].copy_from_slice(&f.angle_deg.to_le_bytes());
            }
            Reply::MultiTurnAngle { angle_centideg } => {
                d[4..8].copy_from_slice(&angle_centideg.to_le_bytes())
            }
            Reply::CommWatchdog { timeout_ms } => {
                d[4..8].copy_from_slice(&timeout_ms.to_le_bytes())
            }
            Reply::Model(m) => d[1..8].copy_from_slice(&m.0),
            Reply::FirmwareDate(v) => d[4..8].copy_from_slice(&v.0.to_le_bytes()),
            Reply::Pid(p) | Reply::PidWritten { param: p, .. } => put_pid(&mut d, &p),
            Reply::Shutdown | Reply::Stop | Reply::BrakeRelease | Reply::BrakeLock => {}
        }
        d
    }

    /// The frame motor `from` sends.
    pub fn encode(&self, from: MotorId) -> Frame {
        Frame::new8(from.reply_id(), self.to_bytes())
    }

    /// Bit-exact equality (PID floats may be NaN).
    pub fn bit_eq(&self, other: &Reply) -> bool {
        match (self, other) {
            (Reply::Pid(a), Reply::Pid(b)) => a.bit_eq(b),
            (
                Reply::PidWritten {
                    memory: m,
                    param: a,
                },
                Reply::PidWritten {
                    memory: n,
                    param: b,
                },
            ) => m == n && a.bit_eq(b),
            _ => self == other,
        }
    }
}

/// A decoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// Host to motor(s).
    Request {
        /// To whom.
        to: Address,
        /// What.
        request: Request,
    },
    /// Motor to host.
    Reply {
        /// From which motor.
        from: MotorId,
        /// What.
        reply: Reply,
    },
}

impl Message {
    /// The command byte.
    pub fn command(&self) -> Command {
        match self {
            Message::Request { request, .. } => request.command(),
            Message::Reply { reply, .. } => reply.command(),
        }
    }

    /// The frame for this message.
    pub fn encode(&self) -> Frame {
        match self {
            Message::Request { to, request } => request.encode(*to),
            Message::Reply { from, reply } => reply.encode(*from),
        }
    }
}

/// Which way a frame travels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Host to motor (0x141–0x160, 0x280).
    Request,
    /// Motor to host (0x241–0x260).
    Reply,
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Direction::Request => "request",
            Direction::Reply => "reply",
        })
    }
}

/// Why a frame is not a valid MyActuator message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// A 29-bit identifier.
    #[error("extended ID {id:#010x}: MyActuator motors use standard 11-bit IDs")]
    ExtendedId {
        /// The identifier.
        id: u32,
    },
    /// A standard ID that is no motor's.
    #[error("ID {id:#05x} is not a MyActuator request (0x141–0x160), reply (0x241–0x260) or broadcast (0x280) ID")]
    UnknownId {
        /// The identifier.
        id: u32,
    },
    /// Not 8 data bytes.
    #[error("{len} data bytes: MyActuator frames carry 8")]
    WrongLength {
        /// The number of bytes.
        len: usize,
    },
    /// A command byte this codec does not know.
    #[error("unknown {direction} command byte {byte:#04x}")]
    UnknownCommand {
        /// Request or reply.
        direction: Direction,
        /// The byte.
        byte: u8,
    },
    /// A known command with a field value the protocol does not define.
    #[error("{command}: {field} = {value:#x} is invalid: {reason}")]
    InvalidField {
        /// The command.
        command: Command,
        /// The field.
        field: &'static str,
        /// Its raw value.
        value: u32,
        /// What the protocol allows.
        reason: &'static str,
    },
}

/// Decodes a frame.
pub fn decode(frame: &Frame) -> Result<Message, DecodeError> {
    decode_raw(u32::from(frame.id()), frame.data())
}

/// Decodes an arbitrary identifier and payload (any length): never panics, and every input that
/// is not a MyActuator message gives a [`DecodeError`].
pub fn decode_raw(id: u32, data: &[u8]) -> Result<Message, DecodeError> {
    if id > u32::from(MAX_STANDARD_ID) {
        return Err(DecodeError::ExtendedId { id });
    }
    let (direction, address) = classify(id)?;
    let d: [u8; 8] = data
        .try_into()
        .map_err(|_| DecodeError::WrongLength { len: data.len() })?;
    let command = Command::from_byte(d[0]).ok_or(DecodeError::UnknownCommand {
        direction,
        byte: d[0],
    })?;
    match (direction, address) {
        (Direction::Request, to) => Ok(Message::Request {
            to,
            request: decode_request(command, &d)?,
        }),
        (Direction::Reply, Address::Motor(from)) => Ok(Message::Reply {
            from,
            reply: decode_reply(command, &d)?,
        }),
        (Direction::Reply, Address::Broadcast) => Err(DecodeError::UnknownId { id }),
    }
}

/// The direction and address of a standard ID.
pub fn classify(id: u32) -> Result<(Direction, Address), DecodeError> {
    let motor = |base: u16| {
        id.checked_sub(u32::from(base))
            .and_then(|n| MotorId::new(n).ok())
    };
    if id == u32::from(BROADCAST_ID) {
        Ok((Direction::Request, Address::Broadcast))
    } else if let Some(m) = motor(REQUEST_BASE_ID).filter(|_| id < u32::from(REPLY_BASE_ID)) {
        Ok((Direction::Request, Address::Motor(m)))
    } else if let Some(m) = motor(REPLY_BASE_ID).filter(|_| id < u32::from(BROADCAST_ID)) {
        Ok((Direction::Reply, Address::Motor(m)))
    } else {
        Err(DecodeError::UnknownId { id })
    }
}

fn i16_at(d: &[u8; 8], i: usize) -> i16 {
    i16::from_le_bytes([d[i], d[i + 1]])
}

fn u16_at(d: &[u8; 8], i: usize) -> u16 {
    u16::from_le_bytes([d[i], d[i + 1]])
}

fn i32_at(d: &[u8; 8], i: usize) -> i32 {
    i32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]])
}

fn u32_at(d: &[u8; 8], i: usize) -> u32 {
    u32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]])
}

fn pid_index(command: Command, b: u8) -> Result<PidIndex, DecodeError> {
    PidIndex::from_byte(b).ok_or(DecodeError::InvalidField {
        command,
        field: "PID index (byte 1)",
        value: u32::from(b),
        reason: "V3 frames carry 0, V4 frames an index 1–9",
    })
}

fn pid_param(command: Command, d: &[u8; 8]) -> Result<PidParam, DecodeError> {
    if d[1] == 0 {
        Ok(PidParam::V3(PidGainsV3 {
            current_kp: d[2],
            current_ki: d[3],
            speed_kp: d[4],
            speed_ki: d[5],
            position_kp: d[6],
            position_ki: d[7],
        }))
    } else {
        Ok(PidParam::V4 {
            index: pid_index(command, d[1])?,
            value: f32::from_le_bytes([d[4], d[5], d[6], d[7]]),
        })
    }
}

fn decode_request(command: Command, d: &[u8; 8]) -> Result<Request, DecodeError> {
    Ok(match command {
        Command::ReadStatus1 => Request::ReadStatus1,
        Command::ReadStatus2 => Request::ReadStatus2,
        Command::ReadMultiTurnAngle => Request::ReadMultiTurnAngle,
        Command::Torque => Request::Torque {
            iq_centiamps: i16_at(d, 4),
        },
        Command::Speed => Request::Speed {
            speed_centidps: i32_at(d, 4),
        },
        Command::Position => Request::Position {
            max_speed_dps: u16_at(d, 2),
            angle_centideg: i32_at(d, 4),
        },
        Command::Shutdown => Request::Shutdown,
        Command::Stop => Request::Stop,
        Command::BrakeRelease => Request::BrakeRelease,
        Command::BrakeLock => Request::BrakeLock,
        Command::CommWatchdog => Request::SetCommWatchdog {
            timeout_ms: u32_at(d, 4),
        },
        Command::ReadModel => Request::ReadModel,
        Command::ReadFirmwareDate => Request::ReadFirmwareDate,
        Command::ReadPid => Request::ReadPid(if d[1] == 0 {
            PidQuery::V3All
        } else {
            PidQuery::V4(pid_index(command, d[1])?)
        }),
        Command::WritePidRam => Request::WritePid {
            memory: PidMemory::Ram,
            param: pid_param(command, d)?,
        },
        Command::WritePidRom => Request::WritePid {
            memory: PidMemory::Rom,
            param: pid_param(command, d)?,
        },
    })
}

fn decode_reply(command: Command, d: &[u8; 8]) -> Result<Reply, DecodeError> {
    let feedback = || Feedback {
        temperature_c: d[1] as i8,
        iq_centiamps: i16_at(d, 2),
        speed_dps: i16_at(d, 4),
        angle_deg: i16_at(d, 6),
    };
    Ok(match command {
        Command::ReadStatus1 => Reply::Status1(Status1 {
            temperature_c: d[1] as i8,
            brake_released: match d[3] {
                0 => false,
                1 => true,
                v => {
                    return Err(DecodeError::InvalidField {
                        command,
                        field: "brake (byte 3)",
                        value: u32::from(v),
                        reason: "0 = locked, 1 = released",
                    })
                }
            },
            voltage_decivolts: u16_at(d, 4),
            errors: ErrorFlags(u16_at(d, 6)),
        }),
        Command::ReadStatus2 => Reply::Status2(feedback()),
        Command::Torque => Reply::Torque(feedback()),
        Command::Speed => Reply::Speed(feedback()),
        Command::Position => Reply::Position(feedback()),
        Command::ReadMultiTurnAngle => Reply::MultiTurnAngle {
            angle_centideg: i32_at(d, 4),
        },
        Command::Shutdown => Reply::Shutdown,
        Command::Stop => Reply::Stop,
        Command::BrakeRelease => Reply::BrakeRelease,
        Command::BrakeLock => Reply::BrakeLock,
        Command::CommWatchdog => Reply::CommWatchdog {
            timeout_ms: u32_at(d, 4),
        },
        Command::ReadModel => {
            let mut m = [0u8; 7];
            m.copy_from_slice(&d[1..8]);
            Reply::Model(ModelName(m))
        }
        Command::ReadFirmwareDate => Reply::FirmwareDate(FirmwareDate(u32_at(d, 4))),
        Command::ReadPid => Reply::Pid(pid_param(command, d)?),
        Command::WritePidRam => Reply::PidWritten {
            memory: PidMemory::Ram,
            param: pid_param(command, d)?,
        },
        Command::WritePidRom => Reply::PidWritten {
            memory: PidMemory::Rom,
            param: pid_param(command, d)?,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m1() -> MotorId {
        MotorId::new(1).unwrap()
    }

    fn bytes(f: &Frame) -> Vec<u8> {
        f.data().to_vec()
    }

    // Vendor manual test vectors (issue 6), byte for byte.
    #[test]
    fn vendor_vector_position_360_deg_500_dps() {
        let f = Request::position(360.0, 500.0)
            .unwrap()
            .encode(Address::Motor(m1()));
        assert_eq!(f.id(), 0x141);
        assert_eq!(bytes(&f), [0xA4, 0x00, 0xF4, 0x01, 0xA0, 0x8C, 0x00, 0x00]);
        assert_eq!(
            decode(&f).unwrap(),
            Message::Request {
                to: Address::Motor(m1()),
                request: Request::Position {
                    max_speed_dps: 500,
                    angle_centideg: 36_000
                }
            }
        );
    }

    #[test]
    fn vendor_vector_speed_100_dps() {
        let f = Request::speed(100.0).unwrap().encode(Address::Motor(m1()));
        assert_eq!(f.id(), 0x141);
        assert_eq!(bytes(&f), [0xA2, 0x00, 0x00, 0x00, 0x10, 0x27, 0x00, 0x00]);
    }

    #[test]
    fn vendor_vector_torque_1_a() {
        let f = Request::torque(1.0).unwrap().encode(Address::Motor(m1()));
        assert_eq!(f.id(), 0x141);
        assert_eq!(bytes(&f), [0xA1, 0x00, 0x00, 0x00, 0x64, 0x00, 0x00, 0x00]);
    }

    #[test]
    fn vendor_vector_position_reply() {
        let f = Frame::new(0x241, &[0xA4, 0x32, 0x64, 0x00, 0xF4, 0x01, 0x2D, 0x00]).unwrap();
        let fb = Feedback {
            temperature_c: 50,
            iq_centiamps: 100,
            speed_dps: 500,
            angle_deg: 45,
        };
        assert_eq!(
            decode(&f).unwrap(),
            Message::Reply {
                from: m1(),
                reply: Reply::Position(fb)
            }
        );
        assert_eq!(fb.iq_a(), 1.0);
        assert_eq!(Reply::Position(fb).encode(m1()), f);
    }

    #[test]
    fn vendor_vector_status1_reply() {
        let f = Frame::new(0x241, &[0x9A, 0x32, 0x00, 0x01, 0xE5, 0x01, 0x04, 0x00]).unwrap();
        let Message::Reply {
            reply: Reply::Status1(s),
            ..
        } = decode(&f).unwrap()
        else {
            panic!("not a status 1 reply")
        };
        assert_eq!(s.temperature_c, 50);
        assert!(s.brake_released);
        assert_eq!(s.voltage_v(), 48.5);
        assert!(s.errors.contains(ErrorFlags::LOW_VOLTAGE));
        assert_eq!(s.errors.names(), ["low voltage"]);
        assert_eq!(Reply::Status1(s).encode(m1()), f);
    }

    #[test]
    fn vendor_vector_multi_turn_angle_reply() {
        let f = Frame::new(0x241, &[0x92, 0, 0, 0, 0xA0, 0x8C, 0, 0]).unwrap();
        assert_eq!(
            decode(&f).unwrap(),
            Message::Reply {
                from: m1(),
                reply: Reply::MultiTurnAngle {
                    angle_centideg: 36_000
                }
            }
        );
    }

    #[test]
    fn ids_and_broadcast() {
        assert_eq!(MotorId::new(32).unwrap().request_id(), 0x160);
        assert_eq!(MotorId::new(32).unwrap().reply_id(), 0x260);
        assert!(MotorId::new(0).is_err());
        assert!(MotorId::new(33).is_err());
        assert_eq!(Request::Stop.encode(Address::Broadcast).id(), 0x280);
        assert_eq!(
            classify(0x280).unwrap(),
            (Direction::Request, Address::Broadcast)
        );
        for bad in [0x140, 0x161, 0x240, 0x261, 0x27F, 0x281, 0x0, 0x7FF] {
            assert_eq!(
                classify(bad),
                Err(DecodeError::UnknownId { id: bad }),
                "{bad:#x}"
            );
        }
    }

    #[test]
    fn error_flags_by_name() {
        let all: u16 = ErrorFlags::NAMED.iter().map(|(b, _)| b).sum();
        assert_eq!(
            all,
            0x0002 + 0x0004 + 0x0008 + 0x0010 + 0x0040 + 0x0100 + 0x1000 + 0x2000
        );
        let f = ErrorFlags(0x1000 | 0x0080);
        assert_eq!(f.names(), ["over-temperature", "unknown 0x0080"]);
        assert_eq!(f.to_string(), "0x1080 [over-temperature, unknown 0x0080]");
        assert_eq!(ErrorFlags::NONE.to_string(), "none");
    }

    #[test]
    fn pid_layouts_are_told_apart_by_byte_1() {
        let g = PidGainsV3 {
            current_kp: 1,
            current_ki: 2,
            speed_kp: 3,
            speed_ki: 4,
            position_kp: 5,
            position_ki: 6,
        };
        let w3 = Request::WritePid {
            memory: PidMemory::Ram,
            param: PidParam::V3(g),
        };
        assert_eq!(w3.to_bytes(), [0x31, 0, 1, 2, 3, 4, 5, 6]);
        let w4 = Request::WritePid {
            memory: PidMemory::Rom,
            param: PidParam::V4 {
                index: PidIndex::SpeedKp,
                value: 1.5,
            },
        };
        let b = w4.to_bytes();
        assert_eq!(&b[..4], &[0x32, 4, 0, 0]);
        assert_eq!(f32::from_le_bytes([b[4], b[5], b[6], b[7]]), 1.5);
        for r in [
            w3,
            w4,
            Request::ReadPid(PidQuery::V3All),
            Request::ReadPid(PidQuery::V4(PidIndex::PositionKd)),
        ] {
            let f = r.encode(Address::Motor(m1()));
            assert_eq!(
                decode(&f).unwrap(),
                Message::Request {
                    to: Address::Motor(m1()),
                    request: r
                }
            );
        }
        let bad = Frame::new(0x241, &[0x30, 10, 0, 0, 0, 0, 0, 0]).unwrap();
        assert!(matches!(
            decode(&bad),
            Err(DecodeError::InvalidField {
                command: Command::ReadPid,
                ..
            })
        ));
    }

    #[test]
    fn typed_errors() {
        assert_eq!(
            decode_raw(0x141, &[0xA4]),
            Err(DecodeError::WrongLength { len: 1 })
        );
        assert_eq!(
            decode_raw(0x1_0000, &[0; 8]),
            Err(DecodeError::ExtendedId { id: 0x1_0000 })
        );
        assert_eq!(
            decode_raw(0x141, &[0x55, 0, 0, 0, 0, 0, 0, 0]),
            Err(DecodeError::UnknownCommand {
                direction: Direction::Request,
                byte: 0x55
            })
        );
        let e = decode_raw(0x241, &[0x9A, 0, 0, 2, 0, 0, 0, 0]).unwrap_err();
        assert!(e.to_string().contains("brake"), "{e}");
        assert!(matches!(
            Request::position(f64::NAN, 1.0),
            Err(EncodeError::NotFinite { .. })
        ));
        assert!(matches!(
            Request::position(0.0, 70_000.0),
            Err(EncodeError::OutOfRange { .. })
        ));
        assert!(matches!(
            Request::torque(400.0),
            Err(EncodeError::OutOfRange { .. })
        ));
    }

    #[test]
    fn model_and_firmware() {
        let r = Reply::Model(ModelName::from_text("X6S2V3"));
        let f = r.encode(m1());
        assert_eq!(bytes(&f), [0xB5, b'X', b'6', b'S', b'2', b'V', b'3', 0]);
        let Message::Reply {
            reply: Reply::Model(m),
            ..
        } = decode(&f).unwrap()
        else {
            panic!()
        };
        assert_eq!(m.text(), "X6S2V3");
        assert_eq!(ModelName([b'A', 1, 0, 0, 0, 0, 0]).text(), "A\\x01");
        assert_eq!(FirmwareDate(20220106).to_string(), "2022-01-06");
        assert_eq!(FirmwareDate(7).to_string(), "7 (not a date)");
    }
}
