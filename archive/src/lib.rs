#![doc = include_str!("../README.md")]
#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod error;
mod figure;
pub mod foxglove;
mod mcap_file;
pub mod proto;
mod reader;
mod recorder;
mod records;

pub use error::{ArchiveError, FigureError};
pub use figure::{FigureKind, FigureOptions, onset_s, render_figure, render_overlay, render_svg};
pub use mcap_file::McapFile;
pub use proto::descriptor_set;
pub use proto::messages::{TOPICS, Topic};
pub use reader::{TrialArchive, read_trial, read_trial_bytes, read_trial_periods};
pub use recorder::{Recorder, RecorderHandle, RecorderOptions, SUMMARY_RECORD_NAME};
pub use records::{
    ActuatorsRecord, ArchiveSummary, DisturbanceRecord, EventRecord, ImuRecord, LinkRecord,
    PeriodRecord, TrialMetadata, TruthRecord, event_kind,
};
