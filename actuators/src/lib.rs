//! The actuator path: the [`supervisor::SafetySupervisor`], the only publisher of actuator
//! commands, and the [`bridge::ActuatorBridge`], which applies approved commands to the
//! vehicle. Both are plain library types with thin node adapters.

pub mod bridge;
pub mod bridge_node;
pub mod supervisor;
pub mod supervisor_node;

pub use bridge::{ActuatorBridge, BridgeConfig};
pub use bridge_node::BridgeNode;
pub use supervisor::{SafetySupervisor, SupervisorConfig};
pub use supervisor_node::SupervisorNode;

use reflex_runtime::registry::Registry;
use reflex_runtime::role::RoleSpec;

/// Registers the actuator bridge. The safety supervisor is generic over the state it
/// supervises ([`supervisor_node::SupervisedState`]); each world registers its variant.
pub fn register(r: &mut Registry) {
    r.role(RoleSpec::of::<BridgeNode>());
}
