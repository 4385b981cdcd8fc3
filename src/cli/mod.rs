//! The `irlab` command line: argument definitions and one function per subcommand. `main` only
//! parses, calls `run` and turns the error into a message and an exit code.

mod bench;
mod env;
mod run;
mod train_trainer;

use crate::engine::Method;
use clap::{Parser, Subcommand};
use std::fmt;

/// An error the user fixes by changing the input (a value, a file, a directory): exit code 2.
#[derive(Debug)]
pub struct InputError(pub String);

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

/// Wraps a message as an input error.
pub fn input_error(message: impl fmt::Display) -> anyhow::Error {
    InputError(message.to_string()).into()
}

/// Exit code for an error: 2 for bad input, 1 for anything else.
pub fn exit_code(err: &anyhow::Error) -> u8 {
    if err.downcast_ref::<InputError>().is_some() {
        2
    } else {
        1
    }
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
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run one experiment: many independent runs of one method, aggregated per episode.
    Run(run::RunArgs),
    /// Train a trainer for interactive RL and save its frozen Q-table.
    TrainTrainer(train_trainer::TrainTrainerArgs),
    /// Show the task: its states and the transition table.
    Env(env::EnvArgs),
    /// Measure engine throughput, implementations side by side.
    Bench(bench::BenchArgs),
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run(args) => run::run(args),
        Command::TrainTrainer(args) => train_trainer::run(args),
        Command::Env(args) => env::run(args),
        Command::Bench(args) => bench::run(args),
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

/// Log lines to stderr, filtered by `RUST_LOG` (default: warnings and errors).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
