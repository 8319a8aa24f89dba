//! Recordings of a run's streams.
//!
//! The [`recorder_node`] subscribes to every topic and writes `recording.mcap`
//! ([`mcap_file`]): `ros2msg` schemas and CDR messages ([`ros`]) that Foxglove, Rerun's
//! MCAP importer and ROS 2 tools decode; and `recording.rrd` ([`rerun_view`]) for the
//! Rerun viewer, with the world's own drawing ([`world_view`]). The Rerun SDK is used in this crate only. [`replay`] publishes a
//! recording back into iceoryx2; [`replay_node`] does it as a graph's clock, in place of
//! the simulation.

pub mod layout;
pub mod live_sink;
pub mod mcap_file;
pub mod plots;
pub mod recorder_node;
pub mod recorder_priority;
pub mod replay;
pub mod replay_node;
pub mod rerun_view;
pub mod ros;
pub mod world_view;

pub use recorder_node::Recorder;
pub use replay_node::ReplayNode;
/// The Rerun SDK, for world views ([`world_view::WorldView`]): one pinned version, used
/// through this crate only.
pub use rerun;

use reflex_runtime::registry::Registry;
use reflex_runtime::role::RoleSpec;

/// Registers the generic recorder, for graphs of a world without a view of its own. The
/// replay, generic over the world state, is registered by each world that offers it.
pub fn register(r: &mut Registry) {
    r.role(RoleSpec::of::<Recorder>());
}
