//! [`PluginPolicy`]: which plugin files may be loaded, and the checks that open one.
#![allow(unsafe_code)]

use std::ffi::CString;
use std::fs::{File, Metadata};
use std::os::fd::{AsRawFd, FromRawFd};
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use crate::error::LoadError;
use crate::resolve::search_dirs;

/// The directories plugin libraries may be loaded from. A library is accepted only when it
/// lies directly in one of them (after resolving symbolic links in the directory part), is
/// a regular file reached without a symbolic link, and both it and its directory are owned
/// by the current user or root and are writable by nobody else: whoever can write there
/// could otherwise run code inside the driver host.
///
/// Subdirectories are not included: list each directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PluginPolicy {
    allowed_dirs: Vec<PathBuf>,
}

impl Default for PluginPolicy {
    /// The build's own plugin directories: [`search_dirs`] (which includes `$PBT_PLUGIN_DIR`)
    /// and the `deps/` directory of each, so plugins cargo built in
    /// `target/{debug,release}[/deps]` load.
    fn default() -> Self {
        let mut policy = Self::none();
        for dir in search_dirs() {
            if !dir.ends_with("deps") {
                policy.allow_dir(dir.join("deps"));
            }
            policy.allow_dir(dir);
        }
        policy
    }
}

impl PluginPolicy {
    /// A policy that refuses every plugin until directories are added.
    pub fn none() -> Self {
        Self {
            allowed_dirs: Vec::new(),
        }
    }

    /// Also accepts plugins in `dir`. The directory need not exist yet: it is resolved at
    /// each load.
    pub fn allow_dir(&mut self, dir: impl Into<PathBuf>) -> &mut Self {
        let dir = dir.into();
        if !self.allowed_dirs.contains(&dir) {
            self.allowed_dirs.push(dir);
        }
        self
    }

    /// Also accepts plugins in each of `dirs` (an arm config's `allow_dirs`).
    pub fn allow_dirs<I>(&mut self, dirs: I) -> &mut Self
    where
        I: IntoIterator,
        I::Item: Into<PathBuf>,
    {
        for d in dirs {
            self.allow_dir(d);
        }
        self
    }

    /// The allowed directories, as given.
    pub fn allowed_dirs(&self) -> &[PathBuf] {
        &self.allowed_dirs
    }

    /// Opens the plugin file at `path` if the policy accepts it. The returned descriptor is
    /// the file that was checked, so later reads cannot be redirected to another one.
    pub(crate) fn open(&self, path: &Path) -> Result<CheckedFile, LoadError> {
        let not_found = |cause| LoadError::NotFound {
            path: path.to_path_buf(),
            cause,
        };
        let name = path
            .file_name()
            .ok_or_else(|| not_found(std::io::ErrorKind::InvalidInput.into()))?;
        let parent = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let dir = parent.canonicalize().map_err(not_found)?;
        let canonical = dir.join(name);
        // A missing file is reported as missing, wherever it was looked for.
        std::fs::symlink_metadata(&canonical).map_err(not_found)?;
        let allowed = self
            .allowed_dirs
            .iter()
            .filter_map(|d| d.canonicalize().ok())
            .any(|d| d == dir);
        if !allowed {
            return Err(LoadError::OutsideAllowedDirs {
                path: canonical,
                allowed: self.allowed_dirs.clone(),
            });
        }
        let dir_file = open_dir(&dir).map_err(not_found)?;
        let dir_md = dir_file.metadata().map_err(not_found)?;
        check_owner_and_mode(&canonical, &dir, &dir_md)?;
        let file = open_in(&dir_file, name.as_bytes()).map_err(|e| {
            if e.raw_os_error() == Some(libc::ELOOP) {
                LoadError::Symlink {
                    path: canonical.clone(),
                }
            } else {
                not_found(e)
            }
        })?;
        let md = file.metadata().map_err(not_found)?;
        if !md.file_type().is_file() {
            return Err(LoadError::NotRegularFile { path: canonical });
        }
        check_owner_and_mode(&canonical, &canonical, &md)?;
        Ok(CheckedFile {
            file,
            metadata: md,
            path: canonical,
        })
    }
}

/// A plugin file the policy accepted, open.
pub(crate) struct CheckedFile {
    /// The open file (`O_NOFOLLOW`, close-on-exec).
    pub(crate) file: File,
    /// Its fstat.
    pub(crate) metadata: Metadata,
    /// Its canonical path.
    pub(crate) path: PathBuf,
}

/// The effective user id.
pub(crate) fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Refuses `entry` (the plugin `plugin` or its directory) when someone other than the
/// current user or root owns it or may write it.
fn check_owner_and_mode(plugin: &Path, entry: &Path, md: &Metadata) -> Result<(), LoadError> {
    let me = euid();
    if md.uid() != me && md.uid() != 0 {
        return Err(LoadError::NotOwned {
            path: plugin.to_path_buf(),
            entry: entry.to_path_buf(),
            owner: md.uid(),
            euid: me,
        });
    }
    if md.mode() & 0o022 != 0 {
        return Err(LoadError::Writable {
            path: plugin.to_path_buf(),
            entry: entry.to_path_buf(),
            mode: md.mode() & 0o7777,
        });
    }
    Ok(())
}

fn c_path(bytes: &[u8]) -> std::io::Result<CString> {
    CString::new(bytes).map_err(|_| std::io::ErrorKind::InvalidInput.into())
}

/// Opens the directory `dir` (no symbolic link at its last component).
pub(crate) fn open_dir(dir: &Path) -> std::io::Result<File> {
    let c = c_path(dir.as_os_str().as_bytes())?;
    // SAFETY: `c` is a valid NUL-terminated string; the flags create nothing.
    let fd = unsafe {
        libc::open(
            c.as_ptr(),
            libc::O_RDONLY | libc::O_DIRECTORY | libc::O_NOFOLLOW | libc::O_CLOEXEC,
        )
    };
    owned(fd)
}

/// Opens `name` in `dir` for reading, refusing a symbolic link (`ELOOP`). `O_NONBLOCK` keeps
/// a FIFO from blocking the open; it has no effect on regular files.
fn open_in(dir: &File, name: &[u8]) -> std::io::Result<File> {
    let c = c_path(name)?;
    // SAFETY: `dir` is an open descriptor and `c` a valid NUL-terminated string.
    let fd = unsafe {
        libc::openat(
            dir.as_raw_fd(),
            c.as_ptr(),
            libc::O_RDONLY | libc::O_NOFOLLOW | libc::O_CLOEXEC | libc::O_NONBLOCK,
        )
    };
    owned(fd)
}

/// Wraps a descriptor returned by open/openat, or its errno.
pub(crate) fn owned(fd: libc::c_int) -> std::io::Result<File> {
    if fd < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: a non-negative return of open/openat is a fresh descriptor nobody else owns.
    Ok(unsafe { File::from_raw_fd(fd) })
}
