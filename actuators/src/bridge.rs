//! The actuator bridge: hands approved commands to the vehicle's actuators and reports
//! what was applied. In simulation the vehicle takes the world's command as it is; on a
//! robot, a bridge of the user's own writes it to the motor controllers.

use serde::{Deserialize, Serialize};

use reflex_runtime::actuation::Actuation;

/// Bridge parameters: its watchdog.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// Watchdog, realtime mode: with no command for this many tick periods the bridge
    /// goes to the neutral output on its own, even if the supervisor is dead.
    pub watchdog_ticks: u32,
    /// Watchdog, lockstep mode, ms. Longer than the supervisor's own 1 s timeout, so a
    /// slow but live supervisor is never pre-empted. The silence counts from the end of the
    /// clock's last hold for the recorder, if that is later than the last command.
    pub watchdog_ms: f64,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            watchdog_ticks: 3,
            watchdog_ms: 2000.0,
        }
    }
}

impl BridgeConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=10_000).contains(&self.watchdog_ticks) {
            return Err(format!(
                "watchdog_ticks = {}: must be in 1..=10000",
                self.watchdog_ticks
            ));
        }
        if !(self.watchdog_ms.is_finite() && self.watchdog_ms > 0.0) {
            return Err(format!(
                "watchdog_ms = {}: must be a positive number",
                self.watchdog_ms
            ));
        }
        Ok(())
    }
}

/// The neutral output: every control zero, stopped.
pub fn neutral<C: Actuation>() -> C {
    C::default()
}

/// What the vehicle applies for an approved command. Defensive: a non-finite value (which
/// the supervisor never lets through) still gives the neutral output.
pub fn apply<C: Actuation>(cmd: &C) -> C {
    if cmd.all_finite() { *cmd } else { neutral() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rig::RigCommand;

    #[test]
    fn applies_finite_commands_and_neutral_for_the_rest() {
        let c = RigCommand {
            steering: 0.1,
            throttle: -1.0,
            ..RigCommand::default()
        };
        assert_eq!(apply(&c), c);
        let bad = RigCommand {
            steering: f64::INFINITY,
            ..c
        };
        assert_eq!(apply(&bad), RigCommand::default());
    }
}
