//! Processes of the end-to-end tests: locating the built programs, unique namespaces, reading
//! a launcher's progress lines while it runs, checking what an arm left in shared memory.
#![allow(unsafe_code)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

/// `target/<profile>`, where `cargo build --workspace` put the programs and plugins.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target dir")
        .to_path_buf();
    assert!(
        dir.join("pbt").is_file()
            && dir.join("pbt-driver-host").is_file()
            && dir.join("libpbt_plugin_sim.so").is_file(),
        "the end-to-end tests run the built programs in {}: run `cargo build --workspace` first",
        dir.display()
    );
    dir
}

/// A loopback TCP port nobody listens on now (for a test's Zenoh endpoints).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback port")
        .port()
}

/// A namespace no other test (or run) uses.
pub fn namespace(tag: &str) -> String {
    format!("e2e-{tag}-{}", std::process::id())
}

/// Files of a namespace left in shared memory ([`pbt_ipc::namespace_files`], recursive).
pub fn shm_files(ns: &str) -> Vec<PathBuf> {
    match pbt_msgs::Namespace::new(ns) {
        Ok(ns) => pbt_ipc::namespace_files(&ns),
        Err(e) => panic!("test namespace {ns:?}: {e}"),
    }
}

/// Launches of one test binary running at once, at most (`PBT_E2E_LAUNCHES`, default 1): each
/// launch is 6–8 processes at 1 kHz, two or three of them SCHED_FIFO, and a debug build of one
/// takes about 1.15 of this VM's 2 CPUs. Two at once starved the worlds past their 100 ms
/// silence limit whenever the VM's host took a third of its time (a CI run: 26–44 % steal).
fn launch_slots() -> usize {
    std::env::var("PBT_E2E_LAUNCHES")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|n| *n > 0)
        .unwrap_or(1)
}

static RUNNING: (std::sync::Mutex<usize>, std::sync::Condvar) =
    (std::sync::Mutex::new(0), std::sync::Condvar::new());

/// `weight` of the [`launch_slots`], held while a launch runs.
struct Slot(usize);

impl Slot {
    fn take(weight: usize) -> Slot {
        let weight = weight.clamp(1, launch_slots());
        let (m, cv) = &RUNNING;
        let mut n = m.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        while *n + weight > launch_slots() {
            n = cv
                .wait(n)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
        }
        *n += weight;
        Slot(weight)
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let (m, cv) = &RUNNING;
        let mut n = m.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        *n = n.saturating_sub(self.0);
        cv.notify_all();
    }
}

/// A launch slot held by work that loads the machine like a launch without being one (a
/// flat-out replay, a lockstep re-run): tests that run alone wait until it is released.
pub struct LoadSlot(#[allow(dead_code)] Slot);

/// Takes one launch slot (`alone`: every slot) until the returned guard is dropped.
pub fn load_slot(alone: bool) -> LoadSlot {
    LoadSlot(Slot::take(if alone { usize::MAX } else { 1 }))
}

/// Runs `cmd` to its end in a [`load_slot`]: a check after a launch (a rerun SDK reading a
/// recording takes a core for seconds) must not run beside a launch that runs alone.
pub fn output_in_slot(cmd: &mut Command) -> std::io::Result<std::process::Output> {
    let _slot = load_slot(false);
    cmd.output()
}

/// A `pbt launch` whose stdout lines arrive on a channel.
pub struct Launcher {
    /// The process.
    pub child: Child,
    lines: Receiver<String>,
    /// Every line so far.
    pub seen: Vec<String>,
    // Released when the launch ended (finish) or the test let go of it.
    _slot: Option<Slot>,
}

/// A test that fails while its launch runs stops it (SIGTERM: the launch shuts down in order;
/// SIGKILL after 10 s), so the next tests do not share the machine with a leftover arm.
impl Drop for Launcher {
    fn drop(&mut self) {
        if !matches!(self.child.try_wait(), Ok(None)) {
            return;
        }
        crate::term(self.child.id());
        let end = Instant::now() + Duration::from_secs(10);
        while matches!(self.child.try_wait(), Ok(None)) && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Launcher {
    /// Starts `pbt launch CONFIG --no-build ARGS…` in one of the concurrent-launch slots
    /// (`PBT_E2E_LAUNCHES`).
    pub fn start(config: &str, args: &[&str]) -> Launcher {
        Self::spawn(config, args, Slot::take(1))
    }

    /// [`Launcher::start`] with every launch slot: no other launch of the test binary runs
    /// beside it (a launch whose physics must keep its 1 kHz on a loaded 2-core machine).
    pub fn start_alone(config: &str, args: &[&str]) -> Launcher {
        Self::spawn(config, args, Slot::take(usize::MAX))
    }

    fn spawn(config: &str, args: &[&str], slot: Slot) -> Launcher {
        let mut child = Command::new(bin_dir().join("pbt"))
            .arg("launch")
            .arg(crate::root().join(config))
            .arg("--no-build")
            .args(args)
            .current_dir(std::env::temp_dir())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start pbt launch");
        let (tx, rx) = channel();
        let stdout = child.stdout.take().expect("stdout");
        let stderr = child.stderr.take().expect("stderr");
        let tx2 = tx.clone();
        std::thread::spawn(move || {
            for l in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send(l);
            }
        });
        std::thread::spawn(move || {
            for l in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = tx2.send(format!("[stderr] {l}"));
            }
        });
        Launcher {
            child,
            lines: rx,
            seen: Vec::new(),
            _slot: Some(slot),
        }
    }

    /// Waits for a line containing `needle`; panics with every line seen if none came before
    /// the [`WATCHDOG`](crate::WATCHDOG) (a hung launch, not a slow one).
    pub fn wait_for(&mut self, needle: &str) -> String {
        let timeout = crate::WATCHDOG;
        let end = Instant::now() + timeout;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if l.contains(needle) {
                        return l;
                    }
                }
                Err(_) => panic!(
                    "no line with {needle:?} within {timeout:?}; output so far:\n{}",
                    self.seen.join("\n")
                ),
            }
        }
    }

    /// Waits for the process to end (at most the [`WATCHDOG`](crate::WATCHDOG)) and collects
    /// the rest of its output.
    pub fn finish(&mut self) -> (i32, String) {
        let timeout = crate::WATCHDOG;
        let end = Instant::now() + timeout;
        let code = loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                break s.code().unwrap_or(-1);
            }
            if Instant::now() > end {
                let _ = self.child.kill();
                panic!(
                    "pbt launch did not end within {timeout:?}; output:\n{}",
                    self.seen.join("\n")
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(300)) {
            self.seen.push(l);
        }
        self._slot = None;
        (code, self.seen.join("\n"))
    }

    /// The pid of process `name` from its newest `ready` line so far (a restart's replaces it).
    pub fn ready_pid(&self, name: &str) -> u32 {
        let needle = format!("ready  {name} ");
        let line = self
            .seen
            .iter()
            .rev()
            .find(|s| s.contains(&needle))
            .unwrap_or_else(|| panic!("no ready line for {name}:\n{}", self.seen.join("\n")));
        Self::pid_of(line)
    }

    /// The pid of a process from its `ready` line (`  ready  driver-1     pid 1234 …`).
    pub fn pid_of(line: &str) -> u32 {
        line.split("pid")
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|p| p.parse().ok())
            .expect("pid in ready line")
    }
}

/// Whether a process exists and is not a zombie ([`pbt_ipc::process_alive`]).
pub fn alive(pid: u32) -> bool {
    pbt_ipc::process_alive(pid)
}

/// Sends `sig` to `pid`; false when kill(2) refused (no such process).
fn send(pid: u32, sig: libc::c_int) -> bool {
    // SAFETY: kill(2) on a pid this test started or read from the launcher's output.
    unsafe { libc::kill(pid as libc::pid_t, sig) == 0 }
}

/// Sends SIGTERM (an orderly stop).
pub fn term(pid: u32) {
    send(pid, libc::SIGTERM);
}

/// Sends SIGKILL.
pub fn kill9(pid: u32) {
    send(pid, libc::SIGKILL);
}

/// Suspends a process (SIGSTOP), as a stall of the machine would; panics if it is gone.
pub fn suspend(pid: u32) {
    assert!(send(pid, libc::SIGSTOP), "SIGSTOP {pid}");
}

/// Resumes a [`suspend`]ed process (SIGCONT); panics if it is gone.
pub fn resume(pid: u32) {
    assert!(send(pid, libc::SIGCONT), "SIGCONT {pid}");
}

/// Stops a child in order (SIGTERM), and with SIGKILL when it has not exited within `grace`:
/// a hung child must fail its test, not hang it. Returns whether it exited on its own.
pub fn stop(child: &mut Child, grace: Duration) -> bool {
    term(child.id());
    let end = Instant::now() + grace;
    while Instant::now() < end {
        if let Ok(Some(_)) = child.try_wait() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    false
}

/// A child process a test owns, stopped when dropped: SIGCONT (a test may have stopped it),
/// then [`stop`] with 10 s of grace.
pub struct StopOnDrop(pub Child);

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        send(self.0.id(), libc::SIGCONT);
        if !stop(&mut self.0, Duration::from_secs(10)) {
            eprintln!(
                "pid {} did not stop within 10 s of SIGTERM: killed",
                self.0.id()
            );
        }
    }
}
