//! Checkpoints: saving a buffer to, and restoring it from, a versioned binary file.
//!
//! # File format (version 1)
//! All integers and floats little-endian; CRC-32 is the IEEE polynomial (as in zlib and PNG).
//!
//! | offset | size | content                                        |
//! |-------:|-----:|------------------------------------------------|
//! | 0      | 8    | magic `ACRNRPLY` ([`MAGIC`])                   |
//! | 8      | 4    | `u32` format version ([`FORMAT_VERSION`])      |
//! | 12     | 8    | `u64` capacity                                 |
//! | 20     | 8    | `u64` obs_dim                                  |
//! | 28     | 8    | `u64` act_dim                                  |
//! | 36     | 8    | `u64` len                                      |
//! | 44     | 8    | `u64` cursor                                   |
//! | 52     | 8    | `u64` total_inserted                           |
//! | 60     | 4    | `u32` CRC-32 of bytes 0..60                    |
//! | 64     | P    | payload: the `len` occupied slots `0..len` of each column, in storage-slot order |
//! | 64 + P | 4    | `u32` CRC-32 of the payload                    |
//!
//! The payload is, in this order: `obs` (`len × obs_dim` f32), `actions` (`len × act_dim` f32),
//! `rewards` (`len` f32), `next_obs` (`len × obs_dim` f32), `terminated` (`len` bytes, 0 or 1),
//! `truncated` (`len` bytes, 0 or 1); so `P = len × bytes_per_transition`. Storing slots rather
//! than ages, with the cursor, restores the ring exactly: the same later overwrite order and, for
//! the same rng, the same samples.
//!
//! [`ReplayBuffer::load`] checks, in order: magic, version, header length, header CRC, header
//! consistency (`len = min(total_inserted, capacity)`, `cursor = total_inserted mod capacity`, non-zero
//! sizes), exact file size, payload CRC, then that every float is finite and every flag 0 or 1
//! and never both.

use std::fs::{self, File, OpenOptions};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;

use crate::buffer::{ReplayBuffer, slot_bytes};
use crate::error::ReplayError;
use crate::pace::PacedFile;

/// The first 8 bytes of every replay file.
pub const MAGIC: [u8; 8] = *b"ACRNRPLY";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// Bytes before the payload (fields and header CRC).
pub const HEADER_LEN: usize = 64;
const TRAILER_LEN: u64 = 4;
/// Floats converted per write / read call.
const CHUNK_FLOATS: usize = 1 << 16;
const IO_BUFFER: usize = 1 << 20;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReplayError + '_ {
    move |source| ReplayError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn corrupt(path: &Path, reason: impl Into<String>) -> ReplayError {
    ReplayError::Corrupt {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Writes bytes to `w` and feeds them to the CRC.
struct CrcWriter<W: Write> {
    inner: W,
    crc: crc32fast::Hasher,
}

impl<W: Write> CrcWriter<W> {
    fn bytes(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.crc.update(bytes);
        self.inner.write_all(bytes)
    }

    fn floats(&mut self, values: &[f32], scratch: &mut Vec<u8>) -> std::io::Result<()> {
        for chunk in values.chunks(CHUNK_FLOATS) {
            scratch.clear();
            scratch.extend(chunk.iter().flat_map(|x| x.to_le_bytes()));
            self.bytes(scratch)?;
        }
        Ok(())
    }
}

/// Reads bytes from `r` and feeds them to the CRC.
struct CrcReader<R: Read> {
    inner: R,
    crc: crc32fast::Hasher,
}

impl<R: Read> CrcReader<R> {
    fn bytes(&mut self, dst: &mut [u8]) -> std::io::Result<()> {
        self.inner.read_exact(dst)?;
        self.crc.update(dst);
        Ok(())
    }

    fn floats(&mut self, dst: &mut [f32], scratch: &mut Vec<u8>) -> std::io::Result<()> {
        for chunk in dst.chunks_mut(CHUNK_FLOATS) {
            scratch.resize(chunk.len() * 4, 0);
            self.bytes(scratch)?;
            for (x, b) in chunk.iter_mut().zip(scratch.chunks_exact(4)) {
                *x = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
        }
        Ok(())
    }
}

struct Header {
    capacity: u64,
    obs_dim: u64,
    act_dim: u64,
    len: u64,
    cursor: u64,
    total_inserted: u64,
}

impl Header {
    fn encode(&self) -> [u8; HEADER_LEN] {
        let mut h = [0u8; HEADER_LEN];
        h[0..8].copy_from_slice(&MAGIC);
        h[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
        let fields = [
            self.capacity,
            self.obs_dim,
            self.act_dim,
            self.len,
            self.cursor,
            self.total_inserted,
        ];
        for (k, v) in fields.iter().enumerate() {
            h[12 + 8 * k..20 + 8 * k].copy_from_slice(&v.to_le_bytes());
        }
        let crc = crc32fast::hash(&h[..60]);
        h[60..64].copy_from_slice(&crc.to_le_bytes());
        h
    }

    /// Decodes a full header whose magic and version were already checked.
    fn decode(h: &[u8; HEADER_LEN], path: &Path) -> Result<Self, ReplayError> {
        let stored = u32::from_le_bytes([h[60], h[61], h[62], h[63]]);
        let computed = crc32fast::hash(&h[..60]);
        if stored != computed {
            return Err(corrupt(
                path,
                format!(
                    "header checksum mismatch (stored {stored:#010x}, computed {computed:#010x})"
                ),
            ));
        }
        let field = |k: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&h[12 + 8 * k..20 + 8 * k]);
            u64::from_le_bytes(b)
        };
        Ok(Self {
            capacity: field(0),
            obs_dim: field(1),
            act_dim: field(2),
            len: field(3),
            cursor: field(4),
            total_inserted: field(5),
        })
    }

    fn check(&self, path: &Path) -> Result<(), ReplayError> {
        for (what, v) in [
            ("capacity", self.capacity),
            ("obs_dim", self.obs_dim),
            ("act_dim", self.act_dim),
        ] {
            if v == 0 {
                return Err(corrupt(path, format!("header {what} is 0")));
            }
        }
        let expected_len = self.total_inserted.min(self.capacity);
        if self.len != expected_len {
            return Err(corrupt(
                path,
                format!(
                    "header len {} inconsistent with total_inserted {} and capacity {} (expected {expected_len})",
                    self.len, self.total_inserted, self.capacity
                ),
            ));
        }
        let expected_cursor = self.total_inserted % self.capacity;
        if self.cursor != expected_cursor {
            return Err(corrupt(
                path,
                format!(
                    "header cursor {} inconsistent with total_inserted {} and capacity {} (expected {expected_cursor})",
                    self.cursor, self.total_inserted, self.capacity
                ),
            ));
        }
        Ok(())
    }
}

impl ReplayBuffer {
    /// Saves the buffer to `path` atomically: the file is written (buffered) to a temporary file
    /// in the same directory, flushed and fsynced, then renamed over `path`, and the directory is
    /// fsynced (on Unix). A crash leaves either the old file or the new one, never a partial one.
    /// The format is described in the [module docs](crate::persist); only the `len` occupied
    /// slots are written, so a checkpoint of a buffer that is not full is smaller.
    pub fn save(&self, path: &Path) -> Result<(), ReplayError> {
        self.save_paced(path, None)
    }

    /// [`save`](Self::save), written behind at most at `bytes_per_s` ([`PacedFile`]; `None`: as
    /// fast as the page cache takes it, as `save`).
    pub fn save_paced(&self, path: &Path, bytes_per_s: Option<f64>) -> Result<(), ReplayError> {
        if path.file_name().is_none() {
            return Err(ReplayError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "the checkpoint path has no file name",
                ),
            });
        }
        // A name no other writer can pick (pid, time, counter), removed on failure; a crash's
        // leftovers are cleared by `fsio::remove_stale_temps` at the next start.
        let tmp = crate::fsio::temp_name(path);
        let result = self
            .write_to(&tmp, bytes_per_s)
            .and_then(|()| Ok(crate::fsio::rename_durable(&tmp, path)?));
        if result.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        result
    }

    fn write_to(&self, tmp: &Path, bytes_per_s: Option<f64>) -> Result<(), ReplayError> {
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(tmp)
            .map_err(io_err(tmp))?;
        let header = Header {
            capacity: self.capacity as u64,
            obs_dim: self.obs_dim as u64,
            act_dim: self.act_dim as u64,
            len: self.len as u64,
            cursor: self.cursor as u64,
            total_inserted: self.total_inserted,
        };
        let mut w = BufWriter::with_capacity(IO_BUFFER, PacedFile::new(file, bytes_per_s));
        let write = |w: &mut BufWriter<PacedFile>| -> std::io::Result<()> {
            w.write_all(&header.encode())?;
            let (n, od, ad) = (self.len, self.obs_dim, self.act_dim);
            let mut cw = CrcWriter {
                inner: &mut *w,
                crc: crc32fast::Hasher::new(),
            };
            let mut scratch = Vec::with_capacity(CHUNK_FLOATS * 4);
            cw.floats(&self.obs[..n * od], &mut scratch)?;
            cw.floats(&self.actions[..n * ad], &mut scratch)?;
            cw.floats(&self.rewards[..n], &mut scratch)?;
            cw.floats(&self.next_obs[..n * od], &mut scratch)?;
            cw.bytes(&self.terminated[..n])?;
            cw.bytes(&self.truncated[..n])?;
            let crc = cw.crc.finalize();
            w.write_all(&crc.to_le_bytes())?;
            w.flush()
        };
        write(&mut w).map_err(io_err(tmp))?;
        let file = w.into_inner().map_err(|e| io_err(tmp)(e.into_error()))?;
        file.into_file().sync_all().map_err(io_err(tmp))
    }

    /// Restores a buffer saved by [`save`](Self::save): same capacity, dimensions, contents,
    /// cursor and `total_inserted`, so later sampling (same rng seed) and overwriting behave
    /// exactly as they would have on the saved buffer.
    ///
    /// Errors name the path: [`ReplayError::Io`], [`ReplayError::BadMagic`],
    /// [`ReplayError::UnsupportedVersion`], [`ReplayError::Truncated`] (file shorter than its
    /// header or than its header says), [`ReplayError::Corrupt`] (checksum mismatch, inconsistent
    /// header, trailing bytes, non-finite floats, invalid flags).
    pub fn load(path: &Path) -> Result<Self, ReplayError> {
        let file = File::open(path).map_err(io_err(path))?;
        let file_len = file.metadata().map_err(io_err(path))?.len();
        let mut r = BufReader::with_capacity(IO_BUFFER, file);

        let mut h = [0u8; HEADER_LEN];
        let got = read_up_to(&mut r, &mut h).map_err(io_err(path))?;
        if got >= 8 && h[..8] != MAGIC {
            let mut found = [0u8; 8];
            found.copy_from_slice(&h[..8]);
            return Err(ReplayError::BadMagic {
                path: path.to_path_buf(),
                found,
            });
        }
        if got >= 12 {
            let version = u32::from_le_bytes([h[8], h[9], h[10], h[11]]);
            if version != FORMAT_VERSION {
                return Err(ReplayError::UnsupportedVersion {
                    path: path.to_path_buf(),
                    found: version,
                    supported: FORMAT_VERSION,
                });
            }
        }
        if got < HEADER_LEN {
            if got < 8 && h[..got] != MAGIC[..got] {
                let mut found = [0u8; 8];
                found[..got].copy_from_slice(&h[..got]);
                return Err(ReplayError::BadMagic {
                    path: path.to_path_buf(),
                    found,
                });
            }
            return Err(ReplayError::Truncated {
                path: path.to_path_buf(),
                section: "header",
                expected: HEADER_LEN as u64,
                actual: file_len,
            });
        }
        let header = Header::decode(&h, path)?;
        header.check(path)?;

        let to_usize = |what: &str, v: u64| {
            usize::try_from(v)
                .map_err(|_| corrupt(path, format!("header {what} {v} does not fit in memory")))
        };
        let capacity = to_usize("capacity", header.capacity)?;
        let obs_dim = to_usize("obs_dim", header.obs_dim)?;
        let act_dim = to_usize("act_dim", header.act_dim)?;
        let len = to_usize("len", header.len)?;
        let payload = slot_bytes(obs_dim, act_dim)
            .and_then(|b| b.checked_mul(len))
            .map(|p| p as u64)
            .ok_or_else(|| corrupt(path, "header sizes overflow"))?;
        let expected = HEADER_LEN as u64 + payload + TRAILER_LEN;
        if file_len < expected {
            return Err(ReplayError::Truncated {
                path: path.to_path_buf(),
                section: "payload",
                expected,
                actual: file_len,
            });
        }
        if file_len > expected {
            return Err(corrupt(
                path,
                format!(
                    "{} trailing bytes: the header implies {expected} bytes, the file has {file_len}",
                    file_len - expected
                ),
            ));
        }

        let mut buf = ReplayBuffer::new(capacity, obs_dim, act_dim)
            .map_err(|e| corrupt(path, format!("header describes an invalid buffer: {e}")))?;
        let mut cr = CrcReader {
            inner: &mut r,
            crc: crc32fast::Hasher::new(),
        };
        let mut scratch = Vec::with_capacity(CHUNK_FLOATS * 4);
        let mut read = || -> std::io::Result<()> {
            cr.floats(&mut buf.obs[..len * obs_dim], &mut scratch)?;
            cr.floats(&mut buf.actions[..len * act_dim], &mut scratch)?;
            cr.floats(&mut buf.rewards[..len], &mut scratch)?;
            cr.floats(&mut buf.next_obs[..len * obs_dim], &mut scratch)?;
            cr.bytes(&mut buf.terminated[..len])?;
            cr.bytes(&mut buf.truncated[..len])
        };
        read().map_err(io_err(path))?;
        let computed = cr.crc.finalize();
        let mut trailer = [0u8; 4];
        r.read_exact(&mut trailer).map_err(io_err(path))?;
        let stored = u32::from_le_bytes(trailer);
        if stored != computed {
            return Err(corrupt(
                path,
                format!(
                    "payload checksum mismatch (stored {stored:#010x}, computed {computed:#010x})"
                ),
            ));
        }
        buf.check_contents(len)
            .map_err(|reason| corrupt(path, reason))?;
        buf.len = len;
        buf.cursor = to_usize("cursor", header.cursor)?;
        buf.total_inserted = header.total_inserted;
        Ok(buf)
    }

    /// Checks slots `0..len` of a freshly read buffer: finite floats, flags 0/1, never both set.
    fn check_contents(&self, len: usize) -> Result<(), String> {
        let floats: [(&str, &[f32], usize); 4] = [
            ("obs", &self.obs[..len * self.obs_dim], self.obs_dim),
            ("actions", &self.actions[..len * self.act_dim], self.act_dim),
            ("rewards", &self.rewards[..len], 1),
            (
                "next_obs",
                &self.next_obs[..len * self.obs_dim],
                self.obs_dim,
            ),
        ];
        for (field, values, width) in floats {
            if let Some(i) = values.iter().position(|x| !x.is_finite()) {
                return Err(format!(
                    "non-finite value {} in column {field} at slot {}",
                    values[i],
                    i / width
                ));
            }
        }
        for (field, flags) in [
            ("terminated", &self.terminated[..len]),
            ("truncated", &self.truncated[..len]),
        ] {
            if let Some(i) = flags.iter().position(|&f| f > 1) {
                return Err(format!(
                    "invalid flag byte {} in column {field} at slot {i}",
                    flags[i]
                ));
            }
        }
        let both = self.terminated[..len]
            .iter()
            .zip(&self.truncated[..len])
            .position(|(&a, &b)| a == 1 && b == 1);
        if let Some(i) = both {
            return Err(format!("slot {i} is both terminated and truncated"));
        }
        Ok(())
    }
}

/// Reads until `dst` is full or end of file; returns the bytes read.
fn read_up_to(r: &mut impl Read, dst: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < dst.len() {
        match r.read(&mut dst[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}
