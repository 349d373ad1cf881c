//! Single-producer single-consumer byte ring: the USART1 interrupt pushes, the main loop pops.

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicU32, AtomicUsize, Ordering};

/// Capacity in bytes, a power of two. 256 holds eleven `Imu` frames: the main loop would have to
/// stall for ~2.8 ms at 921600 baud before a byte is lost.
const CAPACITY: usize = 256;

/// The ring. `head` is written only by the producer, `tail` only by the consumer.
pub struct Ring {
    buf: UnsafeCell<[u8; CAPACITY]>,
    head: AtomicUsize,
    tail: AtomicUsize,
    dropped: AtomicU32,
}

// SAFETY: each slot is written by the producer before `head` is published (Release) and read by
// the consumer only after it sees that `head` (Acquire); a slot is rewritten only after the
// consumer has published the `tail` that frees it.
unsafe impl Sync for Ring {}

impl Ring {
    /// An empty ring.
    pub const fn new() -> Self {
        Self {
            buf: UnsafeCell::new([0; CAPACITY]),
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
            dropped: AtomicU32::new(0),
        }
    }

    /// Producer side (one interrupt handler only). A byte that finds the ring full is dropped
    /// and counted: the frame it belonged to then fails its CRC and the decoder resynchronises.
    pub fn push(&self, byte: u8) {
        let head = self.head.load(Ordering::Relaxed);
        let tail = self.tail.load(Ordering::Acquire);
        if head.wrapping_sub(tail) >= CAPACITY {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        // SAFETY: the slot at `head` is free (checked above) and only this producer writes it.
        unsafe { (*self.buf.get())[head % CAPACITY] = byte };
        self.head.store(head.wrapping_add(1), Ordering::Release);
    }

    /// Consumer side (the main loop only).
    pub fn pop(&self) -> Option<u8> {
        let tail = self.tail.load(Ordering::Relaxed);
        let head = self.head.load(Ordering::Acquire);
        if head == tail {
            return None;
        }
        // SAFETY: the producer published this slot with the `head` we just read, and does not
        // touch it again until we advance `tail` past it.
        let byte = unsafe { (*self.buf.get())[tail % CAPACITY] };
        self.tail.store(tail.wrapping_add(1), Ordering::Release);
        Some(byte)
    }

    /// Whether nothing is waiting.
    pub fn is_empty(&self) -> bool {
        self.head.load(Ordering::Acquire) == self.tail.load(Ordering::Relaxed)
    }

    /// Bytes lost to a full ring since boot.
    #[allow(dead_code)] // read from a debugger; no frame carries it yet
    pub fn dropped(&self) -> u32 {
        self.dropped.load(Ordering::Relaxed)
    }
}
