//! Time as the trial engine sees it: the wall clock for real-time trials, and a scripted clock
//! that tests move by hand, so the real-time branch is tested without sleeping.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Where the engine reads the time and waits for a deadline.
pub trait Clock {
    /// Now, on the monotonic clock.
    fn now(&self) -> Instant;
    /// Return at `due` (or at once if it passed).
    fn wait_until(&self, due: Instant);
}

/// The host's monotonic clock; waits sleep, then spin the last stretch.
#[derive(Debug, Clone, Copy, Default)]
pub struct WallClock;

/// Sleep until this close to a deadline, then spin: the kernel's sleep overshoots by 50–100 µs
/// on a loaded VM, spinning does not.
const SPIN: Duration = Duration::from_micros(300);

impl Clock for WallClock {
    fn now(&self) -> Instant {
        Instant::now()
    }
    /// Sleep, then spin the last `SPIN`.
    fn wait_until(&self, due: Instant) {
        let now = Instant::now();
        if due <= now {
            return;
        }
        let left = due - now;
        if left > SPIN {
            std::thread::sleep(left - SPIN);
        }
        while Instant::now() < due {
            std::hint::spin_loop();
        }
    }
}

/// A clock that moves only when told: [`Clock::wait_until`] jumps to the deadline, and
/// [`ManualClock::advance`] moves it by hand (a fake link's reply that "took" 300 µs). Shared
/// between the engine and a scripted link through an `Arc`.
#[derive(Debug)]
pub struct ManualClock {
    origin: Instant,
    /// Nanoseconds since `origin`.
    elapsed_ns: AtomicU64,
}

impl Default for ManualClock {
    fn default() -> Self {
        Self::new()
    }
}

impl ManualClock {
    /// A clock at its origin.
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
            elapsed_ns: AtomicU64::new(0),
        }
    }
    /// Move the clock forward by `d`.
    pub fn advance(&self, d: Duration) {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        self.elapsed_ns.fetch_add(ns, Ordering::SeqCst);
    }
    /// Time since the clock's origin.
    pub fn elapsed(&self) -> Duration {
        Duration::from_nanos(self.elapsed_ns.load(Ordering::SeqCst))
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Instant {
        self.origin + self.elapsed()
    }
    fn wait_until(&self, due: Instant) {
        let target = u64::try_from(due.saturating_duration_since(self.origin).as_nanos())
            .unwrap_or(u64::MAX);
        self.elapsed_ns.fetch_max(target, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manual_clock_jumps_to_a_deadline_and_never_runs_back() {
        let c = ManualClock::new();
        let t0 = c.now();
        c.wait_until(t0 + Duration::from_millis(3));
        assert_eq!(c.now() - t0, Duration::from_millis(3));
        c.wait_until(t0 + Duration::from_millis(1));
        assert_eq!(c.elapsed(), Duration::from_millis(3));
        c.advance(Duration::from_micros(250));
        assert_eq!(c.elapsed(), Duration::from_micros(3250));
    }

    #[test]
    fn the_wall_clock_waits_until_the_deadline() {
        let due = Instant::now() + Duration::from_millis(2);
        WallClock.wait_until(due);
        assert!(Instant::now() >= due);
    }
}
