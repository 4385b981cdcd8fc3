//! One block of lockstep steps for a group of `N` chunks, written once over `Simd`.
//!
//! A block draws `BLOCK` steps' worth of random numbers for every lane first (the streams stay
//! in registers meanwhile), then steps: per step and chunk, one gather of the cell words
//! (`Layout::cells`) at the lanes' pending pairs, one row gather of the states where the next
//! actions are chosen, the choice, the update of Q(s, a) — whose old value the lane carries from
//! the step that chose a — scattered back, and the records of the episodes that ended,
//! compress-stored. All the reads of a step (draws, cell words, feedback thresholds, rows) are
//! issued for every chunk before the arithmetic that depends on them.
//!
//! Episode ends stay in the loop: a lane that enters a stop state chooses the first action of
//! its next episode with the same draws (the cell word already names the initial state's row).
//! What leaves it — a truncation (the next first action takes fresh draws), the last episode of
//! a run — ends the block after that step: `run_block` then winds every stream back to where
//! its lane stands and returns `true`, and the batch engine handles those lanes in plain code.

use super::layout::{BLOCK, Layout, cell};
use super::simd::Simd;
use crate::engine::batch::{Chunk, Row};

/// The loop-invariant vectors of a block.
struct Consts<V: Simd<L>, const L: usize> {
    /// Where each lane's table starts in its chunk's `q` (floats).
    base: V::U,
    lane_ids: V::U,
    rewards: V::F,
    alpha: V::F,
    gamma: V::F,
    failure_q: V::F,
    q_learning: V::M,
    explore_on: V::M,
    explore_last: V::U,
    consistent_on: V::M,
    consistent_last: V::U,
    feedback_until: V::U,
    max_steps: V::U,
    episodes: V::U,
    stride: V::U,
}

/// The state of a chunk's lanes that stays in registers through a block.
#[derive(Clone, Copy)]
struct Lanes<V: Simd<L>, const L: usize> {
    /// The pending pair as a cell, `state * stride + slot`.
    cell: V::U,
    /// Q of the pending pair, read when its action was chosen.
    q_sa: V::F,
    steps: V::U,
    episode: V::U,
    advised: V::U,
    active: V::M,
}

/// Greedy slot (ties to the lowest) and the maximum of a row, by a tree of pairwise compares in
/// which the right side wins only when strictly greater.
#[inline(always)]
fn greedy<V: Simd<L>, const L: usize, const S: usize>(v: V, q: &[V::F; S]) -> (V::U, V::F) {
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

/// Steps the `N` chunks through up to `BLOCK` steps (see the module documentation); true if a
/// lane of the group needs the slow path after the last step taken.
#[inline(always)]
pub fn run_block<V: Simd<L>, const L: usize, const N: usize, const S: usize, const ADVICE: bool>(
    v: V,
    layout: &Layout,
    mut chunks: [&mut Chunk<L>; N],
) -> bool {
    let k = layout.draws_per_choice();
    debug_assert_eq!(k, 1 + ADVICE as usize);
    debug_assert!(S == layout.slots && S <= layout.stride);
    let table_len = layout.table_len() as u32;
    let c = Consts::<V, L> {
        base: v.load_u(&Row(std::array::from_fn(|k| k as u32 * table_len))),
        lane_ids: v.lane_ids(),
        rewards: v.lookup_table(layout.reward),
        alpha: v.splat_f(layout.alpha),
        gamma: v.splat_f(layout.gamma),
        failure_q: v.splat_f(layout.failure_q),
        q_learning: v.m_from_bits(if layout.q_learning { u32::MAX } else { 0 }),
        explore_on: v.m_from_bits(if layout.explore.on { u32::MAX } else { 0 }),
        explore_last: v.splat_u(layout.explore.last),
        consistent_on: v.m_from_bits(match &layout.advice {
            Some(a) if a.consistency.on => u32::MAX,
            _ => 0,
        }),
        consistent_last: v.splat_u(layout.advice.as_ref().map_or(0, |a| a.consistency.last)),
        feedback_until: v.splat_u(layout.advice.as_ref().map_or(0, |a| a.feedback_until)),
        max_steps: v.splat_u(layout.max_steps),
        episodes: v.splat_u(layout.episodes),
        stride: v.splat_u(layout.stride as u32),
    };
    let cells = layout.cells.as_ptr();
    let feedback = layout
        .advice
        .as_ref()
        .map_or(std::ptr::null(), |a| a.feedback.as_ptr());

    // Draws of the whole block; `chunk.rng` stays where the block starts.
    let mut end = [[[0u64; L]; 4]; N];
    for (n, chunk) in chunks.iter_mut().enumerate() {
        end[n] = chunk.rng;
        v.draw_block(&mut end[n], &mut chunk.draws, BLOCK * k);
        chunk.records.len = 0;
    }
    let mut lanes = [Lanes::<V, L> {
        cell: v.splat_u(0),
        q_sa: v.splat_f(0.0),
        steps: v.splat_u(0),
        episode: v.splat_u(0),
        advised: v.splat_u(0),
        active: v.m_from_bits(0),
    }; N];
    for (l, chunk) in lanes.iter_mut().zip(&chunks) {
        *l = Lanes {
            cell: v.load_u(&chunk.cell),
            q_sa: v.load_f(&chunk.q_sa),
            steps: v.load_u(&chunk.steps),
            episode: v.load_u(&chunk.episode),
            advised: v.load_u(&chunk.advised),
            active: v.m_from_bits(chunk.active),
        };
    }
    let q_ptr: [*mut f32; N] = std::array::from_fn(|n| chunks[n].q.as_mut_ptr().cast::<f32>());
    let draws: [*const Row<u32, L>; N] =
        std::array::from_fn(|n| chunks[n].draws.as_ptr());
    let records: [[*mut u32; 3]; N] = std::array::from_fn(|n| {
        let r = &mut chunks[n].records;
        [r.steps.as_mut_ptr(), r.meta.as_mut_ptr(), r.advised.as_mut_ptr()]
    });
    let mut recorded = [0usize; N];

    let mut taken = BLOCK;
    let mut rare = false;
    for i in 0..BLOCK {
        // Reads first: draws, cell words, feedback thresholds.
        let mut x = [[v.splat_u(0); 2]; N];
        let mut y = [[v.splat_u(0); 2]; N];
        let mut word = [v.splat_u(0); N];
        let mut last = [v.splat_u(0); N];
        for n in 0..N {
            // SAFETY: `draws` holds `2 · k · BLOCK` rows (`Chunk::new`), and i < BLOCK.
            unsafe {
                let d = draws[n].add(2 * k * i);
                x[n] = [v.load_u(&*d), v.load_u(&*d.add(1))];
                if ADVICE {
                    y[n] = [v.load_u(&*d.add(2)), v.load_u(&*d.add(3))];
                }
            }
            // SAFETY: a lane's cell is a state's row start plus a slot below its count, both
            // from `cells` (or the initial state's), so below `cells.len()`.
            word[n] = unsafe { v.gather_u(cells, lanes[n].cell) };
            if ADVICE {
                // SAFETY: an active lane's episode is at most `episodes` (the run ends there), an
                // idle lane's does not move; the table has `episodes + 1` entries.
                last[n] = unsafe { v.gather_u(feedback, lanes[n].episode) };
            }
        }
        let mut stop = [v.m_from_bits(0); N];
        let mut row_rel = [v.splat_u(0); N];
        let mut rows = [[v.splat_f(0.0); S]; N];
        for n in 0..N {
            stop[n] = v.test_u(word[n], v.splat_u(cell::KIND));
            row_rel[n] = v.shr_u(word[n], cell::ROW_SHIFT);
            let row = v.add_u(row_rel[n], c.base);
            // SAFETY: a row start is at most 44 · stride, S ≤ stride, and each lane's table has
            // ROWS · stride floats from its base; row starts are multiples of 4.
            rows[n] = unsafe { v.gather_row::<S>(q_ptr[n], row) };
        }
        let mut any_rare = 0;
        for n in 0..N {
            let l = &mut lanes[n];
            let word = word[n];
            let stop = stop[n];
            let reward = v.lookup_f(c.rewards, word);
            let fails_to_value = v.test_u(word, v.splat_u(cell::FAILURE_Q));
            let q = &mut rows[n];
            // A lane that stepped from the initial state into a stop state chooses its next
            // first action from the row its update just changed: put the update in first.
            let from_initial = v.m_and(stop, v.lt_u(l.cell, c.stride));
            if v.m_bits(from_initial) != 0 {
                let updated = v.add_f(
                    l.q_sa,
                    v.mul_f(c.alpha, v.sub_f(reward, l.q_sa)),
                );
                let updated = v.select_f(fails_to_value, updated, c.failure_q);
                for (j, value) in q.iter_mut().enumerate() {
                    let here = v.m_and(from_initial, v.eq_u(l.cell, v.splat_u(j as u32)));
                    *value = v.select_f(here, *value, updated);
                }
            }

            // ε-greedy over the row: random slot from low(x), coin from high(x).
            let (greedy, max) = greedy::<V, L, S>(v, q);
            let explore = v.le_u_where(c.explore_on, x[n][0], c.explore_last);
            let count = v.and_u(
                v.shr_u(word, cell::COUNT_SHIFT),
                v.splat_u(cell::COUNT_BITS),
            );
            let random = v.mul_hi_u(x[n][1], count);
            let mut slot = v.select_u(explore, greedy, random);
            if ADVICE {
                // The feedback coin L_e from high(y), never on a first action; the advised
                // slot by the consistency coin from low(y).
                let asks = v.m_andnot(stop, v.lt_u(l.episode, c.feedback_until));
                let asks = v.le_u_where(asks, y[n][0], last[n]);
                let consistent = v.le_u_where(c.consistent_on, y[n][1], c.consistent_last);
                let advised = v.and_u(
                    v.select_u(
                        consistent,
                        v.shr_u(word, cell::WORST_SHIFT),
                        v.shr_u(word, cell::BEST_SHIFT),
                    ),
                    v.splat_u(cell::SLOT_BITS),
                );
                slot = v.select_u(asks, slot, advised);
                l.advised = v.inc_where(l.advised, asks);
            }
            let q_next = pick::<V, L, S>(v, q, slot);

            // The update, as the reference computes it: q + α (target − q).
            let bootstrap = v.select_f(c.q_learning, q_next, max);
            let target = v.add_f(reward, v.mul_f(c.gamma, bootstrap));
            let target = v.select_f(stop, target, reward);
            let updated = v.add_f(l.q_sa, v.mul_f(c.alpha, v.sub_f(target, l.q_sa)));
            let updated = v.select_f(fails_to_value, updated, c.failure_q);
            // SAFETY: a cell is below the table length, as above, and lanes' tables do not
            // overlap, so the indices are distinct.
            unsafe { v.scatter_f(q_ptr[n], v.add_u(l.cell, c.base), updated) };

            l.cell = v.add_u(row_rel[n], slot);
            l.q_sa = q_next;
            let steps = v.add_u(l.steps, v.splat_u(1));
            let ended = v.m_and(stop, l.active);
            let meta = v.or_u(c.lane_ids, v.and_u(word, v.splat_u(cell::RECORD_KIND)));
            // SAFETY: the record buffers hold BLOCK · L + L values (`Chunk::new`) and at most
            // L records are added per step.
            unsafe {
                let [s_out, m_out, a_out] = records[n];
                let at = recorded[n];
                let added = v.compress_store(ended, steps, s_out.add(at));
                v.compress_store(ended, meta, m_out.add(at));
                if ADVICE {
                    v.compress_store(ended, l.advised, a_out.add(at));
                }
                recorded[n] = at + added;
            }
            l.episode = v.inc_where(l.episode, ended);
            let truncated = v.m_andnot(stop, v.eq_u(steps, c.max_steps));
            let over = v.m_and(ended, v.eq_u(l.episode, c.episodes));
            any_rare |= v.m_bits(v.m_and(l.active, v.m_or(truncated, over)));
            l.steps = v.keep_u(v.m_andnot(stop, v.m_from_bits(u32::MAX)), steps);
            if ADVICE {
                l.advised = v.keep_u(v.m_andnot(stop, v.m_from_bits(u32::MAX)), l.advised);
            }
        }
        if any_rare != 0 {
            taken = i + 1;
            rare = true;
            break;
        }
    }

    for (n, chunk) in chunks.iter_mut().enumerate() {
        let l = &lanes[n];
        v.store_u(&mut chunk.cell, l.cell);
        v.store_f(&mut chunk.q_sa, l.q_sa);
        v.store_u(&mut chunk.steps, l.steps);
        v.store_u(&mut chunk.episode, l.episode);
        v.store_u(&mut chunk.advised, l.advised);
        chunk.records.len = recorded[n];
        if taken == BLOCK {
            chunk.rng = end[n];
        } else {
            v.advance(&mut chunk.rng, taken * k);
        }
    }
    rare
}
