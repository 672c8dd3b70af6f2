//! The run folder's schema, shared by the run loop that writes it and the report that
//! reads it: file names and the per-generation log row.
use serde::{Deserialize, Serialize};

/// The resolved configuration of the run.
pub const CONFIG_FILE: &str = "config.toml";
/// The state after the last finished generation.
pub const CHECKPOINT_FILE: &str = "checkpoint.json";
/// One row per generation ([`LOG_COLUMNS`]).
pub const LOG_CSV: &str = "log.csv";
/// The same rows as JSON lines.
pub const LOG_JSONL: &str = "log.jsonl";
/// The current elite (also kept per generation in [`ELITES_DIR`]).
pub const ELITE_FILE: &str = "elite.json";
/// Every generation's elite, `gen_NNNNN.json`.
pub const ELITES_DIR: &str = "elites";
/// The final elite's evaluation.
pub const EVAL_FILE: &str = "eval.json";
/// The error a run stopped on, one line per failed session (`deepga status` shows the
/// last one when it is newer than the checkpoint).
pub const ERROR_FILE: &str = "error.txt";
/// One row per job of every batch, local or cluster ([`JOBS_COLUMNS`]): when and by
/// whom it was played (`deepga cluster-plan` replays these).
pub const JOBS_CSV: &str = "jobs.csv";
/// The columns of [`JOBS_CSV`]: phase `train`, `validate`, `final` or `update` (an
/// evolution strategy's sum over the noise table, one row per block of parameters, no
/// episodes); `job` the job's index in its batch as played (after any split); `frames` the frames of its episodes;
/// `start` and `end` Unix seconds with 6 decimals on the player's clock.
pub const JOBS_COLUMNS: [&str; 8] = [
    "generation",
    "phase",
    "job",
    "episodes",
    "frames",
    "worker",
    "start",
    "end",
];
/// The log column of cumulative frames.
pub const COL_FRAMES: &str = "frames";
/// The log column of the elite's validation mean.
pub const COL_ELITE: &str = "elite_validation_mean";

/// One generation's summary (a row of the run's CSV and JSONL logs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerationLog {
    pub generation: u64,
    /// Cumulative frames of agent steps (the budget's count) at the end of this generation.
    pub frames: u64,
    pub elite_validation_mean: f64,
    pub elite_individual: usize,
    pub elite_mutations: usize,
    pub train_best: f64,
    pub train_mean: f64,
    pub train_median: f64,
    /// Wall seconds of this generation (not reproducible).
    pub wall_seconds: f64,
    /// Emulator frames per second in this generation (not reproducible).
    pub frames_per_second: f64,
}

/// Column names of the CSV log, shared by the writer and the report (which reads
/// [`COL_FRAMES`] and [`COL_ELITE`]).
pub const LOG_COLUMNS: [&str; 10] = [
    "generation",
    COL_FRAMES,
    COL_ELITE,
    "elite_individual",
    "elite_mutations",
    "train_best",
    "train_mean",
    "train_median",
    "wall_seconds",
    "frames_per_second",
];

impl GenerationLog {
    pub fn csv_row(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{:.3},{:.1}",
            self.generation,
            self.frames,
            self.elite_validation_mean,
            self.elite_individual,
            self.elite_mutations,
            self.train_best,
            self.train_mean,
            self.train_median,
            self.wall_seconds,
            self.frames_per_second
        )
    }
}

/// The file of generation `g`'s elite inside [`ELITES_DIR`].
pub fn elite_file_name(g: u64) -> String {
    format!("gen_{g:05}.json")
}
