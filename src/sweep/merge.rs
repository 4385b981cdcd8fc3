//! `irlab merge DIR`: the shards of a sweep split over machines, merged into the files `irlab
//! sweep` writes on one machine, byte for byte; and `irlab status DIR`, how far the shards are.
//!
//! Merging checks everything first — the pinned inputs against their index, every shard's
//! journal (its plan, every record against the plan and the shard's share, no torn tail), that
//! every share is complete and every shard's manifest is there — and names every shard that is
//! missing, in progress, incomplete, of another plan or damaged (exit code 2) before it writes
//! anything. The files are aggregated (`aggregate`) and written (`files`) by the code the
//! coordinator uses, into a staging directory, and then renamed into place, `manifest.toml`
//! last.

use super::aggregate::Results;
use super::inputs::{self, Pinned};
use super::journal::{Journal, JournalError};
use super::shard::{self, Session, ShardManifest, shard_dir};
use super::shard::{check_sharded_root, share_of};
use super::{JobKey, files, split};
use crate::error::input_error;
use crate::output::{Intent, OutputDir, names};
use anyhow::Context;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a merge did.
#[derive(Debug, Clone)]
pub struct MergeSummary {
    pub shards: usize,
    pub points: usize,
    pub runs: u64,
    pub env_steps: u64,
    pub seconds: f64,
}

/// `execution.toml` of a merged sweep: every shard's record.
#[derive(Debug, Serialize)]
struct MergedExecution<'a> {
    merged: String,
    shards: usize,
    /// Seconds the merge took to check and read every shard (before it wrote anything).
    read_seconds: f64,
    shard: &'a [ShardManifest],
}

/// The pinned plan of a sharded sweep in `root`, or why there is none.
fn sharded(root: &Path) -> anyhow::Result<Pinned> {
    if !root.is_dir() {
        return Err(input_error(format!(
            "{}: no such directory (give the --out of irlab slurm or irlab sweep --shard)",
            root.display()
        )));
    }
    check_sharded_root(root)?;
    if !inputs::is_pinned(root) {
        return Err(input_error(format!(
            "{} holds no sharded sweep ({}/{} is missing): give the --out of irlab slurm or irlab sweep --shard",
            root.display(),
            inputs::PINNED_DIR,
            "inputs.toml"
        )));
    }
    inputs::load_pinned(root)
}

/// Whether `entry`'s runs lie inside one piece of `share`.
fn in_share(share: &[JobKey], point: u32, runs: std::ops::Range<u64>) -> bool {
    share
        .iter()
        .any(|k| k.point == point && k.runs.start <= runs.start && runs.end <= k.runs.end)
}

/// Reads shard `index`'s journal into `results`: its manifest if the shard is complete, or what
/// is wrong with it.
fn read_shard(
    root: &Path,
    index: usize,
    pinned: &Pinned,
    share: &[JobKey],
    results: &mut Results,
    locks: &mut Vec<OutputDir>,
) -> Result<ShardManifest, String> {
    let count = pinned.shards;
    let dir = shard_dir(root, index);
    let journal = dir.join(names::JOURNAL);
    let rerun = format!(
        "run it (irlab sweep {} --out {} --shard {index}/{count})",
        pinned.sweep_file,
        root.display()
    );
    if !journal.exists() {
        return Err(format!("shard {index} is not started; {rerun}"));
    }
    // Held until the merge is written: no shard starts again meanwhile.
    match OutputDir::check(&dir, Intent::Resume, "") {
        Ok(lock) => locks.push(lock),
        Err(e @ crate::output::OutputError::Busy { .. }) => {
            return Err(format!("shard {index} is in progress: {e}"));
        }
        Err(e) => return Err(format!("shard {index}: {e}")),
    }
    let longest = pinned.plan.points.iter().map(|p| p.spec.episodes).max();
    let max_body = super::journal::max_body(longest.unwrap_or(0));
    let wanted: u64 = share.iter().map(|k| k.runs.end - k.runs.start).sum();
    let mut done = 0;
    let intact = Journal::read(&journal, pinned.plan_hash, max_body, |entry| {
        if !in_share(share, entry.point, entry.run_start..entry.run_end) {
            return Err(format!(
                "results for point {} runs {}..{} lie outside shard {index}'s share",
                entry.point, entry.run_start, entry.run_end
            ));
        }
        results.add(&entry.as_ref())?;
        done += entry.run_end - entry.run_start;
        Ok(())
    })
    .map_err(|e| match e {
        JournalError::OtherPlan { found, .. } => format!(
            "shard {index} belongs to another plan ({} has plan {found:016x}, {} plan {:016x})",
            journal.display(),
            root.display(),
            pinned.plan_hash
        ),
        e => format!("shard {index}: {e}"),
    })?;
    if intact.torn > 0 {
        return Err(format!(
            "shard {index}'s journal ends in a torn record ({} bytes after record {}: the shard stopped while writing it); {rerun} again to finish it",
            intact.torn, intact.records
        ));
    }
    if done < wanted {
        return Err(format!(
            "shard {index} is incomplete: {done} of its {wanted} runs are done; {rerun} again to finish it"
        ));
    }
    let manifest: ShardManifest = shard::read_record(&dir.join(names::MANIFEST))
        .map_err(|e| format!("shard {index}: {e}"))?
        .ok_or_else(|| {
            format!(
                "shard {index} has every run but no {} (it stopped before it finished); {rerun} again to finish it",
                names::MANIFEST
            )
        })?;
    let hash = format!("{:016x}", pinned.plan_hash);
    if manifest.shard != index || manifest.shards != count || manifest.plan_hash != hash {
        return Err(format!(
            "shard {index}'s {} is of shard {}/{} of plan {}, not {index}/{count} of plan {hash}",
            names::MANIFEST,
            manifest.shard,
            manifest.shards,
            manifest.plan_hash
        ));
    }
    Ok(manifest)
}

/// Merges the shards of the sweep in `root` into `root`'s result files.
pub fn merge(root: &Path) -> anyhow::Result<MergeSummary> {
    let start = Instant::now();
    let pinned = sharded(root)?;
    let plan = &pinned.plan;
    tracing::debug!("inputs loaded");
    let mut out = OutputDir::check(root, Intent::Resume, "").map_err(input_error)?;
    let mut results = Results::new(plan);
    let mut problems = Vec::new();
    let mut records = Vec::new();
    let mut locks = Vec::new();
    let shares = split::shares(plan, pinned.shards);
    if let Some(empty) = shares.iter().position(|s| s.is_empty()) {
        share_of(plan, empty, pinned.shards)?;
    }
    for (index, share) in shares.iter().enumerate() {
        match read_shard(root, index, &pinned, share, &mut results, &mut locks) {
            Ok(manifest) => {
                tracing::debug!(index, "shard read");
                records.push(manifest)
            }
            Err(problem) => problems.push(problem),
        }
    }
    if !problems.is_empty() {
        return Err(input_error(format!(
            "cannot merge {}: {}; nothing was written",
            root.display(),
            problems.join("; ")
        )));
    }
    debug_assert!(results.complete());
    tracing::debug!(shards = pinned.shards, "every shard read");
    let read_seconds = start.elapsed().as_secs_f64();

    out.claim("irlab merge").map_err(input_error)?;
    let stage = Stage::new(root)?;
    files::write_plan(&stage.dir, plan)?;
    let execution = MergedExecution {
        merged: format!("irlab merge {}", root.display()),
        shards: pinned.shards,
        read_seconds,
        shard: &records,
    };
    files::write_results(
        &stage.dir,
        plan,
        pinned.plan_hash,
        &pinned.inputs,
        &results,
        None,
        &execution,
        None,
    )?;
    stage.commit(root)?;
    drop(locks);
    tracing::debug!("merged files in place");
    Ok(MergeSummary {
        shards: pinned.shards,
        points: plan.points.len(),
        runs: results.runs_done,
        env_steps: results.steps_done,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// A directory the merged files are written into before they are renamed into place; removed
/// on every way out.
struct Stage {
    dir: PathBuf,
}

impl Stage {
    fn new(root: &Path) -> anyhow::Result<Stage> {
        // What a merge that was killed left (the lock is ours: no other merge runs).
        for entry in std::fs::read_dir(root)?.flatten() {
            if entry
                .file_name()
                .to_string_lossy()
                .starts_with(".merge.tmp")
            {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
        let dir = root.join(format!(".merge.tmp{}", std::process::id()));
        std::fs::create_dir(&dir).with_context(|| format!("making {}", dir.display()))?;
        Ok(Stage { dir })
    }

    /// Renames every staged file into `root`, `manifest.toml` last (its presence says the
    /// sweep is complete).
    fn commit(&self, root: &Path) -> anyhow::Result<()> {
        let mut staged: Vec<String> = std::fs::read_dir(&self.dir)?
            .map(|e| Ok(e?.file_name().to_string_lossy().into_owned()))
            .collect::<std::io::Result<_>>()?;
        staged.sort_by_key(|name| (name == names::MANIFEST, name.clone()));
        // A file an earlier merge wrote that this one does not (evals.csv) would be stale.
        for name in names::ALL {
            if !staged.iter().any(|s| s == name) && root.join(name).exists() {
                std::fs::remove_file(root.join(name))
                    .with_context(|| format!("removing {}", root.join(name).display()))?;
            }
        }
        for name in &staged {
            std::fs::rename(self.dir.join(name), root.join(name))
                .with_context(|| format!("moving {name} into {}", root.display()))?;
        }
        Ok(())
    }
}

impl Drop for Stage {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// One shard as `irlab status` sees it.
enum State {
    NotStarted,
    Done {
        manifest: Box<ShardManifest>,
    },
    Running {
        done: u64,
        torn: bool,
        session: Option<Session>,
        /// Seconds since the journal was last written.
        quiet: Option<f64>,
    },
    Broken(String),
}

/// What `irlab status DIR` prints: every shard done, in progress (with runs done) or not
/// started, and the time left from the journals.
pub fn status(root: &Path) -> anyhow::Result<String> {
    let pinned = sharded(root)?;
    let plan = &pinned.plan;
    let shares = split::shares(plan, pinned.shards);
    let longest = plan.points.iter().map(|p| p.spec.episodes).max();
    let max_body = super::journal::max_body(longest.unwrap_or(0));
    let now = shard::now();
    let mut lines = Vec::new();
    let (mut runs_done, mut runs_all) = (0u64, 0u64);
    let (mut done_shards, mut not_started) = (0, 0);
    let mut longest_left: Option<f64> = None;
    let mut unknown_left = 0;
    for (index, share) in shares.iter().enumerate() {
        let wanted: u64 = share.iter().map(|k| k.runs.end - k.runs.start).sum();
        runs_all += wanted;
        let dir = shard_dir(root, index);
        let journal = dir.join(names::JOURNAL);
        let state = if !journal.exists() {
            State::NotStarted
        } else {
            let mut done = 0;
            match Journal::read(&journal, pinned.plan_hash, max_body, |e| {
                if in_share(share, e.point, e.run_start..e.run_end) {
                    done += e.run_end - e.run_start;
                }
                Ok(())
            }) {
                Err(e) => State::Broken(e.to_string()),
                Ok(intact) => {
                    let manifest: Option<ShardManifest> =
                        shard::read_record(&dir.join(names::MANIFEST))
                            .ok()
                            .flatten();
                    match manifest {
                        Some(m) if done == wanted && intact.torn == 0 => State::Done {
                            manifest: Box::new(m),
                        },
                        _ => State::Running {
                            done,
                            torn: intact.torn > 0,
                            session: shard::read_record(&dir.join(names::SESSION)).ok().flatten(),
                            quiet: std::fs::metadata(&journal)
                                .and_then(|m| m.modified())
                                .ok()
                                .and_then(|t| t.elapsed().ok())
                                .map(|d| d.as_secs_f64()),
                        },
                    }
                }
            }
        };
        let line = match state {
            State::NotStarted => {
                not_started += 1;
                format!("shard {index}: not started ({wanted} runs)")
            }
            State::Done { manifest } => {
                done_shards += 1;
                runs_done += wanted;
                format!(
                    "shard {index}: done, {wanted} runs, {} env-steps in {:.1} s on {}",
                    manifest.env_steps, manifest.summary.wall_seconds, manifest.host
                )
            }
            State::Running {
                done,
                torn,
                session,
                quiet,
            } => {
                runs_done += done;
                let mut line = format!(
                    "shard {index}: in progress, {done} of {wanted} runs done ({:.0} %)",
                    100.0 * done as f64 / wanted.max(1) as f64
                );
                if let Some(quiet) = quiet {
                    line.push_str(&format!(", last result {} ago", seconds(quiet)));
                }
                if torn {
                    line.push_str(", its journal ends in a torn record (it stopped while writing)");
                }
                // The rate of its current session: runs done since it started.
                let left = session.as_ref().and_then(|s| {
                    let since = (now - s.started).max(1e-3);
                    let now_done = done.saturating_sub(s.runs_done);
                    (now_done > 0).then(|| (wanted - done) as f64 * since / now_done as f64)
                });
                match left {
                    Some(left) => {
                        line.push_str(&format!(
                            ", about {} left on {}",
                            seconds(left),
                            session.as_ref().map_or("?", |s| s.host.as_str())
                        ));
                        longest_left = Some(longest_left.map_or(left, |l: f64| l.max(left)));
                    }
                    None => unknown_left += 1,
                }
                line
            }
            State::Broken(why) => format!("shard {index}: cannot be read: {why}"),
        };
        lines.push(line);
    }
    let mut head = format!(
        "{}: {} shards, {done_shards} done; {runs_done} of {runs_all} runs ({:.0} %)",
        plan.name,
        pinned.shards,
        100.0 * runs_done as f64 / runs_all.max(1) as f64
    );
    if root.join(names::MANIFEST).exists() {
        head.push_str(&format!(
            "; merged into {}",
            root.join(names::EPISODES).display()
        ));
    } else if done_shards == pinned.shards {
        head.push_str(&format!(
            "; every shard is done: irlab merge {}",
            root.display()
        ));
    } else if let Some(left) = longest_left {
        head.push_str(&format!(
            "; the running shards need about {} more",
            seconds(left)
        ));
        if not_started + unknown_left > 0 {
            head.push_str(&format!(
                " ({} more shards have no rate yet)",
                not_started + unknown_left
            ));
        }
    }
    lines.insert(0, head);
    Ok(lines.join("\n"))
}

fn seconds(s: f64) -> String {
    crate::progress::duration(std::time::Duration::from_secs_f64(s.clamp(0.0, 1e12)))
}
