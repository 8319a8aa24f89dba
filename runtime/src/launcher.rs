//! The launcher: starts every node of a graph as its own process, waits until all are ready,
//! starts the clock, supervises exits and restarts, shows progress, shuts the graph down in
//! reverse order and writes the run directory.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::IsTerminal;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use crate::graph::{Graph, RestartKind};
use crate::node::{self, NodeStats};
use crate::samples::{
    ControlCommand, GraphControl, LifecycleState, NodeStatus, SafetyRule, TrialOutcome, TrialResult,
};
use crate::summary::{NodeRecord, RunSummary, SwapRecord, TopicRecord, TrialRecord};
use crate::swap::{
    self, ControlServer, PendingSwap, SwapCommand, SwapOutcome, SwapResult, SwapState,
};
use crate::topic::{TopicPublisher, TopicSubscriber};
use crate::topics;

/// The validated graph the node processes start from (see [`Graph::image`]).
pub const GRAPH_IMAGE_FILE: &str = "graph.json";

/// The run directory's topic table (the graph's [`crate::graph::GraphTopic`]s, JSON).
pub const TOPICS_FILE: &str = "topics.json";

/// Source index the launcher stamps on its samples.
pub const LAUNCHER_SOURCE: u32 = u32::MAX;

/// Errors that stop a launch before or while it runs.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The run directory could not be created or written.
    #[error("run directory {path}: {reason}")]
    RunDir {
        /// The path.
        path: String,
        /// Why.
        reason: String,
    },
    /// A graph is already running in this domain.
    #[error(
        "a graph is already running in domain {domain:?} (its launcher owns {topic}); stop it or pass --domain"
    )]
    DomainBusy {
        /// The domain.
        domain: String,
        /// The control topic.
        topic: String,
    },
    /// iceoryx2 set-up failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// A node process could not be started.
    #[error("cannot start node {node:?} ({program}): {reason}")]
    Spawn {
        /// Node name.
        node: String,
        /// The program.
        program: String,
        /// Why.
        reason: String,
    },
    /// A node failed during start-up.
    #[error("node {node:?} {status} before it was ready; last lines of {log}:\n{tail}")]
    StartupFailed {
        /// Node name.
        node: String,
        /// How it ended.
        status: String,
        /// Its log file.
        log: String,
        /// The end of its log.
        tail: String,
    },
    /// Nodes did not report ready in time.
    #[error("nodes not ready after {0:?}: {1}")]
    StartupTimeout(Duration, String),
}

/// How to launch a graph.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// The validated graph.
    pub graph: Graph,
    /// iceoryx2 domain; defaults to the graph name.
    pub domain: Option<String>,
    /// Run directory; defaults to `runs/<graph>-<timestamp>`.
    pub out_dir: Option<PathBuf>,
    /// The node executable for built-in roles (normally the running `reflex`).
    pub node_exe: PathBuf,
    /// How long nodes may take to report ready.
    pub startup_timeout: Duration,
    /// How long a node may take to exit after SIGTERM before it is killed.
    pub stop_timeout: Duration,
    /// Print nothing but errors.
    pub quiet: bool,
}

/// Checks, when a node reports ready, that it runs at its `SCHED_FIFO` priority, setting it
/// from here if not (an `exec` node that started as a hot-swap's incoming side), and warns
/// when that is refused (no `CAP_SYS_NICE`, say): the run goes on under the normal
/// scheduler, where deadlines are missed more often.
fn check_realtime_priority(node: &str, pid: u32, priority: Option<u8>) {
    let Some(priority) = priority else {
        return;
    };
    let expected = format!("fifo:{priority}");
    if crate::realtime::scheduling_of(pid) == expected {
        return;
    }
    // Ask again from here to learn why the child's own attempt failed.
    match crate::realtime::set_fifo(pid, priority) {
        // Already gone: its exit is reported on its own.
        Err(e) if e.raw_os_error() == Some(libc::ESRCH) => {}
        Err(e) => eprintln!(
            "reflex: warning: node {node:?} runs under the normal scheduler: SCHED_FIFO priority {priority} was refused ({e}); \
             run as root or with CAP_SYS_NICE, or set realtime_priority = 0 in the graph to silence this"
        ),
        Ok(()) => {}
    }
}

/// A child's pidfd: readable once the process has exited, so a `WaitSet` can wake on it.
#[derive(Debug)]
struct PidFd(FileDescriptor);

impl PidFd {
    fn open(pid: u32) -> Option<Self> {
        // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor or -1.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) };
        if fd < 0 {
            return None;
        }
        FileDescriptor::new(fd as i32).map(PidFd)
    }
}

impl FileDescriptorBased for PidFd {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.0
    }
}
impl SynchronousMultiplexing for PidFd {}

struct NodeProcess {
    name: String,
    role: String,
    log: PathBuf,
    child: Option<Child>,
    pidfd: Option<PidFd>,
    pid: u32,
    restarts: u32,
    /// The process's `REFLEX_INCARNATION`: 0, then one more per restart or hot-swap.
    incarnation: u32,
    last_exit: Option<ExitStatus>,
    respawn_at: Option<Instant>,
    ready: bool,
    /// Outside the loop (the recorder): given longer to stop, since it is finishing files.
    background: bool,
}

/// How long a background node (the recorder) may take to finish its files after SIGTERM:
/// a recording cut short by a kill loses its summary, and the loop has stopped by then.
const BACKGROUND_STOP_TIMEOUT: Duration = Duration::from_secs(120);

fn describe(status: &ExitStatus) -> String {
    if let Some(code) = status.code() {
        format!("exit {code}")
    } else if let Some(sig) = status.signal() {
        let name = nix::sys::signal::Signal::try_from(sig)
            .map(|s| s.as_str().to_string())
            .unwrap_or_else(|_| "?".into());
        format!("signal {sig} ({name})")
    } else {
        "unknown".into()
    }
}

fn log_tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    let start = all.len().saturating_sub(lines);
    all[start..]
        .iter()
        .map(|l| format!("    {l}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// `YYYYmmdd-HHMMSS` in UTC.
pub fn timestamp() -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil-from-days (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

fn make_run_dir(opts: &LaunchOptions) -> Result<PathBuf, LaunchError> {
    let dir = match &opts.out_dir {
        Some(d) => d.clone(),
        None => {
            let base = PathBuf::from("runs").join(format!("{}-{}", opts.graph.name(), timestamp()));
            let mut candidate = base.clone();
            let mut n = 2;
            while candidate.exists() {
                candidate = PathBuf::from(format!("{}-{n}", base.display()));
                n += 1;
            }
            candidate
        }
    };
    let err = |e: std::io::Error| LaunchError::RunDir {
        path: dir.display().to_string(),
        reason: e.to_string(),
    };
    std::fs::create_dir_all(dir.join("logs")).map_err(err)?;
    std::fs::create_dir_all(dir.join("nodes")).map_err(err)?;
    // Stale stats from an earlier run in the same --out directory would be misread.
    if let Ok(entries) = std::fs::read_dir(dir.join("nodes")) {
        for e in entries.flatten() {
            let _ = std::fs::remove_file(e.path());
        }
    }
    std::fs::write(dir.join("graph.toml"), opts.graph.to_toml()).map_err(err)?;
    std::fs::write(dir.join(GRAPH_IMAGE_FILE), opts.graph.image()).map_err(err)?;
    // The graph's topics with their types: what tools read streams of any type with.
    let table = serde_json::to_string_pretty(opts.graph.topics())
        .map_err(|e| err(std::io::Error::other(e)))?;
    std::fs::write(dir.join(TOPICS_FILE), table).map_err(err)?;
    Ok(dir)
}

/// Progress shown while the graph runs: a bar on a terminal, plain lines otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    last_line: Instant,
    last_tick: u64,
    last_tick_at: Instant,
    ticks_per_s: f64,
}

impl Progress {
    fn new(total_trials: Option<u32>, quiet: bool) -> Self {
        let bar = if !quiet && std::io::stderr().is_terminal() {
            let bar = match total_trials {
                Some(n) => indicatif::ProgressBar::new(n as u64),
                None => indicatif::ProgressBar::new_spinner(),
            };
            let style = indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} trials  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
            bar.set_style(style);
            Some(bar)
        } else {
            None
        };
        Self {
            bar,
            quiet,
            last_line: Instant::now(),
            last_tick: 0,
            last_tick_at: Instant::now(),
            ticks_per_s: 0.0,
        }
    }

    fn update(&mut self, trials: u32, total: Option<u32>, successes: u32, tick: u64) {
        let now = Instant::now();
        let dt = now.duration_since(self.last_tick_at).as_secs_f64();
        if dt >= 0.5 {
            self.ticks_per_s = (tick.saturating_sub(self.last_tick)) as f64 / dt;
            self.last_tick = tick;
            self.last_tick_at = now;
        }
        let rate = if trials > 0 {
            100.0 * successes as f64 / trials as f64
        } else {
            0.0
        };
        let msg = format!("success {rate:5.1}%  {:>8.0} ticks/s", self.ticks_per_s);
        if let Some(bar) = &self.bar {
            bar.set_position(trials as u64);
            bar.set_message(msg);
        } else if !self.quiet && now.duration_since(self.last_line) >= Duration::from_secs(2) {
            self.last_line = now;
            let of = total.map(|t| format!("/{t}")).unwrap_or_default();
            eprintln!("reflex: trials {trials}{of}  {msg}  tick {tick}");
        }
    }

    fn println(&self, line: &str) {
        if self.quiet {
            return;
        }
        match &self.bar {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

enum RunEnd {
    Completed,
    Interrupted,
    NodeFailed(String),
}

/// Launches the graph and runs it to the end. Returns the summary, also written to
/// `<run dir>/summary.json`. A node failure is reported in `end_reason`, not as an error,
/// so that the run directory is always complete.
pub fn launch(opts: &LaunchOptions) -> Result<RunSummary, LaunchError> {
    let graph = &opts.graph;
    let domain = opts
        .domain
        .clone()
        .unwrap_or_else(|| graph.name().to_string());
    let cleaned = node::remove_dead_nodes();
    let run_dir = make_run_dir(opts)?;
    let say = |line: String| {
        if !opts.quiet {
            eprintln!("{line}");
        }
    };
    if cleaned > 0 {
        say(format!(
            "reflex: removed stale iceoryx2 resources of {cleaned} dead node(s)"
        ));
    }

    let ipc = node::create_ipc_node(&format!("{domain}/launcher"))
        .map_err(|e| LaunchError::Ipc(e.to_string()))?;
    let mut control = TopicPublisher::open(&ipc, &domain, &topics::GRAPH_CONTROL, LAUNCHER_SOURCE)
        .map_err(|e| match e {
            crate::topic::TopicError::PublisherLimit { .. } => LaunchError::DomainBusy {
                domain: domain.clone(),
                topic: crate::topic::service_name(&domain, topics::GRAPH_CONTROL.name()),
            },
            e => LaunchError::Ipc(e.to_string()),
        })?;
    // This launcher owns the domain now; hand-overs left by one that died are not ours.
    let handover_dir = swap::handover_dir(&run_dir, &domain);
    if !handover_dir.starts_with(&run_dir) {
        let _ = std::fs::remove_dir_all(&handover_dir);
    }
    let status = TopicSubscriber::open(&ipc, &domain, &topics::GRAPH_STATUS)
        .map_err(|e| LaunchError::Ipc(e.to_string()))?;
    let trials_sub = TopicSubscriber::open(&ipc, &domain, &topics::WORLD_TRIALS)
        .map_err(|e| LaunchError::Ipc(e.to_string()))?;
    // The hot-swap control service and the safety events it counts missed ticks from.
    // Opened before the nodes start: under contention iceoryx2 may take a while to create
    // a service, which must not eat into the run's duration.
    let server = match ControlServer::create(&ipc, &domain) {
        Ok(s) => Some(s),
        Err(e) => {
            say(format!("reflex: warning: hot-swap unavailable: {e}"));
            None
        }
    };
    let ps_server = crate::ps::PsServer::create(&ipc, &domain, &run_dir).ok();
    let safety_events = TopicSubscriber::open_polled(
        &ipc,
        &domain,
        &topics::SAFETY_EVENTS,
        crate::topic::RECORDER_BUFFER,
    )
    .ok();

    say(format!(
        "reflex: launching graph {:?} ({}, {} nodes, seed {}) in domain {domain:?}; run directory {}",
        graph.name(),
        if graph.mode() == crate::clock::ClockMode::Realtime {
            format!("realtime {} Hz", graph.rate_hz())
        } else {
            "lockstep".to_string()
        },
        graph.nodes().len(),
        graph.seed(),
        run_dir.display()
    ));

    let graph_path = run_dir.join(GRAPH_IMAGE_FILE);
    let mut procs: Vec<NodeProcess> = graph
        .nodes()
        .iter()
        .enumerate()
        .map(|(i, n)| NodeProcess {
            name: n.name().to_string(),
            role: n.role().unwrap_or("exec").to_string(),
            log: run_dir.join("logs").join(format!("{}.log", n.name())),
            child: None,
            pidfd: None,
            pid: 0,
            restarts: 0,
            incarnation: 0,
            last_exit: None,
            respawn_at: None,
            ready: false,
            background: graph.is_background(i),
        })
        .collect();

    // Per node: the highest incarnation handed out so far, and whether the next Ready (of a
    // restarted learner) must be given the learner authority.
    let mut next_incarnation: Vec<u32> = vec![0; procs.len()];
    let mut reauthorize: Vec<bool> = vec![false; procs.len()];
    let mut swap_records: Vec<SwapRecord> = Vec::new();
    // Ticks each node has reported (heartbeats), for `reflex ps`.
    let mut live_ticks: Vec<u64> = vec![0; procs.len()];

    let spawn =
        |i: usize, p: &mut NodeProcess, swap: Option<&SwapSpawn>| -> Result<(), LaunchError> {
            let spec = &graph.nodes()[i];
            let node_graph = swap
                .and_then(|s| s.graph.clone())
                .unwrap_or(graph_path.clone());
            let log = File::options()
                .create(true)
                .append(true)
                .open(&p.log)
                .map_err(|e| LaunchError::RunDir {
                    path: p.log.display().to_string(),
                    reason: e.to_string(),
                })?;
            let log2 = log.try_clone().map_err(|e| LaunchError::RunDir {
                path: p.log.display().to_string(),
                reason: e.to_string(),
            })?;
            let exec = match swap.and_then(|s| s.exec.clone()) {
                Some(e) => Some(e),
                None => spec
                    .exec
                    .as_ref()
                    .map(|e| (e.get_ref().clone(), spec.args.clone())),
            };
            let (program, mut cmd) = match exec {
                Some((exe, args)) => {
                    let mut c = Command::new(&exe);
                    c.args(&args);
                    (exe, c)
                }
                None => {
                    let mut c = Command::new(&opts.node_exe);
                    c.arg("node")
                        .arg("--graph")
                        .arg(&node_graph)
                        .arg("--node")
                        .arg(&p.name)
                        .arg("--domain")
                        .arg(&domain)
                        .arg("--run-dir")
                        .arg(&run_dir)
                        .args(&spec.args);
                    (opts.node_exe.display().to_string(), c)
                }
            };
            if let Some(s) = swap {
                cmd.env(node::SWAP_CHECKPOINT_ENV, &s.checkpoint);
            }
            cmd.env("REFLEX_GRAPH", &node_graph)
                .env("REFLEX_NODE", &p.name)
                .env("REFLEX_NODE_INDEX", i.to_string())
                .env("REFLEX_DOMAIN", &domain)
                .env("REFLEX_RUN_DIR", &run_dir)
                .env("REFLEX_INCARNATION", p.incarnation.to_string())
                .stdin(Stdio::null())
                .stdout(log)
                .stderr(log2)
                // Own process group: a terminal's Ctrl-C reaches only the launcher, which then
                // stops the nodes in reverse order.
                .process_group(0);
            // SAFETY: prctl is async-signal-safe; it makes the kernel send SIGTERM to the node if
            // the launcher dies, so no orphan keeps running the robot.
            // Built-in roles raise their own priority once they are set up (`report_ready`),
            // so that a node starting while the loop runs (a restart, the incoming side of a
            // hot-swap) cannot hold up the loop with its start-up work. An `exec` node cannot
            // be relied on to do that: it gets the priority before exec, inherited by its
            // threads, except as the incoming side of a swap.
            let priority = graph
                .realtime_priority(i)
                .filter(|_| spec.exec.is_some() && swap.is_none());
            unsafe {
                cmd.pre_exec(move || {
                    if let Some(p) = priority {
                        crate::realtime::set_fifo_in_child(p);
                    }
                    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)
                        .map_err(std::io::Error::from)
                });
            }
            let child = cmd.spawn().map_err(|e| LaunchError::Spawn {
                node: p.name.clone(),
                program,
                reason: e.to_string(),
            })?;
            p.pid = child.id();
            p.pidfd = PidFd::open(p.pid);
            p.child = Some(child);
            p.ready = false;
            p.respawn_at = None;
            Ok(())
        };

    let shutdown_all = |procs: &mut Vec<NodeProcess>| {
        for p in procs.iter_mut().rev() {
            stop_process(p, opts.stop_timeout);
        }
    };

    // Start-up in two phases: background nodes (the recorder) first, so that they are
    // subscribed before any other node publishes (its Ready included); then the rest.
    // Each phase waits for its nodes' Ready.
    let startup_deadline = Instant::now() + opts.startup_timeout;
    let mut startup_error = None;
    let mut interrupted = false;
    let mut spawned = vec![false; procs.len()];
    for background_phase in [true, false] {
        if startup_error.is_some() || interrupted {
            break;
        }
        for i in 0..procs.len() {
            if spawned[i] || graph.is_background(i) != background_phase {
                continue;
            }
            if let Err(e) = spawn(i, &mut procs[i], None) {
                shutdown_all(&mut procs);
                return Err(e);
            }
            spawned[i] = true;
        }
        while procs
            .iter()
            .zip(&spawned)
            .any(|(p, &started)| started && !p.ready)
        {
            let now = Instant::now();
            if now >= startup_deadline {
                let missing: Vec<String> = procs
                    .iter()
                    .zip(&spawned)
                    .filter(|(p, started)| **started && !p.ready)
                    .map(|(p, _)| p.name.clone())
                    .collect();
                startup_error = Some(LaunchError::StartupTimeout(
                    opts.startup_timeout,
                    missing.join(", "),
                ));
                break;
            }
            let ws = match WaitSetBuilder::new().create::<ipc::Service>() {
                Ok(ws) => ws,
                Err(e) => {
                    startup_error = Some(LaunchError::Ipc(format!("{e:?}")));
                    break;
                }
            };
            let _g1 = ws.attach_notification(status.listener());
            let guards: Vec<_> = procs
                .iter()
                .filter_map(|p| p.pidfd.as_ref())
                .map(|fd| ws.attach_notification(fd))
                .collect();
            let res = ws.wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                startup_deadline - now,
            );
            drop(guards);
            drop(_g1);
            if matches!(
                res,
                Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt)
            ) {
                interrupted = true;
                break;
            }
            let _ = status.drain(|s: &NodeStatus| {
                if s.state == LifecycleState::Ready as u32 {
                    let i = s.node_index as usize;
                    if let Some(p) = procs.get_mut(i) {
                        p.ready = true;
                        check_realtime_priority(&p.name, p.pid, graph.realtime_priority(i));
                    }
                }
            });
            let exited = procs.iter_mut().position(|p| !p.ready && reap(p).is_some());
            if let Some(p) = exited.map(|i| &procs[i]) {
                let st = p.last_exit.map(|s| describe(&s)).unwrap_or_default();
                startup_error = Some(LaunchError::StartupFailed {
                    node: p.name.clone(),
                    status: format!("ended with {st}"),
                    log: p.log.display().to_string(),
                    tail: log_tail(&p.log, 12),
                });
                break;
            }
        }
    }
    if let Some(e) = startup_error {
        shutdown_all(&mut procs);
        return Err(e);
    }

    let started = Instant::now();
    let mut progress = Progress::new(graph.trials(), opts.quiet);
    let mut trial_records: Vec<TrialRecord> = Vec::new();
    let mut successes = 0u32;
    let mut last_tick = 0u64;
    let mut active: Option<ActiveSwap> = None;
    let end = if interrupted {
        RunEnd::Interrupted
    } else {
        if let Err(e) = control.publish(
            0,
            GraphControl {
                command: ControlCommand::Start as u32,
                ..GraphControl::default()
            },
        ) {
            shutdown_all(&mut procs);
            return Err(LaunchError::Ipc(e.to_string()));
        }
        let deadline = graph
            .duration_s()
            .map(|d| started + Duration::from_secs_f64(d));
        let clock_index = graph.clock_node;

        loop {
            let now = Instant::now();
            if let Some(d) = deadline {
                if now >= d {
                    break RunEnd::Completed;
                }
            }
            // Wake on samples, child exits, a pending restart, the duration, or for progress;
            // often enough to pick up a swap request and follow a swap in progress.
            let mut timeout = Duration::from_millis(if active.is_some() { 5 } else { 50 });
            if let Some(d) = deadline {
                timeout = timeout.min(d - now);
            }
            for p in &procs {
                if let Some(at) = p.respawn_at {
                    timeout = timeout.min(at.saturating_duration_since(now));
                }
            }
            let ws = match WaitSetBuilder::new().create::<ipc::Service>() {
                Ok(ws) => ws,
                Err(e) => break RunEnd::NodeFailed(format!("launcher WaitSet: {e:?}")),
            };
            let g1 = ws.attach_notification(status.listener());
            let g2 = ws.attach_notification(trials_sub.listener());
            let guards: Vec<_> = procs
                .iter()
                .chain(active.as_ref().map(|a| &a.incoming))
                .filter_map(|p| p.pidfd.as_ref())
                .map(|fd| ws.attach_notification(fd))
                .collect();
            let res =
                ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout);
            drop(guards);
            drop((g1, g2));
            if matches!(
                res,
                Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt)
            ) {
                break RunEnd::Interrupted;
            }
            let _ = trials_sub.drain(|t: &TrialResult| {
                let outcome = TrialOutcome::from_code(t.outcome).unwrap_or(TrialOutcome::Failure);
                if outcome == TrialOutcome::Success {
                    successes += 1;
                }
                last_tick = t.header.tick;
                trial_records.push(TrialRecord {
                    trial: t.trial,
                    outcome: outcome.as_str().to_string(),
                    ticks: t.ticks,
                });
            });
            let mut clock_done = false;
            let mut statuses: Vec<NodeStatus> = Vec::new();
            let _ = status.drain(|s: &NodeStatus| statuses.push(*s));
            for s in &statuses {
                let i = s.node_index as usize;
                // Heartbeats of the process in charge only (not a swap's shadow).
                let current = procs
                    .get(i)
                    .is_some_and(|p| p.incarnation == s.header.incarnation);
                let progress_report = s.state == LifecycleState::Running as u32
                    || s.state == LifecycleState::Done as u32;
                if let (true, true, Some(t)) = (current, progress_report, live_ticks.get_mut(i)) {
                    *t = s.ticks_processed;
                }
                if i == clock_index && s.state == LifecycleState::Done as u32 {
                    clock_done = true;
                }
                let swapping = active.as_ref().is_some_and(|a| a.node == i);
                if s.state == LifecycleState::Ready as u32 && !swapping {
                    if let Some(p) = procs.get_mut(i) {
                        p.ready = true;
                        check_realtime_priority(&p.name, p.pid, graph.realtime_priority(i));
                        // A restarted learner takes over the authority of the one it
                        // replaces (after a swap the supervisor follows only one).
                        if reauthorize.get(i).copied().unwrap_or(false) {
                            reauthorize[i] = false;
                            let _ = control.publish(0, authorize(i, p.incarnation));
                        }
                    }
                }
            }
            if let Some(events) = &safety_events {
                let _ = events.drain(|e| {
                    if let Some(a) = active.as_mut() {
                        if e.rule == SafetyRule::StaleCommand.code()
                            && e.header.timestamp_ns >= a.started_ns
                        {
                            a.missed += 1;
                        }
                    }
                });
            }
            if let Some(ps) = &ps_server {
                ps.answer(|| process_table(graph, &procs, active.as_ref(), &live_ticks));
            }
            if let Some(pending) = server.as_ref().and_then(ControlServer::poll) {
                match SwapCommand::decode(&pending) {
                    Err(e) => swap::reply(pending, &refused(format!("bad request: {e}"))),
                    Ok(_) if active.is_some() => swap::reply(
                        pending,
                        &refused("a swap is already in progress; try again when it ends".into()),
                    ),
                    Ok(cmd) => match begin_swap(&cmd, graph, &procs, &next_incarnation, &run_dir) {
                        Err(why) => {
                            swap_records.push(SwapRecord {
                                node: cmd.node.clone(),
                                from: cmd.node.clone(),
                                to: describe_incoming(&cmd, 0),
                                outcome: SwapOutcome::Refused.as_str().into(),
                                duration_ms: 0.0,
                                missed_ticks: 0,
                                message: why.clone(),
                            });
                            swap::reply(pending, &refused(why));
                        }
                        Ok(mut a) => {
                            next_incarnation[a.node] = a.to;
                            progress.println(&format!(
                                "reflex: swapping {:?}: incarnation {} -> {} ({})",
                                procs[a.node].name, a.from, a.to, a.to_label
                            ));
                            a.request = Some(pending);
                            if a.phase == SwapPhase::Checkpoint {
                                let _ = control.publish(
                                    0,
                                    GraphControl {
                                        command: ControlCommand::Checkpoint as u32,
                                        target_node: a.node as u32,
                                        target_incarnation: a.from,
                                        ..GraphControl::default()
                                    },
                                );
                            } else if let Err(e) = spawn(a.node, &mut a.incoming, Some(&a.spawn)) {
                                a.fail = Some(e.to_string());
                            }
                            active = Some(a);
                        }
                    },
                }
            }
            if let Some(mut a) = active.take() {
                let finished = drive_swap(
                    &mut a,
                    &statuses,
                    &mut control,
                    &mut procs,
                    &spawn,
                    opts.stop_timeout,
                    &handover_dir,
                );
                match finished {
                    None => active = Some(a),
                    Some(result) => {
                        progress.println(&format!(
                            "reflex: swap of {:?} {}: {}",
                            procs[a.node].name,
                            result.outcome.as_str(),
                            result.message
                        ));
                        swap_records.push(swap_record(&procs[a.node].name, &a, &result));
                        if let Some(pending) = a.request.take() {
                            swap::reply(pending, &result);
                        }
                    }
                }
            }
            progress.update(
                trial_records.len() as u32,
                graph.trials(),
                successes,
                last_tick,
            );
            if clock_done {
                break RunEnd::Completed;
            }
            // Exits and restarts.
            let mut failure = None;
            for (i, p) in procs.iter_mut().enumerate() {
                if let Some(st) = reap(p) {
                    let policy = graph.nodes()[i].restart;
                    let failed = !st.success();
                    if failed
                        && policy.policy == RestartKind::OnFailure
                        && p.restarts < policy.max_restarts
                    {
                        let backoff = Duration::from_millis(
                            policy.backoff_ms.saturating_mul(1 << p.restarts.min(16)),
                        );
                        progress.println(&format!(
                            "reflex: node {:?} ended with {}; restarting in {:?} (restart {} of {})",
                            p.name,
                            describe(&st),
                            backoff,
                            p.restarts + 1,
                            policy.max_restarts
                        ));
                        p.respawn_at = Some(Instant::now() + backoff);
                    } else if failure.is_none() {
                        failure = Some(format!(
                            "node {:?} ended with {}{}; last lines of {}:\n{}",
                            p.name,
                            describe(&st),
                            if failed && policy.policy == RestartKind::OnFailure {
                                " and has no restarts left"
                            } else {
                                ""
                            },
                            p.log.display(),
                            log_tail(&p.log, 8)
                        ));
                    }
                }
            }
            if let Some(f) = failure {
                break RunEnd::NodeFailed(f);
            }
            let now = Instant::now();
            for (i, p) in procs.iter_mut().enumerate() {
                if p.respawn_at.is_some_and(|at| at <= now) {
                    // Stale resources of the dead incarnation would block its single-publisher
                    // topics; clean them before the new one opens its ports.
                    node::remove_dead_nodes();
                    p.restarts += 1;
                    next_incarnation[i] += 1;
                    p.incarnation = next_incarnation[i];
                    if graph.is_learner(i) {
                        reauthorize[i] = true;
                    }
                    if let Err(e) = spawn(i, p, None) {
                        failure = Some(e.to_string());
                        break;
                    }
                }
            }
            if let Some(f) = failure {
                break RunEnd::NodeFailed(f);
            }
        }
    };
    if matches!(end, RunEnd::Interrupted) {
        // A signal that woke the WaitSet with EINTR is still pending in iceoryx2's signal
        // flag; consume it here, or the first wait in `stop_process` would read it as a
        // second Ctrl-C and SIGKILL the first node instead of stopping it cleanly.
        let _ = ipc.wait(Duration::ZERO);
    }
    let wall = started.elapsed().as_secs_f64();
    progress.finish();
    let _ = control.publish(
        last_tick,
        GraphControl {
            command: ControlCommand::Stop as u32,
            ..GraphControl::default()
        },
    );
    if let Some(mut a) = active.take() {
        // The run ends before the swap did: the incoming learner goes, and the caller
        // hears why.
        stop_process(&mut a.incoming, opts.stop_timeout);
        let result = SwapResult {
            outcome: SwapOutcome::RolledBack,
            from_incarnation: a.from,
            to_incarnation: a.to,
            duration_ms: a.started.elapsed().as_secs_f64() * 1000.0,
            missed_ticks: a.missed,
            message: format!(
                "the run ended while waiting for {}; incarnation {} kept control",
                a.phase.waiting_for(),
                a.from
            ),
        };
        swap_records.push(swap_record(&procs[a.node].name, &a, &result));
        if let Some(pending) = a.request.take() {
            swap::reply(pending, &result);
        }
    }
    match &end {
        RunEnd::Interrupted => say("reflex: interrupted; stopping nodes in reverse order".into()),
        RunEnd::NodeFailed(msg) => eprintln!("reflex: {msg}"),
        RunEnd::Completed => {}
    }
    // The clock stops first, so no tick runs past the end of the run (a `--duration` run
    // would otherwise keep ticking while the others stop); then the rest in reverse order.
    stop_process(&mut procs[graph.clock_node], opts.stop_timeout);
    shutdown_all(&mut procs);
    // Trial results published just before the stop are still queued.
    let _ = trials_sub.drain(|t: &TrialResult| {
        if trial_records.last().is_none_or(|r| r.trial < t.trial) {
            let outcome = TrialOutcome::from_code(t.outcome).unwrap_or(TrialOutcome::Failure);
            if outcome == TrialOutcome::Success {
                successes += 1;
            }
            trial_records.push(TrialRecord {
                trial: t.trial,
                outcome: outcome.as_str().to_string(),
                ticks: t.ticks,
            });
        }
    });

    if let Err(e) = swap::archive_handovers(&handover_dir, &run_dir) {
        eprintln!(
            "reflex: warning: hand-over checkpoints stay in {}: {e}",
            handover_dir.display()
        );
    }

    let mut launcher_stats = NodeStats {
        name: "launcher".into(),
        role: "launcher".into(),
        pid: std::process::id(),
        ..NodeStats::default()
    };
    launcher_stats.record_publisher(&control);
    launcher_stats.record_subscriber(&status);
    launcher_stats.record_subscriber(&trials_sub);

    let mut summary = build_summary(
        graph,
        &domain,
        &run_dir,
        &procs,
        launcher_stats,
        trial_records,
        successes,
        wall,
        &end,
    );
    summary.swaps = swap_records;
    let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
    std::fs::write(run_dir.join("summary.json"), text).map_err(|e| LaunchError::RunDir {
        path: run_dir.join("summary.json").display().to_string(),
        reason: e.to_string(),
    })?;
    Ok(summary)
}

/// How the launcher starts the incoming side of a hot-swap.
#[derive(Debug, Clone, Default)]
struct SwapSpawn {
    /// `REFLEX_SWAP_CHECKPOINT`: the state to start from (empty: untrained).
    checkpoint: PathBuf,
    /// A copy of the graph with the node's params changed (`--learner`).
    graph: Option<PathBuf>,
    /// An executable and arguments instead of the node's own (`--exec`).
    exec: Option<(String, Vec<String>)>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SwapPhase {
    /// Waiting for the outgoing learner's hand-over checkpoint.
    Checkpoint,
    /// The incoming learner is shadowing; waiting for its Ready.
    Shadow,
    /// Authority sent; waiting for the supervisor's acknowledgement.
    Switch,
}

impl SwapPhase {
    fn waiting_for(self) -> &'static str {
        match self {
            Self::Checkpoint => "the outgoing learner's hand-over checkpoint",
            Self::Shadow => "the incoming learner's Ready (it must keep up in shadow mode)",
            Self::Switch => "the supervisor's switch of authority",
        }
    }

    /// How long the phase may take.
    fn limit(self) -> Duration {
        match self {
            Self::Checkpoint => Duration::from_secs(5),
            Self::Shadow => Duration::from_secs(15),
            Self::Switch => Duration::from_secs(2),
        }
    }
}

/// A hot-swap in progress.
struct ActiveSwap {
    node: usize,
    from: u32,
    to: u32,
    to_label: String,
    incoming: NodeProcess,
    spawn: SwapSpawn,
    phase: SwapPhase,
    phase_deadline: Instant,
    started: Instant,
    started_ns: u64,
    request: Option<PendingSwap>,
    missed: u64,
    fail: Option<String>,
    /// The node's realtime priority, checked when the incoming process is ready.
    priority: Option<u8>,
}

/// `reflex ps`'s table: the nodes in start order, then a swap's incoming learner.
fn process_table(
    graph: &Graph,
    procs: &[NodeProcess],
    active: Option<&ActiveSwap>,
    live_ticks: &[u64],
) -> Vec<crate::ps::ProcessView> {
    use crate::ps::{ProcessState, ProcessView};
    let mut rows: Vec<ProcessView> = procs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let state = if p.respawn_at.is_some() {
                ProcessState::Restarting
            } else if p.child.is_none() {
                ProcessState::Exited
            } else if p.ready {
                ProcessState::Running
            } else {
                ProcessState::Starting
            };
            ProcessView {
                name: p.name.clone(),
                role: p.role.clone(),
                pid: if p.child.is_some() { p.pid } else { 0 },
                incarnation: p.incarnation,
                restarts: p.restarts,
                state: state.as_str().to_string(),
                ticks_processed: live_ticks.get(i).copied().unwrap_or(0),
                active_learner: graph.is_learner(i) && state == ProcessState::Running,
            }
        })
        .collect();
    if let Some(a) = active.filter(|a| a.incoming.child.is_some()) {
        rows.push(ProcessView {
            name: a.incoming.name.clone(),
            role: a.incoming.role.clone(),
            pid: a.incoming.pid,
            incarnation: a.to,
            restarts: 0,
            state: ProcessState::Shadow.as_str().to_string(),
            ticks_processed: 0,
            active_learner: false,
        });
    }
    rows
}

fn swap_record(node: &str, a: &ActiveSwap, result: &SwapResult) -> SwapRecord {
    SwapRecord {
        node: node.to_string(),
        from: format!("{node}#{}", a.from),
        to: format!("{node}#{} ({})", a.to, a.to_label),
        outcome: result.outcome.as_str().into(),
        duration_ms: result.duration_ms,
        missed_ticks: result.missed_ticks,
        message: result.message.clone(),
    }
}

fn authorize(node: usize, incarnation: u32) -> GraphControl {
    GraphControl {
        command: ControlCommand::Authorize as u32,
        target_node: node as u32,
        target_incarnation: incarnation,
        ..GraphControl::default()
    }
}

fn refused(message: String) -> SwapResult {
    SwapResult {
        outcome: SwapOutcome::Refused,
        from_incarnation: 0,
        to_incarnation: 0,
        duration_ms: 0.0,
        missed_ticks: 0,
        message,
    }
}

fn describe_incoming(cmd: &SwapCommand, _incarnation: u32) -> String {
    let what = match (&cmd.exec, &cmd.variant) {
        (Some((exe, _)), _) => format!("exec {exe}"),
        (None, Some(v)) => format!("variant {v}"),
        (None, None) => "same learner".to_string(),
    };
    let state = match &cmd.source {
        SwapState::Handover => "hand-over checkpoint".to_string(),
        SwapState::File(p) => format!("checkpoint {}", p.display()),
        SwapState::Fresh => "untrained".to_string(),
    };
    format!("{what}, {state}")
}

/// Checks a swap request against the running graph and prepares its first step.
fn begin_swap(
    cmd: &SwapCommand,
    graph: &Graph,
    procs: &[NodeProcess],
    next_incarnation: &[u32],
    run_dir: &Path,
) -> Result<ActiveSwap, String> {
    let learners: Vec<&str> = (0..procs.len())
        .filter(|&i| graph.is_learner(i))
        .map(|i| procs[i].name.as_str())
        .collect();
    let Some(i) = procs.iter().position(|p| p.name == cmd.node) else {
        return Err(format!(
            "no node {:?} in graph {:?}; its learners: {}",
            cmd.node,
            graph.name(),
            learners.join(", ")
        ));
    };
    if !graph.is_learner(i) {
        return Err(format!(
            "node {:?} is not a learner (it does not publish learner/command); learners: {}",
            cmd.node,
            learners.join(", ")
        ));
    }
    let p = &procs[i];
    if p.child.is_none() || !p.ready {
        return Err(format!(
            "node {:?} is not running right now (restarting?); try again",
            cmd.node
        ));
    }
    let to = next_incarnation[i].max(p.incarnation) + 1;
    let mut spawn = SwapSpawn {
        exec: cmd.exec.clone(),
        ..SwapSpawn::default()
    };
    if let Some(variant) = &cmd.variant {
        if cmd.exec.is_some() {
            return Err("--learner and --exec exclude each other".into());
        }
        if cmd.source == SwapState::Handover {
            return Err(format!(
                "--learner {variant} starts another learner, which cannot take this one's hand-over state; add --no-checkpoint, or --checkpoint with a checkpoint of that variant"
            ));
        }
        let mut file = graph.file.clone();
        let node = &mut file.nodes[i];
        if node.role.is_none() {
            return Err(format!(
                "--learner needs a built-in learner role; node {:?} is an exec node (use --exec)",
                cmd.node
            ));
        }
        let mut params = node.params();
        params.insert("variant".into(), toml::Value::String(variant.clone()));
        node.params = Some(toml::Spanned::new(0..0, params));
        let path = run_dir.join(format!("graph.swap-{to}.json"));
        std::fs::write(&path, graph.with_file(file).image())
            .map_err(|e| format!("{}: {e}", path.display()))?;
        spawn.graph = Some(path);
    }
    let phase = match &cmd.source {
        SwapState::Handover => SwapPhase::Checkpoint,
        SwapState::File(path) => {
            if !path.is_file() {
                return Err(format!("--checkpoint {}: no such file", path.display()));
            }
            spawn.checkpoint = path.clone();
            SwapPhase::Shadow
        }
        SwapState::Fresh => SwapPhase::Shadow,
    };
    let now = Instant::now();
    Ok(ActiveSwap {
        node: i,
        from: p.incarnation,
        to,
        to_label: describe_incoming(cmd, to),
        incoming: NodeProcess {
            name: p.name.clone(),
            role: if cmd.exec.is_some() {
                "exec".into()
            } else {
                p.role.clone()
            },
            log: run_dir.join("logs").join(format!("{}.{to}.log", p.name)),
            child: None,
            pidfd: None,
            pid: 0,
            restarts: 0,
            incarnation: to,
            last_exit: None,
            respawn_at: None,
            ready: false,
            background: false,
        },
        spawn,
        phase,
        phase_deadline: now + phase.limit(),
        started: now,
        started_ns: crate::clock::monotonic_ns(),
        request: None,
        missed: 0,
        fail: None,
        priority: graph.realtime_priority(i),
    })
}

/// Moves a swap on by what the statuses say; returns its result when it is over.
fn drive_swap<F>(
    a: &mut ActiveSwap,
    statuses: &[NodeStatus],
    control: &mut TopicPublisher<GraphControl>,
    procs: &mut [NodeProcess],
    spawn: &F,
    stop_timeout: Duration,
    handover_dir: &Path,
) -> Option<SwapResult>
where
    F: Fn(usize, &mut NodeProcess, Option<&SwapSpawn>) -> Result<(), LaunchError>,
{
    let i = a.node;
    let result = |a: &ActiveSwap, outcome, message: String| SwapResult {
        outcome,
        from_incarnation: a.from,
        to_incarnation: a.to,
        duration_ms: a.started.elapsed().as_secs_f64() * 1000.0,
        missed_ticks: a.missed,
        message,
    };
    let rollback = |a: &mut ActiveSwap, control: &mut TopicPublisher<GraphControl>, why: String| {
        stop_process(&mut a.incoming, stop_timeout);
        if a.phase == SwapPhase::Switch {
            // The switch may have happened after all: give the authority back.
            let _ = control.publish(0, authorize(i, a.from));
        }
        let tail = log_tail(&a.incoming.log, 6);
        let mut message = format!("{why}; incarnation {} keeps control", a.from);
        if !tail.trim().is_empty() {
            message.push_str(&format!(
                "; last lines of {}:
{tail}",
                a.incoming.log.display()
            ));
        }
        result(a, SwapOutcome::RolledBack, message)
    };
    if let Some(why) = a.fail.take() {
        return Some(rollback(a, control, why));
    }
    if a.incoming.child.is_some() {
        if let Some(st) = reap(&mut a.incoming) {
            let why = format!("the incoming learner ended with {}", describe(&st));
            return Some(rollback(a, control, why));
        }
    }
    let has = |state: LifecycleState, node: Option<usize>| {
        statuses
            .iter()
            .any(|s| s.state == state as u32 && node.is_none_or(|n| s.node_index as usize == n))
    };
    match a.phase {
        SwapPhase::Checkpoint if has(LifecycleState::CheckpointWritten, Some(i)) => {
            a.spawn.checkpoint =
                crate::swap::handover_checkpoint(handover_dir, &procs[i].name, a.from);
            if let Err(e) = spawn(i, &mut a.incoming, Some(&a.spawn)) {
                return Some(rollback(a, control, e.to_string()));
            }
            a.phase = SwapPhase::Shadow;
            a.phase_deadline = Instant::now() + a.phase.limit();
        }
        SwapPhase::Shadow if has(LifecycleState::Ready, Some(i)) => {
            check_realtime_priority(&a.incoming.name, a.incoming.pid, a.priority);
            if let Err(e) = control.publish(0, authorize(i, a.to)) {
                return Some(rollback(a, control, e.to_string()));
            }
            a.phase = SwapPhase::Switch;
            a.phase_deadline = Instant::now() + a.phase.limit();
        }
        SwapPhase::Switch if has(LifecycleState::Authorized, None) => {
            let first_tick = statuses
                .iter()
                .find(|s| s.state == LifecycleState::Authorized as u32)
                .map_or(0, |s| s.ticks_processed);
            let done = result(
                a,
                SwapOutcome::Swapped,
                format!(
                    "incarnation {} has authority from tick {first_tick}; incarnation {} stopped",
                    a.to, a.from
                ),
            );
            // Make-before-break: only now is the outgoing process stopped.
            stop_process(&mut procs[i], stop_timeout);
            let restarts = procs[i].restarts;
            std::mem::swap(&mut procs[i], &mut a.incoming);
            procs[i].restarts = restarts;
            procs[i].ready = true;
            return Some(done);
        }
        _ => {}
    }
    if Instant::now() >= a.phase_deadline {
        let why = format!(
            "timed out after {:?} waiting for {}",
            a.phase.limit(),
            a.phase.waiting_for()
        );
        return Some(rollback(a, control, why));
    }
    None
}

// Collects a child that has exited (non-blocking).
fn reap(p: &mut NodeProcess) -> Option<ExitStatus> {
    let child = p.child.as_mut()?;
    match child.try_wait() {
        Ok(Some(st)) => {
            p.child = None;
            p.pidfd = None;
            p.last_exit = Some(st);
            Some(st)
        }
        _ => None,
    }
}

/// SIGTERM, wait up to `timeout` on the pidfd, then SIGKILL.
fn stop_process(p: &mut NodeProcess, timeout: Duration) {
    p.respawn_at = None;
    let Some(child) = p.child.as_mut() else {
        return;
    };
    if let Ok(Some(st)) = child.try_wait() {
        p.last_exit = Some(st);
        p.child = None;
        p.pidfd = None;
        return;
    }
    let pid = nix::unistd::Pid::from_raw(p.pid as i32);
    let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    let timeout = if p.background {
        timeout.max(BACKGROUND_STOP_TIMEOUT)
    } else {
        timeout
    };
    let deadline = Instant::now() + timeout;
    loop {
        if let Ok(Some(st)) = child.try_wait() {
            p.last_exit = Some(st);
            break;
        }
        let now = Instant::now();
        if now >= deadline {
            let _ = child.kill();
            p.last_exit = child.wait().ok();
            break;
        }
        match (
            p.pidfd.as_ref(),
            WaitSetBuilder::new().create::<ipc::Service>(),
        ) {
            (Some(fd), Ok(ws)) => {
                if let Ok(_g) = ws.attach_notification(fd) {
                    // A second Ctrl-C while stopping ends the wait early; the loop then kills.
                    if let Ok(WaitSetRunResult::Interrupt | WaitSetRunResult::TerminationRequest) =
                        ws.wait_and_process_once_with_timeout(
                            |_| CallbackProgression::Stop,
                            deadline - now,
                        )
                    {
                        let _ = child.kill();
                    }
                }
            }
            _ => {
                // No pidfd (very old kernel): fall back to a blocking wait after SIGKILL.
                let _ = child.kill();
                p.last_exit = child.wait().ok();
                break;
            }
        }
    }
    p.child = None;
    p.pidfd = None;
}

#[allow(clippy::too_many_arguments)]
fn build_summary(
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
        .map(|(p, s)| {
            let s = s.clone().unwrap_or_default();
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
        merged.last_tick = s.last_tick.or(merged.last_tick);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_look_like_dates() {
        let t = timestamp();
        assert_eq!(t.len(), 15, "{t}");
        assert!(t.starts_with("20"), "{t}");
        assert_eq!(&t[8..9], "-");
    }
}
