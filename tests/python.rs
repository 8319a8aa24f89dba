//! The Python side: `python/reflex_types` matches the Rust sample types byte for byte, and a
//! Python process with the official `iceoryx2` package receives a running graph's samples.
//!
//! The `iceoryx2` package is installed by this test's own set-up, into a virtual
//! environment under the target directory (`python/requirements.txt`, pinned to the Rust
//! side's version), once per target directory.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use reflex_runtime::samples::*;
use reflex_trailer::TrailerCommand;
use serde_json::Value;

use common::{Running, domain};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `{type_name, size, align, fields: [[name, offset]]}` of every message type and every
/// struct it nests, as the Rust declarations have them (offsets are the derive's
/// `offset_of!`), keyed by type name; Python's `reflex_types.layout()` writes the same.
fn rust_layouts() -> std::collections::BTreeMap<String, Value> {
    let mut out = std::collections::BTreeMap::new();
    let catalogue = reflex::builtin_registry().catalogue();
    for t in reflex_runtime::catalogue::message_types(&catalogue) {
        for ty in t.nested().into_iter().chain([t]) {
            let fields: Vec<Value> = ty
                .fields
                .iter()
                .map(|f| serde_json::json!([f.name, f.offset]))
                .collect();
            out.insert(
                ty.type_name.clone(),
                serde_json::json!({"type_name": ty.type_name, "size": ty.size, "align": ty.align, "fields": fields}),
            );
        }
    }
    out
}

/// Every topic of one type and the Rust type name of its samples (the actuation path's
/// topics carry each world's command type, so Python names the type itself).
fn rust_topics() -> Vec<(String, String)> {
    let catalogue = reflex::builtin_registry().catalogue();
    let once = |name: &str| catalogue.iter().filter(|e| e.spec.name == name).count() == 1;
    let topics: Vec<(String, String)> = catalogue
        .iter()
        .filter(|e| once(e.spec.name))
        .map(|e| (e.spec.name.to_string(), e.message.type_name.clone()))
        .collect();
    assert!(!topics.iter().any(|(n, _)| n == "learner/command"));
    assert_eq!(
        catalogue
            .iter()
            .filter(|e| e.spec.name == "learner/command")
            .count(),
        3,
        "one command type per world"
    );
    topics
}

fn python(exe: &Path, code: &str) -> Value {
    let o = Command::new(exe)
        .env("PYTHONPATH", repo().join("python"))
        .args(["-c", code])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", exe.display()));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn python_types_match_the_rust_layouts_field_for_field() {
    // Plain ctypes: no package needed.
    let py = python(
        Path::new("python3"),
        "import json, reflex_types as rt; print(json.dumps({'layout': rt.layout(), 'topics': {k: v.type_name() for k, v in rt.TOPICS.items()}}))",
    );
    let rust = rust_layouts();
    let python_layouts: std::collections::BTreeMap<String, Value> = py["layout"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| (l["type_name"].as_str().unwrap().to_string(), l.clone()))
        .collect();
    assert_eq!(
        python_layouts.keys().collect::<Vec<_>>(),
        rust.keys().collect::<Vec<_>>()
    );
    for (name, r) in &rust {
        let p = &python_layouts[name];
        assert_eq!(p, r, "python {p}\nrust   {r}");
    }
    let mut topics: Vec<(String, String)> = py["topics"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_string()))
        .collect();
    let mut want = rust_topics();
    topics.sort();
    want.sort();
    assert_eq!(topics, want);
}

#[test]
fn the_committed_python_types_are_what_reflex_types_generates() {
    let o = common::reflex()
        .args(["types", "--python"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let committed =
        std::fs::read_to_string(repo().join("python/reflex_types/messages.py")).unwrap();
    assert!(
        String::from_utf8_lossy(&o.stdout) == committed,
        "python/reflex_types/messages.py is out of date: regenerate it with\n  reflex types --python --out python/reflex_types/messages.py"
    );
}

/// A Python with the pinned `iceoryx2` package, installed on first use.
fn python_with_iceoryx2() -> &'static Path {
    static VENV: OnceLock<PathBuf> = OnceLock::new();
    VENV.get_or_init(|| common::python_venv("requirements.txt"))
}

#[test]
fn a_python_process_receives_live_samples_from_a_running_graph() {
    let py = python_with_iceoryx2();
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("py");
    let out = tmp.path().join("run");
    let mut run = Running::start(
        &[
            "trailer",
            "--mode",
            "realtime",
            "--rate",
            "200",
            "--duration",
            "60",
            "--no-record",
        ],
        &dom,
        &out,
    );
    run.wait_for("reflex: trials", Duration::from_secs(30));
    let o = Command::new(py)
        .arg(repo().join("python/examples/echo.py"))
        .args([
            "--domain",
            &dom,
            "--topic",
            "trailer/state",
            "--count",
            "50",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let states: Vec<Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(states.len(), 50);
    let mut last_tick = None;
    for s in &states {
        let h = &s["header"];
        let tick = h["tick"].as_u64().unwrap();
        // Live, in order, from the simulation node (index 0), sequence = tick for it.
        assert!(last_tick.is_none_or(|t| tick > t), "{s}");
        last_tick = Some(tick);
        assert_eq!(h["source_node"], 0);
        assert_eq!(h["sequence"], h["tick"]);
        assert!(h["timestamp_ns"].as_u64().unwrap() > 0);
        assert_eq!(s["trailer_count"], 1);
        assert!(s["trial"].as_u64().unwrap() >= 1);
        let hitch = s["hitch_angles"][0].as_f64().unwrap();
        assert!(hitch.abs() < std::f64::consts::PI, "{s}");
        assert_eq!(s["hitch_angles"][1], 0.0);
        // The goal is at the origin; the cab somewhere in the 6-ft arena.
        assert_eq!(s["goal"], serde_json::json!([0.0, 0.0]));
        assert!(s["cab"]["x"].as_f64().unwrap().abs() < 10.0);
    }
    run.stop(Duration::from_secs(30));

    // With nothing running, the example says so and exits 2 instead of waiting.
    let o = Command::new(py)
        .arg(repo().join("python/examples/echo.py"))
        .args(["--domain", &domain("py-none"), "--count", "1"])
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    // iceoryx2's own service listing names reflex's services as documented.
    let dom = domain("py-list");
    let mut run = Running::start(
        &[
            "trailer",
            "--mode",
            "realtime",
            "--rate",
            "100",
            "--duration",
            "60",
            "--no-record",
        ],
        &dom,
        &out.with_file_name("list"),
    );
    run.wait_for("reflex: trials", Duration::from_secs(30));
    let listed = python(
        py,
        &format!(
            "import json, os, iceoryx2 as i, reflex_types as rt\n\
             cfg = i.config.from_file(i.FilePath.new(os.path.abspath(rt.config_path())))\n\
             print(json.dumps(sorted({{s.name().to_string() for s in i.Service.list(cfg, i.ServiceType.Ipc) if s.name().to_string().startswith('reflex/{dom}/')}})))"
        ),
    );
    for t in [
        "trailer/state",
        "learner/command",
        "actuator/command",
        "graph/status",
        "graph/ps",
    ] {
        let want = format!("reflex/{dom}/{t}");
        assert!(
            listed.as_array().unwrap().iter().any(|n| n == &want),
            "{want} not in {listed}"
        );
    }
    run.stop(Duration::from_secs(30));
}

#[test]
fn a_python_learner_is_hot_swapped_in_with_exec_and_the_supervisor_follows_it() {
    let py = python_with_iceoryx2();
    let tmp = tempfile::tempdir().unwrap();
    let dom = domain("pyswap");
    let out = tmp.path().join("run");
    let mut run = Running::start(&common::realtime("trailer", "100", "12"), &dom, &out);
    run.wait_for("reflex: trials", Duration::from_secs(30));
    let o = common::reflex()
        .args([
            "swap",
            "learner",
            "--domain",
            &dom,
            "--no-checkpoint",
            "--exec",
        ])
        .arg(py)
        .arg(repo().join("python/examples/learner.py"))
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{text}");
    assert!(text.contains("swapped: incarnation 0 -> 1"), "{text}");
    assert!(run.wait(Duration::from_secs(60)).success());

    let s = common::summary(&out);
    assert_eq!(s["swaps"][0]["outcome"], "swapped", "{s}");
    assert_eq!(s["end_reason"], "completed");
    // After the switch, every approved command is the Python learner's proposal for that
    // tick (the policy stays inside the supervisor's limits).
    let rec = common::read_mcap(&out.join("recording.mcap"), true);
    let python_commands: std::collections::BTreeMap<u64, f64> = rec["/learner/command"]
        .iter()
        .filter_map(|m| m.get::<TrailerCommand>())
        .filter(|c| c.header.incarnation == 1)
        .map(|c| (c.header.tick, c.steering_angle))
        .collect();
    let intervened: std::collections::BTreeSet<u64> = rec
        .get("/safety/events")
        .into_iter()
        .flatten()
        .filter_map(|m| m.get::<SafetyEvent>())
        .map(|e| e.header.tick)
        .collect();
    assert!(python_commands.len() > 200, "{}", python_commands.len());
    let switch = s["swaps"][0]["message"]
        .as_str()
        .unwrap()
        .split("from tick ")
        .nth(1)
        .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse::<u64>().ok())
        .unwrap();
    let mut followed = 0;
    for m in &rec["/actuator/command"] {
        let Some(c) = m.get::<TrailerCommand>() else {
            continue;
        };
        if c.header.tick >= switch && !intervened.contains(&c.header.tick) {
            assert_eq!(
                Some(&c.steering_angle),
                python_commands.get(&c.header.tick),
                "tick {}",
                c.header.tick
            );
            followed += 1;
        }
    }
    assert!(followed > 200, "{followed}");
    let log = std::fs::read_to_string(out.join("logs/learner.1.log")).unwrap();
    assert!(log.contains("learner.py: ready after 10 states"), "{log}");
}
