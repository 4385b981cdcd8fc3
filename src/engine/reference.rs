//! The scalar reference: one run at a time, written as the paper's algorithms read. Every fast
//! engine is tested against it bit for bit.

use super::{AdviceCounts, EpisodeRecord, Experiment, Method, Outcome, Sink, Update, initial_q};
use crate::rng::{self, Chance, draw, high, low, pick_index};
use crate::task::{self, ACTING_STATES, ACTIONS, REGULAR_STATES};
use rand_xoshiro::Xoshiro256PlusPlus;

const BUILTIN_ONLY: &str = "the reference engine advises with the built-in trainer; external advice runs in engine::external";

/// Algorithm 1 / 3: ε-greedy over the agent's action set in `state`.
fn select_action(exp: &Experiment, q: &[[f32; ACTIONS]], state: u8, x: u64) -> u8 {
    let choices: Vec<u8> = (0..ACTIONS as u8)
        .filter(|&a| exp.choice_mask(state) >> a & 1 == 1)
        .collect();
    if Chance::new(exp.learning.epsilon).hits(high(x)) {
        let index = pick_index(low(x), choices.len() as u32) as usize;
        choices.get(index).copied().unwrap_or(0)
    } else {
        let mut best: Option<u8> = None;
        for &a in &choices {
            if best.is_none_or(|b| q[state as usize][a as usize] > q[state as usize][b as usize]) {
                best = Some(a);
            }
        }
        best.unwrap_or(0)
    }
}

/// Runs every episode of run `run` and reports them to `sink`.
pub fn run(exp: &Experiment, run: u64, sink: &mut impl Sink) {
    run_observed(exp, run, sink, &mut |_, _, _| {});
}

/// `run`, also telling `observe` every transition `(state, action, next state)` taken: what an
/// exploring agent sees of the task.
pub fn run_observed(
    exp: &Experiment,
    run: u64,
    sink: &mut impl Sink,
    observe: &mut impl FnMut(u8, u8, u8),
) {
    let mut rng: Xoshiro256PlusPlus = rng::run_stream(exp.seed, run);
    let alpha = exp.learning.alpha;
    let gamma = exp.learning.gamma;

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

    let irl = exp.method == Method::Irl;
    let advice = exp.advice.as_ref();
    let mut feedback = advice.map_or(0.0, |a| a.feedback);

    for episode in 0..exp.episodes {
        let mut state = task::INITIAL;
        let x = draw(&mut rng);
        if irl {
            draw(&mut rng); // the first action of an episode is never advised
        }
        let mut action = select_action(exp, &q, state, x);
        let mut steps = 0u32;
        let mut advised = 0u32;
        let outcome = loop {
            let next = task::next_state(state, action);
            observe(state, action, next);
            let r = task::reward(next);
            steps += 1;
            let (s, a) = (state as usize, action as usize);
            if task::is_terminal(next) || dead_ends.contains(&next) {
                match (next, exp.learning.failure_q) {
                    (task::FAILED, Some(value)) => q[s][a] = value,
                    _ => q[s][a] += alpha * (r - q[s][a]),
                }
                break match next {
                    task::FINAL => Outcome::Success,
                    task::FAILED => Outcome::Failure,
                    _ => Outcome::Truncated,
                };
            }
            let x = draw(&mut rng);
            let mut next_action = select_action(exp, &q, next, x);
            if let Some(advice) = advice {
                let y = draw(&mut rng);
                if Chance::new(feedback).hits(high(y)) {
                    let consistent = Chance::new(advice.consistency).hits(low(y));
                    let policy = advice.policy.as_ref().expect(BUILTIN_ONLY);
                    next_action = policy.advise(next, consistent);
                    advised += 1;
                }
            }
            let q_next = match exp.learning.update {
                Update::Sarsa => q[next as usize][next_action as usize],
                Update::QLearning => (0..ACTIONS)
                    .filter(|&b| exp.choice_mask(next) >> b & 1 == 1)
                    .map(|b| q[next as usize][b])
                    .fold(f32::NEG_INFINITY, f32::max),
            };
            let target = r + gamma * q_next;
            q[s][a] += alpha * (target - q[s][a]);
            if steps == exp.max_steps {
                break Outcome::Truncated;
            }
            state = next;
            action = next_action;
        };
        sink.episode(
            run,
            episode,
            EpisodeRecord {
                steps,
                outcome,
                advised,
                advice: AdviceCounts::builtin(advised),
            },
        );
        if let Some(advice) = advice {
            feedback *= advice.decay;
        }
    }
    let flat: Vec<f32> = q.iter().flatten().copied().collect();
    sink.run_finished(run, &flat);
}
