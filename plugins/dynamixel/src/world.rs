//! Simulated servos moved by the arm's world process (`port = "sim"` with a world running;
//! `sim.world`): the servos keep the protocol — control table, torque enable, limits, errors,
//! every byte through the pseudo-terminal — while the motion is the world's coupled physics.
//! Each cycle the servos' goals go to the world as position setpoints over `pbt-world-link`,
//! and the world's measurement comes back as what the servos report.

use std::path::Path;

use pbt_dynamixel_protocol::sim::SimBus;
use pbt_plugin_sdk::DriverError;
use pbt_world::{ClutchRequest, MotorMode, Setpoint};
use pbt_world_link::{Command, WorldFeed};
pub use pbt_world_link::{WORLD_SILENT_MS, WORLD_WAIT_MS};

use crate::config::{DriverConfig, SimWorld};
use crate::servos::RAD_PER_COUNT;

/// Counts per second per rad/s.
const COUNTS_PER_RAD: f64 = 1.0 / RAD_PER_COUNT;

/// One module's simulated servos coupled to the world process.
pub struct WorldCoupling {
    feed: WorldFeed,
    command: Command,
    servos: Vec<(u8, f64, i64)>,
}

impl std::fmt::Debug for WorldCoupling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorldCoupling")
            .field("module", &self.command.module)
            .finish_non_exhaustive()
    }
}

impl WorldCoupling {
    /// Connects module `cfg.module.index` to the world the host names, when `sim.world` asks
    /// for it and one answers; hands the servos' motion to it, at the world's pose.
    pub fn connect(cfg: &DriverConfig, bus: &mut SimBus) -> Result<Option<Self>, DriverError> {
        let path = match (cfg.sim_world, cfg.module.world_socket.as_deref()) {
            (SimWorld::Off, _) | (SimWorld::Auto, None) => return Ok(None),
            (SimWorld::Required, None) => {
                return Err(DriverError::config(
                    "sim.world = \"required\" but the host named no world socket",
                ))
            }
            (_, Some(p)) => p,
        };
        let servos = cfg
            .servos
            .iter()
            .map(|s| (s.id, s.direction, s.zero_counts))
            .collect();
        match Self::attach(Path::new(path), cfg.module.index as u16, servos, bus)? {
            Some(w) => Ok(Some(w)),
            None if cfg.sim_world == SimWorld::Auto => Ok(None),
            None => Err(DriverError::config(format!(
                "sim.world = \"required\": no world process answered at {path} within {WORLD_WAIT_MS} ms"
            ))),
        }
    }

    /// Hands the motion of `servos` ((ID, direction, zero count) in the module's motor order)
    /// to the world at `path` as module `module`, at the world's pose; `None` when no world
    /// answered within [`WORLD_WAIT_MS`].
    pub fn attach(
        path: &Path,
        module: u16,
        servos: Vec<(u8, f64, i64)>,
        bus: &mut SimBus,
    ) -> Result<Option<Self>, DriverError> {
        let feed = match WorldFeed::connect(path, module) {
            Ok(Some(f)) => f,
            Ok(None) => return Ok(None),
            Err(e) => return Err(DriverError::config(e.to_string())),
        };
        let n = feed.latest().motors.len();
        if n != servos.len() {
            return Err(DriverError::config(format!(
                "the world simulates {n} motors for module {module}, here are {} servos",
                servos.len()
            )));
        }
        let w = WorldCoupling {
            feed,
            command: Command {
                module,
                ..Command::default()
            },
            servos,
        };
        for (id, ..) in &w.servos {
            if let Some(s) = bus.servo(*id) {
                s.set_external(true);
            }
        }
        w.show(bus);
        Ok(Some(w))
    }

    /// Takes the world's newest measurement into the servos; a world silent for
    /// [`WORLD_SILENT_MS`] is a timeout.
    pub fn read(&mut self, now_ns: u64, bus: &mut SimBus) -> Result<(), DriverError> {
        self.feed
            .refresh(now_ns)
            .map_err(|e| DriverError::timeout(e.to_string()))?;
        self.show(bus);
        Ok(())
    }

    fn show(&self, bus: &mut SimBus) {
        for ((id, dir, zero), r) in self.servos.iter().zip(&self.feed.latest().motors) {
            if let Some(s) = bus.servo(*id) {
                s.set_measured(
                    *zero as f64 + dir * r.position_rad * COUNTS_PER_RAD,
                    dir * r.velocity_rad_s * COUNTS_PER_RAD,
                    dir * r.current_a * 1e3,
                    r.temperature_c,
                );
            }
        }
    }

    /// The world's clutch.
    pub fn clutch(&self) -> pbt_world::ClutchState {
        self.feed.latest().clutch
    }

    /// The world's fault bits for the module (a contact that stopped the arm) and their text.
    pub fn faults(&self) -> (u32, &str) {
        let s = self.feed.latest();
        (s.fault_flags, &s.fault_text)
    }

    /// Sends the servos' goals as they are now to the world as position setpoints (torque off:
    /// a free motor), with the host's clutch request.
    pub fn write(
        &mut self,
        cycle: u64,
        clutch: ClutchRequest,
        bus: &mut SimBus,
    ) -> Result<(), DriverError> {
        self.command.cycle = cycle;
        self.command.clutch = clutch;
        self.command.setpoints.clear();
        for (id, dir, zero) in &self.servos {
            let target = bus.servo(*id).and_then(|s| s.position_target());
            self.command.setpoints.push(match target {
                Some((goal, counts_per_s)) => Setpoint {
                    mode: MotorMode::Position,
                    position_rad: dir * (goal - zero) as f64 * RAD_PER_COUNT,
                    max_velocity_rad_s: counts_per_s * RAD_PER_COUNT,
                    ..Setpoint::default()
                },
                None => Setpoint {
                    mode: MotorMode::Off,
                    ..Setpoint::default()
                },
            });
        }
        self.feed
            .send(&self.command)
            .map_err(|e| DriverError::timeout(e.to_string()))
    }
}
