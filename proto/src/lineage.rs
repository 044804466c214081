//! Which of two policies is the newer: [`PolicyId`], one rule for the learner's `Watch` stream,
//! the actors' swaps and the shared-memory subscriber.
//!
//! A version counts up within a *lineage*: the policies published from one learner run folder,
//! across its restarts (the learner's `policy-versions.json` keeps both, and never reuses a
//! version). A learner that starts without that folder, lost with its volume or a fresh one,
//! starts a new lineage whose versions count from 1 again. Compared by version alone, its
//! policies would look older than the ones actors hold: the actors would keep the lost
//! learner's last weights until the new one had published as many versions (hours, in a long
//! run), and, paced by the lost learner's update count, soon stop collecting, so the new learner
//! would train on old transitions only meanwhile (and with the replay-server's rate limiter
//! on, learner and actors would wait on each other for good).

/// A published policy's identity: its lineage and its version within it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct PolicyId {
    /// The learner run folder's random id, never 0 for a published policy (0: none held).
    pub lineage: u64,
    /// The version within the lineage, from 1 (0: none held).
    pub version: u64,
}

impl PolicyId {
    /// The identity of no policy (an actor before its first swap: random actions).
    pub const NONE: Self = Self {
        lineage: 0,
        version: 0,
    };

    /// Whether a holder of `held` should take this policy: one of another lineage, whatever
    /// its version (a learner that started afresh replaces the lost one), or a later version
    /// of the same lineage.
    #[must_use]
    pub fn supersedes(&self, held: &Self) -> bool {
        self.lineage != held.lineage || self.version > held.version
    }
}

/// The monitoring label (`Stats.labels`) under which the learner names its lineage and an
/// actor the lineage of the policy it holds, as [`lineage_label`] writes it.
pub const LINEAGE_LABEL: &str = "policy_lineage";

/// A lineage as the monitoring label shows it: 16 hex digits (`0000000000000000`: none held).
#[must_use]
pub fn lineage_label(lineage: u64) -> String {
    format!("{lineage:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    const fn id(lineage: u64, version: u64) -> PolicyId {
        PolicyId { lineage, version }
    }

    #[test]
    fn later_versions_and_other_lineages_supersede() {
        // Within a lineage, only a later version.
        assert!(id(7, 3).supersedes(&id(7, 2)));
        assert!(!id(7, 2).supersedes(&id(7, 2)));
        assert!(!id(7, 1).supersedes(&id(7, 2)));
        // A new lineage (a learner that lost its folder) from version 1, whatever is held.
        assert!(id(9, 1).supersedes(&id(7, 5000)));
        // Anything published supersedes holding nothing.
        assert!(id(7, 1).supersedes(&PolicyId::NONE));
        assert!(!PolicyId::NONE.supersedes(&PolicyId::NONE));
    }

    #[test]
    fn the_label_has_a_fixed_width() {
        assert_eq!(lineage_label(0), "0000000000000000");
        assert_eq!(lineage_label(u64::MAX), "ffffffffffffffff");
    }
}
