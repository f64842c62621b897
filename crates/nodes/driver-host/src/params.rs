//! What the host knows about its module: from the arm config to limits, ratios, the motor
//! layout and the `[pbt.module]` table given to the plugin.

use pbt_model::{ArmSpec, Mode, MotorRef};
use pbt_plugin_sdk::{ModuleDescription, MotorDescription, MotorRole, MAX_MOTORS};

use crate::error::HostError;

/// The module's ratios, limits and motor layout (ABI order: base, linear…, bending…).
#[derive(Debug, Clone, PartialEq)]
pub struct ModuleParams {
    /// Module number k, 1-based.
    pub module: usize,
    /// `α = r_lin θ/2` on the linear drive.
    pub r_lin: f64,
    /// `α = r_rev θ` on the bending drive.
    pub r_rev: f64,
    /// φ range `[rad]`.
    pub phi_range: (f64, f64),
    /// θ range in P `[rad]`.
    pub theta_range_p: (f64, f64),
    /// θ range in B `[rad]`.
    pub theta_range_b: (f64, f64),
    /// |φ̇| limit `[rad/s]`.
    pub phi_rate_max: f64,
    /// |θ̇| limit `[rad/s]`.
    pub theta_rate_max: f64,
    /// |τ_φ| limit `[N·m]` (the base motor's peak).
    pub phi_torque_max: f64,
    /// |τ_θ| limit in P `[N·m]` (the linear motors' peaks through r_lin).
    pub theta_torque_max_p: f64,
    /// |τ_θ| limit in B `[N·m]` (the bending motors' peaks through r_rev).
    pub theta_torque_max_b: f64,
    /// Index of the base motor.
    pub base: usize,
    /// Indices of the linear drive's motors.
    pub linear: Vec<usize>,
    /// Indices of the bending drive's motors.
    pub bending: Vec<usize>,
    /// Peak torque per motor `[N·m]`.
    pub motor_peak_nm: Vec<f64>,
    /// Initial mode.
    pub mode0: Mode,
    /// What the plugin is told (`[pbt.module]`).
    pub description: ModuleDescription,
    /// The plugin name or path from the config.
    pub plugin: String,
    /// The plugin's own config table as TOML text.
    pub plugin_config: String,
    /// The clutch has a sensor: only a sensed clutch state counts (`clutch_sensor`).
    pub clutch_sensor: bool,
    /// Whether the driver may be swapped (`driver.swaps`; see [`pbt_model::DriverSpec`]).
    pub swaps: Option<bool>,
}

impl ModuleParams {
    /// The parameters of module `k` (1-based) of `arm`.
    pub fn new(arm: &ArmSpec, k: usize) -> Result<Self, HostError> {
        let n = arm.n_units();
        let Some(u) = k.checked_sub(1).and_then(|i| arm.units.get(i)) else {
            return Err(HostError::NoSuchModule {
                module: k,
                units: n,
            });
        };
        let mut motors = Vec::new();
        let mut describe = |role, r: &MotorRef| -> Result<f64, HostError> {
            let spec = arm
                .motor_spec(&r.model)
                .ok_or_else(|| HostError::UnknownMotor {
                    module: k,
                    model: r.model.clone(),
                })?;
            motors.push(MotorDescription {
                role,
                model: r.model.clone(),
                gear_ratio: spec.gear_ratio,
                rated_torque_nm: spec.rated_torque_nm,
                peak_torque_nm: spec.peak_torque_nm,
                rated_speed_rad_s: spec.rated_speed_rad_s(),
                torque_constant_nm_per_a: spec.torque_constant_nm_per_a,
                bus: r.bus.clone(),
                id: r.id,
            });
            Ok(spec.peak_torque_nm)
        };
        let mut peaks = vec![describe(MotorRole::Base, &u.motors.base)?];
        for r in &u.motors.linear {
            peaks.push(describe(MotorRole::Linear, r)?);
        }
        for r in &u.motors.bending {
            peaks.push(describe(MotorRole::Bending, r)?);
        }
        let (n_lin, n_bend) = (u.motors.linear.len(), u.motors.bending.len());
        if peaks.len() > MAX_MOTORS || n_lin == 0 || n_bend == 0 {
            return Err(HostError::MotorLayout {
                module: k,
                reason: format!(
                    "1 base, {n_lin} linear, {n_bend} bending motors: need ≥1 of each, at most {MAX_MOTORS} in all"
                ),
            });
        }
        let linear: Vec<usize> = (1..=n_lin).collect();
        let bending: Vec<usize> = (1 + n_lin..1 + n_lin + n_bend).collect();
        let mode0 = arm.modes.get(k - 1).unwrap_or(Mode::Prismatic);
        let phi0 = arm.q0.get(arm.phi_index(k - 1)).copied().unwrap_or(0.0);
        let theta0 = arm.q0.get(arm.theta_index(k - 1)).copied().unwrap_or(0.0);
        // The mass this unit carries at its end: the units above and the payload.
        let load: f64 = arm.units[k..].iter().map(|u| u.mass).sum::<f64>() + arm.payload;
        let sum = |ix: &[usize]| ix.iter().map(|&i| peaks[i]).sum::<f64>();
        let tr = u.transmission();
        let description = ModuleDescription {
            index: k as u32,
            l: u.l,
            t: u.t,
            mass: u.mass,
            mass_split: u.mass_split,
            radius: u.radius,
            r_lin: u.r_lin,
            r_rev: u.r_rev,
            theta_max: u.theta_max,
            fold_max: u.fold_max,
            load_kg: load,
            phi0,
            theta0,
            mode0: u32::from(mode0 == Mode::Bending),
            motors,
            world_socket: None,
            rate_hz: None,
        };
        Ok(Self {
            module: k,
            r_lin: u.r_lin,
            r_rev: u.r_rev,
            phi_range: (u.phi_min, u.phi_max),
            theta_range_p: u.theta_range(Mode::Prismatic),
            theta_range_b: u.theta_range(Mode::Bending),
            phi_rate_max: u.phi_rate_max,
            theta_rate_max: u.theta_rate_max,
            phi_torque_max: peaks[0],
            theta_torque_max_p: tr.joint_torque(Mode::Prismatic, sum(&linear)),
            theta_torque_max_b: tr.joint_torque(Mode::Bending, sum(&bending)),
            base: 0,
            linear,
            bending,
            motor_peak_nm: peaks,
            mode0,
            description,
            plugin: u.driver.plugin.clone(),
            plugin_config: u.driver.config_text(),
            swaps: u.driver.swaps,
            clutch_sensor: u.clutch_sensor,
        })
    }

    /// Its drives' reductions.
    pub fn transmission(&self) -> pbt_model::Transmission {
        pbt_model::Transmission {
            r_lin: self.r_lin,
            r_rev: self.r_rev,
        }
    }

    /// Motors in use.
    pub fn n_motors(&self) -> usize {
        self.motor_peak_nm.len()
    }

    /// The θ range in `mode`.
    pub fn theta_range(&self, mode: Mode) -> (f64, f64) {
        match mode {
            Mode::Prismatic => self.theta_range_p,
            Mode::Bending => self.theta_range_b,
        }
    }

    /// The |τ_θ| limit in `mode`.
    pub fn theta_torque_max(&self, mode: Mode) -> f64 {
        match mode {
            Mode::Prismatic => self.theta_torque_max_p,
            Mode::Bending => self.theta_torque_max_b,
        }
    }

    /// The drive that moves θ in `mode` and its ratio α/θ.
    pub fn drive(&self, mode: Mode) -> (&[usize], f64) {
        let ratio = self.transmission().theta_ratio(mode);
        match mode {
            Mode::Prismatic => (&self.linear, ratio),
            Mode::Bending => (&self.bending, ratio),
        }
    }

    /// The config text the plugin gets: its own table plus `[pbt.module]`.
    pub fn config_text(&self) -> String {
        format!(
            "{}\n{}",
            self.plugin_config,
            self.description.to_config_text()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_unit_of_the_demo_arm() {
        let arm = ArmSpec::demo_two_units();
        let p = ModuleParams::new(&arm, 1).unwrap();
        assert_eq!(p.n_motors(), 5);
        assert_eq!(p.linear, vec![1, 2]);
        assert_eq!(p.bending, vec![3, 4]);
        // Two X6-40 (40 N·m peak) through r_lin = 3: 2·40·1.5 = 120 N·m at θ.
        assert!((p.theta_torque_max_p - 120.0).abs() < 1e-9);
        assert!((p.description.load_kg - 2.2).abs() < 1e-9);
        let m = ModuleParams::new(&arm, 2).unwrap();
        assert_eq!(m.n_motors(), 3);
        assert!(ModuleParams::new(&arm, 3).is_err());
        let text = p.config_text();
        let c = pbt_plugin_sdk::Config::parse(&text).unwrap();
        assert_eq!(c.module().unwrap(), p.description);
    }

    /// The host's ratios and θ torque limits agree with the dynamics library's motor map (two
    /// layers that read the same `pbt_model::Transmission`; the dynamics is the reference).
    #[test]
    fn drive_limits_agree_with_the_dynamics_motor_map() {
        use pbt_model::ModeString;
        let arm = ArmSpec::demo_two_units();
        let map = pbt_dynamics::MotorMap::new(&arm).unwrap();
        for modes in ["PP", "PB", "BP", "BB"] {
            let modes: ModeString = modes.parse().unwrap();
            for k in 1..=arm.n_units() {
                let p = ModuleParams::new(&arm, k).unwrap();
                let mode = modes.get(k - 1).unwrap();
                // Every motor of the arm at its peak: the unit's θ row is the drive's limit.
                let peaks: Vec<f64> = map.motors().iter().map(|m| m.peak_torque_nm).collect();
                let tau = map.joint_torques(&modes, &peaks).unwrap();
                let theta = arm.theta_index(k - 1);
                assert!(
                    (tau[theta] - p.theta_torque_max(mode)).abs() < 1e-9,
                    "module {k} in {modes}: {} vs {}",
                    tau[theta],
                    p.theta_torque_max(mode)
                );
                // A θ of 0.3 rad turns the active drive's motors by ratio · 0.3.
                let mut q = arm.q0.clone();
                q[theta] = 0.3;
                let angles = map.motor_angles(&modes, &q).unwrap();
                let (drive, ratio) = p.drive(mode);
                let first = map
                    .motors()
                    .iter()
                    .position(|m| m.unit == k)
                    .expect("the unit's motors");
                for &i in drive {
                    let a = angles[first + i].expect("an active drive has an angle");
                    assert!((a - ratio * 0.3).abs() < 1e-12, "module {k} motor {i}");
                }
            }
        }
    }
}
