//! End-to-end tests of the learner hot-swap: `reflex swap` against a running graph, over
//! the launcher's iceoryx2 request-response control service, checked against the summary
//! and the recording.

mod common;

use std::time::Duration;

use reflex_trailer::TrailerCommand;
use serde_json::Value;

use common::{Running, domain, read_mcap, reflex, summary};

fn swap(dom: &str, args: &[&str]) -> (bool, String) {
    let o = reflex()
        .args(["swap", "learner", "--domain", dom])
        .args(args)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.success(), text)
}

fn checkpoint_trials(path: &std::path::Path) -> u64 {
    let v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["trials"].as_u64().unwrap()
}

#[test]
fn a_learner_is_swapped_make_before_break_and_keeps_learning() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("swap");
    let out = tmp.path().join("run");
    let mut run = Running::start(&common::realtime("trailer", "500", "60"), &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));

    // The same learner, from the outgoing one's hand-over checkpoint.
    let (ok, text) = swap(&dom, &[]);
    assert!(ok, "{text}");
    assert!(text.contains("swapped: incarnation 0 -> 1"), "{text}");
    // `reflex ps` shows the new process in charge.
    let o = reflex()
        .args(["ps", "--json", "--domain", &dom])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Value = serde_json::from_slice(&o.stdout).unwrap();
    let names: Vec<&str> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        ["recorder", "sim", "learner", "supervisor", "bridge"]
    );
    let learner = &rows[2];
    assert_eq!(learner["incarnation"], 1, "{learner}");
    assert_eq!(learner["state"], "running");
    assert_eq!(learner["active_learner"], true);
    assert!(learner["pid"].as_u64().unwrap() > 0);
    assert_eq!(rows[1]["active_learner"], false);
    // Then another variant, untrained: also a clean switch.
    let (ok, text) = swap(&dom, &["--learner", "fixed-cooperative", "--no-checkpoint"]);
    assert!(ok, "{text}");
    assert!(text.contains("incarnation 1 -> 2"), "{text}");
    run.wait_for("reflex: trials", Duration::from_secs(30));
    run.stop(Duration::from_secs(30));

    let s = summary(&out);
    let swaps = s["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 2, "{swaps:?}");
    for w in swaps {
        assert_eq!(w["outcome"], "swapped", "{w}");
        assert!(w["duration_ms"].as_f64().unwrap() > 0.0);
        assert!(w["missed_ticks"].as_u64().is_some());
    }
    assert_eq!(swaps[0]["from"], "learner#0");
    assert!(
        swaps[1]["to"]
            .as_str()
            .unwrap()
            .contains("fixed-cooperative")
    );

    // Learning carried over: the first incoming learner started from the hand-over state
    // (the trials the outgoing one had learned) and learned on from there.
    let handed = checkpoint_trials(&out.join("checkpoints/learner.handover-0.json"));
    assert!(handed > 0);
    let log = std::fs::read_to_string(out.join("logs/learner.1.log")).unwrap();
    assert!(
        log.contains(&format!("at trial {}", handed + 1)),
        "incarnation 1 did not start from the hand-over checkpoint:\n{log}"
    );

    // Exactly one command per tick reached the actuators through the swaps, and once the
    // supervisor switched, it followed only the authorized learner.
    let rec = read_mcap(&out.join("recording.mcap"), true);
    let ticks = s["ticks"].as_u64().unwrap();
    // A tick whose state comes late (a loaded machine) may also get the supervisor's own
    // safe command first, sent on the sensors' silence: each of those adds one. (A state
    // that arrives stale is answered with the safe command in its own tick's place, so
    // the stale_sensor rule's count is not this figure.)
    let supervisor = reflex_runtime::node::read_incarnation_stats(&out, "supervisor");
    let unprompted = supervisor[0]
        .counters
        .get("sensor_silence_commands")
        .copied()
        .unwrap_or(0);
    assert_eq!(rec["/actuator/command"].len() as u64, ticks + unprompted);
    let switch_tick = |w: &Value| -> u64 {
        let m = w["message"].as_str().unwrap();
        m.split("from tick ")
            .nth(1)
            .and_then(|r| r.split(';').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no switch tick in {m}"))
    };
    let (first, second) = (switch_tick(&swaps[0]), switch_tick(&swaps[1]));
    let mut by_incarnation = [0u64; 3];
    for m in &rec["/learner/command"] {
        let Some(c) = m.get::<TrailerCommand>() else {
            panic!("{m:?}")
        };
        by_incarnation[c.header.incarnation as usize] += 1;
        // Each incarnation answers only while it runs: 0 until it is stopped after the
        // first switch, 1 from its shadow start, 2 likewise.
        if c.header.incarnation == 0 {
            assert!(c.header.tick < second, "{c:?}");
        }
    }
    assert!(by_incarnation.iter().all(|&n| n > 0), "{by_incarnation:?}");
    assert!(first < second);
}

#[test]
fn a_failing_incoming_learner_is_rolled_back_and_bad_requests_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("rollback");
    let out = tmp.path().join("run");
    let mut run = Running::start(&common::realtime("trailer", "200", "60"), &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));

    // An incoming learner that dies at once: the old one keeps control.
    let (ok, text) = swap(&dom, &["--exec", "/bin/false"]);
    assert!(!ok, "{text}");
    assert!(
        text.contains("rolled-back") && text.contains("incarnation 0 keeps control"),
        "{text}"
    );
    // Requests that cannot work are refused before anything starts.
    let (ok, text) = swap(&dom, &["--learner", "fixed-individual"]);
    assert!(
        !ok && text.contains("refused") && text.contains("--no-checkpoint"),
        "{text}"
    );
    let o = reflex()
        .args(["swap", "nosuch", "--domain", &dom])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("no node \"nosuch\""),
        "{e}"
    );
    let o = reflex()
        .args(["swap", "learner", "--domain", "no-graph-runs-here"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("no graph is running"),
        "{e}"
    );

    // After all that, a good swap still goes through.
    let (ok, text) = swap(&dom, &[]);
    assert!(ok, "{text}");
    run.stop(Duration::from_secs(30));

    let s = summary(&out);
    let outcomes: Vec<&str> = s["swaps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["outcome"].as_str().unwrap())
        .collect();
    assert_eq!(outcomes, ["rolled-back", "refused", "refused", "swapped"]);
    // The rolled-back process never had authority: the supervisor kept following
    // incarnation 0 until the good swap.
    let rec = read_mcap(&out.join("recording.mcap"), true);
    assert!(
        rec["/learner/command"].iter().all(|m| m
            .get::<TrailerCommand>()
            .is_some_and(|c| c.header.incarnation != 1)),
        "the failed incarnation 1 published commands"
    );
}

/// Lockstep with recording keeps the disk busy (about 20 000 ticks/s recorded). The swap
/// must not wait on it: the hand-over goes through tmpfs, and is archived in the run
/// directory at the end.
#[test]
fn a_lockstep_swap_beside_a_busy_recorder_goes_through() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("lockswap");
    let out = tmp.path().join("run");
    let mut run = Running::start(&["trailer", "--duration", "60"], &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));
    let (ok, text) = swap(&dom, &[]);
    assert!(ok, "{text}");
    assert!(text.contains("swapped: incarnation 0 -> 1"), "{text}");
    run.stop(Duration::from_secs(30));
    let s = summary(&out);
    assert_eq!(s["swaps"][0]["outcome"], "swapped", "{}", s["swaps"]);
    assert!(checkpoint_trials(&out.join("checkpoints/learner.handover-0.json")) > 0);
    let tmpfs = reflex_runtime::swap::handover_dir(&out, &dom);
    assert!(!tmpfs.exists(), "{} left behind", tmpfs.display());
    if let Some(domain_dir) = tmpfs.parent() {
        assert!(!domain_dir.exists(), "{} left behind", domain_dir.display());
    }
}
