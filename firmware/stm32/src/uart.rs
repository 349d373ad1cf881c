//! USART1 at 921600 8N1: TX PA9, RX PA10 (AF7), 3.3 V levels. Receive is interrupt-driven into a
//! ring; transmit writes the data register as it empties (48 bytes ≈ 0.52 ms per `Actuators`).

use stm32f4::stm32f405::{GPIOA, Interrupt, NVIC, RCC, USART1, interrupt};

use crate::clock;
use crate::ring::Ring;

/// Line rate.
pub const BAUD: u32 = 921_600;

/// USART_SR bits.
const SR_RXNE: u16 = 1 << 5;
const SR_TXE: u16 = 1 << 7;
/// USART_SR error flags (PE, FE, NE, ORE): cleared by reading SR then DR.
const SR_ERRORS: u16 = 0b1111;
/// USART_CR1 bits.
const CR1_RE: u16 = 1 << 2;
const CR1_TE: u16 = 1 << 3;
const CR1_RXNEIE: u16 = 1 << 5;
const CR1_UE: u16 = 1 << 13;

/// Received bytes, oldest first.
pub static RX: Ring = Ring::new();

/// `BRR` for oversampling by 16: USARTDIV = f / (16 × baud) as 12.4 fixed point, rounded.
const fn brr(pclk_hz: u32, baud: u32) -> u16 {
    ((pclk_hz + baud / 2) / baud) as u16
}
// 84 MHz: USARTDIV 5.6875 → 923 077 baud, +0.16 %.
const _: () = assert!(brr(84_000_000, BAUD) == 0x5b);

/// Pins, baud rate, receive interrupt.
pub fn init(rcc: &RCC, gpioa: &GPIOA, usart: &USART1) {
    rcc.ahb1enr().modify(|_, w| w.gpioaen().set_bit());
    rcc.apb2enr().modify(|_, w| w.usart1en().set_bit());

    // PA9, PA10: alternate function, AF7; pull-up on RX so an unplugged line idles high instead
    // of producing framing-error noise.
    // Each raw `bits` write below is unsafe only because the value is unchecked against the
    // register's fields; each is RM0090's encoding for the fields it names, and every other
    // bit keeps what it read (or its reset value), so no reserved bit is set.
    // SAFETY: GPIOA_MODER MODER9/MODER10 (bits 18–21) = 0b10 each; other pins untouched.
    gpioa
        .moder()
        .modify(|r, w| unsafe { w.bits((r.bits() & !(0xf << 18)) | (0b1010 << 18)) });
    // SAFETY: GPIOA_OSPEEDR OSPEEDR9/OSPEEDR10 (bits 18–21) = 0b11 each.
    gpioa
        .ospeedr()
        .modify(|r, w| unsafe { w.bits(r.bits() | (0b1111 << 18)) });
    // SAFETY: GPIOA_PUPDR PUPDR10 (bits 20–21) = 0b01, pull-up.
    gpioa
        .pupdr()
        .modify(|r, w| unsafe { w.bits((r.bits() & !(0b11 << 20)) | (0b01 << 20)) });
    // SAFETY: GPIOA_AFRH AFRH9/AFRH10 (bits 4–11) = 7 (AF7) each.
    gpioa
        .afrh()
        .modify(|r, w| unsafe { w.bits((r.bits() & !(0xff << 4)) | (0x77 << 4)) });

    // SAFETY: USART_BRR is the 16-bit mantissa:fraction divisor `brr` computes.
    usart
        .brr()
        .write(|w| unsafe { w.bits(brr(clock::APB2_HZ, BAUD)) });
    // SAFETY: USART_CR2 = 0: one stop bit, no clock output, no LIN, as at reset.
    usart.cr2().write(|w| unsafe { w.bits(0) });
    // SAFETY: USART_CR3 = 0: no flow control, DMA or IrDA, as at reset.
    usart.cr3().write(|w| unsafe { w.bits(0) });
    // SAFETY: USART_CR1: UE, TE, RE, RXNEIE (bits 13, 3, 2, 5); 8N1, oversampling by 16.
    usart
        .cr1()
        .write(|w| unsafe { w.bits(CR1_UE | CR1_TE | CR1_RE | CR1_RXNEIE) });

    // SAFETY: unmasking can break a critical section that relies on USART1 being masked; none
    // does. The handler below only touches USART1 and the ring's producer side.
    unsafe { NVIC::unmask(Interrupt::USART1) };
}

/// Write `bytes`, waiting for the data register before each one.
///
/// Under QEMU the wait is skipped: its USART transmits synchronously, so TXE is always set,
/// and every read of SR there also wakes the emulator's I/O thread (`qemu_chr_fe_accept_input`
/// in hw/char/stm32f2xx_usart.c) — 48 needless wake-ups per `Actuators` frame.
pub fn write(usart: &USART1, bytes: &[u8]) {
    for &b in bytes {
        if !cfg!(feature = "qemu") {
            while usart.sr().read().bits() & SR_TXE == 0 {}
        }
        // SAFETY: USART_DR.DR [8:0] takes a data byte; the upper bits are reserved and 0.
        usart.dr().write(|w| unsafe { w.bits(u16::from(b)) });
    }
}

#[interrupt]
fn USART1() {
    // SAFETY: USART1::ptr is the peripheral's fixed, always-mapped address. The main loop only
    // writes DR (transmit); reading SR then DR here is what clears RXNE and any
    // overrun/framing/noise flag, so the two never undo each other's access.
    let usart = unsafe { &*USART1::ptr() };
    // Until the receiver has nothing: a byte can be ready again as soon as DR is read (on a
    // board, one that completed while the handler ran; under QEMU the rig's buffered USART1
    // hands over the frame's next byte inside the DR read itself, and QEMU 7.2 then leaves the
    // interrupt line low, so only this SR check sees it).
    loop {
        let sr = usart.sr().read().bits();
        if sr & (SR_RXNE | SR_ERRORS) == 0 {
            return;
        }
        let byte = usart.dr().read().bits() as u8;
        if sr & SR_RXNE != 0 {
            RX.push(byte);
        }
    }
}
