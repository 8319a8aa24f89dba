//! The safety supervisor's rules.

use serde::{Deserialize, Serialize};

use reflex_runtime::samples::{ActuatorCommand, SteeringCommand};

/// Bit in [`ActuatorCommand::interventions`]: steering or throttle was clamped to range.
pub const CLAMPED: u32 = 1 << 0;
/// Bit: the learner's command for this tick was missing or stale; the neutral command went out.
pub const STALE_COMMAND: u32 = 1 << 1;
/// Bit: the learner's command had a NaN or infinite value; the neutral command went out.
pub const NON_FINITE: u32 = 1 << 2;

/// Rule names, by bit, as they appear in stats and summaries.
pub const RULES: &[(u32, &str)] = &[
    (CLAMPED, "clamp"),
    (STALE_COMMAND, "stale_command"),
    (NON_FINITE, "non_finite"),
];

/// Supervisor parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Steering is clamped to ±this, degrees.
    pub max_steering_deg: f64,
    /// How long to wait for the learner's command for a tick before sending the neutral
    /// command, ms. Unset: 1000 ms in lockstep (generous, so a loaded machine does not change
    /// a deterministic run), half the tick period in realtime.
    pub command_timeout_ms: Option<f64>,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            max_steering_deg: 30.0,
            command_timeout_ms: None,
        }
    }
}

impl SupervisorConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.max_steering_deg.is_finite()
            && self.max_steering_deg > 0.0
            && self.max_steering_deg <= 90.0)
        {
            return Err(format!(
                "max_steering_deg = {}: must be in (0, 90]",
                self.max_steering_deg
            ));
        }
        if let Some(t) = self.command_timeout_ms {
            if !(t.is_finite() && t > 0.0) {
                return Err(format!(
                    "command_timeout_ms = {t}: must be a positive number"
                ));
            }
        }
        Ok(())
    }
}

/// Turns the learner's proposals into approved actuator commands.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetySupervisor {
    max_steering: f64,
    counts: [u64; 3],
}

impl SafetySupervisor {
    /// A supervisor with the given rules.
    pub fn new(config: &SupervisorConfig) -> Self {
        Self {
            max_steering: config.max_steering_deg.to_radians(),
            counts: [0; 3],
        }
    }

    /// The command that is always safe: wheels straight, stopped.
    pub fn neutral() -> ActuatorCommand {
        ActuatorCommand::default()
    }

    /// Approves a proposal: non-finite values give the neutral command, out-of-range values
    /// are clamped.
    pub fn approve(&mut self, proposal: &SteeringCommand) -> ActuatorCommand {
        if !(proposal.steering.is_finite() && proposal.throttle.is_finite()) {
            return self.intervene(Self::neutral(), NON_FINITE);
        }
        let steering = proposal
            .steering
            .clamp(-self.max_steering, self.max_steering);
        let throttle = proposal.throttle.clamp(-1.0, 1.0);
        let cmd = ActuatorCommand {
            steering,
            throttle,
            ..ActuatorCommand::default()
        };
        if steering != proposal.steering || throttle != proposal.throttle {
            self.intervene(cmd, CLAMPED)
        } else {
            cmd
        }
    }

    /// The learner's command for the current tick did not arrive in time.
    pub fn missing(&mut self) -> ActuatorCommand {
        self.intervene(Self::neutral(), STALE_COMMAND)
    }

    fn intervene(&mut self, mut cmd: ActuatorCommand, rule: u32) -> ActuatorCommand {
        cmd.interventions |= rule;
        if let Some(i) = RULES.iter().position(|(bit, _)| *bit == rule) {
            self.counts[i] += 1;
        }
        cmd
    }

    /// Interventions so far, by rule name.
    pub fn interventions(&self) -> impl Iterator<Item = (&'static str, u64)> + '_ {
        RULES
            .iter()
            .zip(self.counts)
            .map(|((_, name), n)| (*name, n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(steering: f64, throttle: f64) -> SteeringCommand {
        SteeringCommand {
            steering,
            throttle,
            ..SteeringCommand::default()
        }
    }

    #[test]
    fn passes_in_range_commands_and_clamps_the_rest() {
        let mut s = SafetySupervisor::new(&SupervisorConfig::default());
        let ok = s.approve(&cmd(0.3, -1.0));
        assert_eq!((ok.steering, ok.throttle, ok.interventions), (0.3, -1.0, 0));
        let c = s.approve(&cmd(2.0, -3.0));
        assert!((c.steering - 30f64.to_radians()).abs() < 1e-12);
        assert_eq!(c.throttle, -1.0);
        assert_eq!(c.interventions, CLAMPED);
    }

    #[test]
    fn non_finite_and_missing_give_neutral() {
        let mut s = SafetySupervisor::new(&SupervisorConfig::default());
        let c = s.approve(&cmd(f64::NAN, -1.0));
        assert_eq!(
            (c.steering, c.throttle, c.interventions),
            (0.0, 0.0, NON_FINITE)
        );
        let c = s.missing();
        assert_eq!(
            (c.steering, c.throttle, c.interventions),
            (0.0, 0.0, STALE_COMMAND)
        );
        let counts: Vec<_> = s.interventions().collect();
        assert_eq!(
            counts,
            vec![("clamp", 0), ("stale_command", 1), ("non_finite", 1)]
        );
    }
}
