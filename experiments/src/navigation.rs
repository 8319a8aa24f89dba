//! The navigation paper's experiments (`sarsa-lambda-q-lambda-robot-navigation`): Tables 1
//! and 2 (episodes until the cumulative reward is stable, over a 2⁵ grid of α, γ, ε, λ and
//! obstacles), Table 3 (a zero Q table against one learned in another environment) and a
//! frozen test of the learned policy.
//!
//! "Stable" is not defined in the paper. Here ([`Stability`]): the first episode from which
//! the moving average of the cumulative reward over `window` episodes, all of which reached
//! the goal, stays within `band` of its value there for the next `horizon` episodes. It
//! reads only episodes up to that point plus the horizon, so it does not depend on the
//! episode budget; a run that never meets it within the budget is censored.
//!
//! Obstacle rows run in a layout of their own per run ([`run_layout`]): ten random obstacles
//! from a seed derived from the run's index, fixed before any of them was measured.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use reflex_learners::td_lambda::{
    Exploration, QTable, TdAlgorithm, TdControlConfig, TdControlLearner, TraceMode,
};
use reflex_nav::world::{NAV_STATES, NavAction, NavConfig, NavOutcome, NavWorld};

use crate::parallel::{derive_seed, run_jobs};
use crate::plot::{self, Series};
use crate::report::{
    ExperimentError, ExperimentOptions, Section, csv, markdown_table, mean_sd, write_file,
};

/// The navigation experiments, by name.
pub const NAV_EXPERIMENTS: &[&str] = &["nav-tables", "nav-transfer", "nav-test"];

/// The layout Table 3's transfer Q table is learned in when `--world-param obstacles` fixes
/// the training layout: ten random obstacles.
pub const TRANSFER_LAYOUT_SEED: u64 = 2;

/// The unseen layout of the frozen test.
pub const UNSEEN_LAYOUT_SEED: u64 = 3;

/// Base seed of the per-run random layouts of Tables 1–3 (the date it was fixed).
pub const TABLE_LAYOUTS_SEED: u64 = 20261217;

/// Obstacles in each of those layouts: the paper's ten.
pub const TABLE_LAYOUT_OBSTACLES: usize = 10;

/// Run `run`'s obstacle layout in Tables 1–3: `world` as given when `--world-param
/// obstacles` names a layout, else ten random obstacles from a seed of the run's own
/// (stream `stream`), the same for every row and algorithm so that rows compare on the
/// same layouts.
pub fn run_layout(
    opts: &ExperimentOptions,
    world: &NavConfig,
    run: usize,
    stream: &str,
) -> NavConfig {
    if opts.world_params.contains_key("obstacles") {
        return world.clone();
    }
    world.clone().with_random_obstacles(
        TABLE_LAYOUT_OBSTACLES,
        derive_seed(TABLE_LAYOUTS_SEED, run as u64, stream),
    )
}

/// One episode's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavEpisode {
    /// The cumulative reward.
    pub ret: f64,
    /// Actions taken.
    pub steps: u32,
    /// How it ended.
    pub outcome: NavOutcome,
}

/// Runs one learning episode: the learner acts, the world answers, the learner updates
/// on-line. `path`, if given, receives the robot's positions.
pub fn train_episode(
    world: &mut NavWorld,
    learner: &mut TdControlLearner,
    mut path: Option<&mut Vec<(f64, f64)>>,
) -> NavEpisode {
    world.reset();
    let mut record = |w: &NavWorld| {
        if let Some(p) = path.as_deref_mut() {
            let (x, y, _) = w.pose();
            p.push((x, y));
        }
    };
    record(world);
    let mut a = learner.start_episode(world.observe().state);
    let mut ret = 0.0;
    loop {
        let action = NavAction::from_index(a).unwrap_or(NavAction::Forward);
        let step = world.step(action);
        record(world);
        ret += step.reward;
        let next = (!step.outcome.is_terminal()).then_some(step.observation.state);
        match learner.step(step.reward, next) {
            Some(a2) if !step.outcome.is_over() => a = a2,
            _ => break,
        }
    }
    learner.end_episode();
    NavEpisode {
        ret,
        steps: world.steps(),
        outcome: world.outcome(),
    }
}

/// Runs one frozen episode with the greedy policy of `q`: no exploration, no learning.
/// Ties go to the lowest action index, or, with `ties`, are broken at random by it.
pub fn greedy_episode(
    world: &mut NavWorld,
    q: &QTable,
    mut ties: Option<&mut ChaCha8Rng>,
    mut path: Option<&mut Vec<(f64, f64)>>,
) -> NavEpisode {
    world.reset();
    let mut ret = 0.0;
    loop {
        if let Some(p) = path.as_deref_mut() {
            let (x, y, _) = world.pose();
            p.push((x, y));
        }
        let s = world.observe().state;
        let i = match ties.as_deref_mut() {
            Some(rng) => q.greedy_random_ties(s, rng),
            None => q.greedy(s),
        };
        let a = NavAction::from_index(i).unwrap_or(NavAction::Forward);
        let step = world.step(a);
        ret += step.reward;
        if step.outcome.is_over() {
            if let Some(p) = path.as_deref_mut() {
                let (x, y, _) = world.pose();
                p.push((x, y));
            }
            break;
        }
    }
    NavEpisode {
        ret,
        steps: world.steps(),
        outcome: world.outcome(),
    }
}

/// When the cumulative reward counts as stable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stability {
    /// Moving-average window, episodes.
    pub window: usize,
    /// Allowed distance of the moving average from its value at the stable episode, reward
    /// units.
    pub band: f64,
    /// Episodes after the stable one for which the average must stay in the band.
    pub horizon: usize,
}

impl Default for Stability {
    /// 10 episodes within ±10 for 50 episodes: one collision (−100 instead of about +40)
    /// in the window moves the average by 14, so a stable run has stopped colliding.
    fn default() -> Self {
        Self {
            window: 10,
            band: 10.0,
            horizon: 50,
        }
    }
}

/// The 1-based episode from which the run is stable (see [`Stability`]), or `None` if it
/// is not within the episodes given: censored.
pub fn stable_episode(episodes: &[NavEpisode], s: Stability) -> Option<usize> {
    if s.window == 0 || episodes.len() < s.window {
        return None;
    }
    let averages: Vec<f64> = episodes
        .windows(s.window)
        .map(|w| w.iter().map(|e| e.ret).sum::<f64>() / s.window as f64)
        .collect();
    (0..averages.len().saturating_sub(s.horizon))
        .find(|&k| {
            episodes[k..k + s.window]
                .iter()
                .all(|e| e.outcome == NavOutcome::Goal)
                && averages[k..=k + s.horizon]
                    .iter()
                    .all(|a| (a - averages[k]).abs() <= s.band)
        })
        .map(|k| k + 1)
}

/// Episodes to stability of runs, some censored, as `"72 ± 30"` over the runs that
/// stabilised, `"(3 of 20 censored)"` after; the mean, or `None` if every run is censored.
pub fn stable_summary(stable: &[Option<usize>]) -> (String, Option<f64>) {
    let done: Vec<f64> = stable.iter().flatten().map(|&e| e as f64).collect();
    let censored = stable.len() - done.len();
    if done.is_empty() {
        return (format!("all {censored} censored"), None);
    }
    let (m, sd) = mean_sd(&done);
    let mut text = format!("{m:.0} ± {sd:.0}");
    if censored > 0 {
        text.push_str(&format!(" ({censored} of {} censored)", stable.len()));
    }
    (text, Some(m))
}

/// One training run's record.
#[derive(Debug, Clone)]
pub struct NavRun {
    /// Every episode, in order.
    pub episodes: Vec<NavEpisode>,
    /// The learner at the end.
    pub learner: TdControlLearner,
    /// Paths of the first and the last episode.
    pub first_path: Vec<(f64, f64)>,
    /// See `first_path`.
    pub last_path: Vec<(f64, f64)>,
}

impl NavRun {
    /// The cumulative rewards.
    pub fn returns(&self) -> Vec<f64> {
        self.episodes.iter().map(|e| e.ret).collect()
    }

    /// The fraction of the last `n` episodes that reached the goal.
    pub fn final_success(&self, n: usize) -> f64 {
        let tail = &self.episodes[self.episodes.len().saturating_sub(n)..];
        tail.iter()
            .filter(|e| e.outcome == NavOutcome::Goal)
            .count() as f64
            / tail.len().max(1) as f64
    }
}

/// Trains for `episodes` episodes from `q0` (a zero table if `None`), seeded by `seed`.
pub fn train_run(
    world: &NavConfig,
    learner: TdControlConfig,
    q0: Option<QTable>,
    episodes: usize,
    seed: u64,
) -> Result<NavRun, ExperimentError> {
    let mut w = NavWorld::new(world.clone(), derive_seed(seed, 0, "nav-world"))
        .map_err(|e| ExperimentError::Option(e.to_string()))?;
    let learner_seed = derive_seed(seed, 0, "nav-learner");
    let mut l = match q0 {
        Some(q) => TdControlLearner::from_table(learner, q, learner_seed),
        None => TdControlLearner::new(learner, NAV_STATES, NavAction::COUNT, learner_seed),
    };
    let mut out = Vec::with_capacity(episodes);
    let (mut first_path, mut last_path) = (Vec::new(), Vec::new());
    for i in 0..episodes {
        let path = if i == 0 {
            Some(&mut first_path)
        } else if i + 1 == episodes {
            Some(&mut last_path)
        } else {
            None
        };
        out.push(train_episode(&mut w, &mut l, path));
    }
    Ok(NavRun {
        episodes: out,
        learner: l,
        first_path,
        last_path,
    })
}

/// A row of the paper's Tables 1 and 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperRow {
    /// Experiment number.
    pub exp: u32,
    /// α.
    pub alpha: f64,
    /// γ.
    pub gamma: f64,
    /// Initial ε.
    pub epsilon: f64,
    /// λ.
    pub lambda: f64,
    /// 0 or 10.
    pub obstacles: u32,
    /// Table 1: Sarsa(λ)'s episode of stable cumulative reward.
    pub sarsa: f64,
    /// Table 2: Q(λ)'s.
    pub q: f64,
}

/// Tables 1 and 2 of the paper, merged by experiment number.
pub fn paper_rows() -> Vec<PaperRow> {
    const SARSA: [f64; 32] = [
        28., 186., 15., 255., 113., 412., 123., 372., 15., 80., 22., 184., 145., 264., 109., 285.,
        65., 155., 58., 80., 185., 249., 213., 354., 86., 249., 115., 225., 181., 329., 189., 273.,
    ];
    const Q: [f64; 32] = [
        25., 107., 43., 300., 172., 427., 170., 319., 21., 197., 29., 137., 113., 171., 183., 260.,
        51., 99., 46., 83., 169., 225., 180., 288., 90., 186., 80., 137., 174., 286., 158., 259.,
    ];
    (0..32)
        .map(|i| {
            let bit = |b: usize| if i >> b & 1 == 1 { 0.5 } else { 0.1 };
            PaperRow {
                exp: i as u32 + 1,
                alpha: bit(4),
                gamma: bit(3),
                epsilon: bit(2),
                lambda: bit(1),
                obstacles: if i & 1 == 1 { 10 } else { 0 },
                sarsa: SARSA[i],
                q: Q[i],
            }
        })
        .collect()
}

/// The learner of a table row: the paper's replacing traces, ε decayed by 0.99 per
/// episode, exploration among the non-greedy actions.
pub fn row_learner(
    algorithm: TdAlgorithm,
    alpha: f64,
    gamma: f64,
    epsilon: f64,
    lambda: f64,
) -> TdControlConfig {
    TdControlConfig {
        algorithm,
        alpha,
        gamma,
        epsilon,
        lambda,
        epsilon_decay: 0.99,
        traces: TraceMode::Replacing,
        exploration: Exploration::NonGreedy,
    }
}

/// The world with `--world-param` overrides.
pub fn base_world(opts: &ExperimentOptions) -> Result<NavConfig, ExperimentError> {
    opts.nav_world(NavConfig::default())
}

/// Spearman's rank correlation (average ranks for ties).
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    fn ranks(v: &[f64]) -> Vec<f64> {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
        let mut r = vec![0.0; v.len()];
        let mut k = 0;
        while k < idx.len() {
            let mut m = k;
            while m + 1 < idx.len() && v[idx[m + 1]] == v[idx[k]] {
                m += 1;
            }
            for &i in &idx[k..=m] {
                r[i] = (k + m) as f64 / 2.0 + 1.0;
            }
            k = m + 1;
        }
        r
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let (ma, _) = mean_sd(&ra);
    let (mb, _) = mean_sd(&rb);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

fn curve(runs: &[&NavRun]) -> Vec<(f64, f64)> {
    let n = runs.first().map_or(0, |r| r.episodes.len());
    (0..n)
        .map(|i| {
            let m = runs.iter().map(|r| r.episodes[i].ret).sum::<f64>() / runs.len().max(1) as f64;
            (i as f64 + 1.0, m)
        })
        .collect()
}

/// Tables 1 and 2: every row, both algorithms, `opts.runs` runs of `opts.trials` episodes.
pub fn tables(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let rows = paper_rows();
    let world = base_world(opts)?;
    let algorithms = [TdAlgorithm::SarsaLambda, TdAlgorithm::QLambda];
    let jobs = rows.len() * algorithms.len() * opts.runs;
    let bar = opts.progress(jobs, "nav tables 1 and 2");
    let stability = Stability::default();
    let results = run_jobs(jobs, opts.threads, &bar, |j| {
        let alg = algorithms[(j / opts.runs) % 2];
        let row = rows[j / opts.runs / 2];
        let w = if row.obstacles == 0 {
            world.clone().without_obstacles()
        } else {
            run_layout(opts, &world, j % opts.runs, "nav-tables-layout")
        };
        let cfg = opts.nav_learner(row_learner(
            alg,
            row.alpha,
            row.gamma,
            row.epsilon,
            row.lambda,
        ))?;
        train_run(
            &w,
            cfg,
            None,
            opts.trials,
            derive_seed(opts.seed, j as u64, "nav-tables"),
        )
        .map(|r| {
            (
                stable_episode(&r.episodes, stability),
                r.final_success(10),
                r,
            )
        })
    });
    bar.finish_and_clear();
    let results = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    let cell = |row: usize, alg: usize| {
        &results[(row * 2 + alg) * opts.runs..(row * 2 + alg + 1) * opts.runs]
    };

    let mut md_rows = Vec::new();
    let mut csv_rows = Vec::new();
    let mut ours = [Vec::new(), Vec::new()];
    let mut ratios = [Vec::new(), Vec::new()];
    for (i, row) in rows.iter().enumerate() {
        let mut cols = vec![
            row.exp.to_string(),
            row.alpha.to_string(),
            row.gamma.to_string(),
            row.epsilon.to_string(),
            row.lambda.to_string(),
            row.obstacles.to_string(),
        ];
        let mut csv_cols = cols.clone();
        for (a, paper) in [(0, row.sarsa), (1, row.q)] {
            let stable: Vec<Option<usize>> = cell(i, a).iter().map(|r| r.0).collect();
            let success: Vec<f64> = cell(i, a).iter().map(|r| r.1).collect();
            let (text, m) = stable_summary(&stable);
            let (s, _) = mean_sd(&success);
            let censored = stable.iter().filter(|e| e.is_none()).count();
            // A row where no run stabilised counts at the budget in the group means.
            let m_or_budget = m.unwrap_or(opts.trials as f64);
            ours[a].push(m_or_budget);
            cols.push(format!("{paper:.0}"));
            cols.push(text);
            match m {
                Some(m) => {
                    ratios[a].push(m / paper);
                    cols.push(format!("{:.1}×", m / paper));
                }
                None => cols.push("–".into()),
            }
            cols.push(format!("{:.0} %", s * 100.0));
            csv_cols.extend([
                format!("{paper}"),
                m.map_or(String::new(), |m| format!("{m:.1}")),
                censored.to_string(),
                format!("{s:.3}"),
            ]);
        }
        md_rows.push(cols);
        csv_rows.push(csv_cols);
    }
    write_file(
        out,
        "nav_tables.csv",
        &csv(
            &[
                "exp",
                "alpha",
                "gamma",
                "epsilon",
                "lambda",
                "obstacles",
                "sarsa_paper",
                "sarsa_stable_mean",
                "sarsa_censored",
                "sarsa_final_success",
                "q_paper",
                "q_stable_mean",
                "q_censored",
                "q_final_success",
            ],
            csv_rows,
        ),
    )?;

    // The paper's claims, checked on both its numbers and ours.
    let paper = [
        rows.iter().map(|r| r.sarsa).collect::<Vec<_>>(),
        rows.iter().map(|r| r.q).collect::<Vec<_>>(),
    ];
    let group_mean = |v: &[f64], pick: &dyn Fn(&PaperRow) -> bool| {
        let sel: Vec<f64> = rows
            .iter()
            .zip(v)
            .filter(|(r, _)| pick(r))
            .map(|(_, x)| *x)
            .collect();
        mean_sd(&sel).0
    };
    let mut claims = Vec::new();
    for (a, name) in [(0, "Sarsa(λ)"), (1, "Q(λ)")] {
        for (what, pick_lo, pick_hi) in [
            (
                "0 → 10 obstacles",
                &(|r: &PaperRow| r.obstacles == 0) as &dyn Fn(&PaperRow) -> bool,
                &(|r: &PaperRow| r.obstacles == 10) as &dyn Fn(&PaperRow) -> bool,
            ),
            (
                "ε 0.1 → 0.5",
                &|r: &PaperRow| r.epsilon == 0.1,
                &|r: &PaperRow| r.epsilon == 0.5,
            ),
            (
                "α 0.1 → 0.5",
                &|r: &PaperRow| r.alpha == 0.1,
                &|r: &PaperRow| r.alpha == 0.5,
            ),
            (
                "γ 0.1 → 0.5",
                &|r: &PaperRow| r.gamma == 0.1,
                &|r: &PaperRow| r.gamma == 0.5,
            ),
            (
                "λ 0.1 → 0.5",
                &|r: &PaperRow| r.lambda == 0.1,
                &|r: &PaperRow| r.lambda == 0.5,
            ),
        ] {
            claims.push(vec![
                name.to_string(),
                what.to_string(),
                format!(
                    "{:.0} → {:.0}",
                    group_mean(&paper[a], pick_lo),
                    group_mean(&paper[a], pick_hi)
                ),
                format!(
                    "{:.0} → {:.0}",
                    group_mean(&ours[a], pick_lo),
                    group_mean(&ours[a], pick_hi)
                ),
            ]);
        }
        claims.push(vec![
            name.to_string(),
            "rank correlation with the paper (Spearman)".into(),
            "1".into(),
            format!("{:.2}", spearman(&paper[a], &ours[a])),
        ]);
    }
    let faster = |v: &[Vec<f64>; 2], range: std::ops::Range<usize>, a: usize| {
        range.filter(|&i| v[a][i] < v[1 - a][i]).count()
    };
    claims.push(vec![
        "both".into(),
        "Sarsa(λ) faster in experiments 1–16".into(),
        format!("{} of 16", faster(&paper, 0..16, 0)),
        format!("{} of 16", faster(&ours, 0..16, 0)),
    ]);
    claims.push(vec![
        "both".into(),
        "Q(λ) faster in experiments 17–32".into(),
        format!("{} of 16", faster(&paper, 16..32, 1)),
        format!("{} of 16", faster(&ours, 16..32, 1)),
    ]);

    // Figure 9: the paper's columns and ours by experiment.
    let by_exp = |v: &[f64]| {
        v.iter()
            .enumerate()
            .map(|(i, &y)| (i as f64 + 1.0, y))
            .collect()
    };
    let fig9 = [
        Series {
            label: "Sarsa(λ), paper".into(),
            points: by_exp(&paper[0]),
        },
        Series {
            label: "Q(λ), paper".into(),
            points: by_exp(&paper[1]),
        },
        Series {
            label: "Sarsa(λ), reflex".into(),
            points: by_exp(&ours[0]),
        },
        Series {
            label: "Q(λ), reflex".into(),
            points: by_exp(&ours[1]),
        },
    ];
    plot::curves(
        &out.join("nav_fig9_stable_episode.png"),
        "Episode of stable cumulative reward, by experiment (Fig. 9)",
        ("experiment", 0.5..32.5),
        ("episode", 0.0..(opts.trials as f64).max(450.0)),
        &fig9,
    )?;
    // Cumulative reward per episode, experiments 1 and 2 (no obstacles, 10 obstacles).
    let mut reward = Vec::new();
    for (row, label) in [(0, "no obstacles"), (1, "10 obstacles")] {
        for (a, name) in [(0, "Sarsa(λ)"), (1, "Q(λ)")] {
            let runs: Vec<&NavRun> = cell(row, a).iter().map(|r| &r.2).collect();
            reward.push(Series {
                label: format!("{name}, {label}"),
                points: curve(&runs),
            });
        }
    }
    plot::curves(
        &out.join("nav_reward_exp1_exp2.png"),
        &format!(
            "Cumulative reward per episode, experiments 1 and 2 (mean of {} runs)",
            opts.runs
        ),
        ("episode", 1.0..opts.trials as f64),
        ("cumulative reward", plot::y_range(&reward)),
        &reward,
    )?;

    // How much the numbers owe to the band: the same runs judged with other bands.
    let mut sensitivity = Vec::new();
    for band in [5.0, 10.0, 25.0, 50.0] {
        let st = Stability { band, ..stability };
        let mut row = vec![format!("±{band}")];
        for a in 0..2 {
            for obstacles in [0, 10] {
                let v: Vec<Option<usize>> = rows
                    .iter()
                    .enumerate()
                    .filter(|(_, r)| r.obstacles == obstacles)
                    .flat_map(|(i, _)| cell(i, a).iter())
                    .map(|r| stable_episode(&r.2.episodes, st))
                    .collect();
                row.push(stable_summary(&v).0);
            }
        }
        sensitivity.push(row);
    }
    let paper_mean = |a: usize, obstacles: u32| {
        let v: Vec<f64> = rows
            .iter()
            .zip(&paper[a])
            .filter(|(r, _)| r.obstacles == obstacles)
            .map(|(_, x)| *x)
            .collect();
        format!("{:.0}", mean_sd(&v).0)
    };
    sensitivity.push(vec![
        "paper".into(),
        paper_mean(0, 0),
        paper_mean(0, 10),
        paper_mean(1, 0),
        paper_mean(1, 10),
    ]);
    let sensitivity = markdown_table(
        &[
            "band",
            "Sarsa(λ), 0 obst.",
            "Sarsa(λ), 10 obst.",
            "Q(λ), 0 obst.",
            "Q(λ), 10 obst.",
        ],
        &sensitivity,
    );
    let table = markdown_table(
        &[
            "exp",
            "α",
            "γ",
            "ε",
            "λ",
            "obst.",
            "Sarsa(λ) paper",
            "Sarsa(λ) reflex",
            "× paper",
            "success",
            "Q(λ) paper",
            "Q(λ) reflex",
            "× paper",
            "success",
        ],
        &md_rows,
    );
    let range = |v: &[f64]| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        format!("{lo:.1}–{hi:.1}×")
    };
    let ratio_line = format!(
        "Row by row, reflex's episodes over the paper's: Sarsa(λ) {}, Q(λ) {}. A censored run \
         never stabilised within the budget; a row's mean is over the runs that did, so a row \
         with censored runs is biased low.",
        range(&ratios[0]),
        range(&ratios[1])
    );
    let claims = markdown_table(&["algorithm", "comparison", "paper", "reflex"], &claims);
    Ok(Section {
        title: "Navigation: Tables 1 and 2 (episodes until the cumulative reward is stable)".into(),
        body: format!(
            "{} runs of {} episodes per cell; {layouts}; stable = from the first episode whose \
             {}-episode window all reached the goal and whose moving average then stays within \
             ±{} for {} episodes; reflex columns are mean ± sd over the runs that stabilised, \
             success = share of the last 10 episodes that reached the goal.\n\n{table}\n{ratio_line}\n\n\
             Group means (episodes; a row where every run was censored counts at the budget):\n\n{claims}\n\
             Mean episode of stability over the rows, by the band the definition allows:\n\n{sensitivity}\n\
             Files: `nav_tables.csv`, `nav_fig9_stable_episode.png`, `nav_reward_exp1_exp2.png`.\n",
            opts.runs,
            opts.trials,
            stability.window,
            stability.band,
            stability.horizon,
            layouts = layouts_text(opts),
        ),
    })
}

/// How the obstacle rows' layouts were chosen, for the report.
fn layouts_text(opts: &ExperimentOptions) -> String {
    if opts.world_params.contains_key("obstacles") {
        "obstacle rows in the layout `--world-param obstacles` gives".into()
    } else {
        format!(
            "each run's obstacle rows in a layout of its own, {TABLE_LAYOUT_OBSTACLES} random \
             obstacles from seed {TABLE_LAYOUTS_SEED} and the run's index (the same layouts for \
             every row and algorithm), so a cell is a mean over {} layouts",
            opts.runs
        )
    }
}

/// Run `run`'s training layout in Table 3 and the other layout its transferred table is
/// learned in: two random layouts of its own, or, when `--world-param obstacles` names the
/// training layout, that one and ten random obstacles from [`TRANSFER_LAYOUT_SEED`].
pub fn transfer_layouts(
    opts: &ExperimentOptions,
    world: &NavConfig,
    run: usize,
) -> (NavConfig, NavConfig) {
    let other = if opts.world_params.contains_key("obstacles") {
        world
            .clone()
            .with_random_obstacles(TABLE_LAYOUT_OBSTACLES, TRANSFER_LAYOUT_SEED)
    } else {
        run_layout(opts, world, run, "nav-transfer-other")
    };
    (run_layout(opts, world, run, "nav-transfer-layout"), other)
}

/// Table 3's parameters: α 0.1, γ 0.7, ε 0.15, λ 0.8.
pub fn table3_learner(algorithm: TdAlgorithm) -> TdControlConfig {
    row_learner(algorithm, 0.1, 0.7, 0.15, 0.8)
}

/// Table 3: episodes to stability in the training layout from a zero table against a table
/// learned first in another 10-obstacle layout (ε starts again at 0.15).
pub fn transfer(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let world = base_world(opts)?;
    let algorithms = [TdAlgorithm::SarsaLambda, TdAlgorithm::QLambda];
    let jobs = algorithms.len() * opts.runs;
    let bar = opts.progress(jobs, "nav table 3");
    let stability = Stability::default();
    let results = run_jobs(jobs, opts.threads, &bar, |j| {
        let alg = algorithms[j / opts.runs];
        let cfg = opts.nav_learner(table3_learner(alg))?;
        let seed = derive_seed(opts.seed, j as u64, "nav-transfer");
        let (here, other) = transfer_layouts(opts, &world, j % opts.runs);
        let zero = train_run(&here, cfg, None, opts.trials, seed)?;
        let pre = train_run(&other, cfg, None, opts.trials, derive_seed(seed, 1, "pre"))?;
        let moved = train_run(&here, cfg, Some(pre.learner.q().clone()), opts.trials, seed)?;
        let s = |r: &NavRun| stable_episode(&r.episodes, stability);
        Ok::<_, ExperimentError>((s(&zero), s(&moved), zero, moved))
    });
    bar.finish_and_clear();
    let results = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    let paper = [(136.0, 100.0), (107.0, 90.0)];
    let mut rows = Vec::new();
    let mut csv_rows = Vec::new();
    let mut reward = Vec::new();
    for (a, alg) in algorithms.iter().enumerate() {
        let cell = &results[a * opts.runs..(a + 1) * opts.runs];
        let zero: Vec<Option<usize>> = cell.iter().map(|r| r.0).collect();
        let moved: Vec<Option<usize>> = cell.iter().map(|r| r.1).collect();
        let ((zero_text, zm), (moved_text, tm)) = (stable_summary(&zero), stable_summary(&moved));
        let censored = |v: &[Option<usize>]| v.iter().filter(|e| e.is_none()).count().to_string();
        let mean = |m: Option<f64>| m.map_or(String::new(), |m| format!("{m:.1}"));
        rows.push(vec![
            alg.label().to_string(),
            format!("{:.0}", paper[a].0),
            zero_text,
            format!("{:.0}", paper[a].1),
            moved_text,
        ]);
        csv_rows.push(vec![
            alg.as_str().to_string(),
            paper[a].0.to_string(),
            mean(zm),
            censored(&zero),
            paper[a].1.to_string(),
            mean(tm),
            censored(&moved),
        ]);
        let zero: Vec<&NavRun> = cell.iter().map(|r| &r.2).collect();
        let moved: Vec<&NavRun> = cell.iter().map(|r| &r.3).collect();
        reward.push(Series {
            label: format!("{}, zero Q", alg.label()),
            points: curve(&zero),
        });
        reward.push(Series {
            label: format!("{}, Q from another layout", alg.label()),
            points: curve(&moved),
        });
    }
    write_file(
        out,
        "nav_table3.csv",
        &csv(
            &[
                "algorithm",
                "zero_paper",
                "zero_mean",
                "zero_censored",
                "transfer_paper",
                "transfer_mean",
                "transfer_censored",
            ],
            csv_rows,
        ),
    )?;
    plot::curves(
        &out.join("nav_table3_reward.png"),
        &format!(
            "Cumulative reward per episode, Table 3 parameters (mean of {} runs)",
            opts.runs
        ),
        ("episode", 1.0..opts.trials as f64),
        ("cumulative reward", plot::y_range(&reward)),
        &reward,
    )?;
    let table = markdown_table(
        &[
            "algorithm",
            "zero Q, paper",
            "zero Q, reflex",
            "learned elsewhere, paper",
            "learned elsewhere, reflex",
        ],
        &rows,
    );
    Ok(Section {
        title: "Navigation: Table 3 (zero Q table against one learned in another layout)".into(),
        body: format!(
            "α 0.1, γ 0.7, ε 0.15, λ 0.8; {} runs of {} episodes, {layouts}; the transferred \
             table was learned for {} episodes among 10 other random obstacles, then ε restarts \
             at 0.15. Mean ± sd over the runs that stabilised.\n\n{table}\n\
             Files: `nav_table3.csv`, `nav_table3_reward.png`.\n",
            opts.runs,
            opts.trials,
            opts.trials,
            layouts = layouts_text(opts),
        ),
    })
}

/// One frozen-test copy: (goal, collision, steps) in the training and the unseen layout,
/// the training run, and the training layout again with ties broken at random.
type TestCell = ((f64, f64, f64), (f64, f64, f64), NavRun, (f64, f64, f64));

/// A copy whose frozen policy reaches the goal in fewer than half the test episodes: in
/// practice one at 0 %, circling in every episode (the paper's "vicious circle").
const FAILED_COPY: f64 = 0.5;

/// Success rate and mean steps of `episodes` greedy episodes of `q` in `world`.
/// With `random_ties`, ties among the best actions are broken at random (seeded).
pub fn frozen_test(
    world: &NavConfig,
    q: &QTable,
    episodes: usize,
    seed: u64,
    random_ties: bool,
) -> Result<(f64, f64, f64), ExperimentError> {
    let mut w =
        NavWorld::new(world.clone(), seed).map_err(|e| ExperimentError::Option(e.to_string()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 0, "ties"));
    let results: Vec<NavEpisode> = (0..episodes)
        .map(|_| greedy_episode(&mut w, q, random_ties.then_some(&mut rng), None))
        .collect();
    let n = episodes.max(1) as f64;
    let goal = results
        .iter()
        .filter(|e| e.outcome == NavOutcome::Goal)
        .count() as f64
        / n;
    let collision = results
        .iter()
        .filter(|e| e.outcome == NavOutcome::Collision)
        .count() as f64
        / n;
    let steps = results.iter().map(|e| f64::from(e.steps)).sum::<f64>() / n;
    Ok((goal, collision, steps))
}

/// The frozen test: train with Table 3's parameters in the training layout, then run the
/// greedy policy for `opts.episodes` fresh episodes there and in an unseen random layout.
/// Run 0's tables are saved as checkpoints for `reflex eval`.
pub fn test_phase(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let world = base_world(opts)?;
    let unseen = world.clone().with_random_obstacles(10, UNSEEN_LAYOUT_SEED);
    let algorithms = [TdAlgorithm::SarsaLambda, TdAlgorithm::QLambda];
    let jobs = algorithms.len() * opts.runs;
    let bar = opts.progress(jobs, "nav frozen test");
    let results = run_jobs(jobs, opts.threads, &bar, |j| {
        let alg = algorithms[j / opts.runs];
        let seed = derive_seed(opts.seed, j as u64, "nav-test");
        let run = train_run(
            &world,
            opts.nav_learner(table3_learner(alg))?,
            None,
            opts.trials,
            seed,
        )?;
        let q = run.learner.q().clone();
        let test = |layout: &NavConfig, stream: u64, random_ties: bool| {
            let test_seed = derive_seed(seed, stream, "test");
            frozen_test(layout, &q, opts.episodes, test_seed, random_ties)
        };
        let seen = test(&world, 1, false)?;
        let new = test(&unseen, 2, false)?;
        let ties = test(&world, 1, true)?;
        Ok::<_, ExperimentError>((seen, new, run, ties))
    });
    bar.finish_and_clear();
    let results = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    let mut rows = Vec::new();
    let mut csv_rows = Vec::new();
    let mut copy_rows = Vec::new();
    let obstacles = |c: &NavConfig| -> Result<Vec<(f64, f64, f64)>, ExperimentError> {
        Ok(c.resolve_obstacles()
            .map_err(|e| ExperimentError::Option(e.to_string()))?
            .iter()
            .map(|o| (o.x, o.y, o.r))
            .collect())
    };
    for (a, alg) in algorithms.iter().enumerate() {
        let cell = &results[a * opts.runs..(a + 1) * opts.runs];
        let col = |f: &dyn Fn(&TestCell) -> f64| mean_sd(&cell.iter().map(f).collect::<Vec<_>>());
        let (sg, sgsd) = col(&|r| r.0.0);
        let (sc, _) = col(&|r| r.0.1);
        let (ss, _) = col(&|r| r.0.2);
        let (ug, ugsd) = col(&|r| r.1.0);
        let (uc, _) = col(&|r| r.1.1);
        let (us, _) = col(&|r| r.1.2);
        let (tg, tgsd) = col(&|r| r.3.0);
        let failed = |f: &dyn Fn(&TestCell) -> f64| {
            let n = cell.iter().filter(|r| f(r) < FAILED_COPY).count();
            format!("{n} of {}", cell.len())
        };
        rows.push(vec![
            alg.label().to_string(),
            format!("{:.1} % ± {:.1}", sg * 100.0, sgsd * 100.0),
            failed(&|r| r.0.0),
            format!("{:.1} %", sc * 100.0),
            format!("{ss:.0}"),
            format!("{:.1} % ± {:.1}", tg * 100.0, tgsd * 100.0),
            failed(&|r| r.3.0),
            format!("{:.1} % ± {:.1}", ug * 100.0, ugsd * 100.0),
            format!("{:.1} %", uc * 100.0),
            format!("{us:.0}"),
        ]);
        for (i, r) in cell.iter().enumerate() {
            copy_rows.push(vec![
                alg.as_str().into(),
                i.to_string(),
                format!("{:.4}", r.0.0),
                format!("{:.4}", r.3.0),
                format!("{:.4}", r.1.0),
            ]);
        }
        csv_rows.push(vec![
            alg.as_str().into(),
            format!("{sg:.4}"),
            format!("{sc:.4}"),
            format!("{ss:.1}"),
            format!("{ug:.4}"),
            format!("{uc:.4}"),
            format!("{us:.1}"),
        ]);
        // Run 0: its table for `reflex eval`, and its paths.
        let run0 = &cell[0].2;
        let ckpt = out.join(format!("nav-{}.json", alg.as_str()));
        reflex_runtime::checkpoint::save(&ckpt, &run0.learner.state()).map_err(|e| {
            ExperimentError::Io {
                path: ckpt.clone(),
                source: std::io::Error::other(e.to_string()),
            }
        })?;
        let mut test_path = Vec::new();
        let mut w = NavWorld::new(world.clone(), derive_seed(opts.seed, a as u64, "nav-path"))
            .map_err(|e| ExperimentError::Option(e.to_string()))?;
        greedy_episode(&mut w, run0.learner.q(), None, Some(&mut test_path));
        let mut unseen_path = Vec::new();
        let mut wu = NavWorld::new(unseen.clone(), derive_seed(opts.seed, a as u64, "nav-path"))
            .map_err(|e| ExperimentError::Option(e.to_string()))?;
        greedy_episode(&mut wu, run0.learner.q(), None, Some(&mut unseen_path));
        let c = &world;
        plot::arena_paths(
            &out.join(format!("nav_paths_{}.png", alg.as_str())),
            &format!(
                "{}: first and last training episode, greedy test",
                alg.label()
            ),
            (c.width_mm, c.height_mm),
            &obstacles(c)?,
            ((c.target[0], c.target[1]), c.goal_radius_mm),
            &[
                Series {
                    label: "episode 1".into(),
                    points: run0.first_path.clone(),
                },
                Series {
                    label: format!("episode {}", opts.trials),
                    points: run0.last_path.clone(),
                },
                Series {
                    label: "greedy test".into(),
                    points: test_path,
                },
            ],
        )?;
        plot::arena_paths(
            &out.join(format!("nav_paths_unseen_{}.png", alg.as_str())),
            &format!("{}: greedy test in an unseen layout", alg.label()),
            (c.width_mm, c.height_mm),
            &obstacles(&unseen)?,
            ((c.target[0], c.target[1]), c.goal_radius_mm),
            &[Series {
                label: "greedy test".into(),
                points: unseen_path,
            }],
        )?;
    }
    write_file(
        out,
        "nav_test.csv",
        &csv(
            &[
                "algorithm",
                "training_success",
                "training_collisions",
                "training_steps",
                "unseen_success",
                "unseen_collisions",
                "unseen_steps",
            ],
            csv_rows,
        ),
    )?;
    write_file(
        out,
        "nav_test_copies.csv",
        &csv(
            &[
                "algorithm",
                "copy",
                "training_success",
                "training_success_random_ties",
                "unseen_success",
            ],
            copy_rows,
        ),
    )?;
    let table = markdown_table(
        &[
            "algorithm",
            "training layout: goal",
            "copies under 50 %",
            "collision",
            "steps",
            "random ties: goal",
            "copies under 50 %",
            "unseen layout: goal",
            "collision",
            "steps",
        ],
        &rows,
    );
    Ok(Section {
        title: "Navigation: frozen test of the learned policy".into(),
        body: format!(
            "{} copies trained for {} episodes with Table 3's parameters, then {} greedy episodes \
             each (no exploration, no learning, noise on) in the training layout and in ten \
             random obstacles never seen in training (seed {UNSEEN_LAYOUT_SEED}). Ties among \
             the best actions go to the lowest index (Forward, Left, Right); \"random ties\" \
             tests the same tables with ties broken at random, as learning breaks them. The \
             paper reports no figure for this phase.\n\n{table}\nFiles: `nav_test.csv`, \
             `nav_test_copies.csv` (per copy), \
             `nav-<algorithm>.json` (run 0's table, for `reflex eval`), `nav_paths_*.png`.\n",
            opts.runs, opts.trials, opts.episodes
        ),
    })
}

/// Runs one navigation experiment by name.
pub fn run(name: &str, opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    match name {
        "nav-tables" => tables(opts, out),
        "nav-transfer" => transfer(opts, out),
        "nav-test" => test_phase(opts, out),
        other => Err(ExperimentError::Option(format!(
            "unknown experiment {other:?}; expected one of {NAV_EXPERIMENTS:?}"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Episodes to stability of `runs` runs of paper row `exp` (1-based) with `alg`.
    fn stable_episodes(exp: usize, alg: TdAlgorithm, runs: u64) -> Vec<f64> {
        let row = paper_rows()[exp - 1];
        let base = NavConfig::default();
        let opts = ExperimentOptions::default();
        let cfg = row_learner(alg, row.alpha, row.gamma, row.epsilon, row.lambda);
        (0..runs)
            .map(|r| {
                // The tables' protocol: each run in a random layout of its own.
                let world = if row.obstacles == 0 {
                    base.clone().without_obstacles()
                } else {
                    run_layout(&opts, &base, r as usize, "nav-tables-layout")
                };
                let run = train_run(&world, cfg, None, 500, derive_seed(7, r, "findings")).unwrap();
                // A censored run counts at the budget: a lower bound.
                stable_episode(&run.episodes, Stability::default()).unwrap_or(500) as f64
            })
            .collect()
    }

    /// `slower` takes more episodes than `faster`, by more than twice the standard error
    /// of the difference of their means.
    fn assert_slower(slower: &[f64], faster: &[f64], finding: &str) {
        let (ms, sds) = mean_sd(slower);
        let (mf, sdf) = mean_sd(faster);
        let se = (sds.powi(2) / slower.len() as f64 + sdf.powi(2) / faster.len() as f64).sqrt();
        assert!(
            ms - mf > 2.0 * se,
            "{finding}: {ms:.0} against {mf:.0} episodes, standard error {se:.0}"
        );
    }

    /// The paper's qualitative findings, as the suite checks them: 30 runs a cell.
    #[test]
    fn the_papers_findings_hold_obstacles_and_a_large_epsilon_slow_learning_q_lambda_is_faster() {
        use TdAlgorithm::{QLambda, SarsaLambda};
        let sarsa_1 = stable_episodes(1, SarsaLambda, 30);
        // Experiment 2 is experiment 1 with 10 obstacles; experiment 5 has ε 0.5.
        assert_slower(&stable_episodes(2, SarsaLambda, 30), &sarsa_1, "obstacles");
        assert_slower(&stable_episodes(5, SarsaLambda, 30), &sarsa_1, "ε 0.5");
        // Experiments 17-32 (α 0.5): Q(λ) stabilises sooner than Sarsa(λ) (paper: in 14
        // of 16). Pooled over three of them.
        let pool = |alg| -> Vec<f64> {
            [17, 19, 25]
                .into_iter()
                .flat_map(|e| stable_episodes(e, alg, 30))
                .collect()
        };
        assert_slower(
            &pool(SarsaLambda),
            &pool(QLambda),
            "Q(λ) against Sarsa(λ) at α 0.5",
        );
    }

    /// Table 3's finding, as a head start: a table learned among other obstacles reaches
    /// the goal more often in the first 20 episodes than a zero table, by more than twice
    /// the standard error, over 30 runs each in layouts of their own.
    #[test]
    fn a_table_learned_in_another_layout_gives_a_head_start() {
        let opts = ExperimentOptions::default();
        let base = NavConfig::default();
        let cfg = table3_learner(TdAlgorithm::SarsaLambda);
        let early_goals = |r: &NavRun| {
            r.episodes[..20]
                .iter()
                .filter(|e| e.outcome == NavOutcome::Goal)
                .count() as f64
        };
        let (mut zero, mut moved) = (Vec::new(), Vec::new());
        for run in 0..30 {
            let (here, other) = transfer_layouts(&opts, &base, run);
            let seed = derive_seed(11, run as u64, "transfer-finding");
            let pre = train_run(&other, cfg, None, 300, derive_seed(seed, 1, "pre")).unwrap();
            zero.push(early_goals(&train_run(&here, cfg, None, 20, seed).unwrap()));
            let q = Some(pre.learner.q().clone());
            moved.push(early_goals(&train_run(&here, cfg, q, 20, seed).unwrap()));
        }
        // More goals is better: the zero table is the "slower" one.
        let (z, m) = (mean_sd(&zero).0, mean_sd(&moved).0);
        eprintln!("goals in the first 20 episodes: zero table {z:.1}, transferred {m:.1}");
        let negate = |v: &[f64]| v.iter().map(|x| -x).collect::<Vec<_>>();
        assert_slower(&negate(&zero), &negate(&moved), "transfer");
    }

    #[test]
    fn the_paper_rows_are_the_full_factorial() {
        let rows = paper_rows();
        assert_eq!(rows.len(), 32);
        assert_eq!(
            (rows[0].alpha, rows[0].obstacles, rows[0].sarsa, rows[0].q),
            (0.1, 0, 28.0, 25.0)
        );
        let r = rows[19];
        assert_eq!(
            (r.exp, r.alpha, r.gamma, r.epsilon, r.lambda, r.obstacles),
            (20, 0.5, 0.1, 0.1, 0.5, 10)
        );
        assert_eq!((r.sarsa, r.q), (80.0, 83.0));
        assert_eq!(rows[31].q, 259.0);
    }

    fn episodes(runs: &[(usize, f64, NavOutcome)]) -> Vec<NavEpisode> {
        runs.iter()
            .flat_map(|&(n, ret, outcome)| {
                std::iter::repeat_n(
                    NavEpisode {
                        ret,
                        steps: 40,
                        outcome,
                    },
                    n,
                )
            })
            .collect()
    }

    #[test]
    fn stability_is_where_the_average_settles_and_does_not_depend_on_the_budget() {
        use NavOutcome::{Collision, Goal};
        let s = Stability::default();
        let r = episodes(&[(30, -500.0, Collision), (100, 40.0, Goal)]);
        assert_eq!(stable_episode(&r, s), Some(31));
        // Episode 31's window and the 50 after it end at episode 90; the budget beyond that
        // changes nothing, and a budget short of it censors the run.
        assert_eq!(stable_episode(&r[..90], s), Some(31));
        assert_eq!(stable_episode(&r[..89], s), None);
        // A collision within the horizon pulls the average out of the band again.
        let mut late = r.clone();
        late[60] = NavEpisode {
            ret: -120.0,
            steps: 3,
            outcome: Collision,
        };
        assert_eq!(stable_episode(&late, s), Some(62));
        // A plateau of collisions is not stability.
        assert_eq!(
            stable_episode(&episodes(&[(200, -100.0, Collision)]), s),
            None
        );
        assert_eq!(stable_episode(&r[..5], s), None);
    }

    #[test]
    fn censored_runs_are_counted_apart() {
        let (text, mean) = stable_summary(&[Some(20), None, Some(40)]);
        assert_eq!(
            (text.as_str(), mean),
            ("30 ± 14 (1 of 3 censored)", Some(30.0))
        );
        assert_eq!(
            stable_summary(&[None, None]),
            ("all 2 censored".into(), None)
        );
    }

    #[test]
    fn spearman_of_a_monotone_map_is_one() {
        assert!((spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 35.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
    }

    #[test]
    fn both_learners_learn_to_reach_the_target() {
        let world = NavConfig::default().without_obstacles();
        for alg in [TdAlgorithm::SarsaLambda, TdAlgorithm::QLambda] {
            let run = train_run(&world, table3_learner(alg), None, 200, 1).unwrap();
            let early = run.episodes[..10].iter().map(|e| e.ret).sum::<f64>() / 10.0;
            let late = run.episodes[180..].iter().map(|e| e.ret).sum::<f64>() / 20.0;
            assert!(late > early + 50.0, "{alg:?}: {early} -> {late}");
            assert!(
                run.final_success(20) >= 0.9,
                "{alg:?}: {}",
                run.final_success(20)
            );
            let (goal, _, _) = frozen_test(&world, run.learner.q(), 50, 9, false).unwrap();
            assert!(goal >= 0.9, "{alg:?} frozen: {goal}");
        }
    }

    #[test]
    fn a_transferred_table_starts_ahead_of_a_zero_one() {
        // The first episodes from a table learned elsewhere beat those from zeros.
        let world = NavConfig::default().without_obstacles();
        let cfg = table3_learner(TdAlgorithm::QLambda);
        let pre = train_run(
            &world.clone().with_random_obstacles(3, 2),
            cfg,
            None,
            300,
            4,
        )
        .unwrap();
        let mean10 = |r: &NavRun| r.episodes[..10].iter().map(|e| e.ret).sum::<f64>() / 10.0;
        let zero = train_run(&world, cfg, None, 10, 5).unwrap();
        let moved = train_run(&world, cfg, Some(pre.learner.q().clone()), 10, 5).unwrap();
        assert!(
            mean10(&moved) > mean10(&zero),
            "{} vs {}",
            mean10(&moved),
            mean10(&zero)
        );
    }
}
