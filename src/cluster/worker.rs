//! The worker's side: `deepga worker --redis URL` serves every live run on that Redis.
//!
//! The process keeps the list of live runs (the registry [`RUNS`], each run's lease and
//! info), refreshed every [`RUNS_REFRESH`]. Each thread takes its next job from the
//! runs in turn: a Lua script reads at most one entry from the runs' jobs streams,
//! starting after the run the thread served last, so every run with jobs gets its share
//! of every thread (no run starves, whatever the others queue). The same script posts
//! the thread's last answer and returns the run's batch marker with the entry: one
//! round trip a job. When no run has a job the thread blocks on all the streams at
//! once. Parameters come from one [`BudgetCache`] per process (a map per run under one
//! `--cache-mb` budget).
use super::{
    bytes_f32, field, get_json, BatchInfo, ClusterError, ClusterOptions, DenseHeader, JobMsg, Link,
    ResultMeta, RunInfo, RunKeys, GROUP, RUNS, VERSION, WORKER_PREFIX, WORKER_TTL,
};
use crate::config::{Config, EnvConfig};
use crate::eval::score::{protocol_env, Protocol};
use crate::eval::{unix_seconds, Episode, NoiseSum, Phase, Worker};
use crate::genome::{BudgetCache, Genome, NoiseTable};
use crate::nn::{ConvImpl, Layout};
use indicatif::{ProgressBar, ProgressStyle};
use redis::streams::{StreamReadOptions, StreamReadReply};
use redis::{Commands, Connection, RedisError};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};

/// How often a worker process re-reads the registry of live runs.
pub const RUNS_REFRESH: Duration = Duration::from_millis(500);
/// How often a worker process renews its registration (threads) for [`super::live_threads`].
const REGISTER_EVERY: Duration = Duration::from_secs(2);

/// Default parameter-cache budget per worker thread, in MB. A node with 4 GB per core
/// runs one thread per core: 2 GB of cached vectors per thread leaves the other half
/// for each thread's players (a network and its emulators per distinct game and network
/// setting of the live runs, shared by the runs that agree on it) and the process.
/// That is about 125 Large-net vectors (16.2 MB each) per thread; a chapter-7 run needs
/// about 50 at once (its 20 parents, 10 candidates and the next 20 parents, built from
/// the parents by one mutation each), so a 2-thread worker keeps 4 such runs whole.
pub const DEFAULT_CACHE_MB_PER_THREAD: usize = 2048;

/// Options of a worker process.
#[derive(Debug, Clone)]
pub struct WorkerOptions {
    pub cluster: ClusterOptions,
    /// Threads, one job each at a time (0 = one per logical CPU).
    pub threads: usize,
    /// Name in the consumer groups and in determinism errors (default `host-pid`).
    pub name: Option<String>,
    /// Post zero-frame results without playing (the bench's simulated workers).
    pub simulate: bool,
    /// Hide the status line.
    pub quiet: bool,
    /// Set to stop serving (in-process workers of the bench); `None`: serve forever.
    pub stop: Option<Arc<AtomicBool>>,
    /// Budget of the parameter cache over every run, in MB (`None`: the default,
    /// [`DEFAULT_CACHE_MB_PER_THREAD`] per thread).
    pub cache_mb: Option<usize>,
    /// Serve runs of another deepga build, if they use `net.conv_impl = "direct"`
    /// (deepga's own convolutions, whose bits are tested to be the same on every CPU and
    /// kernel set); runs on libtorch's convolutions are refused all the same.
    pub allow_other_build: bool,
}

/// The stop flag of a `deepga worker` process: the first Ctrl-C (SIGINT) or SIGTERM sets
/// it, and the worker stops once its threads' current jobs are played and posted (no job
/// is left half done, so the master need not wait out its claim timeout: SLURM ends a
/// job step with SIGTERM); a second signal exits at once (the master reclaims what was
/// in flight).
pub fn stop_on_ctrl_c() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    // SIGTERM on a thread of its own (signal-hook; ctrlc takes SIGINT only, and its
    // `termination` feature would change every subcommand's SIGTERM, `train`'s too).
    match signal_hook::iterator::Signals::new([signal_hook::consts::SIGTERM]) {
        Ok(mut signals) => {
            let s = stop.clone();
            std::thread::spawn(move || {
                for _ in signals.forever() {
                    if s.swap(true, Ordering::SeqCst) {
                        eprintln!(
                            "second signal: exiting now (the master requeues the jobs in flight)"
                        );
                        std::process::exit(143);
                    }
                    eprintln!(
                        "SIGTERM: stopping after the jobs in flight (a second signal exits now)"
                    );
                }
            });
        }
        Err(e) => eprintln!("warning: SIGTERM will end the worker at once ({e})"),
    }
    let s = stop.clone();
    let installed = ctrlc::set_handler(move || {
        if s.swap(true, Ordering::SeqCst) {
            eprintln!("second Ctrl-C: exiting now (the master requeues the jobs in flight)");
            std::process::exit(130);
        }
        eprintln!("Ctrl-C: stopping after the jobs in flight (press again to exit now)");
    });
    if let Err(e) = installed {
        eprintln!("warning: Ctrl-C will end the worker at once ({e})");
    }
    stop
}

/// What a worker process has done.
#[derive(Debug, Default)]
pub struct Counters {
    pub jobs: AtomicU64,
    pub frames: AtomicU64,
    pub stale: AtomicU64,
    /// Jobs played per run id.
    pub per_run: Mutex<BTreeMap<String, u64>>,
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "host".into())
}

/// What a thread's player ([`Worker`]: a network and its emulators) is made from: the
/// environment a job plays on, the network config, the lockstep width. Runs that agree on
/// these (a study's seeds of one game and architecture) share each thread's player, as
/// one run's jobs do (its parameters are loaded per job, every episode starts from a
/// reset), so the players cost per distinct setting, not per live run.
#[derive(Debug, Clone, PartialEq)]
struct Plays {
    env: EnvConfig,
    net: crate::nn::NetConfig,
    lockstep: usize,
}

/// A live run as this process serves it.
struct LiveRun {
    info: RunInfo,
    keys: RunKeys,
    layout: Layout,
    /// Its players: for training and validation jobs, and for the final evaluation.
    plays: [Plays; 2],
    /// The pool being played: its key, its members' parameters (the chains', then the
    /// dense ones') and its noise table.
    pool: Mutex<PoolParams>,
    /// The update batch's sum (an evolution strategy's), with its pool key.
    sum: Mutex<Option<(String, Arc<NoiseSum>)>>,
}

/// A pool's key, members and noise table, as a worker holds them.
#[derive(Default)]
struct PoolParams {
    key: String,
    members: Vec<Arc<Vec<f32>>>,
    noise: Option<Arc<NoiseTable>>,
}

/// What the threads of a worker process share.
struct Shared<'a> {
    opts: &'a WorkerOptions,
    /// `worker NAME`, for messages.
    who: String,
    runs: RwLock<Vec<Arc<LiveRun>>>,
    /// Runs this process will not serve (another build, a config that does not hash to
    /// its announced hash here): their infos, so that each is refused once, with one
    /// warning, until its master publishes it anew (a resume).
    refused: Mutex<Vec<RunInfo>>,
    cache: Mutex<BudgetCache>,
    /// Jobs being played: (jobs stream, entry id, consumer), for the heartbeat.
    inflight: Mutex<Vec<(String, String, String)>>,
    done: AtomicBool,
    error: Mutex<Option<ClusterError>>,
    counters: &'a Counters,
}

impl Shared<'_> {
    fn fail(&self, e: ClusterError) {
        if let Ok(mut s) = self.error.lock() {
            s.get_or_insert(e);
        }
        self.done.store(true, Ordering::Relaxed);
    }

    fn halted(&self) -> bool {
        self.done.load(Ordering::Relaxed)
            || self
                .opts
                .stop
                .as_ref()
                .is_some_and(|s| s.load(Ordering::Relaxed))
    }

    fn runs(&self) -> Vec<Arc<LiveRun>> {
        self.runs.read().map(|r| r.clone()).unwrap_or_default()
    }

    /// Whether this run (this session of it) was refused already.
    fn is_refused(&self, info: &RunInfo) -> bool {
        self.refused.lock().is_ok_and(|r| r.contains(info))
    }

    /// Refuses a run: one warning line, the run left out (its jobs are never read here,
    /// so they stay for a worker that can play them), the other runs served as before.
    fn refuse(&self, info: &RunInfo, e: &ClusterError) {
        eprintln!(
            "warning: {}: not serving run {} (its jobs stay for other workers; serving the other runs): {e}",
            self.who, info.run_id
        );
        if let Ok(mut r) = self.refused.lock() {
            r.retain(|o| o.run_id != info.run_id);
            r.push(info.clone());
        }
        if let Ok(mut rs) = self.runs.write() {
            rs.retain(|r| r.info.run_id != info.run_id);
        }
    }
}

/// Serves every live run until stopped or an error (Redis refusing the credentials, a
/// job whose config hash is not its run's). A run this worker cannot play bit for bit
/// (another build, a config that hashes otherwise here) is refused with one warning
/// line, and the other runs are served.
pub fn serve(opts: &WorkerOptions) -> Result<Arc<Counters>, ClusterError> {
    let name = opts
        .name
        .clone()
        .unwrap_or_else(|| format!("{}-{}", host_name(), std::process::id()));
    let who = format!("worker {name}");
    let mut link = Link::open(&opts.cluster, &who)?;
    let counters = Arc::new(Counters::default());
    let threads = if opts.threads == 0 {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    } else {
        opts.threads
    };
    let budget_mb = opts
        .cache_mb
        .unwrap_or(DEFAULT_CACHE_MB_PER_THREAD * threads);
    let shared = Shared {
        opts,
        who: who.clone(),
        runs: RwLock::new(Vec::new()),
        refused: Mutex::new(Vec::new()),
        cache: Mutex::new(BudgetCache::new(budget_mb << 20)),
        inflight: Mutex::new(Vec::new()),
        done: AtomicBool::new(false),
        error: Mutex::new(None),
        counters: &counters,
    };
    let status = (!opts.quiet).then(|| {
        let b = ProgressBar::new_spinner();
        b.set_style(
            ProgressStyle::with_template("{spinner} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        b
    });
    let register_key = format!("{WORKER_PREFIX}{name}");
    std::thread::scope(|s| {
        for t in 0..threads {
            let shared = &shared;
            let consumer = format!("{name}/{t}");
            s.spawn(move || {
                tch::set_num_threads(1);
                if let Err(e) = thread_loop(shared, t, &consumer) {
                    shared.fail(e);
                }
            });
        }
        let sh = &shared;
        let n = &name;
        s.spawn(move || heartbeat_loop(sh, n));
        let start = Instant::now();
        let mut last_runs: Option<Instant> = None;
        let mut last_register: Option<Instant> = None;
        let mut said_waiting = false;
        while !shared.halted() {
            if last_register.is_none_or(|t| t.elapsed() >= REGISTER_EVERY) {
                last_register = Some(Instant::now());
                let r = link.call(|con| {
                    con.pset_ex::<_, _, ()>(&register_key, threads, WORKER_TTL.as_millis() as u64)
                });
                if let Err(e) = r {
                    shared.fail(e);
                    break;
                }
            }
            if last_runs.is_none_or(|t| t.elapsed() >= RUNS_REFRESH) {
                last_runs = Some(Instant::now());
                match refresh_runs(&shared, &mut link) {
                    Ok(live) => {
                        if live.is_empty() && !said_waiting && !opts.quiet {
                            eprintln!(
                                "{who}: waiting for a run on {}",
                                super::redacted(&opts.cluster.url)
                            );
                            said_waiting = true;
                        }
                        for r in &live {
                            if !opts.quiet {
                                eprintln!(
                                    "{who}: serving run {} (session {})",
                                    r.info.run_id, r.info.session
                                );
                            }
                            said_waiting = false;
                        }
                    }
                    Err(e) => {
                        shared.fail(e);
                        break;
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(100));
            if let Some(b) = &status {
                let frames = counters.frames.load(Ordering::Relaxed);
                let per_run = counters
                    .per_run
                    .lock()
                    .map(|m| {
                        m.iter()
                            .map(|(id, n)| format!("{id} {n}"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    })
                    .unwrap_or_default();
                b.set_message(format!(
                    "worker {name} | {} live runs | jobs per run: {per_run} | {:.0} frames/s",
                    shared.runs().len(),
                    frames as f64 / start.elapsed().as_secs_f64().max(1e-9)
                ));
                b.tick();
            }
        }
        shared.done.store(true, Ordering::Relaxed);
    });
    link.try_once(|con| con.del::<_, ()>(&register_key));
    if let Some(b) = status {
        b.finish_and_clear();
    }
    match shared.error.into_inner().ok().flatten() {
        Some(e) => Err(e),
        None => Ok(counters),
    }
}

/// Refuses work from another build (`VERSION` carries the build id) unless
/// `allow_other` (`--allow-other-build`; the run's config is checked by the caller).
fn check_version(theirs: &str, what: &str, allow_other: bool) -> Result<(), ClusterError> {
    if theirs != VERSION && !allow_other {
        return Err(ClusterError::Version(format!(
            "{what} comes from deepga {theirs}, this worker is deepga {VERSION}: build every machine from the same sources (compare `deepga --version`), or pass --allow-other-build for runs with net.conv_impl = \"direct\""
        )));
    }
    Ok(())
}

/// Errors that refuse one run, not the worker: the run's build, its config (that does
/// not parse or hash the same here), its environment (a ROM this machine lacks).
fn refusable(e: &ClusterError) -> bool {
    matches!(
        e,
        ClusterError::Version(_)
            | ClusterError::ConfigHash(_)
            | ClusterError::Config(_)
            | ClusterError::Eval(_)
    )
}

/// A run's info checked against this build: its version and its config hash.
fn live_run(info: &RunInfo, shared: &Shared) -> Result<LiveRun, ClusterError> {
    let opts = shared.opts;
    let info = info.clone();
    let what = format!("run {}", info.run_id);
    check_version(&info.version, &what, opts.allow_other_build)?;
    let cfg = Config::from_str_with(&info.config, "the run's config", &[])?;
    if info.version != VERSION {
        if cfg.net.conv_impl != ConvImpl::Direct {
            return Err(ClusterError::Version(format!(
                "{what} comes from deepga {}, this worker is deepga {VERSION}, and it uses libtorch's convolutions, whose bits depend on the build: run the same build on every machine (--allow-other-build serves only net.conv_impl = \"direct\")",
                info.version
            )));
        }
        eprintln!(
            "{}: serving {what} of another build ({}, this worker is {VERSION}) with --allow-other-build: its direct convolutions give the same bits",
            shared.who, info.version
        );
    }
    if cfg.hash() != info.config_hash {
        return Err(ClusterError::ConfigHash(format!(
            "run {} announces config hash {}, but its config hashes to {} here: run every machine on the same deepga build",
            info.run_id,
            info.config_hash,
            cfg.hash()
        )));
    }
    let env = crate::eval::make_env(&cfg.env)?;
    let io = crate::eval::io_shape(env.as_ref());
    drop(env);
    let layout = crate::nn::layout(&cfg.net, io);
    let plays = [Phase::Train, Phase::Final].map(|phase| Plays {
        env: job_env(&cfg, phase),
        net: cfg.net.clone(),
        lockstep: cfg.ga.lockstep,
    });
    Ok(LiveRun {
        plays,
        keys: RunKeys::new(&info.run_id),
        info,
        layout,
        pool: Mutex::new(PoolParams::default()),
        sum: Mutex::new(None),
    })
}

/// Reads the registry: the runs whose lease is held, in run-id order; keeps the state
/// of runs whose session is unchanged; drops the cache of runs that are gone. Returns
/// the runs that are new to this process.
fn refresh_runs(shared: &Shared, link: &mut Link) -> Result<Vec<Arc<LiveRun>>, ClusterError> {
    let mut ids: Vec<String> = link.call(|con| con.smembers(RUNS))?;
    ids.sort();
    if ids.is_empty() {
        if let Ok(mut r) = shared.runs.write() {
            r.clear();
        }
        return Ok(Vec::new());
    }
    let infos: Vec<(String, bool, Option<Vec<u8>>)> = link.call(|con| {
        let mut p = redis::pipe();
        for id in &ids {
            let k = RunKeys::new(id);
            p.exists(&k.lease).get(&k.info);
        }
        let flat: Vec<redis::Value> = p.query(con)?;
        let mut out = Vec::new();
        for (id, pair) in ids.iter().zip(flat.chunks(2)) {
            let live: bool = redis::from_redis_value(pair[0].clone()).unwrap_or(false);
            let info: Option<Vec<u8>> = redis::from_redis_value(pair[1].clone()).unwrap_or(None);
            out.push((id.clone(), live, info));
        }
        Ok(out)
    })?;
    let old = shared.runs();
    let mut now = Vec::new();
    let mut fresh = Vec::new();
    for (id, live, info) in infos {
        let (true, Some(bytes)) = (live, info) else {
            continue;
        };
        let info: RunInfo = serde_json::from_slice(&bytes).map_err(|e| ClusterError::Protocol {
            stream: RunKeys::new(&id).info,
            msg: e.to_string(),
        })?;
        match old.iter().find(|r| r.info == info) {
            Some(r) => now.push(r.clone()),
            None if shared.is_refused(&info) => {}
            None => match live_run(&info, shared) {
                Ok(r) => {
                    let r = Arc::new(r);
                    fresh.push(r.clone());
                    now.push(r);
                }
                Err(e) if refusable(&e) => shared.refuse(&info, &e),
                Err(e) => return Err(e),
            },
        }
    }
    if let Ok(mut r) = shared.refused.lock() {
        // A run that is gone is forgotten (a run of that id is judged anew).
        r.retain(|o| ids.contains(&o.run_id));
    }
    let hashes: Vec<String> = now.iter().map(|r| r.info.config_hash.clone()).collect();
    if let Ok(mut c) = shared.cache.lock() {
        for ns in c.namespaces() {
            if !hashes.contains(&ns) {
                c.forget(&ns);
            }
        }
    }
    if let Ok(mut r) = shared.runs.write() {
        *r = now;
    }
    Ok(fresh)
}

/// Keeps this process's jobs from being reclaimed while they are played: four times per
/// claim timeout, each in-flight job still owned by this worker has its idle time reset
/// (an owner-checked `XCLAIM ... JUSTID`, atomic in Lua, so a job already reclaimed by
/// the master is never taken back).
fn heartbeat_loop(shared: &Shared, name: &str) {
    const SCRIPT: &str = r#"
local n = 0
for i = 1, #KEYS do
  local id, consumer = ARGV[2 * i], ARGV[2 * i + 1]
  local p = redis.call('XPENDING', KEYS[i], ARGV[1], id, id, 1)
  if p[1] and p[1][2] == consumer then
    redis.call('XCLAIM', KEYS[i], ARGV[1], consumer, 0, id, 'JUSTID')
    n = n + 1
  end
end
return n
"#;
    let script = redis::Script::new(SCRIPT);
    let Ok(mut link) = Link::open_quiet(&shared.opts.cluster, &format!("worker {name}")) else {
        return;
    };
    let mut last = Instant::now();
    while !shared.halted() {
        std::thread::sleep(Duration::from_millis(50));
        // The shortest claim timeout of the live runs.
        let timeout = shared
            .runs()
            .iter()
            .map(|r| r.info.claim_timeout_ms)
            .min()
            .unwrap_or(60_000);
        if last.elapsed() < Duration::from_millis((timeout / 4).max(50)) {
            continue;
        }
        last = Instant::now();
        let jobs: Vec<(String, String, String)> = shared
            .inflight
            .lock()
            .map(|v| v.clone())
            .unwrap_or_default();
        if jobs.is_empty() {
            continue;
        }
        let _ = link.call(|con| {
            let mut inv = script.prepare_invoke();
            inv.arg(GROUP);
            for (key, id, consumer) in &jobs {
                inv.key(key).arg(id).arg(consumer);
            }
            inv.invoke::<i64>(con)
        });
    }
}

/// One round trip a job: posts the thread's last answer, if any (its result entry and
/// the acknowledgement of its job, atomically, as the script runs whole), then reads at
/// most one new entry for `consumer` from the runs' jobs streams, trying them in order
/// from the first (the fair pick across runs: the caller rotates the order), and returns
/// it with its run's batch marker (so the worker can tell a stale job without asking).
///
/// KEYS: the answer's results and jobs streams (when `ARGV[3]` is `1`), then each run's
/// jobs stream and batch key. ARGV: group, consumer, `1` or `0`, then the answer's job
/// id, meta and episodes.
const STEP_SCRIPT: &str = r#"
local first = 1
if ARGV[3] == '1' then
  redis.call('XADD', KEYS[1], '*', 'meta', ARGV[5], 'episodes', ARGV[6])
  redis.call('XACK', KEYS[2], ARGV[1], ARGV[4])
  first = 3
end
for i = first, #KEYS - 1, 2 do
  local ok, r = pcall(redis.call, 'XREADGROUP', 'GROUP', ARGV[1], ARGV[2], 'COUNT', 1, 'STREAMS', KEYS[i], '>')
  if ok and r and r[1] then
    local e = r[1][2][1]
    if e then
      return {KEYS[i], e[1], e[2], redis.call('GET', KEYS[i + 1])}
    end
  end
end
return false
"#;

/// A played job's answer, posted by the thread's next [`STEP_SCRIPT`] call.
struct Answer {
    /// The run's results stream.
    results: String,
    /// The jobs stream and entry id to acknowledge.
    stream: String,
    id: String,
    meta: Vec<u8>,
    episodes: Vec<u8>,
}

/// An entry taken from a run's jobs stream.
struct Taken {
    stream: String,
    id: String,
    /// Its `job` field (`None`: trimmed away while pending, or garbage).
    job: Option<Vec<u8>>,
    /// The run's batch marker when the entry was read, if the read fetched it.
    batch: Option<Option<Vec<u8>>>,
}

/// Posts `answer` and picks one entry from the first of `streams` (jobs stream, batch
/// key) that has one, in the given order. The answer is posted (and taken from
/// `answer`) whatever the pick finds.
fn step(
    link: &mut Link,
    script: &redis::Script,
    consumer: &str,
    answer: &mut Option<Answer>,
    streams: &[(String, String)],
) -> Result<Option<Taken>, ClusterError> {
    type Reply = Option<(String, String, Vec<redis::Value>, Option<Vec<u8>>)>;
    let picked: Reply = link.call(|con| {
        let mut inv = script.prepare_invoke();
        if let Some(a) = answer.as_ref() {
            inv.key(&a.results).key(&a.stream);
        }
        for (jobs, batch) in streams {
            inv.key(jobs).key(batch);
        }
        inv.arg(GROUP).arg(consumer);
        match answer.as_ref() {
            Some(a) => inv
                .arg("1")
                .arg(&a.id)
                .arg(a.meta.as_slice())
                .arg(a.episodes.as_slice()),
            None => inv.arg("0"),
        };
        inv.invoke(con)
    })?;
    *answer = None;
    Ok(picked.map(|(stream, id, fields, batch)| {
        let mut job = None;
        for pair in fields.chunks(2) {
            if let [k, v] = pair {
                if redis::from_redis_value::<String>(k.clone()).is_ok_and(|k| k == "job") {
                    job = redis::from_redis_value::<Vec<u8>>(v.clone()).ok();
                }
            }
        }
        Taken {
            stream,
            id,
            job,
            batch: Some(batch),
        }
    }))
}

/// Whatever arrives on any of `streams` within a second (when no run had a job).
fn wait_entries(
    link: &mut Link,
    consumer: &str,
    streams: &[String],
) -> Result<Vec<Taken>, ClusterError> {
    let opts = StreamReadOptions::default()
        .group(GROUP, consumer)
        .block(1000)
        .count(1);
    let ids: Vec<&str> = streams.iter().map(|_| ">").collect();
    let reply: Option<StreamReadReply> = link.call(|con| {
        match con.xread_options(streams, &ids, &opts) {
            // A run finished (its stream is gone) or Redis lost its data: the registry
            // is re-read within RUNS_REFRESH.
            Err(e) if matches!(e.code(), Some("NOGROUP") | Some("UNBLOCKED")) => {
                std::thread::sleep(Duration::from_millis(100));
                Ok(None)
            }
            other => other,
        }
    })?;
    Ok(reply
        .into_iter()
        .flat_map(|r| r.keys)
        .flat_map(|k| {
            let key = k.key;
            k.ids.into_iter().map(move |e| Taken {
                stream: key.clone(),
                id: e.id.clone(),
                job: field(&e, "job"),
                batch: None,
            })
        })
        .collect())
}

fn ack(con: &mut Connection, stream: &str, id: &str) -> Result<(), RedisError> {
    con.xack::<_, _, _, ()>(stream, GROUP, &[id])
}

/// The environment a job of `phase` plays on: the run's, or for the final evaluation
/// the thesis protocol's (as `score::evaluate` plays it).
fn job_env(cfg: &Config, phase: Phase) -> EnvConfig {
    match phase {
        Phase::Final => protocol_env(&cfg.env, Protocol::Thesis).0,
        _ => cfg.env.clone(),
    }
}

fn thread_loop(shared: &Shared, thread: usize, consumer: &str) -> Result<(), ClusterError> {
    let mut link = Link::open_quiet(&shared.opts.cluster, &format!("worker {consumer}"))?;
    let script = redis::Script::new(STEP_SCRIPT);
    // This thread's players, one per setting some live run plays.
    let mut nets: Vec<(Plays, Worker)> = Vec::new();
    let mut cursor = thread;
    // The last job's answer, posted with the next pick.
    let mut answer: Option<Answer> = None;
    while !shared.halted() {
        let runs = shared.runs();
        if runs.is_empty() {
            if answer.is_some() {
                step(&mut link, &script, consumer, &mut answer, &[])?;
            }
            std::thread::sleep(Duration::from_millis(100));
            continue;
        }
        nets.retain(|(p, _)| runs.iter().any(|r| r.plays.contains(p)));
        let r = runs.len();
        let keys: Vec<(String, String)> = (0..r)
            .map(|i| &runs[(cursor + i) % r].keys)
            .map(|k| (k.jobs.clone(), k.batch.clone()))
            .collect();
        let entries = match step(&mut link, &script, consumer, &mut answer, &keys)? {
            Some(t) => vec![t],
            None => {
                let streams: Vec<String> = keys.into_iter().map(|(j, _)| j).collect();
                wait_entries(&mut link, consumer, &streams)?
            }
        };
        for taken in entries {
            let Some(pos) = runs.iter().position(|r| r.keys.jobs == taken.stream) else {
                continue;
            };
            cursor = pos + 1;
            if answer.is_some() {
                // Two entries from one blocking read: post the first's answer now.
                step(&mut link, &script, consumer, &mut answer, &[])?;
            }
            answer = play_entry(shared, &mut link, &mut nets, &runs[pos], consumer, taken)?;
        }
    }
    if answer.is_some() {
        step(&mut link, &script, consumer, &mut answer, &[])?;
    }
    Ok(())
}

/// Plays one entry; returns its answer for the thread's next [`step`] (`None`: the
/// entry was stale or garbage and is acknowledged already, or left pending for another
/// worker).
fn play_entry(
    shared: &Shared,
    link: &mut Link,
    nets: &mut Vec<(Plays, Worker)>,
    run: &Arc<LiveRun>,
    consumer: &str,
    taken: Taken,
) -> Result<Option<Answer>, ClusterError> {
    let Taken {
        stream,
        id,
        job,
        mut batch,
    } = taken;
    let (stream, id) = (stream.as_str(), id.as_str());
    let msg: JobMsg = match job.map(|b| serde_json::from_slice(&b)) {
        Some(Ok(m)) => m,
        // An entry trimmed away while pending (its batch is over), or garbage.
        _ => return link.call(|con| ack(con, stream, id)).map(|()| None),
    };
    check_version(
        &msg.version,
        &format!("job {} of generation {}", msg.index, msg.generation),
        shared.opts.allow_other_build,
    )?;
    let mut run = run.clone();
    // The batch marker read with the entry is the run's current one, unless the entry
    // belongs to a session the registry has not shown yet (read it again then).
    if msg.session != run.info.session {
        batch = None;
        // A new session of the run (resumed) that the registry has not shown yet, or a
        // job of a dead master's session.
        let now: Option<Result<RunInfo, String>> =
            link.call(|con| get_json(con, &run.keys.info))?;
        match now.and_then(Result::ok) {
            Some(info) if info.session == msg.session => {
                let fresh = match live_run(&info, shared) {
                    Ok(r) => Arc::new(r),
                    Err(e) if refusable(&e) => {
                        // The job stays pending: the master requeues it for another
                        // worker after its claim timeout.
                        shared.refuse(&info, &e);
                        return Ok(None);
                    }
                    Err(e) => return Err(e),
                };
                if let Ok(mut rs) = shared.runs.write() {
                    for r in rs.iter_mut() {
                        if r.keys.run_id == fresh.keys.run_id {
                            *r = fresh.clone();
                        }
                    }
                }
                run = fresh;
            }
            _ => {
                shared.counters.stale.fetch_add(1, Ordering::Relaxed);
                return link.call(|con| ack(con, stream, id)).map(|()| None);
            }
        }
    }
    if msg.config_hash != run.info.config_hash {
        return Err(ClusterError::ConfigHash(format!(
            "job {} of generation {} carries config hash {}, but run {} has config hash {}: refusing it",
            msg.index, msg.generation, msg.config_hash, run.info.run_id, run.info.config_hash
        )));
    }
    let marker = match batch {
        Some(bytes) => bytes,
        None => link.call(|con| con.get::<_, Option<Vec<u8>>>(&run.keys.batch))?,
    };
    let current = marker.and_then(|b| serde_json::from_slice::<BatchInfo>(&b).ok());
    if !current.is_some_and(|b| {
        b.session == msg.session && b.generation == msg.generation && b.phase == msg.phase
    }) {
        shared.counters.stale.fetch_add(1, Ordering::Relaxed);
        return link.call(|con| ack(con, stream, id)).map(|()| None);
    }
    // Heartbeats from here on: building a late joiner's pool can take a while.
    let key = (stream.to_string(), id.to_string(), consumer.to_string());
    if let Ok(mut v) = shared.inflight.lock() {
        v.push(key.clone());
    }
    let unmark = || {
        if let Ok(mut v) = shared.inflight.lock() {
            v.retain(|k| *k != key);
        }
    };
    if let Some(range) = msg.sum.clone() {
        let start = unix_seconds();
        let Some(values) = sum_range(&run, link, &msg, range)? else {
            unmark();
            return link.call(|con| ack(con, stream, id)).map(|()| None);
        };
        let meta = result_meta(&msg, consumer, start, unix_seconds());
        shared.counters.jobs.fetch_add(1, Ordering::Relaxed);
        unmark();
        return Ok(Some(Answer {
            results: run.keys.results.clone(),
            stream: stream.to_string(),
            id: id.to_string(),
            meta,
            episodes: super::f32_bytes(&values),
        }));
    }
    let Some((params, noise)) = pool_params(shared, &run, link, &msg)? else {
        unmark();
        return link.call(|con| ack(con, stream, id)).map(|()| None);
    };
    let start = unix_seconds();
    let episodes = if shared.opts.simulate {
        msg.job
            .episode_seeds
            .iter()
            .map(|_| Episode::default())
            .collect()
    } else {
        let plays = &run.plays[usize::from(msg.phase == Phase::Final)];
        let i = match nets.iter().position(|(p, _)| p == plays) {
            Some(i) => i,
            None => {
                let w = Worker::new(&plays.env, &plays.net, plays.lockstep)?;
                nets.push((plays.clone(), w));
                nets.len() - 1
            }
        };
        nets[i]
            .1
            .run(&msg.job, &params, noise.as_deref(), msg.sigma)?
    };
    let meta = result_meta(&msg, consumer, start, unix_seconds());
    let c = shared.counters;
    c.jobs.fetch_add(1, Ordering::Relaxed);
    c.frames
        .fetch_add(episodes.iter().map(|e| e.frames).sum(), Ordering::Relaxed);
    if let Ok(mut m) = c.per_run.lock() {
        *m.entry(run.info.run_id.clone()).or_default() += 1;
    }
    unmark();
    Ok(Some(Answer {
        results: run.keys.results.clone(),
        stream: stream.to_string(),
        id: id.to_string(),
        meta,
        episodes: super::encode_episodes(&episodes),
    }))
}

/// A result's meta field.
fn result_meta(msg: &JobMsg, consumer: &str, start: f64, end: f64) -> Vec<u8> {
    serde_json::to_vec(&ResultMeta {
        session: msg.session.clone(),
        generation: msg.generation,
        phase: msg.phase,
        index: msg.index,
        worker: consumer.to_string(),
        start,
        end,
    })
    .unwrap_or_default()
}

/// An update job's range of its batch's sum (fetched once per batch; the noise table is
/// the process's, as its play jobs read it); `None` when the sum is gone (its batch is
/// over).
fn sum_range(
    run: &LiveRun,
    link: &mut Link,
    msg: &JobMsg,
    range: std::ops::Range<usize>,
) -> Result<Option<Vec<f32>>, ClusterError> {
    let key = super::master::sum_key(&msg.pool_key);
    let sum = {
        let mut held = run
            .sum
            .lock()
            .map_err(|_| ClusterError::Redis("a worker thread panicked".into()))?;
        match held.as_ref() {
            Some((k, s)) if *k == msg.pool_key => s.clone(),
            _ => {
                let got: Option<Result<NoiseSum, String>> = link.call(|con| get_json(con, &key))?;
                let sum = match got {
                    None => return Ok(None),
                    Some(Err(e)) => {
                        return Err(ClusterError::Protocol {
                            stream: key,
                            msg: format!("the update's sum: {e}"),
                        })
                    }
                    Some(Ok(s)) => Arc::new(s),
                };
                // Checked once, when fetched: every slice inside the noise table.
                let len = sum.table().len();
                let fits = sum.offsets.len() == sum.weights.len()
                    && sum
                        .offsets
                        .iter()
                        .all(|&o| o.checked_add(sum.n).is_some_and(|e| e <= len));
                if !fits {
                    return Err(ClusterError::Protocol {
                        stream: key,
                        msg: "the update's sum has slices that do not fit its noise table".into(),
                    });
                }
                *held = Some((msg.pool_key.clone(), sum.clone()));
                sum
            }
        }
    };
    if range.start > range.end || range.end > sum.n {
        return Err(ClusterError::Protocol {
            stream: key,
            msg: format!(
                "update job {} asks for parameters {range:?} of a sum over {}",
                msg.index, sum.n
            ),
        });
    }
    Ok(Some(sum.compute(&sum.table(), range)))
}

/// The pool's members and noise table for a job, fetched and built once per pool and
/// run; `None` when the pool is gone (its batch is over).
#[allow(clippy::type_complexity)]
fn pool_params(
    shared: &Shared,
    run: &LiveRun,
    link: &mut Link,
    msg: &JobMsg,
) -> Result<Option<(Vec<Arc<Vec<f32>>>, Option<Arc<NoiseTable>>)>, ClusterError> {
    let mut pool = run
        .pool
        .lock()
        .map_err(|_| ClusterError::Redis("a worker thread panicked".into()))?;
    if pool.key != msg.pool_key {
        let protocol = |msg_key: &str, e: String| ClusterError::Protocol {
            stream: msg_key.to_string(),
            msg: format!("pool {msg_key}: {e}"),
        };
        let genomes: Option<Result<Vec<Genome>, String>> =
            link.call(|con| get_json(con, &msg.pool_key))?;
        let genomes = match genomes {
            None => return Ok(None),
            Some(Err(e)) => return Err(protocol(&msg.pool_key, e)),
            Some(Ok(g)) => g,
        };
        // The dense members (an evolution strategy's mean), when the batch has any.
        let header_key = DenseHeader::key(&msg.pool_key);
        let header: Option<Result<DenseHeader, String>> =
            link.call(|con| get_json(con, &header_key))?;
        let header = match header {
            None => None,
            Some(Err(e)) => return Err(protocol(&header_key, e)),
            Some(Ok(h)) => Some(h),
        };
        let mut dense = Vec::new();
        for (j, &hash) in header.iter().flat_map(|h| h.hashes.iter()).enumerate() {
            let key = DenseHeader::member_key(&msg.pool_key, j);
            let bytes: Option<Vec<u8>> = link.call(|con| con.get(&key))?;
            let Some(bytes) = bytes else {
                return Ok(None);
            };
            let v = bytes_f32(&bytes)
                .filter(|v| crate::genome::param_hash(v) == hash)
                .ok_or_else(|| protocol(&key, format!("its bytes do not hash to {hash:016x}")))?;
            dense.push(Arc::new(v));
        }
        // Release the previous pool's vectors before building the next (the cache
        // keeps what its budget allows).
        pool.members = Vec::new();
        let mut params = shared
            .cache
            .lock()
            .map_err(|_| ClusterError::Redis("a worker thread panicked".into()))?
            .prepare(&run.info.config_hash, &run.layout, &genomes, msg.sigma)
            .map_err(crate::eval::EvalError::from)?;
        params.extend(dense);
        let noise = header
            .and_then(|h| h.noise)
            .map(|n| NoiseTable::shared(n.seed, n.len));
        *pool = PoolParams {
            key: msg.pool_key.clone(),
            members: params,
            noise,
        };
    }
    Ok(Some((pool.members.clone(), pool.noise.clone())))
}
