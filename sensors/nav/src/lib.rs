//! The navigation world of the tabular Sarsa(λ)/Watkins Q(λ) paper: a robot, a target and
//! obstacles in a walled arena, seen as 3⁴ discrete states. One crate holds all of it: its
//! state stream ([`state`]), the simulation ([`world`]) and its graph node ([`sim_node`]),
//! its drawing in the Rerun recording ([`view`]), its built-in graph (`graphs/`), and
//! [`register`].

pub mod sim_node;
pub mod state;
pub mod view;
pub mod world;

pub use sim_node::NavSim;
pub use state::{NAV_STATE, NavState};
pub use view::NavView;
pub use world::{NavAction, NavConfig, NavWorld};

use reflex_actuators::SupervisorNode;
use reflex_learners::TdNode;
use reflex_recordings::Recorder;
use reflex_runtime::registry::Registry;
use reflex_runtime::role::RoleSpec;

/// The world's name, what its roles' variants are registered for.
pub const WORLD: &str = "nav";

/// Adds the navigation world: its simulation, the supervisor, the tabular learner and the
/// recorder for its state, and its graph.
pub fn register(r: &mut Registry) {
    r.role(RoleSpec::clock::<NavSim>().for_world(WORLD))
        .role(RoleSpec::of::<SupervisorNode<NavState>>().for_world(WORLD))
        .role(RoleSpec::of::<TdNode<NavState>>().for_world(WORLD))
        .role(RoleSpec::of::<Recorder<NavView>>().for_world(WORLD))
        .graph("nav", include_str!("../graphs/nav.toml"));
}
