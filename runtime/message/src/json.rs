//! A sample as JSON: its ROS 2 fields (the same names and shapes as in the MCAP file),
//! for `reflex topic echo`. Non-finite floats are `null`.

use crate::MessageType;
use crate::view::{MessageView, Shape};

/// The sample `bytes` of type `ty` as a JSON object.
pub fn to_json(ty: &MessageType, bytes: &[u8]) -> serde_json::Value {
    let view = MessageView {
        ty,
        bytes,
        shape: Shape::Json,
    };
    // Serializing plain numbers, maps and lists into a Value cannot fail.
    serde_json::to_value(&view).unwrap_or(serde_json::Value::Null)
}
