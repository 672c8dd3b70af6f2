//! `deepga status`: where every run of a results tree stands, read from its files only
//! (`config.toml`, `log.csv`, `eval.json`, `error.txt`, the journal of the generation in
//! flight and the checkpoint's time), so it
//! never blocks or changes a run that is writing, and reads a cluster run's folder
//! like a local one.
//!
//! A run is
//! - **finished** when its `eval.json` exists (or, with `ga.final_eval_episodes = 0`,
//!   when its budget is spent);
//! - **failed** when the run recorded an error (`error.txt`, written by the run when it
//!   stops on one) after its last checkpoint; the row shows the error's line;
//! - **stalled** when its last checkpoint (or, before the first one, its `config.toml`),
//!   and the last job its journal holds of the generation in flight, are older than [`STALL_GENERATIONS`] times its slowest recent generation, and at
//!   least [`STALL_MIN_SECONDS`] (choice: a few generations' time, as the issue says,
//!   with a floor so that short generations do not flicker; before the first
//!   generation, whose length is unknown, [`STALL_FIRST_SECONDS`]);
//! - **running** otherwise.
use super::runs::{discover_runs, load_run, variant_order};
use super::ReportError;
use crate::ga::journal::{Journal, JOURNAL_FILE};
use crate::ga::log::{CHECKPOINT_FILE, CONFIG_FILE, ERROR_FILE, EVAL_FILE, LOG_CSV};
use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// A run is stalled after this many of its recent generations' time without a checkpoint.
pub const STALL_GENERATIONS: f64 = 3.0;
/// ... and never before this many seconds.
pub const STALL_MIN_SECONDS: f64 = 120.0;
/// Before its first generation finished, a run is stalled after this many seconds.
pub const STALL_FIRST_SECONDS: f64 = 3600.0;
/// Generations that the recent pace (frames/s, generation time) is measured over.
const RECENT: usize = 5;

/// Where a run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunState {
    Finished,
    Running,
    Stalled,
    Failed,
}

impl RunState {
    pub fn label(self) -> &'static str {
        match self {
            RunState::Finished => "finished",
            RunState::Running => "running",
            RunState::Stalled => "stalled",
            RunState::Failed => "failed",
        }
    }
}

/// One run's row.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStatus {
    pub dir: PathBuf,
    pub game: String,
    pub variant: String,
    pub seed: u64,
    /// Generations finished.
    pub generations: u64,
    /// Frames so far: the finished generations' and the generation in flight's played
    /// jobs'.
    pub frames: u64,
    /// The frame budget (`ga.frame_budget`; 0 = the run counts generations).
    pub frame_budget: u64,
    /// The generation cap (`ga.max_generations`; 0 = none).
    pub max_generations: u64,
    /// The last elite's validation mean.
    pub elite: Option<f64>,
    /// The final evaluation's mean.
    pub final_mean: Option<f64>,
    /// Frames per second over the recent generations.
    pub frames_per_second: Option<f64>,
    /// Seconds until the budget is spent at the recent pace.
    pub eta_seconds: Option<f64>,
    pub state: RunState,
    /// Seconds since the last checkpoint (or since the folder was made), or since the
    /// last job of the generation in flight finished when that is sooner.
    pub idle_seconds: f64,
    /// Jobs of the generation in flight already played (its journal's), whose frames
    /// `frames` includes.
    pub in_flight_jobs: usize,
    /// The recorded error's last line (failed runs).
    pub error: Option<String>,
}

impl RunStatus {
    /// The fraction of the budget spent (frames, or generations without a frame budget).
    pub fn progress(&self) -> f64 {
        if self.state == RunState::Finished {
            return 1.0;
        }
        if self.frame_budget > 0 {
            (self.frames as f64 / self.frame_budget as f64).min(1.0)
        } else if self.max_generations > 0 {
            (self.generations as f64 / self.max_generations as f64).min(1.0)
        } else {
            0.0
        }
    }
}

/// A results tree's rows and totals.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyStatus {
    pub runs: Vec<RunStatus>,
    /// Frames of every run so far.
    pub frames_done: u64,
    /// The sum of the runs' frame budgets (runs without one count their frames so far).
    pub frames_total: u64,
    /// Seconds until every unfinished run's budget is spent: their remaining frames at
    /// the running runs' summed pace (choice: the runs still to go run at the pace of
    /// those running now, as a study's runs do one after another on the same machines).
    pub eta_seconds: Option<f64>,
}

impl StudyStatus {
    pub fn count(&self, s: RunState) -> usize {
        self.runs.iter().filter(|r| r.state == s).count()
    }
}

fn age(path: &Path, now: SystemTime) -> Option<f64> {
    let m = std::fs::metadata(path).and_then(|m| m.modified()).ok()?;
    Some(
        now.duration_since(m)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0),
    )
}

/// The complete rows of `log.csv` (a last line still being written is left out), as
/// `(generation, frames, elite, wall_seconds)`.
fn log_rows(path: &Path) -> Vec<(u64, u64, f64, f64)> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    let mut lines: Vec<&str> = text.split('\n').collect();
    lines.pop(); // after the last '\n': empty, or a line being written
    let mut rows = Vec::new();
    let mut header: Vec<&str> = Vec::new();
    for (i, line) in lines.into_iter().enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        if i == 0 {
            header = cells;
            continue;
        }
        let col = |name: &str| {
            header
                .iter()
                .position(|h| *h == name)
                .and_then(|j| cells.get(j))
                .and_then(|c| c.parse::<f64>().ok())
        };
        if let (Some(g), Some(f), Some(e), Some(w)) = (
            col("generation"),
            col("frames"),
            col("elite_validation_mean"),
            col("wall_seconds"),
        ) {
            rows.push((g as u64, f as u64, e, w));
        }
    }
    rows
}

/// `[ga]`'s budget keys and the final evaluation's episodes, with the trainer's defaults
/// where a key is absent.
fn budget(dir: &Path) -> (u64, u64, u64) {
    let v: Option<toml::Value> = std::fs::read_to_string(dir.join(CONFIG_FILE))
        .ok()
        .and_then(|t| toml::from_str(&t).ok());
    let ga = v.as_ref().and_then(|v| v.get("ga"));
    let key = |k: &str| {
        ga.and_then(|g| g.get(k))
            .and_then(|x| x.as_integer())
            .map(|x| x.max(0) as u64)
    };
    (
        key("frame_budget").unwrap_or(0),
        key("max_generations").unwrap_or(0),
        key("final_eval_episodes").unwrap_or(30),
    )
}

/// The status of one run folder at time `now`.
pub fn run_status(dir: &Path, now: SystemTime) -> Result<RunStatus, ReportError> {
    // A row appended while we read can be torn: read once more before giving up.
    let rec = match load_run(dir) {
        Ok(r) => r,
        Err(_) => {
            std::thread::sleep(std::time::Duration::from_millis(200));
            load_run(dir)?
        }
    };
    let rows = log_rows(&dir.join(LOG_CSV));
    let (frame_budget, max_generations, final_episodes) = budget(dir);
    let last = rows.last();
    let generations = last.map(|r| r.0 + 1).unwrap_or(0);
    let frames = last.map(|r| r.1).unwrap_or(0);
    let recent = &rows[rows.len().saturating_sub(RECENT)..];
    let (mut rf, mut rw, mut slowest) = (0u64, 0.0f64, 0.0f64);
    for (i, r) in recent.iter().enumerate() {
        let before = if i == 0 {
            rows.len()
                .checked_sub(recent.len() + 1)
                .map(|j| rows[j].1)
                .unwrap_or(0)
        } else {
            recent[i - 1].1
        };
        rf += r.1.saturating_sub(before);
        rw += r.3;
        slowest = slowest.max(r.3);
    }
    let fps = (rw > 0.0).then(|| rf as f64 / rw);
    let checkpoint = dir.join(CHECKPOINT_FILE);
    let progress_file = if checkpoint.is_file() {
        checkpoint
    } else {
        dir.join(CONFIG_FILE)
    };
    let idle = age(&progress_file, now).unwrap_or(0.0);
    // The generation in flight: what its journal holds (its frames, its pace before the
    // first generation ends, and the time of its last finished job, which says the run
    // is alive when its checkpoints are an hour apart).
    let flight = Journal::open(dir)
        .map(|j| j.progress(generations))
        .unwrap_or_default();
    let idle = match age(&dir.join(JOURNAL_FILE), now) {
        Some(a) if flight.jobs > 0 => idle.min(a),
        _ => idle,
    };
    let fps = fps.or_else(|| {
        let span = flight.end - flight.start;
        (flight.jobs > 0 && span > 0.0).then(|| flight.frames as f64 / span)
    });
    let error_age = age(&dir.join(ERROR_FILE), now);
    let spent = (frame_budget > 0 && frames >= frame_budget)
        || (max_generations > 0 && generations >= max_generations);
    let final_mean = rec.eval.as_ref().map(|e| e.mean);
    let stall_after = if rows.is_empty() {
        STALL_FIRST_SECONDS
    } else {
        (STALL_GENERATIONS * slowest).max(STALL_MIN_SECONDS)
    };
    let (state, error) = if dir.join(EVAL_FILE).is_file() || (spent && final_episodes == 0) {
        (RunState::Finished, None)
    } else if error_age.is_some_and(|a| a <= idle) {
        let text = std::fs::read_to_string(dir.join(ERROR_FILE)).unwrap_or_default();
        let line = text.lines().rev().find(|l| !l.trim().is_empty());
        (RunState::Failed, line.map(|l| l.trim().to_string()))
    } else if idle > stall_after {
        (RunState::Stalled, None)
    } else {
        (RunState::Running, None)
    };
    let in_flight_jobs = match state {
        RunState::Finished => 0,
        _ => flight.jobs,
    };
    let frames = frames + if in_flight_jobs > 0 { flight.frames } else { 0 };
    let eta = match state {
        RunState::Finished => Some(0.0),
        _ if frame_budget > 0 => fps.map(|f| frame_budget.saturating_sub(frames) as f64 / f),
        _ if max_generations > 0 && !recent.is_empty() => {
            Some(max_generations.saturating_sub(generations) as f64 * rw / recent.len() as f64)
        }
        _ => None,
    };
    Ok(RunStatus {
        dir: dir.to_path_buf(),
        game: rec.game,
        variant: rec.variant,
        seed: rec.seed,
        generations,
        frames,
        frame_budget,
        max_generations,
        elite: last.map(|r| r.2),
        final_mean,
        frames_per_second: fps,
        eta_seconds: eta,
        state,
        idle_seconds: idle,
        in_flight_jobs,
        error,
    })
}

/// The status of every run folder at or below `root` (a run folder itself, or a
/// results tree), in game, variant, seed order.
pub fn status(root: &Path) -> Result<StudyStatus, ReportError> {
    let now = SystemTime::now();
    let dirs = discover_runs(root)?;
    if dirs.is_empty() {
        return Err(ReportError::NoRuns(root.to_path_buf()));
    }
    let mut runs = dirs
        .iter()
        .map(|d| run_status(d, now))
        .collect::<Result<Vec<_>, _>>()?;
    // The variants as the tables name them; a tree whose runs cannot be labelled (two
    // configs under one plan name) keeps each run's own label here: status still shows
    // it, and `table` says what is wrong.
    let mut records: Vec<_> = dirs.iter().filter_map(|d| load_run(d).ok()).collect();
    if super::runs::label_variants(&mut records).is_ok() {
        let names: std::collections::HashMap<_, _> =
            records.into_iter().map(|r| (r.dir, r.variant)).collect();
        for s in runs.iter_mut() {
            if let Some(v) = names.get(&s.dir) {
                s.variant = v.clone();
            }
        }
    }
    runs.sort_by(|a, b| {
        (&a.game, variant_order(&a.variant), a.seed, &a.dir).cmp(&(
            &b.game,
            variant_order(&b.variant),
            b.seed,
            &b.dir,
        ))
    });
    let frames_done = runs.iter().map(|r| r.frames).sum();
    let frames_total = runs
        .iter()
        .map(|r| {
            if r.frame_budget > 0 {
                r.frame_budget.max(r.frames)
            } else {
                r.frames
            }
        })
        .sum();
    let pace: f64 = runs
        .iter()
        .filter(|r| r.state == RunState::Running)
        .filter_map(|r| r.frames_per_second)
        .sum();
    let left: u64 = runs
        .iter()
        .filter(|r| r.state != RunState::Finished && r.frame_budget > 0)
        .map(|r| r.frame_budget.saturating_sub(r.frames))
        .sum();
    let unfinished = runs.iter().any(|r| r.state != RunState::Finished);
    let eta_seconds = if !unfinished {
        Some(0.0)
    } else if pace > 0.0 && left > 0 {
        Some(left as f64 / pace)
    } else {
        None
    };
    Ok(StudyStatus {
        runs,
        frames_done,
        frames_total,
        eta_seconds,
    })
}

/// `1h02m`, `3m05s`, `12s`, or `-`.
pub fn fmt_duration(s: Option<f64>) -> String {
    let Some(s) = s.filter(|s| s.is_finite() && *s >= 0.0) else {
        return "-".into();
    };
    let s = s.round() as u64;
    if s >= 86_400 {
        format!("{}d{:02}h", s / 86_400, s % 86_400 / 3600)
    } else if s >= 3600 {
        format!("{}h{:02}m", s / 3600, s % 3600 / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

/// `1.2G`, `340.0M`, `5.1k`, `12`.
pub fn fmt_count(n: u64) -> String {
    let x = n as f64;
    if x >= 1e9 {
        format!("{:.2}G", x / 1e9)
    } else if x >= 1e6 {
        format!("{:.1}M", x / 1e6)
    } else if x >= 1e3 {
        format!("{:.1}k", x / 1e3)
    } else {
        n.to_string()
    }
}

/// A text bar of `width` characters.
pub fn bar(fraction: f64, width: usize) -> String {
    let full = ((fraction.clamp(0.0, 1.0) * width as f64).round() as usize).min(width);
    format!("[{}{}]", "#".repeat(full), ".".repeat(width - full))
}

/// The frames-or-generations column: `frames / budget`, or `gen / cap`.
pub fn budget_text(r: &RunStatus) -> String {
    if r.frame_budget > 0 {
        format!("{}/{}", fmt_count(r.frames), fmt_count(r.frame_budget))
    } else if r.max_generations > 0 {
        format!(
            "{} fr, gen {}/{}",
            fmt_count(r.frames),
            r.generations,
            r.max_generations
        )
    } else {
        fmt_count(r.frames)
    }
}

/// The elite column: the final evaluation's mean when there is one, else the last
/// validation mean.
pub fn elite_text(r: &RunStatus) -> String {
    match (r.final_mean, r.elite) {
        (Some(m), _) => format!("{m:.1} (final)"),
        (None, Some(e)) => format!("{e:.1}"),
        (None, None) => "-".into(),
    }
}

/// The state column: the state, how long a stalled run has been idle, the jobs played of
/// the generation in flight, and a failed run's error.
pub fn state_text(r: &RunStatus) -> String {
    let mut state = r.state.label().to_string();
    if r.state == RunState::Stalled {
        state.push_str(&format!(" ({} idle)", fmt_duration(Some(r.idle_seconds))));
    }
    if r.in_flight_jobs > 0 {
        state.push_str(&format!(
            " (gen {}: {} jobs played)",
            r.generations, r.in_flight_jobs
        ));
    }
    if let Some(e) = &r.error {
        state.push_str(&format!(": {e}"));
    }
    state
}

/// The status as aligned text: one row per run, then the totals.
pub fn render_text(s: &StudyStatus) -> String {
    let mut rows = vec![[
        "game",
        "variant",
        "seed",
        "gen",
        "frames / budget",
        "",
        "elite",
        "frames/s",
        "eta",
        "state",
    ]
    .map(String::from)
    .to_vec()];
    for r in &s.runs {
        let state = state_text(r);
        rows.push(vec![
            r.game.clone(),
            r.variant.clone(),
            r.seed.to_string(),
            r.generations.to_string(),
            budget_text(r),
            bar(r.progress(), 20),
            elite_text(r),
            r.frames_per_second
                .map(|f| format!("{f:.0}"))
                .unwrap_or_else(|| "-".into()),
            fmt_duration(r.eta_seconds),
            state,
        ]);
    }
    let widths: Vec<usize> = (0..rows[0].len())
        .map(|j| rows.iter().map(|r| r[j].chars().count()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for r in &rows {
        let cells: Vec<String> = r
            .iter()
            .zip(&widths)
            .enumerate()
            .map(|(j, (c, w))| {
                if j == r.len() - 1 {
                    c.clone()
                } else {
                    format!("{c:<w$}")
                }
            })
            .collect();
        out.push_str(cells.join("  ").trim_end());
        out.push('\n');
    }
    out.push_str(&format!(
        "{} runs: {} finished, {} running, {} stalled, {} failed | frames {} / {} {} | eta {}\n",
        s.runs.len(),
        s.count(RunState::Finished),
        s.count(RunState::Running),
        s.count(RunState::Stalled),
        s.count(RunState::Failed),
        fmt_count(s.frames_done),
        fmt_count(s.frames_total),
        bar(
            if s.frames_total > 0 {
                s.frames_done as f64 / s.frames_total as f64
            } else {
                0.0
            },
            20
        ),
        fmt_duration(s.eta_seconds)
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats() {
        assert_eq!(fmt_duration(Some(3725.0)), "1h02m");
        assert_eq!(fmt_duration(Some(185.0)), "3m05s");
        assert_eq!(fmt_duration(None), "-");
        assert_eq!(fmt_count(4_000_000_000), "4.00G");
        assert_eq!(bar(0.5, 4), "[##..]");
    }

    #[test]
    fn a_line_being_written_is_left_out() {
        let d = std::env::temp_dir().join(format!("deepga-status-unit-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("log.csv");
        std::fs::write(
            &p,
            "generation,frames,elite_validation_mean,wall_seconds\n0,10,1.5,2.0\n1,2",
        )
        .unwrap();
        assert_eq!(log_rows(&p), vec![(0, 10, 1.5, 2.0)]);
        let _ = std::fs::remove_dir_all(&d);
    }
}
