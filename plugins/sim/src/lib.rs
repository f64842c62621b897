//! The default driver plugin: a simulated PBT module.
//!
//! - Motors with their internal loops (position: PD + feed-forward, velocity: P + feed-forward,
//!   torque), a current limit (peak torque / torque constant, and the command's own limit),
//!   an encoder (14 bits per motor turn times the gear ratio by default), a thermal model
//!   (over-temperature fault above 80 °C) and optional Gaussian noise.
//! - The electromagnetic clutch: engages only at |θ| ≤ `clutch_tolerance_rad` with the scissor
//!   at rest, releases only when engaged; switching takes `clutch_time_s` with θ locked.
//! - The module's physics with `pbt-dynamics`: the unit on a fixed, upright base with the mass
//!   the config says it carries (`load_kg`) at its end, in P or B mode; in P the linear drive
//!   turns with the scissor (`α = r_lin θ/2`) and the bending motors spin free, in B the other
//!   way round (`α = r_rev θ`). Rotor inertias add to the joint's, friction is viscous.
//! - Deterministic for a seed: time comes only from the host's `period_ns`, noise from
//!   SplitMix64.
//!
//! Limitation: each module is simulated alone on a fixed base; the other modules act only as
//! the constant load at its end (their motion does not move this base).
#![deny(missing_docs)]

mod motor;
mod settings;

use pbt_dynamics::Dynamics;
use pbt_model::{ArmSpec, Mode, Size, UnitSpec};
use pbt_plugin_sdk::{
    clutch, clutch_request, fault, motor_mode, Commands, Config, CycleTime, Driver, DriverError,
    Feedback, HandOver, ModuleDescription, MotorRole, MAX_MOTORS,
};

pub use motor::MotorSim;
pub use settings::{MotorSettings, Noise, Settings};

/// The project's reproducible generator (`shared/CONVENTIONS.md`), for the sensor noise.
pub use pbt_model::sampling::SplitMix64;

#[derive(Debug, Clone, Copy, PartialEq)]
enum ClutchState {
    Released,
    Engaged,
    Moving { engage: bool, left_s: f64 },
}

impl ClutchState {
    fn code(self) -> u32 {
        match self {
            Self::Released => clutch::RELEASED,
            Self::Engaged => clutch::ENGAGED,
            Self::Moving { .. } => clutch::MOVING,
        }
    }
}

/// The simulated module.
pub struct SimDriver {
    settings: Settings,
    desc: ModuleDescription,
    dyn_p: Dynamics,
    dyn_b: Dynamics,
    motors: Vec<MotorSim>,
    base: usize,
    linear: Vec<usize>,
    bending: Vec<usize>,
    /// [φ, θ].
    q: [f64; 2],
    qd: [f64; 2],
    clutch: ClutchState,
    rng: SplitMix64,
    fault_flags: u32,
    fault_text: String,
    time_s: f64,
}

fn unit_of(d: &ModuleDescription) -> UnitSpec {
    let mut u = UnitSpec::from_size(Size::Large);
    u.l = d.l;
    u.t = d.t;
    u.mass = d.mass;
    u.mass_split = d.mass_split;
    u.radius = d.radius;
    u.r_lin = d.r_lin;
    u.r_rev = d.r_rev;
    u.theta_max = d.theta_max;
    u.fold_max = d.fold_max;
    u
}

fn dynamics(d: &ModuleDescription, mode: &str) -> Result<Dynamics, DriverError> {
    let mut spec = ArmSpec::from_units(&format!("module-{}", d.index), vec![unit_of(d)]);
    spec.payload = d.load_kg.max(0.0);
    let modes = mode
        .parse()
        .map_err(|e| DriverError::config(format!("mode {mode}: {e}")))?;
    Dynamics::new(&spec, &modes).map_err(|e| DriverError::config(format!("dynamics: {e}")))
}

impl SimDriver {
    /// True θ `[rad]`.
    pub fn theta(&self) -> f64 {
        self.q[1]
    }

    /// True φ `[rad]`.
    pub fn phi(&self) -> f64 {
        self.q[0]
    }

    /// Simulated time `[s]`.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    fn ratio(&self, mode: Mode) -> f64 {
        self.desc.transmission().theta_ratio(mode)
    }

    /// Motors turning with θ now, and their ratio α/θ.
    fn coupled(&self) -> (&[usize], f64) {
        match self.clutch {
            ClutchState::Engaged => (&self.bending, self.ratio(Mode::Bending)),
            _ => (&self.linear, self.ratio(Mode::Prismatic)),
        }
    }

    fn is_coupled(&self, i: usize) -> bool {
        i == self.base
            || match self.clutch {
                ClutchState::Engaged => self.bending.contains(&i),
                ClutchState::Released => self.linear.contains(&i),
                ClutchState::Moving { .. } => self.linear.contains(&i) || self.bending.contains(&i),
            }
    }

    fn theta_range(&self) -> (f64, f64) {
        match self.clutch {
            ClutchState::Engaged => (-self.desc.theta_max, self.desc.theta_max),
            _ => (0.0, self.desc.fold_max),
        }
    }

    /// Puts the coupled motors where the joints say.
    fn sync_coupled(&mut self) {
        let (phi, theta, dphi, dtheta) = (self.q[0], self.q[1], self.qd[0], self.qd[1]);
        let (lin_k, rev_k) = (self.ratio(Mode::Prismatic), self.ratio(Mode::Bending));
        let base = self.base;
        self.motors[base].position = phi;
        self.motors[base].velocity = dphi;
        let couple = |m: &mut MotorSim, k: f64| {
            m.position = k * theta;
            m.velocity = k * dtheta;
        };
        match self.clutch {
            ClutchState::Engaged => {
                for &i in &self.bending {
                    couple(&mut self.motors[i], rev_k);
                }
            }
            ClutchState::Released => {
                for &i in &self.linear {
                    couple(&mut self.motors[i], lin_k);
                }
            }
            ClutchState::Moving { .. } => {
                for &i in &self.linear {
                    couple(&mut self.motors[i], lin_k);
                }
                for &i in &self.bending {
                    couple(&mut self.motors[i], rev_k);
                }
            }
        }
    }

    fn substep(&mut self, h: f64) -> Result<(), DriverError> {
        let torques: Vec<f64> = self.motors.iter_mut().map(MotorSim::loop_torque).collect();
        let locked = matches!(self.clutch, ClutchState::Moving { .. });
        let (coupled, k) = self.coupled();
        let coupled = coupled.to_vec();
        let b = &self.motors[self.base];
        let mut tau = [
            torques[self.base] - b.friction * self.qd[0],
            -self.settings.joint_friction_nm_s_per_rad * self.qd[1],
        ];
        let mut j_add = [b.inertia, 0.0];
        for &i in &coupled {
            let m = &self.motors[i];
            tau[1] += k * (torques[i] - m.friction * k * self.qd[1]);
            j_add[1] += k * k * m.inertia;
        }
        let dynamics = if self.clutch == ClutchState::Engaged {
            &self.dyn_b
        } else {
            &self.dyn_p
        };
        let mut m = [0.0; 4];
        let mut bias = [0.0; 2];
        let err = |e: pbt_dynamics::DynamicsError| DriverError::hardware(format!("physics: {e}"));
        dynamics.mass_matrix_into(&self.q, &mut m).map_err(err)?;
        dynamics
            .inverse_dynamics_into(&self.q, &self.qd, &[0.0, 0.0], &mut bias)
            .map_err(err)?;
        m[0] += j_add[0];
        m[3] += j_add[1];
        let r = [tau[0] - bias[0], tau[1] - bias[1]];
        let qdd = if locked {
            [r[0] / m[0], 0.0]
        } else {
            let det = m[0] * m[3] - m[1] * m[2];
            [
                (m[3] * r[0] - m[1] * r[1]) / det,
                (m[0] * r[1] - m[2] * r[0]) / det,
            ]
        };
        if !(qdd[0].is_finite() && qdd[1].is_finite()) {
            return Err(DriverError::hardware(format!(
                "physics diverged at q = {:?}, q̇ = {:?}",
                self.q, self.qd
            )));
        }
        for ((q, qd), a) in self.q.iter_mut().zip(self.qd.iter_mut()).zip(qdd) {
            *qd += h * a;
            *q += h * *qd;
        }
        if locked {
            self.qd[1] = 0.0;
        }
        let (lo, hi) = self.theta_range();
        self.fault_flags &= !fault::JOINT_LIMIT;
        if self.q[1] < lo || self.q[1] > hi {
            self.q[1] = self.q[1].clamp(lo, hi);
            self.qd[1] = 0.0;
            self.fault_flags |= fault::JOINT_LIMIT;
        }
        // Free rotors.
        for (i, t) in torques.iter().enumerate() {
            if self.is_coupled(i) {
                continue;
            }
            let mo = &mut self.motors[i];
            let a = (t - mo.friction * mo.velocity) / mo.inertia.max(1e-6);
            mo.velocity += h * a;
            mo.position += h * mo.velocity;
        }
        self.sync_coupled();
        for mo in &mut self.motors {
            mo.heat(h);
        }
        if let ClutchState::Moving { engage, left_s } = self.clutch {
            let left = left_s - h;
            self.clutch = if left > 0.0 {
                ClutchState::Moving {
                    engage,
                    left_s: left,
                }
            } else if engage {
                ClutchState::Engaged
            } else {
                ClutchState::Released
            };
        }
        self.time_s += h;
        Ok(())
    }

    fn clutch_request(&mut self, request: u32) {
        let tol = self.settings.clutch_tolerance_rad;
        let at_zero = self.q[1].abs() <= tol;
        let at_rest = self.qd[1].abs() <= 10.0 * tol;
        let refuse = |s: &mut Self, why: String| {
            s.fault_flags |= fault::CLUTCH;
            s.fault_text = why;
        };
        match (request, self.clutch) {
            (clutch_request::ENGAGE, ClutchState::Released) => {
                if at_zero && at_rest {
                    self.q[1] = 0.0;
                    self.qd[1] = 0.0;
                    self.clutch = ClutchState::Moving {
                        engage: true,
                        left_s: self.settings.clutch_time_s,
                    };
                    self.fault_flags &= !fault::CLUTCH;
                    self.fault_text.clear();
                } else {
                    refuse(
                        self,
                        format!(
                            "clutch cannot engage at θ={:.3} rad, θ̇={:.3} rad/s",
                            self.q[1], self.qd[1]
                        ),
                    );
                }
            }
            (clutch_request::RELEASE, ClutchState::Engaged) => {
                if at_zero {
                    self.q[1] = 0.0;
                    self.qd[1] = 0.0;
                    self.clutch = ClutchState::Moving {
                        engage: false,
                        left_s: self.settings.clutch_time_s,
                    };
                    self.fault_flags &= !fault::CLUTCH;
                    self.fault_text.clear();
                } else {
                    refuse(
                        self,
                        format!("clutch cannot release at θ={:.3} rad", self.q[1]),
                    );
                }
            }
            _ => {}
        }
    }
}

impl Driver for SimDriver {
    fn configure(config: &Config) -> Result<Self, DriverError> {
        let settings: Settings = config.settings()?;
        let desc = config.module()?;
        if desc.motors.is_empty() || desc.motors.len() > MAX_MOTORS {
            return Err(DriverError::config(format!(
                "{} motors; 1 to {MAX_MOTORS} supported",
                desc.motors.len()
            )));
        }
        let base: Vec<usize> = desc.motors_of(MotorRole::Base).map(|(i, _)| i).collect();
        let linear: Vec<usize> = desc.motors_of(MotorRole::Linear).map(|(i, _)| i).collect();
        let bending: Vec<usize> = desc.motors_of(MotorRole::Bending).map(|(i, _)| i).collect();
        if base.len() != 1 || linear.is_empty() || bending.is_empty() {
            return Err(DriverError::config(format!(
                "a PBT module needs 1 base, ≥1 linear and ≥1 bending motor; got {} / {} / {}",
                base.len(),
                linear.len(),
                bending.len()
            )));
        }
        if !(1..=1000).contains(&settings.substeps) {
            return Err(DriverError::config(format!(
                "substeps must be 1 to 1000, got {}",
                settings.substeps
            )));
        }
        if desc.l <= 0.0 || desc.r_lin <= 0.0 || desc.r_rev <= 0.0 {
            return Err(DriverError::config(
                "l, r_lin and r_rev must be positive".to_string(),
            ));
        }
        let motors = desc
            .motors
            .iter()
            .map(|d| MotorSim::new(d, &settings.motor))
            .collect();
        let clutch = if desc.mode0 == 1 {
            ClutchState::Engaged
        } else {
            ClutchState::Released
        };
        let mut sim = Self {
            dyn_p: dynamics(&desc, "P")?,
            dyn_b: dynamics(&desc, "B")?,
            rng: SplitMix64::new(settings.seed),
            settings,
            motors,
            base: base[0],
            linear,
            bending,
            q: [desc.phi0, desc.theta0],
            qd: [0.0, 0.0],
            clutch,
            desc,
            fault_flags: 0,
            fault_text: String::new(),
            time_s: 0.0,
        };
        let (lo, hi) = sim.theta_range();
        sim.q[1] = sim.q[1].clamp(lo, hi);
        sim.sync_coupled();
        // Start holding where it is.
        for m in &mut sim.motors {
            m.command.mode = motor_mode::POSITION;
            m.command.position_rad = m.position;
        }
        Ok(sim)
    }

    fn takeover(&mut self, h: &HandOver) -> Result<(), DriverError> {
        let fb = h.feedback.motors();
        if fb.len() != self.motors.len() {
            return Err(DriverError::other(format!(
                "hand-over has {} motors, this module {}",
                fb.len(),
                self.motors.len()
            )));
        }
        self.clutch = match h.clutch {
            clutch::ENGAGED => ClutchState::Engaged,
            clutch::MOVING => ClutchState::Moving {
                engage: h.mode == 0,
                left_s: self.settings.clutch_time_s,
            },
            _ => ClutchState::Released,
        };
        for (m, f) in self.motors.iter_mut().zip(fb) {
            m.position = f.position_rad;
            m.velocity = f.velocity_rad_s;
            m.temperature = f64::from(f.temperature_c);
        }
        let (drive, k) = self.coupled();
        let n = drive.len() as f64;
        let theta = drive.iter().map(|&i| fb[i].position_rad).sum::<f64>() / n / k;
        let dtheta = drive.iter().map(|&i| fb[i].velocity_rad_s).sum::<f64>() / n / k;
        self.q = [fb[self.base].position_rad, theta];
        self.qd = [fb[self.base].velocity_rad_s, dtheta];
        if h.commands.n_motors as usize == self.motors.len() {
            for (m, c) in self.motors.iter_mut().zip(h.commands.motors()) {
                m.command = *c;
            }
        }
        self.sync_coupled();
        Ok(())
    }

    fn read(&mut self, time: &CycleTime, out: &mut Feedback) -> Result<(), DriverError> {
        let period_s = (time.period_ns.min(1_000_000_000) as f64) * 1e-9;
        if period_s > 0.0 {
            let h_max = 1e-3 / f64::from(self.settings.substeps);
            let n = (period_s / h_max).ceil().max(1.0);
            let h = period_s / n;
            for _ in 0..n as u64 {
                self.substep(h)?;
            }
        }
        out.stamp_ns = time.now_ns;
        out.n_motors = self.motors.len() as u32;
        let mut flags = self.fault_flags;
        for (o, m) in out.motors.iter_mut().zip(&self.motors) {
            *o = m.feedback(&self.settings.noise, &mut self.rng);
            flags |= o.fault_flags;
        }
        // The simulated clutch is the physical one: its state is what a sensor would see.
        out.clutch = self.clutch.code() | clutch::SENSED;
        out.fault_flags = flags;
        out.set_fault_text(&self.fault_text);
        Ok(())
    }

    fn write(&mut self, _time: &CycleTime, commands: &Commands) -> Result<(), DriverError> {
        if commands.n_motors as usize != self.motors.len() {
            return Err(DriverError::other(format!(
                "{} motor commands for {} motors",
                commands.n_motors,
                self.motors.len()
            )));
        }
        for (i, c) in commands.motors().iter().enumerate() {
            if c.mode > motor_mode::TORQUE {
                return Err(DriverError::other(format!(
                    "motor {i}: unknown mode {}",
                    c.mode
                )));
            }
            let finite = c.position_rad.is_finite()
                && c.velocity_rad_s.is_finite()
                && c.torque_nm.is_finite();
            if !finite {
                return Err(DriverError::other(format!(
                    "motor {i}: setpoint is not finite"
                )));
            }
        }
        for (m, c) in self.motors.iter_mut().zip(commands.motors()) {
            m.command = *c;
        }
        if commands.clutch != clutch_request::KEEP {
            self.clutch_request(commands.clutch);
        }
        Ok(())
    }
}

pbt_plugin_sdk::export_driver!(
    SimDriver,
    name = "sim",
    drives = "a simulated PBT module: motors, clutch and physics (pbt-dynamics)"
);
