//! The worker's side: `deepga worker --redis URL` serves whatever run is on that Redis.
use super::{
    ensure_group, field, get_json, BatchInfo, ClusterError, ClusterOptions, JobMsg, Link,
    ResultMeta, RunInfo, BATCH_KEY, GROUP, JOBS, RESULTS, RUN_KEY, VERSION,
};
use crate::config::Config;
use crate::eval::{Episode, Worker};
use crate::genome::{Genome, ParamCache};
use crate::nn::ConvImpl;
use indicatif::{ProgressBar, ProgressStyle};
use redis::streams::{StreamId, StreamReadOptions, StreamReadReply};
use redis::{Commands, Connection, RedisError};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Options of a worker process.
#[derive(Debug, Clone)]
pub struct WorkerOptions {
    pub cluster: ClusterOptions,
    /// Threads, one job each at a time (0 = one per core).
    pub threads: usize,
    /// Name in the consumer group and in determinism errors (default `host-pid`).
    pub name: Option<String>,
    /// Post zero-frame results without playing (the bench's simulated workers).
    pub simulate: bool,
    /// Hide the status line.
    pub quiet: bool,
    /// Set to stop serving (in-process workers of the bench); `None`: serve forever.
    pub stop: Option<Arc<AtomicBool>>,
    /// Serve runs of another deepga build, if they use `net.conv_impl = "direct"`
    /// (deepga's own convolutions, whose bits are tested to be the same on every CPU and
    /// kernel set); runs on libtorch's convolutions are refused all the same.
    pub allow_other_build: bool,
}

/// What a worker process has done.
#[derive(Debug, Default)]
pub struct Counters {
    pub jobs: AtomicU64,
    pub frames: AtomicU64,
    pub stale: AtomicU64,
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "host".into())
}

/// Serves runs until stopped (or an error: another version, another config hash).
pub fn serve(opts: &WorkerOptions) -> Result<Arc<Counters>, ClusterError> {
    let name = opts
        .name
        .clone()
        .unwrap_or_else(|| format!("{}-{}", host_name(), std::process::id()));
    let who = format!("worker {name}");
    let mut link = Link::open(&opts.cluster, &who)?;
    let counters = Arc::new(Counters::default());
    let stopped = || {
        opts.stop
            .as_ref()
            .is_some_and(|s| s.load(Ordering::Relaxed))
    };
    let mut said_waiting = false;
    while !stopped() {
        let run: Option<Result<RunInfo, String>> = link.call(|con| get_json(con, RUN_KEY))?;
        let run = match run {
            None => {
                if !said_waiting && !opts.quiet {
                    eprintln!(
                        "{who}: waiting for a run on {}",
                        super::redacted(&opts.cluster.url)
                    );
                    said_waiting = true;
                }
                std::thread::sleep(Duration::from_millis(500));
                continue;
            }
            Some(Err(msg)) => {
                return Err(ClusterError::Protocol {
                    stream: RUN_KEY,
                    msg,
                })
            }
            Some(Ok(run)) => run,
        };
        let what = format!("run {}", run.run_id);
        check_version(&run.version, &what, opts.allow_other_build)?;
        let cfg = Config::from_str_with(&run.config, "the run's config", &[])?;
        if run.version != VERSION {
            if cfg.net.conv_impl != ConvImpl::Direct {
                return Err(ClusterError::Version(format!(
                    "{what} comes from deepga {}, this worker is deepga {VERSION}, and it uses libtorch's convolutions, whose bits depend on the build: run the same build on every machine (--allow-other-build serves only net.conv_impl = \"direct\")",
                    run.version
                )));
            }
            eprintln!(
                "{who}: serving {what} of another build ({}, this worker is {VERSION}) with --allow-other-build: its direct convolutions give the same bits",
                run.version
            );
        }
        if cfg.hash() != run.config_hash {
            return Err(ClusterError::ConfigHash(format!(
                "run {} announces config hash {}, but its config hashes to {} here: run every machine on the same deepga build",
                run.run_id,
                run.config_hash,
                cfg.hash()
            )));
        }
        said_waiting = false;
        if !opts.quiet {
            eprintln!(
                "{who}: serving run {} (session {})",
                run.run_id, run.session
            );
        }
        serve_run(opts, &name, &run, &cfg, &counters)?;
    }
    Ok(counters)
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

/// The parameters of the pool being played, shared by a process's threads.
struct Pool {
    key: String,
    params: Vec<Arc<Vec<f32>>>,
    cache: ParamCache,
}

/// Why a thread stopped serving the run.
enum Stop {
    /// A new session or run was published: serve it.
    Changed,
    Error(ClusterError),
}

struct Shared<'a> {
    opts: &'a WorkerOptions,
    run: &'a RunInfo,
    pool: Mutex<Pool>,
    inflight: Mutex<Vec<String>>,
    done: AtomicBool,
    stop: Mutex<Option<Stop>>,
    counters: &'a Counters,
}

impl Shared<'_> {
    fn halt(&self, why: Stop) {
        if let Ok(mut s) = self.stop.lock() {
            s.get_or_insert(why);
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
}

fn serve_run(
    opts: &WorkerOptions,
    name: &str,
    run: &RunInfo,
    cfg: &Config,
    counters: &Counters,
) -> Result<(), ClusterError> {
    let threads = if opts.threads == 0 {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    } else {
        opts.threads
    };
    let mut workers = Vec::with_capacity(threads);
    for _ in 0..threads {
        workers.push(Worker::new(&cfg.env, &cfg.net, cfg.ga.lockstep)?);
    }
    let layout = workers[0].net.layout().clone();
    let shared = Shared {
        opts,
        run,
        pool: Mutex::new(Pool {
            key: String::new(),
            params: Vec::new(),
            cache: ParamCache::new(layout),
        }),
        inflight: Mutex::new(Vec::new()),
        done: AtomicBool::new(false),
        stop: Mutex::new(None),
        counters,
    };
    let status = (!opts.quiet).then(|| {
        let b = ProgressBar::new_spinner();
        b.set_style(
            ProgressStyle::with_template("{spinner} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        b
    });
    std::thread::scope(|s| {
        for (t, w) in workers.iter_mut().enumerate() {
            let shared = &shared;
            let consumer = format!("{name}-{t}");
            s.spawn(move || {
                tch::set_num_threads(1);
                if let Err(e) = thread_loop(shared, w, &consumer) {
                    shared.halt(Stop::Error(e));
                }
            });
        }
        let shared = &shared;
        s.spawn(move || heartbeat_loop(shared, name));
        let start = Instant::now();
        while !shared.halted() {
            std::thread::sleep(Duration::from_millis(250));
            if let Some(b) = &status {
                let frames = counters.frames.load(Ordering::Relaxed);
                b.set_message(format!(
                    "worker {name} | run {} | {} jobs | {:.0} frames/s",
                    run.run_id,
                    counters.jobs.load(Ordering::Relaxed),
                    frames as f64 / start.elapsed().as_secs_f64().max(1e-9)
                ));
                b.tick();
            }
        }
    });
    if let Some(b) = status {
        b.finish_and_clear();
    }
    match shared.stop.into_inner().ok().flatten() {
        Some(Stop::Error(e)) => Err(e),
        _ => Ok(()),
    }
}

/// Keeps this process's jobs from being reclaimed while they are played: four times per
/// claim timeout, each in-flight job still owned by this worker has its idle time reset
/// (an owner-checked `XCLAIM ... JUSTID`, atomic in Lua, so a job already reclaimed by
/// the master is never taken back).
fn heartbeat_loop(shared: &Shared, name: &str) {
    const SCRIPT: &str = r#"
local n = 0
for i = 2, #ARGV, 2 do
  local p = redis.call('XPENDING', KEYS[1], ARGV[1], ARGV[i], ARGV[i], 1)
  if p[1] and p[1][2] == ARGV[i + 1] then
    redis.call('XCLAIM', KEYS[1], ARGV[1], ARGV[i + 1], 0, ARGV[i], 'JUSTID')
    n = n + 1
  end
end
return n
"#;
    let script = redis::Script::new(SCRIPT);
    let every = Duration::from_millis((shared.run.claim_timeout_ms / 4).max(50));
    let Ok(mut link) = Link::open_quiet(&shared.opts.cluster, &format!("worker {name}")) else {
        return;
    };
    let mut last = Instant::now();
    while !shared.halted() {
        std::thread::sleep(Duration::from_millis(50));
        if last.elapsed() < every {
            continue;
        }
        last = Instant::now();
        let ids: Vec<String> = shared
            .inflight
            .lock()
            .map(|v| v.clone())
            .unwrap_or_default();
        if ids.is_empty() {
            continue;
        }
        let _ = link.call(|con| {
            let mut inv = script.key(JOBS);
            inv.arg(GROUP);
            for entry in &ids {
                // "id consumer" pairs.
                let (id, consumer) = entry.split_once(' ').unwrap_or((entry, ""));
                inv.arg(id).arg(consumer);
            }
            inv.invoke::<i64>(con)
        });
    }
}

/// Reads the next entry for `consumer`: its own pending entries first (left by a thread
/// that stopped for a new session), then new ones.
fn next_entry(
    link: &mut Link,
    consumer: &str,
    own_first: &mut bool,
) -> Result<Option<StreamId>, ClusterError> {
    let id = if *own_first { "0" } else { ">" };
    let opts = StreamReadOptions::default()
        .group(GROUP, consumer)
        .block(1000)
        .count(1);
    let reply: Option<StreamReadReply> = link.run(
        |con| match con.xread_options(&[JOBS], &[id], &opts) {
            // The stream was deleted (a new session) or lost (Redis restarted).
            Err(e) if matches!(e.code(), Some("NOGROUP") | Some("UNBLOCKED")) => {
                ensure_group(con).map(|()| None)
            }
            other => other,
        },
        ensure_group,
    )?;
    let entry = reply
        .into_iter()
        .flat_map(|r| r.keys)
        .flat_map(|k| k.ids)
        .next();
    if *own_first && entry.as_ref().is_none_or(|e| e.map.is_empty()) {
        *own_first = false;
    }
    Ok(entry)
}

fn ack(con: &mut Connection, id: &str) -> Result<(), RedisError> {
    con.xack::<_, _, _, ()>(JOBS, GROUP, &[id])
}

fn thread_loop(shared: &Shared, worker: &mut Worker, consumer: &str) -> Result<(), ClusterError> {
    let run = shared.run;
    let mut link = Link::open_quiet(&shared.opts.cluster, &format!("worker {consumer}"))?;
    let mut own_first = true;
    while !shared.halted() {
        let Some(entry) = next_entry(&mut link, consumer, &mut own_first)? else {
            continue;
        };
        let id = entry.id.clone();
        let msg: JobMsg = match field(&entry, "job").map(|b| serde_json::from_slice(&b)) {
            Some(Ok(m)) => m,
            // An entry trimmed away while pending (its batch is over), or garbage.
            _ => {
                link.call(|con| ack(con, &id))?;
                continue;
            }
        };
        check_version(
            &msg.version,
            &format!("job {} of generation {}", msg.index, msg.generation),
            shared.opts.allow_other_build,
        )?;
        if msg.session != run.session {
            let now: Option<Result<RunInfo, String>> = link.call(|con| get_json(con, RUN_KEY))?;
            if now
                .and_then(Result::ok)
                .is_some_and(|r| r.session == msg.session)
            {
                shared.halt(Stop::Changed);
                return Ok(());
            }
            // A job of a dead master's session.
            shared.counters.stale.fetch_add(1, Ordering::Relaxed);
            link.call(|con| ack(con, &id))?;
            continue;
        }
        if msg.config_hash != run.config_hash {
            return Err(ClusterError::ConfigHash(format!(
                "job {} of generation {} carries config hash {}, but run {} has config hash {}: refusing it",
                msg.index, msg.generation, msg.config_hash, run.run_id, run.config_hash
            )));
        }
        let current: Option<Result<BatchInfo, String>> =
            link.call(|con| get_json(con, BATCH_KEY))?;
        let current = current.and_then(Result::ok);
        if !current.is_some_and(|b| {
            b.session == msg.session && b.generation == msg.generation && b.phase == msg.phase
        }) {
            shared.counters.stale.fetch_add(1, Ordering::Relaxed);
            link.call(|con| ack(con, &id))?;
            continue;
        }
        // Heartbeats from here on: building a late joiner's pool can take a while.
        let key = format!("{id} {consumer}");
        if let Ok(mut v) = shared.inflight.lock() {
            v.push(key.clone());
        }
        let Some(params) = pool_params(shared, &mut link, &msg)? else {
            if let Ok(mut v) = shared.inflight.lock() {
                v.retain(|k| *k != key);
            }
            link.call(|con| ack(con, &id))?;
            continue;
        };
        let episodes = if shared.opts.simulate {
            msg.job
                .episode_seeds
                .iter()
                .map(|_| Episode {
                    ret: 0.0,
                    frames: 0,
                    steps: 0,
                })
                .collect()
        } else {
            worker.run(&msg.job, &params, msg.sigma)?
        };
        if let Ok(mut v) = shared.inflight.lock() {
            v.retain(|k| *k != key);
        }
        let meta = serde_json::to_vec(&ResultMeta {
            session: msg.session.clone(),
            generation: msg.generation,
            phase: msg.phase,
            index: msg.index,
            worker: consumer.to_string(),
        })
        .unwrap_or_default();
        let eps = super::encode_episodes(&episodes);
        link.call(|con| {
            redis::pipe()
                .atomic()
                .xadd(
                    RESULTS,
                    "*",
                    &[("meta", meta.as_slice()), ("episodes", eps.as_slice())],
                )
                .ignore()
                .xack(JOBS, GROUP, &[id.as_str()])
                .ignore()
                .query::<()>(con)
        })?;
        let c = shared.counters;
        c.jobs.fetch_add(1, Ordering::Relaxed);
        c.frames
            .fetch_add(episodes.iter().map(|e| e.frames).sum(), Ordering::Relaxed);
    }
    Ok(())
}

/// The pool's parameters for a job, fetched and built once per pool; `None` when the
/// pool is gone (its batch is over).
fn pool_params(
    shared: &Shared,
    link: &mut Link,
    msg: &JobMsg,
) -> Result<Option<Vec<Arc<Vec<f32>>>>, ClusterError> {
    let mut pool = shared
        .pool
        .lock()
        .map_err(|_| ClusterError::Redis("a worker thread panicked".into()))?;
    if pool.key != msg.pool_key {
        let genomes: Option<Result<Vec<Genome>, String>> =
            link.call(|con| get_json(con, &msg.pool_key))?;
        let genomes = match genomes {
            None => return Ok(None),
            Some(Err(e)) => {
                return Err(ClusterError::Protocol {
                    stream: JOBS,
                    msg: format!("pool {}: {e}", msg.pool_key),
                })
            }
            Some(Ok(g)) => g,
        };
        pool.params = pool
            .cache
            .prepare(&genomes, msg.sigma)
            .map_err(crate::eval::EvalError::from)?;
        pool.key = msg.pool_key.clone();
    }
    Ok(Some(pool.params.clone()))
}
