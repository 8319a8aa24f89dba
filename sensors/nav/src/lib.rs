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
pub use state::{NAV_STATE, NavCommand, NavState};
pub use view::NavView;
pub use world::{NavAction, NavConfig, NavWorld};

use reflex_actuators::{BridgeNode, SupervisorNode};
use reflex_learners::{ChaosNode, TdNode};
use reflex_recordings::Recorder;
use reflex_runtime::registry::Registry;
use reflex_runtime::role::RoleSpec;

/// The world's name, what its roles' variants are registered for.
pub const WORLD: &str = "nav";

/// Adds the navigation world: its simulation, the supervisor and bridge, the tabular learner and the
/// recorder for its state, and its graph.
pub fn register(r: &mut Registry) {
    r.role(RoleSpec::clock::<NavSim>().for_world(WORLD))
        .role(RoleSpec::of::<SupervisorNode<NavState>>().for_world(WORLD))
        .role(RoleSpec::of::<BridgeNode<NavState>>().for_world(WORLD))
        .role(RoleSpec::of::<ChaosNode<NavState>>().for_world(WORLD))
        .role(RoleSpec::of::<TdNode<NavState>>().for_world(WORLD))
        .role(RoleSpec::of::<Recorder<NavView>>().for_world(WORLD))
        .graph("nav", include_str!("../graphs/nav.toml"));
}

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_learners::TdControlLearner;
    use reflex_learners::td_lambda::TdControlConfig;

    /// The tabular learner registered for this world refuses, before launch, a table made
    /// for another world, naming the file and both shapes.
    #[test]
    fn a_checkpoint_of_another_worlds_table_is_refused_before_launch() {
        let dir = std::env::temp_dir().join(format!("reflex-nav-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (good, bad) = (dir.join("good.json"), dir.join("bad.json"));
        let learner = |states| TdControlLearner::new(TdControlConfig::default(), states, 3, 1);
        reflex_runtime::checkpoint::save(&good, &learner(world::NAV_STATES).state()).unwrap();
        reflex_runtime::checkpoint::save(&bad, &learner(5).state()).unwrap();
        let spec = RoleSpec::of::<TdNode<NavState>>();
        let params = |p: &std::path::Path| {
            let mut t = toml::Table::new();
            t.insert("checkpoint".into(), p.display().to_string().into());
            t
        };
        assert_eq!((spec.validate_params)(&params(&good)), Ok(()));
        let e = (spec.validate_params)(&params(&bad)).unwrap_err();
        assert!(
            e.contains("bad.json") && e.contains("5×3") && e.contains("81×3"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(dir);
    }
}
