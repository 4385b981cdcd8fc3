//! `irlab sweep`, `irlab worker` and `irlab advisor`: the sweep server's processes.

use super::input_error;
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
}

pub fn sweep(args: SweepArgs) -> anyhow::Result<()> {
    let workers = args.workers.unwrap_or_else(super::run::default_threads);
    let summary = coordinator::run(&SweepOptions {
        file: args.file.clone(),
        out: args.out.clone(),
        workers,
        resume: args.resume,
        force: args.force,
        job_runs: args.job_runs,
        batch: args.batch,
        worker_exe: None,
    })?;
    eprintln!(
        "sweep {}: {} points, {} runs, {} env-steps in {:.2} s ({:.1} M env-steps/s, {} workers{}); results in {}",
        args.file.display(),
        summary.points,
        summary.runs,
        summary.env_steps,
        summary.wall_seconds,
        summary.env_steps as f64 / summary.wall_seconds.max(1e-9) / 1e6,
        workers,
        if summary.jobs_from_journal > 0 {
            format!(", {} jobs from the journal", summary.jobs_from_journal)
        } else {
            String::new()
        },
        args.out.display()
    );
    Ok(())
}

#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// The output directory of the running sweep to work for.
    #[arg(long)]
    pub attach: PathBuf,
}

pub fn worker(args: WorkerArgs) -> anyhow::Result<()> {
    crate::sweep::worker::run(&args.attach)
}

#[derive(Debug, Clone, clap::Args)]
pub struct AdvisorArgs {
    /// Trainer file from `irlab train-trainer`.
    #[arg(long)]
    pub trainer: PathBuf,
    /// The output directory of the experiment to advise.
    #[arg(long)]
    pub attach: PathBuf,
}

pub fn advisor(args: AdvisorArgs) -> anyhow::Result<()> {
    let trainer = Trainer::load(&args.trainer).map_err(input_error)?;
    std::fs::create_dir_all(&args.attach)?;
    let scope = Scope::for_dir(&args.attach)?;
    let node = scope.node(&format!("irlab-advisor-{}", std::process::id()))?;
    let publisher = match TrainerPublisher::publish(&node, &trainer)? {
        Publication::Own(p) => p,
        Publication::Elsewhere => {
            return Err(input_error(format!(
                "the trainer table {:08x} is already published for {}",
                trainer.checksum(),
                args.attach.display()
            )));
        }
    };
    eprintln!(
        "advisor: publishing trainer {:08x} for {} (Ctrl-C to stop)",
        trainer.checksum(),
        args.attach.display()
    );
    while node.wait(Duration::from_millis(100)).is_ok() {
        publisher.update_connections();
    }
    drop((publisher, node));
    scope.tidy();
    Ok(())
}
