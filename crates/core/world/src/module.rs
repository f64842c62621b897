//! One PBT module's hardware in the world: its base motor, its linear and bending drives and
//! the electromagnetic clutch that couples one drive or the other to θ.

use pbt_model::{fault, Mode, MotorSpec, Transmission, UnitSpec};

use crate::motor::{MotorSim, Reading, Setpoint};
use crate::settings::Settings;
use crate::SplitMix64;

/// The clutch: which drive turns with θ, and a switch in progress.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClutchState {
    /// The linear drive turns with θ (prismatic mode).
    Released,
    /// The bending drive turns with θ (bending mode).
    Engaged,
    /// Switching: θ is locked at 0 for the clutch time; both drives are coupled.
    Moving {
        /// Engaging (towards bending) rather than releasing.
        engage: bool,
        /// Time left `[s]`.
        left_s: f64,
    },
}

impl ClutchState {
    /// The mode the dynamics use: bending only once engaged.
    pub fn mode(self) -> Mode {
        match self {
            ClutchState::Engaged => Mode::Bending,
            _ => Mode::Prismatic,
        }
    }
}

/// What a module is asked to do with its clutch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ClutchRequest {
    /// Leave it.
    #[default]
    Keep,
    /// Release (towards prismatic).
    Release,
    /// Engage (towards bending).
    Engage,
}

/// One module: motors in the order base, linear…, bending…, and the clutch.
#[derive(Debug, Clone)]
pub struct ModuleSim {
    /// Motors, base first.
    pub motors: Vec<MotorSim>,
    /// Index of the base motor.
    pub base: usize,
    /// Indices of the linear drive.
    pub linear: Vec<usize>,
    /// Indices of the bending drive.
    pub bending: Vec<usize>,
    /// The clutch.
    pub clutch: ClutchState,
    /// Fault bits of the module (joint limit, refused clutch switch).
    pub fault_flags: u32,
    /// Text of the last fault.
    pub fault_text: String,
    transmission: Transmission,
    theta_p: (f64, f64),
    theta_b: (f64, f64),
    settings: Settings,
}

/// Joint torques, added inertia and lock of one module's (φ, θ) for a substep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointDrive {
    /// Motor torques through the transmission minus friction `[N·m]`.
    pub tau: [f64; 2],
    /// Rotor inertia reflected to the joints `[kg·m²]`.
    pub armature: [f64; 2],
    /// θ locked (clutch switching).
    pub theta_locked: bool,
}

impl ModuleSim {
    /// A module of `unit` with its motors' ratings (base, linear…, bending…), starting at θ₀ in
    /// `mode`.
    pub fn new(
        unit: &UnitSpec,
        base: &MotorSpec,
        linear: &[MotorSpec],
        bending: &[MotorSpec],
        mode: Mode,
        settings: &Settings,
    ) -> Self {
        let mut motors = vec![MotorSim::new(base, &settings.motor)];
        motors.extend(linear.iter().map(|s| MotorSim::new(s, &settings.motor)));
        motors.extend(bending.iter().map(|s| MotorSim::new(s, &settings.motor)));
        let n_lin = linear.len();
        Self {
            motors,
            base: 0,
            linear: (1..=n_lin).collect(),
            bending: (1 + n_lin..1 + n_lin + bending.len()).collect(),
            clutch: match mode {
                Mode::Bending => ClutchState::Engaged,
                Mode::Prismatic => ClutchState::Released,
            },
            fault_flags: 0,
            fault_text: String::new(),
            transmission: unit.transmission(),
            theta_p: (0.0, unit.fold_max),
            theta_b: (-unit.theta_max, unit.theta_max),
            settings: settings.clone(),
        }
    }

    /// The mode the clutch gives now.
    pub fn mode(&self) -> Mode {
        self.clutch.mode()
    }

    /// The module's settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// θ's range with the clutch as it is.
    pub fn theta_range(&self) -> (f64, f64) {
        match self.clutch {
            ClutchState::Engaged => self.theta_b,
            _ => self.theta_p,
        }
    }

    fn ratio(&self, mode: Mode) -> f64 {
        self.transmission.theta_ratio(mode)
    }

    fn is_coupled(&self, i: usize) -> bool {
        i == self.base
            || match self.clutch {
                ClutchState::Engaged => self.bending.contains(&i),
                ClutchState::Released => self.linear.contains(&i),
                ClutchState::Moving { .. } => true,
            }
    }

    /// Sets the setpoints (base, linear…, bending…); extra entries are ignored.
    pub fn command(&mut self, setpoints: &[Setpoint]) {
        for (m, c) in self.motors.iter_mut().zip(setpoints) {
            m.command = *c;
        }
    }

    /// Every motor holds where it is.
    pub fn hold_here(&mut self) {
        for m in &mut self.motors {
            m.hold_here();
        }
    }

    /// Runs the motors' loops for a substep and maps their torques onto (φ, θ) with joint
    /// velocities `qd`.
    pub fn drive(&mut self, qd: [f64; 2]) -> JointDrive {
        for m in &mut self.motors {
            m.loop_torque();
        }
        let b = &self.motors[self.base];
        let mut tau = [
            b.torque - b.friction * qd[0],
            -self.settings.joint_friction_nm_s_per_rad * qd[1],
        ];
        let mut armature = [b.inertia, 0.0];
        let (drive, k): (&[usize], f64) = match self.clutch {
            ClutchState::Engaged => (&self.bending, self.ratio(Mode::Bending)),
            _ => (&self.linear, self.ratio(Mode::Prismatic)),
        };
        for &i in drive {
            let m = &self.motors[i];
            tau[1] += k * (m.torque - m.friction * k * qd[1]);
            armature[1] += k * k * m.inertia;
        }
        JointDrive {
            tau,
            armature,
            theta_locked: matches!(self.clutch, ClutchState::Moving { .. }),
        }
    }

    /// After the joints moved by a substep `h`: θ's limit, the coupled motors follow the
    /// joints, free rotors spin, windings heat, the clutch switch advances.
    pub fn settle(&mut self, q: &mut [f64; 2], qd: &mut [f64; 2], h: f64) {
        if matches!(self.clutch, ClutchState::Moving { .. }) {
            qd[1] = 0.0;
        }
        let (lo, hi) = self.theta_range();
        self.fault_flags &= !fault::JOINT_LIMIT;
        if q[1] < lo || q[1] > hi {
            q[1] = q[1].clamp(lo, hi);
            qd[1] = 0.0;
            self.fault_flags |= fault::JOINT_LIMIT;
        }
        for i in 0..self.motors.len() {
            if !self.is_coupled(i) {
                self.motors[i].spin_free(h);
            }
        }
        self.sync(*q, *qd);
        for m in &mut self.motors {
            m.heat(h);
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
    }

    /// Puts the coupled motors where the joints (φ, θ) say.
    pub fn sync(&mut self, q: [f64; 2], qd: [f64; 2]) {
        let (lin_k, rev_k) = (self.ratio(Mode::Prismatic), self.ratio(Mode::Bending));
        let b = &mut self.motors[self.base];
        b.position = q[0];
        b.velocity = qd[0];
        let (lin, rev) = match self.clutch {
            ClutchState::Engaged => (false, true),
            ClutchState::Released => (true, false),
            ClutchState::Moving { .. } => (true, true),
        };
        for (ix, k, on) in [(&self.linear, lin_k, lin), (&self.bending, rev_k, rev)] {
            if on {
                for &i in ix {
                    self.motors[i].position = k * q[1];
                    self.motors[i].velocity = k * qd[1];
                }
            }
        }
    }

    /// (φ, θ, φ̇, θ̇) from the motors (a hand-over: the drive the clutch couples, averaged).
    pub fn joints_from_motors(&self) -> ([f64; 2], [f64; 2]) {
        let (drive, k): (&[usize], f64) = match self.clutch {
            ClutchState::Engaged => (&self.bending, self.ratio(Mode::Bending)),
            _ => (&self.linear, self.ratio(Mode::Prismatic)),
        };
        let n = drive.len().max(1) as f64;
        let theta = drive.iter().map(|&i| self.motors[i].position).sum::<f64>() / n / k;
        let dtheta = drive.iter().map(|&i| self.motors[i].velocity).sum::<f64>() / n / k;
        let b = &self.motors[self.base];
        ([b.position, theta], [b.velocity, dtheta])
    }

    /// Asks the clutch to switch at joint state (θ, θ̇); a refusal sets [`fault::CLUTCH`] with
    /// the reason. True when a switch started (θ is then to be snapped to 0, at rest).
    pub fn clutch_request(&mut self, request: ClutchRequest, theta: f64, dtheta: f64) -> bool {
        let tol = self.settings.clutch_tolerance_rad;
        let at_zero = theta.abs() <= tol;
        let at_rest = dtheta.abs() <= 10.0 * tol;
        let start = |s: &mut Self, engage: bool| {
            s.clutch = ClutchState::Moving {
                engage,
                left_s: s.settings.clutch_time_s,
            };
            s.fault_flags &= !fault::CLUTCH;
            s.fault_text.clear();
            true
        };
        match (request, self.clutch) {
            (ClutchRequest::Engage, ClutchState::Released) => {
                if at_zero && at_rest {
                    return start(self, true);
                }
                self.refuse(format!(
                    "clutch cannot engage at θ={theta:.3} rad, θ̇={dtheta:.3} rad/s"
                ));
            }
            (ClutchRequest::Release, ClutchState::Engaged) => {
                if at_zero {
                    return start(self, false);
                }
                self.refuse(format!("clutch cannot release at θ={theta:.3} rad"));
            }
            _ => {}
        }
        false
    }

    fn refuse(&mut self, why: String) {
        self.fault_flags |= fault::CLUTCH;
        self.fault_text = why;
    }

    /// Every motor's reading, and the module's fault bits (the motors' included).
    pub fn readings(&self, rng: &mut SplitMix64, out: &mut Vec<Reading>) -> u32 {
        out.clear();
        let mut flags = self.fault_flags;
        for m in &self.motors {
            let r = m.reading(&self.settings.noise, rng);
            flags |= r.fault_flags;
            out.push(r);
        }
        flags
    }
}
