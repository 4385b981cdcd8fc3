//! The journal of a sweep: completed jobs, appended as they complete, so that a coordinator
//! killed at any moment loses no finished work and `--resume` redoes none. Written records are
//! the kernel's as soon as `write` returns, so a crashed process loses none; `sync_every`
//! bounds what a machine that goes down can lose (redone by `--resume`) without a disk flush per
//! job.
//!
//! ```text
//! header:  magic "IRLJRNL\0" | version u32 | plan hash u64 | CRC-32 of the 20 bytes before it u32
//! record:  body length u32 | CRC-32 of body u32 | body (bincode 2 of `irlab_schemas::files::JournalEntry`)
//! ```
//!
//! Reading (`Journal::read`) changes nothing. It checks the header, then every record in turn,
//! and hands each to the caller, who checks it against the plan. A crash can leave only the last
//! record incomplete (cut short, or written but not flushed): that torn tail is reported and cut
//! off when the journal is reopened for writing (`Journal::resume`). Damage anywhere else — a
//! record that fails its checksum with records after it — is refused with its position: cutting
//! there would throw away the good records behind it.

use irlab_schemas::files::{JournalEntry, JournalEntryRef};
use std::fs::{File, OpenOptions};
use std::io::{BufReader, Read, Seek, SeekFrom, Write};
use std::path::Path;
use std::time::{Duration, Instant};

const MAGIC: [u8; 8] = *b"IRLJRNL\0";
const VERSION: u32 = 2;
const HEADER: usize = 8 + 4 + 8 + 4;
/// Bytes before each record's body: length and checksum.
const RECORD_HEAD: usize = 8;

#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("cannot use the journal {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Read(#[from] crate::limits::ReadError),
    #[error("{path} is not an irlab sweep journal")]
    NotAJournal { path: String },
    #[error(
        "{path} is a sweep journal of format version {found}; this irlab reads version {VERSION}: finish the sweep with the irlab that started it, or use --force to start over"
    )]
    Version { path: String, found: u32 },
    #[error(
        "{path} is damaged: its header fails its checksum (stored {stored:08x}, computed {computed:08x}); nothing was changed: use --force to start over, or another --out"
    )]
    DamagedHeader {
        path: String,
        stored: u32,
        computed: u32,
    },
    #[error(
        "{path} belongs to another sweep plan (journal {found:016x}, this plan {expected:016x}); the sweep file or an input it names (a trainer, an affordance model) changed since the sweep started: use another --out, or --force to start over"
    )]
    OtherPlan {
        path: String,
        found: u64,
        expected: u64,
    },
    #[error(
        "{path} is damaged at byte {at} (record {record}): {detail}, and {after} bytes of records follow it, so it is no torn last record; nothing was changed: the {record} records before it are intact, use --force to start over"
    )]
    Damaged {
        path: String,
        record: usize,
        at: u64,
        detail: String,
        after: u64,
    },
    #[error(
        "{path}: record {record} (byte {at}) does not fit the sweep: {detail}; nothing was changed: use --force to start over, or another --out"
    )]
    Misfit {
        path: String,
        record: usize,
        at: u64,
        detail: String,
    },
}

/// What reading a journal found: where its intact records end and what followed them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Intact {
    /// Records read and accepted.
    pub records: usize,
    /// Length of the header and the intact records, in bytes.
    pub len: u64,
    /// Bytes of a torn last record after them (0 if none).
    pub torn: u64,
}

/// An open journal, positioned for appending.
pub struct Journal {
    file: File,
    path: String,
    /// Records written since the last sync.
    unsynced: bool,
    last_sync: Instant,
    /// The record being written, kept between records so that writing one allocates nothing:
    /// as long as the head and `max_body` of the most episodes a record has had.
    record: Vec<u8>,
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard()
}

fn header(plan_hash: u64) -> [u8; HEADER] {
    let mut h = [0u8; HEADER];
    h[..8].copy_from_slice(&MAGIC);
    h[8..12].copy_from_slice(&VERSION.to_le_bytes());
    h[12..20].copy_from_slice(&plan_hash.to_le_bytes());
    let crc = crc32fast::hash(&h[..20]);
    h[20..].copy_from_slice(&crc.to_le_bytes());
    h
}

/// The bincode of `entry` (`config()`: little-endian, varints) written at the start of `out`,
/// which is at least `max_body` of its episodes long; returns its length. The same bytes as
/// `bincode::serde::encode_into_slice`, without serde's calls for every field: through them a
/// record of a thousand episodes took a quarter of the coordinator's main thread.
fn encode(entry: &JournalEntryRef, out: &mut [u8]) -> usize {
    let mut at = entry.point.put(out, 0);
    at = entry.run_start.put(out, at);
    at = entry.run_end.put(out, at);
    at = entry.env_steps.put(out, at);
    out[at..at + 8].copy_from_slice(&entry.engine_seconds.to_le_bytes());
    at = (entry.episodes.len() as u64).put(out, at + 8);
    for sums in entry.episodes {
        at = put_sums(sums, out, at);
    }
    at
}

/// A value written as bincode's varint encoding writes it.
trait Varint {
    /// Writes `self` at `out[at..]`, which has room for the widest (9 bytes); returns where
    /// it ends.
    fn put(self, out: &mut [u8], at: usize) -> usize;
}

impl Varint for u64 {
    /// Below 251 one byte; then a marker (251, 252, 253) and 2, 4 or 8 bytes, little-endian.
    #[inline]
    fn put(self, out: &mut [u8], at: usize) -> usize {
        let out = &mut out[at..at + 9];
        if self < 251 {
            out[0] = self as u8;
            at + 1
        } else if let Ok(v) = u16::try_from(self) {
            out[0] = 251;
            out[1..3].copy_from_slice(&v.to_le_bytes());
            at + 3
        } else if let Ok(v) = u32::try_from(self) {
            out[0] = 252;
            out[1..5].copy_from_slice(&v.to_le_bytes());
            at + 5
        } else {
            out[0] = 253;
            out[1..9].copy_from_slice(&self.to_le_bytes());
            at + 9
        }
    }
}

impl Varint for u32 {
    #[inline]
    fn put(self, out: &mut [u8], at: usize) -> usize {
        u64::from(self).put(out, at)
    }
}

impl Varint for i64 {
    /// Zigzag: 0, −1, 1, −2, … as 0, 1, 2, 3, …
    #[inline]
    fn put(self, out: &mut [u8], at: usize) -> usize {
        (((self << 1) ^ (self >> 63)) as u64).put(out, at)
    }
}

impl Varint for irlab_schemas::ipc::Wide {
    /// A struct of its two halves.
    #[inline]
    fn put(self, out: &mut [u8], at: usize) -> usize {
        let at = self.lo.put(out, at);
        self.hi.put(out, at)
    }
}

macro_rules! define_put_sums {
    ($($(#[doc = $doc:literal])* $name:ident: $aggregate:ty => $wire:ty),* $(,)?) => {
        /// Writes `sums` at `out[at..]`, its fields in order; returns where they end.
        #[inline]
        fn put_sums(sums: &irlab_schemas::ipc::EpisodeSums, out: &mut [u8], at: usize) -> usize {
            let mut at = at;
            $(at = sums.$name.put(out, at);)*
            at
        }
    };
}

irlab_schemas::episode_sum_fields!(define_put_sums);

/// The most bytes a record's body can have for jobs of at most `episodes` episodes: bincode
/// writes each 8-byte sum in at most 9 bytes, and the rest of the record in under 64.
pub fn max_body(episodes: u32) -> u64 {
    64 + episodes as u64 * 2 * std::mem::size_of::<irlab_schemas::ipc::EpisodeSums>() as u64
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
        file.write_all(&header(plan_hash)).map_err(io)?;
        file.sync_all().map_err(io)?;
        Ok(Journal::open(file, shown))
    }

    /// Reads the journal of `plan_hash` without changing it. `accept` is given every intact
    /// record in order and checks it against the plan; a record it refuses is reported with its
    /// position. Records longer than `max_body` bytes count as damage.
    pub fn read(
        path: &Path,
        plan_hash: u64,
        max_body: u64,
        mut accept: impl FnMut(JournalEntry) -> Result<(), String>,
    ) -> Result<Intact, JournalError> {
        let shown = path.display().to_string();
        let io = |source| JournalError::Io {
            path: shown.clone(),
            source,
        };
        let file = crate::limits::open_input(path, "a sweep journal")?;
        let file_len = file.metadata().map_err(io)?.len();
        let mut reader = BufReader::new(file);
        let mut head = [0u8; HEADER];
        let got = read_up_to(&mut reader, &mut head).map_err(io)?;
        if got < 12 || head[..8] != MAGIC {
            return Err(JournalError::NotAJournal { path: shown });
        }
        let version = u32::from_le_bytes(head[8..12].try_into().unwrap());
        if version != VERSION {
            return Err(JournalError::Version {
                path: shown,
                found: version,
            });
        }
        let computed = crc32fast::hash(&head[..20.min(got)]);
        let stored = if got == HEADER {
            u32::from_le_bytes(head[20..].try_into().unwrap())
        } else {
            !computed
        };
        if stored != computed {
            return Err(JournalError::DamagedHeader {
                path: shown,
                stored,
                computed,
            });
        }
        let found = u64::from_le_bytes(head[12..20].try_into().unwrap());
        if found != plan_hash {
            return Err(JournalError::OtherPlan {
                path: shown,
                found,
                expected: plan_hash,
            });
        }
        let mut at = HEADER as u64;
        let mut records = 0;
        let mut body = Vec::new();
        loop {
            let mut head = [0u8; RECORD_HEAD];
            let got = read_up_to(&mut reader, &mut head).map_err(io)?;
            if got == 0 {
                break;
            }
            let torn = Intact {
                records,
                len: at,
                torn: file_len - at,
            };
            if got < RECORD_HEAD {
                return Ok(torn);
            }
            let len = u32::from_le_bytes(head[..4].try_into().unwrap()) as u64;
            let crc = u32::from_le_bytes(head[4..].try_into().unwrap());
            let end = at + RECORD_HEAD as u64 + len;
            let damaged = |detail: String| JournalError::Damaged {
                path: shown.clone(),
                record: records,
                at,
                detail,
                after: file_len.saturating_sub(end),
            };
            if len > max_body {
                return Err(JournalError::Damaged {
                    path: shown.clone(),
                    record: records,
                    at,
                    detail: format!(
                        "its length field says {len} bytes, more than a record of this sweep can have ({max_body})"
                    ),
                    after: file_len - at - RECORD_HEAD as u64,
                });
            }
            if end > file_len {
                return Ok(torn); // cut short by a crash
            }
            body.resize(len as usize, 0);
            reader.read_exact(&mut body).map_err(io)?;
            let computed = crc32fast::hash(&body);
            if computed != crc {
                if end == file_len {
                    return Ok(torn); // the last record, written but not all on disk
                }
                return Err(damaged(format!(
                    "its checksum {crc:08x} does not match its contents ({computed:08x})"
                )));
            }
            let entry = match bincode::serde::decode_from_slice(&body, config()) {
                Ok((entry, used)) if used == body.len() => entry,
                Ok((_, used)) => {
                    return Err(damaged(format!("{} unread bytes in it", body.len() - used)));
                }
                Err(e) => return Err(damaged(format!("it does not decode ({e})"))),
            };
            accept(entry).map_err(|detail| JournalError::Misfit {
                path: shown.clone(),
                record: records,
                at,
                detail,
            })?;
            records += 1;
            at = end;
        }
        Ok(Intact {
            records,
            len: at,
            torn: 0,
        })
    }

    /// Opens a journal that `read` found intact up to `intact.len` for appending, cutting off
    /// the torn last record it found.
    pub fn resume(path: &Path, intact: &Intact) -> Result<Journal, JournalError> {
        let shown = path.display().to_string();
        let io = |source| JournalError::Io {
            path: shown.clone(),
            source,
        };
        let mut file = OpenOptions::new().write(true).open(path).map_err(io)?;
        if intact.torn > 0 {
            tracing::warn!(
                journal = %shown,
                bytes = intact.torn,
                "dropping a torn last journal record (the coordinator stopped while writing it); its job is redone"
            );
            file.set_len(intact.len).map_err(io)?;
        }
        file.seek(SeekFrom::Start(intact.len)).map_err(io)?;
        Ok(Journal::open(file, shown))
    }

    fn open(file: File, path: String) -> Journal {
        Journal {
            file,
            path,
            unsynced: false,
            last_sync: Instant::now(),
            record: Vec::new(),
        }
    }

    /// Appends one entry without waiting for the disk; `sync` makes it durable.
    pub fn write(&mut self, entry: &JournalEntryRef) -> Result<(), JournalError> {
        // The body after room for its head (length, CRC-32), then the head. Into a slice as
        // long as the longest body (`max_body`), not a growing vector.
        let most = RECORD_HEAD + max_body(entry.episodes.len() as u32) as usize;
        if self.record.len() < most {
            self.record.resize(most, 0);
        }
        let len = encode(entry, &mut self.record[RECORD_HEAD..most]);
        let record = &mut self.record[..RECORD_HEAD + len];
        let body = &record[RECORD_HEAD..];
        let head = [
            (body.len() as u32).to_le_bytes(),
            crc32fast::hash(body).to_le_bytes(),
        ];
        record[..RECORD_HEAD].copy_from_slice(head.as_flattened());
        let io = |source| JournalError::Io {
            path: self.path.clone(),
            source,
        };
        self.file.write_all(record).map_err(io)?;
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

/// Reads until `buf` is full or the input ends; returns the bytes read.
fn read_up_to(reader: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match reader.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

#[cfg(test)]
mod tests {
    use super::*;
    use irlab_schemas::ipc::{EpisodeSums, Wide};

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
                    reward_centi_sq: Wide { lo: 0, hi: 1 },
                    ..EpisodeSums::default()
                };
                3
            ],
        }
    }

    fn all(path: &Path, plan: u64) -> Result<(Vec<JournalEntry>, Intact), JournalError> {
        let mut entries = Vec::new();
        let intact = Journal::read(path, plan, max_body(3), |e| {
            entries.push(e);
            Ok(())
        })?;
        Ok((entries, intact))
    }

    fn written(path: &Path, entries: &[JournalEntry]) -> Vec<u64> {
        let mut j = Journal::create(path, 42).unwrap();
        let mut ends = vec![std::fs::metadata(path).unwrap().len()];
        for e in entries {
            j.write(&e.as_ref()).unwrap();
            j.sync().unwrap();
            ends.push(std::fs::metadata(path).unwrap().len());
        }
        ends
    }

    #[test]
    fn a_borrowed_entry_encodes_to_the_bytes_of_the_entry() {
        let e = entry(3);
        let owned = bincode::serde::encode_to_vec(&e, config()).unwrap();
        let borrowed = bincode::serde::encode_to_vec(e.as_ref(), config()).unwrap();
        assert_eq!(owned, borrowed);
    }

    #[test]
    fn a_record_is_its_head_and_the_bincode_of_its_entry_even_at_the_widest() {
        // Every sum at its widest varint (9 bytes; 2 × 9 for a wide one).
        trait Widest {
            fn widest() -> Self;
        }
        impl Widest for u64 {
            fn widest() -> u64 {
                u64::MAX
            }
        }
        impl Widest for i64 {
            fn widest() -> i64 {
                i64::MIN
            }
        }
        impl Widest for Wide {
            fn widest() -> Wide {
                Wide::from(u128::MAX)
            }
        }
        macro_rules! widest {
            ($($(#[doc = $doc:literal])* $name:ident: $aggregate:ty => $wire:ty),* $(,)?) => {
                EpisodeSums { $($name: <$wire as Widest>::widest(),)* }
            };
        }
        let mut wide = entry(7);
        wide.run_start = u64::MAX - 1;
        wide.run_end = u64::MAX;
        wide.episodes = vec![irlab_schemas::episode_sum_fields!(widest); 50];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.bin");
        // A short entry after a long one: the buffer is longer than the record.
        let ends = written(&path, &[wide.clone(), entry(1)]);
        let bytes = std::fs::read(&path).unwrap();
        for (e, at) in [wide, entry(1)].iter().zip(ends.windows(2)) {
            let body = bincode::serde::encode_to_vec(e, config()).unwrap();
            assert!(body.len() as u64 <= max_body(e.episodes.len() as u32));
            let record = &bytes[at[0] as usize..at[1] as usize];
            assert_eq!(record[..4], (body.len() as u32).to_le_bytes());
            assert_eq!(record[4..8], crc32fast::hash(&body).to_le_bytes());
            assert_eq!(record[8..], body[..]);
        }
    }

    #[test]
    fn records_are_encoded_as_bincode_encodes_them() {
        use rand_xoshiro::rand_core::{Rng, SeedableRng};
        // Values at every varint width and its edges, and at random widths.
        trait Pick {
            fn pick(rng: &mut rand_xoshiro::Xoshiro256PlusPlus) -> Self;
        }
        impl Pick for u64 {
            fn pick(rng: &mut rand_xoshiro::Xoshiro256PlusPlus) -> u64 {
                const EDGES: [u64; 10] = [
                    0,
                    1,
                    250,
                    251,
                    65_535,
                    65_536,
                    u32::MAX as u64,
                    u32::MAX as u64 + 1,
                    u64::MAX - 1,
                    u64::MAX,
                ];
                let r = rng.next_u64();
                match r % 3 {
                    0 => EDGES[(r >> 8) as usize % EDGES.len()],
                    _ => rng.next_u64() >> ((r >> 8) % 64),
                }
            }
        }
        impl Pick for i64 {
            fn pick(rng: &mut rand_xoshiro::Xoshiro256PlusPlus) -> i64 {
                u64::pick(rng) as i64
            }
        }
        impl Pick for u32 {
            fn pick(rng: &mut rand_xoshiro::Xoshiro256PlusPlus) -> u32 {
                u64::pick(rng) as u32
            }
        }
        impl Pick for Wide {
            fn pick(rng: &mut rand_xoshiro::Xoshiro256PlusPlus) -> Wide {
                Wide {
                    lo: u64::pick(rng),
                    hi: u64::pick(rng),
                }
            }
        }
        macro_rules! picked {
            ($($(#[doc = $doc:literal])* $name:ident: $aggregate:ty => $wire:ty),* $(,)?) => {
                |rng: &mut rand_xoshiro::Xoshiro256PlusPlus| EpisodeSums {
                    $($name: <$wire as Pick>::pick(rng),)*
                }
            };
        }
        let sums = irlab_schemas::episode_sum_fields!(picked);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(251);
        for episodes in [0, 1, 2, 300, 1000] {
            let entry = JournalEntry {
                point: u32::pick(&mut rng),
                run_start: u64::pick(&mut rng),
                run_end: u64::pick(&mut rng),
                env_steps: u64::pick(&mut rng),
                engine_seconds: f64::from_bits(rng.next_u64()),
                episodes: (0..episodes).map(|_| sums(&mut rng)).collect(),
            };
            let expected = bincode::serde::encode_to_vec(&entry, config()).unwrap();
            let mut out = vec![0; max_body(episodes) as usize];
            let len = encode(&entry.as_ref(), &mut out);
            assert_eq!(out[..len], expected[..], "{episodes} episodes");
        }
    }

    #[test]
    fn entries_survive_and_a_torn_tail_is_cut_off_on_resume() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.bin");
        let ends = written(&path, &[entry(0), entry(1)]);
        // A crash in the middle of the third record.
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(&[200, 0, 0, 0, 1, 2, 3]).unwrap();
        drop(f);
        let (entries, intact) = all(&path, 42).unwrap();
        assert_eq!(entries, vec![entry(0), entry(1)]);
        assert_eq!((intact.records, intact.len, intact.torn), (2, ends[2], 7));
        // Reading changed nothing; resuming cuts the torn record off.
        assert_eq!(std::fs::metadata(&path).unwrap().len(), ends[2] + 7);
        let mut j = Journal::resume(&path, &intact).unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().len(), ends[2]);
        j.write(&entry(2).as_ref()).unwrap();
        let (entries, _) = all(&path, 42).unwrap();
        assert_eq!(entries.len(), 3);
        assert!(matches!(
            all(&path, 43),
            Err(JournalError::OtherPlan { .. })
        ));
    }

    #[test]
    fn damage_before_good_records_is_refused_with_its_position() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.bin");
        let ends = written(&path, &[entry(0), entry(1), entry(2)]);
        let pristine = std::fs::read(&path).unwrap();
        let mut bytes = pristine.clone();
        bytes[ends[1] as usize + 12] ^= 0x20; // inside the second record's body
        std::fs::write(&path, &bytes).unwrap();
        let err = all(&path, 42).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, JournalError::Damaged { record: 1, at, .. } if at == ends[1]),
            "{msg}"
        );
        assert!(msg.contains(&format!("byte {}", ends[1])), "{msg}");
        assert_eq!(std::fs::read(&path).unwrap(), bytes, "nothing changed");

        // The same damage in the last record is a torn tail.
        let mut bytes = pristine.clone();
        bytes[ends[2] as usize + 12] ^= 0x20;
        std::fs::write(&path, &bytes).unwrap();
        let (entries, intact) = all(&path, 42).unwrap();
        assert_eq!((entries.len(), intact.torn), (2, ends[3] - ends[2]));

        // A length field gone wild is damage, not a record cut short.
        let mut bytes = pristine.clone();
        bytes[ends[1] as usize + 3] = 0x7f;
        std::fs::write(&path, &bytes).unwrap();
        assert!(matches!(
            all(&path, 42),
            Err(JournalError::Damaged { record: 1, .. })
        ));

        // A damaged header is damage, not another plan.
        let mut bytes = pristine.clone();
        bytes[13] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        assert!(matches!(
            all(&path, 42),
            Err(JournalError::DamagedHeader { .. })
        ));

        // A record the caller refuses is reported where it is.
        std::fs::write(&path, &pristine).unwrap();
        let err = Journal::read(&path, 42, max_body(3), |e| {
            if e.point == 2 {
                Err("no point 2".into())
            } else {
                Ok(())
            }
        })
        .unwrap_err();
        assert!(
            matches!(err, JournalError::Misfit { record: 2, at, .. } if at == ends[2]),
            "{err}"
        );
    }
}
