//! Time from SysTick: a 1 kHz interrupt that also wakes the main loop, so the link failsafe is
//! checked every millisecond even when no byte arrives.

use core::cell::Cell;
use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::interrupt::Mutex;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::{DWT, SCB, SYST};
use cortex_m_rt::exception;

use crate::clock::SYSCLK_HZ;

const TICKS_PER_MS: u32 = SYSCLK_HZ / 1000;

/// Milliseconds since `init`, advanced by the SysTick handler only.
static MILLIS: Mutex<Cell<u64>> = Mutex::new(Cell::new(0));

/// The same count, wrapping, readable without a critical section (the idle loop polls it).
static TICKS: AtomicU32 = AtomicU32::new(0);

/// SysTick interrupts so far, wrapping: changes once a millisecond.
pub fn tick_count() -> u32 {
    TICKS.load(Ordering::Relaxed)
}

/// SysTick from the core clock, 1 ms period; the DWT cycle counter on hardware.
pub fn init(syst: &mut SYST, dcb: &mut cortex_m::peripheral::DCB, dwt: &mut DWT) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(TICKS_PER_MS - 1);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
    // QEMU models no DWT (its counter reads 0); `cycles` uses SysTick there.
    if !cfg!(feature = "qemu") {
        dcb.enable_trace();
        DWT::unlock();
        dwt.enable_cycle_counter();
    }
}

/// Core-clock ticks since `init`.
pub fn ticks() -> u64 {
    cortex_m::interrupt::free(|cs| {
        let ms = MILLIS.borrow(cs).get();
        let val = SYST::get_current();
        // A wrap the handler has not yet counted (we hold the interrupt off) shows as a pending
        // SysTick; the value read before noticing it may predate the wrap, so read it again.
        if SCB::is_pendst_pending() {
            let val = SYST::get_current();
            (ms + 1) * u64::from(TICKS_PER_MS) + u64::from(TICKS_PER_MS - 1 - val)
        } else {
            ms * u64::from(TICKS_PER_MS) + u64::from(TICKS_PER_MS - 1 - val)
        }
    })
}

/// Microseconds since `init`.
pub fn now_us() -> u64 {
    ticks() / u64::from(SYSCLK_HZ / 1_000_000)
}

/// A free-running count for timing the control step, or `None`.
///
/// Hardware: DWT CYCCNT, core cycles. QEMU's DWT counter reads 0, so there it is the emulated
/// clock in nanoseconds, derived from SysTick (168 MHz, so in steps of 5.95 ns). Under
/// `-icount shift=0` QEMU advances that clock exactly 1 ns per guest instruction, so differences
/// are instruction counts (±6); without icount they are host time.
pub fn cycles() -> Option<u32> {
    if cfg!(feature = "qemu") {
        // ×1000/168 = ×125/21; truncating the monotonic u64 keeps wrapping differences right.
        Some((ticks() * 125 / 21) as u32)
    } else {
        Some(DWT::cycle_count())
    }
}

#[exception]
fn SysTick() {
    cortex_m::interrupt::free(|cs| {
        let ms = MILLIS.borrow(cs);
        ms.set(ms.get() + 1);
    });
    TICKS.fetch_add(1, Ordering::Relaxed);
}
