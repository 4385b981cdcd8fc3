//! Training the affordance network: the configuration, restarts from new Nguyen–Widrow weights
//! when a run does not fit, the report of what each run did, and the error when none fits.

use super::Sample;
use super::fit::NetworkFit;
use super::lm::{InvalidSetting, LmReport, Settings, Stop, minimise};
use super::network::{Encoding, Network};
use crate::rng::mix64;
use crate::task::{ACTING_STATES, ACTIONS, FINAL};
use nalgebra::DVector;
use std::time::{Duration, Instant};

/// How to train. `Default` is the configuration of SPEC.md §3 as irlab uses it (the binary
/// encoding); `for_encoding` gives each encoding's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainConfig {
    /// The network's encoding: which inputs, units and output it has.
    pub encoding: Encoding,
    /// Seed of the first attempt's Nguyen–Widrow weights; later attempts derive theirs from it.
    pub seed: u64,
    /// Accepted Levenberg–Marquardt steps an attempt may take before it counts as failed.
    pub max_iterations: u32,
    /// An attempt stops once every pair is predicted exactly and the mean squared error,
    /// measured in states² (for `scaled`, the output's error times 23²), is below this. One that
    /// reaches a limit with every pair exact is kept all the same (see `train`).
    pub target_mse: f64,
    /// Damping μ of an attempt's first step.
    pub mu_initial: f64,
    /// Factor μ is multiplied by after an accepted step.
    pub mu_decrease: f64,
    /// Factor μ is multiplied by after a rejected step.
    pub mu_increase: f64,
    /// An attempt fails once μ exceeds this.
    pub mu_max: f64,
    /// Attempts (the first plus restarts) before training gives up.
    pub max_attempts: u32,
}

/// The default seed of the affordance network.
pub const DEFAULT_SEED: u64 = 20_170_101;

/// Most attempts a training may be asked for.
pub const MAX_ATTEMPTS: u32 = 1000;

impl Default for TrainConfig {
    fn default() -> TrainConfig {
        TrainConfig::for_encoding(Encoding::Binary)
    }
}

impl TrainConfig {
    /// The configuration irlab trains `encoding`'s network with. Both take the damping schedule
    /// of MATLAB's `trainlm`. The scaled network needs longer attempts and restarts: from seeds
    /// 1–10, 7 first attempts fit within 3000 iterations and no training needed more than 3
    /// attempts; at that rate all of 10 fail with a chance of about 6·10⁻⁶ (BENCHMARKS.md, "The
    /// affordance network in both encodings").
    pub const fn for_encoding(encoding: Encoding) -> TrainConfig {
        let (max_iterations, max_attempts) = match encoding {
            Encoding::Binary => (2000, 5),
            Encoding::Scaled => (3000, 10),
        };
        TrainConfig {
            encoding,
            seed: DEFAULT_SEED,
            max_iterations,
            target_mse: 1e-3,
            mu_initial: 1e-3,
            mu_decrease: 0.1,
            mu_increase: 10.0,
            mu_max: 1e10,
            max_attempts,
        }
    }

    /// The seed of attempt `attempt` (0-based): the configured seed itself for the first, so a
    /// one-attempt model is reproduced by `Network::nguyen_widrow(encoding, seed)`; for restarts
    /// `mix64(seed + mix64(attempt))`, distinct for distinct attempts.
    pub fn attempt_seed(&self, attempt: u32) -> u64 {
        if attempt == 0 {
            self.seed
        } else {
            mix64(self.seed.wrapping_add(mix64(attempt as u64)))
        }
    }

    fn lm_settings(&self) -> Settings {
        Settings {
            initial: self.mu_initial,
            decrease: self.mu_decrease,
            increase: self.mu_increase,
            max: self.mu_max,
            max_iterations: self.max_iterations,
        }
    }

    /// Checks every field, so that training ends; training calls this first.
    pub fn validate(&self) -> Result<(), TrainError> {
        let invalid = |setting, value: String, allowed: String| {
            Err(TrainError::InvalidConfig(InvalidSetting {
                setting,
                value,
                allowed,
            }))
        };
        if !(self.target_mse > 0.0 && self.target_mse.is_finite()) {
            return invalid(
                "target_mse",
                self.target_mse.to_string(),
                "a finite number above 0".into(),
            );
        }
        self.lm_settings()
            .check()
            .map_err(TrainError::InvalidConfig)?;
        if !(1..=MAX_ATTEMPTS).contains(&self.max_attempts) {
            return invalid(
                "max_attempts",
                self.max_attempts.to_string(),
                format!("between 1 and {MAX_ATTEMPTS}"),
            );
        }
        Ok(())
    }
}

/// What one attempt did.
#[derive(Debug, Clone, PartialEq)]
pub struct AttemptReport {
    /// 0 for the first attempt, 1 for the first restart, …
    pub attempt: u32,
    /// The seed of its initial weights.
    pub seed: u64,
    /// Every Levenberg–Marquardt step it tried and why it stopped, with errors in the
    /// network's output units.
    pub lm: LmReport,
    /// Training pairs predicted wrong at its end.
    pub wrong_pairs: usize,
    pub wall_time: Duration,
}

impl AttemptReport {
    /// Mean squared error after each iteration, in states².
    pub fn mse_per_iteration(&self, encoding: Encoding) -> Vec<f64> {
        let per_state = encoding.output_per_state().powi(2);
        self.lm
            .mse_per_iteration()
            .into_iter()
            .map(|e| e / per_state)
            .collect()
    }

    /// Mean squared error at the end, in states².
    pub fn final_mse(&self, encoding: Encoding) -> f64 {
        self.lm.final_mse() / encoding.output_per_state().powi(2)
    }
}

/// What a training did: its attempts in order (the last one is the result) and the total time.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainReport {
    /// The encoding of the network trained.
    pub encoding: Encoding,
    pub attempts: Vec<AttemptReport>,
    pub wall_time: Duration,
}

impl TrainReport {
    /// The attempt whose network was returned.
    pub fn last(&self) -> &AttemptReport {
        self.attempts
            .last()
            .expect("a training has at least one attempt")
    }

    /// Attempts after the first.
    pub fn restarts(&self) -> u32 {
        self.attempts.len() as u32 - 1
    }

    /// Iterations of the attempt whose network was returned.
    pub fn iterations(&self) -> u32 {
        self.last().lm.iterations()
    }

    /// Why the returned attempt stopped: `Stop::Solved`, or a limit reached with every pair
    /// already exact.
    pub fn stop(&self) -> Stop {
        self.last().lm.stop
    }

    /// Mean squared error of the returned network on the training pairs, in states².
    pub fn final_mse(&self) -> f64 {
        self.last().final_mse(self.encoding)
    }

    /// Mean squared error after each iteration of the returned attempt, in states².
    pub fn mse_per_iteration(&self) -> Vec<f64> {
        self.last().mse_per_iteration(self.encoding)
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrainError {
    #[error(
        "no training samples: the affordance network needs at least one (state, action, effect) triple"
    )]
    NoSamples,
    #[error(
        "sample {index} (state {state}, action {action}, effect {effect}) is not a triple of the task: states are 0..=44, actions 0..=7, effects -1 (failed) or 0..=45"
    )]
    InvalidSample {
        index: usize,
        state: u8,
        action: u8,
        effect: i8,
    },
    #[error(
        "the pair (state {state}, action {action}) appears twice in the training data (samples {first} and {second}); give each observed pair once"
    )]
    DuplicatePair {
        state: u8,
        action: u8,
        first: usize,
        second: usize,
    },
    #[error("invalid training configuration: {0}")]
    InvalidConfig(InvalidSetting),
    #[error(
        "the {} affordance network did not fit the {samples} training pairs in {attempts} attempt{} from seed {seed}: the best attempt ended ({stop}) with mean squared error {best_mse:.3e} states² and {wrong_pairs} pairs predicted wrong; try another seed, more attempts or a higher iteration limit", encoding.name(), if *attempts == 1 { "" } else { "s" }
    )]
    NotFitted {
        encoding: Encoding,
        samples: usize,
        attempts: u32,
        seed: u64,
        best_mse: f64,
        wrong_pairs: usize,
        stop: &'static str,
    },
}

/// Checks that `samples` are triples of the task, each pair at most once.
pub fn check_samples(samples: &[Sample]) -> Result<(), TrainError> {
    if samples.is_empty() {
        return Err(TrainError::NoSamples);
    }
    let mut seen = [[None::<usize>; ACTIONS]; ACTING_STATES];
    for (index, s) in samples.iter().enumerate() {
        if s.state as usize >= ACTING_STATES
            || s.action as usize >= ACTIONS
            || !(-1..=FINAL as i8).contains(&s.effect)
        {
            return Err(TrainError::InvalidSample {
                index,
                state: s.state,
                action: s.action,
                effect: s.effect,
            });
        }
        let slot = &mut seen[s.state as usize][s.action as usize];
        if let Some(first) = *slot {
            return Err(TrainError::DuplicatePair {
                state: s.state,
                action: s.action,
                first,
                second: index,
            });
        }
        *slot = Some(index);
    }
    Ok(())
}

/// Trains the network on `samples` (distinct pairs) by Levenberg–Marquardt from Nguyen–Widrow
/// weights, restarting from new weights until an attempt predicts every pair exactly, or
/// `max_attempts` attempts failed. An attempt runs until every pair is exact with a mean squared
/// error below the target; one that reaches its iteration or damping limit with every pair exact
/// but the error above the target is kept too: an exact fit, with less margin. (The scaled
/// network often gets there: a state is 1/23 of its output range.)
///
/// Single-threaded and deterministic: the same samples and configuration give bit-identical
/// weights on one machine. The matrix products pick their kernel (with or without FMA) from the
/// CPU at run time, so another CPU may round differently and take a different number of
/// iterations to an equally exact fit.
pub fn train(
    samples: &[Sample],
    config: &TrainConfig,
) -> Result<(Network, TrainReport), TrainError> {
    let start = Instant::now();
    config.validate()?;
    check_samples(samples)?;
    let encoding = config.encoding;
    let mut problem = NetworkFit::new(encoding, samples, config.target_mse);
    let mut attempts = Vec::new();
    for attempt in 0..config.max_attempts {
        let attempt_start = Instant::now();
        let seed = config.attempt_seed(attempt);
        let initial = Network::nguyen_widrow(encoding, seed);
        let mut params = DVector::from_column_slice(initial.weights());
        let lm = minimise(&mut problem, &mut params, &config.lm_settings());
        let network = Network::from_weights(encoding, params.as_slice().to_vec())
            .expect("the solver keeps the parameter count");
        let wrong_pairs = network.wrong_pairs(samples);
        let exact = lm.stop == Stop::Solved || wrong_pairs == 0;
        attempts.push(AttemptReport {
            attempt,
            seed,
            wrong_pairs,
            lm,
            wall_time: attempt_start.elapsed(),
        });
        if exact {
            let report = TrainReport {
                encoding,
                attempts,
                wall_time: start.elapsed(),
            };
            return Ok((network, report));
        }
    }
    let best = attempts
        .iter()
        .min_by(|a, b| {
            (a.wrong_pairs, a.lm.final_mse())
                .partial_cmp(&(b.wrong_pairs, b.lm.final_mse()))
                .unwrap_or(std::cmp::Ordering::Equal)
        })
        .expect("at least one attempt");
    Err(TrainError::NotFitted {
        encoding,
        samples: samples.len(),
        attempts: config.max_attempts,
        seed: config.seed,
        best_mse: best.final_mse(encoding),
        wrong_pairs: best.wrong_pairs,
        stop: best.lm.stop.describe(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::task_samples;
    use crate::task::ORACLE_MASKS;

    #[test]
    fn fits_all_360_pairs_of_the_task_exactly() {
        let samples = task_samples();
        let (network, report) = train(&samples, &TrainConfig::default()).unwrap();
        eprintln!(
            "all 360 pairs: {} attempts, {} iterations, {} trials, MSE {:.3e}, {:.2?}",
            report.attempts.len(),
            report.iterations(),
            report.last().lm.trials.len(),
            report.final_mse(),
            report.wall_time
        );
        assert_eq!(report.stop(), Stop::Solved);
        assert_eq!(network.wrong_pairs(&samples), 0);
        assert!(report.final_mse() < TrainConfig::default().target_mse);
        assert_eq!(network.affordance_masks(), ORACLE_MASKS);
        assert_eq!(network.next_states(), crate::task::NEXT);
    }

    #[test]
    fn same_seed_trains_bit_identical_weights() {
        let samples = &task_samples()[..60];
        let config = TrainConfig {
            seed: 77,
            ..TrainConfig::default()
        };
        let (a, report_a) = train(samples, &config).unwrap();
        let (b, report_b) = train(samples, &config).unwrap();
        let bits = |n: &Network| n.weights().iter().map(|w| w.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(report_a.last().lm, report_b.last().lm);
        let (c, _) = train(samples, &TrainConfig { seed: 78, ..config }).unwrap();
        assert_ne!(bits(&a), bits(&c));
    }

    #[test]
    fn gives_up_after_the_attempts_with_the_numbers() {
        let samples = task_samples();
        let config = TrainConfig {
            max_iterations: 3,
            max_attempts: 2,
            ..TrainConfig::default()
        };
        let err = train(&samples, &config).unwrap_err();
        let TrainError::NotFitted {
            samples: n,
            attempts,
            wrong_pairs,
            best_mse,
            ..
        } = err
        else {
            panic!("{err}")
        };
        assert_eq!((n, attempts), (360, 2));
        assert!(wrong_pairs > 0 && best_mse > 0.0);
        let msg = err.to_string();
        assert!(
            msg.contains("2 attempts") && msg.contains("iteration limit"),
            "{msg}"
        );
        assert!(
            msg.contains(&format!("{wrong_pairs} pairs predicted wrong")),
            "{msg}"
        );
        // Restart seeds differ from each other and from the configured seed.
        let seeds: Vec<u64> = (0..5).map(|a| config.attempt_seed(a)).collect();
        assert_eq!(seeds[0], config.seed);
        for i in 0..5 {
            for j in 0..i {
                assert_ne!(seeds[i], seeds[j]);
            }
        }
    }

    #[test]
    fn refuses_bad_samples_and_configurations() {
        let ok = Sample::from_task(0, 0);
        assert_eq!(
            train(&[], &TrainConfig::default()).unwrap_err(),
            TrainError::NoSamples
        );
        for bad in [
            Sample { state: 45, ..ok },
            Sample { action: 8, ..ok },
            Sample { effect: 46, ..ok },
            Sample { effect: -2, ..ok },
        ] {
            let err = train(&[ok, bad], &TrainConfig::default()).unwrap_err();
            assert!(
                matches!(err, TrainError::InvalidSample { index: 1, .. }),
                "{err}"
            );
        }
        let err = train(&[ok, Sample::from_task(3, 2), ok], &TrainConfig::default()).unwrap_err();
        assert!(err.to_string().contains("samples 0 and 2"), "{err}");
        for config in [
            TrainConfig {
                mu_decrease: 1.0,
                ..TrainConfig::default()
            },
            TrainConfig {
                mu_increase: 0.5,
                ..TrainConfig::default()
            },
            TrainConfig {
                target_mse: 0.0,
                ..TrainConfig::default()
            },
            TrainConfig {
                max_attempts: 0,
                ..TrainConfig::default()
            },
            TrainConfig {
                max_attempts: MAX_ATTEMPTS + 1,
                ..TrainConfig::default()
            },
            TrainConfig {
                mu_max: f64::INFINITY,
                ..TrainConfig::default()
            },
            TrainConfig {
                target_mse: f64::NAN,
                ..TrainConfig::for_encoding(Encoding::Scaled)
            },
        ] {
            let err = train(&[ok], &config).unwrap_err();
            assert!(
                err.to_string()
                    .starts_with("invalid training configuration"),
                "{err}"
            );
        }
    }
}
