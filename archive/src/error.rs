//! Error types of the archive.

use std::path::PathBuf;

/// Writing or reading a trial archive failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ArchiveError {
    /// The file could not be created, opened, written or read.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done ("creating", "reading", ...).
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The recorder's writer thread has stopped (after an error, reported by
    /// [`crate::Recorder::finish`]), so records can no longer be queued.
    #[error("the archive writer thread for {path} has stopped")]
    WriterStopped {
        /// The file.
        path: PathBuf,
    },
    /// The writer thread panicked.
    #[error("the archive writer thread for {path} panicked")]
    WriterPanicked {
        /// The file.
        path: PathBuf,
    },
    /// The file is not an MCAP file, or is damaged before its first whole chunk.
    #[error("{path} is not a readable MCAP file: {reason}")]
    NotAnArchive {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// Drawing a figure failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FigureError {
    /// The archive holds no period to plot.
    #[error("the archive has no periods to plot")]
    NoPeriods,
    /// The output extension is neither `.png` nor `.svg`.
    #[error("unsupported figure format {path}: use .png or .svg")]
    UnsupportedFormat {
        /// The requested output.
        path: PathBuf,
    },
    /// Width or height is zero or too large to allocate.
    #[error("figure size {width}×{height} is out of range (1..=8192 pixels each side)")]
    BadSize {
        /// Requested width in pixels.
        width: u32,
        /// Requested height in pixels.
        height: u32,
    },
    /// plotters failed while drawing or encoding.
    #[error("drawing the figure: {message}")]
    Draw {
        /// plotters' error, as text (its error type is generic over the backend).
        message: String,
    },
}
