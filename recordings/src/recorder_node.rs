//! The `recorder` role: subscribes to every topic and writes `recording.mcap` and
//! `recording.rrd` into the run directory.
//!
//! The control loop never waits on the recorder, nor pays for it:
//! - it records every topic whatever its type, from the type's description; its
//!   subscribers have no event listeners ([`RawSubscriber`], polled), so no
//!   publisher sends it a wake-up; a timer at [`POLL_HZ`] ([`BUSY_POLL_HZ`] while samples
//!   pour in) drains them instead, and their [`RECORDER_BUFFER`]-deep queues hold far more
//!   than one poll period of samples;
//! - the main thread only drains and encodes to CDR; a writer thread, fed through a
//!   crossbeam channel, owns the file, so a slow disk grows the channel, not the loop's
//!   latency. In realtime the channel is unbounded; in lockstep, past
//!   [`LOCKSTEP_WRITER_BACKLOG`] messages the recorder stops draining until the writer
//!   catches up, and the loop waits (below);
//! - in lockstep it runs under `SCHED_IDLE` while it keeps up, so on a core it shares
//!   with loop nodes a waking node takes the core back at once
//!   ([`crate::recorder_priority`]);
//! - after each poll it publishes how far it got (`recorder/progress`). A realtime loop
//!   ignores it; a lockstep loop, which runs as fast as the CPU lets it, waits while it
//!   is more than half a queue ahead, so a loaded machine slows a training run rather
//!   than costing its recording samples ([`reflex_runtime::recorder_pacing`]).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Deserialize;

use reflex_runtime::clock::ClockMode;
use reflex_runtime::graph::GraphTopic;
use reflex_runtime::message::{MessageType, cdr};
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::PortSet;
use reflex_runtime::raw_topic::{RawSubscriber, read_header};
use reflex_runtime::role::{Cx, LoopRole, Params, Role, RoleError, RoleKind, Setup};
use reflex_runtime::samples::{RecorderProgress, SampleHeader};
use reflex_runtime::topic::{RECORDER_BUFFER, TopicPublisher};
use reflex_runtime::topics::RECORDER_PROGRESS;

use crate::mcap_file::{McapCompression, McapError, McapRecording};
use crate::recorder_priority::RecorderPriority;
use crate::rerun_view::RerunView;
use crate::ros::Decoded;
use crate::world_view::{DerivedChannel, NoView, WorldView};

/// How often the recorder drains its subscribers while little arrives (a realtime loop).
/// At 1 kHz a 2 ms period leaves 2 samples per topic queued, against [`RECORDER_BUFFER`].
pub const POLL_HZ: f64 = 500.0;

/// How often it drains them while samples pour in (a lockstep loop, [`BUSY_DRAIN`] or
/// more at the last drain). Every sample the recorder has not read yet holds a chunk of
/// its publisher's memory: drained every 2 ms at 30 k ticks/s, the chunks in flight no
/// longer fit the publishers' cache, and the one-core loop ran at half its speed
/// (`reflex bench loop`); drained every 0.2 ms, the recorder costs the loop nothing
/// measurable.
pub const BUSY_POLL_HZ: f64 = 5000.0;

/// Samples one drain must take for the next to come at [`BUSY_POLL_HZ`].
pub const BUSY_DRAIN: u64 = 32;

/// In lockstep, the most messages waiting for the writer thread before the recorder stops
/// draining its queues. The loop can always wait for the disk: the queues fill, the
/// recorder's progress stalls and the clock holds ([`reflex_runtime::recorder_pacing`]),
/// so the backlog stays bounded in memory and a run cannot end with most of its
/// recording still unwritten (a disk that fills while closing, after the run was called
/// a success). About 0.1 s of writing; twice the backlog at which the recorder leaves
/// `SCHED_IDLE` ([`crate::recorder_priority::CATCH_UP_BACKLOG`]), so it catches up first.
pub const LOCKSTEP_WRITER_BACKLOG: usize = 2 * crate::recorder_priority::CATCH_UP_BACKLOG;

/// The file name of the MCAP recording in a run directory.
pub const MCAP_FILE: &str = "recording.mcap";

/// The file name of the Rerun recording in a run directory.
pub const RRD_FILE: &str = "recording.rrd";

/// Why the writer thread stopped.
#[derive(Debug, thiserror::Error)]
enum WriteError {
    #[error(transparent)]
    Mcap(#[from] McapError),
    #[error(transparent)]
    Rerun(#[from] crate::rerun_view::RerunError),
}

/// Recorder parameters.
#[derive(Debug, Clone, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderConfig {
    /// Also stream the Rerun view live to a viewer's gRPC proxy at this address,
    /// `rerun+http://HOST:9876/proxy` (what `reflex launch --viewer` and `--rerun-connect`
    /// set). A slow or absent viewer loses live messages, never the file's or a tick.
    pub live: Option<String>,
    /// The Rerun view (file and live) shows every this many ticks of a per-tick stream:
    /// every tick at 1, every 10th at 10. Sparse topics (one sample per trial), events
    /// (trials, safety events, e-stops, lifecycle) and lossless topics keep every sample.
    /// The `.rrd` says so (`recording/about`); `recording.mcap` always has every sample.
    /// The Rerun side is about a third of the recorder's CPU: above 1 a recorder keeps
    /// up with a faster lockstep loop.
    pub rrd_every: u64,
    /// How `recording.mcap`'s chunks are compressed: `zstd` (level 1, the default: the
    /// smaller file) or `lz4` (25–50 % less of the writer thread's CPU per small message,
    /// a file up to 1.5× the size on a trailer run's states; slower than zstd on large
    /// images: `reflex bench recorder`). Every MCAP reader reads both. The lockstep loop did not get faster
    /// with `lz4` (`reflex bench loop`): the writer thread is not what it waits for.
    pub mcap_compression: McapCompression,
    /// A drill: read nothing for this many milliseconds after the start, as a recorder
    /// starved of CPU would. The run must still record every sample (the lockstep clock
    /// waits for the recorder at the end). 0, the default, for real runs.
    pub drill_read_delay_ms: u64,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            live: None,
            rrd_every: 1,
            mcap_compression: McapCompression::default(),
            drill_read_delay_ms: 0,
        }
    }
}

impl Params for RecorderConfig {
    fn validate(&self) -> Result<(), String> {
        if self.rrd_every == 0 {
            return Err("rrd_every is 0; it is a number of ticks, at least 1".into());
        }
        match &self.live {
            Some(url) => crate::live_sink::check_url(url)
                .map(|_| ())
                .map_err(|e| e.to_string()),
            None => Ok(()),
        }
    }
}

/// One drain's messages on their way to the writer thread, their CDR end to end in one
/// buffer: a drain of thousands of samples costs a few allocations and one channel send,
/// where a message each cost two allocations and a send (with their frees in the writer,
/// about a sixth of the recorder's CPU in a lockstep run).
#[derive(Default)]
struct Batch {
    cdr: Vec<u8>,
    messages: Vec<Encoded>,
}

/// One message of a [`Batch`].
struct Encoded {
    channel: u16,
    sequence: u64,
    log_time: u64,
    /// Where its CDR ends in the batch's buffer; it starts where the previous one ends.
    cdr_end: usize,
    /// For the Rerun view; `None` for a standard-type copy of a sample.
    sample: Option<Decoded>,
}

impl Batch {
    /// Adds a message whose CDR `encode` appends to the buffer.
    fn push(
        &mut self,
        header: &SampleHeader,
        channel: u16,
        sample: Option<Decoded>,
        encode: impl FnOnce(&mut Vec<u8>) -> Result<(), cdr::CdrError>,
    ) -> Result<(), cdr::CdrError> {
        encode(&mut self.cdr)?;
        self.messages.push(Encoded {
            channel,
            sequence: header.sequence,
            log_time: header.timestamp_ns,
            cdr_end: self.cdr.len(),
            sample,
        });
        Ok(())
    }

    /// Each message with its CDR.
    fn messages(&self) -> impl Iterator<Item = (&Encoded, &[u8])> {
        let starts = core::iter::once(0).chain(self.messages.iter().map(|m| m.cdr_end));
        self.messages
            .iter()
            .zip(starts)
            .map(|(m, start)| (m, &self.cdr[start..m.cdr_end]))
    }
}

/// The writer thread's queue, and how many messages (not batches) are in it.
struct WriterQueue {
    tx: crossbeam_channel::Sender<Batch>,
    queued: Arc<AtomicUsize>,
}

impl WriterQueue {
    /// Queues `batch` if it holds anything.
    fn send(&self, batch: Batch) {
        let n = batch.messages.len();
        if n == 0 {
            return;
        }
        self.queued.fetch_add(n, Ordering::Relaxed);
        // The writer only goes away on error; that error is reported there.
        if self.tx.send(batch).is_err() {
            self.queued.fetch_sub(n, Ordering::Relaxed);
        }
    }

    /// Messages queued and not written yet.
    fn len(&self) -> usize {
        self.queued.load(Ordering::Relaxed)
    }
}

/// A subscribed topic, whatever its sample type: encoded from its description.
struct RecordedTopic {
    subscriber: RawSubscriber,
    ty: Arc<MessageType>,
    /// The topic's name, shared by its samples in the Rerun view.
    name: Arc<str>,
    channel: u16,
    /// The standard-type copies of each sample, with their MCAP channels.
    derived: Vec<(DerivedChannel, u16)>,
    /// Which samples the Rerun view shows.
    view: ViewDecimation,
}

/// The Rerun view's share of one topic ([`RecorderConfig::rrd_every`]): a sample in the
/// same tick as the topic's previous one or the next (a per-tick stream) is shown only in
/// the tick of the last one shown or `every` or more ticks after it; any other (a sparse
/// topic's: one per trial, an intervention) always is. A tick is shown whole, so with
/// `every` = 1 every sample is.
struct ViewDecimation {
    every: u64,
    /// The tick of the last sample shown.
    shown: core::cell::Cell<Option<u64>>,
    /// The tick of the last sample seen.
    seen: core::cell::Cell<Option<u64>>,
    /// Samples left out of the view.
    skipped: core::cell::Cell<u64>,
}

impl ViewDecimation {
    fn new(every: u64) -> Self {
        Self {
            every,
            shown: Default::default(),
            seen: Default::default(),
            skipped: Default::default(),
        }
    }

    /// Whether the sample of `tick` is shown; counts it if not.
    fn shows(&self, tick: u64) -> bool {
        // The same tick again (two publishers, a hot-swap's shadow) streams too; an earlier
        // one (a replay into a running graph) starts over.
        let streaming = self
            .seen
            .replace(Some(tick))
            .is_some_and(|s| tick == s || tick == s + 1);
        let show = !streaming
            || self
                .shown
                .get()
                .is_none_or(|l| tick == l || tick.saturating_sub(l) >= self.every);
        if show {
            self.shown.set(Some(tick));
        } else {
            self.skipped.set(self.skipped.get() + 1);
        }
        show
    }
}

type BoxError = Box<dyn std::error::Error + Send + Sync>;

impl RecordedTopic {
    fn open(
        setup: &Setup,
        mcap: &mut McapRecording,
        topic: &GraphTopic,
        derived_channels: fn(&str, &MessageType) -> &'static [DerivedChannel],
        rrd_every: u64,
    ) -> Result<Self, BoxError> {
        let ty = &topic.message;
        let subscriber = RawSubscriber::open_described(
            setup.ipc(),
            setup.domain(),
            &topic.spec,
            ty,
            RECORDER_BUFFER,
            true,
        )?;
        let channel = crate::ros::add_channel(mcap, &topic.name, ty)?;
        let mut derived = Vec::new();
        for d in derived_channels(&topic.name, ty) {
            let ch = mcap.add_topic(
                &format!("/{}", d.topic),
                d.schema_name,
                d.definition,
                &BTreeMap::new(),
            )?;
            derived.push((*d, ch));
        }
        Ok(Self {
            subscriber,
            ty: Arc::new(ty.clone()),
            name: Arc::from(topic.name.as_str()),
            channel,
            derived,
            // Events and lossless topics in full, whatever the decimation.
            view: ViewDecimation::new(
                if topic.spec.lossless || crate::rerun_view::shown_in_full(ty) {
                    1
                } else {
                    rrd_every
                },
            ),
        })
    }

    /// Drains pending samples into `batch`; returns how many, and the newest tick among
    /// them.
    fn drain(&self, batch: &mut Batch) -> Result<(usize, u64), BoxError> {
        let mut failure: Option<cdr::CdrError> = None;
        let mut newest = 0;
        let n = self.subscriber.drain(|bytes| {
            let h = read_header(bytes).unwrap_or_default();
            newest = newest.max(h.tick);
            let decoded = self
                .view
                .shows(h.tick)
                .then(|| Decoded::new(self.name.clone(), self.ty.clone(), bytes.to_vec()));
            let mut pushed = batch.push(&h, self.channel, decoded, |out| {
                cdr::encode_into(&self.ty, bytes, out)
            });
            for (d, channel) in &self.derived {
                pushed = pushed.and_then(|()| {
                    batch.push(&h, *channel, None, |out| {
                        out.extend_from_slice(&(d.encode)(bytes)?);
                        Ok(())
                    })
                });
            }
            if let Err(e) = pushed {
                failure = Some(e);
            }
        })?;
        match failure {
            Some(e) => Err(e.into()),
            None => Ok((n, newest)),
        }
    }

    fn record_stats(&self, cx: &mut Cx) {
        cx.received(self.subscriber.topic(), self.subscriber.counters());
    }

    /// Samples of this topic the Rerun view left out.
    fn view_skipped(&self) -> u64 {
        self.view.skipped.get()
    }
}

/// The code revision the recording was made with (from the build).
const GIT_REVISION: &str = match option_env!("REFLEX_GIT_REVISION") {
    Some(r) => r,
    None => "unknown",
};

/// The recorder node, with world view `V` ([`NoView`]: the generic recording).
pub struct Recorder<V = NoView> {
    recorded: Vec<RecordedTopic>,
    tx: Option<WriterQueue>,
    /// The last drain's CDR bytes and messages.
    last_batch: (usize, usize),
    writer: Option<JoinHandle<Result<u64, WriteError>>>,
    next_poll: Instant,
    /// How far it has got, for a lockstep clock that must not outrun it.
    progress: TopicPublisher<RecorderProgress>,
    drained: u64,
    /// Lockstep: the writer's backlog is bounded ([`LOCKSTEP_WRITER_BACKLOG`]).
    lockstep: bool,
    priority: RecorderPriority,
    /// Messages a live viewer did not keep up with (`live` set).
    live_dropped: Option<Arc<AtomicU64>>,
    _view: core::marker::PhantomData<V>,
}

impl<V> core::fmt::Debug for Recorder<V> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Recorder")
            .field("topics", &self.recorded.len())
            .finish()
    }
}

/// The MCAP file with the graph attached and the run's parameters as metadata.
fn open_mcap(setup: &Setup, config: &RecorderConfig) -> Result<McapRecording, McapError> {
    let graph = setup.graph();
    let compression = config.mcap_compression.into();
    let mut mcap = McapRecording::create_with(&setup.run_dir().join(MCAP_FILE), compression)?;
    mcap.attach("graph.toml", "application/toml", graph.to_toml().as_bytes())?;
    let mut run_params = BTreeMap::new();
    for (k, v) in [
        ("graph", graph.name().to_string()),
        ("domain", setup.domain().to_string()),
        ("mode", graph.mode().as_str().to_string()),
        ("rate_hz", graph.rate_hz().to_string()),
        ("seed", graph.seed().to_string()),
        ("git_revision", GIT_REVISION.to_string()),
        ("reflex_version", env!("CARGO_PKG_VERSION").to_string()),
        // What the .rrd beside it shows: every sample at 1 (this file always has all).
        ("rrd_every", config.rrd_every.to_string()),
    ] {
        run_params.insert(k.to_string(), v);
    }
    mcap.metadata("run", run_params)?;
    Ok(mcap)
}

/// The writer thread: owns both files, so a slow disk grows the channel, not the loop's
/// latency. However writing ends, both files are closed: after a failure (a full disk)
/// the MCAP keeps everything written before it, indexed.
fn spawn_writer<V: WorldView>(
    mut mcap: McapRecording,
    mut rerun: RerunView<V>,
    rx: crossbeam_channel::Receiver<Batch>,
    queued: Arc<AtomicUsize>,
) -> std::io::Result<JoinHandle<Result<u64, WriteError>>> {
    std::thread::Builder::new()
        .name("recording-writer".into())
        .spawn(move || -> Result<u64, WriteError> {
            let wrote = write_until_done(&mut mcap, &mut rerun, &rx, &queued);
            // Nothing more is written: drop what is queued, and with the receiver gone
            // the recorder sees the writer stopped.
            drop(rx);
            queued.store(0, Ordering::Relaxed);
            // The MCAP first: it is the complete record, and closing the .rrd can wait
            // on the Rerun SDK's threads.
            let mcap_closed = mcap.finish();
            let rerun_closed = rerun.finish();
            wrote?;
            rerun_closed?;
            Ok(mcap_closed?)
        })
}

/// Writes what arrives until the recorder hangs up, or a write fails.
fn write_until_done<V: WorldView>(
    mcap: &mut McapRecording,
    rerun: &mut RerunView<V>,
    rx: &crossbeam_channel::Receiver<Batch>,
    queued: &AtomicUsize,
) -> Result<(), WriteError> {
    loop {
        match rx.recv_timeout(crate::mcap_file::FLUSH_INTERVAL) {
            Ok(batch) => {
                for (m, cdr) in batch.messages() {
                    mcap.write(m.channel, m.sequence, m.log_time, cdr)?;
                    if let Some(sample) = &m.sample {
                        rerun.log(sample)?;
                    }
                }
                queued.fetch_sub(batch.messages.len(), Ordering::Relaxed);
            }
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => return Ok(()),
        }
        mcap.flush_if_due()?;
    }
}

impl<V: WorldView> Role for Recorder<V> {
    const NAME: &'static str = "recorder";
    const SUMMARY: &'static str =
        "records every topic to recording.mcap and recording.rrd in the run directory";
    type Params = RecorderConfig;
    // It opens every topic itself, whatever its type.
    type Ports = ();

    fn ports(_: &mut PortSet) -> Result<(), NodeError> {
        Ok(())
    }

    fn new(config: RecorderConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        // Keep the encoder, the writer and the Rerun SDK's threads (all started below, so
        // they inherit this) off the control loop's CPUs.
        if setup.node().cpu.is_none() {
            if let Some(free) = reflex_runtime::node::cpus_left_free(setup.graph()) {
                reflex_runtime::node::pin_to_cpus(&free)
                    .map_err(|e| format!("cannot keep to CPUs {free:?}: {e}"))?;
            }
        }
        let mut mcap = open_mcap(setup, &config)?;
        // The graph's topics, whatever their types (a user's included): the launcher's
        // table, checked before anything started.
        let recorded: Vec<RecordedTopic> = setup
            .graph()
            .topics()
            .iter()
            .map(|topic| {
                RecordedTopic::open(
                    setup,
                    &mut mcap,
                    topic,
                    V::derived_channels,
                    config.rrd_every,
                )
            })
            .collect::<Result<_, _>>()?;
        let graph = setup.graph();
        let rerun = RerunView::create(
            &setup.run_dir().join(RRD_FILE),
            graph.name(),
            V::for_graph(graph),
            config.live.as_deref(),
            config.rrd_every,
        )?;
        let live_dropped = rerun.live_dropped();
        let (tx, rx) = crossbeam_channel::unbounded::<Batch>();
        let queued = Arc::new(AtomicUsize::new(0));
        let writer = spawn_writer(mcap, rerun, rx, queued.clone())?;
        Ok(Self {
            live_dropped,
            recorded,
            tx: Some(WriterQueue { tx, queued }),
            last_batch: (0, 0),
            writer: Some(writer),
            // Once every thread is started: the priority is set for each.
            priority: RecorderPriority::start(graph.mode()),
            next_poll: Instant::now() + Duration::from_millis(config.drill_read_delay_ms),
            progress: setup.publisher(&RECORDER_PROGRESS)?,
            drained: 0,
            lockstep: graph.mode() == ClockMode::Lockstep,
            _view: core::marker::PhantomData,
        })
    }
}

impl<V> Recorder<V> {
    /// In lockstep, whether the writer is [`LOCKSTEP_WRITER_BACKLOG`] messages behind.
    fn writer_too_far_behind(&self) -> bool {
        self.lockstep
            && self
                .tx
                .as_ref()
                .is_some_and(|tx| tx.len() >= LOCKSTEP_WRITER_BACKLOG)
    }

    /// Drains every queue, then says how far it got; returns how many samples it took.
    /// While `bounded` and the writer is more than [`LOCKSTEP_WRITER_BACKLOG`] behind in
    /// lockstep, it takes none.
    fn drain_all(&mut self, bounded: bool) -> Result<u64, RoleError> {
        let Some(tx) = &self.tx else { return Ok(0) };
        if bounded && self.writer_too_far_behind() {
            self.priority.after_drain(0, tx.len());
            return Ok(0);
        }
        let (mut drained, mut newest, mut fullest) = (0, 0, 0);
        // Sized as the last one was: a busy drain's buffers are not grown in steps.
        let mut batch = Batch {
            cdr: Vec::with_capacity(self.last_batch.0),
            messages: Vec::with_capacity(self.last_batch.1),
        };
        let mut failed = None;
        for r in &self.recorded {
            match r.drain(&mut batch) {
                Ok((n, tick)) => {
                    drained += n as u64;
                    newest = newest.max(tick);
                    fullest = fullest.max(n);
                }
                Err(e) => {
                    failed = Some(e);
                    break;
                }
            }
        }
        self.last_batch = (batch.cdr.len(), batch.messages.len());
        // What was drained before a failure is still written.
        tx.send(batch);
        if let Some(e) = failed {
            return Err(e);
        }
        self.priority.after_drain(fullest, tx.len());
        if drained > 0 {
            self.drained += drained;
            let p = RecorderProgress {
                drained: self.drained,
                ..Default::default()
            };
            self.progress.publish(newest, p)?;
        }
        Ok(drained)
    }
}

impl<V: WorldView> LoopRole for Recorder<V> {
    const KIND: RoleKind = RoleKind::Background;

    fn on_wake(&mut self, _: &mut (), _: &mut Cx) -> Result<(), RoleError> {
        let now = Instant::now();
        if now >= self.next_poll {
            let drained = self.drain_all(true)?;
            // Held back by the writer: look again soon, the loop is waiting.
            let hz = if drained >= BUSY_DRAIN || self.writer_too_far_behind() {
                BUSY_POLL_HZ
            } else {
                POLL_HZ
            };
            self.next_poll = now + Duration::from_secs_f64(1.0 / hz);
        }
        if self.writer.as_ref().is_none_or(|w| w.is_finished()) {
            self.tx = None;
            let why = match self.writer.take().map(JoinHandle::join) {
                Some(Ok(Err(e))) => e.to_string(),
                Some(Ok(Ok(_))) => "it ended early".to_string(),
                Some(Err(_)) | None => "it panicked".to_string(),
            };
            // Said at once: this node's exit ends the run, and the launcher repeats it
            // with the disk's free space (the log may be on the full disk).
            return Err(format!("recording stopped: {why}").into());
        }
        Ok(())
    }

    fn deadline(&self) -> Option<Instant> {
        Some(self.next_poll)
    }

    fn finish(&mut self, _: &mut (), cx: &mut Cx) -> Result<(), RoleError> {
        self.priority.finish();
        // Whatever arrived before the stop is still written.
        let drained = self.drain_all(false).map(|_| ());
        if let Some(queued) = self.tx.as_ref().map(|tx| tx.len()).filter(|n| *n > 10_000) {
            reflex_runtime::log_line!(
                "{}: finishing the recording: {queued} messages still to write",
                cx.name()
            );
        }
        self.tx = None;
        for r in &self.recorded {
            r.record_stats(cx);
        }
        if self.priority.catch_ups() > 0 {
            cx.counter("priority_catch_ups", self.priority.catch_ups());
        }
        let skipped: u64 = self.recorded.iter().map(RecordedTopic::view_skipped).sum();
        if skipped > 0 {
            cx.counter("rrd_skipped", skipped);
        }
        let written = match self.writer.take().map(JoinHandle::join) {
            Some(Ok(Ok(n))) => {
                cx.counter("mcap_messages", n);
                if let Some(dropped) = &self.live_dropped {
                    cx.counter("rerun_live_dropped", dropped.load(Ordering::Relaxed));
                }
                Ok(())
            }
            Some(Ok(Err(e))) => Err(RoleError::from(e)),
            Some(Err(_)) => Err("the recording writer thread panicked".into()),
            // It stopped earlier, and `on_wake` said why.
            None => Ok(()),
        };
        drained.and(written)
    }
}

#[cfg(test)]
mod tests {
    use super::ViewDecimation;

    fn shown(every: u64, ticks: impl IntoIterator<Item = u64>) -> Vec<u64> {
        let d = ViewDecimation::new(every);
        ticks.into_iter().filter(|&t| d.shows(t)).collect()
    }

    #[test]
    fn a_per_tick_stream_is_shown_every_nth_tick_and_a_sparse_one_in_full() {
        assert_eq!(shown(10, 0..25), [0, 10, 20]);
        assert_eq!(shown(1, 0..3), [0, 1, 2]);
        // Undecimated, several samples in one tick (graph/status at the end of a run) all are.
        assert_eq!(shown(1, [5, 5, 5, 6, 6]), [5, 5, 5, 6, 6]);
        // One sample per trial, trials a few ticks long: all of them.
        assert_eq!(shown(10, [3, 7, 12, 14]), [3, 7, 12, 14]);
        // A stream that stops and starts again shows its first sample after the gap.
        assert_eq!(shown(10, (0..5).chain(30..35)), [0, 30]);
        // Two samples a tick stream as one, and a shown tick is shown whole (a hot-swap's
        // shadow beside the active learner); a jump back starts over.
        assert_eq!(shown(10, [0, 0, 1, 1, 10, 10, 3, 4]), [0, 0, 10, 10, 3]);
    }
}
