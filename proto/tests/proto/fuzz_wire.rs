//! Fuzzing of the gRPC messages: arbitrary bytes through `prost` decoding of every message of
//! `acrnav.proto`, then through the crate's validation ([`validate::transitions_ref`] for
//! `TransitionBatch`, `Batch::try_from` for `SampledBatch`); and structured fuzzing of
//! `TransitionBatch`: a valid batch, randomly mutated (dimensions, counts, column lengths,
//! NaN/Inf, outcomes, returns, `actor_id`, truncation of its encoding), must be rejected exactly
//! when an independent oracle says it is invalid, with the oracle's field named in the error.
//!
//! proptest, not cargo-fuzz: cargo-fuzz (libFuzzer) needs a nightly toolchain and its own
//! tool, which the project's setup and CI (stable, `./scripts/test.sh`) do not install; proptest
//! runs in the ordinary `cargo test`. Case counts are kept moderate so the binary stays fast in
//! debug builds; failures are shrunk and reported by proptest as usual.
//!
//! Decoding must never panic, and never allocate more than the input's size justifies: a
//! length field claiming gigabytes must not reserve them (checked with the counting allocator of
//! [`crate::alloc`]).

use acrnav_proto::v1;
use acrnav_proto::validate::{self, MAX_ACTOR_ID_BYTES, ValidationError};
use acrnav_replay::{Batch, ReplayBuffer};
use proptest::prelude::*;
use prost::Message;

use crate::alloc;
use crate::common::f32_in;

// ------------------------------------------------------------------ inputs

/// Appends `v` as a protobuf varint.
fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// One protobuf field as the fuzzer writes it: any field number and wire type (valid or not),
/// and for length-delimited fields a declared length that may lie.
#[derive(Debug, Clone)]
enum Field {
    Varint(u32, u64),
    Fixed64(u32, u64),
    Fixed32(u32, u32),
    /// Field, declared length (may exceed the bytes that follow), payload.
    Delimited(u32, Option<u64>, Vec<u8>),
    /// A wire type that is not valid (3, 4: groups; 6, 7: undefined) and random bytes.
    Odd(u32, u8, Vec<u8>),
}

fn field_number() -> impl Strategy<Value = u32> {
    // Mostly the fields the messages have (1..=13), sometimes unknown or out of range ones.
    prop_oneof![
        8 => 1u32..=13,
        1 => 14u32..=40,
        1 => prop_oneof![Just(0u32), Just(536_870_911u32), any::<u32>()],
    ]
}

fn field() -> impl Strategy<Value = Field> {
    let hostile_len = prop_oneof![
        Just(None),
        Just(None),
        Just(None),
        prop_oneof![
            Just(u64::from(u32::MAX)),
            Just(u64::MAX),
            Just(1u64 << 40),
            1u64..100_000
        ]
        .prop_map(Some),
    ];
    prop_oneof![
        3 => (field_number(), prop_oneof![0u64..300, any::<u64>()])
            .prop_map(|(f, v)| Field::Varint(f, v)),
        1 => (field_number(), any::<u64>()).prop_map(|(f, v)| Field::Fixed64(f, v)),
        2 => (field_number(), any::<u32>()).prop_map(|(f, v)| Field::Fixed32(f, v)),
        4 => (field_number(), hostile_len, prop::collection::vec(any::<u8>(), 0..48))
            .prop_map(|(f, len, bytes)| Field::Delimited(f, len, bytes)),
        1 => (
            field_number(),
            prop_oneof![Just(3u8), Just(4u8), Just(6u8), Just(7u8)],
            prop::collection::vec(any::<u8>(), 0..8),
        )
            .prop_map(|(f, w, bytes)| Field::Odd(f, w, bytes)),
    ]
}

fn encode_fields(fields: &[Field]) -> Vec<u8> {
    let mut out = Vec::new();
    let key = |out: &mut Vec<u8>, f: u32, wire: u8| {
        put_varint(out, (u64::from(f) << 3) | u64::from(wire));
    };
    for field in fields {
        match field {
            Field::Varint(f, v) => {
                key(&mut out, *f, 0);
                put_varint(&mut out, *v);
            }
            Field::Fixed64(f, v) => {
                key(&mut out, *f, 1);
                out.extend_from_slice(&v.to_le_bytes());
            }
            Field::Fixed32(f, v) => {
                key(&mut out, *f, 5);
                out.extend_from_slice(&v.to_le_bytes());
            }
            Field::Delimited(f, len, bytes) => {
                key(&mut out, *f, 2);
                put_varint(&mut out, len.unwrap_or(bytes.len() as u64));
                out.extend_from_slice(bytes);
            }
            Field::Odd(f, wire, bytes) => {
                key(&mut out, *f, *wire);
                out.extend_from_slice(bytes);
            }
        }
    }
    out
}

/// Arbitrary bytes: plain noise, or a soup of well- and ill-formed protobuf fields (which gets
/// much deeper into the decoders than noise does).
pub fn wire_bytes() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        1 => prop::collection::vec(any::<u8>(), 0..256),
        3 => prop::collection::vec(field(), 0..12).prop_map(|f| encode_fields(&f)),
    ]
}

// ------------------------------------------------------------------ decoding

/// Largest single allocation a decode of `len` input bytes may make. The worst amplification
/// in these messages is a repeated sub-message of 2 wire bytes (tag, zero length) that takes 64
/// bytes in memory (`ActorStatus`), doubled by `Vec` growth; plus a constant for first
/// allocations. Anything proportional to a declared length instead would blow through it.
fn allocation_bound(len: usize) -> usize {
    64 * len + 4096
}

/// Decodes `bytes` as `M`, checking that decoding does not panic and allocates within
/// [`allocation_bound`], and that a decoded message encodes and decodes again to the same size.
fn decode_as<M: Message + Default>(bytes: &[u8]) -> Result<Option<M>, TestCaseError> {
    let (decoded, usage) = alloc::measure(|| M::decode(bytes));
    prop_assert!(
        usage.largest <= allocation_bound(bytes.len()),
        "decoding {} bytes as {} made an allocation of {} bytes",
        bytes.len(),
        std::any::type_name::<M>(),
        usage.largest
    );
    let Ok(m) = decoded else { return Ok(None) };
    let encoded = m.encode_to_vec();
    prop_assert_eq!(encoded.len(), m.encoded_len());
    let again = M::decode(&encoded[..]);
    prop_assert!(
        again.is_ok(),
        "re-encoded {} does not decode",
        std::any::type_name::<M>()
    );
    prop_assert_eq!(again.unwrap().encoded_len(), encoded.len());
    Ok(Some(m))
}

// ------------------------------------------------------------------ oracles

/// Receivers' settings the batches are checked against.
#[derive(Debug, Clone, Copy)]
struct Receiver {
    obs_dim: usize,
    act_dim: usize,
    max_count: usize,
}

const RECEIVERS: [Receiver; 3] = [
    Receiver {
        obs_dim: 3,
        act_dim: 2,
        max_count: 64,
    },
    Receiver {
        obs_dim: 44,
        act_dim: 2,
        max_count: 65_536,
    },
    Receiver {
        obs_dim: 1,
        act_dim: 1,
        max_count: 1,
    },
];

/// What is wrong with `b` for `r`, written from the contract in `acrnav.proto` and the
/// validation docs, independently of the validator: the field of the first failing check.
fn batch_oracle(b: &v1::TransitionBatch, r: Receiver) -> Result<(), &'static str> {
    if b.obs_dim as usize != r.obs_dim {
        return Err("obs_dim");
    }
    if b.act_dim as usize != r.act_dim {
        return Err("act_dim");
    }
    let n = b.count as usize;
    if n == 0 || n > r.max_count {
        return Err("count");
    }
    let lengths = [
        ("obs", b.obs.len(), n * r.obs_dim),
        ("actions", b.actions.len(), n * r.act_dim),
        ("rewards", b.rewards.len(), n),
        ("next_obs", b.next_obs.len(), n * r.obs_dim),
        ("terminated", b.terminated.len(), n),
        ("truncated", b.truncated.len(), n),
    ];
    for (field, got, expected) in lengths {
        if got != expected {
            return Err(field);
        }
    }
    for (field, values) in [
        ("obs", &b.obs),
        ("actions", &b.actions),
        ("rewards", &b.rewards),
        ("next_obs", &b.next_obs),
    ] {
        if values.iter().any(|x| x.is_nan() || x.is_infinite()) {
            return Err(field);
        }
    }
    for e in &b.episodes {
        if !(0..=3).contains(&e.outcome) {
            return Err("episodes.outcome");
        }
        if e.episode_return.is_nan() || e.episode_return.is_infinite() {
            return Err("episodes.episode_return");
        }
    }
    if b.actor_id.len() > MAX_ACTOR_ID_BYTES {
        return Err("actor_id");
    }
    Ok(())
}

fn column<'a>(b: &'a v1::TransitionBatch, field: &str) -> &'a [f32] {
    match field {
        "obs" => &b.obs,
        "actions" => &b.actions,
        "rewards" => &b.rewards,
        "next_obs" => &b.next_obs,
        _ => &[],
    }
}

/// Runs the validator on `b` for every receiver and checks it agrees with [`batch_oracle`]:
/// accepted batches go into a replay buffer; rejected ones name the oracle's field, in the
/// error and in the gRPC status (`INVALID_ARGUMENT`), with details that point at the fault.
fn check_batch(b: &v1::TransitionBatch) -> Result<(), TestCaseError> {
    for r in RECEIVERS {
        let got = validate::transitions_ref(b, r.obs_dim, r.act_dim, r.max_count);
        let expected = batch_oracle(b, r);
        match (got, expected) {
            (Ok(t), Ok(())) => {
                prop_assert_eq!(t.len(), b.count as usize);
                prop_assert!(t.obs == &b.obs[..] && t.next_obs == &b.next_obs[..]);
                let mut buffer = ReplayBuffer::new(4, r.obs_dim, r.act_dim).unwrap();
                prop_assert!(
                    buffer.push_batch(t).is_ok(),
                    "the buffer refused a valid batch"
                );
            }
            (Err(e), Err(field)) => {
                prop_assert_eq!(e.field(), field, "{} for {:?}", e, r);
                let text = e.to_string();
                prop_assert!(text.contains(field), "`{}` does not name {}", text, field);
                let status = validate::to_status(&e);
                prop_assert_eq!(status.code(), tonic::Code::InvalidArgument);
                prop_assert!(status.message().contains(field));
                match e {
                    ValidationError::NonFinite {
                        field, index, row, ..
                    } if field != "episodes.episode_return" => {
                        let values = column(b, field);
                        prop_assert!(!values[index].is_finite());
                        prop_assert!(values[..index].iter().all(|x| x.is_finite()));
                        let width = match field {
                            "obs" | "next_obs" => r.obs_dim,
                            "actions" => r.act_dim,
                            _ => 1,
                        };
                        prop_assert_eq!(row, index / width);
                    }
                    ValidationError::Length {
                        got,
                        expected,
                        count,
                        ..
                    } => {
                        prop_assert_eq!(count, u64::from(b.count));
                        prop_assert_ne!(got, expected);
                    }
                    ValidationError::Outcome { index, value } => {
                        prop_assert_eq!(b.episodes[index].outcome, value);
                    }
                    _ => {}
                }
            }
            (got, expected) => {
                return Err(TestCaseError::fail(format!(
                    "validator says {:?}, oracle says {expected:?}, for {r:?}",
                    got.map(|t| t.len())
                )));
            }
        }
    }
    Ok(())
}

/// `Batch::try_from(SampledBatch)` (the learner's side) against its documented checks.
fn check_sampled(s: v1::SampledBatch) -> Result<(), TestCaseError> {
    let n = s.count as usize;
    let (od, ad) = (s.obs_dim as usize, s.act_dim as usize);
    let expected: Result<(), &str> = if od == 0 {
        Err("obs_dim")
    } else if ad == 0 {
        Err("act_dim")
    } else if n == 0 {
        Err("count")
    } else {
        [
            ("obs", s.obs.len(), n * od),
            ("actions", s.actions.len(), n * ad),
            ("rewards", s.rewards.len(), n),
            ("next_obs", s.next_obs.len(), n * od),
            ("terminated", s.terminated.len(), n),
            ("truncated", s.truncated.len(), n),
        ]
        .into_iter()
        .find(|&(_, got, want)| got != want)
        .map_or(Ok(()), |(field, _, _)| Err(field))
    };
    match (Batch::try_from(s), expected) {
        (Ok(batch), Ok(())) => {
            prop_assert_eq!((batch.size, batch.obs_dim, batch.act_dim), (n, od, ad));
            prop_assert_eq!(batch.obs.len(), n * od);
        }
        (Err(e), Err(field)) => {
            prop_assert_eq!(e.field(), field);
            prop_assert!(e.to_string().contains(field));
        }
        (got, expected) => {
            return Err(TestCaseError::fail(format!(
                "Batch::try_from gave {:?}, oracle {expected:?}",
                got.map(|b| b.size)
            )));
        }
    }
    Ok(())
}

// ------------------------------------------------------------------ arbitrary bytes

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Every message of `acrnav.proto`, requests and replies alike (each is input to somebody:
    /// replies to the clients), decodes arbitrary bytes without panicking or over-allocating;
    /// the transition-carrying ones then go through validation, which agrees with the oracle.
    #[test]
    fn arbitrary_bytes_decode_or_fail_cleanly_as_every_message(bytes in wire_bytes()) {
        if let Some(b) = decode_as::<v1::TransitionBatch>(&bytes)? {
            check_batch(&b)?;
        }
        if let Some(s) = decode_as::<v1::SampledBatch>(&bytes)? {
            check_sampled(s)?;
        }
        if let Some(r) = decode_as::<v1::SampleRequest>(&bytes)? {
            // What the server does with it: a batch size in 1..=max, nothing else to check.
            let _ = r.batch_size;
        }
        decode_as::<v1::SampleStreamRequest>(&bytes)?;
        decode_as::<v1::CheckpointRequest>(&bytes)?;
        decode_as::<v1::ReplayInfoRequest>(&bytes)?;
        decode_as::<v1::GetPolicyRequest>(&bytes)?;
        decode_as::<v1::WatchPolicyRequest>(&bytes)?;
        decode_as::<v1::ActorReport>(&bytes)?;
        decode_as::<v1::StatsRequest>(&bytes)?;
        if let Some(w) = decode_as::<v1::PolicyWeights>(&bytes)? {
            prop_assert!(w.safetensors.len() <= bytes.len());
        }
        decode_as::<v1::EpisodeSummary>(&bytes)?;
        decode_as::<v1::InsertAck>(&bytes)?;
        decode_as::<v1::CheckpointReply>(&bytes)?;
        decode_as::<v1::ReplayInfo>(&bytes)?;
        decode_as::<v1::ActorReportAck>(&bytes)?;
        decode_as::<v1::ActorStatus>(&bytes)?;
        decode_as::<v1::Stats>(&bytes)?;
    }

    /// A length-delimited field declaring far more bytes than follow (up to 2^64 - 1) is a
    /// decode error, with no allocation of the declared size, in every message and nested in a
    /// valid `TransitionBatch` (episode summaries) or `Stats` (actors, maps).
    #[test]
    fn hostile_lengths_are_decode_errors_without_allocating_them(
        field in 1u32..=13,
        declared in prop_oneof![
            Just(u64::from(u32::MAX)),
            Just(u64::MAX >> 1),
            Just(1u64 << 33),
            1_000u64..1_000_000,
        ],
        payload in prop::collection::vec(any::<u8>(), 0..32),
        nested_in in 0usize..3,
    ) {
        let inner = encode_fields(&[Field::Delimited(field, Some(declared), payload)]);
        let bytes = match nested_in {
            0 => inner,
            // TransitionBatch.episodes (13) or Stats.actors (7) wrapping the lie, after a valid
            // prefix.
            1 => {
                let mut b = crate::common::batch(0, 2).encode_to_vec();
                b.extend(encode_fields(&[Field::Delimited(13, None, inner)]));
                b
            }
            _ => encode_fields(&[Field::Delimited(7, None, inner)]),
        };
        prop_assert!(declared > bytes.len() as u64);
        let (r1, usage) = alloc::measure(|| v1::TransitionBatch::decode(&bytes[..]));
        prop_assert!(usage.largest <= allocation_bound(bytes.len()), "{:?}", usage);
        let (r2, usage) = alloc::measure(|| v1::Stats::decode(&bytes[..]));
        prop_assert!(usage.largest <= allocation_bound(bytes.len()), "{:?}", usage);
        let (r3, usage) = alloc::measure(|| v1::PolicyWeights::decode(&bytes[..]));
        prop_assert!(usage.largest <= allocation_bound(bytes.len()), "{:?}", usage);
        // Known fields of another type fail on the wire type, known length-delimited ones and
        // unknown ones (skipped only when their length fits) on the length. Wrapped in a field
        // of the other message (TransitionBatch.next_obs = 7, Stats.labels = 13) the bytes may
        // be a valid float column or map entry, so only the intended message is checked.
        match nested_in {
            0 => prop_assert!(r1.is_err() && r2.is_err() && r3.is_err()),
            1 => prop_assert!(r1.is_err()),
            _ => prop_assert!(r2.is_err()),
        }
    }
}

// ------------------------------------------------------------------ structured mutations

/// A valid batch for `obs_dim`, `act_dim` of `n` transitions with arbitrary finite values and a
/// few valid episode summaries.
fn valid_batch(od: usize, ad: usize) -> impl Strategy<Value = v1::TransitionBatch> {
    let finite = prop_oneof![
        8 => f32_in(-1e3, 1e3),
        1 => prop_oneof![
            Just(f32::MAX),
            Just(f32::MIN),
            Just(f32::MIN_POSITIVE),
            Just(-0.0f32),
            Just(1e-45f32),
        ],
    ];
    (1usize..=24).prop_flat_map(move |n| {
        let f = finite.clone();
        (
            prop::collection::vec(f.clone(), n * od),
            prop::collection::vec(f.clone(), n * ad),
            prop::collection::vec(f.clone(), n),
            prop::collection::vec(f, n * od),
            prop::collection::vec(any::<bool>(), n),
            prop::collection::vec(any::<bool>(), n),
            prop::collection::vec(
                (0i32..=3, f32_in(-500.0, 500.0), any::<u32>(), any::<bool>()),
                0..3,
            ),
            "[a-z0-9-]{0,20}",
            any::<u64>(),
        )
            .prop_map(
                move |(obs, actions, rewards, next_obs, terminated, truncated, eps, id, seq)| {
                    v1::TransitionBatch {
                        obs_dim: od as u32,
                        act_dim: ad as u32,
                        count: n as u32,
                        obs,
                        actions,
                        rewards,
                        next_obs,
                        terminated,
                        truncated,
                        actor_id: id,
                        policy_version: seq / 3,
                        seq,
                        episodes: eps
                            .into_iter()
                            .map(
                                |(outcome, episode_return, length, spinning)| v1::EpisodeSummary {
                                    outcome,
                                    episode_return,
                                    length,
                                    spinning,
                                },
                            )
                            .collect(),
                    }
                },
            )
    })
}

#[derive(Debug, Clone)]
enum Mutation {
    ObsDim(u32),
    ActDim(u32),
    Count(u32),
    /// Column 0..6 (obs, actions, rewards, next_obs, terminated, truncated) grown or shrunk.
    Resize(usize, i32),
    /// A NaN or infinity into float column 0..4 at some position.
    Poison(usize, prop::sample::Index, f32),
    /// A finite change (keeps the batch valid).
    Nudge(usize, prop::sample::Index, f32),
    Outcome(prop::sample::Index, i32),
    EpisodeReturn(prop::sample::Index, f32),
    PushEpisode(i32, f32),
    ActorId(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let non_finite = prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(-f32::NAN),
        Just(f32::from_bits(0x7f80_0001)), // signalling NaN
    ];
    let dim = prop_oneof![0u32..=6, Just(44u32), Just(u32::MAX)];
    let count = prop_oneof![
        Just(0u32),
        1u32..=30,
        Just(65_536u32),
        Just(65_537u32),
        Just(u32::MAX)
    ];
    prop_oneof![
        1 => dim.clone().prop_map(Mutation::ObsDim),
        1 => dim.prop_map(Mutation::ActDim),
        1 => count.prop_map(Mutation::Count),
        1 => (0usize..6, prop_oneof![-3i32..=-1, 1i32..=3])
            .prop_map(|(c, d)| Mutation::Resize(c, d)),
        2 => (0usize..4, any::<prop::sample::Index>(), non_finite.clone())
            .prop_map(|(c, i, v)| Mutation::Poison(c, i, v)),
        1 => (0usize..4, any::<prop::sample::Index>(), f32_in(-10.0, 10.0))
            .prop_map(|(c, i, v)| Mutation::Nudge(c, i, v)),
        1 => (any::<prop::sample::Index>(), prop_oneof![-2i32..=5, Just(i32::MIN), Just(i32::MAX)])
            .prop_map(|(i, v)| Mutation::Outcome(i, v)),
        1 => (any::<prop::sample::Index>(), non_finite.clone())
            .prop_map(|(i, v)| Mutation::EpisodeReturn(i, v)),
        1 => (prop_oneof![0i32..=3, Just(4i32), Just(-1i32)], prop_oneof![f32_in(-10.0, 10.0), non_finite])
            .prop_map(|(o, r)| Mutation::PushEpisode(o, r)),
        1 => prop_oneof![0usize..=MAX_ACTOR_ID_BYTES + 1, Just(10_000usize)]
            .prop_map(Mutation::ActorId),
    ]
}

fn apply(b: &mut v1::TransitionBatch, m: &Mutation) {
    match *m {
        Mutation::ObsDim(v) => b.obs_dim = v,
        Mutation::ActDim(v) => b.act_dim = v,
        Mutation::Count(v) => b.count = v,
        Mutation::Resize(c, delta) => {
            let resize_f = |v: &mut Vec<f32>| {
                let len = (v.len() as i64 + i64::from(delta)).max(0) as usize;
                v.resize(len, 0.5);
            };
            let resize_b = |v: &mut Vec<bool>| {
                let len = (v.len() as i64 + i64::from(delta)).max(0) as usize;
                v.resize(len, true);
            };
            match c {
                0 => resize_f(&mut b.obs),
                1 => resize_f(&mut b.actions),
                2 => resize_f(&mut b.rewards),
                3 => resize_f(&mut b.next_obs),
                4 => resize_b(&mut b.terminated),
                _ => resize_b(&mut b.truncated),
            }
        }
        Mutation::Poison(c, at, v) | Mutation::Nudge(c, at, v) => {
            let col = match c {
                0 => &mut b.obs,
                1 => &mut b.actions,
                2 => &mut b.rewards,
                _ => &mut b.next_obs,
            };
            if !col.is_empty() {
                let i = at.index(col.len());
                col[i] = if matches!(m, Mutation::Nudge(..)) && col[i].is_finite() {
                    (col[i] + v).clamp(-1e30, 1e30)
                } else {
                    v
                };
            }
        }
        Mutation::Outcome(at, v) => {
            if !b.episodes.is_empty() {
                let i = at.index(b.episodes.len());
                b.episodes[i].outcome = v;
            }
        }
        Mutation::EpisodeReturn(at, v) => {
            if !b.episodes.is_empty() {
                let i = at.index(b.episodes.len());
                b.episodes[i].episode_return = v;
            }
        }
        Mutation::PushEpisode(outcome, episode_return) => b.episodes.push(v1::EpisodeSummary {
            outcome,
            episode_return,
            length: 1,
            spinning: true,
        }),
        Mutation::ActorId(len) => b.actor_id = "é".repeat(len / 2) + &"x".repeat(len % 2),
    }
}

fn mutated_batch() -> impl Strategy<Value = (v1::TransitionBatch, Vec<Mutation>)> {
    prop_oneof![Just((3usize, 2usize)), Just((44, 2)), Just((1, 1))]
        .prop_flat_map(|(od, ad)| (valid_batch(od, ad), prop::collection::vec(mutation(), 0..4)))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, ..ProptestConfig::default() })]

    /// Mutated valid batches: the validator rejects exactly those the oracle calls invalid,
    /// naming the same field, directly and after a round trip through the wire.
    #[test]
    fn mutated_batches_are_rejected_exactly_when_invalid((base, mutations) in mutated_batch()) {
        // The unmutated batch is valid for its own receiver.
        let r = RECEIVERS.iter().find(|r| r.obs_dim == base.obs_dim as usize).unwrap();
        let own = validate::transitions_ref(&base, r.obs_dim, r.act_dim, r.max_count.max(24));
        prop_assert!(own.is_ok());
        let mut b = base;
        for m in &mutations {
            apply(&mut b, m);
        }
        check_batch(&b)?;
        let wire = b.encode_to_vec();
        let decoded = decode_as::<v1::TransitionBatch>(&wire)?;
        prop_assert!(decoded.is_some(), "an encoded batch must decode");
        check_batch(&decoded.unwrap())?;
    }

    /// The encoding of a (mutated) batch cut short anywhere, or with one byte changed: decoding
    /// fails or gives a message the validator judges like the oracle does (a cut at a field
    /// boundary drops trailing fields, which may still be a valid batch, or not).
    #[test]
    fn truncated_or_corrupted_encodings_are_judged_like_the_oracle(
        (base, mutations) in mutated_batch(),
        cut in any::<prop::sample::Index>(),
        flip in proptest::option::of((any::<prop::sample::Index>(), 1u8..=255)),
    ) {
        let mut b = base;
        for m in &mutations {
            apply(&mut b, m);
        }
        let mut wire = b.encode_to_vec();
        if let Some((at, xor)) = flip {
            let i = at.index(wire.len());
            wire[i] ^= xor;
        }
        let cut = cut.index(wire.len() + 1);
        wire.truncate(cut);
        if let Some(decoded) = decode_as::<v1::TransitionBatch>(&wire)? {
            check_batch(&decoded)?;
        }
    }
}

/// Protobuf bools are varints, and any non-zero varint is `true` (proto3): a "flag" of 2 or of
/// 2^64 - 1 on the wire decodes as `true`, so there is no out-of-range flag on the gRPC path to
/// refuse (shared-memory flags are floats and are checked, see `fuzz_shm`). A bool column whose
/// varint runs past the end of its packed field is a decode error.
#[test]
fn wire_flags_are_any_varint_and_overlong_ones_fail() {
    let mut b = crate::common::batch(0, 3);
    b.terminated.clear();
    b.truncated = vec![false; 3];
    let mut wire = b.encode_to_vec();
    // terminated = field 8, packed: three varints 2, 2^64 - 1 (10 bytes), 0.
    let mut packed = Vec::new();
    for v in [2u64, u64::MAX, 0] {
        put_varint(&mut packed, v);
    }
    wire.extend(encode_fields(&[Field::Delimited(8, None, packed.clone())]));
    let decoded = v1::TransitionBatch::decode(&wire[..]).unwrap();
    assert_eq!(decoded.terminated, [true, true, false]);
    validate::transitions_ref(&decoded, 3, 2, 8).unwrap();

    // The same field with its last varint cut (continuation bit set at the end).
    let mut wire = b.encode_to_vec();
    let mut cut = packed;
    cut.pop();
    cut.push(0x80);
    wire.extend(encode_fields(&[Field::Delimited(8, None, cut)]));
    assert!(v1::TransitionBatch::decode(&wire[..]).is_err());
}

/// A 100 MB `obs` column claimed by a 20-byte message: a decode error, no large allocation.
#[test]
fn a_huge_declared_column_is_not_reserved() {
    let mut wire = Vec::new();
    put_varint(&mut wire, (4 << 3) | 2); // obs, packed floats
    put_varint(&mut wire, 100_000_000);
    wire.extend_from_slice(&[0; 16]);
    let (decoded, usage) = alloc::measure(|| v1::TransitionBatch::decode(&wire[..]));
    assert!(decoded.is_err());
    assert!(usage.largest < 4096, "{usage:?}");
}

/// Builders refuse what they cannot represent, naming the field, without panicking.
#[test]
fn builders_refuse_mismatched_columns() {
    use acrnav_proto::convert::TransitionBatchBuilder;
    use acrnav_replay::TransitionsRef;
    let mut builder = TransitionBatchBuilder::new(3, 2);
    let e = builder
        .push(&[0.0; 2], &[0.0; 2], 0.0, &[0.0; 3], false, false)
        .unwrap_err();
    assert_eq!(e.field(), "obs");
    let e = builder
        .push(&[0.0; 3], &[0.0; 3], 0.0, &[0.0; 3], false, false)
        .unwrap_err();
    assert_eq!(e.field(), "actions");
    let e = builder
        .push(&[0.0; 3], &[0.0; 2], 0.0, &[0.0; 4], false, false)
        .unwrap_err();
    assert_eq!(e.field(), "next_obs");
    assert!(builder.is_empty(), "nothing appended by a refused push");
    let t = TransitionsRef {
        obs: &[0.0; 6],
        actions: &[0.0; 4],
        rewards: &[0.0; 2],
        next_obs: &[0.0; 6],
        terminated: &[false; 1],
        truncated: &[false; 2],
    };
    let e = v1::TransitionBatch::from_columns(t, 3, 2).unwrap_err();
    assert_eq!(e.field(), "terminated");
    let e = v1::TransitionBatch::from_columns(t, usize::MAX, 2).unwrap_err();
    assert_eq!(e.field(), "obs");
}
