//! The protocol's integration tests, one binary: the wire contract (sizes, golden vectors from
//! the README), round trips, the decoder on a bad link, and the decoder fuzz campaign.

mod common;
mod corruption;
mod fuzz_campaign;
mod golden;
mod roundtrip;
mod sizes;
