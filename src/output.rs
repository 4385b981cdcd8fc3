//! Writing results safely: an output directory that already holds results is refused unless the
//! user forces it, and every file is written under a temporary name and renamed into place, so
//! an interrupted command never leaves a half-written file under a final name.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error(
        "output directory {path} already holds results ({entry}); use --force to overwrite, or another --out"
    )]
    NotEmpty { path: String, entry: String },
    #[error("{path} exists and is not a directory; --out needs a directory")]
    NotADirectory { path: String },
    #[error("cannot write {path}: {source}")]
    Io { path: String, source: io::Error },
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
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<io::BufWriter<fs::File>>,
}

impl AtomicFile {
    pub fn create(path: &Path) -> Result<AtomicFile, OutputError> {
        let tmp = temporary_name(path);
        let file = fs::File::create(&tmp).map_err(|e| OutputError::io(&tmp, e))?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            file: Some(io::BufWriter::new(file)),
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
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file.as_mut().expect("not committed").write(buf)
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

/// `write_csv` for many rows, with the same bytes: the rows are cut into parts that every core
/// formats, taking the next part as it finishes one, while this thread writes the finished
/// parts in order. (A sweep's episodes.csv has a row per point and episode; formatting and
/// writing them one after the other was most of the time between its last result and its end.)
pub fn write_csv_parallel<T: Sync>(
    path: &Path,
    header: &[&str],
    rows: &[T],
    fill: impl Fn(&mut Cells, &T) + Sync,
) -> Result<(), OutputError> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    const PART_ROWS: usize = 4096;
    let mut file = AtomicFile::create(path)?;
    let io = |e| OutputError::io(path, e);
    file.write_all(header_line(header).as_bytes()).map_err(io)?;
    let parts: Vec<&[T]> = rows.chunks(PART_ROWS).collect();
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

fn header_line(header: &[&str]) -> String {
    let mut line = String::new();
    let mut cells = Cells::new(&mut line);
    for name in header {
        cells.text(name);
    }
    line.push('\n');
    line
}

/// Appends the cells of CSV rows: numbers with the shortest text that reads back as the same
/// value (Ryū; `{}` gives the same digits at ten times the cost, which shows in sweeps with
/// tens of thousands of rows), empty for "not defined", commas between; text is quoted only
/// when it holds a comma, a quote or a line break.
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
        self.line.push_str(ryu::Buffer::new().format(v));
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

    pub fn int(&mut self, v: impl itoa::Integer) -> &mut Self {
        self.comma();
        self.line.push_str(itoa::Buffer::new().format(v));
        self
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

    #[test]
    fn a_directory_with_results_is_refused_unless_forced() {
        let dir = tempfile::tempdir().unwrap();
        prepare_dir(dir.path(), false).unwrap();
        fs::write(dir.path().join("episodes.csv"), "x").unwrap();
        let err = prepare_dir(dir.path(), false).unwrap_err();
        assert!(err.to_string().contains("--force"), "{err}");
        prepare_dir(dir.path(), true).unwrap();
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
        write_csv_parallel(&many, &["i", "x"], &rows, fill).unwrap();
        assert_eq!(fs::read(&one).unwrap(), fs::read(&many).unwrap());
        write_csv_parallel(&many, &["i", "x"], &rows[..0], fill).unwrap();
        assert_eq!(fs::read_to_string(&many).unwrap(), "i,x\n");
    }
}
