//! The inputs a sweep's points name — affordance models and trainers — each distinct choice
//! resolved once, their checksums for the plan hash, and their provenance for the manifest.
//!
//! A sweep split over machines resolves them once, at submission (or by the first shard that
//! starts), and pins them in `DIR/inputs/`: a verbatim copy of the sweep file, every model and
//! trainer file, and `inputs.toml`, an index with their checksums and provenance. The learned
//! model is trained through nalgebra, whose kernels are chosen by processor, and trainer files
//! may change between submissions: every shard and the merge load exactly the pinned files,
//! check them against the index, and refuse a directory whose inputs differ.
//!
//! The pinned directory appears whole or not at all: it is written under a temporary name and
//! renamed into place, and when two shards race, the one whose rename comes second uses the
//! winner's.

use crate::error::input_error;
use crate::inputs::{self, AffordanceChoice, ResolvedAffordances, ResolvedTrainer, TrainerChoice};
use crate::mlp::Model;
use crate::params::Reading;
use crate::trainer::Trainer;
use irlab_schemas::manifest::Provenance;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::plan::{self, Point, SweepPlan};

/// A trainer as the plan names it: the default one is trained with the point's affordances
/// under the point's reading.
pub type TrainerKey = (TrainerChoice, Option<AffordanceChoice>, Option<Reading>);

/// The resolved inputs of a plan.
pub struct Inputs {
    pub affordances: BTreeMap<AffordanceChoice, ResolvedAffordances>,
    pub trainers: BTreeMap<TrainerKey, ResolvedTrainer>,
    oracle: ResolvedAffordances,
}

/// The trainer key of a point, if it has a trainer.
pub fn trainer_key(point: &Point) -> Option<TrainerKey> {
    let choice = point.trainer.clone()?;
    let (affordances, reading) = match choice {
        TrainerChoice::Default => (point.affordances.clone(), Some(point.spec.reading)),
        TrainerChoice::File(_) => (None, None),
    };
    Some((choice, affordances, reading))
}

fn describe_trainer(key: &TrainerKey) -> String {
    let (choice, own, reading) = key;
    let source = match choice {
        TrainerChoice::Default => "default".to_string(),
        TrainerChoice::File(p) => p.display().to_string(),
    };
    let own = own.as_ref().map_or(String::new(), |a| a.describe());
    let reading = reading.map_or("", |r| r.name());
    format!("{source} {own} {reading}")
}

impl Inputs {
    /// Resolves every distinct choice of the plan: trains or loads each model and trainer.
    pub fn resolve(plan: &SweepPlan) -> anyhow::Result<Inputs> {
        let mut affordances = BTreeMap::new();
        for point in &plan.points {
            let Some(choice) = &point.affordances else {
                continue;
            };
            if let std::collections::btree_map::Entry::Vacant(slot) =
                affordances.entry(choice.clone())
            {
                let resolved = inputs::resolve_affordances(choice)
                    .map_err(|e| input_error(format!("point {}: {e}", point.id)))?;
                slot.insert(resolved);
            }
        }
        let mut out = Inputs {
            affordances,
            trainers: BTreeMap::new(),
            oracle: ResolvedAffordances::oracle(),
        };
        for point in &plan.points {
            let Some(key) = trainer_key(point) else {
                continue;
            };
            if out.trainers.contains_key(&key) {
                continue;
            }
            let own = out.of_point(point);
            let trainer = inputs::resolve_trainer(&key.0, own, point.spec.reading)
                .map_err(|e| input_error(format!("point {}: {e}", point.id)))?;
            out.trainers.insert(key, trainer);
        }
        Ok(out)
    }

    /// The affordances point `point` chooses from (the oracle's for `rl` points, which use
    /// none).
    pub fn of_point(&self, point: &Point) -> &ResolvedAffordances {
        point
            .affordances
            .as_ref()
            .map_or(&self.oracle, |c| &self.affordances[c])
    }

    /// The trainer of point `point`, if it has one.
    pub fn trainer_of(&self, point: &Point) -> Option<&ResolvedTrainer> {
        trainer_key(point).map(|k| &self.trainers[&k])
    }

    /// The resolved inputs as text for the plan hash: every affordance model's and trainer's
    /// checksum, so that a journal of other inputs (a retrained trainer file) is not resumed.
    pub fn hash_text(&self) -> String {
        let mut text = String::new();
        for (choice, a) in &self.affordances {
            let checksum = a.provenance.checksum.as_deref().unwrap_or("none");
            text.push_str(&format!("affordances {} {checksum}\n", choice.describe()));
        }
        for (key, t) in &self.trainers {
            text.push_str(&format!(
                "trainer {} {:08x}\n",
                describe_trainer(key),
                t.trainer.checksum()
            ));
        }
        text
    }

    /// Where the trainers and the affordances came from, for the manifest.
    pub fn provenance(&self) -> (Vec<Provenance>, Vec<Provenance>) {
        (
            self.trainers
                .values()
                .map(|t| t.provenance.clone())
                .collect(),
            self.affordances
                .values()
                .map(|a| a.provenance.clone())
                .collect(),
        )
    }
}

/// The directory of the pinned inputs under a sweep's output directory.
pub const PINNED_DIR: &str = "inputs";
/// The index of the pinned inputs.
const INDEX: &str = "inputs.toml";
/// The verbatim copy of the sweep file.
const SWEEP_FILE_COPY: &str = "sweep-file.toml";
/// The most bytes a pinned model or trainer file may have (they are a few kilobytes).
const MAX_PINNED_FILE: u64 = 1 << 20;

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Index {
    /// The sweep file as it was named when the inputs were pinned, and the directory its
    /// relative paths are relative to, as it was named.
    sweep_file: String,
    base: String,
    /// The shards the sweep is split into.
    shards: usize,
    plan_hash: String,
    #[serde(default)]
    affordances: Vec<PinnedFile>,
    #[serde(default)]
    trainers: Vec<PinnedFile>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PinnedFile {
    /// The choice as the plan makes it (for trainers: the file or `default`, the affordances
    /// and reading a default trainer is trained with).
    choice: String,
    /// The file in the pinned directory; none for the oracle's affordances.
    file: Option<String>,
    source: String,
    checksum: Option<String>,
    detail: Option<String>,
}

/// A sweep's pinned plan and inputs.
pub struct Pinned {
    pub plan: SweepPlan,
    pub inputs: Inputs,
    pub plan_hash: u64,
    pub shards: usize,
    /// The sweep file as named when pinned.
    pub sweep_file: String,
    /// Its bytes.
    pub text: Vec<u8>,
}

/// Whether `root` holds pinned inputs.
pub fn is_pinned(root: &Path) -> bool {
    root.join(PINNED_DIR).join(INDEX).exists()
}

/// A file name of the index: a plain name inside the pinned directory.
fn pinned_path(dir: &Path, name: &str) -> anyhow::Result<PathBuf> {
    let plain = !name.is_empty()
        && name != "."
        && name != ".."
        && !name.contains(['/', '\\'])
        && !name.chars().any(char::is_control);
    if !plain {
        return Err(input_error(format!(
            "{}: file = {name:?} is not a file name in {}",
            dir.join(INDEX).display(),
            dir.display()
        )));
    }
    Ok(dir.join(name))
}

/// Loads the pinned plan and inputs of `root`, checking every file against the index and the
/// plan hash against the one recorded: a refusal names the file and what differs.
pub fn load_pinned(root: &Path) -> anyhow::Result<Pinned> {
    let dir = root.join(PINNED_DIR);
    let index_path = dir.join(INDEX);
    let shown = index_path.display().to_string();
    let bytes = crate::limits::read_input(&index_path, "an inputs index", MAX_PINNED_FILE)
        .map_err(input_error)?;
    let text = String::from_utf8(bytes)
        .map_err(|e| input_error(format!("{shown} is not UTF-8 text: {e}")))?;
    let index: Index =
        toml::from_str(&text).map_err(|e| input_error(format!("{shown}: {}", e.message())))?;
    let recorded = u64::from_str_radix(&index.plan_hash, 16).map_err(|_| {
        input_error(format!(
            "{shown}: plan_hash = {:?} is not 16 hex digits",
            index.plan_hash
        ))
    })?;
    let copy = dir.join(SWEEP_FILE_COPY);
    let sweep_text =
        crate::limits::read_input(&copy, "a sweep file", crate::limits::MAX_SWEEP_FILE_BYTES)
            .map_err(input_error)?;
    let plan_text = String::from_utf8(sweep_text.clone())
        .map_err(|e| input_error(format!("{} is not UTF-8 text: {e}", copy.display())))?;
    let plan =
        plan::parse(&plan_text, &index.sweep_file, Path::new(&index.base)).map_err(input_error)?;
    if index.shards == 0 || index.shards > super::split::MAX_SHARDS {
        return Err(input_error(format!(
            "{shown}: shards = {}: must be between 1 and {}",
            index.shards,
            super::split::MAX_SHARDS
        )));
    }

    let find = |list: &[PinnedFile], choice: &str, what: &str| -> anyhow::Result<usize> {
        list.iter().position(|f| f.choice == choice).ok_or_else(|| {
            input_error(format!(
                "{shown} has no {what} {choice:?}, which the plan names: the directory was set up for another plan"
            ))
        })
    };
    let checked = |file: &PinnedFile, found: u32, path: &Path| -> anyhow::Result<()> {
        let found = format!("{found:08x}");
        if file.checksum.as_deref() != Some(found.as_str()) {
            return Err(input_error(format!(
                "{} has checksum {found}; {shown} records {}: a pinned input changed after it was pinned; set the sweep up again in another --out",
                path.display(),
                file.checksum.as_deref().unwrap_or("none")
            )));
        }
        Ok(())
    };
    let provenance = |file: &PinnedFile| Provenance {
        source: file.source.clone(),
        checksum: file.checksum.clone(),
        detail: file.detail.clone(),
    };

    let mut affordances = BTreeMap::new();
    let mut used = vec![false; index.affordances.len()];
    for point in &plan.points {
        let Some(choice) = &point.affordances else {
            continue;
        };
        if affordances.contains_key(choice) {
            continue;
        }
        let i = find(&index.affordances, &choice.describe(), "affordances")?;
        used[i] = true;
        let file = &index.affordances[i];
        let resolved = match (choice, &file.file) {
            (AffordanceChoice::Oracle, _) => ResolvedAffordances::oracle(),
            (_, None) => {
                return Err(input_error(format!(
                    "{shown}: the affordances {:?} have no file",
                    file.choice
                )));
            }
            (_, Some(name)) => {
                let path = pinned_path(&dir, name)?;
                let model = Model::load(&path).map_err(input_error)?;
                checked(file, model.checksum(), &path)?;
                ResolvedAffordances {
                    affordances: model.affordances(),
                    name: format!("model:{:08x}", model.checksum()),
                    provenance: provenance(file),
                    model: Some(model),
                    note: None,
                }
            }
        };
        affordances.insert(choice.clone(), resolved);
    }
    let mut out = Inputs {
        affordances,
        trainers: BTreeMap::new(),
        oracle: ResolvedAffordances::oracle(),
    };
    let mut used_trainers = vec![false; index.trainers.len()];
    for point in &plan.points {
        let Some(key) = trainer_key(point) else {
            continue;
        };
        if out.trainers.contains_key(&key) {
            continue;
        }
        let i = find(&index.trainers, &describe_trainer(&key), "trainer")?;
        used_trainers[i] = true;
        let file = &index.trainers[i];
        let name = file.file.as_deref().ok_or_else(|| {
            input_error(format!(
                "{shown}: the trainer {:?} has no file",
                file.choice
            ))
        })?;
        let path = pinned_path(&dir, name)?;
        let trainer = Trainer::load(&path).map_err(input_error)?;
        checked(file, trainer.checksum(), &path)?;
        let own = out.of_point(point);
        trainer.check_solves(&own.affordances).map_err(|problem| {
            input_error(format!(
                "{}: with the affordances {}, {problem}",
                path.display(),
                own.name
            ))
        })?;
        out.trainers.insert(
            key,
            ResolvedTrainer {
                trainer,
                provenance: provenance(file),
            },
        );
    }
    if let Some(extra) = (index.affordances.iter().zip(&used))
        .chain(index.trainers.iter().zip(&used_trainers))
        .find(|(_, used)| !**used)
    {
        return Err(input_error(format!(
            "{shown} pins {:?}, which the plan does not name: the directory was set up for another plan",
            extra.0.choice
        )));
    }
    let plan_hash = plan.hash(&out.hash_text());
    if plan_hash != recorded {
        return Err(input_error(format!(
            "{shown} records plan {recorded:016x}, but its sweep file and inputs make plan {plan_hash:016x}: the pinned inputs were changed; set the sweep up again in another --out"
        )));
    }
    Ok(Pinned {
        plan,
        inputs: out,
        plan_hash,
        shards: index.shards,
        sweep_file: index.sweep_file,
        text: sweep_text,
    })
}

/// What pinning did.
pub enum Pinning {
    /// These inputs are pinned now.
    Pinned,
    /// Another process pinned inputs first; load those.
    Lost,
}

/// Pins `inputs` (resolved from `plan`, read from `sweep_file` whose bytes are `text`) in
/// `root/inputs/`, for a sweep of `shards` shards. Every file is read back and checked before
/// the directory is renamed into place.
pub fn pin(
    root: &Path,
    sweep_file: &Path,
    text: &[u8],
    plan: &SweepPlan,
    inputs: &Inputs,
    shards: usize,
) -> anyhow::Result<Pinning> {
    use anyhow::Context;
    let dir = root.join(PINNED_DIR);
    let tmp = root.join(format!("{PINNED_DIR}.tmp{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).with_context(|| format!("making {}", tmp.display()))?;
    // Removed on every way out but success.
    struct Tmp<'a>(&'a Path, bool);
    impl Drop for Tmp<'_> {
        fn drop(&mut self) {
            if !self.1 {
                let _ = std::fs::remove_dir_all(self.0);
            }
        }
    }
    let mut guard = Tmp(&tmp, false);
    let write = |name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        crate::output::write_atomic(&tmp.join(name), bytes)
            .with_context(|| format!("writing {}", tmp.join(name).display()))
    };
    write(SWEEP_FILE_COPY, text)?;
    // A file named by the plan is copied byte for byte (its checksum is of those bytes); one
    // made here is saved. Either way it is read back and must be what was resolved.
    let copy_of = |path: &Path| -> anyhow::Result<Vec<u8>> {
        crate::limits::read_input(path, "an input file", MAX_PINNED_FILE).map_err(input_error)
    };
    let changed = |what: &str, source: &str, found: u32, expected: &str| {
        input_error(format!(
            "{what} {source} changed while it was being pinned (checksum {found:08x}, resolved {expected}); try again"
        ))
    };
    let mut index = Index {
        sweep_file: sweep_file.display().to_string(),
        base: plan::base_dir(sweep_file).display().to_string(),
        shards,
        plan_hash: format!("{:016x}", plan.hash(&inputs.hash_text())),
        affordances: Vec::new(),
        trainers: Vec::new(),
    };
    let entry = |choice: String, file: Option<String>, p: &Provenance| PinnedFile {
        choice,
        file,
        source: p.source.clone(),
        checksum: p.checksum.clone(),
        detail: p.detail.clone(),
    };
    for (choice, resolved) in &inputs.affordances {
        let file = match (choice, &resolved.model) {
            (AffordanceChoice::Oracle, _) | (_, None) => None,
            (_, Some(model)) => {
                let name = format!("affordances-{:08x}.model", model.checksum());
                match choice {
                    AffordanceChoice::File(path) => write(&name, &copy_of(path)?)?,
                    _ => model
                        .save(&tmp.join(&name))
                        .map_err(|e| anyhow::anyhow!("{e}"))?,
                }
                let back = Model::load(&tmp.join(&name)).map_err(input_error)?;
                if back.checksum() != model.checksum() {
                    return Err(changed(
                        "the affordance model",
                        &choice.describe(),
                        back.checksum(),
                        &format!("{:08x}", model.checksum()),
                    ));
                }
                Some(name)
            }
        };
        index
            .affordances
            .push(entry(choice.describe(), file, &resolved.provenance));
    }
    for (key, resolved) in &inputs.trainers {
        let checksum = resolved.trainer.checksum();
        let name = format!("trainer-{checksum:08x}.trainer");
        match &key.0 {
            TrainerChoice::File(path) => write(&name, &copy_of(path)?)?,
            TrainerChoice::Default => resolved
                .trainer
                .save(&tmp.join(&name))
                .map_err(|e| anyhow::anyhow!("{e}"))?,
        }
        let back = Trainer::load(&tmp.join(&name)).map_err(input_error)?;
        if back.checksum() != checksum {
            return Err(changed(
                "the trainer",
                &describe_trainer(key),
                back.checksum(),
                &format!("{checksum:08x}"),
            ));
        }
        index.trainers.push(entry(
            describe_trainer(key),
            Some(name),
            &resolved.provenance,
        ));
    }
    let text = format!(
        "# The inputs of the sweep in this directory, resolved once: every shard and the merge use\n# exactly these files, checked against their checksums. Written by irlab; do not edit.\n{}",
        toml::to_string_pretty(&index).context("encoding the inputs index")?
    );
    write(INDEX, text.as_bytes())?;
    match std::fs::rename(&tmp, &dir) {
        Ok(()) => {
            guard.1 = true;
            Ok(Pinning::Pinned)
        }
        Err(_) if dir.join(INDEX).exists() => Ok(Pinning::Lost),
        Err(e) => {
            Err(anyhow::Error::new(e).context(format!("renaming {} into place", tmp.display())))
        }
    }
}
