//! Periods per second through the whole recorder: queue, protobuf encoding of all six period
//! channels, MCAP framing, zstd, file. The rig needs ≥ 100,000/s (100× real time at 1 kHz).
//!
//! Then the MCAP writer alone: a recorded trial's messages, already encoded, written again by
//! [`McapFile`] and, as the baseline of the same run, by the mcap crate's `Writer` (which the
//! recorder used before) with the same compression, level and chunk size.
//!
//! `cargo bench -p hilrig-archive --bench record`

use std::collections::BTreeMap;
use std::io::{BufWriter, Cursor, Write};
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
    // The default (zstd -3, Foxglove's channels on), then other levels, then the default
    // without Foxglove's channels.
    for (name, zstd_level, foxglove) in [
        ("periods_default", -3, true),
        ("periods_zstd1", 1, true),
        ("periods_zstd3", 3, true),
        ("periods_default_without_foxglove", -3, false),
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
    for zstd_level in [-3, 1, 3] {
        let options = RecorderOptions {
            zstd_level,
            ..RecorderOptions::default()
        };
        let summary = common::write_trial(&path, PERIODS, &options);
        println!(
            "zstd {zstd_level}: {PERIODS} periods → {} bytes ({:.0} B/period) in {} chunks",
            summary.bytes,
            summary.bytes as f64 / PERIODS as f64,
            summary.chunks
        );
    }
}

/// One message of a recorded trial: channel, sequence, log time, bytes.
type Message = (u16, u32, u64, Vec<u8>);

/// The channels (`id, topic, schema name, schema encoding, schema data, message encoding`)
/// and messages of a recorded trial of `periods`.
#[expect(clippy::type_complexity, reason = "a bench's fixture")]
fn recorded(
    periods: u64,
) -> (
    Vec<(u16, String, String, String, Vec<u8>, String)>,
    Vec<Message>,
) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("trial.mcap");
    common::write_trial(&path, periods, &RecorderOptions::default());
    let bytes = std::fs::read(&path).expect("read");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("a summary");
    let mut channels: Vec<_> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref();
            (
                c.id,
                c.topic.clone(),
                s.map(|s| s.name.clone()).unwrap_or_default(),
                s.map(|s| s.encoding.clone()).unwrap_or_default(),
                s.map(|s| s.data.to_vec()).unwrap_or_default(),
                c.message_encoding.clone(),
            )
        })
        .collect();
    channels.sort_by_key(|c| c.0);
    let messages = mcap::MessageStream::new(&bytes)
        .expect("stream")
        .map(|m| {
            let m = m.expect("message");
            (m.channel.id, m.sequence, m.log_time, m.data.to_vec())
        })
        .collect();
    (channels, messages)
}

fn writer(c: &mut Criterion) {
    const PERIODS: u64 = 20_000;
    let (channels, messages) = recorded(PERIODS);
    let mut group = c.benchmark_group("writer");
    group.throughput(Throughput::Elements(PERIODS));
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(6));
    for (name, level) in [("mcap_file_default", -3), ("mcap_file_zstd1", 1)] {
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut w = McapFile::create(Cursor::new(Vec::new()), "bench", level, 1 << 20)
                    .expect("the bench's writer");
                for (id, topic, name, encoding, data, message_encoding) in &channels {
                    let schema = w
                        .add_schema(name, encoding, data)
                        .expect("the bench's writer");
                    assert_eq!(
                        w.add_channel(schema, topic, message_encoding)
                            .expect("the bench's writer"),
                        *id
                    );
                }
                for (channel, sequence, t, data) in &messages {
                    w.message(*channel, *sequence, *t, *t, data)
                        .expect("the bench's writer");
                }
                w.finish().expect("the bench's writer").0.into_inner().len()
            });
        });
    }
    group.bench_function("mcap_crate_writer_zstd1", |b| {
        b.iter(|| {
            let mut w = mcap::WriteOptions::new()
                .compression(Some(mcap::Compression::Zstd))
                .compression_level(1)
                .compression_threads(0)
                .chunk_size(Some(1 << 20))
                .create(BufWriter::new(Cursor::new(Vec::new())))
                .expect("the bench's writer");
            for (id, topic, name, encoding, data, message_encoding) in &channels {
                let schema = w
                    .add_schema(name, encoding, data)
                    .expect("the bench's writer");
                let channel = w
                    .add_channel(schema, topic, message_encoding, &BTreeMap::new())
                    .expect("the bench's writer");
                assert_eq!(channel, *id);
            }
            for (channel, sequence, t, data) in &messages {
                let header = mcap::records::MessageHeader {
                    channel_id: *channel,
                    sequence: *sequence,
                    log_time: *t,
                    publish_time: *t,
                };
                w.write_to_known_channel(&header, data)
                    .expect("the bench's writer");
            }
            w.finish().expect("the bench's writer");
            let mut out = w.into_inner();
            out.flush().expect("the bench's writer");
            out.into_inner()
                .expect("the bench's writer")
                .into_inner()
                .len()
        });
    });
    group.finish();
}

criterion_group!(benches, record, writer);
criterion_main!(benches);
