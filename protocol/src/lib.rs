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

/// Version of the framing, carried in the top three bits of every frame's header byte: COBS,
/// header, postcard body, CRC. Every version of the message set shares it.
///
/// A frame whose framing version differs is counted and dropped.
pub const FRAME_VERSION: u8 = 1;

/// Version of the message set a board speaks, announced in its `Hello`.
///
/// Version 2 adds the board's own controller describing itself and its parameters
/// ([`Command::DescribeController`], [`Command::DescribeParam`], [`Command::SetParam`] and the
/// [`BoardFrame::Controller`] and [`BoardFrame::Param`] answers). Nothing of version 1 changed:
/// a host speaks the version the board announces, and never sends a version-1 board a frame it
/// does not know.
pub const PROTOCOL_VERSION: u8 = 2;

/// The oldest message set a host built from this crate still speaks.
pub const OLDEST_PROTOCOL_VERSION: u8 = 1;
