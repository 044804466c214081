//! Durable file writes: every file acrnav keeps (checkpoints, policy files, address files) goes
//! through here, so what survives a kill also survives a power cut. It lives in this crate
//! because it is the one libtorch-free crate that every writer (learner, replay-server, the
//! services) already depends on.
//!
//! The rules: a file is written under a temporary name that no other writer can pick
//! ([`temp_name`]: process id, time and a per-process counter, so a container's pid 1 on every
//! start does not collide with a stale file of the last start), flushed to disk (`fsync`),
//! renamed into place, and then its folder is flushed, so the rename itself is on disk before the
//! caller goes on. [`remove_stale_temps`] clears what a crash left behind.
//!
//! A checkpoint is a folder written as one set ([`CheckpointDir`]): a set is complete when its
//! marker file, written last after every other file of the set is on disk, exists. A new set is
//! written into `<dir>.new/`, then swapped in:
//!
//! 1. `<dir>.new/` filled and flushed, with its folder entries ([`SwapStep::Written`]);
//! 2. a stale `<dir>.old/` removed (only when `<dir>/` is complete) ([`SwapStep::StaleOldRemoved`]);
//! 3. `<dir>/` renamed to `<dir>.old/` ([`SwapStep::CurrentMovedAside`]);
//! 4. `<dir>.new/` renamed to `<dir>/` ([`SwapStep::NewMovedIntoPlace`]);
//! 5. `<dir>.old/` removed ([`SwapStep::OldRemoved`]).
//!
//! Every rename and removal is followed by an `fsync` of the parent folder before the next step,
//! so the steps reach the disk in this order. Invariant: once a set has been written, `<dir>/` or
//! `<dir>.old/` holds a complete one at every instant; [`CheckpointDir::newest`] picks `<dir>/`
//! if complete, else `<dir>.old/`. The old set is removed last, after the new one is in place on
//! disk.
//!
//! # Layout
//! - [`write_atomic`]: bytes to a file, durably.
//! - [`sync_file`], [`sync_dir`], [`rename_durable`], [`remove_dir_durable`]: the steps, for
//!   callers that write through a library (libtorch's safetensors writer) or swap folders.
//! - [`temp_name`], [`remove_stale_temps`]: temporary names and their clean-up.
//! - [`CheckpointDir`]: a folder written as one set; [`SwapStep`]: the steps of its swap, each a
//!   failpoint for the crash tests.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// A file-system step that failed, naming its path, or a checkpoint folder that is incomplete.
#[derive(Debug, thiserror::Error)]
pub enum FsError {
    /// An I/O error on `path`.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A checkpoint folder without its marker, or a set written without it.
    #[error("checkpoint {}: {message}", path.display())]
    Incomplete {
        /// The folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Every temporary file name starts with this, which is how [`remove_stale_temps`] knows it.
pub const TEMP_PREFIX: &str = ".acrnav-tmp-";

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FsError + '_ {
    move |source| FsError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// A temporary path beside `path`, unique to this process and call: `.acrnav-tmp-<pid>-<ns>-<n>-<name>`.
pub fn temp_name(path: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!(
        "{TEMP_PREFIX}{}-{ns}-{n}-{name}",
        std::process::id()
    ))
}

/// Flushes a file's contents to disk.
pub fn sync_file(path: &Path) -> Result<(), FsError> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(io(path))
}

/// Flushes a folder's entries (creations, renames, removals in it) to disk (a no-op where
/// folders cannot be opened as files, off Unix).
pub fn sync_dir(dir: &Path) -> Result<(), FsError> {
    if cfg!(not(unix)) {
        return Ok(());
    }
    // An empty parent means the current folder.
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    std::fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(io(dir))
}

fn parent(path: &Path) -> &Path {
    path.parent().unwrap_or(Path::new("."))
}

/// Renames `from` to `to` and flushes the folder of each, so the rename is on disk.
pub fn rename_durable(from: &Path, to: &Path) -> Result<(), FsError> {
    std::fs::rename(from, to).map_err(io(to))?;
    sync_dir(parent(to))?;
    if parent(from) != parent(to) {
        sync_dir(parent(from))?;
    }
    Ok(())
}

/// Removes a folder tree and flushes its parent, so the removal is on disk.
pub fn remove_dir_durable(dir: &Path) -> Result<(), FsError> {
    std::fs::remove_dir_all(dir).map_err(io(dir))?;
    sync_dir(parent(dir))
}

/// Writes `bytes` to `path` durably: a unique temporary file in the same folder, `fsync`, rename,
/// `fsync` of the folder. A failure leaves `path` as it was and removes the temporary file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FsError> {
    use std::io::Write as _;
    let tmp = temp_name(path);
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| {
            f.write_all(bytes)?;
            f.sync_all()
        })
        .map_err(io(path));
    if let Err(e) = written.and_then(|()| rename_durable(&tmp, path)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    Ok(())
}

/// Whether `name` is a temporary file of a writer that is gone: its process id is this process'
/// (a temporary of an earlier start under the same pid, pid 1 in a container, since this is
/// called at start) or no running process has it (`/proc/<pid>` is absent). Another live
/// process' temporaries (an actor beside the learner in one run folder) are left alone.
fn is_stale_temp(name: &str) -> bool {
    let Some(rest) = name.strip_prefix(TEMP_PREFIX) else {
        return false;
    };
    let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
        // Not one of ours in form; only the prefix matched. Still ours by prefix: stale.
        return true;
    };
    pid == std::process::id() || !Path::new("/proc").join(pid.to_string()).exists()
}

/// Removes the temporary files ([`TEMP_PREFIX`]) a crash left in `dir` (see [`is_stale_temp`]);
/// returns how many. A missing folder has none. Call it at start, before this process writes.
pub fn remove_stale_temps(dir: &Path) -> Result<usize, FsError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(io(dir)(e)),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry.map_err(io(dir))?;
        let name = entry.file_name();
        if is_stale_temp(&name.to_string_lossy()) {
            let p = entry.path();
            let gone = if entry.file_type().map_err(io(&p))?.is_dir() {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
            gone.map_err(io(&p))?;
            removed += 1;
        }
    }
    if removed > 0 {
        sync_dir(dir)?;
    }
    Ok(removed)
}

/// A step of the swap, after which a crash may happen (the failpoints of [`CheckpointDir::write`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SwapStep {
    /// The new set is complete on disk in `<dir>.new/`.
    Written,
    /// A stale `<dir>.old/` was removed.
    StaleOldRemoved,
    /// `<dir>/` became `<dir>.old/`.
    CurrentMovedAside,
    /// `<dir>.new/` became `<dir>/`.
    NewMovedIntoPlace,
    /// `<dir>.old/` was removed: the swap is over.
    OldRemoved,
}

impl SwapStep {
    /// Every step, in order.
    pub const ALL: [SwapStep; 5] = [
        SwapStep::Written,
        SwapStep::StaleOldRemoved,
        SwapStep::CurrentMovedAside,
        SwapStep::NewMovedIntoPlace,
        SwapStep::OldRemoved,
    ];
}

/// No failpoint: what production passes to [`CheckpointDir::write`].
pub fn no_failpoint<E>(_: SwapStep) -> Result<(), E> {
    Ok(())
}

/// A checkpoint folder `<dir>/` with its siblings `<dir>.new/` and `<dir>.old/`, whose sets are
/// complete when `marker` exists in them (see the module doc).
#[derive(Debug, Clone)]
pub struct CheckpointDir {
    dir: PathBuf,
    marker: &'static str,
}

impl CheckpointDir {
    /// The checkpoint at `dir`, its sets marked complete by the file `marker`.
    pub fn new(dir: impl Into<PathBuf>, marker: &'static str) -> Self {
        Self {
            dir: dir.into(),
            marker,
        }
    }

    /// `<dir>/`.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// `<dir>.<suffix>` next to `<dir>`.
    fn sibling(&self, suffix: &str) -> PathBuf {
        let mut name = self.dir.file_name().unwrap_or_default().to_os_string();
        name.push(".");
        name.push(suffix);
        self.dir.with_file_name(name)
    }

    /// `<dir>.new/`, where a set is written before it is swapped in.
    pub fn new_dir(&self) -> PathBuf {
        self.sibling("new")
    }

    /// `<dir>.old/`, the previous set during a swap.
    pub fn old_dir(&self) -> PathBuf {
        self.sibling("old")
    }

    fn complete(&self, dir: &Path) -> bool {
        dir.join(self.marker).is_file()
    }

    /// The newest complete set: `<dir>/`, else `<dir>.old/` (a crash inside the swap); `None`
    /// when there is none. A `<dir>/` holding files but no marker, with no complete
    /// `<dir>.old/`, is an error naming it: a caller must not start over on top of it.
    pub fn newest(&self) -> Result<Option<PathBuf>, FsError> {
        if self.complete(&self.dir) {
            return Ok(Some(self.dir.clone()));
        }
        let old = self.old_dir();
        if self.complete(&old) {
            return Ok(Some(old));
        }
        if std::fs::read_dir(&self.dir).is_ok_and(|mut e| e.next().is_some()) {
            return Err(FsError::Incomplete {
                path: self.dir.clone(),
                message: format!(
                    "no {} in it: the checkpoint is incomplete (move it away to start over)",
                    self.marker
                ),
            });
        }
        Ok(None)
    }

    /// Writes a new set: `fill` writes its files into the folder it is given, the marker last
    /// and every file flushed (through this module); then the swap of the module doc. `fail` is
    /// called after each step ([`no_failpoint`] in production; the crash tests return an error
    /// there, which ends the swap on the spot as a crash would). A failing `fill` (disk full)
    /// removes the partial set and leaves the previous one as it was.
    pub fn write<E: From<FsError>>(
        &self,
        fill: impl FnOnce(&Path) -> Result<(), E>,
        fail: &mut dyn FnMut(SwapStep) -> Result<(), E>,
    ) -> Result<(), E> {
        let (new, old) = (self.new_dir(), self.old_dir());
        if new.exists() {
            remove_dir_durable(&new)?;
        }
        std::fs::create_dir_all(&new).map_err(io(&new))?;
        let filled = fill(&new).and_then(|()| {
            if !self.complete(&new) {
                return Err(FsError::Incomplete {
                    path: new.clone(),
                    message: format!("the new set has no {}", self.marker),
                }
                .into());
            }
            sync_dir(&new)?;
            sync_dir(parent(&new))?;
            Ok(())
        });
        if let Err(e) = filled {
            let _ = std::fs::remove_dir_all(&new);
            return Err(e);
        }
        fail(SwapStep::Written)?;
        if self.dir.exists() {
            // `<dir>/` is complete here (it only ever comes from a renamed complete set), so a
            // `<dir>.old/` beside it is stale.
            if old.exists() {
                remove_dir_durable(&old)?;
                fail(SwapStep::StaleOldRemoved)?;
            }
            rename_durable(&self.dir, &old)?;
            fail(SwapStep::CurrentMovedAside)?;
        }
        rename_durable(&new, &self.dir)?;
        fail(SwapStep::NewMovedIntoPlace)?;
        if old.exists() {
            remove_dir_durable(&old)?;
        }
        fail(SwapStep::OldRemoved)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_atomic_replaces_and_leaves_no_temporary() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let p = dir.join("a.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn temp_names_differ_and_stale_ones_are_removed() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let p = dir.join("x");
        let (a, b) = (temp_name(&p), temp_name(&p));
        assert_ne!(a, b);
        std::fs::write(&a, b"stale").unwrap();
        std::fs::create_dir(&b).unwrap();
        std::fs::write(dir.join("keep"), b"kept").unwrap();
        // A writer that is gone (no such pid) and one that is alive (the parent of this test).
        let dead = dir.join(format!("{TEMP_PREFIX}4000000000-1-0-x"));
        std::fs::write(&dead, b"stale").unwrap();
        let live = dir.join(format!(
            "{TEMP_PREFIX}{}-1-0-x",
            std::os::unix::process::parent_id()
        ));
        std::fs::write(&live, b"in flight").unwrap();
        assert_eq!(remove_stale_temps(dir).unwrap(), 3);
        assert!(!a.exists() && !b.exists() && !dead.exists());
        assert!(dir.join("keep").exists() && live.exists());
        assert_eq!(remove_stale_temps(&dir.join("missing")).unwrap(), 0);
    }

    #[test]
    fn write_atomic_into_a_missing_folder_names_the_file() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let p = dir.join("no/such/a.json");
        let e = write_atomic(&p, b"x").unwrap_err().to_string();
        assert!(e.contains("a.json"), "{e}");
    }

    /// A set whose two files agree: `payload` and the marker both hold `tag`.
    fn fill(tag: &'static str) -> impl FnOnce(&Path) -> Result<(), FsError> {
        move |d: &Path| {
            write_atomic(&d.join("payload"), tag.as_bytes())?;
            write_atomic(&d.join(MARKER), tag.as_bytes())?;
            Ok(())
        }
    }

    /// The tag of the newest set, checked complete and consistent.
    fn newest_tag(ck: &CheckpointDir) -> Option<String> {
        let dir = ck.newest().expect("a readable checkpoint")?;
        let marker = std::fs::read_to_string(dir.join(MARKER)).expect("marker");
        let payload = std::fs::read_to_string(dir.join("payload")).expect("payload beside marker");
        assert_eq!(
            marker,
            payload,
            "a set mixes two writes in {}",
            dir.display()
        );
        Some(marker)
    }

    const MARKER: &str = "state.json";

    /// A checkpoint folder in a temporary folder (removed when the first half drops).
    fn scratch() -> (tempfile::TempDir, CheckpointDir) {
        let tmp = tempfile::tempdir().unwrap();
        let ck = CheckpointDir::new(tmp.path().join("learner"), MARKER);
        (tmp, ck)
    }

    /// What a simulated crash returns.
    fn crash(at: SwapStep) -> impl FnMut(SwapStep) -> Result<(), FsError> {
        move |s| {
            if s == at {
                return Err(FsError::Incomplete {
                    path: PathBuf::new(),
                    message: format!("simulated crash after {s:?}"),
                });
            }
            Ok(())
        }
    }

    #[test]
    fn a_crash_after_any_step_leaves_one_complete_set() {
        // Each starting state the swap can meet: nothing yet, one set, and the leftovers of
        // a crash after each step of an earlier swap.
        for step in SwapStep::ALL {
            for prior in [
                None,
                Some(SwapStep::CurrentMovedAside),
                Some(SwapStep::NewMovedIntoPlace),
            ] {
                let (_tmp, ck) = scratch();
                if let Some(p) = prior {
                    ck.write(fill("A"), &mut no_failpoint).unwrap();
                    assert!(ck.write(fill("B"), &mut crash(p)).is_err());
                    let expected = if p == SwapStep::NewMovedIntoPlace {
                        "B"
                    } else {
                        "A"
                    };
                    assert_eq!(newest_tag(&ck).as_deref(), Some(expected));
                }
                let before = newest_tag(&ck);
                let r = ck.write(fill("C"), &mut crash(step));
                let now = newest_tag(&ck);
                match r {
                    // The crash hit: the newest set is the old one or the new one, complete.
                    Err(_) => assert!(
                        now.as_deref() == Some("C") || now == before,
                        "after a crash at {step:?} (prior {prior:?}): {now:?}, before {before:?}"
                    ),
                    // The step was not on this path (no stale old, no current set).
                    Ok(()) => assert_eq!(now.as_deref(), Some("C")),
                }
                if step == SwapStep::NewMovedIntoPlace || step == SwapStep::OldRemoved {
                    assert_eq!(
                        now.as_deref(),
                        Some("C"),
                        "the new set is in place after {step:?}"
                    );
                }
                // The next swap finishes and leaves no sibling behind.
                ck.write(fill("D"), &mut no_failpoint).unwrap();
                assert_eq!(newest_tag(&ck).as_deref(), Some("D"));
                assert!(!ck.new_dir().exists() && !ck.old_dir().exists());
            }
        }
    }

    #[test]
    fn a_failed_fill_keeps_the_previous_set() {
        let (_tmp, ck) = scratch();
        ck.write(fill("A"), &mut no_failpoint).unwrap();
        let full = |_: &Path| {
            Err(FsError::Io {
                path: PathBuf::from("x"),
                source: std::io::Error::other("disk full"),
            })
        };
        let r = ck.write(full, &mut no_failpoint);
        assert!(r.unwrap_err().to_string().contains("disk full"));
        assert_eq!(newest_tag(&ck).as_deref(), Some("A"));
        assert!(!ck.new_dir().exists());
        // A fill that forgets its marker is refused, not swapped in.
        let r = ck.write(
            |d| write_atomic(&d.join("payload"), b"X"),
            &mut no_failpoint,
        );
        assert!(r.unwrap_err().to_string().contains(MARKER));
        assert_eq!(newest_tag(&ck).as_deref(), Some("A"));
    }

    #[test]
    fn an_unmarked_folder_is_an_error_and_an_empty_one_is_none() {
        let (_tmp, ck) = scratch();
        assert!(ck.newest().unwrap().is_none());
        std::fs::create_dir_all(ck.path()).unwrap();
        assert!(ck.newest().unwrap().is_none());
        std::fs::write(ck.path().join("agent.json"), b"{}").unwrap();
        let e = ck.newest().unwrap_err().to_string();
        assert!(
            e.contains("incomplete") && e.contains(MARKER) && e.contains("learner"),
            "{e}"
        );
    }
}
