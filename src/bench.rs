//! Throughput measurements: implementations side by side on the same work, in one process,
//! repetitions interleaved so that drift of a shared machine hits all of them alike.
//!
//! Workloads: the engine kernels against the scalar reference (`rl`, `aff`, `irl`, one thread),
//! the sweep server with 1 and 2 worker processes against the engine alone on the same work
//! (`sweep`), advice round trips to an attached simulated advisor against the built-in advisor
//! (`advice`), every teaching strategy and exploration rule in the fastest kernel
//! (`strategies`, `explorations`), and how the cost grows with runs, episodes and batch size
//! (`scaling`); and the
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
    (tallies.steps(), seconds)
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

/// The core's clock right after some work, in GHz, or `None` off x86-64.
///
/// Processors without cycle counters in a virtual machine still run a chain of dependent
/// register-to-register additions at one per cycle (on every x86-64 core), so timing such a
/// chain gives the clock. Not additions of an immediate: cores of the Golden Cove line fold
/// those into one another before they execute, and ran the chain at 12.9–14.4 "GHz" on a
/// 3.4 GHz core (a chain of multiplies, 3 cycles each, read 3.40–3.50 GHz there). Timed just
/// after the work, it reads the clock the work left the core at: AVX-512 arithmetic lowers the
/// clock on some processors, and the lower clock holds for milliseconds after it. Best of 5
/// rounds of 200 000 cycles (0.1 ms at 2 GHz): an interruption only makes a round slower.
pub fn clock_ghz() -> Option<f64> {
    const ROUNDS: usize = 5;
    const LOOPS: u64 = 25_000;
    const ADDS_PER_LOOP: u64 = 8;
    #[cfg(target_arch = "x86_64")]
    {
        let mut best = f64::INFINITY;
        for _ in 0..ROUNDS {
            let (mut sum, mut loops, one) = (0u64, LOOPS, 1u64);
            let start = Instant::now();
            // SAFETY: registers only; the loop ends when `loops` reaches 0 (it starts above 0).
            unsafe {
                std::arch::asm!(
                    "2:",
                    "add {sum}, {one}", "add {sum}, {one}", "add {sum}, {one}", "add {sum}, {one}",
                    "add {sum}, {one}", "add {sum}, {one}", "add {sum}, {one}", "add {sum}, {one}",
                    "dec {loops}",
                    "jnz 2b",
                    sum = inout(reg) sum,
                    loops = inout(reg) loops,
                    one = in(reg) one,
                    options(nomem, nostack),
                );
            }
            let seconds = start.elapsed().as_secs_f64();
            debug_assert_eq!((sum, loops), (LOOPS * ADDS_PER_LOOP, 0));
            best = best.min(seconds);
        }
        Some((LOOPS * ADDS_PER_LOOP) as f64 / best / 1e9)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (ROUNDS, LOOPS, ADDS_PER_LOOP);
        None
    }
}

/// The engine workloads: every implementation on the same work, repetitions interleaved.
pub fn engines(names: &[&'static str], repetitions: usize) -> anyhow::Result<Vec<Measurement>> {
    let mut out = Vec::new();
    for w in standard_workloads(names)? {
        let implementations = Implementation::all();
        let mut times = vec![Vec::new(); implementations.len()];
        let mut clocks = vec![Vec::new(); implementations.len()];
        let mut steps = vec![0; implementations.len()];
        for _ in 0..repetitions.max(1) {
            for (i, &imp) in implementations.iter().enumerate() {
                let (s, t) = run_once(&w.experiment, w.runs, imp, batch_default());
                clocks[i].extend(clock_ghz());
                steps[i] = s;
                times[i].push(t);
            }
        }
        for (((imp, t), s), mut ghz) in implementations.iter().zip(times).zip(steps).zip(clocks) {
            let mut m = summarize(w.name, &imp.name(), s, t);
            m.threads = Some(1);
            m = m
                .with("runs", w.runs)
                .with("episodes", w.experiment.episodes);
            if !ghz.is_empty() {
                ghz.sort_by(f64::total_cmp);
                let ghz = ghz[ghz.len() / 2];
                // Cycles of the median repetition at the median clock after the repetitions.
                let cycles = ghz * 1e3 / m.msteps_per_s;
                m = m.with("ghz", ghz).with("cycles_per_step", cycles);
            }
            out.push(m);
        }
    }
    Ok(out)
}

fn batch_default() -> usize {
    crate::engine::parallel::DEFAULT_BATCH
}

/// The sweep of the `sweep` workload: `points` aff points × `runs` runs × 1000 episodes
/// (oracle affordances, learning rates spread over a grid).
fn sweep_file(dir: &Path, points: usize, runs: u64) -> anyhow::Result<std::path::PathBuf> {
    let alphas: Vec<String> = (0..points)
        .map(|i| format!("{}", 0.05 + 0.9 * i as f64 / points as f64))
        .collect();
    let text = format!(
        "name = \"bench\"\nruns = {runs}\nepisodes = 1000\n[params]\nmethod = \"aff\"\naffordances = \"oracle\"\n[grid]\nalpha = [{}]\n",
        alphas.join(", ")
    );
    let path = dir.join("bench.toml");
    std::fs::write(&path, text)?;
    Ok(path)
}

/// The sweep server with 1 and 2 workers against the engine alone (one thread) on the same
/// points, with the default (cost-aware) split and with every point one job, plus CPU use of the
/// whole sweep and of the coordinator.
pub fn sweep(points: usize, runs: u64, repetitions: usize) -> anyhow::Result<Vec<Measurement>> {
    let dir = tempfile::tempdir()?;
    let file = sweep_file(dir.path(), points, runs)?;
    let plan = crate::sweep::plan::load(&file).map_err(anyhow::Error::new)?;
    let experiments: Vec<Experiment> = plan
        .points
        .iter()
        .map(|p| p.spec.build(Affordances::oracle(), None))
        .collect::<Result<_, _>>()?;
    let kernel = Kernel::detect();
    // (name, runs per job): the default split, and whole points.
    let splits = [("sweep", None), ("sweep, whole points", Some(runs))];
    let workers_of = [1usize, 2];
    let cells = splits.len() * workers_of.len();
    let mut engine_times = Vec::new();
    let mut engine_2_times = Vec::new();
    let mut sweep_times = vec![Vec::new(); cells];
    let mut cpu = vec![Vec::new(); cells];
    let mut coordinator_cpu = vec![Vec::new(); cells];
    // The coordinator's CPU while workers step (of the serving wall time), and the wall time
    // outside serving (start-up, stopping workers, writing the outputs).
    let mut serving_cpu = vec![Vec::new(); cells];
    let mut output_seconds = vec![Vec::new(); cells];
    let mut jobs = vec![0; cells];
    let mut steps = 0;
    for rep in 0..repetitions.max(1) {
        let start = Instant::now();
        steps = 0;
        for exp in &experiments {
            steps += run_once(exp, runs, Implementation::Batch(kernel), batch_default()).0;
        }
        engine_times.push(start.elapsed().as_secs_f64());
        engine_2_times.push(engine_on_threads(&experiments, runs, kernel, 2));
        for (s, (_, job_runs)) in splits.iter().enumerate() {
            for (w, &workers) in workers_of.iter().enumerate() {
                let i = s * workers_of.len() + w;
                let out = dir.path().join(format!("out-{rep}-{i}"));
                let (self_before, children_before) = crate::sweep::cpu_seconds();
                let start = Instant::now();
                let summary =
                    crate::sweep::coordinator::run(&crate::sweep::coordinator::SweepOptions {
                        file: file.clone(),
                        out: out.clone(),
                        workers,
                        resume: false,
                        force: false,
                        job_runs: *job_runs,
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
                jobs[i] = summary.jobs;
                let _ = std::fs::remove_dir_all(&out);
            }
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
        engine_times.clone(),
    );
    // Two threads taking whole points in turn: what two cores of this machine step without
    // processes, messages or files.
    let engine_2 = summarize(
        "sweep",
        &format!("engine alone ({})", kernel.name()),
        steps,
        engine_2_times.clone(),
    );
    let mut out = vec![
        Measurement {
            threads: Some(1),
            ..engine.clone()
        }
        .with("points", points)
        .with("runs", runs),
        Measurement {
            threads: Some(2),
            ..engine_2.clone()
        }
        .with("points", points)
        .with("runs", runs)
        .with(
            "speedup_vs_1_thread",
            engine_2.msteps_per_s / engine.msteps_per_s,
        ),
    ];
    for (s, (name, _)) in splits.iter().enumerate() {
        let mut rate_1 = 0.0;
        for (w, &workers) in workers_of.iter().enumerate() {
            let i = s * workers_of.len() + w;
            let mut m = summarize("sweep", name, steps, sweep_times[i].clone());
            m.workers = Some(workers);
            if workers == 1 {
                rate_1 = m.msteps_per_s;
            }
            let speedup = m.msteps_per_s / rate_1;
            // Against the engine alone on as many threads as there are workers.
            let alone = if workers == 1 { &engine } else { &engine_2 };
            let overhead = m.seconds / alone.seconds - 1.0;
            // The same, repetition by repetition: each sweep against the engine alone measured
            // just before it, so that a machine whose speed drifts from one repetition to the
            // next (busy neighbours) shifts both sides of each ratio alike.
            let alone_times = if workers == 1 {
                &engine_times
            } else {
                &engine_2_times
            };
            let paired = median(
                sweep_times[i]
                    .iter()
                    .zip(alone_times)
                    .map(|(sweep, alone)| sweep / alone - 1.0)
                    .collect(),
            );
            let vs_engine = m.msteps_per_s / (engine.msteps_per_s * workers as f64);
            m = m
                .with("points", points)
                .with("runs", runs)
                .with("jobs", jobs[i])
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
                .with("overhead_vs_engine_alone", overhead)
                .with("overhead_paired", paired);
            out.push(m);
        }
    }
    Ok(out)
}

/// Seconds to step `runs` runs of every experiment on `threads` threads, each taking the next
/// whole experiment in turn, as workers take whole points.
fn engine_on_threads(experiments: &[Experiment], runs: u64, kernel: Kernel, threads: usize) -> f64 {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let start = Instant::now();
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                while let Some(exp) =
                    experiments.get(next.fetch_add(1, std::sync::atomic::Ordering::Relaxed))
                {
                    run_once(exp, runs, Implementation::Batch(kernel), batch_default());
                }
            });
        }
    });
    start.elapsed().as_secs_f64()
}

/// Runs of the `advice` workload (`irl`, L = 0.5, C = 1, 100 episodes each).
pub const ADVICE_RUNS: u64 = 300;
/// The apprentice's batch in the `advice` workload, and the most `--advice-batch` allows.
pub const ADVICE_BATCH: usize = 256;
pub const MAX_ADVICE_BATCH: usize = 65_536;

/// One external advisor the `advice` workload measures: a name and its command line (the
/// `--attach DIR` is added).
struct Attached {
    name: &'static str,
    program: std::path::PathBuf,
    args: Vec<std::ffi::OsString>,
}

/// The advisors of the `advice` workload: `irlab advisor` (sleeping on its WaitSet, and with
/// `--poll`), `irlab human-proxy --simulate` at zero latency, and `scripts/advisor.py` when
/// Python and its `iceoryx2` package are there.
fn advisors(dir: &Path, exe: &Path) -> anyhow::Result<Vec<Attached>> {
    let trainer = default_trainer()?;
    let file = dir.join("trainer.bin");
    trainer.save(&file)?;
    // The table as `irlab trainer-table` prints it.
    let mut csv = String::from("state,a0,a1,a2,a3,a4,a5,a6,a7\n");
    let mut buffer = ryu::Buffer::new();
    for (s, row) in trainer.q().chunks(crate::task::ACTIONS).enumerate() {
        csv.push_str(&s.to_string());
        for &v in row {
            csv.push(',');
            csv.push_str(buffer.format(v));
        }
        csv.push('\n');
    }
    let table = dir.join("trainer.csv");
    std::fs::write(&table, csv)?;
    let os = |v: &[&std::ffi::OsStr]| v.iter().map(|s| s.to_os_string()).collect::<Vec<_>>();
    let mut all = vec![
        Attached {
            name: "irlab advisor",
            program: exe.to_path_buf(),
            args: os(&["advisor".as_ref(), "--trainer".as_ref(), file.as_os_str()]),
        },
        Attached {
            name: "irlab advisor --poll",
            program: exe.to_path_buf(),
            args: os(&[
                "advisor".as_ref(),
                "--trainer".as_ref(),
                file.as_os_str(),
                "--poll".as_ref(),
            ]),
        },
        Attached {
            name: "human-proxy --simulate",
            program: exe.to_path_buf(),
            args: os(&[
                "human-proxy".as_ref(),
                "--simulate".as_ref(),
                "--latency-ms".as_ref(),
                "0".as_ref(),
                "--trainer".as_ref(),
                file.as_os_str(),
                "--log".as_ref(),
                dir.join("proxy.jsonl").as_os_str(),
            ]),
        },
    ];
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/advisor.py");
    let python = std::process::Command::new("python3")
        .args(["-c", "import iceoryx2"])
        .output()
        .is_ok_and(|o| o.status.success());
    if script.is_file() && python {
        all.push(Attached {
            name: "scripts/advisor.py",
            program: "python3".into(),
            args: os(&[script.as_os_str(), "--q-csv".as_ref(), table.as_os_str()]),
        });
    } else {
        eprintln!(
            "bench advice: scripts/advisor.py not measured (needs python3 with `pip install iceoryx2==0.10.0` and the script at {})",
            script.display()
        );
    }
    Ok(all)
}

/// What one external run of the `advice` workload measured.
struct AdvisedRun {
    seconds: f64,
    steps: u64,
    questions: u64,
    traffic: crate::engine::external::AdviceTraffic,
    /// CPU seconds the advisor process used during the run.
    advisor_cpu: f64,
}

/// Starts `advisor` attached to `out`, runs the external experiment once against it, stops it.
fn advised_run(
    advisor: &Attached,
    out: &Path,
    exp: &Experiment,
    batch: usize,
) -> anyhow::Result<AdvisedRun> {
    std::fs::create_dir_all(out)?;
    let mut child = std::process::Command::new(&advisor.program)
        .args(&advisor.args)
        .arg("--attach")
        .arg(out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let stop = |child: &mut std::process::Child| {
        // SAFETY: a plain signal to our own child, which we reap right after.
        unsafe {
            libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
        }
        let _ = child.wait();
    };
    let result = (|| {
        let scope = crate::ipc::Scope::enter(out)?;
        let node = scope.node(&format!("irlab-bench-{}", std::process::id()))?;
        let service = crate::advice::advice_service(&node)?;
        let started = Instant::now();
        while crate::advice::advisors_attached(&service) == 0 {
            if child.try_wait()?.is_some() || started.elapsed() > Duration::from_secs(60) {
                anyhow::bail!("{} did not attach", advisor.name);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let settings = crate::engine::external::ExternalAdvice {
            timeout: Duration::from_secs(60),
            point: 0,
        };
        let cpu = || crate::ipc::process_cpu_ticks(child.id() as u64).unwrap_or(0);
        let before = cpu();
        let start = Instant::now();
        let (parts, traffic) = crate::advice::run_threads(
            &scope,
            exp,
            0..ADVICE_RUNS,
            1,
            batch,
            &settings,
            false,
            || Tallies::new(exp.episodes),
        )?;
        let seconds = start.elapsed().as_secs_f64();
        // SAFETY: sysconf has no preconditions.
        let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
        let advisor_cpu = (cpu() - before) as f64 / ticks;
        let total = parts[0].total();
        Ok(AdvisedRun {
            seconds,
            steps: total.steps,
            questions: total.asked,
            traffic,
            advisor_cpu,
        })
    })();
    stop(&mut child);
    result
}

/// Every teaching strategy (and Advise) in the fastest kernel, side by side with `random` in one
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
    for strategy in Strategy::ALL {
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

/// `irl` (L = 0.5, C = 1, `ADVICE_RUNS` × 100 episodes, one apprentice thread) asking each
/// attached advisor at zero latency, side by side with the built-in advisor on the same work,
/// repetitions interleaved; with round-trip percentiles, requests and the advisor's CPU time.
pub fn advice(repetitions: usize, batch: usize) -> anyhow::Result<Vec<Measurement>> {
    let dir = tempfile::tempdir()?;
    let exe = std::env::current_exe()?;
    let advisors = advisors(dir.path(), &exe)?;
    let builtin = experiment(Method::Irl, 100, Some(0.5))?;
    let mut external = builtin.clone();
    external.advice.as_mut().expect("irl").policy = None;
    let mut builtin_times = Vec::new();
    let mut steps = 0;
    let mut runs: Vec<Vec<AdvisedRun>> = advisors.iter().map(|_| Vec::new()).collect();
    for rep in 0..repetitions.max(1) {
        let (s, t) = run_once(
            &builtin,
            ADVICE_RUNS,
            Implementation::Batch(Kernel::detect()),
            batch_default(),
        );
        builtin_times.push(t);
        steps = s;
        for (i, advisor) in advisors.iter().enumerate() {
            let out = dir.path().join(format!("advised-{i}-{rep}"));
            let run = advised_run(advisor, &out, &external, batch)?;
            anyhow::ensure!(
                run.steps == steps,
                "{}: {} env-steps, the built-in advisor's run {steps}: an answer was lost",
                advisor.name,
                run.steps
            );
            runs[i].push(run);
        }
    }
    let mut b = summarize("advice", "builtin", steps, builtin_times);
    b.threads = Some(1);
    let mut out = vec![b.with("batch", batch_default())];
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    for (advisor, runs) in advisors.iter().zip(runs) {
        let mut latencies = crate::engine::external::Latencies::default();
        for r in &runs {
            latencies.merge(&r.traffic.latencies);
        }
        let questions = runs[0].questions;
        let requests = median(runs.iter().map(|r| r.traffic.requests as f64).collect());
        let sleeps = median(runs.iter().map(|r| r.traffic.sleeps as f64).collect());
        let cpu = median(runs.iter().map(|r| r.advisor_cpu).collect());
        let mut m = summarize(
            "advice",
            advisor.name,
            steps,
            runs.iter().map(|r| r.seconds).collect(),
        );
        m.threads = Some(1);
        let per_s = questions as f64 / m.seconds;
        out.push(
            m.with("batch", batch)
                .with("questions", questions)
                .with("questions_per_s", per_s)
                .with("latency_p50_ms", latencies.quantile_ms(0.5))
                .with("latency_p99_ms", latencies.quantile_ms(0.99))
                .with("requests", requests)
                .with(
                    "questions_per_request",
                    questions as f64 / requests.max(1.0),
                )
                .with("apprentice_sleeps", sleeps)
                .with("advisor_cpu_us_per_question", cpu * 1e6 / questions as f64),
        );
    }
    Ok(out)
}

/// Minor page faults of this process so far.
fn page_faults() -> u64 {
    // SAFETY: rusage is a plain struct, for which all zeros is a valid value.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage writes that struct and nothing else.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    u.ru_minflt as u64
}

/// An advisor and an apprentice's end in this process and thread, connected (in a scope of
/// their own, under `dir`).
struct Loopback<'a> {
    server: crate::advice::AdviceServer,
    client: crate::advice::AdviceClient<'a>,
    teacher: crate::advice::TrainerAdvisor,
    next_id: u64,
    answers: Vec<irlab_schemas::advice::AdviceAnswer>,
    ids: Vec<u64>,
}

impl Loopback<'_> {
    /// One request of `n` questions there and back: the advisor answers it in one response.
    fn round_trip(&mut self, n: usize) -> anyhow::Result<()> {
        use crate::engine::external::AdviceChannel;
        let queries: Vec<_> = (0..n as u64)
            .map(|i| irlab_schemas::advice::AdviceQuery {
                id: self.next_id + i,
                state: (i % 45) as u8,
                afforded: crate::task::ORACLE_MASKS[(i % 45) as usize],
                ..Default::default()
            })
            .collect();
        self.next_id += n as u64;
        anyhow::ensure!(self.client.ask(&queries), "no advisor");
        self.answers.clear();
        let mut abandoned = Vec::new();
        let started = Instant::now();
        while self.answers.len() < n {
            while let Some(request) = self.server.receive()? {
                let q = request.payload();
                let teacher = &mut self.teacher;
                self.server
                    .answer_with(&request, q.len(), |i| teacher.answer(&q[i]));
            }
            self.client.collect(&mut self.answers, &mut abandoned);
            // The advisor lets go of a request once it has answered it, which shows as
            // abandoned; it is lost only if answers are then missing (they arrive before).
            let lost = self.answers.len() < n && !abandoned.is_empty();
            anyhow::ensure!(
                !lost && started.elapsed() < Duration::from_secs(10),
                "a loopback request was lost"
            );
        }
        self.ids.clear();
        self.ids.extend(queries.iter().map(|q| q.id));
        self.client.forget(&self.ids);
        Ok(())
    }
}

/// What advice costs apart from waking up: connecting an apprentice that keeps 1, 2, 4 or 8
/// requests out (time and page faults from its node to its first answer), and the round trip
/// of one request of n questions with both ends in one thread (so without sleeps or wake-ups),
/// from which the fixed cost per request and the cost per question follow.
pub fn advice_costs(repetitions: usize, batch: usize) -> anyhow::Result<Vec<Measurement>> {
    let teacher = default_trainer()?;
    let dir = tempfile::tempdir()?;
    let in_flights = [1usize, 2, 4, 8];
    let mut startup: Vec<Vec<(f64, u64)>> = in_flights.iter().map(|_| Vec::new()).collect();
    let sizes = [1usize, 16, 64, 256, 1024];
    let mut trips: Vec<Vec<f64>> = sizes.iter().map(|_| Vec::new()).collect();
    const TRIPS: usize = 2000;
    for rep in 0..repetitions.max(1) {
        for (k, &in_flight) in in_flights.iter().enumerate() {
            let out = dir.path().join(format!("startup-{rep}-{in_flight}"));
            std::fs::create_dir_all(&out)?;
            let scope = crate::ipc::Scope::enter(&out)?;
            let (faults, start) = (page_faults(), Instant::now());
            let node = scope.node("irlab-bench-apprentice")?;
            let client = crate::advice::AdviceClient::keeping_out(
                &node,
                &scope,
                batch.max(1024),
                false,
                in_flight,
            )?;
            let server =
                crate::advice::AdviceServer::attach_for(&scope, "irlab-bench-advisor", in_flight)?;
            let mut lb = Loopback {
                server,
                client,
                teacher: crate::advice::TrainerAdvisor::new(teacher.q(), 1.0, 1),
                next_id: 0,
                answers: Vec::new(),
                ids: Vec::new(),
            };
            lb.round_trip(1)?;
            startup[k].push((start.elapsed().as_secs_f64(), page_faults() - faults));
            if in_flight == crate::advice::REQUESTS_IN_FLIGHT {
                for (j, &n) in sizes.iter().enumerate() {
                    lb.round_trip(n)?; // the first of a size may grow the memory
                    let start = Instant::now();
                    for _ in 0..TRIPS {
                        lb.round_trip(n)?;
                    }
                    trips[j].push(start.elapsed().as_secs_f64() / TRIPS as f64);
                }
            }
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mut out = Vec::new();
    for (&in_flight, s) in in_flights.iter().zip(startup) {
        let seconds: Vec<f64> = s.iter().map(|(t, _)| *t).collect();
        let faults = median(s.iter().map(|(_, f)| *f as f64).collect());
        out.push(
            summarize("advice-connect", "apprentice + advisor", 0, seconds)
                .with("requests_in_flight", in_flight)
                .with("page_faults", faults),
        );
    }
    for (&n, t) in sizes.iter().zip(trips) {
        let seconds = median(t);
        out.push(
            summarize(
                "advice-round-trip",
                "one thread, no wake-ups",
                n as u64,
                vec![seconds],
            )
            .with("questions_per_request", n)
            .with("us_per_request", seconds * 1e6)
            .with("ns_per_question", seconds * 1e9 / n as f64),
        );
    }
    Ok(out)
}

/// The exploration rules the kernels step, side by side in the fastest kernel in one run
/// (repetitions interleaved): `aff` 1000 runs × 1000 episodes, ε-greedy (ε = 0.1), softmax
/// (τ = 0.1) and VDBE (σ = 1, ε₀ = 1) with their default parameters, one thread.
pub fn explorations(repetitions: usize) -> anyhow::Result<Vec<Measurement>> {
    use crate::engine::explore::ExplorationKind;
    let kernel = Kernel::detect();
    let runs = 1000;
    let mut points = Vec::new();
    for kind in [
        ExplorationKind::EGreedy,
        ExplorationKind::Softmax,
        ExplorationKind::Vdbe,
        ExplorationKind::VdbeSoftmax,
    ] {
        let spec = ExperimentSpec {
            method: Method::Aff,
            episodes: 1000,
            exploration: Some(kind),
            ..ExperimentSpec::default()
        };
        let exp = spec.build(Affordances::oracle(), None)?;
        anyhow::ensure!(
            exp.batch_supported(),
            "{}: not stepped by the kernels",
            kind.name()
        );
        points.push((kind, exp));
    }
    let mut times = vec![Vec::new(); points.len()];
    let mut steps = vec![0; points.len()];
    for _ in 0..repetitions.max(1) {
        for (i, (_, exp)) in points.iter().enumerate() {
            let (s, t) = run_once(exp, runs, Implementation::Batch(kernel), batch_default());
            steps[i] = s;
            times[i].push(t);
        }
    }
    let mut out = Vec::new();
    for (((kind, exp), t), s) in points.iter().zip(times).zip(steps) {
        let mut m = summarize("explorations", kind.name(), s, t);
        m.threads = Some(1);
        out.push(
            m.with("kernel", kernel.name())
                .with("runs", runs)
                .with("episodes", exp.episodes),
        );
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

#[cfg(test)]
mod tests {
    /// Server and desktop x86-64 cores run below 7 GHz, and an interruption only makes the
    /// chain slower: a clock above that means the core did not execute the chain one addition
    /// per cycle (as with additions of an immediate on Golden Cove-class cores).
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn clock_is_a_clock() {
        let ghz = super::clock_ghz().expect("x86-64 has a clock");
        assert!(ghz > 0.0 && ghz < 7.0, "{ghz} GHz");
    }
}
