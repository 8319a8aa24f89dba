//! The cab-and-trailer backing world of Hougen's trailer-backing learner.
//!
//! Kinematics are the standard on-axle n-trailer model (one or two trailers), with the
//! first hitch on the cab's rear axle and the second on the first trailer's axle:
//!
//! ```text
//! hitch' = v (cos θc, sin θc)        θc' = v / Lc · tan δ
//! θ1'    = v  / L1 · sin(θc − θ1)    v1  = v · cos(θc − θ1)
//! θ2'    = v1 / L2 · sin(θ1 − θ2)
//! ```
//!
//! with `v < 0` when backing, `δ` the front-wheel angle, `θc`/`θi` cab and trailer headings,
//! `Lc` the cab wheelbase and `Li` a hitch-to-axle length. The goal angle is the angle from
//! the last trailer's spine (pointing backwards) to the line from its rear bumper to the
//! goal; hitch angle i is the heading difference across hitch i. All are wrapped to (−π, π].
//!
//! Geometry (a mini-robot in the papers' 6-foot arena): see [`TrailerConfig`] defaults.
//!
//! Trials start from one of two [`StartDistribution`]s: uniform angles (the papers'
//! simulation) or the repeatability paper's pull-forward mechanism, in which the rig drives
//! forward with random steering from where the last trial ended until its front bumper
//! meets the arena's ring.

use glam::DVec2;
use rand::Rng;
use serde::{Deserialize, Serialize};

use reflex_runtime::samples::{Pose2, TrialOutcome};

use crate::state::TrailerState;

/// Six feet, the papers' start distance and arena radius, in metres.
pub const SIX_FEET_M: f64 = 6.0 * 0.3048;

/// Most trailers the world simulates (the slides' case 3 has two).
pub const MAX_TRAILERS: usize = 2;

/// How a trial's initial goal and hitch angles are chosen.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum StartDistribution {
    /// Every angle uniform over its configured range, at the start distance (the papers'
    /// simulation).
    #[default]
    Uniform,
    /// The repeatability paper's TBMin procedure: after a trial the rig pulls forward with
    /// random steering until its front bumper meets the arena ring; the next trial starts
    /// there. The first trial of a run starts uniformly.
    PullForward,
}

impl StartDistribution {
    /// The name used in configs and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Uniform => "uniform",
            Self::PullForward => "pull-forward",
        }
    }
}

impl core::str::FromStr for StartDistribution {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "uniform" => Ok(Self::Uniform),
            "pull-forward" => Ok(Self::PullForward),
            other => Err(format!(
                "unknown start distribution {other:?}; expected \"uniform\" or \"pull-forward\""
            )),
        }
    }
}

/// Which point of the rig the start distance is measured from: the papers differ.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum StartPoint {
    /// The cab's front bumper, as in the repeatability paper ("the front of the cab six
    /// feet from the target"), whose robot starts at the arena's rim.
    #[default]
    CabFront,
    /// The last trailer's rear bumper, as in the slides ("rear of trailer with 6 feet from
    /// the goal"): a backing distance one rig-length longer.
    TrailerRear,
}

/// World parameters. Every field has a default; graph files override them in the
/// trailer-sim node's `[params]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrailerConfig {
    /// Number of trailers, 1 or 2 (2 is the slides' three-input case 3).
    pub trailers: u32,
    /// Cab wheelbase, front axle to rear axle (the first hitch), m.
    pub cab_wheelbase_m: f64,
    /// Front bumper ahead of the front axle, m.
    pub cab_front_overhang_m: f64,
    /// First hitch to the first trailer's axle, m.
    pub trailer_length_m: f64,
    /// Second hitch (on the first trailer's axle) to the second trailer's axle, m.
    pub second_trailer_length_m: f64,
    /// Last trailer's axle to its rear bumper, m.
    pub trailer_rear_overhang_m: f64,
    /// Start distance to the goal, m (six feet), from the point `start_point` names.
    pub start_distance_m: f64,
    /// Which point of the rig `start_distance_m` is measured from.
    pub start_point: StartPoint,
    /// Initial goal angle is uniform in ±this, degrees (the repeatability paper: 60).
    pub goal_angle_range_deg: f64,
    /// Initial (first) hitch angle is uniform in ±this, degrees (the papers: 15).
    pub hitch_angle_range_deg: f64,
    /// Initial second hitch angle is uniform in ±this, degrees (two trailers only).
    pub second_hitch_angle_range_deg: f64,
    /// Success when the last trailer's rear bumper is within this distance of the goal, m.
    pub goal_radius_m: f64,
    /// Failure when a hitch angle passes ±this, degrees: the rig jackknifes (the papers: 90).
    pub hitch_failure_angle_deg: f64,
    /// Failure when the goal angle passes ±this, degrees: the trailer's light tracker loses
    /// the goal (the papers: 90). 180 switches the goal-angle failure off (the slides'
    /// case 2, where the arena wall takes over).
    pub goal_failure_angle_deg: f64,
    /// Simulated time per tick, s.
    pub dt_s: f64,
    /// Integration sub-steps per tick (explicit Euler).
    pub substeps: u32,
    /// A trial that has not ended after this many ticks is a timeout.
    pub max_trial_ticks: u32,
    /// How trials start.
    pub start_distribution: StartDistribution,
    /// Radius of the arena ring around the goal, m (the paper: 6 ft). With pull-forward
    /// starts, or a goal failure angle above 90°, the ring is a wall: a trailer that backs
    /// into it fails the trial.
    pub arena_radius_m: f64,
    /// Pull-forward driving speed, m/s.
    pub pull_forward_speed_mps: f64,
    /// Pull-forward steering is drawn uniformly from ±this, degrees.
    pub pull_forward_steering_deg: f64,
    /// Pull-forward holds each random steering angle for this many ticks.
    pub pull_forward_hold_ticks: u32,
    /// A pull-forward that meets the ring outside the start ranges is retried from the same
    /// end pose this many times; after that the trial starts uniformly (and is counted).
    pub pull_forward_attempts: u32,
}

impl Default for TrailerConfig {
    fn default() -> Self {
        Self {
            trailers: 1,
            cab_wheelbase_m: 0.20,
            cab_front_overhang_m: 0.05,
            trailer_length_m: 0.30,
            second_trailer_length_m: 0.30,
            trailer_rear_overhang_m: 0.05,
            start_distance_m: SIX_FEET_M,
            start_point: StartPoint::CabFront,
            goal_angle_range_deg: 60.0,
            hitch_angle_range_deg: 15.0,
            second_hitch_angle_range_deg: 6.0,
            goal_radius_m: 0.10,
            hitch_failure_angle_deg: 90.0,
            goal_failure_angle_deg: 90.0,
            dt_s: 0.05,
            substeps: 4,
            max_trial_ticks: 1000,
            start_distribution: StartDistribution::Uniform,
            arena_radius_m: SIX_FEET_M,
            pull_forward_speed_mps: 0.2,
            pull_forward_steering_deg: 30.0,
            pull_forward_hold_ticks: 10,
            pull_forward_attempts: 100,
        }
    }
}

/// Why a [`TrailerConfig`] is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value}: {reason}")]
pub struct ConfigError {
    /// The field.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What is expected.
    pub reason: &'static str,
}

fn config_error(field: &'static str, value: f64, reason: &'static str) -> ConfigError {
    ConfigError {
        field,
        value,
        reason,
    }
}

impl TrailerConfig {
    /// The slides' simulation case 1: goal angle ±45°, hitch ±15°, the trailer's rear six
    /// feet from the goal.
    pub fn slides_case_1() -> Self {
        Self {
            goal_angle_range_deg: 45.0,
            hitch_angle_range_deg: 15.0,
            start_point: StartPoint::TrailerRear,
            ..Self::default()
        }
    }

    /// The slides' simulation case 2: goal angle ±180°, hitch ±65°. A goal angle past 90°
    /// starts the rig with its trailer pointing away from the goal, so the goal-angle
    /// failure is switched off and the slides' "additional failure condition" (the rig
    /// backing into the arena wall) takes over: see [`TrailerConfig::arena_walls`].
    pub fn slides_case_2() -> Self {
        Self {
            goal_angle_range_deg: 180.0,
            hitch_angle_range_deg: 65.0,
            goal_failure_angle_deg: 180.0,
            start_point: StartPoint::TrailerRear,
            // Our guess: the slides name an "additional failure condition" and no more.
            // The wall sits at twice the start distance, so a rig facing away from the goal
            // has room to turn.
            arena_radius_m: 2.0 * SIX_FEET_M,
            ..Self::default()
        }
    }

    /// The slides' simulation case 3: two trailers, goal and both hitch angles ±6°.
    pub fn slides_case_3() -> Self {
        Self {
            trailers: 2,
            goal_angle_range_deg: 6.0,
            hitch_angle_range_deg: 6.0,
            second_hitch_angle_range_deg: 6.0,
            start_point: StartPoint::TrailerRear,
            ..Self::default()
        }
    }

    /// Whether the arena ring is a wall that ends a trial as a failure: with pull-forward
    /// starts (the real arena), and whenever the failure angle is opened past 90°, where
    /// nothing else stops a rig that backs away from the goal.
    pub fn arena_walls(&self) -> bool {
        self.start_distribution == StartDistribution::PullForward
            || self.goal_failure_angle_deg > 90.0
    }

    /// Number of learner inputs: the goal angle plus one hitch angle per trailer.
    pub fn input_count(&self) -> usize {
        1 + self.trailers as usize
    }

    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(1..=MAX_TRAILERS as u32).contains(&self.trailers) {
            return Err(config_error(
                "trailers",
                self.trailers as f64,
                "must be 1 or 2",
            ));
        }
        let positive = [
            ("cab_wheelbase_m", self.cab_wheelbase_m),
            ("trailer_length_m", self.trailer_length_m),
            ("second_trailer_length_m", self.second_trailer_length_m),
            ("start_distance_m", self.start_distance_m),
            ("goal_radius_m", self.goal_radius_m),
            ("dt_s", self.dt_s),
            ("arena_radius_m", self.arena_radius_m),
            ("pull_forward_speed_mps", self.pull_forward_speed_mps),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(config_error(field, value, "must be a positive number"));
            }
        }
        for (field, value) in [
            ("cab_front_overhang_m", self.cab_front_overhang_m),
            ("trailer_rear_overhang_m", self.trailer_rear_overhang_m),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(config_error(field, value, "must be zero or positive"));
            }
        }
        for (field, value) in [
            ("hitch_failure_angle_deg", self.hitch_failure_angle_deg),
            ("goal_failure_angle_deg", self.goal_failure_angle_deg),
        ] {
            if !(value > 0.0 && value <= 180.0) {
                return Err(config_error(field, value, "must be in (0, 180]"));
            }
        }
        for (field, value, limit) in [
            (
                "goal_angle_range_deg",
                self.goal_angle_range_deg,
                self.goal_failure_angle_deg,
            ),
            (
                "hitch_angle_range_deg",
                self.hitch_angle_range_deg,
                self.hitch_failure_angle_deg,
            ),
            (
                "second_hitch_angle_range_deg",
                self.second_hitch_angle_range_deg,
                self.hitch_failure_angle_deg,
            ),
        ] {
            // A start must not have failed already; 180 means "no limit", so ±180 is fine.
            let ok = value.is_finite() && value >= 0.0 && (value < limit || limit >= 180.0);
            if !ok || value > 180.0 {
                return Err(config_error(
                    field,
                    value,
                    "must be in [0, its failure angle)",
                ));
            }
        }
        if !(self.pull_forward_steering_deg.is_finite()
            && (0.0..90.0).contains(&self.pull_forward_steering_deg))
        {
            return Err(config_error(
                "pull_forward_steering_deg",
                self.pull_forward_steering_deg,
                "must be in [0, 90)",
            ));
        }
        for (field, value) in [
            ("substeps", self.substeps),
            ("max_trial_ticks", self.max_trial_ticks),
            ("pull_forward_hold_ticks", self.pull_forward_hold_ticks),
        ] {
            if value == 0 {
                return Err(config_error(field, 0.0, "must be at least 1"));
            }
        }
        let mut reach = self.cab_wheelbase_m
            + self.cab_front_overhang_m
            + self.trailer_length_m
            + self.trailer_rear_overhang_m;
        if self.trailers == 2 {
            reach += self.second_trailer_length_m;
        }
        // How far the cab's front bumper can start from the goal.
        let cab_front_reach = match self.start_point {
            StartPoint::CabFront => {
                if self.start_distance_m <= reach + self.goal_radius_m {
                    return Err(config_error(
                        "start_distance_m",
                        self.start_distance_m,
                        "must exceed the rig's length plus the goal radius",
                    ));
                }
                self.start_distance_m
            }
            StartPoint::TrailerRear => {
                if self.start_distance_m <= self.goal_radius_m {
                    return Err(config_error(
                        "start_distance_m",
                        self.start_distance_m,
                        "must exceed the goal radius",
                    ));
                }
                self.start_distance_m + reach
            }
        };
        if self.arena_walls() && self.arena_radius_m < cab_front_reach {
            return Err(config_error(
                "arena_radius_m",
                self.arena_radius_m,
                "must hold the whole rig at its start when the ring is a wall",
            ));
        }
        Ok(())
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % core::f64::consts::TAU;
    if a <= -core::f64::consts::PI {
        a += core::f64::consts::TAU;
    } else if a > core::f64::consts::PI {
        a -= core::f64::consts::TAU;
    }
    a
}

fn heading(a: f64) -> DVec2 {
    DVec2::new(a.cos(), a.sin())
}

/// Where the current trial's start came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartSource {
    /// Drawn uniformly (or placed by [`TrailerWorld::start_trial_at`]).
    Uniform,
    /// Reached by pulling forward to the ring.
    PullForward,
    /// Pull-forward never met the ring inside the start ranges; drawn uniformly instead.
    PullForwardFallback,
}

/// The rig's configuration: cab rear axle position and every heading.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pose {
    /// First hitch point = cab rear-axle midpoint.
    hitch: DVec2,
    cab_heading: f64,
    trailer_headings: [f64; MAX_TRAILERS],
}

/// The rig and the goal. Plain data plus stepping; no I/O.
#[derive(Debug, Clone, PartialEq)]
pub struct TrailerWorld {
    config: TrailerConfig,
    pose: Pose,
    goal: DVec2,
    trial: u32,
    trial_tick: u32,
    outcome: TrialOutcome,
    start_source: StartSource,
    pull_forward_fallbacks: u32,
}

impl TrailerWorld {
    /// A world with the rig straight, one start distance from the goal. Call
    /// [`TrailerWorld::start_trial`] before stepping.
    pub fn new(config: TrailerConfig) -> Self {
        let mut w = Self {
            config,
            pose: Pose {
                hitch: DVec2::ZERO,
                cab_heading: 0.0,
                trailer_headings: [0.0; MAX_TRAILERS],
            },
            goal: DVec2::ZERO,
            trial: 0,
            trial_tick: 0,
            outcome: TrialOutcome::Running,
            start_source: StartSource::Uniform,
            pull_forward_fallbacks: 0,
        };
        w.place(0.0, &[0.0; MAX_TRAILERS]);
        w
    }

    /// The configuration.
    pub fn config(&self) -> &TrailerConfig {
        &self.config
    }

    fn trailers(&self) -> usize {
        self.config.trailers as usize
    }

    /// Starts the next trial from the configured [`StartDistribution`].
    pub fn start_trial(&mut self, rng: &mut impl Rng) {
        match self.config.start_distribution {
            StartDistribution::PullForward if self.trial > 0 => {
                if self.pull_forward(rng) {
                    self.begin(StartSource::PullForward);
                } else {
                    self.pull_forward_fallbacks += 1;
                    self.start_uniform(rng);
                    self.start_source = StartSource::PullForwardFallback;
                }
            }
            _ => self.start_uniform(rng),
        }
    }

    fn start_uniform(&mut self, rng: &mut impl Rng) {
        let draw = |rng: &mut dyn rand::RngCore, range_deg: f64| {
            let r = range_deg.to_radians();
            if r > 0.0 {
                rng.random_range(-r..=r)
            } else {
                0.0
            }
        };
        let goal_angle = draw(rng, self.config.goal_angle_range_deg);
        let mut hitches = [0.0; MAX_TRAILERS];
        hitches[0] = draw(rng, self.config.hitch_angle_range_deg);
        if self.trailers() > 1 {
            hitches[1] = draw(rng, self.config.second_hitch_angle_range_deg);
        }
        self.start_trial_with(goal_angle, &hitches);
    }

    /// Starts the next trial from the given goal and (first) hitch angle, radians; any
    /// second hitch is straight.
    pub fn start_trial_at(&mut self, goal_angle: f64, hitch_angle: f64) {
        self.start_trial_with(goal_angle, &[hitch_angle, 0.0]);
    }

    /// Starts the next trial from the given goal angle and hitch angles, radians.
    pub fn start_trial_with(&mut self, goal_angle: f64, hitch_angles: &[f64; MAX_TRAILERS]) {
        self.place(goal_angle, hitch_angles);
        self.begin(StartSource::Uniform);
    }

    fn begin(&mut self, source: StartSource) {
        self.trial += 1;
        self.trial_tick = 0;
        self.start_source = source;
        self.outcome = self.judge();
    }

    /// Where the current trial's start came from.
    pub fn start_source(&self) -> StartSource {
        self.start_source
    }

    /// Pull-forward starts that fell back to a uniform draw so far.
    pub fn pull_forward_fallbacks(&self) -> u32 {
        self.pull_forward_fallbacks
    }

    /// Drives forward with random steering from the current pose until the cab's front
    /// bumper meets the arena ring. Returns whether the rig got there with angles inside the
    /// start ranges (retrying from the same end pose up to the configured attempts); on
    /// success the rig is left there.
    fn pull_forward(&mut self, rng: &mut impl Rng) -> bool {
        let c = &self.config;
        let end_pose = self.pose;
        let steer_limit = c.pull_forward_steering_deg.to_radians();
        let speed = c.pull_forward_speed_mps;
        let hold = c.pull_forward_hold_ticks;
        let radius = c.arena_radius_m;
        // Far more than a drive across the arena needs; a rig circling inside gives up.
        let max_ticks = (4.0 * radius / (speed * c.dt_s)).ceil() as u32;
        for _ in 0..c.pull_forward_attempts.max(1) {
            self.pose = end_pose;
            let mut steering = 0.0;
            let mut reached = false;
            for tick in 0..max_ticks {
                if tick % hold == 0 {
                    steering = if steer_limit > 0.0 {
                        rng.random_range(-steer_limit..=steer_limit)
                    } else {
                        0.0
                    };
                }
                self.integrate(steering, speed);
                if self.cab_front().distance(self.goal) >= radius {
                    reached = true;
                    break;
                }
            }
            if reached && self.in_start_ranges() {
                return true;
            }
        }
        self.pose = end_pose;
        false
    }

    fn in_start_ranges(&self) -> bool {
        let c = &self.config;
        let within = |a: f64, range_deg: f64| a.abs() <= range_deg.to_radians();
        within(self.goal_angle(), c.goal_angle_range_deg)
            && within(self.hitch_angle(0), c.hitch_angle_range_deg)
            && (self.trailers() < 2 || within(self.hitch_angle(1), c.second_hitch_angle_range_deg))
    }

    /// Places the rig east of the goal with the given angles and the cab's front bumper at
    /// the start distance (the repeatability paper's "front of the cab six feet from the
    /// target"). The distance is found by bisection on the rear bumper's range, which runs
    /// up to the start distance plus the rig's length: a rig whose trailer points away from
    /// the goal (|goal angle| > 90°) has its rear beyond six feet.
    fn place(&mut self, goal_angle: f64, hitch_angles: &[f64; MAX_TRAILERS]) {
        let n = self.trailers();
        let mut headings = [0.0; MAX_TRAILERS];
        headings[n - 1] = -goal_angle;
        for i in (0..n - 1).rev() {
            headings[i] = headings[i + 1] + hitch_angles[i + 1];
        }
        let cab_heading = headings[0] + hitch_angles[0];
        let target = self.config.start_distance_m;
        let pose_at = |r: f64, world: &Self| {
            let c = &world.config;
            let mut p = DVec2::new(r, 0.0) + c.trailer_rear_overhang_m * heading(headings[n - 1]);
            for i in (0..n).rev() {
                p += world.trailer_length(i) * heading(headings[i]);
            }
            Pose {
                hitch: p,
                cab_heading,
                trailer_headings: headings,
            }
        };
        self.goal = DVec2::ZERO;
        if self.config.start_point == StartPoint::TrailerRear {
            self.pose = pose_at(target, self);
            return;
        }
        let (mut lo, mut hi) = (0.0, target + self.reach());
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            self.pose = pose_at(mid, self);
            if self.cab_front().length() < target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        self.pose = pose_at(0.5 * (lo + hi), self);
    }

    /// Front bumper to rear bumper with every hitch straight.
    fn reach(&self) -> f64 {
        let c = &self.config;
        c.cab_wheelbase_m
            + c.cab_front_overhang_m
            + (0..self.trailers())
                .map(|i| self.trailer_length(i))
                .sum::<f64>()
            + c.trailer_rear_overhang_m
    }

    fn trailer_length(&self, i: usize) -> f64 {
        if i == 0 {
            self.config.trailer_length_m
        } else {
            self.config.second_trailer_length_m
        }
    }

    /// Axle midpoint of trailer `i` (from 0, nearest the cab).
    fn axle(&self, i: usize) -> DVec2 {
        let mut p = self.pose.hitch;
        for j in 0..=i {
            p -= self.trailer_length(j) * heading(self.pose.trailer_headings[j]);
        }
        p
    }

    /// The last trailer's rear bumper midpoint.
    pub fn trailer_rear(&self) -> DVec2 {
        let last = self.trailers() - 1;
        self.axle(last)
            - self.config.trailer_rear_overhang_m * heading(self.pose.trailer_headings[last])
    }

    /// The cab's front bumper midpoint.
    pub fn cab_front(&self) -> DVec2 {
        let c = &self.config;
        self.pose.hitch
            + (c.cab_wheelbase_m + c.cab_front_overhang_m) * heading(self.pose.cab_heading)
    }

    /// Angle from the last trailer's backward spine to the goal, rad, counter-clockwise
    /// positive.
    pub fn goal_angle(&self) -> f64 {
        let to_goal = self.goal - self.trailer_rear();
        let backward = self.pose.trailer_headings[self.trailers() - 1] + core::f64::consts::PI;
        wrap_angle(to_goal.y.atan2(to_goal.x) - backward)
    }

    /// Heading difference across hitch `i` (0: cab − first trailer), rad; 0 for a hitch the
    /// rig does not have.
    pub fn hitch_angle(&self, i: usize) -> f64 {
        let p = &self.pose;
        match i {
            0 => wrap_angle(p.cab_heading - p.trailer_headings[0]),
            i if i < self.trailers() => {
                wrap_angle(p.trailer_headings[i - 1] - p.trailer_headings[i])
            }
            _ => 0.0,
        }
    }

    /// The learner's inputs: `[goal angle, hitch angle 1, hitch angle 2]`, rad; only the
    /// first [`TrailerConfig::input_count`] are meaningful (the rest are 0).
    pub fn inputs(&self) -> [f64; 1 + MAX_TRAILERS] {
        [self.goal_angle(), self.hitch_angle(0), self.hitch_angle(1)]
    }

    /// Current trial number (from 1 once a trial has started).
    pub fn trial(&self) -> u32 {
        self.trial
    }

    /// Ticks since the trial started.
    pub fn trial_tick(&self) -> u32 {
        self.trial_tick
    }

    /// How the current trial stands.
    pub fn outcome(&self) -> TrialOutcome {
        self.outcome
    }

    fn judge(&self) -> TrialOutcome {
        let c = &self.config;
        let hitch_limit = c.hitch_failure_angle_deg.to_radians();
        let hitch_failed = (0..self.trailers()).any(|i| self.hitch_angle(i).abs() > hitch_limit);
        let goal_failed = c.goal_failure_angle_deg < 180.0
            && self.goal_angle().abs() > c.goal_failure_angle_deg.to_radians();
        if self.trailer_rear().distance(self.goal) <= c.goal_radius_m {
            TrialOutcome::Success
        } else if goal_failed || hitch_failed || self.hit_the_wall() {
            TrialOutcome::Failure
        } else if self.trial_tick >= c.max_trial_ticks {
            TrialOutcome::Timeout
        } else {
            TrialOutcome::Running
        }
    }

    /// Whether the last trailer has backed into the arena wall (when the ring is a wall).
    fn hit_the_wall(&self) -> bool {
        self.config.arena_walls()
            && self.trailer_rear().distance(self.goal) > self.config.arena_radius_m
    }

    fn integrate(&mut self, steering: f64, speed: f64) {
        let c = &self.config;
        let n = self.config.trailers as usize;
        let h = c.dt_s / c.substeps as f64;
        let tan_delta = steering.tan();
        let p = &mut self.pose;
        for _ in 0..c.substeps {
            let dcab = speed / c.cab_wheelbase_m * tan_delta;
            let mut front_heading = p.cab_heading;
            let mut v = speed;
            let mut d = [0.0; MAX_TRAILERS];
            for (i, di) in d.iter_mut().enumerate().take(n) {
                let length = if i == 0 {
                    c.trailer_length_m
                } else {
                    c.second_trailer_length_m
                };
                let diff = front_heading - p.trailer_headings[i];
                *di = v / length * diff.sin();
                v *= diff.cos();
                front_heading = p.trailer_headings[i];
            }
            p.hitch += h * speed * heading(p.cab_heading);
            p.cab_heading += h * dcab;
            for (t, di) in p.trailer_headings.iter_mut().zip(d).take(n) {
                *t += h * di;
            }
        }
        p.cab_heading = wrap_angle(p.cab_heading);
        for t in &mut p.trailer_headings[..n] {
            *t = wrap_angle(*t);
        }
    }

    /// Advances one tick with front-wheel angle `steering` (rad) and signed speed `speed`
    /// (m/s, negative backs up). Does nothing once the trial has ended.
    pub fn step(&mut self, steering: f64, speed: f64) -> TrialOutcome {
        if self.outcome.is_terminal() {
            return self.outcome;
        }
        self.integrate(steering, speed);
        self.trial_tick += 1;
        self.outcome = self.judge();
        self.outcome
    }

    /// The world as a `trailer/state` sample (header left for the publisher).
    pub fn to_sample(&self) -> TrailerState {
        let n = self.trailers();
        let mut trailers = [Pose2::default(); MAX_TRAILERS];
        for (i, t) in trailers.iter_mut().enumerate().take(n) {
            let heading_i = self.pose.trailer_headings[i];
            let at = if i == n - 1 {
                self.trailer_rear()
            } else {
                self.axle(i)
            };
            *t = Pose2 {
                x: at.x,
                y: at.y,
                heading: heading_i,
            };
        }
        TrailerState {
            trial: self.trial,
            trial_tick: self.trial_tick,
            outcome: self.outcome.code(),
            trailer_count: n as u32,
            goal_angle: self.goal_angle(),
            hitch_angles: [self.hitch_angle(0), self.hitch_angle(1)],
            cab: Pose2 {
                x: self.pose.hitch.x,
                y: self.pose.hitch.y,
                heading: self.pose.cab_heading,
            },
            trailers,
            goal: [self.goal.x, self.goal.y],
            ..TrailerState::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn world() -> TrailerWorld {
        TrailerWorld::new(TrailerConfig::default())
    }

    #[test]
    fn default_config_is_valid_and_bad_values_are_named() {
        TrailerConfig::default().validate().unwrap();
        let bad = TrailerConfig {
            dt_s: -1.0,
            ..TrailerConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "dt_s");
        let bad = TrailerConfig {
            goal_angle_range_deg: 95.0,
            ..TrailerConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "goal_angle_range_deg");
    }

    #[test]
    fn start_places_the_cab_six_feet_out_with_the_requested_angles() {
        let mut w = world();
        for (g, h) in [(0.0, 0.0), (1.0, 0.2), (-1.0, -0.25), (0.5, -0.1)] {
            w.start_trial_at(g, h);
            assert!((w.cab_front().length() - SIX_FEET_M).abs() < 1e-9);
            assert!(
                (w.goal_angle() - g).abs() < 1e-9,
                "goal angle {} vs {g}",
                w.goal_angle()
            );
            assert!((w.hitch_angle(0) - h).abs() < 1e-9);
            assert_eq!(w.outcome(), TrialOutcome::Running);
        }
    }

    #[test]
    fn backing_straight_reaches_the_goal() {
        let mut w = world();
        w.start_trial_at(0.0, 0.0);
        let mut ticks = 0;
        while w.step(0.0, -0.2) == TrialOutcome::Running {
            ticks += 1;
            assert!(ticks < 1000);
        }
        assert_eq!(w.outcome(), TrialOutcome::Success);
        // 1.83 m minus the rig and the goal radius, at 1 cm per tick.
        assert!((100..160).contains(&ticks), "{ticks}");
    }

    #[test]
    fn backing_with_constant_lock_jackknifes() {
        let mut w = world();
        w.start_trial_at(0.0, 0.0);
        while w.step(30f64.to_radians(), -0.2) == TrialOutcome::Running {}
        assert_eq!(w.outcome(), TrialOutcome::Failure);
        assert!(
            w.hitch_angle(0).abs() > 89f64.to_radians()
                || w.goal_angle().abs() > 89f64.to_radians()
        );
    }

    #[test]
    fn hitch_angle_is_unstable_when_backing_and_stable_when_pulling() {
        let mut w = world();
        w.start_trial_at(0.0, 0.1);
        w.step(0.0, -0.2);
        assert!(w.hitch_angle(0) > 0.1, "backing amplifies the hitch angle");
        let mut w = world();
        w.start_trial_at(0.0, 0.1);
        w.step(0.0, 0.2);
        assert!(w.hitch_angle(0) < 0.1, "pulling straightens the rig");
    }

    #[test]
    fn timeout_when_standing_still() {
        let cfg = TrailerConfig {
            max_trial_ticks: 5,
            ..TrailerConfig::default()
        };
        let mut w = TrailerWorld::new(cfg);
        w.start_trial_at(0.0, 0.0);
        for _ in 0..5 {
            w.step(0.0, 0.0);
        }
        assert_eq!(w.outcome(), TrialOutcome::Timeout);
    }

    #[test]
    fn random_starts_are_within_the_configured_ranges() {
        let mut w = world();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            w.start_trial(&mut rng);
            assert!(w.goal_angle().abs() <= 60f64.to_radians() + 1e-9);
            assert!(w.hitch_angle(0).abs() <= 15f64.to_radians() + 1e-9);
        }
        assert_eq!(w.trial(), 200);
    }

    #[test]
    fn slides_cases_are_valid_configs() {
        for c in [
            TrailerConfig::slides_case_1(),
            TrailerConfig::slides_case_2(),
            TrailerConfig::slides_case_3(),
        ] {
            c.validate().unwrap();
        }
        assert_eq!(TrailerConfig::slides_case_3().input_count(), 3);
        assert!(TrailerConfig::slides_case_2().arena_walls());
        let bad = TrailerConfig {
            trailers: 3,
            ..TrailerConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "trailers");
    }

    #[test]
    fn starts_facing_away_from_the_goal_keep_the_chosen_point_at_six_feet() {
        let slides = TrailerConfig::slides_case_2();
        let paper = TrailerConfig {
            start_point: StartPoint::CabFront,
            ..slides.clone()
        };
        for g in [0f64, 100.0, 120.0, 179.0, -150.0] {
            let mut w = TrailerWorld::new(slides.clone());
            w.start_trial_at(g.to_radians(), 0.3);
            assert!(
                (w.trailer_rear().length() - SIX_FEET_M).abs() < 1e-9,
                "goal {g}: trailer rear at {}",
                w.trailer_rear().length()
            );
            assert!((w.goal_angle() - g.to_radians()).abs() < 1e-9, "goal {g}");
            assert_eq!(w.outcome(), TrialOutcome::Running, "goal {g}");
            let mut w = TrailerWorld::new(paper.clone());
            w.start_trial_at(g.to_radians(), 0.3);
            assert!(
                (w.cab_front().length() - SIX_FEET_M).abs() < 1e-9,
                "goal {g}: cab front at {}",
                w.cab_front().length()
            );
            assert!((w.goal_angle() - g.to_radians()).abs() < 1e-9, "goal {g}");
            if g.abs() >= 120.0 {
                // The trailer points away from the goal: its rear is beyond six feet.
                assert!(w.trailer_rear().length() > SIX_FEET_M, "goal {g}");
            }
        }
    }

    #[test]
    fn the_slides_start_backs_one_rig_length_farther() {
        let ticks_to_goal = |start_point| {
            let mut w = TrailerWorld::new(TrailerConfig {
                start_point,
                ..TrailerConfig::slides_case_1()
            });
            w.start_trial_at(0.0, 0.0);
            let mut ticks = 0;
            while w.step(0.0, -0.2) == TrialOutcome::Running {
                ticks += 1;
            }
            assert_eq!(w.outcome(), TrialOutcome::Success);
            ticks
        };
        let extra = ticks_to_goal(StartPoint::TrailerRear) - ticks_to_goal(StartPoint::CabFront);
        // The rig is 0.60 m long, and it backs 1 cm per tick.
        assert!((59..=61).contains(&extra), "{extra}");
    }

    #[test]
    fn a_wall_must_hold_the_rig_at_its_start() {
        let bad = TrailerConfig {
            arena_radius_m: SIX_FEET_M + 0.1,
            ..TrailerConfig::slides_case_2()
        };
        assert_eq!(bad.validate().unwrap_err().field, "arena_radius_m");
    }

    #[test]
    fn two_trailers_place_and_back_straight() {
        let mut w = TrailerWorld::new(TrailerConfig::slides_case_3());
        w.start_trial_with(0.05, &[0.02, -0.03]);
        assert!((w.trailer_rear().length() - SIX_FEET_M).abs() < 1e-9);
        assert!((w.goal_angle() - 0.05).abs() < 1e-9);
        assert!((w.hitch_angle(0) - 0.02).abs() < 1e-9);
        assert!((w.hitch_angle(1) + 0.03).abs() < 1e-9);
        let s = w.to_sample();
        assert_eq!(s.trailer_count, 2);
        assert!((s.hitch_angles[1] + 0.03).abs() < 1e-9);
        // Straight rig, straight wheels: reaches the goal.
        w.start_trial_with(0.0, &[0.0, 0.0]);
        while w.step(0.0, -0.2) == TrialOutcome::Running {}
        assert_eq!(w.outcome(), TrialOutcome::Success);
    }

    #[test]
    fn two_trailers_amplify_a_second_hitch_error_when_backing() {
        let mut w = TrailerWorld::new(TrailerConfig::slides_case_3());
        w.start_trial_with(0.0, &[0.0, 0.05]);
        for _ in 0..20 {
            w.step(0.0, -0.2);
        }
        assert!(w.hitch_angle(1).abs() > 0.05, "{}", w.hitch_angle(1));
        // Pulling forward straightens both hitches.
        let mut w = TrailerWorld::new(TrailerConfig::slides_case_3());
        w.start_trial_with(0.0, &[0.05, 0.05]);
        for _ in 0..20 {
            w.step(0.0, 0.2);
        }
        assert!(w.hitch_angle(0).abs() < 0.05 && w.hitch_angle(1).abs() < 0.05);
    }

    #[test]
    fn pull_forward_starts_at_the_ring_inside_the_ranges() {
        let cfg = TrailerConfig {
            start_distribution: StartDistribution::PullForward,
            ..TrailerConfig::default()
        };
        let mut w = TrailerWorld::new(cfg.clone());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut n = 0;
        for i in 0..300 {
            w.start_trial(&mut rng);
            if i == 0 {
                assert_eq!(w.start_source(), StartSource::Uniform);
            }
            if w.start_source() == StartSource::PullForward {
                assert!(w.cab_front().length() >= cfg.arena_radius_m - 1e-9);
                assert!(w.cab_front().length() < cfg.arena_radius_m + 0.02);
                assert!(w.goal_angle().abs() <= 60f64.to_radians());
                assert!(w.hitch_angle(0).abs() <= 15f64.to_radians());
                n += 1;
            }
            assert_eq!(w.outcome(), TrialOutcome::Running);
            // Back up with a fixed lock: the trial ends somewhere, often off to one side.
            let steer = if i % 2 == 0 { 0.3 } else { -0.1 };
            while w.step(steer, -0.2) == TrialOutcome::Running {}
        }
        assert!(n > 250, "{n} pull-forward starts");
        // The bias toward the origin comes from trials that end at the goal, which this
        // fixed-lock driver never reaches; the start-distributions experiment measures it.
    }

    #[test]
    fn start_distribution_names() {
        for d in [StartDistribution::Uniform, StartDistribution::PullForward] {
            assert_eq!(d.as_str().parse::<StartDistribution>().unwrap(), d);
        }
        assert!("gaussian".parse::<StartDistribution>().is_err());
        let c: TrailerConfig = toml::from_str("start_distribution = \"pull-forward\"").unwrap();
        assert_eq!(c.start_distribution, StartDistribution::PullForward);
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * core::f64::consts::PI) - core::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
    }
}
