//! Host tuning for a trial: CPUs kept out of deep idle while it flies, and optionally the whole
//! lockstep trial on one CPU.
//!
//! **Idle polling** (`poll_idle`, on by default for lockstep trials with a board outside this
//! process; in real time it is opt-in, as it raised missed replies there). On a VM a
//! halted vCPU takes tens of µs to wake, and every round trip through a pty or QEMU's emulated
//! USART wakes one or more. Holding `/dev/cpu_dma_latency` at 0 (the kernel's PM QoS interface,
//! as `cyclictest` does) keeps every CPU's idle loop polling instead of halting while the file is
//! open; the kernel drops the request when the descriptor closes, even if the rig is killed.
//! Measured on the 2-core CI VM: a bare pty round trip 25–30 → ~13 µs, lockstep over a pty
//! ~23× → ~63× real time, the STM32 image under QEMU 0.65× → 1.1×. The price is idle CPUs that
//! spin (host power) for the trial's length. Root only; without it the trial runs and says so.
//!
//! **One CPU** (`pin_cpu`): the trial thread, the board process it spawns, and the kernel's
//! unbound work queue — which is where a pty's bytes cross from one end to the other.
//!
//! Over a pty each direction of a round trip is handed to a kernel worker (the tty flip buffer),
//! and on a VM every hand-off to another CPU is an inter-processor interrupt that costs tens of
//! µs. Measured on the 2-core CI VM (`trial_speed` bench, lockstep over a pty): unpinned ~23×
//! real time at 1 kHz; rig and board pinned to one CPU but the worker free ~12×; all three on
//! one CPU 66–114×. Moving the unbound work queue is a system-wide setting
//! (`/sys/devices/virtual/workqueue/cpumask`, root only), so it is opt-in (`pin_cpu`), said in
//! the log and the archive, and restored when the last pinned trial ends. A rig killed mid-trial
//! leaves it set; the value to restore is in the log line.

use std::fs::File;
use std::io::Write;
use std::sync::Mutex;

use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
use nix::unistd::Pid;

/// The kernel's PM QoS request for CPU wake-up latency, µs.
const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// Every CPU's idle loop held at polling while this lives (the kernel drops the request when the
/// descriptor closes).
pub struct IdlePoll {
    _file: File,
}

/// Ask the kernel for a CPU wake-up latency of 0 µs: idle CPUs poll instead of halting.
pub fn hold_idle_poll() -> Result<IdlePoll, String> {
    let mut file = File::options()
        .write(true)
        .open(CPU_DMA_LATENCY)
        .map_err(|e| format!("{CPU_DMA_LATENCY}: {e} (needs root)"))?;
    file.write_all(&0i32.to_ne_bytes())
        .map_err(|e| format!("writing {CPU_DMA_LATENCY}: {e}"))?;
    Ok(IdlePoll { _file: file })
}

/// What a trial holds of the host while it flies, and what that came to.
pub struct HostTuning {
    _idle: Option<IdlePoll>,
    _pin: Option<CpuPin>,
    /// One line per measure taken or refused, for the log and the archive.
    pub notes: Vec<String>,
}

/// Take what `spec` asks for (idle polling, a CPU pin) on the calling thread. Never fails: a
/// measure the process may not take is a note, and the trial runs without it.
pub fn tune(spec: &crate::config::TrialSpec) -> HostTuning {
    let mut notes = Vec::new();
    let idle = if spec.poll_idle {
        match hold_idle_poll() {
            Ok(h) => {
                notes.push(format!("CPU idle held at polling ({CPU_DMA_LATENCY} = 0)"));
                Some(h)
            }
            Err(e) => {
                notes.push(format!(
                    "CPU idle not held at polling: {e}; expect slower round trips on a VM"
                ));
                None
            }
        }
    } else {
        None
    };
    let pin = match spec.pin_cpu.map(pin) {
        None => None,
        Some(Ok(p)) => {
            notes.push(p.note.clone());
            Some(p)
        }
        Some(Err(e)) => {
            notes.push(format!("not pinned: {e}"));
            None
        }
    };
    HostTuning {
        _idle: idle,
        _pin: pin,
        notes,
    }
}

/// The kernel's cpumask for unbound work queues.
const WQ_CPUMASK: &str = "/sys/devices/virtual/workqueue/cpumask";

/// Who holds the work-queue mask, for trials of this process running at once.
struct WqHold {
    cpu: usize,
    users: usize,
    original: String,
}

static WQ: Mutex<Option<WqHold>> = Mutex::new(None);

/// The calling thread pinned to one CPU, and maybe the unbound work queue with it; both are
/// restored on drop. Children spawned meanwhile (the virtual board) inherit the pin.
pub struct CpuPin {
    saved: CpuSet,
    holds_wq: bool,
    /// What was done, for the log and the archive.
    pub note: String,
}

/// Pin the calling thread to `cpu` and move unbound kernel work there if this process may.
pub fn pin(cpu: usize) -> Result<CpuPin, String> {
    let me = Pid::from_raw(0);
    let saved = sched_getaffinity(me).map_err(|e| format!("reading this thread's CPUs: {e}"))?;
    let mut one = CpuSet::new();
    one.set(cpu)
        .map_err(|e| format!("CPU {cpu} is not a CPU this system can name: {e}"))?;
    sched_setaffinity(me, &one).map_err(|e| format!("pinning the trial to CPU {cpu}: {e}"))?;
    let (holds_wq, wq_note) = hold_wq(cpu);
    Ok(CpuPin {
        saved,
        holds_wq,
        note: format!("trial thread and board pinned to CPU {cpu}; {wq_note}"),
    })
}

fn lock_wq() -> std::sync::MutexGuard<'static, Option<WqHold>> {
    WQ.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The mask `cpu` alone, in the kernel's hex format (CPUs 0–127).
fn mask_of(cpu: usize) -> Option<String> {
    (cpu < 128).then(|| format!("{:x}", 1u128 << cpu))
}

fn hold_wq(cpu: usize) -> (bool, String) {
    let mut held = lock_wq();
    match held.as_mut() {
        Some(h) if h.cpu == cpu => {
            h.users += 1;
            return (true, format!("unbound kernel work already on CPU {cpu}"));
        }
        Some(h) => {
            return (
                false,
                format!(
                    "unbound kernel work stays on CPU {} for another pinned trial \
                     (expect ~1/5 of the speed)",
                    h.cpu
                ),
            );
        }
        None => {}
    }
    let Some(mask) = mask_of(cpu) else {
        return (false, format!("CPU {cpu}: no work-queue mask past CPU 127"));
    };
    let original = match std::fs::read_to_string(WQ_CPUMASK) {
        Ok(s) => s.trim().to_string(),
        Err(e) => return (false, format!("{WQ_CPUMASK} unreadable ({e})")),
    };
    if let Err(e) = std::fs::write(WQ_CPUMASK, &mask) {
        return (
            false,
            format!(
                "unbound kernel work not moved ({WQ_CPUMASK}: {e}; needs root): the pty's kernel \
                 worker may run on another CPU, expect ~1/5 of the speed"
            ),
        );
    }
    let note = format!(
        "unbound kernel work moved to CPU {cpu} ({WQ_CPUMASK} was {original}, restored after)"
    );
    *held = Some(WqHold {
        cpu,
        users: 1,
        original,
    });
    (true, note)
}

impl Drop for CpuPin {
    fn drop(&mut self) {
        if let Err(e) = sched_setaffinity(Pid::from_raw(0), &self.saved) {
            tracing::warn!("restoring the trial thread's CPUs: {e}");
        }
        if !self.holds_wq {
            return;
        }
        let mut held = lock_wq();
        let Some(h) = held.as_mut() else { return };
        h.users -= 1;
        if h.users == 0 {
            if let Err(e) = std::fs::write(WQ_CPUMASK, &h.original) {
                tracing::warn!(
                    "restoring {WQ_CPUMASK} to {}: {e} (write it back by hand)",
                    h.original
                );
            }
            *held = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masks_name_one_cpu_in_hex() {
        assert_eq!(mask_of(0).as_deref(), Some("1"));
        assert_eq!(mask_of(1).as_deref(), Some("2"));
        assert_eq!(mask_of(5).as_deref(), Some("20"));
        assert_eq!(
            mask_of(127).as_deref(),
            Some("80000000000000000000000000000000")
        );
        assert_eq!(mask_of(128), None);
    }

    fn latency_request() -> i32 {
        let bytes = std::fs::read(CPU_DMA_LATENCY).unwrap();
        i32::from_ne_bytes(bytes[..4].try_into().unwrap())
    }

    #[test]
    fn idle_polling_holds_while_its_guard_lives() {
        let held = match hold_idle_poll() {
            Ok(h) => h,
            Err(e) if e.contains("Permission denied") => {
                println!("SKIPPED idle_polling_holds_while_its_guard_lives: {e}");
                return;
            }
            Err(e) => panic!("{e}"),
        };
        assert_eq!(latency_request(), 0, "the kernel takes the 0 µs request");
        drop(held);
        // Nothing else in a test run asks for 0 µs: the request left with the descriptor.
        assert_ne!(
            latency_request(),
            0,
            "the request is dropped with the guard"
        );
    }

    #[test]
    fn a_pin_holds_while_it_lives_and_the_thread_gets_its_cpus_back() {
        std::thread::spawn(|| {
            let me = Pid::from_raw(0);
            let before = sched_getaffinity(me).unwrap();
            let cpu = (0..CpuSet::count())
                .find(|&c| before.is_set(c).unwrap())
                .unwrap();
            {
                let pin = pin(cpu).unwrap();
                let now = sched_getaffinity(me).unwrap();
                let on: Vec<usize> = (0..CpuSet::count())
                    .filter(|&c| now.is_set(c).unwrap())
                    .collect();
                assert_eq!(on, [cpu], "{}", pin.note);
            }
            let after = sched_getaffinity(me).unwrap();
            for c in 0..CpuSet::count() {
                assert_eq!(
                    before.is_set(c).unwrap(),
                    after.is_set(c).unwrap(),
                    "CPU {c}"
                );
            }
            assert!(lock_wq().is_none(), "the work-queue mask is given back");
        })
        .join()
        .unwrap();
    }
}
