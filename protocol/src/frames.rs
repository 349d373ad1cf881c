//! The frames. Host → board: [`HostFrame`]; board → host: [`BoardFrame`].
//!
//! Bodies are postcard. The two frames sent every control period ([`Imu`] and [`Actuators`]) use
//! fixed-width little-endian integers instead of postcard's varints, so their size on the wire
//! does not depend on the data: the link budget is a constant, not a distribution.

use serde::{Deserialize, Serialize};

use crate::codec::{DecodeError, WireFrame};

/// Fixed-width little-endian encodings for postcard (which would otherwise use varints).
mod fixed {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub mod u16le {
        use super::*;
        pub fn serialize<S: Serializer>(v: &u16, s: S) -> Result<S::Ok, S::Error> {
            v.to_le_bytes().serialize(s)
        }
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u16, D::Error> {
            <[u8; 2]>::deserialize(d).map(u16::from_le_bytes)
        }
    }
    pub mod u32le {
        use super::*;
        pub fn serialize<S: Serializer>(v: &u32, s: S) -> Result<S::Ok, S::Error> {
            v.to_le_bytes().serialize(s)
        }
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
            <[u8; 4]>::deserialize(d).map(u32::from_le_bytes)
        }
    }
    pub mod i16x3le {
        use super::*;
        pub fn serialize<S: Serializer>(v: &[i16; 3], s: S) -> Result<S::Ok, S::Error> {
            v.map(i16::to_le_bytes).serialize(s)
        }
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[i16; 3], D::Error> {
            <[[u8; 2]; 3]>::deserialize(d).map(|a| a.map(i16::from_le_bytes))
        }
    }
    pub mod u16x4le {
        use super::*;
        pub fn serialize<S: Serializer>(v: &[u16; 4], s: S) -> Result<S::Ok, S::Error> {
            v.map(u16::to_le_bytes).serialize(s)
        }
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[u16; 4], D::Error> {
            <[[u8; 2]; 4]>::deserialize(d).map(|a| a.map(u16::from_le_bytes))
        }
    }
}

/// Frame kinds: the low five bits of the header byte.
#[allow(missing_docs)]
pub mod kind {
    pub const IMU: u8 = 0x01;
    pub const STATE: u8 = 0x02;
    pub const COMMAND: u8 = 0x03;
    pub const ACTUATORS: u8 = 0x11;
    pub const ACK: u8 = 0x12;
    pub const NACK: u8 = 0x13;
    pub const HELLO: u8 = 0x14;
    pub const LOG: u8 = 0x15;
    pub const CONTROLLER: u8 = 0x16;
    pub const PARAM: u8 = 0x17;
}

mod board;
mod host;

pub use board::*;
pub use host::*;

/// Serialize `body` into `out`, postcard.
fn put<T: Serialize>(body: &T, out: &mut [u8]) -> Result<usize, postcard::Error> {
    postcard::to_slice(body, out).map(|s| s.len())
}

/// Deserialize a whole body: trailing bytes are an error, as a short body is.
fn take<'a, T: Deserialize<'a>>(body: &'a [u8]) -> Result<T, DecodeError> {
    match postcard::take_from_bytes(body) {
        Ok((v, [])) => Ok(v),
        _ => Err(DecodeError::Malformed),
    }
}

#[derive(Serialize, Deserialize)]
struct AckBody {
    id: u16,
}
#[derive(Serialize, Deserialize)]
struct NackBody {
    id: u16,
    reason: NackReason,
}

impl WireFrame for HostFrame {
    fn kind(&self) -> u8 {
        match self {
            Self::Imu(_) => kind::IMU,
            Self::State(_) => kind::STATE,
            Self::Command(_) => kind::COMMAND,
        }
    }
    fn encode_body(&self, out: &mut [u8]) -> Result<usize, postcard::Error> {
        match self {
            Self::Imu(f) => put(f, out),
            Self::State(f) => put(f, out),
            Self::Command(f) => put(f, out),
        }
    }
    fn decode_body(k: u8, body: &[u8]) -> Result<Self, DecodeError> {
        match k {
            kind::IMU => take(body).map(Self::Imu),
            kind::STATE => take(body).map(Self::State),
            kind::COMMAND => take(body).map(Self::Command),
            other => Err(DecodeError::UnknownKind(other)),
        }
    }
}

impl WireFrame for BoardFrame {
    fn kind(&self) -> u8 {
        match self {
            Self::Actuators(_) => kind::ACTUATORS,
            Self::Ack { .. } => kind::ACK,
            Self::Nack { .. } => kind::NACK,
            Self::Hello(_) => kind::HELLO,
            Self::Log(_) => kind::LOG,
            Self::Controller(_) => kind::CONTROLLER,
            Self::Param(_) => kind::PARAM,
        }
    }
    fn encode_body(&self, out: &mut [u8]) -> Result<usize, postcard::Error> {
        match self {
            Self::Actuators(f) => put(f, out),
            Self::Ack { id } => put(&AckBody { id: *id }, out),
            Self::Nack { id, reason } => put(
                &NackBody {
                    id: *id,
                    reason: *reason,
                },
                out,
            ),
            Self::Hello(f) => put(f, out),
            Self::Log(f) => put(f, out),
            Self::Controller(f) => put(f, out),
            Self::Param(f) => put(f, out),
        }
    }
    fn decode_body(k: u8, body: &[u8]) -> Result<Self, DecodeError> {
        match k {
            kind::ACTUATORS => take(body).map(Self::Actuators),
            kind::ACK => take::<AckBody>(body).map(|b| Self::Ack { id: b.id }),
            kind::NACK => take::<NackBody>(body).map(|b| Self::Nack {
                id: b.id,
                reason: b.reason,
            }),
            kind::HELLO => take(body).map(Self::Hello),
            kind::LOG => take(body).map(Self::Log),
            kind::CONTROLLER => take(body).map(Self::Controller),
            kind::PARAM => take(body).map(Self::Param),
            other => Err(DecodeError::UnknownKind(other)),
        }
    }
}
