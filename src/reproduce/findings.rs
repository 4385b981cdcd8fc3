//! The numbers of the report: for every figure, what the paper claims and what this run
//! measured, and whether the orderings the paper reports hold. Everything is computed from the
//! sweeps' `episodes.csv` files by `measure`, so the report can be checked against the data.
//!
//! Each reported number is one `Quantity` and `Quantity::value` is its only definition.
//! Margins: the 95 % interval of a mean over a window of episodes is taken as the mean of the
//! per-episode 95 % half-widths (`ci95_*`), which bounds the true half-width from above
//! because the standard deviation of a sum is at most the sum of the standard deviations;
//! an ordering *holds* when the two intervals do not overlap.

use super::data::ExperimentData;
use super::experiments::{Length, PaperExperiment, paper_experiments};
use irlab_schemas::rows::EpisodeRow;
use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};
use std::path::Path;

/// Width of the moving average of success rates and rewards, as in the paper's Fig. 10.
pub const SMOOTHING: usize = 50;
/// Width of the moving average that locates the peak of the decaying-feedback curves.
pub const PEAK_SMOOTHING: usize = 5;
/// Episodes of the paper's Fig. 12.
pub const FIG12_EPISODES: u32 = 80;

/// What a number counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unit {
    /// An episode number (1-based); absent when the event never happens.
    Episode,
    /// A fraction of runs, shown as a percentage.
    Rate,
    Actions,
    Reward,
}

impl Unit {
    /// How the report prints a value. `episodes` is the length of the curve, for "not within".
    pub fn format(self, value: Option<f64>, episodes: u32) -> String {
        match (self, value) {
            (Unit::Episode, Some(v)) => format!("{v:.0}"),
            (Unit::Episode, None) => format!("not within {episodes}"),
            (Unit::Rate, Some(v)) => format!("{:.1} %", 100.0 * v),
            (Unit::Actions, Some(v)) => format!("{v:.1}"),
            (Unit::Reward, Some(v)) => format!("{v:.3}"),
            (_, None) => "—".into(),
        }
    }
}

/// A range of episodes of a curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Window {
    /// Episodes 1 to n.
    First(u32),
    /// The last n episodes.
    Last(u32),
    /// Episodes a to b; not measurable on a shorter curve.
    Between(u32, u32),
    /// Episodes E/2 + 1 to E (51–100 for the paper's 100 episodes: "after 50 episodes").
    SecondHalf,
}

impl Window {
    /// 1-based first and last episode on a curve of `episodes` episodes.
    pub fn episodes(self, episodes: u32) -> Option<(u32, u32)> {
        let (a, b) = match self {
            Window::First(n) => (1, n.min(episodes)),
            Window::Last(n) => (episodes.saturating_sub(n) + 1, episodes),
            Window::Between(a, b) => (a, b),
            Window::SecondHalf => (episodes / 2 + 1, episodes),
        };
        (a >= 1 && a <= b && b <= episodes).then_some((a, b))
    }

    fn key(self) -> String {
        match self {
            Window::First(n) => format!("1_{n}"),
            Window::Last(n) => format!("last_{n}"),
            Window::Between(a, b) => format!("{a}_{b}"),
            Window::SecondHalf => "second_half".into(),
        }
    }

    fn describe(self, episodes: u32) -> String {
        match self.episodes(episodes) {
            Some((a, b)) if a == b => format!("episode {a}"),
            Some((a, b)) => format!("episodes {a}–{b}"),
            None => match self {
                Window::Between(a, b) => format!("episodes {a}–{b}"),
                _ => "no episodes".into(),
            },
        }
    }

    fn rows(self, rows: &[EpisodeRow]) -> Option<&[EpisodeRow]> {
        let (a, b) = self.episodes(rows.len() as u32)?;
        Some(&rows[a as usize - 1..b as usize])
    }
}

/// One reported number of a curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Quantity {
    /// The first episode in which at least one run succeeded.
    FirstSuccess,
    /// The first episode where the 50-episode moving-average success rate exceeds the level.
    FirstSmoothedSuccessAbove(f64),
    /// The 50-episode moving-average success rate at the last episode.
    SmoothedSuccessAtEnd,
    /// Mean success rate over a window of episodes.
    SuccessRate(Window),
    /// Mean actions of the successful episodes in a window (over all their runs).
    SuccessActions(Window),
    /// Actions spent per success in a window: all actions, failed episodes included, over the
    /// number of successes.
    ActionsPerSuccess(Window),
    /// The first episode where the mean actions of the runs that succeeded fall below the level.
    FirstSuccessActionsBelow(f64),
    /// Mean actions per episode over all runs in a window.
    MeanActions(Window),
    /// The first episode where the mean actions (all runs) fall below the level.
    FirstActionsBelow(f64),
    /// Mean collected reward per episode in a window.
    MeanReward(Window),
    /// The first episode with mean reward above the level.
    FirstRewardAbove(f64),
    /// The lowest 50-episode moving-average reward, and where it is.
    LowestSmoothedReward,
    EpisodeOfLowestSmoothedReward,
    /// The 50-episode moving-average reward at the last episode.
    SmoothedRewardAtEnd,
    /// The highest 5-episode moving average of actions from episode 5 on, and where it is.
    PeakSmoothedActions,
    EpisodeOfPeakSmoothedActions,
}

/// Trailing moving average: at episode e, the mean over episodes max(1, e − width + 1) to e.
pub fn moving_average(values: &[f64], width: usize) -> Vec<f64> {
    // Each window is summed afresh (no running sum), so anyone recomputing a value from the
    // CSV in the same order gets the same digits.
    (0..values.len())
        .map(|i| {
            let window = &values[(i + 1).saturating_sub(width)..=i];
            window.iter().sum::<f64>() / window.len() as f64
        })
        .collect()
}

fn first_episode(values: impl IntoIterator<Item = bool>) -> Option<f64> {
    values
        .into_iter()
        .position(|hit| hit)
        .map(|i| (i + 1) as f64)
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    sum / n as f64
}

/// The 97.5 % quantile of Student's t with n − 1 degrees of freedom (as `ci95_*` uses).
fn t975(runs: u64) -> f64 {
    StudentsT::new(0.0, 1.0, (runs.max(2) - 1) as f64)
        .expect("positive degrees of freedom")
        .inverse_cdf(0.975)
}

/// The 95 % half-width of one episode's success rate (a mean of 0/1 outcomes over the runs).
fn success_ci95(row: &EpisodeRow, t: f64) -> f64 {
    let p = row.success_rate;
    if row.runs < 2 {
        return 0.0;
    }
    t * (p * (1.0 - p) / (row.runs - 1) as f64).sqrt()
}

/// Successful episodes of a row (exact: the rate is a count over the runs).
fn successes(row: &EpisodeRow) -> f64 {
    (row.success_rate * row.runs as f64).round()
}

impl Quantity {
    /// A stable name for the report's JSON and the tests.
    pub fn key(self) -> String {
        match self {
            Quantity::FirstSuccess => "first_success".into(),
            Quantity::FirstSmoothedSuccessAbove(level) => {
                format!("first_ma50_success_above_{}", level)
            }
            Quantity::SmoothedSuccessAtEnd => "ma50_success_at_end".into(),
            Quantity::SuccessRate(w) => format!("success_rate_{}", w.key()),
            Quantity::SuccessActions(w) => format!("success_actions_{}", w.key()),
            Quantity::ActionsPerSuccess(w) => format!("actions_per_success_{}", w.key()),
            Quantity::FirstSuccessActionsBelow(level) => {
                format!("first_success_actions_below_{level}")
            }
            Quantity::MeanActions(w) => format!("mean_actions_{}", w.key()),
            Quantity::FirstActionsBelow(level) => format!("first_actions_below_{level}"),
            Quantity::MeanReward(w) => format!("mean_reward_{}", w.key()),
            Quantity::FirstRewardAbove(level) => format!("first_reward_above_{level}"),
            Quantity::LowestSmoothedReward => "lowest_ma50_reward".into(),
            Quantity::EpisodeOfLowestSmoothedReward => "episode_of_lowest_ma50_reward".into(),
            Quantity::SmoothedRewardAtEnd => "ma50_reward_at_end".into(),
            Quantity::PeakSmoothedActions => "peak_ma5_actions".into(),
            Quantity::EpisodeOfPeakSmoothedActions => "episode_of_peak_ma5_actions".into(),
        }
    }

    pub fn unit(self) -> Unit {
        match self {
            Quantity::FirstSuccess
            | Quantity::FirstSmoothedSuccessAbove(_)
            | Quantity::FirstSuccessActionsBelow(_)
            | Quantity::FirstActionsBelow(_)
            | Quantity::FirstRewardAbove(_)
            | Quantity::EpisodeOfLowestSmoothedReward
            | Quantity::EpisodeOfPeakSmoothedActions => Unit::Episode,
            Quantity::SmoothedSuccessAtEnd | Quantity::SuccessRate(_) => Unit::Rate,
            Quantity::SuccessActions(_)
            | Quantity::ActionsPerSuccess(_)
            | Quantity::MeanActions(_)
            | Quantity::PeakSmoothedActions => Unit::Actions,
            Quantity::MeanReward(_)
            | Quantity::LowestSmoothedReward
            | Quantity::SmoothedRewardAtEnd => Unit::Reward,
        }
    }

    /// What the number is, in words, for a curve of `episodes` episodes.
    pub fn describe(self, episodes: u32) -> String {
        let pct = |level: f64| format!("{} %", 100.0 * level);
        match self {
            Quantity::FirstSuccess => "first episode with a success (any run)".into(),
            Quantity::FirstSmoothedSuccessAbove(level) => format!(
                "first episode where the {SMOOTHING}-episode moving-average success rate exceeds {}",
                pct(level)
            ),
            Quantity::SmoothedSuccessAtEnd => {
                format!("success rate ({SMOOTHING}-episode moving average) at episode {episodes}")
            }
            Quantity::SuccessRate(w) => format!("mean success rate, {}", w.describe(episodes)),
            Quantity::SuccessActions(w) => format!(
                "mean actions of the successful episodes, {}",
                w.describe(episodes)
            ),
            Quantity::ActionsPerSuccess(w) => format!(
                "actions spent per success (failed episodes included), {}",
                w.describe(episodes)
            ),
            Quantity::FirstSuccessActionsBelow(level) => {
                format!("first episode where the mean actions of the successful runs are < {level}")
            }
            Quantity::MeanActions(Window::First(1)) => "mean actions in episode 1".into(),
            Quantity::MeanActions(w) => format!("mean actions, {}", w.describe(episodes)),
            Quantity::FirstActionsBelow(level) => {
                format!("first episode where mean actions < {level}")
            }
            Quantity::MeanReward(Window::First(1)) => "mean reward in episode 1".into(),
            Quantity::MeanReward(w) => format!("mean reward, {}", w.describe(episodes)),
            Quantity::FirstRewardAbove(level) => {
                format!("first episode with mean reward > {level}")
            }
            Quantity::LowestSmoothedReward => {
                format!("lowest {SMOOTHING}-episode moving-average reward")
            }
            Quantity::EpisodeOfLowestSmoothedReward => {
                format!("episode of the lowest {SMOOTHING}-episode moving-average reward")
            }
            Quantity::SmoothedRewardAtEnd => {
                format!("reward ({SMOOTHING}-episode moving average) at episode {episodes}")
            }
            Quantity::PeakSmoothedActions => format!(
                "highest {PEAK_SMOOTHING}-episode moving average of actions, from episode {PEAK_SMOOTHING} on"
            ),
            Quantity::EpisodeOfPeakSmoothedActions => {
                format!("episode of that highest {PEAK_SMOOTHING}-episode moving average")
            }
        }
    }

    /// The number, from a curve's rows (episode e is `rows[e - 1]`); `None` when the curve does
    /// not define it (no success, window beyond its end, event never happens).
    pub fn value(self, rows: &[EpisodeRow]) -> Option<f64> {
        let actions: Vec<f64> = rows.iter().map(|r| r.mean_steps).collect();
        let rewards: Vec<f64> = rows.iter().map(|r| r.mean_reward).collect();
        let success: Vec<f64> = rows.iter().map(|r| r.success_rate).collect();
        match self {
            Quantity::FirstSuccess => first_episode(success.iter().map(|&p| p > 0.0)),
            Quantity::FirstSmoothedSuccessAbove(level) => first_episode(
                moving_average(&success, SMOOTHING)
                    .iter()
                    .map(|&p| p > level),
            ),
            Quantity::SmoothedSuccessAtEnd => moving_average(&success, SMOOTHING).last().copied(),
            Quantity::SuccessRate(w) => {
                w.rows(rows).map(|r| mean(r.iter().map(|r| r.success_rate)))
            }
            Quantity::SuccessActions(w) => {
                let rows = w.rows(rows)?;
                let n: f64 = rows.iter().map(successes).sum();
                let steps: f64 = rows
                    .iter()
                    .filter_map(|r| r.mean_steps_success.map(|s| s * successes(r)))
                    .sum();
                (n > 0.0).then(|| steps / n)
            }
            Quantity::ActionsPerSuccess(w) => {
                let rows = w.rows(rows)?;
                let p = mean(rows.iter().map(|r| r.success_rate));
                (p > 0.0).then(|| mean(rows.iter().map(|r| r.mean_steps)) / p)
            }
            Quantity::FirstSuccessActionsBelow(level) => first_episode(
                rows.iter()
                    .map(|r| r.mean_steps_success.is_some_and(|s| s < level)),
            ),
            Quantity::MeanActions(w) => w.rows(rows).map(|r| mean(r.iter().map(|r| r.mean_steps))),
            Quantity::FirstActionsBelow(level) => first_episode(actions.iter().map(|&a| a < level)),
            Quantity::MeanReward(w) => w.rows(rows).map(|r| mean(r.iter().map(|r| r.mean_reward))),
            Quantity::FirstRewardAbove(level) => first_episode(rewards.iter().map(|&r| r > level)),
            Quantity::LowestSmoothedReward | Quantity::EpisodeOfLowestSmoothedReward => {
                let smooth = moving_average(&rewards, SMOOTHING);
                // The first of equal lows, so the episode is well defined.
                let (i, low) = smooth.iter().enumerate().fold(
                    None,
                    |best: Option<(usize, f64)>, (i, &v)| match best {
                        Some((_, b)) if b <= v => best,
                        _ => Some((i, v)),
                    },
                )?;
                Some(if self == Quantity::LowestSmoothedReward {
                    low
                } else {
                    (i + 1) as f64
                })
            }
            Quantity::SmoothedRewardAtEnd => moving_average(&rewards, SMOOTHING).last().copied(),
            Quantity::PeakSmoothedActions | Quantity::EpisodeOfPeakSmoothedActions => {
                let smooth = moving_average(&actions, PEAK_SMOOTHING);
                let (i, peak) = smooth.iter().enumerate().skip(PEAK_SMOOTHING - 1).fold(
                    None,
                    |best: Option<(usize, f64)>, (i, &v)| match best {
                        Some((_, b)) if b >= v => best,
                        _ => Some((i, v)),
                    },
                )?;
                Some(if self == Quantity::PeakSmoothedActions {
                    peak
                } else {
                    (i + 1) as f64
                })
            }
        }
    }

    /// A 95 % interval around the value (see the module's note on margins); `None` bounds are
    /// unbounded. Defined for the quantities the orderings compare.
    pub fn interval(self, rows: &[EpisodeRow]) -> Option<(Option<f64>, Option<f64>)> {
        let value = self.value(rows)?;
        let t = t975(rows.first()?.runs);
        let around = |half: f64| Some((Some(value - half), Some(value + half)));
        match self {
            Quantity::MeanActions(w) => around(mean(
                w.rows(rows)?.iter().map(|r| r.ci95_steps.unwrap_or(0.0)),
            )),
            Quantity::MeanReward(w) => around(mean(
                w.rows(rows)?.iter().map(|r| r.ci95_reward.unwrap_or(0.0)),
            )),
            Quantity::SmoothedSuccessAtEnd => {
                let window = Window::Last(SMOOTHING as u32).rows(rows)?;
                around(mean(window.iter().map(|r| success_ci95(r, t))))
            }
            Quantity::SuccessRate(w) => {
                around(mean(w.rows(rows)?.iter().map(|r| success_ci95(r, t))))
            }
            Quantity::ActionsPerSuccess(w) => {
                // A ratio of two means: the extreme ratios of their intervals bound it.
                let window = w.rows(rows)?;
                let steps = mean(window.iter().map(|r| r.mean_steps));
                let steps_half = mean(window.iter().map(|r| r.ci95_steps.unwrap_or(0.0)));
                let p = mean(window.iter().map(|r| r.success_rate));
                let p_half = mean(window.iter().map(|r| success_ci95(r, t)));
                let low = (steps - steps_half).max(0.0) / (p + p_half);
                let high = (p - p_half > 0.0).then(|| (steps + steps_half) / (p - p_half));
                Some((Some(low), high))
            }
            _ => None,
        }
    }
}

/// One number of one curve in the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub curve: String,
    pub point: u32,
    pub value: Option<f64>,
    /// As the report prints it.
    pub text: String,
}

/// One row of a figure's table: a quantity for each curve of the figure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasureRow {
    pub key: String,
    pub description: String,
    pub unit: Unit,
    pub cells: Vec<Cell>,
}

/// What one figure shows, what the paper says about it and what this run measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FigureFindings {
    /// `fig10` … `fig17`: also the figure's file name.
    pub id: String,
    pub experiment: String,
    pub title: String,
    /// The paper's result (SPEC.md §4).
    pub paper: String,
    /// Episodes the figure and its numbers cover (the first ones of the experiment's curves).
    pub episodes: u32,
    pub curves: Vec<String>,
    pub measures: Vec<MeasureRow>,
    /// This run against the paper, in plain numbers.
    pub remarks: Vec<String>,
}

/// One side of an ordering: a quantity of a curve, or a fixed level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Side {
    pub what: String,
    /// Absent for a fixed level.
    pub curve: Option<String>,
    pub key: Option<String>,
    pub value: Option<f64>,
    /// 95 % interval; an absent bound is unbounded.
    pub low: Option<f64>,
    pub high: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// In the paper's direction, with disjoint 95 % intervals.
    Holds,
    /// In the paper's direction, but the intervals overlap.
    WithinNoise,
    /// Against the paper's direction.
    DoesNotHold,
    /// A side is undefined on this run (too few episodes, no success).
    NotMeasurable,
}

impl Verdict {
    pub fn describe(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::WithinNoise => "right direction, within noise",
            Verdict::DoesNotHold => "does not hold",
            Verdict::NotMeasurable => "not measurable",
        }
    }
}

/// An ordering the paper reports, checked: `lower` should be below `higher`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrderingCheck {
    pub figure: String,
    pub experiment: String,
    /// The paper's words.
    pub claim: String,
    /// What is compared, in this run's terms.
    pub statement: String,
    pub lower: Side,
    pub higher: Side,
    pub verdict: Verdict,
}

/// Every finding of a reproduction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Findings {
    pub figures: Vec<FigureFindings>,
    pub orderings: Vec<OrderingCheck>,
}

/// The verdict on `lower < higher`.
pub fn verdict(lower: &Side, higher: &Side) -> Verdict {
    match (lower.value, higher.value) {
        (Some(a), Some(b)) if a < b => match (lower.high, higher.low) {
            (Some(h), Some(l)) if h < l => Verdict::Holds,
            _ => Verdict::WithinNoise,
        },
        (Some(_), Some(_)) => Verdict::DoesNotHold,
        _ => Verdict::NotMeasurable,
    }
}

/// The figure of the paper each part of the report is about.
struct FigurePlan {
    id: &'static str,
    experiment: &'static str,
    title: &'static str,
    paper: &'static str,
    /// Curves in table order; all of the experiment's when empty.
    curves: &'static [&'static str],
    /// Fewer episodes than the experiment's (Fig. 12).
    episodes: Option<u32>,
    quantities: Vec<Quantity>,
}

/// SPEC.md §4's results for the two figures of each interactive experiment.
const FEEDBACK_CLAIM: &str = "Compared with RL + affordances (L = 0), even L = 0.3 needs fewer actions, above all in the first episodes; after 50 episodes all reach reward > 0.8.";
const CONSISTENCY_CLAIM: &str = "The more consistent the trainer, the fewer actions; C < 0.5 slows learning; C ≥ 0.5 still helps early.";

fn figure_plans() -> Vec<FigurePlan> {
    use Quantity::*;
    let irl_actions = vec![
        MeanActions(Window::First(1)),
        MeanActions(Window::First(10)),
        MeanActions(Window::Last(10)),
        FirstActionsBelow(20.0),
    ];
    let irl_rewards = vec![
        MeanReward(Window::First(1)),
        FirstRewardAbove(0.8),
        MeanReward(Window::SecondHalf),
    ];
    vec![
        FigurePlan {
            id: "fig10",
            experiment: "baseline",
            title: "Fig. 10: actions per episode and success rate, classic RL vs RL with contextual affordances",
            paper: "RL: no success before ~400 episodes, success reaches ~35 % by episode 1000 and keeps growing slowly. RL + affordances: success always 100 %, actions fall from ~100 to < 20 within 100 episodes.",
            curves: &["rl", "aff"],
            episodes: None,
            quantities: vec![
                FirstSuccess,
                FirstSmoothedSuccessAbove(0.1),
                SmoothedSuccessAtEnd,
                SuccessRate(Window::Last(100)),
                MeanActions(Window::First(1)),
                FirstSuccessActionsBelow(20.0),
                SuccessActions(Window::Last(100)),
                ActionsPerSuccess(Window::Last(100)),
            ],
        },
        FigurePlan {
            id: "fig11",
            experiment: "baseline",
            title: "Fig. 11: collected reward per episode, classic RL",
            paper: "Reward starts at −1, falls until ~600 episodes, then rises toward ≈ −0.4.",
            curves: &["rl"],
            episodes: None,
            quantities: vec![
                MeanReward(Window::First(1)),
                LowestSmoothedReward,
                EpisodeOfLowestSmoothedReward,
                SmoothedRewardAtEnd,
                MeanReward(Window::Last(100)),
            ],
        },
        FigurePlan {
            id: "fig12",
            experiment: "baseline",
            title: "Fig. 12: collected reward per episode, RL with contextual affordances, first 80 episodes",
            paper: "Reward starts near 0 (−0.0024 in episode 1) and is > 0.8 after ~60 episodes.",
            curves: &["aff"],
            episodes: Some(FIG12_EPISODES),
            quantities: vec![
                MeanReward(Window::First(1)),
                MeanActions(Window::First(1)),
                FirstRewardAbove(0.8),
                MeanReward(Window::Last(10)),
            ],
        },
        FigurePlan {
            id: "fig13",
            experiment: "feedback",
            title: "Fig. 13: actions per episode, interactive RL with probability of feedback L (C = 1)",
            paper: FEEDBACK_CLAIM,
            curves: &[],
            episodes: None,
            quantities: irl_actions.clone(),
        },
        FigurePlan {
            id: "fig14",
            experiment: "feedback",
            title: "Fig. 14: collected reward per episode, interactive RL with probability of feedback L (C = 1)",
            paper: FEEDBACK_CLAIM,
            curves: &[],
            episodes: None,
            quantities: irl_rewards.clone(),
        },
        FigurePlan {
            id: "fig15",
            experiment: "consistency",
            title: "Fig. 15: actions per episode, interactive RL with consistency C (L = 0.5)",
            paper: CONSISTENCY_CLAIM,
            curves: &[],
            episodes: None,
            quantities: irl_actions,
        },
        FigurePlan {
            id: "fig16",
            experiment: "consistency",
            title: "Fig. 16: collected reward per episode, interactive RL with consistency C (L = 0.5)",
            paper: CONSISTENCY_CLAIM,
            curves: &[],
            episodes: None,
            quantities: irl_rewards,
        },
        FigurePlan {
            id: "fig17",
            experiment: "decay",
            title: "Fig. 17: actions per episode, interactive RL with decaying feedback L = L0 · 0.95^episode (C = 1)",
            paper: "Actions rise again as advice fades, then fall after ~25 episodes.",
            curves: &[],
            episodes: None,
            quantities: vec![
                MeanActions(Window::First(1)),
                MeanActions(Window::First(5)),
                MeanActions(Window::Between(21, 30)),
                PeakSmoothedActions,
                EpisodeOfPeakSmoothedActions,
                MeanActions(Window::Last(10)),
            ],
        },
    ]
}

/// Reads every experiment's data from `data_dir` (`data_dir/NAME`).
pub fn load_all(data_dir: &Path) -> anyhow::Result<Vec<ExperimentData>> {
    // The lengths are whatever the files hold: read them from the data, not from defaults.
    let mut all = Vec::new();
    for exp in paper_experiments(Length::default()) {
        let dir = data_dir.join(exp.name);
        let episodes = episodes_of(&dir)?;
        let exp = PaperExperiment { episodes, ..exp };
        all.push(ExperimentData::load(&exp, &dir)?);
    }
    Ok(all)
}

/// The episodes of a sweep's points, from its `points.csv` (every point of ours has the same).
fn episodes_of(dir: &Path) -> anyhow::Result<u32> {
    use anyhow::Context;
    let path = dir.join(crate::sweep::coordinator::POINTS);
    let mut reader =
        csv::Reader::from_path(&path).with_context(|| format!("reading {}", path.display()))?;
    let column = reader
        .headers()?
        .iter()
        .position(|h| h == "episodes")
        .with_context(|| format!("{}: no episodes column", path.display()))?;
    let record = reader
        .records()
        .next()
        .with_context(|| format!("{}: no points", path.display()))??;
    Ok(record[column].parse()?)
}

/// Every number of the report, computed from the sweeps' files in `data_dir`.
pub fn measure(data_dir: &Path) -> anyhow::Result<Findings> {
    Ok(findings(&load_all(data_dir)?))
}

/// Every number of the report from loaded data.
pub fn findings(data: &[ExperimentData]) -> Findings {
    let by_name = |name: &str| {
        data.iter()
            .find(|d| d.experiment.name == name)
            .unwrap_or_else(|| panic!("no data for experiment {name}"))
    };
    let figures = figure_plans()
        .into_iter()
        .map(|plan| {
            let data = by_name(plan.experiment);
            let labels: Vec<String> = if plan.curves.is_empty() {
                data.experiment
                    .curves
                    .iter()
                    .map(|c| c.label.clone())
                    .collect()
            } else {
                plan.curves.iter().map(|s| s.to_string()).collect()
            };
            let episodes = plan.episodes.map_or(data.experiment.episodes, |e| {
                e.min(data.experiment.episodes)
            });
            let measures = plan
                .quantities
                .iter()
                .map(|&q| MeasureRow {
                    key: q.key(),
                    description: q.describe(episodes),
                    unit: q.unit(),
                    cells: labels
                        .iter()
                        .map(|label| {
                            let (curve, rows) = data.curve(label);
                            let value = q.value(&rows[..episodes as usize]);
                            Cell {
                                curve: label.clone(),
                                point: curve.point,
                                value,
                                text: q.unit().format(value, episodes),
                            }
                        })
                        .collect(),
                })
                .collect();
            let mut figure = FigureFindings {
                id: plan.id.into(),
                experiment: plan.experiment.into(),
                title: plan.title.into(),
                paper: plan.paper.into(),
                episodes,
                curves: labels,
                measures,
                remarks: Vec::new(),
            };
            figure.remarks = remarks(&figure);
            figure
        })
        .collect();
    Findings {
        figures,
        orderings: orderings(data),
    }
}

fn side(data: &ExperimentData, label: &str, q: Quantity) -> Side {
    let (_, rows) = data.curve(label);
    let (low, high) = q.interval(rows).unwrap_or((None, None));
    Side {
        what: format!("{label}: {}", q.describe(data.experiment.episodes)),
        curve: Some(label.into()),
        key: Some(q.key()),
        value: q.value(rows),
        low,
        high,
    }
}

fn level(what: &str, value: f64) -> Side {
    Side {
        what: what.into(),
        curve: None,
        key: None,
        value: Some(value),
        low: Some(value),
        high: Some(value),
    }
}

fn check(
    figure: &str,
    data: &ExperimentData,
    claim: &str,
    statement: String,
    lower: Side,
    higher: Side,
) -> OrderingCheck {
    OrderingCheck {
        figure: figure.into(),
        experiment: data.experiment.name.into(),
        claim: claim.into(),
        statement,
        verdict: verdict(&lower, &higher),
        lower,
        higher,
    }
}

/// The orderings of SPEC.md §4 that this run can check.
fn orderings(data: &[ExperimentData]) -> Vec<OrderingCheck> {
    use Quantity::*;
    let by_name = |name: &str| data.iter().find(|d| d.experiment.name == name).unwrap();
    let mut checks = Vec::new();

    let base = by_name("baseline");
    checks.push(check(
        "fig10",
        base,
        "RL + affordances succeeds far more often than classic RL",
        "aff has a higher moving-average success rate than rl at the last episode".into(),
        side(base, "rl", SmoothedSuccessAtEnd),
        side(base, "aff", SmoothedSuccessAtEnd),
    ));
    let last = ActionsPerSuccess(Window::Last(100));
    checks.push(check(
        "fig10",
        base,
        "RL + affordances needs fewer actions than classic RL",
        "aff spends fewer actions per success than rl over the last 100 episodes".into(),
        side(base, "aff", last),
        side(base, "rl", last),
    ));

    let early = MeanActions(Window::First(10));
    for (name, figure, key, claim) in [
        (
            "feedback",
            "fig13",
            "L",
            "the more feedback, the fewer actions, above all in the first episodes",
        ),
        (
            "consistency",
            "fig15",
            "C",
            "the more consistent the trainer, the fewer actions",
        ),
    ] {
        let d = by_name(name);
        let label = |v: f64| format!("{key} = {v}");
        checks.push(check(
            figure,
            d,
            claim,
            format!("{key} = 0.9 needs fewer actions than {key} = 0.1 over episodes 1–10"),
            side(d, &label(0.9), early),
            side(d, &label(0.1), early),
        ));
        for pair in super::experiments::LEVELS.windows(2) {
            let (small, big) = (pair[0], pair[1]);
            checks.push(check(
                figure,
                d,
                claim,
                format!(
                    "{key} = {big} needs fewer actions than {key} = {small} over episodes 1–10"
                ),
                side(d, &label(big), early),
                side(d, &label(small), early),
            ));
        }
    }

    let feedback = by_name("feedback");
    checks.push(check(
        "fig13",
        feedback,
        "even L = 0.3 needs fewer actions than RL + affordances",
        "L = 0.3 needs fewer actions than aff (L = 0) over episodes 1–10".into(),
        side(feedback, "L = 0.3", early),
        side(feedback, "aff (L = 0)", early),
    ));
    for curve in &feedback.experiment.curves {
        checks.push(check(
            "fig14",
            feedback,
            "after 50 episodes all reach reward > 0.8",
            format!(
                "{}: mean reward over the second half of the episodes is above 0.8",
                curve.label
            ),
            level("reward 0.8", 0.8),
            side(feedback, &curve.label, MeanReward(Window::SecondHalf)),
        ));
    }

    let consistency = by_name("consistency");
    for c in ["C = 0.1", "C = 0.3"] {
        checks.push(check(
            "fig15",
            consistency,
            "C < 0.5 slows learning",
            format!("{c} needs more actions than aff (no advice) over episodes 1–10"),
            side(consistency, "aff (L = 0)", early),
            side(consistency, c, early),
        ));
    }
    checks.push(check(
        "fig15",
        consistency,
        "C ≥ 0.5 still helps early",
        "C = 0.5 needs fewer actions than aff (no advice) over episodes 1–10".into(),
        side(consistency, "C = 0.5", early),
        side(consistency, "aff (L = 0)", early),
    ));

    let decay = by_name("decay");
    let (start, middle, end) = (
        MeanActions(Window::First(5)),
        MeanActions(Window::Between(21, 30)),
        MeanActions(Window::Last(10)),
    );
    for curve in decay
        .experiment
        .curves
        .iter()
        .filter(|c| c.method == crate::engine::Method::Irl)
    {
        checks.push(check(
            "fig17",
            decay,
            "actions rise again as advice fades",
            format!(
                "{}: more actions over episodes 21–30 than over episodes 1–5",
                curve.label
            ),
            side(decay, &curve.label, start),
            side(decay, &curve.label, middle),
        ));
        checks.push(check(
            "fig17",
            decay,
            "then fall after ~25 episodes",
            format!(
                "{}: fewer actions over the last 10 episodes than over episodes 21–30",
                curve.label
            ),
            side(decay, &curve.label, end),
            side(decay, &curve.label, middle),
        ));
    }
    checks
}

/// The value of `key` for curve `curve` in a figure's findings.
pub fn value_of(figure: &FigureFindings, key: &str, curve: &str) -> Option<f64> {
    figure
        .measures
        .iter()
        .find(|m| m.key == key)?
        .cells
        .iter()
        .find(|c| c.curve == curve)?
        .value
}

fn text_of(figure: &FigureFindings, key: &str, curve: &str) -> String {
    figure
        .measures
        .iter()
        .find(|m| m.key == key)
        .and_then(|m| m.cells.iter().find(|c| c.curve == curve))
        .map_or_else(|| "—".into(), |c| c.text.clone())
}

/// This run next to the paper's numbers, for one figure.
fn remarks(f: &FigureFindings) -> Vec<String> {
    let e = f.episodes;
    let t = |key: &str, curve: &str| text_of(f, key, curve);
    let v = |key: &str, curve: &str| value_of(f, key, curve);
    let mut out = Vec::new();
    match f.id.as_str() {
        "fig10" => {
            out.push(format!(
                "Paper: rl has no success before ~400 episodes. Here: the first rl success is in episode {}.",
                t("first_success", "rl")
            ));
            let rl_end = v("ma50_success_at_end", "rl").unwrap_or(0.0);
            out.push(format!(
                "Paper: rl reaches ~35 % success by episode 1000. Here: {} at episode {e} (moving average){}.",
                t("ma50_success_at_end", "rl"),
                if e < 1000 {
                    " — this run is shorter than the paper's"
                } else if rl_end < 0.175 {
                    " — far less than the paper's"
                } else {
                    ""
                }
            ));
            out.push(format!(
                "Paper: aff succeeds always and its actions fall from ~100 to < 20 within 100 episodes. Here: aff success {} at episode {e}; {} actions in episode 1; first episode below 20 actions: {}.",
                t("ma50_success_at_end", "aff"),
                t("mean_actions_1_1", "aff"),
                t("first_success_actions_below_20", "aff")
            ));
            out.push(format!(
                "In its successful episodes rl takes {} actions against aff's {} ({}): an rl episode only succeeds when no action fails, so its successes are close to the shortest path. What rl pays for is the failed episodes: {} actions per success against aff's {}.",
                t("success_actions_last_100", "rl"),
                t("success_actions_last_100", "aff"),
                Window::Last(100).describe(e),
                t("actions_per_success_last_100", "rl"),
                t("actions_per_success_last_100", "aff")
            ));
        }
        "fig11" => out.push(format!(
            "Paper: −1 at the start, falling until ~600 episodes, then rising toward ≈ −0.4. Here: {} in episode 1; the 50-episode moving average is lowest ({}) at episode {} and {} at episode {e}{}.",
            t("mean_reward_1_1", "rl"),
            t("lowest_ma50_reward", "rl"),
            t("episode_of_lowest_ma50_reward", "rl"),
            t("ma50_reward_at_end", "rl"),
            if v("ma50_reward_at_end", "rl").is_some_and(|r| r < -0.7) {
                ", far below the paper's ≈ −0.4 (our rl succeeds much less often)"
            } else {
                ""
            }
        )),
        "fig12" => out.push(format!(
            "Paper: −0.0024 in episode 1, > 0.8 after ~60 episodes. Here: {} in episode 1 ({} actions on average, each costing 0.01, before the first success), first episode above 0.8: {}.",
            t("mean_reward_1_1", "aff"),
            t("mean_actions_1_1", "aff"),
            t("first_reward_above_0.8", "aff")
        )),
        "fig13" | "fig15" => {
            let parts: Vec<String> = f
                .curves
                .iter()
                .map(|c| format!("{c}: {}", t("mean_actions_1_10", c)))
                .collect();
            out.push(format!(
                "Mean actions over episodes 1–10: {}.",
                parts.join("; ")
            ));
            let parts: Vec<String> = f
                .curves
                .iter()
                .map(|c| format!("{c}: {}", t("mean_actions_last_10", c)))
                .collect();
            out.push(format!(
                "Mean actions over {}: {}.",
                Window::Last(10).describe(e),
                parts.join("; ")
            ));
        }
        "fig14" | "fig16" => {
            let above = f
                .curves
                .iter()
                .filter(|c| v("mean_reward_second_half", c).is_some_and(|r| r > 0.8))
                .count();
            let parts: Vec<String> = f
                .curves
                .iter()
                .map(|c| format!("{c}: {}", t("first_reward_above_0.8", c)))
                .collect();
            out.push(format!(
                "{above} of {} curves have a mean reward above 0.8 over {}. First episode above 0.8: {}.",
                f.curves.len(),
                Window::SecondHalf.describe(e),
                parts.join("; ")
            ));
        }
        "fig17" => {
            let parts: Vec<String> = f
                .curves
                .iter()
                .filter(|c| c.starts_with("L0"))
                .map(|c| {
                    format!(
                        "{c}: {} → {} at episode {}",
                        t("mean_actions_1_5", c),
                        t("peak_ma5_actions", c),
                        t("episode_of_peak_ma5_actions", c)
                    )
                })
                .collect();
            out.push(format!(
                "Paper: the curves rise again and fall after ~25 episodes. Here, mean actions over episodes 1–5 → highest 5-episode moving average: {}.",
                parts.join("; ")
            ));
        }
        _ => {}
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(steps: &[f64]) -> Vec<EpisodeRow> {
        steps
            .iter()
            .enumerate()
            .map(|(i, &s)| EpisodeRow {
                episode: i as u32 + 1,
                runs: 4,
                success_rate: if s < 20.0 { 0.5 } else { 0.0 },
                failure_rate: 0.0,
                truncated_rate: 0.0,
                mean_steps: s,
                std_steps: Some(1.0),
                ci95_steps: Some(2.0),
                mean_steps_success: (s < 20.0).then_some(s),
                mean_reward: 1.0 - 0.01 * s,
                std_reward: Some(0.1),
                ci95_reward: Some(0.2),
                advice_rate: 0.0,
                advice_asked: 0,
                advice_answered: 0,
                advice_timed_out: 0,
                advice_rejected: 0,
                advice_given: 0,
                advice_followed: 0,
                asks: 0,
                attention: 0,
                budget_left: None,
                feedback_given: 0,
                feedback_right: 0,
                feedback_wrong: 0,
            })
            .collect()
    }

    #[test]
    fn moving_average_is_trailing_and_starts_with_the_episodes_so_far() {
        assert_eq!(
            moving_average(&[1.0, 2.0, 3.0, 4.0], 2),
            [1.0, 1.5, 2.5, 3.5]
        );
    }

    #[test]
    fn windows_resolve_against_the_curve_length() {
        assert_eq!(Window::Last(10).episodes(100), Some((91, 100)));
        assert_eq!(Window::Last(100).episodes(60), Some((1, 60)));
        assert_eq!(Window::SecondHalf.episodes(100), Some((51, 100)));
        assert_eq!(Window::Between(21, 30).episodes(20), None);
        assert_eq!(Window::First(10).describe(100), "episodes 1–10");
    }

    #[test]
    fn quantities_follow_their_definitions() {
        let r = rows(&[30.0, 25.0, 18.0, 40.0, 19.0]);
        assert_eq!(Quantity::FirstSuccess.value(&r), Some(3.0));
        assert_eq!(Quantity::FirstActionsBelow(20.0).value(&r), Some(3.0));
        assert_eq!(Quantity::FirstActionsBelow(10.0).value(&r), None);
        assert_eq!(
            Quantity::MeanActions(Window::First(2)).value(&r),
            Some(27.5)
        );
        assert_eq!(
            Quantity::SuccessActions(Window::Last(100)).value(&r),
            Some(18.5)
        );
        // 26.4 actions per episode and 0.2 successes per episode: 132 actions per success.
        let per_success = Quantity::ActionsPerSuccess(Window::Last(5))
            .value(&r)
            .unwrap();
        assert!((per_success - 132.0).abs() < 1e-9, "{per_success}");
        assert_eq!(Quantity::PeakSmoothedActions.value(&r), Some(26.4));
        assert_eq!(Quantity::EpisodeOfPeakSmoothedActions.value(&r), Some(5.0));
        let (low, high) = Quantity::MeanActions(Window::First(2))
            .interval(&r)
            .unwrap();
        assert_eq!((low, high), (Some(25.5), Some(29.5)));
    }

    #[test]
    fn verdicts_need_disjoint_intervals_to_hold() {
        let side = |v: f64, half: f64| Side {
            what: String::new(),
            curve: None,
            key: None,
            value: Some(v),
            low: Some(v - half),
            high: Some(v + half),
        };
        assert_eq!(verdict(&side(1.0, 0.1), &side(2.0, 0.1)), Verdict::Holds);
        assert_eq!(
            verdict(&side(1.0, 0.6), &side(2.0, 0.6)),
            Verdict::WithinNoise
        );
        assert_eq!(
            verdict(&side(2.0, 0.1), &side(1.0, 0.1)),
            Verdict::DoesNotHold
        );
        let undefined = Side {
            value: None,
            ..side(0.0, 0.0)
        };
        assert_eq!(verdict(&undefined, &side(1.0, 0.1)), Verdict::NotMeasurable);
    }

    #[test]
    fn values_print_with_their_unit() {
        assert_eq!(Unit::Episode.format(Some(61.0), 100), "61");
        assert_eq!(Unit::Episode.format(None, 100), "not within 100");
        assert_eq!(Unit::Rate.format(Some(0.0496), 100), "5.0 %");
        assert_eq!(Unit::Actions.format(Some(17.123), 100), "17.1");
        assert_eq!(Unit::Reward.format(Some(-1.0058), 100), "-1.006");
        assert_eq!(Unit::Actions.format(None, 100), "—");
    }
}
