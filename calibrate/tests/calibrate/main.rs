//! The crate's integration tests, one binary: one module a subject.

mod bifilar;
mod common;
mod fits;
mod malformed;
mod no_flags;
mod profile;
mod report;
