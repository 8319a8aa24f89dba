//! `reflex eval`: a trained learner tested frozen, in the same process graph it trained in.
//!
//! The repeatability paper's lesson is that training and testing must be separable: this
//! re-launches the run's graph with every learner node started from its checkpoint with
//! `learning = false`, for a fresh set of episodes, and writes `eval.json`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use serde::Serialize;

use reflex_runtime::checkpoint;
use reflex_runtime::graph::{self, GraphFile, Overrides, ParamOverride, ParamTarget};
use reflex_runtime::launcher;
use reflex_runtime::node::usable_cpus;
use reflex_runtime::role::RoleSpec;
use reflex_runtime::summary::TrialRecord;

use crate::cli::EvalArgs;

/// `eval.json`. Fields are added, never renamed or removed.
#[derive(Debug, Serialize)]
struct EvalReport {
    /// The checkpoint(s) tested, by learner node.
    checkpoints: Vec<(String, String)>,
    /// The graph that ran.
    graph: String,
    /// Seed of the test starts.
    seed: u64,
    /// Start distribution of the test episodes.
    start_distribution: String,
    /// Episodes run.
    episodes: u32,
    /// Episodes that reached the goal.
    successes: u32,
    /// `successes / episodes`.
    success_rate: f64,
    /// How the evaluation run ended (`completed` unless something failed).
    end_reason: String,
    /// The evaluation's run directory.
    run_dir: String,
    /// Every episode, in order.
    outcomes: Vec<TrialRecord>,
}

/// What to evaluate: a graph and one checkpoint per learner node.
struct Target {
    graph_label: String,
    graph_text: String,
    /// (learner node, checkpoint path); empty means "every learner node, this one file".
    checkpoints: Vec<(String, PathBuf)>,
    single: Option<PathBuf>,
    default_out: PathBuf,
}

fn resolve(target: &Path, builtins: &[(&'static str, &'static str)]) -> anyhow::Result<Target> {
    let stamp = launcher::timestamp();
    if target.is_dir() {
        let graph_path = target.join("graph.toml");
        let graph_text = std::fs::read_to_string(&graph_path).with_context(|| {
            format!(
                "{} is not a run directory: cannot read {}",
                target.display(),
                graph_path.display()
            )
        })?;
        let dir = target.join("checkpoints");
        let mut checkpoints = Vec::new();
        if let Ok(entries) = std::fs::read_dir(&dir) {
            for e in entries.flatten() {
                let path = e.path();
                if path.extension().is_some_and(|x| x == "json") {
                    if let Some(stem) = path.file_stem().and_then(|s| s.to_str()) {
                        checkpoints.push((stem.to_string(), path.clone()));
                    }
                }
            }
        }
        checkpoints.sort();
        if checkpoints.is_empty() {
            bail!(
                "{} has no learner checkpoint in checkpoints/ (did the run's learner stop cleanly?)",
                target.display()
            );
        }
        return Ok(Target {
            graph_label: graph_path.display().to_string(),
            graph_text,
            checkpoints,
            single: None,
            default_out: target.join(format!("eval-{stamp}")),
        });
    }
    let info = checkpoint::info(target)?;
    // A checkpoint inside a run directory evaluates in that run's graph.
    let run_graph = target
        .parent()
        .filter(|p| p.file_name().is_some_and(|n| n == "checkpoints"))
        .and_then(Path::parent)
        .map(|run| run.join("graph.toml"))
        .filter(|g| g.is_file());
    let (graph_label, graph_text) = match run_graph {
        Some(g) => (
            g.display().to_string(),
            std::fs::read_to_string(&g).with_context(|| format!("cannot read {}", g.display()))?,
        ),
        None => {
            let name = match info.learner.as_str() {
                "hougen" => "trailer",
                "td-lambda" => "nav",
                "dqn" => bail!(
                    "checkpoint {} holds a DQN and is not inside a run directory; evaluate its run directory (the stage's graph is there), or copy it into <run>/checkpoints/",
                    target.display()
                ),
                other => bail!(
                    "checkpoint {} holds a {other:?} learner and is not inside a run directory; no built-in graph runs it",
                    target.display()
                ),
            };
            let text = builtins
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, t)| *t)
                .with_context(|| format!("built-in graph {name:?} is missing"))?;
            (format!("builtin:{name}"), text.to_string())
        }
    };
    Ok(Target {
        graph_label,
        graph_text,
        checkpoints: Vec::new(),
        single: Some(target.to_path_buf()),
        default_out: PathBuf::from("runs").join(format!("eval-{stamp}")),
    })
}

/// A parameter `reflex eval` sets on `target`.
fn eval_override(target: ParamTarget, key: &str, value: toml::Value) -> ParamOverride {
    ParamOverride {
        target,
        key: key.into(),
        value,
        origin: "reflex eval".into(),
    }
}

/// Runs `reflex eval`.
pub fn run(
    args: EvalArgs,
    builtins: &[(&'static str, &'static str)],
    roles: &[RoleSpec],
    learner_roles: &[&str],
) -> anyhow::Result<ExitCode> {
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let target = resolve(&args.target, builtins)?;
    // Learner nodes lose their training params: the checkpoint carries the configuration.
    let mut file: GraphFile = toml::from_str(&target.graph_text)
        .with_context(|| format!("{}: not a graph file", target.graph_label))?;
    let mut checkpoints = Vec::new();
    for node in &mut file.nodes {
        if !node.role().is_some_and(|r| learner_roles.contains(&r)) {
            continue;
        }
        let path = match &target.single {
            Some(p) => p.clone(),
            None => target
                .checkpoints
                .iter()
                .find(|(n, _)| n == node.name())
                .map(|(_, p)| p.clone())
                .with_context(|| {
                    format!(
                        "{}: no checkpoint for learner node {:?} in checkpoints/",
                        args.target.display(),
                        node.name()
                    )
                })?,
        };
        let path = std::fs::canonicalize(&path)
            .with_context(|| format!("cannot resolve {}", path.display()))?;
        checkpoints.push((node.name().to_string(), path));
        node.params = None;
    }
    if checkpoints.is_empty() {
        bail!(
            "{}: the graph has no learner node (roles: {})",
            target.graph_label,
            learner_roles.join(", ")
        );
    }
    let seed = args.seed.unwrap_or(file.seed.wrapping_add(1));
    let mut params = Vec::new();
    for (node, path) in &checkpoints {
        for (key, value) in [
            (
                "checkpoint",
                toml::Value::String(path.display().to_string()),
            ),
            ("learning", toml::Value::Boolean(false)),
        ] {
            params.push(eval_override(ParamTarget::Node(node.clone()), key, value));
        }
    }
    if let Some(dist) = &args.start_distribution {
        dist.parse::<reflex_trailer::StartDistribution>()
            .map_err(|e| anyhow::anyhow!("--start-distribution: {e}"))?;
        params.push(ParamOverride {
            target: ParamTarget::Role(
                <reflex_trailer::TrailerSim as reflex_runtime::role::Role>::NAME.into(),
            ),
            key: "start_distribution".into(),
            value: toml::Value::String(dist.clone()),
            origin: format!("--start-distribution {dist}"),
        });
    }
    // One goal per episode, a goal of its own: the episode ends when the goal is reached,
    // so each test episode is one attempt from the start at a goal drawn for it
    // (TurtleBot3 worlds train with goals respawning, and retry one missed).
    let turtle = <reflex_turtlebot::TurtleSim as reflex_runtime::role::Role>::NAME;
    if file.nodes.iter().any(|n| n.role() == Some(turtle)) {
        for (key, value) in [
            ("goals_per_episode", toml::Value::Integer(1)),
            ("retry_goal_after_failure", toml::Value::Boolean(false)),
        ] {
            params.push(eval_override(ParamTarget::Role(turtle.into()), key, value));
        }
    }
    params.extend(crate::cli::param_overrides(&args.set)?);
    let overrides = Overrides {
        seed: Some(seed),
        trials: Some(args.episodes),
        params,
        ..Overrides::default()
    };
    let text = toml::to_string(&file).context("cannot re-serialize the graph")?;
    let mut graph = graph::parse(
        &target.graph_label,
        &text,
        &overrides,
        roles,
        &usable_cpus(),
    )?;
    // Episodes, not wall time, bound an evaluation.
    graph.file.duration_s = None;
    let start_distribution = graph.nodes()[graph.clock_node]
        .params()
        .get("start_distribution")
        .and_then(|v| v.as_str())
        .unwrap_or(if graph.nodes()[graph.clock_node].role() == Some(turtle) {
            "origin, one random goal"
        } else {
            "uniform"
        })
        .to_string();
    let out = args.out.clone().unwrap_or(target.default_out.clone());
    let summary = crate::cli::run_graph(graph, args.domain.clone(), Some(out), args.quiet)?;
    let report = EvalReport {
        checkpoints: checkpoints
            .iter()
            .map(|(n, p)| (n.clone(), p.display().to_string()))
            .collect(),
        graph: target.graph_label.clone(),
        seed,
        start_distribution: start_distribution.clone(),
        episodes: summary.trials,
        successes: summary.successes,
        success_rate: summary.success_rate,
        end_reason: summary.end_reason.clone(),
        run_dir: summary.run_dir.clone(),
        outcomes: summary.trial_outcomes.clone(),
    };
    let path = Path::new(&summary.run_dir).join("eval.json");
    let json = serde_json::to_string_pretty(&report).context("cannot encode eval.json")?;
    std::fs::write(&path, json).with_context(|| format!("cannot write {}", path.display()))?;
    println!(
        "reflex eval: {} episodes on {} starts, {} successes ({:.1}%), learning off; {}",
        report.episodes,
        start_distribution,
        report.successes,
        100.0 * report.success_rate,
        path.display()
    );
    Ok(if summary.end_reason == "completed" {
        ExitCode::SUCCESS
    } else {
        eprintln!("reflex eval: the run ended {}", summary.end_reason);
        ExitCode::from(1)
    })
}
