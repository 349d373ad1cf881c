//! Arbitrary bytes into both decoders.
//!
//! Checks: no panic; every delimiter-ended non-empty run gives exactly one `Frame` or `Error`
//! outcome and is counted exactly once; every decoded frame re-encodes to bytes that decode to
//! the same frame (compared as re-encoded bytes, so NaN payloads count too).
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocol::{BoardFrame, Decoder, HostFrame, MAX_WIRE, Outcome, WireFrame, encode};

fuzz_target!(|data: &[u8]| {
    check::<HostFrame>(data);
    check::<BoardFrame>(data);
});

fn check<F: WireFrame + core::fmt::Debug>(data: &[u8]) {
    let mut decoder = Decoder::<F>::new();
    let (mut good, mut bad, mut runs, mut run_len) = (0u32, 0u32, 0u32, 0usize);
    for &b in data {
        match decoder.push(b) {
            Outcome::Pending => {}
            Outcome::Frame(f) => {
                good += 1;
                re_encode(&f);
            }
            Outcome::Error(_) => bad += 1,
        }
        if b == 0 {
            runs += u32::from(run_len > 0);
            run_len = 0;
        } else {
            run_len += 1;
        }
    }
    let stats = decoder.stats();
    assert_eq!(good + bad, runs, "one outcome per delimiter-ended run");
    assert_eq!(stats.frames_ok, good);
    assert_eq!(stats.bad_frames(), bad);
}

fn re_encode<F: WireFrame + core::fmt::Debug>(frame: &F) {
    let mut first = [0u8; MAX_WIRE];
    let n = encode(frame, &mut first).expect("a decoded frame encodes");
    let mut decoder = Decoder::<F>::new();
    let mut again = None;
    for &b in &first[..n] {
        match decoder.push(b) {
            Outcome::Pending => {}
            Outcome::Frame(f) => again = Some(f),
            Outcome::Error(e) => panic!("{frame:?} re-encoded does not decode: {e}"),
        }
    }
    let again = again.expect("the delimiter ends the frame");
    let mut second = [0u8; MAX_WIRE];
    let m = encode(&again, &mut second).expect("encodes");
    assert_eq!(first[..n], second[..m], "{frame:?} came back as {again:?}");
}
