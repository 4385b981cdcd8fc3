//! Writing results safely: an output directory that already holds results is refused unless the
//! user forces it, and every file is written under a temporary name and renamed into place, so
//! an interrupted command never leaves a half-written file under a final name.
//!
//! `OutputDir` is how a command takes a directory, in two steps: `check` finds everything that
//! can refuse (not a directory, results there, another irlab command writing there) and changes
//! nothing; `claim`, once every other check of the command has passed too, makes the directory,
//! takes its lock and removes what `--force` or `--resume` says to.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("output directory {path} already holds results ({entry}); {hint}")]
    NotEmpty {
        path: String,
        entry: String,
        hint: String,
    },
    #[error("{path} exists and is not a directory; --out needs a directory")]
    NotADirectory { path: String },
    #[error(
        "another irlab command ({holder}) is writing to {path}; wait for it to finish, or use another --out"
    )]
    Busy { path: String, holder: String },
    #[error("cannot write {path}: {source}")]
    Io { path: String, source: io::Error },
}

/// The names irlab writes into an output directory: `irlab run`'s and a sweep's.
pub mod names {
    pub const EPISODES: &str = "episodes.csv";
    pub const SUMMARY: &str = "summary.csv";
    pub const EVALS: &str = "evals.csv";
    pub const RUNS: &str = "runs.csv";
    pub const RUN_MANIFEST: &str = "run.toml";
    pub const JOURNAL: &str = "journal.bin";
    pub const POINTS: &str = "points.csv";
    pub const RESOLVED: &str = "sweep.toml";
    pub const MANIFEST: &str = "manifest.toml";
    /// How a sweep's results were computed this time (workers, job sizes, times).
    pub const EXECUTION: &str = "execution.toml";
    /// When a shard's session started and what it had done then.
    pub const SESSION: &str = "session.toml";
    /// Every one of them: `--force` removes them all (a run forced into a sweep's directory,
    /// or a run without `--per-run` forced over one with it, leaves nothing stale).
    pub const ALL: [&str; 11] = [
        EPISODES,
        SUMMARY,
        EVALS,
        RUNS,
        RUN_MANIFEST,
        JOURNAL,
        POINTS,
        RESOLVED,
        MANIFEST,
        EXECUTION,
        SESSION,
    ];
    /// The lock whoever writes into the directory holds; it is not a result.
    pub const LOCK: &str = ".lock";
}

/// What a command means to do with its output directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Intent {
    /// Write into a new or empty directory.
    New,
    /// Start over: remove every earlier result first.
    Force,
    /// Carry on with what is there (a sweep's `--resume`).
    Resume,
}

/// An output directory checked for a command (`check`), then taken (`claim`).
#[derive(Debug)]
pub struct OutputDir {
    path: PathBuf,
    intent: Intent,
    /// Whether the directory was there when checked.
    existed: bool,
    lock: Option<fs::File>,
}

impl OutputDir {
    /// Checks that `dir` can take the outputs of a command, without changing anything. `hint`
    /// ends the message for a directory that already holds results (what to do instead). A
    /// lock file that exists is taken already, so that a command writing there is refused now.
    pub fn check(dir: &Path, intent: Intent, hint: &str) -> Result<OutputDir, OutputError> {
        let shown = dir.display().to_string();
        let existed = dir.exists();
        if existed && !dir.is_dir() {
            return Err(OutputError::NotADirectory { path: shown });
        }
        let mut lock = None;
        if existed {
            let mut entries = Vec::new();
            for entry in fs::read_dir(dir).map_err(|e| OutputError::io(dir, e))? {
                let name = entry.map_err(|e| OutputError::io(dir, e))?.file_name();
                if name != names::LOCK {
                    entries.push(name.to_string_lossy().into_owned());
                }
            }
            entries.sort();
            if let (Some(entry), Intent::New) = (entries.first(), intent) {
                return Err(OutputError::NotEmpty {
                    path: shown,
                    entry: entry.clone(),
                    hint: hint.to_string(),
                });
            }
            let path = dir.join(names::LOCK);
            if path.exists() {
                lock = Some(take_lock(&path, dir)?);
            }
        }
        Ok(OutputDir {
            path: dir.to_path_buf(),
            intent,
            existed,
            lock,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the directory existed when checked.
    pub fn existed(&self) -> bool {
        self.existed
    }

    /// Takes the directory: makes it, takes its lock (recording `holder`, say `irlab sweep`),
    /// and removes every known result (`Force`) or the temporary files a killed command left
    /// (`Force`, `Resume`). Run it once every check of the command has passed.
    pub fn claim(&mut self, holder: &str) -> Result<(), OutputError> {
        fs::create_dir_all(&self.path).map_err(|e| OutputError::io(&self.path, e))?;
        if self.lock.is_none() {
            self.lock = Some(take_lock(&self.path.join(names::LOCK), &self.path)?);
        }
        let lock = self.lock.as_mut().expect("taken above");
        let record = format!("{holder}, process {}\n", std::process::id());
        lock.set_len(0)
            .and_then(|()| lock.write_all(record.as_bytes()))
            .map_err(|e| OutputError::io(&self.path.join(names::LOCK), e))?;
        if self.intent == Intent::Force {
            for name in names::ALL {
                remove_if_there(&self.path.join(name))?;
            }
        }
        if self.intent != Intent::New {
            for entry in fs::read_dir(&self.path).map_err(|e| OutputError::io(&self.path, e))? {
                let path = entry.map_err(|e| OutputError::io(&self.path, e))?.path();
                if is_temporary(&path) {
                    remove_if_there(&path)?;
                }
            }
        }
        Ok(())
    }
}

/// Opens (or makes) a lock file and takes it; refuses if another process holds it. The file
/// taken must still be the one at `path` (its holder removes it when done, and a process that
/// opened it just before would otherwise hold a lock no one else sees).
fn take_lock(path: &Path, dir: &Path) -> Result<fs::File, OutputError> {
    use std::os::unix::fs::MetadataExt;
    loop {
        let mut file = fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(path)
            .map_err(|e| OutputError::io(path, e))?;
        match file.try_lock() {
            Ok(()) => {
                let held = file.metadata().map_err(|e| OutputError::io(path, e))?;
                let named = fs::metadata(path).ok();
                if named.is_some_and(|n| (n.dev(), n.ino()) == (held.dev(), held.ino())) {
                    return Ok(file);
                }
            }
            Err(fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = io::Read::read_to_string(&mut file, &mut holder);
                let holder = holder.trim();
                return Err(OutputError::Busy {
                    path: dir.display().to_string(),
                    holder: if holder.is_empty() {
                        "it holds the lock".into()
                    } else {
                        holder.to_string()
                    },
                });
            }
            Err(fs::TryLockError::Error(e)) => return Err(OutputError::io(path, e)),
        }
    }
}

impl Drop for OutputDir {
    /// A command done with its directory removes the lock file it holds (while it still holds
    /// it), so a finished directory holds only results.
    fn drop(&mut self) {
        if let Some(lock) = self.lock.take() {
            let _ = fs::remove_file(self.path.join(names::LOCK));
            drop(lock);
        }
    }
}

fn remove_if_there(path: &Path) -> Result<(), OutputError> {
    match fs::remove_file(path) {
        Err(e) if e.kind() != io::ErrorKind::NotFound => Err(OutputError::io(path, e)),
        _ => Ok(()),
    }
}

/// Whether `path` is a temporary file of `AtomicFile` for one of the known output names.
fn is_temporary(path: &Path) -> bool {
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
        return false;
    };
    names::ALL.iter().any(|known| {
        name.strip_prefix(known)
            .and_then(|rest| rest.strip_prefix(".tmp"))
            .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
    })
}

impl OutputError {
    pub fn io(path: &Path, source: io::Error) -> OutputError {
        OutputError::Io {
            path: path.display().to_string(),
            source,
        }
    }
}

/// Makes sure `dir` exists and holds no results (any entry counts), unless `force`.
pub fn prepare_dir(dir: &Path, force: bool) -> Result<(), OutputError> {
    if dir.exists() {
        if !dir.is_dir() {
            return Err(OutputError::NotADirectory {
                path: dir.display().to_string(),
            });
        }
        let first = fs::read_dir(dir)
            .map_err(|e| OutputError::io(dir, e))?
            .next()
            .transpose()
            .map_err(|e| OutputError::io(dir, e))?;
        if let (Some(entry), false) = (first, force) {
            return Err(OutputError::NotEmpty {
                path: dir.display().to_string(),
                entry: entry.file_name().to_string_lossy().into_owned(),
                hint: "use --force to overwrite, or another --out".into(),
            });
        }
    }
    fs::create_dir_all(dir).map_err(|e| OutputError::io(dir, e))
}

fn temporary_name(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

/// A file being written under a temporary name; `commit` renames it into place. Dropping it
/// without committing removes the temporary file.
///
/// A long file is handed to the disk as it is written (`WRITEBACK`), so that the sync of
/// `commit` waits for its last few megabytes, not for all of it: a sweep's `episodes.csv` of
/// 33 MB took 68 ms to sync after its last row, the largest part of the sweep's end.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<io::BufWriter<fs::File>>,
    /// Bytes written, and the bytes before this offset already handed to the disk.
    written: u64,
    handed: u64,
}

/// Bytes written between two hand-overs of a file's new pages to the disk.
const WRITEBACK: u64 = 1 << 20;

impl AtomicFile {
    pub fn create(path: &Path) -> Result<AtomicFile, OutputError> {
        let tmp = temporary_name(path);
        let file = fs::File::create(&tmp).map_err(|e| OutputError::io(&tmp, e))?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            file: Some(io::BufWriter::new(file)),
            written: 0,
            handed: 0,
        })
    }

    /// Flushes, syncs and renames the file to its final name.
    pub fn commit(mut self) -> Result<(), OutputError> {
        let file = self.file.take().expect("committed once");
        let file = file
            .into_inner()
            .map_err(|e| OutputError::io(&self.tmp, e.into_error()))?;
        file.sync_all().map_err(|e| OutputError::io(&self.tmp, e))?;
        fs::rename(&self.tmp, &self.path).map_err(|e| OutputError::io(&self.path, e))
    }

    /// Starts the disk writing the pages written since the last call, without waiting for it.
    /// Only a hint: where it fails or is not offered, `commit`'s sync writes them (and reports
    /// what went wrong).
    fn hand_to_disk(&mut self) {
        let file = self.file.as_ref().expect("not committed");
        let in_file = self.written - file.buffer().len() as u64;
        #[cfg(target_os = "linux")]
        {
            use std::os::fd::AsRawFd;
            // SAFETY: sync_file_range reads its integer arguments and touches no memory of ours.
            unsafe {
                libc::sync_file_range(
                    file.get_ref().as_raw_fd(),
                    self.handed as libc::off64_t,
                    (in_file - self.handed) as libc::off64_t,
                    libc::SYNC_FILE_RANGE_WRITE,
                )
            };
        }
        self.handed = in_file;
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.file.as_mut().expect("not committed").write(buf)?;
        self.written += n as u64;
        if self.written - self.handed >= WRITEBACK {
            self.hand_to_disk();
        }
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.file.as_mut().expect("not committed").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.is_some() {
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut file = AtomicFile::create(path).map_err(into_io)?;
    file.write_all(bytes)?;
    file.commit().map_err(into_io)
}

fn into_io(e: OutputError) -> io::Error {
    match e {
        OutputError::Io { source, .. } => source,
        other => io::Error::other(other.to_string()),
    }
}

/// Writes a CSV file atomically: the header, then one line per row, its cells appended by
/// `fill`.
pub fn write_csv<T>(
    path: &Path,
    header: &[&str],
    rows: impl IntoIterator<Item = T>,
    mut fill: impl FnMut(&mut Cells, T),
) -> Result<(), OutputError> {
    let mut file = AtomicFile::create(path)?;
    let io = |e| OutputError::io(path, e);
    file.write_all(header_line(header).as_bytes()).map_err(io)?;
    let mut line = String::new();
    for row in rows {
        line.clear();
        fill(&mut Cells::new(&mut line), row);
        line.push('\n');
        file.write_all(line.as_bytes()).map_err(io)?;
    }
    file.commit()
}

/// `write_csv` for many rows, with the same bytes: the rows are cut into parts of `part_rows`
/// (at least 1) that every core formats, taking the next part as it finishes one, while this
/// thread writes the finished parts in order. (A sweep's episodes.csv has a row per point and
/// episode; formatting and writing them one after the other was most of the time between its
/// last result and its end.)
pub fn write_csv_parallel<T: Sync>(
    path: &Path,
    header: &[&str],
    rows: &[T],
    part_rows: usize,
    fill: impl Fn(&mut Cells, &T) + Sync,
) -> Result<(), OutputError> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let mut file = AtomicFile::create(path)?;
    let io = |e| OutputError::io(path, e);
    file.write_all(header_line(header).as_bytes()).map_err(io)?;
    let parts: Vec<&[T]> = rows.chunks(part_rows.max(1)).collect();
    let next = AtomicUsize::new(0);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (done, finished) = std::sync::mpsc::channel::<(usize, String)>();
    std::thread::scope(|scope| {
        for _ in 0..cores.min(parts.len()) {
            let done = done.clone();
            let (parts, next, fill) = (&parts, &next, &fill);
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(part) = parts.get(i) else { break };
                    let mut text = String::with_capacity(part.len() * 128);
                    for row in *part {
                        fill(&mut Cells::new(&mut text), row);
                        text.push('\n');
                    }
                    if done.send((i, text)).is_err() {
                        break; // the writer failed and left
                    }
                }
            });
        }
        drop(done);
        // Parts arrive in any order; each is written once all before it are.
        let mut waiting = std::collections::BTreeMap::new();
        let mut written = 0;
        for (i, text) in finished {
            waiting.insert(i, text);
            while let Some(text) = waiting.remove(&written) {
                file.write_all(text.as_bytes()).map_err(io)?;
                written += 1;
            }
        }
        Ok::<(), OutputError>(())
    })?;
    file.commit()
}

pub fn header_line(header: &[&str]) -> String {
    let mut line = String::new();
    let mut cells = Cells::new(&mut line);
    for name in header {
        cells.text(name);
    }
    line.push('\n');
    line
}

/// Appends the cells of CSV rows: numbers with the shortest text that reads back as the same
/// value (zmij, in Ryū's notation; `{}` gives the same digits at many times the cost, which
/// shows in sweeps with hundreds of thousands of rows), empty for "not defined", commas
/// between; text is quoted only when it holds a comma, a quote or a line break.
pub struct Cells<'a> {
    line: &'a mut String,
    first: bool,
}

impl<'a> Cells<'a> {
    pub fn new(line: &'a mut String) -> Cells<'a> {
        Cells { line, first: true }
    }

    fn comma(&mut self) {
        if !self.first {
            self.line.push(',');
        }
        self.first = false;
    }

    pub fn float(&mut self, v: f64) -> &mut Self {
        self.comma();
        // Rates of none and of all, without the formatter: with advice rates of runs without
        // a trainer, a third of the floats of an `aff` sweep's `episodes.csv`.
        if v.to_bits() == 0 {
            self.line.push_str("0.0");
            return self;
        }
        if v == 1.0 {
            self.line.push_str("1.0");
            return self;
        }
        let mut buffer = zmij::Buffer::new();
        let text = buffer.format(v);
        // The text Ryū gives, which the files have always had: zmij writes a sign in positive
        // exponents (1e+16), Ryū does not (1e16). Their digits are the same. Below 10¹⁶ both
        // write no exponent, so only larger numbers (and NaN) are searched for the sign.
        if v.abs() < 1e16 {
            self.line.push_str(text);
            return self;
        }
        match text.bytes().position(|b| b == b'+') {
            Some(sign) => {
                self.line.push_str(&text[..sign]);
                self.line.push_str(&text[sign + 1..]);
            }
            None => self.line.push_str(text),
        }
        self
    }

    pub fn maybe(&mut self, v: Option<f64>) -> &mut Self {
        match v {
            Some(v) => self.float(v),
            None => {
                self.comma();
                self
            }
        }
    }

    pub fn int<T: itoa::Integer + Default + PartialEq>(&mut self, v: T) -> &mut Self {
        self.comma();
        // Most counts of most files are of nothing (advice in a run without a trainer).
        if v == T::default() {
            self.line.push('0');
        } else {
            self.line.push_str(itoa::Buffer::new().format(v));
        }
        self
    }

    /// An integer, or empty for "not defined".
    pub fn maybe_int<T: itoa::Integer + Default + PartialEq>(&mut self, v: Option<T>) -> &mut Self {
        match v {
            Some(v) => self.int(v),
            None => {
                self.comma();
                self
            }
        }
    }

    pub fn text(&mut self, v: &str) -> &mut Self {
        self.comma();
        if v.contains([',', '"', '\n', '\r']) {
            self.line.push('"');
            self.line.push_str(&v.replace('"', "\"\""));
            self.line.push('"');
        } else {
            self.line.push_str(v);
        }
        self
    }
}

/// Writes a TOML file atomically.
pub fn write_toml(path: &std::path::Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    use anyhow::Context;
    use std::io::Write;
    let text = toml::to_string_pretty(value).context("encoding a manifest")?;
    let mut file = AtomicFile::create(path)?;
    file.write_all(text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    file.commit()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file longer than `WRITEBACK`, written in pieces of odd lengths, is handed to the disk
    /// up to what left the buffer, and commits to exactly the bytes written.
    #[test]
    fn a_long_file_is_handed_to_the_disk_as_written_and_commits_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("long.csv");
        let mut file = AtomicFile::create(&path).unwrap();
        let mut expected = Vec::new();
        let mut piece = 0u32;
        while expected.len() as u64 <= 2 * WRITEBACK + 12_345 {
            piece += 1;
            let text = format!("{piece},{}\n", "x".repeat(piece as usize % 9_000));
            file.write_all(text.as_bytes()).unwrap();
            expected.extend_from_slice(text.as_bytes());
        }
        // At most the buffer (8 KiB) and the last piece (under 9 000 bytes) past a hand-over.
        assert!(file.handed <= file.written && file.written == expected.len() as u64);
        let pending = file.written - file.handed;
        assert!(
            pending < WRITEBACK + 20_000,
            "{pending} bytes not handed over"
        );
        file.commit().unwrap();
        assert_eq!(fs::read(&path).unwrap(), expected);
    }

    #[test]
    fn floats_have_ryus_text() {
        use rand_xoshiro::rand_core::{Rng, SeedableRng};
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(18);
        let special = [
            0.0,
            -0.0,
            1.0,
            0.1,
            -4.611,
            1e15,
            9999999999999998.0,
            1e16,
            -1e16,
            123456789012345680.0,
            -1e300,
            1e-7,
            5e-324,
            f64::MAX,
            f64::MIN_POSITIVE,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        // Every bit pattern at random, and the kind of values the files hold: rates, means.
        let random = (0..200_000).map(|_| f64::from_bits(rng.next_u64()));
        let ratios = (0..200_000).map(|i| (i % 1013) as f64 / (i % 997 + 1) as f64);
        let mut line = String::new();
        for v in special.into_iter().chain(random).chain(ratios) {
            line.clear();
            Cells::new(&mut line).float(v);
            assert_eq!(line, ryu::Buffer::new().format(v), "{v:e}");
        }
    }

    #[test]
    fn integers_have_their_decimal_text() {
        let mut line = String::new();
        let mut cells = Cells::new(&mut line);
        cells
            .int(0u32)
            .int(7u32)
            .int(0u64)
            .int(u64::MAX)
            .int(0i64)
            .int(-5i64);
        cells
            .maybe_int(Some(0u64))
            .maybe_int(None::<u64>)
            .int(i128::MIN);
        let expected = format!("0,7,0,{},0,-5,0,,{}", u64::MAX, i128::MIN);
        assert_eq!(line, expected);
    }

    #[test]
    fn a_directory_with_results_is_refused_unless_forced() {
        let dir = tempfile::tempdir().unwrap();
        prepare_dir(dir.path(), false).unwrap();
        fs::write(dir.path().join("episodes.csv"), "x").unwrap();
        let err = prepare_dir(dir.path(), false).unwrap_err();
        assert!(err.to_string().contains("--force"), "{err}");
        prepare_dir(dir.path(), true).unwrap();
    }

    fn names_in(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_directory_another_command_writes_to_is_refused_before_anything_changes() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("o");
        let mut first = OutputDir::check(&out, Intent::New, "h").unwrap();
        assert!(!out.exists(), "checking changes nothing");
        first.claim("irlab sweep").unwrap();
        fs::write(out.join(names::JOURNAL), "j").unwrap();
        for intent in [Intent::Force, Intent::Resume] {
            let err = OutputDir::check(&out, intent, "h").unwrap_err();
            assert!(matches!(err, OutputError::Busy { .. }), "{err}");
            assert!(err.to_string().contains("irlab sweep, process"), "{err}");
        }
        assert_eq!(names_in(&out), [names::LOCK, names::JOURNAL]);
        drop(first);
        assert_eq!(
            names_in(&out),
            [names::JOURNAL],
            "the lock goes with its holder"
        );

        // Forced: every known output and the temporaries of one go; nothing else does.
        fs::write(out.join(names::RUNS), "r").unwrap();
        fs::write(out.join("episodes.csv.tmp123"), "t").unwrap();
        fs::write(out.join("notes.txt"), "n").unwrap();
        let err = OutputDir::check(&out, Intent::New, "use --force").unwrap_err();
        assert!(err.to_string().contains("use --force"), "{err}");
        let mut forced = OutputDir::check(&out, Intent::Force, "h").unwrap();
        assert_eq!(names_in(&out).len(), 4, "checking changes nothing");
        forced.claim("irlab run").unwrap();
        assert_eq!(names_in(&out), [names::LOCK, "notes.txt"]);
    }

    #[test]
    fn a_resumed_directory_loses_only_temporary_files() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join(names::JOURNAL), "j").unwrap();
        fs::write(dir.path().join("manifest.toml.tmp99"), "t").unwrap();
        fs::write(dir.path().join("manifest.toml.tmpx"), "not ours").unwrap();
        let mut resumed = OutputDir::check(dir.path(), Intent::Resume, "h").unwrap();
        resumed.claim("irlab sweep").unwrap();
        drop(resumed);
        assert_eq!(names_in(dir.path()), [names::JOURNAL, "manifest.toml.tmpx"]);
    }

    #[test]
    fn an_uncommitted_file_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.csv");
        {
            let mut f = AtomicFile::create(&path).unwrap();
            f.write_all(b"partial").unwrap();
        }
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
        write_atomic(&path, b"done").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"done");
    }

    #[test]
    fn csv_rows_read_back_with_a_standard_reader() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.csv");
        let rows = [
            ("plain", 1u32, Some(0.1)),
            ("a, \"quoted\"\nname", 20, None),
        ];
        write_csv(&path, &["name", "n", "x"], rows, |cells, (name, n, x)| {
            cells.text(name).int(n).maybe(x);
        })
        .unwrap();
        let mut reader = csv::Reader::from_path(&path).unwrap();
        assert_eq!(reader.headers().unwrap(), vec!["name", "n", "x"]);
        let read: Vec<Vec<String>> = reader
            .records()
            .map(|r| r.unwrap().iter().map(String::from).collect())
            .collect();
        assert_eq!(
            read,
            vec![
                vec!["plain", "1", "0.1"],
                vec!["a, \"quoted\"\nname", "20", ""]
            ]
        );
    }

    #[test]
    fn rows_formatted_in_parallel_are_the_same_bytes() {
        let dir = tempfile::tempdir().unwrap();
        // Several parts, the last one short.
        let rows: Vec<(u64, f64)> = (0..10_001).map(|i| (i, i as f64 / 7.0)).collect();
        let fill = |cells: &mut Cells, &(i, x): &(u64, f64)| {
            cells.int(i).float(x);
        };
        let (one, many) = (dir.path().join("one.csv"), dir.path().join("many.csv"));
        write_csv(&one, &["i", "x"], &rows, fill).unwrap();
        for part_rows in [4096, 3, 1] {
            write_csv_parallel(&many, &["i", "x"], &rows, part_rows, fill).unwrap();
            assert_eq!(fs::read(&one).unwrap(), fs::read(&many).unwrap());
        }
        write_csv_parallel(&many, &["i", "x"], &rows[..0], 4096, fill).unwrap();
        assert_eq!(fs::read_to_string(&many).unwrap(), "i,x\n");
    }
}
