//! The crate's integration tests, one binary: one module a subject.

mod catalog_backends;
mod fleet_queue;
mod fleet_schema;
mod fleet_tls;
