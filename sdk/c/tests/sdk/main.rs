//! The crate's integration tests, one binary: one module a subject.

mod api;
mod c_board;
mod common;
mod differential;
mod header;
