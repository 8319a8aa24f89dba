//! Hougen's basic trailer-backing learner: a fixed uniform input partition, eligibility
//! traces and reinforcement of the output weights at the end of each trial.

use rand::Rng;
use serde::{Deserialize, Serialize};

use reflex_runtime::samples::TrialOutcome;

use crate::eligibility::EligibilityTrace;
use crate::output::OutputNetwork;
use crate::partition::{Axis, FixedPartition, InputPartition};

/// What the trailer process graph needs from a learner. The later variants (learned
/// partitions, cooperative smoothing) implement the same trait.
pub trait TrailerLearner {
    /// The steering angle (rad, counter-clockwise positive) for `inputs` =
    /// `[goal angle, hitch angle]` in radians. Called once per tick of a running trial.
    fn act(&mut self, inputs: &[f64]) -> f64;
    /// The trial ended with `outcome`: learn from it and get ready for the next trial.
    fn end_trial(&mut self, outcome: TrialOutcome);
    /// The current trial number T, from 1.
    fn trial(&self) -> u32;
}

/// Parameters of [`HougenLearner`]. The papers leave I, δ and the initial weights open;
/// the values here are our choice, documented in the README.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HougenConfig {
    /// Units on the goal-angle axis.
    pub goal_units: usize,
    /// Units on the hitch-angle axis.
    pub hitch_units: usize,
    /// The goal-angle axis covers ±this, degrees (the failure limit).
    pub goal_range_deg: f64,
    /// The hitch-angle axis covers ±this, degrees (the failure limit).
    pub hitch_range_deg: f64,
    /// Base eligibility I added when a unit fires.
    pub base_eligibility: f64,
    /// Eligibility decay δ per tick.
    pub eligibility_decay: f64,
    /// Initial output weights are uniform in ±this.
    pub initial_weight: f64,
    /// Bang-bang steering magnitude, degrees.
    pub steering_deg: f64,
    /// Drive command while a trial runs (-1 = full reverse).
    pub throttle: f64,
}

impl Default for HougenConfig {
    fn default() -> Self {
        Self {
            goal_units: 8,
            hitch_units: 8,
            goal_range_deg: 90.0,
            hitch_range_deg: 90.0,
            base_eligibility: 1.0,
            eligibility_decay: 0.95,
            initial_weight: 0.1,
            steering_deg: 30.0,
            throttle: -1.0,
        }
    }
}

impl HougenConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        for (field, units) in [
            ("goal_units", self.goal_units),
            ("hitch_units", self.hitch_units),
        ] {
            if !(1..=64).contains(&units) {
                return Err(format!("{field} = {units}: must be in 1..=64"));
            }
        }
        let checks = [
            ("goal_range_deg", self.goal_range_deg, 0.0, 180.0),
            ("hitch_range_deg", self.hitch_range_deg, 0.0, 180.0),
            ("base_eligibility", self.base_eligibility, 0.0, f64::MAX),
            ("initial_weight", self.initial_weight, 0.0, f64::MAX),
            ("steering_deg", self.steering_deg, 0.0, 90.0),
        ];
        for (field, v, lo, hi) in checks {
            if !(v.is_finite() && v > lo && v <= hi) {
                return Err(format!("{field} = {v}: must be in ({lo}, {hi}]"));
            }
        }
        if !(0.0..=1.0).contains(&self.eligibility_decay) {
            return Err(format!(
                "eligibility_decay = {}: must be in [0, 1]",
                self.eligibility_decay
            ));
        }
        if !(-1.0..=1.0).contains(&self.throttle) {
            return Err(format!("throttle = {}: must be in [-1, 1]", self.throttle));
        }
        Ok(())
    }
}

/// σ(T) = 1/(1 + (T−1)/10): large corrections early, smaller ones later.
pub fn sigma(trial: u32) -> f64 {
    1.0 / (1.0 + (trial.max(1) - 1) as f64 / 10.0)
}

/// Hougen's basic system: fixed uniform partition × individual response learning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HougenLearner {
    config: HougenConfig,
    partition: FixedPartition,
    output: OutputNetwork,
    trace: EligibilityTrace,
    trial: u32,
}

impl HougenLearner {
    /// A learner with random initial output weights.
    pub fn new(config: HougenConfig, rng: &mut impl Rng) -> Self {
        let partition = FixedPartition::uniform(&[
            Axis {
                min: -config.goal_range_deg.to_radians(),
                max: config.goal_range_deg.to_radians(),
                units: config.goal_units,
            },
            Axis {
                min: -config.hitch_range_deg.to_radians(),
                max: config.hitch_range_deg.to_radians(),
                units: config.hitch_units,
            },
        ]);
        let cells = partition.cells();
        Self {
            output: OutputNetwork::random(cells, config.initial_weight, rng),
            trace: EligibilityTrace::new(cells, config.base_eligibility, config.eligibility_decay),
            partition,
            config,
            trial: 1,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &HougenConfig {
        &self.config
    }

    /// The output weights, row-major over (goal unit, hitch unit).
    pub fn weights(&self) -> &[f64] {
        self.output.weights()
    }
}

impl TrailerLearner for HougenLearner {
    fn act(&mut self, inputs: &[f64]) -> f64 {
        let cell = self.partition.classify(inputs);
        self.trace.fire(cell);
        let magnitude = self.config.steering_deg.to_radians();
        // Positive weight: steer right (clockwise, negative angle), as in the papers.
        if self.output.weight(cell) > 0.0 {
            -magnitude
        } else {
            magnitude
        }
    }

    fn end_trial(&mut self, outcome: TrialOutcome) {
        // Timeouts are punished like failures: the rig did not get there.
        let f = if outcome == TrialOutcome::Success {
            1.0
        } else {
            -1.0
        };
        self.output.reinforce(&self.trace, sigma(self.trial), f);
        self.trace.reset();
        self.trial += 1;
    }

    fn trial(&self) -> u32 {
        self.trial
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use reflex_sensors::{TrailerConfig, TrailerWorld};

    #[test]
    fn sigma_schedule_matches_the_slides() {
        assert_eq!(sigma(1), 1.0);
        assert!((sigma(11) - 0.5).abs() < 1e-12);
        assert!((sigma(101) - 1.0 / 11.0).abs() < 1e-12);
    }

    #[test]
    fn config_validation_names_the_field() {
        HougenConfig::default().validate().unwrap();
        let e = HougenConfig {
            eligibility_decay: 1.5,
            ..HougenConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.starts_with("eligibility_decay"), "{e}");
    }

    fn run(seed: u64, trials: u32) -> Vec<TrialOutcome> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut world = TrailerWorld::new(TrailerConfig::default());
        let mut learner = HougenLearner::new(HougenConfig::default(), &mut rng);
        let mut outcomes = vec![];
        for _ in 0..trials {
            world.start_trial(&mut rng);
            while !world.outcome().is_terminal() {
                let steer = learner.act(&world.inputs());
                world.step(steer, -0.2);
            }
            learner.end_trial(world.outcome());
            outcomes.push(world.outcome());
        }
        outcomes
    }

    fn rate(o: &[TrialOutcome]) -> f64 {
        o.iter().filter(|o| **o == TrialOutcome::Success).count() as f64 / o.len() as f64
    }

    #[test]
    fn learning_improves_the_success_rate() {
        // Averaged over seeds, as the papers average over runs.
        let (mut early, mut late) = (0.0, 0.0);
        let seeds = 5;
        for seed in 0..seeds {
            let o = run(seed, 300);
            early += rate(&o[..50]) / seeds as f64;
            late += rate(&o[200..]) / seeds as f64;
        }
        eprintln!("success rate: first 50 trials {early:.3}, trials 201-300 {late:.3}");
        assert!(late > early + 0.2, "early {early:.3} late {late:.3}");
        assert!(late > 0.6, "late {late:.3}");
    }

    #[test]
    fn same_seed_same_outcomes() {
        assert_eq!(run(7, 40), run(7, 40));
    }
}
