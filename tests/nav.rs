//! End to end: the navigation graph (the navigation paper's world and learners) through
//! four processes, iceoryx2, the supervisor and the bridge, recorded to MCAP and `.rrd`.

mod common;

use reflex_learners::status::TdLearnerStatus;
use reflex_nav::{NavCommand, NavState};
use serde_json::Value;

use common::{domain, launch, node, read_mcap, reflex, rrd_entities, stderr, summary};

fn checkpoint(path: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn the_nav_graph_learns_through_the_processes_and_is_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let o = launch(&["nav", "--trials", "40"], &domain("nav"), &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["trials"], 40, "{s}");
    assert_eq!(s["trial_outcomes"].as_array().unwrap().len(), 40);
    let ticks = s["ticks"].as_u64().unwrap();
    for n in ["sim", "learner", "supervisor", "bridge"] {
        assert_eq!(node(&s, n)["ticks_processed"].as_u64(), Some(ticks), "{n}");
    }

    // One state, one proposal, one approved command per tick; one learner status per episode.
    let rec = read_mcap(&out.join("recording.mcap"), true);
    assert_eq!(rec["/nav/state"].len() as u64, ticks);
    assert_eq!(rec["/learner/command"].len() as u64, ticks);
    assert_eq!(rec["/actuator/command"].len() as u64, ticks);
    assert_eq!(rec["/world/trials"].len(), 40);
    assert_eq!(rec["/learner/td"].len(), 40);
    // The world saw the actions the learner chose, through the supervisor and the bridge:
    // each applied action is the one proposed for the tick before, unless the supervisor
    // stepped in (proximity) and the robot was held.
    let proposals: std::collections::BTreeMap<u64, NavCommand> =
        common::all::<NavCommand>(&rec["/learner/command"])
            .iter()
            .map(|c| (c.header.tick, *c))
            .collect();
    let mut checked = 0;
    let mut episodes = std::collections::BTreeSet::new();
    for st in common::all::<NavState>(&rec["/nav/state"]) {
        assert!(st.state < 81);
        episodes.insert(st.episode);
        if st.step == 0 || st.applied_action == 3 {
            continue;
        }
        let proposed = proposals[&(st.header.tick - 1)]
            .action()
            .expect("an action");
        assert_eq!(
            st.applied_action, proposed as u32,
            "tick {}",
            st.header.tick
        );
        checked += 1;
    }
    assert!(checked as u64 > ticks / 2, "{checked} of {ticks}");
    assert_eq!(episodes.len(), 40);
    let epsilon: Vec<f64> = common::all::<TdLearnerStatus>(&rec["/learner/td"])
        .iter()
        .map(|t| t.epsilon)
        .collect();
    // ε decays by 0.99 per episode from Table 3's 0.15.
    assert!((epsilon[0] - 0.15 * 0.99).abs() < 1e-12, "{epsilon:?}");
    assert!((epsilon[39] - 0.15 * 0.99f64.powi(40)).abs() < 1e-12);

    // The supervisor's proximity rule is counted and recorded alike.
    let proximity = s["safety_interventions"]["proximity"].as_u64().unwrap();
    let recorded = rec.get("/safety/events").map_or(0, |v| v.len() as u64);
    assert_eq!(proximity, recorded);

    // The Q table went through the versioned checkpoint.
    let ckpt = checkpoint(&out.join("checkpoints/learner.json"));
    assert_eq!(ckpt["learner"], "td-lambda");
    assert_eq!(ckpt["trials"], 40);

    // The .rrd draws the arena, the robot, its path and the signals.
    let entities = rrd_entities(&out.join("recording.rrd"));
    for e in [
        "/nav/obstacles",
        "/nav/target",
        "/nav/robot",
        "/nav/path",
        "/nav/signals/return",
        "/nav/signals/epsilon",
    ] {
        assert!(entities.contains_key(e), "{e} missing from {entities:?}");
    }
}

#[test]
fn q_lambda_learns_to_reach_the_target_in_the_graph_and_evaluates_frozen() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let o = launch(
        &[
            "nav",
            "--learner",
            "q-lambda",
            "--set",
            "sim.obstacles=\"none\"",
            "--trials",
            "150",
            "--no-record",
        ],
        &domain("navq"),
        &out,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    let outcomes: Vec<&str> = s["trial_outcomes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["outcome"].as_str().unwrap())
        .collect();
    let goals = |r: &[&str]| r.iter().filter(|o| **o == "success").count();
    let (first, last) = (goals(&outcomes[..30]), goals(&outcomes[120..]));
    assert!(
        last >= 27,
        "last 30 episodes: {last} goals; first 30: {first}"
    );
    let ckpt = checkpoint(&out.join("checkpoints/learner.json"));
    assert_eq!(ckpt["state"]["config"]["algorithm"], "q-lambda");

    // `reflex eval` runs the frozen table in the same graph.
    let eval_out = tmp.path().join("eval");
    let o = reflex()
        .args(["eval"])
        .arg(&out)
        .args(["--episodes", "30", "--out"])
        .arg(&eval_out)
        .args(["--domain", &domain("navq-eval")])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let eval: Value =
        serde_json::from_str(&std::fs::read_to_string(eval_out.join("eval.json")).unwrap())
            .unwrap();
    assert_eq!(eval["episodes"], 30);
    assert!(eval["success_rate"].as_f64().unwrap() >= 0.9, "{eval}");
}

/// `nav_tables.csv` of `reflex experiment nav-tables <args>`: per paper row, per
/// algorithm (Sarsa(λ), Q(λ)), the mean episode of stability with censored runs counted at
/// the budget, and the censored count.
fn nav_tables(args: &[&str], runs: f64, budget: f64) -> Vec<[(f64, f64); 2]> {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("tables");
    let o = reflex()
        .args(["experiment", "nav-tables", "-q", "--out"])
        .arg(&out)
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(out.join("nav_tables.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            ["sarsa", "q"].map(|alg| {
                let censored: f64 = f[col(&format!("{alg}_censored"))].parse().unwrap();
                let mean: f64 = f[col(&format!("{alg}_stable_mean"))].parse().unwrap_or(0.0);
                // Censored runs at the budget: a lower bound on the row's mean.
                (
                    (mean * (runs - censored) + budget * censored) / runs,
                    censored,
                )
            })
        })
        .collect()
}

#[test]
fn nav_tables_cover_the_papers_grid_and_count_censored_runs() {
    let rows = nav_tables(&["--runs", "2", "--trials", "80"], 2.0, 80.0);
    assert_eq!(rows.len(), 32);
    // 80 episodes leave 20 for the 10-episode window and 50-episode horizon: obstacle rows
    // in random layouts rarely make it.
    let censored: f64 = rows.iter().flat_map(|r| r.iter().map(|c| c.1)).sum();
    assert!(censored > 0.0, "{rows:?}");
    for r in &rows {
        for (mean, _) in r {
            assert!((0.0..=80.0).contains(mean), "{rows:?}");
        }
    }
}

/// The paper's findings over the full tables, 20 runs of 500 episodes a cell (about 30 s
/// on 2 cores): `cargo test --release --test nav -- --ignored`.
#[test]
#[ignore = "the full tables; the suite runs the smaller findings test in reflex-experiments"]
fn the_full_tables_show_the_papers_findings() {
    let rows = nav_tables(&["--runs", "20", "--trials", "500"], 20.0, 500.0);
    // Rows alternate 0 and 10 obstacles; ε is 0.5 in rows 5-8 of every 8.
    let mean = |alg: usize, pick: &dyn Fn(usize) -> bool| {
        let v: Vec<f64> = (0..32)
            .filter(|&i| pick(i))
            .map(|i| rows[i][alg].0)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    for (alg, name) in [(0, "Sarsa(λ)"), (1, "Q(λ)")] {
        let (clear, obstacles) = (mean(alg, &|i| i % 2 == 0), mean(alg, &|i| i % 2 == 1));
        assert!(
            obstacles > clear,
            "{name}: obstacles {obstacles} vs {clear}"
        );
        let (low, high) = (mean(alg, &|i| i % 8 < 4), mean(alg, &|i| i % 8 >= 4));
        assert!(high > low, "{name}: ε 0.5 {high} vs ε 0.1 {low}");
    }
    // The paper: Q(λ) faster in 14 of experiments 17-32.
    let q_faster = (16..32).filter(|&i| rows[i][1].0 < rows[i][0].0).count();
    assert!(q_faster >= 10, "Q(λ) faster in {q_faster} of 16");
}
