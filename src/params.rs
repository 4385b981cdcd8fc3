//! Experiment parameters as users give them, their defaults, and the one place they are checked.
//! The command line and sweep files both fill an `ExperimentSpec` and call `build`; a
//! `ParamError` names the parameter, the value and what is allowed, and each front end adds where
//! the value came from (a flag, or a file, line and column).

use crate::affordances::Affordances;
use crate::engine::{Advice, Experiment, Learning, Method};
use crate::trainer::AdvicePolicy;
use std::fmt;

/// Defaults of the paper (§V-A) and of SPEC.md.
pub mod defaults {
    pub const ALPHA: f64 = 0.3;
    pub const GAMMA: f64 = 0.9;
    pub const EPSILON: f64 = 0.1;
    pub const MAX_STEPS: u32 = 10_000;
    pub const EPISODES: u32 = 1000;
    pub const RUNS: u64 = 100;
    pub const SEED: u64 = 1;
    /// L of the paper's consistency experiments.
    pub const FEEDBACK: f64 = 0.5;
    pub const CONSISTENCY: f64 = 1.0;
    /// η = 1: constant L.
    pub const DECAY: f64 = 1.0;
}

/// A parameter value that is not allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ParamError {
    /// The parameter's name as sweep files spell it (`max_steps`); flags are `--max-steps`.
    pub name: &'static str,
    pub value: String,
    pub allowed: String,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}: {}", self.name, self.value, self.allowed)
    }
}

impl ParamError {
    pub fn new(name: &'static str, value: impl fmt::Display, allowed: impl Into<String>) -> Self {
        ParamError {
            name,
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// The message with the parameter written as a command-line flag.
    pub fn as_flag(&self) -> String {
        format!(
            "--{} {}: {}",
            self.name.replace('_', "-"),
            self.value,
            self.allowed
        )
    }
}

/// Everything that defines what one run of an experiment does, before checking. The number of
/// runs is not part of it: runs are independent repetitions.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentSpec {
    pub method: Method,
    pub episodes: u32,
    pub seed: u64,
    pub alpha: f64,
    pub gamma: f64,
    pub epsilon: f64,
    pub max_steps: u32,
    /// `irl` only: L, C and η. `None` means the default; giving one for another method is an
    /// error, because it would silently do nothing.
    pub feedback: Option<f64>,
    pub consistency: Option<f64>,
    pub decay: Option<f64>,
}

impl Default for ExperimentSpec {
    fn default() -> Self {
        ExperimentSpec {
            method: Method::Aff,
            episodes: defaults::EPISODES,
            seed: defaults::SEED,
            alpha: defaults::ALPHA,
            gamma: defaults::GAMMA,
            epsilon: defaults::EPSILON,
            max_steps: defaults::MAX_STEPS,
            feedback: None,
            consistency: None,
            decay: None,
        }
    }
}

fn check(
    name: &'static str,
    value: f64,
    ok: impl Fn(f64) -> bool,
    allowed: &str,
) -> Result<(), ParamError> {
    if value.is_finite() && ok(value) {
        Ok(())
    } else {
        Err(ParamError::new(name, value, allowed))
    }
}

/// Checks the number of runs of an experiment.
pub fn check_runs(runs: u64) -> Result<(), ParamError> {
    if runs == 0 {
        Err(ParamError::new("runs", runs, "must be at least 1"))
    } else {
        Ok(())
    }
}

impl ExperimentSpec {
    /// The resolved L, C and η (defaults filled in) for `irl`.
    pub fn feedback_params(&self) -> (f64, f64, f64) {
        (
            self.feedback.unwrap_or(defaults::FEEDBACK),
            self.consistency.unwrap_or(defaults::CONSISTENCY),
            self.decay.unwrap_or(defaults::DECAY),
        )
    }

    /// Checks every value without building anything.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.episodes == 0 {
            return Err(ParamError::new("episodes", 0, "must be at least 1"));
        }
        if self.max_steps == 0 {
            return Err(ParamError::new("max_steps", 0, "must be at least 1"));
        }
        check(
            "alpha",
            self.alpha,
            |v| v > 0.0 && v <= 1.0,
            "the learning rate α must be in (0, 1]",
        )?;
        check(
            "gamma",
            self.gamma,
            |v| (0.0..=1.0).contains(&v),
            "the discount factor γ must be in [0, 1]",
        )?;
        check(
            "epsilon",
            self.epsilon,
            |v| (0.0..=1.0).contains(&v),
            "the exploration rate ε must be in [0, 1]",
        )?;
        let given = [
            ("feedback", self.feedback),
            ("consistency", self.consistency),
            ("decay", self.decay),
        ];
        if self.method != Method::Irl {
            if let Some((name, Some(v))) = given.iter().find(|(_, v)| v.is_some()) {
                return Err(ParamError::new(
                    name,
                    v,
                    format!(
                        "applies only to method irl (this experiment is {})",
                        self.method
                    ),
                ));
            }
            return Ok(());
        }
        let (l, c, eta) = self.feedback_params();
        check(
            "feedback",
            l,
            |v| (0.0..=1.0).contains(&v),
            "the probability of feedback L must be in [0, 1]",
        )?;
        check(
            "consistency",
            c,
            |v| (0.0..=1.0).contains(&v),
            "the consistency C must be in [0, 1]",
        )?;
        check(
            "decay",
            eta,
            |v| v > 0.0 && v <= 1.0,
            "the decay η of L must be in (0, 1] (1 keeps L constant)",
        )?;
        Ok(())
    }

    /// Checks every value and builds the experiment. `trainer_q` is the trainer's table (46 × 8)
    /// for `irl` with the built-in advisor; `None` for `irl` means an external advisor answers.
    /// Ignored for other methods.
    pub fn build(
        &self,
        affordances: Affordances,
        trainer_q: Option<&[f32]>,
    ) -> Result<Experiment, ParamError> {
        self.validate()?;
        let advice = if self.method == Method::Irl {
            let (feedback, consistency, decay) = self.feedback_params();
            Some(Advice {
                feedback,
                consistency,
                decay,
                policy: trainer_q.map(|q| AdvicePolicy::new(q, &affordances)),
            })
        } else {
            None
        };
        if self.method.uses_affordances() && affordances.mask(crate::task::INITIAL) == 0 {
            return Err(ParamError::new(
                "affordances",
                "a model that affords nothing in state 0",
                "the initial state needs at least one afforded action",
            ));
        }
        Ok(Experiment {
            method: self.method,
            episodes: self.episodes,
            seed: self.seed,
            max_steps: self.max_steps,
            learning: Learning {
                alpha: self.alpha as f32,
                gamma: self.gamma as f32,
                epsilon: self.epsilon,
            },
            affordances,
            advice,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn irl() -> ExperimentSpec {
        ExperimentSpec {
            method: Method::Irl,
            ..Default::default()
        }
    }

    #[test]
    fn out_of_range_values_name_the_parameter() {
        let cases = [
            (
                ExperimentSpec {
                    feedback: Some(1.5),
                    ..irl()
                },
                "feedback",
            ),
            (
                ExperimentSpec {
                    consistency: Some(-0.1),
                    ..irl()
                },
                "consistency",
            ),
            (
                ExperimentSpec {
                    decay: Some(0.0),
                    ..irl()
                },
                "decay",
            ),
            (
                ExperimentSpec {
                    alpha: 0.0,
                    ..Default::default()
                },
                "alpha",
            ),
            (
                ExperimentSpec {
                    gamma: f64::NAN,
                    ..Default::default()
                },
                "gamma",
            ),
            (
                ExperimentSpec {
                    epsilon: 1.01,
                    ..Default::default()
                },
                "epsilon",
            ),
            (
                ExperimentSpec {
                    episodes: 0,
                    ..Default::default()
                },
                "episodes",
            ),
            (
                ExperimentSpec {
                    max_steps: 0,
                    ..Default::default()
                },
                "max_steps",
            ),
            (
                ExperimentSpec {
                    feedback: Some(0.5),
                    ..Default::default()
                },
                "feedback",
            ),
        ];
        for (spec, name) in cases {
            let err = spec.validate().unwrap_err();
            assert_eq!(err.name, name, "{err}");
        }
        assert_eq!(
            ExperimentSpec {
                feedback: Some(1.5),
                ..irl()
            }
            .validate()
            .unwrap_err()
            .as_flag(),
            "--feedback 1.5: the probability of feedback L must be in [0, 1]"
        );
    }

    #[test]
    fn edges_of_the_ranges_are_allowed() {
        let spec = ExperimentSpec {
            feedback: Some(0.0),
            consistency: Some(1.0),
            decay: Some(1.0),
            alpha: 1.0,
            gamma: 0.0,
            epsilon: 0.0,
            ..irl()
        };
        spec.validate().unwrap();
    }
}
