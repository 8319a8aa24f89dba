//! reflex runtime core: sample types, the typed topic API over iceoryx2, graph files, clock
//! modes, the node context and the launcher.
//!
//! Role crates (`sensors`, `learners`, `actuators`, `recordings`) depend on this crate and
//! register their roles ([`role::Role`], [`registry::Registry`]); the `reflex` binary, or
//! a user's binary, puts them together.

pub mod actuation;
pub mod catalogue;
pub mod checkpoint;
pub mod clock;
pub mod disk_space;
pub mod doorbell;
pub mod exec;
pub mod graph;
pub mod ipc_config;
pub mod launcher;
pub mod node;
pub mod ports;
pub mod ps;
pub mod raw_topic;
pub mod realtime;
pub mod recorder_pacing;
pub mod registry;
pub mod role;
pub mod samples;
pub mod serde_name;
pub mod serve;
pub mod stalled_readers;
pub mod standard_samples;
pub mod summary;
pub mod swap;
pub mod topic;
pub mod topics;
pub mod wait;
pub mod world;

pub use iceoryx2;
pub use reflex_message as message;
pub use reflex_message::Message;

/// Writes one line to this process's standard error, which for a node is its log file.
/// Unlike `eprintln!` it never panics: a node whose log is on a full disk keeps running
/// (and says what it has to say through its exit status and the launcher).
#[macro_export]
macro_rules! log_line {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        let _ = ::std::writeln!(::std::io::stderr(), $($arg)*);
    }};
}
