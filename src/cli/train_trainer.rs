//! `irlab train-trainer`: train an `aff` agent, check it, freeze its Q-table into a file.

use super::{LearningFlags, SpecArgs, input_error};
use crate::params::ExperimentSpec;
use crate::trainer::{self, Trainer, TrainerError};
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct TrainTrainerArgs {
    /// The trainer file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Training episodes.
    #[arg(long, default_value_t = trainer::DEFAULT_EPISODES)]
    pub episodes: u32,
    /// Seed; the trainer is run 0 of this seed.
    #[arg(long, default_value_t = trainer::DEFAULT_SEED)]
    pub seed: u64,
    #[command(flatten)]
    pub params: SpecArgs<LearningFlags>,
    /// The trainer's affordances: learned, oracle or a model file [default: learned].
    #[arg(long)]
    pub affordances: Option<String>,
    /// Overwrite an existing file.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: TrainTrainerArgs) -> anyhow::Result<()> {
    let mut spec = ExperimentSpec {
        episodes: args.episodes,
        seed: args.seed,
        ..ExperimentSpec::default()
    };
    args.params.apply(&mut spec)?;
    spec.validate().map_err(|e| input_error(e.as_flag()))?;
    if args.out.exists() && !args.force {
        return Err(input_error(format!(
            "{} already exists; use --force to overwrite it",
            args.out.display()
        )));
    }
    let affordances =
        super::run::affordances_for(crate::engine::Method::Aff, args.affordances.as_deref())?;
    let trainer =
        Trainer::train(affordances.affordances, &affordances.name, &spec).map_err(|e| match e {
            TrainerError::Write { .. } => anyhow::Error::new(e),
            other => input_error(other),
        })?;
    trainer.save(&args.out)?;
    eprintln!(
        "trainer: run 0 of seed {}, {} episodes of aff ({} reading) with {} affordances; its greedy policy completes the task in {} actions; checksum {:08x}; written to {}",
        args.seed,
        args.episodes,
        spec.reading,
        affordances.provenance.source,
        trainer::SHORTEST_SOLUTION,
        trainer.checksum(),
        args.out.display()
    );
    Ok(())
}
