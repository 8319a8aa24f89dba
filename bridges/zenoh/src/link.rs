//! The Zenoh session of a bridge: peer mode, explicit endpoints, no multicast scouting
//! unless asked, and a lost connection retried every second.

use zenoh::Wait;

use crate::config::ZenohBridgeConfig;

/// The link could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// Zenoh refused the configuration or could not listen.
    #[error("zenoh link (listen {listen:?}, connect {connect:?}): {reason}")]
    Open {
        /// The listen endpoints.
        listen: Vec<String>,
        /// The connect endpoints.
        connect: Vec<String>,
        /// What Zenoh said.
        reason: String,
    },
}

/// How soon a lost or refused connection is tried again, ms: first, and at most.
const RETRY_FIRST_MS: u32 = 250;
const RETRY_MAX_MS: u32 = 1000;

fn json_list(list: &[String]) -> String {
    let quoted: Vec<String> = list.iter().map(|e| format!("{e:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// The Zenoh configuration of `config`'s link.
pub fn zenoh_config(config: &ZenohBridgeConfig) -> Result<zenoh::Config, String> {
    let mut c = zenoh::Config::default();
    let retry = format!(
        "{{ period_init_ms: {RETRY_FIRST_MS}, period_max_ms: {RETRY_MAX_MS}, period_increase_factor: 2 }}"
    );
    let settings = [
        ("mode", format!("{:?}", config.mode.as_str())),
        ("listen/endpoints", json_list(&config.listen)),
        ("connect/endpoints", json_list(&config.connect)),
        ("connect/retry", retry),
        (
            "scouting/multicast/enabled",
            config.multicast_scouting.to_string(),
        ),
    ];
    for (key, value) in settings {
        c.insert_json5(key, &value)
            .map_err(|e| format!("{key} = {value}: {e}"))?;
    }
    Ok(c)
}

/// Opens the session. Returns at once: a peer that is not up yet is connected to when it
/// comes, and a lost one again; only a bad endpoint or one that cannot be listened on
/// fails here.
pub fn open(config: &ZenohBridgeConfig) -> Result<zenoh::Session, LinkError> {
    let fail = |reason: String| LinkError::Open {
        listen: config.listen.clone(),
        connect: config.connect.clone(),
        reason,
    };
    let c = zenoh_config(config).map_err(fail)?;
    zenoh::open(c).wait().map_err(|e| fail(e.to_string()))
}
