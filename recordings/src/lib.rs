//! Recordings of a run's streams.
//!
//! The [`recorder_node`] subscribes to every topic and writes `recording.mcap`
//! ([`mcap_file`]): `ros2msg` schemas and CDR messages ([`ros`]) that Foxglove, Rerun's
//! MCAP importer and ROS 2 tools decode; and `recording.rrd` ([`rerun_view`]) for the
//! Rerun viewer. The Rerun SDK is used in this crate only. [`replay`] publishes a
//! recording back into iceoryx2; [`replay_node`] does it as a graph's clock, in place of
//! the simulation.

pub mod mcap_file;
pub mod nav_view;
pub mod plots;
pub mod recorder_node;
pub mod replay;
pub mod replay_node;
pub mod rerun_view;
pub mod ros;
pub mod standard;
pub mod turtle_view;

pub use recorder_node::Recorder;
pub use replay_node::ReplayNode;

use reflex_runtime::registry::Registry;
use reflex_runtime::role::RoleSpec;

/// Registers the recorder, and the replay (the trailer world's recorded clock).
pub fn register(r: &mut Registry) {
    r.role(RoleSpec::of::<Recorder>())
        .role(RoleSpec::clock::<ReplayNode>().for_world("trailer"));
}
