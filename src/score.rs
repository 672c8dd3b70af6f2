//! Scoring an elite: independent no-op episodes under a named protocol.
//!
//! `thesis`: 1..30 no-ops, no sticky actions, 108,000-frame cap (thesis chapter 7).
//! `v5`: the same with sticky actions p = 0.25 (Machado et al. 2018).
//! Episode `e` is seeded with `derive(eval_seed, [EVAL, e])`; the default `eval_seed` is
//! the same for every elite, so two elites are scored on the same episode seeds.
use crate::config::EnvConfig;
use crate::elite::{EliteError, EliteFile};
use crate::eval::{parallel_map, Episode};
use crate::genome::derive;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

/// Default seed of evaluation episodes.
pub const DEFAULT_EVAL_SEED: u64 = 20_171_218;
const EVAL_TAG: u64 = 7;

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
            if let Ok(spec) = crate::games::parse_game(&a.game) {
                a.game = spec.rom;
            }
            a.sticky = match protocol {
                Protocol::Thesis => 0.0,
                Protocol::V5 => crate::games::V5_STICKY,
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
    /// Worker threads (0 = one per core); never changes the scores.
    pub threads: usize,
    pub show_progress: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            protocol: Protocol::Thesis,
            episodes: 30,
            eval_seed: DEFAULT_EVAL_SEED,
            threads: 0,
            show_progress: false,
        }
    }
}

/// Seeds of the evaluation episodes.
pub fn episode_seeds(eval_seed: u64, episodes: usize) -> Vec<u64> {
    (0..episodes as u64)
        .map(|e| derive(eval_seed, &[EVAL_TAG, e]))
        .collect()
}

/// Plays the episodes of an elite (results in episode order).
pub fn evaluate(
    elite: &EliteFile,
    params: &[f32],
    label: &str,
    opts: &EvalOptions,
) -> Result<EvalReport, EliteError> {
    tch::set_num_threads(1);
    let (env, cap) = protocol_env(&elite.env, opts.protocol);
    let seeds = episode_seeds(opts.eval_seed, opts.episodes);
    let threads = if opts.threads == 0 {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    } else {
        opts.threads
    };
    let threads = threads.min(opts.episodes.max(1));
    let mut workers = (0..threads)
        .map(|_| elite.worker(&env, params))
        .collect::<Result<Vec<_>, _>>()?;
    let bar = opts.show_progress.then(|| {
        let b = ProgressBar::new(opts.episodes as u64);
        b.set_style(
            ProgressStyle::with_template("eval [{bar:30}] {pos}/{len} episodes {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    });
    let eps: Vec<Episode> = parallel_map(&mut workers, seeds.len(), bar.as_ref(), |w, i| {
        w.play(seeds[i], cap)
    })?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let scores: Vec<f64> = eps.iter().map(|e| e.ret).collect();
    let (mean, std) = mean_std(&scores);
    Ok(EvalReport {
        elite: label.to_string(),
        game: elite.env.name(),
        arch: elite.net.tag(),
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
    })
}
