//! The world: every module coupled on one rigid-body model in its current modes, the host
//! arm's joints, the motors and clutches, stepped with a fixed step.

use nalgebra::{DMatrix, Vector3};
use pbt_collision::{CollisionModel, ModelOptions, Piece, Touch};
use pbt_dynamics::Dynamics;
use pbt_model::{ArmSpec, Mode, ModeString, MotorSpec};
use pbt_scene::Scene;

use crate::error::WorldError;
use crate::gripper::{rest_height, GripperSpec, GripperState, Movable};
use crate::module::{ClutchRequest, ClutchState, ModuleSim};
use crate::motor::{MotorSim, Reading, Setpoint};
use crate::settings::{MotorSettings, Settings};
use crate::SplitMix64;

/// Options of the world as a whole (the modules' own are their [`Settings`]).
#[derive(Debug, Clone, PartialEq)]
pub struct WorldOptions {
    /// Physics substeps per millisecond. By default, 4.
    pub substeps_per_ms: u32,
    /// Seed of the sensor noise. By default, 0.
    pub seed: u64,
    /// What a contact does. By default, [`ContactResponse::Stop`].
    pub contact: ContactResponse,
    /// The host arm's joint motors (its six joints). By default, [`host_joint_motors`].
    pub host_motors: Vec<MotorSpec>,
    /// The host arm's motor model. By default, rotor inertia 0.5 kg·m², friction 2 N·m·s/rad.
    pub host_motor: MotorSettings,
    /// The gripper on the tool flange; `None`: no gripper. By default, [`GripperSpec::default`].
    pub gripper: Option<GripperSpec>,
}

impl Default for WorldOptions {
    fn default() -> Self {
        Self {
            substeps_per_ms: 4,
            seed: 0,
            contact: ContactResponse::Stop,
            host_motors: host_joint_motors().to_vec(),
            host_motor: MotorSettings {
                rotor_inertia_kgm2: 0.5,
                friction_nm_s_per_rad: 2.0,
                ..MotorSettings::default()
            },
            gripper: Some(GripperSpec::default()),
        }
    }
}

/// What the world does when the arm touches an obstacle or itself.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum ContactResponse {
    /// Report it and stop the arm where it is: every motor holds the pose of the contact.
    #[default]
    Stop,
    /// Report it only.
    Report,
    /// Push back: every piece in an obstacle feels a spring-damper force along the obstacle's
    /// normal at its deepest point, `F = max(0, k·depth − c·v_n)`, mapped to joint torques
    /// through that point's Jacobian (self-contacts are reported only).
    Penalty {
        /// Spring `k` `[N/m]`. The force is held over a step, so `k·dt²/m` must stay well
        /// below 4 for the lightest piece (50 000 N/m at 1 ms is safe for these arms).
        stiffness_n_per_m: f64,
        /// Damper `c` on the normal velocity `[N·s/m]`.
        damping_n_s_per_m: f64,
    },
}

impl ContactResponse {
    /// The penalty response with the defaults that suit these arms at a 1 ms step:
    /// k = 50 000 N/m, c = 500 N·s/m.
    pub fn penalty() -> Self {
        Self::Penalty {
            stiffness_n_per_m: 50_000.0,
            damping_n_s_per_m: 500.0,
        }
    }
}

/// The UR5's joint drives as motors: peak torques 150 N·m (base, shoulder, elbow) and 28 N·m
/// (wrists), harmonic drives of 101:1, rated speed π rad/s (Universal Robots' UR5 data).
pub fn host_joint_motors() -> [MotorSpec; 6] {
    let joint = |name: &str, peak: f64| MotorSpec {
        name: name.to_string(),
        gear_ratio: 101.0,
        rated_torque_nm: peak / 2.0,
        peak_torque_nm: peak,
        rated_speed_rpm: 30.0,
        voltage_v: 48.0,
        torque_constant_nm_per_a: 10.0,
    };
    [
        joint("UR5-size3", 150.0),
        joint("UR5-size3", 150.0),
        joint("UR5-size3", 150.0),
        joint("UR5-size1", 28.0),
        joint("UR5-size1", 28.0),
        joint("UR5-size1", 28.0),
    ]
}

/// Refuses setpoints a motor cannot follow (a NaN position would leave the joint limp).
fn check_setpoints(setpoints: &[Setpoint]) -> Result<(), WorldError> {
    let bad = setpoints.iter().position(|s| {
        ![
            s.position_rad,
            s.velocity_rad_s,
            s.torque_nm,
            s.max_velocity_rad_s,
            s.max_torque_nm,
        ]
        .iter()
        .all(|x| x.is_finite())
    });
    match bad {
        Some(i) => Err(WorldError::Config(format!(
            "setpoint of motor {i} is not finite: {:?}",
            setpoints[i]
        ))),
        None => Ok(()),
    }
}

/// A contact the world found at the end of a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldContact {
    /// The arm's piece.
    pub piece: Piece,
    /// What it touches.
    pub other: Touched,
    /// How far the capsules overlap `[m]` (≥ 0).
    pub depth: f64,
    /// The point of the piece deepest in the other side, world `[m]`.
    pub point: Vector3<f64>,
    /// The push on the arm there `[N]` (zero unless the response is a penalty).
    pub force: Vector3<f64>,
}

/// The other side of a [`WorldContact`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Touched {
    /// A fixed scene object, by its index among the scene's fixed objects (the collision
    /// model's `object_name` names it).
    Object(usize),
    /// Another piece of the arm.
    Piece(Piece),
}

/// A module's measured state: its motors' readings, clutch and fault bits.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModuleReading {
    /// Motors, base first.
    pub motors: Vec<Reading>,
    /// The clutch, `None` before the first reading.
    pub clutch: Option<ClutchState>,
    /// Fault bits (motors' included).
    pub fault_flags: u32,
    /// Text of the last fault.
    pub fault_text: String,
}

/// The simulated world of one arm.
pub struct World {
    spec: ArmSpec,
    dynamics: Vec<Option<Dynamics>>,
    q: Vec<f64>,
    qd: Vec<f64>,
    external: Vec<f64>,
    modules: Vec<ModuleSim>,
    host: Vec<MotorSim>,
    options: WorldOptions,
    rng: SplitMix64,
    time_s: f64,
    collision: Option<CollisionModel>,
    contacts: Vec<WorldContact>,
    touches: Vec<Touch>,
    contact_tau: Vec<f64>,
    checker_buffers: pbt_collision::CheckerBuffers,
    shifted: Vec<f64>,
    stopped: bool,
    arm: pbt_kinematics::Arm,
    base_payload: f64,
    gripper: Option<(GripperSpec, GripperState)>,
    movables: Vec<Movable>,
    fixed: Vec<pbt_scene::Object>,
    // Scratch of a substep.
    tau: Vec<f64>,
    armature: Vec<f64>,
    locked: Vec<bool>,
    mass: Vec<f64>,
    bias: Vec<f64>,
    free: Vec<usize>,
}

impl World {
    /// The arm of `spec` at its `q0` in its `modes`, standing still, every motor holding;
    /// `settings[k]` are module k+1's (the last one repeats when fewer are given).
    pub fn new(
        spec: &ArmSpec,
        settings: &[Settings],
        options: WorldOptions,
    ) -> Result<Self, WorldError> {
        let n = spec.n_units();
        if n == 0 || n > pbt_model::MAX_UNITS {
            return Err(WorldError::Config(format!(
                "{n} units; a world simulates 1 to {}",
                pbt_model::MAX_UNITS
            )));
        }
        if !(1..=1000).contains(&options.substeps_per_ms) {
            return Err(WorldError::Config(format!(
                "substeps must be 1 to 1000 per ms, got {}",
                options.substeps_per_ms
            )));
        }
        let default = Settings::default();
        let mut modules = Vec::with_capacity(n);
        for (i, u) in spec.units.iter().enumerate() {
            let s = settings.get(i).or(settings.last()).unwrap_or(&default);
            let rating = |r: &pbt_model::MotorRef| {
                spec.motor_spec(&r.model)
                    .cloned()
                    .ok_or_else(|| WorldError::UnknownMotor {
                        module: i + 1,
                        model: r.model.clone(),
                    })
            };
            let base = rating(&u.motors.base)?;
            let linear = u
                .motors
                .linear
                .iter()
                .map(rating)
                .collect::<Result<Vec<_>, _>>()?;
            let bending = u
                .motors
                .bending
                .iter()
                .map(rating)
                .collect::<Result<Vec<_>, _>>()?;
            if linear.is_empty() || bending.is_empty() {
                return Err(WorldError::Config(format!(
                    "module {}: needs ≥1 linear and ≥1 bending motor",
                    i + 1
                )));
            }
            let mode = spec.modes.get(i).unwrap_or(Mode::Prismatic);
            modules.push(ModuleSim::new(u, &base, &linear, &bending, mode, s));
        }
        let host_dof = spec.host_dof();
        if host_dof > 0 && options.host_motors.len() != host_dof {
            return Err(WorldError::Config(format!(
                "{} host joint motors for {host_dof} host joints",
                options.host_motors.len()
            )));
        }
        let host = options.host_motors[..host_dof]
            .iter()
            .map(|m| MotorSim::new(m, &options.host_motor))
            .collect();
        let dof = spec.dof();
        let mut q = spec.q0.clone();
        q.resize(dof, 0.0);
        let gripper = options.gripper.map(|g| {
            (
                g,
                GripperState {
                    width_m: g.max_width_m,
                    target_m: g.max_width_m,
                    force_n: 0.0,
                    held: None,
                },
            )
        });
        let mut world = Self {
            arm: pbt_kinematics::Arm::new(spec),
            base_payload: spec.payload,
            gripper,
            movables: Vec::new(),
            fixed: Vec::new(),
            spec: spec.clone(),
            dynamics: (0..1usize << n).map(|_| None).collect(),
            qd: vec![0.0; dof],
            external: vec![0.0; dof],
            modules,
            host,
            rng: SplitMix64::new(options.seed),
            options,
            time_s: 0.0,
            collision: None,
            contacts: Vec::new(),
            touches: Vec::new(),
            contact_tau: vec![0.0; dof],
            checker_buffers: Default::default(),
            shifted: vec![0.0; dof],
            stopped: false,
            tau: vec![0.0; dof],
            armature: vec![0.0; dof],
            locked: vec![false; dof],
            mass: vec![0.0; dof * dof],
            bias: vec![0.0; dof],
            free: Vec::with_capacity(dof),
            q,
        };
        for i in 0..n {
            let (lo, hi) = world.modules[i].theta_range();
            let t = spec.theta_index(i);
            world.q[t] = world.q[t].clamp(lo, hi);
        }
        world.sync_motors();
        for m in &mut world.modules {
            m.hold_here();
        }
        for m in &mut world.host {
            m.hold_here();
        }
        world.dynamics_now()?;
        Ok(world)
    }

    /// Checks contacts against `scene`'s fixed objects (and self-contacts) after every step;
    /// its objects with a mass are movable: the gripper can pick them up.
    pub fn with_scene(mut self, scene: &Scene) -> Result<Self, WorldError> {
        let mut fixed = scene.clone();
        fixed.objects.retain(|o| !o.is_movable());
        self.movables = scene.objects.iter().filter_map(Movable::new).collect();
        let model = CollisionModel::new(&self.spec, &fixed, ModelOptions::for_scene(&fixed))
            .map_err(|e| WorldError::Config(format!("scene {}: {e}", scene.name)))?;
        self.collision = Some(model);
        self.fixed = fixed.objects;
        Ok(self)
    }

    /// The scene's movable objects, where they are now.
    pub fn movables(&self) -> &[Movable] {
        &self.movables
    }

    /// The gripper, when the world has one.
    pub fn gripper(&self) -> Option<&GripperState> {
        self.gripper.as_ref().map(|(_, s)| s)
    }

    /// The mass the arm carries at its end now: the config's payload and what the gripper
    /// holds `[kg]`.
    pub fn payload_kg(&self) -> f64 {
        self.spec.payload
    }

    /// Moves the fingers to `width_m` (clamped to the gripper's range); a width wider than a
    /// held object releases it.
    pub fn command_gripper(&mut self, width_m: f64) -> Result<(), WorldError> {
        let Some((spec, st)) = &mut self.gripper else {
            return Err(WorldError::Config("the world has no gripper".into()));
        };
        if !width_m.is_finite() {
            return Err(WorldError::Config(format!("gripper width {width_m}")));
        }
        if !self.stopped {
            st.target_m = width_m.clamp(0.0, spec.max_width_m);
        }
        Ok(())
    }

    fn update_gripper(&mut self, dt: f64) -> Result<(), WorldError> {
        let modes = self.modes();
        let Some((spec, st)) = &mut self.gripper else {
            return Ok(());
        };
        let ee = self.arm.ee(&self.q, &modes)?;
        let mut payload_changed = false;
        if let Some(i) = st.held {
            if st.target_m > st.width_m + 1e-6 {
                let m = &mut self.movables[i];
                m.grip = None;
                let c = m.center();
                let z = rest_height(&c, m.half_height(), &self.fixed, 0.0);
                m.offset.z += z - c.z;
                st.held = None;
                st.force_n = 0.0;
                payload_changed = true;
            } else {
                let m = &mut self.movables[i];
                let grip = m.grip.expect("held");
                let c = m.center() - m.offset;
                m.offset = ee + grip - c;
            }
        }
        let before = st.width_m;
        let step = spec.speed_m_s * dt;
        st.width_m = if let Some(i) = st.held {
            // The fingers rest on the object.
            self.movables[i].grasp_width()
        } else if st.target_m < before {
            (before - step).max(st.target_m)
        } else {
            (before + step).min(st.target_m)
        };
        if st.held.is_none() && st.width_m < before {
            let hit = self.movables.iter().enumerate().find(|(_, m)| {
                let w = m.grasp_width();
                (m.center() - ee).norm() <= spec.reach_m && st.width_m <= w && w <= before
            });
            if let Some((i, m)) = hit {
                st.width_m = m.grasp_width();
                st.held = Some(i);
                st.force_n = spec.force_n;
                let grip = m.center() - ee;
                self.movables[i].grip = Some(grip);
                payload_changed = true;
            }
        }
        if payload_changed {
            let held = st.held.map_or(0.0, |i| self.movables[i].mass_kg);
            self.spec.payload = self.base_payload + held;
            self.dynamics.iter_mut().for_each(|d| *d = None);
        }
        Ok(())
    }

    /// The arm.
    pub fn spec(&self) -> &ArmSpec {
        &self.spec
    }

    /// Joint positions `q = [q_host…, φ₁, θ₁, …]`.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Joint velocities.
    pub fn qd(&self) -> &[f64] {
        &self.qd
    }

    /// Simulated time `[s]`.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The modes the clutches give now.
    pub fn modes(&self) -> ModeString {
        let mut modes = [Mode::Prismatic; pbt_model::MAX_UNITS];
        for (m, module) in modes.iter_mut().zip(&self.modules) {
            *m = module.mode();
        }
        ModeString::from_slice(&modes[..self.modules.len()])
            .expect("a world has 1 to MAX_UNITS modules")
    }

    /// Module k (1-based).
    pub fn module(&self, k: usize) -> Option<&ModuleSim> {
        k.checked_sub(1).and_then(|i| self.modules.get(i))
    }

    /// Module k (1-based) to change from outside: a driver taking over sets its clutch and
    /// temperatures from what it measured.
    pub fn module_mut(&mut self, k: usize) -> Option<&mut ModuleSim> {
        k.checked_sub(1).and_then(|i| self.modules.get_mut(i))
    }

    /// Contacts found at the end of the last step.
    pub fn contacts(&self) -> &[WorldContact] {
        &self.contacts
    }

    /// True once a contact stopped the arm ([`ContactResponse::Stop`]).
    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// The scene's collision model, when the world has a scene.
    pub fn collision_model(&self) -> Option<&CollisionModel> {
        self.collision.as_ref()
    }

    /// The rigid-body model of the current modes (the one the dynamics process uses too).
    pub fn dynamics(&mut self) -> Result<&Dynamics, WorldError> {
        self.dynamics_now()
    }

    fn dynamics_now(&mut self) -> Result<&Dynamics, WorldError> {
        let modes = self.modes();
        let slot = usize::from(modes.to_bits());
        if self.dynamics[slot].is_none() {
            self.dynamics[slot] = Some(Dynamics::new(&self.spec, &modes)?);
        }
        Ok(self.dynamics[slot].as_ref().expect("built above"))
    }

    /// Joint torques applied from outside the motors (contacts, a test's disturbance), held
    /// until changed.
    pub fn set_external_torques(&mut self, tau: &[f64]) -> Result<(), WorldError> {
        if tau.len() != self.external.len() || tau.iter().any(|t| !t.is_finite()) {
            return Err(WorldError::Config(format!(
                "{} finite external torques needed, got {:?}",
                self.external.len(),
                tau
            )));
        }
        self.external.copy_from_slice(tau);
        Ok(())
    }

    /// Sets module k's motor setpoints (base, linear…, bending…) and asks its clutch to switch.
    /// Refused while the arm is stopped by a contact (the motors keep holding).
    pub fn command_module(
        &mut self,
        k: usize,
        setpoints: &[Setpoint],
        clutch: ClutchRequest,
    ) -> Result<(), WorldError> {
        let i = self.module_index(k)?;
        check_setpoints(setpoints)?;
        if self.stopped {
            return Ok(());
        }
        self.modules[i].command(setpoints);
        if clutch != ClutchRequest::Keep {
            let (t, _) = self.joint_indices(i);
            if self.modules[i].clutch_request(clutch, self.q[t], self.qd[t]) {
                self.q[t] = 0.0;
                self.qd[t] = 0.0;
                self.sync_motors();
            }
        }
        Ok(())
    }

    /// Sets the host arm's joint setpoints.
    pub fn command_host(&mut self, setpoints: &[Setpoint]) -> Result<(), WorldError> {
        if setpoints.len() != self.host.len() {
            return Err(WorldError::Config(format!(
                "{} host setpoints for {} host joints",
                setpoints.len(),
                self.host.len()
            )));
        }
        check_setpoints(setpoints)?;
        if !self.stopped {
            for (m, s) in self.host.iter_mut().zip(setpoints) {
                m.command = *s;
            }
        }
        Ok(())
    }

    /// Module k's readings (encoders quantize, noise is drawn from the world's generator).
    pub fn read_module(&mut self, k: usize, out: &mut ModuleReading) -> Result<(), WorldError> {
        let i = self.module_index(k)?;
        let m = &self.modules[i];
        out.fault_flags = m.readings(&mut self.rng, &mut out.motors);
        out.clutch = Some(m.clutch);
        out.fault_text.clone_from(&m.fault_text);
        Ok(())
    }

    /// The host arm's joint readings.
    pub fn read_host(&mut self, out: &mut Vec<Reading>) {
        out.clear();
        let noise = crate::settings::Noise::default();
        for m in &self.host {
            out.push(m.reading(&noise, &mut self.rng));
        }
    }

    /// Replaces module k's joint state (a driver taking over a module it measured).
    pub fn set_module_state(
        &mut self,
        k: usize,
        q: [f64; 2],
        qd: [f64; 2],
    ) -> Result<(), WorldError> {
        let i = self.module_index(k)?;
        let (t, p) = self.joint_indices(i);
        self.q[p] = q[0];
        self.q[t] = q[1];
        self.qd[p] = qd[0];
        self.qd[t] = qd[1];
        self.sync_motors();
        Ok(())
    }

    fn module_index(&self, k: usize) -> Result<usize, WorldError> {
        k.checked_sub(1)
            .filter(|&i| i < self.modules.len())
            .ok_or(WorldError::NoSuchModule {
                module: k,
                modules: self.modules.len(),
            })
    }

    /// (θ index, φ index) of module i (0-based).
    fn joint_indices(&self, i: usize) -> (usize, usize) {
        (self.spec.theta_index(i), self.spec.phi_index(i))
    }

    fn sync_motors(&mut self) {
        let h = self.host.len();
        for (j, m) in self.host.iter_mut().enumerate() {
            m.position = self.q[j];
            m.velocity = self.qd[j];
        }
        for i in 0..self.modules.len() {
            let (p, t) = (h + 2 * i, h + 2 * i + 1);
            self.modules[i].sync([self.q[p], self.q[t]], [self.qd[p], self.qd[t]]);
        }
    }

    /// Advances by `dt` `[s]` in fixed substeps (`substeps_per_ms`), then checks contacts.
    pub fn step(&mut self, dt: f64) -> Result<(), WorldError> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(WorldError::Config(format!("time step {dt} s")));
        }
        let h_max = 1e-3 / f64::from(self.options.substeps_per_ms);
        let n = (dt / h_max).ceil().max(1.0);
        let h = dt / n;
        for m in self.host.iter_mut() {
            m.begin_step();
        }
        for module in self.modules.iter_mut() {
            for m in module.motors.iter_mut() {
                m.begin_step();
            }
        }
        for _ in 0..n as u64 {
            self.substep(h)?;
        }
        self.update_gripper(dt)?;
        self.check_contacts()
    }

    fn substep(&mut self, h: f64) -> Result<(), WorldError> {
        let nh = self.host.len();
        let n = self.q.len();
        for (j, m) in self.host.iter_mut().enumerate() {
            m.loop_torque();
            self.tau[j] = m.torque - m.friction * self.qd[j];
            self.armature[j] = m.inertia;
            self.locked[j] = false;
        }
        for (i, m) in self.modules.iter_mut().enumerate() {
            let (p, t) = (nh + 2 * i, nh + 2 * i + 1);
            let d = m.drive([self.qd[p], self.qd[t]]);
            self.tau[p] = d.tau[0];
            self.tau[t] = d.tau[1];
            self.armature[p] = d.armature[0];
            self.armature[t] = d.armature[1];
            self.locked[p] = false;
            self.locked[t] = d.theta_locked;
        }
        for ((t, e), c) in self
            .tau
            .iter_mut()
            .zip(&self.external)
            .zip(&self.contact_tau)
        {
            *t += e + c;
        }
        self.dynamics_now()?;
        let slot = usize::from(self.modes().to_bits());
        let dynamics = self.dynamics[slot].as_ref().expect("built by dynamics_now");
        dynamics.mass_matrix_into(&self.q, &mut self.mass)?;
        let zero = [0.0; pbt_model::MAX_UNITS * 2 + 6];
        dynamics.inverse_dynamics_into(&self.q, &self.qd, &zero[..n], &mut self.bias)?;
        self.free.clear();
        self.free.extend((0..n).filter(|&j| !self.locked[j]));
        let nf = self.free.len();
        let (mass, free, armature) = (&self.mass, &self.free, &self.armature);
        let m = DMatrix::from_fn(nf, nf, |a, b| {
            let (ja, jb) = (free[a], free[b]);
            mass[ja * n + jb] + if a == b { armature[ja] } else { 0.0 }
        });
        let mut r = nalgebra::DVector::from_fn(nf, |a, _| self.tau[free[a]] - self.bias[free[a]]);
        let chol = m.cholesky().ok_or_else(|| WorldError::Diverged {
            at_s: self.time_s,
            what: format!("mass matrix not positive definite at q = {:?}", self.q),
        })?;
        chol.solve_mut(&mut r);
        for (a, &j) in self.free.iter().enumerate() {
            let acc = r[a];
            if !acc.is_finite() {
                return Err(WorldError::Diverged {
                    at_s: self.time_s,
                    what: format!("q̈ not finite at q = {:?}, q̇ = {:?}", self.q, self.qd),
                });
            }
            self.qd[j] += h * acc;
            self.q[j] += h * self.qd[j];
        }
        for j in 0..nh {
            let (lo, hi) = self.host_range(j);
            if self.q[j] < lo || self.q[j] > hi {
                self.q[j] = self.q[j].clamp(lo, hi);
                self.qd[j] = 0.0;
            }
        }
        for (i, m) in self.modules.iter_mut().enumerate() {
            let (p, t) = (nh + 2 * i, nh + 2 * i + 1);
            let mut q = [self.q[p], self.q[t]];
            let mut qd = [self.qd[p], self.qd[t]];
            m.settle(&mut q, &mut qd, h);
            (self.q[p], self.q[t], self.qd[p], self.qd[t]) = (q[0], q[1], qd[0], qd[1]);
        }
        for m in &mut self.host {
            m.heat(h);
        }
        let (host, q, qd) = (&mut self.host, &self.q, &self.qd);
        for (j, m) in host.iter_mut().enumerate() {
            m.position = q[j];
            m.velocity = qd[j];
        }
        self.time_s += h;
        Ok(())
    }

    fn host_range(&self, j: usize) -> (f64, f64) {
        self.spec
            .host
            .as_ref()
            .map_or((f64::NEG_INFINITY, f64::INFINITY), |h| {
                (h.q_min[j], h.q_max[j])
            })
    }

    fn check_contacts(&mut self) -> Result<(), WorldError> {
        self.contacts.clear();
        self.contact_tau.fill(0.0);
        // The model is moved out while its checker runs (a move, no allocation), so that the
        // checker's buffers and the world's scratch can be used together.
        let Some(model) = self.collision.take() else {
            return Ok(());
        };
        let modes = self.modes();
        let mut checker = model.checker_with(std::mem::take(&mut self.checker_buffers));
        let found = self.find_contacts(&mut checker, &modes);
        self.checker_buffers = checker.into_buffers();
        self.collision = Some(model);
        found?;
        if !self.contacts.is_empty()
            && self.options.contact == ContactResponse::Stop
            && !self.stopped
        {
            self.stopped = true;
            self.qd.fill(0.0);
            self.sync_motors();
            for m in &mut self.modules {
                m.hold_here();
            }
            for m in &mut self.host {
                m.hold_here();
            }
        }
        Ok(())
    }

    /// The contacts at the current state (and, for a penalty response, their torques).
    fn find_contacts(
        &mut self,
        checker: &mut pbt_collision::Checker<'_>,
        modes: &ModeString,
    ) -> Result<(), WorldError> {
        checker.touches_all(&self.q, modes, &mut self.touches)?;
        for t in &self.touches {
            self.contacts.push(WorldContact {
                piece: t.piece,
                other: Touched::Object(t.object),
                depth: t.depth,
                point: t.point,
                force: Vector3::zeros(),
            });
        }
        if let Some(c) = checker.self_clearance(&self.q, modes)? {
            if c.distance <= 0.0 {
                let caps = checker.capsules(&self.q, modes)?;
                let find = |p: Piece| caps.iter().find(|k| k.piece == p);
                let point = match (find(c.a), find(c.b)) {
                    (Some(a), Some(b)) => midpoint_between(a.a, a.b, b.a, b.b),
                    _ => Vector3::zeros(),
                };
                self.contacts.push(WorldContact {
                    piece: c.a,
                    other: Touched::Piece(c.b),
                    depth: -c.distance,
                    point,
                    force: Vector3::zeros(),
                });
            }
        }
        if let ContactResponse::Penalty {
            stiffness_n_per_m: k,
            damping_n_s_per_m: damping,
        } = self.options.contact
        {
            let n = self.q.len();
            self.shifted.copy_from_slice(&self.q);
            for (ti, t) in self.touches.iter().enumerate() {
                // The Jacobian of the touching point (carried by its piece), by differences.
                let axis = |caps: &[pbt_collision::ArmCapsule]| {
                    let c = &caps[t.capsule];
                    c.a + (c.b - c.a) * t.along
                };
                let p0 = axis(checker.capsules(&self.q, modes)?);
                let eps = 1e-7;
                let mut jac = [Vector3::zeros(); pbt_model::MAX_UNITS * 2 + 6];
                for (j, col) in jac.iter_mut().enumerate().take(n) {
                    self.shifted[j] = self.q[j] + eps;
                    *col = (axis(checker.capsules(&self.shifted, modes)?) - p0) / eps;
                    self.shifted[j] = self.q[j];
                }
                let v_n: f64 = (0..n).map(|j| jac[j].dot(&t.normal) * self.qd[j]).sum();
                let push = (k * t.depth - damping * v_n).max(0.0);
                let force = t.normal * push;
                for ((tau, locked), col) in self.contact_tau.iter_mut().zip(&self.locked).zip(&jac)
                {
                    if !locked {
                        *tau += col.dot(&force);
                    }
                }
                self.contacts[ti].force = force;
            }
        }
        Ok(())
    }
}

/// The midpoint of the closest points of segments `a0 → a1` and `b0 → b1` (where two touching
/// pieces meet): the distance to a segment is convex along a line.
fn midpoint_between(
    a0: Vector3<f64>,
    a1: Vector3<f64>,
    b0: Vector3<f64>,
    b1: Vector3<f64>,
) -> Vector3<f64> {
    let at = |s: f64| a0 + (a1 - a0) * s;
    let (s_a, _) = pbt_collision::distance::minimum_on_unit(
        |s| pbt_collision::distance::point_segment_sq(&at(s), &b0, &b1),
        1e-10,
    );
    let p = at(s_a);
    let ab = b1 - b0;
    let s = if ab.norm_squared() > 0.0 {
        ((p - b0).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p + (b0 + ab * s)) * 0.5
}
