//! `acrnav-actor-worker`: one actor process of the distributed run. It steps `M` environments of
//! the training scenario with the current policy (tch, CPU) plus exploration noise, sends the
//! transitions to the replay-server, and swaps in every new policy version the learner publishes
//! (and every policy of a new lineage, from a learner that lost its run folder:
//! `acrnav_proto::PolicyId::supersedes`).
//!
//! Transports: iceoryx2 shared memory (same host, zero copy: rows are written straight into the
//! loaned segment) or gRPC (a bidirectional `Replay.Insert` stream with per-batch
//! acknowledgements); policies arrive over iceoryx2 or a `Policy.Watch` stream. `auto` picks
//! shared memory when the replay-server's address is on this host.
//!
//! Pacing: the actor enforces `train.updates_per_step` with the learner's update count (carried
//! by every policy version) as the clock: it may run `warmup/actors` random steps, then
//! `learner_step / (updates_per_step · actors)` steps plus `max_ahead_steps`. A stalled learner
//! therefore pauses collection instead of filling the buffer with stale experience, and the run
//! trains at the same update-to-data ratio as the in-process `acrnav train`. A policy of a new
//! lineage restarts the clock: the steps taken for the lost learner no longer count.
//!
//! Faults: every connection is retried with exponential backoff; a batch that could not be sent
//! is counted (`dropped_transitions_total`) and dropped, never retried into a duplicate.
//!
//! # Layout
//! - [`args`]: [`WorkerArgs`] (the flags) and [`WorkerConfig`] (what [`run`] takes).
//! - [`worker`]: [`run`], on a listener and [`acrnav_ops::Ops`] the caller bound (`main.rs`
//!   binds them through `acrnav_ops::process::serve`; tests bind port 0 and call it in-process). Server setup is `acrnav_ops::serve`.
//! - [`collector`]: environments, exploration, the pending batch (no transport).
//! - [`error`]: [`ActorError`], what `run` and `to_config` return.
//! - `collect`: the collection thread: policy swaps, pacing, the sink.
//! - `grpc`: the insert stream, the policy watch, the reports.
//! - [`stats`]: [`WorkerStats`] and the `Monitor` service.

pub mod args;
mod collect;
pub mod collector;
pub mod error;
mod grpc;
pub mod stats;
pub mod worker;

pub use args::{WorkerArgs, WorkerConfig};
pub use error::ActorError;
pub use stats::WorkerStats;
pub use worker::run;
