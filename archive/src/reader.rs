//! Reading a trial back, tolerant of a file cut short: everything up to the last whole chunk is
//! returned and `truncated` says the end was missing.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use mcap::read::{ChunkReader, LinearReader, Options};
use mcap::records::Record;
use serde::{Deserialize, Serialize};

use crate::error::ArchiveError;
use crate::proto::decode;
use crate::proto::messages::{self, TOPICS, Topic};
use crate::recorder::SUMMARY_RECORD_NAME;
use crate::records::{EventRecord, PeriodRecord, TrialMetadata};

/// One trial as read back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialArchive {
    /// The file it came from.
    pub path: PathBuf,
    /// The trial metadata record; default (empty) if the file lacks one.
    pub metadata: TrialMetadata,
    /// Every whole period, in file order.
    pub periods: Vec<PeriodRecord>,
    /// Every event, in file order.
    pub events: Vec<EventRecord>,
    /// The file ended before its footer (the rig crashed or the disk filled); the records
    /// above are those of the whole chunks before the cut.
    pub truncated: bool,
    /// Other metadata records by name (e.g. `hilrig.summary`), last one wins.
    pub other_metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Messages that failed to decode (damaged or foreign data); skipped, not fatal.
    pub undecodable_messages: u64,
}

/// Reads the trial in `path`.
pub fn read_trial(path: impl AsRef<Path>) -> Result<TrialArchive, ArchiveError> {
    let mut periods = Vec::new();
    let mut archive = read_trial_periods(path, |p| periods.push(p))?;
    archive.periods = periods;
    Ok(archive)
}

/// Reads the trial in `path`, handing each whole period to `on_period` in file order instead of
/// keeping it: the returned archive's `periods` is empty. Memory then stays at the compressed
/// file plus one chunk, where [`read_trial`] holds every period (~500 bytes each: a ten-minute
/// trial at 1 kHz is ~300 MB).
pub fn read_trial_periods(
    path: impl AsRef<Path>,
    on_period: impl FnMut(PeriodRecord),
) -> Result<TrialArchive, ArchiveError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| ArchiveError::Io {
        action: "reading",
        path: path.to_path_buf(),
        source,
    })?;
    assemble(&bytes, path, on_period)
}

/// Reads a trial from memory; `path` only names it in the result and in errors.
pub fn read_trial_bytes(bytes: &[u8], path: &Path) -> Result<TrialArchive, ArchiveError> {
    let mut periods = Vec::new();
    let mut archive = assemble(bytes, path, |p| periods.push(p))?;
    archive.periods = periods;
    Ok(archive)
}

fn assemble(
    bytes: &[u8],
    path: &Path,
    mut on_period: impl FnMut(PeriodRecord),
) -> Result<TrialArchive, ArchiveError> {
    let not_archive = |reason: String| ArchiveError::NotAnArchive {
        path: path.to_path_buf(),
        reason,
    };
    let reader = LinearReader::new_with_options(bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| not_archive(e.to_string()))?;
    let mut state = Assembler {
        archive: TrialArchive {
            path: path.to_path_buf(),
            metadata: TrialMetadata::default(),
            periods: Vec::new(),
            events: Vec::new(),
            truncated: true,
            other_metadata: BTreeMap::new(),
            undecodable_messages: 0,
        },
        topics: HashMap::new(),
        pending: None,
        on_period: &mut on_period,
    };
    let mut records_seen = 0u64;
    for record in reader {
        // A record cut short (or damaged) ends the readable part of the file.
        let Ok(record) = record else { break };
        records_seen += 1;
        match record {
            Record::Chunk { header, data } => {
                // Decompress fully first: a chunk counts only if all of it reads, so a period is
                // never half-taken from a damaged chunk.
                let Ok(inner) =
                    ChunkReader::new(header, &data).and_then(|r| r.collect::<Result<Vec<_>, _>>())
                else {
                    break;
                };
                for r in inner {
                    state.record(r);
                }
            }
            Record::Footer(_) => {
                state.archive.truncated = false;
            }
            other => state.record(other),
        }
    }
    if records_seen == 0 {
        return Err(not_archive("no MCAP header".into()));
    }
    Ok(state.archive)
}

struct Assembler<'a> {
    archive: TrialArchive,
    topics: HashMap<u16, Topic>,
    pending: Option<PeriodRecord>,
    on_period: &'a mut dyn FnMut(PeriodRecord),
}

impl Assembler<'_> {
    fn record(&mut self, record: Record<'_>) {
        match record {
            Record::Channel(channel) => {
                if let Some(topic) = TOPICS.iter().find(|t| t.topic == channel.topic) {
                    self.topics.insert(channel.id, *topic);
                }
            }
            Record::Metadata(m) => {
                if m.name == TrialMetadata::RECORD_NAME {
                    self.archive.metadata = TrialMetadata::from_map(m.metadata);
                } else {
                    self.archive.other_metadata.insert(m.name, m.metadata);
                }
            }
            Record::Message { header, data } => {
                if let Some(&topic) = self.topics.get(&header.channel_id)
                    && self.message(topic, header.log_time, &data).is_err()
                {
                    self.archive.undecodable_messages += 1;
                }
            }
            _ => {}
        }
    }

    fn message(
        &mut self,
        topic: Topic,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), crate::proto::wire::Malformed> {
        if topic == messages::EVENTS {
            let event = decode::event(data, log_time)?;
            self.archive.events.push(event);
            return Ok(());
        }
        let k = decode::period_k(data)?;
        // A period is written channel by channel with /link last; a different k means the
        // previous one lost its tail, and it is dropped rather than guessed.
        let period = match &mut self.pending {
            Some(p) if p.k == k => p,
            slot => slot.insert(decode::empty_period(k, log_time)),
        };
        match topic.message {
            "Attitude" => decode::attitude(data, period)?,
            "Rates" => decode::rates(data, period)?,
            "Imu" => decode::imu(data, period)?,
            "Actuators" => decode::actuators(data, period)?,
            "Disturbance" => decode::disturbance(data, period)?,
            "Link" => {
                decode::link(data, period)?;
                if let Some(done) = self.pending.take() {
                    (self.on_period)(done);
                }
            }
            _ => {}
        }
        Ok(())
    }
}

impl TrialArchive {
    /// The board's `cycles` field of every armed period, sorted: the control step's cost
    /// (instructions on the STM32 image under `-icount shift=0`, firmware/stm32/README.md).
    pub fn armed_step_cycles(&self) -> Vec<u16> {
        let mut c: Vec<u16> = self
            .periods
            .iter()
            .filter_map(|p| p.actuators.as_ref())
            .filter(|a| a.armed)
            .map(|a| a.cycles)
            .collect();
        c.sort_unstable();
        c
    }

    /// The `hilrig.summary` record's period count, present only in a finished file.
    pub fn recorded_periods(&self) -> Option<u64> {
        self.other_metadata
            .get(SUMMARY_RECORD_NAME)?
            .get("periods")?
            .parse()
            .ok()
    }
}
