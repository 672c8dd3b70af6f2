//! The deep GA on a Redis cluster: real `redis-server` processes, real `deepga worker`
//! processes, and a distributed run that equals the local one bit for bit through
//! worker and master kills and a Redis restart.
#[path = "support/redis.rs"]
mod redis_support;

use deepga::config::{Config, DEFAULT_CONFIG};
use deepga::ga::run::{train, RunOptions};
use redis_support::RedisServer;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_deepga");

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

fn tempdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("deepga-cluster-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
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

/// What must be equal: the log without its timing columns, every generation's elite
/// seed chain, the final evaluation's scores.
fn outcome(dir: &Path) -> (Vec<String>, Vec<Vec<u64>>, serde_json::Value) {
    let log = std::fs::read_to_string(dir.join("log.csv"))
        .unwrap()
        .lines()
        .map(|l| l.split(',').take(8).collect::<Vec<_>>().join(","))
        .collect();
    let mut elites: Vec<PathBuf> = std::fs::read_dir(dir.join("elites"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    elites.sort();
    let seeds = elites
        .iter()
        .map(|p| {
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
            serde_json::from_value(v["genome"]["seeds"].clone()).unwrap()
        })
        .collect();
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    (log, seeds, eval["scores"].clone())
}

/// Child processes killed on drop.
struct Procs(Vec<Child>);

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn command(server: &RedisServer, args: &[&str]) -> Command {
    let mut c = Command::new(BIN);
    c.args(args).env_remove("DEEPGA_REDIS_PASSWORD_FILE");
    match server.password() {
        Some(pw) => c.env("DEEPGA_REDIS_PASSWORD", pw),
        None => c.env_remove("DEEPGA_REDIS_PASSWORD"),
    };
    c
}

fn worker(server: &RedisServer, name: &str) -> Child {
    command(
        server,
        &[
            "worker",
            "--redis",
            &server.url(),
            "--threads",
            "1",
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

#[test]
fn a_master_killed_mid_generation_resumes_to_the_same_run() {
    let o = tiny(600, 4);
    let local = local_run(&o, "localmaster");
    let server = RedisServer::start_with_user("deepga", &redis_support::random_password());
    let _w = Procs(vec![worker(&server, "w1"), worker(&server, "w2")]);
    let dir = tempdir("distmaster").join("run");
    let url = server.url();
    let d = dir.display().to_string();
    let mut m = Procs(vec![command(&server, &master_args(&url, &d, &o))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()]);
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

#[test]
fn workers_refuse_other_builds_and_config_hashes() {
    use redis::Commands;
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
    let _: () = con
        .set(deepga::cluster::RUN_KEY, serde_json::to_vec(&run).unwrap())
        .unwrap();
    let err = worker_error(&server, None);
    assert!(
        err.contains(&format!("deepga {other}")) && err.contains("same sources"),
        "{err}"
    );
    // --allow-other-build does not cover libtorch's convolutions (the default config's)...
    let err = worker_error_with(&server, None, &["--allow-other-build"]);
    assert!(err.contains("libtorch's convolutions"), "{err}");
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
    let _: () = con
        .set(
            deepga::cluster::RUN_KEY,
            serde_json::to_vec(&direct_run).unwrap(),
        )
        .unwrap();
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
    let _: () = con
        .set(deepga::cluster::RUN_KEY, serde_json::to_vec(&run).unwrap())
        .unwrap();
    let job = deepga::cluster::JobMsg {
        version: deepga::cluster::VERSION.into(),
        session: "s1".into(),
        config_hash: "0123456789abcdef".into(),
        generation: 0,
        phase: deepga::eval::Phase::Train,
        pool_key: "deepga:pool:s1:0:train".into(),
        sigma: 0.002,
        index: 0,
        job: deepga::eval::Job {
            recipe: deepga::genome::Recipe::Init(1),
            episode_seeds: vec![1],
            frame_cap: 100,
        },
    };
    let _: String = con
        .xadd(
            deepga::cluster::JOBS,
            "*",
            &[("job", serde_json::to_vec(&job).unwrap())],
        )
        .unwrap();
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
