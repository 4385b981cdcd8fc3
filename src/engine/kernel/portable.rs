//! The plain-Rust backend: every operation a loop over the lanes' arrays (which the compiler
//! may vectorise for the baseline instruction set). It runs everywhere and is the definition
//! the vector backends are tested against, operation by operation.

use super::layout::{Layout, StateTable, TABLE};
use super::simd::Simd;
use super::step;
use crate::engine::batch::{Chunk, Row};
use crate::rng::xoshiro_next;

/// Plain Rust, any number of lanes.
#[derive(Debug, Clone, Copy, Default)]
pub struct Portable;

#[inline(always)]
fn map<T: Copy, R, const L: usize>(a: [T; L], f: impl Fn(T) -> R) -> [R; L] {
    a.map(f)
}

#[inline(always)]
fn zip<A: Copy, B: Copy, R, const L: usize>(a: [A; L], b: [B; L], f: impl Fn(A, B) -> R) -> [R; L] {
    std::array::from_fn(|k| f(a[k], b[k]))
}

#[inline(always)]
fn bits<const L: usize>(f: impl Fn(usize) -> bool) -> u32 {
    (0..L).fold(0, |m, k| m | (f(k) as u32) << k)
}

impl<const L: usize> Simd<L> for Portable {
    type U = [u32; L];
    type F = [f32; L];
    type M = u32;
    const REGISTERS: usize = 16;

    #[inline(always)]
    fn splat_u(self, v: u32) -> [u32; L] {
        [v; L]
    }
    #[inline(always)]
    fn splat_f(self, v: f32) -> [f32; L] {
        [v; L]
    }
    #[inline(always)]
    fn lane_ids(self) -> [u32; L] {
        std::array::from_fn(|k| k as u32)
    }
    #[inline(always)]
    fn load_u(self, a: &Row<u32, L>) -> [u32; L] {
        a.0
    }
    #[inline(always)]
    fn store_u(self, a: &mut Row<u32, L>, v: [u32; L]) {
        a.0 = v;
    }
    #[inline(always)]
    fn load_f(self, a: &Row<f32, L>) -> [f32; L] {
        a.0
    }
    #[inline(always)]
    fn store_f(self, a: &mut Row<f32, L>, v: [f32; L]) {
        a.0 = v;
    }

    #[inline(always)]
    fn add_u(self, a: [u32; L], b: [u32; L]) -> [u32; L] {
        zip(a, b, u32::wrapping_add)
    }
    #[inline(always)]
    fn and_u(self, a: [u32; L], b: [u32; L]) -> [u32; L] {
        zip(a, b, |a, b| a & b)
    }
    #[inline(always)]
    fn or_u(self, a: [u32; L], b: [u32; L]) -> [u32; L] {
        zip(a, b, |a, b| a | b)
    }
    #[inline(always)]
    fn shr_u(self, a: [u32; L], n: u32) -> [u32; L] {
        map(a, |a| a >> n)
    }
    #[inline(always)]
    fn inc_where(self, a: [u32; L], m: u32) -> [u32; L] {
        std::array::from_fn(|k| a[k].wrapping_add(m >> k & 1))
    }
    #[inline(always)]
    fn keep_u(self, m: u32, a: [u32; L]) -> [u32; L] {
        std::array::from_fn(|k| if m >> k & 1 == 1 { a[k] } else { 0 })
    }
    #[inline(always)]
    fn shl_u(self, a: [u32; L], n: u32) -> [u32; L] {
        map(a, |a| a << n)
    }
    #[inline(always)]
    fn shr_var_u(self, a: [u32; L], n: [u32; L]) -> [u32; L] {
        zip(a, n, |a, n| a >> n)
    }
    #[inline(always)]
    fn shuffle_bytes_u(self, a: [u32; L], idx: [u32; L]) -> [u32; L] {
        std::array::from_fn(|k| {
            let group = k / 4 * 4;
            (0..4).fold(0, |out, b| {
                let i = (idx[k] >> (8 * b)) as u8;
                let byte = if i & 0x80 != 0 {
                    0
                } else {
                    let i = i as usize & 15;
                    (a[group + i / 4] >> (8 * (i % 4))) as u8
                };
                out | (byte as u32) << (8 * b)
            })
        })
    }
    #[inline(always)]
    fn mul_hi_u(self, a: [u32; L], b: [u32; L]) -> [u32; L] {
        zip(a, b, |a, b| ((a as u64 * b as u64) >> 32) as u32)
    }

    #[inline(always)]
    fn test_u(self, a: [u32; L], b: [u32; L]) -> u32 {
        bits::<L>(|k| a[k] & b[k] != 0)
    }
    #[inline(always)]
    fn testn_u(self, a: [u32; L], b: [u32; L]) -> u32 {
        bits::<L>(|k| a[k] & b[k] == 0)
    }
    #[inline(always)]
    fn eq_u(self, a: [u32; L], b: [u32; L]) -> u32 {
        bits::<L>(|k| a[k] == b[k])
    }
    #[inline(always)]
    fn lt_u(self, a: [u32; L], b: [u32; L]) -> u32 {
        bits::<L>(|k| a[k] < b[k])
    }
    #[inline(always)]
    fn le_u_where(self, m: u32, a: [u32; L], b: [u32; L]) -> u32 {
        m & bits::<L>(|k| a[k] <= b[k])
    }
    #[inline(always)]
    fn select_u(self, m: u32, a: [u32; L], b: [u32; L]) -> [u32; L] {
        std::array::from_fn(|k| if m >> k & 1 == 1 { b[k] } else { a[k] })
    }

    #[inline(always)]
    fn add_f(self, a: [f32; L], b: [f32; L]) -> [f32; L] {
        zip(a, b, |a, b| a + b)
    }
    #[inline(always)]
    fn sub_f(self, a: [f32; L], b: [f32; L]) -> [f32; L] {
        zip(a, b, |a, b| a - b)
    }
    #[inline(always)]
    fn mul_f(self, a: [f32; L], b: [f32; L]) -> [f32; L] {
        zip(a, b, |a, b| a * b)
    }
    #[inline(always)]
    fn div_f(self, a: [f32; L], b: [f32; L]) -> [f32; L] {
        zip(a, b, |a, b| a / b)
    }
    #[inline(always)]
    fn f_from_bits(self, a: [u32; L]) -> [f32; L] {
        map(a, f32::from_bits)
    }
    #[inline(always)]
    fn f_bits(self, a: [f32; L]) -> [u32; L] {
        map(a, f32::to_bits)
    }
    #[inline(always)]
    fn f_to_i(self, a: [f32; L]) -> [u32; L] {
        map(a, |a| a as i32 as u32)
    }
    #[inline(always)]
    fn i_to_f(self, a: [u32; L]) -> [f32; L] {
        map(a, |a| a as i32 as f32)
    }
    #[inline(always)]
    fn mul_f_where(self, m: u32, a: [f32; L], b: [f32; L]) -> [f32; L] {
        std::array::from_fn(|k| if m >> k & 1 == 1 { a[k] * b[k] } else { 0.0 })
    }
    #[inline(always)]
    fn gt_f(self, a: [f32; L], b: [f32; L]) -> u32 {
        bits::<L>(|k| a[k] > b[k])
    }
    #[inline(always)]
    fn select_f(self, m: u32, a: [f32; L], b: [f32; L]) -> [f32; L] {
        std::array::from_fn(|k| if m >> k & 1 == 1 { b[k] } else { a[k] })
    }
    #[inline(always)]
    fn lookup_f(self, table: [f32; L], idx: [u32; L]) -> [f32; L] {
        map(idx, |i| table[i as usize & 7])
    }
    #[inline(always)]
    fn lookup_table(self, table8: [f32; 8]) -> [f32; L] {
        assert!(L >= 8, "a lookup table needs 8 lanes");
        std::array::from_fn(|k| table8[k & 7])
    }

    #[inline(always)]
    fn m_and(self, a: u32, b: u32) -> u32 {
        a & b
    }
    #[inline(always)]
    fn m_or(self, a: u32, b: u32) -> u32 {
        a | b
    }
    #[inline(always)]
    fn m_andnot(self, a: u32, b: u32) -> u32 {
        !a & b
    }
    #[inline(always)]
    fn m_bits(self, m: u32) -> u32 {
        m
    }
    #[inline(always)]
    fn m_from_bits(self, bits: u32) -> u32 {
        bits
    }

    #[inline(always)]
    fn table_u(self, table: &StateTable, idx: [u32; L]) -> [u32; L] {
        map(idx, |i| table.0[i as usize & (TABLE - 1)])
    }
    #[inline(always)]
    unsafe fn gather_u(self, base: *const u32, idx: [u32; L]) -> [u32; L] {
        // SAFETY: the caller guarantees every index is readable.
        map(idx, |i| unsafe { *base.add(i as usize) })
    }
    #[inline(always)]
    unsafe fn gather_row<const S: usize>(self, base: *const f32, idx: [u32; L]) -> [[f32; L]; S] {
        // SAFETY: the caller guarantees every slot of every row is readable.
        std::array::from_fn(|j| map(idx, |i| unsafe { *base.add(i as usize + j) }))
    }
    #[inline(always)]
    unsafe fn scatter_f(self, base: *mut f32, idx: [u32; L], v: [f32; L]) {
        for k in 0..L {
            // SAFETY: the caller guarantees every index is writable.
            unsafe { *base.add(idx[k] as usize) = v[k] };
        }
    }
    #[inline(always)]
    unsafe fn scatter_u(self, base: *mut u32, idx: [u32; L], v: [u32; L]) {
        for k in 0..L {
            // SAFETY: the caller guarantees every index is writable.
            unsafe { *base.add(idx[k] as usize) = v[k] };
        }
    }
    #[inline(always)]
    unsafe fn compress_store(self, m: u32, v: [u32; L], out: *mut u32) -> usize {
        let mut n = 0;
        for (k, &value) in v.iter().enumerate() {
            if m >> k & 1 == 1 {
                // SAFETY: at most L values, which the caller guarantees are writable.
                unsafe { *out.add(n) = value };
                n += 1;
            }
        }
        n
    }

    fn draw_block(self, words: &mut [[u64; L]; 4], out: &mut [Row<u32, L>], draws: usize) {
        for k in 0..L {
            let mut s = words.map(|w| w[k]);
            for pair in out[..2 * draws].chunks_exact_mut(2) {
                let x = xoshiro_next(&mut s);
                pair[0].0[k] = (x >> 32) as u32;
                pair[1].0[k] = x as u32;
            }
            for (w, value) in words.iter_mut().zip(s) {
                w[k] = value;
            }
        }
    }

    fn advance(self, words: &mut [[u64; L]; 4], draws: usize) {
        for k in 0..L {
            let mut s = words.map(|w| w[k]);
            for _ in 0..draws {
                xoshiro_next(&mut s);
            }
            for (w, value) in words.iter_mut().zip(s) {
                w[k] = value;
            }
        }
    }

    fn draw_tables(self, q_init_max: f32, words: &mut [[u64; L]; 4], out: &mut [f32]) {
        super::draw_tables::<Portable, L>(self, q_init_max, words, out)
    }

    fn time_row_reads(self) -> std::time::Duration {
        super::row_reads::<Portable, L>(self)
    }

    fn block<const N: usize, const S: usize, const ADVICE: bool>(
        self,
        layout: &Layout,
        chunks: [&mut Chunk<L>; N],
    ) -> bool {
        step::run_block::<Portable, L, N, S, ADVICE, { step::shape::ANY }>(self, layout, chunks)
    }
}
