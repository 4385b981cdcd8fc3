//! The sweep server with real processes, real shared memory and real files. Each test writes to
//! its own directory, which gives it its own iceoryx2 prefix and root.

use crate::common::{
    assert_refused, finish, irlab, processes_with_args, signal, spawn_irlab, stderr, wait_until,
};
use irlab::ipc::Scope;
use std::fs;
use std::path::{Path, PathBuf};

/// A small sweep over three points of all kinds: two irl points and an aff point.
pub(crate) const SMALL: &str = r#"
name = "small"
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
"#;

/// An irl sweep with a trainer file, long enough to attach a worker by hand.
pub(crate) const ADVISED: &str = r#"
name = "advised"
runs = 60
episodes = 300
[params]
method = "irl"
trainer = "trainer.bin"
[grid]
alpha = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
"#;

/// Several seconds of engine work, for killing things in the middle of it.
pub(crate) const LONG: &str = r#"
name = "long"
runs = 60
episodes = 1000
[params]
method = "aff"
[grid]
alpha = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
"#;

pub(crate) fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    fs::write(&path, text).unwrap();
    path
}

pub(crate) fn sweep(file: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let child = spawn_irlab(&args);
    finish(child, 120)
}

/// `irlab sweep FILE --out OUT` refused (see `assert_refused`).
pub(crate) fn refused(
    file: &Path,
    out: &Path,
    extra: &[&str],
    expected: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    assert_refused(&args, expected)
}

pub(crate) fn assert_clean(out: &Path) {
    let scope = Scope::for_dir(out).unwrap();
    let left = scope.leftover_files();
    assert!(left.is_empty(), "iceoryx2 files left behind: {left:?}");
    let workers = processes_with_args(&["worker", "--attach", scope.dir.to_str().unwrap()]);
    assert!(workers.is_empty(), "workers left running: {workers:?}");
}

/// Whether the sweep in `out` journaled a job (the journal holds more than its header).
pub(crate) fn journaled(out: &Path) -> bool {
    fs::metadata(out.join("journal.bin")).is_ok_and(|m| m.len() > 24)
}

pub(crate) fn episodes(out: &Path) -> Vec<u8> {
    fs::read(out.join("episodes.csv")).unwrap()
}

pub(crate) fn manifest(out: &Path) -> toml::Table {
    fs::read_to_string(out.join("manifest.toml"))
        .unwrap()
        .parse()
        .unwrap()
}

/// `execution.toml`: how the sweep in `out` was run this time.
pub(crate) fn execution(out: &Path) -> toml::Table {
    fs::read_to_string(out.join("execution.toml"))
        .unwrap()
        .parse()
        .unwrap()
}

pub(crate) fn summary_int(out: &Path, key: &str) -> i64 {
    execution(out)["summary"][key].as_integer().unwrap()
}

#[test]
fn results_are_the_same_bytes_for_any_worker_count_and_job_size_and_equal_irlab_run() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "small.toml", SMALL);
    let mut outputs = Vec::new();
    for (workers, job_runs) in [("1", "30"), ("2", "7"), ("3", "4")] {
        let out = dir.path().join(format!("w{workers}"));
        let o = sweep(&file, &out, &["--workers", workers, "--job-runs", job_runs]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_clean(&out);
        outputs.push(episodes(&out));
    }
    assert_eq!(outputs[0], outputs[1]);
    assert_eq!(outputs[0], outputs[2]);

    // Each point's rows are those of `irlab run` with the same parameters and seed.
    let text = String::from_utf8(outputs[0].clone()).unwrap();
    let runs: [&[&str]; 3] = [
        &[
            "--method",
            "irl",
            "--feedback",
            "0.5",
            "--consistency",
            "0.3",
        ],
        &["--method", "irl", "--feedback", "0.5", "--consistency", "1"],
        &["--method", "aff"],
    ];
    for (point, params) in runs.iter().enumerate() {
        let out = dir.path().join(format!("run{point}"));
        let mut args = vec!["run", "--runs", "30", "--episodes", "40", "--seed", "7"];
        args.extend_from_slice(params);
        args.extend(["--out", out.to_str().unwrap()]);
        let o = irlab(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let run = fs::read_to_string(out.join("episodes.csv")).unwrap();
        let expected: Vec<String> = run
            .lines()
            .skip(1)
            .map(|l| format!("{point},{l}"))
            .collect();
        let got: Vec<&str> = text
            .lines()
            .skip(1)
            .filter(|l| l.starts_with(&format!("{point},")))
            .collect();
        assert_eq!(got, expected, "point {point}");
    }
    let header = text.lines().next().unwrap();
    assert!(
        header.starts_with("point,episode,runs,success_rate,"),
        "{header}"
    );

    let points = fs::read_to_string(dir.path().join("w1/points.csv")).unwrap();
    assert_eq!(points.lines().count(), 4);
    assert!(points.lines().nth(3).unwrap().starts_with("2,aff,40,"));
}

/// Runs the long sweep undisturbed, then again sending `sig` to one of its workers once the
/// first job is journaled: the coordinator must say `noticed`, replace the worker and give the
/// same bytes.
fn a_worker_gets_a_signal_mid_sweep(sig: i32, extra: &[&str], noticed: &str) {
    let dir = tempfile::tempdir().unwrap();
    // More runs than `LONG`: with one run per job the sweep still takes a while after its
    // first job is journaled, however fast the kernels step.
    let file = write(
        dir.path(),
        "long.toml",
        &LONG.replace("runs = 60", "runs = 240"),
    );
    let reference = dir.path().join("reference");
    let o = sweep(&file, &reference, &["--workers", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));

    let out = dir.path().join("disturbed");
    // One run per job: many jobs, so the signal lands in the middle however fast the engine is.
    let mut args = vec![
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "2",
        "--job-runs",
        "1",
    ];
    args.extend(extra);
    let child = spawn_irlab(&args);
    wait_until(60, "the first journaled job", || journaled(&out));
    let canonical = out.canonicalize().unwrap();
    // A worker that is stepping, so that it holds a job: on a loaded machine the other may
    // still be starting when the first job is journaled.
    let mut busy = None;
    wait_until(60, "a worker using CPU", || {
        let workers = processes_with_args(&["worker", "--attach", canonical.to_str().unwrap()]);
        let before: Vec<Option<u64>> = workers
            .iter()
            .map(|&w| irlab::ipc::process_cpu_ticks(w as u64))
            .collect();
        std::thread::sleep(std::time::Duration::from_millis(300));
        busy = workers.iter().zip(&before).find_map(|(&w, &b)| {
            let now = irlab::ipc::process_cpu_ticks(w as u64)?;
            (now > b? + 1).then_some(w)
        });
        busy.is_some()
    });
    signal(busy.expect("a busy worker"), sig);
    let o = finish(child, 120);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains(noticed), "{}", stderr(&o));
    assert_eq!(episodes(&out), episodes(&reference));
    assert!(summary_int(&out, "workers_replaced") >= 1);
    assert_clean(&out);
}

#[test]
fn a_worker_killed_mid_sweep_is_replaced_and_nothing_is_lost() {
    a_worker_gets_a_signal_mid_sweep(libc::SIGKILL, &[], "stopped unexpectedly");
}

#[test]
fn a_hung_worker_is_stopped_and_replaced_and_nothing_is_lost() {
    // Alive but making no progress: no exit status, no dead node, only silence.
    a_worker_gets_a_signal_mid_sweep(libc::SIGSTOP, &["--stall-timeout-s", "1"], "seems hung");
}

#[test]
fn a_coordinator_killed_mid_sweep_resumes_from_its_journal_with_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "long.toml", LONG);
    let reference = dir.path().join("reference");
    let o = sweep(&file, &reference, &["--workers", "2", "--job-runs", "10"]);
    assert!(o.status.success(), "{}", stderr(&o));

    let out = dir.path().join("resumed");
    let child = spawn_irlab(&[
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "2",
        "--job-runs",
        "1",
    ]);
    wait_until(60, "some journaled jobs", || {
        fs::metadata(out.join("journal.bin")).is_ok_and(|m| m.len() > 20_000)
    });
    signal(child.id(), libc::SIGKILL);
    let o = finish(child, 30);
    assert!(!o.status.success());
    // Its workers notice that their coordinator is gone and leave.
    let canonical = out.canonicalize().unwrap();
    wait_until(30, "orphaned workers to exit", || {
        processes_with_args(&["worker", "--attach", canonical.to_str().unwrap()]).is_empty()
    });

    // Without --resume the directory is refused.
    refused(&file, &out, &[], &["--resume"]);

    let o = sweep(&file, &out, &["--resume", "--workers", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(summary_int(&out, "jobs_from_journal") > 0);
    assert_eq!(episodes(&out), episodes(&reference));
    assert_clean(&out);
}

#[test]
fn sigterm_stops_coordinator_and_workers_cleanly_and_the_sweep_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "long.toml", LONG);
    let out = dir.path().join("stopped");
    let child = spawn_irlab(&[
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "2",
        "--job-runs",
        "1",
    ]);
    wait_until(60, "the first journaled job", || journaled(&out));
    signal(child.id(), libc::SIGTERM);
    let o = finish(child, 60);
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(stderr(&o).contains("--resume"), "{}", stderr(&o));
    let scope = Scope::for_dir(&out).unwrap();
    let workers = processes_with_args(&["worker", "--attach", scope.dir.to_str().unwrap()]);
    assert!(
        workers.is_empty(),
        "workers left running: {workers:?}; {}",
        stderr(&o)
    );
    assert_clean(&out);
    assert!(!out.join("episodes.csv").exists());

    let o = sweep(&file, &out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = dir.path().join("reference");
    let o = sweep(&file, &reference, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(episodes(&out), episodes(&reference));
}

#[test]
fn a_bad_sweep_file_exits_with_2_and_its_line_and_column_before_any_process_starts() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(
        dir.path(),
        "bad.toml",
        "name = \"bad\"\nruns = 10\n[params]\nmethod = \"irl\"\n[grid]\nconsistency = [0.5, 1.5]\n",
    );
    let out = dir.path().join("out");
    refused(&file, &out, &[], &["bad.toml:6:21:", "consistency = 1.5"]);
    assert!(!out.exists(), "nothing written for a bad plan");

    let typo = write(dir.path(), "typo.toml", "name = \"t\"\nepisods = 5\n");
    refused(&typo, &out, &[], &["typo.toml:2:1:"]);
}

#[test]
fn a_worker_that_cannot_run_its_job_fails_the_sweep_with_its_message() {
    // A misbehaving advisor publishes a damaged table under the default trainer's name (the
    // default trainer of oracle affordances).
    let dir = tempfile::tempdir().unwrap();
    let text = SMALL.replace("feedback = 0.5", "feedback = 0.5\naffordances = \"oracle\"");
    let file = write(dir.path(), "small.toml", &text);
    let out = dir.path().join("out");
    fs::create_dir(&out).unwrap();
    let scope = Scope::for_dir(&out).unwrap();
    let node = scope.node("test-bad-advisor").unwrap();
    let checksum = crate::common::trainer().checksum();
    let service = irlab::ipc::trainer_service(&node, checksum).unwrap();
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(5)
        .create()
        .unwrap();
    let sample = publisher.loan_slice_uninit(5).unwrap();
    sample.write_from_fn(|_| 0.5).send().unwrap();

    let mut child = spawn_irlab(&[
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "2",
    ]);
    // Deliver the table to workers as they subscribe, as a real advisor would.
    wait_until(60, "the sweep to fail", || {
        use iceoryx2::port::update_connections::UpdateConnections;
        let _ = publisher.update_connections();
        child.try_wait().unwrap().is_some()
    });
    let o = finish(child, 10);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("could not run point"), "{err}");
    assert!(err.contains("is 5 values"), "{err}");
    let workers = processes_with_args(&["worker", "--attach", scope.dir.to_str().unwrap()]);
    assert!(workers.is_empty(), "workers left running: {workers:?}");
}

#[test]
fn a_standalone_advisor_serves_the_trainer_table_and_attached_workers_help() {
    let dir = tempfile::tempdir().unwrap();
    let trainer = dir.path().join("trainer.bin");
    let o = irlab(&["train-trainer", "--out", trainer.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let file = write(dir.path(), "advised.toml", ADVISED);

    let reference = dir.path().join("reference");
    let o = sweep(&file, &reference, &[]);
    assert!(o.status.success(), "{}", stderr(&o));

    let out = dir.path().join("out");
    let advisor = spawn_irlab(&[
        "advisor",
        "--trainer",
        trainer.to_str().unwrap(),
        "--attach",
        out.to_str().unwrap(),
    ]);
    let scope = Scope::for_dir(&{
        wait_until(30, "the advisor's directory", || out.is_dir());
        out.clone()
    })
    .unwrap();
    let node = scope.node("test-observer").unwrap();
    let checksum = irlab::trainer::Trainer::load(&trainer).unwrap().checksum();
    wait_until(30, "the advisor to publish", || {
        use iceoryx2::prelude::PortFactory;
        irlab::ipc::trainer_service(&node, checksum)
            .unwrap()
            .dynamic_config()
            .number_of_publishers()
            > 0
    });

    let coordinator = spawn_irlab(&[
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "1",
        "--job-runs",
        "2",
    ]);
    wait_until(60, "the first journaled job", || journaled(&out));
    let helper = spawn_irlab(&["worker", "--attach", out.to_str().unwrap()]);
    let o = finish(coordinator, 120);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("published by an advisor process"),
        "{}",
        stderr(&o)
    );
    let h = finish(helper, 30);
    assert!(h.status.success(), "{}", stderr(&h));
    assert_eq!(episodes(&out), episodes(&reference));

    let workers = execution(&out)["workers_seen"].as_array().unwrap().clone();
    let attached: Vec<_> = workers
        .iter()
        .filter(|w| !w["spawned"].as_bool().unwrap())
        .collect();
    assert_eq!(attached.len(), 1, "{workers:?}");
    assert!(
        attached[0]["jobs"].as_integer().unwrap() >= 1,
        "{workers:?}"
    );

    drop(node);
    signal(advisor.id(), libc::SIGTERM);
    let a = finish(advisor, 30);
    assert!(a.status.success(), "{}", stderr(&a));
    assert_clean(&out);
}

#[test]
fn two_sweeps_at_once_do_not_interfere() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "small.toml", SMALL);
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    let ca = spawn_irlab(&[
        "sweep",
        file.to_str().unwrap(),
        "--out",
        a.to_str().unwrap(),
        "--job-runs",
        "3",
    ]);
    let cb = spawn_irlab(&[
        "sweep",
        file.to_str().unwrap(),
        "--out",
        b.to_str().unwrap(),
        "--job-runs",
        "5",
    ]);
    let (oa, ob) = (finish(ca, 120), finish(cb, 120));
    assert!(oa.status.success(), "{}", stderr(&oa));
    assert!(ob.status.success(), "{}", stderr(&ob));
    assert_eq!(episodes(&a), episodes(&b));
    assert_clean(&a);
    assert_clean(&b);
}

#[test]
fn every_example_sweep_validates_against_the_schema_and_plans() {
    let schema: serde_json::Value = serde_json::from_str(
        &fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("schemas/sweep.schema.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let mut seen = 0;
    for entry in fs::read_dir(irlab::sweep::plan::example_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let value: toml::Table = toml::from_str(&fs::read_to_string(&path).unwrap()).unwrap();
        let json = serde_json::to_value(&value).unwrap();
        let errors: Vec<String> = validator
            .iter_errors(&json)
            .map(|e| e.to_string())
            .collect();
        assert!(errors.is_empty(), "{}: {errors:?}", path.display());
        irlab::sweep::plan::load(&path).unwrap_or_else(|e| panic!("{e}"));
        seen += 1;
    }
    assert!(seen >= 3, "only {seen} example sweeps");

    // The schema and the parser agree on mistakes too.
    for bad in [
        "name = \"x\"\nrunz = 3\n",
        "name = \"x\"\n[params]\nconsistancy = 0.5\n",
        "name = \"x\"\n[params]\nalpha = 0\n",
        "name = \"x\"\n[grid]\nfeedback = [0.5, 2.0]\n",
        "name = \"x\"\n[params]\nmethod = \"sarsa\"\n",
    ] {
        let value: toml::Table = toml::from_str(bad).unwrap();
        let json = serde_json::to_value(&value).unwrap();
        assert!(!validator.is_valid(&json), "schema accepts {bad:?}");
        assert!(
            irlab::sweep::plan::parse(bad, "x.toml", Path::new(".")).is_err(),
            "parser accepts {bad:?}"
        );
    }
}
