//! Shared by the integration tests: proptest strategies for every frame, an independent COBS
//! implementation, and a reference model of the decoder to predict what it must report.
#![allow(dead_code)] // not every helper is used by every test

pub mod model;
pub mod strategies;

use protocol::{DecodeError, Decoder, MAX_WIRE, Outcome, WireFrame, encode};

/// `encode` into a fresh vector.
pub fn wire<F: WireFrame>(frame: &F) -> Vec<u8> {
    let mut buf = [0u8; MAX_WIRE];
    let n = encode(frame, &mut buf).expect("every frame fits MAX_WIRE");
    buf[..n].to_vec()
}

/// Feed `bytes` to `decoder`, collecting every frame that ends (good or bad).
pub fn decode_all<F: WireFrame>(
    decoder: &mut Decoder<F>,
    bytes: &[u8],
) -> Vec<Result<F, DecodeError>> {
    let mut out = Vec::new();
    for &b in bytes {
        match decoder.push(b) {
            Outcome::Pending => {}
            Outcome::Frame(f) => out.push(Ok(f)),
            Outcome::Error(e) => out.push(Err(e)),
        }
    }
    out
}

/// A wire frame built by hand: any header byte, any body, a valid CRC. This is how the tests
/// make frames the encoder refuses to produce (other versions, unknown kinds, bad bodies).
pub fn hand_frame(header: u8, body: &[u8]) -> Vec<u8> {
    let mut raw = vec![header];
    raw.extend_from_slice(body);
    let crc = protocol::crc16(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    let mut out = model::cobs_encode(&raw);
    out.push(0);
    out
}

/// Parse whitespace-separated hex bytes.
pub fn parse_hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap_or_else(|_| panic!("bad hex byte {b:?}")))
        .collect()
}
