//! Learned affordances end to end (SPEC.md §3): collecting the (state, action, effect) triples
//! that exploring classic-RL agents observe, keeping them as a data set, training the network on
//! them, judging the model against the task, and the cached default model that `aff` and `irl`
//! use unless told otherwise.

use crate::affordances::Affordances;
use crate::engine::{EpisodeRecord, Method, Sink, reference};
use crate::fileformat::{self, FileError, Kind};
use crate::mlp::{Model, ModelError, Sample, TrainConfig, TrainError, TrainReport};
use crate::params::ExperimentSpec;
use crate::task::{self, ACTING_STATES, ACTIONS, PAIRS};
use irlab_schemas::files::{DATA_MAGIC, DATA_VERSION, DataFile};
use std::path::{Path, PathBuf};

const DATA_KIND: Kind = Kind {
    magic: DATA_MAGIC,
    version: DATA_VERSION,
    name: "affordance data",
    // At most 360 triples and a description: a few KB.
    max_bytes: 1 << 16,
};

/// Which classic-RL experiment the triples come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Collection {
    pub runs: u64,
    pub episodes: u32,
    pub seed: u64,
}

impl Default for Collection {
    /// The paper's `rl` experiment: 100 runs × 1000 episodes.
    fn default() -> Collection {
        Collection {
            runs: 100,
            episodes: 1000,
            seed: 1,
        }
    }
}

impl Collection {
    pub fn describe(&self) -> String {
        format!(
            "rl experiment, {} runs × {} episodes, seed {}",
            self.runs, self.episodes, self.seed
        )
    }
}

/// Observed triples, each (state, action) pair once, in state-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct DataSet {
    pub source: String,
    pub samples: Vec<Sample>,
}

struct Nothing;

impl Sink for Nothing {
    fn episode(&mut self, _run: u64, _episode: u32, _record: EpisodeRecord) {}
}

#[derive(Debug, thiserror::Error)]
pub enum LearnedError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error("{path} holds a malformed data set: {detail}")]
    Data { path: String, detail: String },
    #[error("cannot write {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
}

impl DataSet {
    /// Runs the classic-RL experiment and keeps every pair any agent tried, with its effect.
    pub fn collect(collection: &Collection) -> DataSet {
        let exp = ExperimentSpec {
            method: Method::Rl,
            episodes: collection.episodes,
            seed: collection.seed,
            ..ExperimentSpec::default()
        }
        .build(Affordances::oracle(), None)
        .expect("the default rl experiment is valid");
        // Runs are independent: every core takes its share and the pairs seen are merged.
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()) as u64;
        let seen_by = |first: u64| {
            let mut seen = [false; PAIRS];
            for run in (first..collection.runs).step_by(threads as usize) {
                reference::run_observed(&exp, run, &mut Nothing, &mut |s, a, _| {
                    seen[s as usize * ACTIONS + a as usize] = true;
                });
            }
            seen
        };
        let parts: Vec<[bool; PAIRS]> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|first| scope.spawn(move || seen_by(first)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("collecting does not panic"))
                .collect()
        });
        let seen: Vec<bool> = (0..PAIRS).map(|i| parts.iter().any(|p| p[i])).collect();
        let samples = (0..PAIRS)
            .filter(|&i| seen[i])
            .map(|i| Sample::from_task((i / ACTIONS) as u8, (i % ACTIONS) as u8))
            .collect();
        DataSet {
            source: collection.describe(),
            samples,
        }
    }

    /// (state, action) pairs covered, of 360.
    pub fn coverage(&self) -> usize {
        self.samples.len()
    }

    pub fn save(&self, path: &Path) -> Result<(), LearnedError> {
        let file = DataFile {
            source: self.source.clone(),
            samples: self
                .samples
                .iter()
                .map(|s| [s.state as i16, s.action as i16, s.effect as i16])
                .collect(),
        };
        crate::output::write_atomic(path, &fileformat::encode(DATA_KIND, &file)).map_err(|source| {
            LearnedError::Write {
                path: path.display().to_string(),
                source,
            }
        })
    }

    pub fn load(path: &Path) -> Result<DataSet, LearnedError> {
        let (file, _): (DataFile, u32) = fileformat::read(DATA_KIND, path)?;
        let shown = path.display().to_string();
        let mut samples = Vec::with_capacity(file.samples.len());
        for (i, [s, a, e]) in file.samples.into_iter().enumerate() {
            let fits = (0..ACTING_STATES as i16).contains(&s)
                && (0..ACTIONS as i16).contains(&a)
                && (-1..=task::FINAL as i16).contains(&e);
            if !fits {
                return Err(LearnedError::Data {
                    path: shown,
                    detail: format!("sample {i} is ({s}, {a}, {e}), not a triple of the task"),
                });
            }
            samples.push(Sample {
                state: s as u8,
                action: a as u8,
                effect: e as i8,
            });
        }
        crate::mlp::train::check_samples(&samples).map_err(|e| LearnedError::Data {
            path: shown,
            detail: e.to_string(),
        })?;
        Ok(DataSet {
            source: file.source,
            samples,
        })
    }
}

/// How a model does against the task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Accuracy {
    /// Training pairs with exactly the right prediction (feasibility and next state).
    pub training_correct: usize,
    pub training_total: usize,
    /// Pairs not in the data set predicted right.
    pub unseen_correct: usize,
    pub unseen_total: usize,
    /// Pairs predicted afforded that fail in the task: the agent can fail there.
    pub falsely_afforded: usize,
    /// Pairs predicted failing that are afforded in the task: choices the agent never has.
    pub falsely_forbidden: usize,
}

/// Compares a model's predictions with the task's truth on every pair.
pub fn accuracy(model: &Model, data: &DataSet) -> Accuracy {
    let mut trained = [false; PAIRS];
    for s in &data.samples {
        trained[s.state as usize * ACTIONS + s.action as usize] = true;
    }
    let mut acc = Accuracy {
        training_correct: 0,
        training_total: 0,
        unseen_correct: 0,
        unseen_total: 0,
        falsely_afforded: 0,
        falsely_forbidden: 0,
    };
    for (i, &was_trained) in trained.iter().enumerate() {
        let (state, action) = ((i / ACTIONS) as u8, (i % ACTIONS) as u8);
        let truth = Sample::from_task(state, action).effect as i32;
        let predicted = model.network().predicted_effect(state, action);
        let afforded = model.network().afforded(state, action);
        let right = predicted == truth;
        if was_trained {
            acc.training_total += 1;
            acc.training_correct += right as usize;
        } else {
            acc.unseen_total += 1;
            acc.unseen_correct += right as usize;
        }
        acc.falsely_afforded += (truth < 0 && afforded) as usize;
        acc.falsely_forbidden += (truth >= 0 && !afforded) as usize;
    }
    acc
}

/// Trains a model on a data set; refuses one that misses a training pair.
pub fn train(data: &DataSet, config: &TrainConfig) -> Result<(Model, TrainReport), LearnedError> {
    Ok(Model::train(&data.samples, config)?)
}

/// Where cached models live: `$IRLAB_CACHE_DIR`, else the user's cache directory.
pub fn cache_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("IRLAB_CACHE_DIR") {
        return PathBuf::from(dir);
    }
    if let Some(dir) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(dir).join("irlab");
    }
    if let Some(home) = std::env::var_os("HOME") {
        return PathBuf::from(home).join(".cache/irlab");
    }
    std::env::temp_dir().join("irlab-cache")
}

/// The default model and where it is cached.
#[derive(Debug, Clone)]
pub struct DefaultModel {
    pub model: Model,
    pub path: PathBuf,
    /// Whether it was trained now (rather than read from the cache).
    pub trained: bool,
    pub data: DataSet,
    pub report: Option<TrainReport>,
}

/// The cache file of the default configuration; its name changes with everything that decides
/// the model, so a stale model is never reused: the collection, the training configuration
/// with its encoding, the network that encoding feeds, the file version, irlab's version, the
/// code that trains (the sources of `mlp` and this module, and the locked versions of the crates
/// they use), and the vector instructions of this processor (`matrixmultiply`, under nalgebra's
/// products, picks its kernel at run time, and the kernels round differently).
fn default_cache_path() -> PathBuf {
    let c = Collection::default();
    let t = TrainConfig::default();
    let layout = t.encoding.layout();
    let key = format!(
        "{} {} {} | {:?} | {} | {:?} {:?} | model v{} | irlab {} | code {:08x} | cpu {}",
        c.runs,
        c.episodes,
        c.seed,
        t,
        t.encoding.description(),
        layout.units(),
        layout.activations(),
        irlab_schemas::files::MODEL_VERSION,
        env!("CARGO_PKG_VERSION"),
        training_code_checksum(),
        cpu_features()
    );
    cache_dir().join(format!(
        "affordances-{:016x}.model",
        crate::fileformat::fnv1a(key.as_bytes())
    ))
}

/// CRC-32 of the code that trains the model, as compiled into this binary.
fn training_code_checksum() -> u32 {
    const SOURCES: [&str; 9] = [
        include_str!("mlp/mod.rs"),
        include_str!("mlp/network.rs"),
        include_str!("mlp/lm.rs"),
        include_str!("mlp/fit.rs"),
        include_str!("mlp/cholesky.rs"),
        include_str!("mlp/train.rs"),
        include_str!("mlp/model.rs"),
        include_str!("learned.rs"),
        include_str!("../Cargo.lock"),
    ];
    let mut h = crc32fast::Hasher::new();
    for source in SOURCES {
        h.update(source.as_bytes());
    }
    h.finalize()
}

/// The vector instructions this processor has that the numeric crates choose kernels by.
fn cpu_features() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        let features = [
            ("sse2", std::arch::is_x86_feature_detected!("sse2")),
            ("avx", std::arch::is_x86_feature_detected!("avx")),
            ("avx2", std::arch::is_x86_feature_detected!("avx2")),
            ("fma", std::arch::is_x86_feature_detected!("fma")),
            ("avx512f", std::arch::is_x86_feature_detected!("avx512f")),
        ];
        features
            .iter()
            .filter(|(_, has)| *has)
            .map(|(name, _)| *name)
            .collect::<Vec<_>>()
            .join("+")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH.to_string()
    }
}

/// The model `--affordances learned` means: trained from the default collection with the default
/// configuration, or read from the cache if it was trained before.
pub fn default_model() -> Result<DefaultModel, LearnedError> {
    // Once per process: checking the cache collects the data set again (tens of milliseconds),
    // and `irlab reproduce` resolves the default affordances for every one of its sweeps.
    static KNOWN: std::sync::Mutex<Option<DefaultModel>> = std::sync::Mutex::new(None);
    let mut known = KNOWN
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(model) = known.as_ref() {
        return Ok(DefaultModel {
            trained: false,
            report: None,
            ..model.clone()
        });
    }
    let model = load_or_train_default()?;
    *known = Some(model.clone());
    Ok(model)
}

fn load_or_train_default() -> Result<DefaultModel, LearnedError> {
    let path = default_cache_path();
    let data = DataSet::collect(&Collection::default());
    if let Ok(model) = Model::load(&path)
        && model.data_checksum() == crate::mlp::data_checksum(&data.samples)
    {
        return Ok(DefaultModel {
            model,
            path,
            trained: false,
            data,
            report: None,
        });
    }
    let (model, report) = train(&data, &TrainConfig::default())?;
    if let Some(dir) = path.parent()
        && std::fs::create_dir_all(dir).is_ok()
        && let Err(e) = model.save(&path)
    {
        tracing::warn!(path = %path.display(), error = %e, "cannot cache the affordance model");
    }
    Ok(DefaultModel {
        model,
        path,
        trained: true,
        data,
        report: Some(report),
    })
}
