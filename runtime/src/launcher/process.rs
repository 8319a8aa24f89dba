//! One node's process as the launcher sees it: how it is started, whether it has exited,
//! and how it is stopped (SIGTERM, then SIGKILL after a bound), blocking at the end of a
//! run or without blocking while the graph runs.

use std::fs::File;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use super::LaunchError;
use crate::graph::Graph;
use crate::node;

/// How long a background node (the recorder) may take to finish its files after SIGTERM:
/// a recording cut short by a kill loses its summary, and the loop has stopped by then.
const BACKGROUND_STOP_TIMEOUT: Duration = Duration::from_secs(120);

/// A child's pidfd: readable once the process has exited, so a `WaitSet` can wake on it.
#[derive(Debug)]
pub(super) struct PidFd(FileDescriptor);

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

/// One node process (or none, between a crash and its restart) and what the launcher
/// knows of it.
#[derive(Debug)]
pub(super) struct NodeProcess {
    pub name: String,
    pub role: String,
    pub log: PathBuf,
    child: Option<Child>,
    pidfd: Option<PidFd>,
    pub pid: u32,
    pub restarts: u32,
    /// The process's `REFLEX_INCARNATION`: 0, then one more per restart or hot-swap.
    pub incarnation: u32,
    pub last_exit: Option<ExitStatus>,
    pub respawn_at: Option<Instant>,
    pub ready: bool,
    /// Outside the loop (the recorder): given longer to stop, since it is finishing files.
    background: bool,
    /// SIGTERM sent at this time by [`NodeProcess::request_stop`]; SIGKILL when it is past
    /// the stop timeout.
    stop_requested: Option<Instant>,
}

/// What is different about a process started as a hot-swap's incoming side.
#[derive(Debug, Clone, Default)]
pub(super) struct SwapSpawn {
    /// `REFLEX_SWAP_CHECKPOINT`: the state to start from (empty: untrained).
    pub checkpoint: PathBuf,
    /// A copy of the graph with the node's params changed (`--learner`).
    pub graph: Option<PathBuf>,
    /// An executable and arguments instead of the node's own (`--exec`).
    pub exec: Option<(String, Vec<String>)>,
}

/// Where and how node processes are started: the same for every node of a run.
#[derive(Debug)]
pub(super) struct Spawner<'a> {
    pub graph: &'a Graph,
    pub node_exe: &'a Path,
    pub domain: String,
    pub run_dir: PathBuf,
    /// The graph image the nodes read (`graph.json`).
    pub graph_path: PathBuf,
    /// The run's futex doorbells, inherited by every node (`None` if the kernel refused a
    /// memfd: futex waits then poll).
    pub doorbells: Option<crate::doorbell::Doorbells>,
}

impl NodeProcess {
    /// A node not started yet.
    pub fn new(name: &str, role: &str, log: PathBuf, background: bool) -> Self {
        Self {
            name: name.to_string(),
            role: role.to_string(),
            log,
            child: None,
            pidfd: None,
            pid: 0,
            restarts: 0,
            incarnation: 0,
            last_exit: None,
            respawn_at: None,
            ready: false,
            background,
            stop_requested: None,
        }
    }

    /// Whether a process is running (not yet reaped).
    pub fn is_running(&self) -> bool {
        self.child.is_some()
    }

    /// Its pidfd, to wake a wait set when it exits.
    pub fn pidfd(&self) -> Option<&PidFd> {
        self.pidfd.as_ref()
    }

    /// Collects the process if it has exited (non-blocking).
    pub fn reap(&mut self) -> Option<ExitStatus> {
        let child = self.child.as_mut()?;
        match child.try_wait() {
            Ok(Some(st)) => {
                self.child = None;
                self.pidfd = None;
                self.last_exit = Some(st);
                self.stop_requested = None;
                Some(st)
            }
            _ => None,
        }
    }

    fn stop_timeout(&self, timeout: Duration) -> Duration {
        if self.background {
            timeout.max(BACKGROUND_STOP_TIMEOUT)
        } else {
            timeout
        }
    }

    fn sigterm(&self) {
        let pid = nix::unistd::Pid::from_raw(self.pid as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    }

    /// Sends SIGTERM and returns at once; [`NodeProcess::poll_stop`] finishes the job. The
    /// launcher's loop stays free meanwhile: a node that is stopping may need the launcher
    /// to drain its lossless status topic before it can exit.
    pub fn request_stop(&mut self) {
        self.respawn_at = None;
        if self.reap().is_some() || self.child.is_none() {
            return;
        }
        self.sigterm();
        self.stop_requested = Some(Instant::now());
    }

    /// For a process asked to stop: `true` once it is gone, SIGKILLed if it outlived
    /// `timeout`.
    pub fn poll_stop(&mut self, timeout: Duration) -> bool {
        if self.reap().is_some() || self.child.is_none() {
            return true;
        }
        let asked = *self.stop_requested.get_or_insert_with(Instant::now);
        if asked.elapsed() >= self.stop_timeout(timeout) {
            if let Some(child) = self.child.as_mut() {
                let _ = child.kill();
                self.last_exit = child.wait().ok();
            }
            self.child = None;
            self.pidfd = None;
            self.stop_requested = None;
            return true;
        }
        false
    }

    /// SIGTERM, wait up to `timeout` on the pidfd, then SIGKILL: the end of a run.
    pub fn stop(&mut self, timeout: Duration) {
        self.respawn_at = None;
        if self.reap().is_some() || self.child.is_none() {
            return;
        }
        if self.stop_requested.is_none() {
            self.sigterm();
        }
        let deadline =
            self.stop_requested.unwrap_or_else(Instant::now) + self.stop_timeout(timeout);
        while !self.wait_until(deadline) {}
        self.child = None;
        self.pidfd = None;
        self.stop_requested = None;
    }

    /// One wait for the exit, up to `deadline`; `true` when the process is gone.
    fn wait_until(&mut self, deadline: Instant) -> bool {
        let Some(child) = self.child.as_mut() else {
            return true;
        };
        if let Ok(Some(st)) = child.try_wait() {
            self.last_exit = Some(st);
            return true;
        }
        let now = Instant::now();
        let ws = WaitSetBuilder::new().create::<ipc::Service>();
        match (self.pidfd.as_ref(), ws) {
            (Some(fd), Ok(ws)) if now < deadline => {
                if let Ok(_g) = ws.attach_notification(fd) {
                    // A second Ctrl-C while stopping ends the wait early: kill.
                    if let Ok(WaitSetRunResult::Interrupt | WaitSetRunResult::TerminationRequest) =
                        ws.wait_and_process_once_with_timeout(
                            |_| CallbackProgression::Stop,
                            deadline - now,
                        )
                    {
                        let _ = child.kill();
                    }
                }
                false
            }
            _ => {
                // Past the deadline, or no pidfd (very old kernel): SIGKILL and reap.
                let _ = child.kill();
                self.last_exit = child.wait().ok();
                true
            }
        }
    }
}

impl Spawner<'_> {
    /// Starts node `i` as `p` (a hot-swap's incoming side with `swap`).
    pub fn spawn(
        &self,
        i: usize,
        p: &mut NodeProcess,
        swap: Option<&SwapSpawn>,
    ) -> Result<(), LaunchError> {
        let spec = &self.graph.nodes()[i];
        let node_graph = swap
            .and_then(|s| s.graph.clone())
            .unwrap_or(self.graph_path.clone());
        let (program, mut cmd) = self.command(i, &p.name, &node_graph, swap);
        if let Some(s) = swap {
            cmd.env(node::SWAP_CHECKPOINT_ENV, &s.checkpoint);
        }
        let log = open_log(&p.log)?;
        let log2 = log.try_clone().map_err(|e| LaunchError::RunDir {
            path: p.log.display().to_string(),
            reason: e.to_string(),
        })?;
        cmd.env("REFLEX_GRAPH", &node_graph)
            .env("REFLEX_NODE", &p.name)
            .env("REFLEX_NODE_INDEX", i.to_string())
            .env("REFLEX_DOMAIN", &self.domain)
            .env("REFLEX_RUN_DIR", &self.run_dir)
            .env("REFLEX_INCARNATION", p.incarnation.to_string())
            .env(
                crate::doorbell::DOORBELLS_ENV,
                self.doorbells
                    .as_ref()
                    .map_or(String::new(), |d| d.env_value()),
            )
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(log2)
            // Own process group: a terminal's Ctrl-C reaches only the launcher, which then
            // stops the nodes in reverse order.
            .process_group(0);
        // Built-in roles raise their own priority once they are set up (`report_ready`),
        // so that a node starting while the loop runs (a restart, the incoming side of a
        // hot-swap) cannot hold up the loop with its start-up work. An `exec` node cannot
        // be relied on to do that: it gets the priority before exec, inherited by its
        // threads, except as the incoming side of a swap.
        let priority = self
            .graph
            .realtime_priority(i)
            .filter(|_| spec.exec.is_some() && swap.is_none());
        // SAFETY: both calls are async-signal-safe; pdeathsig makes the kernel send SIGTERM
        // to the node if the launcher dies, so no orphan keeps running the robot.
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
        p.stop_requested = None;
        Ok(())
    }

    /// The program and command line of node `i`: its exec, or this binary's `node`.
    fn command(
        &self,
        i: usize,
        name: &str,
        node_graph: &Path,
        swap: Option<&SwapSpawn>,
    ) -> (String, Command) {
        let spec = &self.graph.nodes()[i];
        let exec = match swap.and_then(|s| s.exec.clone()) {
            Some(e) => Some(e),
            None => spec
                .exec
                .as_ref()
                .map(|e| (e.get_ref().clone(), spec.args.clone())),
        };
        match exec {
            Some((exe, args)) => {
                let mut c = Command::new(&exe);
                c.args(&args);
                (exe, c)
            }
            None => {
                let mut c = Command::new(self.node_exe);
                c.arg("node")
                    .arg("--graph")
                    .arg(node_graph)
                    .arg("--node")
                    .arg(name)
                    .arg("--domain")
                    .arg(&self.domain)
                    .arg("--run-dir")
                    .arg(&self.run_dir)
                    .args(&spec.args);
                (self.node_exe.display().to_string(), c)
            }
        }
    }
}

fn open_log(path: &Path) -> Result<File, LaunchError> {
    File::options()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| LaunchError::RunDir {
            path: path.display().to_string(),
            reason: e.to_string(),
        })
}

/// How a process ended, for messages.
pub(super) fn describe(status: &ExitStatus) -> String {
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

/// The last `lines` lines of a log, indented, for an error message.
pub(super) fn log_tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    let start = all.len().saturating_sub(lines);
    let tail = all[start..]
        .iter()
        .map(|l| format!("    {l}"))
        .collect::<Vec<_>>()
        .join("\n");
    match disk_full_note(path) {
        Some(note) => format!("    ({note})\n{tail}"),
        None => tail,
    }
}

/// Free space below which a node's failure is blamed on a full disk in the message.
const NEARLY_FULL_BYTES: u64 = 1 << 20;

/// "the disk holding <dir> is full", when it nearly is: a node's log on that disk may
/// have lost the lines that would have said so.
pub(super) fn disk_full_note(path: &Path) -> Option<String> {
    let dir = path.parent()?;
    let free = crate::disk_space::free_bytes(dir)?;
    (free < NEARLY_FULL_BYTES).then(|| {
        format!(
            "the disk holding {} is full: {free} bytes free; the log may have lost its last lines",
            dir.display()
        )
    })
}

/// Checks, when a node reports ready, that it runs at its `SCHED_FIFO` priority, setting it
/// from here if not (an `exec` node that started as a hot-swap's incoming side), and warns
/// when that is refused (no `CAP_SYS_NICE`, say): the run goes on under the normal
/// scheduler, where deadlines are missed more often.
pub(super) fn check_realtime_priority(node: &str, pid: u32, priority: Option<u8>) {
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
