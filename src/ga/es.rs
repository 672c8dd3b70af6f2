//! OpenAI-ES (Salimans et al. 2017) as the Deep GA's repository ran it on Atari
//! (`gpu_implementation/es.py` with `es_atari_config.json`; `docs/algorithms.md`).
//!
//! One generation of the mean `theta`:
//! 1. N / 2 offsets into the shared noise table ([`crate::genome::noise`]); pair `p` plays
//!    `theta + sigma * eps_p` and `theta - sigma * eps_p` (mirrored sampling), one
//!    training episode each;
//! 2. the N returns, as a (pairs x 2) matrix flattened row-major, become centred ranks
//!    ([`centered_ranks`]);
//! 3. the gradient estimate `g = sum_p (rank+_p - rank-_p) * eps_p / N` ([`gradient`]);
//! 4. the optimiser ([`Optimizer`]: Adam or SGD with momentum) steps on `-g + l2coeff *
//!    theta` (L2 weight decay);
//! 5. sigma follows its schedule ([`sigma_at`]) and the training episodes' frame cap its
//!    mode ([`next_cap`]).
//!
//! Everything here is a pure function of its arguments, and none of it depends on the
//! thread count: the gradient sums the pairs in a fixed order for every parameter, and
//! the optimiser is elementwise.
use super::checkpoint::{Elite, GaState};
use super::log::GenerationLog;
use super::strategy::Strategy;
use super::{mean, median, GaError};
use crate::config::{EpisodeCap, EsConfig, EsOptimizer, SigmaSchedule};
use crate::eval::{lockstep_chunks, Batch, Dense, Episode, Job, NoiseSpec, NoiseSum, Phase};
use crate::genome::noise::weighted_sum;
use crate::genome::tensors::Tensors;
use crate::genome::{init_params, param_hash, Genome, NoiseTable, Recipe};
use crate::nn::Layout;
use crate::seed::{derive, tags};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::sync::Arc;

/// Parameters per block of the gradient and the optimiser: the unit of parallel work
/// (the noise kernel's, [`crate::genome::noise::BLOCK`]).
pub use crate::genome::noise::BLOCK;

/// Ascending order of returns with NaN below every number; `-0.0` and `0.0` are equal.
fn ascending(x: f64, y: f64) -> Ordering {
    match (x.is_nan(), y.is_nan()) {
        (true, true) => Ordering::Equal,
        (true, false) => Ordering::Less,
        (false, true) => Ordering::Greater,
        (false, false) => x.partial_cmp(&y).unwrap_or(Ordering::Equal),
    }
}

/// Centred ranks of `returns`, the repo's `compute_centered_ranks`: the rank of each
/// return in ascending order (0 for the lowest), divided by `len - 1`, minus 0.5, so the
/// ranks span [-0.5, 0.5]. Computed in f32 as the repo's numpy does (`rank as f32 / (len
/// - 1) as f32 - 0.5`, each operation rounded once), hence the same bits.
///
/// For ES, `returns` is the (pairs x 2) matrix flattened row-major: `[r+_0, r-_0, r+_1,
/// r-_1, ...]`, ranked as one vector.
///
/// Named choices: ties are ranked by a *stable* sort (the lower index ranks lower), where
/// the repo's `np.argsort` (quicksort, not stable) leaves their order to the sort; a
/// NaN return (a failed episode) ranks below every number, NaNs among themselves by
/// index (numpy sorts NaN last, i.e. as the best). Fewer than two returns give zeros.
pub fn centered_ranks(returns: &[f64]) -> Vec<f32> {
    let n = returns.len();
    let mut out = vec![0f32; n];
    if n < 2 {
        return out;
    }
    let mut idx: Vec<usize> = (0..n).collect();
    // `sort_by` is stable: equal returns keep their index order.
    idx.sort_by(|&a, &b| ascending(returns[a], returns[b]));
    let d = (n - 1) as f32;
    for (rank, &i) in idx.iter().enumerate() {
        out[i] = rank as f32 / d - 0.5;
    }
    out
}

/// The weight of each mirrored pair in the gradient: `ranks[2p] - ranks[2p + 1]` (the
/// positive perturbation's centred rank minus the negative's), in f32 as numpy.
pub fn pair_weights(ranks: &[f32]) -> Vec<f32> {
    assert!(
        ranks.len().is_multiple_of(2),
        "pair_weights: {} ranks are not whole pairs",
        ranks.len()
    );
    ranks.chunks_exact(2).map(|r| r[0] - r[1]).collect()
}

/// The ES gradient estimate over `n` parameters:
/// `g[j] = (sum_p weights[p] * table[offsets[p] + j]) / count`, where `count` is the
/// number of returns (2 x pairs, the repo's `returns_n2.size`).
///
/// Exactness: [`weighted_sum`] over all `n` parameters, on rayon's pool (the same bits
/// on any thread count, and for any cut of the parameters into ranges: a cluster's
/// workers compute ranges of it, [`crate::eval::NoiseSum`]). The repo
/// sums in f32 through `np.dot` in groups of 500 pairs, in BLAS's order, so its result
/// differs from this exact-order one by f32 rounding only.
///
/// Panics when `weights` and `offsets` differ in length or a slice runs past the table.
pub fn gradient(
    table: &[f32],
    offsets: &[usize],
    weights: &[f32],
    n: usize,
    count: usize,
) -> Vec<f32> {
    weighted_sum(table, offsets, weights, 0..n, count, true)
}

/// What an update did, for the log and TensorBoard (norms in f64, summed over the
/// blocks in order: the same on any thread count).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateStats {
    /// `|step|`: the L2 norm of the change of theta.
    pub update_norm: f64,
    /// `|theta|` after the update.
    pub param_norm: f64,
    /// `|step| / |theta before|`, the repo's `update_ratio`.
    pub ratio: f64,
}

/// The ES optimiser and its state, as the repo's `optimizers.py`: `t` counts the
/// updates; Adam keeps the moments `m` and `v`, SGD its velocity in `m` (`v` empty).
///
/// Every operation is done in f32 as the repo's numpy does (each Python float scalar
/// rounded to f32 before it meets the f32 arrays, every operation rounded once), except
/// Adam's scalar step size `a`, computed in f64 as Python does.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimizer {
    pub kind: EsOptimizer,
    pub stepsize: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub epsilon: f64,
    pub momentum: f64,
    /// Updates done so far.
    pub t: u64,
    /// Adam's first moment, or SGD's velocity.
    pub m: Vec<f32>,
    /// Adam's second moment (empty for SGD).
    pub v: Vec<f32>,
}

impl Optimizer {
    /// A fresh optimiser (zero moments, `t = 0`) over `dim` parameters.
    pub fn new(es: &EsConfig, dim: usize) -> Self {
        let adam = es.optimizer == EsOptimizer::Adam;
        Self {
            kind: es.optimizer,
            stepsize: es.stepsize,
            beta1: es.beta1,
            beta2: es.beta2,
            epsilon: es.epsilon,
            momentum: es.momentum,
            t: 0,
            m: vec![0.0; dim],
            v: if adam { vec![0.0; dim] } else { Vec::new() },
        }
    }

    /// Adam's step size at update `t` (1-based): `stepsize * sqrt(1 - beta2^t) / (1 -
    /// beta1^t)`, in f64 as the repo's Python.
    pub fn adam_stepsize(&self, t: u64) -> f64 {
        let t = t as f64;
        self.stepsize * (1.0 - self.beta2.powf(t)).sqrt() / (1.0 - self.beta1.powf(t))
    }

    /// One update of `theta` with the gradient estimate `g` and L2 coefficient
    /// `l2coeff`: the optimiser's input is `-g + l2coeff * theta` (the repo's
    /// `optimizer.update(-g + l2coeff * theta)`), then
    /// - Adam: `m = beta1 m + (1 - beta1) x`, `v = beta2 v + (1 - beta2) x^2`,
    ///   `theta += -a m / (sqrt(v) + epsilon)` with `a` of [`Optimizer::adam_stepsize`];
    /// - SGD: `m = momentum m + x`, `theta += -stepsize m` (the repo's
    ///   `gpu_implementation` form; `es_distributed`'s scales `x` by `1 - momentum`).
    ///
    /// Panics when the lengths differ from the optimiser's.
    pub fn update(&mut self, theta: &mut [f32], g: &[f32], l2coeff: f64) -> UpdateStats {
        let dim = self.m.len();
        assert!(
            theta.len() == dim && g.len() == dim,
            "Optimizer::update: theta {} and g {} for an optimiser of {dim}",
            theta.len(),
            g.len()
        );
        self.t += 1;
        let l2 = l2coeff as f32;
        // (|step|^2, |theta before|^2, |theta after|^2) of each block, summed in order.
        let sums: Vec<[f64; 3]> = match self.kind {
            EsOptimizer::Adam => {
                let neg_a = (-self.adam_stepsize(self.t)) as f32;
                let (b1, ob1) = (self.beta1 as f32, (1.0 - self.beta1) as f32);
                let (b2, ob2) = (self.beta2 as f32, (1.0 - self.beta2) as f32);
                let eps = self.epsilon as f32;
                theta
                    .par_chunks_mut(BLOCK)
                    .zip(g.par_chunks(BLOCK))
                    .zip(self.m.par_chunks_mut(BLOCK))
                    .zip(self.v.par_chunks_mut(BLOCK))
                    .map(|(((th, g), m), v)| {
                        let mut s = [0f64; 3];
                        for j in 0..th.len() {
                            let x = -g[j] + l2 * th[j];
                            m[j] = b1 * m[j] + ob1 * x;
                            v[j] = b2 * v[j] + ob2 * (x * x);
                            let step = neg_a * m[j] / (v[j].sqrt() + eps);
                            s[0] += f64::from(step) * f64::from(step);
                            s[1] += f64::from(th[j]) * f64::from(th[j]);
                            th[j] += step;
                            s[2] += f64::from(th[j]) * f64::from(th[j]);
                        }
                        s
                    })
                    .collect()
            }
            EsOptimizer::Sgd => {
                let mom = self.momentum as f32;
                let neg_lr = (-self.stepsize) as f32;
                theta
                    .par_chunks_mut(BLOCK)
                    .zip(g.par_chunks(BLOCK))
                    .zip(self.m.par_chunks_mut(BLOCK))
                    .map(|((th, g), m)| {
                        let mut s = [0f64; 3];
                        for j in 0..th.len() {
                            let x = -g[j] + l2 * th[j];
                            m[j] = mom * m[j] + x;
                            let step = neg_lr * m[j];
                            s[0] += f64::from(step) * f64::from(step);
                            s[1] += f64::from(th[j]) * f64::from(th[j]);
                            th[j] += step;
                            s[2] += f64::from(th[j]) * f64::from(th[j]);
                        }
                        s
                    })
                    .collect()
            }
        };
        let total = sums.iter().fold([0f64; 3], |acc, s| {
            [acc[0] + s[0], acc[1] + s[1], acc[2] + s[2]]
        });
        let (update_norm, before) = (total[0].sqrt(), total[1].sqrt());
        UpdateStats {
            update_norm,
            param_norm: total[2].sqrt(),
            ratio: if before > 0.0 {
                update_norm / before
            } else {
                f64::INFINITY
            },
        }
    }
}

/// Sigma after `frames` frames of the run (the frames counted before the generation
/// starts), from `sigma0` (`ga.sigma`), as the repo's `make_schedule` with the frame
/// count as its field:
/// - `constant`: `sigma0`;
/// - `linear`: `sigma0 + min(frames / sigma_frames, 1) * (sigma_final - sigma0)`;
/// - `exponential`: the same line through `ln sigma0` and `ln sigma_final`,
///   exponentiated (what the repo's `ExponentialSchedule` means: its `value` calls
///   `self.linear(...)`, not `self.linear.value(...)`, and so raises).
///
/// In f64, rounded to f32 once.
pub fn sigma_at(es: &EsConfig, sigma0: f32, frames: u64) -> f32 {
    let s0 = f64::from(sigma0);
    let fraction = || (frames as f64 / es.sigma_frames.max(1) as f64).min(1.0);
    match es.sigma_schedule {
        SigmaSchedule::Constant => sigma0,
        SigmaSchedule::Linear => (s0 + fraction() * (es.sigma_final - s0)) as f32,
        SigmaSchedule::Exponential => {
            let (a, b) = (s0.ln(), es.sigma_final.ln());
            (a + fraction() * (b - a)).exp() as f32
        }
    }
}

/// The largest training frame cap of a mode: `es.cap_max`, or `env.train_frame_cap`
/// when it is 0.
pub fn max_cap(es: &EsConfig, train_cap: u64) -> u64 {
    if es.cap_max > 0 {
        es.cap_max
    } else {
        train_cap
    }
}

/// The training frame cap of generation 0: `env.train_frame_cap` under `fixed`, else
/// `es.cap_initial` (0: `env.train_frame_cap`) bounded by [`max_cap`].
pub fn initial_cap(es: &EsConfig, train_cap: u64) -> u64 {
    match es.cap {
        EpisodeCap::Fixed => train_cap,
        _ if es.cap_initial > 0 => es.cap_initial.min(max_cap(es, train_cap)),
        _ => max_cap(es, train_cap),
    }
}

/// The next generation's training frame cap from the current `cap` and the frames of
/// this generation's training episodes:
/// - `fixed`: `env.train_frame_cap`;
/// - `adaptive` (the repo's `adaptive:tslimit,threshold,ratio,max`, in frames): when at
///   least `cap_threshold` of the episodes reached the cap (`frames >= cap`), the cap
///   becomes `min(floor(cap_ratio * cap), max)`, else it stays. Named choice: the rule of
///   `es_distributed/es.py` (each episode at the cap, `>=` the threshold), not the
///   `gpu_implementation`'s (a pair's summed steps, `>` the threshold);
/// - `twice_mean` (Salimans et al. 2017): twice the episodes' mean frames, rounded up,
///   at least 1 and at most [`max_cap`].
pub fn next_cap(es: &EsConfig, train_cap: u64, cap: u64, episode_frames: &[u64]) -> u64 {
    let max = max_cap(es, train_cap);
    if episode_frames.is_empty() {
        return cap;
    }
    let n = episode_frames.len() as f64;
    match es.cap {
        EpisodeCap::Fixed => train_cap,
        EpisodeCap::Adaptive => {
            let hits = episode_frames.iter().filter(|&&f| f >= cap).count() as f64;
            if hits / n >= es.cap_threshold {
                ((es.cap_ratio * cap as f64) as u64).min(max)
            } else {
                cap
            }
        }
        EpisodeCap::TwiceMean => {
            let mean = episode_frames.iter().map(|&f| f as f64).sum::<f64>() / n;
            ((2.0 * mean).ceil() as u64).clamp(1, max.max(1))
        }
    }
}

/// The names of an ES run's vectors in the checkpoint's sidecar.
pub(super) const THETA: &str = "theta";
pub(super) const ADAM_M: &str = "m";
pub(super) const ADAM_V: &str = "v";

/// What an ES run keeps as JSON in the checkpoint (`GaState::search`), beside the
/// vectors `theta`, `m` and `v` of the sidecar.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EsSearch {
    /// Optimiser updates done (Adam's `t`).
    pub t: u64,
    /// The next generation's training frame cap (`es.cap`).
    pub cap: u64,
    /// The last update's statistics (for TensorBoard), absent before the first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last: Option<LastUpdate>,
}

/// The last update's figures, as the log shows them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LastUpdate {
    pub sigma: f32,
    pub update_norm: f64,
    pub param_norm: f64,
    pub ratio: f64,
}

/// The training half of a generation, kept until its validation results arrive.
#[derive(Debug, Clone)]
struct Trained {
    returns: Vec<f64>,
    frames: u64,
    episode_frames: Vec<u64>,
    last: LastUpdate,
}

// The pieces the ES family shares: `Es` below and `NsEs` (`super::nses`).

/// Refuses a noise table too small for a perturbation of `n` parameters.
pub(super) fn check_table(es: &EsConfig, n: usize) -> Result<(), GaError> {
    if es.noise_table < n {
        return Err(GaError::Config(format!(
            "es.noise_table = {} is smaller than the net's {n} parameters: raise it to at least {n}",
            es.noise_table
        )));
    }
    Ok(())
}

/// Sigma of `state`'s current generation (its schedule at the frames spent before it).
pub(super) fn current_sigma(state: &GaState) -> f32 {
    let cfg = &state.config;
    sigma_at(&cfg.es, cfg.ga.sigma, state.frames)
}

/// The noise-table offset of each mirrored pair of `state`'s current generation, for a
/// perturbation of `n` parameters: pair `p`'s from `[PERTURB, g, p]`.
pub(super) fn pair_offsets(state: &GaState, noise: &NoiseTable, n: usize) -> Vec<usize> {
    let (seed, g) = (state.config.seed, state.generation);
    (0..(state.config.ga.population / 2) as u64)
        .map(|p| noise.offset(derive(seed, &[tags::PERTURB, g, p]), n))
        .collect()
}

/// The training jobs of the current generation's mirrored pairs over dense member 0:
/// job `2p` plays `+ sigma eps_p`, job `2p + 1` plays `- sigma eps_p`.
pub(super) fn mirrored_jobs(
    state: &GaState,
    offsets: &[usize],
    cap: u64,
    behaviour: bool,
) -> Vec<Job> {
    let cfg = &state.config;
    let g = state.generation;
    offsets
        .iter()
        .flat_map(|&o| [(o, false), (o, true)])
        .enumerate()
        .map(|(i, (offset, negative))| Job {
            recipe: Recipe::Noise {
                parent: 0,
                offset: offset as u64,
                negative,
            },
            episode_seeds: (0..cfg.ga.training_episodes as u64)
                .map(|e| derive(cfg.seed, &[tags::TRAIN, g, i as u64, e]))
                .collect(),
            frame_cap: cap,
            behaviour,
        })
        .collect()
}

/// The validation runs of dense member `member` (`ga.validation_episodes` in lockstep
/// runs, at the training cap), episode `e`'s seed `seed_of(e)`.
pub(super) fn eval_jobs(
    state: &GaState,
    member: usize,
    behaviour: bool,
    seed_of: impl Fn(u64) -> u64,
) -> Vec<Job> {
    let cfg = &state.config;
    let cap = cfg.env.train_frame_cap();
    lockstep_chunks(cfg.ga.validation_episodes, cfg.ga.lockstep, 1)
        .into_iter()
        .map(|r| Job {
            recipe: Recipe::Cached(member),
            episode_seeds: r.map(|e| seed_of(e as u64)).collect(),
            frame_cap: cap,
            behaviour,
        })
        .collect()
}

/// A batch of the ES family: its dense members and the run's noise table.
pub(super) fn dense_batch(
    state: &GaState,
    phase: Phase,
    dense: Vec<Dense>,
    jobs: Vec<Job>,
) -> Batch {
    let es = &state.config.es;
    Batch {
        generation: state.generation,
        phase,
        sigma: current_sigma(state),
        pool: Vec::new(),
        dense,
        noise: Some(NoiseSpec {
            seed: es.noise_seed,
            len: es.noise_table,
        }),
        jobs,
    }
}

/// Each job's return: the mean of its episodes'.
pub(super) fn job_returns(results: &[Vec<Episode>]) -> Vec<f64> {
    results
        .iter()
        .map(|eps| mean(&eps.iter().map(|e| e.ret).collect::<Vec<_>>()))
        .collect()
}

/// The gradient estimate of one step from the pairs' shaped ranks (`shaped`, one per
/// job), as a sum over the noise table for the evaluator ([`crate::eval::NoiseSum`]): the
/// pairs' offsets and weights over `n` parameters.
pub(super) fn update_sum(
    state: &GaState,
    noise: &NoiseTable,
    shaped: &[f32],
    n: usize,
) -> NoiseSum {
    let es = &state.config.es;
    NoiseSum {
        generation: state.generation,
        noise: NoiseSpec {
            seed: es.noise_seed,
            len: es.noise_table,
        },
        offsets: pair_offsets(state, noise, n),
        weights: pair_weights(shaped),
        n,
        count: shaped.len(),
    }
}

/// One step of `theta` with the gradient estimate `grad` (the evaluated
/// [`update_sum`]): the optimiser with L2. Returns the new mean and the step's figures.
pub(super) fn apply_update(
    state: &GaState,
    grad: &[f32],
    theta: &[f32],
    opt: &mut Optimizer,
) -> (Arc<Vec<f32>>, LastUpdate) {
    let mut next = theta.to_vec();
    let stats = opt.update(&mut next, grad, state.config.es.l2coeff);
    let last = LastUpdate {
        sigma: current_sigma(state),
        update_norm: stats.update_norm,
        param_norm: stats.param_norm,
        ratio: stats.ratio,
    };
    (Arc::new(next), last)
}

/// A sum told back to a strategy, checked for its length.
pub(super) fn check_sum(state: &GaState, sum: &[f32], n: usize) -> Result<(), GaError> {
    if sum.len() != n {
        return Err(GaError::Sequence {
            generation: state.generation,
            msg: format!(
                "the update's sum has {} numbers for {n} parameters",
                sum.len()
            ),
        });
    }
    Ok(())
}

/// A vector of a checkpoint's sidecar, removed from `tensors` and checked for its length.
pub(super) fn take_vector(
    tensors: &mut Tensors,
    key: &str,
    n: usize,
    algorithm: &'static str,
) -> Result<Vec<f32>, GaError> {
    let bad = |msg: String| GaError::State { algorithm, msg };
    let v = tensors
        .remove(key)
        .ok_or_else(|| bad(format!("its sidecar has no `{key}`")))?;
    if v.len() != n {
        return Err(bad(format!(
            "`{key}` holds {} numbers for a net of {n} parameters",
            v.len()
        )));
    }
    Ok(v)
}

/// An optimiser resumed from its step count and the sidecar's moments `m<suffix>` (and,
/// for Adam, `v<suffix>`).
pub(super) fn resume_optimizer(
    es: &EsConfig,
    n: usize,
    t: u64,
    tensors: &mut Tensors,
    suffix: &str,
    algorithm: &'static str,
) -> Result<Optimizer, GaError> {
    let mut opt = Optimizer::new(es, n);
    opt.t = t;
    opt.m = take_vector(tensors, &format!("{ADAM_M}{suffix}"), n, algorithm)?;
    if es.optimizer == EsOptimizer::Adam {
        opt.v = take_vector(tensors, &format!("{ADAM_V}{suffix}"), n, algorithm)?;
    }
    Ok(opt)
}

/// The sidecar entries of a mean and its optimiser, named with `suffix`.
pub(super) fn mean_tensors(
    theta: &Arc<Vec<f32>>,
    opt: &Optimizer,
    suffix: &str,
) -> Vec<(String, Arc<Vec<f32>>)> {
    let mut out = vec![
        (format!("{THETA}{suffix}"), theta.clone()),
        (format!("{ADAM_M}{suffix}"), Arc::new(opt.m.clone())),
    ];
    if !opt.v.is_empty() {
        out.push((format!("{ADAM_V}{suffix}"), Arc::new(opt.v.clone())));
    }
    out
}

/// The log row of finished generation `g` (frames: the run's after it), whose elite is
/// `elite`, from its training returns.
pub(super) fn log_row(g: u64, frames: u64, elite: &Elite, returns: &[f64]) -> GenerationLog {
    let order = super::rank(returns);
    GenerationLog {
        generation: g,
        frames,
        elite_validation_mean: elite.validation_mean,
        elite_individual: elite.individual,
        elite_mutations: 0,
        train_best: returns[order[0]],
        train_mean: mean(returns),
        train_median: median(returns),
        wall_seconds: 0.0,
        frames_per_second: 0.0,
    }
}

/// A dense elite: `theta`, member `individual`, scored by `scores`.
pub(super) fn dense_elite(g: u64, individual: usize, theta: &[f32], scores: Vec<f64>) -> Elite {
    Elite {
        genome: Genome { seeds: Vec::new() },
        generation: g,
        individual,
        validation_mean: mean(&scores),
        validation_scores: scores,
        dense: Some(format!("{:016x}", param_hash(theta))),
    }
}

/// TensorBoard's ES values: the frame cap and the last update's figures.
pub(super) fn es_scalars(cap: u64, last: Option<LastUpdate>) -> Vec<(String, f64)> {
    let mut out = vec![("es/frame_cap".to_string(), cap as f64)];
    if let Some(l) = last {
        out.extend([
            ("es/sigma".to_string(), f64::from(l.sigma)),
            ("es/update_norm".to_string(), l.update_norm),
            ("es/param_norm".to_string(), l.param_norm),
            ("es/update_ratio".to_string(), l.ratio),
        ]);
    }
    out
}

/// OpenAI-ES as a [`Strategy`]. A generation is two batches:
/// 1. **train**: the N / 2 mirrored pairs `theta +- sigma eps_p` (jobs `2p` and `2p + 1`,
///    `Recipe::Noise` over the batch's one dense member, theta), one training episode
///    each (`ga.training_episodes`, their mean the return); then the update;
/// 2. **validate**: the updated theta plays the validation episodes; theta is the
///    run's elite (an ES has no population to pick one from: the elite is the current
///    mean, scored like a GA elite, `docs/algorithms.md`).
///
/// Both halves' frames count against the budget, as the GA's do.
pub struct Es {
    state: GaState,
    theta: Arc<Vec<f32>>,
    opt: Optimizer,
    noise: Arc<NoiseTable>,
    search: EsSearch,
    /// The training batch was told: its update's sum is pending.
    awaiting: Option<(NoiseSum, Trained)>,
    trained: Option<Trained>,
}

impl Es {
    /// A fresh run (theta from the net's initialisation under `[INIT, 0, 0]`, the GA's
    /// first individual, or the warm start's `mean`) or one resumed from its checkpoint's
    /// vectors.
    pub fn new(
        state: GaState,
        tensors: Tensors,
        layout: &Layout,
        mean: Option<Vec<f32>>,
    ) -> Result<Self, GaError> {
        let cfg = &state.config;
        let es = &cfg.es;
        let n = layout.total();
        check_table(es, n)?;
        let (theta, opt, search) = if state.generation == 0 && state.tensors.is_none() {
            let theta = mean.unwrap_or_else(|| {
                let mut theta = vec![0f32; n];
                init_params(layout, derive(cfg.seed, &[tags::INIT, 0, 0]), &mut theta);
                theta
            });
            let search = EsSearch {
                t: 0,
                cap: initial_cap(es, cfg.env.train_frame_cap()),
                last: None,
            };
            (theta, Optimizer::new(es, n), search)
        } else {
            let search: EsSearch =
                serde_json::from_value(state.search.clone()).map_err(|e| GaError::State {
                    algorithm: "es",
                    msg: e.to_string(),
                })?;
            let mut tensors = tensors;
            let theta = take_vector(&mut tensors, THETA, n, "es")?;
            let opt = resume_optimizer(es, n, search.t, &mut tensors, "", "es")?;
            (theta, opt, search)
        };
        let noise = NoiseTable::shared(es.noise_seed, es.noise_table);
        Ok(Self {
            state,
            theta: Arc::new(theta),
            opt,
            noise,
            search,
            awaiting: None,
            trained: None,
        })
    }

    fn pairs(&self) -> usize {
        self.state.config.ga.population / 2
    }

    fn batch(&self, phase: Phase, jobs: Vec<Job>) -> Batch {
        dense_batch(
            &self.state,
            phase,
            vec![Dense::new(self.theta.clone())],
            jobs,
        )
    }

    fn validation_runs(&self) -> Vec<std::ops::Range<usize>> {
        let ga = &self.state.config.ga;
        lockstep_chunks(ga.validation_episodes, ga.lockstep, 1)
    }
}

impl Strategy for Es {
    fn ask(&self) -> Batch {
        let cfg = &self.state.config;
        let g = self.state.generation;
        match &self.trained {
            None => {
                let offsets = pair_offsets(&self.state, &self.noise, self.theta.len());
                let jobs = mirrored_jobs(&self.state, &offsets, self.search.cap, false);
                self.batch(Phase::Train, jobs)
            }
            Some(_) => {
                let jobs = eval_jobs(&self.state, 0, false, |e| {
                    derive(cfg.seed, &[tags::VALIDATION, g, 0, e])
                });
                self.batch(Phase::Validate, jobs)
            }
        }
    }

    fn tell(&mut self, results: Vec<Vec<Episode>>) -> Result<Option<GenerationLog>, GaError> {
        if self.awaiting.is_some() {
            return Err(GaError::Sequence {
                generation: self.state.generation,
                msg: "a batch was told while the update's sum was pending".into(),
            });
        }
        let (phase, expected) = match &self.trained {
            None => (Phase::Train, 2 * self.pairs()),
            Some(_) => (Phase::Validate, self.validation_runs().len()),
        };
        if results.len() != expected {
            return Err(GaError::ResultCount {
                phase: phase.label(),
                generation: self.state.generation,
                expected,
                got: results.len(),
            });
        }
        let frames: u64 = results.iter().flatten().map(|e| e.frames).sum();
        let Some(t) = self.trained.take() else {
            let returns = job_returns(&results);
            let episode_frames = results.iter().flatten().map(|e| e.frames).collect();
            let ranks = centered_ranks(&returns);
            let sum = update_sum(&self.state, &self.noise, &ranks, self.theta.len());
            let trained = Trained {
                returns,
                frames,
                episode_frames,
                // Set by `tell_sum` from the update.
                last: LastUpdate::default(),
            };
            self.awaiting = Some((sum, trained));
            return Ok(None);
        };
        let g = self.state.generation;
        let scores: Vec<f64> = results.iter().flatten().map(|e| e.ret).collect();
        if scores.is_empty() {
            return Err(GaError::NoEpisodes(g));
        }
        let elite = dense_elite(g, 0, &self.theta, scores);
        let cfg = &self.state.config;
        self.search.cap = next_cap(
            &cfg.es,
            cfg.env.train_frame_cap(),
            self.search.cap,
            &t.episode_frames,
        );
        self.search.t = self.opt.t;
        self.search.last = Some(t.last);
        let s = &mut self.state;
        s.frames += t.frames + frames;
        s.generation += 1;
        s.search = serde_json::to_value(&self.search).map_err(|e| GaError::State {
            algorithm: "es",
            msg: e.to_string(),
        })?;
        let log = log_row(g, s.frames, &elite, &t.returns);
        s.elite = Some(elite);
        Ok(Some(log))
    }

    fn pending_sum(&self) -> Option<NoiseSum> {
        self.awaiting.as_ref().map(|(sum, _)| sum.clone())
    }

    fn tell_sum(&mut self, sum: Vec<f32>) -> Result<Option<GenerationLog>, GaError> {
        if self.awaiting.is_none() {
            return Err(GaError::Sequence {
                generation: self.state.generation,
                msg: "a sum was told, and none was pending".into(),
            });
        }
        check_sum(&self.state, &sum, self.theta.len())?;
        let (_, mut trained) = self.awaiting.take().expect("checked above");
        let (theta, last) = apply_update(&self.state, &sum, &self.theta, &mut self.opt);
        self.theta = theta;
        trained.last = last;
        self.trained = Some(trained);
        Ok(None)
    }

    fn state(&self) -> &GaState {
        &self.state
    }

    fn add_wall_seconds(&mut self, seconds: f64) {
        self.state.wall_seconds += seconds;
    }

    fn finished(&self) -> bool {
        self.trained.is_none() && self.awaiting.is_none() && self.state.finished()
    }

    fn elite_params(&self) -> Option<Arc<Vec<f32>>> {
        self.state.elite.as_ref().map(|_| self.theta.clone())
    }

    fn tensors(&self) -> Vec<(String, Arc<Vec<f32>>)> {
        mean_tensors(&self.theta, &self.opt, "")
    }

    fn scalars(&self) -> Vec<(String, f64)> {
        es_scalars(self.search.cap, self.search.last)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_are_centred_stable_and_nan_lowest() {
        let r = centered_ranks(&[3.0, 1.0, 2.0, 1.0, f64::NAN]);
        // NaN 0, the 1.0 at index 1 rank 1, the one at index 3 rank 2, 2.0 rank 3, 3.0 rank 4.
        assert_eq!(r, vec![0.5, -0.25, 0.25, 0.0, -0.5]);
        assert_eq!(centered_ranks(&[7.0]), vec![0.0]);
        assert_eq!(centered_ranks(&[-0.0, 0.0]), vec![-0.5, 0.5]);
        assert_eq!(pair_weights(&r[..4]), vec![0.75, 0.25]);
    }

    #[test]
    fn gradient_sums_pairs_and_divides_by_returns() {
        let table: Vec<f32> = (0..10).map(|i| i as f32).collect();
        let g = gradient(&table, &[0, 5], &[1.0, -0.5], 3, 4);
        // (1*[0,1,2] - 0.5*[5,6,7]) / 4
        assert_eq!(g, vec![-0.625, -0.5, -0.375]);
    }

    #[test]
    fn schedules_and_caps() {
        let mut es = EsConfig::default();
        assert_eq!(sigma_at(&es, 0.02, 10), 0.02);
        es.sigma_schedule = SigmaSchedule::Linear;
        es.sigma_final = 0.01;
        es.sigma_frames = 100;
        assert_eq!(sigma_at(&es, 0.02, 50), 0.015);
        assert_eq!(sigma_at(&es, 0.02, 500), 0.01);
        es.sigma_schedule = SigmaSchedule::Exponential;
        assert!((sigma_at(&es, 0.02, 50) - 0.02 * 0.5f32.sqrt()).abs() < 1e-8);
        assert_eq!(next_cap(&es, 20_000, 20_000, &[5, 6]), 20_000);
        es.cap = EpisodeCap::Adaptive;
        es.cap_initial = 1000;
        assert_eq!(initial_cap(&es, 20_000), 1000);
        assert_eq!(next_cap(&es, 20_000, 1000, &[1000, 3]), 2000);
        assert_eq!(next_cap(&es, 20_000, 1000, &[999, 3]), 1000);
        assert_eq!(next_cap(&es, 20_000, 16_000, &[16_000]), 20_000);
        es.cap = EpisodeCap::TwiceMean;
        assert_eq!(next_cap(&es, 20_000, 1000, &[100, 201]), 301);
        assert_eq!(next_cap(&es, 20_000, 1000, &[20_000]), 20_000);
    }

    #[test]
    fn adam_first_step_is_stepsize_times_sign() {
        let es = EsConfig::default();
        let mut opt = Optimizer::new(&es, 2);
        let mut theta = vec![0.0f32, 0.0];
        let s = opt.update(&mut theta, &[1.0, -2.0], 0.0);
        // t = 1: a = lr * sqrt(1 - b2) / (1 - b1); m = 0.1 x, v = 0.001 x^2: step = -lr * sign(x)
        assert!((theta[0] - 0.01).abs() < 1e-7 && (theta[1] + 0.01).abs() < 1e-7);
        assert!(s.ratio.is_infinite() && (s.update_norm - 0.02f64.sqrt() * 0.1).abs() < 1e-6);
        assert_eq!(opt.t, 1);
    }
}
