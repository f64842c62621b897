//! The driver's configuration: the module's `driver.config` table of the arm config, optionally
//! completed by the `[pbt.module]` table the driver host adds (motor IDs, models, reductions).
//!
//! ```toml
//! interface = "can0"          # or "sim" (in-process simulated bus), "sim:/path/to/socket"
//! reply_timeout_ms = 10       # a motor that has not answered a request within this faults
//! comm_watchdog_ms = 100      # 0xB3, armed by activate: the motors stop when the PC goes quiet
//! pair_tolerance_deg = 2.0    # two motors of one drive may disagree this much (joint angle)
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
//! ```

use crate::clutch::ClutchOutput;
use crate::protocol::{MotorId, PidIndex, PidLayout};
use std::cell::RefCell;
use std::collections::BTreeSet;
use std::fmt;
use std::path::PathBuf;
use std::time::Duration;
use toml::Value;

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

/// Most motors in a module (the SDK's `MAX_MOTORS`).
pub const MAX_MOTORS: usize = 6;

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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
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
    /// Output torque per phase current `[N·m/A]`. By default, the model's (X6-40 2.3, X4-24 1.9).
    pub torque_constant_nm_per_a: f64,
    /// Current limit for torque commands `[A]`. By default, the model's peak torque / kt.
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
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultAction {
    /// Command every motor to hold its last measured position.
    Hold,
    /// Stop every motor (0x81) and lock its brake (0x78).
    Brake,
}

/// Settings of the in-process simulated bus (`interface = "sim"`).
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    /// Reply latency `[ms]`. By default, 2.
    pub latency_ms: f64,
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
    /// Largest joint-angle disagreement of a drive's two motors `[rad]`. By default, 2°.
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
        let table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| err("(toml)", e.message().trim().to_string()))?;
        DriverConfig::from_table(&table)
    }

    /// Reads a config table (the plugin's keys, possibly with `[pbt.module]`).
    pub fn from_table(table: &toml::Table) -> Result<DriverConfig, ConfigError> {
        let module = match table.get("pbt").and_then(|p| p.get("module")) {
            Some(m) => Some(ModuleInfo::read(m)?),
            None => None,
        };
        let t = Fields::new("", table);
        t.mark("pbt");
        let drives = read_drives(&t, module.as_ref())?;
        let interface = match t.str("interface")? {
            Some(s) => parse_interface(s)?,
            None => match module.as_ref().and_then(ModuleInfo::bus) {
                Some(b) => parse_interface(&b)?,
                None => {
                    return Err(err(
                        "interface",
                        "missing: give a CAN interface (\"can0\") or \"sim\"",
                    ))
                }
            },
        };
        let reply_timeout_ms = t.f64_in("reply_timeout_ms", 10.0, 0.1, 1000.0)?;
        let comm_watchdog_ms = t.f64_in("comm_watchdog_ms", 100.0, 1.0, 60_000.0)?;
        if comm_watchdog_ms < reply_timeout_ms {
            return Err(err(
                "comm_watchdog_ms",
                format!("{comm_watchdog_ms} ms is shorter than reply_timeout_ms ({reply_timeout_ms} ms): the motors would stop between two cycles"),
            ));
        }
        let pair_tolerance_deg = t.f64_in("pair_tolerance_deg", 2.0, 0.0, 90.0)?;
        let status_every = t.f64_in("status_every", 10.0, 1.0, 1000.0)?;
        if status_every.fract() != 0.0 {
            return Err(err(
                "status_every",
                format!("must be a whole number of cycles, got {status_every}"),
            ));
        }
        let max_in_flight = t.f64_in("max_in_flight", 2.0, 1.0, 16.0)?;
        let pid_layout = match t.str("pid_layout")? {
            None | Some("auto") => PidLayoutChoice::Auto,
            Some("v3") => PidLayoutChoice::Fixed(PidLayout::V3),
            Some("v4") => PidLayoutChoice::Fixed(PidLayout::V4),
            Some(o) => {
                return Err(err(
                    "pid_layout",
                    format!("{o:?}: use \"auto\", \"v3\" or \"v4\""),
                ))
            }
        };
        let fault_action = match t.str("fault_action")? {
            None | Some("hold") => FaultAction::Hold,
            Some("brake") => FaultAction::Brake,
            Some(o) => {
                return Err(err(
                    "fault_action",
                    format!("{o:?}: use \"hold\" or \"brake\""),
                ))
            }
        };
        let pid = match t.table("pid")? {
            None => Vec::new(),
            Some(p) => read_pid(&p)?,
        };
        let clutch = match t.table("clutch")? {
            None => ClutchOutput::None,
            Some(c) => read_clutch(&c)?,
        };
        let sim = match t.table("sim")? {
            None => SimSettings { latency_ms: 2.0 },
            Some(s) => {
                let latency_ms = s.f64_in("latency_ms", 2.0, 0.0, 100.0)?;
                s.finish()?;
                SimSettings { latency_ms }
            }
        };
        let cfg = DriverConfig {
            interface,
            drives,
            reply_timeout: Duration::from_secs_f64(reply_timeout_ms / 1000.0),
            comm_watchdog_ms: comm_watchdog_ms.round() as u32,
            pair_tolerance_rad: pair_tolerance_deg.to_radians(),
            status_every: status_every as u32,
            multi_turn_feedback: t.bool("multi_turn_feedback")?.unwrap_or(true),
            max_temperature_c: t.f64_in("max_temperature_c", 80.0, 0.0, 127.0)?,
            speed_limit_dps: t.f64_in("speed_limit_dps", 360.0, 1.0, 65535.0)?,
            pid_layout,
            pid,
            clutch,
            fault_action,
            max_in_flight: max_in_flight as u32,
            sim,
        };
        t.finish()?;
        Ok(cfg)
    }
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

/// Model defaults: torque constant `[N·m/A]` and peak torque `[N·m]` (shared/DEPENDENCIES.md,
/// the same figures as pbt-model's catalogue).
fn model_defaults(model: &str) -> Option<(f64, f64)> {
    match model {
        "X6-40" => Some((2.3, 40.0)),
        "X4-24" => Some((1.9, 24.0)),
        _ => None,
    }
}

/// What this driver reads of the host's `[pbt.module]` (the SDK owns that table; other keys are
/// ignored here).
#[derive(Debug, Clone, PartialEq)]
struct ModuleInfo {
    r_lin: Option<f64>,
    r_rev: Option<f64>,
    motors: Vec<ModuleMotor>,
}

#[derive(Debug, Clone, PartialEq)]
struct ModuleMotor {
    role: DriveKind,
    model: Option<String>,
    kt: Option<f64>,
    peak: Option<f64>,
    bus: Option<String>,
    id: Option<i64>,
}

impl ModuleInfo {
    fn read(v: &Value) -> Result<ModuleInfo, ConfigError> {
        let f = |k: &str| v.get(k).and_then(as_f64);
        let motors = match v.get("motors") {
            None => Vec::new(),
            Some(Value::Array(a)) => a
                .iter()
                .enumerate()
                .map(|(i, m)| {
                    let field = format!("pbt.module.motors[{i}].role");
                    let role = m
                        .get("role")
                        .and_then(Value::as_str)
                        .and_then(DriveKind::from_name)
                        .ok_or_else(|| {
                            err(&field, "must be \"base\", \"linear\" or \"bending\"")
                        })?;
                    Ok(ModuleMotor {
                        role,
                        model: m.get("model").and_then(Value::as_str).map(str::to_string),
                        kt: m.get("torque_constant_nm_per_a").and_then(as_f64),
                        peak: m.get("peak_torque_nm").and_then(as_f64),
                        bus: m.get("bus").and_then(Value::as_str).map(str::to_string),
                        id: m.get("id").and_then(Value::as_integer),
                    })
                })
                .collect::<Result<_, _>>()?,
            Some(_) => return Err(err("pbt.module.motors", "must be an array")),
        };
        Ok(ModuleInfo {
            r_lin: f("r_lin"),
            r_rev: f("r_rev"),
            motors,
        })
    }

    fn of(&self, kind: DriveKind) -> Vec<&ModuleMotor> {
        self.motors.iter().filter(|m| m.role == kind).collect()
    }

    fn bus(&self) -> Option<String> {
        let buses: BTreeSet<&str> = self
            .motors
            .iter()
            .filter_map(|m| m.bus.as_deref())
            .collect();
        (buses.len() == 1).then(|| buses.into_iter().next().unwrap_or_default().to_string())
    }

    fn gear_ratio(&self, kind: DriveKind) -> Option<f64> {
        match kind {
            DriveKind::Base => Some(1.0),
            DriveKind::Linear => self.r_lin.map(|r| r / 2.0),
            DriveKind::Bending => self.r_rev,
        }
    }
}

fn read_drives(
    t: &Fields<'_>,
    module: Option<&ModuleInfo>,
) -> Result<Vec<DriveConfig>, ConfigError> {
    let drives_t = t.table("drives")?;
    if let Some(d) = &drives_t {
        for key in d.t.keys() {
            if DriveKind::from_name(key).is_none() {
                return Err(err(
                    format!("drives.{key}"),
                    "unknown drive; known: base, linear, bending",
                ));
            }
        }
    }
    let mut drives = Vec::new();
    let mut seen: BTreeSet<u8> = BTreeSet::new();
    for kind in DriveKind::ALL {
        let own = match &drives_t {
            Some(d) => d.table(kind.name())?,
            None => None,
        };
        let from_module: Vec<&ModuleMotor> = module.map(|m| m.of(kind)).unwrap_or_default();
        if own.is_none() && from_module.is_empty() {
            continue;
        }
        let path = format!("drives.{}", kind.name());
        let gear_default = module.and_then(|m| m.gear_ratio(kind));
        let (gear_ratio, raw_motors) = match &own {
            Some(o) => {
                let g = match o.f64("gear_ratio")? {
                    Some(g) => g,
                    None => gear_default.ok_or_else(|| err(format!("{path}.gear_ratio"), "missing (motor output-shaft angle per joint angle: base 1, linear r_lin/2, bending r_rev)"))?,
                };
                (g, o.array_of_tables("motors")?)
            }
            None => (gear_default.unwrap_or(1.0), None),
        };
        if !(gear_ratio.is_finite() && gear_ratio > 0.0) {
            return Err(err(
                format!("{path}.gear_ratio"),
                format!("must be a positive number, got {gear_ratio}"),
            ));
        }
        let n = raw_motors.as_ref().map_or(from_module.len(), Vec::len);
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
        let mut motors = Vec::new();
        for i in 0..n {
            let mpath = format!("{path}.motors[{i}]");
            let own_m = raw_motors.as_ref().and_then(|v| v.get(i));
            let mm = from_module.get(i).copied();
            let id_own = match own_m {
                Some(m) => m.int("id")?,
                None => None,
            };
            let id = match (id_own, mm.and_then(|m| m.id)) {
                (Some(a), Some(b)) if a != b => {
                    return Err(err(
                        format!("{mpath}.id"),
                        format!("{a} here but the arm config gives this {kind} motor ID {b}"),
                    ))
                }
                (Some(a), _) | (None, Some(a)) => a,
                (None, None) => {
                    return Err(err(
                        format!("{mpath}.id"),
                        "missing: the motor's CAN ID (1–32)",
                    ))
                }
            };
            let id = u32::try_from(id)
                .ok()
                .and_then(|i| MotorId::new(i).ok())
                .ok_or_else(|| err(format!("{mpath}.id"), format!("{id} is outside 1–32")))?;
            if !seen.insert(id.get()) {
                return Err(err(
                    format!("{mpath}.id"),
                    format!("ID {id} is used by another motor of this module"),
                ));
            }
            let model = match own_m.map(|m| m.str("model")).transpose()?.flatten() {
                Some(s) => s.to_string(),
                None => mm.and_then(|m| m.model.clone()).unwrap_or_default(),
            };
            let defaults = model_defaults(&model);
            let get = |key: &str| -> Result<Option<f64>, ConfigError> {
                match own_m {
                    Some(m) => m.f64(key),
                    None => Ok(None),
                }
            };
            let direction = get("direction")?.unwrap_or(1.0);
            if direction != 1.0 && direction != -1.0 {
                return Err(err(
                    format!("{mpath}.direction"),
                    format!("must be 1 or -1, got {direction}"),
                ));
            }
            let zero_offset_deg = get("zero_offset_deg")?.unwrap_or(0.0);
            if !zero_offset_deg.is_finite() || zero_offset_deg.abs() > 20_000_000.0 {
                return Err(err(
                    format!("{mpath}.zero_offset_deg"),
                    format!("must be a finite angle in degrees, got {zero_offset_deg}"),
                ));
            }
            let kt = match get("torque_constant_nm_per_a")? {
                Some(k) => k,
                None => match mm.and_then(|m| m.kt).or(defaults.map(|d| d.0)) {
                    Some(k) => k,
                    None => {
                        return Err(err(
                            format!("{mpath}.torque_constant_nm_per_a"),
                            format!("missing for model {model:?} (known models: X6-40, X4-24)"),
                        ))
                    }
                },
            };
            if !(kt.is_finite() && kt > 0.0) {
                return Err(err(
                    format!("{mpath}.torque_constant_nm_per_a"),
                    format!("must be positive, got {kt}"),
                ));
            }
            let peak = mm.and_then(|m| m.peak).or(defaults.map(|d| d.1));
            let max_current_a = match get("max_current_a")? {
                Some(a) => a,
                None => peak.map_or(20.0, |p| p / kt),
            };
            if !(max_current_a.is_finite() && max_current_a > 0.0 && max_current_a <= 327.0) {
                return Err(err(
                    format!("{mpath}.max_current_a"),
                    format!("must be in (0, 327] A, got {max_current_a}"),
                ));
            }
            let has_brake = match own_m {
                Some(m) => m.bool("has_brake")?.unwrap_or(true),
                None => true,
            };
            if let Some(m) = own_m {
                m.finish()?;
            }
            motors.push(MotorConfig {
                id,
                model,
                direction,
                zero_offset_deg,
                torque_constant_nm_per_a: kt,
                max_current_a,
                has_brake,
            });
        }
        if let Some(o) = &own {
            o.finish()?;
        }
        drives.push(DriveConfig {
            kind,
            gear_ratio,
            motors,
        });
    }
    if let Some(d) = &drives_t {
        for k in DriveKind::ALL {
            d.mark(k.name());
        }
        d.finish()?;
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

fn read_pid(p: &Fields<'_>) -> Result<Vec<(PidIndex, f64)>, ConfigError> {
    let mut out = Vec::new();
    for (k, _) in p.t.iter() {
        let index = PidIndex::from_name(k).ok_or_else(|| {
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
        let v = p.f64(k)?.unwrap_or_default();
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

fn read_clutch(c: &Fields<'_>) -> Result<ClutchOutput, ConfigError> {
    let out = match c.str("kind")? {
        None => {
            return Err(err(
                "clutch.kind",
                "missing: \"io-node\", \"gpio\" or \"none\"",
            ))
        }
        Some("none") => ClutchOutput::None,
        Some("io-node") => {
            let id = c.int("request_id")?.unwrap_or(0x301);
            let request_id = u16::try_from(id)
                .ok()
                .filter(|i| *i <= 0x7FF - crate::clutch::IO_REPLY_OFFSET)
                .filter(|i| crate::protocol::classify(u32::from(*i)).is_err())
                .filter(|i| crate::protocol::classify(u32::from(*i + crate::clutch::IO_REPLY_OFFSET)).is_err())
                .ok_or_else(|| {
                    err(
                        "clutch.request_id",
                        format!("{id:#x}: must be a standard ID whose reply ID (+0x80) stays clear of the motors' 0x141–0x160, 0x241–0x260 and 0x280"),
                    )
                })?;
            let ch = c.int("channel")?.unwrap_or(0);
            let channel = u8::try_from(ch)
                .ok()
                .filter(|c| *c < 8)
                .ok_or_else(|| err("clutch.channel", format!("must be 0–7, got {ch}")))?;
            ClutchOutput::IoNode {
                request_id,
                channel,
                on_releases: c.bool("on_releases")?.unwrap_or(false),
            }
        }
        Some("gpio") => {
            let value_path = c.str("value_path")?.ok_or_else(|| {
                err(
                    "clutch.value_path",
                    "missing: the GPIO line's value file, e.g. /sys/class/gpio/gpio17/value",
                )
            })?;
            ClutchOutput::Gpio {
                value_path: PathBuf::from(value_path),
                active_low: c.bool("active_low")?.unwrap_or(false),
            }
        }
        Some(o) => {
            return Err(err(
                "clutch.kind",
                format!("{o:?}: use \"io-node\", \"gpio\" or \"none\""),
            ))
        }
    };
    c.finish()?;
    Ok(out)
}

fn as_f64(v: &Value) -> Option<f64> {
    match v {
        Value::Float(f) => Some(*f),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// A table being read: remembers which keys were used so that unknown ones can be named.
struct Fields<'a> {
    path: String,
    t: &'a toml::Table,
    used: RefCell<BTreeSet<String>>,
}

impl<'a> Fields<'a> {
    fn new(path: &str, t: &'a toml::Table) -> Fields<'a> {
        Fields {
            path: path.to_string(),
            t,
            used: RefCell::new(BTreeSet::new()),
        }
    }

    fn field(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    fn mark(&self, key: &str) {
        self.used.borrow_mut().insert(key.to_string());
    }

    fn get(&self, key: &str) -> Option<&'a Value> {
        self.mark(key);
        self.t.get(key)
    }

    fn f64(&self, key: &str) -> Result<Option<f64>, ConfigError> {
        match self.get(key) {
            None => Ok(None),
            Some(v) => as_f64(v).map(Some).ok_or_else(|| {
                err(
                    self.field(key),
                    format!("must be a number, got {}", v.type_str()),
                )
            }),
        }
    }

    fn f64_in(&self, key: &str, default: f64, min: f64, max: f64) -> Result<f64, ConfigError> {
        let v = self.f64(key)?.unwrap_or(default);
        if !(v.is_finite() && v >= min && v <= max) {
            return Err(err(
                self.field(key),
                format!("must be in [{min}, {max}], got {v}"),
            ));
        }
        Ok(v)
    }

    fn int(&self, key: &str) -> Result<Option<i64>, ConfigError> {
        match self.get(key) {
            None => Ok(None),
            Some(Value::Integer(i)) => Ok(Some(*i)),
            Some(v) => Err(err(
                self.field(key),
                format!("must be an integer, got {}", v.type_str()),
            )),
        }
    }

    fn bool(&self, key: &str) -> Result<Option<bool>, ConfigError> {
        match self.get(key) {
            None => Ok(None),
            Some(Value::Boolean(b)) => Ok(Some(*b)),
            Some(v) => Err(err(
                self.field(key),
                format!("must be true or false, got {}", v.type_str()),
            )),
        }
    }

    fn str(&self, key: &str) -> Result<Option<&'a str>, ConfigError> {
        match self.get(key) {
            None => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.as_str())),
            Some(v) => Err(err(
                self.field(key),
                format!("must be a string, got {}", v.type_str()),
            )),
        }
    }

    fn table(&self, key: &str) -> Result<Option<Fields<'a>>, ConfigError> {
        match self.get(key) {
            None => Ok(None),
            Some(Value::Table(t)) => Ok(Some(Fields::new(&self.field(key), t))),
            Some(v) => Err(err(
                self.field(key),
                format!("must be a table, got {}", v.type_str()),
            )),
        }
    }

    fn array_of_tables(&self, key: &str) -> Result<Option<Vec<Fields<'a>>>, ConfigError> {
        match self.get(key) {
            None => Ok(None),
            Some(Value::Array(a)) => a
                .iter()
                .enumerate()
                .map(|(i, v)| match v {
                    Value::Table(t) => Ok(Fields::new(&format!("{}[{i}]", self.field(key)), t)),
                    other => Err(err(
                        format!("{}[{i}]", self.field(key)),
                        format!(
                            "must be a table like {{ id = 1 }}, got {}",
                            other.type_str()
                        ),
                    )),
                })
                .collect::<Result<Vec<_>, _>>()
                .map(Some),
            Some(v) => Err(err(
                self.field(key),
                format!("must be an array of tables, got {}", v.type_str()),
            )),
        }
    }

    /// Fails on the first key that was never asked for.
    fn finish(&self) -> Result<(), ConfigError> {
        let used = self.used.borrow();
        match self.t.keys().find(|k| !used.contains(k.as_str())) {
            None => Ok(()),
            Some(k) => {
                let mut known: Vec<&str> = used.iter().map(String::as_str).collect();
                known.retain(|k| *k != "pbt");
                Err(err(
                    self.field(k),
                    format!("unknown field; known here: {}", known.join(", ")),
                ))
            }
        }
    }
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
}
