//! The hilrig catalog and batches.
//!
//! - [`catalog`]: the catalog of trials, which is also the queue, and the persistent e-stop
//!   latch, in a SQLite file or a PostgreSQL database.
//! - [`db`], [`schema`]: the SQL both backends run, and the one set of migrations.
//! - [`batch`]: batch plans, their runs (resumable after a crash), statistics and reports.
//! - [`queue`]: the one interface every way of flying trials claims from, and the one way a
//!   claim is flown and recorded.
//! - [`progress`]: progress bars and log lines on one terminal.

#![warn(missing_docs)]
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod batch;
pub mod catalog;
#[cfg(any(test, feature = "testing"))]
pub mod conformance;
pub mod db;
pub mod progress;
pub mod queue;
pub mod schema;
