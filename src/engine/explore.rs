//! How the student picks its action: the exploration rules (ε-greedy, softmax, VDBE and
//! VDBE-softmax), and Advise's policy shaping (Griffith et al., NeurIPS 2013) on top of any of
//! them. Every formula is written once here, in f32 operations in a fixed order, with one
//! `exp_f32` of our own instead of the platform's `exp`: the scalar reference uses these
//! functions, and the vector kernels do the same operations lane by lane, so every engine
//! gives the same bits.
//!
//! Draws: the exploration coin comes from the high 32 bits of the choice draw `x`, the pick
//! (a uniform index, or the uniform of a weighted draw) from its low 32 bits.

use crate::rng::{Chance, high, low, pick_index, unit_f32};
use crate::task::ACTIONS;

/// The exploration rule and its parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Exploration {
    /// A random allowed action with probability ε, else the greedy one.
    EGreedy { epsilon: f64 },
    /// Boltzmann: P(a) ∝ exp(Q(s, a) / τ) over the allowed actions.
    Softmax { tau: f64 },
    /// Tokic (2010): a per-state ε(s) that follows the value differences of the updates.
    Vdbe { sigma: f64, epsilon0: f64 },
    /// Tokic & Palm (2011): VDBE whose exploratory action is drawn by softmax (τ = 1) over
    /// the row mapped to [−1, 1].
    VdbeSoftmax { sigma: f64, epsilon0: f64 },
}

/// The rules' names, as parameters spell them.
pub const EXPLORATIONS: &[&str] = &["egreedy", "softmax", "vdbe", "vdbe-softmax"];

/// An exploration rule without its parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub enum ExplorationKind {
    #[default]
    EGreedy,
    Softmax,
    Vdbe,
    VdbeSoftmax,
}

impl ExplorationKind {
    pub const ALL: [ExplorationKind; 4] = [
        ExplorationKind::EGreedy,
        ExplorationKind::Softmax,
        ExplorationKind::Vdbe,
        ExplorationKind::VdbeSoftmax,
    ];

    pub const fn name(self) -> &'static str {
        match self {
            ExplorationKind::EGreedy => "egreedy",
            ExplorationKind::Softmax => "softmax",
            ExplorationKind::Vdbe => "vdbe",
            ExplorationKind::VdbeSoftmax => "vdbe-softmax",
        }
    }

    pub fn from_name(name: &str) -> Option<ExplorationKind> {
        ExplorationKind::ALL.into_iter().find(|k| k.name() == name)
    }

    pub const fn is_vdbe(self) -> bool {
        matches!(self, ExplorationKind::Vdbe | ExplorationKind::VdbeSoftmax)
    }
}

impl Exploration {
    pub const fn name(self) -> &'static str {
        match self {
            Exploration::EGreedy { .. } => "egreedy",
            Exploration::Softmax { .. } => "softmax",
            Exploration::Vdbe { .. } => "vdbe",
            Exploration::VdbeSoftmax { .. } => "vdbe-softmax",
        }
    }

    /// Whether the rule keeps a per-state ε(s).
    pub const fn is_vdbe(self) -> bool {
        matches!(
            self,
            Exploration::Vdbe { .. } | Exploration::VdbeSoftmax { .. }
        )
    }
}

/// What one state's action choice reads: the student's values of the allowed actions, in code
/// order, and their codes.
#[derive(Debug, Clone, Copy)]
pub struct Row<'a> {
    pub values: &'a [f32],
    pub actions: &'a [u8],
}

/// The per-experiment constants of the rules, as f32 once (computed in f64 from the
/// parameters, then rounded).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rule {
    pub exploration: Exploration,
    /// ε-greedy's coin.
    pub explore: Chance,
    /// ε of ε-greedy as f64, for Advise's per-state πQ constants.
    pub epsilon: f64,
    /// `(1/τ) as f32` for softmax; 1 for vdbe-softmax.
    pub inv_tau: f32,
    /// `(1/σ) as f32` for VDBE.
    pub inv_sigma: f32,
    /// VDBE's ε(s) at the start of a run.
    pub epsilon0: f32,
}

impl Rule {
    pub fn new(exploration: Exploration) -> Rule {
        let (epsilon, inv_tau, inv_sigma, epsilon0) = match exploration {
            Exploration::EGreedy { epsilon } => (epsilon, 1.0, 1.0, 0.0),
            Exploration::Softmax { tau } => (0.0, (1.0 / tau) as f32, 1.0, 0.0),
            Exploration::Vdbe { sigma, epsilon0 }
            | Exploration::VdbeSoftmax { sigma, epsilon0 } => {
                (0.0, 1.0, (1.0 / sigma) as f32, epsilon0 as f32)
            }
        };
        Rule {
            exploration,
            explore: Chance::new(epsilon),
            epsilon,
            inv_tau,
            inv_sigma,
            epsilon0,
        }
    }
}

/// The top 24 bits of the low half of a draw as a uniform value in [0, 1).
#[inline(always)]
pub fn unit_low(x: u64) -> f32 {
    (low(x) >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

pub const LOG2E: f32 = std::f32::consts::LOG2_E;
pub const LN2_HI: f32 = 0.693_145_75;
pub const LN2_LO: f32 = 1.428_606_8e-6;
/// 1.5 · 2²³: adding and subtracting it rounds to the nearest integer (ties to even).
pub const ROUNDER: f32 = 12_582_912.0;
/// Below this exp_f32 is 0, above `EXP_HIGH` +∞.
pub const EXP_LOW: f32 = -87.0;
pub const EXP_HIGH: f32 = 88.0;
/// The polynomial of e^r on [−ln 2 / 2, ln 2 / 2] (Cephes' expf), highest degree first.
pub const EXP_POLY: [f32; 6] = [
    1.987_569_2e-4,
    1.398_199_9e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    1.666_666_5e-1,
    0.5,
];

/// e^x in f32, by one fixed sequence of operations that the vector kernels repeat lane by lane
/// (no platform `exp`, whose last bits differ between libraries): x = n ln 2 + r with n the
/// nearest integer to x / ln 2 (Cody–Waite split of ln 2), e^r by a degree-7 polynomial,
/// then the exponent. 0 below −87, +∞ above 88; accurate to about 2 ulp in between. Inputs are
/// never NaN.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    let xc = x.clamp(EXP_LOW, EXP_HIGH);
    let n = (xc * LOG2E + ROUNDER) - ROUNDER;
    let r = (xc - n * LN2_HI) - n * LN2_LO;
    let mut p = EXP_POLY[0];
    for &c in &EXP_POLY[1..] {
        p = p * r + c;
    }
    let y = (p * (r * r) + r) + 1.0;
    let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
    let e = y * scale;
    if x < EXP_LOW {
        0.0
    } else if x > EXP_HIGH {
        f32::INFINITY
    } else {
        e
    }
}

/// argmax over the row, ties to the first (lowest code); 0 for an empty row.
#[inline(always)]
pub fn greedy_index(values: &[f32]) -> usize {
    let mut best = 0;
    for (k, &v) in values.iter().enumerate().skip(1) {
        if v > values[best] {
            best = k;
        }
    }
    best
}

/// The first index whose running sum of `weights` exceeds `u * total`, else the last: one
/// weighted draw. The running sums are f32 additions in index order from 0.
#[inline(always)]
pub fn weighted_pick(weights: &[f32], u: f32) -> usize {
    let total = weights.iter().fold(0.0f32, |sum, &w| sum + w);
    let t = u * total;
    let mut sum = 0.0f32;
    for (k, &w) in weights.iter().enumerate() {
        sum += w;
        if t < sum {
            return k;
        }
    }
    weights.len().saturating_sub(1)
}

/// Softmax weights e_b = exp_f32((v_b − max v) * inv_tau), unnormalised.
#[inline(always)]
pub fn softmax_weights(values: &[f32], inv_tau: f32, out: &mut [f32; ACTIONS]) {
    let m = values.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    for (e, &v) in out.iter_mut().zip(values) {
        *e = exp_f32((v - m) * inv_tau);
    }
}

/// VDBE-softmax's values: the row mapped linearly so that its minimum is −1 and its maximum 1
/// (all 0 when they are equal).
#[inline(always)]
pub fn spread_to_unit(values: &[f32], out: &mut [f32; ACTIONS]) {
    let lo = values.iter().fold(f32::INFINITY, |m, &v| m.min(v));
    let hi = values.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    let span = hi - lo;
    for (o, &v) in out.iter_mut().zip(values) {
        *o = if span == 0.0 {
            0.0
        } else {
            ((v - lo) / span) * 2.0 - 1.0
        };
    }
}

/// The action the exploration rule picks in a state, from draw `x`; `epsilon` is VDBE's ε(s)
/// (ignored by the others). Returns the index into the row.
pub fn choose(rule: &Rule, row: Row, epsilon: f32, x: u64) -> usize {
    let n = row.values.len();
    let random = || pick_index(low(x), n as u32) as usize;
    let mut w = [0f32; ACTIONS];
    match rule.exploration {
        Exploration::EGreedy { .. } => {
            if rule.explore.hits(high(x)) {
                random()
            } else {
                greedy_index(row.values)
            }
        }
        Exploration::Softmax { .. } => {
            softmax_weights(row.values, rule.inv_tau, &mut w);
            weighted_pick(&w[..n], unit_low(x))
        }
        Exploration::Vdbe { .. } => {
            if unit_f32(x) < epsilon {
                random()
            } else {
                greedy_index(row.values)
            }
        }
        Exploration::VdbeSoftmax { .. } => {
            if unit_f32(x) < epsilon {
                let mut v = [0f32; ACTIONS];
                spread_to_unit(row.values, &mut v);
                softmax_weights(&v[..n], 1.0, &mut w);
                weighted_pick(&w[..n], unit_low(x))
            } else {
                greedy_index(row.values)
            }
        }
    }
}

/// VDBE's new ε(s) after an update of Q(s, ·) with TD error `delta`:
/// f = (1 − g) / (1 + g), g = e^{−|α δ| / σ}; ε ← d f + (1 − d) ε with d = 1 / n(s); an ε
/// below `VDBE_FLOOR` becomes 0.
#[inline(always)]
pub fn vdbe_update(epsilon: f32, alpha: f32, delta: f32, inv_sigma: f32, d: f32, omd: f32) -> f32 {
    let g = exp_f32(-(alpha * delta).abs() * inv_sigma);
    let f = (1.0 - g) / (1.0 + g);
    let e = d * f + omd * epsilon;
    if VDBE_FLOOR > e { 0.0 } else { e }
}

/// 2⁻⁶⁴: VDBE's ε(s) below it is 0. Once Q(s, ·) has converged (δ = 0, f = 0), ε(s) shrinks
/// by 1 − d per update; without a floor it would pass through the subnormal floats, whose
/// arithmetic costs a processor a hundred times a normal operation, before reaching 0. The
/// floor changes a choice only where the coin's uniform draw (a multiple of 2⁻²⁴) is exactly 0.
pub const VDBE_FLOOR: f32 = f32::from_bits((127 - 64) << 23);

/// VDBE's per-state weight d = 1/n(s) and 1 − d, as f32 from f64.
pub fn vdbe_weights(n: usize) -> (f32, f32) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let d = 1.0 / n as f64;
    (d as f32, (1.0 - d) as f32)
}

/// Advise's feedback policy πF(a) = Ĉ^Δ / (Ĉ^Δ + (1 − Ĉ)^Δ), computed as
/// 1 / (1 + ((1 − Ĉ)/Ĉ)^Δ) = 1 / (1 + e^{Δ ln((1 − Ĉ)/Ĉ)}) so that large |Δ| gives 0 or 1,
/// never NaN. `ln_ratio` is `(ln((1 − Ĉ)/Ĉ)) as f32`.
#[inline(always)]
pub fn feedback_weight(delta: i32, ln_ratio: f32) -> f32 {
    1.0 / (1.0 + exp_f32(delta as f32 * ln_ratio))
}

/// Advise's constants: Ĉ = 1 is used as 1 − 10⁻⁶ (a finite ratio).
pub fn advise_ln_ratio(assumed_consistency: f64) -> f32 {
    let c = assumed_consistency.min(1.0 - 1e-6);
    ((1.0 - c) / c).ln() as f32
}

/// The exploration rule's own distribution πQ over a row, unnormalised where that does not
/// change the draw (ε-greedy and VDBE use the per-state constants; softmax its weights).
/// `base_top` are ε-greedy's (ε / n, ε / n + 1 − ε) for this state.
pub fn exploration_weights(
    rule: &Rule,
    row: Row,
    epsilon: f32,
    base_top: (f32, f32),
    out: &mut [f32; ACTIONS],
) {
    let n = row.values.len();
    match rule.exploration {
        Exploration::EGreedy { .. } => {
            let g = greedy_index(row.values);
            for (k, w) in out.iter_mut().enumerate().take(n) {
                *w = if k == g { base_top.1 } else { base_top.0 };
            }
        }
        Exploration::Softmax { .. } => softmax_weights(row.values, rule.inv_tau, out),
        Exploration::Vdbe { .. } => {
            let g = greedy_index(row.values);
            let base = epsilon * (1.0 / n as f64) as f32;
            let top = base + (1.0 - epsilon);
            for (k, w) in out.iter_mut().enumerate().take(n) {
                *w = if k == g { top } else { base };
            }
        }
        Exploration::VdbeSoftmax { .. } => {
            let g = greedy_index(row.values);
            let mut v = [0f32; ACTIONS];
            spread_to_unit(row.values, &mut v);
            let mut e = [0f32; ACTIONS];
            softmax_weights(&v[..n], 1.0, &mut e);
            let total = e[..n].iter().fold(0.0f32, |s, &w| s + w);
            for (k, w) in out.iter_mut().enumerate().take(n) {
                let greedy = if k == g { 1.0 } else { 0.0 };
                *w = epsilon * (e[k] / total) + (1.0 - epsilon) * greedy;
            }
        }
    }
}

/// ε-greedy's πQ constants of a state with `n` allowed actions: (ε / n, ε / n + 1 − ε).
pub fn egreedy_base_top(epsilon: f64, n: usize) -> (f32, f32) {
    if n == 0 {
        return (0.0, 0.0);
    }
    let base = epsilon / n as f64;
    (base as f32, (base + (1.0 - epsilon)) as f32)
}

/// Advise's choice: π(a) ∝ πQ(a) · πF(a) over the row, one weighted draw from `unit_low(x)`;
/// if every product is 0, from πQ alone. `deltas` are Δ(s, a) of the row's actions.
pub fn advise_choose(
    rule: &Rule,
    row: Row,
    epsilon: f32,
    base_top: (f32, f32),
    deltas: &[i32],
    ln_ratio: f32,
    x: u64,
) -> usize {
    let n = row.values.len();
    let mut q = [0f32; ACTIONS];
    exploration_weights(rule, row, epsilon, base_top, &mut q);
    let mut w = [0f32; ACTIONS];
    for k in 0..n {
        w[k] = q[k] * feedback_weight(deltas[k], ln_ratio);
    }
    let total = w[..n].iter().fold(0.0f32, |s, &v| s + v);
    let u = unit_low(x);
    if total == 0.0 {
        weighted_pick(&q[..n], u)
    } else {
        weighted_pick(&w[..n], u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_f32_is_close_to_exp_and_saturates_without_nan() {
        let mut worst = 0f64;
        let mut x = -87.0f32;
        while x <= 88.0 {
            let got = exp_f32(x) as f64;
            let want = (x as f64).exp();
            worst = worst.max(((got - want) / want).abs());
            x += 0.013;
        }
        assert!(worst < 4e-7, "relative error {worst}");
        assert_eq!(exp_f32(0.0), 1.0);
        assert_eq!(exp_f32(-0.0), 1.0);
        assert_eq!(exp_f32(-1e30), 0.0);
        assert_eq!(exp_f32(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp_f32(1e30), f32::INFINITY);
        assert_eq!(exp_f32(f32::INFINITY), f32::INFINITY);
    }

    fn probabilities(rule: &Rule, values: &[f32]) -> Vec<f64> {
        let actions: Vec<u8> = (0..values.len() as u8).collect();
        let row = Row {
            values,
            actions: &actions,
        };
        // Exhaust the pick bits on a fine grid of the low word (the coin is unused).
        let mut counts = vec![0u64; values.len()];
        let steps = 1u64 << 16;
        for i in 0..steps {
            let x = (i << 16) | 0x8000;
            counts[choose(rule, row, 0.0, x)] += 1;
        }
        counts.iter().map(|&c| c as f64 / steps as f64).collect()
    }

    #[test]
    fn softmax_probabilities_on_a_known_row() {
        let rule = Rule::new(Exploration::Softmax { tau: 0.5 });
        let values = [0.0f32, 0.5, 1.0];
        let e: Vec<f64> = values.iter().map(|&v| (v as f64 / 0.5).exp()).collect();
        let total: f64 = e.iter().sum();
        for (p, e) in probabilities(&rule, &values).iter().zip(&e) {
            assert!((p - e / total).abs() < 1e-4, "{p} vs {}", e / total);
        }
        // Very large and very negative values: no overflow, no NaN; the largest dominates.
        let p = probabilities(&rule, &[1e30, -1e30, 1e30 - 1e24, 3.0]);
        assert!(p.iter().all(|p| p.is_finite()));
        assert_eq!(p[1], 0.0);
        assert_eq!(p[3], 0.0);
        assert!((p[0] + p[2] - 1.0).abs() < 1e-9);
        // τ → 0 is greedy, ties to the lowest code.
        let cold = Rule::new(Exploration::Softmax { tau: 1e-30 });
        assert_eq!(probabilities(&cold, &[0.1, 0.3, 0.2]), [0.0, 1.0, 0.0]);
        let p = probabilities(&cold, &[0.3, 0.3, 0.2]);
        assert!((p[0] - 0.5).abs() < 1e-3 && (p[1] - 0.5).abs() < 1e-3);
    }

    #[test]
    fn vdbe_epsilon_after_a_known_sequence_of_td_errors() {
        // α = 0.5, σ = 1, n = 4 (d = 0.25): from ε = 1, δ = 0 then δ = 2.
        let (d, omd) = vdbe_weights(4);
        assert_eq!((d, omd), (0.25, 0.75));
        let e1 = vdbe_update(1.0, 0.5, 0.0, 1.0, d, omd);
        assert_eq!(e1, 0.75); // f = 0: ε ← 0.75 ε
        let e2 = vdbe_update(e1, 0.5, 2.0, 1.0, d, omd);
        let f = (1.0 - (-1.0f64).exp()) / (1.0 + (-1.0f64).exp());
        let want = 0.25 * f + 0.75 * 0.75;
        assert!((e2 as f64 - want).abs() < 1e-6, "{e2} vs {want}");
        // A negative δ counts by its size.
        assert_eq!(
            vdbe_update(e1, 0.5, -2.0, 1.0, d, omd),
            vdbe_update(e1, 0.5, 2.0, 1.0, d, omd)
        );
    }

    #[test]
    fn vdbe_epsilon_of_a_converged_state_falls_to_zero_without_subnormals() {
        // δ = 0 from now on: ε ← (1 − d) ε, geometrically, until the floor makes it 0.
        for n in [2, 3, 8] {
            let (d, omd) = vdbe_weights(n);
            let mut e = 1.0f32;
            let mut updates = 0;
            while e != 0.0 {
                let next = vdbe_update(e, 0.1, 0.0, 1.0, d, omd);
                assert!(next.is_normal() || next == 0.0, "n {n}: {next:e}");
                assert!(next == 0.0 || next >= VDBE_FLOOR);
                // Above the floor, the plain formula.
                if next != 0.0 {
                    assert_eq!(next, d * 0.0 + omd * e);
                } else {
                    assert!(omd * e < VDBE_FLOOR);
                }
                e = next;
                updates += 1;
                assert!(updates < 1000);
            }
        }
        assert_eq!(VDBE_FLOOR, 2f32.powi(-64));
    }

    #[test]
    fn advise_policy_on_a_known_delta() {
        // Ĉ = 0.8: πF(Δ) = 0.8^Δ / (0.8^Δ + 0.2^Δ).
        let ln_ratio = advise_ln_ratio(0.8);
        for delta in [-3i32, -1, 0, 1, 2, 5] {
            let want = 0.8f64.powi(delta) / (0.8f64.powi(delta) + 0.2f64.powi(delta));
            let got = feedback_weight(delta, ln_ratio) as f64;
            assert!((got - want).abs() < 1e-6, "Δ = {delta}: {got} vs {want}");
        }
        // Huge |Δ| neither overflows nor underflows to NaN.
        assert_eq!(feedback_weight(i32::MAX, ln_ratio), 1.0);
        assert_eq!(feedback_weight(i32::MIN, ln_ratio), 0.0);
        assert!(advise_ln_ratio(1.0).is_finite());
        // With ε-greedy (ε = 0.3, n = 3, greedy = 0) and Δ = (0, 2, -1):
        // π ∝ (0.8 · 0.5, 0.1 · 16/17, 0.1 · 0.2).
        let rule = Rule::new(Exploration::EGreedy { epsilon: 0.3 });
        let values = [0.9f32, 0.1, 0.2];
        let actions = [0u8, 1, 2];
        let row = Row {
            values: &values,
            actions: &actions,
        };
        let base_top = egreedy_base_top(0.3, 3);
        let deltas = [0, 2, -1];
        let w = [0.8 * 0.5, 0.1 * (0.64 / 0.68), 0.1 * 0.2];
        let total: f64 = w.iter().sum();
        let mut counts = [0u64; 3];
        let steps = 1u64 << 16;
        for i in 0..steps {
            let x = (i << 16) | 0x8000;
            counts[advise_choose(&rule, row, 0.0, base_top, &deltas, ln_ratio, x)] += 1;
        }
        for k in 0..3 {
            let p = counts[k] as f64 / steps as f64;
            assert!(
                (p - w[k] / total).abs() < 1e-4,
                "{k}: {p} vs {}",
                w[k] / total
            );
        }
        // Every action labelled wrong beyond saturation: πQ alone decides.
        let all_wrong = [i32::MIN; 3];
        let x = 0x0000_0000_0000_8000;
        assert_eq!(
            advise_choose(&rule, row, 0.0, base_top, &all_wrong, ln_ratio, x),
            weighted_pick(&[0.8, 0.1, 0.1], unit_low(x))
        );
    }

    #[test]
    fn weighted_pick_takes_the_last_when_rounding_reaches_the_total() {
        assert_eq!(weighted_pick(&[1.0, 1.0], 0.0), 0);
        assert_eq!(weighted_pick(&[1.0, 1.0], 0.5), 1);
        assert_eq!(weighted_pick(&[0.0, 0.0, 0.0], 0.9), 2);
        assert_eq!(weighted_pick(&[1.0, 0.0], 1.0 - f32::EPSILON / 2.0), 0);
    }
}
