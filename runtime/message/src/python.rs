//! The Python ctypes module of a set of message types: one `ctypes.Structure` per type,
//! field for field, with its Rust type name (how the official iceoryx2 Python package
//! matches a Python port to a Rust one), plus the topic table.

use crate::{FieldType, MessageType, Primitive};

fn ctype(p: Primitive) -> &'static str {
    match p {
        Primitive::U8 => "ctypes.c_uint8",
        Primitive::I8 => "ctypes.c_int8",
        Primitive::U16 => "ctypes.c_uint16",
        Primitive::I16 => "ctypes.c_int16",
        Primitive::U32 => "ctypes.c_uint32",
        Primitive::I32 => "ctypes.c_int32",
        Primitive::U64 => "ctypes.c_uint64",
        Primitive::I64 => "ctypes.c_int64",
        Primitive::F32 => "ctypes.c_float",
        Primitive::F64 => "ctypes.c_double",
    }
}

fn spelling(ty: &FieldType) -> String {
    match ty {
        FieldType::Primitive(p) => ctype(*p).to_string(),
        FieldType::Time => ctype(Primitive::U64).to_string(),
        FieldType::Message(m) => m.short_name().to_string(),
        FieldType::Array { elem, len } => format!("({}) * {len}", spelling(elem)),
    }
}

fn docstring(doc: &str, indent: &str) -> String {
    let doc = doc.replace('\\', "\\\\").replace("\"\"\"", "\\\"\\\"\\\"");
    let mut lines = doc.lines();
    let first = lines.next().unwrap_or("");
    let mut out = format!("{indent}\"\"\"{first}");
    let rest: Vec<&str> = lines.collect();
    if !rest.is_empty() {
        out.push('\n');
        for l in rest {
            if !l.is_empty() {
                out.push_str(indent);
                out.push_str(l);
            }
            out.push('\n');
        }
        out.push_str(indent);
    }
    out.push_str("\"\"\"\n");
    out
}

fn class(ty: &MessageType) -> String {
    let mut out = format!("class {}(Message):\n", ty.short_name());
    out.push_str(&docstring(&ty.doc, "    "));
    out.push('\n');
    out.push_str(&format!("    _rust_name = \"{}\"\n", ty.type_name));
    out.push_str("    _fields_ = [\n");
    for f in &ty.fields {
        for line in f.doc.lines() {
            out.push_str(format!("        # {line}").trim_end());
            out.push('\n');
        }
        out.push_str(&format!("        (\"{}\", {}),\n", f.name, spelling(&f.ty)));
    }
    out.push_str("    ]\n");
    out
}

const PRELUDE: &str = r#"import ctypes


class Message(ctypes.Structure):
    """A reflex message type: its Rust type name, and its fields as a dict."""

    _rust_name = ""

    @classmethod
    def type_name(cls):
        return cls._rust_name

    def to_dict(self):
        return {name: _plain(getattr(self, name)) for name, _ in self._fields_}


def _plain(v):
    if isinstance(v, ctypes.Structure):
        return {n: _plain(getattr(v, n)) for n, _ in v._fields_}
    if isinstance(v, ctypes.Array):
        return [_plain(x) for x in v]
    return v
"#;

/// The module: `types` (with every type they nest, each once, dependencies first) and
/// `topics`, the topic table (relative name and type).
pub fn module(header: &str, types: &[&MessageType], topics: &[(&str, &MessageType)]) -> String {
    let mut all: Vec<&MessageType> = Vec::new();
    for t in types {
        for n in t.nested() {
            if !all.iter().any(|a| a.type_name == n.type_name) {
                all.push(n);
            }
        }
        if !all.iter().any(|a| a.type_name == t.type_name) {
            all.push(t);
        }
    }
    let mut out = String::new();
    out.push_str(&docstring(header, ""));
    out.push('\n');
    out.push_str(PRELUDE);
    for t in &all {
        out.push_str("\n\n");
        out.push_str(&class(t));
    }
    out.push_str("\n\n#: Every message type, each after the types it nests.\nMESSAGE_TYPES = [\n");
    for t in &all {
        out.push_str(&format!("    {},\n", t.short_name()));
    }
    out.push_str(
        "]\n\n#: Every topic (relative to the domain) and its message type.\nTOPICS = {\n",
    );
    for (name, t) in topics {
        out.push_str(&format!("    \"{name}\": {},\n", t.short_name()));
    }
    out.push_str("}\n");
    out
}
