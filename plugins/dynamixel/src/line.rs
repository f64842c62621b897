//! The driver's line: a serial device ([`pbt_serial_line::SerialLine`]), or simulated servos
//! behind a pseudo-terminal whose slave end is opened the very same way.

use std::path::Path;

use pbt_dynamixel_protocol::sim::SimBus;
pub use pbt_serial_line::{open_pty, serve_pty, LineError, SerialLine};

/// Simulated servos on a pseudo-terminal, reached through a [`SerialLine`] on its slave end.
pub struct SimLine {
    line: SerialLine,
    master: std::os::fd::OwnedFd,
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
        let bus = &mut self.bus;
        serve_pty(&self.master, |b| bus.receive(b), &mut self.scratch).map_err(|e| {
            LineError::Io {
                what: "serve the simulated servos",
                path: self.line.path().to_string(),
                source: e,
            }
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
