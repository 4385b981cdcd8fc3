//! A sweep split into shards run one after another on this machine, merged: the same bytes as
//! the sweep on one machine, whatever the shard count, kills and reruns; every shard merge
//! cannot use is named; inputs are pinned once; `irlab slurm --dry-run` and its refusals.

use crate::common::{
    assert_refused, assert_refused_with, finish, irlab, irlab_command, processes_with_args, signal,
    spawn_irlab, stderr, wait_until,
};
use crate::sweep::{LONG, assert_clean, sweep, write};
use std::fs;
use std::path::{Path, PathBuf};

/// Every kind of point, and an evaluating one (so that evals.csv is written).
pub(crate) const SHARDED: &str = r#"
name = "sharded"
runs = 30
episodes = 40
seed = 7
[params]
method = "irl"
feedback = 0.5
[grid]
consistency = [0.3, 1.0]
[[points]]
method = "aff"
eval_every = 10
[[points]]
method = "rl"
"#;

/// The files a merge must give exactly as the sweep on one machine.
pub(crate) const SAME_BYTES: [&str; 6] = [
    "episodes.csv",
    "points.csv",
    "sweep.toml",
    "manifest.toml",
    "summary.csv",
    "evals.csv",
];

pub(crate) fn assert_same_results(merged: &Path, reference: &Path) {
    for name in SAME_BYTES {
        let (a, b) = (reference.join(name), merged.join(name));
        assert_eq!(a.exists(), b.exists(), "{name}");
        if a.exists() {
            assert!(
                fs::read(&a).unwrap() == fs::read(&b).unwrap(),
                "{name} differs between {} and {}",
                a.display(),
                b.display()
            );
        }
    }
}

fn shard(file: &Path, out: &Path, shard: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--shard",
        shard,
    ];
    args.extend_from_slice(extra);
    finish(spawn_irlab(&args), 120)
}

fn merge(out: &Path) -> std::process::Output {
    irlab(&["merge", out.to_str().unwrap()])
}

fn status(out: &Path) -> String {
    let o = irlab(&["status", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8(o.stdout).unwrap()
}

/// The files irlab wrote at the top of a sharded sweep's directory (not its subdirectories).
fn results_in(out: &Path) -> Vec<String> {
    let mut names: Vec<String> = fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| e.file_name().into_string().unwrap())
        .collect();
    names.sort();
    names
}

#[test]
fn shards_run_one_after_another_merge_to_the_bytes_of_the_sweep_on_one_machine() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "sharded.toml", SHARDED);
    let reference = dir.path().join("reference");
    let o = sweep(&file, &reference, &["--workers", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(reference.join("evals.csv").exists());
    for n in [1, 3, 4] {
        let out = dir.path().join(format!("shards{n}"));
        for i in 0..n {
            let o = shard(&file, &out, &format!("{i}/{n}"), &["--workers", "2"]);
            assert!(o.status.success(), "{}", stderr(&o));
            assert!(
                stderr(&o).contains(&format!("shard {i}/{n} of")),
                "{}",
                stderr(&o)
            );
            assert_clean(&out.join("shards").join(i.to_string()));
        }
        // A shard writes only under DIR/shards/I (and the first pins the inputs).
        assert!(results_in(&out).is_empty(), "{:?}", results_in(&out));
        let text = status(&out);
        assert!(text.contains(&format!("{n} shards, {n} done")), "{text}");
        assert!(text.contains("irlab merge"), "{text}");
        let o = merge(&out);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_same_results(&out, &reference);
        assert!(status(&out).contains("merged into"));
        // Merging again gives the same bytes.
        let o = merge(&out);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_same_results(&out, &reference);
        let execution: toml::Table = fs::read_to_string(out.join("execution.toml"))
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(execution["shard"].as_array().unwrap().len(), n);
    }
}

#[test]
fn a_shard_killed_midway_and_run_again_resumes_and_merges_to_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "long.toml", LONG);
    let reference = dir.path().join("reference");
    let o = sweep(&file, &reference, &["--workers", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));

    let out = dir.path().join("sharded");
    let args = [
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--shard",
        "0/2",
        "--workers",
        "2",
        "--job-runs",
        "1",
    ];
    let journal = out.join("shards/0/journal.bin");
    let child = spawn_irlab(&args);
    wait_until(60, "some journaled jobs of shard 0", || {
        fs::metadata(&journal).is_ok_and(|m| m.len() > 20_000)
    });
    signal(child.id(), libc::SIGKILL);
    let o = finish(child, 30);
    assert!(!o.status.success());
    let canonical = out.join("shards/0").canonicalize().unwrap();
    wait_until(30, "orphaned workers to exit", || {
        processes_with_args(&["worker", "--attach", canonical.to_str().unwrap()]).is_empty()
    });
    let text = status(&out);
    assert!(text.contains("shard 0: in progress"), "{text}");
    assert!(text.contains("shard 1: not started"), "{text}");
    let o = merge(&out);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    // Killed while it wrote a record, its journal ends in a torn one.
    assert!(
        err.contains("shard 0 is incomplete") || err.contains("shard 0's journal ends in a torn"),
        "{err}"
    );
    assert!(err.contains("shard 1 is not started"), "{err}");

    // The same command again, as a requeued task runs it: it carries on from its journal.
    let o = finish(spawn_irlab(&args), 120);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("from the journal"), "{}", stderr(&o));
    let o = shard(&file, &out, "1/2", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = merge(&out);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_same_results(&out, &reference);
    assert_clean(&out.join("shards/0"));
}

#[test]
fn merge_refuses_missing_foreign_and_torn_shards_naming_each_and_writing_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "sharded.toml", SHARDED);
    let reference = dir.path().join("reference");
    let o = sweep(&file, &reference, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("out");
    let o_ = out.to_str().unwrap();

    // Nothing set up there yet.
    fs::create_dir(&out).unwrap();
    assert_refused(&["merge", o_], &["holds no sharded sweep"]);
    assert_refused(&["status", o_], &["holds no sharded sweep"]);

    let o = shard(&file, &out, "1/4", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_refused(
        &["merge", o_],
        &[
            "shard 0 is not started",
            "shard 2 is not started",
            "shard 3 is not started",
            "nothing was written",
        ],
    );
    for i in [0, 2, 3] {
        let o = shard(&file, &out, &format!("{i}/4"), &[]);
        assert!(o.status.success(), "{}", stderr(&o));
    }

    // A shard of another plan in place of shard 2.
    let other = write(
        dir.path(),
        "other.toml",
        &SHARDED.replace("seed = 7", "seed = 8"),
    );
    let foreign = dir.path().join("foreign");
    let o = shard(&other, &foreign, "2/4", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mine = dir.path().join("mine");
    fs::rename(out.join("shards/2"), &mine).unwrap();
    fs::rename(foreign.join("shards/2"), out.join("shards/2")).unwrap();
    assert_refused(&["merge", o_], &["shard 2 belongs to another plan"]);
    fs::remove_dir_all(out.join("shards/2")).unwrap();
    fs::rename(&mine, out.join("shards/2")).unwrap();

    // A torn last record of shard 3's journal.
    let journal = out.join("shards/3/journal.bin");
    let pristine = fs::read(&journal).unwrap();
    let mut torn = pristine.clone();
    torn.extend_from_slice(&[90, 0, 0, 0, 1, 2, 3]);
    fs::write(&journal, &torn).unwrap();
    assert_refused(&["merge", o_], &["shard 3's journal ends in a torn record"]);
    assert!(status(&out).contains("torn"));
    // A shard that has lost its manifest (stopped before it finished).
    fs::rename(out.join("shards/0/manifest.toml"), dir.path().join("m")).unwrap();
    assert_refused(
        &["merge", o_],
        &[
            "shard 0 has every run but no manifest.toml",
            "shard 3's journal",
        ],
    );
    assert!(
        results_in(&out).is_empty(),
        "a refused merge writes nothing: {:?}",
        results_in(&out)
    );

    // Run again, each shard finishes what it lacks: the torn record is cut off.
    for i in [0, 3] {
        let o = shard(&file, &out, &format!("{i}/4"), &[]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(fs::read(&journal).unwrap(), pristine);
    let o = merge(&out);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_same_results(&out, &reference);
}

fn train_trainer(path: &Path, seed: &str) {
    let o = irlab(&[
        "train-trainer",
        "--seed",
        seed,
        "--force",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

fn pinned_trainer(out: &Path) -> PathBuf {
    fs::read_dir(out.join("inputs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "trainer"))
        .expect("a pinned trainer")
}

#[test]
fn inputs_are_pinned_once_and_shards_and_merge_refuse_inputs_that_differ() {
    let dir = tempfile::tempdir().unwrap();
    let trainer = dir.path().join("trainer.bin");
    train_trainer(&trainer, "20170101");
    let text = "name = \"pinned\"\nruns = 12\nepisodes = 30\n[params]\nmethod = \"irl\"\ntrainer = \"trainer.bin\"\n[grid]\nfeedback = [0.2, 0.8]\n[[points]]\nmethod = \"aff\"\n";
    let file = write(dir.path(), "pinned.toml", text);
    let reference = dir.path().join("reference");
    let o = sweep(&file, &reference, &[]);
    assert!(o.status.success(), "{}", stderr(&o));

    let out = dir.path().join("out");
    let o = shard(&file, &out, "0/2", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The trainer file changes after the first shard: the second still uses the pinned one.
    train_trainer(&trainer, "5");
    let o = shard(&file, &out, "1/2", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = merge(&out);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_same_results(&out, &reference);

    let (f, o_) = (file.to_str().unwrap(), out.to_str().unwrap());
    // Another shard count than the directory was set up for.
    assert_refused(
        &["sweep", f, "--out", o_, "--shard", "0/3"],
        &["split into 2 shards, not 3"],
    );
    // A pinned input damaged after it was pinned: named by the shard and by the merge.
    let pinned = pinned_trainer(&out);
    let bytes = fs::read(&pinned).unwrap();
    let mut damaged = bytes.clone();
    let at = damaged.len() - 10;
    damaged[at] ^= 0x40;
    fs::write(&pinned, &damaged).unwrap();
    let name = pinned.file_name().unwrap().to_str().unwrap();
    assert_refused(&["sweep", f, "--out", o_, "--shard", "0/2"], &[name]);
    assert_refused(&["merge", o_], &[name]);
    fs::write(&pinned, &bytes).unwrap();
    // The sweep file changed since the directory was set up.
    fs::write(&file, text.replace("runs = 12", "runs = 13")).unwrap();
    assert_refused(
        &["sweep", f, "--out", o_, "--shard", "1/2"],
        &["differs from the sweep file"],
    );
    // A shard count the plan cannot fill, and shard numbers that are no shard.
    let tiny = write(
        dir.path(),
        "tiny.toml",
        "name = \"tiny\"\nruns = 2\nepisodes = 3\n",
    );
    let t = tiny.to_str().unwrap();
    let elsewhere = dir.path().join("elsewhere");
    let e = elsewhere.to_str().unwrap();
    assert_refused(
        &["sweep", t, "--out", e, "--shard", "4/5"],
        &["5 shards", "too few"],
    );
    for bad in ["3/3", "a/b", "0/0", "1", "1/-2"] {
        assert_refused(
            &["sweep", t, "--out", e, "--shard", bad],
            &["--shard", "I/N"],
        );
    }
    // A one-machine sweep's directory is no place for shards.
    assert_refused(
        &[
            "sweep",
            t,
            "--out",
            reference.to_str().unwrap(),
            "--shard",
            "0/1",
        ],
        &["holds a sweep run on one machine"],
    );
    assert!(!elsewhere.exists());
}

#[test]
fn slurm_dry_run_prints_scripts_with_the_options_asked_for_and_bad_options_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "sharded.toml", SHARDED);
    let out = dir.path().join("out");
    let (f, o_) = (file.to_str().unwrap(), out.to_str().unwrap());
    let o = irlab_command()
        .args([
            "slurm",
            f,
            "--out",
            o_,
            "--tasks",
            "3",
            "--cpus-per-task",
            "2",
            "--partition",
            "long",
            "--time",
            "1-12:00:00",
            "--mem",
            "4G",
            "--account",
            "lab42",
            "--extra",
            "--qos=big --constraint=avx512",
            "--dry-run",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    let exe = Path::new(env!("CARGO_BIN_EXE_irlab")).display().to_string();
    let logs = std::path::absolute(&out).unwrap().join("slurm/logs");
    for line in [
        "#SBATCH --array=0-2",
        "#SBATCH --cpus-per-task=2",
        "#SBATCH --requeue",
        "#SBATCH --partition=long",
        "#SBATCH --time=1-12:00:00",
        "#SBATCH --mem=4G",
        "#SBATCH --account=lab42",
        "#SBATCH --qos=big",
        "#SBATCH --constraint=avx512",
        "#SBATCH --dependency=afterok:",
        "#SBATCH --kill-on-invalid-dep=yes",
        "--shard \"$SLURM_ARRAY_TASK_ID/3\" --workers 2",
        &format!("#SBATCH --output={}/shard-%a.log", logs.display()),
        &format!("#SBATCH --output={}/merge.log", logs.display()),
        &format!("exec '{exe}' sweep"),
        &format!("exec '{exe}' merge"),
    ] {
        assert!(text.contains(line), "{line:?} not in\n{text}");
    }
    assert!(!out.exists(), "a dry run writes nothing");

    // IRLAB_BIN names the binary the scripts run.
    let o = irlab_command()
        .env("IRLAB_BIN", "/bin/true")
        .args(["slurm", f, "--out", o_, "--tasks", "2", "--dry-run"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("exec '/bin/true' sweep"));

    let base = ["slurm", f, "--out", o_, "--dry-run"];
    let refused = |extra: &[&str], expected: &[&str]| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        assert_refused(&args, expected);
    };
    refused(&["--tasks", "0"], &["--tasks 0"]);
    refused(&["--tasks", "20000"], &["--tasks 20000", "10000"]);
    refused(&["--tasks", "100000"], &["--tasks 100000"]);
    refused(&["--tasks", "1000"], &["1000 shards", "too few"]);
    refused(
        &["--tasks", "2", "--cpus-per-task", "0"],
        &["--cpus-per-task 0"],
    );
    refused(
        &["--tasks", "2", "--time", "forever"],
        &["--time \"forever\""],
    );
    refused(
        &["--tasks", "2", "--time", "0:00"],
        &["--time \"0:00\"", "not zero"],
    );
    refused(&["--tasks", "2", "--mem", "lots"], &["--mem \"lots\""]);
    refused(
        &["--tasks", "2", "--partition", "a b"],
        &["--partition \"a b\""],
    );
    refused(
        &["--tasks", "2", "--account", "x;y"],
        &["--account \"x;y\""],
    );
    refused(
        &["--tasks", "2", "--extra", "qos=big"],
        &["\"qos=big\" is not an sbatch option"],
    );
    refused(
        &["--tasks", "2", "--extra", "--array=1-9"],
        &["set by irlab slurm"],
    );
    assert_refused_with(
        &[("IRLAB_BIN", "irlab")],
        &["slurm", f, "--out", o_, "--tasks", "2", "--dry-run"],
        &["IRLAB_BIN=irlab", "absolute path"],
    );
    let spaced = dir.path().join("an out");
    assert_refused(
        &[
            "slurm",
            f,
            "--out",
            spaced.to_str().unwrap(),
            "--tasks",
            "2",
            "--dry-run",
        ],
        &["cannot carry"],
    );
    // Without --dry-run it needs sbatch.
    assert_refused_with(
        &[("PATH", "/nonexistent")],
        &["slurm", f, "--out", o_, "--tasks", "2"],
        &["sbatch is not on PATH"],
    );
    assert!(!out.exists() && !spaced.exists(), "refusals write nothing");
}
