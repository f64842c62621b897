//! Real-process test harness: a `pbt-driver-host` child per test, a client node in the test.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use pbt_ipc::{Node, NodeOptions, Publisher, Subscriber};
use pbt_msgs::{Control, Event, ModuleCommand, ModuleState, Namespace};

/// Tests share two cores: one host at a time.
static SERIAL: Mutex<()> = Mutex::new(());

pub const WAIT: Duration = Duration::from_secs(20);

pub fn lib(name: &str) -> PathBuf {
    pbt_plugin_loader::built_plugin(name).unwrap_or_else(|e| panic!("{e}"))
}

pub struct Host {
    pub ns: Namespace,
    pub module: usize,
    child: Child,
    log: PathBuf,
    _serial: MutexGuard<'static, ()>,
    pub node: Node,
    pub commands: Publisher<ModuleCommand>,
    pub state: Subscriber<ModuleState>,
    pub events: Publisher<Event>,
    seq_stamp: u64,
}

const ARM: &str = r#"
name = "test_arm"
units = [{ size = "large" }, { size = "medium" }]
modes = "PP"
q0 = [0.0, 0.6, 0.0, 0.6]
"#;

impl Host {
    /// Starts a host for module 1 of a two-unit arm at θ = 0.6 (P) in a fresh namespace.
    pub fn start(test: &str, extra: &[&str]) -> Self {
        Self::start_with(test, &lib("sim"), extra)
    }

    /// [`Host::start`] with another plugin library.
    pub fn start_with(test: &str, plugin: &std::path::Path, extra: &[&str]) -> Self {
        Self::start_arm(test, plugin, extra, "")
    }

    /// [`Host::start_with`] with more lines appended to the arm config.
    pub fn start_arm(
        test: &str,
        plugin: &std::path::Path,
        extra: &[&str],
        arm_extra: &str,
    ) -> Self {
        let serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        let dir =
            std::env::temp_dir().join(format!("pbt-driver-test-{}-{test}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let config = dir.join("arm.toml");
        std::fs::write(&config, format!("{ARM}\n{arm_extra}")).unwrap();
        let log = dir.join("host.log");
        let arm = format!("t{}-{}", std::process::id(), test.replace('_', "-"));
        let ns = Namespace::new(&arm).unwrap();
        let child = Command::new(env!("CARGO_BIN_EXE_pbt-driver-host"))
            .args([
                "--config",
                config.to_str().unwrap(),
                "--module",
                "1",
                "--namespace",
                &arm,
            ])
            .args(["--plugin", plugin.to_str().unwrap()])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("spawn pbt-driver-host");
        pbt_ipc::init_logging();
        let node = Node::with_options(
            &ns,
            "test-client",
            NodeOptions {
                handle_signals: false,
                cleanup_dead_nodes: true,
            },
        )
        .unwrap();
        let commands = node.publisher(&ns.module_command(1).unwrap()).unwrap();
        let state = node.subscriber(&ns.module_state(1).unwrap()).unwrap();
        let events = node.publisher(&ns.events()).unwrap();
        let mut h = Host {
            ns,
            module: 1,
            child,
            log,
            _serial: serial,
            node,
            commands,
            state,
            events,
            seq_stamp: 0,
        };
        h.wait_for("the first state", |_| true);
        // The host's command subscriber must be connected before we stream.
        let t0 = Instant::now();
        while h.commands.subscribers() == 0 {
            h.check_alive();
            assert!(
                t0.elapsed() < WAIT,
                "host never subscribed to commands\n{}",
                h.log()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        h
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    fn check_alive(&mut self) {
        if let Ok(Some(status)) = self.child.try_wait() {
            panic!("pbt-driver-host exited ({status}):\n{}", self.log());
        }
    }

    /// The newest state, waiting up to 1 s for one.
    pub fn latest(&mut self) -> ModuleState {
        self.wait_for("a state", |_| true)
    }

    /// Waits (watchdog: [`WAIT`]) for a state that satisfies `pred`.
    pub fn wait_for(
        &mut self,
        what: &str,
        mut pred: impl FnMut(&ModuleState) -> bool,
    ) -> ModuleState {
        let t0 = Instant::now();
        let mut last = None;
        loop {
            while let Ok(Some(s)) = self.state.next() {
                last = Some(*s);
                if pred(&s) {
                    return *s;
                }
            }
            self.check_alive();
            if t0.elapsed() > WAIT {
                panic!(
                    "timed out waiting for {what}; last state {last:?}\nhost log:\n{}",
                    self.log()
                );
            }
            std::thread::sleep(Duration::from_micros(300));
        }
    }

    /// Sends a position command now.
    pub fn send(&mut self, phi: f64, theta: f64, mode_request: u8) {
        let c = ModuleCommand {
            module: 1,
            control: Control::Position as u8,
            mode_request,
            phi_rad: phi,
            theta_rad: theta,
            ..ModuleCommand::default()
        };
        self.commands.publish(&c).expect("send command");
        self.seq_stamp += 1;
    }

    /// Streams position commands for `dur` at ~1 kHz from `f(t) = (φ, θ)`, calling `each`
    /// with every state received.
    pub fn stream(
        &mut self,
        dur: Duration,
        mode_request: u8,
        mut f: impl FnMut(f64) -> (f64, f64),
        mut each: impl FnMut(&ModuleState, (f64, f64)),
    ) -> u64 {
        let t0 = Instant::now();
        let mut sent = 0;
        while t0.elapsed() < dur {
            let sp = f(t0.elapsed().as_secs_f64());
            self.send(sp.0, sp.1, mode_request);
            sent += 1;
            let tick = Instant::now();
            while tick.elapsed() < Duration::from_micros(900) {
                while let Ok(Some(s)) = self.state.next() {
                    each(&s, sp);
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            self.check_alive();
        }
        sent
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        // SIGTERM for an orderly stop, then make sure.
        let _ = Command::new("kill")
            .arg(self.child.id().to_string())
            .status();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(5) && matches!(self.child.try_wait(), Ok(None)) {
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        // The config and the host's log; a failing test keeps them for a look.
        if !std::thread::panicking() {
            if let Some(dir) = self.log.parent() {
                let _ = std::fs::remove_dir_all(dir);
            }
        }
    }
}
