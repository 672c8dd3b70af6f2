//! The shared noise table of the evolution strategies: `len` standard normals (f32) made
//! from one seed, as Salimans et al. (2017) and the Deep GA's repository share theirs
//! (`SharedNoiseTable`: 250 million floats from seed 123). A perturbation is a slice of
//! the table at an offset drawn from the run's seeds, so a worker needs only the offset,
//! and the ES update reads the same slices back instead of regenerating them.
//!
//! Why a table and not the GA's per-seed generator (`mutate`): the update sums N/2
//! perturbations of every parameter. Regenerating them costs one Gaussian draw per
//! parameter and pair (about 4 x 10^9 for population 5000 on the Large net), while
//! reading a table slice costs a load; and a slice can be read from any parameter on,
//! so the update parallelises over parameter blocks with a fixed summation order (the
//! same bits on any thread count). The table is made in chunks of 2^20 draws, chunk `c`
//! from `derive(seed, [NOISE, c])`, so it is the same on every machine and thread
//! count; a process keeps one table per (seed, length) it was asked for.
use crate::seed::{derive, tags};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use std::sync::{Arc, Mutex, OnceLock};

/// Draws per chunk of the table.
const CHUNK: usize = 1 << 20;

/// A table of standard normals made from a seed.
pub struct NoiseTable {
    seed: u64,
    data: Vec<f32>,
}

impl std::fmt::Debug for NoiseTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NoiseTable")
            .field("seed", &self.seed)
            .field("len", &self.data.len())
            .finish()
    }
}

impl NoiseTable {
    /// `len` standard normals from `seed` (in parallel; the bits do not depend on the
    /// thread count).
    pub fn new(seed: u64, len: usize) -> Self {
        let mut data = vec![0f32; len];
        data.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, chunk)| {
                let mut rng =
                    Xoshiro256PlusPlus::seed_from_u64(derive(seed, &[tags::NOISE, c as u64]));
                for x in chunk.iter_mut() {
                    *x = StandardNormal.sample(&mut rng);
                }
            });
        Self { seed, data }
    }

    /// The process's table for `(seed, len)`, made on first use. One table is kept (the
    /// last asked for): a worker serving runs of one noise table builds it once.
    pub fn shared(seed: u64, len: usize) -> Arc<Self> {
        static TABLE: OnceLock<Mutex<Option<Arc<NoiseTable>>>> = OnceLock::new();
        let cell = TABLE.get_or_init(|| Mutex::new(None));
        let mut held = cell.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(t) = held.as_ref() {
            if t.seed == seed && t.data.len() == len {
                return t.clone();
            }
        }
        // Drop the old table before making the new one: two would double the memory.
        *held = None;
        let t = Arc::new(Self::new(seed, len));
        *held = Some(t.clone());
        t
    }

    pub fn len(&self) -> usize {
        self.data.len()
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The whole table.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// Bytes the table holds.
    pub fn bytes(&self) -> usize {
        self.data.len() * 4
    }

    /// The `n` draws from `offset` on. Panics when they run past the table (offsets come
    /// from [`NoiseTable::offset`], which keeps them inside).
    pub fn slice(&self, offset: usize, n: usize) -> &[f32] {
        &self.data[offset..offset + n]
    }

    /// The offset a 64-bit draw picks for a perturbation of `n` parameters: uniform over
    /// the `len - n + 1` starts whose slice fits (as the repo's `sample_index`), up to
    /// the modulo's bias of at most `len / 2^64`.
    pub fn offset(&self, draw: u64, n: usize) -> usize {
        let starts = self.data.len().saturating_sub(n) as u64 + 1;
        (draw % starts) as usize
    }
}

/// `out[i] = base[i] + sigma * noise[i]`, in f32 (a negative `sigma` gives the mirrored
/// perturbation: `sigma * z` negated exactly, so `(pos + neg) / 2` is the base up to one
/// rounding of each sum).
pub fn perturb(base: &[f32], noise: &[f32], sigma: f32, out: &mut [f32]) {
    assert_eq!(
        base.len(),
        out.len(),
        "perturb: base and output lengths differ"
    );
    assert_eq!(
        noise.len(),
        out.len(),
        "perturb: noise and output lengths differ"
    );
    for ((o, &b), &z) in out.iter_mut().zip(base).zip(noise) {
        *o = b + sigma * z;
    }
}

/// Parameters per block of [`weighted_sum`]: its accumulators (f64) stay in the L1 cache
/// while every pair's slice of the block streams past. The block size never changes a
/// bit of the result.
pub const BLOCK: usize = 2048;

/// Pairs [`weighted_sum`] adds per pass over a block's accumulators.
const GROUP: usize = 16;

/// `out[j - range.start] = (sum_p weights[p] * table[offsets[p] + j]) / count` for each
/// `j` of `range`: a weighted sum of table slices, the evolution strategies' gradient
/// estimate over some of the parameters (`ga::es::gradient` is the whole range).
///
/// Exactness: each product `weights[p] * table[..]` is exact in f64 (two f32 factors),
/// the sum runs over the pairs in index order (pair 0 first) in f64, and the quotient by
/// `count` is rounded to f32 once. Each parameter's value depends on nothing but its own
/// column of the slices, so any cut of the parameters into ranges (threads, cluster
/// workers) gives the same bits. `parallel` splits the range into [`BLOCK`]s on rayon's
/// pool; otherwise the blocks run on the calling thread.
///
/// Panics when `weights` and `offsets` differ in length or a slice runs past the table.
pub fn weighted_sum(
    table: &[f32],
    offsets: &[usize],
    weights: &[f32],
    range: std::ops::Range<usize>,
    count: usize,
    parallel: bool,
) -> Vec<f32> {
    assert_eq!(
        offsets.len(),
        weights.len(),
        "weighted_sum: {} offsets for {} pair weights",
        offsets.len(),
        weights.len()
    );
    for &o in offsets {
        assert!(
            o.checked_add(range.end)
                .is_some_and(|end| end <= table.len()),
            "weighted_sum: offset {o} + {} parameters runs past the noise table ({})",
            range.end,
            table.len()
        );
    }
    let count = count as f64;
    let j0 = range.start;
    let mut out = vec![0f32; range.len()];
    let block = |(b, out): (usize, &mut [f32])| {
        let start = j0 + b * BLOCK;
        let len = out.len();
        let mut acc = [0f64; BLOCK];
        let acc = &mut acc[..len];
        // GROUP pairs per pass over the accumulators: each parameter still adds the pairs
        // one at a time in index order (the same bits as one pair per pass), with a
        // GROUP-th of the accumulator traffic and GROUP streams for the prefetcher
        // (3.5x faster than one pair per pass in `deepga bench --es-only`).
        let mut pairs = offsets.chunks_exact(GROUP).zip(weights.chunks_exact(GROUP));
        for (os, ws) in &mut pairs {
            let src: [&[f32]; GROUP] =
                std::array::from_fn(|q| &table[os[q] + start..os[q] + start + len]);
            let w: [f64; GROUP] = std::array::from_fn(|q| f64::from(ws[q]));
            for (j, a) in acc.iter_mut().enumerate() {
                let mut s = *a;
                for q in 0..GROUP {
                    s += w[q] * f64::from(src[q][j]);
                }
                *a = s;
            }
        }
        let rest = offsets.len() - offsets.len() % GROUP;
        for (&o, &w) in offsets[rest..].iter().zip(&weights[rest..]) {
            let w = f64::from(w);
            let src = &table[o + start..o + start + len];
            for (a, &z) in acc.iter_mut().zip(src) {
                *a += w * f64::from(z);
            }
        }
        for (y, &a) in out.iter_mut().zip(acc.iter()) {
            *y = (a / count) as f32;
        }
    };
    if parallel {
        out.par_chunks_mut(BLOCK).enumerate().for_each(block);
    } else {
        out.chunks_mut(BLOCK).enumerate().for_each(block);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_the_same_on_any_thread_count_and_normal() {
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let n = 3 * CHUNK + 17;
        let a = one.install(|| NoiseTable::new(5, n));
        let b = three.install(|| NoiseTable::new(5, n));
        assert_eq!(a.data, b.data);
        let mean = a.data.iter().map(|&x| x as f64).sum::<f64>() / n as f64;
        let var = a
            .data
            .iter()
            .map(|&x| (x as f64 - mean).powi(2))
            .sum::<f64>()
            / n as f64;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.01,
            "{mean} {var}"
        );
        assert_ne!(NoiseTable::new(6, 100).data, a.data[..100]);
    }

    #[test]
    fn a_weighted_sum_is_the_same_bits_over_any_cut_of_its_range() {
        let table: Vec<f32> = (0..60_000)
            .map(|i| ((i * 7919) % 1000) as f32 / 333.0 - 1.5)
            .collect();
        let pairs = 2 * GROUP + 5;
        let n = 2 * BLOCK + 77;
        let offsets: Vec<usize> = (0..pairs).map(|p| p * 1013 % 40_000).collect();
        let weights: Vec<f32> = (0..pairs).map(|p| (p as f32 - 9.5) / 21.0).collect();
        let whole = weighted_sum(&table, &offsets, &weights, 0..n, 2 * pairs, true);
        // One pair at a time, in index order, in f64: the definition.
        for j in (0..n).step_by(97) {
            let mut a = 0f64;
            for p in 0..pairs {
                a += f64::from(weights[p]) * f64::from(table[offsets[p] + j]);
            }
            assert_eq!(
                whole[j].to_bits(),
                ((a / (2 * pairs) as f64) as f32).to_bits()
            );
        }
        // Cuts that do not fall on block boundaries, on one thread.
        let mut cut = Vec::new();
        for r in [0..5, 5..BLOCK + 3, BLOCK + 3..n] {
            cut.extend(weighted_sum(
                &table,
                &offsets,
                &weights,
                r,
                2 * pairs,
                false,
            ));
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&cut), bits(&whole));
    }

    #[test]
    fn offsets_keep_slices_inside_and_mirrors_cancel() {
        let t = NoiseTable::new(1, 1000);
        for draw in [0u64, 1, 999, u64::MAX, 123_456_789] {
            let o = t.offset(draw, 900);
            assert!(o + 900 <= t.len());
            assert_eq!(t.slice(o, 900).len(), 900);
        }
        assert_eq!(t.offset(u64::MAX, 1000), 0);
        let base: Vec<f32> = (0..10).map(|i| i as f32 * 0.1).collect();
        let (mut p, mut m) = (vec![0f32; 10], vec![0f32; 10]);
        perturb(&base, t.slice(3, 10), 0.02, &mut p);
        perturb(&base, t.slice(3, 10), -0.02, &mut m);
        for i in 0..10 {
            let z = t.slice(3, 10)[i];
            assert_eq!(p[i], base[i] + 0.02 * z);
            assert_eq!(m[i], base[i] - 0.02 * z);
            assert!(((p[i] + m[i]) / 2.0 - base[i]).abs() < 1e-6);
        }
    }
}
