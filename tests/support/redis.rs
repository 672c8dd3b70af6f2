//! A private redis-server for integration tests (std only).
//!
//! Include it from a test file with
//!
//! ```ignore
//! #[path = "support/redis.rs"]
//! mod redis_support;
//! use redis_support::RedisServer;
//! ```
//!
//! Each [`RedisServer`] runs its own `redis-server` on a free loopback port, with no
//! persistence (`--save "" --appendonly no`), in a private temporary directory that
//! holds its config and log; Drop kills the process and removes the directory.
//! A password (and optionally an ACL user) is written to a config file of mode 0600,
//! never put on the command line. A missing `redis-server` makes the test FAIL
//! (panic "redis-server not found: run scripts/setup.sh"), it is never skipped.
//! `DEEPGA_REDIS_SERVER` may name another binary.
#![allow(dead_code)]

#[path = "private.rs"]
mod private;

use private::{private_temp_dir, write_private};

use std::fs;
use std::io::{self, BufRead, BufReader, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long `start`/`restart` wait for the server to answer PING.
pub const READY_TIMEOUT: Duration = Duration::from_secs(10);

/// A running redis-server on 127.0.0.1, killed on Drop.
/// `deepga ARGS` with the password of `server` in `DEEPGA_REDIS_PASSWORD` (none for an
/// open server), whatever the test's own environment holds.
pub fn command(server: &RedisServer, args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_deepga"));
    c.args(args).env_remove("DEEPGA_REDIS_PASSWORD_FILE");
    match server.password() {
        Some(pw) => c.env("DEEPGA_REDIS_PASSWORD", pw),
        None => c.env_remove("DEEPGA_REDIS_PASSWORD"),
    };
    c
}

pub struct RedisServer {
    port: u16,
    username: Option<String>,
    password: Option<String>,
    dir: PathBuf,
    child: Option<Child>,
}

impl RedisServer {
    /// A server without a password (the `default` user has every right).
    pub fn start() -> Self {
        Self::launch(None, None)
    }

    /// A server whose `default` user needs `password` (`requirepass` in the config file).
    /// Clients connect with `redis://:PASSWORD@127.0.0.1:PORT`, or AUTH PASSWORD.
    pub fn start_with_password(password: &str) -> Self {
        Self::launch(None, Some(password))
    }

    /// A server like the deployed one: the `default` user is off and `username`
    /// with `password` has every command on every key.
    /// Clients connect with `redis://USERNAME:PASSWORD@127.0.0.1:PORT`, or AUTH USERNAME PASSWORD.
    pub fn start_with_user(username: &str, password: &str) -> Self {
        Self::launch(Some(username), Some(password))
    }

    /// A password-protected server (as `start_with_password`) with a random password.
    pub fn start_with_random_password() -> Self {
        Self::start_with_password(&random_password())
    }

    /// The TCP port on 127.0.0.1.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The password, if the server has one.
    pub fn password(&self) -> Option<&str> {
        self.password.as_deref()
    }

    /// The ACL user, if the server was started with `start_with_user`.
    pub fn username(&self) -> Option<&str> {
        self.username.as_deref()
    }

    /// `redis://[USER@]127.0.0.1:PORT`: the URL without the password, as `--redis` takes it
    /// (the password then comes from DEEPGA_REDIS_PASSWORD or DEEPGA_REDIS_PASSWORD_FILE).
    pub fn url(&self) -> String {
        match &self.username {
            Some(user) => format!("redis://{}@127.0.0.1:{}", percent_encode(user), self.port),
            None => format!("redis://127.0.0.1:{}", self.port),
        }
    }

    /// The URL with the password in it (`redis://[USER]:PASSWORD@127.0.0.1:PORT`),
    /// or `url()` when the server has no password.
    pub fn url_with_password(&self) -> String {
        match &self.password {
            Some(pw) => format!(
                "redis://{}:{}@127.0.0.1:{}",
                self.username
                    .as_deref()
                    .map(percent_encode)
                    .unwrap_or_default(),
                percent_encode(pw),
                self.port
            ),
            None => self.url(),
        }
    }

    /// A file of mode 0600 that holds the password (no newline), for
    /// DEEPGA_REDIS_PASSWORD_FILE; `None` when the server has no password.
    pub fn password_file(&self) -> Option<PathBuf> {
        let pw = self.password.as_ref()?;
        let path = self.dir.join("password");
        if !path.exists() {
            write_private(&path, pw.as_bytes()).expect("write the password file");
        }
        Some(path)
    }

    /// The server's private directory (config, log, password file).
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The redis-server process id, while it runs.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// Whether the process is still running.
    pub fn is_running(&mut self) -> bool {
        match self.child.as_mut() {
            Some(child) => matches!(child.try_wait(), Ok(None)),
            None => false,
        }
    }

    /// Kills the server (an outage: clients see connection errors). Idempotent.
    pub fn stop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// Stops the server and starts a fresh one on the same port with the same
    /// credentials; all data is lost. Waits until it answers PING.
    pub fn restart(&mut self) {
        self.stop();
        // The port was ours a moment ago; another process may grab it in between
        // (then this panics with the server's log), but redis rebinds with SO_REUSEADDR.
        let deadline = Instant::now() + READY_TIMEOUT;
        loop {
            match self.spawn_and_wait() {
                Ok(()) => return,
                Err(e) if e.addr_in_use && Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(100))
                }
                Err(e) => panic!(
                    "redis-server restart on port {} failed: {}",
                    self.port, e.msg
                ),
            }
        }
    }

    /// The last lines of the server's log.
    pub fn log_tail(&self) -> String {
        let log = fs::read_to_string(self.dir.join("redis.log")).unwrap_or_default();
        let lines: Vec<&str> = log.lines().collect();
        lines[lines.len().saturating_sub(20)..].join("\n")
    }

    fn launch(username: Option<&str>, password: Option<&str>) -> Self {
        if let Some(pw) = password {
            assert!(
                !pw.is_empty()
                    && pw
                        .bytes()
                        .all(|b| b.is_ascii_graphic() && b != b'"' && b != b'\\'),
                "test passwords must be non-empty printable ASCII without quotes or backslashes"
            );
        }
        if let Some(user) = username {
            assert!(
                !user.is_empty()
                    && user
                        .bytes()
                        .all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b)),
                "test usernames must be [A-Za-z0-9_.-]+"
            );
            assert!(password.is_some(), "an ACL user needs a password");
        }
        let dir = private_temp_dir("deepga-redis-test", 0o700);
        let mut server = RedisServer {
            port: 0,
            username: username.map(str::to_owned),
            password: password.map(str::to_owned),
            dir,
            child: None,
        };
        server.write_config();
        // A free port may be taken by someone else before redis binds it: try a few.
        let mut last = String::new();
        for _ in 0..5 {
            server.port = free_port();
            match server.spawn_and_wait() {
                Ok(()) => return server,
                Err(e) if e.addr_in_use => last = e.msg,
                Err(e) => panic!("{}", e.msg),
            }
        }
        panic!("redis-server could not bind a free port: {last}");
    }

    /// The secrets live in this file (mode 0600); the rest goes on the command line.
    fn write_config(&self) {
        let mut conf = String::from("# deepga test server\n");
        conf.push_str(&format!(
            "logfile \"{}\"\n",
            self.dir.join("redis.log").display()
        ));
        match (&self.username, &self.password) {
            (Some(user), Some(pw)) => {
                conf.push_str("user default off resetkeys resetchannels -@all\n");
                conf.push_str(&format!("user {user} on >{pw} ~* &* +@all\n"));
            }
            (None, Some(pw)) => conf.push_str(&format!("requirepass \"{pw}\"\n")),
            _ => {}
        }
        write_private(&self.dir.join("redis.conf"), conf.as_bytes()).expect("write redis.conf");
    }

    fn spawn_and_wait(&mut self) -> Result<(), StartError> {
        let bin = std::env::var_os("DEEPGA_REDIS_SERVER").unwrap_or_else(|| "redis-server".into());
        let _ = fs::remove_file(self.dir.join("redis.log"));
        let spawned = Command::new(&bin)
            .arg(self.dir.join("redis.conf"))
            .args(["--port", &self.port.to_string(), "--bind", "127.0.0.1"])
            .args(["--save", "", "--appendonly", "no", "--daemonize", "no"])
            .arg("--dir")
            .arg(&self.dir)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn();
        let child = match spawned {
            Ok(child) => child,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                panic!("redis-server not found: run scripts/setup.sh (tried to run {bin:?})")
            }
            Err(e) => panic!("could not run {bin:?}: {e}"),
        };
        self.child = Some(child);
        let deadline = Instant::now() + READY_TIMEOUT;
        loop {
            if let Some(status) = self
                .child
                .as_mut()
                .and_then(|c| c.try_wait().ok().flatten())
            {
                self.child = None;
                let log = self.log_tail();
                return Err(StartError {
                    addr_in_use: log.contains("Address already in use"),
                    msg: format!(
                        "redis-server on port {} exited at start ({status}); its log:\n{log}",
                        self.port
                    ),
                });
            }
            match self.ping() {
                Ok(()) => return Ok(()),
                Err(e) if Instant::now() >= deadline => {
                    self.stop();
                    panic!(
                        "redis-server on port {} did not answer PING within {:?} ({e}); its log:\n{}",
                        self.port,
                        READY_TIMEOUT,
                        self.log_tail()
                    );
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    /// A raw RESP PING (after AUTH when there is a password); Ok on `+PONG`.
    pub fn ping(&self) -> io::Result<()> {
        let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, self.port));
        let stream = TcpStream::connect_timeout(&addr, Duration::from_millis(500))?;
        stream.set_read_timeout(Some(Duration::from_secs(2)))?;
        stream.set_write_timeout(Some(Duration::from_secs(2)))?;
        let mut reader = BufReader::new(stream.try_clone()?);
        let mut writer = stream;
        if let Some(pw) = &self.password {
            let mut auth = vec!["AUTH"];
            if let Some(user) = &self.username {
                auth.push(user);
            }
            auth.push(pw);
            writer.write_all(&resp_command(&auth))?;
            let reply = read_line(&mut reader)?;
            if reply != "+OK" {
                // Not ours yet (another server grabbed the port?): retried until READY_TIMEOUT.
                return Err(io::Error::other(format!("AUTH answered {reply:?}")));
            }
        }
        writer.write_all(&resp_command(&["PING"]))?;
        let reply = read_line(&mut reader)?;
        if reply == "+PONG" {
            Ok(())
        } else {
            Err(io::Error::other(format!("PING answered {reply:?}")))
        }
    }
}

impl Drop for RedisServer {
    fn drop(&mut self) {
        self.stop();
        let _ = fs::remove_dir_all(&self.dir);
    }
}

struct StartError {
    addr_in_use: bool,
    msg: String,
}

/// A port that was free on 127.0.0.1 a moment ago.
pub fn free_port() -> u16 {
    let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).expect("bind 127.0.0.1:0");
    listener.local_addr().expect("local_addr").port()
}

/// 32 random hex digits from /dev/urandom.
pub fn random_password() -> String {
    use std::io::Read;
    let mut buf = [0u8; 16];
    fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut buf))
        .expect("read /dev/urandom");
    buf.iter().map(|b| format!("{b:02x}")).collect()
}

fn resp_command(args: &[&str]) -> Vec<u8> {
    let mut out = format!("*{}\r\n", args.len()).into_bytes();
    for a in args {
        out.extend_from_slice(format!("${}\r\n", a.len()).as_bytes());
        out.extend_from_slice(a.as_bytes());
        out.extend_from_slice(b"\r\n");
    }
    out
}

fn read_line(reader: &mut impl BufRead) -> io::Result<String> {
    let mut line = String::new();
    if reader.read_line(&mut line)? == 0 {
        return Err(io::Error::new(
            io::ErrorKind::UnexpectedEof,
            "connection closed",
        ));
    }
    Ok(line.trim_end_matches(['\r', '\n']).to_owned())
}

fn percent_encode(s: &str) -> String {
    s.bytes()
        .map(|b| {
            if b.is_ascii_alphanumeric() || b"-._~".contains(&b) {
                (b as char).to_string()
            } else {
                format!("%{b:02X}")
            }
        })
        .collect()
}
