//! The node side of the runtime: what a node process gets when the launcher starts it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde::{Deserialize, Serialize};

use crate::clock::ClockMode;
use crate::graph::{Graph, NodeSpec};
use crate::role::RoleSpec;
use crate::samples::{ControlCommand, GraphControl, LifecycleState, NodeStatus, Stamped};
use crate::topic::{Topic, TopicError, TopicPublisher, TopicSubscriber};
use crate::topics;

/// Errors while bringing a node up.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The resolved graph file could not be read or parsed.
    #[error("graph file {path}: {reason}")]
    Graph {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The node is not in the graph.
    #[error("node {0:?} is not in the graph")]
    UnknownNode(String),
    /// The node's parameters are invalid.
    #[error("node {node:?}: params: {reason}")]
    Params {
        /// Node name.
        node: String,
        /// Field and problem.
        reason: String,
    },
    /// iceoryx2 refused to create the node.
    #[error("cannot create iceoryx2 node {name:?}: {reason}")]
    Ipc {
        /// Node name.
        name: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// Pinning to the requested CPU failed.
    #[error("cannot pin node {node:?} to cpu {cpu}: {reason}")]
    Affinity {
        /// Node name.
        node: String,
        /// The CPU.
        cpu: usize,
        /// What the kernel said.
        reason: String,
    },
    /// A topic could not be opened.
    #[error(transparent)]
    Topic(#[from] TopicError),
    /// The stats file could not be written.
    #[error("cannot write {path}: {reason}")]
    Stats {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
}

/// Per-topic receive statistics in a node's stats file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReceivedStats {
    /// Samples received.
    pub received: u64,
    /// Samples missing from the publishers' sequence numbers.
    pub gaps: u64,
}

/// What a node reports about itself when it exits: `<run>/nodes/<name>.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeStats {
    /// Node name.
    pub name: String,
    /// Role name (or `exec`).
    pub role: String,
    /// Process id.
    pub pid: u32,
    /// Ticks this node handled.
    pub ticks_processed: u64,
    /// First tick handled.
    pub first_tick: Option<u64>,
    /// Last tick handled.
    pub last_tick: Option<u64>,
    /// Ticks seen more than once or out of order (0 in a healthy run).
    pub tick_gaps: u64,
    /// Clock node only: deadline misses in realtime mode.
    pub deadline_misses: u64,
    /// Clock node only: ticks per second of wall time between tick 0 and the last tick.
    pub loop_steps_per_s: f64,
    /// Samples published, per topic.
    pub published: BTreeMap<String, u64>,
    /// Samples received, per topic.
    pub received: BTreeMap<String, ReceivedStats>,
    /// Role-specific counters, e.g. `interventions.stale_command` for the supervisor.
    #[serde(default)]
    pub counters: BTreeMap<String, u64>,
    /// The process's incarnation (0, then one more per restart or hot-swap).
    #[serde(default)]
    pub incarnation: u32,
    /// How the process was scheduled: `fifo:80` or `other`.
    #[serde(default)]
    pub scheduling: String,
    /// Whether its memory was locked into RAM (realtime loop nodes).
    #[serde(default)]
    pub memory_locked: bool,
    /// How it waited for samples: `events`, `futex`, `spin` (see `reflex_runtime::wait`).
    #[serde(default)]
    pub wait: String,
    /// The process's peak resident set size (`VmHWM`), KiB, when it wrote its stats.
    #[serde(default)]
    pub peak_rss_kib: u64,
    /// CPU time the process had used (user and system, all its threads), seconds, when it
    /// wrote its stats: what a node costs the machine, spinning included.
    #[serde(default)]
    pub cpu_s: f64,
    /// The part of [`cpu_s`](Self::cpu_s) spent before it reported ready (start-up).
    #[serde(default)]
    pub cpu_at_ready_s: f64,
    /// Context switches of the process (voluntary and involuntary, all its threads) when
    /// it wrote its stats: on a shared core, how many times the core changed hands.
    #[serde(default)]
    pub context_switches: u64,
    /// The part of [`context_switches`](Self::context_switches) before it reported ready.
    #[serde(default)]
    pub context_switches_at_ready: u64,
    /// Written as the process exited. `false`: a snapshot taken while it ran (at most
    /// [`STATS_EVERY`] old), all that is left of a process that was killed.
    #[serde(default)]
    pub at_exit: bool,
}

impl NodeStats {
    /// Records what the process has used so far ([`process_usage`]) and its peak RSS.
    fn record_usage(&mut self) {
        let used = process_usage();
        self.peak_rss_kib = peak_rss_kib().unwrap_or(0);
        self.cpu_s = used.cpu_s;
        self.context_switches = used.context_switches;
    }

    /// Records that `tick` was handled, counting out-of-order ticks.
    pub fn tick(&mut self, tick: u64) {
        if let Some(last) = self.last_tick {
            if tick != last + 1 {
                self.tick_gaps += 1;
            }
        } else {
            self.first_tick = Some(tick);
        }
        self.last_tick = Some(tick);
        self.ticks_processed += 1;
    }

    /// Copies a publisher's counters in.
    pub fn record_publisher<T: Stamped>(&mut self, p: &TopicPublisher<T>) {
        self.published.insert(p.topic().to_string(), p.published());
    }

    /// Copies a subscriber's counters in.
    pub fn record_subscriber<T: Stamped>(&mut self, s: &TopicSubscriber<T>) {
        let c = s.counters();
        self.received.insert(
            s.topic().to_string(),
            ReceivedStats {
                received: c.received,
                gaps: c.gaps,
            },
        );
    }
}

/// The command-line interface between launcher and node process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeArgs {
    /// The resolved graph file in the run directory.
    pub graph: PathBuf,
    /// This node's name.
    pub node: String,
    /// The iceoryx2 domain.
    pub domain: String,
    /// The run directory.
    pub run_dir: PathBuf,
}

/// Everything a node's main loop needs.
pub struct NodeContext {
    /// The graph (resolved: overrides applied).
    pub graph: Graph,
    /// This node's index in the graph file; the `source_node` of its samples.
    pub index: u32,
    /// This node's spec.
    pub spec: NodeSpec,
    /// The iceoryx2 domain (topic prefix).
    pub domain: String,
    /// The run directory.
    pub run_dir: PathBuf,
    /// The iceoryx2 node.
    pub ipc: Node<ipc::Service>,
    /// Statistics written at exit.
    pub stats: NodeStats,
    /// 0 for the node's first process in this run, n for its n-th replacement, by a restart
    /// or a hot-swap (from the launcher's `REFLEX_INCARNATION`).
    pub incarnation: u32,
    /// Set when this process is the incoming side of a hot-swap: the hand-over checkpoint
    /// to start from (`REFLEX_SWAP_CHECKPOINT`; empty for a swap without one). The process
    /// runs in shadow mode until the supervisor authorizes it.
    pub swap_checkpoint: Option<PathBuf>,
    status: TopicPublisher<NodeStatus>,
    wait: crate::wait::WaitStrategy,
    started: Instant,
    last_heartbeat: Instant,
    last_snapshot: Instant,
    snapshots: Option<StatsSnapshots>,
}

impl core::fmt::Debug for NodeContext {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("NodeContext")
            .field("node", &self.spec.name())
            .field("index", &self.index)
            .finish()
    }
}

impl NodeContext {
    /// Brings a node up: reads the graph's image (`graph.json`), pins the CPU, creates the
    /// iceoryx2 node and the status publisher. `roles` are this process's, to find its own.
    pub fn start(args: &NodeArgs, roles: &[RoleSpec]) -> Result<Self, NodeError> {
        // First: a SIGTERM from here on ends the node through its loop, stats written.
        crate::wait::catch_termination();
        let path = args.graph.display().to_string();
        let text = std::fs::read_to_string(&args.graph).map_err(|e| NodeError::Graph {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        // The launcher's image of the validated graph: nothing to check again, and no
        // other node's role needed (an exec node is built with its own only).
        let graph = Graph::from_image(&text, roles).map_err(|reason| NodeError::Graph {
            path: path.clone(),
            reason,
        })?;
        let (index, spec) = graph
            .nodes()
            .iter()
            .enumerate()
            .find(|(_, n)| n.name() == args.node)
            .map(|(i, n)| (i, n.clone()))
            .ok_or_else(|| NodeError::UnknownNode(args.node.clone()))?;
        if let Some(cpu) = &spec.cpu {
            pin_to_cpu(*cpu.get_ref()).map_err(|reason| NodeError::Affinity {
                node: args.node.clone(),
                cpu: *cpu.get_ref(),
                reason,
            })?;
        }
        // Before iceoryx2 maps its segments, so that they are locked as they are mapped.
        let memory_locked = graph.realtime_priority(index).is_some()
            && match crate::realtime::lock_memory() {
                Ok(()) => true,
                Err(e) => {
                    crate::log_line!(
                        "{}: warning: cannot lock memory ({e}); page faults may delay ticks",
                        args.node
                    );
                    false
                }
            };
        let ipc = create_ipc_node(&format!("{}/{}", args.domain, args.node))?;
        // Before any publisher opens: each takes the bells it rings from here.
        let doorbells = crate::doorbell::install(&graph);
        let wait = graph.wait_strategy(index);
        let index = index as u32;
        let incarnation: u32 = std::env::var("REFLEX_INCARNATION")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        let status = TopicPublisher::open(&ipc, &args.domain, &topics::GRAPH_STATUS, index)?
            .with_incarnation(incarnation);
        let stats = NodeStats {
            name: args.node.clone(),
            role: spec.role().unwrap_or("exec").to_string(),
            pid: std::process::id(),
            incarnation,
            scheduling: crate::realtime::scheduling_of(0),
            memory_locked,
            wait: match (wait, doorbells) {
                (crate::wait::WaitStrategy::Futex, false) => "futex (no doorbells: polling)".into(),
                (w, _) => w.as_str().into(),
            },
            ..NodeStats::default()
        };
        Ok(Self {
            graph,
            index,
            spec,
            domain: args.domain.clone(),
            run_dir: args.run_dir.clone(),
            ipc,
            stats,
            incarnation,
            swap_checkpoint: std::env::var_os(SWAP_CHECKPOINT_ENV).map(PathBuf::from),
            status,
            wait,
            started: Instant::now(),
            last_heartbeat: Instant::now(),
            last_snapshot: Instant::now(),
            snapshots: None,
        })
    }

    /// Whether the result of a [`crate::wait::wait_set_once`] means the node should stop:
    /// a termination request, which it reports however SIGTERM or SIGINT came, or one seen
    /// since. Any other signal, such as the SIGCONT that resumes a stopped process, is not
    /// a stop.
    pub fn stop_requested(&self, result: &WaitSetRunResult) -> bool {
        *result == WaitSetRunResult::TerminationRequest || crate::wait::termination_latched()
    }

    /// Records that `tick` was handled (see [`NodeStats::tick`]) and, about once a second,
    /// tells the launcher how far the node has got.
    pub fn tick(&mut self, tick: u64) {
        self.stats.tick(tick);
        let now = crate::wait::looked_at();
        if now.saturating_duration_since(self.last_heartbeat) >= HEARTBEAT_EVERY {
            self.last_heartbeat = now;
            // A lost heartbeat only makes `reflex ps` a second staler.
            let ticks = self.stats.ticks_processed;
            let _ = self.report_state(LifecycleState::Running, ticks);
        }
    }

    /// The last tick this node processed, if any.
    pub fn last_tick(&self) -> Option<u64> {
        self.stats.last_tick
    }

    /// Node name.
    pub fn name(&self) -> &str {
        self.spec.name()
    }

    /// Clock mode of the graph.
    pub fn mode(&self) -> ClockMode {
        self.graph.mode()
    }

    /// How this node waits for samples (see [`Graph::wait_strategy`]).
    pub fn wait_strategy(&self) -> crate::wait::WaitStrategy {
        self.wait
    }

    /// The node's params, parsed into the role's config type.
    pub fn params<T: serde::de::DeserializeOwned>(&self) -> Result<T, NodeError> {
        crate::role::parse_params(&self.spec.params()).map_err(|reason| NodeError::Params {
            node: self.name().to_string(),
            reason,
        })
    }

    /// A seed for one random stream of this node, derived from the graph seed and the node
    /// name, so adding a node does not change the others' streams.
    pub fn seed(&self) -> u64 {
        node_seed(self.graph.seed(), self.name())
    }

    /// Opens a publisher on `topic`.
    pub fn publisher<T: Stamped>(&self, topic: &Topic<T>) -> Result<TopicPublisher<T>, NodeError> {
        Ok(
            TopicPublisher::open(&self.ipc, &self.domain, topic, self.index)?
                .with_incarnation(self.incarnation),
        )
    }

    /// Opens a subscriber on `topic`.
    pub fn subscriber<T: Stamped>(
        &self,
        topic: &Topic<T>,
    ) -> Result<TopicSubscriber<T>, NodeError> {
        Ok(TopicSubscriber::open(&self.ipc, &self.domain, topic)?)
    }

    /// Tells the launcher the node is ready for tick 0. Call it after every port is open.
    ///
    /// A realtime loop node raises itself to its `SCHED_FIFO` priority here, once its
    /// start-up work is done; threads it starts afterwards inherit the priority.
    pub fn report_ready(&mut self) -> Result<(), NodeError> {
        if let Some(p) = self.graph.realtime_priority(self.index as usize) {
            if let Err(e) = crate::realtime::set_fifo(0, p) {
                crate::log_line!(
                    "{}: warning: SCHED_FIFO priority {p} refused ({e}); running under the normal scheduler",
                    self.name()
                );
            }
            self.stats.scheduling = crate::realtime::scheduling_of(0);
        }
        let used = process_usage();
        self.stats.cpu_at_ready_s = used.cpu_s;
        self.stats.context_switches_at_ready = used.context_switches;
        self.report(LifecycleState::Ready)
    }

    /// Tells the launcher the node has finished its work.
    pub fn report_done(&mut self) -> Result<(), NodeError> {
        self.report(LifecycleState::Done)
    }

    fn report(&mut self, state: LifecycleState) -> Result<(), NodeError> {
        let ticks = self.stats.ticks_processed;
        self.report_state(state, ticks)
    }

    /// Reports `state` to the launcher with `value` in `ticks_processed` (for
    /// [`LifecycleState::Authorized`], the first tick under the new authority).
    pub fn report_state(&mut self, state: LifecycleState, value: u64) -> Result<(), NodeError> {
        let status = NodeStatus {
            node_index: self.index,
            state: state as u32,
            ticks_processed: value,
            ..NodeStatus::default()
        };
        let tick = self.stats.last_tick.unwrap_or(0);
        self.status.publish(tick, status)?;
        Ok(())
    }

    /// Blocks until the launcher publishes `Start`. Returns `false` if the node was asked to
    /// terminate first.
    pub fn wait_for_start(
        &self,
        control: &TopicSubscriber<GraphControl>,
    ) -> Result<bool, NodeError> {
        let ws = waitset()?;
        let _guard = ws
            .attach_notification(control.listener())
            .map_err(ipc_err)?;
        loop {
            let mut started = false;
            // Any command implies the start: a node restarted after a hot-swap finds the
            // swap's `Authorize` as the topic's last message, not `Start`.
            control.drain(|c| started |= c.command >= ControlCommand::Start as u32)?;
            if started {
                return Ok(true);
            }
            match crate::wait::wait_set_once(&ws, None, |_| CallbackProgression::Continue) {
                Ok(r) if self.stop_requested(&r) => {
                    return Ok(false);
                }
                Ok(_) => {}
                Err(e) => return Err(ipc_err(e)),
            }
        }
    }

    /// Blocks until the node is asked to terminate (SIGTERM/SIGINT from the launcher).
    pub fn wait_for_termination(
        &self,
        control: &TopicSubscriber<GraphControl>,
    ) -> Result<(), NodeError> {
        let ws = waitset()?;
        let _guard = ws
            .attach_notification(control.listener())
            .map_err(ipc_err)?;
        loop {
            control.drain(|_| {})?;
            match crate::wait::wait_set_once(&ws, None, |_| CallbackProgression::Continue) {
                Ok(r) if self.stop_requested(&r) => {
                    return Ok(());
                }
                Ok(_) => {}
                Err(e) => return Err(ipc_err(e)),
            }
        }
    }

    /// Seconds since the node started.
    pub fn uptime_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Steps out of the control loop's way before shutting down: back to the normal
    /// scheduler and onto the CPUs the graph leaves free. A process's exit (unmapping its
    /// shared memory, freeing locked pages) can take milliseconds in the kernel; at the
    /// loop's priority on the loop's CPU that is a missed tick, as when a hot-swapped
    /// learner retires. Idempotent; `write_stats` calls it too.
    pub fn leave_loop(&self) {
        if self.graph.realtime_priority(self.index as usize).is_some() {
            crate::realtime::set_normal_for_this_thread();
            if let Some(free) = cpus_left_free(&self.graph) {
                let _ = pin_to_cpus(&free);
            }
        }
    }

    /// About every [`STATS_EVERY`]: hands a copy of the statistics, completed by `fill`
    /// (the ports' counters), to a thread that writes it as the stats file, off the loop.
    /// A process that is SIGKILLed never writes its last; the launcher then reads this.
    pub fn snapshot_stats(&mut self, fill: impl FnOnce(&mut NodeStats)) {
        let now = crate::wait::looked_at();
        if now.saturating_duration_since(self.last_snapshot) < STATS_EVERY {
            return;
        }
        self.last_snapshot = now;
        let mut stats = self.stats.clone();
        stats.record_publisher(&self.status);
        fill(&mut stats);
        if self.snapshots.is_none() {
            let free = cpus_left_free(&self.graph);
            self.snapshots = StatsSnapshots::spawn(self.run_dir.clone(), free);
        }
        if let Some(s) = &self.snapshots {
            s.offer(stats);
        }
    }

    /// Writes the stats file (atomically: a reader never sees half a file), at exit.
    pub fn write_stats(&mut self) -> Result<(), NodeError> {
        // The last snapshot lands first, so this file is the one that stays.
        if let Some(s) = self.snapshots.take() {
            s.close();
        }
        self.leave_loop();
        let s = &self.status;
        self.stats.record_publisher(s);
        self.stats.record_usage();
        crate::doorbell::record(&mut self.stats.counters);
        crate::wait::record(&mut self.stats.counters);
        self.stats.at_exit = true;
        write_stats_file(&self.run_dir, &self.stats)
    }
}

/// What this process has used so far, over all its threads (`getrusage`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ProcessUsage {
    /// CPU time, user and system, seconds.
    pub cpu_s: f64,
    /// Context switches, voluntary and involuntary.
    pub context_switches: u64,
}

/// This process's [`ProcessUsage`]; zero where the kernel refuses to say.
pub fn process_usage() -> ProcessUsage {
    let mut u = core::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage fills the struct it is given; RUSAGE_SELF is always valid.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, u.as_mut_ptr()) } != 0 {
        return ProcessUsage::default();
    }
    // SAFETY: initialised by the successful call above (and zeroed before it).
    let u = unsafe { u.assume_init() };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    ProcessUsage {
        cpu_s: secs(u.ru_utime) + secs(u.ru_stime),
        context_switches: (u.ru_nvcsw.max(0) + u.ru_nivcsw.max(0)) as u64,
    }
}

/// This process's peak resident set size, KiB (`VmHWM` in `/proc/self/status`); `None`
/// where the kernel does not say.
pub fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The seed of node `node`'s random stream in a graph seeded with `graph_seed`: FNV-1a of
/// the name mixed with the graph seed. In-process experiments use it to reproduce a
/// graph's random streams exactly.
pub fn node_seed(graph_seed: u64, node: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in node.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h ^ graph_seed.wrapping_mul(0x9e37_79b9_7f4a_7c15)
}

/// A new `WaitSet` that returns on SIGINT/SIGTERM.
pub fn waitset() -> Result<WaitSet<ipc::Service>, NodeError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(ipc_err)
}

/// Wraps an iceoryx2 error met while waiting.
pub fn ipc_err(e: impl core::fmt::Debug) -> NodeError {
    NodeError::Ipc {
        name: "waitset".into(),
        reason: format!("{e:?}"),
    }
}

/// How often a node reports its progress to the launcher.
pub const HEARTBEAT_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// The environment variable that marks a process as the incoming side of a hot-swap and
/// names its hand-over checkpoint (empty: start fresh).
pub const SWAP_CHECKPOINT_ENV: &str = "REFLEX_SWAP_CHECKPOINT";

/// Where a node's stats file lives in a run directory.
pub fn stats_path(run_dir: &Path, node: &str) -> PathBuf {
    run_dir.join("nodes").join(format!("{node}.json"))
}

/// Where incarnation `incarnation` of a node writes its stats: `nodes/<node>.json` for the
/// first, `nodes/<node>.<incarnation>.json` for restarts and hot-swaps, so none is lost.
pub fn incarnation_stats_path(run_dir: &Path, node: &str, incarnation: u32) -> PathBuf {
    if incarnation == 0 {
        stats_path(run_dir, node)
    } else {
        run_dir
            .join("nodes")
            .join(format!("{node}.{incarnation}.json"))
    }
}

/// Every stats file of `node` in a run directory, first incarnation first.
pub fn read_incarnation_stats(run_dir: &Path, node: &str) -> Vec<NodeStats> {
    let read = |p: &Path| -> Option<NodeStats> {
        serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
    };
    let mut all: Vec<NodeStats> = read(&stats_path(run_dir, node)).into_iter().collect();
    let mut later: Vec<NodeStats> = std::fs::read_dir(run_dir.join("nodes"))
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_prefix(node)
                .and_then(|r| r.strip_prefix('.'))
                .and_then(|r| r.strip_suffix(".json"))
                .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
        })
        .filter_map(|e| read(&e.path()))
        .collect();
    later.sort_by_key(|s| s.incarnation);
    all.extend(later);
    all
}

/// How often a running node's stats file is brought up to date: the counters of a process
/// that was SIGKILLed are at most this old.
pub const STATS_EVERY: Duration = Duration::from_secs(1);

/// The thread that writes a running node's stats snapshots, at the normal scheduler and
/// off the loop's CPUs.
struct StatsSnapshots {
    tx: std::sync::mpsc::SyncSender<NodeStats>,
    thread: std::thread::JoinHandle<()>,
}

impl StatsSnapshots {
    fn spawn(run_dir: PathBuf, free_cpus: Option<Vec<usize>>) -> Option<Self> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<NodeStats>(1);
        let thread = std::thread::Builder::new()
            .name("stats-snapshots".into())
            .spawn(move || {
                crate::wait::leave_termination_to_other_threads();
                crate::realtime::set_normal_for_this_thread();
                if let Some(free) = free_cpus {
                    let _ = pin_to_cpus(&free);
                }
                let mut failed = false;
                for mut stats in rx {
                    stats.record_usage();
                    // A full disk costs the snapshot, never the node; said once.
                    if let Err(e) = write_stats_file_via(&run_dir, &stats, "snapshot.tmp") {
                        if !failed {
                            crate::log_line!("{}: stats snapshot not written: {e}", stats.name);
                        }
                        failed = true;
                    }
                }
            })
            .ok()?;
        Some(Self { tx, thread })
    }

    /// Queues `stats` unless the previous snapshot is still being written.
    fn offer(&self, stats: NodeStats) {
        let _ = self.tx.try_send(stats);
    }

    /// Waits for the queued snapshot to be written.
    fn close(self) {
        drop(self.tx);
        let _ = self.thread.join();
    }
}

fn write_stats_file(run_dir: &Path, stats: &NodeStats) -> Result<(), NodeError> {
    write_stats_file_via(run_dir, stats, "json.tmp")
}

/// Writes the stats file through a temporary file with extension `tmp`, renamed over it.
fn write_stats_file_via(run_dir: &Path, stats: &NodeStats, tmp: &str) -> Result<(), NodeError> {
    let path = incarnation_stats_path(run_dir, &stats.name, stats.incarnation);
    let err = |e: &dyn core::fmt::Display| NodeError::Stats {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(&e))?;
    }
    let tmp = path.with_extension(tmp);
    let text = serde_json::to_string_pretty(stats).map_err(|e| err(&e))?;
    std::fs::write(&tmp, text).map_err(|e| err(&e))?;
    std::fs::rename(&tmp, &path).map_err(|e| err(&e))
}

/// Creates an iceoryx2 node with reflex's settings. Signal handling stays on, so a
/// `WaitSet` returns on SIGINT/SIGTERM and the node can shut down cleanly.
pub fn create_ipc_node(name: &str) -> Result<Node<ipc::Service>, NodeError> {
    let node_name = NodeName::new(name).map_err(|e| NodeError::Ipc {
        name: name.to_string(),
        reason: format!("{e:?}"),
    })?;
    let config = crate::ipc_config::ipc_config().map_err(|e| NodeError::Ipc {
        name: name.to_string(),
        reason: e.to_string(),
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| NodeError::Ipc {
            name: name.to_string(),
            reason: format!("{e:?}"),
        })
}

/// How many CPUs this process may run on (its affinity, and any CPU quota).
pub fn online_cpus() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// The CPUs this process may run on, by number: its affinity mask. A container's cpuset
/// of {2, 3} gives 2 and 3, not 0 and 1; a CPU quota does not narrow it, since a quota
/// limits time, not which CPUs.
pub fn usable_cpus() -> Vec<usize> {
    use nix::sched::{CpuSet, sched_getaffinity};
    use nix::unistd::Pid;
    match sched_getaffinity(Pid::from_raw(0)) {
        Ok(set) => (0..CpuSet::count())
            .filter(|&c| set.is_set(c).unwrap_or(false))
            .collect(),
        Err(_) => (0..online_cpus()).collect(),
    }
}

fn pin_to_cpu(cpu: usize) -> Result<(), String> {
    pin_to_cpus(&[cpu])
}

/// Restricts the calling thread, and every thread it starts afterwards, to `cpus`.
pub fn pin_to_cpus(cpus: &[usize]) -> Result<(), String> {
    use nix::sched::{CpuSet, sched_setaffinity};
    use nix::unistd::Pid;
    let mut set = CpuSet::new();
    for &cpu in cpus {
        set.set(cpu).map_err(|e| e.to_string())?;
    }
    sched_setaffinity(Pid::from_raw(0), &set).map_err(|e| e.to_string())
}

/// The CPUs no node of the graph is pinned to, when the graph pins some and leaves some
/// free: where background work (the recorder) keeps out of the control loop's way.
pub fn cpus_left_free(graph: &Graph) -> Option<Vec<usize>> {
    let pinned: Vec<usize> = graph
        .nodes()
        .iter()
        .filter_map(|n| n.cpu.as_ref().map(|c| *c.get_ref()))
        .collect();
    if pinned.is_empty() {
        return None;
    }
    let free: Vec<usize> = usable_cpus()
        .into_iter()
        .filter(|c| !pinned.contains(c))
        .collect();
    (!free.is_empty()).then_some(free)
}

/// Removes the iceoryx2 resources of nodes that died without cleaning up (SIGKILL, power
/// loss). Returns how many dead nodes were cleaned.
pub fn remove_dead_nodes() -> usize {
    let mut cleaned = 0;
    let Ok(config) = crate::ipc_config::ipc_config() else {
        return 0;
    };
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let iceoryx2::prelude::NodeState::<ipc::Service>::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    });
    cleaned
}
