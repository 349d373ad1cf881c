//! The dashboard server's API, one test binary (each file a module): trials, batches, the live
//! WebSocket, the headers of every response, and Foxglove live. Requests go through the router
//! with `tower::ServiceExt::oneshot` (no socket) unless the module says otherwise.

#[path = "../common/mod.rs"]
mod common;

mod batches;
mod foxglove;
mod headers;
mod trials;
mod ws;
