//! Which build made a result, on which machine: the build identity stamped by `build.rs`
//! (`deepga --version`), the CPU and the kernels deepga picks on it, and the
//! `provenance.json` every run folder keeps, one entry per process that wrote to it
//! (the first start and every resume), so a run resumed by another build or on another
//! CPU type says so.
//!
//! The docs tie bit-identity to "the same binary and CPU type" (libtorch's
//! convolutions) or to the same sources on every CPU (`net.conv_impl = "direct"`): these
//! are the facts to check that against.
use crate::output::{hostname, read_text, write_atomic, FileError};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// 16 hex digits over the sources, `Cargo.lock`, rustc, target, baseline features and
/// profile (not the commit: see `build.rs`). Masters and workers compare it.
pub const BUILD_ID: &str = env!("DEEPGA_BUILD_ID");
/// The git commit the build was made from (`unknown` without git).
pub const COMMIT: &str = env!("DEEPGA_BUILD_COMMIT");
/// `clean`, `dirty` (tracked files differ from [`COMMIT`]) or `unknown`.
pub const DIRTY: &str = env!("DEEPGA_BUILD_DIRTY");
/// 16 hex digits of MD5 over `Cargo.lock`.
pub const CARGO_LOCK: &str = env!("DEEPGA_BUILD_LOCK");
/// `rustc -V` of the compiler.
pub const RUSTC: &str = env!("DEEPGA_BUILD_RUSTC");
/// The target triple.
pub const TARGET: &str = env!("DEEPGA_BUILD_TARGET");
/// The target's compile-time features (the SIMD kernels are chosen at run time).
pub const TARGET_FEATURES: &str = env!("DEEPGA_BUILD_FEATURES");
/// The file a run folder records its builds and machines in.
pub const PROVENANCE_FILE: &str = "provenance.json";

/// `deepga --version`'s long text: the version, the build id and its parts.
pub fn long_version() -> String {
    format!(
        "{} (build {BUILD_ID})\ncommit {COMMIT} ({DIRTY})\nCargo.lock {CARGO_LOCK}\n{RUSTC}\ntarget {TARGET} [{TARGET_FEATURES}]\ncpu {}\nkernels {}",
        env!("CARGO_PKG_VERSION"),
        cpu_model(),
        kernels()
    )
}

/// The CPU's model name from `/proc/cpuinfo`, or `unknown`.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// The SIMD kernels deepga picks on this CPU (chosen at run time, the same for the
/// whole process).
pub fn kernels() -> &'static str {
    // The kernels' own detection (crate::nn::cpu_features), so this names what they run.
    let f = crate::nn::cpu_features();
    if f.avx512f {
        "AVX-512F (batched fc: pairs kernel; direct convolutions: 16 lanes)"
    } else if f.avx2_fma() {
        "AVX2 + FMA, no AVX-512 (batched fc: 4 x 3 tiles; direct convolutions: 8 lanes)"
    } else if cfg!(target_arch = "x86_64") {
        "no AVX2 + FMA: the portable kernels (software fma, slow)"
    } else {
        "not x86-64: the portable kernels"
    }
}

/// One process that wrote to a run folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Session {
    /// What it did: `train`, `resume`, `rc evolve`, ...
    pub command: String,
    /// UTC start, `YYYYmmdd-HHMMSS`.
    pub started: String,
    pub version: String,
    pub build_id: String,
    pub commit: String,
    pub dirty: String,
    pub cargo_lock: String,
    pub rustc: String,
    pub target: String,
    pub target_features: String,
    pub host: String,
    pub cpu: String,
    pub kernels: String,
    /// Logical CPUs of the host.
    pub logical_cpus: usize,
}

impl Session {
    /// This process, doing `command`.
    pub fn now(command: &str) -> Self {
        Self {
            command: command.into(),
            started: crate::output::timestamp(),
            version: env!("CARGO_PKG_VERSION").into(),
            build_id: BUILD_ID.into(),
            commit: COMMIT.into(),
            dirty: DIRTY.into(),
            cargo_lock: CARGO_LOCK.into(),
            rustc: RUSTC.into(),
            target: TARGET.into(),
            target_features: TARGET_FEATURES.into(),
            host: hostname(),
            cpu: cpu_model(),
            kernels: kernels().into(),
            logical_cpus: std::thread::available_parallelism().map_or(0, |n| n.get()),
        }
    }
}

/// A run folder's `provenance.json`: every session, oldest first.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub sessions: Vec<Session>,
}

/// Adds this process, doing `command`, to `dir`'s `provenance.json` (written
/// atomically; a malformed or missing file starts a new list, keeping nothing else of
/// the run at risk). Call it while holding the folder's lock.
pub fn record(dir: &Path, command: &str) -> Result<(), FileError> {
    let path = dir.join(PROVENANCE_FILE);
    let mut p: Provenance = read_text(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    p.sessions.push(Session::now(command));
    let text = serde_json::to_string_pretty(&p).map_err(|e| FileError::Encode {
        path: path.clone(),
        msg: e.to_string(),
    })?;
    write_atomic(&path, format!("{text}\n").as_bytes())
}
