//! Setting up a bus for a config: the SocketCAN interface it names, or a simulated bus with its
//! motors (in this process or in another).

use super::DriverError;
use crate::clutch::{ClutchOutput, ClutchSensor};
use crate::config::{DriverConfig, Interface};
use crate::sim::{BusTiming, SimBus, SimClock, SimClutchWiring, SimMotorSpec};
use crate::transport::{SocketCanTransport, Transport};
use std::time::Duration;

/// A simulated bus with the config's motors (X6-40 and X4-24 by model, starting at their zero
/// offsets) and, for an IO-node clutch, the IO node.
pub fn sim_bus_for(cfg: &DriverConfig, clock: SimClock) -> SimBus {
    let bus = SimBus::new(clock);
    bus.set_timing(BusTiming {
        reply_latency: Duration::from_secs_f64(cfg.sim.latency_ms / 1000.0),
        ..BusTiming::default()
    });
    for (_, m) in cfg.motors() {
        let mut spec = match m.model.as_str() {
            "X4-24" => SimMotorSpec::x4_24(m.id),
            _ => SimMotorSpec::x6_40(m.id),
        };
        spec.initial_angle_deg = m.zero_offset_deg;
        spec.has_brake = m.has_brake;
        bus.add_motor(spec);
    }
    match (&cfg.clutch, &cfg.clutch_sensor) {
        (
            ClutchOutput::IoNode {
                request_id,
                channel,
                on_releases,
            },
            Some(ClutchSensor::IoInput {
                channel: input,
                active_low,
            }),
        ) => bus.add_io_node_with_clutch(
            *request_id,
            SimClutchWiring {
                output: *channel,
                on_releases: *on_releases,
                input: *input,
                sense_active_low: *active_low,
                switch: Duration::from_secs_f64(cfg.sim.clutch_switch_ms / 1000.0),
            },
        ),
        (ClutchOutput::IoNode { request_id, .. }, _) => bus.add_io_node(*request_id),
        _ => {}
    }
    bus
}

/// Opens the bus the config names: SocketCAN, an in-process simulated bus (real time), or a
/// simulated bus in another process.
pub fn open_transport(cfg: &DriverConfig) -> Result<Box<dyn Transport>, DriverError> {
    Ok(match &cfg.interface {
        Interface::Can(name) => Box::new(SocketCanTransport::open(name)?),
        Interface::Sim => Box::new(sim_bus_for(cfg, SimClock::real_time()).transport()),
        Interface::SimRemote(path) => Box::new(crate::sim::RemoteSimTransport::connect(path)?),
    })
}
