//! The navigation world in the `.rrd` recording, in metres:
//! - `nav/arena`, `nav/obstacles`, `nav/target` (static, from the graph's `nav-sim` params);
//! - `nav/robot` (the disc and its heading) and `nav/path` (this episode's path so far);
//! - `nav/signals/reward`, `nav/signals/return`, `nav/signals/epsilon` as scalars;
//! - `nav/episodes` (a log line per episode).

use reflex_learners::status::TdLearnerStatus;
use reflex_recordings::rerun;
use reflex_recordings::ros::Decoded;
use reflex_recordings::world_view::{
    FrameRate, Layout, ViewOut, WorldView, layout, role_params, whole_run,
};
use reflex_runtime::graph::Graph;
use reflex_runtime::role::Role;

use crate::sim_node::NavSim;
use crate::state::NavState;
use crate::world::NavConfig;

/// The static scene: arena, obstacles, target, robot size, in mm as configured.
#[derive(Debug, Clone, PartialEq)]
pub struct NavScene {
    /// Arena width and height, mm.
    pub arena_mm: [f64; 2],
    /// `[x, y, r]` per obstacle, mm.
    pub obstacles: Vec<[f64; 3]>,
    /// Goal radius, mm.
    pub goal_radius_mm: f64,
    /// Robot radius, mm.
    pub robot_radius_mm: f64,
}

impl NavScene {
    /// The scene of a world configuration; `None` if its obstacles do not resolve.
    pub fn of(c: &NavConfig) -> Option<Self> {
        let obstacles = c.resolve_obstacles().ok()?;
        Some(Self {
            arena_mm: [c.width_mm, c.height_mm],
            obstacles: obstacles.iter().map(|o| [o.x, o.y, o.r]).collect(),
            goal_radius_mm: c.goal_radius_mm,
            robot_radius_mm: c.robot_radius_mm,
        })
    }
}

fn m(mm: f64) -> f32 {
    (mm / 1000.0) as f32
}

/// The navigation part of a recording.
#[derive(Debug)]
pub struct NavView {
    scene: NavScene,
    scene_logged: bool,
    episode: u32,
    path: Vec<[f32; 2]>,
    frames: FrameRate,
}

impl NavView {
    /// A view of `scene`.
    pub fn new(scene: NavScene) -> Self {
        Self {
            scene,
            scene_logged: false,
            episode: 0,
            path: Vec::new(),
            frames: FrameRate::default(),
        }
    }

    fn log_scene(
        &mut self,
        rec: &rerun::RecordingStream,
        s: &NavState,
    ) -> rerun::RecordingStreamResult<()> {
        let [w, h] = self.scene.arena_mm;
        rec.log_static(
            "nav/arena",
            &rerun::LineStrips2D::new([[
                [0.0, 0.0],
                [m(w), 0.0],
                [m(w), m(h)],
                [0.0, m(h)],
                [0.0, 0.0],
            ]])
            .with_colors([rerun::Color::from_rgb(90, 90, 90)]),
        )?;
        rec.log_static(
            "nav/obstacles",
            &rerun::Points2D::new(self.scene.obstacles.iter().map(|o| [m(o[0]), m(o[1])]))
                .with_radii(self.scene.obstacles.iter().map(|o| m(o[2])))
                .with_colors([rerun::Color::from_rgb(214, 39, 40)]),
        )?;
        rec.log_static(
            "nav/target",
            &rerun::Points2D::new([[m(s.target[0]), m(s.target[1])]])
                .with_radii([m(self.scene.goal_radius_mm)])
                .with_colors([rerun::Color::from_rgb(40, 170, 70)])
                .with_labels(["target"]),
        )?;
        self.scene_logged = true;
        Ok(())
    }

    /// Logs one `nav/state` sample.
    pub fn log_state(
        &mut self,
        out: &mut ViewOut<'_>,
        s: &NavState,
    ) -> rerun::RecordingStreamResult<()> {
        let rec = out.rec();
        if !self.scene_logged {
            self.log_scene(rec, s)?;
        }
        if s.episode != self.episode {
            self.episode = s.episode;
            self.path.clear();
        }
        let here = [m(s.x_mm), m(s.y_mm)];
        self.path.push(here);
        let r = self.scene.robot_radius_mm;
        if self
            .frames
            .due(s.header.timestamp_ns, s.outcome != 0 || s.step == 0)
        {
            let (sin, cos) = s.heading_deg.to_radians().sin_cos();
            rec.log(
                "nav/robot",
                &rerun::Points2D::new([here])
                    .with_radii([m(r)])
                    .with_colors([rerun::Color::from_rgb(120, 120, 120)]),
            )?;
            rec.log(
                "nav/robot/heading",
                &rerun::Arrows2D::from_vectors([[m(r * cos), m(r * sin)]]).with_origins([here]),
            )?;
            rec.log(
                "nav/path",
                &rerun::LineStrips2D::new([self.path.clone()])
                    .with_colors([rerun::Color::from_rgb(0, 0, 0)]),
            )?;
        }
        if s.step > 0 {
            out.scalar("nav/signals/reward", s.reward)?;
        }
        if s.outcome != 0 {
            let what = match s.outcome {
                1 => "reached the target",
                2 => "collided",
                _ => "ran out of steps",
            };
            rec.log(
                "nav/signals/return",
                &rerun::Scalars::new([s.episode_return]),
            )?;
            rec.log(
                "nav/episodes",
                &rerun::TextLog::new(format!(
                    "episode {}: {what} after {} actions, return {:.0}",
                    s.episode, s.step, s.episode_return
                )),
            )?;
        }
        Ok(())
    }

    /// Logs one `learner/td` sample.
    pub fn log_learner(
        &self,
        rec: &rerun::RecordingStream,
        t: &TdLearnerStatus,
    ) -> rerun::RecordingStreamResult<()> {
        rec.log("nav/signals/epsilon", &rerun::Scalars::new([t.epsilon]))
    }
}

/// The layout for navigation graphs: the arena on the left, reward, return and ε on the
/// right, the episode log under them.
pub fn blueprint() -> Layout {
    use rerun::blueprint::{Horizontal, Spatial2DView, TextLogView, TimeSeriesView, Vertical};
    let mut learning = Vec::new();
    let right = Vertical::new([
        whole_run(
            TimeSeriesView::new("Cumulative reward per episode").with_origin("/nav/signals/return"),
            &mut learning,
        ),
        TimeSeriesView::new("Reward per action")
            .with_origin("/nav/signals/reward")
            .into(),
        whole_run(
            TimeSeriesView::new("Exploration ε").with_origin("/nav/signals/epsilon"),
            &mut learning,
        ),
        TextLogView::new("Episodes")
            .with_origin("/nav/episodes")
            .into(),
        TextLogView::new("Supervisor interventions")
            .with_origin("/supervisor")
            .into(),
    ]);
    layout(
        Horizontal::new([
            Spatial2DView::new("Arena, obstacles, target and this episode's path (m)")
                .with_origin("/nav")
                .into(),
            right.into(),
        ])
        .with_column_shares([1.3, 1.0]),
        learning,
    )
}

impl WorldView for NavView {
    fn for_graph(graph: &Graph) -> Option<Self> {
        let config: NavConfig = role_params(graph, <NavSim as Role>::NAME)?;
        NavScene::of(&config).map(Self::new)
    }

    fn blueprint(&self) -> Layout {
        blueprint()
    }

    fn log(&mut self, out: &mut ViewOut<'_>, d: &Decoded) -> rerun::RecordingStreamResult<()> {
        if let Some(s) = d.get::<NavState>() {
            self.log_state(out, &s)
        } else if let Some(l) = d.get::<TdLearnerStatus>() {
            self.log_learner(out.rec(), &l)
        } else {
            Ok(())
        }
    }
}
