//! `irlab slurm` on a real (single-node) Slurm cluster: the cluster of `SLURM_CONF` if one
//! answers (`.ci/run` starts one), else one this test starts with `scripts/slurm-local.sh` and
//! stops afterwards. A machine where Slurm cannot start fails the test: it does not skip.

use crate::common::{irlab_command, stderr};
use crate::shards::assert_same_results;
use crate::sweep::{SMALL, sweep, write};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// A running Slurm cluster.
struct Cluster {
    conf: PathBuf,
    /// The directory of the cluster this test started (stopped on drop).
    started: Option<PathBuf>,
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm-local.sh")
}

impl Cluster {
    fn get() -> Cluster {
        if let Some(conf) = std::env::var_os("SLURM_CONF").map(PathBuf::from) {
            let up = Command::new("sinfo")
                .env("SLURM_CONF", &conf)
                .arg("-h")
                .output()
                .is_ok_and(|o| o.status.success());
            if up {
                return Cluster {
                    conf,
                    started: None,
                };
            }
        }
        // A cluster of this build's own, on ports of its own, so that test runs of other
        // checkouts on this machine never share one.
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("slurm");
        let port =
            20_000 + irlab::fileformat::fnv1a(dir.as_os_str().as_encoded_bytes()) % 20_000 * 2;
        let o = Command::new(script())
            .arg("start")
            .env("IRLAB_SLURM_DIR", &dir)
            .env("IRLAB_SLURM_PORT", port.to_string())
            .output()
            .expect("scripts/slurm-local.sh runs");
        assert!(
            o.status.success(),
            "the local Slurm cluster did not start: {}",
            stderr(&o)
        );
        let out = String::from_utf8_lossy(&o.stdout);
        let conf = out
            .lines()
            .find_map(|l| l.strip_prefix("SLURM_CONF="))
            .unwrap_or_else(|| panic!("slurm-local.sh printed no SLURM_CONF: {out}"));
        Cluster {
            conf: PathBuf::from(conf),
            started: Some(dir),
        }
    }

    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    /// Runs a Slurm command that must succeed; its standard output.
    fn run(&self, program: &str, args: &[&str]) -> String {
        let o = self.command(program).args(args).output().unwrap();
        assert!(o.status.success(), "{program} {args:?}: {}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    /// State of every task of `jobs` (comma-separated ids): `id state` lines.
    fn states(&self, jobs: &str) -> String {
        self.run(
            "squeue",
            &["-h", "-r", "-t", "all", "-j", jobs, "-o", "%i %T"],
        )
    }

    fn state(&self, job: &str) -> String {
        self.states(job)
            .lines()
            .find_map(|l| l.strip_prefix(&format!("{job} ")).map(str::to_string))
            .unwrap_or_default()
    }

    /// Waits until `done` holds; fails with the queue and the logs under `out` after `secs`.
    fn wait(&self, secs: u64, what: &str, jobs: &str, out: &Path, mut done: impl FnMut() -> bool) {
        let deadline = Instant::now() + Duration::from_secs(secs);
        while !done() {
            if Instant::now() > deadline {
                let logs: String = std::fs::read_dir(out.join("slurm/logs"))
                    .into_iter()
                    .flatten()
                    .flatten()
                    .map(|e| {
                        format!(
                            "--- {}\n{}",
                            e.path().display(),
                            std::fs::read_to_string(e.path()).unwrap_or_default()
                        )
                    })
                    .collect();
                panic!(
                    "timed out waiting for {what}; queue:\n{}\n{logs}",
                    self.states(jobs)
                );
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        if let Some(dir) = &self.started {
            let _ = Command::new(script())
                .arg("stop")
                .env("IRLAB_SLURM_DIR", dir)
                .output();
        }
    }
}

/// Long enough per task, with the portable kernel, to requeue one while it runs.
const HEAVY: &str = r#"
name = "heavy"
runs = 2000
episodes = 1000
job_runs = 20
[params]
method = "aff"
affordances = "oracle"
[grid]
alpha = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
"#;

/// The job ids `irlab slurm` submitted into `out`.
fn submitted(out: &Path) -> (String, String) {
    let t: toml::Table = std::fs::read_to_string(out.join("slurm/submitted.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let id = |k: &str| t[k].as_str().unwrap().to_string();
    (id("array"), id("merge"))
}

fn submit(cluster: &Cluster, file: &Path, out: &Path, extra: &[&str]) {
    let o = irlab_command()
        .env("SLURM_CONF", &cluster.conf)
        // Every kernel gives the same bits; the portable one makes the tasks last.
        .env("IRLAB_KERNEL", "portable")
        .args([
            "slurm",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--tasks",
            "4",
        ])
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("squeue -j"), "{text}");
    assert!(text.contains("status"), "{text}");
}

#[test]
fn a_sweep_runs_as_a_slurm_array_with_a_task_requeued_and_merges_to_the_same_bytes() {
    let cluster = Cluster::get();
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "heavy.toml", HEAVY);
    let reference = dir.path().join("reference");
    let o = sweep(&file, &reference, &[]);
    assert!(o.status.success(), "{}", stderr(&o));

    let out = dir.path().join("out");
    submit(&cluster, &file, &out, &[]);
    let (array, merge) = submitted(&out);
    let jobs = format!("{array},{merge}");
    let task = format!("{array}_1");
    // Task 1 runs and has journaled work: requeue it (Slurm kills it and queues it again, as
    // after a node failure or a preemption).
    let journal = out.join("shards/1/journal.bin");
    cluster.wait(240, "task 1 to run and journal", &jobs, &out, || {
        cluster.state(&task) == "RUNNING"
            && std::fs::metadata(&journal).is_ok_and(|m| m.len() > 200_000)
    });
    cluster.run("scontrol", &["requeue", &task]);
    // A requeued job waits before it is eligible again; let it start now.
    std::thread::sleep(Duration::from_secs(2));
    cluster.run(
        "scontrol",
        &["update", &format!("JobId={task}"), "StartTime=now"],
    );
    cluster.wait(600, "the merge job", &jobs, &out, || {
        let s = cluster.state(&merge);
        assert!(
            !matches!(s.as_str(), "FAILED" | "CANCELLED" | "TIMEOUT"),
            "the merge job ended {s}: {}",
            std::fs::read_to_string(out.join("slurm/logs/merge.log")).unwrap_or_default()
        );
        s == "COMPLETED"
    });
    let states = cluster.states(&jobs);
    assert_eq!(
        states.lines().filter(|l| l.ends_with(" COMPLETED")).count(),
        5,
        "{states}"
    );
    assert_same_results(&out, &reference);

    // The requeued task ran twice and took up its journal: what it had recorded is not redone.
    let log = std::fs::read_to_string(out.join("slurm/logs/shard-1.log")).unwrap();
    assert!(log.contains("DUE TO JOB REQUEUE"), "{log}");
    assert!(log.contains("jobs from the journal"), "{log}");
    let show = cluster.run("scontrol", &["show", "job", &task]);
    assert!(show.contains("Restarts=1"), "{show}");
    let manifest: toml::Table = std::fs::read_to_string(out.join("shards/1/manifest.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        manifest["summary"]["jobs_from_journal"]
            .as_integer()
            .unwrap()
            > 0
    );

    // A task that fails on bad input fails once: the sweep file changed before the (held)
    // array ran. Every task fails with exit code 2, none is requeued, and the merge job,
    // whose dependency can never be met now, is cancelled.
    let small = write(dir.path(), "small.toml", SMALL);
    let bad = dir.path().join("bad");
    submit(&cluster, &small, &bad, &["--extra", "--hold"]);
    let (array, merge) = submitted(&bad);
    let jobs = format!("{array},{merge}");
    std::fs::write(&small, SMALL.replace("runs = 30", "runs = 31")).unwrap();
    cluster.run("scontrol", &["release", &array]);
    cluster.wait(120, "the failed tasks", &jobs, &bad, || {
        let s = cluster.states(&jobs);
        s.lines().filter(|l| l.ends_with(" FAILED")).count() == 4
            && cluster.state(&merge) == "CANCELLED"
    });
    for i in 0..4 {
        let show = cluster.run("scontrol", &["show", "job", &format!("{array}_{i}")]);
        assert!(show.contains("Restarts=0"), "{show}");
        assert!(show.contains("ExitCode=2:0"), "{show}");
        let log = std::fs::read_to_string(bad.join(format!("slurm/logs/shard-{i}.log"))).unwrap();
        assert_eq!(log.trim_end().lines().count(), 1, "{log}");
        assert!(log.contains("differs from the sweep file"), "{log}");
    }
    assert!(!bad.join("episodes.csv").exists());

    // The cause fixed, the same directory submitted again with --resume runs and merges.
    std::fs::write(&small, SMALL).unwrap();
    let reference = dir.path().join("small-reference");
    let o = sweep(&small, &reference, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    submit(&cluster, &small, &bad, &["--resume"]);
    let (array, merge) = submitted(&bad);
    let jobs = format!("{array},{merge}");
    cluster.wait(240, "the merge job after --resume", &jobs, &bad, || {
        let s = cluster.state(&merge);
        assert!(
            !matches!(s.as_str(), "FAILED" | "CANCELLED" | "TIMEOUT"),
            "the merge job ended {s}"
        );
        s == "COMPLETED"
    });
    assert_same_results(&bad, &reference);
}
