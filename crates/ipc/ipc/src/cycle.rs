//! The fixed-rate cycle loop with deadline accounting, and heartbeats.

use std::time::{Duration, Instant};

use pbt_msgs::{jitter_bucket, monotonic_ns, FixedStr, Heartbeat, NodeRunState, JITTER_BUCKETS};

use crate::error::{OpenError, RunError, SendError};
use crate::node::Node;
use crate::pubsub::Publisher;

/// Deadline accounting of a cycle loop; what a [`Heartbeat`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleStats {
    /// Configured period `[ns]` (0 for event-driven nodes).
    pub period_ns: u64,
    /// Cycles run.
    pub cycles: u64,
    /// Cycle slots skipped because a cycle ran past the next start; the sum of
    /// [`CycleStats::missed_late_wakeup`] and [`CycleStats::missed_overrun`].
    pub missed_cycles: u64,
    /// Missed slots that had already begun when the loop thread woke up, although the previous
    /// cycle's work had ended in time: the thread was not running when its timer expired
    /// (preemption, a stopped process, timer slack).
    pub missed_late_wakeup: u64,
    /// Missed slots that began while a cycle's work was running: the work ran past them (the
    /// work alone took longer than the period, or a late start plus the work did).
    pub missed_overrun: u64,
    /// Cycles whose work took longer than the period.
    pub overruns: u64,
    /// Sum of start lateness `[ns]`.
    pub jitter_sum_ns: u64,
    /// Largest start lateness `[ns]`.
    pub jitter_max_ns: u64,
    /// Sum of work time `[ns]`.
    pub exec_sum_ns: u64,
    /// Longest work time `[ns]`.
    pub exec_max_ns: u64,
    /// Start of the first cycle, monotonic `[ns]`.
    pub first_start_ns: u64,
    /// Start of the last cycle, monotonic `[ns]`.
    pub last_start_ns: u64,
    /// Start lateness histogram, edges in `pbt_msgs::JITTER_BUCKET_EDGES_NS`.
    pub jitter_hist: [u64; JITTER_BUCKETS],
}

impl CycleStats {
    /// Empty statistics for a loop of `period`.
    pub fn new(period: Duration) -> Self {
        Self {
            period_ns: duration_ns(period),
            cycles: 0,
            missed_cycles: 0,
            missed_late_wakeup: 0,
            missed_overrun: 0,
            overruns: 0,
            jitter_sum_ns: 0,
            jitter_max_ns: 0,
            exec_sum_ns: 0,
            exec_max_ns: 0,
            first_start_ns: 0,
            last_start_ns: 0,
            jitter_hist: [0; JITTER_BUCKETS],
        }
    }

    /// Records one cycle that started `lateness_ns` after its slot at `start_ns` (monotonic) and
    /// worked for `exec_ns`.
    pub fn record(&mut self, start_ns: u64, lateness_ns: u64, exec_ns: u64) {
        if self.cycles == 0 {
            self.first_start_ns = start_ns;
        }
        self.cycles += 1;
        self.last_start_ns = start_ns;
        self.jitter_sum_ns += lateness_ns;
        self.jitter_max_ns = self.jitter_max_ns.max(lateness_ns);
        self.jitter_hist[jitter_bucket(lateness_ns)] += 1;
        self.exec_sum_ns += exec_ns;
        self.exec_max_ns = self.exec_max_ns.max(exec_ns);
        if self.period_ns > 0 && exec_ns > self.period_ns {
            self.overruns += 1;
        }
    }

    /// Records slots skipped after a cycle, by cause (see [`CycleStats::missed_late_wakeup`]
    /// and [`CycleStats::missed_overrun`]).
    pub fn record_missed(&mut self, late_wakeup: u64, overrun: u64) {
        self.missed_late_wakeup += late_wakeup;
        self.missed_overrun += overrun;
        self.missed_cycles += late_wakeup + overrun;
    }

    /// Mean start lateness `[ns]`.
    pub fn jitter_mean_ns(&self) -> u64 {
        self.jitter_sum_ns.checked_div(self.cycles).unwrap_or(0)
    }

    /// Mean work time `[ns]`.
    pub fn exec_mean_ns(&self) -> u64 {
        self.exec_sum_ns.checked_div(self.cycles).unwrap_or(0)
    }

    /// Mean measured period between cycle starts `[ns]`.
    pub fn measured_period_ns(&self) -> u64 {
        (self.last_start_ns - self.first_start_ns)
            .checked_div(self.cycles.saturating_sub(1))
            .unwrap_or(0)
    }

    /// Writes the statistics into a heartbeat.
    pub fn fill(&self, hb: &mut Heartbeat) {
        hb.period_ns = self.period_ns;
        hb.measured_period_ns = self.measured_period_ns();
        hb.cycles = self.cycles;
        hb.missed_cycles = self.missed_cycles;
        hb.missed_late_wakeup = self.missed_late_wakeup;
        hb.missed_overrun = self.missed_overrun;
        hb.overruns = self.overruns;
        hb.jitter_max_ns = self.jitter_max_ns;
        hb.jitter_mean_ns = self.jitter_mean_ns();
        hb.exec_max_ns = self.exec_max_ns;
        hb.exec_mean_ns = self.exec_mean_ns();
        hb.jitter_hist = self.jitter_hist;
    }
}

fn duration_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// The first time at or after `now_ns` that is a whole number of periods plus `phase_ns`.
fn aligned_start_ns(now_ns: u64, period_ns: u64, phase_ns: u64) -> u64 {
    let phase_ns = phase_ns % period_ns;
    let k = now_ns.saturating_sub(phase_ns).div_ceil(period_ns);
    k.saturating_mul(period_ns) + phase_ns
}

/// What follows cycle `index` of a loop of `period_ns` whose thread woke up at `woke_ns` and
/// whose work ended at `end_ns` (both since the start of slot 0): the next slot (strictly after
/// `end_ns`, no catch-up bursts) and the skipped slots in between, split into those that had
/// begun by the wake-up and those that began during the work.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct NextSlot {
    index: u64,
    late_wakeup: u64,
    overrun: u64,
}

impl NextSlot {
    fn after(index: u64, woke_ns: u64, end_ns: u64, period_ns: u64) -> Self {
        let next = (index + 1).max(end_ns / period_ns + 1);
        let missed = next - index - 1;
        // Slot j begins at j·period: index+1 ..= woke/period had begun when the thread woke.
        let late_wakeup = (woke_ns / period_ns).saturating_sub(index).min(missed);
        NextSlot {
            index: next,
            late_wakeup,
            overrun: missed - late_wakeup,
        }
    }
}

/// Publishes a node's [`Heartbeat`] on the arm's heartbeat topic. The cycle loop does it for
/// you; event-driven nodes call [`HeartbeatSender::send`] themselves.
#[derive(Debug)]
pub struct HeartbeatSender {
    publisher: Publisher<Heartbeat>,
    name: FixedStr<48>,
    pid: u32,
    started: Instant,
    inputs: std::sync::Arc<crate::node::InputCounter>,
}

impl HeartbeatSender {
    /// Sends one heartbeat with `state` and `stats`.
    ///
    /// The real-time fields are those of the calling thread and of the process's last
    /// [`try_fifo`](crate::realtime::try_fifo) (see [`crate::realtime::fill`]).
    pub fn send(&mut self, state: NodeRunState, stats: &CycleStats) -> Result<(), SendError> {
        let (name, pid, uptime) = (self.name, self.pid, duration_ns(self.started.elapsed()));
        let [fresh, older, missing] = self.inputs.get();
        self.publisher.publish_with(|hb| {
            stats.fill(hb);
            crate::realtime::fill(hb);
            hb.inputs_fresh = fresh;
            hb.inputs_older = older;
            hb.inputs_missing = missing;
            hb.node_name = name;
            hb.pid = pid;
            hb.state = state as u8;
            hb.uptime_ns = uptime;
        })?;
        Ok(())
    }
}

/// What a cycle function wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Run the next cycle.
    Continue,
    /// Leave the loop in order.
    Stop,
}

/// Why a cycle loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// SIGINT or SIGTERM (or [`Node::request_shutdown`]).
    Signal,
    /// The cycle function returned [`Flow::Stop`].
    Requested,
    /// [`CycleOptions::max_cycles`] were run.
    MaxCycles,
}

/// How a cycle loop ended, with its statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleSummary {
    /// Why it ended.
    pub reason: StopReason,
    /// Deadline accounting over the whole run.
    pub stats: CycleStats,
}

/// How [`Node::run_cycle`] sleeps until the next slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SleepMode {
    /// To the slot's absolute time: [`Node::sleep_until_ns`]
    /// (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`), which resumes after a signal other
    /// than SIGINT/SIGTERM.
    #[default]
    Absolute,
    /// The remainder to the slot, through [`Node::wait`] (iceoryx2's `Node::wait`): the loop as
    /// it was before [`SleepMode::Absolute`], kept to compare the two in benchmarks. A signal
    /// other than SIGINT/SIGTERM (SIGCONT after a stop, SIGUSR1, …) cuts that sleep short: the
    /// cycle starts early.
    Relative,
}

/// Settings of [`Node::run_cycle`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleOptions {
    /// Cycle period.
    pub period: Duration,
    /// Heartbeat interval. By default, this is 100 ms.
    pub heartbeat_every: Duration,
    /// Stop after this many cycles. By default, this is `None` (run until told).
    pub max_cycles: Option<u64>,
    /// How to sleep until a slot. By default, this is [`SleepMode::Absolute`].
    pub sleep: SleepMode,
    /// Set the loop thread's timer slack to the minimum (1 ns) when the loop starts
    /// ([`crate::realtime::set_min_timer_slack`]); the kernel's default of 50 µs delays every
    /// wake-up by up to that much. The setting stays with the thread after the loop. By default,
    /// this is `true`.
    pub min_timer_slack: bool,
    /// Put every slot at a whole number of periods plus this phase on `CLOCK_MONOTONIC`, so
    /// loops of one period in different processes keep a fixed phase to each other: an arm's
    /// drivers at phase 0 tick together, like the devices of one bus (the nodes fed by their
    /// states then wake once for all modules), and the simulated world half a period after
    /// them. By default, this is `None` (slot 0 is when the loop starts).
    pub phase: Option<Duration>,
}

impl CycleOptions {
    /// A loop of `period` with the defaults.
    pub fn new(period: Duration) -> Self {
        Self {
            period,
            heartbeat_every: Duration::from_millis(100),
            max_cycles: None,
            sleep: SleepMode::Absolute,
            min_timer_slack: true,
            phase: None,
        }
    }
}

/// What the cycle function sees of the current cycle.
#[derive(Debug)]
pub struct Cycle<'n> {
    /// The node.
    pub node: &'n Node,
    /// Cycle index, 0-based; jumps past missed slots.
    pub index: u64,
    /// Monotonic time the cycle was scheduled for `[ns]`.
    pub scheduled_ns: u64,
    /// How late the cycle started `[ns]`.
    pub lateness_ns: u64,
    /// Statistics so far (this cycle not included).
    pub stats: &'n CycleStats,
}

impl Node {
    /// A heartbeat publisher for this node.
    pub fn heartbeat_sender(&self) -> Result<HeartbeatSender, OpenError> {
        Ok(HeartbeatSender {
            publisher: self.publisher(&self.ns.heartbeat())?,
            name: FixedStr::new(&self.name),
            pid: std::process::id(),
            started: self.started,
            inputs: self.inputs.clone(),
        })
    }

    /// Runs `f` every `opts.period` on an absolute schedule until it returns [`Flow::Stop`], a
    /// signal arrives or `opts.max_cycles` ran; publishes heartbeats with the deadline
    /// statistics (the last one in state `Stopping`).
    ///
    /// A cycle that runs past the next slot counts as an overrun; the slots it ran over are
    /// missed cycles, and the loop resumes at the next future slot (no catch-up bursts). Missed
    /// slots are counted by cause: those that had begun before the thread woke up
    /// ([`CycleStats::missed_late_wakeup`]) and those that began during the work
    /// ([`CycleStats::missed_overrun`]).
    ///
    /// The loop sleeps to each slot's absolute `CLOCK_MONOTONIC` time (see [`SleepMode`]) with
    /// the thread's timer slack at 1 ns (see [`CycleOptions::min_timer_slack`]); slot k is due
    /// at the first slot's time + k · period, so lateness never accumulates.
    pub fn run_cycle<F, E>(&self, opts: &CycleOptions, mut f: F) -> Result<CycleSummary, RunError>
    where
        F: FnMut(&mut Cycle<'_>) -> Result<Flow, E>,
        E: Into<Box<dyn std::error::Error + Send + Sync>>,
    {
        let period = opts.period.max(Duration::from_nanos(1));
        let period_ns = duration_ns(period);
        if opts.min_timer_slack {
            // Cannot fail on Linux (any value is valid); a refusal only keeps the default slack.
            let _ = crate::realtime::set_min_timer_slack();
        }
        let mut hb = self.heartbeat_sender()?;
        let mut stats = CycleStats::new(period);
        hb.send(NodeRunState::Starting, &stats)?;
        if let Some(stage) = self.lockstep() {
            return self.run_turns(opts, stage, hb, stats, f);
        }
        let heartbeat_every_ns = duration_ns(opts.heartbeat_every);
        let t0_ns = match opts.phase {
            Some(phase) => aligned_start_ns(monotonic_ns(), period_ns, duration_ns(phase)),
            None => monotonic_ns(),
        };
        let mut next_hb_ns = t0_ns;
        let mut missed_since_hb = 0u64;
        let mut index = 0u64;
        let reason = loop {
            if opts.max_cycles.is_some_and(|m| stats.cycles >= m) {
                break StopReason::MaxCycles;
            }
            let slot_ns = t0_ns.saturating_add(period_ns.saturating_mul(index));
            let awake = match opts.sleep {
                SleepMode::Absolute => self.sleep_until_ns(slot_ns),
                SleepMode::Relative => {
                    self.wait(Duration::from_nanos(slot_ns.saturating_sub(monotonic_ns())))
                }
            };
            if !awake {
                break StopReason::Signal;
            }
            let start_ns = monotonic_ns();
            let lateness_ns = start_ns.saturating_sub(slot_ns);
            let mut cycle = Cycle {
                node: self,
                index,
                scheduled_ns: slot_ns,
                lateness_ns,
                stats: &stats,
            };
            let flow = f(&mut cycle).map_err(|e| RunError::Cycle {
                node: self.name.clone(),
                cycle: index,
                source: e.into(),
            })?;
            let end_ns = monotonic_ns().max(start_ns);
            stats.record(start_ns, lateness_ns, end_ns - start_ns);
            // Next slot strictly in the future; the ones jumped over are missed.
            let next = NextSlot::after(
                index,
                start_ns.saturating_sub(t0_ns),
                end_ns.saturating_sub(t0_ns),
                period_ns,
            );
            stats.record_missed(next.late_wakeup, next.overrun);
            missed_since_hb += next.late_wakeup + next.overrun;
            index = next.index;
            if end_ns >= next_hb_ns {
                let state = if missed_since_hb > 0 {
                    NodeRunState::Degraded
                } else {
                    NodeRunState::Running
                };
                hb.send(state, &stats)?;
                missed_since_hb = 0;
                next_hb_ns = end_ns.saturating_add(heartbeat_every_ns);
            }
            if flow == Flow::Stop {
                break StopReason::Requested;
            }
        };
        hb.send(NodeRunState::Stopping, &stats)?;
        Ok(CycleSummary { reason, stats })
    }
}

impl Node {
    /// [`Node::run_cycle`] in a lockstep run: one cycle per turn of `stage`, indexed by the
    /// tick, scheduled at the tick's simulated time (never late: the world waits).
    fn run_turns<F, E>(
        &self,
        opts: &CycleOptions,
        stage: u8,
        mut hb: HeartbeatSender,
        mut stats: CycleStats,
        mut f: F,
    ) -> Result<CycleSummary, RunError>
    where
        F: FnMut(&mut Cycle<'_>) -> Result<Flow, E>,
        E: Into<Box<dyn std::error::Error + Send + Sync>>,
    {
        let lockstep = |e: crate::lockstep::LockstepError| RunError::Cycle {
            node: self.name.clone(),
            cycle: 0,
            source: Box::new(e),
        };
        let mut turns = crate::lockstep::Participant::join(self, stage).map_err(lockstep)?;
        let mut next_hb = Instant::now() + opts.heartbeat_every;
        let reason = loop {
            if opts.max_cycles.is_some_and(|m| stats.cycles >= m) {
                break StopReason::MaxCycles;
            }
            let turn = match turns
                .wait_turn(self, opts.heartbeat_every)
                .map_err(lockstep)?
            {
                crate::lockstep::Wait::Turn(t) => t,
                crate::lockstep::Wait::Timeout => {
                    hb.send(NodeRunState::Running, &stats)?;
                    next_hb = Instant::now() + opts.heartbeat_every;
                    continue;
                }
                crate::lockstep::Wait::Shutdown => break StopReason::Signal,
            };
            let started = Instant::now();
            let mut cycle = Cycle {
                node: self,
                index: turn.tick,
                scheduled_ns: turn.sim_time_ns,
                lateness_ns: 0,
                stats: &stats,
            };
            let flow = f(&mut cycle).map_err(|e| RunError::Cycle {
                node: self.name.clone(),
                cycle: turn.tick,
                source: e.into(),
            })?;
            stats.record(turn.sim_time_ns, 0, duration_ns(started.elapsed()));
            turns.done(turn.tick).map_err(lockstep)?;
            if Instant::now() >= next_hb {
                hb.send(NodeRunState::Running, &stats)?;
                next_hb = Instant::now() + opts.heartbeat_every;
            }
            if flow == Flow::Stop {
                break StopReason::Requested;
            }
        };
        drop(turns);
        hb.send(NodeRunState::Stopping, &stats)?;
        Ok(CycleSummary { reason, stats })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_accumulate() {
        let mut s = CycleStats::new(Duration::from_millis(1));
        s.record(1_000_000, 500, 100_000);
        s.record(2_000_000, 3_000, 2_000_000);
        assert_eq!(s.cycles, 2);
        assert_eq!(s.overruns, 1);
        assert_eq!(s.jitter_max_ns, 3_000);
        assert_eq!(s.jitter_mean_ns(), 1_750);
        assert_eq!(s.measured_period_ns(), 1_000_000);
        assert_eq!(s.jitter_hist[0] + s.jitter_hist[2], 2);
        s.record_missed(2, 3);
        let mut hb = Heartbeat::default();
        s.fill(&mut hb);
        assert_eq!(hb.overruns, 1);
        assert_eq!(hb.exec_max_ns, 2_000_000);
        assert_eq!(
            (hb.missed_cycles, hb.missed_late_wakeup, hb.missed_overrun),
            (5, 2, 3)
        );
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn aligned_loops_started_apart_share_their_slots() {
        // Two loops started 0.37 ms apart tick on the same grid; a start on the grid keeps it.
        let a = aligned_start_ns(5 * MS + 120_000, MS, 0);
        let b = aligned_start_ns(5 * MS + 490_000, MS, 0);
        assert_eq!((a, b), (6 * MS, 6 * MS));
        assert_eq!(aligned_start_ns(7 * MS, MS, 0), 7 * MS);
        assert_eq!(aligned_start_ns(7 * MS + 1, MS, 0), 8 * MS);
        // Half a period after the grid: before and after the half, and a phase past a period.
        assert_eq!(aligned_start_ns(7 * MS + 100, MS, MS / 2), 7 * MS + MS / 2);
        assert_eq!(
            aligned_start_ns(7 * MS + 600_000, MS, MS / 2),
            8 * MS + MS / 2
        );
        assert_eq!(
            aligned_start_ns(7 * MS + 100, MS, 3 * MS / 2),
            7 * MS + MS / 2
        );
        assert_eq!(aligned_start_ns(100, MS, MS / 2), MS / 2);
    }

    #[test]
    fn a_cycle_in_time_misses_nothing() {
        // Woke 30 µs late, worked 200 µs: the next slot is the following one.
        let n = NextSlot::after(4, 4 * MS + 30_000, 4 * MS + 230_000, MS);
        assert_eq!(
            n,
            NextSlot {
                index: 5,
                late_wakeup: 0,
                overrun: 0
            }
        );
    }

    #[test]
    fn slots_begun_before_the_wake_up_are_late_wake_ups() {
        // Slot 4 due at 4 ms, the thread woke at 7.2 ms (slots 5, 6, 7 had begun), worked
        // 0.1 ms: run as slot 4, next is 8, three missed by the wake-up.
        let n = NextSlot::after(4, 7 * MS + 200_000, 7 * MS + 300_000, MS);
        assert_eq!(
            n,
            NextSlot {
                index: 8,
                late_wakeup: 3,
                overrun: 0
            }
        );
    }

    #[test]
    fn slots_begun_during_the_work_are_overruns() {
        // Woke on time at 4 ms, worked 2.5 ms: slots 5 and 6 began during the work.
        let n = NextSlot::after(4, 4 * MS + 1_000, 6 * MS + 501_000, MS);
        assert_eq!(
            n,
            NextSlot {
                index: 7,
                late_wakeup: 0,
                overrun: 2
            }
        );
        // Woke 0.9 ms late (slot 5 not begun yet), worked 0.2 ms past slot 5: overrun, since
        // the slot began while the work ran.
        let n = NextSlot::after(4, 4 * MS + 900_000, 5 * MS + 100_000, MS);
        assert_eq!((n.index, n.late_wakeup, n.overrun), (6, 0, 1));
    }

    #[test]
    fn a_late_wake_up_followed_by_an_overrun_counts_both() {
        // Woke at 6.5 ms for slot 4 (5, 6 had begun), worked until 9.2 ms (7, 8, 9 began).
        let n = NextSlot::after(4, 6 * MS + 500_000, 9 * MS + 200_000, MS);
        assert_eq!(
            n,
            NextSlot {
                index: 10,
                late_wakeup: 2,
                overrun: 3
            }
        );
        // A wake-up exactly at the next slot's start: that slot had begun.
        let n = NextSlot::after(0, MS, MS + 10, MS);
        assert_eq!((n.index, n.late_wakeup, n.overrun), (2, 1, 0));
    }
}
