//! The simulated bus's motors moved by the arm's world process (`interface = "sim"` with a
//! world running; `[sim] world`): the bus and its motors keep the protocol — every request the
//! driver sends is framed, arbitrated, answered with its latency, the modes, brakes, watchdog,
//! errors and encoders are the motors' — while the motion is the world's coupled physics. Each
//! cycle the motors' modes go to the world as setpoints over `pbt-world-link`, and the world's
//! measurement of them comes back as what the motors report.

use crate::config::{DriverConfig, SimWorld};
use crate::sim::{SimBus, SimMode};
use pbt_plugin_sdk::{DriverError, ModuleDescription};
use pbt_world::{ClutchRequest, ClutchState, MotorMode, Setpoint};
use pbt_world_link::{Command, WorldFeed};
pub use pbt_world_link::{WORLD_SILENT_MS, WORLD_WAIT_MS};
use std::path::Path;

/// One motor of the bus as the world sees it.
#[derive(Debug, Clone, Copy)]
struct Coupled {
    id: u8,
    zero_deg: f64,
    direction: f64,
    torque_constant: f64,
    max_speed_dps: f64,
    /// Where the world holds it while its brake is locked (the world has no brakes).
    braked_at: Option<f64>,
}

/// The coupling of one module's simulated bus to the world process.
pub struct WorldCoupling {
    feed: WorldFeed,
    command: Command,
    motors: Vec<Coupled>,
    /// The IO node whose simulated clutch the world's clutch sets.
    clutch_node: Option<u16>,
}

impl std::fmt::Debug for WorldCoupling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorldCoupling")
            .field("module", &self.command.module)
            .field("motors", &self.motors.len())
            .finish_non_exhaustive()
    }
}

impl WorldCoupling {
    /// Connects module `desc.index` to the world the host names, when `[sim] world` asks for
    /// it and one answers; puts the bus's motors in the world's hands at the world's pose.
    pub fn connect(
        cfg: &DriverConfig,
        desc: &ModuleDescription,
        bus: &SimBus,
    ) -> Result<Option<WorldCoupling>, DriverError> {
        let path = match (cfg.sim.world, desc.world_socket.as_deref()) {
            (SimWorld::Off, _) | (SimWorld::Auto, None) => return Ok(None),
            (SimWorld::Required, None) => {
                return Err(DriverError::config(
                    "sim.world = \"required\" but the host named no world socket".to_string(),
                ))
            }
            (_, Some(p)) => p,
        };
        if desc.motors.len() != cfg.n_motors() {
            return Err(DriverError::config(format!(
                "the arm config gives module {} {} motors, the driver config {}",
                desc.index,
                desc.motors.len(),
                cfg.n_motors()
            )));
        }
        let module = desc.index as u16;
        let feed = match WorldFeed::connect(Path::new(path), module) {
            Ok(Some(f)) => f,
            Ok(None) if cfg.sim.world == SimWorld::Auto => return Ok(None),
            Ok(None) => {
                return Err(DriverError::config(format!(
                    "sim.world = \"required\": no world process answered at {path} within {WORLD_WAIT_MS} ms (start pbt-sim-world)"
                )))
            }
            Err(e) => return Err(DriverError::config(e.to_string())),
        };
        if feed.latest().motors.len() != cfg.n_motors() {
            return Err(DriverError::config(format!(
                "the world simulates {} motors for module {module}, the driver config has {}",
                feed.latest().motors.len(),
                cfg.n_motors()
            )));
        }
        let motors = cfg
            .motors()
            .zip(&desc.motors)
            .map(|((_, m), d)| Coupled {
                id: m.id.get(),
                zero_deg: m.zero_offset_deg,
                direction: m.direction,
                torque_constant: d.torque_constant_nm_per_a,
                max_speed_dps: bus
                    .motor(m.id.get(), |s| s.spec().max_speed_dps)
                    .unwrap_or(f64::INFINITY),
                braked_at: None,
            })
            .collect();
        let clutch_node = match &cfg.clutch {
            crate::clutch::ClutchOutput::IoNode { request_id, .. } => Some(*request_id),
            _ => None,
        };
        let w = WorldCoupling {
            feed,
            command: Command {
                module,
                ..Command::default()
            },
            motors,
            clutch_node,
        };
        for m in &w.motors {
            bus.motor(m.id, |s| s.set_external(true));
        }
        w.show(bus);
        Ok(Some(w))
    }

    /// Takes the world's newest measurement into the bus's motors (and its clutch); a world
    /// silent for [`WORLD_SILENT_MS`] is a timeout.
    ///
    /// Only a new step is shown: between two, the motors go on at the measured speed from the
    /// same snapshot, so that the two motors of a drive, read at different moments, agree. A
    /// stale snapshot shown again every cycle pulled each motor back to it, and a pair read on
    /// either side of that cycle disagreed by the speed times the time since (on a loaded
    /// machine enough to latch the host's 0.02 rad pair fault).
    pub fn read(&mut self, now_ns: u64, bus: &SimBus) -> Result<(), DriverError> {
        let before = self.feed.latest().step;
        let step = self
            .feed
            .refresh(now_ns)
            .map_err(|e| DriverError::timeout(e.to_string()))?
            .step;
        if step != before {
            self.show(bus);
        }
        Ok(())
    }

    fn show(&self, bus: &SimBus) {
        for (m, r) in self.motors.iter().zip(&self.feed.latest().motors) {
            let angle = m.zero_deg + m.direction * r.position_rad.to_degrees();
            let speed = m.direction * r.velocity_rad_s.to_degrees();
            let iq = m.direction * r.current_a;
            bus.motor(m.id, |s| s.set_measured(angle, speed, iq, r.temperature_c));
        }
        if let Some(node) = self.clutch_node {
            match self.feed.latest().clutch {
                ClutchState::Engaged => bus.set_io_clutch_engaged(node, true),
                ClutchState::Released => bus.set_io_clutch_engaged(node, false),
                ClutchState::Moving { .. } => {}
            }
        }
    }

    /// The world's fault bits for the module (a contact that stopped the arm) and their text.
    pub fn faults(&self) -> (u32, &str) {
        let s = self.feed.latest();
        (s.fault_flags, &s.fault_text)
    }

    /// Sends the motors' modes as they are now to the world as setpoints, with the host's
    /// clutch request.
    pub fn write(
        &mut self,
        cycle: u64,
        clutch: ClutchRequest,
        bus: &SimBus,
    ) -> Result<(), DriverError> {
        self.command.cycle = cycle;
        self.command.clutch = clutch;
        self.command.setpoints.clear();
        for (m, r) in self.motors.iter_mut().zip(&self.feed.latest().motors) {
            let (mode, brake_released) = bus
                .motor(m.id, |s| (s.mode(), s.brake_released()))
                .unwrap_or((SimMode::Off, false));
            let hold = |at: f64| Setpoint {
                mode: MotorMode::Position,
                position_rad: at,
                ..Setpoint::default()
            };
            let dir = m.direction;
            let setpoint = if !brake_released {
                let at = *m.braked_at.get_or_insert(r.position_rad);
                hold(at)
            } else {
                m.braked_at = None;
                match mode {
                    SimMode::Off => Setpoint {
                        mode: MotorMode::Off,
                        ..Setpoint::default()
                    },
                    SimMode::Position {
                        target_deg,
                        max_speed_dps,
                    } => Setpoint {
                        mode: MotorMode::Position,
                        position_rad: dir * (target_deg - m.zero_deg).to_radians(),
                        max_velocity_rad_s: max_speed_dps.min(m.max_speed_dps).to_radians(),
                        ..Setpoint::default()
                    },
                    SimMode::Speed { target_dps } => Setpoint {
                        mode: MotorMode::Velocity,
                        velocity_rad_s: dir * target_dps.to_radians(),
                        ..Setpoint::default()
                    },
                    SimMode::Torque { iq_a } => Setpoint {
                        mode: MotorMode::Torque,
                        torque_nm: dir * iq_a * m.torque_constant,
                        ..Setpoint::default()
                    },
                }
            };
            self.command.setpoints.push(setpoint);
        }
        self.feed
            .send(&self.command)
            .map_err(|e| DriverError::timeout(e.to_string()))
    }
}
