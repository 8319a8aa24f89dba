//! Trains the TurtleBot3 DQN in-process and evaluates it frozen, for tuning:
//! `cargo run --release -p reflex-experiments --example turtle_train -- <stage> <steps> [key=value ...]`
//! where each `key=value` is a `dqn-learner` parameter in TOML syntax, or with a `world.`
//! prefix a `turtlebot-sim` one.

use std::time::Instant;

use reflex_experiments::turtlebot::{evaluate, graph_supervisor, train};
use reflex_learners::dqn_node::DqnNodeConfig;
use reflex_turtlebot::world::TurtleConfig;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let stage: u32 = args.first().and_then(|a| a.parse().ok()).unwrap_or(1);
    let steps: u64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(50_000);
    let mut table = toml::Table::new();
    let mut world_table = toml::Table::new();
    let mut proximity = Some(0.16);
    for kv in args.iter().skip(2) {
        let (k, v) = kv.split_once('=').ok_or(format!("{kv}: want key=value"))?;
        if k == "proximity" {
            proximity = v.parse().ok();
            continue;
        }
        // `world.<key>` is a turtlebot-sim parameter, anything else a dqn-learner one.
        let (target, k) = match k.strip_prefix("world.") {
            Some(w) => (&mut world_table, w),
            None => (&mut table, k),
        };
        let t: toml::Table = toml::from_str(&format!("{k} = {v}")).map_err(|e| e.to_string())?;
        target.extend(t);
    }
    let learner: DqnNodeConfig = table
        .try_into()
        .map_err(|e: toml::de::Error| e.to_string())?;
    world_table.insert("stage".into(), toml::Value::Integer(i64::from(stage)));
    let world: TurtleConfig = world_table
        .try_into()
        .map_err(|e: toml::de::Error| e.to_string())?;
    let sup = graph_supervisor(proximity);
    let t0 = Instant::now();
    let (dqn, tally) = train(&world, &learner, &sup, 1, steps, None)?;
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "stage {stage}: {steps} steps in {secs:.1} s ({:.0} steps/s): {:?}, eps {:.3}",
        steps as f64 / secs,
        tally,
        dqn.agent().epsilon()
    );
    let mut f = dqn.frozen();
    let e = evaluate(&world, &sup, 99, 100, |s| Ok(f.on_state(s)?.action))?;
    println!(
        "eval (supervised): {:.0}% {:?}",
        100.0 * e.success_rate(),
        e
    );
    let mut f = dqn.frozen();
    let e = evaluate(&world, &graph_supervisor(None), 99, 100, |s| {
        Ok(f.on_state(s)?.action)
    })?;
    println!(
        "eval (no proximity rule): {:.0}% {:?}",
        100.0 * e.success_rate(),
        e
    );
    Ok(())
}
