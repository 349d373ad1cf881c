//! The reliability campaign, one test binary (docs/reliability.md gives each invariant and the
//! command that runs it, docs/log/ the figures): hostile HTTP input, a soak under many viewers,
//! `kill -9` of the server during a batch, and stopping on a signal.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

#[path = "../common/mod.rs"]
mod common;

mod estop_load;
mod faults;
mod hostile_http;
mod kill;
mod openapi_fuzz;
mod shutdown;
mod soak;
