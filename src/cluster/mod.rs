//! The deep GA's evaluation across machines, over Redis Streams (`docs/cluster.md`).
//!
//! Any number of runs share one Redis and one pool of workers. Each master
//! ([`master::RedisEvaluator`], an [`Evaluator`](crate::eval::Evaluator)) holds a lease
//! on its run id, registers the run in [`RUNS`] and keeps every key of its run under
//! `deepga:run:<run id>:` ([`RunKeys`]); it publishes each batch: its pool of genomes
//! under a key, then one stream entry per job on the run's jobs stream, read by the
//! workers ([`worker::serve`]) through the consumer group [`GROUP`]. A worker serves
//! every live run, taking the next job from the runs in turn; it rebuilds the pool's
//! parameters from their seed chains (keeping a cache per run under one memory budget,
//! so a new parent costs one mutation), plays the job and adds its episodes to the
//! run's results stream while acknowledging the job, in one transaction.
//!
//! Every job is assigned explicitly and its result is keyed by (session, generation,
//! phase, job): a result from another batch is dropped, a duplicate must be
//! byte-identical to the first (or the master stops with a determinism error naming
//! both workers), and frames count only from accepted results. So a distributed run
//! equals a local one bit for bit. Faults:
//! - a worker killed mid-job leaves its job pending; the master reclaims jobs idle past
//!   the claim timeout (`XAUTOCLAIM`) and requeues them, and live workers heartbeat their
//!   jobs so that they are not reclaimed;
//! - a master killed: `deepga resume DIR --redis URL` starts a new *session*; workers
//!   keep waiting, and jobs or results of the dead master's session are discarded;
//! - Redis restarted or unreachable: both sides retry with backoff and say so on stderr;
//!   a master whose Redis lost its data publishes the batch again.
use crate::eval::{Episode, Job, Phase};
use redis::{Client, Connection, IntoConnectionInfo, RedisError};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Duration;

pub mod master;
pub mod worker;

/// This build's version and build id (`provenance::BUILD_ID`: a hash of the sources,
/// `Cargo.lock` and compiler): masters and workers of different builds refuse each other
/// (a worker's `--allow-other-build` relaxes that for direct convolutions).
pub const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "+", env!("DEEPGA_BUILD_ID"));
/// The registry of runs: a set of run ids, each with its keys under
/// `deepga:run:<run id>:` ([`RunKeys`]). A run is live while its lease exists.
pub const RUNS: &str = "deepga:runs";
/// Live worker processes: `deepga:worker:<name>` holds the process's thread count and
/// expires [`WORKER_TTL`] after its last heartbeat ([`live_threads`]).
pub const WORKER_PREFIX: &str = "deepga:worker:";
/// A worker's registration outlives its last heartbeat by this much.
pub const WORKER_TTL: Duration = Duration::from_secs(10);
/// A master's lease on its run id expires this long after its last refresh (it
/// refreshes it every [`LEASE_REFRESH`]): a killed master's run can be resumed after
/// at most this long, and a second master of a live run is refused.
pub const LEASE: Duration = Duration::from_secs(6);
/// How often a master refreshes its lease.
pub const LEASE_REFRESH: Duration = Duration::from_millis(1000);
/// The workers' consumer group on every run's jobs stream.
pub const GROUP: &str = "workers";

/// The keys of one run, all under `deepga:run:<run id>:` (no run ever touches another's).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunKeys {
    pub run_id: String,
    /// The run: [`RunInfo`] as JSON.
    pub info: String,
    /// The batch being played: [`BatchInfo`] as JSON.
    pub batch: String,
    /// The jobs stream (field `job`: [`JobMsg`] as JSON), group [`GROUP`].
    pub jobs: String,
    /// The results stream (fields `meta`: [`ResultMeta`], `episodes`: JSON).
    pub results: String,
    /// The master's lease: its session id, expiring [`LEASE`] after its last refresh.
    pub lease: String,
}

impl RunKeys {
    pub fn new(run_id: &str) -> Self {
        let base = format!("deepga:run:{run_id}:");
        Self {
            run_id: run_id.to_string(),
            info: format!("{base}info"),
            batch: format!("{base}batch"),
            jobs: format!("{base}jobs"),
            results: format!("{base}results"),
            lease: format!("{base}lease"),
        }
    }

    /// The key of a batch's pool of genomes.
    pub fn pool(&self, session: &str, generation: u64, phase: Phase) -> String {
        format!(
            "deepga:run:{}:pool:{session}:{generation}:{}",
            self.run_id,
            phase.label()
        )
    }
}

/// The live worker threads on the Redis at `url` (the sum of the thread counts live
/// `deepga worker` processes registered; a process that stopped heartbeating more than
/// [`WORKER_TTL`] ago is not counted). The password comes from the environment.
pub fn live_threads(url: &str) -> Result<usize, ClusterError> {
    let opts = ClusterOptions::from_env(url)?;
    let mut link = Link::open_quiet(&opts, "deepga")?;
    link.call(count_threads)
}

/// [`live_threads`] on a connection.
pub fn count_threads(con: &mut Connection) -> Result<usize, RedisError> {
    let pattern = format!("{WORKER_PREFIX}*");
    let mut keys: Vec<String> = Vec::new();
    let mut cursor: u64 = 0;
    loop {
        let (next, batch): (u64, Vec<String>) = redis::cmd("SCAN")
            .arg(cursor)
            .arg("MATCH")
            .arg(&pattern)
            .arg("COUNT")
            .arg(1000)
            .query(con)?;
        keys.extend(batch);
        if next == 0 {
            break;
        }
        cursor = next;
    }
    if keys.is_empty() {
        return Ok(0);
    }
    let values: Vec<Option<String>> = redis::cmd("MGET").arg(&keys).query(con)?;
    Ok(values
        .into_iter()
        .flatten()
        .filter_map(|v| v.trim().parse::<usize>().ok())
        .sum())
}
/// Environment variable holding the Redis password.
pub const PASSWORD_ENV: &str = "DEEPGA_REDIS_PASSWORD";
/// Environment variable naming a file holding the Redis password.
pub const PASSWORD_FILE_ENV: &str = "DEEPGA_REDIS_PASSWORD_FILE";
/// Environment variable naming a PEM file of the CA that signed a `rediss://` server.
pub const CA_FILE_ENV: &str = "DEEPGA_REDIS_CA_FILE";

/// Errors of the cluster; each displays as one line naming the problem and the fix.
#[derive(Debug, thiserror::Error)]
pub enum ClusterError {
    #[error("cannot connect to Redis at {url}: {msg} (start one with `scripts/redis-local.sh start`, or check the URL)")]
    Unreachable { url: String, msg: String },
    #[error("Redis at {url} refused the credentials: {msg} (set {PASSWORD_ENV} or {PASSWORD_FILE_ENV} to the password of the URL's user)")]
    Auth { url: String, msg: String },
    #[error("invalid Redis URL {url}: {msg} (write redis://[user@]host:port or rediss://[user@]host:port)")]
    Url { url: String, msg: String },
    #[error("cannot read the Redis password: {0}")]
    Password(String),
    #[error("{0}")]
    Version(String),
    #[error("run {run_id} is already live on Redis at {url} (its master holds and refreshes the run's lease): stop that master first, or give this run another folder name")]
    Live { run_id: String, url: String },
    #[error("master of run {run_id} lost its lease on Redis at {url} to session {other}: another master took the run over; stop one of them")]
    LeaseLost {
        run_id: String,
        url: String,
        other: String,
    },
    #[error("{0}")]
    ConfigHash(String),
    #[error("determinism error: job {job} of generation {generation} ({phase}) gave different results on workers {first} and {second}: run every machine on the same deepga build and CPU type")]
    Determinism {
        generation: u64,
        phase: &'static str,
        job: usize,
        first: String,
        second: String,
    },
    #[error("malformed message on {stream}: {msg}")]
    Protocol { stream: String, msg: String },
    #[error("Redis: {0}")]
    Redis(String),
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
}

impl From<ClusterError> for crate::eval::EvalError {
    fn from(e: ClusterError) -> Self {
        crate::eval::EvalError::Remote(e.to_string())
    }
}

/// How to reach the cluster's Redis.
#[derive(Clone)]
pub struct ClusterOptions {
    /// `redis://[user@]host:port` or `rediss://` (TLS); no password in it.
    pub url: String,
    /// From [`PASSWORD_ENV`] or [`PASSWORD_FILE_ENV`]; never printed.
    pub password: Option<String>,
    /// CA certificate (PEM) for `rediss://` servers signed by a private CA.
    pub ca_file: Option<PathBuf>,
    /// A job idle this long in a worker's hands is reclaimed and requeued.
    pub claim_timeout: Duration,
}

impl std::fmt::Debug for ClusterOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClusterOptions")
            .field("url", &self.url)
            .field("password", &self.password.as_ref().map(|_| "<redacted>"))
            .field("ca_file", &self.ca_file)
            .field("claim_timeout", &self.claim_timeout)
            .finish()
    }
}

/// Default claim timeout: far above a worker's heartbeat interval (a third of it).
pub const DEFAULT_CLAIM_TIMEOUT: Duration = Duration::from_secs(60);

impl ClusterOptions {
    /// Options for `url`, the password and CA file taken from the environment.
    pub fn from_env(url: &str) -> Result<Self, ClusterError> {
        if redacted(url) != url {
            eprintln!(
                "warning: the Redis URL holds a password, which `ps` shows to every user of this machine: put it in {PASSWORD_ENV} or {PASSWORD_FILE_ENV} instead"
            );
        }
        Ok(Self {
            url: url.to_string(),
            password: password_from_env()?,
            ca_file: std::env::var_os(CA_FILE_ENV)
                .filter(|v| !v.is_empty())
                .map(PathBuf::from),
            claim_timeout: DEFAULT_CLAIM_TIMEOUT,
        })
    }
}

/// The password from [`PASSWORD_ENV`], else from the file [`PASSWORD_FILE_ENV`] names
/// (trailing newline removed).
pub fn password_from_env() -> Result<Option<String>, ClusterError> {
    if let Ok(pw) = std::env::var(PASSWORD_ENV) {
        if !pw.is_empty() {
            return Ok(Some(pw));
        }
    }
    match std::env::var_os(PASSWORD_FILE_ENV) {
        Some(path) if !path.is_empty() => {
            let text = std::fs::read_to_string(&path).map_err(|e| {
                ClusterError::Password(format!(
                    "{} ({PASSWORD_FILE_ENV}): {e}",
                    PathBuf::from(&path).display()
                ))
            })?;
            Ok(Some(text.trim_end_matches(['\r', '\n']).to_string()))
        }
        _ => Ok(None),
    }
}

/// What the master publishes about its run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub version: String,
    /// The run folder's name.
    pub run_id: String,
    /// Changes every time a master starts (or resumes) the run.
    pub session: String,
    /// The resolved configuration (TOML).
    pub config: String,
    pub config_hash: String,
    /// The master's claim timeout: workers heartbeat their jobs four times as often.
    pub claim_timeout_ms: u64,
}

/// The batch being played.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BatchInfo {
    pub session: String,
    pub generation: u64,
    pub phase: Phase,
    /// Key of the pool's genomes (JSON).
    pub pool_key: String,
}

/// A batch's members that are parameter vectors (an evolution strategy's mean) and its
/// noise table: at `<pool key>:dense` (JSON), each vector `j` at `<pool key>:dense:<j>`
/// as little-endian f32 bytes, checked against its hash by the worker. Absent for a
/// batch of seed chains only (the GA's messages are unchanged).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DenseHeader {
    pub noise: Option<crate::eval::NoiseSpec>,
    pub hashes: Vec<u64>,
}

impl DenseHeader {
    /// Its key beside the pool's.
    pub fn key(pool_key: &str) -> String {
        format!("{pool_key}:dense")
    }

    /// The key of dense member `j`.
    pub fn member_key(pool_key: &str, j: usize) -> String {
        format!("{pool_key}:dense:{j}")
    }
}

/// f32s as little-endian bytes (a dense member in Redis).
pub fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Little-endian bytes back to f32s; `None` when the length is not a multiple of 4.
pub fn bytes_f32(b: &[u8]) -> Option<Vec<f32>> {
    b.len().is_multiple_of(4).then(|| {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    })
}

/// One job on the stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobMsg {
    pub version: String,
    pub session: String,
    pub config_hash: String,
    pub generation: u64,
    pub phase: Phase,
    pub pool_key: String,
    pub sigma: f32,
    /// Index of the job in its batch.
    pub index: usize,
    /// The episodes to play; empty for an update job.
    pub job: Job,
    /// An update job (phase `update`): the parameter range of the batch's
    /// [`NoiseSum`](crate::eval::NoiseSum) (at [`master::sum_key`]) to compute and send
    /// back as little-endian f32 bytes in the result's `episodes` field. Absent for a
    /// play job, so the GA's messages are unchanged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sum: Option<std::ops::Range<usize>>,
}

/// Who played a job, and which.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultMeta {
    pub session: String,
    pub generation: u64,
    pub phase: Phase,
    pub index: usize,
    /// The worker process's name and thread (`<name>/<thread>`).
    pub worker: String,
    /// When the worker started and finished the job, seconds since the Unix epoch (its
    /// clock).
    #[serde(default)]
    pub start: f64,
    #[serde(default)]
    pub end: f64,
}

/// A job's result as it travels: the episodes' JSON bytes are compared byte for byte
/// with any duplicate.
pub fn encode_episodes(episodes: &[Episode]) -> Vec<u8> {
    serde_json::to_vec(episodes).unwrap_or_default()
}

/// The Redis URL with any password removed (for messages).
pub fn redacted(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(s), Some(at)) if at > s => {
            let userinfo = &url[s + 3..at];
            let user = userinfo.split(':').next().unwrap_or("");
            format!("{}{user}@{}", &url[..s + 3], &url[at + 1..])
        }
        _ => url.to_string(),
    }
}

/// Errors worth retrying: the server went away or timed out.
pub fn is_transient(e: &RedisError) -> bool {
    e.is_io_error()
        || e.is_timeout()
        || e.is_connection_dropped()
        || e.is_connection_refusal()
        || matches!(e.code(), Some("LOADING") | Some("TRYAGAIN"))
}

/// A blocking call cut short by a signal (`EINTR`): Ctrl-C's handler runs while a thread
/// waits on Redis, and a socket with a read timeout (as every [`Link`]'s) is never
/// restarted by `SA_RESTART` (signal(7)). Not a lost connection: [`Link::run`] reconnects
/// without a word and tries again (the reply in flight is lost with the old connection).
pub fn is_interrupted(e: &RedisError) -> bool {
    use std::error::Error;
    // redis-rs keeps the `io::Error` behind an `Arc<dyn Error>` (its `source`).
    let Some(src) = e.source() else {
        return false;
    };
    let io = src.downcast_ref::<std::io::Error>().or_else(|| {
        src.downcast_ref::<std::sync::Arc<dyn Error + Send + Sync>>()
            .and_then(|a| a.downcast_ref::<std::io::Error>())
    });
    io.is_some_and(|io| io.kind() == std::io::ErrorKind::Interrupted)
}

fn redis_err(e: RedisError) -> ClusterError {
    ClusterError::Redis(e.to_string())
}

/// A connection to the cluster's Redis that reconnects with backoff.
pub struct Link {
    opts: ClusterOptions,
    client: Client,
    con: Option<Connection>,
    /// What to call this side in messages (`master`, `worker NAME`).
    who: String,
    /// Reconnections so far (a master checks after any of them whether Redis lost its
    /// data).
    reconnects: u64,
}

/// Read timeout of a connection: longer than any `BLOCK` deepga issues (1 s).
const IO_TIMEOUT: Duration = Duration::from_secs(10);
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

impl Link {
    /// Connects once, failing at once with a one-line error if the server is unreachable
    /// or refuses the credentials; warns once on stderr when the server needs no password.
    pub fn open(opts: &ClusterOptions, who: &str) -> Result<Self, ClusterError> {
        Self::open_with(opts, who, true)
    }

    /// [`Link::open`] without the warning (a process's further connections).
    pub fn open_quiet(opts: &ClusterOptions, who: &str) -> Result<Self, ClusterError> {
        Self::open_with(opts, who, false)
    }

    fn open_with(opts: &ClusterOptions, who: &str, warn: bool) -> Result<Self, ClusterError> {
        let url = redacted(&opts.url);
        let client = client(opts).map_err(|e| ClusterError::Url {
            url: url.clone(),
            msg: e.to_string(),
        })?;
        let mut link = Self {
            opts: opts.clone(),
            client,
            con: None,
            who: who.to_string(),
            reconnects: 0,
        };
        let mut con = link.connect_once().map_err(|e| link.classify(e))?;
        if opts.password.is_none() {
            let who: Result<String, _> = redis::cmd("ACL").arg("WHOAMI").query(&mut con);
            match who {
                Ok(_) if warn => eprintln!(
                    "warning: the Redis server at {url} needs no password: anyone who can reach it can change this run (scripts/redis-local.sh starts a protected one)"
                ),
                Ok(_) => {}
                Err(e) if e.code() == Some("NOAUTH") => {
                    return Err(ClusterError::Auth {
                        url,
                        msg: "the server needs a password and none was given".into(),
                    })
                }
                Err(e) => return Err(link.classify(e)),
            }
        }
        link.con = Some(con);
        Ok(link)
    }

    fn connect_once(&self) -> Result<Connection, RedisError> {
        let con = self.client.get_connection_with_timeout(CONNECT_TIMEOUT)?;
        con.set_read_timeout(Some(IO_TIMEOUT))?;
        con.set_write_timeout(Some(IO_TIMEOUT))?;
        Ok(con)
    }

    /// A fatal error for a failed first connection.
    fn classify(&self, e: RedisError) -> ClusterError {
        let url = redacted(&self.opts.url);
        if e.kind() == redis::ErrorKind::AuthenticationFailed || e.code() == Some("NOAUTH") {
            ClusterError::Auth {
                url,
                msg: e.to_string(),
            }
        } else if is_transient(&e) {
            ClusterError::Unreachable {
                url,
                msg: e.to_string(),
            }
        } else {
            redis_err(e)
        }
    }

    /// Runs `f` on the connection; on a transient error, reconnects with backoff (saying
    /// so on stderr) and runs it again, for as long as it takes. `on_reconnect` runs on
    /// the new connection before `f` is tried again.
    pub fn run<T>(
        &mut self,
        mut f: impl FnMut(&mut Connection) -> Result<T, RedisError>,
        mut on_reconnect: impl FnMut(&mut Connection) -> Result<(), RedisError>,
    ) -> Result<T, ClusterError> {
        let mut delay = Duration::from_millis(250);
        let mut reconnected = false;
        // The connection was dropped after a signal, not lost: reconnect quietly.
        let mut interrupted = false;
        loop {
            if self.con.is_none() {
                match self.connect_once() {
                    Ok(c) => {
                        self.con = Some(c);
                        reconnected = true;
                        self.reconnects += 1;
                        if !interrupted {
                            eprintln!(
                                "{}: reconnected to Redis at {}",
                                self.who,
                                redacted(&self.opts.url)
                            );
                        }
                        interrupted = false;
                    }
                    Err(e) if is_interrupted(&e) => continue,
                    Err(e) if is_transient(&e) => {
                        eprintln!(
                            "{}: Redis at {} unreachable ({e}); retrying in {:.1} s",
                            self.who,
                            redacted(&self.opts.url),
                            delay.as_secs_f64()
                        );
                        std::thread::sleep(delay);
                        delay = (delay * 2).min(Duration::from_secs(30));
                        continue;
                    }
                    Err(e) => return Err(self.classify(e)),
                }
            }
            let con = self.con.as_mut().expect("connected above");
            let r = if reconnected {
                on_reconnect(con).and_then(|()| f(con))
            } else {
                f(con)
            };
            match r {
                Ok(v) => return Ok(v),
                Err(e) if is_interrupted(&e) => {
                    interrupted = true;
                    self.con = None;
                }
                Err(e) if is_transient(&e) => {
                    eprintln!("{}: lost Redis ({e}); reconnecting", self.who);
                    self.con = None;
                }
                Err(e) => return Err(redis_err(e)),
            }
            reconnected = false;
        }
    }

    /// Runs `f` once, without retrying: for cleanup that must not wait on a Redis that
    /// is gone (errors are dropped).
    pub fn try_once(&mut self, f: impl FnOnce(&mut Connection) -> Result<(), RedisError>) {
        if self.con.is_none() {
            self.con = self.connect_once().ok();
        }
        if let Some(con) = self.con.as_mut() {
            if f(con).is_err() {
                self.con = None;
            }
        }
    }

    /// How many times this link has reconnected.
    pub fn reconnects(&self) -> u64 {
        self.reconnects
    }

    /// [`Link::run`] with nothing to redo after a reconnection.
    pub fn call<T>(
        &mut self,
        f: impl FnMut(&mut Connection) -> Result<T, RedisError>,
    ) -> Result<T, ClusterError> {
        self.run(f, |_| Ok(()))
    }
}

/// A client for the options: the URL (user from it), the password set apart (never in
/// the URL), TLS with a private CA when one is given.
fn client(opts: &ClusterOptions) -> Result<Client, RedisError> {
    let info = opts.url.as_str().into_connection_info()?;
    let mut settings = info.redis_settings().clone().set_skip_set_lib_name();
    if let Some(pw) = &opts.password {
        settings = settings.set_password(pw.clone());
    }
    let info = info.set_redis_settings(settings);
    match &opts.ca_file {
        Some(ca) if opts.url.starts_with("rediss://") => {
            let pem = std::fs::read(ca).map_err(|e| {
                RedisError::from((
                    redis::ErrorKind::InvalidClientConfig,
                    "cannot read the CA file",
                    format!("{}: {e}", ca.display()),
                ))
            })?;
            Client::build_with_tls(
                info,
                redis::TlsCertificates {
                    client_tls: None,
                    root_cert: Some(pem),
                },
            )
        }
        _ => Client::open(info),
    }
}

/// Creates the consumer group on a jobs stream (and the stream) unless it exists.
pub fn ensure_group(con: &mut Connection, jobs: &str) -> Result<(), RedisError> {
    use redis::Commands;
    match con.xgroup_create_mkstream::<_, _, _, ()>(jobs, GROUP, "0") {
        Ok(()) => Ok(()),
        Err(e) if e.code() == Some("BUSYGROUP") => Ok(()),
        Err(e) => Err(e),
    }
}

/// Reads a JSON value from a key.
pub fn get_json<T: serde::de::DeserializeOwned>(
    con: &mut Connection,
    key: &str,
) -> Result<Option<Result<T, String>>, RedisError> {
    use redis::Commands;
    let bytes: Option<Vec<u8>> = con.get(key)?;
    Ok(bytes.map(|b| serde_json::from_slice(&b).map_err(|e| e.to_string())))
}

/// A short random id (for sessions): not part of any result.
pub fn fresh_id() -> String {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    format!(
        "{:016x}",
        crate::seed::derive(t, &[u64::from(std::process::id())])
    )
}

/// The bytes of a stream entry's field.
pub fn field(entry: &redis::streams::StreamId, name: &str) -> Option<Vec<u8>> {
    match entry.map.get(name)? {
        redis::Value::BulkString(b) => Some(b.clone()),
        _ => entry.get::<Vec<u8>>(name),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_lose_their_password_in_messages() {
        assert_eq!(redacted("redis://deepga:secret@h:1"), "redis://deepga@h:1");
        assert_eq!(redacted("redis://:secret@h:1"), "redis://@h:1");
        assert_eq!(redacted("rediss://h:1"), "rediss://h:1");
    }

    #[test]
    fn an_interrupted_call_is_told_from_a_lost_connection() {
        use std::io::{Error, ErrorKind};
        let eintr = RedisError::from(Error::from(ErrorKind::Interrupted));
        assert!(is_interrupted(&eintr));
        let eintr = RedisError::from(Error::from_raw_os_error(4));
        assert!(is_interrupted(&eintr));
        let reset = RedisError::from(Error::from(ErrorKind::ConnectionReset));
        assert!(!is_interrupted(&reset) && is_transient(&reset));
    }

    #[test]
    fn options_never_print_the_password() {
        let o = ClusterOptions {
            url: "redis://h:1".into(),
            password: Some("hunter2".into()),
            ca_file: None,
            claim_timeout: DEFAULT_CLAIM_TIMEOUT,
        };
        assert!(!format!("{o:?}").contains("hunter2"));
    }
}
