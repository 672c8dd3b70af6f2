//! `deepga cluster-plan`: what a cluster would give, replayed from the job times a run
//! recorded (`jobs.csv`, one row per job), before anyone rents the cluster.
//!
//! The model ([`simulate`]) is the GA's own schedule with the recorded durations:
//!
//! - Each run is a sequence of batches, **train** then **validate** per generation; a
//!   batch is released when the run's previous batch has finished (the barriers), each
//!   run's barriers its own.
//! - **List scheduling** on W worker threads: whenever a thread is free it takes the
//!   next job (in job order) of a released batch; a thread that finds none waits for
//!   the next batch to be released. With K runs in flight the thread takes from the runs
//!   in turn (round robin over the runs that have a released job), as a worker serving
//!   every live run does (fair across runs).
//! - K runs in flight as `deepga study --concurrent K` starts them: together at time 0.
//!   Run slot `k` replays recorded run `k mod M` (M run folders given) from its
//!   recorded generation `(k div M) mod G`, cycling through its G recorded generations,
//!   and never ends (a finished run's slot is refilled at once in a study), so the K
//!   slots stay busy.
//! - Measured in steady state: the window runs from the time every slot has finished
//!   its first generation to the time every slot has finished `1 + S` generations
//!   ([`PlanOptions::generations`]); busy fraction, idle and frames are counted inside
//!   it, the generation time over each slot's generations 2 to `1 + S`.
//!
//! The projections assume the cluster's cores play as fast as the machine that recorded
//! the jobs, and that the recorded generations are representative of a whole run
//! (episodes lengthen as agents learn: record generations from the part of a run that
//! matters). Dispatch overhead is not modelled (`deepga bench --redis` measures it).
//! Memory bandwidth is only with `--node CORES:GBPS` ([`node_bound`]): each thread's
//! rate capped at its share of a node's bandwidth over the bytes of weights its steps
//! read ([`StepBytes`]), by stretching every job alike.
use super::ReportError;
use crate::ga::log::{COL_FRAMES, CONFIG_FILE, LOG_CSV};
use serde::Serialize;
use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

/// The file of a run's recorded job times (written by the run loop, `ga::run`).
pub use crate::ga::log::JOBS_CSV;
/// Its header, exactly (`ga::log::JOBS_COLUMNS` joined; a unit test pins them equal).
pub const JOBS_HEADER: &str = "generation,phase,job,episodes,frames,worker,start,end";
/// The chapter-7 plan's runs: 12 games x {standard, released} x 5 seeds
/// (`configs/chapter7/study.toml`), the study projected without `--plan`.
pub const CHAPTER7_RUNS: usize = 120;
/// The chapter-7 budget per run, projected without `--budget`.
pub const CHAPTER7_BUDGET: u64 = 4_000_000_000;
/// The default worker thread counts of the table.
pub const DEFAULT_WORKERS: [usize; 3] = [64, 720, 3000];
/// The default runs in flight of the table.
pub const DEFAULT_CONCURRENT: [usize; 5] = [1, 2, 5, 10, 20];
/// Train jobs in flight per worker thread that [`pick_concurrency`] aims for.
///
/// Our choice (the issue is silent): a batch's barrier costs about its longest job, up
/// to the 20,000-frame cap, several times a mean episode; with 16 train jobs per thread
/// in flight the other runs' jobs cover most of that wait. On synthetic recordings
/// (population 1,000, lognormal episodes of mean 6,000 frames capped at 20,000, played
/// at 3,300 frames/s) this model gives K = 12 on 720 threads and projects 86 % busy
/// with today's 40 lockstep validation jobs, 99.9 % with one-episode validation jobs
/// (docs/cluster.md).
pub const JOBS_PER_THREAD: usize = 16;

/// One recorded job as the model replays it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Job {
    /// `end - start` in the recording.
    pub seconds: f64,
    /// Frames its episodes played.
    pub frames: u64,
    /// Its episodes.
    pub episodes: u64,
}

impl Job {
    /// A job of one episode.
    pub fn new(seconds: f64, frames: u64) -> Self {
        Self::of(seconds, frames, 1)
    }

    /// A job of `episodes` episodes.
    pub fn of(seconds: f64, frames: u64, episodes: u64) -> Self {
        Self {
            seconds,
            frames,
            episodes,
        }
    }
}

/// The lockstep gain `--split-validation` assumes without a value: none, each
/// one-episode job takes its share `d / n` of the recorded job.
pub const DEFAULT_SPLIT_GAIN: f64 = 1.0;

/// Models a cluster wider than the validation batch, where the master splits validation
/// into one-episode jobs (`docs/cluster.md`): each recorded validation job of `n`
/// episodes lasting `d` seconds becomes `n` jobs of one episode, each `d x gain / n`
/// seconds, its frames shared out evenly (the remainder to the first ones).
///
/// `jobs.csv` has frames and time per job, not per episode, so the share is an even
/// one (which never makes the batch wait for a job's longest episode: optimistic where
/// the barriers are not covered). A lockstep job plays its episodes together, one
/// batched forward pass per step: at 8 lanes for the Large net 1.12-1.18x the
/// one-at-a-time rate on an AMD Zen 3, 1.48x on an Intel Xeon with AVX-512
/// ([`crate::config::DEFAULT_LOCKSTEP`]), less over a whole job whose lanes idle as its
/// shorter episodes end. `gain` is that factor, which the split gives up (1 = none).
/// Train and final jobs are one episode each on a wide cluster already, and are kept.
pub fn split_validation(run: &mut RecordedRun, gain: f64) {
    for g in &mut run.generations {
        g.validate = g
            .validate
            .iter()
            .flat_map(|j| {
                let n = j.episodes.max(1);
                (0..n).map(move |i| {
                    let frames = j.frames / n + u64::from(i < j.frames % n);
                    Job::of(j.seconds * gain / n as f64, frames, 1)
                })
            })
            .collect();
    }
}

/// The share of the fully connected layer's weights one episode's batch-1 pass reads:
/// `Dense::apply_sparse` reads only the weight rows of the non-zero features, about
/// half of them after a ReLU (the bench's `fc` lines time it with half).
pub const SPARSE_FC_SHARE: f64 = 0.5;

/// The observation of an Atari run (4 stacked 84 x 84 frames) and the full action set
/// (18; a game's minimal set is at most that: the output layer's 512 x 18 weights are
/// 37 KB of a Large net's 16.2 MB).
pub const ATARI_IO: crate::nn::IoShape = crate::nn::IoShape {
    channels: 4,
    height: 84,
    width: 84,
    actions: 18,
};

/// The weights one agent step of a network reads, from its parameter layout (each
/// individual has its own weights, so on a node every worker thread streams its own).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StepBytes {
    /// The fully connected hidden layer's weights, `fc.weight` (Large: 512 x 7744 f32,
    /// 15.9 MB; Small: 256 x 3872, 4.0 MB).
    pub fc: f64,
    /// Every other parameter: convolutions, the recurrent layer, biases, the output
    /// layer (Large: 0.35 MB), all read every step.
    pub other: f64,
}

impl StepBytes {
    /// The bytes of `cfg`'s parameters, split as [`StepBytes`] counts them; with
    /// `net.fc_weights = "bf16"` the fully connected weights (`fc.weight`, `out.weight`)
    /// count 2 bytes each, as the forward pass reads them.
    pub fn of(cfg: &crate::nn::NetConfig, io: crate::nn::IoShape) -> Self {
        let l = crate::nn::layout(cfg, io);
        let w = cfg.fc_weights.bytes();
        let len = |name: &str| l.get(name).map_or(0, |e| e.len);
        let (fc, out) = (len("fc.weight"), len("out.weight"));
        Self {
            fc: (fc * w) as f64,
            other: ((l.total() - fc - out) * 4 + out * w) as f64,
        }
    }

    /// One step of an episode played alone (training, the final evaluation): the
    /// [`SPARSE_FC_SHARE`] of `fc.weight` plus every other parameter.
    pub fn batch1(&self) -> f64 {
        self.fc * SPARSE_FC_SHARE + self.other
    }

    /// One step of one of `lanes` episodes played in lockstep (validation): the batched
    /// pass reads every weight once for all the lanes.
    pub fn lockstep(&self, lanes: usize) -> f64 {
        (self.fc + self.other) / lanes.max(1) as f64
    }
}

/// A cluster node as `--node CORES:GBPS` gives it: its worker threads and its memory
/// read bandwidth (decimal GB/s, 1e9 bytes), shared by those threads.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Node {
    pub cores: usize,
    pub read_gbps: f64,
}

impl std::str::FromStr for Node {
    type Err = String;

    /// `CORES:GBPS`, e.g. `64:204.8`; the message is one line naming the fix.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "--node {s:?}: give CORES:GBPS, the worker threads of a node and its memory read bandwidth in GB/s (e.g. 64:204.8 for 8 channels of DDR4-3200)"
            )
        };
        let (c, g) = s.split_once(':').ok_or_else(bad)?;
        let cores: usize = c.trim().parse().map_err(|_| bad())?;
        let read_gbps: f64 = g.trim().parse().map_err(|_| bad())?;
        if cores == 0 || !(read_gbps.is_finite() && read_gbps > 0.0) {
            return Err(bad());
        }
        Ok(Self { cores, read_gbps })
    }
}

/// What a run's weights need of a node's memory, and the slow-down it imposes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NodeBound {
    pub node: Node,
    /// The first run folder's network (its tag).
    pub net: String,
    /// Its [`StepBytes`] and the bytes of a training step ([`StepBytes::batch1`]).
    pub bytes: StepBytes,
    pub batch1_bytes_per_step: f64,
    /// Agent steps per second of a busy thread in the recordings (every job's steps
    /// over every job's seconds).
    pub recorded_steps_per_second: f64,
    /// GB/s one thread reads at that rate (each job at its own bytes per step).
    pub needed_gbps_per_thread: f64,
    /// The node's bandwidth over its threads.
    pub share_gbps_per_thread: f64,
    pub memory_bound: bool,
    /// Every job's time is multiplied by this (1 when compute-bound): needed / share.
    pub slowdown: f64,
}

/// The weights of a run folder's network and what its jobs read: its `config.toml`'s
/// `[net]` (an Atari run: [`ATARI_IO`]), `env.frameskip` (default 4) and `ga.lockstep`
/// (default [`crate::config::DEFAULT_LOCKSTEP`]).
pub fn load_step_bytes(dir: &Path) -> Result<(String, StepBytes, u64, usize), ReportError> {
    let (path, config) = read_config(dir)?;
    let env = config.get("env");
    if env
        .and_then(|e| e.get("kind"))
        .and_then(toml::Value::as_str)
        .is_some_and(|k| k != "atari")
    {
        return Err(parse_err(
            &path,
            "--node: bytes per step are counted for Atari runs only (env.kind = \"atari\")",
        ));
    }
    let net: crate::nn::NetConfig = config
        .get("net")
        .cloned()
        .ok_or_else(|| parse_err(&path, "no [net] table: --node needs the run's network"))?
        .try_into()
        .map_err(|e: toml::de::Error| {
            parse_err(
                &path,
                format!(
                    "[net]: {}",
                    e.message().split_whitespace().collect::<Vec<_>>().join(" ")
                ),
            )
        })?;
    let int = |v: Option<&toml::Value>, key: &str| {
        v.and_then(|t| t.get(key)).and_then(toml::Value::as_integer)
    };
    let frameskip = int(env, "frameskip").unwrap_or(4).max(1) as u64;
    let lockstep = int(config.get("ga"), "lockstep")
        .map_or(crate::config::DEFAULT_LOCKSTEP, |l| l.max(1) as usize);
    Ok((
        net.tag(),
        StepBytes::of(&net, ATARI_IO),
        frameskip,
        lockstep,
    ))
}

/// The node's bound on `runs` (with their `(bytes, frameskip, lockstep)` from
/// [`load_step_bytes`]): each job reads its steps (frames / frameskip) times the bytes
/// of a step, [`StepBytes::batch1`] for one-episode jobs and [`StepBytes::lockstep`] at
/// `min(episodes, lockstep)` lanes for the others; a busy thread needs their sum over
/// the jobs' summed seconds. Every thread of the node is assumed busy at once (the
/// barriers' idle threads leave bandwidth unused: a bound, not a simulation of the
/// memory). When the threads need more than the node's bandwidth, each thread's rate is
/// capped at its share, which [`apply_node`] models by stretching every job.
pub fn node_bound(
    runs: &[RecordedRun],
    bytes: &[(String, StepBytes, u64, usize)],
    node: Node,
) -> NodeBound {
    let (mut read, mut steps, mut secs) = (0f64, 0f64, 0f64);
    for (run, (_, b, skip, lockstep)) in runs.iter().zip(bytes) {
        let all = run
            .generations
            .iter()
            .flat_map(|g| g.train.iter().chain(&g.validate))
            .chain(&run.final_jobs);
        for j in all {
            let s = j.frames as f64 / *skip as f64;
            let per = if j.episodes <= 1 {
                b.batch1()
            } else {
                b.lockstep((j.episodes as usize).min(*lockstep))
            };
            read += s * per;
            steps += s;
            secs += j.seconds;
        }
    }
    let secs = secs.max(1e-12);
    let needed = read / secs / 1e9;
    let share = node.read_gbps / node.cores as f64;
    let (net, b) = bytes
        .first()
        .map(|(n, b, _, _)| (n.clone(), *b))
        .unwrap_or_default();
    NodeBound {
        node,
        net,
        bytes: b,
        batch1_bytes_per_step: b.batch1(),
        recorded_steps_per_second: steps / secs,
        needed_gbps_per_thread: needed,
        share_gbps_per_thread: share,
        memory_bound: needed > share,
        slowdown: (needed / share).max(1.0),
    }
}

/// Every job of `run` takes `bound.slowdown` times its recorded time (the thread's
/// rate capped at its share of the node's bandwidth).
pub fn apply_node(run: &mut RecordedRun, bound: &NodeBound) {
    if bound.slowdown <= 1.0 {
        return;
    }
    let f = bound.slowdown;
    for g in &mut run.generations {
        for j in g.train.iter_mut().chain(g.validate.iter_mut()) {
            j.seconds *= f;
        }
    }
    for j in &mut run.final_jobs {
        j.seconds *= f;
    }
}

/// One recorded generation: its two batches in job order.
#[derive(Debug, Clone, PartialEq)]
pub struct Generation {
    pub generation: u64,
    pub train: Vec<Job>,
    /// Empty when the generation validated nothing.
    pub validate: Vec<Job>,
    /// An evolution strategy's update, summed on the workers between the train and the
    /// validate batch (phase `update`, one job per block of parameters); empty for the
    /// GA and for recordings made before deepga distributed it.
    pub update: Vec<Job>,
}

/// One run folder's recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedRun {
    pub dir: PathBuf,
    /// `ga.population` of its `config.toml`.
    pub population: usize,
    /// `ga.frame_budget` of its `config.toml` (0: none).
    pub frame_budget: u64,
    /// Mean frames per generation of its `log.csv` (what the budget counts).
    pub frames_per_generation: f64,
    /// The generations `jobs.csv` holds, in order.
    pub generations: Vec<Generation>,
    /// The final evaluation's jobs (phase `final`), empty when not recorded.
    pub final_jobs: Vec<Job>,
    /// Serial seconds of the master between one generation's results and the next
    /// generation's jobs (the ES family's update, [`MasterUpdate`]); 0 for the GA, whose
    /// master work between batches is small and inside the recorded barriers.
    pub master_seconds: f64,
}

/// The bandwidth `deepga cluster-plan` assumes for the master's ES update without
/// `--master-bandwidth`: what `deepga bench --es-only` measured on the 2-core AMD EPYC
/// test host (40.5 GB of noise in 1.55 s, 2026-12-25; docs/performance.md, "The
/// evolution strategies' update"). A cluster's master node reads faster.
pub const DEFAULT_MASTER_GBPS: f64 = 26.1;

/// The master's part of an evolution strategy's update, one generation: Adam after the
/// workers' `update` jobs (replayed by [`simulate`] as a batch), or, for a recording
/// made before the update went to the workers, the whole update: one noise slice of the
/// parameter count per mirrored pair (`population / 2` slices of `params` f32s) read
/// while the workers wait, added to the end of each generation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MasterUpdate {
    /// Whether the recording's update was summed on the workers (its `update` jobs are
    /// replayed like a batch, and the master only runs the optimiser: `bytes` is then
    /// Adam's traffic, 7 x 4 bytes per parameter); otherwise the master reads the noise.
    pub on_workers: bool,
    /// Bytes the master reads and writes per update: the noise slices, or with
    /// `on_workers` only the optimiser's vectors.
    pub bytes: u64,
    /// The master's read bandwidth, GB/s.
    pub gbps: f64,
    /// `bytes / gbps`.
    pub seconds: f64,
}

/// The mirrored pairs and parameters of a run folder's ES update (its `config.toml`:
/// `ga.algorithm`, `ga.population`, `[net]` for an Atari run's parameter count); `None`
/// for the seed-chain algorithms (GA, random search, GA-NS).
pub fn load_update_shape(dir: &Path) -> Result<Option<(u64, u64)>, ReportError> {
    let (path, config) = read_config(dir)?;
    let ga = config.get("ga");
    let algorithm: crate::config::Algorithm = match ga.and_then(|g| g.get("algorithm")) {
        None => crate::config::Algorithm::Ga,
        Some(v) => v.clone().try_into().map_err(|e: toml::de::Error| {
            parse_err(&path, format!("ga.algorithm: {}", e.message()))
        })?,
    };
    if algorithm.uses_chains() {
        return Ok(None);
    }
    let population = ga
        .and_then(|g| g.get("population"))
        .and_then(toml::Value::as_integer)
        .unwrap_or(0)
        .max(0) as u64;
    let net: crate::nn::NetConfig = config
        .get("net")
        .cloned()
        .unwrap_or_else(|| toml::Value::Table(Default::default()))
        .try_into()
        .map_err(|e: toml::de::Error| parse_err(&path, format!("[net]: {}", e.message())))?;
    let params = crate::nn::layout(&net, ATARI_IO).total() as u64;
    Ok(Some((population / 2, params)))
}

/// The master's update of a recorded ES run at `gbps`: with update jobs in the
/// recording ([`Generation::update`]) only Adam's pass over theta, the sum, m and v
/// (read 4, write 3 vectors of f32); otherwise the whole noise read, `pairs x params`
/// f32s.
pub fn master_update(run: &RecordedRun, pairs: u64, params: u64, gbps: f64) -> MasterUpdate {
    let on_workers = run.generations.iter().any(|g| !g.update.is_empty());
    let bytes = if on_workers {
        7 * 4 * params
    } else {
        pairs * params * 4
    };
    MasterUpdate {
        on_workers,
        bytes,
        gbps,
        seconds: bytes as f64 / (gbps * 1e9),
    }
}

fn parse_err(path: &Path, msg: impl Into<String>) -> ReportError {
    ReportError::Parse {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

/// A run folder's `config.toml` (its path, and the table).
fn read_config(dir: &Path) -> Result<(PathBuf, toml::Value), ReportError> {
    let path = dir.join(CONFIG_FILE);
    let config = toml::from_str(&read_text(&path)?).map_err(|e: toml::de::Error| {
        parse_err(
            &path,
            e.message().split_whitespace().collect::<Vec<_>>().join(" "),
        )
    })?;
    Ok((path, config))
}

fn read_text(path: &Path) -> Result<String, ReportError> {
    fs::read_to_string(path).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a run folder's `jobs.csv`, `config.toml` and `log.csv`.
pub fn load_recorded(dir: &Path) -> Result<RecordedRun, ReportError> {
    let jobs_path = dir.join(JOBS_CSV);
    if !jobs_path.is_file() {
        return Err(parse_err(
            &jobs_path,
            "missing: record job times with a run of this deepga (`deepga train` writes jobs.csv in every run folder)",
        ));
    }
    let (generations, final_jobs) = parse_jobs(&jobs_path, &read_text(&jobs_path)?)?;
    let (config_path, config) = read_config(dir)?;
    let ga_int = |key: &str| {
        config
            .get("ga")
            .and_then(|g| g.get(key))
            .and_then(toml::Value::as_integer)
            .and_then(|v| u64::try_from(v).ok())
            .ok_or_else(|| parse_err(&config_path, format!("no integer ga.{key}")))
    };
    let population = ga_int("population")? as usize;
    let frame_budget = ga_int("frame_budget")?;
    let log_path = dir.join(LOG_CSV);
    let frames_per_generation = read_frames_per_generation(&log_path)?;
    Ok(RecordedRun {
        dir: dir.to_path_buf(),
        population,
        frame_budget,
        frames_per_generation,
        generations,
        final_jobs,
        master_seconds: 0.0,
    })
}

/// The mean frames per generation of a `log.csv`: its last cumulative `frames` over its
/// rows (one per generation, from generation 0).
fn read_frames_per_generation(path: &Path) -> Result<f64, ReportError> {
    let text = read_text(path)?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header = lines
        .next()
        .ok_or_else(|| parse_err(path, "empty file: expected a header line"))?;
    let col = header
        .split(',')
        .position(|c| c.trim() == COL_FRAMES)
        .ok_or_else(|| parse_err(path, format!("header has no `{COL_FRAMES}` column")))?;
    let (mut rows, mut last) = (0u64, 0u64);
    for (i, line) in lines.enumerate() {
        last = line
            .split(',')
            .nth(col)
            .and_then(|f| f.trim().parse().ok())
            .ok_or_else(|| parse_err(path, format!("line {}: no integer frames", i + 2)))?;
        rows += 1;
    }
    if rows == 0 || last == 0 {
        return Err(parse_err(
            path,
            "no generation with frames: let the run finish a generation first",
        ));
    }
    Ok(last as f64 / rows as f64)
}

type Batches = BTreeMap<u64, [BTreeMap<usize, Job>; 3]>;

/// Parses `jobs.csv` into generations (train and validate batches in job order) and the
/// final evaluation's jobs. Every row must be well formed, every job listed once, and
/// every batch hold the jobs 0 to n-1.
pub fn parse_jobs(path: &Path, text: &str) -> Result<(Vec<Generation>, Vec<Job>), ReportError> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == JOBS_HEADER => {}
        other => {
            return Err(parse_err(
                path,
                format!(
                    "header {:?}: expected `{JOBS_HEADER}`",
                    other.map(|(_, h)| h).unwrap_or("")
                ),
            ))
        }
    }
    let mut batches: Batches = BTreeMap::new();
    let mut finals: BTreeMap<usize, Job> = BTreeMap::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let n = i + 1;
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        // The worker's name sits between the first five fields and the last two, so a
        // name with a comma in it does not shift the times.
        if f.len() < 8 {
            return Err(parse_err(
                path,
                format!("line {n}: {} fields, expected 8", f.len()),
            ));
        }
        let bad = |what: &str, v: &str| parse_err(path, format!("line {n}: {what} {v:?}"));
        let generation: u64 = f[0].parse().map_err(|_| bad("generation", f[0]))?;
        let job: usize = f[2].parse().map_err(|_| bad("job", f[2]))?;
        let episodes: u64 = f[3].parse().map_err(|_| bad("episodes", f[3]))?;
        let frames: u64 = f[4].parse().map_err(|_| bad("frames", f[4]))?;
        let (s, e) = (f[f.len() - 2], f[f.len() - 1]);
        let start: f64 = s.parse().map_err(|_| bad("start", s))?;
        let end: f64 = e.parse().map_err(|_| bad("end", e))?;
        if !(start.is_finite() && end.is_finite() && end >= start) {
            return Err(parse_err(
                path,
                format!("line {n}: end {e} before start {s}"),
            ));
        }
        let rec = Job::of(end - start, frames, episodes);
        let slot = match f[1] {
            "train" => &mut batches.entry(generation).or_default()[0],
            "validate" => &mut batches.entry(generation).or_default()[1],
            "update" => &mut batches.entry(generation).or_default()[2],
            "final" => &mut finals,
            p => return Err(bad("phase (expected train, validate, update or final)", p)),
        };
        if slot.insert(job, rec).is_some() {
            return Err(parse_err(
                path,
                format!(
                    "line {n}: generation {generation} {} job {job} is listed twice",
                    f[1]
                ),
            ));
        }
    }
    let in_order = |m: BTreeMap<usize, Job>, what: String| -> Result<Vec<Job>, ReportError> {
        for (want, have) in m.keys().enumerate() {
            if *have != want {
                return Err(parse_err(path, format!("{what} has no job {want}")));
            }
        }
        Ok(m.into_values().collect())
    };
    let mut gens = Vec::new();
    for (g, [train, validate, update]) in batches {
        if train.is_empty() {
            return Err(parse_err(
                path,
                format!("generation {g} has validate jobs but no train jobs"),
            ));
        }
        gens.push(Generation {
            generation: g,
            train: in_order(train, format!("generation {g}'s train batch"))?,
            validate: in_order(validate, format!("generation {g}'s validate batch"))?,
            update: in_order(update, format!("generation {g}'s update"))?,
        });
    }
    if gens.is_empty() {
        return Err(parse_err(
            path,
            "no train jobs: let the run finish a generation first",
        ));
    }
    Ok((gens, in_order(finals, "the final batch".into())?))
}

/// K for `deepga study` without `--concurrent`: enough runs in flight that the pool's
/// threads have [`JOBS_PER_THREAD`] train jobs each, `ceil(16 x live_threads /
/// population)`, bounded by the runs left (and at least 1). Returns K and the reason,
/// one line to print.
pub fn pick_concurrency(
    live_threads: usize,
    population: usize,
    runs_left: usize,
) -> (usize, String) {
    let cap = runs_left.max(1);
    if live_threads == 0 {
        return (
            1,
            "no live worker threads yet: one run at a time (pass --concurrent K to choose)".into(),
        );
    }
    let want = (JOBS_PER_THREAD * live_threads)
        .div_ceil(population.max(1))
        .max(1);
    let k = want.min(cap);
    let mut reason = format!(
        "{want} run(s) x population {population} keep {JOBS_PER_THREAD} train jobs in flight per live worker thread ({live_threads} threads)"
    );
    if k < want {
        reason.push_str(&format!(", bounded by the {runs_left} run(s) left"));
    }
    (k, reason)
}

/// An `f64` with a total order (`f64::total_cmp`), for the event heap.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Time(f64);
impl Eq for Time {}
impl PartialOrd for Time {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Time {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// Options of the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanOptions {
    /// S: generations each run slot plays in the measured window after its first.
    pub generations: usize,
}

impl PlanOptions {
    /// S = twice the longest recording (each recorded generation replayed at least
    /// twice), at least 6.
    pub fn for_runs(runs: &[RecordedRun]) -> Self {
        let g = runs.iter().map(|r| r.generations.len()).max().unwrap_or(1);
        Self {
            generations: (2 * g).max(6),
        }
    }
}

/// What [`simulate`] measured for one setting, in steady state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Simulated {
    pub workers: usize,
    pub concurrent: usize,
    /// Busy thread-seconds over thread-seconds in the window.
    pub busy: f64,
    /// Idle thread-seconds (waiting at a barrier) over thread-seconds in the window:
    /// `busy + idle = 1`.
    pub idle: f64,
    /// Idle thread-seconds per train barrier (threads waiting for a run's train batch
    /// to finish while no run had a job), over W: seconds of the whole pool.
    pub idle_train_barrier_seconds: f64,
    /// The same for validate barriers.
    pub idle_validate_barrier_seconds: f64,
    /// Mean generation time of a run, seconds, per slot.
    pub generation_seconds: Vec<f64>,
    /// Frames played per second per worker thread in the window.
    pub frames_per_core_second: f64,
}

/// One run slot of the simulation.
struct Slot<'a> {
    run: &'a RecordedRun,
    /// Index into `run.generations` of the current generation.
    gen: usize,
    /// 0 train, 1 validate, 2 update (between the two).
    phase: usize,
    next: usize,
    /// When the current batch is (or was) released.
    release: f64,
    /// The latest end of the current batch's jobs assigned so far.
    max_end: f64,
    /// The phase of the barrier the current batch waits for (the previous batch's).
    waits_on: usize,
    gen_start: f64,
    /// (start, end) of each finished generation.
    finished: Vec<(f64, f64)>,
}

impl Slot<'_> {
    fn jobs(&self) -> &[Job] {
        let g = &self.run.generations[self.gen];
        match self.phase {
            0 => &g.train,
            1 => &g.validate,
            _ => &g.update,
        }
    }

    fn has_job_at(&self, t: f64) -> bool {
        self.release <= t && self.next < self.jobs().len()
    }

    /// Assigns the next job at `t`; returns it, and records the barriers it closes.
    fn take(&mut self, t: f64, barriers: &mut Vec<(usize, f64)>) -> Job {
        let job = self.jobs()[self.next];
        self.next += 1;
        self.max_end = self.max_end.max(t + job.seconds);
        // The batch's last job is out: it ends at `max_end`, which releases the next.
        if self.next >= self.jobs().len() {
            let end = self.max_end;
            barriers.push((self.phase, end));
            self.waits_on = self.phase;
            let g = &self.run.generations[self.gen];
            // train -> update (the ES family, recorded) -> validate -> the next generation.
            let next = match self.phase {
                0 if !g.update.is_empty() => Some(2),
                0 | 2 if !g.validate.is_empty() => Some(1),
                _ => None,
            };
            // The master's part of the ES family's update: its optimiser step after the
            // update's sum, or (a recording without update jobs) the whole update at the
            // generation's end.
            let end = if self.phase == 2 || (next.is_none() && g.update.is_empty()) {
                end + self.run.master_seconds
            } else {
                end
            };
            match next {
                Some(p) => self.phase = p,
                None => {
                    self.finished.push((self.gen_start, end));
                    self.gen_start = end;
                    self.gen = (self.gen + 1) % self.run.generations.len();
                    self.phase = 0;
                }
            }
            self.next = 0;
            self.release = end;
        }
        job
    }
}

/// Replays `runs` through `workers` threads with `concurrent` runs in flight (see the
/// module's doc) and measures the steady state.
pub fn simulate(
    runs: &[RecordedRun],
    workers: usize,
    concurrent: usize,
    opts: PlanOptions,
) -> Simulated {
    let (w, k) = (workers.max(1), concurrent.max(1));
    let m = runs.len().max(1);
    let mut slots: Vec<Slot> = (0..k)
        .map(|s| {
            let run = &runs[s % m];
            Slot {
                run,
                gen: (s / m) % run.generations.len(),
                phase: 0,
                next: 0,
                release: 0.0,
                max_end: 0.0,
                waits_on: 1,
                gen_start: 0.0,
                finished: Vec::new(),
            }
        })
        .collect();
    let target = 1 + opts.generations.max(1);
    let mut heap: BinaryHeap<Reverse<(Time, usize)>> =
        (0..w).map(|t| Reverse((Time(0.0), t))).collect();
    // Busy intervals (start, end, frames) and idle intervals (start, end, barrier phase).
    let mut busy: Vec<(f64, f64, u64)> = Vec::new();
    let mut idle: Vec<(f64, f64, usize)> = Vec::new();
    let mut barriers: Vec<(usize, f64)> = Vec::new();
    let mut rr = k - 1;
    let mut t1: Option<f64> = None;
    while let Some(Reverse((Time(t), th))) = heap.pop() {
        if t1.is_some_and(|e| t >= e) {
            break;
        }
        let chosen = (1..=k)
            .map(|o| (rr + o) % k)
            .find(|&s| slots[s].has_job_at(t));
        match chosen {
            Some(s) => {
                rr = s;
                let job = slots[s].take(t, &mut barriers);
                busy.push((t, t + job.seconds, job.frames));
                heap.push(Reverse((Time(t + job.seconds), th)));
            }
            None => {
                // Every slot's current batch waits for a barrier: sleep until the first.
                let (r, phase) = slots
                    .iter()
                    .map(|s| (s.release, s.waits_on))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .unwrap_or((t, 0));
                idle.push((t, r, phase));
                heap.push(Reverse((Time(r.max(t)), th)));
            }
        }
        if t1.is_none() && slots.iter().all(|s| s.finished.len() >= target) {
            t1 = Some(
                slots
                    .iter()
                    .map(|s| s.finished[target - 1].1)
                    .fold(0.0, f64::max),
            );
        }
    }
    let t0 = slots.iter().map(|s| s.finished[0].1).fold(0.0, f64::max);
    let t1 = t1.unwrap_or(t0);
    let span = (t1 - t0).max(0.0);
    let overlap = |a: f64, b: f64| (b.min(t1) - a.max(t0)).max(0.0);
    let busy_s: f64 = busy.iter().map(|&(a, b, _)| overlap(a, b)).sum();
    let frames: f64 = busy
        .iter()
        .map(|&(a, b, f)| {
            if b > a {
                f as f64 * overlap(a, b) / (b - a)
            } else if a >= t0 && a < t1 {
                f as f64
            } else {
                0.0
            }
        })
        .sum();
    let mut idle_s = [0.0f64; 3];
    for &(a, b, p) in &idle {
        idle_s[p] += overlap(a, b);
    }
    let mut count = [0usize; 3];
    for &(p, at) in &barriers {
        if at > t0 && at <= t1 {
            count[p] += 1;
        }
    }
    let per_barrier = |p: usize| {
        if count[p] == 0 {
            0.0
        } else {
            idle_s[p] / count[p] as f64 / w as f64
        }
    };
    let denom = w as f64 * span;
    Simulated {
        workers: w,
        concurrent: k,
        busy: if denom > 0.0 { busy_s / denom } else { 0.0 },
        idle: if denom > 0.0 {
            (idle_s[0] + idle_s[1] + idle_s[2]) / denom
        } else {
            0.0
        },
        idle_train_barrier_seconds: per_barrier(0),
        idle_validate_barrier_seconds: per_barrier(1),
        generation_seconds: slots
            .iter()
            .map(|s| {
                let g = &s.finished[1..target];
                g.iter().map(|(a, b)| b - a).sum::<f64>() / g.len() as f64
            })
            .collect(),
        frames_per_core_second: if denom > 0.0 { frames / denom } else { 0.0 },
    }
}

/// The makespan of `jobs` list-scheduled (in order, each to the earliest-free thread)
/// on `threads` threads.
pub fn makespan(jobs: &[Job], threads: usize) -> f64 {
    let mut heap: BinaryHeap<Reverse<(Time, usize)>> = (0..threads.max(1))
        .map(|t| Reverse((Time(0.0), t)))
        .collect();
    let mut end = 0.0f64;
    for j in jobs {
        let Some(Reverse((Time(t), th))) = heap.pop() else {
            break;
        };
        end = end.max(t + j.seconds);
        heap.push(Reverse((Time(t + j.seconds), th)));
    }
    end
}

/// One row of the cluster plan: a setting and its projections.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanRow {
    pub workers: usize,
    pub concurrent: usize,
    /// Whether [`pick_concurrency`] picks this K for these workers.
    pub picked: bool,
    pub busy: f64,
    pub idle_train_barrier_seconds: f64,
    pub idle_validate_barrier_seconds: f64,
    /// Mean generation time over the runs in flight.
    pub generation_seconds: f64,
    pub frames_per_core_second: f64,
    /// One run of the budget: its generations at this generation time, plus its final
    /// evaluation on its share (W / K) of the threads.
    pub run_seconds: f64,
    /// The study: its runs in waves of K (the last wave with the runs left).
    pub study_seconds: f64,
    /// The ES family's update per generation: the recorded update jobs on the run's
    /// share of the threads (W / K), plus the master's part ([`MasterUpdate`]); 0 for
    /// the seed-chain algorithms.
    pub update_seconds: f64,
}

/// [`PlanRow::update_seconds`]: the mean over the runs and their recorded generations
/// of the update's makespan on `share` threads, plus the master's seconds.
fn update_seconds(runs: &[RecordedRun], share: usize) -> f64 {
    let per_run: Vec<f64> = runs
        .iter()
        .map(|r| {
            let g = r.generations.len().max(1) as f64;
            r.generations
                .iter()
                .map(|g| makespan(&g.update, share))
                .sum::<f64>()
                / g
                + r.master_seconds
        })
        .collect();
    per_run.iter().sum::<f64>() / per_run.len().max(1) as f64
}

/// The whole plan: inputs and rows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClusterPlan {
    pub runs: Vec<PathBuf>,
    /// Frames per run projected.
    pub budget: u64,
    /// Runs in the study projected.
    pub study_runs: usize,
    /// Generations per run slot in the measured window (S).
    pub measured_generations: usize,
    /// The lockstep gain of `--split-validation` when the recordings' validation jobs
    /// were split into one-episode jobs ([`split_validation`]).
    pub split_validation: Option<f64>,
    /// `--node`: the node's memory bound, already applied to the rows' times.
    pub node: Option<NodeBound>,
    /// The ES family's update, the master's part of it ([`MasterUpdate`]; `None` for the
    /// seed-chain algorithms).
    pub master_update: Option<MasterUpdate>,
    pub rows: Vec<PlanRow>,
}

/// The projected wall seconds of one run of `budget` frames with `k` runs in flight on
/// `w` threads, from its simulation.
fn run_seconds(runs: &[RecordedRun], sim: &Simulated, budget: u64) -> f64 {
    let m = runs.len().max(1);
    let share = (sim.workers / sim.concurrent).max(1);
    let per_slot: Vec<f64> = sim
        .generation_seconds
        .iter()
        .enumerate()
        .map(|(s, g)| {
            let run = &runs[s % m];
            let gens = (budget as f64 / run.frames_per_generation).ceil();
            gens * g + makespan(&run.final_jobs, share)
        })
        .collect();
    per_slot.iter().sum::<f64>() / per_slot.len().max(1) as f64
}

/// Builds the plan: one row per (W, K) of `settings` (in that order), each projecting a
/// run of `budget` frames and a study of `study_runs` runs.
pub fn cluster_plan(
    runs: &[RecordedRun],
    settings: &[(usize, usize)],
    budget: u64,
    study_runs: usize,
) -> ClusterPlan {
    let opts = PlanOptions::for_runs(runs);
    let population = runs.first().map(|r| r.population).unwrap_or(1);
    let mut cache: BTreeMap<(usize, usize), (Simulated, f64)> = BTreeMap::new();
    let mut sim = |w: usize, k: usize| {
        cache
            .entry((w, k))
            .or_insert_with(|| {
                let s = simulate(runs, w, k, opts);
                let r = run_seconds(runs, &s, budget);
                (s, r)
            })
            .clone()
    };
    let mut rows = Vec::new();
    for &(w, k) in settings {
        let (s, run) = sim(w, k);
        // The study's runs in waves of K; a K above the runs is the runs.
        let kk = k.min(study_runs.max(1));
        let (waves, rest) = (study_runs / kk, study_runs % kk);
        let wave = if kk == k { run } else { sim(w, kk).1 };
        let study = waves as f64 * wave + if rest > 0 { sim(w, rest).1 } else { 0.0 };
        rows.push(PlanRow {
            workers: w,
            concurrent: k,
            picked: pick_concurrency(w, population, study_runs).0 == k,
            busy: s.busy,
            idle_train_barrier_seconds: s.idle_train_barrier_seconds,
            idle_validate_barrier_seconds: s.idle_validate_barrier_seconds,
            generation_seconds: s.generation_seconds.iter().sum::<f64>()
                / s.generation_seconds.len().max(1) as f64,
            frames_per_core_second: s.frames_per_core_second,
            run_seconds: run,
            study_seconds: study,
            update_seconds: update_seconds(runs, (w / k).max(1)),
        });
    }
    ClusterPlan {
        runs: runs.iter().map(|r| r.dir.clone()).collect(),
        budget,
        study_runs,
        measured_generations: opts.generations,
        split_validation: None,
        node: None,
        master_update: None,
        rows,
    }
}

/// The CSV columns of [`render_csv`].
pub const PLAN_COLUMNS: &str = "workers,concurrent,picked,busy,idle_train_barrier_seconds,idle_validate_barrier_seconds,generation_seconds,frames_per_core_second,run_seconds,study_seconds";

/// The plan as CSV ([`PLAN_COLUMNS`]).
pub fn render_csv(plan: &ClusterPlan) -> String {
    let mut out = format!("{PLAN_COLUMNS}\n");
    for r in &plan.rows {
        out.push_str(&format!(
            "{},{},{},{:.4},{:.3},{:.3},{:.3},{:.1},{:.0},{:.0}\n",
            r.workers,
            r.concurrent,
            r.picked,
            r.busy,
            r.idle_train_barrier_seconds,
            r.idle_validate_barrier_seconds,
            r.generation_seconds,
            r.frames_per_core_second,
            r.run_seconds,
            r.study_seconds
        ));
    }
    out
}

/// Seconds in the unit that reads best: s, min, h or days.
pub fn human_seconds(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.1} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else if s < 3.0 * 86400.0 {
        format!("{:.1} h", s / 3600.0)
    } else {
        format!("{:.1} days", s / 86400.0)
    }
}

/// The plan as an aligned text table (`*` marks the K `deepga study` would pick).
pub fn render_text(plan: &ClusterPlan) -> String {
    let head = [
        "workers",
        "K",
        "busy",
        "idle/train barrier",
        "idle/validate barrier",
        "generation",
        "frames/s/core",
        "one run",
        "study",
    ];
    let es = plan.master_update.is_some();
    let mut head: Vec<String> = head.iter().map(|s| s.to_string()).collect();
    if es {
        head.push("update (of generation)".into());
    }
    let mut rows: Vec<Vec<String>> = vec![head.clone()];
    for r in &plan.rows {
        let mut row = vec![
            r.workers.to_string(),
            format!("{}{}", r.concurrent, if r.picked { "*" } else { "" }),
            format!("{:.1} %", 100.0 * r.busy),
            format!("{:.2} s", r.idle_train_barrier_seconds),
            format!("{:.2} s", r.idle_validate_barrier_seconds),
            format!("{:.2} s", r.generation_seconds),
            format!("{:.0}", r.frames_per_core_second),
            human_seconds(r.run_seconds),
            human_seconds(r.study_seconds),
        ];
        if es {
            row.push(format!(
                "{:.2} s ({:.1} %)",
                r.update_seconds,
                100.0 * r.update_seconds / r.generation_seconds.max(1e-12)
            ));
        }
        rows.push(row);
    }
    let widths: Vec<usize> = (0..head.len())
        .map(|c| rows.iter().map(|r| r[c].len()).max().unwrap_or(0))
        .collect();
    let split = match plan.split_validation {
        Some(g) => format!(
            "; validation split into one-episode jobs, each {g}x its share of the recorded job"
        ),
        None => String::new(),
    };
    let mut out = format!(
        "cluster plan from {} run folder(s): one run of {:.3e} frames, a study of {} runs{split}; \
         idle in seconds of the whole pool per barrier; * = the K `deepga study` picks\n",
        plan.runs.len(),
        plan.budget as f64,
        plan.study_runs
    );
    if let Some(nb) = &plan.node {
        out.push_str(&render_node(plan, nb));
    }
    if let Some(m) = &plan.master_update {
        if m.on_workers {
            let _ = writeln!(
                out,
                "update (evolution strategies): its sum over the noise table replayed from the recorded update jobs on each run's share of the threads; the master's Adam pass, {:.1} MB at {} GB/s = {:.3} s, added after it (--master-bandwidth)",
                m.bytes as f64 / 1e6,
                m.gbps,
                m.seconds
            );
        } else {
            let _ = writeln!(
                out,
                "master update (evolution strategies): {:.1} GB of noise per generation at {} GB/s = {:.2} s, added to every generation while the workers wait (--master-bandwidth; recorded before deepga summed the update on the workers)",
                m.bytes as f64 / 1e9,
                m.gbps,
                m.seconds
            );
        }
    }
    for r in rows {
        let cells: Vec<String> = r
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c:>w$}"))
            .collect();
        out.push_str(cells.join("  ").trim_end());
        out.push('\n');
    }
    out
}

/// The lines `--node` adds above the table: the bytes, the bandwidth, the bound that
/// holds and the study at each W's picked K.
fn render_node(plan: &ClusterPlan, nb: &NodeBound) -> String {
    let n = nb.node;
    let total = nb.needed_gbps_per_thread * n.cores as f64;
    let mut out = format!(
        "node: {} threads sharing {} GB/s of memory reads = {:.2} GB/s per thread; {}: {:.1} MB of weights a training step \
         (half of fc.weight's {:.1} MB, the rows of the non-zero features the batch-1 pass reads, + {:.2} MB of other layers; \
         a lockstep validation step reads all of them once for its lanes) at the recorded {:.0} steps/s per busy thread: \
         {:.2} GB/s per thread, {:.0} GB/s for the node's {} threads\n",
        n.cores,
        n.read_gbps,
        nb.share_gbps_per_thread,
        nb.net,
        nb.batch1_bytes_per_step / 1e6,
        nb.bytes.fc / 1e6,
        nb.bytes.other / 1e6,
        nb.recorded_steps_per_second,
        nb.needed_gbps_per_thread,
        total,
        n.cores
    );
    if nb.memory_bound {
        out.push_str(&format!(
            "bound: memory bandwidth ({total:.0} > {} GB/s): a thread plays at most {:.2}x its recorded rate, every job is replayed {:.2}x longer, and the table below is that projection\n",
            n.read_gbps,
            1.0 / nb.slowdown,
            nb.slowdown
        ));
    } else {
        out.push_str(&format!(
            "bound: compute and the emulator, not memory ({total:.0} of {} GB/s, {:.0} %): the recorded rate holds\n",
            n.read_gbps,
            100.0 * total / n.read_gbps
        ));
    }
    for r in plan.rows.iter().filter(|r| r.picked) {
        out.push_str(&format!(
            "  study of {} runs on {} worker threads at the picked K = {}: {}",
            plan.study_runs,
            r.workers,
            r.concurrent,
            human_seconds(r.study_seconds)
        ));
        if nb.memory_bound {
            out.push_str(&format!(
                " ({} at the recorded rate)",
                human_seconds(r.study_seconds / nb.slowdown)
            ));
        }
        out.push('\n');
    }
    out
}

/// Names of the files [`write_plan`] writes.
pub const PLAN_CSV: &str = "cluster-plan.csv";
pub const PLAN_JSON: &str = "cluster-plan.json";
/// The list of the files `deepga cluster-plan` wrote into its output folder, with their
/// MD5: the files it may replace.
pub const WRITTEN_FILE: &str = ".deepga-written";

/// Writes `cluster-plan.csv` and `cluster-plan.json` into `out_dir` (created if
/// missing) and returns the two paths. A second run replaces the files the first one
/// wrote, and only them: each file it writes is listed in `out_dir/.deepga-written`
/// with its MD5, and a file of the same name that is not listed there, or whose
/// content changed since, is never overwritten (a one-line error naming it, before
/// anything is written). The files themselves are written atomically; the list names
/// both the old and the new content while they are replaced, so a run killed half-way
/// leaves a folder the next run accepts.
pub fn write_plan(plan: &ClusterPlan, out_dir: &Path) -> Result<(PathBuf, PathBuf), ReportError> {
    let (csv, json) = (out_dir.join(PLAN_CSV), out_dir.join(PLAN_JSON));
    let text = serde_json::to_string_pretty(plan).map_err(|e| parse_err(&json, e.to_string()))?;
    let files = [(PLAN_CSV, render_csv(plan)), (PLAN_JSON, text)];
    let list = out_dir.join(WRITTEN_FILE);
    let mut written = read_written(&list)?;
    for (name, _) in &files {
        let path = out_dir.join(name);
        let ours = match fs::read(&path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(source) => return Err(ReportError::Io { path, source }),
            Ok(bytes) => written
                .get(*name)
                .is_some_and(|sums| sums.contains(&md5_hex(&bytes))),
        };
        if !ours {
            return Err(parse_err(
                &path,
                format!(
                    "exists and is not a file deepga cluster-plan wrote (not listed with its content in {WRITTEN_FILE}): nothing was overwritten (remove it or choose another --out DIR)"
                ),
            ));
        }
    }
    fs::create_dir_all(out_dir).map_err(|source| ReportError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    // Old and new content listed while the files are replaced, then the new alone.
    for (name, bytes) in &files {
        let sums = written.entry((*name).to_string()).or_default();
        sums.push(md5_hex(bytes.as_bytes()));
    }
    crate::output::write_atomic(&list, render_written(&written).as_bytes())?;
    for (name, bytes) in &files {
        crate::output::write_atomic(&out_dir.join(name), bytes.as_bytes())?;
        if let Some(sums) = written.get_mut(*name) {
            sums.drain(..sums.len() - 1);
        }
    }
    crate::output::write_atomic(&list, render_written(&written).as_bytes())?;
    Ok((csv, json))
}

fn md5_hex(bytes: &[u8]) -> String {
    use md5::{Digest, Md5};
    Md5::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The files [`WRITTEN_FILE`] lists, each with the MD5s it accepts (none if it is
/// missing).
fn read_written(path: &Path) -> Result<BTreeMap<String, Vec<String>>, ReportError> {
    let text = match fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(BTreeMap::new()),
        Err(source) => {
            return Err(ReportError::Io {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    let mut out: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        let mut words = line.split_whitespace();
        if let (Some(name), Some(sum)) = (words.next(), words.next()) {
            out.entry(name.to_string())
                .or_default()
                .push(sum.to_string());
        }
    }
    Ok(out)
}

fn render_written(written: &BTreeMap<String, Vec<String>>) -> String {
    let mut s = String::from(
        "# The files deepga cluster-plan wrote into this folder and may replace (name, MD5).\n",
    );
    for (name, sums) in written {
        for sum in sums {
            s.push_str(&format!("{name} {sum}\n"));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bf16_fc_weights_halve_the_fc_bytes_a_step_reads() {
        let f = crate::nn::NetConfig::new(crate::nn::Arch::Large, false);
        let b = crate::nn::NetConfig {
            fc_weights: crate::nn::FcWeights::Bf16,
            ..f.clone()
        };
        let (sf, sb) = (StepBytes::of(&f, ATARI_IO), StepBytes::of(&b, ATARI_IO));
        assert_eq!(sf.fc, 7744.0 * 512.0 * 4.0);
        assert_eq!(sb.fc * 2.0, sf.fc);
        let out = 512.0 * ATARI_IO.actions as f64;
        assert_eq!(sf.other - sb.other, out * 2.0);
    }

    #[test]
    fn the_header_read_is_the_header_written() {
        assert_eq!(JOBS_HEADER, crate::ga::log::JOBS_COLUMNS.join(","));
    }

    fn run(gens: Vec<(Vec<f64>, Vec<f64>)>, fpg: f64) -> RecordedRun {
        RecordedRun {
            dir: PathBuf::from("r"),
            population: gens[0].0.len(),
            frame_budget: 0,
            frames_per_generation: fpg,
            generations: gens
                .into_iter()
                .enumerate()
                .map(|(g, (t, v))| Generation {
                    generation: g as u64,
                    train: t.into_iter().map(|s| Job::new(s, 100)).collect(),
                    validate: v.into_iter().map(|s| Job::new(s, 100)).collect(),
                    update: Vec::new(),
                })
                .collect(),
            final_jobs: Vec::new(),
            master_seconds: 0.0,
        }
    }

    #[test]
    fn the_masters_update_lengthens_every_generation() {
        let gens = vec![(vec![1.0; 8], vec![0.5; 2]), (vec![1.0; 8], vec![])];
        let plain = run(gens.clone(), 1000.0);
        let mut es = run(gens, 1000.0);
        es.master_seconds = 2.5;
        for (w, k) in [(4, 1), (8, 1), (8, 2)] {
            let a = simulate(std::slice::from_ref(&plain), w, k, S);
            let b = simulate(std::slice::from_ref(&es), w, k, S);
            for (x, y) in a.generation_seconds.iter().zip(&b.generation_seconds) {
                if k == 1 {
                    // One run in flight: every worker waits out the update.
                    assert!((y - x - 2.5).abs() < 1e-9, "W {w}: {x} -> {y}");
                } else {
                    // Two runs share the pool: the other's jobs fill part of the wait.
                    assert!(*y > *x && *y <= *x + 2.5 + 1e-9, "W {w} K {k}: {x} -> {y}");
                }
            }
            assert!(b.busy < a.busy, "W {w} K {k}");
        }
    }

    #[test]
    fn an_update_on_the_workers_is_a_barrier_between_train_and_validate() {
        // Train [2, 2] on 2 threads (2 s), update jobs [1, 1, 1, 1] (2 s on 2 threads,
        // 1 s on 4), Adam 0.5 s on the master, validate [1] (1 s).
        let mut r = run(vec![(vec![2.0, 2.0], vec![1.0])], 100.0);
        r.generations[0].update = vec![Job::of(1.0, 0, 0); 4];
        r.master_seconds = 0.5;
        let two = simulate(std::slice::from_ref(&r), 2, 1, S);
        assert!((two.generation_seconds[0] - 5.5).abs() < 1e-9, "{two:?}");
        let four = simulate(std::slice::from_ref(&r), 4, 1, S);
        assert!((four.generation_seconds[0] - 4.5).abs() < 1e-9, "{four:?}");
        assert!((update_seconds(std::slice::from_ref(&r), 2) - 2.5).abs() < 1e-9);
        assert!((update_seconds(std::slice::from_ref(&r), 4) - 1.5).abs() < 1e-9);
        // The master's seconds come once per generation, after the update's sum.
        let m = master_update(&r, 2500, 1000, 1.0);
        assert!(m.on_workers && m.bytes == 28_000, "{m:?}");
        r.generations[0].update.clear();
        let m = master_update(&r, 2500, 1000, 1.0);
        assert!(!m.on_workers && m.bytes == 10_000_000, "{m:?}");
    }

    const S: PlanOptions = PlanOptions { generations: 6 };

    #[test]
    fn one_run_on_two_threads_waits_at_the_validate_barrier() {
        // Train [3, 1, 1, 1], validate [2] on 2 threads. List scheduling:
        //   t=0: thread 0 takes job 0 (0-3), thread 1 job 1 (0-1);
        //   t=1: thread 1 job 2 (1-2); t=2: thread 1 job 3 (2-3): train ends at 3.
        //   t=3: thread 0 takes the validate job (3-5); thread 1 waits 3-5.
        // Every generation: 5 s, 8 busy thread-s of 10, no idle at the train barrier,
        // 2 idle thread-s at the validate barrier = 1 s of the 2-thread pool; frames:
        // 5 jobs x 100 per 5 s per 2 threads = 50 frames/s per thread.
        let r = run(vec![(vec![3.0, 1.0, 1.0, 1.0], vec![2.0])], 500.0);
        let s = simulate(&[r], 2, 1, S);
        assert!((s.busy - 0.8).abs() < 1e-12, "{s:?}");
        assert!((s.idle - 0.2).abs() < 1e-12, "{s:?}");
        assert_eq!(s.generation_seconds, vec![5.0]);
        assert!(s.idle_train_barrier_seconds.abs() < 1e-12, "{s:?}");
        assert!(
            (s.idle_validate_barrier_seconds - 1.0).abs() < 1e-12,
            "{s:?}"
        );
        assert!((s.frames_per_core_second - 50.0).abs() < 1e-9, "{s:?}");
    }

    #[test]
    fn a_second_run_fills_the_barriers() {
        // The same generation, two runs in flight on 2 threads, taken in turn:
        //   t=0: thread 0 takes run 0's job 0 (0-3), thread 1 run 1's job 0 (0-3);
        //   t=3: jobs 1 (3-4) of both; t=4: jobs 2 (4-5); t=5: jobs 3 (5-6): both
        //   train batches end at 6; t=6: both validate jobs (6-8).
        // A generation takes 8 s for each run and the pool is never idle: 100 % busy.
        let r = run(vec![(vec![3.0, 1.0, 1.0, 1.0], vec![2.0])], 500.0);
        let s = simulate(&[r], 2, 2, S);
        assert!((s.busy - 1.0).abs() < 1e-12, "{s:?}");
        assert_eq!(s.generation_seconds, vec![8.0, 8.0]);
        assert_eq!(s.idle_validate_barrier_seconds, 0.0);
    }

    #[test]
    fn a_long_job_leaves_the_pool_idle_at_the_train_barrier() {
        // Train [4, 1, 1, 1, 1] on 4 threads, no validation:
        //   t=0: threads 0-3 take jobs 0-3 (job 0 0-4, the others 0-1);
        //   t=1: thread 1 takes job 4 (1-2); threads 2, 3 wait 1-4 (the train barrier);
        //   t=2: thread 1 waits 2-4. Train ends at 4, which starts the next generation.
        // Per generation: 4 s; busy 8 of 16 thread-s = 50 %; idle 3 + 3 + 2 = 8
        // thread-s at the train barrier = 2 s of the 4-thread pool; none at validation.
        let r = run(vec![(vec![4.0, 1.0, 1.0, 1.0, 1.0], vec![])], 500.0);
        let s = simulate(std::slice::from_ref(&r), 4, 1, S);
        assert!((s.busy - 0.5).abs() < 1e-12, "{s:?}");
        assert_eq!(s.generation_seconds, vec![4.0]);
        assert!((s.idle_train_barrier_seconds - 2.0).abs() < 1e-12, "{s:?}");
        assert_eq!(s.idle_validate_barrier_seconds, 0.0);
        // A run of 10 generations' frames (5,000 at 500 a generation) takes 10 x 4 s;
        // its final evaluation [3, 3, 3] on its 4 threads adds 3 s; a study of 3 such
        // runs one at a time takes 3 x 43 s.
        let mut r = r;
        r.final_jobs = vec![Job::new(3.0, 10); 3];
        let plan = cluster_plan(&[r], &[(4, 1)], 5000, 3);
        assert!((plan.rows[0].run_seconds - 43.0).abs() < 1e-9, "{plan:?}");
        assert!(
            (plan.rows[0].study_seconds - 129.0).abs() < 1e-9,
            "{plan:?}"
        );
    }

    #[test]
    fn the_study_goes_in_waves_of_k_with_the_rest_last() {
        // Train [1, 1] on 2 threads, no validation: a generation is 1 s whatever K
        // (K = 2: two runs share the 2 threads, one job each at a time: 2 s per
        // generation). Budget = 3 generations. K = 2, 3 runs: one wave of two runs
        // (3 x 2 s = 6 s), then the last run alone (3 x 1 s = 3 s): 9 s.
        let r = run(vec![(vec![1.0, 1.0], vec![])], 100.0);
        let plan = cluster_plan(&[r], &[(2, 1), (2, 2)], 300, 3);
        assert!((plan.rows[0].run_seconds - 3.0).abs() < 1e-9, "{plan:?}");
        assert!((plan.rows[0].study_seconds - 9.0).abs() < 1e-9, "{plan:?}");
        assert!(
            (plan.rows[1].generation_seconds - 2.0).abs() < 1e-9,
            "{plan:?}"
        );
        assert!((plan.rows[1].study_seconds - 9.0).abs() < 1e-9, "{plan:?}");
    }

    #[test]
    fn busy_and_idle_add_up_on_mixed_recordings() {
        // Two recorded runs of unequal generations, 3 runs in flight on 5 threads: the
        // idle thread-seconds plus the busy ones fill the window (a thread is always
        // playing a job or waiting at a barrier), and the pool is neither always busy
        // nor always idle.
        let a = run(
            vec![
                (vec![2.0, 0.5, 0.5, 3.0, 1.0], vec![1.5, 1.5]),
                (vec![1.0, 1.0, 4.0, 1.0, 0.2], vec![2.5]),
            ],
            400.0,
        );
        let b = run(vec![(vec![0.3; 5], vec![0.9, 0.1])], 300.0);
        let s = simulate(&[a, b], 5, 3, S);
        assert!(s.busy > 0.0 && s.busy < 1.0, "{s:?}");
        assert!((s.busy + s.idle - 1.0).abs() < 1e-9, "{s:?}");
        assert_eq!(s.generation_seconds.len(), 3);
        assert!(s.generation_seconds.iter().all(|g| *g > 0.0));
    }

    #[test]
    fn pick_concurrency_covers_the_threads_with_train_jobs() {
        // 16 x 720 / 1000 = 11.52 -> 12 runs.
        let (k, why) = pick_concurrency(720, 1000, 120);
        assert_eq!(k, 12, "{why}");
        assert!(
            why.contains("720 threads") && !why.contains("bounded"),
            "{why}"
        );
        // Bounded by the runs left.
        let (k, why) = pick_concurrency(3000, 1000, 5);
        assert_eq!(k, 5);
        assert!(why.contains("bounded by the 5 run(s) left"), "{why}");
        // 16 x 64 / 1000 = 1.02 -> 2; a small pool of a large population: 1.
        assert_eq!(pick_concurrency(64, 1000, 120).0, 2);
        assert_eq!(pick_concurrency(2, 1000, 120).0, 1);
        // No live threads, no runs left, population 0: never below 1.
        assert_eq!(pick_concurrency(0, 1000, 120).0, 1);
        assert_eq!(pick_concurrency(720, 1000, 0).0, 1);
        assert_eq!(pick_concurrency(4, 0, 10).0, 10);
    }

    #[test]
    fn jobs_csv_is_parsed_in_job_order_and_checked() {
        let p = Path::new("jobs.csv");
        // Rows out of order; a worker name with a comma in it ("my,worker").
        let text = format!(
            "{JOBS_HEADER}\n0,train,1,1,10,w,5.0,6.5\n0,train,0,1,20,my,worker,1.0,3.0\n\
             0,validate,0,8,80,w,4.0,5.0\n1,train,0,1,5,w,7,7.25\n9,final,0,1,3,w,9,10\n"
        );
        let (gens, fin) = parse_jobs(p, &text).unwrap();
        assert_eq!(gens.len(), 2);
        assert_eq!(gens[0].train, vec![Job::new(2.0, 20), Job::new(1.5, 10)]);
        assert_eq!(gens[0].validate, vec![Job::of(1.0, 80, 8)]);
        assert_eq!(gens[1].train, vec![Job::new(0.25, 5)]);
        assert!(gens[1].validate.is_empty());
        assert_eq!(fin, vec![Job::new(1.0, 3)]);
        for (bad, want) in [
            ("generation,phase\n", "expected `generation,phase,job"),
            ("0,train,0,1,10,w,2,1\n", "before start"),
            (
                "0,train,0,1,10,w,1,2\n0,train,0,1,10,w,1,2\n",
                "listed twice",
            ),
            ("0,train,1,1,10,w,1,2\n", "has no job 0"),
            ("0,test,0,1,10,w,1,2\n", "phase"),
            ("0,validate,0,1,10,w,1,2\n", "no train jobs"),
            ("0,train,x,1,10,w,1,2\n", "line 2: job"),
        ] {
            let text = if bad.starts_with("generation") {
                bad.to_string()
            } else {
                format!("{JOBS_HEADER}\n{bad}")
            };
            let e = parse_jobs(p, &text).unwrap_err().to_string();
            assert!(e.contains(want) && !e.contains('\n'), "{bad}: {e}");
        }
    }

    #[test]
    fn split_validation_shares_each_job_out_by_episode() {
        let mut r = run(vec![(vec![1.0], vec![])], 100.0);
        // Two validation jobs: 3 episodes in 6 s (frames 10), 2 episodes in 1 s (frames 4).
        r.generations[0].validate = vec![Job::of(6.0, 10, 3), Job::of(1.0, 4, 2)];
        let mut plain = r.clone();
        split_validation(&mut plain, 1.0);
        // 6 / 3 = 2 s each, frames 10 = 4 + 3 + 3; 1 / 2 = 0.5 s each, frames 2 + 2.
        assert_eq!(
            plain.generations[0].validate,
            vec![
                Job::new(2.0, 4),
                Job::new(2.0, 3),
                Job::new(2.0, 3),
                Job::new(0.5, 2),
                Job::new(0.5, 2),
            ]
        );
        // A lockstep gain of 1.2: one at a time, each episode takes 1.2x its share.
        let mut slow = r.clone();
        split_validation(&mut slow, 1.2);
        let secs: Vec<f64> = slow.generations[0]
            .validate
            .iter()
            .map(|j| j.seconds)
            .collect();
        assert_eq!(secs, vec![2.4, 2.4, 2.4, 0.6, 0.6]);
        // Train jobs are untouched; the frames are all kept.
        assert_eq!(slow.generations[0].train, r.generations[0].train);
        // On 5 threads the validate batch drops from 6 s (its longest job) to 2 s.
        assert_eq!(makespan(&r.generations[0].validate, 5), 6.0);
        assert_eq!(makespan(&plain.generations[0].validate, 5), 2.0);
    }

    #[test]
    fn makespan_is_list_scheduling() {
        // [3, 1, 1, 1] on 2 threads: 0-3 | 0-1, 1-2, 2-3 -> 3; on 1 thread: 6.
        let jobs: Vec<Job> = [3.0, 1.0, 1.0, 1.0].map(|s| Job::new(s, 1)).to_vec();
        assert_eq!(makespan(&jobs, 2), 3.0);
        assert_eq!(makespan(&jobs, 1), 6.0);
        assert_eq!(makespan(&[], 4), 0.0);
    }
}
