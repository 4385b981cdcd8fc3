//! Rows of the CSV files irlab writes, in column order. Floating-point columns are written with
//! the shortest representation that reads back to the same value; an empty cell means "not
//! defined" (for example the mean steps of successful runs in an episode without a success).

use serde::{Deserialize, Serialize};

/// One row of `episodes.csv`: one episode aggregated over the runs of an experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// 1-based episode number.
    pub episode: u32,
    /// Runs aggregated in this row.
    pub runs: u64,
    pub success_rate: f64,
    pub failure_rate: f64,
    pub truncated_rate: f64,
    /// Mean actions per episode over all runs.
    pub mean_steps: f64,
    /// Sample standard deviation (n − 1) of the actions; empty for a single run.
    pub std_steps: Option<f64>,
    /// Half-width of the 95 % confidence interval of `mean_steps` (Student's t, n − 1 degrees of
    /// freedom); empty for a single run.
    pub ci95_steps: Option<f64>,
    /// Mean actions over the runs that succeeded in this episode; empty if none did.
    pub mean_steps_success: Option<f64>,
    pub mean_reward: f64,
    pub std_reward: Option<f64>,
    pub ci95_reward: Option<f64>,
    /// Advised actions / actions.
    pub advice_rate: f64,
    /// Times the apprentice asked for advice (the feedback coin came up), summed over runs.
    pub advice_asked: u64,
    /// Questions answered in time, with an action or with "no advice".
    pub advice_answered: u64,
    /// Questions not answered before the deadline (or with no advisor attached).
    pub advice_timed_out: u64,
    /// Answers refused: an action not afforded, or a malformed answer.
    pub advice_rejected: u64,
}

/// One row of `runs.csv`: one episode of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRow {
    /// 0-based run index.
    pub run: u64,
    /// 1-based episode number.
    pub episode: u32,
    pub steps: u32,
    /// `success`, `failure` or `truncated`.
    pub outcome: String,
    pub reward: f64,
    pub advised: u32,
}
