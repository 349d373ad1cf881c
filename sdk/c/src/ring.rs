//! The receive ring: one producer (the UART interrupt or DMA callback) and one consumer (the main
//! loop), lock-free.
//!
//! Both indices run free and wrap at `usize::MAX`; the slot of index `i` is `i % RX_CAPACITY`
//! (a power of two, so the wrap of the index does not move the slot). The producer alone writes
//! `head` and the byte slots in `[head, tail + RX_CAPACITY)`; the consumer alone writes `tail`.
//! The producer's `Release` store of `head` publishes the bytes it wrote before it, and the
//! consumer's `Release` store of `tail` hands the slots it has read back. The slots are
//! `AtomicU8` with relaxed accesses: plain byte loads and stores on a Cortex-M, and no `unsafe`
//! here. Only loads and stores are used (no read-modify-write), so the ring also works on cores
//! without atomic RMW instructions.

use core::sync::atomic::{AtomicU8, AtomicU32, AtomicUsize, Ordering};

use crate::types::HILRIG_RX_CAPACITY as RX_CAPACITY;

const _: () = assert!(RX_CAPACITY.is_power_of_two());

pub struct RxRing {
    head: AtomicUsize,
    tail: AtomicUsize,
    /// Bytes refused because the ring was full (written by the producer only).
    dropped: AtomicU32,
    slots: [AtomicU8; RX_CAPACITY],
}

impl RxRing {
    pub const fn new() -> Self {
        Self {
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
            dropped: AtomicU32::new(0),
            slots: [const { AtomicU8::new(0) }; RX_CAPACITY],
        }
    }

    fn slot(&self, index: usize) -> Option<&AtomicU8> {
        self.slots.get(index % RX_CAPACITY)
    }

    /// Producer side: store as many of `bytes` as fit; the rest are counted as dropped.
    /// Returns the number stored.
    pub fn push(&self, bytes: &[u8]) -> usize {
        let head = self.head.load(Ordering::Relaxed);
        let tail = self.tail.load(Ordering::Acquire);
        let used = head.wrapping_sub(tail);
        let free = RX_CAPACITY.saturating_sub(used);
        let n = bytes.len().min(free);
        let mut index = head;
        for &b in bytes.iter().take(n) {
            if let Some(slot) = self.slot(index) {
                slot.store(b, Ordering::Relaxed);
            }
            index = index.wrapping_add(1);
        }
        self.head.store(index, Ordering::Release);
        let refused = bytes.len().saturating_sub(n);
        if refused > 0 {
            let refused = u32::try_from(refused).unwrap_or(u32::MAX);
            let before = self.dropped.load(Ordering::Relaxed);
            self.dropped
                .store(before.wrapping_add(refused), Ordering::Relaxed);
        }
        n
    }

    /// Consumer side: hand bytes to `f` in order until it returns `false` (that byte counts as
    /// taken) or the ring is empty.
    pub fn drain(&self, mut f: impl FnMut(u8) -> bool) {
        let head = self.head.load(Ordering::Acquire);
        let mut tail = self.tail.load(Ordering::Relaxed);
        while tail != head {
            let byte = self.slot(tail).map_or(0, |s| s.load(Ordering::Relaxed));
            tail = tail.wrapping_add(1);
            if !f(byte) {
                break;
            }
        }
        self.tail.store(tail, Ordering::Release);
    }

    /// Whether the consumer has taken every byte stored so far.
    pub fn is_empty(&self) -> bool {
        self.head.load(Ordering::Acquire) == self.tail.load(Ordering::Relaxed)
    }

    /// Bytes refused so far (wrapping).
    pub fn dropped(&self) -> u32 {
        self.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
#[allow(clippy::indexing_slicing, clippy::unwrap_used, clippy::panic)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;
    use std::vec::Vec;

    use super::*;

    #[test]
    fn full_ring_refuses_and_counts() {
        let ring = RxRing::new();
        let data: Vec<u8> = (0..RX_CAPACITY + 10).map(|i| i as u8).collect();
        assert_eq!(ring.push(&data), RX_CAPACITY);
        assert_eq!(ring.dropped(), 10);
        let mut got = Vec::new();
        ring.drain(|b| {
            got.push(b);
            got.len() < 3
        });
        assert_eq!(got, [0, 1, 2]);
        assert_eq!(ring.push(&[7, 8, 9, 10]), 3);
        assert_eq!(ring.dropped(), 11);
        got.clear();
        ring.drain(|b| {
            got.push(b);
            true
        });
        assert!(ring.is_empty());
        assert_eq!(got.len(), RX_CAPACITY);
        assert_eq!(&got[..2], &[3, 4]);
        assert_eq!(&got[RX_CAPACITY - 3..], &[7, 8, 9]);
    }

    /// A producer thread pushes chunks of a numbered stream as fast as it can; a consumer thread
    /// drains. What arrives is exactly the accepted prefixes of the chunks, in order, and the
    /// refused bytes are exactly the dropped count.
    #[test]
    fn producer_and_consumer_threads_lose_nothing_uncounted() {
        const TOTAL: usize = 2_000_000;
        let ring = Arc::new(RxRing::new());
        let done = Arc::new(AtomicBool::new(false));
        let consumer = {
            let ring = Arc::clone(&ring);
            let done = Arc::clone(&done);
            std::thread::spawn(move || {
                let mut got = Vec::with_capacity(TOTAL);
                loop {
                    let finished = done.load(Ordering::Acquire);
                    ring.drain(|b| {
                        got.push(b);
                        true
                    });
                    if finished && ring.is_empty() {
                        break got;
                    }
                }
            })
        };
        let byte = |i: usize| (i.wrapping_mul(131) % 251) as u8;
        let mut accepted = Vec::with_capacity(TOTAL);
        let mut i = 0;
        let mut chunk = 1;
        let mut refused = 0usize;
        while i < TOTAL {
            let n = chunk.min(TOTAL - i);
            let bytes: Vec<u8> = (i..i + n).map(byte).collect();
            let took = ring.push(&bytes);
            accepted.extend_from_slice(&bytes[..took]);
            refused += n - took;
            i += n;
            chunk = chunk % 97 + 1;
            if i % 4096 < 64 {
                std::thread::yield_now();
            }
        }
        done.store(true, Ordering::Release);
        let got = consumer.join().unwrap();
        assert_eq!(ring.dropped() as usize, refused);
        assert_eq!(got.len() + refused, TOTAL);
        assert!(got == accepted, "bytes arrived out of order or altered");
    }
}
