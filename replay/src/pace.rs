//! Paced writing: a large file reaches the disk at a bounded rate, written behind a chunk at a time.
//!
//! A checkpoint of a full 2e6 buffer is about 730 MB. Written as fast as the page cache takes
//! it, its dirty pages are written back by the kernel's own threads, at normal priority, in
//! bursts (when the dirty limits are crossed and at the final `fsync`), beside the server's
//! request threads however nice the writer is (`checkpoint.writer_nice`). [`PacedFile`] writes
//! behind instead: after each [`CHUNK`] bytes it starts that chunk's writeback
//! (`sync_file_range`, `SYNC_FILE_RANGE_WRITE`), waits until the chunk before it is on disk and
//! drops that one from the page cache (`posix_fadvise`, `POSIX_FADV_DONTNEED`), so about two
//! chunks are dirty at a time and the final `fsync` finds little left; and it sleeps as its
//! [`Throttle`] says, so the bytes never run ahead of the rate. Durability is unchanged: the
//! caller still fsyncs the file and renames it (see [`crate::fsio`]); the write-behind calls are
//! advice, and where the platform lacks them (not Linux) or refuses them, only the rate applies.
//!
//! # Layout
//! - [`Throttle`]: the schedule, a pure function of bytes written and time elapsed.
//! - [`PacedFile`]: a [`Write`] over a [`File`] that writes behind and keeps to a [`Throttle`].

use std::fs::File;
use std::io::Write;
use std::time::{Duration, Instant};

/// Bytes between write-behind steps: large enough that the calls cost nothing next to the
/// writing, small enough that two of them in the page cache are nothing next to the buffer.
pub const CHUNK: u64 = 8 << 20;

/// The schedule of a writer held to `bytes_per_s`, allowed `burst` bytes ahead of it.
///
/// Invariant: a writer that, after each write, waits what [`Throttle::wrote`] returns has, at
/// the end of every wait, written at most `burst + bytes_per_s * elapsed` bytes, `elapsed`
/// counted from the instant the schedule starts. A writer slower than the rate never waits.
#[derive(Debug, Clone, PartialEq)]
pub struct Throttle {
    bytes_per_s: f64,
    burst: u64,
    written: u64,
}

impl Throttle {
    /// A schedule of `bytes_per_s` (finite, above zero) with `burst` bytes of slack.
    pub fn new(bytes_per_s: f64, burst: u64) -> Self {
        debug_assert!(
            bytes_per_s.is_finite() && bytes_per_s > 0.0,
            "a rate above zero, got {bytes_per_s}"
        );
        Self {
            bytes_per_s,
            burst,
            written: 0,
        }
    }

    /// Records `n` more bytes written at `elapsed` since the start; returns how long to wait
    /// before the next write (zero when the writer is not ahead of the rate).
    pub fn wrote(&mut self, n: u64, elapsed: Duration) -> Duration {
        self.written += n;
        let due = self.written.saturating_sub(self.burst) as f64 / self.bytes_per_s;
        Duration::from_secs_f64(due).saturating_sub(elapsed)
    }
}

/// A file written behind (see the [module docs](self)), at most at its [`Throttle`]'s rate.
/// Without a throttle it is the plain file: no write-behind, no waits.
#[derive(Debug)]
pub struct PacedFile {
    file: File,
    throttle: Option<Throttle>,
    started: Instant,
    /// Bytes written so far when paced, the offset of the next one (written from offset 0).
    written: u64,
    /// Where the chunk whose writeback was started last begins, and where it ends.
    behind: (u64, u64),
    waited: Duration,
}

impl PacedFile {
    /// `file`, empty and positioned at its start, written at most at `bytes_per_s` (`None`: as
    /// the plain file).
    pub fn new(file: File, bytes_per_s: Option<f64>) -> Self {
        Self {
            file,
            throttle: bytes_per_s.map(|r| Throttle::new(r, CHUNK)),
            started: Instant::now(),
            written: 0,
            behind: (0, 0),
            waited: Duration::ZERO,
        }
    }

    /// The time spent waiting for the rate so far.
    pub fn waited(&self) -> Duration {
        self.waited
    }

    /// The file, for its final `fsync`.
    pub fn into_file(self) -> File {
        self.file
    }

    /// Starts the writeback of what was written since the last step, then waits for the chunk
    /// before it and drops it from the page cache.
    fn write_behind(&mut self) {
        let (prev_start, prev_end) = self.behind;
        let now = (prev_end, self.written);
        start_writeback(&self.file, now.0, now.1 - now.0);
        if prev_end > prev_start {
            settle(&self.file, prev_start, prev_end - prev_start);
        }
        self.behind = now;
    }
}

impl Write for PacedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        let Some(throttle) = &mut self.throttle else {
            return Ok(n);
        };
        self.written += n as u64;
        let wait = throttle.wrote(n as u64, self.started.elapsed());
        if self.written - self.behind.1 >= CHUNK {
            self.write_behind();
        }
        if !wait.is_zero() {
            std::thread::sleep(wait);
            self.waited += wait;
        }
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

// The write-behind calls are advice: their errors are not the write's (a file system that does
// not support them answers EINVAL or ENOSYS), and a disk error shows at the caller's fsync.

#[cfg(target_os = "linux")]
fn start_writeback(file: &File, offset: u64, len: u64) {
    use std::os::fd::AsRawFd;
    // SAFETY: plain integers and a file descriptor this `File` keeps open for the call.
    unsafe {
        libc::sync_file_range(
            file.as_raw_fd(),
            offset as libc::off64_t,
            len as libc::off64_t,
            libc::SYNC_FILE_RANGE_WRITE,
        );
    }
}

#[cfg(target_os = "linux")]
fn settle(file: &File, offset: u64, len: u64) {
    use std::os::fd::AsRawFd;
    let (fd, off, len) = (
        file.as_raw_fd(),
        offset as libc::off64_t,
        len as libc::off64_t,
    );
    // SAFETY: as above.
    unsafe {
        libc::sync_file_range(
            fd,
            off,
            len,
            libc::SYNC_FILE_RANGE_WAIT_BEFORE
                | libc::SYNC_FILE_RANGE_WRITE
                | libc::SYNC_FILE_RANGE_WAIT_AFTER,
        );
        libc::posix_fadvise(fd, off, len, libc::POSIX_FADV_DONTNEED);
    }
}

#[cfg(not(target_os = "linux"))]
fn start_writeback(_: &File, _: u64, _: u64) {}

#[cfg(not(target_os = "linux"))]
fn settle(_: &File, _: u64, _: u64) {}

#[cfg(test)]
mod tests {
    use super::*;

    const MB: u64 = 1 << 20;

    #[test]
    fn a_writer_ahead_of_the_rate_waits_until_it_is_not() {
        let mut t = Throttle::new(MB as f64, 0);
        // One MiB at t = 0 at one MiB per second: due at 1 s.
        assert_eq!(t.wrote(MB, Duration::ZERO), Duration::from_secs(1));
        // Another at 1.5 s: due at 2 s.
        assert_eq!(
            t.wrote(MB, Duration::from_millis(1500)),
            Duration::from_millis(500)
        );
        // A slower writer never waits.
        assert_eq!(t.wrote(MB, Duration::from_secs(10)), Duration::ZERO);
    }

    #[test]
    fn the_burst_is_free_and_nothing_after_it_is() {
        let mut t = Throttle::new(MB as f64, 4 * MB);
        for _ in 0..4 {
            assert_eq!(t.wrote(MB, Duration::ZERO), Duration::ZERO);
        }
        assert_eq!(t.wrote(MB, Duration::ZERO), Duration::from_secs(1));
    }

    /// The invariant, over an irregular sequence of writes and clock readings: after every wait
    /// the bytes written are within `burst + rate * elapsed`.
    #[test]
    fn waiting_what_it_says_keeps_the_writer_within_the_rate() {
        let (rate, burst) = (3.0 * MB as f64, MB);
        let mut t = Throttle::new(rate, burst);
        let (mut clock, mut written) = (Duration::ZERO, 0u64);
        for i in 0..200u64 {
            let n = (i * 7919) % (2 * MB) + 1;
            clock += Duration::from_micros((i * 104_729) % 300_000);
            written += n;
            clock += t.wrote(n, clock);
            let allowed = burst as f64 + rate * clock.as_secs_f64();
            assert!(
                written as f64 <= allowed + 1.0,
                "write {i}: {written} > {allowed}"
            );
        }
    }

    #[test]
    fn a_paced_file_holds_what_was_written_and_waits_for_the_rate() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("paced");
        let file = File::create(&path).expect("create");
        // 20 MiB at 200 MiB/s with one 8 MiB chunk of slack cannot end sooner than 60 ms after
        // the start, however fast the disk (a lower bound the waits make, not a timing), and
        // passes two write-behind steps on the way.
        let block: Vec<u8> = (0..MB).map(|i| (i % 251) as u8).collect();
        let started = Instant::now();
        let mut w = PacedFile::new(file, Some(200.0 * MB as f64));
        for _ in 0..20 {
            w.write_all(&block).expect("write");
        }
        w.flush().expect("flush");
        assert!(started.elapsed() >= Duration::from_millis(60));
        assert!(started.elapsed() >= w.waited());
        w.into_file().sync_all().expect("sync");
        let back = std::fs::read(&path).expect("read");
        assert_eq!(back.len() as u64, 20 * MB);
        assert!(back.chunks(MB as usize).all(|c| c == block.as_slice()));
    }

    #[test]
    fn without_a_rate_it_is_the_plain_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("plain");
        let mut w = PacedFile::new(File::create(&path).expect("create"), None);
        w.write_all(&[7u8; 3 * CHUNK as usize]).expect("write");
        assert_eq!(w.waited(), Duration::ZERO);
        drop(w);
        assert_eq!(
            std::fs::read(&path).expect("read"),
            vec![7u8; 3 * CHUNK as usize]
        );
    }
}
