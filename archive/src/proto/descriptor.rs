//! A `google.protobuf.FileDescriptorSet` built by hand from a table of messages: the schema
//! Foxglove needs to decode the channels, without protoc or a build script.
//!
//! Field numbers are those of google/protobuf/descriptor.proto.

use super::wire::Encoder;

/// Scalar and message field types the archive uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// `double`
    Double,
    /// `uint64`
    Uint64,
    /// `uint32`
    Uint32,
    /// `sint32`
    Sint32,
    /// `bool`
    Bool,
    /// `string`
    String,
    /// A message of this package, by its short name.
    Message(&'static str),
}

impl FieldKind {
    /// `FieldDescriptorProto.Type`.
    fn type_code(self) -> u64 {
        match self {
            FieldKind::Double => 1,
            FieldKind::Uint64 => 4,
            FieldKind::Bool => 8,
            FieldKind::String => 9,
            FieldKind::Message(_) => 11,
            FieldKind::Uint32 => 13,
            FieldKind::Sint32 => 17,
        }
    }
}

/// One field of a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldDef {
    /// Name as Foxglove shows it in message paths.
    pub name: &'static str,
    /// Field number on the wire.
    pub number: u32,
    /// Its type.
    pub kind: FieldKind,
}

/// One message type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageDef {
    /// Short name inside the package.
    pub name: &'static str,
    /// Its fields.
    pub fields: &'static [FieldDef],
}

/// Encodes one proto3 file holding `messages` as a `FileDescriptorSet`.
pub fn file_descriptor_set(file_name: &str, package: &str, messages: &[MessageDef]) -> Vec<u8> {
    let mut file = Encoder::default();
    file.bytes(1, file_name.as_bytes()); // FileDescriptorProto.name
    file.bytes(2, package.as_bytes()); // .package
    for message in messages {
        let mut desc = Encoder::default();
        desc.bytes(1, message.name.as_bytes()); // DescriptorProto.name
        for field in message.fields {
            let mut f = Encoder::default();
            f.bytes(1, field.name.as_bytes()); // FieldDescriptorProto.name
            f.uint32(3, field.number); // .number
            f.uint64(4, 1); // .label = LABEL_OPTIONAL (proto3 singular)
            f.uint64(5, field.kind.type_code()); // .type
            if let FieldKind::Message(short) = field.kind {
                f.bytes(6, format!(".{package}.{short}").as_bytes()); // .type_name
            }
            desc.bytes(2, &f.buf); // DescriptorProto.field
        }
        file.bytes(4, &desc.buf); // FileDescriptorProto.message_type
    }
    file.bytes(12, b"proto3"); // .syntax
    let mut set = Encoder::default();
    set.bytes(1, &file.buf); // FileDescriptorSet.file
    set.buf
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bytes worked out by hand from descriptor.proto for
    /// `syntax = "proto3"; package p; message M { double x = 1; }` in file "a.proto".
    #[test]
    fn tiny_file_matches_hand_encoded_golden() {
        let set = file_descriptor_set(
            "a.proto",
            "p",
            &[MessageDef {
                name: "M",
                fields: &[FieldDef {
                    name: "x",
                    number: 1,
                    kind: FieldKind::Double,
                }],
            }],
        );
        #[rustfmt::skip]
        let field: &[u8] = &[
            0x0a, 0x01, b'x',   // name = "x"
            0x18, 0x01,         // number = 1
            0x20, 0x01,         // label = LABEL_OPTIONAL
            0x28, 0x01,         // type = TYPE_DOUBLE
        ];
        let mut message = vec![0x0a, 0x01, b'M', 0x12, field.len() as u8];
        message.extend_from_slice(field);
        let mut file = vec![0x0a, 0x07];
        file.extend_from_slice(b"a.proto");
        file.extend_from_slice(&[0x12, 0x01, b'p', 0x22, message.len() as u8]);
        file.extend_from_slice(&message);
        file.extend_from_slice(&[0x62, 0x06]);
        file.extend_from_slice(b"proto3");
        let mut golden = vec![0x0a, file.len() as u8];
        golden.extend_from_slice(&file);
        assert_eq!(set, golden);
    }
}
