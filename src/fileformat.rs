//! The container of irlab's binary files (trainer tables, affordance models, data sets):
//!
//! ```text
//! magic (8 bytes) | format version (u32 LE) | body length (u64 LE) | body (bincode 2) | CRC-32 of body (u32 LE)
//! ```
//!
//! Reading checks each part in that order, so a file of the wrong kind, of another version, cut
//! short or damaged is refused with a message that says which.

use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::Path;

const HEAD: usize = 8 + 4 + 8;
const TAIL: usize = 4;

/// One kind of file: its magic bytes, current version, a name for messages, and the most bytes
/// a file of the kind may have (a reader reads no more, however long the file).
#[derive(Debug, Clone, Copy)]
pub struct Kind {
    pub magic: [u8; 8],
    pub version: u32,
    pub name: &'static str,
    pub max_bytes: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum FileError {
    #[error(transparent)]
    Read(#[from] crate::limits::ReadError),
    #[error("{path} is not an irlab {kind} file (its first bytes are not the {kind} magic)")]
    WrongKind { path: String, kind: &'static str },
    #[error(
        "{path} is a {kind} file of format version {found}; this irlab reads version {expected}"
    )]
    Version {
        path: String,
        kind: &'static str,
        found: u32,
        expected: u32,
    },
    #[error("{path} is truncated: {len} bytes, the {kind} file needs {needed}")]
    Truncated {
        path: String,
        kind: &'static str,
        len: usize,
        needed: usize,
    },
    #[error(
        "{path} is corrupted: checksum {computed:08x} of its contents does not match the stored {stored:08x}"
    )]
    Checksum {
        path: String,
        stored: u32,
        computed: u32,
    },
    #[error("{path} is corrupted: {detail}")]
    Body { path: String, detail: String },
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard()
}

/// Encodes `body` into a complete file image.
pub fn encode<T: Serialize>(kind: Kind, body: &T) -> Vec<u8> {
    let body = bincode::serde::encode_to_vec(body, config()).expect("plain data always encodes");
    let mut out = Vec::with_capacity(HEAD + body.len() + TAIL);
    out.extend_from_slice(&kind.magic);
    out.extend_from_slice(&kind.version.to_le_bytes());
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
    out
}

/// The CRC-32 of the body of a file image made by `encode`: the file's checksum.
pub fn checksum_of_image(image: &[u8]) -> u32 {
    u32::from_le_bytes(image[image.len() - TAIL..].try_into().unwrap())
}

/// FNV-1a, 64-bit: an identity of bytes that are not a file body (a plan, a path), where a
/// CRC-32's 32 bits are too few to tell many apart.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        hash ^= b as u64;
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
    hash
}

/// Decodes a file image; `path` is only used in messages. Returns the body and its checksum.
pub fn decode<T: DeserializeOwned>(
    kind: Kind,
    bytes: &[u8],
    path: &str,
) -> Result<(T, u32), FileError> {
    let path = path.to_string();
    if bytes.len() < 8 || bytes[..8] != kind.magic {
        return Err(FileError::WrongKind {
            path,
            kind: kind.name,
        });
    }
    if bytes.len() < HEAD {
        return Err(FileError::Truncated {
            path,
            kind: kind.name,
            len: bytes.len(),
            needed: HEAD,
        });
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    if version != kind.version {
        return Err(FileError::Version {
            path,
            kind: kind.name,
            found: version,
            expected: kind.version,
        });
    }
    let body_len = u64::from_le_bytes(bytes[12..20].try_into().unwrap());
    let needed = (HEAD as u64)
        .saturating_add(body_len)
        .saturating_add(TAIL as u64);
    if (bytes.len() as u64) < needed {
        return Err(FileError::Truncated {
            path,
            kind: kind.name,
            len: bytes.len(),
            needed: needed.min(usize::MAX as u64) as usize,
        });
    }
    if (bytes.len() as u64) > needed {
        return Err(FileError::Body {
            path,
            detail: format!(
                "{} bytes follow the end of the {} data",
                bytes.len() as u64 - needed,
                kind.name
            ),
        });
    }
    let body = &bytes[HEAD..HEAD + body_len as usize];
    let stored = u32::from_le_bytes(bytes[HEAD + body.len()..].try_into().unwrap());
    let computed = crc32fast::hash(body);
    if stored != computed {
        return Err(FileError::Checksum {
            path,
            stored,
            computed,
        });
    }
    let (value, used) =
        bincode::serde::decode_from_slice(body, config()).map_err(|e| FileError::Body {
            path: path.clone(),
            detail: e.to_string(),
        })?;
    if used != body.len() {
        return Err(FileError::Body {
            path,
            detail: format!("{} unread bytes in the body", body.len() - used),
        });
    }
    Ok((value, computed))
}

/// Reads and decodes a file: a regular file of at most `kind.max_bytes`.
pub fn read<T: DeserializeOwned>(kind: Kind, path: &Path) -> Result<(T, u32), FileError> {
    let what = format!("an irlab {} file", kind.name);
    let bytes = crate::limits::read_input(path, &what, kind.max_bytes)?;
    decode(kind, &bytes, &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    const KIND: Kind = Kind {
        magic: *b"IRLTEST\0",
        version: 3,
        name: "test",
        max_bytes: 1 << 16,
    };

    #[test]
    fn round_trip_and_every_kind_of_damage() {
        let body = (7u32, vec![1.5f32, -2.0], String::from("x"));
        let image = encode(KIND, &body);
        let (back, sum): ((u32, Vec<f32>, String), u32) = decode(KIND, &image, "f").unwrap();
        assert_eq!(back, body);
        assert_eq!(sum, checksum_of_image(&image));

        let other = Kind {
            magic: *b"IRLOTHR\0",
            ..KIND
        };
        let err = decode::<(u32, Vec<f32>, String)>(other, &image, "f").unwrap_err();
        assert!(matches!(err, FileError::WrongKind { .. }), "{err}");

        let newer = Kind { version: 4, ..KIND };
        let err = decode::<(u32, Vec<f32>, String)>(newer, &image, "f").unwrap_err();
        assert!(err.to_string().contains("version 3"), "{err}");

        for cut in [0, 5, 12, 20, image.len() - 1] {
            let err = decode::<(u32, Vec<f32>, String)>(KIND, &image[..cut], "f").unwrap_err();
            assert!(
                matches!(
                    err,
                    FileError::Truncated { .. } | FileError::WrongKind { .. }
                ),
                "cut {cut}: {err}"
            );
        }

        let mut flipped = image.clone();
        flipped[HEAD + 1] ^= 0x40;
        let err = decode::<(u32, Vec<f32>, String)>(KIND, &flipped, "f").unwrap_err();
        assert!(matches!(err, FileError::Checksum { .. }), "{err}");

        let mut longer = image.clone();
        longer.push(0);
        assert!(decode::<(u32, Vec<f32>, String)>(KIND, &longer, "f").is_err());
    }
}
