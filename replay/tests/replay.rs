//! Integration tests of the replay buffer: FIFO ring, validation, sampling, persistence.

use std::path::{Path, PathBuf};

use acrnav_replay::persist::{FORMAT_VERSION, HEADER_LEN};
use acrnav_replay::{Batch, ReplayBuffer, ReplayError, TransitionColumns, TransitionView};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const OD: usize = 4;
const AD: usize = 2;

fn obs_of(k: u64, j: usize) -> f32 {
    (k * 100 + j as u64) as f32
}
fn next_obs_of(k: u64, j: usize) -> f32 {
    -obs_of(k, j) - 0.5
}
fn action_of(k: u64, j: usize) -> f32 {
    k as f32 + j as f32 * 0.25
}
fn terminated_of(k: u64) -> bool {
    k.is_multiple_of(3)
}
fn truncated_of(k: u64) -> bool {
    k.is_multiple_of(5) && !terminated_of(k)
}

/// Transitions whose values encode their global index `k`, so that any stored or sampled row can
/// be decoded and checked field by field.
fn make(range: std::ops::Range<u64>, od: usize, ad: usize) -> TransitionColumns {
    let mut o = TransitionColumns::default();
    for k in range {
        o.obs.extend((0..od).map(|j| obs_of(k, j)));
        o.next_obs.extend((0..od).map(|j| next_obs_of(k, j)));
        o.actions.extend((0..ad).map(|j| action_of(k, j)));
        o.rewards.push(k as f32);
        o.terminated.push(terminated_of(k));
        o.truncated.push(truncated_of(k));
    }
    o
}

fn filled(capacity: usize, range: std::ops::Range<u64>) -> ReplayBuffer {
    let mut buf = ReplayBuffer::new(capacity, OD, AD).unwrap();
    buf.push_batch(make(range, OD, AD).view()).unwrap();
    buf
}

/// Asserts that `v` is exactly transition `k`.
fn assert_is(v: &TransitionView<'_>, k: u64) {
    let od = v.obs.len();
    let ad = v.action.len();
    assert_eq!(v.reward, k as f32, "reward of {k}");
    for j in 0..od {
        assert_eq!(v.obs[j], obs_of(k, j), "obs[{j}] of {k}");
        assert_eq!(v.next_obs[j], next_obs_of(k, j), "next_obs[{j}] of {k}");
    }
    for j in 0..ad {
        assert_eq!(v.action[j], action_of(k, j), "action[{j}] of {k}");
    }
    assert_eq!(v.terminated, terminated_of(k), "terminated of {k}");
    assert_eq!(v.truncated, truncated_of(k), "truncated of {k}");
}

/// Decodes row `b` of a batch, checks every field against the decoded index, returns it.
fn decode_row(batch: &Batch, b: usize) -> u64 {
    let (od, ad) = (batch.obs_dim, batch.act_dim);
    let k = batch.rewards[b] as u64;
    let view = TransitionView {
        obs: &batch.obs[b * od..(b + 1) * od],
        action: &batch.actions[b * ad..(b + 1) * ad],
        reward: batch.rewards[b],
        next_obs: &batch.next_obs[b * od..(b + 1) * od],
        terminated: batch.terminated[b] == 1.0,
        truncated: batch.truncated[b] == 1.0,
    };
    assert!(batch.terminated[b] == 0.0 || batch.terminated[b] == 1.0);
    assert!(batch.truncated[b] == 0.0 || batch.truncated[b] == 1.0);
    assert_is(&view, k);
    k
}

/// Everything observable about a buffer's state, to compare before and after.
fn snapshot(buf: &ReplayBuffer) -> (usize, usize, u64, Vec<String>) {
    let slots = (0..buf.capacity())
        .map(|s| format!("{:?}", buf.slot(s)))
        .collect();
    (buf.len(), buf.cursor(), buf.total_inserted(), slots)
}

// ---------------------------------------------------------------------------------------------
// Construction and accessors

#[test]
fn new_rejects_zero_sizes_and_overflow() {
    for (cap, od, ad, what) in [
        (0, 4, 2, "capacity"),
        (10, 0, 2, "obs_dim"),
        (10, 4, 0, "act_dim"),
    ] {
        match ReplayBuffer::new(cap, od, ad) {
            Err(ReplayError::ZeroSize { what: w }) => assert_eq!(w, what),
            other => panic!("expected ZeroSize({what}), got {other:?}"),
        }
    }
    assert!(matches!(
        ReplayBuffer::new(usize::MAX / 8, 44, 2),
        Err(ReplayError::TooLarge { .. })
    ));
}

#[test]
fn accessors() {
    let buf = ReplayBuffer::new(1000, 44, 2).unwrap();
    assert_eq!(buf.capacity(), 1000);
    assert_eq!(buf.obs_dim(), 44);
    assert_eq!(buf.act_dim(), 2);
    assert_eq!(buf.len(), 0);
    assert!(buf.is_empty());
    assert_eq!(buf.total_inserted(), 0);
    assert_eq!(buf.bytes_per_transition(), 4 * (44 + 44 + 2 + 1) + 2);
    assert!(buf.slot(0).is_none());
    assert!(buf.get(0).is_none());
}

// ---------------------------------------------------------------------------------------------
// FIFO ring

#[test]
fn fifo_overwrites_oldest_first() {
    let mut buf = ReplayBuffer::new(10, OD, AD).unwrap();
    for k in 0..7 {
        let o = make(k..k + 1, OD, AD);
        buf.push(
            &o.obs,
            &o.actions,
            o.rewards[0],
            &o.next_obs,
            o.terminated[0],
            o.truncated[0],
        )
        .unwrap();
    }
    assert_eq!((buf.len(), buf.cursor(), buf.total_inserted()), (7, 7, 7));
    assert!(!buf.is_full());
    // A batch that wraps around the end of the ring: slots 7, 8, 9, 0, 1.
    assert_eq!(buf.push_batch(make(7..12, OD, AD).view()).unwrap(), 5);
    assert_eq!((buf.len(), buf.cursor(), buf.total_inserted()), (10, 2, 12));
    assert!(buf.is_full());
    for s in 0..10 {
        let k = if s < 2 { 10 + s as u64 } else { s as u64 };
        assert_is(&buf.slot(s).unwrap(), k);
    }
    let order: Vec<u64> = buf.iter().map(|v| v.reward as u64).collect();
    assert_eq!(order, (2..12).collect::<Vec<_>>());
    // 0 and 1 are gone, 2 is the oldest, 11 the newest.
    assert_is(&buf.get(0).unwrap(), 2);
    assert_is(&buf.get(9).unwrap(), 11);
    assert!(buf.get(10).is_none());
    assert!(buf.iter().all(|v| v.reward >= 2.0));
}

#[test]
fn batch_larger_than_capacity_keeps_its_last_rows() {
    let mut one_by_one = ReplayBuffer::new(10, OD, AD).unwrap();
    let mut batched = ReplayBuffer::new(10, OD, AD).unwrap();
    for k in 0..3 {
        one_by_one
            .push_batch(make(k..k + 1, OD, AD).view())
            .unwrap();
    }
    batched.push_batch(make(0..3, OD, AD).view()).unwrap();
    for k in 3..28 {
        one_by_one
            .push_batch(make(k..k + 1, OD, AD).view())
            .unwrap();
    }
    assert_eq!(batched.push_batch(make(3..28, OD, AD).view()).unwrap(), 25);
    assert_eq!(snapshot(&batched), snapshot(&one_by_one));
    assert_eq!(
        (batched.len(), batched.cursor(), batched.total_inserted()),
        (10, 8, 28)
    );
    let order: Vec<u64> = batched.iter().map(|v| v.reward as u64).collect();
    assert_eq!(order, (18..28).collect::<Vec<_>>());
    for (age, v) in batched.iter().enumerate() {
        assert_is(&v, 18 + age as u64);
    }
}

// ---------------------------------------------------------------------------------------------
// Validation

#[test]
fn invalid_batches_are_rejected_and_leave_the_buffer_unchanged() {
    let mut buf = filled(8, 0..11);
    let before = snapshot(&buf);
    let good = || make(100..103, OD, AD);

    let expect_len = |err: ReplayError, field: &str, expected: usize, got: usize| match err {
        ReplayError::LengthMismatch {
            field: f,
            expected: e,
            got: g,
            n,
        } => {
            assert_eq!((f, e, g, n), (field, expected, got, 3), "{field}");
        }
        other => panic!("expected LengthMismatch({field}), got {other:?}"),
    };
    let mut o = good();
    o.obs.pop();
    expect_len(buf.push_batch(o.view()).unwrap_err(), "obs", 12, 11);
    let mut o = good();
    o.actions.push(0.0);
    expect_len(buf.push_batch(o.view()).unwrap_err(), "actions", 6, 7);
    let mut o = good();
    o.next_obs.truncate(4);
    expect_len(buf.push_batch(o.view()).unwrap_err(), "next_obs", 12, 4);
    let mut o = good();
    o.terminated.pop();
    expect_len(buf.push_batch(o.view()).unwrap_err(), "terminated", 3, 2);
    let mut o = good();
    o.truncated.push(false);
    expect_len(buf.push_batch(o.view()).unwrap_err(), "truncated", 3, 4);
    // A reward too many: the other fields no longer match n = 4.
    let mut o = good();
    o.rewards.push(1.0);
    match buf.push_batch(o.view()).unwrap_err() {
        ReplayError::LengthMismatch { field, n, .. } => assert_eq!((field, n), ("obs", 4)),
        other => panic!("{other:?}"),
    }
    let msg = {
        let mut o = good();
        o.obs.pop();
        buf.push_batch(o.view()).unwrap_err().to_string()
    };
    assert!(
        msg.contains("obs") && msg.contains("12") && msg.contains("11"),
        "{msg}"
    );

    // Non-finite values in the last transition of the batch: a non-validating implementation
    // would have written the first two already.
    let cases: [(&str, f32, usize); 5] = [
        ("obs", f32::NAN, 9),
        ("actions", f32::NEG_INFINITY, 5),
        ("rewards", f32::NAN, 2),
        ("next_obs", f32::INFINITY, 11),
        ("obs", f32::INFINITY, 8),
    ];
    for (field, bad, index) in cases {
        let mut o = good();
        let (column, width) = match field {
            "obs" => (&mut o.obs, OD),
            "actions" => (&mut o.actions, AD),
            "rewards" => (&mut o.rewards, 1),
            _ => (&mut o.next_obs, OD),
        };
        column[index] = bad;
        let err = buf.push_batch(o.view()).unwrap_err();
        let msg = err.to_string();
        match err {
            ReplayError::NonFinite {
                field: f,
                index: i,
                row,
                value,
            } => {
                assert_eq!((f, i, row), (field, index, index / width));
                assert_eq!(value.is_nan(), bad.is_nan());
                assert!(
                    msg.contains(field) && msg.contains(&index.to_string()),
                    "{msg}"
                );
            }
            other => panic!("expected NonFinite({field}), got {other:?}"),
        }
        assert_eq!(snapshot(&buf), before, "after bad {field}");
    }

    let empty = TransitionColumns::default();
    assert!(matches!(
        buf.push_batch(empty.view()),
        Err(ReplayError::EmptyBatch)
    ));
    // Wrong dimensions through the single push.
    assert!(matches!(
        buf.push(&[1.0; 3], &[0.0; 2], 0.0, &[1.0; 4], false, false),
        Err(ReplayError::LengthMismatch { field: "obs", .. })
    ));
    assert!(matches!(
        buf.push(&[1.0; 4], &[0.0; 3], 0.0, &[1.0; 4], false, false),
        Err(ReplayError::LengthMismatch {
            field: "actions",
            ..
        })
    ));
    assert!(matches!(
        buf.push(&[1.0; 4], &[0.0; 2], f32::NAN, &[1.0; 4], false, false),
        Err(ReplayError::NonFinite {
            field: "rewards",
            ..
        })
    ));
    assert_eq!(snapshot(&buf), before);

    // And a valid batch still goes in afterwards.
    buf.push_batch(good().view()).unwrap();
    assert_eq!(buf.total_inserted(), 14);
    assert_is(&buf.get(7).unwrap(), 102);
}

#[test]
fn terminated_and_truncated_are_kept_apart() {
    let mut buf = ReplayBuffer::new(8, 1, 1).unwrap();
    let flags = [(false, false), (true, false), (false, true), (true, true)];
    for (k, (te, tr)) in flags.into_iter().enumerate() {
        buf.push(&[k as f32], &[0.0], k as f32, &[0.0], te, tr)
            .unwrap();
    }
    let stored: Vec<(bool, bool)> = buf.iter().map(|v| (v.terminated, v.truncated)).collect();
    // Both set is stored as terminated only (termination takes precedence).
    assert_eq!(
        stored,
        [(false, false), (true, false), (false, true), (true, false)]
    );
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let batch = buf.sample(2000, &mut rng).unwrap();
    let mut seen = [false; 4];
    for b in 0..batch.size {
        let k = batch.rewards[b] as usize;
        seen[k] = true;
        let (te, tr) = stored[k];
        assert_eq!(batch.terminated[b], if te { 1.0 } else { 0.0 });
        assert_eq!(batch.truncated[b], if tr { 1.0 } else { 0.0 });
        assert_eq!(batch.obs[b], k as f32);
    }
    assert_eq!(seen, [true; 4]);
}

// ---------------------------------------------------------------------------------------------
// Sampling

#[test]
fn samples_are_stored_rows_only() {
    let mut buf = ReplayBuffer::new(50, OD, AD).unwrap();
    for start in (0..130).step_by(13) {
        buf.push_batch(make(start..start + 13, OD, AD).view())
            .unwrap();
    }
    assert_eq!((buf.len(), buf.total_inserted()), (50, 130));
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut batch = Batch::new(256, OD, AD);
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..20 {
        buf.sample_into(&mut batch, &mut rng).unwrap();
        for b in 0..batch.size {
            let k = decode_row(&batch, b);
            assert!(
                (80..130).contains(&k),
                "sampled overwritten or unwritten {k}"
            );
            seen.insert(k);
        }
    }
    assert_eq!(seen.len(), 50, "5120 samples should hit all 50 rows");

    // Not full: slots beyond len are never sampled.
    let part = filled(50, 0..7);
    let batch = part.sample(1000, &mut rng).unwrap();
    for b in 0..batch.size {
        assert!(decode_row(&batch, b) < 7);
    }
}

fn chi_square(counts: &[u64]) -> f64 {
    let total: u64 = counts.iter().sum();
    let expected = total as f64 / counts.len() as f64;
    counts
        .iter()
        .map(|&c| (c as f64 - expected).powi(2) / expected)
        .sum()
}

#[test]
fn sampling_is_uniform() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    // Full and wrapped (cursor 5), and partly filled.
    for (cap, range, lo) in [(10usize, 0..25u64, 15u64), (10, 0..7, 0)] {
        let buf = filled(cap, range.clone());
        let n = buf.len();
        let mut counts = vec![0u64; n];
        let mut batch = Batch::new(1000, OD, AD);
        for _ in 0..200 {
            buf.sample_into(&mut batch, &mut rng).unwrap();
            for &r in &batch.rewards {
                counts[(r as u64 - lo) as usize] += 1;
            }
        }
        let chi2 = chi_square(&counts);
        // df = n - 1 <= 9: the 0.1% critical value is 27.9; a sampler that never hits one row
        // scores ~20000 here.
        assert!(chi2 < 30.0, "chi-square {chi2} for counts {counts:?}");
    }
}

#[test]
fn sampling_is_reproducible_and_checks_its_arguments() {
    let buf = filled(20, 0..33);
    let a = buf.sample(64, &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
    let mut b = Batch::new(64, OD, AD);
    buf.sample_into(&mut b, &mut ChaCha8Rng::seed_from_u64(5))
        .unwrap();
    assert_eq!(a, b);
    let c = buf.sample(64, &mut ChaCha8Rng::seed_from_u64(6)).unwrap();
    assert_ne!(a, c);

    // A batch whose size was changed is resized.
    b.size = 10;
    buf.sample_into(&mut b, &mut ChaCha8Rng::seed_from_u64(5))
        .unwrap();
    assert_eq!(
        (b.obs.len(), b.actions.len(), b.rewards.len()),
        (40, 20, 10)
    );
    assert_eq!(b.rewards[..], a.rewards[..10]);

    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let empty = ReplayBuffer::new(20, OD, AD).unwrap();
    assert!(matches!(
        empty.sample(8, &mut rng),
        Err(ReplayError::EmptyBuffer)
    ));
    assert!(matches!(
        buf.sample(0, &mut rng),
        Err(ReplayError::ZeroSize { what: "batch size" })
    ));
    let mut wrong = Batch::new(8, OD + 1, AD);
    assert!(matches!(
        buf.sample_into(&mut wrong, &mut rng),
        Err(ReplayError::BatchShape {
            field: "obs_dim",
            expected: 4,
            got: 5
        })
    ));
    let mut wrong = Batch::new(8, OD, AD + 1);
    assert!(matches!(
        buf.sample_into(&mut wrong, &mut rng),
        Err(ReplayError::BatchShape {
            field: "act_dim",
            ..
        })
    ));
    // Works through a trait object too.
    let dyn_rng: &mut dyn rand::RngCore = &mut rng;
    buf.sample(4, dyn_rng).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Persistence

fn assert_same(a: &ReplayBuffer, b: &ReplayBuffer) {
    assert_eq!(a.capacity(), b.capacity());
    assert_eq!(a.obs_dim(), b.obs_dim());
    assert_eq!(a.act_dim(), b.act_dim());
    assert_eq!(snapshot(a), snapshot(b));
}

fn file_in(dir: &tempfile::TempDir, name: &str) -> PathBuf {
    dir.path().join(name)
}

#[test]
fn save_load_round_trip_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    for (cap, range) in [(16usize, 0..37u64), (16, 0..9), (16, 0..16), (16, 0..0)] {
        let path = file_in(&dir, &format!("buf-{}-{}.rpl", cap, range.end));
        let mut orig = ReplayBuffer::new(cap, OD, AD).unwrap();
        if !range.is_empty() {
            orig.push_batch(make(range.clone(), OD, AD).view()).unwrap();
        }
        orig.save(&path).unwrap();
        let len = fs_len(&path);
        assert_eq!(
            len,
            (HEADER_LEN + orig.len() * orig.bytes_per_transition() + 4) as u64
        );
        let mut back = ReplayBuffer::load(&path).unwrap();
        assert_same(&orig, &back);
        assert_eq!(back.total_inserted(), range.end);
        assert_eq!(back.cursor(), range.end as usize % cap);
        if !orig.is_empty() {
            for seed in 0..3 {
                let a = orig
                    .sample(100, &mut ChaCha8Rng::seed_from_u64(seed))
                    .unwrap();
                let b = back
                    .sample(100, &mut ChaCha8Rng::seed_from_u64(seed))
                    .unwrap();
                assert_eq!(a, b);
            }
        }
        // Later pushes overwrite the same slots in both.
        for chunk in [3u64, 11, 20] {
            let start = orig.total_inserted() + 1000;
            let more = make(start..start + chunk, OD, AD);
            orig.push_batch(more.view()).unwrap();
            back.push_batch(more.view()).unwrap();
            assert_same(&orig, &back);
        }
    }
    // Saving over an existing checkpoint replaces it, and no temporary file is left behind.
    let path = file_in(&dir, "replace.rpl");
    filled(8, 0..3).save(&path).unwrap();
    let newer = filled(8, 0..20);
    newer.save(&path).unwrap();
    assert_same(&newer, &ReplayBuffer::load(&path).unwrap());
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| n.ends_with(".rpl")), "{names:?}");
}

/// A paced save (written behind in chunks, at a rate) writes the same file as a plain one; the
/// buffer spans more than one write-behind chunk.
#[test]
fn a_paced_save_writes_the_same_file_as_a_plain_one() {
    let dir = tempfile::tempdir().unwrap();
    let rows = 40_000u64;
    let mut buf = ReplayBuffer::new(rows as usize, 44, 2).unwrap();
    buf.push_batch(make(0..rows, 44, 2).view()).unwrap();
    assert!((buf.len() * buf.bytes_per_transition()) as u64 > acrnav_replay::pace::CHUNK);
    let (plain, paced) = (file_in(&dir, "plain.rpl"), file_in(&dir, "paced.rpl"));
    buf.save(&plain).unwrap();
    buf.save_paced(&paced, Some(2e9)).unwrap();
    assert_eq!(
        std::fs::read(&plain).unwrap(),
        std::fs::read(&paced).unwrap()
    );
    assert_same(&buf, &ReplayBuffer::load(&paced).unwrap());
}

#[test]
fn save_into_a_missing_directory_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no").join("such").join("buf.rpl");
    let err = filled(8, 0..3).save(&path).unwrap_err();
    assert!(matches!(err, ReplayError::Io { .. }), "{err:?}");
}

fn fs_len(path: &Path) -> u64 {
    std::fs::metadata(path).unwrap().len()
}

/// Writes a modified copy of a good checkpoint and loads it.
fn load_modified(
    dir: &tempfile::TempDir,
    good: &[u8],
    name: &str,
    edit: impl FnOnce(&mut Vec<u8>),
) -> (PathBuf, ReplayError) {
    let mut bytes = good.to_vec();
    edit(&mut bytes);
    let path = file_in(dir, name);
    std::fs::write(&path, &bytes).unwrap();
    let err = ReplayBuffer::load(&path).expect_err(name);
    assert!(
        err.to_string().contains(&path.display().to_string()),
        "error should name the path: {err}"
    );
    (path, err)
}

fn reseal_header(bytes: &mut [u8]) {
    let crc = crc32fast::hash(&bytes[..60]);
    bytes[60..64].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn damaged_files_are_rejected_with_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let good_path = file_in(&dir, "good.rpl");
    filled(16, 0..37).save(&good_path).unwrap();
    let good = std::fs::read(&good_path).unwrap();
    let total = good.len() as u64;

    let (_, e) = load_modified(&dir, &good, "magic", |b| b[0] = b'X');
    assert!(
        matches!(e, ReplayError::BadMagic { found, .. } if found[0] == b'X'),
        "{e:?}"
    );
    let (_, e) = load_modified(&dir, &good, "text", |b| {
        *b = b"hello, this is not a replay buffer at all, not even close to one.".to_vec()
    });
    assert!(matches!(e, ReplayError::BadMagic { .. }), "{e:?}");
    let (_, e) = load_modified(&dir, &good, "short-text", |b| *b = b"hi".to_vec());
    assert!(matches!(e, ReplayError::BadMagic { .. }), "{e:?}");

    let (_, e) = load_modified(&dir, &good, "version", |b| {
        b[8..12].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes())
    });
    assert!(
        matches!(e, ReplayError::UnsupportedVersion { found, supported, .. } if found == FORMAT_VERSION + 1 && supported == FORMAT_VERSION),
        "{e:?}"
    );

    for (name, keep) in [("empty", 0usize), ("magic-only", 8), ("half-header", 40)] {
        let (_, e) = load_modified(&dir, &good, name, |b| b.truncate(keep));
        assert!(
            matches!(e, ReplayError::Truncated { section: "header", actual, .. } if actual == keep as u64),
            "{name}: {e:?}"
        );
    }
    for (name, keep) in [
        ("no-payload", HEADER_LEN as u64),
        ("half-payload", total / 2),
        ("no-trailer", total - 4),
        ("one-short", total - 1),
    ] {
        let (_, e) = load_modified(&dir, &good, name, |b| b.truncate(keep as usize));
        assert!(
            matches!(e, ReplayError::Truncated { section: "payload", expected, actual, .. } if expected == total && actual == keep),
            "{name}: {e:?}"
        );
    }
    let (_, e) = load_modified(&dir, &good, "trailing", |b| b.extend_from_slice(&[0; 3]));
    assert!(
        matches!(&e, ReplayError::Corrupt { reason, .. } if reason.contains("trailing")),
        "{e:?}"
    );

    // A flipped bit in the header (capacity) or the payload.
    let (_, e) = load_modified(&dir, &good, "header-bit", |b| b[13] ^= 0x10);
    assert!(
        matches!(&e, ReplayError::Corrupt { reason, .. } if reason.contains("header checksum")),
        "{e:?}"
    );
    for offset in [HEADER_LEN, HEADER_LEN + 500, good.len() - 5, good.len() - 1] {
        let (_, e) = load_modified(&dir, &good, "payload-bit", |b| b[offset] ^= 0x01);
        assert!(
            matches!(&e, ReplayError::Corrupt { reason, .. } if reason.contains("payload checksum")),
            "offset {offset}: {e:?}"
        );
    }

    // Headers with a valid checksum but inconsistent fields.
    let set = |b: &mut Vec<u8>, field: usize, v: u64| {
        b[12 + 8 * field..20 + 8 * field].copy_from_slice(&v.to_le_bytes());
        reseal_header(b);
    };
    let inconsistent: [(&str, usize, u64, &str); 5] = [
        ("zero-capacity", 0, 0, "capacity is 0"),
        ("zero-obs-dim", 1, 0, "obs_dim is 0"),
        ("bad-len", 3, 15, "len"),
        ("bad-cursor", 4, 6, "cursor"),
        ("bad-total", 5, 38, "cursor"),
    ];
    for (name, field, v, needle) in inconsistent {
        let (_, e) = load_modified(&dir, &good, name, |b| set(b, field, v));
        assert!(
            matches!(&e, ReplayError::Corrupt { reason, .. } if reason.contains(needle)),
            "{name}: {e:?}"
        );
    }
    // A consistent header describing a different act_dim no longer matches the file size.
    let (_, e) = load_modified(&dir, &good, "other-dims", |b| set(b, 2, 3));
    assert!(
        matches!(
            e,
            ReplayError::Truncated {
                section: "payload",
                ..
            }
        ),
        "{e:?}"
    );

    // A NaN written with a valid checksum (e.g. by a buggy writer) is caught too.
    let (_, e) = load_modified(&dir, &good, "nan", |b| {
        b[HEADER_LEN..HEADER_LEN + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        let end = b.len() - 4;
        let crc = crc32fast::hash(&b[HEADER_LEN..end]);
        b[end..].copy_from_slice(&crc.to_le_bytes());
    });
    assert!(
        matches!(&e, ReplayError::Corrupt { reason, .. } if reason.contains("non-finite")),
        "{e:?}"
    );

    let missing = file_in(&dir, "missing.rpl");
    assert!(matches!(
        ReplayBuffer::load(&missing),
        Err(ReplayError::Io { .. })
    ));
    // The good file still loads.
    assert_same(&filled(16, 0..37), &ReplayBuffer::load(&good_path).unwrap());
}

// ---------------------------------------------------------------------------------------------
// Property: the buffer holds exactly the last `capacity` transitions.

proptest! {
    #[test]
    fn holds_the_last_capacity_transitions(
        capacity in 1usize..12,
        sizes in proptest::collection::vec(1u64..20, 0..15),
    ) {
        let (od, ad) = (3, 1);
        let mut buf = ReplayBuffer::new(capacity, od, ad).unwrap();
        let mut total = 0u64;
        for n in sizes {
            let inserted = buf.push_batch(make(total..total + n, od, ad).view()).unwrap();
            prop_assert_eq!(inserted as u64, n);
            total += n;
            prop_assert_eq!(buf.len() as u64, total.min(capacity as u64));
            prop_assert_eq!(buf.total_inserted(), total);
            prop_assert_eq!(buf.cursor() as u64, total % capacity as u64);
            let first = total - buf.len() as u64;
            let stored: Vec<u64> = buf.iter().map(|v| v.reward as u64).collect();
            prop_assert_eq!(stored, (first..total).collect::<Vec<_>>());
            for (age, v) in buf.iter().enumerate() {
                assert_is(&v, first + age as u64);
            }
            for s in 0..buf.len() {
                let k = buf.slot(s).unwrap().reward as u64;
                prop_assert_eq!(k % capacity as u64, s as u64);
            }
        }
    }
}
