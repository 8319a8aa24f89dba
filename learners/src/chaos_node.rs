//! The `chaos-learner` role: a deliberately broken learner for exercising the safety layer
//! (fault-injection drills, tests, demos), over any world. It answers every state like a
//! learner, with every control zero but the drive (`drive` × its default bound), except on
//! the ticks its `fault` picks:
//!
//! - `nan`: NaN in the world command's first control;
//! - `out-of-range`: every control at −5 times its default bound;
//! - `flood`: 20 commands for the tick, of random size, instead of one;
//! - `silent`: no command at all;
//! - `mixed`: the four in turn, tick by tick, with one good tick between.
//!
//! `every` (default 1) applies the fault on every n-th tick only; `from_tick` (default 0)
//! delays the first one. `fail_on_stop` makes the node end with an error when the graph
//! stops, as a node that cannot close its files would: the run then fails.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use reflex_runtime::actuation::{self, Actuation};
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, Output, PortSet};
use reflex_runtime::role::{Cx, LoopRole, Params, Role, RoleError, Setup};
use reflex_runtime::world::WorldState;

/// Which fault to inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Fault {
    /// No fault: a (useless but well-behaved) learner.
    None,
    /// A NaN control.
    Nan,
    /// Every control far out of range.
    OutOfRange,
    /// Many commands per tick.
    Flood,
    /// No command.
    Silent,
    /// All of the above in turn.
    Mixed,
}

/// The role's params.
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ChaosConfig {
    /// The fault.
    pub fault: Fault,
    /// Fault on every n-th tick.
    pub every: u64,
    /// No fault before this tick.
    pub from_tick: u64,
    /// The drive of the good commands, as a fraction of the drive control's default bound
    /// (−1 = full reverse, as the trailer learners back up).
    pub drive: f64,
    /// End with an error when the graph stops (default false).
    pub fail_on_stop: bool,
}

impl Default for ChaosConfig {
    fn default() -> Self {
        Self {
            fault: Fault::Mixed,
            every: 1,
            from_tick: 0,
            drive: -1.0,
            fail_on_stop: false,
        }
    }
}

impl Params for ChaosConfig {
    fn validate(&self) -> Result<(), String> {
        if self.every == 0 {
            return Err("every = 0: must be at least 1".into());
        }
        Ok(())
    }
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

/// The chaos-learner node.
#[derive(Debug)]
pub struct ChaosNode<S> {
    config: ChaosConfig,
    rng: ChaCha8Rng,
    _world: std::marker::PhantomData<S>,
}

/// Its ports.
#[derive(Debug)]
pub struct ChaosPorts<S: WorldState> {
    states: Input<S>,
    commands: Output<S::Command>,
}

impl<S: WorldState> Role for ChaosNode<S> {
    const NAME: &'static str = "chaos-learner";
    const SUMMARY: &'static str = "a deliberately faulty learner (NaN, out-of-range, flooding or silent commands) for safety drills";
    type Params = ChaosConfig;
    type Ports = ChaosPorts<S>;

    fn ports(p: &mut PortSet) -> Result<ChaosPorts<S>, NodeError> {
        Ok(ChaosPorts {
            states: p.input("state", S::TOPIC, "the world's state every tick")?,
            commands: p.output("command", actuation::proposed(), "faulty commands")?,
        })
    }

    fn new(config: ChaosConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        Ok(Self {
            config,
            rng: ChaCha8Rng::seed_from_u64(setup.seed()),
            _world: std::marker::PhantomData,
        })
    }
}

impl<S: WorldState> ChaosNode<S> {
    fn commands(&mut self, tick: u64) -> Vec<S::Command> {
        let bounds: Vec<f64> = <S::Command as Actuation>::CONTROLS
            .iter()
            .map(|c| c.limit)
            .collect();
        let drive = <S::Command as Actuation>::DRIVE;
        let mut good = S::Command::default();
        good.set(
            drive,
            self.config.drive * bounds.get(drive).copied().unwrap_or(0.0),
        );
        match self.config.fault_at(tick) {
            Fault::None | Fault::Mixed => vec![good],
            Fault::Nan => {
                let mut c = good;
                c.set(0, f64::NAN);
                vec![c]
            }
            Fault::OutOfRange => {
                let far: Vec<f64> = bounds.iter().map(|b| -5.0 * b).collect();
                vec![S::Command::from_values(&far)]
            }
            Fault::Flood => (0..20)
                .map(|_| {
                    let v: Vec<f64> = bounds
                        .iter()
                        .map(|b| self.rng.random_range(-3.0..3.0) * b)
                        .collect();
                    S::Command::from_values(&v)
                })
                .collect(),
            Fault::Silent => Vec::new(),
        }
    }
}

impl<S: WorldState> LoopRole for ChaosNode<S> {
    // A learner as far as the supervisor's authority and `reflex swap` go.
    const SWAPPABLE: bool = true;

    fn on_wake(&mut self, p: &mut ChaosPorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        for s in p.states.take()? {
            let tick = s.header().tick;
            for c in self.commands(tick) {
                p.commands.publish(tick, c)?;
            }
            cx.tick(tick);
        }
        Ok(())
    }

    fn finish(&mut self, _: &mut ChaosPorts<S>, _: &mut Cx) -> Result<(), RoleError> {
        if self.config.fail_on_stop {
            return Err("failing on stop, as `fail_on_stop` asks".into());
        }
        Ok(())
    }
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
