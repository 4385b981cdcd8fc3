//! The `irlab` command line: argument definitions and one function per subcommand. `main` only
//! parses, calls `run` and turns the error into a message and an exit code.

mod affordances;
mod bench;
mod env;
mod human_proxy;
mod merge;
mod reproduce;
mod run;
mod slurm;
mod study;
pub use crate::results::advice_summary;
pub mod sweep;
mod train_trainer;
mod trainer_table;

use crate::engine::Method;
use clap::{Parser, Subcommand};

pub use crate::error::{InputError, Interrupted, exit_code, input_error};

pub use crate::output::write_toml;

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
    /// Merge the shards of a sweep split over machines into the files of one sweep.
    Merge(merge::MergeArgs),
    /// Show how far the shards of a sweep split over machines are, and the time left.
    Status(merge::StatusArgs),
    /// Run a sweep as a Slurm job array, one shard per task, and merge it when all are done.
    Slurm(slurm::SlurmArgs),
    /// Advise a running experiment as a person at this terminal (or a simulated one).
    HumanProxy(human_proxy::HumanProxyArgs),
    /// Reproduce the paper's experiments, figures and a report.
    Reproduce(reproduce::ReproduceArgs),
    /// Studies of teaching strategies on a budget, and of exploration rules and critique.
    Study(study::StudyArgs),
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
        Command::Merge(args) => merge::merge(args),
        Command::Status(args) => merge::status(args),
        Command::Slurm(args) => slurm::run(args),
        Command::HumanProxy(args) => human_proxy::run(args),
        Command::Reproduce(args) => reproduce::run(args),
        Command::Study(args) => study::run(args),
    }
}

/// Parses a `--method` value.
pub fn parse_method(s: &str) -> Result<Method, String> {
    Method::from_name(s).ok_or_else(|| format!("unknown method '{s}'; allowed: rl, aff, irl"))
}

/// Which parameters of `params::PARAMS` a command takes as flags.
pub trait ParamSet: Clone + Send + Sync + 'static {
    fn admits(name: &str) -> bool;
}

/// Flags for the parameters of `params::PARAMS` that `S` admits, built from that list (names,
/// help, defaults in the help), so that a new parameter is a flag everywhere at once. Values are
/// kept as given and checked when applied to an `ExperimentSpec` (`apply`), like any other
/// input.
#[derive(Debug, Clone)]
pub struct SpecArgs<S> {
    /// (parameter, text) in command-line order.
    pub given: Vec<(&'static str, String)>,
    admitted: std::marker::PhantomData<S>,
}

impl<S: ParamSet> SpecArgs<S> {
    fn params() -> impl Iterator<Item = &'static crate::params::Param> {
        crate::params::PARAMS.iter().filter(|p| S::admits(p.name))
    }

    /// Sets every given parameter on `spec`; a bad value is an input error naming the flag.
    /// A flag for a parameter the experiment does not use is refused, not ignored, even when
    /// its value is the default.
    pub fn apply(&self, spec: &mut crate::params::ExperimentSpec) -> anyhow::Result<()> {
        for (name, text) in &self.given {
            spec.set_text(name, text).map_err(|e| match e {
                crate::params::SetError::Value(e) => input_error(e.as_flag()),
                other => input_error(other),
            })?;
        }
        for (name, text) in &self.given {
            if let Err(why) = spec.applies(name) {
                return Err(input_error(format!(
                    "{} {text}: {why}",
                    crate::params::flag(name)
                )));
            }
        }
        Ok(())
    }

    /// The given value of `name`, if any.
    pub fn get(&self, name: &str) -> Option<&str> {
        self.given
            .iter()
            .rev()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| t.as_str())
    }
}

impl<S: ParamSet> clap::FromArgMatches for SpecArgs<S> {
    fn from_arg_matches(matches: &clap::ArgMatches) -> Result<Self, clap::Error> {
        let mut given: Vec<(usize, &'static str, String)> = Vec::new();
        for p in Self::params() {
            if let (Some(value), Some(index)) =
                (matches.get_one::<String>(p.name), matches.index_of(p.name))
            {
                given.push((index, p.name, value.clone()));
            }
        }
        given.sort_by_key(|(index, _, _)| *index);
        Ok(SpecArgs {
            given: given.into_iter().map(|(_, n, v)| (n, v)).collect(),
            admitted: std::marker::PhantomData,
        })
    }

    fn update_from_arg_matches(&mut self, matches: &clap::ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(matches)?;
        Ok(())
    }
}

impl<S: ParamSet> clap::Args for SpecArgs<S> {
    fn augment_args(mut cmd: clap::Command) -> clap::Command {
        for p in Self::params() {
            let mut arg = clap::Arg::new(p.name)
                .long(p.name.replace('_', "-"))
                .help(p.help)
                .num_args(1)
                .allow_negative_numbers(true);
            arg = match p.kind {
                crate::params::Kind::Choice(names) => arg.value_name(names.join("|")),
                crate::params::Kind::Integer { .. } => arg.value_name("N"),
                crate::params::Kind::Number => arg.value_name("X"),
            };
            cmd = cmd.arg(arg);
        }
        cmd
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Self::augment_args(cmd)
    }
}

/// Every parameter but the ones a command names itself (method, episodes, seed).
#[derive(Debug, Clone)]
pub struct ExperimentFlags;

impl ParamSet for ExperimentFlags {
    fn admits(name: &str) -> bool {
        !matches!(name, "method" | "episodes" | "seed")
    }
}

/// The learning parameters: what an agent that trains alone uses.
#[derive(Debug, Clone)]
pub struct LearningFlags;

impl ParamSet for LearningFlags {
    fn admits(name: &str) -> bool {
        matches!(
            name,
            "alpha"
                | "gamma"
                | "epsilon"
                | "max_steps"
                | "reading"
                | "q_init_max"
                | "failure_q"
                | "update"
        )
    }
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
