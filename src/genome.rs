//! Genomes as seed chains and the parameters they encode.
//!
//! `theta = init(s0) + sigma * eps(s1) + ... + sigma * eps(sg)`, applied left to right in
//! f32 (the order a cached parent plus one mutation gives, so replaying a chain from disk
//! is bit-identical to the cached path). `eps(s)` is one standard-normal f32 per parameter,
//! in the layout's fixed order, from a `Xoshiro256PlusPlus` seeded with `s`
//! (`rand_distr::StandardNormal`). `init(s)` draws one standard normal per weight (biases
//! take no draw and are 0), scaled by each tensor's own init scale.
use crate::net::{Init, Layout};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

/// A genome: the seed of the initial parameters followed by one seed per mutation.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Genome {
    pub seeds: Vec<u64>,
}

impl Genome {
    /// A generation-0 genome.
    pub fn new(s0: u64) -> Self {
        Self { seeds: vec![s0] }
    }

    /// This genome plus one mutation.
    pub fn child(&self, seed: u64) -> Self {
        let mut seeds = Vec::with_capacity(self.seeds.len() + 1);
        seeds.extend_from_slice(&self.seeds);
        seeds.push(seed);
        Self { seeds }
    }

    /// Number of mutations.
    pub fn mutations(&self) -> usize {
        self.seeds.len().saturating_sub(1)
    }
}

/// Writes `init(s0)` into `out` (length = `layout.total()`).
pub fn init_params(layout: &Layout, s0: u64, out: &mut [f32]) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(s0);
    for e in layout.entries() {
        let dst = &mut out[e.offset..e.offset + e.len];
        match e.init {
            Init::Zero => dst.fill(0.0),
            Init::Normal { std } => {
                for p in dst.iter_mut() {
                    let z: f32 = StandardNormal.sample(&mut rng);
                    *p = z * std;
                }
            }
        }
    }
}

/// Adds `sigma * eps(seed)` to every parameter, in layout order.
pub fn mutate(seed: u64, sigma: f32, params: &mut [f32]) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    for p in params.iter_mut() {
        let z: f32 = StandardNormal.sample(&mut rng);
        *p += sigma * z;
    }
}

/// Builds a genome's parameters by replaying its chain (for genomes loaded from disk).
pub fn build_params(layout: &Layout, genome: &Genome, sigma: f32, out: &mut [f32]) {
    init_params(layout, genome.seeds[0], out);
    for &s in &genome.seeds[1..] {
        mutate(s, sigma, out);
    }
}

/// FNV-1a hash of the parameters' bit patterns (for golden tests and elite files).
pub fn param_hash(params: &[f32]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in params {
        for b in p.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

/// SplitMix64 finaliser: a strong 64-bit mix.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Derives a seed from a root seed and a path of integers (counter-based: any seed of a
/// run can be computed from its coordinates alone, which makes resume exact).
pub fn derive(root: u64, path: &[u64]) -> u64 {
    let mut h = mix64(root);
    for &p in path {
        h = mix64(h ^ mix64(p.wrapping_add(0x632b_e59b_d9b4_e019)));
    }
    h
}
