//! A record of SIGINT/SIGTERM that no later signal can overwrite, chained in front of iceoryx2's
//! handler.
//!
//! iceoryx2's handler keeps only the last signal it caught. A SIGTERM sent to a stopped process
//! (SIGSTOP, Ctrl-Z, a debugger) is delivered together with the SIGCONT that resumes it, SIGTERM
//! first, so iceoryx2 then holds SIGCONT and the termination request is lost: the process runs on
//! until SIGKILL. This latch, set by our handler before it calls iceoryx2's, keeps the request.
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Once;

const SIGNALS: [libc::c_int; 2] = [libc::SIGINT, libc::SIGTERM];

static REQUESTED: AtomicBool = AtomicBool::new(false);
// The handlers installed before ours (iceoryx2's `capture_signal`), per entry of SIGNALS, and
// whether each takes siginfo.
static PREVIOUS: [AtomicUsize; 2] = [AtomicUsize::new(0), AtomicUsize::new(0)];
static PREVIOUS_SIGINFO: [AtomicBool; 2] = [AtomicBool::new(false), AtomicBool::new(false)];
static INSTALL: Once = Once::new();

/// Installs the latch for SIGINT and SIGTERM, once per process, in front of the handlers already
/// installed (call it after iceoryx2 installed its own).
pub(crate) fn install() {
    INSTALL.call_once(|| {
        for (i, sig) in SIGNALS.into_iter().enumerate() {
            // SAFETY: plain sigaction calls with valid, zero-initialised structs; the handler
            // only touches atomics and calls the previous handler, both async-signal-safe.
            unsafe {
                let mut old: libc::sigaction = std::mem::zeroed();
                if libc::sigaction(sig, std::ptr::null(), &mut old) != 0 {
                    continue;
                }
                PREVIOUS[i].store(old.sa_sigaction, Ordering::SeqCst);
                PREVIOUS_SIGINFO[i].store(old.sa_flags & libc::SA_SIGINFO != 0, Ordering::SeqCst);
                let mut new: libc::sigaction = std::mem::zeroed();
                new.sa_sigaction = on_signal as *const () as libc::sighandler_t;
                // No SA_RESTART, as iceoryx2: a sleep is cut short by the signal.
                new.sa_flags = libc::SA_SIGINFO;
                libc::sigemptyset(&mut new.sa_mask);
                libc::sigaction(sig, &new, std::ptr::null_mut());
            }
        }
    });
}

/// Whether SIGINT or SIGTERM arrived since [`install`] (never reset: a process asked to end
/// stays asked).
pub(crate) fn termination_requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

extern "C" fn on_signal(sig: libc::c_int, info: *mut libc::siginfo_t, ctx: *mut libc::c_void) {
    REQUESTED.store(true, Ordering::SeqCst);
    let i = usize::from(sig == libc::SIGTERM);
    let previous = PREVIOUS[i].load(Ordering::SeqCst);
    if previous == libc::SIG_DFL || previous == libc::SIG_IGN {
        return;
    }
    // SAFETY: `previous` is the handler sigaction reported for this signal, of the kind its
    // SA_SIGINFO flag says.
    unsafe {
        if PREVIOUS_SIGINFO[i].load(Ordering::SeqCst) {
            let f: extern "C" fn(libc::c_int, *mut libc::siginfo_t, *mut libc::c_void) =
                std::mem::transmute(previous);
            f(sig, info, ctx);
        } else {
            let f: extern "C" fn(libc::c_int) = std::mem::transmute(previous);
            f(sig);
        }
    }
}
