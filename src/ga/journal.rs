//! The generation's journal (`journal.jsonl` in the run folder): every job of the
//! batches in flight, written as it finishes, so a run stopped mid-generation (SIGKILL, a
//! lost node, a second Ctrl-C) plays only the jobs it had not finished when it resumes.
//! A generation of the chapter-7 Large net at population 1000 plays 9 M frames, an hour
//! on a 2-core laptop: the checkpoint alone (written between generations) would lose it
//! all.
//!
//! Why this is safe: a batch is a pure function of the checkpointed state (seeds are
//! counter-based), and a job's episodes are a pure function of the job and the batch's
//! pool (the same bits on any thread, lockstep width or worker). A record names its batch
//! by the FNV-1a hash of the batch's JSON ([`batch_key`]: generation, phase, sigma, pool,
//! dense hashes, noise table, every job), so a record is only ever used for the batch
//! that made it. Episodes travel as JSON, as they do between a cluster's workers and its
//! master (`serde_json` with `float_roundtrip`: the same bits back).
//!
//! Cost: one JSON line per job, buffered and handed to the OS at most once a second
//! ([`FLUSH_EVERY`]) and without fsync: a SIGKILL keeps what was handed over (the page
//! cache survives the process), so at most a second of jobs is played again; a torn last
//! line is skipped when read. The checkpoint that covers the generation removes the file.
//! The evolution strategies' update sums (a second or two) and the final evaluation are
//! not journaled.
use crate::eval::{Batch, Episode, JobTime, Phase};
use crate::output::FileError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The journal's file in a run folder.
pub const JOURNAL_FILE: &str = "journal.jsonl";

/// Longest time a finished job waits in the buffer before it is handed to the OS.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// One finished (part of a) job: the batch it belongs to (its key, and for a reader its
/// generation and phase), when and by whom it was played (`time.of_job` and
/// `time.first_episode` place its episodes in the batch's job), and the episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub batch: String,
    pub generation: u64,
    pub phase: Phase,
    pub time: JobTime,
    pub episodes: Vec<Episode>,
}

/// A batch as the journal names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BatchTag {
    /// FNV-1a of the batch's JSON, in hex.
    pub key: String,
    pub generation: u64,
    pub phase: Phase,
}

impl BatchTag {
    pub fn of(batch: &Batch) -> Self {
        let bytes = serde_json::to_vec(batch).unwrap_or_default();
        Self {
            key: format!("{:016x}", crate::seed::fnv1a(&bytes)),
            generation: batch.generation,
            phase: batch.phase,
        }
    }
}

/// What a journal holds of one generation, for `deepga status`: the jobs (parts)
/// played, their frames, and the first start and last end among them (Unix seconds).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Progress {
    pub jobs: usize,
    pub frames: u64,
    pub start: f64,
    pub end: f64,
}

/// A batch's jobs the journal holds whole: each job's episodes in order and the parts
/// they were played in (for `jobs.csv`).
pub type Played = BTreeMap<usize, (Vec<Episode>, Vec<Record>)>;

struct Writer {
    file: std::io::BufWriter<std::fs::File>,
    flushed: Instant,
}

/// The journal of one run folder: the records read at the start (a resumed run's) and
/// the file new records are appended to.
pub struct Journal {
    path: PathBuf,
    read: Vec<Record>,
    writer: Mutex<Option<Writer>>,
    /// The first write error, reported after the batch ([`Journal::check`]).
    failed: Mutex<Option<std::io::Error>>,
}

impl Journal {
    /// The journal of `dir`: the records of the file if there is one (lines that do not
    /// parse, as a torn last line, are skipped).
    pub fn open(dir: &Path) -> Result<Self, FileError> {
        let path = dir.join(JOURNAL_FILE);
        let read = match std::fs::read(&path) {
            Ok(bytes) => bytes
                .split(|b| *b == b'\n')
                .filter_map(|l| serde_json::from_slice::<Record>(l).ok())
                .collect(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(source) => return Err(FileError::Read { path, source }),
        };
        Ok(Self {
            path,
            read,
            writer: Mutex::new(None),
            failed: Mutex::new(None),
        })
    }

    /// The jobs of `batch` (named `key`) that the records read hold whole. A job's parts
    /// are taken in episode order, each starting where the last ended (a cluster that
    /// split the job differently on another attempt gives parts that overlap: those are
    /// passed over); a job whose parts do not cover its episodes exactly is played
    /// again.
    pub fn played(&self, tag: &BatchTag, batch: &Batch) -> Played {
        let mut parts: BTreeMap<usize, Vec<&Record>> = BTreeMap::new();
        for r in self.read.iter().filter(|r| r.batch == tag.key) {
            parts.entry(r.time.of_job).or_default().push(r);
        }
        let mut out = Played::new();
        for (job, mut rs) in parts {
            let Some(want) = batch.jobs.get(job).map(|j| j.episode_seeds.len()) else {
                continue;
            };
            rs.sort_by_key(|r| (r.time.first_episode, std::cmp::Reverse(r.episodes.len())));
            let (mut episodes, mut used) = (Vec::new(), Vec::new());
            for r in rs {
                if r.time.first_episode == episodes.len() && !r.episodes.is_empty() {
                    episodes.extend(r.episodes.iter().cloned());
                    used.push(r.clone());
                }
            }
            if episodes.len() == want && want > 0 {
                out.insert(job, (episodes, used));
            }
        }
        out
    }

    /// What the records read hold of generation `g` (a journal left by a kill between a
    /// checkpoint and its removal holds the generation before: not counted).
    pub fn progress(&self, g: u64) -> Progress {
        let mut p = Progress {
            start: f64::INFINITY,
            end: f64::NEG_INFINITY,
            ..Progress::default()
        };
        for r in self.read.iter().filter(|r| r.generation == g) {
            p.jobs += 1;
            p.frames += r.episodes.iter().map(|e| e.frames).sum::<u64>();
            p.start = p.start.min(r.time.start);
            p.end = p.end.max(r.time.end);
        }
        if p.jobs == 0 {
            return Progress::default();
        }
        p
    }

    /// Appends a finished job of batch `tag`. A failure to write is kept for
    /// [`Journal::check`] (the run then stops after the batch rather than run on with a
    /// journal that would not cover it).
    pub fn record(&self, tag: &BatchTag, time: &JobTime, episodes: &[Episode]) {
        let rec = Record {
            batch: tag.key.clone(),
            generation: tag.generation,
            phase: tag.phase,
            time: time.clone(),
            episodes: episodes.to_vec(),
        };
        let Ok(mut line) = serde_json::to_vec(&rec) else {
            return;
        };
        line.push(b'\n');
        let Ok(mut w) = self.writer.lock() else {
            return;
        };
        let r = (|| -> std::io::Result<()> {
            if w.is_none() {
                let file = std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(&self.path)?;
                *w = Some(Writer {
                    file: std::io::BufWriter::with_capacity(1 << 16, file),
                    flushed: Instant::now(),
                });
            }
            let writer = w.as_mut().expect("opened above");
            writer.file.write_all(&line)?;
            if writer.flushed.elapsed() >= FLUSH_EVERY {
                writer.file.flush()?;
                writer.flushed = Instant::now();
            }
            Ok(())
        })();
        if let Err(e) = r {
            if let Ok(mut f) = self.failed.lock() {
                f.get_or_insert(e);
            }
        }
    }

    /// Hands the buffered records to the OS and reports the first write error, if any.
    pub fn check(&self) -> Result<(), FileError> {
        let err = |source| FileError::Write {
            path: self.path.clone(),
            source,
        };
        if let Some(e) = self.failed.lock().ok().and_then(|mut f| f.take()) {
            return Err(err(e));
        }
        if let Ok(mut w) = self.writer.lock() {
            if let Some(writer) = w.as_mut() {
                writer.file.flush().map_err(err)?;
                writer.flushed = Instant::now();
            }
        }
        Ok(())
    }

    /// Forgets every record and removes the file: called once a checkpoint covers the
    /// generation.
    pub fn clear(&mut self) -> Result<(), FileError> {
        self.read.clear();
        if let Ok(mut w) = self.writer.lock() {
            *w = None;
        }
        match std::fs::remove_file(&self.path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(source) => Err(FileError::Write {
                path: self.path.clone(),
                source,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::Job;
    use crate::genome::{Genome, Recipe};

    fn batch(episodes: usize) -> Batch {
        let job = |s: u64| Job {
            recipe: Recipe::Cached(0),
            episode_seeds: (0..episodes as u64).map(|e| s * 100 + e).collect(),
            frame_cap: 0,
            behaviour: false,
        };
        Batch::of_chains(
            3,
            Phase::Validate,
            0.002,
            vec![Genome { seeds: vec![7] }],
            vec![job(1), job(2), job(3)],
        )
    }

    fn time(of_job: usize, first_episode: usize) -> JobTime {
        JobTime {
            job: 0,
            worker: "w/0".into(),
            start: 1.0,
            end: 2.0,
            of_job,
            first_episode,
        }
    }

    fn ep(ret: f64) -> Episode {
        Episode {
            ret,
            frames: 4,
            steps: 1,
            bc: Vec::new(),
        }
    }

    fn tempdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("deepga-journal-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn whole_jobs_come_back_with_their_bits_and_partial_ones_do_not() {
        let dir = tempdir("whole");
        let b = batch(4);
        let key = BatchTag::of(&b);
        let j = Journal::open(&dir).unwrap();
        // Job 0 whole; job 1 in two parts of a split, out of order; job 2 half played.
        j.record(&key, &time(0, 0), &[ep(0.1), ep(0.2), ep(1e-300), ep(-3.5)]);
        j.record(&key, &time(1, 2), &[ep(5.0), ep(6.0)]);
        j.record(&key, &time(1, 0), &[ep(f64::MAX), ep(4.0)]);
        j.record(&key, &time(2, 0), &[ep(9.0), ep(9.5)]);
        // Another batch's record is never used.
        let stranger = BatchTag {
            key: "0123456789abcdef".into(),
            ..key.clone()
        };
        j.record(&stranger, &time(2, 2), &[ep(1.0), ep(1.0)]);
        j.check().unwrap();
        // A torn last line (a kill inside a write) is skipped.
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(dir.join(JOURNAL_FILE))
            .unwrap();
        f.write_all(br#"{"batch":""#).unwrap();
        drop(f);
        let j = Journal::open(&dir).unwrap();
        let played = j.played(&key, &b);
        assert_eq!(played.keys().copied().collect::<Vec<_>>(), vec![0, 1]);
        let rets = |job: usize| played[&job].0.iter().map(|e| e.ret).collect::<Vec<_>>();
        assert_eq!(rets(0), vec![0.1, 0.2, 1e-300, -3.5]);
        assert_eq!(rets(1), vec![f64::MAX, 4.0, 5.0, 6.0]);
        assert_eq!(played[&1].1.len(), 2, "both parts, for jobs.csv");
        // A batch that differs in anything (here one seed) has another key.
        let mut other = b.clone();
        other.jobs[0].episode_seeds[0] += 1;
        assert_ne!(BatchTag::of(&other), key);
        assert!(j.played(&BatchTag::of(&other), &other).is_empty());
        // Generation 3's progress: every record of it (the stranger's too), none of 2's.
        let p = j.progress(3);
        assert_eq!((p.jobs, p.frames, p.start, p.end), (5, 4 * 12, 1.0, 2.0));
        assert_eq!(j.progress(2), Progress::default());
    }

    #[test]
    fn overlapping_parts_of_two_attempts_are_passed_over() {
        let dir = tempdir("overlap");
        let b = batch(4);
        let key = BatchTag::of(&b);
        let j = Journal::open(&dir).unwrap();
        // Attempt 1 split job 0 into halves and finished the first; attempt 2 split it
        // into quarters and finished the last three.
        j.record(&key, &time(0, 0), &[ep(1.0), ep(2.0)]);
        j.record(&key, &time(0, 1), &[ep(2.0)]);
        j.record(&key, &time(0, 2), &[ep(3.0)]);
        j.record(&key, &time(0, 3), &[ep(4.0)]);
        j.check().unwrap();
        let played = Journal::open(&dir).unwrap().played(&key, &b);
        let rets: Vec<f64> = played[&0].0.iter().map(|e| e.ret).collect();
        assert_eq!(rets, vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(played[&0].1.len(), 3);
    }

    #[test]
    fn clear_removes_the_file() {
        let dir = tempdir("clear");
        let b = batch(1);
        let key = BatchTag::of(&b);
        let mut j = Journal::open(&dir).unwrap();
        j.record(&key, &time(0, 0), &[ep(1.0)]);
        j.check().unwrap();
        assert!(dir.join(JOURNAL_FILE).is_file());
        j.clear().unwrap();
        assert!(!dir.join(JOURNAL_FILE).exists());
        assert!(Journal::open(&dir).unwrap().played(&key, &b).is_empty());
    }
}
