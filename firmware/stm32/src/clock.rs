//! System clock.
//!
//! Hardware: HSE 8 MHz → PLL → SYSCLK 168 MHz, AHB 168, APB1 42 (timers 84), APB2 84 MHz,
//! 48 MHz for USB. Under QEMU (`qemu` feature) RCC is not modelled — its registers read 0, so
//! waiting for HSERDY would hang — and the reset HSI is kept; QEMU's SysTick and timers run
//! from its fixed 168 MHz model of SYSCLK whatever RCC says.

use stm32f4::stm32f405::{FLASH, RCC};

/// Core clock: SysTick and the DWT cycle counter count at this rate (on QEMU too).
pub const SYSCLK_HZ: u32 = 168_000_000;
/// USART1's clock. Under QEMU the baud-rate divisor is not modelled; on silicon the `qemu`
/// image runs from the 16 MHz HSI.
pub const APB2_HZ: u32 = if cfg!(feature = "qemu") {
    16_000_000
} else {
    84_000_000
};

/// Bring up the clock tree (hardware) or do nothing (QEMU).
#[cfg(not(feature = "qemu"))]
pub fn init(rcc: &RCC, flash: &FLASH) {
    rcc.cr().modify(|_, w| w.hseon().set_bit());
    while rcc.cr().read().hserdy().bit_is_clear() {}

    // Voltage scale 1 is required above 144 MHz.
    rcc.apb1enr().modify(|_, w| w.pwren().set_bit());
    // SAFETY: PWR::ptr is the peripheral's fixed, always-mapped address, and nothing else uses
    // PWR (the `Peripherals` singleton's PWR is never taken).
    let pwr = unsafe { &*stm32f4::stm32f405::PWR::ptr() };
    // SAFETY: PWR_CR.VOS (bit 14) = 1, scale 1; the other bits keep the values read.
    pwr.cr()
        .modify(|r, w| unsafe { w.bits(r.bits() | (1 << 14)) });

    // PLL: VCO = 8 MHz / M(4) × N(168) = 336 MHz (2 MHz at the VCO input, as RM0090 advises
    // for the least jitter); SYSCLK = VCO / P(2) = 168 MHz, USB = VCO / Q(7) = 48 MHz.
    const FIELDS: u32 = 0x3f | (0x1ff << 6) | (0b11 << 16) | (1 << 22) | (0xf << 24);
    const VALUE: u32 = 4 | (168 << 6) | (1 << 22) | (7 << 24);
    // SAFETY: RM0090 RCC_PLLCFGR encoding: PLLM [5:0], PLLN [14:6], PLLP [17:16] = 0b00 (÷2),
    // PLLSRC (bit 22) = HSE, PLLQ [27:24]; the reserved bits keep their reset values.
    rcc.pllcfgr()
        .modify(|r, w| unsafe { w.bits((r.bits() & !FIELDS) | VALUE) });
    rcc.cr().modify(|_, w| w.pllon().set_bit());
    while rcc.cr().read().pllrdy().bit_is_clear() {}

    // 5 wait states at 168 MHz and 2.7–3.6 V; prefetch and both caches on.
    // SAFETY: FLASH_ACR: LATENCY = 5, PRFTEN (8), ICEN (9), DCEN (10).
    flash
        .acr()
        .write(|w| unsafe { w.bits(5 | (1 << 8) | (1 << 9) | (1 << 10)) });
    while flash.acr().read().bits() & 0xf != 5 {}

    // AHB ÷1, APB1 ÷4 (PPRE1 = 0b101), APB2 ÷2 (PPRE2 = 0b100), then SYSCLK from PLL (SW = 0b10).
    // SAFETY: RM0090 RCC_CFGR encoding: PPRE2 [15:13] = 0b100, PPRE1 [12:10] = 0b101, HPRE,
    // SW and the MCO/RTC fields 0 as at reset.
    rcc.cfgr()
        .write(|w| unsafe { w.bits((0b100 << 13) | (0b101 << 10)) });
    // SAFETY: RCC_CFGR.SW [1:0] = 0b10 (PLL); the other bits keep the values just written.
    rcc.cfgr()
        .modify(|r, w| unsafe { w.bits((r.bits() & !0b11) | 0b10) });
    while (rcc.cfgr().read().bits() >> 2) & 0b11 != 0b10 {}
}

/// QEMU: nothing to do (see the module comment).
#[cfg(feature = "qemu")]
pub fn init(_rcc: &RCC, _flash: &FLASH) {}
