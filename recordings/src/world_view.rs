//! A world's part of the Rerun recording: what the generic plots of every scalar field do
//! not show (the rig, the arena, a LiDAR scan), and the layout the file opens with. A
//! world crate implements [`WorldView`] and registers `Recorder<ItsView>` for its world;
//! a graph of a world without one gets the generic recording ([`NoView`]).
//!
//! Its standard-type copies of streams ([`DerivedChannel`]: a TurtleBot3 state as
//! `sensor_msgs/msg/LaserScan`) are declared here too, because they are as much a part of
//! how the world is seen in tools as its drawing.

use serde::de::DeserializeOwned;

use reflex_runtime::graph::Graph;
use reflex_runtime::message::cdr::CdrError;
use reflex_runtime::message::{MessageType, SampleHeader};
use reflex_runtime::role::parse_params;

pub use crate::layout::{Layout, whole_run};
use crate::plots::StreamPlots;
use crate::ros::Decoded;

/// The most frames per second of sample time a view draws its scene in. A person sees no
/// more, and a lockstep run at 30 k ticks/s would otherwise send the viewer 30 k rigs a
/// second, more than the recorder can write; every sample's numbers are still plotted.
pub const DRAW_HZ: f64 = 60.0;

/// Which states a view draws: at most [`DRAW_HZ`] a second of sample time, and always a
/// key state (a trial's last, a new episode's first).
#[derive(Debug, Clone, Copy, Default)]
pub struct FrameRate {
    next_ns: Option<u64>,
}

impl FrameRate {
    /// Whether to draw the state stamped `timestamp_ns`.
    pub fn due(&mut self, timestamp_ns: u64, key: bool) -> bool {
        let due = key || self.next_ns.is_none_or(|n| timestamp_ns >= n);
        if due {
            self.next_ns = Some(timestamp_ns.saturating_add((1e9 / DRAW_HZ) as u64));
        }
        due
    }
}

/// Where a view logs one sample's drawing: the recording, and its buffered plots.
pub struct ViewOut<'a> {
    rec: &'a rerun::RecordingStream,
    plots: &'a mut StreamPlots,
    header: SampleHeader,
    /// Whether the recording's time is this sample's yet.
    timed: bool,
}

impl<'a> ViewOut<'a> {
    /// Logging for the sample with header `header`.
    pub fn new(
        rec: &'a rerun::RecordingStream,
        plots: &'a mut StreamPlots,
        header: SampleHeader,
    ) -> Self {
        Self {
            rec,
            plots,
            header,
            timed: false,
        }
    }

    /// The recording, for drawings (points, line strips, text), its time set to this
    /// sample's. Only when asked: setting Rerun's time costs about as much as plotting a
    /// sample, and most samples draw nothing (their numbers go out in columns).
    pub fn rec(&mut self) -> &'a rerun::RecordingStream {
        if !self.timed {
            crate::rerun_view::set_sample_time(self.rec, self.plots, &self.header);
            self.timed = true;
        }
        self.rec
    }

    /// A number plotted under `entity` at this sample's tick, sent in columns: what a view
    /// logs per tick (an angle in degrees), never one Rerun row per sample.
    pub fn scalar(&mut self, entity: &str, value: f64) -> rerun::RecordingStreamResult<()> {
        self.plots.scalar(self.rec, entity, &self.header, value)
    }
}

/// A further MCAP channel a stream is also written to, in a standard ROS 2 type.
#[derive(Debug, Clone, Copy)]
pub struct DerivedChannel {
    /// The channel's topic, without the leading `/`.
    pub topic: &'static str,
    /// The ROS 2 type name.
    pub schema_name: &'static str,
    /// Its `ros2msg` definition.
    pub definition: &'static str,
    /// The CDR message for one sample of the source type, given as its bytes.
    pub encode: fn(&[u8]) -> Result<Vec<u8>, CdrError>,
}

/// A world's drawing in the `.rrd` file.
pub trait WorldView: Send + Sized + 'static {
    /// The view for `graph`; `None` if the graph does not run this world as expected (its
    /// simulation's params do not parse), and then the recording is the generic one.
    fn for_graph(graph: &Graph) -> Option<Self>;
    /// The layout the file opens with.
    fn blueprint(&self) -> Layout;
    /// Draws `sample` if it is one of this view's: through [`ViewOut::rec`], which sets the
    /// recording's time to the sample's, or [`ViewOut::scalar`].
    fn log(&mut self, out: &mut ViewOut<'_>, sample: &Decoded) -> rerun::RecordingStreamResult<()>;
    /// The standard-type copies of stream `topic`, of type `ty`.
    fn derived_channels(_topic: &str, _ty: &MessageType) -> &'static [DerivedChannel] {
        &[]
    }
}

/// No world drawing: the generic recording only.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoView;

impl WorldView for NoView {
    fn for_graph(_: &Graph) -> Option<Self> {
        None
    }
    fn blueprint(&self) -> Layout {
        Layout::auto()
    }
    fn log(&mut self, _: &mut ViewOut<'_>, _: &Decoded) -> rerun::RecordingStreamResult<()> {
        Ok(())
    }
}

/// A world's layout with the panels every reflex recording opens with: the side panels
/// collapsed (the views are what a person opens the file for) and the time cursor
/// following the newest tick. The plots `whole_run` ([`crate::layout::whole_run`]) span
/// the whole run; the others show a window around the cursor.
pub fn layout(root: impl Into<rerun::blueprint::ContainerLike>, whole_run: Vec<String>) -> Layout {
    use rerun::blueprint::components::{PanelState, PlayState};
    use rerun::blueprint::{Blueprint, BlueprintPanel, SelectionPanel, TimePanel};
    let blueprint = Blueprint::new(root)
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new()
                .with_timeline("tick")
                .with_play_state(PlayState::Following),
        );
    Layout::from(blueprint).with_whole_run(whole_run)
}

/// The params of the graph's node with role `role`, parsed; `None` without such a node or
/// if they do not parse (the graph check has refused bad params before this runs).
pub fn role_params<P: DeserializeOwned>(graph: &Graph, role: &str) -> Option<P> {
    let node = graph.nodes().iter().find(|n| n.role() == Some(role))?;
    parse_params::<P>(&node.params()).ok()
}
