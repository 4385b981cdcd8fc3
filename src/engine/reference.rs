//! The scalar reference: one run at a time, written as the papers' algorithms read. Every fast
//! engine is tested against it bit for bit. The exploration rules' formulas come from
//! `explore` (shared by every engine, so that their f32 operations are the same); everything
//! else — the step, the update, the teaching strategies, Advise's labels, evaluation — is
//! spelled out here.

use super::explore::{self, Row, Rule};
use super::teach::{Situation, gap};
use super::{
    AdviceCounts, EVAL_MAX_STEPS, EpisodeRecord, EvalResult, Experiment, Outcome, RunTotal, Sink,
    Strategy, TeachingCounts, Update, initial_q,
};
use crate::rng::{self, Chance, draw, high, low, pick_index};
use crate::task::{self, ACTING_STATES, ACTIONS, REGULAR_STATES};
use rand_xoshiro::Xoshiro256PlusPlus;

const BUILTIN_ONLY: &str = "the reference engine advises with the built-in trainer; external advice runs in engine::external";

/// Runs every episode of run `run` and reports them to `sink`.
pub fn run(exp: &Experiment, run: u64, sink: &mut impl Sink) {
    run_observed(exp, run, sink, &mut |_, _, _| {});
}

/// The draws of one action choice (the schedule's rule 2): `x`, then `y` with a teacher, then
/// `z` when the strategy needs it; the ones not drawn are 0.
fn draws(exp: &Experiment, rng: &mut Xoshiro256PlusPlus) -> (u64, u64, u64) {
    let x = draw(rng);
    let y = if exp.advice.is_some() { draw(rng) } else { 0 };
    let z = match &exp.advice {
        Some(a) if a.draws_z() => draw(rng),
        _ => 0,
    };
    (x, y, z)
}

/// The greedy action over the allowed actions of a row, ties to the lowest code.
fn greedy(q: &[f32; ACTIONS], allowed: &[u8]) -> Option<u8> {
    let mut best: Option<u8> = None;
    for &a in allowed {
        if best.is_none_or(|b| q[a as usize] > q[b as usize]) {
            best = Some(a);
        }
    }
    best
}

/// `run`, also telling `observe` every transition `(state, action, next state)` taken: what an
/// exploring agent sees of the task.
pub fn run_observed(
    exp: &Experiment,
    run: u64,
    sink: &mut impl Sink,
    observe: &mut impl FnMut(u8, u8, u8),
) {
    run_traced(exp, run, sink, &mut |step: Step| {
        observe(step.state, step.action, step.next)
    });
}

/// One step of a run as the reference took it, for tests and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// 0-based.
    pub episode: u32,
    pub state: u8,
    pub action: u8,
    pub next: u8,
    /// VDBE's ε(state) after this step's update (0 for the other rules).
    pub epsilon: f32,
}

/// `run`, telling `trace` every step.
pub fn run_traced(exp: &Experiment, run: u64, sink: &mut impl Sink, trace: &mut impl FnMut(Step)) {
    let mut rng: Xoshiro256PlusPlus = rng::run_stream(exp.seed, run);
    let alpha = exp.learning.alpha;
    let gamma = exp.learning.gamma;
    let rule = Rule::new(exp.exploration);
    let allowed: Vec<Vec<u8>> = (0..REGULAR_STATES as u8)
        .map(|s| {
            let mask = if (s as usize) < ACTING_STATES {
                exp.choice_mask(s)
            } else {
                0
            };
            (0..ACTIONS as u8).filter(|a| mask >> a & 1 == 1).collect()
        })
        .collect();

    // Q of the regular states; the final state's row stays 0. The failed state is not stored:
    // entering it ends the episode and the target is the reward.
    let mut q = vec![[0f32; ACTIONS]; REGULAR_STATES];
    for row in q.iter_mut().take(ACTING_STATES) {
        for value in row.iter_mut() {
            *value = initial_q(draw(&mut rng), exp.learning.q_init_max);
        }
    }
    let dead_ends = exp.dead_ends();
    for &s in &dead_ends {
        q[s as usize] = [0.0; ACTIONS];
    }
    // VDBE's ε(s); Advise's Δ(s, a) = #right − #wrong; predictive's last action seen in s.
    let mut epsilon = vec![rule.epsilon0; ACTING_STATES];
    let mut labels = vec![[0i32; ACTIONS]; ACTING_STATES];
    let mut last_seen: Vec<Option<u8>> = vec![None; ACTING_STATES];

    let advice = exp.advice.as_ref();
    let policy = advice.map(|a| a.policy.as_ref().expect(BUILTIN_ONLY));
    let mut feedback = advice.map_or(0.0, |a| a.feedback);
    let mut budget: Option<u64> = advice.and_then(|a| a.budget);
    let ln_ratio = advice.map_or(0.0, |a| explore::advise_ln_ratio(a.assumed_consistency));
    let advise = advice.is_some_and(|a| a.strategy == Strategy::Advise);
    let mut run_total = RunTotal::default();

    // The student's own choice in `state` from draw `x`: the exploration rule, shaped by
    // Advise's labels when the teacher critiques.
    let choose =
        |q: &[[f32; ACTIONS]], epsilon: &[f32], labels: &[[i32; ACTIONS]], state: u8, x: u64| {
            let s = state as usize;
            let actions = &allowed[s];
            let values: Vec<f32> = actions.iter().map(|&a| q[s][a as usize]).collect();
            let row = Row {
                values: &values,
                actions,
            };
            let index = if advise {
                let deltas: Vec<i32> = actions.iter().map(|&a| labels[s][a as usize]).collect();
                let base_top = explore::egreedy_base_top(rule.epsilon, actions.len());
                explore::advise_choose(&rule, row, epsilon[s], base_top, &deltas, ln_ratio, x)
            } else {
                explore::choose(&rule, row, epsilon[s], x)
            };
            actions.get(index).copied().unwrap_or(0)
        };

    for episode in 0..exp.episodes {
        let mut state = task::INITIAL;
        // The first action of an episode is never advised nor labelled: y and z are unused.
        let (x, _, _) = draws(exp, &mut rng);
        let mut action = choose(&q, &epsilon, &labels, state, x);
        let mut steps = 0u32;
        let mut advised = 0u32;
        let mut teaching = TeachingCounts::default();
        let outcome = loop {
            let next = task::next_state(state, action);
            let r = task::reward(next);
            steps += 1;
            let (s, a) = (state as usize, action as usize);
            if task::is_terminal(next) || dead_ends.contains(&next) {
                let old = q[s][a];
                q[s][a] = match (next, exp.learning.failure_q) {
                    (task::FAILED, Some(value)) => value,
                    _ => old + alpha * (r - old),
                };
                if rule.exploration.is_vdbe() {
                    epsilon[s] = vdbe(&rule, &allowed[s], epsilon[s], alpha, r - old);
                }
                trace(Step {
                    episode,
                    state,
                    action,
                    next,
                    epsilon: epsilon[s],
                });
                break match next {
                    task::FINAL => Outcome::Success,
                    task::FAILED => Outcome::Failure,
                    _ => Outcome::Truncated,
                };
            }
            let (x, y, z) = draws(exp, &mut rng);
            let own = choose(&q, &epsilon, &labels, next, x);
            let mut next_action = own;
            if let (Some(advice), Some(policy)) = (advice, policy) {
                let n = next as usize;
                let best = policy.best()[n];
                let important = policy.important()[n];
                let coin = Chance::new(feedback).hits(high(y));
                if advice.strategy == Strategy::Advise {
                    // The teacher labels the action the student takes; with probability 1 − C
                    // the label is flipped.
                    if coin {
                        let flip = !Chance::new(advice.consistency).hits(low(y));
                        let right = (next_action == best) != flip;
                        let label = &mut labels[n][next_action as usize];
                        *label = if right {
                            label.saturating_add(1)
                        } else {
                            label.saturating_sub(1)
                        };
                        teaching.feedback_given += 1;
                        if right {
                            teaching.feedback_right += 1;
                        } else {
                            teaching.feedback_wrong += 1;
                        }
                    }
                } else {
                    let decision = advice.strategy.decide(Situation {
                        budget_left: budget.is_none_or(|b| b > 0),
                        coin,
                        important,
                        own,
                        best,
                        last_seen: last_seen[n],
                        gap: gap(&q[n], exp.choice_mask(next)),
                        ask_threshold: advice.ask_threshold as f32,
                    });
                    teaching.attention += decision.attention as u32;
                    teaching.asks += decision.ask as u32;
                    let give = decision.give;
                    if give {
                        if let Some(b) = budget.as_mut() {
                            *b -= 1;
                            if *b == 0 {
                                teaching.budget_out = true;
                            }
                        }
                        teaching.given += 1;
                        let bad = match advice.bad_advice {
                            super::BadAdvice::Worst => policy.worst()[n],
                            super::BadAdvice::Random => {
                                let afforded = &allowed[n];
                                afforded[pick_index(low(z), afforded.len() as u32) as usize]
                            }
                        };
                        let advised_action = if Chance::new(advice.consistency).hits(low(y)) {
                            best
                        } else {
                            bad
                        };
                        if Chance::new(advice.follow).hits(high(z)) {
                            next_action = advised_action;
                            advised += 1;
                        }
                    }
                    last_seen[n] = Some(next_action);
                }
            }
            let q_next = match exp.learning.update {
                Update::Sarsa => q[next as usize][next_action as usize],
                Update::QLearning => allowed[next as usize]
                    .iter()
                    .map(|&b| q[next as usize][b as usize])
                    .fold(f32::NEG_INFINITY, f32::max),
            };
            let target = r + gamma * q_next;
            let old = q[s][a];
            q[s][a] = old + alpha * (target - old);
            if rule.exploration.is_vdbe() {
                epsilon[s] = vdbe(&rule, &allowed[s], epsilon[s], alpha, target - old);
            }
            trace(Step {
                episode,
                state,
                action,
                next,
                epsilon: epsilon[s],
            });
            if steps == exp.max_steps {
                break Outcome::Truncated;
            }
            state = next;
            action = next_action;
        };
        teaching.budget_left = budget;
        let eval = exp
            .evaluation
            .filter(|e| e.due_after(episode + 1))
            .map(|e| evaluate(&q, exp, e.episodes));
        run_total.reward_centi += outcome.reward_centi(steps);
        if let Some(e) = &eval {
            run_total.eval_reward_centi += e.reward_centi;
        }
        sink.episode(
            run,
            episode,
            EpisodeRecord {
                steps,
                outcome,
                advised,
                teaching,
                advice: match advice {
                    Some(a) if a.strategy.advises() => AdviceCounts::builtin(teaching.given),
                    _ => AdviceCounts::default(),
                },
                eval,
                run_total: (episode + 1 == exp.episodes).then_some(run_total),
            },
        );
        if let Some(advice) = advice {
            feedback *= advice.decay;
        }
    }
    let flat: Vec<f32> = q.iter().flatten().copied().collect();
    sink.run_finished(run, &flat);
}

/// VDBE's update of ε(s) after an update of Q(s, ·) with TD error `delta`.
fn vdbe(rule: &Rule, allowed: &[u8], epsilon: f32, alpha: f32, delta: f32) -> f32 {
    let (d, omd) = explore::vdbe_weights(allowed.len());
    explore::vdbe_update(epsilon, alpha, delta, rule.inv_sigma, d, omd)
}

/// `episodes` greedy episodes from the initial state with the table as it is: no exploration,
/// no advice, no learning, truncated after `EVAL_MAX_STEPS` actions.
pub(crate) fn evaluate(q: &[[f32; ACTIONS]], exp: &Experiment, episodes: u32) -> EvalResult {
    let mut result = EvalResult::default();
    for _ in 0..episodes {
        let mut state = task::INITIAL;
        let mut steps = 0;
        let outcome = loop {
            let allowed: Vec<u8> = (0..ACTIONS as u8)
                .filter(|a| exp.choice_mask(state) >> a & 1 == 1)
                .collect();
            let Some(action) = greedy(&q[state as usize], &allowed) else {
                break Outcome::Truncated;
            };
            let next = task::next_state(state, action);
            steps += 1;
            match next {
                task::FINAL => break Outcome::Success,
                task::FAILED => break Outcome::Failure,
                _ if steps == EVAL_MAX_STEPS => break Outcome::Truncated,
                _ => state = next,
            }
        };
        result.add(steps, outcome);
    }
    result
}
