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
use crate::node::{self, NodeStats, stats_path};
use crate::samples::{
    ControlCommand, GraphControl, LifecycleState, NodeStatus, TrialOutcome, TrialResult,
};
use crate::summary::{NodeRecord, RunSummary, TopicRecord, TrialRecord};
use crate::topic::{TopicPublisher, TopicSubscriber};
use crate::topics;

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

/// Warns when a node did not get its `SCHED_FIFO` priority (no `CAP_SYS_NICE`, say): the
/// run goes on under the normal scheduler, where deadlines are missed more often.
fn check_realtime_priority(node: &str, pid: u32, priority: u8) {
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
    last_exit: Option<ExitStatus>,
    respawn_at: Option<Instant>,
    ready: bool,
}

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
        .map_err(|e| {
            let text = e.to_string();
            if text.contains("ExceedsMaxSupportedPublishers") {
                LaunchError::DomainBusy {
                    domain: domain.clone(),
                    topic: crate::topic::service_name(&domain, topics::GRAPH_CONTROL.name()),
                }
            } else {
                LaunchError::Ipc(text)
            }
        })?;
    let status = TopicSubscriber::open(&ipc, &domain, &topics::GRAPH_STATUS)
        .map_err(|e| LaunchError::Ipc(e.to_string()))?;
    let trials_sub = TopicSubscriber::open(&ipc, &domain, &topics::WORLD_TRIALS)
        .map_err(|e| LaunchError::Ipc(e.to_string()))?;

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

    let graph_path = run_dir.join("graph.toml");
    let mut procs: Vec<NodeProcess> = graph
        .nodes()
        .iter()
        .map(|n| NodeProcess {
            name: n.name().to_string(),
            role: n.role().unwrap_or("exec").to_string(),
            log: run_dir.join("logs").join(format!("{}.log", n.name())),
            child: None,
            pidfd: None,
            pid: 0,
            restarts: 0,
            last_exit: None,
            respawn_at: None,
            ready: false,
        })
        .collect();

    let spawn = |i: usize, p: &mut NodeProcess| -> Result<(), LaunchError> {
        let spec = &graph.nodes()[i];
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
        let (program, mut cmd) = match &spec.exec {
            Some(exec) => {
                let mut c = Command::new(exec.get_ref());
                c.args(&spec.args);
                (exec.get_ref().clone(), c)
            }
            None => {
                let mut c = Command::new(&opts.node_exe);
                c.arg("node")
                    .arg("--graph")
                    .arg(&graph_path)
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
        cmd.env("REFLEX_GRAPH", &graph_path)
            .env("REFLEX_NODE", &p.name)
            .env("REFLEX_NODE_INDEX", i.to_string())
            .env("REFLEX_DOMAIN", &domain)
            .env("REFLEX_RUN_DIR", &run_dir)
            .env("REFLEX_INCARNATION", p.restarts.to_string())
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(log2)
            // Own process group: a terminal's Ctrl-C reaches only the launcher, which then
            // stops the nodes in reverse order.
            .process_group(0);
        // SAFETY: prctl is async-signal-safe; it makes the kernel send SIGTERM to the node if
        // the launcher dies, so no orphan keeps running the robot.
        // Scheduling is set before exec so that every thread the node starts inherits it.
        let priority = graph.realtime_priority(i);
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
        if let Some(prio) = priority {
            check_realtime_priority(&p.name, p.pid, prio);
        }
        p.pidfd = PidFd::open(p.pid);
        p.child = Some(child);
        p.ready = false;
        p.respawn_at = None;
        Ok(())
    };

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
            if let Err(e) = spawn(i, &mut procs[i]) {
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
                    if let Some(p) = procs.get_mut(s.node_index as usize) {
                        p.ready = true;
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
            // Wake on samples, child exits, a pending restart, the duration, or for progress.
            let mut timeout = Duration::from_millis(250);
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
            let _ = status.drain(|s: &NodeStatus| {
                if s.node_index as usize == clock_index && s.state == LifecycleState::Done as u32 {
                    clock_done = true;
                }
                if s.state == LifecycleState::Ready as u32 {
                    if let Some(p) = procs.get_mut(s.node_index as usize) {
                        p.ready = true;
                    }
                }
            });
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
                    if let Err(e) = spawn(i, p) {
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

    let mut launcher_stats = NodeStats {
        name: "launcher".into(),
        role: "launcher".into(),
        pid: std::process::id(),
        ..NodeStats::default()
    };
    launcher_stats.record_publisher(&control);
    launcher_stats.record_subscriber(&status);
    launcher_stats.record_subscriber(&trials_sub);

    let summary = build_summary(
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
    let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
    std::fs::write(run_dir.join("summary.json"), text).map_err(|e| LaunchError::RunDir {
        path: run_dir.join("summary.json").display().to_string(),
        reason: e.to_string(),
    })?;
    Ok(summary)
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
    let stats: Vec<Option<NodeStats>> = procs
        .iter()
        .map(|p| {
            std::fs::read_to_string(stats_path(run_dir, &p.name))
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
        })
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
