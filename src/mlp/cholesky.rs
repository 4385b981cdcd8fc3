//! The Cholesky factorisation of the damped dual system, blocked so that nearly all its work is
//! matrix products.
//!
//! `nalgebra::Cholesky` works column by column with vector updates; at m = 360 that is the
//! largest cost of a Levenberg–Marquardt trial. Here the matrix is cut into blocks of `BLOCK`
//! columns: each diagonal block is factored by `nalgebra::Cholesky`, the panel below it is
//! multiplied by the inverse of that small triangular factor, and the trailing matrix is updated
//! with one `gemm`, which nalgebra hands to `matrixmultiply`'s vectorised kernels.

use nalgebra::{Cholesky, DMatrix, DVector};

/// Columns per block. Measured at m = 360: 16–24 are fastest (0.9 ms against 2.0 ms for
/// `nalgebra::Cholesky`); from 32 up the wasted upper half of the trailing products costs more.
const BLOCK: usize = 24;

/// A = LLᵀ for a symmetric positive-definite A; only L (the lower triangle) is meaningful.
#[derive(Debug, Clone)]
pub struct CholeskyFactor {
    lower: DMatrix<f64>,
}

impl CholeskyFactor {
    /// Factors `a`, reading only its lower triangle (its upper triangle is overwritten).
    /// `None` if `a` is not positive definite to working precision.
    pub fn new(mut a: DMatrix<f64>) -> Option<CholeskyFactor> {
        let n = a.nrows();
        assert_eq!(n, a.ncols(), "Cholesky of a non-square matrix");
        let mut start = 0;
        while start < n {
            let width = BLOCK.min(n - start);
            let diagonal = Cholesky::new(a.view((start, start), (width, width)).clone_owned())?;
            let l11 = diagonal.l();
            a.view_mut((start, start), (width, width)).copy_from(&l11);
            let below = start + width;
            let rest = n - below;
            if rest > 0 {
                // L21 = A21·L11⁻ᵀ, by a product with the small triangle's inverse.
                let mut l11_inverse = DMatrix::identity(width, width);
                if !l11.solve_lower_triangular_mut(&mut l11_inverse) {
                    return None;
                }
                let a21 = a.view((below, start), (rest, width)).clone_owned();
                let mut l21 = DMatrix::zeros(rest, width);
                l21.gemm(1.0, &a21, &l11_inverse.transpose(), 0.0);
                a.view_mut((below, start), (rest, width)).copy_from(&l21);
                // A22 ← A22 − L21·L21ᵀ. The product also fills the upper triangle, which is
                // never read: one large gemm is faster than many triangular pieces.
                a.view_mut((below, below), (rest, rest))
                    .gemm(-1.0, &l21, &l21.transpose(), 1.0);
            }
            start = below;
        }
        Some(CholeskyFactor { lower: a })
    }

    /// Solves A·x = b in place.
    pub fn solve_mut(&self, b: &mut DVector<f64>) {
        // Both substitutions read only the lower triangle.
        let forward = self.lower.solve_lower_triangular_mut(b);
        let backward = self.lower.tr_solve_lower_triangular_mut(b);
        debug_assert!(
            forward && backward,
            "a Cholesky factor has a positive diagonal"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_xoshiro::Xoshiro256PlusPlus;
    use rand_xoshiro::rand_core::{Rng, SeedableRng};

    fn random_matrix(rows: usize, cols: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        DMatrix::from_fn(rows, cols, |_, _| {
            (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        })
    }

    #[test]
    fn agrees_with_nalgebra_for_sizes_around_the_block() {
        for n in [1, 5, BLOCK - 1, BLOCK, BLOCK + 1, 3 * BLOCK + 7, 360] {
            let b = random_matrix(n, n + 3, n as u64);
            let a = &b * b.transpose() + DMatrix::identity(n, n) * 1e-3;
            let ours = CholeskyFactor::new(a.clone()).unwrap();
            let reference = Cholesky::new(a.clone()).unwrap();
            let l = ours.lower.lower_triangle();
            let error = (&l - reference.l()).norm() / reference.l().norm();
            assert!(error < 1e-10, "n = {n}: factor differs by {error:e}");

            let rhs = random_matrix(n, 1, 7).column(0).into_owned();
            let mut x = rhs.clone();
            ours.solve_mut(&mut x);
            let residual = (&a * &x - &rhs).norm() / rhs.norm();
            assert!(residual < 1e-9, "n = {n}: residual {residual:e}");
        }
    }

    #[test]
    fn refuses_a_matrix_that_is_not_positive_definite() {
        let n = 2 * BLOCK + 3;
        let b = random_matrix(n, n, 3);
        let mut a = &b * b.transpose();
        // A negative pivot in the last block.
        a[(n - 1, n - 1)] = -1.0;
        assert!(CholeskyFactor::new(a).is_none());
    }
}
