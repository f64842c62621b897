//! Per-module messages: what a driver measures ([`ModuleState`]) and what it is told
//! ([`ModuleCommand`]).

use iceoryx2::prelude::ZeroCopySend;
use pbt_model::Mode;
use serde_json::{json, Value};

use crate::message::{json, message};
use crate::{qos, FixedStr, Header, MAX_MOTORS};

/// Wire code of [`Mode::Prismatic`] (clutch released).
pub const MODE_PRISMATIC: u8 = 0;
/// Wire code of [`Mode::Bending`] (clutch engaged).
pub const MODE_BENDING: u8 = 1;

/// The wire code of a mode (bit semantics of `ModeString::to_bits`: 1 = bending).
pub fn mode_code(mode: Mode) -> u8 {
    match mode {
        Mode::Prismatic => MODE_PRISMATIC,
        Mode::Bending => MODE_BENDING,
    }
}

/// The mode of a wire code; `None` for a code no version of pbt writes.
pub fn mode_from_code(code: u8) -> Option<Mode> {
    match code {
        MODE_PRISMATIC => Some(Mode::Prismatic),
        MODE_BENDING => Some(Mode::Bending),
        _ => None,
    }
}

/// State of the PBT clutch that switches a unit between prismatic and bending.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Clutch {
    /// Released: prismatic mode.
    Released = 0,
    /// Engaged: bending mode.
    Engaged = 1,
    /// Between the two (a switch is under way).
    Moving = 2,
    /// Not known (no sensor reading yet, or a fault).
    Unknown = 3,
}

impl Clutch {
    /// Decodes a wire code; unknown codes read as [`Clutch::Unknown`].
    pub fn from_code(code: u8) -> Self {
        match code {
            0 => Self::Released,
            1 => Self::Engaged,
            2 => Self::Moving,
            _ => Self::Unknown,
        }
    }

    /// Lower-case name for logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Released => "released",
            Self::Engaged => "engaged",
            Self::Moving => "moving",
            Self::Unknown => "unknown",
        }
    }
}

/// Fault bits of [`ModuleState::fault_flags`] and [`MotorState::fault_flags`].
pub use pbt_model::fault;

/// One motor of a module, as measured.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("pbt::MotorState.v1")]
#[repr(C)]
pub struct MotorState {
    /// Output-side position `[rad]`.
    pub position_rad: f64,
    /// Output-side velocity `[rad/s]`.
    pub velocity_rad_s: f64,
    /// Phase current `[A]`.
    pub current_a: f32,
    /// Winding or driver temperature `[°C]`.
    pub temperature_c: f32,
    /// [`fault`] bits of this motor.
    pub fault_flags: u32,
    /// Always zero.
    pub pad0: u32,
}

message! {
    /// What a module's driver measured, published at the control rate on
    /// `pbt/<arm>/module/<k>/state` (latest value).
    ///
    /// Motor order in a large unit: base, linear 1, linear 2, bending 1, bending 2 (5 motors);
    /// medium: base, linear, bending; the wrist: its Dynamixels. Capacity is [`MAX_MOTORS`].
    pub struct ModuleState = "pbt::ModuleState.v1", qos = qos::STATE_STREAM;
    {
        /// Sequence and measurement time.
        pub header: Header,
        /// Module number k, 1-based from the base.
        pub module: u16,
        /// Motors in use in [`ModuleState::motors`].
        pub n_motors: u8,
        /// Mode: [`MODE_PRISMATIC`] or [`MODE_BENDING`].
        pub mode: u8,
        /// [`Clutch`] code.
        pub clutch: u8,
        /// Always zero.
        pub pad0: [u8; 3],
        /// Base rotation φ `[rad]`, wrapped to [−π, π).
        pub phi_rad: f64,
        /// PBT joint variable θ `[rad]`.
        pub theta_rad: f64,
        /// dφ/dt `[rad/s]`.
        pub phi_rate_rad_s: f64,
        /// dθ/dt `[rad/s]`.
        pub theta_rate_rad_s: f64,
        /// Per-motor readings; the first `n_motors` are valid.
        pub motors: [MotorState; MAX_MOTORS],
        /// [`fault`] bits of the module (any motor's bits included).
        pub fault_flags: u32,
        /// Always zero.
        pub pad1: u32,
        /// Short human-readable fault description, empty when healthy.
        pub fault_text: FixedStr<48>,
    }
}

impl Default for ModuleState {
    fn default() -> Self {
        Self {
            header: Header::default(),
            module: 0,
            n_motors: 0,
            mode: MODE_PRISMATIC,
            clutch: Clutch::Unknown as u8,
            pad0: [0; 3],
            phi_rad: 0.0,
            theta_rad: 0.0,
            phi_rate_rad_s: 0.0,
            theta_rate_rad_s: 0.0,
            motors: [MotorState::default(); MAX_MOTORS],
            fault_flags: 0,
            pad1: 0,
            fault_text: FixedStr::EMPTY,
        }
    }
}

impl ModuleState {
    /// The mode, `None` for an unknown wire code.
    pub fn mode(&self) -> Option<Mode> {
        mode_from_code(self.mode)
    }

    /// The clutch state.
    pub fn clutch(&self) -> Clutch {
        Clutch::from_code(self.clutch)
    }

    /// The motors in use (at most [`MAX_MOTORS`]).
    pub fn motors(&self) -> &[MotorState] {
        &self.motors[..usize::from(self.n_motors).min(MAX_MOTORS)]
    }

    fn json_value(&self) -> Value {
        let motors: Vec<Value> = self
            .motors()
            .iter()
            .map(|m| {
                json!({
                    "position_rad": json::num(m.position_rad),
                    "velocity_rad_s": json::num(m.velocity_rad_s),
                    "current_a": json::num(f64::from(m.current_a)),
                    "temperature_c": json::num(f64::from(m.temperature_c)),
                    "fault_flags": m.fault_flags,
                })
            })
            .collect();
        json!({
            "header": json::header(&self.header),
            "module": self.module,
            "mode": self.mode().map_or("?".to_string(), |m| m.letter().to_string()),
            "clutch": self.clutch().name(),
            "phi_rad": json::num(self.phi_rad),
            "theta_rad": json::num(self.theta_rad),
            "phi_rate_rad_s": json::num(self.phi_rate_rad_s),
            "theta_rate_rad_s": json::num(self.theta_rate_rad_s),
            "motors": motors,
            "fault_flags": self.fault_flags,
            "fault_text": self.fault_text.as_str(),
        })
    }
}

/// What a module's driver should do: [`ModuleCommand::control`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Control {
    /// Hold the current position (also the answer to an unknown code).
    Hold = 0,
    /// Track the position setpoints (velocities and torques as feed-forward).
    Position = 1,
    /// Track the velocity setpoints.
    Velocity = 2,
    /// Apply the feed-forward torques only.
    Torque = 3,
    /// Motors off (free-running).
    Disable = 4,
}

impl Control {
    /// Decodes a wire code; unknown codes read as [`Control::Hold`], the safe choice.
    pub fn from_code(code: u8) -> Self {
        match code {
            1 => Self::Position,
            2 => Self::Velocity,
            3 => Self::Torque,
            4 => Self::Disable,
            _ => Self::Hold,
        }
    }

    /// Lower-case name for logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Hold => "hold",
            Self::Position => "position",
            Self::Velocity => "velocity",
            Self::Torque => "torque",
            Self::Disable => "disable",
        }
    }
}

/// [`ModuleCommand::mode_request`]: keep the current mode.
pub const MODE_REQUEST_KEEP: u8 = 0;
/// [`ModuleCommand::mode_request`]: switch to prismatic (only at θ = 0).
pub const MODE_REQUEST_PRISMATIC: u8 = 1;
/// [`ModuleCommand::mode_request`]: switch to bending (only at θ = 0).
pub const MODE_REQUEST_BENDING: u8 = 2;

message! {
    /// A setpoint for one module on `pbt/<arm>/module/<k>/command` (lossless: the driver sees
    /// every command or a visible gap in the sequence).
    pub struct ModuleCommand = "pbt::ModuleCommand.v1", qos = qos::LOSSLESS;
    {
        /// Sequence and send time.
        pub header: Header,
        /// Module number k, 1-based.
        pub module: u16,
        /// [`MODE_REQUEST_KEEP`], [`MODE_REQUEST_PRISMATIC`] or [`MODE_REQUEST_BENDING`].
        pub mode_request: u8,
        /// [`Control`] code.
        pub control: u8,
        /// Always zero.
        pub pad0: [u8; 4],
        /// Monotonic time `[ns]` after which the command must not be applied; 0 = none.
        pub deadline_ns: u64,
        /// φ setpoint `[rad]`.
        pub phi_rad: f64,
        /// θ setpoint `[rad]`.
        pub theta_rad: f64,
        /// dφ/dt setpoint or feed-forward `[rad/s]`.
        pub phi_rate_rad_s: f64,
        /// dθ/dt setpoint or feed-forward `[rad/s]`.
        pub theta_rate_rad_s: f64,
        /// Feed-forward torque on φ `[N·m]`.
        pub phi_torque_ff_nm: f64,
        /// Feed-forward torque on θ `[N·m]` (joint side; the driver maps it to motors).
        pub theta_torque_ff_nm: f64,
    }
}

impl Default for ModuleCommand {
    fn default() -> Self {
        Self {
            header: Header::default(),
            module: 0,
            mode_request: MODE_REQUEST_KEEP,
            control: Control::Hold as u8,
            pad0: [0; 4],
            deadline_ns: 0,
            phi_rad: 0.0,
            theta_rad: 0.0,
            phi_rate_rad_s: 0.0,
            theta_rate_rad_s: 0.0,
            phi_torque_ff_nm: 0.0,
            theta_torque_ff_nm: 0.0,
        }
    }
}

impl ModuleCommand {
    /// The requested control.
    pub fn control(&self) -> Control {
        Control::from_code(self.control)
    }

    /// The requested mode, `None` to keep the current one (or for an unknown code).
    pub fn mode_request(&self) -> Option<Mode> {
        match self.mode_request {
            MODE_REQUEST_PRISMATIC => Some(Mode::Prismatic),
            MODE_REQUEST_BENDING => Some(Mode::Bending),
            _ => None,
        }
    }

    /// True when a deadline is set and `now_ns` is past it.
    pub fn is_expired(&self, now_ns: u64) -> bool {
        self.deadline_ns != 0 && now_ns > self.deadline_ns
    }

    fn json_value(&self) -> Value {
        let mode_request = match self.mode_request() {
            None => "keep".to_string(),
            Some(m) => m.letter().to_string(),
        };
        json!({
            "header": json::header(&self.header),
            "module": self.module,
            "mode_request": mode_request,
            "control": self.control().name(),
            "deadline_ns": self.deadline_ns,
            "phi_rad": json::num(self.phi_rad),
            "theta_rad": json::num(self.theta_rad),
            "phi_rate_rad_s": json::num(self.phi_rate_rad_s),
            "theta_rate_rad_s": json::num(self.theta_rate_rad_s),
            "phi_torque_ff_nm": json::num(self.phi_torque_ff_nm),
            "theta_torque_ff_nm": json::num(self.theta_torque_ff_nm),
        })
    }
}
