//! The TurtleBot3 worlds of ROBOTIS's DQN stages 1–4: a burger robot with a 2-D LiDAR
//! driving to goals among walls and (moving) cylinders. One crate holds all of it: its
//! state stream ([`state`]), the simulation ([`world`], over a ray-cast [`lidar`]) and its
//! graph node ([`sim_node`]), a real robot in its place ([`robot_node`]), its drawing in the Rerun recording ([`view`]) and its
//! standard ROS 2 copies ([`ros`]: LaserScan, Odometry), its built-in graphs (`graphs/`),
//! and [`register`].

pub mod lidar;
pub mod robot_node;
pub mod ros;
pub mod sim_node;
pub mod state;
pub mod view;
pub mod world;

pub use robot_node::TurtleRobot;
pub use sim_node::TurtleSim;
pub use state::{TURTLEBOT_STATE, TurtleCommand, TurtleState};
pub use view::TurtleView;
pub use world::{TurtleConfig, TurtleWorld};

use reflex_actuators::{BridgeNode, SupervisorNode};
use reflex_learners::{ChaosNode, DqnNode};
use reflex_recordings::Recorder;
use reflex_runtime::registry::Registry;
use reflex_runtime::role::RoleSpec;

/// The world's name, what its roles' variants are registered for.
pub const WORLD: &str = "turtlebot";

/// The four stages' built-in graphs, `(name, TOML)`: what `reflex launch turtlebot-stageN`
/// runs, and what in-process experiments read their settings from.
pub const STAGE_GRAPHS: [(&str, &str); 4] = [
    (
        "turtlebot-stage1",
        include_str!("../graphs/turtlebot-stage1.toml"),
    ),
    (
        "turtlebot-stage2",
        include_str!("../graphs/turtlebot-stage2.toml"),
    ),
    (
        "turtlebot-stage3",
        include_str!("../graphs/turtlebot-stage3.toml"),
    ),
    (
        "turtlebot-stage4",
        include_str!("../graphs/turtlebot-stage4.toml"),
    ),
];

/// Adds the TurtleBot3 worlds: the simulation, the supervisor and bridge, the DQN and the recorder
/// for its state, and the four stages' graphs.
pub fn register(r: &mut Registry) {
    r.role(RoleSpec::clock::<TurtleSim>().for_world(WORLD))
        .role(RoleSpec::clock::<TurtleRobot>().for_world(WORLD))
        .role(RoleSpec::of::<SupervisorNode<TurtleState>>().for_world(WORLD))
        .role(RoleSpec::of::<BridgeNode<TurtleState>>().for_world(WORLD))
        .role(RoleSpec::of::<ChaosNode<TurtleState>>().for_world(WORLD))
        .role(RoleSpec::of::<DqnNode<TurtleState>>().for_world(WORLD))
        .role(RoleSpec::of::<Recorder<TurtleView>>().for_world(WORLD));
    for (name, text) in STAGE_GRAPHS {
        r.graph(name, text);
    }
}
