//! Running a sweep as a Slurm job array: one shard per array task (`irlab sweep FILE --out DIR
//! --shard $SLURM_ARRAY_TASK_ID/N`, each a coordinator with its own workers on its node), and a
//! merge job that runs once every task has succeeded. Slurm places, restarts and accounts for
//! the tasks; irlab makes the work divisible (`sweep::split`), idempotent (every shard resumes
//! its journal) and mergeable (`sweep::merge`).
//!
//! `submit` checks everything, pins the inputs in `DIR/inputs/` (so every node uses the same
//! bits), writes `DIR/slurm/array.sbatch`, submits it with `sbatch --parsable`, writes
//! `DIR/slurm/merge.sbatch` with `--dependency=afterok:<array job>` and submits that.

use crate::error::input_error;
use crate::sweep::inputs::{self, Inputs};
use crate::sweep::plan::{self, SweepPlan};
use crate::sweep::shard::{check_sharded_root, pinned_for, share_of};
use crate::sweep::split::MAX_SHARDS;
use anyhow::Context;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The directory of the scripts and logs under a sweep's output directory.
pub const SLURM_DIR: &str = "slurm";
pub const ARRAY_SCRIPT: &str = "array.sbatch";
pub const MERGE_SCRIPT: &str = "merge.sbatch";
/// The job ids of the last submission.
pub const SUBMITTED: &str = "submitted.toml";
/// What stands for the array's job id in a merge script not submitted.
const ARRAY_PLACEHOLDER: &str = "<array job id>";

/// What `irlab slurm` was asked to do.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    pub file: PathBuf,
    pub out: PathBuf,
    /// Array tasks: shards.
    pub tasks: usize,
    /// CPUs of each task: the workers of its shard.
    pub cpus_per_task: usize,
    pub partition: Option<String>,
    pub time: Option<String>,
    pub mem: Option<String>,
    pub account: Option<String>,
    /// More `sbatch` options, as one string (`--qos=long --constraint=avx512`).
    pub extra: Option<String>,
    pub dry_run: bool,
    /// Submit again into a directory set up before (the shards resume their journals).
    pub resume: bool,
}

/// What a submission did.
#[derive(Debug, Clone, Serialize)]
pub struct Submitted {
    pub array: String,
    pub merge: String,
    pub tasks: usize,
    /// Seconds since the Unix epoch.
    pub submitted: f64,
}

/// The options of both scripts, checked.
struct Checked {
    /// `#SBATCH` lines shared by both scripts (after their own).
    common: Vec<String>,
    irlab: PathBuf,
    file: PathBuf,
    out: PathBuf,
}

/// Characters a path in a `#SBATCH` line cannot hold (sbatch splits its lines at spaces and
/// reads `%` as a pattern).
fn check_directive_path(flag: &str, path: &Path) -> anyhow::Result<()> {
    let text = path.display().to_string();
    if let Some(c) = text
        .chars()
        .find(|c| c.is_whitespace() || c.is_control() || matches!(c, '%' | '"' | '\'' | '\\'))
    {
        return Err(input_error(format!(
            "{flag} {text}: holds {c:?}, which the #SBATCH --output line of a Slurm script cannot carry; use a path without it"
        )));
    }
    Ok(())
}

/// A name Slurm takes for a partition or an account: letters, digits, `_`, `-`, `.`, and `,`
/// between names.
fn check_name(flag: &str, value: &str) -> anyhow::Result<()> {
    let ok = !value.is_empty()
        && value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | ','));
    if !ok {
        return Err(input_error(format!(
            "{flag} {value:?}: allowed are names of letters, digits, _, - and ., separated by commas"
        )));
    }
    Ok(())
}

/// A time limit as Slurm reads it: `M`, `M:S`, `H:M:S`, `D-H`, `D-H:M`, `D-H:M:S`, or
/// `UNLIMITED`; not zero.
fn check_time(value: &str) -> anyhow::Result<()> {
    let bad = || {
        input_error(format!(
            "--time {value:?}: allowed are minutes, M:S, H:M:S, D-H, D-H:M, D-H:M:S (numbers) or UNLIMITED, and not zero"
        ))
    };
    if value.eq_ignore_ascii_case("unlimited") || value.eq_ignore_ascii_case("infinite") {
        return Ok(());
    }
    let (days, rest) = match value.split_once('-') {
        Some((d, rest)) => (Some(d), rest),
        None => (None, value),
    };
    let parts: Vec<&str> = rest.split(':').collect();
    let numbers = |s: &str| !s.is_empty() && s.len() <= 9 && s.bytes().all(|b| b.is_ascii_digit());
    let shape = match days {
        Some(d) => numbers(d) && (1..=3).contains(&parts.len()),
        None => (1..=3).contains(&parts.len()),
    };
    if !shape || !parts.iter().all(|p| numbers(p)) {
        return Err(bad());
    }
    let all_zero = days
        .into_iter()
        .chain(parts.iter().copied())
        .all(|p| p.bytes().all(|b| b == b'0'));
    if all_zero {
        return Err(bad());
    }
    Ok(())
}

/// Memory per node as Slurm reads it: a number of megabytes, or with a unit K, M, G or T.
fn check_mem(value: &str) -> anyhow::Result<()> {
    let digits = value.trim_end_matches(['K', 'M', 'G', 'T', 'k', 'm', 'g', 't']);
    let unit = value.len() - digits.len();
    let ok = !digits.is_empty()
        && digits.len() <= 15
        && unit <= 1
        && digits.bytes().all(|b| b.is_ascii_digit());
    if !ok {
        return Err(input_error(format!(
            "--mem {value:?}: allowed is a number of megabytes, optionally with a unit K, M, G or T (16G)"
        )));
    }
    Ok(())
}

/// More sbatch options: words that each start with `-`, nothing a script line cannot carry.
fn check_extra(value: &str) -> anyhow::Result<Vec<String>> {
    let words: Vec<String> = value.split_whitespace().map(String::from).collect();
    for word in &words {
        let bad_char = word
            .chars()
            .find(|c| c.is_control() || matches!(c, '"' | '\'' | '\\' | '#'));
        if !word.starts_with('-') || bad_char.is_some() {
            return Err(input_error(format!(
                "--extra {value:?}: {word:?} is not an sbatch option (each word must start with - and hold no quotes, backslashes or #)"
            )));
        }
        let name = word.trim_start_matches('-');
        let name = name.split('=').next().unwrap_or("");
        let ours = [
            "array",
            "a",
            "cpus-per-task",
            "c",
            "output",
            "o",
            "error",
            "e",
            "requeue",
            "no-requeue",
            "dependency",
            "d",
            "open-mode",
        ];
        if ours.contains(&name) {
            return Err(input_error(format!(
                "--extra {value:?}: {word:?} is set by irlab slurm itself (use --tasks, --cpus-per-task; logs go to DIR/slurm/logs/)"
            )));
        }
    }
    Ok(words)
}

/// The irlab executable the scripts run: `IRLAB_BIN`, else this one, by absolute path.
fn irlab_binary() -> anyhow::Result<PathBuf> {
    match std::env::var_os("IRLAB_BIN") {
        Some(bin) => {
            let path = PathBuf::from(&bin);
            use std::os::unix::fs::PermissionsExt;
            let executable = std::fs::metadata(&path)
                .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0);
            if !path.is_absolute() || !executable {
                return Err(input_error(format!(
                    "IRLAB_BIN={}: must be the absolute path of an executable irlab",
                    path.display()
                )));
            }
            Ok(path)
        }
        None => std::env::current_exe().context("finding the irlab executable"),
    }
}

fn check(opts: &SlurmOptions) -> anyhow::Result<Checked> {
    if opts.tasks == 0 || opts.tasks > MAX_SHARDS {
        return Err(input_error(format!(
            "--tasks {}: must be between 1 and {MAX_SHARDS}",
            opts.tasks
        )));
    }
    if opts.cpus_per_task == 0 || opts.cpus_per_task > crate::ipc::MAX_WORKERS {
        return Err(input_error(format!(
            "--cpus-per-task {}: must be between 1 and {} (the workers of one shard)",
            opts.cpus_per_task,
            crate::ipc::MAX_WORKERS
        )));
    }
    let mut common = Vec::new();
    if let Some(p) = &opts.partition {
        check_name("--partition", p)?;
        common.push(format!("--partition={p}"));
    }
    if let Some(t) = &opts.time {
        check_time(t)?;
        common.push(format!("--time={t}"));
    }
    if let Some(m) = &opts.mem {
        check_mem(m)?;
        common.push(format!("--mem={m}"));
    }
    if let Some(a) = &opts.account {
        check_name("--account", a)?;
        common.push(format!("--account={a}"));
    }
    if let Some(extra) = &opts.extra {
        common.extend(check_extra(extra)?);
    }
    let absolute = |p: &Path| std::path::absolute(p).with_context(|| format!("{}", p.display()));
    let out = absolute(&opts.out)?;
    check_directive_path("--out", &out)?;
    Ok(Checked {
        common,
        irlab: irlab_binary()?,
        file: absolute(&opts.file)?,
        out,
    })
}

/// A word for bash, in single quotes.
fn quoted(path: &Path) -> String {
    format!("'{}'", path.display().to_string().replace('\'', "'\\''"))
}

/// The job name: the sweep's name in letters, digits, `_` and `-`.
fn job_name(plan: &SweepPlan) -> String {
    let name: String = plan
        .name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .take(40)
        .collect();
    format!("irlab-{name}")
}

/// The array script and the merge script (with the array's job id, or a placeholder).
fn scripts(
    opts: &SlurmOptions,
    c: &Checked,
    plan: &SweepPlan,
    array_id: Option<&str>,
) -> (String, String) {
    let logs = c.out.join(SLURM_DIR).join("logs");
    let n = opts.tasks;
    let cpus = opts.cpus_per_task;
    let common: String = c.common.iter().map(|o| format!("#SBATCH {o}\n")).collect();
    let array = format!(
        "#!/bin/bash
# The sweep {name} ({file}) as a Slurm job array, written by irlab slurm: task I runs shard I
# of {n}. A task run again (requeued after a node failure or preemption) resumes its shard from
# its journal; one that fails on bad input fails once.
#SBATCH --job-name={job}
#SBATCH --array=0-{last}
#SBATCH --ntasks=1
#SBATCH --cpus-per-task={cpus}
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output={logs}/shard-%a.log
{common}set -u
exec {irlab} sweep {file_q} --out {out_q} --shard \"$SLURM_ARRAY_TASK_ID/{n}\" --workers {cpus}
",
        name = plan.name.escape_debug(),
        file = c.file.display(),
        job = job_name(plan),
        last = n - 1,
        logs = logs.display(),
        irlab = quoted(&c.irlab),
        file_q = quoted(&c.file),
        out_q = quoted(&c.out),
    );
    let merge = format!(
        "#!/bin/bash
# Merges the {n} shards of the sweep {name} into {out} once every task of the array job
# has succeeded; written by irlab slurm.
#SBATCH --job-name={job}-merge
#SBATCH --dependency=afterok:{array}
#SBATCH --kill-on-invalid-dep=yes
#SBATCH --ntasks=1
#SBATCH --cpus-per-task={cpus}
#SBATCH --open-mode=append
#SBATCH --output={logs}/merge.log
{common}set -u
exec {irlab} merge {out_q}
",
        name = plan.name.escape_debug(),
        out = c.out.display(),
        job = job_name(plan),
        array = array_id.unwrap_or(ARRAY_PLACEHOLDER),
        logs = logs.display(),
        irlab = quoted(&c.irlab),
        out_q = quoted(&c.out),
    );
    (array, merge)
}

/// Submits a script with `sbatch --parsable`; returns its job id.
fn sbatch(script: &Path) -> anyhow::Result<String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .arg(script)
        .output()
        .context("running sbatch")?;
    if !out.status.success() {
        anyhow::bail!(
            "sbatch {} failed ({}): {}",
            script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // `JOBID` or `JOBID;CLUSTER`.
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
        anyhow::bail!(
            "sbatch {} printed {:?}, not a job id",
            script.display(),
            text.trim()
        );
    }
    Ok(id)
}

/// Whether `program` is found on `PATH`.
fn on_path(program: &str) -> bool {
    std::env::var_os("PATH").is_some_and(|paths| {
        std::env::split_paths(&paths).any(|dir| {
            use std::os::unix::fs::PermissionsExt;
            std::fs::metadata(dir.join(program))
                .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        })
    })
}

/// What `submit` did: the scripts, and the submission unless it was a dry run.
pub struct Outcome {
    pub array_script: String,
    pub merge_script: String,
    pub submitted: Option<Submitted>,
    /// The command that shows the shards' progress.
    pub status_command: String,
    pub plan_name: String,
}

/// Checks everything, then (unless a dry run) pins the inputs, writes the scripts and submits
/// them. A refusal changes nothing.
pub fn submit(opts: &SlurmOptions) -> anyhow::Result<Outcome> {
    let checked = check(opts)?;
    let (file_plan, text) = plan::load_with_text(&opts.file).map_err(input_error)?;
    check_sharded_root(&opts.out)?;
    let pinned = pinned_for(&opts.out, &opts.file, &text, opts.tasks)?;
    let plan = pinned.as_ref().map_or(&file_plan, |p| &p.plan);
    if plan
        .points
        .iter()
        .any(|p| matches!(p.advisor, Some(plan::Advisor::External { .. })))
    {
        return Err(input_error(format!(
            "{} has points with external advisors, which attach to one directory on one machine; run it with irlab sweep",
            opts.file.display()
        )));
    }
    if let Some(empty) = crate::sweep::split::shares(plan, opts.tasks)
        .iter()
        .position(|s| s.is_empty())
    {
        share_of(plan, empty, opts.tasks)?;
    }
    let intent = if opts.resume {
        if pinned.is_none() {
            return Err(input_error(format!(
                "--resume: {} holds no sweep set up by irlab slurm ({}/ is missing)",
                opts.out.display(),
                inputs::PINNED_DIR
            )));
        }
        crate::output::Intent::Resume
    } else {
        crate::output::Intent::New
    };
    let mut dir = crate::output::OutputDir::check(
        &opts.out,
        intent,
        "use --resume to submit its shards again, or another --out",
    )
    .map_err(input_error)?;
    if !opts.dry_run && !on_path("sbatch") {
        return Err(input_error(
            "sbatch is not on PATH: irlab slurm submits with Slurm's sbatch (--dry-run prints the scripts without it)",
        ));
    }
    let resolved;
    let inputs: &Inputs = match &pinned {
        Some(p) => &p.inputs,
        None => {
            resolved = Inputs::resolve(plan)?;
            &resolved
        }
    };
    let status_command = format!("{} status {}", quoted(&checked.irlab), quoted(&checked.out));
    if opts.dry_run {
        let (array, merge) = scripts(opts, &checked, plan, None);
        return Ok(Outcome {
            array_script: array,
            merge_script: merge,
            submitted: None,
            status_command,
            plan_name: plan.name.clone(),
        });
    }

    dir.claim("irlab slurm").map_err(input_error)?;
    if pinned.is_none() {
        let hash = plan.hash(&inputs.hash_text());
        if let inputs::Pinning::Lost =
            inputs::pin(&opts.out, &opts.file, &text, plan, inputs, opts.tasks)?
            && inputs::load_pinned(&opts.out)?.plan_hash != hash
        {
            return Err(input_error(format!(
                "a shard pinned other inputs in {} meanwhile; use another --out",
                opts.out.display()
            )));
        }
    }
    let slurm = opts.out.join(SLURM_DIR);
    std::fs::create_dir_all(slurm.join("logs"))
        .with_context(|| format!("making {}", slurm.join("logs").display()))?;
    let write = |name: &str, text: &str| -> anyhow::Result<PathBuf> {
        let path = slurm.join(name);
        crate::output::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    };
    let (array_script, _) = scripts(opts, &checked, plan, None);
    let array = sbatch(&write(ARRAY_SCRIPT, &array_script)?)?;
    let (_, merge_script) = scripts(opts, &checked, plan, Some(&array));
    let merge = match sbatch(&write(MERGE_SCRIPT, &merge_script)?) {
        Ok(id) => id,
        Err(e) => {
            return Err(e.context(format!(
                "the array job {array} is submitted; submit the merge by hand: sbatch {}",
                slurm.join(MERGE_SCRIPT).display()
            )));
        }
    };
    let submitted = Submitted {
        array,
        merge,
        tasks: opts.tasks,
        submitted: crate::sweep::shard::now(),
    };
    crate::output::write_toml(&slurm.join(SUBMITTED), &submitted)?;
    Ok(Outcome {
        array_script,
        merge_script,
        submitted: Some(submitted),
        status_command,
        plan_name: plan.name.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slurm_values_are_checked_as_slurm_reads_them() {
        for good in [
            "30",
            "1:30",
            "2:00:00",
            "1-0",
            "1-12:30",
            "7-00:00:00",
            "UNLIMITED",
        ] {
            check_time(good).unwrap();
        }
        for bad in [
            "", "0", "00:00", "1h", "1-", "-5", "1:2:3:4", "a:b", "1-2-3",
        ] {
            assert!(check_time(bad).is_err(), "{bad}");
        }
        for good in ["4000", "16G", "512m", "0"] {
            check_mem(good).unwrap();
        }
        for bad in ["", "G", "16GB", "1.5G", "-1"] {
            assert!(check_mem(bad).is_err(), "{bad}");
        }
        check_name("--partition", "gpu,cpu-long").unwrap();
        assert!(check_name("--partition", "a b").is_err());
        assert_eq!(
            check_extra("--qos=long  --constraint=avx512").unwrap(),
            ["--qos=long", "--constraint=avx512"]
        );
        for bad in ["qos=long", "--qos='a b'", "--array=0-3", "-c 4"] {
            assert!(check_extra(bad).is_err(), "{bad}");
        }
        assert_eq!(quoted(Path::new("/a b/it's")), "'/a b/it'\\''s'");
    }
}
