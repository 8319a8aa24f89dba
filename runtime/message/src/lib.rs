//! reflex's message model.
//!
//! A sample type is declared once, as a `#[repr(C)]` struct with `#[derive(Message)]`:
//!
//! ```
//! use reflex_message::{Message, SampleHeader};
//!
//! /// An IMU reading, once per tick.
//! #[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
//! #[repr(C)]
//! #[message(type_name = "acme::ImuSample")]
//! pub struct ImuSample {
//!     /// Common header.
//!     pub header: SampleHeader,
//!     /// Angular rate about x, y, z, rad/s.
//!     pub gyro: [f64; 3],
//! }
//!
//! use reflex_message::Described;
//! let ty = ImuSample::message_type();
//! assert_eq!(ty.ros_schema_name(), "acme_msgs/msg/ImuSample");
//! assert!(reflex_message::ros2msg::definition(ty).contains("float64[3] gyro"));
//! ```
//!
//! Everything else is derived from that declaration's [`MessageType`], at run time and in
//! any process that has the description (a type defined in another binary included):
//! - the iceoryx2 type name (`ZeroCopySend`), which the services are matched by;
//! - the ROS 2 `.msg` schema ([`ros2msg`]) and the CDR encoding written to MCAP ([`cdr`]);
//! - JSON for `reflex topic echo` ([`json`]);
//! - the Python ctypes class ([`python`]);
//! - typed access to raw sample bytes ([`MessageType::read`]).
//!
//! Mistakes are compile errors. Implicit padding, which would make the layout differ
//! between languages:
//!
//! ```compile_fail
//! # use reflex_message::{Message, SampleHeader};
//! #[derive(Clone, Copy, Debug, Message)]
//! #[repr(C)]
//! #[message(type_name = "acme::Padded")]
//! pub struct Padded {
//!     pub header: SampleHeader,
//!     pub flag: u8, // 7 bytes of padding follow
//!     pub value: f64,
//! }
//! ```
//!
//! A layout Rust may reorder:
//!
//! ```compile_fail
//! # use reflex_message::{Message, SampleHeader};
//! #[derive(Clone, Copy, Debug, Message)]
//! #[message(type_name = "acme::Unordered")]
//! pub struct Unordered {
//!     pub header: SampleHeader,
//!     pub value: f64,
//! }
//! ```
//!
//! A name ROS 2 refuses:
//!
//! ```compile_fail
//! # use reflex_message::{Message, SampleHeader};
//! #[derive(Clone, Copy, Debug, Message)]
//! #[repr(C)]
//! #[message(type_name = "acme::Bad")]
//! pub struct Bad {
//!     pub header: SampleHeader,
//!     pub Value: f64,
//! }
//! ```

pub mod cdr;
mod descriptor;
mod header;
pub mod json;
pub mod python;
pub mod ros2msg;
pub mod ros_std;
mod view;

pub use descriptor::{DescriptorError, Field, FieldType, MessageType, Primitive};
pub use header::{SampleHeader, Stamped};
pub use iceoryx2::prelude::ZeroCopySend;
pub use reflex_derive::Message;

// Lets the derive's `::reflex_message` paths resolve inside this crate too.
extern crate self as reflex_message;

/// A type that can be a message field: a primitive, a fixed array, or a derived struct.
pub trait Describe {
    /// How the type appears as a field.
    fn field_type() -> FieldType;
}

/// A derived struct's full description (`#[derive(Message)]`).
///
/// # Safety
/// The description must be the type's true layout, and every bit pattern of its size a
/// valid value ([`MessageType::read`] reinterprets bytes as the type). The derive checks
/// both; implement it only through the derive.
pub unsafe trait Described: ZeroCopySend {
    /// The description, built once.
    fn message_type() -> &'static MessageType;
}

/// The bytes of a derived value, as another process or language reads them.
pub fn bytes_of<T: Described>(v: &T) -> &[u8] {
    // SAFETY: `Described` types are `repr(C)` without padding (the derive checks it), so
    // every byte of the value is initialised.
    unsafe { core::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

/// A stream's sample type: a derived struct whose first field is its [`SampleHeader`].
pub trait Message: Described + Stamped {}

macro_rules! primitives {
    ($($t:ty => $p:ident),* $(,)?) => {$(
        impl Describe for $t {
            fn field_type() -> FieldType {
                FieldType::Primitive(Primitive::$p)
            }
        }
    )*};
}

primitives!(
    u8 => U8, i8 => I8, u16 => U16, i16 => I16, u32 => U32, i32 => I32,
    u64 => U64, i64 => I64, f32 => F32, f64 => F64,
);

impl<T: Describe, const N: usize> Describe for [T; N] {
    fn field_type() -> FieldType {
        FieldType::Array {
            elem: Box::new(T::field_type()),
            len: N,
        }
    }
}
