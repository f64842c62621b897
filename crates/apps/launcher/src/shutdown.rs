//! Step 3: stop everything in order and check what is left in shared memory.

use crate::process;
use crate::{namespace_files, ProcessSummary, Summary};
use std::time::{Duration, Instant};

/// How long the logger (and the IPC recorder) may take to finish its recording after SIGTERM
/// (8 modules with every topic in a debug build took the logger 14.7 s to write the backlog
/// and the footer).
pub const LOGGER_GRACE: Duration = Duration::from_secs(60);

impl crate::Launch {
    /// Stops everything in reverse start order (the logger, started first, ends last): SIGTERM,
    /// then SIGKILL after `grace` (the logger gets [`LOGGER_GRACE`] at least: it writes the
    /// recording's backlog and footer, and nothing waits on it for safety); checks that the
    /// namespace left nothing in shared memory.
    pub fn shutdown(mut self, grace: Duration) -> Summary {
        let order: Vec<usize> = (0..self.procs.len()).rev().collect();
        for i in order {
            let Some(mut child) = self.procs[i].child.take() else {
                continue;
            };
            process::signal(&child, libc::SIGTERM);
            let t0 = Instant::now();
            let program = &self.procs[i].spec.program;
            // Both recorders finish their files after SIGTERM (the IPC recorder, SIGKILLed
            // after the default 2 s on a loaded machine, left its file without a summary).
            let grace = if program.ends_with(crate::ProcessKind::Logger.program())
                || program.ends_with("pbt-recorder")
            {
                grace.max(LOGGER_GRACE)
            } else {
                grace
            };
            let status = loop {
                if let Ok(Some(s)) = child.try_wait() {
                    break Some(s);
                }
                if t0.elapsed() > grace {
                    process::signal(&child, libc::SIGKILL);
                    break child.wait().ok();
                }
                std::thread::sleep(Duration::from_millis(5));
            };
            let _ = self.monitor.poll();
            let pid = self.procs[i].pid;
            if let Some(l) = self.monitor.nodes().values().find(|l| l.last.pid == pid) {
                self.procs[i].last_heartbeat = Some(l.last);
            }
            let how = status.map_or("unknown".into(), process::describe);
            let name = self.procs[i].spec.name.clone();
            self.say(&format!(
                "  stopped {name:<11} {how} after {:.1} s",
                t0.elapsed().as_secs_f64()
            ));
            self.procs[i].ended = how;
        }
        let processes = self
            .procs
            .iter()
            .map(|p| ProcessSummary {
                name: p.spec.name.clone(),
                restarts: p.restarts,
                cycles: p.last_heartbeat.map_or(0, |h| h.cycles),
                missed_cycles: p.last_heartbeat.map_or(0, |h| h.missed_cycles),
                missed_late_wakeup: p.last_heartbeat.map_or(0, |h| h.missed_late_wakeup),
                missed_overrun: p.last_heartbeat.map_or(0, |h| h.missed_overrun),
                fresh_inputs: p.last_heartbeat.and_then(|h| h.fresh_input_ratio()),
                scheduling: p
                    .last_heartbeat
                    .map_or(String::new(), |h| match h.rt_policy() {
                        pbt_msgs::RtPolicy::Other => "other".to_string(),
                        other => format!("{} {}", other.name(), h.rt_priority),
                    }),
                rt_refused: p
                    .last_heartbeat
                    .and_then(|h| h.rt_refused())
                    .map(pbt_ipc::realtime::errno_name),
                ended: p.ended.clone(),
            })
            .collect();
        let ns = self.ns.clone();
        let elapsed = self.started.elapsed();
        drop(self.states);
        drop(self.events);
        drop(self.monitor);
        drop(self.node);
        let _ = pbt_ipc::cleanup_dead_nodes(&ns);
        Summary {
            elapsed,
            processes,
            leftover_files: namespace_files(&ns),
        }
    }
}
