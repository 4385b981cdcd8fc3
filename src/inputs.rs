//! Resolving the inputs an experiment names — which trainer, which affordances — into the
//! values the engines use, with a record of where each came from for the manifests.

use crate::affordances::Affordances;
use crate::learned::{self, LearnedError};
use crate::mlp::Model;
use crate::params::Reading;
use crate::trainer::{Trainer, TrainerError};
use irlab_schemas::manifest::Provenance;
use std::path::PathBuf;

/// Which trainer an `irl` experiment uses.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TrainerChoice {
    /// The embedded default: trained on the spot with a fixed seed.
    Default,
    /// A file written by `irlab train-trainer`.
    File(PathBuf),
}

/// Which affordances `aff` and `irl` choose from.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum AffordanceChoice {
    /// The network trained on what classic-RL agents observed (the paper's method; default).
    Learned,
    /// The task's own rules.
    Oracle,
    /// A model file from `irlab train-affordances`.
    File(PathBuf),
}

impl AffordanceChoice {
    /// Parses `learned`, `oracle` or a model path (relative paths resolved against `base`).
    pub fn parse(text: &str, base: &std::path::Path) -> AffordanceChoice {
        match text {
            "learned" => AffordanceChoice::Learned,
            "oracle" => AffordanceChoice::Oracle,
            path => AffordanceChoice::File(base.join(path)),
        }
    }

    pub fn describe(&self) -> String {
        match self {
            AffordanceChoice::Learned => "learned".into(),
            AffordanceChoice::Oracle => "oracle".into(),
            AffordanceChoice::File(p) => p.display().to_string(),
        }
    }
}

/// Affordances with their provenance.
#[derive(Debug, Clone)]
pub struct ResolvedAffordances {
    pub affordances: Affordances,
    /// Short name recorded in trainer files (`oracle`, or `model:<checksum>`).
    pub name: String,
    /// Where they came from: the same text every time the same model is resolved, so that
    /// records made of it (a sweep's `manifest.toml`) do not change with the cache.
    pub provenance: Provenance,
    /// The model they were read from (`None` for the oracle), to be copied where a sweep pins
    /// its inputs.
    pub model: Option<Model>,
    /// How the model was had this time: trained now, or read from the cache.
    pub note: Option<&'static str>,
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
            model: None,
            note: None,
        }
    }

    /// The provenance with how the model was had this time, for the record of one run.
    pub fn provenance_noted(&self) -> Provenance {
        let mut p = self.provenance.clone();
        if let (Some(detail), Some(note)) = (&mut p.detail, self.note) {
            detail.push_str(&format!(" ({note})"));
        }
        p
    }
}

/// Turns a choice of affordances into masks, training or loading the model it names. Warns
/// when the model's masks differ from the task: the results will show the consequences.
pub fn resolve_affordances(choice: &AffordanceChoice) -> Result<ResolvedAffordances, LearnedError> {
    let mut note = None;
    let (model, source, detail) = match choice {
        AffordanceChoice::Oracle => return Ok(ResolvedAffordances::oracle()),
        AffordanceChoice::Learned => {
            let default = learned::default_model()?;
            note = Some(if default.trained {
                "trained now"
            } else {
                "from the cache"
            });
            let detail = format!(
                "default model {}, trained on {} pairs ({} of 360 covered) from the {}",
                default.path.display(),
                default.data.samples.len(),
                default.data.coverage(),
                default.data.source
            );
            (default.model, "learned".to_string(), detail)
        }
        AffordanceChoice::File(path) => {
            let model = Model::load(path)?;
            let detail = format!(
                "model file ({} encoding) trained on {} pairs, seed {}",
                model.encoding().name(),
                model.data_len(),
                model.config().seed
            );
            (model, path.display().to_string(), detail)
        }
    };
    let affordances = model.affordances();
    let (allowed_failing, forbidden_working) = affordances.disagreement_with_task();
    if allowed_failing + forbidden_working > 0 {
        tracing::warn!(
            model = %source,
            afforded_but_failing = allowed_failing,
            forbidden_but_working = forbidden_working,
            "the affordance model disagrees with the task: agents can fail where it affords a failing action, and episodes are truncated where it forbids the only way on"
        );
    }
    Ok(ResolvedAffordances {
        affordances,
        name: format!("model:{:08x}", model.checksum()),
        provenance: Provenance {
            source,
            checksum: Some(format!("{:08x}", model.checksum())),
            detail: Some(detail),
        },
        model: Some(model),
        note,
    })
}

/// A trainer with its provenance.
#[derive(Debug, Clone)]
pub struct ResolvedTrainer {
    pub trainer: Trainer,
    pub provenance: Provenance,
}

/// Loads or trains the trainer `choice` names; the default one is trained under `reading`.
pub fn resolve_trainer(
    choice: &TrainerChoice,
    affordances: &ResolvedAffordances,
    reading: Reading,
) -> Result<ResolvedTrainer, TrainerError> {
    let (trainer, source) = match choice {
        TrainerChoice::Default => (
            Trainer::default_for(affordances.affordances, &affordances.name, reading)?,
            "default".to_string(),
        ),
        TrainerChoice::File(path) => {
            let trainer = Trainer::load(path)?;
            // It solves the task by the task's rules (checked on load); it must with the
            // affordances it advises over too.
            trainer
                .check_solves(&affordances.affordances)
                .map_err(|problem| TrainerError::Unusable {
                    path: path.display().to_string(),
                    problem: format!("with the affordances {}, {problem}", affordances.name),
                })?;
            (trainer, path.display().to_string())
        }
    };
    let t = trainer.training();
    let detail = format!(
        "{} agent, run {} of seed {}, {} episodes, α {} γ {} ε {}, {} reading (Q0 < {}{}, {}), affordances {}",
        t.method,
        t.run,
        t.seed,
        t.episodes,
        t.alpha,
        t.gamma,
        t.epsilon,
        t.reading,
        t.q_init_max,
        t.failure_q
            .map_or(String::new(), |v| format!(", failure sets Q to {v}")),
        t.update,
        t.affordances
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
