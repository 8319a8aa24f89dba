//! `reflex experiment turtlebot-stages`: the four TurtleBot3 stages as statistics. Each
//! stage trains `--runs` DQNs from seeds of their own, with the settings of its built-in
//! graph (`turtlebot-stageN`: world, learner, supervisor, goal-attempt budget) in the
//! in-process loop ([`crate::turtlebot`]). Each trained network is then tested frozen on a
//! test seed no training run used, one goal per episode, twice: with the graph's
//! proximity stop (the shield) and without it, so the learner's own figure is reported
//! beside the shielded one.

use std::path::Path;

use reflex_actuators::SupervisorConfig;
use reflex_learners::dqn_node::DqnNodeConfig;
use reflex_turtlebot::world::TurtleConfig;

use crate::parallel::{derive_seed, run_jobs};
use crate::report::{
    ExperimentError, ExperimentOptions, Section, csv, markdown_table, mean_sd, pct, write_file,
};
use crate::turtlebot::{LoopTally, evaluate, train};

/// The experiment's name.
pub const NAME: &str = "turtlebot-stages";

/// What the in-process loop runs for one stage: its graph's settings.
#[derive(Debug, Clone)]
pub struct StageSettings {
    /// The stage's built-in graph.
    pub graph: &'static str,
    /// The `turtlebot-sim` node's params.
    pub world: TurtleConfig,
    /// The `dqn-learner` node's params.
    pub learner: DqnNodeConfig,
    /// The `safety-supervisor` node's params.
    pub supervisor: SupervisorConfig,
    /// The graph's `trials`: goal attempts of training.
    pub trials: u32,
}

fn node_params<T: serde::de::DeserializeOwned>(
    graph: &str,
    file: &toml::Table,
    role: &str,
) -> Result<T, ExperimentError> {
    let bad = |e: String| ExperimentError::Option(format!("built-in graph {graph}: {e}"));
    let node = file
        .get("nodes")
        .and_then(|n| n.as_array())
        .and_then(|nodes| {
            nodes
                .iter()
                .find(|n| n.get("role").and_then(|r| r.as_str()) == Some(role))
        })
        .ok_or_else(|| bad(format!("no {role} node")))?;
    let params = node
        .get("params")
        .cloned()
        .unwrap_or(toml::Value::Table(toml::Table::new()));
    params
        .try_into()
        .map_err(|e: toml::de::Error| bad(format!("{role} params: {e}")))
}

/// Stage `stage`'s settings, read from its built-in graph.
pub fn stage_settings(stage: usize) -> Result<StageSettings, ExperimentError> {
    if !(1..=4).contains(&stage) {
        return Err(ExperimentError::Option(format!(
            "--stages: {stage} is not a stage; expected 1 to 4"
        )));
    }
    let (graph, text) = reflex_turtlebot::STAGE_GRAPHS[stage - 1];
    let file: toml::Table = text
        .parse()
        .map_err(|e| ExperimentError::Option(format!("built-in graph {graph}: {e}")))?;
    let trials = file
        .get("trials")
        .and_then(|t| t.as_integer())
        .and_then(|t| u32::try_from(t).ok())
        .ok_or_else(|| ExperimentError::Option(format!("built-in graph {graph}: no trials")))?;
    Ok(StageSettings {
        graph,
        world: node_params(graph, &file, "turtlebot-sim")?,
        learner: node_params(graph, &file, "dqn-learner")?,
        supervisor: node_params(graph, &file, "safety-supervisor")?,
        trials,
    })
}

/// One trained copy's figures.
#[derive(Debug, Clone, Copy)]
struct CopyResult {
    training: LoopTally,
    shielded: LoopTally,
    unshielded: LoopTally,
}

fn train_and_test(
    s: &StageSettings,
    opts: &ExperimentOptions,
    run: usize,
) -> Result<CopyResult, String> {
    let world = opts
        .turtle_world(s.world.clone())
        .map_err(|e| e.to_string())?;
    let seed = derive_seed(opts.seed, run as u64, "turtlebot-train");
    // Bounded by the budget of goal attempts; every attempt ends within the step limit.
    let steps = u64::from(s.trials) * (u64::from(world.max_steps) + 2);
    let (dqn, training) = train(
        &world,
        &s.learner,
        &s.supervisor,
        seed,
        steps,
        Some(s.trials),
    )?;
    let test_seed = derive_seed(opts.seed, run as u64, "turtlebot-test");
    let episodes = u32::try_from(opts.episodes).unwrap_or(u32::MAX);
    let test = |supervisor: &SupervisorConfig| {
        let mut frozen = dqn.frozen();
        evaluate(&world, supervisor, test_seed, episodes, |st| {
            Ok(frozen.on_state(st)?.action)
        })
    };
    let unshielded = SupervisorConfig {
        proximity_stop_m: None,
        ..s.supervisor.clone()
    };
    Ok(CopyResult {
        training,
        shielded: test(&s.supervisor)?,
        unshielded: test(&unshielded)?,
    })
}

fn stat(v: &[f64]) -> String {
    let (m, sd) = mean_sd(v);
    format!("{} ± {}", pct(m), pct(sd))
}

/// Runs the experiment: every stage, `opts.runs` copies, each tested on
/// `opts.episodes` episodes with and without the shield.
pub fn run(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let mut stages: Vec<StageSettings> = opts
        .turtle_stages
        .iter()
        .map(|&n| stage_settings(n))
        .collect::<Result<_, _>>()?;
    // A bad --world-param or --learner-param is named once, before anything trains.
    for s in &mut stages {
        opts.turtle_world(s.world.clone())?;
        s.learner = opts.dqn_learner(s.learner.clone())?;
    }
    let jobs = stages.len() * opts.runs;
    let bar = opts.progress(jobs, NAME);
    let results = run_jobs(jobs, opts.threads, &bar, |i| {
        train_and_test(&stages[i / opts.runs], opts, i % opts.runs)
    });
    bar.finish_and_clear();
    let results: Vec<CopyResult> = results
        .into_iter()
        .collect::<Result<_, _>>()
        .map_err(ExperimentError::Option)?;
    let mut rows = Vec::new();
    let mut lines = Vec::new();
    for (k, s) in stages.iter().enumerate() {
        let copies = &results[k * opts.runs..(k + 1) * opts.runs];
        let rate = |f: fn(&CopyResult) -> &LoopTally| -> Vec<f64> {
            copies.iter().map(|c| f(c).success_rate()).collect()
        };
        let mean = |f: fn(&CopyResult) -> u64| -> String {
            format!(
                "{:.0}",
                mean_sd(&copies.iter().map(|c| f(c) as f64).collect::<Vec<_>>()).0
            )
        };
        let stage = opts.turtle_stages[k];
        rows.push(vec![
            format!("{stage}"),
            format!("{}", s.trials),
            mean(|c| c.training.steps),
            stat(&rate(|c| &c.training)),
            stat(&rate(|c| &c.shielded)),
            mean(|c| c.shielded.interventions),
            stat(&rate(|c| &c.unshielded)),
            mean(|c| u64::from(c.unshielded.collisions)),
            mean(|c| u64::from(c.unshielded.timeouts)),
        ]);
        for (run, c) in copies.iter().enumerate() {
            lines.push(vec![
                format!("{stage}"),
                run.to_string(),
                c.training.steps.to_string(),
                format!("{:.4}", c.training.success_rate()),
                format!("{:.4}", c.shielded.success_rate()),
                c.shielded.interventions.to_string(),
                format!("{:.4}", c.unshielded.success_rate()),
                c.unshielded.collisions.to_string(),
                c.unshielded.timeouts.to_string(),
            ]);
        }
    }
    let header = [
        "stage",
        "training goal attempts",
        "training steps (mean)",
        "training success",
        "frozen success, shielded",
        "shield interventions (mean)",
        "frozen success, unshielded",
        "collisions (mean)",
        "time-outs (mean)",
    ];
    write_file(
        out,
        "turtlebot-stages.csv",
        &csv(
            &[
                "stage",
                "run",
                "training_steps",
                "training_success",
                "shielded_success",
                "shield_interventions",
                "unshielded_success",
                "unshielded_collisions",
                "unshielded_timeouts",
            ],
            lines,
        ),
    )?;
    Ok(Section {
        title: "TurtleBot3 stages 1–4: trained on their own seeds, tested frozen on others".into(),
        body: format!(
            "{} copies per stage, each trained with its stage graph's settings and budget \
             and tested frozen on {} one-goal episodes from a test seed no training run \
             used; mean ± sd over the copies. Shielded: the graph's proximity stop on; \
             unshielded: off, the learner alone. Per copy: `turtlebot-stages.csv`.\n\n{}",
            opts.runs,
            opts.episodes,
            markdown_table(&header, &rows)
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_stage_runs_its_graphs_settings() {
        for stage in 1..=4 {
            let s = stage_settings(stage).unwrap();
            assert_eq!(s.world.stage as usize, stage, "{}", s.graph);
            assert_eq!(s.supervisor.proximity_stop_m, Some(0.16), "{}", s.graph);
            assert!(s.trials >= 400, "{}", s.graph);
        }
    }
}
