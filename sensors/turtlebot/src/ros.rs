//! The standard ROS 2 types TurtleBot3 streams are also recorded as, so that tools show
//! them without reflex's schemas: the state as `sensor_msgs/msg/LaserScan` and
//! `nav_msgs/msg/Odometry`, the approved command as `geometry_msgs/msg/Twist` (the robot's
//! `cmd_vel`). These are real mappings between different types, so they are written by
//! hand; every reflex type's own schema and encoding is derived ([`reflex_message`]).

use reflex_recordings::world_view::DerivedChannel;
use reflex_runtime::message::cdr::CdrError;
use reflex_runtime::message::ros_std::{
    LASER_SCAN_DEFINITION, ODOMETRY_DEFINITION, RosCovariance36, RosLaserScan, RosOdometry,
    RosStdHeader, RosTwist, TWIST_DEFINITION, encode_cdr,
};
use reflex_runtime::message::{Described, MessageType};

use crate::state::{TurtleCommand, TurtleState};

/// The standard-type copies of stream `topic`, of type `ty`.
pub fn derived_channels(topic: &str, ty: &MessageType) -> &'static [DerivedChannel] {
    if ty.type_name == TurtleState::message_type().type_name {
        TURTLE_CHANNELS
    } else if ty.type_name == TurtleCommand::message_type().type_name
        && topic == reflex_runtime::actuation::ACTUATOR_COMMAND.name
    {
        CMD_VEL_CHANNELS
    } else {
        &[]
    }
}

/// What the supervisor approved, as the velocity command a ROS 2 base takes.
const CMD_VEL_CHANNELS: &[DerivedChannel] = &[DerivedChannel {
    topic: "turtlebot/cmd_vel",
    schema_name: "geometry_msgs/msg/Twist",
    definition: TWIST_DEFINITION,
    encode: |b| {
        TurtleCommand::message_type()
            .read::<TurtleCommand>(b)
            .ok_or_else(|| CdrError {
                what: "encoding",
                type_name: "reflex::TurtleCommand".into(),
                reason: format!("{} bytes are not a TurtleCommand", b.len()),
            })
            .and_then(|c| encode_cdr("geometry_msgs/msg/Twist", &twist(&c)))
    },
}];

/// A TurtleBot3 command as ROS 2's: forward along x, yaw about z.
pub fn twist(c: &TurtleCommand) -> RosTwist {
    RosTwist {
        linear: [c.linear_velocity, 0.0, 0.0],
        angular: [0.0, 0.0, c.angular_velocity],
    }
}

const TURTLE_CHANNELS: &[DerivedChannel] = &[
    DerivedChannel {
        topic: "turtlebot/scan",
        schema_name: "sensor_msgs/msg/LaserScan",
        definition: LASER_SCAN_DEFINITION,
        encode: |b| {
            turtle(b).and_then(|s| encode_cdr("sensor_msgs/msg/LaserScan", &laser_scan(&s)))
        },
    },
    DerivedChannel {
        topic: "turtlebot/odom",
        schema_name: "nav_msgs/msg/Odometry",
        definition: ODOMETRY_DEFINITION,
        encode: |b| turtle(b).and_then(|s| encode_cdr("nav_msgs/msg/Odometry", &odometry(&s))),
    },
];

fn turtle(bytes: &[u8]) -> Result<TurtleState, CdrError> {
    TurtleState::message_type()
        .read(bytes)
        .ok_or_else(|| CdrError {
            what: "encoding",
            type_name: "reflex::TurtleState".into(),
            reason: format!("{} bytes are not a TurtleState", bytes.len()),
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

/// The pose and velocities of a `turtlebot/state` sample as Odometry, `odom` →
/// `base_footprint`. The simulation's pose is exact: zero covariance.
pub fn odometry(s: &TurtleState) -> RosOdometry {
    let (sin, cos) = (s.pose.heading / 2.0).sin_cos();
    let zero = RosCovariance36::ZERO;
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

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_runtime::samples::Pose2;

    #[test]
    fn a_turtle_state_maps_to_laser_scan_and_odometry() {
        let mut s = TurtleState {
            beam_count: 24,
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
        // SAFETY: a derived message is plain bytes.
        let bytes = unsafe {
            core::slice::from_raw_parts(
                (&s as *const TurtleState).cast::<u8>(),
                size_of::<TurtleState>(),
            )
        };
        let channels = derived_channels("turtlebot/state", TurtleState::message_type());
        let cdr = (channels[0].encode)(bytes).unwrap();
        let scan: RosLaserScan = cdr::deserialize(&cdr).unwrap();
        assert_eq!(scan.header.frame_id, "base_scan");
        assert_eq!(scan.ranges.len(), 24);
        assert_eq!(scan.ranges[23], s.ranges[23]);
        assert!((scan.angle_max - 23.0 * std::f32::consts::TAU / 24.0).abs() < 1e-5);
        // The string is NUL-terminated and length-prefixed, as ROS 2 CDR writes it.
        assert_eq!(u32::from_le_bytes(cdr[12..16].try_into().unwrap()), 10);
        assert_eq!(&cdr[16..26], b"base_scan\0");
        let odom: RosOdometry = cdr::deserialize(&(channels[1].encode)(bytes).unwrap()).unwrap();
        assert_eq!(odom.position, [0.5, -0.25, 0.0]);
        // A quarter turn about z: (0, 0, sin π/4, cos π/4).
        assert!((odom.orientation[2] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        assert_eq!((odom.linear[0], odom.angular[2]), (0.15, -0.75));
        assert!(LASER_SCAN_DEFINITION.starts_with("std_msgs/Header header"));
        assert!(ODOMETRY_DEFINITION.contains("MSG: geometry_msgs/Quaternion"));
        assert!((channels[0].encode)(&bytes[1..]).is_err());
    }

    #[test]
    fn the_approved_command_maps_to_twist_and_the_proposed_one_does_not() {
        let c = TurtleCommand {
            linear_velocity: 0.15,
            angular_velocity: -0.75,
            ..TurtleCommand::default()
        };
        // SAFETY: a derived message is plain bytes.
        let bytes = unsafe {
            core::slice::from_raw_parts(
                (&c as *const TurtleCommand).cast::<u8>(),
                size_of::<TurtleCommand>(),
            )
        };
        let ty = TurtleCommand::message_type();
        let channels = derived_channels("actuator/command", ty);
        let t: RosTwist = cdr::deserialize(&(channels[0].encode)(bytes).unwrap()).unwrap();
        assert_eq!((t.linear, t.angular), ([0.15, 0.0, 0.0], [0.0, 0.0, -0.75]));
        assert!(derived_channels("learner/command", ty).is_empty());
    }
}
