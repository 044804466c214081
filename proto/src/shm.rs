//! Same-host zero-copy transport over iceoryx2 (publish-subscribe in shared memory).
//!
//! Two services per run (`run` is any name shared by the processes of one training run):
//!
//! | service | name | payload | user header | publishers → subscribers |
//! |---|---|---|---|---|
//! | transitions | [`transitions_service_name`] = `acrnav/{run}/transitions` | `[f32]`: packed rows | [`ShmBatchHeader`] | actors → replay server |
//! | policy | [`policy_service_name`] = `acrnav/{run}/policy` | `[u8]`: a policy safetensors file | [`ShmPolicyHeader`] | learner → actors |
//!
//! A transitions payload is `count` rows of [`RowLayout::row_len`] `= 2·obs_dim + act_dim + 3`
//! floats each: `[obs (obs_dim), action (act_dim), reward, next_obs (obs_dim), terminated 0/1,
//! truncated 0/1]`. The publisher loans the rows in shared memory and the caller writes them in
//! place ([`ShmTransitionPublisher::publish`]); the subscriber reads them in place
//! ([`ShmTransitionSubscriber::receive`]) and [`ShmScratch::unpack`] validates them into
//! reusable columns, a [`TransitionsRef`] for the replay buffer.
//!
//! Both services drop the oldest unread sample when a subscriber's buffer is full ("safe
//! overflow"): a slow replay server never blocks an actor; it sees the loss as a gap in the
//! per-publisher [`ShmBatchHeader::seq`]. The policy service keeps a history of one sample, so a
//! subscriber that connects late still gets the newest policy: the publisher delivers it on its
//! next [`publish`](ShmPolicyPublisher::publish) or
//! [`update_connections`](ShmPolicyPublisher::update_connections) (call it now and then).
//!
//! Whoever opens a service first creates it with its [`ShmLimits`]; later processes open it as it
//! is (so give every process of a run the same limits, e.g. the same `--max-actors`). Each port
//! wrapper owns its own iceoryx2 node named `acrnav/{run}/{role}`, created with signal handling
//! disabled (the processes handle SIGINT/SIGTERM themselves); dropping the wrapper removes the node
//! and its resources. Resources of crashed processes are removed by iceoryx2 when a node is created
//! or a service opened, and explicitly by [`cleanup_stale`].

use std::fmt::Debug;
use std::time::Duration;

pub use iceoryx2;
use iceoryx2::node::NodeView;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    Builder, PublishSubscribeCreateError, PublishSubscribeOpenError,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use acrnav_replay::{TransitionColumns, TransitionView, TransitionsRef};

use crate::validate::{self, ValidationError};

/// The iceoryx2 service flavour of every acrnav port: inter-process, thread-safe (the wrappers
/// are `Send + Sync`).
pub type ShmService = ipc_threadsafe::Service;

/// The transitions service of a run: `acrnav/{run}/transitions`.
pub fn transitions_service_name(run: &str) -> String {
    format!("acrnav/{run}/transitions")
}

/// The policy service of a run: `acrnav/{run}/policy`.
pub fn policy_service_name(run: &str) -> String {
    format!("acrnav/{run}/policy")
}

/// The user header of a transitions sample: who sent it, what it holds, and the outcomes of the
/// episodes that ended within it.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("acrnav::ShmBatchHeader")]
pub struct ShmBatchHeader {
    /// Floats per observation.
    pub obs_dim: u32,
    /// Floats per action.
    pub act_dim: u32,
    /// Rows in the payload.
    pub count: u32,
    /// The publishing actor.
    pub actor_index: u32,
    /// The policy version that acted.
    pub policy_version: u64,
    /// The publisher's batch number, from 0, one more per batch (gaps mean dropped batches).
    pub seq: u64,
    /// Episodes ended within the batch by reaching the goal.
    pub episodes_success: u32,
    /// Episodes ended within the batch by a collision.
    pub episodes_collision: u32,
    /// Episodes ended within the batch by the time limit.
    pub episodes_timeout: u32,
    /// Of the ended episodes, those flagged as spinning in place.
    pub episodes_spinning: u32,
    /// Sum of the returns of the ended episodes.
    pub episode_return_sum: f64,
}

impl ShmBatchHeader {
    /// Episodes that ended within the batch (success + collision + timeout).
    pub fn episodes(&self) -> u64 {
        u64::from(self.episodes_success)
            + u64::from(self.episodes_collision)
            + u64::from(self.episodes_timeout)
    }
}

/// What a transitions batch says besides its rows (the publisher fills in dimensions, count,
/// actor index and sequence number).
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct BatchInfo {
    /// The policy version that acted.
    pub policy_version: u64,
    /// Episodes ended by reaching the goal.
    pub episodes_success: u32,
    /// Episodes ended by a collision.
    pub episodes_collision: u32,
    /// Episodes ended by the time limit.
    pub episodes_timeout: u32,
    /// Ended episodes flagged as spinning.
    pub episodes_spinning: u32,
    /// Sum of the returns of the ended episodes.
    pub episode_return_sum: f64,
}

/// The user header of a policy sample.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("acrnav::ShmPolicyHeader")]
pub struct ShmPolicyHeader {
    /// Policy version (increasing within its lineage).
    pub version: u64,
    /// Learner updates done when it was published.
    pub learner_step: u64,
    /// The lineage of the version ([`PolicyId`](crate::PolicyId)).
    pub lineage: u64,
    /// Floats per observation the policy expects.
    pub obs_dim: u32,
    /// Floats per action it produces.
    pub act_dim: u32,
}

impl ShmPolicyHeader {
    /// Its lineage and version.
    #[must_use]
    pub fn id(&self) -> crate::PolicyId {
        crate::PolicyId {
            lineage: self.lineage,
            version: self.version,
        }
    }
}

/// The layout of one packed transition row:
/// `[obs (obs_dim), action (act_dim), reward, next_obs (obs_dim), terminated, truncated]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowLayout {
    /// Floats per observation.
    pub obs_dim: usize,
    /// Floats per action.
    pub act_dim: usize,
}

impl RowLayout {
    /// Floats per row, `2·obs_dim + act_dim + 3` (93 for 44 and 2).
    pub fn row_len(&self) -> usize {
        2 * self.obs_dim + self.act_dim + 3
    }

    /// Offset of the action in a row.
    pub fn action_at(&self) -> usize {
        self.obs_dim
    }

    /// Offset of the reward.
    pub fn reward_at(&self) -> usize {
        self.obs_dim + self.act_dim
    }

    /// Offset of the next observation.
    pub fn next_obs_at(&self) -> usize {
        self.obs_dim + self.act_dim + 1
    }

    /// Offset of the `terminated` flag (`truncated` follows it).
    pub fn terminated_at(&self) -> usize {
        2 * self.obs_dim + self.act_dim + 1
    }

    /// Writes one transition into `row`.
    ///
    /// # Panics
    /// If `row` is not [`row_len`](Self::row_len) floats or a slice does not have the layout's
    /// dimension.
    #[allow(clippy::too_many_arguments)]
    pub fn write_row(
        &self,
        row: &mut [f32],
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) {
        assert_eq!(row.len(), self.row_len(), "row length");
        let (od, ad) = (self.obs_dim, self.act_dim);
        row[..od].copy_from_slice(obs);
        row[od..od + ad].copy_from_slice(action);
        row[od + ad] = reward;
        row[od + ad + 1..2 * od + ad + 1].copy_from_slice(next_obs);
        row[2 * od + ad + 1] = f32::from(u8::from(terminated));
        row[2 * od + ad + 2] = f32::from(u8::from(truncated));
    }

    /// Packs the transitions of `t` row after row into `rows` (`t.len() × row_len` floats).
    ///
    /// # Panics
    /// If the lengths disagree (validate `t` first).
    pub fn pack(&self, t: &TransitionsRef<'_>, rows: &mut [f32]) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        for (i, row) in rows.chunks_exact_mut(self.row_len()).enumerate() {
            self.write_row(
                row,
                &t.obs[i * od..(i + 1) * od],
                &t.actions[i * ad..(i + 1) * ad],
                t.rewards[i],
                &t.next_obs[i * od..(i + 1) * od],
                t.terminated[i],
                t.truncated[i],
            );
        }
    }
}

/// Sizes of the shared-memory services. iceoryx2's defaults (2 publishers, 8 subscribers, 20
/// nodes per service) are too few for a fleet of actors.
///
/// The creator of a service fixes its limits; see the [module docs](self).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShmLimits {
    /// Actor processes of the run: publishers of transitions, subscribers of the policy.
    pub max_actors: usize,
    /// Extra ports beyond the actors and the one server/learner on each service (tools,
    /// monitors, a restarted process whose predecessor is not cleaned up yet).
    pub spare_ports: usize,
    /// Batches a transitions subscriber buffers per publisher before the oldest is dropped.
    pub transitions_buffer: usize,
    /// Initial largest policy file in bytes; larger ones make the publisher grow its segment.
    pub policy_max_bytes: usize,
}

impl Default for ShmLimits {
    fn default() -> Self {
        Self {
            max_actors: 32,
            spare_ports: 2,
            transitions_buffer: 16,
            policy_max_bytes: 1 << 20,
        }
    }
}

impl ShmLimits {
    /// The defaults, sized for `max_actors` actors.
    pub fn for_actors(max_actors: usize) -> Self {
        Self {
            max_actors,
            ..Self::default()
        }
    }

    /// Checks every field is non-zero (`spare_ports` may be 0) and the sums fit.
    pub fn validate(&self) -> Result<(), ShmError> {
        for (field, value) in [
            ("max_actors", self.max_actors),
            ("transitions_buffer", self.transitions_buffer),
            ("policy_max_bytes", self.policy_max_bytes),
        ] {
            if value == 0 {
                return Err(ShmError::Limits {
                    field,
                    reason: "must be greater than zero".into(),
                });
            }
        }
        if self
            .max_actors
            .checked_add(self.spare_ports)
            .is_none_or(|n| n > 1 << 16)
        {
            return Err(ShmError::Limits {
                field: "max_actors",
                reason: "max_actors + spare_ports must be at most 65536".into(),
            });
        }
        Ok(())
    }

    /// Ports on the actor side of a service: `max_actors + spare_ports`.
    pub fn actor_ports(&self) -> usize {
        self.max_actors + self.spare_ports
    }

    /// Ports on the other side: `1 + spare_ports`.
    pub fn single_ports(&self) -> usize {
        1 + self.spare_ports
    }

    /// Nodes that may open a service at once: `max_actors + 2·spare_ports + 1`.
    pub fn max_nodes(&self) -> usize {
        self.max_actors + 2 * self.spare_ports + 1
    }
}

/// Failures of the shared-memory transport.
#[derive(Debug, thiserror::Error)]
pub enum ShmError {
    /// A run, node or service name iceoryx2 does not accept.
    #[error("invalid iceoryx2 {what} name `{name}`: {reason}")]
    Name {
        /// `node` or `service`.
        what: &'static str,
        /// The name.
        name: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// The node could not be created.
    #[error("creating the iceoryx2 node `{node}` failed: {reason}")]
    Node {
        /// The node's name.
        node: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// The service could not be opened or created.
    #[error("opening or creating the iceoryx2 service `{service}` failed: {reason}")]
    Service {
        /// The service's name.
        service: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// A publisher or subscriber could not be created.
    #[error("creating a {port} on iceoryx2 service `{service}` failed: {reason}")]
    Port {
        /// `publisher` or `subscriber`.
        port: &'static str,
        /// The service's name.
        service: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// Loaning, sending, receiving or updating connections failed.
    #[error("{op} on iceoryx2 service `{service}` failed: {reason}")]
    Transfer {
        /// `loan`, `send`, `receive` or `update connections`.
        op: &'static str,
        /// The service's name.
        service: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// Listing the nodes of the system failed.
    #[error("listing iceoryx2 nodes failed: {reason}")]
    List {
        /// iceoryx2's error.
        reason: String,
    },
    /// A limit of [`ShmLimits`] is unusable.
    #[error("invalid shared-memory limit `{field}`: {reason}")]
    Limits {
        /// The field of [`ShmLimits`].
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A batch to publish is malformed.
    #[error("invalid batch to publish: {0}")]
    Invalid(#[from] ValidationError),
    /// A policy file of no bytes.
    #[error("refusing to publish an empty policy file")]
    EmptyPolicy,
}

fn node_name(name: &str) -> Result<NodeName, ShmError> {
    NodeName::new(name).map_err(|e| ShmError::Name {
        what: "node",
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

fn service_name(name: &str) -> Result<ServiceName, ShmError> {
    ServiceName::new(name).map_err(|e| ShmError::Name {
        what: "service",
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })
}

/// A node named `name`, without iceoryx2's signal handlers.
fn create_node(name: &str) -> Result<Node<ShmService>, ShmError> {
    NodeBuilder::new()
        .name(&node_name(name)?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ShmService>()
        .map_err(|e| ShmError::Node {
            node: name.to_owned(),
            reason: format!("{e:?}"),
        })
}

/// Opens the service as it is, or creates it with `configure`'s settings when it does not exist.
/// Races between creators are retried.
fn open_or_create<T, H>(
    node: &Node<ShmService>,
    name: &str,
    configure: impl Fn(Builder<[T], H, ShmService>) -> Builder<[T], H, ShmService>,
) -> Result<PubSubFactory<ShmService, [T], H>, ShmError>
where
    T: Debug + ZeroCopySend + IceoryxSend,
    H: Debug + ZeroCopySend,
{
    let svc = service_name(name)?;
    let fail = |reason: String| ShmError::Service {
        service: name.to_owned(),
        reason,
    };
    let builder = || {
        node.service_builder(&svc)
            .publish_subscribe::<[T]>()
            .user_header::<H>()
    };
    let mut last = String::new();
    for _ in 0..50 {
        match builder().open() {
            Ok(factory) => return Ok(factory),
            Err(PublishSubscribeOpenError::DoesNotExist) => {}
            Err(
                e @ (PublishSubscribeOpenError::IsMarkedForDestruction
                | PublishSubscribeOpenError::HangsInCreation
                | PublishSubscribeOpenError::InternalFailure),
            ) => {
                last = format!("{e:?}");
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
            Err(e) => return Err(fail(format!("{e:?}"))),
        }
        match configure(builder()).create() {
            Ok(factory) => return Ok(factory),
            Err(
                e @ (PublishSubscribeCreateError::AlreadyExists
                | PublishSubscribeCreateError::IsBeingCreatedByAnotherInstance),
            ) => {
                last = format!("{e:?}");
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => return Err(fail(format!("{e:?}"))),
        }
    }
    Err(fail(format!("gave up after 50 attempts, last: {last}")))
}

fn transitions_factory(
    node: &Node<ShmService>,
    name: &str,
    limits: &ShmLimits,
) -> Result<PubSubFactory<ShmService, [f32], ShmBatchHeader>, ShmError> {
    limits.validate()?;
    open_or_create::<f32, ShmBatchHeader>(node, name, |b| {
        b.max_publishers(limits.actor_ports())
            .max_subscribers(limits.single_ports())
            .max_nodes(limits.max_nodes())
            .subscriber_max_buffer_size(limits.transitions_buffer)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(true)
    })
}

fn policy_factory(
    node: &Node<ShmService>,
    name: &str,
    limits: &ShmLimits,
) -> Result<PubSubFactory<ShmService, [u8], ShmPolicyHeader>, ShmError> {
    limits.validate()?;
    open_or_create::<u8, ShmPolicyHeader>(node, name, |b| {
        b.max_publishers(limits.single_ports())
            .max_subscribers(limits.actor_ports())
            .max_nodes(limits.max_nodes())
            .subscriber_max_buffer_size(POLICY_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .history_size(1)
            .enable_safe_overflow(true)
    })
}

/// Policy samples a subscriber buffers (it keeps only the newest anyway).
const POLICY_BUFFER: usize = 2;

/// An actor's publisher of transition batches on `acrnav/{run}/transitions`.
pub struct ShmTransitionPublisher {
    // Field order is drop order: port, then service, then node.
    publisher: Publisher<ShmService, [f32], ShmBatchHeader>,
    _service: PubSubFactory<ShmService, [f32], ShmBatchHeader>,
    _node: Node<ShmService>,
    service: String,
    layout: RowLayout,
    max_batch: usize,
    actor_index: u32,
    next_seq: u64,
}

impl Debug for ShmTransitionPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShmTransitionPublisher")
            .field("service", &self.service)
            .field("layout", &self.layout)
            .field("max_batch", &self.max_batch)
            .field("actor_index", &self.actor_index)
            .field("next_seq", &self.next_seq)
            .finish_non_exhaustive()
    }
}

impl ShmTransitionPublisher {
    /// A publisher for actor `actor_index` of `run` (node `acrnav/{run}/actor-{actor_index}`),
    /// sending batches of at most `max_batch` transitions of the given dimensions. Opens the
    /// service, or creates it with `limits`.
    pub fn new(
        run: &str,
        actor_index: u32,
        max_batch: usize,
        obs_dim: usize,
        act_dim: usize,
        limits: &ShmLimits,
    ) -> Result<Self, ShmError> {
        for (field, value) in [
            ("max_batch", max_batch),
            ("obs_dim", obs_dim),
            ("act_dim", act_dim),
        ] {
            if value == 0 {
                return Err(ShmError::Invalid(ValidationError::Empty { field }));
            }
        }
        let layout = RowLayout { obs_dim, act_dim };
        let service = transitions_service_name(run);
        let node = create_node(&format!("acrnav/{run}/actor-{actor_index}"))?;
        let factory = transitions_factory(&node, &service, limits)?;
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(max_batch * layout.row_len())
            .allocation_strategy(AllocationStrategy::Static)
            .create()
            .map_err(|e| ShmError::Port {
                port: "publisher",
                service: service.clone(),
                reason: format!("{e:?}"),
            })?;
        Ok(Self {
            publisher,
            _service: factory,
            _node: node,
            service,
            layout,
            max_batch,
            actor_index,
            next_seq: 0,
        })
    }

    /// The row layout of the payload.
    pub fn layout(&self) -> RowLayout {
        self.layout
    }

    /// The largest batch [`publish`](Self::publish) accepts.
    pub fn max_batch(&self) -> usize {
        self.max_batch
    }

    /// The sequence number the next batch will carry.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Loans `count × row_len` floats of shared memory (zeroed), lets `fill` write the rows in
    /// place (see [`RowLayout::write_row`]), stamps the header and sends; returns the batch's
    /// sequence number. Nothing is copied beyond what `fill` writes.
    ///
    /// Errors: `count` 0 or above `max_batch` ([`ShmError::Invalid`]), or iceoryx2's loan/send.
    pub fn publish(
        &mut self,
        count: usize,
        info: &BatchInfo,
        fill: impl FnOnce(&mut [f32]),
    ) -> Result<u64, ShmError> {
        let n = validate::count(count as u64, self.max_batch)?;
        let mut sample = self
            .publisher
            .loan_slice(n * self.layout.row_len())
            .map_err(|e| self.transfer("loan", &e))?;
        let seq = self.next_seq;
        *sample.user_header_mut() = ShmBatchHeader {
            obs_dim: self.layout.obs_dim as u32,
            act_dim: self.layout.act_dim as u32,
            count: n as u32,
            actor_index: self.actor_index,
            policy_version: info.policy_version,
            seq,
            episodes_success: info.episodes_success,
            episodes_collision: info.episodes_collision,
            episodes_timeout: info.episodes_timeout,
            episodes_spinning: info.episodes_spinning,
            episode_return_sum: info.episode_return_sum,
        };
        fill(sample.payload_mut());
        sample.send().map_err(|e| self.transfer("send", &e))?;
        self.next_seq += 1;
        Ok(seq)
    }

    /// Validates `t` (lengths, size, finite floats) and publishes it packed into rows.
    pub fn publish_transitions(
        &mut self,
        t: &TransitionsRef<'_>,
        info: &BatchInfo,
    ) -> Result<u64, ShmError> {
        let (od, ad) = (self.layout.obs_dim, self.layout.act_dim);
        let n = validate::count(t.len() as u64, self.max_batch)?;
        validate::length("obs", t.obs.len(), n, od)?;
        validate::length("actions", t.actions.len(), n, ad)?;
        validate::length("next_obs", t.next_obs.len(), n, od)?;
        validate::length("terminated", t.terminated.len(), n, 1)?;
        validate::length("truncated", t.truncated.len(), n, 1)?;
        validate::finite("obs", t.obs, od)?;
        validate::finite("actions", t.actions, ad)?;
        validate::finite("rewards", t.rewards, 1)?;
        validate::finite("next_obs", t.next_obs, od)?;
        let layout = self.layout;
        self.publish(n, info, |rows| layout.pack(t, rows))
    }

    /// Sends a raw payload with a caller-made header, unchecked. For tests of receivers'
    /// validation only: real publishers use [`publish`](Self::publish).
    #[doc(hidden)]
    pub fn publish_raw(&mut self, header: ShmBatchHeader, payload: &[f32]) -> Result<(), ShmError> {
        let mut sample = self
            .publisher
            .loan_slice(payload.len())
            .map_err(|e| self.transfer("loan", &e))?;
        *sample.user_header_mut() = header;
        sample.payload_mut().copy_from_slice(payload);
        sample.send().map_err(|e| self.transfer("send", &e))?;
        Ok(())
    }

    fn transfer(&self, op: &'static str, e: &dyn Debug) -> ShmError {
        ShmError::Transfer {
            op,
            service: self.service.clone(),
            reason: format!("{e:?}"),
        }
    }
}

/// The replay server's subscriber of `acrnav/{run}/transitions`.
pub struct ShmTransitionSubscriber {
    subscriber: Subscriber<ShmService, [f32], ShmBatchHeader>,
    _service: PubSubFactory<ShmService, [f32], ShmBatchHeader>,
    _node: Node<ShmService>,
    service: String,
}

impl Debug for ShmTransitionSubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShmTransitionSubscriber")
            .field("service", &self.service)
            .finish_non_exhaustive()
    }
}

impl ShmTransitionSubscriber {
    /// A subscriber on node `acrnav/{run}/{role}` (e.g. `replay-server`); opens the service, or
    /// creates it with `limits`.
    pub fn new(run: &str, role: &str, limits: &ShmLimits) -> Result<Self, ShmError> {
        let service = transitions_service_name(run);
        let node = create_node(&format!("acrnav/{run}/{role}"))?;
        let factory = transitions_factory(&node, &service, limits)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(limits.transitions_buffer)
            .create()
            .map_err(|e| ShmError::Port {
                port: "subscriber",
                service: service.clone(),
                reason: format!("{e:?}"),
            })?;
        Ok(Self {
            subscriber,
            _service: factory,
            _node: node,
            service,
        })
    }

    /// Takes the oldest waiting batch, if any, and calls `f` with its header and its rows (still
    /// in shared memory, unvalidated: pass them to [`ShmScratch::unpack`]); returns what `f`
    /// returned.
    pub fn receive<R>(
        &self,
        f: impl FnOnce(&ShmBatchHeader, &[f32]) -> R,
    ) -> Result<Option<R>, ShmError> {
        let sample = self.subscriber.receive().map_err(|e| ShmError::Transfer {
            op: "receive",
            service: self.service.clone(),
            reason: format!("{e:?}"),
        })?;
        Ok(sample.map(|s| f(s.user_header(), s.payload())))
    }
}

/// Reusable columns that received rows are validated and unpacked into (no allocation once they
/// have grown to the largest batch).
#[derive(Debug, Clone)]
pub struct ShmScratch {
    layout: RowLayout,
    max_count: usize,
    columns: TransitionColumns,
}

impl ShmScratch {
    /// Columns for batches of at most `max_count` transitions, reserved up front.
    pub fn new(obs_dim: usize, act_dim: usize, max_count: usize) -> Self {
        Self {
            layout: RowLayout { obs_dim, act_dim },
            max_count,
            columns: TransitionColumns::with_capacity(max_count, obs_dim, act_dim),
        }
    }

    /// The largest batch accepted.
    pub fn max_count(&self) -> usize {
        self.max_count
    }

    /// Validates a received batch and unpacks its rows into the columns.
    ///
    /// Checks, in order: `obs_dim`, `act_dim`, `count > 0`, `count <= max_count`, the payload
    /// length (`count × row_len`, field `payload`), then row by row: finite `obs`, `actions`,
    /// `rewards`, `next_obs`, and flags `terminated`, `truncated` of exactly 0.0 or 1.0. Never
    /// panics on garbage.
    pub fn unpack(
        &mut self,
        header: &ShmBatchHeader,
        rows: &[f32],
    ) -> Result<TransitionsRef<'_>, ValidationError> {
        let l = self.layout;
        let (od, ad) = (l.obs_dim, l.act_dim);
        validate::dims(u64::from(header.obs_dim), u64::from(header.act_dim), od, ad)?;
        let n = validate::count(u64::from(header.count), self.max_count)?;
        validate::length("payload", rows.len(), n, l.row_len())?;
        self.columns.clear();
        for (r, row) in rows.chunks_exact(l.row_len()).enumerate() {
            let fields: [(&'static str, &[f32], usize); 4] = [
                ("obs", &row[..od], od),
                ("actions", &row[od..od + ad], ad),
                ("rewards", &row[od + ad..od + ad + 1], 1),
                ("next_obs", &row[l.next_obs_at()..l.terminated_at()], od),
            ];
            for (field, values, width) in fields {
                if let Some(j) = values.iter().position(|x| !x.is_finite()) {
                    return Err(ValidationError::NonFinite {
                        field,
                        index: r * width + j,
                        row: r,
                        value: values[j],
                    });
                }
            }
            let flag = |field: &'static str, value: f32| match value {
                0.0 => Ok(false),
                1.0 => Ok(true),
                _ => Err(ValidationError::Flag {
                    field,
                    row: r,
                    value,
                }),
            };
            let terminated = flag("terminated", row[l.terminated_at()])?;
            let truncated = flag("truncated", row[l.terminated_at() + 1])?;
            self.columns.push(TransitionView {
                obs: &row[..od],
                action: &row[od..od + ad],
                reward: row[od + ad],
                next_obs: &row[l.next_obs_at()..l.terminated_at()],
                terminated,
                truncated,
            });
        }
        Ok(self.columns.view())
    }
}

/// The learner's publisher of policy files on `acrnav/{run}/policy`.
pub struct ShmPolicyPublisher {
    publisher: Publisher<ShmService, [u8], ShmPolicyHeader>,
    _service: PubSubFactory<ShmService, [u8], ShmPolicyHeader>,
    _node: Node<ShmService>,
    service: String,
}

impl Debug for ShmPolicyPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShmPolicyPublisher")
            .field("service", &self.service)
            .finish_non_exhaustive()
    }
}

impl ShmPolicyPublisher {
    /// A publisher on node `acrnav/{run}/{role}` (e.g. `learner`); opens the service, or creates
    /// it with `limits`. Files up to `limits.policy_max_bytes` fit the initial segment; larger
    /// ones grow it (power of two).
    pub fn new(run: &str, role: &str, limits: &ShmLimits) -> Result<Self, ShmError> {
        let service = policy_service_name(run);
        let node = create_node(&format!("acrnav/{run}/{role}"))?;
        let factory = policy_factory(&node, &service, limits)?;
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(limits.policy_max_bytes)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| ShmError::Port {
                port: "publisher",
                service: service.clone(),
                reason: format!("{e:?}"),
            })?;
        Ok(Self {
            publisher,
            _service: factory,
            _node: node,
            service,
        })
    }

    /// Publishes a policy file (copied once into shared memory) with its header.
    pub fn publish(&self, header: ShmPolicyHeader, bytes: &[u8]) -> Result<(), ShmError> {
        if bytes.is_empty() {
            return Err(ShmError::EmptyPolicy);
        }
        let mut sample = self
            .publisher
            .loan_slice(bytes.len())
            .map_err(|e| self.transfer("loan", &e))?;
        *sample.user_header_mut() = header;
        sample.payload_mut().copy_from_slice(bytes);
        sample.send().map_err(|e| self.transfer("send", &e))?;
        Ok(())
    }

    /// Connects subscribers that appeared since the last call and hands them the newest policy
    /// (the history). Cheap; call it periodically.
    pub fn update_connections(&self) -> Result<(), ShmError> {
        self.publisher
            .update_connections()
            .map_err(|e| self.transfer("update connections", &e))
    }

    fn transfer(&self, op: &'static str, e: &dyn Debug) -> ShmError {
        ShmError::Transfer {
            op,
            service: self.service.clone(),
            reason: format!("{e:?}"),
        }
    }
}

/// An actor's subscriber of `acrnav/{run}/policy`.
pub struct ShmPolicySubscriber {
    subscriber: Subscriber<ShmService, [u8], ShmPolicyHeader>,
    _service: PubSubFactory<ShmService, [u8], ShmPolicyHeader>,
    _node: Node<ShmService>,
    service: String,
}

impl Debug for ShmPolicySubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShmPolicySubscriber")
            .field("service", &self.service)
            .finish_non_exhaustive()
    }
}

impl ShmPolicySubscriber {
    /// A subscriber on node `acrnav/{run}/{role}` (e.g. `actor-3-policy`) that asks for the
    /// newest published policy on connection; opens the service, or creates it with `limits`.
    pub fn new(run: &str, role: &str, limits: &ShmLimits) -> Result<Self, ShmError> {
        let service = policy_service_name(run);
        let node = create_node(&format!("acrnav/{run}/{role}"))?;
        let factory = policy_factory(&node, &service, limits)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(POLICY_BUFFER)
            .history_request(1)
            .create()
            .map_err(|e| ShmError::Port {
                port: "subscriber",
                service: service.clone(),
                reason: format!("{e:?}"),
            })?;
        Ok(Self {
            subscriber,
            _service: factory,
            _node: node,
            service,
        })
    }

    /// Drains the waiting policies and returns the newest, copied out: each one received
    /// replaces the one kept if it [supersedes](crate::PolicyId::supersedes) it or equals it
    /// (the latest received among equals); `None` when nothing new arrived.
    pub fn latest(&self) -> Result<Option<(ShmPolicyHeader, Vec<u8>)>, ShmError> {
        let mut best = None;
        loop {
            let sample = self.subscriber.receive().map_err(|e| ShmError::Transfer {
                op: "receive",
                service: self.service.clone(),
                reason: format!("{e:?}"),
            })?;
            let Some(sample) = sample else { break };
            let header = *sample.user_header();
            if best
                .as_ref()
                .is_none_or(|(h, _): &(ShmPolicyHeader, Vec<u8>)| {
                    header.id() == h.id() || header.id().supersedes(&h.id())
                })
            {
                best = Some((header, sample.payload().to_vec()));
            }
        }
        Ok(best)
    }
}

/// What [`cleanup_stale`] did.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes of the run whose resources were removed.
    pub removed: usize,
    /// Dead nodes of the run whose removal failed (permissions, or another process is on it).
    pub failed: usize,
}

/// Removes the resources of the dead iceoryx2 nodes of `run` (nodes named `acrnav/{run}/...`
/// whose process is gone, e.g. after a crash or `kill -9`), so a restarted process finds free
/// ports and no stale samples. Live nodes and other runs' nodes are left alone.
pub fn cleanup_stale(run: &str) -> Result<CleanupReport, ShmError> {
    let prefix = format!("acrnav/{run}/");
    let mut report = CleanupReport::default();
    Node::<ShmService>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            let ours = view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str().starts_with(&prefix));
            if ours {
                match view.try_remove_stale_resources() {
                    Ok(()) => report.removed += 1,
                    Err(_) => report.failed += 1,
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ShmError::List {
        reason: format!("{e:?}"),
    })?;
    Ok(report)
}

/// The names of the live nodes of `run`, sorted (for monitoring and tests).
pub fn live_nodes(run: &str) -> Result<Vec<String>, ShmError> {
    let prefix = format!("acrnav/{run}/");
    let mut names = Vec::new();
    Node::<ShmService>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = state
            && let Some(d) = view.details()
            && d.name().as_str().starts_with(&prefix)
        {
            names.push(d.name().as_str().to_owned());
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ShmError::List {
        reason: format!("{e:?}"),
    })?;
    names.sort();
    Ok(names)
}
