//! The soak: the trailer graph in realtime at 1 kHz for many minutes with the recorder on,
//! a learner hot-swap every minute and a SIGKILL of a random loop node every five, and
//! what that leaves behind: deadline misses, lost samples, swaps, restarts, every
//! process's memory and the shared memory at the start and the end, and the recording's
//! message counts against `summary.json`.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use serde::Serialize;

use reflex_runtime::graph::{GraphFile, Overrides, RestartKind, RestartPolicy};
use reflex_runtime::ps::{self, ProcessView};
use reflex_runtime::summary::RunSummary;
use reflex_runtime::swap::{self, SwapCommand, SwapOutcome, SwapState};

use crate::graph_bench::{GraphBench, Placement, domain_of};
use crate::hop::BenchError;

/// What the soak does, and when.
#[derive(Debug, Clone, Serialize)]
pub struct SoakPlan {
    /// How long the graph runs, s.
    pub duration_s: f64,
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// A learner hot-swap this often, s (the first at half the period).
    pub swap_every_s: f64,
    /// A SIGKILL of a random loop node this often, s.
    pub kill_every_s: f64,
    /// Seed of the choice of victims.
    pub seed: u64,
}

impl SoakPlan {
    /// `minutes` at 1 kHz, a swap a minute, a kill every five.
    pub fn full(minutes: f64) -> Self {
        Self {
            duration_s: minutes * 60.0,
            rate_hz: 1000.0,
            swap_every_s: 60.0,
            kill_every_s: 300.0,
            seed: 1,
        }
    }

    /// One minute with everything in it: three swaps and two kills.
    pub fn quick() -> Self {
        Self {
            duration_s: 60.0,
            rate_hz: 1000.0,
            swap_every_s: 20.0,
            kill_every_s: 20.0,
            seed: 1,
        }
    }
}

/// The loop nodes a kill picks from: every one the graph restarts.
pub const VICTIMS: [&str; 3] = ["learner", "supervisor", "bridge"];

/// One node's resident memory near the start (after warm-up) and near the end.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessMemory {
    /// Node name (`launcher` for the process running the launcher: this one).
    pub name: String,
    /// Incarnation and RSS, KiB, at the first sample.
    pub start: (u32, u64),
    /// Incarnation and RSS, KiB, at the last sample.
    pub end: (u32, u64),
}

/// One topic's messages in the recording against `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct TopicCount {
    /// Topic name.
    pub topic: String,
    /// Messages in the MCAP file (its statistics record).
    pub mcap: u64,
    /// Samples published, per `summary.json`.
    pub published: u64,
    /// Samples lost, per `summary.json` (all subscribers).
    pub lost: u64,
}

/// A SIGKILL the soak sent.
#[derive(Debug, Clone, Serialize)]
pub struct Kill {
    /// Seconds into the run.
    pub at_s: f64,
    /// The node.
    pub node: String,
    /// Its incarnation then.
    pub incarnation: u32,
}

/// What the soak measured.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// What it did.
    pub plan: SoakPlan,
    /// How the run ended (`completed` is the only good answer).
    pub end_reason: String,
    /// Ticks.
    pub ticks: u64,
    /// Realtime deadline misses.
    pub deadline_misses: u64,
    /// Samples lost, all topics.
    pub lost: u64,
    /// Hot-swaps asked for, and completed.
    pub swaps_requested: usize,
    /// Completed swaps.
    pub swaps_completed: usize,
    /// The kills.
    pub kills: Vec<Kill>,
    /// Restarts, all nodes, per `summary.json`.
    pub restarts: u32,
    /// Per process.
    pub memory: Vec<ProcessMemory>,
    /// Shared memory in `/dev/shm` at the first and last sample, bytes.
    pub shm_bytes: (u64, u64),
    /// Per topic.
    pub counts: Vec<TopicCount>,
    /// The run directory.
    pub run_dir: String,
}

/// The soak's graph: the built-in trailer graph, unlimited trials, every victim restarted.
fn soak_graph(trailer_graph: &str) -> Result<String, BenchError> {
    let mut file: GraphFile = toml::from_str(trailer_graph)
        .map_err(|e| BenchError::Argument(format!("trailer graph: {e}")))?;
    file.trials = None;
    for node in file.nodes.iter_mut() {
        if VICTIMS.contains(&node.name()) {
            node.restart = RestartPolicy {
                policy: RestartKind::OnFailure,
                max_restarts: 100,
                backoff_ms: 200,
            };
        }
    }
    toml::to_string(&file).map_err(|e| BenchError::Argument(e.to_string()))
}

/// Resident set size of `pid`, KiB.
fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Bytes allocated to the files under `dir`, recursively.
fn allocated_bytes(dir: &Path) -> u64 {
    use std::os::unix::fs::MetadataExt;
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => allocated_bytes(&e.path()),
            Ok(m) => m.blocks() * 512,
            Err(_) => 0,
        })
        .sum()
}

/// Every process's (incarnation, RSS KiB) by name, and the shared memory in use, bytes.
type MemorySample = (BTreeMap<String, (u32, u64)>, u64);

/// Every process's (incarnation, RSS) by name, and the shared memory in use.
fn sample_memory(rows: &[ProcessView]) -> MemorySample {
    let mut by_name: BTreeMap<String, (u32, u64)> = rows
        .iter()
        .filter_map(|r| Some((r.name.clone(), (r.incarnation, rss_kib(r.pid)?))))
        .collect();
    if let Some(own) = rss_kib(std::process::id()) {
        by_name.insert("launcher".into(), (0, own));
    }
    (by_name, allocated_bytes(Path::new("/dev/shm")))
}

/// The next thing the soak does.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Event {
    Swap,
    Kill,
    Sample,
}

/// The plan's events in time order, seconds into the run: swaps, kills, and a memory
/// sample after warm-up, then every 10 s, and just before the end.
fn schedule(plan: &SoakPlan) -> Vec<(f64, Event)> {
    let end = plan.duration_s - 3.0;
    let mut events = Vec::new();
    let mut t = plan.swap_every_s / 2.0;
    while t < end {
        events.push((t, Event::Swap));
        t += plan.swap_every_s;
    }
    let mut t = plan.kill_every_s;
    while t < end {
        // Off the swaps' beat, so a kill never lands inside a hand-over.
        events.push((t + plan.swap_every_s / 4.0, Event::Kill));
        t += plan.kill_every_s;
    }
    // The first memory sample after a minute's warm-up (the recorder's compressors and
    // buffers reach their size in it), a third of the run in quick mode.
    let mut t = (plan.duration_s / 3.0).min(60.0);
    while t < end {
        events.push((t, Event::Sample));
        t += 10.0;
    }
    events.push((end, Event::Sample));
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    events
}

/// What the driver saw while the graph ran.
#[derive(Default)]
struct Observed {
    swaps_requested: usize,
    swaps_completed: usize,
    kills: Vec<Kill>,
    first: Option<MemorySample>,
    last: Option<MemorySample>,
}

/// Drives the plan against the running graph in `domain`; returns when the plan is done
/// or the run ended (`running` says whether it still runs).
fn drive(
    plan: &SoakPlan,
    domain: &str,
    running: impl Fn() -> bool,
    progress: &mut impl FnMut(&str),
) -> Observed {
    let mut seen = Observed::default();
    let deadline = Instant::now() + Duration::from_secs(30);
    while !ps::request(domain, Duration::from_millis(500))
        .is_ok_and(|rows| rows.iter().all(|r| r.state == "running"))
    {
        if Instant::now() > deadline || !running() {
            return seen;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let started = Instant::now();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(plan.seed);
    for (at, event) in schedule(plan) {
        // The driver keeps a schedule: waiting for its next point in time is the job.
        let due = started + Duration::from_secs_f64(at);
        while Instant::now() < due && running() {
            std::thread::sleep((due - Instant::now()).min(Duration::from_millis(200)));
        }
        if !running() {
            break;
        }
        let rows = ps::request(domain, Duration::from_secs(2)).unwrap_or_default();
        match event {
            Event::Swap => {
                seen.swaps_requested += 1;
                let command = SwapCommand {
                    node: "learner".into(),
                    variant: None,
                    exec: None,
                    source: SwapState::Handover,
                };
                let reply = swap::request(domain, &command, Duration::from_secs(30));
                let ok = reply
                    .as_ref()
                    .is_ok_and(|r| r.outcome == SwapOutcome::Swapped);
                seen.swaps_completed += usize::from(ok);
                progress(&format!(
                    "soak {at:.0} s: swap {}",
                    match &reply {
                        Ok(r) => r.outcome.as_str().to_string(),
                        Err(e) => e.to_string(),
                    }
                ));
            }
            Event::Kill => {
                let name = VICTIMS[rng.random_range(0..VICTIMS.len())];
                if let Some(r) = rows.iter().find(|r| r.name == name) {
                    let _ = nix::sys::signal::kill(
                        nix::unistd::Pid::from_raw(r.pid as i32),
                        nix::sys::signal::Signal::SIGKILL,
                    );
                    progress(&format!("soak {at:.0} s: SIGKILL {name}#{}", r.incarnation));
                    seen.kills.push(Kill {
                        at_s: at,
                        node: name.into(),
                        incarnation: r.incarnation,
                    });
                }
            }
            Event::Sample => {
                let sample = sample_memory(&rows);
                if seen.first.is_none() {
                    seen.first = Some(sample.clone());
                }
                seen.last = Some(sample);
            }
        }
    }
    seen
}

/// Messages per topic in the MCAP file, from its statistics record.
fn mcap_counts(path: &Path) -> Result<BTreeMap<String, u64>, BenchError> {
    let io = |source| BenchError::Io {
        what: format!("read {}", path.display()),
        source,
    };
    let bytes = std::fs::read(path).map_err(io)?;
    let summary = mcap::Summary::read(&bytes)
        .map_err(|e| BenchError::Argument(format!("{}: {e}", path.display())))?
        .ok_or_else(|| BenchError::Argument(format!("{}: no summary section", path.display())))?;
    let stats = summary.stats.unwrap_or_default();
    Ok(summary
        .channels
        .values()
        .map(|c| {
            let n = stats
                .channel_message_counts
                .get(&c.id)
                .copied()
                .unwrap_or(0);
            (c.topic.trim_start_matches('/').to_string(), n)
        })
        .collect())
}

fn report(
    plan: &SoakPlan,
    summary: &RunSummary,
    seen: Observed,
    counts: BTreeMap<String, u64>,
) -> SoakReport {
    let (first, shm_start) = seen.first.unwrap_or_default();
    let (last, shm_end) = seen.last.unwrap_or_default();
    let memory = first
        .iter()
        .map(|(name, start)| ProcessMemory {
            name: name.clone(),
            start: *start,
            end: last.get(name).copied().unwrap_or((0, 0)),
        })
        .collect();
    let counts = summary
        .topics
        .iter()
        .filter_map(|t| {
            Some(TopicCount {
                topic: t.name.clone(),
                mcap: *counts.get(&t.name)?,
                published: t.published,
                lost: t.lost,
            })
        })
        .collect();
    SoakReport {
        plan: plan.clone(),
        end_reason: summary.end_reason.clone(),
        ticks: summary.ticks,
        deadline_misses: summary.deadline_misses,
        lost: summary.topics.iter().map(|t| t.lost).sum(),
        swaps_requested: seen.swaps_requested,
        swaps_completed: seen.swaps_completed,
        kills: seen.kills,
        restarts: summary.nodes.iter().map(|n| n.restarts).sum(),
        memory,
        shm_bytes: (shm_start, shm_end),
        counts,
        run_dir: summary.run_dir.clone(),
    }
}

/// Runs the soak.
pub fn run(
    bench: &GraphBench<'_>,
    plan: &SoakPlan,
    mut progress: impl FnMut(&str),
) -> Result<SoakReport, BenchError> {
    let label = "soak";
    let domain = domain_of(label);
    let text = soak_graph(bench.trailer_graph)?;
    let overrides = Overrides {
        mode: Some(reflex_runtime::clock::ClockMode::Realtime),
        rate_hz: Some(plan.rate_hz),
        duration_s: Some(plan.duration_s),
        ..Overrides::default()
    };
    let (summary, seen) = std::thread::scope(|scope| {
        let run =
            scope.spawn(|| bench.launch_text(label, &text, Placement::OneCore, true, overrides));
        let seen = drive(plan, &domain, || !run.is_finished(), &mut progress);
        let summary = run
            .join()
            .unwrap_or_else(|_| Err(BenchError::Argument("the launch thread panicked".into())));
        (summary, seen)
    });
    let summary = summary?;
    let counts = mcap_counts(&Path::new(&summary.run_dir).join("recording.mcap"))?;
    Ok(report(plan, &summary, seen, counts))
}

/// The soak's tables.
pub fn markdown(r: &SoakReport) -> String {
    let mut out = format!(
        "Trailer graph, realtime at {} Hz for {:.0} min, recording on; a learner hot-swap every {:.0} s, a SIGKILL of a random loop node ({}) every {:.0} s. Run ended **{}**.\n\n\
         | ticks | deadline misses | samples lost | swaps completed | kills | restarts | shared memory, start → end |\n|---|---|---|---|---|---|---|\n\
         | {} | {} | {} | {} of {} | {} ({}) | {} | {:.1} → {:.1} MiB |\n\n",
        r.plan.rate_hz,
        r.plan.duration_s / 60.0,
        r.plan.swap_every_s,
        VICTIMS.join(", "),
        r.plan.kill_every_s,
        r.end_reason,
        r.ticks,
        r.deadline_misses,
        r.lost,
        r.swaps_completed,
        r.swaps_requested,
        r.kills.len(),
        r.kills
            .iter()
            .map(|k| format!("{}#{} at {:.0} s", k.node, k.incarnation, k.at_s))
            .collect::<Vec<_>>()
            .join(", "),
        r.restarts,
        r.shm_bytes.0 as f64 / 1048576.0,
        r.shm_bytes.1 as f64 / 1048576.0,
    );
    out.push_str("| process | RSS after a minute (incarnation) | RSS at the end (incarnation) |\n|---|---|---|\n");
    for m in &r.memory {
        out.push_str(&format!(
            "| {} | {:.1} MiB (#{}) | {:.1} MiB (#{}) |\n",
            m.name,
            m.start.1 as f64 / 1024.0,
            m.start.0,
            m.end.1 as f64 / 1024.0,
            m.end.0
        ));
    }
    out.push_str("\n| topic | messages in the MCAP | published (summary.json) | lost (summary.json) |\n|---|---|---|---|\n");
    for c in &r.counts {
        out.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            c.topic, c.mcap, c.published, c.lost
        ));
    }
    out
}
