//! Independent watchdog (hardware only): LSI ≈ 32 kHz ÷ 8, reload 400 → ~100 ms (68–188 ms over
//! the LSI's 17–47 kHz tolerance). The main loop feeds it every pass, at least once a
//! millisecond (on each SysTick); a hung loop or a panic (which never feeds it) resets the board, which then
//! boots disarmed.

use stm32f4::stm32f405::IWDG;

/// Start the watchdog. It cannot be stopped again until reset.
#[cfg(not(feature = "qemu"))]
pub fn init(iwdg: &IWDG) {
    // Stop it while a debugger halts the core, or every breakpoint would reset the board.
    // SAFETY: DBGMCU::ptr is the debug unit's fixed, always-mapped address, and nothing else
    // uses DBGMCU.
    let dbg = unsafe { &*stm32f4::stm32f405::DBGMCU::ptr() };
    // SAFETY: DBGMCU_APB1_FZ.DBG_IWDG_STOP (bit 12) = 1; the other bits keep the values read.
    dbg.apb1_fz()
        .modify(|r, w| unsafe { w.bits(r.bits() | (1 << 12)) });
    // SAFETY: IWDG_KR takes keys; 0xCCCC is RM0090's start key (it also starts the LSI).
    iwdg.kr().write(|w| unsafe { w.bits(0xcccc) });
    // SAFETY: 0x5555 is RM0090's key that unlocks IWDG_PR and IWDG_RLR.
    iwdg.kr().write(|w| unsafe { w.bits(0x5555) });
    // SAFETY: IWDG_PR.PR [2:0] = 0b001, ÷8.
    iwdg.pr().write(|w| unsafe { w.bits(0b001) });
    // SAFETY: IWDG_RLR.RL [11:0] = 399, within its 12 bits.
    iwdg.rlr().write(|w| unsafe { w.bits(400 - 1) });
    while iwdg.sr().read().bits() != 0 {}
    feed(iwdg);
}

/// Reload the counter.
#[cfg(not(feature = "qemu"))]
pub fn feed(iwdg: &IWDG) {
    // SAFETY: 0xAAAA is RM0090's key that reloads the IWDG counter.
    iwdg.kr().write(|w| unsafe { w.bits(0xaaaa) });
}

/// QEMU models no IWDG.
#[cfg(feature = "qemu")]
pub fn init(_iwdg: &IWDG) {}

/// QEMU models no IWDG.
#[cfg(feature = "qemu")]
pub fn feed(_iwdg: &IWDG) {}
