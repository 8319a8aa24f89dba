//! Nodes written outside this repository (`examples/imu`, a crate of its own that depends
//! on reflex's crates by path): its message type and node run in a graph beside the
//! built-in ones, both ways in, and its stream is recorded, echoed and read from Python
//! like a built-in one.
//!
//! The example is built here with the same target directory as this suite, so that only
//! its own crate and reflex's path crates compile.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

use serde_json::Value;

use common::{Running, domain, official_report, rrd_entities, stderr, summary};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn example() -> PathBuf {
    repo().join("examples/imu")
}

/// The target directory this test was built in: `CARGO_TARGET_DIR`, else the one holding
/// this executable (`<target>/release/deps/<test>`).
fn target_dir() -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(dir) => PathBuf::from(dir),
        None => {
            let exe = std::env::current_exe().unwrap();
            exe.ancestors().nth(3).unwrap().to_path_buf()
        }
    }
}

/// The example's binary `name`, built (once per test run) by cargo as a user would.
fn example_bin(name: &str) -> PathBuf {
    static BIN_DIR: OnceLock<PathBuf> = OnceLock::new();
    let dir = BIN_DIR.get_or_init(|| {
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let target = target_dir();
        let status = Command::new(cargo)
            .args(["build", "--release", "--manifest-path"])
            .arg(example().join("Cargo.toml"))
            .env("CARGO_TARGET_DIR", &target)
            .stdout(Stdio::null())
            .status()
            .expect("cargo runs");
        assert!(status.success(), "building examples/imu failed");
        target.join("release")
    });
    dir.join(name)
}

/// `examples/imu/graphs/<file>` with its exec path pointing at the built binary.
fn example_graph(file: &str, dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(example().join("graphs").join(file)).unwrap();
    let exe = example_bin("imu-driver");
    let text = text.replace("\"target/release/imu-driver\"", &format!("{:?}", exe));
    let path = dir.join(file);
    std::fs::write(&path, edit(text)).unwrap();
    path
}

/// A realtime run of `graph` by `exe` (the `reflex` CLI or a binary of the user's).
fn start(exe: &Path, graph: &Path, dom: &str, out: &Path) -> Running {
    let mut cmd = Command::new(exe);
    cmd.arg("launch")
        .arg(graph)
        .args(["--mode", "realtime", "--rate", "200", "--duration", "60"]);
    let mut run = Running::spawn(cmd, dom, out);
    run.wait_for("reflex: trials", Duration::from_secs(60));
    run
}

/// Checks readings against the true states they were taken from: yaw rate is the
/// heading's change over one 200 Hz tick plus the 0.01 rad/s bias, speed the cab's.
fn assert_readings_match_states(imu: &[Value], states: &[Value]) {
    let by_tick: std::collections::HashMap<u64, &Value> = states
        .iter()
        .map(|s| (s["header"]["tick"].as_u64().unwrap(), s))
        .collect();
    let mut checked = 0;
    for r in imu {
        let tick = r["header"]["tick"].as_u64().unwrap();
        let (Some(now), Some(before)) = (by_tick.get(&tick), by_tick.get(&(tick - 1))) else {
            continue;
        };
        let turn =
            now["cab"]["heading"].as_f64().unwrap() - before["cab"]["heading"].as_f64().unwrap();
        let turn =
            (turn + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        let want = turn * 200.0 + 0.01;
        let got = r["yaw_rate"].as_f64().unwrap();
        assert!(
            (got - want).abs() < 1e-9,
            "tick {tick}: yaw rate {got}, want {want}"
        );
        let (dx, dy) = (
            now["cab"]["x"].as_f64().unwrap() - before["cab"]["x"].as_f64().unwrap(),
            now["cab"]["y"].as_f64().unwrap() - before["cab"]["y"].as_f64().unwrap(),
        );
        let speed = dx.hypot(dy) * 200.0;
        assert!(
            (r["speed"].as_f64().unwrap() - speed).abs() < 1e-9,
            "tick {tick}: {r}"
        );
        checked += 1;
    }
    assert!(
        checked * 10 >= imu.len() * 9,
        "{checked} of {} readings matched a state",
        imu.len()
    );
}

#[test]
fn an_exec_node_of_its_own_is_checked_remapped_recorded_and_echoed() {
    let tmp = tempfile::tempdir().unwrap();
    // Its params are checked by the executable itself, before anything starts.
    let bad = example_graph("imu-exec.toml", tmp.path(), |t| {
        t.replace("bias = 0.01", "bias = 5.0")
    });
    let e = common::refused(common::reflex().arg("check").arg(&bad));
    assert!(
        e.contains("bias = 5: must be within ±1 rad/s") && e.contains("imu"),
        "{e}"
    );

    let graph = example_graph("imu-exec.toml", tmp.path(), |t| t);
    let dom = domain("ext-exec");
    let out = tmp.path().join("run");
    let run = start(Path::new(env!("CARGO_BIN_EXE_reflex")), &graph, &dom, &out);
    // The `reflex` binary never saw ImuSample; it echoes it from the graph's topic table,
    // under the remapped name.
    let o = common::reflex()
        .args([
            "topic",
            "echo",
            "cab/imu",
            "--json",
            "--count",
            "20",
            "--timeout",
            "20",
        ])
        .args(["--domain", &dom])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let echoed: Vec<Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(echoed.len(), 20);
    for r in &echoed {
        assert!(r["header"]["tick"].as_u64().unwrap() > 0, "{r}");
        assert!(r["yaw_rate"].as_f64().unwrap().is_finite(), "{r}");
    }
    run.stop(Duration::from_secs(60));

    let s = summary(&out);
    let imu = s["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["name"] == "cab/imu")
        .unwrap_or_else(|| panic!("no cab/imu in {s}"));
    assert_eq!(imu["publishers"], serde_json::json!(["imu"]));
    assert!(imu["published"].as_u64().unwrap() > 100, "{imu}");
    assert_eq!(imu["lost"], 0, "{imu}");

    // The official MCAP reader decodes it with the schema derived from the struct.
    let report = official_report(&out.join("recording.mcap"), &["/cab/imu", "/trailer/state"]);
    assert_eq!(report["schemas"]["imu_example_msgs/msg/ImuSample"], "ok");
    let channel = &report["channels"]["/cab/imu"];
    assert_eq!(channel["schema"], "imu_example_msgs/msg/ImuSample");
    assert_eq!(channel["count"], imu["published"], "{imu}");
    assert_readings_match_states(
        channel["messages"].as_array().unwrap(),
        report["channels"]["/trailer/state"]["messages"]
            .as_array()
            .unwrap(),
    );
    // And the .rrd plots it under the topic's path.
    let entities = rrd_entities(&out.join("recording.rrd"));
    assert!(
        entities.keys().any(|e| e.starts_with("/cab/imu")),
        "{entities:?}"
    );
}

#[test]
fn a_binary_of_its_own_runs_its_role_and_python_reads_its_type() {
    // The committed Python module is what the binary generates for the graph.
    let o = Command::new(example_bin("reflex-imu"))
        .args(["types", "--python", "--graph"])
        .arg(example().join("graphs/imu-role.toml"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let committed = std::fs::read_to_string(example().join("python/imu_types.py")).unwrap();
    assert!(
        String::from_utf8_lossy(&o.stdout) == committed,
        "examples/imu/python/imu_types.py is out of date: regenerate it with\n  reflex-imu types --python --graph graphs/imu-role.toml --out python/imu_types.py"
    );

    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("ext-role");
    let out = tmp.path().join("run");
    let graph = example().join("graphs/imu-role.toml");
    let run = start(&example_bin("reflex-imu"), &graph, &dom, &out);
    let py = common::python_venv("requirements.txt");
    let o = Command::new(py)
        .arg(repo().join("python/examples/echo.py"))
        .arg("--types")
        .arg(example().join("python/imu_types.py"))
        .args(["--domain", &dom, "--topic", "imu/sample", "--count", "20"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let read: Vec<Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(read.len(), 20);
    let mut last = 0;
    for r in &read {
        let tick = r["header"]["tick"].as_u64().unwrap();
        assert!(tick > last, "{r}");
        last = tick;
        assert!(r["speed"].as_f64().unwrap() >= 0.0, "{r}");
    }
    run.stop(Duration::from_secs(60));

    let report = official_report(&out.join("recording.mcap"), &[]);
    assert!(
        report["channels"]["/imu/sample"]["count"].as_u64().unwrap() > 100,
        "{report}"
    );
    let s = summary(&out);
    assert_eq!(common::node(&s, "imu")["role"], "imu-driver");
}
