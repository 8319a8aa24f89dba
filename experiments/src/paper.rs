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
    ExperimentError, ExperimentOptions, Section, csv, markdown_table, mean_sd, pct, pct_spread,
    trials_spread, write_file,
};
use crate::training::{LearningCurve, RandomSteering, TrainingRun, TrainingSpec, evaluate, train};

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

/// Seeds the trailer learner's open choices (δ, the neighbourhood schedule, the initial
/// partition) were tuned on, in the sweeps of docs/papers.md: never reported.
pub const TUNING_SEEDS: [u64; 3] = [1, 2, 3];

/// Base seeds the trailer experiments report on by default, chosen before any of them was
/// run and used for nothing else.
pub const REPORTING_SEEDS: [u64; 5] = [101, 102, 103, 104, 105];

/// `opts.runs` training runs of `spec` per trailer seed, all in one pool. Returns each
/// seed's curve and runs, in seed order.
fn curves(
    opts: &ExperimentOptions,
    spec: &TrainingSpec,
    label: &str,
) -> Vec<(LearningCurve, Vec<TrainingRun>)> {
    let seeds = &opts.trailer_seeds;
    let bar = opts.progress(opts.runs * seeds.len(), label);
    let mut runs = run_jobs(opts.runs * seeds.len(), opts.threads, &bar, |j| {
        train(spec, seeds[j / opts.runs], (j % opts.runs) as u64, &[])
    });
    bar.finish_and_clear();
    let mut per_seed = Vec::new();
    for _ in seeds {
        let rest = runs.split_off(opts.runs);
        let records: Vec<_> = runs.iter().map(|r| r.records.clone()).collect();
        per_seed.push((LearningCurve::from_runs(label, &records), runs));
        runs = rest;
    }
    per_seed
}

/// The curve of every run of every seed together, for figures.
fn pooled(label: &str, per_seed: &[(LearningCurve, Vec<TrainingRun>)]) -> LearningCurve {
    let records: Vec<_> = per_seed
        .iter()
        .flat_map(|(_, runs)| runs.iter().map(|r| r.records.clone()))
        .collect();
    LearningCurve::from_runs(label, &records)
}

/// The untrained network's and coin-flip steering's success rates on `spec`'s world, for
/// one seed: each run's own untrained network, frozen.
fn baselines(opts: &ExperimentOptions, spec: &TrainingSpec, seed: u64) -> (f64, f64) {
    const EPISODES: usize = 100;
    let bar = opts.progress(opts.runs, &format!("untrained baselines, seed {seed}"));
    let results = run_jobs(opts.runs, opts.threads, &bar, |r| {
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, r as u64, "learner"));
        let untrained = HougenLearner::new(spec.learner.clone(), &mut rng);
        let world_seed = derive_seed(seed, r as u64, "baseline");
        let net = evaluate(&untrained, &spec.world, EPISODES, world_seed);
        let mut random = RandomSteering::new(derive_seed(seed, r as u64, "coin"), 30.0);
        let mut lp = TrailerLoop::new(spec.world.clone(), world_seed, spec.learner.throttle);
        let coin = (0..EPISODES)
            .filter(|_| lp.run_trial(&mut random).success())
            .count();
        (net.successes, coin)
    });
    bar.finish_and_clear();
    let total = (opts.runs * EPISODES) as f64;
    (
        results.iter().map(|b| b.0).sum::<usize>() as f64 / total,
        results.iter().map(|b| b.1).sum::<usize>() as f64 / total,
    )
}

/// One measure of a learning curve, per seed.
type Measure = fn(&LearningCurve) -> f64;

/// Fig. 3 and Fig. 6: average success per trial over `runs` runs, uniform and pull-forward
/// starts, once per trailer seed; plus the untrained-network and random-control baselines.
pub fn learning_curve(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let uniform_spec = paper_spec(opts, StartDistribution::Uniform)?;
    let pull_spec = paper_spec(opts, StartDistribution::PullForward)?;
    let uniform = curves(opts, &uniform_spec, "uniform starts");
    let pull = curves(opts, &pull_spec, "pull-forward starts");
    let fallbacks: u32 = pull
        .iter()
        .flat_map(|(_, runs)| runs.iter().map(|r| r.pull_forward_fallbacks))
        .sum();
    let (net, coin): (Vec<f64>, Vec<f64>) = opts
        .trailer_seeds
        .iter()
        .map(|&seed| baselines(opts, &uniform_spec, seed))
        .unzip();
    let (uniform_all, pull_all) = (pooled("uniform", &uniform), pooled("pull-forward", &pull));
    write_curve_files(
        opts,
        out,
        &uniform_spec,
        &uniform,
        &pull,
        (&uniform_all, &pull_all),
    )?;

    let spread = |per_seed: &[(LearningCurve, Vec<TrainingRun>)], m: Measure| {
        let v: Vec<f64> = per_seed.iter().map(|(c, _)| m(c)).collect();
        pct_spread(&v)
    };
    let reached = |per_seed: &[(LearningCurve, Vec<TrainingRun>)]| {
        let v: Vec<_> = per_seed.iter().map(|(c, _)| c.trials_to(0.85)).collect();
        trials_spread(&v)
    };
    let measures: [(&str, &str, Measure); 4] = [
        ("success around trial 20", "well above random", |c| c.at(20)),
        ("success around trial 100", "> 85%", |c| c.at(100)),
        ("success around trial 300", "≈ 95%", |c| c.at(300)),
        ("last 50 trials", "≈ 95% (maximum by 300)", |c| {
            c.ultimate()
        }),
    ];
    let mut rows: Vec<Vec<String>> = measures
        .iter()
        .map(|&(name, paper, m)| {
            vec![
                name.into(),
                paper.into(),
                spread(&uniform, m),
                spread(&pull, m),
            ]
        })
        .collect();
    rows.push(vec![
        "first trial at 85% (21-trial mean)".into(),
        "< 100".into(),
        reached(&uniform),
        reached(&pull),
    ]);
    rows.push(vec![
        "untrained random network (frozen)".into(),
        "≈ 6%".into(),
        pct_spread(&net),
        "".into(),
    ]);
    rows.push(vec![
        "random control (coin flip each tick)".into(),
        "0%".into(),
        pct_spread(&coin),
        "".into(),
    ]);
    let body = format!(
        "{} runs × {} trials per seed, seeds {:?}, {}, goal ±{}°, hitch ±{}°. \
         \"Around trial T\" is the mean over trials T−10..T+10 of the per-trial average over a seed's runs; \
         each cell is the mean ± sd of that figure over seeds. \
         Files: `learning_curve.csv` (all seeds' runs pooled, and per seed), `learning_curve.png`.\n\n{}\n\
         Pull-forward starts that fell back to a uniform draw: {} of {}.\n",
        opts.runs,
        opts.trials,
        opts.trailer_seeds,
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
        opts.runs * opts.trials * opts.trailer_seeds.len()
    );
    Ok(Section {
        title: "Learning curves (Figs. 3 and 6)".into(),
        body,
    })
}

/// `learning_curve.csv` (pooled and per-seed columns) and `learning_curve.png` (pooled).
fn write_curve_files(
    opts: &ExperimentOptions,
    out: &Path,
    spec: &TrainingSpec,
    uniform: &[(LearningCurve, Vec<TrainingRun>)],
    pull: &[(LearningCurve, Vec<TrainingRun>)],
    (uniform_all, pull_all): (&LearningCurve, &LearningCurve),
) -> Result<(), ExperimentError> {
    let mut header = vec!["trial".to_string(), "uniform".into(), "pull_forward".into()];
    for seed in &opts.trailer_seeds {
        header.push(format!("uniform_seed{seed}"));
        header.push(format!("pull_forward_seed{seed}"));
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let trials = uniform_all.trials().min(pull_all.trials());
    let rows = (0..trials).map(|t| {
        let mut row = vec![
            (t + 1).to_string(),
            format!("{:.4}", uniform_all.success[t]),
            format!("{:.4}", pull_all.success[t]),
        ];
        for (u, p) in uniform.iter().zip(pull) {
            row.push(format!("{:.4}", u.0.success[t]));
            row.push(format!("{:.4}", p.0.success[t]));
        }
        row
    });
    write_file(out, "learning_curve.csv", &csv(&header, rows))?;
    plot::line_chart(
        &out.join("learning_curve.png"),
        &format!(
            "{}: mean of {} runs ({} seeds)",
            describe(&spec.learner),
            uniform_all.runs,
            opts.trailer_seeds.len()
        ),
        "trial",
        "success rate (%)",
        opts.trials as f64,
        &[
            Series {
                label: "uniform starts (Fig. 3)".into(),
                points: uniform_all.points(),
            },
            Series {
                label: "pull-forward starts (Fig. 6)".into(),
                points: pull_all.points(),
            },
        ],
    )?;
    Ok(())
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
            train(&spec, opts.trailer_seeds[0], r as u64, &[])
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

/// Table 1's published cells, [training][test] over (uniform, pull-forward).
pub const TABLE1_PAPER: [[f64; 2]; 2] = [[0.9365, 0.9819], [0.7929, 0.9519]];

/// Table 1: train copies on each distribution, freeze them, test each on both; once per
/// trailer seed.
pub fn table1(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let dists = [StartDistribution::Uniform, StartDistribution::PullForward];
    let seeds = &opts.trailer_seeds;
    // rates[train][test][seed] = mean over that seed's copies.
    let mut rates = [[Vec::new(), Vec::new()], [Vec::new(), Vec::new()]];
    let mut csv_rows = Vec::new();
    for (i, train_dist) in dists.into_iter().enumerate() {
        let spec = paper_spec(opts, train_dist)?;
        let jobs = opts.runs * seeds.len();
        let bar = opts.progress(jobs, &format!("train {}, test both", train_dist.as_str()));
        let results = run_jobs(jobs, opts.threads, &bar, |j| {
            let (seed, r) = (seeds[j / opts.runs], (j % opts.runs) as u64);
            let run = train(&spec, seed, r, &[]);
            dists.map(|test_dist| {
                let world = TrailerConfig {
                    start_distribution: test_dist,
                    ..spec.world.clone()
                };
                let test_seed = derive_seed(seed, r, test_dist.as_str());
                evaluate(&run.learner, &world, opts.episodes, test_seed).success_rate
            })
        });
        bar.finish_and_clear();
        for (k, copies) in results.chunks(opts.runs).enumerate() {
            for j in 0..2 {
                let per_copy: Vec<f64> = copies.iter().map(|c| c[j]).collect();
                let (mean, sd) = mean_sd(&per_copy);
                rates[i][j].push(mean);
                csv_rows.push(vec![
                    seeds[k].to_string(),
                    dists[i].as_str().to_string(),
                    dists[j].as_str().to_string(),
                    format!("{mean:.4}"),
                    format!("{:.4}", sd / (per_copy.len() as f64).sqrt()),
                    format!("{:.2}", 100.0 * TABLE1_PAPER[i][j]),
                ]);
            }
        }
    }
    write_file(
        out,
        "table1.csv",
        &csv(
            &[
                "seed",
                "train",
                "test",
                "success_rate",
                "standard_error",
                "paper_percent",
            ],
            csv_rows,
        ),
    )?;
    let names = ["uniform training", "pull-forward training"];
    let rows: Vec<Vec<String>> = (0..2)
        .map(|i| {
            let cell = |j: usize| {
                let diff = 100.0 * (mean_sd(&rates[i][j]).0 - TABLE1_PAPER[i][j]);
                format!(
                    "{} (paper {}, {diff:+.1})",
                    pct_spread(&rates[i][j]),
                    pct(TABLE1_PAPER[i][j])
                )
            };
            vec![names[i].to_string(), cell(0), cell(1)]
        })
        .collect();
    let margins: Vec<f64> = rates[0][0]
        .iter()
        .zip(&rates[1][0])
        .map(|(u, p)| u - p)
        .collect();
    let body = format!(
        "Per seed ({seeds:?}), {} copies trained per distribution ({} trials each), frozen, then tested \
         on {} episodes of each distribution; a cell is the mean ± sd over seeds of the copies' mean \
         success, with the paper's figure and the difference in points. File: `table1.csv` (per seed, \
         with the standard error over copies).\n\n{}\n\
         On the uniform test set the uniform-trained copies beat the pull-forward-trained ones by {} \
         (paper: 14.4 points).\n",
        opts.runs,
        opts.trials,
        opts.episodes,
        markdown_table(&["", "uniform test set", "pull-forward test set"], &rows),
        pct_spread(&margins).replace('%', " points"),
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

/// The slides' own numbers: (case, version, units per dimension, claim, the slides'
/// figure, what reflex measures).
type SlidesFigure = (u32, HougenVariant, usize, &'static str, f64, Measure);

/// Every number the slides print, each taken from the slide that shows it.
const SLIDES_FIGURES: [SlidesFigure; 3] = [
    (
        1,
        HougenVariant::FixedCooperative,
        8,
        "fixed 8×8 cooperative, success around trial 50",
        0.95,
        |c| c.at(50),
    ),
    (
        1,
        HougenVariant::FixedCooperative,
        8,
        "fixed 8×8 cooperative, success around trial 250",
        1.0,
        |c| c.at(250),
    ),
    (
        1,
        HougenVariant::LearnedIndividual,
        6,
        "learned (\"direct\") 6×6, individual, last 50 trials",
        0.90,
        |c| c.ultimate(),
    ),
];

/// The slides' cases 1–3 × the four versions × 6 and 8 units per dimension, once per
/// trailer seed: learning curves, the "ultimate success rate" table and the slides' own
/// figures beside reflex's.
pub fn cases(opts: &ExperimentOptions, out: &Path) -> Result<Section, ExperimentError> {
    let mut body = format!(
        "{} runs × {} trials per cell and seed, seeds {:?}; ultimate success = mean over the last \
         50 trials, mean ± sd over seeds, and the first trial at which the runs of a seed average \
         85%. Every case starts the trailer's rear six feet from the goal, as the slides do. \
         Files: `cases.csv` (per seed), `case<N>.png` (seeds pooled).\n\n",
        opts.runs, opts.trials, opts.trailer_seeds
    );
    let mut csv_rows = Vec::new();
    let mut figures = Vec::new();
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
                let per_seed = curves(opts, &spec, &label);
                let seed_curves: Vec<&LearningCurve> = per_seed.iter().map(|(c, _)| c).collect();
                let ultimate: Vec<f64> = seed_curves.iter().map(|c| c.ultimate()).collect();
                let reached: Vec<_> = seed_curves.iter().map(|c| c.trials_to(0.85)).collect();
                row.push(format!(
                    "{} (85% at {})",
                    pct_spread(&ultimate),
                    trials_spread(&reached)
                ));
                for (seed, c) in opts.trailer_seeds.iter().zip(&seed_curves) {
                    csv_rows.push(vec![
                        seed.to_string(),
                        case.number.to_string(),
                        variant.as_str().into(),
                        units.to_string(),
                        format!("{:.4}", c.at(50)),
                        format!("{:.4}", c.at(100)),
                        format!("{:.4}", c.at(250)),
                        format!("{:.4}", c.at(300)),
                        format!("{:.4}", c.ultimate()),
                    ]);
                }
                for &(n, v, u, claim, slides, measure) in &SLIDES_FIGURES {
                    if (n, v, u) == (case.number, variant, units) {
                        let ours: Vec<f64> = seed_curves.iter().map(|c| measure(c)).collect();
                        figures.push(vec![
                            format!("case {n}: {claim}"),
                            pct(slides),
                            pct_spread(&ours),
                        ]);
                    }
                }
                series.push(Series {
                    label: format!("{} {units}x{units}", variant.as_str()),
                    points: pooled(&label, &per_seed).points(),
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
                "seed",
                "case",
                "variant",
                "units",
                "success_at_50",
                "success_at_100",
                "success_at_250",
                "success_at_300",
                "ultimate",
            ],
            csv_rows,
        ),
    )?;
    body.push_str(&format!(
        "**The slides' own figures** (their other charts carry no numbers):\n\n{}\n\
         Case 2's wall: the slides say only that \"the additional failure condition [is] needed\" \
         once goal angles reach ±180°, and never say what it is; reflex's arena wall at twice the \
         start distance is a guess, so case 2 cannot be reproduced from the slides.\n",
        markdown_table(&["figure", "slides", "reflex"], &figures)
    ));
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
        let run = train(&spec, opts.trailer_seeds[0], 0, &marks);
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
