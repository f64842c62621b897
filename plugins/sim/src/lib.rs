//! The default driver plugin: a simulated PBT module.
//!
//! The physics is `pbt-world`'s: motors with their internal loops (position: PD + feed-forward,
//! velocity: P + feed-forward, torque), a current limit, an encoder (14 bits per motor turn
//! times the gear ratio by default), a thermal model (over-temperature fault above 80 °C),
//! optional Gaussian noise; the electromagnetic clutch (engages only at |θ| ≤
//! `clutch_tolerance_rad` with the scissor at rest, releases only when engaged; switching takes
//! `clutch_time_s` with θ locked); the rigid bodies with `pbt-dynamics`.
//!
//! With the arm's world process running (`pbt-sim-world`, which `pbt launch` starts;
//! `world = "auto"`, the default), the plugin is the module's window onto the world
//! (`pbt-world-link`, at the socket the host names): `write` sends the motors' setpoints there,
//! `read` returns the world's newest measurement of them, and the world couples every module
//! and the host arm. A world silent for [`WORLD_SILENT_MS`] while the plugin keeps polling is a
//! timeout fault (the host holds the module).
//!
//! Alone (`world = "off"`, or no world process in the namespace) the plugin steps a one-module
//! world: the unit on a fixed, upright base with the mass the config says it carries
//! (`load_kg`) at its end. Deterministic for a seed: time comes only from the host's
//! `period_ns`, noise from SplitMix64.
#![deny(missing_docs)]

use pbt_model::{ArmSpec, Mode, ModeString, MotorRef, MotorSpec, Size, UnitMotors, UnitSpec};
use pbt_plugin_sdk::{
    clutch, clutch_request, motor_mode, Commands, Config, CycleTime, Driver, DriverError, Feedback,
    HandOver, ModuleDescription, MotorCommand, MotorFeedback, MotorRole, MAX_MOTORS,
};
use pbt_world::{
    ClutchRequest, ClutchState, ModuleReading, MotorMode, Reading, Setpoint, World, WorldOptions,
};

pub use pbt_world::{MotorSettings, Noise, Settings, SplitMix64, WorldLink};

/// A world measurement older than this is a timeout fault; how long configure waits for the
/// world's first measurement (`world = "auto"` and `"required"`) `[ms]`.
pub use pbt_world_link::{WORLD_SILENT_MS, WORLD_WAIT_MS};

/// The simulated module.
pub struct SimDriver {
    desc: ModuleDescription,
    world: World,
    reading: ModuleReading,
    setpoints: Vec<Setpoint>,
    remote: Option<Remote>,
}

/// The module in the world process.
struct Remote {
    feed: pbt_world_link::WorldFeed,
    command: pbt_world_link::Command,
}

/// The one-unit arm a module alone stands for: its unit on a fixed base, its load as payload.
fn module_arm(d: &ModuleDescription) -> Result<ArmSpec, DriverError> {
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
    let mut spec = ArmSpec::from_units(&format!("module-{}", d.index), vec![]);
    let mut refs = |role: MotorRole| -> Vec<MotorRef> {
        d.motors_of(role)
            .map(|(i, m)| {
                let name = format!("motor-{i}");
                spec.motor_specs.insert(
                    name.clone(),
                    MotorSpec {
                        name: m.model.clone(),
                        gear_ratio: m.gear_ratio,
                        rated_torque_nm: m.rated_torque_nm,
                        peak_torque_nm: m.peak_torque_nm,
                        rated_speed_rpm: m.rated_speed_rad_s * 60.0 / std::f64::consts::TAU,
                        voltage_v: 0.0,
                        torque_constant_nm_per_a: m.torque_constant_nm_per_a,
                    },
                );
                MotorRef {
                    model: name,
                    bus: None,
                    id: None,
                }
            })
            .collect()
    };
    let base = refs(MotorRole::Base);
    let (linear, bending) = (refs(MotorRole::Linear), refs(MotorRole::Bending));
    if base.len() != 1 || linear.is_empty() || bending.is_empty() {
        return Err(DriverError::config(format!(
            "a PBT module needs 1 base, ≥1 linear and ≥1 bending motor; got {} / {} / {}",
            base.len(),
            linear.len(),
            bending.len()
        )));
    }
    // The ABI orders motors base, linear…, bending…; the world does the same.
    let in_order = d
        .motors
        .iter()
        .map(|m| m.role)
        .collect::<Vec<_>>()
        .windows(2)
        .all(|w| role_rank(w[0]) <= role_rank(w[1]));
    if !in_order {
        return Err(DriverError::config(
            "motors must be in the order base, linear…, bending…".to_string(),
        ));
    }
    u.motors = UnitMotors {
        base: base.into_iter().next().expect("checked: one base motor"),
        linear,
        bending,
    };
    spec.units = vec![u];
    spec.payload = d.load_kg.max(0.0);
    let mode = if d.mode0 == 1 {
        Mode::Bending
    } else {
        Mode::Prismatic
    };
    spec.modes = ModeString::new(vec![mode]).map_err(|e| DriverError::config(e.to_string()))?;
    spec.q0 = vec![d.phi0, d.theta0];
    Ok(spec)
}

fn role_rank(r: MotorRole) -> u8 {
    match r {
        MotorRole::Base => 0,
        MotorRole::Linear => 1,
        MotorRole::Bending => 2,
    }
}

/// A driver's motor command as the world's setpoint.
pub fn setpoint(c: &MotorCommand) -> Setpoint {
    Setpoint {
        mode: match c.mode {
            motor_mode::POSITION => MotorMode::Position,
            motor_mode::VELOCITY => MotorMode::Velocity,
            motor_mode::TORQUE => MotorMode::Torque,
            _ => MotorMode::Off,
        },
        position_rad: c.position_rad,
        velocity_rad_s: c.velocity_rad_s,
        torque_nm: c.torque_nm,
        max_velocity_rad_s: c.max_velocity_rad_s,
        max_torque_nm: c.max_torque_nm,
    }
}

/// A world's motor reading as a driver's feedback.
pub fn motor_feedback(r: &Reading) -> MotorFeedback {
    MotorFeedback {
        position_rad: r.position_rad,
        velocity_rad_s: r.velocity_rad_s,
        torque_nm: r.torque_nm,
        current_a: r.current_a as f32,
        temperature_c: r.temperature_c as f32,
        fault_flags: r.fault_flags,
        enabled: u32::from(r.enabled),
    }
}

/// The world's clutch as the ABI's code (sensed: the simulated clutch is the physical one).
pub fn clutch_code(c: Option<ClutchState>) -> u32 {
    match c {
        Some(ClutchState::Released) => clutch::RELEASED | clutch::SENSED,
        Some(ClutchState::Engaged) => clutch::ENGAGED | clutch::SENSED,
        Some(ClutchState::Moving { .. }) => clutch::MOVING | clutch::SENSED,
        None => clutch::UNKNOWN,
    }
}

/// The ABI's clutch request as the world's.
pub fn clutch_of(code: u32) -> ClutchRequest {
    match code {
        clutch_request::ENGAGE => ClutchRequest::Engage,
        clutch_request::RELEASE => ClutchRequest::Release,
        _ => ClutchRequest::Keep,
    }
}

/// Refuses commands a motor cannot follow: unknown modes, setpoints that are not finite.
pub fn check_commands(commands: &Commands, n_motors: usize) -> Result<(), DriverError> {
    if commands.n_motors as usize != n_motors {
        return Err(DriverError::other(format!(
            "{} motor commands for {n_motors} motors",
            commands.n_motors
        )));
    }
    for (i, c) in commands.motors().iter().enumerate() {
        if c.mode > motor_mode::TORQUE {
            return Err(DriverError::other(format!(
                "motor {i}: unknown mode {}",
                c.mode
            )));
        }
        let finite =
            c.position_rad.is_finite() && c.velocity_rad_s.is_finite() && c.torque_nm.is_finite();
        if !finite {
            return Err(DriverError::other(format!(
                "motor {i}: setpoint is not finite"
            )));
        }
    }
    Ok(())
}

impl SimDriver {
    /// True when the module runs in the world process (else alone).
    pub fn in_world(&self) -> bool {
        self.remote.is_some()
    }

    /// True θ `[rad]` (of the module alone).
    pub fn theta(&self) -> f64 {
        self.world.q()[1]
    }

    /// True φ `[rad]` (of the module alone).
    pub fn phi(&self) -> f64 {
        self.world.q()[0]
    }

    /// Simulated time `[s]`.
    pub fn time_s(&self) -> f64 {
        self.world.time_s()
    }

    fn physics(e: pbt_world::WorldError) -> DriverError {
        DriverError::hardware(format!("physics: {e}"))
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
        if desc.l <= 0.0 || desc.r_lin <= 0.0 || desc.r_rev <= 0.0 {
            return Err(DriverError::config(
                "l, r_lin and r_rev must be positive".to_string(),
            ));
        }
        let spec = module_arm(&desc)?;
        let options = WorldOptions {
            substeps_per_ms: settings.substeps,
            seed: settings.seed,
            ..WorldOptions::default()
        };
        let world = World::new(&spec, std::slice::from_ref(&settings), options)
            .map_err(|e| DriverError::config(e.to_string()))?;
        let remote = match (settings.world, desc.world_socket.as_deref()) {
            (WorldLink::Off, _) | (WorldLink::Auto, None) => None,
            (WorldLink::Required, None) => {
                return Err(DriverError::config(
                    "world = \"required\" but the host named no world socket".to_string(),
                ))
            }
            (link, Some(path)) => {
                let module = desc.index as u16;
                match pbt_world_link::WorldFeed::connect(std::path::Path::new(path), module) {
                    Ok(Some(feed)) => Some(Remote {
                        feed,
                        command: pbt_world_link::Command {
                            module,
                            ..pbt_world_link::Command::default()
                        },
                    }),
                    Ok(None) if link == WorldLink::Auto => None,
                    Ok(None) => {
                        return Err(DriverError::config(format!(
                            "world = \"required\": no world process answered at {path} within {WORLD_WAIT_MS} ms (start pbt-sim-world)"
                        )))
                    }
                    Err(e) => return Err(DriverError::config(e.to_string())),
                }
            }
        };
        Ok(Self {
            setpoints: vec![Setpoint::default(); desc.motors.len()],
            desc,
            world,
            reading: ModuleReading::default(),
            remote,
        })
    }

    fn takeover(&mut self, h: &HandOver) -> Result<(), DriverError> {
        if self.remote.is_some() {
            // The world holds the module's state; the hand-over agrees with it by construction.
            return Ok(());
        }
        let fb = h.feedback.motors();
        if fb.len() != self.desc.motors.len() {
            return Err(DriverError::other(format!(
                "hand-over has {} motors, this module {}",
                fb.len(),
                self.desc.motors.len()
            )));
        }
        let clutch_time = self
            .world
            .module(1)
            .map_or(0.05, |m| m.settings().clutch_time_s);
        let m = self.world.module_mut(1).expect("a one-module world");
        m.clutch = match h.clutch & 0xff {
            clutch::ENGAGED => ClutchState::Engaged,
            clutch::MOVING => ClutchState::Moving {
                engage: h.mode == 0,
                left_s: clutch_time,
            },
            _ => ClutchState::Released,
        };
        for (ms, f) in m.motors.iter_mut().zip(fb) {
            ms.position = f.position_rad;
            ms.velocity = f.velocity_rad_s;
            ms.temperature = f64::from(f.temperature_c);
        }
        let (q, qd) = m.joints_from_motors();
        if h.commands.n_motors as usize == fb.len() {
            let setpoints: Vec<Setpoint> = h.commands.motors().iter().map(setpoint).collect();
            m.command(&setpoints);
        } else {
            m.hold_here();
        }
        self.world.set_module_state(1, q, qd).map_err(Self::physics)
    }

    fn read(&mut self, time: &CycleTime, out: &mut Feedback) -> Result<(), DriverError> {
        if let Some(r) = &mut self.remote {
            return read_remote(r, time, out);
        }
        let period_s = (time.period_ns.min(1_000_000_000) as f64) * 1e-9;
        if period_s > 0.0 {
            self.world.step(period_s).map_err(Self::physics)?;
        }
        self.world
            .read_module(1, &mut self.reading)
            .map_err(Self::physics)?;
        out.stamp_ns = time.now_ns;
        out.n_motors = self.reading.motors.len() as u32;
        for (o, r) in out.motors.iter_mut().zip(&self.reading.motors) {
            *o = motor_feedback(r);
        }
        out.clutch = clutch_code(self.reading.clutch);
        out.fault_flags = self.reading.fault_flags;
        out.set_fault_text(&self.reading.fault_text);
        Ok(())
    }

    fn write(&mut self, time: &CycleTime, commands: &Commands) -> Result<(), DriverError> {
        check_commands(commands, self.desc.motors.len())?;
        if let Some(r) = &mut self.remote {
            r.command.cycle = time.cycle;
            r.command.clutch = clutch_of(commands.clutch);
            r.command.setpoints.clear();
            r.command
                .setpoints
                .extend(commands.motors().iter().map(setpoint));
            return r
                .feed
                .send(&r.command)
                .map_err(|e| DriverError::timeout(e.to_string()));
        }
        for (s, c) in self.setpoints.iter_mut().zip(commands.motors()) {
            *s = setpoint(c);
        }
        self.world
            .command_module(1, &self.setpoints, clutch_of(commands.clutch))
            .map_err(Self::physics)
    }
}

fn read_remote(r: &mut Remote, time: &CycleTime, out: &mut Feedback) -> Result<(), DriverError> {
    let s = r
        .feed
        .refresh(time.now_ns)
        .map_err(|e| DriverError::timeout(e.to_string()))?;
    out.stamp_ns = time.now_ns;
    out.n_motors = s.motors.len() as u32;
    for (o, m) in out.motors.iter_mut().zip(&s.motors) {
        *o = motor_feedback(m);
    }
    out.clutch = clutch_code(Some(s.clutch));
    out.fault_flags = s.fault_flags;
    out.set_fault_text(&s.fault_text);
    Ok(())
}

pbt_plugin_sdk::export_driver!(
    SimDriver,
    name = "sim",
    drives = "a simulated PBT module: motors, clutch and physics (pbt-world)"
);
