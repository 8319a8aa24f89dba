//! What crosses the link: a key per topic, the sample's bytes as they are, and an
//! attachment that says what the bytes are.
//!
//! - Key: `reflex/<domain>/<topic>` (the exporting graph's domain).
//! - Payload: the sample, byte for byte: header and all, in the host's layout.
//! - Attachment ([`Attachment`], little-endian): magic `RFX1`, link sequence, send time,
//!   layout hash, size, type name; the byte table is in docs/links.md.
//!
//! An importer refuses a sample whose type name, size or layout hash is not its graph's
//! for that topic; it never reaches a subscriber.

use reflex_runtime::message::MessageType;

/// The first key chunk of every reflex topic on the link.
pub const KEY_PREFIX: &str = "reflex";

/// The key of `topic` exported by a graph in `domain`.
pub fn topic_key(domain: &str, topic: &str) -> String {
    format!("{KEY_PREFIX}/{domain}/{topic}")
}

/// The key on which a bridge says its graph has ended (a run's end, not a lost link).
pub fn ended_key(domain: &str) -> String {
    format!("reflex-link/{domain}/ended")
}

const MAGIC: &[u8; 4] = b"RFX1";
const FIXED: usize = 4 + 8 + 8 + 8 + 4 + 2;

/// A sample's description on the link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Attachment {
    /// The exporter's count of samples sent on this key, from 0: a gap is a sample the
    /// link lost (downsampling leaves none).
    pub sequence: u64,
    /// The exporter's send time, ns.
    pub timestamp_ns: u64,
    /// The message type's name.
    pub type_name: String,
    /// The sample's size in bytes.
    pub size: u32,
    /// [`MessageType::layout_hash`].
    pub layout_hash: u64,
}

/// Why an imported sample was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// The attachment is missing or unreadable: not a reflex sample.
    #[error("{key}: not a reflex sample ({why})")]
    Malformed {
        /// The key it came on.
        key: String,
        /// What was wrong.
        why: &'static str,
    },
    /// Another type, size or layout than the graph's.
    #[error(
        "{key} refused: it carries {got} ({got_size} bytes, layout {got_hash:016x}), but topic {topic:?} here carries {want} ({want_size} bytes, layout {want_hash:016x})"
    )]
    TypeMismatch {
        /// The key it came on.
        key: String,
        /// The local topic.
        topic: String,
        /// The sample's type name, size and layout hash.
        got: String,
        /// Its size.
        got_size: u32,
        /// Its layout hash.
        got_hash: u64,
        /// The local topic's type name, size and layout hash.
        want: String,
        /// Its size.
        want_size: usize,
        /// Its layout hash.
        want_hash: u64,
    },
}

impl Attachment {
    /// The attachment of sample number `sequence` of type `ty`, with its layout hash
    /// `layout_hash` (computed once per topic).
    pub fn of(ty: &MessageType, layout_hash: u64, sequence: u64, timestamp_ns: u64) -> Self {
        Self {
            sequence,
            timestamp_ns,
            type_name: ty.type_name.clone(),
            size: ty.size as u32,
            layout_hash,
        }
    }

    /// The bytes on the link.
    pub fn encode(&self) -> Vec<u8> {
        let name = self.type_name.as_bytes();
        let mut out = Vec::with_capacity(FIXED + name.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&self.sequence.to_le_bytes());
        out.extend_from_slice(&self.timestamp_ns.to_le_bytes());
        out.extend_from_slice(&self.layout_hash.to_le_bytes());
        out.extend_from_slice(&self.size.to_le_bytes());
        out.extend_from_slice(&(name.len() as u16).to_le_bytes());
        out.extend_from_slice(name);
        out
    }

    /// Reads an attachment that came on `key`.
    pub fn decode(key: &str, bytes: &[u8]) -> Result<Self, WireError> {
        let bad = |why| WireError::Malformed {
            key: key.to_string(),
            why,
        };
        if bytes.len() < FIXED || &bytes[..4] != MAGIC {
            return Err(bad("no RFX1 attachment"));
        }
        let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap_or([0; 8]));
        let size = u32::from_le_bytes(bytes[28..32].try_into().unwrap_or([0; 4]));
        let len = u16::from_le_bytes(bytes[32..34].try_into().unwrap_or([0; 2])) as usize;
        let name = bytes
            .get(FIXED..FIXED + len)
            .ok_or(bad("type name cut short"))?;
        let type_name = std::str::from_utf8(name)
            .map_err(|_| bad("type name is not UTF-8"))?
            .to_string();
        Ok(Self {
            sequence: u64_at(4),
            timestamp_ns: u64_at(12),
            layout_hash: u64_at(20),
            size,
            type_name,
        })
    }

    /// Checks that this sample, `payload_len` bytes, is of `ty` (hash `layout_hash`),
    /// the type of local topic `topic`.
    pub fn check(
        &self,
        key: &str,
        topic: &str,
        payload_len: usize,
        ty: &MessageType,
        layout_hash: u64,
    ) -> Result<(), WireError> {
        let same = self.type_name == ty.type_name
            && self.size as usize == ty.size
            && payload_len == ty.size
            && self.layout_hash == layout_hash;
        if same {
            return Ok(());
        }
        Err(WireError::TypeMismatch {
            key: key.to_string(),
            topic: topic.to_string(),
            got: self.type_name.clone(),
            got_size: self.size,
            got_hash: self.layout_hash,
            want: ty.type_name.clone(),
            want_size: ty.size,
            want_hash: layout_hash,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_runtime::message::Described;
    use reflex_runtime::samples::{EStop, SafetyEvent};

    #[test]
    fn keys_name_the_exporting_domain_and_topic() {
        assert_eq!(
            topic_key("robot", "trailer/state"),
            "reflex/robot/trailer/state"
        );
        assert_eq!(ended_key("robot"), "reflex-link/robot/ended");
    }

    #[test]
    fn an_attachment_reads_back_byte_for_byte() {
        let ty = SafetyEvent::message_type();
        let a = Attachment::of(ty, ty.layout_hash(), 41, 123_456_789);
        let bytes = a.encode();
        assert_eq!(&bytes[..4], b"RFX1");
        assert_eq!(bytes.len(), 34 + "reflex::SafetyEvent".len());
        // The sequence's little-endian bytes sit right after the magic.
        assert_eq!(bytes[4..12], 41u64.to_le_bytes());
        assert_eq!(Attachment::decode("k", &bytes).unwrap(), a);
    }

    #[test]
    fn anything_else_is_refused_as_malformed() {
        for bad in [&b""[..], b"RFX1", b"XXXX0000000000000000000000000000000000"] {
            assert!(matches!(
                Attachment::decode("k", bad),
                Err(WireError::Malformed { .. })
            ));
        }
        let ty = SafetyEvent::message_type();
        let mut cut = Attachment::of(ty, 1, 0, 0).encode();
        cut.truncate(cut.len() - 1);
        assert!(Attachment::decode("k", &cut).is_err());
    }

    #[test]
    fn a_type_mismatch_names_the_topic_and_both_types() {
        let (mine, theirs) = (SafetyEvent::message_type(), EStop::message_type());
        let a = Attachment::of(theirs, theirs.layout_hash(), 0, 0);
        let e = a
            .check(
                "reflex/x/safety/events",
                "safety/events",
                theirs.size,
                mine,
                mine.layout_hash(),
            )
            .unwrap_err()
            .to_string();
        assert!(e.contains("safety/events"), "{e}");
        assert!(
            e.contains("reflex::EStop") && e.contains("reflex::SafetyEvent"),
            "{e}"
        );
        // The same name with another layout is refused too.
        let forged = Attachment {
            layout_hash: 7,
            ..Attachment::of(mine, mine.layout_hash(), 0, 0)
        };
        assert!(
            forged
                .check("k", "t", mine.size, mine, mine.layout_hash())
                .is_err()
        );
        let ok = Attachment::of(mine, mine.layout_hash(), 0, 0);
        ok.check("k", "t", mine.size, mine, mine.layout_hash())
            .unwrap();
        assert!(
            ok.check("k", "t", mine.size - 1, mine, mine.layout_hash())
                .is_err()
        );
    }
}
