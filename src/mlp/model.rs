//! A trained affordance network with its provenance (training configuration, data-set size and
//! checksum), saved in and loaded from an `IRLMODEL` file.

use super::network::{Activation, Encoding, Layout, Network, parameters_of};
use super::train::{TrainConfig, TrainError, TrainReport, train};
use super::{Sample, data_checksum};
use crate::affordances::Affordances;
use crate::fileformat::{self, FileError, Kind};
use crate::task::PAIRS;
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

/// The encodings irlab reads, for messages: `binary ("…"), scaled ("…")`.
fn known_encodings() -> String {
    Encoding::ALL
        .iter()
        .map(|e| format!("{} (\"{}\")", e.name(), e.description()))
        .collect::<Vec<_>>()
        .join(", ")
}

fn activation_names(activations: &[Activation]) -> Vec<&'static str> {
    activations.iter().map(|a| a.name()).collect()
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error(
        "{path} encodes its inputs as \"{found}\", an encoding irlab does not know; it reads {}",
        known_encodings()
    )]
    Encoding { path: String, found: String },
    #[error(
        "{path} is inconsistent: layer {layer} has activation \"{found}\", which irlab does not know; it knows {:?}", Activation::ALL.map(Activation::name)
    )]
    UnknownActivation {
        path: String,
        layer: usize,
        found: String,
    },
    #[error(
        "{path} is inconsistent: it lists {layers} layers (inputs first) and {activations} activations; a network of n layers has n - 1"
    )]
    LayerCount {
        path: String,
        layers: usize,
        activations: usize,
    },
    #[error(
        "{path} is inconsistent: layers {layers:?} have {} weights and biases, the file holds {found}", expected.map_or("more than 2^64".to_string(), |n| n.to_string())
    )]
    WeightCount {
        path: String,
        layers: Vec<u32>,
        expected: Option<u64>,
        found: usize,
    },
    #[error(
        "{path} holds a network with layers {layers:?} and activations {activations:?}; irlab's {} affordance network has layers {:?} and activations {:?}", encoding.name(), encoding.layout().units(), activation_names(&encoding.layout().activations())
    )]
    Architecture {
        path: String,
        encoding: Encoding,
        layers: Vec<u32>,
        activations: Vec<String>,
    },
    #[error("{path} is inconsistent: weight {index} is {value}, not a finite number")]
    NonFiniteWeight {
        path: String,
        index: usize,
        value: f64,
    },
    #[error("{path} is inconsistent: its training record says {detail}")]
    Training { path: String, detail: String },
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
        debug_assert_eq!(network.encoding(), config.encoding);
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

    pub fn encoding(&self) -> Encoding {
        self.network.encoding()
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

    /// Mean squared error on the training samples, in states².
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
        let layout = self.network.layout();
        ModelFile {
            layers: layout.units().iter().map(|&n| n as u32).collect(),
            activations: layout
                .activations()
                .iter()
                .map(|a| a.name().into())
                .collect(),
            encoding: self.network.encoding().description().into(),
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

    /// Reads a model file. Refuses one whose content is inconsistent (an unknown encoding or
    /// activation, a weight count that does not match its layers, a non-finite weight, a
    /// training record that no training gives) or whose network is not the one its encoding
    /// feeds, each with its own message.
    pub fn load(path: &Path) -> Result<Model, ModelError> {
        let (file, checksum): (ModelFile, u32) = fileformat::read(KIND, path)?;
        let shown = || path.display().to_string();
        let encoding =
            Encoding::from_description(&file.encoding).ok_or_else(|| ModelError::Encoding {
                path: shown(),
                found: file.encoding.clone(),
            })?;
        let activations = file
            .activations
            .iter()
            .enumerate()
            .map(|(i, name)| {
                Activation::from_name(name).ok_or_else(|| ModelError::UnknownActivation {
                    path: shown(),
                    layer: i + 1,
                    found: name.clone(),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        if file.layers.len() < 2 || activations.len() != file.layers.len() - 1 {
            return Err(ModelError::LayerCount {
                path: shown(),
                layers: file.layers.len(),
                activations: activations.len(),
            });
        }
        let expected = parameters_of(&file.layers);
        if expected != Some(file.weights.len() as u64) {
            return Err(ModelError::WeightCount {
                path: shown(),
                layers: file.layers,
                expected,
                found: file.weights.len(),
            });
        }
        let layout: Layout = encoding.layout();
        let layers_match = file.layers.iter().map(|&n| n as usize).eq(layout.units());
        if !layers_match || activations != layout.activations() {
            return Err(ModelError::Architecture {
                path: shown(),
                encoding,
                layers: file.layers,
                activations: file.activations,
            });
        }
        if let Some((index, &value)) = file
            .weights
            .iter()
            .enumerate()
            .find(|(_, w)| !w.is_finite())
        {
            return Err(ModelError::NonFiniteWeight {
                path: shown(),
                index,
                value,
            });
        }
        let t = file.training;
        let config = TrainConfig {
            encoding,
            seed: t.seed,
            max_iterations: t.max_iterations,
            target_mse: t.target_mse,
            mu_initial: t.mu_initial,
            mu_decrease: t.mu_decrease,
            mu_increase: t.mu_increase,
            mu_max: t.mu_max,
            max_attempts: t.max_attempts,
        };
        let training = |detail: String| ModelError::Training {
            path: shown(),
            detail,
        };
        if let Err(TrainError::InvalidConfig(e)) = config.validate() {
            return Err(training(format!("it was trained with {e}")));
        }
        if !(1..=t.max_attempts).contains(&t.attempts_used) {
            return Err(training(format!(
                "{} attempts were used of {} allowed",
                t.attempts_used, t.max_attempts
            )));
        }
        if t.iterations > t.max_iterations {
            return Err(training(format!(
                "{} iterations were taken with a limit of {}",
                t.iterations, t.max_iterations
            )));
        }
        if !(t.final_mse.is_finite() && t.final_mse >= 0.0) {
            return Err(training(format!(
                "a final mean squared error of {}",
                t.final_mse
            )));
        }
        if !(1..=PAIRS as u32).contains(&file.data_len) {
            return Err(training(format!(
                "{} training pairs; there are 1 to {PAIRS} distinct pairs",
                file.data_len
            )));
        }
        let network = Network::from_weights(encoding, file.weights)
            .expect("the weight count was checked against the encoding's layout");
        Ok(Model {
            network,
            config,
            attempts_used: t.attempts_used,
            iterations: t.iterations,
            final_mse: t.final_mse,
            data_len: file.data_len,
            data_checksum: file.data_checksum,
            checksum,
        })
    }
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
    fn scaled_models_round_trip_and_record_their_encoding() {
        let samples = &task_samples()[..16];
        let config = TrainConfig::for_encoding(Encoding::Scaled);
        let (model, _) = Model::train(samples, &config).unwrap();
        assert_eq!(model.encoding(), Encoding::Scaled);
        assert_eq!(model.network().wrong_pairs(samples), 0);
        let file = model.to_file();
        assert_eq!(file.layers, [2, 46, 8, 1]);
        assert_eq!(file.activations, ["tanh", "tanh", "linear"]);
        assert_eq!(file.encoding, Encoding::Scaled.description());
        assert_eq!(file.weights.len(), 523);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.irlmodel");
        model.save(&path).unwrap();
        let back = Model::load(&path).unwrap();
        assert_eq!(back, model);
        assert_eq!(back.config().encoding, Encoding::Scaled);
        assert_eq!(back.affordances(), model.affordances());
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

        let refused = |file: &ModelFile| {
            write_file(&path, KIND, file);
            Model::load(&path).unwrap_err().to_string()
        };

        let mut wider = model.to_file();
        wider.layers = vec![9, 40, 8, 1];
        let msg = refused(&wider);
        assert!(
            msg.contains("inconsistent")
                && msg.contains("[9, 40, 8, 1] have 737 weights")
                && msg.contains("holds 845"),
            "{msg}"
        );
        wider.weights.truncate(737);
        let msg = refused(&wider);
        assert!(
            msg.contains("[9, 40, 8, 1]")
                && msg.contains("binary affordance network has layers [9, 46, 8, 1]"),
            "{msg}"
        );

        let mut huge = model.to_file();
        huge.layers = vec![u32::MAX; 5];
        huge.activations = vec!["tanh".into(); 4];
        let msg = refused(&huge);
        assert!(msg.contains("more than 2^64 weights"), "{msg}");

        let mut tanh = model.to_file();
        tanh.activations[0] = "tanh".into();
        let msg = refused(&tanh);
        assert!(
            msg.contains("\"tanh\", \"logistic\", \"linear\"")
                && msg.contains("\"logistic\", \"logistic\", \"linear\""),
            "{msg}"
        );

        let mut relu = model.to_file();
        relu.activations[1] = "relu".into();
        let msg = refused(&relu);
        assert!(
            msg.contains("layer 2 has activation \"relu\"") && msg.contains("does not know"),
            "{msg}"
        );

        let mut missing = model.to_file();
        missing.activations.pop();
        let msg = refused(&missing);
        assert!(
            msg.contains("4 layers") && msg.contains("2 activations"),
            "{msg}"
        );

        let mut scaled = model.to_file();
        scaled.encoding = "state: one input scaled to [0, 1]".into();
        let msg = refused(&scaled);
        assert!(
            msg.contains("an encoding irlab does not know")
                && msg.contains("binary (\"inputs 0-5")
                && msg.contains("scaled (\"input 0"),
            "{msg}"
        );

        // A binary network's weights under the scaled encoding's name: the layout tells.
        let mut renamed = model.to_file();
        renamed.encoding = Encoding::Scaled.description().into();
        let msg = refused(&renamed);
        assert!(
            msg.contains("scaled affordance network has layers [2, 46, 8, 1]")
                && msg.contains("[\"tanh\", \"tanh\", \"linear\"]"),
            "{msg}"
        );

        let mut short = model.to_file();
        short.weights.pop();
        let msg = refused(&short);
        assert!(
            msg.contains("have 845 weights") && msg.contains("holds 844"),
            "{msg}"
        );

        for (index, value) in [(7, f64::NAN), (844, f64::INFINITY)] {
            let mut bad = model.to_file();
            bad.weights[index] = value;
            let msg = refused(&bad);
            assert!(
                msg.contains(&format!("weight {index} is {value}, not a finite number")),
                "{msg}"
            );
        }

        /// Damages the training record or the data-set size of a file.
        type Damage = fn(&mut ModelTraining, &mut u32);
        let cases: [(Damage, &str); 6] = [
            (|t, _| t.mu_max = f64::INFINITY, "mu_max = inf"),
            (|t, _| t.max_attempts = 0, "max_attempts = 0"),
            (|t, _| t.attempts_used = 9, "9 attempts were used of 5"),
            (
                |t, _| t.iterations = 2001,
                "2001 iterations were taken with a limit of 2000",
            ),
            (
                |t, _| t.final_mse = f64::NAN,
                "final mean squared error of NaN",
            ),
            (|_, data_len| *data_len = 361, "361 training pairs"),
        ];
        for (damage, expected) in cases {
            let mut bad = model.to_file();
            damage(&mut bad.training, &mut bad.data_len);
            let msg = refused(&bad);
            assert!(
                msg.contains("its training record says") && msg.contains(expected),
                "{expected}: {msg}"
            );
        }
    }
}
