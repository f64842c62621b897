//! The module driver: lifecycle, the cyclic exchange with the motors, faults.
//!
//! Independent of the plugin ABI, so that it runs (and is tested) as plain Rust on any
//! [`Transport`]. Angles are at each motor's output shaft, after its direction and zero offset:
//! `position = direction · (wire angle − zero_offset)`, the convention of the driver SDK's
//! `MotorFeedback`. Motors are in the SDK's order: base, linear…, bending….
//!
//! # One cycle
//! [`ModuleDriver::write`] sends every request of the cycle at once: for each motor its command
//! (0xA4 / 0xA2 / 0xA1, or 0x9C when it keeps its last one), the multi-turn angle (0x92), and
//! every `status_every` cycles (staggered across motors) status 1 (0x9A, the error flags). The
//! two motors of a drive are adjacent, so they get their commands in the same cycle, back to back
//! on the bus. [`ModuleDriver::read`] takes whatever replies have arrived without waiting; a
//! request unanswered after `reply_timeout` faults the module. Motors answer in about 2 ms: a
//! driver that waited for each reply in turn would reach ~500 Hz per motor; this one keeps
//! several cycles in flight. [`ModuleDriver::cycle`] does both and waits for the cycle's replies
//! (tests, tools, and loops slower than the reply latency).
//!
//! # Faults
//! A missing reply, an error flag in status 1, a temperature over `max_temperature_c`, two
//! motors of a drive disagreeing by more than `pair_tolerance_deg`, or a clutch that does not
//! answer put the module in the fault state with the reason ([`FaultReason`]). The driver then
//! holds every motor where it was (or stops and brakes it, `fault_action = "brake"`), keeps
//! reading, and refuses commands until [`ModuleDriver::recover`] finds every motor answering
//! and healthy.

use crate::clutch::{io_request_frame, parse_io_reply, write_gpio, ClutchOutput};
use crate::config::{
    DriveKind, DriverConfig, FaultAction, Interface, MotorConfig, PidLayoutChoice,
};
use crate::frame::Frame;
use crate::protocol::{
    decode, Address, Command, EncodeError, ErrorFlags, FirmwareDate, Message, ModelName, MotorId,
    PidGainsV3, PidIndex, PidLayout, PidMemory, PidParam, PidQuery, Reply, Request,
};
use crate::sim::{BusTiming, SimBus, SimClock, SimMotorSpec};
use crate::transport::{SocketCanTransport, Transport, TransportError};
use std::fmt;
use std::time::Duration;

/// The PID layout of a firmware, judged by its date; `None` when this driver cannot tell.
///
/// Protocol V3.x firmware (dated before mid-2022) packs six `u8` gains per frame; V4.x firmware
/// (from 2023) carries one `f32` per frame by index. Firmware from the months in between is not
/// judged: set `pid_layout` in the config after checking the motor's manual. These bounds come
/// from the manuals' release dates and have not been checked on every motor generation.
pub fn pid_layout_for_firmware(date: FirmwareDate) -> Option<PidLayout> {
    match date.ymd()? {
        (y, m, _) if (y, m) < (2022, 7) && y >= 2018 => Some(PidLayout::V3),
        (y, _, _) if y >= 2023 => Some(PidLayout::V4),
        _ => None,
    }
}

/// A motor in messages: its ID and place, e.g. `motor 3 (linear 2/2)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MotorLabel {
    /// Bus ID.
    pub id: MotorId,
    /// Its drive.
    pub drive: DriveKind,
    /// 1-based place in the drive.
    pub place: usize,
    /// Motors in the drive.
    pub of: usize,
}

impl fmt::Display for MotorLabel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.of > 1 {
            write!(
                f,
                "motor {} ({} {}/{})",
                self.id, self.drive, self.place, self.of
            )
        } else {
            write!(f, "motor {} ({})", self.id, self.drive)
        }
    }
}

/// Why the module is in the fault state.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum FaultReason {
    /// A motor did not answer in time.
    NoReply {
        /// The motor.
        motor: MotorLabel,
        /// The request it did not answer.
        command: Command,
        /// The timeout.
        timeout: Duration,
    },
    /// A motor reports error flags (status 1).
    MotorError {
        /// The motor.
        motor: MotorLabel,
        /// Its flags.
        flags: ErrorFlags,
    },
    /// A motor is hotter than `max_temperature_c`.
    OverTemperature {
        /// The motor.
        motor: MotorLabel,
        /// Its temperature `[°C]`.
        temperature_c: f64,
        /// The limit `[°C]`.
        limit_c: f64,
    },
    /// The two motors of a drive disagree.
    PairDisagreement {
        /// The drive.
        drive: DriveKind,
        /// Its motors.
        motors: [MotorLabel; 2],
        /// Their joint angles `[rad]`.
        joint_rad: [f64; 2],
        /// The tolerance `[rad]`.
        tolerance_rad: f64,
    },
    /// The clutch's IO node did not answer.
    ClutchNoReply {
        /// The node's request ID.
        request_id: u16,
        /// The timeout.
        timeout: Duration,
    },
    /// The clutch's GPIO line could not be written.
    ClutchGpio {
        /// What failed.
        message: String,
    },
    /// The bus failed.
    Transport {
        /// What failed.
        message: String,
    },
}

impl fmt::Display for FaultReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FaultReason::NoReply { motor, command, timeout } => write!(
                f,
                "{motor} did not answer {command} within {:.1} ms",
                timeout.as_secs_f64() * 1000.0
            ),
            FaultReason::MotorError { motor, flags } => {
                write!(f, "{motor} reports {} (error flags {:#06x})", flags.names().join(", "), flags.0)
            }
            FaultReason::OverTemperature {
                motor,
                temperature_c,
                limit_c,
            } => write!(f, "{motor} is at {temperature_c:.0} °C, above max_temperature_c = {limit_c:.0} °C"),
            FaultReason::PairDisagreement {
                drive,
                motors,
                joint_rad,
                tolerance_rad,
            } => write!(
                f,
                "{drive} drive: motors {} and {} disagree by {:.2}° of joint angle ({:.2}° vs {:.2}°), tolerance {:.2}°",
                motors[0].id,
                motors[1].id,
                (joint_rad[0] - joint_rad[1]).abs().to_degrees(),
                joint_rad[0].to_degrees(),
                joint_rad[1].to_degrees(),
                tolerance_rad.to_degrees()
            ),
            FaultReason::ClutchNoReply { request_id, timeout } => write!(
                f,
                "clutch IO node {request_id:#05x} did not answer within {:.1} ms",
                timeout.as_secs_f64() * 1000.0
            ),
            FaultReason::ClutchGpio { message } => write!(f, "clutch GPIO: {message}"),
            FaultReason::Transport { message } => write!(f, "bus: {message}"),
        }
    }
}

/// A fault and the cycle it was raised in.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// Cycle number (counted by [`ModuleDriver::write`]).
    pub cycle: u64,
    /// Why.
    pub reason: FaultReason,
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (cycle {})", self.reason, self.cycle)
    }
}

/// A request that got no answer during a lifecycle step.
#[derive(Debug, Clone, PartialEq)]
pub struct MissingReply {
    /// The motor.
    pub motor: MotorLabel,
    /// The request.
    pub command: Command,
}

impl fmt::Display for MissingReply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} to {}", self.command, self.motor)
    }
}

/// Why a driver call failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DriverError {
    /// The configuration was refused.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The bus could not be opened or failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// Motors did not answer during configure, activate, deactivate or recover.
    #[error("{during}: no reply within {:.1} ms: {}", timeout.as_secs_f64() * 1000.0, missing.iter().map(|m| m.to_string()).collect::<Vec<_>>().join("; "))]
    NoReply {
        /// The step.
        during: &'static str,
        /// What was not answered.
        missing: Vec<MissingReply>,
        /// The timeout.
        timeout: Duration,
    },
    /// The module is in the fault state.
    #[error("module fault: {0}")]
    Fault(Fault),
    /// A call in the wrong lifecycle phase.
    #[error("{call} is not allowed while the driver is {phase}")]
    WrongPhase {
        /// The call.
        call: &'static str,
        /// The phase.
        phase: &'static str,
    },
    /// A lifecycle step found the hardware unfit.
    #[error("{during} refused: {reason}")]
    Refused {
        /// The step.
        during: &'static str,
        /// Why.
        reason: String,
    },
    /// A command that cannot be sent.
    #[error("bad command: {reason}")]
    Command {
        /// Why.
        reason: String,
    },
}

impl From<EncodeError> for DriverError {
    fn from(e: EncodeError) -> Self {
        DriverError::Command {
            reason: e.to_string(),
        }
    }
}

/// What one motor is told to do in a cycle (output-shaft units, after direction and zero).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Setpoint {
    /// Keep doing what it did (only read it).
    #[default]
    Keep,
    /// Turn the output off (0x80, sent once).
    Off,
    /// Go to a position (0xA4).
    Position {
        /// Target `[rad]`.
        position_rad: f64,
        /// Speed limit `[rad/s]`; 0 = the config's `speed_limit_dps`.
        max_velocity_rad_s: f64,
    },
    /// Turn at a speed (0xA2).
    Velocity {
        /// Speed `[rad/s]`.
        velocity_rad_s: f64,
    },
    /// Apply a torque (0xA1, as current through the torque constant).
    Torque {
        /// Torque `[N·m]`.
        torque_nm: f64,
    },
}

impl Setpoint {
    /// A joint-space setpoint of a drive as each of its `n` motors' setpoint: angles and speeds
    /// times the gear ratio, torque divided by it and shared equally.
    pub fn joint_to_motor(self, gear_ratio: f64, n: usize) -> Setpoint {
        match self {
            Setpoint::Position {
                position_rad,
                max_velocity_rad_s,
            } => Setpoint::Position {
                position_rad: position_rad * gear_ratio,
                max_velocity_rad_s: max_velocity_rad_s * gear_ratio,
            },
            Setpoint::Velocity { velocity_rad_s } => Setpoint::Velocity {
                velocity_rad_s: velocity_rad_s * gear_ratio,
            },
            Setpoint::Torque { torque_nm } => Setpoint::Torque {
                torque_nm: torque_nm / gear_ratio / n.max(1) as f64,
            },
            other => other,
        }
    }
}

/// A clutch request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ClutchRequest {
    /// Leave it.
    #[default]
    Keep,
    /// Engage (bending mode).
    Engage,
    /// Release (prismatic mode).
    Release,
}

/// One cycle's command.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModuleCommand {
    /// One setpoint per motor, in motor order.
    pub motors: Vec<Setpoint>,
    /// The clutch.
    pub clutch: ClutchRequest,
}

impl ModuleCommand {
    /// Every motor keeps what it does.
    pub fn keep(config: &DriverConfig) -> ModuleCommand {
        ModuleCommand {
            motors: vec![Setpoint::Keep; config.n_motors()],
            clutch: ClutchRequest::Keep,
        }
    }

    /// Joint-space setpoints per drive (drives not named keep), turned into motor setpoints:
    /// both motors of a drive get the same one.
    pub fn joints(config: &DriverConfig, drives: &[(DriveKind, Setpoint)]) -> ModuleCommand {
        let mut motors = Vec::new();
        for d in &config.drives {
            let sp = drives
                .iter()
                .find(|(k, _)| *k == d.kind)
                .map_or(Setpoint::Keep, |(_, s)| *s);
            for _ in &d.motors {
                motors.push(sp.joint_to_motor(d.gear_ratio, d.motors.len()));
            }
        }
        ModuleCommand {
            motors,
            clutch: ClutchRequest::Keep,
        }
    }
}

/// One motor as last measured.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorState {
    /// Where it is.
    pub label: MotorLabel,
    /// Output-shaft angle `[rad]`.
    pub position_rad: f64,
    /// Output-shaft speed `[rad/s]` (1 °/s resolution).
    pub velocity_rad_s: f64,
    /// Output torque from the current `[N·m]`.
    pub torque_nm: f64,
    /// q-axis current `[A]` (signed like the output).
    pub current_a: f64,
    /// Temperature `[°C]`.
    pub temperature_c: f64,
    /// Error flags of the last status 1.
    pub errors: ErrorFlags,
    /// Brake released, from the last status 1.
    pub brake_released: Option<bool>,
    /// Supply voltage `[V]`, from the last status 1.
    pub voltage_v: Option<f64>,
    /// True when told to run a closed loop (not off) and reporting no error.
    pub enabled: bool,
    /// Cycle of the request whose reply gave the current position.
    pub position_cycle: Option<u64>,
    /// Model string (0xB5).
    pub model: ModelName,
    /// Firmware date (0xB2).
    pub firmware: FirmwareDate,
    /// PID layout in use, if known.
    pub pid_layout: Option<PidLayout>,
    /// PID gains read at configure (V3 gains as numbers).
    pub pid: Vec<(PidIndex, f64)>,
}

/// One drive in joint space.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveState {
    /// Which.
    pub kind: DriveKind,
    /// Joint angle: the motors' mean over the gear ratio `[rad]`.
    pub position_rad: f64,
    /// Joint speed `[rad/s]`.
    pub velocity_rad_s: f64,
    /// Joint torque: the motors' sum times the gear ratio `[N·m]`.
    pub torque_nm: f64,
    /// Joint-angle disagreement of its two motors at the last common cycle `[rad]`.
    pub disagreement_rad: f64,
}

/// The clutch as the driver knows it (it has no sensor: it knows what it switched).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClutchState {
    /// Not switched since configure, or no clutch.
    Unknown,
    /// Released.
    Released,
    /// Engaged.
    Engaged,
    /// A switch was sent to the IO node; not yet confirmed.
    Switching {
        /// Towards engaged.
        engage: bool,
    },
}

/// Counters of the bus traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusStats {
    /// Frames sent.
    pub sent: u64,
    /// Replies matched to a request.
    pub replies: u64,
    /// Frames received that answered nothing outstanding (late, or from another node).
    pub unexpected: u64,
    /// Frames received that are not valid MyActuator or IO-node frames.
    pub invalid: u64,
    /// Motor-cycles skipped because too many requests were in flight.
    pub skipped: u64,
}

/// The module as last measured.
#[derive(Debug, Clone, PartialEq)]
pub struct ModuleState {
    /// Cycles written.
    pub cycle: u64,
    /// Motors, in motor order.
    pub motors: Vec<MotorState>,
    /// Drives, in motor order.
    pub drives: Vec<DriveState>,
    /// The clutch.
    pub clutch: ClutchState,
    /// The fault, while in the fault state.
    pub fault: Option<Fault>,
    /// Traffic counters.
    pub stats: BusStats,
}

/// Lifecycle phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Configured, not driving.
    Inactive,
    /// Driving.
    Active,
    /// A fault was raised; see [`ModuleState::fault`].
    Fault,
}

impl Phase {
    fn name(self) -> &'static str {
        match self {
            Phase::Inactive => "inactive",
            Phase::Active => "active",
            Phase::Fault => "in fault",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    Motor { idx: usize, command: Command },
    Io { engage: bool },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    target: Target,
    cycle: u64,
    deadline: Duration,
    /// A missing reply faults the module (false for the fault action's own frames).
    critical: bool,
}

struct MotorRt {
    cfg: MotorConfig,
    drive: usize,
    last_wire_deg: f64,
    off_sent: bool,
    commanded: bool,
}

/// The driver of one module's MyActuator motors on one bus.
pub struct ModuleDriver<T: Transport> {
    cfg: DriverConfig,
    bus: T,
    motors: Vec<MotorRt>,
    state: ModuleState,
    pending: Vec<Pending>,
    phase: Phase,
    clutch_target: Option<bool>,
}

impl<T: Transport> fmt::Debug for ModuleDriver<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ModuleDriver")
            .field("bus", &self.bus.name())
            .field("phase", &self.phase)
            .field("state", &self.state)
            .finish_non_exhaustive()
    }
}

fn wire_to_rad(m: &MotorConfig, wire_deg: f64) -> f64 {
    (m.direction * (wire_deg - m.zero_offset_deg)).to_radians()
}

fn rad_to_wire(m: &MotorConfig, rad: f64) -> f64 {
    m.zero_offset_deg + m.direction * rad.to_degrees()
}

impl<T: Transport> ModuleDriver<T> {
    /// Configures the module on `bus`: reads every motor's model, firmware, status and angle,
    /// picks each motor's PID layout, writes the configured PID gains (refusing when the layout
    /// is not known), and checks that paired motors agree. Blocks for a few reply times.
    pub fn configure(cfg: DriverConfig, bus: T) -> Result<ModuleDriver<T>, DriverError> {
        let mut motors = Vec::new();
        let mut states = Vec::new();
        let mut drives = Vec::new();
        for (di, d) in cfg.drives.iter().enumerate() {
            drives.push(DriveState {
                kind: d.kind,
                position_rad: 0.0,
                velocity_rad_s: 0.0,
                torque_nm: 0.0,
                disagreement_rad: 0.0,
            });
            for (k, m) in d.motors.iter().enumerate() {
                motors.push(MotorRt {
                    cfg: m.clone(),
                    drive: di,
                    last_wire_deg: m.zero_offset_deg,
                    off_sent: false,
                    commanded: false,
                });
                states.push(MotorState {
                    label: MotorLabel {
                        id: m.id,
                        drive: d.kind,
                        place: k + 1,
                        of: d.motors.len(),
                    },
                    position_rad: 0.0,
                    velocity_rad_s: 0.0,
                    torque_nm: 0.0,
                    current_a: 0.0,
                    temperature_c: 0.0,
                    errors: ErrorFlags::NONE,
                    brake_released: None,
                    voltage_v: None,
                    enabled: false,
                    position_cycle: None,
                    model: ModelName::default(),
                    firmware: FirmwareDate::default(),
                    pid_layout: None,
                    pid: Vec::new(),
                });
            }
        }
        let mut d = ModuleDriver {
            cfg,
            bus,
            motors,
            state: ModuleState {
                cycle: 0,
                motors: states,
                drives,
                clutch: ClutchState::Unknown,
                fault: None,
                stats: BusStats::default(),
            },
            pending: Vec::new(),
            phase: Phase::Inactive,
            clutch_target: None,
        };
        let all: Vec<usize> = (0..d.motors.len()).collect();
        let mut reqs = Vec::new();
        for &i in &all {
            for r in [
                Request::ReadModel,
                Request::ReadFirmwareDate,
                Request::ReadStatus1,
                Request::ReadMultiTurnAngle,
            ] {
                reqs.push((i, r));
            }
        }
        for (i, r) in d.exchange("configure", &reqs)? {
            d.apply(i, &r, 0);
        }
        for i in all.clone() {
            let layout = match d.cfg.pid_layout {
                PidLayoutChoice::Fixed(l) => Some(l),
                PidLayoutChoice::Auto => pid_layout_for_firmware(d.state.motors[i].firmware),
            };
            d.state.motors[i].pid_layout = layout;
        }
        d.configure_pid()?;
        d.update_drives();
        d.check_pairs_now("configure")?;
        Ok(d)
    }

    /// The configuration.
    pub fn config(&self) -> &DriverConfig {
        &self.cfg
    }

    /// The bus.
    pub fn transport(&self) -> &T {
        &self.bus
    }

    /// The lifecycle phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The state as last measured.
    pub fn state(&self) -> &ModuleState {
        &self.state
    }

    /// The fault, while in the fault state.
    pub fn fault(&self) -> Option<&Fault> {
        self.state.fault.as_ref()
    }

    fn label(&self, i: usize) -> MotorLabel {
        self.state.motors[i].label
    }

    fn send(&mut self, frame: &Frame) -> Result<(), TransportError> {
        self.bus.send(frame)?;
        self.state.stats.sent += 1;
        Ok(())
    }

    fn send_motor(&mut self, i: usize, r: &Request, critical: bool) -> Result<(), TransportError> {
        let id = self.motors[i].cfg.id;
        self.send(&r.encode(Address::Motor(id)))?;
        let deadline = self.bus.now() + self.cfg.reply_timeout;
        self.pending.push(Pending {
            target: Target::Motor {
                idx: i,
                command: r.command(),
            },
            cycle: self.state.cycle,
            deadline,
            critical,
        });
        Ok(())
    }

    /// Sends `reqs` at once and waits for every reply (lifecycle steps, not the cyclic path).
    fn exchange(
        &mut self,
        during: &'static str,
        reqs: &[(usize, Request)],
    ) -> Result<Vec<(usize, Reply)>, DriverError> {
        self.pending.clear();
        for (i, r) in reqs {
            self.send_motor(*i, r, true)?;
        }
        let mut out = Vec::new();
        let keep = |d: &mut Self, f: &Frame, out: &mut Vec<(usize, Reply)>| {
            if let Some((p, r)) = d.match_reply(f) {
                if let Target::Motor { idx, .. } = p.target {
                    out.push((idx, r));
                }
            }
        };
        while let Some(deadline) = self.pending.iter().map(|p| p.deadline).min() {
            let now = self.bus.now();
            if now >= deadline {
                // Late to look (a descheduled thread): what has arrived still counts.
                while !self.pending.is_empty() {
                    match self.bus.try_recv()? {
                        Some(f) => keep(self, &f, &mut out),
                        None => break,
                    }
                }
                break;
            }
            if let Some(f) = self.bus.recv_timeout(deadline - now)? {
                keep(self, &f, &mut out);
            }
        }
        let missing: Vec<MissingReply> = self
            .pending
            .drain(..)
            .filter_map(|p| match p.target {
                Target::Motor { idx, command } => Some((idx, command)),
                Target::Io { .. } => None,
            })
            .map(|(idx, command)| MissingReply {
                motor: self.state.motors[idx].label,
                command,
            })
            .collect();
        if missing.is_empty() {
            Ok(out)
        } else {
            Err(DriverError::NoReply {
                during,
                missing,
                timeout: self.cfg.reply_timeout,
            })
        }
    }

    /// Matches a received frame to the oldest pending request it answers.
    fn match_reply(&mut self, f: &Frame) -> Option<(Pending, Reply)> {
        if let ClutchOutput::IoNode { request_id, .. } = self.cfg.clutch {
            if let Some((_, on)) = parse_io_reply(f, request_id) {
                let engage = self.cfg.clutch.level(true) == on;
                let pos = self
                    .pending
                    .iter()
                    .position(|p| p.target == Target::Io { engage });
                return match pos {
                    Some(k) => {
                        self.pending.remove(k);
                        self.state.stats.replies += 1;
                        self.state.clutch = if engage {
                            ClutchState::Engaged
                        } else {
                            ClutchState::Released
                        };
                        None
                    }
                    None => {
                        self.state.stats.unexpected += 1;
                        None
                    }
                };
            }
        }
        let (from, reply) = match decode(f) {
            Ok(Message::Reply { from, reply }) => (from, reply),
            Ok(Message::Request { .. }) => {
                // Another host on the bus; not for us.
                self.state.stats.unexpected += 1;
                return None;
            }
            Err(_) => {
                self.state.stats.invalid += 1;
                return None;
            }
        };
        let Some(idx) = self.motors.iter().position(|m| m.cfg.id == from) else {
            self.state.stats.unexpected += 1;
            return None;
        };
        let command = reply.command();
        let pos = self
            .pending
            .iter()
            .position(|p| p.target == Target::Motor { idx, command });
        match pos {
            Some(k) => {
                self.state.stats.replies += 1;
                Some((self.pending.remove(k), reply))
            }
            None => {
                self.state.stats.unexpected += 1;
                None
            }
        }
    }

    /// Applies a reply of motor `i` to a request of `cycle`.
    fn apply(&mut self, i: usize, r: &Reply, cycle: u64) {
        let m = &mut self.motors[i];
        let s = &mut self.state.motors[i];
        let dir = m.cfg.direction;
        if let Some(fb) = r.feedback() {
            s.temperature_c = f64::from(fb.temperature_c);
            s.current_a = dir * fb.iq_a();
            s.torque_nm = s.current_a * m.cfg.torque_constant_nm_per_a;
            s.velocity_rad_s = dir * f64::from(fb.speed_dps).to_radians();
            if !self.cfg.multi_turn_feedback {
                m.last_wire_deg = f64::from(fb.angle_deg);
                s.position_rad = wire_to_rad(&m.cfg, m.last_wire_deg);
                s.position_cycle = Some(cycle);
            }
        }
        match *r {
            Reply::MultiTurnAngle { angle_centideg } => {
                m.last_wire_deg = f64::from(angle_centideg) / 100.0;
                s.position_rad = wire_to_rad(&m.cfg, m.last_wire_deg);
                s.position_cycle = Some(cycle);
            }
            Reply::Status1(st) => {
                s.temperature_c = f64::from(st.temperature_c);
                s.errors = st.errors;
                s.brake_released = Some(st.brake_released);
                s.voltage_v = Some(st.voltage_v());
            }
            Reply::Model(name) => s.model = name,
            Reply::FirmwareDate(date) => s.firmware = date,
            _ => {}
        }
        s.enabled = m.commanded && !m.off_sent && s.errors.is_empty();
    }

    /// Health checks after a reply; the first problem found.
    fn check_motor(&self, i: usize) -> Option<FaultReason> {
        let s = &self.state.motors[i];
        if !s.errors.is_empty() {
            return Some(FaultReason::MotorError {
                motor: s.label,
                flags: s.errors,
            });
        }
        if s.temperature_c > self.cfg.max_temperature_c {
            return Some(FaultReason::OverTemperature {
                motor: s.label,
                temperature_c: s.temperature_c,
                limit_c: self.cfg.max_temperature_c,
            });
        }
        None
    }

    /// The pair disagreement of drive `d`, when both its motors have a position from the same
    /// cycle.
    fn check_pair(&mut self, d: usize) -> Option<FaultReason> {
        let idx: Vec<usize> = (0..self.motors.len())
            .filter(|&i| self.motors[i].drive == d)
            .collect();
        let [a, b] = idx[..] else {
            return None;
        };
        let (sa, sb) = (&self.state.motors[a], &self.state.motors[b]);
        if sa.position_cycle.is_none() || sa.position_cycle != sb.position_cycle {
            return None;
        }
        let g = self.cfg.drives[d].gear_ratio;
        let joint = [sa.position_rad / g, sb.position_rad / g];
        let diff = (joint[0] - joint[1]).abs();
        self.state.drives[d].disagreement_rad = diff;
        (diff > self.cfg.pair_tolerance_rad).then(|| FaultReason::PairDisagreement {
            drive: self.cfg.drives[d].kind,
            motors: [sa.label, sb.label],
            joint_rad: joint,
            tolerance_rad: self.cfg.pair_tolerance_rad,
        })
    }

    fn check_pairs_now(&mut self, during: &'static str) -> Result<(), DriverError> {
        for d in 0..self.cfg.drives.len() {
            if let Some(r) = self.check_pair(d) {
                return Err(DriverError::Refused {
                    during,
                    reason: r.to_string(),
                });
            }
        }
        Ok(())
    }

    fn check_health_now(&self, during: &'static str) -> Result<(), DriverError> {
        for i in 0..self.motors.len() {
            if let Some(r) = self.check_motor(i) {
                return Err(DriverError::Refused {
                    during,
                    reason: r.to_string(),
                });
            }
        }
        Ok(())
    }

    fn update_drives(&mut self) {
        for (d, dc) in self.cfg.drives.iter().enumerate() {
            let ms: Vec<&MotorState> = self
                .motors
                .iter()
                .zip(&self.state.motors)
                .filter(|(m, _)| m.drive == d)
                .map(|(_, s)| s)
                .collect();
            let n = ms.len().max(1) as f64;
            let ds = &mut self.state.drives[d];
            ds.position_rad = ms.iter().map(|s| s.position_rad).sum::<f64>() / n / dc.gear_ratio;
            ds.velocity_rad_s =
                ms.iter().map(|s| s.velocity_rad_s).sum::<f64>() / n / dc.gear_ratio;
            ds.torque_nm = ms.iter().map(|s| s.torque_nm).sum::<f64>() * dc.gear_ratio;
        }
    }

    fn configure_pid(&mut self) -> Result<(), DriverError> {
        let n = self.motors.len();
        // Read the gains of every motor whose layout is known.
        let mut reqs = Vec::new();
        for i in 0..n {
            match self.state.motors[i].pid_layout {
                Some(PidLayout::V3) => reqs.push((i, Request::ReadPid(PidQuery::V3All))),
                Some(PidLayout::V4) => {
                    for index in PidIndex::ALL {
                        reqs.push((i, Request::ReadPid(PidQuery::V4(index))));
                    }
                }
                None => {}
            }
        }
        let replies = self.exchange("configure (reading PID gains)", &reqs)?;
        for (i, r) in &replies {
            if let Reply::Pid(p) = r {
                let s = &mut self.state.motors[*i];
                match (p, s.pid_layout) {
                    (PidParam::V3(g), Some(PidLayout::V3)) => s.pid = v3_list(g),
                    (PidParam::V4 { index, value }, Some(PidLayout::V4)) => s.pid.push((*index, f64::from(*value))),
                    _ => {
                        return Err(DriverError::Refused {
                            during: "configure",
                            reason: format!(
                                "{} answered a PID read in the {} layout, but its firmware {} implies {}: set pid_layout to match the motor",
                                s.label,
                                match p.layout() {
                                    PidLayout::V3 => "v3",
                                    PidLayout::V4 => "v4",
                                },
                                s.firmware,
                                s.pid_layout.map_or("an unknown layout".to_string(), |l| l.to_string()),
                            ),
                        })
                    }
                }
            }
        }
        if self.cfg.pid.is_empty() {
            return Ok(());
        }
        let mut writes = Vec::new();
        for i in 0..n {
            let s = &self.state.motors[i];
            match s.pid_layout {
                None => {
                    return Err(DriverError::Refused {
                        during: "configure",
                        reason: format!(
                            "[pid] is set but the PID frame layout of {} (model {:?}, firmware {}) is not known: V3 and V4 firmware read these bytes differently, and a wrong guess overwrites the gains. Check the motor's protocol version and set pid_layout = \"v3\" or \"v4\"",
                            s.label, s.model.text(), s.firmware
                        ),
                    })
                }
                Some(PidLayout::V4) => {
                    for (index, v) in &self.cfg.pid {
                        writes.push((
                            i,
                            Request::WritePid {
                                memory: PidMemory::Ram,
                                param: PidParam::V4 {
                                    index: *index,
                                    value: *v as f32,
                                },
                            },
                        ));
                    }
                }
                Some(PidLayout::V3) => {
                    let mut g = v3_gains(&s.pid);
                    for (index, v) in &self.cfg.pid {
                        let slot = match index {
                            PidIndex::CurrentKp => &mut g.current_kp,
                            PidIndex::CurrentKi => &mut g.current_ki,
                            PidIndex::SpeedKp => &mut g.speed_kp,
                            PidIndex::SpeedKi => &mut g.speed_ki,
                            PidIndex::PositionKp => &mut g.position_kp,
                            PidIndex::PositionKi => &mut g.position_ki,
                            kd => {
                                return Err(DriverError::Refused {
                                    during: "configure",
                                    reason: format!("[pid] {}: {} has V3 firmware, which has no KD gains", kd.name(), s.label),
                                })
                            }
                        };
                        if v.fract() != 0.0 || *v > 255.0 {
                            return Err(DriverError::Refused {
                                during: "configure",
                                reason: format!("[pid] {} = {v}: {} has V3 firmware, whose gains are whole numbers 0–255", index.name(), s.label),
                            });
                        }
                        *slot = *v as u8;
                    }
                    writes.push((
                        i,
                        Request::WritePid {
                            memory: PidMemory::Ram,
                            param: PidParam::V3(g),
                        },
                    ));
                }
            }
        }
        for (i, r) in self.exchange("configure (writing PID gains)", &writes)? {
            if let Reply::PidWritten { param, .. } = r {
                let s = &mut self.state.motors[i];
                match param {
                    PidParam::V3(g) => s.pid = v3_list(&g),
                    PidParam::V4 { index, value } => {
                        if let Some(e) = s.pid.iter_mut().find(|(k, _)| *k == index) {
                            e.1 = f64::from(value);
                        }
                    }
                }
            }
        }
        Ok(())
    }

    fn require(&self, call: &'static str, ok: &[Phase]) -> Result<(), DriverError> {
        if ok.contains(&self.phase) {
            Ok(())
        } else {
            Err(DriverError::WrongPhase {
                call,
                phase: self.phase.name(),
            })
        }
    }

    /// Inactive → Active: checks every motor's status, arms the comm-loss watchdog (0xB3), holds
    /// each motor where it is (0xA4) and releases the brakes (0x77).
    pub fn activate(&mut self) -> Result<(), DriverError> {
        self.require("activate", &[Phase::Inactive])?;
        let n = self.motors.len();
        let mut reqs = Vec::new();
        for i in 0..n {
            reqs.push((i, Request::ReadStatus1));
            reqs.push((i, Request::ReadMultiTurnAngle));
        }
        for (i, r) in self.exchange("activate", &reqs)? {
            self.apply(i, &r, self.state.cycle);
        }
        self.update_drives();
        self.check_health_now("activate")?;
        self.check_pairs_now("activate")?;
        let ms = self.cfg.comm_watchdog_ms;
        let reqs: Vec<_> = (0..n)
            .map(|i| (i, Request::SetCommWatchdog { timeout_ms: ms }))
            .collect();
        for (i, r) in self.exchange("activate (arming the comm-loss watchdog)", &reqs)? {
            if r != (Reply::CommWatchdog { timeout_ms: ms }) {
                return Err(DriverError::Refused {
                    during: "activate",
                    reason: format!(
                        "{} answered {r:?} to arming its comm-loss watchdog at {ms} ms",
                        self.label(i)
                    ),
                });
            }
        }
        let mut reqs = Vec::new();
        for i in 0..n {
            reqs.push((i, self.hold_request(i)?));
        }
        for (i, r) in self.exchange("activate (holding position)", &reqs)? {
            self.apply(i, &r, self.state.cycle);
        }
        let reqs: Vec<_> = (0..n)
            .filter(|&i| self.motors[i].cfg.has_brake)
            .map(|i| (i, Request::BrakeRelease))
            .collect();
        self.exchange("activate (releasing the brakes)", &reqs)?;
        for i in 0..n {
            self.motors[i].commanded = true;
            self.motors[i].off_sent = false;
            self.state.motors[i].enabled = true;
            self.state.motors[i].brake_released = Some(true);
        }
        self.phase = Phase::Active;
        Ok(())
    }

    fn hold_request(&self, i: usize) -> Result<Request, DriverError> {
        Ok(Request::position(
            self.motors[i].last_wire_deg,
            self.cfg.speed_limit_dps,
        )?)
    }

    /// Active (or fault) → Inactive. With `make_safe` (an ordinary stop): stop (0x81), lock the
    /// brakes (0x78), turn the outputs off (0x80) and disarm the watchdog. Without (a hot swap
    /// hands the running motors to another driver): send nothing, leave everything as it is.
    pub fn deactivate(&mut self, make_safe: bool) -> Result<(), DriverError> {
        self.require("deactivate", &[Phase::Active, Phase::Fault])?;
        self.pending.clear();
        self.phase = Phase::Inactive;
        if !make_safe {
            return Ok(());
        }
        let n = self.motors.len();
        let mut first_err = None;
        let steps: [(&'static str, Request, bool); 4] = [
            ("deactivate (stop)", Request::Stop, false),
            ("deactivate (locking the brakes)", Request::BrakeLock, true),
            ("deactivate (output off)", Request::Shutdown, false),
            (
                "deactivate (disarming the watchdog)",
                Request::SetCommWatchdog { timeout_ms: 0 },
                false,
            ),
        ];
        for (during, req, brake_only) in steps {
            let reqs: Vec<_> = (0..n)
                .filter(|&i| !brake_only || self.motors[i].cfg.has_brake)
                .map(|i| (i, req))
                .collect();
            // Every step is tried, even when a motor is silent: the others still get safe.
            if let Err(e) = self.exchange(during, &reqs) {
                first_err.get_or_insert(e);
            }
        }
        for (m, s) in self.motors.iter_mut().zip(&mut self.state.motors) {
            m.commanded = false;
            s.enabled = false;
            if m.cfg.has_brake {
                s.brake_released = Some(false);
            }
        }
        match first_err {
            None => Ok(()),
            Some(e) => Err(e),
        }
    }

    /// Fault → Inactive when every motor answers, reports no error flag, is below the
    /// temperature limit and agrees with its pair; otherwise the reason it still fails.
    pub fn recover(&mut self) -> Result<(), DriverError> {
        self.require("recover", &[Phase::Fault, Phase::Inactive])?;
        let n = self.motors.len();
        let mut reqs = Vec::new();
        for i in 0..n {
            reqs.push((i, Request::ReadStatus1));
            reqs.push((i, Request::ReadMultiTurnAngle));
        }
        let replies = self.exchange("recover", &reqs)?;
        self.state.cycle += 1;
        for (i, r) in replies {
            self.apply(i, &r, self.state.cycle);
        }
        self.update_drives();
        self.check_health_now("recover")?;
        self.check_pairs_now("recover")?;
        self.state.fault = None;
        self.phase = Phase::Inactive;
        Ok(())
    }

    fn raise(&mut self, reason: FaultReason) {
        if self.phase == Phase::Fault {
            return;
        }
        self.phase = Phase::Fault;
        self.state.fault = Some(Fault {
            cycle: self.state.cycle,
            reason,
        });
        // The fault action's frames are not waited for: a dead motor must not block the others.
        for i in 0..self.motors.len() {
            let reqs = match self.cfg.fault_action {
                FaultAction::Hold => match self.hold_request(i) {
                    Ok(r) => vec![r],
                    Err(_) => vec![Request::Stop],
                },
                FaultAction::Brake => {
                    if self.motors[i].cfg.has_brake {
                        vec![Request::Stop, Request::BrakeLock]
                    } else {
                        vec![Request::Stop]
                    }
                }
            };
            for r in reqs {
                let _ = self.send_motor(i, &r, false);
            }
        }
    }

    fn fault_error(&self) -> DriverError {
        match &self.state.fault {
            Some(f) => DriverError::Fault(f.clone()),
            None => DriverError::WrongPhase {
                call: "read",
                phase: self.phase.name(),
            },
        }
    }

    fn motion_request(&mut self, i: usize, sp: Setpoint) -> Result<Request, DriverError> {
        let m = &self.motors[i].cfg;
        let finite = |what: &str, v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(DriverError::Command {
                    reason: format!("{}: {what} is {v}", self.state.motors[i].label),
                })
            }
        };
        let r = match sp {
            Setpoint::Keep => Request::ReadStatus2,
            Setpoint::Off => {
                if self.motors[i].off_sent {
                    Request::ReadStatus2
                } else {
                    self.motors[i].off_sent = true;
                    Request::Shutdown
                }
            }
            Setpoint::Position {
                position_rad,
                max_velocity_rad_s,
            } => {
                let p = finite("position_rad", position_rad)?;
                let v = finite("max_velocity_rad_s", max_velocity_rad_s)?
                    .abs()
                    .to_degrees();
                let v = if v > 0.0 {
                    v.ceil().max(1.0)
                } else {
                    self.cfg.speed_limit_dps
                };
                Request::position(rad_to_wire(m, p), v.min(65535.0))?
            }
            Setpoint::Velocity { velocity_rad_s } => Request::speed(
                m.direction * finite("velocity_rad_s", velocity_rad_s)?.to_degrees(),
            )?,
            Setpoint::Torque { torque_nm } => {
                let iq = m.direction * finite("torque_nm", torque_nm)? / m.torque_constant_nm_per_a;
                Request::torque(iq.clamp(-m.max_current_a, m.max_current_a))?
            }
        };
        if !matches!(sp, Setpoint::Keep | Setpoint::Off) {
            self.motors[i].off_sent = false;
            self.motors[i].commanded = true;
        }
        Ok(r)
    }

    /// Sends one cycle's requests (never waits). In the fault state it sends only reads and
    /// returns the fault.
    pub fn write(&mut self, cmd: &ModuleCommand) -> Result<(), DriverError> {
        self.require("write", &[Phase::Active, Phase::Fault])?;
        let n = self.motors.len();
        if cmd.motors.len() != n {
            return Err(DriverError::Command {
                reason: format!("{} setpoints for {n} motors", cmd.motors.len()),
            });
        }
        let faulted = self.phase == Phase::Fault;
        // Throttle whole cycles, never single motors: the two motors of a drive stay in the
        // same cycle, and the motors with high IDs (which lose arbitration) are not starved.
        let mut in_flight: Vec<u64> = self
            .pending
            .iter()
            .filter(|p| p.critical)
            .map(|p| p.cycle)
            .collect();
        in_flight.sort_unstable();
        in_flight.dedup();
        if in_flight.len() >= self.cfg.max_in_flight as usize {
            self.state.stats.skipped += 1;
            return if faulted {
                Err(self.fault_error())
            } else {
                Ok(())
            };
        }
        let mut requests = Vec::with_capacity(n);
        for (i, sp) in cmd.motors.iter().enumerate() {
            requests.push(if faulted {
                Request::ReadStatus2
            } else {
                self.motion_request(i, *sp)?
            });
        }
        self.state.cycle += 1;
        let cycle = self.state.cycle;
        let every = u64::from(self.cfg.status_every);
        let mut frames: [Vec<(usize, Request)>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        for (i, r) in requests.iter().enumerate() {
            frames[0].push((i, *r));
            if self.cfg.multi_turn_feedback {
                frames[1].push((i, Request::ReadMultiTurnAngle));
            }
            if faulted || (cycle + i as u64) % every == 0 {
                frames[2].push((i, Request::ReadStatus1));
            }
        }
        // Every motor's command first, so that the two motors of a drive get theirs back to
        // back on the bus; then the angles; then the status reads.
        let mut result = Ok(());
        for (i, r) in frames.iter().flatten() {
            if let Err(e) = self.send_motor(*i, r, true) {
                self.raise(FaultReason::Transport {
                    message: e.to_string(),
                });
                result = Err(DriverError::Transport(e));
                break;
            }
        }
        if result.is_ok() && !faulted {
            result = self.write_clutch(cmd.clutch);
        }
        if result.is_ok() && faulted {
            return Err(self.fault_error());
        }
        result
    }

    fn write_clutch(&mut self, req: ClutchRequest) -> Result<(), DriverError> {
        let engage = match req {
            ClutchRequest::Keep => return Ok(()),
            ClutchRequest::Engage => true,
            ClutchRequest::Release => false,
        };
        if self.clutch_target == Some(engage) {
            return Ok(());
        }
        match self.cfg.clutch.clone() {
            ClutchOutput::None => Err(DriverError::Command {
                reason: "a clutch switch was requested but this module has no [clutch] configured"
                    .to_string(),
            }),
            ClutchOutput::IoNode {
                request_id,
                channel,
                ..
            } => {
                let level = self.cfg.clutch.level(engage);
                self.send(&io_request_frame(request_id, channel, level))?;
                self.pending
                    .retain(|p| !matches!(p.target, Target::Io { .. }));
                let deadline = self.bus.now() + self.cfg.reply_timeout;
                self.pending.push(Pending {
                    target: Target::Io { engage },
                    cycle: self.state.cycle,
                    deadline,
                    critical: true,
                });
                self.clutch_target = Some(engage);
                self.state.clutch = ClutchState::Switching { engage };
                Ok(())
            }
            ClutchOutput::Gpio { value_path, .. } => {
                let level = self.cfg.clutch.level(engage);
                match write_gpio(&value_path, level) {
                    Ok(()) => {
                        self.clutch_target = Some(engage);
                        self.state.clutch = if engage {
                            ClutchState::Engaged
                        } else {
                            ClutchState::Released
                        };
                        Ok(())
                    }
                    Err(e) => {
                        let message = format!("{}: {e}", value_path.display());
                        self.raise(FaultReason::ClutchGpio { message });
                        Err(self.fault_error())
                    }
                }
            }
        }
    }

    fn process(&mut self, f: &Frame) {
        let Some((p, r)) = self.match_reply(f) else {
            return;
        };
        let Target::Motor { idx, .. } = p.target else {
            return;
        };
        self.apply(idx, &r, p.cycle);
        if !p.critical {
            return;
        }
        if let Some(reason) = self.check_motor(idx) {
            self.raise(reason);
        }
        if matches!(r, Reply::MultiTurnAngle { .. })
            || (!self.cfg.multi_turn_feedback && r.feedback().is_some())
        {
            let d = self.motors[idx].drive;
            if let Some(reason) = self.check_pair(d) {
                self.raise(reason);
            }
        }
    }

    /// Faults on requests whose deadline is before `now`; call it after draining the frames
    /// that arrived by `now` (a thread preempted between the two must not see false timeouts).
    fn expire(&mut self, now: Duration) {
        let mut expired = Vec::new();
        self.pending.retain(|p| {
            if p.deadline < now {
                expired.push(*p);
                false
            } else {
                true
            }
        });
        for p in expired.into_iter().filter(|p| p.critical) {
            let reason = match p.target {
                Target::Motor { idx, command } => FaultReason::NoReply {
                    motor: self.label(idx),
                    command,
                    timeout: self.cfg.reply_timeout,
                },
                Target::Io { engage } => {
                    self.state.clutch = ClutchState::Unknown;
                    let _ = engage;
                    FaultReason::ClutchNoReply {
                        request_id: match self.cfg.clutch {
                            ClutchOutput::IoNode { request_id, .. } => request_id,
                            _ => 0,
                        },
                        timeout: self.cfg.reply_timeout,
                    }
                }
            };
            self.raise(reason);
        }
    }

    /// Takes the replies that have arrived (never waits), checks timeouts, flags, temperatures
    /// and pairs, and returns the state, or the fault.
    pub fn read(&mut self) -> Result<&ModuleState, DriverError> {
        self.require("read", &[Phase::Active, Phase::Fault])?;
        // The clock first: everything due by `now` is then drained before deadlines are judged.
        let now = self.bus.now();
        loop {
            match self.bus.try_recv() {
                Ok(Some(f)) => self.process(&f),
                Ok(None) => break,
                Err(e) => {
                    self.raise(FaultReason::Transport {
                        message: e.to_string(),
                    });
                    break;
                }
            }
        }
        self.expire(now);
        self.update_drives();
        if self.phase == Phase::Fault {
            return Err(self.fault_error());
        }
        Ok(&self.state)
    }

    /// One blocking cycle: [`ModuleDriver::write`], wait until this cycle's replies are in (or
    /// their timeouts pass), then [`ModuleDriver::read`].
    pub fn cycle(&mut self, cmd: &ModuleCommand) -> Result<&ModuleState, DriverError> {
        match self.write(cmd) {
            Ok(()) | Err(DriverError::Fault(_)) => {}
            Err(e) => return Err(e),
        }
        let cycle = self.state.cycle;
        while let Some(deadline) = self
            .pending
            .iter()
            .filter(|p| p.cycle == cycle && p.critical)
            .map(|p| p.deadline)
            .min()
        {
            let now = self.bus.now();
            if now > deadline {
                break;
            }
            let wait = deadline - now + Duration::from_micros(1);
            match self.bus.recv_timeout(wait) {
                Ok(Some(f)) => self.process(&f),
                Ok(None) => {}
                Err(e) => {
                    self.raise(FaultReason::Transport {
                        message: e.to_string(),
                    });
                    break;
                }
            }
        }
        self.read()
    }
}

fn v3_list(g: &PidGainsV3) -> Vec<(PidIndex, f64)> {
    vec![
        (PidIndex::CurrentKp, f64::from(g.current_kp)),
        (PidIndex::CurrentKi, f64::from(g.current_ki)),
        (PidIndex::SpeedKp, f64::from(g.speed_kp)),
        (PidIndex::SpeedKi, f64::from(g.speed_ki)),
        (PidIndex::PositionKp, f64::from(g.position_kp)),
        (PidIndex::PositionKi, f64::from(g.position_ki)),
    ]
}

fn v3_gains(list: &[(PidIndex, f64)]) -> PidGainsV3 {
    let get = |k: PidIndex| {
        list.iter()
            .find(|(i, _)| *i == k)
            .map_or(0, |(_, v)| v.clamp(0.0, 255.0) as u8)
    };
    PidGainsV3 {
        current_kp: get(PidIndex::CurrentKp),
        current_ki: get(PidIndex::CurrentKi),
        speed_kp: get(PidIndex::SpeedKp),
        speed_ki: get(PidIndex::SpeedKi),
        position_kp: get(PidIndex::PositionKp),
        position_ki: get(PidIndex::PositionKi),
    }
}

/// A simulated bus with the config's motors (X6-40 and X4-24 by model, starting at their zero
/// offsets) and, for an IO-node clutch, the IO node.
pub fn sim_bus_for(cfg: &DriverConfig, clock: SimClock) -> SimBus {
    let bus = SimBus::new(clock);
    bus.set_timing(BusTiming {
        reply_latency: Duration::from_secs_f64(cfg.sim.latency_ms / 1000.0),
        ..BusTiming::default()
    });
    for (_, m) in cfg.motors() {
        let mut spec = match m.model.as_str() {
            "X4-24" => SimMotorSpec::x4_24(m.id),
            _ => SimMotorSpec::x6_40(m.id),
        };
        spec.initial_angle_deg = m.zero_offset_deg;
        spec.has_brake = m.has_brake;
        bus.add_motor(spec);
    }
    if let ClutchOutput::IoNode { request_id, .. } = cfg.clutch {
        bus.add_io_node(request_id);
    }
    bus
}

/// Opens the bus the config names: SocketCAN, an in-process simulated bus (real time), or a
/// simulated bus in another process.
pub fn open_transport(cfg: &DriverConfig) -> Result<Box<dyn Transport>, DriverError> {
    Ok(match &cfg.interface {
        Interface::Can(name) => Box::new(SocketCanTransport::open(name)?),
        Interface::Sim => Box::new(sim_bus_for(cfg, SimClock::real_time()).transport()),
        Interface::SimRemote(path) => Box::new(crate::sim::RemoteSimTransport::connect(path)?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_by_firmware_date() {
        assert_eq!(
            pid_layout_for_firmware(FirmwareDate(20211110)),
            Some(PidLayout::V3)
        );
        assert_eq!(
            pid_layout_for_firmware(FirmwareDate(20230815)),
            Some(PidLayout::V4)
        );
        assert_eq!(pid_layout_for_firmware(FirmwareDate(20221001)), None);
        assert_eq!(pid_layout_for_firmware(FirmwareDate(7)), None);
    }

    #[test]
    fn joint_setpoints_split_over_a_pair() {
        let t = Setpoint::Torque { torque_nm: 3.0 }.joint_to_motor(1.5, 2);
        assert_eq!(t, Setpoint::Torque { torque_nm: 1.0 });
        let p = Setpoint::Position {
            position_rad: 1.0,
            max_velocity_rad_s: 0.5,
        }
        .joint_to_motor(2.0, 2);
        assert_eq!(
            p,
            Setpoint::Position {
                position_rad: 2.0,
                max_velocity_rad_s: 1.0
            }
        );
    }
}
