//! Integration tests of `acrnav-replay-server`: gRPC insert → sample with values checked,
//! rejected batches (INVALID_ARGUMENT, counted, buffer unchanged), the rate limiter (pure and
//! in the server), checkpoints and restore, shared-memory ingest, health and reflection, the
//! configuration, and the real binary under SIGTERM.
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
