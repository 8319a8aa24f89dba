//! `--no-pin` and which CPUs a graph may pin to. A binary of its own: its launch runs
//! pinned to CPU 0 with `taskset`, and beside the launches of tests/launch.rs it made
//! their recorders lose whole topics (4 runs in 5 of that binary at 8aa0478; the same
//! binary without it passed). That race between side-by-side launches is not fixed yet.

mod common;

use std::path::Path;

use common::{domain, stderr, summary};

/// The turtlebot graphs pin the learner to CPU 1. On a machine (or an affinity mask) with
/// one CPU that is refused before anything starts, naming the field and `--no-pin`, and
/// `--no-pin` runs the same graph unpinned.
#[test]
fn a_layout_for_more_cpus_than_the_machine_has_is_refused_and_no_pin_runs_it() {
    let tmp = tempfile::tempdir().unwrap();
    let one_cpu = |extra: &[&str], out: &Path| {
        std::process::Command::new("taskset")
            .args(["-c", "0", env!("CARGO_BIN_EXE_reflex"), "launch"])
            .args(["turtlebot-stage1", "--trials", "2", "-q", "--no-record"])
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
        .args([
            "-c",
            "1",
            env!("CARGO_BIN_EXE_reflex"),
            "check",
            "turtlebot-stage1",
        ])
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
