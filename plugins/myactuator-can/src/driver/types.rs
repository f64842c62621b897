//! The driver's public types: what it is told (setpoints, module commands), what it measures
//! (motor, drive and module state, bus counters), its lifecycle phase, and why it faults or fails.

use crate::config::{DriveKind, DriverConfig};
use crate::transport::TransportError;
use pbt_myactuator_protocol::{
    Command, EncodeError, ErrorFlags, FirmwareDate, ModelName, MotorId, PidIndex, PidLayout,
};
use std::fmt;
use std::time::Duration;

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
    /// A motor in position control kept a torque above its limit (0xA4 cannot carry one).
    TorqueLimit {
        /// The motor.
        motor: MotorLabel,
        /// Its measured output torque `[N·m]`.
        torque_nm: f64,
        /// The commanded limit `[N·m]`.
        limit_nm: f64,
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
    /// The driver sent no cycle for longer than the motors' comm-loss watchdog (0xB3): they
    /// have turned their outputs off and locked their brakes.
    Silent {
        /// Time between the last two cycles that sent frames.
        gap: Duration,
        /// The watchdog armed at activation.
        watchdog: Duration,
    },
    /// A motor whose brake the driver released reports it locked (status 1): it stopped by
    /// itself (its watchdog tripped, or it lost power).
    BrakeLocked {
        /// The motor.
        motor: MotorLabel,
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
            FaultReason::TorqueLimit {
                motor,
                torque_nm,
                limit_nm,
            } => write!(
                f,
                "{motor} held {torque_nm:.2} N·m in position control, above its {limit_nm:.2} N·m limit"
            ),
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
            FaultReason::Silent { gap, watchdog } => write!(
                f,
                "the driver sent nothing for {:.1} ms, longer than the motors' comm-loss watchdog ({} ms): they have turned off and locked their brakes",
                gap.as_secs_f64() * 1000.0,
                watchdog.as_millis()
            ),
            FaultReason::BrakeLocked { motor } => write!(
                f,
                "{motor} reports its brake locked although the driver released it: it stopped by itself (comm-loss watchdog or power)"
            ),
        }
    }
}

/// A fault and the cycle it was raised in.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// Cycle number (counted by [`ModuleDriver::write`](super::ModuleDriver::write)).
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
        /// Torque limit `[N·m]`; 0 = none. 0xA4 has no field for it (V4.2 §2.21.2: the motor's
        /// own "Max Torque Current" applies), so the driver watches the measured torque and
        /// faults (holding) when it stays above the limit.
        max_torque_nm: f64,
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
                max_torque_nm,
            } => Setpoint::Position {
                position_rad: position_rad * gear_ratio,
                max_velocity_rad_s: max_velocity_rad_s * gear_ratio,
                max_torque_nm: max_torque_nm / gear_ratio / n.max(1) as f64,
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
    /// The position reported with the other motor of its drive: both from the newest cycle in
    /// which both answered, so that a pair never reads as apart because one reply came a cycle
    /// later (at 3 rad/s a cycle is 3 mrad). A drive of one motor: its position.
    pub paired_position_rad: Option<f64>,
    /// The cycle of `paired_position_rad`.
    pub paired_cycle: Option<u64>,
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
    /// `clutch` was read from the clutch's sensor (not inferred from the last command).
    pub clutch_sensed: bool,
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
    pub(super) fn name(self) -> &'static str {
        match self {
            Phase::Inactive => "inactive",
            Phase::Active => "active",
            Phase::Fault => "in fault",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_setpoints_split_over_a_pair() {
        let t = Setpoint::Torque { torque_nm: 3.0 }.joint_to_motor(1.5, 2);
        assert_eq!(t, Setpoint::Torque { torque_nm: 1.0 });
        let p = Setpoint::Position {
            position_rad: 1.0,
            max_velocity_rad_s: 0.5,
            max_torque_nm: 8.0,
        }
        .joint_to_motor(2.0, 2);
        assert_eq!(
            p,
            Setpoint::Position {
                position_rad: 2.0,
                max_velocity_rad_s: 1.0,
                max_torque_nm: 2.0,
            }
        );
    }
}
