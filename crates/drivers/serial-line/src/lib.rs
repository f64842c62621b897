//! A serial line to a device: a real serial port opened with `serialport` (raw 8N1 at the
//! configured baud), or the slave end of a pseudo-terminal behind which a simulated device
//! answers ([`open_pty`], [`serve_pty`]), opened the very same way, so that a driver's bytes cross
//! the kernel's tty layer in both cases.
//!
//! Reads never wait: [`SerialLine::receive`] takes what has arrived (`FIONREAD`, then `read` of
//! that many bytes). Writes go to the tty's output buffer, which a cycle's few dozen bytes never
//! fill.
#![allow(unsafe_code)]
#![deny(missing_docs)]

use std::io::{Read as _, Write as _};
use std::os::fd::{AsRawFd as _, FromRawFd as _, OwnedFd};
use std::path::PathBuf;
use std::time::Duration;

use serialport::SerialPort as _;

/// A failure of the line.
#[derive(Debug, thiserror::Error)]
pub enum LineError {
    /// The device could not be opened or configured.
    #[error("cannot open {path} at {baud} baud: {source}")]
    Open {
        /// The device.
        path: String,
        /// The rate asked for.
        baud: u32,
        /// Why.
        source: serialport::Error,
    },
    /// A pseudo-terminal could not be made.
    #[error("cannot make a pseudo-terminal: {0}")]
    Pty(std::io::Error),
    /// Reading or writing failed.
    #[error("{what} on {path}: {source}")]
    Io {
        /// Read or write.
        what: &'static str,
        /// The device.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

/// A serial device, raw 8N1, shared (not exclusive: `pbt dxl scan` may look at it too).
pub struct SerialLine {
    port: serialport::TTYPort,
    path: String,
}

impl std::fmt::Debug for SerialLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialLine")
            .field("path", &self.path)
            .finish()
    }
}

impl SerialLine {
    /// Opens `path` at `baud`.
    pub fn open(path: &str, baud: u32) -> Result<SerialLine, LineError> {
        let open = |e| LineError::Open {
            path: path.to_string(),
            baud,
            source: e,
        };
        let mut port = serialport::new(path, baud)
            .timeout(Duration::ZERO)
            .open_native()
            .map_err(open)?;
        port.set_exclusive(false).map_err(open)?;
        let _ = port.clear(serialport::ClearBuffer::All);
        Ok(SerialLine {
            port,
            path: path.to_string(),
        })
    }

    /// The device's path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Writes `bytes` to the line.
    pub fn send(&mut self, bytes: &[u8]) -> Result<(), LineError> {
        self.port.write_all(bytes).map_err(|e| LineError::Io {
            what: "write",
            path: self.path.clone(),
            source: e,
        })
    }

    /// Appends what has arrived to `out` without waiting; returns how many bytes.
    pub fn receive(&mut self, out: &mut Vec<u8>) -> Result<usize, LineError> {
        let mut total = 0;
        loop {
            let n = self.port.bytes_to_read().unwrap_or(0) as usize;
            if n == 0 {
                return Ok(total);
            }
            let at = out.len();
            out.resize(at + n, 0);
            match self.port.read(&mut out[at..]) {
                Ok(k) => {
                    out.truncate(at + k);
                    total += k;
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                    out.truncate(at);
                    return Ok(total);
                }
                Err(e) => {
                    out.truncate(at);
                    return Err(LineError::Io {
                        what: "read",
                        path: self.path.clone(),
                        source: e,
                    });
                }
            }
        }
    }

    /// Drops whatever is waiting in both directions.
    pub fn discard(&mut self) {
        let _ = self.port.clear(serialport::ClearBuffer::All);
    }
}

/// Opens a pseudo-terminal: its master end (non-blocking) and the path of its slave, left in
/// raw mode so that no byte is translated or echoed before a client sets its own.
pub fn open_pty() -> Result<(OwnedFd, PathBuf), LineError> {
    let last = || LineError::Pty(std::io::Error::last_os_error());
    // SAFETY: plain libc calls on a descriptor we own; ptsname_r writes into our buffer.
    unsafe {
        let fd =
            libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK | libc::O_CLOEXEC);
        if fd < 0 {
            return Err(last());
        }
        let master = OwnedFd::from_raw_fd(fd);
        if libc::grantpt(fd) != 0 || libc::unlockpt(fd) != 0 {
            return Err(last());
        }
        let mut name = [0 as libc::c_char; 128];
        if libc::ptsname_r(fd, name.as_mut_ptr(), name.len()) != 0 {
            return Err(last());
        }
        let path = std::ffi::CStr::from_ptr(name.as_ptr())
            .to_string_lossy()
            .into_owned();
        let slave = libc::open(
            name.as_ptr(),
            libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC,
        );
        if slave >= 0 {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(slave, &mut t) == 0 {
                libc::cfmakeraw(&mut t);
                libc::tcsetattr(slave, libc::TCSANOW, &t);
            }
            libc::close(slave);
        }
        Ok((master, PathBuf::from(path)))
    }
}

/// Moves bytes between a pseudo-terminal's master end and a simulated device: what a client
/// wrote to the slave goes to `respond`, whose answer goes back. Never waits for input; returns
/// the bytes taken.
pub fn serve_pty(
    master: &OwnedFd,
    mut respond: impl FnMut(&[u8]) -> Vec<u8>,
    scratch: &mut [u8],
) -> std::io::Result<usize> {
    let mut taken = 0;
    loop {
        // SAFETY: reading into our own buffer from a descriptor we own.
        let n = unsafe {
            libc::read(
                master.as_raw_fd(),
                scratch.as_mut_ptr().cast(),
                scratch.len(),
            )
        };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            return match e.kind() {
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted => Ok(taken),
                // EIO: no slave is open (yet, or any more).
                _ if e.raw_os_error() == Some(libc::EIO) => Ok(taken),
                _ => Err(e),
            };
        }
        if n == 0 {
            return Ok(taken);
        }
        let n = n as usize;
        taken += n;
        let reply = respond(&scratch[..n]);
        let mut sent = 0;
        while sent < reply.len() {
            // SAFETY: writing from our own buffer to a descriptor we own.
            let w = unsafe {
                libc::write(
                    master.as_raw_fd(),
                    reply[sent..].as_ptr().cast(),
                    reply.len() - sent,
                )
            };
            if w < 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::WouldBlock {
                    std::thread::yield_now();
                    continue;
                }
                return Err(e);
            }
            sent += w as usize;
        }
    }
}
