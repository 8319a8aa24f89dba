//! End-to-end tests of the recorder: real graphs, real iceoryx2 samples, and the MCAP file
//! read back with the `mcap` crate's readers.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use reflex_recordings::ros::Decoded;
use reflex_runtime::samples::TrialResult;

mod common;
use common::{free_port, read_mcap, reflex, refused, rrd_entities, stderr};

fn domain(test: &str) -> String {
    format!("test-rec-{test}-{}", std::process::id())
}

/// Runs `reflex launch trailer <args> -q` in its own domain into `out` and checks it
/// succeeded.
fn launch(args: &[&str], test: &str, out: &Path) {
    let o = reflex()
        .args(["launch", "trailer", "-q"])
        .args(args)
        .args(["--domain", &domain(test)])
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Checks that no topic of the run summary `s` lost a sample and that the recording holds
/// as many of each as were published; returns how many messages that is in all.
fn assert_every_topic_recorded_in_full(
    s: &Value,
    recorded: &BTreeMap<String, Vec<Decoded>>,
) -> usize {
    let mut total = 0;
    for t in s["topics"].as_array().unwrap() {
        let name = t["name"].as_str().unwrap();
        let published = t["published"].as_u64().unwrap() as usize;
        assert_eq!(t["lost"], 0, "{t}");
        let got = recorded.get(&format!("/{name}")).map_or(0, Vec::len);
        assert_eq!(got, published, "{name}: recorded vs published");
        total += got;
    }
    total
}

#[test]
fn a_lockstep_run_records_every_sample_of_every_topic() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    launch(&["--trials", "40", "--seed", "3"], "all", &out);
    let s = summary(&out);
    let path = out.join("recording.mcap");

    // The indexed reader: the summary section is there and agrees.
    let bytes = std::fs::read(&path).unwrap();
    let summary_section = mcap::Summary::read(&bytes)
        .expect("summary readable")
        .expect("a finished file has a summary");
    let stats = summary_section.stats.expect("statistics record");

    let recorded = read_mcap(&path, true);
    let total = assert_every_topic_recorded_in_full(&s, &recorded);
    assert_eq!(stats.message_count as usize, total);
    // Every tick's state is there, in order, with its sequence number.
    let states = &recorded["/trailer/state"];
    assert_eq!(states.len() as u64, s["ticks"].as_u64().unwrap());
    for (i, st) in states.iter().enumerate() {
        assert_eq!(st.header().tick, i as u64);
        assert_eq!(st.header().sequence, i as u64);
    }
    // The learner's partition: once at the start, then after every trial.
    assert_eq!(recorded["/learner/partition"].len(), 41);
    let trials: Vec<_> = common::all::<TrialResult>(&recorded["/world/trials"])
        .iter()
        .map(|r| (r.trial, r.outcome))
        .collect();
    assert_eq!(trials.len(), 40);
    let outcomes = s["trial_outcomes"].as_array().unwrap();
    for ((trial, outcome), rec) in trials.iter().zip(outcomes) {
        assert_eq!(*trial as u64, rec["trial"].as_u64().unwrap());
        let name = reflex_runtime::samples::TrialOutcome::from_code(*outcome)
            .unwrap()
            .as_str();
        assert_eq!(name, rec["outcome"]);
    }

    // The graph as run is attached; the run parameters are metadata.
    let graph = std::fs::read_to_string(out.join("graph.toml")).unwrap();
    let mut found_graph = false;
    for a in &summary_section.attachment_indexes {
        let att = mcap::read::attachment(&bytes, a).unwrap();
        if att.name == "graph.toml" {
            assert_eq!(std::str::from_utf8(&att.data).unwrap(), graph);
            found_graph = true;
        }
    }
    assert!(found_graph, "graph.toml attachment");
    let mut found_meta = false;
    for m in &summary_section.metadata_indexes {
        let meta = mcap::read::metadata(&bytes, m).unwrap();
        if meta.name == "run" {
            assert_eq!(meta.metadata["seed"], "3");
            assert_eq!(meta.metadata["mode"], "lockstep");
            assert!(meta.metadata.contains_key("git_revision"));
            found_meta = true;
        }
    }
    assert!(found_meta, "run metadata");
}

#[test]
fn the_rrd_holds_the_rig_signals_and_trials() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    launch(&["--trials", "20"], "rrd", &out);
    let s = summary(&out);
    let ticks = s["ticks"].as_u64().unwrap() as usize;
    let entities = rrd_entities(&out.join("recording.rrd"));
    eprintln!("{entities:?}");
    // The blueprint's learning plot spans the whole run: one view has a time axis of its
    // own (recordings::layout; the pinned viewer's screenshot is in docs/recordings.md).
    let axes: Vec<&String> = entities
        .keys()
        .filter(|k| k.ends_with("/TimeAxis"))
        .collect();
    assert_eq!(axes.len(), 1, "{axes:?}");
    assert!(axes[0].starts_with("/view/"), "{axes:?}");
    for e in [
        "/world/rig",
        "/world/goal",
        "/world/trajectory",
        "/signals/goal_angle_deg",
        "/signals/hitch_angle_deg/hitch_1",
        "/signals/steering_deg/learner",
        "/signals/steering_deg/approved",
        "/trials/outcome",
        "/trials/success_rate",
        "/trials/log",
        "/learner/partition/cells",
        "/learner/partition/units",
        "/learner/partition/input",
    ] {
        assert!(entities.contains_key(e), "{e} missing from {entities:?}");
    }
    // The rig at each trial's first and last tick (one tick for a trial that ends where it
    // starts), and between them at most DRAW_HZ
    // frames a second of sample time (a lockstep run's ticks come far faster): a person's
    // frame rate, not the loop's. Every tick's numbers are in the plots below.
    let rigs = entities["/world/rig"];
    let span_s = s["wall_time_s"].as_f64().unwrap();
    let most = 2 * 20 + (span_s * reflex_recordings::world_view::DRAW_HZ).ceil() as usize + 1;
    assert!(
        rigs >= 20 && rigs <= most.min(ticks),
        "{rigs} rig drawings, {ticks} ticks, {span_s} s"
    );
    // One row per state the recorder received (every tick, unless it was starved of CPU
    // and lost some, which the summary then reports), and the static row naming the series.
    let recorder = reflex_runtime::node::read_incarnation_stats(&out, "recorder");
    let received = |topic: &str| recorder[0].received[topic].received as usize;
    let lost: u64 = s["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["lost"].as_u64().unwrap())
        .sum();
    if lost == 0 {
        assert_eq!(received("trailer/state"), ticks);
    }
    assert_eq!(
        entities["/signals/goal_angle_deg"],
        received("trailer/state") + 1
    );
    // One outcome per trial, and the static row naming the series.
    assert_eq!(entities["/trials/outcome"], 21);
    // The learner's partition at the start and after every trial.
    assert_eq!(entities["/learner/partition/cells"], 21);
    // Every stream's scalar fields as plots under its topic, whatever its type: one row
    // per sample, and the static row naming the series.
    let summary =
        serde_json::from_str::<Value>(&std::fs::read_to_string(out.join("summary.json")).unwrap())
            .unwrap();
    for t in summary["topics"].as_array().unwrap() {
        let name = t["name"].as_str().unwrap();
        if t["published"].as_u64().unwrap() > 0 {
            assert_eq!(
                entities.get(&format!("/{name}")),
                Some(&(received(name) + 1)),
                "{name}"
            );
        }
    }
}

#[test]
fn no_record_runs_without_a_recorder() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    launch(&["--trials", "2", "--no-record"], "none", &out);
    assert!(!out.join("recording.mcap").exists());
    assert!(!out.join("recording.rrd").exists());
    let s = summary(&out);
    assert!(
        s["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|n| n["name"] != "recorder")
    );
}

#[test]
fn a_killed_recorder_leaves_a_readable_file_up_to_the_kill() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let mut child = reflex()
        .args(["launch", "trailer", "--trials", "100000"])
        .args(["--domain", &domain("kill")])
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The first progress line comes after 2 s of running: several chunks are on disk.
    let err = child.stderr.take().unwrap();
    let mut lines = BufReader::new(err).lines();
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let line = lines.next().expect("launcher output").unwrap();
        if line.contains("reflex: trials") {
            break;
        }
        assert!(Instant::now() < deadline, "no progress line");
    }
    let launcher = child.id();
    let children =
        std::fs::read_to_string(format!("/proc/{launcher}/task/{launcher}/children")).unwrap();
    let recorder = children
        .split_whitespace()
        .find(|c| {
            let cmdline = std::fs::read(format!("/proc/{c}/cmdline")).unwrap_or_default();
            cmdline
                .split(|b| *b == 0)
                .collect::<Vec<_>>()
                .windows(2)
                .any(|w| w[0] == b"--node" && w[1] == b"recorder")
        })
        .expect("a recorder process")
        .parse::<i32>()
        .unwrap();
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(recorder),
        nix::sys::signal::Signal::SIGKILL,
    )
    .unwrap();
    // Drain the launcher's output so it never blocks, then wait for it.
    for _ in lines.by_ref() {}
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(1), "a lost recorder fails the run");

    let recorded = read_mcap(&out.join("recording.mcap"), false);
    let states = recorded.get("/trailer/state").map_or(0, Vec::len);
    let s = summary(&out);
    let ticks = s["ticks"].as_u64().unwrap() as usize;
    eprintln!("recorded {states} of {ticks} states before the kill");
    // At least 2 s of a 20 k ticks/s loop were flushed (one flush per 200 ms).
    assert!(states > 1000, "{states} states");
    assert!(states <= ticks);
    // What was recorded is the run's beginning, in order, without holes.
    for (i, st) in recorded["/trailer/state"].iter().enumerate() {
        assert_eq!(st.header().tick, i as u64);
    }
    // The .rrd, too, decodes up to the kill.
    let entities = rrd_entities(&out.join("recording.rrd"));
    let rigs = entities.get("/world/rig").copied().unwrap_or(0);
    eprintln!("rrd: {rigs} rig drawings before the kill");
    // Over 2 s at DRAW_HZ, besides every trial's first and last tick.
    assert!(rigs > 100, "{rigs} rig drawings");
}

/// The stall also outlasts the bridge's lockstep watchdog, set short (700 ms): the hold
/// must not trip it, and the run is the same run as one that was never held.
#[test]
fn a_stalled_recorder_holds_a_lockstep_loop_and_loses_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let run_args = ["--trials", "2000", "--seed", "4"];
    let watchdog = ["--set", "bridge.watchdog_ms=700"];
    let args = [&["trailer"][..], &run_args[..], &watchdog[..]].concat();
    let mut run = common::Running::start(&args, &domain("stall"), &out);
    // The first progress line comes after 2 s of running.
    run.wait_for("reflex: trials", Duration::from_secs(60));
    let recorder = run.node_pid("recorder");
    // A recorder that gets no CPU for 1.2 s: tens of thousands of ticks at the loop's
    // rate, many times its queues, and longer than the bridge's watchdog (under the
    // clock's 2 s for a silent recorder). The stall is the stimulus, not a wait.
    common::kill(recorder, nix::sys::signal::Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(1200));
    common::kill(recorder, nix::sys::signal::Signal::SIGCONT);
    assert!(run.wait(Duration::from_secs(300)).success());
    let s = summary(&out);
    let ticks = s["ticks"].as_u64().unwrap() as usize;
    let lost: Vec<&Value> = s["topics"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["lost"].as_u64().unwrap_or(0) > 0)
        .collect();
    assert!(lost.is_empty(), "{lost:?}");
    let recorded = read_mcap(&out.join("recording.mcap"), true);
    assert_eq!(recorded["/trailer/state"].len(), ticks);
    for (i, st) in recorded["/trailer/state"].iter().enumerate() {
        assert_eq!(st.header().tick, i as u64);
    }
    // The loop waited for the recorder, at least for the stall's length.
    let sim = &reflex_runtime::node::read_incarnation_stats(&out, "sim")[0];
    let holds = sim.counters.get("recorder_holds").copied().unwrap_or(0);
    let held_ms = sim.counters.get("recorder_hold_ms").copied().unwrap_or(0);
    // Long enough to have tripped a watchdog that counted it.
    assert!(holds >= 1 && held_ms >= 900, "{:?}", sim.counters);
    let trips = s["safety_interventions"]["watchdog"]
        .as_u64()
        .expect("the bridge's watchdog count");
    assert_eq!(trips, 0, "the hold tripped the bridge's watchdog: {s}");
    let unheld = tmp.path().join("unheld");
    launch(&[&run_args[..], &watchdog[..]].concat(), "unheld", &unheld);
    let u = summary(&unheld);
    assert_eq!(
        (&u["ticks"], &u["successes"]),
        (&s["ticks"], &s["successes"]),
        "the held run differs from the unheld one:\nheld: {}\nunheld: {}",
        timing_dependence(&out),
        timing_dependence(&unheld)
    );
}

/// A recorder that gets no CPU until a short run is over (a loaded machine: it runs at
/// `SCHED_IDLE`) must still record all of it. Before the clock waited for it at the end,
/// the nodes exited first and took their unread samples with them: the default graph's
/// test lost whole topics in about one run in three beside other launches.
#[test]
fn a_recorder_starved_until_a_short_run_ends_still_records_all_of_it() {
    let args = ["--trials", "5", "--seed", "4"];
    let (s, recorded) = starved_run(&args, 1000, "starved");
    assert_eq!(
        recorded["/trailer/state"].len() as u64,
        s["ticks"].as_u64().unwrap()
    );
}

/// The same for a run that is stopped (here by `--duration`, as Ctrl-C would) before the
/// recorder has read anything: the clock waits for it before it exits and the launcher
/// stops the others. Without that wait every topic but the launcher's was lost.
/// (`--duration` alone replaces the trial budget, so the run can only end by the stop.)
#[test]
fn a_recorder_starved_until_a_run_is_stopped_still_records_all_of_it() {
    starved_run(&["--duration", "0.3"], 1500, "starved-stop");
}

/// Launches the trailer with `args` and a recorder that reads nothing for its first
/// `delay_ms`; checks that every topic was recorded in full and that the clock waited at
/// the end for the recorder's first read. Returns the summary and the recording.
fn starved_run(
    args: &[&str],
    delay_ms: u64,
    test: &str,
) -> (Value, BTreeMap<String, Vec<Decoded>>) {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let drill = format!("recorder.drill_read_delay_ms={delay_ms}");
    launch(&[args, &["--set", &drill]].concat(), test, &out);
    let s = summary(&out);
    let recorded = read_mcap(&out.join("recording.mcap"), true);
    assert_every_topic_recorded_in_full(&s, &recorded);
    let sim = &reflex_runtime::node::read_incarnation_stats(&out, "sim")[0];
    let waited = sim.counters.get("recorder_catch_up_ms").copied();
    assert!(waited.unwrap_or(0) >= 300, "{:?}", sim.counters);
    (s, recorded)
}

#[test]
fn a_recording_replayed_into_a_recorder_records_the_same_messages() {
    let tmp = tempfile::tempdir().unwrap();
    let first = tmp.path().join("first");
    launch(&["--trials", "10"], "replay-src", &first);

    // The replay starts first and creates the topics, with the limits a graph opens them
    // with (a learner's status topic included), then waits (bounded) until every topic has
    // a subscriber: a lone recorder in another domain, started as the launcher would start
    // it, which must open the same topics.
    let dom = domain("replay-dst");
    let second = tmp.path().join("second");
    std::fs::create_dir_all(&second).unwrap();
    let replay = reflex()
        .arg("replay")
        .arg(&first)
        .args(["--domain", &dom])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut recorder = reflex()
        .args(["node", "--node", "recorder", "--domain", &dom, "--graph"])
        .arg(first.join("graph.json"))
        .arg("--run-dir")
        .arg(&second)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let o = replay.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("nobody subscribed"), "{}", stderr(&o));
    assert!(stdout.contains("messages on 8 topics"), "{stdout}");
    // Stop the recorder cleanly: it drains what is queued before it closes the files.
    let want = read_mcap(&first.join("recording.mcap"), true);
    let total: usize = want.values().map(Vec::len).sum();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(recorder.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        )
        .unwrap();
        if recorder.wait().is_ok() || Instant::now() > deadline {
            break;
        }
    }
    let mut got = read_mcap(&second.join("recording.mcap"), true);
    // The second recorder also recorded its own ready report on graph/status; everything
    // else is the replayed stream.
    let status = got.get_mut("/graph/status").unwrap();
    let own = status
        .iter()
        .position(|s| !want["/graph/status"].contains(s))
        .expect("the second recorder's own status");
    status.remove(own);
    assert_eq!(got.values().map(Vec::len).sum::<usize>(), total);
    // Per publisher, in order: several publishers on one topic (graph/status) interleave
    // by time on replay, by drain order in the original recording.
    let by_publisher = |m: &BTreeMap<String, Vec<Decoded>>| {
        let mut m = m.clone();
        for v in m.values_mut() {
            v.sort_by_key(|s| (s.header().source_node, s.header().sequence));
        }
        m
    };
    let (got, want) = (by_publisher(&got), by_publisher(&want));
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>()
    );
    for (topic, msgs) in &want {
        for (i, (a, b)) in msgs.iter().zip(&got[topic]).enumerate() {
            assert!(
                a == b,
                "{topic} message {i}: recorded {a:?}, replayed {b:?}"
            );
        }
        assert_eq!(msgs.len(), got[topic].len(), "{topic}");
    }

    // Bad input is named.
    let o = reflex()
        .arg("replay")
        .arg(&first)
        .args(["--domain", &dom, "--topics", "lidar/scan", "--wait", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("no topic \"lidar/scan\""),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_graph_runs_its_learner_against_a_recording_in_place_of_the_simulation() {
    let tmp = tempfile::tempdir().unwrap();
    let first = tmp.path().join("first");
    launch(
        &["--trials", "12", "--seed", "5"],
        "graph-replay-src",
        &first,
    );
    let original = summary(&first);

    let second = tmp.path().join("second");
    let o = reflex()
        .args(["launch", "trailer-replay", "-q", "--set"])
        .arg(format!("replay.recording={}", first.display()))
        .args(["--domain", &domain("graph-replay")])
        .arg("--out")
        .arg(&second)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let replayed = summary(&second);
    // Every recorded tick went round the loop, and the trials are the recorded ones.
    for key in ["ticks", "trials", "successes", "trial_outcomes"] {
        assert_eq!(replayed[key], original[key], "{key}");
    }
    let topic = |s: &Value, name: &str| -> Value {
        s["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["name"] == name)
            .cloned()
            .unwrap_or_else(|| panic!("no {name} in {s}"))
    };
    let ticks = original["ticks"].as_u64().unwrap();
    for name in ["learner/command", "actuator/command", "actuator/applied"] {
        assert_eq!(topic(&replayed, name)["published"], ticks, "{name}");
        assert_eq!(topic(&replayed, name)["lost"], 0, "{name}");
    }
    // The new recording holds the recorded states, unchanged.
    let want = read_mcap(&first.join("recording.mcap"), true);
    let got = read_mcap(&second.join("recording.mcap"), true);
    assert_eq!(got["/trailer/state"], want["/trailer/state"]);
    assert_eq!(got["/world/trials"], want["/world/trials"]);

    // Without a recording named, the launch stops before anything starts and says why.
    let e = refused(
        reflex()
            .args(["launch", "trailer-replay", "-q", "--set"])
            .arg("replay.recording=/nonexistent/run"),
    );
    assert!(
        e.contains("/nonexistent/run") && e.contains("replay"),
        "{e}"
    );
    let e = refused(reflex().args(["launch", "trailer-replay", "-q"]));
    assert!(e.contains("--set replay.recording="), "{e}");
}

/// Runs `reflex launch <args> --out <disk>/run` with `disk` a fresh tmpfs of `size`,
/// mounted in a user and mount namespace of its own (no root needed, gone with the
/// process); the run directory is copied to `kept` before the tmpfs goes.
fn launch_on_small_disk(size: &str, args: &[&str], kept: &Path) -> Output {
    let disk = kept.with_extension("disk");
    std::fs::create_dir_all(&disk).unwrap();
    let script = r#"mount -t tmpfs -o "size=$1" tmpfs "$2" || exit 99
        bin="$3"; disk="$2"; kept="$4"; shift 4
        "$bin" launch --out "$disk/run" "$@"; rc=$?
        cp -a "$disk/run" "$kept"; df -B1 "$disk" >&2; exit $rc"#;
    let o = Command::new("unshare")
        .args([
            "--user",
            "--map-root-user",
            "--mount",
            "sh",
            "-c",
            script,
            "sh",
        ])
        .args([size, disk.to_str().unwrap(), env!("CARGO_BIN_EXE_reflex")])
        .arg(kept)
        .args(args)
        .output()
        .expect("unshare runs");
    assert_ne!(o.status.code(), Some(99), "no tmpfs: {}", stderr(&o));
    o
}

#[test]
fn a_full_disk_stops_the_recording_closed_and_indexed_and_the_run_is_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let kept = tmp.path().join("run");
    let dom = domain("diskfull");
    // The default graph records far more than 3 MiB: the disk fills mid-run.
    let o = launch_on_small_disk("3m", &["trailer", "--domain", &dom], &kept);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "reflex fails the run:\n{err}");
    assert!(
        err.contains("recording stopped") && err.contains("the disk is full"),
        "the recorder says the disk is full:\n{err}"
    );
    assert!(
        err.contains("bytes free"),
        "the launcher says so too:\n{err}"
    );

    // summary.json is whole, with the reason.
    let s = summary(&kept);
    assert_eq!(s["end_reason"], "node-failed");
    assert!(
        s["end_message"]
            .as_str()
            .unwrap()
            .contains("the disk is full"),
        "{}",
        s["end_message"]
    );
    assert!(s["ticks"].as_u64().unwrap() > 0);

    // The official reader reads the MCAP through its summary section, every message of
    // it: as many as the recorder said it kept.
    let report = common::official_report(&kept.join("recording.mcap"), &[]);
    let channels = report["channels"].as_object().unwrap();
    let read: u64 = channels
        .values()
        .map(|c| c["count"].as_u64().unwrap())
        .sum();
    let kept_figure: u64 = err
        .split("indexed, with ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no message count in:\n{err}"));
    assert_eq!(read, kept_figure, "{report}");
    assert!(channels["/trailer/state"]["count"].as_u64().unwrap() > 100);
}

#[test]
fn a_run_directory_without_room_for_the_summary_is_refused_before_anything_starts() {
    let tmp = tempfile::tempdir().unwrap();
    let kept = tmp.path().join("run");
    let o = launch_on_small_disk("512k", &["trailer", "--trials", "1"], &kept);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "refused like a bad graph:\n{err}");
    assert!(
        err.contains("summary.json") && err.contains("bytes free"),
        "a located refusal:\n{err}"
    );
    assert!(!kept.join("logs/sim.log").exists(), "no node started");
}

#[test]
fn a_decimated_rrd_says_so_and_the_mcap_keeps_every_sample() {
    let tmp = tempfile::tempdir().unwrap();
    let (full, tenth) = (tmp.path().join("full"), tmp.path().join("tenth"));
    let run = ["--trials", "20", "--seed", "5"];
    launch(&run, "rrd-full", &full);
    let decimate = ["--set", "recorder.rrd_every=10"];
    launch(&[&run[..], &decimate[..]].concat(), "rrd-tenth", &tenth);
    // Lockstep with one seed: the same run twice.
    let ticks = summary(&full)["ticks"].as_u64().unwrap() as usize;
    let s = summary(&tenth);
    assert_eq!(
        s["ticks"].as_u64().unwrap() as usize,
        ticks,
        "two runs with one seed differ:\nfull: {}\ntenth: {}",
        timing_dependence(&full),
        timing_dependence(&tenth)
    );
    for t in s["topics"].as_array().unwrap() {
        assert_eq!(t["lost"], 0, "{t}");
    }
    // The MCAP has every sample, and says what the .rrd beside it shows.
    let rec = read_mcap(&tenth.join("recording.mcap"), true);
    for t in ["/trailer/state", "/learner/command", "/actuator/applied"] {
        assert_eq!(rec[t].len(), ticks, "{t}");
    }
    let bytes = std::fs::read(tenth.join("recording.mcap")).unwrap();
    let summary_section = mcap::Summary::read(&bytes).unwrap().unwrap();
    let run_meta = summary_section
        .metadata_indexes
        .iter()
        .map(|m| mcap::read::metadata(&bytes, m).unwrap())
        .find(|m| m.name == "run")
        .expect("run metadata");
    assert_eq!(run_meta.metadata["rrd_every"], "10");
    // The .rrd: per-tick streams every 10th tick (and their static row), events in full,
    // and a note saying so.
    let (f, t) = (
        rrd_entities(&full.join("recording.rrd")),
        rrd_entities(&tenth.join("recording.rrd")),
    );
    for e in [
        "/trailer/state",
        "/learner/command",
        "/signals/goal_angle_deg",
    ] {
        assert_eq!(f[e], ticks + 1, "{e}, every tick");
        assert_eq!(t[e], ticks.div_ceil(10) + 1, "{e}, every 10th tick");
    }
    for e in [
        "/trials/outcome",
        "/world/trials",
        "/learner/partition/cells",
    ] {
        assert_eq!(t.get(e), f.get(e), "{e}: events in full");
    }
    assert!(t.contains_key("/recording/about"), "{t:?}");
    let stats = reflex_runtime::node::read_incarnation_stats(&tenth, "recorder");
    assert!(
        stats[0].counters["rrd_skipped"] > 0,
        "{:?}",
        stats[0].counters
    );
    // A decimation of 0 is refused before anything starts, naming the --set.
    let e = refused(reflex().args(["launch", "trailer", "-q", "--set", "recorder.rrd_every=0"]));
    assert!(
        e.contains("--set recorder.rrd_every=0") && e.contains("at least 1"),
        "{e}"
    );
}

/// What can make a lockstep run depend on wall time, for a failure message: the safety
/// interventions, the clock's holds for the recorder, and the nodes' log lines.
fn timing_dependence(run: &Path) -> String {
    let s = summary(run);
    let sim = std::fs::read_to_string(run.join("nodes/sim.json")).unwrap_or_default();
    let sim: Value = serde_json::from_str(&sim).unwrap_or_default();
    let mut logs = String::new();
    for node in ["sim", "learner", "supervisor", "bridge", "recorder"] {
        let log = std::fs::read_to_string(run.join(format!("logs/{node}.log")));
        logs += &format!("\n--- {node}.log:\n{}", log.unwrap_or_default());
    }
    format!(
        "interventions {}, clock counters {}{logs}",
        s["safety_interventions"], sim["counters"]
    )
}

/// The trailer `.rrd`'s entities with a row per tick or per trial.
const PER_TICK: [&str; 6] = [
    "/trailer/",
    "/actuator/",
    "/learner/command",
    "/signals/",
    "/trials/",
    "/world/trials",
];

/// Waits until something listens on `port`, or fails the test after `limit`.
fn wait_for_listener(port: u16, limit: Duration) {
    let deadline = Instant::now() + limit;
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "nothing listens on port {port}");
        std::thread::yield_now();
    }
}

/// The pinned Rerun CLI's own gRPC server (`rerun --save`) receives the run live: every
/// entity of the `.rrd` file, and every row of its per-tick streams unless the recorder
/// says it dropped live messages.
#[test]
fn a_live_viewer_receives_the_runs_entities_over_rerun_grpc() {
    let tmp = tempfile::tempdir().unwrap();
    let saved = tmp.path().join("live.rrd");
    let port = free_port();
    let server = common::ProcessGroup::spawn(
        Command::new(common::rerun_cli())
            .arg("--save")
            .arg(&saved)
            .args(["--port", &port.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    );
    wait_for_listener(port, Duration::from_secs(60));
    let out = tmp.path().join("run");
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    launch(
        &["--trials", "20", "--seed", "4", "--rerun-connect", &url],
        "live",
        &out,
    );
    let stats = reflex_runtime::node::read_incarnation_stats(&out, "recorder");
    let dropped = stats[0]
        .counters
        .get("rerun_live_dropped")
        .copied()
        .expect("the recorder counts what the live viewer missed");
    // The server writes what it receives as it goes (and does not always stop on
    // SIGINT): read its file until the per-tick streams are all there, or the deadline.
    let file = rrd_entities(&out.join("recording.rrd"));
    assert!(file.contains_key("/trials/success_rate"), "{file:?}");
    // Every entity arrived; with nothing dropped, every per-tick row too.
    let complete = |live: &BTreeMap<String, usize>| {
        file.iter().all(|(k, rows)| match live.get(k) {
            Some(got) if dropped == 0 && PER_TICK.iter().any(|p| k.starts_with(p)) => got == rows,
            Some(got) => *got > 0,
            None => false,
        })
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut live = rrd_entities(&saved);
    while !complete(&live) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
        live = rrd_entities(&saved);
    }
    drop(server);
    for (entity, rows) in &file {
        let got = live.get(entity).copied().unwrap_or(0);
        assert!(got > 0, "{entity}: nothing live ({dropped} dropped)");
        if dropped == 0 && PER_TICK.iter().any(|p| entity.starts_with(p)) {
            assert_eq!(got, *rows, "{entity}: live {got} of the file's {rows} rows");
        }
    }
}

#[test]
fn viewer_without_a_rerun_on_path_names_the_install_line() {
    let empty = tempfile::tempdir().unwrap();
    let e = refused(
        reflex()
            .args(["launch", "trailer", "--viewer", "--trials", "2", "-q"])
            .env("PATH", empty.path()),
    );
    assert!(e.contains("pip install rerun-sdk==0.36.3"), "{e}");
}

/// No viewer at the address: the run completes, the `.rrd` file holds what a run without
/// a live viewer writes, row for row, the recorder counts what the viewer missed, and it
/// stops as soon as a run without a viewer does.
#[test]
fn an_absent_live_viewer_costs_the_file_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let (with, without) = (tmp.path().join("with"), tmp.path().join("without"));
    let url = format!("rerun+http://127.0.0.1:{}/proxy", free_port());
    let args = ["--trials", "300", "--seed", "6"];
    launch(
        &[&args[..], &["--rerun-connect", &url]].concat(),
        "absent",
        &with,
    );
    launch(&args, "absent-none", &without);
    // Every tick's samples are in both files: the lockstep loop waits for a recorder that
    // falls behind, so neither run lost any, and the viewer cost the file nothing.
    let ticks = summary(&with)["ticks"].as_u64().unwrap() as usize;
    assert_eq!(ticks, summary(&without)["ticks"].as_u64().unwrap() as usize);
    for dir in [&with, &without] {
        let rec = read_mcap(&dir.join("recording.mcap"), true);
        for t in ["/trailer/state", "/learner/command", "/actuator/command"] {
            assert_eq!(rec[t].len(), ticks, "{t} in {}", dir.display());
        }
    }
    // The .rrd's per-tick streams, row for row.
    let rows = |dir: &Path| {
        let mut e = rrd_entities(&dir.join("recording.rrd"));
        e.retain(|k, _| PER_TICK[..4].iter().any(|p| k.starts_with(p)));
        e
    };
    assert_eq!(rows(&with), rows(&without));
    let stats = reflex_runtime::node::read_incarnation_stats(&with, "recorder");
    let dropped = stats[0].counters.get("rerun_live_dropped").copied();
    assert!(dropped.is_some_and(|d| d > 0), "{:?}", stats[0].counters);
    // It closed its files and stopped by itself, not at the launcher's stop timeout.
    let s = summary(&with);
    assert_eq!(common::node(&s, "recorder")["exit_status"], "exit 0", "{s}");
}

#[test]
fn a_bad_live_viewer_address_is_refused_before_the_run_starts() {
    let e = refused(
        reflex()
            .args(["launch", "trailer", "--trials", "2", "-q"])
            .args(["--rerun-connect", "http://nowhere"]),
    );
    assert!(e.contains("rerun+http://HOST:PORT/proxy"), "{e}");
}
