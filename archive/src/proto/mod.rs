//! Hand-written protobuf: wire encoding, the descriptor set, the messages and their decoders.
//! A code generator would bring protoc or a build script for seven small messages; the whole
//! encoder is a few hundred lines and allocation-free per field.

pub(crate) mod decode;
pub mod descriptor;
pub mod messages;
pub(crate) mod wire;

use messages::{ACTUATORS, ATTITUDE, DISTURBANCE, FILE_NAME, IMU, LINK, MESSAGES, PACKAGE, RATES};

/// The period channels in write order (a prefix of [`messages::TOPICS`]).
pub(crate) const PERIOD_TOPICS: [messages::Topic; 6] =
    [ATTITUDE, RATES, IMU, ACTUATORS, DISTURBANCE, LINK];

/// The binary `google.protobuf.FileDescriptorSet` stored as every channel's schema.
pub fn descriptor_set() -> Vec<u8> {
    descriptor::file_descriptor_set(FILE_NAME, PACKAGE, MESSAGES)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The recorder indexes channel ids by position in `TOPICS`.
    #[test]
    fn period_topics_are_a_prefix_of_all_topics() {
        assert_eq!(PERIOD_TOPICS[..], messages::TOPICS[..PERIOD_TOPICS.len()]);
        assert_eq!(PERIOD_TOPICS.last(), Some(&LINK), "/link closes a period");
    }

    /// Every message a field refers to is defined, so the descriptor links.
    #[test]
    fn message_fields_refer_to_defined_messages() {
        for message in MESSAGES {
            for field in message.fields {
                if let descriptor::FieldKind::Message(name) = field.kind {
                    assert!(MESSAGES.iter().any(|m| m.name == name), "{name}");
                }
            }
            let mut numbers: Vec<u32> = message.fields.iter().map(|f| f.number).collect();
            numbers.dedup();
            assert_eq!(numbers.len(), message.fields.len(), "{}", message.name);
        }
    }
}
