//! The ROS 2 `.msg` definition of a message type, as MCAP's `ros2msg` schema encoding
//! has it: the type's own fields, then each nested type after a line of `=` and a
//! `MSG: package/Name` line.
//!
//! Mapping: primitives by name (`float64`, `uint32`, ...); a [`FieldType::Time`] as
//! `builtin_interfaces/Time`; a nested struct as `package/Name`; a fixed array as `T[N]`,
//! arrays of arrays flattened (ROS 2 has none); a bounded sequence as `T[<=N]`, its count
//! field left out (the sequence carries its length). Doc comments become `#` comments.

use crate::{FieldType, MessageType};

const SEPARATOR: &str =
    "================================================================================\n";

/// The `builtin_interfaces/Time` definition.
pub const TIME_DEFINITION: &str = "int32 sec\nuint32 nanosec\n";

fn comment(out: &mut String, doc: &str) {
    for line in doc.lines() {
        if line.is_empty() {
            out.push_str("#\n");
        } else {
            out.push_str("# ");
            out.push_str(line);
            out.push('\n');
        }
    }
}

/// How `ty` is written as a field type; `bounded` for a sequence with a count field.
pub fn type_spelling(ty: &FieldType, bounded: bool) -> String {
    match ty {
        FieldType::Primitive(p) => p.ros_name().to_string(),
        FieldType::Time => "builtin_interfaces/Time".to_string(),
        FieldType::Message(m) => m.ros_reference(),
        FieldType::Array { .. } => {
            let (inner, n) = ty.flattened().expect("an array");
            let bound = if bounded { "<=" } else { "" };
            format!("{}[{bound}{n}]", type_spelling(inner, false))
        }
    }
}

/// The body of one type: its doc comment and its fields.
fn body(ty: &MessageType) -> String {
    let mut out = String::new();
    comment(&mut out, &ty.doc);
    for f in ty.ros_fields() {
        comment(&mut out, &f.doc);
        out.push_str(&type_spelling(&f.ty, f.count.is_some()));
        out.push(' ');
        out.push_str(&f.ros_name);
        out.push('\n');
    }
    out
}

/// The complete `ros2msg` definition of `ty`, dependencies included.
pub fn definition(ty: &MessageType) -> String {
    let mut out = body(ty);
    for nested in ty.nested() {
        out.push_str(SEPARATOR);
        out.push_str("MSG: ");
        out.push_str(&nested.ros_reference());
        out.push('\n');
        out.push_str(&body(nested));
    }
    if ty.uses_time() {
        out.push_str(SEPARATOR);
        out.push_str("MSG: builtin_interfaces/Time\n");
        out.push_str(TIME_DEFINITION);
    }
    out
}
