//! A real robot's standard sensor streams as reflex samples: fixed-size copies of ROS 2's
//! `sensor_msgs/msg/LaserScan` and `nav_msgs/msg/Odometry`, what the Zenoh link publishes
//! into a graph from a ROS 2 robot's `/scan` and `/odom` (and what a graph can send to
//! one). What a fixed size cannot hold is left out, and said so on each type.

use reflex_message::Message;

use crate::samples::SampleHeader;

/// Most ranges a [`LaserScan`] carries: a 0.25° scan of the full circle.
pub const LASER_SCAN_MAX_RANGES: usize = 1440;

/// One LiDAR scan (`sensor_msgs/msg/LaserScan` without its frame id and intensities).
/// Units: metres, radians, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::LaserScan")]
pub struct LaserScan {
    /// Common header: `timestamp_ns` is when it reached this graph.
    pub header: SampleHeader,
    /// The scan's own stamp (the ROS header's, ns since the epoch).
    #[message(time)]
    pub stamp_ns: u64,
    /// Angle of the first range from the sensor's x axis, counter-clockwise.
    pub angle_min: f32,
    /// Angle of the last range.
    pub angle_max: f32,
    /// Angle between consecutive ranges.
    pub angle_increment: f32,
    /// Time between measurements.
    pub time_increment: f32,
    /// Time between scans.
    pub scan_time: f32,
    /// Shortest valid range.
    pub range_min: f32,
    /// Longest valid range.
    pub range_max: f32,
    /// Ranges in use in `ranges`, at most [`LASER_SCAN_MAX_RANGES`].
    pub count: u32,
    /// The ranges; entries past `count` are zero. Values outside the valid range (`inf`,
    /// NaN, 0) are kept as the sensor sent them.
    #[message(len = "count")]
    pub ranges: [f32; LASER_SCAN_MAX_RANGES],
}

impl Default for LaserScan {
    fn default() -> Self {
        Self {
            header: SampleHeader::default(),
            stamp_ns: 0,
            angle_min: 0.0,
            angle_max: 0.0,
            angle_increment: 0.0,
            time_increment: 0.0,
            scan_time: 0.0,
            range_min: 0.0,
            range_max: 0.0,
            count: 0,
            ranges: [0.0; LASER_SCAN_MAX_RANGES],
        }
    }
}

impl LaserScan {
    /// The ranges in use.
    pub fn ranges(&self) -> &[f32] {
        &self.ranges[..(self.count as usize).min(LASER_SCAN_MAX_RANGES)]
    }
}

/// Where a robot's odometry puts it and how fast it moves (`nav_msgs/msg/Odometry`
/// without its frame ids and covariances). Units: metres, radians, seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::Odometry")]
pub struct Odometry {
    /// Common header: `timestamp_ns` is when it reached this graph.
    pub header: SampleHeader,
    /// The odometry's own stamp (the ROS header's, ns since the epoch).
    #[message(time)]
    pub stamp_ns: u64,
    /// Position in the odometry frame (x, y, z).
    pub position: [f64; 3],
    /// Orientation as a unit quaternion (x, y, z, w).
    pub orientation: [f64; 4],
    /// Linear velocity in the robot's frame (x, y, z).
    pub linear: [f64; 3],
    /// Angular velocity in the robot's frame (x, y, z).
    pub angular: [f64; 3],
}

impl Odometry {
    /// The heading: the yaw of `orientation`, counter-clockwise from the frame's x axis.
    pub fn heading(&self) -> f64 {
        let [x, y, z, w] = self.orientation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// The orientation of a planar robot with heading `yaw`.
    pub fn planar_orientation(yaw: f64) -> [f64; 4] {
        let (sin, cos) = (yaw / 2.0).sin_cos();
        [0.0, 0.0, sin, cos]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_planar_orientation_reads_back_as_its_heading() {
        for yaw in [0.0, 0.5, -2.0, 3.1] {
            let o = Odometry {
                orientation: Odometry::planar_orientation(yaw),
                ..Odometry::default()
            };
            assert!((o.heading() - yaw).abs() < 1e-12, "{yaw}");
        }
        let s = LaserScan {
            count: 3,
            ..LaserScan::default()
        };
        assert_eq!(s.ranges().len(), 3);
    }
}
