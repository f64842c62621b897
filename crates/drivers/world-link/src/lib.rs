//! The link between the sim plugins and the world process (`pbt-sim-world`): a sim plugin is
//! its module's window onto the world. It sends its motors' setpoints ([`Command`]) and reads
//! the world's measurement of them ([`State`]), one datagram each on a Unix datagram socket in
//! the arm's private folder (`<arm root>/world.sock`, the driver host tells the plugin where).
//! Module 0 is the host arm (its driver, `pbt-host-driver`, speaks the same link).
//!
//! Why a socket and not the arm's iceoryx2 services: a plugin is a shared library with its own
//! copy of every crate it links, and two iceoryx2 instances in one process (the host's and the
//! plugin's) hand out colliding node and port ids. One datagram of at most
//! [`codec::MAX_DATAGRAM`] bytes each way per cycle, no thread, no blocking call and no
//! allocation in the loop ([`WorldClient::latest_into`]).
//!
//! ```
//! use pbt_world_link::{Command, Datagram, WorldClient, WorldServer};
//! let dir = std::env::temp_dir().join(format!("pbt-link-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir)?;
//! let mut server = WorldServer::bind(dir.join("world.sock"), 1)?;
//! let state = pbt_world_link::State { module: 1, step: 1, sim_time_ns: 1_000_000,
//!     clutch: pbt_world::ClutchState::Released, stopped: false, fault_flags: 0,
//!     motors: vec![], fault_text: String::new() };
//! let (tx, rx) = std::sync::mpsc::channel();
//! let path = dir.join("world.sock");
//! let plugin = std::thread::spawn(move || {
//!     let (mut client, first) = WorldClient::connect(&path, 1, std::time::Duration::from_secs(2)).unwrap().unwrap();
//!     client.send(&Command { module: 1, cycle: 7, ..Command::default() }).unwrap();
//!     tx.send(first.step).unwrap();
//! });
//! // The world answers the plugin's hello with a state, then takes its command.
//! let mut got = None;
//! while got.is_none() {
//!     server.poll(|c| got = Some(c.cycle))?;
//!     server.send_state(&state)?;
//!     std::thread::sleep(std::time::Duration::from_millis(1));
//! }
//! assert_eq!(got, Some(7));
//! assert_eq!(rx.recv()?, 1);
//! plugin.join().unwrap();
//! # std::fs::remove_dir_all(&dir)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod codec;

pub use codec::{decode, encode, Command, Datagram, State};

use std::io::ErrorKind;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The world's socket in an arm's private folder.
pub fn socket_path(arm_root: &Path) -> PathBuf {
    arm_root.join("world.sock")
}

/// What can go wrong on the link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// A datagram that is not one of ours.
    #[error("world link: malformed datagram: {0}")]
    Malformed(&'static str),
    /// A datagram of another version of pbt.
    #[error("world link: datagram version {got}, this build speaks {want}")]
    Version {
        /// The datagram's.
        got: u8,
        /// Ours.
        want: u8,
    },
    /// The world's socket is gone (the world process ended).
    #[error("world link: the world process is gone ({0})")]
    Gone(String),
    /// The world's step has not changed for `ms` milliseconds.
    #[error("the world process has been silent for {ms} ms (last step {step})")]
    Silent {
        /// How long.
        ms: u64,
        /// Its last step.
        step: u64,
    },
    /// The socket refused.
    #[error("world link: {what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The cause.
        source: std::io::Error,
    },
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> LinkError {
    let what = what.into();
    move |source| LinkError::Io { what, source }
}

fn is_gone(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::ConnectionRefused | ErrorKind::NotFound | ErrorKind::NotConnected
    )
}

/// A sim plugin's end: bound to its own socket next to the world's, sending to the world's path.
#[derive(Debug)]
pub struct WorldClient {
    sock: UnixDatagram,
    own: PathBuf,
    server: PathBuf,
    buf: Vec<u8>,
    rbuf: Vec<u8>,
}

static CLIENTS: AtomicU64 = AtomicU64::new(0);

impl WorldClient {
    /// Connects module `module`'s plugin to the world at `server`; waits up to `wait` for the
    /// world's first state. `Ok(None)` at once when there is no socket at `server`, and when no
    /// world answered in time.
    pub fn connect(
        server: &Path,
        module: u16,
        wait: Duration,
    ) -> Result<Option<(Self, State)>, LinkError> {
        if !server.exists() {
            return Ok(None);
        }
        let dir = server.parent().unwrap_or(Path::new("."));
        let own = dir.join(format!(
            "w{module}-{}-{}.sock",
            std::process::id(),
            CLIENTS.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_file(&own);
        let sock = UnixDatagram::bind(&own).map_err(io(format!("bind {}", own.display())))?;
        let mut client = Self {
            sock,
            own,
            server: server.to_path_buf(),
            buf: Vec::with_capacity(codec::MAX_DATAGRAM),
            rbuf: vec![0; codec::MAX_DATAGRAM + 16],
        };
        let deadline = Instant::now() + wait;
        client
            .sock
            .set_read_timeout(Some(Duration::from_millis(5)))
            .map_err(io("set a read timeout"))?;
        while Instant::now() < deadline {
            match client.send_datagram(&Datagram::Hello { module }) {
                Ok(()) => {}
                Err(LinkError::Gone(_)) => {
                    std::thread::sleep(Duration::from_millis(5));
                    continue;
                }
                Err(e) => return Err(e),
            }
            match client.sock.recv_from(&mut client.rbuf) {
                Ok((n, from)) => {
                    if !client.is_world(&from) {
                        continue;
                    }
                    if let Datagram::State(s) = decode(&client.rbuf[..n])? {
                        client
                            .sock
                            .set_nonblocking(true)
                            .map_err(io("make the socket non-blocking"))?;
                        return Ok(Some((client, s)));
                    }
                }
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e) => return Err(io("receive")(e)),
            }
        }
        Ok(None)
    }

    fn is_world(&self, from: &std::os::unix::net::SocketAddr) -> bool {
        from.as_pathname() == Some(self.server.as_path())
    }

    fn send_datagram(&mut self, d: &Datagram) -> Result<(), LinkError> {
        encode(d, &mut self.buf);
        self.send_buffer()
    }

    /// Sends to the world's path, unconnected: a world restarted at the same path is reached
    /// at once (it learns the sender from the datagram), and the kernel's per-receiver queue
    /// limit applies to the world's states, so that a plugin that stops reading (its process
    /// stopped) cannot fill the world's send buffer and cut the other modules off.
    fn send_buffer(&mut self) -> Result<(), LinkError> {
        match self.sock.send_to(&self.buf, &self.server) {
            Ok(_) => Ok(()),
            // A full queue drops the datagram: the next cycle sends newer setpoints.
            Err(e) if e.kind() == ErrorKind::WouldBlock => Ok(()),
            Err(e) if is_gone(&e) => Err(LinkError::Gone(e.to_string())),
            Err(e) => Err(io(format!("send to {}", self.server.display()))(e)),
        }
    }

    /// Sends setpoints (never blocks; a full queue drops them, the next cycle sends newer).
    /// When the world is gone, reconnects to a world that came back at the same path.
    pub fn send(&mut self, c: &Command) -> Result<(), LinkError> {
        codec::encode_command(c, &mut self.buf);
        self.send_buffer()
    }

    /// The newest state that arrived since the last call (older ones are dropped), `None` when
    /// nothing arrived.
    pub fn latest(&mut self) -> Result<Option<State>, LinkError> {
        let mut s = State {
            module: 0,
            step: 0,
            sim_time_ns: 0,
            clutch: pbt_world::ClutchState::Released,
            stopped: false,
            fault_flags: 0,
            motors: Vec::new(),
            fault_text: String::new(),
        };
        Ok(self.latest_into(&mut s)?.then_some(s))
    }

    /// [`WorldClient::latest`] into `out`, without allocating once `out` is warm: what a
    /// driver's cycle calls. False when nothing arrived (then `out` is unchanged).
    pub fn latest_into(&mut self, out: &mut State) -> Result<bool, LinkError> {
        let mut got = false;
        loop {
            match self.sock.recv_from(&mut self.rbuf) {
                Ok((n, from)) if self.is_world(&from) => {
                    got |= codec::decode_state_into(&self.rbuf[..n], out)?;
                }
                Ok(_) => {}
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(got),
                Err(e) => return Err(io("receive")(e)),
            }
        }
    }
}

impl Drop for WorldClient {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.own);
    }
}

/// A world measurement older than this is a timeout for a plugin `[ms]`, once the plugin has also
/// polled [`WORLD_SILENT_POLLS`] times without a new step. A world that died is found at once
/// (the next send to its socket is refused: [`LinkError::Gone`]); this is for a world that lives
/// but does not step. It is a second, not less: a virtual machine's host takes one vCPU away for
/// 100 ms and more while the other runs (measured here: 30–44 % steal), which froze the world's
/// physics while its drivers kept polling, and the simulated arm stands still meanwhile.
pub const WORLD_SILENT_MS: u64 = 1000;

/// Polls without a new step that a silence needs besides [`WORLD_SILENT_MS`]: a machine that
/// stalls as a whole (a virtual machine whose CPUs are taken away, a suspended laptop) stalls the
/// simulated physics with the driver, and is not the world going silent; only a world that stays
/// silent while the driver keeps running is.
pub const WORLD_SILENT_POLLS: u32 = 10;

/// How long a plugin's configure waits for the world's first measurement `[ms]`.
pub const WORLD_WAIT_MS: u64 = 300;

/// A plugin's view of its module in the world: the newest state, and whether the world has
/// gone silent (no new step for [`WORLD_SILENT_MS`] and [`WORLD_SILENT_POLLS`] polls).
#[derive(Debug)]
pub struct WorldFeed {
    client: WorldClient,
    latest: State,
    changed_ns: Option<u64>,
    polls_since_change: u32,
}

impl WorldFeed {
    /// The feed of a connected client, from the world's first state.
    pub fn new(client: WorldClient, first: State) -> Self {
        Self {
            client,
            latest: first,
            changed_ns: None,
            polls_since_change: 0,
        }
    }

    /// Connects module `module` to the world at `path` ([`WorldClient::connect`], waiting up to
    /// [`WORLD_WAIT_MS`]); `None` when no world answered.
    pub fn connect(path: &Path, module: u16) -> Result<Option<Self>, LinkError> {
        let wait = Duration::from_millis(WORLD_WAIT_MS);
        Ok(WorldClient::connect(path, module, wait)?.map(|(c, s)| Self::new(c, s)))
    }

    /// Takes what arrived; the newest state, or [`LinkError::Silent`] when the world's step has
    /// not changed for more than [`WORLD_SILENT_MS`] by `now_ns` (local monotonic time) and over
    /// the last [`WORLD_SILENT_POLLS`] calls.
    pub fn refresh(&mut self, now_ns: u64) -> Result<&State, LinkError> {
        let before = self.latest.step;
        let fresh = self.client.latest_into(&mut self.latest)?;
        if (fresh && self.latest.step != before) || self.changed_ns.is_none() {
            self.changed_ns = Some(now_ns);
            self.polls_since_change = 0;
        } else {
            self.polls_since_change = self.polls_since_change.saturating_add(1);
        }
        let silent_ms = now_ns.saturating_sub(self.changed_ns.unwrap_or(now_ns)) / 1_000_000;
        if silent_ms > WORLD_SILENT_MS && self.polls_since_change >= WORLD_SILENT_POLLS {
            return Err(LinkError::Silent {
                ms: silent_ms,
                step: self.latest.step,
            });
        }
        Ok(&self.latest)
    }

    /// The newest state taken.
    pub fn latest(&self) -> &State {
        &self.latest
    }

    /// Sends setpoints ([`WorldClient::send`]).
    pub fn send(&mut self, c: &Command) -> Result<(), LinkError> {
        self.client.send(c)
    }
}

/// The world's end: one socket, the newest plugin of each module as its peer.
#[derive(Debug)]
pub struct WorldServer {
    sock: UnixDatagram,
    path: PathBuf,
    peers: Vec<Option<PathBuf>>,
    buf: Vec<u8>,
    rbuf: Vec<u8>,
}

impl WorldServer {
    /// Binds `path` (replacing a stale socket) for an arm of `modules` modules (and module 0,
    /// the host arm).
    pub fn bind(path: impl AsRef<Path>, modules: usize) -> Result<Self, LinkError> {
        let path = path.as_ref().to_path_buf();
        let _ = std::fs::remove_file(&path);
        let sock = UnixDatagram::bind(&path).map_err(io(format!("bind {}", path.display())))?;
        sock.set_nonblocking(true)
            .map_err(io("make the socket non-blocking"))?;
        Ok(Self {
            sock,
            path,
            peers: vec![None; modules + 1],
            buf: Vec::with_capacity(codec::MAX_DATAGRAM),
            rbuf: vec![0; codec::MAX_DATAGRAM + 16],
        })
    }

    /// The socket's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether module k (0: the host arm) has a driver connected.
    pub fn connected(&self, k: usize) -> bool {
        self.peers.get(k).is_some_and(Option::is_some)
    }

    /// Takes every datagram that arrived: hellos register their sender as module k's plugin,
    /// commands go to `on_command` (and register their sender too). Returns how many commands
    /// came. Malformed datagrams and unknown modules are skipped.
    pub fn poll(&mut self, mut on_command: impl FnMut(Command)) -> Result<usize, LinkError> {
        let mut commands = 0;
        loop {
            let (n, from) = match self.sock.recv_from(&mut self.rbuf) {
                Ok(x) => x,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(commands),
                Err(e) => return Err(io("receive")(e)),
            };
            let Ok(d) = decode(&self.rbuf[..n]) else {
                continue;
            };
            let module = match &d {
                Datagram::Hello { module } => *module,
                Datagram::Command(c) => c.module,
                Datagram::State(_) => continue,
            };
            let Some(slot) = self.peers.get_mut(usize::from(module)) else {
                continue;
            };
            if let Some(p) = from.as_pathname() {
                if slot.as_deref() != Some(p) {
                    *slot = Some(p.to_path_buf());
                }
            }
            if let Datagram::Command(c) = d {
                commands += 1;
                on_command(c);
            }
        }
    }

    /// Sends module `s.module`'s state to its plugin, if one is connected; a plugin that went
    /// away is forgotten.
    pub fn send_state(&mut self, s: &State) -> Result<(), LinkError> {
        let i = usize::from(s.module);
        let Some(Some(peer)) = self.peers.get(i) else {
            return Ok(());
        };
        codec::encode_state(s, &mut self.buf);
        match self.sock.send_to(&self.buf, peer) {
            Ok(_) => Ok(()),
            Err(e) if e.kind() == ErrorKind::WouldBlock => Ok(()),
            Err(e) if is_gone(&e) => {
                self.peers[i] = None;
                Ok(())
            }
            Err(e) => Err(io(format!("send to {}", peer.display()))(e)),
        }
    }
}

impl Drop for WorldServer {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}
