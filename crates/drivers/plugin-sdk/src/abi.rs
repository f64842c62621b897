//! The C ABI between the driver host and a plugin: plain `#[repr(C)]` data and one table of
//! `extern "C"` functions.
//!
//! Nothing here has a Rust-only layout: integers, floats, fixed arrays and raw pointers. Text
//! crosses as zero-padded UTF-8 in fixed arrays (metadata) or as pointer + length (config,
//! error messages). Every struct's size is part of [`AbiLayout`], which the host compares with
//! its own before it calls anything in the table.

use core::ffi::c_void;

/// Version of this ABI. Bump it on any change of a struct or of the table; the host refuses a
/// plugin whose [`pbt_driver_abi_version`](crate#exported-symbols) differs.
pub const ABI_VERSION: u32 = 1;

/// Most motors per module (a large unit has 5: base, two linear, two bending).
pub use pbt_model::MAX_MOTORS;

/// Name of the exported function returning the ABI version (`extern "C" fn() -> u32`).
pub const SYMBOL_ABI_VERSION: &str = "pbt_driver_abi_version";
/// Name of the exported function returning the table (`extern "C" fn() -> *const VTable`).
pub const SYMBOL_VTABLE: &str = "pbt_driver_vtable";

/// Result code of every call. A transparent `u32`, not an enum: a code from a newer plugin is
/// still a valid value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(transparent)]
pub struct Status(pub u32);

impl Status {
    /// Success.
    pub const OK: Status = Status(0);
    /// The driver returned an error (see the last-error text).
    pub const ERROR: Status = Status(1);
    /// The driver panicked; the panic was caught inside the plugin. The instance is in the
    /// error state.
    pub const PANIC: Status = Status(2);
    /// The call is not allowed in the instance's lifecycle state.
    pub const WRONG_STATE: Status = Status(3);
    /// A null pointer, text that is not UTF-8, or a count out of range.
    pub const INVALID_ARGUMENT: Status = Status(4);
    /// The configuration was refused.
    pub const CONFIG: Status = Status(5);
    /// The hardware (or the simulated hardware) reported a fault.
    pub const HARDWARE: Status = Status(6);
    /// The hardware did not answer in time.
    pub const TIMEOUT: Status = Status(7);

    /// True for [`Status::OK`].
    pub fn is_ok(self) -> bool {
        self == Status::OK
    }

    /// Lower-case name for messages.
    pub fn name(self) -> &'static str {
        match self {
            Status::OK => "ok",
            Status::ERROR => "error",
            Status::PANIC => "panic",
            Status::WRONG_STATE => "wrong state",
            Status::INVALID_ARGUMENT => "invalid argument",
            Status::CONFIG => "config refused",
            Status::HARDWARE => "hardware fault",
            Status::TIMEOUT => "timeout",
            _ => "unknown status",
        }
    }
}

/// Lifecycle states, as in ros2_control's hardware components (codes for
/// [`VTable::state`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum Lifecycle {
    /// Created, or after `cleanup`: no configuration.
    Unconfigured = 0,
    /// Configured, not driving (after `configure` or `deactivate`).
    Inactive = 1,
    /// Driving: `read`/`write` allowed.
    Active = 2,
    /// A call failed or panicked; `recover` (→ Inactive) or `cleanup` (→ Unconfigured).
    Error = 3,
}

impl Lifecycle {
    /// Decodes a code; unknown codes read as [`Lifecycle::Error`].
    pub fn from_code(code: u32) -> Self {
        match code {
            0 => Self::Unconfigured,
            1 => Self::Inactive,
            2 => Self::Active,
            _ => Self::Error,
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Unconfigured => "unconfigured",
            Self::Inactive => "inactive",
            Self::Active => "active",
            Self::Error => "error",
        }
    }
}

/// Clutch codes of [`Feedback::clutch`] (equal to `pbt_msgs::Clutch`).
pub mod clutch {
    /// Released: prismatic mode.
    pub const RELEASED: u32 = 0;
    /// Engaged: bending mode.
    pub const ENGAGED: u32 = 1;
    /// Switching.
    pub const MOVING: u32 = 2;
    /// Not known (no clutch, no reading yet, fault).
    pub const UNKNOWN: u32 = 3;
    /// Or-ed into a state: it was measured by a sensor, not inferred from the last command.
    /// A host reads the state from the low byte (`code & 0xFF`).
    pub const SENSED: u32 = 1 << 8;
}

/// Clutch requests of [`Commands::clutch`].
pub mod clutch_request {
    /// Leave the clutch as it is.
    pub const KEEP: u32 = 0;
    /// Release (go to prismatic).
    pub const RELEASE: u32 = 1;
    /// Engage (go to bending).
    pub const ENGAGE: u32 = 2;
}

/// Fault bits of [`Feedback::fault_flags`] and [`MotorFeedback::fault_flags`].
pub use pbt_model::fault;

/// Motor control modes of [`MotorCommand::mode`].
pub mod motor_mode {
    /// Power off, free running (brake as the hardware does it when unpowered).
    pub const OFF: u32 = 0;
    /// Track `position_rad`, with `velocity_rad_s` and `torque_nm` as feed-forward.
    pub const POSITION: u32 = 1;
    /// Track `velocity_rad_s`, with `torque_nm` as feed-forward.
    pub const VELOCITY: u32 = 2;
    /// Apply `torque_nm`.
    pub const TORQUE: u32 = 3;
}

/// Time of one cycle, given to `read` and `write`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(C)]
pub struct CycleTime {
    /// `CLOCK_MONOTONIC` at the start of the cycle `[ns]`.
    pub now_ns: u64,
    /// Time this cycle stands for `[ns]`: the nominal period times the slots since the last
    /// cycle (so missed slots count, and a simulation is deterministic).
    pub period_ns: u64,
    /// Cycle index of the host loop.
    pub cycle: u64,
}

/// One motor as measured. Angles and torques at the motor's output shaft (after its internal
/// gearbox), so `α = r_lin θ/2` on a linear drive.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct MotorFeedback {
    /// Output-shaft angle `[rad]`.
    pub position_rad: f64,
    /// Output-shaft velocity `[rad/s]`.
    pub velocity_rad_s: f64,
    /// Output torque `[N·m]`.
    pub torque_nm: f64,
    /// Phase current `[A]`.
    pub current_a: f32,
    /// Temperature `[°C]`.
    pub temperature_c: f32,
    /// [`fault`] bits.
    pub fault_flags: u32,
    /// 1 when the motor is powered and following commands.
    pub enabled: u32,
}

/// What `read` fills in.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct Feedback {
    /// Measurement time, `CLOCK_MONOTONIC` `[ns]`.
    pub stamp_ns: u64,
    /// Motors in the order base, linear…, bending…; the first `n_motors` are valid.
    pub motors: [MotorFeedback; MAX_MOTORS],
    /// Motors in use.
    pub n_motors: u32,
    /// [`clutch`] code.
    pub clutch: u32,
    /// [`fault`] bits of the module as the driver sees it (non-fatal conditions; a fatal one is
    /// an error status).
    pub fault_flags: u32,
    /// Always zero.
    pub pad0: u32,
    /// Short text for the fault bits, zero-padded UTF-8.
    pub fault_text: [u8; 64],
}

impl Default for Feedback {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            motors: [MotorFeedback::default(); MAX_MOTORS],
            n_motors: 0,
            clutch: clutch::UNKNOWN,
            fault_flags: 0,
            pad0: 0,
            fault_text: [0; 64],
        }
    }
}

impl Feedback {
    /// The motors in use.
    pub fn motors(&self) -> &[MotorFeedback] {
        &self.motors[..(self.n_motors as usize).min(MAX_MOTORS)]
    }

    /// Sets the fault text (cut to 64 bytes at a character boundary).
    pub fn set_fault_text(&mut self, text: &str) {
        self.fault_text = fixed_text(text);
    }

    /// The fault text.
    pub fn fault_text(&self) -> &str {
        text_of(&self.fault_text)
    }
}

/// One motor's setpoint. Angles and torques at the output shaft.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct MotorCommand {
    /// [`motor_mode`] code.
    pub mode: u32,
    /// Always zero.
    pub pad0: u32,
    /// Position setpoint `[rad]`.
    pub position_rad: f64,
    /// Velocity setpoint or feed-forward `[rad/s]`.
    pub velocity_rad_s: f64,
    /// Torque setpoint or feed-forward `[N·m]`.
    pub torque_nm: f64,
    /// Speed limit while moving to a position `[rad/s]`; 0 = the motor's own.
    pub max_velocity_rad_s: f64,
    /// Torque limit `[N·m]` the motor must not exceed; 0 = the motor's own.
    pub max_torque_nm: f64,
}

/// What `write` sends.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct Commands {
    /// Sequence number of the module command it came from (0 = host-generated, e.g. a hold).
    pub sequence: u64,
    /// Motors in the order base, linear…, bending…; the first `n_motors` are valid.
    pub motors: [MotorCommand; MAX_MOTORS],
    /// Motors in use.
    pub n_motors: u32,
    /// [`clutch_request`] code.
    pub clutch: u32,
}

impl Default for Commands {
    fn default() -> Self {
        Self {
            sequence: 0,
            motors: [MotorCommand::default(); MAX_MOTORS],
            n_motors: 0,
            clutch: clutch_request::KEEP,
        }
    }
}

impl Commands {
    /// The motors in use.
    pub fn motors(&self) -> &[MotorCommand] {
        &self.motors[..(self.n_motors as usize).min(MAX_MOTORS)]
    }
}

/// What a new instance is told when it takes over a running module (hot swap): the last
/// feedback the host read, the last commands it wrote, the module's mode and clutch.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct HandOver {
    /// Last feedback of the previous driver.
    pub feedback: Feedback,
    /// Last commands written to the previous driver.
    pub commands: Commands,
    /// Mode: 0 prismatic, 1 bending.
    pub mode: u32,
    /// [`clutch`] code.
    pub clutch: u32,
    /// Host cycle at the switch.
    pub cycle: u64,
    /// `CLOCK_MONOTONIC` at the switch `[ns]`.
    pub now_ns: u64,
}

/// Why an instance is deactivated ([`VTable::deactivate`]).
pub mod deactivation {
    /// An ordinary stop: make the hardware safe (hold, brakes on) and stop driving it.
    pub const STOP: u32 = 0;
    /// Hot swap: another instance takes the running hardware over in this very cycle; stop
    /// talking to it and leave it as it is (no brake, no power-off).
    pub const SWAP_OUT: u32 = 1;
}

/// Plugin metadata: zero-padded UTF-8.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C)]
pub struct PluginInfo {
    /// Short name, e.g. `sim`.
    pub name: [u8; 32],
    /// The plugin's version (its crate version).
    pub version: [u8; 32],
    /// What it drives, one line.
    pub drives: [u8; 128],
    /// Version of the SDK it was built with.
    pub sdk_version: [u8; 32],
}

impl PluginInfo {
    /// Builds the metadata (texts cut to their arrays).
    pub const fn new(name: &str, version: &str, drives: &str) -> Self {
        Self {
            name: const_text(name),
            version: const_text(version),
            drives: const_text(drives),
            sdk_version: const_text(env!("CARGO_PKG_VERSION")),
        }
    }

    /// The name.
    pub fn name(&self) -> &str {
        text_of(&self.name)
    }

    /// The version.
    pub fn version(&self) -> &str {
        text_of(&self.version)
    }

    /// What it drives.
    pub fn drives(&self) -> &str {
        text_of(&self.drives)
    }

    /// The SDK version it was built with.
    pub fn sdk_version(&self) -> &str {
        text_of(&self.sdk_version)
    }
}

/// Sizes of everything that crosses the boundary; the first field of the [`VTable`]. The host
/// compares it with [`AbiLayout::current`] of its own build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C)]
pub struct AbiLayout {
    /// [`ABI_VERSION`].
    pub abi_version: u32,
    /// `size_of::<VTable>()`.
    pub vtable_size: u32,
    /// `size_of::<PluginInfo>()`.
    pub info_size: u32,
    /// `size_of::<CycleTime>()`.
    pub cycle_time_size: u32,
    /// `size_of::<Feedback>()`.
    pub feedback_size: u32,
    /// `size_of::<Commands>()`.
    pub commands_size: u32,
    /// `size_of::<HandOver>()`.
    pub handover_size: u32,
    /// [`MAX_MOTORS`].
    pub max_motors: u32,
}

impl AbiLayout {
    /// The layout of this build.
    pub const fn current() -> Self {
        Self {
            abi_version: ABI_VERSION,
            vtable_size: core::mem::size_of::<VTable>() as u32,
            info_size: core::mem::size_of::<PluginInfo>() as u32,
            cycle_time_size: core::mem::size_of::<CycleTime>() as u32,
            feedback_size: core::mem::size_of::<Feedback>() as u32,
            commands_size: core::mem::size_of::<Commands>() as u32,
            handover_size: core::mem::size_of::<HandOver>() as u32,
            max_motors: MAX_MOTORS as u32,
        }
    }
}

/// Opaque instance handle.
pub type Instance = *mut c_void;

/// The function table a plugin exports through `pbt_driver_vtable`.
///
/// Every function takes the instance from `create`, catches panics, and returns a [`Status`];
/// after a non-OK status, `last_error` gives the message. Calls on one instance must not
/// overlap (the host serializes them); different instances are independent.
#[derive(Clone, Copy)]
#[repr(C)]
pub struct VTable {
    /// Layout check, read by the host before anything else.
    pub layout: AbiLayout,
    /// Metadata.
    pub info: PluginInfo,
    /// A new instance in [`Lifecycle::Unconfigured`]; null only when allocation panicked.
    pub create: extern "C" fn() -> Instance,
    /// Drops an instance in any state (its driver is dropped, panics caught).
    pub destroy: extern "C" fn(Instance),
    /// Unconfigured → Inactive, given the module's config table as TOML text (UTF-8, not
    /// zero-terminated).
    pub configure: extern "C" fn(Instance, *const u8, usize) -> Status,
    /// Inactive only: the state of a running module this instance is about to take over.
    pub takeover: extern "C" fn(Instance, *const HandOver) -> Status,
    /// Inactive → Active (power on, brakes off).
    pub activate: extern "C" fn(Instance) -> Status,
    /// Active only: reads the motors. Never blocks.
    pub read: extern "C" fn(Instance, *const CycleTime, *mut Feedback) -> Status,
    /// Active only: sends the commands. Never blocks.
    pub write: extern "C" fn(Instance, *const CycleTime, *const Commands) -> Status,
    /// Active → Inactive; the second argument is a [`deactivation`] code.
    pub deactivate: extern "C" fn(Instance, u32) -> Status,
    /// Inactive or Error → Unconfigured (drops the configured driver).
    pub cleanup: extern "C" fn(Instance) -> Status,
    /// Error → Inactive.
    pub recover: extern "C" fn(Instance) -> Status,
    /// The [`Lifecycle`] code.
    pub state: extern "C" fn(Instance) -> u32,
    /// Copies the last error text (UTF-8, cut at `cap`) into `buf`; returns its full length.
    pub last_error: extern "C" fn(Instance, *mut u8, usize) -> usize,
}

/// Zero-padded UTF-8 in an array, cut at a character boundary.
pub fn fixed_text<const N: usize>(text: &str) -> [u8; N] {
    let mut end = text.len().min(N);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let mut out = [0; N];
    out[..end].copy_from_slice(&text.as_bytes()[..end]);
    out
}

/// [`fixed_text`] in a const context (cuts bytes; use ASCII for metadata).
pub const fn const_text<const N: usize>(text: &str) -> [u8; N] {
    let bytes = text.as_bytes();
    let mut out = [0; N];
    let mut i = 0;
    while i < bytes.len() && i < N {
        out[i] = bytes[i];
        i += 1;
    }
    out
}

/// The text in a zero-padded array, up to the first zero or invalid byte.
pub fn text_of(bytes: &[u8]) -> &str {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    match core::str::from_utf8(&bytes[..end]) {
        Ok(s) => s,
        Err(e) => core::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or_default(),
    }
}

// The layout is the ABI: a change here must bump ABI_VERSION.
const _: () = assert!(core::mem::size_of::<MotorFeedback>() == 40);
const _: () = assert!(core::mem::size_of::<Feedback>() == 8 + 40 * MAX_MOTORS + 16 + 64);
const _: () = assert!(core::mem::size_of::<MotorCommand>() == 48);
const _: () = assert!(core::mem::size_of::<Commands>() == 8 + 48 * MAX_MOTORS + 8);
const _: () = assert!(core::mem::size_of::<CycleTime>() == 24);
