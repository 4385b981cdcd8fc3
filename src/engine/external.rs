//! The batch engine with an external advisor (`--advisor external`): the apprentice draws the
//! feedback coin L itself, and an environment that asks sends its question to the advisor and
//! waits — for the answer, or until its deadline, when it keeps its own action — while the
//! other environments of the batch keep stepping.
//!
//! It follows the draw schedule of every engine, so with an advisor that answers like the
//! built-in one (best afforded action, C = 1) and in time, its results are bit for bit those of
//! `--advisor builtin`. The transport is behind `AdviceChannel`; `crate::advice` speaks it over
//! shared memory.

use super::{
    AdviceCounts, EpisodeRecord, Experiment, Outcome, Q_LEN, RunTotal, Sink, Tables,
    TeachingCounts, Update, greedy, initial_q, sarsa,
};
use crate::engine::batch::RunQueue;
use crate::rng::{self, high, xoshiro_next};
use crate::task::{ACTING_STATES, ACTIONS, FAILED, FINAL, INITIAL, REGULAR_STATES};
use irlab_schemas::advice::{AdviceAnswer, AdviceQuery, NO_ADVICE};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Where questions go and answers come from.
pub trait AdviceChannel {
    /// Sends the questions of one step of the batch; false if no advisor is attached (the
    /// questions then time out at once).
    fn ask(&mut self, queries: &[AdviceQuery]) -> bool;
    /// Appends the answers that have arrived since the last call, and the questions no advisor
    /// will answer any more (the advisors left): they time out at once.
    fn collect(&mut self, answers: &mut Vec<AdviceAnswer>, abandoned: &mut Vec<u64>);
    /// These questions timed out: answers to them are no longer wanted.
    fn forget(&mut self, ids: &[u64]);
    /// Waits until an answer may have arrived, or `until`; `Err` if the process is asked to
    /// stop.
    fn wait(&mut self, until: Instant) -> Result<(), Stopped>;
}

impl<T: AdviceChannel + ?Sized> AdviceChannel for &mut T {
    fn ask(&mut self, queries: &[AdviceQuery]) -> bool {
        (**self).ask(queries)
    }
    fn collect(&mut self, answers: &mut Vec<AdviceAnswer>, abandoned: &mut Vec<u64>) {
        (**self).collect(answers, abandoned)
    }
    fn forget(&mut self, ids: &[u64]) {
        (**self).forget(ids)
    }
    fn wait(&mut self, until: Instant) -> Result<(), Stopped> {
        (**self).wait(until)
    }
}

/// The process was asked to stop (SIGINT, SIGTERM) while waiting for advice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stopped;

/// How long the apprentice waits, and what the questions say about where they come from.
#[derive(Debug, Clone, Copy)]
pub struct ExternalAdvice {
    pub timeout: Duration,
    /// The sweep point (0 for `irlab run`).
    pub point: u32,
}

/// Latencies of answered questions, in a histogram with four buckets per doubling.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Latencies {
    pub buckets: [u64; LATENCY_BUCKETS],
}

pub use irlab_schemas::ipc::LATENCY_BUCKETS;

impl Default for Latencies {
    fn default() -> Self {
        Latencies {
            buckets: [0; LATENCY_BUCKETS],
        }
    }
}

impl Latencies {
    fn bucket(micros: u64) -> usize {
        (((micros + 1) as f64).log2() * 4.0)
            .floor()
            .min((LATENCY_BUCKETS - 1) as f64) as usize
    }

    pub fn record(&mut self, latency: Duration) {
        self.buckets[Latencies::bucket(latency.as_micros() as u64)] += 1;
    }

    pub fn merge(&mut self, other: &Latencies) {
        for (a, b) in self.buckets.iter_mut().zip(&other.buckets) {
            *a += b;
        }
    }

    pub fn count(&self) -> u64 {
        self.buckets.iter().sum()
    }

    /// The `q`-quantile (0..=1) in milliseconds: the middle of its bucket, within 9 %.
    pub fn quantile_ms(&self, q: f64) -> Option<f64> {
        let n = self.count();
        if n == 0 {
            return None;
        }
        let rank = ((q * n as f64).ceil() as u64).clamp(1, n);
        let mut seen = 0;
        for (i, &c) in self.buckets.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let middle = 2f64.powf((i as f64 + 0.5) / 4.0) - 1.0;
                return Some(middle / 1000.0);
            }
        }
        None
    }
}

/// What the advice traffic of a run of the engine looked like beyond the per-episode counts.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct AdviceTraffic {
    pub latencies: Latencies,
    /// Answers for questions already answered or timed out (a second advisor, or too late).
    pub late_or_duplicate: u64,
}

/// A question out.
#[derive(Debug, Clone, Copy)]
struct Waiting {
    id: u64,
    next: u8,
    own: u8,
    reward: f32,
    deadline: Instant,
    asked_at: Instant,
}

struct Slot {
    rng: [u64; 4],
    q: Box<[f32; Q_LEN]>,
    state: u8,
    action: u8,
    steps: u32,
    episode: u32,
    run: u64,
    advised: u32,
    advice: AdviceCounts,
    /// Σ reward of the run's episodes so far, in hundredths.
    reward_total: i64,
    waiting: Option<Waiting>,
    idle: bool,
}

/// What this engine steps: the paper's strategy (`random`) with ε-greedy, without evaluation.
/// `Err` says what it does not, for the front ends to refuse before any work.
pub fn supports(exp: &Experiment) -> Result<(), String> {
    let advice = exp
        .advice
        .as_ref()
        .ok_or("external advice is for method irl")?;
    if advice.strategy != super::Strategy::Random
        || advice.budget.is_some()
        || advice.follow != 1.0
        || advice.bad_advice != super::BadAdvice::Worst
    {
        return Err(format!(
            "external advisors answer the strategy random (with unlimited budget, follow 1 and bad advice worst); this experiment uses advice {}",
            advice.strategy
        ));
    }
    if !matches!(exp.exploration, super::Exploration::EGreedy { .. }) {
        return Err(format!(
            "with external advisors the student explores by egreedy; this experiment uses {}",
            exp.exploration.name()
        ));
    }
    if exp.evaluation.is_some() {
        return Err("evaluation episodes (eval_every) are not run with external advisors".into());
    }
    Ok(())
}

/// Runs every run the queue hands out with questions going to `channel`.
pub fn run<C: AdviceChannel>(
    exp: &Experiment,
    batch: usize,
    queue: &impl RunQueue,
    sink: &mut impl Sink,
    channel: &mut C,
    external: &ExternalAdvice,
) -> Result<AdviceTraffic, Stopped> {
    let tables = Tables::new(exp);
    let mut engine = Engine {
        t: &tables,
        dead_ends: exp.dead_ends(),
        slots: Vec::with_capacity(batch.max(1)),
        open: HashMap::new(),
        next_id: 0,
        traffic: AdviceTraffic::default(),
        queries: Vec::new(),
        answers: Vec::new(),
        external: *external,
    };
    for _ in 0..batch.max(1) {
        let Some(run) = queue.next_run() else { break };
        let slot = engine.fresh_slot(run);
        engine.slots.push(slot);
    }
    while engine.slots.iter().any(|s| !s.idle) {
        engine.pass(queue, sink, channel)?;
    }
    Ok(engine.traffic)
}

struct Engine<'t> {
    t: &'t Tables,
    dead_ends: Vec<u8>,
    slots: Vec<Slot>,
    /// Open questions: id → slot.
    open: HashMap<u64, usize>,
    next_id: u64,
    traffic: AdviceTraffic,
    queries: Vec<AdviceQuery>,
    answers: Vec<AdviceAnswer>,
    external: ExternalAdvice,
}

impl Engine<'_> {
    fn fresh_slot(&self, run: u64) -> Slot {
        let mut rng = rng::run_stream_words(self.t.seed, run);
        let mut q = Box::new([0f32; Q_LEN]);
        for value in q.iter_mut().take(ACTING_STATES * ACTIONS) {
            *value = initial_q(xoshiro_next(&mut rng), self.t.q_init_max);
        }
        for &s in &self.dead_ends {
            q[s as usize * ACTIONS..(s as usize + 1) * ACTIONS].fill(0.0);
        }
        let mut slot = Slot {
            rng,
            q,
            state: INITIAL,
            action: 0,
            steps: 0,
            episode: 0,
            run,
            advised: 0,
            advice: AdviceCounts::default(),
            reward_total: 0,
            waiting: None,
            idle: false,
        };
        start_episode(self.t, &mut slot, None);
        slot
    }

    fn pass<C: AdviceChannel>(
        &mut self,
        queue: &impl RunQueue,
        sink: &mut impl Sink,
        channel: &mut C,
    ) -> Result<(), Stopped> {
        let advice = self.t.advice.as_ref().expect("external advice is for irl");
        let now = Instant::now();
        self.queries.clear();
        for b in 0..self.slots.len() {
            let slot = &mut self.slots[b];
            if slot.idle || slot.waiting.is_some() {
                continue;
            }
            let (s, a) = (slot.state as usize, slot.action as usize);
            let next = self.t.next[s * ACTIONS + a];
            let reward = self.t.reward[next as usize];
            let stop = self.t.stop[next as usize];
            let x = xoshiro_next(&mut slot.rng);
            let row = &slot.q[next as usize * ACTIONS..][..ACTIONS];
            let own = self.t.choose(row, next as usize, x);
            let y = xoshiro_next(&mut slot.rng);
            let asked = advice.feedback[slot.episode as usize].hits(high(y)) && !stop;
            if asked {
                slot.advice.asked += 1;
                let id = self.next_id;
                self.next_id += 1;
                self.queries.push(AdviceQuery {
                    id,
                    run: slot.run,
                    point: self.external.point,
                    episode: slot.episode,
                    step: slot.steps + 1,
                    state: next,
                    proposed: own,
                    afforded: self.t.mask[next as usize],
                    _pad: 0,
                });
                slot.waiting = Some(Waiting {
                    id,
                    next,
                    own,
                    reward,
                    deadline: now + self.external.timeout,
                    asked_at: now,
                });
                self.open.insert(id, b);
                continue;
            }
            self.finish_step(b, next, reward, own, x, queue, sink);
        }
        if !self.queries.is_empty() && !channel.ask(&self.queries) {
            // Nobody to ask: every question of this step times out now.
            let ids: Vec<u64> = self.queries.iter().map(|q| q.id).collect();
            for id in ids {
                self.resolve(id, None, true, queue, sink);
            }
        }
        self.take_answers(channel, queue, sink);
        let now = Instant::now();
        let expired: Vec<u64> = self
            .slots
            .iter()
            .filter_map(|s| s.waiting.filter(|w| w.deadline <= now).map(|w| w.id))
            .collect();
        for &id in &expired {
            self.resolve(id, None, true, queue, sink);
        }
        if !expired.is_empty() {
            channel.forget(&expired);
        }
        // When every environment waits, sleep until an answer or the first deadline.
        let all_waiting = self.slots.iter().all(|s| s.idle || s.waiting.is_some());
        if all_waiting
            && let Some(until) = self
                .slots
                .iter()
                .filter_map(|s| s.waiting.map(|w| w.deadline))
                .min()
        {
            channel.wait(until)?;
            self.take_answers(channel, queue, sink);
        }
        Ok(())
    }

    fn take_answers<C: AdviceChannel>(
        &mut self,
        channel: &mut C,
        queue: &impl RunQueue,
        sink: &mut impl Sink,
    ) {
        self.answers.clear();
        let mut abandoned = Vec::new();
        channel.collect(&mut self.answers, &mut abandoned);
        for id in abandoned {
            self.resolve(id, None, true, queue, sink);
        }
        let answers = std::mem::take(&mut self.answers);
        for answer in &answers {
            let Some(&b) = self.open.get(&answer.id) else {
                if answer.id < self.next_id {
                    self.traffic.late_or_duplicate += 1;
                }
                continue;
            };
            let slot = &mut self.slots[b];
            let w = slot.waiting.expect("an open question has a waiting slot");
            let afforded = self.t.mask[w.next as usize];
            let valid = answer.action == NO_ADVICE
                || (answer.action < ACTIONS as u8 && afforded >> answer.action & 1 == 1);
            if !valid {
                // Refused, never executed; the question stays open for a valid answer.
                slot.advice.rejected += 1;
                continue;
            }
            self.traffic.latencies.record(w.asked_at.elapsed());
            let action = (answer.action != NO_ADVICE).then_some(answer.action);
            self.resolve(answer.id, action, false, queue, sink);
        }
        self.answers = answers;
    }

    /// Closes question `id`: the advised action, or the apprentice's own.
    fn resolve(
        &mut self,
        id: u64,
        action: Option<u8>,
        timed_out: bool,
        queue: &impl RunQueue,
        sink: &mut impl Sink,
    ) {
        let Some(b) = self.open.remove(&id) else {
            return;
        };
        let slot = &mut self.slots[b];
        let w = slot
            .waiting
            .take()
            .expect("an open question has a waiting slot");
        if timed_out {
            slot.advice.timed_out += 1;
        } else {
            slot.advice.answered += 1;
        }
        if action.is_some() {
            slot.advised += 1;
        }
        // The step's x is not needed again: a step that asks does not enter a stop state.
        self.finish_step(b, w.next, w.reward, action.unwrap_or(w.own), 0, queue, sink);
    }

    /// The rest of a step once its next action is known: the update, and the episode's end.
    #[allow(clippy::too_many_arguments)]
    fn finish_step(
        &mut self,
        b: usize,
        next: u8,
        reward: f32,
        next_action: u8,
        x: u64,
        queue: &impl RunQueue,
        sink: &mut impl Sink,
    ) {
        let t = self.t;
        let slot = &mut self.slots[b];
        let (s, a) = (slot.state as usize, slot.action as usize);
        let row = &slot.q[next as usize * ACTIONS..][..ACTIONS];
        let q_next = match t.update {
            Update::Sarsa => row[next_action as usize],
            Update::QLearning => row[greedy(row, t.mask[next as usize]) as usize],
        };
        let cell = &mut slot.q[s * ACTIONS + a];
        let updated = sarsa(*cell, reward + t.gamma * q_next, t.alpha);
        *cell = match t.failure_q {
            Some(value) if next == FAILED => value,
            _ => updated,
        };
        slot.state = next;
        slot.action = next_action;
        slot.steps += 1;
        let stop = t.stop[next as usize];
        if !stop && slot.steps != t.max_steps {
            return;
        }
        let outcome = match next {
            FINAL => Outcome::Success,
            FAILED => Outcome::Failure,
            _ => Outcome::Truncated,
        };
        slot.reward_total += outcome.reward_centi(slot.steps);
        let last = slot.episode + 1 == t.episodes;
        sink.episode(
            slot.run,
            slot.episode,
            EpisodeRecord {
                steps: slot.steps,
                outcome,
                advised: slot.advised,
                teaching: TeachingCounts {
                    given: slot.advised,
                    attention: slot.advice.asked,
                    ..TeachingCounts::NONE
                },
                advice: slot.advice,
                eval: None,
                run_total: last.then_some(RunTotal {
                    reward_centi: slot.reward_total,
                    eval_reward_centi: 0,
                }),
            },
        );
        slot.episode += 1;
        if slot.episode < t.episodes {
            // As in every engine: a stop reuses this step's draw for the first action.
            start_episode(t, slot, stop.then_some(x));
            return;
        }
        sink.run_finished(slot.run, &slot.q[..REGULAR_STATES * ACTIONS]);
        match queue.next_run() {
            Some(run) => self.slots[b] = self.fresh_slot(run),
            None => self.slots[b].idle = true,
        }
    }
}

/// First action of an episode: from draw `x` of the step that ended the last one, or (`None`)
/// from fresh draws `x` and the unused `y`.
fn start_episode(t: &Tables, slot: &mut Slot, x: Option<u64>) {
    let x = x.unwrap_or_else(|| {
        let x = xoshiro_next(&mut slot.rng);
        xoshiro_next(&mut slot.rng);
        x
    });
    slot.state = INITIAL;
    slot.steps = 0;
    slot.advised = 0;
    slot.advice = AdviceCounts::default();
    let row = &slot.q[INITIAL as usize * ACTIONS..][..ACTIONS];
    slot.action = t.choose(row, INITIAL as usize, x);
}
