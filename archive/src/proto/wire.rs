//! The protobuf wire format, just the parts the archive uses: varints, fixed64 doubles,
//! length-delimited strings and nested messages. No code generator, no allocation per field.

/// Wire types of the protobuf encoding.
const WIRE_VARINT: u32 = 0;
const WIRE_FIXED64: u32 = 1;
const WIRE_LEN: u32 = 2;
const WIRE_FIXED32: u32 = 5;

/// Appends protobuf fields to a reusable buffer.
#[derive(Debug, Default)]
pub(crate) struct Encoder {
    pub(crate) buf: Vec<u8>,
}

impl Encoder {
    pub(crate) fn clear(&mut self) {
        self.buf.clear();
    }

    pub(crate) fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.buf.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.buf.push(v as u8);
    }

    fn tag(&mut self, field: u32, wire: u32) {
        self.varint(u64::from((field << 3) | wire));
    }

    pub(crate) fn uint64(&mut self, field: u32, v: u64) {
        self.tag(field, WIRE_VARINT);
        self.varint(v);
    }

    pub(crate) fn uint32(&mut self, field: u32, v: u32) {
        self.uint64(field, u64::from(v));
    }

    /// `sint32`: zig-zag, so small negative counts stay one or two bytes.
    pub(crate) fn sint32(&mut self, field: u32, v: i32) {
        self.uint64(field, u64::from(((v << 1) ^ (v >> 31)) as u32));
    }

    pub(crate) fn bool(&mut self, field: u32, v: bool) {
        self.uint64(field, u64::from(v));
    }

    pub(crate) fn double(&mut self, field: u32, v: f64) {
        self.tag(field, WIRE_FIXED64);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn bytes(&mut self, field: u32, v: &[u8]) {
        self.tag(field, WIRE_LEN);
        self.varint(v.len() as u64);
        self.buf.extend_from_slice(v);
    }

    /// A nested message. One byte is reserved for its length, which covers every message the
    /// archive nests (≤ 4 doubles = 36 bytes); a longer body is shifted to make room.
    pub(crate) fn message(&mut self, field: u32, body: impl FnOnce(&mut Self)) {
        self.tag(field, WIRE_LEN);
        let len_at = self.buf.len();
        self.buf.push(0);
        body(self);
        let len = self.buf.len() - len_at - 1;
        if len < 0x80 {
            if let Some(slot) = self.buf.get_mut(len_at) {
                *slot = len as u8;
            }
        } else {
            let mut prefix = Encoder::default();
            prefix.varint(len as u64);
            self.buf.splice(len_at..=len_at, prefix.buf.iter().copied());
        }
    }
}

/// One decoded field value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Value<'a> {
    Varint(u64),
    Fixed64(u64),
    Fixed32(u32),
    Len(&'a [u8]),
}

impl<'a> Value<'a> {
    pub(crate) fn as_u64(self) -> u64 {
        match self {
            Value::Varint(v) | Value::Fixed64(v) => v,
            Value::Fixed32(v) => u64::from(v),
            Value::Len(_) => 0,
        }
    }

    pub(crate) fn as_f64(self) -> f64 {
        match self {
            Value::Fixed64(v) => f64::from_bits(v),
            Value::Fixed32(v) => f64::from(f32::from_bits(v)),
            Value::Varint(_) | Value::Len(_) => 0.0,
        }
    }

    pub(crate) fn as_sint32(self) -> i32 {
        let v = self.as_u64() as u32;
        ((v >> 1) as i32) ^ -((v & 1) as i32)
    }

    pub(crate) fn as_bool(self) -> bool {
        self.as_u64() != 0
    }

    pub(crate) fn as_bytes(self) -> &'a [u8] {
        match self {
            Value::Len(b) => b,
            _ => &[],
        }
    }
}

/// The encoding is damaged: a varint runs off the end, a length exceeds the buffer, or a wire
/// type is one protobuf no longer uses (groups).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Malformed;

/// Iterates the fields of one message.
pub(crate) struct Fields<'a> {
    rest: &'a [u8],
}

pub(crate) fn fields(buf: &[u8]) -> Fields<'_> {
    Fields { rest: buf }
}

impl<'a> Fields<'a> {
    fn varint(&mut self) -> Result<u64, Malformed> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (&byte, rest) = self.rest.split_first().ok_or(Malformed)?;
            self.rest = rest;
            v |= u64::from(byte & 0x7f) << shift;
            if byte < 0x80 {
                return Ok(v);
            }
        }
        Err(Malformed)
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], Malformed> {
        if n > self.rest.len() {
            return Err(Malformed);
        }
        let (head, rest) = self.rest.split_at(n);
        self.rest = rest;
        Ok(head)
    }

    fn field(&mut self) -> Result<(u32, Value<'a>), Malformed> {
        let tag = self.varint()?;
        let number = u32::try_from(tag >> 3).map_err(|_| Malformed)?;
        let value = match (tag & 7) as u32 {
            WIRE_VARINT => Value::Varint(self.varint()?),
            WIRE_FIXED64 => {
                let b = self.take(8)?;
                let bytes: [u8; 8] = b.try_into().map_err(|_| Malformed)?;
                Value::Fixed64(u64::from_le_bytes(bytes))
            }
            WIRE_LEN => {
                let len = usize::try_from(self.varint()?).map_err(|_| Malformed)?;
                Value::Len(self.take(len)?)
            }
            WIRE_FIXED32 => {
                let b = self.take(4)?;
                let bytes: [u8; 4] = b.try_into().map_err(|_| Malformed)?;
                Value::Fixed32(u32::from_le_bytes(bytes))
            }
            _ => return Err(Malformed),
        };
        Ok((number, value))
    }
}

impl<'a> Iterator for Fields<'a> {
    type Item = Result<(u32, Value<'a>), Malformed>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.rest.is_empty() {
            return None;
        }
        let item = self.field();
        if item.is_err() {
            // Stop after the first error instead of reinterpreting garbage as fields.
            self.rest = &[];
        }
        Some(item)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varint_matches_the_protobuf_documentation_example() {
        // protobuf.dev/programming-guides/encoding: field 1 = 150 encodes as 08 96 01.
        let mut e = Encoder::default();
        e.uint64(1, 150);
        assert_eq!(e.buf, [0x08, 0x96, 0x01]);
        let got: Vec<_> = fields(&e.buf).collect();
        assert_eq!(got, [Ok((1, Value::Varint(150)))]);
    }

    #[test]
    fn zigzag_round_trips_the_extremes() {
        for v in [
            0,
            -1,
            1,
            i32::from(i16::MIN),
            i32::from(i16::MAX),
            i32::MIN,
            i32::MAX,
        ] {
            let mut e = Encoder::default();
            e.sint32(3, v);
            let (n, val) = fields(&e.buf).next().unwrap().unwrap();
            assert_eq!((n, val.as_sint32()), (3, v));
        }
        // Documented zig-zag values: -1 → 1, 1 → 2.
        let mut e = Encoder::default();
        e.sint32(1, -1);
        assert_eq!(e.buf, [0x08, 0x01]);
    }

    #[test]
    fn long_nested_message_gets_a_two_byte_length() {
        let mut e = Encoder::default();
        e.message(2, |m| {
            for i in 0..20 {
                m.double(1, f64::from(i));
            }
        });
        // 20 × (1 tag + 8) = 180 bytes → length varint B4 01.
        assert_eq!(&e.buf[..3], &[0x12, 0xb4, 0x01]);
        let (n, val) = fields(&e.buf).next().unwrap().unwrap();
        assert_eq!(n, 2);
        let inner: Vec<f64> = fields(val.as_bytes())
            .map(|f| f.unwrap().1.as_f64())
            .collect();
        assert_eq!(inner.len(), 20);
        assert_eq!(inner[19], 19.0);
    }

    #[test]
    fn truncated_input_is_malformed_not_a_panic() {
        let mut e = Encoder::default();
        e.double(1, 1.5);
        e.bytes(2, b"hello");
        for cut in 1..e.buf.len() {
            let all: Vec<_> = fields(&e.buf[..cut]).collect();
            assert!(all.iter().any(Result::is_err) || cut == 9, "cut {cut}");
        }
    }
}
