//! `run.toml`: the fully resolved configuration of an `irlab run`, enough to rerun it, with
//! provenance (trainer, affordances, versions) and what the run measured.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunManifest {
    /// The command that reruns this experiment.
    pub rerun: String,
    pub experiment: ExperimentParams,
    pub affordances: Provenance,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub trainer: Option<Provenance>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub advice: Option<AdviceSummary>,
    pub execution: Execution,
    pub versions: Versions,
}

/// Every parameter of an experiment, resolved (no defaults left to guess): the runs, then each
/// parameter that applies by the name sweep files use (`method`, `episodes`, `seed`, `alpha`,
/// …, `reading` and the rules it resolved to, …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentParams {
    pub runs: u64,
    #[serde(flatten)]
    pub params: toml::Table,
}

/// Where an input (trainer table, affordance model) came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// `oracle`, `default`, `learned`, or a file path.
    pub source: String,
    /// CRC-32 of the file body, hex; absent for the oracle.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub checksum: Option<String>,
    /// A short human-readable account (training seed and episodes, model cache path, …).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub detail: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Execution {
    pub threads: usize,
    pub batch: usize,
    pub env_steps: u64,
    pub wall_seconds: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Versions {
    pub irlab: String,
    pub trainer_format: u32,
}

/// The advice of an `irl` experiment, in totals over all runs and episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdviceSummary {
    /// `builtin` (the frozen trainer in the apprentice) or `external`.
    pub advisor: String,
    /// How long an external advisor had to answer.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub timeout_ms: Option<u64>,
    pub asked: u64,
    pub answered: u64,
    pub timed_out: u64,
    pub rejected: u64,
    /// Answers to questions already answered (a second advisor) or past their deadline.
    pub late_or_duplicate: u64,
    /// Latency of answered questions (external advisors), from a histogram with four buckets
    /// per doubling (the middle of the bucket, within 9 %).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub latency_p50_ms: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub latency_p99_ms: Option<f64>,
}
