//! Bodies of irlab's binary files. The container around them (magic, version, length, CRC-32)
//! is described in `irlab::fileformat`; the body is bincode 2 (standard configuration) of these
//! types.

use serde::{Deserialize, Serialize};

/// Magic bytes of a trainer file.
pub const TRAINER_MAGIC: [u8; 8] = *b"IRLTRNR\0";
/// Current format version of trainer files.
pub const TRAINER_VERSION: u32 = 1;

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
}

/// One record of a sweep's journal (`journal.bin`): a completed job, runs `run_start..run_end`
/// of point `point`, summed per episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JournalEntry {
    pub point: u32,
    pub run_start: u64,
    pub run_end: u64,
    pub env_steps: u64,
    pub engine_seconds: f64,
    /// One element per episode, in order.
    pub episodes: Vec<crate::ipc::EpisodeSums>,
}
