//! Scoring an elite: independent no-op episodes under a named protocol.
//!
//! `thesis`: 1..30 no-ops, no sticky actions, 108,000-frame cap (thesis chapter 7).
//! `v5`: the same with sticky actions p = 0.25 (Machado et al. 2018).
//! Episode `e` is seeded with `derive(eval_seed, [EVAL, e])`; the default `eval_seed` is
//! the same for every elite, so two elites are scored on the same episode seeds.
use crate::config::EnvConfig;
use crate::eval::{make_env, parallel_map, play_random, Episode, EvalError, Worker};
use crate::genome::elite::EliteFile;
use crate::seed::{derive, tags};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};

/// Default seed of evaluation episodes.
pub const DEFAULT_EVAL_SEED: u64 = 20_171_218;

/// Evaluation protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// No sticky actions (thesis chapter 7).
    Thesis,
    /// Sticky actions with p = 0.25 (ALE v5).
    V5,
}

/// The result of `deepga eval`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub elite: String,
    pub game: String,
    pub arch: String,
    pub protocol: Protocol,
    pub frame_cap: u64,
    pub eval_seed: u64,
    pub episode_seeds: Vec<u64>,
    pub scores: Vec<f64>,
    pub frames: Vec<u64>,
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
}

impl EvalReport {
    /// The report of `eps`, the episodes of `seeds` played in order.
    pub fn new(
        label: &str,
        elite: &EliteFile,
        arch: String,
        opts: &EvalOptions,
        cap: u64,
        seeds: Vec<u64>,
        eps: &[Episode],
    ) -> Self {
        let scores: Vec<f64> = eps.iter().map(|e| e.ret).collect();
        let (mean, std) = mean_std(&scores);
        EvalReport {
            elite: label.to_string(),
            game: elite.env.name(),
            arch,
            protocol: opts.protocol,
            frame_cap: cap,
            eval_seed: opts.eval_seed,
            episode_seeds: seeds,
            frames: eps.iter().map(|e| e.frames).collect(),
            min: scores.iter().cloned().fold(f64::INFINITY, f64::min),
            max: scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            scores,
            mean,
            std,
        }
    }
}

/// Sample mean and standard deviation (n - 1).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

/// The environment config of an elite under a protocol.
pub fn protocol_env(env: &EnvConfig, protocol: Protocol) -> (EnvConfig, u64) {
    match env {
        EnvConfig::Atari(a) => {
            let mut a = a.clone();
            if let Ok(spec) = crate::atari::games::parse_game(&a.game) {
                a.game = spec.rom;
            }
            a.sticky = match protocol {
                Protocol::Thesis => 0.0,
                Protocol::V5 => crate::atari::games::V5_STICKY,
            };
            let cap = a.eval_frame_cap;
            (EnvConfig::Atari(a), cap)
        }
        EnvConfig::RcPixel(p) => (EnvConfig::RcPixel(*p), 0),
    }
}

/// How to score an elite.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub protocol: Protocol,
    pub episodes: usize,
    pub eval_seed: u64,
    /// Worker threads (0 = one per logical CPU); never changes the scores.
    pub threads: usize,
    /// Episodes a worker plays in lockstep; never changes the scores.
    pub lockstep: usize,
    pub show_progress: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            protocol: Protocol::Thesis,
            episodes: 30,
            eval_seed: DEFAULT_EVAL_SEED,
            threads: 0,
            lockstep: crate::config::DEFAULT_LOCKSTEP,
            show_progress: false,
        }
    }
}

impl EvalOptions {
    /// Refuses options that would play nothing (before any work starts).
    pub fn check(&self) -> Result<(), EvalError> {
        if self.episodes == 0 {
            return Err(EvalError::Options(
                "--episodes 0: an evaluation needs at least 1 episode".into(),
            ));
        }
        if !(1..=256).contains(&self.lockstep) {
            return Err(EvalError::Options(format!(
                "--lockstep {} must be in 1..=256",
                self.lockstep
            )));
        }
        Ok(())
    }

    /// Threads to use: `threads`, or one per logical CPU when 0, never more than episodes.
    pub fn worker_threads(&self) -> usize {
        let t = if self.threads == 0 {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        } else {
            self.threads
        };
        t.min(self.episodes.max(1))
    }
}

/// Seeds of the evaluation episodes.
pub fn episode_seeds(eval_seed: u64, episodes: usize) -> Vec<u64> {
    (0..episodes as u64)
        .map(|e| derive(eval_seed, &[tags::EVALUATION, e]))
        .collect()
}

/// Plays the episodes of an elite (results in episode order).
pub fn evaluate(
    elite: &EliteFile,
    params: &[f32],
    label: &str,
    opts: &EvalOptions,
) -> Result<EvalReport, EvalError> {
    evaluate_timed(elite, params, label, opts, &|_, _| {})
}

/// [`evaluate`], calling `on_share` once per worker thread's share of the episodes (its
/// `job` the share's index, its worker `local/<index>`): the final evaluation's rows of
/// `jobs.csv`.
pub fn evaluate_timed(
    elite: &EliteFile,
    params: &[f32],
    label: &str,
    opts: &EvalOptions,
    on_share: crate::eval::OnJob,
) -> Result<EvalReport, EvalError> {
    opts.check()?;
    tch::set_num_threads(1);
    let (env, cap) = protocol_env(&elite.env, opts.protocol);
    let seeds = episode_seeds(opts.eval_seed, opts.episodes);
    let threads = opts.worker_threads();
    // No more lanes than a worker's share of the episodes, or the first worker would
    // take them all.
    let lanes = opts.lockstep.min(seeds.len().div_ceil(threads)).max(1);
    let mut workers = (0..threads)
        .map(|_| Worker::for_elite(elite, params, &env, lanes, label))
        .collect::<Result<Vec<_>, _>>()?;
    let bar = opts.show_progress.then(|| {
        let b = ProgressBar::new(opts.episodes as u64);
        b.set_style(
            ProgressStyle::with_template("eval [{bar:30}] {pos}/{len} episodes {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    });
    // Every worker plays in lockstep, its lanes taking the next episode from one shared
    // counter; results are put back in episode order.
    let next = std::sync::atomic::AtomicUsize::new(0);
    let n = workers.len();
    let mut played: Vec<(usize, Episode)> = parallel_map(&mut workers, n, |w, i| {
        let start = crate::eval::unix_seconds();
        let share = w.play_shared(&seeds, cap, &next, bar.as_ref())?;
        let time = crate::eval::JobTime {
            job: i,
            worker: format!("local/{i}"),
            start,
            end: crate::eval::unix_seconds(),
            of_job: i,
            first_episode: 0,
        };
        let eps: Vec<Episode> = share.iter().map(|(_, e)| e.clone()).collect();
        if !eps.is_empty() {
            on_share(&time, &eps);
        }
        Ok(share)
    })?
    .into_iter()
    .flatten()
    .collect();
    played.sort_by_key(|&(i, _)| i);
    let eps: Vec<Episode> = played.into_iter().map(|(_, e)| e).collect();
    if eps.len() != seeds.len() {
        return Err(EvalError::Panic);
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    Ok(EvalReport::new(
        label,
        elite,
        elite.net.tag(),
        opts,
        cap,
        seeds,
        &eps,
    ))
}

/// The episode seed whose dropout stream every Robustness Test world uses.
const ROBUSTNESS_DROPOUT_SEED: u64 = 0;

/// A deep-GA network as a pixel policy for the RC Task's Robustness Test. The policy
/// interface has no error path, so the first forward-pass error is kept in `failed`
/// (shared by every copy of the policy) and [`elite_robustness`] returns it: a broken
/// network fails the test instead of playing action 0.
struct NetPolicy {
    net: crate::nn::Network,
    failed: Arc<Mutex<Option<String>>>,
}

impl NetPolicy {
    fn try_act(&mut self, obs: &[f32]) -> Result<usize, crate::nn::NetError> {
        let input = self.net.input_mut(0);
        if input.len() != obs.len() {
            return Err(crate::nn::NetError::Invalid(format!(
                "observation of {} values for a network input of {}",
                obs.len(),
                input.len()
            )));
        }
        input.copy_from_slice(obs);
        self.net.forward(1)?;
        Ok(self.net.action(0))
    }
}

impl crate::rc::pixel::PixelPolicy for NetPolicy {
    /// Every world restarts the recurrent-dropout stream (`evolvable`) from the same
    /// seed: the Robustness Test's worlds carry no seed of their own, and a world's
    /// result must not depend on which copy of the policy (thread) played before.
    fn reset(&mut self) {
        self.net
            .start_episode(0, crate::seed::dropout_seed(ROBUSTNESS_DROPOUT_SEED));
    }

    fn act(&mut self, obs: &[f32]) -> usize {
        self.try_act(obs).unwrap_or_else(|e| {
            if let Ok(mut slot) = self.failed.lock() {
                slot.get_or_insert_with(|| e.to_string());
            }
            0
        })
    }
}

/// The RC Task's Robustness Test (10,000 fixed worlds at river width 3) for a deep-GA
/// elite trained on the pixel RC Task; `label` names the elite in errors.
pub fn elite_robustness(
    elite: &EliteFile,
    params: &[f32],
    worlds: usize,
    label: &str,
) -> Result<crate::rc::robustness::RobustnessReport, EvalError> {
    let elite_err = |msg: String| EvalError::Elite {
        path: label.to_string(),
        msg,
    };
    let EnvConfig::RcPixel(cfg) = &elite.env else {
        return Err(elite_err("the Robustness Test needs an elite trained on the pixel RC Task (env.kind = \"rc_pixel\")".into()));
    };
    tch::set_num_threads(1);
    let failed = Arc::new(Mutex::new(None));
    let policy = || -> Result<NetPolicy, EvalError> {
        let mut net = crate::nn::Network::new(&elite.net, elite.io, 1)?;
        super::give_reference(&mut net, &elite.env)?;
        net.params_mut().copy_from_slice(params);
        Ok(NetPolicy {
            net,
            failed: failed.clone(),
        })
    };
    // Built once here, so the per-chunk constructors below cannot fail.
    crate::rc::pixel::PixelPolicyAgent::new(policy()?, cfg)
        .map_err(|e| elite_err(e.to_string()))?;
    let make = || {
        tch::set_num_threads(1); // per thread (OpenMP), on each rayon worker
        let p = policy().expect("built once above");
        crate::rc::pixel::PixelPolicyAgent::new(p, cfg).expect("checked above")
    };
    let report = crate::rc::robustness::run_robustness(make, worlds, cfg.step_limit, |_| {});
    if let Some(msg) = failed.lock().map_err(|_| EvalError::Panic)?.take() {
        return Err(elite_err(format!(
            "forward pass failed during the Robustness Test: {msg}"
        )));
    }
    Ok(report)
}

/// A uniform-random policy on an elite's task, protocol and episode seeds: the baseline
/// an elite is compared with. The policy's own RNG is seeded from each episode seed.
pub fn evaluate_random(
    elite: &EliteFile,
    label: &str,
    opts: &EvalOptions,
) -> Result<EvalReport, EvalError> {
    opts.check()?;
    let (env_cfg, cap) = protocol_env(&elite.env, opts.protocol);
    let seeds = episode_seeds(opts.eval_seed, opts.episodes);
    let threads = opts.worker_threads();
    let mut envs = (0..threads)
        .map(|_| make_env(&env_cfg))
        .collect::<Result<Vec<_>, _>>()?;
    let eps: Vec<Episode> = parallel_map(&mut envs, seeds.len(), |env, i| {
        let policy_seed = derive(seeds[i], &[tags::EVALUATION]);
        Ok(play_random(env.as_mut(), seeds[i], policy_seed, cap)?)
    })?;
    Ok(EvalReport::new(
        label,
        elite,
        "random".into(),
        opts,
        cap,
        seeds,
        &eps,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Arch, IoShape, NetConfig, Network};
    use crate::rc::pixel::PixelPolicy;

    #[test]
    fn a_failed_forward_pass_is_kept_not_hidden() {
        let io = IoShape {
            channels: 4,
            height: 84,
            width: 84,
            actions: 18,
        };
        let failed = Arc::new(Mutex::new(None));
        let mut p = NetPolicy {
            net: Network::new(&NetConfig::new(Arch::Small, false), io, 1).unwrap(),
            failed: failed.clone(),
        };
        assert_eq!(p.act(&vec![0.0; 4 * 84 * 84]), 0);
        assert!(
            failed.lock().unwrap().is_none(),
            "a good pass records nothing"
        );
        p.act(&[0.0; 10]);
        let msg = failed.lock().unwrap().clone().expect("the error is kept");
        assert!(msg.contains("observation of 10 values"), "{msg}");
    }

    #[test]
    fn zero_episodes_are_refused() {
        let opts = EvalOptions {
            episodes: 0,
            ..Default::default()
        };
        let e = opts.check().unwrap_err().to_string();
        assert!(e.contains("at least 1"), "{e}");
    }
}
