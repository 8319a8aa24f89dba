//! The safety supervisor's rules: what may reach the actuators, whatever the learner says.
//!
//! For each tick [`SafetySupervisor::decide`] takes the learner's proposal (or its absence)
//! and what the world's sensors say, and returns the command that goes out and one
//! [`SafetyEvent`] per rule that changed it. The command is the world's own type
//! ([`Actuation`]); the rules see it as its named controls. Rules, in the order they apply:
//!
//! 1. `estop`: a latched e-stop gives the safe command;
//! 2. `stale_sensor`: sensor data older than the limit gives the safe command;
//! 3. `stale_command`: no fresh proposal: the last command is held for up to
//!    `stale_command_ticks − 1` ticks, then the safe command goes out;
//! 4. `non_finite`: a NaN or infinite value gives the safe command;
//! 5. `clamp`: every control is clamped to ±its bound (`max`, else the world's default);
//! 6. `rate_limit`: a control's change from the last command is limited per tick
//!    (`max_step`; unlimited unless set);
//! 7. `jackknife`: a hitch angle beyond the limit while the drive control moves gives the
//!    safe command (stop);
//! 8. `proximity`: an obstacle nearer than the limit removes forward drive.
//!
//! The safe command is every control at zero: stopped. It bypasses the rate limit:
//! stopping is never too fast.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use reflex_runtime::actuation::Actuation;
use reflex_runtime::samples::{SafetyEvent, SafetyRule};

/// Supervisor parameters (the node's `params`); every field has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Bounds by control name, in the control's unit (`max = { angular_velocity = 1.0 }`): the
    /// control is clamped to ±this. A control left out keeps its world's default bound;
    /// the world's command type lists its controls (docs/safety.md).
    pub max: BTreeMap<String, f64>,
    /// Largest change per tick by control name, in the control's unit. A control left out
    /// is not rate-limited, so the papers' bang-bang learners switch in one tick.
    pub max_step: BTreeMap<String, f64>,
    /// Ticks without a fresh learner command before the safe command goes out; before
    /// that the last command is held. 1 (the default): the safe command on the first
    /// missing tick.
    pub stale_command_ticks: u32,
    /// How long to wait for the learner's command for a tick before it counts as missing,
    /// ms. Unset: 1000 ms in lockstep (generous, so a loaded machine does not change a
    /// deterministic run), half the tick period in realtime.
    pub command_timeout_ms: Option<f64>,
    /// Sensor data older than this, ms, gives the safe command; and in realtime, no sensor
    /// data for this long makes the supervisor send the safe command on its own. Unset: off
    /// in lockstep (wall time means nothing there), 3 tick periods in realtime.
    pub stale_sensor_ms: Option<f64>,
    /// Jackknife guard: any hitch angle beyond ±this, degrees, stops the rig. The default
    /// is the trailer world's failure angle, so the guard never changes the papers'
    /// learning problem; set it tighter on a real rig. `0` turns the rule off.
    pub jackknife_deg: f64,
    /// Proximity stop for worlds with range sensors: the nearest return under this,
    /// metres, removes forward drive. Unset or 0: off (`--set supervisor.proximity_stop_m=0`
    /// turns a graph's shield off, to measure a learner on its own).
    pub proximity_stop_m: Option<f64>,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            max: BTreeMap::new(),
            max_step: BTreeMap::new(),
            stale_command_ticks: 1,
            command_timeout_ms: None,
            stale_sensor_ms: None,
            jackknife_deg: 90.0,
            proximity_stop_m: None,
        }
    }
}

fn positive(name: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("{name} = {v}: must be a positive number"))
    }
}

impl SupervisorConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        for (table, bounds) in [("max", &self.max), ("max_step", &self.max_step)] {
            for (name, v) in bounds {
                positive(&format!("{table}.{name}"), *v)?;
            }
        }
        if !(1..=10_000).contains(&self.stale_command_ticks) {
            return Err(format!(
                "stale_command_ticks = {}: must be in 1..=10000",
                self.stale_command_ticks
            ));
        }
        if let Some(t) = self.command_timeout_ms {
            positive("command_timeout_ms", t)?;
        }
        if let Some(t) = self.stale_sensor_ms {
            positive("stale_sensor_ms", t)?;
        }
        if !(self.jackknife_deg.is_finite() && (0.0..=180.0).contains(&self.jackknife_deg)) {
            return Err(format!(
                "jackknife_deg = {}: must be in [0, 180] (0 = off)",
                self.jackknife_deg
            ));
        }
        if let Some(d) = self.proximity_stop_m.filter(|d| *d != 0.0) {
            positive("proximity_stop_m", d)?;
        }
        Ok(())
    }

    /// Checks that `max` and `max_step` name controls of the command type `C`.
    pub fn check_controls<C: Actuation>(&self) -> Result<(), String> {
        for (table, bounds) in [("max", &self.max), ("max_step", &self.max_step)] {
            if let Some(name) = bounds.keys().find(|n| C::control(n).is_none()) {
                return Err(format!(
                    "{table}.{name}: {} has no control {name:?}; its controls are {}",
                    C::message_type().type_name,
                    C::describe_controls()
                ));
            }
        }
        Ok(())
    }
}

/// What the world's sensors say at the tick being decided.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WorldView<'a> {
    /// Age of the sensor sample, ms, when the command is decided (`None`: not checked).
    pub sensor_age_ms: Option<f64>,
    /// Hitch angles, rad (trailer worlds).
    pub hitch_angles: &'a [f64],
    /// Nearest obstacle return, m (worlds with range sensors).
    pub nearest_obstacle_m: Option<f64>,
}

/// The command for one tick and the interventions that shaped it (headers unset; the
/// publisher stamps them).
#[derive(Debug, Clone, PartialEq)]
pub struct Decision<C> {
    /// What goes to the actuators.
    pub command: C,
    /// One event per rule that changed the command.
    pub events: Vec<SafetyEvent>,
}

impl<C> Decision<C> {
    /// The rules that changed the command, as one bit set ([`SafetyRule::code`]s).
    pub fn interventions(&self) -> u32 {
        self.events.iter().fold(0, |bits, e| bits | e.rule)
    }
}

/// Turns the learner's proposals of command type `C` into approved commands.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetySupervisor<C> {
    config: SupervisorConfig,
    /// Per control: its bound, and its largest step per tick.
    bounds: Vec<f64>,
    steps: Vec<Option<f64>>,
    jackknife: Option<f64>,
    last: C,
    missing_streak: u32,
    estop: bool,
    counts: [u64; SafetyRule::ALL.len()],
    /// Publishers whose commands were refused as foreign (their first one has an event).
    foreign: Vec<(u32, u32)>,
}

impl<C: Actuation> SafetySupervisor<C> {
    /// A supervisor with the given rules; `max` and `max_step` keys that name no control
    /// of `C` are ignored here ([`SupervisorConfig::check_controls`] refuses them before
    /// launch).
    pub fn new(config: &SupervisorConfig) -> Self {
        let bounds = C::CONTROLS
            .iter()
            .map(|c| config.max.get(c.name).copied().unwrap_or(c.limit))
            .collect();
        let steps = C::CONTROLS
            .iter()
            .map(|c| config.max_step.get(c.name).copied())
            .collect();
        Self {
            config: config.clone(),
            bounds,
            steps,
            jackknife: (config.jackknife_deg > 0.0).then(|| config.jackknife_deg.to_radians()),
            last: C::default(),
            missing_streak: 0,
            estop: false,
            counts: [0; SafetyRule::ALL.len()],
            foreign: Vec::new(),
        }
    }

    /// The command that is always safe: every control zero, stopped.
    pub fn safe() -> C {
        C::default()
    }

    /// Engages (latches) or releases the e-stop.
    pub fn set_estop(&mut self, engaged: bool) {
        self.estop = engaged;
    }

    /// Whether the e-stop is latched.
    pub fn estop_engaged(&self) -> bool {
        self.estop
    }

    /// The command for one tick: `proposal` is the learner's command for it, `None` if it
    /// is missing or stale.
    pub fn decide(&mut self, proposal: Option<&C>, world: &WorldView) -> Decision<C> {
        let mut d = Decision {
            command: Self::safe(),
            events: Vec::new(),
        };
        let had = proposal.is_some();
        let stale_sensor = matches!(
            (world.sensor_age_ms, self.config.stale_sensor_ms),
            (Some(age), Some(limit)) if age > limit
        );
        if self.estop {
            self.fire(&mut d, SafetyRule::EStop, had, Self::safe());
        } else if stale_sensor {
            self.fire(&mut d, SafetyRule::StaleSensor, had, Self::safe());
        } else if let Some(p) = proposal {
            self.missing_streak = 0;
            self.approve(&mut d, p, world);
        } else {
            self.missing_streak = self.missing_streak.saturating_add(1);
            let out = if self.missing_streak < self.config.stale_command_ticks {
                self.last
            } else {
                Self::safe()
            };
            self.fire(&mut d, SafetyRule::StaleCommand, false, out);
        }
        self.last = d.command;
        d
    }

    fn approve(&mut self, d: &mut Decision<C>, p: &C, world: &WorldView) {
        if !p.all_finite() {
            self.fire(d, SafetyRule::NonFinite, true, Self::safe());
            return;
        }
        // Control by control, without collecting: this runs every tick.
        let (mut clamped, mut limited) = (C::default(), C::default());
        let (mut was_clamped, mut was_limited) = (false, false);
        for i in 0..C::CONTROLS.len() {
            let v = p.get(i);
            let c = v.clamp(-self.bounds[i], self.bounds[i]);
            let from = self.last.get(i);
            let l = self.steps[i].map_or(c, |s| from + (c - from).clamp(-s, s));
            was_clamped |= c != v;
            was_limited |= l != c;
            clamped.set(i, c);
            limited.set(i, l);
        }
        let mut cmd = clamped;
        if was_clamped {
            self.fire(d, SafetyRule::Clamp, true, cmd);
        }
        if was_limited {
            cmd = limited;
            self.fire(d, SafetyRule::RateLimit, true, cmd);
        }
        let drive = cmd.get(C::DRIVE);
        if let Some(limit) = self.jackknife {
            // Only a moving rig needs stopping: on a failed trial's last tick the learner
            // already sends the stop, and that is no intervention.
            if drive != 0.0 && world.hitch_angles.iter().any(|h| h.abs() > limit) {
                cmd = Self::safe();
                self.fire(d, SafetyRule::Jackknife, true, cmd);
            }
        }
        if let (Some(near), Some(limit)) = (world.nearest_obstacle_m, self.config.proximity_stop_m)
        {
            if near < limit && cmd.get(C::DRIVE) > 0.0 {
                cmd.set(C::DRIVE, 0.0);
                self.fire(d, SafetyRule::Proximity, true, cmd);
            }
        }
        d.command = cmd;
    }

    /// Records that `rule` set the command to `after`.
    fn fire(&mut self, d: &mut Decision<C>, rule: SafetyRule, had_command: bool, after: C) {
        d.command = after;
        d.events.push(SafetyEvent {
            rule: rule.code(),
            had_command: u32::from(had_command),
            ..SafetyEvent::default()
        });
        if let Some(i) = SafetyRule::ALL.iter().position(|r| *r == rule) {
            self.counts[i] += 1;
        }
    }

    /// Records a dropped command from a publisher outside the graph's learners; returns
    /// the event to publish if it is the first from `publisher` (node index,
    /// incarnation), else `None`.
    pub fn refuse_foreign(&mut self, publisher: (u32, u32)) -> Option<SafetyEvent> {
        if let Some(i) = SafetyRule::ALL
            .iter()
            .position(|r| *r == SafetyRule::ForeignCommand)
        {
            self.counts[i] += 1;
        }
        if self.foreign.contains(&publisher) {
            return None;
        }
        // A handful of identities is worth remembering; a forger cycling through them is
        // still counted, and its events are bounded by this.
        if self.foreign.len() < 16 {
            self.foreign.push(publisher);
        }
        Some(SafetyEvent {
            rule: SafetyRule::ForeignCommand.code(),
            had_command: 1,
            ..SafetyEvent::default()
        })
    }

    /// Interventions so far, by rule name (every rule, zeros included).
    pub fn interventions(&self) -> impl Iterator<Item = (&'static str, u64)> + '_ {
        SafetyRule::ALL
            .iter()
            .zip(self.counts)
            .filter(|(r, _)| **r != SafetyRule::Watchdog)
            .map(|(r, n)| (r.name(), n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rig::RigCommand;

    type SafetySupervisor = super::SafetySupervisor<RigCommand>;

    fn cmd(steering: f64, throttle: f64) -> RigCommand {
        RigCommand {
            steering,
            throttle,
            ..RigCommand::default()
        }
    }

    fn rules(d: &Decision<RigCommand>) -> Vec<&'static str> {
        d.events
            .iter()
            .map(|e| SafetyRule::from_code(e.rule).unwrap().name())
            .collect()
    }

    const CALM: WorldView<'static> = WorldView {
        sensor_age_ms: None,
        hitch_angles: &[0.0],
        nearest_obstacle_m: None,
    };

    #[test]
    fn passes_in_range_commands_and_clamps_the_rest() {
        let mut s = SafetySupervisor::new(&SupervisorConfig::default());
        let ok = s.decide(Some(&cmd(0.3, -1.0)), &CALM);
        assert_eq!(
            (ok.command.steering, ok.command.throttle, ok.interventions()),
            (0.3, -1.0, 0)
        );
        assert!(ok.events.is_empty());
        let c = s.decide(Some(&cmd(2.0, -3.0)), &CALM);
        assert!((c.command.steering - 30f64.to_radians()).abs() < 1e-12);
        assert_eq!(c.command.throttle, -1.0);
        assert_eq!(c.interventions(), SafetyRule::Clamp.code());
        assert_eq!(c.events[0].had_command, 1);
        // A bound set by name replaces the world's default.
        let mut s = SafetySupervisor::new(&SupervisorConfig {
            max: [("throttle".to_string(), 0.5)].into(),
            ..SupervisorConfig::default()
        });
        let c = s.decide(Some(&cmd(0.1, -3.0)), &CALM);
        assert_eq!((c.command.steering, c.command.throttle), (0.1, -0.5));
    }

    #[test]
    fn bang_bang_steering_passes_the_default_rate_limit_and_a_tight_one_limits_it() {
        let mut s = SafetySupervisor::new(&SupervisorConfig::default());
        let r = 30f64.to_radians();
        for i in 0..10 {
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            assert!(
                s.decide(Some(&cmd(sign * r, -1.0)), &CALM)
                    .events
                    .is_empty()
            );
        }
        let mut s = SafetySupervisor::new(&SupervisorConfig {
            max_step: [
                ("steering".to_string(), 10f64.to_radians()),
                ("throttle".to_string(), 0.5),
            ]
            .into(),
            ..SupervisorConfig::default()
        });
        let d = s.decide(Some(&cmd(r, -1.0)), &CALM);
        assert_eq!(rules(&d), ["rate_limit"]);
        assert!((d.command.steering - 10f64.to_radians()).abs() < 1e-12);
        assert_eq!(d.command.throttle, -0.5);
        let d = s.decide(Some(&cmd(r, -1.0)), &CALM);
        assert!((d.command.steering - 20f64.to_radians()).abs() < 1e-12);
        assert_eq!(d.command.throttle, -1.0);
    }

    #[test]
    fn non_finite_and_missing_give_the_safe_command() {
        let mut s = SafetySupervisor::new(&SupervisorConfig::default());
        let d = s.decide(Some(&cmd(f64::NAN, -1.0)), &CALM);
        assert_eq!((d.command.steering, d.command.throttle), (0.0, 0.0));
        assert_eq!(rules(&d), ["non_finite"]);
        let d = s.decide(None, &CALM);
        assert_eq!((d.command.steering, d.command.throttle), (0.0, 0.0));
        assert_eq!(rules(&d), ["stale_command"]);
        assert_eq!(d.events[0].had_command, 0);
        let counts: Vec<_> = s.interventions().filter(|(_, n)| *n > 0).collect();
        assert_eq!(counts, vec![("stale_command", 1), ("non_finite", 1)]);
    }

    #[test]
    fn a_missing_command_is_held_for_k_minus_one_ticks() {
        let mut s = SafetySupervisor::new(&SupervisorConfig {
            stale_command_ticks: 3,
            ..SupervisorConfig::default()
        });
        s.decide(Some(&cmd(0.2, -1.0)), &CALM);
        for _ in 0..2 {
            let d = s.decide(None, &CALM);
            assert_eq!((d.command.steering, d.command.throttle), (0.2, -1.0));
            assert_eq!(rules(&d), ["stale_command"]);
        }
        let d = s.decide(None, &CALM);
        assert_eq!((d.command.steering, d.command.throttle), (0.0, 0.0));
        // A fresh command resets the count.
        s.decide(Some(&cmd(0.1, -1.0)), &CALM);
        assert_eq!(s.decide(None, &CALM).command.steering, 0.1);
    }

    #[test]
    fn jackknife_stale_sensor_proximity_and_estop() {
        let mut s = SafetySupervisor::new(&SupervisorConfig {
            jackknife_deg: 45.0,
            stale_sensor_ms: Some(30.0),
            proximity_stop_m: Some(0.2),
            ..SupervisorConfig::default()
        });
        let bent = WorldView {
            hitch_angles: &[0.0, (-50f64).to_radians()],
            ..CALM
        };
        let d = s.decide(Some(&cmd(0.1, -1.0)), &bent);
        assert_eq!(rules(&d), ["jackknife"]);
        assert_eq!(d.command.throttle, 0.0);

        let old = WorldView {
            sensor_age_ms: Some(31.0),
            ..CALM
        };
        let d = s.decide(Some(&cmd(0.1, -1.0)), &old);
        assert_eq!(rules(&d), ["stale_sensor"]);

        let near = WorldView {
            nearest_obstacle_m: Some(0.1),
            ..CALM
        };
        let d = s.decide(Some(&cmd(0.1, 0.5)), &near);
        assert_eq!(rules(&d), ["proximity"]);
        assert_eq!((d.command.steering, d.command.throttle), (0.1, 0.0));
        // Reversing away from the obstacle is allowed.
        assert!(s.decide(Some(&cmd(0.1, -0.5)), &near).events.is_empty());

        s.set_estop(true);
        for _ in 0..3 {
            let d = s.decide(Some(&cmd(0.1, -1.0)), &CALM);
            assert_eq!(rules(&d), ["estop"]);
            assert_eq!((d.command.steering, d.command.throttle), (0.0, 0.0));
        }
        s.set_estop(false);
        assert!(s.decide(Some(&cmd(0.1, -1.0)), &CALM).events.is_empty());
    }

    #[test]
    fn foreign_commands_are_counted_each_and_reported_once_per_publisher() {
        let mut s = SafetySupervisor::new(&SupervisorConfig::default());
        let first = s
            .refuse_foreign((7, 0))
            .expect("the first from node 7 is reported");
        assert_eq!(first.rule, SafetyRule::ForeignCommand.code());
        assert!(s.refuse_foreign((7, 0)).is_none());
        assert!(s.refuse_foreign((9, 1)).is_some());
        let foreign: Vec<_> = s
            .interventions()
            .filter(|(r, _)| *r == "foreign_command")
            .collect();
        assert_eq!(foreign, [("foreign_command", 3)]);
        // Nothing about the commands that count changed.
        assert!(s.decide(Some(&cmd(0.1, -1.0)), &CALM).events.is_empty());
    }

    #[test]
    fn bad_params_name_the_field() {
        let bad = |c: SupervisorConfig| c.validate().unwrap_err();
        let d = SupervisorConfig::default;
        assert!(
            bad(SupervisorConfig {
                stale_command_ticks: 0,
                ..d()
            })
            .contains("stale_command_ticks")
        );
        assert!(
            bad(SupervisorConfig {
                jackknife_deg: f64::NAN,
                ..d()
            })
            .contains("jackknife_deg")
        );
        assert!(
            bad(SupervisorConfig {
                max: [("throttle".to_string(), -2.0)].into(),
                ..d()
            })
            .contains("max.throttle")
        );
        let unknown = SupervisorConfig {
            max_step: [("yaw_rate".to_string(), 1.0)].into(),
            ..d()
        }
        .check_controls::<RigCommand>()
        .unwrap_err();
        assert!(
            unknown.contains("max_step.yaw_rate")
                && unknown.contains("steering (rad), throttle (1)"),
            "{unknown}"
        );
        assert!(
            bad(SupervisorConfig {
                proximity_stop_m: Some(-1.0),
                ..d()
            })
            .contains("proximity_stop_m")
        );
    }
}
