//! reflex's recordings, read with the tools users open them in rather than with reflex's
//! own decoder: the official MCAP reader with its ROS 2 support (`mcap` +
//! `mcap-ros2-support`, whose parser is ROS 2's own `rosidl_adapter`), and the Rerun CLI of
//! the pinned minor version (`rerun mcap convert`).
//!
//! Both are installed by the test's own set-up (`python/requirements-tools.txt`), into a
//! virtual environment under the target directory.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

use common::{launch, official_report, read_mcap, rerun_cli, rrd_entities, stderr};

/// Equal as JSON, with floats compared to f32 precision (Python decodes float32 fields
/// to doubles, serde_json prints the f32's shortest form) and NaN/inf as the reader's strings.
fn assert_json_eq(path: &str, got: &Value, want: &Value) {
    match (got, want) {
        (Value::Object(g), Value::Object(w)) => {
            let (gk, wk): (Vec<_>, Vec<_>) = (g.keys().collect(), w.keys().collect());
            assert_eq!(gk, wk, "{path}: fields");
            for (k, wv) in w {
                assert_json_eq(&format!("{path}.{k}"), &g[k], wv);
            }
        }
        (Value::Array(g), Value::Array(w)) if w.first().is_some_and(Value::is_array) => {
            // ROS 2 has no nested arrays: a fixed `[[f64; N]; M]` is one `float64[N*M]`.
            let flat: Vec<Value> = w
                .iter()
                .flat_map(|r| r.as_array().unwrap().clone())
                .collect();
            assert_json_eq(path, got, &Value::Array(flat));
        }
        (Value::Array(g), Value::Array(w)) => {
            assert_eq!(g.len(), w.len(), "{path}: length");
            for (i, (gv, wv)) in g.iter().zip(w).enumerate() {
                assert_json_eq(&format!("{path}[{i}]"), gv, wv);
            }
        }
        (Value::Number(g), Value::Number(w)) => {
            let (g, w) = (g.as_f64().unwrap(), w.as_f64().unwrap());
            assert!(
                g == w || (g - w).abs() <= 1e-6 * w.abs().max(1e-30),
                "{path}: {g} against {w}"
            );
        }
        (Value::String(g), Value::Null) => {
            // serde_json writes NaN and infinities as null.
            assert!(["NaN", "inf", "-inf"].contains(&g.as_str()), "{path}: {g}");
        }
        _ => assert_eq!(got, want, "{path}"),
    }
}

#[test]
fn every_schema_and_message_reflex_writes_reads_with_the_official_ros2_parser() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("every.mcap");
    let expected = reflex_recordings::ros::write_every_message_kind(
        &path,
        &reflex::builtin_registry().catalogue(),
        &reflex_turtlebot::ros::derived_channels,
    )
    .unwrap();
    let report = official_report(&path, &[]);
    let channels = report["channels"].as_object().unwrap();
    let ours: Vec<&String> = channels
        .iter()
        .filter(|(_, c)| c["schema"].as_str().unwrap().starts_with("reflex_msgs/"))
        .map(|(t, _)| t)
        .collect();
    assert_eq!(ours, expected.keys().collect::<Vec<_>>());
    for (topic, want) in &expected {
        let c = &channels[topic];
        assert_eq!(c["count"], 1, "{topic}: {c}");
        assert_json_eq(topic, &c["first"], want);
    }
    // The standard-type copies of a TurtleBot3 state, as ROS 2 tools see them.
    let scan = &channels["/turtlebot/scan"]["first"];
    assert_eq!(scan["ranges"].as_array().unwrap().len(), 2, "{scan}");
    assert_eq!(scan["header"]["frame_id"], "base_scan");
    let odom = &channels["/turtlebot/odom"]["first"];
    let turtle = &channels["/turtlebot/state"]["first"];
    assert_eq!(
        odom["pose"]["pose"]["position"]["x"], turtle["pose"]["x"],
        "{odom}"
    );
    assert_eq!(
        odom["twist"]["twist"]["angular"]["z"], turtle["angular_velocity"],
        "{odom}"
    );
    // The approved TurtleBot3 command as the base's `cmd_vel`.
    let twist = &channels["/turtlebot/cmd_vel"];
    assert_eq!(twist["schema"], "geometry_msgs/msg/Twist", "{twist}");
    let approved = &channels["/actuator/command/TurtleCommand"]["first"];
    assert_eq!(
        twist["first"]["angular"]["z"], approved["angular_velocity"],
        "{twist}"
    );
    assert_eq!(
        twist["first"]["linear"]["x"], approved["linear_velocity"],
        "{twist}"
    );
    // The header is a nested message: no field of a body can clash with it.
    let command = &channels["/learner/command"]["first"];
    assert!(command["header"]["incarnation"].is_u64(), "{command}");
    assert!(command["header"]["stamp"]["sec"].is_u64(), "{command}");
    assert!(command.get("incarnation").is_none(), "{command}");
}

/// Runs `graph` briefly in its own domain into `dir/<graph>`; extra arguments after it.
fn run(graph: &str, extra: &[&str], dir: &Path) -> PathBuf {
    let out = dir.join(graph);
    let subdir = dir.file_name().unwrap_or_default().to_string_lossy();
    let dom = common::domain(&format!("official-{subdir}-{graph}"));
    let mut args = vec![graph, "-q"];
    args.extend_from_slice(extra);
    let o = launch(&args, &dom, &out);
    assert!(o.status.success(), "{graph}: {}", stderr(&o));
    out
}

#[test]
fn every_built_in_graph_records_what_ros2_tools_and_the_rerun_viewer_read() {
    let tmp = tempfile::tempdir().unwrap();
    let mut runs: Vec<(String, PathBuf)> = Vec::new();
    let trailer = run("trailer", &["--trials", "5"], tmp.path());
    let replay_from = format!("replay.recording={}", trailer.display());
    runs.push(("trailer".into(), trailer));
    runs.push((
        "trailer-replay".into(),
        run("trailer-replay", &["--set", &replay_from], tmp.path()),
    ));
    runs.push(("nav".into(), run("nav", &["--trials", "3"], tmp.path())));
    for stage in 1..=4 {
        let g = format!("turtlebot-stage{stage}");
        runs.push((g.clone(), run(&g, &["--trials", "2"], tmp.path())));
    }
    // Every built-in graph is covered.
    let listed = common::reflex().arg("graphs").output().unwrap();
    let mut listed: Vec<String> = String::from_utf8_lossy(&listed.stdout)
        .lines()
        .map(str::to_string)
        .collect();
    listed.sort();
    let mut ran: Vec<String> = runs.iter().map(|(g, _)| g.clone()).collect();
    ran.sort();
    assert_eq!(ran, listed);
    // The recorder's other chunk compression, as the readers see it.
    let lz4 = ["--trials", "5", "--set", "recorder.mcap_compression=lz4"];
    runs.push((
        "trailer, lz4".into(),
        run("trailer", &lz4, &tmp.path().join("lz4")),
    ));

    for (graph, out) in &runs {
        let mcap = out.join("recording.mcap");
        let report = official_report(&mcap, &[]);
        let compression = if graph.ends_with("lz4") {
            "lz4"
        } else {
            "zstd"
        };
        assert_eq!(
            report["chunk_compressions"],
            serde_json::json!([compression]),
            "{graph}"
        );
        // The official reader decodes every message reflex's own reader finds.
        let ours: BTreeMap<String, usize> = read_mcap(&mcap, true)
            .into_iter()
            .map(|(t, v)| (t, v.len()))
            .collect();
        let theirs: BTreeMap<String, usize> = report["channels"]
            .as_object()
            .unwrap()
            .iter()
            .filter(|(_, c)| c["schema"].as_str().unwrap().starts_with("reflex_msgs/"))
            .map(|(t, c)| (t.clone(), c["count"].as_u64().unwrap() as usize))
            .collect();
        assert_eq!(theirs, ours, "{graph}");
        assert!(!ours.is_empty(), "{graph}: nothing recorded");

        // The pinned Rerun CLI imports the whole file, every stream an entity.
        let rrd = out.join("converted.rrd");
        let o = Command::new(rerun_cli())
            .args(["mcap", "convert"])
            .arg(&mcap)
            .arg("-o")
            .arg(&rrd)
            .env("RERUN_TELEMETRY_ENABLED", "false")
            .output()
            .unwrap();
        assert!(o.status.success(), "{graph}: {}", stderr(&o));
        let entities = rrd_entities(&rrd);
        for topic in report["channels"].as_object().unwrap().keys() {
            assert!(
                entities.get(topic).is_some_and(|rows| *rows > 0),
                "{graph}: rerun mcap convert has no rows for {topic}; entities {:?}",
                entities.keys().collect::<Vec<_>>()
            );
        }

        // The recorder's own .rrd (written without the footer, so that a long run's
        // recorder does not grow) loads in the pinned CLI, and `rerun rrd optimize`, as
        // docs/recordings.md says, makes one with a manifest that `rerun rrd verify` passes.
        let rerun = |args: &[&str]| {
            let o = Command::new(rerun_cli())
                .args(args)
                .env("RERUN_TELEMETRY_ENABLED", "false")
                .output()
                .unwrap();
            assert!(
                o.status.success(),
                "{graph}: rerun {args:?}: {}",
                stderr(&o)
            );
        };
        let own = out.join("recording.rrd");
        let optimized = out.join("optimized.rrd");
        rerun(&["rrd", "stats", own.to_str().unwrap()]);
        rerun(&[
            "rrd",
            "optimize",
            own.to_str().unwrap(),
            "-o",
            optimized.to_str().unwrap(),
        ]);
        rerun(&["rrd", "verify", optimized.to_str().unwrap()]);
    }
}
