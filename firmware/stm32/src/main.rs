//! hilrig's flight controller image for the STM32F405: the paper's three controllers, no law of
//! the board's own (the library's `run` with `NoController`).

#![no_std]
#![no_main]

use cortex_m_rt::entry;

#[entry]
fn main() -> ! {
    firmware_stm32::run(firmware_core::NoController)
}
