//! The description of a message type: its name, layout and fields.
//!
//! `#[derive(Message)]` builds one per type. It is plain data (serde), so a process that
//! did not compile the type (the recorder, `reflex topic echo`, the Python generator)
//! handles its samples from the description alone.

use serde::{Deserialize, Serialize};

use crate::Described;

/// A fixed-size number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[allow(missing_docs)]
pub enum Primitive {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F32,
    F64,
}

impl Primitive {
    /// Size in bytes (also its alignment).
    pub fn size(self) -> usize {
        match self {
            Self::U8 | Self::I8 => 1,
            Self::U16 | Self::I16 => 2,
            Self::U32 | Self::I32 | Self::F32 => 4,
            Self::U64 | Self::I64 | Self::F64 => 8,
        }
    }

    /// The ROS 2 type name.
    pub fn ros_name(self) -> &'static str {
        match self {
            Self::U8 => "uint8",
            Self::I8 => "int8",
            Self::U16 => "uint16",
            Self::I16 => "int16",
            Self::U32 => "uint32",
            Self::I32 => "int32",
            Self::U64 => "uint64",
            Self::I64 => "int64",
            Self::F32 => "float32",
            Self::F64 => "float64",
        }
    }

    /// Whether it is a floating-point type.
    pub fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }

    /// The value at the start of `bytes` (native byte order), as f64.
    pub fn read_f64(self, bytes: &[u8]) -> f64 {
        macro_rules! rd {
            ($t:ty) => {
                <$t>::from_ne_bytes(bytes[..size_of::<$t>()].try_into().unwrap()) as f64
            };
        }
        match self {
            Self::U8 => rd!(u8),
            Self::I8 => rd!(i8),
            Self::U16 => rd!(u16),
            Self::I16 => rd!(i16),
            Self::U32 => rd!(u32),
            Self::I32 => rd!(i32),
            Self::U64 => rd!(u64),
            Self::I64 => rd!(i64),
            Self::F32 => rd!(f32),
            Self::F64 => rd!(f64),
        }
    }
}

/// How a field is laid out and what it means.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FieldType {
    /// A number.
    Primitive(Primitive),
    /// A `u64` of nanoseconds; `builtin_interfaces/Time` in ROS 2.
    Time,
    /// `len` consecutive elements.
    Array {
        /// The element.
        elem: Box<FieldType>,
        /// How many.
        len: usize,
    },
    /// A nested struct.
    Message(Box<MessageType>),
}

impl FieldType {
    /// Size in bytes.
    pub fn size(&self) -> usize {
        match self {
            Self::Primitive(p) => p.size(),
            Self::Time => 8,
            Self::Array { elem, len } => elem.size() * len,
            Self::Message(m) => m.size,
        }
    }

    /// For an array of arrays, the innermost element and the total count (ROS 2 has no
    /// nested arrays: `[[f64; 32]; 3]` is `float64[96]`).
    pub fn flattened(&self) -> Option<(&FieldType, usize)> {
        match self {
            Self::Array { elem, len } => match elem.flattened() {
                Some((inner, n)) => Some((inner, n * len)),
                None => Some((elem, *len)),
            },
            _ => None,
        }
    }
}

/// One field of a message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Field {
    /// The Rust field name (also the Python one: the layout mirrors the struct).
    pub name: String,
    /// The name in ROS 2 messages and JSON (the Rust name unless renamed).
    pub ros_name: String,
    /// Byte offset in the struct.
    pub offset: usize,
    /// Layout and meaning.
    pub ty: FieldType,
    /// The doc comment.
    pub doc: String,
    /// For a bounded sequence (a fixed array of which only the first elements count):
    /// the index of the `u32` field that holds how many.
    pub count: Option<usize>,
}

/// A message type: what `#[derive(Message)]` knows about a struct.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MessageType {
    /// The iceoryx2 type name, `<crate>::<Name>` (e.g. `reflex::TrailerState`).
    pub type_name: String,
    /// The doc comment.
    pub doc: String,
    /// `size_of`.
    pub size: usize,
    /// `align_of`.
    pub align: usize,
    /// The fields, in memory order.
    pub fields: Vec<Field>,
}

/// A description that does not describe a usable type (one received from elsewhere).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("message type {type_name:?}: {reason}")]
pub struct DescriptorError {
    /// The type.
    pub type_name: String,
    /// What is wrong.
    pub reason: String,
}

impl MessageType {
    /// A description from the derive's parts.
    pub fn from_parts(
        type_name: &str,
        doc: &str,
        size: usize,
        align: usize,
        fields: Vec<Field>,
    ) -> Self {
        Self {
            type_name: type_name.into(),
            doc: doc.into(),
            size,
            align,
            fields,
        }
    }

    /// The ROS 2 package: the type name's crate part plus `_msgs` (`reflex_msgs`).
    pub fn ros_package(&self) -> String {
        let first = self.type_name.split("::").next().unwrap_or("unknown");
        format!("{first}_msgs")
    }

    /// The bare name (`TrailerState`).
    pub fn short_name(&self) -> &str {
        self.type_name
            .rsplit("::")
            .next()
            .unwrap_or(&self.type_name)
    }

    /// The ROS 2 schema name of a stream with this type, `reflex_msgs/msg/TrailerState`.
    pub fn ros_schema_name(&self) -> String {
        format!("{}/msg/{}", self.ros_package(), self.short_name())
    }

    /// How a field of this type is written in a `.msg` file, `reflex_msgs/Pose2`.
    pub fn ros_reference(&self) -> String {
        format!("{}/{}", self.ros_package(), self.short_name())
    }

    /// Whether field `i` is the count of a bounded sequence (then the sequence carries it
    /// in ROS 2 and JSON, and the field itself is left out there).
    pub fn is_count(&self, i: usize) -> bool {
        self.fields.iter().any(|f| f.count == Some(i))
    }

    /// The fields as ROS 2 and JSON have them: every field but the sequence counts.
    pub fn ros_fields(&self) -> impl Iterator<Item = &Field> {
        self.fields
            .iter()
            .enumerate()
            .filter(|(i, _)| !self.is_count(*i))
            .map(|(_, f)| f)
    }

    /// The element count of bounded sequence `field` in the sample `bytes`, capped at
    /// the array's capacity.
    pub fn count_of(&self, field: &Field, bytes: &[u8]) -> Option<usize> {
        let c = &self.fields[field.count?];
        let n = u32::from_ne_bytes(bytes[c.offset..c.offset + 4].try_into().ok()?) as usize;
        let cap = match &field.ty {
            FieldType::Array { len, .. } => *len,
            _ => 0,
        };
        Some(n.min(cap))
    }

    /// A hash of everything that makes two layouts compatible: names, sizes, offsets and
    /// field types, nested types included (FNV-1a over the canonical JSON).
    pub fn layout_hash(&self) -> u64 {
        fn strip(t: &MessageType) -> MessageType {
            MessageType {
                doc: String::new(),
                fields: t
                    .fields
                    .iter()
                    .map(|f| Field {
                        doc: String::new(),
                        ty: strip_ty(&f.ty),
                        ..f.clone()
                    })
                    .collect(),
                ..t.clone()
            }
        }
        fn strip_ty(t: &FieldType) -> FieldType {
            match t {
                FieldType::Message(m) => FieldType::Message(Box::new(strip(m))),
                FieldType::Array { elem, len } => FieldType::Array {
                    elem: Box::new(strip_ty(elem)),
                    len: *len,
                },
                other => other.clone(),
            }
        }
        let text = serde_json::to_string(&strip(self)).unwrap_or_default();
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in text.bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
        h
    }

    /// Every struct type this one nests, depth first, each once, itself excluded.
    pub fn nested(&self) -> Vec<&MessageType> {
        fn walk<'a>(t: &'a FieldType, out: &mut Vec<&'a MessageType>) {
            match t {
                FieldType::Message(m) => {
                    for f in &m.fields {
                        walk(&f.ty, out);
                    }
                    if !out.iter().any(|o| o.type_name == m.type_name) {
                        out.push(m);
                    }
                }
                FieldType::Array { elem, .. } => walk(elem, out),
                _ => {}
            }
        }
        let mut out = Vec::new();
        for f in &self.fields {
            walk(&f.ty, &mut out);
        }
        out
    }

    /// Whether `Time` appears anywhere in the type.
    pub fn uses_time(&self) -> bool {
        fn t(ft: &FieldType) -> bool {
            match ft {
                FieldType::Time => true,
                FieldType::Array { elem, .. } => t(elem),
                FieldType::Message(m) => m.uses_time(),
                FieldType::Primitive(_) => false,
            }
        }
        self.fields.iter().any(|f| t(&f.ty))
    }

    /// The sample in `bytes` as `T`, if this description is `T`'s (same type name and
    /// layout) and `bytes` holds exactly one.
    pub fn read<T: Described + Copy>(&self, bytes: &[u8]) -> Option<T> {
        let own = T::message_type();
        // The same description (the common case) needs no comparing of names.
        let same =
            core::ptr::eq(self, own) || (self.type_name == own.type_name && self.size == own.size);
        if bytes.len() != own.size || !same {
            return None;
        }
        // SAFETY: the bytes are a `T` as laid out by a process with the same description:
        // `#[derive(Message)]` types are `repr(C)` without padding, with only integer and
        // float fields, so every bit pattern is a valid value.
        Some(unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
    }

    /// A sample of this type with every field set to a distinct, exactly representable
    /// value and every bounded sequence two long (or its capacity, if less), the header
    /// included: what format checks against other readers decode.
    pub fn example_bytes(&self) -> Vec<u8> {
        let mut out = vec![0u8; self.size];
        let mut next = 1u64;
        fill_example(self, &mut out, &mut next);
        out
    }

    /// Checks a description received from elsewhere: fields inside the size, in order and
    /// without gaps, counts pointing at `u32` fields before their sequence, names valid.
    pub fn validate(&self) -> Result<(), DescriptorError> {
        let err = |reason: String| DescriptorError {
            type_name: self.type_name.clone(),
            reason,
        };
        let mut at = 0;
        for (i, f) in self.fields.iter().enumerate() {
            if f.offset != at {
                return Err(err(format!(
                    "field {} at offset {} (expected {at}): messages have no padding",
                    f.name, f.offset
                )));
            }
            at += f.ty.size();
            if let Some(c) = f.count {
                let ok = self
                    .fields
                    .get(c)
                    .is_some_and(|cf| cf.ty == FieldType::Primitive(Primitive::U32))
                    && matches!(f.ty, FieldType::Array { .. });
                if !ok || c == i {
                    return Err(err(format!(
                        "field {}: its count must be a u32 field and it an array",
                        f.name
                    )));
                }
            }
            if let FieldType::Message(m) = &f.ty {
                m.validate()?;
            }
        }
        if at != self.size || self.size == 0 {
            return Err(err(format!("fields cover {at} bytes of {}", self.size)));
        }
        Ok(())
    }
}

fn fill_example(ty: &MessageType, out: &mut [u8], next: &mut u64) {
    for (i, f) in ty.fields.iter().enumerate() {
        let slot = &mut out[f.offset..f.offset + f.ty.size()];
        if ty.is_count(i) {
            let cap = ty
                .fields
                .iter()
                .find(|g| g.count == Some(i))
                .and_then(|g| g.ty.flattened())
                .map_or(0, |(_, n)| n);
            slot.copy_from_slice(&(cap.min(2) as u32).to_ne_bytes());
        } else if f.count.is_some() {
            // A bounded sequence: its first two elements, the rest zero (unused entries
            // carry no data, and decoding leaves them zero).
            let (elem, cap) = f.ty.flattened().expect("a sequence is an array");
            let size = elem.size();
            for i in 0..cap.min(2) {
                fill_field(elem, &mut slot[i * size..(i + 1) * size], next);
            }
        } else {
            fill_field(&f.ty, slot, next);
        }
    }
}

fn fill_field(ty: &FieldType, out: &mut [u8], next: &mut u64) {
    let v = *next;
    match ty {
        FieldType::Primitive(p) => {
            *next += 1;
            // Small values fit every type; floats get a fraction a float32 holds exactly.
            let bytes: Vec<u8> = match p {
                Primitive::U8 => vec![(v % 250) as u8],
                Primitive::I8 => ((v % 120) as i8).to_ne_bytes().to_vec(),
                Primitive::U16 => ((v % 60_000) as u16).to_ne_bytes().to_vec(),
                Primitive::I16 => (-((v % 30_000) as i16)).to_ne_bytes().to_vec(),
                Primitive::U32 => (v as u32).to_ne_bytes().to_vec(),
                Primitive::I32 => (-(v as i32)).to_ne_bytes().to_vec(),
                Primitive::U64 => (v * 1_000_003).to_ne_bytes().to_vec(),
                Primitive::I64 => (-(v as i64) * 1_000_003).to_ne_bytes().to_vec(),
                Primitive::F32 => (v as f32 + 0.25).to_ne_bytes().to_vec(),
                Primitive::F64 => (-(v as f64) - 0.125).to_ne_bytes().to_vec(),
            };
            out.copy_from_slice(&bytes);
        }
        FieldType::Time => {
            *next += 1;
            out.copy_from_slice(&(v * 1_000_000_007).to_ne_bytes());
        }
        FieldType::Array { elem, len } => {
            let size = elem.size();
            for i in 0..*len {
                fill_field(elem, &mut out[i * size..(i + 1) * size], next);
            }
        }
        FieldType::Message(m) => fill_example(m, out, next),
    }
}
