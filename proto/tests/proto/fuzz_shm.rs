//! Fuzzing of the shared-memory wire format (proptest, so it runs in the stable `cargo test`;
//! cargo-fuzz would need a nightly toolchain and is not part of the setup): a
//! [`ShmBatchHeader`] with arbitrary fields and a payload of arbitrary float bits go through
//! [`ShmScratch::unpack`], the path the replay server's ingest thread takes for every received
//! sample. It must never panic, must agree with an independent oracle (rejecting with the
//! oracle's field and row), and must not allocate at all: its columns are reserved for
//! `max_count` transitions up front, so a hostile `count` cannot make it grow.
//!
//! (The same inputs over real iceoryx2 into a running server: the replay server's
//! `fuzz_shm_ingest` test.)

use acrnav_proto::ValidationError;
use acrnav_proto::shm::{RowLayout, ShmBatchHeader, ShmLimits, ShmScratch};
use proptest::prelude::*;

use crate::alloc;
use crate::common::f32_in;

/// The failure the oracle expects: field and, for row checks, the row.
type Verdict = Result<(), (&'static str, Option<usize>)>;

/// The shared-memory contract, independently of the validator: dims, `0 < count <= max`,
/// payload of exactly `count` rows, then row by row finite obs, action, reward, next obs and
/// flags of exactly 0 or 1.
fn oracle(h: &ShmBatchHeader, rows: &[f32], od: usize, ad: usize, max: usize) -> Verdict {
    if h.obs_dim as usize != od {
        return Err(("obs_dim", None));
    }
    if h.act_dim as usize != ad {
        return Err(("act_dim", None));
    }
    let n = h.count as usize;
    if n == 0 || n > max {
        return Err(("count", None));
    }
    let row_len = 2 * od + ad + 3;
    if rows.len() != n * row_len {
        return Err(("payload", None));
    }
    for (r, row) in rows.chunks(row_len).enumerate() {
        let (obs, rest) = row.split_at(od);
        let (action, rest) = rest.split_at(ad);
        let (reward, rest) = rest.split_at(1);
        let (next_obs, flags) = rest.split_at(od);
        for (field, values) in [
            ("obs", obs),
            ("actions", action),
            ("rewards", reward),
            ("next_obs", next_obs),
        ] {
            if values.iter().any(|x| x.is_nan() || x.is_infinite()) {
                return Err((field, Some(r)));
            }
        }
        for (field, v) in [("terminated", flags[0]), ("truncated", flags[1])] {
            if v != 0.0 && v != 1.0 {
                return Err((field, Some(r)));
            }
        }
    }
    Ok(())
}

/// Unpacks into a scratch made for `(od, ad, max)` and checks the result against the oracle,
/// and that unpacking allocated nothing.
fn check(
    scratch: &mut ShmScratch,
    h: &ShmBatchHeader,
    rows: &[f32],
    od: usize,
    ad: usize,
) -> Result<bool, TestCaseError> {
    let max = scratch.max_count();
    let expected = oracle(h, rows, od, ad, max);
    let layout = RowLayout {
        obs_dim: od,
        act_dim: ad,
    };
    let (verdict, usage) = alloc::measure(|| match scratch.unpack(h, rows) {
        Ok(t) => {
            // Compare the unpacked columns with the rows, in place (no allocation).
            let n = t.len();
            let mut same = n == h.count as usize;
            for (r, row) in rows.chunks(layout.row_len()).enumerate().take(n) {
                same &= t.obs[r * od..(r + 1) * od] == row[..od]
                    && t.actions[r * ad..(r + 1) * ad] == row[od..od + ad]
                    && t.rewards[r].to_bits() == row[layout.reward_at()].to_bits()
                    && t.next_obs[r * od..(r + 1) * od]
                        == row[layout.next_obs_at()..layout.terminated_at()]
                    && t.terminated[r] == (row[layout.terminated_at()] == 1.0)
                    && t.truncated[r] == (row[layout.terminated_at() + 1] == 1.0);
            }
            Ok(same)
        }
        Err(e) => Err(e),
    });
    prop_assert_eq!(
        usage.count,
        0,
        "unpack allocated ({:?}) for header {:?} and {} floats",
        usage,
        h,
        rows.len()
    );
    match (verdict, expected) {
        (Ok(same), Ok(())) => {
            prop_assert!(same, "unpacked columns differ from the rows");
            Ok(true)
        }
        (Err(e), Err((field, row))) => {
            prop_assert_eq!(e.field(), field, "{}", e);
            prop_assert!(
                e.to_string().contains(field),
                "`{}` does not name {}",
                e,
                field
            );
            match (e, row) {
                (ValidationError::NonFinite { row: got, .. }, Some(want))
                | (ValidationError::Flag { row: got, .. }, Some(want)) => {
                    prop_assert_eq!(got, want);
                }
                (ValidationError::NonFinite { .. } | ValidationError::Flag { .. }, None) => {
                    return Err(TestCaseError::fail("a row error where the oracle has none"));
                }
                _ => {}
            }
            Ok(false)
        }
        (got, expected) => Err(TestCaseError::fail(format!(
            "unpack gave {got:?}, oracle {expected:?} for {h:?} and {} floats",
            rows.len()
        ))),
    }
}

fn header() -> impl Strategy<Value = ShmBatchHeader> {
    let small_or_any = || prop_oneof![4 => 0u32..=8, 1 => any::<u32>()];
    let count = prop_oneof![3 => 0u32..=20, 1 => Just(u32::MAX), 1 => any::<u32>()];
    (
        (small_or_any(), small_or_any(), count, any::<u32>()),
        (any::<u64>(), any::<u64>()),
        (any::<u32>(), any::<u32>(), any::<u32>(), any::<u32>()),
        any::<f64>(),
    )
        .prop_map(
            |((obs_dim, act_dim, count, actor_index), (policy_version, seq), eps, sum)| {
                ShmBatchHeader {
                    obs_dim,
                    act_dim,
                    count,
                    actor_index,
                    policy_version,
                    seq,
                    episodes_success: eps.0,
                    episodes_collision: eps.1,
                    episodes_timeout: eps.2,
                    episodes_spinning: eps.3,
                    episode_return_sum: sum,
                }
            },
        )
}

/// Float bits of any kind: NaNs, infinities, subnormals, flags' 0/1 and near misses.
fn float() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => f32_in(-100.0, 100.0),
        2 => prop_oneof![Just(0.0f32), Just(1.0f32), Just(-0.0f32)],
        1 => any::<u32>().prop_map(f32::from_bits),
        1 => prop_oneof![
            Just(f32::NAN),
            Just(f32::INFINITY),
            Just(f32::NEG_INFINITY),
            Just(0.5f32),
            Just(1.0 + f32::EPSILON),
            Just(-1.0f32),
            Just(2.0f32),
        ],
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Arbitrary header fields and payload floats: refused or accepted as the oracle says,
    /// without panicking or allocating.
    #[test]
    fn arbitrary_headers_and_payloads(
        mut h in header(),
        mut rows in prop::collection::vec(float(), 0..200),
        (od, ad, max) in prop_oneof![
            Just((3usize, 2usize, 16usize)),
            Just((1, 1, 4)),
            Just((5, 3, 1)),
        ],
        (aligned, fit) in (prop::bool::weighted(0.7), prop::bool::weighted(0.7)),
    ) {
        // Mostly headers whose dimensions match and payloads whose length fits the count, so
        // that the row checks are reached, not just the header checks.
        if aligned {
            h.obs_dim = od as u32;
            h.act_dim = ad as u32;
        }
        if fit {
            let want = (h.count as usize).saturating_mul(2 * od + ad + 3).min(300);
            let fill: Vec<f32> = rows.iter().copied().cycle().take(want).collect();
            rows = if fill.len() == want { fill } else { vec![0.0; want] };
        }
        let mut scratch = ShmScratch::new(od, ad, max);
        check(&mut scratch, &h, &rows, od, ad)?;
    }

    /// Valid batches (header and packed rows that agree), then mutated: one header field set to
    /// anything, the payload cut or extended, a float or flag at a random position replaced.
    /// The scratch is reused across the batches, as the ingest thread reuses it.
    #[test]
    fn mutated_valid_batches(
        (od, ad, max) in prop_oneof![Just((3usize, 2usize, 16usize)), Just((44, 2, 8))],
        batches in prop::collection::vec(
            (
                1usize..=16,
                prop::collection::vec(f32_in(-50.0, 50.0), 16 * 93),
                prop::collection::vec(any::<bool>(), 32),
                0usize..6,
                any::<u32>(),
                -3i32..=3,
                any::<prop::sample::Index>(),
                float(),
            ),
            1..6,
        ),
    ) {
        let layout = RowLayout { obs_dim: od, act_dim: ad };
        let row_len = layout.row_len();
        let mut scratch = ShmScratch::new(od, ad, max);
        for (n, values, flags, which, value, resize, at, poison) in batches {
            let n = n.min(max);
            let mut rows: Vec<f32> = values[..n * row_len].to_vec();
            for r in 0..n {
                let at = r * row_len + layout.terminated_at();
                rows[at] = f32::from(u8::from(flags[2 * r % 32]));
                rows[at + 1] = f32::from(u8::from(flags[(2 * r + 1) % 32]));
            }
            let mut h = ShmBatchHeader {
                obs_dim: od as u32,
                act_dim: ad as u32,
                count: n as u32,
                seq: 1,
                ..ShmBatchHeader::default()
            };
            prop_assert!(check(&mut scratch, &h, &rows, od, ad)?, "the unmutated batch is valid");
            match which {
                0 => h.obs_dim = value,
                1 => h.act_dim = value,
                2 => h.count = value,
                3 => {
                    // By `resize` floats or `resize` whole rows.
                    let step = if value % 2 == 0 { 1 } else { row_len as i64 };
                    let len = (rows.len() as i64 + i64::from(resize) * step).max(0);
                    rows.resize(len as usize, 0.0);
                }
                4 => {
                    let i = at.index(rows.len());
                    rows[i] = poison;
                }
                // Header fields the ingest only counts: anything goes, the batch stays valid.
                _ => {
                    h.episodes_success = value;
                    h.episodes_collision = value;
                    h.episodes_timeout = u32::MAX;
                    h.episode_return_sum = f64::from(poison);
                }
            }
            check(&mut scratch, &h, &rows, od, ad)?;
        }
    }

    /// Any limits: `validate` refuses the unusable ones by field and never panics, and the
    /// port counts of accepted ones do not overflow.
    #[test]
    fn limits_validate_without_panicking(
        max_actors in prop_oneof![0usize..100, Just(65_536usize), Just(usize::MAX), any::<usize>()],
        spare_ports in prop_oneof![0usize..4, Just(usize::MAX), any::<usize>()],
        transitions_buffer in prop_oneof![0usize..4, any::<usize>()],
        policy_max_bytes in prop_oneof![0usize..4, any::<usize>()],
    ) {
        let limits = ShmLimits { max_actors, spare_ports, transitions_buffer, policy_max_bytes };
        match limits.validate() {
            Ok(()) => {
                prop_assert!(max_actors > 0 && transitions_buffer > 0 && policy_max_bytes > 0);
                prop_assert!(max_actors + spare_ports <= 1 << 16);
                prop_assert_eq!(limits.actor_ports(), max_actors + spare_ports);
                prop_assert_eq!(limits.single_ports(), 1 + spare_ports);
                prop_assert_eq!(limits.max_nodes(), max_actors + 2 * spare_ports + 1);
            }
            Err(e) => {
                let text = e.to_string();
                let fields = ["max_actors", "transitions_buffer", "policy_max_bytes"];
                prop_assert!(fields.iter().any(|f| text.contains(f)), "{}", text);
            }
        }
    }
}

/// The header a hostile publisher could write at its worst: the largest count with a payload
/// of a single row. Refused by length, nothing allocated.
#[test]
fn a_hostile_count_is_refused_without_allocating() {
    let mut scratch = ShmScratch::new(3, 2, 64);
    let h = ShmBatchHeader {
        obs_dim: 3,
        act_dim: 2,
        count: u32::MAX,
        ..ShmBatchHeader::default()
    };
    let rows = [0.0f32; 11];
    let (e, usage) = alloc::measure(|| scratch.unpack(&h, &rows).map(|t| t.len()));
    assert_eq!(usage.count, 0);
    assert_eq!(e.unwrap_err().field(), "count");
    let h = ShmBatchHeader { count: 64, ..h };
    let (e, usage) = alloc::measure(|| scratch.unpack(&h, &rows).map(|t| t.len()));
    assert_eq!(usage.count, 0);
    let e = e.unwrap_err();
    assert_eq!(e.field(), "payload");
    assert!(e.to_string().contains("704"), "{e}"); // 64 rows of 11 floats expected
}
