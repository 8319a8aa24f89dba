//! The trailer world: backing a car with one or two trailers to a goal (Hougen's
//! trailer-backing task). One crate holds all of it: its state stream ([`state`]), the
//! simulation ([`world`]) and its graph node ([`sim_node`]), its drawing in the Rerun
//! recording ([`view`]), its built-in graphs (`graphs/`), and [`register`], which adds all
//! of it to a [`Registry`] with the framework's generic roles bound to this world.

pub mod sim_node;
pub mod state;
pub mod view;
pub mod world;

pub use sim_node::TrailerSim;
pub use state::{TRAILER_STATE, TrailerCommand, TrailerState};
pub use view::TrailerView;
pub use world::{StartDistribution, StartPoint, TrailerConfig, TrailerWorld};

use reflex_actuators::{BridgeNode, SupervisorNode};
use reflex_learners::{ChaosNode, HougenNode};
use reflex_recordings::{Recorder, ReplayNode};
use reflex_runtime::registry::Registry;
use reflex_runtime::role::RoleSpec;

/// The world's name, what its roles' variants are registered for.
pub const WORLD: &str = "trailer";

/// Adds the trailer world: its simulation, the supervisor and bridge, learners, recorder and replay
/// for its state, and its graphs.
pub fn register(r: &mut Registry) {
    r.role(RoleSpec::clock::<TrailerSim>().for_world(WORLD))
        .role(RoleSpec::clock::<ReplayNode<TrailerState>>().for_world(WORLD))
        .role(RoleSpec::of::<SupervisorNode<TrailerState>>().for_world(WORLD))
        .role(RoleSpec::of::<BridgeNode<TrailerState>>().for_world(WORLD))
        .role(RoleSpec::of::<HougenNode<TrailerState>>().for_world(WORLD))
        .role(RoleSpec::of::<ChaosNode<TrailerState>>().for_world(WORLD))
        .role(RoleSpec::of::<Recorder<TrailerView>>().for_world(WORLD))
        .graph("trailer", include_str!("../graphs/trailer.toml"))
        .graph(
            "trailer-replay",
            include_str!("../graphs/trailer-replay.toml"),
        );
}
