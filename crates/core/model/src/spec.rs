//! The validated arm description every other crate works from.

use crate::mode::{Mode, ModeString};
use crate::motor::{MotorSpec, UnitMotors};
use crate::size::Size;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::PathBuf;

/// One PBT unit: base motor (φ) plus the scissor joint (θ), with its geometry, masses and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitSpec {
    /// The size preset it came from, if any.
    pub size: Option<Size>,
    /// Hinge-to-hinge arm-link length l `[m]`.
    pub l: f64,
    /// Base-motor thickness t `[m]`.
    pub t: f64,
    /// Self-weight `[kg]`.
    pub mass: f64,
    /// Fractions of the self-weight in base motor, lower half-link, upper half-link.
    pub mass_split: [f64; 3],
    /// Link radius `[m]`.
    pub radius: f64,
    /// Rated payload in linear mode `[kg]`.
    pub payload_rated: f64,
    /// Linear-drive reduction r_lin: motor angle `α = r_lin θ/2`.
    pub r_lin: f64,
    /// Bending-drive reduction r_rev: motor angle `α = r_rev θ`.
    pub r_rev: f64,
    /// Bending limit θmax `[rad]`: B mode allows θ ∈ [−θmax, θmax].
    pub theta_max: f64,
    /// Folding limit `[rad]`: P mode allows θ ∈ [0, fold_max].
    pub fold_max: f64,
    /// Base-motor range `[rad]`.
    pub phi_min: f64,
    /// Base-motor range `[rad]`.
    pub phi_max: f64,
    /// How far the cabling lets the base turn either way from φ = 0 `[rad]`; the φ range must
    /// lie within ±this. By default π.
    pub phi_cable_limit: f64,
    /// Velocity limit of φ `[rad/s]`.
    pub phi_rate_max: f64,
    /// Velocity limit of θ `[rad/s]`.
    pub theta_rate_max: f64,
    /// Motors of the unit.
    pub motors: UnitMotors,
    /// `clutch_sensor`: the clutch has a sensor, so its driver must report a sensed state (not
    /// the state it last commanded); the mode follows only a sensed clutch. By default, false.
    pub clutch_sensor: bool,
    /// The driver plugin for this unit's module.
    pub driver: DriverSpec,
}

impl UnitSpec {
    /// A unit from a size preset with every default.
    pub fn from_size(size: Size) -> Self {
        let p = size.preset();
        UnitSpec {
            size: Some(size),
            l: p.l,
            t: p.t,
            mass: p.mass,
            mass_split: [0.4, 0.3, 0.3],
            radius: p.radius,
            payload_rated: p.payload,
            r_lin: p.r_lin,
            r_rev: p.r_rev,
            theta_max: 2.0,
            fold_max: PI,
            phi_min: -PI,
            phi_max: PI,
            phi_cable_limit: PI,
            phi_rate_max: 2.0,
            theta_rate_max: 2.0,
            motors: p.motors,
            clutch_sensor: false,
            driver: DriverSpec::default(),
        }
    }

    /// Its drives' reductions.
    pub fn transmission(&self) -> crate::Transmission {
        crate::Transmission {
            r_lin: self.r_lin,
            r_rev: self.r_rev,
        }
    }

    /// The θ range in a mode `[rad]`.
    pub fn theta_range(&self, mode: Mode) -> (f64, f64) {
        match mode {
            Mode::Prismatic => (0.0, self.fold_max),
            Mode::Bending => (-self.theta_max, self.theta_max),
        }
    }

    /// Base-motor mass `[kg]`.
    pub fn motor_mass(&self) -> f64 {
        self.mass * self.mass_split[0]
    }

    /// Lower half-link mass `[kg]`.
    pub fn lower_mass(&self) -> f64 {
        self.mass * self.mass_split[1]
    }

    /// Upper half-link mass `[kg]`.
    pub fn upper_mass(&self) -> f64 {
        self.mass * self.mass_split[2]
    }
}

/// The plugins of this project that drive real motors: hot swaps and `--watch` are off for
/// them unless the config's `driver.swaps = true` says otherwise.
pub const HARDWARE_PLUGINS: &[&str] = &["myactuator-can"];

/// A driver plugin name and its own configuration table, passed through untouched.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverSpec {
    /// Plugin name (`sim`, `myactuator-can`, …) or a path to a shared library.
    pub plugin: String,
    /// The plugin's own table.
    pub config: toml::Table,
    /// `driver.swaps`: whether the running driver may be swapped (by request or `--watch`);
    /// `None` = on, except for [`HARDWARE_PLUGINS`].
    pub swaps: Option<bool>,
}

impl Default for DriverSpec {
    fn default() -> Self {
        DriverSpec {
            plugin: "sim".to_string(),
            config: toml::Table::new(),
            swaps: None,
        }
    }
}

impl DriverSpec {
    /// Whether a driver that reports the plugin name `loaded` may be swapped.
    pub fn swaps_allowed(&self, loaded: &str) -> bool {
        self.swaps.unwrap_or(!HARDWARE_PLUGINS.contains(&loaded))
    }

    /// The config table as TOML text, as plugins receive it.
    pub fn config_text(&self) -> String {
        toml::to_string(&self.config).unwrap_or_default()
    }
}

/// Denavit–Hartenberg table, `Tᵢ = Rz(qᵢ)·Tz(dᵢ)·Tx(aᵢ)·Rx(αᵢ)`.
#[derive(Debug, Clone, PartialEq)]
pub struct DhTable {
    /// Offsets along z `[m]`.
    pub d: [f64; 6],
    /// Lengths along x `[m]`.
    pub a: [f64; 6],
    /// Twists about x `[rad]`.
    pub alpha: [f64; 6],
}

impl DhTable {
    /// Universal Robots' standard UR5 table (the conventions' values).
    pub fn ur5() -> Self {
        DhTable {
            d: [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823],
            a: [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0],
            alpha: [PI / 2.0, 0.0, 0.0, PI / 2.0, -PI / 2.0, 0.0],
        }
    }
}

/// A host arm carrying the PBT units on its flange (the PBT wrist on a UR5).
#[derive(Debug, Clone, PartialEq)]
pub struct HostArm {
    /// Kinematic table.
    pub dh: DhTable,
    /// Link masses `[kg]` (Universal Robots' published UR5 values by default).
    pub masses: [f64; 6],
    /// Centres of mass in each DH frame `[m]`.
    pub coms: [[f64; 3]; 6],
    /// Joint ranges `[rad]`.
    pub q_min: [f64; 6],
    /// Joint ranges `[rad]`.
    pub q_max: [f64; 6],
    /// Flange (DH frame 6) to the first unit's `unit_base`.
    pub mount: Isometry3<f64>,
}

impl HostArm {
    /// The UR5 with the conventions' DH table and the unit mounted straight on the flange.
    pub fn ur5() -> Self {
        HostArm {
            dh: DhTable::ur5(),
            masses: [3.7, 8.393, 2.33, 1.219, 1.219, 0.1879],
            coms: [
                [0.0, -0.02561, 0.00193],
                [0.2125, 0.0, 0.11336],
                [0.15, 0.0, 0.0265],
                [0.0, -0.0018, 0.01634],
                [0.0, 0.0018, 0.01634],
                [0.0, 0.0, -0.001159],
            ],
            q_min: [-2.0 * PI; 6],
            q_max: [2.0 * PI; 6],
            mount: Isometry3::identity(),
        }
    }
}

/// The whole arm: units from the base, tool, host, drivers, and the raw launch table.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmSpec {
    /// Arm instance name (used as the IPC namespace by default).
    pub name: String,
    /// Units, base first.
    pub units: Vec<UnitSpec>,
    /// Tool offset along the last unit's local z `[m]`.
    pub tool_offset: f64,
    /// Payload as a point mass at the end effector `[kg]`.
    pub payload: f64,
    /// Host arm, if the units sit on one.
    pub host: Option<HostArm>,
    /// Initial modes (all prismatic unless given).
    pub modes: ModeString,
    /// Initial joint vector `q = [q_host…, φ₁, θ₁, …]`.
    pub q0: Vec<f64>,
    /// Motor catalogue: built-ins plus the config's `[motor_specs]`.
    pub motor_specs: BTreeMap<String, MotorSpec>,
    /// The `[launch]` table, read by the launcher.
    pub launch: toml::Table,
    /// `plugin_dirs`: directories plugins may be loaded from besides the build's own (relative
    /// ones are resolved against the config file's directory).
    pub plugin_dirs: Vec<PathBuf>,
    /// `scene`: the obstacles the arm works among, a reference scene's name (`table`) or a
    /// scene file (relative ones resolved against the config file's directory); the planner
    /// plans around it and the logger draws it. `None`: free space.
    pub scene: Option<String>,
    /// `identified`: dynamics identified per mode string (`pbt identify`'s overlay file, its
    /// path relative to the config); a dynamics built for one of them uses it instead of the
    /// mass model.
    pub identified: Vec<crate::IdentifiedSet>,
    /// The overlay file they came from.
    pub identified_source: Option<PathBuf>,
    /// File it was read from.
    pub source: Option<PathBuf>,
}

impl ArmSpec {
    /// An arm of the given units with every default, no host.
    pub fn from_units(name: &str, units: Vec<UnitSpec>) -> Self {
        let n = units.len();
        let mut motor_specs = BTreeMap::new();
        for name in ["X6-40", "X4-24", "XM430-W350"] {
            if let Some(s) = MotorSpec::builtin(name) {
                motor_specs.insert(name.to_string(), s);
            }
        }
        let modes = ModeString::all(Mode::Prismatic, n.max(1)).unwrap_or_else(|_| {
            ModeString::all(Mode::Prismatic, 1).expect("one unit is a valid mode string")
        });
        ArmSpec {
            name: name.to_string(),
            q0: vec![0.0; 2 * n],
            units,
            tool_offset: 0.0,
            payload: 0.0,
            host: None,
            modes,
            motor_specs,
            launch: toml::Table::new(),
            plugin_dirs: Vec::new(),
            scene: None,
            identified: Vec::new(),
            identified_source: None,
            source: None,
        }
    }

    /// This arm with the mass model of `truth`, another config of the same arm (same units,
    /// geometry and host): its units' masses, splits and radii, payload, host link masses,
    /// identified parameters, and its `sim` drivers' settings (friction, noise). A simulated
    /// world can so run an arm that differs from the one every other process models.
    pub fn with_masses_of(&self, truth: &ArmSpec) -> Result<ArmSpec, String> {
        if truth.units.len() != self.units.len() {
            return Err(format!(
                "{} units, the arm has {}",
                truth.units.len(),
                self.units.len()
            ));
        }
        let mut out = self.clone();
        for (i, (u, t)) in out.units.iter_mut().zip(&truth.units).enumerate() {
            if (u.l - t.l).abs() > 1e-12 || (u.t - t.t).abs() > 1e-12 {
                return Err(format!(
                    "unit {}: l {} and t {} differ from the arm's {} and {} (only masses may)",
                    i + 1,
                    t.l,
                    t.t,
                    u.l,
                    u.t
                ));
            }
            u.mass = t.mass;
            u.mass_split = t.mass_split;
            u.radius = t.radius;
            if u.driver.plugin == "sim" && t.driver.plugin == "sim" {
                u.driver.config = t.driver.config.clone();
            }
        }
        match (&mut out.host, &truth.host) {
            (Some(h), Some(t)) => {
                if h.dh != t.dh || h.mount != t.mount {
                    return Err("the host arm's kinematics differ from the arm's".into());
                }
                h.masses = t.masses;
                h.coms = t.coms;
            }
            (None, None) => {}
            _ => return Err("one has a host arm, the other not".into()),
        }
        if (out.tool_offset - truth.tool_offset).abs() > 1e-12 {
            return Err(format!(
                "tool_offset {} differs from the arm's {}",
                truth.tool_offset, out.tool_offset
            ));
        }
        out.payload = truth.payload;
        out.identified = truth.identified.clone();
        out.identified_source = truth.identified_source.clone();
        Ok(out)
    }

    /// The paper's two-module arm: a large unit at the base, a medium unit above.
    pub fn demo_two_units() -> Self {
        Self::from_units(
            "two_module_arm",
            vec![
                UnitSpec::from_size(Size::Large),
                UnitSpec::from_size(Size::Medium),
            ],
        )
    }

    /// Number of PBT units.
    pub fn n_units(&self) -> usize {
        self.units.len()
    }

    /// Joints of the host arm (0 without one).
    pub fn host_dof(&self) -> usize {
        if self.host.is_some() {
            6
        } else {
            0
        }
    }

    /// Length of the joint vector q.
    pub fn dof(&self) -> usize {
        self.host_dof() + 2 * self.units.len()
    }

    /// Index of φ of unit `i` (0-based) in q.
    pub fn phi_index(&self, i: usize) -> usize {
        self.host_dof() + 2 * i
    }

    /// Index of θ of unit `i` (0-based) in q.
    pub fn theta_index(&self, i: usize) -> usize {
        self.host_dof() + 2 * i + 1
    }

    /// Lower and upper bound of every joint for a mode string.
    pub fn joint_ranges(&self, modes: &ModeString) -> (Vec<f64>, Vec<f64>) {
        let mut lo = Vec::with_capacity(self.dof());
        let mut hi = Vec::with_capacity(self.dof());
        if let Some(h) = &self.host {
            lo.extend_from_slice(&h.q_min);
            hi.extend_from_slice(&h.q_max);
        }
        for (u, m) in self.units.iter().zip(modes.modes()) {
            lo.push(u.phi_min);
            hi.push(u.phi_max);
            let (a, b) = u.theta_range(*m);
            lo.push(a);
            hi.push(b);
        }
        (lo, hi)
    }

    /// Looks up a motor model in the catalogue.
    pub fn motor_spec(&self, model: &str) -> Option<&MotorSpec> {
        self.motor_specs.get(model)
    }
}

/// Builds an isometry from a translation and roll-pitch-yaw (URDF order: `Rz(yaw)·Ry(pitch)·Rx(roll)`).
pub fn isometry_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}
