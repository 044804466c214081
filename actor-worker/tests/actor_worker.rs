//! Integration tests of the actor-worker binary: bad input is refused with a clear error.
mod actor_worker {
    mod cli;
}
