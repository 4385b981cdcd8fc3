//! The affordance network of Fig. 9 in its two encodings: the inputs a pair becomes, the layout
//! and activations of the 46 and 8 hidden units, Nguyen–Widrow initialisation, and the
//! prediction rule that turns the output into the tables the engines read.
//!
//! - `binary` (SPEC.md §3, the default): 9 inputs, the state number's 6 bits and the action
//!   code's 3 bits (0 or 1); logistic hidden units; the output is the next state's number itself,
//!   −1 when the action is not afforded.
//! - `scaled` (the authors' network, SPEC.md §2b): 2 inputs, the state number s and the action
//!   code a each mapped linearly to [−1, 1] (2s/45 − 1, 2a/7 − 1); tanh hidden units; the output
//!   is the next state n scaled the same way, y = (n + 1)/23 − 1 (n = −1: not afforded).
//!
//! All parameters live in one flat vector, layer by layer and unit by unit, each unit's incoming
//! weights in input order followed by its bias. With `n` inputs (9 or 2):
//!
//! ```text
//! [0, 46·(n+1))   hidden layer 1: unit j at (n+1)·j: w[j][0..n] (the inputs), then b[j]
//! then 8·47       hidden layer 2: unit k at 47·k of the block: w[k][0..46] (layer-1 units), b[k]
//! then 9          output: v[0..8] (layer-2 units), then its bias
//! ```
//!
//! 845 parameters for `binary`, 523 for `scaled`. With the bias stored as the weight of a
//! constant input 1, a layer's block of the Jacobian is the product of one sensitivity and one
//! (bias-extended) input per entry, which is what makes the structured products in `fit`
//! possible.

use super::{NOT_AFFORDED, Sample};
use crate::task::{ACTING_STATES, ACTIONS, FAILED, FINAL};
use rand_xoshiro::Xoshiro256PlusPlus;
use rand_xoshiro::rand_core::{Rng, SeedableRng};
use std::ops::Range;

/// Units of the first hidden layer (both encodings).
pub const HIDDEN_1: usize = 46;
/// Units of the second hidden layer (both encodings).
pub const HIDDEN_2: usize = 8;
/// Parameters of one second-layer unit: its 46 input weights and its bias.
pub const UNIT_2: usize = HIDDEN_1 + 1;
/// Parameters of the output unit.
pub const UNIT_OUT: usize = HIDDEN_2 + 1;
/// Bits of the state number among the binary inputs (45 acting states need 6).
pub const STATE_BITS: usize = 6;
/// Bits of the action's Table III code among the binary inputs.
pub const ACTION_BITS: usize = 3;

const _: () = assert!(ACTING_STATES <= 1 << STATE_BITS && ACTIONS <= 1 << ACTION_BITS);

/// Binary output values at or above this threshold mean "afforded".
pub const AFFORDED_THRESHOLD: f64 = -0.5;

/// A unit's activation function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Activation {
    /// 1 / (1 + e^(−a)).
    Logistic,
    /// tanh(a).
    Tanh,
    /// a itself (the output unit).
    Linear,
}

impl Activation {
    pub const ALL: [Activation; 3] = [Activation::Logistic, Activation::Tanh, Activation::Linear];

    /// The name a model file gives it.
    pub const fn name(self) -> &'static str {
        match self {
            Activation::Logistic => "logistic",
            Activation::Tanh => "tanh",
            Activation::Linear => "linear",
        }
    }

    pub fn from_name(name: &str) -> Option<Activation> {
        Activation::ALL.into_iter().find(|a| a.name() == name)
    }

    /// The unit's value for net input `a`.
    #[inline]
    pub fn value(self, a: f64) -> f64 {
        match self {
            Activation::Logistic => logistic(a),
            Activation::Tanh => a.tanh(),
            Activation::Linear => a,
        }
    }

    /// The derivative at the net input whose value is `value`: σ(1 − σ), 1 − tanh², 1. Written
    /// in the value so backpropagation needs only the forward pass.
    #[inline]
    pub fn slope_at_value(self, value: f64) -> f64 {
        match self {
            Activation::Logistic => value * (1.0 - value),
            Activation::Tanh => 1.0 - value * value,
            Activation::Linear => 1.0,
        }
    }
}

/// The logistic sigmoid 1 / (1 + e^(−a)).
#[inline]
pub fn logistic(a: f64) -> f64 {
    1.0 / (1.0 + (-a).exp())
}

/// How a (state, action) pair becomes the network's inputs, and its output the next state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Encoding {
    /// SPEC.md §3: 9 binary inputs, logistic units, the next state's number as the output. The
    /// default (`TrainConfig::default`).
    Binary,
    /// SPEC.md §2b: 2 inputs scaled to [−1, 1], tanh units, the output scaled to [−1, 1].
    Scaled,
}

/// The scaled output per state: y = (n + 1)/23 − 1 maps the effects −1..=45 onto [−1, 1].
const STATES_PER_OUTPUT_UNIT: f64 = (FINAL as f64 + 1.0) / 2.0;

impl Encoding {
    pub const ALL: [Encoding; 2] = [Encoding::Binary, Encoding::Scaled];

    /// The name `--encoding` takes.
    pub const fn name(self) -> &'static str {
        match self {
            Encoding::Binary => "binary",
            Encoding::Scaled => "scaled",
        }
    }

    pub fn from_name(name: &str) -> Option<Encoding> {
        Encoding::ALL.into_iter().find(|e| e.name() == name)
    }

    /// The encoding in words, as a model file records it; a reader refuses any it does not know.
    /// The binary one is the text of the first model files, which therefore still load.
    pub const fn description(self) -> &'static str {
        match self {
            Encoding::Binary => {
                "inputs 0-5: state number, 6 bits LSB first; inputs 6-8: action's 3-bit Table III code, LSB first; each 0 or 1"
            }
            Encoding::Scaled => {
                "input 0: state number s as 2s/45 - 1; input 1: action's Table III code a as 2a/7 - 1; output: next state n (-1 = not afforded) as (n + 1)/23 - 1, read as round((y + 1) * 23 - 1)"
            }
        }
    }

    pub fn from_description(text: &str) -> Option<Encoding> {
        Encoding::ALL.into_iter().find(|e| e.description() == text)
    }

    /// The network this encoding feeds.
    pub const fn layout(self) -> Layout {
        match self {
            Encoding::Binary => Layout {
                inputs: STATE_BITS + ACTION_BITS,
                hidden: Activation::Logistic,
            },
            Encoding::Scaled => Layout {
                inputs: 2,
                hidden: Activation::Tanh,
            },
        }
    }

    /// The range every input lies in.
    pub const fn input_range(self) -> (f64, f64) {
        match self {
            Encoding::Binary => (0.0, 1.0),
            Encoding::Scaled => (-1.0, 1.0),
        }
    }

    /// The network's inputs for a pair. Binary: bit `i` of the state number is input `i` (least
    /// significant first), bit `i` of the action code is input `6 + i`. Scaled: 2s/45 − 1 and
    /// 2a/7 − 1.
    pub fn inputs(self, state: u8, action: u8) -> Vec<f64> {
        match self {
            Encoding::Binary => (0..STATE_BITS + ACTION_BITS)
                .map(|i| {
                    let bit = if i < STATE_BITS {
                        state >> i
                    } else {
                        action >> (i - STATE_BITS)
                    };
                    (bit & 1) as f64
                })
                .collect(),
            Encoding::Scaled => vec![
                2.0 * state as f64 / FINAL as f64 - 1.0,
                2.0 * action as f64 / (ACTIONS - 1) as f64 - 1.0,
            ],
        }
    }

    /// The output the network is trained to give for `effect` (a next state, or −1).
    pub fn target(self, effect: i32) -> f64 {
        match self {
            Encoding::Binary => effect as f64,
            Encoding::Scaled => (effect as f64 + 1.0) / STATES_PER_OUTPUT_UNIT - 1.0,
        }
    }

    /// The predicted effect of an output: the next state's number, or −1 (`NOT_AFFORDED`).
    /// Values that name no state (above 45, or below −1 for `scaled`) are returned as they are,
    /// so a check against the true effect counts them as wrong.
    ///
    /// Binary (SPEC.md §3): −1 below −0.5, otherwise the output rounded. Values in [−0.5, 0) are
    /// afforded and read as state 0, even −0.5 itself, which `f64::round` would send to −1.
    /// Scaled (SPEC.md §2b): round((y + 1)·23 − 1), halves away from zero. A NaN output is −1 in
    /// both.
    pub fn effect_of_output(self, output: f64) -> i32 {
        match self {
            Encoding::Binary if output >= AFFORDED_THRESHOLD => (output.round() as i32).max(0),
            Encoding::Binary => NOT_AFFORDED as i32,
            Encoding::Scaled if output.is_nan() => NOT_AFFORDED as i32,
            Encoding::Scaled => ((output + 1.0) * STATES_PER_OUTPUT_UNIT - 1.0).round() as i32,
        }
    }

    /// How much the output changes per state number: 1 for `binary`, 1/23 for `scaled`. A mean
    /// squared error in states² is the output's one divided by the square of this.
    pub const fn output_per_state(self) -> f64 {
        match self {
            Encoding::Binary => 1.0,
            Encoding::Scaled => 1.0 / STATES_PER_OUTPUT_UNIT,
        }
    }
}

/// The layer structure of a network: `inputs`, 46 and 8 units with activation `hidden`, one
/// linear output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub inputs: usize,
    pub hidden: Activation,
}

impl Layout {
    /// Units per layer, inputs first.
    pub const fn units(&self) -> [usize; 4] {
        [self.inputs, HIDDEN_1, HIDDEN_2, 1]
    }

    /// Activation of each layer after the inputs.
    pub const fn activations(&self) -> [Activation; 3] {
        [self.hidden, self.hidden, Activation::Linear]
    }

    /// Parameters of one first-layer unit: its input weights and its bias.
    pub const fn unit_1(&self) -> usize {
        self.inputs + 1
    }

    pub const fn layer_1(&self) -> Range<usize> {
        0..HIDDEN_1 * self.unit_1()
    }

    pub const fn layer_2(&self) -> Range<usize> {
        let start = self.layer_1().end;
        start..start + HIDDEN_2 * UNIT_2
    }

    pub const fn output(&self) -> Range<usize> {
        let start = self.layer_2().end;
        start..start + UNIT_OUT
    }

    /// All weights and biases.
    pub const fn parameters(&self) -> usize {
        self.output().end
    }
}

/// Parameters a network with `units` per layer (inputs first) has: one weight per connection and
/// one bias per unit. `None` if the count overflows.
pub fn parameters_of(units: &[u32]) -> Option<u64> {
    units.windows(2).try_fold(0u64, |sum, pair| {
        (pair[0] as u64 + 1)
            .checked_mul(pair[1] as u64)
            .and_then(|n| sum.checked_add(n))
    })
}

const _: () = assert!(Encoding::Binary.layout().parameters() == 845);
const _: () = assert!(Encoding::Scaled.layout().parameters() == 523);

/// Every unit's value for one input: what the output and the Jacobian are computed from.
#[derive(Debug, Clone)]
pub struct Activations {
    pub hidden_1: [f64; HIDDEN_1],
    pub hidden_2: [f64; HIDDEN_2],
    pub output: f64,
}

/// The forward pass of the network with layout `layout` and parameters `weights` (layout in the
/// module docs) for inputs `x`.
pub fn activations(layout: &Layout, weights: &[f64], x: &[f64]) -> Activations {
    debug_assert_eq!(weights.len(), layout.parameters());
    debug_assert_eq!(x.len(), layout.inputs);
    let (n, f) = (layout.inputs, layout.hidden);
    let layer_1 = &weights[layout.layer_1()];
    let hidden_1: [f64; HIDDEN_1] = std::array::from_fn(|j| {
        let unit = &layer_1[j * (n + 1)..(j + 1) * (n + 1)];
        f.value(unit[n] + dot(&unit[..n], x))
    });
    let layer_2 = &weights[layout.layer_2()];
    let hidden_2: [f64; HIDDEN_2] = std::array::from_fn(|k| {
        let unit = &layer_2[k * UNIT_2..(k + 1) * UNIT_2];
        f.value(unit[HIDDEN_1] + dot(&unit[..HIDDEN_1], &hidden_1))
    });
    let out = &weights[layout.output()];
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
    layout: &Layout,
    weights: &[f64],
    act: &Activations,
) -> ([f64; HIDDEN_1], [f64; HIDDEN_2]) {
    let f = layout.hidden;
    let out = &weights[layout.output()];
    let layer_2 = &weights[layout.layer_2()];
    let delta_2: [f64; HIDDEN_2] =
        std::array::from_fn(|k| -out[k] * f.slope_at_value(act.hidden_2[k]));
    let delta_1: [f64; HIDDEN_1] = std::array::from_fn(|j| {
        let back: f64 = (0..HIDDEN_2)
            .map(|k| layer_2[k * UNIT_2 + j] * delta_2[k])
            .sum();
        f.slope_at_value(act.hidden_1[j]) * back
    });
    (delta_1, delta_2)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The network: its encoding and its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    encoding: Encoding,
    weights: Vec<f64>,
}

/// A uniform value in [0, 1) from the top 53 bits of a draw.
fn unit_interval(rng: &mut Xoshiro256PlusPlus) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

impl Network {
    /// A network of `encoding` with these parameters (layout in the module docs); `None` unless
    /// there are exactly as many as its layout has.
    pub fn from_weights(encoding: Encoding, weights: Vec<f64>) -> Option<Network> {
        (weights.len() == encoding.layout().parameters()).then_some(Network { encoding, weights })
    }

    /// Nguyen–Widrow initialisation in the convention of the classic paper (Nguyen and Widrow,
    /// IJCNN 1990), not MATLAB's `initnw` (which draws in [−1, 1] and spaces the biases evenly).
    /// For each hidden layer with `n` inputs and `h` units, β = 0.7·h^(1/n); each unit's `n`
    /// input weights are drawn uniform in [−0.5, 0.5), then the vector is scaled to norm β; its
    /// bias is drawn uniform in [−β, β). The output unit's 8 weights and bias are drawn uniform
    /// in [−0.5, 0.5).
    ///
    /// The rule assumes inputs in [−1, 1] and tanh units, whose active region is a net input in
    /// [−1, 1]: exactly the `scaled` network, whose inputs and second-layer inputs (tanh values)
    /// lie in [−1, 1], so its weights are the rule's own. The `binary` network (inputs and
    /// logistic values in [0, 1]) takes the rule's weights unchanged too: that is the
    /// initialisation its default model and benchmarks were measured with.
    ///
    /// Draws come from `Xoshiro256PlusPlus::seed_from_u64(seed)`, one per parameter in the
    /// parameter order (a unit's weights, then its bias), each turned into [0, 1) by its top 53
    /// bits. The same seed gives bit-identical weights.
    pub fn nguyen_widrow(encoding: Encoding, seed: u64) -> Network {
        let layout = encoding.layout();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut weights = vec![0.0; layout.parameters()];
        nguyen_widrow_layer(&mut rng, &mut weights[layout.layer_1()], layout.inputs);
        nguyen_widrow_layer(&mut rng, &mut weights[layout.layer_2()], HIDDEN_1);
        for w in &mut weights[layout.output()] {
            *w = unit_interval(&mut rng) - 0.5;
        }
        Network { encoding, weights }
    }

    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    pub fn layout(&self) -> Layout {
        self.encoding.layout()
    }

    /// The parameters in the documented order.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The network's output for a pair.
    pub fn output(&self, state: u8, action: u8) -> f64 {
        let x = self.encoding.inputs(state, action);
        activations(&self.layout(), &self.weights, &x).output
    }

    /// The predicted effect of a pair: the next state's number, or −1 if not afforded.
    pub fn predicted_effect(&self, state: u8, action: u8) -> i32 {
        self.encoding.effect_of_output(self.output(state, action))
    }

    /// Whether the network predicts the pair afforded: its predicted effect is not −1.
    pub fn afforded(&self, state: u8, action: u8) -> bool {
        self.predicted_effect(state, action) != NOT_AFFORDED as i32
    }

    /// Bit `a` of `masks[s]` is set iff action `a` is predicted afforded in acting state `s`:
    /// the input of `Affordances::from_masks`.
    pub fn affordance_masks(&self) -> [u8; ACTING_STATES] {
        std::array::from_fn(|s| {
            (0..ACTIONS as u8)
                .filter(|&a| self.afforded(s as u8, a))
                .fold(0u8, |mask, a| mask | 1 << a)
        })
    }

    /// The predicted next state of every pair, shaped like `task::NEXT`: `FAILED` where the
    /// action is predicted not afforded. An afforded value that names no state is read as the
    /// nearest one, 0 or 45 (such a network is not an exact fit, see `wrong_pairs`).
    pub fn next_states(&self) -> [[u8; ACTIONS]; ACTING_STATES] {
        std::array::from_fn(|s| {
            std::array::from_fn(|a| {
                let effect = self.predicted_effect(s as u8, a as u8);
                if effect == NOT_AFFORDED as i32 {
                    FAILED
                } else {
                    effect.clamp(0, FINAL as i32) as u8
                }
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
    fn binary_inputs_are_the_state_then_the_action_bits_lsb_first() {
        let x = Encoding::Binary.inputs(0b101100, 0b011);
        assert_eq!(x, [0., 0., 1., 1., 0., 1., 1., 1., 0.]);
    }

    #[test]
    fn scaled_inputs_map_states_and_codes_linearly_onto_minus_one_to_one() {
        let e = Encoding::Scaled;
        assert_eq!(e.inputs(0, 0), [-1.0, -1.0]);
        assert_eq!(e.inputs(45, 7), [1.0, 1.0]);
        // The authors' formulas: 2(s − 1)/45 − 1 for the 1-based state, 2(a − 1)/7 − 1.
        for s in 0..=45u8 {
            for a in 0..8u8 {
                let x = e.inputs(s, a);
                assert!((x[0] - (2.0 * s as f64 / 45.0 - 1.0)).abs() < 1e-15);
                assert!((x[1] - (2.0 * a as f64 / 7.0 - 1.0)).abs() < 1e-15);
            }
        }
        let x = e.inputs(9, 3);
        assert!((x[0] - (-0.6)).abs() < 1e-15 && (x[1] - (-1.0 / 7.0)).abs() < 1e-15);
    }

    #[test]
    fn every_acting_pair_has_its_own_inputs_in_the_encodings_range() {
        for encoding in Encoding::ALL {
            let (low, high) = encoding.input_range();
            let mut codes: Vec<Vec<u64>> = task_samples()
                .iter()
                .map(|s| {
                    let x = encoding.inputs(s.state, s.action);
                    assert_eq!(x.len(), encoding.layout().inputs);
                    assert!(x.iter().all(|v| (low..=high).contains(v)), "{x:?}");
                    x.iter().map(|v| v.to_bits()).collect()
                })
                .collect();
            codes.sort();
            codes.dedup();
            assert_eq!(codes.len(), ACTING_STATES * ACTIONS, "{encoding:?}");
        }
    }

    #[test]
    fn binary_prediction_rule_thresholds_and_rounds() {
        let read = |y| Encoding::Binary.effect_of_output(y);
        assert_eq!(read(-0.5000001), -1);
        assert_eq!(read(-0.5), 0);
        assert_eq!(read(-0.2), 0);
        assert_eq!(read(12.49), 12);
        assert_eq!(read(12.5), 13);
        assert_eq!(read(-7.0), -1);
        assert_eq!(read(f64::NAN), -1);
        assert_eq!(read(47.2), 47);
        for effect in -1..=45 {
            assert_eq!(Encoding::Binary.target(effect), effect as f64);
        }
    }

    #[test]
    fn scaled_targets_span_minus_one_to_one_and_decode_back() {
        let e = Encoding::Scaled;
        assert_eq!(e.target(-1), -1.0);
        assert_eq!(e.target(45), 1.0);
        assert_eq!(e.target(22), 0.0);
        for effect in -1..=45 {
            let y = e.target(effect);
            assert!((y - ((effect as f64 + 1.0) / 23.0 - 1.0)).abs() < 1e-15);
            assert_eq!(e.effect_of_output(y), effect);
            // Anything within half a state of the target reads the same.
            let half = 0.499 / 23.0;
            assert_eq!(e.effect_of_output(y + half), effect);
            assert_eq!(e.effect_of_output(y - half), effect);
        }
        // Halfway between states 11 and 12: (12.5 + 1)/23 − 1 rounds away from zero.
        assert_eq!(e.effect_of_output(12.5 / 23.0 - 1.0 + 1.0 / 23.0), 12);
        assert_eq!(e.effect_of_output(-1.0 - 0.6 / 23.0), -2);
        assert_eq!(e.effect_of_output(1.0 + 0.6 / 23.0), 46);
        assert_eq!(e.effect_of_output(f64::NAN), -1);
        assert_eq!(e.output_per_state(), 1.0 / 23.0);
    }

    #[test]
    fn scaled_afforded_iff_the_decoded_value_is_not_minus_one() {
        // A network whose output is its output bias alone: every pair reads the same value.
        let layout = Encoding::Scaled.layout();
        let constant = |y: f64| {
            let mut w = vec![0.0; layout.parameters()];
            w[layout.output().end - 1] = y;
            Network::from_weights(Encoding::Scaled, w).unwrap()
        };
        let net = constant(-1.0);
        assert_eq!(net.affordance_masks(), [0; ACTING_STATES]);
        assert_eq!(net.next_states(), [[FAILED; ACTIONS]; ACTING_STATES]);
        let net = constant(Encoding::Scaled.target(17));
        assert_eq!(net.affordance_masks(), [0xff; ACTING_STATES]);
        assert_eq!(net.next_states(), [[17; ACTIONS]; ACTING_STATES]);
        // Below −1 names no state: afforded by the rule, read as state 0, and wrong everywhere.
        let net = constant(-1.1);
        assert_eq!(net.predicted_effect(0, 0), -3);
        assert_eq!(net.affordance_masks(), [0xff; ACTING_STATES]);
        assert_eq!(net.next_states(), [[0; ACTIONS]; ACTING_STATES]);
        assert_eq!(net.wrong_pairs(&task_samples()), 360);
    }

    #[test]
    fn activations_and_their_slopes() {
        for a in [-3.0, -0.4, 0.0, 0.7, 2.5] {
            let h = 1e-6;
            for f in Activation::ALL {
                let numeric = (f.value(a + h) - f.value(a - h)) / (2.0 * h);
                let analytic = f.slope_at_value(f.value(a));
                assert!((numeric - analytic).abs() < 1e-8, "{f:?} at {a}");
            }
            assert_eq!(Activation::Tanh.value(a), a.tanh());
            assert_eq!(Activation::Logistic.value(a), 1.0 / (1.0 + (-a).exp()));
        }
        for f in Activation::ALL {
            assert_eq!(Activation::from_name(f.name()), Some(f));
        }
        assert_eq!(Activation::from_name("relu"), None);
    }

    #[test]
    fn layouts_and_parameter_counts() {
        let b = Encoding::Binary.layout();
        assert_eq!(b.units(), [9, 46, 8, 1]);
        assert_eq!(
            b.activations().map(Activation::name),
            ["logistic", "logistic", "linear"]
        );
        assert_eq!(
            (b.layer_1(), b.layer_2(), b.output()),
            (0..460, 460..836, 836..845)
        );
        let s = Encoding::Scaled.layout();
        assert_eq!(s.units(), [2, 46, 8, 1]);
        assert_eq!(
            s.activations().map(Activation::name),
            ["tanh", "tanh", "linear"]
        );
        assert_eq!(
            (s.layer_1(), s.layer_2(), s.output()),
            (0..138, 138..514, 514..523)
        );
        for e in Encoding::ALL {
            let units = e.layout().units().map(|n| n as u32);
            assert_eq!(parameters_of(&units), Some(e.layout().parameters() as u64));
            assert_eq!(Encoding::from_name(e.name()), Some(e));
            assert_eq!(Encoding::from_description(e.description()), Some(e));
        }
        assert_eq!(
            parameters_of(&[u32::MAX, u32::MAX]),
            Some((1u64 << 32) * 0xffff_ffff)
        );
        assert_eq!(parameters_of(&[u32::MAX; 3]), None);
    }

    #[test]
    fn nguyen_widrow_weights_have_norm_beta_and_biases_lie_within_it() {
        for encoding in Encoding::ALL {
            let layout = encoding.layout();
            for seed in [0, 1, 99, u64::MAX] {
                let net = Network::nguyen_widrow(encoding, seed);
                let w = net.weights();
                assert_eq!(w.len(), layout.parameters());
                for (range, inputs, units) in [
                    (layout.layer_1(), layout.inputs, HIDDEN_1),
                    (layout.layer_2(), HIDDEN_1, HIDDEN_2),
                ] {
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
                assert!(w[layout.output()].iter().all(|v| (-0.5..0.5).contains(v)));
            }
        }
        // β of the layers: 0.7·46^(1/9) and 0.7·8^(1/46); scaled's first, 0.7·√46.
        assert!((nguyen_widrow_beta(9, 46) - 1.0711).abs() < 1e-4);
        assert!((nguyen_widrow_beta(46, 8) - 0.7324).abs() < 1e-4);
        assert!((nguyen_widrow_beta(2, 46) - 4.7476).abs() < 1e-4);
    }

    #[test]
    fn scaled_initial_units_are_centred_inside_the_input_square() {
        // The point of Nguyen–Widrow: each first-layer tanh unit's active region is centred on
        // a line (net input 0) through the inputs' square [−1, 1]², so the units' active bands
        // cover the square instead of saturating over all of it: the net input changes sign
        // between two of the square's corners.
        let layout = Encoding::Scaled.layout();
        for seed in 0..20 {
            let net = Network::nguyen_widrow(Encoding::Scaled, seed);
            let w = &net.weights()[layout.layer_1()];
            let mut reaching = 0;
            for unit in w.chunks_exact(3) {
                let net_at = |x: f64, y: f64| unit[0] * x + unit[1] * y + unit[2];
                let values = [
                    net_at(-1., -1.),
                    net_at(-1., 1.),
                    net_at(1., -1.),
                    net_at(1., 1.),
                ];
                let (low, high) = values
                    .iter()
                    .fold((f64::MAX, f64::MIN), |(l, h), &v| (l.min(v), h.max(v)));
                reaching += (low <= 0.0 && high >= 0.0) as usize;
            }
            assert_eq!(reaching, HIDDEN_1, "seed {seed}");
        }
    }

    #[test]
    fn same_seed_gives_bit_identical_weights() {
        for encoding in Encoding::ALL {
            let bits = |seed| -> Vec<u64> {
                Network::nguyen_widrow(encoding, seed)
                    .weights()
                    .iter()
                    .map(|w| w.to_bits())
                    .collect()
            };
            assert_eq!(bits(5), bits(5));
            assert_ne!(bits(5), bits(6));
        }
    }

    #[test]
    fn masks_and_next_states_follow_the_prediction_rule() {
        for encoding in Encoding::ALL {
            let net = Network::nguyen_widrow(encoding, 3);
            let masks = net.affordance_masks();
            let next = net.next_states();
            for s in 0..ACTING_STATES as u8 {
                for a in 0..ACTIONS as u8 {
                    let effect = encoding.effect_of_output(net.output(s, a));
                    let afforded = effect != -1;
                    assert_eq!(masks[s as usize] >> a & 1 == 1, afforded);
                    let n = next[s as usize][a as usize];
                    if afforded {
                        assert_eq!(n as i32, effect.clamp(0, 45));
                    } else {
                        assert_eq!(n, FAILED);
                    }
                }
            }
        }
    }
}
