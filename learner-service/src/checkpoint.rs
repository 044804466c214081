//! The learner's checkpoint: `<out>/learner/` (agent weights and optimiser moments,
//! `learner.json`), written as one set and found again at start.

use acrnav_learner::Agent;
use acrnav_learner::fsio;
use tracing::warn;

use crate::error::LearnerServiceError;
use crate::state::LearnerState;

/// The file that completes a learner checkpoint set (written last).
pub(crate) const LEARNER_STATE: &str = "learner.json";

/// `<out>/learner/`, a set marked complete by [`LEARNER_STATE`].
pub(crate) fn checkpoint_dir(out: &std::path::Path) -> fsio::CheckpointDir {
    fsio::CheckpointDir::new(out.join("learner"), LEARNER_STATE)
}

/// The newest complete checkpoint (`<out>/learner/`, else `<out>/learner.old/` after a crash
/// inside the swap); `None` when there is none. A checkpoint that exists but cannot be read is
/// an error naming the file: the learner does not start over from scratch on top of it.
pub(crate) fn load_checkpoint(
    out: &std::path::Path,
) -> Result<Option<(Agent, LearnerState)>, LearnerServiceError> {
    let ck = checkpoint_dir(out);
    let Some(dir) = ck.newest()? else {
        return Ok(None);
    };
    if dir != ck.path() {
        warn!(dir = %dir.display(), "using the previous checkpoint (the newest was not complete)");
    }
    let agent = Agent::load(&dir).map_err(|source| LearnerServiceError::Learner {
        what: format!("loading the learner checkpoint {}", dir.display()),
        source,
    })?;
    let path = dir.join(LEARNER_STATE);
    let text = std::fs::read_to_string(&path).map_err(|source| LearnerServiceError::Io {
        what: "reading",
        path: path.clone(),
        source,
    })?;
    let state: LearnerState =
        serde_json::from_str(&text).map_err(|source| LearnerServiceError::Json { path, source })?;
    Ok(Some((agent, state)))
}
