//! A NEAT population: speciation, fitness sharing, stagnation and reproduction.
//!
//! One generation ([`Population::epoch`]), given every genome's fitness:
//! 1. speciate: each genome, in population order, joins the first species whose
//!    representative (its first member of the previous generation) is closer than
//!    `compat_threshold`, else founds a new species; with `target_species > 0` the
//!    threshold then moves by `compat_threshold_step` towards that many species;
//! 2. fitness sharing: a genome's adjusted fitness is `(f + fitness_offset) / |species|`;
//! 3. stagnation: a species whose best fitness has not risen for `dropoff_age`
//!    generations gets no offspring (unless it holds the population's best genome);
//! 4. offspring: `pop_size` split between species in proportion to their summed
//!    adjusted fitness (largest remainders; by size if every fitness is 0);
//! 5. in each species, the best `survival_thresh` fraction (at least one) may breed;
//!    the champion of a species with at least `elitism_min_size` members, and the
//!    population's champion, are copied unchanged; every other child is, with
//!    probability `mutate_only_prob`, a mutated copy of a parent, otherwise the aligned
//!    crossover of two parents (the other from another species with probability
//!    `interspecies_mate_rate`), mutated unless `mate_only_prob` says not;
//! 6. mutation: add-node with `mutate_add_node_prob`, else add-link with
//!    `mutate_add_link_prob`, else weights (`mutate_link_weights_prob`), toggle
//!    (`mutate_toggle_enable_prob`) and re-enable (`mutate_gene_reenable_prob`).
//!
//! All draws of generation `g` come from one RNG seeded `derive_chain(seed, [BREED, g])`
//! and the innovation table is used in population order, so a run is a pure function of
//! its seed (fitnesses are computed in parallel but collected by index).

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::rc::neat::genome::{Activation, DistanceCoefficients, Genome, Innovations};
use crate::seed::derive_chain;

const BREED: u64 = 0x4E45_4154_4252_4544; // "NEATBRED"
const INIT: u64 = 0x4E45_4154_494E_4954; // "NEATINIT"

/// How link weights are mutated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightMutation {
    /// Perturbation `U(-power, power)` (`weight_mut_power`).
    pub power: f64,
    /// Per link: probability of a perturbation (links born within `young_age`
    /// generations are always perturbed).
    pub perturb_prob: f64,
    /// Per link: probability of replacing the weight by `U(-power, power)` instead.
    pub replace_prob: f64,
    /// Links younger than this many generations are always perturbed (0: off).
    pub young_age: u32,
    /// Weights are clamped to `+-clamp` (0: no clamp).
    pub clamp: f64,
}

/// NEAT's parameters (Stanley's `.ne` key names where they exist).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeatSettings {
    pub pop_size: usize,
    pub disjoint_coeff: f64,
    pub excess_coeff: f64,
    /// `mutdiff_coeff` (c3).
    pub mutdiff_coeff: f64,
    /// Divide the distance by the larger genome's size (false: by 1, as in the code of
    /// both NEAT 1.2.1 and HyperNEAT).
    #[serde(default)]
    pub normalise_distance: bool,
    pub compat_thresh: f64,
    /// Move the threshold towards this many species (0: fixed threshold).
    #[serde(default)]
    pub target_species: usize,
    #[serde(default = "point_three")]
    pub compat_threshold_step: f64,
    pub survival_thresh: f64,
    pub dropoff_age: u32,
    pub mutate_only_prob: f64,
    pub mate_only_prob: f64,
    /// Of the crossovers, the fraction that average matching weights.
    pub mate_multipoint_avg_prob: f64,
    pub interspecies_mate_rate: f64,
    pub mutate_link_weights_prob: f64,
    pub mutate_toggle_enable_prob: f64,
    pub mutate_gene_reenable_prob: f64,
    pub mutate_add_node_prob: f64,
    pub mutate_add_link_prob: f64,
    pub recur_prob: f64,
    /// Tries to find a new pair in add-link.
    #[serde(default = "twenty")]
    pub newlink_tries: usize,
    pub weights: WeightMutation,
    /// New link weights and initial weights are `U(-new_weight_range, new_weight_range)`.
    pub new_weight_range: f64,
    /// A species' champion is copied if it has at least this many members.
    #[serde(default = "five")]
    pub elitism_min_size: usize,
    /// Added to every fitness before sharing (HyperNEAT's code adds 0.1).
    #[serde(default)]
    pub fitness_offset: f64,
    /// Activations a new hidden node draws from (uniformly).
    pub hidden_activations: Vec<Activation>,
}

fn point_three() -> f64 {
    0.3
}
fn twenty() -> usize {
    20
}
fn five() -> usize {
    5
}

/// A species.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Species {
    pub id: u32,
    pub representative: Genome,
    /// Indices into the population.
    pub members: Vec<usize>,
    pub best_fitness: f64,
    pub last_improved: u32,
    pub created: u32,
}

/// Statistics of one generation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NeatGenerationStats {
    pub generation: u32,
    pub best: f64,
    pub mean: f64,
    pub species: usize,
    pub species_created: u32,
    pub compat_thresh: f64,
    /// Of the best genome: hidden nodes, links beyond the initial ones, its species' age.
    pub best_added_nodes: usize,
    pub best_added_links: usize,
    pub best_species_age: u32,
}

/// A NEAT population.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Population {
    pub settings: NeatSettings,
    pub seed: u64,
    pub generation: u32,
    pub genomes: Vec<Genome>,
    pub species: Vec<Species>,
    pub innovations: Innovations,
    pub compat_thresh: f64,
    pub species_created: u32,
    /// Link count of the initial genome (to count added links).
    pub initial_links: usize,
}

impl Population {
    /// `pop_size` fully connected genomes (`inputs` with a bias first if `bias`).
    pub fn new(
        settings: NeatSettings,
        seed: u64,
        inputs: usize,
        outputs: usize,
        bias: bool,
        output_activation: Activation,
    ) -> Population {
        let genomes = (0..settings.pop_size)
            .map(|i| {
                let mut rng =
                    Xoshiro256PlusPlus::seed_from_u64(derive_chain(seed, &[INIT, i as u64]));
                Genome::fully_connected(
                    inputs,
                    outputs,
                    bias,
                    output_activation,
                    settings.new_weight_range,
                    &mut rng,
                )
            })
            .collect();
        Population {
            compat_thresh: settings.compat_thresh,
            settings,
            seed,
            generation: 0,
            genomes,
            species: Vec::new(),
            innovations: Genome::initial_innovations(inputs, outputs),
            species_created: 0,
            initial_links: inputs * outputs,
        }
    }

    fn coefficients(&self) -> DistanceCoefficients {
        DistanceCoefficients {
            excess: self.settings.excess_coeff,
            disjoint: self.settings.disjoint_coeff,
            weight: self.settings.mutdiff_coeff,
            normalise: self.settings.normalise_distance,
        }
    }

    /// Assigns every genome to a species (step 1).
    pub fn speciate(&mut self) {
        let c = self.coefficients();
        for s in &mut self.species {
            s.members.clear();
        }
        for (i, g) in self.genomes.iter().enumerate() {
            let found = self
                .species
                .iter()
                .position(|s| Genome::distance(g, &s.representative, &c) < self.compat_thresh);
            match found {
                Some(k) => self.species[k].members.push(i),
                None => {
                    self.species.push(Species {
                        id: self.species_created,
                        representative: g.clone(),
                        members: vec![i],
                        best_fitness: f64::NEG_INFINITY,
                        last_improved: self.generation,
                        created: self.generation,
                    });
                    self.species_created += 1;
                }
            }
        }
        self.species.retain(|s| !s.members.is_empty());
        let t = self.settings.target_species;
        if t > 0 {
            let step = self.settings.compat_threshold_step;
            if self.species.len() < t {
                self.compat_thresh = (self.compat_thresh - step).max(step);
            } else if self.species.len() > t {
                self.compat_thresh += step;
            }
        }
    }

    /// Speciates, then breeds the next generation from `fitness` (one per genome, in
    /// order). Returns the statistics of the generation just evaluated.
    pub fn epoch(&mut self, fitness: &[f64]) -> NeatGenerationStats {
        assert_eq!(fitness.len(), self.genomes.len());
        self.speciate();
        let st = self.settings.clone();
        let gen = self.generation;
        let best_i = (0..fitness.len())
            .max_by(|&a, &b| fitness[a].total_cmp(&fitness[b]).then(b.cmp(&a)))
            .unwrap_or(0);
        let mut best_species = 0;
        for (k, s) in self.species.iter_mut().enumerate() {
            let b = s
                .members
                .iter()
                .map(|&i| fitness[i])
                .fold(f64::NEG_INFINITY, f64::max);
            if b > s.best_fitness {
                s.best_fitness = b;
                s.last_improved = gen;
            }
            if s.members.contains(&best_i) {
                best_species = k;
            }
        }
        let stats = NeatGenerationStats {
            generation: gen,
            best: fitness[best_i],
            mean: fitness.iter().sum::<f64>() / fitness.len().max(1) as f64,
            species: self.species.len(),
            species_created: self.species_created,
            compat_thresh: self.compat_thresh,
            best_added_nodes: self.genomes[best_i].hidden_count(),
            best_added_links: self.genomes[best_i]
                .links
                .iter()
                .filter(|l| l.innovation >= self.initial_links as u64)
                .count(),
            best_species_age: gen - self.species[best_species].created,
        };
        // Offspring counts (steps 2 to 4).
        let shares: Vec<f64> = self
            .species
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let stagnant = gen - s.last_improved >= st.dropoff_age && k != best_species;
                if stagnant {
                    0.0
                } else {
                    s.members
                        .iter()
                        .map(|&i| (fitness[i] + st.fitness_offset).max(0.0))
                        .sum::<f64>()
                        / s.members.len() as f64
                }
            })
            .collect();
        let total: f64 = shares.iter().sum();
        let weights: Vec<f64> = if total > 0.0 {
            shares.clone()
        } else {
            self.species
                .iter()
                .map(|s| s.members.len() as f64)
                .collect()
        };
        let counts = apportion(&weights, st.pop_size);
        // Reproduction (step 5).
        self.innovations.new_generation();
        let mut rng =
            Xoshiro256PlusPlus::seed_from_u64(derive_chain(self.seed, &[BREED, gen as u64]));
        let mut sorted: Vec<Vec<usize>> = self
            .species
            .iter()
            .map(|s| {
                let mut m = s.members.clone();
                m.sort_by(|&a, &b| fitness[b].total_cmp(&fitness[a]).then(a.cmp(&b)));
                m
            })
            .collect();
        for m in &mut sorted {
            let keep = ((m.len() as f64 * st.survival_thresh).ceil() as usize).clamp(1, m.len());
            m.truncate(keep);
        }
        let next_gen = gen + 1;
        let mut children = Vec::with_capacity(st.pop_size);
        for (k, &count) in counts.iter().enumerate() {
            if count == 0 {
                continue;
            }
            let parents = &sorted[k];
            let mut made = 0;
            let champion = parents[0];
            if self.species[k].members.len() >= st.elitism_min_size || k == best_species {
                children.push(self.genomes[champion].clone());
                made += 1;
            }
            while made < count {
                let mom = parents[rng.random_range(0..parents.len())];
                let child = if rng.random_bool(st.mutate_only_prob) {
                    let mut c = self.genomes[mom].clone();
                    self.mutate(&mut c, &mut rng, next_gen);
                    c
                } else {
                    let dad = if sorted.len() > 1 && rng.random_bool(st.interspecies_mate_rate) {
                        let mut o = rng.random_range(0..sorted.len() - 1);
                        if o >= k {
                            o += 1;
                        }
                        sorted[o][0]
                    } else {
                        parents[rng.random_range(0..parents.len())]
                    };
                    let (a, b) = if fitness[dad] > fitness[mom] {
                        (dad, mom)
                    } else {
                        (mom, dad)
                    };
                    let average = rng.random_bool(st.mate_multipoint_avg_prob);
                    let mut c =
                        Genome::crossover(&self.genomes[a], &self.genomes[b], average, &mut rng);
                    if mom == dad || !rng.random_bool(st.mate_only_prob) {
                        self.mutate(&mut c, &mut rng, next_gen);
                    }
                    c
                };
                children.push(child);
                made += 1;
            }
        }
        // Representatives for the next generation: each species' first member.
        for s in &mut self.species {
            s.representative = self.genomes[s.members[0]].clone();
        }
        // Drop species that got no offspring and are stagnant.
        let mut k = 0;
        self.species.retain(|_| {
            let keep = counts[k] > 0;
            k += 1;
            keep
        });
        self.genomes = children;
        self.generation = next_gen;
        stats
    }

    /// One mutation of `g` (step 6).
    pub fn mutate(&mut self, g: &mut Genome, rng: &mut Xoshiro256PlusPlus, generation: u32) {
        let st = &self.settings;
        if rng.random_bool(st.mutate_add_node_prob) {
            let acts = &st.hidden_activations;
            let a = acts[rng.random_range(0..acts.len())];
            g.add_node(rng, &mut self.innovations, generation, a);
        } else if rng.random_bool(st.mutate_add_link_prob) {
            g.add_link(
                rng,
                &mut self.innovations,
                generation,
                st.recur_prob,
                st.new_weight_range,
                st.newlink_tries,
            );
        } else {
            if rng.random_bool(st.mutate_link_weights_prob) {
                mutate_weights(g, &st.weights, generation, rng);
            }
            if rng.random_bool(st.mutate_toggle_enable_prob) {
                g.toggle_enable(rng);
            }
            if rng.random_bool(st.mutate_gene_reenable_prob) {
                g.reenable();
            }
        }
    }
}

/// Weight mutation: per link, replace (`replace_prob`) or perturb (young links always,
/// else `perturb_prob`) by `U(-power, power)`, then clamp.
pub fn mutate_weights(
    g: &mut Genome,
    m: &WeightMutation,
    generation: u32,
    rng: &mut Xoshiro256PlusPlus,
) {
    for l in &mut g.links {
        let young = m.young_age > 0 && generation.saturating_sub(l.born) < m.young_age;
        if !young && rng.random_bool(m.replace_prob) {
            l.weight = rng.random_range(-m.power..=m.power);
        } else if young || rng.random_bool(m.perturb_prob) {
            l.weight += rng.random_range(-m.power..=m.power);
        }
        if m.clamp > 0.0 {
            l.weight = l.weight.clamp(-m.clamp, m.clamp);
        }
    }
}

/// Splits `total` into integer parts proportional to `weights` (largest remainders,
/// ties to the lower index).
pub fn apportion(weights: &[f64], total: usize) -> Vec<usize> {
    let sum: f64 = weights.iter().sum();
    if weights.is_empty() || sum <= 0.0 {
        return vec![0; weights.len()];
    }
    let exact: Vec<f64> = weights.iter().map(|w| w / sum * total as f64).collect();
    let mut counts: Vec<usize> = exact.iter().map(|e| e.floor() as usize).collect();
    let mut left = total - counts.iter().sum::<usize>();
    let mut order: Vec<usize> = (0..weights.len()).collect();
    order.sort_by(|&a, &b| {
        let (ra, rb) = (exact[a] - exact[a].floor(), exact[b] - exact[b].floor());
        rb.total_cmp(&ra).then(a.cmp(&b))
    });
    for &i in &order {
        if left == 0 {
            break;
        }
        counts[i] += 1;
        left -= 1;
    }
    counts
}
