//! `zenoh-bridge`: one graph across hosts. A bridge node on each host exports some of
//! its graph's topics to the other over Zenoh and imports others from it, sample bytes as
//! they are, each with an attachment naming its type ([`wire`]). The robot keeps its
//! clock, supervisor and actuators; the other host (an offboard learner) runs a graph
//! without a clock, whose ticks come over the link.
//!
//! - [`config`]: endpoints and topics, and the safety rule on imports;
//! - [`wire`]: keys, attachment, type check;
//! - [`link`]: the Zenoh session;
//! - [`export`], [`import`]: the two directions;
//! - [`bridge_node`]: the node's lifecycle;
//! - [`ros2`]: a ROS 2 robot's own topics, in rmw_zenoh's wire format (ROS 2 Jazzy).

pub mod bridge_node;
pub mod config;
pub mod export;
pub mod import;
pub mod link;
pub mod ros2;
pub mod wire;

pub use bridge_node::{ROLE, role_spec};
pub use config::ZenohBridgeConfig;

use reflex_runtime::registry::Registry;

/// Why a bridge could not run.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The session could not be opened.
    #[error(transparent)]
    Link(#[from] link::LinkError),
    /// A Zenoh declaration or the import thread failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// A bridged topic is not one of the graph's (the graph check prevents it).
    #[error("topic {0:?} is not in the graph")]
    Topic(String),
    /// A local port could not be opened or used.
    #[error(transparent)]
    Port(#[from] reflex_runtime::topic::TopicError),
    /// The iceoryx2 node of the import thread.
    #[error(transparent)]
    Node(#[from] reflex_runtime::node::NodeError),
    /// Nobody on the link took an export in time (lockstep start).
    #[error(
        "no host took {key} within {seconds} s: start the other graph, with a zenoh-bridge that imports it, and check the endpoints (listen {listen:?}, connect {connect:?})"
    )]
    NoPeer {
        /// The export's key.
        key: String,
        /// How long it waited.
        seconds: f64,
        /// This bridge's listen endpoints.
        listen: Vec<String>,
        /// This bridge's connect endpoints.
        connect: Vec<String>,
    },
    /// A ROS 2 topic read into the graph sent nothing in time (start).
    #[error(
        "nothing on {key} within {seconds} s: is the robot up, on rmw_zenoh (RMW_IMPLEMENTATION=rmw_zenoh_cpp) with its router (ros2 run rmw_zenoh_cpp rmw_zenohd), and does connect {connect:?} reach that router? `ros2 topic info -v` on the robot shows the topic's type and hash"
    )]
    NoRobot {
        /// The data key.
        key: String,
        /// How long it waited.
        seconds: f64,
        /// This bridge's connect endpoints.
        connect: Vec<String>,
    },
}

/// Adds the `zenoh-bridge` role.
pub fn register(r: &mut Registry) {
    r.role(role_spec());
}
