//! Contextual affordances learned by a multilayer perceptron (SPEC.md §3, paper Fig. 9): the
//! network `effect = f(state, action)`, its Levenberg–Marquardt training, and its model file.
//!
//! Code map:
//! - `network`: the network in its two encodings (`binary`: 9–46–8–1 logistic; `scaled`, the
//!   authors': 2–46–8–1 tanh), Nguyen–Widrow initialisation and the prediction rule, turned into
//!   the tables the engines read (masks, next states).
//! - `lm`: a Levenberg–Marquardt solver in the dual form, generic over the problem, so the same
//!   loop trains the network and solves the known test problems.
//! - `fit`: the network's training pairs as a least-squares problem, with the Jacobian products
//!   computed from the layer structure and a plain explicit Jacobian as their reference.
//! - `train`: configuration, restarts, the report and the error of a failed training.
//! - `model`: a trained network with its provenance, saved in an `IRLMODEL` file.

pub mod cholesky;
pub mod fit;
pub mod lm;
pub mod model;
pub mod network;
pub mod train;

pub use model::{Model, ModelError};
pub use network::{Activation, Encoding, Layout, Network};
pub use train::{AttemptReport, TrainConfig, TrainError, TrainReport, train};

use crate::task::{self, ACTING_STATES, ACTIONS, FAILED};

/// One observed triple: in acting state `state` (0..=44) action `action` (Table III code 0..=7)
/// led to `effect`, the next state's number (0..=45), or −1 when the action failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sample {
    pub state: u8,
    pub action: u8,
    pub effect: i8,
}

/// The network's effect value for "the action fails": the failed state has no Table II number.
pub const NOT_AFFORDED: i8 = -1;

impl Sample {
    /// The true triple of a pair, from the task's own transition table.
    pub fn from_task(state: u8, action: u8) -> Sample {
        let next = task::next_state(state, action);
        Sample {
            state,
            action,
            effect: if next == FAILED {
                NOT_AFFORDED
            } else {
                next as i8
            },
        }
    }
}

/// All 360 (acting state, action) pairs with their true effects, state-major.
pub fn task_samples() -> Vec<Sample> {
    (0..ACTING_STATES as u8)
        .flat_map(|s| (0..ACTIONS as u8).map(move |a| Sample::from_task(s, a)))
        .collect()
}

/// CRC-32 of a data set: the bytes `state, action, effect` (effect as two's complement) of every
/// sample in order. Identifies the data a model was trained on.
pub fn data_checksum(samples: &[Sample]) -> u32 {
    let mut hasher = crc32fast::Hasher::new();
    for s in samples {
        hasher.update(&[s.state, s.action, s.effect as u8]);
    }
    hasher.finalize()
}
