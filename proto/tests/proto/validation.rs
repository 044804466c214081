//! `validate::transitions_ref`: accepted batches borrow their columns; every rejection names the
//! field and what is wrong, and maps to INVALID_ARGUMENT.

use acrnav_proto::v1;
use acrnav_proto::validate::{self, ValidationError};

use crate::common::{AD, OD, batch};

fn rejected(b: &v1::TransitionBatch, max: usize) -> ValidationError {
    validate::transitions_ref(b, OD, AD, max).expect_err("batch should be rejected")
}

#[test]
fn valid_batch_borrows_its_columns() {
    let b = batch(10, 4);
    let t = validate::transitions_ref(&b, OD, AD, 4).unwrap();
    assert_eq!(t.len(), 4);
    assert_eq!(t.obs, &b.obs[..]);
    assert_eq!(t.actions, &b.actions[..]);
    assert_eq!(t.rewards, &b.rewards[..]);
    assert_eq!(t.next_obs, &b.next_obs[..]);
    assert_eq!(t.terminated, &b.terminated[..]);
    assert_eq!(t.truncated, &b.truncated[..]);
    // The replay buffer accepts what validation accepted.
    let mut buf = acrnav_replay::ReplayBuffer::new(8, OD, AD).unwrap();
    assert_eq!(buf.push_batch(t).unwrap(), 4);
}

#[test]
fn wrong_dimensions_are_named() {
    let mut b = batch(0, 2);
    b.obs_dim = 4;
    let e = rejected(&b, 16);
    assert_eq!(
        e,
        ValidationError::Dimension {
            field: "obs_dim",
            expected: OD as u64,
            got: 4
        }
    );
    assert!(e.to_string().contains("obs_dim"), "{e}");

    let mut b = batch(0, 2);
    b.act_dim = 1;
    let e = rejected(&b, 16);
    assert_eq!(e.field(), "act_dim");
    assert!(e.to_string().contains("expected 2"), "{e}");
}

#[test]
fn empty_and_oversized_batches_are_rejected() {
    let mut b = batch(0, 1);
    b.count = 0;
    b.obs.clear();
    b.actions.clear();
    b.rewards.clear();
    b.next_obs.clear();
    b.terminated.clear();
    b.truncated.clear();
    assert_eq!(rejected(&b, 16), ValidationError::Empty { field: "count" });

    let b = batch(0, 5);
    let e = rejected(&b, 4);
    assert_eq!(
        e,
        ValidationError::TooLarge {
            field: "count",
            got: 5,
            max: 4
        }
    );
    assert!(e.to_string().contains("maximum of 4"), "{e}");
}

#[test]
fn bad_column_lengths_are_named() {
    type Mutate = fn(&mut v1::TransitionBatch);
    let cases: [(&str, Mutate); 6] = [
        ("obs", |b| {
            b.obs.pop();
        }),
        ("actions", |b| b.actions.push(0.0)),
        ("rewards", |b| {
            b.rewards.pop();
        }),
        ("next_obs", |b| b.next_obs.extend([1.0; 3])),
        ("terminated", |b| b.terminated.push(false)),
        ("truncated", |b| {
            b.truncated.pop();
        }),
    ];
    for (field, mutate) in cases {
        let mut b = batch(0, 3);
        mutate(&mut b);
        let e = rejected(&b, 16);
        assert_eq!(e.field(), field, "{e}");
        assert!(matches!(e, ValidationError::Length { count: 3, .. }), "{e}");
        assert!(e.to_string().contains(&format!("`{field}`")), "{e}");
    }
    // A count that disagrees with every column is caught on the first one.
    let mut b = batch(0, 3);
    b.count = 2;
    let e = rejected(&b, 16);
    assert_eq!(
        e,
        ValidationError::Length {
            field: "obs",
            expected: 6,
            got: 9,
            count: 2
        }
    );
}

#[test]
fn nan_and_infinity_are_named_with_their_row() {
    for value in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut b = batch(0, 4);
        b.obs[2 * OD + 1] = value;
        match rejected(&b, 16) {
            ValidationError::NonFinite {
                field,
                index,
                row,
                value: v,
            } => {
                assert_eq!((field, index, row), ("obs", 2 * OD + 1, 2));
                assert_eq!(v.is_nan(), value.is_nan());
            }
            e => panic!("unexpected {e}"),
        }
        let mut b = batch(0, 4);
        b.rewards[3] = value;
        let e = rejected(&b, 16);
        assert_eq!(e.field(), "rewards");
        assert!(
            matches!(e, ValidationError::NonFinite { row: 3, .. }),
            "{e}"
        );
        let mut b = batch(0, 4);
        b.actions[AD] = value;
        assert_eq!(rejected(&b, 16).field(), "actions");
        let mut b = batch(0, 4);
        b.next_obs[0] = value;
        assert_eq!(rejected(&b, 16).field(), "next_obs");
    }
}

#[test]
fn episode_summaries_are_checked() {
    let mut b = batch(0, 2);
    b.episodes[0].outcome = 42;
    assert_eq!(
        rejected(&b, 16),
        ValidationError::Outcome {
            index: 0,
            value: 42
        }
    );
    let mut b = batch(0, 2);
    b.episodes.push(v1::EpisodeSummary {
        episode_return: f32::NAN,
        ..Default::default()
    });
    let e = rejected(&b, 16);
    assert_eq!(e.field(), "episodes.episode_return");
    assert!(
        matches!(e, ValidationError::NonFinite { row: 1, .. }),
        "{e}"
    );
}

#[test]
fn status_is_invalid_argument_with_the_message() {
    let mut b = batch(0, 2);
    b.rewards[1] = f32::NAN;
    let status = validate::to_status(&rejected(&b, 16));
    assert_eq!(status.code(), tonic::Code::InvalidArgument);
    assert!(status.message().contains("rewards"), "{}", status.message());
    assert!(status.message().contains("row 1"), "{}", status.message());
}
