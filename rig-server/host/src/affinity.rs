//! Host tuning for a trial: CPUs kept out of deep idle while it flies, and optionally the whole
//! lockstep trial on one CPU.
//!
//! **Idle polling** (`poll_idle`, on by default for lockstep trials with a board outside this
//! process; in real time it is opt-in, as it raised missed replies there). On a VM a
//! halted vCPU takes tens of µs to wake, and every round trip through a pty or QEMU's emulated
//! USART wakes one or more. Holding `/dev/cpu_dma_latency` at 0 (the kernel's PM QoS interface,
//! as `cyclictest` does) keeps every CPU's idle loop polling instead of halting while the file is
//! open; the kernel drops the request when the descriptor closes, even if the rig is killed.
//! On the 2-core CI VM it roughly triples lockstep speed over a pty and doubles it under QEMU
//! (numbers and the commands that measure them: rig-server/README.md). The price is idle CPUs
//! that spin (host power) for the trial's length. Root only; without it the trial runs and says so.
//!
//! **One CPU** (`pin_cpu`): the trial thread, the board process it spawns, and the kernel's
//! unbound work queue — which is where a pty's bytes cross from one end to the other.
//!
//! Over a pty each direction of a round trip is handed to a kernel worker (the tty flip buffer),
//! and on a VM every hand-off to another CPU is an inter-processor interrupt that costs tens of
//! µs: with all three on one CPU a pty round trip is ~8 µs (rig-server/README.md). Pinning the
//! rig and the board but not the work queue is slower than not pinning at all, since the worker
//! then always runs on the other CPU. Moving the unbound work queue is a system-wide setting
//! (`/sys/devices/virtual/workqueue/cpumask`, root only), so it is opt-in (`pin_cpu`), said in
//! the log and the archive, and restored when the last pinned trial ends. A rig killed mid-trial
//! cannot restore it, so the original value is also kept in `/run/hilrig/wq-cpumask.<pid>`
//! while the mask is moved, and the next pinned trial (of any rig) that finds such a file of a
//! process that is gone writes it back first.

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
pub fn tune(spec: &rig_core::config::TrialSpec) -> HostTuning {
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

/// Where a rig that moved the mask keeps the value to restore (`wq-cpumask.<pid>`).
const RECOVERY_DIR: &str = "/run/hilrig";

fn recovery_file(pid: u32) -> std::path::PathBuf {
    std::path::Path::new(RECOVERY_DIR).join(format!("wq-cpumask.{pid}"))
}

/// The other rig processes that kept a mask under [`RECOVERY_DIR`]: pid, file, whether the
/// process is still alive.
fn kept_masks() -> Vec<(u32, std::path::PathBuf, bool)> {
    let Ok(dir) = std::fs::read_dir(RECOVERY_DIR) else {
        return Vec::new();
    };
    dir.flatten()
        .filter_map(|e| {
            let pid = e
                .file_name()
                .to_str()?
                .strip_prefix("wq-cpumask.")?
                .parse::<u32>()
                .ok()?;
            let alive = std::path::Path::new(&format!("/proc/{pid}")).exists();
            (pid != std::process::id()).then(|| (pid, e.path(), alive))
        })
        .collect()
}

/// Write back masks that rigs which are gone (killed mid-trial) left moved; returns what was
/// done, one line each.
fn recover_orphans() -> Vec<String> {
    let mut notes = Vec::new();
    for (pid, path, _) in kept_masks().into_iter().filter(|(_, _, alive)| !alive) {
        let Ok(original) = std::fs::read_to_string(&path) else {
            continue;
        };
        let original = original.trim().to_string();
        match std::fs::write(WQ_CPUMASK, &original) {
            Ok(()) => {
                let _ = std::fs::remove_file(&path);
                notes.push(format!(
                    "{WQ_CPUMASK} restored to {original}, as rig process {pid} left it moved"
                ));
            }
            Err(e) => notes.push(format!(
                "{WQ_CPUMASK}: could not restore {original} left by rig process {pid}: {e}"
            )),
        }
    }
    notes
}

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
    if let Some((pid, ..)) = kept_masks().into_iter().find(|(_, _, alive)| *alive) {
        return (
            false,
            format!(
                "unbound kernel work stays where rig process {pid} moved it (it holds \
                 {WQ_CPUMASK}); expect ~1/5 of the speed"
            ),
        );
    }
    let recovered = recover_orphans();
    for note in &recovered {
        tracing::warn!("{note}");
    }
    let original = match std::fs::read_to_string(WQ_CPUMASK) {
        Ok(s) => s.trim().to_string(),
        Err(e) => return (false, format!("{WQ_CPUMASK} unreadable ({e})")),
    };
    // Kept before the mask moves, so a rig killed from here on leaves the way back.
    let kept = std::fs::create_dir_all(RECOVERY_DIR)
        .and_then(|()| std::fs::write(recovery_file(std::process::id()), &original));
    if let Err(e) = kept {
        return (
            false,
            format!(
                "unbound kernel work not moved: {RECOVERY_DIR} not writable ({e}), so a crash \
                 could not restore {WQ_CPUMASK}"
            ),
        );
    }
    if let Err(e) = std::fs::write(WQ_CPUMASK, &mask) {
        let _ = std::fs::remove_file(recovery_file(std::process::id()));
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
            match std::fs::write(WQ_CPUMASK, &h.original) {
                Ok(()) => {
                    let _ = std::fs::remove_file(recovery_file(std::process::id()));
                }
                Err(e) => tracing::warn!(
                    "restoring {WQ_CPUMASK} to {}: {e} (write it back by hand)",
                    h.original
                ),
            }
            *held = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tests that touch the work-queue mask take turns.
    static MASK_TESTS: Mutex<()> = Mutex::new(());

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
        // The kernel keeps a request exactly as long as its descriptor is open. Other programs
        // on the machine (another rig, a trial of another test binary) may hold requests of
        // their own, so what is checked after the drop is this descriptor, not the value they
        // share.
        use std::os::fd::AsRawFd;
        let fd = std::path::PathBuf::from(format!("/proc/self/fd/{}", held._file.as_raw_fd()));
        let is_request = |fd: &std::path::Path| {
            std::fs::read_link(fd).is_ok_and(|p| p == std::path::Path::new(CPU_DMA_LATENCY))
        };
        assert!(is_request(&fd), "the guard holds the request's descriptor");
        drop(held);
        assert!(!is_request(&fd), "the request is dropped with the guard");
    }

    #[test]
    fn a_mask_left_by_a_rig_that_is_gone_is_written_back() {
        let _turn = MASK_TESTS
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let Ok(current) = std::fs::read_to_string(WQ_CPUMASK) else {
            println!("SKIPPED a_mask_left_by_a_rig_that_is_gone_is_written_back: no {WQ_CPUMASK}");
            return;
        };
        // A pid that existed and is gone: a child that has been waited for.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        if let Err(e) = std::fs::create_dir_all(RECOVERY_DIR)
            .and_then(|()| std::fs::write(recovery_file(dead), current.trim()))
        {
            println!(
                "SKIPPED a_mask_left_by_a_rig_that_is_gone_is_written_back: {RECOVERY_DIR}: {e}"
            );
            return;
        }
        // What it "left" is the current value, so writing it back changes nothing here.
        let notes = recover_orphans();
        assert!(
            notes
                .iter()
                .any(|n| n.contains(&format!("rig process {dead}"))),
            "{notes:?}"
        );
        assert!(!recovery_file(dead).exists(), "the file goes once restored");
        assert_eq!(std::fs::read_to_string(WQ_CPUMASK).unwrap(), current);
    }

    #[test]
    fn a_pin_holds_while_it_lives_and_the_thread_gets_its_cpus_back() {
        let _turn = MASK_TESTS
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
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
