//! `reflex topic list|echo|hz` against a running graph in another process, and with
//! nothing running.

mod common;

use std::process::Output;
use std::time::{Duration, Instant};

use serde_json::Value;

use common::{Running, domain, failed, reflex, stderr};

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
