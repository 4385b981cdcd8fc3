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
use crate::engine::explore::{EXPLORATIONS, ExplorationKind};
use crate::engine::teach::STRATEGIES;
use crate::engine::{
    Advice, AdvicePolicy, BadAdvice, Evaluation, Experiment, Exploration, Learning, Method,
    Strategy, Update,
};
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
    /// Softmax's temperature τ.
    pub const TAU: f64 = 0.1;
    /// VDBE's σ and the ε(s) it starts from.
    pub const SIGMA: f64 = 1.0;
    pub const VDBE_EPSILON0: f64 = 1.0;
    /// The teacher's importance threshold t and the student's t_ask: about half the states of
    /// the default trainers have I_T(s) ≥ 0.05.
    pub const THRESHOLD: f64 = 0.05;
    pub const ASK_THRESHOLD: f64 = 0.05;
    pub const FOLLOW: f64 = 1.0;
    pub const EVAL_EPISODES: u32 = 1;
    /// 1.2 × the shortest path of 15 actions.
    pub const THRESHOLD_STEPS: f64 = 18.0;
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
const BAD_ADVICE: &[&str] = &["worst", "random"];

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
        name: "exploration",
        kind: Kind::Choice(EXPLORATIONS),
        help: "Exploration: egreedy (ε-greedy), softmax (Boltzmann, --tau), vdbe (a value-difference based ε per state, --sigma, --vdbe-epsilon0) or vdbe-softmax (VDBE exploring by softmax) [default: egreedy]",
        per_point: true,
    },
    Param {
        name: "tau",
        kind: Kind::Number,
        help: "softmax: temperature τ, in [1e-30, 1e30] [default: 0.1]",
        per_point: true,
    },
    Param {
        name: "sigma",
        kind: Kind::Number,
        help: "vdbe, vdbe-softmax: inverse sensitivity σ of ε(s) to the TD error, in [1e-30, 1e30] [default: 1]",
        per_point: true,
    },
    Param {
        name: "vdbe_epsilon0",
        kind: Kind::Number,
        help: "vdbe, vdbe-softmax: ε(s) at the start of a run, in [0, 1] [default: 1]",
        per_point: true,
    },
    Param {
        name: "advice",
        kind: Kind::Choice(STRATEGIES),
        help: "irl: teaching strategy: random (the paper: advice with probability L), early, importance, mistake, predictive, ask-uncertain, ask-important, joint, or advise (right/wrong labels with probability L, Advise policy shaping) [default: random]",
        per_point: true,
    },
    Param {
        name: "feedback",
        kind: Kind::Number,
        help: "irl random, advise: probability of feedback L, in [0, 1] [default: 0.5]",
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
        help: "irl random, advise: decay η of L per episode, in (0, 1] [default: 1, constant L]",
        per_point: true,
    },
    Param {
        name: "budget",
        kind: Kind::Integer {
            min: 0,
            max: i64::MAX as u64,
        },
        help: "irl (every strategy but advise): advice per run; one unit is spent each time advice is given [default: unlimited]",
        per_point: true,
    },
    Param {
        name: "threshold",
        kind: Kind::Number,
        help: "irl importance, mistake, predictive, joint: the teacher advises in states with I_T(s) = max - min of its Q over A_s ≥ t [default: 0.05]",
        per_point: true,
    },
    Param {
        name: "ask_threshold",
        kind: Kind::Number,
        help: "irl ask-uncertain, ask-important, joint: the student asks when its own gap max - min of Q over A_s is below (ask-important: above) t_ask [default: 0.05]",
        per_point: true,
    },
    Param {
        name: "follow",
        kind: Kind::Number,
        help: "irl (every strategy but advise): probability that the student follows given advice, in [0, 1] [default: 1]",
        per_point: true,
    },
    Param {
        name: "bad_advice",
        kind: Kind::Choice(BAD_ADVICE),
        help: "irl (every strategy but advise): what the teacher advises with probability 1 - C: worst (its worst afforded action) or random (a random afforded action) [default: worst]",
        per_point: true,
    },
    Param {
        name: "assumed_consistency",
        kind: Kind::Number,
        help: "irl advise: the consistency Ĉ the student assumes of the teacher, in (0.5, 1] [default: C]",
        per_point: true,
    },
    Param {
        name: "eval_every",
        kind: Kind::Integer {
            min: 1,
            max: u32::MAX as u64,
        },
        help: "After every K training episodes, --eval-episodes greedy episodes (no exploration, advice or learning; evals.csv) [default: none]",
        per_point: true,
    },
    Param {
        name: "eval_episodes",
        kind: Kind::Integer {
            min: 1,
            max: 1_000_000,
        },
        help: "With --eval-every: greedy episodes per evaluation (the task and the greedy policy are deterministic, so they are alike) [default: 1]",
        per_point: true,
    },
    Param {
        name: "threshold_steps",
        kind: Kind::Number,
        help: "summary.csv: episode_to_threshold is the first episode from which the 10-episode moving average of mean actions stays at or below this [default: 18]",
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
    pub exploration: Option<ExplorationKind>,
    pub tau: Option<f64>,
    pub sigma: Option<f64>,
    pub vdbe_epsilon0: Option<f64>,
    /// `irl` only: the strategy, L, C, η and the strategy's parameters.
    pub advice: Option<Strategy>,
    pub feedback: Option<f64>,
    pub consistency: Option<f64>,
    pub decay: Option<f64>,
    pub budget: Option<u64>,
    pub threshold: Option<f64>,
    pub ask_threshold: Option<f64>,
    pub follow: Option<f64>,
    pub bad_advice: Option<BadAdvice>,
    pub assumed_consistency: Option<f64>,
    pub eval_every: Option<u32>,
    pub eval_episodes: Option<u32>,
    pub threshold_steps: Option<f64>,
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
            exploration: None,
            tau: None,
            sigma: None,
            vdbe_epsilon0: None,
            advice: None,
            feedback: None,
            consistency: None,
            decay: None,
            budget: None,
            threshold: None,
            ask_threshold: None,
            follow: None,
            bad_advice: None,
            assumed_consistency: None,
            eval_every: None,
            eval_episodes: None,
            threshold_steps: None,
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
        Some(s) => {
            let hint = names
                .iter()
                .min_by_key(|n| strsim::levenshtein(n, s))
                .filter(|n| strsim::levenshtein(n, s) <= 3)
                .map(|n| format!("did you mean {n}? "))
                .unwrap_or_default();
            Err(ParamError::new(
                name,
                s,
                format!("{hint}allowed: {}", names.join(", ")),
            ))
        }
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
            "exploration" => {
                self.exploration = Some(
                    ExplorationKind::from_name(choice(name, value, EXPLORATIONS)?).expect("listed"),
                )
            }
            "tau" => self.tau = Some(number()?),
            "sigma" => self.sigma = Some(number()?),
            "vdbe_epsilon0" => self.vdbe_epsilon0 = Some(number()?),
            "advice" => {
                self.advice =
                    Some(Strategy::from_name(choice(name, value, STRATEGIES)?).expect("listed"))
            }
            "feedback" => self.feedback = Some(number()?),
            "consistency" => self.consistency = Some(number()?),
            "decay" => self.decay = Some(number()?),
            "budget" => self.budget = Some(integer()?),
            "threshold" => self.threshold = Some(number()?),
            "ask_threshold" => self.ask_threshold = Some(number()?),
            "follow" => self.follow = Some(number()?),
            "bad_advice" => {
                self.bad_advice =
                    Some(BadAdvice::from_name(choice(name, value, BAD_ADVICE)?).expect("listed"))
            }
            "assumed_consistency" => self.assumed_consistency = Some(number()?),
            "eval_every" => self.eval_every = Some(integer()? as u32),
            "eval_episodes" => self.eval_episodes = Some(integer()? as u32),
            "threshold_steps" => self.threshold_steps = Some(number()?),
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
            "exploration" => self.exploration = None,
            "tau" => self.tau = None,
            "sigma" => self.sigma = None,
            "vdbe_epsilon0" => self.vdbe_epsilon0 = None,
            "advice" => self.advice = None,
            "feedback" => self.feedback = None,
            "consistency" => self.consistency = None,
            "decay" => self.decay = None,
            "budget" => self.budget = None,
            "threshold" => self.threshold = None,
            "ask_threshold" => self.ask_threshold = None,
            "follow" => self.follow = None,
            "bad_advice" => self.bad_advice = None,
            "assumed_consistency" => self.assumed_consistency = None,
            "eval_every" => self.eval_every = None,
            "eval_episodes" => self.eval_episodes = None,
            "threshold_steps" => self.threshold_steps = None,
            "reading" => self.reading = default.reading,
            "alpha" => self.alpha = default.alpha,
            "gamma" => self.gamma = default.gamma,
            "epsilon" => self.epsilon = default.epsilon,
            "max_steps" => self.max_steps = default.max_steps,
            _ => {}
        }
    }

    /// The exploration rule (ε-greedy unless given).
    pub fn exploration_kind(&self) -> ExplorationKind {
        self.exploration.unwrap_or_default()
    }

    /// The teaching strategy (the paper's `random` unless given); meaningful for `irl`.
    pub fn strategy(&self) -> Strategy {
        self.advice.unwrap_or_default()
    }

    /// Whether parameter `name` has an effect in this experiment; `Err` says why not.
    pub fn applies(&self, name: &str) -> Result<(), String> {
        let irl = self.method == Method::Irl;
        let strategy = self.strategy();
        let exploration = self.exploration_kind();
        let only = |what: &str, this: String| {
            Err(format!(
                "applies only to {what} (this experiment is {this})"
            ))
        };
        let irl_only = || only("method irl", self.method.to_string());
        let with_strategy = |what: &str| only(what, format!("--advice {strategy}"));
        match name {
            "epsilon" if exploration != ExplorationKind::EGreedy => only(
                "exploration egreedy",
                format!("--exploration {}", exploration.name()),
            ),
            "tau" if exploration != ExplorationKind::Softmax => only(
                "exploration softmax",
                format!("--exploration {}", exploration.name()),
            ),
            "sigma" | "vdbe_epsilon0" if !exploration.is_vdbe() => only(
                "exploration vdbe and vdbe-softmax",
                format!("--exploration {}", exploration.name()),
            ),
            "advice" | "consistency" if !irl => irl_only(),
            "feedback"
            | "decay"
            | "budget"
            | "threshold"
            | "ask_threshold"
            | "follow"
            | "bad_advice"
            | "assumed_consistency"
                if !irl =>
            {
                irl_only()
            }
            "feedback" | "decay" if !strategy.uses_feedback() => {
                with_strategy("the strategies random and advise")
            }
            "threshold" if !strategy.uses_threshold() => {
                with_strategy("the strategies importance, mistake, predictive and joint")
            }
            "ask_threshold" if !strategy.uses_ask_threshold() => {
                with_strategy("the strategies ask-uncertain, ask-important and joint")
            }
            "budget" | "follow" | "bad_advice" if !strategy.advises() => {
                with_strategy("the strategies that give advice, not to advise")
            }
            "assumed_consistency" if strategy != Strategy::Advise => {
                with_strategy("the strategy advise")
            }
            "eval_episodes" if self.eval_every.is_none() => {
                Err("applies only with eval_every (evaluation is off)".to_string())
            }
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
            "exploration" => self.exploration.is_some(),
            "tau" => self.tau.is_some(),
            "sigma" => self.sigma.is_some(),
            "vdbe_epsilon0" => self.vdbe_epsilon0.is_some(),
            "advice" => self.advice.is_some(),
            "feedback" => self.feedback.is_some(),
            "consistency" => self.consistency.is_some(),
            "decay" => self.decay.is_some(),
            "budget" => self.budget.is_some(),
            "threshold" => self.threshold.is_some(),
            "ask_threshold" => self.ask_threshold.is_some(),
            "follow" => self.follow.is_some(),
            "bad_advice" => self.bad_advice.is_some(),
            "assumed_consistency" => self.assumed_consistency.is_some(),
            "eval_every" => self.eval_every.is_some(),
            "eval_episodes" => self.eval_episodes.is_some(),
            "threshold_steps" => self.threshold_steps.is_some(),
            // Plain values that apply everywhere, except ε: see `epsilon_given`.
            "epsilon" => self.epsilon != defaults::EPSILON,
            _ => true,
        }
    }

    /// The value given for `name` as text, for messages.
    fn given_text(&self, name: &str) -> String {
        self.entries_all()
            .into_iter()
            .find(|(n, _)| *n == name)
            .map_or_else(|| "given".into(), |(_, v)| shown(&v))
    }

    /// Every parameter that applies to this experiment, resolved (defaults and the reading's
    /// presets filled in), in `PARAMS` order. Parameters without a value (`failure_q` unset,
    /// an unlimited `budget`, no `eval_every`) are left out.
    pub fn entries(&self) -> Vec<(&'static str, Value)> {
        self.entries_all()
            .into_iter()
            .filter(|(name, _)| self.applies(name).is_ok())
            .collect()
    }

    /// Every parameter with a value, whether it applies or not.
    fn entries_all(&self) -> Vec<(&'static str, Value)> {
        let rules = self.rules();
        let (l, c, eta) = self.feedback_params();
        let mut out = Vec::new();
        for p in PARAMS {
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
                "exploration" => Value::from(self.exploration_kind().name()),
                "tau" => Value::from(self.tau.unwrap_or(defaults::TAU)),
                "sigma" => Value::from(self.sigma.unwrap_or(defaults::SIGMA)),
                "vdbe_epsilon0" => {
                    Value::from(self.vdbe_epsilon0.unwrap_or(defaults::VDBE_EPSILON0))
                }
                "advice" => Value::from(self.strategy().name()),
                "feedback" => Value::from(l),
                "consistency" => Value::from(c),
                "decay" => Value::from(eta),
                "budget" => match self.budget {
                    Some(b) => Value::from(b as i64),
                    None => continue,
                },
                "threshold" => Value::from(self.threshold.unwrap_or(defaults::THRESHOLD)),
                "ask_threshold" => {
                    Value::from(self.ask_threshold.unwrap_or(defaults::ASK_THRESHOLD))
                }
                "follow" => Value::from(self.follow.unwrap_or(defaults::FOLLOW)),
                "bad_advice" => Value::from(self.bad_advice.unwrap_or_default().name()),
                "assumed_consistency" => Value::from(self.assumed_consistency.unwrap_or(c)),
                "eval_every" => match self.eval_every {
                    Some(k) => Value::from(k as i64),
                    None => continue,
                },
                "eval_episodes" => {
                    Value::from(self.eval_episodes.unwrap_or(defaults::EVAL_EPISODES) as i64)
                }
                "threshold_steps" => {
                    Value::from(self.threshold_steps.unwrap_or(defaults::THRESHOLD_STEPS))
                }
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
                return Err(ParamError::new(p.name, self.given_text(p.name), why));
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
        let scale = |name: &'static str, v: Option<f64>, what: &str| match v {
            Some(v) => check(
                name,
                v,
                |v| (1e-30..=1e30).contains(&v),
                &format!("{what} must be in [1e-30, 1e30]"),
            ),
            None => Ok(()),
        };
        scale("tau", self.tau, "the softmax temperature τ")?;
        scale("sigma", self.sigma, "VDBE's σ")?;
        if let Some(v) = self.vdbe_epsilon0 {
            check(
                "vdbe_epsilon0",
                v,
                |v| (0.0..=1.0).contains(&v),
                "VDBE's initial ε(s) must be in [0, 1]",
            )?;
        }
        if let Some(k) = self.eval_every
            && k > self.episodes
        {
            return Err(ParamError::new(
                "eval_every",
                k,
                format!(
                    "larger than episodes ({}): no evaluation would happen",
                    self.episodes
                ),
            ));
        }
        if let Some(v) = self.threshold_steps {
            check(
                "threshold_steps",
                v,
                |v| v > 0.0,
                "the mean actions threshold must be a positive number",
            )?;
        }
        if self.method != Method::Irl {
            return Ok(());
        }
        let (l, c, eta) = self.feedback_params();
        for (name, value) in [
            ("threshold", self.threshold),
            ("ask_threshold", self.ask_threshold),
        ] {
            if let Some(v) = value {
                check(name, v, |_| true, "a threshold must be a finite number")?;
            }
        }
        if let Some(v) = self.follow {
            check(
                "follow",
                v,
                |v| (0.0..=1.0).contains(&v),
                "the probability of following advice must be in [0, 1]",
            )?;
        }
        if self.strategy() == Strategy::Advise {
            let (value, from) = match self.assumed_consistency {
                Some(v) => (v, String::new()),
                None => (
                    c,
                    format!(" (it defaults to consistency = {c}; give assumed_consistency)"),
                ),
            };
            if !(value.is_finite() && value > 0.5 && value <= 1.0) {
                return Err(ParamError::new(
                    "assumed_consistency",
                    value,
                    format!("the assumed consistency Ĉ must be in (0.5, 1]{from}"),
                ));
            }
        }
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
        let strategy = self.strategy();
        let advice = if self.method == Method::Irl {
            let (feedback, consistency, decay) = self.feedback_params();
            let threshold = strategy
                .uses_threshold()
                .then(|| self.threshold.unwrap_or(defaults::THRESHOLD));
            Some(Advice {
                strategy,
                feedback,
                consistency,
                decay,
                budget: self.budget,
                ask_threshold: self.ask_threshold.unwrap_or(defaults::ASK_THRESHOLD),
                follow: self.follow.unwrap_or(defaults::FOLLOW),
                bad_advice: self.bad_advice.unwrap_or_default(),
                assumed_consistency: self.assumed_consistency.unwrap_or(consistency),
                policy: trainer_q.map(|q| AdvicePolicy::new(q, &affordances, threshold)),
            })
        } else {
            None
        };
        let exploration = match self.exploration_kind() {
            ExplorationKind::EGreedy => Exploration::EGreedy {
                epsilon: self.epsilon,
            },
            ExplorationKind::Softmax => Exploration::Softmax {
                tau: self.tau.unwrap_or(defaults::TAU),
            },
            ExplorationKind::Vdbe => Exploration::Vdbe {
                sigma: self.sigma.unwrap_or(defaults::SIGMA),
                epsilon0: self.vdbe_epsilon0.unwrap_or(defaults::VDBE_EPSILON0),
            },
            ExplorationKind::VdbeSoftmax => Exploration::VdbeSoftmax {
                sigma: self.sigma.unwrap_or(defaults::SIGMA),
                epsilon0: self.vdbe_epsilon0.unwrap_or(defaults::VDBE_EPSILON0),
            },
        };
        let evaluation = self.eval_every.map(|every| Evaluation {
            every,
            episodes: self.eval_episodes.unwrap_or(defaults::EVAL_EPISODES),
        });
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
            exploration,
            advice,
            evaluation,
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
