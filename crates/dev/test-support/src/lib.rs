//! Helpers the test suites share (a dev-dependency only): where the workspace and the built
//! programs are, unique IPC namespaces, a launched `pbt launch` read line by line, leftover
//! shared-memory files, and the client of the independent Pinocchio reference
//! (`tools/pinocchio-ref/pin_ref.py`).
#![deny(missing_docs)]

pub mod pinocchio;
pub mod process;

pub use process::{
    alive, bin_dir, free_port, kill9, load_slot, namespace, output_in_slot, resume, shm_files,
    stop, suspend, term, Launcher, LoadSlot, StopOnDrop,
};

use std::path::{Path, PathBuf};
use std::time::Duration;

/// A test's scratch folder under the system's temp dir, removed when dropped: passing tests leave
/// nothing behind. A test that panics keeps it and says where, for a look at what it wrote.
#[derive(Debug)]
pub struct TempDir(PathBuf);

impl TempDir {
    /// Creates `<temp>/pbt-<tag>-<pid>-<n>` (unique across the tests of a run).
    pub fn new(tag: &str) -> TempDir {
        static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("pbt-{tag}-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&path)
            .unwrap_or_else(|e| panic!("creating {}: {e}", path.display()));
        TempDir(path)
    }

    /// A path inside the folder.
    pub fn join(&self, name: impl AsRef<Path>) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept for inspection: {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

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
