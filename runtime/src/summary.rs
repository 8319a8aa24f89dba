//! `summary.json`: what a run did. Scripts and later tools rely on these fields; add new
//! ones, never rename or remove existing ones.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// One trial's outcome.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// Trial number, from 1.
    pub trial: u32,
    /// `success`, `failure` or `timeout`.
    pub outcome: String,
    /// Ticks the trial lasted.
    pub ticks: u32,
}

/// One node's fate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeRecord {
    /// Node name.
    pub name: String,
    /// Role, or `exec`.
    pub role: String,
    /// Process id of the last incarnation.
    pub pid: u32,
    /// How the last incarnation ended: `exit 0`, `exit 3`, `signal 9 (SIGKILL)`, `running`.
    pub exit_status: String,
    /// Exit code, when the process exited rather than being killed by a signal.
    pub exit_code: Option<i32>,
    /// Times the node was restarted.
    pub restarts: u32,
    /// Ticks the node handled (from its stats file; 0 if it left none).
    pub ticks_processed: u64,
    /// Ticks the node saw out of order.
    pub tick_gaps: u64,
    /// Samples it never received, summed over its subscriptions.
    pub sequence_gaps: u64,
    /// How it was scheduled: `fifo:80` (realtime loop nodes) or `other`; empty for an
    /// `exec` node that wrote no stats file.
    #[serde(default)]
    pub scheduling: String,
    /// Whether its memory was locked into RAM.
    #[serde(default)]
    pub memory_locked: bool,
    /// Peak resident set size over its incarnations, KiB (0 if it wrote no stats).
    #[serde(default)]
    pub peak_rss_kib: u64,
    /// CPU time, user and system, summed over its incarnations, seconds (as of each
    /// one's last stats file).
    #[serde(default)]
    pub cpu_s: f64,
    /// The part of `cpu_s` after each incarnation reported ready: the node's running cost,
    /// without its start-up.
    #[serde(default)]
    pub cpu_running_s: f64,
    /// The process's context switches after it reported ready, summed over its
    /// incarnations: divided by the ticks, how often a tick hands a shared core over.
    #[serde(default)]
    pub context_switches_running: u64,
    /// Where its counters come from: `exit` (the stats file it wrote as it exited),
    /// `snapshot` (the last one it wrote while running: it was killed, and its counts stop
    /// up to a second short) or `none` (it left no stats file).
    #[serde(default)]
    pub stats: String,
}

impl NodeRecord {
    /// Whether its counts are whole: a role node's come from the stats file it wrote as it
    /// exited (an `exec` node, which writes none, is taken as it is).
    pub fn counts_are_final(&self) -> bool {
        self.role == "exec" || self.stats == "exit"
    }
}

/// One topic's traffic.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopicRecord {
    /// Topic name relative to the domain.
    pub name: String,
    /// Nodes that published it.
    pub publishers: Vec<String>,
    /// Nodes that subscribed to it.
    pub subscribers: Vec<String>,
    /// Samples published.
    pub published: u64,
    /// Samples received, summed over subscribers.
    pub received: u64,
    /// Samples a subscriber never got, summed over subscribers.
    pub lost: u64,
}

/// The whole `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Graph name.
    pub graph: String,
    /// iceoryx2 domain the run used.
    pub domain: String,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// Configured realtime rate (also recorded in lockstep, where it is unused).
    pub rate_hz: f64,
    /// Seed.
    pub seed: u64,
    /// Ticks the clock node published.
    pub ticks: u64,
    /// Trials finished.
    pub trials: u32,
    /// Trials that succeeded.
    pub successes: u32,
    /// `successes / trials` (0 when no trial finished).
    pub success_rate: f64,
    /// Realtime deadline misses (0 in lockstep).
    pub deadline_misses: u64,
    /// Control-loop ticks per second of wall time.
    pub loop_steps_per_s: f64,
    /// `completed`, `interrupted` or `node-failed`.
    pub end_reason: String,
    /// What failed, for `node-failed` (the launcher's message, a full disk included).
    #[serde(default)]
    pub end_message: String,
    /// Wall time from tick 0 to the end, seconds.
    pub wall_time_s: f64,
    /// The run directory.
    pub run_dir: String,
    /// Per-trial outcomes, in order.
    pub trial_outcomes: Vec<TrialRecord>,
    /// Nodes, in start order.
    pub nodes: Vec<NodeRecord>,
    /// Topics, by name.
    pub topics: Vec<TopicRecord>,
    /// Safety interventions by rule name (`clamp`, `stale_command`, ..., the bridge's
    /// `watchdog`), from the nodes' stats files (a restarted node's last incarnation).
    #[serde(default)]
    pub safety_interventions: BTreeMap<String, u64>,
    /// Hot-swaps asked for during the run, in order.
    #[serde(default)]
    pub swaps: Vec<SwapRecord>,
}

/// One hot-swap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwapRecord {
    /// The node swapped.
    pub node: String,
    /// The outgoing process, `node#incarnation`.
    pub from: String,
    /// The incoming process, `node#incarnation (what it is, where its state came from)`.
    pub to: String,
    /// `swapped`, `rolled-back` or `refused`.
    pub outcome: String,
    /// From the request to the supervisor's switch (or to the rollback), ms.
    pub duration_ms: f64,
    /// Ticks the supervisor had no command from the learner in authority, during the swap.
    pub missed_ticks: u64,
    /// What happened.
    pub message: String,
}
