//! The learning engines: what an experiment is, what one episode produces, and the exact draw
//! schedule that makes every engine give the same results for the same seed.
//!
//! # Draw schedule (shared by every engine)
//! A run's stream (`rng::run_stream`) is consumed in this order and nowhere else:
//! 1. 360 draws initialise Q(s, a) for the 45 acting states in order s = 0..45, a = 0..8, each
//!    `initial_q(draw)` = `unit_f32(draw) * q_init_max` (one f32 multiply); rows of dead-end
//!    states (no afforded action) are then set to 0, and the final and failed rows are 0.
//! 2. Every action choice — the first action of an episode and each a_{t+1} — consumes one draw
//!    `x`: ε coin from `high(x)`, random afforded action from `low(x)`, greedy otherwise. With
//!    `irl` it consumes a second draw `y`: feedback coin L from `high(y)`, consistency coin C from
//!    `low(y)`. The first action of an episode draws `y` too and ignores it (never advised).
//! 3. On entering a terminal or dead-end state no a_{t+1} is chosen: the update's target is r
//!    (or, entering the failed state with `failure_q` set, Q(s, a) becomes that value). After
//!    a truncation (`max_steps` actions) the next episode's first action draws afresh.
//!
//! Away from a stop state the target is r + γ Q(s', a') (SARSA) or r + γ max_b Q(s', b) over
//! the allowed actions (Q-learning), with the values from before the step's update.
//!
//! Batch engines follow this schedule by choosing "the next action" on every step and, when the
//! step ended the episode, reusing that same `x` for the first action of the next episode.

pub mod batch;
pub mod explore;
pub mod external;
pub mod kernel;
pub mod parallel;
pub mod reference;
pub mod teach;

use crate::affordances::Affordances;
use crate::rng::{self, Chance, high, low, pick_index};
use crate::task::{self, ACTING_STATES, ACTIONS, FAILED, FINAL};
pub use explore::Exploration;
use std::fmt;
pub use teach::{AdvicePolicy, BadAdvice, Strategy};

/// The paper's three methods (SPEC.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// Classic SARSA over all 8 actions (Algorithms 1, 2).
    Rl,
    /// SARSA over the afforded actions A_s (Algorithm 3).
    Aff,
    /// SARSA over A_s with a frozen trainer's advice (Algorithms 4, 5).
    Irl,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::Rl, Method::Aff, Method::Irl];

    pub const fn name(self) -> &'static str {
        match self {
            Method::Rl => "rl",
            Method::Aff => "aff",
            Method::Irl => "irl",
        }
    }

    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Whether the method restricts choices to the afforded actions.
    pub const fn uses_affordances(self) -> bool {
        !matches!(self, Method::Rl)
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Outcome {
    /// Entered the final state.
    Success = 0,
    /// Entered the failed state.
    Failure = 1,
    /// Stopped after `max_steps` actions, or in a state with no afforded action.
    Truncated = 2,
}

impl Outcome {
    pub const fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Failure => "failure",
            Outcome::Truncated => "truncated",
        }
    }

    /// The collected reward of an episode of `steps` actions with this outcome, in hundredths.
    /// It follows from eq. 6: every action but a terminal one earns −0.01.
    /// (100 − (steps − 1), −100 − (steps − 1), −steps: by a table, without a branch, since
    /// the outcomes of a batch's episodes follow no pattern a branch predictor could learn.)
    pub const fn reward_centi(self, steps: u32) -> i64 {
        const FIRST: [i64; 3] = [101, -99, 0];
        FIRST[self as usize] - steps as i64
    }
}

/// What one episode of one run produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EpisodeRecord {
    /// Actions taken.
    pub steps: u32,
    pub outcome: Outcome,
    /// Actions replaced by the teacher's advice: the advice followed.
    pub advised: u32,
    /// The teaching strategy's counts (zero without a teacher).
    pub teaching: TeachingCounts,
    /// What became of the questions to external advisors.
    pub advice: AdviceCounts,
    /// The evaluation episodes run right after this one, if any were due.
    pub eval: Option<EvalResult>,
    /// The run's totals, on the run's last episode.
    pub run_total: Option<RunTotal>,
}

impl EpisodeRecord {
    /// The record of an episode without teaching, evaluation or external advice.
    pub const fn plain(steps: u32, outcome: Outcome) -> EpisodeRecord {
        PlainEpisode {
            steps,
            outcome,
            advised: 0,
        }
        .record()
    }
}

/// An episode as the paper's experiments have nearly all of them: no evaluation after it, not
/// its run's last, and no teacher or the paper's (`TeachingCounts::random`) with the built-in
/// advisor (`AdviceCounts::builtin`), so that its length, outcome and advised actions say
/// everything (`record`). Sinks that aggregate add it faster than its record
/// (`Sink::plain_episode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PlainEpisode {
    pub steps: u32,
    pub outcome: Outcome,
    pub advised: u32,
}

impl PlainEpisode {
    pub const fn record(self) -> EpisodeRecord {
        EpisodeRecord {
            steps: self.steps,
            outcome: self.outcome,
            advised: self.advised,
            teaching: TeachingCounts::random(self.advised),
            advice: AdviceCounts::builtin(self.advised),
            eval: None,
            run_total: None,
        }
    }
}

/// What the teaching strategy did in one episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct TeachingCounts {
    /// Advice given (one unit of budget each), followed or not.
    pub given: u32,
    /// Questions the student asked (student-initiated strategies).
    pub asks: u32,
    /// Steps at which the teacher paid attention.
    pub attention: u32,
    /// Budget left at the end of the episode; `None` when unlimited.
    pub budget_left: Option<u64>,
    /// The last unit of budget was spent in this episode.
    pub budget_out: bool,
    /// Advise: labels given, and how many said right and wrong.
    pub feedback_given: u32,
    pub feedback_right: u32,
    pub feedback_wrong: u32,
}

impl TeachingCounts {
    pub const NONE: TeachingCounts = TeachingCounts {
        given: 0,
        asks: 0,
        attention: 0,
        budget_left: None,
        budget_out: false,
        feedback_given: 0,
        feedback_right: 0,
        feedback_wrong: 0,
    };

    /// The paper's teacher (`random`, unlimited budget, always followed): every advice given
    /// was attended to and followed.
    pub const fn random(advised: u32) -> TeachingCounts {
        TeachingCounts {
            given: advised,
            attention: advised,
            ..TeachingCounts::NONE
        }
    }
}

/// The greedy evaluation episodes of one run at one point of its training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct EvalResult {
    pub episodes: u32,
    pub successes: u32,
    pub failures: u32,
    pub truncations: u32,
    /// Σ actions over the episodes.
    pub steps: u64,
    /// Σ reward in hundredths over the episodes.
    pub reward_centi: i64,
}

impl EvalResult {
    /// Adds one evaluation episode.
    pub fn add(&mut self, steps: u32, outcome: Outcome) {
        self.episodes += 1;
        match outcome {
            Outcome::Success => self.successes += 1,
            Outcome::Failure => self.failures += 1,
            Outcome::Truncated => self.truncations += 1,
        }
        self.steps += steps as u64;
        self.reward_centi += outcome.reward_centi(steps);
    }
}

/// Sums over all episodes of one run, for the run-level summary metrics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct RunTotal {
    /// Σ reward of its training episodes, in hundredths.
    pub reward_centi: i64,
    /// Σ reward of its evaluation episodes (all evaluation points), in hundredths.
    pub eval_reward_centi: i64,
}

/// Evaluation episodes: after every `every` training episodes, `episodes` greedy episodes
/// (no exploration, no advice, no learning, no draws), truncated after `EVAL_MAX_STEPS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Evaluation {
    pub every: u32,
    pub episodes: u32,
}

impl Evaluation {
    /// Whether evaluation episodes follow the run's `done`-th training episode (1-based).
    pub fn due_after(&self, done: u32) -> bool {
        done.is_multiple_of(self.every)
    }

    /// The first `n > done` after whose training episode evaluation episodes are due.
    pub fn next_after(&self, done: u32) -> u32 {
        (done / self.every)
            .saturating_add(1)
            .saturating_mul(self.every)
    }
}

/// Actions after which an evaluation episode is truncated.
pub const EVAL_MAX_STEPS: u32 = 100;

/// What became of the advice an episode asked for (the feedback coin L said ask).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct AdviceCounts {
    pub asked: u32,
    /// Answered in time, with an action or with "no advice".
    pub answered: u32,
    pub timed_out: u32,
    /// Answers refused: an action not afforded, or a malformed answer.
    pub rejected: u32,
}

impl AdviceCounts {
    /// The built-in advisor answers every question at once, always with an action.
    pub const fn builtin(advised: u32) -> AdviceCounts {
        AdviceCounts {
            asked: advised,
            answered: advised,
            timed_out: 0,
            rejected: 0,
        }
    }
}

/// Receives results as engines produce them, in no particular order of runs.
pub trait Sink {
    fn episode(&mut self, run: u64, episode: u32, record: EpisodeRecord);
    /// `episode` with `plain.record()`, to which it must be equal in effect.
    fn plain_episode(&mut self, run: u64, episode: u32, plain: PlainEpisode) {
        self.episode(run, episode, plain.record());
    }
    /// A run finished all its episodes; `q` is its final table, `REGULAR_STATES × ACTIONS`,
    /// if the sink `wants_tables`, and may be empty otherwise.
    fn run_finished(&mut self, _run: u64, _q: &[f32]) {}
    /// Whether `run_finished` reads the final table (the batch engine builds it only then).
    fn wants_tables(&self) -> bool {
        false
    }
}

/// Learning rates of SARSA (eq. 5), the exploration rate and the rules a reading sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Learning {
    pub alpha: f32,
    pub gamma: f32,
    pub epsilon: f64,
    /// Q of the acting states starts at `unit_f32(draw) * q_init_max`.
    pub q_init_max: f32,
    /// Entering the failed state sets Q(s, a) to this instead of the update.
    pub failure_q: Option<f32>,
    pub update: Update,
}

/// The target of the update away from a stop state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub enum Update {
    /// SARSA (eq. 5): r + γ Q(s', a').
    #[default]
    Sarsa,
    /// Q-learning: r + γ max over the allowed actions b of Q(s', b).
    QLearning,
}

impl Update {
    pub const ALL: [Update; 2] = [Update::Sarsa, Update::QLearning];

    pub const fn name(self) -> &'static str {
        match self {
            Update::Sarsa => "sarsa",
            Update::QLearning => "q-learning",
        }
    }

    pub fn from_name(name: &str) -> Option<Update> {
        Update::ALL.into_iter().find(|u| u.name() == name)
    }
}

/// The teacher's involvement in `irl`.
#[derive(Debug, Clone, PartialEq)]
pub struct Advice {
    pub strategy: Strategy,
    /// L at the first episode (`random`, `advise`).
    pub feedback: f64,
    /// C.
    pub consistency: f64,
    /// η: L is multiplied by it after every episode (eq. 9).
    pub decay: f64,
    /// Advice per run; `None` is unlimited.
    pub budget: Option<u64>,
    /// The student's threshold t_ask on its own gap.
    pub ask_threshold: f64,
    /// The student follows given advice with this probability.
    pub follow: f64,
    pub bad_advice: BadAdvice,
    /// Advise: the student's assumed consistency Ĉ of the teacher.
    pub assumed_consistency: f64,
    /// What the built-in teacher advises in each state (with the importance threshold
    /// applied); `None` when an external advisor answers instead.
    pub policy: Option<AdvicePolicy>,
}

impl Advice {
    /// The strategy draws a third random number per step (`z`): the follow coin, or a random
    /// bad advice.
    pub fn draws_z(&self) -> bool {
        self.strategy.advises() && (self.follow < 1.0 || self.bad_advice == BadAdvice::Random)
    }
}

impl Advice {
    /// L for every episode, by repeated multiplication as eq. 9 writes it.
    pub fn feedback_schedule(&self, episodes: u32) -> Vec<f64> {
        let mut l = self.feedback;
        (0..episodes)
            .map(|_| {
                let now = l;
                l *= self.decay;
                now
            })
            .collect()
    }
}

/// A fully checked experiment: what every run does. Build it with `ExperimentSpec::build`.
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    pub method: Method,
    pub episodes: u32,
    pub seed: u64,
    pub max_steps: u32,
    pub learning: Learning,
    /// A_s for `aff` and `irl`; `rl` ignores it.
    pub affordances: Affordances,
    pub exploration: Exploration,
    /// Present exactly for `irl`.
    pub advice: Option<Advice>,
    pub evaluation: Option<Evaluation>,
}

impl Experiment {
    /// The action set an agent of this experiment chooses from in `state`.
    pub fn choice_mask(&self, state: u8) -> u8 {
        match self.method {
            Method::Rl => 0xff,
            Method::Aff | Method::Irl => self.affordances.mask(state),
        }
    }

    /// Whether the batch engine steps this experiment itself: any exploration rule, with or
    /// without evaluation episodes, with no teacher or with any teaching strategy (a budget of
    /// at most `u32::MAX`). Everything else — a larger budget — runs in the reference engine,
    /// one run at a time per thread, with the same results.
    pub fn batch_supported(&self) -> bool {
        self.advice
            .as_ref()
            .is_none_or(|a| a.budget.is_none_or(|b| b <= u32::MAX as u64))
    }

    /// Whether the experiment is one the paper defines: ε-greedy, and the teacher, if any, the
    /// paper's — `random` advice with an unlimited budget, always followed, the worst action
    /// when inconsistent (what the `avx512-v1` kernel steps).
    pub fn paper_teacher(&self) -> bool {
        matches!(self.exploration, Exploration::EGreedy { .. })
            && self.advice.as_ref().is_none_or(|a| {
                a.strategy == Strategy::Random
                    && a.budget.is_none()
                    && a.follow == 1.0
                    && a.bad_advice == BadAdvice::Worst
            })
    }

    /// Acting states where the agent has nothing to choose from.
    pub fn dead_ends(&self) -> Vec<u8> {
        match self.method {
            Method::Rl => Vec::new(),
            Method::Aff | Method::Irl => self.affordances.dead_ends(),
        }
    }
}

/// Runs every run the queue hands out in the reference engine, one after another.
pub fn run_reference_queue(exp: &Experiment, queue: &impl batch::RunQueue, sink: &mut impl Sink) {
    while let Some(run) = queue.next_run() {
        reference::run(exp, run, sink);
    }
}

/// Rows of a Q-table in the engines: the 46 regular states, the failed state, one pad row.
pub const Q_ROWS: usize = 48;
/// f32 values per Q-table.
pub const Q_LEN: usize = Q_ROWS * ACTIONS;

/// Entries of the per-state tables: one for every `u8`, so that indexing them with a state
/// number needs no bounds check. Only the first `Q_ROWS` are ever used.
pub const TABLE_STATES: usize = 256;

/// The experiment compiled into flat per-state tables that the batch kernels read. Every state
/// number in `next` is below `Q_ROWS`.
#[derive(Debug, Clone)]
pub struct Tables {
    pub next: [u8; TABLE_STATES * ACTIONS],
    pub reward: [f32; TABLE_STATES],
    /// Terminal or dead end: entering it ends the episode and the update's target is r.
    pub stop: [bool; TABLE_STATES],
    pub mask: [u8; TABLE_STATES],
    pub count: [u32; TABLE_STATES],
    /// The afforded actions of each state in code order, padded with 0.
    pub actions: [[u8; ACTIONS]; TABLE_STATES],
    pub explore: Chance,
    pub alpha: f32,
    pub gamma: f32,
    pub q_init_max: f32,
    pub failure_q: Option<f32>,
    pub update: Update,
    pub exploration: Exploration,
    pub max_steps: u32,
    pub episodes: u32,
    pub seed: u64,
    pub advice: Option<AdviceTables>,
}

/// The trainer's part of `Tables`.
#[derive(Debug, Clone)]
pub struct AdviceTables {
    /// The feedback coin of every episode.
    pub feedback: Vec<Chance>,
    pub consistency: Chance,
    pub best: [u8; TABLE_STATES],
    pub worst: [u8; TABLE_STATES],
    /// I_T(s) ≥ t (every state when the strategy has no threshold).
    pub important: [bool; TABLE_STATES],
    pub strategy: Strategy,
    /// Advice per run; `None` is unlimited.
    pub budget: Option<u64>,
    /// The student's threshold on its own gap, as the strategies compare it (f32).
    pub ask_threshold: f32,
    /// The follow coin F (from high(z)).
    pub follow: Chance,
    /// Inconsistent advice is a random allowed action (from low(z)), not the worst.
    pub bad_random: bool,
    /// A third draw z per choice.
    pub draws_z: bool,
    /// Advise's ln((1 − Ĉ) / Ĉ) (`explore::advise_ln_ratio`).
    pub ln_ratio: f32,
}

impl Tables {
    pub fn new(exp: &Experiment) -> Tables {
        let mut next = [0u8; TABLE_STATES * ACTIONS];
        let mut reward = [0f32; TABLE_STATES];
        let mut stop = [true; TABLE_STATES];
        let mut mask = [0u8; TABLE_STATES];
        let mut count = [0u32; TABLE_STATES];
        let mut actions = [[0u8; ACTIONS]; TABLE_STATES];
        for s in 0..Q_ROWS {
            reward[s] = task::reward(s as u8);
            if s < ACTING_STATES {
                for a in 0..ACTIONS {
                    next[s * ACTIONS + a] = task::next_state(s as u8, a as u8);
                }
                mask[s] = exp.choice_mask(s as u8);
                for a in (0..ACTIONS as u8).filter(|a| mask[s] >> a & 1 == 1) {
                    actions[s][count[s] as usize] = a;
                    count[s] += 1;
                }
                stop[s] = mask[s] == 0;
            } else {
                stop[s] = true;
            }
        }
        debug_assert!(stop[FINAL as usize] && stop[FAILED as usize]);
        assert!(
            next.iter().all(|&n| (n as usize) < Q_ROWS),
            "the batch kernels rely on every next state having a Q row"
        );
        let advice = exp.advice.as_ref().map(|advice| {
            let mut best = [0u8; TABLE_STATES];
            let mut worst = [0u8; TABLE_STATES];
            let mut important = [false; TABLE_STATES];
            if let Some(policy) = &advice.policy {
                best[..ACTING_STATES].copy_from_slice(policy.best());
                worst[..ACTING_STATES].copy_from_slice(policy.worst());
                important[..ACTING_STATES].copy_from_slice(policy.important());
            }
            AdviceTables {
                feedback: advice
                    .feedback_schedule(exp.episodes)
                    .into_iter()
                    .map(Chance::new)
                    .collect(),
                consistency: Chance::new(advice.consistency),
                best,
                worst,
                important,
                strategy: advice.strategy,
                budget: advice.budget,
                ask_threshold: advice.ask_threshold as f32,
                follow: Chance::new(advice.follow),
                bad_random: advice.bad_advice == BadAdvice::Random,
                draws_z: advice.draws_z(),
                ln_ratio: explore::advise_ln_ratio(advice.assumed_consistency),
            }
        });
        Tables {
            next,
            reward,
            stop,
            mask,
            count,
            actions,
            explore: Chance::new(exp.learning.epsilon),
            alpha: exp.learning.alpha,
            gamma: exp.learning.gamma,
            q_init_max: exp.learning.q_init_max,
            failure_q: exp.learning.failure_q,
            update: exp.learning.update,
            exploration: exp.exploration,
            max_steps: exp.max_steps,
            episodes: exp.episodes,
            seed: exp.seed,
            advice,
        }
    }

    /// ε-greedy choice in `state` over its action set from draw `x` (the schedule's rule 2).
    #[inline(always)]
    pub fn choose(&self, row: &[f32], state: usize, x: u64) -> u8 {
        let random = self.actions[state][pick_index(low(x), self.count[state]) as usize];
        let greedy = greedy(row, self.mask[state]);
        if self.explore.hits(high(x)) {
            random
        } else {
            greedy
        }
    }
}

/// argmax of `row` over the actions in `mask`, ties to the lowest code; 0 for an empty mask.
#[inline(always)]
pub fn greedy(row: &[f32], mask: u8) -> u8 {
    let mut best = 0u8;
    let mut best_q = f32::NEG_INFINITY;
    for (a, &q) in row[..ACTIONS].iter().enumerate() {
        let q = if mask >> a & 1 == 1 {
            q
        } else {
            f32::NEG_INFINITY
        };
        if q > best_q {
            best_q = q;
            best = a as u8;
        }
    }
    best
}

/// The initial Q(s, a) from its draw (the schedule's rule 1): uniform in [0, q_init_max).
#[inline(always)]
pub fn initial_q(x: u64, q_init_max: f32) -> f32 {
    rng::unit_f32(x) * q_init_max
}

/// One SARSA update (eq. 5): `q += α (target − q)`.
#[inline(always)]
pub fn sarsa(q: f32, target: f32, alpha: f32) -> f32 {
    q + alpha * (target - q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_takes_the_lowest_code_among_ties() {
        let row = [0.5, 0.9, 0.9, 0.1, 0.9, 0.0, 0.0, 0.0];
        assert_eq!(greedy(&row, 0xff), 1);
        assert_eq!(greedy(&row, 0b1111_1100), 2);
        assert_eq!(greedy(&row, 0b0000_1001), 0);
        assert_eq!(greedy(&row, 0b0000_1000), 3);
        assert_eq!(greedy(&[0.0; 8], 0), 0);
    }

    #[test]
    fn sarsa_update_by_hand() {
        // Q = 0.5, r = -0.01, γ Q' = 0.9 × 0.8: 0.5 + 0.3 × (-0.01 + 0.72 - 0.5) = 0.563.
        let target = -0.01f32 + 0.9 * 0.8;
        assert!((sarsa(0.5, target, 0.3) - 0.563).abs() < 1e-6);
        // Terminal: target is the reward alone.
        assert!((sarsa(0.2, 1.0, 0.3) - 0.44).abs() < 1e-6);
    }

    #[test]
    fn reward_of_an_episode_follows_from_outcome_and_length() {
        assert_eq!(Outcome::Success.reward_centi(15), 86);
        assert_eq!(Outcome::Failure.reward_centi(1), -100);
        assert_eq!(Outcome::Failure.reward_centi(3), -102);
        assert_eq!(Outcome::Truncated.reward_centi(10_000), -10_000);
    }

    #[test]
    fn choose_explores_with_probability_epsilon_and_otherwise_is_greedy() {
        let exp = crate::params::ExperimentSpec {
            method: Method::Aff,
            ..Default::default()
        }
        .build(crate::affordances::Affordances::oracle(), None)
        .unwrap();
        let t = Tables::new(&exp);
        // State 0 affords get sponge (0), go left (5), go right (6).
        assert_eq!(&t.actions[0][..t.count[0] as usize], &[0, 5, 6]);
        let row = [0.1, 0.9, 0.9, 0.9, 0.9, 0.2, 0.3, 0.9];
        // high(x) ≥ ε·2³² → greedy over A_0 = go right.
        let greedy_x = (u32::MAX as u64) << 32;
        assert_eq!(t.choose(&row, 0, greedy_x), 6);
        // high(x) = 0 → explore; low(x) picks the index into [0, 5, 6].
        assert_eq!(t.choose(&row, 0, 0), 0);
        assert_eq!(t.choose(&row, 0, 0x0000_0000_8000_0000), 5);
        assert_eq!(t.choose(&row, 0, 0x0000_0000_ffff_ffff), 6);
    }
}
