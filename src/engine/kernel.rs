//! The vector parts of the batch engine, per processor.
//!
//! Two shapes of kernel step the slots of a chunk (`LANES` environments):
//! - **per environment** (`Avx2`, `Portable`): one slot after another; the greedy choice is a
//!   vector max and compare over the 8 Q-values of the slot's row (one 256-bit vector), and
//!   the chunk's random streams advance together;
//! - **across environments** (`Avx512`): the whole chunk in 512-bit registers, one lane per
//!   environment — the transition is gathered, the per-state tables are permuted out of
//!   registers, the next state's Q rows are loaded one per lane and transposed, the greedy
//!   choice is a tree of lane-wise compares over the 8 actions, the update is scattered back.
//!
//! Both give exactly the bits of the scalar reference: the same integer decisions on the same
//! draws, the same f32 operations in the same order. The batch engine stores −∞ for actions
//! that are not afforded, so no kernel needs the affordance mask to take an argmax.

use super::batch::{Chunk, QRow};
use super::{Q_ROWS, Tables};
use crate::rng::xoshiro_next;
use crate::task::ACTIONS;

/// Environments in a chunk.
pub const LANES: usize = 16;

/// What a per-environment kernel provides to the batch engine.
pub trait KernelOps {
    /// The greedy action of `row`, whose actions not afforded hold −∞ (the lowest code among
    /// equal maxima; 0 for a row of zeros), as `engine::greedy` over the afforded actions.
    ///
    /// # Safety
    /// The processor must have the kernel's instructions.
    unsafe fn greedy(row: &QRow, mask: u8) -> u8;

    /// Advances the `LANES` xoshiro256++ streams of a chunk (`words[w][lane]`) by one draw
    /// each, into `out`.
    ///
    /// # Safety
    /// The processor must have the kernel's instructions.
    unsafe fn draw_chunk(words: &mut [[u64; LANES]; 4], out: &mut [u64; LANES]);
}

/// The kernels, best first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// AVX-512 (F, BW, DQ, VL): a chunk of 16 environments at once, across lanes.
    Avx512,
    /// AVX2: one environment after another, its Q row as one vector.
    Avx2,
    /// Plain Rust.
    Portable,
}

impl Kernel {
    pub const ALL: [Kernel; 3] = [Kernel::Avx512, Kernel::Avx2, Kernel::Portable];

    pub const fn name(self) -> &'static str {
        match self {
            Kernel::Avx512 => "avx512",
            Kernel::Avx2 => "avx2",
            Kernel::Portable => "portable",
        }
    }

    pub fn is_available(self) -> bool {
        match self {
            Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512dq")
                    && std::arch::is_x86_feature_detected!("avx512vl")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The kernel to step with: the one `IRLAB_KERNEL` names (for comparisons), else the best
    /// this processor can run. The command line checks `IRLAB_KERNEL` first (`requested`), so
    /// a bad value never gets this far.
    pub fn detect() -> Kernel {
        Kernel::requested().ok().flatten().unwrap_or_else(|| {
            Kernel::ALL
                .into_iter()
                .find(|k| k.is_available())
                .unwrap_or(Kernel::Portable)
        })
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

/// Plain Rust: the reference greedy choice, and one stream after another.
pub struct Portable;

impl KernelOps for Portable {
    #[inline(always)]
    unsafe fn greedy(row: &QRow, mask: u8) -> u8 {
        super::greedy(&row.0, mask)
    }

    #[inline(always)]
    unsafe fn draw_chunk(words: &mut [[u64; LANES]; 4], out: &mut [u64; LANES]) {
        for (k, x) in out.iter_mut().enumerate() {
            let mut s = std::array::from_fn(|w| words[w][k]);
            *x = xoshiro_next(&mut s);
            for (w, value) in s.into_iter().enumerate() {
                words[w][k] = value;
            }
        }
    }
}

/// The tables of `Tables` widened to 32-bit entries for gathers, indexed by the pair
/// `state * 8 + action` where the step starts, and the per-state ones that the kernel keeps in
/// registers (`Q_ROWS` entries).
#[derive(Debug, Clone)]
pub struct WideTables {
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
    pub fn new(t: &Tables) -> WideTables {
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

#[cfg(target_arch = "x86_64")]
pub use x86::{Avx2, Avx512};

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Chunk, KernelOps, LANES, Q_ROWS, QRow, Tables, WideTables};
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

    #[inline(always)]
    unsafe fn rotl_256<const L: i32, const R: i32>(v: __m256i) -> __m256i {
        // SAFETY: register-only AVX2 instructions; callers run only where AVX2 exists.
        unsafe { _mm256_or_si256(_mm256_slli_epi64::<L>(v), _mm256_srli_epi64::<R>(v)) }
    }

    pub struct Avx2;

    impl KernelOps for Avx2 {
        #[inline(always)]
        unsafe fn greedy(row: &QRow, _mask: u8) -> u8 {
            // SAFETY: a `QRow` is 8 f32 aligned to 32 bytes, one aligned 256-bit load; the
            // caller guarantees AVX2 (the trait's contract).
            unsafe {
                let q = _mm256_load_ps(row.0.as_ptr());
                let hits = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_EQ_OQ>(q, max_all(q))) as u32;
                hits.trailing_zeros() as u8
            }
        }

        #[inline(always)]
        unsafe fn draw_chunk(words: &mut [[u64; LANES]; 4], out: &mut [u64; LANES]) {
            for quarter in (0..LANES).step_by(4) {
                let [p0, p1, p2, p3] = words.each_mut().map(|w| w[quarter..].as_mut_ptr());
                // SAFETY: each pointer reaches 4 words of its lane array.
                unsafe {
                    let mut s0 = _mm256_loadu_si256(p0.cast());
                    let mut s1 = _mm256_loadu_si256(p1.cast());
                    let mut s2 = _mm256_loadu_si256(p2.cast());
                    let mut s3 = _mm256_loadu_si256(p3.cast());
                    let result = _mm256_add_epi64(rotl_256::<23, 41>(_mm256_add_epi64(s0, s3)), s0);
                    let t = _mm256_slli_epi64::<17>(s1);
                    s2 = _mm256_xor_si256(s2, s0);
                    s3 = _mm256_xor_si256(s3, s1);
                    s1 = _mm256_xor_si256(s1, s2);
                    s0 = _mm256_xor_si256(s0, s3);
                    s2 = _mm256_xor_si256(s2, t);
                    s3 = rotl_256::<45, 19>(s3);
                    _mm256_storeu_si256(p0.cast(), s0);
                    _mm256_storeu_si256(p1.cast(), s1);
                    _mm256_storeu_si256(p2.cast(), s2);
                    _mm256_storeu_si256(p3.cast(), s3);
                    _mm256_storeu_si256(out[quarter..].as_mut_ptr().cast(), result);
                }
            }
        }
    }

    /// The whole chunk in 512-bit registers.
    pub struct Avx512;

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

    impl Avx512 {
        /// Steps every lane of the chunk once (idle ones too, to no effect) and returns the
        /// lanes whose episode ended; `chunk.x` holds each lane's draw of this step.
        ///
        /// # Safety
        /// The processor must have AVX-512 F, BW, DQ and VL; every state in the chunk's pairs
        /// must have a Q row (as `Tables::new` guarantees for the states it produces).
        #[inline(always)]
        pub unsafe fn step_chunk<const IRL: bool>(
            t: &Tables,
            w: &WideTables,
            chunk: &mut Chunk,
        ) -> u16 {
            // SAFETY: the caller guarantees AVX-512 and that every pair's state has a Q row;
            // loads and stores stay within the chunk's arrays (16 lanes each), gathers index
            // the 48-row tables with states below `Q_ROWS`, and each lane's row lies within
            // its own table.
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
                    let thr_lo =
                        _mm512_i32gather_epi64::<8>(_mm512_castsi512_si256(episode), feedback);
                    let thr_hi = _mm512_i32gather_epi64::<8>(
                        _mm512_extracti64x4_epi64::<1>(episode),
                        feedback,
                    );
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
                    super::super::Update::Sarsa => chosen[0],
                    super::super::Update::QLearning => best[0],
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
                        _mm512_cmpeq_epi32_mask(
                            next,
                            _mm512_set1_epi32(crate::task::FAILED as i32),
                        ),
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
                let truncated =
                    _mm512_cmpeq_epi32_mask(steps, _mm512_set1_epi32(t.max_steps as i32));
                let idle = _mm_loadu_si128(chunk.idle.as_ptr().cast());
                let idle = _mm_test_epi8_mask(idle, idle);
                (stop | truncated) & !idle
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn greedy_of(kernel: Kernel, row: &QRow, mask: u8) -> Option<u8> {
        // SAFETY: only available kernels are asked.
        unsafe {
            match kernel {
                Kernel::Portable => Some(Portable::greedy(row, mask)),
                #[cfg(target_arch = "x86_64")]
                Kernel::Avx2 => Some(Avx2::greedy(row, mask)),
                _ => None,
            }
        }
    }

    #[test]
    fn per_environment_kernels_agree_with_the_reference_greedy() {
        let mut rng = crate::rng::run_stream(5, 5);
        for trial in 0..20_000u32 {
            let mask = match trial % 3 {
                0 => 0xff,
                1 => (trial % 256) as u8,
                _ => 0,
            };
            // Coarse values make ties frequent; actions not afforded hold −∞, and a row
            // without any afforded action is all zeros, as the batch engine keeps them.
            let row = QRow(std::array::from_fn(|a| {
                if mask == 0 {
                    0.0
                } else if mask >> a & 1 == 0 {
                    f32::NEG_INFINITY
                } else {
                    (crate::rng::draw(&mut rng) % 4) as f32 * 0.25
                }
            }));
            let expected = crate::engine::greedy(&row.0, mask);
            for kernel in Kernel::available() {
                if let Some(got) = greedy_of(kernel, &row, mask) {
                    assert_eq!(got, expected, "{kernel:?} on {row:?} mask {mask:08b}");
                }
            }
        }
    }

    #[test]
    fn chunk_draws_advance_the_streams_as_the_generator_does() {
        type Draw = fn(&mut [[u64; LANES]; 4], &mut [u64; LANES]);
        let draws: Vec<Draw> = {
            // SAFETY: the portable kernel needs no special instructions.
            let mut v: Vec<Draw> = vec![|w, o| unsafe { Portable::draw_chunk(w, o) }];
            #[cfg(target_arch = "x86_64")]
            if Kernel::Avx2.is_available() {
                // SAFETY: only pushed where AVX2 is available.
                v.push(|w, o| unsafe { Avx2::draw_chunk(w, o) });
            }
            v
        };
        for draw in draws {
            let mut generators: Vec<_> = (0..LANES as u64)
                .map(|run| crate::rng::run_stream(3, run))
                .collect();
            let mut words = [[0u64; LANES]; 4];
            for (lane, g) in generators.iter().enumerate() {
                let bytes = g.state();
                for (w, word) in words.iter_mut().enumerate() {
                    word[lane] = u64::from_le_bytes(bytes[8 * w..8 * w + 8].try_into().unwrap());
                }
            }
            for _ in 0..100 {
                let mut out = [0; LANES];
                draw(&mut words, &mut out);
                for (k, x) in out.iter().enumerate() {
                    assert_eq!(*x, crate::rng::draw(&mut generators[k]));
                }
            }
        }
    }
}
