//! Error types, one per operation.

use std::path::PathBuf;

use pbt_plugin_sdk::Status;

/// Why a plugin library could not be loaded. The message says what to do.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LoadError {
    /// The file does not exist or cannot be read.
    #[error("plugin {}", path.display())]
    NotFound {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        cause: std::io::Error,
    },
    /// The private copy could not be made.
    #[error("cannot copy the plugin to {}", path.display())]
    Copy {
        /// The copy's path.
        path: PathBuf,
        /// What the OS said.
        #[source]
        cause: std::io::Error,
    },
    /// dlopen failed (not a shared library, missing dependency, wrong architecture).
    #[error("cannot load plugin {}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// dlerror's text.
        #[source]
        cause: libloading::Error,
    },
    /// The loader's registry of mapped libraries was poisoned by a panic in another thread.
    #[error("cannot load plugin {}: the loader registry was poisoned by an earlier panic", path.display())]
    RegistryPoisoned {
        /// The file.
        path: PathBuf,
    },
    /// The library was already closed.
    #[error("plugin {} is closed", path.display())]
    Closed {
        /// The file.
        path: PathBuf,
    },
    /// A required symbol is not exported: not a pbt driver plugin, or built without
    /// `pbt_plugin_sdk::export_driver!`.
    #[error("plugin {} lacks the symbol `{symbol}` (is it built with pbt_plugin_sdk::export_driver!?)", path.display())]
    MissingSymbol {
        /// The file.
        path: PathBuf,
        /// The symbol.
        symbol: &'static str,
        /// dlerror's text.
        #[source]
        cause: libloading::Error,
    },
    /// Built against another ABI version of the SDK.
    #[error("plugin {} has driver ABI version {found}, this host needs {expected}: rebuild the plugin against this pbt-plugin-sdk", path.display())]
    AbiVersion {
        /// The file.
        path: PathBuf,
        /// The plugin's version.
        found: u32,
        /// This host's version.
        expected: u32,
    },
    /// Same ABI version but different struct sizes: a broken or hand-made plugin.
    #[error("plugin {} has a different ABI layout ({found}; this host: {expected}): rebuild it against this pbt-plugin-sdk", path.display())]
    Layout {
        /// The file.
        path: PathBuf,
        /// The plugin's layout.
        found: String,
        /// This host's layout.
        expected: String,
    },
    /// `pbt_driver_vtable` returned null.
    #[error("plugin {}: pbt_driver_vtable returned null", path.display())]
    NullVTable {
        /// The file.
        path: PathBuf,
    },
    /// The file is not directly inside any of the policy's allowed directories.
    #[error("plugin {} is outside the allowed plugin directories ({}): move it into one, or add its directory to the arm config's allow_dirs or to PBT_PLUGIN_DIR", path.display(), list(allowed))]
    OutsideAllowedDirs {
        /// The file (canonical directory part).
        path: PathBuf,
        /// The policy's directories, as given.
        allowed: Vec<PathBuf>,
    },
    /// The path names a symbolic link; only the library file itself is loaded.
    #[error("plugin {} is a symbolic link: give the path of the library file itself", path.display())]
    Symlink {
        /// The link.
        path: PathBuf,
    },
    /// The path names a directory, device, FIFO or socket.
    #[error("plugin {} is not a regular file", path.display())]
    NotRegularFile {
        /// The path.
        path: PathBuf,
    },
    /// The file or its directory belongs to another user, who could replace the code.
    #[error("plugin {}: {} is owned by uid {owner}, not by you (uid {euid}) or root", path.display(), entry.display())]
    NotOwned {
        /// The plugin file.
        path: PathBuf,
        /// What failed the check: the file or its directory.
        entry: PathBuf,
        /// Its owner.
        owner: u32,
        /// The effective uid of this process.
        euid: u32,
    },
    /// The file or its directory is writable by its group or by others, who could replace
    /// the code.
    #[error("plugin {}: {} is writable by its group or by others (mode {mode:04o}): `chmod go-w` it", path.display(), entry.display())]
    Writable {
        /// The plugin file.
        path: PathBuf,
        /// What failed the check: the file or its directory.
        entry: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// The private copy directory just made is not owned by this process's user with mode
    /// 0700 (a umask without user bits, or tampering).
    #[error("private plugin directory {} has owner uid {owner} and mode {mode:04o}, expected uid {euid} and 0700", path.display())]
    PrivateDir {
        /// The directory.
        path: PathBuf,
        /// Its owner.
        owner: u32,
        /// Its permission bits.
        mode: u32,
        /// The effective uid of this process.
        euid: u32,
    },
}

fn list(dirs: &[PathBuf]) -> String {
    if dirs.is_empty() {
        return "none".to_string();
    }
    dirs.iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// A plugin call that returned an error status (a panic inside the plugin included).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("plugin {plugin}: {call} failed ({}): {message}", status.name())]
pub struct CallError {
    /// Plugin name.
    pub plugin: String,
    /// The call, e.g. `configure`.
    pub call: &'static str,
    /// The status it returned.
    pub status: Status,
    /// The plugin's last-error text.
    pub message: String,
}

impl CallError {
    /// True when the plugin panicked (and caught it).
    pub fn is_panic(&self) -> bool {
        self.status == Status::PANIC
    }
}

/// Why a new plugin could not be made ready to take over.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PrepareError {
    /// Loading failed.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// `create` returned null.
    #[error("plugin {plugin}: create returned null")]
    Create {
        /// Plugin name.
        plugin: String,
    },
    /// `configure` failed or panicked.
    #[error(transparent)]
    Configure(CallError),
    /// The loader thread is gone.
    #[error("the plugin loader thread has stopped")]
    LoaderGone,
}

/// Why a plugin name could not be resolved to a library file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ResolveError {
    /// A path was given and does not exist.
    #[error("plugin library {} does not exist", path.display())]
    NoSuchFile {
        /// The path.
        path: PathBuf,
    },
    /// A name was given and no library of that name was found.
    #[error("plugin `{name}` not found: no {file} in {}. Build it with `cargo build -p {package}` (or `cargo build --workspace`), set PBT_PLUGIN_DIR, or give the path to the .so", searched.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    NotBuilt {
        /// The name.
        name: String,
        /// The file name looked for.
        file: String,
        /// The cargo package that builds it.
        package: String,
        /// Directories searched.
        searched: Vec<PathBuf>,
    },
}
