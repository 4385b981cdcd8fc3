//! The AVX-512 backend: 16 lanes in 512-bit registers, masks in mask registers. Rows are read
//! either with 8 × 64-bit gathers (two slots per element) split into slots by permutes, or with
//! one load per lane and a transpose (`GATHER`: which one is faster depends on the processor);
//! updates are scattered, records compressed; the random streams advance 8 per register in
//! 64-bit lanes.

use super::layout::{Layout, StateTable};
use super::simd::Simd;
use super::step;
use crate::engine::batch::{Chunk, Row};
use std::arch::x86_64::*;

/// AVX-512 F, BW, DQ, VL (with AVX2, POPCNT, BMI1, BMI2): a value proves the processor has
/// them. `GATHER`: rows are read by gathers, else by loads and a transpose.
#[derive(Debug, Clone, Copy)]
pub struct Avx512<const GATHER: bool>(());

impl<const GATHER: bool> Avx512<GATHER> {
    pub fn detect() -> Option<Avx512<GATHER>> {
        let has = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512dq")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("popcnt")
            && std::arch::is_x86_feature_detected!("bmi1")
            && std::arch::is_x86_feature_detected!("bmi2");
        has.then_some(Avx512(()))
    }
}

const L: usize = super::LANES;

/// The lanes' indices of the even and odd 32-bit halves of two vectors of 64-bit lanes.
#[inline(always)]
fn halves() -> (__m512i, __m512i) {
    // SAFETY: `Avx512` exists only where the instructions do (as in every function below).
    unsafe {
        (
            _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30),
            _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31),
        )
    }
}

/// One xoshiro256++ draw of 8 streams held in registers.
#[inline(always)]
fn xoshiro8(s: &mut [__m512i; 4]) -> __m512i {
    // SAFETY: see `halves`.
    unsafe {
        let result = _mm512_add_epi64(_mm512_rol_epi64::<23>(_mm512_add_epi64(s[0], s[3])), s[0]);
        let t = _mm512_slli_epi64::<17>(s[1]);
        // The reference's six xors as three-way xors (0x96).
        let s1 = _mm512_ternarylogic_epi64::<0x96>(s[1], s[2], s[0]);
        let s0 = _mm512_ternarylogic_epi64::<0x96>(s[0], s[3], s[1]);
        let s2 = _mm512_ternarylogic_epi64::<0x96>(s[2], s[0], t);
        let s3 = _mm512_rol_epi64::<45>(_mm512_xor_si512(s[3], s[1]));
        *s = [s0, s1, s2, s3];
        result
    }
}

/// The streams of lanes 0–7 and 8–15, word by word, in registers.
#[inline(always)]
fn load_streams(words: &[[u64; L]; 4]) -> [[__m512i; 4]; 2] {
    // (Loops, not closures: a closure would not be compiled with the instructions.)
    // SAFETY: see `halves`; each word array holds 16 lanes.
    unsafe {
        let mut s = [[_mm512_setzero_si512(); 4]; 2];
        for (h, half) in s.iter_mut().enumerate() {
            for (w, v) in half.iter_mut().enumerate() {
                *v = _mm512_loadu_si512(words[w][8 * h..].as_ptr().cast());
            }
        }
        s
    }
}

#[inline(always)]
fn store_streams(words: &mut [[u64; L]; 4], s: [[__m512i; 4]; 2]) {
    for (h, half) in s.into_iter().enumerate() {
        for (w, v) in half.into_iter().enumerate() {
            // SAFETY: see `halves`; each word array holds 16 lanes.
            unsafe { _mm512_storeu_si512(words[w][8 * h..].as_mut_ptr().cast(), v) };
        }
    }
}

/// `Simd::gather_row` by gathers: slot pairs j, j + 1 as one 64-bit element (rows start at
/// even floats of an 8-byte aligned table), split into slots by permutes.
///
/// # Safety
/// As `Simd::gather_row`, and the processor has AVX-512 F.
#[inline(always)]
unsafe fn gather_pairs<const S: usize>(base: *const f32, idx: __m512i) -> [__m512; S] {
    // SAFETY: the caller's guarantee.
    unsafe {
        // Pairs of slots as 64-bit elements, an odd last slot with the padding after it:
        // where gathers are fast (the processor the layout was designed on), a gather costs
        // about the same whatever its width or mask, and two 64-bit gathers of 8 beat one
        // 32-bit gather of 16.
        let mut out = [_mm512_setzero_ps(); S];
        let (even, odd) = halves();
        let lo = _mm512_castsi512_si256(idx);
        let hi = _mm512_extracti64x4_epi64::<1>(idx);
        for pair in 0..S.div_ceil(2) {
            let at = base.add(2 * pair);
            let a = _mm512_castsi512_ps(_mm512_i32gather_epi64::<4>(lo, at.cast()));
            let b = _mm512_castsi512_ps(_mm512_i32gather_epi64::<4>(hi, at.cast()));
            out[2 * pair] = _mm512_permutex2var_ps(a, even, b);
            if 2 * pair + 1 < S {
                out[2 * pair + 1] = _mm512_permutex2var_ps(a, odd, b);
            }
        }
        out
    }
}

/// `Simd::gather_row` by loads: each lane's row of 4 or 8 floats in a quarter or a half of a
/// register, then the usual rounds of unpacks and shuffles (and, for rows of 8, a permute of
/// 128-bit blocks) to slot vectors.
///
/// # Safety
/// As `Simd::gather_row`, and the processor has AVX-512 F and DQ.
#[inline(always)]
unsafe fn load_rows<const S: usize>(base: *const f32, idx: __m512i) -> [__m512; S] {
    // SAFETY: the caller's guarantee: each lane's row of S slots rounded up to 4 or 8.
    unsafe {
        let mut at = [0u32; L];
        _mm512_storeu_si512(at.as_mut_ptr().cast(), idx);
        let row = |k: usize| base.add(at[k] as usize);
        let mut out = [_mm512_setzero_ps(); S];
        if S > 4 {
            // Lane k's row in the low half, lane k + 8's in the high half.
            // Loops, not closures: a closure would not have the caller's target features, and
            // its intrinsics would be calls.
            let mut r = [_mm512_setzero_ps(); 8];
            for (k, r) in r.iter_mut().enumerate() {
                let low = _mm512_castps256_ps512(_mm256_loadu_ps(row(k)));
                *r = _mm512_insertf32x8::<1>(low, _mm256_loadu_ps(row(k + 8)));
            }
            let t: [__m512; 8] = [
                _mm512_unpacklo_ps(r[0], r[1]),
                _mm512_unpackhi_ps(r[0], r[1]),
                _mm512_unpacklo_ps(r[2], r[3]),
                _mm512_unpackhi_ps(r[2], r[3]),
                _mm512_unpacklo_ps(r[4], r[5]),
                _mm512_unpackhi_ps(r[4], r[5]),
                _mm512_unpacklo_ps(r[6], r[7]),
                _mm512_unpackhi_ps(r[6], r[7]),
            ];
            let u: [__m512; 8] = [
                _mm512_shuffle_ps::<0x44>(t[0], t[2]),
                _mm512_shuffle_ps::<0xee>(t[0], t[2]),
                _mm512_shuffle_ps::<0x44>(t[1], t[3]),
                _mm512_shuffle_ps::<0xee>(t[1], t[3]),
                _mm512_shuffle_ps::<0x44>(t[4], t[6]),
                _mm512_shuffle_ps::<0xee>(t[4], t[6]),
                _mm512_shuffle_ps::<0x44>(t[5], t[7]),
                _mm512_shuffle_ps::<0xee>(t[5], t[7]),
            ];
            let low = _mm512_setr_epi32(0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27);
            let high =
                _mm512_setr_epi32(4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31);
            for j in 0..S.min(8) {
                let which = if j < 4 { low } else { high };
                out[j] = _mm512_permutex2var_ps(u[j % 4], which, u[j % 4 + 4]);
            }
        } else {
            // Lanes k, k + 4, k + 8, k + 12 in the four quarters of r[k].
            let mut r = [_mm512_setzero_ps(); 4];
            for (k, r) in r.iter_mut().enumerate() {
                let a = _mm512_castps128_ps512(_mm_loadu_ps(row(k)));
                let a = _mm512_insertf32x4::<1>(a, _mm_loadu_ps(row(k + 4)));
                let a = _mm512_insertf32x4::<2>(a, _mm_loadu_ps(row(k + 8)));
                *r = _mm512_insertf32x4::<3>(a, _mm_loadu_ps(row(k + 12)));
            }
            let t = [
                _mm512_unpacklo_ps(r[0], r[1]),
                _mm512_unpackhi_ps(r[0], r[1]),
                _mm512_unpacklo_ps(r[2], r[3]),
                _mm512_unpackhi_ps(r[2], r[3]),
            ];
            let slots = [
                _mm512_shuffle_ps::<0x44>(t[0], t[2]),
                _mm512_shuffle_ps::<0xee>(t[0], t[2]),
                _mm512_shuffle_ps::<0x44>(t[1], t[3]),
                _mm512_shuffle_ps::<0xee>(t[1], t[3]),
            ];
            out.copy_from_slice(&slots[..S]);
        }
        out
    }
}

impl<const GATHER: bool> Simd<L> for Avx512<GATHER> {
    type U = __m512i;
    type F = __m512;
    type M = __mmask16;
    const REGISTERS: usize = 32;

    #[inline(always)]
    fn splat_u(self, v: u32) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_set1_epi32(v as i32) }
    }
    #[inline(always)]
    fn splat_f(self, v: f32) -> __m512 {
        // SAFETY: see `halves`.
        unsafe { _mm512_set1_ps(v) }
    }
    #[inline(always)]
    fn lane_ids(self) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15) }
    }
    #[inline(always)]
    fn load_u(self, a: &Row<u32, L>) -> __m512i {
        // SAFETY: see `halves`; 16 values.
        unsafe { _mm512_loadu_si512(a.0.as_ptr().cast()) }
    }
    #[inline(always)]
    fn store_u(self, a: &mut Row<u32, L>, v: __m512i) {
        // SAFETY: see `halves`; 16 values.
        unsafe { _mm512_storeu_si512(a.0.as_mut_ptr().cast(), v) }
    }
    #[inline(always)]
    fn load_f(self, a: &Row<f32, L>) -> __m512 {
        // SAFETY: see `halves`; 16 values.
        unsafe { _mm512_loadu_ps(a.0.as_ptr()) }
    }
    #[inline(always)]
    fn store_f(self, a: &mut Row<f32, L>, v: __m512) {
        // SAFETY: see `halves`; 16 values.
        unsafe { _mm512_storeu_ps(a.0.as_mut_ptr(), v) }
    }

    #[inline(always)]
    fn add_u(self, a: __m512i, b: __m512i) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_add_epi32(a, b) }
    }
    #[inline(always)]
    fn and_u(self, a: __m512i, b: __m512i) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_and_si512(a, b) }
    }
    #[inline(always)]
    fn or_u(self, a: __m512i, b: __m512i) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_or_si512(a, b) }
    }
    #[inline(always)]
    fn shr_u(self, a: __m512i, n: u32) -> __m512i {
        // SAFETY: see `halves`. A constant count becomes an immediate shift.
        unsafe { _mm512_srl_epi32(a, _mm_cvtsi32_si128(n as i32)) }
    }
    #[inline(always)]
    fn inc_where(self, a: __m512i, m: __mmask16) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_mask_add_epi32(a, m, a, _mm512_set1_epi32(1)) }
    }
    #[inline(always)]
    fn keep_u(self, m: __mmask16, a: __m512i) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_maskz_mov_epi32(m, a) }
    }
    #[inline(always)]
    fn shl_u(self, a: __m512i, n: u32) -> __m512i {
        // SAFETY: see `halves`. A constant count becomes an immediate shift.
        unsafe { _mm512_sll_epi32(a, _mm_cvtsi32_si128(n as i32)) }
    }
    #[inline(always)]
    fn shr_var_u(self, a: __m512i, n: __m512i) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_srlv_epi32(a, n) }
    }
    #[inline(always)]
    fn shuffle_bytes_u(self, a: __m512i, idx: __m512i) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_shuffle_epi8(a, idx) }
    }
    #[inline(always)]
    fn mul_hi_u(self, a: __m512i, b: __m512i) -> __m512i {
        // SAFETY: see `halves`. Even lanes from one 32 × 32 → 64-bit multiply, odd ones from
        // another on the high halves.
        unsafe {
            let even = _mm512_mul_epu32(a, b);
            let odd = _mm512_mul_epu32(_mm512_srli_epi64::<32>(a), _mm512_srli_epi64::<32>(b));
            _mm512_mask_blend_epi32(0xaaaa, _mm512_srli_epi64::<32>(even), odd)
        }
    }

    #[inline(always)]
    fn test_u(self, a: __m512i, b: __m512i) -> __mmask16 {
        // SAFETY: see `halves`.
        unsafe { _mm512_test_epi32_mask(a, b) }
    }
    #[inline(always)]
    fn testn_u(self, a: __m512i, b: __m512i) -> __mmask16 {
        // SAFETY: see `halves`.
        unsafe { _mm512_testn_epi32_mask(a, b) }
    }
    #[inline(always)]
    fn eq_u(self, a: __m512i, b: __m512i) -> __mmask16 {
        // SAFETY: see `halves`.
        unsafe { _mm512_cmpeq_epi32_mask(a, b) }
    }
    #[inline(always)]
    fn lt_u(self, a: __m512i, b: __m512i) -> __mmask16 {
        // SAFETY: see `halves`.
        unsafe { _mm512_cmplt_epu32_mask(a, b) }
    }
    #[inline(always)]
    fn le_u_where(self, m: __mmask16, a: __m512i, b: __m512i) -> __mmask16 {
        // SAFETY: see `halves`.
        unsafe { _mm512_mask_cmple_epu32_mask(m, a, b) }
    }
    #[inline(always)]
    fn select_u(self, m: __mmask16, a: __m512i, b: __m512i) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_mask_blend_epi32(m, a, b) }
    }

    #[inline(always)]
    fn add_f(self, a: __m512, b: __m512) -> __m512 {
        // SAFETY: see `halves`.
        unsafe { _mm512_add_ps(a, b) }
    }
    #[inline(always)]
    fn sub_f(self, a: __m512, b: __m512) -> __m512 {
        // SAFETY: see `halves`.
        unsafe { _mm512_sub_ps(a, b) }
    }
    #[inline(always)]
    fn mul_f(self, a: __m512, b: __m512) -> __m512 {
        // SAFETY: see `halves`.
        unsafe { _mm512_mul_ps(a, b) }
    }
    #[inline(always)]
    fn div_f(self, a: __m512, b: __m512) -> __m512 {
        // SAFETY: see `halves`.
        unsafe { _mm512_div_ps(a, b) }
    }
    #[inline(always)]
    fn f_from_bits(self, a: __m512i) -> __m512 {
        // SAFETY: see `halves`.
        unsafe { _mm512_castsi512_ps(a) }
    }
    #[inline(always)]
    fn f_bits(self, a: __m512) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_castps_si512(a) }
    }
    #[inline(always)]
    fn f_to_i(self, a: __m512) -> __m512i {
        // SAFETY: see `halves`.
        unsafe { _mm512_cvttps_epi32(a) }
    }
    #[inline(always)]
    fn i_to_f(self, a: __m512i) -> __m512 {
        // SAFETY: see `halves`.
        unsafe { _mm512_cvtepi32_ps(a) }
    }
    #[inline(always)]
    fn mul_f_where(self, m: __mmask16, a: __m512, b: __m512) -> __m512 {
        // SAFETY: see `halves`.
        unsafe { _mm512_maskz_mul_ps(m, a, b) }
    }
    #[inline(always)]
    fn gt_f(self, a: __m512, b: __m512) -> __mmask16 {
        // SAFETY: see `halves`.
        unsafe { _mm512_cmp_ps_mask::<_CMP_GT_OQ>(a, b) }
    }
    #[inline(always)]
    fn select_f(self, m: __mmask16, a: __m512, b: __m512) -> __m512 {
        // SAFETY: see `halves`.
        unsafe { _mm512_mask_blend_ps(m, a, b) }
    }
    #[inline(always)]
    fn lookup_f(self, table: __m512, idx: __m512i) -> __m512 {
        // SAFETY: see `halves`. The permute reads bits 0–3; the table repeats after 8.
        unsafe { _mm512_permutexvar_ps(idx, table) }
    }
    #[inline(always)]
    fn lookup_table(self, t: [f32; 8]) -> __m512 {
        // SAFETY: see `halves`.
        unsafe {
            _mm512_setr_ps(
                t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7], t[0], t[1], t[2], t[3], t[4], t[5],
                t[6], t[7],
            )
        }
    }

    #[inline(always)]
    fn m_and(self, a: __mmask16, b: __mmask16) -> __mmask16 {
        a & b
    }
    #[inline(always)]
    fn m_or(self, a: __mmask16, b: __mmask16) -> __mmask16 {
        a | b
    }
    #[inline(always)]
    fn m_andnot(self, a: __mmask16, b: __mmask16) -> __mmask16 {
        !a & b
    }
    #[inline(always)]
    fn m_bits(self, m: __mmask16) -> u32 {
        m as u32
    }
    #[inline(always)]
    fn m_from_bits(self, bits: u32) -> __mmask16 {
        bits as __mmask16
    }

    #[inline(always)]
    fn table_u(self, table: &StateTable, idx: __m512i) -> __m512i {
        // SAFETY: see `halves`; the table has 64 entries. Entries 0–31 by one two-register
        // permute (index bits 0–4), 32–47 by a one-register permute where bit 5 is set: 48
        // entries in two permutes and a test, no memory access per lane.
        unsafe {
            let t = table.0.as_ptr();
            let low = _mm512_permutex2var_epi32(
                _mm512_loadu_si512(t.cast()),
                idx,
                _mm512_loadu_si512(t.add(16).cast()),
            );
            let high = _mm512_test_epi32_mask(idx, _mm512_set1_epi32(32));
            _mm512_mask_permutexvar_epi32(low, high, idx, _mm512_loadu_si512(t.add(32).cast()))
        }
    }
    #[inline(always)]
    unsafe fn gather_u(self, base: *const u32, idx: __m512i) -> __m512i {
        // SAFETY: see `halves`; the caller guarantees the indices.
        unsafe { _mm512_i32gather_epi32::<4>(idx, base.cast()) }
    }

    #[inline(always)]
    unsafe fn gather_row<const S: usize>(self, base: *const f32, idx: __m512i) -> [__m512; S] {
        if GATHER {
            // SAFETY: the caller's guarantee.
            unsafe { gather_pairs(base, idx) }
        } else {
            // SAFETY: the caller's guarantee.
            unsafe { load_rows(base, idx) }
        }
    }

    #[inline(always)]
    unsafe fn scatter_f(self, base: *mut f32, idx: __m512i, v: __m512) {
        // SAFETY: see `halves`; the caller guarantees the indices.
        unsafe { _mm512_i32scatter_ps::<4>(base.cast(), idx, v) }
    }

    #[inline(always)]
    unsafe fn scatter_u(self, base: *mut u32, idx: __m512i, v: __m512i) {
        // SAFETY: see `halves`; the caller guarantees the indices.
        unsafe { _mm512_i32scatter_epi32::<4>(base.cast(), idx, v) }
    }

    #[inline(always)]
    unsafe fn compress_store(self, m: __mmask16, v: __m512i, out: *mut u32) -> usize {
        // SAFETY: see `halves`; the caller guarantees 16 writable values. The register form
        // and a full store: the memory form of the compress is microcoded.
        unsafe { _mm512_storeu_si512(out.cast(), _mm512_maskz_compress_epi32(m, v)) };
        m.count_ones() as usize
    }

    #[inline(always)]
    fn draw_block(self, words: &mut [[u64; L]; 4], out: &mut [Row<u32, L>], draws: usize) {
        let (even, odd) = halves();
        let mut s = load_streams(words);
        for pair in out[..2 * draws].chunks_exact_mut(2) {
            let lo = xoshiro8(&mut s[0]);
            let hi = xoshiro8(&mut s[1]);
            // SAFETY: see `halves`.
            unsafe {
                self.store_u(&mut pair[0], _mm512_permutex2var_epi32(lo, odd, hi));
                self.store_u(&mut pair[1], _mm512_permutex2var_epi32(lo, even, hi));
            }
        }
        store_streams(words, s);
    }

    #[inline(always)]
    fn advance(self, words: &mut [[u64; L]; 4], draws: usize) {
        let mut s = load_streams(words);
        for _ in 0..draws {
            xoshiro8(&mut s[0]);
            xoshiro8(&mut s[1]);
        }
        store_streams(words, s);
    }

    fn draw_tables(self, q_init_max: f32, words: &mut [[u64; L]; 4], out: &mut [f32]) {
        #[target_feature(enable = "avx2,avx512f,avx512bw,avx512dq,avx512vl,popcnt,bmi1,bmi2")]
        unsafe fn draw<const GATHER: bool>(
            v: Avx512<GATHER>,
            q_init_max: f32,
            words: &mut [[u64; L]; 4],
            out: &mut [f32],
        ) {
            super::draw_tables(v, q_init_max, words, out)
        }
        // SAFETY: a value of `Avx512` exists only where the processor has its instructions.
        unsafe { draw(self, q_init_max, words, out) }
    }

    fn time_row_reads(self) -> std::time::Duration {
        #[target_feature(enable = "avx2,avx512f,avx512bw,avx512dq,avx512vl,popcnt,bmi1,bmi2")]
        unsafe fn time<const GATHER: bool>(v: Avx512<GATHER>) -> std::time::Duration {
            super::row_reads(v)
        }
        // SAFETY: a value of `Avx512` exists only where the processor has its instructions.
        unsafe { time(self) }
    }

    fn block<const N: usize, const S: usize, const ADVICE: bool>(
        self,
        layout: &Layout,
        chunks: [&mut Chunk<L>; N],
    ) -> bool {
        // SAFETY: a value of `Avx512` exists only where the processor has its instructions.
        unsafe { block::<GATHER, N, S, ADVICE>(self, layout, chunks) }
    }
}

#[target_feature(enable = "avx2,avx512f,avx512bw,avx512dq,avx512vl,popcnt,bmi1,bmi2")]
unsafe fn block<const GATHER: bool, const N: usize, const S: usize, const ADVICE: bool>(
    v: Avx512<GATHER>,
    layout: &Layout,
    chunks: [&mut Chunk<L>; N],
) -> bool {
    // The fastest kernel compiles each shape of block apart (`step::shape`).
    use step::shape;
    match shape::of(layout) {
        shape::PLAIN => {
            step::run_block::<Avx512<GATHER>, L, N, S, ADVICE, { shape::PLAIN }>(v, layout, chunks)
        }
        shape::EGREEDY => step::run_block::<Avx512<GATHER>, L, N, S, ADVICE, { shape::EGREEDY }>(
            v, layout, chunks,
        ),
        shape::SOFTMAX => step::run_block::<Avx512<GATHER>, L, N, S, ADVICE, { shape::SOFTMAX }>(
            v, layout, chunks,
        ),
        shape::VDBE => {
            step::run_block::<Avx512<GATHER>, L, N, S, ADVICE, { shape::VDBE }>(v, layout, chunks)
        }
        _ => step::run_block::<Avx512<GATHER>, L, N, S, ADVICE, { shape::ANY }>(v, layout, chunks),
    }
}
