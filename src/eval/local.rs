//! The evaluator on this machine's threads: one [`Worker`] per thread, each taking the
//! next job from a shared counter; results in job order.
use super::{unix_seconds, Batch, Episode, EvalError, Evaluator, JobTime, NoiseSum, OnJob, Worker};
use crate::config::EnvConfig;
use crate::genome::{Genome, ParamCache};
use crate::nn::{IoShape, Layout, NetConfig};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// Runs `f(worker, i)` for `i in 0..n` on one thread per worker, taking indices in
/// order from a shared counter; results come back in index order, whatever the
/// completion order. The first error (in index order) is returned; after an error the
/// remaining indices are skipped.
pub fn parallel_map<W: Send, T: Send>(
    workers: &mut [W],
    n: usize,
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

/// Threads on this machine, one worker each, and the parameter cache of the pool.
pub struct LocalEvaluator {
    workers: Vec<Worker>,
    cache: ParamCache,
}

impl LocalEvaluator {
    /// `threads` workers (0 = one per logical CPU), each playing a job's episodes `lockstep`
    /// at a time. libtorch is limited to one intra-op thread: parallelism is across
    /// jobs.
    pub fn new(
        env_cfg: &EnvConfig,
        net_cfg: &NetConfig,
        threads: usize,
        lockstep: usize,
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
            .map(|_| Worker::new(env_cfg, net_cfg, lockstep))
            .collect::<Result<Vec<_>, _>>()?;
        let cache = ParamCache::new(workers[0].net.layout().clone());
        Ok(Self { workers, cache })
    }

    pub fn threads(&self) -> usize {
        self.workers.len()
    }
}

impl Evaluator for LocalEvaluator {
    fn evaluate(&mut self, batch: &Batch, on_job: OnJob) -> Result<Vec<Vec<Episode>>, EvalError> {
        let pool = batch.members(self.cache.prepare(&batch.pool, batch.sigma)?);
        let noise = batch.noise_table();
        let (jobs, sigma, noise) = (&batch.jobs, batch.sigma, noise.as_deref());
        let mut threads: Vec<(usize, &mut Worker)> = self.workers.iter_mut().enumerate().collect();
        parallel_map(&mut threads, jobs.len(), |(t, w), i| {
            let start = unix_seconds();
            let episodes = w.run(&jobs[i], &pool, noise, sigma)?;
            let time = JobTime {
                job: i,
                worker: format!("local/{t}"),
                start,
                end: unix_seconds(),
                of_job: i,
                first_episode: 0,
            };
            on_job(&time, &episodes);
            Ok(episodes)
        })
    }

    fn params(&mut self, genome: &Genome, sigma: f32) -> Result<Arc<Vec<f32>>, EvalError> {
        Ok(self.cache.get_or_build(genome, sigma)?)
    }

    fn layout(&self) -> &Layout {
        self.cache.layout()
    }

    fn io(&self) -> IoShape {
        self.workers[0].net.io()
    }

    fn describe(&self) -> String {
        format!("{} threads", self.workers.len())
    }

    /// The jobs of `sum` on this machine's threads, each job on one thread.
    fn noise_sum(&mut self, sum: &NoiseSum, on_job: OnJob) -> Result<Vec<f32>, EvalError> {
        let table = sum.table();
        let ranges = sum.jobs();
        let mut threads: Vec<usize> = (0..self.workers.len()).collect();
        let parts = parallel_map(&mut threads, ranges.len(), |t, i| {
            let start = unix_seconds();
            let part = sum.compute(&table, ranges[i].clone());
            let time = JobTime {
                job: i,
                worker: format!("local/{t}"),
                start,
                end: unix_seconds(),
                of_job: i,
                first_episode: 0,
            };
            on_job(&time, &[]);
            Ok(part)
        })?;
        Ok(parts.concat())
    }
}
