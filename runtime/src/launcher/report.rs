//! The run's summary (`summary.json`): every node's counters over its incarnations, per
//! topic totals and losses, trials and safety interventions.

use std::collections::BTreeMap;
use std::path::Path;

use super::RunEnd;
use super::process::{NodeProcess, describe};
use crate::graph::Graph;
use crate::node::{self, NodeStats};
use crate::summary::{NodeRecord, RunSummary, TopicRecord, TrialRecord};

#[allow(clippy::too_many_arguments)]
pub(super) fn build_summary(
    graph: &Graph,
    domain: &str,
    run_dir: &Path,
    procs: &[NodeProcess],
    launcher: NodeStats,
    trial_outcomes: Vec<TrialRecord>,
    successes: u32,
    wall: f64,
    end: &RunEnd,
) -> RunSummary {
    // Every incarnation of a node (restarts, hot-swaps) left its own stats; a node's
    // counts are their sums.
    let stats: Vec<Option<NodeStats>> = procs
        .iter()
        .map(|p| merge_incarnations(node::read_incarnation_stats(run_dir, &p.name)))
        .collect();
    let clock = stats[graph.clock_node].clone().unwrap_or_default();

    let nodes = procs
        .iter()
        .zip(&stats)
        .map(|(p, stats_of)| {
            let s = stats_of.clone().unwrap_or_default();
            NodeRecord {
                name: p.name.clone(),
                role: p.role.clone(),
                pid: p.pid,
                exit_status: p
                    .last_exit
                    .map(|e| describe(&e))
                    .unwrap_or_else(|| "running".into()),
                exit_code: p.last_exit.and_then(|e| e.code()),
                restarts: p.restarts,
                ticks_processed: s.ticks_processed,
                tick_gaps: s.tick_gaps,
                sequence_gaps: s.received.values().map(|r| r.gaps).sum(),
                scheduling: s.scheduling.clone(),
                memory_locked: s.memory_locked,
                peak_rss_kib: s.peak_rss_kib,
                cpu_s: s.cpu_s,
                cpu_running_s: s.cpu_s - s.cpu_at_ready_s,
                context_switches_running: s
                    .context_switches
                    .saturating_sub(s.context_switches_at_ready),
                stats: match stats_of {
                    None => "none",
                    Some(s) if s.at_exit => "exit",
                    Some(_) => "snapshot",
                }
                .into(),
            }
        })
        .collect();

    let mut safety_interventions: BTreeMap<String, u64> = BTreeMap::new();
    for s in stats.iter().flatten() {
        for (k, n) in &s.counters {
            if let Some(rule) = k.strip_prefix("interventions.") {
                *safety_interventions.entry(rule.to_string()).or_default() += n;
            }
        }
    }
    let mut all: Vec<NodeStats> = stats.into_iter().flatten().collect();
    all.push(launcher);
    let mut by_topic: BTreeMap<String, TopicRecord> = BTreeMap::new();
    for s in &all {
        for (t, n) in &s.published {
            let r = topic_entry(&mut by_topic, t);
            r.publishers.push(s.name.clone());
            r.published += n;
        }
    }
    for s in &all {
        for (t, rs) in &s.received {
            let r = topic_entry(&mut by_topic, t);
            r.subscribers.push(s.name.clone());
            r.received += rs.received;
            r.lost += rs.gaps.max(r.published.saturating_sub(rs.received));
        }
    }
    let trials = trial_outcomes.len() as u32;
    RunSummary {
        swaps: Vec::new(),
        safety_interventions,
        graph: graph.name().to_string(),
        domain: domain.to_string(),
        mode: graph.mode().as_str().to_string(),
        rate_hz: graph.rate_hz(),
        seed: graph.seed(),
        ticks: clock.ticks_processed,
        trials,
        successes,
        success_rate: if trials > 0 {
            successes as f64 / trials as f64
        } else {
            0.0
        },
        deadline_misses: clock.deadline_misses,
        loop_steps_per_s: clock.loop_steps_per_s,
        end_reason: match end {
            RunEnd::Completed => "completed",
            RunEnd::Interrupted => "interrupted",
            RunEnd::NodeFailed(_) => "node-failed",
        }
        .to_string(),
        end_message: match end {
            RunEnd::NodeFailed(msg) => msg.clone(),
            _ => String::new(),
        },
        wall_time_s: wall,
        run_dir: run_dir.display().to_string(),
        trial_outcomes,
        nodes,
        topics: by_topic.into_values().collect(),
    }
}

/// One node's stats over its incarnations: counts summed, the rest from the last.
fn merge_incarnations(all: Vec<NodeStats>) -> Option<NodeStats> {
    let mut it = all.into_iter();
    let mut merged = it.next()?;
    for s in it {
        merged.pid = s.pid;
        merged.incarnation = s.incarnation;
        merged.ticks_processed += s.ticks_processed;
        merged.tick_gaps += s.tick_gaps;
        merged.deadline_misses += s.deadline_misses;
        merged.peak_rss_kib = merged.peak_rss_kib.max(s.peak_rss_kib);
        merged.cpu_s += s.cpu_s;
        merged.cpu_at_ready_s += s.cpu_at_ready_s;
        merged.context_switches += s.context_switches;
        merged.context_switches_at_ready += s.context_switches_at_ready;
        merged.last_tick = s.last_tick.or(merged.last_tick);
        merged.at_exit = s.at_exit;
        if s.loop_steps_per_s > 0.0 {
            merged.loop_steps_per_s = s.loop_steps_per_s;
        }
        for (t, n) in s.published {
            *merged.published.entry(t).or_default() += n;
        }
        for (t, r) in s.received {
            let m = merged.received.entry(t).or_default();
            m.received += r.received;
            m.gaps += r.gaps;
        }
        for (k, n) in s.counters {
            // Interventions add up; state counters (trials learned) are the last word.
            if k.starts_with("interventions.") {
                *merged.counters.entry(k).or_default() += n;
            } else {
                merged.counters.insert(k, n);
            }
        }
    }
    Some(merged)
}

fn topic_entry<'a>(m: &'a mut BTreeMap<String, TopicRecord>, name: &str) -> &'a mut TopicRecord {
    m.entry(name.to_string()).or_insert_with(|| TopicRecord {
        name: name.to_string(),
        publishers: vec![],
        subscribers: vec![],
        published: 0,
        received: 0,
        lost: 0,
    })
}
