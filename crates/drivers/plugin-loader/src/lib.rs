//! Loads driver plugins, checks them, runs their lifecycle safely and swaps them at run time.
//!
//! - [`Plugin::load_with`]: the file checked against a [`PluginPolicy`] (allowed directories,
//!   no symbolic link, owned by you or root, writable by nobody else), a private copy of it
//!   (one per distinct build of the file: dlopen deduplicates by path) in a 0700 directory of
//!   this process, the ABI version, both symbols and the layout of every shared struct
//!   checked; clear [`LoadError`]s otherwise. [`Plugin::load`] uses the default policy.
//! - [`DriverInstance`]: one driver instance with safe lifecycle calls; errors are
//!   [`CallError`]s with the plugin's message (a panic inside the plugin included).
//! - [`Preparer`]: the one worker thread that prepares new instances (load + configure) and
//!   disposes of old ones, so the control loop never waits for a copy, dlopen or dlclose.
//! - [`switch`]: the cycle-boundary swap with state hand-over and roll-back.
//! - [`resolve_plugin`]: `sim` → `libpbt_plugin_sim.so` in the build directories.
//! - [`conformance`]: the suite every plugin passes.
//!
//! ```no_run
//! use pbt_plugin_loader::{DriverInstance, Plugin};
//! let path = pbt_plugin_loader::resolve_plugin("sim")?;
//! let plugin = Plugin::load(&path)?;
//! let mut driver = DriverInstance::new(&plugin)?;
//! driver.configure(&pbt_plugin_loader::conformance::example_config("seed = 1"))?;
//! driver.activate()?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Unload policy
//! Unloading Rust cdylibs is unreliable: glibc keeps a library mapped while thread-local
//! destructors it registered are pending (rust-lang/rust#59629), and unmapping a library whose
//! thread still runs crashes the process. The host therefore:
//! 1. maps **one private copy per distinct build** (path, inode, size, mtime) and deletes the
//!    copy's name right after dlopen — no copy is left on disk, even after `kill -9` (which
//!    leaves only the empty private directory, removed at a normal exit); loading the same
//!    build again while it is mapped reuses the mapping;
//! 2. keeps a library open while any instance of it lives, and destroys instances and closes
//!    libraries only on the [`Preparer`] thread, after `cleanup` returned (plugins join their
//!    threads by then: the conformance suite checks the thread count);
//! 3. checks after dlclose (`RTLD_NOLOAD`) whether the library is really gone; if glibc pinned
//!    it, the mapping is kept and **reused** for the next load of the same build.
//!
//! So memory, mappings and descriptors are bounded by the number of distinct plugin builds
//! loaded during the process's life, never by the number of swaps, and the thread count is
//! constant (one loader thread). `tests/leaks.rs` measures it over 1000 swaps.
#![deny(missing_docs)]

pub mod conformance;
mod error;
mod instance;
mod load;
mod policy;
mod preparer;
mod private;
mod procstat;
mod resolve;

pub use error::{CallError, LoadError, PrepareError, ResolveError};
pub use instance::{switch, DriverInstance, SwitchRefused, MAX_ERROR_TEXT};
pub use load::{loader_stats, LoaderStats, Plugin};
pub use policy::PluginPolicy;
pub use preparer::{prepare_now, prepare_now_with, PendingPrepare, Prepared, Preparer};
pub use private::private_copy_dir;
pub use procstat::ProcStat;
pub use resolve::{
    built_plugin, is_path, library_file_name, package_name, resolve_plugin, search_dirs,
};

pub use pbt_plugin_sdk::monotonic_ns;
