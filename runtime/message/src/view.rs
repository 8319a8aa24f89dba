//! A sample's bytes seen through its description, as a `serde::Serialize` value: the one
//! walk behind both the CDR encoding and the JSON form.

use serde::ser::{SerializeMap, SerializeSeq, SerializeTuple};
use serde::{Serialize, Serializer};

use crate::{Field, FieldType, MessageType, Primitive};

/// Which shape the walk produces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Shape {
    /// Structs as tuples (CDR has no field names), fixed arrays as tuples (no length).
    Cdr,
    /// Structs as maps keyed by ROS 2 field name, arrays as flat lists.
    Json,
}

/// One struct's bytes.
pub(crate) struct MessageView<'a> {
    pub ty: &'a MessageType,
    pub bytes: &'a [u8],
    pub shape: Shape,
}

struct FieldView<'a> {
    ty: &'a FieldType,
    bytes: &'a [u8],
    shape: Shape,
    /// For a bounded sequence: how many elements count.
    count: Option<usize>,
}

struct Time(u64);

impl Serialize for Time {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        // builtin_interfaces/Time: seconds as int32 (saturating), nanoseconds within it.
        let sec = (self.0 / 1_000_000_000).min(i32::MAX as u64) as i32;
        let nanosec = (self.0 % 1_000_000_000) as u32;
        (sec, nanosec).serialize(s)
    }
}

struct TimeJson(u64);

impl Serialize for TimeJson {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(2))?;
        m.serialize_entry(
            "sec",
            &((self.0 / 1_000_000_000).min(i32::MAX as u64) as i32),
        )?;
        m.serialize_entry("nanosec", &((self.0 % 1_000_000_000) as u32))?;
        m.end()
    }
}

fn primitive<S: Serializer>(p: Primitive, b: &[u8], s: S) -> Result<S::Ok, S::Error> {
    macro_rules! rd {
        ($t:ty) => {
            <$t>::from_ne_bytes(b[..size_of::<$t>()].try_into().unwrap())
        };
    }
    match p {
        Primitive::U8 => s.serialize_u8(rd!(u8)),
        Primitive::I8 => s.serialize_i8(rd!(i8)),
        Primitive::U16 => s.serialize_u16(rd!(u16)),
        Primitive::I16 => s.serialize_i16(rd!(i16)),
        Primitive::U32 => s.serialize_u32(rd!(u32)),
        Primitive::I32 => s.serialize_i32(rd!(i32)),
        Primitive::U64 => s.serialize_u64(rd!(u64)),
        Primitive::I64 => s.serialize_i64(rd!(i64)),
        Primitive::F32 => s.serialize_f32(rd!(f32)),
        Primitive::F64 => s.serialize_f64(rd!(f64)),
    }
}

impl Serialize for FieldView<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.ty {
            FieldType::Primitive(p) => primitive(*p, self.bytes, s),
            FieldType::Time => {
                let ns = u64::from_ne_bytes(self.bytes[..8].try_into().unwrap());
                match self.shape {
                    Shape::Cdr => Time(ns).serialize(s),
                    Shape::Json => TimeJson(ns).serialize(s),
                }
            }
            FieldType::Message(m) => MessageView {
                ty: m,
                bytes: &self.bytes[..m.size],
                shape: self.shape,
            }
            .serialize(s),
            FieldType::Array { .. } => {
                let (elem, len) = self.ty.flattened().expect("an array");
                let n = self.count.unwrap_or(len);
                let size = elem.size();
                let item = |i: usize| FieldView {
                    ty: elem,
                    bytes: &self.bytes[i * size..(i + 1) * size],
                    shape: self.shape,
                    count: None,
                };
                if self.count.is_some() || self.shape == Shape::Json {
                    let mut seq = s.serialize_seq(Some(n))?;
                    for i in 0..n {
                        seq.serialize_element(&item(i))?;
                    }
                    seq.end()
                } else {
                    let mut t = s.serialize_tuple(n)?;
                    for i in 0..n {
                        t.serialize_element(&item(i))?;
                    }
                    t.end()
                }
            }
        }
    }
}

impl<'a> MessageView<'a> {
    fn field(&self, f: &'a Field) -> FieldView<'a> {
        FieldView {
            ty: &f.ty,
            bytes: &self.bytes[f.offset..f.offset + f.ty.size()],
            shape: self.shape,
            count: self.ty.count_of(f, self.bytes),
        }
    }
}

impl Serialize for MessageView<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let fields: Vec<&Field> = self.ty.ros_fields().collect();
        match self.shape {
            Shape::Cdr => {
                let mut t = s.serialize_tuple(fields.len())?;
                for f in fields {
                    t.serialize_element(&self.field(f))?;
                }
                t.end()
            }
            Shape::Json => {
                let mut m = s.serialize_map(Some(fields.len()))?;
                for f in fields {
                    m.serialize_entry(&f.ros_name, &self.field(f))?;
                }
                m.end()
            }
        }
    }
}
