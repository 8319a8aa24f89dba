//! End-to-end tests of the Hougen learners: the experiments command, learning in the
//! process graph, checkpoints, frozen evaluation, and in-process ≡ process-graph runs.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

use reflex_experiments::episode::TrailerLoop;
use reflex_learners::{HougenConfig, HougenLearner};
use reflex_runtime::node::node_seed;
use reflex_trailer::TrailerConfig;

fn reflex() -> Command {
    Command::new(env!("CARGO_BIN_EXE_reflex"))
}

fn domain(test: &str) -> String {
    format!("test-{test}-{}", std::process::id())
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("valid JSON")
}

/// Rows of a CSV file with a header, as strings.
fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.len() > 2000,
        "{} is {} bytes",
        path.display(),
        bytes.len()
    );
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is a PNG",
        path.display()
    );
}

/// Runs `reflex experiment <args> -q --out <out>` and checks it succeeded.
fn experiment(args: &[&str], out: &Path) {
    let o = reflex()
        .arg("experiment")
        .args(args)
        .args(["-q", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

fn success_rate(outcomes: &[Value]) -> f64 {
    outcomes
        .iter()
        .filter(|o| o["outcome"] == "success")
        .count() as f64
        / outcomes.len() as f64
}

#[test]
fn a_short_learning_curve_shows_learning_far_above_the_untrained_rate() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("exp");
    experiment(&["learning-curve", "--runs", "12", "--trials", "200"], &out);
    let rows = csv_rows(&out.join("learning_curve.csv"));
    assert_eq!(rows.len(), 200);
    let mean = |col: usize, from: usize, to: usize| {
        rows[from..to]
            .iter()
            .map(|r| r[col].parse::<f64>().unwrap())
            .sum::<f64>()
            / (to - from) as f64
    };
    let (early, late) = (mean(1, 0, 10), mean(1, 150, 200));
    eprintln!("uniform: trials 1-10 {early:.3}, trials 151-200 {late:.3}");
    // The paper's untrained network succeeds about 6% of the time.
    assert!(early < 0.35, "early {early}");
    assert!(late > 0.75, "late {late}");
    assert!(mean(2, 150, 200) > 0.75, "pull-forward late");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("untrained random network"), "{report}");
    assert_png(&out.join("learning_curve.png"));
}

/// Table 1's cells from `table1.csv`, averaged over its seeds: [train][test] over
/// (uniform, pull-forward).
fn table1_cells(out: &Path) -> [[f64; 2]; 2] {
    let rows = csv_rows(&out.join("table1.csv"));
    let dists = ["uniform", "pull-forward"];
    dists.map(|train| {
        dists.map(|test| {
            let rates: Vec<f64> = rows
                .iter()
                .filter(|r| r[1] == train && r[2] == test)
                .map(|r| r[3].parse::<f64>().unwrap())
                .collect();
            assert!(!rates.is_empty(), "no {train}/{test} row");
            rates.iter().sum::<f64>() / rates.len() as f64
        })
    })
}

#[test]
fn table1_uniform_training_generalizes_better_than_pull_forward_training() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("t1");
    experiment(
        &[
            "table1",
            "--runs",
            "12",
            "--trials",
            "400",
            "--episodes",
            "300",
            "--seeds",
            "101-102",
        ],
        &out,
    );
    let [[uu, _], [pu, pp]] = table1_cells(&out);
    eprintln!("uniform/uniform {uu:.3}, pull/uniform {pu:.3}, pull/pull {pp:.3}");
    // The paper: 93.65% vs 79.29% on the uniform test set.
    assert!(
        uu > pu + 0.05,
        "uniform-trained {uu} vs pull-forward-trained {pu}"
    );
    // The pull-forward copy looks fine on its own distribution: the paper's point.
    assert!(pp > pu, "{pp} vs {pu}");
}

/// The paper's protocol at full size on one reporting seed: 100 copies per training
/// distribution, 500 trials, 1000 frozen test episodes each. Over the five reporting seeds
/// the cells moved by at most 1.5 points (sd), so ±5 points fails only on a real change.
#[test]
fn every_cell_of_table1_is_within_five_points_of_the_paper() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("t1");
    experiment(&["table1", "--seeds", "103"], &out);
    let ours = table1_cells(&out);
    let paper = reflex_experiments::paper::TABLE1_PAPER;
    for (i, train) in ["uniform", "pull-forward"].iter().enumerate() {
        for (j, test) in ["uniform", "pull-forward"].iter().enumerate() {
            let diff = 100.0 * (ours[i][j] - paper[i][j]);
            eprintln!(
                "train {train}, test {test}: {:.2}% (paper {:.2}%)",
                100.0 * ours[i][j],
                100.0 * paper[i][j]
            );
            assert!(
                diff.abs() <= 5.0,
                "train {train}, test {test}: {diff:+.1} points"
            );
        }
    }
}

#[test]
fn start_distributions_and_partitions_write_their_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sd");
    for name in ["start-distributions", "partitions"] {
        experiment(&[name, "--trials", "500"], &out);
    }
    let mean_abs_goal = |file: &str| {
        let rows = csv_rows(&out.join(file));
        assert_eq!(rows.len(), 10_000, "{file}");
        rows.iter()
            .map(|r| r[0].parse::<f64>().unwrap().abs())
            .sum::<f64>()
            / rows.len() as f64
    };
    let uniform = mean_abs_goal("starts_uniform.csv");
    let pull = mean_abs_goal("starts_pull_forward.csv");
    assert!(
        (uniform - 30.0).abs() < 1.5,
        "uniform mean |goal| {uniform}"
    );
    assert!(
        pull < uniform - 5.0,
        "pull-forward is biased to the origin: {pull}"
    );
    for f in [
        "starts_uniform.png",
        "starts_pull_forward.png",
        "partition_8x8_T0.png",
        "partition_8x8_T50.png",
        "partition_8x8_T500.png",
        "partition_6x6_T500.png",
    ] {
        assert_png(&out.join(f));
    }
}

#[test]
fn bad_experiment_options_are_named() {
    let o = reflex()
        .args(["experiment", "fig9", "-q"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("unknown experiment \"fig9\""),
        "{}",
        stderr(&o)
    );
    let o = reflex()
        .args(["experiment", "table1", "--runs", "0", "-q"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("--runs must be at least 1"),
        "{}",
        stderr(&o)
    );
    for (seeds, says) in [
        ("105-101", "runs backwards"),
        ("1,x", "\"x\" is not a seed"),
    ] {
        let o = reflex()
            .args(["experiment", "table1", "--seeds", seeds, "-q"])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "--seeds {seeds}");
        assert!(stderr(&o).contains(says), "--seeds {seeds}: {}", stderr(&o));
    }
}

/// The in-process loop and the four-process graph compute the same trials.
#[test]
fn in_process_run_equals_the_process_graph_run() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let o = reflex()
        .args(["launch", "trailer", "--trials", "60", "--seed", "5", "-q"])
        .args(["--domain", &domain("same")])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let graph_outcomes: Vec<(String, u64)> = json(&out.join("summary.json"))["trial_outcomes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["outcome"].as_str().unwrap().to_string(),
                t["ticks"].as_u64().unwrap(),
            )
        })
        .collect();

    let mut rng =
        <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(node_seed(5, "learner"));
    let mut learner = HougenLearner::new(HougenConfig::default(), &mut rng);
    let mut lp = TrailerLoop::new(TrailerConfig::default(), node_seed(5, "sim"), -1.0);
    let in_process: Vec<(String, u64)> = (0..60)
        .map(|_| {
            let r = lp.run_trial(&mut learner);
            let outcome = serde_json::to_value(r.outcome).unwrap();
            (outcome.as_str().unwrap().to_string(), r.ticks as u64)
        })
        .collect();
    assert_eq!(in_process, graph_outcomes);

    // The learner's final checkpoint is the in-process learner, weight for weight.
    let saved: HougenLearner =
        reflex_runtime::checkpoint::load(&out.join("checkpoints/learner.json")).unwrap();
    assert_eq!(saved.weights(), learner.weights());
    assert_eq!(saved.input_layer(), learner.input_layer());
}

#[test]
fn the_graph_learns_and_eval_tests_the_checkpoint_frozen() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("train");
    let dom = domain("eval");
    let o = reflex()
        .args(["launch", "trailer", "--trials", "300", "--seed", "11", "-q"])
        .args(["--domain", &dom])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s = json(&out.join("summary.json"));
    let outcomes = s["trial_outcomes"].as_array().unwrap();
    assert_eq!(outcomes.len(), 300);
    let (early, late) = (
        success_rate(&outcomes[..30]),
        success_rate(&outcomes[200..]),
    );
    eprintln!("graph learning: trials 1-30 {early:.2}, 201-300 {late:.2}");
    assert!(
        late > 0.8 && late > early + 0.3,
        "early {early}, late {late}"
    );

    // Frozen test of the run directory, on both start distributions.
    for dist in ["uniform", "pull-forward"] {
        let eval_dir = tmp.path().join(format!("eval-{dist}"));
        let o = reflex()
            .arg("eval")
            .arg(&out)
            .args(["--episodes", "150", "--start-distribution", dist, "-q"])
            .args(["--domain", &dom])
            .arg("--out")
            .arg(&eval_dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(stdout.contains("learning off"), "{stdout}");
        let e = json(&eval_dir.join("eval.json"));
        assert_eq!(e["episodes"], 150);
        assert_eq!(e["start_distribution"], dist);
        assert_eq!(e["seed"], 12, "default test seed is the training seed + 1");
        let list = e["outcomes"].as_array().unwrap();
        assert_eq!(list.len(), 150);
        let rate = e["success_rate"].as_f64().unwrap();
        assert!((rate - success_rate(list)).abs() < 1e-12);
        assert!(rate > 0.75, "{dist}: frozen success {rate}");
        // Frozen: the learner wrote back the very weights it was given.
        let trained = json(&out.join("checkpoints/learner.json"));
        let after = json(&eval_dir.join("checkpoints/learner.json"));
        assert_eq!(trained["state"]["output"], after["state"]["output"]);
        assert_eq!(trained["state"]["trial"], after["state"]["trial"]);
        assert_eq!(after["state"]["config"]["learning"], false);
    }
}

#[test]
fn the_learner_variant_and_params_come_from_the_command_line() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("fixed");
    let o = reflex()
        .args(["launch", "trailer", "--trials", "3", "-q"])
        .args(["--learner", "fixed-individual", "--set", "learner.units=6"])
        .args(["--domain", &domain("variant")])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let graph = std::fs::read_to_string(out.join("graph.toml")).unwrap();
    assert!(graph.contains("variant = \"fixed-individual\""), "{graph}");
    let ck = json(&out.join("checkpoints/learner.json"));
    assert_eq!(ck["format"], "reflex-checkpoint");
    assert_eq!(ck["learner"], "hougen");
    assert_eq!(ck["version"], 1);
    assert_eq!(ck["state"]["config"]["variant"], "fixed-individual");
    assert_eq!(ck["state"]["config"]["units"], 6);

    for (args, expect) in [
        (
            vec!["--learner", "smart"],
            "unknown learner variant \"smart\"",
        ),
        (vec!["--set", "learner.units=99"], "units = 99"),
        (vec!["--set", "nobody.units=6"], "no node named \"nobody\""),
        (vec!["--set", "units"], "expected node.key=value"),
    ] {
        let o = reflex()
            .args(["launch", "trailer", "--trials", "1", "-q"])
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(expect), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn eval_rejects_bad_checkpoints_with_the_file_named() {
    let tmp = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = tmp.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let newer = write(
        "newer.json",
        r#"{"format":"reflex-checkpoint","learner":"hougen","version":99,"written_by":"reflex 9.9.9","trials":1,"state":{}}"#,
    );
    let garbage = write("garbage.json", "not json at all");
    let corrupt = write(
        "corrupt.json",
        r#"{"format":"reflex-checkpoint","learner":"hougen","version":1,"written_by":"reflex 0.1.0","trials":1,"state":{"trial":1}}"#,
    );
    for (path, expect) in [
        (&newer, "version 99"),
        (&garbage, "not a reflex checkpoint"),
        (&corrupt, "does not match"),
    ] {
        let o = reflex()
            .arg("eval")
            .arg(path)
            .args(["-q"])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        let err = stderr(&o);
        assert!(
            err.contains(path.to_str().unwrap()) && err.contains(expect),
            "{err}"
        );
    }
    let o = reflex().arg("eval").arg(tmp.path()).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("is not a run directory"),
        "{}",
        stderr(&o)
    );
}
