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
