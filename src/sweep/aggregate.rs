//! The one aggregation of a sweep's results: every completed job — from a worker, from a
//! journal, from a shard's journal at merge time — is checked against the plan (and the share
//! it belongs to) and added to exact per-episode tallies. The coordinator and `merge` both
//! aggregate here, so their tallies, and the files written from them, are the same.

use super::JobKey;
use super::plan::SweepPlan;
use crate::results::{EpisodeTally, PointTallies, Tallies};
use irlab_schemas::files::JournalEntryRef;
use std::collections::HashSet;
use std::ops::Range;
use std::sync::Arc;

/// Aggregated results so far.
pub struct Results {
    /// Per point: none until its first results, which become its tallies. Handed, not copied,
    /// to the writer of `episodes.csv` once the point is complete (`Results::release`): a copy
    /// of a point's tallies cost the coordinator a page fault per 4 KB, a tenth of its time.
    tallies: Vec<Arc<Tallies>>,
    /// Whether any point's tallies were released.
    released: bool,
    /// Run ranges recorded per point (disjoint).
    pub done: Vec<Vec<Range<u64>>>,
    pub done_keys: HashSet<JobKey>,
    pub engine_seconds: f64,
    pub runs_done: u64,
    pub steps_done: u64,
    /// Runs of every point.
    runs: u64,
    episodes: Vec<u32>,
    max_steps: Vec<u32>,
    /// The runs results may be for, per point (a shard's share); `None`: all of them.
    share: Option<Vec<Vec<Range<u64>>>>,
    /// Runs of the plan (or the share) in all.
    pub runs_wanted: u64,
}

impl Results {
    /// Empty results for the whole plan.
    pub fn new(plan: &SweepPlan) -> Results {
        Results {
            tallies: (plan.points.iter())
                .map(|_| Arc::new(Tallies::new(0)))
                .collect(),
            released: false,
            done: vec![Vec::new(); plan.points.len()],
            done_keys: HashSet::new(),
            engine_seconds: 0.0,
            runs_done: 0,
            steps_done: 0,
            runs: plan.runs,
            episodes: plan.points.iter().map(|p| p.spec.episodes).collect(),
            max_steps: plan.points.iter().map(|p| p.spec.max_steps).collect(),
            share: None,
            runs_wanted: plan.runs * plan.points.len() as u64,
        }
    }

    /// Empty results for `share`, the pieces of the plan one shard runs.
    pub fn for_share(plan: &SweepPlan, share: &[JobKey]) -> Results {
        let mut ranges = vec![Vec::new(); plan.points.len()];
        for piece in share {
            ranges[piece.point as usize].push(piece.runs.clone());
        }
        Results {
            share: Some(ranges),
            runs_wanted: share.iter().map(|k| k.runs.end - k.runs.start).sum(),
            ..Results::new(plan)
        }
    }

    /// Whether every run wanted is recorded.
    pub fn complete(&self) -> bool {
        self.runs_done == self.runs_wanted
    }

    /// Whether every run of point `point` is recorded.
    pub fn point_complete(&self, point: u32) -> bool {
        let done: u64 = self.done[point as usize]
            .iter()
            .map(|r| r.end - r.start)
            .sum();
        done == self.runs
    }

    /// Adds a completed job (from the journal or from a worker) after checking it against
    /// the plan: the point exists, the runs are the plan's (and the share's) and none recorded
    /// yet, every episode is there and its sums are what that many runs can give. The error
    /// says what is wrong.
    pub fn add(&mut self, entry: &JournalEntryRef) -> Result<(), String> {
        let point = entry.point as usize;
        let key = JobKey {
            point: entry.point,
            runs: entry.run_start..entry.run_end,
        };
        if point >= self.tallies.len() {
            return Err(format!(
                "results for {key}: the plan has points 0..{}",
                self.tallies.len()
            ));
        }
        if entry.run_start >= entry.run_end || entry.run_end > self.runs {
            return Err(format!(
                "results for {key}: the plan's points have runs 0..{}",
                self.runs
            ));
        }
        if let Some(share) = &self.share
            && !share[point]
                .iter()
                .any(|r| r.start <= entry.run_start && entry.run_end <= r.end)
        {
            return Err(format!(
                "results for {key} lie outside this shard's share of the point ({})",
                describe_ranges(&share[point])
            ));
        }
        if entry.episodes.len() != self.episodes[point] as usize {
            return Err(format!(
                "results for {key} have {} episodes; the point has {}",
                entry.episodes.len(),
                self.episodes[point]
            ));
        }
        let runs = entry.run_end - entry.run_start;
        // Checked in full before anything is added (so that a refused job adds nothing), without
        // a copy of its tallies: a job of a thousand episodes is a few hundred kilobytes.
        let mut steps = 0u64;
        for (e, sums) in entry.episodes.iter().enumerate() {
            let tally = EpisodeTally::from_sums(sums);
            tally
                .check(runs, self.max_steps[point])
                .map_err(|why| format!("results for {key}, episode {}: {why}", e + 1))?;
            steps = steps.saturating_add(tally.steps);
        }
        if entry.env_steps != steps || entry.engine_seconds.is_nan() || entry.engine_seconds < 0.0 {
            return Err(format!(
                "results for {key} say {} env-steps in {} s; their episodes add up to {steps}",
                entry.env_steps, entry.engine_seconds
            ));
        }
        let overlaps = self.done[point]
            .iter()
            .any(|r| r.start < entry.run_end && entry.run_start < r.end);
        if overlaps {
            return Err(format!(
                "results for {key} overlap results already recorded"
            ));
        }
        let tallies = entry.episodes.iter().map(EpisodeTally::from_sums);
        if self.done[point].is_empty() {
            // A point's first results are its tallies, written once into memory that a point
            // released before may have used.
            self.tallies[point] = Arc::new(Tallies::from_episodes(tallies.collect()));
        } else {
            // (A complete point gets no more results, so no copy is made here.)
            let sum = Arc::make_mut(&mut self.tallies[point]);
            for (e, tally) in tallies.enumerate() {
                sum.merge_episode(e, &tally);
            }
        }
        self.done[point].push(key.runs.clone());
        self.runs_done += runs;
        self.steps_done += entry.env_steps;
        self.engine_seconds += entry.engine_seconds;
        self.done_keys.insert(key);
        Ok(())
    }

    /// The tallies of complete point `point`, for the writer of `episodes.csv`: `Results` keeps
    /// none of it, so that a sweep holds the tallies of the points it is running, not of all.
    pub fn release(&mut self, point: u32) -> Arc<Tallies> {
        debug_assert!(self.point_complete(point));
        self.released = true;
        std::mem::replace(&mut self.tallies[point as usize], Arc::new(Tallies::new(0)))
    }

    /// The points' tallies as the result files take them, all of them complete and none
    /// released.
    pub fn points<'a>(&'a self, plan: &SweepPlan) -> Vec<PointTallies<'a>> {
        assert!(
            self.complete() && !self.released,
            "the tallies of every point are here"
        );
        plan.points
            .iter()
            .map(|point| {
                (
                    point.id,
                    &*self.tallies[point.id as usize],
                    point.threshold_steps(),
                )
            })
            .collect()
    }
}

/// Run ranges as `0..10, 20..30`.
pub fn describe_ranges(ranges: &[Range<u64>]) -> String {
    if ranges.is_empty() {
        return "no runs".into();
    }
    let parts: Vec<String> = ranges
        .iter()
        .map(|r| format!("runs {}..{}", r.start, r.end))
        .collect();
    parts.join(", ")
}
