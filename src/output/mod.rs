//! Everything deepga writes goes through here: atomic writes (a reader, or a run
//! resumed after SIGKILL, sees the old file or the new one, never half), never-overwrite
//! writes, fresh folders, appended log lines, UTC timestamps; [`images`] encodes PNG and
//! GIF pictures.
use std::io::Write;

pub mod images;
use std::path::{Path, PathBuf};

/// Errors writing output files.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    #[error("cannot write {}: {source} (choose a writable folder with --out)", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{} already exists: nothing was overwritten (remove it or choose another --out)", .0.display())]
    Exists(PathBuf),
    #[error("cannot read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {msg}", path.display())]
    Encode { path: PathBuf, msg: String },
    #[error("{} is being written by another deepga process ({holder}): wait for it to end or stop it (its lock ends with the process)", path.display())]
    Locked { path: PathBuf, holder: String },
}

/// The file whose lock marks a folder's one writer ([`FolderLock`]).
pub const LOCK_FILE: &str = ".lock";

/// An exclusive lock on a folder, held while this value lives: `flock` on the folder's
/// [`LOCK_FILE`] (through `std::fs::File::try_lock`), so the kernel releases it when
/// the process ends, however it ends: a SIGKILL never leaves a stale lock. The file
/// holds the holder's pid and host for the message a second process gets. `flock` is
/// per machine on most network file systems: two hosts sharing a results folder over
/// NFS may both take it (a cluster has one master per run, so this does not arise).
#[derive(Debug)]
pub struct FolderLock {
    _file: std::fs::File,
}

impl FolderLock {
    /// Takes the lock of `dir` (which must exist), or fails with [`FileError::Locked`]
    /// naming the holder.
    pub fn acquire(dir: &Path) -> Result<Self, FileError> {
        let path = dir.join(LOCK_FILE);
        let err = |source| FileError::Write {
            path: path.clone(),
            source,
        };
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(err)?;
        match file.try_lock() {
            Ok(()) => {
                file.set_len(0).map_err(err)?;
                writeln!(file, "pid {} on {}", std::process::id(), hostname()).map_err(err)?;
                Ok(Self { _file: file })
            }
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(&path).unwrap_or_default();
                let holder = holder.trim();
                Err(FileError::Locked {
                    path: dir.to_path_buf(),
                    holder: if holder.is_empty() {
                        "a process starting up".into()
                    } else {
                        holder.to_string()
                    },
                })
            }
            Err(std::fs::TryLockError::Error(e)) => Err(err(e)),
        }
    }

    /// Whether another process holds the lock of `dir` now (`None` if it does not).
    pub fn holder(dir: &Path) -> Option<String> {
        if !dir.join(LOCK_FILE).is_file() {
            return None;
        }
        match Self::acquire(dir) {
            Err(FileError::Locked { holder, .. }) => Some(holder),
            _ => None,
        }
    }
}

/// This machine's host name (for messages), or `unknown-host`.
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .ok()
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown-host".into())
}

/// A temporary name beside `path`, unique to this process and call.
fn temp_path(path: &Path) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNT: AtomicU64 = AtomicU64::new(0);
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(
        ".{}.{}.tmp",
        std::process::id(),
        COUNT.fetch_add(1, Ordering::Relaxed)
    ));
    path.with_file_name(name)
}

/// Whether `name` is a temporary name of [`temp_path`] (`<file>.<pid>.<n>.tmp`).
fn is_temp_name(name: &str) -> Option<u32> {
    let rest = name.strip_suffix(".tmp")?;
    let mut parts = rest.rsplitn(3, '.');
    let n = parts.next()?;
    let pid = parts.next()?;
    let file = parts.next()?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    (digits(n) && digits(pid) && !file.is_empty())
        .then(|| pid.parse().ok())
        .flatten()
}

/// Removes the temporary files a killed process left in `dir` (not recursive): a
/// process killed inside [`write_atomic`] leaves its `<file>.<pid>.<n>.tmp` behind, and
/// a resumed run calls this so its folder holds only what an uninterrupted run writes.
/// Files of this process are kept. Returns how many were removed.
pub fn remove_stale_temps(dir: &Path) -> Result<usize, FileError> {
    let read_err = |source| FileError::Read {
        path: dir.to_path_buf(),
        source,
    };
    let mut removed = 0;
    for entry in std::fs::read_dir(dir).map_err(read_err)? {
        let path = entry.map_err(read_err)?.path();
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        let stale = is_temp_name(name).is_some_and(|pid| pid != std::process::id());
        if stale && path.is_file() {
            std::fs::remove_file(&path).map_err(|source| FileError::Write {
                path: path.clone(),
                source,
            })?;
            removed += 1;
        }
    }
    Ok(removed)
}

fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut f = std::fs::File::create(path)?;
    f.write_all(bytes)?;
    f.sync_all()
}

/// Writes `bytes` to `path` through a temporary file, fsync and a rename, so a reader
/// (or a resumed run after SIGKILL) sees either the old file or the new one, never half.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let err = |source| FileError::Write {
        path: path.to_path_buf(),
        source,
    };
    let tmp = temp_path(path);
    if let Err(e) = write_synced(&tmp, bytes) {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(e));
    }
    std::fs::rename(&tmp, path).map_err(err)
}

/// Writes a new file, refusing to replace an existing one: the bytes go to a temporary
/// file, which is then hard-linked to `path` (the link fails if `path` exists, so two
/// writers racing for one name never overwrite each other) and removed.
pub fn write_new(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    if path.exists() {
        return Err(FileError::Exists(path.to_path_buf()));
    }
    let tmp = temp_path(path);
    write_synced(&tmp, bytes).map_err(|source| FileError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    let placed = match std::fs::hard_link(&tmp, path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists || path.exists() => {
            Err(FileError::Exists(path.to_path_buf()))
        }
        // A filesystem without hard links: rename, after the check above.
        Err(_) => std::fs::rename(&tmp, path).map_err(|source| FileError::Write {
            path: path.to_path_buf(),
            source,
        }),
    };
    let _ = std::fs::remove_file(&tmp);
    placed
}

/// Appends one line to an existing file and syncs it.
pub fn append_line(path: &Path, line: &str) -> Result<(), FileError> {
    let err = |source| FileError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(err)?;
    writeln!(f, "{line}").map_err(err)?;
    f.sync_data().map_err(err)
}

/// Creates a fresh folder (its parents too); refuses an existing one.
pub fn create_new_dir(path: &Path) -> Result<(), FileError> {
    if path.exists() {
        return Err(FileError::Exists(path.to_path_buf()));
    }
    std::fs::create_dir_all(path).map_err(|source| FileError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a whole file as text.
pub fn read_text(path: &Path) -> Result<String, FileError> {
    std::fs::read_to_string(path).map_err(|source| FileError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// UTC time as `YYYYmmdd-HHMMSS`.
pub fn timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil-from-days (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_has_one_writer_until_its_lock_is_dropped() {
        let dir = std::env::temp_dir().join(format!("deepga-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(FolderLock::holder(&dir), None);
        let lock = FolderLock::acquire(&dir).unwrap();
        // A second open file description conflicts even within one process.
        let e = FolderLock::acquire(&dir).unwrap_err();
        let line = e.to_string();
        assert!(
            line.contains(&format!("pid {}", std::process::id())),
            "{line}"
        );
        assert!(matches!(e, FileError::Locked { .. }));
        assert!(FolderLock::holder(&dir).is_some());
        drop(lock);
        assert_eq!(FolderLock::holder(&dir), None);
        FolderLock::acquire(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn only_temporary_names_of_other_processes_are_removed() {
        let dir = std::env::temp_dir().join(format!("deepga-stale-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let keep = [
            "gen_00001.json".to_string(),
            "notes.tmp".to_string(),
            "gen.x.1.tmp".to_string(),
            format!("gen_00002.json.{}.0.tmp", std::process::id()),
        ];
        for name in &keep {
            std::fs::write(dir.join(name), b"k").unwrap();
        }
        // What a process killed inside `write_atomic` leaves.
        let other = std::process::id().wrapping_add(1);
        std::fs::write(dir.join(format!("gen_00001.json.{other}.3.tmp")), b"s").unwrap();
        write_atomic(&dir.join("checkpoint.json"), b"{}").unwrap();
        assert_eq!(remove_stale_temps(&dir).unwrap(), 1);
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        let mut want: Vec<String> = keep.to_vec();
        want.push("checkpoint.json".into());
        want.sort();
        assert_eq!(left, want);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
