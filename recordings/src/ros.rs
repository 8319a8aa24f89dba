//! Every stream's ROS 2 message in MCAP, derived from its message description: the
//! schema is [`reflex_message::ros2msg::definition`], the encoding
//! [`reflex_message::cdr`]. Each channel also carries the description itself as JSON in
//! its metadata ([`MESSAGE_TYPE_KEY`]), so any reflex tool reads a recording of a type
//! it was not built with (a user's message) back into samples.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use reflex_runtime::catalogue::CatalogueTopic;
use reflex_runtime::message::{Message, MessageType, SampleHeader, cdr, json, ros2msg};
use reflex_runtime::raw_topic::read_header;
use reflex_runtime::topics;

use crate::mcap_file::{McapError, McapRecording};
use crate::world_view::DerivedChannel;

/// The channel metadata key holding the message description (JSON).
pub const MESSAGE_TYPE_KEY: &str = "reflex.message_type";

/// One recorded message, decoded into its sample bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// The topic, relative (`trailer/state`); shared by a topic's samples.
    pub topic: Arc<str>,
    ty: Arc<MessageType>,
    bytes: Vec<u8>,
}

impl Decoded {
    /// A decoded sample of type `ty` on `topic`.
    pub fn new(topic: impl Into<Arc<str>>, ty: Arc<MessageType>, bytes: Vec<u8>) -> Self {
        Self {
            topic: topic.into(),
            ty,
            bytes,
        }
    }

    /// The sample as `T`, if it is one.
    pub fn get<T: Message>(&self) -> Option<T> {
        self.ty.read(&self.bytes)
    }

    /// The sample's header.
    pub fn header(&self) -> SampleHeader {
        read_header(&self.bytes).unwrap_or_default()
    }

    /// The sample's type.
    pub fn message_type(&self) -> &MessageType {
        &self.ty
    }

    /// The sample's bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The sample as its ROS 2 fields in JSON.
    pub fn json(&self) -> serde_json::Value {
        json::to_json(&self.ty, &self.bytes)
    }
}

/// The type of a framework topic's messages, by ROS 2 schema name.
pub fn known_type(schema_name: &str) -> Option<&'static MessageType> {
    topics::FRAMEWORK
        .iter()
        .map(|e| e.message_type())
        .find(|t| t.ros_schema_name() == schema_name)
}

/// The message type of a recorded channel: the description in its metadata, or, for a
/// recording without one, the built-in type of that schema name.
pub fn channel_type(
    schema_name: &str,
    metadata: &BTreeMap<String, String>,
) -> Result<Arc<MessageType>, String> {
    if let Some(text) = metadata.get(MESSAGE_TYPE_KEY) {
        let ty: MessageType = serde_json::from_str(text).map_err(|e| {
            format!("{MESSAGE_TYPE_KEY} of {schema_name} is not a description: {e}")
        })?;
        ty.validate().map_err(|e| e.to_string())?;
        return Ok(Arc::new(ty));
    }
    known_type(schema_name)
        .map(|t| Arc::new(t.clone()))
        .ok_or_else(|| {
            format!("no description of {schema_name} in the file, and it is not a built-in type")
        })
}

/// Adds a channel for `topic` (relative) with messages of type `ty` to `file`.
pub fn add_channel(
    file: &mut McapRecording,
    topic: &str,
    ty: &MessageType,
) -> Result<u16, McapError> {
    let mut metadata = BTreeMap::new();
    metadata.insert(
        MESSAGE_TYPE_KEY.to_string(),
        serde_json::to_string(ty).unwrap_or_default(),
    );
    file.add_topic(
        &format!("/{topic}"),
        &ty.ros_schema_name(),
        &ros2msg::definition(ty),
        &metadata,
    )
}

/// One example of every message kind of `catalogue`, every field set to a distinct value
/// ([`MessageType::example_bytes`]), written to an MCAP file at `path` under the topics
/// they are recorded on, with the standard-type copies `derived` gives: what format checks
/// against other readers decode. A topic that carries several types (the actuation path's,
/// one per world) has its first under its name and each further one under
/// `<topic>/<short type name>`, so every channel has one schema. Returns, per channel
/// topic, the message's ROS 2 fields in JSON.
pub fn write_every_message_kind(
    path: &Path,
    catalogue: &[CatalogueTopic],
    derived: &dyn Fn(&str, &MessageType) -> &'static [DerivedChannel],
) -> Result<BTreeMap<String, serde_json::Value>, Box<dyn std::error::Error>> {
    let mut file = McapRecording::create(path)?;
    let mut expected = BTreeMap::new();
    for (i, entry) in catalogue.iter().enumerate() {
        let ty = &entry.message;
        let bytes = ty.example_bytes();
        let mut topic = entry.spec.name.to_string();
        if expected.contains_key(&format!("/{topic}")) {
            topic = format!("{topic}/{}", ty.short_name());
        }
        let channel = add_channel(&mut file, &topic, ty)?;
        let log_time = read_header(&bytes).map_or(i as u64, |h| h.timestamp_ns);
        file.write(channel, i as u64, log_time, &cdr::encode(ty, &bytes)?)?;
        expected.insert(format!("/{topic}"), json::to_json(ty, &bytes));
        for d in derived(entry.spec.name, ty) {
            let channel = file.add_topic(
                &format!("/{}", d.topic),
                d.schema_name,
                d.definition,
                &BTreeMap::new(),
            )?;
            file.write(channel, i as u64, log_time, &(d.encode)(&bytes)?)?;
        }
    }
    file.finish()?;
    Ok(expected)
}
