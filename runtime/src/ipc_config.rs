//! Which iceoryx2 configuration every reflex process uses.
//!
//! iceoryx2 keeps its node and service bookkeeping under a root directory, by default
//! `/tmp/iceoryx2/`, and fsyncs some of those files whenever a process joins (node
//! details, port tags, service descriptions). On a robot computer `/tmp` is usually a
//! disk, and while the recorder is streaming to that disk an fsync can take seconds: a
//! learner started for a hot-swap then misses its deadline and the swap rolls back. reflex
//! therefore keeps the root on tmpfs ([`DEFAULT_ROOT_PATH`]), where fsync costs nothing.
//!
//! All processes of a graph must agree on the configuration, or they cannot see each
//! other's services. The launcher's children inherit [`IPC_CONFIG_ENV`]; tools in other
//! languages (the `iox2` CLI, Python taps) pick up the repository's `config/iceoryx2.toml`,
//! which holds the same settings, when started from the repository root.

use std::sync::OnceLock;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// Environment variable naming an iceoryx2 TOML config file that replaces reflex's default.
pub const IPC_CONFIG_ENV: &str = "REFLEX_IPC_CONFIG";

/// iceoryx2's root directory when [`IPC_CONFIG_ENV`] is unset: on tmpfs, see the module docs.
pub const DEFAULT_ROOT_PATH: &str = "/dev/shm/iceoryx2/";

/// The configuration could not be loaded.
#[derive(Debug, Clone, thiserror::Error)]
pub enum IpcConfigError {
    /// The file named by [`IPC_CONFIG_ENV`] is missing or invalid.
    #[error("{IPC_CONFIG_ENV}={path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What iceoryx2 said.
        reason: String,
    },
}

/// Publishers that can leave a topic with samples a subscriber has not read yet and still
/// have those delivered (iceoryx2's expired-connection buffer; beyond it, iceoryx2 warns
/// and drops the unread samples of the publishers that left). iceoryx2's default is 128,
/// and every `receive` walks that many slots plus the topic's publishers: 6 % of a
/// lockstep tick's CPU, against 3 % with 16 (`perf record`, 2026-12-18). Twice
/// [`crate::topics::MAX_NODES`]: a topic of reflex's admits at most 16 publishers
/// (`graph/status`), so all of them can leave at once, at the end of a run, with as many
/// earlier incarnations (restarts, swaps) still unread, without losing a sample. A
/// per-process setting: it need not match across processes.
pub const EXPIRED_CONNECTIONS: usize = 2 * crate::topics::MAX_NODES;

// The buffer must hold the samples a subscriber may have borrowed (iceoryx2 raises a
// smaller one to that, with a warning).
const _: () = assert!(EXPIRED_CONNECTIONS >= crate::topic::SUBSCRIBER_MAX_BORROWED);

/// reflex's default: iceoryx2's defaults with the root moved to [`DEFAULT_ROOT_PATH`] and
/// the expired-connection buffer cut to [`EXPIRED_CONNECTIONS`].
pub fn default_config() -> Config {
    let mut config = Config::default();
    // The constant is a valid absolute path, so this cannot fail.
    if let Ok(root) = iceoryx2::prelude::Path::new(DEFAULT_ROOT_PATH.as_bytes()) {
        config.global.set_root_path(&root);
    }
    config
        .defaults
        .publish_subscribe
        .subscriber_expired_connection_buffer = EXPIRED_CONNECTIONS;
    config
}

/// Loads an iceoryx2 TOML config file.
pub fn config_from_file(path: &str) -> Result<Config, IpcConfigError> {
    let err = |reason: String| IpcConfigError::File {
        path: path.to_string(),
        reason,
    };
    if !std::path::Path::new(path).is_file() {
        return Err(err("no such file".into()));
    }
    let file = FilePath::new(path.as_bytes()).map_err(|e| err(format!("{e:?}")))?;
    Config::from_file(&file).map_err(|e| err(format!("{e:?}")))
}

/// The configuration of this process, resolved once: the file named by [`IPC_CONFIG_ENV`]
/// if set, else [`default_config`].
pub fn ipc_config() -> Result<&'static Config, IpcConfigError> {
    static CONFIG: OnceLock<Result<Config, IpcConfigError>> = OnceLock::new();
    CONFIG
        .get_or_init(|| match std::env::var(IPC_CONFIG_ENV) {
            Ok(path) if !path.is_empty() => config_from_file(&path),
            _ => Ok(default_config()),
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// Who can reach a graph's topics, for `reflex check` and the safety docs: every process
/// of the Unix user the graph runs as (iceoryx2's files are that user's, mode 0600), and
/// nobody else. What such a process may publish is bounded by the topics' publisher
/// limits: `actuator/command` admits only the supervisor, and the launcher holds the
/// spare slot of `learner/command` while no hot-swap needs it.
pub fn who_may_connect() -> String {
    // SAFETY: getuid has no preconditions and cannot fail.
    let uid = unsafe { libc::getuid() };
    let user = nix::unistd::User::from_uid(nix::unistd::Uid::from_raw(uid))
        .ok()
        .flatten()
        .map_or_else(
            || format!("uid {uid}"),
            |u| format!("{} (uid {uid})", u.name),
        );
    format!(
        "who may connect: any process of user {user} can subscribe to this graph's topics and publish where a publisher slot is free (actuator/command admits only the supervisor; the launcher holds learner/command's spare slot between swaps); other users cannot (iceoryx2's files are mode 0600); to keep your other processes out, run the graph as a Unix user of its own (docs/safety.md)"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_root_is_on_tmpfs_path() {
        let config = default_config();
        assert_eq!(config.global.root_path().to_string(), DEFAULT_ROOT_PATH);
    }

    #[test]
    fn shipped_config_file_matches_the_default() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/iceoryx2.toml");
        let shipped = config_from_file(path).expect("config/iceoryx2.toml loads");
        assert_eq!(
            shipped.global.root_path().to_string(),
            default_config().global.root_path().to_string()
        );
        assert_eq!(shipped.global.prefix, default_config().global.prefix);
        let expired = |c: &Config| {
            c.defaults
                .publish_subscribe
                .subscriber_expired_connection_buffer
        };
        assert_eq!(expired(&shipped), expired(&default_config()));
    }

    #[test]
    fn every_publisher_of_a_framework_topic_fits_the_expired_connection_buffer() {
        let specs = crate::topics::FRAMEWORK
            .iter()
            .map(|e| &e.spec)
            .chain(crate::topics::ACTUATION.iter());
        for spec in specs {
            assert!(
                spec.max_publishers <= EXPIRED_CONNECTIONS,
                "{}: {} publishers",
                spec.name,
                spec.max_publishers
            );
        }
    }

    #[test]
    fn missing_file_is_named_in_the_error() {
        let e = config_from_file("/nonexistent/reflex.toml").unwrap_err();
        assert!(e.to_string().contains("/nonexistent/reflex.toml"), "{e}");
    }
}
