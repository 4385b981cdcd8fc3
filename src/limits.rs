//! Upper bounds on every count and every input size, checked before any work starts. Each bound
//! comes with its reason: what would hold the memory (measured against what this machine has),
//! what would overflow, or what the protocol admits. A refusal names the value, the bound and
//! the reason, so a command never starts what it cannot finish (an allocation of hundreds of
//! gigabytes, a thread that cannot be spawned, a file that never ends).
//!
//! `irlab run` calls `check_run` and a sweep `check_sweep` (its file's size and point count are
//! bounded while it is read, in `sweep::plan`); binary inputs are read with `read_input`.

use crate::params::ParamError;
use crate::results::EpisodeTally;
use irlab_schemas::ipc::EpisodeSums;
use std::fmt;
use std::io::Read;
use std::path::Path;

/// Threads one `irlab run` may step on. More only share the same cores, each with a stack, and
/// the kernel refuses to spawn tens of thousands.
pub const MAX_THREADS: usize = 1024;
/// Points of one sweep. Every point is planned, resolved and listed before work starts, and
/// `episodes.csv` has a row per point and episode; the paper's sweeps have at most ten.
pub const MAX_POINTS: u64 = 100_000;
/// Bytes of a sweep file: it is parsed into a tree of spanned values many times its size, and
/// a file of 100 000 `[[points]]` is about 3 MB.
pub const MAX_SWEEP_FILE_BYTES: u64 = 4 << 20;
/// How long an advice question may wait, in milliseconds: what the job message's 32 bits hold
/// (49 days), as in sweep files.
pub const MAX_ADVICE_TIMEOUT_MS: u64 = u32::MAX as u64;

/// Bytes of one per-episode aggregate.
const TALLY_BYTES: u64 = std::mem::size_of::<EpisodeTally>() as u64;
/// Bytes of one environment of the batch engine (its share of a chunk).
const ENVIRONMENT_BYTES: u64 = crate::engine::batch::ENVIRONMENT_BYTES as u64;
/// Bytes per episode of every run that `--per-run` keeps for `runs.csv`.
const RUN_RECORD_BYTES: u64 =
    std::mem::size_of::<(u64, u32, crate::engine::EpisodeRecord)>() as u64;
/// Bytes per episode of a job's results in a message (a worker keeps two requests out, and
/// the shared-memory segment may be twice the size asked for).
const MESSAGE_BYTES: u64 = 4 * std::mem::size_of::<EpisodeSums>() as u64;
/// Bytes the coordinator keeps per job: its key in the queue, in the done runs and in the set
/// of recorded jobs, with the containers' slack.
const JOB_BYTES: u64 = 4 * std::mem::size_of::<crate::sweep::JobKey>() as u64;
/// Bytes the coordinator keeps per point and episode besides the tally: the row reference it
/// formats `episodes.csv` from.
const ROW_BYTES: u64 = 16;

/// Bytes of memory this process may use: the machine's physical memory, or the limit of its
/// control group if smaller (read once).
pub fn memory() -> u64 {
    static MEMORY: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *MEMORY.get_or_init(|| {
        let physical = std::fs::read_to_string("/proc/meminfo")
            .ok()
            .and_then(|text| {
                let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
                let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
                Some(kib * 1024)
            })
            // No /proc: assume a small machine rather than an unbounded one.
            .unwrap_or(4 << 30);
        // cgroup v2, else v1 ("max", or an absurdly large v1 value, means none).
        let group = [
            "/sys/fs/cgroup/memory.max",
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
        ]
        .iter()
        .find_map(|path| {
            std::fs::read_to_string(path)
                .ok()?
                .trim()
                .parse::<u64>()
                .ok()
        });
        group.map_or(physical, |g| g.min(physical))
    })
}

/// A byte count for people: `512.0 GB`, `1.5 MB`.
pub fn bytes(n: u128) -> String {
    const UNITS: [&str; 6] = ["bytes", "kB", "MB", "GB", "TB", "PB"];
    let mut value = n as f64;
    let mut unit = 0;
    while value >= 1000.0 && unit + 1 < UNITS.len() {
        value /= 1000.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{n} bytes")
    } else {
        format!("{value:.1} {}", UNITS[unit])
    }
}

/// A value over its bound. `flag` says whether it was a command-line flag (`--batch`) or a
/// value of the experiment (`episodes`, from a flag of `irlab run` or a key of a sweep file).
#[derive(Debug, Clone, PartialEq)]
pub struct LimitError {
    pub error: ParamError,
    pub flag: bool,
}

impl LimitError {
    fn new(name: &'static str, value: impl fmt::Display, why: String, flag: bool) -> Self {
        LimitError {
            error: ParamError::new(name, value, why),
            flag,
        }
    }

    /// The message, every value written as a command-line flag (`irlab run`).
    pub fn as_flags(&self) -> String {
        self.error.as_flag()
    }

    /// The message for a sweep: flags as flags, the sweep file's values after its name.
    pub fn in_sweep(&self, file: &Path) -> String {
        if self.flag {
            self.error.as_flag()
        } else {
            format!("{}: {}", file.display(), self.error)
        }
    }
}

impl fmt::Display for LimitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.error.fmt(f)
    }
}

impl std::error::Error for LimitError {}

/// The most runs whose exact per-episode sums cannot overflow: each run adds at most
/// `max_steps + 101` to the sum of rewards in hundredths, an `i64`. (Then the statistics'
/// `n Σx²` fits its `u128` too.)
pub fn max_runs(max_steps: u32) -> u64 {
    i64::MAX as u64 / (max_steps as u64 + 101)
}

fn check_runs(runs: u64, max_steps: u32) -> Result<(), LimitError> {
    let max = max_runs(max_steps);
    if runs > max {
        return Err(LimitError::new(
            "runs",
            runs,
            format!(
                "at most {max} with max_steps = {max_steps}: the exact sums of an episode over the runs (each run adds up to max_steps + 101 hundredths of reward) must fit in 64 bits"
            ),
            false,
        ));
    }
    Ok(())
}

fn check_threads(threads: usize) -> Result<(), LimitError> {
    if threads > MAX_THREADS {
        return Err(LimitError::new(
            "threads",
            threads,
            format!(
                "at most {MAX_THREADS}: more threads only share the same cores (this machine has {}), and the kernel refuses to spawn many thousands",
                std::thread::available_parallelism().map_or(1, |n| n.get())
            ),
            true,
        ));
    }
    Ok(())
}

/// One part of the memory a command needs: `unit` bytes for every `per` (or part of it) of
/// `value`, the value of parameter `name`.
struct Part {
    name: &'static str,
    value: u64,
    unit: u128,
    per: u64,
    flag: bool,
    /// What holds it, for the message: "per-episode sums, 128 bytes per episode on each of 3
    /// threads".
    what: String,
}

impl Part {
    fn bytes(&self) -> u128 {
        self.value.div_ceil(self.per) as u128 * self.unit
    }
}

/// Refuses if the parts together need more memory than this machine has, naming the parameter
/// of the biggest part and how far it could go with the others as they are.
fn check_memory(parts: &[Part]) -> Result<(), LimitError> {
    let budget = memory() as u128;
    let total: u128 = parts.iter().map(Part::bytes).sum();
    if total <= budget {
        return Ok(());
    }
    let worst = parts
        .iter()
        .max_by_key(|p| p.bytes())
        .expect("at least one part");
    let others = total - worst.bytes();
    let max = budget.saturating_sub(others) / worst.unit.max(1) * worst.per as u128;
    Err(LimitError::new(
        worst.name,
        worst.value,
        format!(
            "at most {max} on this machine: the {} would need {}, and it has {} of memory",
            worst.what,
            bytes(total),
            bytes(budget)
        ),
        worst.flag,
    ))
}

/// What `irlab run` is asked to do, as far as its cost goes.
#[derive(Debug, Clone, Copy)]
pub struct RunSize {
    pub runs: u64,
    pub episodes: u32,
    pub max_steps: u32,
    pub threads: usize,
    pub batch: usize,
    pub per_run: bool,
    /// With external advisors, every thread is an apprentice of the advice service.
    pub external: bool,
    pub advice_timeout_ms: u64,
}

/// Checks everything `irlab run` would allocate or count against its bound.
pub fn check_run(size: &RunSize) -> Result<(), LimitError> {
    check_runs(size.runs, size.max_steps)?;
    check_threads(size.threads)?;
    let apprentices = crate::ipc::MAX_WORKERS;
    if size.external && size.threads > apprentices {
        return Err(LimitError::new(
            "threads",
            size.threads,
            format!(
                "at most {apprentices} with --advisor external: every thread asks the advisors as an apprentice of its own, and the advice service admits that many"
            ),
            true,
        ));
    }
    if size.external && size.advice_timeout_ms > MAX_ADVICE_TIMEOUT_MS {
        return Err(LimitError::new(
            "advice_timeout_ms",
            size.advice_timeout_ms,
            format!(
                "at most {MAX_ADVICE_TIMEOUT_MS} (49 days), what the advice protocol's 32 bits hold"
            ),
            true,
        ));
    }
    let threads = size.threads as u64;
    let mut parts = vec![
        Part {
            name: "episodes",
            value: size.episodes as u64,
            unit: TALLY_BYTES as u128 * (threads as u128 + 1),
            per: 1,
            flag: false,
            what: format!(
                "per-episode sums ({TALLY_BYTES} bytes per episode on each of {threads} threads and in the total)"
            ),
        },
        Part {
            name: "batch",
            value: size.batch as u64,
            unit: ENVIRONMENT_BYTES as u128 * threads as u128,
            per: 1,
            flag: true,
            what: format!(
                "environments ({ENVIRONMENT_BYTES} bytes each, a batch on each of {threads} threads)"
            ),
        },
    ];
    if size.per_run {
        parts.push(Part {
            name: "runs",
            value: size.runs,
            unit: RUN_RECORD_BYTES as u128 * size.episodes as u128,
            per: 1,
            flag: false,
            what: format!(
                "episodes kept for runs.csv by --per-run ({RUN_RECORD_BYTES} bytes per episode of every run)"
            ),
        });
    }
    check_memory(&parts)
}

/// What a sweep is asked to do, as far as its cost goes.
#[derive(Debug, Clone)]
pub struct SweepSize {
    pub runs: u64,
    /// Episodes and max_steps of every point.
    pub points: Vec<(u32, u32)>,
    pub job_runs: u64,
    pub workers: usize,
    pub batch: usize,
}

/// Checks everything a sweep's coordinator and workers would allocate or count against its
/// bound (the number of points is bounded when the file is read).
pub fn check_sweep(size: &SweepSize) -> Result<(), LimitError> {
    let max_steps = size.points.iter().map(|p| p.1).max().unwrap_or(0);
    check_runs(size.runs, max_steps)?;
    let points = size.points.len() as u64;
    let episodes: u64 = size.points.iter().map(|p| p.0 as u64).sum();
    let most_episodes = size.points.iter().map(|p| p.0).max().unwrap_or(0) as u64;
    let workers = size.workers as u64;
    let jobs_per_point = size.runs.div_ceil(size.job_runs.max(1));
    let parts = [
        Part {
            name: "episodes",
            value: most_episodes,
            unit: (TALLY_BYTES + ROW_BYTES) as u128 * points as u128
                + (TALLY_BYTES + MESSAGE_BYTES) as u128 * workers as u128,
            per: 1,
            flag: false,
            what: format!(
                "per-episode sums ({} bytes per episode of each of {points} points in the coordinator, {} in each of {workers} workers; {episodes} episodes in all)",
                TALLY_BYTES + ROW_BYTES,
                TALLY_BYTES + MESSAGE_BYTES
            ),
        },
        Part {
            name: "runs",
            value: size.runs,
            unit: JOB_BYTES as u128 * points as u128,
            per: size.job_runs.max(1),
            flag: false,
            what: format!(
                "jobs the coordinator keeps track of ({} per point of {} runs each, {JOB_BYTES} bytes per job)",
                jobs_per_point, size.job_runs
            ),
        },
        Part {
            name: "batch",
            value: size.batch as u64,
            unit: ENVIRONMENT_BYTES as u128 * workers as u128,
            per: 1,
            flag: true,
            what: format!(
                "environments ({ENVIRONMENT_BYTES} bytes each, a batch in each of {workers} workers)"
            ),
        },
    ];
    check_memory(&parts)
}

/// Checks the number of points a sweep file expands to, before it is expanded.
pub fn check_points(points: u128) -> Result<(), String> {
    if points > MAX_POINTS as u128 {
        return Err(format!(
            "the sweep has {points} points, at most {MAX_POINTS} are allowed: every point is planned and resolved before the sweep starts, and episodes.csv has a row per point and episode"
        ));
    }
    Ok(())
}

/// Why an input file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is {kind}, not a regular file; give the path of {what}")]
    Special {
        path: String,
        kind: &'static str,
        what: String,
    },
    #[error("{path} is {size} bytes; {what} is at most {max} bytes")]
    TooLarge {
        path: String,
        size: u64,
        max: u64,
        what: String,
    },
}

/// Opens an input file for reading: a regular file, never a device, a FIFO or a directory
/// (opened without blocking, so a FIFO with no writer is refused rather than waited on).
pub fn open_input(path: &Path, what: &str) -> Result<std::fs::File, ReadError> {
    use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
    let shown = path.display().to_string();
    let io = |source| ReadError::Io {
        path: shown.clone(),
        source,
    };
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(io)?;
    let kind = file.metadata().map_err(io)?.file_type();
    let special = if kind.is_file() {
        None
    } else if kind.is_dir() {
        Some("a directory")
    } else if kind.is_fifo() {
        Some("a FIFO")
    } else if kind.is_char_device() || kind.is_block_device() {
        Some("a device")
    } else if kind.is_socket() {
        Some("a socket")
    } else {
        Some("a special file")
    };
    match special {
        Some(kind) => Err(ReadError::Special {
            path: shown,
            kind,
            what: what.to_string(),
        }),
        None => Ok(file),
    }
}

/// Reads a whole input file of at most `max` bytes (`what` names the kind, "a trainer file").
pub fn read_input(path: &Path, what: &str, max: u64) -> Result<Vec<u8>, ReadError> {
    let shown = path.display().to_string();
    let io = |source| ReadError::Io {
        path: shown.clone(),
        source,
    };
    let file = open_input(path, what)?;
    let size = file.metadata().map_err(io)?.len();
    let too_large = |size| ReadError::TooLarge {
        path: shown.clone(),
        size,
        max,
        what: what.to_string(),
    };
    if size > max {
        return Err(too_large(size));
    }
    // A file that grows while it is read is still cut at the bound.
    let mut bytes = Vec::with_capacity(size as usize);
    file.take(max + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > max {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(episodes: u32, threads: usize, batch: usize) -> RunSize {
        RunSize {
            runs: 100,
            episodes,
            max_steps: 10_000,
            threads,
            batch,
            per_run: false,
            external: false,
            advice_timeout_ms: 1000,
        }
    }

    #[test]
    fn each_bound_names_the_value_and_why() {
        check_run(&run(1000, 2, 64)).unwrap();
        let e = check_run(&run(4_000_000_000, 2, 64)).unwrap_err();
        assert_eq!(e.error.name, "episodes", "{e}");
        assert!(
            e.as_flags().starts_with("--episodes 4000000000: at most "),
            "{e}"
        );
        assert!(e.to_string().contains("of memory"), "{e}");
        let e = check_run(&run(1000, 2, 100_000_000)).unwrap_err();
        assert_eq!((e.error.name, e.flag), ("batch", true), "{e}");
        let e = check_run(&run(1000, 100_000, 64)).unwrap_err();
        assert_eq!(e.error.name, "threads", "{e}");
        let e = check_run(&RunSize {
            runs: u64::MAX / 2,
            ..run(10, 1, 1)
        })
        .unwrap_err();
        assert!(e.to_string().contains("64 bits"), "{e}");
        assert!(max_runs(u32::MAX) > 1_000_000_000);
    }

    #[test]
    fn a_sweep_with_too_many_jobs_is_refused_by_its_runs() {
        let size = SweepSize {
            runs: max_runs(10_000),
            points: vec![(100, 10_000); 3],
            job_runs: 1000,
            workers: 2,
            batch: 64,
        };
        let e = check_sweep(&size).unwrap_err();
        assert_eq!((e.error.name, e.flag), ("runs", false), "{e}");
        assert!(
            e.in_sweep(Path::new("s.toml"))
                .starts_with("s.toml: runs = "),
            "{e}"
        );
        check_sweep(&SweepSize { runs: 100, ..size }).unwrap();
    }

    #[test]
    fn special_and_oversized_files_are_refused() {
        let e = read_input(Path::new("/dev/zero"), "a trainer file", 1 << 16).unwrap_err();
        assert!(e.to_string().contains("a device"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let e = read_input(dir.path(), "a trainer file", 1 << 16).unwrap_err();
        assert!(e.to_string().contains("a directory"), "{e}");
        let fifo = dir.path().join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = read_input(&fifo, "a trainer file", 1 << 16).unwrap_err();
        assert!(e.to_string().contains("a FIFO"), "{e}");
        let big = dir.path().join("big");
        std::fs::write(&big, vec![0u8; 100]).unwrap();
        let e = read_input(&big, "a trainer file", 99).unwrap_err();
        assert!(e.to_string().contains("at most 99 bytes"), "{e}");
        assert_eq!(read_input(&big, "x", 100).unwrap().len(), 100);
    }
}
