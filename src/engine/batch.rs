//! The batch engine: one thread steps many independent environments in lockstep, in chunks of
//! lanes that a vector kernel steps together (`engine::kernel`).
//!
//! Each lane holds one run: its compact Q-table, random stream, pending pair, step count and
//! episode. Chunks are stepped a block at a time, two chunks together (`kernel::step`; one at a
//! time where two chunks' vectors overflow the registers: advised runs on AVX2); episode
//! ends stay inside the vector loop. After a block this module hands the compress-stored episode
//! records to the sink and, when the block ended early or a run ended in it, does in plain code
//! what the vector loop leaves out: evaluation episodes (on the lane's table as the episode
//! before them left it: the block ends right after that episode), a truncated episode (whose
//! next first action takes fresh draws), a run's end (the lane went quiet in the block; its
//! table goes to the sink, the lane takes the next run from the queue or goes idle). Once the
//! queue is empty, idle lanes are squeezed out so that fewer chunks step. After set-up the
//! stepping does not allocate.

use super::kernel::layout::{FULL, Layout, ROWS, Recorded, record};
use super::kernel::simd::Simd;
use super::kernel::{Kernel, layout::BLOCK};
use super::{
    AdviceCounts, EpisodeRecord, EvalResult, Evaluation, Experiment, Outcome, PlainEpisode,
    RunTotal, Sink, Tables, TeachingCounts,
};
use crate::rng::{self, xoshiro_next};
use crate::task::PAIRS;

/// Where a batch gets its runs from.
pub trait RunQueue {
    fn next_run(&self) -> Option<u64>;
}

/// `L` values of one field of a chunk's lanes, aligned for vector loads.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub struct Row<T, const L: usize>(pub [T; L]);

/// Episode records of a block, field by field: one per episode that ended in the vector loop.
pub struct Records {
    /// The steps, with the meta bits when `packed` (`layout::record`).
    pub(crate) steps: Box<[u32]>,
    /// The lane number, and the kind of stop (`layout::record`), when not `packed`.
    pub(crate) meta: Box<[u32]>,
    pub(crate) advised: Box<[u32]>,
    /// The teaching strategy's counts, and the budget left (`AdviceLayout::teaching`).
    pub(crate) given: Box<[u32]>,
    pub(crate) asks: Box<[u32]>,
    pub(crate) attention: Box<[u32]>,
    pub(crate) budget: Box<[u32]>,
    /// Advise: the labels given, and those that said right.
    pub(crate) feedback: Box<[u32]>,
    pub(crate) right: Box<[u32]>,
    pub(crate) len: usize,
    pub(crate) packed: bool,
}

/// `L` lanes, field by field.
pub struct Chunk<const L: usize> {
    /// xoshiro256++ state word by word: where each lane's stream stands.
    pub(crate) rng: [[u64; L]; 4],
    /// The pending pair, as a cell `state * stride + slot` of the lane's table.
    pub(crate) cell: Row<u32, L>,
    /// The state the pending pair leads to.
    pub(crate) next: Row<u32, L>,
    /// Q of the pending pair, read when its action was chosen.
    pub(crate) q_sa: Row<f32, L>,
    /// VDBE's ε of the pending pair's state, read when its action was chosen.
    pub(crate) eps_sa: Row<f32, L>,
    pub(crate) steps: Row<u32, L>,
    /// Episodes the lane's run has finished (and reported to the sink).
    pub(crate) episode: Row<u32, L>,
    /// Finished episodes at which the kernel stops the lane: the run's last episode (the lane
    /// goes quiet for the rest of the block), or the one after which the lane's next
    /// evaluation is due if that comes first (the block ends after it).
    pub(crate) until: Row<u32, L>,
    /// The advice followed in the episode.
    pub(crate) advised: Row<u32, L>,
    /// The teaching strategy's counts in the episode, and the budget left in the run.
    pub(crate) given: Row<u32, L>,
    pub(crate) asks: Row<u32, L>,
    pub(crate) attention: Row<u32, L>,
    pub(crate) budget: Row<u32, L>,
    /// Advise's labels in the episode, and those that said right.
    pub(crate) feedback: Row<u32, L>,
    pub(crate) right: Row<u32, L>,
    /// The budget left when the lane's episode started (to tell the episode it ran out in).
    pub(crate) budget_before: [u32; L],
    /// Lanes with a run (bit k: lane k).
    pub(crate) active: u32,
    pub(crate) run: [u64; L],
    /// Σ reward of the run's episodes so far, in hundredths.
    pub(crate) reward_total: [i64; L],
    /// Σ reward of the run's evaluation episodes so far, in hundredths.
    pub(crate) eval_total: [i64; L],
    /// This block's draws: for step i, draw d of the lanes in rows `2 (k i + d)` and the next.
    pub(crate) draws: Box<[Row<u32, L>]>,
    pub(crate) records: Records,
    /// The lanes' tables, one after another (`Layout::table_len` floats each).
    pub(crate) q: Box<[Row<f32, 16>]>,
    /// `predictive`: per lane, `ROWS` entries, the slot last seen taken in each state
    /// (`NEVER_SEEN` before the first).
    pub(crate) seen: Box<[u32]>,
    /// VDBE: per lane, `ROWS` entries, ε(s).
    pub(crate) eps: Box<[f32]>,
    /// Advise: per lane, Δ(s, a) = #right − #wrong of each cell of its table (the same cells).
    pub(crate) labels: Box<[Row<i32, 16>]>,
    /// The lanes' initial tables as the reference keeps them (`FULL` floats each): where a
    /// run's final table takes the values of the actions it never chose from.
    pub(crate) initial: Box<[f32]>,
}

impl<const L: usize> Chunk<L> {
    fn new(layout: &Layout) -> Box<Chunk<L>> {
        let records = BLOCK * L + L;
        let q_len = L * layout.table_len();
        assert!(
            q_len.is_multiple_of(16) && L <= 16,
            "a chunk is at most 16 lanes of whole rows"
        );
        Box::new(Chunk {
            rng: [[0; L]; 4],
            cell: Row([0; L]),
            next: Row([0; L]),
            q_sa: Row([0.0; L]),
            eps_sa: Row([0.0; L]),
            steps: Row([0; L]),
            episode: Row([0; L]),
            until: Row([0; L]),
            advised: Row([0; L]),
            given: Row([0; L]),
            asks: Row([0; L]),
            attention: Row([0; L]),
            budget: Row([0; L]),
            feedback: Row([0; L]),
            right: Row([0; L]),
            budget_before: [0; L],
            active: 0,
            run: [0; L],
            reward_total: [0; L],
            eval_total: [0; L],
            draws: vec![Row([0; L]); 2 * BLOCK * layout.draws_per_choice()].into_boxed_slice(),
            records: Records {
                steps: vec![0; records].into_boxed_slice(),
                meta: vec![0; records].into_boxed_slice(),
                advised: vec![0; records].into_boxed_slice(),
                given: vec![0; records].into_boxed_slice(),
                asks: vec![0; records].into_boxed_slice(),
                attention: vec![0; records].into_boxed_slice(),
                budget: vec![0; records].into_boxed_slice(),
                feedback: vec![0; records].into_boxed_slice(),
                right: vec![0; records].into_boxed_slice(),
                len: 0,
                packed: true,
            },
            q: vec![Row([0.0; 16]); q_len / 16].into_boxed_slice(),
            seen: vec![NEVER_SEEN; L * ROWS].into_boxed_slice(),
            eps: vec![0.0; L * ROWS].into_boxed_slice(),
            labels: vec![
                Row([0; 16]);
                if layout.advise().is_some() {
                    q_len / 16
                } else {
                    0
                }
            ]
            .into_boxed_slice(),
            initial: vec![0.0; L * FULL].into_boxed_slice(),
        })
    }

    /// Lane `k`'s compact table (`len` floats) and initial table.
    fn tables(&mut self, k: usize, len: usize) -> (&mut [f32], &mut [f32]) {
        (
            &mut flat(&mut self.q)[k * len..(k + 1) * len],
            &mut self.initial[k * FULL..(k + 1) * FULL],
        )
    }

    /// Lane `k`'s labels Δ (`len` cells, as its table; none without Advise).
    fn labels(&mut self, k: usize, len: usize) -> &mut [i32] {
        flat(&mut self.labels)
            .get_mut(k * len..(k + 1) * len)
            .unwrap_or_default()
    }

    /// Lane `k`'s fields, its table apart.
    fn lane(&self, k: usize) -> Lane {
        Lane {
            words: self.stream(k),
            cell: self.cell.0[k],
            next: self.next.0[k],
            q_sa: self.q_sa.0[k],
            eps_sa: self.eps_sa.0[k],
            steps: self.steps.0[k],
            episode: self.episode.0[k],
            until: self.until.0[k],
            advised: self.advised.0[k],
            given: self.given.0[k],
            asks: self.asks.0[k],
            attention: self.attention.0[k],
            budget: self.budget.0[k],
            feedback: self.feedback.0[k],
            right: self.right.0[k],
            budget_before: self.budget_before[k],
            seen: std::array::from_fn(|s| self.seen[k * ROWS + s]),
            eps: std::array::from_fn(|s| self.eps[k * ROWS + s]),
            run: self.run[k],
            reward_total: self.reward_total[k],
            eval_total: self.eval_total[k],
        }
    }

    /// Puts `lane` into lane `k`, which then has a run.
    fn set_lane(&mut self, k: usize, lane: Lane) {
        self.set_stream(k, lane.words);
        self.cell.0[k] = lane.cell;
        self.next.0[k] = lane.next;
        self.q_sa.0[k] = lane.q_sa;
        self.eps_sa.0[k] = lane.eps_sa;
        self.steps.0[k] = lane.steps;
        self.episode.0[k] = lane.episode;
        self.until.0[k] = lane.until;
        self.advised.0[k] = lane.advised;
        self.given.0[k] = lane.given;
        self.asks.0[k] = lane.asks;
        self.attention.0[k] = lane.attention;
        self.budget.0[k] = lane.budget;
        self.feedback.0[k] = lane.feedback;
        self.right.0[k] = lane.right;
        self.budget_before[k] = lane.budget_before;
        self.seen[k * ROWS..(k + 1) * ROWS].copy_from_slice(&lane.seen);
        self.eps[k * ROWS..(k + 1) * ROWS].copy_from_slice(&lane.eps);
        self.run[k] = lane.run;
        self.reward_total[k] = lane.reward_total;
        self.eval_total[k] = lane.eval_total;
        self.active |= 1 << k;
    }

    fn stream(&self, k: usize) -> [u64; 4] {
        std::array::from_fn(|w| self.rng[w][k])
    }

    fn set_stream(&mut self, k: usize, words: [u64; 4]) {
        for (w, value) in words.into_iter().enumerate() {
            self.rng[w][k] = value;
        }
    }
}

/// What an episode of a lane counted beside its steps (irl).
#[derive(Clone, Copy, Default)]
struct Counts {
    advised: u32,
    given: u32,
    asks: u32,
    attention: u32,
    budget: u32,
    feedback: u32,
    right: u32,
}

/// Reports lane `k`'s episode to the sink, as every engine describes it, with the evaluation
/// episodes due after it, and counts it.
#[allow(clippy::too_many_arguments)]
fn report<const L: usize, const ADVICE: bool>(
    chunk: &mut Chunk<L>,
    k: usize,
    layout: &Layout,
    evaluator: Option<&Evaluator>,
    steps: u32,
    outcome: Outcome,
    counts: Counts,
    sink: &mut impl Sink,
) {
    let episode = chunk.episode.0[k];
    let last = episode + 1 == layout.episodes;
    let eval = evaluator.and_then(|e| e.after(chunk, k, layout, episode + 1));
    let teacher = layout.advice.as_ref().and_then(|a| a.teaching);
    if !last && eval.is_none() && (!ADVICE || teacher.is_none()) {
        let plain = PlainEpisode {
            steps,
            outcome,
            advised: counts.advised,
        };
        report_plain(chunk, k, plain, sink);
        return;
    }
    chunk.reward_total[k] += outcome.reward_centi(steps);
    let teaching = match teacher {
        _ if !ADVICE => TeachingCounts::NONE,
        None => TeachingCounts::random(counts.advised),
        Some(t) => {
            let before = std::mem::replace(&mut chunk.budget_before[k], counts.budget);
            TeachingCounts {
                given: counts.given,
                asks: counts.asks,
                attention: counts.attention,
                budget_left: t.budget.map(|_| counts.budget as u64),
                budget_out: t.budget.is_some() && before > 0 && counts.budget == 0,
                feedback_given: counts.feedback,
                feedback_right: counts.right,
                feedback_wrong: counts.feedback - counts.right,
            }
        }
    };
    sink.episode(
        chunk.run[k],
        episode,
        EpisodeRecord {
            steps,
            outcome,
            advised: counts.advised,
            teaching,
            advice: if ADVICE {
                AdviceCounts::builtin(teaching.given)
            } else {
                AdviceCounts::default()
            },
            eval,
            run_total: last.then_some(RunTotal {
                reward_centi: chunk.reward_total[k],
                eval_reward_centi: chunk.eval_total[k],
            }),
        },
    );
    chunk.episode.0[k] += 1;
}

/// `report` of an episode that is plain: not its run's last, no evaluation after it, and no
/// teacher's counts beside it.
#[inline(always)]
fn report_plain<const L: usize>(
    chunk: &mut Chunk<L>,
    k: usize,
    plain: PlainEpisode,
    sink: &mut impl Sink,
) {
    chunk.reward_total[k] += plain.outcome.reward_centi(plain.steps);
    let episode = chunk.episode.0[k];
    sink.plain_episode(chunk.run[k], episode, plain);
    chunk.episode.0[k] = episode + 1;
}

/// A record's outcome from its kind, by a table: a branch on the outcome would be mispredicted
/// often.
fn outcome_of(meta: u32) -> Outcome {
    const OUTCOME: [Outcome; 4] = [
        Outcome::Truncated,
        Outcome::Success,
        Outcome::Failure,
        Outcome::Truncated,
    ];
    OUTCOME[(meta >> record::KIND_SHIFT) as usize & 3]
}

/// Evaluation episodes as the batch engine runs them: in plain code on a lane's compact table,
/// right after the episode they follow (the kernel ends the block after it: `Chunk::until`).
struct Evaluator {
    plan: Evaluation,
}

impl Evaluator {
    fn new(exp: &Experiment) -> Option<Evaluator> {
        Some(Evaluator {
            plan: exp.evaluation?,
        })
    }

    /// `Chunk::until` of a lane whose run has finished `done` episodes.
    fn until(&self, done: u32, episodes: u32) -> u32 {
        self.plan.next_after(done).min(episodes)
    }

    /// The evaluation after lane `k`'s `done`-th episode, if one is due (counted in the lane's
    /// total, and the lane's next stop set), on its table as it is.
    fn after<const L: usize>(
        &self,
        chunk: &mut Chunk<L>,
        k: usize,
        layout: &Layout,
        done: u32,
    ) -> Option<EvalResult> {
        if !self.plan.due_after(done) {
            return None;
        }
        let (q, _) = chunk.tables(k, layout.table_len());
        let result = evaluate(layout, q, self.plan.episodes);
        chunk.eval_total[k] += result.reward_centi;
        chunk.until.0[k] = self.until(done, layout.episodes);
        Some(result)
    }
}

/// `reference::evaluate` on a compact table `q` (`Layout::table_len` floats): `episodes` greedy
/// episodes from the initial state, ties to the lowest slot (the lowest action). They take no
/// draws and change nothing, so they are all the same: one is walked and counted `episodes`
/// times.
fn evaluate(layout: &Layout, q: &[f32], episodes: u32) -> EvalResult {
    use crate::task::{FAILED, FINAL, INITIAL, next_state};
    let mut state = INITIAL;
    let mut steps = 0;
    let outcome = loop {
        let s = state as usize;
        // A dead end has no allowed action (its one slot is the kernels' own).
        let n = layout.count[s] as usize;
        if n == 0 {
            break Outcome::Truncated;
        }
        let row = &q[s * layout.stride..s * layout.stride + n];
        let mut best = 0;
        for (j, &value) in row.iter().enumerate().skip(1) {
            if value > row[best] {
                best = j;
            }
        }
        steps += 1;
        match next_state(state, layout.actions[s][best]) {
            FINAL => break Outcome::Success,
            FAILED => break Outcome::Failure,
            _ if steps == super::EVAL_MAX_STEPS => break Outcome::Truncated,
            next => state = next,
        }
    };
    let mut result = EvalResult::default();
    for _ in 0..episodes {
        result.add(steps, outcome);
    }
    result
}

/// Rows of 16 floats as one slice.
fn flat<T>(rows: &mut [Row<T, 16>]) -> &mut [T] {
    const { assert!(size_of::<T>() == 4) };
    // SAFETY: `Row<T, 16>` is `repr(C)` around `[T; 16]` of 32-bit values and exactly 64 bytes,
    // so the rows are contiguous values.
    unsafe { std::slice::from_raw_parts_mut(rows.as_mut_ptr().cast::<T>(), rows.len() * 16) }
}

/// One lane's fields taken out of its chunk (to move it).
struct Lane {
    words: [u64; 4],
    cell: u32,
    next: u32,
    q_sa: f32,
    eps_sa: f32,
    steps: u32,
    episode: u32,
    until: u32,
    advised: u32,
    given: u32,
    asks: u32,
    attention: u32,
    budget: u32,
    feedback: u32,
    right: u32,
    budget_before: u32,
    seen: [u32; ROWS],
    eps: [f32; ROWS],
    run: u64,
    reward_total: i64,
    eval_total: i64,
}

/// `predictive`'s entry of a state where the teacher has seen nothing yet.
const NEVER_SEEN: u32 = u32::MAX;

/// Bytes one environment of the batch engine holds for an experiment whose rows are `stride`
/// floats: its table, and everything (stream, lane fields, draws, record room, initial table).
pub const fn bytes_per_environment(stride: usize, advice: bool) -> (usize, usize) {
    let q = ROWS * stride * 4;
    // x, and y and z with a trainer.
    let draws = 2 * BLOCK * (1 + 2 * advice as usize) * 4;
    // Advise's labels, shaped as the table.
    let labels = q * advice as usize;
    // Stream; the u32 fields; run and reward totals; 9 record fields; `seen` and `eps`; initial
    // table.
    let lane = 4 * 8 + 15 * 4 + 8 + 2 * 8 + 9 * 4 * (BLOCK + 1) + 2 * 4 * ROWS + 4 * FULL;
    (q, q + labels + draws + lane)
}

/// The most bytes an environment of the batch engine holds (rows of 8, with a trainer).
pub const ENVIRONMENT_BYTES: usize = bytes_per_environment(8, true).1;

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
    let v1_only = kernel == Kernel::Avx512V1 && (!exp.paper_teacher() || exp.evaluation.is_some());
    if !exp.batch_supported() || v1_only {
        // Budgets the lanes do not hold (and what the previous kernel never stepped:
        // strategies and explorations beyond the paper's, evaluation episodes).
        super::run_reference_queue(exp, queue, sink);
        return;
    }
    assert!(
        exp.advice.as_ref().is_none_or(|a| a.policy.is_some()),
        "the batch engine advises with the built-in trainer; external advice runs in engine::external"
    );
    match kernel {
        Kernel::Portable => drive::<_, 8>(super::kernel::Portable, exp, batch, queue, sink),
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 => {
            let v = super::kernel::Avx2::<false>::detect().expect("checked available");
            drive(v, exp, batch, queue, sink)
        }
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2Gather => {
            let v = super::kernel::Avx2::<true>::detect().expect("checked available");
            drive(v, exp, batch, queue, sink)
        }
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => {
            let v = super::kernel::Avx512::<false>::detect().expect("checked available");
            drive(v, exp, batch, queue, sink)
        }
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512Gather => {
            let v = super::kernel::Avx512::<true>::detect().expect("checked available");
            drive(v, exp, batch, queue, sink)
        }
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `is_available` checked that the processor has the instructions.
        Kernel::Avx512V1 => unsafe { super::kernel::v1::run(exp, batch, queue, sink) },
        #[cfg(not(target_arch = "x86_64"))]
        _ => unreachable!("only the portable kernel exists here"),
    }
}

/// Picks the monomorphised engine for the experiment's row width and advice.
fn drive<V: Simd<L>, const L: usize>(
    v: V,
    exp: &Experiment,
    batch: usize,
    queue: &impl RunQueue,
    sink: &mut impl Sink,
) {
    let layout = Layout::new(&Tables::new(exp));
    match (layout.slots, layout.advice.is_some()) {
        (3, false) => Batch::<V, L, 3, false>::new(v, &layout, exp).run(batch, queue, sink),
        (3, true) => Batch::<V, L, 3, true>::new(v, &layout, exp).run(batch, queue, sink),
        (4, false) => Batch::<V, L, 4, false>::new(v, &layout, exp).run(batch, queue, sink),
        (4, true) => Batch::<V, L, 4, true>::new(v, &layout, exp).run(batch, queue, sink),
        (8, false) => Batch::<V, L, 8, false>::new(v, &layout, exp).run(batch, queue, sink),
        (8, true) => Batch::<V, L, 8, true>::new(v, &layout, exp).run(batch, queue, sink),
        (slots, _) => unreachable!("rows of {slots} slots"),
    }
}

struct Batch<'l, V, const L: usize, const S: usize, const ADVICE: bool> {
    v: V,
    layout: &'l Layout,
    chunks: Vec<Box<Chunk<L>>>,
    /// The teaching counts the kernel records (`TeachingLayout::recorded`).
    recorded: Option<Recorded>,
    /// The queue has run dry: lanes that finish go idle.
    dry: bool,
    /// The experiment's evaluation episodes, if it has them.
    evaluator: Option<Evaluator>,
    /// A finished run's table for the sink (allocated once).
    finished: Vec<f32>,
    /// The next runs, with their first tables drawn.
    starts: Starts<L>,
}

/// Runs taken from the queue `L` at a time, their first tables drawn side by side
/// (`Simd::draw_tables`) before a lane takes them (`Batch::start_run`).
struct Starts<const L: usize> {
    runs: [u64; L],
    /// Each run's stream after its table's draws, run k in lane k.
    words: [[u64; L]; 4],
    /// Each run's `PAIRS` initial values, one run after another.
    values: Box<[f32]>,
    /// Runs drawn, and the next to hand out.
    len: usize,
    next: usize,
}

impl<'l, V: Simd<L>, const L: usize, const S: usize, const ADVICE: bool>
    Batch<'l, V, L, S, ADVICE>
{
    fn new(v: V, layout: &'l Layout, exp: &Experiment) -> Self {
        Batch {
            v,
            layout,
            chunks: Vec::new(),
            recorded: layout
                .advice
                .as_ref()
                .and_then(|a| a.teaching)
                .map(|t| t.recorded()),
            dry: false,
            evaluator: Evaluator::new(exp),
            finished: vec![0.0; FULL],
            starts: Starts {
                runs: [0; L],
                words: [[0; L]; 4],
                values: vec![0.0; L * PAIRS].into_boxed_slice(),
                len: 0,
                next: 0,
            },
        }
    }

    /// The next run from the queue, as its place in `starts`; draws the first tables of the
    /// next `L` runs when those drawn are taken.
    fn next_run(&mut self, queue: &impl RunQueue) -> Option<usize> {
        let starts = &mut self.starts;
        if starts.next == starts.len {
            starts.len = 0;
            starts.next = 0;
            while starts.len < L {
                let Some(run) = queue.next_run() else { break };
                let words = rng::run_stream_words(self.layout.seed, run);
                for (w, word) in words.into_iter().enumerate() {
                    starts.words[w][starts.len] = word;
                }
                starts.runs[starts.len] = run;
                starts.len += 1;
            }
            if starts.len == 0 {
                return None;
            }
            let q_init_max = self.layout.q_init_max;
            self.v
                .draw_tables(q_init_max, &mut starts.words, &mut starts.values);
        }
        starts.next += 1;
        Some(starts.next - 1)
    }

    fn run(mut self, batch: usize, queue: &impl RunQueue, sink: &mut impl Sink) {
        let capacity = batch.max(1);
        let mut len = 0;
        while len < capacity {
            let Some(next) = self.next_run(queue) else {
                self.dry = true;
                break;
            };
            if len % L == 0 {
                self.chunks.push(Chunk::new(self.layout));
            }
            self.start_run(len / L, len % L, next);
            len += 1;
        }
        // Chunks step two at a time, each one's work filling the other's waits, where both
        // chunks' lane vectors fit in registers: not an advised experiment's with AVX2's 16.
        let group = if ADVICE && V::REGISTERS < 32 { 1 } else { 2 };
        while !self.chunks.is_empty() {
            let mut g = 0;
            while g < self.chunks.len() {
                let rare = match &mut self.chunks[g..] {
                    [a, b, ..] if group == 2 => self.v.block::<2, S, ADVICE>(self.layout, [a, b]),
                    [a, ..] => self.v.block::<1, S, ADVICE>(self.layout, [a]),
                    [] => unreachable!(),
                };
                for c in g..(g + group).min(self.chunks.len()) {
                    self.drain(c, sink);
                    if rare {
                        self.slow_path(c, queue, sink);
                    }
                }
                g += group;
            }
            if self.dry {
                self.compact();
            }
        }
    }

    /// Hands the block's records of chunk `c` to the sink.
    fn drain(&mut self, c: usize, sink: &mut impl Sink) {
        if self.chunks[c].records.packed && (!ADVICE || self.recorded.is_none()) {
            return self.drain_plain(c, sink);
        }
        let chunk = &mut *self.chunks[c];
        for i in 0..chunk.records.len {
            let r = &chunk.records;
            let (steps, meta) = if r.packed {
                record::unpack(r.steps[i])
            } else {
                (r.steps[i], r.meta[i])
            };
            let counts = match self.recorded {
                _ if !ADVICE => Counts::default(),
                None => Counts {
                    advised: r.advised[i],
                    ..Counts::default()
                },
                Some(rec) => {
                    let advised = r.advised[i];
                    let given = if rec.given { r.given[i] } else { advised };
                    let asks = if rec.asks { r.asks[i] } else { 0 };
                    let attention = match () {
                        _ if rec.attention => r.attention[i],
                        _ if rec.asks => asks,
                        _ => given,
                    };
                    let budget = if rec.budget { r.budget[i] } else { 0 };
                    let (feedback, right) = if rec.feedback {
                        (r.feedback[i], r.right[i])
                    } else {
                        (0, 0)
                    };
                    Counts {
                        advised,
                        given,
                        asks,
                        attention,
                        budget,
                        feedback,
                        right,
                    }
                }
            };
            let lane = (meta & record::LANE_BITS) as usize;
            let outcome = outcome_of(meta);
            let evaluator = self.evaluator.as_ref();
            report::<L, ADVICE>(
                chunk,
                lane,
                self.layout,
                evaluator,
                steps,
                outcome,
                counts,
                sink,
            );
        }
        chunk.records.len = 0;
    }

    /// `drain` of a block whose records are packed (`needs_checks` found no lane that could
    /// reach its run's end or an evaluation in the block) and count no teaching: every
    /// episode in it is plain.
    fn drain_plain(&mut self, c: usize, sink: &mut impl Sink) {
        let chunk = &mut *self.chunks[c];
        for i in 0..chunk.records.len {
            let (steps, meta) = record::unpack(chunk.records.steps[i]);
            let plain = PlainEpisode {
                steps,
                outcome: outcome_of(meta),
                advised: if ADVICE { chunk.records.advised[i] } else { 0 },
            };
            let lane = (meta & record::LANE_BITS) as usize;
            debug_assert!(chunk.episode.0[lane] + 1 < chunk.until.0[lane]);
            report_plain(chunk, lane, plain, sink);
        }
        chunk.records.len = 0;
    }

    /// The lanes of chunk `c` whose episode was truncated or whose run is over.
    fn slow_path(&mut self, c: usize, queue: &impl RunQueue, sink: &mut impl Sink) {
        let layout = self.layout;
        let mut lanes = self.chunks[c].active;
        while lanes != 0 {
            let k = lanes.trailing_zeros() as usize;
            lanes &= lanes - 1;
            let chunk = &mut *self.chunks[c];
            if chunk.steps.0[k] == layout.max_steps {
                let counts = if ADVICE {
                    Counts {
                        advised: chunk.advised.0[k],
                        given: chunk.given.0[k],
                        asks: chunk.asks.0[k],
                        attention: chunk.attention.0[k],
                        budget: chunk.budget.0[k],
                        feedback: chunk.feedback.0[k],
                        right: chunk.right.0[k],
                    }
                } else {
                    Counts::default()
                };
                let steps = chunk.steps.0[k];
                let (evaluator, truncated) = (self.evaluator.as_ref(), Outcome::Truncated);
                report::<L, ADVICE>(chunk, k, layout, evaluator, steps, truncated, counts, sink);
                if chunk.episode.0[k] < layout.episodes {
                    // The truncated episode chose a next action; the new one draws afresh.
                    let mut words = chunk.stream(k);
                    self.start_episode(c, k, &mut words);
                    self.chunks[c].set_stream(k, words);
                }
            }
            if self.chunks[c].episode.0[k] == layout.episodes {
                self.run_over(c, k, queue, sink);
            }
        }
    }

    /// The first action of an episode of lane `k` of chunk `c`, from the next draws of `words`.
    fn start_episode(&mut self, c: usize, k: usize, words: &mut [u64; 4]) {
        let layout = self.layout;
        let x = xoshiro_next(words);
        for _ in 1..layout.draws_per_choice() {
            xoshiro_next(words); // y and z: a first action is never advised
        }
        let chunk = &mut *self.chunks[c];
        let epsilon = chunk.eps[k * ROWS + crate::task::INITIAL as usize];
        let len = layout.table_len();
        // The initial state's row of the lane's table and of its labels.
        let row = k * len + crate::task::INITIAL as usize * layout.stride..;
        let row = row.start..row.start + layout.stride;
        let q = &flat(&mut chunk.q)[row.clone()];
        let labels = flat(&mut chunk.labels).get(row).unwrap_or_default();
        let slot = layout.first_choice(q, epsilon, labels, x);
        chunk.q_sa.0[k] = q[slot];
        chunk.eps_sa.0[k] = epsilon;
        chunk.cell.0[k] = slot as u32;
        chunk.next.0[k] = layout.initial_next(slot);
        chunk.steps.0[k] = 0;
        chunk.advised.0[k] = 0;
        chunk.given.0[k] = 0;
        chunk.asks.0[k] = 0;
        chunk.attention.0[k] = 0;
        chunk.feedback.0[k] = 0;
        chunk.right.0[k] = 0;
    }

    /// Puts the run of `starts` place `i` into lane `k` of chunk `c`: its first table, first
    /// episode, first action.
    fn start_run(&mut self, c: usize, k: usize, i: usize) {
        let layout = self.layout;
        let starts = &self.starts;
        let (run, mut words) = (starts.runs[i], std::array::from_fn(|w| starts.words[w][i]));
        let chunk = &mut *self.chunks[c];
        let (q, initial) = chunk.tables(k, layout.table_len());
        layout.set_tables(&starts.values[i * PAIRS..(i + 1) * PAIRS], initial, q);
        chunk.run[k] = run;
        chunk.episode.0[k] = 0;
        chunk.until.0[k] = self
            .evaluator
            .as_ref()
            .map_or(layout.episodes, |e| e.until(0, layout.episodes));
        chunk.reward_total[k] = 0;
        chunk.eval_total[k] = 0;
        let budget = layout
            .advice
            .as_ref()
            .and_then(|a| a.teaching)
            .and_then(|t| t.budget)
            .unwrap_or(0);
        chunk.budget.0[k] = budget;
        chunk.budget_before[k] = budget;
        chunk.seen[k * ROWS..(k + 1) * ROWS].fill(NEVER_SEEN);
        chunk.eps[k * ROWS..(k + 1) * ROWS].fill(layout.rule.epsilon0);
        chunk.labels(k, layout.table_len()).fill(0);
        chunk.active |= 1 << k;
        self.start_episode(c, k, &mut words);
        self.chunks[c].set_stream(k, words);
    }

    /// Lane `k` of chunk `c` finished its run: the sink hears of it (with its final table if it
    /// `wants_tables`), and the lane takes the next run, or goes idle (stepping on to no effect
    /// until `compact` removes it).
    #[cold]
    #[inline(never)]
    fn run_over(&mut self, c: usize, k: usize, queue: &impl RunQueue, sink: &mut impl Sink) {
        let layout = self.layout;
        let chunk = &mut *self.chunks[c];
        let run = chunk.run[k];
        if sink.wants_tables() {
            let (q, initial) = chunk.tables(k, layout.table_len());
            layout.full_table(initial, q, &mut self.finished);
            sink.run_finished(run, &self.finished);
        } else {
            sink.run_finished(run, &[]);
        }
        match self.next_run(queue) {
            Some(next) => self.start_run(c, k, next),
            None => {
                self.dry = true;
                self.chunks[c].active &= !(1 << k);
            }
        }
    }

    /// Once no run is left to start: moves the lanes that still have runs to the front, so that
    /// as few chunks as possible step, and drops the empty ones.
    fn compact(&mut self) {
        let active: u32 = self.chunks.iter().map(|c| c.active.count_ones()).sum();
        let needed = (active as usize).div_ceil(L);
        if needed == self.chunks.len() {
            return;
        }
        let len = self.layout.table_len();
        let mut to = 0;
        for c in 0..self.chunks.len() {
            for k in 0..L {
                if self.chunks[c].active >> k & 1 == 0 {
                    continue;
                }
                // Lanes only move towards the front, into idle lanes or ones already moved.
                let (tc, tk) = (to / L, to % L);
                to += 1;
                if (tc, tk) == (c, k) {
                    continue;
                }
                if tc == c {
                    let chunk = &mut *self.chunks[c];
                    flat(&mut chunk.q).copy_within(k * len..(k + 1) * len, tk * len);
                    (chunk.initial).copy_within(k * FULL..(k + 1) * FULL, tk * FULL);
                    let labels = flat(&mut chunk.labels);
                    if !labels.is_empty() {
                        labels.copy_within(k * len..(k + 1) * len, tk * len);
                    }
                    let lane = chunk.lane(k);
                    chunk.set_lane(tk, lane);
                    chunk.active &= !(1 << k);
                } else {
                    let (front, back) = self.chunks.split_at_mut(c);
                    let (src, dst) = (&mut *back[0], &mut *front[tc]);
                    let (q, initial) = src.tables(k, len);
                    let (to_q, to_initial) = dst.tables(tk, len);
                    to_q.copy_from_slice(q);
                    to_initial.copy_from_slice(initial);
                    dst.labels(tk, len).copy_from_slice(src.labels(k, len));
                    dst.set_lane(tk, src.lane(k));
                    src.active &= !(1 << k);
                }
            }
        }
        self.chunks.truncate(needed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::affordances::Affordances;
    use crate::engine::{Method, reference};
    use crate::params::ExperimentSpec;
    use crate::rng::{run_stream_words, xoshiro_next};
    use crate::task::{ACTING_STATES, ACTIONS, ORACLE_MASKS, REGULAR_STATES};

    /// The final tables of the runs reported to it.
    #[derive(Default)]
    struct Finals(Vec<Vec<f32>>);

    impl Sink for Finals {
        fn episode(&mut self, _: u64, _: u32, _: EpisodeRecord) {}
        fn run_finished(&mut self, _: u64, q: &[f32]) {
            self.0.push(q[..FULL].to_vec());
        }
        fn wants_tables(&self) -> bool {
            true
        }
    }

    /// The compact evaluation against the reference's on trained tables, the same rounded to
    /// 0.1 (ties), and tables of three values (ties everywhere, paths that fail and loop); rows
    /// of 3, 4 and 8 slots, and a dead end.
    #[test]
    fn the_compact_evaluation_is_the_references() {
        let mut four = ORACLE_MASKS;
        four[7] = 0b0111_1000;
        four[0] = 0b0110_1001;
        let mut dead = four;
        dead[9] = 0;
        let mut seen = [0u32; 3];
        for (method, masks) in [
            (Method::Rl, ORACLE_MASKS),
            (Method::Aff, ORACLE_MASKS),
            (Method::Aff, four),
            (Method::Aff, dead),
        ] {
            let exp = ExperimentSpec {
                method,
                episodes: 150,
                eval_every: Some(1),
                ..Default::default()
            }
            .build(Affordances::from_masks(masks), None)
            .unwrap();
            let layout = Layout::new(&Tables::new(&exp));
            let mut finals = Finals::default();
            for run in 0..20 {
                reference::run(&exp, run, &mut finals);
            }
            let mut words = run_stream_words(11, 0);
            let mut tables = Vec::new();
            for full in finals.0 {
                tables.push(full.iter().map(|v| (v * 10.0).round() / 10.0).collect());
                tables.push(full);
            }
            for _ in 0..3000 {
                let table: Vec<f32> = (0..FULL)
                    .map(|_| (xoshiro_next(&mut words) % 3) as f32)
                    .collect();
                tables.push(table);
            }
            let mut q = vec![0f32; layout.table_len()];
            for flat in tables {
                let full: Vec<[f32; ACTIONS]> = (0..REGULAR_STATES)
                    .map(|s| std::array::from_fn(|a| flat[s * ACTIONS + a]))
                    .collect();
                for s in 0..ACTING_STATES {
                    for j in 0..layout.count[s] as usize {
                        q[s * layout.stride + j] = full[s][layout.actions[s][j] as usize];
                    }
                }
                for episodes in [1, 4] {
                    let got = evaluate(&layout, &q, episodes);
                    assert_eq!(got, reference::evaluate(&full, &exp, episodes), "{method}");
                    seen[0] += (got.successes > 0) as u32;
                    seen[1] += (got.failures > 0) as u32;
                    seen[2] += (got.truncations > 0) as u32;
                }
            }
        }
        assert!(seen.iter().all(|&n| n > 50), "{seen:?}");
    }
}
