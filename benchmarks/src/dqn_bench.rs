//! The DQN's cost: gradient updates per second of the ROBOTIS network (26 → 64 → 64 → 5,
//! batch 64, Adam) with the `matrixmultiply` kernel against the plain triple loop, measured
//! alternately in one run; and TurtleBot3 stage 1 training through the four-process graph
//! (lockstep, recording on, the graph's defaults and its own CPU layout) against the same
//! loop in one process, alternating, with every node's peak RSS.
//!
//! One update is what the learner does per environment step: a forward pass for the
//! action, then a sampled batch through the target network, the online network forward
//! and backward, and an Adam step. The candle-nn baseline for the same work lives outside
//! the workspace (`benchmarks/candle-baseline`), so the main build never compiles candle.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use serde::Serialize;

use reflex_learners::dqn::{DqnAgent, DqnConfig};
use reflex_learners::mlp::Gemm;
use reflex_runtime::graph::Overrides;

use crate::graph_bench::{GraphBench, Placement, median};
use crate::hop::BenchError;

/// Updates per second of one kernel.
#[derive(Debug, Clone, Serialize)]
pub struct KernelResult {
    /// `sgemm` or `naive`.
    pub kernel: String,
    /// Updates per second of each repetition.
    pub updates_per_s: Vec<f64>,
    /// Their median.
    pub median_updates_per_s: f64,
}

/// The [`TrainingResult::how`] of the run through the four-process graph.
pub const GRAPH: &str = "graph";
/// The [`TrainingResult::how`] of the run in one process.
pub const IN_PROCESS: &str = "in-process";
/// Training throughput of one way of running stage 1.
#[derive(Debug, Clone, Serialize)]
pub struct TrainingResult {
    /// [`GRAPH`] (four processes, recorder on) or [`IN_PROCESS`].
    pub how: String,
    /// Environment steps per second of each repetition.
    pub steps_per_s: Vec<f64>,
    /// Their median.
    pub median_steps_per_s: f64,
    /// The median over Gazebo's 5 steps/s at real-time factor 1.
    pub times_real_time: f64,
    /// Wall time of the median run, s.
    pub wall_s: f64,
}

/// Everything `reflex bench dqn` measured.
#[derive(Debug, Clone, Serialize)]
pub struct DqnReport {
    /// Updates per kernel.
    pub kernels: Vec<KernelResult>,
    /// `sgemm / naive` of the medians.
    pub sgemm_speedup: f64,
    /// Training throughput, graph and in-process.
    pub training: Vec<TrainingResult>,
    /// Steps per training run.
    pub training_steps: u64,
    /// Peak RSS per graph node over the repetitions, KiB.
    pub peak_rss_kib: Vec<(String, u64)>,
}

/// A DQN agent with a replay buffer full of random transitions, ready to train.
fn primed_agent(kernel: Gemm) -> Result<DqnAgent, BenchError> {
    let mut agent = DqnAgent::new(DqnConfig::default(), 26, 5, 7)
        .map_err(|e| BenchError::Argument(e.to_string()))?
        .with_kernel(kernel);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut state = vec![0.0f32; 26];
    let mut next = vec![0.0f32; 26];
    for _ in 0..2000 {
        state
            .iter_mut()
            .for_each(|v| *v = rng.random_range(0.0..1.0));
        next.iter_mut()
            .for_each(|v| *v = rng.random_range(0.0..1.0));
        let r = rng.random_range(-10.0..10.0);
        agent.observe(
            &state,
            rng.random_range(0..5),
            r,
            &next,
            rng.random_bool(0.05),
        );
    }
    Ok(agent)
}

fn updates_per_s(agent: &mut DqnAgent, updates: u32) -> f64 {
    let state = vec![0.5f32; 26];
    let t = Instant::now();
    for _ in 0..updates {
        std::hint::black_box(agent.act(&state));
        std::hint::black_box(agent.train_batch());
    }
    f64::from(updates) / t.elapsed().as_secs_f64()
}

/// Stage 1 training in one process: the graph's world, learner, supervisor and bridge
/// types for `steps` steps. Returns steps per second.
fn in_process_steps_per_s(steps: u64) -> Result<f64, BenchError> {
    use reflex_experiments::turtlebot::{graph_supervisor, train};
    let t = Instant::now();
    let (_, tally) = train(
        &reflex_turtlebot::world::TurtleConfig::default(),
        &reflex_learners::dqn_node::DqnNodeConfig::default(),
        &graph_supervisor(Some(0.16)),
        1,
        steps,
        None,
    )
    .map_err(BenchError::Argument)?;
    Ok(tally.steps as f64 / t.elapsed().as_secs_f64())
}

/// Runs the benchmark: `repetitions` of each measurement, the kernels alternating.
pub fn run(
    bench: &GraphBench<'_>,
    stage1_graph: &str,
    quick: bool,
    mut progress: impl FnMut(&str),
) -> Result<DqnReport, BenchError> {
    let kernels = kernels(quick, &mut progress)?;
    let sgemm_speedup = kernels[0].median_updates_per_s / kernels[1].median_updates_per_s;
    let mut runs = training(bench, stage1_graph, quick, &mut progress)?;
    let peak_rss_kib = std::mem::take(&mut runs.rss).into_iter().collect();
    let training_steps = runs.ticks;
    Ok(DqnReport {
        kernels,
        sgemm_speedup,
        training: runs.results(),
        training_steps,
        peak_rss_kib,
    })
}

/// Updates per second of the sgemm and the naive kernel (in that order), alternating.
fn kernels(quick: bool, progress: &mut impl FnMut(&str)) -> Result<Vec<KernelResult>, BenchError> {
    let (reps, updates) = if quick { (1, 200) } else { (5, 3000) };
    let mut sgemm = primed_agent(Gemm::Sgemm)?;
    let mut naive = primed_agent(Gemm::Naive)?;
    // Warm-up: caches, page faults, the CPU's clock.
    updates_per_s(&mut sgemm, updates / 10 + 1);
    updates_per_s(&mut naive, updates / 10 + 1);
    let (mut s, mut n) = (Vec::new(), Vec::new());
    for _ in 0..reps {
        s.push(updates_per_s(&mut sgemm, updates));
        n.push(updates_per_s(&mut naive, updates));
        progress(&format!(
            "dqn updates: sgemm {:.0}/s, naive {:.0}/s",
            s[s.len() - 1],
            n[n.len() - 1]
        ));
    }
    let result = |kernel: &str, v: Vec<f64>| KernelResult {
        kernel: kernel.into(),
        median_updates_per_s: median(&v),
        updates_per_s: v,
    };
    Ok(vec![result("sgemm", s), result("naive", n)])
}

/// What the training runs measured, before it becomes [`TrainingResult`]s.
#[derive(Default)]
struct TrainingRuns {
    graph: Vec<f64>,
    walls: Vec<f64>,
    in_process: Vec<f64>,
    ticks: u64,
    rss: std::collections::BTreeMap<String, u64>,
}

impl TrainingRuns {
    fn results(self) -> Vec<TrainingResult> {
        let ticks = self.ticks as f64;
        let result = |how: &str, v: Vec<f64>, wall: f64| {
            let m = median(&v);
            TrainingResult {
                how: how.into(),
                median_steps_per_s: m,
                times_real_time: m / 5.0,
                wall_s: wall,
                steps_per_s: v,
            }
        };
        let in_process_wall = ticks / median(&self.in_process);
        vec![
            result(GRAPH, self.graph, median(&self.walls)),
            result(IN_PROCESS, self.in_process, in_process_wall),
        ]
    }
}

/// Stage 1 through the graph and in one process, alternating, so that a change in the
/// machine's load falls on both.
fn training(
    bench: &GraphBench<'_>,
    stage1_graph: &str,
    quick: bool,
    progress: &mut impl FnMut(&str),
) -> Result<TrainingRuns, BenchError> {
    // The graph's default budget, or a tenth of it in quick mode.
    let trials: u32 = if quick { 40 } else { 400 };
    let train_reps = if quick { 1 } else { 3 };
    let mut runs = TrainingRuns::default();
    for i in 0..train_reps {
        let t = Instant::now();
        let overrides = Overrides {
            trials: Some(trials),
            ..Overrides::default()
        };
        let summary = bench.run_text(
            &format!("dqn{i}"),
            stage1_graph,
            Placement::AsWritten,
            true,
            overrides,
        )?;
        runs.walls.push(t.elapsed().as_secs_f64());
        runs.graph.push(summary.loop_steps_per_s);
        let ticks = summary.ticks;
        runs.ticks = ticks;
        for n in &summary.nodes {
            let e = runs.rss.entry(n.name.clone()).or_default();
            *e = (*e).max(n.peak_rss_kib);
        }
        let v = summary.loop_steps_per_s;
        progress(&format!(
            "stage 1 through the graph: {ticks} steps at {v:.0} steps/s"
        ));
        let v = in_process_steps_per_s(ticks)?;
        runs.in_process.push(v);
        progress(&format!(
            "stage 1 in-process: {ticks} steps at {v:.0} steps/s"
        ));
    }
    Ok(runs)
}

/// The report as Markdown tables.
pub fn markdown(r: &DqnReport) -> String {
    let mut s = String::from("| kernel | updates/s (median) | repetitions |\n|---|---:|---|\n");
    for k in &r.kernels {
        let reps: Vec<String> = k.updates_per_s.iter().map(|v| format!("{v:.0}")).collect();
        s += &format!(
            "| {} | {:.0} | {} |\n",
            k.kernel,
            k.median_updates_per_s,
            reps.join(", ")
        );
    }
    s += &format!("\nsgemm / naive: {:.2}×\n\n", r.sgemm_speedup);
    s += "| stage 1 training | steps/s (median) | × Gazebo's 5 steps/s | wall, s |\n|---|---:|---:|---:|\n";
    for t in &r.training {
        s += &format!(
            "| {} | {:.0} | {:.0}× | {:.1} |\n",
            t.how, t.median_steps_per_s, t.times_real_time, t.wall_s
        );
    }
    if let [graph, rest @ ..] = r.training.as_slice() {
        s.push('\n');
        for one in rest {
            s += &format!(
                "{} / {}: {:.2}×\n",
                graph.how,
                one.how,
                graph.median_steps_per_s / one.median_steps_per_s
            );
        }
    }
    s += &format!(
        "\n{} steps per run. Peak RSS per node, MiB:",
        r.training_steps
    );
    for (n, kib) in &r.peak_rss_kib {
        s += &format!(" {n} {:.1};", *kib as f64 / 1024.0);
    }
    s.push('\n');
    s
}
