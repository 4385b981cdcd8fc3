//! How a sweep is cut by cost: into shards (one per machine or Slurm array task) and, within a
//! coordinator, into jobs for its workers. Both are pure functions of the plan, so every task of
//! an array computes the same split without talking to the others.
//!
//! **Cost.** A point's estimated cost is its runs × `run_cost`: episodes (with the greedy
//! evaluation episodes) × the env-steps an episode of its method takes on average (for `irl`, a
//! function of how much of its advice is wrong: from 20 to `max_steps`) × a factor for costlier
//! action choices. It is an estimate of env-steps, not a measurement; it only has to order
//! points and balance many of them.
//!
//! **Shards** (`shares`). With N > 1 shards of a plan of total cost C, every point whose cost is
//! above C / (4 N) is cut into equal run ranges of at most that cost (at least one run each),
//! the pieces are taken largest first (ties in plan order) and each goes to the shard with the
//! least cost so far (ties to the lowest shard). One shard is the whole plan.
//!
//! **Jobs** (`jobs`). With an explicit `job_runs` (flag or file), every piece is cut into jobs of
//! that many runs, in plan order. Otherwise the split is cost-aware: pieces are taken largest
//! first; with one worker each is one job (at most `MAX_JOB_RUNS` runs, which bounds what a
//! crash redoes), as the engine alone would run it; with W workers a piece is cut so that no job
//! costs more than the work still to hand out after it divided by `TAIL` × W. Big points at the
//! start stay whole (a job ends with lanes idle while its last runs finish, so every cut costs
//! engine time), and the last ones are cut finer and finer, so that the workers finish together.

use super::JobKey;
use super::plan::{Point, SweepPlan};
use crate::engine::Method;
use crate::engine::explore::ExplorationKind;
use std::ops::Range;

/// Runs of the biggest job of the default split: what a crash has to redo at most.
pub const MAX_JOB_RUNS: u64 = 1000;
/// Runs of the smallest job the default split cuts (one chunk of lanes of the batch engine).
pub const MIN_JOB_RUNS: u64 = crate::engine::kernel::LANES as u64;
/// How finely the tail is cut: no job costs more than 1 / (`TAIL` × workers) of what is left.
pub const TAIL: u128 = 4;
/// Pieces per shard the shard split aims at, so that whole points can balance.
pub const PIECES_PER_SHARD: u128 = 4;
/// The most shards a plan is split into.
pub const MAX_SHARDS: usize = 10_000;

/// Estimated env-steps of one run of `point`.
pub fn run_cost(point: &Point) -> u64 {
    let spec = &point.spec;
    // Mean env-steps per episode over 1000 episodes on this task (irlab bench: rl 11, aff 20;
    // irl learns the short way sooner but its first episodes are long, and wrong advice makes
    // them far longer).
    let per_episode: u64 = match spec.method {
        Method::Rl => 12,
        Method::Aff => 20,
        Method::Irl => irl_episode_steps(spec),
    };
    let evaluated = match (spec.eval_every, spec.eval_episodes) {
        (Some(every), Some(episodes)) if every > 0 => {
            (spec.episodes / every) as u64 * episodes as u64
        }
        (Some(every), None) if every > 0 => (spec.episodes / every) as u64,
        _ => 0,
    };
    let mut factor = 1;
    if !matches!(spec.exploration, None | Some(ExplorationKind::EGreedy)) {
        factor *= 2; // an exponential per allowed action
    }
    if matches!(point.advisor, Some(super::plan::Advisor::External { .. })) {
        factor *= 50; // a round trip to another process for many actions
    }
    ((spec.episodes as u64 + evaluated) * per_episode * factor).max(1)
}

/// Mean env-steps per episode of `irl` under the paper's teacher (strategy `random`): a function
/// of the share of steps with wrong advice, w = L̄ (1 − C), L̄ the mean of L over the episodes.
/// Measured over L, C ∈ {0, ¼, ½, ¾, 1} (20 runs × 1000 episodes, default α, γ, ε): about 20
/// env-steps at w = 0, 30 at ¼, 55 at ⅜, 130 at ½, 300 at 9⁄16, and from w ≈ ¾ on the agent never
/// learns the task and nearly every episode ends at `max_steps` — 500 times the cost of w = 0,
/// which a split that ignored it would put on one shard. Between these points it is
/// interpolated geometrically; other strategies advise on fewer steps and keep 20.
fn irl_episode_steps(spec: &crate::params::ExperimentSpec) -> u64 {
    use crate::params::defaults;
    if !matches!(
        spec.advice,
        None | Some(crate::engine::teach::Strategy::Random)
    ) {
        return 20;
    }
    let max_steps = spec.max_steps.max(1) as f64;
    let feedback = spec.feedback.unwrap_or(defaults::FEEDBACK).clamp(0.0, 1.0);
    let consistency = spec
        .consistency
        .unwrap_or(defaults::CONSISTENCY)
        .clamp(0.0, 1.0);
    let decay = spec.decay.unwrap_or(defaults::DECAY).clamp(0.0, 1.0);
    let episodes = spec.episodes.max(1) as f64;
    // L̄ = L (1 − η^E) / ((1 − η) E), and L itself without decay.
    let mean_feedback = if decay < 1.0 {
        feedback * (1.0 - decay.powf(episodes)) / ((1.0 - decay) * episodes)
    } else {
        feedback
    };
    let wrong = mean_feedback * (1.0 - consistency);
    // (w, env-steps per episode); the last two in proportion to max_steps.
    let knots = [
        (0.0, 20.0),
        (0.25, 30.0),
        (0.375, 55.0),
        (0.5, 130.0),
        (0.5625, 300.0),
        (0.75, 0.94 * max_steps),
        (1.0, max_steps),
    ];
    let steps = knots
        .windows(2)
        .find(|k| wrong <= k[1].0)
        .map_or(max_steps, |k| {
            let ((w0, s0), (w1, s1)) = (k[0], k[1]);
            // max_steps ≥ 1, so both are at least 1.
            let (s0, s1) = (s0.min(max_steps), s1.min(max_steps));
            s0 * (s1 / s0).powf((wrong - w0) / (w1 - w0))
        });
    steps.clamp(1.0, max_steps).round() as u64
}

/// A piece of work with its cost per run.
#[derive(Debug, Clone)]
struct Piece {
    key: JobKey,
    per_run: u64,
}

impl Piece {
    fn cost(&self) -> u128 {
        (self.key.runs.end - self.key.runs.start) as u128 * self.per_run as u128
    }
}

/// Cuts `runs` into `parts` ranges of near-equal length (the first ones one longer).
fn cut(runs: Range<u64>, parts: u64) -> impl Iterator<Item = Range<u64>> {
    let len = runs.end - runs.start;
    let parts = parts.clamp(1, len.max(1));
    let (base, extra) = (len / parts, len % parts);
    let mut start = runs.start;
    (0..parts).map(move |i| {
        let end = start + base + (i < extra) as u64;
        let r = start..end;
        start = end;
        r
    })
}

/// Largest first; ties in plan order.
fn largest_first(pieces: &mut [Piece]) {
    pieces.sort_by(|a, b| b.cost().cmp(&a.cost()).then_with(|| a.key.cmp(&b.key)));
}

/// The shares of `shards` shards: for each, its pieces (point and run range) in plan order.
/// Every run of the plan is in exactly one share. Some shares are empty when the plan has fewer
/// pieces than shards; callers refuse that.
pub fn shares(plan: &SweepPlan, shards: usize) -> Vec<Vec<JobKey>> {
    let whole = |p: &Point| JobKey {
        point: p.id,
        runs: 0..plan.runs,
    };
    if shards <= 1 {
        return vec![plan.points.iter().map(whole).collect()];
    }
    let per_run: Vec<u64> = plan.points.iter().map(run_cost).collect();
    let total: u128 = per_run.iter().map(|&c| c as u128 * plan.runs as u128).sum();
    let most = total.div_ceil(PIECES_PER_SHARD * shards as u128).max(1);
    let mut pieces = Vec::new();
    for (point, &per_run) in plan.points.iter().zip(&per_run) {
        let cost = per_run as u128 * plan.runs as u128;
        let parts = cost.div_ceil(most).min(plan.runs as u128) as u64;
        for runs in cut(0..plan.runs, parts) {
            pieces.push(Piece {
                key: JobKey {
                    point: point.id,
                    runs,
                },
                per_run,
            });
        }
    }
    largest_first(&mut pieces);
    // Longest processing time first: each piece to the least loaded shard.
    let mut load = std::collections::BinaryHeap::new();
    for shard in 0..shards {
        load.push(std::cmp::Reverse((0u128, shard)));
    }
    let mut out = vec![Vec::new(); shards];
    for piece in pieces {
        let std::cmp::Reverse((cost, shard)) = load.pop().expect("one entry per shard");
        load.push(std::cmp::Reverse((cost + piece.cost(), shard)));
        out[shard].push(piece.key);
    }
    for share in &mut out {
        share.sort();
    }
    out
}

/// What is left of `pieces` after `done` (per point, disjoint ranges): the gaps, in the order of
/// `pieces`.
pub fn remaining(pieces: &[JobKey], done: &[Vec<Range<u64>>]) -> Vec<JobKey> {
    let mut out = Vec::new();
    for piece in pieces {
        let mut done: Vec<Range<u64>> = done[piece.point as usize]
            .iter()
            .filter(|r| r.start < piece.runs.end && piece.runs.start < r.end)
            .cloned()
            .collect();
        done.sort_by_key(|r| r.start);
        let mut at = piece.runs.start;
        for r in done {
            if r.start > at {
                out.push(JobKey {
                    point: piece.point,
                    runs: at..r.start,
                });
            }
            at = at.max(r.end);
        }
        if at < piece.runs.end {
            out.push(JobKey {
                point: piece.point,
                runs: at..piece.runs.end,
            });
        }
    }
    out
}

/// The jobs that run what is left of `pieces` (see the module's description): with
/// `job_runs`, jobs of that many runs in plan order; otherwise the cost-aware split for
/// `workers` workers, in the order to hand them out.
pub fn jobs(
    plan: &SweepPlan,
    pieces: &[JobKey],
    done: &[Vec<Range<u64>>],
    job_runs: Option<u64>,
    workers: usize,
) -> Vec<JobKey> {
    let left = remaining(pieces, done);
    if let Some(job_runs) = job_runs {
        return left
            .into_iter()
            .flat_map(|gap| {
                let parts = (gap.runs.end - gap.runs.start).div_ceil(job_runs.max(1));
                let point = gap.point;
                // Equal steps of job_runs from the gap's start, the last one shorter.
                (0..parts).map(move |i| {
                    let start = gap.runs.start + i * job_runs;
                    JobKey {
                        point,
                        runs: start..(start + job_runs).min(gap.runs.end),
                    }
                })
            })
            .collect();
    }
    let mut left: Vec<Piece> = left
        .into_iter()
        .map(|key| Piece {
            per_run: run_cost(&plan.points[key.point as usize]),
            key,
        })
        .collect();
    largest_first(&mut left);
    let mut to_hand_out: u128 = left.iter().map(Piece::cost).sum();
    let mut out = Vec::new();
    for piece in left {
        let runs = piece.key.runs.end - piece.key.runs.start;
        let mut parts = runs.div_ceil(MAX_JOB_RUNS);
        if workers > 1 {
            let most = (to_hand_out / (TAIL * workers as u128)).max(1);
            let wanted = piece.cost().div_ceil(most).min(u64::MAX as u128) as u64;
            parts = parts.max(wanted.min((runs / MIN_JOB_RUNS).max(1)));
        }
        to_hand_out -= piece.cost();
        let point = piece.key.point;
        out.extend(cut(piece.key.runs, parts).map(|runs| JobKey { point, runs }));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn plan(text: &str) -> SweepPlan {
        super::super::plan::parse(text, "s.toml", Path::new("/")).unwrap()
    }

    fn runs_of(keys: &[JobKey]) -> u64 {
        keys.iter().map(|k| k.runs.end - k.runs.start).sum()
    }

    /// Every run of every point exactly once.
    fn assert_partition(plan: &SweepPlan, keys: &[JobKey]) {
        let mut seen = vec![vec![false; plan.runs as usize]; plan.points.len()];
        for k in keys {
            for r in k.runs.clone() {
                assert!(!seen[k.point as usize][r as usize], "{k} twice");
                seen[k.point as usize][r as usize] = true;
            }
        }
        assert!(seen.iter().flatten().all(|&s| s), "a run is missing");
    }

    #[test]
    fn shards_partition_the_plan_and_balance_its_cost() {
        let p = plan(
            "name = \"s\"\nruns = 100\n[grid]\nmethod = [\"rl\", \"aff\", \"irl\"]\nalpha = [0.1, 0.2, 0.3, 0.4, 0.5]\n",
        );
        for n in [1, 2, 3, 4, 7, 16, 100] {
            let shares = shares(&p, n);
            assert_eq!(shares.len(), n);
            let all: Vec<JobKey> = shares.iter().flatten().cloned().collect();
            assert_partition(&p, &all);
            let cost = |s: &[JobKey]| -> u128 {
                s.iter()
                    .map(|k| {
                        (k.runs.end - k.runs.start) as u128
                            * run_cost(&p.points[k.point as usize]) as u128
                    })
                    .sum()
            };
            let costs: Vec<u128> = shares.iter().map(|s| cost(s)).collect();
            let (lo, hi) = (costs.iter().min().unwrap(), costs.iter().max().unwrap());
            let mean = costs.iter().sum::<u128>() / n as u128;
            // LPT over pieces of at most a quarter of a share: within a quarter of the mean.
            assert!(*hi <= mean + mean / 4 + 1 && *lo > 0, "{n}: {costs:?}");
            // The same plan gives the same split, every time.
            assert_eq!(shares, super::shares(&p, n));
        }
    }

    #[test]
    fn irl_costs_follow_the_share_of_wrong_advice() {
        let p = plan(
            "name = \"s\"\nruns = 10\nepisodes = 1000\n[params]\nmethod = \"irl\"\n[grid]\nfeedback = [0.0, 0.5, 1.0]\nconsistency = [0.0, 0.5, 1.0]\n",
        );
        let cost = |l: f64, c: f64| {
            let point = p
                .points
                .iter()
                .find(|q| q.spec.feedback == Some(l) && q.spec.consistency == Some(c))
                .unwrap();
            run_cost(point) / 1000
        };
        // No advice, or always right: about aff's 20 env-steps per episode.
        assert_eq!(cost(0.0, 0.0), 20);
        assert_eq!(cost(1.0, 1.0), 20);
        // Half the steps wrongly advised: several times more; always wrong: every episode is
        // cut at max_steps.
        assert_eq!(cost(1.0, 0.5), 130);
        assert_eq!(cost(0.5, 0.0), 130);
        assert_eq!(cost(1.0, 0.0), 10_000);
        // Monotone in the share of wrong advice, and never above max_steps.
        let mut last = 0;
        for i in 0..=100 {
            let l = i as f64 / 100.0;
            let mut spec = p.points[0].spec.clone();
            spec.feedback = Some(l);
            spec.consistency = Some(0.0);
            let steps = irl_episode_steps(&spec);
            assert!(steps >= last && steps <= 10_000, "{l}: {steps}");
            last = steps;
        }
        // With decay, L falls and so does the cost.
        let mut spec = p.points[0].spec.clone();
        spec.feedback = Some(1.0);
        spec.consistency = Some(0.0);
        spec.decay = Some(0.99);
        assert!(
            irl_episode_steps(&spec) < 60,
            "{}",
            irl_episode_steps(&spec)
        );
        // Such a grid balances over shards by this estimate: no shard above 1.25 × the mean.
        let shares = shares(&p, 3);
        let costs: Vec<u128> = shares
            .iter()
            .map(|s| {
                s.iter()
                    .map(|k| {
                        (k.runs.end - k.runs.start) as u128
                            * run_cost(&p.points[k.point as usize]) as u128
                    })
                    .sum()
            })
            .collect();
        let mean = costs.iter().sum::<u128>() / 3;
        assert!(costs.iter().all(|&c| c <= mean + mean / 4 + 1), "{costs:?}");
    }

    #[test]
    fn one_worker_runs_whole_points_and_more_workers_cut_only_the_tail() {
        let p = plan(
            "name = \"s\"\nruns = 1000\n[params]\nmethod = \"aff\"\n[grid]\nalpha = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]\n",
        );
        let share = &shares(&p, 1)[0];
        let none = vec![Vec::new(); p.points.len()];
        let one = jobs(&p, share, &none, None, 1);
        assert_eq!(one.len(), 8);
        assert!(one.iter().all(|k| k.runs == (0..1000)));
        let two = jobs(&p, share, &none, None, 2);
        assert_partition(&p, &two);
        assert!(two.len() > 8, "{two:?}");
        // Whole points first, the smallest jobs last.
        assert_eq!(two[0].runs, 0..1000);
        let sizes: Vec<u64> = two.iter().map(|k| k.runs.end - k.runs.start).collect();
        assert!(sizes.windows(2).all(|w| w[0] >= w[1]), "{sizes:?}");
        assert!(*sizes.last().unwrap() >= MIN_JOB_RUNS);
        // An explicit size is kept, in plan order.
        let fixed = jobs(&p, share, &none, Some(300), 2);
        assert_eq!(fixed.len(), 8 * 4);
        assert_eq!(fixed[3].runs, 900..1000);
    }

    #[test]
    fn only_what_is_left_is_cut_into_jobs() {
        let p = plan("name = \"s\"\nruns = 100\n");
        let done = vec![vec![10..30, 50..60]];
        let left = remaining(&shares(&p, 1)[0], &done);
        let ranges: Vec<_> = left.iter().map(|j| j.runs.clone()).collect();
        assert_eq!(ranges, [0..10, 30..50, 60..100]);
        let fixed: Vec<_> = jobs(&p, &shares(&p, 1)[0], &done, Some(15), 1)
            .into_iter()
            .map(|j| j.runs)
            .collect();
        assert_eq!(fixed, [0..10, 30..45, 45..50, 60..75, 75..90, 90..100]);
        assert_eq!(runs_of(&jobs(&p, &shares(&p, 1)[0], &done, None, 3)), 70);
        let pieces = [JobKey {
            point: 0,
            runs: 20..80,
        }];
        let ranges: Vec<_> = remaining(&pieces, &done)
            .into_iter()
            .map(|j| j.runs)
            .collect();
        assert_eq!(ranges, [30..50, 60..80]);
    }
}
