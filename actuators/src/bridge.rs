//! The actuator bridge: turns approved commands into what the vehicle's actuators do.

use serde::{Deserialize, Serialize};

use reflex_runtime::samples::{ActuatorCommand, AppliedActuation};

/// Bridge parameters: the vehicle's actuator limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// Speed at throttle ±1, m/s.
    pub max_speed_mps: f64,
    /// Watchdog, realtime mode: with no command for this many tick periods the bridge
    /// goes to the neutral output on its own, even if the supervisor is dead.
    pub watchdog_ticks: u32,
    /// Watchdog, lockstep mode, ms. Longer than the supervisor's own 1 s timeout, so a
    /// slow but live supervisor is never pre-empted.
    pub watchdog_ms: f64,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            max_speed_mps: 0.2,
            watchdog_ticks: 3,
            watchdog_ms: 2000.0,
        }
    }
}

impl BridgeConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.max_speed_mps.is_finite() && self.max_speed_mps > 0.0) {
            return Err(format!(
                "max_speed_mps = {}: must be a positive number",
                self.max_speed_mps
            ));
        }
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

/// Maps approved commands to wheel angle and speed.
#[derive(Debug, Clone, PartialEq)]
pub struct ActuatorBridge {
    max_speed: f64,
}

impl ActuatorBridge {
    /// A bridge for a vehicle with the given limits.
    pub fn new(config: &BridgeConfig) -> Self {
        Self {
            max_speed: config.max_speed_mps,
        }
    }

    /// The neutral output: wheels straight, stopped.
    pub fn neutral() -> AppliedActuation {
        AppliedActuation::default()
    }

    /// The actuation for an approved command. Defensive: a non-finite value (which the
    /// supervisor never lets through) still gives a stopped vehicle.
    pub fn apply(&self, cmd: &ActuatorCommand) -> AppliedActuation {
        if !(cmd.steering.is_finite() && cmd.throttle.is_finite()) {
            return AppliedActuation::default();
        }
        AppliedActuation {
            steering: cmd.steering,
            speed: cmd.throttle.clamp(-1.0, 1.0) * self.max_speed,
            ..AppliedActuation::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn throttle_scales_to_speed() {
        let b = ActuatorBridge::new(&BridgeConfig::default());
        let a = b.apply(&ActuatorCommand {
            steering: 0.1,
            throttle: -1.0,
            ..ActuatorCommand::default()
        });
        assert_eq!((a.steering, a.speed), (0.1, -0.2));
        let a = b.apply(&ActuatorCommand {
            steering: f64::INFINITY,
            throttle: -1.0,
            ..ActuatorCommand::default()
        });
        assert_eq!((a.steering, a.speed), (0.0, 0.0));
    }
}
