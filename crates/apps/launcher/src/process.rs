//! Child processes that never outlive the launcher.
//!
//! Each child asks the kernel for SIGKILL when the launcher dies (`PR_SET_PDEATHSIG`), so even a
//! `kill -9` of the launcher leaves no orphan; each runs in its own process group so that a
//! terminal's Ctrl-C reaches the launcher alone, which then shuts the arm down in order.
#![allow(unsafe_code)]

use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};

/// What to run for one managed process.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessSpec {
    /// Name in progress lines and the summary, e.g. `driver-2`.
    pub name: String,
    /// Executable.
    pub program: PathBuf,
    /// Arguments.
    pub args: Vec<String>,
    /// Whether it sends heartbeats (every pbt node does).
    pub heartbeats: bool,
    /// CPUs it is pinned to (`[launch] cpus`); empty: wherever the kernel places it.
    pub cpus: Vec<usize>,
    /// Heartbeat silence after which it counts as hung `[s]`, when not the launch's
    /// `heartbeat_timeout_s` (at least that).
    pub heartbeat_timeout_s: Option<f64>,
}

/// `close_range` flag: mark the descriptors close-on-exec instead of closing them (Linux 5.11).
const CLOSE_RANGE_CLOEXEC: libc::c_uint = 1 << 2;

/// Starts `spec` as a child bound to the launcher's life.
pub fn spawn(spec: &ProcessSpec) -> std::io::Result<Child> {
    let parent = std::process::id() as libc::pid_t;
    // Built before the fork: the closure below may not allocate.
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes inside it (indices were
    // checked against the online CPUs when the config was read).
    #[allow(unsafe_code)]
    let affinity = (!spec.cpus.is_empty()).then(|| unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in &spec.cpus {
            libc::CPU_SET(c, &mut set);
        }
        set
    });
    let mut cmd = Command::new(&spec.program);
    cmd.args(&spec.args).stdin(Stdio::null());
    // SAFETY: the closure runs between fork and exec and only calls async-signal-safe functions
    // (prctl, getppid, setpgid, close_range, sched_setaffinity, _exit), reading only the
    // affinity set built before the fork.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGKILL as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher may have died before prctl took effect.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            if libc::setpgid(0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher's own iceoryx2 node keeps descriptors open that are not
            // close-on-exec; a child must not inherit them (an inherited copy made a child's
            // subscribers miss samples). Mark every descriptor above stderr close-on-exec.
            libc::syscall(libc::SYS_close_range, 3u32, u32::MAX, CLOSE_RANGE_CLOEXEC);
            // Pinned before exec: every thread the program starts inherits it.
            if let Some(set) = &affinity {
                if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
    cmd.spawn()
}

/// Sends `signal` to a child.
pub fn signal(child: &Child, signal: libc::c_int) {
    // SAFETY: kill(2) with a pid we own; a stale pid only yields ESRCH.
    unsafe {
        libc::kill(child.id() as libc::pid_t, signal);
    }
}

/// "exit code 3", "killed by signal 9 (SIGKILL)".
pub fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}{}", signal_name(s)),
        _ => "ended".to_string(),
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGKILL => " (SIGKILL)",
        libc::SIGTERM => " (SIGTERM)",
        libc::SIGINT => " (SIGINT)",
        libc::SIGSEGV => " (SIGSEGV)",
        libc::SIGABRT => " (SIGABRT)",
        _ => "",
    }
}

#[cfg(test)]
mod fd_tests {
    use super::*;

    #[test]
    #[allow(unsafe_code)]
    fn a_child_inherits_no_descriptor_of_the_launcher() {
        // A descriptor without close-on-exec, as iceoryx2 leaves some.
        let path = std::ffi::CString::new("/dev/null").unwrap();
        // SAFETY: open(2) with a valid path; the descriptor is closed below.
        let opened = unsafe { libc::open(path.as_ptr(), libc::O_RDONLY) };
        assert!(opened > 2);
        // Moved high, away from what the child opens itself (`ls` reads /proc/self/fd at 3).
        // SAFETY: dup2 onto a free number; both are closed below.
        let fd = unsafe { libc::dup2(opened, 57) };
        assert_eq!(fd, 57);
        let out = std::env::temp_dir().join(format!("pbt-fd-test-{}", std::process::id()));
        let spec = ProcessSpec {
            name: "fds".into(),
            program: "/bin/sh".into(),
            args: vec!["-c".into(), format!("ls /proc/self/fd > {}", out.display())],
            heartbeats: false,
            cpus: Vec::new(),
            heartbeat_timeout_s: None,
        };
        let mut child = spawn(&spec).unwrap();
        assert!(child.wait().unwrap().success());
        let listed = std::fs::read_to_string(&out).unwrap();
        let _ = std::fs::remove_file(&out);
        // SAFETY: our own descriptor.
        unsafe {
            libc::close(fd);
            libc::close(opened);
        }
        let fds: Vec<i32> = listed
            .lines()
            .filter_map(|l| l.trim().parse().ok())
            .collect();
        assert!(!fds.contains(&fd), "the child got descriptor {fd}: {fds:?}");
    }
}
