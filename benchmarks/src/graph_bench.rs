//! Benchmarks of whole graphs: lockstep loop throughput by core placement, with and
//! without the recorder, against the same components in one process; and realtime tick
//! jitter and sensor→actuator latency, read back from the run's MCAP recording.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;

use reflex_runtime::graph::{self, GraphFile, Overrides};
use reflex_runtime::launcher::{LaunchOptions, STOP_TIMEOUT, launch};
use reflex_runtime::role::RoleSpec;
use reflex_runtime::summary::RunSummary;

use reflex_runtime::wait::WaitStrategy;

use crate::handoff::{self, ForkOrder, HandoffResult, HandoffWait};
use crate::hop::{BenchError, BenchSample, HopArgs, Transport, quantile};

/// What a graph benchmark needs from the binary: its roles, itself (the node binary),
/// the graph text and where runs go.
#[derive(Debug, Clone)]
pub struct GraphBench<'a> {
    /// Every built-in role.
    pub roles: &'a [RoleSpec],
    /// The `reflex` executable the launcher starts nodes with.
    pub node_exe: PathBuf,
    /// The trailer graph file's text (the built-in default).
    pub trailer_graph: &'a str,
    /// Directory for the runs' directories.
    pub out: PathBuf,
    /// The recorder node to prepend (name, role) when a run records.
    pub recorder: (String, String),
}

/// Where each loop node runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Placement {
    /// Every loop node on CPU 0 (the built-in graph).
    OneCore,
    /// Nodes alternate between CPU 0 and CPU 1, so every hop crosses cores.
    Spread,
    /// No pinning: the kernel decides.
    Unpinned,
    /// Where the graph file puts each node (a shipped layout).
    AsWritten,
}

impl Placement {
    /// Node `i`'s CPU, or `None` (unpinned); [`Placement::AsWritten`] is never asked.
    fn cpu(self, i: usize) -> Option<usize> {
        match self {
            Self::OneCore => Some(0),
            Self::Spread => Some(i % 2),
            Self::Unpinned | Self::AsWritten => None,
        }
    }

    /// The name in tables.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::OneCore => "one core",
            Self::Spread => "spread over two cores",
            Self::Unpinned => "unpinned",
            Self::AsWritten => "as the graph file places them",
        }
    }
}

/// The iceoryx2 domain of the benchmark run `label`.
pub fn domain_of(label: &str) -> String {
    format!("bench-{}-{label}", std::process::id())
}

impl GraphBench<'_> {
    fn run(
        &self,
        label: &str,
        placement: Placement,
        record: bool,
        overrides: Overrides,
    ) -> Result<RunSummary, BenchError> {
        self.run_text(label, self.trailer_graph, placement, record, overrides)
    }

    /// Runs the graph file `text` as run `label` (its own domain and run directory) with
    /// the loop nodes placed by `placement`, recorded or not; errors unless it completes.
    pub fn run_text(
        &self,
        label: &str,
        text: &str,
        placement: Placement,
        record: bool,
        overrides: Overrides,
    ) -> Result<RunSummary, BenchError> {
        let summary = self.launch_text(label, text, placement, record, overrides)?;
        if summary.end_reason != "completed" {
            return Err(BenchError::Argument(format!(
                "run {label} ended {}; see {}",
                summary.end_reason, summary.run_dir
            )));
        }
        // A node killed before its last stats file would make every figure of the run
        // short (a clock's: 0 steps/s).
        if let Some(n) = summary.nodes.iter().find(|n| !n.counts_are_final()) {
            return Err(BenchError::Argument(format!(
                "run {label}: node {} ended with {} and left {} stats; see {}",
                n.name, n.exit_status, n.stats, summary.run_dir
            )));
        }
        Ok(summary)
    }

    /// [`run_text`](Self::run_text), returning the summary however the run ended.
    pub fn launch_text(
        &self,
        label: &str,
        text: &str,
        placement: Placement,
        record: bool,
        overrides: Overrides,
    ) -> Result<RunSummary, BenchError> {
        let mut file: GraphFile = toml::from_str(text)
            .map_err(|e| BenchError::Argument(format!("graph {label}: {e}")))?;
        if placement != Placement::AsWritten {
            for (i, node) in file.nodes.iter_mut().enumerate() {
                node.cpu = placement.cpu(i).map(|c| toml::Spanned::new(0..0, c));
            }
        }
        let text = toml::to_string(&file).map_err(|e| BenchError::Argument(e.to_string()))?;
        let overrides = Overrides {
            prepend_nodes: if record {
                vec![self.recorder.clone()]
            } else {
                Vec::new()
            },
            ..overrides
        };
        let graph = graph::parse(
            &format!("bench:{label}"),
            &text,
            &overrides,
            self.roles,
            &reflex_runtime::node::usable_cpus(),
        )
        .map_err(|e| BenchError::Argument(e.to_string()))?;
        let opts = LaunchOptions {
            graph,
            domain: Some(domain_of(label)),
            out_dir: Some(self.out.join(label)),
            node_exe: self.node_exe.clone(),
            startup_timeout: Duration::from_secs(30),
            stop_timeout: STOP_TIMEOUT,
            quiet: true,
        };
        launch(&opts).map_err(|e| BenchError::Argument(e.to_string()))
    }
}

/// One lockstep configuration's throughput.
#[derive(Debug, Clone, Serialize)]
pub struct LoopResult {
    /// Where the loop nodes ran (`None`: the in-process loop).
    pub placement: Option<Placement>,
    /// How the nodes waited for samples (`None`: the in-process loop).
    pub wait: Option<WaitStrategy>,
    /// Whether the recorder ran.
    pub recorder: bool,
    /// Whether the recorder also streamed live, to an address with no viewer.
    pub live_sink: bool,
    /// Whether a busy thread shared the loop's core ([`CoreHog`]).
    pub contended: bool,
    /// Whether the recorder's `.rrd` showed every [`DECIMATED_RRD`]th tick only.
    pub rrd_decimated: bool,
    /// Whether the recorder compressed its MCAP with LZ4 (`mcap_compression = "lz4"`)
    /// rather than its default zstd.
    pub mcap_lz4: bool,
    /// Ticks per second of each repetition.
    pub steps_per_s: Vec<f64>,
    /// Their median.
    pub median_steps_per_s: f64,
    /// Median time per tick, µs.
    pub tick_us: f64,
    /// Samples a subscriber (the recorder included) never got, over every topic, summed
    /// over the repetitions.
    pub samples_lost: u64,
    /// CPU time of the loop processes (user and system) per tick, µs, median over the
    /// repetitions: what waiting costs the machine, which the steps/s do not show.
    pub loop_cpu_us_per_tick: Option<f64>,
    /// Context switches of the loop processes per tick, median over the repetitions: on
    /// one core a tick needs one per hand-off, and each one more is a turn given to a node
    /// whose sample was not there yet.
    pub loop_switches_per_tick: Option<f64>,
    /// The recorder's CPU time (all its threads) per message it recorded, µs, median
    /// over the repetitions: 1e6 / this is what one recorder core keeps up with.
    pub recorder_cpu_us_per_message: Option<f64>,
}

/// What a run's processes used, from its summary; start-up not counted.
#[derive(Debug, Clone, Copy)]
struct RunCosts {
    /// CPU of the loop processes per tick, µs.
    loop_cpu_us_per_tick: f64,
    /// Context switches of the loop processes per tick.
    loop_switches_per_tick: f64,
    /// The recorder's CPU per message it recorded, µs, when it ran.
    recorder_cpu_us_per_message: Option<f64>,
}

fn run_costs(s: &RunSummary, recorder: &str) -> RunCosts {
    let loop_nodes = || s.nodes.iter().filter(|n| n.name != recorder);
    let loop_cpu: f64 = loop_nodes().map(|n| n.cpu_running_s).sum();
    let switches: u64 = loop_nodes().map(|n| n.context_switches_running).sum();
    // What the recorder recorded: the topics it subscribed to.
    let messages: u64 = s
        .topics
        .iter()
        .filter(|t| t.subscribers.iter().any(|n| n == recorder))
        .map(|t| t.published)
        .sum();
    let rec = s
        .nodes
        .iter()
        .find(|n| n.name == recorder)
        .filter(|_| messages > 0)
        .map(|n| n.cpu_running_s * 1e6 / messages as f64);
    let ticks = s.ticks.max(1) as f64;
    RunCosts {
        loop_cpu_us_per_tick: loop_cpu * 1e6 / ticks,
        loop_switches_per_tick: switches as f64 / ticks,
        recorder_cpu_us_per_message: rec,
    }
}

/// The floors a lockstep tick is measured against, all on one core in the same run.
#[derive(Debug, Clone, Serialize)]
pub struct LoopBaselines {
    /// Two processes passing a token through one shared word, waiting with `sched_yield`.
    pub handoff_yield: HandoffResult,
    /// The same, waiting with `FUTEX_WAIT`/`FUTEX_WAKE`.
    pub handoff_futex: HandoffResult,
    /// A token going round a ring of as many processes as the loop has, yielding: a
    /// yield may go to a process whose turn it is not, as in the loop.
    pub ring_yield: HandoffResult,
    /// The same ring yielding, its peers forked against the token's order: what a loop
    /// pays whose nodes' rotation on the core is not its data flow's.
    pub ring_yield_reversed: HandoffResult,
    /// The same ring, each process sleeping on its own futex word.
    pub ring_futex: HandoffResult,
    /// Raw iceoryx2 one-way hop of the 1 KiB typed sample, event wake-up, p50 µs.
    pub iceoryx2_typed_us: f64,
    /// Raw iceoryx2 one-way hop, 64 B, event wake-up, p50 µs.
    pub iceoryx2_64_us: f64,
    /// Raw iceoryx2 one-way hop, 64 B, the receiver yield-spinning, p50 µs.
    pub iceoryx2_spin_64_us: f64,
    /// Unix-domain stream socket one-way hop, 64 B, p50 µs.
    pub uds_64_us: f64,
}

/// The two-process hand-off floors, measured again just before each repetition of
/// [`run_loop`]: on the project's VMs they move between minutes as much as the loop does
/// (1.05–1.45 µs for the futex one within a quarter of an hour), so each repetition's
/// per-hop cost is also taken against its own.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct RepetitionFloors {
    /// The shared-word hand-off with `sched_yield`, p50 µs.
    pub handoff_yield_us: f64,
    /// The same with futex wait/wake, p50 µs.
    pub handoff_futex_us: f64,
}

/// The lockstep loop report.
#[derive(Debug, Clone, Serialize)]
pub struct LoopReport {
    /// The CPU model.
    pub cpu: String,
    /// Trials per run.
    pub trials: u32,
    /// Repetitions per configuration.
    pub repetitions: usize,
    /// Every configuration.
    pub results: Vec<LoopResult>,
    /// The floors, measured in the same run.
    pub baselines: LoopBaselines,
    /// The hand-off floors again, one per repetition, in order.
    pub floors_per_repetition: Vec<RepetitionFloors>,
}

/// One lockstep configuration of [`run_loop`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct LoopConfig {
    placement: Placement,
    wait: WaitStrategy,
    record: bool,
    /// Streams live to an address nobody listens on, the worst case for the recorder (it
    /// keeps retrying and dropping).
    live: bool,
    /// A busy thread shares CPU 0 with the loop for the run: another job on the machine.
    contended: bool,
    /// The recorder's `.rrd` shows every [`DECIMATED_RRD`]th tick (the MCAP stays whole).
    decimated: bool,
    /// The recorder compresses its MCAP with LZ4.
    lz4: bool,
}

/// The recorder's `rrd_every` in the decimated configuration.
pub const DECIMATED_RRD: u64 = 10;

impl LoopConfig {
    fn label(&self) -> String {
        let mut s = format!(
            "lockstep, {}, wait = {}",
            self.placement.as_str(),
            self.wait.as_str()
        );
        for (on, what) in [
            (self.record, ", recording"),
            (self.live, ", live sink"),
            (self.contended, ", a busy process on CPU 0"),
            (self.decimated, ", .rrd decimated"),
            (self.lz4, ", MCAP lz4"),
        ] {
            if on {
                s.push_str(what);
            }
        }
        s
    }
}

fn loop_configs(two_cores: bool) -> Vec<LoopConfig> {
    let c = |placement, wait, record, live| LoopConfig {
        placement,
        wait,
        record,
        live,
        contended: false,
        decimated: false,
        lz4: false,
    };
    let contended = |wait| LoopConfig {
        contended: true,
        ..c(Placement::OneCore, wait, false, false)
    };
    use Placement::*;
    use WaitStrategy::*;
    let mut v = vec![
        c(OneCore, Events, false, false),
        c(OneCore, Futex, false, false),
        c(OneCore, Spin, false, false),
        c(OneCore, Events, true, false),
        c(OneCore, Spin, true, false),
        c(OneCore, Spin, true, true),
        LoopConfig {
            decimated: true,
            ..c(OneCore, Spin, true, false)
        },
        LoopConfig {
            lz4: true,
            ..c(OneCore, Spin, true, false)
        },
    ];
    if two_cores {
        v.push(c(Spread, Events, false, false));
        v.push(c(Spread, Futex, false, false));
        v.push(c(Spread, Spin, false, false));
    }
    v.push(c(Unpinned, Spin, false, false));
    v.push(contended(Futex));
    v.push(contended(Spin));
    v
}

/// Samples some subscriber (the recorder included) never got in a run, over all topics.
fn samples_lost(s: &RunSummary) -> u64 {
    s.topics.iter().map(|t| t.lost).sum()
}

/// Lockstep throughput of the trailer graph in every placement and wait strategy, with
/// and without the recorder, and in-process. The configurations alternate within each
/// repetition, so a noisy minute on the VM hits all of them.
pub fn run_loop(
    bench: &GraphBench<'_>,
    (trials, repetitions): (u32, usize),
    baselines: LoopBaselines,
    floor_round_trips: usize,
    mut progress: impl FnMut(&str),
) -> Result<LoopReport, BenchError> {
    let configs = loop_configs(reflex_runtime::node::online_cpus() > 1);
    let mut steps = vec![Vec::new(); configs.len()];
    let mut lost = vec![0u64; configs.len()];
    let mut loop_cpu = vec![Vec::new(); configs.len()];
    let mut switches = vec![Vec::new(); configs.len()];
    let mut recorder_cpu = vec![Vec::new(); configs.len()];
    let mut in_process = Vec::new();
    let mut floors = Vec::new();
    let mut n = 0;
    for rep in 0..repetitions {
        floors.push(measure_floors(floor_round_trips)?);
        for (i, cfg) in configs.iter().enumerate() {
            n += 1;
            let mut overrides = Overrides {
                trials: Some(trials),
                wait: Some(cfg.wait),
                ..Overrides::default()
            };
            let mut recorder = toml::Table::new();
            if cfg.live {
                recorder.insert("live".into(), absent_viewer()?);
            }
            if cfg.decimated {
                recorder.insert(
                    "rrd_every".into(),
                    toml::Value::Integer(DECIMATED_RRD as i64),
                );
            }
            if cfg.lz4 {
                recorder.insert("mcap_compression".into(), "lz4".into());
            }
            if !recorder.is_empty() {
                overrides
                    .builtin_params
                    .insert(bench.recorder.0.clone(), recorder);
            }
            let hog = cfg.contended.then(|| CoreHog::start(0));
            let s = bench.run(&format!("loop{n}"), cfg.placement, cfg.record, overrides);
            drop(hog);
            let s = s?;
            steps[i].push(s.loop_steps_per_s);
            lost[i] += samples_lost(&s);
            let costs = run_costs(&s, &bench.recorder.0);
            loop_cpu[i].push(costs.loop_cpu_us_per_tick);
            switches[i].push(costs.loop_switches_per_tick);
            recorder_cpu[i].extend(costs.recorder_cpu_us_per_message);
            progress(&format!(
                "run {}/{repetitions}, {}: {:.0} steps/s",
                rep + 1,
                cfg.label(),
                s.loop_steps_per_s
            ));
        }
        in_process.push(in_process_steps_per_s(trials));
    }
    let mut results: Vec<LoopResult> = configs
        .iter()
        .zip(steps)
        .zip(lost)
        .zip(loop_cpu.iter().zip(&switches).zip(&recorder_cpu))
        .map(
            |(((cfg, steps), lost), ((loop_cpu, switches), recorder_cpu))| {
                let m = median(&steps);
                let med = |v: &Vec<f64>| (!v.is_empty()).then(|| median(v));
                LoopResult {
                    placement: Some(cfg.placement),
                    wait: Some(cfg.wait),
                    recorder: cfg.record,
                    live_sink: cfg.live,
                    contended: cfg.contended,
                    rrd_decimated: cfg.decimated,
                    mcap_lz4: cfg.lz4,
                    steps_per_s: steps,
                    median_steps_per_s: m,
                    tick_us: 1e6 / m,
                    samples_lost: lost,
                    loop_cpu_us_per_tick: med(loop_cpu),
                    loop_switches_per_tick: med(switches),
                    recorder_cpu_us_per_message: med(recorder_cpu),
                }
            },
        )
        .collect();
    let m = median(&in_process);
    progress(&format!("in one process: {m:.0} steps/s"));
    results.push(LoopResult {
        placement: None,
        wait: None,
        recorder: false,
        live_sink: false,
        contended: false,
        rrd_decimated: false,
        mcap_lz4: false,
        steps_per_s: in_process,
        median_steps_per_s: m,
        tick_us: 1e6 / m,
        samples_lost: 0,
        loop_cpu_us_per_tick: None,
        loop_switches_per_tick: None,
        recorder_cpu_us_per_message: None,
    });
    Ok(LoopReport {
        cpu: crate::suite::cpu_model(),
        trials,
        repetitions,
        results,
        baselines,
        floors_per_repetition: floors,
    })
}

/// Runs `f` with this process (and what it forks) pinned to CPU 0, then back on every
/// CPU: where the floors are measured.
fn on_cpu0<T>(f: impl FnOnce() -> Result<T, BenchError>) -> Result<T, BenchError> {
    let all = reflex_runtime::node::usable_cpus();
    let pin = |cpus: &[usize]| {
        reflex_runtime::node::pin_to_cpus(cpus).map_err(|e| BenchError::Argument(e.to_string()))
    };
    pin(&[0])?;
    let measured = f();
    pin(&all)?;
    measured
}

/// Hand-offs timed per floor: in the run's floors and in each repetition's.
pub fn handoff_round_trips(quick: bool) -> usize {
    if quick { 2_000 } else { 20_000 }
}

/// The [`RepetitionFloors`], `round_trips` hand-offs each.
fn measure_floors(round_trips: usize) -> Result<RepetitionFloors, BenchError> {
    on_cpu0(|| {
        Ok(RepetitionFloors {
            handoff_yield_us: handoff::measure(HandoffWait::Yield, round_trips)?.p50_us,
            handoff_futex_us: handoff::measure(HandoffWait::Futex, round_trips)?.p50_us,
        })
    })
}

/// Measures the [`LoopBaselines`], this process and its peers pinned to CPU 0 (and back
/// on every CPU afterwards). `peer(args, cpu)` builds a hop peer's command.
pub fn measure_baselines(
    quick: bool,
    peer: impl Fn(&HopArgs, usize) -> std::process::Command,
) -> Result<LoopBaselines, BenchError> {
    on_cpu0(|| {
        let iterations = if quick { 200 } else { 2000 };
        let hop = |transport, size| -> Result<f64, BenchError> {
            let args = HopArgs {
                transport,
                size,
                iterations,
                tag: format!("loophop{}{}", std::process::id(), transport.as_str()),
            };
            Ok(crate::hop::run_driver(&args, "same-core", peer(&args, 0))?.p50_us)
        };
        let round_trips = handoff_round_trips(quick);
        Ok(LoopBaselines {
            handoff_yield: handoff::measure(HandoffWait::Yield, round_trips)?,
            handoff_futex: handoff::measure(HandoffWait::Futex, round_trips)?,
            ring_yield: handoff::measure_ring(HandoffWait::Yield, LOOP_PROCESSES, round_trips)?,
            ring_futex: handoff::measure_ring(HandoffWait::Futex, LOOP_PROCESSES, round_trips)?,
            ring_yield_reversed: handoff::measure_ring_forked(
                HandoffWait::Yield,
                LOOP_PROCESSES,
                round_trips,
                ForkOrder::Reversed,
            )?,
            iceoryx2_typed_us: hop(Transport::Iceoryx2Typed, size_of::<BenchSample>())?,
            iceoryx2_64_us: hop(Transport::Iceoryx2, 64)?,
            iceoryx2_spin_64_us: hop(Transport::Iceoryx2Spin, 64)?,
            uds_64_us: hop(Transport::Uds, 64)?,
        })
    })
}

/// Hand-offs on a lockstep tick's critical path in the trailer graph: state to learner,
/// proposal to supervisor, approved command to bridge, applied actuation to the world.
/// (The state also goes to the supervisor, off that path: it waits for the proposal.)
pub const HANDOFFS_PER_TICK: f64 = 4.0;

/// The trailer graph's loop processes: sim, learner, supervisor, bridge.
const LOOP_PROCESSES: usize = 4;

fn loop_name(x: &LoopResult) -> String {
    let Some(p) = x.placement else {
        return "the same components in one process".into();
    };
    let mut s = format!(
        "4 processes, {}, `wait = \"{}\"`",
        p.as_str(),
        x.wait.map_or("", WaitStrategy::as_str)
    );
    let decimated = format!(", `.rrd` every {DECIMATED_RRD}th tick (MCAP whole)");
    for (on, what) in [
        (x.recorder, ", with the recorder"),
        (x.live_sink, " and a live sink (no viewer at the address)"),
        (x.rrd_decimated, decimated.as_str()),
        (x.mcap_lz4, ", MCAP compressed with LZ4"),
        (x.contended, ", a busy process on the same core"),
    ] {
        if on {
            s.push_str(what);
        }
    }
    s
}

/// A thread that keeps one CPU busy until dropped: the other job a robot computer or a
/// shared machine runs beside the loop, which a spinning wait must not lose the core to.
pub struct CoreHog {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl CoreHog {
    /// Starts keeping CPU `cpu` busy.
    pub fn start(cpu: usize) -> Self {
        use std::sync::atomic::Ordering;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let thread = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let _ = reflex_runtime::node::pin_to_cpus(&[cpu]);
                while !stop.load(Ordering::Relaxed) {
                    core::hint::spin_loop();
                }
            })
        };
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for CoreHog {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The lockstep table, the baselines and the per-hop ratios.
pub fn loop_markdown(r: &LoopReport) -> String {
    let find = |wait, record| {
        r.results.iter().find(|x| {
            x.placement == Some(Placement::OneCore)
                && x.wait == Some(wait)
                && x.recorder == record
                && !x.live_sink
                && !x.contended
                && !x.rrd_decimated
                && !x.mcap_lz4
        })
    };
    let base = find(WaitStrategy::Events, false).map_or(f64::NAN, |x| x.median_steps_per_s);
    let mut out = format!(
        "CPU: {}. Trailer graph, lockstep, {} trials per run, median of {} runs (configurations alternating):\n\n\
         | configuration | steps/s | µs per tick | ÷ one core, events | samples lost (all runs) | loop processes' CPU per tick, µs | loop processes' context switches per tick | recorder's CPU per message, µs |\n|---|---|---|---|---|---|---|---|\n",
        r.cpu, r.trials, r.repetitions
    );
    for x in &r.results {
        out.push_str(&format!(
            "| {} | {:.0} | {:.2} | {:.2} | {} | {} | {} | {} |\n",
            loop_name(x),
            x.median_steps_per_s,
            x.tick_us,
            x.median_steps_per_s / base,
            if x.placement.is_some() {
                x.samples_lost.to_string()
            } else {
                "–".into()
            },
            x.loop_cpu_us_per_tick
                .map_or("–".into(), |v| format!("{v:.1}")),
            x.loop_switches_per_tick
                .map_or("–".into(), |v| format!("{v:.2}")),
            x.recorder_cpu_us_per_message
                .map_or("–".into(), |v| format!("{v:.2}")),
        ));
    }
    let b = &r.baselines;
    out.push_str(&format!(
        "\nFloors, one core, same run (one-way, p50 µs): shared-word hand-off with `sched_yield` {:.2}, with futex wait/wake {:.2}; \
         a ring of {LOOP_PROCESSES} processes, per hand-off, yielding {:.2} (forked against the token's order {:.2}), on futexes {:.2}; \
         iceoryx2 64 B with event {:.2}, yield-spinning {:.2}; Unix socket 64 B {:.2}; iceoryx2 1 KiB typed sample with event {:.2}.\n",
        b.handoff_yield.p50_us,
        b.handoff_futex.p50_us,
        b.ring_yield.p50_us,
        b.ring_yield_reversed.p50_us,
        b.ring_futex.p50_us,
        b.iceoryx2_64_us,
        b.iceoryx2_spin_64_us,
        b.uds_64_us,
        b.iceoryx2_typed_us
    ));
    let in_proc = r
        .results
        .iter()
        .find(|x| x.placement.is_none())
        .map_or(0.0, |x| x.tick_us);
    for wait in [
        WaitStrategy::Events,
        WaitStrategy::Futex,
        WaitStrategy::Spin,
    ] {
        if let Some(one) = find(wait, false) {
            let per_hop = (one.tick_us - in_proc) / HANDOFFS_PER_TICK;
            out.push_str(&format!(
                "\nPer hop, one core, `wait = \"{}\"`: ({:.2} − {:.2}) µs / {HANDOFFS_PER_TICK} hand-offs = **{per_hop:.2} µs**: {:.2}× the yield hand-off, {:.2}× the futex hand-off; {:.2}× and {:.2}× the {LOOP_PROCESSES}-process ring's.\n",
                wait.as_str(),
                one.tick_us,
                in_proc,
                per_hop / b.handoff_yield.p50_us,
                per_hop / b.handoff_futex.p50_us,
                per_hop / b.ring_yield.p50_us,
                per_hop / b.ring_futex.p50_us
            ));
            out.push_str(&per_repetition_hops(r, one));
        }
    }
    let busy = |wait| {
        r.results
            .iter()
            .find(|x| x.contended && x.wait == Some(wait))
            .map(|x| x.median_steps_per_s)
    };
    if let (Some(spin), Some(futex)) = (busy(WaitStrategy::Spin), busy(WaitStrategy::Futex)) {
        out.push_str(&format!(
            "\nWith a busy process on the loop's core: `spin` {spin:.0} steps/s, `futex` {futex:.0}: spin ÷ futex = **{:.2}**.\n",
            spin / futex
        ));
    }
    out
}

/// One configuration's per-hop cost in each repetition against the floors measured just
/// before it ([`RepetitionFloors`]), and the medians of those ratios.
fn per_repetition_hops(r: &LoopReport, one: &LoopResult) -> String {
    let in_proc = r.results.iter().find(|x| x.placement.is_none());
    let rows: Vec<(f64, RepetitionFloors)> = one
        .steps_per_s
        .iter()
        .zip(in_proc.map_or(&[][..], |x| &x.steps_per_s))
        .zip(&r.floors_per_repetition)
        .map(|((graph, alone), f)| ((1e6 / graph - 1e6 / alone) / HANDOFFS_PER_TICK, *f))
        .collect();
    if rows.is_empty() {
        return String::new();
    }
    let list = |v: &[f64]| {
        let each: Vec<String> = v.iter().map(|x| format!("{x:.2}")).collect();
        format!("{} (median **{:.2}**)", each.join(", "), median(v))
    };
    let hops: Vec<f64> = rows.iter().map(|(h, _)| *h).collect();
    let by = |floor: fn(&RepetitionFloors) -> f64| -> Vec<f64> {
        rows.iter().map(|(h, f)| h / floor(f)).collect()
    };
    format!(
        "Each repetition against the hand-off floors measured just before it: per hop {} µs; \
         ÷ the yield hand-off {}; ÷ the futex hand-off {}.\n",
        list(&hops),
        list(&by(|f| f.handoff_yield_us)),
        list(&by(|f| f.handoff_futex_us))
    )
}

/// A live sink's address: a free loopback port nobody listens on.
fn absent_viewer() -> Result<toml::Value, BenchError> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|source| BenchError::Io {
            what: "find a free port".into(),
            source,
        })?;
    Ok(toml::Value::String(format!(
        "rerun+http://127.0.0.1:{port}/proxy"
    )))
}

/// The median of `v`.
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    quantile(&s, 0.5)
}

/// The trailer loop in one process: world, learner, supervisor and bridge called
/// directly, the limit the graph approaches. Returns ticks per second.
pub fn in_process_steps_per_s(trials: u32) -> f64 {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let config = reflex_learners::HougenConfig::default();
    let throttle = config.throttle;
    let mut learner = reflex_learners::HougenLearner::new(config, &mut rng);
    let mut lp = reflex_experiments::episode::TrailerLoop::new(
        reflex_trailer::TrailerConfig::default(),
        2,
        throttle,
    );
    let t = Instant::now();
    let mut ticks = 0u64;
    for _ in 0..trials {
        ticks += u64::from(lp.run_trial(&mut learner).ticks);
    }
    ticks as f64 / t.elapsed().as_secs_f64()
}

/// Percentiles in µs.
#[derive(Debug, Clone, Serialize)]
pub struct Spread {
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Maximum.
    pub max_us: f64,
}

fn spread(mut v: Vec<f64>) -> Spread {
    v.sort_by(f64::total_cmp);
    Spread {
        p50_us: quantile(&v, 0.5),
        p99_us: quantile(&v, 0.99),
        max_us: v.last().copied().unwrap_or(f64::NAN),
    }
}

/// One realtime run.
#[derive(Debug, Clone, Serialize)]
pub struct RealtimeResult {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Seconds run.
    pub duration_s: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Deadline misses the clock node counted.
    pub deadline_misses: u64,
    /// |period − nominal| between consecutive `trailer/state` publications.
    pub period_jitter: Spread,
    /// `trailer/state` published → `actuator/applied` published for the same tick.
    pub sensor_to_actuator: Spread,
    /// The run directory (recording and summary).
    pub run_dir: String,
}

/// Reads the run's MCAP: tick period jitter and sensor→actuator latency.
fn timing_from_recording(mcap: &Path, rate_hz: f64) -> Result<(Spread, Spread), BenchError> {
    use reflex_trailer::{TrailerCommand, TrailerState};
    let rec = reflex_recordings::replay::read_recording(mcap)
        .map_err(|e| BenchError::Argument(e.to_string()))?;
    let mut state_ns = std::collections::BTreeMap::new();
    let mut applied_ns = std::collections::BTreeMap::new();
    for m in &rec.messages {
        if let Some(s) = m.get::<TrailerState>() {
            state_ns.insert(s.header.tick, s.header.timestamp_ns);
        } else if let Some(a) = m
            .get::<TrailerCommand>()
            .filter(|_| &*m.topic == "actuator/applied")
        {
            applied_ns
                .entry(a.header.tick)
                .or_insert(a.header.timestamp_ns);
        }
    }
    let period_ns = 1e9 / rate_hz;
    let ticks: Vec<(&u64, &u64)> = state_ns.iter().collect();
    let jitter: Vec<f64> = ticks
        .windows(2)
        .filter(|w| *w[1].0 == *w[0].0 + 1)
        .map(|w| ((*w[1].1 as f64 - *w[0].1 as f64) - period_ns).abs() / 1e3)
        .collect();
    let latency: Vec<f64> = state_ns
        .iter()
        .filter_map(|(tick, s)| applied_ns.get(tick).map(|a| (*a as f64 - *s as f64) / 1e3))
        .collect();
    if jitter.is_empty() || latency.is_empty() {
        return Err(BenchError::Argument(format!(
            "{}: no trailer/state and actuator/applied pairs to time",
            mcap.display()
        )));
    }
    Ok((spread(jitter), spread(latency)))
}

/// The trailer graph in realtime at each rate for `duration_s`, with recording.
pub fn run_realtime(
    bench: &GraphBench<'_>,
    rates: &[f64],
    duration_s: f64,
    mut progress: impl FnMut(&str),
) -> Result<Vec<RealtimeResult>, BenchError> {
    let mut out = Vec::new();
    for (i, &rate) in rates.iter().enumerate() {
        let label = format!("realtime{i}");
        let mut overrides = Overrides {
            mode: Some(reflex_runtime::clock::ClockMode::Realtime),
            rate_hz: Some(rate),
            duration_s: Some(duration_s),
            ..Overrides::default()
        };
        overrides.trials = None;
        let mut file: GraphFile = toml::from_str(bench.trailer_graph)
            .map_err(|e| BenchError::Argument(format!("trailer graph: {e}")))?;
        file.trials = None;
        let text = toml::to_string(&file).map_err(|e| BenchError::Argument(e.to_string()))?;
        let b = GraphBench {
            trailer_graph: &text,
            ..bench.clone()
        };
        let s = b.run(&label, Placement::OneCore, true, overrides)?;
        let (period_jitter, sensor_to_actuator) =
            timing_from_recording(&PathBuf::from(&s.run_dir).join("recording.mcap"), rate)?;
        progress(&format!(
            "realtime {rate} Hz: {} misses, jitter p99 {:.1} µs, sensor→actuator p99 {:.1} µs",
            s.deadline_misses, period_jitter.p99_us, sensor_to_actuator.p99_us
        ));
        out.push(RealtimeResult {
            rate_hz: rate,
            duration_s,
            ticks: s.ticks,
            deadline_misses: s.deadline_misses,
            period_jitter,
            sensor_to_actuator,
            run_dir: s.run_dir,
        });
    }
    Ok(out)
}

/// The realtime table.
pub fn realtime_markdown(r: &[RealtimeResult]) -> String {
    let mut out = String::from(
        "Trailer graph, realtime, loop nodes SCHED_FIFO on CPU 0, recording on; µs, p50 / p99 / max:\n\n\
         | rate | ticks | deadline misses | tick period jitter | sensor → actuator latency |\n|---|---|---|---|---|\n",
    );
    for x in r {
        let f = |s: &Spread| format!("{:.1} / {:.1} / {:.0}", s.p50_us, s.p99_us, s.max_us);
        out.push_str(&format!(
            "| {} Hz, {} s | {} | {} | {} | {} |\n",
            x.rate_hz,
            x.duration_s,
            x.ticks,
            x.deadline_misses,
            f(&x.period_jitter),
            f(&x.sensor_to_actuator)
        ));
    }
    out
}

/// One rate's hot-swaps.
#[derive(Debug, Clone, Serialize)]
pub struct SwapBenchResult {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Swaps requested.
    pub requested: usize,
    /// Swaps that completed (`swapped`).
    pub swapped: usize,
    /// Durations of the completed swaps, ms.
    pub duration_ms: Vec<f64>,
    /// Missed ticks of each swap.
    pub missed_ticks: Vec<u64>,
    /// Deadline misses of the whole run, and its ticks: the background rate.
    pub run_deadline_misses: u64,
    /// Ticks of the whole run.
    pub run_ticks: u64,
    /// The run directory.
    pub run_dir: String,
}

/// The trailer graph in realtime at `rate`, recording on, with `swaps` hand-over swaps of
/// the learner one after another (the same requests `reflex swap learner` sends).
pub fn run_swaps(
    bench: &GraphBench<'_>,
    rates: &[f64],
    swaps: usize,
    mut progress: impl FnMut(&str),
) -> Result<Vec<SwapBenchResult>, BenchError> {
    use reflex_runtime::swap::{SwapCommand, SwapState};
    let mut out = Vec::new();
    for (i, &rate) in rates.iter().enumerate() {
        let label = format!("swap{i}");
        let domain = domain_of(&label);
        let mut file: GraphFile = toml::from_str(bench.trailer_graph)
            .map_err(|e| BenchError::Argument(format!("trailer graph: {e}")))?;
        file.trials = None;
        let text = toml::to_string(&file).map_err(|e| BenchError::Argument(e.to_string()))?;
        let b = GraphBench {
            trailer_graph: &text,
            ..bench.clone()
        };
        // Long enough for every swap (well under a second each) with a second between.
        let duration = 8.0 + 2.0 * swaps as f64;
        let overrides = Overrides {
            mode: Some(reflex_runtime::clock::ClockMode::Realtime),
            rate_hz: Some(rate),
            duration_s: Some(duration),
            ..Overrides::default()
        };
        let (summary, replies) = std::thread::scope(|scope| {
            let run = scope.spawn(|| b.run(&label, Placement::OneCore, true, overrides));
            // The graph is up when its process table answers.
            let deadline = Instant::now() + Duration::from_secs(30);
            let mut up = false;
            while Instant::now() < deadline && !run.is_finished() {
                if reflex_runtime::ps::request(&domain, Duration::from_millis(500))
                    .is_ok_and(|rows| rows.iter().all(|r| r.state == "running"))
                {
                    up = true;
                    break;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            let mut replies = Vec::new();
            if up {
                for _ in 0..swaps {
                    // A second of normal running between swaps, as an operator would.
                    std::thread::sleep(Duration::from_secs(1));
                    let command = SwapCommand {
                        node: "learner".into(),
                        variant: None,
                        exec: None,
                        source: SwapState::Handover,
                    };
                    replies.push(reflex_runtime::swap::request(
                        &domain,
                        &command,
                        Duration::from_secs(30),
                    ));
                }
            }
            let summary = run
                .join()
                .unwrap_or_else(|_| Err(BenchError::Argument("the launch thread panicked".into())));
            (summary, replies)
        });
        let summary = summary?;
        let done: Vec<_> = replies
            .iter()
            .filter_map(|r| r.as_ref().ok())
            .filter(|r| r.outcome == reflex_runtime::swap::SwapOutcome::Swapped)
            .collect();
        let r = SwapBenchResult {
            rate_hz: rate,
            requested: swaps,
            swapped: done.len(),
            duration_ms: done.iter().map(|r| r.duration_ms).collect(),
            missed_ticks: done.iter().map(|r| r.missed_ticks).collect(),
            run_deadline_misses: summary.deadline_misses,
            run_ticks: summary.ticks,
            run_dir: summary.run_dir.clone(),
        };
        progress(&format!(
            "swap at {rate} Hz: {} of {swaps} swapped, missed ticks {:?}",
            r.swapped, r.missed_ticks
        ));
        out.push(r);
    }
    Ok(out)
}

/// The hot-swap table.
pub fn swaps_markdown(r: &[SwapBenchResult]) -> String {
    let mut out = String::from(
        "Trailer graph, realtime, recording on; hand-over swaps of the learner one after another:\n\n\
         | rate | swapped | duration, median (min–max) | missed ticks | the run's deadline misses | expected in the swap windows at the run's rate |\n|---|---|---|---|---|---|\n",
    );
    for x in r {
        let mut d = x.duration_ms.clone();
        d.sort_by(f64::total_cmp);
        let missed: u64 = x.missed_ticks.iter().sum();
        let window_ticks: f64 = d.iter().map(|ms| ms * x.rate_hz / 1000.0).sum();
        let rate = x.run_deadline_misses as f64 / x.run_ticks.max(1) as f64;
        out.push_str(&format!(
            "| {} Hz | {} of {} | {:.0} ms ({:.0}–{:.0}) | {missed} in total ({} of {} swaps with any) | {} in {} ticks | {:.1} |\n",
            x.rate_hz,
            x.swapped,
            x.requested,
            quantile(&d, 0.5),
            d.first().copied().unwrap_or(f64::NAN),
            d.last().copied().unwrap_or(f64::NAN),
            x.missed_ticks.iter().filter(|m| **m > 0).count(),
            x.swapped,
            x.run_deadline_misses,
            x.run_ticks,
            rate * window_ticks
        ));
    }
    out
}
