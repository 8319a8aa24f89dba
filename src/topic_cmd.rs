//! `reflex topic list|echo|hz`: a running graph's streams, seen from another terminal.
//!
//! Every command first asks the graph's launcher for its process table (`graph/ps`), so
//! with nothing running in the domain it says so at once instead of waiting on an empty
//! topic. Samples are read with subscribers of their own: the graph's nodes do not notice
//! beyond one more subscriber on the topic.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use reflex_runtime::graph::GraphTopic;
use reflex_runtime::iceoryx2::prelude::*;
use reflex_runtime::iceoryx2::waitset::WaitSetRunResult;
use reflex_runtime::node::create_ipc_node;
use reflex_runtime::raw_topic::{RawSubscriber, read_header};
use reflex_runtime::topic::RECORDER_BUFFER;
use serde::Serialize;

/// `reflex topic ...`.
#[derive(clap::Subcommand, Clone)]
pub enum TopicCmd {
    /// Every stream of the running graph: type, publishers, subscribers, measured rate.
    List(ListArgs),
    /// Print a topic's samples as they arrive, decoded.
    Echo(EchoArgs),
    /// Measure a topic's rate and the jitter of its sample intervals.
    Hz(HzArgs),
    /// The topic catalogue of this binary's roles, as Markdown (what `docs/topics.md` holds).
    Catalogue,
}

#[derive(clap::Args, Clone)]
pub struct ListArgs {
    /// The running graph's iceoryx2 domain (its `--domain`, by default the graph name).
    #[arg(long, default_value = "trailer")]
    domain: String,
    /// Seconds to count samples for the rate column.
    #[arg(long, default_value_t = 1.0)]
    window: f64,
    /// One JSON array instead of a table.
    #[arg(long)]
    json: bool,
    /// Also list the graph's topics nobody publishes on now.
    #[arg(long)]
    all: bool,
}

#[derive(clap::Args, Clone)]
pub struct EchoArgs {
    /// The topic, relative to the domain (e.g. `trailer/state`).
    topic: String,
    /// The running graph's iceoryx2 domain.
    #[arg(long, default_value = "trailer")]
    domain: String,
    /// Stop after this many samples.
    #[arg(long)]
    count: Option<u64>,
    /// One JSON object per line (the ROS 2 message's fields) instead of indented blocks.
    #[arg(long)]
    json: bool,
    /// Give up (exit 3) after this many seconds without a sample.
    #[arg(long)]
    timeout: Option<f64>,
}

#[derive(clap::Args, Clone)]
pub struct HzArgs {
    /// The topic, relative to the domain.
    topic: String,
    /// The running graph's iceoryx2 domain.
    #[arg(long, default_value = "trailer")]
    domain: String,
    /// Intervals the statistics cover (the newest ones).
    #[arg(long, default_value_t = 1000)]
    window: usize,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Print one JSON object per report instead of text.
    #[arg(long)]
    json: bool,
}

/// The running graph's topics with their types, from the table its launcher wrote to
/// the run directory; errors unless a launcher answers in `domain` (the error says how to
/// start one). Streams of types this binary was not built with read the same.
pub(crate) fn graph_topics(domain: &str) -> anyhow::Result<Vec<GraphTopic>> {
    let table = reflex_runtime::ps::request_table(domain, Duration::from_secs(3))?;
    let path = table.run_dir.join(reflex_runtime::launcher::TOPICS_FILE);
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "cannot read the running graph's topic table {}",
            path.display()
        )
    })?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a topic table", path.display()))
}

/// The topic `name` of the running graph (the error lists the graph's topics).
fn find<'a>(graph: &'a [GraphTopic], name: &str) -> anyhow::Result<&'a GraphTopic> {
    graph.iter().find(|t| t.name == name).ok_or_else(|| {
        let all: Vec<&str> = graph.iter().map(|t| t.name.as_str()).collect();
        anyhow::anyhow!(
            "unknown topic {name:?}; the running graph's topics are {}",
            all.join(", ")
        )
    })
}

fn subscribe(
    node: &Node<ipc::Service>,
    domain: &str,
    t: &GraphTopic,
    buffer: usize,
    polled: bool,
) -> anyhow::Result<RawSubscriber> {
    Ok(RawSubscriber::open_described(
        node, domain, &t.spec, &t.message, buffer, polled,
    )?)
}

/// A subscriber counting samples, for `list`.
struct Counter {
    subscriber: RawSubscriber,
    link: Vec<String>,
    samples: u64,
    first_ns: Option<u64>,
    last_ns: u64,
}

impl Counter {
    fn poll(&mut self) -> anyhow::Result<()> {
        let (mut n, mut first, mut last) = (0u64, None, 0u64);
        self.subscriber.drain(|b| {
            let ns = read_header(b).unwrap_or_default().timestamp_ns;
            n += 1;
            first.get_or_insert(ns);
            last = ns;
        })?;
        self.samples += n;
        if n > 0 {
            self.first_ns = self.first_ns.or(first);
            self.last_ns = last;
        }
        Ok(())
    }

    fn row(&self, window: f64) -> TopicRow {
        // From the samples' own timestamps when there are two or more: not skewed by when
        // this tool happened to read them.
        let rate_hz = match self.first_ns {
            Some(first) if self.samples >= 2 && self.last_ns > first => {
                (self.samples - 1) as f64 / ((self.last_ns - first) as f64 * 1e-9)
            }
            _ => self.samples as f64 / window,
        };
        TopicRow {
            link: self.link.join(", "),
            name: self.subscriber.topic().to_string(),
            type_name: self.subscriber.message_type().type_name.clone(),
            publishers: self.subscriber.publisher_count(),
            // Not counting this tool's own subscriber.
            subscribers: self.subscriber.subscriber_count().saturating_sub(1),
            samples: self.samples,
            rate_hz,
        }
    }
}

/// One line of `reflex topic list`.
#[derive(Debug, Clone, Serialize)]
struct TopicRow {
    name: String,
    type_name: String,
    /// How it crosses to another host (`export`, `import`), empty if it stays here.
    link: String,
    publishers: usize,
    subscribers: usize,
    samples: u64,
    rate_hz: f64,
}

fn list(a: ListArgs) -> anyhow::Result<ExitCode> {
    if !(a.window.is_finite() && a.window > 0.0) {
        bail!(
            "--window {}: must be a positive number of seconds",
            a.window
        );
    }
    let graph = graph_topics(&a.domain)?;
    let node = create_ipc_node(&format!("{}/topic-list", a.domain))?;
    let mut counters = Vec::new();
    for t in &graph {
        counters.push(Counter {
            subscriber: subscribe(&node, &a.domain, t, RECORDER_BUFFER, true)?,
            link: t.link.clone(),
            samples: 0,
            first_ns: None,
            last_ns: 0,
        });
    }
    // Polled at 200 Hz: the 1024-deep buffers hold 5 ms of any reflex stream.
    let end = Instant::now() + Duration::from_secs_f64(a.window);
    while Instant::now() < end {
        for c in &mut counters {
            c.poll()?;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let rows: Vec<TopicRow> = counters
        .iter()
        .map(|c| c.row(a.window))
        .filter(|r| a.all || r.publishers > 0)
        .collect();
    if a.json {
        println!("{}", serde_json::to_string(&rows)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{:<20} {:<26} {:>4} {:>4} {:>10}  LINK",
        "TOPIC", "TYPE", "PUBS", "SUBS", "RATE (Hz)"
    );
    for r in rows {
        println!(
            "{:<20} {:<26} {:>4} {:>4} {:>10.1}  {}",
            r.name, r.type_name, r.publishers, r.subscribers, r.rate_hz, r.link
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Waits up to `limit` on `ws`; `Ok(false)` when Ctrl-C or SIGTERM asked to stop.
fn wait(
    ws: &WaitSet<ipc::Service>,
    node: &Node<ipc::Service>,
    limit: Duration,
) -> anyhow::Result<bool> {
    match ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, limit) {
        Ok(WaitSetRunResult::TerminationRequest) => Ok(false),
        Ok(WaitSetRunResult::Interrupt) => Ok(node.wait(Duration::ZERO).is_ok()),
        Ok(_) => Ok(true),
        Err(e) => bail!("wait: {e:?}"),
    }
}

/// A subscriber woken by its publishers, and the wait set it is attached to.
fn listening(
    node: &Node<ipc::Service>,
    domain: &str,
    t: &GraphTopic,
) -> anyhow::Result<(RawSubscriber, WaitSet<ipc::Service>)> {
    let sub = subscribe(node, domain, t, t.spec.subscriber_buffer.max(64), false)?;
    let ws = reflex_runtime::node::waitset()?;
    Ok((sub, ws))
}

fn echo(node: &Node<ipc::Service>, a: &EchoArgs, e: &GraphTopic) -> anyhow::Result<ExitCode> {
    let (sub, ws) = listening(node, &a.domain, e)?;
    let _guard = ws
        .attach_notification(sub.listener().expect("a listening subscriber"))
        .map_err(|e| anyhow::anyhow!("wait set: {e:?}"))?;
    let ty = &e.message;
    let timeout = a.timeout.map(Duration::from_secs_f64);
    let mut printed = 0u64;
    let mut last = Instant::now();
    loop {
        let mut failed = None;
        sub.drain(|b| {
            if a.count.is_some_and(|c| printed >= c) {
                return;
            }
            let value = reflex_runtime::message::json::to_json(ty, b);
            let text = if a.json {
                serde_json::to_string(&value)
            } else {
                serde_json::to_string_pretty(&value).map(|t| format!("{t}\n---"))
            };
            match text {
                Ok(t) => println!("{t}"),
                Err(e) => failed = Some(e),
            }
            printed += 1;
            last = Instant::now();
        })?;
        if let Some(err) = failed {
            bail!("cannot encode a {} sample: {err}", e.name);
        }
        if a.count.is_some_and(|c| printed >= c) {
            return Ok(ExitCode::SUCCESS);
        }
        let left = match timeout {
            Some(t) => {
                let left = t.saturating_sub(last.elapsed());
                if left.is_zero() {
                    eprintln!(
                        "reflex topic echo: no sample on {} for {:.1} s",
                        e.name,
                        t.as_secs_f64()
                    );
                    return Ok(ExitCode::from(3));
                }
                left
            }
            None => Duration::from_secs(1),
        };
        if !wait(&ws, node, left)? {
            return Ok(ExitCode::SUCCESS);
        }
    }
}

/// The rate and interval statistics of a window of sample timestamps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IntervalStats {
    /// Samples per second (1 / mean interval).
    pub rate_hz: f64,
    /// Shortest interval, s.
    pub min_s: f64,
    /// Longest interval, s.
    pub max_s: f64,
    /// Standard deviation of the intervals, s.
    pub std_dev_s: f64,
    /// Intervals in the window.
    pub window: usize,
}

/// Statistics of the intervals between consecutive timestamps (ns); `None` with fewer
/// than two.
pub fn interval_stats(timestamps_ns: &[u64]) -> Option<IntervalStats> {
    if timestamps_ns.len() < 2 {
        return None;
    }
    let d: Vec<f64> = timestamps_ns
        .windows(2)
        .map(|w| w[1].saturating_sub(w[0]) as f64 * 1e-9)
        .collect();
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    Some(IntervalStats {
        rate_hz: if mean > 0.0 { 1.0 / mean } else { 0.0 },
        min_s: d.iter().copied().fold(f64::INFINITY, f64::min),
        max_s: d.iter().copied().fold(0.0, f64::max),
        std_dev_s: var.sqrt(),
        window: d.len(),
    })
}

fn hz(node: &Node<ipc::Service>, a: &HzArgs, e: &GraphTopic) -> anyhow::Result<ExitCode> {
    let (sub, ws) = listening(node, &a.domain, e)?;
    let _guard = ws
        .attach_notification(sub.listener().expect("a listening subscriber"))
        .map_err(|e| anyhow::anyhow!("wait set: {e:?}"))?;
    let name = e.name.as_str();
    let end = a
        .duration
        .map(|d| Instant::now() + Duration::from_secs_f64(d));
    let mut stamps: std::collections::VecDeque<u64> = Default::default();
    let mut next_report = Instant::now() + Duration::from_secs(1);
    loop {
        sub.drain(|b| {
            stamps.push_back(read_header(b).unwrap_or_default().timestamp_ns);
            while stamps.len() > a.window + 1 {
                stamps.pop_front();
            }
        })?;
        let now = Instant::now();
        let done = end.is_some_and(|e| now >= e);
        if now >= next_report || done {
            next_report = now + Duration::from_secs(1);
            let v: Vec<u64> = stamps.iter().copied().collect();
            let lost = sub.counters().gaps;
            match interval_stats(&v) {
                Some(s) if a.json => {
                    println!(
                        "{}",
                        serde_json::json!({"topic": name, "stats": s, "lost": lost})
                    )
                }
                Some(s) => println!(
                    "{name}: average rate {:.3} Hz\n  min {:.6} s, max {:.6} s, std dev {:.6} s, window {}, lost {lost}",
                    s.rate_hz, s.min_s, s.max_s, s.std_dev_s, s.window
                ),
                None => eprintln!("{name}: no new samples"),
            }
        }
        if done {
            return Ok(ExitCode::SUCCESS);
        }
        let limit = next_report.saturating_duration_since(Instant::now());
        let limit = end.map_or(limit, |e| {
            limit.min(e.saturating_duration_since(Instant::now()))
        });
        if !wait(&ws, node, limit)? {
            return Ok(ExitCode::SUCCESS);
        }
    }
}

/// Runs `reflex topic ...`.
pub fn run(cmd: TopicCmd, roles: &[reflex_runtime::role::RoleSpec]) -> anyhow::Result<ExitCode> {
    reflex_runtime::iceoryx2::prelude::set_log_level(
        reflex_runtime::iceoryx2::prelude::LogLevel::Error,
    );
    match cmd {
        TopicCmd::List(a) => list(a),
        TopicCmd::Catalogue => {
            print!("{}", crate::reference::topics_markdown(roles));
            Ok(ExitCode::SUCCESS)
        }
        TopicCmd::Echo(a) => {
            if let Some(t) = a.timeout {
                if !(t.is_finite() && t > 0.0) {
                    bail!("--timeout {t}: must be a positive number of seconds");
                }
            }
            let graph = graph_topics(&a.domain)?;
            let e = find(&graph, &a.topic)?;
            let node = create_ipc_node(&format!("{}/topic-echo", a.domain))?;
            echo(&node, &a, e)
        }
        TopicCmd::Hz(a) => {
            if a.window < 1 {
                bail!("--window must be at least 1");
            }
            if let Some(d) = a.duration {
                if !(d.is_finite() && d > 0.0) {
                    bail!("--duration {d}: must be a positive number of seconds");
                }
            }
            let graph = graph_topics(&a.domain)?;
            let e = find(&graph, &a.topic)?;
            let node = create_ipc_node(&format!("{}/topic-hz", a.domain))?;
            hz(&node, &a, e)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interval_statistics_by_hand() {
        // Intervals 10, 10, 20 ms: mean 13.33 ms → 75 Hz; std dev √(2·11.1 + 44.4)/3 ms.
        let s = interval_stats(&[0, 10_000_000, 20_000_000, 40_000_000]).unwrap();
        assert!((s.rate_hz - 75.0).abs() < 1e-9);
        assert_eq!((s.min_s, s.max_s, s.window), (0.01, 0.02, 3));
        let mean: f64 = 0.04 / 3.0;
        let want = ((2.0 * (0.01 - mean).powi(2) + (0.02 - mean).powi(2)) / 3.0).sqrt();
        assert!((s.std_dev_s - want).abs() < 1e-12);
        assert_eq!(interval_stats(&[5]), None);
    }
}
