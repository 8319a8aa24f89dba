//! The TurtleBot3 world's state stream (`turtlebot/state`), declared once, and what the
//! framework's generic roles see of it: the supervisor's view, and the DQN's task (the
//! ROBOTIS state vector as features).

use reflex_actuators::supervisor::WorldView;
use reflex_actuators::supervisor_node::{PROXIMITY_SECTOR_DEG, SupervisedState};
use reflex_learners::task::{EpisodicTask, FeatureOptions, FeatureTask};
use reflex_message::{Message, SampleHeader};
use reflex_runtime::actuation::Actuation;
use reflex_runtime::samples::{Pose2, TrialOutcome};
use reflex_runtime::topic::Topic;
use reflex_runtime::topics;
use reflex_runtime::world::{WorldState, plausible};

/// Most LiDAR beams a [`TurtleState`] carries (a full-resolution 1° scan).
pub const LIDAR_MAX_BEAMS: usize = 360;

/// Most cylinders a [`TurtleState`] carries.
pub const TURTLE_MAX_CYLINDERS: usize = 4;

/// A cylinder obstacle on the floor: centre and radius, m.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::Cylinder")]
pub struct Cylinder {
    /// Centre x, m.
    pub x: f64,
    /// Centre y, m.
    pub y: f64,
    /// Radius, m.
    pub radius: f64,
}

/// The TurtleBot3 world's state at one tick (stream `turtlebot/state`): the robot's
/// odometry, its LiDAR scan, the goal, the cylinders where they are now, and what the
/// last action earned. One tick is one 0.2 s agent step. Units: metres, radians, seconds.
///
/// A *trial* is one goal attempt. In training an episode holds several (the goal respawns
/// when reached, as in the ROBOTIS setup) and ends on a collision or the step limit; with
/// `goals_per_episode = 1` (how `reflex eval` runs) every episode is one trial.
#[derive(Debug, Clone, Copy, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::TurtleState")]
pub struct TurtleState {
    /// Common header.
    pub header: SampleHeader,
    /// Episode number, starting at 1.
    pub episode: u32,
    /// Agent steps taken in this episode (0 on its first tick).
    pub step: u32,
    /// Trial (goal attempt) number, starting at 1, counted over the run.
    pub trial: u32,
    /// A [`TrialOutcome`] code: non-zero on a trial's last tick (1 goal reached,
    /// 2 collision, 3 step limit).
    pub outcome: u32,
    /// 1 on the episode's last tick (a collision, the step limit, or the goal budget).
    pub episode_over: u32,
    /// Goals reached in this episode so far.
    pub goals: u32,
    /// The stage, 1 to 4.
    pub stage: u32,
    /// Beams in use in `ranges`, at most [`LIDAR_MAX_BEAMS`].
    pub beam_count: u32,
    /// Cylinders in use in `cylinders`, at most [`TURTLE_MAX_CYLINDERS`].
    pub cylinder_count: u32,
    /// Index of the nearest return in `ranges`.
    pub nearest_index: u32,
    /// The world's discrete actions (5 or 3); see [`TurtleState::action_yaw_rate`].
    pub action_count: u32,
    /// The outer actions' yaw rate, rad/s.
    pub max_angular_speed: f32,
    /// The forward speed every action asks for, m/s.
    pub linear_speed: f64,
    /// Robot pose: position, m, and heading, rad counter-clockwise from +x.
    pub pose: Pose2,
    /// Linear velocity applied over the last step, m/s.
    pub linear_velocity: f64,
    /// Angular velocity applied over the last step, rad/s, positive to the left.
    pub angular_velocity: f64,
    /// Goal position, m.
    pub goal: [f64; 2],
    /// Bearing of the goal from the heading, rad in (−π, π], positive to the left.
    pub goal_heading: f64,
    /// Distance to the goal, m.
    pub goal_distance: f64,
    /// The nearest return, m (`ranges[nearest_index]`).
    pub nearest_range: f64,
    /// The reward the last action earned (0 on an episode's first tick).
    pub reward: f64,
    /// The episode's cumulative reward so far.
    pub episode_return: f64,
    /// Simulated time since the episode started, s.
    pub sim_time: f64,
    /// Cylinders now; entries past `cylinder_count` are zero.
    #[message(len = "cylinder_count")]
    pub cylinders: [Cylinder; TURTLE_MAX_CYLINDERS],
    /// Shortest range the LiDAR reports, m.
    pub range_min: f32,
    /// Longest range the LiDAR reports (no return reads as this), m.
    pub range_max: f32,
    /// Angle of beam 0 from the heading, rad.
    pub angle_min: f32,
    /// Angle between consecutive beams, rad, counter-clockwise.
    pub angle_increment: f32,
    /// The scan, m: beam i points `angle_min + i * angle_increment` from the heading;
    /// entries past `beam_count` are zero.
    #[message(len = "beam_count")]
    pub ranges: [f32; LIDAR_MAX_BEAMS],
}

impl Default for TurtleState {
    fn default() -> Self {
        Self {
            header: SampleHeader::default(),
            episode: 0,
            step: 0,
            trial: 0,
            outcome: 0,
            episode_over: 0,
            goals: 0,
            stage: 0,
            beam_count: 0,
            cylinder_count: 0,
            nearest_index: 0,
            action_count: 0,
            max_angular_speed: 0.0,
            linear_speed: 0.0,
            pose: Pose2::default(),
            linear_velocity: 0.0,
            angular_velocity: 0.0,
            goal: [0.0; 2],
            goal_heading: 0.0,
            goal_distance: 0.0,
            nearest_range: 0.0,
            reward: 0.0,
            episode_return: 0.0,
            sim_time: 0.0,
            cylinders: [Cylinder::default(); TURTLE_MAX_CYLINDERS],
            range_min: 0.0,
            range_max: 0.0,
            angle_min: 0.0,
            angle_increment: 0.0,
            ranges: [0.0; LIDAR_MAX_BEAMS],
        }
    }
}

impl TurtleState {
    /// The yaw rate of discrete action `action` of `count`, rad/s: evenly spread from +`max`
    /// (action 0, the leftmost turn) to −`max`, ROBOTIS's order; for 5 actions at 1.5 rad/s
    /// +1.5, +0.75, 0, −0.75, −1.5. A learner sends it as the command's
    /// `angular_velocity`.
    pub fn action_yaw_rate(action: usize, count: usize, max: f64) -> f64 {
        if count < 2 {
            return 0.0;
        }
        max * (1.0 - 2.0 * action.min(count - 1) as f64 / (count - 1) as f64)
    }

    /// The beams in use.
    pub fn scan(&self) -> &[f32] {
        &self.ranges[..(self.beam_count as usize).min(LIDAR_MAX_BEAMS)]
    }

    /// The nearest return within ±`half_width` rad of the heading, m; `None` if no beam
    /// points there.
    pub fn nearest_ahead(&self, half_width: f64) -> Option<f64> {
        let mut nearest: Option<f64> = None;
        for (i, r) in self.scan().iter().enumerate() {
            let a = f64::from(self.angle_min) + i as f64 * f64::from(self.angle_increment);
            let a =
                (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            if a.abs() <= half_width {
                let r = f64::from(*r);
                nearest = Some(nearest.map_or(r, |n| n.min(r)));
            }
        }
        nearest
    }
}

/// TurtleBot3 simulation → learner, supervisor: odometry, scan and goal every tick.
pub const TURTLEBOT_STATE: Topic<TurtleState> =
    Topic::new(topics::control_stream("turtlebot/state", 1));

impl WorldState for TurtleState {
    const TOPIC: Topic<Self> = TURTLEBOT_STATE;
    type Command = TurtleCommand;

    fn check(&self) -> Result<(), String> {
        if TrialOutcome::from_code(self.outcome).is_none() {
            return Err(format!("outcome code {}", self.outcome));
        }
        let beams = self.beam_count as usize;
        if !(1..=LIDAR_MAX_BEAMS).contains(&beams) {
            return Err(format!("beam_count {beams} of at most {LIDAR_MAX_BEAMS}"));
        }
        if self.cylinder_count as usize > TURTLE_MAX_CYLINDERS {
            return Err(format!("cylinder_count {}", self.cylinder_count));
        }
        if self.nearest_index as usize >= beams {
            return Err(format!(
                "nearest_index {} of {beams} beams",
                self.nearest_index
            ));
        }
        if !(1..=5).contains(&self.action_count) {
            return Err(format!("action_count {}", self.action_count));
        }
        for (field, v) in [
            ("goal_heading", self.goal_heading),
            ("goal_distance", self.goal_distance),
            ("nearest_range", self.nearest_range),
            ("reward", self.reward),
            ("episode_return", self.episode_return),
            ("linear_speed", self.linear_speed),
            ("max_angular_speed", f64::from(self.max_angular_speed)),
            ("range_max", f64::from(self.range_max)),
        ] {
            plausible(field, v)?;
        }
        // A scan is what the learner's inputs are made of, scaled by range_max: every
        // return within [0, range_max], as a LiDAR driver clips them.
        let max = self.range_max;
        if max <= 0.0 {
            return Err(format!("range_max is {max}"));
        }
        let within = |r: f32| (0.0..=max).contains(&r);
        if let Some(i) = self.scan().iter().position(|r| !within(*r)) {
            return Err(format!(
                "ranges[{i}] is {} of range_max {max}",
                self.ranges[i]
            ));
        }
        if !within(self.nearest_range as f32) {
            return Err(format!(
                "nearest_range is {} of range_max {max}",
                self.nearest_range
            ));
        }
        Ok(())
    }
}

/// The TurtleBot3 burger's top speed, m/s: ROBOTIS's `BURGER_MAX_LIN_VEL`
/// (turtlebot3_teleop), the supervisor's default bound.
pub const BURGER_MAX_LIN_VEL: f64 = 0.22;

/// The burger's top yaw rate, rad/s: ROBOTIS's `BURGER_MAX_ANG_VEL` (turtlebot3_teleop).
pub const BURGER_MAX_ANG_VEL: f64 = 2.84;

/// The robot's velocity command for one step: a differential drive's two velocities, as
/// in ROS 2's `geometry_msgs/Twist` (`linear.x`, `angular.z`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message, Actuation)]
#[repr(C)]
#[message(type_name = "reflex::TurtleCommand")]
pub struct TurtleCommand {
    /// Common header; `tick` is the state tick this command answers.
    pub header: SampleHeader,
    /// Forward speed, m/s; negative backs up.
    #[control(unit = "m/s", limit = BURGER_MAX_LIN_VEL, drive)]
    pub linear_velocity: f64,
    /// Yaw rate, rad/s, positive to the left (counter-clockwise).
    #[control(unit = "rad/s", limit = BURGER_MAX_ANG_VEL)]
    pub angular_velocity: f64,
}

impl SupervisedState for TurtleState {
    fn view(&self) -> WorldView<'_> {
        WorldView {
            sensor_age_ms: None,
            hitch_angles: &[],
            nearest_obstacle_m: self.nearest_ahead(PROXIMITY_SECTOR_DEG.to_radians()),
        }
    }
}

impl EpisodicTask for TurtleState {
    fn step(&self) -> u32 {
        self.step
    }
    fn reward(&self) -> f64 {
        self.reward
    }
    fn episode_return(&self) -> f64 {
        self.episode_return
    }
    fn episode_over(&self) -> bool {
        self.episode_over != 0
    }
    /// Only a collision ends the value chain (ROBOTIS: a goal respawns and the step limit
    /// is a time-out, both bootstrapped).
    fn terminal(&self) -> bool {
        self.outcome == TrialOutcome::Failure.code()
    }
    fn actions(&self) -> usize {
        self.action_count as usize
    }
    /// The world's constant forward speed and the action's yaw rate.
    fn command(&self, action: usize) -> TurtleCommand {
        TurtleCommand {
            linear_velocity: self.linear_speed,
            angular_velocity: Self::action_yaw_rate(
                action,
                self.action_count as usize,
                f64::from(self.max_angular_speed),
            ),
            ..TurtleCommand::default()
        }
    }
}

/// The nearest return in each of `n` equal sectors of `scan`, sector `k` centred on
/// beam direction `k · 360°/n` (sector 0 straight ahead), each beam in the sector whose
/// centre is nearest it.
pub fn scan_sectors(scan: &[f32], n: usize, out: &mut Vec<f32>) {
    let (beams, n) = (scan.len(), n.clamp(1, scan.len().max(1)));
    let start = out.len();
    out.resize(start + n, f32::INFINITY);
    for (i, &r) in scan.iter().enumerate() {
        let k = ((2 * i * n + beams) / (2 * beams)) % n;
        out[start + k] = out[start + k].min(r);
    }
}

/// ROBOTIS's state vector: the scan, the goal's bearing and distance, and in stages 2–4
/// the nearest return's range and beam index (26 or 28 values with 24 beams). With
/// [`FeatureOptions::range_sectors`], the obstacle-avoidance paper's: the sectors' nearest
/// returns, the goal's bearing and distance (10 values with 8 sectors).
impl FeatureTask for TurtleState {
    fn feature_width(&self, o: FeatureOptions) -> usize {
        match o.range_sectors {
            Some(n) => n.clamp(1, self.scan().len().max(1)) + 2,
            None => self.scan().len() + 2 + if self.stage >= 2 { 2 } else { 0 },
        }
    }

    fn features(&self, o: FeatureOptions, out: &mut Vec<f32>) {
        let max = if o.normalize {
            self.range_max.max(1e-6)
        } else {
            1.0
        };
        let first = out.len();
        match o.range_sectors {
            Some(n) => scan_sectors(self.scan(), n, out),
            None => out.extend_from_slice(self.scan()),
        }
        for r in &mut out[first..] {
            *r /= max;
        }
        let pi = if o.normalize {
            std::f32::consts::PI
        } else {
            1.0
        };
        out.push(self.goal_heading as f32 / pi);
        out.push(self.goal_distance as f32 / max);
        if self.stage >= 2 && o.range_sectors.is_none() {
            out.push(self.nearest_range as f32 / max);
            let beams = if o.normalize {
                self.beam_count.max(1) as f32
            } else {
                1.0
            };
            out.push(self.nearest_index as f32 / beams);
        }
    }

    fn ranges(&self) -> &[f32] {
        self.scan()
    }

    fn range_scale(&self) -> f32 {
        self.range_max.max(1e-6)
    }

    fn goals(&self) -> u32 {
        self.goals
    }

    fn shape(&self) -> String {
        format!(
            "beams {}, stage {}, actions {}",
            self.beam_count, self.stage, self.action_count
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_learners::dqn_node::{fill_inputs, input_width};
    use reflex_message::ZeroCopySend;

    #[test]
    fn the_layout_and_type_name_are_fixed() {
        assert_eq!(
            core::mem::size_of::<TurtleState>(),
            32 + 48 + 8 + 24 + 16 + 16 + 16 + 32 + 96 + 16 + 1440
        );
        // SAFETY: reading the name is harmless.
        assert_eq!(
            unsafe { <TurtleState as ZeroCopySend>::type_name() },
            "reflex::TurtleState"
        );
    }

    #[test]
    fn a_scan_beyond_its_range_max_or_an_overflowing_number_is_refused() {
        let mut s = TurtleState {
            beam_count: 24,
            range_max: 3.5,
            nearest_range: 0.5,
            action_count: 5,
            ..TurtleState::default()
        };
        s.ranges[..24].fill(3.5);
        assert_eq!(s.check(), Ok(()));
        // What the fuzz target found: a finite 1e30 return made the DQN's Q-values NaN.
        let mut far = s;
        far.ranges[3] = 1e30;
        assert!(far.check().unwrap_err().contains("ranges[3]"));
        let mut negative = s;
        negative.ranges[0] = -0.1;
        assert!(negative.check().is_err());
        let mut huge = s;
        huge.reward = 1e300;
        assert!(huge.check().unwrap_err().contains("reward"));
        let mut no_max = s;
        no_max.range_max = 0.0;
        assert!(no_max.check().unwrap_err().contains("range_max"));
        let mut nearest = s;
        nearest.nearest_range = f64::NAN;
        assert!(nearest.check().unwrap_err().contains("nearest_range"));
        let mut beams = s;
        beams.beam_count = 361;
        assert!(beams.check().unwrap_err().contains("beam_count"));
    }

    #[test]
    fn a_command_beyond_the_burgers_limits_is_clamped_and_nan_is_stopped() {
        let c = TurtleCommand {
            linear_velocity: 5.0,
            angular_velocity: f64::NAN,
            ..TurtleCommand::default()
        }
        .within_limits();
        assert_eq!(c.linear_velocity, BURGER_MAX_LIN_VEL);
        assert_eq!(c.angular_velocity, 0.0);
    }

    #[test]
    fn observations_are_robotis_26_and_28_inputs() {
        let mut s = TurtleState {
            beam_count: 24,
            stage: 1,
            range_max: 3.5,
            goal_heading: std::f64::consts::FRAC_PI_2,
            goal_distance: 1.75,
            nearest_range: 0.35,
            nearest_index: 6,
            action_count: 5,
            max_angular_speed: 1.5,
            linear_speed: 0.15,
            ..TurtleState::default()
        };
        s.ranges[..24].fill(3.5);
        let plain = |normalize| FeatureOptions {
            normalize,
            range_deltas: false,
            range_sectors: None,
        };
        let mut x = Vec::new();
        fill_inputs(&s, plain(true), None, &mut x);
        assert_eq!(x.len(), 26);
        assert_eq!((x[0], x[24], x[25]), (1.0, 0.5, 0.5));
        s.stage = 2;
        fill_inputs(&s, plain(false), None, &mut x);
        assert_eq!(x.len(), 28);
        assert_eq!((x[26], x[27]), (0.35, 6.0));
        // Scan deltas: one more input per beam, zero at an episode's start.
        let with = FeatureOptions {
            normalize: true,
            range_deltas: true,
            range_sectors: None,
        };
        s.stage = 1;
        assert_eq!(input_width(&s, with), 50);
        fill_inputs(&s, with, None, &mut x);
        assert_eq!(x.len(), 50);
        assert!(x[26..].iter().all(|d| *d == 0.0));
        let mut before = vec![3.5f32; 24];
        before[0] = 1.75;
        fill_inputs(&s, with, Some(&before), &mut x);
        assert_eq!((x[26], x[27]), (0.5, 0.0));
        assert_eq!(s.command(0).angular_velocity, 1.5);
        assert_eq!(s.command(3).angular_velocity, -0.75);
        assert_eq!(s.command(2).linear_velocity, 0.15);
        // The obstacle-avoidance paper's state: 8 sectors, bearing, distance; no nearest
        // pair even in stage 2.
        let sectors = FeatureOptions {
            range_sectors: Some(8),
            ..plain(true)
        };
        s.stage = 2;
        s.ranges[..24].fill(3.5);
        s.ranges[23] = 0.7; // 15° right: sector 0, straight ahead
        s.ranges[2] = 1.4; // 30° left: sector 1
        fill_inputs(&s, sectors, None, &mut x);
        assert_eq!(x.len(), 10);
        let want = [0.2, 0.4, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5];
        assert!(
            x.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6),
            "{x:?}"
        );
    }

    #[test]
    fn sectors_split_the_circle_evenly_with_sector_0_ahead() {
        let scan: Vec<f32> = (0..360).map(|i| i as f32).collect();
        let mut out = Vec::new();
        scan_sectors(&scan, 8, &mut out);
        // Sector 0 spans −22°..22° (beams 338..359 and 0..22): its nearest is beam 0.
        assert_eq!(out[0], 0.0);
        // Sector 1 is centred on 45°: beams 23..67.
        assert_eq!(out[1], 23.0);
        assert_eq!(out[7], 293.0);
        let mut one = Vec::new();
        scan_sectors(&[3.0, 1.0, 2.0], 1, &mut one);
        assert_eq!(one, [1.0]);
    }
}
