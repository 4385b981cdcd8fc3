//! How much work an experiment is, said before it starts when it is long: env-steps and time,
//! estimated from a short pilot of the same experiment on this machine's batch engine.
//!
//! The pilot steps a few runs through their first episodes, which are the longest (the agent
//! still explores), and extrapolates the rest from the pilot's last episodes; it takes a few
//! milliseconds and is only run for an experiment that could be long at all.

use crate::engine::parallel::{DEFAULT_BATCH, RangeQueue};
use crate::engine::{Experiment, batch};
use crate::results::Tallies;
use std::time::{Duration, Instant};

/// An experiment estimated to take longer than this says so before it starts.
pub const LONG: Duration = Duration::from_secs(60);
/// A rate no engine reaches on one core: an experiment below `LONG` at this rate even with
/// every episode truncated needs no pilot.
const FASTEST_STEPS_PER_SECOND: f64 = 1e9;
const PILOT_RUNS: u64 = 8;
const PILOT_EPISODES: u32 = 50;
/// Points of a sweep piloted at most (spread over the plan).
const PILOT_POINTS: usize = 8;

/// Estimated work of an experiment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub env_steps: f64,
    /// At the measured rate on all the cores asked for.
    pub seconds: f64,
    /// The measured rate of one core.
    pub steps_per_second: f64,
    pub cores: usize,
}

impl Estimate {
    /// "about 3.1e11 env-steps, about 52m 10s at the 98.1 M env-steps/s measured per core here,
    /// on 2 cores".
    pub fn describe(&self) -> String {
        format!(
            "about {:.1e} env-steps, about {} at the {:.1} M env-steps/s measured per core here, on {} core{}",
            self.env_steps,
            crate::progress::duration(Duration::from_secs_f64(self.seconds.min(1e15))),
            self.steps_per_second / 1e6,
            self.cores,
            if self.cores == 1 { "" } else { "s" }
        )
    }

    pub fn is_long(&self) -> bool {
        self.seconds > LONG.as_secs_f64()
    }
}

/// Env-steps of one run of `exp` (extrapolated) and the rate of the pilot that measured it.
fn pilot(exp: &Experiment) -> (f64, f64) {
    let mut short = exp.clone();
    short.episodes = exp.episodes.min(PILOT_EPISODES);
    let mut tallies = Tallies::new(short.episodes);
    let start = Instant::now();
    batch::run(
        &short,
        DEFAULT_BATCH,
        &RangeQueue::new(0..PILOT_RUNS),
        &mut tallies,
    );
    let seconds = start.elapsed().as_secs_f64().max(1e-9);
    let per_episode: Vec<f64> = tallies
        .episodes()
        .map(|t| t.steps as f64 / PILOT_RUNS as f64)
        .collect();
    let steps: f64 = per_episode.iter().sum();
    let tail = &per_episode[per_episode.len().saturating_sub(10)..];
    let tail_mean = tail.iter().sum::<f64>() / tail.len().max(1) as f64;
    let per_run = steps + (exp.episodes - short.episodes) as f64 * tail_mean;
    (per_run, steps * PILOT_RUNS as f64 / seconds)
}

/// The estimate of `runs` runs of each experiment, on `cores` cores; `None` if the work is
/// surely short (or an experiment cannot be piloted: its advisor is external).
pub fn of(experiments: &[(&Experiment, u64)], cores: usize) -> Option<Estimate> {
    // Threads or workers beyond the cores there are only share them.
    let available = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cores = cores.clamp(1, available);
    let most: f64 = experiments
        .iter()
        .map(|(e, runs)| *runs as f64 * e.episodes as f64 * e.max_steps as f64)
        .sum();
    if most / FASTEST_STEPS_PER_SECOND / cores as f64 <= LONG.as_secs_f64() {
        return None;
    }
    let pilotable = |e: &Experiment| e.advice.as_ref().is_none_or(|a| a.policy.is_some());
    if !experiments.iter().all(|(e, _)| pilotable(e)) {
        return None;
    }
    let every = experiments.len().div_ceil(PILOT_POINTS).max(1);
    let (mut steps, mut run_episodes, mut rate, mut piloted) = (0.0, 0.0, 0.0, 0);
    for (exp, _) in experiments.iter().step_by(every) {
        let (per_run, r) = pilot(exp);
        steps += per_run;
        run_episodes += exp.episodes as f64;
        rate += r;
        piloted += 1;
    }
    let per_episode = steps / run_episodes;
    let rate = rate / piloted as f64;
    let env_steps: f64 = experiments
        .iter()
        .map(|(e, runs)| *runs as f64 * e.episodes as f64 * per_episode)
        .sum();
    Some(Estimate {
        env_steps,
        seconds: env_steps / rate / cores as f64,
        steps_per_second: rate,
        cores,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::affordances::Affordances;
    use crate::engine::Method;
    use crate::params::ExperimentSpec;

    #[test]
    fn short_work_needs_no_pilot_and_long_work_is_estimated() {
        let exp = ExperimentSpec {
            method: Method::Aff,
            episodes: 100,
            ..ExperimentSpec::default()
        }
        .build(Affordances::oracle(), None)
        .unwrap();
        assert_eq!(of(&[(&exp, 100)], 2), None);
        let long = of(&[(&exp, 10_000_000_000)], 2).unwrap();
        assert!(long.is_long(), "{long:?}");
        // Every run takes at least one action per episode and at most max_steps.
        let per_run = long.env_steps / 1e10;
        assert!((100.0..=100.0 * 10_000.0).contains(&per_run), "{long:?}");
        assert!(long.describe().contains("env-steps"), "{}", long.describe());
    }
}
