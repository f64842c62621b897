//! Helpers the test suites share (a dev-dependency only): where the workspace and the built
//! programs are, unique IPC namespaces, a launched `pbt launch` read line by line, leftover
//! shared-memory files, and the client of the independent Pinocchio reference
//! (`tools/pinocchio-ref/pin_ref.py`).
#![deny(missing_docs)]

pub mod pinocchio;
pub mod process;

pub use process::{
    alive, bin_dir, free_port, kill9, load_slot, namespace, output_in_slot, shm_files, term,
    Launcher, LoadSlot,
};

use std::path::PathBuf;
use std::time::Duration;

/// How long a test waits for something before it calls the run hung: a guard against deadlocks,
/// never a claim about speed (a loaded CI machine is slow; only a stuck one exceeds this).
pub const WATCHDOG: Duration = Duration::from_secs(600);

/// The workspace root (where `Cargo.toml`, `configs/` and `tools/` are).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../..")
}

/// The Python interpreter with the tests' references (Pinocchio, iceoryx2, rerun-sdk):
/// `PBT_PYTHON` if set (the test script sets it to the project's virtual environment),
/// otherwise `python3` on `PATH`.
pub fn python() -> String {
    std::env::var("PBT_PYTHON")
        .ok()
        .filter(|p| !p.is_empty())
        .unwrap_or_else(|| "python3".to_string())
}
