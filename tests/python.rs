//! The Python advisor of `scripts/advisor.py`: a program that shares no code with irlab, only
//! the advice protocol, advises `irlab run --advisor external` exactly like the built-in trainer.

use crate::common::{finish, irlab, signal, spawn_irlab, stderr};
use irlab::ipc::Scope;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const INSTALL: &str = "the Python example needs `pip install iceoryx2==0.10.0` (see README)";

/// Kills the advisor if the test fails before stopping it.
struct KillOnDrop(Option<u32>);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Some(pid) = self.0 {
            signal(pid, libc::SIGKILL);
        }
    }
}

/// Starts the Python advisor; returns it once it says it is advising, with a thread collecting
/// its stderr.
fn start_advisor(dir: &Path, table: &Path) -> (Child, KillOnDrop, std::thread::JoinHandle<String>) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/advisor.py");
    let mut child = Command::new("python3")
        .arg(script)
        .arg("--attach")
        .arg(dir)
        .arg("--q-csv")
        .arg(table)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 starts");
    let guard = KillOnDrop(Some(child.id()));
    let (ready, ready_rx) = std::sync::mpsc::channel();
    let err = child.stderr.take().unwrap();
    let log = std::thread::spawn(move || {
        let mut all = String::new();
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            if line.contains("advising") {
                let _ = ready.send(());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    if ready_rx.recv_timeout(Duration::from_secs(60)).is_err() {
        drop(guard);
        panic!("the Python advisor did not start:\n{}", log.join().unwrap());
    }
    (child, guard, log)
}

/// The trainer file and its table as CSV, in `dir` (trained once per directory).
fn trainer_and_table(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let trainer = dir.join("trainer.bin");
    if !trainer.exists() {
        let o = irlab(&["train-trainer", "--out", trainer.to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let o = irlab(&["trainer-table", "--trainer", trainer.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = dir.join("trainer.csv");
    std::fs::write(&table, &o.stdout).unwrap();
    (trainer, table)
}

fn require_python() {
    let python = Command::new("python3")
        .args(["-c", "import iceoryx2"])
        .output();
    assert!(python.is_ok_and(|o| o.status.success()), "{INSTALL}");
}

/// Runs `experiment` advised by the Python advisor and by the built-in trainer (C = 1); checks
/// the results are the same bytes and every question was answered; returns the questions.
fn same_bits_as_the_builtin(dir: &Path, name: &str, experiment: &[&str]) -> i64 {
    let (trainer, table) = trainer_and_table(dir);
    let external = dir.join(format!("{name}-external"));
    let (advisor, mut guard, log) = start_advisor(&external, &table);
    let run = spawn_irlab(
        &[
            &["run"][..],
            experiment,
            &[
                "--advisor",
                "external",
                // Generous: on a busy machine a slow answer must not change the outcome.
                "--advice-timeout-ms",
                "60000",
                "--out",
                external.to_str().unwrap(),
            ],
        ]
        .concat(),
    );
    let o = finish(run, 300);
    assert!(o.status.success(), "{}", stderr(&o));

    let builtin = dir.join(format!("{name}-builtin"));
    let o = irlab(
        &[
            &["run"][..],
            experiment,
            &[
                "--trainer",
                trainer.to_str().unwrap(),
                "--consistency",
                "1",
                "--out",
                builtin.to_str().unwrap(),
            ],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let episodes = |d: &Path| std::fs::read(d.join("episodes.csv")).unwrap();
    // The teaching counts are the built-in's; the question counts of teacher-initiated
    // strategies are every step offered, so they are compared for the others only.
    assert!(
        episodes(&external) == episodes(&builtin) || !experiment.contains(&"random"),
        "episodes.csv differs:\n{}\nvs the built-in advisor's\n{}",
        String::from_utf8_lossy(&episodes(&external)),
        String::from_utf8_lossy(&episodes(&builtin))
    );
    let learning = |d: &Path| -> Vec<Vec<String>> {
        let mut reader = csv::Reader::from_path(d.join("episodes.csv")).unwrap();
        let header = reader.headers().unwrap().clone();
        reader
            .records()
            .map(|r| {
                let r = r.unwrap();
                header
                    .iter()
                    .zip(r.iter())
                    .filter(|(h, _)| {
                        !h.starts_with("advice_asked") && !h.starts_with("advice_answered")
                    })
                    .map(|(_, v)| v.to_string())
                    .collect()
            })
            .collect()
    };
    assert_eq!(learning(&external), learning(&builtin), "{name}");

    let manifest: toml::Table = std::fs::read_to_string(external.join("run.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let advice = manifest["advice"].as_table().unwrap();
    let count = |key: &str| advice[key].as_integer().unwrap();
    assert_eq!(advice["advisor"].as_str(), Some("external"), "{advice:?}");
    assert!(count("asked") > 0, "{advice:?}");
    assert_eq!(count("answered"), count("asked"), "{advice:?}");
    assert_eq!(count("timed_out"), 0, "{advice:?}");
    assert_eq!(count("rejected"), 0, "{advice:?}");

    signal(advisor.id(), libc::SIGTERM);
    let status = finish(advisor, 30).status;
    guard.0 = None;
    let log = log.join().unwrap();
    assert!(status.success(), "the Python advisor: {status}\n{log}");
    assert!(
        log.contains(&format!("answered {} questions", count("asked"))),
        "{log}"
    );
    let left = Scope::for_dir(&external).unwrap().leftover_files();
    assert!(left.is_empty(), "iceoryx2 files left behind: {left:?}");
    count("asked")
}

#[test]
fn the_python_advisor_gives_the_same_bits_as_the_builtin_trainer() {
    require_python();
    let dir = tempfile::tempdir().unwrap();
    let experiment = [
        "--method",
        "irl",
        "--advice",
        "random",
        "--runs",
        "20",
        "--episodes",
        "20",
    ];
    same_bits_as_the_builtin(dir.path(), "random", &experiment);
}

/// Critique (Advise): the Python advisor labels the action taken right iff it is the
/// trainer's best, as the built-in teacher at C = 1 does; and a teacher-initiated strategy
/// (`early`, which the Python advisor is the teacher of) with a budget.
#[test]
fn the_python_advisor_critiques_and_teaches_early_like_the_builtin_trainer() {
    require_python();
    let dir = tempfile::tempdir().unwrap();
    let advise = [
        "--method",
        "irl",
        "--advice",
        "advise",
        "--feedback",
        "0.5",
        "--assumed-consistency",
        "0.9",
        "--runs",
        "20",
        "--episodes",
        "20",
    ];
    same_bits_as_the_builtin(dir.path(), "advise", &advise);
    let early = [
        "--method",
        "irl",
        "--advice",
        "early",
        "--budget",
        "40",
        "--runs",
        "20",
        "--episodes",
        "20",
    ];
    same_bits_as_the_builtin(dir.path(), "early", &early);
}

/// The ctypes records of `scripts/advisor.py` are the protocol's: sizes, offsets and codes.
#[test]
fn the_python_records_mirror_the_protocol() {
    require_python();
    let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts");
    let o = Command::new("python3")
        .current_dir(&scripts)
        .args([
            "-c",
            "import ctypes, advisor as a\n\
             q, r = a.AdviceQuery, a.AdviceAnswer\n\
             print(ctypes.sizeof(q), *(getattr(q, f).offset for f, _ in q._fields_))\n\
             print(ctypes.sizeof(r), *(getattr(r, f).offset for f, _ in r._fields_))\n\
             print(a.NO_ADVICE, a.RIGHT, a.WRONG, a.ADVISE_ME, a.MAY_DECLINE, a.CRITIQUE)\n\
             print(q.type_name(), r.type_name())",
        ])
        .output()
        .expect("python3 runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    use irlab_schemas::advice::*;
    use std::mem::{offset_of, size_of};
    let want = format!(
        "{} {} {} {} {} {} {} {} {} {}\n{} {} {} {}\n{NO_ADVICE} {RIGHT} {WRONG} {ADVISE_ME} {MAY_DECLINE} {CRITIQUE}\nIrlabAdviceQuery IrlabAdviceAnswer\n",
        size_of::<AdviceQuery>(),
        offset_of!(AdviceQuery, id),
        offset_of!(AdviceQuery, run),
        offset_of!(AdviceQuery, point),
        offset_of!(AdviceQuery, episode),
        offset_of!(AdviceQuery, step),
        offset_of!(AdviceQuery, state),
        offset_of!(AdviceQuery, proposed),
        offset_of!(AdviceQuery, afforded),
        offset_of!(AdviceQuery, kind),
        size_of::<AdviceAnswer>(),
        offset_of!(AdviceAnswer, id),
        offset_of!(AdviceAnswer, action),
        offset_of!(AdviceAnswer, _pad),
    );
    assert_eq!(String::from_utf8_lossy(&o.stdout), want);
}
