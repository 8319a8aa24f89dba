//! The `hougen-learner` role: [`HougenLearner`] as a graph node. On every `trailer/state` it
//! answers with a `learner/command` for the same tick; on a trial's last tick it learns
//! from the outcome and answers with a neutral command.

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{SteeringCommand, TrailerState, TrialOutcome};
use reflex_runtime::topics;

use crate::hougen::{HougenConfig, HougenLearner, TrailerLearner};

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "hougen-learner",
    summary: "Hougen's trailer-backing learner (fixed partition, eligibility traces)",
    publishes: &["learner/command", "graph/status"],
    subscribes: &["trailer/state"],
    clock: false,
    validate_params,
    run,
};

fn validate_params(params: &toml::Table) -> Result<(), String> {
    let cfg: HougenConfig = parse_params(params)?;
    cfg.validate()
}

fn run(mut ctx: NodeContext) -> RoleResult {
    let config: HougenConfig = ctx.params()?;
    config.validate()?;
    let throttle = config.throttle;
    let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed());
    let mut learner = HougenLearner::new(config, &mut rng);
    let states = ctx.subscriber(&topics::TRAILER_STATE)?;
    let mut commands = ctx.publisher(&topics::LEARNER_COMMAND)?;
    ctx.report_ready()?;

    let ws = waitset()?;
    let _guard = ws.attach_notification(states.listener()).map_err(ipc_err)?;
    let mut error: Option<Box<dyn std::error::Error + Send + Sync>> = None;
    loop {
        let mut pending: Vec<TrailerState> = Vec::new();
        states.drain(|s| pending.push(*s))?;
        for s in pending {
            let outcome = TrialOutcome::from_code(s.outcome).unwrap_or(TrialOutcome::Failure);
            let command = if outcome.is_terminal() {
                learner.end_trial(outcome);
                SteeringCommand::default()
            } else {
                let steering = learner.act(&[s.goal_angle, s.hitch_angles[0], s.hitch_angles[1]]);
                SteeringCommand {
                    steering,
                    throttle,
                    ..SteeringCommand::default()
                }
            };
            if let Err(e) = commands.publish(s.header.tick, command) {
                error = Some(e.into());
            }
            ctx.stats.tick(s.header.tick);
        }
        if error.is_some() {
            break;
        }
        match ws.wait_and_process_once(|_| CallbackProgression::Continue) {
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => break,
            Ok(_) => {}
            Err(e) => {
                error = Some(ipc_err(e).into());
                break;
            }
        }
    }
    ctx.stats.record_subscriber(&states);
    ctx.stats.record_publisher(&commands);
    ctx.stats
        .counters
        .insert("trials_learned".into(), (learner.trial() - 1) as u64);
    ctx.write_stats()?;
    error.map_or(Ok(()), Err)
}
