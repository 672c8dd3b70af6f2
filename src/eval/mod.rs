//! Playing episodes with networks: the evaluator interface, the workers, the scoring
//! protocols and the pictures made from play.
//!
//! The GA hands an [`Evaluator`] one [`Batch`] at a time: a *pool* of genomes and a list
//! of [`Job`]s. A job names how to build one individual's parameters (a
//! [`Recipe`] over the pool) and the seeds of the episodes it plays. Results come back
//! in job order, whatever the completion order, so the number of threads (or machines)
//! never changes a run. [`LocalEvaluator`] plays on this machine's threads; a remote
//! evaluator holds the same kind of parameter cache on each worker, rebuilt from the
//! pool's seed chains.
//!
//! - [`worker`]: one network and its environments; lockstep play of a job's episodes.
//! - [`local`]: the threaded evaluator and [`local::parallel_map`].
//! - [`score`]: scoring a finished elite under a protocol (`deepga eval`).
//! - [`media`]: GIFs of an elite playing and activation pictures of its network.
use crate::environment::EnvError;
use crate::genome::{BuildError, Genome, NoiseTable, Recipe};
use crate::nn::{IoShape, Layout, NetError};
use std::sync::Arc;

pub mod local;
pub mod media;
pub mod score;
pub mod worker;

pub use local::{parallel_map, LocalEvaluator};
pub use worker::{
    give_reference, io_shape, make_env, play_random, reference_batch, Worker, REFERENCE_SEED,
};

/// One individual and the episodes it plays.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Job {
    pub recipe: Recipe,
    pub episode_seeds: Vec<u64>,
    /// Frame cap of these episodes (agent-step frames; 0 = none).
    pub frame_cap: u64,
    /// Record each episode's behaviour characterisation ([`Episode::bc`], novelty
    /// search). Absent in older messages: false.
    #[serde(default)]
    pub behaviour: bool,
}

/// Which phase of a generation a batch belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Every individual's training episodes (recipes over the parents).
    Train,
    /// The elite candidates' validation episodes (recipes over the candidates).
    Validate,
    /// The finished run's final evaluation of its elite (on a cluster: one job per
    /// episode, played under the thesis protocol; locally by `score::evaluate`).
    Final,
    /// An evolution strategy's update: the ranges of a [`NoiseSum`] (no episodes).
    Update,
}

impl Phase {
    pub fn label(self) -> &'static str {
        match self {
            Phase::Train => "train",
            Phase::Validate => "validate",
            Phase::Final => "final",
            Phase::Update => "update",
        }
    }
}

/// What a strategy asks to be played: jobs whose recipes refer to the batch's members,
/// the seed chains of `pool` first, then the `dense` vectors (member `pool.len() + j` is
/// `dense[j]`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Batch {
    pub generation: u64,
    pub phase: Phase,
    /// Mutation power of the recipes' mutations and perturbations.
    pub sigma: f32,
    /// The genomes `Recipe::Mutate { parent }` and `Recipe::Cached` index.
    pub pool: Vec<Genome>,
    /// Members that are parameter vectors, not seed chains (an evolution strategy's
    /// mean): indexed after the pool's chains.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dense: Vec<Dense>,
    /// The noise table `Recipe::Noise` reads, when a job has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseSpec>,
    pub jobs: Vec<Job>,
}

impl Batch {
    /// A batch of seed-chain members only.
    pub fn of_chains(
        generation: u64,
        phase: Phase,
        sigma: f32,
        pool: Vec<Genome>,
        jobs: Vec<Job>,
    ) -> Self {
        Self {
            generation,
            phase,
            sigma,
            pool,
            dense: Vec::new(),
            noise: None,
            jobs,
        }
    }

    /// The batch's members as parameter vectors, in recipe index order: the chains'
    /// (as `chains` built them), then the dense ones'.
    pub fn members(&self, chains: Vec<Arc<Vec<f32>>>) -> Vec<Arc<Vec<f32>>> {
        let mut out = chains;
        out.extend(self.dense.iter().map(|d| d.params.clone()));
        out
    }

    /// The batch's noise table (made once per process and kept), if it names one.
    pub fn noise_table(&self) -> Option<Arc<NoiseTable>> {
        self.noise.map(|n| NoiseTable::shared(n.seed, n.len))
    }
}

/// A parameter vector that is not a seed chain, named by the FNV-1a hash of its bits
/// (`genome::param_hash`). The vector itself is not serialised: a remote worker fetches
/// it by its hash.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Dense {
    pub hash: u64,
    #[serde(skip)]
    pub params: Arc<Vec<f32>>,
}

impl Dense {
    /// `params` with its hash.
    pub fn new(params: Arc<Vec<f32>>) -> Self {
        Self {
            hash: crate::genome::param_hash(&params),
            params,
        }
    }
}

/// Which noise table a batch's perturbations read: its seed and length in draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct NoiseSpec {
    pub seed: u64,
    pub len: usize,
}

/// Parameters per job of a [`NoiseSum`] (16 blocks of the noise kernel): fixed, so a
/// run's recorded update jobs replay alike at any cluster size (`deepga cluster-plan`),
/// and small enough to spread over a cluster (124 jobs for the Large net's 4.05 M
/// parameters, each reading 2500 x 128 KiB of noise for population 5000).
pub const SUM_JOB: usize = 16 * crate::genome::noise::BLOCK;

/// A weighted sum of noise-table slices over a vector's coordinates, `out[j] = (sum_p
/// weights[p] * table[offsets[p] + j]) / count` for `j` in `0..n`: the evolution
/// strategies' gradient estimate (`ga::es::gradient`). An evaluator computes it in jobs
/// of [`SUM_JOB`] coordinates ([`Evaluator::noise_sum`]): a cluster's workers each read
/// their ranges of the slices from their own copy of the table, so the master reads
/// none of it. Every coordinate is summed over the pairs in index order
/// ([`crate::genome::noise::weighted_sum`]): the same bits however the jobs are played.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NoiseSum {
    pub generation: u64,
    pub noise: NoiseSpec,
    /// Each pair's slice start in the table.
    pub offsets: Vec<usize>,
    /// Each pair's weight.
    pub weights: Vec<f32>,
    /// Coordinates of the result (the net's parameters).
    pub n: usize,
    /// The divisor (the number of returns the weights came from).
    pub count: usize,
}

impl NoiseSum {
    /// The coordinate ranges of its jobs, in order.
    pub fn jobs(&self) -> Vec<std::ops::Range<usize>> {
        (0..self.n.div_ceil(SUM_JOB))
            .map(|i| i * SUM_JOB..((i + 1) * SUM_JOB).min(self.n))
            .collect()
    }

    /// The sum over `range`, on the calling thread.
    pub fn compute(&self, table: &NoiseTable, range: std::ops::Range<usize>) -> Vec<f32> {
        crate::genome::noise::weighted_sum(
            table.data(),
            &self.offsets,
            &self.weights,
            range,
            self.count,
            false,
        )
    }

    /// Its noise table (made once per process and kept).
    pub fn table(&self) -> Arc<NoiseTable> {
        NoiseTable::shared(self.noise.seed, self.noise.len)
    }
}

/// What one episode gave.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Episode {
    pub ret: f64,
    /// Frames of the network-chosen agent steps (the reset's frames excluded): what the
    /// frame budget counts.
    pub frames: u64,
    pub steps: u64,
    /// The behaviour characterisation at the episode's end
    /// ([`Environment::behaviour`](crate::environment::Environment::behaviour)), when
    /// the job asked for it ([`Job::behaviour`]); empty otherwise, and then left out of
    /// the serialised form, so the GA's messages are unchanged.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bc: Vec<f32>,
}

/// When and by whom one job was played: a row of the run folder's `jobs.csv`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JobTime {
    /// The job's index in its batch.
    pub job: usize,
    /// Who played it: `local/<thread>` on this machine, `<worker name>` on a cluster.
    pub worker: String,
    /// Wall-clock start of the job, seconds since the Unix epoch (the player's clock).
    pub start: f64,
    /// Wall-clock end of the job, seconds since the Unix epoch (the player's clock).
    pub end: f64,
    /// The job of the batch these episodes belong to, and the place of the first of
    /// them among its episodes: a cluster plays a job's episodes as several jobs when
    /// its threads outnumber the batch's jobs ([`split_jobs`]), so `job` (as played) is
    /// not always the batch's. On one machine: `job` and 0.
    #[serde(default)]
    pub of_job: usize,
    #[serde(default)]
    pub first_episode: usize,
}

/// Seconds since the Unix epoch, for [`JobTime`].
pub fn unix_seconds() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Called once per finished job with its time and episodes (progress bars, frame
/// counters, `jobs.csv`).
pub type OnJob<'a> = &'a (dyn Fn(&JobTime, &[Episode]) + Sync);

/// Errors while evaluating.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Net(#[from] NetError),
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error("cannot create environment: {0}")]
    Make(String),
    #[error("{path}: {msg}")]
    Elite { path: String, msg: String },
    #[error("an evaluation worker panicked")]
    Panic,
    #[error("stopped by the observer")]
    Stop,
    #[error("{0}")]
    Options(String),
    #[error("{0}")]
    Remote(String),
}

/// Plays batches; results are in job order, one `Vec<Episode>` per job.
pub trait Evaluator {
    fn evaluate(&mut self, batch: &Batch, on_job: OnJob) -> Result<Vec<Vec<Episode>>, EvalError>;
    /// The parameters of a genome of the last batch's pool (or of the one before), built
    /// from its chain if it is not cached.
    fn params(&mut self, genome: &Genome, sigma: f32) -> Result<Arc<Vec<f32>>, EvalError>;
    /// The parameter layout of the networks this evaluator runs.
    fn layout(&self) -> &Layout;
    /// The networks' input and output shape.
    fn io(&self) -> IoShape;
    /// A short description for the run's header line (threads, workers).
    fn describe(&self) -> String;
    /// Whether this evaluator also plays the final evaluation, as a [`Phase::Final`]
    /// batch of one-episode jobs (a cluster); otherwise the run plays it on this machine.
    fn plays_final(&self) -> bool {
        false
    }
    /// The whole of `sum`, job by job ([`NoiseSum::jobs`]; `on_job` is called once per
    /// job, with no episodes). This default computes the jobs in order on this thread;
    /// the evaluators spread them over their threads or workers.
    fn noise_sum(&mut self, sum: &NoiseSum, on_job: OnJob) -> Result<Vec<f32>, EvalError> {
        let table = sum.table();
        let mut out = Vec::with_capacity(sum.n);
        for (i, r) in sum.jobs().into_iter().enumerate() {
            let start = unix_seconds();
            out.extend(sum.compute(&table, r));
            let time = JobTime {
                job: i,
                worker: "local/0".into(),
                start,
                end: unix_seconds(),
                of_job: i,
                first_episode: 0,
            };
            on_job(&time, &[]);
        }
        Ok(out)
    }
}

/// How a batch's jobs are split to a pool `width` threads wide: when the threads
/// outnumber the jobs, each job's episodes go out as up to `width / jobs` jobs of
/// nearly equal runs (one episode per job at the limit), in episode order. Returns
/// `(job, episodes)` per played job, in order; with `width <= jobs` every job whole.
/// A job's episodes give the same bits however they are grouped (lockstep play equals
/// one-at-a-time play), so the split never changes a run.
pub fn split_jobs(jobs: &[Job], width: usize) -> Vec<(usize, std::ops::Range<usize>)> {
    let n = jobs.len();
    let parts = if n > 0 && width > n { width / n } else { 1 };
    let mut out = Vec::with_capacity(n * parts);
    for (i, job) in jobs.iter().enumerate() {
        let len = job.episode_seeds.len();
        if len == 0 || parts <= 1 {
            out.push((i, 0..len));
        } else {
            out.extend(lockstep_chunks(len, len, parts).into_iter().map(|r| (i, r)));
        }
    }
    out
}

/// Splits `len` episodes into the fewest runs of at most `lockstep` that number at least
/// `min_parts` (when there are that many episodes), of nearly equal sizes, in order.
pub fn lockstep_chunks(
    len: usize,
    lockstep: usize,
    min_parts: usize,
) -> Vec<std::ops::Range<usize>> {
    if len == 0 {
        return Vec::new();
    }
    let parts = len.div_ceil(lockstep.max(1)).max(min_parts).min(len);
    (0..parts)
        .map(|p| p * len / parts..(p + 1) * len / parts)
        .collect()
}
