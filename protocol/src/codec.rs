//! Framing: `header ‖ postcard body ‖ CRC-16` → COBS → `0x00`.
//!
//! The header byte is `version << 5 | kind`. The CRC is CRC-16/CCITT-FALSE (poly 0x1021,
//! init 0xFFFF), little-endian, over header and body. Its Hamming distance of 4 covers every frame
//! this protocol sends (all are far below the 32 751-bit limit), so any 1–3 bit error and any
//! burst up to 16 bits is caught; CRC-32C would add two bytes to every frame, 9 % of an `Imu`
//! frame, for a guarantee the link does not need.

use core::marker::PhantomData;

use crate::FRAME_VERSION;
use crate::stats::{ByteStats, LinkStats};

/// Bytes before the body.
pub const HEADER_BYTES: usize = 1;
/// Largest postcard body of any frame.
pub const MAX_BODY: usize = 96;
const CRC_BYTES: usize = 2;
const MAX_RAW: usize = HEADER_BYTES + MAX_BODY + CRC_BYTES;
const MAX_COBS: usize = cobs::max_encoding_length(MAX_RAW);
/// Largest frame on the wire, delimiter included.
pub const MAX_WIRE: usize = MAX_COBS + 1;

/// Slice-by-16 tables on the host (8 KiB, ~4× faster on the rig's hot path, where the CRC was
/// a sixth of an in-process trial's time); one 512-byte table on the board, where flash and cache
/// matter more than a few hundred ns per frame. Same polynomial, same results.
#[cfg(feature = "std")]
type CrcTables = crc::Table<16>;
#[cfg(not(feature = "std"))]
type CrcTables = crc::Table<1>;

// A `static`, not a `const`: a const item is a fresh value at every use.
static CRC16: crc::Crc<u16, CrcTables> = crc::Crc::<u16, CrcTables>::new(&crc::CRC_16_IBM_3740);

/// CRC-16/CCITT-FALSE of `bytes` (check value of `b"123456789"` is 0x29B1).
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// A frame type the codec can carry: one header kind per variant, a postcard body.
pub trait WireFrame: Sized {
    /// Header kind (five bits).
    fn kind(&self) -> u8;
    /// Write the body into `out`; returns its length.
    fn encode_body(&self, out: &mut [u8]) -> Result<usize, postcard::Error>;
    /// Parse a body of header kind `kind`.
    fn decode_body(kind: u8, body: &[u8]) -> Result<Self, DecodeError>;
}

/// Why a frame could not be written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum EncodeError {
    /// The body is larger than [`MAX_BODY`] (a bug in a frame definition).
    BodyTooLarge,
    /// `out` is shorter than the encoded frame; [`MAX_WIRE`] always suffices.
    BufferTooSmall,
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::BodyTooLarge => write!(f, "frame body exceeds {MAX_BODY} bytes"),
            Self::BufferTooSmall => write!(f, "output buffer shorter than the encoded frame"),
        }
    }
}

impl core::error::Error for EncodeError {}

/// Encode `frame` into `out`, delimiter included; returns the number of bytes written.
pub fn encode<F: WireFrame>(frame: &F, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut raw = [0u8; MAX_RAW];
    raw[0] = (FRAME_VERSION << 5) | (frame.kind() & 0x1f);
    let body_len = frame
        .encode_body(&mut raw[HEADER_BYTES..HEADER_BYTES + MAX_BODY])
        .map_err(|_| EncodeError::BodyTooLarge)?;
    let n = HEADER_BYTES + body_len;
    let crc = crc16(&raw[..n]).to_le_bytes();
    raw[n..n + CRC_BYTES].copy_from_slice(&crc);
    let n = n + CRC_BYTES;
    let written = cobs::try_encode(&raw[..n], out).map_err(|_| EncodeError::BufferTooSmall)?;
    let delimiter = out.get_mut(written).ok_or(EncodeError::BufferTooSmall)?;
    *delimiter = 0;
    Ok(written + 1)
}

/// Why a received frame was dropped. Each is counted in [`LinkStats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum DecodeError {
    /// The bytes between delimiters were not valid COBS (or too short to hold header and CRC).
    Cobs,
    /// CRC mismatch.
    Crc {
        /// CRC carried by the frame.
        received: u16,
        /// CRC computed over header and body.
        computed: u16,
    },
    /// More than [`MAX_WIRE`] bytes without a delimiter; dropped up to the next one.
    Oversize,
    /// A kind this side does not know.
    UnknownKind(u8),
    /// Another framing version ([`crate::FRAME_VERSION`]).
    VersionMismatch {
        /// The version in the frame's header.
        received: u8,
    },
    /// The body did not parse as its kind, or had bytes left over.
    Malformed,
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Cobs => write!(f, "invalid COBS"),
            Self::Crc { received, computed } => {
                write!(
                    f,
                    "CRC mismatch: frame says {received:#06x}, bytes give {computed:#06x}"
                )
            }
            Self::Oversize => write!(f, "frame longer than {MAX_WIRE} bytes"),
            Self::UnknownKind(k) => write!(f, "unknown frame kind {k:#04x}"),
            Self::VersionMismatch { received } => {
                write!(f, "framing version {received}, expected {FRAME_VERSION}")
            }
            Self::Malformed => write!(f, "malformed frame body"),
        }
    }
}

impl core::error::Error for DecodeError {}

/// What one byte did to the [`Decoder`].
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome<F> {
    /// Byte stored (or skipped while dropping an oversize frame); no frame ended.
    Pending,
    /// A delimiter ended a good frame.
    Frame(F),
    /// A delimiter ended a bad frame; it was counted and dropped.
    Error(DecodeError),
}

/// A fixed-size accumulator: bytes in, frames out. It never panics and never allocates; after a
/// bad frame it resynchronises at the next `0x00`.
///
/// It counts frames ([`LinkStats`]) and bytes ([`ByteStats`]): every byte pushed is in exactly
/// one of the byte counters, so a caller that counts what it pushed can check nothing was lost.
#[derive(Debug, Clone)]
pub struct Decoder<F> {
    buf: [u8; MAX_COBS],
    /// Bytes in `buf`; 0 while `overflowed` (they were counted as corrupt).
    len: usize,
    overflowed: bool,
    stats: LinkStats,
    /// `pending` stays 0 here: it is `len`, filled in by `byte_stats`.
    bytes: ByteStats,
    _frame: PhantomData<fn() -> F>,
}

impl<F: WireFrame> Default for Decoder<F> {
    fn default() -> Self {
        Self::new()
    }
}

impl<F: WireFrame> Decoder<F> {
    /// An empty decoder.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_COBS],
            len: 0,
            overflowed: false,
            stats: LinkStats {
                frames_ok: 0,
                crc_errors: 0,
                cobs_errors: 0,
                oversize: 0,
                unknown_kind: 0,
                version_mismatch: 0,
                malformed: 0,
            },
            bytes: ByteStats {
                decoded: 0,
                corrupt: 0,
                resync: 0,
                pending: 0,
            },
            _frame: PhantomData,
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// Where the bytes pushed so far went; [`ByteStats::total`] is their number.
    pub fn byte_stats(&self) -> ByteStats {
        ByteStats {
            pending: self.len as u64,
            ..self.bytes
        }
    }

    /// Forget a partial frame (the counters stay; its bytes move from `pending` to `resync`).
    pub fn clear(&mut self) {
        self.bytes.resync = self.bytes.resync.wrapping_add(self.len as u64);
        self.len = 0;
        self.overflowed = false;
    }

    /// Feed one byte.
    pub fn push(&mut self, byte: u8) -> Outcome<F> {
        if byte != 0 {
            if self.overflowed {
                self.bytes.resync = self.bytes.resync.wrapping_add(1);
                return Outcome::Pending;
            }
            match self.buf.get_mut(self.len) {
                Some(slot) => {
                    *slot = byte;
                    self.len += 1;
                }
                None => {
                    // The full buffer and this byte (MAX_WIRE bytes) prove the run oversize.
                    let proof = core::mem::replace(&mut self.len, 0) + 1;
                    self.bytes.corrupt = self.bytes.corrupt.wrapping_add(proof as u64);
                    self.overflowed = true;
                }
            }
            return Outcome::Pending;
        }
        let len = core::mem::replace(&mut self.len, 0);
        if core::mem::replace(&mut self.overflowed, false) {
            self.bytes.resync = self.bytes.resync.wrapping_add(1);
            self.stats.oversize = self.stats.oversize.saturating_add(1);
            return Outcome::Error(DecodeError::Oversize);
        }
        if len == 0 {
            // Back-to-back delimiters: a sender may flush with a lone 0x00. Not an error.
            self.bytes.resync = self.bytes.resync.wrapping_add(1);
            return Outcome::Pending;
        }
        let result = self.decode(len);
        // The run and its delimiter.
        let framed = len as u64 + 1;
        let bytes = if result.is_ok() {
            &mut self.bytes.decoded
        } else {
            &mut self.bytes.corrupt
        };
        *bytes = bytes.wrapping_add(framed);
        let counter = match &result {
            Ok(_) => &mut self.stats.frames_ok,
            Err(DecodeError::Cobs) => &mut self.stats.cobs_errors,
            Err(DecodeError::Crc { .. }) => &mut self.stats.crc_errors,
            Err(DecodeError::Oversize) => &mut self.stats.oversize,
            Err(DecodeError::UnknownKind(_)) => &mut self.stats.unknown_kind,
            Err(DecodeError::VersionMismatch { .. }) => &mut self.stats.version_mismatch,
            Err(DecodeError::Malformed) => &mut self.stats.malformed,
        };
        *counter = counter.saturating_add(1);
        match result {
            Ok(f) => Outcome::Frame(f),
            Err(e) => Outcome::Error(e),
        }
    }

    /// Feed a run of bytes, calling `on_frame` for every frame (good or bad) that ends in it.
    pub fn feed(&mut self, bytes: &[u8], mut on_frame: impl FnMut(Result<F, DecodeError>)) {
        for &b in bytes {
            match self.push(b) {
                Outcome::Pending => {}
                Outcome::Frame(f) => on_frame(Ok(f)),
                Outcome::Error(e) => on_frame(Err(e)),
            }
        }
    }

    fn decode(&mut self, len: usize) -> Result<F, DecodeError> {
        let stored = self.buf.get_mut(..len).ok_or(DecodeError::Cobs)?;
        let n = cobs::decode_in_place(stored).map_err(|_| DecodeError::Cobs)?;
        let raw = stored.get(..n).ok_or(DecodeError::Cobs)?;
        if n < HEADER_BYTES + CRC_BYTES {
            return Err(DecodeError::Cobs);
        }
        let (data, crc_bytes) = raw.split_at(n - CRC_BYTES);
        let received = u16::from_le_bytes([crc_bytes[0], crc_bytes[1]]);
        let computed = crc16(data);
        if received != computed {
            return Err(DecodeError::Crc { received, computed });
        }
        let header = data[0];
        let version = header >> 5;
        if version != FRAME_VERSION {
            return Err(DecodeError::VersionMismatch { received: version });
        }
        F::decode_body(header & 0x1f, &data[HEADER_BYTES..])
    }
}
