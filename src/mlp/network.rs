//! The affordance network of Fig. 9: 9 binary inputs, 46 then 8 logistic units, one linear
//! output; its input encoding, Nguyen–Widrow initialisation, and the prediction rule that turns
//! its output into the tables the engines read.
//!
//! All 845 parameters live in one flat vector, layer by layer and unit by unit, each unit's
//! incoming weights in input order followed by its bias:
//!
//! ```text
//! [0, 460)    hidden layer 1: unit j (0..46) at 10·j: w[j][0..9] (inputs 0..9), then b[j]
//! [460, 836)  hidden layer 2: unit k (0..8) at 460 + 47·k: w[k][0..46] (layer-1 units), then b[k]
//! [836, 845)  output: v[0..8] (layer-2 units), then its bias
//! ```
//!
//! With the bias stored as the weight of a constant input 1, a layer's block of the Jacobian is
//! the product of one sensitivity and one (bias-extended) input per entry, which is what makes
//! the structured products in `fit` possible.

use super::Sample;
use crate::task::{ACTING_STATES, ACTIONS, FAILED, FINAL};
use rand_xoshiro::Xoshiro256PlusPlus;
use rand_xoshiro::rand_core::{Rng, SeedableRng};
use std::ops::Range;

/// Inputs: 6 bits of the state number, then 3 bits of the action's code.
pub const INPUTS: usize = 9;
/// Bits of the state number among the inputs (45 acting states need 6).
pub const STATE_BITS: usize = 6;
/// Bits of the action's Table III code among the inputs.
pub const ACTION_BITS: usize = 3;
/// Logistic units of the first hidden layer.
pub const HIDDEN_1: usize = 46;
/// Logistic units of the second hidden layer.
pub const HIDDEN_2: usize = 8;
/// Units per layer, inputs first.
pub const LAYERS: [usize; 4] = [INPUTS, HIDDEN_1, HIDDEN_2, 1];
/// Activation of each layer after the inputs, as the model file names them.
pub const ACTIVATIONS: [&str; 3] = ["logistic", "logistic", "linear"];
/// How a pair becomes the inputs, as the model file states it.
pub const ENCODING: &str = "inputs 0-5: state number, 6 bits LSB first; inputs 6-8: action's 3-bit Table III code, LSB first; each 0 or 1";

/// Parameters of one first-layer unit: its input weights and its bias.
pub const UNIT_1: usize = INPUTS + 1;
/// Parameters of one second-layer unit.
pub const UNIT_2: usize = HIDDEN_1 + 1;
/// Parameters of the output unit.
pub const UNIT_OUT: usize = HIDDEN_2 + 1;
pub const LAYER_1: Range<usize> = 0..HIDDEN_1 * UNIT_1;
pub const LAYER_2: Range<usize> = LAYER_1.end..LAYER_1.end + HIDDEN_2 * UNIT_2;
pub const OUTPUT: Range<usize> = LAYER_2.end..LAYER_2.end + UNIT_OUT;
/// All weights and biases: 9·46+46 + 46·8+8 + 8+1.
pub const PARAMETERS: usize = OUTPUT.end;

const _: () = assert!(PARAMETERS == 845);
const _: () = assert!(ACTING_STATES <= 1 << STATE_BITS && ACTIONS <= 1 << ACTION_BITS);

/// Output values at or above this threshold mean "afforded".
pub const AFFORDED_THRESHOLD: f64 = -0.5;

/// The network's inputs for a pair: bit `i` of the state number is input `i` (least significant
/// first), bit `i` of the action code is input `6 + i`.
pub fn encode_inputs(state: u8, action: u8) -> [f64; INPUTS] {
    std::array::from_fn(|i| {
        let bit = if i < STATE_BITS {
            state >> i
        } else {
            action >> (i - STATE_BITS)
        };
        (bit & 1) as f64
    })
}

/// The prediction rule of SPEC.md §3: −1 (not afforded) below −0.5, otherwise the output
/// rounded to the nearest integer. Values in [−0.5, 0) are afforded and read as state 0, even
/// −0.5 itself, which `f64::round` would send to −1. Out-of-range values are returned as they
/// are, so a check against the true effect counts them as wrong.
pub fn effect_of_output(output: f64) -> i32 {
    if output >= AFFORDED_THRESHOLD {
        (output.round() as i32).max(0)
    } else {
        -1
    }
}

/// The logistic sigmoid 1 / (1 + e^(−a)).
#[inline]
pub fn logistic(a: f64) -> f64 {
    1.0 / (1.0 + (-a).exp())
}

/// Every unit's value for one input: what the output and the Jacobian are computed from.
#[derive(Debug, Clone)]
pub struct Activations {
    pub hidden_1: [f64; HIDDEN_1],
    pub hidden_2: [f64; HIDDEN_2],
    pub output: f64,
}

/// The forward pass of the network with parameters `weights` (layout in the module docs).
pub fn activations(weights: &[f64], x: &[f64; INPUTS]) -> Activations {
    debug_assert_eq!(weights.len(), PARAMETERS);
    let layer_1 = &weights[LAYER_1];
    let hidden_1: [f64; HIDDEN_1] = std::array::from_fn(|j| {
        let unit = &layer_1[j * UNIT_1..(j + 1) * UNIT_1];
        logistic(unit[INPUTS] + dot(&unit[..INPUTS], x))
    });
    let layer_2 = &weights[LAYER_2];
    let hidden_2: [f64; HIDDEN_2] = std::array::from_fn(|k| {
        let unit = &layer_2[k * UNIT_2..(k + 1) * UNIT_2];
        logistic(unit[HIDDEN_1] + dot(&unit[..HIDDEN_1], &hidden_1))
    });
    let out = &weights[OUTPUT];
    let output = out[HIDDEN_2] + dot(&out[..HIDDEN_2], &hidden_2);
    Activations {
        hidden_1,
        hidden_2,
        output,
    }
}

/// Sensitivities of the residual `target − output` to each hidden unit's net input, by
/// backpropagation: Hagan and Menhaj's Marquardt sensitivities, which start from −1 at the
/// linear output unit instead of from the error.
pub fn residual_sensitivities(
    weights: &[f64],
    act: &Activations,
) -> ([f64; HIDDEN_1], [f64; HIDDEN_2]) {
    let out = &weights[OUTPUT];
    let layer_2 = &weights[LAYER_2];
    let delta_2: [f64; HIDDEN_2] = std::array::from_fn(|k| {
        let h = act.hidden_2[k];
        -out[k] * h * (1.0 - h)
    });
    let delta_1: [f64; HIDDEN_1] = std::array::from_fn(|j| {
        let back: f64 = (0..HIDDEN_2)
            .map(|k| layer_2[k * UNIT_2 + j] * delta_2[k])
            .sum();
        let h = act.hidden_1[j];
        h * (1.0 - h) * back
    });
    (delta_1, delta_2)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The network: its 845 parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    weights: Vec<f64>,
}

/// A uniform value in [0, 1) from the top 53 bits of a draw.
fn unit_interval(rng: &mut Xoshiro256PlusPlus) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

impl Network {
    /// A network with these parameters (layout in the module docs); `None` unless there are
    /// exactly 845.
    pub fn from_weights(weights: Vec<f64>) -> Option<Network> {
        (weights.len() == PARAMETERS).then_some(Network { weights })
    }

    /// Nguyen–Widrow initialisation, in the convention of the classic paper (Nguyen and Widrow,
    /// IJCNN 1990), not MATLAB's `initnw` (which draws in [−1, 1], rescales to the input ranges
    /// and spaces the biases evenly). For each hidden layer with `n` inputs and `h` units,
    /// β = 0.7·h^(1/n); each unit's `n` input weights are drawn uniform in [−0.5, 0.5), then the
    /// vector is scaled to norm β; its bias is drawn uniform in [−β, β). The output unit's 8
    /// weights and bias are drawn uniform in [−0.5, 0.5).
    ///
    /// Draws come from `Xoshiro256PlusPlus::seed_from_u64(seed)`, one per parameter in the
    /// parameter order (a unit's weights, then its bias), each turned into [0, 1) by its top 53
    /// bits. The same seed gives bit-identical weights.
    pub fn nguyen_widrow(seed: u64) -> Network {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut weights = vec![0.0; PARAMETERS];
        nguyen_widrow_layer(&mut rng, &mut weights[LAYER_1], INPUTS);
        nguyen_widrow_layer(&mut rng, &mut weights[LAYER_2], HIDDEN_1);
        for w in &mut weights[OUTPUT] {
            *w = unit_interval(&mut rng) - 0.5;
        }
        Network { weights }
    }

    /// The 845 parameters in the documented order.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The network's output for a pair.
    pub fn output(&self, state: u8, action: u8) -> f64 {
        activations(&self.weights, &encode_inputs(state, action)).output
    }

    /// The predicted effect of a pair: the next state's number, or −1 if not afforded.
    pub fn predicted_effect(&self, state: u8, action: u8) -> i32 {
        effect_of_output(self.output(state, action))
    }

    /// Bit `a` of `masks[s]` is set iff action `a` is predicted afforded in acting state `s`:
    /// the input of `Affordances::from_masks`.
    pub fn affordance_masks(&self) -> [u8; ACTING_STATES] {
        std::array::from_fn(|s| {
            (0..ACTIONS as u8)
                .filter(|&a| self.predicted_effect(s as u8, a) >= 0)
                .fold(0u8, |mask, a| mask | 1 << a)
        })
    }

    /// The predicted next state of every pair, shaped like `task::NEXT`: `FAILED` where the
    /// action is predicted not afforded. A rounded output above 45 names no state; it is read as
    /// the highest one, 45 (such a network is not an exact fit, see `wrong_pairs`).
    pub fn next_states(&self) -> [[u8; ACTIONS]; ACTING_STATES] {
        std::array::from_fn(|s| {
            std::array::from_fn(|a| match self.predicted_effect(s as u8, a as u8) {
                e if e < 0 => FAILED,
                e => e.min(FINAL as i32) as u8,
            })
        })
    }

    /// Samples whose predicted effect differs from the observed one.
    pub fn wrong_pairs(&self, samples: &[Sample]) -> usize {
        samples
            .iter()
            .filter(|s| self.predicted_effect(s.state, s.action) != s.effect as i32)
            .count()
    }
}

fn nguyen_widrow_layer(rng: &mut Xoshiro256PlusPlus, layer: &mut [f64], inputs: usize) {
    let units = layer.len() / (inputs + 1);
    let beta = nguyen_widrow_beta(inputs, units);
    for unit in layer.chunks_exact_mut(inputs + 1) {
        let (weights, bias) = unit.split_at_mut(inputs);
        for w in weights.iter_mut() {
            *w = unit_interval(rng) - 0.5;
        }
        let norm = dot(weights, weights).sqrt();
        for w in weights.iter_mut() {
            *w *= beta / norm;
        }
        bias[0] = beta * (2.0 * unit_interval(rng) - 1.0);
    }
}

/// The Nguyen–Widrow scale of a layer with `inputs` inputs and `units` units: 0.7·units^(1/inputs).
pub fn nguyen_widrow_beta(inputs: usize, units: usize) -> f64 {
    0.7 * (units as f64).powf(1.0 / inputs as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::task_samples;

    #[test]
    fn inputs_are_the_state_then_the_action_bits_lsb_first() {
        let x = encode_inputs(0b101100, 0b011);
        assert_eq!(x, [0., 0., 1., 1., 0., 1., 1., 1., 0.]);
        // Every acting pair has its own code.
        let mut codes: Vec<[u64; INPUTS]> = task_samples()
            .iter()
            .map(|s| encode_inputs(s.state, s.action).map(|v| v.to_bits()))
            .collect();
        codes.sort();
        codes.dedup();
        assert_eq!(codes.len(), ACTING_STATES * ACTIONS);
    }

    #[test]
    fn prediction_rule_thresholds_and_rounds() {
        assert_eq!(effect_of_output(-0.5000001), -1);
        assert_eq!(effect_of_output(-0.5), 0);
        assert_eq!(effect_of_output(-0.2), 0);
        assert_eq!(effect_of_output(12.49), 12);
        assert_eq!(effect_of_output(12.5), 13);
        assert_eq!(effect_of_output(-7.0), -1);
        assert_eq!(effect_of_output(f64::NAN), -1);
        assert_eq!(effect_of_output(47.2), 47);
    }

    #[test]
    fn nguyen_widrow_weights_have_norm_beta_and_biases_lie_within_it() {
        for seed in [0, 1, 99, u64::MAX] {
            let net = Network::nguyen_widrow(seed);
            let w = net.weights();
            for (range, inputs, units) in
                [(LAYER_1, INPUTS, HIDDEN_1), (LAYER_2, HIDDEN_1, HIDDEN_2)]
            {
                let beta = nguyen_widrow_beta(inputs, units);
                assert_eq!(beta, 0.7 * (units as f64).powf(1.0 / inputs as f64));
                let layer = &w[range];
                assert_eq!(layer.len(), units * (inputs + 1));
                for unit in layer.chunks_exact(inputs + 1) {
                    let norm = dot(&unit[..inputs], &unit[..inputs]).sqrt();
                    assert!((norm - beta).abs() < 1e-12, "norm {norm}, β {beta}");
                    assert!((-beta..=beta).contains(&unit[inputs]));
                }
            }
            assert!(w[OUTPUT].iter().all(|v| (-0.5..0.5).contains(v)));
        }
        // β of the two layers: 0.7·46^(1/9) and 0.7·8^(1/46).
        assert!((nguyen_widrow_beta(9, 46) - 1.0711).abs() < 1e-4);
        assert!((nguyen_widrow_beta(46, 8) - 0.7324).abs() < 1e-4);
    }

    #[test]
    fn same_seed_gives_bit_identical_weights() {
        let bits = |seed| -> Vec<u64> {
            Network::nguyen_widrow(seed)
                .weights()
                .iter()
                .map(|w| w.to_bits())
                .collect()
        };
        assert_eq!(bits(5), bits(5));
        assert_ne!(bits(5), bits(6));
    }

    #[test]
    fn masks_and_next_states_follow_the_prediction_rule() {
        let net = Network::nguyen_widrow(3);
        let masks = net.affordance_masks();
        let next = net.next_states();
        for s in 0..ACTING_STATES as u8 {
            for a in 0..ACTIONS as u8 {
                let out = net.output(s, a);
                let afforded = out >= AFFORDED_THRESHOLD;
                assert_eq!(masks[s as usize] >> a & 1 == 1, afforded);
                let n = next[s as usize][a as usize];
                if afforded {
                    assert_eq!(n as f64, out.round().clamp(0.0, 45.0));
                } else {
                    assert_eq!(n, FAILED);
                }
            }
        }
    }
}
