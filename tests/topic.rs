//! `reflex topic list|echo|hz` against a running graph in another process, and with
//! nothing running.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use common::{Running, domain, failed, kill, reflex, stderr, summary};
use nix::sys::signal::Signal;

fn topic(args: &[&str]) -> Output {
    reflex().arg("topic").args(args).output().unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn topic_commands_see_a_running_graph() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("topic");
    let out = tmp.path().join("run");
    let mut run = Running::start(&common::realtime("trailer", "200", "60"), &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));

    let o = topic(&["list", "--domain", &dom, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let row = |name: &str| -> Value {
        rows.as_array()
            .unwrap()
            .iter()
            .find(|r| r["name"] == name)
            .unwrap_or_else(|| panic!("{name} missing from {rows}"))
            .clone()
    };
    let state = row("trailer/state");
    assert_eq!(state["type_name"], "reflex::TrailerState");
    assert_eq!(state["publishers"], 1);
    // Learner, supervisor and recorder.
    assert_eq!(state["subscribers"], 3, "{state}");
    let rate = state["rate_hz"].as_f64().unwrap();
    assert!((150.0..250.0).contains(&rate), "{state}");
    let commands = row("actuator/command");
    assert_eq!(commands["publishers"], 1);
    // The world's own command type.
    assert_eq!(commands["type_name"], "reflex::TrailerCommand");
    // Only the graph's own topics: no other world's streams.
    assert!(
        rows.as_array()
            .unwrap()
            .iter()
            .all(|r| r["name"] != "nav/state")
    );
    // --all adds the graph's topics nobody publishes now (the e-stop, until an operator
    // engages it).
    assert!(
        rows.as_array()
            .unwrap()
            .iter()
            .all(|r| r["name"] != "safety/estop")
    );
    let o = topic(&[
        "list", "--domain", &dom, "--json", "--all", "--window", "0.2",
    ]);
    let all: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert!(
        all.as_array()
            .unwrap()
            .iter()
            .any(|r| r["name"] == "safety/estop" && r["publishers"] == 0),
        "{all}"
    );
    assert!(
        all.as_array()
            .unwrap()
            .iter()
            .all(|r| r["name"] != "nav/state")
    );
    let o = topic(&["list", "--domain", &dom]);
    assert!(stdout(&o).lines().next().unwrap().starts_with("TOPIC"));

    // Echo: decoded, in order, one JSON object per line.
    let o = topic(&[
        "echo",
        "trailer/state",
        "--domain",
        &dom,
        "--count",
        "5",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let samples: Vec<Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(samples.len(), 5);
    for w in samples.windows(2) {
        assert!(w[1]["header"]["tick"].as_u64() > w[0]["header"]["tick"].as_u64());
    }
    assert_eq!(samples[0]["trailer_count"], 1);
    assert!(samples[0]["cab"]["heading"].as_f64().is_some());
    let o = topic(&["echo", "learner/command", "--domain", &dom, "--count", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("\"steering_angle\"") && stdout(&o).trim_end().ends_with("---"));

    // Hz: the 200 Hz clock, with little jitter in sample time.
    let o = topic(&[
        "hz",
        "trailer/state",
        "--domain",
        &dom,
        "--duration",
        "2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let last: Value = serde_json::from_str(stdout(&o).lines().last().unwrap()).unwrap();
    let hz = last["stats"]["rate_hz"].as_f64().unwrap();
    assert!((180.0..220.0).contains(&hz), "{last}");
    assert!(last["stats"]["window"].as_u64().unwrap() > 100);
    assert!(last["stats"]["max_s"].as_f64().unwrap() < 0.1);

    // A topic reflex does not define is named in the error.
    let e = failed(&topic(&[
        "echo",
        "trailer/stat",
        "--domain",
        &dom,
        "--count",
        "1",
    ]));
    assert!(e.contains("unknown topic \"trailer/stat\""), "{e}");

    run.stop(Duration::from_secs(30));
}

#[test]
fn with_nothing_running_the_topic_commands_say_so_at_once() {
    let dom = domain("topic-none");
    for args in [
        vec!["list", "--domain", dom.as_str()],
        vec!["echo", "trailer/state", "--domain", dom.as_str()],
        vec!["hz", "trailer/state", "--domain", dom.as_str()],
    ] {
        let t = Instant::now();
        let o = topic(&args);
        assert!(!o.status.success(), "{args:?}");
        assert!(
            stderr(&o).contains("no graph is running"),
            "{args:?}: {}",
            stderr(&o)
        );
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "{args:?} took {:?}",
            t.elapsed()
        );
    }
}

/// `reflex topic echo world/trials --json` once the graph in `dom` runs: retried until it
/// has printed its first trial, so it is subscribed. Bounded by `limit`.
fn echo_trials(dom: &str, limit: Duration) -> Child {
    let deadline = Instant::now() + limit;
    loop {
        let mut echo = reflex()
            .args(["topic", "echo", "world/trials", "--json", "--domain", dom])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut line = String::new();
        let mut out = BufReader::new(echo.stdout.take().unwrap());
        if out.read_line(&mut line).unwrap_or(0) > 0 {
            // Keep its stdout open (a closed pipe would end it): the reader goes with it.
            std::mem::forget(out);
            return echo;
        }
        let _ = echo.wait();
        assert!(
            Instant::now() < deadline,
            "no echo of world/trials within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A subscriber of a lossless topic that stops reading (an echo suspended with Ctrl-Z)
/// cannot hold the loop: once its queue is full the publisher waits for it at most the
/// patience, says so in its log, and the run reaches its end with nothing lost for the
/// graph's own subscribers. Before, the trailer loop stood at 0 ticks/s until the echo
/// was resumed.
#[test]
fn a_suspended_echo_of_a_lossless_topic_does_not_hold_the_loop() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("stalled-echo");
    let out = tmp.path().join("run");
    // Thousands of trials after the echo joins: its 1 024-deep queue fills mid-run.
    let mut run = Running::start(&["trailer", "--trials", "6000", "--no-record"], &dom, &out);
    run.wait_for("launching graph", Duration::from_secs(30));
    let mut echo = echo_trials(&dom, Duration::from_secs(30));
    kill(echo.id() as i32, Signal::SIGSTOP);
    let status = run.wait(Duration::from_secs(120));
    kill(echo.id() as i32, Signal::SIGKILL);
    let _ = echo.wait();
    assert!(status.success(), "the run reached its end");
    let s = summary(&out);
    assert_eq!(s["trials"], 6000, "{s}");
    let trials = s["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["name"] == "world/trials")
        .unwrap_or_else(|| panic!("no world/trials in {s}"));
    assert_eq!(trials["lost"], 0, "the launcher lost nothing: {trials}");
    let sim_log = std::fs::read_to_string(out.join("logs/sim.log")).unwrap();
    assert!(
        sim_log.contains("topic") && sim_log.contains("has read nothing for"),
        "the stall was met and said:\n{sim_log}"
    );
}
