//! `irlab merge DIR` and `irlab status DIR`: the shards of a sweep split over machines.

use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct MergeArgs {
    /// The --out directory of `irlab slurm` or of `irlab sweep --shard`.
    pub dir: PathBuf,
}

pub fn merge(args: MergeArgs) -> anyhow::Result<()> {
    let summary = crate::sweep::merge::merge(&args.dir)?;
    eprintln!(
        "merged {} shards: {} points, {} runs, {} env-steps in {:.2} s; results in {}",
        summary.shards,
        summary.points,
        summary.runs,
        summary.env_steps,
        summary.seconds,
        args.dir.display()
    );
    Ok(())
}

#[derive(Debug, Clone, clap::Args)]
pub struct StatusArgs {
    /// The --out directory of `irlab slurm` or of `irlab sweep --shard`.
    pub dir: PathBuf,
}

pub fn status(args: StatusArgs) -> anyhow::Result<()> {
    use std::io::Write;
    writeln!(
        std::io::stdout(),
        "{}",
        crate::sweep::merge::status(&args.dir)?
    )?;
    Ok(())
}
