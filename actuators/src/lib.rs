//! The actuator path: the [`supervisor::SafetySupervisor`], the only publisher of actuator
//! commands, and the [`bridge::ActuatorBridge`], which applies approved commands to the
//! vehicle. Both are plain library types with thin node adapters.

pub mod bridge;
pub mod bridge_node;
pub mod supervisor;
pub mod supervisor_node;

pub use bridge::{ActuatorBridge, BridgeConfig};
pub use bridge_node::ROLE as ACTUATOR_BRIDGE_ROLE;
pub use supervisor::{SafetySupervisor, SupervisorConfig};
pub use supervisor_node::NAV_ROLE as NAV_SAFETY_SUPERVISOR_ROLE;
pub use supervisor_node::ROLE as SAFETY_SUPERVISOR_ROLE;
pub use supervisor_node::TURTLEBOT_ROLE as TURTLEBOT_SAFETY_SUPERVISOR_ROLE;
