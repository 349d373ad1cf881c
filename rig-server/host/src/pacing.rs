//! Real-time scheduling: SCHED_FIFO for a real-time trial's thread, nice values for background
//! work, and the flag that says a real-time trial is flying. Deadlines themselves are
//! [`rig_core::clock`]'s.

use std::sync::atomic::{AtomicUsize, Ordering};

/// Real-time trials flying in this process now (guards alive).
static REALTIME_FLYING: AtomicUsize = AtomicUsize::new(0);

/// Whether a real-time trial is flying in this process: background work (the server's archive
/// reader) then steps out of its way.
pub fn realtime_flying() -> bool {
    REALTIME_FLYING.load(Ordering::SeqCst) > 0
}

/// Set the calling thread's nice value (a process's only thread: the process's). Raising it
/// needs no privilege; a refusal leaves it as it was.
pub fn set_nice(nice: i32) {
    // SAFETY: setpriority only changes the calling thread's nice value.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, 0, nice);
    }
}

/// SCHED_FIFO on the calling thread while it lives, the normal scheduler again after: for the
/// server's worker thread, which flies real-time trials among lockstep ones.
pub struct RealtimeGuard {
    /// What happened, for the log.
    pub note: String,
    raised: bool,
}

/// Raise the calling thread to SCHED_FIFO until the guard drops; [`realtime_flying`] says so
/// meanwhile (whether or not the raise was allowed).
pub fn realtime_while() -> RealtimeGuard {
    REALTIME_FLYING.fetch_add(1, Ordering::SeqCst);
    let priority = raise_to_realtime();
    RealtimeGuard {
        note: priority.to_string(),
        raised: priority.is_ok(),
    }
}

/// What asking for SCHED_FIFO came to.
#[derive(Debug)]
pub struct Realtime(Result<(), std::io::Error>);

impl Realtime {
    /// The thread runs under SCHED_FIFO.
    pub fn is_ok(&self) -> bool {
        self.0.is_ok()
    }
}

/// A sentence for the log: a rig that silently runs without real-time priority misleads its user.
impl std::fmt::Display for Realtime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.0 {
            Ok(()) => write!(f, "real-time thread runs under SCHED_FIFO priority 50"),
            Err(e) => write!(
                f,
                "SCHED_FIFO refused ({e}); running under the normal scheduler — expect more \
                 lateness (grant CAP_SYS_NICE or an rtprio limit to fix)"
            ),
        }
    }
}

impl Drop for RealtimeGuard {
    fn drop(&mut self) {
        REALTIME_FLYING.fetch_sub(1, Ordering::SeqCst);
        if self.raised {
            // SAFETY: sched_param is plain data; sched_setscheduler only reads it.
            unsafe {
                let param = libc::sched_param { sched_priority: 0 };
                libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
            }
        }
    }
}

/// Ask for SCHED_FIFO on the calling thread; what came of it says so in the log
/// (`Display`).
pub fn raise_to_realtime() -> Realtime {
    // SAFETY: sched_param is plain data; sched_setscheduler only reads it.
    let rc = unsafe {
        let param = libc::sched_param { sched_priority: 50 };
        libc::sched_setscheduler(0, libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK, &param)
    };
    Realtime(if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    })
}
