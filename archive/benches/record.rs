//! Periods per second through the whole recorder: queue, protobuf encoding of all six period
//! channels, MCAP framing, zstd, file. The rig needs ≥ 100,000/s (100× real time at 1 kHz).
//!
//! `cargo bench -p hilrig-archive --bench record`

use std::time::Duration;

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use hilrig_archive::*;

#[path = "../tests/archive/common/mod.rs"]
mod common;

const PERIODS: u64 = 50_000;

fn record(c: &mut Criterion) {
    let periods: Vec<PeriodRecord> = (0..PERIODS).map(common::period).collect();
    let dir = tempfile::tempdir().expect("temp dir");
    let mut group = c.benchmark_group("record");
    group.throughput(Throughput::Elements(PERIODS));
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(8));
    // The last row is the baseline of the first: the same recorder without Foxglove's schemas.
    for (name, zstd_level, foxglove) in [
        ("periods_zstd1", 1, true),
        ("periods_zstd3", 3, true),
        ("periods_zstd1_without_foxglove", 1, false),
    ] {
        let options = RecorderOptions {
            zstd_level,
            foxglove,
            ..RecorderOptions::default()
        };
        group.bench_function(name, |b| {
            b.iter_batched(
                || periods.clone(),
                |batch| {
                    let path = dir.path().join("bench.mcap");
                    let recorder = Recorder::create_with(&path, &common::metadata(), &options)
                        .expect("create");
                    for p in batch {
                        recorder.period(p).expect("queue");
                    }
                    recorder.finish().expect("finish")
                },
                BatchSize::LargeInput,
            );
        });
    }
    group.finish();
    let path = dir.path().join("bench.mcap");
    let summary = common::write_trial(&path, PERIODS, &RecorderOptions::default());
    println!(
        "{PERIODS} periods → {} bytes ({:.0} B/period) in {} chunks",
        summary.bytes,
        summary.bytes as f64 / PERIODS as f64,
        summary.chunks
    );
}

criterion_group!(benches, record);
criterion_main!(benches);
