//! The actuator path: the [`supervisor::SafetySupervisor`], the only publisher of actuator
//! commands, and the actuator [`bridge`], which applies approved commands to the vehicle.
//! Both are generic over the world's command type ([`reflex_runtime::actuation`]), plain
//! library code with thin node adapters; each world registers its variants of the two
//! roles ([`SupervisorNode`], [`BridgeNode`]).

pub mod bridge;
pub mod bridge_node;
pub mod supervisor;
pub mod supervisor_node;
#[cfg(test)]
mod test_rig;

pub use bridge::BridgeConfig;
pub use bridge_node::BridgeNode;
pub use supervisor::{SafetySupervisor, SupervisorConfig};
pub use supervisor_node::SupervisorNode;
