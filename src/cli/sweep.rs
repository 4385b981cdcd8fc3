//! `irlab sweep`, `irlab worker` and `irlab advisor`: the sweep server's processes.

use super::input_error;
use crate::advice::{AdviceServer, TrainerAdvisor};
use crate::advisor::{Publication, TrainerPublisher};
use crate::engine::Strategy;
use crate::engine::parallel::DEFAULT_BATCH;
use crate::ipc::Scope;
use crate::sweep::coordinator::{self, SweepOptions};
use crate::trainer::Trainer;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Clone, clap::Args)]
pub struct SweepArgs {
    /// The sweep file (TOML).
    pub file: PathBuf,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Worker processes [default: the number of cores].
    #[arg(long)]
    pub workers: Option<usize>,
    /// Finish an interrupted sweep in --out, without redoing its completed jobs.
    #[arg(long)]
    pub resume: bool,
    /// Start over in a non-empty --out, removing its sweep results.
    #[arg(long)]
    pub force: bool,
    /// Runs per job [default: from the sweep file, else chosen for the worker count].
    #[arg(long)]
    pub job_runs: Option<u64>,
    /// Environments each worker steps in lockstep.
    #[arg(long, default_value_t = DEFAULT_BATCH)]
    pub batch: usize,
    /// With external advisors: wait for one to attach instead of refusing to start.
    #[arg(long)]
    pub wait_for_advisor: bool,
    /// Seconds a worker with a job may use no CPU before it counts as hung: it is stopped and
    /// replaced, its jobs redone (not with external advisors).
    #[arg(long, default_value_t = coordinator::STALL_TIMEOUT.as_secs_f64())]
    pub stall_timeout_s: f64,
    /// Run only shard I of N (0-based) of the sweep, into --out/shards/I, resuming its journal
    /// if it has one; `irlab merge DIR` merges the shards.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
}

pub fn sweep(args: SweepArgs) -> anyhow::Result<()> {
    let workers = args.workers.unwrap_or_else(super::run::default_threads);
    let stall_timeout = seconds("--stall-timeout-s", args.stall_timeout_s)?;
    let shard = args
        .shard
        .as_deref()
        .map(crate::sweep::shard::Shard::parse)
        .transpose()
        .map_err(input_error)?;
    let opts = SweepOptions {
        file: args.file.clone(),
        out: args.out.clone(),
        workers,
        resume: args.resume,
        force: args.force,
        job_runs: args.job_runs,
        batch: args.batch,
        worker_exe: None,
        wait_for_advisor: args.wait_for_advisor,
        stall_timeout,
    };
    let summary = match shard {
        Some(shard) => coordinator::run_shard(&opts, shard)?,
        None => coordinator::run(&opts)?,
    };
    let what = match shard {
        Some(shard) => format!("shard {shard} of {}", args.file.display()),
        None => format!("sweep {}", args.file.display()),
    };
    // The rate is that of the work done now: jobs from the journal cost nothing.
    let journaled = if summary.jobs_from_journal > 0 {
        format!(
            ", {} of {} jobs from the journal",
            summary.jobs_from_journal, summary.jobs
        )
    } else {
        String::new()
    };
    let results = match shard {
        Some(shard) => shard.dir(&args.out).display().to_string(),
        None => args.out.display().to_string(),
    };
    eprintln!(
        "{what}: {} points, {} runs; {} env-steps run now in {:.2} s ({:.1} M env-steps/s, {} workers{journaled}); results in {results}",
        summary.points,
        summary.runs,
        summary.env_steps_now,
        summary.wall_seconds,
        summary.env_steps_now as f64 / summary.wall_seconds.max(1e-9) / 1e6,
        workers,
    );
    Ok(())
}

#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// The output directory of the running sweep to work for.
    #[arg(long)]
    pub attach: PathBuf,
    /// Seconds to wait for a sweep to serve jobs in --attach before giving up [default: wait
    /// until one does, or Ctrl-C].
    #[arg(long)]
    pub timeout: Option<f64>,
}

pub fn worker(args: WorkerArgs) -> anyhow::Result<()> {
    let timeout = args.timeout.map(|t| seconds("--timeout", t)).transpose()?;
    crate::sweep::worker::run(&args.attach, timeout)
}

/// A duration given in seconds on the command line: positive, and at most a year.
fn seconds(flag: &str, value: f64) -> anyhow::Result<Duration> {
    const YEAR: f64 = 365.0 * 86_400.0;
    if !(value.is_finite() && value > 0.0 && value <= YEAR) {
        return Err(input_error(format!(
            "{flag} {value}: must be a positive number of seconds, at most {YEAR} (a year)"
        )));
    }
    Ok(Duration::from_secs_f64(value))
}

#[derive(Debug, Clone, clap::Args)]
pub struct AdvisorArgs {
    /// Trainer file from `irlab train-trainer`.
    #[arg(long)]
    pub trainer: PathBuf,
    /// The output directory of the experiment to advise (`irlab run` or `irlab sweep --out`).
    #[arg(long)]
    pub attach: PathBuf,
    /// Consistency C: the best afforded action with probability C, else the worst; critiques
    /// are labelled truly with probability C.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub consistency: f64,
    /// Seed of the advisor's own stream for the consistency coin.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The teaching strategy the apprentices use (`irlab run --advice`): for the
    /// teacher-initiated ones (early, importance, mistake, predictive) and joint the advisor
    /// decides when to advise; the others it answers whenever asked.
    #[arg(long, default_value = "random")]
    pub advice: String,
    /// Advice per (point, run) [default: unlimited].
    #[arg(long)]
    pub budget: Option<u64>,
    /// importance, mistake, predictive, joint: the importance threshold t, I_T(s) ≥ t.
    #[arg(long, allow_negative_numbers = true)]
    pub threshold: Option<f64>,
    /// Look for questions without sleeping (for an advisor that owns a core): lower latency,
    /// a core busy all the time.
    #[arg(long)]
    pub poll: bool,
}

/// `irlab advisor`: answers advice questions like Algorithm 4 and the teaching strategies, and
/// publishes the trainer table for a sweep's workers unless someone already does.
pub fn advisor(args: AdvisorArgs) -> anyhow::Result<()> {
    if !(0.0..=1.0).contains(&args.consistency) {
        return Err(input_error(format!(
            "--consistency {}: the consistency C must be in [0, 1]",
            args.consistency
        )));
    }
    let strategy = Strategy::from_name(&args.advice).ok_or_else(|| {
        input_error(format!(
            "--advice {}: not a teaching strategy; allowed: {}",
            args.advice,
            crate::engine::teach::STRATEGIES.join(", ")
        ))
    })?;
    if args.threshold.is_some() && !strategy.uses_threshold() {
        return Err(input_error(format!(
            "--threshold applies only to --advice importance, mistake, predictive and joint (this advisor is --advice {strategy})"
        )));
    }
    if args.budget.is_some() && !strategy.advises() {
        return Err(input_error(
            "--budget applies only to the strategies that give advice, not to --advice advise",
        ));
    }
    let threshold = args.threshold.unwrap_or(crate::params::defaults::THRESHOLD);
    if !threshold.is_finite() {
        return Err(input_error(format!(
            "--threshold {threshold}: a threshold must be a finite number"
        )));
    }
    let trainer = Trainer::load(&args.trainer).map_err(input_error)?;
    std::fs::create_dir_all(&args.attach)?;
    // Tidied on every way out; made before the node so that it outlives it.
    let scope = Scope::enter(&args.attach)?;
    let server = AdviceServer::attach(&scope, &format!("irlab-advisor-{}", std::process::id()))?;
    let publication = TrainerPublisher::publish(server.node(), &trainer)?;
    let mut policy = TrainerAdvisor::with_strategy(
        trainer.q(),
        args.consistency,
        args.seed,
        strategy,
        args.budget,
        threshold,
    );
    eprintln!(
        "advisor: trainer {:08x}, consistency {}, strategy {strategy}{}, advising {} (Ctrl-C to stop)",
        trainer.checksum(),
        args.consistency,
        if args.poll { ", polling" } else { "" },
        args.attach.display()
    );
    let (mut answered, mut requests) = (0u64, 0u64);
    let tick = Duration::from_millis(100);
    let mut last_update = std::time::Instant::now();
    loop {
        let go_on = if args.poll {
            server.poll(Duration::from_millis(1))
        } else {
            server.wait(tick)
        };
        if !go_on {
            break;
        }
        while let Some(request) = server.receive()? {
            let queries = request.payload();
            if server.answer_with(&request, queries.len(), |i| policy.answer(&queries[i])) {
                answered += queries.len() as u64;
                requests += 1;
            }
        }
        if let Publication::Own(publisher) = &publication
            && last_update.elapsed() >= tick
        {
            publisher.update_connections();
            last_update = std::time::Instant::now();
        }
    }
    drop((publication, server, scope));
    eprintln!("advisor: answered {answered} questions in {requests} responses");
    Ok(())
}
