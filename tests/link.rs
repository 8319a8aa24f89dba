//! A graph across hosts: two graphs in two domains stand for two hosts, joined by
//! `zenoh-bridge` nodes over tcp/127.0.0.1. The "robot" runs the simulation, supervisor,
//! actuator bridge and recorder; the "offboard" graph runs the learner
//! (examples/two-hosts).

use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::Value;
use zenoh::Wait;

use reflex_runtime::message::Described;
use reflex_runtime::samples::{EStop, SafetyEvent, SafetyRule};
use reflex_zenoh::wire::{Attachment, topic_key};

mod common;
use common::{Running, domain, free_port, launch, read_mcap, stderr, summary};

fn example(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/two-hosts")
        .join(name)
        .display()
        .to_string()
}

/// `--set` arguments that put a link on `port` and name the other graph's domain.
fn link_args(listen: bool, port: u16, peer: &str) -> Vec<String> {
    let key = if listen { "listen" } else { "connect" };
    vec![
        "--set".into(),
        format!("link.{key}=[\"tcp/127.0.0.1:{port}\"]"),
        "--set".into(),
        format!("link.peer_domain=\"{peer}\""),
    ]
}

fn counters(dir: &Path, node: &str) -> Vec<Value> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir.join("nodes")).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name == format!("{node}.json") || name.starts_with(&format!("{node}.")) {
            let v: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            out.push(v);
        }
    }
    out
}

fn counter(stats: &Value, key: &str) -> u64 {
    stats["counters"][key].as_u64().unwrap_or(0)
}

struct TwoHosts {
    robot_dom: String,
    offboard_dom: String,
    port: u16,
}

impl TwoHosts {
    fn new(test: &str) -> Self {
        Self {
            robot_dom: domain(&format!("{test}-robot")),
            offboard_dom: domain(&format!("{test}-offboard")),
            port: free_port(),
        }
    }

    fn offboard(&self, extra: &[&str], out: &Path) -> Running {
        let mut args: Vec<String> = vec![example("offboard.toml")];
        args.extend(link_args(false, self.port, &self.robot_dom));
        args.extend(extra.iter().map(|s| s.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        Running::start(&args, &self.offboard_dom, out)
    }

    fn robot_args(&self, extra: &[&str]) -> Vec<String> {
        let mut args: Vec<String> = vec![example("robot.toml")];
        args.extend(link_args(true, self.port, &self.offboard_dom));
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    }
}

#[test]
fn a_graph_across_two_domains_learns_the_same_trials_as_on_one_host() {
    let tmp = tempfile::tempdir().unwrap();
    let (robot, offboard, one) = (
        tmp.path().join("robot"),
        tmp.path().join("offboard"),
        tmp.path().join("one"),
    );
    let hosts = TwoHosts::new("same");
    let remote = hosts.offboard(&[], &offboard);
    let args = hosts.robot_args(&["--trials", "30", "-q"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = launch(&args, &hosts.robot_dom, &robot);
    assert!(o.status.success(), "{}", stderr(&o));
    // The offboard graph ends with the robot's.
    assert!(remote.wait(Duration::from_secs(60)).success());
    let o = launch(
        &["trailer", "--trials", "30", "-q"],
        &domain("same-one"),
        &one,
    );
    assert!(o.status.success(), "{}", stderr(&o));

    let (r, h) = (summary(&robot), summary(&one));
    assert_eq!(r["trial_outcomes"], h["trial_outcomes"]);
    assert_eq!(r["ticks"], h["ticks"]);
    // Every command was the remote learner's, through this host's supervisor.
    assert_eq!(r["safety_interventions"]["foreign_command"], 0, "{r}");
    assert_eq!(r["safety_interventions"]["stale_command"], 0, "{r}");
    let ticks = r["ticks"].as_u64().unwrap();
    let link = &counters(&robot, "link")[0];
    assert_eq!(counter(link, "imported.learner/command"), ticks, "{link}");
    assert_eq!(counter(link, "exported.trailer/state"), ticks, "{link}");
    // The offboard graph counts the robot's ticks as its own.
    assert_eq!(summary(&offboard)["ticks"].as_u64(), Some(ticks));
    // The robot's recording holds the remote learner's commands, every tick.
    let rec = read_mcap(&robot.join("recording.mcap"), true);
    assert_eq!(rec["/learner/command"].len() as u64, ticks);
}

/// Waits, up to a minute, for a line containing `needle` in the log file `path`.
fn wait_for_line(path: &Path, needle: &str) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while !std::fs::read_to_string(path).is_ok_and(|t| t.contains(needle)) {
        assert!(
            Instant::now() < deadline,
            "no {needle:?} in {}",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A fake peer: a Zenoh session of the test's own, connected to the robot's link.
fn fake_peer(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    zenoh::open(c).wait().unwrap()
}

#[test]
fn an_import_of_another_type_is_refused_naming_the_topic_and_both_types() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("robot");
    let hosts = TwoHosts::new("mismatch");
    let args = hosts.robot_args(&["--mode", "realtime", "--rate", "100", "--duration", "3"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut run = Running::start(&args, &hosts.robot_dom, &out);
    wait_for_line(&out.join("logs/link.log"), "zenoh session open");
    // Another host's learner/command that is an e-stop, of the e-stop's size.
    let peer = fake_peer(hosts.port);
    let key = topic_key(&hosts.offboard_dom, "learner/command");
    let publisher = peer.declare_publisher(key).wait().unwrap();
    let ty = EStop::message_type();
    let payload = vec![0u8; ty.size];
    let mut sent = 0u64;
    while run.child.try_wait().unwrap().is_none() {
        let a = Attachment::of(ty, ty.layout_hash(), sent, 0);
        publisher
            .put(payload.clone())
            .attachment(a.encode())
            .wait()
            .unwrap();
        sent += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(run.wait(Duration::from_secs(30)).success());
    let link = &counters(&out, "link")[0];
    assert!(
        counter(link, "refused.learner/command") > 0,
        "{link} ({sent} sent)"
    );
    assert_eq!(counter(link, "imported.learner/command"), 0, "{link}");
    // None reached the supervisor.
    let s = summary(&out);
    let sup = common::node(&s, "supervisor");
    let got = sup["received"]["learner/command"]["received"].as_u64();
    assert_eq!(got.unwrap_or(0), 0, "{sup}");
    let log = std::fs::read_to_string(out.join("logs/link.log")).unwrap();
    let line = log
        .lines()
        .find(|l| l.contains("refused"))
        .unwrap_or_default();
    for part in ["learner/command", "reflex::EStop", "reflex::TrailerCommand"] {
        assert!(line.contains(part), "{part} not in {line:?}");
    }
}

/// The monotonic clock samples are stamped with, ns.
fn monotonic_ns() -> u64 {
    let t = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).unwrap();
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

#[test]
fn a_killed_link_gives_safe_commands_within_the_stale_timeout_then_recovers() {
    let tmp = tempfile::tempdir().unwrap();
    let (robot, offboard) = (tmp.path().join("robot"), tmp.path().join("offboard"));
    let hosts = TwoHosts::new("kill");
    let realtime = ["--mode", "realtime", "--rate", "100"];
    let remote = hosts.offboard(&realtime, &offboard);
    let args = hosts.robot_args(&[&realtime[..], &["--duration", "8"]].concat());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut run = Running::start(&args, &hosts.robot_dom, &robot);
    // The first progress line comes after 2 s of running.
    run.wait_for("reflex: trials", Duration::from_secs(60));
    let link = run.node_pid("link");
    let killed_at = monotonic_ns();
    common::kill(link, nix::sys::signal::Signal::SIGKILL);
    assert!(run.wait(Duration::from_secs(60)).success());
    assert!(remote.wait(Duration::from_secs(60)).success());

    let rec = read_mcap(&robot.join("recording.mcap"), true);
    let stale: Vec<u64> = rec["/safety/events"]
        .iter()
        .filter(|d| {
            d.get::<SafetyEvent>()
                .is_some_and(|e| e.rule == SafetyRule::StaleCommand as u32)
        })
        .map(|d| d.header().timestamp_ns)
        .filter(|t| *t >= killed_at)
        .collect();
    assert!(
        !stale.is_empty(),
        "no safe command after the link was killed"
    );
    let after_ms = (stale[0] - killed_at) as f64 / 1e6;
    eprintln!("first safe command {after_ms:.1} ms after the kill");
    // One tick (10 ms) plus the command timeout (half a tick), with room for a loaded
    // machine.
    assert!(after_ms < 200.0, "{after_ms} ms");
    // The launcher restarted the link, and the remote learner's commands came back
    // through it: the restarted link names itself, incarnation 1, in their headers.
    let resumed = rec["/learner/command"]
        .iter()
        .filter(|d| d.header().incarnation == 1 && d.header().timestamp_ns > killed_at)
        .count();
    assert!(resumed > 10, "{resumed} commands after the restart");
    let s = summary(&robot);
    assert_eq!(common::node(&s, "link")["restarts"], 1, "{s}");
}

#[test]
fn an_unreachable_peer_fails_a_lockstep_start_naming_the_key_and_endpoints() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("robot");
    let hosts = TwoHosts::new("alone");
    let args = hosts.robot_args(&["--set", "link.peer_timeout_s=1", "-q"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let started = Instant::now();
    let e = common::failed(&launch(&args, &hosts.robot_dom, &out));
    assert!(e.contains("no host took"), "{e}");
    assert!(e.contains(&format!("tcp/127.0.0.1:{}", hosts.port)), "{e}");
    assert!(e.contains("trailer/state"), "{e}");
    assert!(started.elapsed() < Duration::from_secs(60));
}

#[test]
fn bad_endpoints_and_unguarded_safety_imports_are_refused_before_anything_starts() {
    let robot = example("robot.toml");
    let e = common::refused(common::reflex().args([
        "launch",
        &robot,
        "--set",
        "link.listen=[\"udp/0.0.0.0:7447\"]",
    ]));
    assert!(
        e.contains("listen[0]") && e.contains("udp/0.0.0.0:7447"),
        "{e}"
    );
    let e = common::refused(
        common::reflex()
            .args(["launch", &robot])
            .args(["--set", "link.import=[{ topic = \"actuator/command\" }]"]),
    );
    assert!(
        e.contains("actuator/command") && e.contains("safety_override"),
        "{e}"
    );
}

#[test]
fn topic_list_shows_which_topics_cross_to_the_other_host() {
    let tmp = tempfile::tempdir().unwrap();
    let (robot, offboard) = (tmp.path().join("robot"), tmp.path().join("offboard"));
    let hosts = TwoHosts::new("list");
    let remote = hosts.offboard(&[], &offboard);
    let args = hosts.robot_args(&["--trials", "100000"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut run = Running::start(&args, &hosts.robot_dom, &robot);
    run.wait_for("reflex: trials", Duration::from_secs(60));
    let o = common::reflex()
        .args(["topic", "list", "--json", "--domain", &hosts.robot_dom])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let rows: Value = serde_json::from_slice(&o.stdout).unwrap();
    let link = |topic: &str| {
        rows.as_array()
            .unwrap()
            .iter()
            .find(|r| r["name"] == topic)
            .map(|r| r["link"].as_str().unwrap_or_default().to_string())
    };
    assert_eq!(link("trailer/state").as_deref(), Some("export"), "{rows}");
    assert_eq!(link("learner/command").as_deref(), Some("import"), "{rows}");
    assert_eq!(link("actuator/command").as_deref(), Some(""), "{rows}");
    run.stop(Duration::from_secs(60));
    assert!(remote.wait(Duration::from_secs(60)).success());
}

#[test]
fn check_warns_about_a_safety_topic_imported_with_an_override() {
    let tmp = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(example("robot.toml")).unwrap().replace(
        r#"import = [{ topic = "learner/command" }]"#,
        r#"import = [{ topic = "learner/command" }, { topic = "safety/estop", safety_override = true }]"#,
    );
    let path = tmp.path().join("graph.toml");
    std::fs::write(&path, text).unwrap();
    let o = common::reflex().arg("check").arg(&path).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("warning: safety/estop is imported from another host"),
        "{out}"
    );
    // Without the override it is refused.
    let plain = std::fs::read_to_string(&path)
        .unwrap()
        .replace(", safety_override = true", "");
    std::fs::write(&path, plain).unwrap();
    let e = common::refused(common::reflex().arg("check").arg(&path));
    assert!(e.contains("safety_override"), "{e}");
}
