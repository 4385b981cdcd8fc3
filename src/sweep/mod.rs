//! The sweep server: a coordinator process cuts the runs of every point of a sweep into jobs,
//! worker processes step them with the batch engine and send back exact per-episode sums over
//! iceoryx2 shared memory, and the coordinator journals and aggregates them. A sweep can also be
//! split into shards that run on many machines (a Slurm job array) and merge into the same bytes.
//!
//! This module holds what both sides share: jobs as messages, and turning a job back into an
//! experiment. `plan` reads sweep files; `split` cuts a plan by cost into shards and jobs;
//! `inputs` resolves (and pins) the models and trainers a plan names; `journal` keeps completed
//! jobs on disk; `aggregate` checks and adds them up; `files` writes the outputs; `coordinator`
//! (with `serve` and `workers`) and `worker` are the two processes; `shard` and `merge` are the
//! sweep split over machines.

pub mod aggregate;
pub mod coordinator;
pub mod files;
pub mod inputs;
pub mod journal;
pub mod merge;
pub mod plan;
mod serve;
pub mod shard;
pub mod split;
pub mod worker;
mod workers;

use crate::affordances::Affordances;
use crate::engine::external::{self, AdviceChannel, AdviceTraffic, ExternalAdvice, Stopped};
use crate::engine::parallel::RangeQueue;
use crate::params::ExperimentSpec;
use crate::results::Tallies;
use crate::task::ACTING_STATES;
use irlab_schemas::ipc::{JOB_PARAMS_BYTES, JobSpec};
use std::ops::Range;

/// A job: runs `runs` of point `point`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct JobKey {
    pub point: u32,
    pub runs: Range<u64>,
}

impl Ord for JobKey {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.point, self.runs.start, self.runs.end).cmp(&(
            other.point,
            other.runs.start,
            other.runs.end,
        ))
    }
}

impl PartialOrd for JobKey {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl std::fmt::Display for JobKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "point {} runs {}..{}",
            self.point, self.runs.start, self.runs.end
        )
    }
}

/// The message for a job.
pub fn job_spec(
    plan_hash: u64,
    key: &JobKey,
    point: &plan::Point,
    affordances: &Affordances,
    trainer_checksum: u32,
    batch: usize,
) -> JobSpec {
    let (advisor, advice_timeout_ms) = match point.advisor {
        Some(plan::Advisor::External { timeout_ms }) => (1, timeout_ms as u32),
        _ => (0, 0),
    };
    let text = params_text(&point.spec);
    let mut params = [0u8; JOB_PARAMS_BYTES];
    assert!(
        text.len() <= JOB_PARAMS_BYTES,
        "a point's parameters take {} bytes, more than a job message holds",
        text.len()
    );
    params[..text.len()].copy_from_slice(text.as_bytes());
    let mut masks = [0u8; 48];
    masks[..ACTING_STATES].copy_from_slice(affordances.masks());
    JobSpec {
        plan_hash,
        point: key.point,
        trainer_checksum,
        run_start: key.runs.start,
        run_end: key.runs.end,
        batch: batch as u32,
        advisor,
        advice_timeout_ms,
        params_len: text.len() as u32,
        params,
        masks,
    }
}

/// An experiment's parameters as a job message carries them: `name = value` lines of TOML.
fn params_text(spec: &ExperimentSpec) -> String {
    spec.entries()
        .into_iter()
        .map(|(name, value)| format!("{name} = {value}\n"))
        .collect()
}

/// The experiment a job message describes, checked as any other input would be.
pub fn spec_of_job(job: &JobSpec) -> Result<(ExperimentSpec, Affordances), String> {
    let len = (job.params_len as usize).min(JOB_PARAMS_BYTES);
    let text = std::str::from_utf8(&job.params[..len])
        .map_err(|e| format!("the job's parameters are not UTF-8: {e}"))?;
    let table: toml::Table =
        toml::from_str(text).map_err(|e| format!("the job's parameters do not parse: {e}"))?;
    let mut spec = ExperimentSpec::default();
    for (name, value) in &table {
        spec.set(name, value).map_err(|e| e.to_string())?;
    }
    spec.validate().map_err(|e| e.to_string())?;
    if job.run_end <= job.run_start {
        return Err(format!(
            "empty run range {}..{}",
            job.run_start, job.run_end
        ));
    }
    let mut masks = [0u8; ACTING_STATES];
    masks.copy_from_slice(&job.masks[..ACTING_STATES]);
    Ok((spec, Affordances::from_masks(masks)))
}

/// Runs a job on this thread; `trainer_q` is required for `irl` with the built-in advisor,
/// `channel` for `irl` with external advisors. `keep_going` is asked before each run starts;
/// when it says no, the job is abandoned and `None` returned.
pub fn run_job(
    job: &JobSpec,
    trainer_q: Option<&[f32]>,
    channel: Option<&mut dyn AdviceChannel>,
    keep_going: &dyn Fn() -> bool,
) -> Result<Option<(Tallies, AdviceTraffic)>, String> {
    let (spec, affordances) = spec_of_job(job)?;
    let exp = spec
        .build(affordances, trainer_q)
        .map_err(|e| e.to_string())?;
    let queue = StoppableQueue {
        inner: RangeQueue::new(job.run_start..job.run_end),
        keep_going,
        stopped: std::cell::Cell::new(false),
    };
    let mut tallies = Tallies::new(exp.episodes);
    let batch = job.batch.max(1) as usize;
    let traffic = match channel {
        Some(channel) => {
            let settings = ExternalAdvice {
                timeout: std::time::Duration::from_millis(job.advice_timeout_ms as u64),
                point: job.point,
            };
            let mut channel = channel;
            match external::run(&exp, batch, &queue, &mut tallies, &mut channel, &settings) {
                Ok(traffic) => traffic,
                Err(Stopped) => return Ok(None),
            }
        }
        None => {
            crate::engine::batch::run(&exp, batch, &queue, &mut tallies);
            AdviceTraffic::default()
        }
    };
    Ok((!queue.stopped.get()).then_some((tallies, traffic)))
}

struct StoppableQueue<'a> {
    inner: RangeQueue,
    keep_going: &'a dyn Fn() -> bool,
    stopped: std::cell::Cell<bool>,
}

impl crate::engine::batch::RunQueue for StoppableQueue<'_> {
    fn next_run(&self) -> Option<u64> {
        if self.stopped.get() || !(self.keep_going)() {
            self.stopped.set(true);
            return None;
        }
        self.inner.next_run()
    }
}

/// CPU seconds of this process and of its reaped children.
pub fn cpu_seconds() -> (f64, f64) {
    let usage = |who| {
        // SAFETY: rusage is a plain struct, for which all zeros is a valid value.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: getrusage writes that struct and nothing else.
        unsafe { libc::getrusage(who, &mut u) };
        let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 / 1e6;
        t(u.ru_utime) + t(u.ru_stime)
    };
    (usage(libc::RUSAGE_SELF), usage(libc::RUSAGE_CHILDREN))
}

#[cfg(test)]
mod tests {
    use crate::results::EpisodeTally;

    #[test]
    fn sums_round_trip_with_wide_squares() {
        let t = EpisodeTally {
            runs: 3,
            steps_sq: (7u128 << 64) + 5,
            reward_centi: -300,
            reward_centi_sq: u128::MAX / 3,
            ..EpisodeTally::default()
        };
        assert_eq!(EpisodeTally::from_sums(&t.to_sums()), t);
    }
}
