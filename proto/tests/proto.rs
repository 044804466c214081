//! Integration tests of `acrnav-proto`: validation of transition batches (every rejection names
//! its field), conversions and the batch builder, the generated gRPC types, and the iceoryx2
//! shared-memory transport (publish → receive with values checked, garbage rejected, late policy
//! subscribers, stale-node cleanup), and fuzzing (proptest) of the decoding and validation of
//! every gRPC message and of the shared-memory rows, with a counting allocator that bounds what
//! decoding may allocate.
//!
//! The modules live in `tests/proto/`; `#[path]` points there because this file is the crate root.

#[path = "proto/alloc.rs"]
mod alloc;
#[path = "proto/common.rs"]
mod common;
#[path = "proto/convert.rs"]
mod convert;
#[path = "proto/fuzz_shm.rs"]
mod fuzz_shm;
#[path = "proto/fuzz_wire.rs"]
mod fuzz_wire;
#[path = "proto/shm.rs"]
mod shm;
#[path = "proto/validation.rs"]
mod validation;
