//! Every frame survives encode → decode, bit-exactly.

use crate::common::strategies::*;
use crate::common::{decode_all, wire};
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::TestRunner;
use protocol::*;

/// Encode, decode byte by byte with a fresh decoder, and check the result.
///
/// Bit-exact: re-encoding the decoded frame gives the same bytes (this covers NaN payloads, which
/// `==` cannot). Where the frame has no NaN (`frame == frame`), `==` must hold as well.
fn assert_round_trip<F>(frame: &F)
where
    F: WireFrame + PartialEq + std::fmt::Debug,
{
    let bytes = wire(frame);
    assert!(bytes.len() <= MAX_WIRE);
    assert_eq!(bytes.last(), Some(&0), "ends with the delimiter");
    assert!(
        !bytes[..bytes.len() - 1].contains(&0),
        "no zero inside a frame"
    );
    let mut decoder = Decoder::<F>::new();
    let got = decode_all(&mut decoder, &bytes);
    let [Ok(decoded)] = got.as_slice() else {
        panic!("{frame:?} → {got:?}");
    };
    assert_eq!(wire(decoded), bytes, "{frame:?} came back as {decoded:?}");
    #[allow(clippy::eq_op)] // false exactly when the frame holds a NaN
    let nan_free = frame == frame;
    if nan_free {
        assert_eq!(decoded, frame);
    }
    assert_eq!(
        *decoder.stats(),
        LinkStats {
            frames_ok: 1,
            ..LinkStats::default()
        }
    );
}

proptest! {
    #[test]
    fn host_frames_round_trip(frame in host_frame()) {
        assert_round_trip(&frame);
    }

    #[test]
    fn board_frames_round_trip(frame in board_frame()) {
        assert_round_trip(&frame);
    }

    // Every command, not just the share `host_frame` draws.
    #[test]
    fn commands_round_trip(id in any::<u16>(), command in command()) {
        assert_round_trip(&HostFrame::Command(CommandFrame { id, command }));
    }

    #[test]
    fn imu_is_always_23_bytes(imu in imu()) {
        prop_assert_eq!(wire(&HostFrame::Imu(imu)).len(), 23);
    }

    #[test]
    fn state_is_always_39_bytes(state in state()) {
        prop_assert_eq!(wire(&HostFrame::State(state)).len(), 39);
    }

    #[test]
    fn actuators_is_always_48_bytes(a in actuators()) {
        prop_assert_eq!(wire(&BoardFrame::Actuators(a)).len(), 48);
    }

    /// A stream of frames back to back decodes to the same frames in order.
    #[test]
    fn concatenated_frames_all_decode(frames in prop::collection::vec(board_frame(), 0..20)) {
        let stream: Vec<u8> = frames.iter().flat_map(wire).collect();
        let mut decoder = Decoder::<BoardFrame>::new();
        let got: Vec<Vec<u8>> = decode_all(&mut decoder, &stream)
            .into_iter()
            .map(|r| wire(&r.expect("every frame is good")))
            .collect();
        let want: Vec<Vec<u8>> = frames.iter().map(wire).collect();
        prop_assert_eq!(got, want);
        prop_assert_eq!(decoder.stats().frames_ok as usize, frames.len());
        prop_assert_eq!(decoder.stats().bad_frames(), 0);
    }

    /// The quantised attitude is within 1/32767 per component of the unit quaternion sent (up
    /// to sign: q and −q are the same attitude).
    #[test]
    fn quat_vec_round_trips_a_unit_quaternion(v in prop::array::uniform4(-1.0f32..1.0)) {
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        prop_assume!(n > 1e-3);
        let q = v.map(|x| x / n);
        let back = QuatVec::from_quat(q).to_quat();
        prop_assert!(back[0] <= 0.0);
        let sign = if q[0] > 0.0 { -1.0 } else { 1.0 };
        for i in 1..4 {
            prop_assert!((back[i] - sign * q[i]).abs() <= 0.6 / 32767.0, "{q:?} → {back:?}");
        }
        // The scalar part is derived, so its error grows as |r0| → 0; 1e-2 bounds it there.
        prop_assert!((back[0] - sign * q[0]).abs() < 1e-2, "{q:?} → {back:?}");
    }
}

/// Draw `n` values and return which variant indices appeared.
fn variants_seen<T: std::fmt::Debug>(
    strategy: impl Strategy<Value = T>,
    index: impl Fn(&T) -> usize,
    count: usize,
) -> Vec<bool> {
    let mut runner = TestRunner::deterministic();
    let mut seen = vec![false; count];
    for _ in 0..2000 {
        let v = strategy.new_tree(&mut runner).expect("strategy").current();
        seen[index(&v)] = true;
    }
    seen
}

/// The strategies above reach every variant (the exhaustive matches in `strategies.rs` make a
/// new variant a compile error; this makes a strategy that forgets one a test failure).
#[test]
fn strategies_cover_every_variant() {
    for (name, seen) in [
        (
            "HostFrame",
            variants_seen(host_frame(), host_variant, HOST_VARIANTS),
        ),
        (
            "BoardFrame",
            variants_seen(board_frame(), board_variant, BOARD_VARIANTS),
        ),
        (
            "Command",
            variants_seen(command(), command_variant, COMMAND_VARIANTS),
        ),
        (
            "NackReason",
            variants_seen(nack_reason(), nack_variant, NACK_VARIANTS),
        ),
    ] {
        assert!(seen.iter().all(|&s| s), "{name}: {seen:?}");
    }
    let params: Vec<usize> = PARAM_IDS.iter().map(|&p| param_index(p)).collect();
    assert_eq!(params, (0..PARAM_IDS.len()).collect::<Vec<_>>());
}

/// Every controller name parses back to its kind; `Status` carries each one.
#[test]
fn controller_kind_names_and_status_bits() {
    for kind in ControllerKind::ALL {
        assert_eq!(ControllerKind::from_name(kind.name()), Some(kind));
        let status = Status::new(Status::ARMED | Status::SATURATED, kind);
        assert_eq!(status.controller(), Some(kind));
        assert!(status.has(Status::ARMED | Status::SATURATED));
        assert!(!status.has(Status::FAILSAFE));
    }
    assert_eq!(ControllerKind::from_name("lqr"), None);
    assert_eq!(
        Status(0xc0).controller(),
        Some(ControllerKind::Board),
        "bits 6–7 = 3: the board's own law"
    );
    assert_eq!(ControllerKind::Board.bit(), 0b1000);
    assert!(!ControllerKind::PAPER.contains(&ControllerKind::Board));
}
