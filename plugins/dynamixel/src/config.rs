//! The driver's configuration: the unit's `driver.config` table, completed by the
//! `[pbt.module]` table the driver host adds (motor models and IDs, the cycle rate).
//!
//! ```toml
//! port = "/dev/ttyUSB0"   # or "sim": simulated servos on a pseudo-terminal inside the plugin
//! baud = 4000000          # the servos' Baud Rate (all on one bus)
//! reply_timeout_ms = 5    # a servo that has not answered a read within this faults
//!                         # (default 5; 50 with port = "sim": a pty adds kernel latency)
//! latency_timer_ms = 1    # the USB adapter's receive latency (FTDI: 16 ms unless set to 1)
//! max_temperature_c = 70  # fault above this, before the servo's own limit (80 °C)
//! servos = [{ id = 1 }, { id = 2, direction = -1 }, { id = 3, zero_counts = 2100 }]
//! sim = { world = "auto" } # with port = "sim": "auto" | "off" | "required" (the arm's world)
//! ```
//!
//! `servos` is in the driver SDK's motor order (base, linear…, bending…); each entry's `id`
//! defaults to the arm config's motor ID, else 1, 2, 3…; `model` to the arm config's motor
//! model; `direction` to 1 and `zero_counts` (the count at a motor angle of 0) to 2048.

use pbt_dynamixel_protocol::control_table::model;
use pbt_plugin_sdk::{Config, DriverError, ModuleDescription};
use serde::Deserialize;

/// Factory baud rate of the X series.
pub const FACTORY_BAUD: u32 = 57_600;

/// Baud rates the X series' Baud Rate item (address 8) can select, by its value.
pub const BAUD_RATES: [(u8, u32); 8] = [
    (0, 9_600),
    (1, 57_600),
    (2, 115_200),
    (3, 1_000_000),
    (4, 2_000_000),
    (5, 3_000_000),
    (6, 4_000_000),
    (7, 4_500_000),
];

/// Where the servos are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PortKind {
    /// A serial device such as `/dev/ttyUSB0`.
    Device(String),
    /// Simulated servos on a pseudo-terminal owned by the plugin.
    Sim,
}

/// Whether simulated servos are moved by the arm's world process (`sim.world`): `auto` when
/// one answers, `off` never (their own position loop), `required` or configure fails.
pub use pbt_world::WorldLink as SimWorld;

/// One servo of the module, in the SDK's motor order.
#[derive(Debug, Clone, PartialEq)]
pub struct Servo {
    /// Bus ID.
    pub id: u8,
    /// Model number expected at address 0.
    pub model_number: u16,
    /// The model's name.
    pub model: String,
    /// +1 or −1: the motor angle's sign against the servo's counts.
    pub direction: f64,
    /// The count at a motor angle of 0.
    pub zero_counts: i64,
    /// Torque per ampere at the horn `[N·m/A]` (from the arm's motor catalogue).
    pub torque_constant_nm_per_a: f64,
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverConfig {
    /// The port.
    pub port: PortKind,
    /// Bits per second.
    pub baud: u32,
    /// Reply timeout `[ms]`.
    pub reply_timeout_ms: u64,
    /// The adapter's latency timer `[ms]`.
    pub latency_timer_ms: f64,
    /// Temperature limit `[°C]`.
    pub max_temperature_c: f64,
    /// The servos.
    pub servos: Vec<Servo>,
    /// The cycle rate the host runs `[Hz]`.
    pub rate_hz: f64,
    /// With [`PortKind::Sim`]: the world coupling.
    pub sim_world: SimWorld,
    /// The module as the host describes it.
    pub module: ModuleDescription,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    port: String,
    #[serde(default = "factory_baud")]
    baud: u32,
    reply_timeout_ms: Option<u64>,
    #[serde(default = "latency_timer")]
    latency_timer_ms: f64,
    #[serde(default = "max_temperature")]
    max_temperature_c: f64,
    #[serde(default)]
    servos: Vec<RawServo>,
    #[serde(default)]
    sim: RawSim,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSim {
    #[serde(default)]
    world: SimWorld,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawServo {
    id: Option<u8>,
    model: Option<String>,
    #[serde(default = "one")]
    direction: i8,
    #[serde(default = "centre")]
    zero_counts: i64,
}

fn factory_baud() -> u32 {
    FACTORY_BAUD
}
fn latency_timer() -> f64 {
    1.0
}
fn max_temperature() -> f64 {
    70.0
}
fn one() -> i8 {
    1
}
fn centre() -> i64 {
    2048
}

fn field(name: &str, why: impl std::fmt::Display) -> DriverError {
    DriverError::config(format!("dynamixel config: field `{name}`: {why}"))
}

/// The model number of a model name (`XM430-W350`, `XL430-W250`).
pub fn model_number(name: &str) -> Option<u16> {
    match name.to_ascii_uppercase().as_str() {
        "XM430-W350" => Some(model::XM430_W350),
        "XL430-W250" => Some(model::XL430_W250),
        _ => None,
    }
}

/// The name of a model number.
pub fn model_name(number: u16) -> String {
    match number {
        model::XM430_W350 => "XM430-W350".to_string(),
        model::XL430_W250 => "XL430-W250".to_string(),
        n => format!("model {n}"),
    }
}

impl DriverConfig {
    /// Parses the config text the host hands the plugin; errors name the field.
    pub fn parse(config: &Config) -> Result<DriverConfig, DriverError> {
        let raw: Raw = config.settings()?;
        let module = config.module()?;
        let n = module.motors.len();
        if raw.servos.len() > n {
            return Err(field(
                "servos",
                format!(
                    "{} servos for a module of {n} motors (base, linear…, bending…)",
                    raw.servos.len()
                ),
            ));
        }
        if !BAUD_RATES.iter().any(|(_, b)| *b == raw.baud) {
            return Err(field(
                "baud",
                format!(
                    "{} is not an X-series baud rate ({})",
                    raw.baud,
                    BAUD_RATES
                        .iter()
                        .map(|(_, b)| b.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        // A pseudo-terminal moves bytes through a kernel worker, which a loaded machine can
        // delay by milliseconds: simulated servos get a looser default than a real bus.
        let reply_timeout_ms =
            raw.reply_timeout_ms
                .unwrap_or(if raw.port == "sim" { 50 } else { 5 });
        if reply_timeout_ms == 0 || reply_timeout_ms > 1000 {
            return Err(field("reply_timeout_ms", "must be 1 to 1000"));
        }
        if !(0.0..=32.0).contains(&raw.latency_timer_ms) {
            return Err(field("latency_timer_ms", "must be 0 to 32"));
        }
        let mut servos = Vec::with_capacity(n);
        for (i, m) in module.motors.iter().enumerate() {
            let r = raw.servos.get(i);
            let name = format!("servos[{i}]");
            let id = match r
                .and_then(|r| r.id)
                .or(m.id.and_then(|id| u8::try_from(id).ok()))
            {
                Some(id) if (0..=252).contains(&id) => id,
                Some(id) => return Err(field(&format!("{name}.id"), format!("{id} is not 0–252"))),
                None => i as u8 + 1,
            };
            let model = r
                .and_then(|r| r.model.clone())
                .unwrap_or_else(|| m.model.clone());
            let model_number = model_number(&model).ok_or_else(|| {
                field(
                    &format!("{name}.model"),
                    format!("{model} is not an X-series servo this driver knows (XM430-W350, XL430-W250)"),
                )
            })?;
            let direction = match r.map_or(1, |r| r.direction) {
                1 => 1.0,
                -1 => -1.0,
                d => {
                    return Err(field(
                        &format!("{name}.direction"),
                        format!("must be 1 or -1, got {d}"),
                    ))
                }
            };
            let zero_counts = r.map_or(2048, |r| r.zero_counts);
            if !(0..=4095).contains(&zero_counts) {
                return Err(field(&format!("{name}.zero_counts"), "must be 0 to 4095"));
            }
            servos.push(Servo {
                id,
                model_number,
                model,
                direction,
                zero_counts,
                torque_constant_nm_per_a: m.torque_constant_nm_per_a,
            });
        }
        for (i, s) in servos.iter().enumerate() {
            if let Some(j) = servos[..i].iter().position(|o| o.id == s.id) {
                return Err(field(
                    &format!("servos[{i}].id"),
                    format!("ID {} is servos[{j}]'s too", s.id),
                ));
            }
        }
        let port = match raw.port.as_str() {
            "sim" => PortKind::Sim,
            "" => {
                return Err(field(
                    "port",
                    "give a serial device (/dev/ttyUSB0) or \"sim\"",
                ))
            }
            p => PortKind::Device(p.to_string()),
        };
        Ok(DriverConfig {
            port,
            baud: raw.baud,
            reply_timeout_ms,
            latency_timer_ms: raw.latency_timer_ms,
            max_temperature_c: raw.max_temperature_c,
            servos,
            rate_hz: module.rate_hz.unwrap_or(1000.0),
            sim_world: raw.sim.world,
            module,
        })
    }

    /// The Baud Rate item's value for the configured rate.
    pub fn baud_value(&self) -> u8 {
        BAUD_RATES
            .iter()
            .find(|(_, b)| *b == self.baud)
            .map_or(1, |(v, _)| *v)
    }
}
