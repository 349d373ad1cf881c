//! One control period on the host: Madgwick + controller + mixer + PWM law, per controller, in
//! `f32` as on the board; and the same period behind the link (decode, step, encode).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use firmware_core::{Board, BoardInfo, BoardIo, FlightCore};
use protocol::{BoardKind, Command, CommandFrame, ControllerKind, HostFrame, Imu, MAX_WIRE};

/// A tilted, rotating board: every branch of the hot path does real work.
const GYRO: [i16; 3] = [820, -410, 205];
const ACCEL: [i16; 3] = [-180, 700, 1910];

fn step(c: &mut Criterion) {
    let mut group = c.benchmark_group("step_imu_f32");
    for kind in ControllerKind::PAPER {
        let mut core = FlightCore::<f32>::new();
        core.select_controller(kind)
            .expect("the paper's controllers are always offered");
        core.step_imu(GYRO, ACCEL, None);
        let mut k = 0i16;
        group.bench_function(kind.name(), |b| {
            b.iter(|| {
                k = (k + 1) & 63;
                let gyro = [GYRO[0] + k, GYRO[1], GYRO[2] - k];
                black_box(core.step_imu(black_box(gyro), black_box(ACCEL), Some(1e-3)))
            })
        });
    }
    group.finish();
}

#[derive(Default)]
struct NullIo {
    sent: usize,
}

impl BoardIo for NullIo {
    fn send(&mut self, bytes: &[u8]) {
        self.sent += bytes.len();
    }
    fn set_pwm(&mut self, pwm: [u16; 4]) {
        black_box(pwm);
    }
    fn now_us(&self) -> u64 {
        0
    }
}

fn frame(seq: u16) -> Vec<u8> {
    let imu = HostFrame::Imu(Imu {
        seq,
        t_us: u32::from(seq) * 1000,
        gyro: GYRO,
        accel: ACCEL,
    });
    let mut buf = [0u8; MAX_WIRE];
    let n = protocol::encode(&imu, &mut buf).expect("an Imu frame fits");
    buf[..n].to_vec()
}

fn board_frame(c: &mut Criterion) {
    let mut io = NullIo::default();
    let mut board = Board::new(BoardInfo {
        kind: BoardKind::Virtual,
        firmware_version: [0, 1, 0],
        build_hash: 0,
    });
    board.boot(&mut io);
    let mut buf = [0u8; MAX_WIRE];
    let arm = HostFrame::Command(CommandFrame {
        id: 1,
        command: Command::Arm,
    });
    let n = protocol::encode(&arm, &mut buf).expect("a command fits");
    board.on_bytes(&buf[..n], &mut io);
    // Frames with advancing time, so every one is a full armed step with dt = 1 ms.
    let frames: Vec<Vec<u8>> = (0..1024).map(frame).collect();
    let mut i = 0;
    c.bench_function("board_imu_frame_clf", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            board.on_bytes(black_box(&frames[i]), &mut io);
        })
    });
    assert!(board.is_armed(), "the benchmark must measure armed steps");
}

criterion_group!(benches, step, board_frame);
criterion_main!(benches);
