//! Arbitrary bytes into both decoders.
//!
//! Checks: no panic; every delimiter-ended non-empty run gives exactly one `Frame` or `Error`
//! outcome and is counted exactly once; after every byte, every byte pushed is in exactly one
//! of the `ByteStats` counters, the one the stream says (see `ByteStats` for the rules); every
//! decoded frame re-encodes to bytes that decode to the same frame (compared as re-encoded bytes,
//! so NaN payloads count too).
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocol::{
    BoardFrame, ByteStats, DecodeError, Decoder, HostFrame, MAX_WIRE, Outcome, WireFrame, encode,
};

fuzz_target!(|data: &[u8]| {
    check::<HostFrame>(data);
    check::<BoardFrame>(data);
});

fn check<F: WireFrame + core::fmt::Debug>(data: &[u8]) {
    let mut decoder = Decoder::<F>::new();
    let (mut good, mut bad, mut runs, mut run_len) = (0u32, 0u32, 0u32, 0usize);
    let mut want = ByteStats::default();
    for (i, &b) in data.iter().enumerate() {
        let outcome = decoder.push(b);
        if b != 0 {
            run_len += 1;
            // The byte that does not fit proves the run oversize: MAX_WIRE bytes are corrupt,
            // the rest of the run is skipped.
            if run_len == MAX_WIRE {
                want.corrupt += MAX_WIRE as u64;
            } else if run_len > MAX_WIRE {
                want.resync += 1;
            }
            assert!(
                matches!(outcome, Outcome::Pending),
                "{outcome:?} without a delimiter"
            );
        } else {
            runs += u32::from(run_len > 0);
            let framed = run_len as u64 + 1;
            match &outcome {
                Outcome::Pending => {
                    assert_eq!(run_len, 0, "a run of {run_len} bytes ended with no outcome");
                    want.resync += 1;
                }
                Outcome::Frame(f) => {
                    good += 1;
                    want.decoded += framed;
                    re_encode(f);
                }
                Outcome::Error(DecodeError::Oversize) => {
                    bad += 1;
                    assert!(
                        run_len >= MAX_WIRE,
                        "a run of {run_len} bytes is not oversize"
                    );
                    want.resync += 1;
                }
                Outcome::Error(_) => {
                    bad += 1;
                    want.corrupt += framed;
                }
            }
            run_len = 0;
        }
        want.pending = if run_len < MAX_WIRE {
            run_len as u64
        } else {
            0
        };
        let got = decoder.byte_stats();
        assert_eq!(
            got.total(),
            i as u64 + 1,
            "bytes lost or counted twice: {got:?}"
        );
        assert_eq!(got, want, "bytes under the wrong counter");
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
