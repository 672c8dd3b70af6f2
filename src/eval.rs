//! Playing episodes with networks: the evaluator interface and its local, threaded form.
//!
//! The GA hands an [`Evaluator`] a list of [`Job`]s. A job names how to build one
//! individual's parameters (a [`Recipe`] over the parent cache) and the seeds of the
//! episodes it plays. Results come back in job order, whatever the completion order,
//! so the number of threads never changes a run. A remote evaluator (workers on other
//! machines holding the same parent cache, rebuilt from seed chains) can implement the
//! same trait.
use crate::config::EnvConfig;
use crate::env::{EnvError, Environment};
use crate::genome::{init_params, mutate};
use crate::net::{IoShape, Layout, NetConfig, NetError, Network};
use indicatif::ProgressBar;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// How to build an individual's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Recipe {
    /// `init(s0)`: a generation-0 individual.
    Init(u64),
    /// Parent `cache[parent]` plus one mutation with `seed`.
    Mutate { parent: usize, seed: u64 },
    /// `cache[index]` unchanged.
    Cached(usize),
}

/// One individual and the episodes it plays.
#[derive(Debug, Clone)]
pub struct Job {
    pub recipe: Recipe,
    pub episode_seeds: Vec<u64>,
    /// Frame cap of these episodes (agent-step frames).
    pub frame_cap: u64,
}

/// What one episode gave.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Episode {
    pub ret: f64,
    /// Emulator frames, reset included.
    pub frames: u64,
    pub steps: u64,
}

/// Errors while evaluating.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Net(#[from] NetError),
    #[error("cannot create environment: {0}")]
    Make(String),
    #[error("recipe refers to parent {0}, but the cache holds {1}")]
    BadParent(usize, usize),
    #[error("an evaluation worker panicked")]
    Panic,
    #[error("stopped by the observer")]
    Stop,
}

/// Plays jobs; results are in job order.
pub trait Evaluator {
    fn evaluate(
        &mut self,
        jobs: &[Job],
        cache: &[Arc<Vec<f32>>],
        sigma: f32,
        progress: Option<&ProgressBar>,
    ) -> Result<Vec<Vec<Episode>>, EvalError>;
    /// The parameter layout of the networks this evaluator runs.
    fn layout(&self) -> &Layout;
}

/// Builds a recipe's parameters into `out`.
pub fn build(
    recipe: Recipe,
    layout: &Layout,
    cache: &[Arc<Vec<f32>>],
    sigma: f32,
    out: &mut [f32],
) -> Result<(), EvalError> {
    match recipe {
        Recipe::Init(s0) => init_params(layout, s0, out),
        Recipe::Mutate { parent, seed } => {
            let p = cache
                .get(parent)
                .ok_or(EvalError::BadParent(parent, cache.len()))?;
            out.copy_from_slice(p);
            mutate(seed, sigma, out);
        }
        Recipe::Cached(i) => {
            let p = cache.get(i).ok_or(EvalError::BadParent(i, cache.len()))?;
            out.copy_from_slice(p);
        }
    }
    Ok(())
}

/// Creates the environment a config names.
pub fn make_env(cfg: &EnvConfig) -> Result<Box<dyn Environment>, EvalError> {
    match cfg {
        EnvConfig::Atari(a) => {
            let env = crate::atari::AtariEnv::new(&a.game, a.train_settings())
                .map_err(|e| EvalError::Make(e.to_string()))?;
            Ok(Box::new(env))
        }
        EnvConfig::RcPixel(p) => {
            let env = crate::rc::RcPixelEnv::new(*p).map_err(|e| EvalError::Make(e.to_string()))?;
            Ok(Box::new(env))
        }
    }
}

/// Input/output shape of a config's networks.
pub fn io_shape(env: &dyn Environment) -> IoShape {
    let [c, h, w] = env.obs_shape();
    IoShape {
        channels: c,
        height: h,
        width: w,
        actions: env.num_actions(),
    }
}

/// One environment and one network, reused for every job.
pub struct Worker {
    pub env: Box<dyn Environment>,
    pub net: Network,
}

impl Worker {
    pub fn new(env_cfg: &EnvConfig, net_cfg: &NetConfig) -> Result<Self, EvalError> {
        let env = make_env(env_cfg)?;
        let net = Network::new(net_cfg, io_shape(env.as_ref()), 1)?;
        Ok(Self { env, net })
    }

    /// Plays one episode with the parameters currently in the network.
    pub fn play(&mut self, seed: u64, frame_cap: u64) -> Result<Episode, EvalError> {
        self.play_with(seed, frame_cap, |_, _| Ok(()))
    }

    /// As `play`, calling `observe(env, reward)` once after the reset (reward 0) and
    /// after each step (the environment is in the state after the step). An observer
    /// error ends the episode with that error.
    pub fn play_with(
        &mut self,
        seed: u64,
        frame_cap: u64,
        mut observe: impl FnMut(&dyn Environment, f64) -> Result<(), EvalError>,
    ) -> Result<Episode, EvalError> {
        self.env.set_frame_cap(frame_cap);
        self.env.reset(seed, self.net.input_mut(0))?;
        observe(self.env.as_ref(), 0.0)?;
        let mut ret = 0.0;
        let mut steps = 0;
        loop {
            self.net.forward(1)?;
            let a = self.net.action(0);
            let s = self.env.step(a, self.net.input_mut(0))?;
            ret += s.reward;
            steps += 1;
            observe(self.env.as_ref(), s.reward)?;
            if s.done {
                break;
            }
        }
        Ok(Episode {
            ret,
            frames: self.env.frames(),
            steps,
        })
    }

    fn run(
        &mut self,
        job: &Job,
        cache: &[Arc<Vec<f32>>],
        sigma: f32,
    ) -> Result<Vec<Episode>, EvalError> {
        let (layout, params) = self.net.layout_and_params_mut();
        build(job.recipe, layout, cache, sigma, params)?;
        job.episode_seeds
            .iter()
            .map(|&s| self.play(s, job.frame_cap))
            .collect()
    }
}

/// Runs `f(worker, i)` for `i in 0..n` on one thread per worker, taking indices in
/// order from a shared counter; results come back in index order, whatever the
/// completion order. The first error (in index order) is returned; after an error the
/// remaining indices are skipped.
pub fn parallel_map<W: Send, T: Send>(
    workers: &mut [W],
    n: usize,
    progress: Option<&ProgressBar>,
    f: impl Fn(&mut W, usize) -> Result<T, EvalError> + Sync,
) -> Result<Vec<T>, EvalError> {
    type Slot<T> = Option<Result<T, EvalError>>;
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Slot<T>>> = Mutex::new((0..n).map(|_| None).collect());
    std::thread::scope(|s| {
        for w in workers.iter_mut() {
            let (next, results, f) = (&next, &results, &f);
            s.spawn(move || loop {
                // OpenMP's thread count is per thread: each worker asks libtorch for one,
                // or every op would fan out over all cores and oversubscribe them.
                tch::set_num_threads(1);
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n {
                    break;
                }
                let r = f(w, i);
                let failed = r.is_err();
                if let Ok(mut guard) = results.lock() {
                    guard[i] = Some(r);
                }
                if let Some(p) = progress {
                    p.inc(1);
                }
                if failed {
                    next.store(n, Ordering::Relaxed);
                    break;
                }
            });
        }
    });
    let results = results.into_inner().map_err(|_| EvalError::Panic)?;
    let mut out = Vec::with_capacity(n);
    let mut missing = false;
    for r in results {
        match r {
            Some(r) => out.push(r?),
            None => missing = true,
        }
    }
    if missing {
        return Err(EvalError::Panic);
    }
    Ok(out)
}

/// Threads on this machine, one worker each.
pub struct LocalEvaluator {
    workers: Vec<Worker>,
    layout: Layout,
}

impl LocalEvaluator {
    /// `threads` workers (0 = one per core). libtorch is limited to one intra-op thread:
    /// parallelism is across individuals.
    pub fn new(
        env_cfg: &EnvConfig,
        net_cfg: &NetConfig,
        threads: usize,
    ) -> Result<Self, EvalError> {
        tch::set_num_threads(1);
        let n = if threads == 0 {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        } else {
            threads
        };
        let workers = (0..n)
            .map(|_| Worker::new(env_cfg, net_cfg))
            .collect::<Result<Vec<_>, _>>()?;
        let layout = workers[0].net.layout().clone();
        Ok(Self { workers, layout })
    }

    pub fn threads(&self) -> usize {
        self.workers.len()
    }

    pub fn io(&self) -> IoShape {
        self.workers[0].net.io()
    }
}

impl Evaluator for LocalEvaluator {
    fn evaluate(
        &mut self,
        jobs: &[Job],
        cache: &[Arc<Vec<f32>>],
        sigma: f32,
        progress: Option<&ProgressBar>,
    ) -> Result<Vec<Vec<Episode>>, EvalError> {
        parallel_map(&mut self.workers, jobs.len(), progress, |w, i| {
            w.run(&jobs[i], cache, sigma)
        })
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }
}
