//! World simulations. Each world is a plain library type ([`trailer::TrailerWorld`]) that
//! runs in-process, plus a thin node adapter ([`trailer_node`]) that runs it as the clock of
//! a process graph.

pub mod lidar;
pub mod nav;
pub mod nav_node;
pub mod trailer;
pub mod trailer_node;
pub mod turtlebot;
pub mod turtlebot_node;
pub mod world_ports;

pub use nav::{NavAction, NavConfig, NavWorld};
pub use nav_node::NavSim;
pub use trailer::{StartDistribution, TrailerConfig, TrailerWorld};
pub use trailer_node::TrailerSim;
pub use turtlebot::{TurtleConfig, TurtleWorld};
pub use turtlebot_node::TurtleSim;

use reflex_runtime::registry::Registry;
use reflex_runtime::role::RoleSpec;

/// Registers the world simulations, each the clock of its world.
pub fn register(r: &mut Registry) {
    r.role(RoleSpec::clock::<TrailerSim>().for_world("trailer"))
        .role(RoleSpec::clock::<NavSim>().for_world("nav"))
        .role(RoleSpec::clock::<TurtleSim>().for_world("turtlebot"));
}
