//! `reflex experiment dqn-curves`: the Gazebo-navigation paper's Fig. 4, the cumulative
//! reward and the average max Q per episode over its 110 training episodes of stage 1,
//! with the paper's hyperparameters beside the graph's. Each of `--runs` training seeds
//! trains both, so the two curves differ only in their settings.

use std::path::Path;

use reflex_actuators::SupervisorConfig;
use reflex_learners::dqn_node::DqnNodeConfig;
use reflex_learners::optimizer::OptimizerKind;
use reflex_learners::task::EpisodicTask;
use reflex_turtlebot::world::TurtleConfig;

use crate::parallel::{derive_seed, run_jobs};
use crate::plot::{self, Series};
use crate::report::{
    ExperimentError, ExperimentOptions, Section, csv, markdown_table, mean_sd, write_file,
};
use crate::turtlebot::{TurtleLoop, fresh_learner};
use crate::turtlebot_stages::stage_settings;

/// The experiment's name.
pub const NAME: &str = "dqn-curves";

/// The paper's training length: "the DQN agent was trained for 110 episodes".
pub const EPISODES: usize = 110;

/// The Gazebo-navigation paper's hyperparameter table on top of `base`: batch 64, target
/// update every 2000 steps, γ 0.95, learning rate 0.005, ε from 1.0 × 0.99 per episode.
/// Its agent is ROBOTIS's, so the optimizer is ROBOTIS's RMSprop.
pub fn gazebo_paper_learner(base: &DqnNodeConfig) -> DqnNodeConfig {
    let mut c = base.clone();
    c.dqn.batch_size = 64;
    c.dqn.target_update = 2000;
    c.dqn.gamma = 0.95;
    c.dqn.learning_rate = 0.005;
    c.dqn.epsilon = 1.0;
    c.dqn.epsilon_decay = 0.99;
    c.dqn.optimizer = OptimizerKind::Rmsprop;
    c
}

/// One training run's episodes: the cumulative reward and the mean over the episode's
/// action choices of the largest Q value.
#[derive(Debug, Clone, Default)]
pub struct EpisodeCurve {
    /// Cumulative reward per episode.
    pub returns: Vec<f64>,
    /// Average max Q per episode.
    pub max_q: Vec<f64>,
}

/// Trains a fresh DQN for `episodes` episodes and records each one.
pub fn train_curve(
    world: &TurtleConfig,
    learner: &DqnNodeConfig,
    supervisor: &SupervisorConfig,
    seed: u64,
    episodes: usize,
) -> Result<EpisodeCurve, String> {
    let mut lp = TurtleLoop::new(world.clone(), seed, supervisor)?;
    let mut dqn = fresh_learner(&mut lp, learner, seed)?;
    let mut curve = EpisodeCurve::default();
    // Every episode ends within the step limit, plus the tick that reports its end.
    let limit = episodes as u64 * (u64::from(world.max_steps) + 2);
    for _ in 0..limit {
        if curve.returns.len() >= episodes {
            return Ok(curve);
        }
        lp.run(1, None, |s| {
            let d = dqn.on_state(s)?;
            if let Some(stats) = d.episode_end {
                curve.returns.push(s.episode_return());
                curve.max_q.push(stats.mean_max_q);
            }
            Ok(d.action)
        })?;
    }
    Err(format!(
        "{episodes} episodes did not end within {limit} steps"
    ))
}

/// The two settings compared: the stage 1 graph's and the paper's.
fn settings(
    opts: &ExperimentOptions,
) -> Result<Vec<(&'static str, DqnNodeConfig)>, ExperimentError> {
    let graph = opts.dqn_learner(stage_settings(1)?.learner)?;
    Ok(vec![
        (
            "stage 1 graph: γ 0.99, lr 2.5e-4, Adam, target sync 1000",
            graph.clone(),
        ),
        (
            "Gazebo paper: γ 0.95, lr 0.005, RMSprop, target sync 2000",
            gazebo_paper_learner(&graph),
        ),
    ])
}

/// Mean over runs, per episode.
fn mean_curve(runs: &[&[f64]]) -> Vec<(f64, f64)> {
    (0..EPISODES)
        .map(|e| {
            let v: Vec<f64> = runs.iter().map(|r| r[e]).collect();
            (e as f64 + 1.0, mean_sd(&v).0)
        })
        .collect()
}

/// Each run's mean over episodes `range` (1-based, inclusive), as mean ± sd over runs.
fn window(runs: &[&[f64]], from: usize, to: usize) -> String {
    let v: Vec<f64> = runs
        .iter()
        .map(|r| r[from - 1..to].iter().sum::<f64>() / (to - from + 1) as f64)
        .collect();
    let (m, sd) = mean_sd(&v);
    format!("{m:.1} ± {sd:.1}")
}

/// Runs the experiment and writes `dqn_curves.csv`, `dqn_curves_reward.png` and
/// `dqn_curves_max_q.png`.
pub fn run(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let stage = stage_settings(1)?;
    let world = opts.turtle_world(stage.world.clone())?;
    let configs = settings(opts)?;
    let jobs = configs.len() * opts.runs;
    let bar = opts.progress(jobs, "dqn curves, stage 1");
    let results = run_jobs(jobs, opts.threads, &bar, |j| {
        let (_, learner) = &configs[j / opts.runs];
        let seed = derive_seed(opts.seed, (j % opts.runs) as u64, "dqn-curves");
        train_curve(&world, learner, &stage.supervisor, seed, EPISODES)
    });
    bar.finish_and_clear();
    let results = results
        .into_iter()
        .collect::<Result<Vec<_>, _>>()
        .map_err(ExperimentError::Option)?;

    let mut csv_rows = Vec::new();
    let (mut reward, mut max_q, mut rows) = (Vec::new(), Vec::new(), Vec::new());
    for (c, (label, _)) in configs.iter().enumerate() {
        let cell = &results[c * opts.runs..(c + 1) * opts.runs];
        for (r, curve) in cell.iter().enumerate() {
            for e in 0..EPISODES {
                csv_rows.push(vec![
                    c.to_string(),
                    r.to_string(),
                    (e + 1).to_string(),
                    format!("{:.3}", curve.returns[e]),
                    format!("{:.4}", curve.max_q[e]),
                ]);
            }
        }
        let returns: Vec<&[f64]> = cell.iter().map(|c| c.returns.as_slice()).collect();
        let qs: Vec<&[f64]> = cell.iter().map(|c| c.max_q.as_slice()).collect();
        rows.push(vec![
            label.to_string(),
            window(&returns, 1, 10),
            window(&returns, 101, 110),
            window(&qs, 1, 10),
            window(&qs, 51, 60),
            window(&qs, 101, 110),
        ]);
        reward.push(Series {
            label: label.to_string(),
            points: mean_curve(&returns),
        });
        max_q.push(Series {
            label: label.to_string(),
            points: mean_curve(&qs),
        });
    }
    write_file(
        out,
        "dqn_curves.csv",
        &csv(
            &[
                "setting",
                "run",
                "episode",
                "cumulative_reward",
                "average_max_q",
            ],
            csv_rows,
        ),
    )?;
    let x = ("episode", 1.0..EPISODES as f64);
    plot::curves(
        &out.join("dqn_curves_reward.png"),
        &format!(
            "Stage 1: cumulative reward per episode (mean of {} runs)",
            opts.runs
        ),
        x.clone(),
        ("cumulative reward", plot::y_range(&reward)),
        &reward,
    )?;
    plot::curves(
        &out.join("dqn_curves_max_q.png"),
        &format!(
            "Stage 1: average max Q per episode (mean of {} runs)",
            opts.runs
        ),
        x,
        ("average max Q", plot::y_range(&max_q)),
        &max_q,
    )?;
    let table = markdown_table(
        &[
            "hyperparameters",
            "reward, episodes 1–10",
            "reward, 101–110",
            "max Q, 1–10",
            "max Q, 51–60",
            "max Q, 101–110",
        ],
        &rows,
    );
    Ok(Section {
        title: "The Gazebo-navigation paper's Fig. 4: reward and average max Q over 110 episodes"
            .into(),
        body: format!(
            "Stage 1, {} training seeds, each training both settings for {EPISODES} episodes in the \
             in-process loop with the stage 1 graph's world and supervisor. Each cell is the mean \
             over the episodes named of a run's figure, mean ± sd over runs. The paper's own figure \
             has no numbers: the reward \"increases with episode number\", and the average max Q \
             is \"increasing indicating that the robot is still learning\".\n\n{table}\n\
             Files: `dqn_curves.csv` (every episode of every run), `dqn_curves_reward.png`, \
             `dqn_curves_max_q.png`.\n",
            opts.runs
        ),
    })
}
