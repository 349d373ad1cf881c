//! The crate's integration tests, one binary: one module a subject.

mod allan;
mod determinism;
mod dynamics;
mod schedule;
