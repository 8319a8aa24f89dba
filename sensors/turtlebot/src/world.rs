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
//! - Stage 1: walls at ±1.925 m (a 3.7 m free interior), nothing else.
//! - Stage 2: plus four cylinders, r 0.15 m, at (±0.6, ±0.6).
//! - Stage 3: the same cylinders orbiting the origin at 0.5 rad/s.
//! - Stage 4: a 5 × 5 m plaza with inner walls ([`PLAZA_INNER_WALLS`]) and two cylinders
//!   on waypoint loops ([`PLAZA_CYLINDER_PATHS`]); goals from ROBOTIS's fixed list.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};

use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use reflex_runtime::samples::{Pose2, TrialOutcome};

use crate::lidar::{Circle, Scene, Segment, square};
use crate::state::{Cylinder, LIDAR_MAX_BEAMS, TURTLE_MAX_CYLINDERS, TurtleState};

/// Half the side of the stage 1–3 arena's walls, m.
pub const ARENA_HALF: f64 = 1.925;
/// Half the side of the stage 4 plaza's outer walls, m.
pub const PLAZA_HALF: f64 = 2.5;
/// The stage 2–3 cylinders' radius, m.
pub const CYLINDER_RADIUS: f64 = 0.15;
/// The stage 2–3 cylinders' starting centres, m.
pub const STAGE_CYLINDERS: [[f64; 2]; 4] = [[0.6, 0.6], [-0.6, 0.6], [-0.6, -0.6], [0.6, -0.6]];

/// The stage 4 plaza's inner walls, `[ax, ay, bx, by]`, m. ROBOTIS's stage 4 world file is
/// not in the papers, so this layout is ours: four thin walls that split the plaza into
/// rooms and corridors, each at least 0.3 m from every goal in [`PLAZA_GOALS`] and 0.5 m
/// from the start.
pub const PLAZA_INNER_WALLS: [[f64; 4]; 4] = [
    [-1.5, 0.3, -0.5, 0.3],
    [1.0, -1.2, 1.0, 0.2],
    [-0.5, -1.6, 0.2, -1.6],
    [1.5, 1.0, 1.5, 2.5],
];

/// The stage 4 moving cylinders: closed waypoint loops, `[x, y]`, m, driven at
/// `plaza_cylinder_speed` along the loop.
pub const PLAZA_CYLINDER_PATHS: [&[[f64; 2]]; 2] = [
    &[[-1.8, -1.3], [-0.3, -1.3], [-0.3, -0.4], [-1.8, -0.4]],
    &[[0.3, 0.9], [2.0, 0.3]],
];

/// ROBOTIS's stage 4 goal list, m.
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
    /// The step limit of an episode (500).
    pub max_steps: u32,
    /// End the episode after this many goals (unset: only a collision or the step limit
    /// ends it, as in ROBOTIS training; `reflex eval` sets 1).
    pub goals_per_episode: Option<u32>,
    /// Stage 3: the cylinders' orbit rate about the origin, rad/s (0.5).
    pub orbit_rad_s: f64,
    /// Stage 4: the moving cylinders' speed along their loops, m/s (0.2).
    pub plaza_cylinder_speed: f64,
    /// The collision reward (unset: −200 in stage 1, −150 in stages 2–3, −500 in stage 4).
    pub collision_reward: Option<f64>,
    /// The goal reward (unset: +200 in stages 1–3, +1000 in stage 4).
    pub goal_reward: Option<f64>,
    /// The per-step reward: `robotis` (default) or `progress`.
    pub reward: TurtleReward,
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
            max_steps: 500,
            goals_per_episode: None,
            orbit_rad_s: 0.5,
            plaza_cylinder_speed: 0.2,
            collision_reward: None,
            goal_reward: None,
            reward: TurtleReward::Robotis,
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
            self.plaza_cylinder_speed.is_finite() && self.plaza_cylinder_speed >= 0.0,
            "plaza_cylinder_speed",
            self.plaza_cylinder_speed,
            "must be 0 or more",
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
        self.collision_reward.unwrap_or(match self.stage {
            1 => -200.0,
            2 | 3 => -150.0,
            _ => -500.0,
        })
    }

    /// The goal reward in force.
    pub fn goal_reward(&self) -> f64 {
        self.goal_reward
            .unwrap_or(if self.stage == 4 { 1000.0 } else { 200.0 })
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
    Orbit { start: DVec2, rate: f64 },
    Loop { points: Vec<DVec2>, speed: f64 },
}

impl CylinderMotion {
    fn at(&self, t: f64) -> DVec2 {
        match self {
            Self::Fixed(p) => *p,
            Self::Orbit { start, rate } => DVec2::from_angle(rate * t).rotate(*start),
            Self::Loop { points, speed } => {
                let legs: Vec<(DVec2, DVec2, f64)> = (0..points.len())
                    .map(|i| {
                        let (a, b) = (points[i], points[(i + 1) % points.len()]);
                        (a, b, a.distance(b))
                    })
                    .collect();
                let perimeter: f64 = legs.iter().map(|l| l.2).sum();
                if perimeter <= 0.0 {
                    return points[0];
                }
                let mut s = (speed * t).rem_euclid(perimeter);
                for (a, b, len) in &legs {
                    if s <= *len {
                        return a.lerp(*b, s / len.max(1e-12));
                    }
                    s -= len;
                }
                points[0]
            }
        }
    }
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
    goal_start_distance: f64,
    time: f64,
    episode: u32,
    steps: u32,
    goals: u32,
    trial: u32,
    scan: Vec<f32>,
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
                walls.extend(
                    PLAZA_INNER_WALLS
                        .iter()
                        .map(|&[ax, ay, bx, by]| Segment::new(ax, ay, bx, by)),
                );
                let motions = PLAZA_CYLINDER_PATHS
                    .iter()
                    .map(|path| CylinderMotion::Loop {
                        points: path.iter().map(|&[x, y]| DVec2::new(x, y)).collect(),
                        speed: config.plaza_cylinder_speed,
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

    /// Starts the next episode: the robot at the origin facing +x, the cylinders at their
    /// starts (as Gazebo's reset puts them), a new goal.
    pub fn reset(&mut self) {
        self.episode += 1;
        self.steps = 0;
        self.goals = 0;
        self.time = 0.0;
        self.position = DVec2::ZERO;
        self.heading = 0.0;
        self.velocity = (0.0, 0.0);
        self.move_cylinders();
        self.respawn_goal();
        self.sense();
    }

    fn move_cylinders(&mut self) {
        let t = self.time;
        self.scene.circles = self
            .motions
            .iter()
            .map(|m| Circle {
                centre: m.at(t),
                radius: CYLINDER_RADIUS,
            })
            .collect();
    }

    /// Draws a new goal and starts a new trial. Stages 1–3: a 0.1 m grid point in
    /// [−1.2, 1.2]², at least 1 m from the previous goal and 0.5 m from the robot, and
    /// outside ROBOTIS's 0.4 m box around each cylinder's start. Stage 4: an entry of
    /// [`PLAZA_GOALS`] other than the last one and 0.5 m from the robot.
    fn respawn_goal(&mut self) {
        self.trial += 1;
        let previous = (self.trial > 1).then_some(self.goal);
        let mut candidate;
        let mut tries = 0;
        loop {
            tries += 1;
            let index;
            if self.config.stage == 4 {
                index = Some(self.rng.random_range(0..PLAZA_GOALS.len()));
                let [x, y] = PLAZA_GOALS[index.unwrap_or(0)];
                candidate = DVec2::new(x, y);
            } else {
                index = None;
                let x = f64::from(self.rng.random_range(-12i32..=12)) / 10.0;
                let y = f64::from(self.rng.random_range(-12i32..=12)) / 10.0;
                candidate = DVec2::new(x, y);
            }
            let far_from_robot = candidate.distance(self.position) >= 0.5;
            let new_enough = if self.config.stage == 4 {
                index != self.goal_index || previous.is_none()
            } else {
                previous.is_none_or(|p| candidate.distance(p) >= 1.0)
            };
            let clear_of_cylinders = self.config.stage == 1
                || self.config.stage == 4
                || STAGE_CYLINDERS.iter().all(|&[ox, oy]| {
                    (candidate.x - ox).abs() > 0.4 || (candidate.y - oy).abs() > 0.4
                });
            // The rules leave hundreds of candidates; the bound only guards a pathological
            // configuration from spinning forever.
            if (far_from_robot && new_enough && clear_of_cylinders) || tries > 10_000 {
                self.goal_index = index;
                break;
            }
        }
        self.goal = candidate;
        self.goal_start_distance = self.goal.distance(self.position).max(1e-6);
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
        };
        let mut outcome = TurtleOutcome::Running;
        if nearest < self.config.collision_m {
            reward = self.config.collision_reward();
            outcome = TurtleOutcome::Collision;
        } else if distance < self.config.goal_m {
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
        if outcome == TurtleOutcome::Goal && !episode_over {
            self.respawn_goal();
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
        if self.episode_over {
            self.world.reset();
            self.last_reward = 0.0;
            self.episode_return = 0.0;
            self.outcome = TurtleOutcome::Running;
            self.episode_over = false;
            self.stepped_trial = self.world.trial();
            self.trial_started = 0;
            return;
        }
        self.stepped_trial = self.world.trial();
        let step = match velocity {
            Some((v, w)) => self.world.step_velocity(v, w),
            None => self.world.hold(),
        };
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
        let mut previous = w.goal();
        for _ in 0..200 {
            w.reset();
            let g = w.goal();
            assert!(g.x.abs() <= 1.2 + 1e-9 && g.y.abs() <= 1.2 + 1e-9);
            assert!(((g.x * 10.0).round() - g.x * 10.0).abs() < 1e-9);
            assert!(g.distance(previous) >= 1.0 - 1e-9);
            assert!(g.length() >= 0.5);
            for [ox, oy] in STAGE_CYLINDERS {
                assert!((g.x - ox).abs() > 0.4 || (g.y - oy).abs() > 0.4);
            }
            previous = g;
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
        plaza.hold();
        // 0.2 s at 0.2 m/s along the loop.
        assert!((plaza.cylinders()[1].centre.distance(a) - 0.04).abs() < 1e-9);
    }

    #[test]
    fn plaza_goals_are_clear_of_the_inner_walls() {
        let walls: Vec<Segment> = PLAZA_INNER_WALLS
            .iter()
            .map(|&[ax, ay, bx, by]| Segment::new(ax, ay, bx, by))
            .collect();
        for [x, y] in PLAZA_GOALS {
            let p = DVec2::new(x, y);
            for w in &walls {
                assert!(w.distance_to(p) >= 0.3 - 1e-9, "goal ({x}, {y})");
            }
        }
        for w in &walls {
            assert!(w.distance_to(DVec2::ZERO) >= 0.5);
        }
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
