//! One block of lockstep steps for a group of `N` chunks, written once over `Simd`.
//!
//! A block draws `BLOCK` steps' worth of random numbers for every lane first (the streams stay
//! in registers meanwhile), then steps: per step and chunk, the facts of the entered states from
//! per-state tables (`Layout::props`, `Layout::next`: permutes of registers where the backend
//! has 32 of them, else loads), and beside them one row gather of the states where the next
//! actions are chosen — whose starts the byte of `Layout::next` that names the entered state
//! gives, so that the chain from one step to the next holds one read —, the choice, the update
//! of Q(s, a) — whose old value the lane carries from the step that chose a — scattered back,
//! and the records of the episodes that ended, compress-stored. The reads of a step are issued
//! before the arithmetic that depends on them.
//!
//! Episode ends stay in the loop: a lane that enters a stop state chooses the first action of
//! its next episode with the same draws (the stop state's entry names the initial state's
//! row). What leaves it — a truncation (the next first action takes fresh draws), an episode
//! after which evaluation episodes are due (they read the table as that episode left it) —
//! ends the block after that step: `run_block` then winds every stream back to where its lane
//! stands and returns `true`, and the batch engine handles those lanes in plain code. The last
//! episode of a run does not end the block: the lane goes quiet for the rest of it (no steps,
//! no records; its writes put back the value its cell holds, so that its table stays the run's
//! final one), and `run_block` returns `true` so that the batch engine hands the table on and
//! starts the lane's next run, which draws from a stream of its own. Only a block in which some
//! lane can get there (`BLOCK` steps from `max_steps`, or episodes from `Chunk::until`) looks
//! for them at all, and such blocks are compiled apart (`CHECKED`), so that their checks take
//! no registers from the others.
//!
//! Two orderings keep the values exact where a read could see a stale table: the row a step
//! reads is gathered after the previous step's scatter (program order), and a lane that steps
//! from the initial state into a stop state puts its own update into the initial row it then
//! chooses from (no pair leads to its own state, so no other read can meet a pending update).

use super::layout::{BLOCK, Explore, Layout, ROWS, Recorded, TeachingLayout, next, prop, record};
use super::simd::Simd;
use crate::engine::Strategy;
use crate::engine::batch::{Chunk, Row};
use crate::engine::explore::{
    EXP_HIGH, EXP_LOW, EXP_POLY, LN2_HI, LN2_LO, LOG2E, ROUNDER, VDBE_FLOOR,
};

/// Shapes of a block that a backend may compile separately (`run_block`'s `E`), so that the
/// fastest one steps each without the branches and live values of the others: the paper's
/// experiments (ε-greedy, no teacher or the paper's), and each exploration rule; `ANY` reads
/// everything from the layout.
pub mod shape {
    use super::{Explore, Layout};

    pub const PLAIN: u8 = 0;
    pub const EGREEDY: u8 = 1;
    pub const SOFTMAX: u8 = 2;
    pub const VDBE: u8 = 3;
    pub const VDBE_SOFTMAX: u8 = 4;
    pub const ANY: u8 = u8::MAX;

    /// The shape of an experiment's blocks.
    pub fn of(layout: &Layout) -> u8 {
        match layout.exploration() {
            Explore::EGreedy if layout.advice.as_ref().is_none_or(|a| a.teaching.is_none()) => {
                PLAIN
            }
            Explore::EGreedy => EGREEDY,
            Explore::Softmax => SOFTMAX,
            Explore::Vdbe => VDBE,
            Explore::VdbeSoftmax => VDBE_SOFTMAX,
        }
    }

    /// The exploration rule a shape fixes.
    #[inline(always)]
    pub const fn explore(shape: u8) -> Option<Explore> {
        match shape {
            PLAIN | EGREEDY => Some(Explore::EGreedy),
            SOFTMAX => Some(Explore::Softmax),
            VDBE => Some(Explore::Vdbe),
            VDBE_SOFTMAX => Some(Explore::VdbeSoftmax),
            _ => None,
        }
    }
}

/// The loop-invariant vectors of a block.
struct Consts<V: Simd<L>, const L: usize> {
    /// Where each lane's table starts in its chunk's `q` (floats).
    base: V::U,
    lane_ids: V::U,
    /// The lane numbers where packed records keep them.
    packed_lanes: V::U,
    rewards: V::F,
    alpha: V::F,
    gamma: V::F,
    failure_q: V::F,
    explore_on: V::M,
    explore_last: V::U,
    consistent_on: V::M,
    consistent_last: V::U,
    feedback_until: V::U,
    /// The student's threshold t_ask, and the follow coin F (teaching strategies).
    ask_threshold: V::F,
    follow_on: V::M,
    follow_last: V::U,
    /// Where each lane's table of the slots last seen per state starts (`predictive`); VDBE's
    /// ε(s) tables have the same shape.
    seen_base: V::U,
    /// Softmax's 1/τ, VDBE's 1/σ, Advise's ln((1 − Ĉ) / Ĉ).
    inv_tau: V::F,
    inv_sigma: V::F,
    ln_ratio: V::F,
    max_steps: V::U,
    /// Episodes per run: a lane whose `until` is this finishes its run there.
    episodes: V::U,
    /// The last float of a row: a cell at most this is in the initial state's row.
    row_last: V::U,
    /// Per lane, the byte shuffle that takes byte 0 of its own 32 bits (slot j: byte j, from
    /// `Layout::next`) and zeroes the rest.
    own_byte: V::U,
    all: V::M,
}

/// The state of a chunk's lanes that stays in registers through a block.
#[derive(Clone, Copy)]
struct Lanes<V: Simd<L>, const L: usize> {
    /// The pending pair as a cell, `state * stride + slot`.
    cell: V::U,
    /// The state it leads to, as a byte of `Layout::next`: with `next::STOPS` where it stops.
    next: V::U,
    /// Q of the pending pair, read when its action was chosen.
    q_sa: V::F,
    /// VDBE's ε of the pending pair's state, read when its action was chosen.
    eps_sa: V::F,
    steps: V::U,
    /// Episodes finished (kept here only where the block needs it).
    episode: V::U,
    /// `Chunk::until` (checked blocks).
    until: V::U,
    /// The advice followed in this episode (irl).
    advised: V::U,
    /// The teaching strategy's counts in this episode, and the budget left in the run.
    given: V::U,
    asks: V::U,
    attention: V::U,
    budget: V::U,
    /// Advise's labels in this episode, and those that said right.
    feedback: V::U,
    right: V::U,
    active: V::M,
}

/// Greedy slot (ties to the lowest) and the maximum of a row, by a tree of pairwise compares in
/// which the right side wins only when strictly greater.
#[inline(always)]
fn greedy<V: Simd<L>, const L: usize, const S: usize>(v: V, q: &[V::F; S]) -> (V::U, V::F) {
    if S == 3 {
        // The three compares at once: slot 2 iff it beats both, else 1 iff it beats 0 — the
        // same ties to the lowest, two compare latencies shorter than the tree.
        let one = v.gt_f(q[1], q[0]);
        let two = v.m_and(v.gt_f(q[2], q[0]), v.gt_f(q[2], q[1]));
        let slot = v.select_u(two, v.keep_u(one, v.splat_u(1)), v.splat_u(2));
        let max = v.select_f(two, v.select_f(one, q[0], q[1]), q[2]);
        return (slot, max);
    }
    // (Loops, not closures: a closure would not be compiled with the backend's instructions.)
    let mut value = *q;
    let mut index = [v.splat_u(0); S];
    for (j, i) in index.iter_mut().enumerate() {
        *i = v.splat_u(j as u32);
    }
    let mut width = S;
    while width > 1 {
        let half = width.div_ceil(2);
        for i in 0..width / 2 {
            let (l, r) = (2 * i, 2 * i + 1);
            let right = v.gt_f(value[r], value[l]);
            value[i] = v.select_f(right, value[l], value[r]);
            index[i] = v.select_u(right, index[l], index[r]);
        }
        if width % 2 == 1 {
            value[half - 1] = value[width - 1];
            index[half - 1] = index[width - 1];
        }
        width = half;
    }
    (index[0], value[0])
}

/// `q[j]` lane by lane, for slots `j < S`.
#[inline(always)]
fn pick<V: Simd<L>, const L: usize, const S: usize>(v: V, q: &[V::F; S], j: V::U) -> V::F {
    if S <= 4 {
        let mut out = q[0];
        for (i, &value) in q.iter().enumerate().skip(1) {
            out = v.select_f(v.eq_u(j, v.splat_u(i as u32)), out, value);
        }
        return out;
    }
    // A tree over the bits of j.
    let mut level = *q;
    let mut width = S;
    let mut bit = 1;
    while width > 1 {
        let odd = v.test_u(j, v.splat_u(bit));
        for i in 0..width / 2 {
            level[i] = v.select_f(odd, level[2 * i], level[2 * i + 1]);
        }
        width /= 2;
        bit <<= 1;
    }
    level[0]
}

/// The minimum over the `n` allowed slots of a row (slots from n hold −∞).
#[inline(always)]
fn minimum<V: Simd<L>, const L: usize, const S: usize>(v: V, q: &[V::F; S], n: V::U) -> V::F {
    let mut lo = q[0];
    for (j, &value) in q.iter().enumerate().skip(1) {
        let lower = v.m_and(v.lt_u(v.splat_u(j as u32), n), v.gt_f(lo, value));
        lo = v.select_f(lower, lo, value);
    }
    lo
}

/// The student's gap max − min over the `n` allowed slots of a row, given the row's maximum.
#[inline(always)]
fn gap<V: Simd<L>, const L: usize, const S: usize>(
    v: V,
    q: &[V::F; S],
    max: V::F,
    n: V::U,
) -> V::F {
    v.sub_f(max, minimum::<V, L, S>(v, q, n))
}

/// `explore::exp_f32` lane by lane: the same operations in the same order.
#[inline(always)]
fn exp_f32<V: Simd<L>, const L: usize>(v: V, x: V::F) -> V::F {
    let (lo, hi) = (v.splat_f(EXP_LOW), v.splat_f(EXP_HIGH));
    let below = v.gt_f(lo, x);
    let above = v.gt_f(x, hi);
    let xc = v.select_f(above, v.select_f(below, x, lo), hi);
    let rounder = v.splat_f(ROUNDER);
    let n = v.sub_f(v.add_f(v.mul_f(xc, v.splat_f(LOG2E)), rounder), rounder);
    let r = v.sub_f(
        v.sub_f(xc, v.mul_f(n, v.splat_f(LN2_HI))),
        v.mul_f(n, v.splat_f(LN2_LO)),
    );
    let mut p = v.splat_f(EXP_POLY[0]);
    for &coefficient in &EXP_POLY[1..] {
        p = v.add_f(v.mul_f(p, r), v.splat_f(coefficient));
    }
    let y = v.add_f(v.add_f(v.mul_f(p, v.mul_f(r, r)), r), v.splat_f(1.0));
    let exponent = v.shl_u(v.add_u(v.f_to_i(n), v.splat_u(127)), 23);
    let e = v.mul_f(y, v.f_from_bits(exponent));
    v.select_f(
        above,
        v.select_f(below, e, v.splat_f(0.0)),
        v.splat_f(f32::INFINITY),
    )
}

/// A uniform in [0, 1) from the top 24 of 32 bits (`rng::unit_f32` of a high half,
/// `explore::unit_low` of a low half).
#[inline(always)]
fn unit<V: Simd<L>, const L: usize>(v: V, bits: V::U) -> V::F {
    v.mul_f(
        v.i_to_f(v.shr_u(bits, 8)),
        v.splat_f(1.0 / (1u32 << 24) as f32),
    )
}

/// Softmax's weights over a row (`explore::softmax_weights`): exp((q − max) / τ), 0 in the slots
/// from n, whose −∞ gives 0.
#[inline(always)]
fn softmax_weights<V: Simd<L>, const L: usize, const S: usize>(
    v: V,
    q: &[V::F; S],
    max: V::F,
    inv_tau: V::F,
) -> [V::F; S] {
    let mut weights = *q;
    for w in weights.iter_mut() {
        *w = exp_f32(v, v.mul_f(v.sub_f(*w, max), inv_tau));
    }
    weights
}

/// One weighted draw over a row (`explore::weighted_pick`): the running sums of the weights in
/// slot order, and the first slot whose sum exceeds u · total, else the last of the n.
/// (Weights are never negative, so the sums only grow: the first such slot is the count of
/// sums not above u · total.)
#[inline(always)]
fn weighted_slot<V: Simd<L>, const L: usize, const S: usize>(
    v: V,
    weights: &[V::F; S],
    low: V::U,
    n: V::U,
) -> V::U {
    let mut sum = v.splat_f(0.0);
    let mut sums = [sum; S];
    for (j, &w) in weights.iter().enumerate() {
        sum = v.add_f(sum, w);
        sums[j] = sum;
    }
    let t = v.mul_f(unit(v, low), sum);
    let mut below = v.splat_u(0);
    for &running in &sums {
        below = v.inc_where(
            below,
            v.m_andnot(v.gt_f(running, t), v.m_from_bits(u32::MAX)),
        );
    }
    let last = v.add_u(n, v.splat_u(u32::MAX));
    v.select_u(v.lt_u(last, below), below, last)
}

/// Softmax's slot over a row: `weighted_slot` of `softmax_weights`.
#[inline(always)]
fn softmax<V: Simd<L>, const L: usize, const S: usize>(
    v: V,
    q: &[V::F; S],
    max: V::F,
    inv_tau: V::F,
    low: V::U,
    n: V::U,
) -> V::U {
    weighted_slot::<V, L, S>(v, &softmax_weights::<V, L, S>(v, q, max, inv_tau), low, n)
}

/// VDBE-softmax's weights of the exploratory choice (`explore::spread_to_unit`, then
/// `softmax_weights` with τ = 1): the `n` allowed slots of a row mapped linearly to [−1, 1]
/// (v = ((q − lo) / span) · 2 − 1, all 0 when span = max − lo is 0), the slots from n −∞ so
/// that their weight is 0, then softmax over them from their own maximum.
#[inline(always)]
fn vdbe_softmax_weights<V: Simd<L>, const L: usize, const S: usize>(
    v: V,
    q: &[V::F; S],
    max: V::F,
    n: V::U,
) -> [V::F; S] {
    let lo = minimum::<V, L, S>(v, q, n);
    let span = v.sub_f(max, lo);
    // Spans are never negative (nor NaN): "not above 0" is "equal to 0".
    let flat = v.m_andnot(v.gt_f(span, v.splat_f(0.0)), v.m_from_bits(u32::MAX));
    let (two, one) = (v.splat_f(2.0), v.splat_f(1.0));
    let mut spread = *q;
    for (j, value) in spread.iter_mut().enumerate() {
        let mapped = v.sub_f(v.mul_f(v.div_f(v.sub_f(*value, lo), span), two), one);
        let mapped = v.select_f(flat, mapped, v.splat_f(0.0));
        let unused = v.m_andnot(v.lt_u(v.splat_u(j as u32), n), v.m_from_bits(u32::MAX));
        *value = v.select_f(unused, mapped, v.splat_f(f32::NEG_INFINITY));
    }
    let (_, spread_max) = greedy::<V, L, S>(v, &spread);
    softmax_weights::<V, L, S>(v, &spread, spread_max, one)
}

/// Whether some active lane of the chunks can truncate an episode, finish its run or the
/// episode before its next evaluation (`Chunk::until`), or count more steps than a packed
/// record holds within the next `BLOCK` steps (in which it ends at most
/// `Layout::block_episodes` episodes).
#[inline(always)]
fn needs_checks<V: Simd<L>, const L: usize>(
    v: V,
    layout: &Layout,
    chunks: &[&mut Chunk<L>],
) -> bool {
    let block = BLOCK as u32;
    // Saturating: a limit at or below BLOCK is always near.
    let steps_from = layout
        .max_steps
        .min(record::PACKED_STEPS)
        .saturating_sub(block);
    // (A loop, not `any` with a closure: see `greedy`.)
    let mut near = 0;
    for chunk in chunks {
        let active = v.m_from_bits(chunk.active);
        let safe_steps = v.lt_u(v.load_u(&chunk.steps), v.splat_u(steps_from));
        // until − the episodes a block can end, saturating at 0.
        let until = v.load_u(&chunk.until);
        let ends = layout.block_episodes;
        let episodes_from = v.select_u(
            v.lt_u(until, v.splat_u(ends)),
            v.add_u(until, v.splat_u(ends.wrapping_neg())),
            v.splat_u(0),
        );
        let safe_episodes = v.lt_u(v.load_u(&chunk.episode), episodes_from);
        near |= v.m_bits(v.m_andnot(v.m_and(safe_steps, safe_episodes), active));
    }
    near != 0
}

/// What a step has read for a chunk before its arithmetic.
#[derive(Clone, Copy)]
struct Read<V: Simd<L>, const L: usize, const S: usize> {
    /// The high and low halves of the step's first draw.
    x: (V::U, V::U),
    /// Those of its second draw (irl).
    y: (V::U, V::U),
    /// Those of its third draw, when the strategy takes one.
    z: (V::U, V::U),
    /// The slot last seen chosen in the state entered (`predictive`; `u32::MAX`: never).
    seen: V::U,
    /// VDBE's ε of the chosen-in state.
    eps_choice: V::F,
    /// `Layout::props` of the state entered.
    props: V::U,
    /// The states the slots of the chosen-in state lead to (`Layout::next`).
    nexts: [V::U; 2],
    /// The feedback coin's `last` for each lane's episode (irl).
    last: V::U,
    stop: V::M,
    row_rel: V::U,
    row: [V::F; S],
    /// Advise's labels Δ of the chosen-in state's slots, as f32 bits of i32.
    labels: [V::F; S],
}

/// A block's constants and the chunks' buffers.
struct Stepper<'l, V: Simd<L>, const L: usize, const N: usize, const E: u8, const C: bool> {
    v: V,
    c: Consts<V, L>,
    layout: &'l Layout,
    /// Draws per choice.
    k: usize,
    /// The teaching strategy when it is not the paper's (see `AdviceLayout::teaching`).
    teaching: Option<TeachingLayout>,
    /// The teaching counts the records keep.
    kept: Option<Recorded>,
    draws_z: bool,
    predictive: bool,
    /// The teacher labels (Advise): the choice is shaped by the labels.
    advise: bool,
    explore: Explore,
    /// The experiment sets `failure_q` / bootstraps from the row's maximum.
    failure_q: bool,
    q_learning: bool,
    /// Some action of the initial state enters a stop state.
    initial_may_stop: bool,
    /// Every acting state allows all 8 actions (`rl`).
    full_rows: bool,
    /// The feedback coin's `last` in every lane, and whether it can hit, when L is the same
    /// in every episode (then no lane's episode is needed).
    feedback_last: Option<V::U>,
    feedback_on: Option<bool>,
    q: [*mut f32; N],
    draws: [*const [Row<u32, L>; 2]; N],
    /// Each chunk's table of the slots last seen per state (`predictive`), and of ε(s) (VDBE).
    seen: [*mut u32; N],
    eps: [*mut f32; N],
    /// Each chunk's labels Δ (Advise), cell by cell as its Q-tables.
    labels: [*mut u32; N],
    /// Record buffers: steps (packed or not), meta, advised, given, asks, attention, budget,
    /// feedback, right.
    records: [[*mut u32; 9]; N],
    recorded: [usize; N],
    /// Lanes (of either chunk) whose run ended in the block (checked blocks).
    runs_over: u32,
}

impl<V: Simd<L>, const L: usize, const N: usize, const E: u8, const C: bool>
    Stepper<'_, V, L, N, E, C>
{
    // What the block's shape `E` fixes at compile time (`shape`), else the layout's values.

    #[inline(always)]
    fn explore(&self) -> Explore {
        shape::explore(E).unwrap_or(self.explore)
    }
    #[inline(always)]
    fn teaching(&self) -> Option<TeachingLayout> {
        if E == shape::PLAIN {
            None
        } else {
            self.teaching
        }
    }
    #[inline(always)]
    fn kept(&self) -> Option<Recorded> {
        if E == shape::PLAIN { None } else { self.kept }
    }
    #[inline(always)]
    fn advise(&self) -> bool {
        E != shape::PLAIN && self.advise
    }
    #[inline(always)]
    fn predictive(&self) -> bool {
        E != shape::PLAIN && self.predictive
    }
    #[inline(always)]
    fn draws_z(&self) -> bool {
        E != shape::PLAIN && self.draws_z
    }
}

impl<V: Simd<L>, const L: usize, const N: usize, const E: u8, const C: bool>
    Stepper<'_, V, L, N, E, C>
{
    /// The reads of step `i` for chunk `n`: the entered state's facts from the per-state tables,
    /// the draws, feedback thresholds, then the chosen-in state's rows.
    #[inline(always)]
    fn read<const S: usize, const ADVICE: bool>(
        &self,
        n: usize,
        l: &Lanes<V, L>,
        i: usize,
    ) -> Read<V, L, S> {
        let v = self.v;
        let layout = self.layout;
        // The row the next action is chosen from: the state entered, or the initial state
        // (row 0) where it stops; known from `next` alone, so that its read does not wait for
        // the read of the entered state's facts.
        let goes_on = v.lt_u(l.next, v.splat_u(next::STOPS));
        let row_rel = v.shl_u(v.keep_u(goes_on, l.next), if S > 4 { 3 } else { 2 });
        // SAFETY: a row start is at most 44 · stride, S ≤ stride (4, or 8 when S > 4), and
        // each lane's table has ROWS · stride floats from `c.base`, which is k · ROWS · stride
        // in lane k; row starts are multiples of 4.
        let ([props, next_low, next_high], row) =
            unsafe { v.facts_and_row::<S>(layout, l.next, row_rel, self.c.base, self.q[n]) };
        let stop = v.test_u(props, v.splat_u(prop::KIND));
        let nexts = [next_low, next_high];
        // SAFETY: `draws` holds `BLOCK · k` pairs of rows (`Chunk::new`), and i < BLOCK.
        let d = unsafe { &*self.draws[n].add(self.k * i) };
        let x = (v.load_u(&d[0]), v.load_u(&d[1]));
        let (mut y, mut last) = ((v.splat_u(0), v.splat_u(0)), v.splat_u(0));
        let (mut z, mut seen) = ((v.splat_u(0), v.splat_u(0)), v.splat_u(0));
        if ADVICE {
            if self.draws_z() {
                // SAFETY: as above, the third draw of the step.
                let e = unsafe { &*self.draws[n].add(self.k * i + 2) };
                z = (v.load_u(&e[0]), v.load_u(&e[1]));
            }
            if self.predictive() {
                let state = v.and_u(l.next, v.splat_u(next::STATE));
                // SAFETY: each lane's table has `ROWS` entries from its base, and a state
                // entered is below `ROWS`.
                seen = unsafe { v.gather_u(self.seen[n], v.add_u(self.c.seen_base, state)) };
            }
            let advice = layout.advice.as_ref().expect("irl");
            // SAFETY: as above, the second draw of the step.
            let e = unsafe { &*self.draws[n].add(self.k * i + 1) };
            y = (v.load_u(&e[0]), v.load_u(&e[1]));
            last = match self.feedback_last {
                Some(last) => last,
                // SAFETY: an active lane's episode is below `episodes` (the run ends there), an
                // idle lane's does not move; the table has `episodes + 1` entries.
                None => unsafe { v.gather_u(advice.feedback.as_ptr(), l.episode) },
            };
        }
        let mut labels = [v.splat_f(0.0); S];
        if ADVICE && self.advise() {
            // SAFETY: as the row gather: the labels have the cells of the Q-tables.
            labels =
                unsafe { v.gather_row::<S>(self.labels[n].cast(), v.add_u(row_rel, self.c.base)) };
        }
        let mut eps_choice = v.splat_f(0.0);
        if self.explore().is_vdbe() {
            let shift = if S > 4 { 3 } else { 2 };
            let choice = v.add_u(self.c.seen_base, v.shr_u(row_rel, shift));
            // SAFETY: as `seen`: a lane's ε table has `ROWS` entries, and a row start divided
            // by the stride is a state below `ROWS`.
            eps_choice = unsafe { v.f_from_bits(v.gather_u(self.eps[n].cast(), choice)) };
        }
        Read {
            x,
            y,
            z,
            seen,
            eps_choice,
            props,
            nexts,
            last,
            stop,
            row_rel,
            row,
            labels,
        }
    }

    /// The arithmetic of a step for chunk `n` on what `read` read: the choice, the update and
    /// its scatter, the records. Returns the lanes that need the slow path (checked blocks).
    #[inline(always)]
    fn finish<const S: usize, const ADVICE: bool>(
        &mut self,
        n: usize,
        l: &mut Lanes<V, L>,
        r: Read<V, L, S>,
    ) -> u32 {
        let (v, c) = (self.v, &self.c);
        let Read {
            props: word, stop, ..
        } = r;
        let mut q = r.row;
        let going_on = v.m_andnot(stop, c.all);
        let reward = v.lookup_f(c.rewards, word);
        let fixed = self
            .failure_q
            .then(|| v.test_u(word, v.splat_u(prop::FAILURE_Q)));
        // A lane that stepped from the initial state into a stop state chooses its next first
        // action from the row its update is about to change: put the update in first. (Not a
        // lane whose run is over: its writes leave the table as it is, see below.)
        let live_stop = if C { v.m_and(stop, l.active) } else { stop };
        let from_initial = v.le_u_where(live_stop, l.cell, c.row_last);
        let mut eps_choice = r.eps_choice;
        if self.initial_may_stop && v.m_bits(from_initial) != 0 {
            let mut updated = v.add_f(l.q_sa, v.mul_f(c.alpha, v.sub_f(reward, l.q_sa)));
            if let Some(fixed) = fixed {
                updated = v.select_f(fixed, updated, c.failure_q);
            }
            for (j, value) in q.iter_mut().enumerate() {
                let here = v.m_and(from_initial, v.eq_u(l.cell, v.splat_u(j as u32)));
                *value = v.select_f(here, *value, updated);
            }
            if self.explore().is_vdbe() {
                // And its ε(initial), which the choice reads.
                let delta = v.sub_f(reward, l.q_sa);
                let updated = self.vdbe::<S>(l.cell, l.eps_sa, delta);
                eps_choice = v.select_f(from_initial, eps_choice, updated);
            }
        }

        // The exploration rule over the row: ε-greedy's coin from high(x), VDBE's from
        // unit_f32(x) against ε(s), the random slot from low(x) and n; softmax from low(x).
        let (greedy, max) = greedy::<V, L, S>(v, &q);
        let random = if self.full_rows {
            // n = 8 everywhere: pick_index(bits, 8) is the top 3 bits.
            v.shr_u(r.x.1, 29)
        } else {
            v.mul_hi_u(r.x.1, v.shr_u(word, prop::COUNT_SHIFT))
        };
        let mut slot = match self.explore() {
            _ if ADVICE && self.advise() => self.advise_slot::<S>(&r, &q, greedy, max, eps_choice),
            Explore::EGreedy => {
                let explores = v.le_u_where(c.explore_on, r.x.0, c.explore_last);
                v.select_u(explores, greedy, random)
            }
            Explore::Vdbe => {
                let explores = v.gt_f(eps_choice, unit(v, r.x.0));
                v.select_u(explores, greedy, random)
            }
            Explore::Softmax => {
                let n = v.shr_u(word, prop::COUNT_SHIFT);
                softmax::<V, L, S>(v, &q, max, c.inv_tau, r.x.1, n)
            }
            Explore::VdbeSoftmax => {
                let explores = v.gt_f(eps_choice, unit(v, r.x.0));
                let n = v.shr_u(word, prop::COUNT_SHIFT);
                let weights = vdbe_softmax_weights::<V, L, S>(v, &q, max, n);
                let soft = weighted_slot::<V, L, S>(v, &weights, r.x.1, n);
                v.select_u(explores, greedy, soft)
            }
        };
        if ADVICE {
            // The feedback coin L_e from high(y), never on a first action; the advised slot by
            // the consistency coin from low(y).
            let (y_high, y_low) = r.y;
            let coin = match self.feedback_on {
                Some(true) => going_on,
                Some(false) => v.m_from_bits(0),
                None => v.m_andnot(stop, v.lt_u(l.episode, c.feedback_until)),
            };
            let coin = v.le_u_where(coin, y_high, r.last);
            let consistent = v.le_u_where(c.consistent_on, y_low, c.consistent_last);
            let best = v.and_u(v.shr_u(word, prop::BEST_SHIFT), v.splat_u(prop::SLOT_BITS));
            let worst = v.and_u(v.shr_u(word, prop::WORST_SHIFT), v.splat_u(prop::SLOT_BITS));
            match self.teaching() {
                None => {
                    slot = v.select_u(coin, slot, v.select_u(consistent, worst, best));
                    l.advised = v.inc_where(l.advised, coin);
                }
                Some(_) if self.advise() => self.label::<S>(n, l, &r, coin, consistent, best, slot),
                Some(t) => {
                    slot =
                        self.teach::<S>(n, l, &r, t, &q, max, slot, coin, consistent, best, worst);
                }
            }
        }
        let q_next = pick::<V, L, S>(v, &q, slot);

        // The update, as the reference computes it: q + α (target − q); a stop's target is r
        // (+0 added).
        let bootstrap = if self.q_learning { max } else { q_next };
        let target = v.add_f(reward, v.mul_f_where(going_on, c.gamma, bootstrap));
        let delta = v.sub_f(target, l.q_sa);
        let mut updated = v.add_f(l.q_sa, v.mul_f(c.alpha, delta));
        if let Some(fixed) = fixed {
            updated = v.select_f(fixed, updated, c.failure_q);
        }
        if C {
            // A lane whose run ended earlier in the block writes back the value its cell holds:
            // its table stays the run's final one (`q_sa` is what the table held when the lane
            // read it, and nothing else writes there).
            updated = v.select_f(l.active, l.q_sa, updated);
        }
        // SAFETY: a cell is below the table length, as above, and lanes' tables do not
        // overlap, so the indices are distinct.
        unsafe { v.scatter_f(self.q[n], v.add_u(l.cell, c.base), updated) };
        if self.explore().is_vdbe() {
            // ε of the updated pair's state follows with the same δ (r − Q for a stop, also
            // where `failure_q` sets Q).
            let epsilon = self.vdbe::<S>(l.cell, l.eps_sa, delta);
            let shift = if S > 4 { 3 } else { 2 };
            let at = v.add_u(c.seen_base, v.shr_u(l.cell, shift));
            // SAFETY: as the gather in `read`; lanes' tables do not overlap.
            unsafe { v.scatter_f(self.eps[n], at, epsilon) };
            // The next pair's state is the chosen-in one, whose ε no update touches before
            // the next step's (a pair never leads to its own state; the initial state's own
            // update is in `eps_choice` already).
            l.eps_sa = eps_choice;
        }

        l.cell = v.add_u(r.row_rel, slot);
        // The next state: byte `slot` of the lane's `Layout::next` entry.
        l.next = if S > 4 {
            let high = v.test_u(slot, v.splat_u(4));
            let four = v.select_u(high, r.nexts[0], r.nexts[1]);
            v.shuffle_bytes_u(four, v.or_u(v.and_u(slot, v.splat_u(3)), c.own_byte))
        } else {
            v.shuffle_bytes_u(r.nexts[0], v.or_u(slot, c.own_byte))
        };
        l.q_sa = q_next;
        // (A lane whose run is over counts no steps: its 0 from the run's last stop stays.)
        let steps = if C {
            v.inc_where(l.steps, l.active)
        } else {
            v.add_u(l.steps, v.splat_u(1))
        };
        let ended = v.m_and(stop, l.active);
        let [s_out, m_out, a_out, ..] = self.records[n];
        let at = self.recorded[n];
        // SAFETY: the record buffers hold BLOCK · L + L values (`Chunk::new`) and at most L
        // records are added per step.
        unsafe {
            let kind = v.shl_u(word, 32 - 2);
            if C {
                let meta = v.or_u(c.lane_ids, v.shr_u(kind, 32 - 2 - record::KIND_SHIFT));
                v.compress_store(ended, steps, s_out.add(at));
                v.compress_store(ended, meta, m_out.add(at));
            } else {
                // Steps below 2^26 here (`needs_checks`); the kind from bit 30.
                let packed = v.or_u(v.or_u(steps, c.packed_lanes), kind);
                v.compress_store(ended, packed, s_out.add(at));
            }
            if ADVICE {
                v.compress_store(ended, l.advised, a_out.add(at));
            }
            if let Some(rec) = self.kept() {
                let [.., given, asks, attention, budget, feedback, right] = self.records[n];
                if rec.given {
                    v.compress_store(ended, l.given, given.add(at));
                }
                if rec.asks {
                    v.compress_store(ended, l.asks, asks.add(at));
                }
                if rec.attention {
                    v.compress_store(ended, l.attention, attention.add(at));
                }
                if rec.budget {
                    v.compress_store(ended, l.budget, budget.add(at));
                }
                if rec.feedback {
                    v.compress_store(ended, l.feedback, feedback.add(at));
                    v.compress_store(ended, l.right, right.add(at));
                }
            }
        }
        self.recorded[n] = at + v.m_bits(ended).count_ones() as usize;
        l.steps = v.keep_u(going_on, steps);
        if ADVICE {
            l.advised = v.keep_u(going_on, l.advised);
        }
        if self.teaching().is_some() {
            l.given = v.keep_u(going_on, l.given);
            l.asks = v.keep_u(going_on, l.asks);
            l.attention = v.keep_u(going_on, l.attention);
            l.feedback = v.keep_u(going_on, l.feedback);
            l.right = v.keep_u(going_on, l.right);
        }
        if (ADVICE && self.feedback_on.is_none()) || C {
            l.episode = v.inc_where(l.episode, ended);
        }
        if !C {
            return 0;
        }
        let truncated = v.m_andnot(stop, v.eq_u(steps, c.max_steps));
        let over = v.m_and(ended, v.eq_u(l.episode, l.until));
        // The last episode of a run does not end the block: the lane goes quiet for the rest
        // of it (no records, no steps, no change to its table), and the batch engine starts
        // its next run after the block. An evaluation due, or a truncation, ends the block.
        let run_over = v.m_and(over, v.eq_u(l.until, c.episodes));
        l.active = v.m_andnot(run_over, l.active);
        self.runs_over |= v.m_bits(run_over);
        v.m_bits(v.m_and(l.active, v.m_or(truncated, over)))
    }
}

impl<V: Simd<L>, const L: usize, const N: usize, const E: u8, const C: bool>
    Stepper<'_, V, L, N, E, C>
{
    /// VDBE's new ε of the state of `cell` (`explore::vdbe_update`): from its ε `epsilon` and
    /// the TD error `delta` of the update of Q at `cell`.
    #[inline(always)]
    fn vdbe<const S: usize>(&self, cell: V::U, epsilon: V::F, delta: V::F) -> V::F {
        let (v, c) = (self.v, &self.c);
        let state = v.shr_u(cell, if S > 4 { 3 } else { 2 });
        let scaled = v.mul_f(c.alpha, delta);
        // −|α δ|: the sign bit set.
        let negative = v.f_from_bits(v.or_u(v.f_bits(scaled), v.splat_u(1 << 31)));
        let g = exp_f32(v, v.mul_f(negative, c.inv_sigma));
        let one = v.splat_f(1.0);
        let f = v.div_f(v.sub_f(one, g), v.add_f(one, g));
        let d = v.f_from_bits(v.table_u(&self.layout.vdbe_d, state));
        let omd = v.f_from_bits(v.table_u(&self.layout.vdbe_omd, state));
        let e = v.add_f(v.mul_f(d, f), v.mul_f(omd, epsilon));
        v.select_f(v.gt_f(v.splat_f(VDBE_FLOOR), e), e, v.splat_f(0.0))
    }

    /// Advise's slot (`explore::advise_choose`): weights πQ · πF over the `n` allowed slots,
    /// πQ the exploration rule's own distribution (unnormalised as the reference keeps it),
    /// πF = 1 / (1 + exp(Δ · ln((1 − Ĉ) / Ĉ))); one weighted draw from low(x), from πQ alone
    /// where every product is 0.
    #[inline(always)]
    fn advise_slot<const S: usize>(
        &self,
        r: &Read<V, L, S>,
        q: &[V::F; S],
        greedy: V::U,
        max: V::F,
        epsilon: V::F,
    ) -> V::U {
        let (v, c) = (self.v, &self.c);
        let n = v.shr_u(r.props, prop::COUNT_SHIFT);
        let (zero, one) = (v.splat_f(0.0), v.splat_f(1.0));
        let state = v.shr_u(r.row_rel, if S > 4 { 3 } else { 2 });
        let mut pi_q = [zero; S];
        match self.explore() {
            Explore::EGreedy | Explore::Vdbe => {
                let (base, top) = if self.explore() == Explore::EGreedy {
                    let base = v.f_from_bits(v.table_u(&self.layout.advise_base, state));
                    let top = v.f_from_bits(v.table_u(&self.layout.advise_top, state));
                    (base, top)
                } else {
                    let inv_n = v.f_from_bits(v.table_u(&self.layout.vdbe_d, state));
                    let base = v.mul_f(epsilon, inv_n);
                    (base, v.add_f(base, v.sub_f(one, epsilon)))
                };
                for (j, p) in pi_q.iter_mut().enumerate() {
                    let j = v.splat_u(j as u32);
                    let value = v.select_f(v.eq_u(greedy, j), base, top);
                    *p = v.select_f(v.lt_u(j, n), zero, value);
                }
            }
            Explore::Softmax => pi_q = softmax_weights::<V, L, S>(v, q, max, c.inv_tau),
            Explore::VdbeSoftmax => {
                let e = vdbe_softmax_weights::<V, L, S>(v, q, max, n);
                let mut total = zero;
                for &w in &e {
                    total = v.add_f(total, w);
                }
                let rest = v.sub_f(one, epsilon);
                for (j, p) in pi_q.iter_mut().enumerate() {
                    let is_greedy = v.select_f(v.eq_u(greedy, v.splat_u(j as u32)), zero, one);
                    let spread = v.mul_f(epsilon, v.div_f(e[j], total));
                    *p = v.add_f(spread, v.mul_f(rest, is_greedy));
                }
            }
        }
        let mut weights = pi_q;
        let mut total = zero;
        for (w, &label) in weights.iter_mut().zip(&r.labels) {
            let delta = v.i_to_f(v.f_bits(label));
            let pi_f = v.div_f(one, v.add_f(one, exp_f32(v, v.mul_f(delta, c.ln_ratio))));
            *w = v.mul_f(*w, pi_f);
            total = v.add_f(total, *w);
        }
        // Weights are never negative: "not above 0" is "0".
        let none = v.m_andnot(v.gt_f(total, zero), c.all);
        for (w, &p) in weights.iter_mut().zip(&pi_q) {
            *w = v.select_f(none, *w, p);
        }
        weighted_slot::<V, L, S>(v, &weights, r.x.1, n)
    }

    /// Advise's teacher at a step where the feedback coin came up: labels the slot taken right
    /// iff it is the trainer's best, flipped where the consistency coin missed; Δ of the cell
    /// ± 1 (saturating), counted. Every lane writes its cell back (unchanged without a label).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn label<const S: usize>(
        &self,
        n: usize,
        l: &mut Lanes<V, L>,
        r: &Read<V, L, S>,
        coin: V::M,
        consistent: V::M,
        best: V::U,
        slot: V::U,
    ) {
        let (v, c) = (self.v, &self.c);
        let is_best = v.eq_u(slot, best);
        // right = (slot is best) XOR flip, flip = not consistent: both or neither.
        let both = v.m_and(is_best, consistent);
        let neither = v.m_andnot(v.m_or(is_best, consistent), c.all);
        let right = v.m_and(coin, v.m_or(both, neither));
        let old = v.f_bits(pick::<V, L, S>(v, &r.labels, slot));
        let up = v.select_u(
            v.eq_u(old, v.splat_u(i32::MAX as u32)),
            v.add_u(old, v.splat_u(1)),
            old,
        );
        let down = v.select_u(
            v.eq_u(old, v.splat_u(i32::MIN as u32)),
            v.add_u(old, v.splat_u(u32::MAX)),
            old,
        );
        let new = v.select_u(coin, old, v.select_u(right, down, up));
        // SAFETY: a cell is below the table length and lanes' tables do not overlap (as the Q
        // scatter).
        unsafe {
            v.scatter_u(
                self.labels[n],
                v.add_u(v.add_u(r.row_rel, slot), c.base),
                new,
            )
        };
        l.feedback = v.inc_where(l.feedback, coin);
        l.right = v.inc_where(l.right, right);
    }

    /// A teaching strategy's decision at a step (`engine-v2`, "Teaching strategies"), given the
    /// student's own slot `own`, the feedback coin, the consistency coin and the trainer's
    /// best and worst slots in the chosen-in state; counts it, and returns the slot taken.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn teach<const S: usize>(
        &self,
        n: usize,
        l: &mut Lanes<V, L>,
        r: &Read<V, L, S>,
        t: TeachingLayout,
        q: &[V::F; S],
        max: V::F,
        own: V::U,
        coin: V::M,
        consistent: V::M,
        best: V::U,
        worst: V::U,
    ) -> V::U {
        let (v, c) = (self.v, &self.c);
        let word = r.props;
        // Nothing is attended to, asked or given on a first action or once the budget is spent.
        let mut open = v.m_andnot(r.stop, c.all);
        if t.budget.is_some() {
            open = v.m_andnot(v.eq_u(l.budget, v.splat_u(0)), open);
        }
        let important = v.m_and(open, v.test_u(word, v.splat_u(prop::IMPORTANT)));
        let mistake = v.m_andnot(v.eq_u(own, best), important);
        let none = v.m_from_bits(0);
        let (attend, ask, give) = match t.strategy {
            Strategy::Random => {
                let give = v.m_and(coin, open);
                (give, none, give)
            }
            Strategy::Early => (open, none, open),
            Strategy::Importance => (open, none, important),
            Strategy::Mistake => (open, none, mistake),
            Strategy::Predictive => (open, none, v.m_andnot(v.eq_u(r.seen, best), important)),
            Strategy::AskUncertain | Strategy::AskImportant | Strategy::Joint => {
                let gap = gap::<V, L, S>(v, q, max, v.shr_u(word, prop::COUNT_SHIFT));
                let asks = if t.strategy == Strategy::AskImportant {
                    v.gt_f(gap, c.ask_threshold)
                } else {
                    v.gt_f(c.ask_threshold, gap)
                };
                let asks = v.m_and(asks, open);
                let give = if t.strategy == Strategy::Joint {
                    v.m_and(asks, mistake)
                } else {
                    asks
                };
                (asks, asks, give)
            }
            Strategy::Advise => unreachable!("Advise labels (`label`), it does not advise"),
        };
        l.attention = v.inc_where(l.attention, attend);
        l.asks = v.inc_where(l.asks, ask);
        l.given = v.inc_where(l.given, give);
        if t.budget.is_some() {
            l.budget = v.select_u(give, l.budget, v.add_u(l.budget, v.splat_u(u32::MAX)));
        }
        let bad = if t.bad_random {
            v.mul_hi_u(r.z.1, v.shr_u(word, prop::COUNT_SHIFT))
        } else {
            worst
        };
        let advice = v.select_u(consistent, bad, best);
        let followed = v.le_u_where(v.m_and(give, c.follow_on), r.z.0, c.follow_last);
        l.advised = v.inc_where(l.advised, followed);
        let slot = v.select_u(followed, own, advice);
        if self.predictive() {
            // The slot the teacher sees taken in the state entered; a stop lane writes into its
            // stop state's entry, which no choice reads.
            let state = v.and_u(l.next, v.splat_u(next::STATE));
            // SAFETY: as the gather in `read`; lanes' tables do not overlap.
            unsafe { v.scatter_u(self.seen[n], v.add_u(c.seen_base, state), slot) };
        }
        slot
    }
}

/// Steps the `N` chunks (1 or 2) through up to `BLOCK` steps (see the module documentation);
/// true if a lane of the group needs the slow path after the last step taken.
///
/// Two chunks step half a step apart: the reads of one are issued before the arithmetic of
/// the other, so each chunk's row reads run while the other computes. That needs both chunks'
/// vectors in registers: with AVX2's 16 the skew spills more than it hides (AVX2 on an AMD
/// EPYC: `aff` 6 % and `irl` 3 % faster without it), and the chunks step in turn. AVX-512's 32
/// hold them even for rows of 8 (`rl` on Zen 5: 2–7 % faster in the best repetitions).
#[inline(always)]
pub fn run_block<
    V: Simd<L>,
    const L: usize,
    const N: usize,
    const S: usize,
    const ADVICE: bool,
    const E: u8,
>(
    v: V,
    layout: &Layout,
    chunks: [&mut Chunk<L>; N],
) -> bool {
    // Blocks with and without checks compiled apart: the checks' values do not take
    // registers from the common case.
    if needs_checks(v, layout, &chunks) {
        steps::<V, L, N, S, ADVICE, E, true>(v, layout, chunks)
    } else {
        steps::<V, L, N, S, ADVICE, E, false>(v, layout, chunks)
    }
}

/// `run_block` of a block that needs checks (`CHECKED`) or not.
#[inline(always)]
fn steps<
    V: Simd<L>,
    const L: usize,
    const N: usize,
    const S: usize,
    const ADVICE: bool,
    const E: u8,
    const CHECKED: bool,
>(
    v: V,
    layout: &Layout,
    mut chunks: [&mut Chunk<L>; N],
) -> bool {
    assert!(N == 1 || N == 2, "groups of one or two chunks");
    let k = layout.draws_per_choice();
    debug_assert_eq!(k >= 2, ADVICE);
    let teaching = layout.advice.as_ref().and_then(|a| a.teaching);
    debug_assert!(S == layout.slots && S <= layout.stride);
    // A row starts at state · stride = state << 2 or << 3 (`Stepper::read`).
    debug_assert_eq!(layout.stride, if S > 4 { 8 } else { 4 });
    let table_len = layout.table_len() as u32;
    let c = Consts::<V, L> {
        base: v.load_u(&Row(std::array::from_fn(|k| k as u32 * table_len))),
        lane_ids: v.lane_ids(),
        packed_lanes: v.shl_u(v.lane_ids(), record::META_SHIFT),
        rewards: v.lookup_table(layout.reward),
        alpha: v.splat_f(layout.alpha),
        gamma: v.splat_f(layout.gamma),
        failure_q: v.splat_f(layout.failure_q),
        explore_on: v.m_from_bits(if layout.explore.on { u32::MAX } else { 0 }),
        explore_last: v.splat_u(layout.explore.last),
        consistent_on: v.m_from_bits(match &layout.advice {
            Some(a) if a.consistency.on => u32::MAX,
            _ => 0,
        }),
        consistent_last: v.splat_u(layout.advice.as_ref().map_or(0, |a| a.consistency.last)),
        feedback_until: v.splat_u(layout.advice.as_ref().map_or(0, |a| a.feedback_until)),
        ask_threshold: v.splat_f(teaching.map_or(0.0, |t| t.ask_threshold)),
        follow_on: v.m_from_bits(if teaching.is_some_and(|t| t.follow.on) {
            u32::MAX
        } else {
            0
        }),
        follow_last: v.splat_u(teaching.map_or(0, |t| t.follow.last)),
        seen_base: v.load_u(&Row(std::array::from_fn(|k| (k * ROWS) as u32))),
        inv_tau: v.splat_f(layout.rule.inv_tau),
        inv_sigma: v.splat_f(layout.rule.inv_sigma),
        ln_ratio: v.splat_f(layout.advise().unwrap_or(0.0)),
        max_steps: v.splat_u(layout.max_steps),
        episodes: v.splat_u(layout.episodes),
        row_last: v.splat_u(layout.stride as u32 - 1),
        own_byte: v.load_u(&Row(std::array::from_fn(|k| {
            (4 * (k as u32 % 4)) | 0x8080_8000
        }))),
        all: v.m_from_bits(u32::MAX),
    };

    // Draws of the whole block; `chunk.rng` stays where the block starts.
    let mut end = [[[0u64; L]; 4]; N];
    for (n, chunk) in chunks.iter_mut().enumerate() {
        end[n] = chunk.rng;
        v.draw_block(&mut end[n], &mut chunk.draws, BLOCK * k);
        chunk.records.len = 0;
        chunk.records.packed = !CHECKED;
    }
    // (Loops, not closures: see `greedy`.)
    let mut lanes = [Lanes::<V, L> {
        cell: v.splat_u(0),
        next: v.splat_u(0),
        q_sa: v.splat_f(0.0),
        eps_sa: v.splat_f(0.0),
        steps: v.splat_u(0),
        episode: v.splat_u(0),
        until: v.splat_u(0),
        advised: v.splat_u(0),
        given: v.splat_u(0),
        asks: v.splat_u(0),
        attention: v.splat_u(0),
        budget: v.splat_u(0),
        feedback: v.splat_u(0),
        right: v.splat_u(0),
        active: v.m_from_bits(0),
    }; N];
    for (l, chunk) in lanes.iter_mut().zip(&chunks) {
        l.cell = v.load_u(&chunk.cell);
        // As a byte of `Layout::next`, which `chunk.next` keeps without the flag.
        let state = v.load_u(&chunk.next);
        let stops = v.test_u(v.table_u(&layout.props, state), v.splat_u(prop::KIND));
        l.next = v.select_u(stops, state, v.or_u(state, v.splat_u(next::STOPS)));
        l.q_sa = v.load_f(&chunk.q_sa);
        l.eps_sa = v.load_f(&chunk.eps_sa);
        l.steps = v.load_u(&chunk.steps);
        l.active = v.m_from_bits(chunk.active);
        if ADVICE || CHECKED {
            l.episode = v.load_u(&chunk.episode);
        }
        if CHECKED {
            l.until = v.load_u(&chunk.until);
        }
        if ADVICE {
            l.advised = v.load_u(&chunk.advised);
        }
        if teaching.is_some() {
            l.given = v.load_u(&chunk.given);
            l.asks = v.load_u(&chunk.asks);
            l.attention = v.load_u(&chunk.attention);
            l.budget = v.load_u(&chunk.budget);
            l.feedback = v.load_u(&chunk.feedback);
            l.right = v.load_u(&chunk.right);
        }
    }
    debug_assert!(
        E == shape::ANY || E == shape::of(layout),
        "a block of another shape"
    );
    let mut st = Stepper::<V, L, N, E, CHECKED> {
        v,
        c,
        layout,
        k,
        teaching,
        kept: teaching.map(|t| t.recorded()),
        draws_z: layout.advice.as_ref().is_some_and(|a| a.draws_z),
        predictive: teaching.is_some_and(|t| t.strategy == Strategy::Predictive),
        advise: layout.advise().is_some(),
        explore: layout.exploration(),
        failure_q: layout.props.0.iter().any(|p| p & prop::FAILURE_Q != 0),
        q_learning: layout.q_learning,
        initial_may_stop: layout.initial_may_stop(),
        full_rows: layout.count[..crate::task::ACTING_STATES]
            .iter()
            .all(|&n| n == 8),
        feedback_last: layout
            .advice
            .as_ref()
            .and_then(|a| a.feedback_constant)
            .map(|coin| v.splat_u(coin.last)),
        feedback_on: layout
            .advice
            .as_ref()
            .and_then(|a| a.feedback_constant)
            .map(|coin| coin.on),
        q: [std::ptr::null_mut(); N],
        draws: [std::ptr::null(); N],
        seen: [std::ptr::null_mut(); N],
        eps: [std::ptr::null_mut(); N],
        labels: [std::ptr::null_mut(); N],
        records: [[std::ptr::null_mut(); 9]; N],
        recorded: [0; N],
        runs_over: 0,
    };
    for (n, chunk) in chunks.iter_mut().enumerate() {
        st.q[n] = chunk.q.as_mut_ptr().cast::<f32>();
        st.draws[n] = chunk.draws.as_ptr().cast();
        st.seen[n] = chunk.seen.as_mut_ptr();
        st.eps[n] = chunk.eps.as_mut_ptr();
        st.labels[n] = chunk.labels.as_mut_ptr().cast();
        let r = &mut chunk.records;
        st.records[n] = [
            r.steps.as_mut_ptr(),
            r.meta.as_mut_ptr(),
            r.advised.as_mut_ptr(),
            r.given.as_mut_ptr(),
            r.asks.as_mut_ptr(),
            r.attention.as_mut_ptr(),
            r.budget.as_mut_ptr(),
            r.feedback.as_mut_ptr(),
            r.right.as_mut_ptr(),
        ];
    }

    let (mut taken, mut rare) = (BLOCK, false);
    // 16 registers cannot hold both chunks' vectors.
    let skew = N == 2 && V::REGISTERS >= 32;
    if !skew {
        for i in 0..BLOCK {
            let mut found = 0;
            for (n, l) in lanes.iter_mut().enumerate() {
                let r = st.read::<S, ADVICE>(n, l, i);
                found |= st.finish::<S, ADVICE>(n, l, r);
            }
            if found != 0 {
                (taken, rare) = (i + 1, true);
                break;
            }
        }
    } else {
        let mut a = st.read::<S, ADVICE>(0, &lanes[0], 0);
        for i in 0..BLOCK {
            let b = st.read::<S, ADVICE>(1, &lanes[1], i);
            let first = st.finish::<S, ADVICE>(0, &mut lanes[0], a);
            if i + 1 < BLOCK {
                a = st.read::<S, ADVICE>(0, &lanes[0], i + 1);
            }
            if first | st.finish::<S, ADVICE>(1, &mut lanes[1], b) != 0 {
                (taken, rare) = (i + 1, true);
                break;
            }
        }
    }

    for (n, chunk) in chunks.iter_mut().enumerate() {
        let l = &lanes[n];
        v.store_u(&mut chunk.cell, l.cell);
        v.store_u(&mut chunk.next, v.and_u(l.next, v.splat_u(next::STATE)));
        v.store_f(&mut chunk.q_sa, l.q_sa);
        v.store_f(&mut chunk.eps_sa, l.eps_sa);
        v.store_u(&mut chunk.steps, l.steps);
        if ADVICE {
            v.store_u(&mut chunk.advised, l.advised);
        }
        if teaching.is_some() {
            v.store_u(&mut chunk.given, l.given);
            v.store_u(&mut chunk.asks, l.asks);
            v.store_u(&mut chunk.attention, l.attention);
            v.store_u(&mut chunk.budget, l.budget);
            v.store_u(&mut chunk.feedback, l.feedback);
            v.store_u(&mut chunk.right, l.right);
        }
        chunk.records.len = st.recorded[n];
        if taken == BLOCK {
            chunk.rng = end[n];
        } else {
            v.advance(&mut chunk.rng, taken * k);
        }
    }
    // Lanes whose run ended in the block take their next runs in the batch engine.
    rare || st.runs_over != 0
}
