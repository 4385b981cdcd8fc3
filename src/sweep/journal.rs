//! The journal of a sweep: completed jobs, appended as they complete, so that a coordinator
//! killed at any moment loses no finished work and `--resume` redoes none. Written records are
//! the kernel's as soon as `write` returns, so a crashed process loses none; `sync_every`
//! bounds what a machine that goes down can lose (redone by `--resume`) without a disk flush per
//! job.
//!
//! ```text
//! header:  magic "IRLJRNL\0" | version u32 | plan hash u64
//! record:  body length u32 | CRC-32 of body u32 | body (bincode 2 of `irlab_schemas::files::JournalEntry`)
//! ```
//!
//! A crash can leave only the last record incomplete; reading stops at the first record that is
//! cut short or fails its checksum, and the file is truncated back to the last good one.

use irlab_schemas::files::JournalEntry;
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;
use std::time::{Duration, Instant};

const MAGIC: [u8; 8] = *b"IRLJRNL\0";
const VERSION: u32 = 1;
const HEADER: usize = 8 + 4 + 8;

#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("cannot use the journal {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not an irlab sweep journal")]
    NotAJournal { path: String },
    #[error(
        "{path} belongs to another sweep plan (journal {found:016x}, this plan {expected:016x}); the sweep file changed since the sweep started: use another --out, or --force to start over"
    )]
    OtherPlan {
        path: String,
        found: u64,
        expected: u64,
    },
}

/// An open journal, positioned for appending.
pub struct Journal {
    file: File,
    path: String,
    /// Records written since the last sync.
    unsynced: bool,
    last_sync: Instant,
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard()
}

impl Journal {
    /// Starts a new journal for `plan_hash` (the file must not exist).
    pub fn create(path: &Path, plan_hash: u64) -> Result<Journal, JournalError> {
        let shown = path.display().to_string();
        let io = |source| JournalError::Io {
            path: shown.clone(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(io)?;
        let mut header = Vec::with_capacity(HEADER);
        header.extend_from_slice(&MAGIC);
        header.extend_from_slice(&VERSION.to_le_bytes());
        header.extend_from_slice(&plan_hash.to_le_bytes());
        file.write_all(&header).map_err(io)?;
        file.sync_all().map_err(io)?;
        Ok(Journal::open(file, shown))
    }

    /// Opens an existing journal of `plan_hash`: returns it with every complete entry, after
    /// cutting off an incomplete last record.
    pub fn resume(
        path: &Path,
        plan_hash: u64,
    ) -> Result<(Journal, Vec<JournalEntry>), JournalError> {
        let shown = path.display().to_string();
        let io = |source| JournalError::Io {
            path: shown.clone(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(io)?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(io)?;
        if bytes.len() < HEADER
            || bytes[..8] != MAGIC
            || u32::from_le_bytes(bytes[8..12].try_into().unwrap()) != VERSION
        {
            return Err(JournalError::NotAJournal { path: shown });
        }
        let found = u64::from_le_bytes(bytes[12..20].try_into().unwrap());
        if found != plan_hash {
            return Err(JournalError::OtherPlan {
                path: shown,
                found,
                expected: plan_hash,
            });
        }
        let mut entries = Vec::new();
        let mut at = HEADER;
        while let Some(entry) = read_record(&bytes, at) {
            let (e, next) = entry;
            entries.push(e);
            at = next;
        }
        if at < bytes.len() {
            tracing::warn!(
                journal = %shown,
                bytes = bytes.len() - at,
                "dropping an incomplete last journal record (the coordinator stopped while writing it)"
            );
            file.set_len(at as u64).map_err(io)?;
        }
        file.seek(SeekFrom::End(0)).map_err(io)?;
        Ok((Journal::open(file, shown), entries))
    }

    fn open(file: File, path: String) -> Journal {
        Journal {
            file,
            path,
            unsynced: false,
            last_sync: Instant::now(),
        }
    }

    /// Appends one entry and syncs it to disk before returning.
    pub fn append(&mut self, entry: &JournalEntry) -> Result<(), JournalError> {
        self.write(entry)?;
        self.sync()
    }

    /// Appends one entry without waiting for the disk; `sync` makes it durable.
    pub fn write(&mut self, entry: &JournalEntry) -> Result<(), JournalError> {
        let body = bincode::serde::encode_to_vec(entry, config()).expect("plain data encodes");
        let mut record = Vec::with_capacity(8 + body.len());
        record.extend_from_slice(&(body.len() as u32).to_le_bytes());
        record.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
        record.extend_from_slice(&body);
        let io = |source| JournalError::Io {
            path: self.path.clone(),
            source,
        };
        self.file.write_all(&record).map_err(io)?;
        self.unsynced = true;
        Ok(())
    }

    /// Waits until every entry written so far is on disk.
    pub fn sync(&mut self) -> Result<(), JournalError> {
        self.file.sync_data().map_err(|source| JournalError::Io {
            path: self.path.clone(),
            source,
        })?;
        self.unsynced = false;
        self.last_sync = Instant::now();
        Ok(())
    }

    /// Syncs what was written, if the last sync is at least `every` ago.
    pub fn sync_every(&mut self, every: Duration) -> Result<(), JournalError> {
        if self.unsynced && self.last_sync.elapsed() >= every {
            self.sync()
        } else {
            Ok(())
        }
    }
}

fn read_record(bytes: &[u8], at: usize) -> Option<(JournalEntry, usize)> {
    let head = bytes.get(at..at + 8)?;
    let len = u32::from_le_bytes(head[..4].try_into().unwrap()) as usize;
    let crc = u32::from_le_bytes(head[4..].try_into().unwrap());
    let body = bytes.get(at + 8..at + 8 + len)?;
    if crc32fast::hash(body) != crc {
        return None;
    }
    let (entry, used) = bincode::serde::decode_from_slice(body, config()).ok()?;
    (used == len).then_some((entry, at + 8 + len))
}

#[cfg(test)]
mod tests {
    use super::*;
    use irlab_schemas::ipc::EpisodeSums;

    fn entry(point: u32) -> JournalEntry {
        JournalEntry {
            point,
            run_start: 5,
            run_end: 10,
            env_steps: 77,
            engine_seconds: 0.5,
            episodes: vec![
                EpisodeSums {
                    runs: 5,
                    successes: 2,
                    steps: 40,
                    reward_centi: -100,
                    reward_centi_sq: irlab_schemas::ipc::Wide { lo: 0, hi: 1 },
                    ..EpisodeSums::default()
                };
                3
            ],
        }
    }

    #[test]
    fn entries_survive_and_a_torn_tail_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.bin");
        let mut j = Journal::create(&path, 42).unwrap();
        j.append(&entry(0)).unwrap();
        j.append(&entry(1)).unwrap();
        drop(j);
        // A crash in the middle of the third record.
        let good_len = std::fs::metadata(&path).unwrap().len();
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(&[200, 0, 0, 0, 1, 2, 3]).unwrap();
        drop(f);
        let (mut j, entries) = Journal::resume(&path, 42).unwrap();
        assert_eq!(entries, vec![entry(0), entry(1)]);
        assert_eq!(std::fs::metadata(&path).unwrap().len(), good_len);
        j.append(&entry(2)).unwrap();
        let (_, entries) = Journal::resume(&path, 42).unwrap();
        assert_eq!(entries.len(), 3);
        assert!(matches!(
            Journal::resume(&path, 43),
            Err(JournalError::OtherPlan { .. })
        ));
    }
}
