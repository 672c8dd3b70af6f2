//! The deep GA of Such et al. (2017) as ask/tell: [`Ga::ask`] returns the next batch of
//! jobs, [`Ga::tell`] takes their results and advances the state. The GA does no I/O,
//! draws no progress bars and knows nothing of libtorch or ALE: the run loop
//! ([`run`]) drives it with an [`Evaluator`](crate::eval::Evaluator), and a test can
//! drive it with a synthetic one.
//!
//! Each generation is two batches (`docs/deep-ga.md`):
//! 1. **train**: every individual plays its training episodes (fitness = mean return);
//!    generation 0 is N fresh genomes, later ones are the elite unchanged (individual 0)
//!    plus N - 1 children of parents drawn uniformly from the top T;
//! 2. **validate**: the elite candidates (the previous elite first, then the best of this
//!    generation) play the validation episodes; the best mean becomes the elite (ties
//!    keep the earlier candidate, so the previous elite wins a tie).
//!
//! With `ga.algorithm = "random_search"` every generation is N fresh initial
//! individuals (`init` seeds `[INIT, g, i]`, so generation 0 equals the GA's), and the
//! previous elite joins the validation as candidate index N (it is not trained again).
//!
//! The next parents are the elite plus the best T - 1 others. Ranking ties go to the
//! lower index and NaN ranks last. Every seed is derived from the run seed and its
//! coordinates ([`crate::seed`]), so the checkpoint's "RNG state" is the generation.
use crate::config::{Algorithm, Config};
use crate::eval::{lockstep_chunks, Batch, Episode, Job, Phase};
use crate::genome::{Genome, Recipe};
use crate::seed::{derive, tags};
use std::sync::atomic::{AtomicBool, Ordering};

pub mod checkpoint;
pub mod es;
pub mod journal;
pub mod log;
pub mod novelty;
pub mod nses;
pub mod run;
pub mod strategy;
pub mod warm;

pub use checkpoint::{Elite, GaState, TensorsRef, CHECKPOINT_VERSION};
pub use log::{GenerationLog, LOG_COLUMNS};
pub use strategy::{strategy, Strategy};

/// Errors of the GA's bookkeeping.
#[derive(Debug, thiserror::Error)]
pub enum GaError {
    #[error("{phase} batch of generation {generation}: {got} results for {expected} jobs")]
    ResultCount {
        phase: &'static str,
        generation: u64,
        expected: usize,
        got: usize,
    },
    #[error("a validation job of generation {0} returned no episode")]
    NoEpisodes(u64),
    #[error("{0}")]
    Config(String),
    #[error("generation {generation}: {msg} (a driver must hand a strategy's `pending_sum` back through `tell_sum` before it asks again)")]
    Sequence { generation: u64, msg: String },
    #[error("the checkpoint's state for {algorithm} is malformed ({msg}): restore it from a backup or start a new run")]
    State {
        algorithm: &'static str,
        msg: String,
    },
}

/// Sorts indices by fitness, best first; ties go to the lower index; NaN (a failed
/// evaluation) ranks after every number, minus infinity included.
pub fn rank(fitness: &[f64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..fitness.len()).collect();
    idx.sort_by(|&a, &b| {
        let (x, y) = (fitness[a], fitness[b]);
        x.is_nan()
            .cmp(&y.is_nan())
            .then_with(|| {
                if x.is_nan() {
                    std::cmp::Ordering::Equal
                } else {
                    y.total_cmp(&x)
                }
            })
            .then(a.cmp(&b))
    });
    idx
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

/// What the training batch gave, kept until the validation results arrive.
#[derive(Debug, Clone)]
struct Trained {
    genomes: Vec<Genome>,
    fitness: Vec<f64>,
    order: Vec<usize>,
    /// The order parents are chosen in: `order` for the GA, by novelty for GA-NS.
    parent_order: Vec<usize>,
    /// GA-NS: each individual's mean behaviour and the generation's mean novelty.
    bcs: Vec<Vec<f32>>,
    novelty_mean: f64,
    /// Elite candidates, as indices of the generation.
    candidates: Vec<usize>,
    frames: u64,
}

/// The deep GA's state machine between batches.
#[derive(Debug, Clone)]
pub struct Ga {
    state: GaState,
    trained: Option<Trained>,
    /// GA-NS: the archive of behaviours (in the checkpoint's `search`).
    archive: novelty::Archive,
}

/// What GA-NS keeps in the checkpoint's `search`.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaNsSearch {
    pub archive: novelty::Archive,
    /// The last generation's mean novelty.
    #[serde(default)]
    pub novelty_mean: f64,
}

impl Ga {
    /// A fresh run (`GaState::new`) or one resumed from a checkpoint.
    pub fn new(state: GaState) -> Self {
        let archive = serde_json::from_value::<GaNsSearch>(state.search.clone())
            .map(|s| s.archive)
            .unwrap_or_default();
        Self {
            state,
            trained: None,
            archive,
        }
    }

    /// GA-NS's state read from a checkpoint, refused when malformed.
    pub fn resumed(state: GaState) -> Result<Self, GaError> {
        if state.config.ga.algorithm == Algorithm::GaNs && !state.search.is_null() {
            serde_json::from_value::<GaNsSearch>(state.search.clone()).map_err(|e| {
                GaError::State {
                    algorithm: "ga_ns",
                    msg: e.to_string(),
                }
            })?;
        }
        Ok(Self::new(state))
    }

    fn novelty_search(&self) -> bool {
        self.config().ga.algorithm == Algorithm::GaNs
    }

    /// GA-NS's last generation's mean novelty (TensorBoard).
    pub fn novelty_mean(&self) -> Option<f64> {
        self.novelty_search().then(|| {
            serde_json::from_value::<GaNsSearch>(self.state.search.clone())
                .map(|s| s.novelty_mean)
                .unwrap_or(0.0)
        })
    }

    /// GA-NS's archive size (TensorBoard).
    pub fn archive_len(&self) -> usize {
        self.archive.len()
    }

    /// The state after the last finished generation.
    pub fn state(&self) -> &GaState {
        &self.state
    }

    /// Adds wall-clock seconds to the state (informational; the run loop measures them).
    pub fn add_wall_seconds(&mut self, seconds: f64) {
        self.state.wall_seconds += seconds;
    }

    /// Whether the frame budget or the generation cap is reached (checked between
    /// generations: a generation once started is finished).
    pub fn finished(&self) -> bool {
        self.trained.is_none() && self.state.finished()
    }

    /// The phase the next batch belongs to.
    pub fn phase(&self) -> Phase {
        match self.trained {
            None => Phase::Train,
            Some(_) => Phase::Validate,
        }
    }

    fn config(&self) -> &Config {
        &self.state.config
    }

    fn random_search(&self) -> bool {
        self.config().ga.algorithm == Algorithm::RandomSearch
    }

    /// Genomes of the current generation and how to build each from the parents.
    fn population(&self) -> (Vec<Genome>, Vec<Recipe>) {
        let cfg = self.config();
        let (n, seed, g) = (cfg.ga.population, cfg.seed, self.state.generation);
        let parents = &self.state.parents;
        let mut genomes = Vec::with_capacity(n);
        let mut recipes = Vec::with_capacity(n);
        if parents.is_empty() || self.random_search() {
            // Random search draws fresh seeds every generation; the GA at generation 0.
            let gen = if self.random_search() { g } else { 0 };
            for i in 0..n {
                let s0 = derive(seed, &[tags::INIT, gen, i as u64]);
                genomes.push(Genome::new(s0));
                recipes.push(Recipe::Init(s0));
            }
        } else {
            genomes.push(parents[0].clone());
            recipes.push(Recipe::Cached(0));
            let t = parents.len() as u64;
            for i in 1..n {
                let parent = (derive(seed, &[tags::PARENT, g, i as u64]) % t) as usize;
                let ms = derive(seed, &[tags::MUTATION, g, i as u64]);
                genomes.push(parents[parent].child(ms));
                recipes.push(Recipe::Mutate { parent, seed: ms });
            }
        }
        (genomes, recipes)
    }

    /// Validation episodes of one candidate, split into runs a worker plays in lockstep.
    fn validation_runs(&self) -> Vec<std::ops::Range<usize>> {
        let ga = &self.config().ga;
        lockstep_chunks(ga.validation_episodes, ga.lockstep, 1)
    }

    /// The next batch to evaluate: the training batch of the current generation, or,
    /// once its results are told, the validation batch of its elite candidates.
    pub fn ask(&self) -> Batch {
        let cfg = self.config();
        let g = self.state.generation;
        let cap = cfg.env.train_frame_cap();
        match &self.trained {
            None => {
                let (_, recipes) = self.population();
                let jobs = recipes
                    .into_iter()
                    .enumerate()
                    .map(|(i, recipe)| Job {
                        recipe,
                        episode_seeds: (0..cfg.ga.training_episodes as u64)
                            .map(|e| derive(cfg.seed, &[tags::TRAIN, g, i as u64, e]))
                            .collect(),
                        frame_cap: cap,
                        behaviour: self.novelty_search(),
                    })
                    .collect();
                Batch::of_chains(
                    g,
                    Phase::Train,
                    cfg.ga.sigma,
                    self.state.parents.clone(),
                    jobs,
                )
            }
            Some(t) => {
                let runs = self.validation_runs();
                let jobs = t
                    .candidates
                    .iter()
                    .enumerate()
                    .flat_map(|(k, &i)| {
                        runs.iter().map(move |r| Job {
                            recipe: Recipe::Cached(k),
                            episode_seeds: r
                                .clone()
                                .map(|e| {
                                    derive(cfg.seed, &[tags::VALIDATION, g, i as u64, e as u64])
                                })
                                .collect(),
                            frame_cap: cap,
                            behaviour: false,
                        })
                    })
                    .collect();
                Batch::of_chains(
                    g,
                    Phase::Validate,
                    cfg.ga.sigma,
                    t.candidates.iter().map(|&i| t.genomes[i].clone()).collect(),
                    jobs,
                )
            }
        }
    }

    /// Takes the results of the batch [`Ga::ask`] returned (one entry per job, in job
    /// order). After a validation batch the generation is finished: the state moves on
    /// and its log row is returned (timing columns zero: the caller measures them).
    pub fn tell(&mut self, results: Vec<Vec<Episode>>) -> Result<Option<GenerationLog>, GaError> {
        let batch_len = match &self.trained {
            None => self.config().ga.population,
            Some(t) => t.candidates.len() * self.validation_runs().len(),
        };
        let phase = self.phase();
        if results.len() != batch_len {
            return Err(GaError::ResultCount {
                phase: phase.label(),
                generation: self.state.generation,
                expected: batch_len,
                got: results.len(),
            });
        }
        let frames: u64 = results.iter().flatten().map(|e| e.frames).sum();
        match self.trained.take() {
            None => {
                self.trained = Some(self.trained_from(results, frames)?);
                Ok(None)
            }
            Some(t) => self.finish_generation(t, results, frames).map(Some),
        }
    }

    fn trained_from(&self, results: Vec<Vec<Episode>>, frames: u64) -> Result<Trained, GaError> {
        let (mut genomes, _) = self.population();
        let fitness: Vec<f64> = results
            .iter()
            .map(|eps| mean(&eps.iter().map(|e| e.ret).collect::<Vec<_>>()))
            .collect();
        let order = rank(&fitness);
        let (parent_order, bcs, novelty_mean) = if self.novelty_search() {
            let err = |e: novelty::NoveltyError| GaError::Config(e.to_string());
            let bcs: Vec<Vec<f32>> = results
                .iter()
                .map(|eps| novelty::mean_bc(eps.iter().map(|e| e.bc.as_slice())))
                .collect::<Result<_, _>>()
                .map_err(err)?;
            for bc in &bcs {
                self.archive.check(bc).map_err(err)?;
            }
            // Novelty against the archive and the rest of the generation.
            let k = self.config().ns.k;
            let nov: Vec<f64> = (0..bcs.len())
                .map(|i| {
                    let others: Vec<&[f32]> = bcs
                        .iter()
                        .enumerate()
                        .filter(|&(j, _)| j != i)
                        .map(|(_, b)| b.as_slice())
                        .collect();
                    self.archive.novelty_with(&bcs[i], &others, k)
                })
                .collect();
            (rank(&nov), bcs, mean(&nov))
        } else {
            (order.clone(), Vec::new(), 0.0)
        };
        // The previous elite (individual 0) first, then the best of this generation.
        let want = self.config().ga.elite_candidates;
        let mut candidates: Vec<usize> = Vec::with_capacity(want);
        if self.random_search() {
            // The previous elite is not part of the generation: it joins as index N.
            if let Some(e) = &self.state.elite {
                candidates.push(genomes.len());
                genomes.push(e.genome.clone());
            }
        } else if !self.state.parents.is_empty() {
            candidates.push(0);
        }
        for &i in &order {
            if candidates.len() >= want {
                break;
            }
            if !candidates.contains(&i) {
                candidates.push(i);
            }
        }
        Ok(Trained {
            genomes,
            fitness,
            order,
            parent_order,
            bcs,
            novelty_mean,
            candidates,
            frames,
        })
    }

    fn finish_generation(
        &mut self,
        t: Trained,
        results: Vec<Vec<Episode>>,
        frames: u64,
    ) -> Result<GenerationLog, GaError> {
        let g = self.state.generation;
        let runs = self.validation_runs().len();
        let scores: Vec<Vec<f64>> = results
            .chunks(runs)
            .map(|c| c.iter().flatten().map(|e| e.ret).collect())
            .collect();
        if scores.iter().any(|s| s.is_empty()) {
            return Err(GaError::NoEpisodes(g));
        }
        let means: Vec<f64> = scores.iter().map(|s| mean(s)).collect();
        let best = rank(&means)[0];
        let elite_i = t.candidates[best];
        let elite = Elite {
            genome: t.genomes[elite_i].clone(),
            generation: g,
            individual: elite_i,
            validation_mean: means[best],
            validation_scores: scores[best].clone(),
            dense: None,
        };
        // Parents of the next generation: the elite, then the best others.
        // (Random search has no parents: its "parents" hold the elite, for the cache.)
        let truncation = if self.random_search() {
            1
        } else {
            self.config().ga.truncation
        };
        let mut parents = vec![elite_i];
        for &i in &t.parent_order {
            if parents.len() >= truncation {
                break;
            }
            if i != elite_i {
                parents.push(i);
            }
        }
        if self.novelty_search() {
            // Behaviours of `ns.archive_per_generation` individuals drawn uniformly join
            // the archive (after this generation's novelty was computed).
            let n = t.bcs.len() as u64;
            for k in 0..self.config().ns.archive_per_generation as u64 {
                let i = (derive(self.config().seed, &[tags::ARCHIVE, g, k]) % n) as usize;
                self.archive
                    .push(&t.bcs[i])
                    .map_err(|e| GaError::Config(e.to_string()))?;
            }
            self.state.search = serde_json::to_value(GaNsSearch {
                archive: self.archive.clone(),
                novelty_mean: t.novelty_mean,
            })
            .map_err(|e| GaError::State {
                algorithm: "ga_ns",
                msg: e.to_string(),
            })?;
        }
        let frames = t.frames + frames;
        let s = &mut self.state;
        s.parents = parents.iter().map(|&i| t.genomes[i].clone()).collect();
        s.frames += frames;
        s.generation += 1;
        let log = GenerationLog {
            generation: g,
            frames: s.frames,
            elite_validation_mean: elite.validation_mean,
            elite_individual: elite_i,
            elite_mutations: elite.genome.mutations(),
            train_best: t.fitness[t.order[0]],
            train_mean: mean(&t.fitness),
            train_median: median(&t.fitness),
            wall_seconds: 0.0,
            frames_per_second: 0.0,
        };
        s.elite = Some(elite);
        Ok(log)
    }
}

/// Set by Ctrl-C: the run stops after the current generation's checkpoint.
pub static STOP: AtomicBool = AtomicBool::new(false);

/// Whether a stop was requested.
pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}
