//! The one clock every stamp of the arm is read from.

use std::sync::atomic::{AtomicU64, Ordering};

/// The lockstep time of this process `[ns]`; 0: none, the clock is `CLOCK_MONOTONIC`.
static LOCKSTEP_NS: AtomicU64 = AtomicU64::new(0);

/// The arm's clock now `[ns]`: `CLOCK_MONOTONIC` ([`wall_monotonic_ns`]), system-wide, so stamps
/// compare across processes (and with Python's `time.monotonic_ns()`); in a lockstep run, the
/// simulated time of the current turn ([`set_lockstep_ns`]), so that every stamp, age and
/// timeout of the run is the same however fast the machine ran it.
pub fn monotonic_ns() -> u64 {
    match LOCKSTEP_NS.load(Ordering::Relaxed) {
        0 => wall_monotonic_ns(),
        t => t,
    }
}

/// Makes [`monotonic_ns`] read `ns` (a lockstep turn's simulated time, > 0) in this process;
/// 0 gives it back to `CLOCK_MONOTONIC`.
pub fn set_lockstep_ns(ns: u64) {
    LOCKSTEP_NS.store(ns, Ordering::Relaxed);
}

/// `CLOCK_MONOTONIC` now `[ns]`, whatever the run: what sleeps and wall-time budgets use.
/// Returns 0 in the impossible case that the clock is unavailable.
#[allow(unsafe_code)]
pub fn wall_monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec for clock_gettime to write into.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if r != 0 {
        return 0;
    }
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    // One test: the lockstep time is process-wide, and tests run on parallel threads.
    #[test]
    fn it_never_goes_back_counts_sleep_and_reads_lockstep_time_until_cleared() {
        let a = super::monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = super::monotonic_ns();
        assert!(b >= a + 2_000_000, "{a} {b}");
        super::set_lockstep_ns(5_000_000);
        assert_eq!(super::monotonic_ns(), 5_000_000);
        assert!(super::wall_monotonic_ns() >= b);
        super::set_lockstep_ns(0);
        let (c, d) = (super::wall_monotonic_ns(), super::monotonic_ns());
        assert!(d >= c && c >= b, "{b} {c} {d}");
    }
}
