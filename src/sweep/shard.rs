//! Shards: one sweep split over machines. `irlab sweep FILE --out DIR --shard I/N` runs shard I
//! of N — its share of the plan (`split::shares`) — with this machine's workers, and writes only
//! under `DIR/shards/I/`: its journal, its lock, `session.toml` (when this session started and
//! what was done then, for `irlab status`) and, once its share is done, `manifest.toml`. Its
//! iceoryx2 scope is that of `DIR/shards/I` on this machine (shared memory and the scope's root
//! live on the node), so shards on one node never meet and shards on many never need to. Run
//! again (a requeued array task), a shard resumes from its own journal.
//!
//! ```text
//! DIR/inputs/        the pinned sweep file, models and trainers (`sweep::inputs`)
//! DIR/shards/I/      journal.bin, session.toml, manifest.toml, .lock
//! DIR/slurm/         array.sbatch, merge.sbatch, submitted.toml, logs/
//! DIR/               after `irlab merge DIR`: the files of `irlab sweep` on one machine
//! ```

use super::JobKey;
use super::coordinator::SweepSummary;
use super::inputs::{self, Pinned};
use super::plan::SweepPlan;
use crate::error::input_error;
use crate::output::names::JOURNAL;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The directory of the shards under a sweep's output directory.
pub const SHARDS_DIR: &str = "shards";

/// Shard `index` of `count` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// Parses `I/N` as `--shard` gives it: 0 ≤ I < N ≤ `MAX_SHARDS`.
    pub fn parse(text: &str) -> Result<Shard, String> {
        let most = super::split::MAX_SHARDS;
        let bad = || {
            format!(
                "--shard {text}: expected I/N, shard I (0-based) of N shards, with 0 <= I < N <= {most}"
            )
        };
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || count > most || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The shard's directory under the sweep's output directory.
    pub fn dir(&self, root: &Path) -> PathBuf {
        shard_dir(root, self.index)
    }
}

pub fn shard_dir(root: &Path, index: usize) -> PathBuf {
    root.join(SHARDS_DIR).join(index.to_string())
}

/// `manifest.toml` of a shard: written once its share is done, after the journal is synced.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ShardManifest {
    pub shard: usize,
    pub shards: usize,
    pub plan_hash: String,
    /// Runs of its share, and their env-steps.
    pub runs: u64,
    pub env_steps: u64,
    /// The machine it finished on.
    pub host: String,
    pub summary: SweepSummary,
}

/// `session.toml` of a shard: written when a session starts.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Session {
    /// Seconds since the Unix epoch.
    pub started: f64,
    /// Runs of its share done when it started, and in all.
    pub runs_done: u64,
    pub runs: u64,
    pub workers: usize,
    pub host: String,
    pub pid: u32,
}

/// This machine's name.
pub fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most `len` bytes into the buffer it is given.
    let ok = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } == 0;
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    if ok {
        String::from_utf8_lossy(&buf[..end]).into_owned()
    } else {
        "unknown".into()
    }
}

/// Seconds since the Unix epoch.
pub fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Reads a shard's TOML record (`manifest.toml`, `session.toml`), if it is there; one that does
/// not parse is an error naming it.
pub fn read_record<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<Option<T>> {
    if !path.exists() {
        return Ok(None);
    }
    let bytes = crate::limits::read_input(path, "a shard record", 1 << 20).map_err(input_error)?;
    let text = String::from_utf8(bytes)
        .map_err(|e| input_error(format!("{} is not UTF-8 text: {e}", path.display())))?;
    toml::from_str(&text)
        .map(Some)
        .map_err(|e| input_error(format!("{}: {}", path.display(), e.message())))
}

/// The output directory of a sharded sweep may hold pinned inputs, shards and Slurm scripts,
/// but not a sweep run on one machine.
pub fn check_sharded_root(root: &Path) -> anyhow::Result<()> {
    if root.exists() && !root.is_dir() {
        return Err(input_error(format!(
            "{} exists and is not a directory; --out needs a directory",
            root.display()
        )));
    }
    if root.join(JOURNAL).exists() {
        return Err(input_error(format!(
            "{} holds a sweep run on one machine ({JOURNAL}); a sharded sweep needs a directory of its own: use another --out",
            root.display()
        )));
    }
    Ok(())
}

/// The pinned inputs of a sharded sweep in `root`, if there are some, checked against the sweep
/// file `text` and the shard count asked for.
pub fn pinned_for(
    root: &Path,
    file: &Path,
    text: &[u8],
    shards: usize,
) -> anyhow::Result<Option<Pinned>> {
    if !inputs::is_pinned(root) {
        return Ok(None);
    }
    let pinned = inputs::load_pinned(root)?;
    if pinned.text != text {
        return Err(input_error(format!(
            "{} differs from the sweep file {} was set up with ({}/inputs/sweep-file.toml, from {}): use that file, or another --out",
            file.display(),
            root.display(),
            root.display(),
            pinned.sweep_file
        )));
    }
    if pinned.shards != shards {
        return Err(input_error(format!(
            "{} is split into {} shards, not {shards}: give --shard I/{}",
            root.display(),
            pinned.shards,
            pinned.shards
        )));
    }
    Ok(Some(pinned))
}

/// Shard `index`'s share of `plan` split into `count` shards; refused if it is empty.
pub fn share_of(plan: &SweepPlan, index: usize, count: usize) -> anyhow::Result<Vec<JobKey>> {
    let share = super::split::shares(plan, count).swap_remove(index);
    if share.is_empty() {
        return Err(input_error(format!(
            "{count} shards: the plan has {} runs in all ({} points of {}), too few to give every shard some; use fewer shards",
            plan.runs * plan.points.len() as u64,
            plan.points.len(),
            plan.runs
        )));
    }
    Ok(share)
}
