//! The sweep coordinator: checks everything a sweep (or one shard of it) can be refused for,
//! takes its output directory, resumes from its journal, serves its jobs to worker processes
//! (`serve`, `workers`) and writes its files (`files`; a shard writes only its manifest).
//!
//! Check, then act: the plan, the options and their bounds, the output directory and its lock,
//! the inputs, the journal to resume and an external advisor are all checked before anything is
//! written or removed, so a refused sweep leaves the directory as it found it.

use super::aggregate::Results;
use super::inputs::{self, Inputs};
use super::journal::Journal;
use super::plan::{self, SweepPlan};
use super::serve::{Coordinator, ServerSetup};
use super::shard::{self, Session, Shard, ShardManifest, check_sharded_root, pinned_for, share_of};
use super::{JobKey, files, split};
use crate::engine::external::AdviceTraffic;
use crate::error::{Interrupted, input_error};
use crate::ipc::{self, MAX_WORKERS, Scope};
use crate::output::{Intent, OutputDir};
use crate::results::SweepEpisodes;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Files a sweep writes into its output directory.
pub use crate::output::names::{EPISODES, EXECUTION, JOURNAL, MANIFEST, POINTS, RESOLVED};

/// What `irlab sweep` was asked to do.
#[derive(Debug, Clone)]
pub struct SweepOptions {
    pub file: PathBuf,
    pub out: PathBuf,
    /// Worker processes to start.
    pub workers: usize,
    pub resume: bool,
    pub force: bool,
    /// Runs per job (overrides the sweep file's `job_runs`; default: the cost-aware split).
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

/// What a finished sweep (or shard) did.
#[derive(Debug, Clone, Serialize, Deserialize)]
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

/// What one worker process did for the sweep (this coordinator's part of it).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct WorkerRecord {
    pub pid: u64,
    /// Started by the coordinator (else attached by hand).
    pub spawned: bool,
    pub jobs: u64,
    pub env_steps: u64,
}

/// `execution.toml` of a sweep run on one machine.
#[derive(Debug, Serialize)]
struct Execution<'a> {
    rerun: String,
    workers: usize,
    batch: usize,
    /// `fixed` (`job_runs` runs per job) or `cost` (the cost-aware split).
    job_split: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    job_runs: Option<u64>,
    summary: &'a SweepSummary,
    workers_seen: Vec<WorkerRecord>,
}

/// What `--resume` or a full directory is told to do instead.
const NOT_EMPTY_HINT: &str =
    "use --resume to finish the sweep in it, --force to start over, or another --out";

/// Runs a sweep to completion on this machine.
pub fn run(opts: &SweepOptions) -> anyhow::Result<SweepSummary> {
    run_with(opts, None)
}

/// Runs shard `shard` of the sweep in `opts.out` (see `sweep::shard`): resumes its journal if
/// it has one; with no inputs pinned in `opts.out` yet, pins them.
pub fn run_shard(opts: &SweepOptions, shard: Shard) -> anyhow::Result<SweepSummary> {
    run_with(opts, Some(shard))
}

fn check_options(opts: &SweepOptions) -> anyhow::Result<()> {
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
    if opts.job_runs == Some(0) {
        return Err(input_error("--job-runs 0: must be at least 1"));
    }
    Ok(())
}

fn uses_external_advisors(plan: &SweepPlan) -> bool {
    plan.points
        .iter()
        .any(|p| matches!(p.advisor, Some(plan::Advisor::External { .. })))
}

fn run_with(opts: &SweepOptions, shard: Option<Shard>) -> anyhow::Result<SweepSummary> {
    let start = Instant::now();
    let cpu_start = super::cpu_seconds().0;
    let (file_plan, text) = plan::load_with_text(&opts.file).map_err(input_error)?;
    check_options(opts)?;
    let job_runs = opts.job_runs.or(file_plan.job_runs);

    // Where this coordinator writes, and the plan it runs: a shard's is the one pinned.
    let (out_dir, pinned) = match shard {
        None => (opts.out.clone(), None),
        Some(s) => {
            check_sharded_root(&opts.out)?;
            let pinned = pinned_for(&opts.out, &opts.file, &text, s.count)?;
            (s.dir(&opts.out), pinned)
        }
    };
    let plan = pinned.as_ref().map_or(&file_plan, |p| &p.plan);
    if shard.is_some() && uses_external_advisors(plan) {
        return Err(input_error(format!(
            "--shard: {} has points with external advisors, which attach to one directory on one machine; run it with irlab sweep without --shard",
            opts.file.display()
        )));
    }
    let pieces = match shard {
        None => split::shares(plan, 1).swap_remove(0),
        Some(s) => share_of(plan, s.index, s.count)?,
    };
    crate::limits::check_sweep(&crate::limits::SweepSize {
        runs: plan.runs,
        points: (plan.points.iter())
            .map(|p| (p.spec.episodes, p.spec.max_steps))
            .collect(),
        // The default split's jobs are whole points (at most MAX_JOB_RUNS runs), but for the
        // few at the end.
        job_runs: job_runs.unwrap_or(split::MAX_JOB_RUNS.min(plan.runs)),
        workers: opts.workers,
        batch: opts.batch,
    })
    .map_err(|e| input_error(e.in_sweep(&opts.file)))?;

    let intent = match (shard, opts.resume, opts.force) {
        (_, _, true) => Intent::Force,
        // A shard run again (a requeued array task) carries on from its journal.
        (Some(_), _, _) | (None, true, _) => Intent::Resume,
        (None, false, false) => Intent::New,
    };
    let mut out = OutputDir::check(&out_dir, intent, NOT_EMPTY_HINT).map_err(input_error)?;
    let journal_path = out_dir.join(JOURNAL);
    if shard.is_none() && opts.resume && !journal_path.exists() {
        return Err(input_error(format!(
            "--resume: {} holds no sweep journal ({JOURNAL}) to resume",
            opts.out.display()
        )));
    }
    // Tidied on every way out; made before the nodes so that it outlives them.
    let scope = Scope::enter(&out_dir)?;
    if scope.live_node_id(ipc::COORDINATOR_NODE).is_some() {
        // The directory's lock is ours, so this is another directory with the same scope.
        return Err(input_error(format!(
            "another sweep's coordinator uses the shared-memory scope {} of {}; use another --out",
            scope.id,
            out_dir.display()
        )));
    }

    let resolved;
    let inputs: &Inputs = match &pinned {
        Some(p) => &p.inputs,
        None => {
            resolved = Inputs::resolve(plan)?;
            &resolved
        }
    };
    let plan_hash = plan.hash(&inputs.hash_text());
    let mut results = match shard {
        Some(_) => Results::for_share(plan, &pieces),
        None => Results::new(plan),
    };
    let resuming = intent == Intent::Resume && journal_path.exists();
    let intact = if resuming {
        let longest = plan.points.iter().map(|p| p.spec.episodes).max();
        let max_body = super::journal::max_body(longest.unwrap_or(0));
        Some(
            Journal::read(&journal_path, plan_hash, max_body, |entry| {
                results.add(&entry.as_ref())
            })
            .map_err(input_error)?,
        )
    } else {
        None
    };
    let external = uses_external_advisors(plan);
    if external {
        crate::advice::require_advisor(&scope, opts.wait_for_advisor)?;
    }
    say_if_long(plan, inputs, &pieces, &results, opts.workers);
    if ipc::stop_requested() {
        return Err(anyhow::Error::new(Interrupted(
            "sweep interrupted before it started; nothing was written".into(),
        )));
    }

    let holder = match shard {
        Some(s) => format!("irlab sweep --shard {s}"),
        None => "irlab sweep".into(),
    };
    out.claim(&holder).map_err(input_error)?;
    if let (Some(s), None) = (shard, &pinned) {
        // The first shard to start pins the inputs for all; one that loses the race uses the
        // winner's, which must be these.
        if let inputs::Pinning::Lost =
            inputs::pin(&opts.out, &opts.file, &text, plan, inputs, s.count)?
        {
            let theirs = inputs::load_pinned(&opts.out)?;
            if theirs.plan_hash != plan_hash {
                return Err(input_error(format!(
                    "another shard pinned inputs of {} at the same time, and they differ from this machine's (plan {:016x}, here {plan_hash:016x}); run this shard again to use the pinned ones",
                    opts.out.display(),
                    theirs.plan_hash
                )));
            }
        }
    }
    let journal = match &intact {
        Some(intact) => Journal::resume(&journal_path, intact).map_err(input_error)?,
        None => Journal::create(&journal_path, plan_hash).map_err(input_error)?,
    };
    if shard.is_some() {
        crate::output::write_toml(
            &out_dir.join(crate::output::names::SESSION),
            &Session {
                started: shard::now(),
                runs_done: results.runs_done,
                runs: results.runs_wanted,
                workers: opts.workers,
                host: shard::host_name(),
                pid: std::process::id(),
            },
        )?;
    }

    let jobs_from_journal = intact.map_or(0, |i| i.records);
    let steps_from_journal = results.steps_done;
    let queue: VecDeque<JobKey> =
        split::jobs(plan, &pieces, &results.done, job_runs, opts.workers).into();
    let jobs_to_run = queue.len();
    // The files of a complete sweep (or a shard's manifest), written while its workers exit.
    let write_outputs = |results: &Results,
                         served: &Served,
                         episodes: Option<SweepEpisodes>|
     -> anyhow::Result<SweepSummary> {
        let summary = SweepSummary {
            points: {
                let mut points: Vec<u32> = pieces.iter().map(|k| k.point).collect();
                points.dedup();
                points.len()
            },
            runs: results.runs_wanted,
            jobs: jobs_to_run + jobs_from_journal,
            jobs_from_journal,
            env_steps: results.steps_done,
            env_steps_now: results.steps_done - steps_from_journal,
            engine_seconds: results.engine_seconds,
            wall_seconds: start.elapsed().as_secs_f64(),
            serving_seconds: served.seconds,
            serving_cpu_seconds: served.cpu_seconds,
            coordinator_cpu_seconds: super::cpu_seconds().0 - cpu_start,
            workers_started: served.started,
            workers_replaced: served.replaced,
        };
        match shard {
            Some(s) => crate::output::write_toml(
                &out_dir.join(MANIFEST),
                &ShardManifest {
                    shard: s.index,
                    shards: s.count,
                    plan_hash: format!("{plan_hash:016x}"),
                    runs: results.runs_wanted,
                    env_steps: results.steps_done,
                    host: shard::host_name(),
                    summary: summary.clone(),
                },
            )?,
            None => {
                let execution = Execution {
                    rerun: format!(
                        "irlab sweep {} --out {} --workers {}",
                        opts.file.display(),
                        opts.out.display(),
                        opts.workers
                    ),
                    workers: opts.workers,
                    batch: opts.batch,
                    job_split: if job_runs.is_some() { "fixed" } else { "cost" },
                    job_runs,
                    summary: &summary,
                    workers_seen: served.workers_seen.clone(),
                };
                files::write_results(
                    &out_dir,
                    plan,
                    plan_hash,
                    inputs,
                    results,
                    external.then_some(&served.traffic),
                    &execution,
                    episodes,
                )?;
            }
        }
        tracing::debug!("outputs written");
        Ok(summary)
    };
    if queue.is_empty() {
        drop((journal, scope));
        if shard.is_none() {
            files::write_plan(&out_dir, plan)?;
        }
        return write_outputs(&results, &Served::default(), None);
    }
    // A whole sweep's episodes.csv is written as its points complete (those of the journal
    // first); a shard writes only its manifest.
    let episodes = match shard {
        Some(_) => None,
        None => {
            let thresholds = plan.points.iter().map(|p| p.threshold_steps()).collect();
            let episodes = SweepEpisodes::start(&out_dir, thresholds)?;
            for point in &plan.points {
                if results.point_complete(point.id) {
                    episodes.complete(point.id, results.release(point.id));
                }
            }
            Some(episodes)
        }
    };
    let mut server = Coordinator::start(
        ServerSetup {
            opts,
            plan,
            plan_hash,
            inputs,
            queue,
            results,
            journal,
            episodes,
            resume_hint: match shard {
                Some(_) => "run the same command again to finish the shard (a requeued task does)",
                None => "finish with --resume",
            },
        },
        scope,
    )?;
    // While the workers start.
    if shard.is_none() {
        files::write_plan(&out_dir, plan)?;
    }
    let (serve_start, serve_cpu_start) = (Instant::now(), super::cpu_seconds().0);
    let outcome = server.serve();
    let served = Served {
        seconds: serve_start.elapsed().as_secs_f64(),
        cpu_seconds: super::cpu_seconds().0 - serve_cpu_start,
        started: server.workers_started,
        replaced: server.workers_replaced,
        workers_seen: server.worker_records(),
        traffic: server.traffic.clone(),
    };
    tracing::debug!("serving ended");
    let summary = server.finish(outcome, |results, episodes| {
        write_outputs(results, &served, episodes)
    })?;
    tracing::debug!("workers stopped");
    Ok(summary)
}

/// What serving did, for the records.
#[derive(Default)]
struct Served {
    seconds: f64,
    cpu_seconds: f64,
    started: usize,
    replaced: usize,
    workers_seen: Vec<WorkerRecord>,
    traffic: AdviceTraffic,
}

/// Says how long the sweep (or shard) will take, before it starts, when that is long.
fn say_if_long(
    plan: &SweepPlan,
    inputs: &Inputs,
    pieces: &[JobKey],
    results: &Results,
    workers: usize,
) {
    let mut left = vec![0u64; plan.points.len()];
    for gap in split::remaining(pieces, &results.done) {
        left[gap.point as usize] += gap.runs.end - gap.runs.start;
    }
    let mut experiments = Vec::new();
    for point in &plan.points {
        if left[point.id as usize] == 0 {
            continue;
        }
        let masks = inputs.of_point(point).affordances;
        let q = inputs.trainer_of(point).map(|t| t.trainer.q());
        let Ok(exp) = point.spec.build(masks, q) else {
            return;
        };
        experiments.push((exp, left[point.id as usize]));
    }
    let refs: Vec<(&crate::engine::Experiment, u64)> =
        experiments.iter().map(|(e, r)| (e, *r)).collect();
    if let Some(estimate) = crate::estimate::of(&refs, workers).filter(|e| e.is_long()) {
        eprintln!("sweep {}: a long sweep: {}", plan.name, estimate.describe());
    }
}
