//! NS-ES, NSR-ES and NSRA-ES (Conti et al. 2018, "Improving Exploration in Evolution
//! Strategies for Deep RL via a Population of Novelty-Seeking Agents"; its code,
//! uber-research/deep-neuroevolution `es_distributed/nses.py`, ran NS-ES and NSR-ES;
//! NSRA-ES was never released). `docs/algorithms.md` gives every rule.
//!
//! A meta-population of M means, each with its own optimiser state, and an archive of
//! behaviour characterisations ([`super::novelty`]). The run starts with a *bootstrap*
//! batch: each mean plays `ga.validation_episodes` episodes, its mean BC (over the first
//! `ns.bc_episodes`) joins the archive and its mean return is its score. Then each
//! generation:
//! 1. the member to update is drawn with probability proportional to its novelty against
//!    the archive (`[META, g]`);
//! 2. its N / 2 mirrored pairs play their training episodes as OpenAI-ES's do
//!    ([`super::es`]), recording each episode's BC;
//! 3. each perturbation's novelty is the mean distance of its mean BC to its k nearest
//!    in the archive; the update's weights are the centred ranks of the novelty (NS-ES),
//!    of their mean with the reward's (NSR-ES), or of `w reward + (1 - w) novelty` with
//!    NSRA's adaptive `w` (NSRA-ES); then the member's optimiser steps as in ES;
//! 4. the updated member plays the validation episodes: its BC joins the archive, its
//!    mean return is its new score, and NSRA's `w` follows it.
//!
//! The elite is the member with the best score (ties: the lower index), scored like
//! every elite.
use super::checkpoint::GaState;
use super::es::{
    apply_update, centered_ranks, check_sum, check_table, dense_batch, dense_elite, es_scalars,
    eval_jobs, initial_cap, job_returns, log_row, mean_tensors, mirrored_jobs, next_cap,
    pair_offsets, resume_optimizer, take_vector, update_sum, LastUpdate, Optimizer, THETA,
};
use super::log::GenerationLog;
use super::novelty::{combine, mean_bc, select_meta, AdaptiveWeight, Archive};
use super::strategy::Strategy;
use super::{mean, GaError};
use crate::config::Algorithm;
use crate::eval::{lockstep_chunks, Batch, Dense, Episode, Job, NoiseSum, Phase};
use crate::genome::tensors::Tensors;
use crate::genome::{init_params, NoiseTable};
use crate::nn::Layout;
use crate::seed::{derive, tags};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// One member of the meta-population, as the checkpoint's JSON keeps it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Member {
    /// Its behaviour after its last evaluation.
    pub bc: Vec<f32>,
    /// Its last evaluation's mean return.
    pub score: f64,
    /// Its last evaluation's returns.
    pub scores: Vec<f64>,
    /// Its optimiser's updates.
    pub t: u64,
}

/// What a novelty-search ES run keeps as JSON in the checkpoint (`GaState::search`);
/// the means and their optimiser moments are in the sidecar (`theta_<m>`, `m_<m>`,
/// `v_<m>`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NsSearch {
    pub archive: Archive,
    /// Empty until the bootstrap batch is told.
    pub members: Vec<Member>,
    /// The member the current generation updates.
    pub selected: usize,
    /// NSRA-ES's weight on reward.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight: Option<AdaptiveWeight>,
    /// The next generation's training frame cap (`es.cap`).
    pub cap: u64,
    /// The last update's figures.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last: Option<LastUpdate>,
    /// The last generation's mean novelty of its perturbations.
    #[serde(default)]
    pub novelty_mean: f64,
}

enum Pending {
    /// The bootstrap batch was told (generation 0 only; its frames are `boot_frames`).
    Bootstrapped,
    /// The training batch was told: the selected member's update sum is pending.
    Summing {
        sum: NoiseSum,
        returns: Vec<f64>,
        frames: u64,
        episode_frames: Vec<u64>,
        novelty_mean: f64,
    },
    /// The training batch was told and the member updated.
    Trained {
        returns: Vec<f64>,
        frames: u64,
        episode_frames: Vec<u64>,
        last: LastUpdate,
        novelty_mean: f64,
    },
}

/// NS-ES, NSR-ES or NSRA-ES as a [`Strategy`]. (A warm start puts every member at
/// its mean: their first selections are then uniform, every behaviour alike until their
/// perturbations differ.)
pub struct NsEs {
    state: GaState,
    kind: Algorithm,
    thetas: Vec<Arc<Vec<f32>>>,
    opts: Vec<Optimizer>,
    noise: Arc<NoiseTable>,
    search: NsSearch,
    /// Frames of this generation's bootstrap batch (generation 0).
    boot_frames: u64,
    pending: Option<Pending>,
}

fn name(kind: Algorithm) -> &'static str {
    kind.name()
}

impl NsEs {
    /// A fresh run (member `m` from the net's initialisation under `[INIT, 0, m]`) or one
    /// resumed from its checkpoint's vectors.
    pub fn new(
        state: GaState,
        tensors: Tensors,
        layout: &Layout,
        mean: Option<Vec<f32>>,
    ) -> Result<Self, GaError> {
        let cfg = &state.config;
        let (es, ns) = (&cfg.es, &cfg.ns);
        let kind = cfg.ga.algorithm;
        let n = layout.total();
        check_table(es, n)?;
        let bad = |msg: String| GaError::State {
            algorithm: name(kind),
            msg,
        };
        let m = ns.meta_population;
        let fresh = state.generation == 0 && state.tensors.is_none();
        let (thetas, opts, search) = if fresh {
            // A warm start puts every member at its mean (their perturbations differ).
            let thetas = (0..m as u64)
                .map(|i| match &mean {
                    Some(w) => Arc::new(w.clone()),
                    None => {
                        let mut t = vec![0f32; n];
                        init_params(layout, derive(cfg.seed, &[tags::INIT, 0, i]), &mut t);
                        Arc::new(t)
                    }
                })
                .collect();
            let search = NsSearch {
                weight: (kind == Algorithm::NsraEs).then(|| AdaptiveWeight::new(ns.weight)),
                cap: initial_cap(es, cfg.env.train_frame_cap()),
                ..Default::default()
            };
            (
                thetas,
                (0..m).map(|_| Optimizer::new(es, n)).collect(),
                search,
            )
        } else {
            let search: NsSearch =
                serde_json::from_value(state.search.clone()).map_err(|e| bad(e.to_string()))?;
            if search.members.len() != m || search.selected >= m {
                return Err(bad(format!(
                    "{} members (selected {}) for ns.meta_population = {m}",
                    search.members.len(),
                    search.selected
                )));
            }
            let mut tensors = tensors;
            let mut thetas = Vec::with_capacity(m);
            let mut opts = Vec::with_capacity(m);
            for (i, member) in search.members.iter().enumerate() {
                let suffix = format!("_{i}");
                let theta = take_vector(&mut tensors, &format!("{THETA}{suffix}"), n, name(kind))?;
                thetas.push(Arc::new(theta));
                opts.push(resume_optimizer(
                    es,
                    n,
                    member.t,
                    &mut tensors,
                    &suffix,
                    name(kind),
                )?);
            }
            (thetas, opts, search)
        };
        Ok(Self {
            noise: NoiseTable::shared(es.noise_seed, es.noise_table),
            state,
            kind,
            thetas,
            opts,
            search,
            boot_frames: 0,
            pending: None,
        })
    }

    fn pairs(&self) -> usize {
        self.state.config.ga.population / 2
    }

    fn batch(&self, phase: Phase, dense: Vec<Dense>, jobs: Vec<Job>) -> Batch {
        dense_batch(&self.state, phase, dense, jobs)
    }

    fn runs(&self) -> usize {
        let ga = &self.state.config.ga;
        lockstep_chunks(ga.validation_episodes, ga.lockstep, 1).len()
    }

    /// A member's evaluation: its mean return and the mean BC of its first
    /// `ns.bc_episodes` episodes.
    fn evaluation(&self, episodes: &[Episode]) -> Result<Member, GaError> {
        let k = self.state.config.ns.bc_episodes;
        let bc = mean_bc(episodes.iter().take(k).map(|e| e.bc.as_slice()))
            .map_err(|e| GaError::Config(e.to_string()))?;
        let scores: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
        Ok(Member {
            bc,
            score: mean(&scores),
            scores,
            t: 0,
        })
    }

    /// The next member to update, drawn by novelty against the archive.
    fn select(&self) -> usize {
        let k = self.state.config.ns.k;
        let novelty: Vec<f64> = self
            .search
            .members
            .iter()
            .map(|m| self.search.archive.novelty(&m.bc, k))
            .collect();
        let draw = derive(self.state.config.seed, &[tags::META, self.state.generation]);
        select_meta(&novelty, draw)
    }

    /// The member with the best score (ties: the lower index; NaN last).
    fn best(&self) -> usize {
        let scores: Vec<f64> = self.search.members.iter().map(|m| m.score).collect();
        super::rank(&scores).first().copied().unwrap_or(0)
    }

    fn novelty_error(e: super::novelty::NoveltyError) -> GaError {
        GaError::Config(e.to_string())
    }
}

impl Strategy for NsEs {
    fn ask(&self) -> Batch {
        let seed = self.state.config.seed;
        let g = self.state.generation;
        if self.search.members.is_empty() {
            let dense: Vec<Dense> = self.thetas.iter().map(|t| Dense::new(t.clone())).collect();
            let jobs = (0..self.thetas.len())
                .flat_map(|m| {
                    eval_jobs(&self.state, m, true, |e| {
                        derive(seed, &[tags::BOOTSTRAP, m as u64, e])
                    })
                })
                .collect();
            return self.batch(Phase::Validate, dense, jobs);
        }
        let sel = self.search.selected;
        let dense = vec![Dense::new(self.thetas[sel].clone())];
        match &self.pending {
            Some(Pending::Trained { .. }) => {
                let jobs = eval_jobs(&self.state, 0, true, |e| {
                    derive(seed, &[tags::VALIDATION, g, 0, e])
                });
                self.batch(Phase::Validate, dense, jobs)
            }
            _ => {
                let n = self.thetas[sel].len();
                let offsets = pair_offsets(&self.state, &self.noise, n);
                let jobs = mirrored_jobs(&self.state, &offsets, self.search.cap, true);
                self.batch(Phase::Train, dense, jobs)
            }
        }
    }

    fn tell(&mut self, results: Vec<Vec<Episode>>) -> Result<Option<GenerationLog>, GaError> {
        if matches!(self.pending, Some(Pending::Summing { .. })) {
            return Err(GaError::Sequence {
                generation: self.state.generation,
                msg: "a batch was told while the update's sum was pending".into(),
            });
        }
        let runs = self.runs();
        let boot = self.search.members.is_empty();
        let trained = matches!(self.pending, Some(Pending::Trained { .. }));
        let (phase, expected) = if boot {
            (Phase::Validate, runs * self.thetas.len())
        } else if trained {
            (Phase::Validate, runs)
        } else {
            (Phase::Train, 2 * self.pairs())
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
        let k = self.state.config.ns.k;
        if boot {
            let mut archive = self.search.archive.clone();
            let mut members = Vec::with_capacity(self.thetas.len());
            for chunk in results.chunks(runs) {
                let eps: Vec<Episode> = chunk.iter().flatten().cloned().collect();
                let member = self.evaluation(&eps)?;
                archive.push(&member.bc).map_err(Self::novelty_error)?;
                members.push(member);
            }
            self.search.archive = archive;
            self.search.members = members;
            self.search.selected = self.select();
            self.boot_frames = frames;
            self.pending = Some(Pending::Bootstrapped);
            return Ok(None);
        }
        if !trained {
            let returns = job_returns(&results);
            let mut novelty = Vec::with_capacity(results.len());
            for eps in &results {
                let bc =
                    mean_bc(eps.iter().map(|e| e.bc.as_slice())).map_err(Self::novelty_error)?;
                self.search
                    .archive
                    .check(&bc)
                    .map_err(Self::novelty_error)?;
                novelty.push(self.search.archive.novelty(&bc, k));
            }
            let rn = centered_ranks(&novelty);
            let shaped = match self.kind {
                Algorithm::NsEs => rn,
                Algorithm::NsrEs => combine(&centered_ranks(&returns), &rn, 0.5),
                _ => {
                    let w = self.search.weight.as_ref().map_or(1.0, |w| w.w);
                    combine(&centered_ranks(&returns), &rn, w)
                }
            };
            let n = self.thetas[self.search.selected].len();
            self.pending = Some(Pending::Summing {
                sum: update_sum(&self.state, &self.noise, &shaped, n),
                returns,
                frames,
                episode_frames: results.iter().flatten().map(|e| e.frames).collect(),
                novelty_mean: mean(&novelty),
            });
            return Ok(None);
        }
        let Some(Pending::Trained {
            returns,
            frames: train_frames,
            episode_frames,
            last,
            novelty_mean,
        }) = self.pending.take()
        else {
            unreachable!("checked above: the training batch was told");
        };
        let g = self.state.generation;
        let eps: Vec<Episode> = results.iter().flatten().cloned().collect();
        if eps.is_empty() {
            return Err(GaError::NoEpisodes(g));
        }
        let sel = self.search.selected;
        let mut updated = self.evaluation(&eps)?;
        updated.t = self.opts[sel].t;
        self.search
            .archive
            .push(&updated.bc)
            .map_err(Self::novelty_error)?;
        let (delta, patience) = (self.state.config.ns.delta, self.state.config.ns.patience);
        if let Some(w) = self.search.weight.as_mut() {
            w.update(updated.score, delta, patience);
        }
        self.search.members[sel] = updated;
        let best = self.best();
        let scores = self.search.members[best].scores.clone();
        let elite = dense_elite(g, best, &self.thetas[best], scores);
        let cfg = &self.state.config;
        self.search.cap = next_cap(
            &cfg.es,
            cfg.env.train_frame_cap(),
            self.search.cap,
            &episode_frames,
        );
        self.search.last = Some(last);
        self.search.novelty_mean = novelty_mean;
        let boot = std::mem::take(&mut self.boot_frames);
        {
            let s = &mut self.state;
            s.frames += boot + train_frames + frames;
            s.generation += 1;
        }
        // The next generation's member, drawn with the next generation's seed.
        self.search.selected = self.select();
        let algorithm = name(self.kind);
        self.state.search = serde_json::to_value(&self.search).map_err(|e| GaError::State {
            algorithm,
            msg: e.to_string(),
        })?;
        let s = &mut self.state;
        let log = log_row(g, s.frames, &elite, &returns);
        s.elite = Some(elite);
        Ok(Some(log))
    }

    fn pending_sum(&self) -> Option<NoiseSum> {
        match &self.pending {
            Some(Pending::Summing { sum, .. }) => Some(sum.clone()),
            _ => None,
        }
    }

    fn tell_sum(&mut self, sum: Vec<f32>) -> Result<Option<GenerationLog>, GaError> {
        let sel = self.search.selected;
        if !matches!(self.pending, Some(Pending::Summing { .. })) {
            return Err(GaError::Sequence {
                generation: self.state.generation,
                msg: "a sum was told, and none was pending".into(),
            });
        }
        check_sum(&self.state, &sum, self.thetas[sel].len())?;
        let Some(Pending::Summing {
            returns,
            frames,
            episode_frames,
            novelty_mean,
            ..
        }) = self.pending.take()
        else {
            unreachable!("checked above: a sum is pending");
        };
        let (theta, last) = apply_update(&self.state, &sum, &self.thetas[sel], &mut self.opts[sel]);
        self.thetas[sel] = theta;
        self.pending = Some(Pending::Trained {
            returns,
            frames,
            episode_frames,
            last,
            novelty_mean,
        });
        Ok(None)
    }

    fn state(&self) -> &GaState {
        &self.state
    }

    fn add_wall_seconds(&mut self, seconds: f64) {
        self.state.wall_seconds += seconds;
    }

    fn finished(&self) -> bool {
        self.pending.is_none() && self.state.finished()
    }

    fn elite_params(&self) -> Option<Arc<Vec<f32>>> {
        let e = self.state.elite.as_ref()?;
        self.thetas.get(e.individual).cloned()
    }

    fn tensors(&self) -> Vec<(String, Arc<Vec<f32>>)> {
        self.thetas
            .iter()
            .zip(&self.opts)
            .enumerate()
            .flat_map(|(i, (t, o))| mean_tensors(t, o, &format!("_{i}")))
            .collect()
    }

    fn scalars(&self) -> Vec<(String, f64)> {
        let s = &self.search;
        let mut out = es_scalars(s.cap, s.last);
        out.push(("ns/archive_size".to_string(), s.archive.len() as f64));
        out.push(("ns/novelty_mean".to_string(), s.novelty_mean));
        if let Some(w) = &s.weight {
            out.push(("ns/reward_weight".to_string(), w.w));
        }
        out
    }
}
