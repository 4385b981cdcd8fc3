//! The sweep coordinator: plans the sweep, resumes from its journal, serves jobs to worker
//! processes over iceoryx2, journals and aggregates their results, replaces workers that die,
//! and writes the outputs. It sleeps on a WaitSet between events, so the cores stay with the
//! workers.

use super::journal::Journal;
use super::plan::{self, SweepPlan};
use super::{JobKey, job_spec, remaining_jobs, worker};
use crate::advisor::{Publication, TrainerPublisher};
use crate::engine::external::AdviceTraffic;
use crate::error::{Interrupted, input_error};
use crate::inputs::{self, AffordanceChoice, ResolvedAffordances, ResolvedTrainer, TrainerChoice};
use crate::ipc::{self, EVENT_RESPONSE, Entered, Ipc, MAX_WORKERS, Scope};
use crate::output::{self, Intent, OutputDir, write_csv};
use crate::params::Reading;
use crate::progress::Progress;
use crate::results::{self, EpisodeTally, Tallies};
use anyhow::{Context, anyhow, bail};
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use irlab_schemas::files::JournalEntry;
use irlab_schemas::ipc::{
    ASSIGN_JOB, ASSIGN_STOP, Assignment, EpisodeSums, REPORT_DONE, REPORT_FAILED, REPORT_READY,
    WorkerReport,
};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Files a sweep writes into its output directory.
pub use crate::output::names::{EPISODES, JOURNAL, MANIFEST, POINTS, RESOLVED};

/// How often the coordinator wakes without an event to check on its workers.
const TICK: Duration = Duration::from_millis(100);
/// How often the journal is flushed to disk while jobs complete (see `Journal::sync_every`).
const SYNC_EVERY: Duration = Duration::from_millis(200);
/// How long a worker this coordinator starts looks for it before giving up.
const WORKER_FINDS_COORDINATOR: Duration = Duration::from_secs(30);
/// How long finished or interrupted workers get to exit before they are killed.
const GRACE: Duration = Duration::from_secs(5);

/// What `irlab sweep` was asked to do.
#[derive(Debug, Clone)]
pub struct SweepOptions {
    pub file: PathBuf,
    pub out: PathBuf,
    /// Worker processes to start.
    pub workers: usize,
    pub resume: bool,
    pub force: bool,
    /// Runs per job (overrides the sweep file's `job_runs`).
    pub job_runs: Option<u64>,
    /// Environments per worker batch.
    pub batch: usize,
    /// The program to start workers with (default: this executable, as `irlab worker`).
    pub worker_exe: Option<WorkerCommand>,
    /// With external advisors: wait for one to attach instead of refusing to start.
    pub wait_for_advisor: bool,
    /// A worker with a job out whose CPU time does not move for this long is presumed hung:
    /// it is stopped (if this coordinator started it) and its jobs go back to the queue. Not for
    /// sweeps with external advisors, whose workers wait for them.
    pub stall_timeout: Duration,
}

/// A program that works for a sweep when run as `PROGRAM ARGS… worker --attach DIR`: an
/// interpreter with the arguments that make it an irlab front end (`python -m irlab._worker`).
#[derive(Debug, Clone)]
pub struct WorkerCommand {
    pub program: PathBuf,
    pub args: Vec<std::ffi::OsString>,
}

/// The default of `SweepOptions::stall_timeout`.
pub const STALL_TIMEOUT: Duration = Duration::from_secs(60);

/// What a finished sweep did.
#[derive(Debug, Clone, Serialize)]
pub struct SweepSummary {
    pub points: usize,
    pub runs: u64,
    pub jobs: usize,
    pub jobs_from_journal: usize,
    pub env_steps: u64,
    /// Env-steps of the jobs run now (the rest came from the journal).
    pub env_steps_now: u64,
    pub engine_seconds: f64,
    pub wall_seconds: f64,
    /// Wall time from the start of serving to the last result.
    pub serving_seconds: f64,
    /// CPU time of the coordinator in that time, and in all.
    pub serving_cpu_seconds: f64,
    pub coordinator_cpu_seconds: f64,
    pub workers_started: usize,
    pub workers_replaced: usize,
}

/// The manifest of a sweep (`manifest.toml`).
#[derive(Debug, Serialize)]
struct Manifest<'a> {
    name: &'a str,
    plan_hash: String,
    seed: u64,
    runs_per_point: u64,
    job_runs: u64,
    batch: usize,
    workers: usize,
    rerun: String,
    summary: &'a SweepSummary,
    workers_seen: Vec<WorkerRecord>,
    trainers: Vec<irlab_schemas::manifest::Provenance>,
    affordances: Vec<irlab_schemas::manifest::Provenance>,
    #[serde(skip_serializing_if = "Option::is_none")]
    advice: Option<irlab_schemas::manifest::AdviceSummary>,
    versions: irlab_schemas::manifest::Versions,
}

/// What one worker process did for the sweep (this coordinator's part of it).
#[derive(Debug, Clone, Default, Serialize)]
pub struct WorkerRecord {
    pub pid: u64,
    /// Started by the coordinator (else attached by hand).
    pub spawned: bool,
    pub jobs: u64,
    pub env_steps: u64,
}

/// The default job size: about four jobs per worker, so that all stay busy to the end, and
/// otherwise as big as a point. Every job ends with lanes idle while its last runs finish, so
/// small jobs cost throughput (25-run jobs make a 125-point sweep 20 % slower than whole
/// points); the cap bounds what a crash has to redo.
pub fn default_job_runs(runs: u64, points: usize, workers: usize) -> u64 {
    let jobs_wanted = (4 * workers as u64).div_ceil(points.max(1) as u64).max(1);
    runs.div_ceil(jobs_wanted).clamp(1, MAX_DEFAULT_JOB_RUNS)
}

const MAX_DEFAULT_JOB_RUNS: u64 = 1000;

/// What `--resume` or a full directory is told to do instead.
const NOT_EMPTY_HINT: &str =
    "use --resume to finish the sweep in it, --force to start over, or another --out";

/// Runs a sweep to completion.
///
/// Check, then act: everything that can refuse — the plan, the options and their bounds, the
/// output directory and its lock, the inputs, the journal to resume, an external advisor —
/// runs before anything is written or removed, so a refused sweep leaves the directory as it
/// found it.
pub fn run(opts: &SweepOptions) -> anyhow::Result<SweepSummary> {
    let start = Instant::now();
    let cpu_start = super::cpu_seconds().0;
    let plan = plan::load(&opts.file).map_err(input_error)?;
    if opts.workers == 0 || opts.workers > MAX_WORKERS {
        return Err(input_error(format!(
            "--workers {}: must be between 1 and {MAX_WORKERS}",
            opts.workers
        )));
    }
    if opts.batch == 0 {
        return Err(input_error("--batch 0: must be at least 1"));
    }
    if opts.resume && opts.force {
        return Err(input_error(
            "--resume and --force contradict each other; pick one",
        ));
    }
    let job_runs = opts
        .job_runs
        .or(plan.job_runs)
        .unwrap_or_else(|| default_job_runs(plan.runs, plan.points.len(), opts.workers));
    if job_runs == 0 {
        return Err(input_error("--job-runs 0: must be at least 1"));
    }
    crate::limits::check_sweep(&crate::limits::SweepSize {
        runs: plan.runs,
        points: (plan.points.iter())
            .map(|p| (p.spec.episodes, p.spec.max_steps))
            .collect(),
        job_runs,
        workers: opts.workers,
        batch: opts.batch,
    })
    .map_err(|e| input_error(e.in_sweep(&opts.file)))?;

    let intent = match (opts.resume, opts.force) {
        (true, _) => Intent::Resume,
        (_, true) => Intent::Force,
        _ => Intent::New,
    };
    let mut out = OutputDir::check(&opts.out, intent, NOT_EMPTY_HINT).map_err(input_error)?;
    let journal_path = opts.out.join(JOURNAL);
    if opts.resume && !journal_path.exists() {
        return Err(input_error(format!(
            "--resume: {} holds no sweep journal ({JOURNAL}) to resume",
            opts.out.display()
        )));
    }
    // Tidied on every way out; made before the nodes so that it outlives them.
    let scope = Scope::enter(&opts.out)?;
    if scope.live_node_id(ipc::COORDINATOR_NODE).is_some() {
        // The directory's lock is ours, so this is another directory with the same scope.
        return Err(input_error(format!(
            "another sweep's coordinator uses the shared-memory scope {} of {}; use another --out",
            scope.id,
            opts.out.display()
        )));
    }

    let affordances = resolve_affordances(&plan)?;
    let trainers = resolve_trainers(&plan, &affordances)?;
    let plan_hash = plan.hash(&inputs_of(&affordances, &trainers));
    let mut results = Results::new(&plan);
    let intact = if opts.resume {
        let longest = plan.points.iter().map(|p| p.spec.episodes).max();
        let max_body = super::journal::max_body(longest.unwrap_or(0));
        Some(
            Journal::read(&journal_path, plan_hash, max_body, |entry| {
                results.add(&entry)
            })
            .map_err(input_error)?,
        )
    } else {
        None
    };
    let external = plan.points.iter().any(uses_external_advisors);
    if external {
        crate::advice::require_advisor(&scope, opts.wait_for_advisor)?;
    }
    say_if_long(&plan, &affordances, &trainers, &results, opts.workers);
    if ipc::stop_requested() {
        return Err(anyhow::Error::new(Interrupted(
            "sweep interrupted before it started; nothing was written".into(),
        )));
    }

    out.claim("irlab sweep").map_err(input_error)?;
    let journal = match &intact {
        Some(intact) => Journal::resume(&journal_path, intact).map_err(input_error)?,
        None => Journal::create(&journal_path, plan_hash).map_err(input_error)?,
    };
    output::write_atomic(&opts.out.join(RESOLVED), plan.resolved_toml().as_bytes())
        .with_context(|| format!("writing {}", opts.out.join(RESOLVED).display()))?;
    write_points(&opts.out.join(POINTS), &plan)?;

    let jobs_from_journal = intact.map_or(0, |i| i.records);
    let steps_from_journal = results.steps_done;
    let mut queue = VecDeque::new();
    for point in &plan.points {
        queue.extend(remaining_jobs(
            point.id,
            plan.runs,
            &results.done[point.id as usize],
            job_runs,
        ));
    }
    let jobs_to_run = queue.len();
    let mut started = 0;
    let mut replaced = 0;
    let mut workers_seen = Vec::new();
    let mut traffic = AdviceTraffic::default();
    let mut serving = (0.0, 0.0);
    if !queue.is_empty() {
        let mut server = Coordinator::start(
            ServerSetup {
                opts,
                plan: &plan,
                plan_hash,
                trainers: &trainers,
                affordances: &affordances,
                queue,
                results,
                journal,
                total_runs: plan.runs * plan.points.len() as u64,
            },
            scope,
        )?;
        let (serve_start, serve_cpu_start) = (Instant::now(), super::cpu_seconds().0);
        let outcome = server.serve();
        serving = (
            serve_start.elapsed().as_secs_f64(),
            super::cpu_seconds().0 - serve_cpu_start,
        );
        tracing::debug!("serving ended");
        started = server.workers_started;
        replaced = server.workers_replaced;
        workers_seen = server.worker_records();
        traffic = server.traffic.clone();
        results = server.finish(outcome)?;
        tracing::debug!("workers stopped");
    }

    // Every point's every episode in one tally, for the summary and the manifest.
    let mut total = EpisodeTally::default();
    for point in &plan.points {
        for tally in &results.tallies[point.id as usize].episodes {
            total.merge(tally);
        }
    }
    let all = Tallies {
        episodes: vec![total],
    };
    let points: Vec<results::PointTallies> = plan
        .points
        .iter()
        .map(|point| {
            (
                point.id,
                &results.tallies[point.id as usize],
                point
                    .spec
                    .threshold_steps
                    .unwrap_or(crate::params::defaults::THRESHOLD_STEPS),
            )
        })
        .collect();
    results::write_sweep(&opts.out, &points)?;

    let env_steps: u64 = all.episodes.iter().map(|t| t.steps).sum();
    let summary = SweepSummary {
        points: plan.points.len(),
        runs: plan.runs * plan.points.len() as u64,
        jobs: jobs_to_run + jobs_from_journal,
        jobs_from_journal,
        env_steps,
        env_steps_now: env_steps - steps_from_journal,
        engine_seconds: results.engine_seconds,
        wall_seconds: start.elapsed().as_secs_f64(),
        serving_seconds: serving.0,
        serving_cpu_seconds: serving.1,
        coordinator_cpu_seconds: super::cpu_seconds().0 - cpu_start,
        workers_started: started,
        workers_replaced: replaced,
    };
    let manifest = Manifest {
        name: &plan.name,
        plan_hash: format!("{plan_hash:016x}"),
        seed: plan.seed,
        runs_per_point: plan.runs,
        job_runs,
        batch: opts.batch,
        workers: opts.workers,
        rerun: format!(
            "irlab sweep {} --out {} --workers {}",
            opts.file.display(),
            opts.out.display(),
            opts.workers
        ),
        summary: &summary,
        workers_seen,
        trainers: trainers.values().map(|t| t.provenance.clone()).collect(),
        affordances: affordances.values().map(|a| a.provenance.clone()).collect(),
        advice: plan.points.iter().any(|p| p.advisor.is_some()).then(|| {
            crate::results::advice_summary(
                &all,
                external.then_some(&traffic),
                plan.points.iter().find_map(|p| match p.advisor {
                    Some(plan::Advisor::External { timeout_ms }) => Some(timeout_ms),
                    _ => None,
                }),
            )
        }),
        versions: irlab_schemas::manifest::Versions {
            irlab: env!("CARGO_PKG_VERSION").into(),
            trainer_format: irlab_schemas::files::TRAINER_VERSION,
        },
    };
    crate::output::write_toml(&opts.out.join(MANIFEST), &manifest)?;
    tracing::debug!("outputs written");
    Ok(summary)
}

fn uses_external_advisors(point: &plan::Point) -> bool {
    matches!(point.advisor, Some(plan::Advisor::External { .. }))
}

/// The resolved inputs as text for the plan hash: every affordance model's and trainer's
/// checksum, so that a journal of other inputs (a retrained trainer file) is not resumed.
fn inputs_of(
    affordances: &BTreeMap<AffordanceChoice, ResolvedAffordances>,
    trainers: &BTreeMap<TrainerKey, ResolvedTrainer>,
) -> String {
    let mut text = String::new();
    for (choice, a) in affordances {
        let checksum = a.provenance.checksum.as_deref().unwrap_or("none");
        text.push_str(&format!("affordances {} {checksum}\n", choice.describe()));
    }
    for ((choice, own, reading), t) in trainers {
        let source = match choice {
            TrainerChoice::Default => "default".to_string(),
            TrainerChoice::File(p) => p.display().to_string(),
        };
        let own = own.as_ref().map_or(String::new(), |a| a.describe());
        let reading = reading.map_or("", |r| r.name());
        text.push_str(&format!(
            "trainer {source} {own} {reading} {:08x}\n",
            t.trainer.checksum()
        ));
    }
    text
}

/// Says how long the sweep will take, before it starts, when that is long.
fn say_if_long(
    plan: &SweepPlan,
    affordances: &BTreeMap<AffordanceChoice, ResolvedAffordances>,
    trainers: &BTreeMap<TrainerKey, ResolvedTrainer>,
    results: &Results,
    workers: usize,
) {
    let oracle = ResolvedAffordances::oracle();
    let mut experiments = Vec::new();
    for point in &plan.points {
        let masks = point_affordances(point, affordances, &oracle).affordances;
        let q = trainer_key(point).map(|k| trainers[&k].trainer.q());
        let Ok(exp) = point.spec.build(masks, q) else {
            return;
        };
        let left = plan.runs
            - results.done[point.id as usize]
                .iter()
                .map(|r| r.end - r.start)
                .sum::<u64>();
        experiments.push((exp, left));
    }
    let refs: Vec<(&crate::engine::Experiment, u64)> =
        experiments.iter().map(|(e, r)| (e, *r)).collect();
    if let Some(estimate) = crate::estimate::of(&refs, workers).filter(|e| e.is_long()) {
        eprintln!("sweep {}: a long sweep: {}", plan.name, estimate.describe());
    }
}

/// The affordances of every point, each distinct choice resolved once (`rl` points use none).
fn resolve_affordances(
    plan: &SweepPlan,
) -> anyhow::Result<BTreeMap<AffordanceChoice, ResolvedAffordances>> {
    let mut resolved = BTreeMap::new();
    for point in &plan.points {
        let Some(choice) = &point.affordances else {
            continue;
        };
        if let std::collections::btree_map::Entry::Vacant(slot) = resolved.entry(choice.clone()) {
            let affordances = inputs::resolve_affordances(choice)
                .map_err(|e| input_error(format!("point {}: {e}", point.id)))?;
            slot.insert(affordances);
        }
    }
    Ok(resolved)
}

/// The affordances point `point` chooses from.
fn point_affordances<'a>(
    point: &plan::Point,
    resolved: &'a BTreeMap<AffordanceChoice, ResolvedAffordances>,
    oracle: &'a ResolvedAffordances,
) -> &'a ResolvedAffordances {
    point.affordances.as_ref().map_or(oracle, |c| &resolved[c])
}

/// A trainer as the plan names it: the default one is trained with the point's affordances
/// under the point's reading.
type TrainerKey = (TrainerChoice, Option<AffordanceChoice>, Option<Reading>);

fn trainer_key(point: &plan::Point) -> Option<TrainerKey> {
    let choice = point.trainer.clone()?;
    let (affordances, reading) = match choice {
        TrainerChoice::Default => (point.affordances.clone(), Some(point.spec.reading)),
        TrainerChoice::File(_) => (None, None),
    };
    Some((choice, affordances, reading))
}

fn resolve_trainers(
    plan: &SweepPlan,
    affordances: &BTreeMap<AffordanceChoice, ResolvedAffordances>,
) -> anyhow::Result<BTreeMap<TrainerKey, ResolvedTrainer>> {
    let oracle = ResolvedAffordances::oracle();
    let mut trainers = BTreeMap::new();
    for point in &plan.points {
        let Some(key) = trainer_key(point) else {
            continue;
        };
        if let std::collections::btree_map::Entry::Vacant(slot) = trainers.entry(key) {
            let own = point_affordances(point, affordances, &oracle);
            let trainer =
                inputs::resolve_trainer(point.trainer.as_ref().unwrap(), own, point.spec.reading)
                    .map_err(|e| input_error(format!("point {}: {e}", point.id)))?;
            slot.insert(trainer);
        }
    }
    Ok(trainers)
}

fn write_points(path: &Path, plan: &SweepPlan) -> anyhow::Result<()> {
    let Some(first) = plan.points.first() else {
        return Ok(());
    };
    let mut header = vec!["point"];
    header.extend(first.columns().iter().map(|(k, _)| *k));
    write_csv(path, &header, &plan.points, |cells, p| {
        cells.int(p.id);
        for (_, v) in p.columns() {
            cells.text(&v);
        }
    })?;
    Ok(())
}

/// Aggregated results so far.
struct Results {
    tallies: Vec<Tallies>,
    done: Vec<Vec<Range<u64>>>,
    done_keys: HashSet<JobKey>,
    engine_seconds: f64,
    runs_done: u64,
    steps_done: u64,
    /// Runs of every point.
    runs: u64,
    episodes: Vec<u32>,
    max_steps: Vec<u32>,
}

impl Results {
    fn new(plan: &SweepPlan) -> Results {
        Results {
            tallies: plan
                .points
                .iter()
                .map(|p| Tallies::new(p.spec.episodes))
                .collect(),
            done: vec![Vec::new(); plan.points.len()],
            done_keys: HashSet::new(),
            engine_seconds: 0.0,
            runs_done: 0,
            steps_done: 0,
            runs: plan.runs,
            episodes: plan.points.iter().map(|p| p.spec.episodes).collect(),
            max_steps: plan.points.iter().map(|p| p.spec.max_steps).collect(),
        }
    }

    /// Adds a completed job (from the journal or from a worker) after checking it against
    /// the plan: the point exists, the runs are the plan's and none recorded yet, every episode
    /// is there and its sums are what that many runs can give. The error says what is wrong.
    fn add(&mut self, entry: &JournalEntry) -> Result<(), String> {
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
        if entry.episodes.len() != self.episodes[point] as usize {
            return Err(format!(
                "results for {key} have {} episodes; the point has {}",
                entry.episodes.len(),
                self.episodes[point]
            ));
        }
        let runs = entry.run_end - entry.run_start;
        let tallies = Tallies {
            episodes: entry.episodes.iter().map(EpisodeTally::from_sums).collect(),
        };
        for (e, tally) in tallies.episodes.iter().enumerate() {
            tally
                .check(runs, self.max_steps[point])
                .map_err(|why| format!("results for {key}, episode {}: {why}", e + 1))?;
        }
        let steps: u64 = tallies.episodes.iter().map(|t| t.steps).sum();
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
        self.tallies[point].merge(&tallies);
        self.done[point].push(key.runs.clone());
        self.runs_done += runs;
        self.steps_done += entry.env_steps;
        self.engine_seconds += entry.engine_seconds;
        self.done_keys.insert(key);
        Ok(())
    }
}

struct ServerSetup<'a> {
    opts: &'a SweepOptions,
    plan: &'a SweepPlan,
    plan_hash: u64,
    trainers: &'a BTreeMap<TrainerKey, ResolvedTrainer>,
    affordances: &'a BTreeMap<AffordanceChoice, ResolvedAffordances>,
    queue: VecDeque<JobKey>,
    results: Results,
    journal: Journal,
    total_runs: u64,
}

type Request = ActiveRequest<Ipc, [EpisodeSums], WorkerReport, Assignment, ()>;

/// A worker process this coordinator started. Dropping it stops the process, so that no early
/// return or panic of the coordinator leaves workers behind.
struct Spawned {
    child: Child,
    pid: u32,
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            terminate(self.pid);
            let deadline = Instant::now() + GRACE;
            while matches!(self.child.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(1));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Asks a worker to stop: it abandons its job and leaves shared memory tidy.
fn terminate(pid: u32) {
    // SAFETY: plain signal delivery to a child we started.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGTERM);
    }
}

/// Why serving stopped.
enum Ending {
    Complete,
    Interrupted,
    Failed(anyhow::Error),
}

type JobServer = iceoryx2::port::server::Server<Ipc, [EpisodeSums], WorkerReport, Assignment, ()>;

/// The serving coordinator: its shared-memory ports, the jobs out, and the workers it started.
struct Coordinator<'a> {
    setup: ServerSetup<'a>,
    node: Node<Ipc>,
    server: JobServer,
    wake_workers: Notifier<Ipc>,
    /// Taken by `serve` for its WaitSet; put back afterwards.
    wake_me: Option<iceoryx2::port::listener::Listener<Ipc>>,
    publishers: Vec<TrainerPublisher>,
    /// Trainer tables a standalone advisor publishes: published here once it is gone.
    published_elsewhere: Vec<&'a crate::trainer::Trainer>,
    trainer_of_point: Vec<u32>,
    masks_of_point: Vec<crate::affordances::Affordances>,
    in_flight: HashMap<JobKey, u64>,
    /// Per worker with jobs out: its CPU ticks when last seen, and since when they have not
    /// moved.
    cpu_seen: HashMap<u64, (u64, Instant)>,
    /// Whether a hung worker can be told from one that waits for an external advisor.
    detect_stalls: bool,
    held: Vec<(u64, Request)>,
    children: Vec<Spawned>,
    workers_started: usize,
    workers_replaced: usize,
    /// Jobs and env-steps per worker process, by pid.
    work_done: BTreeMap<u64, WorkerRecord>,
    /// External advice of the jobs this coordinator recorded.
    traffic: AdviceTraffic,
    progress: Progress,
    /// Env-steps recorded before serving began (from the journal), for the rate.
    steps_before: u64,
    /// Last, so that it is tidied after every port and the node are gone.
    scope: Entered,
}

impl<'a> Coordinator<'a> {
    fn start(setup: ServerSetup<'a>, scope: Entered) -> anyhow::Result<Coordinator<'a>> {
        let detect_stalls = !setup.plan.points.iter().any(uses_external_advisors);
        let cleaned = scope.clean_dead_nodes();
        if !cleaned.is_empty() {
            tracing::info!(nodes = ?cleaned, "removed what crashed processes of this sweep left in shared memory");
        }
        let node = scope.node(ipc::COORDINATOR_NODE)?;
        let work = ipc::work_service(&node)?;
        if work.dynamic_config().number_of_servers() > 0 {
            return Err(input_error(format!(
                "another coordinator serves the sweep in {}",
                setup.opts.out.display()
            )));
        }
        let server: JobServer = work
            .server_builder()
            .create()
            .map_err(|e| anyhow!("cannot serve jobs: {e:?}"))?;
        let wake_workers = ipc::notifier(&ipc::wake_service(&node, "worker")?, EVENT_RESPONSE)?;
        let wake_me = ipc::listener(&ipc::wake_service(&node, "coordinator")?)?;

        let mut publishers = Vec::new();
        let mut published_elsewhere = Vec::new();
        for trainer in setup.trainers.values() {
            match TrainerPublisher::publish(&node, &trainer.trainer)? {
                Publication::Own(p) => publishers.push(p),
                Publication::Elsewhere => {
                    tracing::info!(
                        checksum = format!("{:08x}", trainer.trainer.checksum()),
                        "the trainer table is published by an advisor process"
                    );
                    published_elsewhere.push(&trainer.trainer);
                }
            }
        }
        let oracle = ResolvedAffordances::oracle();
        let trainer_of_point = setup
            .plan
            .points
            .iter()
            .map(|p| trainer_key(p).map_or(0, |k| setup.trainers[&k].trainer.checksum()))
            .collect();
        let masks_of_point = setup
            .plan
            .points
            .iter()
            .map(|p| point_affordances(p, setup.affordances, &oracle).affordances)
            .collect();
        let progress = Progress::new(setup.total_runs, setup.results.runs_done, "runs");
        let steps_before = setup.results.steps_done;
        let mut server = Coordinator {
            setup,
            scope,
            node,
            published_elsewhere,
            steps_before,
            server,
            wake_workers,
            wake_me: Some(wake_me),
            publishers,
            trainer_of_point,
            masks_of_point,
            in_flight: HashMap::new(),
            cpu_seen: HashMap::new(),
            detect_stalls,
            held: Vec::new(),
            children: Vec::new(),
            workers_started: 0,
            workers_replaced: 0,
            work_done: BTreeMap::new(),
            traffic: AdviceTraffic::default(),
            progress,
        };
        let wanted = server.setup.opts.workers.min(server.setup.queue.len());
        for _ in 0..wanted {
            server.spawn()?;
        }
        Ok(server)
    }

    fn spawn(&mut self) -> anyhow::Result<()> {
        let (exe, args) = match &self.setup.opts.worker_exe {
            Some(w) => (w.program.clone(), w.args.as_slice()),
            None => (
                std::env::current_exe().context("finding the irlab executable")?,
                &[][..],
            ),
        };
        let child = Command::new(&exe)
            .args(args)
            .arg("worker")
            .arg("--attach")
            .arg(&self.scope.dir)
            // Serving has begun; a worker that finds no coordinator soon finds none ever.
            .arg("--timeout")
            .arg(WORKER_FINDS_COORDINATOR.as_secs().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting a worker ({})", exe.display()))?;
        tracing::debug!(pid = child.id(), "worker started");
        self.work_done.insert(
            child.id() as u64,
            WorkerRecord {
                pid: child.id() as u64,
                spawned: true,
                ..WorkerRecord::default()
            },
        );
        self.children.push(Spawned {
            pid: child.id(),
            child,
        });
        self.workers_started += 1;
        Ok(())
    }

    /// Serves until every job is done, a signal arrives or something fails.
    fn serve(&mut self) -> Ending {
        let wake_me = self.wake_me.take().expect("served once");
        let ending = match self.serve_with(&wake_me) {
            Ok(ending) => ending,
            Err(e) => Ending::Failed(e),
        };
        self.wake_me = Some(wake_me);
        ending
    }

    fn serve_with(
        &mut self,
        wake_me: &iceoryx2::port::listener::Listener<Ipc>,
    ) -> anyhow::Result<Ending> {
        let waitset = WaitSetBuilder::new()
            .create::<Ipc>()
            .map_err(|e| anyhow!("waitset: {e:?}"))?;
        let _wake = waitset
            .attach_notification(wake_me)
            .map_err(|e| anyhow!("waitset: {e:?}"))?;
        let tick = waitset
            .attach_interval(TICK)
            .map_err(|e| anyhow!("waitset: {e:?}"))?;
        loop {
            if ipc::stop_requested() {
                return Ok(Ending::Interrupted);
            }
            let mut ticked = false;
            let result = waitset
                .wait_and_process_once(|id| {
                    ticked |= id.has_event_from(&tick);
                    CallbackProgression::Continue
                })
                .map_err(|e| anyhow!("waitset: {e:?}"))?;
            if matches!(
                result,
                WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
            ) {
                ipc::request_stop();
                return Ok(Ending::Interrupted);
            }
            let _ = wake_me.try_wait(|_| {});
            // A worker that subscribed to a trainer table wakes us: deliver it at once.
            for p in &self.publishers {
                p.update_connections();
            }
            self.serve_requests()?;
            if self.setup.queue.is_empty() && self.in_flight.is_empty() {
                return Ok(Ending::Complete);
            }
            // Requests are answered at once; looking after workers (listing nodes, reaping
            // processes) waits for the tick so that it never delays an answer.
            if ticked {
                self.setup
                    .journal
                    .sync_every(SYNC_EVERY)
                    .context("syncing the journal")?;
                self.check_workers()?;
                self.publish_abandoned_trainers()?;
                self.progress.show(
                    self.setup.results.runs_done,
                    self.setup.results.steps_done - self.steps_before,
                    &format!(", {} jobs running", self.in_flight.len()),
                );
            }
        }
    }

    fn serve_requests(&mut self) -> anyhow::Result<()> {
        while let Some(request) = self
            .server
            .receive()
            .map_err(|e| anyhow!("cannot receive a request: {e:?}"))?
        {
            let report = *request.user_header();
            match report.kind {
                REPORT_READY | REPORT_DONE => {}
                REPORT_FAILED => bail!(
                    "worker {} could not run point {} runs {}..{}: {}",
                    report.worker,
                    report.point,
                    report.run_start,
                    report.run_end,
                    report.message()
                ),
                other => bail!(
                    "worker {} sent an unknown report kind {other}",
                    report.worker
                ),
            }
            // Answer first, so the worker has its next job while the results are recorded.
            let answer = self.next_assignment(report.worker);
            if let Some(answer) = answer {
                respond(&request, answer)?;
                let _ = self.wake_workers.notify();
            }
            if report.kind == REPORT_DONE {
                self.complete(&report, request.payload())?;
            }
            if answer.is_none() {
                self.held.push((report.worker, request));
            }
        }
        // Requests held for work that might come back: answer them if it did.
        while !self.setup.queue.is_empty() && !self.held.is_empty() {
            let (worker, request) = self.held.remove(0);
            if let Some(answer) = self.next_assignment(worker) {
                respond(&request, answer)?;
                let _ = self.wake_workers.notify();
            }
        }
        self.held.retain(|(_, r)| r.is_connected());
        // After the answers, so that the disk never keeps a worker waiting.
        self.setup
            .journal
            .sync_every(SYNC_EVERY)
            .context("syncing the journal")
    }

    /// Records a completed job (in the journal, not yet synced), or ignores results it has or
    /// did not ask for.
    fn complete(&mut self, report: &WorkerReport, sums: &[EpisodeSums]) -> anyhow::Result<()> {
        let key = JobKey {
            point: report.point,
            runs: report.run_start..report.run_end,
        };
        if report.plan_hash != self.setup.plan_hash {
            tracing::warn!(
                worker = report.worker,
                "ignoring results of another sweep plan"
            );
            return Ok(());
        }
        if self.setup.results.done_keys.contains(&key) {
            tracing::debug!(%key, "ignoring results of a job already recorded");
            self.in_flight.remove(&key);
            return Ok(());
        }
        if self.in_flight.remove(&key).is_none() {
            // Results from a worker of an earlier coordinator of this sweep: welcome if they are
            // exactly a job still waiting in the queue.
            let Some(pos) = self.setup.queue.iter().position(|k| *k == key) else {
                tracing::warn!(%key, "ignoring results that match no open job");
                return Ok(());
            };
            self.setup.queue.remove(pos);
        }
        let entry = JournalEntry {
            point: report.point,
            run_start: report.run_start,
            run_end: report.run_end,
            env_steps: report.env_steps,
            engine_seconds: report.engine_seconds,
            episodes: sums.to_vec(),
        };
        self.setup
            .results
            .add(&entry)
            .map_err(|why| anyhow!("worker {}: {why}", report.worker))?;
        self.setup
            .journal
            .write(&entry)
            .context("journaling a completed job")?;
        let record = self
            .work_done
            .entry(report.worker)
            .or_insert_with(|| WorkerRecord {
                pid: report.worker,
                ..WorkerRecord::default()
            });
        record.jobs += 1;
        record.env_steps += report.env_steps;
        for (bucket, &n) in self
            .traffic
            .latencies
            .buckets
            .iter_mut()
            .zip(&report.latency)
        {
            *bucket += n as u64;
        }
        self.traffic.late_or_duplicate += report.late_or_duplicate;
        Ok(())
    }

    fn worker_records(&self) -> Vec<WorkerRecord> {
        self.work_done.values().cloned().collect()
    }

    /// The answer for a worker asking for work: its next job, `None` while jobs are still out
    /// (one may come back; the request is held until then), or stop.
    fn next_assignment(&mut self, worker: u64) -> Option<Assignment> {
        if let Some(key) = self.setup.queue.pop_front() {
            let point = &self.setup.plan.points[key.point as usize];
            let job = job_spec(
                self.setup.plan_hash,
                &key,
                point,
                &self.masks_of_point[key.point as usize],
                self.trainer_of_point[key.point as usize],
                self.setup.opts.batch,
            );
            self.in_flight.insert(key, worker);
            Some(Assignment {
                kind: ASSIGN_JOB,
                _pad: 0,
                job,
            })
        } else if !self.in_flight.is_empty() {
            None
        } else {
            Some(stop_assignment())
        }
    }

    /// Workers with jobs out whose CPU time has not moved for `SweepOptions::stall_timeout`
    /// are hung (stopped, deadlocked): one of ours is killed (it is then reaped, its jobs queued
    /// again and a replacement started, as for any worker that dies); the jobs of one attached
    /// by hand go back to the queue, and whichever copy finishes first is recorded.
    fn stop_stalled(&mut self, children: &HashSet<u64>) {
        if !self.detect_stalls {
            return;
        }
        let busy: HashSet<u64> = self.in_flight.values().copied().collect();
        self.cpu_seen.retain(|w, _| busy.contains(w));
        let now = Instant::now();
        let mut hung: Vec<u64> = Vec::new();
        for &worker in &busy {
            let Some(ticks) = ipc::process_cpu_ticks(worker) else {
                continue;
            };
            let seen = self.cpu_seen.entry(worker).or_insert((ticks, now));
            if seen.0 != ticks {
                *seen = (ticks, now);
            } else if now - seen.1 > self.setup.opts.stall_timeout {
                hung.push(worker);
            }
        }
        hung.sort_unstable();
        for worker in hung {
            tracing::warn!(
                worker,
                seconds = self.setup.opts.stall_timeout.as_secs_f64(),
                "a worker with a job used no CPU for too long; it seems hung"
            );
            self.cpu_seen.remove(&worker);
            if children.contains(&worker) {
                // SAFETY: plain signal delivery to a child we started. SIGKILL, because a
                // stopped or hung process does not act on SIGTERM.
                unsafe {
                    libc::kill(worker as libc::pid_t, libc::SIGKILL);
                }
                continue;
            }
            self.requeue(worker);
        }
    }

    /// Puts the jobs out with `worker` back at the front of the queue, in plan order, so that
    /// they are the next ones handed out.
    fn requeue(&mut self, worker: u64) {
        let mut jobs: Vec<JobKey> = (self.in_flight.iter())
            .filter(|&(_, &w)| w == worker)
            .map(|(k, _)| k.clone())
            .collect();
        jobs.sort();
        for key in jobs.into_iter().rev() {
            self.in_flight.remove(&key);
            tracing::warn!(%key, worker, "job queued again");
            self.setup.queue.push_front(key);
        }
    }

    /// Publishes the trainer tables whose standalone advisor has gone (the coordinator holds
    /// every trainer of the plan), so that replacement workers still find them.
    fn publish_abandoned_trainers(&mut self) -> anyhow::Result<()> {
        let mut i = 0;
        while i < self.published_elsewhere.len() {
            let trainer = self.published_elsewhere[i];
            match TrainerPublisher::publish(&self.node, trainer)? {
                Publication::Own(p) => {
                    tracing::info!(
                        checksum = format!("{:08x}", trainer.checksum()),
                        "the advisor that published the trainer table is gone; the coordinator publishes it now"
                    );
                    self.publishers.push(p);
                    self.published_elsewhere.swap_remove(i);
                }
                Publication::Elsewhere => i += 1,
            }
        }
        Ok(())
    }

    /// Reaps exited workers and finds dead attached ones; their jobs go back to the queue, and
    /// replacements are started while work remains.
    fn check_workers(&mut self) -> anyhow::Result<()> {
        let mut lost = Vec::new();
        let mut i = 0;
        while i < self.children.len() {
            if let Some(status) = self.children[i].child.try_wait()? {
                let pid = self.children[i].pid;
                self.children.remove(i);
                let had_jobs = self.in_flight.values().any(|&w| w == pid as u64);
                if !status.success() || had_jobs {
                    tracing::warn!(pid, %status, "a worker stopped unexpectedly");
                    lost.push(pid as u64);
                }
                continue;
            }
            i += 1;
        }
        // Workers attached by hand are no children of ours: they are alive while their
        // iceoryx2 node is (a process id can be reused, or belong to an unreaped zombie).
        let children: HashSet<u64> = self.children.iter().map(|c| c.pid as u64).collect();
        self.scope.clean_dead_nodes();
        let alive = self.live_workers();
        let mut attached: Vec<u64> = self
            .in_flight
            .values()
            .copied()
            .filter(|w| !children.contains(w) && !alive.contains(w))
            .collect();
        attached.sort_unstable();
        attached.dedup();
        lost.extend(attached);
        self.stop_stalled(&children);
        for pid in lost {
            self.requeue(pid);
        }
        let work_left = !self.setup.queue.is_empty();
        let limit = 3 * self.setup.opts.workers;
        let wanted = self
            .setup
            .opts
            .workers
            .min(self.setup.queue.len() + self.in_flight.len());
        while work_left && self.children.len() < wanted {
            if self.workers_replaced >= limit {
                bail!(
                    "workers keep stopping unexpectedly ({} replaced); giving up",
                    self.workers_replaced
                );
            }
            self.workers_replaced += 1;
            self.spawn()?;
        }
        if work_left && self.children.is_empty() && self.attached_workers() == 0 {
            bail!("no worker is left to run the remaining jobs");
        }
        Ok(())
    }

    /// Process ids of the workers whose node is alive.
    fn live_workers(&self) -> HashSet<u64> {
        (self.scope.live_nodes().iter())
            .filter_map(|n| n.strip_prefix(worker::NODE_PREFIX)?.parse().ok())
            .collect()
    }

    fn attached_workers(&self) -> usize {
        let children: HashSet<u64> = self.children.iter().map(|c| c.pid as u64).collect();
        self.live_workers().difference(&children).count()
    }

    /// Stops the workers and returns the results (or the error that ended the sweep).
    fn finish(mut self, ending: Ending) -> anyhow::Result<Results> {
        self.progress.done();
        let stop = stop_assignment();
        for (_, request) in std::mem::take(&mut self.held) {
            let _ = respond(&request, stop);
        }
        let _ = self.wake_workers.notify();
        if !matches!(ending, Ending::Complete) {
            for child in &self.children {
                terminate(child.pid);
            }
        }
        // Answer whoever still asks, until every child has exited.
        let deadline = Instant::now() + GRACE;
        while !self.children.is_empty() && Instant::now() < deadline {
            if let Ok(Some(request)) = self.server.receive() {
                let report = *request.user_header();
                if report.kind == REPORT_DONE && matches!(ending, Ending::Complete) {
                    let _ = self.complete(&report, request.payload());
                }
                let _ = respond(&request, stop);
                let _ = self.wake_workers.notify();
            }
            self.children
                .retain_mut(|c| !matches!(c.child.try_wait(), Ok(Some(_))));
            // Not node.wait: after a termination request it no longer sleeps.
            std::thread::sleep(Duration::from_millis(1));
        }
        // Whoever is left is stopped by dropping it.
        self.children.clear();
        let synced = self.setup.journal.sync();
        let Coordinator {
            setup,
            scope,
            node,
            server,
            wake_workers,
            wake_me,
            publishers,
            ..
        } = self;
        // Close every port and the node before tidying the directories they lived in.
        drop((publishers, server, wake_workers, wake_me, node));
        drop(scope);
        let results = setup.results;
        synced.context("syncing the journal")?;
        match ending {
            Ending::Complete => Ok(results),
            Ending::Interrupted => Err(anyhow::Error::new(Interrupted(format!(
                "sweep interrupted; {} of {} runs are done and journaled, finish with --resume",
                results.runs_done, setup.total_runs
            )))),
            Ending::Failed(e) => Err(e.context(format!(
                "sweep failed; {} of {} runs are done and journaled",
                results.runs_done, setup.total_runs
            ))),
        }
    }
}

fn stop_assignment() -> Assignment {
    Assignment {
        kind: ASSIGN_STOP,
        _pad: 0,
        // SAFETY: a JobSpec is plain numbers and bytes, for which all zeros is a valid value.
        job: unsafe { std::mem::zeroed() },
    }
}

fn respond(request: &Request, assignment: Assignment) -> anyhow::Result<()> {
    request
        .loan_uninit()
        .map_err(|e| anyhow!("cannot loan a response: {e:?}"))?
        .write_payload(assignment)
        .send()
        .map_err(|e| anyhow!("cannot send a response: {e:?}"))?;
    Ok(())
}
