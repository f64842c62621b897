//! Loading a plugin library: a private copy per distinct build, the ABI check, and the unload
//! policy.
#![allow(unsafe_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, Weak};
use std::time::{Duration, Instant};

use pbt_plugin_sdk::abi::{SYMBOL_ABI_VERSION, SYMBOL_VTABLE};
use pbt_plugin_sdk::{AbiLayout, PluginInfo, VTable, ABI_VERSION};

use crate::error::LoadError;
use crate::policy::{CheckedFile, PluginPolicy};
use crate::private::copy_to_private_dir;

/// Identity of one build of a plugin file: path, inode, size, modification time. A rebuilt
/// or replaced file has a new identity and gets a fresh copy (dlopen deduplicates by path, so
/// loading the same path again would return the old code).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct BuildKey {
    path: PathBuf,
    dev: u64,
    ino: u64,
    size: u64,
    mtime_ns: i128,
}

impl BuildKey {
    /// The identity of the file the policy opened, from its fstat.
    fn of(file: &CheckedFile) -> Self {
        use std::os::unix::fs::MetadataExt;
        let md = &file.metadata;
        Self {
            path: file.path.clone(),
            dev: md.dev(),
            ino: md.ino(),
            size: md.size(),
            mtime_ns: i128::from(md.mtime()) * 1_000_000_000 + i128::from(md.mtime_nsec()),
        }
    }
}

/// One mapped copy of a plugin library. Dropping the last reference closes it (see the
/// [crate docs](crate#unload-policy)).
pub(crate) struct Library {
    lib: Option<libloading::os::unix::Library>,
    key: BuildKey,
    copy: PathBuf,
    vtable: *const VTable,
}

// SAFETY: the vtable points into the library's read-only data, valid while `lib` is open;
// its functions may be called from any thread (ABI contract).
unsafe impl Send for Library {}
// SAFETY: as above; `Library` has no interior mutability.
unsafe impl Sync for Library {}

impl Drop for Library {
    fn drop(&mut self) {
        let Some(lib) = self.lib.take() else { return };
        let closed = lib.close().is_ok();
        // Did dlclose really unmap it? glibc keeps an object mapped while thread-local
        // destructors it registered are pending (rust-lang/rust#59629).
        // SAFETY: RTLD_NOLOAD never loads or initializes anything; it only looks the path up.
        let still = unsafe {
            libloading::os::unix::Library::open(
                Some(&self.copy),
                libc::RTLD_NOLOAD | libc::RTLD_NOW | libc::RTLD_LOCAL,
            )
        };
        let stats = registry_stats();
        match still {
            Ok(handle) => {
                stats.pinned.fetch_add(1, Ordering::Relaxed);
                // Keep the mapping for the next load of the same build instead of mapping
                // another copy: the leak is bounded by the number of distinct builds.
                let pinned = Arc::new(Library {
                    lib: Some(handle),
                    key: self.key.clone(),
                    copy: self.copy.clone(),
                    vtable: self.vtable,
                });
                if let Ok(mut reg) = registry().lock() {
                    reg.pinned.entry(self.key.clone()).or_insert(pinned);
                }
            }
            Err(_) if closed => {
                stats.unloaded.fetch_add(1, Ordering::Relaxed);
            }
            Err(_) => {}
        }
    }
}

#[derive(Default)]
struct Registry {
    live: HashMap<BuildKey, Weak<Library>>,
    pinned: HashMap<BuildKey, Arc<Library>>,
}

fn registry() -> &'static Mutex<Registry> {
    static R: OnceLock<Mutex<Registry>> = OnceLock::new();
    R.get_or_init(Mutex::default)
}

#[derive(Default)]
struct Counters {
    copies: AtomicU64,
    reused: AtomicU64,
    unloaded: AtomicU64,
    pinned: AtomicU64,
}

fn registry_stats() -> &'static Counters {
    static C: OnceLock<Counters> = OnceLock::new();
    C.get_or_init(Counters::default)
}

/// What the loader did since the process started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoaderStats {
    /// Libraries copied and mapped.
    pub copies: u64,
    /// Loads served by an already mapped copy of the same build.
    pub reused: u64,
    /// Copies closed and really unmapped.
    pub unloaded: u64,
    /// Copies glibc kept mapped after dlclose (kept for reuse).
    pub pinned: u64,
    /// Copies mapped now (live or pinned).
    pub mapped_now: u64,
}

/// The loader's counters.
pub fn loader_stats() -> LoaderStats {
    let c = registry_stats();
    let mapped_now = registry()
        .lock()
        .map(|r| {
            let live = r.live.values().filter(|w| w.strong_count() > 0).count();
            (live + r.pinned.len()) as u64
        })
        .unwrap_or(0);
    LoaderStats {
        copies: c.copies.load(Ordering::Relaxed),
        reused: c.reused.load(Ordering::Relaxed),
        unloaded: c.unloaded.load(Ordering::Relaxed),
        pinned: c.pinned.load(Ordering::Relaxed),
        mapped_now,
    }
}

/// A loaded, checked plugin library; cheap to clone. Instances keep it loaded.
#[derive(Clone)]
pub struct Plugin {
    pub(crate) lib: Arc<Library>,
    load_time: Duration,
}

impl std::fmt::Debug for Plugin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let info = self.info();
        f.debug_struct("Plugin")
            .field("name", &info.name())
            .field("version", &info.version())
            .field("path", &self.lib.key.path)
            .finish()
    }
}

impl Plugin {
    /// Loads the plugin at `path` under the [default policy](PluginPolicy::default): the
    /// build's own plugin directories only. See [`Plugin::load_with`].
    pub fn load(path: &Path) -> Result<Self, LoadError> {
        Self::load_with(path, &PluginPolicy::default())
    }

    /// Loads the plugin at `path` if `policy` accepts the file: a private copy (one per
    /// distinct build of the file), the ABI version, both symbols and the layout of every
    /// shared struct are checked. Safe to call from any thread; it takes a few hundred
    /// microseconds, the first copy of a file milliseconds, so do it off the control loop.
    pub fn load_with(path: &Path, policy: &PluginPolicy) -> Result<Self, LoadError> {
        let t0 = Instant::now();
        let file = policy.open(path)?;
        let key = BuildKey::of(&file);
        let mut reg = registry().lock().map_err(|_| LoadError::RegistryPoisoned {
            path: path.to_path_buf(),
        })?;
        let existing = reg
            .live
            .get(&key)
            .and_then(Weak::upgrade)
            .or_else(|| reg.pinned.get(&key).cloned());
        if let Some(lib) = existing {
            registry_stats().reused.fetch_add(1, Ordering::Relaxed);
            return Ok(Self {
                lib,
                load_time: t0.elapsed(),
            });
        }
        reg.live.retain(|_, w| w.strong_count() > 0);
        let lib = Arc::new(open_copy(&file, key.clone())?);
        reg.live.insert(key, Arc::downgrade(&lib));
        registry_stats().copies.fetch_add(1, Ordering::Relaxed);
        Ok(Self {
            lib,
            load_time: t0.elapsed(),
        })
    }

    /// The plugin's metadata.
    pub fn info(&self) -> &PluginInfo {
        &self.vtable().info
    }

    /// The file it was loaded from (canonical).
    pub fn path(&self) -> &Path {
        &self.lib.key.path
    }

    /// How long [`Plugin::load`] took.
    pub fn load_time(&self) -> Duration {
        self.load_time
    }

    pub(crate) fn vtable(&self) -> &VTable {
        // SAFETY: checked non-null at load; valid while the library is open, and `self.lib`
        // keeps it open.
        unsafe { &*self.lib.vtable }
    }
}

/// Copies `file` into the private directory, maps the copy and deletes its name.
fn open_copy(file: &CheckedFile, key: BuildKey) -> Result<Library, LoadError> {
    let path = file.path.as_path();
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("plugin");
    let copy = copy_to_private_dir(&file.file, stem)?;
    // SAFETY: loading runs the library's initializers; a pbt plugin has none beyond what Rust
    // std sets up. RTLD_LOCAL keeps its symbols out of the global namespace.
    let opened = unsafe {
        libloading::os::unix::Library::open(Some(&copy), libc::RTLD_NOW | libc::RTLD_LOCAL)
    };
    // The mapping keeps the file's pages; the name is no longer needed.
    let _ = std::fs::remove_file(&copy);
    let lib = opened.map_err(|e| LoadError::Open {
        path: path.to_path_buf(),
        cause: e,
    })?;
    let mut library = Library {
        lib: Some(lib),
        key,
        copy,
        vtable: std::ptr::null(),
    };
    library.vtable = check(&library, path)?;
    Ok(library)
}

fn check(library: &Library, path: &Path) -> Result<*const VTable, LoadError> {
    let Some(lib) = library.lib.as_ref() else {
        return Err(LoadError::Closed {
            path: path.to_path_buf(),
        });
    };
    let missing = |symbol: &'static str, e: libloading::Error| LoadError::MissingSymbol {
        path: path.to_path_buf(),
        symbol,
        cause: e,
    };
    // SAFETY: the symbol's type is fixed by the ABI (`extern "C" fn() -> u32`).
    let version: extern "C" fn() -> u32 = unsafe {
        *lib.get::<extern "C" fn() -> u32>(SYMBOL_ABI_VERSION.as_bytes())
            .map_err(|e| missing(SYMBOL_ABI_VERSION, e))?
    };
    let found = version();
    if found != ABI_VERSION {
        return Err(LoadError::AbiVersion {
            path: path.to_path_buf(),
            found,
            expected: ABI_VERSION,
        });
    }
    // SAFETY: same ABI version, so the symbol has this type.
    let get_vtable: extern "C" fn() -> *const VTable = unsafe {
        *lib.get::<extern "C" fn() -> *const VTable>(SYMBOL_VTABLE.as_bytes())
            .map_err(|e| missing(SYMBOL_VTABLE, e))?
    };
    let vt = get_vtable();
    if vt.is_null() {
        return Err(LoadError::NullVTable {
            path: path.to_path_buf(),
        });
    }
    // SAFETY: non-null; the layout struct is the first field and has been fixed since ABI 1,
    // so it can be read before the rest is trusted.
    let layout = unsafe { std::ptr::read(vt as *const AbiLayout) };
    let expected = AbiLayout::current();
    if layout != expected {
        return Err(LoadError::Layout {
            path: path.to_path_buf(),
            found: format!("{layout:?}"),
            expected: format!("{expected:?}"),
        });
    }
    Ok(vt)
}
