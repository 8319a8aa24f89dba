//! The layout a recording opens with: a Rerun blueprint, and which of its plots show the
//! whole run.
//!
//! By default a Rerun time-series plot shows a window around the time cursor: right for
//! the per-tick signals, live and offline, but a learning curve over 500 trials is then a
//! few hundred ticks of it. A [`whole_run`] plot's time axis spans the whole timeline.
//! Rerun 0.36's Rust blueprint builder has no setter for a view's time axis, so the view's
//! blueprint path is kept, and [`Layout::send`] adds the axis to the blueprint's own store
//! (`view/<id>/TimeAxis`, as the SDK logs every other view property).

use rerun::blueprint::{Blueprint, BlueprintActivation, ContainerLike, TimeSeriesView};
use rerun::external::re_log_types::{BlueprintActivationCommand, LogMsg, StoreKind};
use rerun::external::re_sdk_types::blueprint::archetypes::TimeAxis;
use rerun::external::re_sdk_types::blueprint::components::TimeRange;
use rerun::external::re_sdk_types::datatypes::{TimeRange as Range, TimeRangeBoundary};

/// Why the layout could not be sent.
#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    /// The SDK refused a stream or a message.
    #[error(transparent)]
    Stream(#[from] rerun::RecordingStreamError),
    /// An in-memory stream did not flush.
    #[error("flush: {0}")]
    Flush(String),
}

/// A blueprint, and the blueprint paths of its whole-run plots.
#[derive(Debug)]
pub struct Layout {
    blueprint: Blueprint,
    whole_run: Vec<String>,
}

impl From<Blueprint> for Layout {
    fn from(blueprint: Blueprint) -> Self {
        Self {
            blueprint,
            whole_run: Vec::new(),
        }
    }
}

/// `view` with its time axis over the whole run; its blueprint path goes to `paths`, for
/// [`Layout::with_whole_run`].
pub fn whole_run(view: TimeSeriesView, paths: &mut Vec<String>) -> ContainerLike {
    let view: ContainerLike = view.into();
    if let ContainerLike::View(v) = &view {
        paths.push(v.blueprint_path().to_string());
    }
    view
}

impl Layout {
    /// Rerun's automatic layout.
    pub fn auto() -> Self {
        Blueprint::auto().into()
    }

    /// The same, with the plots `paths` ([`whole_run`]) spanning the whole run.
    pub fn with_whole_run(mut self, paths: Vec<String>) -> Self {
        self.whole_run.extend(paths);
        self
    }

    /// The blueprint paths of the whole-run plots (`view/<id>`).
    pub fn whole_run_paths(&self) -> &[String] {
        &self.whole_run
    }

    /// Sends the layout to `rec`, active and the application's default.
    pub fn send(
        &self,
        rec: &rerun::RecordingStream,
        app: &rerun::ApplicationId,
    ) -> Result<(), LayoutError> {
        // The SDK's messages for the blueprint, caught in memory.
        let (mem, storage) = rerun::RecordingStreamBuilder::new(app.clone()).memory()?;
        self.blueprint.send(&mem, BlueprintActivation::default())?;
        mem.flush_blocking()
            .map_err(|e| LayoutError::Flush(e.to_string()))?;
        let mut msgs: Vec<LogMsg> = storage.take();
        msgs.retain(|m| m.store_id().kind() == StoreKind::Blueprint);
        let Some(id) = msgs.first().map(|m| m.store_id().clone()) else {
            return Ok(());
        };
        let activation = BlueprintActivationCommand {
            blueprint_id: id.clone(),
            make_active: true,
            make_default: true,
        };
        msgs.retain(|m| !matches!(m, LogMsg::BlueprintActivationCommand(_)));
        // The time axes, in the same blueprint store.
        let (axes, axes_storage) = rerun::RecordingStreamBuilder::new(app.clone())
            .recording_id(id.recording_id().clone())
            .blueprint()
            .memory()?;
        axes.set_time_sequence("blueprint", 0);
        let everything = TimeRange(Range {
            start: TimeRangeBoundary::Infinite,
            end: TimeRangeBoundary::Infinite,
        });
        for path in &self.whole_run {
            let axis = TimeAxis::new().with_view_range(everything);
            axes.log(format!("{path}/TimeAxis"), &axis)?;
        }
        axes.flush_blocking()
            .map_err(|e| LayoutError::Flush(e.to_string()))?;
        msgs.extend(
            axes_storage
                .take()
                .into_iter()
                .filter(|m| !matches!(m, LogMsg::SetStoreInfo(_))),
        );
        rec.send_blueprint(msgs, activation);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rerun::blueprint::{TextLogView, Vertical};

    /// The entity paths each store of `msgs` logs to, by store.
    fn paths(msgs: &[LogMsg]) -> Vec<(String, StoreKind, String)> {
        let mut out = Vec::new();
        for m in msgs {
            if let LogMsg::ArrowMsg(id, arrow) = m {
                let chunk = rerun::log::Chunk::from_arrow_msg(arrow).unwrap();
                let store = format!("{:?}", id.recording_id());
                out.push((store, id.kind(), chunk.entity_path().to_string()));
            }
        }
        out
    }

    #[test]
    fn a_whole_run_plot_gets_its_time_axis_in_the_blueprints_own_store() {
        let mut learning = Vec::new();
        let root = Vertical::new([
            whole_run(TimeSeriesView::new("learning curve"), &mut learning),
            TimeSeriesView::new("signals").into(),
            TextLogView::new("log").into(),
        ]);
        let layout = Layout::from(Blueprint::new(root)).with_whole_run(learning);
        let app = rerun::ApplicationId::from("test");
        let (rec, storage) = rerun::RecordingStreamBuilder::new(app.clone())
            .memory()
            .unwrap();
        layout.send(&rec, &app).unwrap();
        rec.flush_blocking().unwrap();
        let msgs = storage.take();
        let logged = paths(&msgs);
        let [view] = layout.whole_run_paths() else {
            panic!("one whole-run plot")
        };
        let view = format!("/{}", view.trim_start_matches('/'));
        let axis = format!("{view}/TimeAxis");
        let (store, kind, _) = logged
            .iter()
            .find(|(_, _, p)| *p == axis)
            .unwrap_or_else(|| panic!("no {axis} in {logged:?}"));
        assert_eq!(*kind, StoreKind::Blueprint);
        // The same store as the view itself, and only that plot has one.
        assert!(logged.iter().any(|(s, _, p)| s == store && *p == view));
        assert_eq!(
            logged
                .iter()
                .filter(|(_, _, p)| p.ends_with("/TimeAxis"))
                .count(),
            1
        );
        // And the blueprint is activated.
        assert!(
            msgs.iter()
                .any(|m| matches!(m, LogMsg::BlueprintActivationCommand(c) if c.make_active))
        );
    }
}
