//! Training runs, frozen evaluation and learning curves.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use reflex_learners::partition::InputLayer;
use reflex_learners::{HougenConfig, HougenLearner, TrailerLearner};
use reflex_runtime::samples::TrialOutcome;
use reflex_trailer::TrailerConfig;

use crate::episode::{TrailerLoop, TrialRecord};
use crate::parallel::derive_seed;

/// One training setup: a world, a learner and a trial budget per run.
#[derive(Debug, Clone, Serialize)]
pub struct TrainingSpec {
    /// The world, including its start distribution.
    pub world: TrailerConfig,
    /// The learner.
    pub learner: HougenConfig,
    /// Trials per run.
    pub trials: usize,
}

/// What one training run produced.
#[derive(Debug, Clone)]
pub struct TrainingRun {
    /// Every trial, in order.
    pub records: Vec<TrialRecord>,
    /// The learner after the last trial.
    pub learner: HougenLearner,
    /// The input layer after each requested number of trials (0 = before training).
    pub snapshots: Vec<(usize, InputLayer)>,
    /// Pull-forward starts that fell back to a uniform draw.
    pub pull_forward_fallbacks: u32,
}

/// Runs one independent training run: run `run` of a batch seeded with `seed`. The learner
/// and the world draw from separate streams derived from both.
pub fn train(spec: &TrainingSpec, seed: u64, run: u64, snapshot_at: &[usize]) -> TrainingRun {
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, run, "learner"));
    let mut learner = HougenLearner::new(spec.learner.clone(), &mut rng);
    let mut lp = TrailerLoop::new(
        spec.world.clone(),
        derive_seed(seed, run, "world"),
        spec.learner.throttle,
    );
    let mut snapshots = Vec::new();
    let mut records = Vec::with_capacity(spec.trials);
    for t in 0..spec.trials {
        if snapshot_at.contains(&t) {
            snapshots.push((t, learner.input_layer().clone()));
        }
        records.push(lp.run_trial(&mut learner));
    }
    if snapshot_at.contains(&spec.trials) {
        snapshots.push((spec.trials, learner.input_layer().clone()));
    }
    TrainingRun {
        records,
        learner,
        snapshots,
        pull_forward_fallbacks: lp.pull_forward_fallbacks(),
    }
}

/// A frozen learner's test result.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// Episodes run.
    pub episodes: usize,
    /// Episodes that reached the goal.
    pub successes: usize,
    /// `successes / episodes`.
    pub success_rate: f64,
}

/// Tests a copy of `learner` with learning switched off on `episodes` trials of `world`,
/// whose starts come from `world_seed`.
pub fn evaluate(
    learner: &dyn FrozenCopy,
    world: &TrailerConfig,
    episodes: usize,
    world_seed: u64,
) -> Evaluation {
    let mut frozen = learner.frozen_copy();
    let mut lp = TrailerLoop::new(world.clone(), world_seed, learner.throttle());
    let successes = (0..episodes)
        .filter(|_| lp.run_trial(frozen.as_mut()).success())
        .count();
    Evaluation {
        episodes,
        successes,
        success_rate: successes as f64 / episodes.max(1) as f64,
    }
}

/// A learner that can hand out a frozen copy of itself for testing.
pub trait FrozenCopy {
    /// A copy with learning switched off.
    fn frozen_copy(&self) -> Box<dyn TrailerLearner>;
    /// The drive command the learner trained with.
    fn throttle(&self) -> f64;
}

impl FrozenCopy for HougenLearner {
    fn frozen_copy(&self) -> Box<dyn TrailerLearner> {
        let mut copy = self.clone();
        copy.set_learning(false);
        Box::new(copy)
    }
    fn throttle(&self) -> f64 {
        self.config().throttle
    }
}

/// Completely random control: ±steering chosen by a coin flip every tick (the paper's
/// "completely random control", whose success rate it found to be zero).
#[derive(Debug, Clone)]
pub struct RandomSteering {
    rng: ChaCha8Rng,
    steering: f64,
}

impl RandomSteering {
    /// Bang-bang random steering of ±`steering_deg`.
    pub fn new(seed: u64, steering_deg: f64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            steering: steering_deg.to_radians(),
        }
    }
}

impl TrailerLearner for RandomSteering {
    fn act(&mut self, _inputs: &[f64]) -> f64 {
        if self.rng.random::<bool>() {
            self.steering
        } else {
            -self.steering
        }
    }
    fn end_trial(&mut self, _outcome: TrialOutcome) {}
    fn trial(&self) -> u32 {
        1
    }
    fn set_learning(&mut self, _on: bool) {}
}

/// The average success rate per trial over independent runs (the papers' figures).
#[derive(Debug, Clone, Serialize)]
pub struct LearningCurve {
    /// What was trained.
    pub label: String,
    /// Runs averaged.
    pub runs: usize,
    /// Success rate (0–1) of trial T+1 at index T, averaged over runs.
    pub success: Vec<f64>,
}

/// Half-width of the window [`LearningCurve::at`] averages over: one run's per-trial
/// outcome is 0 or 1, so a single trial of a 100-run average still has ±5% noise.
pub const WINDOW_HALF_WIDTH: usize = 10;

impl LearningCurve {
    /// Averages the runs' outcomes per trial.
    pub fn from_runs(label: impl Into<String>, runs: &[Vec<TrialRecord>]) -> Self {
        let trials = runs.iter().map(Vec::len).min().unwrap_or(0);
        let success = (0..trials)
            .map(|t| {
                runs.iter().filter(|r| r[t].success()).count() as f64 / runs.len().max(1) as f64
            })
            .collect();
        Self {
            label: label.into(),
            runs: runs.len(),
            success,
        }
    }

    /// Trials in the curve.
    pub fn trials(&self) -> usize {
        self.success.len()
    }

    /// The success rate around trial `trial` (from 1): the mean over trials
    /// `trial − 10 ..= trial + 10`, clipped to the curve.
    pub fn at(&self, trial: usize) -> f64 {
        let n = self.success.len();
        if n == 0 {
            return 0.0;
        }
        let centre = trial.clamp(1, n) - 1;
        let lo = centre.saturating_sub(WINDOW_HALF_WIDTH);
        let hi = (centre + WINDOW_HALF_WIDTH).min(n - 1);
        self.success[lo..=hi].iter().sum::<f64>() / (hi - lo + 1) as f64
    }

    /// The ultimate success rate: the mean over the last 50 trials.
    pub fn ultimate(&self) -> f64 {
        let n = self.success.len();
        let lo = n.saturating_sub(50);
        if n == 0 {
            return 0.0;
        }
        self.success[lo..].iter().sum::<f64>() / (n - lo) as f64
    }

    /// The first trial (from 1) at which [`LearningCurve::at`] reaches `rate`.
    pub fn trials_to(&self, rate: f64) -> Option<usize> {
        (1..=self.success.len()).find(|&t| self.at(t) >= rate)
    }

    /// Points for a chart: (trial, success %).
    pub fn points(&self) -> Vec<(f64, f64)> {
        self.success
            .iter()
            .enumerate()
            .map(|(i, s)| ((i + 1) as f64, 100.0 * s))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(success: bool) -> TrialRecord {
        TrialRecord {
            trial: 1,
            outcome: if success {
                TrialOutcome::Success
            } else {
                TrialOutcome::Failure
            },
            ticks: 1,
            start_goal_angle: 0.0,
            start_hitch_angle: 0.0,
        }
    }

    #[test]
    fn curve_averages_runs_per_trial_and_windows() {
        let a: Vec<_> = (0..40).map(|t| record(t >= 20)).collect();
        let b: Vec<_> = (0..40).map(|t| record(t >= 30)).collect();
        let c = LearningCurve::from_runs("x", &[a, b]);
        assert_eq!(c.trials(), 40);
        assert_eq!(c.success[0], 0.0);
        assert_eq!(c.success[25], 0.5);
        assert_eq!(c.success[35], 1.0);
        // Fewer than 50 trials: the whole curve, (10·0.5 + 10·1)/40.
        assert_eq!(c.ultimate(), 0.375);
        // Trial 1: mean of trials 1..=11, all zero.
        assert_eq!(c.at(1), 0.0);
        // Trial 40: trials 30..=40: 11 values; trial 30 (index 29) is 0.5, the rest 1.
        assert!((c.at(40) - (0.5 + 10.0) / 11.0).abs() < 1e-12);
        assert_eq!(c.trials_to(0.99), None);
        assert!(c.trials_to(0.5).is_some());
    }

    #[test]
    fn training_is_reproducible_and_evaluation_is_frozen() {
        let spec = TrainingSpec {
            world: TrailerConfig::default(),
            learner: HougenConfig::default(),
            trials: 30,
        };
        let a = train(&spec, 3, 0, &[0, 30]);
        let b = train(&spec, 3, 0, &[0, 30]);
        assert_eq!(a.records, b.records);
        assert_eq!(a.snapshots.len(), 2);
        assert_ne!(a.snapshots[0].1, a.snapshots[1].1, "the partition learned");
        let e1 = evaluate(&a.learner, &spec.world, 20, 9);
        let e2 = evaluate(&a.learner, &spec.world, 20, 9);
        assert_eq!(
            e1.successes, e2.successes,
            "a frozen learner is deterministic"
        );
        // The copy evaluate runs does not learn: its trial counter stays put.
        let mut copy = a.learner.frozen_copy();
        let mut lp = TrailerLoop::new(spec.world.clone(), 9, -1.0);
        for _ in 0..5 {
            lp.run_trial(copy.as_mut());
        }
        assert_eq!(copy.trial(), a.learner.trial());
        assert_eq!(a.learner.trial(), 31);
    }
}
