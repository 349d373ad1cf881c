//! The crate's integration tests, one binary: one module a subject.

mod common;
mod descriptor;
mod figure;
mod layout;
mod python;
mod roundtrip;
