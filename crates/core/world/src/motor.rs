//! One simulated motor at its output shaft: its internal position/velocity/torque loops, current
//! limit, encoder, a thermal model and optional noise.

use pbt_model::sampling::SplitMix64;
use pbt_model::{fault, MotorSpec};

use crate::settings::{MotorSettings, Noise};

/// Over-temperature threshold `[°C]`.
pub const MAX_TEMPERATURE_C: f64 = 80.0;
const AMBIENT_C: f64 = 25.0;

/// What a motor's internal loop follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MotorMode {
    /// Unpowered: no torque.
    #[default]
    Off,
    /// Track the position with the velocity and torque as feed-forward.
    Position,
    /// Track the velocity with the torque as feed-forward.
    Velocity,
    /// Apply the torque.
    Torque,
}

/// One motor's setpoint (output shaft; the same fields as a driver's motor command).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    /// The loop.
    pub mode: MotorMode,
    /// Position `[rad]`.
    pub position_rad: f64,
    /// Velocity setpoint or feed-forward `[rad/s]`.
    pub velocity_rad_s: f64,
    /// Torque setpoint or feed-forward `[N·m]`.
    pub torque_nm: f64,
    /// Speed limit while moving to a position `[rad/s]`; 0 = none.
    pub max_velocity_rad_s: f64,
    /// Torque limit `[N·m]`; 0 = the motor's own.
    pub max_torque_nm: f64,
}

/// What a motor reports: quantized by its encoder, with noise.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reading {
    /// Output angle `[rad]`.
    pub position_rad: f64,
    /// Output velocity `[rad/s]`.
    pub velocity_rad_s: f64,
    /// Output torque `[N·m]`.
    pub torque_nm: f64,
    /// Phase current `[A]`.
    pub current_a: f64,
    /// Temperature `[°C]`.
    pub temperature_c: f64,
    /// [`fault`] bits (over-temperature).
    pub fault_flags: u32,
    /// Powered and following its setpoint.
    pub enabled: bool,
}

/// A motor at its output shaft.
#[derive(Debug, Clone)]
pub struct MotorSim {
    /// Torque constant `[N·m/A]`.
    pub kt: f64,
    /// Current limit `[A]`.
    pub max_current_a: f64,
    /// Position gain `[N·m/rad]`.
    pub kp: f64,
    /// Damping gain `[N·m·s/rad]`.
    pub kd: f64,
    /// Velocity-loop gain `[N·m·s/rad]`.
    pub kv: f64,
    /// Rotor inertia at the output `[kg·m²]`.
    pub inertia: f64,
    /// Viscous friction at the output `[N·m·s/rad]`.
    pub friction: f64,
    /// Encoder step at the output `[rad]`.
    pub resolution_rad: f64,
    /// Output angle `[rad]` (true).
    pub position: f64,
    /// Output velocity `[rad/s]` (true).
    pub velocity: f64,
    /// Torque applied in the last substep `[N·m]`.
    pub torque: f64,
    /// Temperature `[°C]`.
    pub temperature: f64,
    /// The setpoint it follows.
    pub command: Setpoint,
    /// True when the current limit cut the torque in the last substep.
    pub saturated: bool,
    /// Sum and count of the loop torques since [`MotorSim::begin_step`]: a reading reports
    /// their mean, as a drive reports its current averaged over the control period (the
    /// last substep's alone is biased: after each setpoint step the error, and with it the
    /// torque, falls while the motor catches up, by an amount that grows with the speed).
    torque_sum: f64,
    torque_n: u32,
    heat_per_a2: f64,
    cooling_s: f64,
}

impl MotorSim {
    /// A motor from its ratings and the simulator's settings.
    pub fn new(spec: &MotorSpec, s: &MotorSettings) -> Self {
        let kt = if spec.torque_constant_nm_per_a > 0.0 {
            spec.torque_constant_nm_per_a
        } else {
            1.0
        };
        let peak = if spec.peak_torque_nm > 0.0 {
            spec.peak_torque_nm
        } else {
            10.0
        };
        let kp = s.kp_nm_per_rad.unwrap_or(peak / 0.05);
        let kd = s
            .kd_nm_s_per_rad
            .unwrap_or(2.0 * (kp * s.rotor_inertia_kgm2).sqrt());
        let counts = (1u64 << s.encoder_bits.min(40)) as f64 * spec.gear_ratio.max(1.0);
        // Rated current heats the winding to about 60 °C at equilibrium.
        let rated_a = (spec.rated_torque_nm / kt).max(0.1);
        Self {
            kt,
            max_current_a: peak / kt,
            kp,
            kd,
            kv: kd * 4.0,
            inertia: s.rotor_inertia_kgm2,
            friction: s.friction_nm_s_per_rad,
            resolution_rad: std::f64::consts::TAU / counts,
            position: 0.0,
            velocity: 0.0,
            torque: 0.0,
            temperature: AMBIENT_C,
            command: Setpoint::default(),
            saturated: false,
            torque_sum: 0.0,
            torque_n: 0,
            heat_per_a2: (60.0 - AMBIENT_C) / (rated_a * rated_a) / s.thermal_time_constant_s,
            cooling_s: s.thermal_time_constant_s,
        }
    }

    /// Holds the present position (position mode, no feed-forward).
    pub fn hold_here(&mut self) {
        self.command = Setpoint {
            mode: MotorMode::Position,
            position_rad: self.position,
            ..Setpoint::default()
        };
    }

    /// The torque the internal loops ask for now, limited by the current limit (and the
    /// setpoint's own torque limit).
    pub fn loop_torque(&mut self) -> f64 {
        let c = &self.command;
        let finite_or_zero = |x: f64| if x.is_finite() { x } else { 0.0 };
        let ff = finite_or_zero(c.torque_nm);
        let v_sp = finite_or_zero(c.velocity_rad_s);
        let raw = match c.mode {
            MotorMode::Position if c.position_rad.is_finite() => {
                let mut v_ref = v_sp;
                let mut err = c.position_rad - self.position;
                if c.max_velocity_rad_s > 0.0 {
                    // Approach at no more than the speed limit.
                    let max_err = c.max_velocity_rad_s * self.kd / self.kp.max(1e-9);
                    err = err.clamp(-max_err.max(1e-6), max_err.max(1e-6));
                    v_ref = v_ref.clamp(-c.max_velocity_rad_s, c.max_velocity_rad_s);
                }
                self.kp * err + self.kd * (v_ref - self.velocity) + ff
            }
            MotorMode::Velocity => self.kv * (v_sp - self.velocity) + ff,
            MotorMode::Torque => ff,
            _ => 0.0,
        };
        let mut limit = self.max_current_a * self.kt;
        if c.max_torque_nm > 0.0 && c.max_torque_nm.is_finite() {
            limit = limit.min(c.max_torque_nm);
        }
        let t = raw.clamp(-limit, limit);
        self.saturated = (raw - t).abs() > 1e-9;
        self.torque = t;
        self.torque_sum += t;
        self.torque_n += 1;
        t
    }

    /// Starts a new reporting period (a world step): the next reading averages the loop
    /// torques from here.
    pub fn begin_step(&mut self) {
        self.torque_sum = 0.0;
        self.torque_n = 0;
    }

    /// The loop torque averaged since [`MotorSim::begin_step`] (the last one when no loop ran).
    pub fn mean_torque(&self) -> f64 {
        if self.torque_n == 0 {
            self.torque
        } else {
            self.torque_sum / f64::from(self.torque_n)
        }
    }

    /// Advances the thermal model by `h` `[s]`.
    pub fn heat(&mut self, h: f64) {
        let i = self.torque / self.kt;
        self.temperature +=
            h * (self.heat_per_a2 * i * i - (self.temperature - AMBIENT_C) / self.cooling_s);
    }

    /// Advances a rotor that no joint holds (a drive the clutch has decoupled) by `h` `[s]`
    /// under the torque of the last [`MotorSim::loop_torque`].
    pub fn spin_free(&mut self, h: f64) {
        let a = (self.torque - self.friction * self.velocity) / self.inertia.max(1e-6);
        self.velocity += h * a;
        self.position += h * self.velocity;
    }

    /// What the motor reports: quantized by the encoder, with noise.
    pub fn reading(&self, noise: &Noise, rng: &mut SplitMix64) -> Reading {
        let q = (self.position / self.resolution_rad).round() * self.resolution_rad;
        let mut fault_flags = 0;
        if self.temperature > MAX_TEMPERATURE_C {
            fault_flags |= fault::OVER_TEMPERATURE;
        }
        Reading {
            position_rad: q + noise.position_rad * rng.gaussian(),
            velocity_rad_s: self.velocity + noise.velocity_rad_s * rng.gaussian(),
            torque_nm: self.mean_torque(),
            current_a: self.mean_torque() / self.kt + noise.current_a * rng.gaussian(),
            temperature_c: self.temperature,
            fault_flags,
            enabled: self.command.mode != MotorMode::Off,
        }
    }
}
