//! `irlab collect-affordances` and `irlab train-affordances`: the data set of observed triples
//! and the network trained on it, with a report of how well it learned the task.

use super::input_error;
use crate::learned::{self, Collection, DataSet};
use crate::mlp::{Encoding, TrainConfig, TrainError};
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

/// Parses an `--encoding` value.
fn parse_encoding(s: &str) -> Result<Encoding, String> {
    Encoding::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = Encoding::ALL.iter().map(|e| e.name()).collect();
        format!("unknown encoding '{s}'; allowed: {}", names.join(", "))
    })
}

/// The help of a setting whose default comes from the encoding's configuration: one default when
/// the encodings agree, else each encoding's.
fn with_defaults<T: PartialEq + std::fmt::Display>(
    text: &str,
    setting: impl Fn(&TrainConfig) -> T,
) -> String {
    let values: Vec<(Encoding, T)> = Encoding::ALL
        .iter()
        .map(|&e| (e, setting(&TrainConfig::for_encoding(e))))
        .collect();
    let defaults = if values.iter().all(|(_, v)| *v == values[0].1) {
        values[0].1.to_string()
    } else {
        let each: Vec<String> = values
            .iter()
            .map(|(e, v)| format!("{v} {}", e.name()))
            .collect();
        each.join(", ")
    };
    format!("{text} [default: {defaults}]")
}

#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Data set from `irlab collect-affordances` [default: collect the default one now].
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The network: `binary` (9 binary inputs, logistic units; SPEC.md §3) or `scaled` (the
    /// authors': state and action code scaled to [−1, 1], tanh units, scaled output).
    #[arg(long, default_value = "binary", value_parser = parse_encoding)]
    pub encoding: Encoding,
    /// Seed of the network's initial weights (restarts derive theirs from it).
    #[arg(long, default_value_t = TrainConfig::default().seed)]
    pub seed: u64,
    #[arg(long, help = with_defaults("Levenberg–Marquardt iterations per attempt", |c| c.max_iterations))]
    pub max_iterations: Option<u32>,
    #[arg(long, help = with_defaults("Attempts (the first plus restarts from new weights)", |c| c.max_attempts))]
    pub max_attempts: Option<u32>,
    #[arg(long, allow_negative_numbers = true, help = with_defaults(
        "An attempt stops once every pair is right and the mean squared error (states²) is below this; one that reaches a limit with every pair right is kept too",
        |c| c.target_mse,
    ))]
    pub target_mse: Option<f64>,
    #[arg(long, allow_negative_numbers = true, help = with_defaults("Damping μ of an attempt's first step", |c| c.mu_initial))]
    pub mu_initial: Option<f64>,
    #[arg(long, allow_negative_numbers = true, help = with_defaults("Factor μ is multiplied by after an accepted step", |c| c.mu_decrease))]
    pub mu_decrease: Option<f64>,
    #[arg(long, allow_negative_numbers = true, help = with_defaults("Factor μ is multiplied by after a rejected step", |c| c.mu_increase))]
    pub mu_increase: Option<f64>,
    #[arg(long, allow_negative_numbers = true, help = with_defaults("An attempt fails once μ exceeds this", |c| c.mu_max))]
    pub mu_max: Option<f64>,
    /// The model file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Overwrite an existing file.
    #[arg(long)]
    pub force: bool,
}

impl TrainArgs {
    /// The training configuration: the encoding's, with every setting given overriding its own.
    pub fn config(&self) -> TrainConfig {
        let defaults = TrainConfig::for_encoding(self.encoding);
        TrainConfig {
            encoding: self.encoding,
            seed: self.seed,
            max_iterations: self.max_iterations.unwrap_or(defaults.max_iterations),
            max_attempts: self.max_attempts.unwrap_or(defaults.max_attempts),
            target_mse: self.target_mse.unwrap_or(defaults.target_mse),
            mu_initial: self.mu_initial.unwrap_or(defaults.mu_initial),
            mu_decrease: self.mu_decrease.unwrap_or(defaults.mu_decrease),
            mu_increase: self.mu_increase.unwrap_or(defaults.mu_increase),
            mu_max: self.mu_max.unwrap_or(defaults.mu_max),
        }
    }
}

/// What the network is, in a line.
fn describe_network(encoding: Encoding) -> &'static str {
    match encoding {
        Encoding::Binary => {
            "binary encoding: 9 binary inputs (state: 6 bits, action: 3-bit code), 46 and 8 logistic units, 1 linear output (the next state)"
        }
        Encoding::Scaled => {
            "scaled encoding: 2 inputs (state s as 2s/45 - 1, action code a as 2a/7 - 1), 46 and 8 tanh units, 1 linear output (next state n as (n + 1)/23 - 1)"
        }
    }
}

pub fn train(args: TrainArgs) -> anyhow::Result<()> {
    let config = args.config();
    config.validate().map_err(|e| match e {
        TrainError::InvalidConfig(setting) => input_error(setting.as_flag()),
        other => input_error(other),
    })?;
    refuse_existing(&args.out, args.force)?;
    let data = match &args.data {
        Some(path) => DataSet::load(path).map_err(input_error)?,
        None => DataSet::collect(&Collection::default()),
    };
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
    println!("affordance model: {}", describe_network(config.encoding));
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
        "training:   Levenberg–Marquardt from Nguyen–Widrow weights, seed {}, {} attempt(s) ({} restart(s)), {} iterations, {:.3} s",
        last.seed,
        report.attempts.len(),
        report.restarts(),
        report.iterations(),
        report.wall_time.as_secs_f64()
    );
    println!(
        "  attempt  seed                  iterations  stopped                        wrong pairs  seconds"
    );
    for a in &report.attempts {
        println!(
            "  {:>7}  {:<20}  {:>10}  {:<29}  {:>11}  {:>7.3}",
            a.attempt + 1,
            a.seed,
            a.lm.iterations(),
            a.lm.stop.describe(),
            a.wrong_pairs,
            a.wall_time.as_secs_f64()
        );
    }
    println!("  iteration  mean squared error (states²)  damping μ");
    let mse = report.mse_per_iteration();
    let mu = last.lm.mu_per_iteration();
    let every = mse.len().div_ceil(40).max(1);
    for (i, (e, m)) in mse.iter().zip(&mu).enumerate() {
        if i % every == 0 || i + 1 == mse.len() {
            println!("  {:>9}  {e:>28.6e}  {m:>9.1e}", i + 1);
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
