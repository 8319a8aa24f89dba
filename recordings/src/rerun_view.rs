//! The Rerun side of a recording: `recording.rrd`, with pictures a person wants to look
//! at, not just numbers.
//!
//! Timelines: `tick` (the control tick) and `sample_time` (seconds since the first sample).
//! Entities:
//! - `world/rig`: the cab and trailers drawn in 2-D as line segments, `world/hitches` the
//!   joints, `world/goal` the goal with its success radius, `world/arena` the ring;
//! - `world/trajectory`: the path of the last trailer's rear in the current trial;
//! - `signals/*`: goal and hitch angles, the learner's and the supervisor's steering, the
//!   applied speed, as scalars;
//! - `trials/*`: each trial's outcome, the running success rate, and a log line per trial;
//! - `supervisor/interventions`: every `safety/events` intervention (rule, tick, command
//!   before and after) as a warning text entry, and e-stop changes;
//! - `learner/partition`: the learner's input partition over the (goal angle, hitch angle)
//!   plane in degrees, redrawn after every trial: `cells` the cell boundaries inside the
//!   expected range, `units` the unit weights, `input` the current state's point;
//! - `graph/events`: lifecycle messages.
//!
//! Each stream's visualization lives in one `match` arm of [`RerunView::log`].

use std::path::Path;

use reflex_runtime::samples::{
    ActuatorCommand, AppliedActuation, DqnLearnerStatus, EStop, EStopCommand, GraphControl,
    LearnerPartition, NavState, NodeStatus, SafetyEvent, SafetyRule, SteeringCommand,
    TdLearnerStatus, TrailerState, TrialOutcome, TrialResult, TurtleState,
};
use reflex_sensors::TrailerConfig;

use crate::plots::StreamPlots;
use crate::ros::Decoded;

/// The Rerun SDK version the files are written with; the viewer of the same minor version
/// opens them.
pub const RERUN_VERSION: &str = "0.36";

/// Why the `.rrd` file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("recording {path}: {reason}")]
pub struct RerunError {
    /// The file.
    pub path: String,
    /// What failed.
    pub reason: String,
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
fn blueprint() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        Blueprint, BlueprintPanel, Horizontal, SelectionPanel, Spatial2DView, TextLogView,
        TimePanel, TimeSeriesView, Vertical,
    };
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
    let right = Vertical::new([
        TimeSeriesView::new("Goal and hitch angles (deg)")
            .with_contents(["/signals/goal_angle_deg", "/signals/hitch_angle_deg/**"])
            .into(),
        TimeSeriesView::new("Steering: learner vs approved (deg)")
            .with_origin("/signals/steering_deg")
            .into(),
        TimeSeriesView::new("Success rate and outcomes")
            .with_origin("/trials")
            .with_contents(["/trials/success_rate", "/trials/outcome"])
            .into(),
        TextLogView::new("Supervisor interventions")
            .with_origin("/supervisor")
            .into(),
    ]);
    // The side panels start collapsed: the views are what a person opens the file for.
    use rerun::blueprint::components::PanelState;
    Blueprint::new(Horizontal::new([left.into(), right.into()]).with_column_shares([1.3, 1.0]))
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new()
                .with_timeline("tick")
                .with_play_state(rerun::blueprint::components::PlayState::Following),
        )
}

/// Ticks between redraws of the trajectory so far (each redraw sends the whole path).
const TRAJECTORY_EVERY: u32 = 10;

/// An `.rrd` file being written.
pub struct RerunView {
    rec: rerun::RecordingStream,
    path: String,
    geometry: RigGeometry,
    first_ns: Option<u64>,
    trajectory: Vec<[f32; 2]>,
    trial: u32,
    goal_logged: bool,
    partition_seen: bool,
    nav: Option<crate::nav_view::NavView>,
    turtle: Option<crate::turtle_view::TurtleView>,
    plots: StreamPlots,
}

impl core::fmt::Debug for RerunView {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RerunView")
            .field("path", &self.path)
            .finish()
    }
}

fn deg(rad: f64) -> f64 {
    rad.to_degrees()
}

impl RerunView {
    /// Creates `path` for application `app` (the graph name).
    pub fn create(path: &Path, app: &str, geometry: RigGeometry) -> Result<Self, RerunError> {
        Self::create_with(path, app, geometry, None)
    }

    /// Creates `path`; with a navigation scene, the file opens on the navigation layout.
    pub fn create_with(
        path: &Path,
        app: &str,
        geometry: RigGeometry,
        nav: Option<crate::nav_view::NavScene>,
    ) -> Result<Self, RerunError> {
        Self::create_for(path, app, geometry, nav, None)
    }

    /// Creates `path` for the world whose scene is given (trailer if neither): the file
    /// opens on that world's layout.
    pub fn create_for(
        path: &Path,
        app: &str,
        geometry: RigGeometry,
        nav: Option<crate::nav_view::NavScene>,
        turtle: Option<crate::turtle_view::TurtleScene>,
    ) -> Result<Self, RerunError> {
        let err = |reason: String| RerunError {
            path: path.display().to_string(),
            reason,
        };
        let app_id = rerun::ApplicationId::try_from(format!("reflex-{app}"))
            .map_err(|e| err(format!("application id: {e}")))?;
        let rec = rerun::RecordingStreamBuilder::new(app_id)
            .with_blueprint(if turtle.is_some() {
                crate::turtle_view::blueprint()
            } else if nav.is_some() {
                crate::nav_view::blueprint()
            } else {
                blueprint()
            })
            .save(path)
            .map_err(|e| RerunError {
                path: path.display().to_string(),
                reason: e.to_string(),
            })?;
        Ok(Self {
            rec,
            path: path.display().to_string(),
            geometry,
            first_ns: None,
            trajectory: Vec::new(),
            trial: 0,
            goal_logged: false,
            partition_seen: false,
            nav: nav.map(crate::nav_view::NavView::new),
            turtle: turtle.map(crate::turtle_view::TurtleView::new),
            plots: StreamPlots::default(),
        })
    }

    fn err(&self, e: impl std::fmt::Display) -> RerunError {
        RerunError {
            path: self.path.clone(),
            reason: e.to_string(),
        }
    }

    fn set_time(&mut self, tick: u64, timestamp_ns: u64) {
        let first = *self.first_ns.get_or_insert(timestamp_ns);
        self.rec.set_time_sequence("tick", tick as i64);
        self.rec.set_duration_secs(
            "sample_time",
            timestamp_ns.saturating_sub(first) as f64 * 1e-9,
        );
    }

    fn scalar(&self, entity: &str, value: f64) -> Result<(), RerunError> {
        self.rec
            .log(entity, &rerun::Scalars::new([value]))
            .map_err(|e| self.err(e))
    }

    /// Logs one recorded sample.
    pub fn log(&mut self, d: &Decoded) -> Result<(), RerunError> {
        let h = d.header();
        self.set_time(h.tick, h.timestamp_ns);
        if let Some(s) = d.get::<TrailerState>() {
            self.log_state(&s)?;
        } else if let Some(s) = d.get::<NavState>() {
            if let Some(nav) = self.nav.as_mut() {
                nav.log_state(&self.rec, &s).map_err(|e| RerunError {
                    path: self.path.clone(),
                    reason: e.to_string(),
                })?;
            }
        } else if let Some(s) = d.get::<TurtleState>() {
            if let Some(t) = self.turtle.as_mut() {
                t.log_state(&self.rec, &s).map_err(|e| RerunError {
                    path: self.path.clone(),
                    reason: e.to_string(),
                })?;
            }
        } else if let Some(s) = d.get::<DqnLearnerStatus>() {
            if let Some(t) = self.turtle.as_ref() {
                t.log_learner(&self.rec, &s).map_err(|e| self.err(e))?;
            }
        } else if let Some(s) = d.get::<TdLearnerStatus>() {
            if let Some(nav) = self.nav.as_ref() {
                nav.log_learner(&self.rec, &s).map_err(|e| self.err(e))?;
            }
        } else if let Some(c) = d.get::<SteeringCommand>() {
            self.scalar("signals/steering_deg/learner", deg(c.steering))?
        } else if let Some(c) = d.get::<ActuatorCommand>() {
            self.log_command(&c)?
        } else if let Some(a) = d.get::<AppliedActuation>() {
            self.scalar("signals/speed_mps", a.speed)?
        } else if let Some(t) = d.get::<TrialResult>() {
            self.log_trial(&t)?
        } else if let Some(n) = d.get::<NodeStatus>() {
            self.rec
                .log(
                    "graph/events",
                    &rerun::TextLog::new(format!(
                        "node {} reports state {} after {} ticks",
                        n.node_index, n.state, n.ticks_processed
                    )),
                )
                .map_err(|e| self.err(e))?
        } else if let Some(p) = d.get::<LearnerPartition>() {
            self.log_partition(&p)?
        } else if let Some(e) = d.get::<SafetyEvent>() {
            self.log_safety_event(&e)?
        } else if let Some(e) = d.get::<EStop>() {
            self.log_estop(&e)?
        } else if let Some(c) = d.get::<GraphControl>() {
            self.rec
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
        self.scalar("trials/outcome", if success { 1.0 } else { 0.0 })?;
        self.scalar(
            "trials/success_rate",
            t.successes as f64 / t.trial.max(1) as f64,
        )?;
        let level = if success {
            rerun::TextLogLevel::INFO
        } else {
            rerun::TextLogLevel::WARN
        };
        self.rec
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

    fn log_state(&mut self, s: &TrailerState) -> Result<(), RerunError> {
        let p = |x: f64, y: f64| [x as f32, y as f32];
        if !self.goal_logged {
            self.rec
                .log_static(
                    "world/goal",
                    &rerun::Points2D::new([p(s.goal[0], s.goal[1])])
                        .with_radii([self.geometry.goal_radius_m as f32])
                        .with_colors([rerun::Color::from_rgb(40, 170, 70)])
                        .with_labels(["goal"]),
                )
                .map_err(|e| self.err(e))?;
            // The arena ring: context for the rig, and the view's extent.
            let r = self.geometry.arena_radius_m;
            let ring: Vec<[f32; 2]> = (0..=96)
                .map(|i| {
                    let a = i as f64 / 96.0 * core::f64::consts::TAU;
                    p(s.goal[0] + r * a.cos(), s.goal[1] + r * a.sin())
                })
                .collect();
            self.rec
                .log_static(
                    "world/arena",
                    &rerun::LineStrips2D::new([ring])
                        .with_colors([rerun::Color::from_rgb(90, 90, 90)])
                        .with_radii([0.006f32]),
                )
                .map_err(|e| self.err(e))?;
            self.goal_logged = true;
        }
        let n = (s.trailer_count as usize).clamp(1, 2);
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
        let mut colours = vec![rerun::Color::from_rgb(30, 110, 220)];
        colours.extend((0..n).map(|_| rerun::Color::from_rgb(230, 120, 20)));
        self.rec
            .log(
                "world/rig",
                &rerun::LineStrips2D::new(strips)
                    .with_colors(colours)
                    .with_radii([0.02f32]),
            )
            .map_err(|e| self.err(e))?;
        let mut joints = vec![hitch];
        joints.extend(
            s.trailers[..n.saturating_sub(1)]
                .iter()
                .map(|t| p(t.x, t.y)),
        );
        self.rec
            .log(
                "world/hitches",
                &rerun::Points2D::new(joints).with_radii([0.03f32]),
            )
            .map_err(|e| self.err(e))?;

        if s.trial != self.trial {
            self.trial = s.trial;
            self.trajectory.clear();
        }
        self.trajectory.push(joint);
        let terminal = TrialOutcome::from_code(s.outcome).is_some_and(|o| o.is_terminal());
        if terminal || s.trial_tick.is_multiple_of(TRAJECTORY_EVERY) {
            self.rec
                .log(
                    "world/trajectory",
                    &rerun::LineStrips2D::new([self.trajectory.clone()])
                        .with_colors([rerun::Color::from_rgb(120, 120, 120)])
                        .with_radii([0.008f32]),
                )
                .map_err(|e| self.err(e))?;
        }
        if self.partition_seen {
            self.rec
                .log(
                    "learner/partition/input",
                    &rerun::Points2D::new([[
                        deg(s.goal_angle) as f32,
                        deg(s.hitch_angles[0]) as f32,
                    ]])
                    .with_radii([2.5f32])
                    .with_colors([rerun::Color::from_rgb(230, 120, 20)]),
                )
                .map_err(|e| self.err(e))?;
        }
        self.scalar("signals/goal_angle_deg", deg(s.goal_angle))?;
        self.scalar("signals/hitch_angle_deg/1", deg(s.hitch_angles[0]))?;
        if n > 1 {
            self.scalar("signals/hitch_angle_deg/2", deg(s.hitch_angles[1]))?;
        }
        Ok(())
    }

    /// Draws the first two input dimensions: nearest-unit cells in one dimension are
    /// bounded by the midpoints between neighbouring (sorted) unit weights.
    fn log_partition(&mut self, p: &LearnerPartition) -> Result<(), RerunError> {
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
        self.rec
            .log(
                "learner/partition/cells",
                &rerun::LineStrips2D::new(strips)
                    .with_colors([rerun::Color::from_rgb(90, 90, 90)])
                    .with_radii([0.4f32]),
            )
            .map_err(|e| self.err(e))?;
        let units: Vec<[f32; 2]> = goal
            .iter()
            .flat_map(|&g| hitch.iter().map(move |&h| [g as f32, h as f32]))
            .collect();
        self.rec
            .log(
                "learner/partition/units",
                &rerun::Points2D::new(units)
                    .with_radii([1.2f32])
                    .with_colors([rerun::Color::from_rgb(30, 110, 220)]),
            )
            .map_err(|e| self.err(e))?;
        self.partition_seen = true;
        Ok(())
    }

    fn log_command(&mut self, c: &ActuatorCommand) -> Result<(), RerunError> {
        self.scalar("signals/steering_deg/approved", deg(c.steering))
    }

    fn log_safety_event(&mut self, e: &SafetyEvent) -> Result<(), RerunError> {
        let rule = SafetyRule::from_code(e.rule).map_or("unknown rule", SafetyRule::name);
        let before = if e.had_command != 0 {
            format!(
                "steering {:.1}°, throttle {:.2}",
                deg(e.before_steering),
                e.before_throttle
            )
        } else {
            "no command".to_string()
        };
        self.rec
            .log(
                "supervisor/interventions",
                &rerun::TextLog::new(format!(
                    "tick {}: {rule}: {before} → steering {:.1}°, throttle {:.2}",
                    e.header.tick,
                    deg(e.after_steering),
                    e.after_throttle
                ))
                .with_level(rerun::TextLogLevel::WARN),
            )
            .map_err(|e| self.err(e))
    }

    fn log_estop(&mut self, e: &EStop) -> Result<(), RerunError> {
        let engaged = e.engage == EStopCommand::Engage as u32;
        self.rec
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

    /// Flushes everything to the file.
    pub fn finish(mut self) -> Result<(), RerunError> {
        self.plots.flush(&self.rec).map_err(|e| self.err(e))?;
        self.rec.flush_blocking().map_err(|e| self.err(e))
    }
}
