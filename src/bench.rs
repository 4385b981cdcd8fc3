//! Throughput measurements: implementations side by side on the same work, in one process,
//! repetitions interleaved so that drift of a shared machine hits all of them alike.

use crate::affordances::Affordances;
use crate::engine::parallel::{DEFAULT_BATCH, run_threads};
use crate::engine::{Experiment, Method, reference};
use crate::params::ExperimentSpec;
use crate::results::Tallies;
use crate::trainer::Trainer;
use std::time::Instant;

/// One workload of the benchmark: an experiment and how many runs of it.
#[derive(Debug, Clone)]
pub struct Workload {
    pub name: &'static str,
    pub experiment: Experiment,
    pub runs: u64,
}

/// The engine implementations that can be measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Implementation {
    /// The scalar reference, one run after another.
    Reference,
    /// The struct-of-arrays batch engine.
    Batch,
}

impl Implementation {
    pub const fn name(self) -> &'static str {
        match self {
            Implementation::Reference => "reference",
            Implementation::Batch => "soa",
        }
    }
}

/// The median of several timed repetitions.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Measurement {
    pub workload: String,
    #[serde(rename = "impl")]
    pub implementation: String,
    pub threads: usize,
    pub steps: u64,
    pub seconds: f64,
    pub msteps_per_s: f64,
    pub repetitions: usize,
    pub min_seconds: f64,
    pub max_seconds: f64,
}

/// The standard workloads: `rl` and `aff` 1000 runs × 1000 episodes, `irl` (L 0.5, C 1)
/// 1000 runs × 100 episodes. `scale` divides the runs (for quick checks).
pub fn standard_workloads(names: &[&'static str], scale: u64) -> anyhow::Result<Vec<Workload>> {
    let oracle = Affordances::oracle();
    let trainer = Trainer::default_for(oracle, "oracle")?;
    let mut out = Vec::new();
    for &name in names {
        let (method, episodes, feedback) = match name {
            "rl" => (Method::Rl, 1000, None),
            "aff" => (Method::Aff, 1000, None),
            "irl" => (Method::Irl, 100, Some(0.5)),
            other => anyhow::bail!("unknown workload {other}"),
        };
        let spec = ExperimentSpec {
            method,
            episodes,
            feedback,
            consistency: feedback.map(|_| 1.0),
            ..ExperimentSpec::default()
        };
        out.push(Workload {
            name,
            experiment: spec.build(oracle, Some(trainer.q()))?,
            runs: (1000 / scale.max(1)).max(1),
        });
    }
    Ok(out)
}

/// Runs the workload once on one thread; returns env-steps and seconds.
pub fn run_once(workload: &Workload, implementation: Implementation) -> (u64, f64) {
    let exp = &workload.experiment;
    let start = Instant::now();
    let tallies = match implementation {
        Implementation::Reference => {
            let mut t = Tallies::new(exp.episodes);
            for run in 0..workload.runs {
                reference::run(exp, run, &mut t);
            }
            t
        }
        Implementation::Batch => run_threads(exp, 0..workload.runs, 1, DEFAULT_BATCH, || {
            Tallies::new(exp.episodes)
        })
        .pop()
        .expect("one thread"),
    };
    let seconds = start.elapsed().as_secs_f64();
    (tallies.episodes.iter().map(|t| t.steps).sum(), seconds)
}

/// Measures each implementation on the workload, `repetitions` times each, interleaved.
pub fn measure(
    workload: &Workload,
    implementations: &[Implementation],
    repetitions: usize,
) -> Vec<Measurement> {
    let mut times = vec![Vec::new(); implementations.len()];
    let mut steps = vec![0; implementations.len()];
    for _ in 0..repetitions.max(1) {
        for (i, &imp) in implementations.iter().enumerate() {
            let (s, t) = run_once(workload, imp);
            steps[i] = s;
            times[i].push(t);
        }
    }
    implementations
        .iter()
        .zip(times)
        .zip(steps)
        .map(|((imp, t), steps)| summarize(workload.name, imp.name(), 1, steps, t))
        .collect()
}

/// Median, min and max of repeated timings of the same work.
pub fn summarize(
    workload: &str,
    implementation: &str,
    threads: usize,
    steps: u64,
    mut times: Vec<f64>,
) -> Measurement {
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    Measurement {
        workload: workload.into(),
        implementation: implementation.into(),
        threads,
        steps,
        seconds: median,
        msteps_per_s: steps as f64 / median / 1e6,
        repetitions: times.len(),
        min_seconds: times[0],
        max_seconds: *times.last().unwrap(),
    }
}
