//! The `zenoh-bridge` role's params: the link's endpoints and the topics it carries.

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::ros2::codec::RosMessage;

use reflex_runtime::role::{ParamTopics, Params, parse_params};

/// Topics that never come from another host unless the graph says so on the import
/// (`safety_override = true`): what drives the actuators, the e-stop, and the launcher's
/// own streams. A remote learner's commands come in on `learner/command` and go through
/// this host's supervisor like any learner's.
pub const SAFETY_TOPICS: &[&str] = &["actuator/command", "safety/estop"];

/// Whether `topic` is kept on its host unless an import overrides it explicitly.
pub fn is_safety_topic(topic: &str) -> bool {
    SAFETY_TOPICS.contains(&topic) || topic.starts_with("graph/")
}

/// One topic carried over the link.
#[derive(Debug, Clone, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BridgedTopic {
    /// The topic, as this graph names it (`trailer/state`).
    pub topic: String,
    /// Send only every n-th sample (exports; 1: all). Downsampling is for realtime
    /// viewing streams: a lockstep loop waits for every tick.
    #[serde(default = "one")]
    pub every: u32,
    /// Allow importing a topic that normally never comes from another host
    /// (`actuator/command`, `safety/estop`, `graph/*`); `reflex check` warns about it.
    #[serde(default)]
    pub safety_override: bool,
}

fn one() -> u32 {
    1
}

/// `zenoh-bridge` params.
#[derive(Debug, Clone, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohBridgeConfig {
    /// Endpoints this host listens on for the other host, `tcp/HOST:PORT`
    /// (e.g. `tcp/0.0.0.0:7447`).
    pub listen: Vec<String>,
    /// Endpoints of the other host to connect to, `tcp/HOST:PORT`; a lost connection is
    /// retried every second.
    pub connect: Vec<String>,
    /// Also find peers by UDP multicast scouting (off: only the endpoints above).
    pub multicast_scouting: bool,
    /// The domain the other host's graph runs in, which prefixes the keys of imported
    /// topics (`reflex/<domain>/<topic>`); by default this graph's own, as on two hosts.
    pub peer_domain: Option<String>,
    /// Topics sent to the other host.
    pub export: Vec<BridgedTopic>,
    /// Topics taken from the other host and published here.
    pub import: Vec<BridgedTopic>,
    /// How long the bridge waits at start, in seconds: in lockstep, for the other host to
    /// take its exports; with `ros2.subscribe`, for each ROS 2 topic's first sample.
    pub peer_timeout_s: f64,
    /// The session's Zenoh mode: `peer`, or `client` to reach everything through a
    /// router (a ROS 2 robot's `rmw_zenohd`, from another host).
    pub mode: SessionMode,
    /// ROS 2 topics (rmw_zenoh, ROS 2 Jazzy) this graph drives and reads.
    pub ros2: Option<Ros2Config>,
}

/// A Zenoh session's mode.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum SessionMode {
    /// Talks to its peers directly.
    #[default]
    Peer,
    /// Talks only to the router it connects to.
    Client,
}

impl SessionMode {
    /// As Zenoh's configuration spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Peer => "peer",
            Self::Client => "client",
        }
    }
}

/// The ROS 2 side of a link: the node `ros2 node list` shows, and its topics.
#[derive(Debug, Clone, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Config {
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u32,
    /// The node's name in the ROS graph.
    pub node_name: String,
    /// The node's namespace.
    pub namespace: String,
    /// reflex topics published as ROS 2 topics.
    pub publish: Vec<RosPublish>,
    /// ROS 2 topics published into this graph.
    pub subscribe: Vec<RosSubscribe>,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            domain_id: 0,
            node_name: "reflex_link".into(),
            namespace: "/".into(),
            publish: Vec::new(),
            subscribe: Vec::new(),
        }
    }
}

/// A reflex topic sent as a ROS 2 topic.
#[derive(Debug, Clone, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RosPublish {
    /// The reflex topic (`actuator/applied`).
    pub topic: String,
    /// The ROS 2 topic (`/cmd_vel`).
    pub ros_topic: String,
    /// Its ROS 2 type: `geometry_msgs/msg/Twist` or `geometry_msgs/msg/TwistStamped`
    /// from any sample's number fields, or `sensor_msgs/msg/LaserScan` /
    /// `nav_msgs/msg/Odometry` from `reflex::LaserScan` / `reflex::Odometry`.
    pub ros_type: String,
    /// For a twist: which field of the reflex sample gives each component
    /// (`{ "linear.x" = "linear_velocity", "angular.z" = "angular_velocity" }`); the
    /// others are 0.
    #[serde(default)]
    pub fields: BTreeMap<String, String>,
    /// The header's frame id, for stamped types.
    #[serde(default)]
    pub frame_id: String,
    /// For a twist: a zero twist is sent when no sample came for this long, and when the
    /// graph stops, so that the robot never keeps driving on a command nobody renews.
    /// Default: 2.5 periods of the graph's rate.
    #[serde(default)]
    pub stop_after_ms: Option<f64>,
}

/// A ROS 2 topic published into this graph.
#[derive(Debug, Clone, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RosSubscribe {
    /// The ROS 2 topic (`/scan`).
    pub ros_topic: String,
    /// Its ROS 2 type: `sensor_msgs/msg/LaserScan` or `nav_msgs/msg/Odometry`.
    pub ros_type: String,
    /// The reflex topic it is published on (`robot/scan`), of type `reflex::LaserScan`
    /// or `reflex::Odometry`.
    pub topic: String,
}

impl Ros2Config {
    fn validate(&self) -> Result<(), String> {
        if self.node_name.is_empty() || self.node_name.contains('/') {
            return Err(format!(
                "ros2.node_name: {:?} is not a ROS node name",
                self.node_name
            ));
        }
        for (i, p) in self.publish.iter().enumerate() {
            let at = format!("ros2.publish[{i}]");
            check_ros_topic(&at, &p.ros_topic)?;
            let m = RosMessage::parse(&p.ros_type).map_err(|e| format!("{at}.ros_type: {e}"))?;
            let twist = matches!(m, RosMessage::Twist | RosMessage::TwistStamped);
            if twist == p.fields.is_empty() {
                return Err(if twist {
                    format!(
                        "{at}.fields: say which fields of {:?} make the twist, e.g. {{ \"linear.x\" = \"linear_velocity\", \"angular.z\" = \"angular_velocity\" }}",
                        p.topic
                    )
                } else {
                    format!(
                        "{at}.fields: only a twist is made from fields; {} is sent from reflex::{}",
                        p.ros_type,
                        m.ros_type().name
                    )
                });
            }
            if p.stop_after_ms.is_some_and(|ms| ms.is_nan() || ms <= 0.0) {
                return Err(format!("{at}.stop_after_ms: not a positive number of ms"));
            }
        }
        for (i, s) in self.subscribe.iter().enumerate() {
            let at = format!("ros2.subscribe[{i}]");
            check_ros_topic(&at, &s.ros_topic)?;
            let m = RosMessage::parse(&s.ros_type).map_err(|e| format!("{at}.ros_type: {e}"))?;
            if m.copy_type().is_none() {
                return Err(format!(
                    "{at}.ros_type: {} is sent to a robot, not read from one (sensor_msgs/msg/LaserScan, nav_msgs/msg/Odometry)",
                    s.ros_type
                ));
            }
            if is_safety_topic(&s.topic) {
                return Err(format!(
                    "{at}.topic: {:?} is never fed from outside the graph",
                    s.topic
                ));
            }
        }
        Ok(())
    }
}

/// A ROS 2 topic name: absolute, no empty parts.
fn check_ros_topic(at: &str, t: &str) -> Result<(), String> {
    let ok = t.starts_with('/')
        && t.len() > 1
        && !t.ends_with('/')
        && !t.contains("//")
        && t.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/');
    if ok {
        Ok(())
    } else {
        Err(format!(
            "{at}.ros_topic: {t:?} is not an absolute ROS 2 topic name (/cmd_vel)"
        ))
    }
}

impl Default for ZenohBridgeConfig {
    fn default() -> Self {
        Self {
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            peer_domain: None,
            export: Vec::new(),
            import: Vec::new(),
            peer_timeout_s: 30.0,
            mode: SessionMode::Peer,
            ros2: None,
        }
    }
}

/// Checks one endpoint: only TCP is built in.
fn check_endpoint(field: &str, e: &str) -> Result<(), String> {
    let addr = e.strip_prefix("tcp/").ok_or_else(|| {
        format!("{field}: {e:?} is not a tcp/HOST:PORT endpoint (reflex's Zenoh link is built with TCP only)")
    })?;
    let port = addr
        .rsplit_once(':')
        .map(|(host, port)| (host, port.parse::<u16>()));
    match port {
        Some((host, Ok(_))) if !host.is_empty() => Ok(()),
        _ => Err(format!(
            "{field}: {e:?} needs a host and a port, tcp/HOST:PORT"
        )),
    }
}

impl Params for ZenohBridgeConfig {
    fn validate(&self) -> Result<(), String> {
        for (i, e) in self.listen.iter().enumerate() {
            check_endpoint(&format!("listen[{i}]"), e)?;
        }
        for (i, e) in self.connect.iter().enumerate() {
            check_endpoint(&format!("connect[{i}]"), e)?;
        }
        if self.listen.is_empty() && self.connect.is_empty() && !self.multicast_scouting {
            return Err("listen, connect: a bridge needs an endpoint to listen on or to connect to (or multicast_scouting = true)".into());
        }
        if self.mode == SessionMode::Client && (!self.listen.is_empty() || self.connect.is_empty())
        {
            return Err("mode = \"client\": a client connects to a router (connect = [\"tcp/ROBOT:7447\"]) and listens on nothing".into());
        }
        if self.peer_timeout_s.is_nan() || self.peer_timeout_s <= 0.0 {
            return Err(format!(
                "peer_timeout_s: {} is not a positive number of seconds",
                self.peer_timeout_s
            ));
        }
        for (list, key) in [(&self.export, "export"), (&self.import, "import")] {
            for (i, t) in list.iter().enumerate() {
                if t.every == 0 {
                    return Err(format!(
                        "{key}[{i}].every: 0; send every n-th sample, n ≥ 1"
                    ));
                }
                if list[..i].iter().any(|o| o.topic == t.topic) {
                    return Err(format!("{key}[{i}].topic: {:?} is listed twice", t.topic));
                }
            }
        }
        for (i, t) in self.import.iter().enumerate() {
            if is_safety_topic(&t.topic) && !t.safety_override {
                return Err(format!(
                    "import[{i}]: {:?} stays on this host: imported, it would bypass this host's safety layer; a remote learner sends learner/command. Set safety_override = true on this import if it is really meant",
                    t.topic
                ));
            }
            if t.every != 1 {
                return Err(format!(
                    "import[{i}].every: downsampling is done where a topic is exported"
                ));
            }
            if self.export.iter().any(|e| e.topic == t.topic) {
                return Err(format!("import[{i}].topic: {:?} is exported too", t.topic));
            }
        }
        self.ros2.as_ref().map_or(Ok(()), Ros2Config::validate)
    }
}

impl ZenohBridgeConfig {
    /// The imports that override the safety rule, for `reflex check`'s warning.
    pub fn safety_overrides(&self) -> impl Iterator<Item = &str> {
        self.import
            .iter()
            .filter(|t| t.safety_override)
            .map(|t| t.topic.as_str())
    }
}

/// The topics a bridge node's params name: its imports it publishes into the graph, its
/// exports it subscribes to.
pub fn topics_from_params(params: &toml::Table) -> Result<ParamTopics, String> {
    let c: ZenohBridgeConfig = parse_params(params)?;
    let ros = c.ros2.unwrap_or_default();
    Ok(ParamTopics {
        publishes: (c.import.iter().map(|t| &t.topic))
            .chain(ros.subscribe.iter().map(|t| &t.topic))
            .cloned()
            .collect(),
        subscribes: (c.export.iter().map(|t| &t.topic))
            .chain(ros.publish.iter().map(|t| &t.topic))
            .cloned()
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ZenohBridgeConfig, String> {
        let c: ZenohBridgeConfig = parse_params(&toml::from_str(text).unwrap())?;
        c.validate().map(|()| c)
    }

    #[test]
    fn a_bridge_names_its_endpoints_and_topics() {
        let c = parse(
            r#"connect = ["tcp/127.0.0.1:7447"]
               export = [{ topic = "learner/command" }]
               import = [{ topic = "trailer/state" }]"#,
        )
        .unwrap();
        assert_eq!(c.export[0].every, 1);
        assert!(!c.multicast_scouting, "scouting is off by default");
    }

    #[test]
    fn bad_endpoints_are_named() {
        let e = parse(r#"listen = ["udp/0.0.0.0:7447"]"#).unwrap_err();
        assert!(e.contains("listen[0]") && e.contains("TCP only"), "{e}");
        let e = parse(r#"connect = ["tcp/robot"]"#).unwrap_err();
        assert!(e.contains("connect[0]") && e.contains("HOST:PORT"), "{e}");
        let e = parse(r#"connect = ["tcp/robot:99999"]"#).unwrap_err();
        assert!(e.contains("connect[0]"), "{e}");
        let e = parse("export = []").unwrap_err();
        assert!(e.contains("needs an endpoint"), "{e}");
    }

    #[test]
    fn safety_topics_are_imported_only_when_the_graph_says_so() {
        for topic in ["actuator/command", "safety/estop", "graph/control"] {
            let text = format!("connect = [\"tcp/h:1\"]\nimport = [{{ topic = \"{topic}\" }}]");
            let e = parse(&text).unwrap_err();
            assert!(
                e.contains("import[0]") && e.contains("safety_override"),
                "{e}"
            );
            let text = format!(
                "connect = [\"tcp/h:1\"]\nimport = [{{ topic = \"{topic}\", safety_override = true }}]"
            );
            let c = parse(&text).unwrap();
            assert_eq!(c.safety_overrides().collect::<Vec<_>>(), [topic]);
        }
        parse("connect = [\"tcp/h:1\"]\nimport = [{ topic = \"learner/command\" }]").unwrap();
    }

    #[test]
    fn params_name_the_topics_for_the_graph_check() {
        let t = topics_from_params(
            &toml::from_str(
                r#"connect = ["tcp/h:1"]
                   export = [{ topic = "a/x" }]
                   import = [{ topic = "b/y" }]"#,
            )
            .unwrap(),
        )
        .unwrap();
        assert_eq!(t.publishes, ["b/y"]);
        assert_eq!(t.subscribes, ["a/x"]);
    }

    #[test]
    fn ros2_entries_are_checked_and_name_their_field() {
        let robot = r#"connect = ["tcp/localhost:7447"]
            [ros2]
            [[ros2.publish]]
            topic = "actuator/applied"
            ros_topic = "/cmd_vel"
            ros_type = "geometry_msgs/msg/TwistStamped"
            fields = { "linear.x" = "linear_velocity" }
            [[ros2.subscribe]]
            ros_topic = "/scan"
            ros_type = "sensor_msgs/msg/LaserScan"
            topic = "robot/scan""#;
        let c = parse(robot).unwrap();
        let ros = c.ros2.as_ref().unwrap();
        assert_eq!((ros.domain_id, ros.node_name.as_str()), (0, "reflex_link"));
        let t = topics_from_params(&toml::from_str(robot).unwrap()).unwrap();
        assert_eq!(
            (t.publishes, t.subscribes),
            (
                vec!["robot/scan".to_string()],
                vec!["actuator/applied".to_string()]
            )
        );
        for (from, to, want) in [
            ("\"/cmd_vel\"", "\"cmd_vel\"", "ros2.publish[0].ros_topic"),
            (
                "geometry_msgs/msg/TwistStamped",
                "std_msgs/msg/String",
                "ros2.publish[0].ros_type",
            ),
            (
                "fields = { \"linear.x\" = \"linear_velocity\" }",
                "",
                "ros2.publish[0].fields",
            ),
            (
                "sensor_msgs/msg/LaserScan",
                "geometry_msgs/msg/Twist",
                "ros2.subscribe[0].ros_type",
            ),
            (
                "\"robot/scan\"",
                "\"actuator/command\"",
                "ros2.subscribe[0].topic",
            ),
            (
                "connect = [\"tcp/localhost:7447\"]",
                "mode = \"client\"\nlisten = [\"tcp/0.0.0.0:1\"]",
                "client",
            ),
        ] {
            let e = parse(&robot.replace(from, to)).unwrap_err();
            assert!(e.contains(want), "{from} -> {to}: {e}");
        }
    }
}
