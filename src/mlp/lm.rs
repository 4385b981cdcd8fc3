//! Levenberg–Marquardt with adaptive damping (Hagan and Menhaj 1994), in the dual form, generic
//! over the least-squares problem so one loop trains the network and solves the test problems.
//!
//! For residuals r(w) with Jacobian J = ∂r/∂w (m residuals, n parameters) the damped
//! Gauss–Newton step is δ = −(JᵀJ + μI)⁻¹ Jᵀ r. With m < n it is cheaper, and the same step, to
//! solve the m×m system in the dual form: δ = −Jᵀ (JJᵀ + μI)⁻¹ r (from
//! (JᵀJ + μI) Jᵀ = Jᵀ (JJᵀ + μI)). A problem therefore supplies JJᵀ and products Jᵀv, and may
//! compute them from its structure without ever forming J. The damped system is solved by the
//! blocked Cholesky factorisation of `cholesky`.

use super::cholesky::CholeskyFactor;
use nalgebra::{DMatrix, DVector};

/// A nonlinear least-squares problem as the dual-form solver needs it.
pub trait LeastSquares {
    fn residual_count(&self) -> usize;
    fn parameter_count(&self) -> usize;
    /// The residuals r(w) at `params`.
    fn residuals(&self, params: &DVector<f64>, out: &mut DVector<f64>);
    /// Linearises the problem at `params`: writes JJᵀ (m×m, symmetric) into `gram` and keeps
    /// what `jacobian_transpose_times` needs.
    fn linearise(&mut self, params: &DVector<f64>, gram: &mut DMatrix<f64>);
    /// Jᵀv at the point of the last `linearise`.
    fn jacobian_transpose_times(&self, v: &DVector<f64>, out: &mut DVector<f64>);
    /// Whether the fit is good enough to stop at `params`, whose residuals are `residuals`.
    fn is_solved(&self, params: &DVector<f64>, residuals: &DVector<f64>) -> bool;
}

/// A residual function with an explicit Jacobian: small test problems, and the plain reference
/// the network's structured products are checked against.
pub trait ResidualFunction {
    fn residual_count(&self) -> usize;
    fn parameter_count(&self) -> usize;
    fn residuals(&self, params: &DVector<f64>, out: &mut DVector<f64>);
    /// J = ∂r/∂w at `params` (m×n).
    fn jacobian(&self, params: &DVector<f64>, out: &mut DMatrix<f64>);
    fn is_solved(&self, params: &DVector<f64>, residuals: &DVector<f64>) -> bool;
}

/// A `ResidualFunction` as a `LeastSquares` problem: JJᵀ and Jᵀv by plain matrix products.
pub struct ExplicitJacobian<F> {
    pub function: F,
    jacobian: DMatrix<f64>,
}

impl<F: ResidualFunction> ExplicitJacobian<F> {
    pub fn new(function: F) -> ExplicitJacobian<F> {
        let jacobian = DMatrix::zeros(function.residual_count(), function.parameter_count());
        ExplicitJacobian { function, jacobian }
    }
}

impl<F: ResidualFunction> LeastSquares for ExplicitJacobian<F> {
    fn residual_count(&self) -> usize {
        self.function.residual_count()
    }
    fn parameter_count(&self) -> usize {
        self.function.parameter_count()
    }
    fn residuals(&self, params: &DVector<f64>, out: &mut DVector<f64>) {
        self.function.residuals(params, out);
    }
    fn linearise(&mut self, params: &DVector<f64>, gram: &mut DMatrix<f64>) {
        self.function.jacobian(params, &mut self.jacobian);
        gram.gemm(1.0, &self.jacobian, &self.jacobian.transpose(), 0.0);
    }
    fn jacobian_transpose_times(&self, v: &DVector<f64>, out: &mut DVector<f64>) {
        out.gemv_tr(1.0, &self.jacobian, v, 0.0);
    }
    fn is_solved(&self, params: &DVector<f64>, residuals: &DVector<f64>) -> bool {
        self.function.is_solved(params, residuals)
    }
}

/// The damping schedule and the iteration limit of one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// μ of the first step.
    pub initial: f64,
    /// Factor μ is multiplied by after an accepted step (< 1).
    pub decrease: f64,
    /// Factor μ is multiplied by after a rejected step (> 1).
    pub increase: f64,
    /// The run fails once μ exceeds this: no step of any useful size lowers the error.
    pub max: f64,
    /// The run fails after this many accepted steps.
    pub max_iterations: u32,
}

/// μ never falls below this: a μ that underflowed to 0 could never grow again after a rejected
/// step. It is far below any damping that changes a step of the problems solved here.
pub const MU_FLOOR: f64 = 1e-20;

/// Most accepted steps a run may be asked for: at a few milliseconds per step on the network's
/// 360 pairs, about six minutes.
pub const MAX_ITERATIONS: u32 = 100_000;

/// Most steps a run may reject in a row before μ passes its maximum, from μ at `MU_FLOOR`: each
/// costs a factorisation, and every trial is kept in the report.
pub const MAX_REJECTIONS_IN_A_ROW: u32 = 100;

/// A setting out of its range, named as `TrainConfig` names it (the command line's flag is the
/// same name with dashes).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{setting} = {value}: must be {allowed}")]
pub struct InvalidSetting {
    pub setting: &'static str,
    pub value: String,
    pub allowed: String,
}

impl InvalidSetting {
    /// The message for a command-line flag: `--mu-max inf: must be …`.
    pub fn as_flag(&self) -> String {
        format!(
            "--{} {}: must be {}",
            self.setting.replace('_', "-"),
            self.value,
            self.allowed
        )
    }
}

impl Settings {
    /// Checks every setting, so that a run ends: finite damping within [`MU_FLOOR`, max],
    /// factors that shrink and grow it, at most [`MAX_REJECTIONS_IN_A_ROW`] rejected steps
    /// between `MU_FLOOR` and `max`, and 1..=[`MAX_ITERATIONS`] iterations. (With an infinite
    /// maximum a run that cannot lower its error would grow μ forever.)
    pub fn check(&self) -> Result<(), InvalidSetting> {
        let invalid = |setting, value: f64, allowed: String| {
            Err(InvalidSetting {
                setting,
                value: value.to_string(),
                allowed,
            })
        };
        if !(self.initial.is_finite() && self.initial >= MU_FLOOR) {
            return invalid(
                "mu_initial",
                self.initial,
                format!("a finite number of at least {MU_FLOOR:e}"),
            );
        }
        if !(self.decrease > 0.0 && self.decrease < 1.0) {
            return invalid("mu_decrease", self.decrease, "between 0 and 1".into());
        }
        if !(self.increase.is_finite() && self.increase > 1.0) {
            return invalid(
                "mu_increase",
                self.increase,
                "a finite number above 1".into(),
            );
        }
        if !(self.max.is_finite() && self.max >= self.initial) {
            return invalid(
                "mu_max",
                self.max,
                format!("finite and at least the initial damping ({})", self.initial),
            );
        }
        let decades = (self.max / MU_FLOOR).ln();
        let rejections = (decades / self.increase.ln()).ceil();
        if rejections > MAX_REJECTIONS_IN_A_ROW as f64 {
            // Rounded up, so the value shown is allowed.
            let least = ((decades / MAX_REJECTIONS_IN_A_ROW as f64).exp() * 1e4).ceil() / 1e4;
            return invalid(
                "mu_increase",
                self.increase,
                format!(
                    "at least {least:.4} with a maximum damping of {:e}: growing μ from {MU_FLOOR:e} to it would take {rejections} rejected steps in a row, more than {MAX_REJECTIONS_IN_A_ROW}",
                    self.max
                ),
            );
        }
        if !(1..=MAX_ITERATIONS).contains(&self.max_iterations) {
            return invalid(
                "max_iterations",
                self.max_iterations as f64,
                format!("between 1 and {MAX_ITERATIONS}"),
            );
        }
        Ok(())
    }
}

/// One damped step tried.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trial {
    /// The damping the step was computed with.
    pub mu: f64,
    /// Mean squared residual at the step's end; infinite if JJᵀ + μI was not positive definite
    /// to working precision.
    pub mse: f64,
    /// Whether the step lowered the error and was taken.
    pub accepted: bool,
}

/// Why a run stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The problem said the fit is good enough.
    Solved,
    /// μ exceeded its maximum.
    DampingLimit,
    /// The iteration limit was reached.
    IterationLimit,
}

impl Stop {
    pub fn describe(self) -> &'static str {
        match self {
            Stop::Solved => "solved",
            Stop::DampingLimit => "damping exceeded its maximum",
            Stop::IterationLimit => "iteration limit reached",
        }
    }
}

/// What one run did: every step tried, in order, and why it stopped.
#[derive(Debug, Clone, PartialEq)]
pub struct LmReport {
    /// Mean squared residual at the start.
    pub initial_mse: f64,
    pub trials: Vec<Trial>,
    pub stop: Stop,
}

impl LmReport {
    /// Iterations: accepted steps, each one linearisation.
    pub fn iterations(&self) -> u32 {
        self.trials.iter().filter(|t| t.accepted).count() as u32
    }

    /// Mean squared residual after each iteration.
    pub fn mse_per_iteration(&self) -> Vec<f64> {
        self.accepted().map(|t| t.mse).collect()
    }

    /// The damping each iteration's step was taken with.
    pub fn mu_per_iteration(&self) -> Vec<f64> {
        self.accepted().map(|t| t.mu).collect()
    }

    /// Mean squared residual at the end.
    pub fn final_mse(&self) -> f64 {
        self.accepted().last().map_or(self.initial_mse, |t| t.mse)
    }

    fn accepted(&self) -> impl Iterator<Item = &Trial> {
        self.trials.iter().filter(|t| t.accepted)
    }
}

/// Runs Levenberg–Marquardt from `params` (updated in place) until the problem is solved, μ
/// exceeds `settings.max`, or `settings.max_iterations` steps were taken. The settings must pass
/// `Settings::check` (callers check them where they come from, to refuse them there). A step is accepted iff
/// it lowers the sum of squares; then μ ← μ·decrease. Otherwise it is rejected, μ ← μ·increase,
/// and the step is recomputed from the same linearisation.
pub fn minimise<P: LeastSquares>(
    problem: &mut P,
    params: &mut DVector<f64>,
    settings: &Settings,
) -> LmReport {
    if let Err(e) = settings.check() {
        panic!("Levenberg–Marquardt run with unchecked settings: {e}");
    }
    let m = problem.residual_count();
    let n = problem.parameter_count();
    assert_eq!(params.len(), n, "parameter vector of the wrong length");
    let mut residuals = DVector::zeros(m);
    let mut trial_residuals = DVector::zeros(m);
    let mut trial_params = DVector::zeros(n);
    let mut step = DVector::zeros(n);
    let mut gram = DMatrix::zeros(m, m);

    problem.residuals(params, &mut residuals);
    let mut sse = residuals.norm_squared();
    let initial_mse = sse / m as f64;
    let mut mu = settings.initial;
    let mut trials = Vec::new();
    let mut iterations = 0;
    let stop = 'run: loop {
        if problem.is_solved(params, &residuals) {
            break Stop::Solved;
        }
        if iterations == settings.max_iterations {
            break Stop::IterationLimit;
        }
        problem.linearise(params, &mut gram);
        loop {
            let mut damped = gram.clone();
            for i in 0..m {
                damped[(i, i)] += mu;
            }
            let trial_sse = match CholeskyFactor::new(damped) {
                Some(cholesky) => {
                    let mut dual = residuals.clone();
                    cholesky.solve_mut(&mut dual);
                    problem.jacobian_transpose_times(&dual, &mut step);
                    trial_params.copy_from(params);
                    trial_params -= &step;
                    problem.residuals(&trial_params, &mut trial_residuals);
                    trial_residuals.norm_squared()
                }
                None => f64::INFINITY,
            };
            // NaN compares false: a step into overflow is rejected like any other bad step.
            let accepted = trial_sse < sse;
            trials.push(Trial {
                mu,
                mse: if trial_sse.is_nan() {
                    f64::INFINITY
                } else {
                    trial_sse / m as f64
                },
                accepted,
            });
            if accepted {
                std::mem::swap(params, &mut trial_params);
                std::mem::swap(&mut residuals, &mut trial_residuals);
                sse = trial_sse;
                mu = (mu * settings.decrease).max(MU_FLOOR);
                iterations += 1;
                break;
            }
            mu *= settings.increase;
            if mu > settings.max {
                break 'run Stop::DampingLimit;
            }
        }
    };
    LmReport {
        initial_mse,
        trials,
        stop,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const SETTINGS: Settings = Settings {
        initial: 1e-3,
        decrease: 0.1,
        increase: 10.0,
        max: 1e10,
        max_iterations: 200,
    };

    /// y = a·exp(b·x) fitted to exact data from a = 2.5, b = −1.3: the minimum is known and the
    /// residual there is zero.
    struct ExponentialFit {
        x: Vec<f64>,
        y: Vec<f64>,
    }

    impl ExponentialFit {
        fn new() -> ExponentialFit {
            let x: Vec<f64> = (0..12).map(|i| 0.3 * i as f64).collect();
            let y = x.iter().map(|x| 2.5 * (-1.3 * x).exp()).collect();
            ExponentialFit { x, y }
        }
    }

    impl ResidualFunction for ExponentialFit {
        fn residual_count(&self) -> usize {
            self.x.len()
        }
        fn parameter_count(&self) -> usize {
            2
        }
        fn residuals(&self, w: &DVector<f64>, out: &mut DVector<f64>) {
            for (i, (x, y)) in self.x.iter().zip(&self.y).enumerate() {
                out[i] = y - w[0] * (w[1] * x).exp();
            }
        }
        fn jacobian(&self, w: &DVector<f64>, out: &mut DMatrix<f64>) {
            for (i, x) in self.x.iter().enumerate() {
                let e = (w[1] * x).exp();
                out[(i, 0)] = -e;
                out[(i, 1)] = -w[0] * x * e;
            }
        }
        fn is_solved(&self, _: &DVector<f64>, r: &DVector<f64>) -> bool {
            r.norm_squared() / (r.len() as f64) < 1e-26
        }
    }

    /// Rosenbrock's function as residuals (10(w₁ − w₀²), 1 − w₀), minimum 0 at (1, 1). From the
    /// classic start (−1.2, 1) the first Gauss–Newton steps overshoot, so steps are rejected as
    /// well as accepted.
    struct Rosenbrock;

    impl ResidualFunction for Rosenbrock {
        fn residual_count(&self) -> usize {
            2
        }
        fn parameter_count(&self) -> usize {
            2
        }
        fn residuals(&self, w: &DVector<f64>, out: &mut DVector<f64>) {
            out[0] = 10.0 * (w[1] - w[0] * w[0]);
            out[1] = 1.0 - w[0];
        }
        fn jacobian(&self, w: &DVector<f64>, out: &mut DMatrix<f64>) {
            out[(0, 0)] = -20.0 * w[0];
            out[(0, 1)] = 10.0;
            out[(1, 0)] = -1.0;
            out[(1, 1)] = 0.0;
        }
        fn is_solved(&self, _: &DVector<f64>, r: &DVector<f64>) -> bool {
            r.norm_squared() < 1e-30
        }
    }

    /// r = (w − 1, w + 1): the best fit w = 0 leaves an error no step can lower.
    struct Inconsistent;

    impl ResidualFunction for Inconsistent {
        fn residual_count(&self) -> usize {
            2
        }
        fn parameter_count(&self) -> usize {
            1
        }
        fn residuals(&self, w: &DVector<f64>, out: &mut DVector<f64>) {
            out[0] = w[0] - 1.0;
            out[1] = w[0] + 1.0;
        }
        fn jacobian(&self, _: &DVector<f64>, out: &mut DMatrix<f64>) {
            out.fill(1.0);
        }
        fn is_solved(&self, _: &DVector<f64>, _: &DVector<f64>) -> bool {
            false
        }
    }

    #[test]
    fn fits_an_exponential_to_its_known_parameters() {
        let mut problem = ExplicitJacobian::new(ExponentialFit::new());
        let mut w = DVector::from_vec(vec![1.0, 0.0]);
        let report = minimise(&mut problem, &mut w, &SETTINGS);
        assert_eq!(report.stop, Stop::Solved);
        assert_relative_eq!(w[0], 2.5, max_relative = 1e-10);
        assert_relative_eq!(w[1], -1.3, max_relative = 1e-10);
        assert!(report.final_mse() < 1e-26);
    }

    #[test]
    fn solves_rosenbrock_and_the_damping_adapts_as_specified() {
        let mut problem = ExplicitJacobian::new(Rosenbrock);
        let mut w = DVector::from_vec(vec![-1.2, 1.0]);
        let report = minimise(&mut problem, &mut w, &SETTINGS);
        assert_eq!(report.stop, Stop::Solved);
        assert_relative_eq!(w[0], 1.0, max_relative = 1e-12);
        assert_relative_eq!(w[1], 1.0, max_relative = 1e-12);

        let t = &report.trials;
        assert!(t.iter().any(|t| t.accepted) && t.iter().any(|t| !t.accepted));
        assert_eq!(t[0].mu, SETTINGS.initial);
        for pair in t.windows(2) {
            let expected = if pair[0].accepted {
                (pair[0].mu * SETTINGS.decrease).max(MU_FLOOR)
            } else {
                pair[0].mu * SETTINGS.increase
            };
            assert_relative_eq!(pair[1].mu, expected, max_relative = 1e-12);
        }
        // Accepted steps lower the error, rejected ones would not have.
        let mut mse = report.initial_mse;
        for trial in t {
            assert_eq!(trial.accepted, trial.mse < mse, "{trial:?} from {mse}");
            if trial.accepted {
                mse = trial.mse;
            }
        }
        let mse = report.mse_per_iteration();
        assert!(mse.windows(2).all(|p| p[1] < p[0]));
        assert_eq!(mse.len() as u32, report.iterations());
    }

    #[test]
    fn stops_when_no_step_lowers_the_error() {
        let mut problem = ExplicitJacobian::new(Inconsistent);
        let mut w = DVector::from_vec(vec![3.0]);
        let report = minimise(&mut problem, &mut w, &SETTINGS);
        assert_eq!(report.stop, Stop::DampingLimit);
        assert!(w[0].abs() < 1e-6, "{w}");
        assert_relative_eq!(report.final_mse(), 1.0, max_relative = 1e-12);
        assert!(report.trials.last().unwrap().mu * SETTINGS.increase > SETTINGS.max);
    }

    #[test]
    fn settings_that_would_not_end_are_refused() {
        SETTINGS.check().unwrap();
        let refused = |settings: Settings, setting: &str, words: &str| {
            let err = settings.check().unwrap_err();
            assert_eq!(err.setting, setting, "{err}");
            assert!(err.to_string().contains(words), "{err}");
        };
        for max in [f64::INFINITY, f64::NAN, 1e-4] {
            refused(
                Settings { max, ..SETTINGS },
                "mu_max",
                "finite and at least the initial damping",
            );
        }
        for initial in [f64::INFINITY, f64::NAN, 0.0, -1.0, 1e-21] {
            refused(
                Settings {
                    initial,
                    ..SETTINGS
                },
                "mu_initial",
                "at least 1e-20",
            );
        }
        for decrease in [0.0, 1.0, f64::NAN, -0.1] {
            refused(
                Settings {
                    decrease,
                    ..SETTINGS
                },
                "mu_decrease",
                "between 0 and 1",
            );
        }
        for increase in [1.0, 0.5, f64::INFINITY, f64::NAN] {
            refused(
                Settings {
                    increase,
                    ..SETTINGS
                },
                "mu_increase",
                "above 1",
            );
        }
        // 1.5 would take 171 rejections from 1e-20 to 1e10; 2 takes 100.
        refused(
            Settings {
                increase: 1.5,
                ..SETTINGS
            },
            "mu_increase",
            "171 rejected steps in a row",
        );
        Settings {
            increase: 2.0,
            ..SETTINGS
        }
        .check()
        .unwrap();
        for max_iterations in [0, MAX_ITERATIONS + 1] {
            refused(
                Settings {
                    max_iterations,
                    ..SETTINGS
                },
                "max_iterations",
                "between 1 and 100000",
            );
        }
    }

    #[test]
    #[should_panic(expected = "unchecked settings: mu_max = inf")]
    fn minimise_refuses_unchecked_settings() {
        let mut problem = ExplicitJacobian::new(Inconsistent);
        let mut w = DVector::from_vec(vec![3.0]);
        let endless = Settings {
            max: f64::INFINITY,
            ..SETTINGS
        };
        minimise(&mut problem, &mut w, &endless);
    }

    #[test]
    fn stops_at_the_iteration_limit() {
        let mut problem = ExplicitJacobian::new(Rosenbrock);
        let mut w = DVector::from_vec(vec![-1.2, 1.0]);
        let limited = Settings {
            max_iterations: 2,
            ..SETTINGS
        };
        let report = minimise(&mut problem, &mut w, &limited);
        assert_eq!(report.stop, Stop::IterationLimit);
        assert_eq!(report.iterations(), 2);
    }
}
