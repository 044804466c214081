//! Integration tests of the actor-worker: bad input is refused with a clear error; the collector
//! and the in-process trainer share one rollout path; `run` drives an actor in-process.
mod actor_worker {
    mod cli;
    mod in_process;
    mod rollout;
}
