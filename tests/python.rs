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

#[test]
fn the_python_advisor_gives_the_same_bits_as_the_builtin_trainer() {
    let python = Command::new("python3")
        .args(["-c", "import iceoryx2"])
        .output();
    assert!(python.is_ok_and(|o| o.status.success()), "{INSTALL}");

    let dir = tempfile::tempdir().unwrap();
    let trainer = dir.path().join("trainer.bin");
    let o = irlab(&["train-trainer", "--out", trainer.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = irlab(&["trainer-table", "--trainer", trainer.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = dir.path().join("trainer.csv");
    std::fs::write(&table, &o.stdout).unwrap();

    let external = dir.path().join("external");
    let (advisor, mut guard, log) = start_advisor(&external, &table);
    let experiment = ["--method", "irl", "--runs", "20", "--episodes", "20"];
    let run = spawn_irlab(
        &[
            &["run"][..],
            &experiment,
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

    let builtin = dir.path().join("builtin");
    let o = irlab(
        &[
            &["run"][..],
            &experiment,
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
    assert!(
        episodes(&external) == episodes(&builtin),
        "episodes.csv differs:\n{}\nvs the built-in advisor's\n{}",
        String::from_utf8_lossy(&episodes(&external)),
        String::from_utf8_lossy(&episodes(&builtin))
    );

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
}
