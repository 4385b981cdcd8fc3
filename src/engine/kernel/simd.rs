//! The lane-parallel operations the stepping code is written in, one implementation per
//! processor: `Avx512` (16 lanes), `Avx2` (8 lanes), `Portable` (plain Rust, any width).
//!
//! A backend is a zero-sized token: a value exists only where the processor has its
//! instructions (`Avx512::detect`, `Avx2::detect`), which is what makes the safe methods sound.
//! Every operation is `#[inline(always)]`; the stepping code is compiled inside one
//! `#[target_feature]` function per backend (`Simd::block`), so the intrinsics inline there.

use super::layout::{Layout, StateTable};
use crate::engine::batch::{Chunk, Row};

/// Lane-parallel operations over `L` lanes of 32 bits.
///
/// `U` holds `u32` lanes, `F` `f32` lanes, `M` one bit of truth per lane. Selections read
/// `select(m, a, b)` = `m ? b : a`, lane by lane, as the AVX-512 blends do.
pub trait Simd<const L: usize>: Copy {
    type U: Copy;
    type F: Copy;
    type M: Copy;
    /// The vector registers the backend's code has: 32 with AVX-512, 16 with AVX2 (and for
    /// the portable backend, compiled for x86-64's baseline). Two chunks share a block, and
    /// `run_block` skews them, only where both chunks' vectors fit (`batch`, `run_block`).
    const REGISTERS: usize;

    fn splat_u(self, v: u32) -> Self::U;
    fn splat_f(self, v: f32) -> Self::F;
    /// 0, 1, …, L − 1.
    fn lane_ids(self) -> Self::U;
    fn load_u(self, a: &Row<u32, L>) -> Self::U;
    fn store_u(self, a: &mut Row<u32, L>, v: Self::U);
    fn load_f(self, a: &Row<f32, L>) -> Self::F;
    fn store_f(self, a: &mut Row<f32, L>, v: Self::F);

    fn add_u(self, a: Self::U, b: Self::U) -> Self::U;
    fn and_u(self, a: Self::U, b: Self::U) -> Self::U;
    fn or_u(self, a: Self::U, b: Self::U) -> Self::U;
    /// `a >> n` (logical) with a constant `n` (the backends fold it into an immediate shift).
    fn shr_u(self, a: Self::U, n: u32) -> Self::U;
    /// `a + 1` where `m`, `a` elsewhere.
    fn inc_where(self, a: Self::U, m: Self::M) -> Self::U;
    /// `a` where `m`, 0 elsewhere.
    fn keep_u(self, m: Self::M, a: Self::U) -> Self::U;
    /// `a << n` with a constant `n`.
    fn shl_u(self, a: Self::U, n: u32) -> Self::U;
    /// `a >> n` lane by lane, `n < 32`.
    fn shr_var_u(self, a: Self::U, n: Self::U) -> Self::U;
    /// Bytes of `a` by `idx`, within each group of 4 lanes (16 bytes): byte i of the result is
    /// byte `idx[i] & 15` of the group, or 0 where bit 7 of `idx[i]` is set.
    fn shuffle_bytes_u(self, a: Self::U, idx: Self::U) -> Self::U;
    /// The high 32 bits of the 64-bit product `a · b`.
    fn mul_hi_u(self, a: Self::U, b: Self::U) -> Self::U;

    /// `(a & b) != 0`; `b` must not have bit 31 set.
    fn test_u(self, a: Self::U, b: Self::U) -> Self::M;
    /// `(a & b) == 0`; `b` must not have bit 31 set.
    fn testn_u(self, a: Self::U, b: Self::U) -> Self::M;
    fn eq_u(self, a: Self::U, b: Self::U) -> Self::M;
    /// `a < b`, unsigned.
    fn lt_u(self, a: Self::U, b: Self::U) -> Self::M;
    /// `m & (a <= b)`, unsigned.
    fn le_u_where(self, m: Self::M, a: Self::U, b: Self::U) -> Self::M;
    fn select_u(self, m: Self::M, a: Self::U, b: Self::U) -> Self::U;

    fn add_f(self, a: Self::F, b: Self::F) -> Self::F;
    fn sub_f(self, a: Self::F, b: Self::F) -> Self::F;
    fn mul_f(self, a: Self::F, b: Self::F) -> Self::F;
    /// `a · b` where `m`, +0 elsewhere.
    fn mul_f_where(self, m: Self::M, a: Self::F, b: Self::F) -> Self::F;
    fn div_f(self, a: Self::F, b: Self::F) -> Self::F;
    /// The f32 whose bits are `a`, and the bits of an f32.
    fn f_from_bits(self, a: Self::U) -> Self::F;
    fn f_bits(self, a: Self::F) -> Self::U;
    /// `a as i32` as 32 bits, for whole numbers well inside the i32 range.
    fn f_to_i(self, a: Self::F) -> Self::U;
    /// `a as i32 as f32`: a signed whole number (rounded to nearest, ties to even, beyond 2²⁴).
    fn i_to_f(self, a: Self::U) -> Self::F;
    /// `a > b` (ordered).
    fn gt_f(self, a: Self::F, b: Self::F) -> Self::M;
    fn select_f(self, m: Self::M, a: Self::F, b: Self::F) -> Self::F;
    /// `table[idx & 7]` lane by lane: `table` is `table8` spread over the lanes as the
    /// backend's permutes want it (`lookup_table`).
    fn lookup_f(self, table: Self::F, idx: Self::U) -> Self::F;
    fn lookup_table(self, table8: [f32; 8]) -> Self::F;

    fn m_and(self, a: Self::M, b: Self::M) -> Self::M;
    fn m_or(self, a: Self::M, b: Self::M) -> Self::M;
    /// `!a & b`.
    fn m_andnot(self, a: Self::M, b: Self::M) -> Self::M;
    /// Bit k set iff lane k is true.
    fn m_bits(self, m: Self::M) -> u32;
    fn m_from_bits(self, bits: u32) -> Self::M;

    /// `table[idx]` lane by lane, for a per-state table: only the bits of
    /// `layout::next::STATE` of an index are read, so a byte of `Layout::next` reads its
    /// state's entry.
    fn table_u(self, table: &StateTable, idx: Self::U) -> Self::U;

    /// The entered states' words of `layout.props`, `layout.next[0]` and, where `wide` (rows
    /// of more than 4 slots), `layout.next[1]` (else 0), lane by lane, indexed as `table_u`:
    /// three `table_u`, or loads of `layout.facts` where they cost less.
    #[inline(always)]
    fn state_facts(self, layout: &Layout, idx: Self::U, wide: bool) -> [Self::U; 3] {
        let next = if wide {
            self.table_u(&layout.next[1], idx)
        } else {
            self.splat_u(0)
        };
        [
            self.table_u(&layout.props, idx),
            self.table_u(&layout.next[0], idx),
            next,
        ]
    }

    /// The facts of the states entered (`state_facts` of `layout::next` bytes `next`) and the
    /// rows their lanes choose from next (`gather_row` at `base + row`), read together: a
    /// backend may take the lanes' indices out once for both.
    ///
    /// # Safety
    /// As `gather_row`; and `row` is the row of `next` (its state · stride, 0 where
    /// `next::STOPS` is set) and `base` the lanes' table starts `k · ROWS · stride`, the stride
    /// 8 for `S > 4`, else 4.
    #[inline(always)]
    unsafe fn facts_and_row<const S: usize>(
        self,
        layout: &Layout,
        next: Self::U,
        row: Self::U,
        base: Self::U,
        q: *const f32,
    ) -> ([Self::U; 3], [Self::F; S]) {
        // SAFETY: the caller's guarantee.
        let row = unsafe { self.gather_row::<S>(q, self.add_u(row, base)) };
        (self.state_facts(layout, next, S > 4), row)
    }

    /// `base[idx]` lane by lane.
    ///
    /// # Safety
    /// Every `base + idx` must be readable.
    unsafe fn gather_u(self, base: *const u32, idx: Self::U) -> Self::U;
    /// `base[idx + j]` for the slots `j < S` of a row, one vector per slot. `base` is 8-byte
    /// aligned and every `idx` even. A backend may read the whole row: 4 floats for `S ≤ 4`,
    /// else 8.
    ///
    /// # Safety
    /// Every `base + idx + j` (`j < 4` for `S ≤ 4`, else `j < 8`) must be readable.
    unsafe fn gather_row<const S: usize>(self, base: *const f32, idx: Self::U) -> [Self::F; S];
    /// `base[idx] = v` lane by lane, lanes in order (all indices are distinct here).
    ///
    /// # Safety
    /// Every `base + idx` must be writable.
    unsafe fn scatter_f(self, base: *mut f32, idx: Self::U, v: Self::F);
    /// `base[idx] = v` lane by lane, lanes in order (all indices are distinct here).
    ///
    /// # Safety
    /// Every `base + idx` must be writable.
    unsafe fn scatter_u(self, base: *mut u32, idx: Self::U, v: Self::U);
    /// Stores the lanes of `v` where `m` contiguously from `out`, and returns how many.
    ///
    /// # Safety
    /// `out` must be writable for `L` values (the lanes past the count are overwritten).
    unsafe fn compress_store(self, m: Self::M, v: Self::U, out: *mut u32) -> usize;

    /// Advances the `L` xoshiro256++ streams (`words[w][lane]`) by `draws` draws, writing each
    /// draw's high and low 32 bits to `out[2d]` and `out[2d + 1]`.
    fn draw_block(self, words: &mut [[u64; L]; 4], out: &mut [Row<u32, L>], draws: usize);
    /// Advances the streams by `draws` draws without keeping them.
    fn advance(self, words: &mut [[u64; L]; 4], draws: usize);

    /// The first tables of `L` runs at once (`kernel::draw_tables`), compiled with the
    /// backend's instructions.
    fn draw_tables(self, q_init_max: f32, words: &mut [[u64; L]; 4], out: &mut [f32]);

    /// The time of the row reads that choose between a backend's ways of reading rows
    /// (`Kernel::faster_rows`), compiled with the backend's instructions.
    fn time_row_reads(self) -> std::time::Duration;

    /// Steps the chunks of a group through one block (`step::run_block`), compiled with the
    /// backend's instructions; true if a lane needs the slow path (see `step`).
    fn block<const N: usize, const S: usize, const ADVICE: bool>(
        self,
        layout: &Layout,
        chunks: [&mut Chunk<L>; N],
    ) -> bool;
}
