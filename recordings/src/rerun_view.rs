//! The Rerun side of a recording: `recording.rrd`, with pictures a person wants to look
//! at, not just numbers.
//!
//! Timelines: `tick` (the control tick) and `sample_time` (seconds since the first sample).
//! Entities every recording has:
//! - `/<topic>/<field>`: every scalar field of every stream, as plots ([`crate::plots`]);
//! - `trials/*`: each trial's outcome, the running success rate, and a log line per trial;
//! - `supervisor/interventions`: every `safety/events` intervention (rule, tick, whether
//!   there was a command) as a warning text entry, and e-stop changes; the commands
//!   themselves are plotted under their topics;
//! - `graph/events`: lifecycle messages.
//!
//! The world's own drawing and the layout come from its [`WorldView`] (the trailer rig,
//! the navigation arena, the TurtleBot3's scan), in the world's crate.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicU64;

use reflex_runtime::samples::{
    EStop, EStopCommand, GraphControl, NodeStatus, SafetyEvent, SafetyRule, SampleHeader,
    TrialOutcome, TrialResult,
};

use crate::layout::Layout;
use crate::live_sink::LiveSink;
use crate::plots::StreamPlots;
use crate::ros::Decoded;
use crate::world_view::{ViewOut, WorldView};

/// The Rerun SDK version the files are written with; the viewer of the same minor version
/// opens them.
pub const RERUN_VERSION: &str = "0.36";

/// The SDK release the workspace pins (Cargo.lock), for install lines.
pub const RERUN_PIN: &str = "0.36.3";

/// The entity that says what the recording holds (every sample, or which).
pub const ABOUT_ENTITY: &str = "recording/about";

/// The longest closing the `.rrd` may take: the SDK's own flush has no bound, and a
/// recorder that never exits would hold the launcher until it is killed, its MCAP
/// unclosed. Closing holds at most the SDK's batch, seconds of writing on a slow disk.
pub const CLOSE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(30);

/// The text of [`ABOUT_ENTITY`] for a view of every `every`-th tick of each topic.
pub fn about(every: u64) -> String {
    if every <= 1 {
        "This view shows every sample of every topic, as does recording.mcap.".into()
    } else {
        format!(
            "Decimated (recorder parameter rrd_every = {every}): per-tick streams are \
             shown once every {every} ticks; sparse topics (one sample per trial), events \
             (trials, safety events, e-stops, lifecycle) and lossless topics in full. \
             recording.mcap, beside this file, holds every sample."
        )
    }
}

/// Whether the view shows every sample of a topic of type `ty` whatever the decimation:
/// the types it logs as events (trials, lifecycle, safety events, e-stops, the launcher's
/// commands). Keep it in step with [`RerunView::log`]'s dispatch.
pub fn shown_in_full(ty: &reflex_runtime::message::MessageType) -> bool {
    use reflex_runtime::message::Described;
    [
        TrialResult::message_type(),
        NodeStatus::message_type(),
        SafetyEvent::message_type(),
        EStop::message_type(),
        GraphControl::message_type(),
    ]
    .iter()
    .any(|t| t.type_name == ty.type_name)
}

/// Sets `rec`'s time to `h`'s: its tick, and its `sample_time` from the recording's first
/// sample (the plots' own clock, so rows and plots share one timeline).
pub(crate) fn set_sample_time(
    rec: &rerun::RecordingStream,
    plots: &mut StreamPlots,
    h: &SampleHeader,
) {
    rec.set_time_sequence("tick", h.tick as i64);
    rec.set_duration_secs("sample_time", plots.sample_time(h.timestamp_ns));
}

/// Why the `.rrd` file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("recording {path}: {reason}")]
pub struct RerunError {
    /// The file.
    pub path: String,
    /// What failed.
    pub reason: String,
}

/// An `.rrd` file being written, and optionally the same stream sent to a live viewer.
pub struct RerunView<V> {
    rec: rerun::RecordingStream,
    live_dropped: Option<Arc<AtomicU64>>,
    path: String,
    world: Option<V>,
    plots: StreamPlots,
}

impl<V> core::fmt::Debug for RerunView<V> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RerunView")
            .field("path", &self.path)
            .finish()
    }
}

impl<V: WorldView> RerunView<V> {
    /// Creates `path` for application `app` (the graph name), with the world's drawing
    /// and layout if there is one.
    pub fn create(
        path: &Path,
        app: &str,
        world: Option<V>,
        live: Option<&str>,
        every: u64,
    ) -> Result<Self, RerunError> {
        let err = |reason: String| RerunError {
            path: path.display().to_string(),
            reason,
        };
        let app_id = rerun::ApplicationId::try_from(format!("reflex-{app}"))
            .map_err(|e| err(format!("application id: {e}")))?;
        let layout = world.as_ref().map_or_else(Layout::auto, V::blueprint);
        // Without the RRD footer: to write it, the SDK keeps an entry per chunk and
        // component in memory until the file closes, and a long recording grows the
        // recorder without bound (30.7 -> 135.8 MiB over `reflex bench soak`'s 30 min at
        // 1 kHz). The file is a valid stream the viewer opens; `rerun rrd optimize` writes
        // one with a manifest, for faster random access, afterwards.
        let sink = rerun::sink::FileSink::with_options(
            path,
            rerun::sink::FileSinkOptions {
                write_footer: false,
            },
        )
        .map_err(|e| err(e.to_string()))?;
        let rec = rerun::RecordingStreamBuilder::new(app_id.clone())
            .buffered()
            .map_err(|e| err(e.to_string()))?;
        // The blueprint sent to the buffer goes to the file first, and to a live viewer.
        let mut live_dropped = None;
        match live {
            None => rec.set_sink(Box::new(sink)),
            Some(url) => {
                let live = LiveSink::connect(url).map_err(|e| err(e.to_string()))?;
                live_dropped = Some(live.dropped_counter());
                rec.set_sink(Box::new(rerun::sink::MultiSink::new(vec![
                    Box::new(sink),
                    Box::new(live),
                ])));
            }
        }
        layout
            .send(&rec, &app_id)
            .map_err(|e| err(format!("blueprint: {e}")))?;
        rec.log_static(ABOUT_ENTITY, &rerun::TextDocument::new(about(every)))
            .map_err(|e| err(format!("{ABOUT_ENTITY}: {e}")))?;
        Ok(Self {
            rec,
            live_dropped,
            path: path.display().to_string(),
            world,
            plots: StreamPlots::default(),
        })
    }

    fn err(&self, e: impl std::fmt::Display) -> RerunError {
        RerunError {
            path: self.path.clone(),
            reason: e.to_string(),
        }
    }

    /// The recording, its time set to `h`'s, for an event's row.
    fn timed(&mut self, h: &SampleHeader) -> &rerun::RecordingStream {
        set_sample_time(&self.rec, &mut self.plots, h);
        &self.rec
    }

    /// A number under `entity` at `h`'s tick, sent in columns with the plots.
    fn scalar(&mut self, entity: &str, h: &SampleHeader, value: f64) -> Result<(), RerunError> {
        self.plots
            .scalar(&self.rec, entity, h, value)
            .map_err(|e| RerunError {
                path: self.path.clone(),
                reason: e.to_string(),
            })
    }

    /// Logs one recorded sample.
    pub fn log(&mut self, d: &Decoded) -> Result<(), RerunError> {
        let h = d.header();
        if let Some(w) = self.world.as_mut() {
            let mut out = ViewOut::new(&self.rec, &mut self.plots, h);
            w.log(&mut out, d).map_err(|e| RerunError {
                path: self.path.clone(),
                reason: e.to_string(),
            })?;
        }
        if let Some(t) = d.get::<TrialResult>() {
            self.log_trial(&t)?
        } else if let Some(n) = d.get::<NodeStatus>() {
            self.timed(&h)
                .log(
                    "graph/events",
                    &rerun::TextLog::new(format!(
                        "node {} reports state {} after {} ticks",
                        n.node_index, n.state, n.ticks_processed
                    )),
                )
                .map_err(|e| self.err(e))?
        } else if let Some(e) = d.get::<SafetyEvent>() {
            self.log_safety_event(&e)?
        } else if let Some(e) = d.get::<EStop>() {
            self.log_estop(&e)?
        } else if let Some(c) = d.get::<GraphControl>() {
            self.timed(&h)
                .log(
                    "graph/events",
                    &rerun::TextLog::new(format!("launcher command {}", c.command)),
                )
                .map_err(|e| self.err(e))?
        }
        self.plots.add(&self.rec, d).map_err(|e| self.err(e))?;
        Ok(())
    }

    fn log_trial(&mut self, t: &TrialResult) -> Result<(), RerunError> {
        let outcome = TrialOutcome::from_code(t.outcome).unwrap_or(TrialOutcome::Failure);
        let success = outcome == TrialOutcome::Success;
        self.scalar("trials/outcome", &t.header, if success { 1.0 } else { 0.0 })?;
        self.scalar(
            "trials/success_rate",
            &t.header,
            t.successes as f64 / t.trial.max(1) as f64,
        )?;
        let level = if success {
            rerun::TextLogLevel::INFO
        } else {
            rerun::TextLogLevel::WARN
        };
        self.timed(&t.header)
            .log(
                "trials/log",
                &rerun::TextLog::new(format!(
                    "trial {}: {} after {} ticks ({} successes so far)",
                    t.trial,
                    outcome.as_str(),
                    t.ticks,
                    t.successes
                ))
                .with_level(level),
            )
            .map_err(|e| self.err(e))
    }

    fn log_safety_event(&mut self, e: &SafetyEvent) -> Result<(), RerunError> {
        let rule = SafetyRule::from_code(e.rule).map_or("unknown rule", SafetyRule::name);
        let had = if e.had_command != 0 {
            ""
        } else {
            " (no learner command)"
        };
        self.timed(&e.header)
            .log(
                "supervisor/interventions",
                &rerun::TextLog::new(format!("tick {}: {rule}{had}", e.header.tick))
                    .with_level(rerun::TextLogLevel::WARN),
            )
            .map_err(|e| self.err(e))
    }

    fn log_estop(&mut self, e: &EStop) -> Result<(), RerunError> {
        let engaged = e.engage == EStopCommand::Engage as u32;
        self.timed(&e.header)
            .log(
                "supervisor/interventions",
                &rerun::TextLog::new(format!(
                    "e-stop {} ({})",
                    if engaged { "ENGAGED" } else { "released" },
                    e.reason_text()
                ))
                .with_level(if engaged {
                    rerun::TextLogLevel::ERROR
                } else {
                    rerun::TextLogLevel::INFO
                }),
            )
            .map_err(|e| self.err(e))
    }

    /// The count of messages a live viewer did not keep up with, if one is connected.
    pub fn live_dropped(&self) -> Option<Arc<AtomicU64>> {
        self.live_dropped.clone()
    }

    /// Flushes everything to the file, waiting at most [`CLOSE_TIMEOUT`].
    pub fn finish(mut self) -> Result<(), RerunError> {
        self.plots.flush(&self.rec).map_err(|e| self.err(e))?;
        self.rec
            .flush_with_timeout(CLOSE_TIMEOUT)
            .map_err(|e| self.err(format!("closing the file: {e}")))
    }
}
