//! The fleet crate's integration tests, one binary (`--test fleet_db`; `fleet` is the server's): its
//! catalog on PostgreSQL — the queue, the schema, TLS, and the rig's own catalog on both backends.

mod catalog_backends;
mod cluster_freeze;
mod fleet_queue;
mod fleet_schema;
mod fleet_tls;
