//! The trailer papers' experiments: the repeatability paper's Figs. 2, 3, 5, 6 and Table 1,
//! and the slides' simulation cases and four-version comparison. Each writes CSV and PNG
//! files into the output directory and returns its section of `report.md`.

use std::path::Path;

use reflex_learners::{HougenConfig, HougenLearner, HougenVariant};
use reflex_trailer::{StartDistribution, TrailerConfig};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::episode::TrailerLoop;
use crate::parallel::{derive_seed, run_jobs};
use crate::plot::{self, Series};
use crate::report::{
    ExperimentError, ExperimentOptions, Section, csv, markdown_table, pct, write_file,
};
use crate::training::{LearningCurve, RandomSteering, TrainingSpec, evaluate, train};

/// The experiments, by command-line name.
pub const EXPERIMENTS: &[&str] = &[
    "learning-curve",
    "start-distributions",
    "table1",
    "cases",
    "partitions",
];

/// The repeatability paper's setup: learned 8×8 partition, cooperative response, goal
/// angle ±60°, hitch ±15°, with the given start distribution.
/// `--learner-param`/`--world-param` overrides from `opts` apply underneath; the result
/// is checked as a graph's params would be.
pub fn paper_spec(
    opts: &ExperimentOptions,
    start: StartDistribution,
) -> Result<TrainingSpec, ExperimentError> {
    let world = TrailerConfig {
        start_distribution: start,
        ..opts.world(TrailerConfig::default())?
    };
    let learner = opts.learner(HougenConfig::default())?;
    checked(TrainingSpec {
        world,
        learner,
        trials: opts.trials,
    })
}

/// `spec` if its world and learner can run together; otherwise an error naming the
/// parameter.
fn checked(spec: TrainingSpec) -> Result<TrainingSpec, ExperimentError> {
    spec.world
        .validate()
        .map_err(|e| ExperimentError::Option(format!("--world-param: {e}")))?;
    spec.learner
        .validate()
        .map_err(|e| ExperimentError::Option(format!("--learner-param: {e}")))?;
    if spec.world.input_count() != spec.learner.inputs {
        return Err(ExperimentError::Option(format!(
            "a world with {} trailer(s) gives {} inputs but the learner takes inputs = {}",
            spec.world.trailers,
            spec.world.input_count(),
            spec.learner.inputs
        )));
    }
    Ok(spec)
}

/// "learned-cooperative 8×8", for labels.
fn describe(learner: &HougenConfig) -> String {
    let u = learner.units;
    if learner.inputs == 3 {
        format!("{} {u}×{u}×{u}", learner.variant)
    } else {
        format!("{} {u}×{u}", learner.variant)
    }
}

fn curve(
    opts: &ExperimentOptions,
    spec: &TrainingSpec,
    label: &str,
) -> (LearningCurve, Vec<crate::training::TrainingRun>) {
    let bar = opts.progress(opts.runs, label);
    let runs = run_jobs(opts.runs, opts.threads, &bar, |r| {
        train(spec, opts.seed, r as u64, &[])
    });
    bar.finish_and_clear();
    let records: Vec<_> = runs.iter().map(|r| r.records.clone()).collect();
    (LearningCurve::from_runs(label, &records), runs)
}

/// Fig. 3 and Fig. 6: average success per trial over `runs` runs, uniform and pull-forward
/// starts; plus the untrained-network and random-control baselines.
pub fn learning_curve(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let uniform_spec = paper_spec(opts, StartDistribution::Uniform)?;
    let pull_spec = paper_spec(opts, StartDistribution::PullForward)?;
    let (uniform, _) = curve(opts, &uniform_spec, "uniform starts");
    let (pull, pull_runs) = curve(opts, &pull_spec, "pull-forward starts");
    let fallbacks: u32 = pull_runs.iter().map(|r| r.pull_forward_fallbacks).sum();

    // Baselines on the uniform task: each run's untrained network, frozen, and coin-flip
    // steering.
    let baseline_episodes = 100;
    let bar = opts.progress(opts.runs, "untrained baselines");
    let baselines = run_jobs(opts.runs, opts.threads, &bar, |r| {
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(opts.seed, r as u64, "learner"));
        let untrained = HougenLearner::new(uniform_spec.learner.clone(), &mut rng);
        let world_seed = derive_seed(opts.seed, r as u64, "baseline");
        let net = evaluate(
            &untrained,
            &uniform_spec.world,
            baseline_episodes,
            world_seed,
        );
        let mut random = RandomSteering::new(derive_seed(opts.seed, r as u64, "coin"), 30.0);
        let mut lp = TrailerLoop::new(
            uniform_spec.world.clone(),
            world_seed,
            uniform_spec.learner.throttle,
        );
        let coin = (0..baseline_episodes)
            .filter(|_| lp.run_trial(&mut random).success())
            .count();
        (net.successes, coin)
    });
    bar.finish_and_clear();
    let total = (opts.runs * baseline_episodes) as f64;
    let net_rate = baselines.iter().map(|b| b.0).sum::<usize>() as f64 / total;
    let coin_rate = baselines.iter().map(|b| b.1).sum::<usize>() as f64 / total;

    write_file(
        out,
        "learning_curve.csv",
        &csv(
            &["trial", "uniform", "pull_forward"],
            (0..uniform.trials().min(pull.trials())).map(|t| {
                vec![
                    (t + 1).to_string(),
                    format!("{:.4}", uniform.success[t]),
                    format!("{:.4}", pull.success[t]),
                ]
            }),
        ),
    )?;
    plot::line_chart(
        &out.join("learning_curve.png"),
        &format!(
            "{}: mean of {} runs",
            describe(&uniform_spec.learner),
            opts.runs
        ),
        "trial",
        "success rate (%)",
        opts.trials as f64,
        &[
            Series {
                label: "uniform starts (Fig. 3)".into(),
                points: uniform.points(),
            },
            Series {
                label: "pull-forward starts (Fig. 6)".into(),
                points: pull.points(),
            },
        ],
    )?;

    let at = |c: &LearningCurve, t: usize| {
        if t <= c.trials() {
            pct(c.at(t))
        } else {
            "–".into()
        }
    };
    let rows = vec![
        vec![
            "success around trial 20".into(),
            "well above random".into(),
            at(&uniform, 20),
            at(&pull, 20),
        ],
        vec![
            "success around trial 100".into(),
            "> 85%".into(),
            at(&uniform, 100),
            at(&pull, 100),
        ],
        vec![
            "success around trial 300".into(),
            "≈ 95%".into(),
            at(&uniform, 300),
            at(&pull, 300),
        ],
        vec![
            "last 50 trials".into(),
            "≈ 95% (maximum by 300)".into(),
            pct(uniform.ultimate()),
            pct(pull.ultimate()),
        ],
        vec![
            "first trial at 85% (21-trial mean)".into(),
            "< 100".into(),
            uniform
                .trials_to(0.85)
                .map_or("never".into(), |t| t.to_string()),
            pull.trials_to(0.85)
                .map_or("never".into(), |t| t.to_string()),
        ],
        vec![
            "untrained random network (frozen)".into(),
            "≈ 6%".into(),
            pct(net_rate),
            "".into(),
        ],
        vec![
            "random control (coin flip each tick)".into(),
            "0%".into(),
            pct(coin_rate),
            "".into(),
        ],
    ];
    let body = format!(
        "{} runs × {} trials, {}, goal ±{}°, hitch ±{}°. \
         \"Around trial T\" is the mean over trials T−10..T+10 of the per-trial average over runs. \
         Files: `learning_curve.csv`, `learning_curve.png`.\n\n{}\nPull-forward starts that fell back to a uniform draw: {} of {}.\n",
        opts.runs,
        opts.trials,
        describe(&uniform_spec.learner),
        uniform_spec.world.goal_angle_range_deg,
        uniform_spec.world.hitch_angle_range_deg,
        markdown_table(
            &[
                "measure",
                "paper",
                "reflex, uniform",
                "reflex, pull-forward"
            ],
            &rows
        ),
        fallbacks,
        opts.runs * opts.trials
    );
    Ok(Section {
        title: "Learning curves (Figs. 3 and 6)".into(),
        body,
    })
}

/// Figs. 2 and 5: 10,000 initial (goal angle, hitch angle) pairs from learning runs on each
/// start distribution.
pub fn start_distributions(
    opts: &ExperimentOptions,
    out: &Path,
) -> Result<Section, ExperimentError> {
    const STARTS: usize = 10_000;
    let runs_needed = STARTS.div_ceil(opts.trials);
    let mut rows = Vec::new();
    for (start, name, fig) in [
        (StartDistribution::Uniform, "uniform", "Fig. 2"),
        (StartDistribution::PullForward, "pull_forward", "Fig. 5"),
    ] {
        let spec = paper_spec(opts, start)?;
        let bar = opts.progress(runs_needed, &format!("{} starts", start.as_str()));
        let runs = run_jobs(runs_needed, opts.threads, &bar, |r| {
            train(&spec, opts.seed, r as u64, &[])
        });
        bar.finish_and_clear();
        let points: Vec<(f64, f64)> = runs
            .iter()
            .flat_map(|r| r.records.iter())
            .take(STARTS)
            .map(|t| {
                (
                    t.start_goal_angle.to_degrees(),
                    t.start_hitch_angle.to_degrees(),
                )
            })
            .collect();
        let fallbacks: u32 = runs.iter().map(|r| r.pull_forward_fallbacks).sum();
        write_file(
            out,
            &format!("starts_{name}.csv"),
            &csv(
                &["goal_angle_deg", "hitch_angle_deg"],
                points
                    .iter()
                    .map(|(g, h)| vec![format!("{g:.3}"), format!("{h:.3}")]),
            ),
        )?;
        plot::scatter(
            &out.join(format!("starts_{name}.png")),
            &format!(
                "{fig}: {} initial angles, {} starts",
                points.len(),
                start.as_str()
            ),
            ("goal angle (deg)", 60.0),
            ("hitch angle (deg)", 15.0),
            &points,
        )?;
        let n = points.len().max(1) as f64;
        let mean_abs = |f: fn(&(f64, f64)) -> f64| points.iter().map(f).sum::<f64>() / n;
        let inner = points
            .iter()
            .filter(|(g, h)| g.abs() < 20.0 && h.abs() < 5.0)
            .count() as f64
            / n;
        rows.push(vec![
            start.as_str().into(),
            points.len().to_string(),
            format!("{:.1}°", mean_abs(|p| p.0.abs())),
            format!("{:.1}°", mean_abs(|p| p.1.abs())),
            pct(inner),
            fallbacks.to_string(),
        ]);
    }
    let body = format!(
        "Initial angles of the first 10,000 trials of learning runs (uniform: {fig2}; pull-forward: {fig5}). \
         A uniform draw has mean |goal| 30°, mean |hitch| 7.5° and 11.1% of starts in the inner box \
         (|goal| < 20°, |hitch| < 5°). Files: `starts_uniform.{{csv,png}}`, `starts_pull_forward.{{csv,png}}`.\n\n{}",
        markdown_table(
            &[
                "distribution",
                "starts",
                "mean |goal|",
                "mean |hitch|",
                "inner box",
                "pull-forward fallbacks"
            ],
            &rows
        ),
        fig2 = "`starts_uniform.png`",
        fig5 = "`starts_pull_forward.png`",
    );
    Ok(Section {
        title: "Start distributions (Figs. 2 and 5)".into(),
        body,
    })
}

/// Table 1: train copies on each distribution, freeze them, test each on both.
pub fn table1(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let dists = [StartDistribution::Uniform, StartDistribution::PullForward];
    // rates[train][test] = per-copy success rates.
    let mut rates = [[Vec::new(), Vec::new()], [Vec::new(), Vec::new()]];
    for (i, train_dist) in dists.into_iter().enumerate() {
        let spec = paper_spec(opts, train_dist)?;
        let bar = opts.progress(
            opts.runs,
            &format!("train {}, test both", train_dist.as_str()),
        );
        let results = run_jobs(opts.runs, opts.threads, &bar, |r| {
            let run = train(&spec, opts.seed, r as u64, &[]);
            dists.map(|test_dist| {
                let world = TrailerConfig {
                    start_distribution: test_dist,
                    ..spec.world.clone()
                };
                let seed = derive_seed(opts.seed, r as u64, test_dist.as_str());
                evaluate(&run.learner, &world, opts.episodes, seed).success_rate
            })
        });
        bar.finish_and_clear();
        for [u, p] in results {
            rates[i][0].push(u);
            rates[i][1].push(p);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let sem = |v: &[f64]| {
        let m = mean(v);
        let n = v.len() as f64;
        if n < 2.0 {
            return 0.0;
        }
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt()
    };
    let paper = [["93.65%", "98.19%"], ["79.29%", "95.19%"]];
    let names = ["uniform training", "pull-forward training"];
    let mut rows = Vec::new();
    let mut csv_rows = Vec::new();
    for i in 0..2 {
        let cell = |j: usize| {
            format!(
                "{} ± {:.1} (paper {})",
                pct(mean(&rates[i][j])),
                100.0 * sem(&rates[i][j]),
                paper[i][j]
            )
        };
        rows.push(vec![names[i].to_string(), cell(0), cell(1)]);
        for j in 0..2 {
            csv_rows.push(vec![
                dists[i].as_str().to_string(),
                dists[j].as_str().to_string(),
                format!("{:.4}", mean(&rates[i][j])),
                format!("{:.4}", sem(&rates[i][j])),
                paper[i][j].trim_end_matches('%').to_string(),
            ]);
        }
    }
    write_file(
        out,
        "table1.csv",
        &csv(
            &[
                "train",
                "test",
                "success_rate",
                "standard_error",
                "paper_percent",
            ],
            csv_rows,
        ),
    )?;
    let margin = mean(&rates[0][0]) - mean(&rates[1][0]);
    let body = format!(
        "{} copies trained per distribution ({} trials each), frozen, then tested on {} episodes of each \
         distribution. Mean over copies ± standard error. File: `table1.csv`.\n\n{}\n\
         On the uniform test set the uniform-trained copies beat the pull-forward-trained ones by {:.1} \
         percentage points (paper: 14.4).\n",
        opts.runs,
        opts.trials,
        opts.episodes,
        markdown_table(&["", "uniform test set", "pull-forward test set"], &rows),
        100.0 * margin
    );
    Ok(Section {
        title: "Table 1: train on one distribution, test frozen on both".into(),
        body,
    })
}

/// One of the slides' simulation cases.
#[derive(Debug, Clone)]
pub struct SlidesCase {
    /// 1, 2 or 3.
    pub number: u32,
    /// Initial ranges as the slides give them.
    pub ranges: &'static str,
    /// The world.
    pub world: TrailerConfig,
}

/// The slides' cases 1–3.
pub fn slides_cases() -> [SlidesCase; 3] {
    [
        SlidesCase {
            number: 1,
            ranges: "goal ±45°, hitch ±15°",
            world: TrailerConfig::slides_case_1(),
        },
        SlidesCase {
            number: 2,
            ranges: "goal ±180°, hitch ±65°",
            world: TrailerConfig::slides_case_2(),
        },
        SlidesCase {
            number: 3,
            ranges: "goal, hitch 1, hitch 2 ±6° (two trailers)",
            world: TrailerConfig::slides_case_3(),
        },
    ]
}

/// The learner for a case: the variant's defaults with the case's input count, and the
/// goal axis opened to ±180° where the goal angle can start behind the rig.
pub fn case_learner(
    opts: &ExperimentOptions,
    world: &TrailerConfig,
    variant: HougenVariant,
    units: usize,
) -> Result<HougenConfig, ExperimentError> {
    Ok(HougenConfig {
        variant,
        units,
        inputs: world.input_count(),
        goal_range_deg: if world.goal_failure_angle_deg > 90.0 {
            180.0
        } else {
            90.0
        },
        ..opts.learner(HougenConfig::default())?
    })
}

/// The slides' cases 1–3 × the four versions × 6 and 8 units per dimension: learning curves
/// and the "ultimate success rate" table.
pub fn cases(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let mut body = format!(
        "{} runs × {} trials per cell; ultimate success = mean over the last 50 trials. \
         Files: `cases.csv`, `case<N>.png`.\n\n",
        opts.runs, opts.trials
    );
    let mut csv_rows = Vec::new();
    for case in slides_cases() {
        let mut series = Vec::new();
        let mut table = Vec::new();
        for variant in HougenVariant::ALL {
            let mut row = vec![variant.as_str().to_string()];
            for units in [6, 8] {
                let world = opts.world(case.world.clone())?;
                let spec = checked(TrainingSpec {
                    learner: case_learner(opts, &world, variant, units)?,
                    world,
                    trials: opts.trials,
                })?;
                let label = format!("case {} {} {units}", case.number, variant.as_str());
                let (c, _) = curve(opts, &spec, &label);
                row.push(format!(
                    "{} (85% at {})",
                    pct(c.ultimate()),
                    c.trials_to(0.85).map_or("never".into(), |t| t.to_string())
                ));
                csv_rows.push(vec![
                    case.number.to_string(),
                    variant.as_str().into(),
                    units.to_string(),
                    format!("{:.4}", c.at(50)),
                    format!("{:.4}", c.at(100)),
                    format!("{:.4}", c.at(300)),
                    format!("{:.4}", c.ultimate()),
                ]);
                series.push(Series {
                    label: format!("{} {units}x{units}", variant.as_str()),
                    points: c.points(),
                });
            }
            table.push(row);
        }
        plot::line_chart(
            &out.join(format!("case{}.png", case.number)),
            &format!("Slides case {}: {}", case.number, case.ranges),
            "trial",
            "success rate (%)",
            opts.trials as f64,
            &series,
        )?;
        body.push_str(&format!(
            "**Case {}** ({}):\n\n{}\n",
            case.number,
            case.ranges,
            markdown_table(&["version", "6 units/dim", "8 units/dim"], &table)
        ));
    }
    write_file(
        out,
        "cases.csv",
        &csv(
            &[
                "case",
                "variant",
                "units",
                "success_at_50",
                "success_at_100",
                "success_at_300",
                "ultimate",
            ],
            csv_rows,
        ),
    )?;
    body.push_str(
        "The slides' own figures for case 1: fixed 8×8 cooperative, 95% after 50 trials and 100% after 250; \
         learned 6×6 partition, about 90% with 36 units.\n",
    );
    Ok(Section {
        title: "Slides' cases 1–3 and the four versions".into(),
        body,
    })
}

/// The learned partition after 0, 50 and 500 trials (the slides' figures), 6×6 and 8×8.
pub fn partitions(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let mut files = Vec::new();
    let mut csv_rows = Vec::new();
    let marks = [0, 50, opts.trials];
    for units in [6, 8] {
        let base = paper_spec(opts, StartDistribution::Uniform)?;
        let spec = checked(TrainingSpec {
            learner: HougenConfig {
                variant: HougenVariant::LearnedCooperative,
                units,
                ..base.learner.clone()
            },
            ..base
        })?;
        let run = train(&spec, opts.seed, 0, &marks);
        for (t, layer) in &run.snapshots {
            let goal: Vec<f64> = layer.weights(0).iter().map(|w| w.to_degrees()).collect();
            let hitch: Vec<f64> = layer.weights(1).iter().map(|w| w.to_degrees()).collect();
            let name = format!("partition_{units}x{units}_T{t}.png");
            plot::partition(
                &out.join(&name),
                &format!("Learned {units}x{units} input units after {t} trials"),
                &goal,
                &hitch,
                (90.0, 90.0),
            )?;
            files.push(format!("`{name}`"));
            for (d, ws) in [(0, &goal), (1, &hitch)] {
                for (u, w) in ws.iter().enumerate() {
                    csv_rows.push(vec![
                        units.to_string(),
                        t.to_string(),
                        if d == 0 { "goal" } else { "hitch" }.into(),
                        u.to_string(),
                        format!("{w:.3}"),
                    ]);
                }
            }
        }
    }
    write_file(
        out,
        "partitions.csv",
        &csv(&["units", "trial", "axis", "unit", "weight_deg"], csv_rows),
    )?;
    Ok(Section {
        title: "Learned input partitions".into(),
        body: format!(
            "Run 0 of the uniform learning curve: each dot is an output cell at (goal-unit weight, \
             hitch-unit weight); lines join topological neighbours. Files: {}, `partitions.csv`.\n",
            files.join(", ")
        ),
    })
}

/// Runs one experiment by name.
pub fn run(name: &str, opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    match name {
        "learning-curve" => learning_curve(opts, out),
        "start-distributions" => start_distributions(opts, out),
        "table1" => table1(opts, out),
        "cases" => cases(opts, out),
        "partitions" => partitions(opts, out),
        other => Err(ExperimentError::Option(format!(
            "unknown experiment {other:?}; expected one of {EXPERIMENTS:?} or \"all\""
        ))),
    }
}
