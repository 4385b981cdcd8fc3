//! `irlab study budgets|exploration`: studies of teaching strategies and exploration rules, each
//! a sweep with its figures and report.

use crate::params::{Reading, defaults};
use crate::study::{self, StudyOptions};
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct StudyArgs {
    /// budgets (every teaching strategy at budgets 0 to unlimited) or exploration (the
    /// exploration rules under rl, aff and irl, and advice against critique).
    #[arg(value_parser = ["budgets", "exploration"])]
    pub study: String,
    /// Output directory: the sweep file, data/, the figures, report.md and report.html (must
    /// be empty or new, unless --force).
    #[arg(long)]
    pub out: PathBuf,
    /// Independent runs of every point.
    #[arg(long, default_value_t = defaults::RUNS)]
    pub runs: u64,
    /// The reading of the paper the learners follow (SPEC.md §2b); authors reproduces the
    /// paper's curves.
    #[arg(long, default_value = "authors", value_parser = ["text", "authors"])]
    pub reading: String,
    /// Sweep worker processes [default: the number of cores].
    #[arg(long)]
    pub workers: Option<usize>,
    /// Replace an earlier study's results in --out.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: StudyArgs) -> anyhow::Result<()> {
    let workers = args.workers.unwrap_or_else(super::run::default_threads);
    let reading = Reading::from_name(&args.reading).expect("clap checked the name");
    let opts = StudyOptions {
        command: format!(
            "irlab study {} --out {} --runs {} --reading {} --workers {workers}",
            args.study,
            args.out.display(),
            args.runs,
            reading
        ),
        out: args.out,
        runs: args.runs,
        workers,
        reading,
        force: args.force,
    };
    let summary = match args.study.as_str() {
        "budgets" => study::budgets::run(&opts)?,
        _ => study::exploration::run(&opts)?,
    };
    for line in &summary.findings {
        eprintln!("study {}: {line}", args.study);
    }
    eprintln!(
        "study {}: {} points, {} env-steps in {:.2} s; report in {}",
        args.study,
        summary.points,
        summary.env_steps,
        summary.seconds,
        summary.report.display()
    );
    Ok(())
}
