//! The process's private directory for plugin copies: made by `mkdtemp` under `$TMPDIR`
//! (or `/tmp`), mode 0700, so no other user can swap a copy between its creation and dlopen.
#![allow(unsafe_code)]

use std::ffi::{CString, OsString};
use std::fs::File;
use std::os::fd::AsRawFd;
use std::os::unix::ffi::OsStringExt;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, OnceLock};

use crate::error::LoadError;
use crate::policy::{euid, open_dir, owned};

struct PrivateDir {
    path: PathBuf,
    c_path: CString,
    dir: File,
}

static DIR: OnceLock<PrivateDir> = OnceLock::new();

/// The directory this process copies plugin libraries into; `None` until the first copy.
/// It is empty whenever no load is under way: each copy is deleted right after dlopen.
pub fn private_copy_dir() -> Option<PathBuf> {
    DIR.get().map(|d| d.path.clone())
}

fn private_dir() -> Result<&'static PrivateDir, LoadError> {
    static INIT: Mutex<()> = Mutex::new(());
    let _init = INIT.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(d) = DIR.get() {
        return Ok(d);
    }
    let made = make_private_dir()?;
    let d = DIR.get_or_init(move || made);
    // SAFETY: registers a function that only calls rmdir on a path that lives forever.
    unsafe { libc::atexit(remove_at_exit) };
    Ok(d)
}

/// Removes the (by then empty) directory when the process exits normally.
extern "C" fn remove_at_exit() {
    if let Some(d) = DIR.get() {
        // SAFETY: `c_path` is a valid NUL-terminated string; rmdir fails harmlessly if a
        // file is still there.
        unsafe { libc::rmdir(d.c_path.as_ptr()) };
    }
}

fn make_private_dir() -> Result<PrivateDir, LoadError> {
    let template = std::env::temp_dir().join("pbt-plugins-XXXXXX");
    let copy_error = |path: &Path, cause| LoadError::Copy {
        path: path.to_path_buf(),
        cause,
    };
    let c_template = CString::new(template.clone().into_os_string().into_vec())
        .map_err(|_| copy_error(&template, std::io::ErrorKind::InvalidInput.into()))?;
    let mut bytes = c_template.into_bytes_with_nul();
    // SAFETY: `bytes` is a writable NUL-terminated template ending in XXXXXX; mkdtemp
    // replaces those six bytes in place.
    let made = unsafe { libc::mkdtemp(bytes.as_mut_ptr().cast()) };
    if made.is_null() {
        return Err(copy_error(&template, std::io::Error::last_os_error()));
    }
    bytes.pop();
    let c_path = CString::new(bytes.clone())
        .map_err(|_| copy_error(&template, std::io::ErrorKind::InvalidInput.into()))?;
    let path = PathBuf::from(OsString::from_vec(bytes));
    let dir = open_dir(&path).map_err(|e| copy_error(&path, e))?;
    let md = dir.metadata().map_err(|e| copy_error(&path, e))?;
    let me = euid();
    if md.uid() != me || md.mode() & 0o7777 != 0o700 {
        // SAFETY: as in `remove_at_exit`.
        unsafe { libc::rmdir(c_path.as_ptr()) };
        return Err(LoadError::PrivateDir {
            path,
            owner: md.uid(),
            mode: md.mode() & 0o7777,
            euid: me,
        });
    }
    Ok(PrivateDir { path, c_path, dir })
}

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// Copies the open plugin file `src` into a new file (`O_EXCL`, mode 0700) in the private
/// directory and returns its path. The caller deletes it after dlopen.
pub(crate) fn copy_to_private_dir(src: &File, stem: &str) -> Result<PathBuf, LoadError> {
    let d = private_dir()?;
    let name = format!("{stem}.{}.so", COUNTER.fetch_add(1, Ordering::Relaxed));
    let path = d.path.join(&name);
    let copy_error = |cause| LoadError::Copy {
        path: path.clone(),
        cause,
    };
    let c_name =
        CString::new(name).map_err(|_| copy_error(std::io::ErrorKind::InvalidInput.into()))?;
    // SAFETY: `d.dir` is an open directory and `c_name` a valid NUL-terminated string.
    let fd = unsafe {
        libc::openat(
            d.dir.as_raw_fd(),
            c_name.as_ptr(),
            libc::O_WRONLY | libc::O_CREAT | libc::O_EXCL | libc::O_NOFOLLOW | libc::O_CLOEXEC,
            0o700 as libc::c_uint,
        )
    };
    let mut out = owned(fd).map_err(copy_error)?;
    if let Err(e) = std::io::copy(&mut &*src, &mut out) {
        let _ = std::fs::remove_file(&path);
        return Err(copy_error(e));
    }
    Ok(path)
}
