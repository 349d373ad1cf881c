//! The crate's integration tests, one binary: one module a subject.

mod bootstrap;
mod describe;
mod edge_cases;
mod reference;
