//! Nodes in binaries of their own: a role written outside reflex, run as a graph's
//! `exec` node.
//!
//! ```ignore
//! fn main() -> std::process::ExitCode {
//!     reflex_runtime::exec::main::<ImuDriver>()
//! }
//! ```
//!
//! ```toml
//! [[nodes]]
//! name = "imu"
//! exec = "target/release/imu-driver"
//! describe = true
//! ```
//!
//! With `describe = true` the launcher runs the executable once before launch with
//! `--reflex-describe`: it prints its role's [`ExecDescription`] (ports with their message
//! types, and the verdict on the node's params) and exits. The graph is then checked,
//! remapped and recorded as if the role were built in, the recorder writing its message
//! types though the `reflex` binary never saw them. Launched for real, the process finds
//! its node from the launcher's environment (`REFLEX_*`) and runs the role in the same
//! framework loop as every built-in node.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::node::{NodeArgs, NodeContext};
use crate::ports::{PortDecl, PortSet};
use crate::role::{ClockRole, LoopRole, Role, RoleKind, RoleResult, parse_and_validate};

/// The flag the launcher asks an executable to describe itself with.
pub const DESCRIBE_FLAG: &str = "--reflex-describe";

/// The environment variable that carries the node's params (JSON) to a describing
/// executable, which checks them.
pub const PARAMS_ENV: &str = "REFLEX_PARAMS";

/// What an `exec` node built on this API says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExecDescription {
    /// Its role's name.
    pub role: String,
    /// One line about it.
    pub summary: String,
    /// How it takes part in the loop.
    pub kind: RoleKind,
    /// Whether it can be hot-swapped.
    pub swappable: bool,
    /// Its ports.
    pub ports: Vec<PortDecl>,
    /// Why the node's params were refused, if they were.
    pub params_error: Option<String>,
}

/// Why an executable could not be described.
#[derive(Debug, thiserror::Error)]
pub enum DescribeError {
    /// It could not be started.
    #[error("cannot run {exec} {DESCRIBE_FLAG}: {reason}")]
    Spawn {
        /// The executable.
        exec: String,
        /// Why.
        reason: String,
    },
    /// It did not answer in time.
    #[error("{exec} {DESCRIBE_FLAG} did not answer within {0:?}; is it built on reflex's node API (reflex_runtime::exec::main)?", .timeout)]
    Timeout {
        /// The executable.
        exec: String,
        /// How long it was given.
        timeout: Duration,
    },
    /// It answered with something else.
    #[error(
        "{exec} {DESCRIBE_FLAG} printed no description ({reason}); is it built on reflex's node API (reflex_runtime::exec::main)?"
    )]
    Garbled {
        /// The executable.
        exec: String,
        /// What was wrong.
        reason: String,
    },
}

fn describe_role<R: Role>(kind: RoleKind, swappable: bool) -> ExecDescription {
    let mut set = PortSet::describe();
    let _ = R::ports(&mut set);
    let params: toml::Table = std::env::var(PARAMS_ENV)
        .ok()
        .and_then(|j| serde_json::from_str::<serde_json::Value>(&j).ok())
        .and_then(|v| toml::Table::try_from(v).ok())
        .unwrap_or_default();
    ExecDescription {
        role: R::NAME.to_string(),
        summary: R::SUMMARY.to_string(),
        kind,
        swappable,
        ports: set.decls().to_vec(),
        params_error: parse_and_validate::<R::Params>(&params).err(),
    }
}

/// Asks `exec` (with `args`) to describe itself, with the node's `params` to check.
pub fn describe(
    exec: &str,
    args: &[String],
    params: &toml::Table,
) -> Result<ExecDescription, DescribeError> {
    let timeout = Duration::from_secs(10);
    let params = serde_json::to_string(params).unwrap_or_default();
    let mut child = std::process::Command::new(exec)
        .args(args)
        .arg(DESCRIBE_FLAG)
        .env(PARAMS_ENV, params)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .map_err(|e| DescribeError::Spawn {
            exec: exec.to_string(),
            reason: e.to_string(),
        })?;
    // Bounded: an executable that is not a reflex node would run on rather than answer.
    let deadline = Instant::now() + timeout;
    loop {
        match child.try_wait() {
            Ok(Some(_)) => break,
            Ok(None) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(5));
            }
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(DescribeError::Timeout {
                    exec: exec.to_string(),
                    timeout,
                });
            }
        }
    }
    let mut out = String::new();
    if let Some(mut stdout) = child.stdout.take() {
        use std::io::Read;
        let _ = stdout.read_to_string(&mut out);
    }
    let description: ExecDescription =
        serde_json::from_str(out.trim()).map_err(|e| DescribeError::Garbled {
            exec: exec.to_string(),
            reason: e.to_string(),
        })?;
    for p in &description.ports {
        p.message.validate().map_err(|e| DescribeError::Garbled {
            exec: exec.to_string(),
            reason: e.to_string(),
        })?;
    }
    Ok(description)
}

/// The node this process is, from the launcher's environment.
fn node_args() -> Result<NodeArgs, String> {
    let var = |k: &str| {
        std::env::var(k).map_err(|_| {
            format!("{k} is not set: run this node from a graph (`reflex launch`), not by hand")
        })
    };
    Ok(NodeArgs {
        graph: PathBuf::from(var("REFLEX_GRAPH")?),
        node: var("REFLEX_NODE")?,
        domain: var("REFLEX_DOMAIN")?,
        run_dir: PathBuf::from(var("REFLEX_RUN_DIR")?),
    })
}

fn run(describe: impl Fn() -> ExecDescription, serve: fn(NodeContext) -> RoleResult) -> ExitCode {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    if std::env::args().any(|a| a == DESCRIBE_FLAG) {
        println!("{}", serde_json::to_string(&describe()).unwrap_or_default());
        return ExitCode::SUCCESS;
    }
    let started = node_args()
        .and_then(|args| {
            NodeContext::start(&args, &[]).map_err(|e| format!("node {:?}: {e}", args.node))
        })
        .and_then(|ctx| {
            let name = ctx.name().to_string();
            serve(ctx).map_err(|e| format!("node {name:?}: {e}"))
        });
    match started {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            crate::log_line!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The whole `main` of an exec node whose role is the loop role `R`.
pub fn main<R: LoopRole>() -> ExitCode {
    run(
        || describe_role::<R>(R::KIND, R::SWAPPABLE),
        crate::serve::serve::<R>,
    )
}

/// The whole `main` of an exec node whose role is the clock role `R` (a world of your
/// own).
pub fn main_clock<R: ClockRole>() -> ExitCode {
    run(
        || describe_role::<R>(RoleKind::Clock, false),
        crate::serve::serve_clock::<R>,
    )
}

/// Where the launcher writes what it learnt of a run's exec nodes.
pub fn described_path(run_dir: &Path) -> PathBuf {
    run_dir.join("described.json")
}
