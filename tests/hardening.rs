//! Hardening, class by class, with real processes, files and shared memory: a refused command
//! destroys nothing; data from files is checked against what it claims to be; every count is
//! bounded before work starts; a refusal leaves no residue; the smaller things users hit;
//! signals reach every thread, inputs are part of the plan, and a dead helper is noticed.

use crate::advice::{attach, stop, trainer};
use crate::common::{
    assert_refused, finish, irlab, irlab_command, processes_with_args, signal, spawn_irlab, stderr,
    wait_until,
};
use crate::sweep::{
    ADVISED, LONG, SMALL, assert_clean, episodes, journaled, manifest, refused, sweep, write,
};
use irlab::ipc::Scope;
use irlab::sweep::journal::{Journal, max_body};
use std::fs;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// A sweep its only worker takes long over; the tests stop that worker to hold it open.
const HELD: &str = r#"
name = "held"
runs = 40
episodes = 300
[params]
method = "aff"
affordances = "oracle"
[grid]
alpha = [0.2, 0.4, 0.6]
"#;

/// Every file of `dir` with its bytes.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            let name = e.file_name().into_string().unwrap();
            (name, fs::read(e.path()).unwrap_or_default())
        })
        .collect();
    files.sort();
    files
}

/// The workers of the sweep writing to `out`.
fn workers_of(out: &Path) -> Vec<u32> {
    let canonical = out.canonicalize().unwrap();
    processes_with_args(&["worker", "--attach", canonical.to_str().unwrap()])
}

fn rows_runs(out: &Path) -> Vec<u64> {
    csv::Reader::from_path(out.join("episodes.csv"))
        .unwrap()
        .records()
        .map(|r| r.unwrap()[2].parse().unwrap())
        .collect()
}

// 1. A refused command must not destroy anything.

#[test]
fn commands_refused_in_a_directory_a_sweep_writes_to_change_nothing_there() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "held.toml", HELD);
    let out = dir.path().join("held");
    let child = spawn_irlab(&[
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "1",
        "--job-runs",
        "1",
    ]);
    wait_until(60, "the first journaled job", || journaled(&out));
    let workers = workers_of(&out);
    assert_eq!(workers.len(), 1, "{workers:?}");
    // Held open: its worker stopped, the coordinator alive and holding the directory.
    signal(workers[0], libc::SIGSTOP);
    std::thread::sleep(std::time::Duration::from_millis(300));
    let before = snapshot(&out);
    let o = out.to_str().unwrap();
    let f = file.to_str().unwrap();
    for args in [
        &["sweep", f, "--out", o, "--force"][..],
        &["sweep", f, "--out", o, "--resume"],
        &[
            "run",
            "--method",
            "aff",
            "--runs",
            "2",
            "--episodes",
            "2",
            "--out",
            o,
            "--force",
        ],
    ] {
        assert_refused(args, &["another irlab command (irlab sweep, process"]);
        assert_eq!(snapshot(&out), before, "{args:?} changed {o}");
    }
    signal(workers[0], libc::SIGCONT);
    let done = finish(child, 120);
    assert!(done.status.success(), "{}", stderr(&done));
    assert_eq!(rows_runs(&out), vec![40; 900]);
    assert!(!out.join("run.toml").exists());
    assert!(!out.join(".lock").exists(), "the lock goes with its holder");
    assert_clean(&out);
}

#[test]
fn a_refused_start_leaves_nothing_that_blocks_the_corrected_command() {
    let dir = tempfile::tempdir().unwrap();
    let missing = SMALL.replace(
        "feedback = 0.5",
        "feedback = 0.5\ntrainer = \"missing.bin\"",
    );
    let file = write(dir.path(), "small.toml", &missing);
    let out = dir.path().join("out");
    refused(&file, &out, &[], &["missing.bin"]);
    assert!(!out.exists(), "a refused start makes no directory");
    let file = write(dir.path(), "small.toml", SMALL);
    let o = sweep(&file, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));

    // Another directory's coordinator in the scope this one would use (a collision of
    // scope ids): refused before anything is made.
    let other = dir.path().join("other");
    let scope = Scope::for_dir(&other).unwrap();
    let node = scope.node(irlab::ipc::COORDINATOR_NODE).unwrap();
    let o = sweep(&file, &other, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("shared-memory scope"), "{}", stderr(&o));
    assert!(!other.exists());
    drop(node);
    scope.tidy();
    let o = sweep(&file, &other, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(episodes(&other), episodes(&out));
}

#[test]
fn resume_removes_temporaries_and_reports_the_work_done_now() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "small.toml", SMALL);
    let out = dir.path().join("out");
    let o = sweep(&file, &out, &["--job-runs", "10"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = episodes(&out);
    // What a coordinator killed while writing its final files leaves.
    fs::write(out.join("episodes.csv.tmp4242"), "partial").unwrap();
    fs::write(out.join("manifest.toml.tmp4242"), "partial").unwrap();
    let o = sweep(&file, &out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(episodes(&out), reference);
    let names: Vec<_> = snapshot(&out).into_iter().map(|(n, _)| n).collect();
    assert_eq!(
        names,
        [
            "episodes.csv",
            "execution.toml",
            "journal.bin",
            "manifest.toml",
            "points.csv",
            "summary.csv",
            "sweep.toml"
        ]
    );
    // Every job came from the journal: no work now, and no rate made of it.
    let err = stderr(&o);
    assert!(err.contains(" 0 env-steps run now"), "{err}");
    assert!(err.contains("9 of 9 jobs from the journal"), "{err}");
    assert!(err.contains("(0.0 M env-steps/s"), "{err}");
}

// 2. Data from files is validated against the plan, never trusted.

#[test]
fn journal_records_are_checked_against_the_plan_and_damage_is_located() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "small.toml", SMALL);
    let out = dir.path().join("out");
    let o = sweep(&file, &out, &["--job-runs", "10"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = episodes(&out);
    let path = out.join("journal.bin");
    let pristine = fs::read(&path).unwrap();
    let hash = u64::from_str_radix(manifest(&out)["plan_hash"].as_str().unwrap(), 16).unwrap();
    let mut entries = Vec::new();
    let intact = Journal::read(&path, hash, max_body(40), |e| {
        entries.push(e);
        Ok(())
    })
    .unwrap();
    assert_eq!(intact.records, 9);

    // A record with a valid checksum for runs the plan does not have.
    let mut beyond = entries[0].clone();
    (beyond.run_start, beyond.run_end) = (100_000, 100_010);
    let mut journal = Journal::resume(&path, &intact).unwrap();
    journal.write(&beyond.as_ref()).unwrap();
    drop(journal);
    let written = fs::read(&path).unwrap();
    refused(
        &file,
        &out,
        &["--resume"],
        &[
            &format!("record 9 (byte {})", pristine.len()),
            "runs 100000..100010",
            "runs 0..30",
        ],
    );
    assert_eq!(
        fs::read(&path).unwrap(),
        written,
        "a refusal changes nothing"
    );

    // Sums that no 10 runs give.
    let mut wrong = entries[0].clone();
    wrong.episodes[3].successes += 1;
    fs::write(&path, &pristine).unwrap();
    let mut journal = Journal::resume(&path, &intact).unwrap();
    journal.write(&wrong.as_ref()).unwrap();
    drop(journal);
    refused(
        &file,
        &out,
        &["--resume"],
        &["record 9", "episode 4", "in 10 runs"],
    );

    // Damage in the middle is not a torn tail: refused, where it is said, and kept.
    let mut damaged = pristine.clone();
    damaged[24 + 8 + 3] ^= 0x10;
    fs::write(&path, &damaged).unwrap();
    let o = refused(
        &file,
        &out,
        &["--resume"],
        &["damaged at byte 24 (record 0)"],
    );
    assert!(
        !stderr(&o).contains("incomplete last record"),
        "{}",
        stderr(&o)
    );
    assert_eq!(fs::read(&path).unwrap(), damaged);

    // A damaged header is damage, not a sweep file that changed.
    let mut header = pristine.clone();
    header[13] ^= 1;
    fs::write(&path, &header).unwrap();
    let o = refused(&file, &out, &["--resume"], &["header fails its checksum"]);
    assert!(!stderr(&o).contains("sweep file"), "{}", stderr(&o));

    // A torn last record is cut off, its job redone, the bytes the same.
    let mut torn = pristine.clone();
    torn.extend_from_slice(&[90, 0, 0, 0, 1, 2, 3]);
    fs::write(&path, &torn).unwrap();
    let o = sweep(&file, &out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(episodes(&out), reference);
    assert_eq!(fs::read(&path).unwrap(), pristine);
}

/// A trainer file with a valid checksum around `q`.
fn trainer_file(dir: &Path, name: &str, q: Vec<f32>) -> PathBuf {
    let path = dir.join(name);
    let kind = irlab::fileformat::Kind {
        magic: irlab_schemas::files::TRAINER_MAGIC,
        version: irlab_schemas::files::TRAINER_VERSION,
        name: "trainer",
        max_bytes: 1 << 16,
    };
    let body = irlab_schemas::files::TrainerFile {
        states: 46,
        actions: 8,
        training: crate::common::trainer().training().clone(),
        q,
    };
    fs::write(&path, irlab::fileformat::encode(kind, &body)).unwrap();
    path
}

#[test]
fn trainers_that_do_not_solve_the_task_are_refused_wherever_they_are_loaded() {
    let dir = tempfile::tempdir().unwrap();
    let good = crate::common::trainer().q().to_vec();
    let mut nan = good.clone();
    nan[5] = f32::NAN;
    let files = [
        (
            trainer_file(dir.path(), "negated.bin", good.iter().map(|v| -v).collect()),
            "greedy policy",
        ),
        (
            trainer_file(dir.path(), "zero.bin", vec![0.0; 368]),
            "greedy policy",
        ),
        (
            trainer_file(dir.path(), "nan.bin", nan),
            "Q(state 0, action 5) = NaN",
        ),
    ];
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    for (path, why) in &files {
        let t = path.to_str().unwrap();
        let expected = [t, "no usable trainer", why];
        assert_refused(
            &[
                "run",
                "--method",
                "irl",
                "--trainer",
                t,
                "--runs",
                "2",
                "--out",
                o,
            ],
            &expected,
        );
        let text = format!(
            "name = \"t\"\nruns = 2\nepisodes = 2\n[params]\nmethod = \"irl\"\ntrainer = \"{t}\"\n"
        );
        let file = write(dir.path(), "t.toml", &text);
        refused(&file, &out, &[], &expected);
        assert_refused(&["advisor", "--trainer", t, "--attach", o], &expected);
        assert_refused(&["trainer-table", "--trainer", t], &expected);
    }
    assert!(!out.exists());
}

// 3. Limits are checked before work, with the cost stated.

#[test]
fn every_count_is_bounded_before_work_starts() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    let run = |extra: &[&str], expected: &[&str]| {
        let mut args = vec!["run", "--out", o];
        args.extend_from_slice(extra);
        assert_refused(&args, expected);
    };
    let aff = |extra: &[&'static str]| [&["--method", "aff"][..], extra].concat();
    run(
        &aff(&["--episodes", "4000000000"]),
        &["--episodes 4000000000: at most", "of memory"],
    );
    run(
        &aff(&["--batch", "100000000"]),
        &["--batch 100000000: at most", "of memory"],
    );
    run(
        &aff(&["--threads", "100000"]),
        &["--threads 100000: at most 1024"],
    );
    run(
        &aff(&["--runs", "18446744073709551615"]),
        &["--runs", "64 bits"],
    );
    run(
        &aff(&["--runs", "100000", "--episodes", "100000", "--per-run"]),
        &["--runs 100000: at most", "runs.csv"],
    );
    run(
        &[
            "--method",
            "irl",
            "--advisor",
            "external",
            "--advice-timeout-ms",
            "18446744073709551615",
        ],
        &["--advice-timeout-ms", "49 days"],
    );
    run(
        &["--method", "irl", "--trainer", "/dev/zero"],
        &["/dev/zero is a device"],
    );

    let file = |name: &str, text: &str| write(dir.path(), name, text);
    let runs = file(
        "runs.toml",
        "name = \"r\"\nruns = 9223372036854775807\n[params]\nmethod = \"aff\"\n",
    );
    refused(
        &runs,
        &out,
        &[],
        &["runs.toml: runs = 9223372036854775807", "64 bits"],
    );
    let alphas = vec!["0.5"; 100].join(", ");
    let epsilons = vec!["0.1"; 1000].join(", ");
    let grid = file(
        "grid.toml",
        &format!(
            "name = \"g\"\n[params]\nmethod = \"aff\"\n[grid]\nalpha = [{alphas}]\ngamma = [{alphas}]\nepsilon = [{epsilons}]\n"
        ),
    );
    refused(
        &grid,
        &out,
        &[],
        &["grid.toml:5:1", "10000000 points", "at most 100000"],
    );
    let points = file(
        "points.toml",
        &format!(
            "name = \"p\"\n[params]\nmethod = \"aff\"\n{}",
            "[[points]]\nalpha = 0.5\n".repeat(250_000)
        ),
    );
    refused(
        &points,
        &out,
        &[],
        &["points.toml is ", "at most 4194304 bytes"],
    );
    let zero = file(
        "zero.toml",
        "name = \"z\"\n[params]\nmethod = \"irl\"\ntrainer = \"/dev/zero\"\n",
    );
    refused(&zero, &out, &[], &["/dev/zero is a device"]);
    let small = file("small.toml", SMALL);
    refused(
        &small,
        &out,
        &["--batch", "100000000"],
        &["--batch 100000000: at most"],
    );

    // A FIFO is refused, not waited on (the watchdog fails the test if it were).
    let fifo = dir.path().join("fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let child = spawn_irlab(&[
        "run",
        "--method",
        "irl",
        "--trainer",
        fifo.to_str().unwrap(),
        "--out",
        o,
    ]);
    let done = finish(child, 60);
    assert_eq!(done.status.code(), Some(2), "{}", stderr(&done));
    assert!(stderr(&done).contains("is a FIFO"), "{}", stderr(&done));
    assert!(!out.exists(), "nothing written for a refused count");
}

#[test]
fn a_long_experiment_says_so_before_it_starts() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("long");
    let mut child = irlab_command()
        .args([
            "run",
            "--method",
            "aff",
            "--affordances",
            "oracle",
            "--runs",
            "1000000000",
            "--threads",
            "1",
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr).lines() {
            let _ = tx.send(line.unwrap_or_default());
        }
    });
    let line = rx.recv_timeout(std::time::Duration::from_secs(60));
    signal(child.id(), libc::SIGKILL);
    let _ = child.wait();
    let line = line.expect("a line about the cost before the work");
    assert!(line.contains("a long experiment: about"), "{line}");
    assert!(
        line.contains("env-steps") && line.contains("on 1 core"),
        "{line}"
    );
}

#[test]
fn irlab_run_shows_progress_with_the_time_left_on_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bar");
    let session = format!("irlab-progress-{}", std::process::id());
    let tmux = |args: &[&str]| {
        let o = std::process::Command::new("tmux")
            .args(args)
            .output()
            .expect("this test needs tmux (see README)");
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let command = format!(
        "{} run --method aff --affordances oracle --runs 200000 --threads 1 --out {}; sleep 60",
        env!("CARGO_BIN_EXE_irlab"),
        out.display()
    );
    tmux(&[
        "new-session",
        "-d",
        "-s",
        &session,
        "-x",
        "200",
        "-y",
        "20",
        &command,
    ]);
    let screen = || tmux(&["capture-pane", "-p", "-t", &session]);
    let mut seen = String::new();
    let shown = (0..300).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(100));
        seen = screen();
        seen.contains("ETA") && seen.contains("episodes") && seen.contains("env-steps/s")
    });
    let _ = tmux(&["kill-session", "-t", &session]);
    assert!(shown, "no progress bar with ETA on the terminal: {seen:?}");
}

// 4. A refusal leaves no residue.

#[test]
fn a_refused_start_with_external_advisors_leaves_no_shared_memory() {
    let dir = tempfile::tempdir().unwrap();
    let external = "name = \"e\"\nruns = 2\nepisodes = 2\n[params]\nmethod = \"irl\"\nadvisor = \"external\"\n";
    let file = write(dir.path(), "external.toml", external);
    for (name, made) in [("new", false), ("made", true)] {
        let out = dir.path().join(name);
        if made {
            fs::create_dir(&out).unwrap();
        }
        let o = out.to_str().unwrap();
        assert_refused(
            &[
                "run",
                "--method",
                "irl",
                "--advisor",
                "external",
                "--out",
                o,
            ],
            &["no external advisor is attached"],
        );
        refused(&file, &out, &[], &["no external advisor is attached"]);
        assert_eq!(out.exists(), made);
        if made {
            assert_eq!(fs::read_dir(&out).unwrap().count(), 0, "nothing written");
        }
    }
}

// 5. Smaller things users will hit.

#[test]
fn a_worker_says_what_it_waits_for_and_leaves_a_finished_sweep_with_0() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty");
    fs::create_dir(&empty).unwrap();
    let child = spawn_irlab(&[
        "worker",
        "--attach",
        empty.to_str().unwrap(),
        "--timeout",
        "1",
    ]);
    let o = finish(child, 30);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 2, "{err}");
    assert!(
        lines[0].contains("waiting for a sweep to serve jobs in"),
        "{err}"
    );
    assert!(lines[1].contains("no sweep served jobs"), "{err}");
    assert!(lines[1].contains("--timeout 1 s"), "{err}");
    assert!(Scope::for_dir(&empty).unwrap().leftover_files().is_empty());

    let file = write(dir.path(), "small.toml", SMALL);
    let out = dir.path().join("done");
    let o = sweep(&file, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = irlab(&["worker", "--attach", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("has finished"), "{}", stderr(&o));
    assert_clean(&out);
}

#[test]
fn output_to_a_full_disk_fails_with_its_cause_once() {
    for args in [&["--help"][..], &["env", "--format", "csv"]] {
        let o = irlab_command()
            .args(args)
            .stdout(fs::File::create("/dev/full").unwrap())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        let err = stderr(&o);
        assert_eq!(err.matches("No space left on device").count(), 1, "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    }
}

#[test]
fn a_sweep_name_with_control_characters_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "n.toml", "name = \"a\\u001b[2Jb\"\nruns = 2\n");
    refused(
        &file,
        &dir.path().join("out"),
        &[],
        &["n.toml:1:8", "control characters"],
    );
}

#[test]
fn scopes_are_told_apart_by_64_bits_and_known_before_their_directory_exists() {
    let dir = tempfile::tempdir().unwrap();
    let future = dir.path().join("a/b");
    let before = Scope::for_dir(&future).unwrap();
    fs::create_dir_all(&future).unwrap();
    let after = Scope::for_dir(&future).unwrap();
    assert_eq!(before.id, after.id);
    assert_eq!(after.id.len(), 16);
    assert_ne!(Scope::for_dir(dir.path()).unwrap().id, after.id);
}

// 6. Found by reading the code.

#[test]
fn one_sigint_stops_every_apprentice_thread() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("threads");
    let log = dir.path().join("proxy.jsonl");
    let proxy = attach(
        &[
            "human-proxy",
            "--attach",
            out.to_str().unwrap(),
            "--simulate",
            "--latency-ms",
            "5",
            "--log",
            log.to_str().unwrap(),
        ],
        &out,
    );
    let run = spawn_irlab(&[
        "run",
        "--method",
        "irl",
        "--advisor",
        "external",
        "--advice-timeout-ms",
        "60000",
        "--threads",
        "4",
        "--runs",
        "5000",
        "--episodes",
        "100",
        "--out",
        out.to_str().unwrap(),
    ]);
    wait_until(60, "questions from the run", || {
        fs::read_to_string(&log).is_ok_and(|l| l.lines().count() > 100)
    });
    signal(run.id(), libc::SIGINT);
    let o = finish(run, 60);
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(!out.join("episodes.csv").exists());
    stop(proxy);
    assert!(Scope::for_dir(&out).unwrap().leftover_files().is_empty());
}

#[test]
fn resume_refuses_a_journal_made_with_other_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let t = trainer(dir.path());
    let text = "name = \"t\"\nruns = 10\nepisodes = 20\n[params]\nmethod = \"irl\"\ntrainer = \"trainer.bin\"\n";
    let file = write(dir.path(), "t.toml", text);
    let out = dir.path().join("out");
    let o = sweep(&file, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The trainer retrained between a kill and --resume.
    let o = irlab(&[
        "train-trainer",
        "--seed",
        "5",
        "--force",
        "--out",
        t.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    refused(
        &file,
        &out,
        &["--resume"],
        &["another sweep plan", "trainer"],
    );
}

#[test]
fn the_coordinator_publishes_the_trainer_table_when_its_advisor_leaves() {
    let dir = tempfile::tempdir().unwrap();
    let t = trainer(dir.path());
    let file = write(dir.path(), "advised.toml", ADVISED);
    let reference = dir.path().join("reference");
    let o = sweep(&file, &reference, &[]);
    assert!(o.status.success(), "{}", stderr(&o));

    let out = dir.path().join("out");
    let advisor = attach(
        &[
            "advisor",
            "--trainer",
            t.to_str().unwrap(),
            "--attach",
            out.to_str().unwrap(),
        ],
        &out,
    );
    let scope = Scope::for_dir(&out).unwrap();
    let node = scope.node("test-observer").unwrap();
    let checksum = irlab::trainer::Trainer::load(&t).unwrap().checksum();
    wait_until(30, "the advisor to publish", || {
        use iceoryx2::prelude::PortFactory;
        irlab::ipc::trainer_service(&node, checksum)
            .unwrap()
            .dynamic_config()
            .number_of_publishers()
            > 0
    });
    drop(node);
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
    stop(advisor);
    // Its replacement needs the table the advisor no longer publishes.
    for worker in workers_of(&out) {
        signal(worker, libc::SIGKILL);
    }
    let o = finish(coordinator, 120);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the coordinator publishes it now"),
        "{}",
        stderr(&o)
    );
    assert_eq!(episodes(&out), episodes(&reference));
    assert_clean(&out);
}

#[test]
fn an_attached_worker_that_died_gives_its_jobs_back_even_unreaped() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "long.toml", LONG);
    let out = dir.path().join("out");
    // Stall detection off: only liveness can give the dead worker's jobs back.
    let coordinator = spawn_irlab(&[
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "1",
        "--job-runs",
        "1",
        "--stall-timeout-s",
        "100000",
    ]);
    wait_until(60, "the first journaled job", || journaled(&out));
    let mut helper = irlab_command()
        .args(["worker", "--attach", out.to_str().unwrap()])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let scope = Scope::for_dir(&out).unwrap();
    let name = format!("irlab-worker-{}", helper.id());
    wait_until(30, "the attached worker's node", || {
        scope.live_nodes().contains(&name)
    });
    std::thread::sleep(std::time::Duration::from_millis(300));
    // Killed and not reaped: its process id stays taken by a zombie.
    signal(helper.id(), libc::SIGKILL);
    let o = finish(coordinator, 120);
    let _ = helper.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(rows_runs(&out), vec![60; 8000]);
    assert_clean(&out);
}
