//! The Dynamixel X-series driver plugin (ROBOTIS Protocol 2.0) for the wrist's servos.
//!
//! The wire codec is the crate [`pbt_dynamixel_protocol`]; this crate puts it on a line:
//! - [`config`]: the unit's `driver.config` table, errors naming the field.
//! - [`line`]: the serial line (`serialport`, raw 8N1) or simulated servos behind a
//!   pseudo-terminal, reached through the very same serial code.
//! - [`servos`]: configure (PING, model, firmware, limits, bus time against the cycle),
//!   activate (position control, goal = present, torque on), the non-blocking cycle (one
//!   SYNC_WRITE, one SYNC_READ; nothing sent while answers are due), faults, deactivate.
//! - [`world`]: with `port = "sim"` and the arm's world process running, the simulated servos
//!   keep the protocol and the world moves them.
//! - [`plugin`]: the driver behind the driver SDK's C ABI (`dynamixel`).
#![deny(missing_docs)]

pub mod config;
pub mod line;
pub mod plugin;
pub mod servos;
pub mod world;
