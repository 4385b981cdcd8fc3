//! `irlab sweep`, `irlab worker` and `irlab advisor`: the sweep server's processes.

use super::input_error;
use crate::advice::{AdviceServer, TrainerAdvisor};
use crate::advisor::{Publication, TrainerPublisher};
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
}

pub fn sweep(args: SweepArgs) -> anyhow::Result<()> {
    let workers = args.workers.unwrap_or_else(super::run::default_threads);
    let stall_timeout = seconds("--stall-timeout-s", args.stall_timeout_s)?;
    let summary = coordinator::run(&SweepOptions {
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
    })?;
    // The rate is that of the work done now: jobs from the journal cost nothing.
    let journaled = if summary.jobs_from_journal > 0 {
        format!(
            ", {} of {} jobs from the journal",
            summary.jobs_from_journal, summary.jobs
        )
    } else {
        String::new()
    };
    eprintln!(
        "sweep {}: {} points, {} runs; {} env-steps run now in {:.2} s ({:.1} M env-steps/s, {} workers{journaled}); results in {}",
        args.file.display(),
        summary.points,
        summary.runs,
        summary.env_steps_now,
        summary.wall_seconds,
        summary.env_steps_now as f64 / summary.wall_seconds.max(1e-9) / 1e6,
        workers,
        args.out.display()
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
    /// Consistency C: the best afforded action with probability C, else the worst.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub consistency: f64,
    /// Seed of the advisor's own stream for the consistency coin.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// `irlab advisor`: answers advice questions like Algorithm 4, and publishes the trainer table
/// for a sweep's workers unless someone already does.
pub fn advisor(args: AdvisorArgs) -> anyhow::Result<()> {
    if !(0.0..=1.0).contains(&args.consistency) {
        return Err(input_error(format!(
            "--consistency {}: the consistency C must be in [0, 1]",
            args.consistency
        )));
    }
    let trainer = Trainer::load(&args.trainer).map_err(input_error)?;
    std::fs::create_dir_all(&args.attach)?;
    // Tidied on every way out; made before the node so that it outlives it.
    let scope = Scope::enter(&args.attach)?;
    let server = AdviceServer::attach(&scope, &format!("irlab-advisor-{}", std::process::id()))?;
    let publication = TrainerPublisher::publish(server.node(), &trainer)?;
    let mut policy = TrainerAdvisor::new(trainer.q(), args.consistency, args.seed);
    eprintln!(
        "advisor: trainer {:08x}, consistency {}, advising {} (Ctrl-C to stop)",
        trainer.checksum(),
        args.consistency,
        args.attach.display()
    );
    let mut answered = 0u64;
    while server.wait(Duration::from_millis(100)) {
        while let Some(request) = server.receive()? {
            let answers: Vec<_> = request.payload().iter().map(|q| policy.answer(q)).collect();
            if server.answer(&request, &answers) {
                answered += answers.len() as u64;
            }
        }
        if let Publication::Own(publisher) = &publication {
            publisher.update_connections();
        }
    }
    drop((publication, server, scope));
    eprintln!("advisor: answered {answered} questions");
    Ok(())
}
