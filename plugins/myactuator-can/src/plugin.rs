//! The driver as a plugin of the driver host: [`CanDriver`] implements the SDK's
//! [`Driver`] trait over a [`ModuleDriver`], and `export_driver!`
//! exports it as `myactuator-can`.
//!
//! The transport is chosen by the config's `interface`: a SocketCAN interface (`can0`), `sim`
//! (a simulated bus inside the plugin, in real time, with motors made from the config) or
//! `sim:/path/to/socket` (a simulated bus served by another process, `pbt-can sim-bus`).
//!
//! Motor order, units and modes are the SDK's: base, linear…, bending…; output-shaft angles;
//! `POSITION` → 0xA4 (its velocity and torque feed-forward are not sent: the command has none;
//! its `max_torque_nm` is enforced by the driver from the measured torque, see
//! [`FaultReason::TorqueLimit`]),
//! `VELOCITY` → 0xA2, `TORQUE` → 0xA1 (limited by `max_torque_nm` when given), `OFF` → 0x80.
//! A module fault is an error status (`TIMEOUT` for a silent motor, `HARDWARE` otherwise) with
//! the reason as the message; the feedback's fault bits and text say the same.

use crate::config::{DriverConfig, Interface};
use crate::driver::{
    open_transport, sim_bus_for, ClutchRequest, ClutchState, DriverError as ModError, FaultReason,
    ModuleCommand, ModuleDriver, ModuleState, Phase, Setpoint,
};
use crate::sim::{SimBus, SimClock};
use crate::transport::Transport;
use crate::world::WorldCoupling;
use pbt_myactuator_protocol::ErrorFlags;
use pbt_plugin_sdk::{
    clutch, clutch_request, fault, motor_mode, Commands, Config, CycleTime, Driver, DriverError,
    Feedback, HandOver, Status, MAX_MOTORS,
};

/// The MyActuator CAN driver plugin.
pub struct CanDriver {
    driver: ModuleDriver<Box<dyn Transport>>,
    /// The in-process simulated bus, for `interface = "sim"`.
    sim: Option<SimBus>,
    /// Its motors moved by the arm's world process, when one runs (`[sim] world`).
    world: Option<WorldCoupling>,
}

impl std::fmt::Debug for CanDriver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CanDriver")
            .field("driver", &self.driver)
            .finish_non_exhaustive()
    }
}

/// The SDK error for a driver error.
pub fn sdk_error(e: &ModError) -> DriverError {
    let message = e.to_string();
    match e {
        ModError::Config(_) => DriverError::config(message),
        ModError::NoReply { .. } => DriverError::timeout(message),
        ModError::Fault(f)
            if matches!(
                f.reason,
                FaultReason::NoReply { .. } | FaultReason::ClutchNoReply { .. }
            ) =>
        {
            DriverError::timeout(message)
        }
        ModError::Fault(_) | ModError::Refused { .. } | ModError::Transport(_) => {
            DriverError::hardware(message)
        }
        ModError::Command { .. } => DriverError {
            status: Status::INVALID_ARGUMENT,
            message,
        },
        _ => DriverError::other(message),
    }
}

/// The SDK's fault bits for a motor's error flags.
pub fn motor_fault_bits(flags: ErrorFlags) -> u32 {
    let mut bits = 0;
    if flags.contains(ErrorFlags::OVER_TEMPERATURE) {
        bits |= fault::OVER_TEMPERATURE;
    }
    if flags.contains(ErrorFlags::OVER_CURRENT) {
        bits |= fault::OVER_CURRENT;
    }
    if flags.contains(ErrorFlags::ENCODER_CALIBRATION) {
        bits |= fault::ENCODER;
    }
    let other =
        ErrorFlags::OVER_TEMPERATURE | ErrorFlags::OVER_CURRENT | ErrorFlags::ENCODER_CALIBRATION;
    if flags.0 & !other != 0 {
        bits |= fault::DRIVER;
    }
    bits
}

/// The SDK's fault bits for a module fault.
pub fn module_fault_bits(reason: &FaultReason) -> u32 {
    match reason {
        FaultReason::NoReply { .. } | FaultReason::Silent { .. } => fault::COMM_TIMEOUT,
        FaultReason::MotorError { flags, .. } => motor_fault_bits(*flags),
        FaultReason::OverTemperature { .. } => fault::OVER_TEMPERATURE,
        FaultReason::TorqueLimit { .. } => fault::OVER_CURRENT,
        FaultReason::PairDisagreement { .. } => fault::PAIR_MISMATCH,
        FaultReason::ClutchNoReply { .. } | FaultReason::ClutchGpio { .. } => fault::CLUTCH,
        _ => fault::DRIVER,
    }
}

fn fill(state: &ModuleState, time: &CycleTime, out: &mut Feedback) {
    out.stamp_ns = time.now_ns;
    out.n_motors = state.motors.len().min(MAX_MOTORS) as u32;
    for (o, s) in out.motors.iter_mut().zip(&state.motors) {
        o.position_rad = s.paired_position_rad.unwrap_or(s.position_rad);
        o.velocity_rad_s = s.velocity_rad_s;
        o.torque_nm = s.torque_nm;
        o.current_a = s.current_a as f32;
        o.temperature_c = s.temperature_c as f32;
        o.fault_flags = motor_fault_bits(s.errors);
        o.enabled = u32::from(s.enabled);
    }
    out.clutch = match state.clutch {
        ClutchState::Unknown => clutch::UNKNOWN,
        ClutchState::Released => clutch::RELEASED,
        ClutchState::Engaged => clutch::ENGAGED,
        ClutchState::Switching { .. } => clutch::MOVING,
    } | if state.clutch_sensed {
        clutch::SENSED
    } else {
        0
    };
    match &state.fault {
        Some(f) => {
            out.fault_flags = module_fault_bits(&f.reason);
            out.set_fault_text(&f.reason.to_string());
        }
        None => {
            out.fault_flags = 0;
            out.set_fault_text("");
        }
    }
}

fn command(n: usize, c: &Commands) -> Result<ModuleCommand, DriverError> {
    let bad = |message: String| DriverError {
        status: Status::INVALID_ARGUMENT,
        message,
    };
    if c.n_motors as usize != n {
        return Err(bad(format!(
            "{} motor commands for a module of {n} motors",
            c.n_motors
        )));
    }
    let mut motors = Vec::with_capacity(n);
    for (i, m) in c.motors().iter().enumerate() {
        let finite = |what: &str, v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(format!("motor {i}: {what} is {v}")))
            }
        };
        motors.push(match m.mode {
            motor_mode::OFF => Setpoint::Off,
            motor_mode::POSITION => Setpoint::Position {
                position_rad: finite("position_rad", m.position_rad)?,
                max_velocity_rad_s: finite("max_velocity_rad_s", m.max_velocity_rad_s)?,
                max_torque_nm: finite("max_torque_nm", m.max_torque_nm)?,
            },
            motor_mode::VELOCITY => Setpoint::Velocity {
                velocity_rad_s: finite("velocity_rad_s", m.velocity_rad_s)?,
            },
            motor_mode::TORQUE => {
                let t = finite("torque_nm", m.torque_nm)?;
                let lim = finite("max_torque_nm", m.max_torque_nm)?.abs();
                Setpoint::Torque {
                    torque_nm: if lim > 0.0 { t.clamp(-lim, lim) } else { t },
                }
            }
            other => return Err(bad(format!("motor {i}: unknown mode {other}"))),
        });
    }
    let clutch = match c.clutch {
        clutch_request::KEEP => ClutchRequest::Keep,
        clutch_request::ENGAGE => ClutchRequest::Engage,
        clutch_request::RELEASE => ClutchRequest::Release,
        other => return Err(bad(format!("unknown clutch request {other}"))),
    };
    Ok(ModuleCommand { motors, clutch })
}

impl CanDriver {
    /// The driver inside.
    pub fn driver(&self) -> &ModuleDriver<Box<dyn Transport>> {
        &self.driver
    }

    /// The in-process simulated bus (`interface = "sim"`).
    pub fn sim_bus(&self) -> Option<&SimBus> {
        self.sim.as_ref()
    }

    /// True when the simulated motors move in the arm's world process.
    pub fn in_world(&self) -> bool {
        self.world.is_some()
    }
}

impl Driver for CanDriver {
    fn configure(config: &Config) -> Result<Self, DriverError> {
        let cfg = DriverConfig::from_table(config.table())
            .map_err(|e| DriverError::config(e.to_string()))?;
        let (transport, sim): (Box<dyn Transport>, _) = match cfg.interface {
            Interface::Sim => {
                let bus = sim_bus_for(&cfg, SimClock::real_time());
                (Box::new(bus.transport()), Some(bus))
            }
            _ => (open_transport(&cfg).map_err(|e| sdk_error(&e))?, None),
        };
        let world = match &sim {
            Some(bus) => match config.module() {
                Ok(desc) => WorldCoupling::connect(&cfg, &desc, bus)?,
                // A host that describes no module (a bare test harness): the bus alone.
                Err(_) => None,
            },
            None => None,
        };
        let driver = ModuleDriver::configure(cfg, transport).map_err(|e| sdk_error(&e))?;
        Ok(CanDriver { driver, sim, world })
    }

    fn takeover(&mut self, handover: &HandOver) -> Result<(), DriverError> {
        // Real motors are where they are (activate reads them), and so are the world's.
        // Simulated ones of a new instance alone start where the running module's were.
        if let (Some(bus), None) = (&self.sim, &self.world) {
            let fb = &handover.feedback;
            if fb.n_motors as usize == self.driver.config().n_motors() {
                for ((_, m), f) in self.driver.config().motors().zip(fb.motors()) {
                    if f.position_rad.is_finite() {
                        let wire = m.zero_offset_deg + m.direction * f.position_rad.to_degrees();
                        bus.motor(m.id.get(), |s| s.set_angle_deg(wire));
                    }
                }
            }
        }
        Ok(())
    }

    fn activate(&mut self) -> Result<(), DriverError> {
        self.driver.activate().map_err(|e| sdk_error(&e))
    }

    fn read(&mut self, time: &CycleTime, out: &mut Feedback) -> Result<(), DriverError> {
        if let (Some(w), Some(bus)) = (&mut self.world, &self.sim) {
            w.read(time.now_ns, bus)?;
        }
        let r = self.driver.read().map(|_| ());
        fill(self.driver.state(), time, out);
        if let Some(w) = &self.world {
            let (flags, text) = w.faults();
            if flags != 0 {
                out.fault_flags |= flags;
                out.set_fault_text(text);
            }
        }
        r.map_err(|e| sdk_error(&e))
    }

    fn write(&mut self, time: &CycleTime, commands: &Commands) -> Result<(), DriverError> {
        let cmd = command(self.driver.config().n_motors(), commands)?;
        let r = self.driver.write(&cmd).map_err(|e| sdk_error(&e));
        if let (Some(w), Some(bus)) = (&mut self.world, &self.sim) {
            let clutch = match cmd.clutch {
                ClutchRequest::Engage => pbt_world::ClutchRequest::Engage,
                ClutchRequest::Release => pbt_world::ClutchRequest::Release,
                ClutchRequest::Keep => pbt_world::ClutchRequest::Keep,
            };
            w.write(time.cycle, clutch, bus)?;
        }
        r
    }

    fn deactivate(&mut self, swap_out: bool) -> Result<(), DriverError> {
        self.driver.deactivate(!swap_out).map_err(|e| sdk_error(&e))
    }

    fn recover(&mut self) -> Result<(), DriverError> {
        // An error from a refused command leaves the driver active: make it safe first.
        if self.driver.phase() == Phase::Active {
            let _ = self.driver.deactivate(true);
        }
        self.driver.recover().map_err(|e| sdk_error(&e))
    }
}

pbt_plugin_sdk::export_driver!(
    CanDriver,
    name = "myactuator-can",
    drives = "MyActuator X-series motors over CAN (SocketCAN, or a simulated bus)"
);
