//! SITL's threads one step below the bridge in the real-time class.
//!
//! In a real-time trial the rig gives the bridge `SCHED_FIFO` one step below its trial thread,
//! and a child inherits its parent's policy: SITL's threads would run at the bridge's own
//! priority. A `SCHED_FIFO` thread is not preempted by another of the same priority, so SITL's
//! free-running main loop then delays the bridge's answers on a shared core (measured: 55–67 %
//! of periods answered in 60 s trials). One step below, the bridge preempts SITL the moment a
//! frame or a motor packet is there, and SITL still preempts everything outside the real-time
//! class (94 % answered, round trip p50 578 µs, in the same conditions).

#![allow(unsafe_code)] // two libc calls, each on plain data

use std::fs;

/// If this process runs under `SCHED_FIFO` at priority `p > 1`: put every thread of `pid` at
/// `p − 1` (its main thread first, so threads it creates from now on inherit that) and say
/// what it did; otherwise leave `pid` alone. Returns the priority given.
pub fn below_self(pid: u32) -> Option<i32> {
    // SAFETY: sched_getscheduler reads the calling process's policy; no pointers.
    let policy = unsafe { libc::sched_getscheduler(0) };
    if policy != libc::SCHED_FIFO {
        return None;
    }
    let mut own = libc::sched_param { sched_priority: 0 };
    // SAFETY: `own` is a valid sched_param the call writes into.
    if unsafe { libc::sched_getparam(0, &mut own) } != 0 || own.sched_priority <= 1 {
        return None;
    }
    let prio = own.sched_priority - 1;
    let set = |tid: i32| {
        let param = libc::sched_param {
            sched_priority: prio,
        };
        // SAFETY: `param` is plain data the call only reads; `tid` is a thread of our child.
        unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) == 0 }
    };
    let Ok(main) = i32::try_from(pid) else {
        return None;
    };
    if !set(main) {
        eprintln!(
            "betaflight: SITL runs under the normal scheduler: SCHED_FIFO {prio} refused ({})",
            std::io::Error::last_os_error()
        );
        return None;
    }
    if let Ok(tasks) = fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.flatten() {
            if let Some(tid) = t.file_name().to_str().and_then(|s| s.parse().ok()) {
                set(tid);
            }
        }
    }
    Some(prio)
}
