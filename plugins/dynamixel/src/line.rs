//! The serial line to the servos: a real serial device opened with `serialport` (raw 8N1 at the
//! configured baud), or simulated servos behind a pseudo-terminal whose slave end is opened the
//! very same way, so that the driver's bytes cross the kernel's tty layer in both cases.
//!
//! Reads never wait: [`Line::receive`] takes what has arrived (`FIONREAD`, then `read` of that
//! many bytes). Writes go to the tty's output buffer, which a cycle's few dozen bytes never fill.
#![allow(unsafe_code)]

use std::io::{Read as _, Write as _};
use std::os::fd::{AsRawFd as _, FromRawFd as _, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::Duration;

use pbt_dynamixel_protocol::sim::SimBus;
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

/// Moves bytes between a pseudo-terminal's master end and simulated servos: what a client wrote
/// to the slave goes to `bus`, the servos' answers go back. Returns the bytes taken.
pub fn serve_pty(master: &OwnedFd, bus: &mut SimBus, scratch: &mut [u8]) -> std::io::Result<usize> {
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
        let reply = bus.receive(&scratch[..n]);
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

/// Simulated servos on a pseudo-terminal, reached through a [`SerialLine`] on its slave end.
pub struct SimLine {
    line: SerialLine,
    master: OwnedFd,
    /// The servos.
    pub bus: SimBus,
    scratch: Vec<u8>,
}

impl std::fmt::Debug for SimLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimLine")
            .field("line", &self.line)
            .finish_non_exhaustive()
    }
}

impl SimLine {
    /// `bus` behind a new pseudo-terminal, its slave opened at `baud`.
    pub fn new(bus: SimBus, baud: u32) -> Result<SimLine, LineError> {
        let (master, path) = open_pty()?;
        let line = SerialLine::open(&path.display().to_string(), baud)?;
        Ok(SimLine {
            line,
            master,
            bus,
            scratch: vec![0; 4096],
        })
    }

    /// The slave's path.
    pub fn path(&self) -> &Path {
        Path::new(self.line.path())
    }

    fn pump(&mut self) -> Result<(), LineError> {
        serve_pty(&self.master, &mut self.bus, &mut self.scratch).map_err(|e| LineError::Io {
            what: "serve the simulated servos",
            path: self.line.path().to_string(),
            source: e,
        })?;
        Ok(())
    }
}

/// The driver's line: a device, or simulated servos.
#[derive(Debug)]
pub enum Line {
    /// A serial device.
    Serial(SerialLine),
    /// Simulated servos on a pseudo-terminal.
    Sim(Box<SimLine>),
}

impl Line {
    /// Writes `bytes`; simulated servos answer at once.
    pub fn send(&mut self, bytes: &[u8]) -> Result<(), LineError> {
        match self {
            Line::Serial(l) => l.send(bytes),
            Line::Sim(s) => {
                s.line.send(bytes)?;
                s.pump()
            }
        }
    }

    /// Appends what has arrived to `out`, without waiting.
    pub fn receive(&mut self, out: &mut Vec<u8>) -> Result<usize, LineError> {
        match self {
            Line::Serial(l) => l.receive(out),
            Line::Sim(s) => {
                s.pump()?;
                s.line.receive(out)
            }
        }
    }

    /// Drops what is waiting.
    pub fn discard(&mut self) {
        match self {
            Line::Serial(l) => l.discard(),
            Line::Sim(s) => s.line.discard(),
        }
    }

    /// The simulated servos, if these are.
    pub fn sim(&mut self) -> Option<&mut SimBus> {
        match self {
            Line::Serial(_) => None,
            Line::Sim(s) => Some(&mut s.bus),
        }
    }

    /// The device's path.
    pub fn path(&self) -> &str {
        match self {
            Line::Serial(l) => l.path(),
            Line::Sim(s) => s.line.path(),
        }
    }
}
