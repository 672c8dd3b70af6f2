//! The deep GA on a Redis cluster: real `redis-server` processes, real `deepga worker`
//! processes, and a distributed run that equals the local one bit for bit through
//! worker and master kills and a Redis restart.
#[path = "support/redis.rs"]
mod redis_support;
#[path = "support/run.rs"]
mod run_support;

use deepga::config::{Config, DEFAULT_CONFIG};
use deepga::ga::run::{train, RunOptions};
use redis_support::{command, RedisServer};
use run_support::{outcome, tempdir, Procs, BIN};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn tiny(cap: u64, generations: u64) -> Vec<String> {
    [
        "ga.population=6",
        "ga.truncation=3",
        "ga.elite_candidates=2",
        "ga.validation_episodes=2",
        "ga.frame_budget=0",
        "ga.final_eval_episodes=2",
        "ga.threads=1",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([
        format!("ga.max_generations={generations}"),
        format!("env.train_frame_cap={cap}"),
        format!("env.eval_frame_cap={cap}"),
    ])
    .collect()
}

/// The reference: the same config run locally.
fn local_run(overrides: &[String], tag: &str) -> PathBuf {
    let d = tempdir(tag).join("run");
    let cfg = Config::from_str_with(DEFAULT_CONFIG, "test", overrides).unwrap();
    let opts = RunOptions {
        quiet: true,
        ..Default::default()
    };
    train(cfg, Path::new("."), Some(&d), &opts).unwrap();
    d
}

fn worker(server: &RedisServer, name: &str) -> Child {
    worker_threads(server, name, 1)
}

fn master_args<'a>(server_url: &'a str, dir: &'a str, overrides: &'a [String]) -> Vec<&'a str> {
    let mut a = vec![
        "train",
        "--quiet",
        "--run-dir",
        dir,
        "--redis",
        server_url,
        "--claim-timeout",
        "1",
    ];
    for o in overrides {
        a.push("--set");
        a.push(o);
    }
    a
}

/// Runs a master to the end; returns its stderr.
fn master(server: &RedisServer, dir: &Path, overrides: &[String]) -> String {
    let url = server.url();
    let d = dir.display().to_string();
    let out = command(server, &master_args(&url, &d, overrides))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "master failed: {err}");
    err
}

fn connection(server: &RedisServer) -> redis::Connection {
    redis::Client::open(server.url_with_password())
        .unwrap()
        .get_connection()
        .unwrap()
}

fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let t = Instant::now();
    while !done() {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn three_workers_give_the_local_run_bit_for_bit() {
    let o = tiny(600, 4);
    let local = local_run(&o, "local3");
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let _w = Procs((0..3).map(|i| worker(&server, &format!("w{i}"))).collect());
    let dir = tempdir("dist3").join("run");
    master(&server, &dir, &o);
    assert_eq!(outcome(&local), outcome(&dir));
    let mut con = connection(&server);
    assert_eq!(deepga::cluster::master::pending_jobs(&mut con).unwrap(), 0);
}

/// OpenAI-ES (with and without virtual batch normalisation), NSRA-ES, GA-NS and a bf16 GA
/// on two workers: an ES mean goes out as a
/// dense member and its perturbations as noise-table offsets, the behaviours come back
/// with the returns, and each run is its local run's bits.
#[test]
fn es_nsra_es_ga_ns_and_bf16_on_two_workers_give_the_local_runs_bit_for_bit() {
    let es = [
        "ga.truncation=1",
        "ga.elite_candidates=1",
        "ga.sigma=0.02",
        "es.noise_table=2000000",
    ];
    let runs: [(&str, Vec<&str>); 5] = [
        ("es", [&["ga.algorithm=\"es\""][..], &es].concat()),
        // Virtual batch normalisation: each worker collects the reference batch itself.
        (
            "es-vbn",
            [&["ga.algorithm=\"es\"", "net.vbn=true"][..], &es].concat(),
        ),
        (
            "nsra",
            [
                &["ga.algorithm=\"nsra-es\"", "ns.meta_population=2", "ns.k=3"][..],
                &es,
            ]
            .concat(),
        ),
        ("gans", vec!["ga.algorithm=\"ga-ns\"", "ns.k=3"]),
        // The GA over bf16 fully connected weights: each worker rounds them alike.
        ("bf16", vec!["net.fc_weights=\"bf16\""]),
    ];
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let _w = Procs((0..2).map(|i| worker(&server, &format!("es{i}"))).collect());
    for (tag, extra) in runs {
        let mut o = tiny(600, 3);
        o.extend(extra.iter().map(|s| s.to_string()));
        let local = local_run(&o, &format!("local-{tag}"));
        let dir = tempdir(&format!("dist-{tag}")).join("run");
        master(&server, &dir, &o);
        assert_eq!(outcome(&local), outcome(&dir), "{tag}");
        let json = |d: &Path, f: &str| -> serde_json::Value {
            serde_json::from_str(&std::fs::read_to_string(d.join(f)).unwrap()).unwrap()
        };
        assert_eq!(
            json(&local, "elite.json")["param_hash"],
            json(&dir, "elite.json")["param_hash"],
            "{tag}"
        );
        assert_eq!(
            json(&local, "checkpoint.json")["search"],
            json(&dir, "checkpoint.json")["search"],
            "{tag}: the archive and the optimiser's counters"
        );
        // The evolution strategies' update ran on the workers (phase `update` rows of
        // jobs.csv, one per block of parameters, each named by the worker that summed
        // it), and on the local run's threads.
        let update_workers = |d: &Path| -> Vec<String> {
            std::fs::read_to_string(d.join("jobs.csv"))
                .unwrap()
                .lines()
                .filter(|l| l.split(',').nth(1) == Some("update"))
                .map(|l| l.split(',').nth(5).unwrap().to_string())
                .collect()
        };
        let (theirs, ours) = (update_workers(&dir), update_workers(&local));
        if tag == "gans" || tag == "bf16" {
            assert!(theirs.is_empty() && ours.is_empty(), "{tag}: {theirs:?}");
        } else {
            assert!(!theirs.is_empty(), "{tag}: no update jobs on the workers");
            assert_eq!(theirs.len(), ours.len(), "{tag}");
            assert!(
                theirs.iter().all(|w| w.starts_with("es")),
                "{tag}: {theirs:?}"
            );
            assert!(
                ours.iter().all(|w| w.starts_with("local/")),
                "{tag}: {ours:?}"
            );
        }
    }
}

#[test]
fn a_worker_killed_mid_job_is_reclaimed_and_the_run_is_unchanged() {
    let o = tiny(4000, 2);
    let local = local_run(&o, "localkill");
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let mut first = Procs(vec![worker(&server, "doomed")]);
    let dir = tempdir("distkill").join("run");
    let url = server.url();
    let d = dir.display().to_string();
    let master = command(&server, &master_args(&url, &d, &o))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Kill the only worker while it holds a job (it is playing it).
    let mut con = connection(&server);
    wait_for("the worker to take a job", || {
        deepga::cluster::master::pending_jobs(&mut con).unwrap_or(0) > 0
    });
    let doomed = &mut first.0[0];
    doomed.kill().unwrap(); // SIGKILL
    doomed.wait().unwrap();
    let _others = Procs(vec![worker(&server, "w1"), worker(&server, "w2")]);
    let out = master.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("requeued job"), "a job was reclaimed: {err}");
    assert_eq!(outcome(&local), outcome(&dir));
    assert_eq!(
        deepga::cluster::master::pending_jobs(&mut con).unwrap(),
        0,
        "nothing left pending"
    );
}

/// A master (`deepga train|resume --redis`) with its output dropped.
fn silent_master(server: &RedisServer, args: &[&str]) -> Child {
    command(server, args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn a_master_killed_mid_generation_resumes_to_the_same_run() {
    let o = tiny(600, 4);
    let local = local_run(&o, "localmaster");
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let _w = Procs(vec![worker(&server, "w1"), worker(&server, "w2")]);
    let dir = tempdir("distmaster").join("run");
    let url = server.url();
    let d = dir.display().to_string();
    let mut m = Procs(vec![silent_master(&server, &master_args(&url, &d, &o))]);
    let log = dir.join("log.csv");
    wait_for("the first generation", || {
        std::fs::read_to_string(&log).is_ok_and(|s| s.lines().count() >= 2)
    });
    std::thread::sleep(Duration::from_millis(150));
    m.0[0].kill().unwrap();
    m.0[0].wait().unwrap();
    let out = command(&server, &["resume", "--quiet", "--redis", &url, &d])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(outcome(&local), outcome(&dir));
    // jobs.csv after the SIGKILL and the resume: every job once.
    check_jobs_csv(&dir, 4, 6, 2);
}

/// A master SIGKILLed inside generation 0 (before any checkpoint) resumes it from its
/// journal: the jobs whose results it had are not sent again (their `jobs.csv` rows end
/// before the kill), and the run equals the local one.
#[test]
fn a_master_killed_inside_a_generation_resumes_it_from_the_journal() {
    let mut o = tiny(600, 2);
    o.push("ga.population=60".into());
    let local = local_run(&o, "localjournal");
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let _w = Procs(vec![worker(&server, "w1"), worker(&server, "w2")]);
    let dir = tempdir("distjournal").join("run");
    let url = server.url();
    let d = dir.display().to_string();
    let mut m = Procs(vec![silent_master(&server, &master_args(&url, &d, &o))]);
    let journal = dir.join(deepga::ga::journal::JOURNAL_FILE);
    let lines = || {
        std::fs::read_to_string(&journal)
            .map(|t| t.lines().filter(|l| l.ends_with('}')).count())
            .unwrap_or(0)
    };
    wait_for("three journaled jobs", || lines() >= 3);
    m.0[0].kill().unwrap();
    m.0[0].wait().unwrap();
    let killed = deepga::eval::unix_seconds();
    assert!(
        !dir.join("checkpoint.json").exists(),
        "killed in generation 0"
    );
    let k = lines();
    let out = command(&server, &["resume", "--redis", &url, &d])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains(&format!(
            "gen    0 train: {k} of 60 jobs from journal.jsonl"
        )),
        "{err}"
    );
    assert_eq!(outcome(&local), outcome(&dir));
    check_jobs_csv(&dir, 2, 60, 2);
    let text = std::fs::read_to_string(dir.join("jobs.csv")).unwrap();
    let before = text
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("0,train,"))
        .filter(|l| l.rsplit(',').next().unwrap().parse::<f64>().unwrap() < killed)
        .count();
    assert!(before >= k, "{before} rows before the kill, {k} journaled");
}

#[test]
fn a_redis_restart_is_survived() {
    let o = tiny(600, 4);
    let local = local_run(&o, "localrestart");
    let mut server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let _w = Procs(vec![worker(&server, "w1"), worker(&server, "w2")]);
    let dir = tempdir("distrestart").join("run");
    let url = server.url();
    let d = dir.display().to_string();
    let master = command(&server, &master_args(&url, &d, &o))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let log = dir.join("log.csv");
    wait_for("the first generation", || {
        std::fs::read_to_string(&log).is_ok_and(|s| s.lines().count() >= 2)
    });
    server.restart(); // same port, every key lost
    let out = master.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("reconnect") || err.contains("unreachable"),
        "says so: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(outcome(&local), outcome(&dir));
}

/// A worker's one-line error (it exits non-zero).
/// A worker that refuses run `run_id`: its one warning line, the worker still serving
/// (alive) three registry refreshes later, without a second warning.
fn worker_refusal(server: &RedisServer, extra: &[&str], run_id: &str) -> String {
    let url = server.url();
    let mut args = vec!["worker", "--redis", &url, "--threads", "1", "--quiet"];
    args.extend_from_slice(extra);
    let mut child = command(server, &args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = stderr_of(&mut child);
    let mut p = Procs(vec![child]);
    let needle = format!("not serving run {run_id} ");
    wait_for("the refusal", || err.lock().unwrap().contains(&needle));
    std::thread::sleep(Duration::from_millis(1500));
    assert!(p.0[0].try_wait().unwrap().is_none(), "it must keep serving");
    let text = err.lock().unwrap().clone();
    let lines: Vec<&str> = text.lines().filter(|l| l.contains(&needle)).collect();
    assert_eq!(lines.len(), 1, "one warning: {text}");
    assert!(lines[0].starts_with("warning: worker "), "{text}");
    let _ = p.0[0].kill();
    lines[0].to_string()
}

fn worker_error(server: &RedisServer, env_password: Option<&str>) -> String {
    worker_error_with(server, env_password, &[])
}

/// A worker's one-line error, with extra flags.
fn worker_error_with(server: &RedisServer, env_password: Option<&str>, extra: &[&str]) -> String {
    let url = server.url();
    let mut args = vec!["worker", "--redis", &url, "--threads", "1", "--quiet"];
    args.extend_from_slice(extra);
    let mut c = command(server, &args);
    if let Some(pw) = env_password {
        c.env("DEEPGA_REDIS_PASSWORD", pw);
    }
    let mut child = c
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "the worker must refuse, not wait"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    err
}

/// Posts one training job of session `s1` (one episode of `Init(1)`, 100 frames) to the
/// run's jobs stream, its consumer group made first, as a master of `version` whose run
/// hashes to `config_hash` would.
fn post_job(
    con: &mut redis::Connection,
    keys: &deepga::cluster::RunKeys,
    version: &str,
    config_hash: &str,
) {
    deepga::cluster::ensure_group(con, &keys.jobs).unwrap();
    let job = deepga::cluster::JobMsg {
        version: version.into(),
        session: "s1".into(),
        config_hash: config_hash.into(),
        generation: 0,
        phase: deepga::eval::Phase::Train,
        pool_key: keys.pool("s1", 0, deepga::eval::Phase::Train),
        sigma: 0.002,
        index: 0,
        job: deepga::eval::Job {
            recipe: deepga::genome::Recipe::Init(1),
            episode_seeds: vec![1],
            frame_cap: 100,
            behaviour: false,
        },
        sum: None,
    };
    let _: String = redis::Commands::xadd(
        con,
        &keys.jobs,
        "*",
        &[("job", serde_json::to_vec(&job).unwrap())],
    )
    .unwrap();
}

#[test]
fn workers_refuse_other_builds_and_config_hashes() {
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let mut con = connection(&server);
    let cfg = Config::from_str_with(DEFAULT_CONFIG, "test", &tiny(600, 1)).unwrap();
    // The same package version, another build id: another build of the sources.
    let other = format!("{}+0000000000000000", env!("CARGO_PKG_VERSION"));
    assert_ne!(other, deepga::cluster::VERSION);
    let mut run = deepga::cluster::RunInfo {
        version: other.clone(),
        run_id: "r".into(),
        session: "s1".into(),
        config: cfg.to_toml(),
        config_hash: cfg.hash(),
        claim_timeout_ms: 60_000,
    };
    let keys = deepga::cluster::RunKeys::new("r");
    let publish = |con: &mut redis::Connection, run: &deepga::cluster::RunInfo| {
        let _: () = redis::pipe()
            .set(&keys.info, serde_json::to_vec(run).unwrap())
            .set(&keys.lease, &run.session)
            .sadd(deepga::cluster::RUNS, "r")
            .query(con)
            .unwrap();
    };
    publish(&mut con, &run);
    // The run is refused (one warning line), the worker keeps serving (here: nothing).
    let line = worker_refusal(&server, &[], "r");
    assert!(
        line.contains(&format!("deepga {other}"))
            && line.contains(&format!("deepga {}", deepga::cluster::VERSION))
            && line.contains("same sources")
            && line.contains("--allow-other-build"),
        "{line}"
    );
    // --allow-other-build does not cover libtorch's convolutions (the default config's)...
    let line = worker_refusal(&server, &["--allow-other-build"], "r");
    assert!(line.contains("libtorch's convolutions"), "{line}");
    // ...and serves a run on the direct convolutions, saying so.
    let direct = Config::from_str_with(
        DEFAULT_CONFIG,
        "test",
        &[tiny(600, 1), vec!["net.conv_impl=direct".into()]].concat(),
    )
    .unwrap();
    let direct_run = deepga::cluster::RunInfo {
        config: direct.to_toml(),
        config_hash: direct.hash(),
        ..run.clone()
    };
    publish(&mut con, &direct_run);
    let url = server.url();
    let mut child = command(
        &server,
        &[
            "worker",
            "--redis",
            &url,
            "--threads",
            "1",
            "--allow-other-build",
        ],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut said = String::new();
    let t = Instant::now();
    while !said.contains("another build") {
        assert!(t.elapsed() < Duration::from_secs(60), "no word: {said}");
        assert!(child.try_wait().unwrap().is_none(), "it must serve: {said}");
        std::io::BufRead::read_line(&mut stderr, &mut said).unwrap();
    }
    let _ = child.kill();
    let _ = child.wait();

    run.version = deepga::cluster::VERSION.into();
    publish(&mut con, &run);
    post_job(
        &mut con,
        &keys,
        deepga::cluster::VERSION,
        "0123456789abcdef",
    );
    let err = worker_error(&server, None);
    assert!(
        err.contains("config hash 0123456789abcdef") && err.contains("refusing"),
        "{err}"
    );
}

#[test]
fn a_wrong_password_is_a_one_line_error() {
    let server = RedisServer::start_with_user("deepga", "right-password");
    let err = worker_error(&server, Some("wrong-password"));
    assert!(err.contains("refused the credentials"), "{err}");
    assert!(
        !err.contains("wrong-password"),
        "the password is never printed: {err}"
    );
    // The master too, before it writes a run folder.
    let dir = tempdir("wrongpw").join("run");
    let url = server.url();
    let d = dir.display().to_string();
    let o = tiny(600, 1);
    let out = command(&server, &master_args(&url, &d, &o))
        .env("DEEPGA_REDIS_PASSWORD", "wrong-password")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("refused the credentials") && err.lines().count() == 1,
        "{err}"
    );
    assert!(!dir.exists(), "no run folder is left behind");
}

#[test]
fn an_open_server_is_named_once_and_still_served() {
    let o = tiny(600, 1);
    let local = local_run(&o, "localopen");
    let server = RedisServer::start();
    let dir = tempdir("distopen").join("run");
    let _w = Procs(vec![worker(&server, "w1")]);
    let err = master(&server, &dir, &o);
    assert_eq!(err.matches("needs no password").count(), 1, "{err}");
    assert_eq!(outcome(&local), outcome(&dir));
}

/// A TLS-only redis-server with a certificate from a throwaway CA (openssl).
struct TlsServer {
    child: Child,
    port: u16,
    dir: PathBuf,
}

impl Drop for TlsServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn tls_server(password: &str) -> TlsServer {
    let dir = tempdir("tls-server");
    let script = format!(
        "umask 077
        openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout ca.key -out ca.crt -days 2 -subj '/CN=deepga test CA'
        openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout server.key -out server.csr -subj '/CN=localhost'
        printf 'subjectAltName=IP:127.0.0.1,DNS:localhost\\nextendedKeyUsage=serverAuth\\n' > server.ext
        openssl x509 -req -in server.csr -CA ca.crt -CAkey ca.key -CAcreateserial -out server.crt -days 2 -extfile server.ext
        printf 'requirepass \"{password}\"\\n' > redis.conf"
    );
    let ok = Command::new("sh")
        .args(["-ec", &script])
        .current_dir(&dir)
        .stderr(Stdio::null())
        .status()
        .expect("openssl (scripts/setup.sh installs it)");
    assert!(ok.success(), "making the test certificates failed");
    let port = redis_support::free_port();
    let child = Command::new("redis-server")
        .arg(dir.join("redis.conf"))
        .args([
            "--port",
            "0",
            "--tls-port",
            &port.to_string(),
            "--bind",
            "127.0.0.1",
        ])
        .args([
            "--save",
            "",
            "--appendonly",
            "no",
            "--tls-auth-clients",
            "no",
        ])
        .args([
            "--tls-cert-file",
            "server.crt",
            "--tls-key-file",
            "server.key",
        ])
        .args(["--tls-ca-cert-file", "ca.crt"])
        .current_dir(&dir)
        .stdout(Stdio::null())
        .spawn()
        .expect("redis-server not found: run scripts/setup.sh");
    let t = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "the TLS server did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    TlsServer { child, port, dir }
}

#[test]
fn rediss_with_a_private_ca_carries_the_run() {
    let o = tiny(600, 1);
    let local = local_run(&o, "localtls");
    let server = tls_server("tls-secret");
    let url = format!("rediss://127.0.0.1:{}", server.port);
    let ca = server.dir.join("ca.crt");
    let run = |args: &[&str]| {
        let mut c = Command::new(BIN);
        c.args(args)
            .env("DEEPGA_REDIS_PASSWORD", "tls-secret")
            .env("DEEPGA_REDIS_CA_FILE", &ca);
        c
    };
    let _w = Procs(vec![run(&[
        "worker",
        "--redis",
        &url,
        "--threads",
        "1",
        "--quiet",
    ])
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap()]);
    let dir = tempdir("disttls").join("run");
    let d = dir.display().to_string();
    let out = run(&master_args(&url, &d, &o)).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(outcome(&local), outcome(&dir));
    // Without the CA the certificate is refused: a one-line error, no hang.
    let out = Command::new(BIN)
        .args(["worker", "--redis", &url, "--quiet"])
        .env("DEEPGA_REDIS_PASSWORD", "tls-secret")
        .env_remove("DEEPGA_REDIS_CA_FILE")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}

#[test]
fn a_study_on_the_cluster_equals_the_local_study() {
    let set = [
        "ga.population=4",
        "ga.truncation=2",
        "ga.elite_candidates=2",
        "ga.validation_episodes=2",
        "ga.frame_budget=0",
        "ga.max_generations=2",
        "ga.final_eval_episodes=2",
        "env.train_frame_cap=300",
        "env.eval_frame_cap=300",
    ];
    let plan = |results: &Path| {
        let set: Vec<String> = set.iter().map(|s| format!("{s:?}")).collect();
        format!(
            "results = {:?}\ngames = [\"frostbite\"]\nseeds = [1]\nset = [{}]\n\n\
             [[variant]]\nname = \"standard\"\n\n\
             [[variant]]\nname = \"rs\"\nset = [\"ga.algorithm=\\\"random_search\\\"\"]\n",
            results.display().to_string(),
            set.join(", ")
        )
    };
    let study = |tag: &str, redis: Option<&RedisServer>| {
        let dir = tempdir(tag);
        let path = dir.join("plan.toml");
        std::fs::write(&path, plan(&dir.join("results"))).unwrap();
        let p = path.display().to_string();
        let out = match redis {
            None => Command::new(BIN).args(["study", "--quiet", &p]).output(),
            Some(s) => command(s, &["study", "--quiet", &p, "--redis", &s.url()]).output(),
        }
        .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir.join("results/frostbite")
    };
    let local = study("study-local", None);
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let _w = Procs(vec![worker(&server, "w1"), worker(&server, "w2")]);
    let dist = study("study-dist", Some(&server));
    for run in [
        "standard/frostbite-standard-seed-1",
        "rs/frostbite-rs-seed-1",
    ] {
        assert_eq!(outcome(&local.join(run)), outcome(&dist.join(run)), "{run}");
    }
}

/// Every key of the runs on a Redis (none are left once they finished).
fn run_keys(con: &mut redis::Connection) -> Vec<String> {
    let mut keys: Vec<String> = redis::cmd("KEYS").arg("deepga:run*").query(con).unwrap();
    keys.sort();
    keys
}

/// `jobs.csv`: its header, then one row per played job of every batch (train, validate
/// and final), each with as many episodes as the batch's jobs play and no duplicates.
fn check_jobs_csv(dir: &Path, generations: u64, population: usize, final_episodes: usize) {
    let text = std::fs::read_to_string(dir.join("jobs.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("generation,phase,job,episodes,frames,worker,start,end")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.iter().all(|r| r.len() == 8), "{text}");
    let mut seen = std::collections::BTreeSet::new();
    for r in &rows {
        assert!(seen.insert((r[0], r[1], r[2])), "duplicate row {r:?}");
        let (start, end): (f64, f64) = (r[6].parse().unwrap(), r[7].parse().unwrap());
        assert!(start > 1.7e9 && end >= start, "{r:?}");
        assert_eq!(r[6].split('.').nth(1).map(str::len), Some(6), "{r:?}");
        assert!(!r[5].is_empty());
    }
    for g in 0..generations {
        let train: Vec<_> = rows
            .iter()
            .filter(|r| r[0] == g.to_string() && r[1] == "train")
            .collect();
        assert_eq!(train.len(), population, "generation {g}: {text}");
        assert!(rows
            .iter()
            .any(|r| r[0] == g.to_string() && r[1] == "validate"));
    }
    let final_eps: usize = rows
        .iter()
        .filter(|r| r[1] == "final")
        .map(|r| r[3].parse::<usize>().unwrap())
        .sum();
    assert_eq!(final_eps, final_episodes, "{text}");
}

#[test]
fn two_runs_on_one_redis_share_the_workers_and_each_equals_its_local_run() {
    // Two configs (different seeds), two masters started together on one Redis, two
    // workers serving both.
    let a = tiny(600, 3);
    let mut b = tiny(600, 3);
    b.push("seed=7".into());
    let (local_a, local_b) = (local_run(&a, "local-two-a"), local_run(&b, "local-two-b"));
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let _w = Procs(vec![worker(&server, "w1"), worker(&server, "w2")]);
    let url = server.url();
    let (da, db) = (
        tempdir("two-a").join("run-a"),
        tempdir("two-b").join("run-b"),
    );
    let spawn = |dir: &Path, o: &[String]| {
        let d = dir.display().to_string();
        command(&server, &master_args(&url, &d, o))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (ma, mb) = (spawn(&da, &a), spawn(&db, &b));
    for m in [ma, mb] {
        let out = m.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert_eq!(outcome(&local_a), outcome(&da));
    assert_eq!(outcome(&local_b), outcome(&db));
    // Each run's jobs.csv: 3 generations of 6 training jobs, the final 2 episodes.
    check_jobs_csv(&da, 3, 6, 2);
    check_jobs_csv(&local_a, 3, 6, 2);
    let mut con = connection(&server);
    assert_eq!(
        run_keys(&mut con),
        Vec::<String>::new(),
        "finished runs left keys"
    );
}

#[test]
fn a_second_master_of_a_live_run_is_refused() {
    let o = tiny(4000, 3);
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let _w = Procs(vec![worker(&server, "w1")]);
    let url = server.url();
    // The same folder name under two roots: the same run id.
    let (first, second) = (tempdir("dup-1").join("run"), tempdir("dup-2").join("run"));
    let d1 = first.display().to_string();
    let _m = Procs(vec![command(&server, &master_args(&url, &d1, &o))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()]);
    let mut con = connection(&server);
    wait_for("the first master's lease", || {
        redis::cmd("EXISTS")
            .arg("deepga:run:run:lease")
            .query::<bool>(&mut con)
            .unwrap_or(false)
    });
    let d2 = second.display().to_string();
    let out = command(&server, &master_args(&url, &d2, &o))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let last = err.trim_end().lines().last().unwrap_or("").to_string();
    assert!(
        last.starts_with("error: run run is already live on Redis"),
        "{err}"
    );
    assert!(!second.exists(), "the refused run wrote nothing");
}

/// A quiet `deepga worker` of `threads` threads, its output discarded.
fn worker_threads(server: &RedisServer, name: &str, threads: usize) -> Child {
    let t = threads.to_string();
    command(
        server,
        &[
            "worker",
            "--redis",
            &server.url(),
            "--threads",
            &t,
            "--name",
            name,
            "--quiet",
        ],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap()
}

#[test]
fn validation_split_to_the_pool_width_equals_the_local_run() {
    // 2 candidates x 4 validation episodes in lockstep runs of 4: two jobs locally; on
    // 4 live worker threads, four jobs of two episodes.
    let mut o = tiny(500, 2);
    o.extend([
        "ga.validation_episodes=4".to_string(),
        "ga.lockstep=4".to_string(),
    ]);
    let local = local_run(&o, "local-split");
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let _w = Procs(vec![
        worker_threads(&server, "s1", 2),
        worker_threads(&server, "s2", 2),
    ]);
    let mut con = connection(&server);
    wait_for("4 live worker threads", || {
        deepga::cluster::count_threads(&mut con).unwrap_or(0) == 4
    });
    let dir = tempdir("dist-split").join("run");
    master(&server, &dir, &o);
    assert_eq!(outcome(&local), outcome(&dir));
    let rows = std::fs::read_to_string(dir.join("jobs.csv")).unwrap();
    let validate: Vec<&str> = rows.lines().filter(|l| l.contains(",validate,")).collect();
    assert_eq!(validate.len(), 2 * 4, "{rows}");
    assert!(
        validate.iter().all(|l| l.split(',').nth(3) == Some("2")),
        "{rows}"
    );
    // Locally the same batches are two jobs of four episodes.
    let rows = std::fs::read_to_string(local.join("jobs.csv")).unwrap();
    let validate: Vec<&str> = rows.lines().filter(|l| l.contains(",validate,")).collect();
    assert_eq!(validate.len(), 2 * 2, "{rows}");
    check_jobs_csv(&dir, 2, 6, 2);
}

fn sigint(child: &Child) {
    signal(child, "-INT");
}

fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
}

/// A process stopped by a signal: status 0, `said` on its stderr, and the interrupted
/// Redis call not reported as a lost connection.
fn stopped_cleanly(p: &mut Child, who: &str, err: &std::sync::Mutex<String>, said: &str) {
    let status = wait_exit(p, who);
    let err = err.lock().unwrap().clone();
    assert!(status.success(), "{who}: {status:?}: {err}");
    assert!(err.contains(said), "{err}");
    assert!(
        !err.contains("lost Redis") && !err.contains("reconnected"),
        "{err}"
    );
}

/// Collects a child's stderr on a thread of its own (so it never blocks on a full pipe).
fn stderr_of(child: &mut Child) -> std::sync::Arc<std::sync::Mutex<String>> {
    let text = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let (t, mut pipe) = (text.clone(), child.stderr.take().unwrap());
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n) = std::io::Read::read(&mut pipe, &mut buf) {
            if n == 0 {
                break;
            }
            t.lock()
                .unwrap()
                .push_str(&String::from_utf8_lossy(&buf[..n]));
        }
    });
    text
}

fn wait_exit(child: &mut Child, what: &str) -> std::process::ExitStatus {
    let t = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "{what} did not stop");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn ctrl_c_stops_master_and_worker_without_a_lost_connection() {
    // The master's main thread waits on the results stream (a blocking XREAD) nearly all
    // the time, so SIGINT lands in that call: EINTR, which used to read as "lost Redis".
    let o = tiny(600, 1000);
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let url = server.url();
    let mut w = command(&server, &["worker", "--redis", &url, "--threads", "2"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let worker_err = stderr_of(&mut w);
    // A second worker, stopped by SIGTERM at the end (as SLURM ends a job step).
    let mut w2 = command(&server, &["worker", "--redis", &url, "--threads", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let worker2_err = stderr_of(&mut w2);
    let mut p = Procs(vec![w, w2]);
    let dir = tempdir("sigint").join("run");
    let d = dir.display().to_string();
    let mut m = command(&server, &master_args(&url, &d, &o))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let master_err = stderr_of(&mut m);
    p.0.push(m);
    wait_for("two generations", || {
        std::fs::read_to_string(dir.join("log.csv")).is_ok_and(|l| l.lines().count() >= 3)
    });
    sigint(&p.0[2]);
    stopped_cleanly(&mut p.0[2], "the master", &master_err, "Ctrl-C");
    assert!(
        dir.join("checkpoint.json").exists(),
        "stopped at a checkpoint"
    );
    // The worker: its threads wait on the jobs streams of a live run (one published
    // here with no jobs), its main thread polls the registry.
    let mut con = connection(&server);
    let cfg = Config::from_str_with(DEFAULT_CONFIG, "test", &tiny(600, 1)).unwrap();
    let run = deepga::cluster::RunInfo {
        version: deepga::cluster::VERSION.into(),
        run_id: "idle".into(),
        session: "s1".into(),
        config: cfg.to_toml(),
        config_hash: cfg.hash(),
        claim_timeout_ms: 60_000,
    };
    let keys = deepga::cluster::RunKeys::new("idle");
    deepga::cluster::ensure_group(&mut con, &keys.jobs).unwrap();
    let _: () = redis::pipe()
        .set(&keys.info, serde_json::to_vec(&run).unwrap())
        .set(&keys.lease, &run.session)
        .sadd(deepga::cluster::RUNS, "idle")
        .query(&mut con)
        .unwrap();
    wait_for("the worker to serve the idle run", || {
        worker_err.lock().unwrap().contains("serving run idle")
    });
    std::thread::sleep(Duration::from_millis(300));
    sigint(&p.0[0]);
    stopped_cleanly(&mut p.0[0], "the worker", &worker_err, "Ctrl-C: stopping");
    // SIGTERM: the same clean stop, exit status 0.
    signal(&p.0[1], "-TERM");
    stopped_cleanly(
        &mut p.0[1],
        "the second worker",
        &worker2_err,
        "SIGTERM: stopping",
    );
}

#[test]
fn a_run_of_another_build_is_refused_and_the_other_runs_are_served() {
    use redis::Commands;
    let o = tiny(600, 2);
    let local = local_run(&o, "local-mixed");
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let mut con = connection(&server);
    // Run "other", as a master of another build publishes it (the real key format), with
    // one job waiting on its stream.
    let cfg = Config::from_str_with(DEFAULT_CONFIG, "test", &tiny(600, 1)).unwrap();
    let version = format!("{}+0000000000000000", env!("CARGO_PKG_VERSION"));
    let info = deepga::cluster::RunInfo {
        version: version.clone(),
        run_id: "other".into(),
        session: "s1".into(),
        config: cfg.to_toml(),
        config_hash: cfg.hash(),
        claim_timeout_ms: 60_000,
    };
    let keys = deepga::cluster::RunKeys::new("other");
    post_job(&mut con, &keys, &version, &cfg.hash());
    let _: () = redis::pipe()
        .set(&keys.info, serde_json::to_vec(&info).unwrap())
        .set(&keys.lease, "s1")
        .sadd(deepga::cluster::RUNS, "other")
        .query(&mut con)
        .unwrap();
    let url = server.url();
    let mut w = command(
        &server,
        &["worker", "--redis", &url, "--threads", "2", "--quiet"],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let err = stderr_of(&mut w);
    let mut p = Procs(vec![w]);
    wait_for("the refusal", || {
        err.lock().unwrap().contains("not serving run other ")
    });
    // A run of this build on the same Redis, served to its end by the same worker.
    let dir = tempdir("mixed").join("run");
    master(&server, &dir, &o);
    assert_eq!(outcome(&local), outcome(&dir));
    assert!(p.0[0].try_wait().unwrap().is_none(), "the worker serves on");
    let text = err.lock().unwrap().clone();
    let lines: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("not serving run other "))
        .collect();
    assert_eq!(lines.len(), 1, "one warning for the run: {text}");
    assert!(
        lines[0].contains(&format!("deepga {version}"))
            && lines[0].contains(&format!("deepga {}", deepga::cluster::VERSION))
            && lines[0].contains("--allow-other-build"),
        "{text}"
    );
    assert!(!text.contains("error"), "{text}");
    // The refused run's job was never taken: it is still there for a matching worker.
    let pending: Vec<redis::Value> = redis::cmd("XPENDING")
        .arg(&keys.jobs)
        .arg(deepga::cluster::GROUP)
        .query(&mut con)
        .unwrap();
    let pending: u64 = redis::from_redis_value(pending[0].clone()).unwrap();
    assert_eq!(pending, 0, "no job of the refused run pending");
    let left: redis::streams::StreamReadReply = con
        .xread_options(
            &[&keys.jobs],
            &[">"],
            &redis::streams::StreamReadOptions::default().group(deepga::cluster::GROUP, "probe"),
        )
        .unwrap();
    assert_eq!(left.keys.len(), 1, "the job is still unread");
    assert_eq!(left.keys[0].ids.len(), 1);
}
