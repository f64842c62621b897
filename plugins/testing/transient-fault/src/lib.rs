//! An ideal driver that fails exactly one read (the `fail_at`-th, default 300) and works again
//! afterwards: the host must latch the fault and hold, not carry on as if nothing happened.
//! The fault is the "hardware's", not the instance's: it happens once per loaded library, so a
//! fresh instance made by a reset works.
#![allow(missing_docs)]

#[path = "../../common.rs"]
mod common;

use pbt_plugin_sdk::{Commands, Config, CycleTime, Driver, DriverError, Feedback, HandOver};
use std::sync::atomic::{AtomicBool, Ordering};

/// Whether the one fault has happened (in any instance of this library).
static FAILED: AtomicBool = AtomicBool::new(false);

pub struct D {
    ideal: common::Ideal,
    reads: u64,
    fail_at: u64,
}

impl Driver for D {
    fn configure(c: &Config) -> Result<Self, DriverError> {
        let fail_at = c
            .table()
            .get("fail_at")
            .and_then(|v| v.as_integer())
            .map_or(300, |v| v.max(1) as u64);
        Ok(D {
            ideal: common::Ideal::new(c)?,
            reads: 0,
            fail_at,
        })
    }
    fn takeover(&mut self, h: &HandOver) -> Result<(), DriverError> {
        self.ideal.last = h.commands;
        Ok(())
    }
    fn read(&mut self, t: &CycleTime, out: &mut Feedback) -> Result<(), DriverError> {
        self.reads += 1;
        if self.reads == self.fail_at && !FAILED.swap(true, Ordering::SeqCst) {
            return Err(DriverError::hardware(format!(
                "deliberate transient fault at read {}",
                self.reads
            )));
        }
        self.ideal.read(t, out)
    }
    fn write(&mut self, _: &CycleTime, c: &Commands) -> Result<(), DriverError> {
        self.ideal.write(c)
    }
}

pbt_plugin_sdk::export_driver!(D, name = "testing-transient-fault", drives = "nothing");
