//! `reflex topic list|echo|hz`: a running graph's streams, seen from another terminal.
//!
//! Every command first asks the graph's launcher for its process table (`graph/ps`), so
//! with nothing running in the domain it says so at once instead of waiting on an empty
//! topic. Samples are read with subscribers of their own: the graph's nodes do not notice
//! beyond one more subscriber on the topic.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::bail;
use reflex_recordings::ros::RosMessage;
use reflex_runtime::iceoryx2::prelude::*;
use reflex_runtime::iceoryx2::waitset::WaitSetRunResult;
use reflex_runtime::node::create_ipc_node;
use reflex_runtime::samples::Stamped;
use reflex_runtime::topic::{RECORDER_BUFFER, Topic, TopicSubscriber};
use reflex_runtime::topics;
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
    /// Also list topics nobody publishes on (the recorder opens every topic reflex
    /// defines, so a graph has services for other worlds' streams too).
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

/// Something done with one topic, whatever its sample type.
trait TopicVisitor {
    type Out;
    fn visit<T: RosMessage>(self, topic: &Topic<T>) -> Self::Out;
}

/// Calls `v` with the typed topic named `name`; `None` for a name reflex does not define.
fn with_topic<V: TopicVisitor>(name: &str, v: V) -> Option<V::Out> {
    macro_rules! dispatch {
        ($($c:ident),* $(,)?) => {
            $(if name == topics::$c.spec.name { return Some(v.visit(&topics::$c)); })*
        };
    }
    dispatch!(
        GRAPH_CONTROL,
        GRAPH_STATUS,
        WORLD_TRIALS,
        TRAILER_STATE,
        NAV_STATE,
        LEARNER_TD,
        TURTLEBOT_STATE,
        LEARNER_DQN,
        LEARNER_COMMAND,
        ACTUATOR_COMMAND,
        ACTUATOR_APPLIED,
        LEARNER_PARTITION,
        SAFETY_EVENTS,
        SAFETY_ESTOP,
    );
    None
}

fn known(name: &str) -> anyhow::Result<()> {
    if topics::spec(name).is_none() {
        let all: Vec<&str> = topics::ALL.iter().map(|s| s.name).collect();
        bail!(
            "unknown topic {name:?}; reflex's topics are {}",
            all.join(", ")
        );
    }
    Ok(())
}

/// Errors unless a launcher answers in `domain` (the error says how to start one).
fn require_graph(domain: &str) -> anyhow::Result<()> {
    reflex_runtime::ps::request(domain, Duration::from_secs(3))?;
    Ok(())
}

fn type_name_of<T: ZeroCopySend>() -> String {
    // SAFETY: reading the name is harmless; only a wrong one is unsafe for peers.
    unsafe { <T as ZeroCopySend>::type_name() }.to_string()
}

/// A subscriber counting samples, for `list`.
trait Counting {
    fn poll(&mut self) -> anyhow::Result<()>;
    fn row(&self, window: f64) -> TopicRow;
}

struct Counter<T: Stamped> {
    subscriber: TopicSubscriber<T>,
    name: &'static str,
    type_name: String,
    samples: u64,
    first_ns: Option<u64>,
    last_ns: u64,
}

impl<T: Stamped> Counting for Counter<T> {
    fn poll(&mut self) -> anyhow::Result<()> {
        let (mut n, mut first, mut last) = (0u64, None, 0u64);
        self.subscriber.drain(|s| {
            n += 1;
            first.get_or_insert(s.header().timestamp_ns);
            last = s.header().timestamp_ns;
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
            name: self.name.to_string(),
            type_name: self.type_name.clone(),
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
    publishers: usize,
    subscribers: usize,
    samples: u64,
    rate_hz: f64,
}

struct OpenCounter<'a> {
    node: &'a Node<ipc::Service>,
    domain: &'a str,
}

impl TopicVisitor for OpenCounter<'_> {
    type Out = anyhow::Result<Box<dyn Counting>>;
    fn visit<T: RosMessage>(self, topic: &Topic<T>) -> Self::Out {
        let subscriber =
            TopicSubscriber::open_polled(self.node, self.domain, topic, RECORDER_BUFFER)?;
        Ok(Box::new(Counter {
            subscriber,
            name: topic.spec.name,
            type_name: type_name_of::<T>(),
            samples: 0,
            first_ns: None,
            last_ns: 0,
        }))
    }
}

fn list(a: ListArgs) -> anyhow::Result<ExitCode> {
    if !(a.window.is_finite() && a.window > 0.0) {
        bail!(
            "--window {}: must be a positive number of seconds",
            a.window
        );
    }
    require_graph(&a.domain)?;
    let node = create_ipc_node(&format!("{}/topic-list", a.domain))?;
    let mut counters = Vec::new();
    for name in reflex_runtime::topic::existing_topics(&a.domain)? {
        if let Some(c) = with_topic(
            &name,
            OpenCounter {
                node: &node,
                domain: &a.domain,
            },
        ) {
            counters.push(c?);
        }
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
        "{:<20} {:<26} {:>4} {:>4} {:>10}",
        "TOPIC", "TYPE", "PUBS", "SUBS", "RATE (Hz)"
    );
    for r in rows {
        println!(
            "{:<20} {:<26} {:>4} {:>4} {:>10.1}",
            r.name, r.type_name, r.publishers, r.subscribers, r.rate_hz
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

struct Echo<'a> {
    node: &'a Node<ipc::Service>,
    args: &'a EchoArgs,
}

impl TopicVisitor for Echo<'_> {
    type Out = anyhow::Result<ExitCode>;
    fn visit<T: RosMessage>(self, topic: &Topic<T>) -> Self::Out {
        let a = self.args;
        let sub = TopicSubscriber::open(self.node, &a.domain, topic)?;
        let ws = reflex_runtime::node::waitset()?;
        let _guard = ws
            .attach_notification(sub.listener())
            .map_err(|e| anyhow::anyhow!("wait set: {e:?}"))?;
        let timeout = a.timeout.map(Duration::from_secs_f64);
        let mut printed = 0u64;
        let mut last = Instant::now();
        loop {
            let mut failed = None;
            sub.drain(|s| {
                if a.count.is_some_and(|c| printed >= c) {
                    return;
                }
                let ros = s.to_ros();
                let text = if a.json {
                    serde_json::to_string(&ros)
                } else {
                    serde_json::to_string_pretty(&ros).map(|t| format!("{t}\n---"))
                };
                match text {
                    Ok(t) => println!("{t}"),
                    Err(e) => failed = Some(e),
                }
                printed += 1;
                last = Instant::now();
            })?;
            if let Some(e) = failed {
                bail!("cannot encode a {} sample: {e}", topic.spec.name);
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
                            topic.spec.name,
                            t.as_secs_f64()
                        );
                        return Ok(ExitCode::from(3));
                    }
                    left
                }
                None => Duration::from_secs(1),
            };
            if !wait(&ws, self.node, left)? {
                return Ok(ExitCode::SUCCESS);
            }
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

struct Hz<'a> {
    node: &'a Node<ipc::Service>,
    args: &'a HzArgs,
}

impl TopicVisitor for Hz<'_> {
    type Out = anyhow::Result<ExitCode>;
    fn visit<T: RosMessage>(self, topic: &Topic<T>) -> Self::Out {
        let a = self.args;
        let sub = TopicSubscriber::open(self.node, &a.domain, topic)?;
        let ws = reflex_runtime::node::waitset()?;
        let _guard = ws
            .attach_notification(sub.listener())
            .map_err(|e| anyhow::anyhow!("wait set: {e:?}"))?;
        let end = a
            .duration
            .map(|d| Instant::now() + Duration::from_secs_f64(d));
        let mut stamps: std::collections::VecDeque<u64> = Default::default();
        let mut next_report = Instant::now() + Duration::from_secs(1);
        loop {
            sub.drain(|s| {
                stamps.push_back(s.header().timestamp_ns);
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
                            serde_json::json!({"topic": topic.spec.name, "stats": s, "lost": lost})
                        )
                    }
                    Some(s) => println!(
                        "{}: average rate {:.3} Hz\n  min {:.6} s, max {:.6} s, std dev {:.6} s, window {}, lost {lost}",
                        topic.spec.name, s.rate_hz, s.min_s, s.max_s, s.std_dev_s, s.window
                    ),
                    None => eprintln!("{}: no new samples", topic.spec.name),
                }
            }
            if done {
                return Ok(ExitCode::SUCCESS);
            }
            let limit = next_report.saturating_duration_since(Instant::now());
            let limit = end.map_or(limit, |e| {
                limit.min(e.saturating_duration_since(Instant::now()))
            });
            if !wait(&ws, self.node, limit)? {
                return Ok(ExitCode::SUCCESS);
            }
        }
    }
}

/// Runs `reflex topic ...`.
pub fn run(cmd: TopicCmd) -> anyhow::Result<ExitCode> {
    reflex_runtime::iceoryx2::prelude::set_log_level(
        reflex_runtime::iceoryx2::prelude::LogLevel::Error,
    );
    match cmd {
        TopicCmd::List(a) => list(a),
        TopicCmd::Echo(a) => {
            known(&a.topic)?;
            if let Some(t) = a.timeout {
                if !(t.is_finite() && t > 0.0) {
                    bail!("--timeout {t}: must be a positive number of seconds");
                }
            }
            require_graph(&a.domain)?;
            let node = create_ipc_node(&format!("{}/topic-echo", a.domain))?;
            with_topic(
                &a.topic.clone(),
                Echo {
                    node: &node,
                    args: &a,
                },
            )
            .unwrap_or_else(|| bail!("unknown topic {:?}", a.topic))
        }
        TopicCmd::Hz(a) => {
            known(&a.topic)?;
            if a.window < 1 {
                bail!("--window must be at least 1");
            }
            if let Some(d) = a.duration {
                if !(d.is_finite() && d > 0.0) {
                    bail!("--duration {d}: must be a positive number of seconds");
                }
            }
            require_graph(&a.domain)?;
            let node = create_ipc_node(&format!("{}/topic-hz", a.domain))?;
            with_topic(
                &a.topic.clone(),
                Hz {
                    node: &node,
                    args: &a,
                },
            )
            .unwrap_or_else(|| bail!("unknown topic {:?}", a.topic))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Name;
    impl TopicVisitor for Name {
        type Out = &'static str;
        fn visit<T: RosMessage>(self, topic: &Topic<T>) -> &'static str {
            topic.spec.name
        }
    }

    #[test]
    fn every_topic_dispatches_to_its_own_type() {
        for spec in topics::ALL {
            assert_eq!(with_topic(spec.name, Name), Some(spec.name));
        }
        assert_eq!(with_topic("no/such", Name), None);
    }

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
