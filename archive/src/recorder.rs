//! The recorder: the control thread hands records to a bounded queue, a writer thread encodes
//! them and writes the MCAP file. Nothing here runs on the control thread but a `send`.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::error::ArchiveError;
use crate::foxglove::FoxgloveChannels;
use crate::mcap_file::McapFile;
use crate::proto::messages::{self, EVENTS, TOPICS, Topic};
use crate::proto::wire::Encoder;
use crate::proto::{PERIOD_TOPICS, descriptor_set};
use crate::records::{ArchiveSummary, EventRecord, PeriodRecord, TrialMetadata};

/// How long the writer thread sleeps when the queue is empty. At 1 kHz real time a period
/// waits at most this long; at 100× real time the queue never runs dry.
const POLL_INTERVAL: Duration = Duration::from_millis(1);

/// Name of the metadata record written at [`Recorder::finish`].
pub const SUMMARY_RECORD_NAME: &str = "hilrig.summary";

/// How the recorder writes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecorderOptions {
    /// The open chunk is closed (and the file flushed) at least this often in wall time, so a
    /// crash loses at most this much.
    pub flush_interval: Duration,
    /// zstd level of the chunks: negative levels are zstd's fast ones, 1 and above trade
    /// speed for size (see the README's bench).
    pub zstd_level: i32,
    /// Records queued between the control thread and the writer; a full queue blocks the
    /// sender rather than dropping a record.
    pub queue_capacity: usize,
    /// Target uncompressed chunk size.
    pub chunk_size_bytes: u64,
    /// Also write Foxglove's well-known schemas (`/foxglove/tf`, `/foxglove/scene`,
    /// `/foxglove/log`; see `crate::foxglove`).
    pub foxglove: bool,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            flush_interval: Duration::from_secs(1),
            // zstd's fast level -3: 1.5-2× the writer's speed of level 1 for ~8 % more disk,
            // so a recorded trial keeps the pace of an unrecorded one on two cores.
            zstd_level: -3,
            queue_capacity: 4096,
            chunk_size_bytes: 1 << 20,
            foxglove: true,
        }
    }
}

// Periods travel by value: boxing would put an allocation on the control thread per period.
#[expect(clippy::large_enum_variant, reason = "no allocation per period")]
enum Command {
    Period(PeriodRecord),
    Event(EventRecord),
    Metadata(String, BTreeMap<String, String>),
    Finish,
}

/// A clonable sender for other threads (e.g. one relaying the board's log lines).
#[derive(Clone)]
pub struct RecorderHandle {
    tx: SyncSender<Command>,
    failed: Arc<AtomicBool>,
    path: Arc<PathBuf>,
}

impl std::fmt::Debug for RecorderHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecorderHandle")
            .field("path", &self.path)
            .field("failed", &self.failed())
            .finish_non_exhaustive()
    }
}

impl RecorderHandle {
    fn send(&self, command: Command) -> Result<(), ArchiveError> {
        self.tx
            .send(command)
            .map_err(|_| ArchiveError::WriterStopped {
                path: self.path.as_ref().clone(),
            })
    }

    /// Queues one period; blocks while the queue is full so nothing is lost.
    pub fn period(&self, period: PeriodRecord) -> Result<(), ArchiveError> {
        self.send(Command::Period(period))
    }

    /// Queues one event; blocks while the queue is full.
    pub fn event(&self, event: EventRecord) -> Result<(), ArchiveError> {
        self.send(Command::Event(event))
    }

    /// Queues a metadata record written in the next chunk (things learnt after the file was
    /// opened, such as the board's `Hello`).
    pub fn metadata(&self, name: &str, map: BTreeMap<String, String>) -> Result<(), ArchiveError> {
        self.send(Command::Metadata(name.to_string(), map))
    }

    /// The writer thread hit an error; [`Recorder::finish`] returns it.
    pub fn failed(&self) -> bool {
        self.failed.load(Ordering::Relaxed)
    }
}

/// Writes one trial to one MCAP file from its own thread.
#[derive(Debug)]
pub struct Recorder {
    handle: RecorderHandle,
    thread: JoinHandle<Result<ArchiveSummary, ArchiveError>>,
}

type Out = McapFile<BufWriter<File>>;

/// An I/O error writing `path`.
fn write_err(path: &Path) -> impl FnOnce(std::io::Error) -> ArchiveError {
    let path = path.to_path_buf();
    move |source| ArchiveError::Io {
        action: "writing",
        path,
        source,
    }
}

/// Create `path` and start an MCAP file in it with the recorder's compression and chunking.
fn open_writer(path: &Path, options: &RecorderOptions) -> Result<Out, ArchiveError> {
    let file = File::create(path).map_err(|source| ArchiveError::Io {
        action: "creating",
        path: path.to_path_buf(),
        source,
    })?;
    McapFile::create(
        BufWriter::with_capacity(1 << 16, file),
        concat!("hilrig-archive/", env!("CARGO_PKG_VERSION")),
        options.zstd_level,
        usize::try_from(options.chunk_size_bytes).unwrap_or(usize::MAX),
    )
    .map_err(write_err(path))
}

/// The trial's metadata, then every schema and channel (ours, and Foxglove's if asked for),
/// all outside any chunk and on disk before the first period: the channel id of each of
/// [`TOPICS`], and Foxglove's channels.
fn write_preamble(
    writer: &mut Out,
    path: &Path,
    metadata: &TrialMetadata,
    options: &RecorderOptions,
) -> Result<([u16; TOPICS.len()], Option<FoxgloveChannels>), ArchiveError> {
    writer
        .metadata(TrialMetadata::RECORD_NAME, &metadata.to_map())
        .map_err(write_err(path))?;
    let descriptor = descriptor_set();
    let mut channel_ids = [0u16; TOPICS.len()];
    for (id, topic) in channel_ids.iter_mut().zip(TOPICS) {
        let schema_name = format!("{}.{}", messages::PACKAGE, topic.message);
        let schema = writer
            .add_schema(&schema_name, "protobuf", &descriptor)
            .map_err(write_err(path))?;
        *id = writer
            .add_channel(schema, topic.topic, "protobuf")
            .map_err(write_err(path))?;
    }
    let arm_m = metadata.extra.get("arm_m").and_then(|a| a.parse().ok());
    let foxglove = if options.foxglove {
        Some(FoxgloveChannels::add(writer, arm_m).map_err(write_err(path))?)
    } else {
        None
    };
    writer.flush().map_err(write_err(path))?;
    Ok((channel_ids, foxglove))
}

impl Recorder {
    /// Creates `path` with default [`RecorderOptions`]; see [`Recorder::create_with`].
    pub fn create(path: impl AsRef<Path>, metadata: &TrialMetadata) -> Result<Self, ArchiveError> {
        Self::create_with(path, metadata, &RecorderOptions::default())
    }

    /// Creates `path`, writes header, schemas, channels and the trial metadata (so errors of
    /// the file itself surface here), then starts the writer thread.
    pub fn create_with(
        path: impl AsRef<Path>,
        metadata: &TrialMetadata,
        options: &RecorderOptions,
    ) -> Result<Self, ArchiveError> {
        let path = path.as_ref().to_path_buf();
        let mut writer = open_writer(&path, options)?;
        let (channel_ids, foxglove) = write_preamble(&mut writer, &path, metadata, options)?;

        let (tx, rx) = sync_channel(options.queue_capacity.max(1));
        let failed = Arc::new(AtomicBool::new(false));
        let state = WriterState {
            writer,
            path: path.clone(),
            channel_ids,
            foxglove,
            foxglove_sequence: 0,
            encoder: Encoder::default(),
            flush_interval: options.flush_interval,
            periods: 0,
            events: 0,
            messages: 0,
        };
        let thread_failed = Arc::clone(&failed);
        let thread = std::thread::Builder::new()
            .name("hilrig-archive".into())
            .spawn(move || {
                let result = state.run(&rx);
                if result.is_err() {
                    thread_failed.store(true, Ordering::Relaxed);
                }
                result
            })
            .map_err(|source| ArchiveError::Io {
                action: "spawning the writer thread for",
                path: path.clone(),
                source,
            })?;
        Ok(Self {
            handle: RecorderHandle {
                tx,
                failed,
                path: Arc::new(path),
            },
            thread,
        })
    }

    /// Queues one period; blocks while the queue is full so nothing is lost.
    pub fn period(&self, period: PeriodRecord) -> Result<(), ArchiveError> {
        self.handle.period(period)
    }

    /// Queues one event; blocks while the queue is full.
    pub fn event(&self, event: EventRecord) -> Result<(), ArchiveError> {
        self.handle.event(event)
    }

    /// The writer thread hit an error; [`Recorder::finish`] returns it.
    pub fn failed(&self) -> bool {
        self.handle.failed()
    }

    /// A sender for other threads. Records they queue after [`Recorder::finish`] are refused.
    pub fn handle(&self) -> RecorderHandle {
        self.handle.clone()
    }

    /// Writes everything queued, the summary section and the footer; joins the writer thread.
    pub fn finish(self) -> Result<ArchiveSummary, ArchiveError> {
        let path = self.handle.path.as_ref().clone();
        // A send error means the thread already stopped; its result says why.
        let _ = self.handle.tx.send(Command::Finish);
        self.thread
            .join()
            .map_err(|_| ArchiveError::WriterPanicked { path })?
    }
}

struct WriterState {
    writer: Out,
    path: PathBuf,
    channel_ids: [u16; TOPICS.len()],
    foxglove: Option<FoxgloveChannels>,
    foxglove_sequence: u32,
    encoder: Encoder,
    flush_interval: Duration,
    periods: u64,
    events: u64,
    messages: u64,
}

impl WriterState {
    fn run(mut self, rx: &Receiver<Command>) -> Result<ArchiveSummary, ArchiveError> {
        let mut last_flush = Instant::now();
        let mut dirty = false;
        loop {
            // Polling instead of a blocking recv: a sender only pays a futex wake when a
            // receiver is parked, and on the control thread that syscall per period would cost
            // more than the send itself.
            match rx.try_recv() {
                Ok(Command::Period(p)) => {
                    self.write_period(&p)?;
                    dirty = true;
                }
                Ok(Command::Event(e)) => {
                    self.write_event(&e)?;
                    dirty = true;
                }
                Ok(Command::Metadata(name, metadata)) => {
                    self.writer
                        .metadata(&name, &metadata)
                        .map_err(write_err(&self.path))?;
                    dirty = true;
                }
                // Dropping the recorder without finish still leaves a complete file.
                Ok(Command::Finish) | Err(TryRecvError::Disconnected) => break,
                Err(TryRecvError::Empty) => std::thread::sleep(POLL_INTERVAL),
            }
            if last_flush.elapsed() >= self.flush_interval {
                if dirty {
                    self.writer.flush().map_err(write_err(&self.path))?;
                    dirty = false;
                }
                last_flush = Instant::now();
            }
        }
        self.finish()
    }

    fn write(&mut self, channel: u16, sequence: u32, t_ns: u64) -> Result<(), ArchiveError> {
        self.writer
            .message(channel, sequence, t_ns, t_ns, &self.encoder.buf)
            .map_err(write_err(&self.path))?;
        self.messages += 1;
        Ok(())
    }

    fn write_period(&mut self, p: &PeriodRecord) -> Result<(), ArchiveError> {
        // MCAP sequence numbers are u32; k wraps after 49 days at 1 kHz, and `k` in the
        // message body stays exact.
        let sequence = p.k as u32;
        for (index, topic) in PERIOD_TOPICS.iter().enumerate() {
            if messages::encode_period(&mut self.encoder, *topic, p) {
                self.write(self.channel_ids[index], sequence, p.t_sim_ns)?;
            }
        }
        let viz = self
            .foxglove
            .as_mut()
            .map(|f| f.period(p))
            .unwrap_or_default();
        for (channel_id, bytes) in viz {
            self.write_foxglove(channel_id, p.t_sim_ns, &bytes)?;
        }
        self.periods += 1;
        Ok(())
    }

    fn write_foxglove(
        &mut self,
        channel_id: u16,
        t_ns: u64,
        bytes: &[u8],
    ) -> Result<(), ArchiveError> {
        let sequence = self.foxglove_sequence;
        self.foxglove_sequence = self.foxglove_sequence.wrapping_add(1);
        self.writer
            .message(channel_id, sequence, t_ns, t_ns, bytes)
            .map_err(write_err(&self.path))?;
        self.messages += 1;
        Ok(())
    }

    fn write_event(&mut self, e: &EventRecord) -> Result<(), ArchiveError> {
        messages::encode_event(&mut self.encoder, e);
        let channel = self.channel_ids[topic_index(EVENTS)];
        self.write(channel, self.events as u32, e.t_sim_ns)?;
        if let Some((channel_id, bytes)) = self.foxglove.as_mut().and_then(|f| f.event(e)) {
            self.write_foxglove(channel_id, e.t_sim_ns, &bytes)?;
        }
        self.events += 1;
        Ok(())
    }

    fn finish(mut self) -> Result<ArchiveSummary, ArchiveError> {
        let summary = BTreeMap::from([
            ("periods".to_string(), self.periods.to_string()),
            ("events".to_string(), self.events.to_string()),
            ("messages".to_string(), self.messages.to_string()),
        ]);
        self.writer
            .metadata(SUMMARY_RECORD_NAME, &summary)
            .map_err(write_err(&self.path))?;
        let (out, chunks) = self.writer.finish().map_err(write_err(&self.path))?;
        let file = out
            .into_inner()
            .map_err(|e| e.into_error())
            .map_err(write_err(&self.path))?;
        let bytes = file
            .metadata()
            .map_err(|source| ArchiveError::Io {
                action: "measuring",
                path: self.path.clone(),
                source,
            })?
            .len();
        Ok(ArchiveSummary {
            path: self.path,
            bytes,
            messages: self.messages,
            periods: self.periods,
            events: self.events,
            chunks: u64::from(chunks),
        })
    }
}

fn topic_index(topic: Topic) -> usize {
    TOPICS.iter().position(|t| *t == topic).unwrap_or(0)
}
