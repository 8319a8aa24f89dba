//! The benchmark suite's quick mode runs end to end, so it cannot rot: real processes,
//! real samples through iceoryx2 and a real socket. It checks the output, not the speed
//! (figures belong in BENCHMARKS.md, measured by the suite itself).

mod common;

use std::sync::Mutex;

use serde_json::Value;

use reflex_benchmarks::dqn_bench;

use common::{reflex, refused, stderr};

/// One benchmark at a time: two side by side would measure each other (the hop
/// benchmark's pinned peer once missed its 10 s deadline beside a full-speed loop).
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

#[test]
fn the_quick_hop_benchmark_measures_every_transport_and_placement() {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("bench");
    let o = reflex()
        .args(["bench", "hop", "--quick", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("hop.json")).unwrap()).unwrap();
    let results = report["results"].as_array().unwrap();
    let placements = if report["cores"].as_u64().unwrap() > 1 {
        2
    } else {
        1
    };
    // 3 sizes × 3 slice transports + 2 typed transports, per placement.
    assert_eq!(results.len(), placements * 11, "{report}");
    for r in results {
        let (p50, p99, max) = (
            r["p50_us"].as_f64().unwrap(),
            r["p99_us"].as_f64().unwrap(),
            r["max_us"].as_f64().unwrap(),
        );
        assert!(p50 > 0.0 && p50 <= p99 && p99 <= max, "{r}");
    }
    for t in [
        "iceoryx2",
        "iceoryx2-spin",
        "uds",
        "iceoryx2-typed",
        "reflex",
    ] {
        assert!(results.iter().any(|r| r["transport"] == t), "{t}");
    }
    let md = std::fs::read_to_string(out.join("hop.md")).unwrap();
    assert!(md.contains("reflex topic API over raw iceoryx2"), "{md}");

    let e = refused(reflex().args(["bench", "nonsense"]));
    assert!(e.contains("unknown benchmark"), "{e}");
}

#[test]
fn the_quick_graph_benchmarks_time_the_trailer_loop_and_the_realtime_path() {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("bench");
    for name in [
        "loop", "realtime", "scaling", "recorder", "swap", "dqn", "net",
    ] {
        let o = reflex()
            .args(["bench", name, "--quick", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{name}: {}", stderr(&o));
    }
    let lp: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("loop.json")).unwrap()).unwrap();
    let results = lp["results"].as_array().unwrap();
    // One core (both waits, with and without the recorder), (spread,) unpinned, in one
    // process.
    assert!(results.len() >= 7, "{lp}");
    for r in results {
        assert!(r["median_steps_per_s"].as_f64().unwrap() > 0.0, "{r}");
    }
    assert!(
        results.iter().any(|r| r["placement"].is_null()),
        "the in-process limit"
    );
    for wait in ["events", "futex", "spin"] {
        assert!(
            results
                .iter()
                .any(|r| r["wait"] == wait && r["placement"] == "one-core"),
            "one core, wait = {wait}: {lp}"
        );
    }
    // Nothing lost, the recorder's runs included; every graph run's processes used CPU,
    // and the recorder's whenever it ran.
    for r in results {
        assert_eq!(r["samples_lost"], 0, "{r}");
        let graph = !r["placement"].is_null();
        assert_eq!(
            r["loop_cpu_us_per_tick"].as_f64().is_some_and(|v| v > 0.0),
            graph,
            "{r}"
        );
        // On one core every tick hands the core from process to process.
        let switches = r["loop_switches_per_tick"].as_f64();
        assert_eq!(switches.is_some(), graph, "{r}");
        if r["placement"] == "one-core" {
            assert!(switches.is_some_and(|v| v >= 1.0), "{r}");
        }
        let recorded = r["recorder"] == true;
        assert_eq!(
            r["recorder_cpu_us_per_message"]
                .as_f64()
                .is_some_and(|v| v > 0.0),
            recorded,
            "{r}"
        );
    }
    let b = &lp["baselines"];
    for key in [
        "iceoryx2_typed_us",
        "iceoryx2_64_us",
        "iceoryx2_spin_64_us",
        "uds_64_us",
    ] {
        assert!(b[key].as_f64().unwrap() > 0.0, "{key}: {b}");
    }
    for (key, processes) in [
        ("handoff_yield", 2),
        ("handoff_futex", 2),
        ("ring_yield", 4),
        ("ring_futex", 4),
        ("ring_yield_reversed", 4),
    ] {
        assert!(b[key]["p50_us"].as_f64().unwrap() > 0.0, "{key}: {b}");
        assert_eq!(b[key]["processes"], processes, "{key}: {b}");
    }
    // The hand-off floors again before each repetition, for per-repetition ratios.
    let floors = lp["floors_per_repetition"].as_array().unwrap();
    assert_eq!(
        floors.len() as u64,
        lp["repetitions"].as_u64().unwrap(),
        "{lp}"
    );
    for f in floors {
        for key in ["handoff_yield_us", "handoff_futex_us"] {
            assert!(f[key].as_f64().unwrap() > 0.0, "{key}: {f}");
        }
    }
    assert_eq!(b["ring_yield_reversed"]["fork_order"], "reversed", "{b}");
    assert_eq!(b["ring_yield"]["fork_order"], "token", "{b}");

    let rt: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("realtime.json")).unwrap()).unwrap();
    let run = &rt[0];
    assert_eq!(run["rate_hz"], 1000.0);
    assert!(run["ticks"].as_u64().unwrap() > 1000, "{run}");
    for key in ["period_jitter", "sensor_to_actuator"] {
        let s = &run[key];
        let (p50, p99) = (s["p50_us"].as_f64().unwrap(), s["p99_us"].as_f64().unwrap());
        assert!(p50 >= 0.0 && p50 <= p99, "{key}: {s}");
    }
    // Sensor to actuator is at least the three hops it takes: never zero.
    assert!(run["sensor_to_actuator"]["p50_us"].as_f64().unwrap() > 0.0);

    // Swap, quick: two hand-over swaps at 100 Hz, both answered.
    let sw: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("swap.json")).unwrap()).unwrap();
    assert_eq!(sw[0]["requested"], 2, "{sw}");
    assert_eq!(
        sw[0]["duration_ms"].as_array().unwrap().len() as u64,
        sw[0]["swapped"].as_u64().unwrap()
    );

    // Recorder, quick: every payload written, and it came back out of zstd whole.
    let rec: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("recorder.json")).unwrap()).unwrap();
    // Four payloads, each with zstd (the recorder's), zstd level 1 and LZ4.
    let rec = rec.as_array().unwrap();
    assert_eq!(rec.len(), 12, "{rec:?}");
    assert_eq!(
        rec.iter().filter(|r| r["recorder_default"] == true).count(),
        4
    );
    for r in rec {
        assert!(r["messages_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert_eq!(r["repetitions"].as_array().unwrap().len(), 3, "{r}");
        let ratio = r["file_ratio"].as_f64().unwrap();
        if r["payload"].as_str().unwrap().contains("smooth") {
            assert!(ratio < 0.9, "a smooth state compresses: {r}");
        } else {
            assert!(ratio > 0.5, "random data does not compress: {r}");
        }
    }

    // Scaling, quick: control and scan payloads to 1 and 2 subscriber processes.
    let sc: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scaling.json")).unwrap()).unwrap();
    let sc = sc.as_array().unwrap();
    assert_eq!(sc.len(), 4, "{sc:?}");
    for r in sc {
        assert!(r["p50_us"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["segment_mib"].as_f64().unwrap() > 0.0, "{r}");
    }

    // DQN, quick: both kernels train, and stage 1 ran through the graph and in-process.
    let dqn: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("dqn.json")).unwrap()).unwrap();
    let kernels = dqn["kernels"].as_array().unwrap();
    assert_eq!(kernels.len(), 2, "{dqn}");
    for k in kernels {
        assert!(k["median_updates_per_s"].as_f64().unwrap() > 0.0, "{k}");
    }
    let training = dqn["training"].as_array().unwrap();
    let run = |how: &str| training.iter().find(|t| t["how"] == how);
    assert_eq!(training.len(), 2, "{dqn}");
    for how in [dqn_bench::GRAPH, dqn_bench::IN_PROCESS] {
        let t = run(how).unwrap_or_else(|| panic!("{how}: {dqn}"));
        assert!(t["median_steps_per_s"].as_f64().unwrap() > 0.0, "{t}");
    }
    assert!(dqn["training_steps"].as_u64().unwrap() > 0);
    assert_eq!(dqn["peak_rss_kib"].as_array().unwrap().len(), 5, "{dqn}");

    // Net, quick: every payload over both transports, and the trailer across the link
    // learned the one-host run's trials.
    let net: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("net.json")).unwrap()).unwrap();
    let hops = net["hops"].as_array().unwrap();
    assert_eq!(hops.len(), 4, "{net}");
    for h in hops {
        for key in ["zenoh_p50_us", "iceoryx2_p50_us"] {
            assert!(h[key].as_f64().unwrap() > 0.0, "{key}: {h}");
        }
    }
    let lockstep = &net["lockstep"];
    assert!(
        lockstep["offboard_median"].as_f64().unwrap() > 0.0,
        "{lockstep}"
    );
    assert_eq!(lockstep["same_outcomes"], true, "{lockstep}");
}

#[test]
fn the_quick_soak_swaps_kills_and_accounts_for_every_message() {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("bench");
    let o = reflex()
        .args(["bench", "soak", "--quick", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("soak.json")).unwrap()).unwrap();
    assert_eq!(r["end_reason"], "completed", "{r}");
    // One minute: swaps at 10, 30 and 50 s, kills at 25 and 45 s, all of them done.
    assert_eq!(r["swaps_requested"], 3, "{r}");
    assert_eq!(r["swaps_completed"], 3, "{r}");
    let kills = r["kills"].as_array().unwrap();
    assert_eq!(kills.len(), 2, "{r}");
    assert_eq!(
        r["restarts"].as_u64().unwrap(),
        2,
        "every kill restarted: {r}"
    );
    // Memory of every process at both ends; the killed ones in a later incarnation.
    let memory = r["memory"].as_array().unwrap();
    for name in [
        "launcher",
        "sim",
        "learner",
        "supervisor",
        "bridge",
        "recorder",
    ] {
        let m = memory
            .iter()
            .find(|m| m["name"] == name)
            .unwrap_or_else(|| panic!("no memory figures for {name}: {r}"));
        assert!(m["start"][1].as_u64().unwrap() > 0 && m["end"][1].as_u64().unwrap() > 0);
    }
    for k in kills {
        let m = memory.iter().find(|m| m["name"] == k["node"]).unwrap();
        assert!(
            m["end"][0].as_u64() > k["incarnation"].as_u64(),
            "{m} after {k}"
        );
    }
    assert!(r["shm_bytes"][0].as_u64().unwrap() > 0);
    // The recording against summary.json: a killed process's counters are its last
    // snapshot (at most a second old), so they may be short by that much per kill.
    let slack = 2 * 1000;
    let counts = r["counts"].as_array().unwrap();
    for topic in [
        "trailer/state",
        "learner/command",
        "actuator/command",
        "actuator/applied",
    ] {
        let c = counts.iter().find(|c| c["topic"] == topic).unwrap();
        let (mcap, published, lost) = (
            c["mcap"].as_u64().unwrap(),
            c["published"].as_u64().unwrap(),
            c["lost"].as_u64().unwrap(),
        );
        assert!(mcap > 10_000, "{c}");
        assert!(
            mcap <= published + slack && mcap + lost + slack >= published,
            "{topic}: {c}"
        );
    }
    let md = std::fs::read_to_string(out.join("soak.md")).unwrap();
    assert!(md.contains("messages in the MCAP"), "{md}");
}
