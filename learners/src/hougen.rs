//! Hougen's trailer-backing learner family: a fixed or self-organizing input partition ×
//! individual or cooperative response learning, with eligibility traces.
//!
//! Every tick: the input layer classifies the inputs into one cell, that cell's eligibility
//! grows by I and all decay by δ, and the cell's output weight picks the bang-bang steering.
//! When a trial ends (learning on):
//! 1. reinforcement, eq. 6, with σ(T) = 1/(1 + (T − 1)/10);
//! 2. cooperative variants: smoothing, eq. 7, with β(T) = 1/(2 + (T − 1)/10);
//! 3. learned-partition variants: the trial's inputs re-presented to the input layer
//!    ([`crate::som`]).

use rand::Rng;
use serde::{Deserialize, Serialize};

use reflex_runtime::checkpoint::Checkpointable;
use reflex_runtime::samples::TrialOutcome;

use crate::eligibility::EligibilityTrace;
use crate::output::OutputNetwork;
use crate::partition::{Axis, InputLayer};
use crate::som::{self, KohonenSchedule};

/// What the trailer process graph and the in-process experiments need from a learner.
pub trait TrailerLearner {
    /// The steering angle (rad, counter-clockwise positive) for `inputs` =
    /// `[goal angle, hitch angle 1, (hitch angle 2)]` in radians. Called once per tick of a
    /// running trial.
    fn act(&mut self, inputs: &[f64]) -> f64;
    /// The trial ended with `outcome`: learn from it (unless frozen) and get ready for the
    /// next trial.
    fn end_trial(&mut self, outcome: TrialOutcome);
    /// The trial number T of the next trial to learn from, from 1.
    fn trial(&self) -> u32;
    /// Switches learning on or off. A frozen learner acts but changes no weight, the
    /// repeatability paper's test condition.
    fn set_learning(&mut self, on: bool);
}

/// The four versions of the slides' conclusion: partition learning × response learning.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum HougenVariant {
    /// 1. Fixed uniform partition, individual responses (the basic system).
    FixedIndividual,
    /// 2. Fixed uniform partition, cooperative responses.
    FixedCooperative,
    /// 3. Learned ("direct") partition, individual responses.
    LearnedIndividual,
    /// 4. Learned partition, cooperative responses: the repeatability paper's system.
    LearnedCooperative,
}

impl HougenVariant {
    /// All four, in the slides' order.
    pub const ALL: [HougenVariant; 4] = [
        Self::FixedIndividual,
        Self::FixedCooperative,
        Self::LearnedIndividual,
        Self::LearnedCooperative,
    ];

    /// The name used in graph files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::FixedIndividual => "fixed-individual",
            Self::FixedCooperative => "fixed-cooperative",
            Self::LearnedIndividual => "learned-individual",
            Self::LearnedCooperative => "learned-cooperative",
        }
    }

    /// Whether the input partition self-organizes.
    pub fn learned_partition(self) -> bool {
        matches!(self, Self::LearnedIndividual | Self::LearnedCooperative)
    }

    /// Whether output weights are smoothed with their neighbours (eq. 7).
    pub fn cooperative(self) -> bool {
        matches!(self, Self::FixedCooperative | Self::LearnedCooperative)
    }
}

impl core::fmt::Display for HougenVariant {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl core::str::FromStr for HougenVariant {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|v| v.as_str() == s)
            .ok_or_else(|| {
                let names: Vec<_> = Self::ALL.iter().map(|v| v.as_str()).collect();
                format!("unknown learner variant {s:?}; expected one of {names:?}")
            })
    }
}

/// Parameters of [`HougenLearner`]. The papers leave I, δ, the initial weights and the
/// neighbourhood-width schedule open; the defaults are our choices, with the reasons in the
/// README's "Choices the papers leave open" table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct HougenConfig {
    /// Which of the four versions.
    pub variant: HougenVariant,
    /// Number of inputs: 2 (goal, hitch) or 3 (goal and two hitches, the slides' case 3).
    pub inputs: usize,
    /// Units per input dimension (the papers: 6 or 8); the output grid is units^inputs.
    pub units: usize,
    /// The goal-angle axis covers ±this, degrees: the fixed partition's range and the
    /// learned one's initial range (the failure limit).
    pub goal_range_deg: f64,
    /// Each hitch-angle axis covers ±this, degrees (the failure limit).
    pub hitch_range_deg: f64,
    /// Base eligibility I added when a unit fires (eq. 4).
    pub base_eligibility: f64,
    /// Eligibility decay δ per tick (eq. 5).
    pub eligibility_decay: f64,
    /// Initial output weights are uniform in ±this.
    pub initial_weight: f64,
    /// Bang-bang steering magnitude, degrees (the papers: 30).
    pub steering_deg: f64,
    /// Drive command while a trial runs (−1 = full reverse).
    pub throttle: f64,
    /// W₀, the neighbourhood width of eq. 1 on trial 1, units.
    pub neighbourhood_initial_width: f64,
    /// τ of the width schedule W(T) = ⌊W₀ / (1 + (T − 1)/τ)⌋, trials.
    pub neighbourhood_decay_trials: f64,
    /// Largest half-width of the cooperative neighbourhood, units (1 = 8-connected). The
    /// width used on trial T is min(this, W(T)): eq. 7's N_i is eq. 1's neighbourhood, so
    /// smoothing fades out as W(T) reaches 0.
    pub smoothing_width: usize,
    /// Learned partitions: sort each dimension's random initial weights so the units'
    /// index order starts out matching input space (see [`InputLayer::random`]).
    pub sorted_initial_weights: bool,
    /// Cooperative variants: shrink the smoothing neighbourhood with W(T) (eq. 7 uses
    /// eq. 1's neighbourhood); `false` keeps it at `smoothing_width` for every trial.
    pub smoothing_follows_schedule: bool,
    /// Learn at the end of each trial; `false` freezes every weight.
    pub learning: bool,
}

impl Default for HougenConfig {
    fn default() -> Self {
        Self {
            variant: HougenVariant::LearnedCooperative,
            inputs: 2,
            units: 8,
            goal_range_deg: 90.0,
            hitch_range_deg: 90.0,
            base_eligibility: 1.0,
            eligibility_decay: 0.98,
            initial_weight: 0.1,
            steering_deg: 30.0,
            throttle: -1.0,
            neighbourhood_initial_width: 3.0,
            neighbourhood_decay_trials: 20.0,
            smoothing_width: 1,
            sorted_initial_weights: true,
            smoothing_follows_schedule: true,
            learning: true,
        }
    }
}

impl HougenConfig {
    /// The default configuration of `variant` with `units` per dimension.
    pub fn of(variant: HougenVariant, units: usize) -> Self {
        Self {
            variant,
            units,
            ..Self::default()
        }
    }

    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(2..=3).contains(&self.inputs) {
            return Err(format!("inputs = {}: must be 2 or 3", self.inputs));
        }
        if !(1..=32).contains(&self.units) {
            return Err(format!("units = {}: must be in 1..=32", self.units));
        }
        let checks = [
            ("goal_range_deg", self.goal_range_deg, 0.0, 180.0),
            ("hitch_range_deg", self.hitch_range_deg, 0.0, 180.0),
            ("base_eligibility", self.base_eligibility, 0.0, 1e6),
            ("initial_weight", self.initial_weight, 0.0, 1e6),
            ("steering_deg", self.steering_deg, 0.0, 90.0),
            (
                "neighbourhood_decay_trials",
                self.neighbourhood_decay_trials,
                0.0,
                1e9,
            ),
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
        let w = self.neighbourhood_initial_width;
        if !(w.is_finite() && (0.0..=64.0).contains(&w)) {
            return Err(format!(
                "neighbourhood_initial_width = {w}: must be in [0, 64] units"
            ));
        }
        if self.smoothing_width > 32 {
            return Err(format!(
                "smoothing_width = {}: must be in 0..=32 units",
                self.smoothing_width
            ));
        }
        Ok(())
    }

    /// The input axes, goal first, in radians.
    pub fn axes(&self) -> Vec<Axis> {
        let axis = |range_deg: f64| Axis {
            min: -range_deg.to_radians(),
            max: range_deg.to_radians(),
            units: self.units,
        };
        let mut axes = vec![axis(self.goal_range_deg)];
        axes.extend((1..self.inputs).map(|_| axis(self.hitch_range_deg)));
        axes
    }

    /// The neighbourhood width W(T) of eq. 1, shared by the input layer's self-organizing
    /// update and the output layer's cooperative smoothing.
    pub fn neighbourhood_schedule(&self) -> KohonenSchedule {
        KohonenSchedule {
            initial_width: self.neighbourhood_initial_width,
            width_decay_trials: self.neighbourhood_decay_trials,
        }
    }
}

/// σ(T) = 1/(1 + (T−1)/10): large corrections early, smaller ones later (eq. 6).
pub fn sigma(trial: u32) -> f64 {
    1.0 / (1.0 + (trial.max(1) - 1) as f64 / 10.0)
}

/// β(T) = 1/(2 + (T−1)/10): how strongly eq. 7 smooths a weight with its neighbours.
pub fn beta(trial: u32) -> f64 {
    1.0 / (2.0 + (trial.max(1) - 1) as f64 / 10.0)
}

/// One member of Hougen's family, chosen by [`HougenConfig::variant`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HougenLearner {
    config: HougenConfig,
    input: InputLayer,
    output: OutputNetwork,
    trace: EligibilityTrace,
    trial: u32,
    /// Inputs seen this trial, `inputs` values per tick, for the partition update.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    recorded: Vec<f64>,
}

impl Checkpointable for HougenLearner {
    const KIND: &'static str = "hougen";
    const VERSION: u32 = 1;
    fn trials_learned(&self) -> u32 {
        self.trial - 1
    }
}

impl HougenLearner {
    /// A learner with random initial weights (and a random partition for the learned
    /// variants), drawn from `rng`.
    pub fn new(config: HougenConfig, rng: &mut impl Rng) -> Self {
        let axes = config.axes();
        let input = if config.variant.learned_partition() {
            InputLayer::random(&axes, config.sorted_initial_weights, rng)
        } else {
            InputLayer::uniform(&axes)
        };
        let shape = input.shape();
        let cells = input.cells();
        Self {
            output: OutputNetwork::random(&shape, config.initial_weight, rng),
            trace: EligibilityTrace::new(cells, config.base_eligibility, config.eligibility_decay),
            input,
            config,
            trial: 1,
            recorded: Vec::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &HougenConfig {
        &self.config
    }

    /// The input layer (the partition).
    pub fn input_layer(&self) -> &InputLayer {
        &self.input
    }

    /// The output weights, row-major over the input units (goal unit first).
    pub fn weights(&self) -> &[f64] {
        self.output.weights()
    }

    /// Checks that a loaded state is self-consistent; the error names the part.
    pub fn validate(&self) -> Result<(), String> {
        self.config.validate().map_err(|e| format!("config: {e}"))?;
        let shape = self.input.shape();
        if shape.len() != self.config.inputs || shape.iter().any(|&u| u != self.config.units) {
            return Err(format!(
                "input layer shape {shape:?} does not match inputs = {} × units = {}",
                self.config.inputs, self.config.units
            ));
        }
        if self.output.shape() != shape.as_slice()
            || self.output.weights().len() != self.input.cells()
        {
            return Err(format!(
                "output network has shape {:?} and {} weights; the input layer needs {shape:?} and {}",
                self.output.shape(),
                self.output.weights().len(),
                self.input.cells()
            ));
        }
        if let Some(i) = self.output.weights().iter().position(|v| !v.is_finite()) {
            return Err(format!("output weight {i} is {}", self.output.weights()[i]));
        }
        for d in 0..self.input.dims() {
            if let Some(u) = self.input.weights(d).iter().position(|w| !w.is_finite()) {
                return Err(format!("input layer dimension {d} unit {u} is not finite"));
            }
        }
        if self.trial == 0 || self.trial == u32::MAX {
            return Err(format!(
                "trial = {}: must be in 1..{}",
                self.trial,
                u32::MAX
            ));
        }
        Ok(())
    }

    /// Readies a restored learner for a new trial: the eligibility trace is rebuilt from
    /// the configuration (empty) and any half-recorded trial is dropped, so a checkpoint
    /// written mid-trial does not credit that trial's firings to the next one.
    pub fn start_fresh_trial(&mut self) {
        self.trace = EligibilityTrace::new(
            self.input.cells(),
            self.config.base_eligibility,
            self.config.eligibility_decay,
        );
        self.recorded.clear();
    }
}

impl TrailerLearner for HougenLearner {
    fn act(&mut self, inputs: &[f64]) -> f64 {
        let cell = self.input.classify(inputs);
        self.trace.fire(cell);
        if self.config.learning && self.config.variant.learned_partition() {
            let dims = self.config.inputs;
            self.recorded
                .extend((0..dims).map(|d| inputs.get(d).copied().unwrap_or(0.0)));
        }
        let magnitude = self.config.steering_deg.to_radians();
        // Positive weight: steer right (clockwise, negative angle), as in the papers.
        if self.output.weight(cell) > 0.0 {
            -magnitude
        } else {
            magnitude
        }
    }

    fn end_trial(&mut self, outcome: TrialOutcome) {
        if self.config.learning {
            let t = self.trial;
            let schedule = self.config.neighbourhood_schedule();
            // Timeouts are punished like failures: the rig did not get there.
            let f = if outcome == TrialOutcome::Success {
                1.0
            } else {
                -1.0
            };
            self.output.reinforce(&self.trace, sigma(t), f);
            if self.config.variant.cooperative() {
                let width = if self.config.smoothing_follows_schedule {
                    self.config.smoothing_width.min(schedule.width(t))
                } else {
                    self.config.smoothing_width
                };
                self.output.smooth(beta(t), width);
            }
            if self.config.variant.learned_partition() {
                som::present_trial(
                    &mut self.input,
                    &self.recorded,
                    som::alpha(t),
                    schedule.width(t),
                );
            }
            self.trial = self.trial.saturating_add(1);
        }
        self.recorded.clear();
        self.trace.reset();
    }

    fn trial(&self) -> u32 {
        self.trial
    }

    fn set_learning(&mut self, on: bool) {
        self.config.learning = on;
        self.recorded.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn schedules_match_the_slides() {
        assert_eq!(sigma(1), 1.0);
        assert!((sigma(11) - 0.5).abs() < 1e-12);
        assert!((sigma(101) - 1.0 / 11.0).abs() < 1e-12);
        assert_eq!(beta(1), 0.5);
        assert!((beta(11) - 1.0 / 3.0).abs() < 1e-12);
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
        let e = HougenConfig {
            inputs: 4,
            ..HougenConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.starts_with("inputs"), "{e}");
    }

    #[test]
    fn variant_names_round_trip() {
        for v in HougenVariant::ALL {
            assert_eq!(v.as_str().parse::<HougenVariant>().unwrap(), v);
        }
        let e = "learned".parse::<HougenVariant>().unwrap_err();
        assert!(e.contains("learned-cooperative"), "{e}");
        let c: HougenConfig = toml::from_str("variant = \"fixed-individual\"").unwrap();
        assert_eq!(c.variant, HougenVariant::FixedIndividual);
    }

    fn learner(variant: HougenVariant) -> HougenLearner {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        HougenLearner::new(HougenConfig::of(variant, 6), &mut rng)
    }

    #[test]
    fn fixed_variants_keep_the_partition_and_learned_ones_move_it() {
        for v in HougenVariant::ALL {
            let mut l = learner(v);
            let before = l.input_layer().clone();
            for _ in 0..20 {
                l.act(&[0.3, -0.1]);
            }
            l.end_trial(TrialOutcome::Failure);
            assert_eq!(l.trial(), 2);
            assert_eq!(*l.input_layer() == before, !v.learned_partition(), "{v}");
        }
    }

    #[test]
    fn cooperative_smoothing_touches_cells_that_never_fired() {
        // One firing cell, failure: individual learning changes that cell only; the
        // cooperative variant also moves its neighbours.
        for v in [
            HougenVariant::FixedIndividual,
            HougenVariant::FixedCooperative,
        ] {
            let mut l = learner(v);
            let before = l.weights().to_vec();
            l.act(&[0.0, 0.0]);
            l.end_trial(TrialOutcome::Failure);
            let changed = before
                .iter()
                .zip(l.weights())
                .filter(|(a, b)| a != b)
                .count();
            if v.cooperative() {
                assert!(changed > 1, "{v}: {changed}");
            } else {
                assert_eq!(changed, 1, "{v}");
            }
        }
    }

    #[test]
    fn a_frozen_learner_changes_nothing() {
        let mut l = learner(HougenVariant::LearnedCooperative);
        l.set_learning(false);
        let before = l.clone();
        for _ in 0..30 {
            l.act(&[0.2, 0.1]);
        }
        l.end_trial(TrialOutcome::Success);
        assert_eq!(l.weights(), before.weights());
        assert_eq!(l.input_layer(), before.input_layer());
        assert_eq!(l.trial(), 1);
    }

    #[test]
    fn three_inputs_make_a_cube() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let cfg = HougenConfig {
            inputs: 3,
            ..HougenConfig::of(HougenVariant::LearnedCooperative, 6)
        };
        let mut l = HougenLearner::new(cfg, &mut rng);
        assert_eq!(l.weights().len(), 216);
        l.act(&[0.0, 0.1, -0.1]);
        l.end_trial(TrialOutcome::Failure);
        l.validate().unwrap();
    }

    #[test]
    fn validation_rejects_inconsistent_states() {
        let good = learner(HougenVariant::LearnedCooperative);
        good.validate().unwrap();
        let mut bad = good.clone();
        bad.trial = 0;
        assert!(bad.validate().unwrap_err().starts_with("trial = 0"));
        let mut bad = good.clone();
        bad.output = OutputNetwork::from_weights(&[5, 5], vec![0.1; 25]);
        let e = bad.validate().unwrap_err();
        assert!(e.contains("[5, 5]") && e.contains("[6, 6]"), "{e}");
        let mut bad = good.clone();
        bad.output = OutputNetwork::from_weights(&[6, 6], vec![f64::NAN; 36]);
        assert!(bad.validate().unwrap_err().contains("output weight 0"));
        let mut bad = good.clone();
        bad.config.units = 8;
        assert!(bad.validate().unwrap_err().contains("input layer shape"));
        let mut bad = good.clone();
        bad.config.eligibility_decay = 5.0;
        assert!(
            bad.validate()
                .unwrap_err()
                .starts_with("config: eligibility_decay")
        );
    }

    #[test]
    fn a_restored_learner_starts_with_an_empty_trace() {
        let mut l = learner(HougenVariant::LearnedCooperative);
        for _ in 0..5 {
            l.act(&[0.2, 0.0]);
        }
        // Saved mid-trial: firings and recorded inputs are pending.
        let mut restored = l.clone();
        restored.start_fresh_trial();
        assert!(restored.trace.values().iter().all(|e| *e == 0.0));
        assert!(restored.recorded.is_empty());
        assert_eq!(restored.weights(), l.weights());
    }

    #[test]
    fn extreme_widths_are_rejected_not_overflowed() {
        for (cfg, field) in [
            (
                HougenConfig {
                    neighbourhood_initial_width: 1e30,
                    ..HougenConfig::default()
                },
                "neighbourhood_initial_width",
            ),
            (
                HougenConfig {
                    initial_weight: 1e308,
                    ..HougenConfig::default()
                },
                "initial_weight",
            ),
            (
                HougenConfig {
                    smoothing_width: usize::MAX,
                    ..HougenConfig::default()
                },
                "smoothing_width",
            ),
        ] {
            assert!(cfg.validate().unwrap_err().starts_with(field), "{field}");
        }
    }

    #[test]
    fn checkpoint_round_trip_and_validation() {
        let mut l = learner(HougenVariant::LearnedCooperative);
        for _ in 0..10 {
            l.act(&[0.1, 0.05]);
        }
        l.end_trial(TrialOutcome::Success);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("learner.json");
        reflex_runtime::checkpoint::save(&path, &l).unwrap();
        let back: HougenLearner = reflex_runtime::checkpoint::load(&path).unwrap();
        assert_eq!(back, l);
        back.validate().unwrap();
        let info = reflex_runtime::checkpoint::info(&path).unwrap();
        assert_eq!((info.learner.as_str(), info.trials), ("hougen", 1));
    }
}
