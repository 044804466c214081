//! Integration tests of the learner service: the whole distributed system as real processes.
mod learner_service {
    mod common;
    mod faults;
    mod resume;
    mod security;
    mod supervise;
    mod system;
    mod two_hosts;
}
