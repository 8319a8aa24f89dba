//! The trailer world in the `.rrd` recording:
//! - `world/rig`: the cab and trailers drawn in 2-D as line segments, `world/hitches` the
//!   joints, `world/goal` the goal with its success radius, `world/arena` the ring;
//! - `world/trajectory`: the path of the last trailer's rear in the current trial;
//! - `signals/*`: goal and hitch angles, and the steering angle the learner proposed
//!   (`signals/steering_deg/learner`) beside the one the supervisor approved
//!   (`…/approved`), in degrees;
//! - `learner/partition`: the learner's input partition over the (goal angle, hitch angle)
//!   plane in degrees, redrawn after every trial: `cells` the cell boundaries inside the
//!   expected range, `units` the unit weights, `input` the current state's point.

use reflex_learners::status::LearnerPartition;
use reflex_recordings::rerun::{self, RecordingStream, RecordingStreamResult};
use reflex_recordings::ros::Decoded;
use reflex_recordings::world_view::{
    FrameRate, Layout, ViewOut, WorldView, layout, role_params, whole_run,
};
use reflex_runtime::graph::Graph;
use reflex_runtime::role::Role;
use reflex_runtime::samples::TrialOutcome;

use crate::sim_node::TrailerSim;
use crate::state::{TrailerCommand, TrailerState};
use crate::world::TrailerConfig;

fn deg(rad: f64) -> f64 {
    rad.to_degrees()
}

/// Lengths the drawing needs that the state sample does not carry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigGeometry {
    /// Cab rear axle to front bumper, m.
    pub cab_length_m: f64,
    /// Success radius around the goal, m.
    pub goal_radius_m: f64,
    /// Radius of the arena ring around the goal, m.
    pub arena_radius_m: f64,
}

impl From<&TrailerConfig> for RigGeometry {
    fn from(c: &TrailerConfig) -> Self {
        Self {
            cab_length_m: c.cab_wheelbase_m + c.cab_front_overhang_m,
            goal_radius_m: c.goal_radius_m,
            arena_radius_m: c.arena_radius_m,
        }
    }
}

/// The layout the viewer opens with: the rig large on the left beside the learner's input
/// partition, the trial log under them; angles, steering and the success rate stacked on the right, with the supervisor's
/// interventions; the time cursor following the newest data.
/// The layout the viewer opens with.
pub fn blueprint() -> Layout {
    use rerun::blueprint::{Horizontal, Spatial2DView, TextLogView, TimeSeriesView, Vertical};
    let top = Horizontal::new([
        Spatial2DView::new("Rig, goal and this trial's path")
            .with_origin("/world")
            .into(),
        Spatial2DView::new("Learner's input partition: goal angle × hitch angle (deg)")
            .with_origin("/learner/partition")
            .into(),
    ])
    .with_column_shares([1.4, 1.0]);
    let left = Vertical::new([
        top.into(),
        TextLogView::new("Trials").with_origin("/trials/log").into(),
    ])
    .with_row_shares([3.0, 1.0]);
    let mut learning = Vec::new();
    let right = Vertical::new([
        TimeSeriesView::new("Goal and hitch angles (deg)")
            .with_contents(["/signals/goal_angle_deg", "/signals/hitch_angle_deg/**"])
            .into(),
        TimeSeriesView::new("Steering: learner vs approved (deg)")
            .with_origin("/signals/steering_deg")
            .into(),
        whole_run(
            TimeSeriesView::new("Success rate and outcomes")
                .with_origin("/trials")
                .with_contents(["/trials/success_rate", "/trials/outcome"]),
            &mut learning,
        ),
        TextLogView::new("Supervisor interventions")
            .with_origin("/supervisor")
            .into(),
    ]);
    let root = Horizontal::new([left.into(), right.into()]).with_column_shares([1.3, 1.0]);
    layout(root, learning)
}

/// The trailer world's part of a recording.
#[derive(Debug)]
pub struct TrailerView {
    geometry: RigGeometry,
    trajectory: Vec<[f32; 2]>,
    trial: u32,
    goal_logged: bool,
    partition_seen: bool,
    frames: FrameRate,
}

impl TrailerView {
    /// A view of a rig with `geometry`.
    pub fn new(geometry: RigGeometry) -> Self {
        Self {
            geometry,
            trajectory: Vec::new(),
            trial: 0,
            goal_logged: false,
            partition_seen: false,
            frames: FrameRate::default(),
        }
    }

    /// Draws one state.
    pub fn log_state(
        &mut self,
        out: &mut ViewOut<'_>,
        s: &TrailerState,
    ) -> RecordingStreamResult<()> {
        let p = |x: f64, y: f64| [x as f32, y as f32];
        if !self.goal_logged {
            let rec = out.rec();
            rec.log_static(
                "world/goal",
                &rerun::Points2D::new([p(s.goal[0], s.goal[1])])
                    .with_radii([self.geometry.goal_radius_m as f32])
                    .with_colors([rerun::Color::from_rgb(40, 170, 70)])
                    .with_labels(["goal"]),
            )?;
            // The arena ring: context for the rig, and the view's extent.
            let r = self.geometry.arena_radius_m;
            let ring: Vec<[f32; 2]> = (0..=96)
                .map(|i| {
                    let a = i as f64 / 96.0 * core::f64::consts::TAU;
                    p(s.goal[0] + r * a.cos(), s.goal[1] + r * a.sin())
                })
                .collect();
            rec.log_static(
                "world/arena",
                &rerun::LineStrips2D::new([ring])
                    .with_colors([rerun::Color::from_rgb(90, 90, 90)])
                    .with_radii([0.006f32]),
            )?;
            self.goal_logged = true;
        }
        let n = (s.trailer_count as usize).clamp(1, 2);
        if s.trial != self.trial {
            self.trial = s.trial;
            self.trajectory.clear();
        }
        // The last trailer's rear, every state; the rest only in the frames drawn.
        let t = &s.trailers[n - 1];
        self.trajectory.push(p(t.x, t.y));
        let terminal = TrialOutcome::from_code(s.outcome).is_some_and(|o| o.is_terminal());
        if self
            .frames
            .due(s.header.timestamp_ns, terminal || s.trial_tick == 0)
        {
            let hitch = p(s.cab.x, s.cab.y);
            let front = p(
                s.cab.x + self.geometry.cab_length_m * s.cab.heading.cos(),
                s.cab.y + self.geometry.cab_length_m * s.cab.heading.sin(),
            );
            let mut strips = vec![vec![hitch, front]];
            let mut joint = hitch;
            for t in &s.trailers[..n] {
                let end = p(t.x, t.y);
                strips.push(vec![joint, end]);
                joint = end;
            }
            self.draw(out.rec(), s, strips, hitch)?;
        }
        out.scalar("signals/goal_angle_deg", deg(s.goal_angle))?;
        out.scalar("signals/hitch_angle_deg/hitch_1", deg(s.hitch_angles[0]))?;
        if n > 1 {
            out.scalar("signals/hitch_angle_deg/hitch_2", deg(s.hitch_angles[1]))?;
        }
        Ok(())
    }

    /// Draws the rig (`strips`: the cab, then each trailer), its hitches, this trial's path
    /// and the state's point on the partition.
    fn draw(
        &mut self,
        rec: &RecordingStream,
        s: &TrailerState,
        strips: Vec<Vec<[f32; 2]>>,
        hitch: [f32; 2],
    ) -> RecordingStreamResult<()> {
        let p = |x: f64, y: f64| [x as f32, y as f32];
        let n = strips.len() - 1;
        let mut colours = vec![rerun::Color::from_rgb(30, 110, 220)];
        colours.extend((0..n).map(|_| rerun::Color::from_rgb(230, 120, 20)));
        rec.log(
            "world/rig",
            &rerun::LineStrips2D::new(strips)
                .with_colors(colours)
                .with_radii([0.02f32]),
        )?;
        let mut joints = vec![hitch];
        joints.extend(
            s.trailers[..n.saturating_sub(1)]
                .iter()
                .map(|t| p(t.x, t.y)),
        );
        rec.log(
            "world/hitches",
            &rerun::Points2D::new(joints).with_radii([0.03f32]),
        )?;
        rec.log(
            "world/trajectory",
            &rerun::LineStrips2D::new([self.trajectory.clone()])
                .with_colors([rerun::Color::from_rgb(120, 120, 120)])
                .with_radii([0.008f32]),
        )?;
        if self.partition_seen {
            rec.log(
                "learner/partition/input",
                &rerun::Points2D::new([[deg(s.goal_angle) as f32, deg(s.hitch_angles[0]) as f32]])
                    .with_radii([2.5f32])
                    .with_colors([rerun::Color::from_rgb(230, 120, 20)]),
            )?;
        }
        Ok(())
    }

    /// Draws the first two input dimensions: nearest-unit cells in one dimension are
    /// bounded by the midpoints between neighbouring (sorted) unit weights.
    pub fn log_partition(
        &mut self,
        rec: &RecordingStream,
        p: &LearnerPartition,
    ) -> RecordingStreamResult<()> {
        if p.dims < 2 {
            return Ok(());
        }
        let sorted = |d: usize| {
            let n = (p.units[d] as usize).min(p.weights[d].len());
            let mut w: Vec<f64> = p.weights[d][..n].iter().map(|&r| deg(r)).collect();
            w.sort_by(f64::total_cmp);
            w
        };
        let (goal, hitch) = (sorted(0), sorted(1));
        let (x0, x1) = (deg(p.min[0]) as f32, deg(p.max[0]) as f32);
        let (y0, y1) = (deg(p.min[1]) as f32, deg(p.max[1]) as f32);
        let mut strips = vec![vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]];
        for b in goal.windows(2).map(|w| ((w[0] + w[1]) / 2.0) as f32) {
            strips.push(vec![[b, y0], [b, y1]]);
        }
        for b in hitch.windows(2).map(|w| ((w[0] + w[1]) / 2.0) as f32) {
            strips.push(vec![[x0, b], [x1, b]]);
        }
        rec.log(
            "learner/partition/cells",
            &rerun::LineStrips2D::new(strips)
                .with_colors([rerun::Color::from_rgb(90, 90, 90)])
                .with_radii([0.4f32]),
        )?;
        let units: Vec<[f32; 2]> = goal
            .iter()
            .flat_map(|&g| hitch.iter().map(move |&h| [g as f32, h as f32]))
            .collect();
        rec.log(
            "learner/partition/units",
            &rerun::Points2D::new(units)
                .with_radii([1.2f32])
                .with_colors([rerun::Color::from_rgb(30, 110, 220)]),
        )?;
        self.partition_seen = true;
        Ok(())
    }
}

impl WorldView for TrailerView {
    fn for_graph(graph: &Graph) -> Option<Self> {
        // The default rig when the graph replays a recording instead of simulating.
        let config: TrailerConfig =
            role_params(graph, <TrailerSim as Role>::NAME).unwrap_or_default();
        Some(Self::new(RigGeometry::from(&config)))
    }

    fn blueprint(&self) -> Layout {
        blueprint()
    }

    fn log(&mut self, out: &mut ViewOut<'_>, d: &Decoded) -> RecordingStreamResult<()> {
        if let Some(s) = d.get::<TrailerState>() {
            self.log_state(out, &s)
        } else if let Some(p) = d.get::<LearnerPartition>() {
            self.log_partition(out.rec(), &p)
        } else if let Some(c) = d.get::<TrailerCommand>() {
            let entity = match &*d.topic {
                "learner/command" => "signals/steering_deg/learner",
                "actuator/command" => "signals/steering_deg/approved",
                _ => return Ok(()),
            };
            out.scalar(entity, deg(c.steering_angle))
        } else {
            Ok(())
        }
    }
}
