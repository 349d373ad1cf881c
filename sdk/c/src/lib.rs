//! The board side of the hilrig protocol as a C library.
//!
//! A flight controller written in C links `libhilrig.a` and keeps its own estimator and control
//! law; the library does the rest exactly as the Rust board (`firmware_core::Board`) does:
//! framing, `Hello`, `Ack`/`Nack` of commands with the same parameter checks, the arming rules,
//! the emergency stop latch, the failsafe timeout, the non-finite trip, the stop PWM while
//! disarmed and the status byte. See `README.md` and `include/hilrig.h`.
//!
//! # Contexts
//!
//! `hilrig_rx_push` is the one function that may run in an interrupt (UART receive, DMA
//! half/complete callback) while the main loop is inside another `hilrig_*` call: it only touches
//! a single-producer single-consumer ring of atomics. Every other function is main-loop context:
//! one caller at a time, never from an interrupt that can preempt another of them.
#![no_std]
#![deny(
    clippy::panic,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::undocumented_unsafe_blocks
)]

// On a hosted target the library links std, which provides the panic handler (and the test
// harness needs it).
#[cfg(not(target_os = "none"))]
extern crate std;

mod machine;
mod ring;
mod types;

use core::cell::UnsafeCell;
use core::ffi::c_char;
use core::mem::{align_of, size_of};
use core::ptr::addr_of_mut;
use core::sync::atomic::{AtomicU32, Ordering};

use protocol::LogLevel;

use crate::machine::{Machine, hello_from_info};
use crate::ring::RxRing;
pub use crate::types::*;

/// Marks storage that `hilrig_init` has set up ("HILR").
const MAGIC: u32 = 0x484c_5249;

/// What lives in a `hilrig_board_t`. `magic` first, so it can be read before anything else.
#[repr(C)]
struct Sdk {
    magic: AtomicU32,
    rx: RxRing,
    main: UnsafeCell<Machine>,
}

const _: () = assert!(size_of::<Sdk>() <= size_of::<hilrig_board_t>());
const _: () = assert!(align_of::<Sdk>() <= align_of::<hilrig_board_t>());

#[cfg(all(not(test), target_os = "none"))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    // Nothing in the library panics by design (the lints above); if something did, stop here
    // rather than run on with a broken state. The motors' ESCs see no more pulses.
    loop {
        core::hint::spin_loop();
    }
}

/// The storage behind `b`, checked: non-null, aligned, and set up by `hilrig_init`.
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t` (any contents).
unsafe fn sdk<'a>(b: *const hilrig_board_t) -> Result<&'a Sdk, i32> {
    if b.is_null() {
        return Err(HILRIG_ERR_NULL);
    }
    let p = b.cast::<Sdk>();
    if !p.is_aligned() {
        return Err(HILRIG_ERR_MISALIGNED);
    }
    // SAFETY: `p` is non-null, aligned and points to a whole `hilrig_board_t`, which is large
    // enough for `Sdk` (checked at compile time); `magic` is its first field (`repr(C)`), and
    // every bit pattern is a valid `AtomicU32`.
    let magic = unsafe { &*p.cast::<AtomicU32>() };
    if magic.load(Ordering::Acquire) != MAGIC {
        return Err(HILRIG_ERR_NOT_INITIALISED);
    }
    // SAFETY: the magic word says `hilrig_init` wrote a whole `Sdk` here (its `Release` store
    // follows the writes). Only shared references are made to it; the main-loop state is
    // behind an `UnsafeCell` and the ring is atomics.
    Ok(unsafe { &*p })
}

/// Run `f` on the main-loop state.
///
/// # Safety
///
/// Main-loop context: no other reference to the machine of this board is live (the caller is
/// the only `hilrig_*` call on this board outside `hilrig_rx_push`).
unsafe fn with_machine<R>(s: &Sdk, f: impl FnOnce(&mut Machine) -> R) -> R {
    // SAFETY: the caller's contract (the header's: main-loop functions are not called
    // concurrently with each other, and `hilrig_rx_push` never touches `main`); the reference
    // does not outlive `f`.
    f(unsafe { &mut *s.main.get() })
}

/// Set up the board in `b`: disarmed, stop PWM, the defaults of the Rust board (controller,
/// gains, vehicle, ±2000 °/s and ±16 g, IMU estimator, 50 ms failsafe), and the `Hello` frame
/// queued for `hilrig_tx_take`.
///
/// Call it before the receive interrupt is enabled: it is the one function that must not run
/// while `hilrig_rx_push` may. Calling it again starts the board afresh.
///
/// Returns `HILRIG_OK`, `HILRIG_ERR_NULL`, `HILRIG_ERR_MISALIGNED`, or `HILRIG_ERR_INVALID`
/// (board kind over 2, or a controller set that is empty or has bits above 3).
///
/// # Safety
///
/// `b` is null or points to writable `hilrig_board_t` storage; `info` is null or points to a
/// `hilrig_info_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_init(b: *mut hilrig_board_t, info: *const hilrig_info_t) -> i32 {
    if b.is_null() || info.is_null() {
        return HILRIG_ERR_NULL;
    }
    let p = b.cast::<Sdk>();
    if !p.is_aligned() || !info.is_aligned() {
        return HILRIG_ERR_MISALIGNED;
    }
    // SAFETY: non-null and aligned, and the caller says it points to a `hilrig_info_t`.
    let info = unsafe { *info };
    let Some((hello, controller)) = hello_from_info(&info) else {
        return HILRIG_ERR_INVALID;
    };
    // SAFETY: `p` is non-null, aligned, and points to writable storage large enough for `Sdk`
    // (compile-time check above); nothing else uses it during `hilrig_init` (the contract).
    // Fields are written in place through raw pointers, so nothing is read from the storage's
    // old contents; the magic word is published last.
    unsafe {
        addr_of_mut!((*p).magic).write(AtomicU32::new(0));
        addr_of_mut!((*p).rx).write(RxRing::new());
        addr_of_mut!((*p).main).write(UnsafeCell::new(Machine::new(hello, controller)));
        (*p).magic.store(MAGIC, Ordering::Release);
    }
    HILRIG_OK
}

/// Hand received bytes to the board. **Interrupt-safe**: the one function that may run in a
/// UART receive interrupt or DMA callback while the main loop is inside any other `hilrig_*`
/// function (except `hilrig_init`). It copies into a lock-free single-producer
/// single-consumer ring of `HILRIG_RX_CAPACITY` bytes and never blocks.
///
/// There must be one producer: call it from one interrupt (or from the main loop only), not
/// from two contexts that can preempt each other.
///
/// Returns the number of bytes taken (the first ones); the rest did not fit and are counted in
/// `hilrig_stats_t.rx_dropped_bytes`. 0 for a NULL or uninitialised board or NULL `bytes`.
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t`; `bytes` is null or points to `len` readable
/// bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_rx_push(
    b: *mut hilrig_board_t,
    bytes: *const u8,
    len: usize,
) -> usize {
    // SAFETY: the caller's contract on `b`.
    let Ok(s) = (unsafe { sdk(b) }) else {
        return 0;
    };
    if bytes.is_null() || len == 0 {
        return 0;
    }
    // SAFETY: the caller says `bytes` points to `len` readable bytes.
    let bytes = unsafe { core::slice::from_raw_parts(bytes, len) };
    s.rx.push(bytes)
}

/// Run the board: take received bytes, answer commands (`Ack`/`Nack`, `Hello` after `Ping`),
/// check the failsafe against `now_us`, and report the next event.
///
/// Main-loop context. Returns true with `*ev` filled when there is an event; call it again
/// until it returns false, then send what `hilrig_tx_take` gives. A sample event
/// (`HILRIG_EVENT_IMU`, `HILRIG_EVENT_STATE`) must be answered with `hilrig_reply` before the
/// next `hilrig_poll`; if it is not, that call answers it with the stop PWM and counts it in
/// `hilrig_stats_t.unanswered_samples`. Decoding stops at each event, so the answers leave in
/// the order of the frames they answer.
///
/// `now_us` is a monotonic board clock in microseconds (it drives the failsafe only). Call
/// `hilrig_poll` at least every millisecond or so, bytes or not, so the failsafe can trip.
/// Returns false (and does nothing) for a NULL or uninitialised board or NULL `ev`.
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t`; `ev` is null or points to writable
/// `hilrig_event_t` storage. Main-loop context (see the file's notes).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_poll(
    b: *mut hilrig_board_t,
    now_us: u64,
    ev: *mut hilrig_event_t,
) -> bool {
    // SAFETY: the caller's contract on `b`.
    let Ok(s) = (unsafe { sdk(b) }) else {
        return false;
    };
    if ev.is_null() || !ev.is_aligned() {
        return false;
    }
    // SAFETY: main-loop context, the caller's contract.
    match unsafe { with_machine(s, |m| m.poll(&s.rx, now_us)) } {
        Some(event) => {
            // SAFETY: non-null, aligned, writable (the caller's contract); `write` does not
            // read the old contents.
            unsafe { ev.write(event.to_c()) };
            true
        }
        None => false,
    }
}

/// Answer the sample event `hilrig_poll` just returned: encode its `Actuators` frame.
///
/// The SDK fills the status byte (armed, failsafe, saturated, e-stop, non-finite, truth mode,
/// controller), sends the stop PWM and zero torque while disarmed, and, if `q_est`, or while
/// armed `torque_nm` or `dhat_nm`, holds a NaN or infinity, disarms (`HILRIG_EVENT_NON_FINITE`
/// follows from the next `hilrig_poll`).
///
/// Main-loop context. Returns `HILRIG_OK`, `HILRIG_ERR_NULL`, `HILRIG_ERR_NOT_INITIALISED`,
/// `HILRIG_ERR_MISALIGNED`, or `HILRIG_ERR_NO_SAMPLE` (no sample waits for an answer: already
/// answered, or answered by `hilrig_poll`).
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t`; `r` is null or points to a `hilrig_reply_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_reply(b: *mut hilrig_board_t, r: *const hilrig_reply_t) -> i32 {
    // SAFETY: the caller's contract on `b`.
    let s = match unsafe { sdk(b) } {
        Ok(s) => s,
        Err(e) => return e,
    };
    if r.is_null() {
        return HILRIG_ERR_NULL;
    }
    if !r.is_aligned() {
        return HILRIG_ERR_MISALIGNED;
    }
    // SAFETY: non-null, aligned, and a `hilrig_reply_t` (the caller's contract).
    let reply = unsafe { *r };
    // SAFETY: main-loop context.
    match unsafe { with_machine(s, |m| m.reply(&reply)) } {
        Ok(()) => HILRIG_OK,
        Err(e) => e,
    }
}

/// Take up to `cap` bytes to write to the UART, in order; returns how many were copied to
/// `buf`. Frames wait in a buffer of `HILRIG_TX_CAPACITY` bytes; one that does not fit is
/// dropped whole and counted (`hilrig_stats_t.tx_dropped_frames`), nothing blocks. A partial
/// take is fine: the rest comes with the next call.
///
/// Main-loop context. 0 for a NULL or uninitialised board or NULL `buf`.
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t`; `buf` is null or points to `cap` writable
/// bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_tx_take(b: *mut hilrig_board_t, buf: *mut u8, cap: usize) -> usize {
    // SAFETY: the caller's contract on `b`.
    let Ok(s) = (unsafe { sdk(b) }) else {
        return 0;
    };
    if buf.is_null() || cap == 0 {
        return 0;
    }
    // SAFETY: the caller says `buf` points to `cap` writable bytes.
    let out = unsafe { core::slice::from_raw_parts_mut(buf, cap) };
    // SAFETY: main-loop context.
    unsafe { with_machine(s, |m| m.tx_take(out)) }
}

/// Whether the outputs follow the replies. False for a NULL or uninitialised board.
/// Main-loop context.
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_is_armed(b: *const hilrig_board_t) -> bool {
    // SAFETY: the caller's contract on `b`; main-loop context.
    unsafe { sdk(b) }.is_ok_and(|s| unsafe { with_machine(s, |m| m.is_armed()) })
}

/// The PWM the motors get while disarmed (the vehicle's PWM law at 0 rpm), as a fraction of
/// 65535. 0 for a NULL or uninitialised board. Main-loop context.
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_pwm_stop(b: *const hilrig_board_t) -> u16 {
    // SAFETY: the caller's contract on `b`; main-loop context.
    unsafe { sdk(b) }.map_or(0, |s| unsafe { with_machine(s, |m| m.pwm_stop()) })
}

/// What the four motor outputs should be driven to now (the last armed reply's PWM, the stop
/// PWM while disarmed), written to `pwm[0..4]`. Call it after each `hilrig_reply` and after
/// any event that disarms. Main-loop context.
///
/// Returns `HILRIG_OK` or an error code.
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t`; `pwm` is null or points to 4 writable
/// `uint16_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_outputs(b: *const hilrig_board_t, pwm: *mut u16) -> i32 {
    // SAFETY: the caller's contract on `b`.
    let s = match unsafe { sdk(b) } {
        Ok(s) => s,
        Err(e) => return e,
    };
    if pwm.is_null() {
        return HILRIG_ERR_NULL;
    }
    let out = pwm.cast::<[u16; 4]>();
    if !out.is_aligned() {
        return HILRIG_ERR_MISALIGNED;
    }
    // SAFETY: main-loop context; `out` is non-null, aligned and points to 4 writable u16.
    unsafe { out.write(with_machine(s, |m| m.pwm())) };
    HILRIG_OK
}

/// The status byte the next `Actuators` frame would carry (bit 0 armed, 1 failsafe,
/// 2 saturated, 3 e-stop latched, 4 non-finite, 5 truth mode, bits 6-7 the controller index).
/// 0 for a NULL or uninitialised board. Main-loop context.
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_status(b: *const hilrig_board_t) -> u8 {
    // SAFETY: the caller's contract on `b`; main-loop context.
    unsafe { sdk(b) }.map_or(0, |s| unsafe { with_machine(s, |m| m.status().0) })
}

/// Copy the counters to `*out`. Main-loop context.
///
/// Returns `HILRIG_OK` or an error code.
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t`; `out` is null or points to writable
/// `hilrig_stats_t` storage.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_stats(b: *const hilrig_board_t, out: *mut hilrig_stats_t) -> i32 {
    // SAFETY: the caller's contract on `b`.
    let s = match unsafe { sdk(b) } {
        Ok(s) => s,
        Err(e) => return e,
    };
    if out.is_null() {
        return HILRIG_ERR_NULL;
    }
    if !out.is_aligned() {
        return HILRIG_ERR_MISALIGNED;
    }
    // SAFETY: main-loop context; `out` is non-null, aligned and writable.
    unsafe { out.write(with_machine(s, |m| m.stats(&s.rx))) };
    HILRIG_OK
}

/// Queue a `Log` frame: `level` 0 info, 1 warn, 2 error; `text` a NUL-terminated UTF-8 string,
/// cut to `HILRIG_LOG_TEXT_MAX` bytes (at a character boundary; invalid UTF-8 ends it).
/// Main-loop context.
///
/// Returns `HILRIG_OK`, `HILRIG_ERR_INVALID` (level), `HILRIG_ERR_TX_FULL`, or another error
/// code.
///
/// # Safety
///
/// `b` is null or points to a `hilrig_board_t`; `text` is null or a NUL-terminated string
/// (at most its first `HILRIG_LOG_TEXT_MAX` bytes are read).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hilrig_log(b: *mut hilrig_board_t, level: u8, text: *const c_char) -> i32 {
    // SAFETY: the caller's contract on `b`.
    let s = match unsafe { sdk(b) } {
        Ok(s) => s,
        Err(e) => return e,
    };
    if text.is_null() {
        return HILRIG_ERR_NULL;
    }
    let level = match level {
        0 => LogLevel::Info,
        1 => LogLevel::Warn,
        2 => LogLevel::Error,
        _ => return HILRIG_ERR_INVALID,
    };
    let mut bytes = [0u8; HILRIG_LOG_TEXT_MAX];
    let mut len = 0;
    for slot in bytes.iter_mut() {
        // SAFETY: the string is NUL-terminated and we stop at the NUL, so `text + len` is
        // within it.
        let c = unsafe { *text.cast::<u8>().add(len) };
        if c == 0 {
            break;
        }
        *slot = c;
        len += 1;
    }
    let bytes = bytes.get(..len).unwrap_or(&[]);
    let text = match core::str::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => core::str::from_utf8(bytes.get(..e.valid_up_to()).unwrap_or(&[])).unwrap_or(""),
    };
    // SAFETY: main-loop context.
    if unsafe { with_machine(s, |m| m.log(level, text)) } {
        HILRIG_OK
    } else {
        HILRIG_ERR_TX_FULL
    }
}
