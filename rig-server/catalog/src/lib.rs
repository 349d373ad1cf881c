//! The hilrig catalog and batches.
//!
//! - [`catalog`]: the SQLite catalog of trials, which is also the queue, and the persistent
//!   e-stop latch.
//! - [`batch`]: batch plans, their runs (resumable after a crash), statistics and reports.
//! - [`progress`]: progress bars and log lines on one terminal.

#![warn(missing_docs)]
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod batch;
pub mod catalog;
pub mod progress;
