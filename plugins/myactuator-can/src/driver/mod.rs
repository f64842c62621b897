//! The module driver: lifecycle, the cyclic exchange with the motors, faults.
//!
//! Independent of the plugin ABI, so that it runs (and is tested) as plain Rust on any
//! [`Transport`]. Angles are at each motor's output shaft, after its direction and zero offset:
//! `position = direction · (wire angle − zero_offset)`, the convention of the driver SDK's
//! `MotorFeedback`. Motors are in the SDK's order: base, linear…, bending….
//!
//! # One cycle
//! [`ModuleDriver::write`] sends every request of the cycle at once: for each motor its command
//! (0xA4 / 0xA2 / 0xA1, or 0x9C when it keeps its last one), the multi-turn angle (0x92), and
//! every `status_every` cycles (staggered across motors) status 1 (0x9A, the error flags). The
//! two motors of a drive are adjacent, so they get their commands in the same cycle, back to back
//! on the bus. [`ModuleDriver::read`] takes whatever replies have arrived without waiting; a
//! request unanswered after `reply_timeout` faults the module. Motors answer in about 2 ms: a
//! driver that waited for each reply in turn would reach ~500 Hz per motor; this one keeps
//! several cycles in flight. [`ModuleDriver::cycle`] does both and waits for the cycle's replies
//! (tests, tools, and loops slower than the reply latency).
//!
//! # Faults
//! A missing reply, an error flag in status 1, a temperature over `max_temperature_c`, two
//! motors of a drive disagreeing by more than `pair_tolerance_deg`, or a clutch that does not
//! answer put the module in the fault state with the reason ([`FaultReason`]). The driver then
//! holds every motor where it was (or stops and brakes it, `fault_action = "brake"`), keeps
//! reading, and refuses commands until [`ModuleDriver::recover`] finds every motor answering
//! and healthy.
//!
//! # Files
//! This file holds [`ModuleDriver`] and its lifecycle (configure, activate, deactivate, recover,
//! raising a fault). `types.rs`: the public types; `exchange.rs`: sending requests and matching
//! replies; `cycle.rs`: the cyclic write / read; `health.rs`: the checks on what was measured;
//! `pid.rs`: PID set-up by firmware; `setup.rs`: opening the bus a config names.

mod cycle;
mod exchange;
mod health;
mod pid;
mod setup;
mod types;

pub use pid::pid_layout_for_firmware;
pub use setup::{open_transport, sim_bus_for};
pub use types::{
    BusStats, ClutchRequest, ClutchState, DriveState, DriverError, Fault, FaultReason,
    MissingReply, ModuleCommand, ModuleState, MotorLabel, MotorState, Phase, Setpoint,
};

use crate::config::{DriverConfig, FaultAction, MotorConfig, PidLayoutChoice};
use crate::transport::Transport;
use pbt_myactuator_protocol::{Command, ErrorFlags, FirmwareDate, ModelName, Reply, Request};
use std::fmt;
use std::time::Duration;

/// What a pending request waits for an answer from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    Motor {
        idx: usize,
        command: Command,
    },
    Io {
        engage: bool,
    },
    /// A read of the clutch sensor's input on the IO node.
    IoInput,
}

/// A request sent and not yet answered.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    target: Target,
    cycle: u64,
    deadline: Duration,
    /// A missing reply faults the module (false for the fault action's own frames).
    critical: bool,
}

/// A motor's run-time bookkeeping next to its config.
struct MotorRt {
    cfg: MotorConfig,
    drive: usize,
    last_wire_deg: f64,
    off_sent: bool,
    commanded: bool,
    /// Torque limit of the position command in force `[N·m]` (0 = none).
    torque_limit_nm: f64,
    /// Replies in a row whose torque was above that limit.
    over_torque: u32,
}

/// The driver of one module's MyActuator motors on one bus.
pub struct ModuleDriver<T: Transport> {
    cfg: DriverConfig,
    bus: T,
    motors: Vec<MotorRt>,
    state: ModuleState,
    pending: Vec<Pending>,
    phase: Phase,
    clutch_target: Option<bool>,
    /// Bus time of the last cycle that sent frames (the motors' watchdog counts from it).
    last_sent: Option<Duration>,
}

impl<T: Transport> fmt::Debug for ModuleDriver<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ModuleDriver")
            .field("bus", &self.bus.name())
            .field("phase", &self.phase)
            .field("state", &self.state)
            .finish_non_exhaustive()
    }
}

fn wire_to_rad(m: &MotorConfig, wire_deg: f64) -> f64 {
    (m.direction * (wire_deg - m.zero_offset_deg)).to_radians()
}

fn rad_to_wire(m: &MotorConfig, rad: f64) -> f64 {
    m.zero_offset_deg + m.direction * rad.to_degrees()
}

impl<T: Transport> ModuleDriver<T> {
    /// Configures the module on `bus`: reads every motor's model, firmware, status and angle,
    /// picks each motor's PID layout, writes the configured PID gains (refusing when the layout
    /// is not known), and checks that paired motors agree. Blocks for a few reply times.
    pub fn configure(cfg: DriverConfig, bus: T) -> Result<ModuleDriver<T>, DriverError> {
        let mut motors = Vec::new();
        let mut states = Vec::new();
        let mut drives = Vec::new();
        for (di, d) in cfg.drives.iter().enumerate() {
            drives.push(DriveState {
                kind: d.kind,
                position_rad: 0.0,
                velocity_rad_s: 0.0,
                torque_nm: 0.0,
                disagreement_rad: 0.0,
            });
            for (k, m) in d.motors.iter().enumerate() {
                motors.push(MotorRt {
                    cfg: m.clone(),
                    drive: di,
                    last_wire_deg: m.zero_offset_deg,
                    off_sent: false,
                    commanded: false,
                    torque_limit_nm: 0.0,
                    over_torque: 0,
                });
                states.push(MotorState {
                    label: MotorLabel {
                        id: m.id,
                        drive: d.kind,
                        place: k + 1,
                        of: d.motors.len(),
                    },
                    position_rad: 0.0,
                    velocity_rad_s: 0.0,
                    torque_nm: 0.0,
                    current_a: 0.0,
                    temperature_c: 0.0,
                    errors: ErrorFlags::NONE,
                    brake_released: None,
                    voltage_v: None,
                    enabled: false,
                    position_cycle: None,
                    paired_position_rad: None,
                    paired_cycle: None,
                    model: ModelName::default(),
                    firmware: FirmwareDate::default(),
                    pid_layout: None,
                    pid: Vec::new(),
                });
            }
        }
        let mut d = ModuleDriver {
            cfg,
            bus,
            motors,
            state: ModuleState {
                cycle: 0,
                motors: states,
                drives,
                clutch: ClutchState::Unknown,
                clutch_sensed: false,
                fault: None,
                stats: BusStats::default(),
            },
            pending: Vec::new(),
            phase: Phase::Inactive,
            clutch_target: None,
            last_sent: None,
        };
        let all: Vec<usize> = (0..d.motors.len()).collect();
        let mut reqs = Vec::new();
        for &i in &all {
            for r in [
                Request::ReadModel,
                Request::ReadFirmwareDate,
                Request::ReadStatus1,
                Request::ReadMultiTurnAngle,
            ] {
                reqs.push((i, r));
            }
        }
        for (i, r) in d.exchange("configure", &reqs)? {
            d.apply(i, &r, 0);
        }
        for i in all.clone() {
            let layout = match d.cfg.pid_layout {
                PidLayoutChoice::Fixed(l) => Some(l),
                PidLayoutChoice::Auto => pid_layout_for_firmware(d.state.motors[i].firmware),
            };
            d.state.motors[i].pid_layout = layout;
        }
        d.configure_pid()?;
        d.update_drives();
        d.check_pairs_now("configure")?;
        Ok(d)
    }

    /// The configuration.
    pub fn config(&self) -> &DriverConfig {
        &self.cfg
    }

    /// The bus.
    pub fn transport(&self) -> &T {
        &self.bus
    }

    /// The lifecycle phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The state as last measured.
    pub fn state(&self) -> &ModuleState {
        &self.state
    }

    /// The fault, while in the fault state.
    pub fn fault(&self) -> Option<&Fault> {
        self.state.fault.as_ref()
    }

    fn label(&self, i: usize) -> MotorLabel {
        self.state.motors[i].label
    }

    fn require(&self, call: &'static str, ok: &[Phase]) -> Result<(), DriverError> {
        if ok.contains(&self.phase) {
            Ok(())
        } else {
            Err(DriverError::WrongPhase {
                call,
                phase: self.phase.name(),
            })
        }
    }

    /// Inactive → Active: checks every motor's status, arms the comm-loss watchdog (0xB3), holds
    /// each motor where it is (0xA4) and releases the brakes (0x77).
    pub fn activate(&mut self) -> Result<(), DriverError> {
        self.require("activate", &[Phase::Inactive])?;
        let n = self.motors.len();
        let mut reqs = Vec::new();
        for i in 0..n {
            reqs.push((i, Request::ReadStatus1));
            reqs.push((i, Request::ReadMultiTurnAngle));
        }
        for (i, r) in self.exchange("activate", &reqs)? {
            self.apply(i, &r, self.state.cycle);
        }
        self.update_drives();
        self.check_health_now("activate")?;
        self.check_pairs_now("activate")?;
        let ms = self.cfg.comm_watchdog_ms;
        let reqs: Vec<_> = (0..n)
            .map(|i| (i, Request::SetCommWatchdog { timeout_ms: ms }))
            .collect();
        for (i, r) in self.exchange("activate (arming the comm-loss watchdog)", &reqs)? {
            if r != (Reply::CommWatchdog { timeout_ms: ms }) {
                return Err(DriverError::Refused {
                    during: "activate",
                    reason: format!(
                        "{} answered {r:?} to arming its comm-loss watchdog at {ms} ms",
                        self.label(i)
                    ),
                });
            }
        }
        let mut reqs = Vec::new();
        for i in 0..n {
            reqs.push((i, self.hold_request(i)?));
        }
        for (i, r) in self.exchange("activate (holding position)", &reqs)? {
            self.apply(i, &r, self.state.cycle);
        }
        let reqs: Vec<_> = (0..n)
            .filter(|&i| self.motors[i].cfg.has_brake)
            .map(|i| (i, Request::BrakeRelease))
            .collect();
        self.exchange("activate (releasing the brakes)", &reqs)?;
        for i in 0..n {
            self.motors[i].commanded = true;
            self.motors[i].off_sent = false;
            self.state.motors[i].enabled = true;
            self.state.motors[i].brake_released = Some(true);
        }
        self.phase = Phase::Active;
        self.last_sent = Some(self.bus.now());
        Ok(())
    }

    fn hold_request(&self, i: usize) -> Result<Request, DriverError> {
        Ok(Request::position(
            self.motors[i].last_wire_deg,
            self.cfg.speed_limit_dps,
        )?)
    }

    /// Active (or fault) → Inactive. With `make_safe` (an ordinary stop): stop (0x81), lock the
    /// brakes (0x78), turn the outputs off (0x80) and disarm the watchdog. Without (a hot swap
    /// hands the running motors to another driver): send nothing, leave everything as it is.
    pub fn deactivate(&mut self, make_safe: bool) -> Result<(), DriverError> {
        self.require("deactivate", &[Phase::Active, Phase::Fault])?;
        self.pending.clear();
        self.phase = Phase::Inactive;
        if !make_safe {
            return Ok(());
        }
        let n = self.motors.len();
        let mut first_err = None;
        let steps: [(&'static str, Request, bool); 4] = [
            ("deactivate (stop)", Request::Stop, false),
            ("deactivate (locking the brakes)", Request::BrakeLock, true),
            ("deactivate (output off)", Request::Shutdown, false),
            (
                "deactivate (disarming the watchdog)",
                Request::SetCommWatchdog { timeout_ms: 0 },
                false,
            ),
        ];
        for (during, req, brake_only) in steps {
            let reqs: Vec<_> = (0..n)
                .filter(|&i| !brake_only || self.motors[i].cfg.has_brake)
                .map(|i| (i, req))
                .collect();
            // Every step is tried, even when a motor is silent: the others still get safe.
            if let Err(e) = self.exchange(during, &reqs) {
                first_err.get_or_insert(e);
            }
        }
        for (m, s) in self.motors.iter_mut().zip(&mut self.state.motors) {
            m.commanded = false;
            s.enabled = false;
            if m.cfg.has_brake {
                s.brake_released = Some(false);
            }
        }
        match first_err {
            None => Ok(()),
            Some(e) => Err(e),
        }
    }

    /// Fault → Inactive when every motor answers, reports no error flag, is below the
    /// temperature limit and agrees with its pair; otherwise the reason it still fails.
    pub fn recover(&mut self) -> Result<(), DriverError> {
        self.require("recover", &[Phase::Fault, Phase::Inactive])?;
        let n = self.motors.len();
        let mut reqs = Vec::new();
        for i in 0..n {
            reqs.push((i, Request::ReadStatus1));
            reqs.push((i, Request::ReadMultiTurnAngle));
        }
        let replies = self.exchange("recover", &reqs)?;
        self.state.cycle += 1;
        for (i, r) in replies {
            self.apply(i, &r, self.state.cycle);
        }
        self.update_drives();
        self.check_health_now("recover")?;
        self.check_pairs_now("recover")?;
        self.state.fault = None;
        self.phase = Phase::Inactive;
        Ok(())
    }

    fn raise(&mut self, reason: FaultReason) {
        if self.phase == Phase::Fault {
            return;
        }
        self.phase = Phase::Fault;
        self.state.fault = Some(Fault {
            cycle: self.state.cycle,
            reason,
        });
        // The fault action's frames are not waited for: a dead motor must not block the others.
        for i in 0..self.motors.len() {
            let reqs = match self.cfg.fault_action {
                FaultAction::Hold => match self.hold_request(i) {
                    Ok(r) => vec![r],
                    Err(_) => vec![Request::Stop],
                },
                FaultAction::Brake => {
                    if self.motors[i].cfg.has_brake {
                        vec![Request::Stop, Request::BrakeLock]
                    } else {
                        vec![Request::Stop]
                    }
                }
            };
            for r in reqs {
                let _ = self.send_motor(i, &r, false);
            }
        }
    }

    fn fault_error(&self) -> DriverError {
        match &self.state.fault {
            Some(f) => DriverError::Fault(f.clone()),
            None => DriverError::WrongPhase {
                call: "read",
                phase: self.phase.name(),
            },
        }
    }
}
