//! Host-side link faults: dropped and corrupted host → board frames, added delay and jitter.
//! Seeded from the trial seed on a stream of its own, so turning faults on changes nothing else.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::LinkFaults;

/// What the injector did to one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameFate {
    /// Sent as it was.
    Sent,
    /// Not sent.
    Dropped,
    /// Sent with one data byte changed.
    Corrupted,
}

/// Seeded fault injector.
pub struct FaultInjector {
    faults: LinkFaults,
    rng: ChaCha8Rng,
}

impl FaultInjector {
    /// Stream 0x11 of the trial seed: the plant uses others.
    pub fn new(faults: LinkFaults, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(0x11);
        Self { faults, rng }
    }

    /// Decide the fate of an encoded frame (delimiter last) and corrupt it in place if so.
    ///
    /// Corruption changes one COBS *data* byte to another non-zero value: the frame keeps its
    /// length and framing and differs from the original in exactly one byte after decoding, which
    /// the CRC-16 always detects. So every injected corruption is exactly one bad frame at the
    /// board, and the counts can be compared exactly.
    pub fn apply(&mut self, frame: &mut [u8]) -> FrameFate {
        if self.faults.drop_pct <= 0.0 && self.faults.corrupt_pct <= 0.0 {
            return FrameFate::Sent;
        }
        let roll: f64 = self.rng.random::<f64>() * 100.0;
        if roll < self.faults.drop_pct {
            return FrameFate::Dropped;
        }
        if roll < self.faults.drop_pct + self.faults.corrupt_pct {
            let data = cobs_data_positions(frame);
            if data.is_empty() {
                return FrameFate::Dropped;
            }
            let pos = data[self.rng.random_range(0..data.len())];
            let old = frame[pos];
            let mut new = old;
            while new == old || new == 0 {
                new = self.rng.random();
            }
            frame[pos] = new;
            return FrameFate::Corrupted;
        }
        FrameFate::Sent
    }

    /// Transport delay for one frame, µs (delay + uniform jitter).
    pub fn delay_us(&mut self) -> f64 {
        let j = if self.faults.jitter_us > 0.0 {
            self.rng.random::<f64>() * self.faults.jitter_us
        } else {
            0.0
        };
        self.faults.delay_us + j
    }
}

/// Indices of the bytes of a COBS frame that are data, not code bytes (delimiter excluded).
fn cobs_data_positions(frame: &[u8]) -> Vec<usize> {
    let body = match frame.split_last() {
        Some((0, body)) => body,
        _ => frame,
    };
    let mut out = Vec::with_capacity(body.len());
    let mut i = 0;
    while i < body.len() {
        let code = usize::from(body[i]);
        if code == 0 {
            break;
        }
        out.extend((i + 1)..(i + code).min(body.len()));
        i += code;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{Decoder, HostFrame, Imu, Outcome, encode};

    #[test]
    fn every_corruption_is_exactly_one_crc_error() {
        let mut inj = FaultInjector::new(
            LinkFaults {
                corrupt_pct: 100.0,
                ..LinkFaults::default()
            },
            7,
        );
        let mut dec = Decoder::<HostFrame>::new();
        for k in 0..2000u16 {
            let f = HostFrame::Imu(Imu {
                seq: k,
                t_us: u32::from(k) * 1000,
                gyro: [k as i16, 0, -1],
                accel: [0, 0, 2048],
            });
            let mut buf = [0u8; protocol::MAX_WIRE];
            let n = encode(&f, &mut buf).unwrap();
            assert_eq!(inj.apply(&mut buf[..n]), FrameFate::Corrupted);
            for &b in &buf[..n] {
                assert!(
                    !matches!(dec.push(b), Outcome::Frame(_)),
                    "a corrupted frame decoded"
                );
            }
        }
        assert_eq!(dec.stats().crc_errors + dec.stats().cobs_errors, 2000);
        assert_eq!(dec.stats().bad_frames(), 2000);
    }

    #[test]
    fn drop_rate_matches_the_setting() {
        let mut inj = FaultInjector::new(
            LinkFaults {
                drop_pct: 10.0,
                ..LinkFaults::default()
            },
            3,
        );
        let mut buf = [1u8, 2, 3, 0];
        let dropped = (0..10_000)
            .filter(|_| inj.apply(&mut buf) == FrameFate::Dropped)
            .count();
        assert!((900..1100).contains(&dropped), "{dropped}");
    }
}
