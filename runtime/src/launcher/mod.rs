//! The launcher: starts every node of a graph as its own process, waits until all are ready,
//! starts the clock, supervises exits, restarts and hot-swaps, shows progress, shuts the graph
//! down in reverse order and writes the run directory.
//!
//! Each part is a unit of its own: a node's process and how it starts and stops
//! ([`process`]), a swap in progress ([`hot_swap`]), the run and its phases ([`run`]:
//! start, supervise, stop), progress ([`progress`]) and the summary ([`report`]).

mod hot_swap;
mod process;
mod progress;
mod report;
mod run;
mod spare_slots;

use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use crate::graph::Graph;
use crate::summary::RunSummary;

/// The validated graph the node processes start from (see [`Graph::image`]).
pub const GRAPH_IMAGE_FILE: &str = "graph.json";

/// The run directory's topic table (the graph's [`crate::graph::GraphTopic`]s, JSON).
pub const TOPICS_FILE: &str = "topics.json";

/// What a run did, written into the run directory at its end.
pub const SUMMARY_FILE: &str = "summary.json";

/// How long `reflex launch` lets a node take to exit after SIGTERM before it is killed
/// ([`LaunchOptions::stop_timeout`]).
pub const STOP_TIMEOUT: Duration = Duration::from_secs(5);

/// Source index the launcher stamps on its samples.
pub const LAUNCHER_SOURCE: u32 = u32::MAX;

/// Errors that stop a launch before or while it runs.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The run directory could not be created or written.
    #[error("run directory {path}: {reason}")]
    RunDir {
        /// The path.
        path: String,
        /// Why.
        reason: String,
    },
    /// A graph is already running in this domain.
    #[error(
        "a graph is already running in domain {domain:?} (its launcher owns {topic}); stop it or pass --domain"
    )]
    DomainBusy {
        /// The domain.
        domain: String,
        /// The control topic.
        topic: String,
    },
    /// iceoryx2 set-up failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// A node process could not be started.
    #[error("cannot start node {node:?} ({program}): {reason}")]
    Spawn {
        /// Node name.
        node: String,
        /// The program.
        program: String,
        /// Why.
        reason: String,
    },
    /// A node failed during start-up.
    #[error("node {node:?} {status} before it was ready; last lines of {log}:\n{tail}")]
    StartupFailed {
        /// Node name.
        node: String,
        /// How it ended.
        status: String,
        /// Its log file.
        log: String,
        /// The end of its log.
        tail: String,
    },
    /// Nodes did not report ready in time.
    #[error("nodes not ready after {0:?}: {1}")]
    StartupTimeout(Duration, String),
}

/// How to launch a graph.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// The validated graph.
    pub graph: Graph,
    /// iceoryx2 domain; defaults to the graph name.
    pub domain: Option<String>,
    /// Run directory; defaults to `runs/<graph>-<timestamp>`.
    pub out_dir: Option<PathBuf>,
    /// The node executable for built-in roles (normally the running `reflex`).
    pub node_exe: PathBuf,
    /// How long nodes may take to report ready.
    pub startup_timeout: Duration,
    /// How long a node may take to exit after SIGTERM before it is killed.
    pub stop_timeout: Duration,
    /// Print nothing but errors.
    pub quiet: bool,
}

/// How a run ended.
pub(crate) enum RunEnd {
    Completed,
    Interrupted,
    NodeFailed(String),
}

/// Launches the graph and runs it to the end. Returns the summary, also written to
/// `<run dir>/summary.json`. A node failure is reported in `end_reason`, not as an error,
/// so that the run directory is always complete.
pub fn launch(opts: &LaunchOptions) -> Result<RunSummary, LaunchError> {
    let mut run = run::Run::open(opts)?;
    let interrupted = match run.start_nodes() {
        Ok(interrupted) => interrupted,
        Err(e) => {
            run.stop_all();
            return Err(e);
        }
    };
    let end = if interrupted {
        RunEnd::Interrupted
    } else {
        run.supervise()
    };
    run.finish(end)
}

/// `YYYYmmdd-HHMMSS` in UTC.
pub fn timestamp() -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil-from-days (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

fn make_run_dir(opts: &LaunchOptions) -> Result<PathBuf, LaunchError> {
    let dir = match &opts.out_dir {
        Some(d) => d.clone(),
        None => {
            let base = PathBuf::from("runs").join(format!("{}-{}", opts.graph.name(), timestamp()));
            let mut candidate = base.clone();
            let mut n = 2;
            while candidate.exists() {
                candidate = PathBuf::from(format!("{}-{n}", base.display()));
                n += 1;
            }
            candidate
        }
    };
    let err = |e: std::io::Error| LaunchError::RunDir {
        path: dir.display().to_string(),
        reason: e.to_string(),
    };
    std::fs::create_dir_all(dir.join("logs")).map_err(err)?;
    std::fs::create_dir_all(dir.join("nodes")).map_err(err)?;
    // Stale stats from an earlier run in the same --out directory would be misread.
    if let Ok(entries) = std::fs::read_dir(dir.join("nodes")) {
        for e in entries.flatten() {
            let _ = std::fs::remove_file(e.path());
        }
    }
    std::fs::write(dir.join("graph.toml"), opts.graph.to_toml()).map_err(err)?;
    std::fs::write(dir.join(GRAPH_IMAGE_FILE), opts.graph.image()).map_err(err)?;
    // The graph's topics with their types: what tools read streams of any type with.
    let table = serde_json::to_string_pretty(opts.graph.topics())
        .map_err(|e| err(std::io::Error::other(e)))?;
    std::fs::write(dir.join(TOPICS_FILE), table).map_err(err)?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_look_like_dates() {
        let t = timestamp();
        assert_eq!(t.len(), 15, "{t}");
        assert!(t.starts_with("20"), "{t}");
        assert_eq!(&t[8..9], "-");
    }
}
