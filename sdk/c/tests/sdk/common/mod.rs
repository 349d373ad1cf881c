//! A board behind the C interface, driven from Rust.
#![allow(dead_code)]

use hilrig::*;
use protocol::{BoardFrame, Decoder, HostFrame, MAX_WIRE, encode};

pub const INFO: hilrig_info_t = hilrig_info_t {
    board_kind: 0,
    firmware_version: [1, 2, 3],
    build_hash: 0xdead_beef,
    controllers: 0b111,
};

/// Heap storage for one board (the C side would make it `static`).
pub struct CBoard {
    storage: Box<hilrig_board_t>,
}

impl CBoard {
    pub fn new(info: &hilrig_info_t) -> Self {
        let mut storage = Box::new(hilrig_board_t {
            opaque: [0; HILRIG_BOARD_WORDS],
        });
        // SAFETY: both pointers are to live, aligned values.
        let rc = unsafe { hilrig_init(&mut *storage, info) };
        assert_eq!(rc, HILRIG_OK);
        Self { storage }
    }

    pub fn ptr(&mut self) -> *mut hilrig_board_t {
        &mut *self.storage
    }

    /// Push all of `bytes` (the test's ring never overflows: it polls in between).
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        // SAFETY: live board, `bytes` is a live slice.
        unsafe { hilrig_rx_push(self.ptr(), bytes.as_ptr(), bytes.len()) }
    }

    pub fn poll(&mut self, now_us: u64) -> Option<hilrig_event_t> {
        let mut ev = std::mem::MaybeUninit::<hilrig_event_t>::uninit();
        // SAFETY: live board; `ev` is writable.
        let got = unsafe { hilrig_poll(self.ptr(), now_us, ev.as_mut_ptr()) };
        // SAFETY: `hilrig_poll` wrote `ev` when it returned true.
        got.then(|| unsafe { ev.assume_init() })
    }

    pub fn reply(&mut self, r: &hilrig_reply_t) -> i32 {
        // SAFETY: live board and reply.
        unsafe { hilrig_reply(self.ptr(), r) }
    }

    /// Everything waiting to be sent.
    pub fn take_bytes(&mut self) -> Vec<u8> {
        let mut out = Vec::new();
        let mut buf = [0u8; 37];
        loop {
            // SAFETY: live board; `buf` is writable for its length.
            let n = unsafe { hilrig_tx_take(self.ptr(), buf.as_mut_ptr(), buf.len()) };
            if n == 0 {
                return out;
            }
            out.extend_from_slice(&buf[..n]);
        }
    }

    pub fn take(&mut self) -> Vec<BoardFrame> {
        decode_all(&self.take_bytes())
    }

    pub fn stats(&mut self) -> hilrig_stats_t {
        let mut s = hilrig_stats_t::default();
        // SAFETY: live board and output.
        assert_eq!(unsafe { hilrig_stats(self.ptr(), &mut s) }, HILRIG_OK);
        s
    }

    pub fn is_armed(&mut self) -> bool {
        // SAFETY: live board.
        unsafe { hilrig_is_armed(self.ptr()) }
    }

    pub fn pwm_stop(&mut self) -> u16 {
        // SAFETY: live board.
        unsafe { hilrig_pwm_stop(self.ptr()) }
    }

    pub fn status(&mut self) -> u8 {
        // SAFETY: live board.
        unsafe { hilrig_status(self.ptr()) }
    }

    pub fn outputs(&mut self) -> [u16; 4] {
        let mut pwm = [0u16; 4];
        // SAFETY: live board, four writable u16.
        assert_eq!(
            unsafe { hilrig_outputs(self.ptr(), pwm.as_mut_ptr()) },
            HILRIG_OK
        );
        pwm
    }
}

/// Frames in `bytes`; every one must be intact.
pub fn decode_all(bytes: &[u8]) -> Vec<BoardFrame> {
    let mut frames = Vec::new();
    Decoder::<BoardFrame>::new().feed(bytes, |f| frames.push(f.expect("a bad frame")));
    frames
}

pub fn wire(frame: &HostFrame) -> Vec<u8> {
    let mut buf = [0u8; MAX_WIRE];
    let n = encode(frame, &mut buf).expect("encodes");
    buf[..n].to_vec()
}
