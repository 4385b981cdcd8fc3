//! Experiment parameters as users give them, their defaults, and the one place they are checked.
//!
//! `PARAMS` is the one list of the parameters of an experiment: their names (as sweep files,
//! job messages, manifests and Python spell them; flags are `--name-with-dashes`), kinds and
//! help. The command line, sweep files, job messages and Python all fill an `ExperimentSpec`
//! through `ExperimentSpec::set` and call `build`; a `ParamError` names the parameter, the value
//! and what is allowed, and each front end adds where the value came from (a flag, or a file,
//! line and column). `ExperimentSpec::entries` gives back every parameter that applies, resolved,
//! for the records (`run.toml`, `sweep.toml`, `points.csv`, job messages, rerun commands).

use crate::affordances::Affordances;
use crate::engine::{Advice, Experiment, Learning, Method, Update};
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

/// A value as sweep files, job messages and Python give it.
pub type Value = toml::Value;

/// Which reading of the paper sets the learning rules that its text leaves loose (SPEC.md §2b).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub enum Reading {
    /// The paper's text: Q starts in [0, 1), failure is a SARSA update toward −1.
    #[default]
    Text,
    /// The authors' implementation: Q starts in [0, 0.01), failure sets Q(s, a) to −0.1.
    Authors,
}

impl Reading {
    pub const ALL: [Reading; 2] = [Reading::Text, Reading::Authors];

    pub const fn name(self) -> &'static str {
        match self {
            Reading::Text => "text",
            Reading::Authors => "authors",
        }
    }

    pub fn from_name(name: &str) -> Option<Reading> {
        Reading::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The rules this reading sets.
    pub const fn rules(self) -> Rules {
        match self {
            Reading::Text => Rules {
                q_init_max: 1.0,
                failure_q: None,
                update: Update::Sarsa,
            },
            Reading::Authors => Rules {
                q_init_max: 0.01,
                failure_q: Some(-0.1),
                update: Update::Sarsa,
            },
        }
    }
}

impl fmt::Display for Reading {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The learning rules a reading presets; each can be given on its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rules {
    /// Q of the acting states starts uniform in [0, q_init_max).
    pub q_init_max: f64,
    /// Entering the failed state sets Q(s, a) to this instead of the update.
    pub failure_q: Option<f64>,
    pub update: Update,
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
        format!("{} {}: {}", flag(self.name), self.value, self.allowed)
    }
}

/// A parameter's command-line flag: `max_steps` → `--max-steps`.
pub fn flag(name: &str) -> String {
    format!("--{}", name.replace('_', "-"))
}

/// A key that names no parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("unknown parameter {key}{hint} (allowed: {allowed})")]
pub struct UnknownParam {
    pub key: String,
    /// "; did you mean …?" when a parameter is spelled alike.
    pub hint: String,
    pub allowed: String,
}

/// What `ExperimentSpec::set` refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetError {
    #[error(transparent)]
    Unknown(#[from] UnknownParam),
    #[error(transparent)]
    Value(#[from] ParamError),
}

/// The kind of value a parameter takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// A real number (integers are accepted).
    Number,
    /// A whole number in `min..=max`.
    Integer { min: u64, max: u64 },
    /// One of these names.
    Choice(&'static [&'static str]),
}

/// One parameter of an experiment.
#[derive(Debug, Clone, Copy)]
pub struct Param {
    /// As sweep files spell it.
    pub name: &'static str,
    pub kind: Kind,
    /// What it means and its default, for `--help` and the documentation.
    pub help: &'static str,
    /// Sweep files may give it per point (the top-level `runs` and `seed` are not).
    pub per_point: bool,
}

const METHODS: &[&str] = &["rl", "aff", "irl"];
const READINGS: &[&str] = &["text", "authors"];
const UPDATES: &[&str] = &["sarsa", "q-learning"];

/// Every parameter of an experiment, in the order records list them.
pub const PARAMS: &[Param] = &[
    Param {
        name: "method",
        kind: Kind::Choice(METHODS),
        help: "rl (classic SARSA), aff (SARSA over the afforded actions) or irl (aff with a trainer's advice)",
        per_point: true,
    },
    Param {
        name: "episodes",
        kind: Kind::Integer {
            min: 1,
            max: u32::MAX as u64,
        },
        help: "Episodes per run [default: 1000]",
        per_point: true,
    },
    Param {
        name: "seed",
        kind: Kind::Integer {
            min: 0,
            max: i64::MAX as u64,
        },
        help: "Seed of the experiment; run r draws from a stream derived from (seed, r) [default: 1]",
        per_point: false,
    },
    Param {
        name: "alpha",
        kind: Kind::Number,
        help: "Learning rate α, in (0, 1] [default: 0.3]",
        per_point: true,
    },
    Param {
        name: "gamma",
        kind: Kind::Number,
        help: "Discount factor γ, in [0, 1] [default: 0.9]",
        per_point: true,
    },
    Param {
        name: "epsilon",
        kind: Kind::Number,
        help: "Exploration rate ε, in [0, 1] [default: 0.1]",
        per_point: true,
    },
    Param {
        name: "max_steps",
        kind: Kind::Integer {
            min: 1,
            max: u32::MAX as u64,
        },
        help: "Actions after which an episode is truncated [default: 10000]",
        per_point: true,
    },
    Param {
        name: "reading",
        kind: Kind::Choice(READINGS),
        help: "Which reading of the paper sets q_init_max, failure_q and update: text (Q0 in [0, 1), SARSA toward −1 on failure) or authors (Q0 in [0, 0.01), Q(s, a) := −0.1 on failure); SPEC.md §2b [default: text]",
        per_point: true,
    },
    Param {
        name: "q_init_max",
        kind: Kind::Number,
        help: "Q-values of the regular states start uniform in [0, q_init_max), > 0 [default: from --reading: 1 or 0.01]",
        per_point: true,
    },
    Param {
        name: "failure_q",
        kind: Kind::Number,
        help: "Reaching the failed state sets Q(s, a) to this value instead of the update [default: from --reading: unset or -0.1]",
        per_point: true,
    },
    Param {
        name: "update",
        kind: Kind::Choice(UPDATES),
        help: "Target of the update: sarsa (Q(s', a')) or q-learning (max over the allowed actions of Q(s', ·)) [default: sarsa]",
        per_point: true,
    },
    Param {
        name: "feedback",
        kind: Kind::Number,
        help: "irl: probability of feedback L, in [0, 1] [default: 0.5]",
        per_point: true,
    },
    Param {
        name: "consistency",
        kind: Kind::Number,
        help: "irl: consistency C of the trainer, in [0, 1] [default: 1]",
        per_point: true,
    },
    Param {
        name: "decay",
        kind: Kind::Number,
        help: "irl: decay η of L per episode, in (0, 1] [default: 1, constant L]",
        per_point: true,
    },
];

/// The parameter called `name`, if any.
pub fn param(name: &str) -> Option<&'static Param> {
    PARAMS.iter().find(|p| p.name == name)
}

/// The error for a key that is not a parameter, with the closest name as a hint.
pub fn unknown_param(key: &str, allowed: &[&str]) -> UnknownParam {
    let hint = allowed
        .iter()
        .min_by_key(|k| strsim::levenshtein(k, key))
        .filter(|k| strsim::levenshtein(k, key) <= 3)
        .map(|k| format!("; did you mean {k}?"))
        .unwrap_or_default();
    UnknownParam {
        key: key.to_string(),
        hint,
        allowed: allowed.join(", "),
    }
}

/// Everything that defines what one run of an experiment does, before checking. The number of
/// runs is not part of it: runs are independent repetitions. `None` means "not given": the
/// default applies, and giving a value to a parameter that does not apply is an error, because
/// it would silently do nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentSpec {
    pub method: Method,
    pub episodes: u32,
    pub seed: u64,
    pub alpha: f64,
    pub gamma: f64,
    pub epsilon: f64,
    pub max_steps: u32,
    pub reading: Reading,
    pub q_init_max: Option<f64>,
    pub failure_q: Option<f64>,
    pub update: Option<Update>,
    /// `irl` only: L, C and η.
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
            reading: Reading::Text,
            q_init_max: None,
            failure_q: None,
            update: None,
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

/// The text of a value for messages: strings without quotes.
fn shown(value: &Value) -> String {
    match value {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A choice value: one of `names`.
fn choice<'a>(name: &'static str, value: &'a Value, names: &[&str]) -> Result<&'a str, ParamError> {
    match value.as_str() {
        Some(s) if names.contains(&s) => Ok(s),
        Some(s) => Err(ParamError::new(
            name,
            s,
            format!("allowed: {}", names.join(", ")),
        )),
        None => Err(ParamError::new(
            name,
            shown(value),
            format!("expected one of {}", names.join(", ")),
        )),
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

    /// The learning rules: the reading's, overridden by any given explicitly.
    pub fn rules(&self) -> Rules {
        let preset = self.reading.rules();
        Rules {
            q_init_max: self.q_init_max.unwrap_or(preset.q_init_max),
            failure_q: self.failure_q.or(preset.failure_q),
            update: self.update.unwrap_or(preset.update),
        }
    }

    /// Sets parameter `name` from a value as a sweep file, a job message or Python gives it:
    /// numbers for numbers (integers accepted), integers for counts, names for choices.
    /// Ranges are checked by `validate`.
    pub fn set(&mut self, name: &str, value: &Value) -> Result<(), SetError> {
        let names: Vec<&str> = PARAMS.iter().map(|p| p.name).collect();
        let Some(p) = param(name) else {
            return Err(unknown_param(name, &names).into());
        };
        let name = p.name;
        let number = || -> Result<f64, ParamError> {
            match value {
                Value::Float(f) => Ok(*f),
                Value::Integer(i) => Ok(*i as f64),
                other => Err(ParamError::new(name, shown(other), "expected a number")),
            }
        };
        let integer = || -> Result<u64, ParamError> {
            let Kind::Integer { min, max } = p.kind else {
                unreachable!("{name} is an integer parameter")
            };
            match value {
                Value::Integer(i) if *i >= 0 && (*i as u64) >= min && (*i as u64) <= max => {
                    Ok(*i as u64)
                }
                Value::Integer(i) => Err(ParamError::new(
                    name,
                    i,
                    format!("must be between {min} and {max}"),
                )),
                other => Err(ParamError::new(name, shown(other), "expected an integer")),
            }
        };
        match name {
            "method" => {
                self.method = Method::from_name(choice(name, value, METHODS)?).expect("listed")
            }
            "episodes" => self.episodes = integer()? as u32,
            "seed" => self.seed = integer()?,
            "alpha" => self.alpha = number()?,
            "gamma" => self.gamma = number()?,
            "epsilon" => self.epsilon = number()?,
            "max_steps" => self.max_steps = integer()? as u32,
            "reading" => {
                self.reading = Reading::from_name(choice(name, value, READINGS)?).expect("listed")
            }
            "q_init_max" => self.q_init_max = Some(number()?),
            "failure_q" => self.failure_q = Some(number()?),
            "update" => {
                self.update =
                    Some(Update::from_name(choice(name, value, UPDATES)?).expect("listed"))
            }
            "feedback" => self.feedback = Some(number()?),
            "consistency" => self.consistency = Some(number()?),
            "decay" => self.decay = Some(number()?),
            _ => unreachable!("every parameter of PARAMS is handled"),
        }
        Ok(())
    }

    /// Sets a parameter from its text, as a flag gives it, by the parameter's kind.
    pub fn set_text(&mut self, name: &str, text: &str) -> Result<(), SetError> {
        let value = match param(name).map(|p| p.kind) {
            Some(Kind::Number) => match text.parse::<f64>() {
                Ok(v) => Value::Float(v),
                Err(_) => {
                    return Err(ParamError::new(
                        param(name).expect("known").name,
                        text,
                        "expected a number",
                    )
                    .into());
                }
            },
            Some(Kind::Integer { .. }) => match text.parse::<i64>() {
                Ok(v) => Value::Integer(v),
                Err(_) => {
                    return Err(ParamError::new(
                        param(name).expect("known").name,
                        text,
                        "expected a whole number",
                    )
                    .into());
                }
            },
            Some(Kind::Choice(_)) | None => Value::String(text.to_string()),
        };
        self.set(name, &value)
    }

    /// Forgets a given value: the parameter is back to "not given".
    pub fn clear(&mut self, name: &str) {
        let default = ExperimentSpec::default();
        match name {
            "q_init_max" => self.q_init_max = None,
            "failure_q" => self.failure_q = None,
            "update" => self.update = None,
            "feedback" => self.feedback = None,
            "consistency" => self.consistency = None,
            "decay" => self.decay = None,
            "reading" => self.reading = default.reading,
            "alpha" => self.alpha = default.alpha,
            "gamma" => self.gamma = default.gamma,
            "epsilon" => self.epsilon = default.epsilon,
            "max_steps" => self.max_steps = default.max_steps,
            _ => {}
        }
    }

    /// Whether parameter `name` has an effect in this experiment; `Err` says why not.
    pub fn applies(&self, name: &str) -> Result<(), String> {
        match name {
            "feedback" | "consistency" | "decay" if self.method != Method::Irl => Err(format!(
                "applies only to method irl (this experiment is {})",
                self.method
            )),
            _ => Ok(()),
        }
    }

    /// Whether a value was given for `name` (parameters with plain defaults always count as
    /// given: they apply to every experiment).
    fn is_given(&self, name: &str) -> bool {
        match name {
            "q_init_max" => self.q_init_max.is_some(),
            "failure_q" => self.failure_q.is_some(),
            "update" => self.update.is_some(),
            "feedback" => self.feedback.is_some(),
            "consistency" => self.consistency.is_some(),
            "decay" => self.decay.is_some(),
            _ => true,
        }
    }

    /// Every parameter that applies to this experiment, resolved (defaults and the reading's
    /// presets filled in), in `PARAMS` order. `failure_q` is left out when no value applies.
    pub fn entries(&self) -> Vec<(&'static str, Value)> {
        let rules = self.rules();
        let (l, c, eta) = self.feedback_params();
        let mut out = Vec::new();
        for p in PARAMS {
            if self.applies(p.name).is_err() {
                continue;
            }
            let value = match p.name {
                "method" => Value::from(self.method.name()),
                "episodes" => Value::from(self.episodes as i64),
                "seed" => Value::from(self.seed as i64),
                "alpha" => Value::from(self.alpha),
                "gamma" => Value::from(self.gamma),
                "epsilon" => Value::from(self.epsilon),
                "max_steps" => Value::from(self.max_steps as i64),
                "reading" => Value::from(self.reading.name()),
                "q_init_max" => Value::from(rules.q_init_max),
                "failure_q" => match rules.failure_q {
                    Some(v) => Value::from(v),
                    None => continue,
                },
                "update" => Value::from(rules.update.name()),
                "feedback" => Value::from(l),
                "consistency" => Value::from(c),
                "decay" => Value::from(eta),
                _ => unreachable!("every parameter of PARAMS is handled"),
            };
            out.push((p.name, value));
        }
        out
    }

    /// Checks every value without building anything: each in its range, and none given that
    /// does not apply.
    pub fn validate(&self) -> Result<(), ParamError> {
        for p in PARAMS {
            if let Err(why) = self.applies(p.name)
                && self.is_given(p.name)
            {
                let value = match p.name {
                    "feedback" => self.feedback,
                    "consistency" => self.consistency,
                    "decay" => self.decay,
                    _ => None,
                };
                return Err(ParamError::new(
                    p.name,
                    value.map_or_else(|| "given".to_string(), |v| v.to_string()),
                    why,
                ));
            }
        }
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
        if let Some(v) = self.q_init_max {
            // f32 must hold it without overflow, and Q-values a multiple of it.
            check(
                "q_init_max",
                v,
                |v| v > 0.0 && v <= 1e30,
                "the initial Q-values' upper bound must be a number in (0, 1e30]",
            )?;
        }
        if let Some(v) = self.failure_q {
            check(
                "failure_q",
                v,
                |v| v.abs() <= 1e30,
                "the Q-value set on failure must be a number in [-1e30, 1e30]",
            )?;
        }
        if self.method != Method::Irl {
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
        let rules = self.rules();
        Ok(Experiment {
            method: self.method,
            episodes: self.episodes,
            seed: self.seed,
            max_steps: self.max_steps,
            learning: Learning {
                alpha: self.alpha as f32,
                gamma: self.gamma as f32,
                epsilon: self.epsilon,
                q_init_max: rules.q_init_max as f32,
                failure_q: rules.failure_q.map(|v| v as f32),
                update: rules.update,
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
            (
                ExperimentSpec {
                    q_init_max: Some(0.0),
                    ..Default::default()
                },
                "q_init_max",
            ),
            (
                ExperimentSpec {
                    q_init_max: Some(f64::INFINITY),
                    ..Default::default()
                },
                "q_init_max",
            ),
            (
                ExperimentSpec {
                    failure_q: Some(f64::NAN),
                    ..Default::default()
                },
                "failure_q",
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
            q_init_max: Some(1e30),
            failure_q: Some(-1e30),
            ..irl()
        };
        spec.validate().unwrap();
    }

    #[test]
    fn a_reading_presets_the_rules_and_explicit_values_override_them() {
        let authors = ExperimentSpec {
            reading: Reading::Authors,
            ..Default::default()
        };
        assert_eq!(
            authors.rules(),
            Rules {
                q_init_max: 0.01,
                failure_q: Some(-0.1),
                update: Update::Sarsa
            }
        );
        let text = ExperimentSpec::default();
        assert_eq!(text.rules(), Reading::Text.rules());
        let mixed = ExperimentSpec {
            q_init_max: Some(0.5),
            update: Some(Update::QLearning),
            ..authors.clone()
        };
        assert_eq!(
            mixed.rules(),
            Rules {
                q_init_max: 0.5,
                failure_q: Some(-0.1),
                update: Update::QLearning
            }
        );
        let exp = mixed.build(Affordances::oracle(), None).unwrap();
        assert_eq!(exp.learning.q_init_max, 0.5);
        assert_eq!(exp.learning.failure_q, Some(-0.1f32));
        assert_eq!(exp.learning.update, Update::QLearning);
        // The records name the reading and the resolved values.
        let entries = mixed.entries();
        let get = |k: &str| {
            entries
                .iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.clone())
        };
        assert_eq!(get("reading"), Some(Value::from("authors")));
        assert_eq!(get("q_init_max"), Some(Value::from(0.5)));
        assert_eq!(get("failure_q"), Some(Value::from(-0.1)));
        assert_eq!(get("update"), Some(Value::from("q-learning")));
        assert_eq!(text.entries().iter().find(|(n, _)| *n == "failure_q"), None);
    }

    #[test]
    fn set_parses_by_kind_and_refuses_what_does_not_fit() {
        let mut spec = ExperimentSpec::default();
        spec.set("alpha", &Value::from(1)).unwrap();
        assert_eq!(spec.alpha, 1.0);
        spec.set_text("update", "q-learning").unwrap();
        assert_eq!(spec.update, Some(Update::QLearning));
        spec.set_text("episodes", "7").unwrap();
        assert_eq!(spec.episodes, 7);
        let e = spec.set("reading", &Value::from("paper")).unwrap_err();
        assert_eq!(e.to_string(), "reading = paper: allowed: text, authors");
        let e = spec.set("episodes", &Value::from(0)).unwrap_err();
        assert!(e.to_string().contains("between 1 and"), "{e}");
        let e = spec.set("alpha", &Value::from("fast")).unwrap_err();
        assert_eq!(e.to_string(), "alpha = fast: expected a number");
        let e = spec.set("q_init_mx", &Value::from(1)).unwrap_err();
        assert!(e.to_string().contains("did you mean q_init_max"), "{e}");
        let e = spec.set_text("max_steps", "many").unwrap_err();
        assert!(e.to_string().contains("whole number"), "{e}");
    }

    #[test]
    fn every_entry_sets_back_to_the_same_experiment() {
        let spec = ExperimentSpec {
            method: Method::Irl,
            reading: Reading::Authors,
            update: Some(Update::QLearning),
            feedback: Some(0.3),
            ..Default::default()
        };
        let mut back = ExperimentSpec::default();
        for (name, value) in spec.entries() {
            back.set(name, &value).unwrap();
        }
        assert_eq!(back.rules(), spec.rules());
        assert_eq!(back.entries(), spec.entries());
        assert_eq!(
            back.build(Affordances::oracle(), None).unwrap(),
            spec.build(Affordances::oracle(), None).unwrap()
        );
    }
}
