//! The TurtleBot3 worlds in the `.rrd` recording, in metres:
//! - `turtlebot/arena` (the walls, static, from the graph's `turtlebot-sim` params);
//! - `turtlebot/cylinders` (where they are now: animated in stages 3–4);
//! - `turtlebot/robot` (the disc and its heading), `turtlebot/path` (this episode's path),
//!   `turtlebot/scan` (the LiDAR returns as points, in the world frame), `turtlebot/goal`;
//! - `turtlebot/signals/{reward,return,epsilon,loss,q}` as scalars;
//! - `turtlebot/episodes` (a log line per goal attempt).

use reflex_learners::status::DqnLearnerStatus;
use reflex_recordings::rerun;
use reflex_recordings::ros::Decoded;
use reflex_recordings::world_view::{
    DerivedChannel, FrameRate, Layout, ViewOut, WorldView, layout, role_params, whole_run,
};
use reflex_runtime::graph::Graph;
use reflex_runtime::message::MessageType;
use reflex_runtime::role::Role;

use crate::sim_node::TurtleSim;
use crate::state::TurtleState;
use crate::world::{TurtleConfig, TurtleWorld};

/// The TurtleBot3 burger's footprint radius, m, for drawing.
const ROBOT_RADIUS: f32 = 0.105;

/// The static scene: the walls and the goal radius.
#[derive(Debug, Clone, PartialEq)]
pub struct TurtleScene {
    /// Wall segments, `[ax, ay, bx, by]`, m.
    pub walls: Vec<[f64; 4]>,
    /// Goal radius, m.
    pub goal_m: f64,
}

impl TurtleScene {
    /// The scene of a world configuration; `None` if it does not validate.
    pub fn of(c: &TurtleConfig) -> Option<Self> {
        let world = TurtleWorld::new(c.clone(), 0).ok()?;
        Some(Self {
            walls: world
                .walls()
                .iter()
                .map(|s| [s.a.x, s.a.y, s.b.x, s.b.y])
                .collect(),
            goal_m: c.goal_m,
        })
    }
}

/// The TurtleBot3 part of a recording.
#[derive(Debug)]
pub struct TurtleView {
    scene: TurtleScene,
    scene_logged: bool,
    episode: u32,
    goal: Option<[f64; 2]>,
    path: Vec<[f32; 2]>,
    frames: FrameRate,
}

impl TurtleView {
    /// A view of `scene`.
    pub fn new(scene: TurtleScene) -> Self {
        Self {
            scene,
            scene_logged: false,
            episode: 0,
            goal: None,
            path: Vec::new(),
            frames: FrameRate::default(),
        }
    }

    /// Logs one `turtlebot/state` sample.
    pub fn log_state(
        &mut self,
        out: &mut ViewOut<'_>,
        s: &TurtleState,
    ) -> rerun::RecordingStreamResult<()> {
        let rec = out.rec();
        if !self.scene_logged {
            rec.log_static(
                "turtlebot/arena",
                &rerun::LineStrips2D::new(
                    self.scene
                        .walls
                        .iter()
                        .map(|w| [[w[0] as f32, w[1] as f32], [w[2] as f32, w[3] as f32]]),
                )
                .with_colors([rerun::Color::from_rgb(90, 90, 90)]),
            )?;
            self.scene_logged = true;
        }
        if s.episode != self.episode {
            self.episode = s.episode;
            self.path.clear();
        }
        let here = [s.pose.x as f32, s.pose.y as f32];
        self.path.push(here);
        if self.goal != Some(s.goal) {
            self.goal = Some(s.goal);
            rec.log(
                "turtlebot/goal",
                &rerun::Points2D::new([[s.goal[0] as f32, s.goal[1] as f32]])
                    .with_radii([self.scene.goal_m as f32])
                    .with_colors([rerun::Color::from_rgb(40, 170, 70)])
                    .with_labels(["goal"]),
            )?;
        }
        if self
            .frames
            .due(s.header.timestamp_ns, s.outcome != 0 || s.step == 0)
        {
            let cylinders = &s.cylinders[..(s.cylinder_count as usize).min(s.cylinders.len())];
            if !cylinders.is_empty() {
                rec.log(
                    "turtlebot/cylinders",
                    &rerun::Points2D::new(cylinders.iter().map(|c| [c.x as f32, c.y as f32]))
                        .with_radii(cylinders.iter().map(|c| c.radius as f32))
                        .with_colors([rerun::Color::from_rgb(214, 39, 40)]),
                )?;
            }
            let (sin, cos) = s.pose.heading.sin_cos();
            rec.log(
                "turtlebot/robot",
                &rerun::Points2D::new([here])
                    .with_radii([ROBOT_RADIUS])
                    .with_colors([rerun::Color::from_rgb(120, 120, 120)]),
            )?;
            rec.log(
                "turtlebot/robot/heading",
                &rerun::Arrows2D::from_vectors([[
                    ROBOT_RADIUS * cos as f32,
                    ROBOT_RADIUS * sin as f32,
                ]])
                .with_origins([here]),
            )?;
            // Returns at the range limit are "nothing there": not drawn.
            let hits = s
                .scan()
                .iter()
                .enumerate()
                .filter(|(_, r)| **r < s.range_max);
            rec.log(
                "turtlebot/scan",
                &rerun::Points2D::new(hits.map(|(i, r)| {
                    let a = s.pose.heading
                        + f64::from(s.angle_min)
                        + i as f64 * f64::from(s.angle_increment);
                    let r = f64::from(*r);
                    [
                        (s.pose.x + r * a.cos()) as f32,
                        (s.pose.y + r * a.sin()) as f32,
                    ]
                }))
                .with_radii([0.02])
                .with_colors([rerun::Color::from_rgb(31, 119, 180)]),
            )?;
            rec.log(
                "turtlebot/path",
                &rerun::LineStrips2D::new([self.path.clone()])
                    .with_colors([rerun::Color::from_rgb(0, 0, 0)]),
            )?;
        }
        if s.step > 0 {
            out.scalar("turtlebot/signals/reward", s.reward)?;
        }
        if s.outcome != 0 {
            let what = match s.outcome {
                1 => "reached the goal",
                2 => "collided",
                _ => "ran out of steps",
            };
            rec.log(
                "turtlebot/episodes",
                &rerun::TextLog::new(format!(
                    "episode {} goal attempt {}: {what} at step {}, return so far {:.0}",
                    s.episode, s.trial, s.step, s.episode_return
                )),
            )?;
        }
        if s.episode_over != 0 {
            rec.log(
                "turtlebot/signals/return",
                &rerun::Scalars::new([s.episode_return]),
            )?;
        }
        Ok(())
    }

    /// Logs one `learner/dqn` sample.
    pub fn log_learner(
        &self,
        rec: &rerun::RecordingStream,
        d: &DqnLearnerStatus,
    ) -> rerun::RecordingStreamResult<()> {
        rec.log(
            "turtlebot/signals/epsilon",
            &rerun::Scalars::new([d.epsilon]),
        )?;
        rec.log("turtlebot/signals/loss", &rerun::Scalars::new([d.loss]))?;
        rec.log("turtlebot/signals/q", &rerun::Scalars::new([d.mean_max_q]))
    }
}

/// The layout for TurtleBot3 graphs: the arena on the left, the learning signals on the
/// right, the episode log under them.
pub fn blueprint() -> Layout {
    use rerun::blueprint::{Horizontal, Spatial2DView, TextLogView, TimeSeriesView, Vertical};
    let mut learning = Vec::new();
    let mut plot = |title: &str, origin: &str| {
        whole_run(
            TimeSeriesView::new(title).with_origin(origin),
            &mut learning,
        )
    };
    let right = Vertical::new([
        plot("Return per episode", "/turtlebot/signals/return"),
        TimeSeriesView::new("Reward per step")
            .with_origin("/turtlebot/signals/reward")
            .into(),
        plot("Exploration ε", "/turtlebot/signals/epsilon"),
        plot(
            "Training loss (mean per episode)",
            "/turtlebot/signals/loss",
        ),
        plot("Mean max Q per episode", "/turtlebot/signals/q"),
        TextLogView::new("Goal attempts")
            .with_origin("/turtlebot/episodes")
            .into(),
    ]);
    layout(
        Horizontal::new([
            Spatial2DView::new("Arena, cylinders, LiDAR returns, goal and path (m)")
                .with_origin("/turtlebot")
                .into(),
            right.into(),
        ])
        .with_column_shares([1.3, 1.0]),
        learning,
    )
}

impl WorldView for TurtleView {
    fn for_graph(graph: &Graph) -> Option<Self> {
        let config: TurtleConfig = role_params(graph, <TurtleSim as Role>::NAME)?;
        TurtleScene::of(&config).map(Self::new)
    }

    fn blueprint(&self) -> Layout {
        blueprint()
    }

    fn log(&mut self, out: &mut ViewOut<'_>, d: &Decoded) -> rerun::RecordingStreamResult<()> {
        if let Some(s) = d.get::<TurtleState>() {
            self.log_state(out, &s)
        } else if let Some(l) = d.get::<DqnLearnerStatus>() {
            self.log_learner(out.rec(), &l)
        } else {
            Ok(())
        }
    }

    fn derived_channels(topic: &str, ty: &MessageType) -> &'static [DerivedChannel] {
        crate::ros::derived_channels(topic, ty)
    }
}
