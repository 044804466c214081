//! Integration tests of the learner service: the whole distributed system as real processes,
//! and in one process through the services' library `run`s (`in_process`).
mod learner_service {
    mod common;
    mod faults;
    mod in_process;
    mod resume;
    mod security;
    mod supervise;
    mod system;
    mod two_hosts;
}
