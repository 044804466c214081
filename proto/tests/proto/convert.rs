//! Conversions between wire messages and replay types, the batch builder, protobuf round trips
//! and the generated service metadata.

use acrnav_proto::convert::{TransitionBatchBuilder, sampled_from_batch};
use acrnav_proto::{ValidationError, v1, validate};
use acrnav_replay::{Batch, ReplayBuffer};
use prost::Message;
use rand::SeedableRng;

use crate::common::*;

#[test]
fn sampled_batch_round_trips_through_batch() {
    let mut buf = ReplayBuffer::new(64, OD, AD).unwrap();
    let b = batch(0, 20);
    buf.push_batch(validate::transitions_ref(&b, OD, AD, 64).unwrap())
        .unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let sampled = buf.sample(16, &mut rng).unwrap();
    let wire = sampled_from_batch(sampled.clone(), buf.total_inserted());
    assert_eq!(
        (wire.obs_dim, wire.act_dim, wire.count),
        (OD as u32, AD as u32, 16)
    );
    assert_eq!(wire.total_inserted, 20);
    // Through protobuf bytes and back.
    let decoded = v1::SampledBatch::decode(wire.encode_to_vec().as_slice()).unwrap();
    assert_eq!(decoded, wire);
    let back = Batch::try_from(decoded).unwrap();
    assert_eq!(back, sampled);
    // Every sampled row is one of the inserted transitions, field by field.
    for r in 0..16 {
        let k = (back.obs[r * OD] / 100.0) as usize;
        assert!(k < 20);
        for j in 0..OD {
            assert_eq!(back.obs[r * OD + j], obs_of(k, j));
            assert_eq!(back.next_obs[r * OD + j], next_obs_of(k, j));
        }
        for j in 0..AD {
            assert_eq!(back.actions[r * AD + j], act_of(k, j));
        }
        assert_eq!(back.rewards[r], reward_of(k));
        assert_eq!(back.terminated[r], f32::from(u8::from(terminated_of(k))));
        assert_eq!(back.truncated[r], f32::from(u8::from(truncated_of(k))));
    }
}

#[test]
fn malformed_sampled_batch_is_rejected() {
    let wire: v1::SampledBatch = Batch::new(4, OD, AD).into();
    let mut bad = wire.clone();
    bad.truncated.pop();
    assert_eq!(Batch::try_from(bad).unwrap_err().field(), "truncated");
    let mut bad = wire.clone();
    bad.obs_dim = 0;
    assert_eq!(
        Batch::try_from(bad).unwrap_err(),
        ValidationError::Empty { field: "obs_dim" }
    );
    let mut bad = wire;
    bad.count = 5;
    assert_eq!(Batch::try_from(bad).unwrap_err().field(), "obs");
}

#[test]
fn builder_makes_a_valid_batch_and_starts_over() {
    let mut builder = TransitionBatchBuilder::with_capacity(OD, AD, 8);
    assert!(builder.is_empty());
    let reference = batch(5, 3);
    for i in 0..3 {
        let k = 5 + i;
        let obs: Vec<f32> = (0..OD).map(|j| obs_of(k, j)).collect();
        let act: Vec<f32> = (0..AD).map(|j| act_of(k, j)).collect();
        let next: Vec<f32> = (0..OD).map(|j| next_obs_of(k, j)).collect();
        builder
            .push(
                &obs,
                &act,
                reward_of(k),
                &next,
                terminated_of(k),
                truncated_of(k),
            )
            .unwrap();
    }
    builder.push_episode(reference.episodes[0]);
    assert_eq!(builder.len(), 3);
    let built = builder.finish("actor-7", 3, reference.seq);
    assert_eq!(built, reference);
    assert!(builder.is_empty());
    // Wrong lengths are refused and leave the builder as it was.
    let e = builder
        .push(&[0.0; 2], &[0.0; AD], 0.0, &[0.0; OD], false, false)
        .unwrap_err();
    assert_eq!(e.field(), "obs");
    assert!(builder.is_empty());
    let second = builder.finish("actor-7", 4, 12);
    assert_eq!(second.count, 0);
    assert_eq!(second.obs_dim, OD as u32);
}

#[test]
fn from_columns_copies_and_checks_lengths() {
    let reference = batch(0, 4);
    let built = v1::TransitionBatch::from_columns(reference.as_transitions(), OD, AD).unwrap();
    assert_eq!(built.count, 4);
    assert_eq!(built.obs, reference.obs);
    assert_eq!(built.terminated, reference.terminated);
    assert!(built.actor_id.is_empty());
    let mut short = reference;
    short.next_obs.pop();
    let e = v1::TransitionBatch::from_columns(short.as_transitions(), OD, AD).unwrap_err();
    assert_eq!(e.field(), "next_obs");
}

#[test]
fn transition_batch_survives_protobuf_encoding() {
    let b = batch(2, 6);
    let bytes = b.encode_to_vec();
    let decoded = v1::TransitionBatch::decode(bytes.as_slice()).unwrap();
    assert_eq!(decoded, b);
    assert!(validate::transitions_ref(&decoded, OD, AD, 6).is_ok());
}

#[test]
fn descriptor_set_describes_the_services() {
    use prost::Message as _;
    let set = prost_types::FileDescriptorSet::decode(acrnav_proto::FILE_DESCRIPTOR_SET).unwrap();
    let file = set
        .file
        .iter()
        .find(|f| f.package() == acrnav_proto::PACKAGE)
        .unwrap();
    let services: Vec<&str> = file.service.iter().map(|s| s.name()).collect();
    assert_eq!(services, ["Replay", "Policy", "Monitor"]);
    let replay = &file.service[0];
    let insert = replay.method.iter().find(|m| m.name() == "Insert").unwrap();
    assert!(insert.client_streaming() && insert.server_streaming());
    assert_eq!(v1::replay_server::SERVICE_NAME, "acrnav.v1.Replay");
    assert_eq!(v1::monitor_server::SERVICE_NAME, "acrnav.v1.Monitor");
}
