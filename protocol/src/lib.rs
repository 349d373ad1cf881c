#![doc = include_str!("../README.md")]
#![cfg_attr(not(feature = "std"), no_std)]
#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod codec;
mod frames;
mod stats;

pub use codec::{
    DecodeError, Decoder, EncodeError, HEADER_BYTES, MAX_BODY, MAX_WIRE, Outcome, WireFrame, crc16,
    encode,
};
pub use frames::*;
pub use stats::{ByteStats, LinkStats};

/// Protocol version carried in the top three bits of every frame's header byte.
///
/// A frame whose version differs is counted and dropped; `Hello` carries it too so the host can
/// refuse a board that speaks another version before the first trial.
pub const PROTOCOL_VERSION: u8 = 1;
