//! Counters kept by a [`crate::Decoder`].

use serde::{Deserialize, Serialize};

/// What one side of a link has heard: good frames and every kind of bad frame, each counted once.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkStats {
    /// Frames that decoded and passed every check.
    pub frames_ok: u32,
    /// Frames whose CRC-16 did not match.
    pub crc_errors: u32,
    /// Byte runs between delimiters that were not valid COBS.
    pub cobs_errors: u32,
    /// Byte runs longer than [`crate::MAX_WIRE`] before a delimiter.
    pub oversize: u32,
    /// Frames with a valid CRC whose kind this side does not know.
    pub unknown_kind: u32,
    /// Frames with a valid CRC from another protocol version.
    pub version_mismatch: u32,
    /// Frames with a valid CRC and kind whose body did not deserialize (or had trailing bytes).
    pub malformed: u32,
}

impl LinkStats {
    /// All bad frames, whatever the reason.
    pub fn bad_frames(&self) -> u32 {
        self.crc_errors
            .saturating_add(self.cobs_errors)
            .saturating_add(self.oversize)
            .saturating_add(self.unknown_kind)
            .saturating_add(self.version_mismatch)
            .saturating_add(self.malformed)
    }
}

/// Where the bytes given to a [`crate::Decoder`] went, from [`crate::Decoder::byte_stats`].
///
/// Every byte pushed since the decoder was made is in exactly one field, so [`Self::total`]
/// equals the number of bytes pushed, after any byte (until the counters wrap at 2⁶⁴). A
/// frame's delimiter counts with the frame it ends. The fields:
///
/// - `decoded`: runs that gave [`crate::Outcome::Frame`], each with its delimiter.
/// - `corrupt`: runs that gave [`crate::Outcome::Error`] for any reason but `Oversize`, each
///   with its delimiter; and the first [`crate::MAX_WIRE`] non-zero bytes of every oversize run
///   (the longest run the decoder keeps, and the byte that did not fit).
/// - `resync`: bytes skipped while waiting for a delimiter: the rest of every oversize run and
///   the delimiter that ends it; delimiters that end no frame (back-to-back `0x00`, a sender's
///   flush); a partial frame dropped by [`crate::Decoder::clear`].
/// - `pending`: the unfinished frame held now, waiting for its delimiter.
///
/// An oversize run's first `MAX_WIRE` bytes move from `pending` to `corrupt` on the byte that
/// does not fit, so `corrupt` counts them before [`LinkStats::oversize`] counts the run (at its
/// delimiter, when [`crate::DecodeError::Oversize`] is reported).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ByteStats {
    /// Bytes of good frames, delimiters included: for a clean stream, the sum of what
    /// [`crate::encode`] returned.
    pub decoded: u64,
    /// Bytes of frames rejected as bad (delimiters included), and the bytes that proved a run
    /// oversize.
    pub corrupt: u64,
    /// Bytes skipped without being judged as part of any frame: the tail of an oversize run up to
    /// and including its delimiter, lone delimiters, and partial frames dropped by `clear`.
    pub resync: u64,
    /// Bytes of the unfinished frame in the decoder's buffer (0 after a delimiter and while
    /// skipping an oversize run).
    pub pending: u64,
}

impl ByteStats {
    /// All four fields: the number of bytes pushed (modulo 2⁶⁴).
    pub fn total(&self) -> u64 {
        self.decoded
            .wrapping_add(self.corrupt)
            .wrapping_add(self.resync)
            .wrapping_add(self.pending)
    }
}
