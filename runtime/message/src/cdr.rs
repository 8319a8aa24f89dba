//! CDR, the ROS 2 wire encoding MCAP stores, for any described message: little-endian,
//! with the 4-byte encapsulation header, written and read by the `cdr` crate.

use serde::de::{DeserializeSeed, Deserializer, SeqAccess, Visitor};

use crate::view::{MessageView, Shape};
use crate::{FieldType, MessageType, Primitive};

/// Why a message could not be encoded or decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("CDR {what} of {type_name}: {reason}")]
pub struct CdrError {
    /// `encoding` or `decoding`.
    pub what: &'static str,
    /// The message type.
    pub type_name: String,
    /// What went wrong.
    pub reason: String,
}

const ENCAPSULATION_LE: [u8; 4] = [0, 1, 0, 0];

/// The CDR encoding (encapsulation header first) of the sample `bytes` of type `ty`.
///
/// Written directly from the description (the recorder encodes every sample, so this is
/// its hot path): each number aligned to its size from the end of the encapsulation
/// header, little-endian, sequences with a `u32` length first. [`encode_with_serde`]
/// produces the same bytes through the `cdr` crate; a test holds the two together.
pub fn encode(ty: &MessageType, bytes: &[u8]) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::with_capacity(ty.size + 64);
    encode_into(ty, bytes, &mut out)?;
    Ok(out)
}

/// [`encode`], appended to `out`: a recorder encoding thousands of samples into one
/// buffer allocates once, not once a sample. On error `out` is as it was.
pub fn encode_into(ty: &MessageType, bytes: &[u8], out: &mut Vec<u8>) -> Result<(), CdrError> {
    if bytes.len() != ty.size {
        return Err(CdrError {
            what: "encoding",
            type_name: ty.type_name.clone(),
            reason: format!("{} bytes, expected {}", bytes.len(), ty.size),
        });
    }
    let start = out.len();
    out.extend_from_slice(&ENCAPSULATION_LE);
    write_message(ty, bytes, &mut Cdr { out, start });
    Ok(())
}

/// One message being encoded at the end of a buffer that may hold others before it.
struct Cdr<'a> {
    out: &'a mut Vec<u8>,
    /// Where the message (its encapsulation header) starts in `out`.
    start: usize,
}

impl Cdr<'_> {
    /// The message's length so far.
    fn len(&self) -> usize {
        self.out.len() - self.start
    }

    fn extend_from_slice(&mut self, bytes: &[u8]) {
        self.out.extend_from_slice(bytes);
    }
}

/// Pads `out` so that the next `align`-byte value starts aligned (counted after the
/// 4-byte encapsulation header).
fn pad(out: &mut Cdr<'_>, align: usize) {
    let at = out.len() - ENCAPSULATION_LE.len();
    let rem = at % align;
    if rem != 0 {
        let to = out.out.len() + align - rem;
        out.out.resize(to, 0);
    }
}

fn write_message(ty: &MessageType, bytes: &[u8], out: &mut Cdr<'_>) {
    for f in ty.ros_fields() {
        let field = &bytes[f.offset..f.offset + f.ty.size()];
        match ty.count_of(f, bytes) {
            Some(n) => {
                pad(out, 4);
                out.extend_from_slice(&(n as u32).to_le_bytes());
                let (elem, _) = f.ty.flattened().expect("a sequence is an array");
                write_elements(elem, field, n, out);
            }
            None => write_field(&f.ty, field, out),
        }
    }
}

fn write_elements(elem: &FieldType, bytes: &[u8], n: usize, out: &mut Cdr<'_>) {
    let size = elem.size();
    if let FieldType::Primitive(p) = elem {
        // Numbers of one size: aligned once, then their bytes as they are (this machine
        // is little-endian, as the encoding).
        if n > 0 {
            pad(out, p.size());
            out.extend_from_slice(&bytes[..n * size]);
        }
        return;
    }
    for i in 0..n {
        write_field(elem, &bytes[i * size..(i + 1) * size], out);
    }
}

fn write_field(ty: &FieldType, bytes: &[u8], out: &mut Cdr<'_>) {
    match ty {
        FieldType::Primitive(p) => {
            pad(out, p.size());
            out.extend_from_slice(&bytes[..p.size()]);
        }
        FieldType::Time => {
            let ns = u64::from_ne_bytes(bytes[..8].try_into().expect("8 bytes"));
            pad(out, 4);
            let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
            out.extend_from_slice(&sec.to_le_bytes());
            out.extend_from_slice(&((ns % 1_000_000_000) as u32).to_le_bytes());
        }
        FieldType::Message(m) => write_message(m, bytes, out),
        FieldType::Array { .. } => {
            let (elem, n) = ty.flattened().expect("an array");
            write_elements(elem, bytes, n, out);
        }
    }
}

// The encoding assumes a little-endian machine, as every platform iceoryx2 runs on here.
const _: () = assert!(cfg!(target_endian = "little"));

/// [`encode`] through serde and the `cdr` crate: the reference the direct encoder is
/// tested against.
pub fn encode_with_serde(ty: &MessageType, bytes: &[u8]) -> Result<Vec<u8>, CdrError> {
    let err = |reason: String| CdrError {
        what: "encoding",
        type_name: ty.type_name.clone(),
        reason,
    };
    if bytes.len() != ty.size {
        return Err(err(format!("{} bytes, expected {}", bytes.len(), ty.size)));
    }
    let view = MessageView {
        ty,
        bytes,
        shape: Shape::Cdr,
    };
    cdr::serialize::<_, _, cdr::CdrLe>(&view, cdr::Infinite).map_err(|e| err(e.to_string()))
}

/// The sample bytes of type `ty` that the CDR message `cdr` encodes.
pub fn decode(ty: &MessageType, cdr: &[u8]) -> Result<Vec<u8>, CdrError> {
    let err = |reason: String| CdrError {
        what: "decoding",
        type_name: ty.type_name.clone(),
        reason,
    };
    match cdr.get(..4) {
        Some(h) if h[..2] == ENCAPSULATION_LE[..2] => {}
        Some(h) => {
            return Err(err(format!(
                "encapsulation {h:02x?}: only little-endian CDR (00 01) is read"
            )));
        }
        None => return Err(err("shorter than the encapsulation header".into())),
    }
    let mut out = vec![0u8; ty.size];
    // Alignment in CDR counts from the end of the encapsulation header.
    let mut rest = &cdr[4..];
    let mut de = cdr::Deserializer::<_, _, cdr::LittleEndian>::new(&mut rest, cdr::Infinite);
    MessageSeed { ty, out: &mut out }
        .deserialize(&mut de)
        .map_err(|e| err(e.to_string()))?;
    // Writers may pad the end to 4 bytes; more left over means another layout.
    if rest.len() > 3 {
        return Err(err(format!(
            "{} bytes left over: the message was written with another definition of the type",
            rest.len()
        )));
    }
    Ok(out)
}

/// Decodes one struct into `out` (its bytes).
struct MessageSeed<'a> {
    ty: &'a MessageType,
    out: &'a mut [u8],
}

impl<'de> DeserializeSeed<'de> for MessageSeed<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        let n = self.ty.ros_fields().count();
        d.deserialize_tuple(n, self)
    }
}

impl<'de> Visitor<'de> for MessageSeed<'_> {
    type Value = ();
    fn expecting(&self, f: &mut core::fmt::Formatter) -> core::fmt::Result {
        write!(f, "a {}", self.ty.type_name)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let ty = self.ty;
        for f in ty.ros_fields() {
            let size = f.ty.size();
            let slot = &mut self.out[f.offset..f.offset + size];
            let missing = || serde::de::Error::custom(format!("field {} missing", f.ros_name));
            if let Some(count) = f.count {
                let n = seq
                    .next_element_seed(SequenceSeed {
                        ty: &f.ty,
                        out: slot,
                    })?
                    .ok_or_else(missing)?;
                let c = &ty.fields[count];
                self.out[c.offset..c.offset + 4].copy_from_slice(&(n as u32).to_ne_bytes());
            } else {
                seq.next_element_seed(FieldSeed {
                    ty: &f.ty,
                    out: slot,
                })?
                .ok_or_else(missing)?;
            }
        }
        Ok(())
    }
}

/// Decodes one field of a fixed layout into `out`.
struct FieldSeed<'a> {
    ty: &'a FieldType,
    out: &'a mut [u8],
}

impl<'de> DeserializeSeed<'de> for FieldSeed<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        use serde::Deserialize;
        macro_rules! put {
            ($t:ty) => {{
                let v = <$t>::deserialize(d)?;
                self.out.copy_from_slice(&v.to_ne_bytes());
                Ok(())
            }};
        }
        match self.ty {
            FieldType::Primitive(p) => match p {
                Primitive::U8 => put!(u8),
                Primitive::I8 => put!(i8),
                Primitive::U16 => put!(u16),
                Primitive::I16 => put!(i16),
                Primitive::U32 => put!(u32),
                Primitive::I32 => put!(i32),
                Primitive::U64 => put!(u64),
                Primitive::I64 => put!(i64),
                Primitive::F32 => put!(f32),
                Primitive::F64 => put!(f64),
            },
            FieldType::Time => {
                let (sec, nanosec) = <(i32, u32)>::deserialize(d)?;
                let ns = sec.max(0) as u64 * 1_000_000_000 + u64::from(nanosec);
                self.out.copy_from_slice(&ns.to_ne_bytes());
                Ok(())
            }
            FieldType::Message(m) => MessageSeed {
                ty: m,
                out: self.out,
            }
            .deserialize(d),
            FieldType::Array { .. } => {
                let (elem, len) = self.ty.flattened().expect("an array");
                d.deserialize_tuple(
                    len,
                    ElementsVisitor {
                        elem,
                        out: self.out,
                        max: len,
                    },
                )
                .map(|_| ())
            }
        }
    }
}

/// Decodes a bounded sequence into the first elements of its array; returns how many.
struct SequenceSeed<'a> {
    ty: &'a FieldType,
    out: &'a mut [u8],
}

impl<'de> DeserializeSeed<'de> for SequenceSeed<'_> {
    type Value = usize;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<usize, D::Error> {
        let (elem, max) = self.ty.flattened().expect("a sequence is an array");
        d.deserialize_seq(ElementsVisitor {
            elem,
            out: self.out,
            max,
        })
    }
}

struct ElementsVisitor<'a> {
    elem: &'a FieldType,
    out: &'a mut [u8],
    max: usize,
}

impl<'de> Visitor<'de> for ElementsVisitor<'_> {
    type Value = usize;
    fn expecting(&self, f: &mut core::fmt::Formatter) -> core::fmt::Result {
        write!(f, "at most {} elements", self.max)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<usize, A::Error> {
        let size = self.elem.size();
        let mut n = 0;
        loop {
            if n == self.max {
                // A fixed array is exactly `max` long; a sequence longer than its bound is
                // refused rather than cut.
                return match seq.size_hint() {
                    Some(left) if left > 0 => Err(serde::de::Error::custom(format!(
                        "{} elements, more than the bound {}",
                        n + left,
                        self.max
                    ))),
                    _ => Ok(n),
                };
            }
            let slot = &mut self.out[n * size..(n + 1) * size];
            match seq.next_element_seed(FieldSeed {
                ty: self.elem,
                out: slot,
            })? {
                Some(()) => n += 1,
                None => return Ok(n),
            }
        }
    }
}
