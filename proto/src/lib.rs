//! `acrnav-proto`: the wire contract of the acrnav actor-learner service.
//!
//! Two transports carry the same data:
//! - **gRPC** (tonic/prost), generated from `proto/acrnav.proto`: the `Replay`, `Policy` and
//!   `Monitor` services and their messages, in [`v1`] (protobuf package `acrnav.v1`), for
//!   actors, learners and tools on any host.
//! - **Shared memory** (iceoryx2, same host, zero copy): [`shm`], a transitions service (actors
//!   publish batches of packed rows, the replay server subscribes) and a policy service (the
//!   learner publishes policy files, actors subscribe and keep the newest).
//!
//! Whatever arrives from either transport is checked by [`validate`] before it reaches a
//! [`ReplayBuffer`](acrnav_replay::ReplayBuffer): dimensions, sizes, column lengths, finite floats,
//! flags. A [`ValidationError`] names the field and what is wrong; servers answer it with
//! `INVALID_ARGUMENT` ([`validate::to_status`]).
//!
//! # Layout
//! - [`v1`]: generated messages, `*_client` and `*_server` modules (tonic), and
//!   [`FILE_DESCRIPTOR_SET`] for `tonic-reflection`.
//! - [`validate`]: [`validate::transitions_ref`] (a [`v1::TransitionBatch`] as a borrowed
//!   [`TransitionsRef`](acrnav_replay::TransitionsRef)), [`ValidationError`], [`validate::to_status`].
//! - [`convert`]: [`v1::SampledBatch`] ⇄ [`Batch`](acrnav_replay::Batch), and
//!   [`convert::TransitionBatchBuilder`] / [`v1::TransitionBatch::from_columns`] to build batches.
//! - [`lineage`]: [`PolicyId`] (a policy's lineage and version) and the one rule for which of
//!   two policies an actor should hold.
//! - [`shm`]: iceoryx2 service names, [`shm::ShmLimits`], the transition publisher/subscriber with
//!   [`shm::ShmScratch`] (validated unpacking), the policy publisher/subscriber, and
//!   [`shm::cleanup_stale`].
//!
//! # Example
//! ```
//! use acrnav_proto::{convert::TransitionBatchBuilder, validate};
//! let mut builder = TransitionBatchBuilder::new(3, 2);
//! builder.push(&[0.0, 1.0, 2.0], &[0.5, -0.5], -1.0, &[1.0, 2.0, 3.0], false, false).unwrap();
//! let batch = builder.finish("actor-0", 7, 1);
//! let t = validate::transitions_ref(&batch, 3, 2, 1024).unwrap();
//! assert_eq!(t.len(), 1);
//! assert!(validate::transitions_ref(&batch, 4, 2, 1024).is_err()); // wrong obs_dim
//! ```

pub mod convert;
pub mod lineage;
pub mod shm;
pub mod validate;

pub use lineage::PolicyId;
pub use validate::ValidationError;

/// Generated code of protobuf package `acrnav.v1`: messages, `replay_client`/`replay_server`,
/// `policy_client`/`policy_server`, `monitor_client`/`monitor_server`.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod v1 {
    tonic::include_proto!("acrnav.v1");

    impl PolicyWeights {
        /// Its lineage and version.
        #[must_use]
        pub fn id(&self) -> crate::PolicyId {
            crate::PolicyId {
                lineage: self.lineage,
                version: self.version,
            }
        }
    }
}

/// The encoded `FileDescriptorSet` of `acrnav.proto`, for
/// `tonic_reflection::server::Builder::register_encoded_file_descriptor_set`.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("acrnav_descriptor");

/// The protobuf package of every acrnav service.
pub const PACKAGE: &str = "acrnav.v1";

/// The largest gRPC message the acrnav servers and clients accept or send by default (64 MiB): a
/// `TransitionBatch` or `SampledBatch` of 100 000 transitions of 44-float observations is 36 MB.
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;
