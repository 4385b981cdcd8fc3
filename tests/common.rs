//! Helpers shared by the integration tests.

use irlab::affordances::Affordances;
use irlab::engine::{EpisodeRecord, Experiment, Method, Sink};
use irlab::params::ExperimentSpec;
use irlab::trainer::Trainer;
use std::collections::BTreeMap;
use std::process::{Command, Output};
use std::sync::OnceLock;

/// Every episode and final table of every run, keyed for comparison.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Everything {
    pub episodes: BTreeMap<(u64, u32), EpisodeRecord>,
    pub tables: BTreeMap<u64, Vec<f32>>,
}

impl Sink for Everything {
    fn episode(&mut self, run: u64, episode: u32, record: EpisodeRecord) {
        assert!(
            self.episodes.insert((run, episode), record).is_none(),
            "run {run} episode {episode} reported twice"
        );
    }
    fn run_finished(&mut self, run: u64, q: &[f32]) {
        assert!(self.tables.insert(run, q.to_vec()).is_none());
    }
    fn wants_tables(&self) -> bool {
        true
    }
}

impl Everything {
    /// The parts of several threads or batches as one; a run reported by two parts (stepped
    /// twice) fails the test, as it would within one part.
    pub fn merge(parts: Vec<Everything>) -> Everything {
        let mut all = Everything::default();
        for p in parts {
            for ((run, episode), record) in p.episodes {
                all.episode(run, episode, record);
            }
            for (run, q) in p.tables {
                all.run_finished(run, &q);
            }
        }
        all
    }

    /// Mean over runs of the mean steps of episodes `first..=last` (1-based), and its standard
    /// error over runs.
    pub fn mean_steps(&self, first: u32, last: u32) -> (f64, f64) {
        let mut per_run: BTreeMap<u64, f64> = BTreeMap::new();
        for (&(run, ep), rec) in &self.episodes {
            if ep + 1 >= first && ep < last {
                *per_run.entry(run).or_default() += rec.steps as f64 / (last - first + 1) as f64;
            }
        }
        mean_and_se(per_run.values().copied())
    }
}

/// Mean and standard error of the mean of a sample.
pub fn mean_and_se(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = values.collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// The default trainer, trained once per test process.
pub fn trainer() -> &'static Trainer {
    static TRAINER: OnceLock<Trainer> = OnceLock::new();
    TRAINER.get_or_init(|| {
        Trainer::default_for(
            Affordances::oracle(),
            "oracle",
            irlab::params::Reading::Text,
        )
        .unwrap()
    })
}

/// The default trainer of the authors reading, trained once per test process.
pub fn authors_trainer() -> &'static Trainer {
    static TRAINER: OnceLock<Trainer> = OnceLock::new();
    TRAINER.get_or_init(|| {
        Trainer::default_for(
            Affordances::oracle(),
            "oracle",
            irlab::params::Reading::Authors,
        )
        .unwrap()
    })
}

/// Builds an experiment with oracle affordances (and the default trainer for irl).
pub fn experiment(spec: ExperimentSpec) -> Experiment {
    experiment_with(spec, Affordances::oracle())
}

/// Builds an experiment with the given affordances; `irl` gets the default trainer of the
/// experiment's reading.
pub fn experiment_with(spec: ExperimentSpec, affordances: Affordances) -> Experiment {
    let teacher = match spec.reading {
        irlab::params::Reading::Text => trainer(),
        irlab::params::Reading::Authors => authors_trainer(),
    };
    let q = (spec.method == Method::Irl).then(|| teacher.q());
    spec.build(affordances, q).unwrap()
}

/// The irlab binary, with the model cache in the build's temporary directory (not the user's).
pub fn irlab_command() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_irlab"));
    cmd.env(
        "IRLAB_CACHE_DIR",
        std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("irlab-cache"),
    );
    cmd
}

pub fn irlab(args: &[&str]) -> Output {
    irlab_command().args(args).output().expect("irlab runs")
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Polls `done` every 20 ms until it holds; panics after `secs` seconds (a watchdog, not a
/// timing assertion).
pub fn wait_until(secs: u64, what: &str, mut done: impl FnMut() -> bool) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(secs);
    while !done() {
        assert!(
            std::time::Instant::now() < deadline,
            "timed out waiting for {what}"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Starts irlab in the background.
pub fn spawn_irlab(args: &[&str]) -> std::process::Child {
    irlab_command()
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("irlab starts")
}

/// Waits for a child with a watchdog; returns its output.
pub fn finish(child: std::process::Child, secs: u64) -> Output {
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(std::time::Duration::from_secs(secs)) {
        Ok(out) => out.expect("wait"),
        Err(_) => {
            signal(pid, libc::SIGKILL);
            panic!("irlab (pid {pid}) did not finish within {secs} s");
        }
    }
}

pub fn signal(pid: u32, sig: i32) {
    // SAFETY: plain signal delivery; no memory is involved.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

/// Processes whose command line contains every one of `parts` as an argument.
pub fn processes_with_args(parts: &[&str]) -> Vec<u32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if parts.iter().all(|p| args.iter().any(|a| a == p)) {
            pids.push(pid);
        }
    }
    pids
}

/// Files of iceoryx2 in /dev/shm: those of the scope of every path among `args`, and any of
/// iceoryx2's default configuration (which irlab never uses).
fn shared_memory_of(args: &[&str]) -> std::collections::BTreeSet<String> {
    let prefixes: Vec<String> = args
        .iter()
        .filter(|a| !a.starts_with('-'))
        .filter_map(|a| irlab::ipc::Scope::for_dir(std::path::Path::new(a)).ok())
        .map(|scope| format!("irlab_{}_", scope.id))
        .chain(["iox2_".to_string()])
        .collect();
    std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|name| prefixes.iter().any(|p| name.starts_with(p)))
        .collect()
}

/// Runs irlab where it must refuse: exit code 2 with one line holding every one of `expected`,
/// no panic — and no residue: the command gets a temporary directory of its own (`TMPDIR`,
/// where iceoryx2's root goes), which must be empty afterwards, and /dev/shm must hold no new
/// file of the scopes of its paths or of iceoryx2's defaults.
pub fn assert_refused(args: &[&str], expected: &[&str]) -> Output {
    assert_refused_with(&[], args, expected)
}

/// `assert_refused` with environment variables set.
pub fn assert_refused_with(env: &[(&str, &str)], args: &[&str], expected: &[&str]) -> Output {
    let tmp = tempfile::tempdir().unwrap();
    let before = shared_memory_of(args);
    let o = irlab_command()
        .envs(env.iter().copied())
        .env("TMPDIR", tmp.path())
        .args(args)
        .output()
        .expect("irlab runs");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "{args:?}: not one line: {err}"
    );
    for e in expected {
        assert!(err.contains(e), "{args:?}: {err:?} lacks {e:?}");
    }
    assert!(!err.contains("panicked"), "{err}");
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(left.is_empty(), "{args:?} left {left:?} in its TMPDIR");
    let new: Vec<_> = shared_memory_of(args)
        .difference(&before)
        .cloned()
        .collect();
    assert!(new.is_empty(), "{args:?} left {new:?} in /dev/shm");
    o
}
