//! Navigation among obstacles, the navigation paper's simulator
//! (`sarsa-lambda-q-lambda-robot-navigation`): a disc robot in a rectangular arena with
//! circular obstacles learns to reach a target with three actions (forward 100 mm, turn
//! left 10°, turn right 10°), each with 10 % Gaussian noise, seeing one of 81 states.
//!
//! Units: millimetres and degrees, as in the paper. The arena spans `[0, width] × [0,
//! height]`; heading 0 points along +x and positive angles turn left (counter-clockwise),
//! the paper's convention. Kinematics are the differential-drive equations of the DQN
//! navigation paper (ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω) integrated over one action, which
//! is either a pure translation or a pure rotation, so the step is exact.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// The three actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u32)]
pub enum NavAction {
    /// Move forward `step_mm`.
    Forward = 0,
    /// Turn left (counter-clockwise) `turn_deg`.
    Left = 1,
    /// Turn right `turn_deg`.
    Right = 2,
}

impl NavAction {
    /// Number of actions.
    pub const COUNT: usize = 3;

    /// The action with index `i`.
    pub fn from_index(i: usize) -> Option<Self> {
        match i {
            0 => Some(Self::Forward),
            1 => Some(Self::Left),
            2 => Some(Self::Right),
            _ => None,
        }
    }

    /// Its name: `forward`, `left`, `right`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Forward => "forward",
            Self::Left => "left",
            Self::Right => "right",
        }
    }
}

/// A circular obstacle, in mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    /// Centre x.
    pub x: f64,
    /// Centre y.
    pub y: f64,
    /// Radius.
    pub r: f64,
}

/// Where the obstacles are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum ObstacleLayout {
    /// A built-in layout by name: `"none"` or `"paper-10"`.
    Named(String),
    /// `count` obstacles of radius `obstacle_radius_mm`, placed from `seed`, none on the
    /// start or the target.
    Random {
        /// How many.
        random: usize,
        /// The placement's seed.
        seed: u64,
    },
    /// A fixed list of `[x, y, r]` in mm.
    Fixed(Vec<[f64; 3]>),
}

/// The built-in 10-obstacle environment. The paper's Figure 8 is an image that did not
/// survive, so this layout is ours: six obstacles alternating 1 m to either side of the
/// straight line from the start to the target, and four more 1.8 m out, so every one is
/// seen on the way and the robot passes between them. See the README for the layouts we
/// tried first and why this one.
pub const PAPER_10: [[f64; 3]; 10] = [
    [893.0, 2307.0, 150.0],
    [2757.0, 1343.0, 150.0],
    [1793.0, 3207.0, 150.0],
    [3657.0, 2243.0, 150.0],
    [2693.0, 4107.0, 150.0],
    [3173.0, 627.0, 150.0],
    [1077.0, 3623.0, 150.0],
    [4073.0, 1527.0, 150.0],
    [1977.0, 4523.0, 150.0],
    [4407.0, 2993.0, 150.0],
];

/// How the paper's levels [0, 1000, 2000] mm and [−30°, 0°, 30°] become 3 bins each.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum BinReading {
    /// Each value goes to the nearest level: distance cuts at 500 and 1500 mm, angle cuts
    /// at ±15°.
    #[default]
    Nearest,
    /// The levels are the lower edges: distance cuts at 1000 and 2000 mm, angle cuts at
    /// ±30°.
    Edges,
}

/// What the arena's boundary does.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum WallMode {
    /// The boundary stops the robot: a forward move ends at the wall, with no collision.
    Block,
    /// Touching the boundary is a collision; the state does not show walls, as in the
    /// paper, whose state has obstacles only. The default.
    #[default]
    Collide,
    /// Touching the boundary is a collision, and the wall's nearest point counts as an
    /// obstacle for d_obs and θ_obs (within the cone), as a robot's range sensors would
    /// see it. Measured: it aliases walls with obstacles and learning gets worse.
    Sensed,
}

/// The world's parameters. Every field has the default documented on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct NavConfig {
    /// Arena width in mm (5000).
    pub width_mm: f64,
    /// Arena height in mm (5000).
    pub height_mm: f64,
    /// Robot radius in mm (185, a Robotino's).
    pub robot_radius_mm: f64,
    /// Start position in mm ([1000, 1000]).
    pub start: [f64; 2],
    /// Start heading in degrees (0, along +x).
    pub start_heading_deg: f64,
    /// Target position in mm ([4000, 4000]).
    pub target: [f64; 2],
    /// The goal is reached when the robot's centre is this close to the target (200 mm).
    pub goal_radius_mm: f64,
    /// The forward action's distance (100 mm, the paper's default).
    pub step_mm: f64,
    /// The turn actions' angle (10°, the paper's default).
    pub turn_deg: f64,
    /// Gaussian noise on each action, as a fraction of its amount (0.10: σ 10 mm, 1°).
    pub noise: f64,
    /// The obstacles (`"paper-10"`).
    pub obstacles: ObstacleLayout,
    /// Radius of randomly placed obstacles (150 mm).
    pub obstacle_radius_mm: f64,
    /// Random obstacles fall in the box spanned by start and target, widened by this on
    /// every side (1000 mm).
    pub obstacle_margin_mm: f64,
    /// Obstacles are considered within ± this of the heading (45°, the paper's).
    pub obstacle_cone_deg: f64,
    /// How the bin levels are read.
    pub bins: BinReading,
    /// What the boundary does (`collide`).
    pub walls: WallMode,
    /// An episode ends after this many actions without goal or collision (1000).
    pub max_steps: u32,
}

impl Default for NavConfig {
    fn default() -> Self {
        Self {
            width_mm: 5000.0,
            height_mm: 5000.0,
            robot_radius_mm: 185.0,
            start: [1000.0, 1000.0],
            start_heading_deg: 0.0,
            target: [4000.0, 4000.0],
            goal_radius_mm: 200.0,
            step_mm: 100.0,
            turn_deg: 10.0,
            noise: 0.10,
            obstacles: ObstacleLayout::Named("paper-10".into()),
            obstacle_radius_mm: 150.0,
            obstacle_margin_mm: 1000.0,
            obstacle_cone_deg: 45.0,
            bins: BinReading::Nearest,
            walls: WallMode::Collide,
            max_steps: 1000,
        }
    }
}

/// A configuration problem, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("nav world: {field}: {reason}")]
pub struct NavConfigError {
    /// The field.
    pub field: &'static str,
    /// What is wrong.
    pub reason: String,
}

impl NavConfig {
    /// The same world with no obstacles.
    pub fn without_obstacles(mut self) -> Self {
        self.obstacles = ObstacleLayout::Named("none".into());
        self
    }

    /// The same world with `count` random obstacles placed from `seed`.
    pub fn with_random_obstacles(mut self, count: usize, seed: u64) -> Self {
        self.obstacles = ObstacleLayout::Random {
            random: count,
            seed,
        };
        self
    }

    /// Checks the fields and resolves the obstacle layout.
    pub fn resolve_obstacles(&self) -> Result<Vec<Obstacle>, NavConfigError> {
        let err = |field, reason: String| NavConfigError { field, reason };
        let positive = |field, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(field, format!("{v}: must be a positive number")))
            }
        };
        positive("width_mm", self.width_mm)?;
        positive("height_mm", self.height_mm)?;
        positive("robot_radius_mm", self.robot_radius_mm)?;
        positive("goal_radius_mm", self.goal_radius_mm)?;
        positive("step_mm", self.step_mm)?;
        positive("turn_deg", self.turn_deg)?;
        positive("obstacle_radius_mm", self.obstacle_radius_mm)?;
        positive("obstacle_cone_deg", self.obstacle_cone_deg)?;
        if !(self.obstacle_margin_mm.is_finite() && self.obstacle_margin_mm >= 0.0) {
            return Err(err(
                "obstacle_margin_mm",
                format!("{}: must be zero or more", self.obstacle_margin_mm),
            ));
        }
        if !(0.0..1.0).contains(&self.noise) {
            return Err(err("noise", format!("{}: must be in [0, 1)", self.noise)));
        }
        if self.max_steps == 0 {
            return Err(err("max_steps", "must be at least 1".into()));
        }
        for (field, p) in [("start", self.start), ("target", self.target)] {
            if !self.inside(p[0], p[1]) {
                return Err(err(
                    field,
                    format!(
                        "{p:?}: the robot (radius {} mm) does not fit in the {}×{} mm arena there",
                        self.robot_radius_mm, self.width_mm, self.height_mm
                    ),
                ));
            }
        }
        let obstacles: Vec<Obstacle> = match &self.obstacles {
            ObstacleLayout::Named(name) => match name.as_str() {
                "none" => Vec::new(),
                "paper-10" => PAPER_10
                    .iter()
                    .map(|&[x, y, r]| Obstacle { x, y, r })
                    .collect(),
                other => {
                    return Err(err(
                        "obstacles",
                        format!(
                            "unknown layout {other:?}; use \"none\", \"paper-10\", {{ random = N, seed = S }} or a list of [x, y, r]"
                        ),
                    ));
                }
            },
            ObstacleLayout::Random { random, seed } => self.random_layout(*random, *seed)?,
            ObstacleLayout::Fixed(list) => {
                list.iter().map(|&[x, y, r]| Obstacle { x, y, r }).collect()
            }
        };
        for (i, o) in obstacles.iter().enumerate() {
            if !(o.x.is_finite() && o.y.is_finite() && o.r.is_finite() && o.r > 0.0) {
                return Err(err(
                    "obstacles",
                    format!("obstacle {i} {o:?}: not a valid circle"),
                ));
            }
            for (what, p) in [("start", self.start), ("target", self.target)] {
                if self.touches(o, p[0], p[1]) {
                    return Err(err(
                        "obstacles",
                        format!("obstacle {i} at ({}, {}) covers the {what}", o.x, o.y),
                    ));
                }
            }
        }
        Ok(obstacles)
    }

    fn inside(&self, x: f64, y: f64) -> bool {
        let r = self.robot_radius_mm;
        x.is_finite()
            && y.is_finite()
            && x >= r
            && y >= r
            && x <= self.width_mm - r
            && y <= self.height_mm - r
    }

    fn touches(&self, o: &Obstacle, x: f64, y: f64) -> bool {
        (o.x - x).hypot(o.y - y) < o.r + self.robot_radius_mm
    }

    fn random_layout(&self, count: usize, seed: u64) -> Result<Vec<Obstacle>, NavConfigError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let r = self.obstacle_radius_mm;
        // Keep a robot's width clear around start and target, so neither is boxed in.
        let clearance = 2.0 * self.robot_radius_mm;
        // Obstacles go where they matter: the box spanned by start and target, widened by
        // `obstacle_margin_mm` and kept inside the arena.
        let m = self.obstacle_margin_mm;
        let lo = |a: f64, b: f64| (a.min(b) - m).max(r);
        let hi = |a: f64, b: f64, size: f64| (a.max(b) + m).min(size - r);
        let (x0, x1) = (
            lo(self.start[0], self.target[0]),
            hi(self.start[0], self.target[0], self.width_mm),
        );
        let (y0, y1) = (
            lo(self.start[1], self.target[1]),
            hi(self.start[1], self.target[1], self.height_mm),
        );
        if !(x0 < x1 && y0 < y1) {
            return Err(NavConfigError {
                field: "obstacle_radius_mm",
                reason: format!("{r}: no room for obstacles between start and target"),
            });
        }
        let mut placed: Vec<Obstacle> = Vec::with_capacity(count);
        let mut tries = 0;
        while placed.len() < count {
            tries += 1;
            if tries > 100_000 {
                return Err(NavConfigError {
                    field: "obstacles",
                    reason: format!(
                        "cannot place {count} obstacles of radius {r} mm in the arena; use fewer or smaller ones"
                    ),
                });
            }
            let o = Obstacle {
                x: rng.random_range(x0..x1),
                y: rng.random_range(y0..y1),
                r,
            };
            let clear_of = |px: f64, py: f64| {
                (o.x - px).hypot(o.y - py) >= r + self.robot_radius_mm + clearance
            };
            if clear_of(self.start[0], self.start[1])
                && clear_of(self.target[0], self.target[1])
                && placed
                    .iter()
                    .all(|p| (p.x - o.x).hypot(p.y - o.y) >= p.r + o.r)
            {
                placed.push(o);
            }
        }
        Ok(placed)
    }
}

/// How an action ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NavOutcome {
    /// The episode goes on.
    Running,
    /// The robot reached the target.
    Goal,
    /// The bumper hit an obstacle or a wall.
    Collision,
    /// The step limit ended the episode.
    Timeout,
}

impl NavOutcome {
    /// Whether the episode is over.
    pub fn is_over(self) -> bool {
        self != Self::Running
    }

    /// Whether the state after this step has no value (goal or collision): a step limit is
    /// not terminal in that sense, the learner bootstraps from where it stopped.
    pub fn is_terminal(self) -> bool {
        matches!(self, Self::Goal | Self::Collision)
    }
}

/// The paper's four state variables and their bins.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NavObservation {
    /// Distance to the target, mm.
    pub d_tar: f64,
    /// Bearing of the target relative to the heading, degrees, positive to the left.
    pub theta_tar: f64,
    /// Gap to the nearest obstacle within the cone (edge to edge), mm; `None` if none.
    pub d_obs: Option<f64>,
    /// Bearing of that obstacle's centre, degrees.
    pub theta_obs: Option<f64>,
    /// The index of the obstacle, if any; `obstacles().len() + k` for wall k (bottom,
    /// top, left, right) when walls are sensed.
    pub nearest: Option<usize>,
    /// The state index, 0..81.
    pub state: usize,
}

/// The number of discrete states: 3⁴.
pub const NAV_STATES: usize = 81;

/// What one action did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavStep {
    /// The paper's reward: +100 goal, −100 collision, −1 closer to the target, −2 otherwise.
    pub reward: f64,
    /// How the episode stands.
    pub outcome: NavOutcome,
    /// The state after the action.
    pub observation: NavObservation,
}

/// The navigation world.
#[derive(Debug, Clone)]
pub struct NavWorld {
    config: NavConfig,
    obstacles: Vec<Obstacle>,
    rng: ChaCha8Rng,
    x: f64,
    y: f64,
    heading_deg: f64,
    steps: u32,
    episode: u32,
    outcome: NavOutcome,
}

/// Wraps an angle in degrees to (−180, 180].
pub fn wrap_deg(a: f64) -> f64 {
    let mut a = a % 360.0;
    if a > 180.0 {
        a -= 360.0;
    } else if a <= -180.0 {
        a += 360.0;
    }
    a
}

impl NavWorld {
    /// A world with its action noise drawn from `seed`.
    pub fn new(config: NavConfig, seed: u64) -> Result<Self, NavConfigError> {
        let obstacles = config.resolve_obstacles()?;
        let mut w = Self {
            x: config.start[0],
            y: config.start[1],
            heading_deg: config.start_heading_deg,
            config,
            obstacles,
            rng: ChaCha8Rng::seed_from_u64(seed),
            steps: 0,
            episode: 0,
            outcome: NavOutcome::Running,
        };
        w.reset();
        w.episode = 0;
        Ok(w)
    }

    /// The configuration.
    pub fn config(&self) -> &NavConfig {
        &self.config
    }

    /// The obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// Puts the robot back at the start for a new episode.
    pub fn reset(&mut self) {
        self.x = self.config.start[0];
        self.y = self.config.start[1];
        self.heading_deg = self.config.start_heading_deg;
        self.steps = 0;
        self.episode += 1;
        self.outcome = NavOutcome::Running;
    }

    /// Position (mm) and heading (degrees).
    pub fn pose(&self) -> (f64, f64, f64) {
        (self.x, self.y, self.heading_deg)
    }

    /// Actions taken this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Episodes started, counting the current one.
    pub fn episode(&self) -> u32 {
        self.episode
    }

    /// How the episode stands.
    pub fn outcome(&self) -> NavOutcome {
        self.outcome
    }

    fn distance_to_target(&self) -> f64 {
        (self.config.target[0] - self.x).hypot(self.config.target[1] - self.y)
    }

    fn bearing_to(&self, x: f64, y: f64) -> f64 {
        wrap_deg((y - self.y).atan2(x - self.x).to_degrees() - self.heading_deg)
    }

    fn distance_bin(&self, d: f64) -> usize {
        let (a, b) = match self.config.bins {
            BinReading::Nearest => (500.0, 1500.0),
            BinReading::Edges => (1000.0, 2000.0),
        };
        if d < a {
            0
        } else if d < b {
            1
        } else {
            2
        }
    }

    fn angle_bin(&self, a: f64) -> usize {
        let cut = match self.config.bins {
            BinReading::Nearest => 15.0,
            BinReading::Edges => 30.0,
        };
        if a < -cut {
            0
        } else if a <= cut {
            1
        } else {
            2
        }
    }

    /// The state variables now. With no obstacle in the cone, the obstacle reads as far
    /// and straight ahead, which keeps the paper's 81 states (3⁴).
    pub fn observe(&self) -> NavObservation {
        let d_tar = self.distance_to_target();
        let theta_tar = self.bearing_to(self.config.target[0], self.config.target[1]);
        let mut nearest: Option<(usize, f64, f64)> = None;
        for (i, o) in self.obstacles.iter().enumerate() {
            let bearing = self.bearing_to(o.x, o.y);
            if bearing.abs() > self.config.obstacle_cone_deg {
                continue;
            }
            let gap = (o.x - self.x).hypot(o.y - self.y) - o.r - self.config.robot_radius_mm;
            if nearest.is_none_or(|(_, g, _)| gap < g) {
                nearest = Some((i, gap, bearing));
            }
        }
        if self.config.walls == WallMode::Sensed {
            let c = &self.config;
            // The foot of the perpendicular on each wall, the wall's nearest point.
            let feet = [
                (self.x, 0.0, self.y),
                (self.x, c.height_mm, c.height_mm - self.y),
                (0.0, self.y, self.x),
                (c.width_mm, self.y, c.width_mm - self.x),
            ];
            for (k, &(fx, fy, dist)) in feet.iter().enumerate() {
                let bearing = self.bearing_to(fx, fy);
                if bearing.abs() > c.obstacle_cone_deg {
                    continue;
                }
                let gap = dist - c.robot_radius_mm;
                if nearest.is_none_or(|(_, g, _)| gap < g) {
                    nearest = Some((self.obstacles.len() + k, gap, bearing));
                }
            }
        }
        let (i_dobs, i_tobs) = match nearest {
            Some((_, gap, bearing)) => (self.distance_bin(gap.max(0.0)), self.angle_bin(bearing)),
            None => (2, 1),
        };
        let state =
            ((self.distance_bin(d_tar) * 3 + self.angle_bin(theta_tar)) * 3 + i_dobs) * 3 + i_tobs;
        NavObservation {
            d_tar,
            theta_tar,
            d_obs: nearest.map(|n| n.1),
            theta_obs: nearest.map(|n| n.2),
            nearest: nearest.map(|n| n.0),
            state,
        }
    }

    fn collides(&self) -> bool {
        let r = self.config.robot_radius_mm;
        (self.config.walls != WallMode::Block && !self.config.inside(self.x, self.y))
            || self
                .obstacles
                .iter()
                .any(|o| (o.x - self.x).hypot(o.y - self.y) < o.r + r)
    }

    fn noisy(&mut self, amount: f64) -> f64 {
        if self.config.noise == 0.0 {
            return amount;
        }
        // σ is a fraction of the amount; the constructor rejects a negative or NaN σ.
        match Normal::new(amount, amount.abs() * self.config.noise) {
            Ok(n) => n.sample(&mut self.rng),
            Err(_) => amount,
        }
    }

    /// Holds still for one tick (the safe command): no motion, the paper's −2, and the
    /// step counts toward the limit.
    pub fn hold(&mut self) -> NavStep {
        if self.outcome.is_over() {
            return NavStep {
                reward: 0.0,
                outcome: self.outcome,
                observation: self.observe(),
            };
        }
        self.steps += 1;
        self.outcome = if self.steps >= self.config.max_steps {
            NavOutcome::Timeout
        } else {
            NavOutcome::Running
        };
        NavStep {
            reward: -2.0,
            outcome: self.outcome,
            observation: self.observe(),
        }
    }

    /// Takes one action. After the episode is over, further steps change nothing.
    pub fn step(&mut self, action: NavAction) -> NavStep {
        if self.outcome.is_over() {
            return NavStep {
                reward: 0.0,
                outcome: self.outcome,
                observation: self.observe(),
            };
        }
        let before = self.distance_to_target();
        match action {
            NavAction::Forward => {
                let d = self.noisy(self.config.step_mm);
                // Move in sub-steps no longer than the robot's radius, so a forward move
                // cannot tunnel through a thin obstacle.
                let parts = (d.abs() / self.config.robot_radius_mm).ceil().max(1.0) as usize;
                let (s, c) = self.heading_deg.to_radians().sin_cos();
                let r = self.config.robot_radius_mm;
                for _ in 0..parts {
                    self.x += d / parts as f64 * c;
                    self.y += d / parts as f64 * s;
                    if self.config.walls == WallMode::Block {
                        self.x = self.x.clamp(r, self.config.width_mm - r);
                        self.y = self.y.clamp(r, self.config.height_mm - r);
                    }
                    if self.collides() {
                        break;
                    }
                }
            }
            NavAction::Left => {
                self.heading_deg = wrap_deg(self.heading_deg + self.noisy(self.config.turn_deg))
            }
            NavAction::Right => {
                self.heading_deg = wrap_deg(self.heading_deg - self.noisy(self.config.turn_deg))
            }
        }
        self.steps += 1;
        let after = self.distance_to_target();
        let (reward, outcome) = if after <= self.config.goal_radius_mm {
            (100.0, NavOutcome::Goal)
        } else if self.collides() {
            (-100.0, NavOutcome::Collision)
        } else if after < before {
            (-1.0, NavOutcome::Running)
        } else {
            (-2.0, NavOutcome::Running)
        };
        let outcome = if outcome == NavOutcome::Running && self.steps >= self.config.max_steps {
            NavOutcome::Timeout
        } else {
            outcome
        };
        self.outcome = outcome;
        NavStep {
            reward,
            outcome,
            observation: self.observe(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet(config: NavConfig) -> NavWorld {
        NavWorld::new(
            NavConfig {
                noise: 0.0,
                ..config
            },
            1,
        )
        .unwrap()
    }

    #[test]
    fn forward_moves_along_the_heading_and_turns_are_left_positive() {
        let mut w = quiet(NavConfig {
            walls: WallMode::Collide,
            ..NavConfig::default().without_obstacles()
        });
        let s = w.step(NavAction::Forward);
        assert_eq!(w.pose(), (1100.0, 1000.0, 0.0));
        assert_eq!(s.reward, -1.0, "moving along x brings the target closer");
        let s = w.step(NavAction::Left);
        assert_eq!(w.pose().2, 10.0);
        assert_eq!(s.reward, -2.0, "a turn does not bring the target closer");
        w.step(NavAction::Right);
        w.step(NavAction::Right);
        assert_eq!(w.pose().2, -10.0);
    }

    #[test]
    fn the_state_has_81_values_and_reads_the_target_bearing() {
        let w = quiet(NavConfig {
            walls: WallMode::Collide,
            ..NavConfig::default().without_obstacles()
        });
        let o = w.observe();
        // Target at 45° left, 4243 mm: far, left; no obstacle: far, ahead.
        assert!((o.theta_tar - 45.0).abs() < 1e-9);
        assert_eq!(o.state, ((2 * 3 + 2) * 3 + 2) * 3 + 1);
        assert!(o.state < NAV_STATES);
        assert_eq!(o.d_obs, None);
    }

    #[test]
    fn bin_readings_differ_only_between_their_cuts() {
        let mut c = NavConfig::default().without_obstacles();
        c.target = [1000.0 + 1200.0, 1000.0];
        let nearest = quiet(c.clone()).observe().state / 27;
        c.bins = BinReading::Edges;
        let edges = quiet(c).observe().state / 27;
        // 1200 mm: the 1000 level when read as nearest, [1000, 2000) read as edges.
        assert_eq!((nearest, edges), (1, 1));
    }

    #[test]
    fn only_obstacles_within_the_cone_count() {
        let c = NavConfig {
            obstacles: ObstacleLayout::Fixed(vec![
                [1000.0, 1800.0, 100.0],
                [1600.0, 1000.0, 100.0],
            ]),
            ..NavConfig::default()
        };
        let w = quiet(c);
        let o = w.observe();
        // The one at 90° left is ignored; the one straight ahead, 600 − 285 mm away, counts.
        assert_eq!(o.nearest, Some(1));
        assert!((o.d_obs.unwrap() - 315.0).abs() < 1e-9);
        assert_eq!(o.state % 9, 1, "near (bin 0), straight ahead (bin 1)");
    }

    #[test]
    fn collisions_and_the_goal_end_the_episode_with_the_papers_rewards() {
        let c = NavConfig {
            obstacles: ObstacleLayout::Fixed(vec![[1400.0, 1000.0, 100.0]]),
            ..NavConfig::default()
        };
        let mut w = quiet(c);
        let mut last = w.step(NavAction::Forward);
        while !last.outcome.is_over() {
            last = w.step(NavAction::Forward);
        }
        assert_eq!((last.outcome, last.reward), (NavOutcome::Collision, -100.0));
        assert_eq!(
            w.steps(),
            2,
            "the second step brings the bumper within 285 mm"
        );

        let mut c = NavConfig::default().without_obstacles();
        c.target = [1500.0, 1000.0];
        let mut w = quiet(c);
        let mut last = w.step(NavAction::Forward);
        while !last.outcome.is_over() {
            last = w.step(NavAction::Forward);
        }
        assert_eq!((last.outcome, last.reward), (NavOutcome::Goal, 100.0));
        assert_eq!(w.steps(), 3);
    }

    #[test]
    fn walls_block_or_collide_and_the_step_limit_times_out() {
        let mut c = NavConfig::default().without_obstacles();
        c.start_heading_deg = 180.0;
        c.walls = WallMode::Block;
        let mut w = quiet(c.clone());
        for _ in 0..20 {
            assert_eq!(w.step(NavAction::Forward).outcome, NavOutcome::Running);
        }
        assert_eq!(w.pose().0, 185.0, "stopped at the wall");
        c.walls = WallMode::Sensed;
        let mut w = quiet(c.clone());
        // 1000 mm from the left wall, facing it: a wall 815 mm ahead.
        let o = w.observe();
        assert_eq!(o.nearest, Some(2));
        assert!((o.d_obs.unwrap() - 815.0).abs() < 1e-9);
        let mut last = w.step(NavAction::Forward);
        while !last.outcome.is_over() {
            last = w.step(NavAction::Forward);
        }
        assert_eq!(last.outcome, NavOutcome::Collision);
        c.walls = WallMode::Block;
        c.max_steps = 5;
        let mut w = quiet(c);
        for _ in 0..4 {
            assert_eq!(w.step(NavAction::Left).outcome, NavOutcome::Running);
        }
        assert_eq!(w.step(NavAction::Left).outcome, NavOutcome::Timeout);
    }

    #[test]
    fn noise_is_ten_percent_of_the_step() {
        let mut w = NavWorld::new(NavConfig::default().without_obstacles(), 9).unwrap();
        let mut moved = Vec::new();
        for _ in 0..2000 {
            w.reset();
            w.step(NavAction::Forward);
            moved.push(w.pose().0 - 1000.0);
        }
        let mean = moved.iter().sum::<f64>() / moved.len() as f64;
        let sd =
            (moved.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / moved.len() as f64).sqrt();
        assert!((mean - 100.0).abs() < 1.0, "{mean}");
        assert!((sd - 10.0).abs() < 1.0, "{sd}");
    }

    #[test]
    fn layouts_are_valid_and_bad_ones_are_named() {
        let c = NavConfig::default();
        assert_eq!(c.resolve_obstacles().unwrap().len(), 10);
        let r = c
            .clone()
            .with_random_obstacles(10, 4)
            .resolve_obstacles()
            .unwrap();
        assert_eq!(r.len(), 10);
        assert_ne!(
            r,
            c.clone()
                .with_random_obstacles(10, 5)
                .resolve_obstacles()
                .unwrap()
        );
        let mut bad = c.clone();
        bad.obstacles = ObstacleLayout::Named("paper-11".into());
        assert!(
            bad.resolve_obstacles()
                .unwrap_err()
                .to_string()
                .contains("paper-11")
        );
        let mut bad = c.clone();
        bad.obstacles = ObstacleLayout::Fixed(vec![[4000.0, 4000.0, 100.0]]);
        assert!(
            bad.resolve_obstacles()
                .unwrap_err()
                .to_string()
                .contains("target")
        );
        let mut bad = c;
        bad.noise = f64::NAN;
        assert_eq!(bad.resolve_obstacles().unwrap_err().field, "noise");
    }

    #[test]
    fn the_config_reads_from_toml() {
        let c: NavConfig =
            toml::from_str("obstacles = { random = 4, seed = 2 }\nbins = \"edges\"").unwrap();
        assert_eq!(c.obstacles, ObstacleLayout::Random { random: 4, seed: 2 });
        let c: NavConfig = toml::from_str("obstacles = [[2000.0, 2000.0, 120.0]]").unwrap();
        assert_eq!(c.resolve_obstacles().unwrap().len(), 1);
        assert!(toml::from_str::<NavConfig>("widht_mm = 3.0").is_err());
    }
}
