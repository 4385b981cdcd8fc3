//! Resolving the inputs an experiment names — which trainer, which affordances — into the
//! values the engines use, with a record of where each came from for the manifests.

use crate::affordances::Affordances;
use crate::trainer::{Trainer, TrainerError};
use irlab_schemas::manifest::Provenance;
use std::path::PathBuf;

/// Which trainer an `irl` experiment uses.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum TrainerChoice {
    /// The embedded default: trained on the spot with a fixed seed.
    Default,
    /// A file written by `irlab train-trainer`.
    File(PathBuf),
}

/// Affordances with their provenance.
#[derive(Debug, Clone)]
pub struct ResolvedAffordances {
    pub affordances: Affordances,
    /// Short name recorded in trainer files ("oracle", or "model:<checksum>").
    pub name: String,
    pub provenance: Provenance,
}

impl ResolvedAffordances {
    pub fn oracle() -> ResolvedAffordances {
        ResolvedAffordances {
            affordances: Affordances::oracle(),
            name: "oracle".into(),
            provenance: Provenance {
                source: "oracle".into(),
                checksum: None,
                detail: Some("the task's own rules".into()),
            },
        }
    }
}

/// A trainer with its provenance.
#[derive(Debug, Clone)]
pub struct ResolvedTrainer {
    pub trainer: Trainer,
    pub provenance: Provenance,
}

/// Loads or trains the trainer `choice` names.
pub fn resolve_trainer(
    choice: &TrainerChoice,
    affordances: &ResolvedAffordances,
) -> Result<ResolvedTrainer, TrainerError> {
    let (trainer, source) = match choice {
        TrainerChoice::Default => (
            Trainer::default_for(affordances.affordances, &affordances.name)?,
            "default".to_string(),
        ),
        TrainerChoice::File(path) => (Trainer::load(path)?, path.display().to_string()),
    };
    let t = trainer.training();
    let detail = format!(
        "{} agent, run {} of seed {}, {} episodes, α {} γ {} ε {}, affordances {}",
        t.method, t.run, t.seed, t.episodes, t.alpha, t.gamma, t.epsilon, t.affordances
    );
    Ok(ResolvedTrainer {
        provenance: Provenance {
            source,
            checksum: Some(format!("{:08x}", trainer.checksum())),
            detail: Some(detail),
        },
        trainer,
    })
}
