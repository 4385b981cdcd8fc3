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
    /// The teaching strategy's advice given (followed or not), summed over runs.
    #[serde(default)]
    pub advice_given: u64,
    /// Advice followed (the student took the advised action), summed over runs.
    #[serde(default)]
    pub advice_followed: u64,
    /// Questions the student asked (student-initiated strategies), summed over runs.
    #[serde(default)]
    pub asks: u64,
    /// Steps at which the teacher paid attention, summed over runs.
    #[serde(default)]
    pub attention: u64,
    /// Mean over runs of the advice budget left at the episode's end; empty when unlimited.
    #[serde(default)]
    pub budget_left: Option<f64>,
    /// Advise: right/wrong labels given, and of them right and wrong, summed over runs.
    #[serde(default)]
    pub feedback_given: u64,
    #[serde(default)]
    pub feedback_right: u64,
    #[serde(default)]
    pub feedback_wrong: u64,
}

/// One row of `evals.csv`: the greedy evaluation episodes after `after_episode` training
/// episodes. Each run's mean over its evaluation episodes is one observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    pub after_episode: u32,
    pub runs: u64,
    pub success_rate: f64,
    pub mean_steps: f64,
    pub ci95_steps: Option<f64>,
    pub mean_reward: f64,
    pub ci95_reward: Option<f64>,
    pub truncated_rate: f64,
}

/// The row of `summary.csv`: an experiment in a few numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SummaryRow {
    pub runs: u64,
    pub episodes: u32,
    /// Mean over runs of the summed reward of all episodes, and its 95 % half-width.
    pub auc_reward: f64,
    pub auc_reward_ci95: Option<f64>,
    /// Mean reward over episodes 1–10 and over the last tenth of the episodes.
    pub reward_first_10: f64,
    pub reward_last_10pct: f64,
    /// The first episode from which the 10-episode moving average of mean actions stays at or
    /// below the threshold; empty if it never does.
    pub episode_to_threshold: Option<u32>,
    /// Means per run.
    pub advice_given: f64,
    pub advice_followed: f64,
    pub asks: f64,
    pub attention: f64,
    /// Mean episode in which the budget ran out, over the runs where it did; empty if none.
    pub budget_spent_by_episode: Option<f64>,
    pub feedback_given: f64,
    pub feedback_right: f64,
    pub feedback_wrong: f64,
    /// With evaluation: mean over runs of the summed mean evaluation reward.
    pub eval_auc_reward: Option<f64>,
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
    /// Advice followed.
    pub advised: u32,
    pub advice_given: u32,
    pub asks: u32,
    pub attention: u32,
    /// Empty when the budget is unlimited.
    pub budget_left: Option<u64>,
    pub feedback_given: u32,
    pub feedback_right: u32,
    pub feedback_wrong: u32,
}
