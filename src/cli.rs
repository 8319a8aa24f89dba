//! The `reflex` command line: launch, supervise and inspect process graphs. The same
//! executable is every node process: the launcher re-executes it as `reflex node ...`
//! once per node, so every role of its [`Registry`] runs from one binary.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};

use reflex_runtime::clock::ClockMode;
use reflex_runtime::graph::{self, Overrides, ParamOverride, ParamTarget};
use reflex_runtime::launcher::{self, LaunchOptions};
use reflex_runtime::node::{NodeArgs, NodeContext, usable_cpus};
use reflex_runtime::registry::Registry;
use reflex_runtime::role::{Role, RoleSpec};
use std::sync::OnceLock;

use crate::{eval, topic_cmd, types_cmd};

/// The registry this process runs with, set once by [`main`].
static REGISTRY: OnceLock<Registry> = OnceLock::new();

fn registry() -> &'static Registry {
    REGISTRY
        .get()
        .expect("reflex::main sets the registry first")
}

fn roles() -> &'static [RoleSpec] {
    registry().roles()
}

fn builtin_graphs() -> &'static [(&'static str, &'static str)] {
    registry().graphs()
}

/// The node the launcher adds to every graph unless `--no-record`.
fn recorder_node() -> (String, String) {
    (
        "recorder".into(),
        <reflex_recordings::Recorder as Role>::NAME.into(),
    )
}

/// Roles that hold a learner: swappable roles whose params can freeze them
/// (`learning`). `--learner` targets them and `reflex eval` freezes them.
fn learner_roles() -> Vec<&'static str> {
    let mut out: Vec<&'static str> = roles()
        .iter()
        .filter(|r| r.swappable)
        .filter(|r| {
            (r.params_schema)()
                .get("properties")
                .and_then(|p| p.get("learning"))
                .is_some()
        })
        .map(|r| r.name)
        .collect();
    out.dedup();
    out
}

#[derive(Parser)]
#[command(
    name = "reflex",
    version,
    about = "Zero-copy shared-memory robotics runtime. With no command, runs the built-in `trailer` graph."
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(clap::Args, Clone)]
struct LaunchArgs {
    /// A built-in graph name (see `reflex graphs`) or a path to a graph file.
    #[arg(default_value = "trailer")]
    graph: String,
    /// Clock mode, overriding the graph file.
    #[arg(long)]
    mode: Option<ClockMode>,
    /// How every node waits for samples, `events`, `futex` or `spin`, overriding the graph
    /// file (default: spin in lockstep, events in realtime; docs/graph-file.md).
    #[arg(long)]
    wait: Option<reflex_runtime::wait::WaitStrategy>,
    /// Realtime tick rate in Hz, overriding the graph file.
    #[arg(long)]
    rate: Option<f64>,
    /// Stop after this many trials.
    #[arg(long)]
    trials: Option<u32>,
    /// Stop after this many seconds.
    #[arg(long)]
    duration: Option<f64>,
    /// Seed for every random choice.
    #[arg(long)]
    seed: Option<u64>,
    /// Run directory (default: runs/<graph>-<timestamp>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// iceoryx2 domain, the topic prefix (default: the graph name). Two graphs can run side
    /// by side in different domains.
    #[arg(long)]
    domain: Option<String>,
    /// Learner for the graph's learner nodes: dqn or double-dqn (turtlebot-stage* graphs),
    /// sarsa-lambda or q-lambda (nav graph), or a
    /// Hougen variant (trailer graphs): fixed-individual, fixed-cooperative,
    /// learned-individual or learned-cooperative (the default graph's).
    #[arg(long)]
    learner: Option<String>,
    /// Set a node parameter, `node.key=value` (repeatable), e.g. `--set learner.units=6`.
    #[arg(long = "set", value_name = "NODE.KEY=VALUE")]
    set: Vec<String>,
    /// Do not add the recorder node (no recording.mcap in the run directory).
    #[arg(long)]
    no_record: bool,
    /// Run every node unpinned, whatever the graph file's `cpu` settings say: for a
    /// machine with fewer CPUs than the file's layout (the turtlebot graphs pin to two).
    #[arg(long)]
    no_pin: bool,
    /// Start the Rerun viewer (`rerun` on PATH) and watch the run live, beside the
    /// recording.
    #[arg(long, conflicts_with_all = ["no_record", "rerun_connect"])]
    viewer: bool,
    /// Stream the run live to a Rerun viewer elsewhere, e.g.
    /// `rerun+http://HOST:9876/proxy`, beside the recording.
    #[arg(long, value_name = "URL", conflicts_with = "no_record")]
    rerun_connect: Option<String>,
    /// Print nothing but errors and the final line.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(clap::Args, Clone)]
struct ReplayArgs {
    /// A run directory (its recording.mcap) or an MCAP file.
    target: PathBuf,
    /// iceoryx2 domain to publish into (the consumers' `--domain`).
    #[arg(long)]
    domain: String,
    /// Playback speed relative to the recorded timing.
    #[arg(long, default_value_t = 1.0, conflicts_with = "as_fast_as_possible")]
    speed: f64,
    /// Publish without pacing.
    #[arg(long)]
    as_fast_as_possible: bool,
    /// Only these topics (comma-separated relative names, e.g. trailer/state).
    #[arg(long, value_delimiter = ',')]
    topics: Vec<String>,
    /// Seconds to wait for every replayed topic to have a subscriber.
    #[arg(long, default_value_t = 10.0)]
    wait: f64,
    /// Replay even into a domain where a graph is running; its `graph/*`,
    /// `actuator/command` and `safety/estop` are still never replayed.
    #[arg(long)]
    into_running_graph: bool,
}

#[derive(clap::Args, Clone)]
struct SwapArgs {
    /// The learner node to swap (the default graph's is `learner`).
    node: String,
    /// The running graph's iceoryx2 domain (its `--domain`, by default the graph name).
    #[arg(long, default_value = "trailer")]
    domain: String,
    /// Start the incoming learner as this Hougen variant (needs --no-checkpoint or a
    /// --checkpoint of that variant).
    #[arg(long, conflicts_with = "exec")]
    learner: Option<String>,
    /// Run this executable (and the arguments after it) as the incoming learner; it must
    /// speak the documented topics.
    #[arg(long, num_args = 1.., allow_hyphen_values = true, value_name = "PATH ARGS")]
    exec: Option<Vec<String>>,
    /// Start the incoming learner from this checkpoint instead of the outgoing one's state.
    #[arg(long, conflicts_with = "no_checkpoint")]
    checkpoint: Option<PathBuf>,
    /// Start the incoming learner untrained.
    #[arg(long)]
    no_checkpoint: bool,
    /// Seconds to wait for the swap to finish.
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
}

#[derive(clap::Args, Clone)]
struct PsArgs {
    /// The running graph's iceoryx2 domain (its `--domain`, by default the graph name).
    #[arg(long, default_value = "trailer")]
    domain: String,
    /// One JSON array instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args, Clone)]
struct EStopArgs {
    /// The running graph's iceoryx2 domain (its `--domain`, by default the graph name).
    #[arg(long, default_value = "trailer")]
    domain: String,
    /// Release a latched e-stop instead of engaging it.
    #[arg(long)]
    release: bool,
    /// Who or why, recorded with the e-stop (up to 32 bytes).
    #[arg(long, default_value = "reflex estop")]
    reason: String,
}

#[derive(clap::Args, Clone)]
pub(crate) struct EvalArgs {
    /// A run directory (uses its graph.toml and checkpoints/) or a checkpoint file.
    pub(crate) target: PathBuf,
    /// Test episodes (trials).
    #[arg(long, default_value_t = 1000)]
    pub(crate) episodes: u32,
    /// Seed for the test starts (default: the training graph's seed + 1, so the test
    /// starts are not the training starts).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Start distribution of the test episodes: uniform or pull-forward (default: the
    /// graph's).
    #[arg(long)]
    pub(crate) start_distribution: Option<String>,
    /// Set a node parameter, `node.key=value` (repeatable).
    #[arg(long = "set", value_name = "NODE.KEY=VALUE")]
    pub(crate) set: Vec<String>,
    /// Run directory of the evaluation (default: <run-dir>/eval-<timestamp>, or
    /// runs/eval-<timestamp> for a checkpoint file).
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// iceoryx2 domain (default: the graph name).
    #[arg(long)]
    pub(crate) domain: Option<String>,
    /// Print nothing but errors and the final line.
    #[arg(long, short)]
    pub(crate) quiet: bool,
}

#[derive(clap::Args, Clone)]
struct ExperimentArgs {
    /// learning-curve, start-distributions, table1, cases, partitions (the trailer papers);
    /// nav-tables, nav-transfer, nav-test (the navigation paper); nav (all three);
    /// turtlebot-stages, dqn-curves (the DQN papers, not in all); or all.
    name: String,
    /// Independent runs per curve (and trained copies for table1).
    #[arg(long, default_value_t = 100)]
    runs: usize,
    /// Trials per run.
    #[arg(long, default_value_t = 500)]
    trials: usize,
    /// Frozen test episodes per copy and distribution (table1).
    #[arg(long, default_value_t = 1000)]
    episodes: usize,
    /// Base seed (default 1); for the trailer experiments, the same as `--seeds N`.
    #[arg(long, conflicts_with = "seeds")]
    seed: Option<u64>,
    /// Base seeds of the trailer experiments, e.g. `101-105` or `1,4,9`: each repeats the
    /// papers' 100-run protocol, and the report gives mean ± sd over seeds (default: the
    /// reporting seeds 101-105; seeds 1-3 tuned the learner). The navigation and DQN
    /// experiments take the first.
    #[arg(long, value_parser = parse_seeds)]
    seeds: Option<SeedList>,
    /// The TurtleBot3 stages `turtlebot-stages` trains, e.g. `3` or `1-2` (default: 1-4).
    #[arg(long, value_parser = parse_seeds)]
    stages: Option<SeedList>,
    /// Worker threads (default: every CPU).
    #[arg(long)]
    threads: Option<usize>,
    /// Output directory (default: runs/experiment-<name>-<timestamp>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Set a learner parameter for every experiment, `key=value` (repeatable), e.g.
    /// `--learner-param eligibility_decay=0.95`.
    #[arg(long = "learner-param", value_name = "KEY=VALUE")]
    learner_params: Vec<String>,
    /// Set a world parameter for every experiment, `key=value` (repeatable), e.g.
    /// `--world-param goal_radius_m=0.05`.
    #[arg(long = "world-param", value_name = "KEY=VALUE")]
    world_params: Vec<String>,
    /// No progress bars.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(clap::Args, Clone)]
struct BenchArgs {
    /// Which benchmark: hop, loop, realtime, scaling, recorder, swap, dqn, net, all
    /// (those), or soak (not in all: it runs for minutes).
    name: String,
    /// A few sizes and iterations (seconds), instead of the full sweep; for the soak, one
    /// minute with three swaps and two kills.
    #[arg(long)]
    quick: bool,
    /// The soak's length, minutes.
    #[arg(long, default_value_t = 30.0)]
    minutes: f64,
    /// Directory for the JSON and Markdown output (default: runs/bench-<name>-<timestamp>).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(clap::Args, Clone)]
struct BenchPeerArgs {
    #[arg(long)]
    transport: String,
    #[arg(long)]
    size: usize,
    #[arg(long)]
    iterations: usize,
    #[arg(long)]
    tag: String,
    #[arg(long)]
    cpu: usize,
}

#[derive(Subcommand)]
enum Cmd {
    /// Launch a graph and run it to the end.
    Launch(LaunchArgs),
    /// Validate a graph file without starting anything.
    Check {
        /// A built-in graph name or a path.
        graph: String,
    },
    /// List the built-in graphs.
    Graphs,
    /// List the node roles; with `--markdown`, their ports and parameters (what
    /// `docs/roles.md` holds).
    Roles {
        /// Print the reference tables as Markdown.
        #[arg(long)]
        markdown: bool,
    },
    /// The message types: a table, one type's ROS 2 schema (`--msg`), or the Python ctypes
    /// module (`--python`, what `python/reflex_types/messages.py` holds).
    Types(types_cmd::TypesArgs),
    /// Publish a recording's streams back into iceoryx2, under their original names and
    /// types, for a graph to run against.
    Replay(ReplayArgs),
    /// Hot-swap a learner of a running graph, make-before-break: the new process takes
    /// over at a tick boundary once it keeps up, or the swap is rolled back.
    Swap(SwapArgs),
    /// List the processes of a running graph: node, pid, state, restarts, ticks and the
    /// active learner.
    Ps(PsArgs),
    /// A running graph's streams: `list`, `echo <topic>`, `hz <topic>`.
    #[command(subcommand)]
    Topic(topic_cmd::TopicCmd),
    /// Engage (or `--release`) the e-stop of a running graph: the safety supervisor sends
    /// only the safe command until it is released.
    Estop(EStopArgs),
    /// Test a trained learner with learning switched off: runs the graph again from a run
    /// directory or checkpoint and writes eval.json.
    Eval(EvalArgs),
    /// Run one of the papers' experiments in-process (or `all`), writing CSV, PNG
    /// and report.md into a run directory.
    Experiment(ExperimentArgs),
    /// Run a benchmark (`hop`): figures against a baseline measured in the same run,
    /// written as JSON and Markdown.
    Bench(BenchArgs),
    /// Stand in for a TurtleBot3 on ROS 2 Jazzy (rmw_zenoh): a simulated burger that
    /// takes /cmd_vel and publishes /odom and /scan, for trying a robot graph without the
    /// robot (docs/ros2.md).
    FakeTurtlebot(crate::fake_robot::FakeRobotArgs),
    /// The far side of a benchmark (started by `reflex bench`, not by hand).
    #[command(hide = true)]
    BenchPeer(BenchPeerArgs),
    /// Run one node (started by the launcher, not by hand).
    #[command(hide = true)]
    Node {
        #[arg(long)]
        graph: PathBuf,
        #[arg(long)]
        node: String,
        #[arg(long)]
        domain: String,
        #[arg(long)]
        run_dir: PathBuf,
    },
}

fn load(arg: &str, overrides: &Overrides) -> anyhow::Result<graph::Graph> {
    let source = graph::resolve_source(arg, builtin_graphs()).map_err(anyhow::Error::msg)?;
    let (label, text) = graph::read_source(&source).map_err(anyhow::Error::msg)?;
    // Exec nodes on reflex's node API say what their ports and types are.
    let overrides = Overrides {
        described: graph::describe_exec_nodes(&label, &text, overrides)?,
        ..overrides.clone()
    };
    Ok(graph::parse(
        &label,
        &text,
        &overrides,
        roles(),
        &usable_cpus(),
    )?)
}

pub(crate) fn param_overrides(set: &[String]) -> anyhow::Result<Vec<ParamOverride>> {
    set.iter()
        .map(|s| ParamOverride::parse_assignment(s).map_err(anyhow::Error::msg))
        .collect()
}

/// Launches `graph` with this executable as every node's binary and the standard
/// start-up and stop timeouts.
pub(crate) fn run_graph(
    graph: graph::Graph,
    domain: Option<String>,
    out_dir: Option<PathBuf>,
    quiet: bool,
) -> anyhow::Result<reflex_runtime::summary::RunSummary> {
    let opts = LaunchOptions {
        graph,
        domain,
        out_dir,
        node_exe: std::env::current_exe()
            .context("cannot find the reflex executable to start nodes")?,
        startup_timeout: Duration::from_secs(20),
        stop_timeout: launcher::STOP_TIMEOUT,
        quiet,
    };
    Ok(launcher::launch(&opts)?)
}

fn launch(args: LaunchArgs) -> anyhow::Result<ExitCode> {
    let mut params = Vec::new();
    if let Some(variant) = &args.learner {
        // A DQN variant names the TurtleBot3 learner, a TD algorithm the navigation
        // learner, anything else a Hougen variant.
        let role = if variant.parse::<reflex_learners::DqnVariant>().is_ok() {
            <reflex_learners::DqnNode<reflex_turtlebot::TurtleState> as Role>::NAME
        } else if variant.parse::<reflex_learners::TdAlgorithm>().is_ok() {
            <reflex_learners::TdNode<reflex_nav::NavState> as Role>::NAME
        } else {
            variant
                .parse::<reflex_learners::HougenVariant>()
                .map_err(|e| {
                    anyhow::anyhow!(
                        "--learner: {e}; or, for the nav graph, sarsa-lambda or q-lambda; for the turtlebot-stage* graphs, dqn or double-dqn"
                    )
                })?;
            <reflex_learners::HougenNode<reflex_trailer::TrailerState> as Role>::NAME
        };
        params.push(ParamOverride {
            target: ParamTarget::Role(role.to_string()),
            key: "variant".into(),
            value: toml::Value::String(variant.clone()),
            origin: format!("--learner {variant}"),
        });
    }
    params.extend(param_overrides(&args.set)?);
    let live = if args.viewer {
        Some(reflex_recordings::live_sink::spawn_viewer()?)
    } else {
        args.rerun_connect.clone()
    };
    let mut builtin_params = std::collections::BTreeMap::new();
    if let Some(url) = live {
        let mut recorder = toml::Table::new();
        recorder.insert("live".into(), toml::Value::String(url));
        builtin_params.insert(recorder_node().0, recorder);
    }
    let overrides = Overrides {
        mode: args.mode,
        wait: args.wait,
        rate_hz: args.rate,
        seed: args.seed,
        trials: args.trials,
        duration_s: args.duration,
        unpin: args.no_pin,
        params,
        prepend_nodes: if args.no_record {
            Vec::new()
        } else {
            vec![recorder_node()]
        },
        builtin_params,
        ..Overrides::default()
    };
    let mut graph = load(&args.graph, &overrides)?;
    if args.duration.is_some() && args.trials.is_none() {
        // --duration alone replaces the file's trial budget.
        graph.file.trials = None;
    }
    let summary = run_graph(graph, args.domain, args.out, args.quiet)?;
    // Lost samples are never silent: per topic, summed over its subscribers (the
    // recorder among them).
    for t in summary.topics.iter().filter(|t| t.lost > 0) {
        eprintln!(
            "reflex: warning: topic {} lost {} samples (subscribers: {})",
            t.name,
            t.lost,
            t.subscribers.join(", ")
        );
    }
    println!(
        "reflex: {} {}: {} trials, {} successes ({:.1}%), {} ticks, {:.0} loop steps/s, {} deadline misses; summary in {}/summary.json",
        summary.graph,
        summary.end_reason,
        summary.trials,
        summary.successes,
        100.0 * summary.success_rate,
        summary.ticks,
        summary.loop_steps_per_s,
        summary.deadline_misses,
        summary.run_dir
    );
    Ok(if summary.end_reason == "node-failed" {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `key=value` flags as a params table (values read as `--set` reads them).
fn param_table(flag: &str, items: &[String]) -> anyhow::Result<toml::Table> {
    let mut table = toml::Table::new();
    for item in items {
        let o = ParamOverride::parse_assignment(&format!("x.{item}"))
            .map_err(|_| anyhow::anyhow!("{flag} {item:?}: expected key=value"))?;
        table.insert(o.key, o.value);
    }
    Ok(table)
}

/// Numbers as `--seeds` or `--stages` gives them (a newtype, so clap takes the list as one
/// value).
#[derive(Debug, Clone)]
struct SeedList(Vec<u64>);

/// `"101-105"`, `"1,4,9"` or both mixed, in the order given.
fn parse_seeds(text: &str) -> Result<SeedList, String> {
    let number = |s: &str| {
        s.trim()
            .parse::<u64>()
            .map_err(|_| format!("{s:?} is not a seed (a whole number)"))
    };
    let mut seeds = Vec::new();
    for part in text.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (number(a)?, number(b)?);
                if a > b {
                    return Err(format!("{part:?} runs backwards"));
                }
                seeds.extend(a..=b);
            }
            None => seeds.push(number(part)?),
        }
    }
    Ok(SeedList(seeds))
}

fn experiment(args: ExperimentArgs) -> anyhow::Result<ExitCode> {
    use reflex_experiments::{ExperimentOptions, paper, report};
    let trailer_seeds = match (&args.seeds, args.seed) {
        (Some(seeds), _) => seeds.0.clone(),
        (None, Some(seed)) => vec![seed],
        (None, None) => paper::REPORTING_SEEDS.to_vec(),
    };
    let opts = ExperimentOptions {
        runs: args.runs,
        trials: args.trials,
        episodes: args.episodes,
        seed: args
            .seed
            .or_else(|| args.seeds.as_ref().and_then(|s| s.0.first().copied()))
            .unwrap_or(1),
        trailer_seeds,
        turtle_stages: args.stages.as_ref().map_or_else(
            || vec![1, 2, 3, 4],
            |s| s.0.iter().map(|&n| n as usize).collect(),
        ),
        threads: args
            .threads
            .unwrap_or_else(reflex_experiments::parallel::default_threads),
        quiet: args.quiet,
        learner_params: param_table("--learner-param", &args.learner_params)?,
        world_params: param_table("--world-param", &args.world_params)?,
    };
    use reflex_experiments::navigation::{self, NAV_EXPERIMENTS};
    use reflex_experiments::{dqn_curves, turtlebot_stages};
    // `all` is the tabular papers' (seconds each); the DQN stages take minutes per copy.
    let all: Vec<&str> = paper::EXPERIMENTS
        .iter()
        .chain(NAV_EXPERIMENTS)
        .copied()
        .collect();
    let known: Vec<&str> = all
        .iter()
        .copied()
        .chain([turtlebot_stages::NAME, dqn_curves::NAME])
        .collect();
    let names: Vec<&str> = match args.name.as_str() {
        "all" => all,
        "nav" => NAV_EXPERIMENTS.to_vec(),
        name if known.contains(&name) => vec![name],
        name => bail!("unknown experiment {name:?}; expected one of {known:?}, \"nav\" or \"all\""),
    };
    opts.validate_sizes()?;
    if names.iter().any(|n| paper::EXPERIMENTS.contains(n)) {
        opts.validate_trailer()?;
    }
    if names.iter().any(|n| NAV_EXPERIMENTS.contains(n)) {
        opts.validate_nav()?;
    }
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "experiment-{}-{}",
            args.name,
            reflex_runtime::launcher::timestamp()
        ))
    });
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let started = std::time::Instant::now();
    let mut sections = Vec::new();
    for &name in &names {
        if !args.quiet {
            eprintln!("reflex: experiment {name} ...");
        }
        let t = std::time::Instant::now();
        sections.push(if NAV_EXPERIMENTS.contains(&name) {
            navigation::run(name, &opts, &out)?
        } else if name == turtlebot_stages::NAME {
            turtlebot_stages::run(&opts, &out)?
        } else if name == dqn_curves::NAME {
            dqn_curves::run(&opts, &out)?
        } else {
            paper::run(name, &opts, &out)?
        });
        if !args.quiet {
            eprintln!(
                "reflex: experiment {name} done in {:.1} s",
                t.elapsed().as_secs_f64()
            );
        }
    }
    let command: Vec<String> = std::env::args().collect();
    let defaults = report::defaults(
        &opts,
        names.iter().any(|n| paper::EXPERIMENTS.contains(n)),
        names.iter().any(|n| NAV_EXPERIMENTS.contains(n)),
    )?;
    let path = report::write_report(
        &out,
        &command.join(" "),
        &opts,
        &defaults,
        &sections,
        started.elapsed().as_secs_f64(),
    )?;
    println!(
        "reflex: experiment {}: report in {}",
        args.name,
        path.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn bench(args: BenchArgs) -> anyhow::Result<ExitCode> {
    use reflex_benchmarks::{graph_bench, hop, suite};
    let names: Vec<&str> = match args.name.as_str() {
        "all" => vec![
            "hop", "loop", "realtime", "scaling", "recorder", "swap", "dqn", "net",
        ],
        n @ ("hop" | "loop" | "realtime" | "scaling" | "recorder" | "swap" | "dqn" | "net"
        | "soak") => vec![n],
        other => bail!(
            "unknown benchmark {other:?}; expected hop, loop, realtime, scaling, recorder, swap, dqn, net, all or soak"
        ),
    };
    reflex_runtime::iceoryx2::prelude::set_log_level(
        reflex_runtime::iceoryx2::prelude::LogLevel::Error,
    );
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "bench-{}-{}",
            args.name,
            reflex_runtime::launcher::timestamp()
        ))
    });
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let exe = std::env::current_exe().context("cannot find the reflex executable")?;
    let peer = |a: &hop::HopArgs, cpu: usize| {
        let mut c = std::process::Command::new(&exe);
        c.args(["bench-peer", "--transport", a.transport.as_str()])
            .args(["--size", &a.size.to_string()])
            .args(["--iterations", &a.iterations.to_string()])
            .args(["--tag", &a.tag, "--cpu", &cpu.to_string()]);
        c
    };
    let write = |name: &str, json: String, md: &str| -> anyhow::Result<()> {
        for (file, text) in [
            (format!("{name}.json"), json.as_str()),
            (format!("{name}.md"), md),
        ] {
            let path = out.join(&file);
            std::fs::write(&path, text)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        println!("{md}");
        Ok(())
    };
    let say = |line: &str| eprintln!("reflex bench: {line}");
    let graph_bench = graph_bench::GraphBench {
        roles: roles(),
        node_exe: exe.clone(),
        trailer_graph: include_str!("../sensors/trailer/graphs/trailer.toml"),
        out: out.join("runs"),
        recorder: recorder_node(),
    };
    for name in names {
        match name {
            "hop" => {
                let report =
                    suite::run_hop_suite(suite::SuiteOptions { quick: args.quick }, peer, |r| {
                        say(&format!(
                            "hop {:>14} {:>8} B {:>10}: p50 {:8.1} µs, p99 {:8.1} µs",
                            r.transport.as_str(),
                            r.size,
                            r.placement,
                            r.p50_us,
                            r.p99_us
                        ))
                    })?;
                write(
                    "hop",
                    serde_json::to_string_pretty(&report)?,
                    &suite::markdown(&report),
                )?;
            }
            "loop" => {
                let baselines = graph_bench::measure_baselines(args.quick, peer)?;
                let (trials, reps) = if args.quick { (20, 1) } else { (200, 3) };
                let report = graph_bench::run_loop(
                    &graph_bench,
                    (trials, reps),
                    baselines,
                    graph_bench::handoff_round_trips(args.quick),
                    say,
                )?;
                write(
                    "loop",
                    serde_json::to_string_pretty(&report)?,
                    &graph_bench::loop_markdown(&report),
                )?;
            }
            "net" => {
                use reflex_benchmarks::net_bench;
                let (iterations, trials, reps) = if args.quick {
                    (200, 20, 1)
                } else {
                    (2000, 200, 3)
                };
                // Driver on CPU 0, peer on CPU 1 (a link joins processes that run apart);
                // both on CPU 0 on a one-core machine. Counted before pinning narrows it.
                let all = usable_cpus();
                let peer_cpu = usize::from(all.len() > 1);
                reflex_runtime::node::pin_to_cpus(&[0]).map_err(anyhow::Error::msg)?;
                let hops =
                    net_bench::run_hops(&net_bench::SIZES, iterations, |a| peer(a, peer_cpu), say);
                reflex_runtime::node::pin_to_cpus(&all).map_err(anyhow::Error::msg)?;
                let hops = hops?;
                let graphs = net_bench::Graphs {
                    exe: &exe,
                    out: &out,
                    robot: include_str!("../examples/two-hosts/robot.toml"),
                    offboard: include_str!("../examples/two-hosts/offboard.toml"),
                };
                let lockstep = net_bench::run_lockstep(&graphs, trials, reps, say)?;
                let report = net_bench::NetReport {
                    cpu: suite::cpu_model(),
                    hops,
                    lockstep,
                };
                write(
                    "net",
                    serde_json::to_string_pretty(&report)?,
                    &net_bench::markdown(&report),
                )?;
            }
            "dqn" => {
                let stage1 = builtin_graphs()
                    .iter()
                    .find(|(n, _)| *n == "turtlebot-stage1")
                    .map(|(_, t)| *t)
                    .context("built-in graph turtlebot-stage1 is missing")?;
                let report =
                    reflex_benchmarks::dqn_bench::run(&graph_bench, stage1, args.quick, say)?;
                write(
                    "dqn",
                    serde_json::to_string_pretty(&report)?,
                    &reflex_benchmarks::dqn_bench::markdown(&report),
                )?;
            }
            "recorder" => {
                let mib = if args.quick { 8.0 } else { 256.0 };
                let report = reflex_benchmarks::recorder_bench::run(&out, mib)?;
                say(&format!("recorder: {} payloads written", report.len()));
                write(
                    "recorder",
                    serde_json::to_string_pretty(&report)?,
                    &reflex_benchmarks::recorder_bench::markdown(&report),
                )?;
            }
            "soak" => {
                use reflex_benchmarks::soak;
                if !(args.minutes > 0.1 && args.minutes.is_finite()) {
                    bail!("--minutes {}: expected more than 0.1", args.minutes);
                }
                let plan = if args.quick {
                    soak::SoakPlan::quick()
                } else {
                    soak::SoakPlan::full(args.minutes)
                };
                say(&format!(
                    "soak: {:.0} min at {} Hz; progress below",
                    plan.duration_s / 60.0,
                    plan.rate_hz
                ));
                let report = soak::run(&graph_bench, &plan, say)?;
                write(
                    "soak",
                    serde_json::to_string_pretty(&report)?,
                    &soak::markdown(&report),
                )?;
            }
            "swap" => {
                let (rates, swaps): (&[f64], usize) = if args.quick {
                    (&[100.0], 2)
                } else {
                    (&[100.0, 1000.0], 10)
                };
                let report = graph_bench::run_swaps(&graph_bench, rates, swaps, say)?;
                write(
                    "swap",
                    serde_json::to_string_pretty(&report)?,
                    &graph_bench::swaps_markdown(&report),
                )?;
            }
            "scaling" => {
                use reflex_benchmarks::fanout::{self, Payload};
                let payloads: &[Payload] = if args.quick {
                    &[Payload::Control, Payload::Scan]
                } else {
                    &[Payload::Control, Payload::Scan, Payload::Image]
                };
                let counts: &[usize] = if args.quick { &[1, 2] } else { &[1, 2, 4] };
                let rounds = if args.quick { 100 } else { 2000 };
                let all = usable_cpus();
                reflex_runtime::node::pin_to_cpus(&[0]).map_err(anyhow::Error::msg)?;
                let mut results = Vec::new();
                for (i, &payload) in payloads.iter().enumerate() {
                    for &n in counts {
                        let tag = format!("fan{}x{i}x{n}", std::process::id());
                        let mut spawn = || {
                            std::process::Command::new(&exe)
                                .args([
                                    "bench-peer",
                                    "--transport",
                                    payload.as_str(),
                                    "--size",
                                    "0",
                                ])
                                .args([
                                    "--iterations",
                                    &rounds.to_string(),
                                    "--tag",
                                    &tag,
                                    "--cpu",
                                    "0",
                                ])
                                .spawn()
                                .map_err(|source| hop::BenchError::Io {
                                    what: "start a fan-out peer".into(),
                                    source,
                                })
                        };
                        let r = fanout::run_driver(payload, n, rounds, &tag, &mut spawn)?;
                        say(&format!(
                            "scaling {} × {n}: p50 {:.1} µs, p99 {:.1} µs",
                            payload.as_str(),
                            r.p50_us,
                            r.p99_us
                        ));
                        results.push(r);
                    }
                }
                reflex_runtime::node::pin_to_cpus(&all).map_err(anyhow::Error::msg)?;
                write(
                    "scaling",
                    serde_json::to_string_pretty(&results)?,
                    &fanout::markdown(&results),
                )?;
            }
            _ => {
                let (rates, secs): (&[f64], f64) = if args.quick {
                    (&[1000.0], 2.0)
                } else {
                    (&[100.0, 1000.0], 60.0)
                };
                let report = graph_bench::run_realtime(&graph_bench, rates, secs, say)?;
                write(
                    "realtime",
                    serde_json::to_string_pretty(&report)?,
                    &graph_bench::realtime_markdown(&report),
                )?;
            }
        }
    }
    println!("reflex bench {}: results in {}", args.name, out.display());
    Ok(ExitCode::SUCCESS)
}

fn bench_peer(args: BenchPeerArgs) -> anyhow::Result<ExitCode> {
    reflex_runtime::iceoryx2::prelude::set_log_level(
        reflex_runtime::iceoryx2::prelude::LogLevel::Error,
    );
    reflex_runtime::node::pin_to_cpus(&[args.cpu])
        .map_err(|e| anyhow::anyhow!("cannot pin to cpu {}: {e}", args.cpu))?;
    if let Some(payload) = reflex_benchmarks::fanout::Payload::parse(&args.transport) {
        reflex_benchmarks::fanout::run_peer(payload, &args.tag, args.iterations)?;
        return Ok(ExitCode::SUCCESS);
    }
    let hop = reflex_benchmarks::hop::HopArgs {
        transport: args.transport.parse()?,
        size: args.size,
        iterations: args.iterations,
        tag: args.tag,
    };
    reflex_benchmarks::hop::run_peer(&hop)?;
    Ok(ExitCode::SUCCESS)
}

fn replay(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    use reflex_recordings::replay::{self, Pace, ReplayOptions};
    if !(args.speed.is_finite() && args.speed > 0.0) {
        bail!("--speed {}: must be a positive number", args.speed);
    }
    if !(args.wait.is_finite() && args.wait >= 0.0) {
        bail!("--wait {}: must be zero or more seconds", args.wait);
    }
    let file = replay::recording_path(&args.target);
    let options = ReplayOptions {
        domain: args.domain.clone(),
        pace: if args.as_fast_as_possible {
            Pace::AsFastAsPossible
        } else {
            Pace::Speed(args.speed)
        },
        topics: args.topics.clone(),
        wait_for_subscribers: Duration::from_secs_f64(args.wait),
        specs: registry().catalogue().iter().map(|c| c.spec).collect(),
        into_running_graph: args.into_running_graph,
    };
    let summary = replay::replay(&file, &options)?;
    if !summary.withheld.is_empty() {
        eprintln!(
            "reflex replay: a graph is running in domain {:?}: not replaying {}",
            args.domain,
            summary.withheld.join(", ")
        );
    }
    for t in &summary.unsubscribed {
        eprintln!(
            "reflex replay: warning: nobody subscribed to {t} in domain {:?}",
            args.domain
        );
    }
    for name in &summary.other_definitions {
        eprintln!(
            "reflex replay: warning: {} was recorded with another definition of {name}; decoded with this version's",
            file.display()
        );
    }
    if let Some(why) = &summary.truncated {
        eprintln!(
            "reflex replay: {} stops being readable at {why}; replayed the {} messages before",
            file.display(),
            summary.published
        );
    }
    println!(
        "reflex replay: {} messages on {} topics into domain {:?} from {}",
        summary.published,
        summary.topics.len(),
        args.domain,
        file.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn ps(args: PsArgs) -> anyhow::Result<ExitCode> {
    let rows = reflex_runtime::ps::request(&args.domain, Duration::from_secs(3))?;
    if args.json {
        println!("{}", serde_json::to_string(&rows)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{:<16} {:<20} {:>8} {:>4} {:>8} {:<10} {:>10}  learner",
        "NODE", "ROLE", "PID", "INC", "RESTARTS", "STATE", "TICKS"
    );
    for r in rows {
        println!(
            "{:<16} {:<20} {:>8} {:>4} {:>8} {:<10} {:>10}  {}",
            r.name,
            r.role,
            r.pid,
            r.incarnation,
            r.restarts,
            r.state,
            r.ticks_processed,
            if r.active_learner { "active" } else { "" }
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn swap(args: SwapArgs) -> anyhow::Result<ExitCode> {
    use reflex_runtime::swap::{SwapCommand, SwapOutcome, SwapState};
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        bail!(
            "--timeout {}: must be a positive number of seconds",
            args.timeout
        );
    }
    let source = match (&args.checkpoint, args.no_checkpoint) {
        (Some(path), _) => {
            // The node process resolves it from the launcher's directory, not ours.
            let path = std::path::absolute(path)
                .with_context(|| format!("--checkpoint {}", path.display()))?;
            if !path.is_file() {
                bail!("--checkpoint {}: no such file", path.display());
            }
            SwapState::File(path)
        }
        (None, true) => SwapState::Fresh,
        (None, false) => SwapState::Handover,
    };
    let exec = match args.exec {
        Some(mut parts) if !parts.is_empty() => {
            let exe = parts.remove(0);
            let exe = std::path::absolute(&exe)
                .ok()
                .filter(|p| p.is_file())
                .map_or(exe, |p| p.display().to_string());
            Some((exe, parts))
        }
        _ => None,
    };
    let command = SwapCommand {
        node: args.node.clone(),
        variant: args.learner.clone(),
        exec,
        source,
    };
    let result = reflex_runtime::swap::request(
        &args.domain,
        &command,
        Duration::from_secs_f64(args.timeout),
    )?;
    let line = format!(
        "reflex swap: {} {}: {} in {:.1} ms, {} missed tick(s): {}",
        args.node,
        result.outcome.as_str(),
        if result.outcome == SwapOutcome::Refused {
            "nothing changed".to_string()
        } else {
            format!(
                "incarnation {} -> {}",
                result.from_incarnation, result.to_incarnation
            )
        },
        result.duration_ms,
        result.missed_ticks,
        result.message
    );
    if result.outcome == SwapOutcome::Swapped {
        println!("{line}");
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!("{line}");
        Ok(ExitCode::from(1))
    }
}

fn estop(args: EStopArgs) -> anyhow::Result<ExitCode> {
    use reflex_runtime::samples::{EStop, EStopCommand};
    use reflex_runtime::topic::TopicPublisher;
    let ipc = reflex_runtime::node::create_ipc_node(&format!("{}/estop", args.domain))?;
    let mut publisher = TopicPublisher::open(
        &ipc,
        &args.domain,
        &reflex_runtime::topics::SAFETY_ESTOP,
        reflex_runtime::launcher::LAUNCHER_SOURCE,
    )?;
    let mut msg = EStop {
        engage: if args.release {
            EStopCommand::Release as u32
        } else {
            EStopCommand::Engage as u32
        },
        ..EStop::default()
    };
    msg.set_reason(&args.reason);
    // Without a subscriber there is nobody to stop, and the operator must know.
    if publisher.subscribers() == 0 {
        bail!(
            "no safety supervisor is listening on safety/estop in domain {:?}; is a graph running there (see `--domain`)?",
            args.domain
        );
    }
    // Confirmation end to end: the supervisor's next actuator commands are decided under the
    // e-stop (each has its `estop` event, published before the command) or no longer are.
    // This process, and so the message, stays until then.
    let confirm = EStopConfirmation::open(&ipc, &args.domain)?;
    publisher.publish(0, msg)?;
    let confirmed = confirm.wait(!args.release, ESTOP_CONFIRM_WITHIN)?;
    let state = if args.release { "released" } else { "ENGAGED" };
    if confirmed {
        println!(
            "reflex estop: {state} in domain {:?}; the supervisor's commands confirm it",
            args.domain
        );
        Ok(ExitCode::SUCCESS)
    } else {
        bail!(
            "e-stop {state} sent to domain {:?}, but no actuator command confirmed it within {} s (is the loop running?)",
            args.domain,
            ESTOP_CONFIRM_WITHIN.as_secs()
        )
    }
}

/// What `reflex estop` watches to confirm the change: the supervisor's approved commands
/// (in the world's type, so by their headers) and its `estop` events.
struct EStopConfirmation {
    commands: reflex_runtime::raw_topic::RawSubscriber,
    events: reflex_runtime::topic::TopicSubscriber<reflex_runtime::samples::SafetyEvent>,
}

impl EStopConfirmation {
    fn open(
        ipc: &reflex_runtime::iceoryx2::prelude::Node<
            reflex_runtime::iceoryx2::prelude::ipc::Service,
        >,
        domain: &str,
    ) -> anyhow::Result<Self> {
        let name = reflex_runtime::actuation::ACTUATOR_COMMAND.name;
        let graph = crate::topic_cmd::graph_topics(domain)?;
        let approved = graph.iter().find(|t| t.name == name).with_context(|| {
            format!("the graph running in domain {domain:?} has no {name} topic")
        })?;
        Ok(Self {
            commands: reflex_runtime::raw_topic::RawSubscriber::open_described(
                ipc,
                domain,
                &approved.spec,
                &approved.message,
                64,
                false,
            )?,
            events: reflex_runtime::topic::TopicSubscriber::open(
                ipc,
                domain,
                &reflex_runtime::topics::SAFETY_EVENTS,
            )?,
        })
    }

    /// Waits up to `within` for a command decided with the e-stop `engaged` (or not).
    fn wait(&self, engaged: bool, within: Duration) -> anyhow::Result<bool> {
        let bit = reflex_runtime::samples::SafetyRule::EStop.code();
        let ws = reflex_runtime::node::waitset()?;
        let listener = self
            .commands
            .listener()
            .context("the actuator command subscriber has no listener")?;
        let _guard = ws
            .attach_notification(listener)
            .map_err(reflex_runtime::node::ipc_err)?;
        let mut stopped_ticks = std::collections::BTreeSet::new();
        let deadline = std::time::Instant::now() + within;
        while std::time::Instant::now() < deadline {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            ws.wait_and_process_once_with_timeout(
                |_| reflex_runtime::iceoryx2::prelude::CallbackProgression::Continue,
                left,
            )
            .map_err(reflex_runtime::node::ipc_err)?;
            let mut ticks = Vec::new();
            self.commands.drain(|b| {
                ticks.extend(reflex_runtime::raw_topic::read_header(b).map(|h| h.tick));
            })?;
            // After the commands: a tick's events are published before its command.
            self.events.drain(|e| {
                if e.rule & bit != 0 {
                    stopped_ticks.insert(e.header.tick);
                }
            })?;
            if ticks.iter().any(|t| stopped_ticks.contains(t) == engaged) {
                return Ok(true);
            }
        }
        Ok(false)
    }
}

/// How long `reflex estop` waits for the supervisor's commands to show the change.
const ESTOP_CONFIRM_WITHIN: Duration = Duration::from_secs(3);

fn run_node(args: NodeArgs) -> anyhow::Result<ExitCode> {
    let ctx =
        NodeContext::start(&args, roles()).with_context(|| format!("node {:?}", args.node))?;
    let Some(role) = ctx.graph.role_of(ctx.index as usize).copied() else {
        bail!("node {:?} has no built-in role", args.node);
    };
    (role.run)(ctx).map_err(|e| anyhow::anyhow!("node {:?} ({}): {e}", args.node, role.name))?;
    Ok(ExitCode::SUCCESS)
}

/// Runs the `reflex` command line with `registry`'s roles and graphs: what `reflex`'s own
/// binary does with [`crate::builtin_registry`], and what a user's binary does with a
/// registry it has added its own roles to.
pub fn main(registry: Registry) -> ExitCode {
    let _ = REGISTRY.set(registry);
    // iceoryx2 warns on every start that no config file exists; its defaults are what we
    // want, so only errors are worth a line in a node's log.
    reflex_runtime::iceoryx2::prelude::set_log_level(
        reflex_runtime::iceoryx2::prelude::LogLevel::Error,
    );
    let cli = Cli::parse();
    let result = match cli.command {
        None => launch(LaunchArgs {
            graph: "trailer".into(),
            mode: None,
            wait: None,
            rate: None,
            trials: None,
            duration: None,
            seed: None,
            out: None,
            domain: None,
            learner: None,
            set: Vec::new(),
            no_record: false,
            no_pin: false,
            viewer: false,
            rerun_connect: None,
            quiet: false,
        }),
        Some(Cmd::Launch(args)) => launch(args),
        Some(Cmd::Experiment(args)) => experiment(args),
        Some(Cmd::Bench(args)) => bench(args),
        Some(Cmd::BenchPeer(args)) => bench_peer(args),
        Some(Cmd::FakeTurtlebot(args)) => crate::fake_robot::run(&args).map(|()| ExitCode::SUCCESS),
        Some(Cmd::Replay(args)) => replay(args),
        Some(Cmd::Estop(args)) => estop(args),
        Some(Cmd::Swap(args)) => swap(args),
        Some(Cmd::Ps(args)) => ps(args),
        Some(Cmd::Topic(cmd)) => topic_cmd::run(cmd, roles()),
        Some(Cmd::Eval(args)) => eval::run(args, builtin_graphs(), roles(), &learner_roles()),
        Some(Cmd::Check { graph }) => load(&graph, &Overrides::default()).map(|g| {
            println!(
                "{}: ok ({} nodes, {} mode)",
                g.source,
                g.nodes().len(),
                g.mode().as_str()
            );
            println!("{}", reflex_runtime::ipc_config::who_may_connect());
            for t in g.topics() {
                let imported = t.link.iter().any(|l| l == "import");
                if imported && reflex_zenoh::config::is_safety_topic(&t.name) {
                    println!(
                        "warning: {} is imported from another host (safety_override): it does not go through this host's supervisor",
                        t.name
                    );
                }
            }
            ExitCode::SUCCESS
        }),
        Some(Cmd::Graphs) => {
            for (name, _) in builtin_graphs() {
                println!("{name}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Cmd::Types(args)) => {
            types_cmd::types(args, roles(), |g| load(g, &Overrides::default()))
        }
        Some(Cmd::Roles { markdown: true }) => {
            print!("{}", crate::reference::roles_markdown(roles()));
            Ok(ExitCode::SUCCESS)
        }
        Some(Cmd::Roles { markdown: false }) => {
            let mut seen: Vec<&str> = Vec::new();
            for r in roles() {
                if seen.contains(&r.name) {
                    continue;
                }
                seen.push(r.name);
                let variants = || roles().iter().filter(|o| o.name == r.name);
                let mut worlds: Vec<&str> = variants().filter_map(|o| o.world).collect();
                // A world-free variant serves every other world too.
                if !worlds.is_empty() && variants().any(|o| o.world.is_none()) {
                    worlds.push("any other world");
                }
                let worlds = if worlds.is_empty() {
                    String::new()
                } else {
                    format!(" [{}]", worlds.join(", "))
                };
                println!("{:<20} {}{worlds}", r.name, r.summary);
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Cmd::Node {
            graph,
            node,
            domain,
            run_dir,
        }) => run_node(NodeArgs {
            graph,
            node,
            domain,
            run_dir,
        }),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            // Never a panic, even with stderr on a full disk (a node's log).
            use std::io::Write as _;
            let _ = writeln!(std::io::stderr(), "reflex: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
