//! Integration tests of the actor-worker: bad input is refused with a clear error; the collector
//! and the in-process trainer share one rollout path.
mod actor_worker {
    mod cli;
    mod rollout;
}
