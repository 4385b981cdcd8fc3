//! `avx512-v1`: the batch engine and AVX-512 kernel of the release before the compact layout,
//! kept for one release so that `irlab bench` measures the new kernel against it in one run
//! (`IRLAB_KERNEL=avx512-v1` selects it). It supports what it supported then — every method and
//! rule of today's experiments — and gives the bits of the reference like every kernel.
//!
//! Layout: a chunk of 16 slots holds every field as an array; each slot's Q-table has rows of 8
//! (−∞ for actions not afforded). A pass steps every chunk once: the transition is gathered by
//! pair, the next state's rows are loaded one per lane and transposed, the greedy choice is a
//! tree of lane-wise compares, the update is scattered; episode ends leave the vector code.

use super::super::batch::RunQueue;
use super::super::{
    AdviceCounts, EpisodeRecord, Experiment, Outcome, Q_ROWS, RunTotal, Sink, Tables,
    TeachingCounts, initial_q,
};
use crate::rng::{self, high, low, pick_index, xoshiro_next};
use crate::task::{ACTING_STATES, ACTIONS, FAILED, FINAL, INITIAL, REGULAR_STATES};

/// Environments in a chunk.
const LANES: usize = super::LANES;

/// One row of a Q-table: the 8 action values of a state, one 256-bit vector.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C, align(32))]
struct QRow(pub [f32; ACTIONS]);

/// `LANES` slots, field by field.
#[repr(C, align(64))]
struct Chunk {
    /// xoshiro256++ state, word by word.
    rng: [[u64; LANES]; 4],
    /// This pass's draws: `x` for every slot, and `y` for `irl`.
    x: [u64; LANES],
    y: [u64; LANES],
    steps: [u32; LANES],
    episode: [u32; LANES],
    advised: [u32; LANES],
    /// Σ reward of the run's episodes so far, in hundredths.
    reward_total: [i64; LANES],
    /// The current state and pending action as one index, `state * 8 + action`: the flat
    /// position of Q(s, a) in the slot's table.
    pair: [u16; LANES],
    /// No run in this slot: it is skipped (and leaves the batch at the end of the pass).
    idle: [bool; LANES],
    run: [u64; LANES],
    q: [[QRow; Q_ROWS]; LANES],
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

/// Runs every run the queue hands out, `batch` at a time, and reports to `sink`.
///
/// # Safety
/// The processor must have AVX-512 F, BW, DQ, VL and AVX2 (`Kernel::Avx512V1.is_available()`).
pub unsafe fn run(exp: &Experiment, batch: usize, queue: &impl RunQueue, sink: &mut impl Sink) {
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
        // SAFETY: the caller guarantees that the processor has the instructions.
        unsafe {
            if irl {
                engine.pass_avx512::<true>(queue, sink);
            } else {
                engine.pass_avx512::<false>(queue, sink);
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

    /// One lockstep step of every slot, a chunk at a time across lanes.
    #[target_feature(enable = "avx2,avx512f,avx512bw,avx512dq,avx512vl")]
    unsafe fn pass_avx512<const IRL: bool>(&mut self, queue: &impl RunQueue, sink: &mut impl Sink) {
        // Step 4 chunks, then end their lanes' episodes: one 64-bit mask of ended lanes per
        // group keeps the data-dependent loop (and its mispredicted exit) out of the stepping.
        for group in (0..self.chunks.len()).step_by(4) {
            let chunks = group..(group + 4).min(self.chunks.len());
            let mut ended = 0u64;
            for c in chunks {
                // SAFETY: the processor has the instructions; every pair's state has a Q row.
                let lanes =
                    unsafe { x86::step_chunk::<IRL>(self.t, self.wide, &mut self.chunks[c]) };
                ended |= (lanes as u64) << ((c - group) * LANES);
            }
            while ended != 0 {
                let bit = ended.trailing_zeros() as usize;
                ended &= ended - 1;
                let (c, lane) = (group + bit / LANES, bit % LANES);
                let x = self.chunks[c].x[lane];
                self.end_episode(c, lane, x, queue, sink);
            }
        }
    }

    /// Reports the episode of lane `k` of chunk `c` and starts what comes next: the next
    /// episode, or (`run_over`) the next run.
    #[inline(always)]
    fn end_episode(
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
        // SAFETY: this engine runs only where AVX2 exists.
        let greedy = unsafe { x86::greedy(row) };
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

/// The tables of `Tables` widened to 32-bit entries for gathers, indexed by the pair
/// `state * 8 + action` where the step starts, and the per-state ones that the kernel keeps in
/// registers (`Q_ROWS` entries).
#[derive(Debug, Clone)]
struct WideTables {
    /// Per pair: the next state, bit 8 if it stops the episode, its number of afforded
    /// actions from bit 16.
    trans: Box<[u32; PAIR_SLOTS]>,
    /// Per state: the reward of entering it, as bits.
    reward: [u32; Q_ROWS],
    /// Per state: its afforded actions in code order, the k-th in bits 4k..4k + 4.
    actions: [u32; Q_ROWS],
    /// Per state: the trainer's best afforded action, and its worst from bit 8 (irl).
    advised: [u32; Q_ROWS],
    /// Per episode: the feedback coin's threshold (irl), and a last 0.
    feedback: Vec<u64>,
}

/// Pairs `state * 8 + action` for the states that have Q rows, rounded up.
const PAIR_SLOTS: usize = 512;

impl WideTables {
    fn new(t: &Tables) -> WideTables {
        let mut trans = Box::new([0u32; PAIR_SLOTS]);
        for pair in 0..Q_ROWS * ACTIONS {
            let next = t.next[pair] as usize;
            trans[pair] = next as u32 | (t.stop[next] as u32) << 8 | t.count[next] << 16;
        }
        let reward = std::array::from_fn(|s| t.reward[s].to_bits());
        let actions = std::array::from_fn(|s| {
            (t.actions[s].iter().enumerate())
                .fold(0, |packed, (k, &a)| packed | (a as u32) << (4 * k))
        });
        let (advised, feedback) = match &t.advice {
            Some(a) => (
                std::array::from_fn(|s| a.best[s] as u32 | (a.worst[s] as u32) << 8),
                // One more for the episode index of a slot whose run is over (never asked).
                a.feedback
                    .iter()
                    .map(|c| c.threshold())
                    .chain([0])
                    .collect(),
            ),
            None => ([0; Q_ROWS], Vec::new()),
        };
        WideTables {
            trans,
            reward,
            actions,
            advised,
            feedback,
        }
    }
}

mod x86 {
    use super::{Chunk, LANES, Q_ROWS, QRow, Tables, WideTables};
    use crate::task::ACTIONS;
    use std::arch::x86_64::*;

    /// The maximum of the 8 lanes, in every lane.
    #[inline(always)]
    unsafe fn max_all(v: __m256) -> __m256 {
        // SAFETY: register-only AVX instructions; callers run only where AVX2 exists.
        unsafe {
            let v = _mm256_max_ps(v, _mm256_permute2f128_ps(v, v, 1));
            let v = _mm256_max_ps(v, _mm256_permute_ps(v, 0b01_00_11_10));
            _mm256_max_ps(v, _mm256_permute_ps(v, 0b10_11_00_01))
        }
    }

    /// The greedy action of `row`, whose actions not afforded hold −∞ (the lowest code among
    /// equal maxima).
    #[inline(always)]
    pub(super) unsafe fn greedy(row: &QRow) -> u8 {
        // SAFETY: a `QRow` is 8 f32 aligned to 32 bytes, one aligned 256-bit load; callers
        // run only where AVX2 exists.
        unsafe {
            let q = _mm256_load_ps(row.0.as_ptr());
            let hits = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(q, max_all(q))) as u32;
            hits.trailing_zeros() as u8
        }
    }

    /// One draw of 8 streams (words `half..half + 8`), xoshiro256++ in 64-bit lanes.
    #[inline(always)]
    unsafe fn draw8(words: &mut [[u64; LANES]; 4], half: usize) -> __m512i {
        let [p0, p1, p2, p3] = words.each_mut().map(|w| w[half..].as_mut_ptr());
        // SAFETY: each pointer reaches 8 words of its lane array.
        unsafe {
            let mut s0 = _mm512_loadu_si512(p0.cast());
            let mut s1 = _mm512_loadu_si512(p1.cast());
            let mut s2 = _mm512_loadu_si512(p2.cast());
            let mut s3 = _mm512_loadu_si512(p3.cast());
            let result = _mm512_add_epi64(_mm512_rol_epi64::<23>(_mm512_add_epi64(s0, s3)), s0);
            let t = _mm512_slli_epi64::<17>(s1);
            s2 = _mm512_xor_si512(s2, s0);
            s3 = _mm512_xor_si512(s3, s1);
            s1 = _mm512_xor_si512(s1, s2);
            s0 = _mm512_xor_si512(s0, s3);
            s2 = _mm512_xor_si512(s2, t);
            s3 = _mm512_rol_epi64::<45>(s3);
            _mm512_storeu_si512(p0.cast(), s0);
            _mm512_storeu_si512(p1.cast(), s1);
            _mm512_storeu_si512(p2.cast(), s2);
            _mm512_storeu_si512(p3.cast(), s3);
            result
        }
    }

    /// `bits < threshold` in 64-bit lanes, both halves of a chunk: a 16-lane mask.
    #[inline(always)]
    unsafe fn below(lo: __m512i, hi: __m512i, thr_lo: __m512i, thr_hi: __m512i) -> __mmask16 {
        // SAFETY: register-only AVX-512 instructions; callers run only where they exist.
        unsafe {
            let a = _mm512_cmplt_epu64_mask(lo, thr_lo) as u16;
            let b = _mm512_cmplt_epu64_mask(hi, thr_hi) as u16;
            a | b << 8
        }
    }

    /// The 32-bit lanes holding the low halves of two vectors of 64-bit lanes.
    #[inline(always)]
    unsafe fn low_halves(lo: __m512i, hi: __m512i) -> __m512i {
        // SAFETY: register-only AVX-512 instructions; callers run only where they exist.
        unsafe {
            let order =
                _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
            _mm512_permutex2var_epi32(lo, order, hi)
        }
    }

    /// 16 lanes of 32 bits widened to two vectors of 64-bit lanes.
    #[inline(always)]
    unsafe fn widen(v: __m512i) -> (__m512i, __m512i) {
        // SAFETY: register-only AVX-512 instructions; callers run only where they exist.
        unsafe {
            (
                _mm512_cvtepu32_epi64(_mm512_castsi512_si256(v)),
                _mm512_cvtepu32_epi64(_mm512_extracti64x4_epi64::<1>(v)),
            )
        }
    }

    /// A per-state table of 32-bit entries in three registers, looked up with permutes: 3
    /// uops where a gather costs 16 loads.
    #[derive(Clone, Copy)]
    struct StateTable([__m512i; 3]);

    const _: () = assert!(Q_ROWS == 48, "a StateTable holds 48 entries");

    impl StateTable {
        #[inline(always)]
        unsafe fn load(entries: &[u32; Q_ROWS]) -> StateTable {
            let p = entries.as_ptr();
            // SAFETY: 3 × 16 entries.
            unsafe { StateTable([0, 16, 32].map(|i| _mm512_loadu_si512(p.add(i).cast()))) }
        }

        /// The entries of `states` (each below `Q_ROWS`).
        #[inline(always)]
        unsafe fn get(self, states: __m512i) -> __m512i {
            // SAFETY: register-only AVX-512 permutes (an index picks a lane, never memory);
            // callers run only where AVX-512 exists.
            unsafe {
                // States 0–31 from the first two registers (5 index bits), 32–47 from the
                // third (4 bits).
                let low = _mm512_permutex2var_epi32(self.0[0], states, self.0[1]);
                let high = _mm512_cmpge_epu32_mask(states, _mm512_set1_epi32(32));
                _mm512_mask_permutexvar_epi32(low, high, states, self.0[2])
            }
        }
    }

    /// The 32-bit lanes of `v`, through memory: the compiler would otherwise take out each
    /// one with `vpextrd`, 2 uops of which one on the shuffle port (that the transposes and
    /// compares keep busy), where reading it back from memory costs a single load. (For the
    /// row addresses: aff 255 → 300 M env-steps/s.)
    #[inline(always)]
    unsafe fn lanes(v: __m512i) -> [u32; LANES] {
        let mut out = [0u32; LANES];
        // SAFETY: `out` is 16 × 4 bytes, one unaligned 512-bit store; callers run only where
        // AVX-512 exists.
        unsafe { _mm512_storeu_si512(out.as_mut_ptr().cast(), v) };
        std::hint::black_box(out)
    }

    /// Q(s', a) for the 8 actions a, one vector each with a lane per environment: `row[k]` is
    /// where lane k's row starts (in floats from `q`).
    ///
    /// Each row is one aligned 256-bit load and the 16 × 8 block is transposed in registers:
    /// 16 loads and 32 shuffles instead of 8 gathers of 16 elements each, whose 128 loads
    /// filled the load ports.
    ///
    /// # Safety
    /// Every `q + row[k]` must be the start of a `QRow`.
    #[inline(always)]
    unsafe fn load_rows(q: *const f32, row: __m512i) -> [__m512; ACTIONS] {
        // SAFETY: every `q + at[k]` starts a `QRow` (this function's contract), 8 f32 aligned
        // to 32 bytes: each load reads one row; the rest works on registers.
        unsafe {
            let at = lanes(row);
            let load = |k: usize| _mm256_load_ps(q.add(at[k] as usize));
            // z[i] holds rows i and i + 4, z[4 + i] rows 8 + i and 12 + i (i < 4): then each
            // 128-bit quarter of a result below gathers four consecutive lanes.
            let two = |lo: usize, hi: usize| {
                _mm512_insertf32x8::<1>(_mm512_castps256_ps512(load(lo)), load(hi))
            };
            let z = [
                two(0, 4),
                two(1, 5),
                two(2, 6),
                two(3, 7),
                two(8, 12),
                two(9, 13),
                two(10, 14),
                two(11, 15),
            ];
            // Per 128-bit quarter, the 4 × 4 transposes of two groups of four rows: s[4g + c]
            // holds actions c (quarters 0 and 2) and c + 4 (quarters 1 and 3) of group g's rows.
            let mut s = [_mm512_setzero_ps(); ACTIONS];
            for g in 0..2 {
                let [z0, z1, z2, z3] = [z[4 * g], z[4 * g + 1], z[4 * g + 2], z[4 * g + 3]];
                let (t0, t1) = (_mm512_unpacklo_ps(z0, z1), _mm512_unpackhi_ps(z0, z1));
                let (t2, t3) = (_mm512_unpacklo_ps(z2, z3), _mm512_unpackhi_ps(z2, z3));
                s[4 * g] = _mm512_shuffle_ps::<0b01_00_01_00>(t0, t2);
                s[4 * g + 1] = _mm512_shuffle_ps::<0b11_10_11_10>(t0, t2);
                s[4 * g + 2] = _mm512_shuffle_ps::<0b01_00_01_00>(t1, t3);
                s[4 * g + 3] = _mm512_shuffle_ps::<0b11_10_11_10>(t1, t3);
            }
            // Quarters 0 and 2 of both groups are lanes 0–3, 4–7, 8–11, 12–15 of action c;
            // quarters 1 and 3 those of action c + 4.
            let mut v = [_mm512_setzero_ps(); ACTIONS];
            for c in 0..4 {
                v[c] = _mm512_shuffle_f32x4::<0b10_00_10_00>(s[c], s[4 + c]);
                v[c + 4] = _mm512_shuffle_f32x4::<0b11_01_11_01>(s[c], s[4 + c]);
            }
            v
        }
    }

    /// Steps every lane of the chunk once (idle ones too, to no effect) and returns the
    /// lanes whose episode ended; `chunk.x` holds each lane's draw of this step.
    ///
    /// # Safety
    /// The processor must have AVX-512 F, BW, DQ and VL; every state in the chunk's pairs
    /// must have a Q row (as `Tables::new` guarantees for the states it produces).
    #[inline(always)]
    pub(super) unsafe fn step_chunk<const IRL: bool>(
        t: &Tables,
        w: &WideTables,
        chunk: &mut Chunk,
    ) -> u16 {
        // SAFETY: the caller guarantees AVX-512 and that every pair's state has a Q row;
        // loads and stores stay within the chunk's arrays (16 lanes each), gathers index the
        // 48-row tables with states below `Q_ROWS`, and each lane's row lies within its own
        // table.
        unsafe {
            let x_lo = draw8(&mut chunk.rng, 0);
            let x_hi = draw8(&mut chunk.rng, 8);
            _mm512_storeu_si512(chunk.x.as_mut_ptr().cast(), x_lo);
            _mm512_storeu_si512(chunk.x[8..].as_mut_ptr().cast(), x_hi);

            let pair = _mm512_cvtepu16_epi32(_mm256_loadu_si256(chunk.pair.as_ptr().cast()));
            let trans = _mm512_i32gather_epi32::<4>(pair, w.trans.as_ptr().cast());
            let next = _mm512_and_si512(trans, _mm512_set1_epi32(0xff));
            let stop = _mm512_test_epi32_mask(trans, _mm512_set1_epi32(1 << 8));
            let count = _mm512_srli_epi32::<16>(trans);

            // Each lane's table starts Q_ROWS × 8 floats after the previous one.
            let lane_base = _mm512_mullo_epi32(
                _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
                _mm512_set1_epi32((Q_ROWS * ACTIONS) as i32),
            );
            let q = chunk.q.as_mut_ptr().cast::<f32>();
            let row = _mm512_add_epi32(lane_base, _mm512_slli_epi32::<3>(next));
            let v = load_rows(q.cast_const(), row);

            // Greedy: a tree of pairwise maxima; the right side wins only when strictly
            // greater, so ties go to the lowest code.
            let mut best = v;
            let mut index = [_mm512_setzero_si512(); ACTIONS];
            for (a, i) in index.iter_mut().enumerate() {
                *i = _mm512_set1_epi32(a as i32);
            }
            let mut width = ACTIONS;
            while width > 1 {
                for i in 0..width / 2 {
                    let (l, r) = (2 * i, 2 * i + 1);
                    let right = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(best[r], best[l]);
                    best[i] = _mm512_mask_blend_ps(right, best[l], best[r]);
                    index[i] = _mm512_mask_blend_epi32(right, index[l], index[r]);
                }
                width /= 2;
            }
            let greedy = index[0];

            // ε coin from the high 32 bits of x, random afforded action from the low ones.
            let explore_thr = _mm512_set1_epi64(t.explore.threshold() as i64);
            let explore = below(
                _mm512_srli_epi64::<32>(x_lo),
                _mm512_srli_epi64::<32>(x_hi),
                explore_thr,
                explore_thr,
            );
            let (count_lo, count_hi) = widen(count);
            let pick = low_halves(
                _mm512_srli_epi64::<32>(_mm512_mul_epu32(x_lo, count_lo)),
                _mm512_srli_epi64::<32>(_mm512_mul_epu32(x_hi, count_hi)),
            );
            let afforded = StateTable::load(&w.actions).get(next);
            let random = _mm512_and_si512(
                _mm512_srlv_epi32(afforded, _mm512_slli_epi32::<2>(pick)),
                _mm512_set1_epi32(0xf),
            );
            let mut action = _mm512_mask_blend_epi32(explore, greedy, random);

            if IRL {
                let y_lo = draw8(&mut chunk.rng, 0);
                let y_hi = draw8(&mut chunk.rng, 8);
                let episode = _mm512_loadu_si512(chunk.episode.as_ptr().cast());
                let feedback = w.feedback.as_ptr().cast();
                let thr_lo = _mm512_i32gather_epi64::<8>(_mm512_castsi512_si256(episode), feedback);
                let thr_hi =
                    _mm512_i32gather_epi64::<8>(_mm512_extracti64x4_epi64::<1>(episode), feedback);
                let asked = below(
                    _mm512_srli_epi64::<32>(y_lo),
                    _mm512_srli_epi64::<32>(y_hi),
                    thr_lo,
                    thr_hi,
                ) & !stop;
                let low32 = _mm512_set1_epi64(0xffff_ffff);
                let consistency_thr = _mm512_set1_epi64(
                    t.advice.as_ref().map_or(0, |a| a.consistency.threshold()) as i64,
                );
                let consistent = below(
                    _mm512_and_si512(y_lo, low32),
                    _mm512_and_si512(y_hi, low32),
                    consistency_thr,
                    consistency_thr,
                );
                let both = StateTable::load(&w.advised).get(next);
                let advised = _mm512_mask_blend_epi32(
                    consistent,
                    _mm512_srli_epi32::<8>(both),
                    _mm512_and_si512(both, _mm512_set1_epi32(0xff)),
                );
                action = _mm512_mask_blend_epi32(asked, action, advised);
                let count = _mm512_loadu_si512(chunk.advised.as_ptr().cast());
                let count = _mm512_mask_add_epi32(count, asked, count, _mm512_set1_epi32(1));
                _mm512_storeu_si512(chunk.advised.as_mut_ptr().cast(), count);
            }

            // Q(s', a') of the chosen action, from the values gathered before the update.
            let mut chosen = v;
            let mut width = ACTIONS;
            let mut bit = 0;
            while width > 1 {
                let odd = _mm512_test_epi32_mask(action, _mm512_set1_epi32(1 << bit));
                for i in 0..width / 2 {
                    chosen[i] = _mm512_mask_blend_ps(odd, chosen[2 * i], chosen[2 * i + 1]);
                }
                width /= 2;
                bit += 1;
            }
            // Q-learning bootstraps from the row's maximum: the greedy tree's value.
            let q_next = match t.update {
                crate::engine::Update::Sarsa => chosen[0],
                crate::engine::Update::QLearning => best[0],
            };

            // SARSA: q += α (r + γ q' − q), the operations of the reference in order.
            let cell = _mm512_add_epi32(lane_base, pair);
            let q_sa = _mm512_i32gather_ps::<4>(cell, q.cast_const().cast());
            let reward = _mm512_castsi512_ps(StateTable::load(&w.reward).get(next));
            let target = _mm512_add_ps(reward, _mm512_mul_ps(_mm512_set1_ps(t.gamma), q_next));
            let updated = _mm512_add_ps(
                q_sa,
                _mm512_mul_ps(_mm512_set1_ps(t.alpha), _mm512_sub_ps(target, q_sa)),
            );
            // Entering the failed state may set Q(s, a) to a fixed value instead.
            let updated = match t.failure_q {
                Some(value) => _mm512_mask_blend_ps(
                    _mm512_cmpeq_epi32_mask(next, _mm512_set1_epi32(crate::task::FAILED as i32)),
                    updated,
                    _mm512_set1_ps(value),
                ),
                None => updated,
            };
            // A scatter: the next pass reads the rows with plain loads, and 16 scalar stores
            // took each lane out with 2 shuffle-port uops (aff 297 → 314 M env-steps/s).
            _mm512_i32scatter_ps::<4>(q.cast(), cell, updated);

            let pair = _mm512_add_epi32(_mm512_slli_epi32::<3>(next), action);
            _mm256_storeu_si256(chunk.pair.as_mut_ptr().cast(), _mm512_cvtepi32_epi16(pair));
            let steps = _mm512_add_epi32(
                _mm512_loadu_si512(chunk.steps.as_ptr().cast()),
                _mm512_set1_epi32(1),
            );
            _mm512_storeu_si512(chunk.steps.as_mut_ptr().cast(), steps);
            let truncated = _mm512_cmpeq_epi32_mask(steps, _mm512_set1_epi32(t.max_steps as i32));
            let idle = _mm_loadu_si128(chunk.idle.as_ptr().cast());
            let idle = _mm_test_epi8_mask(idle, idle);
            (stop | truncated) & !idle
        }
    }
}
