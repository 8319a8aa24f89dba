//! The TurtleBot3 machine-learning worlds (stages 1–4), as in the public ROBOTIS
//! `turtlebot3_machine_learning` setup (ROS 1) that both DQN papers
//! (`dqn-turtlebot3-navigation-gazebo`, `dqn-obstacle-avoidance-turtlebot3-stages`) ran in
//! Gazebo: a differential-drive robot at a constant 0.15 m/s picks one of five yaw rates
//! every 0.2 s, sees a 24-beam LiDAR scan plus the goal's bearing and distance, and is
//! rewarded by ROBOTIS's yaw/distance shaping ([`robotis_reward`]).
//!
//! Units: metres, radians, seconds. The origin is the arena's centre, heading 0 points
//! along +x and positive angles turn left. The LiDAR sits at the robot's centre, as the
//! ROBOTIS state assumes (collision is "the nearest return is under 0.13 m").
//!
//! Every constant of the stages comes from ROBOTIS's ROS 1 sources, the ones the papers
//! ran (both on ROS Kinetic): `turtlebot3_simulations` (branch `noetic-devel`, its
//! `turtlebot3_gazebo` world and model files are the same on `kinetic-devel`) and
//! `turtlebot3_machine_learning` (commit `0177416`, the last ROBOTIS-only one of the DQN
//! nodes). Each constant names its file.
//!
//! - Stage 1: a square of 0.15 m thick walls whose inner faces are at ±1.85 m (a 3.7 m
//!   free interior), nothing else.
//! - Stage 2: plus four cylinders, r 0.15 m, at (±0.6, ±0.6).
//! - Stage 3: the same cylinders orbiting the origin at 0.5 rad/s.
//! - Stage 4: ROBOTIS's plaza: outer walls at ±2.35 m, eight inner walls
//!   ([`PLAZA_INNER_WALLS`]), two cylinders of r 0.12 m on ROBOTIS's waypoint loops
//!   ([`PLAZA_CYLINDER_PATHS`]), the robot starting at (−0.7, 0); goals from ROBOTIS's
//!   fixed list.
//!
//! The ROS 2 ports of these worlds (`humble-devel` and later) are different worlds: one
//! 4.85 m arena for every stage, cylinders at (±1, ±1), and a stage 3 that turns once
//! every 40 s. They are not what the papers measured.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};

use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use reflex_runtime::samples::{Pose2, TrialOutcome, TrialResult};

use crate::lidar::{Circle, Scene, Segment, square};
use crate::state::{Cylinder, LIDAR_MAX_BEAMS, TURTLE_MAX_CYLINDERS, TurtleState};

/// The walls' thickness, m: every wall of ROBOTIS's stage models is a box 0.15 m deep.
pub const WALL_THICKNESS: f64 = 0.15;

/// Half the side of the stage 1–3 arena, m, to the walls' inner faces: the four
/// `<size>4 0.15 0.5</size>` walls of `turtlebot3_gazebo/models/turtlebot3_square/model.sdf`
/// are centred at ±1.925 m.
pub const ARENA_HALF: f64 = 1.925 - WALL_THICKNESS / 2.0;
/// Half the side of the stage 4 plaza, m, to the outer walls' inner faces: the
/// `<size>5 0.15 0.5</size>` walls `Wall_0`, `Wall_2`, `Wall_3`, `Wall_4` of
/// `turtlebot3_gazebo/models/turtlebot3_plaza/model.sdf` are centred at ±2.425 m.
pub const PLAZA_HALF: f64 = 2.425 - WALL_THICKNESS / 2.0;
/// The stage 2–3 cylinders' radius, m (`<radius>0.15</radius>`,
/// `turtlebot3_gazebo/worlds/turtlebot3_stage_2.world`).
pub const CYLINDER_RADIUS: f64 = 0.15;
/// The stage 2–3 cylinders' starting centres, m (the same world file's four link poses;
/// also `respawnGoal.py`'s `obstacle_1`–`obstacle_4`).
pub const STAGE_CYLINDERS: [[f64; 2]; 4] = [[0.6, 0.6], [-0.6, 0.6], [-0.6, -0.6], [0.6, -0.6]];

/// The stage 4 plaza's inner walls: 1 m × 0.15 m boxes, `[x, y, yaw]` of each centre, m
/// and rad: `Wall_7`, `Wall_9`, `Wall_11`, `Wall_13`, `Wall_15`, `Wall_17`, `Wall_19` and
/// `Wall_21` of `turtlebot3_gazebo/models/turtlebot3_plaza/model.sdf`.
pub const PLAZA_INNER_WALLS: [[f64; 3]; 8] = [
    [-1.064, 1.548, 0.0],
    [-1.502, 0.092, -FRAC_PI_2],
    [-1.937, -1.467, 0.0],
    [-0.22, -1.866, -FRAC_PI_2],
    [1.195, -1.002, FRAC_PI_2],
    [1.288, 1.93, -FRAC_PI_2],
    [1.91128, 0.4632, 0.0],
    [0.204, 0.215, -FRAC_PI_2],
];
/// The length of each of [`PLAZA_INNER_WALLS`], m.
pub const PLAZA_WALL_LENGTH: f64 = 1.0;

/// The stage 4 cylinders' radius, m (`obstacle_1` and `obstacle_2`,
/// `<radius>0.12</radius>`, `turtlebot3_gazebo/worlds/turtlebot3_stage_4.world`).
pub const PLAZA_CYLINDER_RADIUS: f64 = 0.12;

/// The stage 4 moving cylinders: closed loops of `[x, y, dx, dy]`, m. Each cylinder starts
/// at the first waypoint and leaves waypoint `i` for `i + 1` by a step of `(dx, dy)`
/// every `plaza_step_period_s`, as ROBOTIS's `combination_obstacle_1` and
/// `combination_obstacle_2` nodes (`turtlebot3_dqn/nodes/`) move `obstacle_1` from (2, 2)
/// and `obstacle_2` from (−2, −2): 0.07–0.21 m/s.
pub const PLAZA_CYLINDER_PATHS: [&[[f64; 4]]; 2] = [
    &[
        [2.0, 2.0, -0.005, -0.012],
        [1.5, 0.8, -0.01, 0.007],
        [0.5, 1.5, -0.008, -0.002],
        [-0.3, 1.3, -0.007, -0.005],
        [-1.0, 0.8, -0.01, 0.007],
        [-2.0, 1.5, -0.002, -0.007],
        [-2.2, 0.8, 0.004, -0.011],
        [-1.8, -0.3, 0.003, -0.007],
        [-1.5, -1.0, 0.009, 0.007],
        [-0.6, -0.3, 0.011, -0.011],
        [0.5, -1.4, 0.006, -0.006],
        [1.1, -2.0, 0.009, 0.01],
        [2.0, -1.0, -0.008, 0.01],
        [1.2, 0.0, -0.007, 0.005],
        [0.5, 0.5, 0.017, 0.008],
        [2.2, 1.3, -0.002, 0.007],
    ],
    &[
        [-2.0, -2.0, 0.007, -0.001],
        [-1.3, -2.1, 0.009, 0.009],
        [-0.4, -1.2, -0.006, 0.006],
        [-1.0, -0.6, 0.008, -0.001],
        [-0.2, -0.7, 0.013, -0.013],
        [1.1, -2.0, 0.009, 0.01],
        [2.0, -1.0, -0.008, 0.01],
        [1.2, 0.0, -0.007, 0.02],
        [0.5, 2.0, -0.013, -0.001],
        [-2.1, 1.8, 0.008, -0.008],
        [-0.5, 0.2, -0.002, -0.0115],
        [-0.9, -2.1, -0.011, 0.001],
    ],
];

/// Where the robot starts each episode in stage 4, m: `x_pos` −0.7 of
/// `turtlebot3_gazebo/launch/turtlebot3_stage_4.launch` (stages 1–3 start at the origin).
pub const PLAZA_START: [f64; 2] = [-0.7, 0.0];

/// The first goal of a run, m: `respawnGoal.py`'s `init_goal_x`, `init_goal_y`.
pub const FIRST_GOAL: [f64; 2] = [0.6, 0.0];

/// ROBOTIS's stage 4 goal list, m (`respawnGoal.py`'s `goal_x_list`, `goal_y_list`).
pub const PLAZA_GOALS: [[f64; 2]; 13] = [
    [0.6, 0.0],
    [1.9, -0.5],
    [0.5, -1.9],
    [0.2, 1.5],
    [-0.8, -0.9],
    [-1.0, 1.0],
    [-1.9, 1.1],
    [0.5, -1.5],
    [2.0, 1.5],
    [0.5, 1.8],
    [0.0, -1.0],
    [-0.1, 1.6],
    [-2.0, -0.8],
];

/// The per-step reward before the terminal cases.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum TurtleReward {
    /// ROBOTIS's yaw/distance shaping ([`robotis_reward`]): the spec, and the default.
    #[default]
    Robotis,
    /// Progress: 100 × the metres gained on the goal this step (+3 for a full step
    /// straight at it), so facing the goal pays nothing unless the robot gets nearer.
    Progress,
    /// The obstacle-avoidance paper's scheme, Jaradat et al. (2011) ([`jaradat_reward`]):
    /// ±1 for leaving or entering the non-safe zone near obstacles, −1 for closing in
    /// inside it, and (unless `goal_reward`/`collision_reward` say otherwise) +2 for the
    /// goal and −2 for a collision.
    Jaradat,
}

/// The obstacle-avoidance paper's per-step reward (Jaradat et al. 2011) before the terminal
/// cases. A state is safe (SS) when the nearest return is at least `safe_m`, non-safe (NS)
/// otherwise; `before` and `after` are the nearest return's range either side of the step.
/// The paper: NS→SS +1, NS→NS moving away 0, SS→NS −1, NS→NS closing in −1. It gives no
/// value for SS→SS; ours is 0, so away from obstacles only the goal pays.
pub fn jaradat_reward(before: f64, after: f64, safe_m: f64) -> f64 {
    match (before >= safe_m, after >= safe_m) {
        (true, true) => 0.0,
        (false, true) => 1.0,
        (true, false) => -1.0,
        (false, false) if after < before => -1.0,
        (false, false) => 0.0,
    }
}

/// Why a world cannot be built.
#[derive(Debug, thiserror::Error)]
#[error("turtlebot world: {field} = {value}: {reason}")]
pub struct TurtleConfigError {
    /// The parameter.
    pub field: &'static str,
    /// Its value.
    pub value: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

/// The world's parameters (the `turtlebot-sim` node's `params`). Every field has the
/// default documented on it: the ROBOTIS values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TurtleConfig {
    /// The stage, 1 to 4 (1).
    pub stage: u32,
    /// LiDAR beams, evenly spaced over the full circle from straight ahead,
    /// counter-clockwise (24; up to 360).
    pub beams: usize,
    /// Shortest range the LiDAR reports, m (0.12); nearer returns read as this.
    pub range_min_m: f64,
    /// Longest range, m (3.5); no return reads as this.
    pub range_max_m: f64,
    /// Gaussian range noise σ, m (0.01).
    pub range_noise_m: f64,
    /// Simulated time per agent step, s (0.2: the 5 Hz scan).
    pub step_s: f64,
    /// Forward speed of every action, m/s (0.15, ROBOTIS's DQN environment); the state
    /// carries it, and a learner commands it.
    pub linear_speed: f64,
    /// Fastest yaw rate, m/s (1.5): the outer actions, and the reward's turn scale.
    pub max_angular_speed: f64,
    /// Actions: 5 (+1.5, +0.75, 0, −0.75, −1.5 rad/s) or 3 (+1.5, 0, −1.5).
    pub actions: usize,
    /// Collision when the nearest return is under this, m (0.13).
    pub collision_m: f64,
    /// Goal when the robot is within this of it, m (0.2).
    pub goal_m: f64,
    /// The step limit of an episode (501: ROBOTIS's training loop ends an episode after
    /// its step `t >= 500`, counting from 0).
    pub max_steps: u32,
    /// End the episode after this many goals (unset: only a collision or the step limit
    /// ends it, as in ROBOTIS training; `reflex eval` sets 1).
    pub goals_per_episode: Option<u32>,
    /// After a collision or time-out, the next episode tries the same goal again (true:
    /// ROBOTIS draws a goal only when one is reached; `reflex eval` sets false, so each
    /// test episode has a goal of its own).
    pub retry_goal_after_failure: bool,
    /// Stage 3: the cylinders' orbit rate about the origin, rad/s (0.5: the
    /// `moving_obstacle` node sets `twist.angular.z = 0.5` on the cylinder model).
    pub orbit_rad_s: f64,
    /// Stage 4: the time between the moving cylinders' steps along their loops, s (0.1:
    /// the `combination_obstacle` nodes' `time.sleep(0.1)`).
    pub plaza_step_period_s: f64,
    /// The collision reward (unset: −200 in stage 1, −150 in stages 2–3, −500 in stage 4).
    pub collision_reward: Option<f64>,
    /// The goal reward (unset: +200 in stages 1–3, +1000 in stage 4).
    pub goal_reward: Option<f64>,
    /// The per-step reward: `robotis` (default), `progress` or `jaradat`.
    pub reward: TurtleReward,
    /// `reward = "jaradat"`: a state is non-safe when the nearest return is under this, m
    /// (0.5, ours: the paper gives none; it is the distance under which ROBOTIS's stage 4
    /// reward adds its obstacle penalty).
    pub safe_distance_m: f64,
}

impl Default for TurtleConfig {
    fn default() -> Self {
        Self {
            stage: 1,
            beams: 24,
            range_min_m: 0.12,
            range_max_m: 3.5,
            range_noise_m: 0.01,
            step_s: 0.2,
            linear_speed: 0.15,
            max_angular_speed: 1.5,
            actions: 5,
            collision_m: 0.13,
            goal_m: 0.2,
            max_steps: 501,
            goals_per_episode: None,
            retry_goal_after_failure: true,
            orbit_rad_s: 0.5,
            plaza_step_period_s: 0.1,
            collision_reward: None,
            goal_reward: None,
            reward: TurtleReward::Robotis,
            safe_distance_m: 0.5,
        }
    }
}

fn check(
    ok: bool,
    field: &'static str,
    value: impl ToString,
    reason: &'static str,
) -> Result<(), TurtleConfigError> {
    if ok {
        Ok(())
    } else {
        Err(TurtleConfigError {
            field,
            value: value.to_string(),
            reason,
        })
    }
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

impl TurtleConfig {
    /// Checks every field; the error names it.
    pub fn validate(&self) -> Result<(), TurtleConfigError> {
        check(
            (1..=4).contains(&self.stage),
            "stage",
            self.stage,
            "must be 1, 2, 3 or 4",
        )?;
        check(
            (1..=LIDAR_MAX_BEAMS).contains(&self.beams),
            "beams",
            self.beams,
            "must be in 1..=360",
        )?;
        check(
            positive(self.range_min_m),
            "range_min_m",
            self.range_min_m,
            "must be positive",
        )?;
        check(
            positive(self.range_max_m) && self.range_max_m > self.range_min_m,
            "range_max_m",
            self.range_max_m,
            "must be above range_min_m",
        )?;
        check(
            self.range_noise_m.is_finite() && self.range_noise_m >= 0.0,
            "range_noise_m",
            self.range_noise_m,
            "must be 0 or more",
        )?;
        check(
            positive(self.step_s),
            "step_s",
            self.step_s,
            "must be positive",
        )?;
        check(
            positive(self.linear_speed),
            "linear_speed",
            self.linear_speed,
            "must be positive",
        )?;
        check(
            positive(self.max_angular_speed),
            "max_angular_speed",
            self.max_angular_speed,
            "must be positive",
        )?;
        check(
            matches!(self.actions, 3 | 5),
            "actions",
            self.actions,
            "must be 3 or 5",
        )?;
        check(
            positive(self.collision_m),
            "collision_m",
            self.collision_m,
            "must be positive",
        )?;
        check(
            positive(self.goal_m),
            "goal_m",
            self.goal_m,
            "must be positive",
        )?;
        check(
            self.max_steps >= 1,
            "max_steps",
            self.max_steps,
            "must be at least 1",
        )?;
        if let Some(g) = self.goals_per_episode {
            check(g >= 1, "goals_per_episode", g, "must be at least 1")?;
        }
        check(
            self.orbit_rad_s.is_finite(),
            "orbit_rad_s",
            self.orbit_rad_s,
            "must be a number",
        )?;
        check(
            positive(self.plaza_step_period_s),
            "plaza_step_period_s",
            self.plaza_step_period_s,
            "must be a positive number",
        )?;
        check(
            positive(self.safe_distance_m) && self.safe_distance_m > self.collision_m,
            "safe_distance_m",
            self.safe_distance_m,
            "must exceed collision_m",
        )?;
        for (field, v) in [
            ("collision_reward", self.collision_reward),
            ("goal_reward", self.goal_reward),
        ] {
            if let Some(v) = v {
                check(v.is_finite(), field, v, "must be a number")?;
            }
        }
        Ok(())
    }

    /// The yaw rate of action `i` (0 is the leftmost turn), rad/s.
    pub fn angular_velocity(&self, action: usize) -> f64 {
        action_angular_velocity(action, self.actions, self.max_angular_speed)
    }

    /// The collision reward in force.
    pub fn collision_reward(&self) -> f64 {
        self.collision_reward
            .unwrap_or(match (self.reward, self.stage) {
                (TurtleReward::Jaradat, _) => -2.0,
                (_, 1) => -200.0,
                (_, 2 | 3) => -150.0,
                _ => -500.0,
            })
    }

    /// The goal reward in force.
    pub fn goal_reward(&self) -> f64 {
        self.goal_reward.unwrap_or(match (self.reward, self.stage) {
            (TurtleReward::Jaradat, _) => 2.0,
            (_, 4) => 1000.0,
            _ => 200.0,
        })
    }

    /// Whether the state carries the nearest-obstacle range and index (stages 2–4).
    pub fn obstacle_inputs(&self) -> bool {
        self.stage >= 2
    }
}

/// The yaw rate of action `i` of `count` (the wire convention,
/// [`TurtleState::action_yaw_rate`]): for 5, +1.5, +0.75, 0, −0.75, −1.5 rad/s.
pub fn action_angular_velocity(action: usize, count: usize, max: f64) -> f64 {
    TurtleState::action_yaw_rate(action, count, max)
}

/// ROBOTIS's yaw term for a step: a triangle wave over the angle between where the robot
/// now points (turned by the step's share of the outer action's π/4) and the goal, 1 when
/// facing it, −1 facing away. `goal_heading` is the goal's bearing after the step,
/// `turn` the step's yaw rate over the fastest one (+1 leftmost, −1 rightmost).
///
/// ROBOTIS writes it per action `i` of five as
/// `angle = −π/4 + heading + π/8·i + π/2`,
/// `tr = 1 − 4·|0.5 − frac(0.25 + (0.5·angle mod 2π)/π)|`; action `i` turns at
/// `turn = 1 − i/2`, so `angle = heading + π/2 − turn·π/4`.
pub fn yaw_term(goal_heading: f64, turn: f64) -> f64 {
    let angle = goal_heading + FRAC_PI_2 - turn * FRAC_PI_4;
    let x = 0.25 + (0.5 * angle).rem_euclid(TAU) / PI;
    1.0 - 4.0 * (0.5 - x.fract()).abs()
}

/// ROBOTIS's per-step reward before the terminal cases: `round(5·yaw, 2) · 2^(d / d₀)`,
/// with `d` the distance to the goal after the step and `d₀` the distance when the goal
/// appeared; stage 4 adds −5 when the nearest return is under 0.5 m.
pub fn robotis_reward(
    goal_heading: f64,
    turn: f64,
    distance: f64,
    start_distance: f64,
    nearest: f64,
    stage: u32,
) -> f64 {
    let yaw = (5.0 * yaw_term(goal_heading, turn) * 100.0).round() / 100.0;
    let rate = 2f64.powf(distance / start_distance.max(1e-9));
    let obstacle = if stage == 4 && nearest < 0.5 {
        -5.0
    } else {
        0.0
    };
    yaw * rate + obstacle
}

/// How a step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TurtleOutcome {
    /// Nothing happened: keep going.
    Running,
    /// The goal was reached (it respawns unless the episode's goal budget is spent).
    Goal,
    /// The nearest return fell under the collision distance.
    Collision,
    /// The episode's step limit.
    Timeout,
}

impl TurtleOutcome {
    /// The trial outcome this stands for (`world/trials`, `turtlebot/state`).
    pub fn as_trial(self) -> TrialOutcome {
        match self {
            Self::Running => TrialOutcome::Running,
            Self::Goal => TrialOutcome::Success,
            Self::Collision => TrialOutcome::Failure,
            Self::Timeout => TrialOutcome::Timeout,
        }
    }
}

/// The result of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurtleStep {
    /// The reward.
    pub reward: f64,
    /// What happened.
    pub outcome: TurtleOutcome,
    /// Whether the episode is over.
    pub episode_over: bool,
}

/// A moving or static cylinder: where it starts and how it moves.
#[derive(Debug, Clone)]
enum CylinderMotion {
    Fixed(DVec2),
    Orbit {
        start: DVec2,
        rate: f64,
    },
    /// Straight legs from each waypoint to the next, each at its own speed.
    Loop {
        points: Vec<DVec2>,
        speeds: Vec<f64>,
    },
}

impl CylinderMotion {
    fn at(&self, t: f64) -> DVec2 {
        match self {
            Self::Fixed(p) => *p,
            Self::Orbit { start, rate } => DVec2::from_angle(rate * t).rotate(*start),
            Self::Loop { points, speeds } => {
                // Each leg's duration; a leg at speed 0 is skipped.
                let legs: Vec<(DVec2, DVec2, f64)> = (0..points.len())
                    .map(|i| {
                        let (a, b) = (points[i], points[(i + 1) % points.len()]);
                        let v = speeds[i];
                        (a, b, if v > 0.0 { a.distance(b) / v } else { 0.0 })
                    })
                    .collect();
                let period: f64 = legs.iter().map(|l| l.2).sum();
                if period <= 0.0 {
                    return points[0];
                }
                let mut s = t.rem_euclid(period);
                for (a, b, duration) in &legs {
                    if s <= *duration {
                        return a.lerp(*b, s / duration.max(1e-12));
                    }
                    s -= duration;
                }
                points[0]
            }
        }
    }
}

/// What a real robot reports for one tick: its odometry and its scan, resampled to the
/// world's beams (see `robot_node`).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Position in the arena (the odometry frame), m.
    pub position: DVec2,
    /// Heading, rad.
    pub heading: f64,
    /// Measured forward and yaw velocity, m/s and rad/s.
    pub velocity: (f64, f64),
    /// One range per beam of the world, m: beam `i` at `i · 2π / beams` from the heading.
    pub scan: Vec<f32>,
}

/// A TurtleBot3 world: the arena, the robot, its LiDAR and the goal.
#[derive(Debug, Clone)]
pub struct TurtleWorld {
    config: TurtleConfig,
    rng: ChaCha8Rng,
    noise: Option<Normal<f64>>,
    walls: Vec<Segment>,
    motions: Vec<CylinderMotion>,
    scene: Scene,
    position: DVec2,
    heading: f64,
    velocity: (f64, f64),
    goal: DVec2,
    goal_index: Option<usize>,
    /// The goal was drawn after the last trial started: no attempt at it yet.
    goal_fresh: bool,
    goal_start_distance: f64,
    time: f64,
    episode: u32,
    steps: u32,
    goals: u32,
    trial: u32,
    scan: Vec<f32>,
}

/// A wall of length `length` and [`WALL_THICKNESS`] centred at `centre`, turned by `yaw`:
/// its four faces.
fn wall_box(centre: DVec2, yaw: f64, length: f64) -> [Segment; 4] {
    let along = DVec2::from_angle(yaw) * (length / 2.0);
    let across = along.perp().normalize() * (WALL_THICKNESS / 2.0);
    let corners = [
        centre - along - across,
        centre + along - across,
        centre + along + across,
        centre - along + across,
    ];
    std::array::from_fn(|i| {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        Segment::new(a.x, a.y, b.x, b.y)
    })
}

fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

impl TurtleWorld {
    /// A world for `config`, with every random choice (goals, noise) drawn from `seed`.
    pub fn new(config: TurtleConfig, seed: u64) -> Result<Self, TurtleConfigError> {
        config.validate()?;
        let (walls, motions) = match config.stage {
            1 => (square(ARENA_HALF), Vec::new()),
            2 | 3 => {
                let motions = STAGE_CYLINDERS
                    .iter()
                    .map(|&[x, y]| {
                        let start = DVec2::new(x, y);
                        if config.stage == 2 {
                            CylinderMotion::Fixed(start)
                        } else {
                            CylinderMotion::Orbit {
                                start,
                                rate: config.orbit_rad_s,
                            }
                        }
                    })
                    .collect();
                (square(ARENA_HALF), motions)
            }
            _ => {
                let mut walls = square(PLAZA_HALF);
                for &[x, y, yaw] in &PLAZA_INNER_WALLS {
                    walls.extend(wall_box(DVec2::new(x, y), yaw, PLAZA_WALL_LENGTH));
                }
                let motions = PLAZA_CYLINDER_PATHS
                    .iter()
                    .map(|path| CylinderMotion::Loop {
                        points: path.iter().map(|&[x, y, ..]| DVec2::new(x, y)).collect(),
                        speeds: path
                            .iter()
                            .map(|&[_, _, dx, dy]| dx.hypot(dy) / config.plaza_step_period_s)
                            .collect(),
                    })
                    .collect();
                (walls, motions)
            }
        };
        let noise = (config.range_noise_m > 0.0)
            .then(|| Normal::new(0.0, config.range_noise_m))
            .transpose()
            .map_err(|_| TurtleConfigError {
                field: "range_noise_m",
                value: config.range_noise_m.to_string(),
                reason: "not a valid standard deviation",
            })?;
        let mut world = Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise,
            scene: Scene {
                walls: walls.clone(),
                circles: Vec::new(),
            },
            walls,
            motions,
            position: DVec2::ZERO,
            heading: 0.0,
            velocity: (0.0, 0.0),
            goal: DVec2::ZERO,
            goal_index: None,
            goal_fresh: false,
            goal_start_distance: 1.0,
            time: 0.0,
            episode: 0,
            steps: 0,
            goals: 0,
            trial: 0,
            scan: vec![0.0; config.beams],
            config,
        };
        world.reset();
        Ok(world)
    }

    /// The configuration.
    pub fn config(&self) -> &TurtleConfig {
        &self.config
    }

    /// Starts the next episode: the robot at its start facing +x, the cylinders at their
    /// starts (as Gazebo's reset puts them), and a new trial: of [`FIRST_GOAL`] in the first
    /// episode, then of the goal not yet reached (ROBOTIS), or of a new one when
    /// `retry_goal_after_failure` is off or the last episode ended at its goal.
    pub fn reset(&mut self) {
        self.position = self.start();
        self.heading = 0.0;
        self.begin_episode();
    }

    /// Starts the next episode where the robot is: a real robot is not carried back to
    /// its start. The goal rules are [`TurtleWorld::reset`]'s.
    pub fn reset_in_place(&mut self) {
        self.begin_episode();
    }

    fn begin_episode(&mut self) {
        self.episode += 1;
        self.steps = 0;
        self.goals = 0;
        self.time = 0.0;
        self.velocity = (0.0, 0.0);
        self.move_cylinders();
        if self.episode == 1 {
            let [x, y] = FIRST_GOAL;
            self.goal = DVec2::new(x, y);
            self.goal_index = (self.config.stage == 4).then_some(0);
        } else if !self.config.retry_goal_after_failure && !self.goal_fresh {
            self.draw_goal();
        }
        self.start_trial();
        self.sense();
    }

    /// Where the robot starts each episode (and where a real robot's odometry frame
    /// puts its origin).
    pub fn start_position(&self) -> DVec2 {
        self.start()
    }

    /// Where the robot starts each episode.
    fn start(&self) -> DVec2 {
        if self.config.stage == 4 {
            DVec2::from_array(PLAZA_START)
        } else {
            DVec2::ZERO
        }
    }

    fn move_cylinders(&mut self) {
        let t = self.time;
        self.scene.circles = self
            .motions
            .iter()
            .map(|m| Circle {
                centre: m.at(t),
                radius: if self.config.stage == 4 {
                    PLAZA_CYLINDER_RADIUS
                } else {
                    CYLINDER_RADIUS
                },
            })
            .collect();
    }

    /// Starts a goal attempt (a trial) from where the robot is now.
    fn start_trial(&mut self) {
        self.trial += 1;
        self.goal_fresh = false;
        self.goal_start_distance = self.goal.distance(self.position).max(1e-6);
    }

    /// Draws the next goal by ROBOTIS's rules (`respawnGoal.py`, `getPosition`). Stages
    /// 1–3: a 0.1 m grid point in [−1.2, 1.2]², outside the 0.4 m boxes around the origin
    /// and each cylinder's start (in every stage), and not within 1 m of the last goal on
    /// both axes. Stage 4: an entry of [`PLAZA_GOALS`] other than the last one.
    fn draw_goal(&mut self) {
        let previous = self.goal;
        // The rules leave hundreds of candidates; the bound only guards against spinning
        // forever.
        for _ in 0..10_000 {
            if self.config.stage == 4 {
                let index = self.rng.random_range(0..PLAZA_GOALS.len());
                if Some(index) != self.goal_index {
                    self.goal_index = Some(index);
                    self.goal = DVec2::from_array(PLAZA_GOALS[index]);
                    break;
                }
                continue;
            }
            let x = f64::from(self.rng.random_range(-12i32..=12)) / 10.0;
            let y = f64::from(self.rng.random_range(-12i32..=12)) / 10.0;
            let boxed = |[ox, oy]: [f64; 2]| (x - ox).abs() <= 0.4 && (y - oy).abs() <= 0.4;
            let near_last = (x - previous.x).abs() < 1.0 && (y - previous.y).abs() < 1.0;
            if !(boxed([0.0, 0.0]) || STAGE_CYLINDERS.iter().any(|c| boxed(*c)) || near_last) {
                self.goal = DVec2::new(x, y);
                break;
            }
        }
        self.goal_fresh = true;
    }

    fn sense(&mut self) {
        let beams = self.config.beams;
        let (lo, hi) = (self.config.range_min_m, self.config.range_max_m);
        for i in 0..beams {
            let angle = self.heading + i as f64 * TAU / beams as f64;
            let exact = self.scene.cast(self.position, angle);
            let r = match exact {
                Some(d) => {
                    let n = self.noise.map_or(0.0, |n| n.sample(&mut self.rng));
                    (d + n).clamp(lo, hi)
                }
                None => hi,
            };
            self.scan[i] = r as f32;
        }
    }

    /// Steps with action `action` (its yaw rate, at the configured forward speed).
    pub fn step(&mut self, action: usize) -> TurtleStep {
        self.step_velocity(
            self.config.linear_speed,
            self.config.angular_velocity(action),
        )
    }

    /// Steps one agent period at forward speed `v`, m/s, and yaw rate `omega`, rad/s.
    /// The unicycle equations are integrated exactly over the period.
    pub fn step_velocity(&mut self, v: f64, omega: f64) -> TurtleStep {
        let dt = self.config.step_s;
        let (v, omega) = (
            if v.is_finite() { v } else { 0.0 },
            if omega.is_finite() { omega } else { 0.0 },
        );
        let th = self.heading;
        let before = self.goal_distance();
        let nearest_before = self.nearest().1;
        let delta = if omega.abs() > 1e-9 {
            let th2 = th + omega * dt;
            DVec2::new(th2.sin() - th.sin(), th.cos() - th2.cos()) * (v / omega)
        } else {
            DVec2::new(th.cos(), th.sin()) * (v * dt)
        };
        self.position += delta;
        self.heading = wrap(th + omega * dt);
        self.velocity = (v, omega);
        self.time += dt;
        self.steps += 1;
        self.move_cylinders();
        self.sense();
        self.score(before, nearest_before, omega)
    }

    /// Steps one agent period on a real robot: where its odometry and LiDAR say it is now,
    /// having been commanded yaw rate `omega`. Rewards and outcomes are the simulation's.
    pub fn observe(&mut self, seen: &Observation, omega: f64) -> TurtleStep {
        let before = self.goal_distance();
        let nearest_before = self.nearest().1;
        self.take(seen);
        self.time += self.config.step_s;
        self.steps += 1;
        self.score(before, nearest_before, omega)
    }

    /// The robot as it stands, still: what a real robot that has sent nothing new is
    /// taken to report.
    pub fn standing(&self) -> Observation {
        Observation {
            position: self.position,
            heading: self.heading,
            velocity: (0.0, 0.0),
            scan: self.scan.clone(),
        }
    }

    /// Places the robot where a real one is seen, without stepping (the first tick).
    pub fn see(&mut self, seen: &Observation) {
        self.take(seen);
        self.goal_start_distance = self.goal.distance(self.position).max(1e-6);
    }

    /// The robot's pose, velocity and scan (clamped to the LiDAR's limits) from `seen`.
    fn take(&mut self, seen: &Observation) {
        self.position = seen.position;
        self.heading = wrap(seen.heading);
        self.velocity = seen.velocity;
        let (lo, hi) = (
            self.config.range_min_m as f32,
            self.config.range_max_m as f32,
        );
        for (slot, r) in self.scan.iter_mut().zip(&seen.scan) {
            *slot = r.clamp(lo, hi);
        }
    }

    /// The reward and outcome of the step that brought the robot here, from the goal
    /// distance and nearest return before it and the commanded yaw rate.
    fn score(&mut self, before: f64, nearest_before: f64, omega: f64) -> TurtleStep {
        let nearest = self.nearest().1;
        let distance = self.goal_distance();
        let turn = (omega / self.config.max_angular_speed).clamp(-1.0, 1.0);
        let mut reward = match self.config.reward {
            TurtleReward::Robotis => robotis_reward(
                self.goal_heading(),
                turn,
                distance,
                self.goal_start_distance,
                nearest,
                self.config.stage,
            ),
            TurtleReward::Progress => 100.0 * (before - distance),
            TurtleReward::Jaradat => {
                jaradat_reward(nearest_before, nearest, self.config.safe_distance_m)
            }
        };
        let mut outcome = TurtleOutcome::Running;
        if nearest < self.config.collision_m {
            reward = self.config.collision_reward();
            outcome = TurtleOutcome::Collision;
        } else if (distance * 100.0).round() / 100.0 < self.config.goal_m {
            // ROBOTIS rounds the distance to 0.01 m before comparing (`getState`).
            reward = self.config.goal_reward();
            outcome = TurtleOutcome::Goal;
            self.goals += 1;
        } else if self.steps >= self.config.max_steps {
            outcome = TurtleOutcome::Timeout;
        }
        let budget_spent = self
            .config
            .goals_per_episode
            .is_some_and(|g| self.goals >= g);
        let episode_over = match outcome {
            TurtleOutcome::Collision | TurtleOutcome::Timeout => true,
            TurtleOutcome::Goal => budget_spent || self.steps >= self.config.max_steps,
            TurtleOutcome::Running => false,
        };
        if outcome == TurtleOutcome::Goal {
            // ROBOTIS respawns the goal the moment it is reached.
            self.draw_goal();
            if !episode_over {
                self.start_trial();
            }
        }
        TurtleStep {
            reward,
            outcome,
            episode_over,
        }
    }

    /// Holds still for one period (the supervisor's or the watchdog's neutral output).
    pub fn hold(&mut self) -> TurtleStep {
        self.step_velocity(0.0, 0.0)
    }

    /// The scan, m: beam `i` points `i · 2π / beams` left of the heading.
    pub fn scan(&self) -> &[f32] {
        &self.scan
    }

    /// The nearest return: its beam index and range, m.
    pub fn nearest(&self) -> (usize, f64) {
        self.scan
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map_or((0, self.config.range_max_m), |(i, r)| (i, f64::from(*r)))
    }

    /// Distance from the robot to the goal, m.
    pub fn goal_distance(&self) -> f64 {
        self.position.distance(self.goal)
    }

    /// Bearing of the goal from the heading, rad in (−π, π], positive to the left.
    pub fn goal_heading(&self) -> f64 {
        let to = self.goal - self.position;
        wrap(to.y.atan2(to.x) - self.heading)
    }

    /// Robot position, m, and heading, rad.
    pub fn pose(&self) -> (DVec2, f64) {
        (self.position, self.heading)
    }

    /// Places the robot (tests and tools); the scan is re-taken.
    pub fn place(&mut self, position: DVec2, heading: f64) {
        self.position = position;
        self.heading = wrap(heading);
        self.goal_start_distance = self.goal.distance(position).max(1e-6);
        self.sense();
    }

    /// Places the goal (tests and tools).
    pub fn set_goal(&mut self, goal: DVec2) {
        self.goal = goal;
        self.goal_start_distance = self.goal.distance(self.position).max(1e-6);
    }

    /// The goal, m.
    pub fn goal(&self) -> DVec2 {
        self.goal
    }

    /// The walls, for drawing.
    pub fn walls(&self) -> &[Segment] {
        &self.walls
    }

    /// The cylinders where they are now.
    pub fn cylinders(&self) -> &[Circle] {
        &self.scene.circles
    }

    /// The current episode, from 1.
    pub fn episode(&self) -> u32 {
        self.episode
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// The current trial (goal attempt), from 1.
    pub fn trial(&self) -> u32 {
        self.trial
    }

    /// Goals reached in this episode.
    pub fn goals(&self) -> u32 {
        self.goals
    }

    /// The world as a `turtlebot/state` sample (header, outcome and reward left for the
    /// caller).
    pub fn fill_state(&self, s: &mut TurtleState) {
        let (ni, nr) = self.nearest();
        s.episode = self.episode;
        s.step = self.steps;
        s.trial = self.trial;
        s.goals = self.goals;
        s.stage = self.config.stage;
        s.beam_count = self.config.beams as u32;
        s.nearest_index = ni as u32;
        s.action_count = self.config.actions as u32;
        s.max_angular_speed = self.config.max_angular_speed as f32;
        s.linear_speed = self.config.linear_speed;
        s.nearest_range = nr;
        s.pose = Pose2 {
            x: self.position.x,
            y: self.position.y,
            heading: self.heading,
        };
        (s.linear_velocity, s.angular_velocity) = self.velocity;
        s.goal = [self.goal.x, self.goal.y];
        s.goal_heading = self.goal_heading();
        s.goal_distance = self.goal_distance();
        s.sim_time = self.time;
        s.cylinder_count = self.scene.circles.len().min(TURTLE_MAX_CYLINDERS) as u32;
        s.cylinders = [Cylinder::default(); TURTLE_MAX_CYLINDERS];
        for (slot, c) in s.cylinders.iter_mut().zip(&self.scene.circles) {
            *slot = Cylinder {
                x: c.centre.x,
                y: c.centre.y,
                radius: c.radius,
            };
        }
        s.range_min = self.config.range_min_m as f32;
        s.range_max = self.config.range_max_m as f32;
        s.angle_min = 0.0;
        s.angle_increment = (TAU / self.config.beams as f64) as f32;
        s.ranges = [0.0; LIDAR_MAX_BEAMS];
        s.ranges[..self.scan.len()].copy_from_slice(&self.scan);
    }
}

/// The run's trials so far, as a world node counts them for `world/trials` and the
/// graph's trial budget.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrialTally {
    /// Trials ended.
    pub done: u32,
    /// Of them, goals reached.
    pub successes: u32,
}

impl TrialTally {
    /// Counts `ended`; returns its `world/trials` sample.
    pub fn count(&mut self, ended: &EndedTrial) -> TrialResult {
        self.done += 1;
        if ended.outcome == TurtleOutcome::Goal {
            self.successes += 1;
        }
        TrialResult {
            trial: ended.trial,
            outcome: ended.outcome.as_trial().code(),
            ticks: ended.steps,
            successes: self.successes,
            ..TrialResult::default()
        }
    }
}

/// A trial (goal attempt) that just ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EndedTrial {
    /// Its number, from 1.
    pub trial: u32,
    /// How it ended.
    pub outcome: TurtleOutcome,
    /// Steps it lasted.
    pub steps: u32,
}

/// A world run episode after episode, as a graph's clock runs it and as in-process
/// training does: each tick's `turtlebot/state`, the reward and outcome of the step that
/// led to it, and episode turnover (the tick after an episode's last one starts the next).
#[derive(Debug, Clone)]
pub struct TurtleEpisodes {
    world: TurtleWorld,
    last_reward: f64,
    episode_return: f64,
    outcome: TurtleOutcome,
    episode_over: bool,
    stepped_trial: u32,
    trial_started: u32,
    ended_steps: u32,
}

impl TurtleEpisodes {
    /// Runs `world` from its current (first) episode.
    pub fn new(world: TurtleWorld) -> Self {
        Self {
            stepped_trial: world.trial(),
            world,
            last_reward: 0.0,
            episode_return: 0.0,
            outcome: TurtleOutcome::Running,
            episode_over: false,
            trial_started: 0,
            ended_steps: 0,
        }
    }

    /// The world.
    pub fn world(&self) -> &TurtleWorld {
        &self.world
    }

    /// This tick's state (the header is the publisher's).
    pub fn state(&self, s: &mut TurtleState) {
        self.world.fill_state(s);
        s.outcome = self.outcome.as_trial().code();
        s.episode_over = u32::from(self.episode_over);
        s.reward = self.last_reward;
        s.episode_return = self.episode_return;
        if self.outcome != TurtleOutcome::Running {
            s.trial = self.stepped_trial;
        }
    }

    /// The trial that ended on this tick, if one did.
    pub fn ended_trial(&self) -> Option<EndedTrial> {
        (self.outcome != TurtleOutcome::Running).then_some(EndedTrial {
            trial: self.stepped_trial,
            outcome: self.outcome,
            steps: self.ended_steps,
        })
    }

    /// Whether this tick is its episode's last.
    pub fn episode_over(&self) -> bool {
        self.episode_over
    }

    /// Moves to the next tick: after an episode's last tick, the next episode's start;
    /// otherwise one step at `velocity` (forward m/s, yaw rad/s), or held still.
    pub fn advance(&mut self, velocity: Option<(f64, f64)>) {
        self.advance_with(false, |w| match velocity {
            Some((v, omega)) => w.step_velocity(v, omega),
            None => w.hold(),
        });
    }

    /// Moves to the next tick on a real robot: after an episode's last tick, the next
    /// episode where the robot is; otherwise one step to where it is seen, having been
    /// commanded yaw rate `omega`.
    pub fn advance_observed(&mut self, seen: &Observation, omega: f64) {
        self.advance_with(true, |w| w.observe(seen, omega));
    }

    /// Places the robot where a real one is seen, without stepping (its first sighting).
    pub fn see(&mut self, seen: &Observation) {
        self.world.see(seen);
    }

    fn advance_with(&mut self, in_place: bool, step: impl FnOnce(&mut TurtleWorld) -> TurtleStep) {
        if self.episode_over {
            if in_place {
                self.world.reset_in_place();
            } else {
                self.world.reset();
            }
            self.last_reward = 0.0;
            self.episode_return = 0.0;
            self.outcome = TurtleOutcome::Running;
            self.episode_over = false;
            self.stepped_trial = self.world.trial();
            self.trial_started = 0;
            return;
        }
        self.stepped_trial = self.world.trial();
        let step = step(&mut self.world);
        self.last_reward = step.reward;
        self.episode_return += step.reward;
        self.outcome = step.outcome;
        self.episode_over = step.episode_over;
        if step.outcome != TurtleOutcome::Running {
            self.ended_steps = self.world.steps() - self.trial_started;
            self.trial_started = self.world.steps();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet(stage: u32) -> TurtleConfig {
        TurtleConfig {
            stage,
            range_noise_m: 0.0,
            ..TurtleConfig::default()
        }
    }

    #[test]
    fn an_observed_robot_is_scored_by_the_simulations_rules_and_restarts_where_it_stands() {
        let mut run = TurtleEpisodes::new(TurtleWorld::new(quiet(1), 7).unwrap());
        let goal = run.world().goal();
        let seen = |position: DVec2, nearest: f32| Observation {
            position,
            heading: 0.0,
            velocity: (0.15, 0.0),
            scan: vec![nearest; 24],
        };
        // Half way to the goal: a running step, paid for the progress.
        run.advance_observed(&seen(goal * 0.5, 1.0), 0.0);
        assert!(run.ended_trial().is_none() && run.world().goal_distance() > 0.2);
        // A return under 0.13 m is a collision, whatever the odometry says.
        run.advance_observed(&seen(goal * 0.5, 0.1), 0.0);
        let mut s = TurtleState::default();
        run.state(&mut s);
        assert_eq!(
            run.ended_trial().map(|t| t.outcome),
            Some(TurtleOutcome::Collision)
        );
        assert_eq!(s.reward, run.world().config().collision_reward());
        // The next episode starts where the robot is, not back at the start.
        run.advance_observed(&seen(DVec2::ZERO, 1.0), 0.0);
        assert_eq!(run.world().pose().0, goal * 0.5);
        assert_eq!(run.world().episode(), 2);
        // Reaching the goal: within 0.2 m of it.
        run.advance_observed(&seen(run.world().goal(), 1.0), 0.0);
        assert_eq!(
            run.ended_trial().map(|t| t.outcome),
            Some(TurtleOutcome::Goal)
        );
        // A robot that sends nothing stands still: no simulated motion or scan.
        let standing = run.world().standing();
        assert_eq!(standing.velocity, (0.0, 0.0));
        assert_eq!(standing.scan, run.world().scan());
    }

    #[test]
    fn actions_are_robotis_yaw_rates() {
        let c = TurtleConfig::default();
        let w: Vec<f64> = (0..5).map(|i| c.angular_velocity(i)).collect();
        assert_eq!(w, [1.5, 0.75, 0.0, -0.75, -1.5]);
        let three = TurtleConfig { actions: 3, ..c };
        let w: Vec<f64> = (0..3).map(|i| three.angular_velocity(i)).collect();
        assert_eq!(w, [1.5, 0.0, -1.5]);
    }

    #[test]
    fn the_yaw_term_matches_robotis_formula_per_action() {
        // ROBOTIS: angle = −π/4 + heading + π/8·i + π/2,
        // tr = 1 − 4·|0.5 − modf(0.25 + 0.5·angle % 2π / π)|, for action i of five.
        let robotis = |heading: f64, i: usize| {
            let angle = -FRAC_PI_4 + heading + PI / 8.0 * i as f64 + FRAC_PI_2;
            let x: f64 = 0.25 + (0.5 * angle).rem_euclid(TAU) / PI;
            1.0 - 4.0 * (0.5 - x.fract()).abs()
        };
        for heading in [-3.1, -2.0, -0.7, -0.1, 0.0, 0.3, 1.2, 2.5, 3.13] {
            for i in 0..5 {
                let turn = 1.0 - i as f64 / 2.0;
                assert!((yaw_term(heading, turn) - robotis(heading, i)).abs() < 1e-12);
            }
        }
        // Facing the goal and going straight: 1; facing away: −1; goal 45° left and
        // turning left hardest: 1.
        assert!((yaw_term(0.0, 0.0) - 1.0).abs() < 1e-12);
        assert!((yaw_term(PI, 0.0) + 1.0).abs() < 1e-12);
        assert!((yaw_term(FRAC_PI_4, 1.0) - 1.0).abs() < 1e-12);
        // Goal 90° left, going straight: angle = π → x = 0.25 + 0.5 = 0.75, tr = 0.
        assert!(yaw_term(FRAC_PI_2, 0.0).abs() < 1e-12);
    }

    #[test]
    fn the_reward_is_the_yaw_term_times_the_distance_rate() {
        // Facing the goal, straight, at the start distance: round(5 · 1, 2) · 2¹ = 10.
        assert!((robotis_reward(0.0, 0.0, 1.5, 1.5, 3.0, 1) - 10.0).abs() < 1e-12);
        // Half way: 5 · 2^0.5.
        let r = robotis_reward(0.0, 0.0, 0.75, 1.5, 3.0, 1);
        assert!((r - 5.0 * 2f64.sqrt()).abs() < 1e-12);
        // Goal 30° right, turning right at 0.75 rad/s (turn −0.5): angle = −π/6 + π/2 +
        // π/8; x = 0.25 + (π/6 + π/16)/π = 0.25 + 0.2291667; tr = 1 − 4·|0.5 − 0.4791667|
        // = 0.9166667; round(4.5833, 2) = 4.58; at d = d₀/2: 4.58 · √2.
        let r = robotis_reward(-PI / 6.0, -0.5, 1.0, 2.0, 3.0, 2);
        assert!((r - 4.58 * 2f64.sqrt()).abs() < 1e-12, "{r}");
        // Stage 4: the obstacle penalty under 0.5 m; not in other stages.
        let far = robotis_reward(0.0, 0.0, 1.0, 1.0, 0.6, 4);
        assert!((robotis_reward(0.0, 0.0, 1.0, 1.0, 0.4, 4) - (far - 5.0)).abs() < 1e-12);
        assert_eq!(
            robotis_reward(0.0, 0.0, 1.0, 1.0, 0.4, 3),
            robotis_reward(0.0, 0.0, 1.0, 1.0, 0.6, 3)
        );
    }

    #[test]
    fn the_progress_reward_pays_for_metres_gained() {
        let mut w = TurtleWorld::new(
            TurtleConfig {
                reward: TurtleReward::Progress,
                ..quiet(1)
            },
            1,
        )
        .unwrap();
        w.set_goal(DVec2::new(1.0, 0.0));
        // Straight at it: 0.03 m, +3; turning on the spot: 0.
        assert!((w.step(2).reward - 3.0).abs() < 1e-9);
        assert!(w.step_velocity(0.0, 1.5).reward.abs() < 1e-12);
    }

    #[test]
    fn the_jaradat_reward_follows_the_papers_table() {
        let safe = 0.5;
        assert_eq!(jaradat_reward(0.4, 0.6, safe), 1.0); // NS → SS
        assert_eq!(jaradat_reward(0.3, 0.4, safe), 0.0); // NS → NS, moving away
        assert_eq!(jaradat_reward(0.6, 0.4, safe), -1.0); // SS → NS
        assert_eq!(jaradat_reward(0.4, 0.3, safe), -1.0); // NS → NS, closing in
        assert_eq!(jaradat_reward(2.0, 1.9, safe), 0.0); // SS → SS, ours
    }

    #[test]
    fn driving_at_a_wall_under_the_jaradat_reward_costs_only_near_it() {
        let cfg = TurtleConfig {
            reward: TurtleReward::Jaradat,
            ..quiet(1)
        };
        assert_eq!((cfg.goal_reward(), cfg.collision_reward()), (2.0, -2.0));
        let mut w = TurtleWorld::new(cfg, 1).unwrap();
        w.set_goal(DVec2::new(-1.5, 0.0));
        let mut rewards = Vec::new();
        loop {
            let step = w.step(2);
            rewards.push(step.reward);
            if step.outcome != TurtleOutcome::Running {
                assert_eq!(step.outcome, TurtleOutcome::Collision);
                break;
            }
        }
        // 0.03 m a step from 1.85 m: 0 while safe (over 0.5 m), then −1 a step closing
        // in, then the collision's −2.
        let entered = rewards.iter().position(|&r| r != 0.0).unwrap();
        assert!((44..=46).contains(&entered), "{entered}");
        assert!(
            rewards[entered..rewards.len() - 1]
                .iter()
                .all(|&r| r == -1.0)
        );
        assert_eq!(rewards.last(), Some(&-2.0));
    }

    #[test]
    fn the_scan_sees_the_stage_1_walls_from_the_origin() {
        let w = TurtleWorld::new(quiet(1), 1).unwrap();
        let scan = w.scan();
        assert_eq!(scan.len(), 24);
        // Beam 0 straight ahead (+x), beam 6 at +90°, beam 3 on the diagonal.
        assert!((f64::from(scan[0]) - ARENA_HALF).abs() < 1e-6);
        assert!((f64::from(scan[6]) - ARENA_HALF).abs() < 1e-6);
        assert!((f64::from(scan[3]) - ARENA_HALF * 2f64.sqrt()).abs() < 1e-6);
        // 15° off: 1.925 / cos 15°.
        let want = ARENA_HALF / 15f64.to_radians().cos();
        assert!((f64::from(scan[1]) - want).abs() < 1e-6);
    }

    #[test]
    fn stage_2_cylinders_show_in_the_scan_and_clamp_to_range_limits() {
        let mut w = TurtleWorld::new(quiet(2), 1).unwrap();
        // Beam 3 (45°) points at the (0.6, 0.6) cylinder: 0.6√2 − 0.15.
        let want = 0.6 * 2f64.sqrt() - 0.15;
        assert!((f64::from(w.scan()[3]) - want).abs() < 1e-6);
        // Up against it: the reading stops at range_min and counts as a collision.
        w.place(DVec2::new(0.6 - 0.15 - 0.05, 0.6), 0.0);
        assert!((f64::from(w.scan()[0]) - 0.12).abs() < 1e-6);
        assert_eq!(w.hold().outcome, TurtleOutcome::Collision);
        // 3.5 m is the farthest reading: in the plaza a diagonal is longer.
        let w = TurtleWorld::new(quiet(4), 1).unwrap();
        assert!(w.scan().iter().all(|r| *r <= 3.5));
    }

    #[test]
    fn driving_follows_the_unicycle_and_ends_at_the_wall_or_the_goal() {
        let mut w = TurtleWorld::new(quiet(1), 3).unwrap();
        // Turning at 0.75 rad/s for 0.2 s at 0.15 m/s: a 0.15 rad arc of radius 0.2 m.
        w.set_goal(DVec2::new(-1.0, -1.0));
        w.step(1);
        let (p, h) = w.pose();
        assert!((h - 0.15).abs() < 1e-12);
        assert!((p.x - 0.2 * 0.15f64.sin()).abs() < 1e-12);
        assert!((p.y - 0.2 * (1.0 - 0.15f64.cos())).abs() < 1e-12);
        // Straight at the +x wall: 0.03 m a step, collision once the return is under 0.13.
        w.place(DVec2::ZERO, 0.0);
        let mut last = w.hold();
        let mut steps = 0;
        while last.outcome == TurtleOutcome::Running && steps < 200 {
            last = w.step(2);
            steps += 1;
        }
        assert_eq!(last.outcome, TurtleOutcome::Collision);
        assert!(last.episode_over);
        assert_eq!(last.reward, -200.0);
        assert!((w.pose().0.x - (ARENA_HALF - 0.13)).abs() < 0.031);
        // A goal 0.5 m ahead: reached in 10 steps (0.2 m short is close enough), +200,
        // a new goal appears and the episode goes on.
        w.reset();
        w.set_goal(DVec2::new(0.5, 0.0));
        let trial = w.trial();
        let mut n = 0;
        let last = loop {
            n += 1;
            let s = w.step(2);
            if s.outcome != TurtleOutcome::Running {
                break s;
            }
        };
        assert_eq!(
            (last.outcome, last.reward, last.episode_over),
            (TurtleOutcome::Goal, 200.0, false)
        );
        // 0.03 m a step: 0.30 m (float rounding decides on the boundary) or 0.33 m.
        assert!((10..=11).contains(&n), "{n}");
        assert_eq!(w.trial(), trial + 1);
        assert!(w.goal().distance(DVec2::new(0.5, 0.0)) >= 1.0);
    }

    #[test]
    fn goals_follow_the_rules_and_the_budget_ends_episodes() {
        let mut w = TurtleWorld::new(
            TurtleConfig {
                goals_per_episode: Some(1),
                ..quiet(2)
            },
            9,
        )
        .unwrap();
        // The first goal is ROBOTIS's initial one.
        assert_eq!(w.goal(), DVec2::from_array(FIRST_GOAL));
        for _ in 0..200 {
            // A goal reached is redrawn at once, by respawnGoal.py's rules.
            let previous = w.pose().0 + DVec2::new(0.05, 0.0);
            w.set_goal(previous);
            w.hold();
            let g = w.goal();
            assert!(g.x.abs() <= 1.2 + 1e-9 && g.y.abs() <= 1.2 + 1e-9);
            assert!(((g.x * 10.0).round() - g.x * 10.0).abs() < 1e-9);
            assert!(
                (g.x - previous.x).abs() >= 1.0 - 1e-9 || (g.y - previous.y).abs() >= 1.0 - 1e-9
            );
            for [ox, oy] in STAGE_CYLINDERS.into_iter().chain([[0.0, 0.0]]) {
                assert!((g.x - ox).abs() > 0.4 || (g.y - oy).abs() > 0.4);
            }
            w.reset();
        }
        // One goal per episode: reaching it ends the episode.
        w.set_goal(DVec2::new(0.1, 0.0));
        let s = w.step(2);
        assert_eq!((s.outcome, s.episode_over), (TurtleOutcome::Goal, true));
        let mut timeout = TurtleWorld::new(
            TurtleConfig {
                max_steps: 3,
                ..quiet(1)
            },
            1,
        )
        .unwrap();
        timeout.set_goal(DVec2::new(1.0, 1.0));
        let outcomes: Vec<_> = (0..3).map(|_| timeout.hold().outcome).collect();
        assert_eq!(outcomes[2], TurtleOutcome::Timeout);
    }

    #[test]
    fn a_missed_goal_is_tried_again_unless_asked_otherwise() {
        // ROBOTIS: a goal is redrawn only when reached; a collision keeps it.
        let crash = |retry| {
            let mut w = TurtleWorld::new(
                TurtleConfig {
                    retry_goal_after_failure: retry,
                    ..quiet(1)
                },
                3,
            )
            .unwrap();
            let goal = w.goal();
            w.place(DVec2::new(ARENA_HALF - 0.05, 0.0), 0.0);
            assert_eq!(w.hold().outcome, TurtleOutcome::Collision);
            w.reset();
            (goal, w.goal(), w.trial())
        };
        let (before, after, trial) = crash(true);
        assert_eq!(
            (before, after, trial),
            (DVec2::from_array(FIRST_GOAL), before, 2)
        );
        let (before, after, _) = crash(false);
        assert_ne!(before, after);
    }

    #[test]
    fn moving_cylinders_move_and_reset_with_the_episode() {
        let mut w = TurtleWorld::new(quiet(3), 1).unwrap();
        let start = w.cylinders()[0].centre;
        for _ in 0..10 {
            w.hold();
        }
        // 2 s at 0.5 rad/s: rotated by 1 rad about the origin.
        let want = DVec2::from_angle(1.0).rotate(DVec2::new(0.6, 0.6));
        assert!(w.cylinders()[0].centre.distance(want) < 1e-9);
        w.reset();
        assert_eq!(w.cylinders()[0].centre, start);
        let mut plaza = TurtleWorld::new(quiet(4), 1).unwrap();
        let a = plaza.cylinders()[1].centre;
        assert_eq!(a, DVec2::new(-2.0, -2.0));
        assert_eq!(plaza.cylinders()[1].radius, PLAZA_CYLINDER_RADIUS);
        plaza.hold();
        // 0.2 s: two of combination_obstacle_2's first steps, (0.007, -0.001) each.
        let want = a + 2.0 * DVec2::new(0.007, -0.001);
        assert!(plaza.cylinders()[1].centre.distance(want) < 1e-9);
    }

    #[test]
    fn the_plaza_is_robotis_and_its_goals_and_start_are_clear_of_its_walls() {
        let w = TurtleWorld::new(quiet(4), 1).unwrap();
        // 4 outer walls and 8 boxes of 4 faces.
        assert_eq!(w.walls().len(), 4 + 8 * 4);
        let clearance = |p: DVec2| {
            w.walls()
                .iter()
                .map(|s| s.distance_to(p))
                .fold(f64::INFINITY, f64::min)
        };
        for [x, y] in PLAZA_GOALS {
            assert!(clearance(DVec2::new(x, y)) >= 0.2, "goal ({x}, {y})");
        }
        let start = DVec2::from_array(PLAZA_START);
        assert_eq!(w.pose().0, start);
        assert!(clearance(start) >= 0.5);
        // Wall_21, centred at (0.204, 0.215), 1 m long along y: its face nearest the
        // start is at x = 0.204 − 0.075.
        let mut probe = TurtleWorld::new(quiet(4), 1).unwrap();
        probe.place(DVec2::new(0.0, 0.215), 0.0);
        assert!((f64::from(probe.scan()[0]) - (0.204 - 0.075)).abs() < 1e-6);
    }

    #[test]
    fn bad_parameters_are_named() {
        let e = TurtleWorld::new(
            TurtleConfig {
                stage: 5,
                ..TurtleConfig::default()
            },
            1,
        )
        .unwrap_err();
        assert!(e.to_string().contains("stage = 5"), "{e}");
        let e = TurtleConfig {
            beams: 361,
            ..TurtleConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("beams"), "{e}");
    }
}
