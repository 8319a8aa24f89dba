//! End-to-end tests of the safety layer: a deliberately broken learner, a second would-be
//! commander of the actuators, the e-stop, and the bridge's watchdog, each in a real graph
//! with real iceoryx2 samples, checked against the recording.

mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use reflex_runtime::actuation::{self, Actuation};
use reflex_runtime::samples::{SafetyEvent, SafetyRule};
use reflex_runtime::topic::{TopicError, TopicPublisher};
use reflex_runtime::topics;
use reflex_trailer::{TrailerCommand, TrailerState};

use common::{Running, domain, failed, kill, node, read_mcap, reflex, stderr, summary};

/// A trailer graph with `learner_role` as the learner and `extra` appended to the file.
fn graph(dir: &Path, learner: &str, extra: &str) -> PathBuf {
    let text = format!(
        r#"
name = "safety"
[[nodes]]
name = "sim"
role = "trailer-sim"
cpu = 0
[[nodes]]
name = "learner"
{learner}
cpu = 0
[[nodes]]
name = "supervisor"
role = "safety-supervisor"
cpu = 0
{extra}
[[nodes]]
name = "bridge"
role = "actuator-bridge"
cpu = 0
"#
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn counts(s: &serde_json::Value) -> &serde_json::Map<String, serde_json::Value> {
    s["safety_interventions"]
        .as_object()
        .expect("safety_interventions")
}

/// A run that reaches its end still fails when a node fails while the graph stops (a
/// recorder that cannot close its files): exit 1, `node-failed`, and the node named.
#[test]
fn a_node_that_fails_while_stopping_fails_a_completed_run() {
    let tmp = tempfile::tempdir().unwrap();
    let g = graph(
        tmp.path(),
        "role = \"chaos-learner\"\nparams = { fault = \"none\", fail_on_stop = true }",
        "",
    );
    let out = tmp.path().join("run");
    let o = reflex()
        .arg("launch")
        .arg(&g)
        .args(["--trials", "2", "-q", "--no-record", "--domain"])
        .arg(domain("failstop"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("\"learner\" ended with exit 2 while stopping")
            && err.contains("fail_on_stop"),
        "the node and its log are named:\n{err}"
    );
    let s = summary(&out);
    assert_eq!(s["end_reason"], "node-failed", "{s}");
    assert_eq!(s["trials"], 2, "the run itself ran: {s}");
}

#[test]
fn a_faulty_learner_is_contained_and_every_intervention_is_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let g = graph(
        tmp.path(),
        "role = \"chaos-learner\"\nparams = { fault = \"mixed\" }",
        "params = { command_timeout_ms = 20 }",
    );
    let out = tmp.path().join("run");
    let o = reflex()
        .arg("launch")
        .arg(&g)
        .args(["--trials", "3", "-q", "--domain", &domain("chaos"), "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    let c = counts(&s);
    let ticks = s["ticks"].as_u64().unwrap();
    // One tick in five each: NaN, out of range, a flood, silence.
    for rule in ["non_finite", "clamp", "stale_command"] {
        assert!(c[rule].as_u64().unwrap() > ticks / 10, "{rule}: {c:?}");
    }

    let rec = read_mcap(&out.join("recording.mcap"), true);
    let commands = &rec["/actuator/command"];
    assert_eq!(commands.len() as u64, ticks, "one command per tick");
    let mut approved = std::collections::BTreeMap::new();
    for m in commands {
        let Some(c) = m.get::<TrailerCommand>() else {
            panic!("{m:?}")
        };
        // Within the trailer's default bounds: ±30° of steering, ±0.2 m/s.
        for (v, control) in c.values().iter().zip(TrailerCommand::CONTROLS) {
            assert!(
                v.is_finite() && v.abs() <= control.limit + 1e-12,
                "escaped the supervisor: {c:?}"
            );
        }
        approved.insert(c.header.tick, c);
    }
    // Every counted intervention is on safety/events; a NaN proposal of that tick (on
    // learner/command) went out as the safe command.
    let events = &rec["/safety/events"];
    let total: u64 = c.values().map(|v| v.as_u64().unwrap()).sum();
    assert_eq!(events.len() as u64, total);
    let nan_proposed: std::collections::BTreeSet<u64> = rec["/learner/command"]
        .iter()
        .filter_map(|m| m.get::<TrailerCommand>())
        .filter(|c| c.steering_angle.is_nan())
        .map(|c| c.header.tick)
        .collect();
    let mut nan_seen = 0;
    for m in events {
        let Some(e) = m.get::<SafetyEvent>() else {
            panic!("{m:?}")
        };
        let rule = SafetyRule::from_code(e.rule).expect("a known rule");
        if rule == SafetyRule::NonFinite {
            let tick = e.header.tick;
            assert!(nan_proposed.contains(&tick) && e.had_command == 1, "{e:?}");
            assert_eq!(approved[&tick].values(), [0.0, 0.0], "tick {tick}");
            nan_seen += 1;
        }
        if rule == SafetyRule::StaleCommand {
            assert_eq!(e.had_command, 0, "{e:?}");
        }
    }
    assert_eq!(nan_seen, c["non_finite"].as_u64().unwrap());
    // (A proposal that arrived after its deadline counts as stale instead.)
    assert!(nan_seen > 0 && nan_seen as usize <= nan_proposed.len());
}

#[test]
fn only_the_supervisor_can_command_the_actuators() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("authority");
    let out = tmp.path().join("run");
    let mut run = Running::start(&common::realtime("trailer", "100", "30"), &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));

    // A buggy learner that opens the actuator command service is refused, by name.
    reflex_runtime::iceoryx2::prelude::set_log_level(
        reflex_runtime::iceoryx2::prelude::LogLevel::Error,
    );
    let ipc = reflex_runtime::node::create_ipc_node(&format!("{dom}/rogue")).unwrap();
    let refused =
        TopicPublisher::open(&ipc, &dom, &actuation::approved::<TrailerCommand>(), 7).unwrap_err();
    assert!(
        matches!(refused, TopicError::PublisherLimit { max: 1, .. }),
        "{refused:?}"
    );
    let text = refused.to_string();
    assert!(
        text.contains("actuator/command") && text.contains("only the safety supervisor"),
        "{text}"
    );
    // learner/command admits one publisher more than the graph's learner, for a hot-swap's
    // incoming learner; the launcher holds that slot while no swap needs it, so a process
    // outside the graph cannot flood the supervisor with commands either.
    let refused =
        TopicPublisher::open(&ipc, &dom, &actuation::proposed::<TrailerCommand>(), 7).unwrap_err();
    assert!(
        matches!(refused, TopicError::PublisherLimit { max: 2, .. }),
        "{refused:?}"
    );
    drop(ipc);

    run.stop(Duration::from_secs(30));
    // The supervisor was never displaced: it sent every command.
    let s = summary(&out);
    let sup = node(&s, "supervisor");
    assert_eq!(sup["exit_status"], "exit 0", "{sup}");
    assert_eq!(counts(&s)["foreign_command"], 0);

    // A graph that declares a second publisher is refused before anything starts.
    let g = graph(
        tmp.path(),
        "exec = \"/bin/true\"\npublishes = [\"learner/command\", \"actuator/command\"]\nsubscribes = [\"trailer/state\"]",
        "",
    );
    // `reflex check` says who can reach a graph at all.
    let ok = reflex().args(["check", "trailer"]).output().unwrap();
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(
        text.contains("who may connect: any process of user") && text.contains("mode 0600"),
        "{text}"
    );
    let e = common::refused(reflex().arg("check").arg(&g));
    assert!(
        e.contains("actuator/command") && e.contains("admits 1"),
        "{e}"
    );
}

#[test]
fn a_replay_into_a_running_graph_is_refused_unless_asked_for_and_never_for_its_control_topics() {
    let tmp = tempfile::tempdir().unwrap();
    let recorded = tmp.path().join("recorded");
    let o = common::launch(&["--trials", "2", "-q"], &domain("replay-rec"), &recorded);
    assert!(o.status.success(), "{}", stderr(&o));
    let dom = domain("replay-live");
    let out = tmp.path().join("run");
    let mut run = Running::start(&common::realtime("trailer", "100", "30"), &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));
    let replay = |extra: &[&str]| {
        reflex()
            .arg("replay")
            .arg(&recorded)
            .args(["--domain", &dom, "--as-fast-as-possible", "--wait", "0"])
            .args(extra)
            .output()
            .unwrap()
    };
    // Not asked for: refused, saying how.
    let e = failed(&replay(&["--topics", "learner/command"]));
    assert!(
        e.contains("a graph is running in domain") && e.contains("--into-running-graph"),
        "{e}"
    );
    // Asked for: still never the launcher's, the actuators' or the e-stop's topics.
    for topic in [
        "actuator/command",
        "graph/status",
        "graph/control",
        "safety/estop",
    ] {
        let o = replay(&["--into-running-graph", "--topics", topic]);
        assert!(!o.status.success(), "{topic}");
        let e = stderr(&o);
        assert!(
            e.contains(topic) && e.contains("never replayed into a running graph"),
            "{e}"
        );
    }
    run.stop(Duration::from_secs(30));
    // Nothing reached the graph: no more commands than its learner answered states with.
    let s = summary(&out);
    assert_eq!(node(&s, "supervisor")["exit_status"], "exit 0");
    let rec = read_mcap(&out.join("recording.mcap"), true);
    let (commands, states) = (rec["/learner/command"].len(), rec["/trailer/state"].len());
    assert!(
        commands <= states,
        "{commands} commands for {states} states"
    );
}

/// Waits, up to `limit`, until `path` contains `needle`.
fn wait_for_file(path: &Path, needle: &str, limit: Duration) {
    let deadline = Instant::now() + limit;
    let mut delay = Duration::from_millis(5);
    loop {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        if text.contains(needle) {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "{} has no {needle:?} after {limit:?}:\n{text}",
            path.display()
        );
        // Polling a log file against a deadline, not waiting for a process to finish.
        std::thread::sleep(delay);
        delay = (delay * 2).min(Duration::from_millis(100));
    }
}

#[test]
fn the_estop_latches_until_released() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("estop");
    let out = tmp.path().join("run");
    let mut run = Running::start(&common::realtime("trailer", "200", "30"), &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));
    let estop = |args: &[&str]| {
        let o = reflex()
            .arg("estop")
            .args(["--domain", &dom])
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    assert!(estop(&["--reason", "test"]).contains("ENGAGED"));
    let log = out.join("logs/supervisor.log");
    wait_for_file(&log, "e-stop ENGAGED (test)", Duration::from_secs(10));
    assert!(
        out.join("safety/estop-engaged").exists(),
        "the latch is on disk"
    );
    // Latched: it holds with no further message. Let 50 ticks pass under it.
    common::wait_for_samples(
        &dom,
        &topics::SAFETY_EVENTS,
        50,
        Duration::from_secs(10),
        |e| e.rule == SafetyRule::EStop.code(),
    );
    assert!(estop(&["--release"]).contains("released"));
    wait_for_file(&log, "e-stop released", Duration::from_secs(10));
    assert!(!out.join("safety/estop-engaged").exists());
    run.wait_for("reflex: trials", Duration::from_secs(30));
    run.stop(Duration::from_secs(30));

    let s = summary(&out);
    let stops = counts(&s)["estop"].as_u64().unwrap();
    assert!(stops > 0, "{s}");
    // In the recording: between the e-stop's messages every command is the safe one, and
    // steering resumes after the release.
    let rec = read_mcap(&out.join("recording.mcap"), true);
    let msgs = &rec["/safety/estop"];
    assert_eq!(msgs.len(), 2, "{msgs:?}");
    let (on, off) = (msgs[0].header().timestamp_ns, msgs[1].header().timestamp_ns);
    let stopped: std::collections::BTreeSet<u64> = rec["/safety/events"]
        .iter()
        .filter_map(|m| m.get::<SafetyEvent>())
        .filter(|e| e.rule == SafetyRule::EStop.code())
        .map(|e| e.header.tick)
        .collect();
    let mut during = 0;
    let mut moving_after = 0;
    for m in &rec["/actuator/command"] {
        let Some(c) = m.get::<TrailerCommand>() else {
            panic!("{m:?}")
        };
        let t = c.header.timestamp_ns;
        // A small margin on each side: the supervisor acts on the message it has received.
        if t > on + 20_000_000 && t + 20_000_000 < off {
            assert_eq!((c.steering_angle, c.speed), (0.0, 0.0), "{c:?}");
            assert!(stopped.contains(&c.header.tick), "{c:?}");
            during += 1;
        }
        if t > off + 20_000_000 && c.speed != 0.0 {
            moving_after += 1;
        }
    }
    assert!(during > 0 && moving_after > 0, "{during} {moving_after}");

    // Nobody to stop: a clear error, not a silent success.
    let e = common::refused(reflex().args(["estop", "--domain", "no-such-graph-here"]));
    assert!(e.contains("no safety supervisor"), "{e}");
}

#[test]
fn the_bridge_watchdog_stops_the_rig_when_the_supervisor_dies() {
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("watchdog");
    let g = graph(
        tmp.path(),
        "role = \"hougen-learner\"",
        "restart = { policy = \"on-failure\", max_restarts = 1, backoff_ms = 500 }",
    );
    let out = tmp.path().join("run");
    let g = g.to_str().unwrap().to_string();
    let mut run = Running::start(
        &[
            &g,
            "--mode",
            "realtime",
            "--rate",
            "100",
            "--duration",
            "30",
        ],
        &dom,
        &out,
    );
    run.wait_for("reflex: trials", Duration::from_secs(30));
    kill(
        run.node_pid("supervisor"),
        nix::sys::signal::Signal::SIGKILL,
    );
    run.wait_for("restarting", Duration::from_secs(10));
    wait_for_file(
        &out.join("logs/bridge.log"),
        "watchdog: no command",
        Duration::from_secs(10),
    );
    // The supervisor is back and commanding again.
    run.wait_for("reflex: trials", Duration::from_secs(30));
    run.stop(Duration::from_secs(30));

    let s = summary(&out);
    assert_eq!(node(&s, "supervisor")["restarts"], 1);
    let trips = counts(&s)["watchdog"].as_u64().unwrap();
    // 500 ms without a supervisor at 100 Hz, the watchdog at 3 ticks: about 16 trips.
    assert!(trips >= 5, "watchdog trips {trips}");
    let rec = read_mcap(&out.join("recording.mcap"), true);
    let watchdog: Vec<u64> = rec["/safety/events"]
        .iter()
        .filter_map(|m| m.get::<SafetyEvent>())
        .filter(|e| e.rule == SafetyRule::Watchdog.code())
        .map(|e| e.header.tick)
        .collect();
    assert_eq!(watchdog.len() as u64, trips);
    // The outage's trips: each labels the tick after the one before, so they run on
    // from the supervisor's last command; the longest such run. A single trip before or
    // after it is a loaded machine's late command, not the outage.
    let trip_events: Vec<SafetyEvent> = rec["/safety/events"]
        .iter()
        .filter_map(|m| m.get::<SafetyEvent>())
        .filter(|e| e.rule == SafetyRule::Watchdog.code())
        .collect();
    let outage = trip_events
        .chunk_by(|a, b| b.header.tick == a.header.tick + 1)
        .max_by_key(|run| run.len())
        .unwrap();
    assert!(outage.len() >= 5, "the longest run of trips: {watchdog:?}");
    // For each, the bridge applied neutral.
    let applied: Vec<TrailerCommand> = rec["/actuator/applied"]
        .iter()
        .filter_map(|m| m.get::<TrailerCommand>())
        .collect();
    let is_neutral = |a: &TrailerCommand| a.speed == 0.0 && a.steering_angle == 0.0;
    for e in outage {
        assert!(
            applied
                .iter()
                .any(|a| a.header.tick == e.header.tick && is_neutral(a)),
            "no neutral output for the trip at tick {}",
            e.header.tick
        );
    }
    // From one period after the first trip until the supervisor's first command after
    // it, the rig did not move: nothing but neutral reached it.
    let from = outage[0].header.timestamp_ns + 20_000_000;
    let back = applied
        .iter()
        .filter(|a| a.header.timestamp_ns > outage[0].header.timestamp_ns && !is_neutral(a))
        .map(|a| a.header.timestamp_ns)
        .min()
        .unwrap_or(u64::MAX);
    let to = back.min(outage.last().unwrap().header.timestamp_ns);
    let states: Vec<TrailerState> = rec["/trailer/state"]
        .iter()
        .filter_map(|m| m.get::<TrailerState>())
        .filter(|s| (from..=to).contains(&s.header.timestamp_ns))
        .collect();
    assert!(
        states.len() > 2,
        "{} states under the watchdog",
        states.len()
    );
    for w in states.windows(2) {
        if w[0].trial == w[1].trial {
            assert_eq!(
                w[0].cab, w[1].cab,
                "the rig moved under the watchdog between ticks {} and {}; trips at ticks {watchdog:?}",
                w[0].header.tick, w[1].header.tick
            );
        }
    }
}

/// In lockstep the bridge's watchdog still fires for a supervisor that hangs (only the
/// clock's holds for the recorder are not counted as silence): the loop moves on at
/// neutral, a watchdog event per period.
#[test]
fn a_hung_supervisor_in_lockstep_trips_the_bridge_watchdog() {
    use nix::sys::signal::Signal;
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("lockwd");
    let out = tmp.path().join("run");
    let args = [
        "trailer",
        "--trials",
        "100000",
        "--set",
        "bridge.watchdog_ms=100",
    ];
    let mut run = Running::start(&args, &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));
    let supervisor = run.node_pid("supervisor");
    kill(supervisor, Signal::SIGSTOP);
    common::wait_for_samples(
        &dom,
        &topics::SAFETY_EVENTS,
        3,
        Duration::from_secs(10),
        |e| e.rule == SafetyRule::Watchdog.code(),
    );
    kill(supervisor, Signal::SIGCONT);
    kill(run.child.id() as i32, Signal::SIGTERM);
    assert!(run.wait(Duration::from_secs(30)).success());
    let s = summary(&out);
    assert!(counts(&s)["watchdog"].as_u64().unwrap() >= 3, "{s}");
}

#[test]
fn a_hung_learner_is_covered_by_the_supervisor_and_resumes_after_sigcont() {
    use nix::sys::signal::Signal;
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("hang");
    let out = tmp.path().join("run");
    let mut run = Running::start(&common::realtime("trailer", "200", "60"), &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));
    let learner = run.node_pid("learner");
    kill(learner, Signal::SIGSTOP);
    // The supervisor covers every tick with the safe command while the learner hangs.
    common::wait_for_samples(
        &dom,
        &topics::SAFETY_EVENTS,
        40,
        Duration::from_secs(10),
        |e| e.rule == SafetyRule::StaleCommand.code() && e.had_command == 0,
    );
    kill(learner, Signal::SIGCONT);
    // Control resumes: the learner's commands drive the rig again (the safe command stops
    // it).
    common::wait_for_samples(
        &dom,
        &actuation::approved::<TrailerCommand>(),
        40,
        Duration::from_secs(10),
        |c| c.speed != 0.0,
    );
    kill(run.child.id() as i32, Signal::SIGTERM);
    assert!(run.wait(Duration::from_secs(30)).success());
    let s = summary(&out);
    assert!(counts(&s)["stale_command"].as_u64().unwrap() >= 40, "{s}");
    // The same process throughout: a hang is not a crash.
    assert_eq!(node(&s, "learner")["restarts"], 0);
    assert_eq!(node(&s, "learner")["exit_status"], "exit 0");
}

#[test]
fn killing_the_simulation_or_the_recorder_ends_the_run_and_the_next_launch_starts_cleanly() {
    use nix::sys::signal::Signal;
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("killsim");
    for (victim, i) in [("sim", 0), ("recorder", 1)] {
        let out = tmp.path().join(format!("run{i}"));
        let mut run = Running::start(&["trailer", "--trials", "100000"], &dom, &out);
        run.wait_for("reflex: trials", Duration::from_secs(30));
        kill(run.node_pid(victim), Signal::SIGKILL);
        let st = run.wait(Duration::from_secs(60));
        assert_eq!(
            st.code(),
            Some(1),
            "{victim}: a failed node fails the launch"
        );
        let s = summary(&out);
        assert_eq!(s["end_reason"], "node-failed");
        assert_eq!(node(&s, victim)["exit_status"], "signal 9 (SIGKILL)");
        // The recording up to the kill is readable either way.
        let rec = read_mcap(&out.join("recording.mcap"), false);
        assert!(
            !rec.get("/trailer/state").is_none_or(Vec::is_empty),
            "{victim}"
        );
    }
    // Same domain again: dead nodes' resources are cleaned, no stale ports block it.
    let out = tmp.path().join("again");
    let o = reflex()
        .args([
            "launch", "trailer", "--trials", "3", "-q", "--domain", &dom, "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(summary(&out)["trials"], 3);
}

/// Whether process `pid` is gone (or a zombie nobody has reaped yet: it runs no code).
fn gone(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |s| {
        s.rsplit(')')
            .next()
            .is_some_and(|r| r.trim_start().starts_with('Z'))
    })
}

#[test]
fn a_sigkilled_launcher_takes_its_nodes_with_it_and_the_next_launch_starts_cleanly() {
    use nix::sys::signal::Signal;
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("killlauncher");
    let out = tmp.path().join("run");
    let mut run = Running::start(&common::realtime("trailer", "100", "60"), &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));
    let launcher = run.child.id() as i32;
    let nodes: Vec<i32> =
        std::fs::read_to_string(format!("/proc/{launcher}/task/{launcher}/children"))
            .unwrap()
            .split_whitespace()
            .map(|p| p.parse().unwrap())
            .collect();
    assert_eq!(
        nodes.len(),
        5,
        "sim, learner, supervisor, bridge, recorder: {nodes:?}"
    );
    kill(launcher, Signal::SIGKILL);
    let killed = Instant::now();
    // Polled against a deadline: the nodes are no longer our children to wait for.
    while !nodes.iter().all(|p| gone(*p)) {
        assert!(
            killed.elapsed() < Duration::from_secs(3),
            "nodes still running 3 s after the launcher was killed: {:?}",
            nodes.iter().filter(|p| !gone(**p)).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!(
        "all {} nodes gone {:.0} ms after the launcher's SIGKILL",
        nodes.len(),
        killed.elapsed().as_secs_f64() * 1000.0
    );
    let _ = run.wait(Duration::from_secs(10));
    // The recorder stopped as on SIGTERM: its recording reads up to the end.
    let rec = read_mcap(&out.join("recording.mcap"), true);
    assert!(!rec["/trailer/state"].is_empty());
    // The same domain again: the dead launcher's and nodes' resources are cleaned up.
    let again = tmp.path().join("again");
    let o = common::launch(&["trailer", "--trials", "3", "-q"], &dom, &again);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(summary(&again)["trials"], 3);
}

#[test]
fn a_flood_on_the_lossless_status_topic_never_blocks_the_launcher() {
    use reflex_runtime::samples::NodeStatus;
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("statusflood");
    let out = tmp.path().join("run");
    let mut run = Running::start(&common::realtime("trailer", "100", "60"), &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));
    // A process of the same user floods graph/status (lossless: its publisher waits for
    // the launcher to drain) with heartbeats of a node the graph does not have.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flood = {
        let (dom, stop) = (dom.clone(), stop.clone());
        std::thread::spawn(move || {
            reflex_runtime::iceoryx2::prelude::set_log_level(
                reflex_runtime::iceoryx2::prelude::LogLevel::Error,
            );
            let ipc = reflex_runtime::node::create_ipc_node(&format!("{dom}/flood")).unwrap();
            let mut p = TopicPublisher::open(&ipc, &dom, &topics::GRAPH_STATUS, 99).unwrap();
            let junk = NodeStatus {
                node_index: 99,
                state: 5,
                ..NodeStatus::default()
            };
            let mut sent = 0u64;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                p.publish(sent, junk).unwrap();
                sent += 1;
            }
            sent
        })
    };
    // Meanwhile the launcher answers `reflex ps` (its own 3 s limit) and keeps the run.
    for _ in 0..3 {
        let o = reflex().args(["ps", "--domain", &dom]).output().unwrap();
        assert!(o.status.success(), "ps during the flood: {}", stderr(&o));
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let sent = flood.join().unwrap();
    eprintln!("{sent} junk status samples sent");
    assert!(sent > 1000, "{sent}");
    run.stop(Duration::from_secs(30));
    let s = summary(&out);
    assert_eq!(node(&s, "supervisor")["exit_status"], "exit 0");
}

/// `s` with one of four kinds of nonsense in it: a NaN angle, an infinite one, an
/// outcome code no world has, more trailers than the sample holds.
fn insane(mut s: TrailerState, kind: usize) -> TrailerState {
    match kind % 4 {
        0 => s.goal_angle = f64::NAN,
        1 => s.hitch_angles[0] = f64::INFINITY,
        2 => s.outcome = 77,
        _ => s.trailer_count = 9,
    }
    s
}

#[test]
fn insane_states_are_answered_safely_and_counted_and_the_graph_keeps_running() {
    use reflex_recordings::{mcap_file::McapRecording, replay::read_recording, ros};
    use reflex_runtime::message::{bytes_of, cdr};
    let tmp = tempfile::tempdir().unwrap();
    let first = tmp.path().join("first");
    let o = common::launch(
        &["trailer", "--trials", "6", "-q"],
        &domain("insane-src"),
        &first,
    );
    assert!(o.status.success(), "{}", stderr(&o));

    // The same recording, every 7th state made insane.
    let recorded = read_recording(&first.join("recording.mcap")).unwrap();
    let file = tmp.path().join("insane.mcap");
    let mut out = McapRecording::create(&file).unwrap();
    let mut channels = std::collections::BTreeMap::new();
    let mut made_insane = 0u64;
    for (i, m) in recorded.messages.iter().enumerate() {
        let ty = m.message_type();
        let channel = *channels
            .entry(m.topic.clone())
            .or_insert_with(|| ros::add_channel(&mut out, &m.topic, ty).unwrap());
        let mut bytes = m.bytes().to_vec();
        if &*m.topic == "trailer/state" {
            let s: TrailerState = m.get().unwrap();
            if s.header.tick % 7 == 3 {
                bytes = bytes_of(&insane(s, made_insane as usize)).to_vec();
                made_insane += 1;
            }
        }
        let h = m.header();
        out.write(
            channel,
            i as u64,
            h.timestamp_ns,
            &cdr::encode(ty, &bytes).unwrap(),
        )
        .unwrap();
    }
    out.finish().unwrap();
    assert!(made_insane > 20, "{made_insane}");

    // A graph learns and supervises against it: nobody fails, and every insane state
    // is counted by both the learner and the supervisor.
    let second = tmp.path().join("second");
    let o = reflex()
        .args(["launch", "trailer-replay", "-q", "--set"])
        .arg(format!("replay.recording={}", file.display()))
        .args(["--domain", &domain("insane"), "--out"])
        .arg(&second)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&second);
    assert_eq!(s["end_reason"], "completed");
    for n in ["learner", "supervisor"] {
        let stats = reflex_runtime::node::read_incarnation_stats(&second, n);
        assert_eq!(stats.len(), 1, "{n} never restarted");
        assert_eq!(
            stats[0].counters.get("insane_inputs").copied(),
            Some(made_insane),
            "{n}: {:?}",
            stats[0].counters
        );
    }
    // What reached the actuators is a command every tick, finite and in bounds.
    let rec = read_mcap(&second.join("recording.mcap"), true);
    let commands = common::all::<TrailerCommand>(&rec["/actuator/command"]);
    assert_eq!(commands.len() as u64, s["ticks"].as_u64().unwrap());
    for c in &commands {
        for (i, control) in TrailerCommand::CONTROLS.iter().enumerate() {
            let v = c.get(i);
            assert!(v.is_finite() && v.abs() <= control.limit, "{c:?}");
        }
    }
}
