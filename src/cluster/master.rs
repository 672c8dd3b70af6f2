//! The master's side: an [`Evaluator`] that plays batches on the cluster's workers.
use super::{
    ensure_group, field, fresh_id, BatchInfo, ClusterError, ClusterOptions, JobMsg, Link,
    ResultMeta, RunInfo, BATCH_KEY, GROUP, JOBS, RESULTS, RUN_KEY, VERSION,
};
use crate::config::Config;
use crate::eval::{io_shape, make_env, Batch, Episode, EvalError, Evaluator, OnJob};
use crate::genome::{Genome, ParamCache};
use crate::nn::{layout, IoShape, Layout};
use redis::streams::{
    StreamAutoClaimOptions, StreamAutoClaimReply, StreamMaxlen, StreamReadOptions, StreamReadReply,
};
use redis::{Commands, Connection, RedisError};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Pool keys expire after a day, so a crashed master leaves nothing for long.
const POOL_TTL_SECS: u64 = 86_400;

/// What the master counts over a run (reported by `deepga bench --redis` and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MasterStats {
    /// Results accepted (one per job).
    pub accepted: u64,
    /// Identical duplicates dropped.
    pub duplicates: u64,
    /// Results of another session or batch dropped.
    pub stale: u64,
    /// Jobs reclaimed from silent workers and requeued.
    pub requeued: u64,
}

/// Evaluation on the cluster's workers.
pub struct RedisEvaluator {
    link: Link,
    run: RunInfo,
    layout: Layout,
    io: IoShape,
    cache: ParamCache,
    claim_timeout: Duration,
    stats: MasterStats,
    previous_pool: Option<String>,
}

impl RedisEvaluator {
    /// Connects, starts a new session of run `run_id` and publishes it.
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
        let mut link = Link::open(opts, "master")?;
        let r = run.clone();
        link.call(|con| publish_run(con, &r))?;
        Ok(Self {
            link,
            run,
            cache: ParamCache::new(layout.clone()),
            layout,
            io,
            claim_timeout: opts.claim_timeout,
            stats: MasterStats::default(),
            previous_pool: None,
        })
    }

    pub fn stats(&self) -> MasterStats {
        self.stats
    }

    pub fn session(&self) -> &str {
        &self.run.session
    }

    fn job_msgs(&self, batch: &Batch, pool_key: &str) -> Vec<Vec<u8>> {
        batch
            .jobs
            .iter()
            .enumerate()
            .map(|(index, job)| {
                serde_json::to_vec(&JobMsg {
                    version: VERSION.to_string(),
                    session: self.run.session.clone(),
                    config_hash: self.run.config_hash.clone(),
                    generation: batch.generation,
                    phase: batch.phase,
                    pool_key: pool_key.to_string(),
                    sigma: batch.sigma,
                    index,
                    job: job.clone(),
                })
                .unwrap_or_default()
            })
            .collect()
    }
}

/// A new session: the run key, a fresh jobs stream and group (jobs of a dead master's
/// session go with the old stream), an empty results stream.
fn publish_run(con: &mut Connection, run: &RunInfo) -> Result<(), RedisError> {
    let json = serde_json::to_vec(run).unwrap_or_default();
    redis::pipe()
        .atomic()
        .del(JOBS)
        .ignore()
        .del(RESULTS)
        .ignore()
        .del(BATCH_KEY)
        .ignore()
        .set(RUN_KEY, json)
        .ignore()
        .query::<()>(con)?;
    ensure_group(con)
}

/// Publishes the batch: pool, batch marker, then the given jobs (one pipeline).
fn publish_batch(
    con: &mut Connection,
    info: &BatchInfo,
    pool: &[Genome],
    jobs: &[&[u8]],
) -> Result<(), RedisError> {
    let mut p = redis::pipe();
    p.set_ex(
        &info.pool_key,
        serde_json::to_vec(pool).unwrap_or_default(),
        POOL_TTL_SECS,
    )
    .ignore()
    .set(BATCH_KEY, serde_json::to_vec(info).unwrap_or_default())
    .ignore();
    for j in jobs {
        p.xadd(JOBS, "*", &[("job", *j)]).ignore();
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
            "workers on Redis {} (session {})",
            super::redacted(&self.link.opts.url),
            self.run.session
        )
    }
}

impl RedisEvaluator {
    fn play(&mut self, batch: &Batch, on_job: OnJob) -> Result<Vec<Vec<Episode>>, ClusterError> {
        let info = BatchInfo {
            session: self.run.session.clone(),
            generation: batch.generation,
            phase: batch.phase,
            pool_key: format!(
                "deepga:pool:{}:{}:{}",
                self.run.session,
                batch.generation,
                batch.phase.label()
            ),
        };
        let msgs = self.job_msgs(batch, &info.pool_key);
        let n = msgs.len();
        {
            let all: Vec<&[u8]> = msgs.iter().map(|m| m.as_slice()).collect();
            let (run, info) = (self.run.clone(), info.clone());
            self.link.run(
                |con| {
                    con.xtrim::<_, ()>(RESULTS, StreamMaxlen::Equals(0))?;
                    publish_batch(con, &info, &batch.pool, &all)
                },
                |con| publish_run(con, &run),
            )?;
        }
        // While the workers play, follow the pool here too (one mutation per member),
        // for the elite's parameters.
        self.cache
            .prepare(&batch.pool, batch.sigma)
            .map_err(EvalError::from)?;

        let mut results: Vec<Option<(Vec<u8>, String)>> = vec![None; n];
        let mut out: Vec<Vec<Episode>> = vec![Vec::new(); n];
        let mut missing = n;
        let mut last_id = "0-0".to_string();
        let mut last_claim = Instant::now();
        while missing > 0 {
            let read = StreamReadOptions::default().block(500).count(1000);
            let (run, info2) = (self.run.clone(), info.clone());
            let mut lost = false;
            let reply: Option<StreamReadReply> = self.link.run(
                |con| con.xread_options(&[RESULTS], &[last_id.as_str()], &read),
                |con| {
                    // After a reconnection: if Redis lost its data, publish everything
                    // still missing again (results already accepted are kept).
                    let exists: bool = con.exists(RUN_KEY)?;
                    if !exists {
                        lost = true;
                        publish_run(con, &run)?;
                        let again: Vec<&[u8]> = results
                            .iter()
                            .zip(&msgs)
                            .filter(|(r, _)| r.is_none())
                            .map(|(_, m)| m.as_slice())
                            .collect();
                        publish_batch(con, &info2, &batch.pool, &again)?;
                    }
                    Ok(())
                },
            )?;
            if lost {
                eprintln!(
                    "master: Redis lost its data; published generation {} ({}) again: {missing} jobs",
                    batch.generation,
                    batch.phase.label()
                );
                last_id = "0-0".into();
            }
            for entry in reply.into_iter().flat_map(|r| r.keys).flat_map(|k| k.ids) {
                last_id = entry.id.clone();
                let meta: Option<ResultMeta> =
                    field(&entry, "meta").and_then(|b| serde_json::from_slice(&b).ok());
                let (Some(meta), Some(eps)) = (meta, field(&entry, "episodes")) else {
                    return Err(ClusterError::Protocol {
                        stream: RESULTS,
                        msg: format!("entry {} lacks its meta or episodes", entry.id),
                    });
                };
                if meta.session != self.run.session
                    || meta.generation != batch.generation
                    || meta.phase != batch.phase
                    || meta.index >= n
                {
                    self.stats.stale += 1;
                    continue;
                }
                match &results[meta.index] {
                    Some((first, _)) if *first == eps => self.stats.duplicates += 1,
                    Some((_, who)) => {
                        return Err(ClusterError::Determinism {
                            generation: batch.generation,
                            phase: batch.phase.label(),
                            job: meta.index,
                            first: who.clone(),
                            second: meta.worker,
                        })
                    }
                    None => {
                        let episodes: Vec<Episode> =
                            serde_json::from_slice(&eps).map_err(|e| ClusterError::Protocol {
                                stream: RESULTS,
                                msg: format!("episodes of job {}: {e}", meta.index),
                            })?;
                        if episodes.len() != batch.jobs[meta.index].episode_seeds.len() {
                            return Err(ClusterError::Protocol {
                                stream: RESULTS,
                                msg: format!(
                                    "job {} returned {} episodes for {} seeds",
                                    meta.index,
                                    episodes.len(),
                                    batch.jobs[meta.index].episode_seeds.len()
                                ),
                            });
                        }
                        // Until workers report their own start and end times,
                        // the master's receipt time.
                        let now = crate::eval::unix_seconds();
                        let time = crate::eval::JobTime {
                            job: meta.index,
                            worker: meta.worker.clone(),
                            start: now,
                            end: now,
                        };
                        on_job(&time, &episodes);
                        out[meta.index] = episodes;
                        results[meta.index] = Some((eps, meta.worker));
                        missing -= 1;
                        self.stats.accepted += 1;
                    }
                }
            }
            if missing > 0 && last_claim.elapsed() >= self.claim_timeout / 4 {
                last_claim = Instant::now();
                self.reclaim(&info, &results, &msgs)?;
            }
        }
        // Done: what is still pending are duplicates of finished jobs.
        self.link.call(|con| {
            con.xtrim::<_, ()>(JOBS, StreamMaxlen::Equals(0))?;
            let pending: redis::streams::StreamPendingCountReply =
                con.xpending_count(JOBS, GROUP, "-", "+", 10_000)?;
            let ids: Vec<&str> = pending.ids.iter().map(|p| p.id.as_str()).collect();
            if !ids.is_empty() {
                con.xack::<_, _, _, ()>(JOBS, GROUP, &ids)?;
            }
            Ok(())
        })?;
        if let Some(old) = self.previous_pool.replace(info.pool_key.clone()) {
            self.link.call(|con| con.del::<_, ()>(&old))?;
        }
        Ok(out)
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
        let mut start = "0-0".to_string();
        loop {
            let s = start.clone();
            let reply: StreamAutoClaimReply = self.link.call(|con| {
                con.xautoclaim_options(
                    JOBS,
                    GROUP,
                    "master",
                    idle,
                    s.as_str(),
                    StreamAutoClaimOptions::default().count(1000),
                )
            })?;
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
                            .xadd(JOBS, "*", &[("job", payload.as_slice())])
                            .ignore()
                            .xack(JOBS, GROUP, &[id.as_str()])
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
                        .call(|con| con.xack::<_, _, _, ()>(JOBS, GROUP, &[id.as_str()]))?;
                }
            }
            if reply.next_stream_id == "0-0" {
                return Ok(());
            }
            start = reply.next_stream_id;
        }
    }
}

/// Pending entries of the jobs stream (tests and the bench check that none are left).
pub fn pending_jobs(con: &mut Connection) -> Result<usize, RedisError> {
    let reply: redis::streams::StreamPendingReply = con.xpending(JOBS, GROUP)?;
    Ok(reply.count())
}
