//! Sample types: one `#[repr(C)]`, fixed-size `#[derive(Message)]` type per stream.
//!
//! Every sample starts with a [`SampleHeader`]. The `type_name`s are part of the wire
//! contract: other languages (the Python taps, `iox2`) match streams by these names and by
//! the field layout, so renaming a type or reordering its fields is a breaking change.

use reflex_message::Message;

pub use reflex_message::{SampleHeader, Stamped};

/// A planar pose: position in metres, heading in radians (counter-clockwise from +x).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::Pose2")]
pub struct Pose2 {
    /// x position, m.
    pub x: f64,
    /// y position, m.
    pub y: f64,
    /// Heading, rad.
    pub heading: f64,
}

/// How a trial stands, as carried in [`TrailerState::outcome`] and [`TrialResult::outcome`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u32)]
pub enum TrialOutcome {
    /// The trial is still going.
    Running = 0,
    /// The goal was reached.
    Success = 1,
    /// A failure condition was hit (for the trailer: an angle passed its limit).
    Failure = 2,
    /// The trial ran out of ticks.
    Timeout = 3,
}

impl TrialOutcome {
    /// Decodes the wire value; unknown values read as `None`.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Running),
            1 => Some(Self::Success),
            2 => Some(Self::Failure),
            3 => Some(Self::Timeout),
            _ => None,
        }
    }

    /// The wire value.
    pub fn code(self) -> u32 {
        self as u32
    }

    /// Whether the trial has ended.
    pub fn is_terminal(self) -> bool {
        self != Self::Running
    }

    /// The name used in `summary.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Running => "running",
            Self::Success => "success",
            Self::Failure => "failure",
            Self::Timeout => "timeout",
        }
    }
}

/// The trailer simulation's state at one tick (stream `trailer/state`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::TrailerState")]
pub struct TrailerState {
    /// Common header.
    pub header: SampleHeader,
    /// Trial number, starting at 1.
    pub trial: u32,
    /// Tick within the trial, starting at 0.
    pub trial_tick: u32,
    /// A [`TrialOutcome`] code; non-zero on the last tick of a trial.
    pub outcome: u32,
    /// Number of trailers (1, or 2 for the two-trailer case).
    pub trailer_count: u32,
    /// Angle from the (last) trailer's spine to the goal, rad, positive to the left.
    pub goal_angle: f64,
    /// Hitch angles, rad: `[cab–trailer 1, trailer 1–trailer 2]`; unused entries are 0.
    pub hitch_angles: [f64; 2],
    /// Cab pose: rear-axle midpoint (where the hitch sits) and heading.
    pub cab: Pose2,
    /// Trailer poses (rear bumper midpoint and heading); unused entries are zeroed.
    pub trailers: [Pose2; 2],
    /// Goal position, m.
    pub goal: [f64; 2],
}

/// The navigation world's state at one tick (stream `nav/state`): the robot, the target,
/// the nearest obstacle in the sensing cone, the paper's discrete state, and what the last
/// action earned. Units: mm and degrees, as in the navigation paper.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::NavState")]
pub struct NavState {
    /// Common header.
    pub header: SampleHeader,
    /// Episode number, starting at 1.
    pub episode: u32,
    /// Actions taken in this episode (0 on its first tick).
    pub step: u32,
    /// A [`TrialOutcome`] code; non-zero on the last tick of an episode.
    pub outcome: u32,
    /// The discrete state, 0..81.
    pub state: u32,
    /// The action applied to reach this tick (0 forward, 1 left, 2 right, 3 none: the
    /// safe command held the robot still); 3 on an episode's first tick.
    pub applied_action: u32,
    /// 1 when an obstacle is within the sensing cone (then `d_obs_mm`, `theta_obs_deg` hold).
    pub obstacle_seen: u32,
    /// Robot position x, mm.
    pub x_mm: f64,
    /// Robot position y, mm.
    pub y_mm: f64,
    /// Robot heading, degrees counter-clockwise from +x.
    pub heading_deg: f64,
    /// Target position, mm.
    pub target: [f64; 2],
    /// Distance to the target, mm.
    pub d_tar_mm: f64,
    /// Bearing of the target from the heading, degrees, positive to the left.
    pub theta_tar_deg: f64,
    /// Gap to the nearest obstacle in the cone, mm.
    pub d_obs_mm: f64,
    /// Bearing of that obstacle, degrees.
    pub theta_obs_deg: f64,
    /// The reward the last action earned (0 on an episode's first tick).
    pub reward: f64,
    /// The episode's cumulative reward so far.
    pub episode_return: f64,
}

/// A tabular learner's progress, once per episode (stream `learner/td`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::TdLearnerStatus")]
pub struct TdLearnerStatus {
    /// Common header.
    pub header: SampleHeader,
    /// Episodes finished.
    pub episodes: u32,
    /// Visited (non-zero) Q entries.
    pub q_entries: u32,
    /// ε now.
    pub epsilon: f64,
    /// The cumulative reward of the episode just finished.
    pub last_return: f64,
}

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
    /// +1.5, +0.75, 0, −0.75, −1.5. A learner sends it as the command's `steering`.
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

/// A DQN learner's progress, once per episode (stream `learner/dqn`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::DqnLearnerStatus")]
pub struct DqnLearnerStatus {
    /// Common header.
    pub header: SampleHeader,
    /// Episodes finished.
    pub episodes: u32,
    /// Transitions in the replay buffer.
    pub replay_len: u32,
    /// Gradient updates so far.
    pub updates: u64,
    /// ε now.
    pub epsilon: f64,
    /// Mean training loss over the episode (0 before training starts).
    pub loss: f64,
    /// Mean of max_a Q(s, a) over the episode's states.
    pub mean_max_q: f64,
    /// The cumulative reward of the episode just finished.
    pub last_return: f64,
    /// Steps in the episode just finished.
    pub steps: u32,
    /// Goals reached in it.
    pub goals: u32,
}

/// The learner's proposed command for one tick (stream `learner/command`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::SteeringCommand")]
pub struct SteeringCommand {
    /// Common header; `tick` is the state tick this command answers.
    pub header: SampleHeader,
    /// Front-wheel steering angle, rad, positive to the left.
    pub steering: f64,
    /// Normalized drive, -1 (full reverse) to +1 (full forward).
    pub throttle: f64,
}

/// The command approved by the safety supervisor (stream `actuator/command`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::ActuatorCommand")]
pub struct ActuatorCommand {
    /// Common header; `tick` is the state tick this command answers.
    pub header: SampleHeader,
    /// Approved steering angle, rad.
    pub steering: f64,
    /// Approved normalized drive, -1 to +1.
    pub throttle: f64,
    /// Bit set of the supervisor rules that changed this command (see `actuators`).
    pub interventions: u32,
    /// Reserved; always 0.
    pub reserved: u32,
}

/// What the actuator bridge applied to the simulated vehicle (stream `actuator/applied`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::AppliedActuation")]
pub struct AppliedActuation {
    /// Common header; `tick` is the state tick this actuation answers.
    pub header: SampleHeader,
    /// Steering angle at the wheels, rad.
    pub steering: f64,
    /// Signed longitudinal speed, m/s (negative is reverse).
    pub speed: f64,
}

/// One finished trial (stream `world/trials`), published by the world simulation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::TrialResult")]
pub struct TrialResult {
    /// Common header; `tick` is the trial's last tick.
    pub header: SampleHeader,
    /// Trial number, starting at 1.
    pub trial: u32,
    /// A terminal [`TrialOutcome`] code.
    pub outcome: u32,
    /// Ticks the trial lasted.
    pub ticks: u32,
    /// Successes so far, this trial included.
    pub successes: u32,
}

/// Lifecycle states a node reports in [`NodeStatus::state`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum LifecycleState {
    /// Ports are open; the node can take tick 0.
    Ready = 1,
    /// The node finished its work (the clock node: the trial or tick budget is spent).
    Done = 2,
    /// A learner wrote the hand-over checkpoint the launcher asked for.
    CheckpointWritten = 3,
    /// The supervisor switched learner authority; `ticks_processed` is the first tick
    /// decided under it.
    Authorized = 4,
    /// A heartbeat, about once a second while the node handles ticks, with its
    /// `ticks_processed` (what `reflex ps` shows).
    Running = 5,
}

/// A node's lifecycle report to the launcher (stream `graph/status`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::NodeStatus")]
pub struct NodeStatus {
    /// Common header.
    pub header: SampleHeader,
    /// Index of the node in the graph file.
    pub node_index: u32,
    /// A [`LifecycleState`] code.
    pub state: u32,
    /// Ticks the node has processed so far.
    pub ticks_processed: u64,
}

/// Commands the launcher sends in [`GraphControl::command`]. Every command after `Start`
/// implies the graph has started (the topic keeps only the last one for late joiners).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControlCommand {
    /// Every node is ready: the clock node may publish tick 0.
    Start = 1,
    /// Node `node_index`, incarnation `incarnation`: write your state to your hand-over
    /// checkpoint now and report [`LifecycleState::CheckpointWritten`].
    Checkpoint = 2,
    /// From the next tick on, the learner commands of node `node_index` that count are
    /// those of `incarnation`; the supervisor acknowledges with
    /// [`LifecycleState::Authorized`], and other incarnations of that node stand down.
    Authorize = 3,
    /// The run is ending: the nodes are about to be stopped, clock first. Watchdogs stop
    /// acting on the silence that follows.
    Stop = 4,
}

/// The launcher's commands to the graph (stream `graph/control`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::GraphControl")]
pub struct GraphControl {
    /// Common header.
    pub header: SampleHeader,
    /// A [`ControlCommand`] code.
    pub command: u32,
    /// The node the command is about (`Checkpoint`, `Authorize`).
    pub target_node: u32,
    /// The incarnation of that node the command is about.
    pub target_incarnation: u32,
    /// Reserved; always 0.
    pub reserved: u32,
}

/// The safety rules, as carried in [`SafetyEvent::rule`] and as bits of
/// [`ActuatorCommand::interventions`]. The codes and names are part of the wire contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum SafetyRule {
    /// A value was outside its range and was clamped.
    Clamp = 1 << 0,
    /// The learner's command was missing or stale; the last one was held or the safe
    /// command went out.
    StaleCommand = 1 << 1,
    /// A NaN or infinite value; the safe command went out.
    NonFinite = 1 << 2,
    /// The command changed faster than the rate limit allows and was limited.
    RateLimit = 1 << 3,
    /// The sensor data was stale; the safe command went out.
    StaleSensor = 1 << 4,
    /// A hitch angle beyond the jackknife limit: stop.
    Jackknife = 1 << 5,
    /// An obstacle nearer than the proximity limit: no forward motion.
    Proximity = 1 << 6,
    /// The e-stop is engaged: the safe command until it is released.
    EStop = 1 << 7,
    /// The actuator bridge had no command for too long and went to neutral on its own.
    Watchdog = 1 << 8,
}

impl SafetyRule {
    /// Every rule, in code order.
    pub const ALL: [SafetyRule; 9] = [
        Self::Clamp,
        Self::StaleCommand,
        Self::NonFinite,
        Self::RateLimit,
        Self::StaleSensor,
        Self::Jackknife,
        Self::Proximity,
        Self::EStop,
        Self::Watchdog,
    ];

    /// The wire code (one bit).
    pub fn code(self) -> u32 {
        self as u32
    }

    /// The rule for a code.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.code() == code)
    }

    /// The name in graph files, `summary.json` and logs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Clamp => "clamp",
            Self::StaleCommand => "stale_command",
            Self::NonFinite => "non_finite",
            Self::RateLimit => "rate_limit",
            Self::StaleSensor => "stale_sensor",
            Self::Jackknife => "jackknife",
            Self::Proximity => "proximity",
            Self::EStop => "estop",
            Self::Watchdog => "watchdog",
        }
    }
}

/// One intervention of the safety layer (stream `safety/events`): which rule changed which
/// command at which tick. Published by the safety supervisor, and by the actuator bridge
/// when its watchdog fires.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::SafetyEvent")]
pub struct SafetyEvent {
    /// Common header; `tick` is the tick of the command that was changed.
    pub header: SampleHeader,
    /// A [`SafetyRule`] code.
    pub rule: u32,
    /// 1 if there was a command to check (`before_*` hold it), 0 if it was missing.
    pub had_command: u32,
    /// The command as proposed: steering, rad.
    pub before_steering: f64,
    /// The command as proposed: throttle.
    pub before_throttle: f64,
    /// The command that went out: steering, rad.
    pub after_steering: f64,
    /// The command that went out: throttle.
    pub after_throttle: f64,
}

/// E-stop commands in [`EStop::engage`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EStopCommand {
    /// Release a latched e-stop.
    Release = 0,
    /// Engage the e-stop; it latches until released.
    Engage = 1,
}

/// An operator's e-stop (stream `safety/estop`). Engaging latches: the supervisor sends only
/// the safe command until a release arrives. The topic keeps the last message for late
/// subscribers, so a restarted supervisor comes back latched.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::EStop")]
pub struct EStop {
    /// Common header.
    pub header: SampleHeader,
    /// An [`EStopCommand`] code.
    pub engage: u32,
    /// Reserved; always 0.
    pub reserved: u32,
    /// Who or why, UTF-8, NUL-padded.
    pub reason: [u8; 32],
}

impl EStop {
    /// The reason as text (up to the first NUL).
    pub fn reason_text(&self) -> String {
        let end = self.reason.iter().position(|&b| b == 0).unwrap_or(32);
        String::from_utf8_lossy(&self.reason[..end]).into_owned()
    }

    /// Sets the reason, cut to 32 bytes at a character boundary.
    pub fn set_reason(&mut self, text: &str) {
        self.reason = [0; 32];
        let mut end = text.len().min(32);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.reason[..end].copy_from_slice(&text.as_bytes()[..end]);
    }
}

/// Most input dimensions a [`LearnerPartition`] carries.
pub const PARTITION_MAX_DIMS: usize = 3;
/// Most units per input dimension a [`LearnerPartition`] carries.
pub const PARTITION_MAX_UNITS: usize = 32;

/// A learner's input partition (stream `learner/partition`): for each input dimension, the
/// weights of its units, whose nearest-unit regions are the cells. Published when the
/// learner starts and after every trial, so a viewer can watch the partition organize.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::LearnerPartition")]
pub struct LearnerPartition {
    /// Common header; `tick` is the tick it was taken after.
    pub header: SampleHeader,
    /// Trials learned when it was taken.
    pub trial: u32,
    /// Input dimensions in use, at most [`PARTITION_MAX_DIMS`].
    pub dims: u32,
    /// Units in use per dimension, each at most [`PARTITION_MAX_UNITS`].
    pub units: [u32; PARTITION_MAX_DIMS],
    /// 1 when the partition is learned (self-organizing), 0 when fixed.
    pub learned: u32,
    /// Expected input range per dimension, lower bound (rad).
    pub min: [f64; PARTITION_MAX_DIMS],
    /// Expected input range per dimension, upper bound (rad).
    pub max: [f64; PARTITION_MAX_DIMS],
    /// Unit weights per dimension in unit order (rad); entries past `units[d]` are 0.
    pub weights: [[f64; PARTITION_MAX_UNITS]; PARTITION_MAX_DIMS],
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, size_of};
    use reflex_message::ZeroCopySend;

    #[test]
    fn layouts_are_fixed_and_padding_free() {
        // These sizes are part of the cross-language contract; a change here is breaking.
        assert_eq!(size_of::<SampleHeader>(), 32);
        assert_eq!(size_of::<TrailerState>(), 32 + 16 + 8 + 16 + 24 + 48 + 16);
        assert_eq!(size_of::<SteeringCommand>(), 48);
        assert_eq!(size_of::<ActuatorCommand>(), 56);
        assert_eq!(size_of::<AppliedActuation>(), 48);
        assert_eq!(size_of::<TrialResult>(), 48);
        assert_eq!(size_of::<NodeStatus>(), 48);
        assert_eq!(size_of::<GraphControl>(), 48);
        assert_eq!(size_of::<LearnerPartition>(), 32 + 24 + 48 + 768);
        assert_eq!(size_of::<SafetyEvent>(), 32 + 8 + 32);
        assert_eq!(size_of::<EStop>(), 32 + 8 + 32);
        assert_eq!(align_of::<TrailerState>(), 8);
        assert_eq!(
            size_of::<TurtleState>(),
            32 + 48 + 24 + 16 + 16 + 16 + 32 + 96 + 16 + 1440
        );
        assert_eq!(size_of::<DqnLearnerStatus>(), 32 + 8 + 8 + 32 + 8);
    }

    #[test]
    fn type_names_are_stable() {
        // SAFETY: `type_name` is only marked unsafe because a wrong name breaks cross-process
        // type checks; reading it is harmless.
        let names = unsafe {
            [
                <TrailerState as ZeroCopySend>::type_name(),
                <SteeringCommand as ZeroCopySend>::type_name(),
                <ActuatorCommand as ZeroCopySend>::type_name(),
                <AppliedActuation as ZeroCopySend>::type_name(),
                <TrialResult as ZeroCopySend>::type_name(),
                <NodeStatus as ZeroCopySend>::type_name(),
                <GraphControl as ZeroCopySend>::type_name(),
                <LearnerPartition as ZeroCopySend>::type_name(),
                <SafetyEvent as ZeroCopySend>::type_name(),
                <EStop as ZeroCopySend>::type_name(),
                <TurtleState as ZeroCopySend>::type_name(),
                <DqnLearnerStatus as ZeroCopySend>::type_name(),
            ]
        };
        assert_eq!(
            names,
            [
                "reflex::TrailerState",
                "reflex::SteeringCommand",
                "reflex::ActuatorCommand",
                "reflex::AppliedActuation",
                "reflex::TrialResult",
                "reflex::NodeStatus",
                "reflex::GraphControl",
                "reflex::LearnerPartition",
                "reflex::SafetyEvent",
                "reflex::EStop",
                "reflex::TurtleState",
                "reflex::DqnLearnerStatus"
            ]
        );
    }

    #[test]
    fn safety_rules_and_estop_reasons() {
        for r in SafetyRule::ALL {
            assert_eq!(SafetyRule::from_code(r.code()), Some(r));
            assert_eq!(r.code().count_ones(), 1);
        }
        assert_eq!(SafetyRule::from_code(3), None);
        let mut e = EStop::default();
        e.set_reason("operator: ålesund bench test, far too long to fit");
        assert!(e.reason_text().starts_with("operator: ålesund"));
        assert!(e.reason_text().len() <= 32);
    }

    #[test]
    fn outcome_codes_round_trip() {
        for o in [
            TrialOutcome::Running,
            TrialOutcome::Success,
            TrialOutcome::Failure,
            TrialOutcome::Timeout,
        ] {
            assert_eq!(TrialOutcome::from_code(o.code()), Some(o));
        }
        assert_eq!(TrialOutcome::from_code(99), None);
    }
}
