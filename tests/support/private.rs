//! Private files and folders for the test services' secrets (a Redis password, a munge
//! key): included by `redis.rs` and `slurm.rs` (std only).
#![allow(dead_code)]

use std::fs;
use std::io::{self, Write};
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

static NEXT_ID: AtomicUsize = AtomicUsize::new(0);

/// Writes `contents` to `path`, made with mode 0600 (an existing file is truncated and
/// keeps its mode).
pub fn write_private(path: &Path, contents: &[u8]) -> io::Result<()> {
    let mut f = fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)?;
    f.write_all(contents)
}

/// A new folder `<prefix>-<pid>-<n>-<nanos>` of `mode` under the system's temporary
/// folder, never one that existed before.
pub fn private_temp_dir(prefix: &str, mode: u32) -> PathBuf {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let base = std::env::temp_dir();
    for attempt in 0..100u32 {
        let dir = base.join(format!(
            "{prefix}-{}-{}-{}",
            std::process::id(),
            NEXT_ID.fetch_add(1, Ordering::Relaxed),
            nanos.wrapping_add(attempt)
        ));
        match fs::DirBuilder::new().mode(mode).create(&dir) {
            Ok(()) => return dir,
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => panic!("create {}: {e}", dir.display()),
        }
    }
    panic!(
        "could not create a temporary directory under {}",
        base.display()
    );
}
