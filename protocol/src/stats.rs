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
