//! Integration tests of the learner service: the whole distributed system as real processes.
mod learner_service {
    mod common;
    mod resume;
    mod system;
}
