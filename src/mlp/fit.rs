//! The network's training pairs as a least-squares problem: residuals `target − output`, and the
//! dual-form products JJᵀ and Jᵀv computed from the layer structure, with a plain explicit
//! Jacobian beside them as the reference they are tested against.
//!
//! Why the structure pays: with the bias as the weight of a constant input, the Jacobian entry
//! of pair p and first-layer weight (j, i) is `D[p,j]·X̃[p,i]` (D the units' residual
//! sensitivities, X̃ the inputs with a 1 appended), so the block's contribution to JJᵀ is the
//! Hadamard product (DDᵀ)∘(X̃X̃ᵀ); likewise (EEᵀ)∘(H̃₁H̃₁ᵀ) for the second layer and H̃₂H̃₂ᵀ for
//! the output unit. That costs m²·(46 + 8 + 47 + 9) multiply-adds per linearisation, and X̃X̃ᵀ is
//! fixed, against m²·845 (binary) or m²·523 (scaled) for JJᵀ from an explicit J. Only the
//! sensitivities depend on the hidden units' activation (logistic or tanh), through its slope.

use super::Sample;
use super::lm::{LeastSquares, ResidualFunction};
use super::network::{
    Encoding, HIDDEN_1, HIDDEN_2, Layout, UNIT_2, UNIT_OUT, activations, residual_sensitivities,
};
use nalgebra::{DMatrix, DMatrixViewMut, DVector};

/// The training pairs, the stopping rule, and the workspace of one linearisation.
#[derive(Debug, Clone)]
pub struct NetworkFit {
    encoding: Encoding,
    layout: Layout,
    inputs: Vec<Vec<f64>>,
    effects: Vec<i32>,
    targets: DVector<f64>,
    /// The stopping threshold on the mean squared residual, in the output's units.
    target_output_mse: f64,
    /// X̃ (m × (n + 1)): the inputs with a constant 1 for the biases.
    inputs_with_bias: DMatrix<f64>,
    /// X̃X̃ᵀ, computed once: the inputs never change.
    inputs_gram: DMatrix<f64>,
    /// D (m × 46): residual sensitivities of the first-layer units at the linearisation point.
    sensitivities_1: DMatrix<f64>,
    /// E (m × 8): the same for the second layer.
    sensitivities_2: DMatrix<f64>,
    /// H̃₁ (m × 47): first-layer outputs with a constant 1.
    hidden_1: DMatrix<f64>,
    /// H̃₂ (m × 9): second-layer outputs with a constant 1.
    hidden_2: DMatrix<f64>,
    scratch: [DMatrix<f64>; 2],
}

impl NetworkFit {
    /// The problem of fitting `samples` with the network of `encoding`; solved when every pair
    /// is predicted exactly and the mean squared error, in states² (`Encoding::output_per_state`),
    /// is below `target_mse`.
    pub fn new(encoding: Encoding, samples: &[Sample], target_mse: f64) -> NetworkFit {
        let layout = encoding.layout();
        let m = samples.len();
        let inputs: Vec<Vec<f64>> = samples
            .iter()
            .map(|s| encoding.inputs(s.state, s.action))
            .collect();
        // Inputs past the last one read as the constant 1 of the biases.
        let inputs_with_bias = DMatrix::from_fn(m, layout.unit_1(), |p, i| {
            inputs[p].get(i).copied().unwrap_or(1.0)
        });
        let inputs_gram = &inputs_with_bias * inputs_with_bias.transpose();
        let effects: Vec<i32> = samples.iter().map(|s| s.effect as i32).collect();
        NetworkFit {
            targets: DVector::from_iterator(m, effects.iter().map(|&e| encoding.target(e))),
            effects,
            encoding,
            layout,
            inputs,
            target_output_mse: target_mse * encoding.output_per_state().powi(2),
            inputs_with_bias,
            inputs_gram,
            sensitivities_1: DMatrix::zeros(m, HIDDEN_1),
            sensitivities_2: DMatrix::zeros(m, HIDDEN_2),
            hidden_1: DMatrix::from_element(m, UNIT_2, 1.0),
            hidden_2: DMatrix::from_element(m, UNIT_OUT, 1.0),
            scratch: [DMatrix::zeros(m, m), DMatrix::zeros(m, m)],
        }
    }

    /// Whether the mean squared residual is below the target.
    pub fn residuals_below_target(&self, residuals: &DVector<f64>) -> bool {
        residuals.norm_squared() / (residuals.len() as f64) < self.target_output_mse
    }

    /// Pairs whose predicted effect is wrong for the network with parameters `params`.
    pub fn wrong_pairs(&self, params: &[f64]) -> usize {
        self.inputs
            .iter()
            .zip(&self.effects)
            .filter(|&(x, &effect)| {
                let output = activations(&self.layout, params, x).output;
                self.encoding.effect_of_output(output) != effect
            })
            .count()
    }

    /// The plain reference: J = ∂r/∂w (m × parameters) row by row from backpropagation.
    pub fn explicit_jacobian(&self, params: &[f64], out: &mut DMatrix<f64>) {
        let layout = &self.layout;
        let unit_1 = layout.unit_1();
        for (p, x) in self.inputs.iter().enumerate() {
            let act = activations(layout, params, x);
            let (delta_1, delta_2) = residual_sensitivities(layout, params, &act);
            for j in 0..HIDDEN_1 {
                for i in 0..unit_1 {
                    let input = x.get(i).copied().unwrap_or(1.0);
                    out[(p, layout.layer_1().start + j * unit_1 + i)] = delta_1[j] * input;
                }
            }
            for k in 0..HIDDEN_2 {
                for j in 0..UNIT_2 {
                    let input = act.hidden_1.get(j).copied().unwrap_or(1.0);
                    out[(p, layout.layer_2().start + k * UNIT_2 + j)] = delta_2[k] * input;
                }
            }
            for k in 0..UNIT_OUT {
                let input = act.hidden_2.get(k).copied().unwrap_or(1.0);
                out[(p, layout.output().start + k)] = -input;
            }
        }
    }
}

impl LeastSquares for NetworkFit {
    fn residual_count(&self) -> usize {
        self.inputs.len()
    }

    fn parameter_count(&self) -> usize {
        self.layout.parameters()
    }

    fn residuals(&self, params: &DVector<f64>, out: &mut DVector<f64>) {
        let w = params.as_slice();
        for (p, x) in self.inputs.iter().enumerate() {
            out[p] = self.targets[p] - activations(&self.layout, w, x).output;
        }
    }

    fn linearise(&mut self, params: &DVector<f64>, gram: &mut DMatrix<f64>) {
        let w = params.as_slice();
        for (p, x) in self.inputs.iter().enumerate() {
            let act = activations(&self.layout, w, x);
            let (delta_1, delta_2) = residual_sensitivities(&self.layout, w, &act);
            self.sensitivities_1.row_mut(p).copy_from_slice(&delta_1);
            self.sensitivities_2.row_mut(p).copy_from_slice(&delta_2);
            // The last column of the hidden outputs stays 1, the bias input.
            self.hidden_1
                .view_mut((p, 0), (1, HIDDEN_1))
                .copy_from_slice(&act.hidden_1);
            self.hidden_2
                .view_mut((p, 0), (1, HIDDEN_2))
                .copy_from_slice(&act.hidden_2);
        }
        // DDᵀ and H̃₁H̃₁ᵀ into the scratch matrices, EEᵀ into `gram`, then the Hadamard products
        // and their sum in one pass.
        let [dd, hh] = &mut self.scratch;
        dd.gemm(
            1.0,
            &self.sensitivities_1,
            &self.sensitivities_1.transpose(),
            0.0,
        );
        hh.gemm(1.0, &self.hidden_1, &self.hidden_1.transpose(), 0.0);
        gram.gemm(
            1.0,
            &self.sensitivities_2,
            &self.sensitivities_2.transpose(),
            0.0,
        );
        for (((g, dd), xx), hh) in gram
            .as_mut_slice()
            .iter_mut()
            .zip(dd.as_slice())
            .zip(self.inputs_gram.as_slice())
            .zip(hh.as_slice())
        {
            *g = dd * xx + *g * hh;
        }
        // + H̃₂H̃₂ᵀ, the output unit's block.
        gram.gemm(1.0, &self.hidden_2, &self.hidden_2.transpose(), 1.0);
    }

    fn jacobian_transpose_times(&self, v: &DVector<f64>, out: &mut DVector<f64>) {
        // A layer's block of Jᵀv is (inputs)ᵀ·diag(v)·(sensitivities): an (inputs × units)
        // matrix whose column-major order is the parameter order, unit by unit.
        let scale_rows = |m: &DMatrix<f64>| {
            let mut scaled = m.clone();
            for mut column in scaled.column_iter_mut() {
                column.component_mul_assign(v);
            }
            scaled
        };
        let layout = &self.layout;
        let out = out.as_mut_slice();
        let mut block_1 =
            DMatrixViewMut::from_slice(&mut out[layout.layer_1()], layout.unit_1(), HIDDEN_1);
        block_1.gemm_tr(
            1.0,
            &self.inputs_with_bias,
            &scale_rows(&self.sensitivities_1),
            0.0,
        );
        let mut block_2 = DMatrixViewMut::from_slice(&mut out[layout.layer_2()], UNIT_2, HIDDEN_2);
        block_2.gemm_tr(1.0, &self.hidden_1, &scale_rows(&self.sensitivities_2), 0.0);
        // The output unit's sensitivity is −1.
        let mut block_out = DMatrixViewMut::from_slice(&mut out[layout.output()], UNIT_OUT, 1);
        block_out.gemm_tr(-1.0, &self.hidden_2, v, 0.0);
    }

    fn is_solved(&self, params: &DVector<f64>, residuals: &DVector<f64>) -> bool {
        self.residuals_below_target(residuals) && self.wrong_pairs(params.as_slice()) == 0
    }
}

/// The network problem with J formed explicitly: the reference for the structured products.
pub struct ExplicitNetworkFit(pub NetworkFit);

impl ResidualFunction for ExplicitNetworkFit {
    fn residual_count(&self) -> usize {
        self.0.inputs.len()
    }
    fn parameter_count(&self) -> usize {
        self.0.layout.parameters()
    }
    fn residuals(&self, params: &DVector<f64>, out: &mut DVector<f64>) {
        LeastSquares::residuals(&self.0, params, out);
    }
    fn jacobian(&self, params: &DVector<f64>, out: &mut DMatrix<f64>) {
        self.0.explicit_jacobian(params.as_slice(), out);
    }
    fn is_solved(&self, params: &DVector<f64>, residuals: &DVector<f64>) -> bool {
        self.0.is_solved(params, residuals)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::lm::{ExplicitJacobian, Settings, minimise};
    use crate::mlp::network::Network;
    use crate::mlp::task_samples;
    use rand_xoshiro::Xoshiro256PlusPlus;
    use rand_xoshiro::rand_core::{Rng, SeedableRng};

    /// Nguyen–Widrow weights with every parameter perturbed, so no entry is special.
    fn random_params(encoding: Encoding, seed: u64) -> DVector<f64> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0xa5a5);
        let mut w = Network::nguyen_widrow(encoding, seed).weights().to_vec();
        for v in &mut w {
            *v += ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.6;
        }
        DVector::from_vec(w)
    }

    fn random_samples(seed: u64, n: usize) -> Vec<Sample> {
        let all = task_samples();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        (0..n)
            .map(|_| all[(rng.next_u64() % all.len() as u64) as usize])
            .collect()
    }

    fn relative_error(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).norm() / b.norm()
    }

    #[test]
    fn backpropagated_jacobian_equals_central_differences() {
        // Logistic (binary) and tanh (scaled) units alike.
        for encoding in Encoding::ALL {
            let n = encoding.layout().parameters();
            for seed in [1, 2, 3] {
                let samples = random_samples(seed, 6);
                let fit = NetworkFit::new(encoding, &samples, 1e-3);
                let w = random_params(encoding, seed);
                let m = samples.len();
                let mut analytic = DMatrix::zeros(m, n);
                fit.explicit_jacobian(w.as_slice(), &mut analytic);

                let h = 1e-5;
                let mut numeric = DMatrix::zeros(m, n);
                let (mut plus, mut minus) = (DVector::zeros(m), DVector::zeros(m));
                for k in 0..n {
                    let mut wk = w.clone();
                    wk[k] += h;
                    fit.residuals(&wk, &mut plus);
                    wk[k] = w[k] - h;
                    fit.residuals(&wk, &mut minus);
                    numeric.set_column(k, &((&plus - &minus) / (2.0 * h)));
                }
                let error = relative_error(&analytic, &numeric);
                assert!(
                    error < 1e-6,
                    "{encoding:?} seed {seed}: relative error {error:e}"
                );
                // Entry by entry too, measured against the largest entry of the row.
                for p in 0..m {
                    let scale = analytic.row(p).amax();
                    for k in 0..n {
                        let d = (analytic[(p, k)] - numeric[(p, k)]).abs();
                        assert!(
                            d < 1e-6 * scale,
                            "{encoding:?} seed {seed}, pair {p}, parameter {k}: {d:e}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn structured_products_equal_the_explicit_ones() {
        let samples = task_samples();
        let m = samples.len();
        for encoding in Encoding::ALL {
            let n = encoding.layout().parameters();
            for seed in [4, 5] {
                let w = random_params(encoding, seed);
                let mut structured = NetworkFit::new(encoding, &samples, 1e-3);
                let mut explicit = ExplicitJacobian::new(ExplicitNetworkFit(structured.clone()));
                let (mut g_s, mut g_e) = (DMatrix::zeros(m, m), DMatrix::zeros(m, m));
                structured.linearise(&w, &mut g_s);
                explicit.linearise(&w, &mut g_e);
                let error = relative_error(&g_s, &g_e);
                assert!(error < 1e-10, "{encoding:?} JJᵀ: relative error {error:e}");

                let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
                let v = DVector::from_fn(m, |_, _| {
                    (rng.next_u64() >> 11) as f64 / 2f64.powi(53) - 0.5
                });
                let (mut j_s, mut j_e) = (DVector::zeros(n), DVector::zeros(n));
                structured.jacobian_transpose_times(&v, &mut j_s);
                explicit.jacobian_transpose_times(&v, &mut j_e);
                let error = (&j_s - &j_e).norm() / j_e.norm();
                assert!(error < 1e-10, "{encoding:?} Jᵀv: relative error {error:e}");
                for k in 0..n {
                    assert!(
                        (j_s[k] - j_e[k]).abs() < 1e-10 * j_e.amax(),
                        "{encoding:?} parameter {k}"
                    );
                }
            }
        }
    }

    #[test]
    fn structured_and_explicit_training_take_the_same_steps() {
        let samples = task_samples();
        let settings = Settings {
            initial: 1e-3,
            decrease: 0.1,
            increase: 10.0,
            max: 1e10,
            max_iterations: 3,
        };
        for encoding in Encoding::ALL {
            let start = DVector::from_vec(Network::nguyen_widrow(encoding, 9).weights().to_vec());
            let mut structured = NetworkFit::new(encoding, &samples, 1e-3);
            let mut explicit = ExplicitJacobian::new(ExplicitNetworkFit(structured.clone()));
            let (mut w_s, mut w_e) = (start.clone(), start);
            let r_s = minimise(&mut structured, &mut w_s, &settings);
            let r_e = minimise(&mut explicit, &mut w_e, &settings);
            assert_eq!(r_s.iterations(), 3, "{encoding:?}");
            assert_eq!(
                r_s.trials.iter().map(|t| t.accepted).collect::<Vec<_>>(),
                r_e.trials.iter().map(|t| t.accepted).collect::<Vec<_>>()
            );
            assert!((&w_s - &w_e).norm() < 1e-8 * w_e.norm(), "{encoding:?}");
        }
    }

    #[test]
    fn residuals_are_target_minus_output() {
        let samples = random_samples(8, 20);
        for encoding in Encoding::ALL {
            let w = random_params(encoding, 8);
            let fit = NetworkFit::new(encoding, &samples, 1e-3);
            let mut r = DVector::zeros(samples.len());
            fit.residuals(&w, &mut r);
            let net = Network::from_weights(encoding, w.as_slice().to_vec()).unwrap();
            for (p, s) in samples.iter().enumerate() {
                let target = encoding.target(s.effect as i32);
                assert_eq!(r[p], target - net.output(s.state, s.action));
            }
            assert_eq!(fit.wrong_pairs(w.as_slice()), net.wrong_pairs(&samples));
        }
        // The scaled targets: (effect + 1)/23 − 1.
        let fit = NetworkFit::new(Encoding::Scaled, &samples, 1e-3);
        for (p, s) in samples.iter().enumerate() {
            let expected = (s.effect as f64 + 1.0) / 23.0 - 1.0;
            assert!((fit.targets[p] - expected).abs() < 1e-15);
        }
    }

    #[test]
    fn the_stopping_threshold_is_in_states_for_both_encodings() {
        // The same error of a tenth of a state on every pair, in each encoding's output units:
        // 0.01 states², below a target of 0.02 and above one of 0.005 in both.
        let samples = task_samples();
        for encoding in Encoding::ALL {
            let net = Network::nguyen_widrow(encoding, 1);
            let w = DVector::from_column_slice(net.weights());
            let r = DVector::from_element(samples.len(), 0.1 * encoding.output_per_state());
            let exact = |fit: &NetworkFit| fit.residuals_below_target(&r);
            assert!(
                exact(&NetworkFit::new(encoding, &samples, 0.02)),
                "{encoding:?}"
            );
            assert!(
                !exact(&NetworkFit::new(encoding, &samples, 0.005)),
                "{encoding:?}"
            );
            // `is_solved` also needs every pair right, which random weights do not give.
            assert!(!NetworkFit::new(encoding, &samples, 0.02).is_solved(&w, &r));
        }
    }
}
