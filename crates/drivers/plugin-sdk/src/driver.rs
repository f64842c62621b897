//! The plain-Rust side: the [`Driver`] trait, [`DriverError`] and the config helpers.

use std::fmt;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::abi::{Commands, CycleTime, Feedback, HandOver, Status};

/// Why a driver call failed; becomes a [`Status`] and the last-error text at the boundary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DriverError {
    /// The status code the host sees.
    pub status: Status,
    /// What went wrong, for a human.
    pub message: String,
}

impl DriverError {
    /// A refused configuration.
    pub fn config(message: impl Into<String>) -> Self {
        Self {
            status: Status::CONFIG,
            message: message.into(),
        }
    }

    /// A hardware fault.
    pub fn hardware(message: impl Into<String>) -> Self {
        Self {
            status: Status::HARDWARE,
            message: message.into(),
        }
    }

    /// The hardware did not answer in time.
    pub fn timeout(message: impl Into<String>) -> Self {
        Self {
            status: Status::TIMEOUT,
            message: message.into(),
        }
    }

    /// Any other failure.
    pub fn other(message: impl Into<String>) -> Self {
        Self {
            status: Status::ERROR,
            message: message.into(),
        }
    }
}

impl fmt::Display for DriverError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.status.name(), self.message)
    }
}

impl std::error::Error for DriverError {}

/// A hardware driver for one module, written as a plain Rust type; [`crate::export_driver!`]
/// turns it into a plugin.
///
/// The lifecycle follows ros2_control's hardware components:
/// `configure` (constructs the driver from the config) → `activate` → cyclic `read`/`write` →
/// `deactivate` → `cleanup` (consumes it); a failed `read`/`write`/`deactivate` (or a panic,
/// caught by the SDK) puts the instance into the error state, from which `recover` brings it
/// back to inactive. The SDK enforces the order: a call in the wrong state is answered with
/// [`Status::WRONG_STATE`] and never reaches your type.
///
/// `read` and `write` run on the host's real-time loop thread: they must never block (no
/// waiting for a reply, no sleeping, no locking against a slow thread). Send requests in
/// `write` and collect replies in the next `read`. `activate` and `deactivate` run at a cycle
/// boundary during a hot swap, so keep them short as well. Join every thread you start before
/// `cleanup` (or `Drop`) returns: the host unloads the library afterwards.
pub trait Driver: Sized + Send + 'static {
    /// Unconfigured → Inactive: parses the config (see [`Config`]) and opens what it needs.
    fn configure(config: &Config) -> Result<Self, DriverError>;

    /// Inactive only, before `activate` in a hot swap: the running module's state. A simulator
    /// starts from it; real hardware can check it against its own reading. By default, this
    /// accepts and ignores it.
    fn takeover(&mut self, handover: &HandOver) -> Result<(), DriverError> {
        let _ = handover;
        Ok(())
    }

    /// Inactive → Active: power on, brakes off. By default, this does nothing.
    fn activate(&mut self) -> Result<(), DriverError> {
        Ok(())
    }

    /// Reads the motors into `out` (`out` holds the previous feedback). Never blocks.
    fn read(&mut self, time: &CycleTime, out: &mut Feedback) -> Result<(), DriverError>;

    /// Sends `commands` to the motors. Never blocks.
    fn write(&mut self, time: &CycleTime, commands: &Commands) -> Result<(), DriverError>;

    /// Active → Inactive. `swap_out` is true when another instance takes over the running
    /// hardware in the same cycle (leave it as it is); false for an ordinary stop (make it
    /// safe). By default, this does nothing.
    fn deactivate(&mut self, swap_out: bool) -> Result<(), DriverError> {
        let _ = swap_out;
        Ok(())
    }

    /// Error → Inactive. By default, this succeeds.
    fn recover(&mut self) -> Result<(), DriverError> {
        Ok(())
    }

    /// Inactive or Error → Unconfigured; consumes the driver. By default, this drops it.
    fn cleanup(self) -> Result<(), DriverError> {
        Ok(())
    }
}

/// Role of a motor in a module.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MotorRole {
    /// The base revolute motor (φ).
    Base,
    /// A motor of the linear (prismatic) drive.
    Linear,
    /// A motor of the bending drive.
    Bending,
}

/// One motor as the host describes it in `[pbt.module]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorDescription {
    /// Its role.
    pub role: MotorRole,
    /// Model name, e.g. `X6-40`.
    pub model: String,
    /// Internal gearbox reduction.
    pub gear_ratio: f64,
    /// Rated output torque `[N·m]`.
    pub rated_torque_nm: f64,
    /// Peak output torque `[N·m]`.
    pub peak_torque_nm: f64,
    /// Rated output speed `[rad/s]`.
    pub rated_speed_rad_s: f64,
    /// Torque constant at the output `[N·m/A]`.
    pub torque_constant_nm_per_a: f64,
    /// Bus (e.g. `can0`), when the config gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bus: Option<String>,
    /// Bus ID, when the config gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<u16>,
}

/// The module as the host describes it to the plugin: the `[pbt.module]` table of the config
/// text, filled from the arm config. Motors are in the ABI order: base, linear…, bending….
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModuleDescription {
    /// Module number, 1-based from the base.
    pub index: u32,
    /// Arm-link length l `[m]`.
    pub l: f64,
    /// Base-motor thickness t `[m]`.
    pub t: f64,
    /// Self-weight `[kg]`.
    pub mass: f64,
    /// Mass split (base motor, lower half-link, upper half-link).
    pub mass_split: [f64; 3],
    /// Link radius `[m]`.
    pub radius: f64,
    /// Linear-drive reduction: `α = r_lin θ/2`.
    pub r_lin: f64,
    /// Bending-drive reduction: `α = r_rev θ`.
    pub r_rev: f64,
    /// Bending limit `[rad]`.
    pub theta_max: f64,
    /// Folding limit `[rad]`.
    pub fold_max: f64,
    /// Mass carried at the unit's end (the units above plus payload) `[kg]`.
    pub load_kg: f64,
    /// Initial φ `[rad]`.
    pub phi0: f64,
    /// Initial θ `[rad]`.
    pub theta0: f64,
    /// Initial mode: 0 prismatic, 1 bending.
    pub mode0: u32,
    /// Motors.
    pub motors: Vec<MotorDescription>,
    /// Where the arm's world process listens (`pbt-world-link`), for the sim plugin; the host
    /// always says, whether a world runs or not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world_socket: Option<String>,
    /// The host's cycle rate `[Hz]`, so that a driver can check at configure that its bus
    /// exchange fits one cycle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
}

impl ModuleDescription {
    /// Its drives' reductions (`α = r_lin θ/2` in P, `α = r_rev θ` in B).
    pub fn transmission(&self) -> pbt_model::Transmission {
        pbt_model::Transmission {
            r_lin: self.r_lin,
            r_rev: self.r_rev,
        }
    }

    /// Motors of a role, with their ABI indices.
    pub fn motors_of(&self, role: MotorRole) -> impl Iterator<Item = (usize, &MotorDescription)> {
        self.motors
            .iter()
            .enumerate()
            .filter(move |(_, m)| m.role == role)
    }

    /// The large unit of the paper with its default motors (for tests and examples).
    pub fn example_large() -> Self {
        let motor = |role, model: &str, rated, peak, kt| MotorDescription {
            role,
            model: model.to_string(),
            gear_ratio: 36.0,
            rated_torque_nm: rated,
            peak_torque_nm: peak,
            rated_speed_rad_s: 9.42,
            torque_constant_nm_per_a: kt,
            bus: None,
            id: None,
        };
        Self {
            index: 1,
            l: 0.16,
            t: 0.06,
            mass: 5.0,
            mass_split: [0.4, 0.3, 0.3],
            radius: 0.04,
            r_lin: 3.0,
            r_rev: 2.0,
            theta_max: 2.0,
            fold_max: std::f64::consts::PI,
            load_kg: 2.2,
            phi0: 0.0,
            theta0: 0.5,
            mode0: 0,
            motors: vec![
                motor(MotorRole::Base, "X6-40", 18.0, 40.0, 2.3),
                motor(MotorRole::Linear, "X6-40", 18.0, 40.0, 2.3),
                motor(MotorRole::Linear, "X6-40", 18.0, 40.0, 2.3),
                motor(MotorRole::Bending, "X4-24", 9.0, 24.0, 1.9),
                motor(MotorRole::Bending, "X4-24", 9.0, 24.0, 1.9),
            ],
            world_socket: None,
            rate_hz: None,
        }
    }

    /// This description as a config text `[pbt.module]` (append it to a plugin's own table).
    pub fn to_config_text(&self) -> String {
        #[derive(Serialize)]
        struct Pbt<'a> {
            module: &'a ModuleDescription,
        }
        #[derive(Serialize)]
        struct Root<'a> {
            pbt: Pbt<'a>,
        }
        toml::to_string(&Root {
            pbt: Pbt { module: self },
        })
        .unwrap_or_default()
    }
}

/// The configuration a driver is given: the module's `driver.config` table from the arm
/// config, plus the `[pbt.module]` table the host adds ([`ModuleDescription`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    text: String,
    table: toml::Table,
}

impl Config {
    /// Parses config text.
    pub fn parse(text: &str) -> Result<Self, DriverError> {
        let table: toml::Table = text
            .parse()
            .map_err(|e| DriverError::config(format!("config is not valid TOML: {e}")))?;
        Ok(Self {
            text: text.to_string(),
            table,
        })
    }

    /// The raw text.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The whole table.
    pub fn table(&self) -> &toml::Table {
        &self.table
    }

    /// The plugin's own settings as `T` (every key except `pbt`); use
    /// `#[serde(deny_unknown_fields)]` on `T` to refuse typos.
    pub fn settings<T: DeserializeOwned>(&self) -> Result<T, DriverError> {
        let mut own = self.table.clone();
        own.remove("pbt");
        own.try_into()
            .map_err(|e| DriverError::config(format!("driver config: {e}")))
    }

    /// The module description the host added, `[pbt.module]`.
    pub fn module(&self) -> Result<ModuleDescription, DriverError> {
        let value = self
            .table
            .get("pbt")
            .and_then(|p| p.get("module"))
            .ok_or_else(|| {
                DriverError::config("config has no [pbt.module] table (the host adds it)")
            })?;
        value
            .clone()
            .try_into()
            .map_err(|e| DriverError::config(format!("[pbt.module]: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn module_description_round_trips_through_config_text() {
        let m = ModuleDescription::example_large();
        let text = format!("seed = 7\n{}", m.to_config_text());
        let c = Config::parse(&text).unwrap();
        assert_eq!(c.module().unwrap(), m);
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Own {
            seed: u64,
        }
        assert_eq!(c.settings::<Own>().unwrap().seed, 7);
        assert_eq!(m.motors_of(MotorRole::Linear).count(), 2);
    }

    #[test]
    fn bad_config_is_an_error() {
        assert_eq!(Config::parse("x = ").unwrap_err().status, Status::CONFIG);
        assert!(Config::parse("a = 1").unwrap().module().is_err());
    }
}
