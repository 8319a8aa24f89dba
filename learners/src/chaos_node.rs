//! The `chaos-learner` role: a deliberately broken learner for exercising the safety layer
//! (fault-injection drills, tests, demos). It answers every `trailer/state` like a learner,
//! with straight-back steering, except on the ticks its `fault` picks:
//!
//! - `nan`: NaN steering;
//! - `out-of-range`: steering of 5 rad and throttle of −4;
//! - `flood`: 20 commands for the tick, of random size, instead of one;
//! - `silent`: no command at all;
//! - `mixed`: the four in turn, tick by tick, with one good tick between.
//!
//! `every` (default 1) applies the fault on every n-th tick only; `from_tick` (default 0)
//! delays the first one.

use iceoryx2::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{SteeringCommand, TrailerState};
use reflex_runtime::topics;

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "chaos-learner",
    summary: "a deliberately faulty learner (NaN, out-of-range, flooding or silent commands) for safety drills",
    publishes: &["learner/command", "graph/status"],
    subscribes: &["trailer/state"],
    clock: false,
    background: false,
    validate_params,
    run,
};

/// Which fault to inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fault {
    /// No fault: a (useless but well-behaved) learner.
    None,
    /// NaN steering.
    Nan,
    /// Steering and throttle far out of range.
    OutOfRange,
    /// Many commands per tick.
    Flood,
    /// No command.
    Silent,
    /// All of the above in turn.
    Mixed,
}

/// The role's params.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChaosConfig {
    /// The fault.
    pub fault: Fault,
    /// Fault on every n-th tick.
    pub every: u64,
    /// No fault before this tick.
    pub from_tick: u64,
    /// Throttle of the good commands (−1 = full reverse, as the trailer learners).
    pub throttle: f64,
}

impl Default for ChaosConfig {
    fn default() -> Self {
        Self {
            fault: Fault::Mixed,
            every: 1,
            from_tick: 0,
            throttle: -1.0,
        }
    }
}

fn validate_params(params: &toml::Table) -> Result<(), String> {
    let c: ChaosConfig = parse_params(params)?;
    if c.every == 0 {
        return Err("every = 0: must be at least 1".into());
    }
    Ok(())
}

impl ChaosConfig {
    /// The fault for `tick`, if any.
    pub fn fault_at(&self, tick: u64) -> Fault {
        if tick < self.from_tick || !(tick - self.from_tick).is_multiple_of(self.every) {
            return Fault::None;
        }
        match self.fault {
            Fault::Mixed => match ((tick - self.from_tick) / self.every) % 5 {
                0 => Fault::Nan,
                1 => Fault::OutOfRange,
                2 => Fault::Flood,
                3 => Fault::Silent,
                _ => Fault::None,
            },
            f => f,
        }
    }
}

fn run(mut ctx: NodeContext) -> RoleResult {
    let config: ChaosConfig = ctx.params()?;
    let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed());
    let states = ctx.subscriber(&topics::TRAILER_STATE)?;
    let mut commands = ctx.publisher(&topics::LEARNER_COMMAND)?;
    ctx.report_ready()?;
    let ws = waitset()?;
    let _guard = ws.attach_notification(states.listener()).map_err(ipc_err)?;
    let good = |throttle| SteeringCommand {
        steering: 0.0,
        throttle,
        ..SteeringCommand::default()
    };
    let mut result: RoleResult = Ok(());
    'run: loop {
        let mut pending: Vec<TrailerState> = Vec::new();
        states.drain(|s| pending.push(*s))?;
        for s in pending {
            let tick = s.header.tick;
            let out: Vec<SteeringCommand> = match config.fault_at(tick) {
                Fault::None | Fault::Mixed => vec![good(config.throttle)],
                Fault::Nan => vec![SteeringCommand {
                    steering: f64::NAN,
                    ..good(config.throttle)
                }],
                Fault::OutOfRange => vec![SteeringCommand {
                    steering: 5.0,
                    throttle: -4.0,
                    ..SteeringCommand::default()
                }],
                Fault::Flood => (0..20)
                    .map(|_| SteeringCommand {
                        steering: rng.random_range(-3.0..3.0),
                        throttle: rng.random_range(-3.0..3.0),
                        ..SteeringCommand::default()
                    })
                    .collect(),
                Fault::Silent => Vec::new(),
            };
            for c in out {
                if let Err(e) = commands.publish(tick, c) {
                    result = Err(e.into());
                    break 'run;
                }
            }
            ctx.tick(tick);
        }
        match ws.wait_and_process_once(|_| CallbackProgression::Continue) {
            Ok(r) if ctx.stop_requested(&r) => break,
            Ok(_) => {}
            Err(e) => {
                result = Err(ipc_err(e).into());
                break;
            }
        }
    }
    ctx.stats.record_subscriber(&states);
    ctx.stats.record_publisher(&commands);
    ctx.write_stats()?;
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixed_cycles_through_the_faults() {
        let c = ChaosConfig::default();
        let seen: Vec<Fault> = (0..5).map(|t| c.fault_at(t)).collect();
        assert_eq!(
            seen,
            [
                Fault::Nan,
                Fault::OutOfRange,
                Fault::Flood,
                Fault::Silent,
                Fault::None
            ]
        );
        let sparse = ChaosConfig {
            fault: Fault::Nan,
            every: 10,
            from_tick: 5,
            ..ChaosConfig::default()
        };
        assert_eq!(sparse.fault_at(4), Fault::None);
        assert_eq!(sparse.fault_at(5), Fault::Nan);
        assert_eq!(sparse.fault_at(6), Fault::None);
        assert_eq!(sparse.fault_at(15), Fault::Nan);
    }
}
