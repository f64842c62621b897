//! The driver behind the driver SDK's C ABI (`dynamixel`): [`DxlDriver`] implements the SDK's
//! [`Driver`] over [`Servos`].
//!
//! Motor order and units are the SDK's (base, linear…, bending…; horn angles). `POSITION` →
//! Goal Position with Profile Velocity from `max_velocity_rad_s`; `OFF` → torque off.
//! `VELOCITY` and `TORQUE` are refused: the servos run in position control mode, and changing
//! the mode is an EEPROM write with the torque off. A fault is an error status (`TIMEOUT` for a
//! silent servo, `HARDWARE` for a servo's error) with the reason as the message.
//!
//! The clutch: Dynamixel servos have no output for one, so on real servos the module stays in
//! its configured mode and a switch request is refused; on simulated servos with a world the
//! request goes to the world, whose clutch is reported.

use pbt_dynamixel_protocol::sim::{SimBus, SimServo};
use pbt_dynamixel_protocol::Id;
use pbt_plugin_sdk::{
    clutch, clutch_request, fault, motor_mode, Commands, Config, CycleTime, Driver, DriverError,
    Feedback, HandOver, MotorRole, Status, MAX_MOTORS,
};
use pbt_world::{ClutchRequest, ClutchState};

use crate::config::{DriverConfig, PortKind};
use crate::line::{Line, SerialLine, SimLine};
use crate::servos::{Goal, ServoError, Servos, A_PER_UNIT, RAD_S_PER_UNIT};
use crate::world::WorldCoupling;

/// The Dynamixel driver plugin.
#[derive(Debug)]
pub struct DxlDriver {
    servos: Servos,
    world: Option<WorldCoupling>,
    goals: Vec<Goal>,
    clutch_request: u32,
    /// The configured mode's clutch code (real servos: no clutch to switch).
    fixed_clutch: u32,
    last_ns: Option<u64>,
    fault_text: Option<String>,
}

/// The SDK error for a servo error.
pub fn sdk_error(e: &ServoError) -> DriverError {
    let message = format!("dynamixel: {e}");
    match e {
        ServoError::Config(_) => DriverError::config(message),
        ServoError::NoReply(_) => DriverError::timeout(message),
        ServoError::Hardware(_) | ServoError::Line(_) => DriverError::hardware(message),
        ServoError::Command(_) => DriverError {
            status: Status::INVALID_ARGUMENT,
            message,
        },
    }
}

/// The motor angles of the module's initial pose (base φ₀; the linear drive at r_lin·θ₀/2 in
/// prismatic mode, the bending drive at r_rev·θ₀ in bending mode).
fn initial_angles(cfg: &DriverConfig) -> Vec<f64> {
    let d = &cfg.module;
    d.motors
        .iter()
        .map(|m| match m.role {
            MotorRole::Base => d.phi0,
            MotorRole::Linear if d.mode0 == 0 => d.r_lin * d.theta0 / 2.0,
            MotorRole::Bending if d.mode0 == 1 => d.r_rev * d.theta0,
            _ => 0.0,
        })
        .collect()
}

fn sim_line(cfg: &DriverConfig) -> Result<Line, DriverError> {
    let mut bus = SimBus::new();
    for (s, angle) in cfg.servos.iter().zip(initial_angles(cfg)) {
        let id = Id::new(s.id).map_err(|e| DriverError::config(e.to_string()))?;
        let at =
            s.zero_counts + (s.direction * angle / crate::servos::RAD_PER_COUNT).round() as i64;
        let mut servo = SimServo::new(s.model_number, id, at as i32)
            .ok_or_else(|| DriverError::config(format!("no simulated {}", s.model)))?;
        // Set up as for a 1 kHz cycle: the configured baud rate, Return Delay Time 0.
        servo.preset(8, &[cfg.baud_value()]);
        servo.preset(9, &[0]);
        bus.add(servo);
    }
    let line = SimLine::new(bus, cfg.baud).map_err(|e| DriverError::config(e.to_string()))?;
    Ok(Line::Sim(Box::new(line)))
}

impl DxlDriver {
    fn fill(&self, time: &CycleTime, out: &mut Feedback) {
        let cfg = self.servos.config();
        out.stamp_ns = time.now_ns;
        out.n_motors = cfg.servos.len().min(MAX_MOTORS) as u32;
        for (i, (o, s)) in out.motors.iter_mut().zip(self.servos.state()).enumerate() {
            let servo = &cfg.servos[i];
            o.position_rad = self.servos.angle_of(i, s.position);
            o.velocity_rad_s = servo.direction * s.velocity as f64 * RAD_S_PER_UNIT;
            let amps =
                if servo.model_number == pbt_dynamixel_protocol::control_table::model::XM430_W350 {
                    servo.direction * s.current as f64 * A_PER_UNIT
                } else {
                    0.0
                };
            o.current_a = amps as f32;
            o.torque_nm = amps * servo.torque_constant_nm_per_a;
            o.temperature_c = s.temperature as f32;
            o.enabled = u32::from(s.torque_on);
            o.fault_flags = hardware_bits(s.hardware_error);
        }
        out.clutch = match &self.world {
            Some(w) => match w.clutch() {
                ClutchState::Released => clutch::RELEASED | clutch::SENSED,
                ClutchState::Engaged => clutch::ENGAGED | clutch::SENSED,
                ClutchState::Moving { .. } => clutch::MOVING | clutch::SENSED,
            },
            None => self.fixed_clutch,
        };
        let (bits, text) = self.world.as_ref().map_or((0, ""), |w| w.faults());
        out.fault_flags = bits | out.motors().iter().fold(0, |a, m| a | m.fault_flags);
        out.set_fault_text(self.fault_text.as_deref().unwrap_or(text));
    }
}

/// The SDK's fault bits for Hardware Error Status bits.
pub fn hardware_bits(bits: u8) -> u32 {
    let mut f = 0;
    if bits & 0x04 != 0 {
        f |= fault::OVER_TEMPERATURE;
    }
    if bits & 0x08 != 0 {
        f |= fault::ENCODER;
    }
    if bits & 0x20 != 0 {
        f |= fault::OVER_CURRENT;
    }
    if bits & !(0x04 | 0x08 | 0x20) != 0 {
        f |= fault::DRIVER;
    }
    f
}

impl Driver for DxlDriver {
    fn configure(config: &Config) -> Result<Self, DriverError> {
        let cfg = DriverConfig::parse(config)?;
        let mut line = match &cfg.port {
            PortKind::Device(p) => Line::Serial(
                SerialLine::open(p, cfg.baud).map_err(|e| DriverError::config(e.to_string()))?,
            ),
            PortKind::Sim => sim_line(&cfg)?,
        };
        let world = match line.sim() {
            Some(bus) => WorldCoupling::connect(&cfg, bus)?,
            None => None,
        };
        let fixed_clutch = if cfg.module.mode0 == 1 {
            clutch::ENGAGED
        } else {
            clutch::RELEASED
        };
        let n = cfg.servos.len();
        let servos = Servos::configure(cfg, line).map_err(|e| sdk_error(&e))?;
        Ok(DxlDriver {
            servos,
            world,
            goals: vec![Goal::Off; n],
            clutch_request: clutch_request::KEEP,
            fixed_clutch,
            last_ns: None,
            fault_text: None,
        })
    }

    fn takeover(&mut self, h: &HandOver) -> Result<(), DriverError> {
        // Simulated servos without a world start where the running module is; real servos (and
        // a world) know where they are.
        if self.world.is_some() {
            return Ok(());
        }
        let moves: Vec<(u8, i64)> = h
            .feedback
            .motors()
            .iter()
            .enumerate()
            .take(self.servos.config().servos.len())
            .map(|(i, m)| {
                (
                    self.servos.config().servos[i].id,
                    self.servos.counts_of(i, m.position_rad),
                )
            })
            .collect();
        if let Some(bus) = self.servos.line().sim() {
            for (id, counts) in moves {
                if let Some(s) = bus.servo(id) {
                    s.place(counts as f64);
                }
            }
        }
        Ok(())
    }

    fn activate(&mut self) -> Result<(), DriverError> {
        self.fault_text = None;
        if let (Some(w), Some(bus)) = (self.world.as_mut(), self.servos.line().sim()) {
            w.read(pbt_plugin_sdk::monotonic_ns(), bus)?;
        }
        self.servos.activate().map_err(|e| sdk_error(&e))?;
        let n = self.servos.config().servos.len();
        self.goals = (0..n)
            .map(|i| Goal::Position {
                angle_rad: self.servos.angle_of(i, self.servos.state()[i].position),
                max_velocity_rad_s: 0.0,
            })
            .collect();
        Ok(())
    }

    fn read(&mut self, time: &CycleTime, out: &mut Feedback) -> Result<(), DriverError> {
        let dt = self.last_ns.map_or(time.period_ns as f64 * 1e-9, |l| {
            time.now_ns.saturating_sub(l) as f64 * 1e-9
        });
        self.last_ns = Some(time.now_ns);
        match (self.world.as_mut(), self.servos.line().sim()) {
            (Some(w), Some(bus)) => w.read(time.now_ns, bus)?,
            (None, Some(bus)) => bus.advance(dt.min(0.05)),
            _ => {}
        }
        let polled = self.servos.poll();
        self.fill(time, out);
        if let Err(e) = polled {
            let err = sdk_error(&e);
            out.fault_flags |= match e {
                ServoError::NoReply(_) => fault::COMM_TIMEOUT,
                _ => fault::DRIVER,
            };
            out.set_fault_text(&err.message);
            self.fault_text = Some(err.message.clone());
            return Err(err);
        }
        Ok(())
    }

    fn write(&mut self, time: &CycleTime, commands: &Commands) -> Result<(), DriverError> {
        let n = self.servos.config().servos.len();
        if commands.n_motors as usize != n {
            return Err(DriverError::other(format!(
                "{} motor commands for {n} servos",
                commands.n_motors
            )));
        }
        for (i, c) in commands.motors().iter().enumerate() {
            self.goals[i] = match c.mode {
                motor_mode::OFF => Goal::Off,
                motor_mode::POSITION => Goal::Position {
                    angle_rad: c.position_rad,
                    max_velocity_rad_s: if c.max_velocity_rad_s.is_finite() {
                        c.max_velocity_rad_s.max(0.0)
                    } else {
                        f64::NAN
                    },
                },
                m => {
                    return Err(DriverError {
                        status: Status::INVALID_ARGUMENT,
                        message: format!(
                            "dynamixel: motor {i}: mode {m} ({}) — the servos run in position control; only POSITION and OFF are driven",
                            if m == motor_mode::VELOCITY { "VELOCITY" } else if m == motor_mode::TORQUE { "TORQUE" } else { "unknown" }
                        ),
                    })
                }
            };
        }
        let request = commands.clutch;
        if request != clutch_request::KEEP && self.world.is_none() {
            let wanted = if request == clutch_request::ENGAGE {
                clutch::ENGAGED
            } else {
                clutch::RELEASED
            };
            if wanted != self.fixed_clutch {
                return Err(DriverError {
                    status: Status::INVALID_ARGUMENT,
                    message: "dynamixel: this driver has no clutch output: the module stays in its configured mode".to_string(),
                });
            }
        }
        self.clutch_request = request;
        self.servos
            .start_cycle(&self.goals)
            .map_err(|e| sdk_error(&e))?;
        if let (Some(w), Some(bus)) = (self.world.as_mut(), self.servos.line().sim()) {
            let c = match self.clutch_request {
                clutch_request::ENGAGE => ClutchRequest::Engage,
                clutch_request::RELEASE => ClutchRequest::Release,
                _ => ClutchRequest::Keep,
            };
            w.write(time.cycle, c, bus)?;
        }
        Ok(())
    }

    fn deactivate(&mut self, swap_out: bool) -> Result<(), DriverError> {
        self.servos.deactivate(!swap_out).map_err(|e| sdk_error(&e))
    }

    fn recover(&mut self) -> Result<(), DriverError> {
        self.fault_text = None;
        let _ = self.servos.deactivate(true);
        Ok(())
    }
}

pbt_plugin_sdk::export_driver!(
    DxlDriver,
    name = "dynamixel",
    drives = "Dynamixel X-series servos (Protocol 2.0) on a serial port, or simulated on a pseudo-terminal"
);
