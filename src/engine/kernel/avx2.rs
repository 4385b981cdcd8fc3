//! The AVX2 backend: 8 lanes in 256-bit registers, masks as vectors of all-ones lanes. Rows of 8
//! are read with a load per lane and a transpose; rows of up to 4 the same way, or with 4 × 64-bit
//! gathers split into slots by shuffles (`GATHER`: which is faster depends on the processor). The
//! entered states' facts are read by loads too, with the rows: each lane's byte of
//! `Layout::next`, taken out of the vector once, addresses both. AVX2 has neither scatter nor
//! compress, so updates are stored lane by lane and records compressed through a permute table.

use super::layout::{Layout, ROWS, StateTable, TABLE, next};
use super::simd::Simd;
use super::step;
use crate::engine::batch::{Chunk, Row};
use std::arch::x86_64::*;

/// AVX2 (with POPCNT, BMI1, BMI2): a value proves the processor has them. `GATHER`: rows of
/// up to 4 slots are read by gathers, else by loads and a transpose.
#[derive(Debug, Clone, Copy)]
pub struct Avx2<const GATHER: bool>(());

impl<const GATHER: bool> Avx2<GATHER> {
    pub fn detect() -> Option<Avx2<GATHER>> {
        let has = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("popcnt")
            && std::arch::is_x86_feature_detected!("bmi1")
            && std::arch::is_x86_feature_detected!("bmi2");
        has.then_some(Avx2(()))
    }
}

const L: usize = 8;

/// For each 8-bit mask, the lanes it selects in order (then zeros): the permute that compresses.
static COMPRESS: [[u32; L]; 256] = {
    let mut table = [[0u32; L]; 256];
    let mut m = 0;
    while m < 256 {
        let (mut k, mut n) = (0, 0);
        while k < L {
            if m >> k & 1 == 1 {
                table[m][n] = k as u32;
                n += 1;
            }
            k += 1;
        }
        m += 1;
    }
    table
};

#[inline(always)]
fn sign() -> __m256i {
    // SAFETY: `Avx2` exists only where the instructions do (as in every function below).
    unsafe { _mm256_set1_epi32(i32::MIN) }
}

#[inline(always)]
fn rotl<const K: i32, const R: i32>(x: __m256i) -> __m256i {
    // SAFETY: see `sign`.
    unsafe { _mm256_or_si256(_mm256_slli_epi64::<K>(x), _mm256_srli_epi64::<R>(x)) }
}

/// One xoshiro256++ draw of 4 streams held in registers.
#[inline(always)]
fn xoshiro4(s: &mut [__m256i; 4]) -> __m256i {
    // SAFETY: see `sign`.
    unsafe {
        let result = _mm256_add_epi64(rotl::<23, 41>(_mm256_add_epi64(s[0], s[3])), s[0]);
        let t = _mm256_slli_epi64::<17>(s[1]);
        s[2] = _mm256_xor_si256(s[2], s[0]);
        s[3] = _mm256_xor_si256(s[3], s[1]);
        s[1] = _mm256_xor_si256(s[1], s[2]);
        s[0] = _mm256_xor_si256(s[0], s[3]);
        s[2] = _mm256_xor_si256(s[2], t);
        s[3] = rotl::<45, 19>(s[3]);
        result
    }
}

/// The streams of lanes 0–3 and 4–7, word by word, in registers.
#[inline(always)]
fn load_streams(words: &[[u64; L]; 4]) -> [[__m256i; 4]; 2] {
    // (Loops, not closures: a closure would not be compiled with the instructions.)
    // SAFETY: see `sign`; each word array holds 8 lanes.
    unsafe {
        let mut s = [[_mm256_setzero_si256(); 4]; 2];
        for (h, half) in s.iter_mut().enumerate() {
            for (w, v) in half.iter_mut().enumerate() {
                *v = _mm256_loadu_si256(words[w][4 * h..].as_ptr().cast());
            }
        }
        s
    }
}

#[inline(always)]
fn store_streams(words: &mut [[u64; L]; 4], s: [[__m256i; 4]; 2]) {
    for (h, half) in s.into_iter().enumerate() {
        for (w, v) in half.into_iter().enumerate() {
            // SAFETY: see `sign`; each word array holds 8 lanes.
            unsafe { _mm256_storeu_si256(words[w][4 * h..].as_mut_ptr().cast(), v) };
        }
    }
}

/// The high 32 bits of the 8 64-bit lanes of `a` (lanes 0–3) and `b` (4–7), in lane order.
#[inline(always)]
fn high_halves(a: __m256i, b: __m256i) -> __m256i {
    // SAFETY: see `sign`.
    unsafe {
        in_order(_mm256_shuffle_ps::<0xdd>(
            _mm256_castsi256_ps(a),
            _mm256_castsi256_ps(b),
        ))
    }
}

/// The low 32 bits of the 8 64-bit lanes of `a` (lanes 0–3) and `b` (4–7), in lane order.
#[inline(always)]
fn low_halves(a: __m256i, b: __m256i) -> __m256i {
    // SAFETY: see `sign`.
    unsafe {
        in_order(_mm256_shuffle_ps::<0x88>(
            _mm256_castsi256_ps(a),
            _mm256_castsi256_ps(b),
        ))
    }
}

/// A shuffle of two vectors of 4 64-bit lanes keeps lanes 0, 1, 4, 5, 2, 3, 6, 7: back in order.
#[inline(always)]
fn in_order(v: __m256) -> __m256i {
    // SAFETY: see `sign`.
    unsafe {
        _mm256_permutevar8x32_epi32(
            _mm256_castps_si256(v),
            _mm256_setr_epi32(0, 1, 4, 5, 2, 3, 6, 7),
        )
    }
}

/// The lanes of `idx`, in general registers.
#[inline(always)]
fn lanes(idx: __m256i) -> [u32; L] {
    let mut at = [0u32; L];
    // SAFETY: see `sign`.
    unsafe { _mm256_storeu_si256(at.as_mut_ptr().cast(), idx) };
    at
}

/// Slots 0–7 of the 8 rows of 8 floats at `rows[k]`, a vector per slot: a load per lane and an
/// 8 × 8 transpose.
///
/// # Safety
/// Every row must be readable. Rows that start 32-byte aligned are read fastest; the loads do
/// not require it, so a misplaced row costs time, never a fault.
#[inline(always)]
unsafe fn rows8(rows: [*const f32; L]) -> [__m256; 8] {
    // (Loops, not closures: a closure would not be compiled with the instructions.)
    // SAFETY: see `sign`; the caller guarantees the rows.
    unsafe {
        let mut r = [_mm256_setzero_ps(); 8];
        for (r, &row) in r.iter_mut().zip(&rows) {
            *r = _mm256_loadu_ps(row);
        }
        transpose8(r)
    }
}

/// Slots 0–3 of the 8 rows of 4 floats at `rows[k]`: a load per pair of lanes, and an unpack
/// and a shuffle per slot.
///
/// # Safety
/// Every row of 4 must be readable.
#[inline(always)]
unsafe fn rows4(rows: [*const f32; L]) -> [__m256; 4] {
    // SAFETY: see `sign`; the caller guarantees the rows.
    unsafe {
        let mut r = [_mm256_setzero_ps(); 4];
        for (k, r) in r.iter_mut().enumerate() {
            *r = _mm256_loadu2_m128(rows[k + 4], rows[k]);
        }
        let t = [
            _mm256_unpacklo_ps(r[0], r[1]),
            _mm256_unpackhi_ps(r[0], r[1]),
            _mm256_unpacklo_ps(r[2], r[3]),
            _mm256_unpackhi_ps(r[2], r[3]),
        ];
        [
            _mm256_shuffle_ps::<0x44>(t[0], t[2]),
            _mm256_shuffle_ps::<0xee>(t[0], t[2]),
            _mm256_shuffle_ps::<0x44>(t[1], t[3]),
            _mm256_shuffle_ps::<0xee>(t[1], t[3]),
        ]
    }
}

/// The first `S` slots of `rows4` or `rows8`.
///
/// # Safety
/// As theirs: every row of 4 (`S ≤ 4`) or 8 must be readable.
#[inline(always)]
unsafe fn loaded_rows<const S: usize>(rows: [*const f32; L]) -> [__m256; S] {
    // SAFETY: see `sign`; the caller guarantees the rows.
    unsafe {
        let mut out = [_mm256_setzero_ps(); S];
        if S > 4 {
            out.copy_from_slice(&rows8(rows)[..S]);
        } else {
            out.copy_from_slice(&rows4(rows)[..S]);
        }
        out
    }
}

/// `props`, `next[0]` and, where `wide`, `next[1]` of the states `states[k]` (below `TABLE`):
/// a 16-byte load of each lane's `Layout::facts` record and a 4 × 8 transpose, instead of two
/// or three gathers of 8, which cost about 11 cycles of throughput each on Zen 3, where a step
/// of 8 lanes takes 100–150 (BENCHMARKS.md).
#[inline(always)]
fn facts(layout: &Layout, states: [u32; L], wide: bool) -> [__m256i; 3] {
    // SAFETY: see `sign`; every state is below the table's 64 records.
    unsafe {
        let record = |k: usize| {
            layout.facts.0[states[k] as usize]
                .as_ptr()
                .cast::<__m128i>()
        };
        // A loop, not a closure: see `rows8`.
        let mut r = [_mm256_setzero_si256(); 4];
        for (k, r) in r.iter_mut().enumerate() {
            *r = _mm256_loadu2_m128i(record(k + 4), record(k));
        }
        // Lanes k and k + 4 of r[k]: records k and k + 4.
        let low = [
            _mm256_unpacklo_epi32(r[0], r[1]),
            _mm256_unpacklo_epi32(r[2], r[3]),
        ];
        let mut next = _mm256_setzero_si256();
        if wide {
            next = _mm256_unpacklo_epi64(
                _mm256_unpackhi_epi32(r[0], r[1]),
                _mm256_unpackhi_epi32(r[2], r[3]),
            );
        }
        [
            _mm256_unpacklo_epi64(low[0], low[1]),
            _mm256_unpackhi_epi64(low[0], low[1]),
            next,
        ]
    }
}

/// Rows r[k] (lane k's 8 slots) into slots (slot j of the 8 lanes), by the usual three rounds
/// of unpacks, shuffles and 128-bit permutes.
#[inline(always)]
fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    // SAFETY: see `sign`.
    unsafe {
        let t: [__m256; 8] = [
            _mm256_unpacklo_ps(r[0], r[1]),
            _mm256_unpackhi_ps(r[0], r[1]),
            _mm256_unpacklo_ps(r[2], r[3]),
            _mm256_unpackhi_ps(r[2], r[3]),
            _mm256_unpacklo_ps(r[4], r[5]),
            _mm256_unpackhi_ps(r[4], r[5]),
            _mm256_unpacklo_ps(r[6], r[7]),
            _mm256_unpackhi_ps(r[6], r[7]),
        ];
        let u: [__m256; 8] = [
            _mm256_shuffle_ps::<0x44>(t[0], t[2]),
            _mm256_shuffle_ps::<0xee>(t[0], t[2]),
            _mm256_shuffle_ps::<0x44>(t[1], t[3]),
            _mm256_shuffle_ps::<0xee>(t[1], t[3]),
            _mm256_shuffle_ps::<0x44>(t[4], t[6]),
            _mm256_shuffle_ps::<0xee>(t[4], t[6]),
            _mm256_shuffle_ps::<0x44>(t[5], t[7]),
            _mm256_shuffle_ps::<0xee>(t[5], t[7]),
        ];
        [
            _mm256_permute2f128_ps::<0x20>(u[0], u[4]),
            _mm256_permute2f128_ps::<0x20>(u[1], u[5]),
            _mm256_permute2f128_ps::<0x20>(u[2], u[6]),
            _mm256_permute2f128_ps::<0x20>(u[3], u[7]),
            _mm256_permute2f128_ps::<0x31>(u[0], u[4]),
            _mm256_permute2f128_ps::<0x31>(u[1], u[5]),
            _mm256_permute2f128_ps::<0x31>(u[2], u[6]),
            _mm256_permute2f128_ps::<0x31>(u[3], u[7]),
        ]
    }
}

impl<const GATHER: bool> Simd<L> for Avx2<GATHER> {
    type U = __m256i;
    type F = __m256;
    type M = __m256i;
    const REGISTERS: usize = 16;

    #[inline(always)]
    fn splat_u(self, v: u32) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_set1_epi32(v as i32) }
    }
    #[inline(always)]
    fn splat_f(self, v: f32) -> __m256 {
        // SAFETY: see `sign`.
        unsafe { _mm256_set1_ps(v) }
    }
    #[inline(always)]
    fn lane_ids(self) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7) }
    }
    #[inline(always)]
    fn load_u(self, a: &Row<u32, L>) -> __m256i {
        // SAFETY: see `sign`; 8 values.
        unsafe { _mm256_loadu_si256(a.0.as_ptr().cast()) }
    }
    #[inline(always)]
    fn store_u(self, a: &mut Row<u32, L>, v: __m256i) {
        // SAFETY: see `sign`; 8 values.
        unsafe { _mm256_storeu_si256(a.0.as_mut_ptr().cast(), v) }
    }
    #[inline(always)]
    fn load_f(self, a: &Row<f32, L>) -> __m256 {
        // SAFETY: see `sign`; 8 values.
        unsafe { _mm256_loadu_ps(a.0.as_ptr()) }
    }
    #[inline(always)]
    fn store_f(self, a: &mut Row<f32, L>, v: __m256) {
        // SAFETY: see `sign`; 8 values.
        unsafe { _mm256_storeu_ps(a.0.as_mut_ptr(), v) }
    }

    #[inline(always)]
    fn add_u(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_add_epi32(a, b) }
    }
    #[inline(always)]
    fn and_u(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_and_si256(a, b) }
    }
    #[inline(always)]
    fn or_u(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_or_si256(a, b) }
    }
    #[inline(always)]
    fn shr_u(self, a: __m256i, n: u32) -> __m256i {
        // SAFETY: see `sign`. A constant count becomes an immediate shift.
        unsafe { _mm256_srl_epi32(a, _mm_cvtsi32_si128(n as i32)) }
    }
    #[inline(always)]
    fn inc_where(self, a: __m256i, m: __m256i) -> __m256i {
        // SAFETY: see `sign`. A true lane is −1.
        unsafe { _mm256_sub_epi32(a, m) }
    }
    #[inline(always)]
    fn keep_u(self, m: __m256i, a: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_and_si256(m, a) }
    }
    #[inline(always)]
    fn shl_u(self, a: __m256i, n: u32) -> __m256i {
        // SAFETY: see `sign`. A constant count becomes an immediate shift.
        unsafe { _mm256_sll_epi32(a, _mm_cvtsi32_si128(n as i32)) }
    }
    #[inline(always)]
    fn shr_var_u(self, a: __m256i, n: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_srlv_epi32(a, n) }
    }
    #[inline(always)]
    fn shuffle_bytes_u(self, a: __m256i, idx: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_shuffle_epi8(a, idx) }
    }
    #[inline(always)]
    fn mul_hi_u(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe {
            let even = _mm256_mul_epu32(a, b);
            let odd = _mm256_mul_epu32(_mm256_srli_epi64::<32>(a), _mm256_srli_epi64::<32>(b));
            _mm256_blend_epi32::<0xaa>(_mm256_srli_epi64::<32>(even), odd)
        }
    }

    #[inline(always)]
    fn test_u(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`. `b` has no bit 31, so a nonzero `a & b` is positive.
        unsafe { _mm256_cmpgt_epi32(_mm256_and_si256(a, b), _mm256_setzero_si256()) }
    }
    #[inline(always)]
    fn testn_u(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_cmpeq_epi32(_mm256_and_si256(a, b), _mm256_setzero_si256()) }
    }
    #[inline(always)]
    fn eq_u(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_cmpeq_epi32(a, b) }
    }
    #[inline(always)]
    fn lt_u(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`. Unsigned order is signed order with the top bit flipped.
        unsafe { _mm256_cmpgt_epi32(_mm256_xor_si256(b, sign()), _mm256_xor_si256(a, sign())) }
    }
    #[inline(always)]
    fn le_u_where(self, m: __m256i, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe {
            let gt = _mm256_cmpgt_epi32(_mm256_xor_si256(a, sign()), _mm256_xor_si256(b, sign()));
            _mm256_andnot_si256(gt, m)
        }
    }
    #[inline(always)]
    fn select_u(self, m: __m256i, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_blendv_epi8(a, b, m) }
    }

    #[inline(always)]
    fn add_f(self, a: __m256, b: __m256) -> __m256 {
        // SAFETY: see `sign`.
        unsafe { _mm256_add_ps(a, b) }
    }
    #[inline(always)]
    fn sub_f(self, a: __m256, b: __m256) -> __m256 {
        // SAFETY: see `sign`.
        unsafe { _mm256_sub_ps(a, b) }
    }
    #[inline(always)]
    fn mul_f(self, a: __m256, b: __m256) -> __m256 {
        // SAFETY: see `sign`.
        unsafe { _mm256_mul_ps(a, b) }
    }
    #[inline(always)]
    fn div_f(self, a: __m256, b: __m256) -> __m256 {
        // SAFETY: see `sign`.
        unsafe { _mm256_div_ps(a, b) }
    }
    #[inline(always)]
    fn f_from_bits(self, a: __m256i) -> __m256 {
        // SAFETY: see `sign`.
        unsafe { _mm256_castsi256_ps(a) }
    }
    #[inline(always)]
    fn f_bits(self, a: __m256) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_castps_si256(a) }
    }
    #[inline(always)]
    fn f_to_i(self, a: __m256) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_cvttps_epi32(a) }
    }
    #[inline(always)]
    fn i_to_f(self, a: __m256i) -> __m256 {
        // SAFETY: see `sign`.
        unsafe { _mm256_cvtepi32_ps(a) }
    }
    #[inline(always)]
    fn mul_f_where(self, m: __m256i, a: __m256, b: __m256) -> __m256 {
        // SAFETY: see `sign`.
        unsafe { _mm256_and_ps(_mm256_mul_ps(a, b), _mm256_castsi256_ps(m)) }
    }
    #[inline(always)]
    fn gt_f(self, a: __m256, b: __m256) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GT_OQ>(a, b)) }
    }
    #[inline(always)]
    fn select_f(self, m: __m256i, a: __m256, b: __m256) -> __m256 {
        // SAFETY: see `sign`.
        unsafe { _mm256_blendv_ps(a, b, _mm256_castsi256_ps(m)) }
    }
    #[inline(always)]
    fn lookup_f(self, table: __m256, idx: __m256i) -> __m256 {
        // SAFETY: see `sign`. The permute reads bits 0–2.
        unsafe { _mm256_permutevar8x32_ps(table, idx) }
    }
    #[inline(always)]
    fn lookup_table(self, t: [f32; 8]) -> __m256 {
        // SAFETY: see `sign`.
        unsafe { _mm256_loadu_ps(t.as_ptr()) }
    }

    #[inline(always)]
    fn m_and(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_and_si256(a, b) }
    }
    #[inline(always)]
    fn m_or(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_or_si256(a, b) }
    }
    #[inline(always)]
    fn m_andnot(self, a: __m256i, b: __m256i) -> __m256i {
        // SAFETY: see `sign`.
        unsafe { _mm256_andnot_si256(a, b) }
    }
    #[inline(always)]
    fn m_bits(self, m: __m256i) -> u32 {
        // SAFETY: see `sign`.
        unsafe { _mm256_movemask_ps(_mm256_castsi256_ps(m)) as u32 }
    }
    #[inline(always)]
    fn m_from_bits(self, bits: u32) -> __m256i {
        // SAFETY: see `sign`.
        unsafe {
            let lanes = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
            _mm256_cmpeq_epi32(
                _mm256_and_si256(_mm256_set1_epi32(bits as i32), lanes),
                lanes,
            )
        }
    }

    #[inline(always)]
    fn table_u(self, table: &StateTable, idx: __m256i) -> __m256i {
        // SAFETY: see `sign`; indices masked below the table's 64 entries. (48 entries would
        // take six registers and as many permutes here: a gather of 8 is cheaper.)
        unsafe {
            let idx = _mm256_and_si256(idx, _mm256_set1_epi32(TABLE as i32 - 1));
            _mm256_i32gather_epi32::<4>(table.0.as_ptr().cast(), idx)
        }
    }
    #[inline(always)]
    fn state_facts(self, layout: &Layout, idx: __m256i, wide: bool) -> [__m256i; 3] {
        // SAFETY: see `sign`.
        let idx = unsafe { _mm256_and_si256(idx, _mm256_set1_epi32(TABLE as i32 - 1)) };
        facts(layout, lanes(idx), wide)
    }
    #[inline(always)]
    unsafe fn facts_and_row<const S: usize>(
        self,
        layout: &Layout,
        next: __m256i,
        row: __m256i,
        base: __m256i,
        q: *const f32,
    ) -> ([__m256i; 3], [__m256; S]) {
        if GATHER && S <= 4 {
            // SAFETY: the caller's guarantee.
            let row = unsafe { self.gather_row::<S>(q, self.add_u(row, base)) };
            return (self.state_facts(layout, next, false), row);
        }
        // The lanes' bytes taken out once for both reads; each lane's row from its byte, as
        // the caller computes `row`, and its table start k · ROWS · stride as `base` has it.
        let (stride, shift) = if S > 4 { (8, 3) } else { (4, 2) };
        let bytes = lanes(next);
        let mut states = [0u32; L];
        let mut rows = [q; L];
        for k in 0..L {
            states[k] = bytes[k] & next::STATE;
            let start = if bytes[k] & next::STOPS != 0 {
                0
            } else {
                states[k] << shift
            };
            // SAFETY: the caller guarantees the row (`row` and `base` as computed here).
            rows[k] = unsafe { q.add(k * ROWS * stride + start as usize) };
        }
        // SAFETY: as above.
        (facts(layout, states, S > 4), unsafe {
            loaded_rows::<S>(rows)
        })
    }
    #[inline(always)]
    unsafe fn gather_u(self, base: *const u32, idx: __m256i) -> __m256i {
        // SAFETY: see `sign`; the caller guarantees the indices.
        unsafe { _mm256_i32gather_epi32::<4>(base.cast(), idx) }
    }

    #[inline(always)]
    unsafe fn gather_row<const S: usize>(self, base: *const f32, idx: __m256i) -> [__m256; S] {
        if S > 4 || !GATHER {
            // Rows of 8 are one 256-bit load each (aligned in the engine's tables: rows of 8
            // start at multiples of 8 floats of a 64-byte aligned table): 8 loads and an 8 × 8
            // transpose cost less here than 8 gathers of 4. Rows of 4 read by loads too,
            // unless `GATHER`.
            let at = lanes(idx);
            // SAFETY: the caller guarantees every row.
            return unsafe { loaded_rows::<S>(std::array::from_fn(|k| base.add(at[k] as usize))) };
        }
        // SAFETY: see `sign`; the caller guarantees the indices. Slot pairs j, j + 1 are one
        // 64-bit element; gathering lanes 0, 1, 4, 5 and 2, 3, 6, 7 lets one shuffle per slot
        // put the lanes in order.
        unsafe {
            let order = _mm256_permutevar8x32_epi32(idx, _mm256_setr_epi32(0, 1, 4, 5, 2, 3, 6, 7));
            let first = _mm256_castsi256_si128(order);
            let second = _mm256_extracti128_si256::<1>(order);
            let mut out = [_mm256_setzero_ps(); S];
            for pair in 0..S.div_ceil(2) {
                let at = base.add(2 * pair);
                let a = _mm256_castsi256_ps(_mm256_i32gather_epi64::<4>(at.cast(), first));
                let b = _mm256_castsi256_ps(_mm256_i32gather_epi64::<4>(at.cast(), second));
                out[2 * pair] = _mm256_shuffle_ps::<0x88>(a, b);
                if 2 * pair + 1 < S {
                    out[2 * pair + 1] = _mm256_shuffle_ps::<0xdd>(a, b);
                }
            }
            out
        }
    }

    #[inline(always)]
    unsafe fn scatter_u(self, base: *mut u32, idx: __m256i, v: __m256i) {
        let mut at = [0u32; L];
        let mut values = [0u32; L];
        // SAFETY: see `sign`; the caller guarantees the indices.
        unsafe {
            _mm256_storeu_si256(at.as_mut_ptr().cast(), idx);
            _mm256_storeu_si256(values.as_mut_ptr().cast(), v);
            for k in 0..L {
                *base.add(at[k] as usize) = values[k];
            }
        }
    }

    #[inline(always)]
    unsafe fn scatter_f(self, base: *mut f32, idx: __m256i, v: __m256) {
        let mut at = [0u32; L];
        let mut values = [0f32; L];
        // SAFETY: see `sign`; the caller guarantees the indices.
        unsafe {
            _mm256_storeu_si256(at.as_mut_ptr().cast(), idx);
            _mm256_storeu_ps(values.as_mut_ptr(), v);
            for k in 0..L {
                *base.add(at[k] as usize) = values[k];
            }
        }
    }

    #[inline(always)]
    unsafe fn compress_store(self, m: __m256i, v: __m256i, out: *mut u32) -> usize {
        let bits = self.m_bits(m) as usize;
        // SAFETY: see `sign`; the caller guarantees 8 writable values.
        unsafe {
            let order = _mm256_loadu_si256(COMPRESS[bits].as_ptr().cast());
            _mm256_storeu_si256(out.cast(), _mm256_permutevar8x32_epi32(v, order));
        }
        bits.count_ones() as usize
    }

    #[inline(always)]
    fn draw_block(self, words: &mut [[u64; L]; 4], out: &mut [Row<u32, L>], draws: usize) {
        let mut s = load_streams(words);
        for pair in out[..2 * draws].chunks_exact_mut(2) {
            let lo = xoshiro4(&mut s[0]);
            let hi = xoshiro4(&mut s[1]);
            self.store_u(&mut pair[0], high_halves(lo, hi));
            self.store_u(&mut pair[1], low_halves(lo, hi));
        }
        store_streams(words, s);
    }

    #[inline(always)]
    fn advance(self, words: &mut [[u64; L]; 4], draws: usize) {
        let mut s = load_streams(words);
        for _ in 0..draws {
            xoshiro4(&mut s[0]);
            xoshiro4(&mut s[1]);
        }
        store_streams(words, s);
    }

    fn draw_tables(self, q_init_max: f32, words: &mut [[u64; L]; 4], out: &mut [f32]) {
        #[target_feature(enable = "avx2,popcnt,bmi1,bmi2")]
        unsafe fn draw<const GATHER: bool>(
            v: Avx2<GATHER>,
            q_init_max: f32,
            words: &mut [[u64; L]; 4],
            out: &mut [f32],
        ) {
            super::draw_tables(v, q_init_max, words, out)
        }
        // SAFETY: a value of `Avx2` exists only where the processor has its instructions.
        unsafe { draw(self, q_init_max, words, out) }
    }

    fn time_row_reads(self) -> std::time::Duration {
        #[target_feature(enable = "avx2,popcnt,bmi1,bmi2")]
        unsafe fn time<const GATHER: bool>(v: Avx2<GATHER>) -> std::time::Duration {
            super::row_reads(v)
        }
        // SAFETY: a value of `Avx2` exists only where the processor has its instructions.
        unsafe { time(self) }
    }

    fn block<const N: usize, const S: usize, const ADVICE: bool>(
        self,
        layout: &Layout,
        chunks: [&mut Chunk<L>; N],
    ) -> bool {
        // SAFETY: a value of `Avx2` exists only where the processor has its instructions.
        unsafe { block::<GATHER, N, S, ADVICE>(self, layout, chunks) }
    }
}

#[target_feature(enable = "avx2,popcnt,bmi1,bmi2")]
unsafe fn block<const GATHER: bool, const N: usize, const S: usize, const ADVICE: bool>(
    v: Avx2<GATHER>,
    layout: &Layout,
    chunks: [&mut Chunk<L>; N],
) -> bool {
    // Advised blocks of the paper's teacher with ε-greedy are compiled apart from the others
    // (`step::shape::PLAIN`): their vectors overflow the 16 registers, and with the checks of
    // every other rule gone they spill less. Other shapes compiled apart were no faster on
    // AVX2, or slower (`rl`), so they share the general block (BENCHMARKS.md).
    use step::shape;
    if ADVICE && shape::of(layout) == shape::PLAIN {
        step::run_block::<Avx2<GATHER>, L, N, S, ADVICE, { shape::PLAIN }>(v, layout, chunks)
    } else {
        step::run_block::<Avx2<GATHER>, L, N, S, ADVICE, { shape::ANY }>(v, layout, chunks)
    }
}
