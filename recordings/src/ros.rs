//! Every stream's ROS 2 message type: its `ros2msg` definition and its CDR encoding.
//!
//! MCAP readers that know ROS 2 (Foxglove, Rerun's MCAP importer, `ros2 bag`) decode a
//! channel from its `ros2msg` schema text, so each sample type gets a message definition
//! here and a serde mirror that the `cdr` crate encodes (little-endian, with the 4-byte
//! encapsulation header ROS 2 uses). Every message starts with the sample header: the
//! sample's timestamp as `builtin_interfaces/Time`, its sequence number, its control tick
//! and its source node.

use serde::{Deserialize, Serialize};

use reflex_runtime::samples::{
    ActuatorCommand, AppliedActuation, Cylinder, DqnLearnerStatus, EStop, GraphControl,
    LIDAR_MAX_BEAMS, LearnerPartition, NavState, NodeStatus, PARTITION_MAX_DIMS,
    PARTITION_MAX_UNITS, Pose2, SafetyEvent, SampleHeader, Stamped, SteeringCommand,
    TURTLE_MAX_CYLINDERS, TdLearnerStatus, TrailerState, TrialResult, TurtleState,
};

/// Why a message could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
#[error("CDR {what} of {schema}: {reason}")]
pub struct CdrError {
    /// `encoding` or `decoding`.
    pub what: &'static str,
    /// The schema name.
    pub schema: &'static str,
    /// The codec's message.
    pub reason: String,
}

/// A sample type with a ROS 2 message type.
pub trait RosMessage: Stamped {
    /// The ROS 2 type name, e.g. `reflex_msgs/msg/TrailerState`.
    const SCHEMA_NAME: &'static str;
    /// The `ros2msg` definition, dependencies appended after `=====` separators.
    const DEFINITION: &'static str;
    /// The serde mirror the CDR codec writes.
    type Ros: Serialize + for<'de> Deserialize<'de>;
    /// The mirror of `self`.
    fn to_ros(&self) -> Self::Ros;
    /// The sample back from its mirror (for replay).
    fn from_ros(ros: &Self::Ros) -> Self;
    /// Further channels each sample is also written to, in standard ROS 2 types.
    const DERIVED: &'static [DerivedChannel<Self>] = &[];
    /// The sample as a [`RecordedSample`].
    fn recorded(&self) -> RecordedSample;

    /// CDR (little-endian, encapsulated) bytes of `self`.
    fn to_cdr(&self) -> Result<Vec<u8>, CdrError> {
        cdr::serialize::<_, _, cdr::CdrLe>(&self.to_ros(), cdr::Infinite).map_err(|e| CdrError {
            what: "encoding",
            schema: Self::SCHEMA_NAME,
            reason: e.to_string(),
        })
    }

    /// Decodes CDR bytes written by [`RosMessage::to_cdr`] (or any ROS 2 writer).
    fn from_cdr(bytes: &[u8]) -> Result<Self, CdrError> {
        let ros: Self::Ros = cdr::deserialize(bytes).map_err(|e| CdrError {
            what: "decoding",
            schema: Self::SCHEMA_NAME,
            reason: e.to_string(),
        })?;
        Ok(Self::from_ros(&ros))
    }
}

macro_rules! time_msg {
    () => {
        "================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"
    };
}

macro_rules! pose_msg {
    () => {
        "================================================================================
MSG: reflex_msgs/Pose2
# Planar pose: metres, heading in radians counter-clockwise from +x.
float64 x
float64 y
float64 heading
"
    };
}

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RosTime {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

/// The sample header as every message carries it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RosHeader {
    /// Sample timestamp (`CLOCK_MONOTONIC`).
    pub stamp: RosTime,
    /// Publisher's sequence number.
    pub sequence: u64,
    /// Control tick.
    pub tick: u64,
    /// Publishing node's index.
    pub source_node: u32,
    /// Publishing process's incarnation.
    pub incarnation: u32,
}

impl RosHeader {
    fn of(h: &SampleHeader) -> Self {
        Self {
            stamp: RosTime {
                sec: (h.timestamp_ns / 1_000_000_000).min(i32::MAX as u64) as i32,
                nanosec: (h.timestamp_ns % 1_000_000_000) as u32,
            },
            sequence: h.sequence,
            tick: h.tick,
            source_node: h.source_node,
            incarnation: h.incarnation,
        }
    }

    fn to_sample(self) -> SampleHeader {
        SampleHeader {
            sequence: self.sequence,
            tick: self.tick,
            timestamp_ns: self.stamp.sec.max(0) as u64 * 1_000_000_000 + self.stamp.nanosec as u64,
            source_node: self.source_node,
            incarnation: self.incarnation,
        }
    }
}

macro_rules! header_fields {
    () => {
        "# The sample header every reflex message starts with.
# stamp: CLOCK_MONOTONIC time at publication. sequence: the publisher's sample number.
# tick: the control tick. source_node: the publishing node's index in the graph file.
# incarnation: the publishing process's incarnation (0, then +1 per restart or hot-swap).
builtin_interfaces/Time stamp
uint64 sequence
uint64 tick
uint32 source_node
uint32 incarnation
"
    };
}

/// A message definition: the header as a nested `reflex_msgs/SampleHeader` (so no field of
/// the body can clash with one of the header's), the body, then the dependencies.
macro_rules! definition {
    ($body:expr $(, $dep:expr)*) => {
        concat!(
            "reflex_msgs/SampleHeader header\n",
            $body,
            "================================================================================
MSG: reflex_msgs/SampleHeader
",
            header_fields!(),
            time_msg!()
            $(, $dep)*
        )
    };
}

/// `reflex_msgs/Pose2`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RosPose2 {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Heading, rad.
    pub heading: f64,
}

impl From<&Pose2> for RosPose2 {
    fn from(p: &Pose2) -> Self {
        Self {
            x: p.x,
            y: p.y,
            heading: p.heading,
        }
    }
}

impl From<&RosPose2> for Pose2 {
    fn from(p: &RosPose2) -> Self {
        Pose2 {
            x: p.x,
            y: p.y,
            heading: p.heading,
        }
    }
}

/// `reflex_msgs/msg/TrailerState`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosTrailerState {
    pub header: RosHeader,
    pub trial: u32,
    pub trial_tick: u32,
    pub outcome: u32,
    pub trailer_count: u32,
    pub goal_angle: f64,
    pub hitch_angles: [f64; 2],
    pub cab: RosPose2,
    pub trailers: [RosPose2; 2],
    pub goal: [f64; 2],
}

impl RosMessage for TrailerState {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/TrailerState";
    const DEFINITION: &'static str = definition!(
        "# The rig: the world's state once per tick. Angles in radians.
uint32 trial
uint32 trial_tick
# 0 running, 1 success, 2 failure, 3 timeout
uint32 outcome
uint32 trailer_count
float64 goal_angle
float64[2] hitch_angles
# Cab pose at its rear axle (the first hitch); trailers at their rear ends.
reflex_msgs/Pose2 cab
reflex_msgs/Pose2[2] trailers
float64[2] goal
",
        pose_msg!()
    );
    type Ros = RosTrailerState;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::TrailerState(*self)
    }
    fn to_ros(&self) -> RosTrailerState {
        RosTrailerState {
            header: RosHeader::of(&self.header),
            trial: self.trial,
            trial_tick: self.trial_tick,
            outcome: self.outcome,
            trailer_count: self.trailer_count,
            goal_angle: self.goal_angle,
            hitch_angles: self.hitch_angles,
            cab: (&self.cab).into(),
            trailers: [(&self.trailers[0]).into(), (&self.trailers[1]).into()],
            goal: self.goal,
        }
    }
    fn from_ros(r: &RosTrailerState) -> Self {
        TrailerState {
            header: r.header.to_sample(),
            trial: r.trial,
            trial_tick: r.trial_tick,
            outcome: r.outcome,
            trailer_count: r.trailer_count,
            goal_angle: r.goal_angle,
            hitch_angles: r.hitch_angles,
            cab: (&r.cab).into(),
            trailers: [(&r.trailers[0]).into(), (&r.trailers[1]).into()],
            goal: r.goal,
        }
    }
}

/// `reflex_msgs/msg/NavState`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosNavState {
    pub header: RosHeader,
    pub episode: u32,
    pub step: u32,
    pub outcome: u32,
    pub state: u32,
    pub applied_action: u32,
    pub obstacle_seen: u32,
    pub x_mm: f64,
    pub y_mm: f64,
    pub heading_deg: f64,
    pub target: [f64; 2],
    pub d_tar_mm: f64,
    pub theta_tar_deg: f64,
    pub d_obs_mm: f64,
    pub theta_obs_deg: f64,
    pub reward: f64,
    pub episode_return: f64,
}

impl RosMessage for NavState {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/NavState";
    const DEFINITION: &'static str = definition!(
        "# The navigation world once per tick (one tick, one action). mm and degrees.
uint32 episode
uint32 step
# 0 running, 1 goal, 2 collision, 3 step limit
uint32 outcome
# The paper's discrete state, 0..81
uint32 state
# The action that led here: 0 forward, 1 left, 2 right, 3 held still
uint32 applied_action
# 1 when an obstacle is in the sensing cone (d_obs_mm, theta_obs_deg valid)
uint32 obstacle_seen
float64 x_mm
float64 y_mm
float64 heading_deg
float64[2] target
float64 d_tar_mm
float64 theta_tar_deg
float64 d_obs_mm
float64 theta_obs_deg
float64 reward
float64 episode_return
"
    );
    type Ros = RosNavState;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::NavState(*self)
    }
    fn to_ros(&self) -> RosNavState {
        RosNavState {
            header: RosHeader::of(&self.header),
            episode: self.episode,
            step: self.step,
            outcome: self.outcome,
            state: self.state,
            applied_action: self.applied_action,
            obstacle_seen: self.obstacle_seen,
            x_mm: self.x_mm,
            y_mm: self.y_mm,
            heading_deg: self.heading_deg,
            target: self.target,
            d_tar_mm: self.d_tar_mm,
            theta_tar_deg: self.theta_tar_deg,
            d_obs_mm: self.d_obs_mm,
            theta_obs_deg: self.theta_obs_deg,
            reward: self.reward,
            episode_return: self.episode_return,
        }
    }
    fn from_ros(r: &RosNavState) -> Self {
        NavState {
            header: r.header.to_sample(),
            episode: r.episode,
            step: r.step,
            outcome: r.outcome,
            state: r.state,
            applied_action: r.applied_action,
            obstacle_seen: r.obstacle_seen,
            x_mm: r.x_mm,
            y_mm: r.y_mm,
            heading_deg: r.heading_deg,
            target: r.target,
            d_tar_mm: r.d_tar_mm,
            theta_tar_deg: r.theta_tar_deg,
            d_obs_mm: r.d_obs_mm,
            theta_obs_deg: r.theta_obs_deg,
            reward: r.reward,
            episode_return: r.episode_return,
        }
    }
}

/// `reflex_msgs/Cylinder`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosCylinder {
    pub x: f64,
    pub y: f64,
    pub radius: f64,
}

/// `reflex_msgs/msg/TurtleState`: the whole sample, lossless (replay reads it back). The
/// recorder also writes each one as `sensor_msgs/msg/LaserScan` on `/turtlebot/scan` and
/// `nav_msgs/msg/Odometry` on `/turtlebot/odom` ([`TurtleState::DERIVED`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosTurtleState {
    pub header: RosHeader,
    pub episode: u32,
    pub step: u32,
    pub trial: u32,
    pub outcome: u32,
    pub episode_over: u32,
    pub goals: u32,
    pub stage: u32,
    pub nearest_index: u32,
    pub action_count: u32,
    pub max_angular_speed: f32,
    pub pose: RosPose2,
    pub linear_velocity: f64,
    pub angular_velocity: f64,
    pub goal: [f64; 2],
    pub goal_heading: f64,
    pub goal_distance: f64,
    pub nearest_range: f64,
    pub reward: f64,
    pub episode_return: f64,
    pub sim_time: f64,
    pub cylinders: Vec<RosCylinder>,
    pub range_min: f32,
    pub range_max: f32,
    pub angle_min: f32,
    pub angle_increment: f32,
    pub ranges: Vec<f32>,
}

impl RosMessage for TurtleState {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/TurtleState";
    const DEFINITION: &'static str = definition!(
        "# The TurtleBot3 world once per 0.2 s agent step. Metres, radians, seconds.
uint32 episode
uint32 step
# The goal attempt this tick belongs to (the one that ended, when outcome != 0)
uint32 trial
# 0 running, 1 goal reached, 2 collision, 3 step limit
uint32 outcome
# 1 on the episode's last tick
uint32 episode_over
uint32 goals
uint32 stage
uint32 nearest_index
uint32 action_count
float32 max_angular_speed
reflex_msgs/Pose2 pose
float64 linear_velocity
float64 angular_velocity
float64[2] goal
float64 goal_heading
float64 goal_distance
float64 nearest_range
float64 reward
float64 episode_return
float64 sim_time
# The cylinders where they are now
reflex_msgs/Cylinder[<=4] cylinders
float32 range_min
float32 range_max
float32 angle_min
float32 angle_increment
# The scan, m: beam i points angle_min + i * angle_increment from the heading
float32[<=360] ranges
",
        pose_msg!(),
        "================================================================================
MSG: reflex_msgs/Cylinder
# A cylinder obstacle: centre and radius, m.
float64 x
float64 y
float64 radius
"
    );
    const DERIVED: &'static [DerivedChannel<Self>] = &[
        DerivedChannel {
            topic: "turtlebot/scan",
            schema_name: "sensor_msgs/msg/LaserScan",
            definition: LASER_SCAN_DEFINITION,
            encode: laser_scan_cdr,
        },
        DerivedChannel {
            topic: "turtlebot/odom",
            schema_name: "nav_msgs/msg/Odometry",
            definition: ODOMETRY_DEFINITION,
            encode: odometry_cdr,
        },
    ];
    type Ros = RosTurtleState;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::TurtleState(Box::new(*self))
    }
    fn to_ros(&self) -> RosTurtleState {
        RosTurtleState {
            header: RosHeader::of(&self.header),
            episode: self.episode,
            step: self.step,
            trial: self.trial,
            outcome: self.outcome,
            episode_over: self.episode_over,
            goals: self.goals,
            stage: self.stage,
            nearest_index: self.nearest_index,
            action_count: self.action_count,
            max_angular_speed: self.max_angular_speed,
            pose: (&self.pose).into(),
            linear_velocity: self.linear_velocity,
            angular_velocity: self.angular_velocity,
            goal: self.goal,
            goal_heading: self.goal_heading,
            goal_distance: self.goal_distance,
            nearest_range: self.nearest_range,
            reward: self.reward,
            episode_return: self.episode_return,
            sim_time: self.sim_time,
            cylinders: self.cylinders[..(self.cylinder_count as usize).min(TURTLE_MAX_CYLINDERS)]
                .iter()
                .map(|c| RosCylinder {
                    x: c.x,
                    y: c.y,
                    radius: c.radius,
                })
                .collect(),
            range_min: self.range_min,
            range_max: self.range_max,
            angle_min: self.angle_min,
            angle_increment: self.angle_increment,
            ranges: self.scan().to_vec(),
        }
    }
    fn from_ros(r: &RosTurtleState) -> Self {
        let mut s = TurtleState {
            header: r.header.to_sample(),
            episode: r.episode,
            step: r.step,
            trial: r.trial,
            outcome: r.outcome,
            episode_over: r.episode_over,
            goals: r.goals,
            stage: r.stage,
            beam_count: r.ranges.len().min(LIDAR_MAX_BEAMS) as u32,
            cylinder_count: r.cylinders.len().min(TURTLE_MAX_CYLINDERS) as u32,
            nearest_index: r.nearest_index,
            action_count: r.action_count,
            max_angular_speed: r.max_angular_speed,
            pose: Pose2 {
                x: r.pose.x,
                y: r.pose.y,
                heading: r.pose.heading,
            },
            linear_velocity: r.linear_velocity,
            angular_velocity: r.angular_velocity,
            goal: r.goal,
            goal_heading: r.goal_heading,
            goal_distance: r.goal_distance,
            nearest_range: r.nearest_range,
            reward: r.reward,
            episode_return: r.episode_return,
            sim_time: r.sim_time,
            range_min: r.range_min,
            range_max: r.range_max,
            angle_min: r.angle_min,
            angle_increment: r.angle_increment,
            ..TurtleState::default()
        };
        for (slot, c) in s.cylinders.iter_mut().zip(&r.cylinders) {
            *slot = Cylinder {
                x: c.x,
                y: c.y,
                radius: c.radius,
            };
        }
        for (slot, v) in s.ranges.iter_mut().zip(&r.ranges) {
            *slot = *v;
        }
        s
    }
}

/// A further MCAP channel a stream is also written to, in a standard ROS 2 type that
/// tools display without reflex's schemas (LaserScan, Odometry).
pub struct DerivedChannel<T> {
    /// The channel's topic, without the leading `/`.
    pub topic: &'static str,
    /// The ROS 2 type name.
    pub schema_name: &'static str,
    /// Its `ros2msg` definition.
    pub definition: &'static str,
    /// The sample in that type, CDR-encoded.
    pub encode: fn(&T) -> Result<Vec<u8>, CdrError>,
}

macro_rules! std_header_msg {
    () => {
        "================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
"
    };
}

/// `sensor_msgs/msg/LaserScan`, with its dependencies.
pub const LASER_SCAN_DEFINITION: &str = concat!(
    "std_msgs/Header header
float32 angle_min
float32 angle_max
float32 angle_increment
float32 time_increment
float32 scan_time
float32 range_min
float32 range_max
float32[] ranges
float32[] intensities
",
    std_header_msg!(),
    time_msg!()
);

/// `nav_msgs/msg/Odometry`, with its dependencies.
pub const ODOMETRY_DEFINITION: &str = concat!(
    "std_msgs/Header header
string child_frame_id
geometry_msgs/PoseWithCovariance pose
geometry_msgs/TwistWithCovariance twist
",
    std_header_msg!(),
    time_msg!(),
    "================================================================================
MSG: geometry_msgs/PoseWithCovariance
geometry_msgs/Pose pose
float64[36] covariance
================================================================================
MSG: geometry_msgs/Pose
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
================================================================================
MSG: geometry_msgs/TwistWithCovariance
geometry_msgs/Twist twist
float64[36] covariance
================================================================================
MSG: geometry_msgs/Twist
geometry_msgs/Vector3 linear
geometry_msgs/Vector3 angular
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"
);

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosStdHeader {
    pub stamp: RosTime,
    pub frame_id: String,
}

impl RosStdHeader {
    fn of(h: &SampleHeader, frame: &str) -> Self {
        Self {
            stamp: RosHeader::of(h).stamp,
            frame_id: frame.into(),
        }
    }
}

/// `sensor_msgs/msg/LaserScan`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosLaserScan {
    pub header: RosStdHeader,
    pub angle_min: f32,
    pub angle_max: f32,
    pub angle_increment: f32,
    pub time_increment: f32,
    pub scan_time: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: Vec<f32>,
    pub intensities: Vec<f32>,
}

/// A fixed `float64[36]` covariance: serde's arrays stop at 32, and CDR writes a fixed
/// array as its elements in order, which two consecutive arrays reproduce byte for byte.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosCovariance36 {
    pub head: [f64; 32],
    pub tail: [f64; 4],
}

/// `nav_msgs/msg/Odometry`, flattened to the wire order of its nested messages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosOdometry {
    pub header: RosStdHeader,
    pub child_frame_id: String,
    /// pose.pose.position (x, y, z).
    pub position: [f64; 3],
    /// pose.pose.orientation (x, y, z, w).
    pub orientation: [f64; 4],
    pub pose_covariance: RosCovariance36,
    /// twist.twist.linear (x, y, z).
    pub linear: [f64; 3],
    /// twist.twist.angular (x, y, z).
    pub angular: [f64; 3],
    pub twist_covariance: RosCovariance36,
}

fn encode_cdr<T: Serialize>(schema: &'static str, v: &T) -> Result<Vec<u8>, CdrError> {
    cdr::serialize::<_, _, cdr::CdrLe>(v, cdr::Infinite).map_err(|e| CdrError {
        what: "encoding",
        schema,
        reason: e.to_string(),
    })
}

/// The scan of a `turtlebot/state` sample as a LaserScan in frame `base_scan`.
pub fn laser_scan(s: &TurtleState) -> RosLaserScan {
    let n = s.scan().len();
    RosLaserScan {
        header: RosStdHeader::of(&s.header, "base_scan"),
        angle_min: s.angle_min,
        angle_max: s.angle_min + s.angle_increment * n.saturating_sub(1) as f32,
        angle_increment: s.angle_increment,
        time_increment: 0.0,
        scan_time: 0.2,
        range_min: s.range_min,
        range_max: s.range_max,
        ranges: s.scan().to_vec(),
        intensities: Vec::new(),
    }
}

fn laser_scan_cdr(s: &TurtleState) -> Result<Vec<u8>, CdrError> {
    encode_cdr("sensor_msgs/msg/LaserScan", &laser_scan(s))
}

/// The pose and velocities of a `turtlebot/state` sample as Odometry, `odom` →
/// `base_footprint`. The simulation's pose is exact: zero covariance.
pub fn odometry(s: &TurtleState) -> RosOdometry {
    let (sin, cos) = (s.pose.heading / 2.0).sin_cos();
    let zero = RosCovariance36 {
        head: [0.0; 32],
        tail: [0.0; 4],
    };
    RosOdometry {
        header: RosStdHeader::of(&s.header, "odom"),
        child_frame_id: "base_footprint".into(),
        position: [s.pose.x, s.pose.y, 0.0],
        orientation: [0.0, 0.0, sin, cos],
        pose_covariance: zero,
        linear: [s.linear_velocity, 0.0, 0.0],
        angular: [0.0, 0.0, s.angular_velocity],
        twist_covariance: zero,
    }
}

fn odometry_cdr(s: &TurtleState) -> Result<Vec<u8>, CdrError> {
    encode_cdr("nav_msgs/msg/Odometry", &odometry(s))
}

/// `reflex_msgs/msg/DqnLearnerStatus`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosDqnLearnerStatus {
    pub header: RosHeader,
    pub episodes: u32,
    pub replay_len: u32,
    pub updates: u64,
    pub epsilon: f64,
    pub loss: f64,
    pub mean_max_q: f64,
    pub last_return: f64,
    pub steps: u32,
    pub goals: u32,
}

impl RosMessage for DqnLearnerStatus {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/DqnLearnerStatus";
    const DEFINITION: &'static str = definition!(
        "# A DQN learner once per episode.
uint32 episodes
uint32 replay_len
uint64 updates
float64 epsilon
# Mean squared TD error over the episode's updates
float64 loss
# Mean of max_a Q(s, a) over the episode's states
float64 mean_max_q
float64 last_return
uint32 steps
uint32 goals
"
    );
    type Ros = RosDqnLearnerStatus;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::DqnLearnerStatus(*self)
    }
    fn to_ros(&self) -> RosDqnLearnerStatus {
        RosDqnLearnerStatus {
            header: RosHeader::of(&self.header),
            episodes: self.episodes,
            replay_len: self.replay_len,
            updates: self.updates,
            epsilon: self.epsilon,
            loss: self.loss,
            mean_max_q: self.mean_max_q,
            last_return: self.last_return,
            steps: self.steps,
            goals: self.goals,
        }
    }
    fn from_ros(r: &RosDqnLearnerStatus) -> Self {
        DqnLearnerStatus {
            header: r.header.to_sample(),
            episodes: r.episodes,
            replay_len: r.replay_len,
            updates: r.updates,
            epsilon: r.epsilon,
            loss: r.loss,
            mean_max_q: r.mean_max_q,
            last_return: r.last_return,
            steps: r.steps,
            goals: r.goals,
        }
    }
}

/// `reflex_msgs/msg/TdLearnerStatus`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosTdLearnerStatus {
    pub header: RosHeader,
    pub episodes: u32,
    pub q_entries: u32,
    pub epsilon: f64,
    pub last_return: f64,
}

impl RosMessage for TdLearnerStatus {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/TdLearnerStatus";
    const DEFINITION: &'static str = definition!(
        "# A tabular learner after an episode.
uint32 episodes
uint32 q_entries
float64 epsilon
float64 last_return
"
    );
    type Ros = RosTdLearnerStatus;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::TdLearnerStatus(*self)
    }
    fn to_ros(&self) -> RosTdLearnerStatus {
        RosTdLearnerStatus {
            header: RosHeader::of(&self.header),
            episodes: self.episodes,
            q_entries: self.q_entries,
            epsilon: self.epsilon,
            last_return: self.last_return,
        }
    }
    fn from_ros(r: &RosTdLearnerStatus) -> Self {
        TdLearnerStatus {
            header: r.header.to_sample(),
            episodes: r.episodes,
            q_entries: r.q_entries,
            epsilon: r.epsilon,
            last_return: r.last_return,
        }
    }
}

/// `reflex_msgs/msg/SteeringCommand`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosSteeringCommand {
    pub header: RosHeader,
    pub steering: f64,
    pub throttle: f64,
}

impl RosMessage for SteeringCommand {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/SteeringCommand";
    const DEFINITION: &'static str = definition!(
        "# The learner's proposal. Steering in radians, positive left; throttle in [-1, 1].
# header.incarnation tells the processes of one learner node apart during a hot-swap.
float64 steering
float64 throttle
"
    );
    type Ros = RosSteeringCommand;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::SteeringCommand(*self)
    }
    fn to_ros(&self) -> RosSteeringCommand {
        RosSteeringCommand {
            header: RosHeader::of(&self.header),
            steering: self.steering,
            throttle: self.throttle,
        }
    }
    fn from_ros(r: &RosSteeringCommand) -> Self {
        SteeringCommand {
            header: r.header.to_sample(),
            steering: r.steering,
            throttle: r.throttle,
        }
    }
}

/// `reflex_msgs/msg/ActuatorCommand`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosActuatorCommand {
    pub header: RosHeader,
    pub steering: f64,
    pub throttle: f64,
    pub interventions: u32,
}

impl RosMessage for ActuatorCommand {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/ActuatorCommand";
    const DEFINITION: &'static str = definition!(
        "# The safety supervisor's approved command.
float64 steering
float64 throttle
# Bits: 1 clamped, 2 stale or missing command, 4 non-finite command.
uint32 interventions
"
    );
    type Ros = RosActuatorCommand;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::ActuatorCommand(*self)
    }
    fn to_ros(&self) -> RosActuatorCommand {
        RosActuatorCommand {
            header: RosHeader::of(&self.header),
            steering: self.steering,
            throttle: self.throttle,
            interventions: self.interventions,
        }
    }
    fn from_ros(r: &RosActuatorCommand) -> Self {
        ActuatorCommand {
            header: r.header.to_sample(),
            steering: r.steering,
            throttle: r.throttle,
            interventions: r.interventions,
            reserved: 0,
        }
    }
}

/// `reflex_msgs/msg/AppliedActuation`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosAppliedActuation {
    pub header: RosHeader,
    pub steering: f64,
    pub speed: f64,
}

impl RosMessage for AppliedActuation {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/AppliedActuation";
    const DEFINITION: &'static str = definition!(
        "# What the actuators did: wheel angle in radians, signed speed in m/s.
float64 steering
float64 speed
"
    );
    type Ros = RosAppliedActuation;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::AppliedActuation(*self)
    }
    fn to_ros(&self) -> RosAppliedActuation {
        RosAppliedActuation {
            header: RosHeader::of(&self.header),
            steering: self.steering,
            speed: self.speed,
        }
    }
    fn from_ros(r: &RosAppliedActuation) -> Self {
        AppliedActuation {
            header: r.header.to_sample(),
            steering: r.steering,
            speed: r.speed,
        }
    }
}

/// `reflex_msgs/msg/TrialResult`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosTrialResult {
    pub header: RosHeader,
    pub trial: u32,
    pub outcome: u32,
    pub ticks: u32,
    pub successes: u32,
}

impl RosMessage for TrialResult {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/TrialResult";
    const DEFINITION: &'static str = definition!(
        "# One finished trial. outcome: 1 success, 2 failure, 3 timeout.
uint32 trial
uint32 outcome
uint32 ticks
uint32 successes
"
    );
    type Ros = RosTrialResult;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::TrialResult(*self)
    }
    fn to_ros(&self) -> RosTrialResult {
        RosTrialResult {
            header: RosHeader::of(&self.header),
            trial: self.trial,
            outcome: self.outcome,
            ticks: self.ticks,
            successes: self.successes,
        }
    }
    fn from_ros(r: &RosTrialResult) -> Self {
        TrialResult {
            header: r.header.to_sample(),
            trial: r.trial,
            outcome: r.outcome,
            ticks: r.ticks,
            successes: r.successes,
        }
    }
}

/// `reflex_msgs/msg/NodeStatus`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosNodeStatus {
    pub header: RosHeader,
    pub node_index: u32,
    pub state: u32,
    pub ticks_processed: u64,
}

impl RosMessage for NodeStatus {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/NodeStatus";
    const DEFINITION: &'static str = definition!(
        "# A node's lifecycle report to the launcher.
uint32 node_index
uint32 state
uint64 ticks_processed
"
    );
    type Ros = RosNodeStatus;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::NodeStatus(*self)
    }
    fn to_ros(&self) -> RosNodeStatus {
        RosNodeStatus {
            header: RosHeader::of(&self.header),
            node_index: self.node_index,
            state: self.state,
            ticks_processed: self.ticks_processed,
        }
    }
    fn from_ros(r: &RosNodeStatus) -> Self {
        NodeStatus {
            header: r.header.to_sample(),
            node_index: r.node_index,
            state: r.state,
            ticks_processed: r.ticks_processed,
        }
    }
}

/// `reflex_msgs/msg/GraphControl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosGraphControl {
    pub header: RosHeader,
    pub command: u32,
    pub target_node: u32,
    pub target_incarnation: u32,
}

impl RosMessage for GraphControl {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/GraphControl";
    const DEFINITION: &'static str = definition!(
        "# The launcher's command to the graph. 1: start; 2: checkpoint (target_node,
# target_incarnation); 3: authorize learner incarnation target_incarnation of node
# target_node; 4: stop.
uint32 command
uint32 target_node
uint32 target_incarnation
"
    );
    type Ros = RosGraphControl;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::GraphControl(*self)
    }
    fn to_ros(&self) -> RosGraphControl {
        RosGraphControl {
            header: RosHeader::of(&self.header),
            command: self.command,
            target_node: self.target_node,
            target_incarnation: self.target_incarnation,
        }
    }
    fn from_ros(r: &RosGraphControl) -> Self {
        GraphControl {
            header: r.header.to_sample(),
            command: r.command,
            target_node: r.target_node,
            target_incarnation: r.target_incarnation,
            reserved: 0,
        }
    }
}

/// `reflex_msgs/msg/LearnerPartition`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosLearnerPartition {
    pub header: RosHeader,
    pub trial: u32,
    pub dims: u32,
    pub units: [u32; PARTITION_MAX_DIMS],
    pub learned: u32,
    pub min: [f64; PARTITION_MAX_DIMS],
    pub max: [f64; PARTITION_MAX_DIMS],
    // Nested fixed arrays encode as consecutive elements: the definition's float64[96].
    pub weights: [[f64; PARTITION_MAX_UNITS]; PARTITION_MAX_DIMS],
}

impl RosMessage for LearnerPartition {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/LearnerPartition";
    const DEFINITION: &'static str = definition!(
        "# A learner's input partition: per input dimension, the unit weights (rad) whose
# nearest-unit regions are the cells. weights is row-major, 32 per dimension: dimension d's
# units are weights[32*d .. 32*d + units[d]]; unused entries are 0. learned: 1 if the
# partition self-organizes, 0 if fixed. min/max: each dimension's expected range (rad).
uint32 trial
uint32 dims
uint32[3] units
uint32 learned
float64[3] min
float64[3] max
float64[96] weights
"
    );
    type Ros = RosLearnerPartition;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::LearnerPartition(Box::new(*self))
    }
    fn to_ros(&self) -> RosLearnerPartition {
        RosLearnerPartition {
            header: RosHeader::of(&self.header),
            trial: self.trial,
            dims: self.dims,
            units: self.units,
            learned: self.learned,
            min: self.min,
            max: self.max,
            weights: self.weights,
        }
    }
    fn from_ros(r: &RosLearnerPartition) -> Self {
        LearnerPartition {
            header: r.header.to_sample(),
            trial: r.trial,
            dims: r.dims,
            units: r.units,
            learned: r.learned,
            min: r.min,
            max: r.max,
            weights: r.weights,
        }
    }
}

/// `reflex_msgs/msg/SafetyEvent`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosSafetyEvent {
    pub header: RosHeader,
    pub rule: u32,
    pub had_command: u32,
    pub before_steering: f64,
    pub before_throttle: f64,
    pub after_steering: f64,
    pub after_throttle: f64,
}

impl RosMessage for SafetyEvent {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/SafetyEvent";
    const DEFINITION: &'static str = definition!(
        "# One intervention of the safety layer. rule: 1 clamp, 2 stale_command, 4 non_finite,
# 8 rate_limit, 16 stale_sensor, 32 jackknife, 64 proximity, 128 estop, 256 watchdog.
# had_command: 1 if before_* hold the proposed command, 0 if it was missing.
uint32 rule
uint32 had_command
float64 before_steering
float64 before_throttle
float64 after_steering
float64 after_throttle
"
    );
    type Ros = RosSafetyEvent;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::SafetyEvent(*self)
    }
    fn to_ros(&self) -> RosSafetyEvent {
        RosSafetyEvent {
            header: RosHeader::of(&self.header),
            rule: self.rule,
            had_command: self.had_command,
            before_steering: self.before_steering,
            before_throttle: self.before_throttle,
            after_steering: self.after_steering,
            after_throttle: self.after_throttle,
        }
    }
    fn from_ros(r: &RosSafetyEvent) -> Self {
        SafetyEvent {
            header: r.header.to_sample(),
            rule: r.rule,
            had_command: r.had_command,
            before_steering: r.before_steering,
            before_throttle: r.before_throttle,
            after_steering: r.after_steering,
            after_throttle: r.after_throttle,
        }
    }
}

/// `reflex_msgs/msg/EStop`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosEStop {
    pub header: RosHeader,
    pub engage: u32,
    pub reason: [u8; 32],
}

impl RosMessage for EStop {
    const SCHEMA_NAME: &'static str = "reflex_msgs/msg/EStop";
    const DEFINITION: &'static str = definition!(
        "# An operator's e-stop. engage: 1 engage (latches), 0 release. reason: UTF-8, NUL-padded.
uint32 engage
uint8[32] reason
"
    );
    type Ros = RosEStop;
    fn recorded(&self) -> RecordedSample {
        RecordedSample::EStop(*self)
    }
    fn to_ros(&self) -> RosEStop {
        RosEStop {
            header: RosHeader::of(&self.header),
            engage: self.engage,
            reason: self.reason,
        }
    }
    fn from_ros(r: &RosEStop) -> Self {
        EStop {
            header: r.header.to_sample(),
            engage: r.engage,
            reserved: 0,
            reason: r.reason,
        }
    }
}

/// A decoded message of any recorded stream.
#[derive(Debug, Clone, PartialEq)]
#[allow(missing_docs)]
pub enum RecordedSample {
    TrailerState(TrailerState),
    NavState(NavState),
    TdLearnerStatus(TdLearnerStatus),
    // Boxed: 1.7 KB of scan against the others' few dozen bytes.
    TurtleState(Box<TurtleState>),
    DqnLearnerStatus(DqnLearnerStatus),
    SteeringCommand(SteeringCommand),
    ActuatorCommand(ActuatorCommand),
    AppliedActuation(AppliedActuation),
    TrialResult(TrialResult),
    NodeStatus(NodeStatus),
    GraphControl(GraphControl),
    // Boxed: 872 bytes against the others' few dozen.
    LearnerPartition(Box<LearnerPartition>),
    SafetyEvent(SafetyEvent),
    EStop(EStop),
}

impl RecordedSample {
    /// The sample's header.
    pub fn header(&self) -> &SampleHeader {
        match self {
            Self::TrailerState(s) => s.header(),
            Self::NavState(s) => s.header(),
            Self::TurtleState(s) => s.header(),
            Self::DqnLearnerStatus(s) => s.header(),
            Self::TdLearnerStatus(s) => s.header(),
            Self::SteeringCommand(s) => s.header(),
            Self::ActuatorCommand(s) => s.header(),
            Self::AppliedActuation(s) => s.header(),
            Self::TrialResult(s) => s.header(),
            Self::NodeStatus(s) => s.header(),
            Self::GraphControl(s) => s.header(),
            Self::LearnerPartition(s) => s.header(),
            Self::SafetyEvent(s) => s.header(),
            Self::EStop(s) => s.header(),
        }
    }
}

/// Every reflex schema's name and its current `ros2msg` definition.
pub fn definitions() -> impl Iterator<Item = (&'static str, &'static str)> {
    [
        (TrailerState::SCHEMA_NAME, TrailerState::DEFINITION),
        (NavState::SCHEMA_NAME, NavState::DEFINITION),
        (TurtleState::SCHEMA_NAME, TurtleState::DEFINITION),
        (DqnLearnerStatus::SCHEMA_NAME, DqnLearnerStatus::DEFINITION),
        (TdLearnerStatus::SCHEMA_NAME, TdLearnerStatus::DEFINITION),
        (SteeringCommand::SCHEMA_NAME, SteeringCommand::DEFINITION),
        (ActuatorCommand::SCHEMA_NAME, ActuatorCommand::DEFINITION),
        (AppliedActuation::SCHEMA_NAME, AppliedActuation::DEFINITION),
        (TrialResult::SCHEMA_NAME, TrialResult::DEFINITION),
        (NodeStatus::SCHEMA_NAME, NodeStatus::DEFINITION),
        (GraphControl::SCHEMA_NAME, GraphControl::DEFINITION),
        (SafetyEvent::SCHEMA_NAME, SafetyEvent::DEFINITION),
        (EStop::SCHEMA_NAME, EStop::DEFINITION),
        (LearnerPartition::SCHEMA_NAME, LearnerPartition::DEFINITION),
    ]
    .into_iter()
}

/// Decodes a CDR message of the ROS 2 type `schema_name`.
pub fn decode(schema_name: &str, cdr: &[u8]) -> Result<RecordedSample, CdrError> {
    Ok(match schema_name {
        TrailerState::SCHEMA_NAME => RecordedSample::TrailerState(TrailerState::from_cdr(cdr)?),
        NavState::SCHEMA_NAME => RecordedSample::NavState(NavState::from_cdr(cdr)?),
        TurtleState::SCHEMA_NAME => {
            RecordedSample::TurtleState(Box::new(TurtleState::from_cdr(cdr)?))
        }
        DqnLearnerStatus::SCHEMA_NAME => {
            RecordedSample::DqnLearnerStatus(DqnLearnerStatus::from_cdr(cdr)?)
        }
        TdLearnerStatus::SCHEMA_NAME => {
            RecordedSample::TdLearnerStatus(TdLearnerStatus::from_cdr(cdr)?)
        }
        SteeringCommand::SCHEMA_NAME => {
            RecordedSample::SteeringCommand(SteeringCommand::from_cdr(cdr)?)
        }
        ActuatorCommand::SCHEMA_NAME => {
            RecordedSample::ActuatorCommand(ActuatorCommand::from_cdr(cdr)?)
        }
        AppliedActuation::SCHEMA_NAME => {
            RecordedSample::AppliedActuation(AppliedActuation::from_cdr(cdr)?)
        }
        TrialResult::SCHEMA_NAME => RecordedSample::TrialResult(TrialResult::from_cdr(cdr)?),
        NodeStatus::SCHEMA_NAME => RecordedSample::NodeStatus(NodeStatus::from_cdr(cdr)?),
        GraphControl::SCHEMA_NAME => RecordedSample::GraphControl(GraphControl::from_cdr(cdr)?),
        SafetyEvent::SCHEMA_NAME => RecordedSample::SafetyEvent(SafetyEvent::from_cdr(cdr)?),
        EStop::SCHEMA_NAME => RecordedSample::EStop(EStop::from_cdr(cdr)?),
        LearnerPartition::SCHEMA_NAME => {
            RecordedSample::LearnerPartition(Box::new(LearnerPartition::from_cdr(cdr)?))
        }
        _ => {
            return Err(CdrError {
                what: "decoding",
                schema: "unknown",
                reason: format!("no reflex stream has the ROS 2 type {schema_name:?}"),
            });
        }
    })
}

/// One example of every message kind reflex records, with every field set to a
/// non-default value, written to an MCAP file at `path` under the topics they are
/// recorded on (derived channels included): what format checks against other readers
/// decode. Returns, per reflex topic, the message as its ROS 2 fields in JSON.
pub fn write_every_message_kind(
    path: &std::path::Path,
) -> Result<std::collections::BTreeMap<String, serde_json::Value>, Box<dyn std::error::Error>> {
    use reflex_runtime::topics;
    let mut every = EveryKind {
        file: crate::mcap_file::McapRecording::create(path)?,
        expected: std::collections::BTreeMap::new(),
        header: SampleHeader {
            sequence: 41,
            tick: 7,
            timestamp_ns: 3_500_000_123,
            source_node: 3,
            incarnation: 2,
        },
    };
    macro_rules! record {
        ($topic:expr, $sample:expr) => {
            every.record(&$topic, $sample)?
        };
    }
    let pose = |k: f64| Pose2 {
        x: 1.5 * k,
        y: -2.25 * k,
        heading: 0.125 * k,
    };
    record!(
        topics::TRAILER_STATE,
        TrailerState {
            trial: 3,
            trial_tick: 9,
            outcome: 1,
            trailer_count: 2,
            goal_angle: 0.25,
            hitch_angles: [0.1, -0.2],
            cab: pose(1.0),
            trailers: [pose(2.0), pose(3.0)],
            goal: [0.5, -0.5],
            ..TrailerState::default()
        }
    );
    record!(
        topics::NAV_STATE,
        NavState {
            episode: 4,
            step: 11,
            outcome: 2,
            state: 80,
            applied_action: 1,
            obstacle_seen: 1,
            x_mm: 100.5,
            y_mm: -200.25,
            heading_deg: 33.0,
            target: [1000.0, 2000.0],
            d_tar_mm: 1500.0,
            theta_tar_deg: -12.5,
            d_obs_mm: 250.0,
            theta_obs_deg: 7.5,
            reward: -1.0,
            episode_return: -42.0,
            ..NavState::default()
        }
    );
    record!(
        topics::LEARNER_TD,
        TdLearnerStatus {
            episodes: 12,
            q_entries: 300,
            epsilon: 0.1,
            last_return: 55.5,
            ..TdLearnerStatus::default()
        }
    );
    let mut turtle = TurtleState {
        episode: 2,
        step: 17,
        trial: 5,
        outcome: 3,
        episode_over: 1,
        goals: 2,
        stage: 3,
        beam_count: 24,
        cylinder_count: 2,
        nearest_index: 5,
        action_count: 5,
        max_angular_speed: 1.5,
        pose: pose(0.5),
        linear_velocity: 0.15,
        angular_velocity: -0.75,
        goal: [0.6, -0.6],
        goal_heading: 0.3,
        goal_distance: 1.2,
        nearest_range: 0.5,
        reward: 2.5,
        episode_return: 10.0,
        sim_time: 3.4,
        range_min: 0.12,
        range_max: 3.5,
        angle_min: 0.0,
        angle_increment: std::f32::consts::TAU / 24.0,
        ..TurtleState::default()
    };
    for (i, r) in turtle.ranges[..24].iter_mut().enumerate() {
        *r = 0.5 + i as f32 * 0.125;
    }
    turtle.cylinders[0] = Cylinder {
        x: 0.6,
        y: -0.6,
        radius: 0.15,
    };
    turtle.cylinders[1] = Cylinder {
        x: -0.6,
        y: 0.6,
        radius: 0.12,
    };
    record!(topics::TURTLEBOT_STATE, turtle);
    record!(
        topics::LEARNER_DQN,
        DqnLearnerStatus {
            episodes: 9,
            replay_len: 1000,
            updates: 1234,
            epsilon: 0.5,
            loss: 2.5,
            mean_max_q: 3.25,
            last_return: -20.0,
            steps: 99,
            goals: 1,
            ..DqnLearnerStatus::default()
        }
    );
    record!(
        topics::LEARNER_COMMAND,
        SteeringCommand {
            steering: -0.5,
            throttle: -1.0,
            ..SteeringCommand::default()
        }
    );
    record!(
        topics::ACTUATOR_COMMAND,
        ActuatorCommand {
            steering: 0.25,
            throttle: -0.75,
            interventions: 3,
            ..ActuatorCommand::default()
        }
    );
    record!(
        topics::ACTUATOR_APPLIED,
        AppliedActuation {
            steering: 0.2,
            speed: -0.5,
            ..AppliedActuation::default()
        }
    );
    record!(
        topics::WORLD_TRIALS,
        TrialResult {
            trial: 8,
            outcome: 1,
            ticks: 321,
            successes: 6,
            ..TrialResult::default()
        }
    );
    record!(
        topics::GRAPH_STATUS,
        NodeStatus {
            node_index: 2,
            state: 5,
            ticks_processed: 10_000,
            ..NodeStatus::default()
        }
    );
    record!(
        topics::GRAPH_CONTROL,
        GraphControl {
            command: 3,
            target_node: 1,
            target_incarnation: 2,
            ..GraphControl::default()
        }
    );
    let mut partition = LearnerPartition {
        trial: 12,
        dims: 2,
        units: [8, 8, 0],
        learned: 1,
        min: [-1.5, -1.5, 0.0],
        max: [1.5, 1.5, 0.0],
        ..LearnerPartition::default()
    };
    partition.weights[1][7] = 0.75;
    partition.weights[0][0] = -0.75;
    record!(topics::LEARNER_PARTITION, partition);
    record!(
        topics::SAFETY_EVENTS,
        SafetyEvent {
            rule: 4,
            had_command: 1,
            before_steering: 2.0,
            before_throttle: -3.0,
            after_steering: 0.5,
            after_throttle: -1.0,
            ..SafetyEvent::default()
        }
    );
    let mut estop = EStop {
        engage: 1,
        ..EStop::default()
    };
    estop.set_reason("bench test");
    record!(topics::SAFETY_ESTOP, estop);
    every.file.finish()?;
    Ok(every.expected)
}

/// The file [`write_every_message_kind`] writes, and what it expects back.
struct EveryKind {
    file: crate::mcap_file::McapRecording,
    expected: std::collections::BTreeMap<String, serde_json::Value>,
    header: SampleHeader,
}

impl EveryKind {
    fn put(
        &mut self,
        topic: &str,
        schema: &str,
        definition: &str,
        cdr: &[u8],
    ) -> Result<(), crate::mcap_file::McapError> {
        let channel = self
            .file
            .add_topic(&format!("/{topic}"), schema, definition)?;
        self.file
            .write(channel, self.header.sequence, self.header.timestamp_ns, cdr)
    }

    fn record<T: RosMessage>(
        &mut self,
        topic: &reflex_runtime::topic::Topic<T>,
        mut sample: T,
    ) -> Result<(), Box<dyn std::error::Error>> {
        *sample.header_mut() = self.header;
        self.put(
            topic.name(),
            T::SCHEMA_NAME,
            T::DEFINITION,
            &sample.to_cdr()?,
        )?;
        self.expected.insert(
            format!("/{}", topic.name()),
            serde_json::to_value(sample.to_ros())?,
        );
        for d in T::DERIVED {
            self.put(d.topic, d.schema_name, d.definition, &(d.encode)(&sample)?)?;
        }
        self.header.sequence += 1;
        Ok(())
    }
}

/// The header fields every definition starts with (for documentation and tests).
pub const SAMPLE_HEADER_FIELDS: &str = header_fields!();

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> SampleHeader {
        SampleHeader {
            sequence: 41,
            tick: 7,
            timestamp_ns: 3_500_000_123,
            source_node: 2,
            incarnation: 1,
        }
    }

    #[test]
    fn cdr_round_trip_keeps_every_field() {
        let s = TrailerState {
            header: header(),
            trial: 3,
            trial_tick: 9,
            outcome: 1,
            trailer_count: 2,
            goal_angle: 0.25,
            hitch_angles: [0.1, -0.2],
            cab: Pose2 {
                x: 1.0,
                y: 2.0,
                heading: 0.5,
            },
            trailers: [
                Pose2::default(),
                Pose2 {
                    x: 3.0,
                    y: 4.0,
                    heading: -1.0,
                },
            ],
            goal: [0.0, 0.0],
        };
        let bytes = s.to_cdr().unwrap();
        // Encapsulation header: CDR little-endian.
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(TrailerState::from_cdr(&bytes).unwrap(), s);
        let c = ActuatorCommand {
            header: header(),
            steering: -0.5,
            throttle: -1.0,
            interventions: 3,
            reserved: 0,
        };
        assert_eq!(ActuatorCommand::from_cdr(&c.to_cdr().unwrap()).unwrap(), c);
        let ev = SafetyEvent {
            header: header(),
            rule: 4,
            had_command: 1,
            before_steering: f64::INFINITY,
            before_throttle: -1.0,
            after_steering: 0.0,
            after_throttle: 0.0,
        };
        let back = SafetyEvent::from_cdr(&ev.to_cdr().unwrap()).unwrap();
        assert_eq!((back.rule, back.before_steering), (4, f64::INFINITY));
        let mut stop = EStop {
            header: header(),
            engage: 1,
            ..EStop::default()
        };
        stop.set_reason("bench");
        assert_eq!(EStop::from_cdr(&stop.to_cdr().unwrap()).unwrap(), stop);
        assert!(TrailerState::from_cdr(&[0, 1, 0, 0, 1]).is_err());
        let mut p = LearnerPartition {
            header: header(),
            trial: 12,
            dims: 2,
            units: [8, 8, 0],
            learned: 1,
            min: [-1.5, -1.5, 0.0],
            max: [1.5, 1.5, 0.0],
            ..LearnerPartition::default()
        };
        p.weights[1][7] = 0.75;
        let bytes = p.to_cdr().unwrap();
        // Fixed arrays carry no length prefix, so weights[1][7] sits 57 float64 from the end.
        assert_eq!(LearnerPartition::from_cdr(&bytes).unwrap(), p);
        let last = f64::from_le_bytes(bytes[bytes.len() - 8..].try_into().unwrap());
        assert_eq!(last, 0.0);
        let at = bytes.len() - 8 * (PARTITION_MAX_UNITS * 2 - 7);
        assert_eq!(
            f64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()),
            0.75
        );
    }

    #[test]
    fn turtle_states_round_trip_and_derive_laser_scan_and_odometry() {
        let mut s = TurtleState {
            header: header(),
            episode: 2,
            step: 17,
            stage: 2,
            beam_count: 24,
            cylinder_count: 4,
            action_count: 5,
            max_angular_speed: 1.5,
            pose: Pose2 {
                x: 0.5,
                y: -0.25,
                heading: std::f64::consts::FRAC_PI_2,
            },
            linear_velocity: 0.15,
            angular_velocity: -0.75,
            range_min: 0.12,
            range_max: 3.5,
            angle_increment: std::f32::consts::TAU / 24.0,
            ..TurtleState::default()
        };
        for (i, r) in s.ranges[..24].iter_mut().enumerate() {
            *r = 0.5 + i as f32 * 0.1;
        }
        s.cylinders[3] = Cylinder {
            x: 0.6,
            y: -0.6,
            radius: 0.15,
        };
        assert_eq!(TurtleState::from_cdr(&s.to_cdr().unwrap()).unwrap(), s);
        // LaserScan, decoded with its own layout: header (stamp, frame_id), 7 float32,
        // then the ranges as a length-prefixed sequence.
        let bytes = (TurtleState::DERIVED[0].encode)(&s).unwrap();
        let scan: RosLaserScan = cdr::deserialize(&bytes).unwrap();
        assert_eq!(scan.header.frame_id, "base_scan");
        assert_eq!(scan.ranges.len(), 24);
        assert_eq!(scan.ranges[23], s.ranges[23]);
        assert!((scan.angle_max - 23.0 * std::f32::consts::TAU / 24.0).abs() < 1e-5);
        // The string is NUL-terminated and length-prefixed, as ROS 2 CDR writes it.
        assert_eq!(u32::from_le_bytes(bytes[12..16].try_into().unwrap()), 10);
        assert_eq!(&bytes[16..26], b"base_scan\0");
        let odom: RosOdometry =
            cdr::deserialize(&(TurtleState::DERIVED[1].encode)(&s).unwrap()).unwrap();
        assert_eq!(odom.position, [0.5, -0.25, 0.0]);
        // A quarter turn about z: (0, 0, sin π/4, cos π/4).
        assert!((odom.orientation[2] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        assert_eq!((odom.linear[0], odom.angular[2]), (0.15, -0.75));
        assert!(LASER_SCAN_DEFINITION.starts_with("std_msgs/Header header"));
        assert!(ODOMETRY_DEFINITION.contains("MSG: geometry_msgs/Quaternion"));
        let d = DqnLearnerStatus {
            header: header(),
            episodes: 9,
            updates: 1234,
            epsilon: 0.5,
            loss: 2.5,
            ..DqnLearnerStatus::default()
        };
        assert_eq!(DqnLearnerStatus::from_cdr(&d.to_cdr().unwrap()).unwrap(), d);
    }

    #[test]
    fn header_layout_matches_the_definition() {
        // stamp (sec i32, nanosec u32) then uint64 sequence: 4 + 4 + 4 + 8 ...
        let c = GraphControl {
            header: header(),
            command: 1,
            ..GraphControl::default()
        };
        let b = c.to_cdr().unwrap();
        assert_eq!(i32::from_le_bytes(b[4..8].try_into().unwrap()), 3);
        assert_eq!(
            u32::from_le_bytes(b[8..12].try_into().unwrap()),
            500_000_123
        );
        assert_eq!(u64::from_le_bytes(b[12..20].try_into().unwrap()), 41);
        assert!(GraphControl::DEFINITION.starts_with("reflex_msgs/SampleHeader header\n"));
        assert!(GraphControl::DEFINITION.contains(SAMPLE_HEADER_FIELDS));
        assert!(TrailerState::DEFINITION.contains("MSG: reflex_msgs/Pose2"));
    }
}
