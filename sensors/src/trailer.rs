//! The cab-and-trailer backing world of Hougen's trailer-backing learner.
//!
//! Kinematics are the standard single-trailer model with the hitch on the cab's rear axle
//! (e.g. Nguyen & Widrow's truck backer-upper, without the lengths of a semi):
//!
//! ```text
//! hitch'   = v (cos θc, sin θc)
//! θc'      = v / Lc · tan δ
//! θt'      = v / Lt · sin(θc − θt)
//! ```
//!
//! with `v < 0` when backing, `δ` the front-wheel angle, `θc`/`θt` cab and trailer headings,
//! `Lc` the cab wheelbase and `Lt` the hitch-to-trailer-axle length. The goal angle is the
//! angle from the trailer's spine (pointing backwards, hitch → rear) to the line from the
//! trailer's rear to the goal; the hitch angle is `θc − θt`. Both are wrapped to (−π, π].
//!
//! Geometry (a mini-robot in the papers' 6-foot arena): see [`TrailerConfig`] defaults.

use glam::DVec2;
use rand::Rng;
use serde::{Deserialize, Serialize};

use reflex_runtime::samples::{Pose2, TrailerState, TrialOutcome};

/// Six feet, the papers' start distance (cab front to goal), in metres.
pub const SIX_FEET_M: f64 = 6.0 * 0.3048;

/// World parameters. Every field has a default; graph files override them in the
/// trailer-sim node's `[params]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrailerConfig {
    /// Cab wheelbase, front axle to rear axle (the hitch), m.
    pub cab_wheelbase_m: f64,
    /// Front bumper ahead of the front axle, m.
    pub cab_front_overhang_m: f64,
    /// Hitch to trailer axle, m.
    pub trailer_length_m: f64,
    /// Trailer axle to rear bumper, m.
    pub trailer_rear_overhang_m: f64,
    /// Start distance from the cab's front bumper to the goal, m (six feet).
    pub start_distance_m: f64,
    /// Initial goal angle is uniform in ±this, degrees (the repeatability paper: 60).
    pub goal_angle_range_deg: f64,
    /// Initial hitch angle is uniform in ±this, degrees (the papers: 15).
    pub hitch_angle_range_deg: f64,
    /// Success when the trailer's rear bumper is within this distance of the goal, m.
    pub goal_radius_m: f64,
    /// Failure when the goal angle or the hitch angle passes ±this, degrees (the papers: 90).
    pub failure_angle_deg: f64,
    /// Simulated time per tick, s.
    pub dt_s: f64,
    /// Integration sub-steps per tick (explicit Euler).
    pub substeps: u32,
    /// A trial that has not ended after this many ticks is a timeout.
    pub max_trial_ticks: u32,
}

impl Default for TrailerConfig {
    fn default() -> Self {
        Self {
            cab_wheelbase_m: 0.20,
            cab_front_overhang_m: 0.05,
            trailer_length_m: 0.30,
            trailer_rear_overhang_m: 0.05,
            start_distance_m: SIX_FEET_M,
            goal_angle_range_deg: 60.0,
            hitch_angle_range_deg: 15.0,
            goal_radius_m: 0.10,
            failure_angle_deg: 90.0,
            dt_s: 0.05,
            substeps: 4,
            max_trial_ticks: 1000,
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

impl TrailerConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("cab_wheelbase_m", self.cab_wheelbase_m),
            ("trailer_length_m", self.trailer_length_m),
            ("start_distance_m", self.start_distance_m),
            ("goal_radius_m", self.goal_radius_m),
            ("dt_s", self.dt_s),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError {
                    field,
                    value,
                    reason: "must be a positive number",
                });
            }
        }
        for (field, value) in [
            ("cab_front_overhang_m", self.cab_front_overhang_m),
            ("trailer_rear_overhang_m", self.trailer_rear_overhang_m),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ConfigError {
                    field,
                    value,
                    reason: "must be zero or positive",
                });
            }
        }
        for (field, value) in [
            ("goal_angle_range_deg", self.goal_angle_range_deg),
            ("hitch_angle_range_deg", self.hitch_angle_range_deg),
        ] {
            if !(value.is_finite() && (0.0..self.failure_angle_deg).contains(&value)) {
                return Err(ConfigError {
                    field,
                    value,
                    reason: "must be in [0, failure_angle_deg)",
                });
            }
        }
        if !(self.failure_angle_deg > 0.0 && self.failure_angle_deg <= 180.0) {
            return Err(ConfigError {
                field: "failure_angle_deg",
                value: self.failure_angle_deg,
                reason: "must be in (0, 180]",
            });
        }
        if self.substeps == 0 {
            return Err(ConfigError {
                field: "substeps",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if self.max_trial_ticks == 0 {
            return Err(ConfigError {
                field: "max_trial_ticks",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        let reach = self.cab_wheelbase_m
            + self.cab_front_overhang_m
            + self.trailer_length_m
            + self.trailer_rear_overhang_m;
        if self.start_distance_m <= reach + self.goal_radius_m {
            return Err(ConfigError {
                field: "start_distance_m",
                value: self.start_distance_m,
                reason: "must exceed the rig's length plus the goal radius",
            });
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

/// The rig and the goal. Plain data plus stepping; no I/O.
#[derive(Debug, Clone, PartialEq)]
pub struct TrailerWorld {
    config: TrailerConfig,
    /// Hitch point = cab rear-axle midpoint.
    hitch: DVec2,
    cab_heading: f64,
    trailer_heading: f64,
    goal: DVec2,
    trial: u32,
    trial_tick: u32,
    outcome: TrialOutcome,
}

impl TrailerWorld {
    /// A world with the rig straight, one start distance from the goal. Call
    /// [`TrailerWorld::start_trial`] before stepping.
    pub fn new(config: TrailerConfig) -> Self {
        let mut w = Self {
            config,
            hitch: DVec2::ZERO,
            cab_heading: 0.0,
            trailer_heading: 0.0,
            goal: DVec2::ZERO,
            trial: 0,
            trial_tick: 0,
            outcome: TrialOutcome::Running,
        };
        w.place(0.0, 0.0);
        w
    }

    /// The configuration.
    pub fn config(&self) -> &TrailerConfig {
        &self.config
    }

    /// Starts the next trial from a uniformly drawn goal angle and hitch angle.
    pub fn start_trial(&mut self, rng: &mut impl Rng) {
        let g = self.config.goal_angle_range_deg.to_radians();
        let h = self.config.hitch_angle_range_deg.to_radians();
        let goal_angle = if g > 0.0 {
            rng.random_range(-g..=g)
        } else {
            0.0
        };
        let hitch_angle = if h > 0.0 {
            rng.random_range(-h..=h)
        } else {
            0.0
        };
        self.start_trial_at(goal_angle, hitch_angle);
    }

    /// Starts the next trial from the given angles (radians).
    pub fn start_trial_at(&mut self, goal_angle: f64, hitch_angle: f64) {
        self.place(goal_angle, hitch_angle);
        self.trial += 1;
        self.trial_tick = 0;
        self.outcome = self.judge();
    }

    /// Places the rig east of the goal with the given angles and the cab's front bumper at
    /// the start distance. The distance is found by bisection on the trailer's range; it is
    /// monotonic in it for every angle the config allows.
    fn place(&mut self, goal_angle: f64, hitch_angle: f64) {
        let c = &self.config;
        let trailer_heading = -goal_angle;
        let cab_heading = trailer_heading + hitch_angle;
        let to_hitch = c.trailer_length_m + c.trailer_rear_overhang_m;
        let to_front = c.cab_wheelbase_m + c.cab_front_overhang_m;
        let front = |r: f64| {
            let rear = DVec2::new(r, 0.0);
            let hitch = rear + to_hitch * heading(trailer_heading);
            (hitch, hitch + to_front * heading(cab_heading))
        };
        let (mut lo, mut hi) = (0.0, c.start_distance_m);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if front(mid).1.length() < c.start_distance_m {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        self.hitch = front(0.5 * (lo + hi)).0;
        self.cab_heading = cab_heading;
        self.trailer_heading = trailer_heading;
        self.goal = DVec2::ZERO;
    }

    /// The trailer's rear bumper midpoint.
    pub fn trailer_rear(&self) -> DVec2 {
        let c = &self.config;
        self.hitch
            - (c.trailer_length_m + c.trailer_rear_overhang_m) * heading(self.trailer_heading)
    }

    /// The cab's front bumper midpoint.
    pub fn cab_front(&self) -> DVec2 {
        let c = &self.config;
        self.hitch + (c.cab_wheelbase_m + c.cab_front_overhang_m) * heading(self.cab_heading)
    }

    /// Angle from the trailer's backward spine to the goal, rad, counter-clockwise positive.
    pub fn goal_angle(&self) -> f64 {
        let to_goal = self.goal - self.trailer_rear();
        let backward = self.trailer_heading + core::f64::consts::PI;
        wrap_angle(to_goal.y.atan2(to_goal.x) - backward)
    }

    /// Cab heading minus trailer heading, rad.
    pub fn hitch_angle(&self) -> f64 {
        wrap_angle(self.cab_heading - self.trailer_heading)
    }

    /// The learner's inputs: `[goal angle, hitch angle]`, rad.
    pub fn inputs(&self) -> [f64; 2] {
        [self.goal_angle(), self.hitch_angle()]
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
        let limit = self.config.failure_angle_deg.to_radians();
        if self.trailer_rear().distance(self.goal) <= self.config.goal_radius_m {
            TrialOutcome::Success
        } else if self.goal_angle().abs() > limit || self.hitch_angle().abs() > limit {
            TrialOutcome::Failure
        } else if self.trial_tick >= self.config.max_trial_ticks {
            TrialOutcome::Timeout
        } else {
            TrialOutcome::Running
        }
    }

    /// Advances one tick with front-wheel angle `steering` (rad) and signed speed `speed`
    /// (m/s, negative backs up). Does nothing once the trial has ended.
    pub fn step(&mut self, steering: f64, speed: f64) -> TrialOutcome {
        if self.outcome.is_terminal() {
            return self.outcome;
        }
        let c = &self.config;
        let h = c.dt_s / c.substeps as f64;
        let tan_delta = steering.tan();
        for _ in 0..c.substeps {
            let dcab = speed / c.cab_wheelbase_m * tan_delta;
            let dtrailer =
                speed / c.trailer_length_m * (self.cab_heading - self.trailer_heading).sin();
            self.hitch += h * speed * heading(self.cab_heading);
            self.cab_heading += h * dcab;
            self.trailer_heading += h * dtrailer;
        }
        self.cab_heading = wrap_angle(self.cab_heading);
        self.trailer_heading = wrap_angle(self.trailer_heading);
        self.trial_tick += 1;
        self.outcome = self.judge();
        self.outcome
    }

    /// The world as a `trailer/state` sample (header left for the publisher).
    pub fn to_sample(&self) -> TrailerState {
        let rear = self.trailer_rear();
        TrailerState {
            trial: self.trial,
            trial_tick: self.trial_tick,
            outcome: self.outcome.code(),
            trailer_count: 1,
            goal_angle: self.goal_angle(),
            hitch_angles: [self.hitch_angle(), 0.0],
            cab: Pose2 {
                x: self.hitch.x,
                y: self.hitch.y,
                heading: self.cab_heading,
            },
            trailers: [
                Pose2 {
                    x: rear.x,
                    y: rear.y,
                    heading: self.trailer_heading,
                },
                Pose2::default(),
            ],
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
            assert!((w.hitch_angle() - h).abs() < 1e-9);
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
            w.hitch_angle().abs() > 89f64.to_radians() || w.goal_angle().abs() > 89f64.to_radians()
        );
    }

    #[test]
    fn hitch_angle_is_unstable_when_backing_and_stable_when_pulling() {
        let mut w = world();
        w.start_trial_at(0.0, 0.1);
        w.step(0.0, -0.2);
        assert!(w.hitch_angle() > 0.1, "backing amplifies the hitch angle");
        let mut w = world();
        w.start_trial_at(0.0, 0.1);
        w.step(0.0, 0.2);
        assert!(w.hitch_angle() < 0.1, "pulling straightens the rig");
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
            assert!(w.hitch_angle().abs() <= 15f64.to_radians() + 1e-9);
        }
        assert_eq!(w.trial(), 200);
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * core::f64::consts::PI) - core::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
    }
}
