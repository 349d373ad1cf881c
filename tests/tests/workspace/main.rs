//! The crate's integration tests, one binary: one module a subject.

mod architecture;
mod closed_loop;
mod deploy;
mod sizes;
