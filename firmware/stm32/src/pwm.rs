//! Four motor outputs on TIM3 CH1–CH4.
//!
//! Pins (AF2): CH1 PA6 (motor 1), CH2 PA7 (motor 2), CH3 PB0 (motor 3), CH4 PB1 (motor 4).
//! 10 kHz, edge-aligned PWM mode 1: a duty of d percent is a pulse of d microseconds, so the
//! paper's law (eq. 22, `Pw = 0.001008 w + 5.004`, 5–25 µs over the motor's range) is Multishot
//! with no conversion.

use stm32f4::stm32f405::{GPIOA, GPIOB, RCC, TIM3};

/// TIM3 counts at the APB1 timer clock, 84 MHz (APB1 = 42 MHz with a prescaler ≠ 1, doubled).
pub const TIMER_CLOCK_HZ: u32 = 84_000_000;
/// PWM frequency.
pub const PWM_HZ: u32 = 10_000;
/// Timer ticks per PWM period: `ARR + 1`.
pub const PERIOD_TICKS: u32 = TIMER_CLOCK_HZ / PWM_HZ;

/// The compare value for a duty of `pwm / 65535`, rounded to the nearest tick.
///
/// Edge-aligned mode 1 holds the output high while `CNT < CCR`, so the duty is
/// `CCR / (ARR + 1)`: 65535 gives `CCR = ARR + 1`, always high. rig-server's
/// `qemu::ccr_from_pwm` is the same function; the QEMU test compares the two through TIM3's
/// registers.
pub const fn ccr_from_pwm(pwm: u16) -> u32 {
    (pwm as u32 * PERIOD_TICKS + 65535 / 2) / 65535
}

const _: () = assert!(PERIOD_TICKS == 8400);
const _: () = assert!(ccr_from_pwm(0) == 0);
const _: () = assert!(ccr_from_pwm(65535) == PERIOD_TICKS);
const _: () = assert!(ccr_from_pwm(32768) == 4200);
// The whole u16 range fits the u32 product without overflow.
const _: () = assert!(65535u64 * PERIOD_TICKS as u64 + 32767 < u32::MAX as u64);

/// Pins to AF2, timer to PWM at 10 kHz, every output low (no pulses) until the first `set`.
pub fn init(rcc: &RCC, gpioa: &GPIOA, gpiob: &GPIOB, tim3: &TIM3) {
    rcc.ahb1enr()
        .modify(|_, w| w.gpioaen().set_bit().gpioben().set_bit());
    rcc.apb1enr().modify(|_, w| w.tim3en().set_bit());

    // PA6, PA7: alternate function (MODER = 0b10), AF2, high speed. Each raw `bits` write
    // below is unsafe only because the value is unchecked against the register's fields; each
    // is the reference manual's (RM0090) encoding for the fields it names, and every other bit
    // keeps what it read (or its reset value), so no reserved bit is set.
    // SAFETY: GPIOA_MODER MODER6/MODER7 (bits 12–15) = 0b10 each; other pins untouched.
    gpioa
        .moder()
        .modify(|r, w| unsafe { w.bits((r.bits() & !(0xf << 12)) | (0b1010 << 12)) });
    // SAFETY: GPIOA_OSPEEDR OSPEEDR6/OSPEEDR7 (bits 12–15) = 0b11 (high speed) each.
    gpioa
        .ospeedr()
        .modify(|r, w| unsafe { w.bits(r.bits() | (0b1111 << 12)) });
    // SAFETY: GPIOA_AFRL AFRL6/AFRL7 (bits 24–31) = 2 (AF2) each.
    gpioa
        .afrl()
        .modify(|r, w| unsafe { w.bits((r.bits() & !(0xff << 24)) | (0x22 << 24)) });
    // PB0, PB1.
    // SAFETY: GPIOB_MODER MODER0/MODER1 (bits 0–3) = 0b10 each; other pins untouched.
    gpiob
        .moder()
        .modify(|r, w| unsafe { w.bits((r.bits() & !0xf) | 0b1010) });
    // SAFETY: GPIOB_OSPEEDR OSPEEDR0/OSPEEDR1 (bits 0–3) = 0b11 each.
    gpiob
        .ospeedr()
        .modify(|r, w| unsafe { w.bits(r.bits() | 0b1111) });
    // SAFETY: GPIOB_AFRL AFRL0/AFRL1 (bits 0–7) = 2 (AF2) each.
    gpiob
        .afrl()
        .modify(|r, w| unsafe { w.bits((r.bits() & !0xff) | 0x22) });

    // SAFETY: TIM3_PSC is a plain 16-bit prescaler; 0 is ÷1.
    tim3.psc().write(|w| unsafe { w.bits(0) });
    // SAFETY: TIM3_ARR takes any 16-bit value; PERIOD_TICKS - 1 = 8399 fits.
    tim3.arr().write(|w| unsafe { w.bits(PERIOD_TICKS - 1) });
    for ch in 0..4 {
        // SAFETY: TIM3_CCRx take any 16-bit value; 0 is an output that never goes high.
        tim3.ccr(ch).write(|w| unsafe { w.bits(0) });
    }
    // OCxM = 0b110 (PWM mode 1), OCxPE = 1 (a new compare value takes effect at the next
    // period, so no pulse is ever cut short or doubled) for all four channels.
    const OC_PWM1_PRELOAD: u32 = (0b110 << 4) | (1 << 3);
    let ccmr = OC_PWM1_PRELOAD | (OC_PWM1_PRELOAD << 8);
    // SAFETY: TIM3_CCMR1 output mode: OC1M/OC1PE (bits 4–6, 3) and OC2M/OC2PE (12–14, 11);
    // CCxS = 0 (output), the rest zero as at reset.
    tim3.ccmr1_output().write(|w| unsafe { w.bits(ccmr) });
    // SAFETY: TIM3_CCMR2, the same layout for channels 3 and 4.
    tim3.ccmr2_output().write(|w| unsafe { w.bits(ccmr) });
    // CC1E..CC4E, active high.
    // SAFETY: TIM3_CCER CCxE (bits 0, 4, 8, 12); polarity bits 0 (active high).
    tim3.ccer()
        .write(|w| unsafe { w.bits((1 << 0) | (1 << 4) | (1 << 8) | (1 << 12)) });
    // UG loads PSC, ARR and the CCR preloads; then ARPE | CEN.
    tim3.egr().write(|w| w.ug().set_bit());
    tim3.cr1().write(|w| w.arpe().set_bit().cen().set_bit());
}

/// Set the four compare values.
pub fn set(tim3: &TIM3, pwm: [u16; 4]) {
    for (ch, duty) in pwm.into_iter().enumerate() {
        // SAFETY: TIM3_CCRx take any 16-bit value; `ccr_from_pwm` is ≤ PERIOD_TICKS = 8400.
        tim3.ccr(ch)
            .write(|w| unsafe { w.bits(ccr_from_pwm(duty)) });
    }
}

/// Every output low, from any context (panic, fault): a silent line reads as signal loss to an
/// ESC, which stops its motor.
pub fn silence() {
    // SAFETY: TIM3::ptr is the peripheral's fixed, always-mapped address. Stealing it beside
    // the owner is sound here: CCR writes are single stores with no read-modify-write; racing a
    // half-finished `set` can only leave a compare value that is overwritten here.
    let tim3 = unsafe { &*TIM3::ptr() };
    for ch in 0..4 {
        // SAFETY: TIM3_CCRx take any 16-bit value; 0 never goes high.
        tim3.ccr(ch).write(|w| unsafe { w.bits(0) });
    }
}
