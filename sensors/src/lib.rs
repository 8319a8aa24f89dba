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
pub mod world_clock;

pub use nav::{NavAction, NavConfig, NavWorld};
pub use nav_node::ROLE as NAV_SIM_ROLE;
pub use trailer::{StartDistribution, TrailerConfig, TrailerWorld};
pub use trailer_node::ROLE as TRAILER_SIM_ROLE;
pub use turtlebot::{TurtleConfig, TurtleWorld};
pub use turtlebot_node::ROLE as TURTLEBOT_SIM_ROLE;
