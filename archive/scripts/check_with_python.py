#!/usr/bin/env python3
"""Decode a hilrig trial archive with the official Python MCAP + protobuf stack, the same
descriptor-driven path Foxglove takes, and print every topic's field paths and one sample.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install mcap mcap-protobuf-support protobuf
    /tmp/venv/bin/python archive/scripts/check_with_python.py trial.mcap

Every checksum is checked: the chunks' and the data section's as the file streams by, the
summary's when the summary and the message indexes are used to seek. The last line is JSON:
the counts the two reads found (the archive's conformance test compares them with the
recorder's). Exits non-zero if any message fails to decode, a checksum is wrong or a
documented field is missing.
"""
import json
import math
import struct
import sys
from collections import Counter

import zstandard

from mcap.reader import SeekingReader
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

EXPECTED = {
    "/truth/attitude": ["k", "q.x", "q.y", "q.z", "q.w", "roll_deg", "pitch_deg", "yaw_deg"],
    "/truth/rates": ["k", "omega_rad_s.x", "rotor_rpm.m1", "applied_torque_nm.z"],
    "/imu": ["k", "gyro_counts.x", "accel_counts.z", "gyro_rad_s.y", "accel_m_s2.z"],
    "/board/actuators": ["k", "seq", "pwm.m1", "pwm_pct.m4", "armed", "failsafe", "saturated",
                         "estop", "non_finite", "controller", "torque_nm.x", "dhat_nm.y",
                         "q_est.w", "euler_est.roll_deg", "cycles"],
    "/disturbance": ["k", "torque_nm.x", "pwm_offset_pct.m2", "active"],
    "/link": ["k", "wall_ns", "wall_s", "rtt_us", "lateness_us", "missed", "frames_sent",
              "frames_received", "frames_corrupt", "frames_dropped", "deadline_misses"],
    "/events": ["wall_ns", "kind", "detail"],
}


def get(msg, path):
    for part in path.split("."):
        msg = getattr(msg, part)
    return msg


def streamed(path):
    """Every record front to back, chunk and data-section checksums checked."""
    with open(path, "rb") as f:
        kinds = Counter(type(r).__name__ for r in StreamReader(f, validate_crcs=True).records)
    assert kinds["Footer"] == 1 and kinds["DataEnd"] == 1, kinds
    return kinds


def indexed(path, summary):
    """Follow every chunk index and message index by hand, as a reader that seeks by index
    does: each entry must point at a message of its channel with its log time."""
    data = open(path, "rb").read()
    entries = 0
    for ci in summary.chunk_indexes:
        o = ci.chunk_start_offset
        assert data[o] == 0x06 and struct.unpack_from("<Q", data, o + 1)[0] + 9 == ci.chunk_length
        size = struct.unpack_from("<Q", data, o + 25)[0]
        o += 9 + 28
        o += 4 + struct.unpack_from("<I", data, o)[0]
        n = struct.unpack_from("<Q", data, o)[0]
        raw = zstandard.ZstdDecompressor().decompress(data[o + 8:o + 8 + n], max_output_size=size)
        assert len(raw) == size
        length = 0
        for channel, at in ci.message_index_offsets.items():
            assert data[at] == 0x07 and struct.unpack_from("<H", data, at + 9)[0] == channel
            count = struct.unpack_from("<I", data, at + 11)[0] // 16
            for i in range(count):
                log_time, offset = struct.unpack_from("<QQ", data, at + 15 + 16 * i)
                assert raw[offset] == 0x05, (channel, offset)
                assert struct.unpack_from("<HIQ", raw, offset + 9)[::2] == (channel, log_time)
            entries += count
            length += 15 + 16 * count
        assert length == ci.message_index_length, (length, ci.message_index_length)
    return entries


def main(path):
    counts = Counter()
    samples = {}
    with open(path, "rb") as f:
        # Seeks through the summary and the chunks' message indexes, as Foxglove does for a
        # file opened from a URL.
        reader = SeekingReader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert message.log_time == message.publish_time, channel.topic
            counts[channel.topic] += 1
            samples.setdefault(channel.topic, (schema.name, decoded))
        # The first second of /imu, found through the index.
        start = min(c.message_start_time for c in summary.chunk_indexes)
        second = sum(1 for _ in reader.iter_messages(
            topics=["/imu"], starting_at=start, ending_before=start + 1_000_000_000))
    stats = summary.statistics
    assert stats.message_count == sum(counts.values()), (stats.message_count, counts)
    assert stats.chunk_count == len(summary.chunk_indexes)
    print("metadata records:", sorted(meta))
    print("trial:", {k: v[:40] for k, v in meta.get("hilrig.trial", {}).items()})
    for topic, fields in EXPECTED.items():
        schema_name, msg = samples[topic]
        values = {f: get(msg, f) for f in fields}
        shown = {f: (round(v, 6) if isinstance(v, float) and not math.isnan(v) else v)
                 for f, v in values.items()}
        print(f"{topic} [{schema_name}] x{counts[topic]}: {shown}")
    print("OK: decoded", sum(counts.values()), "messages")
    kinds = streamed(path)
    entries = indexed(path, summary)
    print(json.dumps({
        "messages": sum(counts.values()),
        "chunks": stats.chunk_count,
        "channels": len(summary.channels),
        "metadata": sorted(meta),
        "imu_in_first_second": second,
        "streamed_messages": kinds["Message"],
        "indexed_messages": entries,
    }))


if __name__ == "__main__":
    main(sys.argv[1])
