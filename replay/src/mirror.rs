//! A shadow copy of a live buffer, brought up to date a bounded number of rows at a time, so a
//! checkpoint can copy a buffer that others keep writing without holding its lock for the whole
//! copy, and write the copy to disk without holding it at all.
//!
//! Rows are named by their global insertion index `g` (`0..total_inserted`); row `g` lives in
//! slot `g % capacity` of the source and of the mirror alike.
//!
//! **Invariant** (`mirrored` = the global index up to which rows have been copied): for every
//! `g` in `[mirrored - capacity, mirrored)` that the source still held when it was copied, the
//! mirror's slot `g % capacity` holds row `g`. A call to [`Mirror::catch_up`] copies the rows
//! `[max(mirrored, oldest), …)` the source holds now (`oldest = total_inserted - len`), at most
//! `max_rows` of them; rows the source overwrote before they were copied are skipped, never
//! copied from their new contents under the old index. When `mirrored` reaches the source's
//! `total_inserted` inside one call (under the caller's lock), the mirror's ring fields are set
//! from the source's and the mirror equals the source at that moment, row for row: what
//! [`ReplayBuffer::save`] then writes from the mirror is the file the source would have written.
//!
//! Between calls the source may keep inserting; as long as the copy outpaces insertion (a memcpy
//! of `max_rows` rows against a network's insert rate) the mirror converges, and every lock hold
//! is bounded by `max_rows` rows. The mirror persists between checkpoints, so a later checkpoint
//! copies only what was inserted since.

use crate::buffer::ReplayBuffer;
use crate::error::ReplayError;

/// A shadow copy of a [`ReplayBuffer`] of the same shape (see the module doc).
#[derive(Debug, Clone)]
pub struct Mirror {
    buffer: ReplayBuffer,
    mirrored: u64,
}

impl Mirror {
    /// An empty mirror for buffers shaped like `like` (its storage is allocated lazily: zeroed
    /// pages stay unbacked until rows are copied in).
    pub fn new(like: &ReplayBuffer) -> Result<Self, ReplayError> {
        Ok(Self {
            buffer: ReplayBuffer::new(like.capacity, like.obs_dim, like.act_dim)?,
            mirrored: 0,
        })
    }

    /// Copies at most `max_rows` (at least 1) of the rows `src` holds that the mirror lacks;
    /// returns true when the mirror now equals `src` (ring fields included). `src` must have the
    /// mirror's shape and never go back in `total_inserted`.
    pub fn catch_up(&mut self, src: &ReplayBuffer, max_rows: usize) -> bool {
        let dst = &mut self.buffer;
        debug_assert_eq!(
            (dst.capacity, dst.obs_dim, dst.act_dim),
            (src.capacity, src.obs_dim, src.act_dim),
            "a mirror copies one shape of buffer"
        );
        debug_assert!(src.total_inserted >= self.mirrored, "the source went back");
        let total = src.total_inserted;
        let oldest = total - src.len as u64;
        let mut g = self.mirrored.max(oldest);
        let end = total.min(g.saturating_add(max_rows.max(1) as u64));
        let cap = src.capacity;
        let (od, ad) = (src.obs_dim, src.act_dim);
        while g < end {
            let slot = (g % cap as u64) as usize;
            let k = ((end - g) as usize).min(cap - slot);
            let rows = slot..slot + k;
            dst.obs[rows.start * od..rows.end * od]
                .copy_from_slice(&src.obs[rows.start * od..rows.end * od]);
            dst.next_obs[rows.start * od..rows.end * od]
                .copy_from_slice(&src.next_obs[rows.start * od..rows.end * od]);
            dst.actions[rows.start * ad..rows.end * ad]
                .copy_from_slice(&src.actions[rows.start * ad..rows.end * ad]);
            dst.rewards[rows.clone()].copy_from_slice(&src.rewards[rows.clone()]);
            dst.terminated[rows.clone()].copy_from_slice(&src.terminated[rows.clone()]);
            dst.truncated[rows.clone()].copy_from_slice(&src.truncated[rows]);
            g += k as u64;
        }
        self.mirrored = g;
        if g < total {
            return false;
        }
        dst.len = src.len;
        dst.cursor = src.cursor;
        dst.total_inserted = src.total_inserted;
        true
    }

    /// The copy: equal to the source as of the last [`catch_up`](Self::catch_up) that returned
    /// true.
    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// Rows copied so far, as a global insertion index.
    pub fn mirrored(&self) -> u64 {
        self.mirrored
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TransitionsRef;

    fn push(buf: &mut ReplayBuffer, first: u32, n: usize) {
        let v: Vec<f32> = (0..n).map(|i| (first as usize + i) as f32).collect();
        let obs: Vec<f32> = v.iter().flat_map(|&x| [x, -x]).collect();
        let flags: Vec<bool> = (0..n)
            .map(|i| (first as usize + i).is_multiple_of(3))
            .collect();
        buf.push_batch(TransitionsRef {
            obs: &obs,
            actions: &v,
            rewards: &v,
            next_obs: &obs,
            terminated: &flags,
            truncated: &vec![false; n],
        })
        .expect("valid rows");
    }

    fn same(a: &ReplayBuffer, b: &ReplayBuffer) {
        assert_eq!(
            (a.len, a.cursor, a.total_inserted),
            (b.len, b.cursor, b.total_inserted)
        );
        let n = a.len;
        assert_eq!(a.obs[..n * a.obs_dim], b.obs[..n * b.obs_dim]);
        assert_eq!(a.actions[..n], b.actions[..n]);
        assert_eq!(a.rewards[..n], b.rewards[..n]);
        assert_eq!(a.next_obs[..n * a.obs_dim], b.next_obs[..n * b.obs_dim]);
        assert_eq!(a.terminated[..n], b.terminated[..n]);
        assert_eq!(a.truncated[..n], b.truncated[..n]);
    }

    /// Inserts between bounded copies, wrapping the ring several times, with copies both faster
    /// and (for a while) slower than insertion: whenever a call reports completion, the mirror is
    /// the source.
    #[test]
    fn converges_to_the_source_while_it_is_written() {
        for (cap, chunk, batch) in [(10, 3, 2), (10, 4, 7), (7, 1, 1), (16, 20, 30), (5, 100, 3)] {
            let mut src = ReplayBuffer::new(cap, 2, 1).expect("buffer");
            let mut m = Mirror::new(&src).expect("mirror");
            assert!(
                m.catch_up(&src, chunk),
                "an empty source is mirrored at once"
            );
            let mut next = 0u32;
            let mut completions = 0;
            for round in 0..200 {
                // Insertion outpaces copying in rounds 50-70, so some rows are overwritten
                // before they are copied; the mirror must skip them, not mirror garbage.
                let burst = if (50..70).contains(&round) {
                    batch * 3
                } else {
                    batch
                };
                if round % 2 == 0 {
                    push(&mut src, next, burst);
                    next += burst as u32;
                }
                if m.catch_up(&src, chunk) {
                    same(m.buffer(), &src);
                    completions += 1;
                }
            }
            while !m.catch_up(&src, chunk) {}
            same(m.buffer(), &src);
            assert!(
                completions > 0,
                "cap {cap} chunk {chunk}: completed along the way"
            );
        }
    }

    /// A later checkpoint copies only what was inserted since the last one.
    #[test]
    fn copies_only_new_rows() {
        let mut src = ReplayBuffer::new(100, 2, 1).expect("buffer");
        let mut m = Mirror::new(&src).expect("mirror");
        push(&mut src, 0, 60);
        while !m.catch_up(&src, 16) {}
        push(&mut src, 60, 5);
        assert!(m.catch_up(&src, 5), "five new rows fit in one call of five");
        assert_eq!(m.mirrored(), 65);
        same(m.buffer(), &src);
    }
}
