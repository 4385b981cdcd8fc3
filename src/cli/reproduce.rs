//! `irlab reproduce`: the paper's experiments, figures and report in one directory.

use crate::params::defaults;
use crate::reproduce::experiments::{BASELINE_EPISODES, IRL_EPISODES, Length};
use crate::reproduce::{self, ReproduceOptions};
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct ReproduceArgs {
    /// Output directory: authors/ and text/ (each reading's sweeps/ and data/), fig10.svg …
    /// fig17.svg of the reading closer to the paper (the other's in its directory),
    /// report.md, report.html and report.json (must be empty or new, unless --force).
    #[arg(long)]
    pub out: PathBuf,
    /// Independent runs of every curve.
    #[arg(long, default_value_t = defaults::RUNS)]
    pub runs: u64,
    /// Sweep worker processes [default: the number of cores].
    #[arg(long)]
    pub workers: Option<usize>,
    /// Replace an earlier reproduction's results in --out.
    #[arg(long)]
    pub force: bool,
    /// Episodes of the baseline experiment (shortened runs for tests).
    #[arg(long, hide = true, default_value_t = BASELINE_EPISODES)]
    pub baseline_episodes: u32,
    /// Episodes of the interactive experiments (shortened runs for tests).
    #[arg(long, hide = true, default_value_t = IRL_EPISODES)]
    pub irl_episodes: u32,
}

pub fn run(args: ReproduceArgs) -> anyhow::Result<()> {
    let workers = args.workers.unwrap_or_else(super::run::default_threads);
    let length = Length {
        baseline_episodes: args.baseline_episodes,
        irl_episodes: args.irl_episodes,
    };
    let mut command = format!(
        "irlab reproduce --out {} --runs {} --workers {workers}",
        args.out.display(),
        args.runs
    );
    if !length.is_paper() {
        command.push_str(&format!(
            " --baseline-episodes {} --irl-episodes {}",
            length.baseline_episodes, length.irl_episodes
        ));
    }
    let summary = reproduce::run(&ReproduceOptions {
        out: args.out,
        runs: args.runs,
        workers,
        force: args.force,
        length,
        command,
    })?;
    let t = &summary.timings;
    let scores: Vec<String> = summary
        .comparison
        .scores
        .iter()
        .map(|s| {
            format!(
                "{} reading: {} of {} orderings hold, headline distance {:.3}",
                s.reading, s.orderings_holding, s.orderings, s.headline_distance
            )
        })
        .collect();
    eprintln!(
        "reproduce: {}; the {} reading is closer to the paper; {:.2} s in all (affordances {:.2} s, trainers {:.3} s, sweeps {:.2} s, figures {:.3} s); report in {}",
        scores.join("; "),
        summary.comparison.closer,
        t.total,
        t.affordances,
        t.trainer,
        t.sweeps,
        t.figures,
        summary.report.display()
    );
    Ok(())
}
