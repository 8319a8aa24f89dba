//! The `recorder` role: subscribes to every topic and writes `recording.mcap` and
//! `recording.rrd` into the run directory.
//!
//! The control loop never waits on the recorder, nor pays for it:
//! - it records every topic whatever its type, from the type's description; its
//!   subscribers have no event listeners ([`RawSubscriber`], polled), so no
//!   publisher sends it a wake-up; a timer at [`POLL_HZ`] drains them instead, and their
//!   [`RECORDER_BUFFER`]-deep queues hold far more than one poll period of samples;
//! - the main thread only drains and encodes to CDR; a writer thread, fed through an
//!   unbounded crossbeam channel, owns the file, so a slow disk grows the channel, not the
//!   loop's latency.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use iceoryx2::prelude::*;
use serde::Deserialize;

use reflex_runtime::clock::TickTimer;
use reflex_runtime::message::{MessageType, cdr};
use reflex_runtime::node::{NodeContext, NodeStats, ipc_err, waitset};
use reflex_runtime::raw_topic::{RawSubscriber, read_header};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::topic::{RECORDER_BUFFER, TopicEntry};
use reflex_runtime::topics;

use crate::mcap_file::{McapError, McapRecording};
use crate::rerun_view::{RerunView, RigGeometry};
use crate::ros::Decoded;
use crate::standard::DerivedChannel;

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "recorder",
    summary: "records every topic to recording.mcap and recording.rrd in the run directory",
    publishes: &["graph/status"],
    // It opens every topic itself; none is required to have a publisher.
    subscribes: &[],
    clock: false,
    background: true,
    validate_params,
    run,
};

/// How often the recorder drains its subscribers. At 20 k ticks/s a 2 ms period leaves
/// about 40 samples per topic queued, against [`RECORDER_BUFFER`].
pub const POLL_HZ: f64 = 500.0;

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

/// The rig's drawing dimensions, from the graph's world node (defaults if it has none).
fn rig_geometry(ctx: &NodeContext) -> RigGeometry {
    let world = ctx
        .graph
        .nodes()
        .iter()
        .find(|n| n.role() == Some(reflex_sensors::TRAILER_SIM_ROLE.name))
        .and_then(|n| parse_params::<reflex_sensors::TrailerConfig>(&n.params()).ok())
        .unwrap_or_default();
    RigGeometry::from(&world)
}

/// The navigation scene, when the graph runs the navigation world.
fn nav_scene(ctx: &NodeContext) -> Option<crate::nav_view::NavScene> {
    let node = ctx
        .graph
        .nodes()
        .iter()
        .find(|n| n.role() == Some(reflex_sensors::NAV_SIM_ROLE.name))?;
    let config = parse_params::<reflex_sensors::NavConfig>(&node.params()).ok()?;
    crate::nav_view::NavScene::of(&config)
}

/// The TurtleBot3 scene, when the graph runs a TurtleBot3 world.
fn turtle_scene(ctx: &NodeContext) -> Option<crate::turtle_view::TurtleScene> {
    let node = ctx
        .graph
        .nodes()
        .iter()
        .find(|n| n.role() == Some(reflex_sensors::TURTLEBOT_SIM_ROLE.name))?;
    let config = parse_params::<reflex_sensors::TurtleConfig>(&node.params()).ok()?;
    crate::turtle_view::TurtleScene::of(&config)
}

/// Recorder parameters.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderConfig {}

fn validate_params(params: &toml::Table) -> Result<(), String> {
    parse_params::<RecorderConfig>(params).map(|_| ())
}

/// One encoded message on its way to the writer thread.
struct Encoded {
    channel: u16,
    sequence: u64,
    log_time: u64,
    cdr: Vec<u8>,
    /// For the Rerun view; `None` for a standard-type copy of a sample.
    sample: Option<Decoded>,
}

/// A subscribed topic, whatever its sample type: encoded from its description.
struct RecordedTopic {
    subscriber: RawSubscriber,
    ty: Arc<MessageType>,
    channel: u16,
    /// The standard-type copies of each sample, with their MCAP channels.
    derived: Vec<(DerivedChannel, u16)>,
}

type BoxError = Box<dyn std::error::Error + Send + Sync>;

impl RecordedTopic {
    fn open(
        ctx: &NodeContext,
        mcap: &mut McapRecording,
        entry: &TopicEntry,
    ) -> Result<Self, BoxError> {
        let subscriber = RawSubscriber::open(&ctx.ipc, &ctx.domain, entry, RECORDER_BUFFER, true)?;
        let ty = entry.message_type();
        let channel = crate::ros::add_channel(mcap, entry.spec.name, ty)?;
        let mut derived = Vec::new();
        for d in crate::standard::derived_channels(ty) {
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
            channel,
            derived,
        })
    }

    /// Drains pending samples into `out`; returns how many.
    fn drain(&self, out: &crossbeam_channel::Sender<Encoded>) -> Result<usize, BoxError> {
        let mut failure: Option<BoxError> = None;
        let n = self.subscriber.drain(|bytes| {
            let h = read_header(bytes).unwrap_or_default();
            let mut send = |channel: u16,
                            cdr: Result<Vec<u8>, cdr::CdrError>,
                            sample: Option<Decoded>| match cdr {
                // The writer only goes away on error; that error is reported there.
                Ok(cdr) => {
                    let _ = out.send(Encoded {
                        channel,
                        sequence: h.sequence,
                        log_time: h.timestamp_ns,
                        cdr,
                        sample,
                    });
                }
                Err(e) => failure = Some(e.into()),
            };
            let decoded = Decoded::new(self.subscriber.topic(), self.ty.clone(), bytes.to_vec());
            send(self.channel, cdr::encode(&self.ty, bytes), Some(decoded));
            for (d, channel) in &self.derived {
                send(*channel, (d.encode)(bytes), None);
            }
        })?;
        match failure {
            Some(e) => Err(e),
            None => Ok(n),
        }
    }

    fn record_stats(&self, stats: &mut NodeStats) {
        let c = self.subscriber.counters();
        stats.received.insert(
            self.subscriber.topic().to_string(),
            reflex_runtime::node::ReceivedStats {
                received: c.received,
                gaps: c.gaps,
            },
        );
    }
}

/// The code revision the recording was made with (from the build).
const GIT_REVISION: &str = match option_env!("REFLEX_GIT_REVISION") {
    Some(r) => r,
    None => "unknown",
};

fn run(mut ctx: NodeContext) -> RoleResult {
    let _config: RecorderConfig = ctx.params()?;
    // Keep the encoder, the writer and the Rerun SDK's threads (all started below, so they
    // inherit this) off the control loop's CPUs.
    if ctx.spec.cpu.is_none() {
        if let Some(free) = reflex_runtime::node::cpus_left_free(&ctx.graph) {
            reflex_runtime::node::pin_to_cpus(&free)
                .map_err(|e| format!("cannot keep to CPUs {free:?}: {e}"))?;
        }
    }
    let path: PathBuf = ctx.run_dir.join(MCAP_FILE);
    let mut mcap = McapRecording::create(&path)?;
    let graph_toml = ctx.graph.to_toml();
    mcap.attach("graph.toml", "application/toml", graph_toml.as_bytes())?;
    let mut run_params = BTreeMap::new();
    for (k, v) in [
        ("graph", ctx.graph.name().to_string()),
        ("domain", ctx.domain.clone()),
        ("mode", ctx.graph.mode().as_str().to_string()),
        ("rate_hz", ctx.graph.rate_hz().to_string()),
        ("seed", ctx.graph.seed().to_string()),
        ("git_revision", GIT_REVISION.to_string()),
        ("reflex_version", env!("CARGO_PKG_VERSION").to_string()),
    ] {
        run_params.insert(k.to_string(), v);
    }
    mcap.metadata("run", run_params)?;

    let recorded: Vec<RecordedTopic> = topics::ALL
        .iter()
        .map(|entry| RecordedTopic::open(&ctx, &mut mcap, entry))
        .collect::<Result<_, _>>()?;

    let mut rerun = RerunView::create_for(
        &ctx.run_dir.join(RRD_FILE),
        ctx.graph.name(),
        rig_geometry(&ctx),
        nav_scene(&ctx),
        turtle_scene(&ctx),
    )?;
    let (tx, rx) = crossbeam_channel::unbounded::<Encoded>();
    let writer = std::thread::Builder::new()
        .name("recording-writer".into())
        .spawn(move || -> Result<u64, WriteError> {
            loop {
                match rx.recv_timeout(crate::mcap_file::FLUSH_INTERVAL) {
                    Ok(m) => {
                        mcap.write(m.channel, m.sequence, m.log_time, &m.cdr)?;
                        if let Some(sample) = &m.sample {
                            rerun.log(sample)?;
                        }
                    }
                    Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
                    Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
                }
                mcap.flush_if_due()?;
            }
            rerun.finish()?;
            Ok(mcap.finish()?)
        })?;
    ctx.report_ready()?;

    let timer = TickTimer::new(POLL_HZ)?;
    let ws = waitset()?;
    let guard = ws.attach_notification(&timer).map_err(ipc_err)?;
    let mut error: Option<Box<dyn std::error::Error + Send + Sync>> = None;
    loop {
        for r in &recorded {
            if let Err(e) = r.drain(&tx) {
                error = Some(e);
            }
        }
        if error.is_some() || writer.is_finished() {
            break;
        }
        match ws.wait_and_process_once(|_| CallbackProgression::Continue) {
            Ok(r) if ctx.stop_requested(&r) => break,
            Ok(_) => {
                timer.expirations()?;
            }
            Err(e) => {
                error = Some(ipc_err(e).into());
                break;
            }
        }
    }
    // Whatever arrived before the stop is still written.
    for r in &recorded {
        let _ = r.drain(&tx);
    }
    drop(guard);
    drop(tx);
    let written = match writer.join() {
        Ok(Ok(n)) => n,
        Ok(Err(e)) => {
            error.get_or_insert(e.into());
            0
        }
        Err(_) => {
            error.get_or_insert("the recording writer thread panicked".into());
            0
        }
    };
    for r in &recorded {
        r.record_stats(&mut ctx.stats);
    }
    ctx.stats.counters.insert("mcap_messages".into(), written);
    ctx.write_stats()?;
    error.map_or(Ok(()), Err)
}
