//! The batch engine with an external advisor (`--advisor external`): the apprentice is the
//! student of every teaching strategy — it explores by its rule, draws its own coins, keeps its
//! own budget and, under Advise, its labels — and the advisor is the teacher. An environment
//! that asks sends its question and waits — for the answer, or until its deadline, when it
//! keeps its own action — while the other environments of the batch keep stepping.
//!
//! What is sent, by strategy (the protocol is `irlab_schemas::advice`):
//! - `random` (the L coin came up), `ask-uncertain`, `ask-important`, `joint` (the student's
//!   gap against t_ask): `ADVISE_ME`, while the apprentice's budget lasts;
//! - `early`, `importance`, `mistake`, `predictive`: `MAY_DECLINE` at every step after the
//!   first of an episode while the budget lasts (the advisor applies the strategy and may
//!   answer `NO_ADVICE`); each is a step of the teacher's attention;
//! - `advise`: `CRITIQUE` of the action taken when the L coin comes up; `RIGHT`/`WRONG` move
//!   Δ(s, a) by one.
//!
//! Advice received with an action spends one unit of the apprentice's budget, and is followed
//! with probability F (`follow`) on the step's z draw.
//!
//! It follows the draw schedule of every engine, so with an advisor that answers like the
//! built-in teacher (C = 1) and in time, its results are bit for bit the reference's, for every
//! strategy and exploration rule. The transport is behind `AdviceChannel`; `crate::advice`
//! speaks it over shared memory. The stepping loop does not allocate: questions, answers and
//! the lists of environments ready to step live in buffers made once.

use super::explore::{self, Row, Rule};
use super::teach::{Strategy, gap};
use super::{
    AdviceCounts, EVAL_MAX_STEPS, EpisodeRecord, EvalResult, Evaluation, Experiment, Outcome,
    Q_LEN, RunTotal, Sink, Tables, TeachingCounts, Update, greedy, initial_q, sarsa,
};
use crate::engine::batch::RunQueue;
use crate::rng::{self, Chance, high, xoshiro_next};
use crate::task::{ACTING_STATES, ACTIONS, FAILED, FINAL, INITIAL, REGULAR_STATES};
use irlab_schemas::advice::{
    ADVISE_ME, AdviceAnswer, AdviceQuery, CRITIQUE, MAY_DECLINE, NO_ADVICE, RIGHT, WRONG, fits,
};
use std::time::{Duration, Instant};

/// Where questions go and answers come from.
pub trait AdviceChannel {
    /// Takes the questions of one round of stepping (the channel sends them now, or with the
    /// next request); false if no advisor is attached (the questions then time out at once).
    fn ask(&mut self, queries: &[AdviceQuery]) -> bool;
    /// Appends the answers that have arrived since the last call, and the questions of
    /// requests that no advisor may answer any more (the advisors that took them left): those
    /// still open are asked again if `can_ask_again`, else they time out at once.
    fn collect(&mut self, answers: &mut Vec<AdviceAnswer>, abandoned: &mut Vec<u64>);
    /// Whether a question whose request was abandoned can be asked again (an advisor is
    /// attached, or one may come).
    fn can_ask_again(&self) -> bool {
        false
    }
    /// These questions are closed (answered, or timed out): answers to them are no longer
    /// wanted. Every question asked is closed exactly once.
    fn forget(&mut self, ids: &[u64]);
    /// The apprentice has nothing to step: sends what waits to be sent, then waits until an
    /// answer may have arrived, or `until`; `Err` if the process is asked to stop.
    fn wait(&mut self, until: Instant) -> Result<(), Stopped>;
    /// Requests sent so far (for the traffic report; 0 if the channel does not count them).
    fn requests(&self) -> u64 {
        0
    }
}

impl<T: AdviceChannel + ?Sized> AdviceChannel for &mut T {
    fn ask(&mut self, queries: &[AdviceQuery]) -> bool {
        (**self).ask(queries)
    }
    fn collect(&mut self, answers: &mut Vec<AdviceAnswer>, abandoned: &mut Vec<u64>) {
        (**self).collect(answers, abandoned)
    }
    fn can_ask_again(&self) -> bool {
        (**self).can_ask_again()
    }
    fn forget(&mut self, ids: &[u64]) {
        (**self).forget(ids)
    }
    fn wait(&mut self, until: Instant) -> Result<(), Stopped> {
        (**self).wait(until)
    }
    fn requests(&self) -> u64 {
        (**self).requests()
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
    /// Requests the channel sent.
    pub requests: u64,
    /// Times the apprentice had nothing to step and waited for answers.
    pub sleeps: u64,
}

impl AdviceTraffic {
    pub fn merge(&mut self, other: &AdviceTraffic) {
        self.latencies.merge(&other.latencies);
        self.late_or_duplicate += other.late_or_duplicate;
        self.requests += other.requests;
        self.sleeps += other.sleeps;
    }
}

/// A question out.
#[derive(Debug, Clone, Copy)]
struct Waiting {
    id: u64,
    next: u8,
    own: u8,
    kind: u8,
    reward: f32,
    /// The step's third draw (the follow coin).
    z: u64,
    deadline: Instant,
    asked_at: Instant,
    /// Times the question was asked again after its request was abandoned.
    asked_again: u8,
}

/// A question whose request was abandoned is asked again at most this many times (an advisor
/// that lets go without a valid answer must not make the apprentice ask until the deadline).
const ASK_AGAIN_AT_MOST: u8 = 3;

/// One environment: a run in progress.
struct Slot {
    rng: [u64; 4],
    q: Box<[f32; Q_LEN]>,
    /// VDBE's ε(s).
    epsilon: Box<[f32; ACTING_STATES]>,
    /// Advise's Δ(s, a) = #right − #wrong (zero and untouched under the other strategies).
    labels: Box<[[i32; ACTIONS]; ACTING_STATES]>,
    state: u8,
    action: u8,
    steps: u32,
    episode: u32,
    run: u64,
    /// Advice the run may still receive; `None` is unlimited.
    budget: Option<u64>,
    /// This episode's counts.
    advised: u32,
    teaching: TeachingCounts,
    advice: AdviceCounts,
    /// Σ reward of the run's training and evaluation episodes so far, in hundredths.
    total: RunTotal,
    waiting: Option<Waiting>,
    idle: bool,
}

/// The student's side of the experiment, compiled once.
struct Student {
    rule: Rule,
    /// ε-greedy without Advise: `Tables::choose`, the batch engine's choice.
    plain: bool,
    advise: bool,
    vdbe: bool,
    ln_ratio: f32,
    strategy: Strategy,
    feedback: Vec<Chance>,
    follow: Chance,
    budget: Option<u64>,
    ask_threshold: f32,
    draws_z: bool,
    /// ε-greedy's (ε / n, ε / n + 1 − ε) and VDBE's (1 / n, 1 − 1 / n) per state.
    base_top: [(f32, f32); ACTING_STATES],
    vdbe_weights: [(f32, f32); ACTING_STATES],
    evaluation: Option<Evaluation>,
}

impl Student {
    fn new(exp: &Experiment, t: &Tables) -> Student {
        let advice = exp.advice.as_ref().expect("external advice is for irl");
        let rule = Rule::new(exp.exploration);
        let advise = advice.strategy == Strategy::Advise;
        let mut base_top = [(0.0, 0.0); ACTING_STATES];
        let mut vdbe_weights = [(0.0, 1.0); ACTING_STATES];
        for s in 0..ACTING_STATES {
            let n = t.count[s] as usize;
            base_top[s] = explore::egreedy_base_top(rule.epsilon, n);
            vdbe_weights[s] = explore::vdbe_weights(n);
        }
        Student {
            rule,
            plain: matches!(exp.exploration, super::Exploration::EGreedy { .. }) && !advise,
            advise,
            vdbe: exp.exploration.is_vdbe(),
            ln_ratio: explore::advise_ln_ratio(advice.assumed_consistency),
            strategy: advice.strategy,
            feedback: t.advice.as_ref().expect("irl").feedback.clone(),
            follow: Chance::new(advice.follow),
            budget: advice.budget,
            ask_threshold: advice.ask_threshold as f32,
            draws_z: advice.draws_z(),
            base_top,
            vdbe_weights,
            evaluation: exp.evaluation,
        }
    }

    /// The student's own action in (acting) `state` from draw `x`: its exploration rule,
    /// shaped by its labels under Advise.
    #[inline]
    fn choose(&self, t: &Tables, slot: &Slot, state: u8, x: u64) -> u8 {
        let s = state as usize;
        let row = &slot.q[s * ACTIONS..][..ACTIONS];
        if self.plain {
            return t.choose(row, s, x);
        }
        let n = t.count[s] as usize;
        let actions = &t.actions[s][..n];
        let mut values = [0f32; ACTIONS];
        for (v, &a) in values.iter_mut().zip(actions) {
            *v = row[a as usize];
        }
        let r = Row {
            values: &values[..n],
            actions,
        };
        let epsilon = slot.epsilon[s];
        let index = if self.advise {
            let mut deltas = [0i32; ACTIONS];
            for (d, &a) in deltas.iter_mut().zip(actions) {
                *d = slot.labels[s][a as usize];
            }
            explore::advise_choose(
                &self.rule,
                r,
                epsilon,
                self.base_top[s],
                &deltas[..n],
                self.ln_ratio,
                x,
            )
        } else {
            explore::choose(&self.rule, r, epsilon, x)
        };
        actions.get(index).copied().unwrap_or(0)
    }

    /// What the student sends at a non-stop step into `next` with the step's draw `y`, if
    /// anything: the kind of the question.
    #[inline]
    fn question(&self, t: &Tables, slot: &Slot, next: u8, y: u64) -> Option<u8> {
        let coin = || self.feedback[slot.episode as usize].hits(high(y));
        if self.advise {
            return coin().then_some(CRITIQUE);
        }
        if slot.budget == Some(0) {
            return None;
        }
        let n = next as usize;
        let student_gap = || gap(&slot.q[n * ACTIONS..][..ACTIONS], t.mask[n]);
        let asks = match self.strategy {
            Strategy::Random => coin(),
            Strategy::AskUncertain | Strategy::Joint => student_gap() < self.ask_threshold,
            Strategy::AskImportant => student_gap() > self.ask_threshold,
            Strategy::Early | Strategy::Importance | Strategy::Mistake | Strategy::Predictive => {
                true
            }
            Strategy::Advise => false,
        };
        asks.then_some(if self.strategy.teacher_watches() {
            MAY_DECLINE
        } else {
            ADVISE_ME
        })
    }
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
    let batch = batch.max(1);
    // Question ids are (sequence number, slot): the slot of an answer is in its id.
    let shift = (usize::BITS - (batch.max(2) - 1).leading_zeros()).max(1);
    let mut engine = Engine {
        s: Student::new(exp, &tables),
        t: &tables,
        dead_ends: exp.dead_ends(),
        slots: Vec::with_capacity(batch),
        ready: Vec::with_capacity(batch),
        stepping: Vec::with_capacity(batch),
        shift,
        next_seq: 0,
        open: 0,
        next_deadline: None,
        traffic: AdviceTraffic::default(),
        queries: Vec::with_capacity(batch),
        answers: Vec::with_capacity(batch),
        abandoned: Vec::new(),
        closed: Vec::with_capacity(batch),
        external: *external,
    };
    for b in 0..batch {
        let Some(run) = queue.next_run() else { break };
        let slot = engine.fresh_slot(run);
        engine.slots.push(slot);
        engine.ready.push(b as u32);
    }
    loop {
        engine.take_answers(channel, queue, sink);
        engine.expire(channel, queue, sink);
        if !engine.ready.is_empty() {
            engine.round(queue, sink);
            if !engine.queries.is_empty() {
                if !channel.ask(&engine.queries) {
                    // Nobody to ask: every question of this round times out now.
                    for i in 0..engine.queries.len() {
                        let id = engine.queries[i].id;
                        engine.resolve(id, None, queue, sink);
                    }
                    channel.forget(&engine.closed);
                    engine.closed.clear();
                }
                engine.queries.clear();
            }
            continue;
        }
        if engine.open == 0 {
            break;
        }
        let until = engine
            .next_deadline
            .unwrap_or_else(|| Instant::now() + engine.external.timeout);
        engine.traffic.sleeps += 1;
        channel.wait(until)?;
    }
    engine.traffic.requests = channel.requests();
    Ok(engine.traffic)
}

struct Engine<'t> {
    t: &'t Tables,
    s: Student,
    dead_ends: Vec<u8>,
    slots: Vec<Slot>,
    /// Slots that can step now, and the ones stepping in this round.
    ready: Vec<u32>,
    stepping: Vec<u32>,
    shift: u32,
    next_seq: u64,
    /// Slots waiting for an answer.
    open: usize,
    /// No open question has an earlier deadline (it may be an answered one's).
    next_deadline: Option<Instant>,
    traffic: AdviceTraffic,
    queries: Vec<AdviceQuery>,
    answers: Vec<AdviceAnswer>,
    abandoned: Vec<u64>,
    /// Questions closed since the channel was last told.
    closed: Vec<u64>,
    external: ExternalAdvice,
}

impl Engine<'_> {
    fn fresh_slot(&self, run: u64) -> Slot {
        let mut slot = Slot {
            rng: [0; 4],
            q: Box::new([0f32; Q_LEN]),
            epsilon: Box::new([0f32; ACTING_STATES]),
            labels: Box::new([[0i32; ACTIONS]; ACTING_STATES]),
            state: INITIAL,
            action: 0,
            steps: 0,
            episode: 0,
            run,
            budget: None,
            advised: 0,
            teaching: TeachingCounts::NONE,
            advice: AdviceCounts::default(),
            total: RunTotal::default(),
            waiting: None,
            idle: false,
        };
        start_run(self.t, &self.s, &self.dead_ends, &mut slot, run);
        slot
    }

    /// One step of every slot that was ready; the questions asked go to `self.queries`.
    fn round(&mut self, queue: &impl RunQueue, sink: &mut impl Sink) {
        std::mem::swap(&mut self.ready, &mut self.stepping);
        let now = Instant::now();
        for i in 0..self.stepping.len() {
            let b = self.stepping[i] as usize;
            self.step(b, now, queue, sink);
        }
        self.stepping.clear();
    }

    fn step(&mut self, b: usize, now: Instant, queue: &impl RunQueue, sink: &mut impl Sink) {
        let t = self.t;
        let slot = &mut self.slots[b];
        let (s, a) = (slot.state as usize, slot.action as usize);
        let next = t.next[s * ACTIONS + a];
        let reward = t.reward[next as usize];
        let x = xoshiro_next(&mut slot.rng);
        let y = xoshiro_next(&mut slot.rng);
        let z = if self.s.draws_z {
            xoshiro_next(&mut slot.rng)
        } else {
            0
        };
        if t.stop[next as usize] {
            self.finish_step(b, next, reward, 0, x, queue, sink);
            return;
        }
        let own = self.s.choose(t, slot, next, x);
        let Some(kind) = self.s.question(t, slot, next, y) else {
            self.finish_step(b, next, reward, own, x, queue, sink);
            return;
        };
        slot.advice.asked += 1;
        if kind != CRITIQUE {
            slot.teaching.attention += 1;
            slot.teaching.asks += self.s.strategy.student_asks() as u32;
        }
        let id = self.next_seq << self.shift | b as u64;
        self.next_seq += 1;
        let deadline = now + self.external.timeout;
        slot.waiting = Some(Waiting {
            id,
            next,
            own,
            kind,
            reward,
            z,
            deadline,
            asked_at: now,
            asked_again: 0,
        });
        self.queries.push(self.query(b));
        self.open += 1;
        if self.next_deadline.is_none_or(|d| deadline < d) {
            self.next_deadline = Some(deadline);
        }
    }

    /// The question slot `b` has open.
    fn query(&self, b: usize) -> AdviceQuery {
        let slot = &self.slots[b];
        let w = slot.waiting.expect("an open question");
        AdviceQuery {
            id: w.id,
            run: slot.run,
            point: self.external.point,
            episode: slot.episode,
            step: slot.steps + 1,
            state: w.next,
            proposed: w.own,
            afforded: self.t.mask[w.next as usize],
            kind: w.kind,
        }
    }

    /// The slot whose open question is `id`, if it is open.
    fn open_slot(&self, id: u64) -> Option<usize> {
        let b = (id & ((1 << self.shift) - 1)) as usize;
        let slot = self.slots.get(b)?;
        slot.waiting.is_some_and(|w| w.id == id).then_some(b)
    }

    fn take_answers<C: AdviceChannel>(
        &mut self,
        channel: &mut C,
        queue: &impl RunQueue,
        sink: &mut impl Sink,
    ) {
        channel.collect(&mut self.answers, &mut self.abandoned);
        let now = Instant::now();
        for i in 0..self.answers.len() {
            let answer = self.answers[i];
            let Some(b) = self.open_slot(answer.id) else {
                if answer.id >> self.shift < self.next_seq {
                    self.traffic.late_or_duplicate += 1;
                }
                continue;
            };
            let slot = &mut self.slots[b];
            let w = slot.waiting.expect("an open question has a waiting slot");
            if !fits(w.kind, self.t.mask[w.next as usize], answer.action) {
                // Refused, never executed; the question stays open for a valid answer.
                slot.advice.rejected += 1;
                continue;
            }
            self.traffic
                .latencies
                .record(now.saturating_duration_since(w.asked_at));
            self.resolve(answer.id, Some(answer.action), queue, sink);
        }
        self.answers.clear();
        // After the answers: a request whose advisor answered and let go shows as abandoned,
        // and its questions are closed by now. Those still open lost their advisor: they are
        // asked again (with their first deadline, at most `ASK_AGAIN_AT_MOST` times), or time
        // out now if no one can be asked.
        let again = channel.can_ask_again();
        for i in 0..self.abandoned.len() {
            let id = self.abandoned[i];
            let retry = self.open_slot(id).filter(|&b| {
                again
                    && self.slots[b]
                        .waiting
                        .is_some_and(|w| w.asked_again < ASK_AGAIN_AT_MOST)
            });
            match retry {
                Some(b) => {
                    let query = self.query(b);
                    self.queries.push(query);
                    if let Some(w) = self.slots[b].waiting.as_mut() {
                        w.asked_again += 1;
                    }
                }
                None => self.resolve(id, None, queue, sink),
            }
        }
        self.abandoned.clear();
        if !self.queries.is_empty() {
            if !channel.ask(&self.queries) {
                for i in 0..self.queries.len() {
                    let id = self.queries[i].id;
                    self.resolve(id, None, queue, sink);
                }
            }
            self.queries.clear();
        }
        if !self.closed.is_empty() {
            channel.forget(&self.closed);
            self.closed.clear();
        }
    }

    /// Times out the questions whose deadline has passed.
    fn expire<C: AdviceChannel>(
        &mut self,
        channel: &mut C,
        queue: &impl RunQueue,
        sink: &mut impl Sink,
    ) {
        let now = Instant::now();
        if self.next_deadline.is_none_or(|d| d > now) {
            return;
        }
        let mut next = None;
        for b in 0..self.slots.len() {
            let Some(w) = self.slots[b].waiting else {
                continue;
            };
            if w.deadline <= now {
                self.resolve(w.id, None, queue, sink);
            } else if next.is_none_or(|d| w.deadline < d) {
                next = Some(w.deadline);
            }
        }
        self.next_deadline = next;
        if !self.closed.is_empty() {
            channel.forget(&self.closed);
            self.closed.clear();
        }
    }

    /// Closes question `id` with the advisor's answer (`None`: timed out), and finishes its
    /// step.
    fn resolve(
        &mut self,
        id: u64,
        answer: Option<u8>,
        queue: &impl RunQueue,
        sink: &mut impl Sink,
    ) {
        let Some(b) = self.open_slot(id) else {
            return;
        };
        self.open -= 1;
        self.closed.push(id);
        let s = &self.s;
        let slot = &mut self.slots[b];
        let w = slot.waiting.take().expect("an open question");
        let mut next_action = w.own;
        match answer {
            None => slot.advice.timed_out += 1,
            Some(NO_ADVICE) => slot.advice.answered += 1,
            Some(label @ (RIGHT | WRONG)) => {
                slot.advice.answered += 1;
                let cell = &mut slot.labels[w.next as usize][w.own as usize];
                let counts = &mut slot.teaching;
                counts.feedback_given += 1;
                if label == RIGHT {
                    *cell = cell.saturating_add(1);
                    counts.feedback_right += 1;
                } else {
                    *cell = cell.saturating_sub(1);
                    counts.feedback_wrong += 1;
                }
            }
            Some(action) => {
                slot.advice.answered += 1;
                slot.teaching.given += 1;
                if let Some(left) = slot.budget.as_mut() {
                    *left -= 1;
                    if *left == 0 {
                        slot.teaching.budget_out = true;
                    }
                }
                if s.follow.hits(high(w.z)) {
                    next_action = action;
                    slot.advised += 1;
                }
            }
        }
        // The step's x is not needed again: a step that asks does not enter a stop state.
        self.finish_step(b, w.next, w.reward, next_action, 0, queue, sink);
    }

    /// The rest of a step once its next action is known: the update, and the episode's end.
    /// The slot is ready to step again afterwards (unless it has no run left).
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
        let stop = t.stop[next as usize];
        let old = slot.q[s * ACTIONS + a];
        let target = if stop {
            reward
        } else {
            let row = &slot.q[next as usize * ACTIONS..][..ACTIONS];
            let q_next = match t.update {
                Update::Sarsa => row[next_action as usize],
                Update::QLearning => row[greedy(row, t.mask[next as usize]) as usize],
            };
            reward + t.gamma * q_next
        };
        slot.q[s * ACTIONS + a] = match t.failure_q {
            Some(value) if next == FAILED => value,
            _ => sarsa(old, target, t.alpha),
        };
        if self.s.vdbe {
            let (d, omd) = self.s.vdbe_weights[s];
            slot.epsilon[s] = explore::vdbe_update(
                slot.epsilon[s],
                t.alpha,
                target - old,
                self.s.rule.inv_sigma,
                d,
                omd,
            );
        }
        slot.state = next;
        slot.action = next_action;
        slot.steps += 1;
        if !stop && slot.steps != t.max_steps {
            self.ready.push(b as u32);
            return;
        }
        let outcome = match next {
            FINAL => Outcome::Success,
            FAILED => Outcome::Failure,
            _ => Outcome::Truncated,
        };
        slot.total.reward_centi += outcome.reward_centi(slot.steps);
        let eval = self
            .s
            .evaluation
            .filter(|e| (slot.episode + 1).is_multiple_of(e.every))
            .map(|e| evaluate(t, &slot.q, e.episodes));
        if let Some(e) = &eval {
            slot.total.eval_reward_centi += e.reward_centi;
        }
        let last = slot.episode + 1 == t.episodes;
        sink.episode(
            slot.run,
            slot.episode,
            EpisodeRecord {
                steps: slot.steps,
                outcome,
                advised: slot.advised,
                teaching: TeachingCounts {
                    budget_left: slot.budget,
                    ..slot.teaching
                },
                advice: slot.advice,
                eval,
                run_total: last.then_some(slot.total),
            },
        );
        slot.episode += 1;
        if slot.episode < t.episodes {
            // As in every engine: a stop reuses this step's draw for the first action.
            start_episode(t, &self.s, slot, stop.then_some(x));
            self.ready.push(b as u32);
            return;
        }
        sink.run_finished(slot.run, &slot.q[..REGULAR_STATES * ACTIONS]);
        match queue.next_run() {
            Some(run) => {
                start_run(t, &self.s, &self.dead_ends, slot, run);
                self.ready.push(b as u32);
            }
            None => slot.idle = true,
        }
    }
}

/// Sets `slot` to the start of run `run` (the schedule's rule 1, then the first action).
fn start_run(t: &Tables, student: &Student, dead_ends: &[u8], slot: &mut Slot, run: u64) {
    slot.rng = rng::run_stream_words(t.seed, run);
    slot.q.fill(0.0);
    for value in slot.q.iter_mut().take(ACTING_STATES * ACTIONS) {
        *value = initial_q(xoshiro_next(&mut slot.rng), t.q_init_max);
    }
    for &s in dead_ends {
        slot.q[s as usize * ACTIONS..(s as usize + 1) * ACTIONS].fill(0.0);
    }
    slot.epsilon.fill(student.rule.epsilon0);
    if student.advise {
        slot.labels.fill([0; ACTIONS]);
    }
    slot.run = run;
    slot.episode = 0;
    slot.budget = student.budget;
    slot.total = RunTotal::default();
    slot.waiting = None;
    slot.idle = false;
    start_episode(t, student, slot, None);
}

/// First action of an episode: from draw `x` of the step that ended the last one, or
/// (`None`) from fresh draws (x, and the unused y and z).
fn start_episode(t: &Tables, student: &Student, slot: &mut Slot, x: Option<u64>) {
    let x = x.unwrap_or_else(|| {
        let x = xoshiro_next(&mut slot.rng);
        xoshiro_next(&mut slot.rng);
        if student.draws_z {
            xoshiro_next(&mut slot.rng);
        }
        x
    });
    slot.state = INITIAL;
    slot.steps = 0;
    slot.advised = 0;
    slot.teaching = TeachingCounts::NONE;
    slot.advice = AdviceCounts::default();
    slot.action = student.choose(t, slot, INITIAL, x);
}

/// `episodes` greedy episodes from the initial state with the table as it is: no exploration,
/// no advice, no learning, no draws, truncated after `EVAL_MAX_STEPS` actions.
fn evaluate(t: &Tables, q: &[f32; Q_LEN], episodes: u32) -> EvalResult {
    let mut result = EvalResult::default();
    for _ in 0..episodes {
        let mut state = INITIAL;
        let mut steps = 0;
        let outcome = loop {
            let s = state as usize;
            if t.count[s] == 0 {
                break Outcome::Truncated;
            }
            let action = greedy(&q[s * ACTIONS..][..ACTIONS], t.mask[s]);
            let next = t.next[s * ACTIONS + action as usize];
            steps += 1;
            match next {
                FINAL => break Outcome::Success,
                FAILED => break Outcome::Failure,
                _ if steps == EVAL_MAX_STEPS => break Outcome::Truncated,
                _ => state = next,
            }
        };
        result.add(steps, outcome);
    }
    result
}
