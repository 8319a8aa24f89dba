//! The header every stream's sample starts with.

use crate::Message;

/// Header carried by every sample of every stream.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Message)]
#[repr(C)]
#[message(type_name = "reflex::SampleHeader")]
pub struct SampleHeader {
    /// Per-publisher sequence number, starting at 0 and increasing by one per sample.
    pub sequence: u64,
    /// Control tick the sample belongs to.
    pub tick: u64,
    /// `CLOCK_MONOTONIC` time at publication (comparable across processes).
    #[message(time, rename = "stamp")]
    pub timestamp_ns: u64,
    /// Index of the publishing node in the graph file (`u32::MAX` for the launcher).
    pub source_node: u32,
    /// The publishing process's incarnation: 0, then one more per restart or hot-swap of
    /// its node. With `source_node` it names the publisher, whose `sequence` it numbers.
    pub incarnation: u32,
}

/// Access to the common header of a sample type.
pub trait Stamped: Copy + core::fmt::Debug + crate::ZeroCopySend + 'static {
    /// The sample's header.
    fn header(&self) -> &SampleHeader;
    /// The sample's header, mutable (the publisher fills it in).
    fn header_mut(&mut self) -> &mut SampleHeader;
}
