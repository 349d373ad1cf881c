//! The decoder on a bad link: random bytes, truncated, bit-flipped and merged frames, oversize
//! runs, frames from another version, unknown kinds and malformed bodies with valid CRCs.
//!
//! It must never panic, must report every delimiter-ended run exactly once under the right
//! counter, and must recover every good frame that follows a bad one.

use crate::common::model::{self, MAX_RUN};
use crate::common::strategies::{board_frame, host_frame};
use crate::common::{decode_all, hand_frame, wire};
use proptest::prelude::*;
use protocol::*;

/// Decode `stream` and check outcomes and counters against the reference model.
fn check_against_model<F>(stream: &[u8]) -> Vec<Result<F, DecodeError>>
where
    F: WireFrame + std::fmt::Debug,
{
    let mut decoder = Decoder::<F>::new();
    let got = decode_all(&mut decoder, stream);
    let want = model::predict::<F>(stream);
    // Debug, not ==: both sides parsed the same bytes, and a NaN would defeat `==`.
    assert_eq!(format!("{got:?}"), format!("{want:?}"));
    assert_eq!(got.len(), model::ended_runs(stream));
    assert_eq!(*decoder.stats(), model::tally(&got));
    got
}

/// How one piece of a test stream is damaged.
#[derive(Debug, Clone)]
enum Damage {
    None,
    /// Keep this many bytes of the frame, then a delimiter.
    Truncate(usize),
    /// Flip these bit positions of the encoded frame (delimiter included: flipping it merges the
    /// frame with the next).
    Flip(Vec<usize>),
    /// Random bytes, then a delimiter.
    Garbage(Vec<u8>),
    /// A run of non-zero bytes longer than any frame, then a delimiter.
    Oversize(usize),
    /// Extra delimiters.
    Delimiters(usize),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        3 => Just(Damage::None),
        1 => (1usize..40).prop_map(Damage::Truncate),
        2 => prop::collection::vec(0usize..8 * MAX_WIRE, 1..4).prop_map(Damage::Flip),
        1 => prop::collection::vec(any::<u8>(), 0..120).prop_map(Damage::Garbage),
        1 => (MAX_RUN + 1..3 * MAX_WIRE).prop_map(Damage::Oversize),
        1 => (1usize..4).prop_map(Damage::Delimiters),
    ]
}

/// Build a stream from frames and damage; return it with the frames that must come out intact:
/// every undamaged frame that starts right after a delimiter.
fn build<F: WireFrame + Clone>(pieces: &[(F, Damage)]) -> (Vec<u8>, Vec<Vec<u8>>) {
    let mut stream = Vec::new();
    let mut intact = Vec::new();
    for (frame, dmg) in pieces {
        let bytes = wire(frame);
        let after_delimiter = stream.last().is_none_or(|&b| b == 0);
        match dmg {
            Damage::None => {
                if after_delimiter {
                    intact.push(bytes.clone());
                }
                stream.extend_from_slice(&bytes);
            }
            Damage::Truncate(keep) => {
                stream.extend_from_slice(&bytes[..(*keep).min(bytes.len() - 1)]);
                stream.push(0);
            }
            Damage::Flip(bits) => {
                let mut b = bytes;
                for &bit in bits {
                    let i = (bit / 8) % b.len();
                    b[i] ^= 1 << (bit % 8);
                }
                stream.extend_from_slice(&b);
            }
            Damage::Garbage(g) => {
                stream.extend_from_slice(g);
                stream.push(0);
            }
            Damage::Oversize(n) => {
                stream.extend((0..*n).map(|i| (i % 255) as u8 + 1));
                stream.push(0);
            }
            Damage::Delimiters(n) => {
                stream.extend(std::iter::repeat_n(0, *n));
                if after_delimiter {
                    intact.push(bytes.clone());
                }
                stream.extend_from_slice(&bytes);
            }
        }
    }
    (stream, intact)
}

/// The intact frames appear, in order, among the good frames decoded.
fn assert_recovered<F: WireFrame>(got: &[Result<F, DecodeError>], intact: &[Vec<u8>]) {
    let good: Vec<Vec<u8>> = got
        .iter()
        .filter_map(|r| r.as_ref().ok())
        .map(wire)
        .collect();
    let mut rest = good.iter();
    for want in intact {
        assert!(
            rest.any(|g| g == want),
            "good frame {want:02x?} lost; decoded {good:02x?}"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic_and_are_all_counted(
        bytes in prop::collection::vec(
            prop_oneof![1 => Just(0u8), 12 => any::<u8>()], 0..600),
    ) {
        check_against_model::<HostFrame>(&bytes);
        check_against_model::<BoardFrame>(&bytes);
    }

    #[test]
    fn sparse_delimiters_give_oversize_runs(bytes in prop::collection::vec(any::<u8>(), 0..2000)) {
        check_against_model::<HostFrame>(&bytes);
    }

    #[test]
    fn damaged_host_streams(pieces in prop::collection::vec((host_frame(), damage()), 1..12)) {
        let (stream, intact) = build(&pieces);
        let got = check_against_model::<HostFrame>(&stream);
        assert_recovered(&got, &intact);
    }

    #[test]
    fn damaged_board_streams(pieces in prop::collection::vec((board_frame(), damage()), 1..12)) {
        let (stream, intact) = build(&pieces);
        let got = check_against_model::<BoardFrame>(&stream);
        assert_recovered(&got, &intact);
    }

    /// A frame cut short is one bad frame, and the next frame is good.
    #[test]
    fn truncated_frame_then_good_frame(frame in host_frame(), next in host_frame(), keep in 1usize..70) {
        let bytes = wire(&frame);
        let keep = keep.min(bytes.len() - 2);
        let mut stream = bytes[..keep].to_vec();
        stream.push(0);
        stream.extend_from_slice(&wire(&next));
        let got = check_against_model::<HostFrame>(&stream);
        prop_assert_eq!(got.len(), 2);
        prop_assert_eq!(wire(got[1].as_ref().expect("next frame decodes")), wire(&next));
    }
}

fn stats_after<F: WireFrame>(stream: &[u8]) -> (Vec<Result<F, DecodeError>>, LinkStats) {
    let mut decoder = Decoder::<F>::new();
    let got = decode_all(&mut decoder, stream);
    (got, *decoder.stats())
}

fn imu() -> HostFrame {
    HostFrame::Imu(Imu {
        seq: 7,
        t_us: 1000,
        gyro: [1, -2, 3],
        accel: [0, 0, 2048],
    })
}

const IMU_BODY: [u8; 18] = [
    0x07, 0x00, 0xe8, 0x03, 0x00, 0x00, 0x01, 0x00, 0xfe, 0xff, 0x03, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x08,
];

#[test]
fn hand_frame_matches_the_encoder() {
    assert_eq!(hand_frame(0x21, &IMU_BODY), wire(&imu()));
}

#[test]
fn back_to_back_delimiters_are_not_counted() {
    let mut stream = vec![0, 0, 0];
    stream.extend(wire(&imu()));
    stream.extend([0, 0]);
    stream.extend(wire(&imu()));
    stream.push(0);
    let (got, stats) = stats_after::<HostFrame>(&stream);
    assert_eq!(got, vec![Ok(imu()), Ok(imu())]);
    assert_eq!(
        stats,
        LinkStats {
            frames_ok: 2,
            ..LinkStats::default()
        }
    );
}

#[test]
fn oversize_run_is_one_error_and_the_next_frame_is_good() {
    for run in [MAX_RUN + 1, MAX_RUN + 2, 1000] {
        let mut stream = vec![0x55; run];
        stream.push(0);
        stream.extend(wire(&imu()));
        let (got, stats) = stats_after::<HostFrame>(&stream);
        assert_eq!(
            got,
            vec![Err(DecodeError::Oversize), Ok(imu())],
            "run {run}"
        );
        assert_eq!(
            stats,
            LinkStats {
                frames_ok: 1,
                oversize: 1,
                ..LinkStats::default()
            }
        );
    }
}

#[test]
fn longest_run_kept_is_max_wire_minus_the_delimiter() {
    // MAX_RUN bytes are decoded (here: valid COBS, wrong CRC), one more is oversize.
    let mut stream = vec![0x01; MAX_RUN];
    stream.push(0);
    let (got, _) = stats_after::<HostFrame>(&stream);
    assert!(
        matches!(got.as_slice(), [Err(DecodeError::Crc { .. })]),
        "{got:?}"
    );
    let mut stream = vec![0x01; MAX_RUN + 1];
    stream.push(0);
    let (got, _) = stats_after::<HostFrame>(&stream);
    assert_eq!(got, vec![Err(DecodeError::Oversize)]);
}

#[test]
fn other_versions_are_counted_as_version_mismatch() {
    for version in (0..8u8).filter(|&v| v != FRAME_VERSION) {
        let mut stream = hand_frame((version << 5) | kind::IMU, &IMU_BODY);
        stream.extend(wire(&imu()));
        let (got, stats) = stats_after::<HostFrame>(&stream);
        assert_eq!(
            got,
            vec![
                Err(DecodeError::VersionMismatch { received: version }),
                Ok(imu())
            ]
        );
        assert_eq!(
            stats,
            LinkStats {
                frames_ok: 1,
                version_mismatch: 1,
                ..LinkStats::default()
            }
        );
    }
}

#[test]
fn unknown_kinds_with_valid_crc_are_counted() {
    let v = FRAME_VERSION << 5;
    let board_kinds = [
        kind::ACTUATORS,
        kind::ACK,
        kind::NACK,
        kind::HELLO,
        kind::LOG,
        kind::CONTROLLER,
        kind::PARAM,
    ];
    let host_kinds = [kind::IMU, kind::STATE, kind::COMMAND];
    for k in 0..0x20u8 {
        let mut stream = hand_frame(v | k, &IMU_BODY);
        stream.extend(wire(&imu()));
        let (got, stats) = stats_after::<HostFrame>(&stream);
        if host_kinds.contains(&k) {
            assert_ne!(got[0], Err(DecodeError::UnknownKind(k)));
        } else {
            // Board kinds too: a host frame decoder must not take a board's frame.
            assert_eq!(got, vec![Err(DecodeError::UnknownKind(k)), Ok(imu())]);
            assert_eq!(
                stats,
                LinkStats {
                    frames_ok: 1,
                    unknown_kind: 1,
                    ..LinkStats::default()
                }
            );
        }
        let (got, stats) = stats_after::<BoardFrame>(&hand_frame(v | k, &[0x2a]));
        if board_kinds.contains(&k) {
            assert_ne!(got[0], Err(DecodeError::UnknownKind(k)));
        } else {
            assert_eq!(got, vec![Err(DecodeError::UnknownKind(k))]);
            assert_eq!(stats.unknown_kind, 1);
            assert_eq!(stats.bad_frames(), 1);
        }
    }
}

fn assert_malformed<F: WireFrame + std::fmt::Debug + PartialEq>(header: u8, body: &[u8]) {
    let (got, stats) = stats_after::<F>(&hand_frame(header, body));
    assert_eq!(got, vec![Err(DecodeError::Malformed)], "body {body:02x?}");
    assert_eq!(
        stats,
        LinkStats {
            malformed: 1,
            ..LinkStats::default()
        }
    );
}

#[test]
fn malformed_bodies_with_valid_crc_are_counted() {
    let v = FRAME_VERSION << 5;
    // Imu: one byte short, one byte long, empty.
    assert_malformed::<HostFrame>(v | kind::IMU, &IMU_BODY[..17]);
    let mut long = IMU_BODY.to_vec();
    long.push(0);
    assert_malformed::<HostFrame>(v | kind::IMU, &long);
    assert_malformed::<HostFrame>(v | kind::IMU, &[]);
    // State: a float cut in half.
    assert_malformed::<HostFrame>(v | kind::STATE, &[0; 32]);
    // Command: variant 16 does not exist; SelectController(4) neither; id varint never ends;
    // SetParam's value cut short.
    assert_malformed::<HostFrame>(v | kind::COMMAND, &[0x2a, 16]);
    assert_malformed::<HostFrame>(v | kind::COMMAND, &[0x2a, 15, 0, 0, 0]);
    assert_malformed::<HostFrame>(v | kind::COMMAND, &[0x2a, 6, 4]);
    assert_malformed::<HostFrame>(v | kind::COMMAND, &[0xff, 0xff, 0xff, 0xff]);
    // Arm with a trailing byte.
    assert_malformed::<HostFrame>(v | kind::COMMAND, &[0x2a, 1, 0]);
    // Actuators one byte short.
    assert_malformed::<BoardFrame>(v | kind::ACTUATORS, &[0x11; 42]);
    // Nack: ParamId 23 does not exist, nor reason 6.
    assert_malformed::<BoardFrame>(v | kind::NACK, &[0x2b, 0, 23]);
    assert_malformed::<BoardFrame>(v | kind::NACK, &[0x2b, 6, 0]);
    // Controller: a name longer than NAME_MAX.
    let mut long_name = vec![17];
    long_name.extend([b'a'; 17]);
    long_name.push(2);
    assert_malformed::<BoardFrame>(v | kind::CONTROLLER, &long_name);
    // Hello: BoardKind 3 does not exist.
    assert_malformed::<BoardFrame>(v | kind::HELLO, &[1, 0, 1, 0, 0, 3, 7]);
    // Log: invalid UTF-8; text longer than LOG_TEXT_MAX; length past the end.
    assert_malformed::<BoardFrame>(v | kind::LOG, &[1, 2, 0xc3, 0x28]);
    let mut long_text = vec![1, (LOG_TEXT_MAX + 1) as u8];
    long_text.extend(std::iter::repeat_n(b'x', LOG_TEXT_MAX + 1));
    assert_malformed::<BoardFrame>(v | kind::LOG, &long_text);
    assert_malformed::<BoardFrame>(v | kind::LOG, &[1, 8, b'x']);
}

#[test]
fn a_frame_merged_with_the_next_is_one_error_and_both_are_lost() {
    // The delimiter between two frames lost: one run, valid COBS, wrong CRC.
    let mut stream = wire(&imu());
    stream.pop();
    stream.extend(wire(&imu()));
    stream.extend(wire(&imu()));
    let (got, stats) = stats_after::<HostFrame>(&stream);
    assert!(matches!(got[0], Err(DecodeError::Crc { .. })), "{got:?}");
    assert_eq!(got[1..], [Ok(imu())]);
    assert_eq!(
        (stats.crc_errors, stats.frames_ok, stats.bad_frames()),
        (1, 1, 1)
    );
}

#[test]
fn runs_too_short_for_header_and_crc_are_cobs_errors() {
    for run in [
        &[0x01][..],
        &[0x02, 0x21],
        &[0x03, 0x21, 0x55],
        &[0x05, 0x21],
    ] {
        let mut stream = run.to_vec();
        stream.push(0);
        let (got, stats) = stats_after::<HostFrame>(&stream);
        assert_eq!(got, vec![Err(DecodeError::Cobs)], "{run:02x?}");
        assert_eq!(stats.cobs_errors, 1);
        assert_eq!(stats.bad_frames(), 1);
    }
}

/// The guarantee codec.rs gives for choosing CRC-16: every 1-, 2- and 3-bit error in header, body
/// or CRC of an `Imu` frame is caught (checked exhaustively), and every 1- and 2-bit error of an
/// `Actuators` frame.
#[test]
fn crc_catches_every_error_of_up_to_three_bits() {
    fn raw_of(frame_wire: &[u8]) -> Vec<u8> {
        model::cobs_decode(&frame_wire[..frame_wire.len() - 1]).expect("valid COBS")
    }
    fn crc_ok(raw: &[u8]) -> bool {
        let (data, crc) = raw.split_at(raw.len() - 2);
        crc16(data).to_le_bytes() == crc
    }
    let flip = |raw: &mut [u8], bit: usize| raw[bit / 8] ^= 1 << (bit % 8);

    let imu_raw = raw_of(&wire(&imu()));
    assert!(crc_ok(&imu_raw));
    let n = imu_raw.len() * 8;
    let mut raw = imu_raw.clone();
    for a in 0..n {
        flip(&mut raw, a);
        assert!(!crc_ok(&raw));
        for b in a + 1..n {
            flip(&mut raw, b);
            assert!(!crc_ok(&raw));
            for c in b + 1..n {
                flip(&mut raw, c);
                assert!(!crc_ok(&raw), "bits {a} {b} {c}");
                flip(&mut raw, c);
            }
            flip(&mut raw, b);
        }
        flip(&mut raw, a);
    }

    let act = BoardFrame::Actuators(Actuators {
        seq: 7,
        pwm: [32768; 4],
        status: Status::new(Status::ARMED, ControllerKind::Clf),
        torque_nm: [0.01, -0.02, 0.0],
        dhat_nm: [0.0; 3],
        q_est: QuatVec([0, 0, 0]),
        cycles: 1234,
    });
    let mut raw = raw_of(&wire(&act));
    let n = raw.len() * 8;
    for a in 0..n {
        flip(&mut raw, a);
        for b in a + 1..n {
            flip(&mut raw, b);
            assert!(!crc_ok(&raw), "bits {a} {b}");
            flip(&mut raw, b);
        }
        // And the decoder says so: the damaged frame, re-stuffed, is a CRC error.
        let mut stream = model::cobs_encode(&raw);
        stream.push(0);
        let (got, _) = stats_after::<BoardFrame>(&stream);
        assert!(
            matches!(got.as_slice(), [Err(DecodeError::Crc { .. })]),
            "bit {a}"
        );
        flip(&mut raw, a);
    }
}

/// The byte counters, one case per rule of `ByteStats` (the fuzz campaign checks them on 10⁷
/// frames; this pins the rules with numbers).
#[test]
fn byte_counters_follow_their_definitions() {
    let mut decoder = Decoder::<HostFrame>::new();
    let counters = |d: &Decoder<HostFrame>| {
        let b = d.byte_stats();
        (b.decoded, b.corrupt, b.resync, b.pending)
    };
    let good = wire(&imu());
    assert_eq!(good.len(), 23);

    // A good frame, delimiter included.
    decode_all(&mut decoder, &good);
    assert_eq!(counters(&decoder), (23, 0, 0, 0));
    // Delimiters that end no frame.
    decode_all(&mut decoder, &[0, 0, 0]);
    assert_eq!(counters(&decoder), (23, 0, 3, 0));
    // A partial frame is pending until its delimiter, then the whole run is corrupt.
    decode_all(&mut decoder, &good[..10]);
    assert_eq!(counters(&decoder), (23, 0, 3, 10));
    decode_all(&mut decoder, &[0]);
    assert_eq!(counters(&decoder), (23, 11, 3, 0));
    // A board frame is a frame this side rejects: corrupt, delimiter included.
    let ack = wire(&BoardFrame::Ack { id: 1 });
    decode_all(&mut decoder, &ack);
    assert_eq!(counters(&decoder), (23, 11 + ack.len() as u64, 3, 0));
    let corrupt = 11 + ack.len() as u64;

    // An oversize run: pending up to the longest kept run, then MAX_WIRE bytes are corrupt and
    // the rest up to and including the delimiter is resync.
    decode_all(&mut decoder, &[0x55; MAX_RUN]);
    assert_eq!(counters(&decoder), (23, corrupt, 3, MAX_RUN as u64));
    decode_all(&mut decoder, &[0x55]);
    let corrupt = corrupt + MAX_WIRE as u64;
    assert_eq!(counters(&decoder), (23, corrupt, 3, 0));
    decode_all(&mut decoder, &[0x55; 50]);
    assert_eq!(counters(&decoder), (23, corrupt, 53, 0));
    assert_eq!(decoder.stats().oversize, 0, "counted at the delimiter");
    assert_eq!(decode_all(&mut decoder, &[0]), [Err(DecodeError::Oversize)]);
    assert_eq!(counters(&decoder), (23, corrupt, 54, 0));
    assert_eq!(decoder.stats().oversize, 1);

    // `clear` drops a partial frame into resync.
    decode_all(&mut decoder, &good[..7]);
    decoder.clear();
    assert_eq!(counters(&decoder), (23, corrupt, 61, 0));
    decode_all(&mut decoder, &good);
    assert_eq!(counters(&decoder), (46, corrupt, 61, 0));

    let pushed = 23 + 3 + 11 + ack.len() + MAX_RUN + 1 + 50 + 1 + 7 + 23;
    assert_eq!(decoder.byte_stats().total(), pushed as u64);
}
