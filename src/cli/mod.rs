//! The `irlab` command line: argument definitions and one function per subcommand. `main` only
//! parses, calls `run` and turns the error into a message and an exit code.

mod affordances;
mod bench;
mod env;
mod human_proxy;
mod reproduce;
mod run;
pub use run::advice_summary;
pub mod sweep;
mod train_trainer;
mod trainer_table;

use crate::engine::Method;
use clap::{Parser, Subcommand};

pub use crate::error::{InputError, Interrupted, exit_code, input_error};

/// Writes a TOML file atomically.
pub fn write_toml(path: &std::path::Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    use anyhow::Context;
    use std::io::Write;
    let text = toml::to_string_pretty(value).context("encoding a manifest")?;
    let mut file = crate::output::AtomicFile::create(path)?;
    file.write_all(text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    file.commit()?;
    Ok(())
}

#[derive(Debug, Parser)]
#[command(
    name = "irlab",
    version,
    about = "Interactive reinforcement-learning experiments on the table-cleaning task, fast",
    propagate_version = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run one experiment: many independent runs of one method, aggregated per episode.
    Run(run::RunArgs),
    /// Train a trainer for interactive RL and save its frozen Q-table.
    TrainTrainer(train_trainer::TrainTrainerArgs),
    /// Print a trainer file's Q-table as CSV: `state,a0..a7`, 46 rows, f32 values exactly.
    TrainerTable(trainer_table::TrainerTableArgs),
    /// Show the task: its states and the transition table.
    Env(env::EnvArgs),
    /// Collect the (state, action, effect) triples exploring rl agents observe.
    CollectAffordances(affordances::CollectArgs),
    /// Train the affordance network (Levenberg–Marquardt) and report how well it learned.
    TrainAffordances(affordances::TrainArgs),
    /// Measure engine throughput, implementations side by side.
    Bench(bench::BenchArgs),
    /// Run a parameter sweep on worker processes over shared memory.
    Sweep(sweep::SweepArgs),
    /// Work for a running sweep (the coordinator starts these; start more by hand to help).
    Worker(sweep::WorkerArgs),
    /// Advise a running experiment like the frozen trainer (Algorithm 4), and publish its table.
    Advisor(sweep::AdvisorArgs),
    /// Advise a running experiment as a person at this terminal (or a simulated one).
    HumanProxy(human_proxy::HumanProxyArgs),
    /// Reproduce the paper's experiments, figures and a report.
    Reproduce(reproduce::ReproduceArgs),
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    crate::engine::kernel::Kernel::requested().map_err(input_error)?;
    match cli.command {
        Command::Run(args) => run::run(args),
        Command::TrainTrainer(args) => train_trainer::run(args),
        Command::TrainerTable(args) => trainer_table::run(args),
        Command::Env(args) => env::run(args),
        Command::CollectAffordances(args) => affordances::collect(args),
        Command::TrainAffordances(args) => affordances::train(args),
        Command::Bench(args) => bench::run(args),
        Command::Sweep(args) => sweep::sweep(args),
        Command::Worker(args) => sweep::worker(args),
        Command::Advisor(args) => sweep::advisor(args),
        Command::HumanProxy(args) => human_proxy::run(args),
        Command::Reproduce(args) => reproduce::run(args),
    }
}

/// Parses a `--method` value.
pub fn parse_method(s: &str) -> Result<Method, String> {
    Method::from_name(s).ok_or_else(|| format!("unknown method '{s}'; allowed: rl, aff, irl"))
}

/// The learning parameters shared by every command that trains agents.
#[derive(Debug, Clone, clap::Args)]
pub struct LearningArgs {
    /// Learning rate α, in (0, 1].
    #[arg(long, default_value_t = crate::params::defaults::ALPHA, allow_negative_numbers = true)]
    pub alpha: f64,
    /// Discount factor γ, in [0, 1].
    #[arg(long, default_value_t = crate::params::defaults::GAMMA, allow_negative_numbers = true)]
    pub gamma: f64,
    /// Exploration rate ε, in [0, 1].
    #[arg(long, default_value_t = crate::params::defaults::EPSILON, allow_negative_numbers = true)]
    pub epsilon: f64,
    /// Actions after which an episode is truncated.
    #[arg(long, default_value_t = crate::params::defaults::MAX_STEPS)]
    pub max_steps: u32,
}

/// Log lines to stderr, filtered by `RUST_LOG` (default: irlab's progress and warnings, and
/// errors of the libraries beneath). A `RUST_LOG` that does not parse is refused (an input
/// error), not ignored.
pub fn init_logging() -> anyhow::Result<()> {
    use std::io::IsTerminal;
    let filter = match std::env::var("RUST_LOG") {
        Ok(text) => tracing_subscriber::EnvFilter::try_new(&text).map_err(|e| {
            input_error(format!(
                "RUST_LOG={text}: {e} (a filter like info, irlab=debug or error,irlab=info)"
            ))
        })?,
        Err(_) => tracing_subscriber::EnvFilter::new("error,irlab=info"),
    };
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
    Ok(())
}
