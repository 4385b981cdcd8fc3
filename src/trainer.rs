//! The trainer of interactive RL: an `aff` agent trained for a while, then frozen (SPEC.md §2).
//! Training it, checking that its greedy policy solves the task in 15 actions, saving and loading
//! its Q-table, and turning the table into advice (Algorithm 4).

use crate::affordances::Affordances;
use crate::engine::{EpisodeRecord, Method, Sink, greedy, parallel};
use crate::fileformat::{self, FileError, Kind};
use crate::params::{ExperimentSpec, ParamError, Reading};
use crate::task::{self, ACTIONS, FINAL, REGULAR_STATES};
use irlab_schemas::files::{
    TRAINER_MAGIC, TRAINER_VERSION, TrainerFile, TrainerFileV1, TrainerTraining,
};
use std::path::Path;

const KIND: Kind = Kind {
    magic: TRAINER_MAGIC,
    version: TRAINER_VERSION,
    name: "trainer",
    // 368 values and a few names: about 1.6 KB.
    max_bytes: 1 << 16,
};
const KIND_V1: Kind = Kind { version: 1, ..KIND };

/// The seed of the embedded default trainer (used when an `irl` experiment names none).
pub const DEFAULT_SEED: u64 = 20_170_101;
/// Episodes the default trainer is trained for, as in the paper.
pub const DEFAULT_EPISODES: u32 = 1000;
/// Length of the shortest solution; the trainer's greedy policy must match it.
pub const SHORTEST_SOLUTION: u32 = 15;

/// A frozen trainer Q-table with its provenance.
#[derive(Debug, Clone, PartialEq)]
pub struct Trainer {
    q: Vec<f32>,
    training: TrainerTraining,
    checksum: u32,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainerError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error("{path} holds a table of {states} states × {actions} actions; a trainer has 46 × 8")]
    Shape {
        path: String,
        states: u32,
        actions: u32,
    },
    #[error("{0}")]
    Params(#[from] ParamError),
    #[error(
        "the trained agent (seed {seed}, {episodes} episodes) is not a usable trainer: {problem}; train longer (--episodes) or with another --seed"
    )]
    NotSolved {
        seed: u64,
        episodes: u32,
        problem: String,
    },
    #[error(
        "{path} holds no usable trainer: {problem}; a trainer's greedy policy over the afforded actions completes the task in the shortest {SHORTEST_SOLUTION} actions"
    )]
    Unusable { path: String, problem: String },
    #[error("cannot write {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
}

struct FinalTable(Vec<f32>);

impl Sink for FinalTable {
    fn episode(&mut self, _run: u64, _episode: u32, _record: EpisodeRecord) {}
    fn run_finished(&mut self, _run: u64, q: &[f32]) {
        self.0 = q.to_vec();
    }
    fn wants_tables(&self) -> bool {
        true
    }
}

impl Trainer {
    /// Trains run 0 of an `aff` experiment with these parameters and checks its greedy policy.
    pub fn train(
        affordances: Affordances,
        affordances_name: &str,
        spec: &ExperimentSpec,
    ) -> Result<Trainer, TrainerError> {
        let spec = ExperimentSpec {
            method: Method::Aff,
            ..spec.clone()
        };
        let exp = spec.build(affordances, None)?;
        let mut table = FinalTable(Vec::new());
        parallel::run_serial(&exp, 0..1, &mut table);
        let rules = spec.rules();
        let training = TrainerTraining {
            method: Method::Aff.name().into(),
            episodes: spec.episodes,
            seed: spec.seed,
            run: 0,
            alpha: spec.alpha,
            gamma: spec.gamma,
            epsilon: spec.epsilon,
            max_steps: spec.max_steps,
            affordances: affordances_name.into(),
            reading: spec.reading.name().into(),
            q_init_max: rules.q_init_max,
            failure_q: rules.failure_q,
            update: rules.update.name().into(),
        };
        let trainer = Trainer::from_parts(table.0, training);
        if let Err(problem) = trainer.check_solves(&affordances) {
            return Err(TrainerError::NotSolved {
                seed: spec.seed,
                episodes: spec.episodes,
                problem,
            });
        }
        Ok(trainer)
    }

    /// The embedded default trainer for these affordances, trained under `reading`.
    pub fn default_for(
        affordances: Affordances,
        affordances_name: &str,
        reading: Reading,
    ) -> Result<Trainer, TrainerError> {
        let spec = ExperimentSpec {
            episodes: DEFAULT_EPISODES,
            seed: DEFAULT_SEED,
            reading,
            ..ExperimentSpec::default()
        };
        Trainer::train(affordances, affordances_name, &spec)
    }

    fn from_parts(q: Vec<f32>, training: TrainerTraining) -> Trainer {
        let mut trainer = Trainer {
            q,
            training,
            checksum: 0,
        };
        trainer.checksum = fileformat::checksum_of_image(&trainer.encode());
        trainer
    }

    /// Q(s, a) of the 46 regular states, row-major.
    pub fn q(&self) -> &[f32] {
        &self.q
    }

    pub fn training(&self) -> &TrainerTraining {
        &self.training
    }

    /// CRC-32 of the file body: identifies the trainer in manifests.
    pub fn checksum(&self) -> u32 {
        self.checksum
    }

    /// Follows the greedy policy over A_s from the initial state; `Ok` iff every value is
    /// finite and the policy reaches the final state in exactly the shortest number of actions.
    pub fn check_solves(&self, affordances: &Affordances) -> Result<(), String> {
        check_table(&self.q, affordances)
    }

    fn encode(&self) -> Vec<u8> {
        fileformat::encode(
            KIND,
            &TrainerFile {
                states: REGULAR_STATES as u32,
                actions: ACTIONS as u32,
                training: self.training.clone(),
                q: self.q.clone(),
            },
        )
    }

    /// Writes the trainer file atomically (temporary name, then rename).
    pub fn save(&self, path: &Path) -> Result<(), TrainerError> {
        crate::output::write_atomic(path, &self.encode()).map_err(|source| TrainerError::Write {
            path: path.display().to_string(),
            source,
        })
    }

    /// Reads a trainer file and checks what it holds: the shape, and a table that solves the
    /// task by its own rules (`check_table` with the task's affordances). Every command that
    /// takes a trainer file loads it here.
    pub fn load(path: &Path) -> Result<Trainer, TrainerError> {
        let (file, checksum): (TrainerFile, u32) = match fileformat::read(KIND, path) {
            Err(FileError::Version { found: 1, .. }) => {
                let (old, checksum): (TrainerFileV1, u32) = fileformat::read(KIND_V1, path)?;
                (upgrade(old), checksum)
            }
            other => other?,
        };
        if file.states != REGULAR_STATES as u32
            || file.actions != ACTIONS as u32
            || file.q.len() != REGULAR_STATES * ACTIONS
        {
            return Err(TrainerError::Shape {
                path: path.display().to_string(),
                states: file.states,
                actions: file.actions,
            });
        }
        check_table(&file.q, &Affordances::oracle()).map_err(|problem| TrainerError::Unusable {
            path: path.display().to_string(),
            problem,
        })?;
        Ok(Trainer {
            q: file.q,
            training: file.training,
            checksum,
        })
    }
}

/// Checks a trainer table (46 × 8, row-major) for use with `affordances`: every value finite,
/// and the greedy policy over A_s goes from the initial state to the final one in exactly the
/// shortest number of actions. The error completes "the trainer is not usable: …".
pub fn check_table(q: &[f32], affordances: &Affordances) -> Result<(), String> {
    if q.len() != REGULAR_STATES * ACTIONS {
        return Err(format!(
            "its table has {} values, not {REGULAR_STATES} × {ACTIONS}",
            q.len()
        ));
    }
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(format!(
            "its table holds Q(state {}, action {}) = {}, not a finite number",
            i / ACTIONS,
            i % ACTIONS,
            q[i]
        ));
    }
    let mut state = task::INITIAL;
    let mut path = Vec::new();
    while state != FINAL {
        if path.len() as u32 >= SHORTEST_SOLUTION {
            return Err(format!(
                "its greedy policy does not reach the final state within {SHORTEST_SOLUTION} actions ({})",
                names(&path)
            ));
        }
        let s = state as usize;
        let action = greedy(&q[s * ACTIONS..(s + 1) * ACTIONS], affordances.mask(state));
        path.push(action);
        state = task::next_state(state, action);
        if state == task::FAILED {
            return Err(format!(
                "its greedy policy fails after {} actions ({})",
                path.len(),
                names(&path)
            ));
        }
    }
    Ok(())
}

/// A version 1 trainer file: trained before other readings existed, so under the text's rules.
fn upgrade(old: TrainerFileV1) -> TrainerFile {
    let t = old.training;
    let rules = Reading::Text.rules();
    TrainerFile {
        states: old.states,
        actions: old.actions,
        training: TrainerTraining {
            method: t.method,
            episodes: t.episodes,
            seed: t.seed,
            run: t.run,
            alpha: t.alpha,
            gamma: t.gamma,
            epsilon: t.epsilon,
            max_steps: t.max_steps,
            affordances: t.affordances,
            reading: Reading::Text.name().into(),
            q_init_max: rules.q_init_max,
            failure_q: None,
            update: rules.update.name().into(),
        },
        q: old.q,
    }
}

fn names(actions: &[u8]) -> String {
    actions
        .iter()
        .map(|&a| task::Action::ALL[a as usize].name())
        .collect::<Vec<_>>()
        .join(", ")
}

pub use crate::engine::teach::{AdvicePolicy, best_and_worst};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_trainer_solves_the_task_in_fifteen_actions() {
        let trainer = Trainer::default_for(Affordances::oracle(), "oracle", Reading::Text).unwrap();
        trainer.check_solves(&Affordances::oracle()).unwrap();
    }

    #[test]
    fn an_untrained_agent_is_refused_with_a_clear_message() {
        let spec = ExperimentSpec {
            episodes: 1,
            seed: 3,
            ..ExperimentSpec::default()
        };
        let err = Trainer::train(Affordances::oracle(), "oracle", &spec).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("greedy policy"), "{msg}");
        assert!(msg.contains("--episodes"), "{msg}");
    }

    #[test]
    fn save_and_load_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.bin");
        let trainer = Trainer::default_for(Affordances::oracle(), "oracle", Reading::Text).unwrap();
        trainer.save(&path).unwrap();
        let back = Trainer::load(&path).unwrap();
        assert_eq!(back, trainer);
    }
}
