//! The struct-of-arrays batch engine: one thread steps B independent environments in lockstep.
//!
//! Each slot holds one run: its current state, pending action, step count, episode index,
//! random stream (four word arrays) and its Q-table (slots' tables laid out contiguously). A slot
//! whose episode ends starts the next one in place; a slot whose run has finished all episodes
//! takes the next run from the queue, or leaves the batch when the queue is empty. After set-up
//! the stepping loop does not allocate.

use super::{EpisodeRecord, Experiment, Outcome, Q_LEN, Sink, Tables, sarsa};
use crate::rng::{self, high, low, xoshiro_next};
use crate::task::{ACTING_STATES, ACTIONS, FAILED, FINAL, INITIAL, REGULAR_STATES};

/// Where a batch gets its runs from.
pub trait RunQueue {
    fn next_run(&self) -> Option<u64>;
}

/// The slots of a batch, as arrays indexed by slot.
struct Slots {
    len: usize,
    q: Vec<f32>,
    rng: [Vec<u64>; 4],
    state: Vec<u8>,
    action: Vec<u8>,
    steps: Vec<u32>,
    episode: Vec<u32>,
    advised: Vec<u32>,
    run: Vec<u64>,
}

impl Slots {
    fn with_capacity(capacity: usize) -> Slots {
        Slots {
            len: 0,
            q: vec![0.0; capacity * Q_LEN],
            rng: std::array::from_fn(|_| vec![0; capacity]),
            state: vec![0; capacity],
            action: vec![0; capacity],
            steps: vec![0; capacity],
            episode: vec![0; capacity],
            advised: vec![0; capacity],
            run: vec![0; capacity],
        }
    }

    #[inline(always)]
    fn draw(&mut self, b: usize) -> u64 {
        let mut s = [
            self.rng[0][b],
            self.rng[1][b],
            self.rng[2][b],
            self.rng[3][b],
        ];
        let x = xoshiro_next(&mut s);
        for (words, w) in self.rng.iter_mut().zip(s) {
            words[b] = w;
        }
        x
    }

    fn table(&self, b: usize) -> &[f32] {
        &self.q[b * Q_LEN..(b + 1) * Q_LEN]
    }

    /// Moves slot `from` into slot `to` (used to close the gap a finished slot leaves).
    fn move_slot(&mut self, from: usize, to: usize) {
        self.q
            .copy_within(from * Q_LEN..(from + 1) * Q_LEN, to * Q_LEN);
        for words in &mut self.rng {
            words[to] = words[from];
        }
        self.state[to] = self.state[from];
        self.action[to] = self.action[from];
        self.steps[to] = self.steps[from];
        self.episode[to] = self.episode[from];
        self.advised[to] = self.advised[from];
        self.run[to] = self.run[from];
    }
}

/// Runs every run the queue hands out, `batch` at a time, and reports to `sink`.
pub fn run(exp: &Experiment, batch: usize, queue: &impl RunQueue, sink: &mut impl Sink) {
    let tables = Tables::new(exp);
    let mut engine = Batch {
        t: &tables,
        dead_ends: exp.dead_ends(),
        slots: Slots::with_capacity(batch.max(1)),
    };
    while engine.slots.len < batch.max(1) {
        let Some(run) = queue.next_run() else { break };
        let b = engine.slots.len;
        engine.slots.len += 1;
        engine.start_run(b, run);
    }
    while engine.slots.len > 0 {
        engine.step_all(queue, sink);
    }
}

struct Batch<'t> {
    t: &'t Tables,
    dead_ends: Vec<u8>,
    slots: Slots,
}

impl Batch<'_> {
    /// Puts run `run` into slot `b`: fresh Q-table, first episode, first action.
    fn start_run(&mut self, b: usize, run: u64) {
        let words = rng::run_stream_words(self.t.seed, run);
        for (array, w) in self.slots.rng.iter_mut().zip(words) {
            array[b] = w;
        }
        let base = b * Q_LEN;
        for i in 0..ACTING_STATES * ACTIONS {
            let x = self.slots.draw(b);
            self.slots.q[base + i] = rng::unit_f32(x);
        }
        self.slots.q[base + ACTING_STATES * ACTIONS..base + Q_LEN].fill(0.0);
        for &s in &self.dead_ends {
            let row = base + s as usize * ACTIONS;
            self.slots.q[row..row + ACTIONS].fill(0.0);
        }
        self.slots.run[b] = run;
        self.slots.episode[b] = 0;
        let x = self.fresh_choice_draw(b);
        self.start_episode(b, x);
    }

    /// The draws of an action choice outside the lockstep step: `x`, and for `irl` the unused `y`.
    fn fresh_choice_draw(&mut self, b: usize) -> u64 {
        let x = self.slots.draw(b);
        if self.t.advice.is_some() {
            self.slots.draw(b);
        }
        x
    }

    fn start_episode(&mut self, b: usize, x: u64) {
        self.slots.state[b] = INITIAL;
        self.slots.steps[b] = 0;
        self.slots.advised[b] = 0;
        let row = &self.slots.q[b * Q_LEN..b * Q_LEN + ACTIONS];
        self.slots.action[b] = self.t.choose(row, INITIAL as usize, x);
    }

    /// One lockstep step of every slot in the batch.
    fn step_all(&mut self, queue: &impl RunQueue, sink: &mut impl Sink) {
        let t = self.t;
        let mut b = 0;
        while b < self.slots.len {
            let s = self.slots.state[b] as usize;
            let a = self.slots.action[b] as usize;
            let next = t.next[s * ACTIONS + a] as usize;
            let r = t.reward[next];
            let stop = t.stop[next];
            let x = self.slots.draw(b);
            let base = b * Q_LEN;
            let mut next_action =
                t.choose(&self.slots.q[base + next * ACTIONS..], next, x) as usize;
            if let Some(advice) = &t.advice {
                let y = self.slots.draw(b);
                let episode = self.slots.episode[b] as usize;
                let asked = advice.feedback[episode].hits(high(y)) & !stop;
                let advised = if advice.consistency.hits(low(y)) {
                    advice.best[next]
                } else {
                    advice.worst[next]
                } as usize;
                next_action = if asked { advised } else { next_action };
                self.slots.advised[b] += asked as u32;
            }
            let q_next = self.slots.q[base + next * ACTIONS + next_action];
            let i = base + s * ACTIONS + a;
            self.slots.q[i] = sarsa(self.slots.q[i], r + t.gamma * q_next, t.alpha);
            self.slots.state[b] = next as u8;
            self.slots.action[b] = next_action as u8;
            self.slots.steps[b] += 1;
            if (stop | (self.slots.steps[b] == t.max_steps))
                && !self.end_episode(b, x, stop, queue, sink)
            {
                continue; // slot b now holds another slot's run, not yet stepped
            }
            b += 1;
        }
    }

    /// Reports the episode of slot `b` and starts what comes next. Returns whether the caller
    /// moves on to the next slot: false when the run left the batch and the last slot's run was
    /// moved into `b`.
    #[cold]
    fn end_episode(
        &mut self,
        b: usize,
        x: u64,
        stop: bool,
        queue: &impl RunQueue,
        sink: &mut impl Sink,
    ) -> bool {
        let outcome = match self.slots.state[b] {
            FINAL => Outcome::Success,
            FAILED => Outcome::Failure,
            _ => Outcome::Truncated,
        };
        sink.episode(
            self.slots.run[b],
            self.slots.episode[b],
            EpisodeRecord {
                steps: self.slots.steps[b],
                outcome,
                advised: self.slots.advised[b],
            },
        );
        self.slots.episode[b] += 1;
        if self.slots.episode[b] < self.t.episodes {
            // Entering a stop state chose no next action, so this step's draw is the first
            // action's; after a truncation the next action was used, so draw anew.
            let x = if stop { x } else { self.fresh_choice_draw(b) };
            self.start_episode(b, x);
            return true;
        }
        sink.run_finished(
            self.slots.run[b],
            &self.slots.table(b)[..REGULAR_STATES * ACTIONS],
        );
        if let Some(run) = queue.next_run() {
            self.start_run(b, run);
            return true;
        }
        let last = self.slots.len - 1;
        if b != last {
            self.slots.move_slot(last, b);
        }
        self.slots.len -= 1;
        b == last
    }
}
