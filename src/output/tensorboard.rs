//! TensorBoard event files (`tb/events.out.tfevents.*`), written by the run loops as
//! each generation finishes, read by TensorBoard (and by W&B's TensorBoard sync).
//!
//! Why written here: the crates found are old or tied to other versions of our
//! dependencies (`tensorboard-rs` 0.5.9, 2022, on `protobuf` 2, which has an advisory;
//! `tfrecord` 0.15, 2023, tied to an old `tch`). The format is small: a file is a
//! sequence of TFRecords (`u64` length, masked CRC-32C of the length, the data, masked
//! CRC-32C of the data), each holding one `tensorflow.Event` protobuf; the first event
//! of a file carries `file_version = "brain.Event:2"`. The messages below are the few
//! fields of `event.proto`, `summary.proto` and `histogram.proto` we write, with their
//! field numbers, encoded by `prost` and checksummed by `crc32c`.
//!
//! A run writes one new file per session (the folder's files are all read by
//! TensorBoard, in name order: `events.out.tfevents.<unix seconds>.deepga.<session>`),
//! one record per generation. A resumed run first rewrites the older files without the
//! events past its checkpoint ([`truncate_events`]), as it does with its logs, so the
//! folder never holds a step twice nor misses one, also after SIGKILL (a record torn by
//! the kill is dropped there too).
use super::{write_atomic, FileError};
use prost::Message;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The folder of a run's event files.
pub const TB_DIR: &str = "tb";
/// The prefix TensorBoard recognises.
pub const EVENTS_PREFIX: &str = "events.out.tfevents.";
/// The first event of every file.
pub const FILE_VERSION: &str = "brain.Event:2";

/// `tensorflow.Event` (event.proto): the fields deepga writes.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(string, optional, tag = "3")]
    pub file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    pub summary: Option<Summary>,
}

/// `tensorflow.Summary` (summary.proto).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value`: a scalar (`simple_value`) or a histogram (`histo`).
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
    #[prost(message, optional, tag = "5")]
    pub histo: Option<HistogramProto>,
}

/// `tensorflow.HistogramProto` (histogram.proto): bucket `i` counts the values in
/// `(bucket_limit[i-1], bucket_limit[i]]`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct HistogramProto {
    #[prost(double, tag = "1")]
    pub min: f64,
    #[prost(double, tag = "2")]
    pub max: f64,
    #[prost(double, tag = "3")]
    pub num: f64,
    #[prost(double, tag = "4")]
    pub sum: f64,
    #[prost(double, tag = "5")]
    pub sum_squares: f64,
    #[prost(double, repeated, tag = "6")]
    pub bucket_limit: Vec<f64>,
    #[prost(double, repeated, tag = "7")]
    pub bucket: Vec<f64>,
}

/// Buckets of a histogram: equal widths between the smallest and the largest value.
pub const HISTOGRAM_BUCKETS: usize = 30;

impl SummaryValue {
    /// A scalar (TensorBoard stores `simple_value` as an f32).
    pub fn scalar(tag: &str, value: f64) -> Self {
        Self {
            tag: tag.into(),
            simple_value: Some(value as f32),
            histo: None,
        }
    }

    /// A histogram of `values` (non-finite ones left out) in [`HISTOGRAM_BUCKETS`]
    /// equal buckets from the minimum to the maximum (one bucket if they are all equal).
    pub fn histogram(tag: &str, values: &[f64]) -> Self {
        let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        let (min, max) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let mut h = HistogramProto {
            min: if v.is_empty() { 0.0 } else { min },
            max: if v.is_empty() { 0.0 } else { max },
            num: v.len() as f64,
            sum: v.iter().sum(),
            sum_squares: v.iter().map(|x| x * x).sum(),
            bucket_limit: Vec::new(),
            bucket: Vec::new(),
        };
        if !v.is_empty() {
            let n = if max > min { HISTOGRAM_BUCKETS } else { 1 };
            let width = (max - min) / n as f64;
            h.bucket_limit = (1..=n)
                .map(|i| if i == n { max } else { min + width * i as f64 })
                .collect();
            h.bucket = vec![0.0; n];
            for x in &v {
                let i = h.bucket_limit.partition_point(|&l| l < *x).min(n - 1);
                h.bucket[i] += 1.0;
            }
        }
        Self {
            tag: tag.into(),
            simple_value: None,
            histo: Some(h),
        }
    }
}

fn masked_crc(bytes: &[u8]) -> u32 {
    let c = crc32c::crc32c(bytes);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One TFRecord holding `event`.
fn record(event: &Event) -> Vec<u8> {
    let data = event.encode_to_vec();
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(&data);
    out.extend_from_slice(&masked_crc(&data).to_le_bytes());
    out
}

fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// The event files of `dir`, in name order (the order TensorBoard reads them in).
pub fn event_files(dir: &Path) -> Result<Vec<PathBuf>, FileError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(FileError::Read {
                path: dir.to_path_buf(),
                source,
            })
        }
    };
    let mut files: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.is_file()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with(EVENTS_PREFIX) && !n.ends_with(".tmp"))
        })
        .collect();
    files.sort();
    Ok(files)
}

/// The events of one file, in order. A torn or corrupt record (a process killed while
/// writing it) ends the file: it and anything after it are not returned.
pub fn read_events(path: &Path) -> Result<Vec<Event>, FileError> {
    let bytes = std::fs::read(path).map_err(|source| FileError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut events = Vec::new();
    let mut at = 0usize;
    while at + 12 <= bytes.len() {
        let len_bytes = &bytes[at..at + 8];
        let crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap_or_default());
        if masked_crc(len_bytes) != crc {
            break;
        }
        let len = u64::from_le_bytes(len_bytes.try_into().unwrap_or_default()) as usize;
        let start = at + 12;
        let Some(end) = start.checked_add(len).filter(|e| e + 4 <= bytes.len()) else {
            break;
        };
        let data = &bytes[start..end];
        let crc = u32::from_le_bytes(bytes[end..end + 4].try_into().unwrap_or_default());
        if masked_crc(data) != crc {
            break;
        }
        match Event::decode(data) {
            Ok(e) => events.push(e),
            Err(_) => break,
        }
        at = end + 4;
    }
    Ok(events)
}

/// Rewrites every event file of `dir` (atomically, one by one) keeping its
/// `file_version` event and the events `keep` accepts, and dropping a record torn by a
/// kill (and the temporary files of a rewrite a kill interrupted). A resumed run calls
/// it with the steps its checkpoint covers.
pub fn truncate_events(dir: &Path, keep: impl Fn(&Event) -> bool) -> Result<(), FileError> {
    // A kill inside one of these rewrites leaves its temporary file, whose name
    // TensorBoard would read as an event file too ("tfevents" in it): remove it first.
    if dir.is_dir() {
        super::remove_stale_temps(dir)?;
    }
    for path in event_files(dir)? {
        let events = read_events(&path)?;
        let mut out = Vec::new();
        for e in events
            .iter()
            .filter(|e| e.file_version.is_some() || keep(e))
        {
            out.extend(record(e));
        }
        let same_len = std::fs::metadata(&path).map(|m| m.len() as usize).ok() == Some(out.len());
        if !same_len {
            write_atomic(&path, &out)?;
        }
    }
    Ok(())
}

/// A new event file in a run's [`TB_DIR`], appended one record per [`Self::write`].
#[derive(Debug)]
pub struct EventWriter {
    file: std::fs::File,
    path: PathBuf,
}

impl EventWriter {
    /// Creates `dir` if needed and a new file in it that sorts after the ones there
    /// (`events.out.tfevents.<unix seconds>.deepga.<session>`), starting with the
    /// `file_version` event.
    pub fn create(dir: &Path) -> Result<Self, FileError> {
        let werr = |path: &Path, source| FileError::Write {
            path: path.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(|e| werr(dir, e))?;
        let session = event_files(dir)?.len();
        let secs = now() as u64;
        // The session number keeps two files made in the same second in order; the
        // seconds keep them after every older file (TensorBoard sorts by name).
        let path = dir.join(format!("{EVENTS_PREFIX}{secs:010}.deepga.{session:04}"));
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| werr(&path, e))?;
        let mut w = Self { file, path };
        w.put(&Event {
            wall_time: now(),
            step: 0,
            file_version: Some(FILE_VERSION.into()),
            summary: None,
        })?;
        Ok(w)
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn put(&mut self, event: &Event) -> Result<(), FileError> {
        let err = |source| FileError::Write {
            path: self.path.clone(),
            source,
        };
        self.file.write_all(&record(event)).map_err(err)?;
        self.file.sync_data().map_err(err)
    }

    /// Appends one event holding `values` at `step` and syncs the file.
    pub fn write(&mut self, step: i64, values: Vec<SummaryValue>) -> Result<(), FileError> {
        self.put(&Event {
            wall_time: now(),
            step,
            file_version: None,
            summary: Some(Summary { value: values }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masked_crc_of_tensorflow() {
        // CRC-32C("123456789") = 0xe3069283 (the check value of the CRC catalogue);
        // TensorFlow's crc32c::Mask is ((crc >> 15) | (crc << 17)) + 0xa282ead8,
        // here worked out by hand: 0xc78ab0e5.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }

    #[test]
    fn histogram_counts_every_value_once() {
        let v = [1.0, 2.0, 2.0, 3.0, 10.0, f64::NAN];
        let h = SummaryValue::histogram("h", &v).histo.unwrap();
        assert_eq!(h.num, 5.0);
        assert_eq!(h.bucket.iter().sum::<f64>(), 5.0);
        assert_eq!((h.min, h.max), (1.0, 10.0));
        assert_eq!(*h.bucket_limit.last().unwrap(), 10.0);
        assert_eq!(h.bucket[0], 1.0);
        assert_eq!(*h.bucket.last().unwrap(), 1.0);
        let one = SummaryValue::histogram("h", &[4.0, 4.0]).histo.unwrap();
        assert_eq!(
            (one.bucket_limit.clone(), one.bucket.clone()),
            (vec![4.0], vec![2.0])
        );
    }

    #[test]
    fn written_events_read_back_and_a_torn_tail_is_dropped() {
        let dir = std::env::temp_dir().join(format!("deepga-tb-unit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut w = EventWriter::create(&dir).unwrap();
        for s in 1..=3 {
            w.write(s * 10, vec![SummaryValue::scalar("x", s as f64)])
                .unwrap();
        }
        let path = w.path().to_path_buf();
        drop(w);
        let e = read_events(&path).unwrap();
        assert_eq!(e.len(), 4);
        assert_eq!(e[0].file_version.as_deref(), Some(FILE_VERSION));
        assert_eq!(e[3].step, 30);
        // A kill inside a write: half a record at the end.
        let mut bytes = std::fs::read(&path).unwrap();
        let tail = bytes[bytes.len() - 20..].to_vec();
        bytes.extend_from_slice(&tail[..7]);
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(read_events(&path).unwrap().len(), 4);
        // What a kill inside a rewrite leaves: the next truncation removes it.
        let stale = dir.join(format!(
            "{}.4000000000.3.tmp",
            path.file_name().unwrap().to_str().unwrap()
        ));
        std::fs::write(&stale, b"x").unwrap();
        truncate_events(&dir, |e| e.step <= 20).unwrap();
        assert!(!stale.exists());
        let e = read_events(&path).unwrap();
        assert_eq!(e.iter().map(|e| e.step).collect::<Vec<_>>(), [0, 10, 20]);
        let next = EventWriter::create(&dir).unwrap();
        assert!(
            next.path() > path.as_path(),
            "a new session's file sorts last"
        );
        assert_eq!(event_files(&dir).unwrap().len(), 2);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
