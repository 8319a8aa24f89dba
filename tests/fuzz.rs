//! Fuzz targets for everything a user hands reflex: graph files and `--set` assignments,
//! learner checkpoints, MCAP recordings given to `reflex replay`, and samples of the
//! right size with insane content on every topic a role reads (`fuzz/samples.rs`). Inputs are generated
//! and shrunk by proptest; a failure's seed is kept in `proptest-regressions/fuzz.txt`
//! and replayed first by every run (the regression corpus).
//!
//! The suite runs each target for proptest's 256 cases (`PROPTEST_CASES` changes that).
//! For a long run, each target as many times over as fits in a time budget:
//! `REFLEX_FUZZ_SECONDS=600 cargo test --release --test fuzz -- <target> --test-threads=1`
//! (docs/testing.md).

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use proptest::prelude::*;
use rand::SeedableRng;
use serde_json::Value;

use reflex_learners::dqn::{DqnAgent, DqnConfig, DqnState};
use reflex_learners::hougen::{HougenConfig, HougenLearner, HougenVariant, TrailerLearner};
use reflex_learners::task::TabularTask;
use reflex_learners::td_lambda::{TdControlConfig, TdControlLearner, TdControlState};
use reflex_runtime::checkpoint::{self, Checkpointable};
use reflex_runtime::graph::{self, Overrides, ParamOverride};
use reflex_runtime::samples::TrialOutcome;

const LABEL: &str = "fuzzed.toml";

/// Runs `property` over `strategy`'s inputs: proptest's cases once, or, with
/// `REFLEX_FUZZ_SECONDS` set, round after round until that much time has passed. The
/// seeds of failures are kept in `tests/fuzz.proptest-regressions` and replayed first.
fn run_target<S: Strategy>(
    name: &str,
    strategy: S,
    property: impl Fn(S::Value) -> Result<(), TestCaseError>,
) {
    use proptest::test_runner::{FileFailurePersistence, TestRunner};
    let budget: Option<f64> = std::env::var("REFLEX_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok());
    let config = ProptestConfig {
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fuzz.proptest-regressions"
        )))),
        source_file: Some(file!()),
        ..ProptestConfig::default()
    };
    let started = std::time::Instant::now();
    let mut cases = 0u64;
    loop {
        let mut runner = TestRunner::new(config.clone());
        if let Err(e) = runner.run(&strategy, &property) {
            panic!("fuzz target {name}: {e}");
        }
        cases += u64::from(config.cases);
        if budget.is_none_or(|b| started.elapsed().as_secs_f64() >= b) {
            break;
        }
    }
    if budget.is_some() {
        eprintln!(
            "fuzz {name}: {cases} cases in {:.0} s, no failure",
            started.elapsed().as_secs_f64()
        );
    }
}

/// `proptest!`'s syntax, run by [`run_target`].
macro_rules! fuzz {
    ($(#[test] fn $name:ident($($arg:pat in $strategy:expr),+ $(,)?) $body:block)*) => {$(
        #[test]
        fn $name() {
            run_target(stringify!($name), ($($strategy,)+), |($($arg,)+)| {
                $body
                Ok(())
            });
        }
    )*};
}

fn registry() -> &'static reflex::Registry {
    static R: OnceLock<reflex::Registry> = OnceLock::new();
    R.get_or_init(reflex::builtin_registry)
}

/// Parses `text` as a graph file with `overrides`; a panic fails the case, an error must
/// say where (the file, or the `--set` it came from).
fn parse_located(text: &str, overrides: &Overrides) -> Result<(), TestCaseError> {
    let parsed = std::panic::catch_unwind(|| {
        graph::parse(LABEL, text, overrides, registry().roles(), &[0, 1]).map(|_| ())
    });
    match parsed {
        Err(_) => Err(TestCaseError::fail("graph::parse panicked")),
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => {
            let msg = e.to_string();
            let located = msg.contains(LABEL) || msg.contains("--set");
            prop_assert!(located, "an error that says not where: {msg}");
            Ok(())
        }
    }
}

/// A built-in graph's text with up to 8 byte-level edits: deletions, insertions and
/// replacements, with bytes that matter to TOML among them.
fn mutated_graph() -> impl Strategy<Value = String> {
    let graphs: Vec<&'static str> = registry().graphs().iter().map(|(_, t)| *t).collect();
    let edit = (
        any::<prop::sample::Index>(),
        0u8..3,
        prop::sample::select(b"=[]{}\"'#.,\n 0123456789-+eEinfa_xz\\\x00\xff".to_vec()),
    );
    (
        prop::sample::select(graphs),
        prop::collection::vec(edit, 1..8),
    )
        .prop_map(|(text, edits)| {
            let mut bytes = text.as_bytes().to_vec();
            for (at, kind, b) in edits {
                let i = at.index(bytes.len().max(1));
                match kind {
                    0 if !bytes.is_empty() => {
                        bytes.remove(i.min(bytes.len() - 1));
                    }
                    1 => bytes.insert(i.min(bytes.len()), b),
                    _ if !bytes.is_empty() => {
                        let last = bytes.len() - 1;
                        bytes[i.min(last)] = b;
                    }
                    _ => {}
                }
            }
            String::from_utf8_lossy(&bytes).into_owned()
        })
}

/// A value as a user might type it after `=`, sane or not.
fn typed_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        prop::sample::select(vec![
            "nan",
            "inf",
            "-inf",
            "1e400",
            "-0",
            "0",
            "\"\"",
            "true",
            "[]",
            "[1, 2]",
            "{}",
            "{ a = 1 }",
            "\"/dev/zero\"",
            "\"/nonexistent\"",
            "\"learned-cooperative\"",
            "\"dqn\"",
            "18446744073709551616",
            "-1",
            "''",
            "[[1]]",
        ])
        .prop_map(String::from),
        "[ -~]{0,12}",
    ]
}

/// A `--set` assignment: real node and parameter names and odd values, or noise.
fn assignment() -> impl Strategy<Value = String> {
    let node = prop::sample::select(vec![
        "learner",
        "sim",
        "supervisor",
        "bridge",
        "recorder",
        "chaos",
        "nobody",
        "",
        "learner.x",
    ]);
    let key = prop::sample::select(vec![
        "units",
        "variant",
        "checkpoint",
        "max",
        "max_step",
        "alpha",
        "lambda",
        "epsilon",
        "learning",
        "hidden",
        "rate",
        "max.steering_angle",
        "max_step.speed",
        "",
        "x",
    ]);
    prop_oneof![
        4 => (node, key, typed_value()).prop_map(|(n, k, v)| format!("{n}.{k}={v}")),
        1 => "[ -~]{0,24}",
    ]
}

/// A random graph file from the graph-file vocabulary, one `key = value` per line.
fn vocabulary_graph() -> impl Strategy<Value = String> {
    let line = (
        prop::sample::select(vec![
            "name",
            "mode",
            "wait",
            "rate_hz",
            "seed",
            "trials",
            "duration_s",
            "[[nodes]]",
            "role",
            "exec",
            "cpu",
            "priority",
            "restart",
            "params",
            "remap",
            "publishes",
            "args",
            "describe",
            "[topics]",
            "realtime_priority",
        ]),
        typed_value(),
    )
        .prop_map(|(k, v)| {
            if k.starts_with('[') {
                k.to_string()
            } else {
                format!("{k} = {v}")
            }
        });
    prop::collection::vec(line, 0..16).prop_map(|lines| lines.join("\n"))
}

fuzz! {
    #[test]
    fn graph_text_never_panics_and_errors_are_located(text in mutated_graph()) {
        parse_located(&text, &Overrides::default())?;
    }

    #[test]
    fn graph_vocabulary_never_panics_and_errors_are_located(text in vocabulary_graph()) {
        parse_located(&text, &Overrides::default())?;
    }

    #[test]
    fn set_assignments_never_panic_and_errors_are_located(
        set in prop::collection::vec(assignment(), 1..4),
        graph in prop::sample::select(registry().graphs().iter().map(|(_, t)| *t).collect::<Vec<_>>()),
    ) {
        let mut params = Vec::new();
        for s in &set {
            match std::panic::catch_unwind(|| ParamOverride::parse_assignment(s)) {
                Err(_) => return Err(TestCaseError::fail(format!("parse_assignment({s:?}) panicked"))),
                Ok(Ok(p)) => params.push(p),
                // Refused as typed; the message is the CLI's, with the text in it.
                Ok(Err(e)) => prop_assert!(!e.is_empty()),
            }
        }
        parse_located(graph, &Overrides { params, ..Overrides::default() })?;
    }
}

// ---- checkpoints -------------------------------------------------------------------

/// A scratch directory for this test binary.
fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}

/// A unique file name in the scratch directory.
fn scratch_file(stem: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    scratch().join(format!("{stem}-{}.json", N.fetch_add(1, Ordering::Relaxed)))
}

/// DQN dimensions of the TurtleBot3 stage graphs: 24 ranges, heading and distance; 5 actions.
const DQN_INPUTS: usize = 26;
const DQN_ACTIONS: usize = 5;
const NAV_STATES: usize = <reflex_nav::NavState as TabularTask>::STATES;
const NAV_ACTIONS: usize = <reflex_nav::NavState as TabularTask>::ACTIONS;

fn hougen_state() -> HougenLearner {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut l = HougenLearner::new(
        HougenConfig::of(HougenVariant::LearnedCooperative, 8),
        &mut rng,
    );
    for _ in 0..3 {
        for t in 0..20 {
            l.act(&[0.01 * t as f64, -0.02 * t as f64]);
        }
        l.end_trial(TrialOutcome::Failure);
    }
    l
}

fn td_state() -> TdControlState {
    let mut l = TdControlLearner::new(TdControlConfig::default(), NAV_STATES, NAV_ACTIONS, 7);
    l.start_episode(0);
    for i in 0..50 {
        l.step(-1.0, Some((i * 7) % NAV_STATES));
    }
    l.end_episode();
    l.state()
}

fn dqn_state() -> DqnState {
    let config = DqnConfig {
        hidden: vec![16],
        ..DqnConfig::default()
    };
    DqnAgent::new(config, DQN_INPUTS, DQN_ACTIONS, 7)
        .unwrap()
        .state()
}

/// The three learners' real checkpoints, saved once: (kind, file, state as JSON).
fn checkpoints() -> &'static [(&'static str, PathBuf, Value)] {
    static C: OnceLock<Vec<(&'static str, PathBuf, Value)>> = OnceLock::new();
    C.get_or_init(|| {
        fn saved<T: Checkpointable>(
            kind: &'static str,
            state: T,
        ) -> (&'static str, PathBuf, Value) {
            let path = scratch().join(format!("{kind}.json"));
            checkpoint::save(&path, &state).unwrap();
            (kind, path, serde_json::to_value(&state).unwrap())
        }
        vec![
            saved("hougen", hougen_state()),
            saved("td", td_state()),
            saved("dqn", dqn_state()),
        ]
    })
}

/// Loads `path` as learner `kind` the way its node starts from it; a loaded learner is
/// driven for a few steps. Returns the state it loaded (as JSON) or the refusal.
fn load_and_run(kind: &str, path: &Path) -> Result<Value, String> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    match kind {
        "hougen" => {
            let raw: HougenLearner = checkpoint::load(path).map_err(|e| e.to_string())?;
            let mut l = reflex_learners::hougen_node::load_checkpoint(path)?;
            for t in 0..30 {
                let u = l.act(&[rand::Rng::random_range(&mut rng, -1.0..1.0), 0.1 * t as f64]);
                assert!(
                    u.is_finite(),
                    "a non-finite steering action from {}",
                    path.display()
                );
            }
            l.end_trial(TrialOutcome::Success);
            Ok(serde_json::to_value(raw).unwrap())
        }
        "td" => {
            let state = reflex_learners::td_node::load_checkpoint::<reflex_nav::NavState>(path)?;
            let json = serde_json::to_value(&state).unwrap();
            let mut l = TdControlLearner::from_state(state, 1);
            let mut a = l.start_episode(0);
            for _ in 0..30 {
                assert!(a < NAV_ACTIONS, "action {a} of {NAV_ACTIONS}");
                let next = rand::Rng::random_range(&mut rng, 0..NAV_STATES);
                a = l.step(-1.0, Some(next)).unwrap_or(0);
            }
            l.end_episode();
            Ok(json)
        }
        _ => {
            let state: DqnState = checkpoint::load(path).map_err(|e| e.to_string())?;
            let json = serde_json::to_value(&state).unwrap();
            let mut a = DqnAgent::from_state(state, DQN_INPUTS, DQN_ACTIONS, 1)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            let x: Vec<f32> = (0..DQN_INPUTS).map(|i| i as f32 / 10.0).collect();
            for _ in 0..40 {
                let action = a.act(&x);
                assert!(action < DQN_ACTIONS, "action {action}");
                a.observe(&x, action, -1.0, &x, false);
            }
            Ok(json)
        }
    }
}

/// A byte-level change to a file: a cut, a flipped bit, or overwritten bytes.
#[derive(Debug, Clone)]
enum ByteEdit {
    Truncate(prop::sample::Index),
    FlipBit(prop::sample::Index, u8),
    Overwrite(prop::sample::Index, Vec<u8>),
}

fn byte_edit() -> impl Strategy<Value = ByteEdit> {
    prop_oneof![
        any::<prop::sample::Index>().prop_map(ByteEdit::Truncate),
        (any::<prop::sample::Index>(), 0u8..8).prop_map(|(i, b)| ByteEdit::FlipBit(i, b)),
        (
            any::<prop::sample::Index>(),
            prop::collection::vec(any::<u8>(), 1..16)
        )
            .prop_map(|(i, v)| ByteEdit::Overwrite(i, v)),
    ]
}

fn apply(bytes: &mut Vec<u8>, edit: &ByteEdit) {
    if bytes.is_empty() {
        return;
    }
    match edit {
        ByteEdit::Truncate(i) => bytes.truncate(i.index(bytes.len())),
        ByteEdit::FlipBit(i, b) => {
            let i = i.index(bytes.len());
            bytes[i] ^= 1 << b;
        }
        ByteEdit::Overwrite(i, v) => {
            let i = i.index(bytes.len());
            for (j, b) in v.iter().enumerate() {
                if let Some(x) = bytes.get_mut(i + j) {
                    *x = *b;
                }
            }
        }
    }
}

/// A JSON-level change to a learner's state: a number made huge, negative, fractional or
/// zero, an array cut or grown, a value swapped for another type, a field dropped. Saved
/// with a valid CRC: what a writer with another configuration, or a bug, could produce.
#[derive(Debug, Clone)]
enum StateEdit {
    Number(prop::sample::Index, f64),
    Resize(prop::sample::Index, usize),
    Retype(prop::sample::Index),
    Drop(prop::sample::Index),
}

fn state_edit() -> impl Strategy<Value = StateEdit> {
    let number = prop::sample::select(vec![
        0.0,
        -1.0,
        0.5,
        1.0,
        2.0,
        1e9,
        -1e9,
        1e300,
        -1e300,
        4294967296.0,
        3.5,
        1e-300,
    ]);
    prop_oneof![
        (any::<prop::sample::Index>(), number).prop_map(|(i, v)| StateEdit::Number(i, v)),
        (any::<prop::sample::Index>(), 0usize..64).prop_map(|(i, n)| StateEdit::Resize(i, n)),
        any::<prop::sample::Index>().prop_map(StateEdit::Retype),
        any::<prop::sample::Index>().prop_map(StateEdit::Drop),
    ]
}

/// Every node of `v` (pre-order), as JSON pointers.
fn pointers(v: &Value, at: String, out: &mut Vec<String>) {
    out.push(at.clone());
    match v {
        Value::Array(a) => {
            // Long arrays: a few elements stand for the rest.
            for (i, x) in a.iter().enumerate().take(4) {
                pointers(x, format!("{at}/{i}"), out);
            }
        }
        Value::Object(o) => {
            for (k, x) in o {
                pointers(x, format!("{at}/{k}"), out);
            }
        }
        _ => {}
    }
}

fn edit_state(state: &Value, edit: &StateEdit) -> Value {
    let mut v = state.clone();
    let mut all = Vec::new();
    pointers(&v, String::new(), &mut all);
    let pick = |i: &prop::sample::Index| all[i.index(all.len())].clone();
    match edit {
        StateEdit::Number(i, x) => {
            if let Some(n) = v.pointer_mut(&pick(i)).filter(|n| n.is_number()) {
                *n = serde_json::json!(x);
            }
        }
        StateEdit::Resize(i, len) => {
            if let Some(Value::Array(a)) = v.pointer_mut(&pick(i)) {
                let fill = a.first().cloned().unwrap_or(Value::from(0));
                a.resize(*len, fill);
            }
        }
        StateEdit::Retype(i) => {
            if let Some(n) = v.pointer_mut(&pick(i)) {
                *n = match n {
                    Value::Number(_) => Value::from("1"),
                    Value::Array(_) => Value::from(1),
                    _ => Value::Array(Vec::new()),
                };
            }
        }
        StateEdit::Drop(i) => {
            let p = pick(i);
            if let Some((parent, key)) = p.rsplit_once('/') {
                if let Some(Value::Object(o)) = v.pointer_mut(parent) {
                    o.remove(key);
                }
            }
        }
    }
    v
}

/// Saves `state` as a checkpoint of `kind` with a valid envelope and CRC, if it is a state
/// of that type at all.
fn resave(kind: &str, state: Value, path: &Path) -> bool {
    fn as_t<T: Checkpointable>(state: Value, path: &Path) -> bool {
        serde_json::from_value::<T>(state).is_ok_and(|t| checkpoint::save(path, &t).is_ok())
    }
    match kind {
        "hougen" => as_t::<HougenLearner>(state, path),
        "td" => as_t::<TdControlState>(state, path),
        _ => as_t::<DqnState>(state, path),
    }
}

fuzz! {
    #[test]
    fn a_damaged_checkpoint_is_refused_by_name_or_reads_as_written(
        which in 0usize..3,
        edits in prop::collection::vec(byte_edit(), 1..3),
    ) {
        let (kind, original, state) = &checkpoints()[which];
        let mut bytes = std::fs::read(original).unwrap();
        for e in &edits {
            apply(&mut bytes, e);
        }
        let path = scratch_file(kind);
        std::fs::write(&path, &bytes).unwrap();
        match std::panic::catch_unwind(|| load_and_run(kind, &path)) {
            Err(_) => return Err(TestCaseError::fail(format!("{kind}: a panic"))),
            // Only the envelope's free text changed (written_by, trials): same learner.
            Ok(Ok(loaded)) => prop_assert_eq!(&loaded, state, "{}: silently another learner", kind),
            Ok(Err(e)) => prop_assert!(e.contains(path.to_str().unwrap()), "{kind}: {e}"),
        }
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn a_consistent_but_wrong_checkpoint_is_refused_by_name_or_runs(
        which in 0usize..3,
        edits in prop::collection::vec(state_edit(), 1..4),
    ) {
        let (kind, _, state) = &checkpoints()[which];
        let mut v = state.clone();
        for e in &edits {
            v = edit_state(&v, e);
        }
        let path = scratch_file(kind);
        if resave(kind, v, &path) {
            match std::panic::catch_unwind(|| load_and_run(kind, &path)) {
                Err(_) => return Err(TestCaseError::fail(format!("{kind}: a panic"))),
                Ok(Ok(_)) => {}
                Ok(Err(e)) => prop_assert!(e.contains(path.to_str().unwrap()), "{kind}: {e}"),
            }
        }
        let _ = std::fs::remove_file(&path);
    }
}

// ---- MCAP recordings given to `reflex replay` -------------------------------------------

/// A recording's bytes, and its messages as (topic, sample bytes).
type Fixture = (Vec<u8>, Vec<(String, Vec<u8>)>);

/// A real recording of three trailer trials, made once per test binary, and what the
/// replay reader reads from it intact.
fn recording() -> &'static Fixture {
    static R: OnceLock<Fixture> = OnceLock::new();
    R.get_or_init(|| {
        let out = scratch().join("run");
        let o = common::launch(
            &["trailer", "--trials", "3", "-q"],
            &common::domain("fuzz"),
            &out,
        );
        assert!(o.status.success(), "{}", common::stderr(&o));
        let file = out.join("recording.mcap");
        let read = reflex_recordings::replay::read_recording(&file).unwrap();
        assert!(read.truncated.is_none());
        let messages = read
            .messages
            .iter()
            .map(|m| (m.topic.to_string(), m.bytes().to_vec()))
            .collect();
        (std::fs::read(&file).unwrap(), messages)
    })
}

fuzz! {
    #[test]
    fn a_damaged_recording_replays_what_is_readable_and_says_where_it_stopped(
        edits in prop::collection::vec(byte_edit(), 1..3),
    ) {
        let (original, messages) = recording();
        let mut bytes = original.clone();
        for e in &edits {
            apply(&mut bytes, e);
        }
        let path = scratch_file("recording").with_extension("mcap");
        std::fs::write(&path, &bytes).unwrap();
        let read = std::panic::catch_unwind(|| reflex_recordings::replay::read_recording(&path));
        let _ = std::fs::remove_file(&path);
        match read {
            Err(_) => return Err(TestCaseError::fail("read_recording panicked")),
            Ok(Err(e)) => prop_assert!(e.to_string().contains(path.to_str().unwrap()), "{e}"),
            Ok(Ok(r)) => {
                // Nothing made up: every message read is one that was recorded...
                let known: std::collections::BTreeSet<&(String, Vec<u8>)> = messages.iter().collect();
                for m in &r.messages {
                    let key = (m.topic.to_string(), m.bytes().to_vec());
                    prop_assert!(known.contains(&key), "a message not in the recording on {}", m.topic);
                }
                // ...and nothing lost without saying so.
                if r.truncated.is_none() {
                    prop_assert_eq!(r.messages.len(), messages.len());
                }
            }
        }
    }
}

// ---- Samples of the right size with insane content --------------------------------------

#[path = "fuzz/samples.rs"]
mod samples;

fuzz! {
    #[test]
    fn an_insane_trailer_state_or_command_is_refused_or_clamped(
        states in samples::trailer_episode(),
    ) {
        samples::trailer_property(states)?;
    }

    #[test]
    fn an_insane_nav_state_or_command_is_refused_or_clamped(
        states in samples::nav_episode(),
    ) {
        samples::nav_property(states)?;
    }

    #[test]
    fn an_insane_turtlebot_state_or_command_is_refused_or_clamped(
        states in samples::turtle_episode(),
    ) {
        samples::turtle_property(states)?;
    }
}
