//! Encode and decode throughput of the two frames sent every control period.
//!
//! `cargo bench -p hilrig-protocol`; criterion reports time per frame and frames/s (`thrpt`).
use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use protocol::*;

fn imu() -> HostFrame {
    HostFrame::Imu(Imu {
        seq: 7,
        t_us: 1000,
        gyro: [12, -340, 5],
        accel: [-20, 31, 2048],
    })
}

fn actuators() -> BoardFrame {
    BoardFrame::Actuators(Actuators {
        seq: 7,
        pwm: [31000, 32500, 30900, 33100],
        status: Status::new(Status::ARMED, ControllerKind::Clf),
        torque_nm: [0.012, -0.004, 0.0007],
        dhat_nm: [0.001, 0.0, -0.002],
        q_est: QuatVec::from_quat([0.999, 0.02, -0.01, 0.03]),
        cycles: 4210,
    })
}

/// Feed a whole frame; the last byte (the delimiter) yields it.
fn decode_one<F: WireFrame>(decoder: &mut Decoder<F>, wire: &[u8]) -> Option<F> {
    let mut out = None;
    for &b in wire {
        if let Outcome::Frame(f) = decoder.push(b) {
            out = Some(f);
        }
    }
    out
}

fn bench_frame<F: WireFrame>(c: &mut Criterion, name: &str, frame: F) {
    let mut wire = [0u8; MAX_WIRE];
    let n = encode(&frame, &mut wire).expect("fits");
    let mut group = c.benchmark_group(name);
    group.throughput(Throughput::Elements(1));
    group.bench_function("encode", |b| {
        let mut out = [0u8; MAX_WIRE];
        b.iter(|| encode(black_box(&frame), &mut out))
    });
    group.bench_function("decode", |b| {
        let mut decoder = Decoder::<F>::new();
        b.iter(|| decode_one(&mut decoder, black_box(&wire[..n])))
    });
    group.bench_function("encode+decode", |b| {
        let mut out = [0u8; MAX_WIRE];
        let mut decoder = Decoder::<F>::new();
        b.iter(|| {
            let len = encode(black_box(&frame), &mut out).unwrap_or(0);
            decode_one(&mut decoder, &out[..len])
        })
    });
    group.finish();
}

fn codec(c: &mut Criterion) {
    bench_frame(c, "imu", imu());
    bench_frame(c, "actuators", actuators());
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    targets = codec
}
criterion_main!(benches);
