//! The vector kernels of the batch engine: the layout they step, and one backend per processor.
//!
//! # Layout
//! A *chunk* is `L` lanes (16 with AVX-512, 8 with AVX2 and plain Rust), one run each, field by
//! field (`batch::Chunk`). A lane's Q-table keeps only the allowed actions of each state, as
//! *slots* of a row in code order (`layout`): rows of 4 floats when every A(s) has at most 4
//! actions (`aff`/`irl` with the task's affordances have 2 or 3), of 8 otherwise (`rl`, or a
//! learned model that affords more); unused slots hold −∞, so a greedy choice compares values
//! only, and ties go to the lowest slot, which is the lowest code. The kernels work in slots
//! only: a lane carries its pending pair as a cell (`state · stride + slot`), the state it
//! leads to, and Q of the pair, read when the action was chosen.
//!
//! Everything else a step needs is per state and read from 48-entry tables held in registers
//! (`Layout::props`, `Layout::next`; on AVX-512 two permutes per lookup, no memory access per
//! lane; AVX2, whose permutes take 8 entries, loads each lane's three words side by side from
//! `Layout::facts` instead, `Simd::state_facts`, addressed together with the row,
//! `Simd::facts_and_row`): for the state s' a step enters, the kind of stop and reward,
//! whether it sets `failure_q`, and the facts of the state where the next action is chosen —
//! s', or the initial state when s' stops — : its row, n, the trainer's best and worst slot,
//! and the states its slots lead to.
//!
//! A step (`step`) per chunk: the row gather of the chosen-in state, whose start the entered
//! state's byte of `Layout::next` gives (`next::STOPS` set: the initial state's row), so that
//! the row and the facts are read side by side, one read deep on the chain from one step to
//! the next; the greedy slot by compares, the random slot by a 32 × 32 → 64-bit multiply
//! (`pick_index`), both from the draws of a block generated 32 steps ahead with the streams in
//! registers; the update of the pending pair, scattered; the next state by a byte shuffle. An
//! episode that ends records itself by compress and the lane continues in the initial state
//! with the same draws, inside the loop. Two chunks step half a step apart (where the backend
//! has 32 registers), so the reads of one overlap the arithmetic of the other.
//! Truncations and run ends leave the vector loop at the end of that step — only in blocks
//! where some lane can reach one — and are handled in plain code (`batch`), with the streams
//! wound back to where each lane stands.
//!
//! # Phase 2 in this layout
//! The teaching strategies, explorations and counts of `engine-v2` fit without a new layout.
//! The strategies are stepped (`step`, `Stepper::teach`):
//! - **Teacher tables** (best, worst, important[s]): facts of the chosen-in state, fields of
//!   `Layout::props` (`prop::BEST_SHIFT`, `WORST_SHIFT`, `IMPORTANT`), read by the same
//!   lookup; `bad_advice = random` picks from low(z) with the random slot's multiply.
//! - **Student's gap** max − min over A(s') before the update: the greedy gives the max from the
//!   gathered row; the min is a second compare over the same row, slots ≥ n (n from `props`)
//!   left out. `ask-*` and `joint` compare it with t_ask.
//! - **Budget and counters** (B, given, asks, attention, followed): per-lane `u32` vectors kept
//!   in registers like `advised`, incremented by mask, each one more field of the
//!   compress-stored records; a budget that runs out is an ordinary mask (B > 0), and the
//!   batch engine tells the episode in which it reached 0 from the records.
//! - **predictive's last[s]**: a per-lane table of `ROWS` entries beside the Q-table (`seen`),
//!   gathered at the state entered and scattered with the slot taken.
//! - **A third draw z** is one more pair of rows in the block's draws (`draws_per_choice`).
//!
//! So are softmax, VDBE and VDBE-softmax exploration (`step::softmax`, `Stepper::vdbe`):
//! - **Softmax**: `exp_f32` lane-wise over the gathered slots (plain mul/add/compare/select, a
//!   round-to-nearest by adding 1.5·2²³, an exponent shift; the same operations as
//!   `explore::exp_f32`), running sums in slot order (= code order); "the first b with
//!   t < c_b" is a count of compares; unused slots hold −∞, whose weight is 0.
//! - **VDBE's ε(s)**: a per-lane table of `ROWS` entries shaped as `seen`, gathered at the
//!   chosen-in state (the coin) and at the pending pair's state (the update), and scattered
//!   after the Q update with the same δ; d = 1/n(s) and 1 − d come from per-state tables in
//!   registers. A lane that steps from the initial state into a stop state chooses with the
//!   ε(initial) its update has just set, as with the Q row. An ε below 2⁻⁶⁴ becomes 0 in every
//!   engine (`explore::VDBE_FLOOR`): a converged state's ε otherwise shrinks through the
//!   subnormal floats, and one subnormal lane makes a vector operation a microcode assist.
//!
//! - **VDBE-softmax** (`step::vdbe_softmax_weights`): VDBE's coin, then softmax with τ = 1 over the
//!   allowed slots mapped to [−1, 1] — the min is the gap's second compare, one divide per
//!   slot, the slots from n set to −∞ (weight 0) after the mapping, whose flat case gives 0.
//!
//! - **Advise** (`Stepper::advise_slot`, `Stepper::label`): the labels Δ(s, a) are an `i32`
//!   table per lane shaped like the Q-table (the same cells), gathered with the row index and
//!   written back at the chosen cell; the choice weighs each slot by the exploration's πQ
//!   (ε-greedy's per-state constants from tables in registers, VDBE's from ε(s), the softmax
//!   weights) times πF = 1 / (1 + `exp_f32`(Δ · ln ratio)), then draws as softmax does.
//!
//! - **Evaluation episodes** take no draws and do not learn: the batch engine walks them in
//!   plain code on a lane's compact rows after episodes K, 2K, …: the block ends after the
//!   episode before them (`Chunk::until`, the nearer of that and the run's end, where the lane
//!   only goes quiet; the block looks for either only where a lane can reach it within the
//!   block: `Layout::block_episodes`, from the shortest episode).
//!
//! # Backends
//! `Simd` is the set of lane-parallel operations; `Avx512`, `Avx2` and `Portable` implement
//! it, and `step` is written once over it, so every kernel makes the same decisions by the same
//! operations. The AVX-512 backend compiles each shape of block apart (`step::shape`: the
//! paper's experiments — ε-greedy, no teacher or the paper's — and each exploration rule), so
//! that each steps without the branches and live values of the others. AVX2 compiles apart
//! only the advised blocks of the paper's experiments (its other shapes apart were measured no
//! faster), the portable backend one block for all. `v1` is the previous AVX-512 kernel with
//! its own batch engine, kept for one release as `avx512-v1` so that the gain is measured side
//! by side.
//!
//! The AVX-512 and AVX2 backends read a step's rows (`Simd::gather_row`) in one of two ways,
//! fixed by their `GATHER` parameter: by gathers of slot pairs, or by one load per lane and a
//! transpose. The layout was designed on a processor where a gather costs about one load per
//! lane; on others (microcode that makes gathers safe makes them slow) it costs several, and
//! there the loads step `rl` 1.4–1.75× as fast (BENCHMARKS.md). `Kernel::detect` times both
//! once per process (`gathers_are_faster`) and takes the faster; the bits are the same either
//! way.

pub mod layout;
pub mod simd;
pub mod step;

mod portable;
pub use portable::Portable;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
pub mod v1;
#[cfg(target_arch = "x86_64")]
pub use {avx2::Avx2, avx512::Avx512};

use crate::engine::batch::Row;
use crate::task::{ACTING_STATES, ACTIONS, PAIRS};
use simd::Simd;
use std::time::{Duration, Instant};

/// Lanes of the widest chunk (AVX-512): the fewest runs that fill one.
pub const LANES: usize = 16;

/// The kernels, best first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// AVX-512 (F, BW, DQ, VL): chunks of 16 lanes, compact rows read by a load per lane and a
    /// transpose.
    Avx512,
    /// The same, rows read by gathers.
    Avx512Gather,
    /// AVX2: chunks of 8 lanes, compact rows read by a load per lane and a transpose.
    Avx2,
    /// The same, rows of up to 4 slots read by gathers.
    Avx2Gather,
    /// Plain Rust: chunks of 8 lanes, compact rows.
    Portable,
    /// The previous AVX-512 kernel (rows of 8, row loads and transposes), for comparison.
    Avx512V1,
}

impl Kernel {
    pub const ALL: [Kernel; 6] = [
        Kernel::Avx512,
        Kernel::Avx512Gather,
        Kernel::Avx2,
        Kernel::Avx2Gather,
        Kernel::Portable,
        Kernel::Avx512V1,
    ];

    pub const fn name(self) -> &'static str {
        match self {
            Kernel::Avx512 => "avx512",
            Kernel::Avx512Gather => "avx512-gather",
            Kernel::Avx2 => "avx2",
            Kernel::Avx2Gather => "avx2-gather",
            Kernel::Portable => "portable",
            Kernel::Avx512V1 => "avx512-v1",
        }
    }

    pub fn is_available(self) -> bool {
        match self {
            Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 | Kernel::Avx2Gather => Avx2::<false>::detect().is_some(),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 | Kernel::Avx512Gather | Kernel::Avx512V1 => {
                Avx512::<false>::detect().is_some()
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The kernel to step with: the one `IRLAB_KERNEL` names (for comparisons), else the best
    /// this processor can run (never `avx512-v1`), reading rows the way that is faster here
    /// (`faster_rows`). The command line checks `IRLAB_KERNEL` first (`requested`), so a bad
    /// value never gets this far.
    pub fn detect() -> Kernel {
        Kernel::requested().ok().flatten().unwrap_or_else(|| {
            let widest = [Kernel::Avx512, Kernel::Avx2]
                .into_iter()
                .find(|k| k.is_available())
                .unwrap_or(Kernel::Portable);
            widest.faster_rows()
        })
    }

    /// This kernel, or its twin that reads rows by gathers if that is faster on this
    /// processor. Gathers cost from about one load per lane (the processor this kernel was
    /// designed on) to several times that (where microcode makes them slow), so it is
    /// measured, once per process (`gathers_are_faster`). Either way the results are the
    /// same bits.
    pub fn faster_rows(self) -> Kernel {
        #[cfg(target_arch = "x86_64")]
        {
            use std::sync::OnceLock;
            static AVX512: OnceLock<bool> = OnceLock::new();
            static AVX2: OnceLock<bool> = OnceLock::new();
            let (gathers_faster, twin, measure): (_, _, fn() -> bool) = match self {
                Kernel::Avx512 => (&AVX512, Kernel::Avx512Gather, || {
                    (Avx512::<true>::detect().zip(Avx512::<false>::detect()))
                        .is_some_and(|(g, l)| gathers_are_faster::<_, _, 16>(g, l))
                }),
                Kernel::Avx2 => (&AVX2, Kernel::Avx2Gather, || {
                    (Avx2::<true>::detect().zip(Avx2::<false>::detect()))
                        .is_some_and(|(g, l)| gathers_are_faster::<_, _, 8>(g, l))
                }),
                _ => return self,
            };
            if *gathers_faster.get_or_init(measure) {
                return twin;
            }
        }
        self
    }

    /// The kernel `IRLAB_KERNEL` names, checked; `None` when it is not set.
    pub fn requested() -> Result<Option<Kernel>, String> {
        let Some(wanted) = std::env::var_os("IRLAB_KERNEL") else {
            return Ok(None);
        };
        let wanted = wanted.to_string_lossy();
        let names = |kernels: Vec<Kernel>| {
            kernels
                .iter()
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let Some(kernel) = Kernel::ALL.into_iter().find(|k| k.name() == wanted) else {
            return Err(format!(
                "IRLAB_KERNEL={wanted}: no such kernel (allowed: {})",
                names(Kernel::ALL.to_vec())
            ));
        };
        if !kernel.is_available() {
            return Err(format!(
                "IRLAB_KERNEL={wanted}: this processor cannot run it (it can run: {})",
                names(Kernel::available())
            ));
        }
        Ok(Some(kernel))
    }

    /// Every kernel this processor can run.
    pub fn available() -> Vec<Kernel> {
        Kernel::ALL
            .into_iter()
            .filter(|k| k.is_available())
            .collect()
    }
}

/// Whether `gather` (a backend reading rows by gathers) reads rows faster than `load` (the same
/// backend reading them by loads): the best of 7 interleaved rounds of each, every round a
/// chain of 256 row reads of 4 and of 8 slots, each row picked by the row read before, as a
/// step's row is picked by the step before.
#[cfg(target_arch = "x86_64")]
fn gathers_are_faster<G: Simd<L>, R: Simd<L>, const L: usize>(gather: G, load: R) -> bool {
    let (mut by_gathers, mut by_loads) = (Duration::MAX, Duration::MAX);
    for _ in 0..7 {
        by_gathers = by_gathers.min(gather.time_row_reads());
        by_loads = by_loads.min(load.time_row_reads());
    }
    by_gathers < by_loads
}

/// The initial values of `L` runs' tables at once (the schedule's rule 1, one run per lane):
/// advances lane k's stream (`words[w][k]`) by its `PAIRS` draws and writes their
/// `initial_q` values, in draw order, to `out[k · PAIRS..(k + 1) · PAIRS]`. The lanes'
/// streams step side by side where one run's 360 draws would wait on each other.
/// One run's plain draws (`initial_q` of each) are the counterpart the tests compare with;
/// `Simd::draw_tables` compiles it.
#[inline(always)]
fn draw_tables<V: Simd<L>, const L: usize>(
    v: V,
    q_init_max: f32,
    words: &mut [[u64; L]; 4],
    out: &mut [f32],
) {
    assert!(out.len() >= L * PAIRS, "room for {L} tables");
    let first = v.load_u(&Row(std::array::from_fn(|k| (k * PAIRS) as u32)));
    let (unit, scale) = (v.splat_f(1.0 / (1u32 << 24) as f32), v.splat_f(q_init_max));
    let mut draws = [Row([0u32; L]); 2 * ACTIONS];
    for row in 0..ACTING_STATES {
        v.draw_block(words, &mut draws, ACTIONS);
        for a in 0..ACTIONS {
            // `unit_f32`: the draw's top 24 bits, the top 24 of its high half.
            let top = v.shr_u(v.load_u(&draws[2 * a]), 8);
            let value = v.mul_f(v.mul_f(v.i_to_f(top), unit), scale);
            let at = v.add_u(first, v.splat_u((row * ACTIONS + a) as u32));
            // SAFETY: lane k writes `k · PAIRS + row · ACTIONS + a < L · PAIRS ≤ out.len()`.
            unsafe { v.scatter_f(out.as_mut_ptr(), at, value) };
        }
    }
}

/// The time of the chains of row reads of `gathers_are_faster` with backend `v`
/// (`Simd::time_row_reads` compiles it with the backend's instructions).
#[inline(always)]
fn row_reads<V: Simd<L>, const L: usize>(v: V) -> Duration {
    const ROWS: u32 = 32;
    // A table of 8-float rows per lane whose floats' low bits name the next row, aligned as
    // the engine's tables are (`Chunk::q`).
    let mut table = vec![Row([0f32; 16]); L * ROWS as usize / 2];
    let mut x = 0x9e37_79b9u32;
    for cell in table.iter_mut().flat_map(|line| &mut line.0) {
        x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        *cell = f32::from_bits(0x3f80_0000 | (x >> 27));
    }
    let table = table.as_ptr().cast::<f32>();
    let lanes = Row(std::array::from_fn(|k| (k * ROWS as usize * 8) as u32));
    let base = v.load_u(&lanes);
    let start = Instant::now();
    let mut sum = v.splat_f(0.0);
    let mut rows = v.splat_u(0);
    for _ in 0..256 {
        // SAFETY: every lane's row starts at `lanes[k] + 8 · row`, row < ROWS: 8 floats of the
        // table, at a multiple of 8.
        let four = unsafe { v.gather_row::<4>(table, v.add_u(base, v.shl_u(rows, 3))) };
        rows = v.and_u(v.f_bits(four[3]), v.splat_u(ROWS - 1));
        // SAFETY: as above.
        let eight = unsafe { v.gather_row::<8>(table, v.add_u(base, v.shl_u(rows, 3))) };
        rows = v.and_u(v.f_bits(eight[7]), v.splat_u(ROWS - 1));
        sum = v.add_f(sum, v.add_f(four[0], eight[0]));
    }
    std::hint::black_box(sum);
    start.elapsed()
}

#[cfg(test)]
mod tests {
    use super::simd::Simd;
    use super::*;
    use crate::engine::batch::Row;

    /// Every operation of a backend against `Portable` on random lanes.
    fn agrees_with_portable<V: Simd<L>, const L: usize>(v: V) {
        let p = Portable;
        let mut rng = crate::rng::run_stream(11, L as u64);
        let mut draw = || crate::rng::draw(&mut rng);
        let u_of = |v: V, x: [u32; L]| v.load_u(&Row(x));
        let back_u = |v: V, x: V::U| {
            let mut r = Row([0u32; L]);
            v.store_u(&mut r, x);
            r.0
        };
        let back_f = |v: V, x: V::F| {
            let mut r = Row([0f32; L]);
            v.store_f(&mut r, x);
            r.0
        };
        // Layouts with rows of 3 and of 8 slots, for `state_facts`.
        let layouts = [crate::engine::Method::Aff, crate::engine::Method::Rl].map(|method| {
            let spec = crate::params::ExperimentSpec {
                method,
                ..Default::default()
            };
            let exp = spec.build(crate::affordances::Affordances::oracle(), None);
            layout::Layout::new(&crate::engine::Tables::new(&exp.unwrap()))
        });
        for trial in 0..2000 {
            // Small values make equalities and ties frequent.
            let small = trial % 2 == 0;
            let a: [u32; L] = std::array::from_fn(|_| {
                let x = draw() as u32;
                if small { x % 4 } else { x }
            });
            let b: [u32; L] = std::array::from_fn(|_| {
                let x = draw() as u32;
                if small { x % 4 } else { x }
            });
            let fa: [f32; L] = std::array::from_fn(|k| (a[k] % 5) as f32 * 0.5 - 1.0);
            let fb: [f32; L] = std::array::from_fn(|k| (b[k] % 5) as f32 * 0.5 - 1.0);
            let m = draw() as u32 & ((1u64 << L) - 1) as u32;
            let (va, vb) = (u_of(v, a), u_of(v, b));
            let (fva, fvb) = (v.load_f(&Row(fa)), v.load_f(&Row(fb)));
            let vm = v.m_from_bits(m);
            assert_eq!(back_u(v, v.add_u(va, vb)), p.add_u(a, b));
            assert_eq!(back_u(v, v.and_u(va, vb)), p.and_u(a, b));
            assert_eq!(back_u(v, v.or_u(va, vb)), p.or_u(a, b));
            assert_eq!(back_u(v, v.shr_u(va, 20)), p.shr_u(a, 20));
            assert_eq!(back_u(v, v.shl_u(va, 30)), p.shl_u(a, 30));
            let by = p.and_u(b, [31; L]);
            assert_eq!(back_u(v, v.shr_var_u(va, u_of(v, by))), p.shr_var_u(a, by));
            let picks: [u32; L] = std::array::from_fn(|k| {
                let byte = |b: u32| if b & 0x20 != 0 { 0x80 } else { b & 15 };
                (0..4).fold(0, |out, i| out | byte(b[k] >> (8 * i)) << (8 * i))
            });
            assert_eq!(
                back_u(v, v.shuffle_bytes_u(va, u_of(v, picks))),
                p.shuffle_bytes_u(a, picks)
            );
            // States as bytes of `Layout::next`, some with the stop flag.
            let states: [u32; L] = std::array::from_fn(|k| {
                (a[k] % layout::ROWS as u32) | (b[k] & layout::next::STOPS)
            });
            let table = layout::StateTable(std::array::from_fn(|i| {
                (i as u32).wrapping_mul(0x9e37_79b9)
            }));
            assert_eq!(
                back_u(v, v.table_u(&table, u_of(v, states))),
                p.table_u(&table, states)
            );
            for (layout, wide) in layouts.iter().flat_map(|l| [(l, false), (l, true)]) {
                let facts = v.state_facts(layout, u_of(v, states), wide);
                assert_eq!(
                    facts.map(|f| back_u(v, f)),
                    p.state_facts(layout, states, wide)
                );
            }
            assert_eq!(back_u(v, v.inc_where(va, vm)), p.inc_where(a, m));
            assert_eq!(back_u(v, v.keep_u(vm, va)), p.keep_u(m, a));
            let small_b = p.and_u(b, [15; L]);
            assert_eq!(
                back_u(v, v.mul_hi_u(va, u_of(v, small_b))),
                p.mul_hi_u(a, small_b)
            );
            let mask_b = p.and_u(b, [0x7fff_ffff; L]);
            assert_eq!(v.m_bits(v.test_u(va, u_of(v, mask_b))), p.test_u(a, mask_b));
            assert_eq!(
                v.m_bits(v.testn_u(va, u_of(v, mask_b))),
                p.testn_u(a, mask_b)
            );
            assert_eq!(v.m_bits(v.eq_u(va, vb)), p.eq_u(a, b));
            assert_eq!(v.m_bits(v.lt_u(va, vb)), p.lt_u(a, b));
            assert_eq!(v.m_bits(v.le_u_where(vm, va, vb)), p.le_u_where(m, a, b));
            assert_eq!(back_u(v, v.select_u(vm, va, vb)), p.select_u(m, a, b));
            assert_eq!(back_f(v, v.add_f(fva, fvb)), p.add_f(fa, fb));
            assert_eq!(back_f(v, v.sub_f(fva, fvb)), p.sub_f(fa, fb));
            assert_eq!(back_f(v, v.mul_f(fva, fvb)), p.mul_f(fa, fb));
            let quotient_v = back_f(v, v.div_f(fva, fvb)).map(f32::to_bits);
            assert_eq!(quotient_v, p.div_f(fa, fb).map(f32::to_bits));
            assert_eq!(back_u(v, v.f_bits(fva)), p.f_bits(fa));
            assert_eq!(back_f(v, v.f_from_bits(v.f_bits(fva))), fa);
            let whole = p.sub_f(fa, [0.5; L]).map(|x| (x * 64.0).round());
            assert_eq!(back_u(v, v.f_to_i(v.load_f(&Row(whole)))), p.f_to_i(whole));
            let low = p.shr_u(a, 8);
            assert_eq!(back_f(v, v.i_to_f(u_of(v, low))), p.i_to_f(low));
            // Signed, and rounded beyond 2^24 as `as f32` rounds.
            assert_eq!(
                back_f(v, v.i_to_f(u_of(v, a))).map(f32::to_bits),
                p.i_to_f(a).map(f32::to_bits)
            );
            assert_eq!(v.m_bits(v.gt_f(fva, fvb)), p.gt_f(fa, fb));
            let prod_v = back_f(v, v.mul_f_where(vm, fva, fvb));
            let prod_p = p.mul_f_where(m, fa, fb);
            assert_eq!(prod_v.map(f32::to_bits), prod_p.map(f32::to_bits));
            assert_eq!(back_f(v, v.select_f(vm, fva, fvb)), p.select_f(m, fa, fb));
            let table = [0.5, -1.0, 2.0, 3.5, -0.25, 7.0, 8.0, -9.0];
            let idx = p.and_u(a, [0b0111; L]);
            assert_eq!(
                back_f(v, v.lookup_f(v.lookup_table(table), u_of(v, idx))),
                p.lookup_f(p.lookup_table(table), idx)
            );
            assert_eq!(v.m_bits(v.m_and(vm, v.m_from_bits(!m ^ 5))), m & (!m ^ 5));
            assert_eq!(
                v.m_bits(v.m_or(vm, v.m_from_bits(3))),
                (m | 3) & ((1 << L) - 1)
            );
            assert_eq!(v.m_bits(v.m_andnot(vm, v.m_from_bits(0b1010))), !m & 0b1010);

            // Memory: gathers, the row gather, scatter, compress.
            let table: Vec<u32> = (0..256).map(|_| draw() as u32).collect();
            let idx = p.and_u(a, [255; L]);
            // SAFETY: indices below 256.
            unsafe {
                assert_eq!(
                    back_u(v, v.gather_u(table.as_ptr(), u_of(v, idx))),
                    p.gather_u(table.as_ptr(), idx)
                );
            }
            let floats: Vec<Row<f32, 16>> = (0..32)
                .map(|_| Row(std::array::from_fn(|_| (draw() % 9) as f32 - 4.0)))
                .collect();
            let base = floats.as_ptr().cast::<f32>();
            macro_rules! row_gather {
                ($s:literal) => {
                    // Rows of 8 start at multiples of 8 floats, as in the engine's tables.
                    let rows = p.and_u(a, [(512 - 8) & if $s > 4 { !7 } else { !3 }; L]);
                    // SAFETY: rows start below 504, at multiples of 4: 8 floats readable.
                    unsafe {
                        let got = v.gather_row::<$s>(base, u_of(v, rows));
                        let want = p.gather_row::<$s>(base, rows);
                        for j in 0..$s {
                            assert_eq!(back_f(v, got[j]), want[j], "slot {j} of {}", $s);
                        }
                    }
                };
            }
            row_gather!(3);
            row_gather!(4);
            row_gather!(8);
            // The facts and rows of flagged bytes, read together, with tables laid out as the
            // engine's: lane k's from k · ROWS · stride, a stop's row the initial state's.
            for layout in &layouts {
                let stride = layout.stride;
                let tables: Vec<Row<f32, 16>> = (0..L * layout::ROWS * stride / 16)
                    .map(|_| Row(std::array::from_fn(|_| (draw() % 9) as f32 - 4.0)))
                    .collect();
                let q = tables.as_ptr().cast::<f32>();
                let row: [u32; L] = std::array::from_fn(|k| {
                    let stops = states[k] & layout::next::STOPS != 0;
                    if stops { 0 } else { states[k] * stride as u32 }
                });
                let table_start: [u32; L] =
                    std::array::from_fn(|k| (k * layout::ROWS * stride) as u32);
                macro_rules! facts_and_row {
                    ($s:literal) => {
                        // SAFETY: every row lies in its lane's table, as the engine's do.
                        unsafe {
                            let (facts, got) = v.facts_and_row::<$s>(
                                layout,
                                u_of(v, states),
                                u_of(v, row),
                                u_of(v, table_start),
                                q,
                            );
                            let (want_facts, want) =
                                p.facts_and_row::<$s>(layout, states, row, table_start, q);
                            assert_eq!(facts.map(|f| back_u(v, f)), want_facts);
                            for j in 0..$s {
                                assert_eq!(back_f(v, got[j]), want[j], "slot {j} of {}", $s);
                            }
                        }
                    };
                }
                if stride == 8 {
                    facts_and_row!(8);
                } else {
                    facts_and_row!(3);
                    facts_and_row!(4);
                }
            }
            let mut out_v = vec![0f32; 512];
            let mut out_p = vec![0f32; 512];
            let distinct: [u32; L] = std::array::from_fn(|k| (k as u32 * 31 + a[0] % 7) % 512);
            // SAFETY: indices below 512.
            unsafe {
                v.scatter_f(out_v.as_mut_ptr(), u_of(v, distinct), fva);
                p.scatter_f(out_p.as_mut_ptr(), distinct, fa);
            }
            assert_eq!(out_v, out_p);
            let mut words_v = vec![0u32; 512];
            let mut words_p = vec![0u32; 512];
            // SAFETY: indices below 512.
            unsafe {
                v.scatter_u(words_v.as_mut_ptr(), u_of(v, distinct), va);
                p.scatter_u(words_p.as_mut_ptr(), distinct, a);
            }
            assert_eq!(words_v, words_p);
            let (mut cv, mut cp) = ([0u32; 16], [0u32; 16]);
            // SAFETY: 16 ≥ L values writable.
            unsafe {
                let nv = v.compress_store(vm, va, cv.as_mut_ptr());
                let np = p.compress_store(m, a, cp.as_mut_ptr());
                assert_eq!(nv, np);
                assert_eq!(cv[..nv], cp[..np]);
            }
        }
        // Draws: the same halves as the generator, block and advance alike.
        let mut words = [[0u64; L]; 4];
        for k in 0..L {
            let state = crate::rng::run_stream_words(3, k as u64);
            for (w, word) in words.iter_mut().enumerate() {
                word[k] = state[w];
            }
        }
        let mut generators: Vec<_> = (0..L as u64)
            .map(|run| crate::rng::run_stream(3, run))
            .collect();
        let mut out = vec![Row([0u32; L]); 2 * 40];
        v.draw_block(&mut words, &mut out, 40);
        for d in 0..40 {
            for (k, g) in generators.iter_mut().enumerate() {
                let x = crate::rng::draw(g);
                assert_eq!(out[2 * d].0[k], (x >> 32) as u32);
                assert_eq!(out[2 * d + 1].0[k], x as u32);
            }
        }
        v.advance(&mut words, 7);
        for g in &mut generators {
            for _ in 0..7 {
                crate::rng::draw(g);
            }
        }
        v.draw_block(&mut words, &mut out, 1);
        for (k, g) in generators.iter_mut().enumerate() {
            assert_eq!(out[0].0[k], (crate::rng::draw(g) >> 32) as u32);
        }
        // First tables: each lane's values and stream as one run's plain draws leave them.
        let mut tables = vec![0f32; L * PAIRS];
        v.draw_tables(0.37, &mut words, &mut tables);
        for (k, g) in generators.iter_mut().enumerate() {
            for (d, &value) in tables[k * PAIRS..(k + 1) * PAIRS].iter().enumerate() {
                let expected = crate::engine::initial_q(crate::rng::draw(g), 0.37);
                assert_eq!(value.to_bits(), expected.to_bits(), "lane {k} draw {d}");
            }
            let next: [u64; 4] = std::array::from_fn(|w| words[w][k]);
            assert_eq!(crate::rng::xoshiro_next(&mut { next }), crate::rng::draw(g));
        }
    }

    #[test]
    fn every_backend_operation_agrees_with_plain_rust() {
        agrees_with_portable::<Portable, 8>(Portable);
        #[cfg(target_arch = "x86_64")]
        {
            if let Some(v) = Avx2::<true>::detect() {
                agrees_with_portable::<Avx2<true>, 8>(v);
            }
            if let Some(v) = Avx2::<false>::detect() {
                agrees_with_portable::<Avx2<false>, 8>(v);
            }
            if let Some(v) = Avx512::<true>::detect() {
                agrees_with_portable::<Avx512<true>, 16>(v);
            }
            if let Some(v) = Avx512::<false>::detect() {
                agrees_with_portable::<Avx512<false>, 16>(v);
            }
        }
    }

    #[test]
    fn a_kernel_reads_rows_the_same_way_all_process_long() {
        for (kernel, twin) in [
            (Kernel::Avx512, Kernel::Avx512Gather),
            (Kernel::Avx2, Kernel::Avx2Gather),
        ] {
            if kernel.is_available() {
                let chosen = kernel.faster_rows();
                assert!(
                    chosen == kernel || chosen == twin,
                    "{kernel:?} became {chosen:?}"
                );
                assert_eq!(kernel.faster_rows(), chosen);
            }
        }
        assert_eq!(Kernel::Portable.faster_rows(), Kernel::Portable);
        assert_eq!(Kernel::Avx512V1.faster_rows(), Kernel::Avx512V1);
    }

    #[test]
    fn avx512_v1_is_never_picked_by_itself() {
        if std::env::var_os("IRLAB_KERNEL").is_none() {
            assert_ne!(Kernel::detect(), Kernel::Avx512V1);
        }
    }
}
