//! A trained affordance network with its provenance (training configuration, data-set size and
//! checksum), saved in and loaded from an `IRLMODEL` file.

use super::network::{ACTIVATIONS, ENCODING, LAYERS, Network, PARAMETERS};
use super::train::{TrainConfig, TrainError, TrainReport, train};
use super::{Sample, data_checksum};
use crate::affordances::Affordances;
use crate::fileformat::{self, FileError, Kind};
use irlab_schemas::files::{MODEL_MAGIC, MODEL_VERSION, ModelFile, ModelTraining};
use std::path::Path;

const KIND: Kind = Kind {
    magic: MODEL_MAGIC,
    version: MODEL_VERSION,
    name: "affordance model",
    // 845 weights and the training record: about 7 KB.
    max_bytes: 1 << 16,
};

/// A trained network and how it came about.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    network: Network,
    config: TrainConfig,
    attempts_used: u32,
    iterations: u32,
    final_mse: f64,
    data_len: u32,
    data_checksum: u32,
    checksum: u32,
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error(
        "{path} holds a network with layers {layers:?} and activations {activations:?}; irlab's affordance network has layers {LAYERS:?} and activations {ACTIVATIONS:?}"
    )]
    Architecture {
        path: String,
        layers: Vec<u32>,
        activations: Vec<String>,
    },
    #[error(
        "{path} encodes its inputs as \"{found}\"; irlab's affordance network reads \"{ENCODING}\""
    )]
    Encoding { path: String, found: String },
    #[error("{path} holds {found} weights; the affordance network has {PARAMETERS}")]
    WeightCount { path: String, found: usize },
    #[error("{path} is corrupted: weight {index} is {value}")]
    NonFiniteWeight {
        path: String,
        index: usize,
        value: f64,
    },
    #[error("{path} is corrupted: its training record {detail}")]
    Record { path: String, detail: String },
    #[error("cannot write {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
}

impl Model {
    /// Trains a network on `samples` and records how.
    pub fn train(
        samples: &[Sample],
        config: &TrainConfig,
    ) -> Result<(Model, TrainReport), TrainError> {
        let (network, report) = train(samples, config)?;
        Ok((Model::new(network, config, &report, samples), report))
    }

    /// The model of a network trained on `samples` with `config`, as `report` says.
    pub fn new(
        network: Network,
        config: &TrainConfig,
        report: &TrainReport,
        samples: &[Sample],
    ) -> Model {
        let mut model = Model {
            network,
            config: *config,
            attempts_used: report.attempts.len() as u32,
            iterations: report.iterations(),
            final_mse: report.final_mse(),
            data_len: samples.len() as u32,
            data_checksum: data_checksum(samples),
            checksum: 0,
        };
        model.checksum = fileformat::checksum_of_image(&model.encode());
        model
    }

    pub fn network(&self) -> &Network {
        &self.network
    }

    /// The predicted affordances, as the engines read them.
    pub fn affordances(&self) -> Affordances {
        Affordances::from_masks(self.network.affordance_masks())
    }

    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// Attempts training used; the network is the last one's.
    pub fn attempts_used(&self) -> u32 {
        self.attempts_used
    }

    /// Iterations of the attempt that produced the network.
    pub fn iterations(&self) -> u32 {
        self.iterations
    }

    /// Mean squared error on the training samples.
    pub fn final_mse(&self) -> f64 {
        self.final_mse
    }

    /// Number of samples trained on.
    pub fn data_len(&self) -> u32 {
        self.data_len
    }

    /// `mlp::data_checksum` of the samples trained on.
    pub fn data_checksum(&self) -> u32 {
        self.data_checksum
    }

    /// CRC-32 of the file body: identifies the model in manifests.
    pub fn checksum(&self) -> u32 {
        self.checksum
    }

    fn to_file(&self) -> ModelFile {
        let c = &self.config;
        ModelFile {
            layers: LAYERS.iter().map(|&n| n as u32).collect(),
            activations: ACTIVATIONS.iter().map(|a| a.to_string()).collect(),
            encoding: ENCODING.into(),
            training: ModelTraining {
                seed: c.seed,
                max_iterations: c.max_iterations,
                target_mse: c.target_mse,
                mu_initial: c.mu_initial,
                mu_decrease: c.mu_decrease,
                mu_increase: c.mu_increase,
                mu_max: c.mu_max,
                max_attempts: c.max_attempts,
                attempts_used: self.attempts_used,
                iterations: self.iterations,
                final_mse: self.final_mse,
            },
            data_len: self.data_len,
            data_checksum: self.data_checksum,
            weights: self.network.weights().to_vec(),
        }
    }

    fn encode(&self) -> Vec<u8> {
        fileformat::encode(KIND, &self.to_file())
    }

    /// Writes the model file atomically (temporary name, then rename).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        crate::output::write_atomic(path, &self.encode()).map_err(|source| ModelError::Write {
            path: path.display().to_string(),
            source,
        })
    }

    /// Reads a model file; refuses one whose network is not irlab's affordance network.
    pub fn load(path: &Path) -> Result<Model, ModelError> {
        let (file, checksum): (ModelFile, u32) = fileformat::read(KIND, path)?;
        let shown = path.display().to_string();
        let layers_match = file.layers.iter().map(|&n| n as usize).eq(LAYERS);
        if !layers_match || !file.activations.iter().eq(ACTIVATIONS.iter()) {
            return Err(ModelError::Architecture {
                path: shown,
                layers: file.layers,
                activations: file.activations,
            });
        }
        if file.encoding != ENCODING {
            return Err(ModelError::Encoding {
                path: shown,
                found: file.encoding,
            });
        }
        if let Some((index, &value)) = file
            .weights
            .iter()
            .enumerate()
            .find(|(_, w)| !w.is_finite())
        {
            return Err(ModelError::NonFiniteWeight {
                path: shown,
                index,
                value,
            });
        }
        let found = file.weights.len();
        let t = file.training;
        if let Some(detail) = record_problem(&t, file.data_len) {
            return Err(ModelError::Record {
                path: shown,
                detail,
            });
        }
        let network = Network::from_weights(file.weights)
            .ok_or(ModelError::WeightCount { path: shown, found })?;
        Ok(Model {
            network,
            config: TrainConfig {
                seed: t.seed,
                max_iterations: t.max_iterations,
                target_mse: t.target_mse,
                mu_initial: t.mu_initial,
                mu_decrease: t.mu_decrease,
                mu_increase: t.mu_increase,
                mu_max: t.mu_max,
                max_attempts: t.max_attempts,
            },
            attempts_used: t.attempts_used,
            iterations: t.iterations,
            final_mse: t.final_mse,
            data_len: file.data_len,
            data_checksum: file.data_checksum,
            checksum,
        })
    }
}

/// What is wrong with a model file's account of its training, if anything: the counts must fit
/// together and the numbers be numbers, or the file is not what it claims to be.
fn record_problem(t: &ModelTraining, data_len: u32) -> Option<String> {
    let pairs = crate::task::PAIRS as u32;
    let numbers = [
        ("target_mse", t.target_mse),
        ("mu_initial", t.mu_initial),
        ("mu_decrease", t.mu_decrease),
        ("mu_increase", t.mu_increase),
        ("final_mse", t.final_mse),
    ];
    if let Some((name, v)) = numbers.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
        return Some(format!("gives {name} = {v}, not a non-negative number"));
    }
    if t.mu_max.is_nan() || t.mu_max < 0.0 {
        return Some(format!(
            "gives mu_max = {}, not a non-negative number",
            t.mu_max
        ));
    }
    if data_len == 0 || data_len > pairs {
        return Some(format!(
            "counts {data_len} training pairs; the task has 1 to {pairs}"
        ));
    }
    if t.attempts_used == 0 || t.attempts_used > t.max_attempts {
        return Some(format!(
            "counts {} attempts of at most {}",
            t.attempts_used, t.max_attempts
        ));
    }
    if t.iterations > t.max_iterations {
        return Some(format!(
            "counts {} iterations of at most {}",
            t.iterations, t.max_iterations
        ));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::task_samples;

    /// A model trained on the first 16 pairs: quick, and a real training's provenance.
    fn small_model() -> Model {
        let samples = &task_samples()[..16];
        Model::train(samples, &TrainConfig::default()).unwrap().0
    }

    fn write_file(path: &Path, kind: Kind, file: &ModelFile) {
        std::fs::write(path, fileformat::encode(kind, file)).unwrap();
    }

    #[test]
    fn save_and_load_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.irlmodel");
        let model = small_model();
        model.save(&path).unwrap();
        let back = Model::load(&path).unwrap();
        assert_eq!(back, model);
        assert_eq!(back.checksum(), model.checksum());
        assert_eq!(back.data_len(), 16);
        assert_eq!(back.data_checksum(), data_checksum(&task_samples()[..16]));
        assert_eq!(
            back.network().affordance_masks(),
            model.network().affordance_masks()
        );
    }

    #[test]
    fn damaged_and_foreign_files_are_refused_with_clear_messages() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.irlmodel");
        let model = small_model();
        model.save(&path).unwrap();
        let image = std::fs::read(&path).unwrap();
        let load_bytes = |bytes: &[u8]| {
            std::fs::write(&path, bytes).unwrap();
            Model::load(&path).unwrap_err().to_string()
        };

        for cut in [4, 20, image.len() / 2, image.len() - 1] {
            let msg = load_bytes(&image[..cut]);
            assert!(
                msg.contains("truncated") || msg.contains("not an irlab"),
                "cut {cut}: {msg}"
            );
        }
        let msg = load_bytes(&image[..image.len() / 2]);
        assert!(msg.contains("truncated"), "{msg}");

        let mut corrupted = image.clone();
        corrupted[image.len() / 2] ^= 0x10;
        let msg = load_bytes(&corrupted);
        assert!(
            msg.contains("corrupted") && msg.contains("checksum"),
            "{msg}"
        );

        let newer = Kind {
            version: MODEL_VERSION + 1,
            ..KIND
        };
        write_file(&path, newer, &model.to_file());
        let msg = Model::load(&path).unwrap_err().to_string();
        assert!(
            msg.contains("version 2") && msg.contains("reads version 1"),
            "{msg}"
        );

        let trainer = Kind {
            magic: irlab_schemas::files::TRAINER_MAGIC,
            ..KIND
        };
        write_file(&path, trainer, &model.to_file());
        let msg = Model::load(&path).unwrap_err().to_string();
        assert!(msg.contains("not an irlab affordance model file"), "{msg}");

        let mut wider = model.to_file();
        wider.layers = vec![9, 40, 8, 1];
        write_file(&path, KIND, &wider);
        let msg = Model::load(&path).unwrap_err().to_string();
        assert!(
            msg.contains("[9, 40, 8, 1]") && msg.contains("[9, 46, 8, 1]"),
            "{msg}"
        );

        let mut tanh = model.to_file();
        tanh.activations[0] = "tanh".into();
        write_file(&path, KIND, &tanh);
        let msg = Model::load(&path).unwrap_err().to_string();
        assert!(msg.contains("tanh") && msg.contains("logistic"), "{msg}");

        let mut scaled = model.to_file();
        scaled.encoding = "state: one input scaled to [0, 1]".into();
        write_file(&path, KIND, &scaled);
        let msg = Model::load(&path).unwrap_err().to_string();
        assert!(msg.contains("scaled") && msg.contains("6 bits"), "{msg}");

        let mut short = model.to_file();
        short.weights.pop();
        write_file(&path, KIND, &short);
        let msg = Model::load(&path).unwrap_err().to_string();
        assert!(msg.contains("844 weights"), "{msg}");

        let mut nan = model.to_file();
        nan.weights[7] = f64::NAN;
        write_file(&path, KIND, &nan);
        let msg = Model::load(&path).unwrap_err().to_string();
        assert!(msg.contains("weight 7"), "{msg}");

        let mut pairs = model.to_file();
        pairs.data_len = 361;
        write_file(&path, KIND, &pairs);
        let msg = Model::load(&path).unwrap_err().to_string();
        assert!(msg.contains("361 training pairs"), "{msg}");

        let mut mse = model.to_file();
        mse.training.final_mse = f64::NAN;
        write_file(&path, KIND, &mse);
        let msg = Model::load(&path).unwrap_err().to_string();
        assert!(msg.contains("final_mse = NaN"), "{msg}");
    }
}
