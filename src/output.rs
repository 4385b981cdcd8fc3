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

/// Writes a CSV file atomically from a header and rows of cells.
pub fn write_csv<I, R>(path: &Path, header: &[&str], rows: I) -> Result<(), OutputError>
where
    I: IntoIterator<Item = R>,
    R: IntoIterator,
    R::Item: AsRef<[u8]>,
{
    let file = AtomicFile::create(path)?;
    let mut writer = csv::Writer::from_writer(file);
    let csv_err = |e: csv::Error| OutputError::io(path, io::Error::other(e));
    writer.write_record(header).map_err(csv_err)?;
    for row in rows {
        writer.write_record(row).map_err(csv_err)?;
    }
    let file = writer
        .into_inner()
        .map_err(|e| OutputError::io(path, io::Error::other(e.to_string())))?;
    file.commit()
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
}
