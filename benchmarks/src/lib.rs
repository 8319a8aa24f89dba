//! The benchmark suite behind `reflex bench`: every figure is measured next to a baseline
//! in the same run, and written as JSON beside a Markdown table.
//!
//! [`handoff`]: the floor under every hop, a token passed through one shared word. [`hop`]: one sample from one process to another, zero-copy iceoryx2 against a copying
//! Unix-domain socket across payload sizes and core placements, and the reflex topic API
//! against raw iceoryx2 for the runtime's overhead. [`graph_bench`]: the trailer graph's
//! lockstep throughput by placement and its realtime jitter and latency. [`fanout`]: how a
//! tick scales with payload size and subscriber count. [`soak`]: many minutes at 1 kHz
//! with hot-swaps and SIGKILLs, and what they leave behind. [`net_bench`]: the Zenoh link
//! between hosts against the local hop, and the trailer loop with its learner offboard.

pub mod dqn_bench;
pub mod fanout;
pub mod graph_bench;
pub mod handoff;
pub mod hop;
pub mod net_bench;
pub mod recorder_bench;
pub mod soak;
pub mod suite;
