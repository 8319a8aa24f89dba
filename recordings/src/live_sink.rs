//! The live half of the Rerun view: the same log stream the `.rrd` gets, sent to a viewer
//! over Rerun's own gRPC transport, through a bounded queue and a thread of its own, so
//! that a slow or absent viewer never holds up the file or the loop.
//!
//! - Data chunks go to the viewer only while it is connected; a chunk that finds the queue
//!   full, or no viewer, is dropped from the live stream and counted.
//! - The store info, the blueprint and the static chunks (the recording's properties,
//!   series names) are kept and sent again whenever a viewer connects, so a viewer started
//!   late, or restarted, still makes sense of the rest.
//! - The SDK's client, which would buffer without bound while it cannot connect and
//!   blocks on drop until it has sent everything, is only ever fed while connected, and is
//!   dropped on a thread of its own.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};
use rerun::log::LogMsg;
use rerun::sink::{GrpcSink, GrpcSinkConnectionState, LogSink, SinkFlushError};

/// Messages the live queue holds before data chunks are dropped.
pub const LIVE_QUEUE: usize = 4096;

/// How long closing the recording waits for the viewer to take what is queued.
pub const CLOSE_WAIT: Duration = Duration::from_secs(2);

/// How often a lost or absent viewer is tried again.
pub const RECONNECT_EVERY: Duration = Duration::from_secs(1);

/// A [`LogSink`] that forwards to a gRPC viewer without ever blocking for long.
pub struct LiveSink {
    tx: Option<Sender<Item>>,
    dropped: Arc<AtomicU64>,
}

/// What the forwarding thread is handed.
enum Item {
    /// A message for the viewer.
    Msg(LogMsg),
    /// Send what is held, then answer (bounded by [`CLOSE_WAIT`]).
    Flush(Sender<()>),
}

/// Why a live viewer address is unusable.
#[derive(Debug, thiserror::Error)]
#[error("live viewer {url:?}: {reason} (expected rerun+http://HOST:PORT/proxy)")]
pub struct LiveUrlError {
    /// The address given.
    pub url: String,
    /// What is wrong with it.
    pub reason: String,
}

/// Static chunks kept for a viewer that connects later: the recording's properties and
/// each plot's series names are logged once, at the start; more than this is not a
/// world's styling, and is only forwarded.
pub const KEPT_STATIC: usize = 1024;

/// Whether a viewer needs `msg` to read the rest: the recording's store info, the
/// blueprint, and static data (logged once, never again: properties, series names).
fn is_control(msg: &LogMsg) -> bool {
    match msg {
        LogMsg::ArrowMsg(store, arrow) => {
            store.kind() == rerun::StoreKind::Blueprint
                || rerun::log::Chunk::from_arrow_msg(arrow).is_ok_and(|c| c.is_static())
        }
        LogMsg::SetStoreInfo(_) | LogMsg::BlueprintActivationCommand(_) => true,
    }
}

/// Checks a viewer's address, `rerun+http://HOST:PORT/proxy`.
pub fn check_url(url: &str) -> Result<rerun::external::re_uri::ProxyUri, LiveUrlError> {
    url.parse().map_err(|e| LiveUrlError {
        url: url.to_string(),
        reason: format!("{e}"),
    })
}

impl LiveSink {
    /// A sink streaming to the viewer's gRPC proxy at `url`
    /// (`rerun+http://HOST:PORT/proxy`). It connects in the background and never fails
    /// later: a viewer that is not there only costs dropped live messages.
    pub fn connect(url: &str) -> Result<Self, LiveUrlError> {
        let uri = check_url(url)?;
        let (tx, rx) = crossbeam_channel::bounded(LIVE_QUEUE);
        let dropped = Arc::new(AtomicU64::new(0));
        let link = ViewerLink::new(uri, Arc::clone(&dropped));
        std::thread::Builder::new()
            .name("rerun-live".into())
            .spawn(move || link.forward_all(&rx))
            .map_err(|e| LiveUrlError {
                url: url.to_string(),
                reason: format!("cannot start its thread: {e}"),
            })?;
        Ok(Self {
            tx: Some(tx),
            dropped,
        })
    }

    /// A counter of messages the viewer missed, that outlives the sink.
    pub fn dropped_counter(&self) -> Arc<AtomicU64> {
        Arc::clone(&self.dropped)
    }
}

/// The forwarding thread's side: the SDK's client, remade when it gives up, and what a
/// newly connected viewer must be sent first.
struct ViewerLink {
    uri: rerun::external::re_uri::ProxyUri,
    grpc: GrpcSink,
    since: Instant,
    /// Whether the connected client has had the control messages.
    primed: bool,
    controls: Vec<LogMsg>,
    dropped: Arc<AtomicU64>,
}

impl ViewerLink {
    fn new(uri: rerun::external::re_uri::ProxyUri, dropped: Arc<AtomicU64>) -> Self {
        Self {
            grpc: GrpcSink::new(uri.clone()),
            uri,
            since: Instant::now(),
            primed: false,
            controls: Vec::new(),
            dropped,
        }
    }

    fn forward_all(mut self, rx: &Receiver<Item>) {
        for item in rx {
            match item {
                Item::Msg(msg) => self.forward(msg),
                Item::Flush(done) => {
                    if self.connected() {
                        let _ = self.grpc.flush_blocking(CLOSE_WAIT);
                    }
                    let _ = done.send(());
                }
            }
        }
        // The writer has closed the recording: whatever the client still holds is sent,
        // or given up on, here, off the writer's thread.
        let _ = self.grpc.flush_blocking(CLOSE_WAIT);
        std::thread::spawn(move || drop(self));
    }

    fn forward(&mut self, msg: LogMsg) {
        let control = is_control(&msg) && self.controls.len() < KEPT_STATIC;
        if control {
            self.controls.push(msg.clone());
        }
        if !self.connected() {
            if !control {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
            return;
        }
        if !self.primed {
            // A new viewer: the store info and the blueprint first (this one among them).
            for c in &self.controls {
                self.grpc.send(c.clone());
            }
            self.primed = true;
            if control {
                return;
            }
        }
        self.grpc.send(msg);
    }

    /// Whether a viewer is connected now; a client that gave up is replaced, at most once
    /// per [`RECONNECT_EVERY`], and dropped on a thread of its own.
    fn connected(&mut self) -> bool {
        match self.grpc.status() {
            GrpcSinkConnectionState::Connected => true,
            GrpcSinkConnectionState::Connecting { .. } => false,
            GrpcSinkConnectionState::Disconnected(_) => {
                self.primed = false;
                if self.since.elapsed() >= RECONNECT_EVERY {
                    let old = std::mem::replace(&mut self.grpc, GrpcSink::new(self.uri.clone()));
                    self.since = Instant::now();
                    std::thread::spawn(move || drop(old));
                }
                false
            }
        }
    }
}

impl LogSink for LiveSink {
    fn send(&self, msg: LogMsg) {
        let Some(tx) = &self.tx else { return };
        // Control messages are few and come first, so a full queue means data backs up.
        if tx.try_send(Item::Msg(msg)).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        // The queue goes to the viewer if it takes it within the wait; a viewer that is
        // not there never holds up the file.
        let Some(tx) = &self.tx else { return Ok(()) };
        let deadline = Instant::now() + timeout.min(CLOSE_WAIT);
        let (done_tx, done_rx) = crossbeam_channel::bounded(1);
        let left = || deadline.saturating_duration_since(Instant::now());
        if tx.send_timeout(Item::Flush(done_tx), left()).is_ok() {
            let _ = done_rx.recv_timeout(left());
        }
        Ok(())
    }
}

impl Drop for LiveSink {
    fn drop(&mut self) {
        // Hanging up ends the forwarding thread, which closes the client itself.
        self.tx = None;
    }
}

/// The port a spawned viewer listens on for SDKs (Rerun's default).
pub const VIEWER_PORT: u16 = 9876;

/// Why no viewer could be started.
#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    /// No `rerun` on PATH.
    #[error(
        "no Rerun viewer (`rerun`) on PATH; install the pinned version with `pip install rerun-sdk=={pin}` or `cargo install rerun-cli@{pin} --locked`",
        pin = crate::rerun_view::RERUN_PIN
    )]
    NotFound,
    /// It was found but did not start.
    #[error("cannot start the Rerun viewer: {0}")]
    Spawn(String),
}

/// Starts the Rerun viewer on PATH, listening on [`VIEWER_PORT`] (or finds one already
/// there), and returns the address to stream to. A viewer of another minor version than
/// the SDK's is started anyway, with a warning, since it may not read the stream.
pub fn spawn_viewer() -> Result<String, ViewerError> {
    let opts = rerun::SpawnOptions {
        port: VIEWER_PORT,
        wait_for_bind: true,
        ..rerun::SpawnOptions::default()
    };
    let version = std::process::Command::new(opts.executable_path())
        .arg("--version")
        .output()
        .map_err(|_| ViewerError::NotFound)?;
    let version = String::from_utf8_lossy(&version.stdout).to_string();
    let pin = format!(" {}.", crate::rerun_view::RERUN_VERSION);
    if !version.contains(&pin) {
        eprintln!(
            "reflex: warning: the viewer on PATH is {:?}; recordings are written for Rerun {}",
            version.trim(),
            crate::rerun_view::RERUN_PIN
        );
    }
    rerun::spawn(&opts).map_err(|e| match e {
        rerun::SpawnError::ExecutableNotFoundInPath { .. }
        | rerun::SpawnError::ExecutableNotFound { .. } => ViewerError::NotFound,
        other => ViewerError::Spawn(other.to_string()),
    })?;
    Ok(format!("rerun+http://127.0.0.1:{VIEWER_PORT}/proxy"))
}
