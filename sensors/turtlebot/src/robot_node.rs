//! The `turtlebot-robot` role: a real TurtleBot3 as the graph's world, in place of
//! `turtlebot-sim`. The robot's own `/scan` and `/odom` come in on `robot/scan` and
//! `robot/odom` (a `zenoh-bridge` reads them from its ROS 2 topics), and the command the
//! actuator bridge applies goes out to its `/cmd_vel` through the same bridge the moment
//! it is applied. Every tick this node takes the newest scan and odometry, scores the
//! step that led there by the simulation's rules (rewards, goals, collisions, the step
//! limit) and publishes `turtlebot/state`, so the DQN, the supervisor and the recorder see
//! a real robot exactly as they see the simulated one.
//!
//! What is the robot's and not the simulation's:
//! - the arena is the odometry frame, shifted to the stage's start: the robot must be
//!   switched on at the start (the arena's centre in stages 1–3), facing +x;
//! - an episode ends without a reset: nobody carries a real robot back, so the next one
//!   starts where it stands (the goal rules are the same);
//! - realtime only: the robot moves in wall-clock time.
//!
//! The scan is resampled to the world's beams: for each beam direction, the robot's
//! nearest ray. Invalid readings (`inf`, NaN, ≤ 0) read as the LiDAR's range limit, as in
//! ROBOTIS's DQN environment (turtlebot3_machine_learning, `dqn_environment.py`).

use std::f64::consts::TAU;

use glam::DVec2;

use reflex_runtime::actuation::Actuation;
use reflex_runtime::clock::ClockMode;
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, PortSet};
use reflex_runtime::role::{ClockRole, Cx, Role, RoleError, Setup};
use reflex_runtime::standard_samples::{LaserScan, Odometry};
use reflex_runtime::topic::{Topic, TopicSpec};
use reflex_runtime::topics;
use reflex_runtime::world::{WorldPorts, WorldState};

use crate::state::{TurtleCommand, TurtleState};
use crate::world::{Observation, TrialTally, TurtleConfig, TurtleEpisodes, TurtleWorld};

/// A robot's sensor stream: a control stream whose newest sample waits for a subscriber
/// that connects late (history 1), so the world's first tick sees the robot.
const fn robot_stream(name: &'static str) -> TopicSpec {
    TopicSpec {
        history: 1,
        ..topics::control_stream(name, 2)
    }
}

/// The robot's LiDAR scans, as the Zenoh link reads them from its `/scan`.
pub const ROBOT_SCAN: Topic<LaserScan> = Topic::new(robot_stream("robot/scan"));

/// The robot's odometry, as the Zenoh link reads it from its `/odom`.
pub const ROBOT_ODOM: Topic<Odometry> = Topic::new(robot_stream("robot/odom"));

/// The role's ports: a world's, and the robot's two sensor streams.
#[derive(Debug)]
pub struct RobotPorts {
    /// State out, trials out, applied command in.
    pub world: WorldPorts<TurtleState>,
    /// The robot's scans.
    pub scan: Input<LaserScan>,
    /// The robot's odometry.
    pub odom: Input<Odometry>,
}

/// The turtlebot-robot node.
#[derive(Debug)]
pub struct TurtleRobot {
    run: TurtleEpisodes,
    budget: Option<u32>,
    tally: TrialTally,
    sample: Box<TurtleState>,
    scan: Option<Box<LaserScan>>,
    odom: Option<Odometry>,
    /// The yaw rate commanded for the step now under way (set by `advance`).
    commanded: Option<f64>,
    seen_once: bool,
    /// Ticks with no new odometry since the last: the robot's data is late or gone.
    stale_ticks: u64,
    /// Ticks before the robot's first scan and odometry.
    blind_ticks: u64,
    last_odom_stamp: Option<u64>,
}

impl Role for TurtleRobot {
    const NAME: &'static str = "turtlebot-robot";
    const SUMMARY: &'static str = "a real TurtleBot3 (its /scan and /odom through zenoh-bridge) scored as the ML stages' world; the graph's clock";
    type Params = TurtleConfig;
    type Ports = RobotPorts;

    fn ports(p: &mut PortSet) -> Result<Self::Ports, NodeError> {
        Ok(RobotPorts {
            world: WorldPorts::declare(p, TurtleState::TOPIC)?,
            scan: p.input("scan", ROBOT_SCAN, "the robot's LiDAR scans")?,
            odom: p.input("odom", ROBOT_ODOM, "the robot's odometry")?,
        })
    }

    fn new(config: TurtleConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        if setup.mode() != ClockMode::Realtime {
            return Err(format!(
                "{}: turtlebot-robot drives a real robot, which moves in wall-clock time: the graph's mode must be \"realtime\"",
                setup.name()
            )
            .into());
        }
        Ok(Self {
            run: TurtleEpisodes::new(TurtleWorld::new(config, setup.seed())?),
            budget: setup.trials(),
            tally: TrialTally::default(),
            sample: Box::default(),
            scan: None,
            odom: None,
            commanded: None,
            seen_once: false,
            stale_ticks: 0,
            blind_ticks: 0,
            last_odom_stamp: None,
        })
    }
}

/// The ray of `scan` nearest each of `beams` directions `i · 2π / beams` from the
/// robot's heading; no ray there, or an invalid one, reads as `range_max`.
pub fn resample(scan: &LaserScan, beams: usize, range_max: f32) -> Vec<f32> {
    let rays = scan.ranges();
    let (n, step) = (rays.len(), f64::from(scan.angle_increment));
    let full_circle = n as f64 * step.abs() >= TAU - step.abs() * 1.5;
    (0..beams)
        .map(|i| {
            if n == 0 || step == 0.0 {
                return range_max;
            }
            let from_first = (i as f64 * TAU / beams as f64 - f64::from(scan.angle_min)) / step;
            let k = if full_circle {
                Some((from_first.round() as i64).rem_euclid(n as i64) as usize)
            } else {
                let k = from_first.rem_euclid(TAU / step.abs()).round() as usize;
                (k < n).then_some(k)
            };
            match k.map(|k| rays[k]) {
                Some(r) if r.is_finite() && r > 0.0 => r,
                _ => range_max,
            }
        })
        .collect()
}

impl TurtleRobot {
    /// The robot as the world sees it: the newest odometry, moved to the stage's start,
    /// and the newest scan, resampled.
    fn observation(&self) -> Option<Observation> {
        let (scan, odom) = (self.scan.as_deref()?, self.odom.as_ref()?);
        let c = self.run.world().config();
        Some(Observation {
            position: self.run.world().start_position()
                + DVec2::new(odom.position[0], odom.position[1]),
            heading: odom.heading(),
            velocity: (odom.linear[0], odom.angular[2]),
            scan: resample(scan, c.beams, c.range_max_m as f32),
        })
    }

    /// Takes the newest robot data off the ports.
    fn read_robot(&mut self, p: &RobotPorts) -> Result<(), RoleError> {
        p.scan.drain(|s| self.scan = Some(Box::new(*s)))?;
        p.odom.drain(|o| self.odom = Some(*o))?;
        let stamp = self.odom.map(|o| o.header.sequence);
        if stamp.is_some() && stamp == self.last_odom_stamp {
            self.stale_ticks += 1;
        }
        self.last_odom_stamp = stamp;
        Ok(())
    }

    /// Scores the step under way. Without the robot's data (the link sends none), the
    /// robot is taken to stand where it was: never the simulation's physics or LiDAR.
    fn step(&mut self) {
        let seen = self.observation();
        match (self.commanded.take(), seen) {
            (Some(omega), Some(seen)) => self.run.advance_observed(&seen, omega),
            (None, Some(seen)) if !self.seen_once => self.run.see(&seen),
            (Some(omega), None) => {
                let standing = self.run.world().standing();
                self.run.advance_observed(&standing, omega);
            }
            (None, _) => {}
        }
        if self.observation().is_some() {
            self.seen_once = true;
        } else {
            self.blind_ticks += 1;
            if self.blind_ticks == 1 {
                reflex_runtime::log_line!(
                    "turtlebot-robot: no scan and odometry from the robot yet (robot/scan, robot/odom): is the zenoh-bridge connected to its ROS 2 router?"
                );
            }
        }
    }
}

impl ClockRole for TurtleRobot {
    type Actuation = TurtleCommand;

    fn actuation(p: &Self::Ports) -> &Input<TurtleCommand> {
        &p.world.applied
    }

    fn start(&mut self) {}

    fn publish(&mut self, p: &mut Self::Ports, tick: u64) -> Result<u64, RoleError> {
        self.read_robot(p)?;
        self.step();
        self.run.state(&mut self.sample);
        p.world.state.publish(tick, *self.sample)?;
        if let Some(ended) = self.run.ended_trial() {
            p.world.trials.publish(tick, self.tally.count(&ended))?;
        }
        Ok(tick)
    }

    fn budget_spent(&self) -> bool {
        self.run.ended_trial().is_some() && self.budget.is_some_and(|b| self.tally.done >= b)
    }

    fn advance(&mut self, applied: Option<&TurtleCommand>) {
        // The robot is already executing it (the link sent it as it was applied); the
        // next tick scores where that took the robot.
        self.commanded = Some(applied.map_or(0.0, |a| a.within_limits().angular_velocity));
    }

    fn finish(&mut self, cx: &mut Cx) {
        cx.counter("robot_stale_ticks", self.stale_ticks);
        cx.counter("robot_blind_ticks", self.blind_ticks);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(n: usize, angle_min: f32, f: impl Fn(usize) -> f32) -> LaserScan {
        let mut s = LaserScan {
            angle_min,
            angle_increment: (TAU / n as f64) as f32,
            range_max: 3.5,
            count: n as u32,
            ..LaserScan::default()
        };
        for (i, r) in s.ranges[..n].iter_mut().enumerate() {
            *r = f(i);
        }
        s
    }

    #[test]
    fn a_360_ray_scan_is_resampled_to_the_worlds_24_beams() {
        // LDS-01: 360 rays from 0 rad, 1° apart; beam i is ray 15·i.
        let s = scan(360, 0.0, |i| 0.5 + i as f32 / 100.0);
        let r = resample(&s, 24, 3.5);
        assert_eq!(r.len(), 24);
        for (i, v) in r.iter().enumerate() {
            assert_eq!(*v, 0.5 + (15 * i) as f32 / 100.0);
        }
        // A scan from −π: beam 0 (straight ahead) is its middle ray.
        let s = scan(360, -std::f32::consts::PI, |i| i as f32);
        assert_eq!(resample(&s, 24, 3.5)[0], 180.0);
    }

    #[test]
    fn invalid_rays_and_missing_directions_read_as_the_range_limit() {
        let s = scan(360, 0.0, |i| match i {
            0 => f32::INFINITY,
            15 => f32::NAN,
            30 => 0.0,
            _ => 1.0,
        });
        let r = resample(&s, 24, 3.5);
        assert_eq!(&r[..4], &[3.5, 3.5, 3.5, 1.0]);
        // A front-only scan (±45°) leaves the other directions at the limit.
        let mut front = scan(90, -std::f32::consts::FRAC_PI_4, |_| 0.8);
        front.angle_increment = (TAU / 360.0) as f32;
        let r = resample(&front, 24, 3.5);
        assert_eq!((r[0], r[1], r[12], r[23]), (0.8, 0.8, 3.5, 0.8));
        assert_eq!(resample(&LaserScan::default(), 24, 3.5), vec![3.5; 24]);
    }
}
