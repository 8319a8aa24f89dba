//! End-to-end tests: real `reflex` processes exchanging real samples over iceoryx2.
//! Every test uses its own iceoryx2 domain, so tests run in parallel without interfering.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;

use common::{Running, domain, kill, launch, node, reflex, stderr, summary};

#[test]
fn default_graph_every_node_processes_every_tick_without_gaps() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let o = launch(&["trailer", "--trials", "5"], &domain("default"), &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["graph"], "trailer");
    assert_eq!(s["mode"], "lockstep");
    assert_eq!(s["end_reason"], "completed");
    assert_eq!(s["trials"], 5);
    let ticks = s["ticks"].as_u64().unwrap();
    assert!(ticks > 5 * 20, "ticks {ticks}");
    assert!(s["loop_steps_per_s"].as_f64().unwrap() > 0.0);

    let nodes = s["nodes"].as_array().unwrap();
    let names: Vec<&str> = nodes.iter().map(|n| n["name"].as_str().unwrap()).collect();
    // The launcher adds the recorder at the front: started first, stopped last.
    assert_eq!(
        names,
        ["recorder", "sim", "learner", "supervisor", "bridge"]
    );
    let mut pids = std::collections::HashSet::new();
    pids.insert(nodes[0]["pid"].as_u64().unwrap());
    assert_eq!(nodes[0]["exit_status"], "exit 0");
    for n in &nodes[1..] {
        assert_eq!(n["ticks_processed"].as_u64(), Some(ticks), "{n}");
        assert_eq!(n["tick_gaps"], 0, "{n}");
        assert_eq!(n["sequence_gaps"], 0, "{n}");
        assert_eq!(n["exit_status"], "exit 0", "{n}");
        assert_eq!(n["restarts"], 0, "{n}");
        pids.insert(n["pid"].as_u64().unwrap());
    }
    assert_eq!(pids.len(), 5, "five separate processes");

    for t in s["topics"].as_array().unwrap() {
        assert_eq!(t["lost"], 0, "{t}");
    }
    let topic = |name: &str| {
        s["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["name"] == name)
            .cloned()
            .unwrap()
    };
    for name in [
        "trailer/state",
        "learner/command",
        "actuator/command",
        "actuator/applied",
    ] {
        assert_eq!(topic(name)["published"].as_u64(), Some(ticks), "{name}");
    }
    // State goes to the learner, the supervisor and the recorder.
    assert_eq!(topic("trailer/state")["received"].as_u64(), Some(3 * ticks));
    assert_eq!(
        topic("actuator/command")["publishers"],
        serde_json::json!(["supervisor"])
    );

    // Trials partition the ticks: each trial's ticks include its terminal tick.
    let outcomes = s["trial_outcomes"].as_array().unwrap();
    assert_eq!(outcomes.len(), 5);
    let sum: u64 = outcomes.iter().map(|t| t["ticks"].as_u64().unwrap()).sum();
    assert_eq!(sum, ticks);
    for (i, t) in outcomes.iter().enumerate() {
        assert_eq!(t["trial"].as_u64(), Some(i as u64 + 1));
        assert!(["success", "failure", "timeout"].contains(&t["outcome"].as_str().unwrap()));
    }

    // The run directory holds the resolved graph and per-node logs.
    let resolved = std::fs::read_to_string(out.join("graph.toml")).unwrap();
    assert!(resolved.contains("trials = 5"), "{resolved}");
    for n in names {
        assert!(out.join("logs").join(format!("{n}.log")).is_file());
    }
}

fn outcomes(s: &Value) -> Vec<(String, u64)> {
    s["trial_outcomes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["outcome"].as_str().unwrap().to_string(),
                t["ticks"].as_u64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn every_wait_strategy_runs_the_same_trials_without_loss_and_doorbells_wake_their_nodes() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("waits");
    let mut runs = vec![];
    for wait in ["events", "futex", "spin"] {
        let out = tmp.path().join(wait);
        let o = launch(&["trailer", "--trials", "10", "--wait", wait], &dom, &out);
        assert!(o.status.success(), "{wait}: {}", stderr(&o));
        let s = summary(&out);
        assert_eq!(s["end_reason"], "completed", "{wait}");
        for t in s["topics"].as_array().unwrap() {
            assert_eq!(t["lost"], 0, "{wait}: {t}");
        }
        // The end-of-run SIGTERM is caught by every node, spinning or not.
        for n in s["nodes"].as_array().unwrap() {
            assert_eq!(n["exit_status"], "exit 0", "{wait}: {n}");
        }
        for name in ["sim", "learner", "supervisor", "bridge"] {
            let path = out.join("nodes").join(format!("{name}.json"));
            let n: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            assert_eq!(n["wait"], wait, "{name}: {n}");
            assert_eq!(n["ticks_processed"], s["ticks"], "{name}: {n}");
            if wait == "futex" {
                // Each tick the node sleeps on its bell until the sample before it in the
                // loop is published: rings, not the 1 ms poll, end those sleeps.
                let c = &n["counters"];
                let rung = c["doorbell_rung"].as_u64().unwrap_or(0);
                assert!(rung >= s["ticks"].as_u64().unwrap() / 2, "{name}: {c}");
            }
            // Every sample the graph's publishers sent came with a ring: no look that
            // asked the queues behind a quiet bell found one (doorbell::QueueLooks).
            assert!(
                n["counters"].get("doorbell_untrusted").is_none(),
                "{name}: {n}"
            );
        }
        runs.push(outcomes(&s));
    }
    // How nodes wait changes nothing a lockstep run computes.
    assert_eq!(runs[0], runs[1]);
    assert_eq!(runs[0], runs[2]);
}

#[test]
fn lockstep_runs_with_the_same_seed_are_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("determinism");
    let mut runs = vec![];
    for (i, seed) in ["42", "42", "43"].iter().enumerate() {
        let out = tmp.path().join(format!("run{i}"));
        let o = launch(&["trailer", "--trials", "30", "--seed", seed], &dom, &out);
        assert!(o.status.success(), "{}", stderr(&o));
        runs.push(outcomes(&summary(&out)));
    }
    assert_eq!(runs[0].len(), 30);
    assert_eq!(runs[0], runs[1], "same seed, same per-trial outcomes");
    assert_ne!(runs[0], runs[2], "another seed gives other trials");
}

#[test]
fn killed_nodes_restart_or_fail_the_graph_and_the_next_launch_starts_cleanly() {
    use nix::sys::signal::Signal;
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("kill");

    // 1. The learner restarts on failure (the default graph's policy); the run completes.
    let out1 = tmp.path().join("restart");
    let mut run = Running::start(
        &["trailer", "--trials", "100000", "--duration", "8"],
        &dom,
        &out1,
    );
    run.wait_for("reflex: trials", Duration::from_secs(30));
    kill(run.node_pid("learner"), Signal::SIGKILL);
    run.wait_for("restarting", Duration::from_secs(10));
    let st = run.wait(Duration::from_secs(60));
    assert!(st.success(), "{st:?}");
    let s = summary(&out1);
    assert_eq!(s["end_reason"], "completed");
    let learner = node(&s, "learner");
    assert_eq!(learner["name"], "learner");
    assert_eq!(learner["restarts"], 1, "{learner}");
    // The loop kept running through the swap: the supervisor filled the gap.
    let sup = node(&s, "supervisor");
    assert_eq!(sup["ticks_processed"], s["ticks"], "{sup}");
    // The new learner resumed from the last periodic checkpoint on disk (written every 25
    // trials by a background thread, so as fresh as the disk allows) and learned on from
    // there: what it ends with is that checkpoint plus what it learned itself.
    let log = std::fs::read_to_string(out1.join("logs/learner.log")).unwrap();
    let resumed_at: u64 = log
        .split("restart 1: resuming from ")
        .nth(1)
        .and_then(|rest| rest.split(" at trial ").nth(1))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no resume line in {log}"));
    assert!(resumed_at > 1, "resumed from an empty checkpoint: {log}");
    let ck: Value = serde_json::from_str(
        &std::fs::read_to_string(out1.join("checkpoints/learner.json")).unwrap(),
    )
    .unwrap();
    let (learned, trials) = (
        ck["trials"].as_u64().unwrap(),
        s["trials"].as_u64().unwrap(),
    );
    let new_incarnation = node(&s, "learner")["ticks_processed"].as_u64().unwrap();
    assert!(new_incarnation > 0);
    assert!(
        learned >= resumed_at && learned <= trials,
        "learned {learned} of {trials}, resumed at trial {resumed_at}"
    );

    // 2. The bridge has no restart policy: killing it fails the graph, non-zero exit.
    let out2 = tmp.path().join("fail");
    let mut run = Running::start(&["trailer", "--trials", "100000"], &dom, &out2);
    run.wait_for("reflex: trials", Duration::from_secs(30));
    kill(run.node_pid("bridge"), Signal::SIGKILL);
    let st = run.wait(Duration::from_secs(60));
    assert_eq!(st.code(), Some(1), "a failed node fails the launch");
    let s = summary(&out2);
    assert_eq!(s["end_reason"], "node-failed");
    assert_eq!(node(&s, "bridge")["exit_status"], "signal 9 (SIGKILL)");
    // The others were stopped cleanly.
    for name in ["recorder", "sim", "learner", "supervisor"] {
        assert_eq!(node(&s, name)["exit_status"], "exit 0", "{name}");
    }

    // 3. SIGTERM to the launcher stops the graph cleanly.
    let out3 = tmp.path().join("term");
    let mut run = Running::start(&["trailer", "--trials", "100000"], &dom, &out3);
    run.wait_for("reflex: trials", Duration::from_secs(30));
    kill(run.child.id() as i32, Signal::SIGTERM);
    let st = run.wait(Duration::from_secs(30));
    assert!(st.success(), "{st:?}");
    let s = summary(&out3);
    assert_eq!(s["end_reason"], "interrupted");
    for n in s["nodes"].as_array().unwrap() {
        assert_eq!(n["exit_status"], "exit 0", "{n}");
    }

    // 4. After all that, the same domain launches cleanly.
    let out4 = tmp.path().join("again");
    let o = launch(&["trailer", "--trials", "3"], &dom, &out4);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(summary(&out4)["trials"], 3);
}

const GOOD: &str = r#"name = "mine"
mode = "lockstep"

[[nodes]]
name = "sim"
role = "trailer-sim"

[[nodes]]
name = "learner"
role = "hougen-learner"

[[nodes]]
name = "supervisor"
role = "safety-supervisor"

[[nodes]]
name = "bridge"
role = "actuator-bridge"
"#;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn a_user_graph_file_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let g = write(tmp.path(), "mine.toml", GOOD);
    let out = tmp.path().join("run");
    let o = launch(
        &[g.to_str().unwrap(), "--trials", "2"],
        &domain("userfile"),
        &out,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(summary(&out)["graph"], "mine");
}

#[test]
fn bad_graph_files_are_rejected_before_anything_starts() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: &[(&str, String, &[&str])] = &[
        (
            "unknown-key.toml",
            GOOD.replace(
                "mode = \"lockstep\"",
                "mode = \"lockstep\"\ncolour = \"red\"",
            ),
            &[":3:", "colour"],
        ),
        (
            "duplicate.toml",
            GOOD.replace("name = \"bridge\"", "name = \"learner\""),
            &[":17:", "nodes[3].name", "duplicate node name \"learner\""],
        ),
        (
            "no-publisher.toml",
            GOOD.replace(
                "[[nodes]]\nname = \"bridge\"\nrole = \"actuator-bridge\"\n",
                "",
            ),
            &["actuator/applied", "no node in the graph publishes"],
        ),
        (
            "bad-rate.toml",
            GOOD.replace("mode = \"lockstep\"", "mode = \"realtime\"\nrate_hz = 0.0"),
            &[":3:", "rate_hz", "out of range"],
        ),
        (
            "unknown-role.toml",
            GOOD.replace("role = \"hougen-learner\"", "role = \"hogen-learner\""),
            &[":10:", "unknown role \"hogen-learner\"", "hougen-learner"],
        ),
        (
            "bad-param.toml",
            GOOD.replace(
                "role = \"hougen-learner\"",
                "role = \"hougen-learner\"\nparams = { eligibility_decay = 2.0 }",
            ),
            &["nodes[1].params", "eligibility_decay"],
        ),
        (
            "unknown-param.toml",
            GOOD.replace(
                "role = \"trailer-sim\"",
                "role = \"trailer-sim\"\nparams = { wheelbase = 2.0 }",
            ),
            &["nodes[0].params", "wheelbase"],
        ),
        (
            "bad-cpu.toml",
            GOOD.replace(
                "role = \"actuator-bridge\"",
                "role = \"actuator-bridge\"\ncpu = 4096",
            ),
            &["nodes[3].cpu", "4096"],
        ),
        (
            "syntax.toml",
            GOOD.replace("name = \"sim\"", "name = \"sim"),
            &[":5:"],
        ),
        (
            "bad-mode.toml",
            GOOD.replace("mode = \"lockstep\"", "mode = \"fast\""),
            &[":2:", "fast"],
        ),
    ];
    for (file, text, needles) in cases {
        let path = write(tmp.path(), file, text);
        for cmd in ["check", "launch"] {
            let out = tmp.path().join(format!("out-{file}"));
            let mut c = reflex();
            c.arg(cmd).arg(&path);
            if cmd == "launch" {
                c.args(["--domain", &domain("bad"), "--out"]).arg(&out);
            }
            let o = c.output().unwrap();
            let err = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "{cmd} {file}: {err}");
            assert!(
                err.contains(file),
                "{cmd} {file}: error names the file: {err}"
            );
            for n in *needles {
                assert!(err.contains(n), "{cmd} {file}: expected {n:?} in: {err}");
            }
            assert!(!out.exists(), "{cmd} {file}: nothing started");
        }
    }
    // A missing file and an unknown built-in name.
    let o = reflex()
        .args(["check", "nope/missing.toml"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("does not exist"));
    let o = reflex().args(["check", "trailr"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("trailer"),
        "suggests the built-in graphs"
    );
}

#[test]
fn realtime_mode_paces_ticks_and_counts_deadline_misses() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("rt");
    let o = launch(
        &[
            "trailer",
            "--mode",
            "realtime",
            "--rate",
            "200",
            "--duration",
            "1.5",
        ],
        &domain("realtime"),
        &out,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["mode"], "realtime");
    assert_eq!(s["rate_hz"], 200.0);
    let ticks = s["ticks"].as_u64().unwrap();
    // About 1.5 s at 200 Hz; generous bounds for a loaded CI machine.
    assert!(
        (150..=330).contains(&ticks),
        "ticks {ticks}, wall {}, nodes {}\n{}",
        s["wall_time_s"],
        s["nodes"],
        stderr(&o)
    );
    assert!(s["deadline_misses"].as_u64().is_some());
    let rate = s["loop_steps_per_s"].as_f64().unwrap();
    assert!((120.0..=260.0).contains(&rate), "rate {rate}");

    // Loop nodes run under SCHED_FIFO with locked memory where the machine allows it, and
    // the launcher says so where it does not; the recorder always stays normal.
    let refused = stderr(&o).contains("runs under the normal scheduler");
    for n in s["nodes"].as_array().unwrap() {
        let (name, sched) = (
            n["name"].as_str().unwrap(),
            n["scheduling"].as_str().unwrap(),
        );
        if name == "recorder" || refused {
            assert_eq!(sched, "other", "{n}");
        } else {
            assert_eq!(sched, "fifo:80", "{n}");
            assert_eq!(n["memory_locked"], true, "{n}");
        }
    }
}

#[test]
fn lockstep_nodes_keep_the_normal_scheduler() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ls");
    let o = launch(
        &["trailer", "--trials", "1", "--no-record"],
        &domain("lockstep-sched"),
        &out,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for n in summary(&out)["nodes"].as_array().unwrap() {
        assert_eq!(n["scheduling"], "other", "{n}");
        assert_eq!(n["memory_locked"], false, "{n}");
    }
}

/// A graph that pins its learner to CPU 1 (stage 1 with the learner moved). On a machine
/// (or an affinity mask) with one CPU that is refused before anything starts, naming the
/// field and `--no-pin`, and `--no-pin` runs the same graph unpinned.
#[test]
fn a_layout_for_more_cpus_than_the_machine_has_is_refused_and_no_pin_runs_it() {
    let tmp = tempfile::tempdir().unwrap();
    let text = include_str!("../sensors/turtlebot/graphs/turtlebot-stage1.toml");
    let (head, tail) = text.split_at(text.find("name = \"learner\"").unwrap());
    let two_cpus = tmp.path().join("two-cpus.toml");
    std::fs::write(
        &two_cpus,
        format!("{head}{}", tail.replacen("cpu = 0", "cpu = 1", 1)),
    )
    .unwrap();
    let one_cpu = |extra: &[&str], out: &Path| {
        std::process::Command::new("taskset")
            .args(["-c", "0", env!("CARGO_BIN_EXE_reflex"), "launch"])
            .arg(&two_cpus)
            .args(["--trials", "2", "-q", "--no-record"])
            .args(extra)
            .arg("--domain")
            .arg(domain("nopin"))
            .arg("--out")
            .arg(out)
            .output()
            .expect("taskset runs")
    };
    let refused = tmp.path().join("refused");
    let o = one_cpu(&[], &refused);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("nodes[1].cpu") && err.contains("--no-pin"),
        "{err}"
    );
    assert!(!refused.exists(), "nothing started");
    // The CPUs are the affinity mask's, not a count from 0: on CPU 1 alone the learner's
    // `cpu = 1` is fine and the sim's `cpu = 0` is what is refused.
    let o = std::process::Command::new("taskset")
        .args(["-c", "1", env!("CARGO_BIN_EXE_reflex"), "check"])
        .arg(&two_cpus)
        .output()
        .expect("taskset runs");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("nodes[0].cpu") && err.contains("(cpus 1)"),
        "{err}"
    );

    let ran = tmp.path().join("ran");
    let o = one_cpu(&["--no-pin"], &ran);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&ran);
    assert_eq!(s["trials"], 2, "{s}");
    let graph = std::fs::read_to_string(ran.join("graph.toml")).unwrap();
    assert!(
        !graph.contains("cpu ="),
        "the run's graph is unpinned:\n{graph}"
    );
}
