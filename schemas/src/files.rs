//! Bodies of irlab's binary files. The container around them (magic, version, length, CRC-32)
//! is described in `irlab::fileformat`; the body is bincode 2 (standard configuration) of these
//! types.

use serde::{Deserialize, Serialize};

/// Magic bytes of a trainer file.
pub const TRAINER_MAGIC: [u8; 8] = *b"IRLTRNR\0";
/// Current format version of trainer files (2 added the learning rules of `TrainerTraining`;
/// version 1 files are read as trained under the paper's text reading).
pub const TRAINER_VERSION: u32 = 2;

/// A frozen trainer: the Q-table of a trained agent and how it was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerFile {
    /// Rows of `q`: the 46 regular states (Table II numbers).
    pub states: u32,
    /// Columns of `q`: the 8 actions (Table III codes).
    pub actions: u32,
    pub training: TrainerTraining,
    /// Q(s, a) at index `s * actions + a`.
    pub q: Vec<f32>,
}

/// How a trainer was trained (SPEC.md §2: RL with contextual affordances, then frozen).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerTraining {
    /// Always "aff".
    pub method: String,
    pub episodes: u32,
    pub seed: u64,
    /// The run of that seed whose final table this is.
    pub run: u64,
    pub alpha: f64,
    pub gamma: f64,
    pub epsilon: f64,
    pub max_steps: u32,
    /// Which affordances the trainer learned with ("oracle", or a model's checksum).
    pub affordances: String,
    /// The reading of the paper it was trained under (`text` or `authors`, SPEC.md §2b), and
    /// the rules that applied: Q0 uniform in [0, q_init_max), Q(s, a) := failure_q on entering
    /// the failed state (none: the ordinary update), the target (`sarsa` or `q-learning`).
    pub reading: String,
    pub q_init_max: f64,
    pub failure_q: Option<f64>,
    pub update: String,
}

/// A trainer file of format version 1 (before the learning rules were recorded).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerFileV1 {
    pub states: u32,
    pub actions: u32,
    pub training: TrainerTrainingV1,
    pub q: Vec<f32>,
}

/// `TrainerTraining` of format version 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerTrainingV1 {
    pub method: String,
    pub episodes: u32,
    pub seed: u64,
    pub run: u64,
    pub alpha: f64,
    pub gamma: f64,
    pub epsilon: f64,
    pub max_steps: u32,
    pub affordances: String,
}

/// One record of a sweep's journal (`journal.bin`): a completed job, runs `run_start..run_end`
/// of point `point`, summed per episode. `E` holds the episodes: a `Vec` as read back, or a
/// slice borrowed from a worker's message in shared memory (`JournalEntryRef`), which encodes
/// to the same bytes without a copy of the few hundred kilobytes a job's sums take.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JournalEntry<E = Vec<crate::ipc::EpisodeSums>> {
    pub point: u32,
    pub run_start: u64,
    pub run_end: u64,
    pub env_steps: u64,
    pub engine_seconds: f64,
    /// One element per episode, in order.
    pub episodes: E,
}

/// A journal entry whose episodes are borrowed.
pub type JournalEntryRef<'a> = JournalEntry<&'a [crate::ipc::EpisodeSums]>;

impl JournalEntry {
    pub fn as_ref(&self) -> JournalEntryRef<'_> {
        JournalEntry {
            point: self.point,
            run_start: self.run_start,
            run_end: self.run_end,
            env_steps: self.env_steps,
            engine_seconds: self.engine_seconds,
            episodes: &self.episodes,
        }
    }
}

/// Magic bytes of an affordance-model file.
pub const MODEL_MAGIC: [u8; 8] = *b"IRLMODEL";
/// Current format version of affordance-model files.
pub const MODEL_VERSION: u32 = 1;

/// A trained contextual-affordance network (SPEC.md §3) and how it was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    /// Units per layer, inputs first: `[9, 46, 8, 1]` (binary encoding) or `[2, 46, 8, 1]`
    /// (scaled encoding).
    pub layers: Vec<u32>,
    /// Activation of each layer after the inputs: `["logistic", "logistic", "linear"]`
    /// (binary) or `["tanh", "tanh", "linear"]` (scaled).
    pub activations: Vec<String>,
    /// How a (state, action) pair becomes the inputs and the output a next state, in words: the
    /// description of the binary or the scaled encoding (`irlab::mlp::Encoding::description`).
    /// A reader refuses any other, and a network whose layers or activations are not the
    /// encoding's.
    pub encoding: String,
    pub training: ModelTraining,
    /// Number of (state, action, effect) samples trained on.
    pub data_len: u32,
    /// CRC-32 of the samples' bytes `state, action, effect` (effect as two's complement), in
    /// training order.
    pub data_checksum: u32,
    /// All weights and biases, layer by layer and unit by unit; each unit's incoming weights in
    /// input order, then its bias. For `[9, 46, 8, 1]`: 46 × (9 + 1), then 8 × (46 + 1), then
    /// 8 + 1 values, 845 in all; for `[2, 46, 8, 1]`, 46 × 3 + 8 × 47 + 9 = 523. Every value is
    /// finite.
    pub weights: Vec<f64>,
}

/// How an affordance model was trained: Levenberg–Marquardt from Nguyen–Widrow weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelTraining {
    /// Seed of the first attempt's initial weights.
    pub seed: u64,
    /// Iteration limit of each attempt.
    pub max_iterations: u32,
    /// Mean squared error an attempt had to go below (with every pair predicted exactly), in
    /// states² (the scaled network's output error times 23²).
    pub target_mse: f64,
    /// Initial damping μ.
    pub mu_initial: f64,
    /// Factor μ was multiplied by after an accepted step.
    pub mu_decrease: f64,
    /// Factor μ was multiplied by after a rejected step.
    pub mu_increase: f64,
    /// Damping at which an attempt failed.
    pub mu_max: f64,
    /// Attempts allowed.
    pub max_attempts: u32,
    /// Attempts used: the weights are those of the last one.
    pub attempts_used: u32,
    /// Iterations of the last attempt.
    pub iterations: u32,
    /// Mean squared error on the training samples at the end, in states².
    pub final_mse: f64,
}

/// Magic bytes of an affordance data set.
pub const DATA_MAGIC: [u8; 8] = *b"IRLDATA\0";
/// Current format version of affordance data sets.
pub const DATA_VERSION: u32 = 1;

/// The (state, action, effect) triples exploring agents observed: the training data of the
/// affordance network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataFile {
    /// Where the triples come from, in words (for example the classic-RL experiment).
    pub source: String,
    /// `[state, action, effect]`: acting state 0..=44, Table III action code 0..=7, and the
    /// next state's number 0..=45, or -1 when the action fails. Each pair at most once.
    pub samples: Vec<[i16; 3]>,
}
