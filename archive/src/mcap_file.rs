//! The archive's MCAP writer (format: <https://mcap.dev/spec>). Records are framed into an
//! in-memory chunk and each chunk is compressed in one call when it closes, so a message costs
//! a copy into that buffer and its index entry; the mcap crate (used here to read) hands every
//! field of every record to a streaming compressor instead, and at 1 kHz with six messages a
//! period that was most of the recorder's time (docs/log/2026-12-25-recorder-chunks.md).
//!
//! Layout: magic and header; schemas and channels written outside any chunk as they are added
//! (the recorder adds them all at once, so a file cut anywhere after its first flush names its
//! channels); chunks of messages only, each followed by its message indexes; metadata records
//! outside chunks, closing the open one first. [`McapFile::finish`] writes the data end, the
//! summary (schemas, channels, statistics, chunk and metadata indexes, their offsets), the
//! footer and the closing magic.

use std::collections::BTreeMap;
use std::io::{self, Write};

/// The file's first and last eight bytes.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// The compression every chunk names.
const COMPRESSION: &str = "zstd";

/// One record, opcode and length included: `body` appends the content.
fn record(opcode: u8, body: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let mut b = vec![opcode, 0, 0, 0, 0, 0, 0, 0, 0];
    body(&mut b);
    let len = (b.len() - 9) as u64;
    b[1..9].copy_from_slice(&len.to_le_bytes());
    b
}

fn put_str(b: &mut Vec<u8>, s: &str) {
    b.extend_from_slice(&(s.len() as u32).to_le_bytes());
    b.extend_from_slice(s.as_bytes());
}

fn put_str_map(b: &mut Vec<u8>, map: &BTreeMap<String, String>) {
    let len: usize = map.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
    b.extend_from_slice(&(len as u32).to_le_bytes());
    for (k, v) in map {
        put_str(b, k);
        put_str(b, v);
    }
}

fn put_id_map(b: &mut Vec<u8>, entries: &[(u16, u64)]) {
    b.extend_from_slice(&((entries.len() * 10) as u32).to_le_bytes());
    for (id, v) in entries {
        b.extend_from_slice(&id.to_le_bytes());
        b.extend_from_slice(&v.to_le_bytes());
    }
}

/// The id after `count` of them (ids start at 1 and are 16-bit).
fn next_id(count: usize, what: &str) -> io::Result<u16> {
    u16::try_from(count + 1).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("an MCAP file holds at most {} {what}", u16::MAX),
        )
    })
}

/// Earliest and latest log time of a set of messages.
#[derive(Clone, Copy)]
struct Bounds(Option<(u64, u64)>);

impl Bounds {
    fn add(&mut self, t: u64) {
        self.0 = Some(self.0.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
    }
    fn get(self) -> (u64, u64) {
        self.0.unwrap_or((0, 0))
    }
}

/// The chunk being filled: its records uncompressed, and per channel id the `(log_time,
/// offset)` of each of its messages.
struct OpenChunk {
    records: Vec<u8>,
    index: Vec<Vec<(u64, u64)>>,
    bounds: Bounds,
}

/// An MCAP file being written to `W`, which sees each record once, in order.
pub struct McapFile<W: Write> {
    out: W,
    /// Bytes written so far: the next record's offset.
    pos: u64,
    data_crc: crc32fast::Hasher,
    chunk: OpenChunk,
    chunk_size: usize,
    compressor: zstd::bulk::Compressor<'static>,
    compressed: Vec<u8>,
    /// Schema and channel records as written, repeated in the summary.
    schemas: Vec<Vec<u8>>,
    channels: Vec<Vec<u8>>,
    chunk_indexes: Vec<u8>,
    chunks: u32,
    metadata_indexes: Vec<u8>,
    metadata: u32,
    /// Messages per channel id (index 0 unused: ids start at 1).
    counts: Vec<u64>,
    /// The file's, from each closed chunk's.
    bounds: Bounds,
}

impl<W: Write> McapFile<W> {
    /// Start the file: magic and header. Chunks close past `chunk_size` uncompressed bytes.
    pub fn create(out: W, library: &str, zstd_level: i32, chunk_size: usize) -> io::Result<Self> {
        let mut file = Self {
            out,
            pos: 0,
            data_crc: crc32fast::Hasher::new(),
            chunk: OpenChunk {
                // Room for a chunk and the message that closes it, up to a few MiB (a huge
                // chunk size grows the buffer as it fills instead).
                records: Vec::with_capacity(chunk_size.min(4 << 20).saturating_add(64 << 10)),
                index: vec![Vec::new()],
                bounds: Bounds(None),
            },
            chunk_size,
            compressor: zstd::bulk::Compressor::new(zstd_level)?,
            compressed: Vec::new(),
            schemas: Vec::new(),
            channels: Vec::new(),
            chunk_indexes: Vec::new(),
            chunks: 0,
            metadata_indexes: Vec::new(),
            metadata: 0,
            counts: vec![0],
            bounds: Bounds(None),
        };
        file.write_out(MAGIC)?;
        let header = record(op::HEADER, |b| {
            put_str(b, "");
            put_str(b, library);
        });
        file.write_out(&header)?;
        Ok(file)
    }

    fn write_out(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.out.write_all(bytes)?;
        self.data_crc.update(bytes);
        self.pos += bytes.len() as u64;
        Ok(())
    }

    /// A schema, written at once outside any chunk; its id (from 1).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        let id = next_id(self.schemas.len(), "schemas")?;
        let rec = record(op::SCHEMA, |b| {
            b.extend_from_slice(&id.to_le_bytes());
            put_str(b, name);
            put_str(b, encoding);
            b.extend_from_slice(&(data.len() as u32).to_le_bytes());
            b.extend_from_slice(data);
        });
        self.write_out(&rec)?;
        self.schemas.push(rec);
        Ok(id)
    }

    /// A channel of schema `schema_id` (0: none), written at once outside any chunk; its id
    /// (from 1).
    pub fn add_channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        message_encoding: &str,
    ) -> io::Result<u16> {
        let id = next_id(self.channels.len(), "channels")?;
        let rec = record(op::CHANNEL, |b| {
            b.extend_from_slice(&id.to_le_bytes());
            b.extend_from_slice(&schema_id.to_le_bytes());
            put_str(b, topic);
            put_str(b, message_encoding);
            put_str_map(b, &BTreeMap::new());
        });
        self.write_out(&rec)?;
        self.channels.push(rec);
        self.chunk.index.push(Vec::new());
        self.counts.push(0);
        Ok(id)
    }

    /// One message on a channel [`McapFile::add_channel`] returned. The open chunk closes
    /// first if it is already past the chunk size.
    pub fn message(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> io::Result<()> {
        let Some(count) = self
            .counts
            .get_mut(usize::from(channel))
            .filter(|_| channel > 0)
        else {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("message on channel {channel}, which was never added"),
            ));
        };
        *count += 1;
        if self.chunk.records.len() >= self.chunk_size {
            self.close_chunk()?;
        }
        let c = &mut self.chunk;
        c.index[usize::from(channel)].push((log_time, c.records.len() as u64));
        c.bounds.add(log_time);
        c.records.push(op::MESSAGE);
        c.records
            .extend_from_slice(&((22 + data.len()) as u64).to_le_bytes());
        c.records.extend_from_slice(&channel.to_le_bytes());
        c.records.extend_from_slice(&sequence.to_le_bytes());
        c.records.extend_from_slice(&log_time.to_le_bytes());
        c.records.extend_from_slice(&publish_time.to_le_bytes());
        c.records.extend_from_slice(data);
        Ok(())
    }

    /// A metadata record (outside chunks: the open one closes first).
    pub fn metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> io::Result<()> {
        self.close_chunk()?;
        let rec = record(op::METADATA, |b| {
            put_str(b, name);
            put_str_map(b, map);
        });
        let offset = self.pos;
        self.write_out(&rec)?;
        self.metadata += 1;
        let index = record(op::METADATA_INDEX, |b| {
            b.extend_from_slice(&offset.to_le_bytes());
            b.extend_from_slice(&(rec.len() as u64).to_le_bytes());
            put_str(b, name);
        });
        self.metadata_indexes.extend_from_slice(&index);
        Ok(())
    }

    /// Close the open chunk (if it holds a message) and flush `W`.
    pub fn flush(&mut self) -> io::Result<()> {
        self.close_chunk()?;
        self.out.flush()
    }

    /// The open chunk, compressed in one call, then its message indexes.
    fn close_chunk(&mut self) -> io::Result<()> {
        if self.chunk.records.is_empty() {
            return Ok(());
        }
        let mut records = std::mem::take(&mut self.chunk.records);
        let mut compressed = std::mem::take(&mut self.compressed);
        compressed.clear();
        compressed.reserve(zstd::zstd_safe::compress_bound(records.len()));
        let written = self
            .compressor
            .compress_to_buffer(&records, &mut compressed)
            .and_then(|_| self.write_chunk(&records, &compressed));
        if let Some((first, last)) = self.chunk.bounds.0 {
            self.bounds.add(first);
            self.bounds.add(last);
        }
        // The buffers stay for the next chunk whatever happened.
        records.clear();
        self.chunk.records = records;
        self.compressed = compressed;
        self.chunk.bounds = Bounds(None);
        for entries in &mut self.chunk.index {
            entries.clear();
        }
        written
    }

    fn write_chunk(&mut self, records: &[u8], compressed: &[u8]) -> io::Result<()> {
        let (start, end) = self.chunk.bounds.get();
        let chunk_start = self.pos;
        let mut head = Vec::with_capacity(64);
        head.push(op::CHUNK);
        let len = 8 * 3 + 4 + 4 + COMPRESSION.len() + 8 + compressed.len();
        for v in [len as u64, start, end, records.len() as u64] {
            head.extend_from_slice(&v.to_le_bytes());
        }
        head.extend_from_slice(&crc32fast::hash(records).to_le_bytes());
        put_str(&mut head, COMPRESSION);
        head.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
        self.write_out(&head)?;
        self.write_out(compressed)?;
        let chunk_length = self.pos - chunk_start;
        let indexes_start = self.pos;
        let mut indexes = Vec::new();
        let mut offsets = Vec::new();
        for (id, entries) in self.chunk.index.iter().enumerate().skip(1) {
            if entries.is_empty() {
                continue;
            }
            let id = id as u16;
            offsets.push((id, indexes_start + indexes.len() as u64));
            indexes.extend_from_slice(&record(op::MESSAGE_INDEX, |b| {
                b.extend_from_slice(&id.to_le_bytes());
                b.extend_from_slice(&((entries.len() * 16) as u32).to_le_bytes());
                for (t, offset) in entries {
                    b.extend_from_slice(&t.to_le_bytes());
                    b.extend_from_slice(&offset.to_le_bytes());
                }
            }));
        }
        self.write_out(&indexes)?;
        let index = record(op::CHUNK_INDEX, |b| {
            for v in [start, end, chunk_start, chunk_length] {
                b.extend_from_slice(&v.to_le_bytes());
            }
            put_id_map(b, &offsets);
            b.extend_from_slice(&(indexes.len() as u64).to_le_bytes());
            put_str(b, COMPRESSION);
            b.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
            b.extend_from_slice(&(records.len() as u64).to_le_bytes());
        });
        self.chunk_indexes.extend_from_slice(&index);
        self.chunks += 1;
        Ok(())
    }

    /// Data end, summary, footer, magic; `W` back, flushed, and the number of chunks.
    pub fn finish(mut self) -> io::Result<(W, u32)> {
        self.close_chunk()?;
        let crc = self.data_crc.clone().finalize();
        let data_end = record(op::DATA_END, |b| b.extend_from_slice(&crc.to_le_bytes()));
        self.write_out(&data_end)?;
        let summary_start = self.pos;
        let mut summary = Vec::new();
        let mut offsets = Vec::new();
        let (start, end) = self.bounds.get();
        let counts: Vec<(u16, u64)> = (1..self.counts.len())
            .filter(|&id| self.counts[id] > 0)
            .map(|id| (id as u16, self.counts[id]))
            .collect();
        let statistics = record(op::STATISTICS, |b| {
            b.extend_from_slice(&self.counts.iter().sum::<u64>().to_le_bytes());
            b.extend_from_slice(&(self.schemas.len() as u16).to_le_bytes());
            for v in [self.channels.len() as u32, 0, self.metadata, self.chunks] {
                b.extend_from_slice(&v.to_le_bytes());
            }
            b.extend_from_slice(&start.to_le_bytes());
            b.extend_from_slice(&end.to_le_bytes());
            put_id_map(b, &counts);
        });
        let groups = [
            (op::SCHEMA, self.schemas.concat()),
            (op::CHANNEL, self.channels.concat()),
            (op::STATISTICS, statistics),
            (op::CHUNK_INDEX, std::mem::take(&mut self.chunk_indexes)),
            (
                op::METADATA_INDEX,
                std::mem::take(&mut self.metadata_indexes),
            ),
        ];
        for (opcode, bytes) in groups {
            if !bytes.is_empty() {
                offsets.push((
                    opcode,
                    summary_start + summary.len() as u64,
                    bytes.len() as u64,
                ));
                summary.extend_from_slice(&bytes);
            }
        }
        let summary_offset_start = summary_start + summary.len() as u64;
        for (opcode, group_start, group_length) in offsets {
            summary.extend_from_slice(&record(op::SUMMARY_OFFSET, |b| {
                b.push(opcode);
                b.extend_from_slice(&group_start.to_le_bytes());
                b.extend_from_slice(&group_length.to_le_bytes());
            }));
        }
        // The footer's CRC covers the summary and the footer up to the CRC itself.
        let mut footer = record(op::FOOTER, |b| {
            b.extend_from_slice(&summary_start.to_le_bytes());
            b.extend_from_slice(&summary_offset_start.to_le_bytes());
            b.extend_from_slice(&[0; 4]);
        });
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(&summary);
        hasher.update(&footer[..footer.len() - 4]);
        let at = footer.len() - 4;
        footer[at..].copy_from_slice(&hasher.finalize().to_le_bytes());
        self.out.write_all(&summary)?;
        self.out.write_all(&footer)?;
        self.out.write_all(MAGIC)?;
        self.out.flush()?;
        Ok((self.out, self.chunks))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    #[test]
    fn a_message_on_a_channel_never_added_is_refused_and_the_file_still_finishes() {
        let mut f = McapFile::create(Cursor::new(Vec::new()), "test", 1, 1 << 10).unwrap();
        let schema = f.add_schema("s", "protobuf", b"x").unwrap();
        let channel = f.add_channel(schema, "/a", "protobuf").unwrap();
        for bad in [0, channel + 1] {
            let err = f.message(bad, 0, 1, 1, b"m").unwrap_err();
            assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
            assert!(err.to_string().contains(&format!("channel {bad}")), "{err}");
        }
        f.message(channel, 0, 7, 7, b"m").unwrap();
        let (out, chunks) = f.finish().unwrap();
        assert_eq!(chunks, 1);
        let bytes = out.into_inner();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let stats = summary.stats.unwrap();
        assert_eq!((stats.message_count, stats.channel_count), (1, 1));
        assert_eq!((stats.message_start_time, stats.message_end_time), (7, 7));
    }

    #[test]
    fn the_channel_after_the_last_16_bit_id_is_refused() {
        let mut f = McapFile::create(io::sink(), "test", 1, 1 << 10).unwrap();
        for id in 1..=u16::MAX {
            assert_eq!(f.add_channel(0, "/c", "json").unwrap(), id);
        }
        let err = f.add_channel(0, "/c", "json").unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        assert!(err.to_string().contains("at most 65535 channels"), "{err}");
    }

    #[test]
    fn a_file_without_messages_has_no_chunk_and_reads() {
        let mut f = McapFile::create(Cursor::new(Vec::new()), "test", 1, 1 << 10).unwrap();
        f.metadata("m", &BTreeMap::from([("k".into(), "v".into())]))
            .unwrap();
        f.flush().unwrap();
        let (out, chunks) = f.finish().unwrap();
        assert_eq!(chunks, 0);
        let bytes = out.into_inner();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(summary.chunk_indexes.is_empty());
        assert_eq!(summary.metadata_indexes.len(), 1);
        assert_eq!(summary.stats.unwrap().metadata_count, 1);
    }
}
