//! Policy versions that are never reused, across restarts from older checkpoints too.
//!
//! An actor swaps in a policy only when its version is above the one it holds, and every
//! transition carries the version that acted. The learner publishes every
//! `distributed.publish_every` updates but checkpoints only every `--checkpoint-every-s`, so a
//! learner killed between two checkpoints resumes at an older version `C` while its actors hold
//! versions up to some `N > C`. Counting on from `C` would name new weights with numbers the
//! actors already hold: they would keep the dead learner's last policy until the counter passed
//! `N`, and versions `C+1..=N` would each name two different policies.
//!
//! The fix is a durable reservation (hi/lo allocation): `<out>/policy-versions.json` holds
//! `reserved`, which no published version exceeds. Before publishing a version above it, the
//! learner raises it by [`VERSION_BLOCK`] and writes it durably; a start continues above the
//! larger of the checkpoint's version and the reservation. The bound is the learner's own file,
//! not what clients report, so a client cannot push the counter. The cost is one small durable
//! write per [`VERSION_BLOCK`] publishes, and versions that skip ahead by up to a block after an
//! unclean restart. A clean stop shrinks the reservation to the last version (it is then also
//! the checkpoint's), so a clean restart republishes the same weights under the same version.
//!
//! The file also names the run folder's *lineage*, a random id drawn when a start finds none
//! and written durably before anything is published. Every policy carries it
//! ([`acrnav_proto::PolicyId`]): a learner that starts without its folder (lost with its
//! volume) draws a new lineage and counts from 1 again, and actors swap its policies in
//! although their versions are lower than the ones they hold.
//!
//! # Layout
//! - [`Versions`]: the pure counter, its invariant and its tests.
//! - [`load`] / [`store_reserved`]: the file.

use std::path::{Path, PathBuf};

use acrnav_learner::fsio;
use serde::{Deserialize, Serialize};

use crate::error::LearnerServiceError;

/// The file that holds the reservation, in the run folder (outside `learner/`, which a
/// checkpoint replaces as a whole).
pub(crate) const VERSIONS_FILE: &str = "policy-versions.json";

/// How far one durable write raises the reservation: at one publish per second, one write every
/// 17 minutes; after an unclean restart, versions skip ahead by at most this.
pub(crate) const VERSION_BLOCK: u64 = 1024;

/// What [`VERSIONS_FILE`] holds.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
struct Reservation {
    /// No version published from this run folder exceeds this.
    reserved: u64,
    /// The run folder's lineage (never 0); absent in a file written before lineages, and then
    /// drawn by the next start.
    #[serde(default)]
    lineage: Option<u64>,
}

/// What a start reads from the run folder: see [`load`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Stored {
    /// The reservation (0 without a file).
    pub(crate) reserved: u64,
    /// The lineage, on disk before [`load`] returns.
    pub(crate) lineage: u64,
}

/// The learner's policy-version counter.
///
/// Invariant: `last <= reserved`, and a version above the reservation on disk is handed out only
/// after [`Versions::advance`] has written a larger one; so every version handed out by any
/// start of this run folder is at most the reservation a later start reads, and that start
/// hands out only larger ones. `held` is whether `last` names weights this start published (the
/// checkpoint records it; before the first publish it records 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Versions {
    last: u64,
    reserved: u64,
    held: bool,
    lineage: u64,
}

/// The next version, and the reservation to write durably before publishing it (`None` when the
/// one on disk already covers it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Next {
    version: u64,
    reserve: Option<u64>,
}

impl Versions {
    /// A start whose file holds `stored` and whose checkpoint's version is `checkpoint` (0
    /// without one; its weights are then republished with [`Versions::republish`]).
    pub(crate) fn start(checkpoint: u64, stored: Stored) -> Self {
        debug_assert!(stored.lineage != 0, "lineage 0 means no policy");
        let last = checkpoint.max(stored.reserved);
        Self {
            last,
            reserved: last,
            held: false,
            lineage: stored.lineage,
        }
    }

    /// The version of the weights this start published last, if it published any.
    pub(crate) fn held(&self) -> Option<u64> {
        self.held.then_some(self.last)
    }

    /// The run folder's lineage, which every published policy carries.
    pub(crate) fn lineage(&self) -> u64 {
        self.lineage
    }

    /// The version after the last one handed out; commit it with [`Versions::commit`] once its
    /// reservation (if any) is on disk.
    fn next(&self) -> Next {
        let version = self.last + 1;
        let reserve = (version > self.reserved).then(|| self.last + VERSION_BLOCK);
        Next { version, reserve }
    }

    /// Records `next` as handed out (its reservation written).
    fn commit(&mut self, next: Next) {
        debug_assert_eq!(next.version, self.last + 1, "a stale Next");
        if let Some(r) = next.reserve {
            self.reserved = r;
        }
        self.last = next.version;
        self.held = true;
        debug_assert!(self.last <= self.reserved);
    }

    /// Hands out the next version, first writing its reservation to `out` when it needs one; on
    /// an error nothing is handed out and the counter stays as it was.
    pub(crate) fn advance(&mut self, out: &Path) -> Result<u64, LearnerServiceError> {
        let next = self.next();
        if let Some(r) = next.reserve {
            store_reserved(out, r, self.lineage)?;
        }
        self.commit(next);
        Ok(next.version)
    }

    /// The version to republish the resumed checkpoint's weights (its version `checkpoint`)
    /// under. After a clean stop the checkpoint holds the last version published, which is
    /// kept. After an unclean one, versions above the checkpoint's may have been published and
    /// be held by actors, so the weights get the first version above all of them, which actors
    /// swap in.
    pub(crate) fn republish(
        &mut self,
        checkpoint: u64,
        out: &Path,
    ) -> Result<u64, LearnerServiceError> {
        debug_assert!(
            checkpoint > 0 && !self.held,
            "republish once, a resumed checkpoint"
        );
        if self.last > checkpoint {
            return self.advance(out);
        }
        self.held = true;
        Ok(self.last)
    }

    /// Writes the reservation a clean stop leaves: the last version handed out, which its
    /// final checkpoint records (unchanged when this start published nothing).
    pub(crate) fn store_at_clean_stop(&mut self, out: &Path) -> Result<(), LearnerServiceError> {
        store_reserved(out, self.last, self.lineage)?;
        self.reserved = self.last;
        Ok(())
    }
}

fn path(out: &Path) -> PathBuf {
    out.join(VERSIONS_FILE)
}

/// The reservation and lineage in `out`. Without a file (a new run folder, a lost one, or one
/// from before the file existed, whose checkpoint then decides the version) the reservation is
/// 0. Without a lineage one is drawn and written durably before this returns, so that no policy
/// is published under a lineage a restart could draw anew. An unreadable file is an error
/// naming it: starting below it could reuse versions.
pub(crate) fn load(out: &Path) -> Result<Stored, LearnerServiceError> {
    let path = path(out);
    let r = match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str::<Reservation>(&text)
            .map_err(|source| LearnerServiceError::Json { path, source })?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Reservation::default(),
        Err(source) => {
            return Err(LearnerServiceError::Io {
                what: "reading",
                path,
                source,
            });
        }
    };
    if let Some(lineage) = r.lineage.filter(|&l| l != 0) {
        return Ok(Stored {
            reserved: r.reserved,
            lineage,
        });
    }
    let lineage = rand::random::<u64>().max(1);
    store_reserved(out, r.reserved, lineage)?;
    Ok(Stored {
        reserved: r.reserved,
        lineage,
    })
}

/// Writes `reserved` and `lineage` to `out` durably (a temporary file, fsync, rename, fsync of
/// the folder).
pub(crate) fn store_reserved(
    out: &Path,
    reserved: u64,
    lineage: u64,
) -> Result<(), LearnerServiceError> {
    let json = serde_json::to_string(&Reservation {
        reserved,
        lineage: Some(lineage),
    })
    .expect("the reservation serialises");
    fsio::write_atomic(&path(out), json.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lineage the tests' run folder has.
    const LINEAGE: u64 = 7;

    fn stored(reserved: u64) -> Stored {
        Stored {
            reserved,
            lineage: LINEAGE,
        }
    }

    /// Hands out `n` versions, writing reservations to `disk` as the trainer does.
    fn publish(v: &mut Versions, disk: &mut u64, n: u64) -> Vec<u64> {
        (0..n)
            .map(|_| {
                let next = v.next();
                if let Some(r) = next.reserve {
                    *disk = r;
                }
                v.commit(next);
                assert!(
                    v.held().is_some_and(|h| h <= *disk),
                    "a version above the reservation on disk"
                );
                next.version
            })
            .collect()
    }

    #[test]
    fn versions_after_an_unclean_restart_exceed_every_version_published_before() {
        let mut disk = 0;
        let mut v = Versions::start(0, stored(disk));
        let first = publish(&mut v, &mut disk, 3000);
        assert_eq!(
            first,
            (1..=3000).collect::<Vec<_>>(),
            "consecutive within a start"
        );
        // Three durable writes for 3000 versions, not one per publish.
        assert_eq!(disk, 3 * VERSION_BLOCK);
        // Killed: its last checkpoint held version 2500, actors may hold up to 3000.
        let dir = tempfile::tempdir().expect("dir");
        store_reserved(dir.path(), disk, LINEAGE).expect("store");
        let mut v = Versions::start(2500, stored(disk));
        let resumed = v.republish(2500, dir.path()).expect("republish");
        assert!(
            resumed > 3000,
            "the resumed weights reuse version {resumed}"
        );
        disk = load(dir.path()).expect("load").reserved;
        let after = publish(&mut v, &mut disk, 5);
        assert_eq!(after[0], resumed + 1);
        assert!(after.windows(2).all(|w| w[1] == w[0] + 1));
        // Killed again before its first reservation was used up: still above everything.
        let mut v = Versions::start(2500, stored(disk));
        assert!(publish(&mut v, &mut disk, 1)[0] > *after.last().expect("some"));
        // Killed before its first publish or checkpoint: a fresh agent, no checkpoint; its
        // first weights too get a version above every earlier one, and none is held before.
        let mut v = Versions::start(0, stored(disk));
        assert_eq!(v.held(), None);
        assert!(publish(&mut v, &mut disk, 1)[0] > *after.last().expect("some"));
        assert_eq!(v.lineage(), LINEAGE, "one lineage across restarts");
    }

    #[test]
    fn a_clean_stop_keeps_the_version_and_an_old_run_folder_starts_from_its_checkpoint() {
        let dir = tempfile::tempdir().expect("dir");
        let mut disk = 0;
        let mut v = Versions::start(0, stored(disk));
        publish(&mut v, &mut disk, 7);
        v.store_at_clean_stop(dir.path()).expect("store");
        let on_disk = load(dir.path()).expect("load");
        assert_eq!(on_disk, stored(7));
        // The final checkpoint holds version 7: it is republished as 7, and counting goes on.
        let mut v = Versions::start(7, on_disk);
        assert_eq!(v.republish(7, dir.path()).expect("republish"), 7);
        assert_eq!(v.held(), Some(7));
        disk = 7;
        assert_eq!(publish(&mut v, &mut disk, 2), vec![8, 9]);
        // A run folder from before the reservation file: its checkpoint decides.
        let old = tempfile::tempdir().expect("dir");
        let mut v = Versions::start(40, load(old.path()).expect("load"));
        assert_eq!(v.republish(40, old.path()).expect("republish"), 40);
        assert_eq!(load(old.path()).expect("load").reserved, 0);
    }

    #[test]
    fn a_lineage_is_drawn_once_per_run_folder_and_kept() {
        // A new (or lost) run folder: a lineage is drawn and on disk before anything is
        // published; every later start of the folder reads the same one.
        let dir = tempfile::tempdir().expect("dir");
        let first = load(dir.path()).expect("load");
        assert_eq!(first.reserved, 0);
        assert_ne!(first.lineage, 0);
        assert_eq!(load(dir.path()).expect("load"), first);
        let mut v = Versions::start(0, first);
        assert_eq!(v.advance(dir.path()).expect("advance"), 1);
        assert_eq!(
            load(dir.path()).expect("load"),
            Stored {
                reserved: VERSION_BLOCK,
                lineage: first.lineage
            },
            "a reservation keeps the lineage"
        );
        // Another folder (the first one lost): another lineage.
        let other = tempfile::tempdir().expect("dir");
        assert_ne!(load(other.path()).expect("load").lineage, first.lineage);
        // A file from before lineages keeps its reservation and gets a lineage, kept from then.
        std::fs::write(other.path().join(VERSIONS_FILE), "{\"reserved\": 2048}").expect("write");
        let upgraded = load(other.path()).expect("load");
        assert_eq!(upgraded.reserved, 2048);
        assert_ne!(upgraded.lineage, 0);
        assert_eq!(load(other.path()).expect("load"), upgraded);
    }

    #[test]
    fn the_file_round_trips_and_a_bad_one_is_an_error_naming_it() {
        let dir = tempfile::tempdir().expect("dir");
        store_reserved(dir.path(), 2048, LINEAGE).expect("store");
        assert_eq!(load(dir.path()).expect("load"), stored(2048));
        std::fs::write(dir.path().join(VERSIONS_FILE), "{\"reserved\": -1}").expect("write");
        let e = load(dir.path()).expect_err("refused").to_string();
        assert!(e.contains(VERSIONS_FILE), "{e}");
    }
}
