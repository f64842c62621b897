//! Step 2: start the processes in order, wait for each to be ready, supervise and restart them.
//!
//! Supervision never blocks on one process: a restarted process is waited for across passes
//! while the others are watched, a hung one gets SIGTERM (a driver host then brakes and holds)
//! and SIGKILL only after `[launch] stop_grace_s`, and a failed restart is retried with backoff
//! until `max_restarts`.

use crate::plan::rename_recording;
use crate::process;
use crate::{Launch, LaunchError, RestartPolicy};
use pbt_msgs::{Event, EventKind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Set by SIGHUP (the terminal went away): the launch shuts down in order, as on SIGINT.
static HANGUP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_hangup(_: libc::c_int) {
    HANGUP.store(true, Ordering::SeqCst);
}

/// Makes SIGHUP a request for an orderly shutdown instead of the default (die at once, and the
/// children with us through `PR_SET_PDEATHSIG`, skipping the drivers' orderly stop).
#[allow(unsafe_code)]
fn handle_hangup() {
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_hangup as extern "C" fn(libc::c_int) as usize;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGHUP, &sa, std::ptr::null_mut());
    }
}

/// The backoff before restart number `n + 1`: `base` doubled per earlier restart.
pub(crate) fn backoff(base_ms: u64, n: u32) -> Duration {
    Duration::from_millis(base_ms.saturating_mul(1 << n.min(10)))
}

impl crate::Launch {
    /// Starts every process in order, each after the previous reported ready.
    pub fn start(&mut self) -> Result<(), LaunchError> {
        handle_hangup();
        for i in 0..self.procs.len() {
            self.start_one(i)?;
            self.wait_ready(i)?;
        }
        let n = self.procs.len();
        self.say(&format!(
            "pbt launch: all {n} processes ready in {:.2} s",
            self.started.elapsed().as_secs_f64()
        ));
        Ok(())
    }

    fn start_one(&mut self, i: usize) -> Result<(), LaunchError> {
        let p = &mut self.procs[i];
        let child = process::spawn(&p.spec).map_err(|cause| LaunchError::Spawn {
            name: p.spec.name.clone(),
            program: p.spec.program.clone(),
            cause,
        })?;
        p.pid = child.id();
        p.child = Some(child);
        p.started_at = Instant::now();
        p.ended = "running".into();
        p.stopping = None;
        Ok(())
    }

    /// The newest heartbeat of process `i`, if its node reported one.
    fn heartbeat_of(&self, i: usize) -> Option<pbt_msgs::Heartbeat> {
        let pid = self.procs[i].pid;
        self.monitor
            .nodes()
            .values()
            .find(|l| l.last.pid == pid)
            .map(|l| l.last)
    }

    fn wait_ready(&mut self, i: usize) -> Result<(), LaunchError> {
        let timeout = Duration::from_secs_f64(self.cfg.ready_timeout_s);
        let t0 = Instant::now();
        loop {
            self.monitor.poll()?;
            let pid = self.procs[i].pid;
            if let Some(hb) = self.heartbeat_of(i) {
                self.procs[i].last_heartbeat = Some(hb);
                let name = self.procs[i].spec.name.clone();
                self.say(&format!(
                    "  ready  {name:<12} pid {pid:<7} in {:>5} ms",
                    t0.elapsed().as_millis()
                ));
                return Ok(());
            }
            let name = self.procs[i].spec.name.clone();
            if let Some(child) = self.procs[i].child.as_mut() {
                if let Ok(Some(status)) = child.try_wait() {
                    self.procs[i].child = None;
                    self.procs[i].ended = format!("{} during start-up", process::describe(status));
                    return Err(LaunchError::Start {
                        name,
                        reason: format!("exited during start-up ({})", process::describe(status)),
                    });
                }
            }
            if t0.elapsed() > timeout {
                return Err(LaunchError::Start {
                    name,
                    reason: format!("no heartbeat within {:.1} s", timeout.as_secs_f64()),
                });
            }
            if !self.node.wait(Duration::from_millis(5)) {
                return Err(LaunchError::Start {
                    name,
                    reason: "interrupted by a signal".into(),
                });
            }
        }
    }

    /// One supervision pass over every process: readiness of restarts, hung ones, ended ones,
    /// due restarts. Never waits for a single process.
    pub fn supervise(&mut self) -> Result<(), LaunchError> {
        self.monitor.poll()?;
        self.watch_modules();
        for i in 0..self.procs.len() {
            self.check_ready(i);
            self.check_hung(i);
            self.check_ended(i)?;
            self.check_restart_due(i)?;
        }
        Ok(())
    }

    /// Remembers each module's newest state: a restarted driver host keeps its e-stop latch and
    /// resumes where the module was (the kinematics process may be restarting too).
    fn watch_modules(&mut self) {
        for (k, sub) in &self.states {
            if let Ok(Some(s)) = sub.latest() {
                let latched = s.fault_flags & pbt_msgs::fault::ESTOP != 0;
                let at = (s.phi_rad, s.theta_rad, s.mode == pbt_msgs::MODE_BENDING);
                let finite = at.0.is_finite() && at.1.is_finite();
                for p in self.procs.iter_mut().filter(|p| p.module == Some(*k)) {
                    p.estopped = latched;
                    if finite {
                        p.last_state = Some(at);
                    }
                }
            }
        }
    }

    /// A restarted process that reported its first heartbeat is ready; one that did not within
    /// `ready_timeout_s` is stopped (and counts as failed).
    fn check_ready(&mut self, i: usize) {
        let Some(since) = self.procs[i].starting else {
            return;
        };
        if self.procs[i].child.is_none() {
            return;
        }
        if let Some(hb) = self.heartbeat_of(i) {
            self.procs[i].starting = None;
            self.procs[i].last_heartbeat = Some(hb);
            let (name, pid, n) = (
                self.procs[i].spec.name.clone(),
                self.procs[i].pid,
                self.procs[i].restarts,
            );
            self.say(&format!(
                "  ready  {name:<12} pid {pid:<7} in {:>5} ms",
                since.elapsed().as_millis()
            ));
            self.say(&format!("  restarted {name} (restart {n})"));
            let mut ev = Event::new(
                EventKind::NodeRestarted,
                "launcher",
                &format!("{name} restarted ({n})"),
            );
            ev.value = i64::from(pid);
            let _ = self.events.publish(&ev);
        } else if since.elapsed().as_secs_f64() > self.cfg.ready_timeout_s {
            let why = format!(
                "no heartbeat within {:.1} s of its restart",
                self.cfg.ready_timeout_s
            );
            self.stop_failed(i, why);
        }
    }

    /// A running process whose heartbeats stopped: SIGTERM, then SIGKILL after the grace.
    fn check_hung(&mut self, i: usize) {
        if self.procs[i].child.is_none() {
            return;
        }
        if let Some((at, _)) = &self.procs[i].stopping {
            if at.elapsed().as_secs_f64() > self.cfg.stop_grace_s {
                let (name, pid) = (self.procs[i].spec.name.clone(), self.procs[i].pid);
                self.say(&format!(
                    "  kill   {name:<12} pid {pid:<7} still running {:.1} s after SIGTERM: SIGKILL",
                    self.cfg.stop_grace_s
                ));
                if let Some(c) = &self.procs[i].child {
                    process::signal(c, libc::SIGKILL);
                }
                // Once: the next pass reaps it.
                self.procs[i].stopping = self.procs[i]
                    .stopping
                    .take()
                    .map(|(_, why)| (Instant::now() + Duration::from_secs(3600), why));
            }
            return;
        }
        if self.procs[i].starting.is_some() {
            return;
        }
        let pid = self.procs[i].pid;
        let hb_timeout = self.procs[i]
            .spec
            .heartbeat_timeout_s
            .map_or(self.cfg.heartbeat_timeout_s, |t| {
                t.max(self.cfg.heartbeat_timeout_s)
            });
        let Some(l) = self.monitor.nodes().values().find(|l| l.last.pid == pid) else {
            return;
        };
        let silent = l.received_at.elapsed().as_secs_f64();
        let hung = silent > hb_timeout && l.last.state() != pbt_msgs::NodeRunState::Stopping;
        self.procs[i].last_heartbeat = Some(l.last);
        if hung {
            self.stop_failed(i, format!("no heartbeat for {silent:.2} s"));
        }
    }

    /// Asks process `i` to stop (SIGTERM) because it failed; its end then counts as a failure.
    fn stop_failed(&mut self, i: usize, why: String) {
        let (name, pid) = (self.procs[i].spec.name.clone(), self.procs[i].pid);
        self.say(&format!("  hung   {name:<12} pid {pid:<7} {why}: SIGTERM"));
        if let Some(c) = &self.procs[i].child {
            process::signal(c, libc::SIGTERM);
        }
        self.procs[i].stopping = Some((Instant::now(), why));
    }

    /// Reaps an ended process and schedules its restart by policy; gives up (ending the launch)
    /// after `max_restarts`, or when a process that must not be restarted failed.
    fn check_ended(&mut self, i: usize) -> Result<(), LaunchError> {
        let exited = match self.procs[i].child.as_mut() {
            Some(c) => c.try_wait().ok().flatten(),
            None => None,
        };
        let Some(status) = exited else {
            return Ok(());
        };
        let policy = self.cfg.restart.clone();
        let (name, pid) = (self.procs[i].spec.name.clone(), self.procs[i].pid);
        let mut how = process::describe(status);
        let mut failed = !status.success();
        if let Some((_, why)) = self.procs[i].stopping.take() {
            how = format!("{how} after it hung ({why})");
            failed = true;
        }
        if self.procs[i].starting.take().is_some() {
            how = format!("{how} during its restart");
            failed = true;
        }
        self.procs[i].child = None;
        self.procs[i].last_failure.clone_from(&how);
        self.procs[i].ended.clone_from(&how);
        let restart = match policy.policy {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => failed,
            RestartPolicy::Always => true,
        };
        let exhausted = self.procs[i].restarts >= policy.max_restarts;
        self.say(&format!(
            "  ended  {name:<12} pid {pid:<7} {how}{}",
            match (restart, exhausted) {
                (true, false) => "; restarting",
                (true, true) => "; no restarts left",
                _ => "",
            }
        ));
        let mut ev = Event::new(
            EventKind::Fault,
            "launcher",
            &format!("{name} ended: {how}"),
        );
        ev.value = i64::from(pid);
        let _ = self.events.publish(&ev);
        if restart && !exhausted {
            let wait = backoff(policy.backoff_ms, self.procs[i].restarts);
            self.procs[i].backoff_until = Some(Instant::now() + wait);
        } else if restart || failed {
            return Err(LaunchError::GaveUp {
                name,
                restarts: self.procs[i].restarts,
                last: how,
            });
        }
        Ok(())
    }

    /// Starts a process whose backoff is over; a failed spawn counts as a failed restart.
    fn check_restart_due(&mut self, i: usize) -> Result<(), LaunchError> {
        let Some(until) = self.procs[i].backoff_until else {
            return Ok(());
        };
        if Instant::now() < until {
            return Ok(());
        }
        self.procs[i].backoff_until = None;
        self.procs[i].restarts += 1;
        let n = self.procs[i].restarts;
        let p = &mut self.procs[i];
        rename_recording(&mut p.spec, n);
        p.spec.args.retain(|a| a != "--start-estopped");
        if p.estopped {
            p.spec.args.push("--start-estopped".into());
        }
        if let Some(k) = p.spec.args.iter().position(|a| a == "--resume-from") {
            p.spec.args.drain(k..(k + 2).min(p.spec.args.len()));
        }
        if let Some((phi, theta, bending)) = p.last_state {
            let mode = if bending { "B" } else { "P" };
            p.spec.args.push("--resume-from".into());
            p.spec.args.push(format!("{phi:.17},{theta:.17},{mode}"));
        }
        let estopped = p.estopped;
        match self.start_one(i) {
            Ok(()) => {
                self.procs[i].starting = Some(Instant::now());
                if estopped {
                    let name = self.procs[i].spec.name.clone();
                    self.say(&format!("  {name} restarts with its e-stop latched"));
                }
            }
            Err(e) => {
                let how = format!("restart failed: {}", pbt_ipc::error_chain(&e));
                let name = self.procs[i].spec.name.clone();
                self.say(&format!("  ended  {name:<12} {how}"));
                self.procs[i].last_failure.clone_from(&how);
                self.procs[i].ended.clone_from(&how);
                if self.procs[i].restarts >= self.cfg.restart.max_restarts {
                    return Err(LaunchError::GaveUp {
                        name,
                        restarts: n,
                        last: how,
                    });
                }
                let wait = backoff(self.cfg.restart.backoff_ms, n);
                self.procs[i].backoff_until = Some(Instant::now() + wait);
            }
        }
        Ok(())
    }

    /// Supervises until `done` returns true, `duration` passed or a signal arrived (SIGINT,
    /// SIGTERM, SIGHUP); `false` on a signal.
    pub fn run(
        &mut self,
        duration: Option<Duration>,
        mut done: impl FnMut(&mut Launch) -> bool,
    ) -> Result<bool, LaunchError> {
        let t0 = Instant::now();
        loop {
            self.supervise()?;
            if done(self) || duration.is_some_and(|d| t0.elapsed() >= d) {
                return Ok(true);
            }
            if !self.node.wait(self.pace) || HANGUP.load(Ordering::SeqCst) {
                self.say("pbt launch: signal received, shutting down");
                return Ok(false);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn backoff_doubles_and_saturates() {
        use std::time::Duration;
        assert_eq!(super::backoff(100, 0), Duration::from_millis(100));
        assert_eq!(super::backoff(100, 3), Duration::from_millis(800));
        assert_eq!(super::backoff(100, 40), Duration::from_millis(102_400));
        assert_eq!(super::backoff(u64::MAX, 5), Duration::from_millis(u64::MAX));
    }
}
