//! hilrig's flight controller for the STM32F405: `firmware-core` between USART1 and TIM3, as a
//! library whose [`run`] takes the board's own control law, so a user's controller crate makes
//! an image of its own with a three-line `main` (`firmware/examples/controller-template/stm32`).
//! The rig's own image (`src/main.rs`) runs it without one.
//!
//! Bytes arrive by interrupt into a ring; the main loop feeds them to the core, which runs one
//! control step per complete `Imu`/`State` frame (dt from the frames' simulation time) and
//! answers one `Actuators` frame. SysTick wakes the loop every millisecond so the link failsafe
//! runs without traffic; between interrupts the core sleeps in WFI (which also leaves QEMU's I/O
//! thread the host CPU: a busy-polling image starves it).

#![no_std]
#![deny(clippy::undocumented_unsafe_blocks)]

mod clock;
mod pwm;
mod ring;
mod time;
mod uart;
mod watchdog;

use cortex_m_rt::{ExceptionFrame, exception};
use firmware_core::{Board, BoardInfo, BoardIo, Controller};
use protocol::BoardKind;
use stm32f4::stm32f405::{IWDG, Peripherals, TIM3, USART1};

/// Which board Hello names.
const KIND: BoardKind = if cfg!(feature = "qemu") {
    BoardKind::Qemu
} else {
    BoardKind::Stm32
};

/// The board's side of the seam: USART1 out, TIM3 compare values, SysTick time.
struct Io {
    usart: USART1,
    tim3: TIM3,
}

impl BoardIo for Io {
    fn send(&mut self, bytes: &[u8]) {
        uart::write(&self.usart, bytes);
    }
    fn set_pwm(&mut self, pwm: [u16; 4]) {
        pwm::set(&self.tim3, pwm);
    }
    fn now_us(&self) -> u64 {
        time::now_us()
    }
    fn cycles(&self) -> Option<u32> {
        time::cycles()
    }
}

/// Bring up clocks, PWM, time, the UART and the watchdog, and fly: the paper's three
/// controllers, and `law` as the board's own (`--controller board`) unless it is
/// `firmware_core::NoController`. Call it from the image's `#[entry]`.
pub fn run<U: Controller<f32>>(law: U) -> ! {
    let (Some(dp), Some(mut cp)) = (Peripherals::take(), cortex_m::Peripherals::take()) else {
        // Unreachable: `take` succeeds once, and this is the first call.
        panic!("peripherals already taken");
    };
    clock::init(&dp.RCC, &dp.FLASH);
    pwm::init(&dp.RCC, &dp.GPIOA, &dp.GPIOB, &dp.TIM3);
    time::init(&mut cp.SYST, &mut cp.DCB, &mut cp.DWT);
    uart::init(&dp.RCC, &dp.GPIOA, &dp.USART1);
    let iwdg: IWDG = dp.IWDG;
    watchdog::init(&iwdg);

    let mut io = Io {
        usart: dp.USART1,
        tim3: dp.TIM3,
    };
    let mut board = Board::with_controller(
        BoardInfo {
            kind: KIND,
            firmware_version: VERSION,
            build_hash: BUILD_HASH,
        },
        law,
    );
    board.boot(&mut io);

    // The failsafe check and the watchdog feed run once per SysTick, not once per byte: each
    // reads or writes peripheral registers, and under QEMU every such access takes the
    // emulator's global lock, which the thread delivering the bytes needs too.
    let mut last_tick = time::tick_count().wrapping_sub(1);
    loop {
        while let Some(byte) = uart::RX.pop() {
            board.on_byte(byte, &mut io);
        }
        let tick = time::tick_count();
        if tick != last_tick {
            last_tick = tick;
            board.poll(&mut io);
            watchdog::feed(&iwdg);
        }
        idle();
    }
}

/// Wait for a received byte or the next SysTick.
///
/// Hardware: sleep in WFI. Only if nothing arrived since the drain: with interrupts masked a
/// pending one still ends WFI, and is taken as soon as `free` unmasks.
#[cfg(not(feature = "qemu"))]
fn idle() {
    cortex_m::interrupt::free(|_| {
        if uart::RX.is_empty() {
            cortex_m::asm::wfi();
        }
    });
}

/// QEMU: spin on RAM (the ring and the tick count) instead. A halted vCPU costs a host thread
/// wake-up for every interrupt, and the emulated USART interrupts once per byte: on the CI VM
/// that was ~100 µs per received byte in WFI against ~50 µs spinning. The spin reads no
/// peripheral register — an MMIO read takes QEMU's global lock, and a loop of them starves the
/// I/O thread that delivers the bytes.
#[cfg(feature = "qemu")]
fn idle() {
    let tick = time::tick_count();
    while uart::RX.is_empty() && time::tick_count() == tick {
        core::hint::spin_loop();
    }
}

const VERSION: [u8; 3] = [
    parse_u8(env!("CARGO_PKG_VERSION_MAJOR")),
    parse_u8(env!("CARGO_PKG_VERSION_MINOR")),
    parse_u8(env!("CARGO_PKG_VERSION_PATCH")),
];

const BUILD_HASH: u32 = parse_u32(env!("HILRIG_BUILD_HASH"));

const fn parse_u32(s: &str) -> u32 {
    let b = s.as_bytes();
    let mut i = 0;
    let mut v: u32 = 0;
    while i < b.len() {
        assert!(b[i].is_ascii_digit(), "not a decimal number");
        v = v * 10 + (b[i] - b'0') as u32;
        i += 1;
    }
    v
}

const fn parse_u8(s: &str) -> u8 {
    let v = parse_u32(s);
    assert!(v <= 255, "version component over 255");
    v as u8
}

/// Outputs silent first, then stop. On hardware the unfed watchdog resets the board within
/// ~100 ms and it boots disarmed; under QEMU it stays halted and the host's read times out.
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    cortex_m::interrupt::disable();
    pwm::silence();
    loop {
        cortex_m::asm::wfi();
    }
}

#[exception]
unsafe fn HardFault(_frame: &ExceptionFrame) -> ! {
    pwm::silence();
    loop {
        cortex_m::asm::wfi();
    }
}
