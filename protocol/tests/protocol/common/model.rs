//! A reference model of the decoder, written from the README's description of the framing and
//! sharing no code with `codec.rs` except `crc16` and the body parsers. The tests assert the real
//! decoder reports exactly what this model predicts, outcome by outcome and counter by counter.

use protocol::{DecodeError, FRAME_VERSION, LinkStats, MAX_WIRE, WireFrame, crc16};

/// Longest run of non-zero bytes the decoder keeps; one more is oversize.
pub const MAX_RUN: usize = MAX_WIRE - 1;

/// Textbook COBS encoding (no delimiter).
pub fn cobs_encode(raw: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8];
    let mut code_at = 0;
    let mut code = 1u8;
    for &b in raw {
        if b == 0 {
            out[code_at] = code;
            code_at = out.len();
            out.push(0);
            code = 1;
        } else {
            out.push(b);
            code += 1;
            if code == 0xff {
                out[code_at] = code;
                code_at = out.len();
                out.push(0);
                code = 1;
            }
        }
    }
    out[code_at] = code;
    out
}

/// Textbook COBS decoding of one run of non-zero bytes; `None` if a block overruns the run.
pub fn cobs_decode(run: &[u8]) -> Option<Vec<u8>> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < run.len() {
        let code = usize::from(run[i]);
        assert_ne!(code, 0, "a run holds no delimiter");
        if i + code > run.len() {
            return None;
        }
        out.extend_from_slice(&run[i + 1..i + code]);
        i += code;
        if code != 0xff && i < run.len() {
            out.push(0);
        }
    }
    Some(out)
}

/// What the decoder must report for one delimiter-ended, non-empty run.
pub fn classify<F: WireFrame>(run: &[u8]) -> Result<F, DecodeError> {
    if run.len() > MAX_RUN {
        return Err(DecodeError::Oversize);
    }
    let raw = cobs_decode(run).ok_or(DecodeError::Cobs)?;
    if raw.len() < 3 {
        return Err(DecodeError::Cobs);
    }
    let (data, crc) = raw.split_at(raw.len() - 2);
    let received = u16::from_le_bytes([crc[0], crc[1]]);
    let computed = crc16(data);
    if received != computed {
        return Err(DecodeError::Crc { received, computed });
    }
    let version = data[0] >> 5;
    if version != FRAME_VERSION {
        return Err(DecodeError::VersionMismatch { received: version });
    }
    F::decode_body(data[0] & 0x1f, &data[1..])
}

/// Every outcome a fresh decoder must report for `stream` (bytes after the last delimiter are a
/// partial frame and report nothing).
pub fn predict<F: WireFrame>(stream: &[u8]) -> Vec<Result<F, DecodeError>> {
    let mut runs: Vec<&[u8]> = stream.split(|&b| b == 0).collect();
    runs.pop(); // not ended by a delimiter (empty if the stream ends with one)
    runs.into_iter()
        .filter(|r| !r.is_empty())
        .map(classify)
        .collect()
}

/// The counters a list of outcomes adds up to.
pub fn tally<F>(outcomes: &[Result<F, DecodeError>]) -> LinkStats {
    let mut s = LinkStats::default();
    for o in outcomes {
        let c = match o {
            Ok(_) => &mut s.frames_ok,
            Err(DecodeError::Cobs) => &mut s.cobs_errors,
            Err(DecodeError::Crc { .. }) => &mut s.crc_errors,
            Err(DecodeError::Oversize) => &mut s.oversize,
            Err(DecodeError::UnknownKind(_)) => &mut s.unknown_kind,
            Err(DecodeError::VersionMismatch { .. }) => &mut s.version_mismatch,
            Err(DecodeError::Malformed) => &mut s.malformed,
            Err(e) => panic!("DecodeError grew a variant the model does not know: {e:?}"),
        };
        *c += 1;
    }
    s
}

/// Number of delimiter-ended non-empty runs: how many outcomes a stream must produce.
pub fn ended_runs(stream: &[u8]) -> usize {
    let mut runs: Vec<&[u8]> = stream.split(|&b| b == 0).collect();
    runs.pop();
    runs.iter().filter(|r| !r.is_empty()).count()
}
