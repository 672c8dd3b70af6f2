//! The master's side: an [`Evaluator`] that plays batches on the cluster's workers.
//!
//! A master holds a lease on its run id (the key `deepga:run:<id>:lease`, its session
//! id, refreshed every [`LEASE_REFRESH`] by a thread of its own and expiring [`LEASE`]
//! after the last refresh). A master that finds the lease held watches it for up to one
//! lease period: a live master refreshes it (and the newcomer stops with a one-line
//! error), a killed one does not (and the lease expires, so a resume goes ahead). When
//! the evaluator is dropped (the run finished, stopped or failed) it removes every key
//! of its run and its registry entry; a resume needs none of them (it publishes its
//! run again from the checkpoint).
use super::{
    count_threads, ensure_group, f32_bytes, field, fresh_id, BatchInfo, ClusterError,
    ClusterOptions, DenseHeader, JobMsg, Link, ResultMeta, RunInfo, RunKeys, GROUP, LEASE,
    LEASE_REFRESH, RUNS, VERSION,
};
use crate::config::Config;
use crate::eval::{
    io_shape, make_env, split_jobs, Batch, Episode, EvalError, Evaluator, Job, NoiseSum, OnJob,
    Phase,
};
use crate::genome::{Genome, ParamCache};
use crate::nn::{layout, IoShape, Layout};
use redis::streams::{
    StreamAutoClaimOptions, StreamAutoClaimReply, StreamMaxlen, StreamReadOptions, StreamReadReply,
};
use redis::{Commands, Connection, RedisError};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Pool keys expire after a day, so a crashed master leaves nothing for long.
const POOL_TTL_SECS: u64 = 86_400;

/// What the master counts over a run (reported by `deepga bench --redis` and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MasterStats {
    /// Results accepted (one per played job).
    pub accepted: u64,
    /// Identical duplicates dropped.
    pub duplicates: u64,
    /// Results of another session or batch dropped.
    pub stale: u64,
    /// Jobs reclaimed from silent workers and requeued.
    pub requeued: u64,
    /// Jobs played after splitting (equal to the batches' jobs when nothing was split).
    pub played: u64,
}

/// The thread that keeps the master's lease.
struct Lease {
    stop: Arc<AtomicBool>,
    /// The session that took the lease over, if this master lost it.
    lost: Arc<Mutex<Option<String>>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

/// Refreshes the lease if this session holds it (or takes it again if it is gone, as
/// after a Redis restart); returns 1, or the session holding it.
const LEASE_SCRIPT: &str = r#"
local v = redis.call('GET', KEYS[1])
if v == false then
  redis.call('SET', KEYS[1], ARGV[1], 'PX', ARGV[2])
  return 1
end
if v == ARGV[1] then
  redis.call('PEXPIRE', KEYS[1], ARGV[2])
  return 1
end
return v
"#;

/// Deletes the lease only if this session holds it.
const RELEASE_SCRIPT: &str = r#"
if redis.call('GET', KEYS[1]) == ARGV[1] then
  return redis.call('DEL', KEYS[1])
end
return 0
"#;

impl Lease {
    fn start(opts: &ClusterOptions, keys: &RunKeys, session: &str) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let lost = Arc::new(Mutex::new(None));
        let (s, l) = (stop.clone(), lost.clone());
        let (opts, key, session) = (opts.clone(), keys.lease.clone(), session.to_string());
        let handle = std::thread::spawn(move || {
            let script = redis::Script::new(LEASE_SCRIPT);
            let mut link = None;
            let mut last = Instant::now();
            while !s.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(50));
                if last.elapsed() < LEASE_REFRESH {
                    continue;
                }
                last = Instant::now();
                if link.is_none() {
                    link = Link::open_quiet(&opts, "master (lease)").ok();
                }
                let Some(link) = link.as_mut() else { continue };
                let r: Result<redis::Value, _> = link.call(|con| {
                    script
                        .key(&key)
                        .arg(&session)
                        .arg(LEASE.as_millis() as u64)
                        .invoke(con)
                });
                if let Ok(redis::Value::BulkString(other)) = r {
                    if let Ok(mut g) = l.lock() {
                        *g = Some(String::from_utf8_lossy(&other).into_owned());
                    }
                    return;
                }
            }
        });
        Self {
            stop,
            lost,
            handle: Some(handle),
        }
    }

    fn lost(&self) -> Option<String> {
        self.lost.lock().ok().and_then(|g| g.clone())
    }
}

impl Drop for Lease {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Takes the run's lease for `session`. A lease held by another session is watched for
/// up to one lease period: refreshed, it belongs to a live master ([`ClusterError::Live`]);
/// not refreshed, it expires and is taken.
fn acquire_lease(
    link: &mut Link,
    keys: &RunKeys,
    session: &str,
    url: &str,
) -> Result<(), ClusterError> {
    let live = || ClusterError::Live {
        run_id: keys.run_id.clone(),
        url: super::redacted(url),
    };
    let started = Instant::now();
    let mut seen: Option<(String, i64, Instant)> = None;
    loop {
        let took: Option<String> = link.call(|con| {
            redis::cmd("SET")
                .arg(&keys.lease)
                .arg(session)
                .arg("NX")
                .arg("PX")
                .arg(LEASE.as_millis() as u64)
                .query(con)
        })?;
        if took.is_some() {
            return Ok(());
        }
        let (holder, ttl): (Option<String>, i64) = link.call(|con| {
            redis::pipe()
                .get(&keys.lease)
                .cmd("PTTL")
                .arg(&keys.lease)
                .query(con)
        })?;
        let now = Instant::now();
        match (&holder, &seen) {
            (Some(h), Some((h0, ttl0, t0))) => {
                let expected = ttl0 - now.duration_since(*t0).as_millis() as i64;
                // Refreshed (or taken by a third master) since we first looked.
                if h != h0 || ttl > expected + 300 {
                    return Err(live());
                }
            }
            (Some(h), None) => {
                eprintln!(
                    "master: run {} holds a lease on Redis (session {h}): waiting up to {:.0} s to see whether its master is alive",
                    keys.run_id,
                    ttl.max(0) as f64 / 1e3
                );
                seen = Some((h.clone(), ttl, now));
            }
            _ => {}
        }
        if started.elapsed() > 2 * LEASE {
            return Err(live());
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Evaluation on the cluster's workers.
pub struct RedisEvaluator {
    link: Link,
    run: RunInfo,
    keys: RunKeys,
    layout: Layout,
    io: IoShape,
    cache: ParamCache,
    claim_timeout: Duration,
    stats: MasterStats,
    /// Pool keys of this session still in Redis (the current and the previous batch),
    /// each with the keys of its dense members ([`DenseHeader`]).
    pools: Vec<Vec<String>>,
    lease: Lease,
}

impl RedisEvaluator {
    /// Connects, takes the lease of run `run_id`, starts a new session and publishes it.
    pub fn new(cfg: &Config, run_id: &str, opts: &ClusterOptions) -> Result<Self, ClusterError> {
        let env = make_env(&cfg.env)?;
        let io = io_shape(env.as_ref());
        drop(env);
        let layout = layout(&cfg.net, io);
        let run = RunInfo {
            version: VERSION.to_string(),
            run_id: run_id.to_string(),
            session: fresh_id(),
            config: cfg.to_toml(),
            config_hash: cfg.hash(),
            claim_timeout_ms: opts.claim_timeout.as_millis() as u64,
        };
        let keys = RunKeys::new(run_id);
        let mut link = Link::open(opts, "master")?;
        acquire_lease(&mut link, &keys, &run.session, &opts.url)?;
        let lease = Lease::start(opts, &keys, &run.session);
        let (r, k) = (run.clone(), keys.clone());
        link.call(|con| publish_run(con, &k, &r))?;
        Ok(Self {
            link,
            run,
            keys,
            cache: ParamCache::new(layout.clone()),
            layout,
            io,
            claim_timeout: opts.claim_timeout,
            stats: MasterStats::default(),
            pools: Vec::new(),
            lease,
        })
    }

    pub fn stats(&self) -> MasterStats {
        self.stats
    }

    pub fn session(&self) -> &str {
        &self.run.session
    }

    pub fn keys(&self) -> &RunKeys {
        &self.keys
    }

    /// One job's message on the jobs stream (JSON).
    #[allow(clippy::too_many_arguments)]
    fn msg(
        &self,
        generation: u64,
        phase: Phase,
        pool_key: &str,
        sigma: f32,
        index: usize,
        job: Job,
        sum: Option<std::ops::Range<usize>>,
    ) -> Vec<u8> {
        serde_json::to_vec(&JobMsg {
            version: VERSION.to_string(),
            session: self.run.session.clone(),
            config_hash: self.run.config_hash.clone(),
            generation,
            phase,
            pool_key: pool_key.to_string(),
            sigma,
            index,
            job,
            sum,
        })
        .unwrap_or_default()
    }

    fn job_msgs(&self, batch: &Batch, jobs: &[Job], pool_key: &str) -> Vec<Vec<u8>> {
        jobs.iter()
            .enumerate()
            .map(|(index, job)| {
                let (g, p, sigma) = (batch.generation, batch.phase, batch.sigma);
                self.msg(g, p, pool_key, sigma, index, job.clone(), None)
            })
            .collect()
    }

    /// The messages of a sum's jobs: one per range of [`NoiseSum::jobs`], an empty
    /// play job each.
    fn sum_msgs(&self, sum: &NoiseSum, pool_key: &str) -> Vec<Vec<u8>> {
        let empty = Job {
            recipe: crate::genome::Recipe::Cached(0),
            episode_seeds: Vec::new(),
            frame_cap: 0,
            behaviour: false,
        };
        sum.jobs()
            .into_iter()
            .enumerate()
            .map(|(index, range)| {
                let g = sum.generation;
                self.msg(
                    g,
                    Phase::Update,
                    pool_key,
                    0.0,
                    index,
                    empty.clone(),
                    Some(range),
                )
            })
            .collect()
    }
}

impl Drop for RedisEvaluator {
    /// The run is over (finished, stopped or failed): its keys go, one attempt each (a
    /// Redis that is gone keeps them until the pool keys expire or the run resumes).
    fn drop(&mut self) {
        self.lease.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.lease.handle.take() {
            let _ = h.join();
        }
        let keys = self.keys.clone();
        let pools = std::mem::take(&mut self.pools);
        let session = self.run.session.clone();
        self.link.try_once(|con| {
            let mut p = redis::pipe();
            p.atomic()
                .del(&keys.jobs)
                .ignore()
                .del(&keys.results)
                .ignore()
                .del(&keys.batch)
                .ignore()
                .del(&keys.info)
                .ignore()
                .srem(RUNS, &keys.run_id)
                .ignore();
            for k in pools.iter().flatten() {
                p.del(k).ignore();
            }
            p.query::<()>(con)?;
            redis::Script::new(RELEASE_SCRIPT)
                .key(&keys.lease)
                .arg(&session)
                .invoke::<i64>(con)
                .map(|_| ())
        });
    }
}

/// A new session: the run's info key, a fresh jobs stream and group (jobs of a dead
/// master's session go with the old stream), an empty results stream; the run in the
/// registry.
fn publish_run(con: &mut Connection, keys: &RunKeys, run: &RunInfo) -> Result<(), RedisError> {
    let json = serde_json::to_vec(run).unwrap_or_default();
    redis::pipe()
        .atomic()
        .del(&keys.jobs)
        .ignore()
        .del(&keys.results)
        .ignore()
        .del(&keys.batch)
        .ignore()
        .set(&keys.info, json)
        .ignore()
        .sadd(RUNS, &keys.run_id)
        .ignore()
        .query::<()>(con)?;
    ensure_group(con, &keys.jobs)
}

/// The keys and values of a batch's dense members and their header ([`DenseHeader`]);
/// none for a batch of seed chains only.
fn dense_entries(batch: &Batch, pool_key: &str) -> Vec<(String, Vec<u8>)> {
    if batch.dense.is_empty() && batch.noise.is_none() {
        return Vec::new();
    }
    let header = DenseHeader {
        noise: batch.noise,
        hashes: batch.dense.iter().map(|d| d.hash).collect(),
    };
    let mut out = vec![(
        DenseHeader::key(pool_key),
        serde_json::to_vec(&header).unwrap_or_default(),
    )];
    out.extend(
        batch
            .dense
            .iter()
            .enumerate()
            .map(|(j, d)| (DenseHeader::member_key(pool_key, j), f32_bytes(&d.params))),
    );
    out
}

/// The key of an update batch's [`NoiseSum`] (JSON), beside its (empty) pool.
pub fn sum_key(pool_key: &str) -> String {
    format!("{pool_key}:sum")
}

/// Publishes the batch: pool, batch marker, then the given jobs (one pipeline).
fn publish_batch(
    con: &mut Connection,
    keys: &RunKeys,
    info: &BatchInfo,
    pool: &[u8],
    extra: &[(String, Vec<u8>)],
    jobs: &[&[u8]],
) -> Result<(), RedisError> {
    let mut p = redis::pipe();
    // The dense members before the pool: a worker that sees the pool finds them.
    for (k, v) in extra {
        p.set_ex(k, v.as_slice(), POOL_TTL_SECS).ignore();
    }
    p.set_ex(&info.pool_key, pool, POOL_TTL_SECS)
        .ignore()
        .set(&keys.batch, serde_json::to_vec(info).unwrap_or_default())
        .ignore();
    for j in jobs {
        p.xadd(&keys.jobs, "*", &[("job", *j)]).ignore();
    }
    p.query::<()>(con)
}

impl Evaluator for RedisEvaluator {
    fn evaluate(&mut self, batch: &Batch, on_job: OnJob) -> Result<Vec<Vec<Episode>>, EvalError> {
        Ok(self.play(batch, on_job)?)
    }

    fn params(&mut self, genome: &Genome, sigma: f32) -> Result<Arc<Vec<f32>>, EvalError> {
        Ok(self.cache.get_or_build(genome, sigma)?)
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn io(&self) -> IoShape {
        self.io
    }

    fn describe(&self) -> String {
        format!(
            "workers on Redis {} (run {}, session {})",
            super::redacted(&self.link.opts.url),
            self.run.run_id,
            self.run.session
        )
    }

    fn plays_final(&self) -> bool {
        true
    }

    /// The sum's jobs on the workers (each reads its ranges of the slices from its own
    /// noise table): the master reads no noise and gathers `4 n` bytes.
    fn noise_sum(&mut self, sum: &NoiseSum, on_job: OnJob) -> Result<Vec<f32>, EvalError> {
        Ok(self.sum_on_workers(sum, on_job)?)
    }
}

impl RedisEvaluator {
    fn check_lease(&self) -> Result<(), ClusterError> {
        match self.lease.lost() {
            Some(other) => Err(ClusterError::LeaseLost {
                run_id: self.run.run_id.clone(),
                url: super::redacted(&self.link.opts.url),
                other,
            }),
            None => Ok(()),
        }
    }

    fn play(&mut self, batch: &Batch, on_job: OnJob) -> Result<Vec<Vec<Episode>>, ClusterError> {
        self.check_lease()?;
        let info = BatchInfo {
            session: self.run.session.clone(),
            generation: batch.generation,
            phase: batch.phase,
            pool_key: self
                .keys
                .pool(&self.run.session, batch.generation, batch.phase),
        };
        // Split to the pool's width: the live worker threads (of every run) at the
        // time the batch goes out. The final evaluation is one episode per job already.
        let width = match batch.phase {
            Phase::Final => 0,
            _ => self.link.call(count_threads)?,
        };
        let plan = split_jobs(&batch.jobs, width);
        let played: Vec<Job> = plan
            .iter()
            .map(|(i, r)| {
                let j = &batch.jobs[*i];
                Job {
                    recipe: j.recipe,
                    episode_seeds: j.episode_seeds[r.clone()].to_vec(),
                    frame_cap: j.frame_cap,
                    behaviour: j.behaviour,
                }
            })
            .collect();
        let msgs = self.job_msgs(batch, &played, &info.pool_key);
        let extra = dense_entries(batch, &info.pool_key);
        let pool = serde_json::to_vec(&batch.pool).unwrap_or_default();
        let results_key = self.keys.results.clone();
        let mut sub: Vec<Vec<Episode>> = vec![Vec::new(); msgs.len()];
        // The cache is lent to `prepare` while `run_batch` holds `self`.
        let mut cache = std::mem::replace(&mut self.cache, ParamCache::new(self.layout.clone()));
        let r = {
            let cache = &mut cache;
            let (pool_genomes, sigma) = (&batch.pool, batch.sigma);
            // While the workers play, follow the pool here too (one mutation per member),
            // for the elite's parameters.
            let mut prepare = || {
                cache
                    .prepare(pool_genomes, sigma)
                    .map(|_| ())
                    .map_err(|e| ClusterError::from(EvalError::from(e)))
            };
            let mut accept = |index: usize, payload: &[u8], time: &crate::eval::JobTime| {
                let episodes: Vec<Episode> =
                    serde_json::from_slice(payload).map_err(|e| ClusterError::Protocol {
                        stream: results_key.clone(),
                        msg: format!("episodes of job {index}: {e}"),
                    })?;
                let want = played[index].episode_seeds.len();
                if episodes.len() != want {
                    return Err(ClusterError::Protocol {
                        stream: results_key.clone(),
                        msg: format!(
                            "job {index} returned {} episodes for {want} seeds",
                            episodes.len(),
                        ),
                    });
                }
                // Placed in the batch's job it was split from (the journal's key).
                let (of_job, ref part) = plan[index];
                let time = crate::eval::JobTime {
                    of_job,
                    first_episode: part.start,
                    ..time.clone()
                };
                on_job(&time, &episodes);
                sub[index] = episodes;
                Ok(())
            };
            self.run_batch(&info, &pool, &extra, &msgs, &mut prepare, &mut accept)
        };
        self.cache = cache;
        r?;
        // Each job's episodes back in episode order.
        let mut out: Vec<Vec<Episode>> = vec![Vec::new(); batch.jobs.len()];
        for ((i, _), eps) in plan.iter().zip(sub) {
            out[*i].extend(eps);
        }
        Ok(out)
    }

    /// [`Evaluator::noise_sum`] on the workers: the sum at `<pool key>:sum` (JSON), one
    /// job per range; each result is the range's f32s (little-endian bytes, compared
    /// byte for byte with any duplicate like episodes).
    fn sum_on_workers(&mut self, sum: &NoiseSum, on_job: OnJob) -> Result<Vec<f32>, ClusterError> {
        self.check_lease()?;
        let info = BatchInfo {
            session: self.run.session.clone(),
            generation: sum.generation,
            phase: Phase::Update,
            pool_key: self
                .keys
                .pool(&self.run.session, sum.generation, Phase::Update),
        };
        let msgs = self.sum_msgs(sum, &info.pool_key);
        let extra = vec![(
            sum_key(&info.pool_key),
            serde_json::to_vec(sum).unwrap_or_default(),
        )];
        let ranges = sum.jobs();
        let results_key = self.keys.results.clone();
        let mut out = vec![0f32; sum.n];
        let mut accept = |index: usize, payload: &[u8], time: &crate::eval::JobTime| {
            let r = ranges[index].clone();
            match super::bytes_f32(payload) {
                Some(v) if v.len() == r.len() => {
                    out[r].copy_from_slice(&v);
                    on_job(time, &[]);
                    Ok(())
                }
                _ => Err(ClusterError::Protocol {
                    stream: results_key.clone(),
                    msg: format!(
                        "update job {index} returned {} bytes for {} parameters",
                        payload.len(),
                        r.len()
                    ),
                }),
            }
        };
        self.run_batch(&info, b"[]", &extra, &msgs, &mut || Ok(()), &mut accept)?;
        Ok(out)
    }

    /// Plays one batch of job messages on the workers: publishes `pool` (bytes) at the
    /// batch's pool key, the `extra` keys and the jobs; runs `prepare` while the workers
    /// start; then reads the results until every job has one, handing each accepted
    /// payload to `accept` (duplicates must be byte-identical, results of another
    /// batch are dropped, jobs of silent workers requeued, a Redis that lost its data
    /// given the batch again).
    #[allow(clippy::type_complexity)]
    fn run_batch(
        &mut self,
        info: &BatchInfo,
        pool: &[u8],
        extra: &[(String, Vec<u8>)],
        msgs: &[Vec<u8>],
        prepare: &mut dyn FnMut() -> Result<(), ClusterError>,
        accept: &mut dyn FnMut(usize, &[u8], &crate::eval::JobTime) -> Result<(), ClusterError>,
    ) -> Result<(), ClusterError> {
        let n = msgs.len();
        {
            let all: Vec<&[u8]> = msgs.iter().map(|m| m.as_slice()).collect();
            let (run, info, keys) = (self.run.clone(), info.clone(), self.keys.clone());
            self.link.call(|con| {
                // A Redis restarted without persistence since the last batch has lost
                // the run: publish it again first.
                if !con.exists::<_, bool>(&keys.info)? {
                    publish_run(con, &keys, &run)?;
                }
                con.xtrim::<_, ()>(&keys.results, StreamMaxlen::Equals(0))?;
                publish_batch(con, &keys, &info, pool, extra, &all)
            })?;
        }
        if !self.pools.iter().any(|g| g[0] == info.pool_key) {
            let mut keys = vec![info.pool_key.clone()];
            keys.extend(extra.iter().map(|(k, _)| k.clone()));
            self.pools.push(keys);
        }
        prepare()?;

        let results_key = self.keys.results.clone();
        let mut results: Vec<Option<(Vec<u8>, String)>> = vec![None; n];
        let mut missing = n;
        let mut last_id = "0-0".to_string();
        let mut last_claim = Instant::now();
        let mut reconnects = self.link.reconnects();
        while missing > 0 {
            self.check_lease()?;
            let read = StreamReadOptions::default().block(500).count(1000);
            let reply: Option<StreamReadReply> = self.link.call(|con| {
                con.xread_options(&[results_key.as_str()], &[last_id.as_str()], &read)
            })?;
            // After any reconnection (here, in a reclaim or the lease's check): if Redis
            // lost its data, publish everything still missing again (results already
            // accepted are kept).
            let mut lost = false;
            if self.link.reconnects() != reconnects {
                reconnects = self.link.reconnects();
                let (run, info2, keys) = (self.run.clone(), info.clone(), self.keys.clone());
                lost = self.link.call(|con| {
                    if con.exists::<_, bool>(&keys.info)? {
                        return Ok(false);
                    }
                    publish_run(con, &keys, &run)?;
                    let again: Vec<&[u8]> = results
                        .iter()
                        .zip(msgs)
                        .filter(|(r, _)| r.is_none())
                        .map(|(_, m)| m.as_slice())
                        .collect();
                    publish_batch(con, &keys, &info2, pool, extra, &again)?;
                    Ok(true)
                })?;
            }
            if lost {
                eprintln!(
                    "master: Redis lost its data; published generation {} ({}) of run {} again: {missing} jobs",
                    info.generation,
                    info.phase.label(),
                    self.run.run_id
                );
                last_id = "0-0".into();
            }
            for entry in reply.into_iter().flat_map(|r| r.keys).flat_map(|k| k.ids) {
                last_id = entry.id.clone();
                let meta: Option<ResultMeta> =
                    field(&entry, "meta").and_then(|b| serde_json::from_slice(&b).ok());
                let (Some(meta), Some(eps)) = (meta, field(&entry, "episodes")) else {
                    return Err(ClusterError::Protocol {
                        stream: results_key.clone(),
                        msg: format!("entry {} lacks its meta or episodes", entry.id),
                    });
                };
                if meta.session != self.run.session
                    || meta.generation != info.generation
                    || meta.phase != info.phase
                    || meta.index >= n
                {
                    self.stats.stale += 1;
                    continue;
                }
                match &results[meta.index] {
                    Some((first, _)) if *first == eps => self.stats.duplicates += 1,
                    Some((_, who)) => {
                        return Err(ClusterError::Determinism {
                            generation: info.generation,
                            phase: info.phase.label(),
                            job: meta.index,
                            first: who.clone(),
                            second: meta.worker,
                        })
                    }
                    None => {
                        // The worker's own clock; a worker that sent none, the receipt.
                        let now = crate::eval::unix_seconds();
                        let (start, end) = if meta.end > 0.0 {
                            (meta.start, meta.end)
                        } else {
                            (now, now)
                        };
                        let time = crate::eval::JobTime {
                            job: meta.index,
                            worker: meta.worker.clone(),
                            start,
                            end,
                            of_job: meta.index,
                            first_episode: 0,
                        };
                        accept(meta.index, &eps, &time)?;
                        results[meta.index] = Some((eps, meta.worker));
                        missing -= 1;
                        self.stats.accepted += 1;
                    }
                }
            }
            if missing > 0 && last_claim.elapsed() >= self.claim_timeout / 4 {
                last_claim = Instant::now();
                self.reclaim(info, &results, msgs)?;
            }
        }
        self.stats.played += n as u64;
        // Done: what is still pending are duplicates of finished jobs.
        let jobs_key = self.keys.jobs.clone();
        self.link.call(|con| {
            con.xtrim::<_, ()>(&jobs_key, StreamMaxlen::Equals(0))?;
            let pending: redis::streams::StreamPendingCountReply =
                match con.xpending_count(&jobs_key, GROUP, "-", "+", 10_000) {
                    Err(e) if e.code() == Some("NOGROUP") => return Ok(()),
                    r => r?,
                };
            let ids: Vec<&str> = pending.ids.iter().map(|p| p.id.as_str()).collect();
            if !ids.is_empty() {
                con.xack::<_, _, _, ()>(&jobs_key, GROUP, &ids)?;
            }
            Ok(())
        })?;
        while self.pools.len() > 2 {
            let old = self.pools.remove(0);
            self.link.call(|con| con.del::<_, ()>(&old))?;
        }
        Ok(())
    }

    /// Requeues the jobs of this batch that a worker has held past the claim timeout
    /// without a heartbeat (it died); acknowledges claimed entries of other batches.
    fn reclaim(
        &mut self,
        info: &BatchInfo,
        results: &[Option<(Vec<u8>, String)>],
        msgs: &[Vec<u8>],
    ) -> Result<(), ClusterError> {
        let idle = self.claim_timeout.as_millis() as usize;
        let jobs_key = self.keys.jobs.clone();
        let mut start = "0-0".to_string();
        loop {
            let s = start.clone();
            let reply: Option<StreamAutoClaimReply> = self.link.call(|con| {
                match con.xautoclaim_options(
                    &jobs_key,
                    GROUP,
                    "master",
                    idle,
                    s.as_str(),
                    StreamAutoClaimOptions::default().count(1000),
                ) {
                    // Redis lost its data: the batch loop publishes it again.
                    Err(e) if e.code() == Some("NOGROUP") => Ok(None),
                    r => r.map(Some),
                }
            })?;
            let Some(reply) = reply else { return Ok(()) };
            for entry in &reply.claimed {
                let msg: Option<JobMsg> =
                    field(entry, "job").and_then(|b| serde_json::from_slice(&b).ok());
                let requeue = msg.as_ref().is_some_and(|m| {
                    m.session == info.session
                        && m.generation == info.generation
                        && m.phase == info.phase
                        && m.index < results.len()
                        && results[m.index].is_none()
                });
                let id = entry.id.clone();
                if requeue {
                    let m = msg.expect("checked above");
                    let payload = msgs[m.index].clone();
                    self.link.call(|con| {
                        redis::pipe()
                            .atomic()
                            .xadd(&jobs_key, "*", &[("job", payload.as_slice())])
                            .ignore()
                            .xack(&jobs_key, GROUP, &[id.as_str()])
                            .ignore()
                            .query::<()>(con)
                    })?;
                    self.stats.requeued += 1;
                    eprintln!(
                        "master: requeued job {} of generation {} ({}): its worker was silent for {:.0} s",
                        m.index,
                        m.generation,
                        m.phase.label(),
                        self.claim_timeout.as_secs_f64()
                    );
                } else {
                    self.link
                        .call(|con| con.xack::<_, _, _, ()>(&jobs_key, GROUP, &[id.as_str()]))?;
                }
            }
            if reply.next_stream_id == "0-0" {
                return Ok(());
            }
            start = reply.next_stream_id;
        }
    }
}

/// Pending entries of every run's jobs stream on this Redis (tests and the bench check
/// that none are left).
pub fn pending_jobs(con: &mut Connection) -> Result<usize, RedisError> {
    let mut total = 0;
    for key in run_jobs_streams(con)? {
        match con.xpending::<_, _, redis::streams::StreamPendingReply>(&key, GROUP) {
            Ok(reply) => total += reply.count(),
            Err(e) if e.code() == Some("NOGROUP") => {}
            Err(e) => return Err(e),
        }
    }
    Ok(total)
}

/// The jobs streams of every run in the registry.
pub fn run_jobs_streams(con: &mut Connection) -> Result<Vec<String>, RedisError> {
    let ids: Vec<String> = con.smembers(RUNS)?;
    Ok(ids.iter().map(|id| RunKeys::new(id).jobs).collect())
}
