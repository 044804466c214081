//! Integration tests of `acrnav-replay-server`: gRPC insert → sample with values checked,
//! rejected batches (INVALID_ARGUMENT, counted, buffer unchanged), the rate limiter (pure and
//! in the server), checkpoints and restore, shared-memory ingest, health and reflection, the
//! configuration (unknown keys and out-of-range values refused, the key named), the real binary
//! under SIGTERM, fuzzing (proptest) of every RPC with arbitrary message bodies and of the
//! shared-memory ingest with arbitrary headers and rows, and the binary's memory under a flood
//! of inserts.
//!
//! The modules live in `tests/replay_server/`; `#[path]` points there because this file is the
//! crate root.

#[path = "replay_server/binary.rs"]
mod binary;
#[path = "replay_server/checkpoint.rs"]
mod checkpoint;
#[path = "replay_server/common.rs"]
mod common;
#[path = "replay_server/config.rs"]
mod config;
#[path = "replay_server/flood.rs"]
mod flood;
#[path = "replay_server/fuzz_grpc.rs"]
mod fuzz_grpc;
#[path = "replay_server/fuzz_shm_ingest.rs"]
mod fuzz_shm_ingest;
#[path = "replay_server/grpc.rs"]
mod grpc;
#[path = "replay_server/health.rs"]
mod health;
#[path = "replay_server/limiter.rs"]
mod limiter;
#[path = "replay_server/rate_limit.rs"]
mod rate_limit;
#[path = "replay_server/shm.rs"]
mod shm;
