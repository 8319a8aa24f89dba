//! End to end: the TurtleBot3 graphs (the DQN papers' ROBOTIS worlds) through four
//! processes, iceoryx2, the supervisor and the bridge, recorded to MCAP (with standard
//! LaserScan and Odometry channels) and `.rrd`; trained, evaluated frozen, hot-swapped.

mod common;

use std::time::Duration;

use rand::{Rng, SeedableRng};
use reflex_experiments::turtlebot::{evaluate, graph_supervisor};
use reflex_learners::status::DqnLearnerStatus;
use reflex_runtime::message::ros_std::{RosLaserScan, RosOdometry, RosTwist};
use reflex_turtlebot::world::TurtleConfig;
use reflex_turtlebot::{TurtleCommand, TurtleState};
use serde_json::Value;

use common::{
    Running, domain, launch, node, read_channel, read_mcap, reflex, rrd_entities, stderr, summary,
};

fn json(path: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn stage_1_trains_through_the_graph_beats_random_frozen_and_is_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    // The graph's defaults, as the README's command runs them.
    let o = launch(
        &["turtlebot-stage1", "--learner", "dqn"],
        &domain("tb1"),
        &out,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["trials"], 400, "{s}");
    let ticks = s["ticks"].as_u64().unwrap();
    for n in ["sim", "learner", "supervisor", "bridge"] {
        assert_eq!(node(&s, n)["ticks_processed"].as_u64(), Some(ticks), "{n}");
    }
    for n in ["recorder", "sim", "learner", "supervisor", "bridge"] {
        let rss = node(&s, n)["peak_rss_kib"].as_u64().unwrap();
        assert!(rss > 1000 && rss < 1_000_000, "{n}: {rss} KiB");
        // Every process worked, and none for longer than the run's wall time per core.
        let cpu = node(&s, n)["cpu_s"].as_f64().unwrap();
        let wall = s["wall_time_s"].as_f64().unwrap();
        assert!(
            cpu > 0.0 && cpu < wall * 2.5,
            "{n}: {cpu} s CPU in {wall} s"
        );
    }

    let mcap = out.join("recording.mcap");
    let rec = read_mcap(&mcap, true);
    let states: Vec<TurtleState> = common::all(&rec["/turtlebot/state"]);
    assert_eq!(states.len() as u64, ticks);
    assert_eq!(rec["/learner/command"].len() as u64, ticks);
    assert_eq!(rec["/world/trials"].len(), 400);
    let episodes = states.iter().filter(|t| t.episode_over == 1).count();
    let dqn: Vec<DqnLearnerStatus> = common::all(&rec["/learner/dqn"]);
    // One status per finished episode; ε decays by 0.99 per episode from 1.
    assert_eq!(dqn.len(), episodes);
    for (i, d) in dqn.iter().enumerate() {
        assert!((d.epsilon - 0.99f64.powi(i as i32 + 1).max(0.05)).abs() < 1e-9);
    }
    assert!(dqn.last().unwrap().updates > 10_000);
    // The learner's yaw rates reached the wheels through the supervisor and the bridge.
    for w in states.windows(2) {
        if w[1].step > 0 {
            let rate = w[1].angular_velocity;
            assert!([1.5, 0.75, 0.0, -0.75, -1.5].contains(&rate), "{rate}");
            assert!(w[1].linear_velocity == 0.15 || w[1].linear_velocity == 0.0);
        }
    }

    // The same scans and poses as standard ROS 2 messages, decoded with their own layouts.
    let scans = read_channel(&mcap, "/turtlebot/scan");
    let odoms = read_channel(&mcap, "/turtlebot/odom");
    assert_eq!(scans.len(), states.len());
    assert_eq!(odoms.len(), states.len());
    assert_eq!(scans[0].0, "sensor_msgs/msg/LaserScan");
    assert_eq!(odoms[0].0, "nav_msgs/msg/Odometry");
    for (i, t) in states.iter().enumerate().step_by(997) {
        let scan: RosLaserScan = cdr::deserialize(&scans[i].1).unwrap();
        assert_eq!(scan.ranges, t.scan());
        assert!(scan.ranges.iter().all(|r| (0.12..=3.5).contains(r)));
        assert_eq!((scan.range_min, scan.range_max), (0.12, 3.5));
        let odom: RosOdometry = cdr::deserialize(&odoms[i].1).unwrap();
        assert_eq!(&odom.position[..2], &[t.pose.x, t.pose.y]);
        assert_eq!(odom.header.frame_id, "odom");
    }
    // Every approved command also as `geometry_msgs/Twist` on `cmd_vel`.
    let approved = common::all::<TurtleCommand>(&rec["/actuator/command"]);
    let twists = read_channel(&mcap, "/turtlebot/cmd_vel");
    assert_eq!(twists.len(), approved.len());
    assert_eq!(twists[0].0, "geometry_msgs/msg/Twist");
    for (i, c) in approved.iter().enumerate().step_by(997) {
        let t: RosTwist = cdr::deserialize(&twists[i].1).unwrap();
        assert_eq!(
            (t.linear[0], t.angular[2]),
            (c.linear_velocity, c.angular_velocity)
        );
    }

    // The proximity rule is on: its interventions are counted and recorded alike.
    let proximity = s["safety_interventions"]["proximity"].as_u64().unwrap();
    assert!(proximity > 0);
    let events = rec.get("/safety/events").map_or(0, |v| v.len() as u64);
    assert_eq!(proximity, events);

    // In lockstep the recorder runs at idle priority where it can come back from it.
    if reflex_runtime::realtime::can_leave_idle() {
        assert_eq!(node(&s, "recorder")["scheduling"], "idle");
    }
    // The loop prepared the learner's updates while the world stepped, and they were used
    // (a test of the unprepared path alone would pass everything above).
    let c = &json(&out.join("nodes/learner.json"))["counters"];
    let (updates, prepared) = (c["updates"].as_u64(), c["updates_prepared"].as_u64());
    assert!(
        prepared.zip(updates).is_some_and(|(p, u)| p * 10 >= u * 9),
        "{c}"
    );

    let ckpt = json(&out.join("checkpoints/learner.json"));
    assert_eq!(ckpt["learner"], "dqn");
    assert_eq!(ckpt["state"]["sizes"], serde_json::json!([26, 64, 64, 5]));

    let entities = rrd_entities(&out.join("recording.rrd"));
    for e in [
        "/turtlebot/arena",
        "/turtlebot/robot",
        "/turtlebot/scan",
        "/turtlebot/goal",
        "/turtlebot/path",
        "/turtlebot/signals/epsilon",
        "/turtlebot/signals/loss",
        "/turtlebot/signals/q",
    ] {
        assert!(entities.contains_key(e), "{e} missing from {entities:?}");
    }

    // Frozen, one goal per episode, in the same graph.
    let eval_out = tmp.path().join("eval");
    let o = reflex()
        .args(["eval"])
        .arg(&out)
        .args(["--episodes", "50", "--out"])
        .arg(&eval_out)
        .args(["--domain", &domain("tb1-eval")])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let eval = json(&eval_out.join("eval.json"));
    assert_eq!(eval["episodes"], 50);
    let trained = eval["success_rate"].as_f64().unwrap();
    // A uniformly random policy on the same starts, in-process.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let random = evaluate(
        &TurtleConfig::default(),
        &graph_supervisor(Some(0.16)),
        2,
        50,
        |_| Ok(Some(rng.random_range(0..5))),
    )
    .unwrap()
    .success_rate();
    assert!(
        trained >= 0.9 && trained >= random + 0.5,
        "trained {trained}, random {random}"
    );
}

#[test]
fn a_dqn_learner_is_hot_swapped_with_its_weights() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("tbswap");
    let out = tmp.path().join("run");
    let mut run = Running::start(
        &[
            "turtlebot-stage2",
            "--learner",
            "double-dqn",
            "--trials",
            "100000",
            "--duration",
            "12",
            "--no-record",
        ],
        &dom,
        &out,
    );
    run.wait_for("reflex: trials", Duration::from_secs(30));
    let o = reflex()
        .args(["swap", "learner", "--domain", &dom])
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{text}");
    assert!(text.contains("swapped: incarnation 0 -> 1"), "{text}");
    // --duration 12 ends the run; wait() kills it if it overstays.
    assert!(run.wait(Duration::from_secs(60)).success());
    let s = summary(&out);
    let swaps = s["swaps"].as_array().unwrap();
    assert_eq!(swaps[0]["outcome"], "swapped", "{swaps:?}");
    // The incoming process took the outgoing one's network and went on learning.
    let handed = json(&out.join("checkpoints/learner.handover-0.json"));
    let handed_episodes = handed["trials"].as_u64().unwrap();
    assert!(handed["state"]["config"]["double"].as_bool().unwrap());
    let log = std::fs::read_to_string(out.join("logs/learner.1.log")).unwrap();
    assert!(
        log.contains("taking over from")
            && log.contains(&format!("after {handed_episodes} episodes")),
        "{log}"
    );
    let last = json(&out.join("checkpoints/learner.json"));
    assert!(last["trials"].as_u64().unwrap() > handed_episodes);
    assert!(
        last["state"]["updates"].as_u64().unwrap() > handed["state"]["updates"].as_u64().unwrap()
    );
}

/// The obstacle-avoidance paper's settings through the graph: its ±2 reward, its 8-sector
/// state of a 360-sample scan and its three actions give a 10 → 3 network, and the
/// recorded rewards are the paper's values only.
#[test]
fn the_obstacle_avoidance_papers_reward_and_state_run_through_the_graph() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let o = launch(
        &[
            "turtlebot-stage2",
            "--learner",
            "dqn",
            "--trials",
            "30",
            "--set",
            "sim.reward=\"jaradat\"",
            "--set",
            "sim.beams=360",
            "--set",
            "sim.actions=3",
            "--set",
            "learner.scan_sectors=8",
        ],
        &domain("tbj"),
        &out,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let ckpt = json(&out.join("checkpoints/learner.json"));
    assert_eq!(ckpt["state"]["sizes"], serde_json::json!([10, 64, 64, 3]));
    let rec = read_mcap(&out.join("recording.mcap"), true);
    let states: Vec<TurtleState> = common::all(&rec["/turtlebot/state"]);
    assert_eq!(states[0].beam_count, 360);
    let mut seen = std::collections::BTreeSet::new();
    for st in &states {
        assert!(
            [-2.0, -1.0, 0.0, 1.0, 2.0].contains(&st.reward),
            "reward {} at tick {}",
            st.reward,
            st.header.tick
        );
        seen.insert(st.reward as i64);
    }
    // Collisions and moves in and out of the non-safe zone all happen in 30 attempts.
    for r in [-2, -1, 1] {
        assert!(seen.contains(&r), "no reward {r} in {seen:?}");
    }
}

/// `reflex experiment dqn-curves` on one seed: both settings' cumulative reward rises over
/// the paper's 110 episodes, as its Fig. 4 says, and so does the average max Q.
#[test]
fn the_gazebo_papers_curves_rise_over_110_episodes_for_both_settings() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("curves");
    let o = reflex()
        .args(["experiment", "dqn-curves", "--runs", "1", "-q", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(out.join("dqn_curves.csv")).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 2 * 110);
    for setting in [0.0, 1.0] {
        let mean = |col: usize, from: f64, to: f64| {
            let v: Vec<f64> = rows
                .iter()
                .filter(|r| r[0] == setting && r[2] >= from && r[2] <= to)
                .map(|r| r[col])
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        let (early, late) = (mean(3, 1.0, 10.0), mean(3, 101.0, 110.0));
        assert!(
            late > early + 1000.0,
            "setting {setting}: reward {early} -> {late}"
        );
        let (q_early, q_late) = (mean(4, 1.0, 10.0), mean(4, 101.0, 110.0));
        assert!(
            q_late > q_early + 50.0,
            "setting {setting}: max Q {q_early} -> {q_late}"
        );
    }
    for png in ["dqn_curves_reward.png", "dqn_curves_max_q.png"] {
        assert!(
            std::fs::metadata(out.join(png)).unwrap().len() > 10_000,
            "{png}"
        );
    }
}
