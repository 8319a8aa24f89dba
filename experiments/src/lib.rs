//! The papers' experiments, run in-process on the same library types as the process graph
//! (world, learner, safety supervisor, actuator bridge), on all cores.
//!
//! [`episode`] is the control loop without IPC, [`training`] runs, freezes and evaluates
//! learners and averages learning curves, [`paper`] holds the trailer papers' experiments,
//! [`navigation`] the navigation paper's,
//! and [`report`] / [`plot`] write their CSV, Markdown and PNG output.

pub mod dqn_curves;
pub mod episode;
pub mod navigation;
pub mod paper;
pub mod parallel;
pub mod plot;
pub mod report;
pub mod training;
pub mod turtlebot;
pub mod turtlebot_stages;

pub use report::{ExperimentError, ExperimentOptions, Section};
