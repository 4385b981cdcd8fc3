//! Throughput measurements: implementations side by side on the same work, in one process,
//! repetitions interleaved so that drift of a shared machine hits all of them alike.
//!
//! Workloads: the engine kernels against the scalar reference (`rl`, `aff`, `irl`, one thread),
//! the sweep server with 1 and 2 worker processes against the engine alone on the same work
//! (`sweep`), advice round trips to an attached simulated advisor against the built-in advisor
//! (`advice`), every teaching strategy in the fastest kernel (`strategies`), and how the cost
//! grows with runs, episodes and batch size (`scaling`); and the
//! memory an environment takes (`memory_per_environment`, printed with every workload).

use crate::affordances::Affordances;
use crate::engine::batch;
use crate::engine::kernel::Kernel;
use crate::engine::parallel::RangeQueue;
use crate::engine::{Experiment, Method, reference};
use crate::params::ExperimentSpec;
use crate::results::Tallies;
use crate::trainer::Trainer;
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};

/// One workload of the engine benchmark: an experiment and how many runs of it.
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
    /// The batch engine with a given kernel.
    Batch(Kernel),
}

impl Implementation {
    pub fn name(self) -> String {
        match self {
            Implementation::Reference => "reference".into(),
            Implementation::Batch(k) => k.name().into(),
        }
    }

    /// The reference, then every kernel this processor has, best first.
    pub fn all() -> Vec<Implementation> {
        std::iter::once(Implementation::Reference)
            .chain(Kernel::available().into_iter().map(Implementation::Batch))
            .collect()
    }
}

/// The median of several timed repetitions, as `irlab bench --json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct Measurement {
    pub workload: String,
    #[serde(rename = "impl")]
    pub implementation: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub threads: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub workers: Option<usize>,
    pub steps: u64,
    pub seconds: f64,
    pub msteps_per_s: f64,
    pub repetitions: usize,
    pub min_seconds: f64,
    pub max_seconds: f64,
    /// Other measured quantities (CPU use, latencies, parameters of the point).
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl Measurement {
    fn with(mut self, key: &str, value: impl Into<serde_json::Value>) -> Measurement {
        self.extra.insert(key.into(), value.into());
        self
    }
}

/// Median, min and max of repeated timings of the same work.
pub fn summarize(
    workload: &str,
    implementation: &str,
    steps: u64,
    mut times: Vec<f64>,
) -> Measurement {
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    Measurement {
        workload: workload.into(),
        implementation: implementation.into(),
        threads: None,
        workers: None,
        steps,
        seconds: median,
        msteps_per_s: steps as f64 / median / 1e6,
        repetitions: times.len(),
        min_seconds: times[0],
        max_seconds: *times.last().unwrap(),
        extra: serde_json::Map::new(),
    }
}

fn default_trainer() -> anyhow::Result<Trainer> {
    Ok(Trainer::default_for(
        Affordances::oracle(),
        "oracle",
        crate::params::Reading::Text,
    )?)
}

fn experiment(method: Method, episodes: u32, feedback: Option<f64>) -> anyhow::Result<Experiment> {
    let trainer = default_trainer()?;
    let spec = ExperimentSpec {
        method,
        episodes,
        feedback,
        consistency: feedback.map(|_| 1.0),
        ..ExperimentSpec::default()
    };
    Ok(spec.build(Affordances::oracle(), Some(trainer.q()))?)
}

/// The standard engine workloads: `rl` and `aff` 1000 runs × 1000 episodes, `irl` (L 0.5,
/// C 1) 1000 runs × 100 episodes; oracle affordances.
pub fn standard_workloads(names: &[&'static str]) -> anyhow::Result<Vec<Workload>> {
    names
        .iter()
        .map(|&name| {
            let (method, episodes, feedback) = match name {
                "rl" => (Method::Rl, 1000, None),
                "aff" => (Method::Aff, 1000, None),
                "irl" => (Method::Irl, 100, Some(0.5)),
                other => anyhow::bail!("unknown workload {other}"),
            };
            Ok(Workload {
                name,
                experiment: experiment(method, episodes, feedback)?,
                runs: 1000,
            })
        })
        .collect()
}

/// Runs `runs` of `exp` once on one thread; returns env-steps and seconds.
pub fn run_once(
    exp: &Experiment,
    runs: u64,
    implementation: Implementation,
    batch_size: usize,
) -> (u64, f64) {
    let start = Instant::now();
    let mut tallies = Tallies::new(exp.episodes);
    match implementation {
        Implementation::Reference => {
            for run in 0..runs {
                reference::run(exp, run, &mut tallies);
            }
        }
        Implementation::Batch(kernel) => batch::run_with(
            kernel,
            exp,
            batch_size,
            &RangeQueue::new(0..runs),
            &mut tallies,
        ),
    }
    let seconds = start.elapsed().as_secs_f64();
    (tallies.episodes.iter().map(|t| t.steps).sum(), seconds)
}

/// A sink that only adds up the steps: what the engine costs without the per-episode tallies.
struct StepCount(u64);

impl crate::engine::Sink for StepCount {
    fn episode(&mut self, _run: u64, _episode: u32, record: crate::engine::EpisodeRecord) {
        self.0 += record.steps as u64;
    }
}

/// `run_once` in a kernel with a sink that only counts steps.
fn run_once_counting(exp: &Experiment, runs: u64, kernel: Kernel, batch_size: usize) -> (u64, f64) {
    let start = Instant::now();
    let mut count = StepCount(0);
    batch::run_with(
        kernel,
        exp,
        batch_size,
        &RangeQueue::new(0..runs),
        &mut count,
    );
    (count.0, start.elapsed().as_secs_f64())
}

/// The engine workloads: every implementation on the same work, repetitions interleaved.
pub fn engines(names: &[&'static str], repetitions: usize) -> anyhow::Result<Vec<Measurement>> {
    let mut out = Vec::new();
    for w in standard_workloads(names)? {
        let implementations = Implementation::all();
        let mut times = vec![Vec::new(); implementations.len()];
        let mut steps = vec![0; implementations.len()];
        for _ in 0..repetitions.max(1) {
            for (i, &imp) in implementations.iter().enumerate() {
                let (s, t) = run_once(&w.experiment, w.runs, imp, batch_default());
                steps[i] = s;
                times[i].push(t);
            }
        }
        for ((imp, t), s) in implementations.iter().zip(times).zip(steps) {
            let mut m = summarize(w.name, &imp.name(), s, t);
            m.threads = Some(1);
            out.push(
                m.with("runs", w.runs)
                    .with("episodes", w.experiment.episodes),
            );
        }
    }
    Ok(out)
}

fn batch_default() -> usize {
    crate::engine::parallel::DEFAULT_BATCH
}

/// The sweep of the `sweep` workload: `points` aff points × 100 runs × 1000 episodes (oracle
/// affordances, learning rates spread over a grid).
fn sweep_file(dir: &Path, points: usize) -> anyhow::Result<std::path::PathBuf> {
    let alphas: Vec<String> = (0..points)
        .map(|i| format!("{}", 0.05 + 0.9 * i as f64 / points as f64))
        .collect();
    let text = format!(
        "name = \"bench\"\nruns = 100\nepisodes = 1000\n[params]\nmethod = \"aff\"\naffordances = \"oracle\"\n[grid]\nalpha = [{}]\n",
        alphas.join(", ")
    );
    let path = dir.join("bench.toml");
    std::fs::write(&path, text)?;
    Ok(path)
}

/// The sweep server with 1 and 2 workers against the engine alone (one thread) on the same
/// points, plus CPU use of the whole sweep and of the coordinator.
pub fn sweep(points: usize, repetitions: usize) -> anyhow::Result<Vec<Measurement>> {
    let dir = tempfile::tempdir()?;
    let file = sweep_file(dir.path(), points)?;
    let plan = crate::sweep::plan::load(&file).map_err(anyhow::Error::new)?;
    let experiments: Vec<Experiment> = plan
        .points
        .iter()
        .map(|p| p.spec.build(Affordances::oracle(), None))
        .collect::<Result<_, _>>()?;
    let kernel = Kernel::detect();
    let mut engine_times = Vec::new();
    let mut sweep_times = [Vec::new(), Vec::new()];
    let mut cpu = [Vec::new(), Vec::new()];
    let mut coordinator_cpu = [Vec::new(), Vec::new()];
    // The coordinator's CPU while workers step (of the serving wall time), and the wall time
    // outside serving (start-up, stopping workers, writing the outputs).
    let mut serving_cpu = [Vec::new(), Vec::new()];
    let mut output_seconds = [Vec::new(), Vec::new()];
    let mut steps = 0;
    for rep in 0..repetitions.max(1) {
        let start = Instant::now();
        steps = 0;
        for exp in &experiments {
            steps += run_once(
                exp,
                plan.runs,
                Implementation::Batch(kernel),
                batch_default(),
            )
            .0;
        }
        engine_times.push(start.elapsed().as_secs_f64());
        for (i, workers) in [1usize, 2].into_iter().enumerate() {
            let out = dir.path().join(format!("out-{rep}-{workers}"));
            let (self_before, children_before) = crate::sweep::cpu_seconds();
            let start = Instant::now();
            let summary =
                crate::sweep::coordinator::run(&crate::sweep::coordinator::SweepOptions {
                    file: file.clone(),
                    out: out.clone(),
                    workers,
                    resume: false,
                    force: false,
                    job_runs: None,
                    batch: batch_default(),
                    worker_exe: None,
                    wait_for_advisor: false,
                    stall_timeout: crate::sweep::coordinator::STALL_TIMEOUT,
                })?;
            let wall = start.elapsed().as_secs_f64();
            let (self_after, children_after) = crate::sweep::cpu_seconds();
            sweep_times[i].push(wall);
            let coordinator = self_after - self_before;
            let total = coordinator + children_after - children_before;
            cpu[i].push(100.0 * total / wall);
            coordinator_cpu[i].push(100.0 * coordinator / wall);
            serving_cpu[i].push(100.0 * summary.serving_cpu_seconds / summary.serving_seconds);
            output_seconds[i].push(summary.wall_seconds - summary.serving_seconds);
            let _ = std::fs::remove_dir_all(&out);
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let engine = summarize(
        "sweep",
        &format!("engine alone ({})", kernel.name()),
        steps,
        engine_times,
    );
    let mut out = vec![
        Measurement {
            threads: Some(1),
            ..engine.clone()
        }
        .with("points", points),
    ];
    let mut rate_1 = 0.0;
    for (i, workers) in [1usize, 2].into_iter().enumerate() {
        let mut m = summarize("sweep", "sweep", steps, sweep_times[i].clone());
        m.workers = Some(workers);
        if workers == 1 {
            rate_1 = m.msteps_per_s;
        }
        let speedup = m.msteps_per_s / rate_1;
        let overhead = m.seconds / engine.seconds * workers as f64 - 1.0;
        let vs_engine = m.msteps_per_s / (engine.msteps_per_s * workers as f64);
        m = m
            .with("points", points)
            .with("cpu_percent", median(cpu[i].clone()))
            .with(
                "coordinator_cpu_percent",
                median(coordinator_cpu[i].clone()),
            )
            .with(
                "coordinator_cpu_percent_serving",
                median(serving_cpu[i].clone()),
            )
            .with("seconds_outside_serving", median(output_seconds[i].clone()))
            .with("speedup_vs_1_worker", speedup)
            .with("vs_engine_rate_times_workers", vs_engine)
            .with("overhead_vs_engine_alone", overhead);
        out.push(m);
    }
    Ok(out)
}

/// `irl` with an external advisor at zero latency (a simulated human-proxy process) against the
/// built-in advisor on the same work, and the advice round-trip latency.
pub fn advice(repetitions: usize) -> anyhow::Result<Vec<Measurement>> {
    let dir = tempfile::tempdir()?;
    let out = dir.path().join("advised");
    std::fs::create_dir_all(&out)?;
    let exe = std::env::current_exe()?;
    let log = dir.path().join("proxy.jsonl");
    let mut proxy = std::process::Command::new(&exe)
        .args(["human-proxy", "--simulate", "--latency-ms", "0", "--log"])
        .arg(&log)
        .arg("--attach")
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let scope = crate::ipc::Scope::enter(&out)?;
    let result = (|| {
        crate::advice::require_advisor(&scope, true)?;
        let builtin = experiment(Method::Irl, 100, Some(0.5))?;
        let mut external = builtin.clone();
        external.advice.as_mut().expect("irl").policy = None;
        let runs = 100;
        let settings = crate::engine::external::ExternalAdvice {
            timeout: Duration::from_secs(60),
            point: 0,
        };
        let (mut builtin_times, mut external_times) = (Vec::new(), Vec::new());
        let (mut steps, mut latencies) = (0, crate::engine::external::Latencies::default());
        let mut asked = 0;
        for _ in 0..repetitions.max(1) {
            let (s, t) = run_once(
                &builtin,
                runs,
                Implementation::Batch(Kernel::detect()),
                batch_default(),
            );
            builtin_times.push(t);
            steps = s;
            let start = Instant::now();
            let (parts, traffic) = crate::advice::run_threads(
                &scope,
                &external,
                0..runs,
                1,
                batch_default(),
                &settings,
                false,
                || Tallies::new(external.episodes),
            )?;
            external_times.push(start.elapsed().as_secs_f64());
            latencies.merge(&traffic.latencies);
            asked = parts[0].episodes.iter().map(|t| t.asked).sum::<u64>();
        }
        let mut b = summarize("advice", "builtin", steps, builtin_times);
        b.threads = Some(1);
        let mut e = summarize(
            "advice",
            "external (simulated, 0 ms)",
            steps,
            external_times,
        );
        e.threads = Some(1);
        let per_s = asked as f64 / e.seconds;
        let e = e
            .with("questions", asked)
            .with("latency_p50_ms", latencies.quantile_ms(0.5))
            .with("latency_p99_ms", latencies.quantile_ms(0.99))
            .with("questions_per_s", per_s);
        Ok(vec![b, e])
    })();
    // SAFETY: plain signal to our child.
    unsafe {
        libc::kill(proxy.id() as libc::pid_t, libc::SIGTERM);
    }
    let _ = proxy.wait();
    result
}

/// Every advising teaching strategy in the fastest kernel, side by side with `random` in one
/// run (repetitions interleaved): `irl`, C = 1, unlimited budget, always followed, L = 0.5 for
/// `random`, the default thresholds t = t_ask = 0.05; 1000 runs × 100 episodes, one thread.
/// Each is measured into the tallies `irlab run` keeps and into a sink that only counts steps
/// (`sink` = `tallies` | `steps`), which tells the engine's share from the tallies'.
pub fn strategies(repetitions: usize) -> anyhow::Result<Vec<Measurement>> {
    use crate::engine::Strategy;
    use crate::params::defaults;
    let kernel = Kernel::detect();
    let trainer = default_trainer()?;
    let runs = 1000;
    let mut points = Vec::new();
    for strategy in Strategy::ALL.into_iter().filter(|s| s.advises()) {
        let spec = ExperimentSpec {
            method: Method::Irl,
            episodes: 100,
            advice: Some(strategy),
            feedback: strategy.uses_feedback().then_some(0.5),
            consistency: Some(1.0),
            threshold: strategy.uses_threshold().then_some(defaults::THRESHOLD),
            ask_threshold: strategy
                .uses_ask_threshold()
                .then_some(defaults::ASK_THRESHOLD),
            ..ExperimentSpec::default()
        };
        let exp = spec.build(Affordances::oracle(), Some(trainer.q()))?;
        anyhow::ensure!(
            exp.batch_supported(),
            "{strategy}: not stepped by the kernels"
        );
        points.push((strategy, exp));
    }
    let mut times = vec![[Vec::new(), Vec::new()]; points.len()];
    let mut steps = vec![0; points.len()];
    for _ in 0..repetitions.max(1) {
        for (i, (_, exp)) in points.iter().enumerate() {
            let (s, t) = run_once(exp, runs, Implementation::Batch(kernel), batch_default());
            steps[i] = s;
            times[i][0].push(t);
            let (s, t) = run_once_counting(exp, runs, kernel, batch_default());
            assert_eq!(s, steps[i], "the same work into either sink");
            times[i][1].push(t);
        }
    }
    let mut out = Vec::new();
    for (((strategy, exp), [tallies, counted]), s) in points.iter().zip(times).zip(steps) {
        for (sink, t) in [("tallies", tallies), ("steps", counted)] {
            let mut m = summarize("strategies", strategy.name(), s, t);
            m.threads = Some(1);
            out.push(
                m.with("kernel", kernel.name())
                    .with("sink", sink)
                    .with("runs", runs)
                    .with("episodes", exp.episodes)
                    .with("episode_records", runs * exp.episodes as u64),
            );
        }
    }
    Ok(out)
}

/// How the kernel's cost grows with runs, episodes and batch size (`aff`, one thread).
pub fn scaling(repetitions: usize) -> anyhow::Result<Vec<Measurement>> {
    let kernel = Kernel::detect();
    let mut out = Vec::new();
    let mut point = |runs: u64, episodes: u32, batch_size: usize| -> anyhow::Result<()> {
        let exp = experiment(Method::Aff, episodes, None)?;
        let mut times = Vec::new();
        let mut steps = 0;
        for _ in 0..repetitions.max(1) {
            let (s, t) = run_once(&exp, runs, Implementation::Batch(kernel), batch_size);
            steps = s;
            times.push(t);
        }
        let mut m = summarize("scaling", kernel.name(), steps, times);
        m.threads = Some(1);
        out.push(
            m.with("runs", runs)
                .with("episodes", episodes)
                .with("batch", batch_size),
        );
        Ok(())
    };
    for runs in [100, 1000, 10_000] {
        point(runs, 1000, 64)?;
    }
    for episodes in [10, 100, 10_000] {
        point(1000, episodes, 64)?;
    }
    for batch_size in [16, 32, 128, 256, 1024] {
        point(1000, 1000, batch_size)?;
    }
    Ok(out)
}

/// Bytes each environment of the batch engine holds (the `aff` layout: rows of 4 slots):
/// Q-table, random stream, the rest (lane fields, the block's draws and room for its records).
pub fn memory_per_environment() -> serde_json::Value {
    let (q, total) = batch::bytes_per_environment(4, false);
    let (q_rl, total_rl) = batch::bytes_per_environment(8, false);
    serde_json::json!({
        "workload": "memory",
        "q_table_bytes": q,
        "rng_bytes": 32,
        "other_bytes": total - q - 32,
        "bytes_per_environment": total,
        "bytes_for_1m_environments": total * 1_000_000,
        "q_table_bytes_rl": q_rl,
        "bytes_per_environment_rl": total_rl,
    })
}
