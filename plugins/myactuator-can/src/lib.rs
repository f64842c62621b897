//! The MyActuator X-series driver plugin over CAN, a simulated bus and the `pbt-can`
//! bus-debugging tool.
//!
//! The wire codec, the "Motor Motion Protocol" (V3.x / V4.2) as typed requests and replies, is
//! the crate [`pbt_myactuator_protocol`] (no socket, no plugin ABI); this crate puts it on a bus.
//! Layers, each usable on its own:
//! - [`transport`]: the [`transport::Transport`] trait, the real SocketCAN socket
//!   ([`transport::SocketCanTransport`]) and, in [`sim`], a simulated bus (in process, or across
//!   processes) whose simulated motors answer the same frames about 2 ms later.
//! - [`driver`]: [`driver::ModuleDriver`], one PBT module's motors: configure (model, firmware,
//!   PID layout), activate (comm-loss watchdog, hold, brakes off), non-blocking cycles that send
//!   every request first and collect the replies after, faults with their reason, deactivate
//!   (brakes on). Configured from the module's TOML table ([`config::DriverConfig`]).
//! - [`clutch`]: the module's clutch, switched through an IO node on the bus or a GPIO line.
//! - [`plugin`]: the driver behind the driver SDK's C ABI (`myactuator-can`).
//! - [`world`]: with `interface = "sim"` and the arm's world process running, the simulated
//!   motors keep the protocol and the world moves them (coupled physics under the real driver).
//!
//! The `pbt-can` binary has `decode` and `encode` (the protocol crate's `pbt can` commands) and
//! `sim-bus`, which serves a simulated bus to other processes.
//!
//! ```
//! use pbt_plugin_myactuator_can::config::{DriveKind, DriverConfig};
//! use pbt_plugin_myactuator_can::driver::{sim_bus_for, ModuleCommand, ModuleDriver, Setpoint};
//! use pbt_plugin_myactuator_can::sim::SimClock;
//!
//! let cfg = DriverConfig::parse(r#"
//!     interface = "sim"
//!     [drives.base]
//!     gear_ratio = 1.0
//!     motors = [{ id = 1, model = "X6-40" }]
//!     [drives.linear]
//!     gear_ratio = 1.5
//!     motors = [{ id = 2, model = "X6-40" }, { id = 3, model = "X6-40", direction = -1 }]
//! "#)?;
//! // Simulated motors on a bus with virtual time: the test runs in no time.
//! let bus = sim_bus_for(&cfg, SimClock::virtual_time());
//! let mut driver = ModuleDriver::configure(cfg.clone(), bus.transport())?;
//! driver.activate()?;
//! let go = ModuleCommand::joints(&cfg, &[(DriveKind::Linear, Setpoint::Position {
//!     position_rad: 0.5,
//!     max_velocity_rad_s: 0.0,
//!     max_torque_nm: 0.0,
//! })]);
//! for _ in 0..500 {
//!     driver.cycle(&go)?;
//! }
//! assert!((driver.state().drives[1].position_rad - 0.5).abs() < 1e-3);
//! driver.deactivate(true)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod clutch;
pub mod config;
pub mod driver;
pub mod plugin;
pub mod sim;
pub mod transport;
pub mod world;
