//! The C functions on their own: error codes, the SDK's own answers, the log call, buffers,
//! and the receive ring with a producer and a consumer on two threads.

use std::ptr::{null, null_mut};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::common::{CBoard, INFO, wire};
use hilrig::*;
use hilrig_event_kind_t::*;
use protocol::{
    BoardFrame, Command, CommandFrame, ControllerKind, HostFrame, Imu, LogLevel, NackReason, Status,
};

fn cmd(id: u16, command: Command) -> Vec<u8> {
    wire(&HostFrame::Command(CommandFrame { id, command }))
}

fn imu(seq: u16, t_us: u32) -> Vec<u8> {
    wire(&HostFrame::Imu(Imu {
        seq,
        t_us,
        gyro: [0; 3],
        accel: [0, 0, 2048],
    }))
}

const LEVEL: hilrig_reply_t = hilrig_reply_t {
    pwm: [20000; 4],
    torque_nm: [0.01, 0.0, 0.0],
    dhat_nm: [0.0; 3],
    q_est: [1.0, 0.0, 0.0, 0.0],
    cycles: 7,
    saturated: false,
};

/// A board that has booted and been armed, its output drained.
fn armed() -> CBoard {
    let mut b = CBoard::new(&INFO);
    b.push(&cmd(1, Command::Arm));
    while b.poll(0).is_some() {}
    b.take();
    assert!(b.is_armed());
    b
}

#[test]
fn null_and_uninitialised_boards_are_refused() {
    let mut ev = std::mem::MaybeUninit::<hilrig_event_t>::uninit();
    let mut stats = hilrig_stats_t::default();
    let mut buf = [0u8; 8];
    let mut pwm = [0u16; 4];
    let mut zeroed = Box::new(hilrig_board_t {
        opaque: [0; HILRIG_BOARD_WORDS],
    });
    let z: *mut hilrig_board_t = &mut *zeroed;
    // SAFETY: every pointer is null or to live storage.
    unsafe {
        assert_eq!(hilrig_init(null_mut(), &INFO), HILRIG_ERR_NULL);
        assert_eq!(hilrig_init(z, null()), HILRIG_ERR_NULL);
        for b in [null_mut(), z] {
            assert_eq!(hilrig_rx_push(b, [0u8].as_ptr(), 1), 0);
            assert!(!hilrig_poll(b, 0, ev.as_mut_ptr()));
            assert_eq!(hilrig_tx_take(b, buf.as_mut_ptr(), buf.len()), 0);
            assert!(!hilrig_is_armed(b));
            assert_eq!(hilrig_pwm_stop(b), 0);
            assert_eq!(hilrig_status(b), 0);
        }
        assert_eq!(hilrig_reply(null_mut(), &LEVEL), HILRIG_ERR_NULL);
        assert_eq!(hilrig_reply(z, &LEVEL), HILRIG_ERR_NOT_INITIALISED);
        assert_eq!(hilrig_stats(z, &mut stats), HILRIG_ERR_NOT_INITIALISED);
        assert_eq!(
            hilrig_outputs(z, pwm.as_mut_ptr()),
            HILRIG_ERR_NOT_INITIALISED
        );
        assert_eq!(hilrig_log(z, 0, c"x".as_ptr()), HILRIG_ERR_NOT_INITIALISED);
        // Misaligned storage.
        let odd = z.cast::<u8>().add(4).cast::<hilrig_board_t>();
        assert_eq!(hilrig_init(odd, &INFO), HILRIG_ERR_MISALIGNED);
        assert_eq!(hilrig_reply(odd, &LEVEL), HILRIG_ERR_MISALIGNED);

        assert_eq!(hilrig_init(z, &INFO), HILRIG_OK);
        assert_eq!(hilrig_reply(z, null()), HILRIG_ERR_NULL);
        assert_eq!(hilrig_stats(z, null_mut()), HILRIG_ERR_NULL);
        assert_eq!(hilrig_outputs(z, null_mut()), HILRIG_ERR_NULL);
        assert_eq!(hilrig_log(z, 0, null()), HILRIG_ERR_NULL);
        assert!(!hilrig_poll(z, 0, null_mut()));
        assert_eq!(hilrig_rx_push(z, null(), 5), 0);
        assert_eq!(hilrig_reply(z, &LEVEL), HILRIG_ERR_NO_SAMPLE);
        assert_eq!(hilrig_pwm_stop(z), 3279);
    }
}

#[test]
fn invalid_info_is_refused() {
    let mut storage = Box::new(hilrig_board_t {
        opaque: [0; HILRIG_BOARD_WORDS],
    });
    for info in [
        hilrig_info_t {
            board_kind: 3,
            ..INFO
        },
        hilrig_info_t {
            controllers: 0,
            ..INFO
        },
        hilrig_info_t {
            // Bit 4 names no controller (bit 3 is the board's own law).
            controllers: 0b1_0001,
            ..INFO
        },
    ] {
        // SAFETY: live storage and info.
        assert_eq!(
            unsafe { hilrig_init(&mut *storage, &info) },
            HILRIG_ERR_INVALID
        );
    }
}

#[test]
fn a_board_offering_fewer_controllers_says_so_and_refuses_the_others() {
    let mut b = CBoard::new(&hilrig_info_t {
        board_kind: 2,
        controllers: 1 << HILRIG_CONTROLLER_PID,
        ..INFO
    });
    let hello = b.take();
    let [BoardFrame::Hello(h)] = hello.as_slice() else {
        panic!("{hello:?}")
    };
    assert_eq!(h.controllers, 0b100);
    assert!(h.offers(ControllerKind::Pid) && !h.offers(ControllerKind::Clf));
    assert_eq!(Status(b.status()).controller(), Some(ControllerKind::Pid));
    b.push(&cmd(5, Command::SelectController(ControllerKind::Clf)));
    assert!(b.poll(0).is_none());
    assert_eq!(
        b.take(),
        [BoardFrame::Nack {
            id: 5,
            reason: NackReason::UnknownController
        }]
    );
}

#[test]
fn an_unanswered_sample_is_answered_with_the_stop_pwm_and_counted() {
    let mut b = armed();
    b.push(&imu(1, 1000));
    b.push(&imu(2, 5000));
    let ev = b.poll(1000).expect("sample");
    assert_eq!(ev.kind, HILRIG_EVENT_IMU);
    // No reply: the next poll answers seq 1 itself, then reports seq 2.
    let ev = b.poll(2000).expect("sample");
    // SAFETY: an IMU event.
    assert_eq!(unsafe { ev.data.imu.seq }, 2);
    // SAFETY: an IMU event.
    assert_eq!(unsafe { ev.data.imu.dt_s }, 0.004);
    assert_eq!(b.reply(&LEVEL), HILRIG_OK);
    assert_eq!(
        b.reply(&LEVEL),
        HILRIG_ERR_NO_SAMPLE,
        "one reply per sample"
    );
    assert!(b.poll(2000).is_none());
    let frames = b.take();
    let [BoardFrame::Actuators(a1), BoardFrame::Actuators(a2)] = frames.as_slice() else {
        panic!("{frames:?}")
    };
    assert_eq!((a1.seq, a1.pwm), (1, [3279; 4]));
    assert!(a1.status.has(Status::ARMED));
    assert_eq!(
        (a2.seq, a2.pwm, a2.torque_nm, a2.cycles),
        (2, [20000; 4], [0.01, 0.0, 0.0], 7)
    );
    assert_eq!(b.stats().unanswered_samples, 1);
    assert_eq!(b.outputs(), [20000; 4]);
}

#[test]
fn a_disarmed_reply_goes_out_at_the_stop_pwm_with_no_torque() {
    let mut b = CBoard::new(&INFO);
    b.take();
    b.push(&imu(9, 1000));
    assert!(b.poll(0).is_some());
    assert_eq!(b.reply(&LEVEL), HILRIG_OK);
    let frames = b.take();
    let [BoardFrame::Actuators(a)] = frames.as_slice() else {
        panic!("{frames:?}")
    };
    assert_eq!((a.pwm, a.torque_nm), ([3279; 4], [0.0; 3]));
    assert_eq!(a.status.0 & Status::ARMED, 0);
    assert_eq!(b.outputs(), [3279; 4]);
}

#[test]
fn a_non_finite_reply_disarms_and_is_reported() {
    for bad in [
        hilrig_reply_t {
            torque_nm: [0.0, f32::NAN, 0.0],
            ..LEVEL
        },
        hilrig_reply_t {
            dhat_nm: [f32::INFINITY, 0.0, 0.0],
            ..LEVEL
        },
        hilrig_reply_t {
            q_est: [f32::NAN; 4],
            ..LEVEL
        },
    ] {
        let mut b = armed();
        b.push(&imu(1, 1000));
        assert!(b.poll(0).is_some());
        assert_eq!(b.reply(&bad), HILRIG_OK);
        let frames = b.take();
        let [BoardFrame::Log(l), BoardFrame::Actuators(a)] = frames.as_slice() else {
            panic!("{frames:?}")
        };
        assert_eq!(l.level, LogLevel::Error);
        assert!(a.status.has(Status::NON_FINITE) && !a.status.has(Status::ARMED));
        assert_eq!((a.pwm, a.torque_nm), ([3279; 4], [0.0; 3]));
        assert!(!b.is_armed());
        assert_eq!(b.poll(0).map(|e| e.kind), Some(HILRIG_EVENT_NON_FINITE));
        assert!(b.poll(0).is_none());
    }
}

#[test]
fn log_lines_are_cut_to_64_bytes_at_a_character_boundary() {
    let mut b = CBoard::new(&INFO);
    b.take();
    // 63 ASCII bytes and a two-byte character: the character does not fit.
    let text = format!("{}é and more\0", "a".repeat(63));
    // SAFETY: live board and a NUL-terminated string.
    assert_eq!(
        unsafe { hilrig_log(b.ptr(), 1, text.as_ptr().cast()) },
        HILRIG_OK
    );
    // SAFETY: as above.
    assert_eq!(
        unsafe { hilrig_log(b.ptr(), 3, c"x".as_ptr()) },
        HILRIG_ERR_INVALID
    );
    let frames = b.take();
    let [BoardFrame::Log(l)] = frames.as_slice() else {
        panic!("{frames:?}")
    };
    assert_eq!(
        (l.level, l.text.as_str()),
        (LogLevel::Warn, "a".repeat(63).as_str())
    );
}

#[test]
fn a_full_transmit_buffer_drops_whole_frames_and_counts_them() {
    let mut b = CBoard::new(&INFO);
    // Nobody takes the output: the Hello and Acks pile up.
    let mut sent = 0;
    for id in 0..150 {
        b.push(&cmd(id, Command::Disarm));
        while b.poll(0).is_some() {}
        sent += 1;
    }
    let frames = b.take(); // every frame that is there is whole (decode_all checks)
    let dropped = b.stats().tx_dropped_frames;
    assert!(dropped > 0);
    assert_eq!(
        frames.len() as u32 + dropped,
        sent + 1,
        "Acks and the Hello"
    );
    assert!(frames.len() * 6 <= HILRIG_TX_CAPACITY);
}

/// `*mut hilrig_board_t` shared by the two threads, as an interrupt and a main loop share it.
#[derive(Clone, Copy)]
struct Shared(*mut hilrig_board_t);
// SAFETY: the SDK's contract: one thread only pushes (the "interrupt"), one only polls.
unsafe impl Send for Shared {}

impl Shared {
    fn get(self) -> *mut hilrig_board_t {
        self.0
    }
}

/// The producer pushes `frames` IMU frames in uneven chunks; the consumer polls and replies.
/// With `retry`, the producer pushes the rest of a chunk until it is taken (so nothing is lost,
/// though every refusal is counted). Returns the sequence numbers that arrived, the bytes
/// refused (retried or not), and the final counters.
fn run_threads(frames: u16, retry: bool) -> (Vec<u16>, usize, hilrig_stats_t) {
    let mut b = CBoard::new(&INFO);
    let shared = Shared(b.ptr());
    let done = Arc::new(AtomicBool::new(false));
    let consumer = {
        let done = Arc::clone(&done);
        std::thread::spawn(move || {
            let mut seqs = Vec::new();
            let mut ev = std::mem::MaybeUninit::<hilrig_event_t>::uninit();
            let mut sink = [0u8; 256];
            let mut now = 0;
            loop {
                let finished = done.load(Ordering::Acquire);
                let mut any = false;
                // SAFETY: main-loop calls from this thread only.
                while unsafe { hilrig_poll(shared.get(), now, ev.as_mut_ptr()) } {
                    any = true;
                    // SAFETY: written by hilrig_poll.
                    let e = unsafe { ev.assume_init() };
                    if e.kind == HILRIG_EVENT_IMU {
                        // SAFETY: an IMU event.
                        seqs.push(unsafe { e.data.imu.seq });
                        // SAFETY: as above.
                        assert_eq!(unsafe { hilrig_reply(shared.get(), &LEVEL) }, HILRIG_OK);
                    }
                }
                // SAFETY: as above.
                while unsafe { hilrig_tx_take(shared.get(), sink.as_mut_ptr(), sink.len()) } > 0 {}
                now += 1;
                // `done` was read before that poll, so it saw every byte pushed: an empty
                // round after it means the stream is over.
                if finished && !any {
                    break seqs;
                }
            }
        })
    };
    let mut stream = Vec::new();
    for seq in 1..=frames {
        stream.extend(imu(seq, u32::from(seq) * 1000));
    }
    let mut refused = 0;
    let mut rest = stream.as_slice();
    let mut chunk = 1;
    while !rest.is_empty() {
        let n = chunk.min(rest.len());
        let mut part = &rest[..n];
        loop {
            // SAFETY: the producer side, from this thread only.
            let took = unsafe { hilrig_rx_push(shared.get(), part.as_ptr(), part.len()) };
            part = &part[took..];
            refused += part.len();
            if part.is_empty() || !retry {
                break;
            }
            std::thread::yield_now();
        }
        rest = &rest[n..];
        chunk = chunk % 61 + 1;
    }
    done.store(true, Ordering::Release);
    let seqs = consumer.join().expect("consumer");
    let stats = b.stats();
    (seqs, refused, stats)
}

#[test]
fn interrupt_and_main_loop_on_two_threads_lose_nothing_uncounted() {
    // A producer that waits for room: every frame arrives, in order.
    let (seqs, refused, stats) = run_threads(20_000, true);
    assert_eq!(stats.rx_dropped_bytes as usize, refused);
    assert_eq!(stats.frames_bad, 0);
    assert_eq!(seqs, (1..=20_000).collect::<Vec<_>>());

    // One that does not: what arrives is in order, and every refused byte is counted.
    let (seqs, refused, stats) = run_threads(20_000, false);
    assert_eq!(stats.rx_dropped_bytes as usize, refused);
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "out of order");
    assert_eq!(stats.frames_ok as usize, seqs.len());
    if refused == 0 {
        assert_eq!(seqs.len(), 20_000);
    } else {
        assert!(stats.frames_bad > 0 || seqs.len() < 20_000);
    }
}

#[test]
fn the_sdk_speaks_version_1_and_leaves_version_2_commands_unanswered() {
    let mut b = CBoard::new(&INFO);
    b.push(&cmd(1, Command::Ping));
    while b.poll(0).is_some() {}
    let hello = b.take();
    assert!(
        hello
            .iter()
            .any(|f| matches!(f, BoardFrame::Hello(h) if h.protocol_version == 1)),
        "{hello:?}"
    );
    // A host never sends these to a version-1 board; if one did, the board would stay silent
    // (as a version-1 board that cannot decode them) and change nothing.
    for (id, c) in [
        (2, Command::DescribeController),
        (3, Command::DescribeParam(0)),
        (
            4,
            Command::SetParam {
                index: 0,
                value: 1.0,
            },
        ),
    ] {
        b.push(&cmd(id, c));
        assert!(b.poll(0).is_none(), "{c:?} raised an event");
        assert_eq!(b.take(), [], "{c:?} was answered");
    }
    // And it still answers what it knows.
    b.push(&cmd(5, Command::Arm));
    while b.poll(0).is_some() {}
    assert_eq!(b.take(), [BoardFrame::Ack { id: 5 }]);
}
