//! Raw recordings on disk: compressed, checksummed, verified on read.
//!
//! # Format (`NAME.rec.gz`)
//!
//! A gzip stream (RFC 1952, so `zcat` opens it) of:
//!
//! 1. the magic line `FLAPREC1\n`;
//! 2. one line of JSON, the header: `n` (samples), `sample_rate_hz`, `tare_samples`,
//!    `settle_samples`, `post_tare_samples`, `cycles`, `emulated`, and `columns`, the
//!    column names with units in order;
//! 3. the columns, each `n` little-endian IEEE-754 f64: `t_s`, `stroke_rad`, `Fx_n`,
//!    `Fy_n`, `Fz_n`, `Tx_nm`, `Ty_nm`, `Tz_nm`, then `drive_current_a` and
//!    `drive_voltage_v` when present.
//!
//! Beside it, `NAME.rec.gz.sha256` holds the SHA-256 of the compressed file in
//! `sha256sum` format (`sha256sum -c NAME.rec.gz.sha256` checks it by hand). The agent
//! stores the path and digest with the result; [`read`] verifies the sidecar,
//! [`read_verified`] a digest given by the caller. Files are written to a temporary name,
//! fsynced and renamed, so a crash never leaves a half archive under the final name, and
//! an existing archive is never overwritten.

use flate2::Compression;
use flate2::read::GzDecoder;
use flate2::write::GzEncoder;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::rig::Recording;

const MAGIC: &[u8] = b"FLAPREC1\n";
const FT_COLUMNS: [&str; 6] = ["Fx_n", "Fy_n", "Fz_n", "Tx_nm", "Ty_nm", "Tz_nm"];
/// Largest sample count accepted on read (a 1-hour run at 100 kHz), against corrupt headers.
const MAX_SAMPLES: usize = 400_000_000;

/// Where an archive was written and what it is.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ArchiveRef {
    /// The `.rec.gz` file.
    pub path: PathBuf,
    /// SHA-256 of the file's bytes, lower-case hex.
    pub sha256_hex: String,
    /// The file's size in bytes.
    pub bytes: u64,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    n: usize,
    sample_rate_hz: f64,
    tare_samples: usize,
    settle_samples: usize,
    post_tare_samples: usize,
    cycles: u32,
    emulated: bool,
    columns: Vec<String>,
}

/// SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn archive_err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Archive {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

/// Serialise and compress `rec` (the bytes of a `.rec.gz` file).
pub fn encode(rec: &Recording) -> Result<Vec<u8>> {
    crate::signal::check_lengths(rec)?;
    let n = rec.len();
    let mut columns: Vec<String> = ["t_s", "stroke_rad"]
        .iter()
        .chain(FT_COLUMNS.iter())
        .map(|s| s.to_string())
        .collect();
    let drive = match (&rec.drive_current_a, &rec.drive_voltage_v) {
        (Some(i), Some(v)) => {
            columns.push("drive_current_a".into());
            columns.push("drive_voltage_v".into());
            Some((i, v))
        }
        (None, None) => None,
        _ => {
            return Err(Error::Signal(
                "drive current and voltage must both be present or both absent".into(),
            ));
        }
    };
    let header = Header {
        n,
        sample_rate_hz: rec.sample_rate_hz,
        tare_samples: rec.tare_samples,
        settle_samples: rec.settle_samples,
        post_tare_samples: rec.post_tare_samples,
        cycles: rec.cycles,
        emulated: rec.emulated,
        columns,
    };
    let mut raw = Vec::with_capacity(MAGIC.len() + 256 + n * 8 * 10);
    raw.extend_from_slice(MAGIC);
    raw.extend_from_slice(
        serde_json::to_string(&header)
            .map_err(|e| Error::Signal(format!("header: {e}")))?
            .as_bytes(),
    );
    raw.push(b'\n');
    let mut put = |col: &mut dyn Iterator<Item = f64>| {
        for v in col {
            raw.extend_from_slice(&v.to_le_bytes());
        }
    };
    put(&mut rec.t_s.iter().copied());
    put(&mut rec.stroke_rad.iter().copied());
    for c in 0..6 {
        put(&mut rec.ft.iter().map(|s| s[c]));
    }
    if let Some((i, v)) = drive {
        put(&mut i.iter().copied());
        put(&mut v.iter().copied());
    }
    let mut gz = GzEncoder::new(Vec::new(), Compression::new(6));
    gz.write_all(&raw)
        .and_then(|_| gz.finish())
        .map_err(|e| Error::io("compressing the recording", e))
}

/// Decompress and parse the bytes of a `.rec.gz` file (`path` only names it in errors).
pub fn decode(path: &Path, bytes: &[u8]) -> Result<Recording> {
    let mut raw = Vec::new();
    GzDecoder::new(bytes)
        .read_to_end(&mut raw)
        .map_err(|e| archive_err(path, format!("not a valid gzip stream: {e}")))?;
    let rest = raw
        .strip_prefix(MAGIC)
        .ok_or_else(|| archive_err(path, "not a flapfarm recording (bad magic)"))?;
    let nl = rest
        .iter()
        .position(|&b| b == b'\n')
        .ok_or_else(|| archive_err(path, "header line not terminated"))?;
    let header: Header = serde_json::from_slice(&rest[..nl])
        .map_err(|e| archive_err(path, format!("bad header: {e}")))?;
    let body = &rest[nl + 1..];
    let cols = header.columns.len();
    if header.n > MAX_SAMPLES || !(cols == 8 || cols == 10) {
        return Err(archive_err(
            path,
            format!("implausible header: {} samples, {cols} columns", header.n),
        ));
    }
    if body.len() != header.n * cols * 8 {
        return Err(archive_err(
            path,
            format!(
                "body holds {} bytes, the header promises {} ({} samples × {cols} columns × 8)",
                body.len(),
                header.n * cols * 8,
                header.n
            ),
        ));
    }
    let col = |k: usize| -> Vec<f64> {
        body[k * header.n * 8..(k + 1) * header.n * 8]
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("chunks_exact(8)")))
            .collect()
    };
    let mut ft = vec![[0.0; 6]; header.n];
    for c in 0..6 {
        for (s, v) in ft.iter_mut().zip(col(2 + c)) {
            s[c] = v;
        }
    }
    let (drive_current_a, drive_voltage_v) = if cols == 10 {
        (Some(col(8)), Some(col(9)))
    } else {
        (None, None)
    };
    Ok(Recording {
        sample_rate_hz: header.sample_rate_hz,
        t_s: col(0),
        stroke_rad: col(1),
        ft,
        tare_samples: header.tare_samples,
        settle_samples: header.settle_samples,
        post_tare_samples: header.post_tare_samples,
        cycles: header.cycles,
        emulated: header.emulated,
        drive_current_a,
        drive_voltage_v,
    })
}

fn sidecar(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".sha256");
    PathBuf::from(s)
}

fn write_new(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let tmp = dir.join(format!(
        ".{}.tmp",
        path.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    ));
    let ctx = |what: &str, p: &Path| format!("{what} {}", p.display());
    let mut f = fs::File::create(&tmp).map_err(|e| Error::io(ctx("creating", &tmp), e))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .map_err(|e| Error::io(ctx("writing", &tmp), e))?;
    drop(f);
    if path.exists() {
        let _ = fs::remove_file(&tmp);
        return Err(archive_err(path, "already exists; archives are never overwritten"));
    }
    fs::rename(&tmp, path).map_err(|e| Error::io(ctx("renaming into", path), e))?;
    if let Ok(d) = fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Write `rec` as `dir/NAME.rec.gz` plus its `.sha256` sidecar. `name` is a plain file
/// stem (letters, digits, `.`, `_`, `-`); `dir` is created if missing. Never overwrites.
pub fn write(dir: &Path, name: &str, rec: &Recording) -> Result<ArchiveRef> {
    if name.is_empty()
        || name.starts_with('.')
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
    {
        return Err(Error::config(
            "archive name",
            format!("{name:?} must be a plain file stem of letters, digits, '.', '_', '-'"),
        ));
    }
    fs::create_dir_all(dir).map_err(|e| Error::io(format!("creating {}", dir.display()), e))?;
    let path = dir.join(format!("{name}.rec.gz"));
    let bytes = encode(rec)?;
    let sha = sha256_hex(&bytes);
    write_new(&path, &bytes)?;
    let file_name = format!("{name}.rec.gz");
    write_new(&sidecar(&path), format!("{sha}  {file_name}\n").as_bytes())?;
    Ok(ArchiveRef {
        path,
        sha256_hex: sha,
        bytes: bytes.len() as u64,
    })
}

/// Read an archive and verify it against `expected_sha256_hex` (e.g. the digest stored
/// with the result). A mismatch is an error; nothing is decoded from a corrupt file.
pub fn read_verified(path: &Path, expected_sha256_hex: &str) -> Result<Recording> {
    let bytes = fs::read(path).map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    let actual = sha256_hex(&bytes);
    if !actual.eq_ignore_ascii_case(expected_sha256_hex.trim()) {
        return Err(archive_err(
            path,
            format!(
                "checksum mismatch: file has sha256 {actual}, expected {}",
                expected_sha256_hex.trim()
            ),
        ));
    }
    decode(path, &bytes)
}

/// Read an archive and verify it against its `.sha256` sidecar.
pub fn read(path: &Path) -> Result<Recording> {
    let side = sidecar(path);
    let text = fs::read_to_string(&side)
        .map_err(|e| Error::io(format!("reading checksum {}", side.display()), e))?;
    let expected = text
        .split_whitespace()
        .next()
        .filter(|h| h.len() == 64 && h.chars().all(|c| c.is_ascii_hexdigit()))
        .ok_or_else(|| archive_err(&side, "no SHA-256 digest in the checksum file"))?;
    read_verified(path, expected)
}
