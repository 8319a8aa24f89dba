//! The `zenoh-bridge` role's params: the link's endpoints and the topics it carries.

use serde::Deserialize;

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
    /// How long a lockstep graph's bridge waits at start for the other host to take its
    /// exports, in seconds.
    pub peer_timeout_s: f64,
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
        Ok(())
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
    Ok(ParamTopics {
        publishes: c.import.iter().map(|t| t.topic.clone()).collect(),
        subscribes: c.export.iter().map(|t| t.topic.clone()).collect(),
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
}
