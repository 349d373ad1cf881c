//! Write a trial, read it back, compare; cut it short and read what survives.
// Helpers outside #[test] fns are test code too; clippy.toml only exempts the fns.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::time::Duration;

use hilrig_archive::*;

#[test]
fn periods_events_and_metadata_read_back_equal() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    let n = 2_500;
    let summary = crate::common::write_trial(&path, n, &RecorderOptions::default());
    assert_eq!(summary.periods, n);
    assert_eq!(summary.events, 3);
    let missed = (0..n).filter(|k| k % 97 == 13).count() as u64;
    // Six channels per period (no actuators when missed), the events twice (ours and
    // foxglove.Log), and Foxglove's transforms and scene every 10 ms of the 2.5 s.
    assert_eq!(summary.messages, 6 * n - missed + 2 * 3 + 2 * 250);
    assert_eq!(summary.bytes, std::fs::metadata(&path).unwrap().len());

    let archive = read_trial(&path).unwrap();
    assert!(!archive.truncated);
    assert_eq!(archive.undecodable_messages, 0);
    assert_eq!(archive.metadata, crate::common::metadata());
    assert_eq!(archive.recorded_periods(), Some(n));
    assert_eq!(archive.events, crate::common::events());
    assert_eq!(archive.periods.len(), n as usize);
    for (got, k) in archive.periods.iter().zip(0..) {
        assert_eq!(*got, crate::common::period(k), "period {k}");
    }
    // The missed periods really come back without actuators (not as zeros).
    assert!(archive.periods[13].actuators.is_none());
    assert_eq!(archive.periods[13].link.rtt_us, None);
}

#[test]
fn channels_and_schemas_are_as_documented() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    crate::common::write_trial(&path, 10, &RecorderOptions::default());
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut topics: Vec<(String, String, String)> = summary
        .channels
        .values()
        .map(|c| {
            let schema = c.schema.as_ref().unwrap();
            (
                c.topic.clone(),
                c.message_encoding.clone(),
                schema.name.clone(),
            )
        })
        .collect();
    topics.sort();
    let expected = [
        ("/board/actuators", "Actuators"),
        ("/disturbance", "Disturbance"),
        ("/events", "Event"),
        ("/foxglove/log", "foxglove.Log"),
        ("/foxglove/scene", "foxglove.SceneUpdate"),
        ("/foxglove/tf", "foxglove.FrameTransforms"),
        ("/imu", "Imu"),
        ("/link", "Link"),
        ("/truth/attitude", "Attitude"),
        ("/truth/rates", "Rates"),
    ]
    .map(|(t, m)| {
        let schema = if m.starts_with("foxglove.") {
            m.to_string()
        } else {
            format!("hilrig.archive.{m}")
        };
        (t.to_string(), "protobuf".to_string(), schema)
    });
    assert_eq!(topics, expected);
    for schema in summary.schemas.values() {
        assert_eq!(schema.encoding, "protobuf");
        if schema.name.starts_with("hilrig.") {
            assert_eq!(&schema.data[..], &descriptor_set()[..]);
        }
    }
    // Log and publish time are simulation time: periods from 5 s, the last event at 5.7 s.
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_start_time, 5_000_000_000);
    assert_eq!(stats.message_end_time, 5_700_000_000);
}

fn small_chunks() -> RecorderOptions {
    RecorderOptions {
        chunk_size_bytes: 16 * 1024,
        ..RecorderOptions::default()
    }
}

#[test]
fn a_file_cut_anywhere_reads_back_up_to_its_last_whole_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    let n = 3_000;
    let summary = crate::common::write_trial(&path, n, &small_chunks());
    assert!(
        summary.chunks >= 10,
        "want many chunks, got {}",
        summary.chunks
    );
    let bytes = std::fs::read(&path).unwrap();
    let expected: Vec<PeriodRecord> = (0..n).map(crate::common::period).collect();

    let mut last_count = 0;
    let cuts: Vec<usize> = (1..40)
        .map(|i| bytes.len() * i / 40)
        .chain([bytes.len() - 9])
        .collect();
    for cut in cuts {
        let archive = read_trial_bytes(&bytes[..cut], &path).unwrap();
        assert!(archive.truncated, "cut at {cut}");
        assert_eq!(
            archive.metadata,
            crate::common::metadata(),
            "metadata precedes the data"
        );
        let got = archive.periods.len();
        assert_eq!(
            archive.periods[..],
            expected[..got],
            "cut at {cut}: a prefix, unchanged"
        );
        assert!(got >= last_count, "more file never reads fewer periods");
        last_count = got;
    }
    // Cut in the footer (the last 8 bytes are the magic): all the data survives.
    assert_eq!(last_count, n as usize);
    // Each cut loses at most about one chunk's worth of periods.
    let archive = read_trial_bytes(&bytes[..bytes.len() / 2], &path).unwrap();
    let per_chunk = n as usize / summary.chunks as usize;
    assert!(archive.periods.len() + 2 * per_chunk >= n as usize / 2);
}

#[test]
fn too_short_to_hold_a_header_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    crate::common::write_trial(&path, 5, &RecorderOptions::default());
    let bytes = std::fs::read(&path).unwrap();
    for cut in [0, 4, 8] {
        let err = read_trial_bytes(&bytes[..cut], &path).unwrap_err();
        assert!(matches!(err, ArchiveError::NotAnArchive { .. }), "{err}");
    }
    let err = read_trial_bytes(b"definitely not an mcap file", &path).unwrap_err();
    assert!(matches!(err, ArchiveError::NotAnArchive { .. }), "{err}");
}

#[test]
fn a_running_recorder_closes_a_chunk_every_flush_interval() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    let options = RecorderOptions {
        flush_interval: Duration::from_millis(50),
        ..RecorderOptions::default()
    };
    let recorder = Recorder::create_with(&path, &crate::common::metadata(), &options).unwrap();
    for k in 0..300 {
        recorder.period(crate::common::period(k)).unwrap();
    }
    // Far fewer bytes than a chunk: only the timer can have closed it.
    std::thread::sleep(Duration::from_millis(400));
    // What a crash right now would leave on disk.
    let snapshot = std::fs::read(&path).unwrap();
    let archive = read_trial_bytes(&snapshot, &path).unwrap();
    assert!(archive.truncated);
    assert_eq!(archive.periods.len(), 300);
    assert!(!recorder.failed());
    let summary = recorder.finish().unwrap();
    assert_eq!(summary.periods, 300);
}

#[test]
fn handles_from_other_threads_land_in_the_same_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    let recorder = Recorder::create(&path, &crate::common::metadata()).unwrap();
    let handle = recorder.handle();
    let logger = std::thread::spawn(move || {
        for i in 0..50u64 {
            handle
                .event(EventRecord {
                    t_sim_ns: i,
                    wall_ns: i,
                    kind: event_kind::LOG.into(),
                    detail: format!("line {i}"),
                })
                .unwrap();
        }
        handle
    });
    for k in 0..100 {
        recorder.period(crate::common::period(k)).unwrap();
    }
    let handle = logger.join().unwrap();
    let summary = recorder.finish().unwrap();
    assert_eq!((summary.periods, summary.events), (100, 50));
    // After finish the handle is refused instead of silently dropping records.
    let err = handle.event(crate::common::events().remove(0)).unwrap_err();
    assert!(matches!(err, ArchiveError::WriterStopped { .. }), "{err}");
    let archive = read_trial(&path).unwrap();
    let lines: Vec<_> = archive.events.iter().map(|e| e.detail.as_str()).collect();
    assert_eq!(lines.len(), 50);
    assert_eq!(lines[49], "line 49");
}

#[test]
fn an_unwritable_file_fails_at_create() {
    // /dev/full accepts the open and fails every write with ENOSPC.
    let err = Recorder::create("/dev/full", &crate::common::metadata()).unwrap_err();
    let ArchiveError::Io { action, source, .. } = &err else {
        panic!("{err}");
    };
    assert_eq!(*action, "writing", "{err}");
    assert_eq!(source.raw_os_error(), Some(28), "ENOSPC: {err}");
}

#[test]
fn foxglove_channels_can_be_left_out() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    let options = RecorderOptions {
        foxglove: false,
        ..RecorderOptions::default()
    };
    let summary = crate::common::write_trial(&path, 100, &options);
    let missed = (0..100).filter(|k| k % 97 == 13).count() as u64;
    assert_eq!(summary.messages, 6 * 100 - missed + 3);
    let bytes = std::fs::read(&path).unwrap();
    let mcap = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert!(
        mcap.channels
            .values()
            .all(|c| !c.topic.starts_with("/foxglove/"))
    );
    assert_eq!(read_trial(&path).unwrap().periods.len(), 100);
}

/// Each chunk's message-index count, from the file's summary section.
fn message_indexes_per_chunk(bytes: &[u8]) -> Vec<usize> {
    let summary = mcap::Summary::read(bytes)
        .unwrap()
        .expect("a summary section");
    summary
        .chunk_indexes
        .iter()
        .map(|c| c.message_index_offsets.len())
        .collect()
}

#[test]
fn every_chunk_has_a_message_index_so_index_seeking_readers_open_the_file() {
    // Foxglove's and Lichtblick's readers of a file opened by URL seek through the message
    // indexes and refuse a file with a chunk that has none ("Chunks without message indexes
    // are not currently supported"): a chunk of schemas alone, closed before any message, was
    // one. A metadata record sent before the first message (the board's Hello) must not close
    // that chunk either.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    // Chunks larger than the schemas (a chunk already past its size when a message comes is
    // closed first, and the schemas alone are tens of kB).
    let options = RecorderOptions {
        flush_interval: Duration::from_millis(20),
        chunk_size_bytes: 128 * 1024,
        ..RecorderOptions::default()
    };
    let recorder = Recorder::create_with(&path, &crate::common::metadata(), &options).unwrap();
    let handle = recorder.handle();
    handle
        .metadata(
            "hilrig.hello",
            BTreeMap::from([("board".into(), "Virtual".into())]),
        )
        .unwrap();
    std::thread::sleep(Duration::from_millis(60));
    for k in 0..5_000 {
        recorder.period(crate::common::period(k)).unwrap();
    }
    recorder.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let per_chunk = message_indexes_per_chunk(&bytes);
    assert!(per_chunk.len() >= 5, "{per_chunk:?}");
    assert!(
        per_chunk.iter().all(|&n| n > 0),
        "chunks without a message index: {per_chunk:?}"
    );
    let archive = read_trial_bytes(&bytes, &path).unwrap();
    assert_eq!(archive.metadata, crate::common::metadata());
    assert_eq!(archive.periods.len(), 5_000);
    assert_eq!(archive.other_metadata["hilrig.hello"]["board"], "Virtual");
}
