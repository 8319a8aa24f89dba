//! rmw_zenoh's wire format (ROS 2 Jazzy), for a link that drives a ROS 2 robot through its
//! own topics: data keys, the sample attachment, liveliness tokens and QoS strings.
//! Sources and open questions: docs/design/ros2-link-research.md. The CDR payloads are
//! the `cdr` crate's (the recorder's ROS 2 encoding, checked against the official readers).
//!
//! - [`codec`]: the messages (Twist, TwistStamped, LaserScan, Odometry) to and from
//!   reflex samples;
//! - [`endpoints`]: a bridge's ROS 2 node, its publishers and subscriptions.

pub mod codec;
pub mod endpoints;

/// A ROS 2 message type as rmw_zenoh names it: package, name and RIHS01 type hash.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosType {
    /// The package (`geometry_msgs`).
    pub package: &'static str,
    /// The message name (`Twist`).
    pub name: &'static str,
    /// `RIHS01_` and 64 hex digits (REP 2016).
    pub hash: &'static str,
}

/// `geometry_msgs/msg/Twist` (hash from the rosidl type description; research note §1).
pub const TWIST: RosType = RosType {
    package: "geometry_msgs",
    name: "Twist",
    hash: "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
};

/// `geometry_msgs/msg/TwistStamped`: TurtleBot3's `/cmd_vel` on Jazzy by default.
pub const TWIST_STAMPED: RosType = RosType {
    package: "geometry_msgs",
    name: "TwistStamped",
    hash: "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
};

/// `sensor_msgs/msg/LaserScan`.
pub const LASER_SCAN: RosType = RosType {
    package: "sensor_msgs",
    name: "LaserScan",
    hash: "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
};

/// `nav_msgs/msg/Odometry`.
pub const ODOMETRY: RosType = RosType {
    package: "nav_msgs",
    name: "Odometry",
    hash: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
};

impl RosType {
    /// The DDS-style name rmw_zenoh puts in keys: `geometry_msgs::msg::dds_::Twist_`.
    pub fn dds_name(&self) -> String {
        format!("{}::msg::dds_::{}_", self.package, self.name)
    }
}

/// The data key of `topic` (`/cmd_vel`) of type `ty` in ROS domain `domain`: one leading
/// and one trailing `/` dropped, inner ones kept.
pub fn data_key(domain: u32, topic: &str, ty: &RosType) -> String {
    let t = topic.strip_prefix('/').unwrap_or(topic);
    let t = t.strip_suffix('/').unwrap_or(t);
    format!("{domain}/{t}/{}/{}", ty.dds_name(), ty.hash)
}

/// rmw_zenoh's attachment: 33 bytes, no key strings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RmwAttachment {
    /// Per publisher, from 1.
    pub sequence: i64,
    /// Source time, ns since the epoch.
    pub timestamp_ns: i64,
    /// The publisher's GID.
    pub gid: [u8; 16],
}

impl RmwAttachment {
    /// `i64` LE, `i64` LE, then the GID as a zenoh-ext sequence: its LEB128 length (16,
    /// one byte) and the bytes.
    pub fn encode(&self) -> [u8; 33] {
        let mut out = [0u8; 33];
        out[..8].copy_from_slice(&self.sequence.to_le_bytes());
        out[8..16].copy_from_slice(&self.timestamp_ns.to_le_bytes());
        out[16] = 16;
        out[17..].copy_from_slice(&self.gid);
        out
    }

    /// Reads one; `None` if it is not 33 bytes with a 16-byte GID.
    pub fn decode(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != 33 || bytes[16] != 16 {
            return None;
        }
        let i64_at = |at: usize| bytes[at..at + 8].try_into().ok().map(i64::from_le_bytes);
        Some(Self {
            sequence: i64_at(0)?,
            timestamp_ns: i64_at(8)?,
            gid: bytes[17..].try_into().ok()?,
        })
    }
}

/// Reliability and durability codes of `rmw/types.h`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    /// 1.
    Reliable = 1,
    /// 2.
    BestEffort = 2,
}

/// Durability codes of `rmw/types.h`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// 1.
    TransientLocal = 1,
    /// 2.
    Volatile = 2,
}

/// The QoS of an endpoint, the part reflex sets (keep-last history; deadline, lifespan
/// and liveliness at rmw_zenoh's defaults).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// Keep-last depth.
    pub depth: u32,
}

/// rmw_zenoh's defaults, which its QoS strings leave out: reliable, volatile, depth 42.
const DEFAULT_QOS: Qos = Qos {
    reliability: Reliability::Reliable,
    durability: Durability::Volatile,
    depth: 42,
};

impl Qos {
    /// `rclcpp::QoS(KeepLast(10))`: what TurtleBot3 uses for `/cmd_vel` and `/odom`.
    pub const KEEP_LAST_10: Qos = Qos {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        depth: 10,
    };
    /// `SensorDataQoS`: best effort, depth 5 (TurtleBot3's `/scan`).
    pub const SENSOR_DATA: Qos = Qos {
        reliability: Reliability::BestEffort,
        durability: Durability::Volatile,
        depth: 5,
    };

    /// The token's QoS chunk, `R:D:H,depth:DL:LS:LIV`, a field written only when it is
    /// not rmw_zenoh's default.
    pub fn keyexpr(&self) -> String {
        let differs = |same: bool, v: u32| if same { String::new() } else { v.to_string() };
        let r = differs(
            self.reliability == DEFAULT_QOS.reliability,
            self.reliability as u32,
        );
        let d = differs(
            self.durability == DEFAULT_QOS.durability,
            self.durability as u32,
        );
        let depth = differs(self.depth == DEFAULT_QOS.depth, self.depth);
        format!("{r}:{d}:,{depth}:,:,:,,")
    }
}

/// `/` becomes `%` in every part of a liveliness token; an empty part is `%` too.
fn mangle(part: &str) -> String {
    if part.is_empty() {
        "%".into()
    } else {
        part.replace('/', "%")
    }
}

/// What a liveliness token announces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A node (`NN`).
    Node,
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
}

impl EntityKind {
    fn code(self) -> &'static str {
        match self {
            Self::Node => "NN",
            Self::Publisher => "MP",
            Self::Subscription => "MS",
        }
    }
}

/// The node a token belongs to: its session's id and place in the ROS graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosNode {
    /// ROS domain.
    pub domain: u32,
    /// The Zenoh session id, as its `Display` writes it.
    pub zid: String,
    /// The node's entity id.
    pub id: u32,
    /// Enclave (`/` by default).
    pub enclave: String,
    /// Namespace (`/` at the root).
    pub namespace: String,
    /// Node name.
    pub name: String,
}

impl RosNode {
    fn prefix(&self, id: u32, kind: EntityKind) -> String {
        format!(
            "@ros2_lv/{}/{}/{}/{id}/{}/{}/{}/{}",
            self.domain,
            self.zid,
            self.id,
            kind.code(),
            mangle(&self.enclave),
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }

    /// The node's own token, which `ros2 node list` reads.
    pub fn node_token(&self) -> String {
        self.prefix(self.id, EntityKind::Node)
    }

    /// The token of endpoint `id` of this node on `topic`, which `ros2 topic list` reads.
    pub fn endpoint_token(
        &self,
        id: u32,
        kind: EntityKind,
        topic: &str,
        ty: &RosType,
        qos: &Qos,
    ) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.prefix(id, kind),
            mangle(topic),
            mangle(&ty.dds_name()),
            mangle(ty.hash),
            qos.keyexpr()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.split_whitespace().collect();
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    #[test]
    fn data_keys_follow_rmw_zenoh() {
        // Verbatim in an ESP32 zenoh demo's default KEYEXPR (research note §1).
        assert_eq!(
            data_key(0, "/cmd_vel", &TWIST),
            "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
        );
        // Inner slashes stay; one leading and one trailing slash go.
        assert!(
            data_key(7, "/tb3/scan/", &LASER_SCAN)
                .starts_with("7/tb3/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_")
        );
        assert_eq!(ODOMETRY.dds_name(), "nav_msgs::msg::dds_::Odometry_");
    }

    #[test]
    fn the_attachment_reads_a_captured_exchange() {
        // Captured from a live rmw_zenoh_cpp peer (dora's fixture
        // attachment-real-humble.hex; research note §2).
        let bytes = hex("d800000000000000 34dae10162f8c418 10 f07168d3856ce9f689254cbed6252151");
        let a = RmwAttachment::decode(&bytes).unwrap();
        assert_eq!(a.sequence, 216);
        assert_eq!(a.timestamp_ns, 1_784_824_452_167_621_172);
        assert_eq!(a.gid[0], 0xf0);
        assert_eq!(a.encode().to_vec(), bytes);
        assert!(RmwAttachment::decode(&bytes[..32]).is_none());
    }

    #[test]
    fn tokens_mangle_names_and_write_only_qos_that_differs() {
        // Captured token (dora's liveliness-token-real-humble.txt): a transient-local
        // publisher of depth 1 on /chatter, in the root namespace and default enclave.
        let cli = RosNode {
            domain: 0,
            zid: "9ca0f8facf84ffb1e6bfa4f2500889f0".into(),
            id: 0,
            enclave: "/".into(),
            namespace: "/".into(),
            name: "_ros2cli_712".into(),
        };
        let string = RosType {
            package: "std_msgs",
            name: "String",
            hash: "TypeHashNotSupported",
        };
        let qos = Qos {
            reliability: Reliability::Reliable,
            durability: Durability::TransientLocal,
            depth: 1,
        };
        assert_eq!(
            cli.endpoint_token(3, EntityKind::Publisher, "/chatter", &string, &qos),
            "@ros2_lv/0/9ca0f8facf84ffb1e6bfa4f2500889f0/0/3/MP/%/%/_ros2cli_712/%chatter/std_msgs::msg::dds_::String_/TypeHashNotSupported/:1:,1:,:,:,,"
        );
        assert_eq!(Qos::KEEP_LAST_10.keyexpr(), "::,10:,:,:,,");
        assert_eq!(Qos::SENSOR_DATA.keyexpr(), "2::,5:,:,:,,");
        assert_eq!(
            cli.node_token(),
            "@ros2_lv/0/9ca0f8facf84ffb1e6bfa4f2500889f0/0/0/NN/%/%/_ros2cli_712"
        );
    }

    #[test]
    fn a_twist_is_the_cdr_ros_2_reads() {
        #[derive(serde::Serialize)]
        struct Vector3 {
            x: f64,
            y: f64,
            z: f64,
        }
        #[derive(serde::Serialize)]
        struct Twist {
            linear: Vector3,
            angular: Vector3,
        }
        let t = Twist {
            linear: Vector3 {
                x: 0.2,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: -0.5,
            },
        };
        let bytes = cdr::serialize::<_, _, cdr::CdrLe>(&t, cdr::Infinite).unwrap();
        // The research note's hand-computed 52 bytes (§4): encapsulation 00 01 00 00,
        // then six little-endian f64.
        let want = hex("00010000 9a9999999999c93f 0000000000000000 0000000000000000
             0000000000000000 0000000000000000 000000000000e0bf");
        assert_eq!(bytes, want);
    }
}
