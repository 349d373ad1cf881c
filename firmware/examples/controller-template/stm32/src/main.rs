//! The template's controller ([`controller_template::QuatPd`]) as the board's own law in the
//! rig's STM32F405 image. Build (`--features qemu` for QEMU) and fly it:
//!
//! ```text
//! cd firmware/examples/controller-template/stm32
//! cargo build --release --features qemu
//! rig-server trial --board qemu:target/thumbv7em-none-eabihf/release/template-stm32 --controller board
//! ```

#![no_std]
#![no_main]

use cortex_m_rt::entry;

#[entry]
fn main() -> ! {
    firmware_stm32::run(controller_template::QuatPd::default())
}
