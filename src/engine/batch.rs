//! The struct-of-arrays batch engine: one thread steps B independent environments in lockstep.
//!
//! Each slot holds one run: its current state, pending action, step count, episode index,
//! random stream and its Q-table. A slot whose episode ends starts the next one in place; a slot
//! whose run has finished all episodes takes the next run from the queue, or leaves the batch
//! when the queue is empty. After set-up the stepping loop does not allocate.
//!
//! Slots come in chunks of `LANES`: a chunk holds each field of its slots as an array (its
//! random streams word by word, its states, actions, step counts, … and their Q-tables), so one
//! pointer reaches everything a step touches and the streams of a chunk advance together in
//! vector registers. Slots are independent, so the dependency chains of many environments
//! overlap. The action choice has no data-dependent branch: the greedy action is a vector max
//! and compare over the 8 Q-values of a row, the ε coin and the random afforded action are
//! arithmetic; only the end of an episode branches. A `Kernel` picked at run time for the
//! processor (AVX-512, AVX2, or plain Rust) supplies the vector parts; every kernel gives the
//! same bits as the scalar reference.

use super::kernel::{Kernel, KernelOps, LANES, WideTables};
use super::{
    AdviceCounts, EpisodeRecord, Experiment, Outcome, Q_ROWS, RunTotal, Sink, TABLE_STATES, Tables,
    TeachingCounts, Update, initial_q, sarsa,
};
use crate::rng::{self, high, low, pick_index, xoshiro_next};
use crate::task::{ACTING_STATES, ACTIONS, FAILED, FINAL, INITIAL, REGULAR_STATES};

/// Where a batch gets its runs from.
pub trait RunQueue {
    fn next_run(&self) -> Option<u64>;
}

/// One row of a Q-table: the 8 action values of a state, one 256-bit vector.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C, align(32))]
pub struct QRow(pub [f32; ACTIONS]);

/// `LANES` slots, field by field.
#[repr(C, align(64))]
pub struct Chunk {
    /// xoshiro256++ state, word by word.
    pub rng: [[u64; LANES]; 4],
    /// This pass's draws: `x` for every slot, and `y` for `irl`.
    pub x: [u64; LANES],
    pub y: [u64; LANES],
    pub(super) steps: [u32; LANES],
    pub(super) episode: [u32; LANES],
    pub(super) advised: [u32; LANES],
    /// Σ reward of the run's episodes so far, in hundredths.
    pub(super) reward_total: [i64; LANES],
    /// The current state and pending action as one index, `state * 8 + action`: the flat
    /// position of Q(s, a) in the slot's table.
    pub(super) pair: [u16; LANES],
    /// No run in this slot: it is skipped (and leaves the batch at the end of the pass).
    pub(super) idle: [bool; LANES],
    pub(super) run: [u64; LANES],
    pub(super) q: [[QRow; Q_ROWS]; LANES],
}

impl Chunk {
    fn new() -> Box<Chunk> {
        Box::new(Chunk {
            rng: [[0; LANES]; 4],
            x: [0; LANES],
            y: [0; LANES],
            steps: [0; LANES],
            episode: [0; LANES],
            advised: [0; LANES],
            reward_total: [0; LANES],
            pair: [0; LANES],
            idle: [true; LANES],
            run: [0; LANES],
            q: [[QRow::default(); Q_ROWS]; LANES],
        })
    }

    fn stream(&self, lane: usize) -> [u64; 4] {
        std::array::from_fn(|w| self.rng[w][lane])
    }

    fn set_stream(&mut self, lane: usize, state: [u64; 4]) {
        for (w, value) in state.into_iter().enumerate() {
            self.rng[w][lane] = value;
        }
    }
}

/// One slot taken out of its chunk.
struct Slot {
    stream: [u64; 4],
    steps: u32,
    episode: u32,
    advised: u32,
    reward_total: i64,
    pair: u16,
    idle: bool,
    run: u64,
    q: [QRow; Q_ROWS],
}

impl Chunk {
    fn take(&self, k: usize) -> Slot {
        Slot {
            stream: self.stream(k),
            steps: self.steps[k],
            episode: self.episode[k],
            advised: self.advised[k],
            reward_total: self.reward_total[k],
            pair: self.pair[k],
            idle: self.idle[k],
            run: self.run[k],
            q: self.q[k],
        }
    }

    fn put(&mut self, k: usize, slot: Slot) {
        self.set_stream(k, slot.stream);
        self.steps[k] = slot.steps;
        self.episode[k] = slot.episode;
        self.advised[k] = slot.advised;
        self.reward_total[k] = slot.reward_total;
        self.pair[k] = slot.pair;
        self.idle[k] = slot.idle;
        self.run[k] = slot.run;
        self.q[k] = slot.q;
    }
}

/// Runs every run the queue hands out, `batch` at a time, with the best kernel this processor
/// has, and reports to `sink`.
pub fn run(exp: &Experiment, batch: usize, queue: &impl RunQueue, sink: &mut impl Sink) {
    run_with(Kernel::detect(), exp, batch, queue, sink);
}

/// `run` with a given kernel (which must be available on this processor).
pub fn run_with(
    kernel: Kernel,
    exp: &Experiment,
    batch: usize,
    queue: &impl RunQueue,
    sink: &mut impl Sink,
) {
    assert!(kernel.is_available(), "kernel {kernel:?} is not available");
    if !exp.batch_supported() {
        // Strategies, explorations and evaluation the batch engine does not step yet.
        super::run_reference_queue(exp, queue, sink);
        return;
    }
    assert!(
        exp.advice.as_ref().is_none_or(|a| a.policy.is_some()),
        "the batch engine advises with the built-in trainer; external advice runs in engine::external"
    );
    let tables = Tables::new(exp);
    let wide = WideTables::new(&tables);
    let capacity = batch.max(1);
    let mut engine = Batch {
        t: &tables,
        wide: &wide,
        dead_ends: exp.dead_ends(),
        chunks: (0..capacity.div_ceil(LANES))
            .map(|_| Chunk::new())
            .collect(),
        len: 0,
        idle: 0,
        finished: Vec::with_capacity(REGULAR_STATES * ACTIONS),
    };
    while engine.len < capacity {
        let Some(run) = queue.next_run() else { break };
        let b = engine.len;
        engine.len += 1;
        engine.start_run(b / LANES, b % LANES, run);
    }
    engine.chunks.truncate(engine.len.div_ceil(LANES));
    let irl = tables.advice.is_some();
    while engine.len > 0 {
        // SAFETY: `is_available` checked that the processor has the kernel's instructions.
        unsafe {
            match (kernel, irl) {
                (Kernel::Portable, false) => engine.pass_portable::<false>(queue, sink),
                (Kernel::Portable, true) => engine.pass_portable::<true>(queue, sink),
                #[cfg(target_arch = "x86_64")]
                (Kernel::Avx2, false) => engine.pass_avx2::<false>(queue, sink),
                #[cfg(target_arch = "x86_64")]
                (Kernel::Avx2, true) => engine.pass_avx2::<true>(queue, sink),
                #[cfg(target_arch = "x86_64")]
                (Kernel::Avx512, false) => engine.pass_avx512::<false>(queue, sink),
                #[cfg(target_arch = "x86_64")]
                (Kernel::Avx512, true) => engine.pass_avx512::<true>(queue, sink),
                #[cfg(not(target_arch = "x86_64"))]
                _ => unreachable!("only the portable kernel exists here"),
            }
        }
        engine.compact();
    }
}

struct Batch<'t> {
    t: &'t Tables,
    wide: &'t WideTables,
    dead_ends: Vec<u8>,
    chunks: Vec<Box<Chunk>>,
    /// Slots in use: the first `len` lanes of the chunks, in order.
    len: usize,
    /// Slots among them that went idle this pass.
    idle: usize,
    /// A finished run's table, flattened for the sink (allocated once).
    finished: Vec<f32>,
}

/// `if pick { a } else { b }` without a branch.
#[inline(always)]
fn select(pick: bool, a: u8, b: u8) -> u8 {
    b ^ ((a ^ b) & 0u8.wrapping_sub(pick as u8))
}

impl Batch<'_> {
    /// Puts run `run` into lane `k` of chunk `c`: fresh Q-table, first episode, first action.
    fn start_run(&mut self, c: usize, k: usize, run: u64) {
        let mut words = rng::run_stream_words(self.t.seed, run);
        let chunk = &mut self.chunks[c];
        let q = &mut chunk.q[k];
        for row in q.iter_mut().take(ACTING_STATES) {
            for value in row.0.iter_mut() {
                *value = initial_q(xoshiro_next(&mut words), self.t.q_init_max);
            }
        }
        // Actions not afforded are never chosen nor updated: −∞ keeps them out of every argmax
        // without masking. Their drawn values are restored for `run_finished`.
        for (row, &mask) in q.iter_mut().zip(&self.t.mask).take(ACTING_STATES) {
            for (a, value) in row.0.iter_mut().enumerate() {
                if mask >> a & 1 == 0 {
                    *value = f32::NEG_INFINITY;
                }
            }
        }
        for row in &mut q[ACTING_STATES..] {
            *row = QRow::default();
        }
        for &s in &self.dead_ends {
            q[s as usize] = QRow::default();
        }
        chunk.set_stream(k, words);
        chunk.run[k] = run;
        chunk.episode[k] = 0;
        chunk.reward_total[k] = 0;
        chunk.idle[k] = false;
        let x = self.fresh_choice_draw(c, k);
        self.start_episode(c, k, x);
    }

    /// The draws of an action choice outside the lockstep step: `x`, and for `irl` the unused `y`.
    fn fresh_choice_draw(&mut self, c: usize, k: usize) -> u64 {
        let chunk = &mut self.chunks[c];
        let mut words = chunk.stream(k);
        let x = xoshiro_next(&mut words);
        if self.t.advice.is_some() {
            xoshiro_next(&mut words);
        }
        chunk.set_stream(k, words);
        x
    }

    fn start_episode(&mut self, c: usize, k: usize, x: u64) {
        let chunk = &mut self.chunks[c];
        chunk.steps[k] = 0;
        chunk.advised[k] = 0;
        let action = self
            .t
            .choose(&chunk.q[k][INITIAL as usize].0, INITIAL as usize, x);
        chunk.pair[k] = INITIAL as u16 * ACTIONS as u16 + (action & 7) as u16;
    }

    unsafe fn pass_portable<const IRL: bool>(
        &mut self,
        queue: &impl RunQueue,
        sink: &mut impl Sink,
    ) {
        self.pass::<super::kernel::Portable, IRL>(queue, sink);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn pass_avx2<const IRL: bool>(&mut self, queue: &impl RunQueue, sink: &mut impl Sink) {
        self.pass::<super::kernel::Avx2, IRL>(queue, sink);
    }

    /// One lockstep step of every slot, a chunk at a time across lanes.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f,avx512bw,avx512dq,avx512vl")]
    unsafe fn pass_avx512<const IRL: bool>(&mut self, queue: &impl RunQueue, sink: &mut impl Sink) {
        // Step 4 chunks, then end their lanes' episodes: one 64-bit mask of ended lanes per
        // group keeps the data-dependent loop (and its mispredicted exit) out of the stepping.
        for group in (0..self.chunks.len()).step_by(4) {
            let chunks = group..(group + 4).min(self.chunks.len());
            let mut ended = 0u64;
            for c in chunks {
                // SAFETY: the processor has the instructions; every pair's state has a Q row.
                let lanes = unsafe {
                    super::kernel::Avx512::step_chunk::<IRL>(self.t, self.wide, &mut self.chunks[c])
                };
                ended |= (lanes as u64) << ((c - group) * LANES);
            }
            while ended != 0 {
                let bit = ended.trailing_zeros() as usize;
                ended &= ended - 1;
                let (c, lane) = (group + bit / LANES, bit % LANES);
                let x = self.chunks[c].x[lane];
                self.end_episode::<super::kernel::Avx2>(c, lane, x, queue, sink);
            }
        }
    }

    /// One lockstep step of every slot in the batch, chunk by chunk.
    #[inline(always)]
    fn pass<K: KernelOps, const IRL: bool>(&mut self, queue: &impl RunQueue, sink: &mut impl Sink) {
        for c in 0..self.chunks.len() {
            {
                let chunk = &mut *self.chunks[c];
                // SAFETY: the batch runs this kernel only where its instructions exist.
                unsafe {
                    K::draw_chunk(&mut chunk.rng, &mut chunk.x);
                    if IRL {
                        K::draw_chunk(&mut chunk.rng, &mut chunk.y);
                    }
                }
            }
            let mut k = 0;
            while k < LANES {
                let chunk = &mut *self.chunks[c];
                let Some(lane) = step_lanes::<K, IRL>(self.t, chunk, k) else {
                    break;
                };
                let x = chunk.x[lane];
                self.end_episode::<K>(c, lane, x, queue, sink);
                k = lane + 1;
            }
        }
    }

    /// Reports the episode of lane `k` of chunk `c` and starts what comes next: the next
    /// episode, or (`run_over`) the next run. `K` supplies the greedy choice of the first
    /// action.
    #[inline(always)]
    fn end_episode<K: KernelOps>(
        &mut self,
        c: usize,
        k: usize,
        x: u64,
        queue: &impl RunQueue,
        sink: &mut impl Sink,
    ) {
        let t = self.t;
        let chunk = &mut *self.chunks[c];
        let state = (chunk.pair[k] / ACTIONS as u16) as u8;
        let stop = t.stop[state as usize];
        let outcome = match state {
            FINAL => Outcome::Success,
            FAILED => Outcome::Failure,
            _ => Outcome::Truncated,
        };
        chunk.reward_total[k] += outcome.reward_centi(chunk.steps[k]);
        let last = chunk.episode[k] + 1 == t.episodes;
        sink.episode(
            chunk.run[k],
            chunk.episode[k],
            EpisodeRecord {
                steps: chunk.steps[k],
                outcome,
                advised: chunk.advised[k],
                teaching: if t.advice.is_some() {
                    TeachingCounts::random(chunk.advised[k])
                } else {
                    TeachingCounts::NONE
                },
                advice: if t.advice.is_some() {
                    AdviceCounts::builtin(chunk.advised[k])
                } else {
                    AdviceCounts::default()
                },
                eval: None,
                run_total: last.then_some(RunTotal {
                    reward_centi: chunk.reward_total[k],
                    eval_reward_centi: 0,
                }),
            },
        );
        chunk.episode[k] += 1;
        if chunk.episode[k] == t.episodes {
            self.run_over(c, k, queue, sink);
            return;
        }
        // Entering a stop state chose no next action, so this step's draw is the first
        // action's; after a truncation the next action was used, so draw anew.
        let x = if stop {
            x
        } else {
            self.fresh_choice_draw(c, k)
        };
        let chunk = &mut *self.chunks[c];
        chunk.steps[k] = 0;
        chunk.advised[k] = 0;
        let row = &chunk.q[k][INITIAL as usize];
        let random =
            t.actions[INITIAL as usize][pick_index(low(x), t.count[INITIAL as usize]) as usize];
        // SAFETY: the batch runs this kernel only where its instructions exist.
        let greedy = unsafe { K::greedy(row, t.mask[INITIAL as usize]) };
        let action = select(t.explore.hits(high(x)), random, greedy) & 7;
        chunk.pair[k] = INITIAL as u16 * ACTIONS as u16 + action as u16;
    }

    /// A run finished all its episodes: report its table, then start the next run in the slot,
    /// or leave it idle (it leaves the batch after the pass).
    #[cold]
    #[inline(never)]
    fn run_over(&mut self, c: usize, k: usize, queue: &impl RunQueue, sink: &mut impl Sink) {
        let chunk = &mut self.chunks[c];
        self.finished.clear();
        self.finished
            .extend(chunk.q[k][..REGULAR_STATES].iter().flat_map(|r| r.0));
        // The −∞ of actions not afforded were never touched: put back their drawn values.
        let mut words = rng::run_stream_words(self.t.seed, chunk.run[k]);
        for value in self.finished.iter_mut().take(ACTING_STATES * ACTIONS) {
            let drawn = initial_q(xoshiro_next(&mut words), self.t.q_init_max);
            if *value == f32::NEG_INFINITY {
                *value = drawn;
            }
        }
        sink.run_finished(chunk.run[k], &self.finished);
        match queue.next_run() {
            Some(run) => self.start_run(c, k, run),
            None => {
                self.chunks[c].idle[k] = true;
                self.idle += 1;
            }
        }
    }

    /// Closes the gaps that idle slots left, keeping the others in order.
    fn compact(&mut self) {
        if self.idle == 0 {
            return;
        }
        let mut kept = 0;
        for b in 0..self.len {
            let at = (b / LANES, b % LANES);
            if !self.chunks[at.0].idle[at.1] {
                if kept != b {
                    let slot = self.chunks[at.0].take(at.1);
                    self.chunks[kept / LANES].put(kept % LANES, slot);
                }
                kept += 1;
            }
        }
        for b in kept..self.len {
            self.chunks[b / LANES].idle[b % LANES] = true;
        }
        self.len = kept;
        self.idle = 0;
        self.chunks.truncate(kept.div_ceil(LANES));
    }
}

/// Steps lanes `from..` of a chunk one environment after another; stops at the first whose
/// episode ends and returns it.
#[inline(always)]
fn step_lanes<K: KernelOps, const IRL: bool>(
    t: &Tables,
    chunk: &mut Chunk,
    from: usize,
) -> Option<usize> {
    for k in from..LANES {
        if chunk.idle[k] {
            continue;
        }
        let x = chunk.x[k];
        let pair = chunk.pair[k] as usize & (TABLE_STATES * ACTIONS - 1);
        let next = t.next[pair];
        let r = t.reward[next as usize];
        let stop = t.stop[next as usize];
        let q = &mut chunk.q[k];
        // SAFETY: every state in `t.next` is below Q_ROWS (asserted by `Tables::new`), and the
        // current state comes from there or is the initial state.
        let next_row = unsafe { q.get_unchecked(next as usize) };
        // SAFETY: the batch runs this kernel only where its instructions exist.
        let greedy = unsafe { K::greedy(next_row, t.mask[next as usize]) };
        let pick = pick_index(low(x), t.count[next as usize]) as usize;
        let random = t.actions[next as usize][pick & 7];
        let mut next_action = select(t.explore.hits(high(x)), random, greedy) & 7;
        if IRL && let Some(advice) = t.advice.as_ref() {
            let y = chunk.y[k];
            let asked = advice.feedback[chunk.episode[k] as usize].hits(high(y)) & !stop;
            let advised = select(
                advice.consistency.hits(low(y)),
                advice.best[next as usize],
                advice.worst[next as usize],
            );
            next_action = select(asked, advised, next_action) & 7;
            chunk.advised[k] += asked as u32;
        }
        // As in the reference, the next action and its value come from before the update. The
        // greedy action's value is the maximum over the allowed actions (the others hold −∞).
        let q_next = match t.update {
            Update::Sarsa => next_row.0[next_action as usize],
            Update::QLearning => next_row.0[greedy as usize & 7],
        };
        // SAFETY: a table is Q_ROWS rows of 8 f32 without padding (`QRow` is `repr(C)`), and
        // `pair` = state × 8 + action with the state below Q_ROWS, as above.
        let cell = unsafe { &mut *q.as_mut_ptr().cast::<f32>().add(pair) };
        let updated = sarsa(*cell, r + t.gamma * q_next, t.alpha);
        *cell = match t.failure_q {
            Some(value) if next == FAILED => value,
            _ => updated,
        };
        chunk.pair[k] = next as u16 * ACTIONS as u16 + next_action as u16;
        chunk.steps[k] += 1;
        if stop | (chunk.steps[k] == t.max_steps) {
            return Some(k);
        }
    }
    None
}
