//! Aggregating episodes over runs with exact integer sums, and the statistics of `episodes.csv`.
//!
//! A tally holds only integers: counts of outcomes, sums and sums of squares of steps and of the
//! reward in hundredths (the reward of an episode follows exactly from its outcome and length).
//! Tallies merge by addition, so the aggregate — and every byte of `episodes.csv` — is the same
//! however runs were split over threads, batches, jobs or workers.

use crate::engine::external::AdviceTraffic;
use crate::engine::{AdviceCounts, EpisodeRecord, Outcome, PlainEpisode, Sink, TeachingCounts};
use crate::output::{AtomicFile, Cells, OutputError, header_line, write_csv, write_csv_parallel};
use irlab_schemas::ipc::EpisodeSums;
use irlab_schemas::manifest::AdviceSummary;
use irlab_schemas::rows::{EpisodeRow, EvalRow, RunRow, SummaryRow};
use statrs::distribution::{ContinuousCDF, StudentsT};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

macro_rules! define_tally {
    ($($(#[doc = $doc:literal])* $name:ident: $aggregate:ty => $wire:ty),* $(,)?) => {
        /// Integer sums over the runs of one episode; its fields are those of
        /// `irlab_schemas::episode_sum_fields!`. All zero is the empty tally (`Default`), so
        /// a point's tallies come from zeroed memory (`Tallies::new`).
        #[derive(Debug, Default, Clone, Copy, PartialEq, Eq, bytemuck::Zeroable)]
        pub struct EpisodeTally {
            $($(#[doc = $doc])* pub $name: $aggregate,)*
        }

        impl EpisodeTally {
            pub fn merge(&mut self, other: &EpisodeTally) {
                $(self.$name += other.$name;)*
            }

            /// The message and journal form of this tally.
            pub fn to_sums(&self) -> EpisodeSums {
                EpisodeSums {
                    $($name: self.$name.into(),)*
                }
            }

            pub fn from_sums(sums: &EpisodeSums) -> EpisodeTally {
                EpisodeTally {
                    $($name: sums.$name.into(),)*
                }
            }
        }
    };
}

irlab_schemas::episode_sum_fields!(define_tally);

impl EpisodeTally {
    /// The tally of one episode of one run. Every field is named (no `..` rest), so a field
    /// added to the list does not compile until it says where its value comes from.
    pub fn of(record: &EpisodeRecord) -> EpisodeTally {
        let steps = record.steps as u64;
        let reward = record.outcome.reward_centi(record.steps);
        let success = record.outcome == Outcome::Success;
        let t = &record.teaching;
        let eval = record.eval;
        let e = eval.unwrap_or_default();
        let run = record.run_total;
        let r = run.unwrap_or_default();
        EpisodeTally {
            runs: 1,
            successes: success as u64,
            failures: (record.outcome == Outcome::Failure) as u64,
            truncations: (record.outcome == Outcome::Truncated) as u64,
            steps,
            steps_sq: (steps as u128).pow(2),
            success_steps: if success { steps } else { 0 },
            reward_centi: reward,
            reward_centi_sq: (reward.unsigned_abs() as u128).pow(2),
            advised: record.advised as u64,
            asked: record.advice.asked as u64,
            answered: record.advice.answered as u64,
            timed_out: record.advice.timed_out as u64,
            rejected: record.advice.rejected as u64,
            given: t.given as u64,
            asks: t.asks as u64,
            attention: t.attention as u64,
            budget_left: t.budget_left.unwrap_or(0),
            budget_runs: t.budget_left.is_some() as u64,
            budget_out: t.budget_out as u64,
            feedback_given: t.feedback_given as u64,
            feedback_right: t.feedback_right as u64,
            feedback_wrong: t.feedback_wrong as u64,
            eval_runs: eval.is_some() as u64,
            eval_episodes: e.episodes as u64,
            eval_successes: e.successes as u64,
            eval_failures: e.failures as u64,
            eval_truncations: e.truncations as u64,
            eval_steps: e.steps,
            eval_steps_sq: (e.steps as u128).pow(2),
            eval_reward_centi: e.reward_centi,
            eval_reward_centi_sq: (e.reward_centi.unsigned_abs() as u128).pow(2),
            run_ends: run.is_some() as u64,
            run_reward_centi: r.reward_centi,
            run_reward_centi_sq: (r.reward_centi.unsigned_abs() as u128).pow(2),
            run_eval_reward_centi: r.eval_reward_centi,
        }
    }

    /// `merge(&of(record))`. An episode without evaluation that does not end its run (all but
    /// one in a thousand, usually) adds only the fields it can change — its outcome, steps and
    /// reward, and the teaching and advice counts where it has any — instead of a
    /// read-modify-write of every field, which cost the fastest kernels 40 % of their
    /// throughput. A test keeps both ways equal.
    pub fn add(&mut self, record: &EpisodeRecord) {
        if record.eval.is_some() || record.run_total.is_some() {
            self.merge(&EpisodeTally::of(record));
            return;
        }
        self.add_outcome(record.steps, record.outcome, record.advised);
        // No teacher, or the paper's (attention where advice is given, answered at once): the
        // two sums they have; anything else, every count.
        let t = &record.teaching;
        self.given += t.given as u64;
        self.attention += t.attention as u64;
        if *t != TeachingCounts::random(t.given) {
            self.asks += t.asks as u64;
            self.budget_left += t.budget_left.unwrap_or(0);
            self.budget_runs += t.budget_left.is_some() as u64;
            self.budget_out += t.budget_out as u64;
            self.feedback_given += t.feedback_given as u64;
            self.feedback_right += t.feedback_right as u64;
            self.feedback_wrong += t.feedback_wrong as u64;
        }
        let a = &record.advice;
        self.asked += a.asked as u64;
        self.answered += a.answered as u64;
        if *a != AdviceCounts::builtin(a.asked) {
            self.timed_out += a.timed_out as u64;
            self.rejected += a.rejected as u64;
        }
    }

    /// The sums every episode without evaluation or run end changes: one run, its outcome,
    /// actions, reward and advised actions.
    #[inline]
    fn add_outcome(&mut self, steps: u32, outcome: Outcome, advised: u32) {
        let reward = outcome.reward_centi(steps);
        let steps = steps as u64;
        // Without branches: the outcomes follow no pattern a predictor could learn.
        let success = (outcome == Outcome::Success) as u64;
        self.runs += 1;
        self.successes += success;
        self.failures += (outcome == Outcome::Failure) as u64;
        self.truncations += (outcome == Outcome::Truncated) as u64;
        self.success_steps += success * steps;
        self.steps += steps;
        self.steps_sq += (steps as u128).pow(2);
        self.reward_centi += reward;
        self.reward_centi_sq += (reward.unsigned_abs() as u128).pow(2);
        self.advised += advised as u64;
    }

    /// `add(&plain.record())`: the fields a plain episode changes.
    #[inline]
    pub fn add_plain(&mut self, plain: PlainEpisode) {
        self.add_outcome(plain.steps, plain.outcome, plain.advised);
        let advised = plain.advised as u64;
        self.given += advised;
        self.attention += advised;
        self.asked += advised;
        self.answered += advised;
    }

    /// Whether these sums are what `runs` runs of at most `max_steps` actions can give: the
    /// outcomes add up to the runs, the steps fit, the reward is the one the outcomes and
    /// steps decide, and the sums of squares lie between what the sums allow (Cauchy–Schwarz:
    /// so the statistics' `n Σx² − (Σx)²` is never negative). Sums read from a file or another
    /// process are checked with it before they are aggregated.
    pub fn check(&self, runs: u64, max_steps: u32) -> Result<(), String> {
        let wide = |v: u64| v as u128;
        if self.runs != runs {
            return Err(format!("sums of {} runs, not {runs}", self.runs));
        }
        let outcomes = wide(self.successes) + wide(self.failures) + wide(self.truncations);
        if outcomes != wide(runs) {
            return Err(format!(
                "{} successes, {} failures and {} truncations in {runs} runs",
                self.successes, self.failures, self.truncations
            ));
        }
        let most = wide(runs) * max_steps as u128;
        if wide(self.steps) < wide(runs) || wide(self.steps) > most {
            return Err(format!(
                "{} actions in {runs} runs of 1 to {max_steps} actions",
                self.steps
            ));
        }
        if self.success_steps > self.steps || self.advised > self.steps {
            return Err(format!(
                "{} actions, of them {} in successful runs and {} advised",
                self.steps, self.success_steps, self.advised
            ));
        }
        let reward = 101 * self.successes as i128 - 99 * self.failures as i128 - self.steps as i128;
        if self.reward_centi as i128 != reward {
            return Err(format!(
                "a reward of {} hundredths where the outcomes and actions give {reward}",
                self.reward_centi
            ));
        }
        let squares = [
            (
                "actions",
                wide(self.steps),
                self.steps_sq,
                max_steps as u128,
            ),
            (
                "rewards",
                self.reward_centi.unsigned_abs() as u128,
                self.reward_centi_sq,
                max_steps as u128 + 100,
            ),
        ];
        for (what, sum, sum_sq, largest) in squares {
            // (Σx)² ≤ n Σx² and Σx² ≤ max |x| Σ|x| ≤ n max² (all within u128 for bounded runs).
            let at_least = wide(runs)
                .checked_mul(sum_sq)
                .is_none_or(|n_sq| n_sq >= sum * sum);
            let at_most = sum_sq <= wide(runs).saturating_mul(largest * largest);
            let fits = at_least && at_most;
            if !fits {
                return Err(format!(
                    "a sum of squared {what} {sum_sq} that no {runs} runs with a sum of {sum} give"
                ));
            }
        }
        Ok(())
    }

    /// The `episodes.csv` row of this tally; `episode` is 1-based.
    pub fn row(&self, episode: u32) -> EpisodeRow {
        let n = self.runs;
        let rate = |k: u64| k as f64 / n as f64;
        let steps = Moments::new(n, self.steps as i128, self.steps_sq, 1.0);
        let reward = Moments::new(n, self.reward_centi as i128, self.reward_centi_sq, 100.0);
        EpisodeRow {
            episode,
            runs: n,
            success_rate: rate(self.successes),
            failure_rate: rate(self.failures),
            truncated_rate: rate(self.truncations),
            mean_steps: steps.mean,
            std_steps: steps.std,
            ci95_steps: steps.ci95,
            mean_steps_success: (self.successes > 0)
                .then(|| self.success_steps as f64 / self.successes as f64),
            mean_reward: reward.mean,
            std_reward: reward.std,
            ci95_reward: reward.ci95,
            advice_rate: if self.steps == 0 {
                0.0
            } else {
                self.advised as f64 / self.steps as f64
            },
            advice_asked: self.asked,
            advice_answered: self.answered,
            advice_timed_out: self.timed_out,
            advice_rejected: self.rejected,
            advice_given: self.given,
            advice_followed: self.advised,
            asks: self.asks,
            attention: self.attention,
            budget_left: (self.budget_runs > 0)
                .then(|| self.budget_left as f64 / self.budget_runs as f64),
            feedback_given: self.feedback_given,
            feedback_right: self.feedback_right,
            feedback_wrong: self.feedback_wrong,
        }
    }

    /// The `evals.csv` row of the evaluation after this episode (1-based `episode`), if one
    /// was run.
    pub fn eval_row(&self, episode: u32) -> Option<EvalRow> {
        let n = self.eval_runs;
        if n == 0 {
            return None;
        }
        // Every run has the same number of evaluation episodes.
        let per_run = (self.eval_episodes / n) as f64;
        let steps = Moments::new(n, self.eval_steps as i128, self.eval_steps_sq, per_run);
        let reward = Moments::new(
            n,
            self.eval_reward_centi as i128,
            self.eval_reward_centi_sq,
            100.0 * per_run,
        );
        let rate = |k: u64| k as f64 / self.eval_episodes as f64;
        Some(EvalRow {
            after_episode: episode,
            runs: n,
            success_rate: rate(self.eval_successes),
            mean_steps: steps.mean,
            ci95_steps: steps.ci95,
            mean_reward: reward.mean,
            ci95_reward: reward.ci95,
            truncated_rate: rate(self.eval_truncations),
        })
    }
}

/// The sums of one episode's plain episodes (`PlainEpisode`) over runs, from which every field
/// of their `EpisodeTally` follows exactly (`add_to`): the reward is 101 · successes − 99 ·
/// failures − actions, and the square of an outcome's reward c − s sums to n c² − 2 c Σs + Σs².
/// In one cache line, where an `EpisodeTally` spans more than five: adding a plain episode to
/// one cost the fastest kernel a fifth of its time, most of it waiting for a tally's lines.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
#[repr(C, align(64))]
struct PlainTally {
    /// Episodes per outcome (`Outcome as usize`), and in all (the last).
    count: [u32; 4],
    /// Σ actions per outcome.
    steps: [u64; 3],
    steps_sq: u64,
    advised: u64,
}

impl PlainTally {
    /// Episodes it takes before its sums are added to an `EpisodeTally`: with fewer than
    /// `STEPS` actions each, Σ actions² stays below 2⁶².
    const EPISODES: u32 = 1 << 20;
    /// An episode is added here only with fewer actions than this.
    const STEPS: u32 = 1 << 21;

    /// Adds `plain`, or says it cannot (it is full, or `plain` too long) and changes nothing.
    #[inline]
    fn add(&mut self, plain: PlainEpisode) -> bool {
        if self.count[3] == Self::EPISODES || plain.steps >= Self::STEPS {
            return false;
        }
        let steps = plain.steps as u64;
        self.count[plain.outcome as usize] += 1;
        self.count[3] += 1;
        self.steps[plain.outcome as usize] += steps;
        self.steps_sq += steps * steps;
        self.advised += plain.advised as u64;
        true
    }

    /// Adds its sums to `tally`, as `EpisodeTally::add_plain` of each of its episodes would.
    fn add_to(&self, tally: &mut EpisodeTally) {
        let [successes, failures, truncations, runs] = self.count.map(u64::from);
        let [success_steps, failure_steps, truncation_steps] = self.steps;
        let steps = success_steps + failure_steps + truncation_steps;
        let reward = 101 * successes as i64 - 99 * failures as i64 - steps as i64;
        let wide = |v: u64| v as i128;
        let reward_sq = 101 * 101 * wide(successes) + 99 * 99 * wide(failures)
            - 2 * 101 * wide(success_steps)
            + 2 * 99 * wide(failure_steps)
            + wide(self.steps_sq);
        let plain = EpisodeTally {
            runs,
            successes,
            failures,
            truncations,
            steps,
            steps_sq: self.steps_sq as u128,
            success_steps,
            reward_centi: reward,
            reward_centi_sq: reward_sq as u128,
            advised: self.advised,
            given: self.advised,
            attention: self.advised,
            asked: self.advised,
            answered: self.advised,
            ..EpisodeTally::default()
        };
        tally.merge(&plain);
    }
}

/// Mean, sample standard deviation and 95 % confidence half-width from exact integer sums of
/// values scaled by `scale`.
struct Moments {
    mean: f64,
    std: Option<f64>,
    ci95: Option<f64>,
}

impl Moments {
    fn new(n: u64, sum: i128, sum_sq: u128, scale: f64) -> Moments {
        // One division each, so that exact decimals print as such (−5.262, not −5.2620000000000005).
        let mean = sum as f64 / (n as f64 * scale);
        if n < 2 {
            return Moments {
                mean,
                std: None,
                ci95: None,
            };
        }
        // n Σx² − (Σx)² is exact and non-negative (Cauchy–Schwarz).
        let numerator = (n as u128) * sum_sq - sum.unsigned_abs().pow(2);
        let variance = numerator as f64 / (n as f64 * (n - 1) as f64 * scale * scale);
        let std = variance.sqrt();
        let ci95 = t_quantile_975(n - 1) * std / (n as f64).sqrt();
        Moments {
            mean,
            std: Some(std),
            ci95: Some(ci95),
        }
    }
}

/// The 97.5 % quantile of Student's t with `dof` degrees of freedom. Inverting the CDF takes
/// microseconds and the rows of a file nearly always share their run count, so the last value
/// is remembered.
fn t_quantile_975(dof: u64) -> f64 {
    use std::cell::Cell;
    thread_local! {
        static LAST: Cell<Option<(u64, f64)>> = const { Cell::new(None) };
    }
    LAST.with(|last| match last.get() {
        Some((known, value)) if known == dof => value,
        _ => {
            let value = StudentsT::new(0.0, 1.0, dof as f64)
                .expect("positive degrees of freedom")
                .inverse_cdf(0.975);
            last.set(Some((dof, value)));
            value
        }
    })
}

/// Per-episode tallies of one experiment (or one part of it).
///
/// The plain episodes (`Sink::plain_episode`), nearly all of them, are added to a compact
/// `PlainTally` per episode, the rest to the episode's `EpisodeTally`; an episode's tally
/// (`episodes`) is the two together.
#[derive(Debug, Clone)]
pub struct Tallies {
    others: Vec<EpisodeTally>,
    /// Empty until the first plain episode (tallies read from results have none).
    plain: Vec<PlainTally>,
}

impl Tallies {
    /// Empty tallies of `episodes` episodes, in memory the system hands out zeroed (and maps on
    /// first write) rather than memory filled with zeros here.
    pub fn new(episodes: u32) -> Tallies {
        Tallies::from_episodes(bytemuck::zeroed_vec(episodes as usize))
    }

    pub fn from_episodes(episodes: Vec<EpisodeTally>) -> Tallies {
        Tallies {
            others: episodes,
            plain: Vec::new(),
        }
    }

    /// The tally of every episode, in order.
    pub fn episodes(&self) -> impl ExactSizeIterator<Item = EpisodeTally> + '_ {
        self.others.iter().enumerate().map(|(e, others)| {
            let mut tally = *others;
            if let Some(plain) = self.plain.get(e) {
                plain.add_to(&mut tally);
            }
            tally
        })
    }

    /// Every episode in one tally.
    pub fn total(&self) -> EpisodeTally {
        let mut total = EpisodeTally::default();
        for tally in self.episodes() {
            total.merge(&tally);
        }
        total
    }

    /// `total().steps` without the rest of the total: the env-steps of every episode.
    pub fn steps(&self) -> u64 {
        let others: u64 = self.others.iter().map(|t| t.steps).sum();
        let plain: u64 = self.plain.iter().flat_map(|t| t.steps).sum();
        others + plain
    }

    /// Adds `tally` to episode `episode` (0-based).
    pub fn merge_episode(&mut self, episode: usize, tally: &EpisodeTally) {
        self.others[episode].merge(tally);
    }

    pub fn merge(&mut self, other: &Tallies) {
        for (mine, theirs) in self.others.iter_mut().zip(other.episodes()) {
            mine.merge(&theirs);
        }
    }

    /// What the files need of these tallies, in one pass over the episodes: each episode's
    /// tally is put together from its two parts (336 bytes) once, not once per figure.
    pub fn scan(&self) -> Scan {
        let mut scan = Scan {
            rows: Vec::with_capacity(self.others.len()),
            evals: Vec::new(),
            total: EpisodeTally::default(),
            budget_out: 0,
            budget_out_weighted: 0,
            eval_episodes_per_run: None,
        };
        for (e, tally) in (1..).zip(self.episodes()) {
            scan.rows.push(tally.row(e));
            if let Some(row) = tally.eval_row(e) {
                scan.evals.push(row);
                scan.eval_episodes_per_run
                    .get_or_insert(tally.eval_episodes / tally.eval_runs);
            }
            scan.budget_out += tally.budget_out;
            scan.budget_out_weighted += u64::from(e) * tally.budget_out;
            scan.total.merge(&tally);
        }
        scan
    }
}

/// One pass over a point's episodes (`Tallies::scan`): its rows of `episodes.csv` and
/// `evals.csv`, the tally of all its episodes, and the sums its summary needs besides.
#[derive(Debug)]
pub struct Scan {
    pub rows: Vec<EpisodeRow>,
    pub evals: Vec<EvalRow>,
    pub total: EpisodeTally,
    /// Σ budget_out over the episodes, and Σ episode · budget_out.
    budget_out: u64,
    budget_out_weighted: u64,
    /// Evaluation episodes per run at an evaluation; `None` when no run was evaluated.
    eval_episodes_per_run: Option<u64>,
}

impl Scan {
    /// The experiment in a few numbers (`summary.csv`); `threshold_steps` is the level of
    /// `episode_to_threshold`.
    pub fn summary(&self, threshold_steps: f64) -> SummaryRow {
        let (rows, total) = (&self.rows, &self.total);
        let runs = total.run_ends;
        let per_run = |sum: u64| {
            if runs == 0 {
                0.0
            } else {
                sum as f64 / runs as f64
            }
        };
        let auc = Moments::new(
            runs.max(1),
            total.run_reward_centi as i128,
            total.run_reward_centi_sq,
            100.0,
        );
        let mean_reward = |window: &[EpisodeRow]| {
            window.iter().map(|r| r.mean_reward).sum::<f64>() / window.len().max(1) as f64
        };
        let episodes = rows.len();
        let last_tenth = episodes.div_ceil(10).max(1).min(episodes);
        let steps: Vec<f64> = rows.iter().map(|r| r.mean_steps).collect();
        SummaryRow {
            runs,
            episodes: episodes as u32,
            auc_reward: auc.mean,
            auc_reward_ci95: auc.ci95,
            reward_first_10: mean_reward(&rows[..episodes.min(10)]),
            reward_last_10pct: mean_reward(&rows[episodes - last_tenth..]),
            episode_to_threshold: episode_to_threshold(&steps, threshold_steps),
            advice_given: per_run(total.given),
            advice_followed: per_run(total.advised),
            asks: per_run(total.asks),
            attention: per_run(total.attention),
            budget_spent_by_episode: (self.budget_out > 0)
                .then(|| self.budget_out_weighted as f64 / self.budget_out as f64),
            feedback_given: per_run(total.feedback_given),
            feedback_right: per_run(total.feedback_right),
            feedback_wrong: per_run(total.feedback_wrong),
            // Each evaluation point's reward is a run's mean over its evaluation episodes.
            eval_auc_reward: self.eval_episodes_per_run.map(|per_point| {
                total.run_eval_reward_centi as f64 / (runs.max(1) * per_point) as f64 / 100.0
            }),
        }
    }
}

/// Width of the moving average of `episode_to_threshold`.
pub const THRESHOLD_WINDOW: usize = 10;

/// The first episode (1-based) from which the trailing `THRESHOLD_WINDOW`-episode moving
/// average of `steps` stays at or below `level` to the end; `None` if the last one is above.
pub fn episode_to_threshold(steps: &[f64], level: f64) -> Option<u32> {
    let average = |e: usize| {
        let from = (e + 1).saturating_sub(THRESHOLD_WINDOW);
        steps[from..=e].iter().sum::<f64>() / (e + 1 - from) as f64
    };
    let mut first = None;
    for e in (0..steps.len()).rev() {
        if average(e) > level {
            break;
        }
        first = Some(e as u32 + 1);
    }
    first
}

impl PartialEq for Tallies {
    /// Equal when every episode's tally is, however it was added up.
    fn eq(&self, other: &Tallies) -> bool {
        self.episodes().eq(other.episodes())
    }
}

impl Eq for Tallies {}

impl Sink for Tallies {
    fn episode(&mut self, _run: u64, episode: u32, record: EpisodeRecord) {
        self.others[episode as usize].add(&record);
    }

    /// Inlined into the batch engine's drain, where it runs once per episode; whatever else it
    /// may have to do is out of line (`Tallies::add_plain_rarely`).
    #[inline]
    fn plain_episode(&mut self, _run: u64, episode: u32, plain: PlainEpisode) {
        let added = self
            .plain
            .get_mut(episode as usize)
            .is_some_and(|tally| tally.add(plain));
        if !added {
            self.add_plain_rarely(episode, plain);
        }
    }
}

impl Tallies {
    /// `plain_episode` where the plain tallies are not allocated yet, or the episode's is full,
    /// or the episode too long for it.
    #[cold]
    #[inline(never)]
    fn add_plain_rarely(&mut self, episode: u32, plain: PlainEpisode) {
        if self.plain.is_empty() {
            self.plain = vec![PlainTally::default(); self.others.len()];
        }
        let e = episode as usize;
        if !self.plain[e].add(plain) {
            // Its sums and the episode go to the episode's `EpisodeTally`.
            self.plain[e].add_to(&mut self.others[e]);
            self.plain[e] = PlainTally::default();
            self.others[e].add_plain(plain);
        }
    }
}

/// Every episode of every run, for `runs.csv`.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct RunRecords {
    pub records: Vec<(u64, u32, EpisodeRecord)>,
}

impl RunRecords {
    /// Sorted by run, then episode.
    pub fn into_rows(mut self) -> impl Iterator<Item = RunRow> {
        self.records
            .sort_unstable_by_key(|&(run, episode, _)| (run, episode));
        self.records
            .into_iter()
            .map(|(run, episode, record)| RunRow {
                run,
                episode: episode + 1,
                steps: record.steps,
                outcome: record.outcome.name().into(),
                reward: record.outcome.reward_centi(record.steps) as f64 / 100.0,
                advised: record.advised,
                advice_given: record.teaching.given,
                asks: record.teaching.asks,
                attention: record.teaching.attention,
                budget_left: record.teaching.budget_left,
                feedback_given: record.teaching.feedback_given,
                feedback_right: record.teaching.feedback_right,
                feedback_wrong: record.teaching.feedback_wrong,
            })
    }
}

impl Sink for RunRecords {
    fn episode(&mut self, run: u64, episode: u32, record: EpisodeRecord) {
        self.records.push((run, episode, record));
    }
    /// Out of line: beside the tallies (`(Tallies, Option<RunRecords>)`), the push would make
    /// the batch engine's drain loop keep a large frame for a sink that is most often absent.
    #[inline(never)]
    fn plain_episode(&mut self, run: u64, episode: u32, plain: PlainEpisode) {
        self.episode(run, episode, plain.record());
    }
}

/// Both aggregates at once.
impl<A: Sink, B: Sink> Sink for (A, B) {
    fn episode(&mut self, run: u64, episode: u32, record: EpisodeRecord) {
        self.0.episode(run, episode, record);
        self.1.episode(run, episode, record);
    }
    #[inline]
    fn plain_episode(&mut self, run: u64, episode: u32, plain: PlainEpisode) {
        self.0.plain_episode(run, episode, plain);
        self.1.plain_episode(run, episode, plain);
    }
    fn run_finished(&mut self, run: u64, q: &[f32]) {
        self.0.run_finished(run, q);
        self.1.run_finished(run, q);
    }
    fn wants_tables(&self) -> bool {
        self.0.wants_tables() || self.1.wants_tables()
    }
}

/// An aggregate that may be switched off.
impl<S: Sink> Sink for Option<S> {
    fn episode(&mut self, run: u64, episode: u32, record: EpisodeRecord) {
        if let Some(sink) = self {
            sink.episode(run, episode, record);
        }
    }
    #[inline]
    fn plain_episode(&mut self, run: u64, episode: u32, plain: PlainEpisode) {
        if let Some(sink) = self {
            sink.plain_episode(run, episode, plain);
        }
    }
    fn run_finished(&mut self, run: u64, q: &[f32]) {
        if let Some(sink) = self {
            sink.run_finished(run, q);
        }
    }
    fn wants_tables(&self) -> bool {
        self.as_ref().is_some_and(S::wants_tables)
    }
}

/// Column names of `episodes.csv`.
pub const EPISODE_COLUMNS: [&str; 25] = [
    "episode",
    "runs",
    "success_rate",
    "failure_rate",
    "truncated_rate",
    "mean_steps",
    "std_steps",
    "ci95_steps",
    "mean_steps_success",
    "mean_reward",
    "std_reward",
    "ci95_reward",
    "advice_rate",
    "advice_asked",
    "advice_answered",
    "advice_timed_out",
    "advice_rejected",
    "advice_given",
    "advice_followed",
    "asks",
    "attention",
    "budget_left",
    "feedback_given",
    "feedback_right",
    "feedback_wrong",
];

/// Appends the cells of an `episodes.csv` row in column order.
pub fn episode_cells(cells: &mut Cells, row: &EpisodeRow) {
    cells
        .int(row.episode)
        .int(row.runs)
        .float(row.success_rate)
        .float(row.failure_rate)
        .float(row.truncated_rate)
        .float(row.mean_steps)
        .maybe(row.std_steps)
        .maybe(row.ci95_steps)
        .maybe(row.mean_steps_success)
        .float(row.mean_reward)
        .maybe(row.std_reward)
        .maybe(row.ci95_reward)
        .float(row.advice_rate)
        .int(row.advice_asked)
        .int(row.advice_answered)
        .int(row.advice_timed_out)
        .int(row.advice_rejected)
        .int(row.advice_given)
        .int(row.advice_followed)
        .int(row.asks)
        .int(row.attention)
        .maybe(row.budget_left)
        .int(row.feedback_given)
        .int(row.feedback_right)
        .int(row.feedback_wrong);
}

/// Column names of `evals.csv`.
pub const EVAL_COLUMNS: [&str; 8] = [
    "after_episode",
    "runs",
    "success_rate",
    "mean_steps",
    "ci95_steps",
    "mean_reward",
    "ci95_reward",
    "truncated_rate",
];

pub fn eval_cells(cells: &mut Cells, row: &EvalRow) {
    cells
        .int(row.after_episode)
        .int(row.runs)
        .float(row.success_rate)
        .float(row.mean_steps)
        .maybe(row.ci95_steps)
        .float(row.mean_reward)
        .maybe(row.ci95_reward)
        .float(row.truncated_rate);
}

/// Column names of `summary.csv`.
pub const SUMMARY_COLUMNS: [&str; 17] = [
    "runs",
    "episodes",
    "auc_reward",
    "auc_reward_ci95",
    "reward_first_10",
    "reward_last_10pct",
    "episode_to_threshold",
    "advice_given",
    "advice_followed",
    "asks",
    "attention",
    "budget_spent_by_episode",
    "feedback_given",
    "feedback_right",
    "feedback_wrong",
    "eval_auc_reward",
    "threshold_steps",
];

pub fn summary_cells(cells: &mut Cells, row: &SummaryRow, threshold_steps: f64) {
    cells
        .int(row.runs)
        .int(row.episodes)
        .float(row.auc_reward)
        .maybe(row.auc_reward_ci95)
        .float(row.reward_first_10)
        .float(row.reward_last_10pct)
        .maybe_int(row.episode_to_threshold)
        .float(row.advice_given)
        .float(row.advice_followed)
        .float(row.asks)
        .float(row.attention)
        .maybe(row.budget_spent_by_episode)
        .float(row.feedback_given)
        .float(row.feedback_right)
        .float(row.feedback_wrong)
        .maybe(row.eval_auc_reward)
        .float(threshold_steps);
}

/// Column names of `runs.csv`.
pub const RUN_COLUMNS: [&str; 13] = [
    "run",
    "episode",
    "steps",
    "outcome",
    "reward",
    "advised",
    "advice_given",
    "asks",
    "attention",
    "budget_left",
    "feedback_given",
    "feedback_right",
    "feedback_wrong",
];

pub fn run_cells(cells: &mut Cells, row: &RunRow) {
    cells
        .int(row.run)
        .int(row.episode)
        .int(row.steps)
        .text(&row.outcome)
        .float(row.reward)
        .int(row.advised)
        .int(row.advice_given)
        .int(row.asks)
        .int(row.attention)
        .maybe_int(row.budget_left)
        .int(row.feedback_given)
        .int(row.feedback_right)
        .int(row.feedback_wrong);
}

/// Files of an experiment's results.
pub use crate::output::names::{
    EPISODES as EPISODES_CSV, EVALS as EVALS_CSV, SUMMARY as SUMMARY_CSV,
};

/// Writes one experiment's `episodes.csv`, `summary.csv` and, when runs were evaluated,
/// `evals.csv` into `dir`.
pub fn write_experiment(dir: &Path, tallies: &Tallies, threshold_steps: f64) -> anyhow::Result<()> {
    let scan = tallies.scan();
    write_csv(
        &dir.join(EPISODES_CSV),
        &EPISODE_COLUMNS,
        &scan.rows,
        episode_cells,
    )?;
    write_csv(
        &dir.join(SUMMARY_CSV),
        &SUMMARY_COLUMNS,
        [scan.summary(threshold_steps)],
        |cells, r| summary_cells(cells, &r, threshold_steps),
    )?;
    if !scan.evals.is_empty() {
        write_csv(&dir.join(EVALS_CSV), &EVAL_COLUMNS, &scan.evals, eval_cells)?;
    }
    Ok(())
}

/// One point of a sweep for its files: its id, its tallies, its `threshold_steps`.
pub type PointTallies<'a> = (u32, &'a Tallies, f64);

/// What a sweep's `summary.csv`, `evals.csv` and manifest need of a point whose `episodes.csv`
/// rows are written: a few hundred bytes, where its tallies are 336 per episode.
#[derive(Debug)]
pub struct PointDigest {
    pub id: u32,
    pub threshold_steps: f64,
    pub summary: SummaryRow,
    pub evals: Vec<EvalRow>,
    pub total: EpisodeTally,
}

impl PointDigest {
    pub fn of(&(id, tallies, threshold_steps): &PointTallies) -> PointDigest {
        PointDigest::of_scan(id, threshold_steps, tallies.scan())
    }

    /// The digest of point `id`, from the scan of its tallies.
    fn of_scan(id: u32, threshold_steps: f64, scan: Scan) -> PointDigest {
        PointDigest {
            id,
            threshold_steps,
            summary: scan.summary(threshold_steps),
            evals: scan.evals,
            total: scan.total,
        }
    }
}

/// A sweep's points for its files: their tallies, or the digests `SweepEpisodes` kept while it
/// wrote their `episodes.csv` rows (and freed their tallies).
pub enum SweepPoints<'a> {
    Tallies(Vec<PointTallies<'a>>),
    Streamed(SweepEpisodes),
}

/// Writes a sweep's `episodes.csv`, `summary.csv` and, when a point's runs were evaluated,
/// `evals.csv` into `dir`: the experiment files with a leading `point` column. Returns the tally
/// of every point's every episode (for the manifest's totals).
pub fn write_sweep(dir: &Path, points: SweepPoints) -> anyhow::Result<EpisodeTally> {
    let digests = match points {
        SweepPoints::Streamed(episodes) => episodes.finish()?,
        SweepPoints::Tallies(points) => {
            let rows: Vec<(u32, u32, EpisodeTally)> = points
                .iter()
                .flat_map(|&(id, tallies, _)| {
                    (1..).zip(tallies.episodes()).map(move |(e, t)| (id, e, t))
                })
                .collect();
            write_csv_parallel(
                &dir.join(EPISODES_CSV),
                &with_point(&EPISODE_COLUMNS),
                &rows,
                EPISODE_ROWS_PER_PART,
                |cells, &(id, episode, tally)| point_episode_cells(cells, id, episode, &tally),
            )?;
            digests(&points)
        }
    };
    write_csv(
        &dir.join(SUMMARY_CSV),
        &with_point(&SUMMARY_COLUMNS),
        &digests,
        |cells, d| summary_cells(cells.int(d.id), &d.summary, d.threshold_steps),
    )?;
    if digests.iter().any(|d| !d.evals.is_empty()) {
        write_csv(
            &dir.join(EVALS_CSV),
            &with_point(&EVAL_COLUMNS),
            digests
                .iter()
                .flat_map(|d| d.evals.iter().map(|r| (d.id, r))),
            |cells, (id, r)| eval_cells(cells.int(id), r),
        )?;
    }
    let mut total = EpisodeTally::default();
    for d in &digests {
        total.merge(&d.total);
    }
    Ok(total)
}

/// Rows of `episodes.csv` formatted together on one core: a few hundred kilobytes of text, so
/// that the cores take turns often while each write is large.
const EPISODE_ROWS_PER_PART: usize = 4096;

/// The points' digests, on every core: a point's summary takes a third of a millisecond, the
/// largest item of the end of a sweep after its last result.
fn digests(points: &[PointTallies]) -> Vec<PointDigest> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let chunk = points.len().div_ceil(cores).max(1);
    std::thread::scope(|scope| {
        let parts: Vec<_> = points
            .chunks(chunk)
            .map(|part| scope.spawn(|| part.iter().map(PointDigest::of).collect::<Vec<_>>()))
            .collect();
        parts
            .into_iter()
            .flat_map(|part| {
                part.join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            })
            .collect()
    })
}

/// The header of a sweep's file of points: `point`, then `columns`.
fn with_point(columns: &[&'static str]) -> Vec<&'static str> {
    let mut header = vec!["point"];
    header.extend(columns);
    header
}

/// The row of a sweep's `episodes.csv` for episode `episode` of point `id`.
fn point_episode_cells(cells: &mut Cells, id: u32, episode: u32, tally: &EpisodeTally) {
    episode_cells(cells.int(id), &tally.row(episode));
}

/// The writer of a sweep's points while it runs.
type DigestWriter = std::thread::JoinHandle<Result<(AtomicFile, Vec<PointDigest>), OutputError>>;

/// A sweep's `episodes.csv` written while the sweep runs, with the bytes `write_sweep` gives it:
/// a thread of its own formats a point's rows once the point is complete and every point before
/// it is written, keeps the point's digest and drops its tallies, so that little of the file is
/// left when the last result comes in and a sweep holds the tallies of the points it is running
/// (or that wait for an earlier one), not of all. Dropped without `finish`, it leaves no file.
pub struct SweepEpisodes {
    points: Option<std::sync::mpsc::Sender<(u32, Arc<Tallies>)>>,
    writer: Option<DigestWriter>,
    path: PathBuf,
    /// Points of the plan.
    points_in_plan: usize,
}

impl SweepEpisodes {
    /// Starts `dir`'s `episodes.csv` (under a temporary name until `finish`) for points with
    /// these `threshold_steps`, in plan order.
    pub fn start(dir: &Path, thresholds: Vec<f64>) -> Result<SweepEpisodes, OutputError> {
        let path = dir.join(EPISODES_CSV);
        let mut file = AtomicFile::create(&path)?;
        file.write_all(header_line(&with_point(&EPISODE_COLUMNS)).as_bytes())
            .map_err(|e| OutputError::io(&path, e))?;
        let (points, complete) = std::sync::mpsc::channel::<(u32, Arc<Tallies>)>();
        let (at, count) = (path.clone(), thresholds.len());
        let writer = std::thread::spawn(move || {
            // Points arrive in any order; each is written once all before it are.
            let mut waiting = std::collections::BTreeMap::new();
            let mut digests = Vec::with_capacity(thresholds.len());
            let mut text = String::new();
            for (id, tallies) in complete {
                waiting.insert(id, tallies);
                let mut next = digests.len() as u32;
                while let Some(tallies) = waiting.remove(&next) {
                    let scan = tallies.scan();
                    text.clear();
                    for row in &scan.rows {
                        episode_cells(Cells::new(&mut text).int(next), row);
                        text.push('\n');
                    }
                    file.write_all(text.as_bytes())
                        .map_err(|e| OutputError::io(&at, e))?;
                    digests.push(PointDigest::of_scan(next, thresholds[next as usize], scan));
                    next += 1;
                }
            }
            Ok((file, digests))
        });
        Ok(SweepEpisodes {
            points: Some(points),
            writer: Some(writer),
            path,
            points_in_plan: count,
        })
    }

    /// Point `id` (its index in the plan) is complete: these are its final tallies.
    pub fn complete(&self, id: u32, tallies: Arc<Tallies>) {
        if let Some(points) = &self.points {
            // A writer that failed has left; `finish` reports why.
            let _ = points.send((id, tallies));
        }
    }

    /// Waits for the rows of every point of the plan, all of them complete, puts the file in
    /// place and returns the points' digests, in plan order.
    pub fn finish(mut self) -> Result<Vec<PointDigest>, OutputError> {
        drop(self.points.take());
        let writer = self.writer.take().expect("finished once");
        let (file, digests) = writer
            .join()
            .map_err(|_| OutputError::io(&self.path, std::io::Error::other("writer panicked")))??;
        if digests.len() != self.points_in_plan {
            return Err(OutputError::io(
                &self.path,
                std::io::Error::other(format!(
                    "the rows of {} of {} points were written: a point never completed",
                    digests.len(),
                    self.points_in_plan
                )),
            ));
        }
        file.commit()?;
        Ok(digests)
    }
}

impl Drop for SweepEpisodes {
    fn drop(&mut self) {
        drop(self.points.take());
        // The writer drops its file, which removes it.
        if let Some(writer) = self.writer.take() {
            let _ = writer.join();
        }
    }
}

/// Totals of the advice of an experiment for its manifest, from the tally of all its episodes.
pub fn advice_summary(
    total: &EpisodeTally,
    traffic: Option<&AdviceTraffic>,
    timeout_ms: Option<u64>,
) -> AdviceSummary {
    AdviceSummary {
        advisor: if traffic.is_some() {
            "external"
        } else {
            "builtin"
        }
        .into(),
        timeout_ms,
        asked: total.asked,
        answered: total.answered,
        timed_out: total.timed_out,
        rejected: total.rejected,
        late_or_duplicate: traffic.map_or(0, |t| t.late_or_duplicate),
        latency_p50_ms: traffic.and_then(|t| t.latencies.quantile_ms(0.5)),
        latency_p99_ms: traffic.and_then(|t| t.latencies.quantile_ms(0.99)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// Tallies of `points` points, different in each point and episode; runs are evaluated
    /// every tenth episode except at point 1.
    fn sweep_tallies(points: u32, episodes: u32) -> Vec<Arc<Tallies>> {
        (0..points)
            .map(|p| {
                let mut t = Tallies::new(episodes);
                for e in 0..episodes {
                    let steps = 3 + (p * 7 + e * 5) % 40;
                    let eval = (p != 1 && e % 10 == 9).then_some(crate::engine::EvalResult {
                        episodes: 3,
                        successes: 2,
                        failures: 1,
                        steps: 3 * steps as u64,
                        reward_centi: 100 * steps as i64 - 250,
                        ..Default::default()
                    });
                    let (mut won, mut lost) = (
                        record(steps, Outcome::Success),
                        record(steps + 1, Outcome::Failure),
                    );
                    (won.eval, lost.eval) = (eval, eval);
                    t.episode(0, e, won);
                    t.episode(1, e, lost);
                }
                Arc::new(t)
            })
            .collect()
    }

    #[test]
    fn episodes_written_as_points_complete_are_the_bytes_of_the_whole_sweep() {
        let tallies = sweep_tallies(5, 30);
        let points: Vec<PointTallies> = (0..5).map(|p| (p, &*tallies[p as usize], 10.0)).collect();
        let whole = tempfile::tempdir().unwrap();
        let whole_total = write_sweep(whole.path(), SweepPoints::Tallies(points)).unwrap();
        let streamed = tempfile::tempdir().unwrap();
        let episodes = SweepEpisodes::start(streamed.path(), vec![10.0; 5]).unwrap();
        for p in [3, 0, 4, 1, 2] {
            episodes.complete(p, Arc::clone(&tallies[p as usize]));
        }
        let total = write_sweep(streamed.path(), SweepPoints::Streamed(episodes)).unwrap();
        assert_eq!(total, whole_total);
        let mut sum = EpisodeTally::default();
        for t in &tallies {
            sum.merge(&t.total());
        }
        assert_eq!(total, sum);
        for name in [EPISODES_CSV, SUMMARY_CSV, EVALS_CSV] {
            assert_eq!(
                std::fs::read(whole.path().join(name)).unwrap(),
                std::fs::read(streamed.path().join(name)).unwrap(),
                "{name}"
            );
        }

        // A point that never completes is an error, and leaves no file; so does a writer
        // dropped unfinished.
        let short = tempfile::tempdir().unwrap();
        let episodes = SweepEpisodes::start(short.path(), vec![10.0; 3]).unwrap();
        episodes.complete(0, Arc::clone(&tallies[0]));
        episodes.complete(2, Arc::clone(&tallies[2]));
        let err = episodes.finish().unwrap_err();
        assert!(err.to_string().contains("1 of 3 points"), "{err}");
        let dropped = SweepEpisodes::start(short.path(), vec![10.0; 3]).unwrap();
        dropped.complete(0, Arc::clone(&tallies[0]));
        drop(dropped);
        assert_eq!(std::fs::read_dir(short.path()).unwrap().count(), 0);
    }

    fn record(steps: u32, outcome: Outcome) -> EpisodeRecord {
        EpisodeRecord {
            steps,
            outcome,
            advised: steps / 2,
            teaching: crate::engine::TeachingCounts::random(steps / 2),
            advice: crate::engine::AdviceCounts::builtin(steps / 2),
            eval: None,
            run_total: None,
        }
    }

    proptest::proptest! {
        /// `add` takes a shorter way for most records; every record sums as `of` says.
        #[test]
        fn adding_a_record_is_merging_its_tally(
            steps in 1u32..300,
            outcome in 0usize..3,
            advised in 0u32..300,
            counts in proptest::array::uniform9(0u32..5),
            advice in proptest::array::uniform4(0u32..5),
            budget in proptest::option::of(0u64..50),
            budget_out: bool,
            ends in 0usize..4,
            teacher in 0usize..3,
        ) {
            let outcome = [Outcome::Success, Outcome::Failure, Outcome::Truncated][outcome];
            let [given, asks, attention, feedback_given, feedback_right, feedback_wrong, ..] =
                counts;
            let r = EpisodeRecord {
                advised,
                teaching: TeachingCounts {
                    given,
                    asks,
                    attention,
                    budget_left: budget,
                    budget_out,
                    feedback_given,
                    feedback_right,
                    feedback_wrong,
                },
                advice: AdviceCounts {
                    asked: advice[0],
                    answered: advice[1],
                    timed_out: advice[2],
                    rejected: advice[3],
                },
                eval: (ends & 1 == 1).then_some(crate::engine::EvalResult {
                    episodes: 2,
                    successes: 1,
                    failures: 1,
                    truncations: 0,
                    steps: 30,
                    reward_centi: -130,
                }),
                run_total: (ends & 2 == 2).then_some(crate::engine::RunTotal {
                    reward_centi: -7,
                    eval_reward_centi: 3,
                }),
                ..EpisodeRecord::plain(steps, outcome)
            };
            // The common teachers as engines report them, and any counts.
            let r = match teacher {
                0 => EpisodeRecord {
                    teaching: TeachingCounts::random(given),
                    advice: AdviceCounts::builtin(given),
                    ..r
                },
                1 => EpisodeRecord {
                    teaching: TeachingCounts::NONE,
                    advice: AdviceCounts::default(),
                    ..r
                },
                _ => r,
            };
            let mut start = EpisodeTally::of(&record(5, Outcome::Failure));
            let mut merged = start;
            merged.merge(&EpisodeTally::of(&r));
            start.add(&r);
            proptest::prop_assert_eq!(start, merged);
        }

        /// Plain episodes add up in their compact tallies to what their records add up to,
        /// mixed with other records in the same episodes.
        #[test]
        fn plain_episodes_tally_as_their_records(
            episodes in proptest::collection::vec(
                (0u32..4, 1u32..20_000, 0usize..3, 0u32..100, proptest::bool::ANY),
                1..200,
            ),
        ) {
            let (mut fast, mut records) = (Tallies::new(4), Tallies::new(4));
            for (run, (episode, steps, outcome, advised, plain)) in episodes.into_iter().enumerate() {
                let outcome = [Outcome::Success, Outcome::Failure, Outcome::Truncated][outcome];
                let p = PlainEpisode { steps, outcome, advised: advised.min(steps) };
                let r = if plain {
                    fast.plain_episode(run as u64, episode, p);
                    p.record()
                } else {
                    let r = EpisodeRecord {
                        run_total: Some(crate::engine::RunTotal::default()),
                        ..p.record()
                    };
                    fast.episode(run as u64, episode, r);
                    r
                };
                records.others[episode as usize].merge(&EpisodeTally::of(&r));
            }
            proptest::prop_assert_eq!(&fast, &records);
            proptest::prop_assert_eq!(fast.total(), records.total());
            proptest::prop_assert_eq!(fast.steps(), records.total().steps);
        }
    }

    /// A compact tally that is full, or an episode too long for one, goes to the episode's
    /// `EpisodeTally`, and the sums stay exact.
    #[test]
    fn plain_tallies_overflow_into_the_episode_tally() {
        let (mut fast, mut records) = (Tallies::new(2), Tallies::new(2));
        let episodes = PlainTally::EPISODES as u64 * 2 + 3;
        for run in 0..episodes {
            let steps = PlainTally::STEPS - 1 - (run % 7) as u32;
            let outcome =
                [Outcome::Success, Outcome::Failure, Outcome::Truncated][run as usize % 3];
            let p = PlainEpisode {
                steps,
                outcome,
                advised: run as u32 % 5,
            };
            fast.plain_episode(run, 1, p);
            records.others[1].add(&p.record());
        }
        assert!(fast.plain[1].count[3] < PlainTally::EPISODES);
        let long = PlainEpisode {
            steps: PlainTally::STEPS,
            outcome: Outcome::Truncated,
            advised: 0,
        };
        fast.plain_episode(0, 0, long);
        records.others[0].add(&long.record());
        assert_eq!(fast, records);
        assert_eq!(fast.total().runs, episodes + 1);
    }

    #[test]
    fn statistics_match_the_textbook_formulas() {
        let records = [
            record(15, Outcome::Success),
            record(20, Outcome::Success),
            record(3, Outcome::Failure),
            record(40, Outcome::Truncated),
        ];
        let mut t = EpisodeTally::default();
        records.iter().for_each(|r| t.add(r));
        let row = t.row(1);
        assert_eq!(row.runs, 4);
        assert_eq!(row.success_rate, 0.5);
        assert_eq!(row.failure_rate, 0.25);
        assert_eq!(row.mean_steps, 19.5);
        assert_eq!(row.mean_steps_success, Some(17.5));
        let steps = [15.0, 20.0, 3.0, 40.0];
        let mean: f64 = steps.iter().sum::<f64>() / 4.0;
        let var = steps.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / 3.0;
        assert_relative_eq!(row.std_steps.unwrap(), var.sqrt(), max_relative = 1e-12);
        // t(0.975, 3) = 3.182446305284263
        assert_relative_eq!(
            row.ci95_steps.unwrap(),
            3.182446305284263 * var.sqrt() / 2.0,
            max_relative = 1e-9
        );
        let rewards = [0.86, 0.81, -1.02, -0.40];
        let mean_r: f64 = rewards.iter().sum::<f64>() / 4.0;
        assert_relative_eq!(row.mean_reward, mean_r, max_relative = 1e-12);
        let var_r = rewards.iter().map(|s| (s - mean_r).powi(2)).sum::<f64>() / 3.0;
        assert_relative_eq!(row.std_reward.unwrap(), var_r.sqrt(), max_relative = 1e-12);
        assert_relative_eq!(row.advice_rate, (7 + 10 + 1 + 20) as f64 / 78.0);
    }

    #[test]
    fn a_single_run_has_no_spread_and_no_success_mean_without_success() {
        let mut t = EpisodeTally::default();
        t.add(&record(5, Outcome::Failure));
        let row = t.row(1);
        assert_eq!(
            (row.std_steps, row.ci95_steps, row.mean_steps_success),
            (None, None, None)
        );
        let mut line = String::new();
        episode_cells(&mut Cells::new(&mut line), &row);
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), EPISODE_COLUMNS.len());
        assert_eq!(cells[8], "");
        assert_eq!(cells[13], "2");
        assert_eq!(cells[2], "0.0");
    }

    #[test]
    fn merging_in_any_grouping_gives_the_same_tally() {
        let records: Vec<_> = (1..50)
            .map(|i| {
                record(
                    i * 7 % 31 + 1,
                    [Outcome::Success, Outcome::Failure][i as usize % 2],
                )
            })
            .collect();
        let mut all = EpisodeTally::default();
        records.iter().for_each(|r| all.add(r));
        let mut parts = [EpisodeTally::default(); 3];
        for (i, r) in records.iter().enumerate() {
            parts[i % 3].add(r);
        }
        let mut merged = EpisodeTally::default();
        parts.iter().rev().for_each(|p| merged.merge(p));
        assert_eq!(merged, all);
    }
}
