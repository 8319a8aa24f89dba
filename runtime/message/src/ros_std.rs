//! The standard ROS 2 messages reflex speaks, declared once as serde structs in their CDR
//! field order, with their `.msg` definitions: what the recorder writes as standard-type
//! MCAP channels (LaserScan, Odometry, Twist) and what the Zenoh link sends to and reads
//! from a ROS 2 robot (rmw_zenoh). Field layouts: ROS 2 Jazzy's `.msg` files.
//!
//! These are real ROS types, with strings and unbounded sequences, so they are written by
//! hand; every reflex type's own schema and encoding is derived ([`crate::Message`]).

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::SampleHeader;
use crate::cdr::CdrError;

/// `geometry_msgs/msg/Twist`: linear and angular velocity (x, y, z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RosTwist {
    /// m/s.
    pub linear: [f64; 3],
    /// rad/s.
    pub angular: [f64; 3],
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

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RosTime {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl RosTime {
    /// A reflex header's time.
    pub fn of(h: &SampleHeader) -> Self {
        Self::from_ns(h.timestamp_ns)
    }

    /// `ns` nanoseconds (seconds saturating at `i32::MAX`).
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// In nanoseconds (0 before the epoch).
    pub fn to_ns(self) -> u64 {
        u64::try_from(self.sec).map_or(0, |s| s * 1_000_000_000 + u64::from(self.nanosec))
    }
}

macro_rules! twist_fields {
    () => {
        "geometry_msgs/Vector3 linear
geometry_msgs/Vector3 angular
"
    };
}

macro_rules! vector3_msg {
    () => {
        "================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"
    };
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
",
    twist_fields!(),
    vector3_msg!()
);

/// `geometry_msgs/msg/Twist`, with its dependency.
pub const TWIST_DEFINITION: &str = concat!(twist_fields!(), vector3_msg!());

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosStdHeader {
    pub stamp: RosTime,
    pub frame_id: String,
}

impl RosStdHeader {
    /// A reflex header's time in frame `frame`.
    pub fn of(h: &SampleHeader, frame: &str) -> Self {
        Self {
            stamp: RosTime::of(h),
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

/// `v` as CDR (little-endian, encapsulation header first), `schema` naming it in errors.
pub fn encode_cdr<T: Serialize>(schema: &'static str, v: &T) -> Result<Vec<u8>, CdrError> {
    cdr::serialize::<_, _, cdr::CdrLe>(v, cdr::Infinite).map_err(|e| CdrError {
        what: "encoding",
        type_name: schema.into(),
        reason: e.to_string(),
    })
}

/// `geometry_msgs/msg/TwistStamped`: TurtleBot3's `/cmd_vel` on Jazzy by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RosTwistStamped {
    pub header: RosStdHeader,
    pub twist: RosTwist,
}

/// `geometry_msgs/msg/TwistStamped`, with its dependencies.
pub const TWIST_STAMPED_DEFINITION: &str = concat!(
    "std_msgs/Header header
geometry_msgs/Twist twist
",
    std_header_msg!(),
    time_msg!(),
    "================================================================================
MSG: geometry_msgs/Twist
",
    twist_fields!(),
    vector3_msg!()
);

/// Reads CDR bytes (encapsulation header first) as `T`, `schema` naming it in errors.
pub fn decode_cdr<T: DeserializeOwned>(schema: &'static str, cdr: &[u8]) -> Result<T, CdrError> {
    cdr::deserialize::<T>(cdr).map_err(|e| CdrError {
        what: "decoding",
        type_name: schema.into(),
        reason: e.to_string(),
    })
}

impl RosCovariance36 {
    /// All zero.
    pub const ZERO: Self = Self {
        head: [0.0; 32],
        tail: [0.0; 4],
    };
}
