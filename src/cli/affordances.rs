//! `irlab collect-affordances` and `irlab train-affordances`: the data set of observed triples
//! and the network trained on it, with a report of how well it learned the task.

use super::input_error;
use crate::learned::{self, Collection, DataSet};
use crate::mlp::TrainConfig;
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct CollectArgs {
    /// The data set file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Runs of the classic-RL experiment that explores.
    #[arg(long, default_value_t = Collection::default().runs)]
    pub runs: u64,
    /// Episodes per run.
    #[arg(long, default_value_t = Collection::default().episodes)]
    pub episodes: u32,
    /// Seed of the experiment.
    #[arg(long, default_value_t = Collection::default().seed)]
    pub seed: u64,
    /// Overwrite an existing file.
    #[arg(long)]
    pub force: bool,
}

pub fn collect(args: CollectArgs) -> anyhow::Result<()> {
    if args.runs == 0 || args.episodes == 0 {
        return Err(input_error(format!(
            "--runs {} --episodes {}: both must be at least 1",
            args.runs, args.episodes
        )));
    }
    refuse_existing(&args.out, args.force)?;
    let data = DataSet::collect(&Collection {
        runs: args.runs,
        episodes: args.episodes,
        seed: args.seed,
    });
    data.save(&args.out)?;
    eprintln!(
        "{} triples ({} of 360 pairs covered) from the {}; written to {}",
        data.samples.len(),
        data.coverage(),
        data.source,
        args.out.display()
    );
    Ok(())
}

#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Data set from `irlab collect-affordances` [default: collect the default one now].
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Seed of the network's initial weights.
    #[arg(long, default_value_t = TrainConfig::default().seed)]
    pub seed: u64,
    /// Levenberg–Marquardt iterations per attempt.
    #[arg(long, default_value_t = TrainConfig::default().max_iterations)]
    pub max_iterations: u32,
    /// The model file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Overwrite an existing file.
    #[arg(long)]
    pub force: bool,
}

pub fn train(args: TrainArgs) -> anyhow::Result<()> {
    refuse_existing(&args.out, args.force)?;
    let data = match &args.data {
        Some(path) => DataSet::load(path).map_err(input_error)?,
        None => DataSet::collect(&Collection::default()),
    };
    let config = TrainConfig {
        seed: args.seed,
        max_iterations: args.max_iterations,
        ..TrainConfig::default()
    };
    config.validate().map_err(input_error)?;
    let (model, report) = learned::train(&data, &config).map_err(input_error)?;
    model.save(&args.out)?;

    let acc = learned::accuracy(&model, &data);
    let pct = |a: usize, b: usize| {
        if b == 0 {
            100.0
        } else {
            100.0 * a as f64 / b as f64
        }
    };
    println!(
        "affordance model: 9 binary inputs (state: 6 bits, action: 3-bit code), 46 and 8 logistic units, 1 linear output"
    );
    println!(
        "data set:   {} triples from the {}",
        data.samples.len(),
        data.source
    );
    println!(
        "coverage:   {} of 360 (state, action) pairs",
        data.coverage()
    );
    let last = report.last();
    println!(
        "training:   Levenberg–Marquardt from Nguyen–Widrow weights, seed {}, {} attempt(s), {} iterations, {:.3} s",
        last.seed,
        report.attempts.len(),
        report.iterations(),
        report.wall_time.as_secs_f64()
    );
    println!("  iteration  mean squared error  damping μ");
    let mse = last.lm.mse_per_iteration();
    let mu = last.lm.mu_per_iteration();
    let every = mse.len().div_ceil(40).max(1);
    for (i, (e, m)) in mse.iter().zip(&mu).enumerate() {
        if i % every == 0 || i + 1 == mse.len() {
            println!("  {:>9}  {e:>18.6e}  {m:>9.1e}", i + 1);
        }
    }
    println!(
        "accuracy on the training pairs: {}/{} ({:.1} %), exact next state and feasibility",
        acc.training_correct,
        acc.training_total,
        pct(acc.training_correct, acc.training_total)
    );
    if acc.unseen_total == 0 {
        println!("accuracy on the unseen pairs:   none unseen, the data covers all 360 pairs");
    } else {
        println!(
            "accuracy on the unseen pairs:   {}/{} ({:.1} %) against the task",
            acc.unseen_correct,
            acc.unseen_total,
            pct(acc.unseen_correct, acc.unseen_total)
        );
    }
    println!(
        "against the task: {} pairs afforded but failing, {} forbidden but possible",
        acc.falsely_afforded, acc.falsely_forbidden
    );
    println!(
        "model:      checksum {:08x}, written to {}",
        model.checksum(),
        args.out.display()
    );
    Ok(())
}

fn refuse_existing(path: &std::path::Path, force: bool) -> anyhow::Result<()> {
    if path.exists() && !force {
        return Err(input_error(format!(
            "{} already exists; use --force to overwrite it",
            path.display()
        )));
    }
    Ok(())
}
