//! The ROS 2 messages the link speaks, to and from reflex samples: a Twist (or
//! TwistStamped) made from any reflex sample's numeric fields, and LaserScan and Odometry
//! read into (and written from) their fixed-size copies ([`reflex_runtime::standard_samples`]).
//! The CDR structs are `reflex_message::ros_std`'s, the same the recorder writes.

use std::collections::BTreeMap;

use reflex_runtime::message::cdr::CdrError;
use reflex_runtime::message::ros_std::{
    RosCovariance36, RosLaserScan, RosOdometry, RosStdHeader, RosTime, RosTwist, RosTwistStamped,
    decode_cdr, encode_cdr,
};
use reflex_runtime::message::{Described, FieldType, MessageType, Primitive};
use reflex_runtime::standard_samples::{LASER_SCAN_MAX_RANGES, LaserScan, Odometry};

use super::{LASER_SCAN, ODOMETRY, RosType, TWIST, TWIST_STAMPED};

/// A ROS 2 message type the link can carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RosMessage {
    /// `geometry_msgs/msg/Twist`.
    Twist,
    /// `geometry_msgs/msg/TwistStamped`.
    TwistStamped,
    /// `sensor_msgs/msg/LaserScan`, as [`LaserScan`] here.
    LaserScan,
    /// `nav_msgs/msg/Odometry`, as [`Odometry`] here.
    Odometry,
}

/// Every type, for parsing and error messages.
pub const ROS_MESSAGES: [RosMessage; 4] = [
    RosMessage::Twist,
    RosMessage::TwistStamped,
    RosMessage::LaserScan,
    RosMessage::Odometry,
];

impl RosMessage {
    /// Its name and hash in rmw_zenoh's keys.
    pub fn ros_type(self) -> &'static RosType {
        match self {
            Self::Twist => &TWIST,
            Self::TwistStamped => &TWIST_STAMPED,
            Self::LaserScan => &LASER_SCAN,
            Self::Odometry => &ODOMETRY,
        }
    }

    /// `geometry_msgs/msg/Twist`.
    pub fn name(self) -> String {
        let t = self.ros_type();
        format!("{}/msg/{}", t.package, t.name)
    }

    /// Reads `geometry_msgs/msg/Twist` (or `geometry_msgs/Twist`).
    pub fn parse(name: &str) -> Result<Self, String> {
        ROS_MESSAGES
            .into_iter()
            .find(|m| m.name() == name || m.name().replace("/msg/", "/") == name)
            .ok_or_else(|| {
                let known: Vec<String> = ROS_MESSAGES.iter().map(|m| m.name()).collect();
                format!(
                    "{name:?} is not a ROS 2 type the link carries ({})",
                    known.join(", ")
                )
            })
    }

    /// The reflex type it is read into, for the types that have one.
    pub fn copy_type(self) -> Option<&'static MessageType> {
        match self {
            Self::LaserScan => Some(LaserScan::message_type()),
            Self::Odometry => Some(Odometry::message_type()),
            Self::Twist | Self::TwistStamped => None,
        }
    }
}

/// Twist components in wire order: `linear.x` … `angular.z`.
pub const TWIST_COMPONENTS: [&str; 6] = [
    "linear.x",
    "linear.y",
    "linear.z",
    "angular.x",
    "angular.y",
    "angular.z",
];

/// A number field of a reflex sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct NumberField {
    offset: usize,
    primitive: Primitive,
}

/// Which fields of a reflex sample make a Twist's components; the rest are 0.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TwistFields([Option<NumberField>; 6]);

impl TwistFields {
    /// Maps `fields` (`"linear.x" = "linear_velocity"`) onto `ty`'s top-level number
    /// fields; the error names the component or field.
    pub fn new(ty: &MessageType, fields: &BTreeMap<String, String>) -> Result<Self, String> {
        if fields.is_empty() {
            return Err(format!(
                "fields: say which fields of {} make the twist, e.g. {{ \"linear.x\" = \"linear_velocity\", \"angular.z\" = \"angular_velocity\" }}",
                ty.type_name
            ));
        }
        let mut out = Self::default();
        for (component, name) in fields {
            let slot = TWIST_COMPONENTS
                .iter()
                .position(|c| c == component)
                .ok_or_else(|| {
                    format!(
                        "fields: {component:?} is not a twist component ({})",
                        TWIST_COMPONENTS.join(", ")
                    )
                })?;
            let field = ty.fields.iter().find(|f| &f.name == name);
            out.0[slot] = match field.map(|f| (f, &f.ty)) {
                Some((f, FieldType::Primitive(p))) => Some(NumberField {
                    offset: f.offset,
                    primitive: *p,
                }),
                _ => {
                    let numbers: Vec<&str> = ty
                        .fields
                        .iter()
                        .filter(|f| matches!(f.ty, FieldType::Primitive(_)))
                        .map(|f| f.name.as_str())
                        .collect();
                    return Err(format!(
                        "fields.{component:?}: {name:?} is not a number field of {} ({})",
                        ty.type_name,
                        numbers.join(", ")
                    ));
                }
            };
        }
        Ok(out)
    }

    /// The twist of sample `bytes`.
    pub fn read(&self, bytes: &[u8]) -> RosTwist {
        let v = |i: usize| {
            self.0[i].map_or(0.0, |f| {
                bytes
                    .get(f.offset..f.offset + f.primitive.size())
                    .map_or(0.0, |b| f.primitive.read_f64(b))
            })
        };
        RosTwist {
            linear: [v(0), v(1), v(2)],
            angular: [v(3), v(4), v(5)],
        }
    }
}

/// A twist as `Twist` CDR, or as `TwistStamped` with `stamp_ns` and `frame`.
pub fn twist_to_cdr(t: RosTwist, stamped: Option<(u64, &str)>) -> Result<Vec<u8>, CdrError> {
    match stamped {
        None => encode_cdr("geometry_msgs/msg/Twist", &t),
        Some((ns, frame)) => encode_cdr(
            "geometry_msgs/msg/TwistStamped",
            &RosTwistStamped {
                header: RosStdHeader {
                    stamp: RosTime::from_ns(ns),
                    frame_id: frame.into(),
                },
                twist: t,
            },
        ),
    }
}

/// A `Twist` (or, if `stamped`, `TwistStamped`) from CDR.
pub fn twist_from_cdr(cdr: &[u8], stamped: bool) -> Result<RosTwist, CdrError> {
    if stamped {
        decode_cdr::<RosTwistStamped>("geometry_msgs/msg/TwistStamped", cdr).map(|t| t.twist)
    } else {
        decode_cdr("geometry_msgs/msg/Twist", cdr)
    }
}

/// A LaserScan from CDR (header left default); more ranges than a [`LaserScan`] holds is
/// an error, never a cut scan.
pub fn scan_from_cdr(cdr: &[u8]) -> Result<LaserScan, CdrError> {
    let r: RosLaserScan = decode_cdr("sensor_msgs/msg/LaserScan", cdr)?;
    if r.ranges.len() > LASER_SCAN_MAX_RANGES {
        return Err(CdrError {
            what: "decoding",
            type_name: "sensor_msgs/msg/LaserScan".into(),
            reason: format!(
                "{} ranges; reflex::LaserScan holds at most {LASER_SCAN_MAX_RANGES}",
                r.ranges.len()
            ),
        });
    }
    let mut s = LaserScan {
        stamp_ns: r.header.stamp.to_ns(),
        angle_min: r.angle_min,
        angle_max: r.angle_max,
        angle_increment: r.angle_increment,
        time_increment: r.time_increment,
        scan_time: r.scan_time,
        range_min: r.range_min,
        range_max: r.range_max,
        count: r.ranges.len() as u32,
        ..LaserScan::default()
    };
    s.ranges[..r.ranges.len()].copy_from_slice(&r.ranges);
    Ok(s)
}

/// A [`LaserScan`] as LaserScan CDR in frame `frame` (no intensities).
pub fn scan_to_cdr(s: &LaserScan, frame: &str) -> Result<Vec<u8>, CdrError> {
    let r = RosLaserScan {
        header: RosStdHeader {
            stamp: RosTime::from_ns(s.stamp_ns),
            frame_id: frame.into(),
        },
        angle_min: s.angle_min,
        angle_max: s.angle_max,
        angle_increment: s.angle_increment,
        time_increment: s.time_increment,
        scan_time: s.scan_time,
        range_min: s.range_min,
        range_max: s.range_max,
        ranges: s.ranges().to_vec(),
        intensities: Vec::new(),
    };
    encode_cdr("sensor_msgs/msg/LaserScan", &r)
}

/// An Odometry from CDR (header left default; covariances dropped).
pub fn odometry_from_cdr(cdr: &[u8]) -> Result<Odometry, CdrError> {
    let r: RosOdometry = decode_cdr("nav_msgs/msg/Odometry", cdr)?;
    Ok(Odometry {
        stamp_ns: r.header.stamp.to_ns(),
        position: r.position,
        orientation: r.orientation,
        linear: r.linear,
        angular: r.angular,
        ..Odometry::default()
    })
}

/// An [`Odometry`] as Odometry CDR, `frame` → `child_frame` (zero covariances).
pub fn odometry_to_cdr(o: &Odometry, frame: &str, child_frame: &str) -> Result<Vec<u8>, CdrError> {
    let r = RosOdometry {
        header: RosStdHeader {
            stamp: RosTime::from_ns(o.stamp_ns),
            frame_id: frame.into(),
        },
        child_frame_id: child_frame.into(),
        position: o.position,
        orientation: o.orientation,
        pose_covariance: RosCovariance36::ZERO,
        linear: o.linear,
        angular: o.angular,
        twist_covariance: RosCovariance36::ZERO,
    };
    encode_cdr("nav_msgs/msg/Odometry", &r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_runtime::samples::Pose2;

    #[test]
    fn types_parse_by_their_ros_names() {
        assert_eq!(
            RosMessage::parse("geometry_msgs/msg/TwistStamped"),
            Ok(RosMessage::TwistStamped)
        );
        assert_eq!(
            RosMessage::parse("nav_msgs/Odometry"),
            Ok(RosMessage::Odometry)
        );
        let e = RosMessage::parse("std_msgs/msg/String").unwrap_err();
        assert!(e.contains("sensor_msgs/msg/LaserScan"), "{e}");
    }

    #[test]
    fn a_twist_is_read_from_named_fields_of_any_sample() {
        let ty = Pose2::message_type();
        let fields = BTreeMap::from([
            ("linear.x".to_string(), "x".to_string()),
            ("angular.z".to_string(), "heading".to_string()),
        ]);
        let map = TwistFields::new(ty, &fields).unwrap();
        let p = Pose2 {
            x: 0.15,
            y: 9.0,
            heading: -0.75,
        };
        let t = map.read(reflex_runtime::message::bytes_of(&p));
        assert_eq!((t.linear, t.angular), ([0.15, 0.0, 0.0], [0.0, 0.0, -0.75]));
        let bad = BTreeMap::from([("linear.x".to_string(), "speed".to_string())]);
        let e = TwistFields::new(ty, &bad).unwrap_err();
        assert!(
            e.contains("\"speed\"") && e.contains("reflex::Pose2") && e.contains("heading"),
            "{e}"
        );
        let bad = BTreeMap::from([("forward".to_string(), "x".to_string())]);
        assert!(
            TwistFields::new(ty, &bad)
                .unwrap_err()
                .contains("angular.z")
        );
        assert!(TwistFields::new(ty, &BTreeMap::new()).is_err());
    }

    #[test]
    fn a_stamped_twist_is_the_research_notes_golden_bytes() {
        let t = RosTwist {
            linear: [0.2, 0.0, 0.0],
            angular: [0.0, 0.0, -0.5],
        };
        let bytes = twist_to_cdr(t, Some((0, ""))).unwrap();
        // §4: stamp 0/0, frame "" (length 1, NUL, 3 pad bytes), the twist at body offset 16.
        assert_eq!(bytes.len(), 68);
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(&bytes[12..16], &[1, 0, 0, 0]);
        assert_eq!(&bytes[20..28], &0.2f64.to_le_bytes());
        assert_eq!(&bytes[60..68], &(-0.5f64).to_le_bytes());
        assert_eq!(twist_from_cdr(&bytes, true).unwrap(), t);
        assert_eq!(
            twist_from_cdr(&twist_to_cdr(t, None).unwrap(), false).unwrap(),
            t
        );
    }

    #[test]
    fn scans_and_odometry_survive_the_round_trip_and_oversized_scans_are_refused() {
        let mut s = LaserScan {
            stamp_ns: 1_700_000_000_123_456_789,
            angle_increment: 0.0175,
            range_min: 0.12,
            range_max: 3.5,
            count: 360,
            ..LaserScan::default()
        };
        s.ranges[359] = f32::INFINITY;
        s.ranges[7] = 1.25;
        let cdr = scan_to_cdr(&s, "base_scan").unwrap();
        assert_eq!(scan_from_cdr(&cdr).unwrap(), s);
        let o = Odometry {
            stamp_ns: 42_000_000_007,
            position: [1.0, -0.5, 0.0],
            orientation: Odometry::planar_orientation(0.3),
            linear: [0.15, 0.0, 0.0],
            angular: [0.0, 0.0, 0.5],
            ..Odometry::default()
        };
        let cdr = odometry_to_cdr(&o, "odom", "base_footprint").unwrap();
        // The research note's computed layout (§4): a 724-byte payload.
        assert_eq!(cdr.len(), 724);
        assert_eq!(odometry_from_cdr(&cdr).unwrap(), o);
        let big = RosLaserScan {
            header: RosStdHeader {
                stamp: RosTime::from_ns(0),
                frame_id: String::new(),
            },
            angle_min: 0.0,
            angle_max: 0.0,
            angle_increment: 0.0,
            time_increment: 0.0,
            scan_time: 0.0,
            range_min: 0.0,
            range_max: 0.0,
            ranges: vec![1.0; LASER_SCAN_MAX_RANGES + 1],
            intensities: Vec::new(),
        };
        let e = scan_from_cdr(&encode_cdr("x", &big).unwrap()).unwrap_err();
        assert!(e.to_string().contains("1441 ranges"), "{e}");
        assert!(scan_from_cdr(&cdr[..100]).is_err());
    }
}
