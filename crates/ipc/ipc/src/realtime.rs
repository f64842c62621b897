//! Real-time settings of a loop thread: `SCHED_FIFO`, timer slack, and what the heartbeat
//! reports about them.
//!
//! A process that wants its cycle loop under `SCHED_FIFO` calls [`try_fifo`] on the loop thread
//! before [`Node::run_cycle`](crate::Node::run_cycle) and carries on either way; the heartbeats
//! then say what is in force ([`pbt_msgs::Heartbeat::rt_policy`], `rt_priority`) and, when the
//! request was refused, why ([`pbt_msgs::Heartbeat::rt_refused`]), so the launcher can report
//! "SCHED_FIFO not granted to driver-1 (EPERM)".
//!
//! ```no_run
//! match pbt_ipc::realtime::try_fifo(50) {
//!     Ok(()) => println!("loop thread under SCHED_FIFO 50"),
//!     Err(e) => println!("SCHED_FIFO refused ({e}); running without"),
//! }
//! ```
#![allow(unsafe_code)]

use std::io;
use std::sync::atomic::{AtomicU32, Ordering};

use pbt_msgs::{Heartbeat, RtPolicy};

/// The last [`try_fifo`] of this process: requested priority (bits 0–7), errno (bits 8–30),
/// bit 31 set once a request was made.
static REQUEST: AtomicU32 = AtomicU32::new(0);
const MADE: u32 = 1 << 31;

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1–99; needs `CAP_SYS_NICE` or an
/// `RLIMIT_RTPRIO` of at least `priority`). The outcome is remembered for the heartbeats of this
/// process (the latest call wins); on refusal the thread keeps its policy.
///
/// A priority outside 1–99 is refused by the kernel with `EINVAL`, not clamped.
pub fn try_fifo(priority: i32) -> io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: plain call on the calling thread with a valid parameter block.
    let r = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    let requested = u32::try_from(priority.clamp(0, 255)).unwrap_or(255);
    let errno = u32::try_from(r).unwrap_or(0).min((MADE >> 8) - 1);
    REQUEST.store(MADE | requested | (errno << 8), Ordering::Relaxed);
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::from_raw_os_error(r))
    }
}

/// The last [`try_fifo`] of this process: `(requested priority, errno)`, errno 0 when granted;
/// `None` when none was made.
pub fn last_request() -> Option<(u8, u32)> {
    let v = REQUEST.load(Ordering::Relaxed);
    (v & MADE != 0).then_some(((v & 0xff) as u8, (v & !MADE) >> 8))
}

/// Scheduling policy and priority of the calling thread.
pub fn thread_policy() -> (RtPolicy, u8) {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain query of the calling thread into valid out-parameters.
    let r = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    if r != 0 {
        return (RtPolicy::Unknown, 0);
    }
    let policy = match policy {
        libc::SCHED_OTHER => RtPolicy::Other,
        libc::SCHED_FIFO => RtPolicy::Fifo,
        libc::SCHED_RR => RtPolicy::RoundRobin,
        _ => RtPolicy::Unknown,
    };
    (policy, u8::try_from(param.sched_priority).unwrap_or(0))
}

/// Writes the calling thread's scheduling and the last [`try_fifo`] into a heartbeat.
pub fn fill(hb: &mut Heartbeat) {
    let (policy, priority) = thread_policy();
    hb.rt_policy = policy as u8;
    hb.rt_priority = priority;
    let (requested, errno) = last_request().unwrap_or((0, 0));
    hb.rt_requested = requested;
    hb.rt_errno = errno;
}

/// Sets the calling thread's timer slack to 1 ns, the minimum (`prctl(PR_SET_TIMERSLACK, 1)`;
/// the default is 50 µs, by which the kernel may delay every timed wake-up). No privilege
/// needed.
pub fn set_min_timer_slack() -> io::Result<()> {
    // SAFETY: prctl with integer arguments only.
    let r = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// The calling thread's timer slack `[ns]` (`prctl(PR_GET_TIMERSLACK)`).
pub fn timer_slack_ns() -> io::Result<u64> {
    // SAFETY: prctl with integer arguments only.
    let r = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    u64::try_from(r).map_err(|_| io::Error::last_os_error())
}

/// The symbolic name of the errno values a scheduling request meets (`"EPERM"`, `"EINVAL"`,
/// `"ESRCH"`, `"ENOTSUP"`), else `"errno <n>"`.
pub fn errno_name(errno: u32) -> String {
    match i32::try_from(errno).unwrap_or(-1) {
        libc::EPERM => "EPERM".into(),
        libc::EINVAL => "EINVAL".into(),
        libc::ESRCH => "ESRCH".into(),
        libc::ENOTSUP => "ENOTSUP".into(),
        _ => format!("errno {errno}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_request_is_remembered_with_its_errno() {
        // Priority 100 is out of range for every caller, privileged or not.
        std::thread::spawn(|| {
            let e = try_fifo(100).unwrap_err();
            assert_eq!(e.raw_os_error(), Some(libc::EINVAL));
            assert_eq!(last_request(), Some((100, libc::EINVAL as u32)));
            assert_eq!(
                thread_policy(),
                (RtPolicy::Other, 0),
                "the policy is unchanged"
            );
            let mut hb = Heartbeat::default();
            fill(&mut hb);
            assert_eq!(hb.rt_refused(), Some(libc::EINVAL as u32));
            assert_eq!(errno_name(hb.rt_errno), "EINVAL");
        })
        .join()
        .unwrap();
    }

    #[test]
    fn timer_slack_goes_to_one_nanosecond() {
        std::thread::spawn(|| {
            set_min_timer_slack().unwrap();
            assert_eq!(timer_slack_ns().unwrap(), 1);
        })
        .join()
        .unwrap();
    }
}
