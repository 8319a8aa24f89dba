//! Hot-swaps under load: 4 graphs in 4 domains side by side (2 realtime at 200 Hz, 2
//! lockstep at full speed beside their recorders), each swapping its learner 10 times, the
//! whole run 20 times in a row. Two swapping graphs side by side once stalled both
//! launchers (commit 7eea4ed); the stall this test found was a lockstep graph's recorder
//! falling behind (a Rerun row per drawing per tick) and its stop waiting 30-60 s for the
//! backlog. Here every swap and every stop must finish within a bound, or the test fails
//! with where each process was blocked; and every recorder must have lost nothing.
//!
//! `REFLEX_STRESS_ROUNDS` sets the number of rounds (default 20).

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{Running, domain, reflex, summary, where_blocked};

const GRAPHS: usize = 4;
const SWAPS: usize = 10;
/// A graph's stop, recorder included, within this (a round takes about 4 s in all).
const STOP_WITHIN: Duration = Duration::from_secs(30);

/// Runs `cmd` to its end, or fails the test after `limit` with where it was blocked.
fn output_within(mut cmd: Command, limit: Duration, what: &str) -> (bool, String) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + limit;
    loop {
        if child.try_wait().unwrap().is_some() {
            let o = child.wait_with_output().unwrap();
            let text = format!(
                "{}{}",
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            );
            return (o.status.success(), text);
        }
        if Instant::now() > deadline {
            let stuck = where_blocked(child.id());
            let _ = child.kill();
            panic!("{what} still running after {limit:?}; where it waits:\n{stuck}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// One graph: started, its learner swapped `SWAPS` times, stopped.
fn swapping_graph(round: usize, g: usize) {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain(&format!("stress-{round}-{g}"));
    let out = tmp.path().join("run");
    // Half the graphs run lockstep at full speed beside their recorders, which must keep
    // up: their stop is bounded like the others'.
    let lockstep = g % 2 == 1;
    let args: &[&str] = if !lockstep {
        &common::realtime("trailer", "200", "300")
    } else {
        &["trailer", "--trials", "1000000", "--duration", "300"]
    };
    let mut run = Running::start(args, &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(60));
    for n in 0..SWAPS {
        let mut cmd = reflex();
        cmd.args(["swap", "learner", "--domain", &dom]);
        let what = format!("round {round}, graph {g}: swap {n}");
        let (ok, text) = output_within(cmd, Duration::from_secs(60), &what);
        let want = format!("swapped: incarnation {n} -> {}", n + 1);
        if !ok || !text.contains(&want) {
            let stuck = where_blocked(run.child.id());
            panic!("{what}: {text}\nwhere the graph's processes wait:\n{stuck}");
        }
    }
    run.stop(STOP_WITHIN);
    let s = summary(&out);
    let swaps = s["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), SWAPS, "round {round}, graph {g}: {s}");
    assert!(swaps.iter().all(|w| w["outcome"] == "swapped"), "{s}");
    let recorder = s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["role"] == "recorder")
        .expect("a recorder");
    // Nothing lost: the recorder saw every sample of every publisher, learners swapped in
    // and out included, beside a full-speed loop.
    assert_eq!(
        recorder["sequence_gaps"],
        0,
        "round {round}, graph {g} ({}): the recorder lost samples: {recorder}",
        if lockstep { "lockstep" } else { "realtime" }
    );
}

#[test]
fn four_graphs_side_by_side_swap_their_learners_ten_times_each_without_a_stall() {
    let rounds: usize = std::env::var("REFLEX_STRESS_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    for round in 0..rounds {
        let started = Instant::now();
        std::thread::scope(|s| {
            let graphs: Vec<_> = (0..GRAPHS)
                .map(|g| s.spawn(move || swapping_graph(round, g)))
                .collect();
            for (g, h) in graphs.into_iter().enumerate() {
                if let Err(e) = h.join() {
                    eprintln!("round {round}: graph {g} failed");
                    std::panic::resume_unwind(e);
                }
            }
        });
        eprintln!(
            "round {round}: {GRAPHS} graphs × {SWAPS} swaps in {:.1} s",
            started.elapsed().as_secs_f64()
        );
    }
}
