//! MyActuator X-series driver over CAN, for PBT modules.
#![deny(missing_docs)]

pub mod clutch;
pub mod config;
pub mod driver;
pub mod frame;
pub mod plugin;
pub mod protocol;
pub mod sim;
pub mod transport;
