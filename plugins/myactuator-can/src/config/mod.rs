//! The driver's configuration: the module's `driver.config` table of the arm config, optionally
//! completed by the `[pbt.module]` table the driver host adds (motor IDs, models, reductions).
//!
//! ```toml
//! interface = "can0"          # or "sim" (in-process simulated bus), "sim:/path/to/socket"
//! reply_timeout_ms = 10       # a motor that has not answered a request within this faults
//! comm_watchdog_ms = 100      # 0xB3, armed by activate: the motors stop when the PC goes quiet
//! pair_tolerance_deg = 1.15   # two motors of one drive may disagree this much (joint angle;
//!                             # default pbt_model::PAIR_TOLERANCE_RAD, 0.02 rad)
//! status_every = 10           # read status 1 (0x9A, error flags) of each motor every N cycles
//! multi_turn_feedback = true  # read 0x92 every cycle: 0.01° instead of the replies' 1°
//! max_temperature_c = 80      # fault above this, before the motor's own limit
//! speed_limit_dps = 360       # 0xA4 speed limit when a command gives none [°/s, output shaft]
//! pid_layout = "auto"         # "auto" (from the firmware date), "v3" or "v4"
//! fault_action = "hold"       # on a fault: "hold" position, or "brake" (stop + lock)
//!
//! [drives.base]
//! gear_ratio = 1.0            # motor output-shaft angle per joint angle
//! motors = [{ id = 1, model = "X6-40" }]
//! [drives.linear]
//! gear_ratio = 1.5            # r_lin / 2
//! motors = [{ id = 2, model = "X6-40" }, { id = 3, model = "X6-40", direction = -1 }]
//! [drives.bending]
//! gear_ratio = 2.0            # r_rev
//! motors = [{ id = 4, model = "X4-24" }, { id = 5, model = "X4-24", direction = -1, zero_offset_deg = 0.5 }]
//!
//! [clutch]                    # or kind = "gpio", value_path = "/sys/class/gpio/gpio17/value"
//! kind = "io-node"
//! request_id = 0x301
//! channel = 0
//! sense_channel = 1           # the clutch's sensor (gpio: sense_path = "…/value"); optional
//! ```
//!
//! Every field but `interface` and the drives has a default; a missing gear ratio, motor ID,
//! model or torque constant comes from `[pbt.module]` (the arm config's description of the
//! module, with ratings from pbt-model's motor catalogue) or, for ratings, from the catalogue
//! itself ([`pbt_model::MotorSpec::builtin`]). Errors name the field, e.g.
//! ``myactuator-can config: field `drives.linear.motors[1].direction`: must be 1 or -1, got 2``.

mod raw;

use crate::clutch::{ClutchOutput, ClutchSensor, IO_REPLY_OFFSET};
use pbt_model::{Mode, MotorSpec, Transmission, MAX_MOTORS};
use pbt_myactuator_protocol::{classify, MotorId, PidIndex, PidLayout};
use std::collections::BTreeSet;
use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

/// A refused configuration: the field (a dotted path) and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("myactuator-can config: field `{field}`: {reason}")]
pub struct ConfigError {
    /// The field, e.g. `drives.linear.motors[1].direction`.
    pub field: String,
    /// What is wrong.
    pub reason: String,
}

fn err(field: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError {
        field: field.into(),
        reason: reason.into(),
    }
}

/// Which bus the driver talks to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Interface {
    /// A SocketCAN interface such as `can0`.
    Can(String),
    /// A simulated bus in this process, with motors made from the config.
    Sim,
    /// A simulated bus served by another process on this Unix socket.
    SimRemote(PathBuf),
}

impl fmt::Display for Interface {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Interface::Can(s) => f.write_str(s),
            Interface::Sim => f.write_str("sim"),
            Interface::SimRemote(p) => write!(f, "sim:{}", p.display()),
        }
    }
}

/// The drives of a module, in the SDK's motor order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DriveKind {
    /// The base revolute motor (φ).
    Base,
    /// The linear (prismatic) drive (θ in P mode).
    Linear,
    /// The bending drive (θ in B mode).
    Bending,
}

impl DriveKind {
    /// All, in motor order.
    pub const ALL: [DriveKind; 3] = [DriveKind::Base, DriveKind::Linear, DriveKind::Bending];

    /// `base`, `linear` or `bending`.
    pub fn name(self) -> &'static str {
        match self {
            DriveKind::Base => "base",
            DriveKind::Linear => "linear",
            DriveKind::Bending => "bending",
        }
    }

    fn from_name(s: &str) -> Option<DriveKind> {
        DriveKind::ALL.into_iter().find(|k| k.name() == s)
    }

    /// The mode in which this drive moves θ; `None` for the base motor (it moves φ).
    pub fn theta_mode(self) -> Option<Mode> {
        match self {
            DriveKind::Base => None,
            DriveKind::Linear => Some(Mode::Prismatic),
            DriveKind::Bending => Some(Mode::Bending),
        }
    }
}

impl fmt::Display for DriveKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One motor of a drive.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorConfig {
    /// Bus ID.
    pub id: MotorId,
    /// Model, e.g. `X6-40` (sets the defaults below and the simulated motor).
    pub model: String,
    /// +1, or -1 for a motor mounted mirrored: output angle = direction · (wire angle − zero).
    pub direction: f64,
    /// Wire angle at the drive's zero `[°]`. By default, 0.
    pub zero_offset_deg: f64,
    /// Output torque per phase current `[N·m/A]`. By default, `[pbt.module]`'s, else the model's
    /// in pbt-model's catalogue.
    pub torque_constant_nm_per_a: f64,
    /// Current limit for torque commands `[A]`. By default, the model's peak torque / kt
    /// (20 A when the peak torque is not known).
    pub max_current_a: f64,
    /// Whether it has a holding brake. By default, true.
    pub has_brake: bool,
}

/// One drive: 1 or 2 motors commanded together.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveConfig {
    /// Which drive.
    pub kind: DriveKind,
    /// Motor output-shaft angle per joint angle (linear: r_lin / 2, bending: r_rev, base: 1).
    pub gear_ratio: f64,
    /// Its motors.
    pub motors: Vec<MotorConfig>,
}

/// How the PID layout is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PidLayoutChoice {
    /// From each motor's firmware date (see [`crate::driver::pid_layout_for_firmware`]).
    Auto,
    /// Given.
    Fixed(PidLayout),
}

/// What the driver does when it raises a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FaultAction {
    /// Command every motor to hold its last measured position.
    #[default]
    Hold,
    /// Stop every motor (0x81) and lock its brake (0x78).
    Brake,
}

/// Settings of the in-process simulated bus (`interface = "sim"`).
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    /// Reply latency `[ms]`. By default, 2.
    pub latency_ms: f64,
    /// Time the simulated clutch takes to switch after its output did `[ms]` (what its sensor
    /// shows). By default, 30.
    pub clutch_switch_ms: f64,
    /// Where the simulated motors' physics runs. By default, in the arm's world process when
    /// one runs.
    pub world: SimWorld,
}

/// Where the motors of `interface = "sim"` move (`[sim] world = …`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SimWorld {
    /// In the arm's world process (`pbt-sim-world`) when one answers, else alone.
    #[default]
    Auto,
    /// Alone: each motor its own first-order model on the bus.
    Off,
    /// In the world process; configure fails without one.
    Required,
}

/// The whole driver configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverConfig {
    /// The bus.
    pub interface: Interface,
    /// The drives present, in motor order (base, linear, bending).
    pub drives: Vec<DriveConfig>,
    /// Per-request reply timeout. By default, 10 ms.
    pub reply_timeout: Duration,
    /// Comm-loss watchdog armed at activate `[ms]`. By default, 100.
    pub comm_watchdog_ms: u32,
    /// Largest joint-angle disagreement of a drive's two motors `[rad]`. By default,
    /// [`pbt_model::PAIR_TOLERANCE_RAD`].
    pub pair_tolerance_rad: f64,
    /// Status 1 of each motor every this many cycles. By default, 10.
    pub status_every: u32,
    /// Read the multi-turn angle every cycle. By default, true.
    pub multi_turn_feedback: bool,
    /// Fault above this temperature `[°C]`. By default, 80.
    pub max_temperature_c: f64,
    /// 0xA4 speed limit when a command gives none `[°/s]`. By default, 360.
    pub speed_limit_dps: f64,
    /// PID layout choice. By default, auto.
    pub pid_layout: PidLayoutChoice,
    /// PID gains to write to RAM at configure, by [`PidIndex`] name. By default, none.
    pub pid: Vec<(PidIndex, f64)>,
    /// The clutch. By default, none.
    pub clutch: ClutchOutput,
    /// The clutch's sensor (`sense_channel` / `sense_path`). By default, none: the clutch
    /// state is the one last commanded.
    pub clutch_sensor: Option<ClutchSensor>,
    /// Reaction to a fault. By default, hold.
    pub fault_action: FaultAction,
    /// Most cycles with requests in flight before the driver skips a cycle (a loop faster than the
    /// bus). By default, 2.
    pub max_in_flight: u32,
    /// Simulated-bus settings.
    pub sim: SimSettings,
}

impl DriverConfig {
    /// Every motor, in motor order, with its drive.
    pub fn motors(&self) -> impl Iterator<Item = (&DriveConfig, &MotorConfig)> {
        self.drives
            .iter()
            .flat_map(|d| d.motors.iter().map(move |m| (d, m)))
    }

    /// Number of motors.
    pub fn n_motors(&self) -> usize {
        self.drives.iter().map(|d| d.motors.len()).sum()
    }

    /// Parses config text (the plugin's table, possibly with `[pbt.module]`).
    pub fn parse(text: &str) -> Result<DriverConfig, ConfigError> {
        build(raw::from_str(text)?)
    }

    /// Reads a config table (the plugin's keys, possibly with `[pbt.module]`).
    pub fn from_table(table: &toml::Table) -> Result<DriverConfig, ConfigError> {
        // Through text, so that errors are located the same way as `parse`'s.
        let text =
            toml::to_string(table).map_err(|e| err("(toml)", e.to_string().trim().to_string()))?;
        DriverConfig::parse(&text)
    }
}

/// `v` when it is finite and in `[min, max]`.
fn in_range(field: &str, v: f64, min: f64, max: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v >= min && v <= max {
        Ok(v)
    } else {
        Err(err(field, format!("must be in [{min}, {max}], got {v}")))
    }
}

/// Checks the values serde read and fills in what `[pbt.module]` and the motor catalogue give.
fn build(raw: raw::Config) -> Result<DriverConfig, ConfigError> {
    let module = raw.pbt.and_then(|p| p.module);
    let drives = build_drives(raw.drives, module.as_ref())?;
    let interface = match &raw.interface {
        Some(s) => parse_interface(s)?,
        None => match module.as_ref().and_then(module_bus) {
            Some(b) => parse_interface(&b)?,
            None => {
                return Err(err(
                    "interface",
                    "missing: give a CAN interface (\"can0\") or \"sim\"",
                ))
            }
        },
    };
    let reply_timeout_ms = in_range("reply_timeout_ms", raw.reply_timeout_ms, 0.1, 1000.0)?;
    let comm_watchdog_ms = in_range("comm_watchdog_ms", raw.comm_watchdog_ms, 1.0, 60_000.0)?;
    if comm_watchdog_ms < reply_timeout_ms {
        return Err(err(
            "comm_watchdog_ms",
            format!("{comm_watchdog_ms} ms is shorter than reply_timeout_ms ({reply_timeout_ms} ms): the motors would stop between two cycles"),
        ));
    }
    let pair_tolerance_deg = in_range("pair_tolerance_deg", raw.pair_tolerance_deg, 0.0, 90.0)?;
    let status_every = in_range("status_every", raw.status_every, 1.0, 1000.0)?;
    if status_every.fract() != 0.0 {
        return Err(err(
            "status_every",
            format!("must be a whole number of cycles, got {status_every}"),
        ));
    }
    let max_in_flight = in_range("max_in_flight", raw.max_in_flight, 1.0, 16.0)?;
    let pid_layout = match raw.pid_layout {
        raw::PidLayoutName::Auto => PidLayoutChoice::Auto,
        raw::PidLayoutName::V3 => PidLayoutChoice::Fixed(PidLayout::V3),
        raw::PidLayoutName::V4 => PidLayoutChoice::Fixed(PidLayout::V4),
    };
    let (clutch, clutch_sensor) = match raw.clutch {
        None => (ClutchOutput::None, None),
        Some(c) => build_clutch(c)?,
    };
    Ok(DriverConfig {
        interface,
        drives,
        reply_timeout: Duration::from_secs_f64(reply_timeout_ms / 1000.0),
        comm_watchdog_ms: comm_watchdog_ms.round() as u32,
        pair_tolerance_rad: pair_tolerance_deg.to_radians(),
        status_every: status_every as u32,
        multi_turn_feedback: raw.multi_turn_feedback,
        max_temperature_c: in_range("max_temperature_c", raw.max_temperature_c, 0.0, 127.0)?,
        speed_limit_dps: in_range("speed_limit_dps", raw.speed_limit_dps, 1.0, 65535.0)?,
        pid_layout,
        pid: build_pid(raw.pid)?,
        clutch,
        clutch_sensor,
        fault_action: raw.fault_action,
        max_in_flight: max_in_flight as u32,
        sim: SimSettings {
            latency_ms: in_range("sim.latency_ms", raw.sim.latency_ms, 0.0, 100.0)?,
            clutch_switch_ms: in_range(
                "sim.clutch_switch_ms",
                raw.sim.clutch_switch_ms,
                0.0,
                10_000.0,
            )?,
            world: raw.sim.world,
        },
    })
}

fn parse_interface(s: &str) -> Result<Interface, ConfigError> {
    if s == "sim" {
        Ok(Interface::Sim)
    } else if let Some(p) = s.strip_prefix("sim:") {
        if p.is_empty() {
            Err(err(
                "interface",
                "\"sim:\" needs a socket path, e.g. \"sim:/tmp/pbt-can.sock\"",
            ))
        } else {
            Ok(Interface::SimRemote(PathBuf::from(p)))
        }
    } else if s.is_empty() || s.len() > 15 || s.contains(['/', ' ', ':']) {
        Err(err(
            "interface",
            format!("{s:?} is not a network interface name (e.g. \"can0\") or \"sim\""),
        ))
    } else {
        Ok(Interface::Can(s.to_string()))
    }
}

/// The bus of `[pbt.module]`'s motors, when they name exactly one.
fn module_bus(m: &raw::Module) -> Option<String> {
    let buses: BTreeSet<&str> = m.motors.iter().filter_map(|m| m.bus.as_deref()).collect();
    match buses.into_iter().collect::<Vec<_>>()[..] {
        [one] => Some(one.to_string()),
        _ => None,
    }
}

/// Motor angle per joint angle of a drive, from `[pbt.module]`'s reductions: 1 for the base
/// motor, [`Transmission::theta_ratio`] of the drive's mode (r_lin/2 in P, r_rev in B) for the
/// others, when the module gives both r_lin and r_rev.
fn module_gear_ratio(m: &raw::Module, kind: DriveKind) -> Option<f64> {
    match kind.theta_mode() {
        None => Some(Transmission::PHI_RATIO),
        Some(mode) => {
            let t = Transmission {
                r_lin: m.r_lin?,
                r_rev: m.r_rev?,
            };
            Some(t.theta_ratio(mode))
        }
    }
}

fn build_drives(
    mut own: std::collections::BTreeMap<String, raw::Drive>,
    module: Option<&raw::Module>,
) -> Result<Vec<DriveConfig>, ConfigError> {
    if let Some(key) = own.keys().find(|k| DriveKind::from_name(k).is_none()) {
        return Err(err(
            format!("drives.{key}"),
            "unknown drive; known: base, linear, bending",
        ));
    }
    let mut drives = Vec::new();
    let mut seen: BTreeSet<u8> = BTreeSet::new();
    for kind in DriveKind::ALL {
        let own = own.remove(kind.name());
        let from_module: Vec<&raw::ModuleMotor> = module
            .map(|m| m.motors.iter().filter(|mm| mm.role == kind).collect())
            .unwrap_or_default();
        if own.is_none() && from_module.is_empty() {
            continue;
        }
        let path = format!("drives.{}", kind.name());
        let gear_default = module.and_then(|m| module_gear_ratio(m, kind));
        let (gear_ratio, own_motors) = match own {
            Some(o) => {
                let g = match o.gear_ratio {
                    Some(g) => g,
                    None => gear_default.ok_or_else(|| err(format!("{path}.gear_ratio"), "missing (motor output-shaft angle per joint angle: base 1, linear r_lin/2, bending r_rev)"))?,
                };
                (g, o.motors)
            }
            None => (gear_default.unwrap_or(1.0), None),
        };
        if !(gear_ratio.is_finite() && gear_ratio > 0.0) {
            return Err(err(
                format!("{path}.gear_ratio"),
                format!("must be a positive number, got {gear_ratio}"),
            ));
        }
        let n = own_motors.as_ref().map_or(from_module.len(), Vec::len);
        let max = if kind == DriveKind::Base { 1 } else { 2 };
        if n == 0 || n > max {
            return Err(err(
                format!("{path}.motors"),
                format!(
                    "the {kind} drive has 1{} motor(s), got {n}",
                    if max == 2 { " or 2" } else { "" }
                ),
            ));
        }
        if !from_module.is_empty() && from_module.len() != n {
            return Err(err(
                format!("{path}.motors"),
                format!(
                    "{n} motor(s) here but [pbt.module] has {} {kind} motor(s)",
                    from_module.len()
                ),
            ));
        }
        let mut own_motors = own_motors.unwrap_or_default().into_iter();
        let mut motors = Vec::new();
        for i in 0..n {
            let m = own_motors.next().unwrap_or_default();
            let mpath = format!("{path}.motors[{i}]");
            motors.push(build_motor(&mpath, kind, m, from_module.get(i), &mut seen)?);
        }
        drives.push(DriveConfig {
            kind,
            gear_ratio,
            motors,
        });
    }
    if drives.is_empty() {
        return Err(err("drives", "missing: give [drives.base], [drives.linear] and/or [drives.bending] with their motors"));
    }
    let n: usize = drives.iter().map(|d| d.motors.len()).sum();
    if n > MAX_MOTORS {
        return Err(err(
            "drives",
            format!("{n} motors: a module has at most {MAX_MOTORS}"),
        ));
    }
    Ok(drives)
}

/// One motor at `path` from its own entry and `[pbt.module]`'s description of it; `seen` holds
/// the IDs of the module's motors so far.
fn build_motor(
    path: &str,
    kind: DriveKind,
    m: raw::Motor,
    described: Option<&&raw::ModuleMotor>,
    seen: &mut BTreeSet<u8>,
) -> Result<MotorConfig, ConfigError> {
    let field = |name: &str| format!("{path}.{name}");
    let id = match (m.id, described.and_then(|d| d.id)) {
        (Some(a), Some(b)) if a != b => {
            return Err(err(
                field("id"),
                format!("{a} here but the arm config gives this {kind} motor ID {b}"),
            ))
        }
        (Some(a), _) | (None, Some(a)) => a,
        (None, None) => return Err(err(field("id"), "missing: the motor's CAN ID (1–32)")),
    };
    let id = u32::try_from(id)
        .ok()
        .and_then(|i| MotorId::new(i).ok())
        .ok_or_else(|| err(field("id"), format!("{id} is outside 1–32")))?;
    if !seen.insert(id.get()) {
        return Err(err(
            field("id"),
            format!("ID {id} is used by another motor of this module"),
        ));
    }
    let model = m
        .model
        .or_else(|| described.and_then(|d| d.model.clone()))
        .unwrap_or_default();
    let catalogue = MotorSpec::builtin(&model);
    if m.direction != 1.0 && m.direction != -1.0 {
        return Err(err(
            field("direction"),
            format!("must be 1 or -1, got {}", m.direction),
        ));
    }
    if !m.zero_offset_deg.is_finite() || m.zero_offset_deg.abs() > 20_000_000.0 {
        return Err(err(
            field("zero_offset_deg"),
            format!(
                "must be a finite angle in degrees, got {}",
                m.zero_offset_deg
            ),
        ));
    }
    let kt = m
        .torque_constant_nm_per_a
        .or_else(|| described.and_then(|d| d.torque_constant_nm_per_a))
        .or_else(|| catalogue.as_ref().map(|s| s.torque_constant_nm_per_a))
        .ok_or_else(|| {
            err(
                field("torque_constant_nm_per_a"),
                format!("missing for model {model:?}, which pbt-model's motor catalogue does not know: give it here, or describe the model under [motor_specs] in the arm config"),
            )
        })?;
    if !(kt.is_finite() && kt > 0.0) {
        return Err(err(
            field("torque_constant_nm_per_a"),
            format!("must be positive, got {kt}"),
        ));
    }
    let peak = described
        .and_then(|d| d.peak_torque_nm)
        .or_else(|| catalogue.as_ref().map(|s| s.peak_torque_nm));
    let max_current_a = m
        .max_current_a
        .unwrap_or_else(|| peak.map_or(20.0, |p| p / kt));
    if !(max_current_a.is_finite() && max_current_a > 0.0 && max_current_a <= 327.0) {
        return Err(err(
            field("max_current_a"),
            format!("must be in (0, 327] A, got {max_current_a}"),
        ));
    }
    Ok(MotorConfig {
        id,
        model,
        direction: m.direction,
        zero_offset_deg: m.zero_offset_deg,
        torque_constant_nm_per_a: kt,
        max_current_a,
        has_brake: m.has_brake,
    })
}

fn build_pid(
    gains: std::collections::BTreeMap<String, f64>,
) -> Result<Vec<(PidIndex, f64)>, ConfigError> {
    let mut out = Vec::new();
    for (k, v) in gains {
        let index = PidIndex::from_name(&k).ok_or_else(|| {
            err(
                format!("pid.{k}"),
                format!(
                    "unknown gain; known: {}",
                    PidIndex::ALL
                        .iter()
                        .map(|i| i.name())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        })?;
        if !(v.is_finite() && v >= 0.0) {
            return Err(err(
                format!("pid.{k}"),
                format!("must be a finite number ≥ 0, got {v}"),
            ));
        }
        out.push((index, v));
    }
    out.sort_by_key(|(i, _)| *i);
    Ok(out)
}

fn build_clutch(c: raw::Clutch) -> Result<(ClutchOutput, Option<ClutchSensor>), ConfigError> {
    let kind = c
        .kind
        .ok_or_else(|| err("clutch.kind", "missing: \"io-node\", \"gpio\" or \"none\""))?;
    // One table holds every kind's fields: refuse those of another kind.
    let given = [
        (
            "request_id",
            c.request_id.is_some(),
            raw::ClutchKind::IoNode,
        ),
        ("channel", c.channel.is_some(), raw::ClutchKind::IoNode),
        (
            "on_releases",
            c.on_releases.is_some(),
            raw::ClutchKind::IoNode,
        ),
        ("value_path", c.value_path.is_some(), raw::ClutchKind::Gpio),
        ("active_low", c.active_low.is_some(), raw::ClutchKind::Gpio),
        (
            "sense_channel",
            c.sense_channel.is_some(),
            raw::ClutchKind::IoNode,
        ),
        ("sense_path", c.sense_path.is_some(), raw::ClutchKind::Gpio),
    ];
    let sense_active_low = c.sense_active_low.unwrap_or(false);
    if c.sense_active_low.is_some() && c.sense_channel.is_none() && c.sense_path.is_none() {
        return Err(err(
            "clutch.sense_active_low",
            "there is no sensor: give sense_channel (io-node) or sense_path (gpio)",
        ));
    }
    if let Some((name, ..)) = given.iter().find(|(_, set, of)| *set && *of != kind) {
        let own: Vec<&str> = given
            .iter()
            .filter(|(.., of)| *of == kind)
            .map(|(n, ..)| *n)
            .collect();
        return Err(err(
            format!("clutch.{name}"),
            format!(
                "not a field of a clutch of this kind; its fields: kind{}",
                own.iter().map(|n| format!(", {n}")).collect::<String>()
            ),
        ));
    }
    let sensor = match (c.sense_channel, &c.sense_path) {
        (Some(ch), _) => Some(ClutchSensor::IoInput {
            channel: u8::try_from(ch)
                .ok()
                .filter(|c| *c < 8)
                .ok_or_else(|| err("clutch.sense_channel", format!("must be 0–7, got {ch}")))?,
            active_low: sense_active_low,
        }),
        (None, Some(p)) => Some(ClutchSensor::Gpio {
            value_path: PathBuf::from(p),
            active_low: sense_active_low,
        }),
        (None, None) => None,
    };
    let output = match kind {
        raw::ClutchKind::None => ClutchOutput::None,
        raw::ClutchKind::IoNode => {
            let id = c.request_id.unwrap_or(0x301);
            let request_id = u16::try_from(id)
                .ok()
                .filter(|i| *i <= 0x7FF - IO_REPLY_OFFSET)
                .filter(|i| classify(u32::from(*i)).is_err())
                .filter(|i| classify(u32::from(*i + IO_REPLY_OFFSET)).is_err())
                .ok_or_else(|| {
                    err(
                        "clutch.request_id",
                        format!("{id:#x}: must be a standard ID whose reply ID (+0x80) stays clear of the motors' 0x141–0x160, 0x241–0x260 and 0x280"),
                    )
                })?;
            let ch = c.channel.unwrap_or(0);
            let channel = u8::try_from(ch)
                .ok()
                .filter(|c| *c < 8)
                .ok_or_else(|| err("clutch.channel", format!("must be 0–7, got {ch}")))?;
            ClutchOutput::IoNode {
                request_id,
                channel,
                on_releases: c.on_releases.unwrap_or(false),
            }
        }
        raw::ClutchKind::Gpio => {
            let value_path = c.value_path.ok_or_else(|| {
                err(
                    "clutch.value_path",
                    "missing: the GPIO line's value file, e.g. /sys/class/gpio/gpio17/value",
                )
            })?;
            ClutchOutput::Gpio {
                value_path: PathBuf::from(value_path),
                active_low: c.active_low.unwrap_or(false),
            }
        }
    };
    Ok((output, sensor))
}
#[cfg(test)]
mod tests {
    use super::*;

    const FULL: &str = r#"
interface = "can0"
reply_timeout_ms = 5
comm_watchdog_ms = 50
pair_tolerance_deg = 1.5
[drives.base]
gear_ratio = 1.0
motors = [{ id = 1, model = "X6-40" }]
[drives.linear]
gear_ratio = 1.5
motors = [{ id = 2, model = "X6-40" }, { id = 3, model = "X6-40", direction = -1 }]
[drives.bending]
gear_ratio = 2.0
motors = [{ id = 4, model = "X4-24" }, { id = 5, model = "X4-24", direction = -1, zero_offset_deg = 0.5 }]
[clutch]
kind = "io-node"
request_id = 0x301
channel = 1
[pid]
speed_kp = 0.25
"#;

    fn e(text: &str) -> String {
        DriverConfig::parse(text).unwrap_err().to_string()
    }

    #[test]
    fn full_config() {
        let c = DriverConfig::parse(FULL).unwrap();
        assert_eq!(c.interface, Interface::Can("can0".into()));
        assert_eq!(c.n_motors(), 5);
        assert_eq!(c.drives[1].motors[1].direction, -1.0);
        assert_eq!(c.drives[2].motors[0].torque_constant_nm_per_a, 1.9);
        assert_eq!(c.reply_timeout, Duration::from_millis(5));
        assert_eq!(c.pid, vec![(PidIndex::SpeedKp, 0.25)]);
        assert_eq!(
            c.clutch,
            ClutchOutput::IoNode {
                request_id: 0x301,
                channel: 1,
                on_releases: false
            }
        );
        let ids: Vec<u8> = c.motors().map(|(_, m)| m.id.get()).collect();
        assert_eq!(ids, [1, 2, 3, 4, 5]);
    }

    #[test]
    fn errors_name_the_field() {
        let x = e(&FULL.replace(
            "direction = -1 }]\n[drives.bending]",
            "direction = 2 }]\n[drives.bending]",
        ));
        assert!(
            x.contains("field `drives.linear.motors[1].direction`: must be 1 or -1, got 2"),
            "{x}"
        );
        let x = e(&FULL.replace("id = 3,", "id = 40,"));
        assert!(
            x.contains("`drives.linear.motors[1].id`: 40 is outside 1–32"),
            "{x}"
        );
        let x = e(&FULL.replace("id = 3,", "id = 2,"));
        assert!(
            x.contains("`drives.linear.motors[1].id`") && x.contains("used by another"),
            "{x}"
        );
        let x = e(&FULL.replace("id = 3,", "id = 3, dirction = 1,"));
        assert!(
            x.contains("`drives.linear.motors[1].dirction`: unknown field"),
            "{x}"
        );
        let x = e(&FULL.replace("interface = \"can0\"", ""));
        assert!(x.contains("`interface`: missing"), "{x}");
        let x = e(&FULL.replace("interface = \"can0\"", "interface = 5"));
        assert!(
            x.contains("`interface`: must be a string, got integer"),
            "{x}"
        );
        let x = e(&FULL.replace(
            "[drives.base]",
            "[drives.wrist]\nmotors = []\n[drives.base]",
        ));
        assert!(x.contains("`drives.wrist`: unknown drive"), "{x}");
        let x = e(&FULL.replace("comm_watchdog_ms = 50", "comm_watchdog_ms = 2"));
        assert!(x.contains("`comm_watchdog_ms`"), "{x}");
        let x = e(&FULL.replace("speed_kp", "speed_kq"));
        assert!(x.contains("`pid.speed_kq`: unknown gain"), "{x}");
        let x = e(&FULL.replace("request_id = 0x301", "request_id = 0x241"));
        assert!(x.contains("`clutch.request_id`"), "{x}");
        let x = e(&FULL.replace("gear_ratio = 1.5", "gear_ratio = -1.5"));
        assert!(x.contains("`drives.linear.gear_ratio`"), "{x}");
        let x = e(&FULL.replace("model = \"X4-24\" }", "model = \"X9\" }"));
        assert!(
            x.contains(
                "`drives.bending.motors[0].torque_constant_nm_per_a`: missing for model \"X9\""
            ),
            "{x}"
        );
        let x = e(&format!("typo = 1\n{FULL}"));
        assert!(x.contains("field `typo`: unknown field"), "{x}");
        let x = e("interface = \"sim\"");
        assert!(x.contains("field `drives`: missing"), "{x}");
    }

    #[test]
    fn ids_and_ratios_come_from_the_module_description() {
        let text = r#"
interface = "sim"
[drives.linear]
motors = [{}, { direction = -1 }]
[pbt.module]
index = 1
r_lin = 3.0
r_rev = 2.0
motors = [
  { role = "base", model = "X6-40", torque_constant_nm_per_a = 2.3, id = 1, bus = "can0" },
  { role = "linear", model = "X6-40", torque_constant_nm_per_a = 2.3, id = 2, bus = "can0" },
  { role = "linear", model = "X6-40", torque_constant_nm_per_a = 2.3, id = 3, bus = "can0" },
  { role = "bending", model = "X4-24", torque_constant_nm_per_a = 1.9, id = 4, bus = "can0" },
]
"#;
        let c = DriverConfig::parse(text).unwrap();
        assert_eq!(c.n_motors(), 4);
        assert_eq!(c.drives[1].gear_ratio, 1.5);
        assert_eq!(c.drives[2].gear_ratio, 2.0);
        assert_eq!(c.drives[1].motors[1].id.get(), 3);
        assert_eq!(c.drives[1].motors[1].direction, -1.0);
        let x = e(&text.replace(
            "motors = [{}, { direction = -1 }]",
            "motors = [{ id = 9 }, {}]",
        ));
        assert!(x.contains("`drives.linear.motors[0].id`: 9 here but the arm config gives this linear motor ID 2"), "{x}");
        let no_iface = text.replace("interface = \"sim\"", "");
        assert_eq!(
            DriverConfig::parse(&no_iface).unwrap().interface,
            Interface::Can("can0".into())
        );
    }

    #[test]
    fn type_errors_name_the_field_and_the_type() {
        let x = e(&FULL.replace("reply_timeout_ms = 5", "reply_timeout_ms = \"5\""));
        assert!(
            x.contains("field `reply_timeout_ms`: must be a number, got string \"5\""),
            "{x}"
        );
        let x = e(&FULL.replace("id = 4,", "id = 4.0,"));
        assert!(
            x.contains(
                "`drives.bending.motors[0].id`: must be an integer, got floating point `4.0`"
            ),
            "{x}"
        );
        let x = e(&FULL.replace("[clutch]", "[clutch]\non_releases = 1"));
        assert!(
            x.contains("`clutch.on_releases`: must be true or false, got integer `1`"),
            "{x}"
        );
        let x = e(&FULL.replace("pair_tolerance_deg = 1.5", "pair_tolerance_deg = nan"));
        assert!(
            x.contains("`pair_tolerance_deg`: must be in [0, 90], got NaN"),
            "{x}"
        );
        let x = e(&FULL.replace("channel = 1", "channel = 1\nvalue_path = \"/x\""));
        assert!(
            x.contains("`clutch.value_path`: not a field of a clutch of this kind; its fields: kind, request_id, channel, on_releases"),
            "{x}"
        );
        let x = e(
            "interface = \"sim\"\nfault_action = \"panic\"\n[drives.base]\ngear_ratio = 1\nmotors = [{ id = 1 }]\n",
        );
        assert!(x.contains("`fault_action`: unknown variant `panic`"), "{x}");
        let x =
            e("interface = \"sim\"\n[sim]\nlatency = 1\n[drives.base]\ngear_ratio = 1\nmotors = [{ id = 1 }]\n");
        assert!(
            x.contains("field `sim.latency`: unknown field `latency`"),
            "{x}"
        );
        let x = e("interface = [\n");
        assert!(x.contains("field `(toml)`"), "{x}");
    }

    #[test]
    fn defaults() {
        let c = DriverConfig::parse(
            "interface = \"sim\"\n[drives.base]\ngear_ratio = 1\nmotors = [{ id = 1, model = \"X6-40\" }]\n",
        )
        .unwrap();
        assert_eq!(c.reply_timeout, Duration::from_millis(10));
        assert_eq!(c.comm_watchdog_ms, 100);
        assert_eq!(c.pair_tolerance_rad, pbt_model::PAIR_TOLERANCE_RAD);
        assert_eq!((c.status_every, c.max_in_flight), (10, 2));
        assert!(c.multi_turn_feedback);
        assert_eq!((c.max_temperature_c, c.speed_limit_dps), (80.0, 360.0));
        assert_eq!(c.pid_layout, PidLayoutChoice::Auto);
        assert_eq!(c.fault_action, FaultAction::Hold);
        assert_eq!(c.clutch, ClutchOutput::None);
        assert_eq!(c.sim.latency_ms, 2.0);
        let m = &c.drives[0].motors[0];
        assert_eq!(
            (m.direction, m.zero_offset_deg, m.has_brake),
            (1.0, 0.0, true)
        );
        // Ratings from pbt-model's catalogue: X6-40 2.3 N·m/A, peak 40 N·m.
        let x6 = MotorSpec::builtin("X6-40").unwrap();
        assert_eq!(m.torque_constant_nm_per_a, x6.torque_constant_nm_per_a);
        assert_eq!(
            m.max_current_a,
            x6.peak_torque_nm / x6.torque_constant_nm_per_a
        );
    }

    #[test]
    fn a_table_reads_like_its_text() {
        let table: toml::Table = FULL.parse().unwrap();
        assert_eq!(
            DriverConfig::from_table(&table).unwrap(),
            DriverConfig::parse(FULL).unwrap()
        );
        let bad: toml::Table = FULL
            .replace("id = 3,", "id = 3, dirction = 1,")
            .parse()
            .unwrap();
        assert_eq!(
            DriverConfig::from_table(&bad).unwrap_err().field,
            "drives.linear.motors[1].dirction"
        );
    }

    #[test]
    fn gear_ratios_from_the_module_follow_the_transmission() {
        let text = r#"
interface = "sim"
[pbt.module]
r_lin = 2.5
r_rev = 1.75
motors = [
  { role = "base", model = "X6-40", id = 1 },
  { role = "linear", model = "X4-24", id = 2 },
  { role = "bending", model = "X4-24", peak_torque_nm = 19.0, id = 3 },
]
"#;
        let c = DriverConfig::parse(text).unwrap();
        let t = Transmission {
            r_lin: 2.5,
            r_rev: 1.75,
        };
        let ratios: Vec<f64> = c.drives.iter().map(|d| d.gear_ratio).collect();
        assert_eq!(
            ratios,
            [
                Transmission::PHI_RATIO,
                t.theta_ratio(Mode::Prismatic),
                t.theta_ratio(Mode::Bending)
            ]
        );
        assert_eq!(ratios, [1.0, 1.25, 1.75]);
        // The module's peak torque over the catalogue's torque constant (X4-24: 1.9 N·m/A).
        assert_eq!(c.drives[2].motors[0].max_current_a, 19.0 / 1.9);
    }
}
