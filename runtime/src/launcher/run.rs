//! One run of a graph: the launcher's own ports, the node processes, and the phases the
//! launcher takes them through. [`Run::open`] sets up, [`Run::start_nodes`] starts the
//! nodes and waits for their Ready, [`Run::supervise`] runs the graph (trials, restarts,
//! swaps, `reflex ps`) and [`Run::finish`] stops it and writes the summary.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use super::hot_swap::{
    ActiveSwap, SwapPhase, authorize, begin_swap, describe_incoming, drive_swap, refused,
    swap_record,
};
use super::process::{NodeProcess, Spawner, check_realtime_priority, describe, log_tail};
use super::progress::Progress;
use super::report::build_summary;
use super::spare_slots::SpareSlots;
use super::{
    GRAPH_IMAGE_FILE, LAUNCHER_SOURCE, LaunchError, LaunchOptions, RunEnd, SUMMARY_FILE,
    make_run_dir,
};
use crate::disk_space::ReservedFile;
use crate::graph::{Graph, RestartKind};
use crate::node::{self, NodeStats};
use crate::ps::PsServer;
use crate::samples::{
    ControlCommand, GraphControl, LifecycleState, NodeStatus, SafetyEvent, SafetyRule,
    TrialOutcome, TrialResult,
};
use crate::summary::{RunSummary, SwapRecord, TrialRecord};
use crate::swap::{self, ControlServer, SwapCommand, SwapOutcome, SwapResult};
use crate::topic::{TopicPublisher, TopicSubscriber};
use crate::topics;

/// The trials reported so far.
#[derive(Debug, Default)]
struct Trials {
    records: Vec<TrialRecord>,
    successes: u32,
    last_tick: u64,
}

impl Trials {
    /// Adds a trial result; with `only_new`, not one already counted (the last queued
    /// results, read again after the stop).
    fn add(&mut self, t: &TrialResult, only_new: bool) {
        if only_new && self.records.last().is_some_and(|r| r.trial >= t.trial) {
            return;
        }
        let outcome = TrialOutcome::from_code(t.outcome).unwrap_or(TrialOutcome::Failure);
        if outcome == TrialOutcome::Success {
            self.successes += 1;
        }
        self.last_tick = self.last_tick.max(t.header.tick);
        self.records.push(TrialRecord {
            trial: t.trial,
            outcome: outcome.as_str().to_string(),
            ticks: t.ticks,
        });
    }
}

/// A graph being run.
pub(super) struct Run<'a> {
    opts: &'a LaunchOptions,
    graph: &'a Graph,
    domain: String,
    run_dir: PathBuf,
    ipc: Node<ipc::Service>,
    control: TopicPublisher<GraphControl>,
    status: TopicSubscriber<NodeStatus>,
    trials_sub: TopicSubscriber<TrialResult>,
    /// The last look read many trials: look again sooner ([`Run::step`]).
    trials_pouring: bool,
    server: Option<ControlServer>,
    ps_server: Option<PsServer>,
    safety_events: Option<TopicSubscriber<SafetyEvent>>,
    handover_dir: PathBuf,
    spawner: Spawner<'a>,
    procs: Vec<NodeProcess>,
    /// Processes a swap ended, asked to stop and finished without blocking the loop.
    retiring: Vec<NodeProcess>,
    /// Per node: the highest incarnation handed out so far.
    next_incarnation: Vec<u32>,
    /// Per node: whether its next Ready (a restarted learner's) gets the learner authority.
    reauthorize: Vec<bool>,
    swap_records: Vec<SwapRecord>,
    /// Ticks each node has reported (heartbeats), for `reflex ps`.
    live_ticks: Vec<u64>,
    trials: Trials,
    active: Option<ActiveSwap>,
    /// The learner command topic's spare publisher slots, held while nobody needs them.
    spare_slots: SpareSlots,
    progress: Progress,
    started: Instant,
    /// The space `summary.json` is written into at the end, held from the start.
    summary_file: Option<ReservedFile>,
}

/// Most status samples the launcher takes in one supervision step: four times the topic's
/// buffer, far more than a graph's nodes report in 50 ms.
const STATUS_PER_STEP: usize = 4 * topics::GRAPH_STATUS.spec.subscriber_buffer;

/// Space held for `summary.json`: far more than a graph's nodes and topics take, and a
/// few thousand trial records.
const SUMMARY_RESERVE: u64 = 1 << 20;

/// Holds the space `summary.json` is written into at the end, so that a disk filled
/// during the run (by the recording, say) still takes the run's record. A run directory
/// without that much room is refused before anything starts.
fn reserve_summary(run_dir: &Path) -> Result<ReservedFile, LaunchError> {
    let path = run_dir.join(SUMMARY_FILE);
    // An earlier run's summary in the same --out directory would be misread as this one's.
    let _ = std::fs::remove_file(&path);
    ReservedFile::create(&path, SUMMARY_RESERVE).map_err(|e| LaunchError::RunDir {
        path: path.display().to_string(),
        reason: format!(
            "cannot hold {SUMMARY_RESERVE} bytes for the run's summary: {e} ({} bytes free)",
            crate::disk_space::free_bytes(run_dir).map_or("?".into(), |f| f.to_string())
        ),
    })
}

fn ipc_error(e: impl std::fmt::Display) -> LaunchError {
    LaunchError::Ipc(e.to_string())
}

impl<'a> Run<'a> {
    /// Creates the run directory and the launcher's ports; starts no node.
    pub fn open(opts: &'a LaunchOptions) -> Result<Self, LaunchError> {
        let graph = &opts.graph;
        let domain = opts
            .domain
            .clone()
            .unwrap_or_else(|| graph.name().to_string());
        let cleaned = node::remove_dead_nodes();
        let run_dir = make_run_dir(opts)?;
        let summary_file = reserve_summary(&run_dir)?;
        if cleaned > 0 && !opts.quiet {
            eprintln!("reflex: removed stale iceoryx2 resources of {cleaned} dead node(s)");
        }
        let ipc = node::create_ipc_node(&format!("{domain}/launcher")).map_err(ipc_error)?;
        let control = TopicPublisher::open(&ipc, &domain, &topics::GRAPH_CONTROL, LAUNCHER_SOURCE)
            .map_err(|e| match e {
                crate::topic::TopicError::PublisherLimit { .. } => LaunchError::DomainBusy {
                    domain: domain.clone(),
                    topic: crate::topic::service_name(&domain, topics::GRAPH_CONTROL.name()),
                },
                e => ipc_error(e),
            })?;
        // This launcher owns the domain now; hand-overs left by one that died are not ours.
        let handover_dir = swap::handover_dir(&run_dir, &domain);
        if !handover_dir.starts_with(&run_dir) {
            let _ = std::fs::remove_dir_all(&handover_dir);
        }
        let status =
            TopicSubscriber::open(&ipc, &domain, &topics::GRAPH_STATUS).map_err(ipc_error)?;
        // Polled, without a listener: a listener's wake-up is a datagram the world sends on
        // every trial, about 1.5 % of a lockstep loop's core at 700 trials/s.
        let trials_sub = TopicSubscriber::open_polled(
            &ipc,
            &domain,
            &topics::WORLD_TRIALS,
            crate::topic::RECORDER_BUFFER,
        )
        .map_err(ipc_error)?;
        // The hot-swap service and the safety events it counts missed ticks from. Opened
        // before the nodes start: under contention iceoryx2 may take a while to create a
        // service, which must not eat into the run's duration.
        let server = match ControlServer::create(&ipc, &domain) {
            Ok(s) => Some(s),
            Err(e) => {
                eprintln!("reflex: warning: hot-swap unavailable: {e}");
                None
            }
        };
        let ps_server = PsServer::create(&ipc, &domain, &run_dir).ok();
        let safety_events = TopicSubscriber::open_polled(
            &ipc,
            &domain,
            &topics::SAFETY_EVENTS,
            crate::topic::RECORDER_BUFFER,
        )
        .ok();
        let procs: Vec<NodeProcess> = graph
            .nodes()
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let log = run_dir.join("logs").join(format!("{}.log", n.name()));
                NodeProcess::new(
                    n.name(),
                    n.role().unwrap_or("exec"),
                    log,
                    graph.is_background(i),
                )
            })
            .collect();
        let n = procs.len();
        // Before any node starts: no process outside the graph gets the spare slot.
        let mut spare_slots = SpareSlots::of(graph);
        spare_slots.take(&ipc, &domain);
        let spawner = Spawner {
            graph,
            node_exe: &opts.node_exe,
            domain: domain.clone(),
            run_dir: run_dir.clone(),
            graph_path: run_dir.join(GRAPH_IMAGE_FILE),
            doorbells: crate::doorbell::Doorbells::create(n)
                .inspect_err(|e| {
                    crate::log_line!("reflex: no futex doorbells ({e}); futex waits will poll")
                })
                .ok(),
        };
        Ok(Self {
            opts,
            graph,
            domain,
            run_dir,
            ipc,
            control,
            status,
            trials_sub,
            server,
            ps_server,
            safety_events,
            handover_dir,
            spawner,
            procs,
            retiring: Vec::new(),
            next_incarnation: vec![0; n],
            reauthorize: vec![false; n],
            swap_records: Vec::new(),
            live_ticks: vec![0; n],
            trials: Trials::default(),
            trials_pouring: false,
            active: None,
            spare_slots,
            progress: Progress::new(graph.trials(), opts.quiet),
            started: Instant::now(),
            summary_file: Some(summary_file),
        })
    }

    fn say(&self, line: String) {
        if !self.opts.quiet {
            eprintln!("{line}");
        }
    }

    /// Starts the nodes in two phases: background nodes (the recorder) first, so that they
    /// are subscribed before any other node publishes (its Ready included); then the rest.
    /// Each phase waits for its nodes' Ready. `Ok(true)`: interrupted meanwhile.
    pub fn start_nodes(&mut self) -> Result<bool, LaunchError> {
        let g = self.graph;
        self.say(format!(
            "reflex: launching graph {:?} ({}, {} nodes, seed {}) in domain {:?}; run directory {}",
            g.name(),
            if g.mode() == crate::clock::ClockMode::Realtime {
                format!("realtime {} Hz", g.rate_hz())
            } else {
                "lockstep".to_string()
            },
            g.nodes().len(),
            g.seed(),
            self.domain,
            self.run_dir.display()
        ));
        let deadline = Instant::now() + self.opts.startup_timeout;
        for background_phase in [true, false] {
            let phase: Vec<usize> = (0..self.procs.len())
                .filter(|&i| g.is_background(i) == background_phase)
                .collect();
            for &i in &phase {
                self.spawner.spawn(i, &mut self.procs[i], None)?;
            }
            if self.await_ready(deadline)? {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Waits until every started node is ready. `Ok(true)`: interrupted.
    fn await_ready(&mut self, deadline: Instant) -> Result<bool, LaunchError> {
        while self.procs.iter().any(|p| p.is_running() && !p.ready) {
            let now = Instant::now();
            if now >= deadline {
                let missing: Vec<String> = self
                    .procs
                    .iter()
                    .filter(|p| p.is_running() && !p.ready)
                    .map(|p| p.name.clone())
                    .collect();
                return Err(LaunchError::StartupTimeout(
                    self.opts.startup_timeout,
                    missing.join(", "),
                ));
            }
            if self.wait(deadline - now)? {
                return Ok(true);
            }
            let (graph, procs) = (self.graph, &mut self.procs);
            let _ = self.status.drain(|s: &NodeStatus| {
                let i = s.node_index as usize;
                if let (true, Some(p)) = (s.state == LifecycleState::Ready as u32, procs.get_mut(i))
                {
                    p.ready = true;
                    check_realtime_priority(&p.name, p.pid, graph.realtime_priority(i));
                }
            });
            let exited = self
                .procs
                .iter_mut()
                .position(|p| !p.ready && p.reap().is_some());
            if let Some(p) = exited.map(|i| &self.procs[i]) {
                let st = p.last_exit.map(|s| describe(&s)).unwrap_or_default();
                return Err(LaunchError::StartupFailed {
                    node: p.name.clone(),
                    status: format!("ended with {st}"),
                    log: p.log.display().to_string(),
                    tail: log_tail(&p.log, 12),
                });
            }
        }
        Ok(false)
    }

    /// Waits up to `timeout` for a status or a process exit. `Ok(true)`: interrupted
    /// (Ctrl-C, SIGTERM).
    fn wait(&self, timeout: Duration) -> Result<bool, LaunchError> {
        let ws = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| LaunchError::Ipc(format!("launcher WaitSet: {e:?}")))?;
        let _status = ws.attach_notification(self.status.listener());
        let _exits: Vec<_> = self
            .procs
            .iter()
            .chain(self.active.as_ref().map(|a| &a.incoming))
            .chain(&self.retiring)
            .filter_map(NodeProcess::pidfd)
            .map(|fd| ws.attach_notification(fd))
            .collect();
        let res = ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout);
        Ok(matches!(
            res,
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt)
        ))
    }

    /// Starts the clock and runs the graph until its budget is spent, it is interrupted, or
    /// a node fails for good.
    pub fn supervise(&mut self) -> RunEnd {
        self.started = Instant::now();
        let start = GraphControl {
            command: ControlCommand::Start as u32,
            ..GraphControl::default()
        };
        if let Err(e) = self.control.publish(0, start) {
            return RunEnd::NodeFailed(format!("cannot start the clock: {e}"));
        }
        let deadline = self
            .graph
            .duration_s()
            .map(|d| self.started + Duration::from_secs_f64(d));
        loop {
            if let Some(end) = self.step(deadline) {
                return end;
            }
        }
    }

    /// One turn of the supervision loop; `Some` when the run is over.
    fn step(&mut self, deadline: Option<Instant>) -> Option<RunEnd> {
        let now = Instant::now();
        if deadline.is_some_and(|d| now >= d) {
            return Some(RunEnd::Completed);
        }
        // Wake on statuses, child exits, a pending restart, the duration, or for trials and
        // progress; often enough to pick up a swap request and follow a swap in progress,
        // and to read trials long before their queue fills.
        let busy = self.active.is_some() || !self.retiring.is_empty() || self.trials_pouring;
        let mut timeout = Duration::from_millis(if busy { 5 } else { 50 });
        if let Some(d) = deadline {
            timeout = timeout.min(d - now);
        }
        for at in self.procs.iter().filter_map(|p| p.respawn_at) {
            timeout = timeout.min(at.saturating_duration_since(now));
        }
        match self.wait(timeout) {
            Ok(true) => return Some(RunEnd::Interrupted),
            Ok(false) => {}
            Err(e) => return Some(RunEnd::NodeFailed(e.to_string())),
        }
        let trials = &mut self.trials;
        let read = self.trials_sub.drain(|t| trials.add(t, false)).unwrap_or(0);
        // A lossless queue that fills holds the world: look sooner while trials pour in
        // (an eighth of the queue in one look), until they slow to a trickle (a 64th), so
        // that the interval does not flip at one rate.
        let buffer = crate::topic::RECORDER_BUFFER;
        self.trials_pouring = read >= buffer / if self.trials_pouring { 64 } else { 8 };
        let (statuses, clock_done) = self.take_statuses();
        self.count_missed_ticks();
        self.answer_ps();
        self.serve_swap_request();
        self.advance_swap(&statuses);
        let timeout = self.opts.stop_timeout;
        self.retiring.retain_mut(|p| !p.poll_stop(timeout));
        self.hold_spare_slots();
        self.progress.update(
            self.trials.records.len() as u32,
            self.graph.trials(),
            self.trials.successes,
            self.trials.last_tick,
        );
        if clock_done {
            return Some(RunEnd::Completed);
        }
        self.reap_exits()
            .or_else(|| self.respawn_due())
            .map(RunEnd::NodeFailed)
    }

    /// Reads the nodes' statuses: heartbeats, Ready (of a restarted node), Done (of the
    /// clock). Returns them, for a swap in progress, and whether the clock is done.
    fn take_statuses(&mut self) -> (Vec<NodeStatus>, bool) {
        let mut statuses: Vec<NodeStatus> = Vec::new();
        // Bounded: a node (or any process of the user) flooding this lossless topic must
        // never hold the launcher in one step; what is left is read in the next.
        let _ = self
            .status
            .drain_at_most(STATUS_PER_STEP, |s: &NodeStatus| statuses.push(*s));
        let mut clock_done = false;
        for s in &statuses {
            let i = s.node_index as usize;
            let Some(p) = self.procs.get_mut(i) else {
                continue;
            };
            // Heartbeats of the process in charge only (not a swap's shadow).
            let progress_report =
                s.state == LifecycleState::Running as u32 || s.state == LifecycleState::Done as u32;
            if p.incarnation == s.header.incarnation && progress_report {
                self.live_ticks[i] = s.ticks_processed;
            }
            if i == self.graph.clock_node && s.state == LifecycleState::Done as u32 {
                clock_done = true;
            }
            let swapping = self.active.as_ref().is_some_and(|a| a.node == i);
            if s.state == LifecycleState::Ready as u32 && !swapping {
                p.ready = true;
                check_realtime_priority(&p.name, p.pid, self.graph.realtime_priority(i));
                // A restarted learner takes over the authority of the one it replaces
                // (after a swap the supervisor follows only one).
                if std::mem::take(&mut self.reauthorize[i]) {
                    let _ = self.control.publish(0, authorize(i, p.incarnation));
                }
            }
        }
        (statuses, clock_done)
    }

    /// Counts the stale-command interventions during a swap: the ticks it cost.
    fn count_missed_ticks(&mut self) {
        let (Some(events), active) = (&self.safety_events, &mut self.active) else {
            return;
        };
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

    fn answer_ps(&self) {
        if let Some(ps) = &self.ps_server {
            ps.answer(|| self.process_table());
        }
    }

    /// `reflex ps`'s table: the nodes in start order, then a swap's incoming learner.
    fn process_table(&self) -> Vec<crate::ps::ProcessView> {
        use crate::ps::{ProcessState, ProcessView};
        let mut rows: Vec<ProcessView> = self
            .procs
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let state = if p.respawn_at.is_some() {
                    ProcessState::Restarting
                } else if !p.is_running() {
                    ProcessState::Exited
                } else if p.ready {
                    ProcessState::Running
                } else {
                    ProcessState::Starting
                };
                ProcessView {
                    name: p.name.clone(),
                    role: p.role.clone(),
                    pid: if p.is_running() { p.pid } else { 0 },
                    incarnation: p.incarnation,
                    restarts: p.restarts,
                    state: state.as_str().to_string(),
                    ticks_processed: self.live_ticks[i],
                    active_learner: self.graph.is_learner(i) && state == ProcessState::Running,
                }
            })
            .collect();
        if let Some(a) = self.active.as_ref().filter(|a| a.incoming.is_running()) {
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

    /// Takes a pending `reflex swap` request, refuses it or begins the swap.
    fn serve_swap_request(&mut self) {
        // The last swap's outgoing process is still stopping and holds its ports, the
        // learner command slot among them: the next request waits in the queue until it
        // has gone, rather than fail for want of a slot.
        if !self.retiring.is_empty() {
            return;
        }
        let Some(pending) = self.server.as_ref().and_then(ControlServer::poll) else {
            return;
        };
        let cmd = match SwapCommand::decode(&pending) {
            Err(e) => return swap::reply(pending, &refused(format!("bad request: {e}"))),
            Ok(_) if self.active.is_some() => {
                let why = "a swap is already in progress; try again when it ends";
                return swap::reply(pending, &refused(why.into()));
            }
            Ok(cmd) => cmd,
        };
        let begun = begin_swap(
            &cmd,
            self.graph,
            &self.procs,
            &self.next_incarnation,
            &self.run_dir,
        );
        let mut a = match begun {
            Ok(a) => a,
            Err(why) => {
                self.swap_records.push(SwapRecord {
                    node: cmd.node.clone(),
                    from: cmd.node.clone(),
                    to: describe_incoming(&cmd, 0),
                    outcome: SwapOutcome::Refused.as_str().into(),
                    duration_ms: 0.0,
                    missed_ticks: 0,
                    message: why.clone(),
                });
                return swap::reply(pending, &refused(why));
            }
        };
        self.next_incarnation[a.node] = a.to;
        // The incoming learner needs the spare slot.
        self.spare_slots.release();
        self.progress.println(&format!(
            "reflex: swapping {:?}: incarnation {} -> {} ({})",
            self.procs[a.node].name, a.from, a.to, a.to_label
        ));
        a.request = Some(pending);
        if a.phase == SwapPhase::Checkpoint {
            let ask = GraphControl {
                command: ControlCommand::Checkpoint as u32,
                target_node: a.node as u32,
                target_incarnation: a.from,
                ..GraphControl::default()
            };
            let _ = self.control.publish(0, ask);
        } else if let Err(e) = self.spawner.spawn(a.node, &mut a.incoming, Some(&a.spawn)) {
            a.fail = Some(e.to_string());
        }
        self.active = Some(a);
    }

    /// Moves a swap in progress on; reports its result when it is over.
    fn advance_swap(&mut self, statuses: &[NodeStatus]) {
        let Some(mut a) = self.active.take() else {
            return;
        };
        let finished = drive_swap(
            &mut a,
            statuses,
            &mut self.control,
            &mut self.procs,
            &self.spawner,
            &mut self.retiring,
            &self.handover_dir,
        );
        match finished {
            None => self.active = Some(a),
            Some(result) => self.swap_ended(a, result),
        }
    }

    fn swap_ended(&mut self, mut a: ActiveSwap, result: SwapResult) {
        let name = &self.procs[a.node].name;
        self.progress.println(&format!(
            "reflex: swap of {name:?} {}: {}",
            result.outcome.as_str(),
            result.message
        ));
        self.swap_records.push(swap_record(name, &a, &result));
        if let Some(pending) = a.request.take() {
            swap::reply(pending, &result);
        }
    }

    /// Collects exited nodes: schedules the restart of one that may restart, else
    /// returns why the run fails.
    fn reap_exits(&mut self) -> Option<String> {
        let mut failure = None;
        for (i, p) in self.procs.iter_mut().enumerate() {
            let Some(st) = p.reap() else {
                continue;
            };
            let policy = self.graph.nodes()[i].restart;
            let failed = !st.success();
            let restartable = failed && policy.policy == RestartKind::OnFailure;
            if restartable && p.restarts < policy.max_restarts {
                let backoff = Duration::from_millis(
                    policy.backoff_ms.saturating_mul(1 << p.restarts.min(16)),
                );
                self.progress.println(&format!(
                    "reflex: node {:?} ended with {}; restarting in {backoff:?} (restart {} of {})",
                    p.name,
                    describe(&st),
                    p.restarts + 1,
                    policy.max_restarts
                ));
                p.respawn_at = Some(Instant::now() + backoff);
            } else if failure.is_none() {
                failure = Some(format!(
                    "node {:?} ended with {}{}; last lines of {}:\n{}",
                    p.name,
                    describe(&st),
                    if restartable {
                        " and has no restarts left"
                    } else {
                        ""
                    },
                    p.log.display(),
                    log_tail(&p.log, 8)
                ));
            }
        }
        failure
    }

    /// Takes the learner command topic's spare slots back once no swap is under way and
    /// every learner is in place (none retiring, waiting for a restart or for its Ready).
    fn hold_spare_slots(&mut self) {
        let learner_pending = (0..self.procs.len()).any(|i| {
            self.graph.is_learner(i) && (self.procs[i].respawn_at.is_some() || self.reauthorize[i])
        });
        if self.active.is_none() && self.retiring.is_empty() && !learner_pending {
            self.spare_slots.take(&self.ipc, &self.domain);
        }
    }

    /// Restarts the nodes whose back-off is over; returns why one could not be started.
    fn respawn_due(&mut self) -> Option<String> {
        let now = Instant::now();
        for i in 0..self.procs.len() {
            if self.procs[i].respawn_at.is_none_or(|at| at > now) {
                continue;
            }
            // Stale resources of the dead incarnation would block its single-publisher
            // topics; clean them before the new one opens its ports.
            node::remove_dead_nodes();
            self.next_incarnation[i] += 1;
            let p = &mut self.procs[i];
            p.restarts += 1;
            p.incarnation = self.next_incarnation[i];
            if self.graph.is_learner(i) {
                self.reauthorize[i] = true;
                // The dead incarnation's slot may not be free yet: give the new one ours.
                self.spare_slots.release();
            }
            if let Err(e) = self.spawner.spawn(i, p, None) {
                return Some(e.to_string());
            }
        }
        None
    }

    /// Stops every process, blocking: the clock first, then the rest in reverse order.
    /// Returns which nodes were still running (or not yet collected) when asked to stop.
    pub fn stop_all(&mut self) -> Vec<bool> {
        let running = self.procs.iter().map(NodeProcess::is_running).collect();
        let timeout = self.opts.stop_timeout;
        // The clock stops first, so no tick runs past the end of the run (a `--duration`
        // run would otherwise keep ticking while the others stop).
        if let Some(clock) = self.procs.get_mut(self.graph.clock_node) {
            clock.stop(timeout);
        }
        for p in self.procs.iter_mut().rev() {
            p.stop(timeout);
        }
        for p in &mut self.retiring {
            p.stop(timeout);
        }
        self.retiring.clear();
        running
    }

    /// Why the run fails after all, if a node that was `stopped` (running when asked to
    /// stop) ended badly: the first such node, with its log's last lines.
    fn failed_while_stopping(&self, stopped: &[bool]) -> Option<String> {
        self.procs.iter().zip(stopped).find_map(|(p, &stopped)| {
            let st = p.last_exit.filter(|st| stopped && !st.success())?;
            Some(format!(
                "node {:?} ended with {} while stopping; last lines of {}:\n{}",
                p.name,
                describe(&st),
                p.log.display(),
                log_tail(&p.log, 8)
            ))
        })
    }

    /// Ends a swap the run outlived: the incoming learner goes, and the caller hears why.
    fn abandon_swap(&mut self) {
        let Some(mut a) = self.active.take() else {
            return;
        };
        a.incoming.stop(self.opts.stop_timeout);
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
        self.swap_ended(a, result);
    }

    /// Stops the graph and writes `summary.json`.
    pub fn finish(mut self, end: RunEnd) -> Result<RunSummary, LaunchError> {
        if matches!(end, RunEnd::Interrupted) {
            // A signal that woke the WaitSet with EINTR is still pending in iceoryx2's
            // signal flag; consume it here, or the first wait while stopping would read it
            // as a second Ctrl-C and SIGKILL the first node instead of stopping it cleanly.
            let _ = self.ipc.wait(Duration::ZERO);
        }
        let wall = self.started.elapsed().as_secs_f64();
        self.progress.finish();
        let stop = GraphControl {
            command: ControlCommand::Stop as u32,
            ..GraphControl::default()
        };
        let _ = self.control.publish(self.trials.last_tick, stop);
        self.abandon_swap();
        match &end {
            RunEnd::Interrupted => {
                self.say("reflex: interrupted; stopping nodes in reverse order".into())
            }
            RunEnd::NodeFailed(msg) => eprintln!("reflex: {msg}"),
            RunEnd::Completed => {}
        }
        let stopped = self.stop_all();
        // A run that reached its end still fails if a node failed while stopping: the
        // recorder closing its files on a disk that filled, a node that could not write
        // its stats, one killed for overrunning the stop timeout.
        let end = match end {
            RunEnd::Completed => match self.failed_while_stopping(&stopped) {
                Some(msg) => {
                    eprintln!("reflex: {msg}");
                    RunEnd::NodeFailed(msg)
                }
                None => RunEnd::Completed,
            },
            other => other,
        };
        // Trial results published just before the stop are still queued.
        let trials = &mut self.trials;
        let _ = self.trials_sub.drain(|t| trials.add(t, true));
        if let Err(e) = swap::archive_handovers(&self.handover_dir, &self.run_dir) {
            eprintln!(
                "reflex: warning: hand-over checkpoints stay in {}: {e}",
                self.handover_dir.display()
            );
        }
        let mut launcher = NodeStats {
            name: "launcher".into(),
            role: "launcher".into(),
            pid: std::process::id(),
            ..NodeStats::default()
        };
        launcher.record_publisher(&self.control);
        launcher.record_subscriber(&self.status);
        launcher.record_subscriber(&self.trials_sub);
        let trials = std::mem::take(&mut self.trials);
        let mut summary = build_summary(
            self.graph,
            &self.domain,
            &self.run_dir,
            &self.procs,
            launcher,
            trials.records,
            trials.successes,
            wall,
            &end,
        );
        summary.swaps = std::mem::take(&mut self.swap_records);
        for n in &summary.nodes {
            if !n.counts_are_final() {
                eprintln!(
                    "reflex: warning: node {} ended with {} before it wrote its stats; \
                     its counts in the summary are {}",
                    n.name,
                    n.exit_status,
                    if n.stats == "none" {
                        "missing"
                    } else {
                        "from its last snapshot, up to a second short"
                    }
                );
            }
        }
        let path = self.run_dir.join(SUMMARY_FILE);
        let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
        let written = match self.summary_file.take() {
            Some(reserved) => reserved.commit(text.as_bytes()),
            None => std::fs::write(&path, text),
        };
        written.map_err(|e| LaunchError::RunDir {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Ok(summary)
    }
}
