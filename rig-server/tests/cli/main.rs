//! The `rig-server` command line end to end, through the real binary, one test binary (each file
//! a module): `batch` and `report`, and `calibrate stand`.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

mod batch;
mod calibrate;
