//! `irlab slurm`: a sweep as a Slurm job array, one shard per task, then a merge job.

use crate::slurm::{self, SlurmOptions};
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct SlurmArgs {
    /// The sweep file (TOML).
    pub file: PathBuf,
    /// Output directory, on a filesystem every node sees.
    #[arg(long)]
    pub out: PathBuf,
    /// Array tasks: the shards the sweep is split into.
    #[arg(long)]
    pub tasks: usize,
    /// CPUs of each task: the workers of its shard.
    #[arg(long, default_value_t = 1)]
    pub cpus_per_task: usize,
    /// Slurm partition (sbatch --partition).
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit of each task and of the merge (sbatch --time: minutes, H:M:S, D-H:M:S).
    #[arg(long)]
    pub time: Option<String>,
    /// Memory per node (sbatch --mem: megabytes, or 16G).
    #[arg(long)]
    pub mem: Option<String>,
    /// Account to charge (sbatch --account).
    #[arg(long)]
    pub account: Option<String>,
    /// More sbatch options for both scripts, in one string ("--qos=long --constraint=avx512").
    #[arg(long, allow_hyphen_values = true)]
    pub extra: Option<String>,
    /// Print the scripts without writing or submitting anything.
    #[arg(long)]
    pub dry_run: bool,
    /// Submit again into an --out set up before: its shards resume from their journals.
    #[arg(long)]
    pub resume: bool,
}

pub fn run(args: SlurmArgs) -> anyhow::Result<()> {
    use std::io::Write;
    let outcome = slurm::submit(&SlurmOptions {
        file: args.file.clone(),
        out: args.out.clone(),
        tasks: args.tasks,
        cpus_per_task: args.cpus_per_task,
        partition: args.partition,
        time: args.time,
        mem: args.mem,
        account: args.account,
        extra: args.extra,
        dry_run: args.dry_run,
        resume: args.resume,
    })?;
    let mut stdout = std::io::stdout().lock();
    let Some(submitted) = &outcome.submitted else {
        write!(
            stdout,
            "# {}/{}/{}\n{}\n# {}/{}/{}\n{}",
            args.out.display(),
            slurm::SLURM_DIR,
            slurm::ARRAY_SCRIPT,
            outcome.array_script,
            args.out.display(),
            slurm::SLURM_DIR,
            slurm::MERGE_SCRIPT,
            outcome.merge_script
        )?;
        return Ok(());
    };
    writeln!(
        stdout,
        "submitted the sweep {} as array job {} ({} tasks, {} CPUs each) and merge job {} (after every task has succeeded)",
        outcome.plan_name, submitted.array, submitted.tasks, args.cpus_per_task, submitted.merge
    )?;
    writeln!(
        stdout,
        "watch:   squeue -j {},{}",
        submitted.array, submitted.merge
    )?;
    writeln!(stdout, "         {}", outcome.status_command)?;
    writeln!(
        stdout,
        "results: {} once job {} has run; logs in {}",
        args.out.join("episodes.csv").display(),
        submitted.merge,
        args.out.join(slurm::SLURM_DIR).join("logs").display()
    )?;
    Ok(())
}
