//! Run folders and the loop that drives the GA: `results/<task>-<arch>-<seed>-<time>/`
//! with the resolved config, the per-generation logs (CSV and JSONL), the checkpoint,
//! every generation's elite and the final evaluation ([`super::log`] names the files).
//!
//! A run killed at any point and resumed ends exactly as one never interrupted: the
//! checkpoint is written atomically after the logs and elites, and a resume drops log
//! rows of generations the checkpoint does not cover. A folder killed before its first
//! checkpoint (its `config.toml` written, no `checkpoint.json`) resumes at generation 0.
use super::journal::{BatchTag, Journal, JOURNAL_FILE};
use super::log::{
    elite_file_name, CHECKPOINT_FILE, CONFIG_FILE, ELITES_DIR, ELITE_FILE, ERROR_FILE, EVAL_FILE,
    JOBS_COLUMNS, JOBS_CSV, LOG_CSV, LOG_JSONL,
};
use super::{
    stop_requested, strategy, GaError, GaState, GenerationLog, Strategy, TensorsRef, LOG_COLUMNS,
};
use crate::cluster::master::RedisEvaluator;
use crate::cluster::{ClusterError, ClusterOptions};
use crate::config::{Config, ConfigError};
use crate::eval::score::{
    episode_seeds, evaluate_timed, protocol_env, EvalOptions, EvalReport, Protocol,
    DEFAULT_EVAL_SEED,
};
use crate::eval::{
    Batch, Dense, Episode, EvalError, Evaluator, Job, JobTime, LocalEvaluator, Phase,
};
use crate::genome::elite::PARAMS_TENSOR;
use crate::genome::elite::{EliteError, EliteFile, ELITE_FORMAT, ELITE_VERSION};
use crate::genome::param_hash;
use crate::genome::tensors::{self, Tensors};
use crate::genome::Recipe;
use crate::nn::IoShape;
use crate::output::tensorboard::{truncate_events, EventWriter, SummaryValue, TB_DIR};
use crate::output::{
    append_line, create_new_dir, read_text, remove_stale_temps, timestamp, write_atomic, FileError,
    FolderLock,
};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};

/// Errors of a training run; each displays as one line naming the file and the fix.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Eval(#[from] EvalError),
    #[error(transparent)]
    Ga(#[from] GaError),
    #[error(transparent)]
    Elite(#[from] EliteError),
    #[error(transparent)]
    Cluster(#[from] ClusterError),
    #[error("{path} is malformed ({msg}): restore it from a backup or start a new run")]
    Checkpoint { path: PathBuf, msg: String },
    #[error("{} is not a run folder (it has neither {CHECKPOINT_FILE} nor {CONFIG_FILE}): give the folder `deepga train` printed", .0.display())]
    NotARun(PathBuf),
    #[error("cannot serialise {what}: {msg}")]
    Serialise { what: &'static str, msg: String },
}

/// Options of a training run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Print no progress bars (tests, CI logs).
    pub quiet: bool,
    /// Stop after this many generations in this invocation (testing resume).
    pub stop_after: Option<u64>,
    /// Evaluate on the workers of a Redis cluster instead of this machine's threads.
    pub cluster: Option<ClusterOptions>,
    /// Local threads of this invocation instead of the config's `ga.threads` (a study
    /// running several runs at once splits its threads between them). It never changes
    /// a result, and `config.toml` keeps the config's value.
    pub threads: Option<usize>,
    /// Stops the run after the current generation's checkpoint when set, as Ctrl-C does
    /// (a study stops its other runs so when one of them fails).
    pub stop: Option<Arc<AtomicBool>>,
    /// The progress bars' home when several runs share one terminal: each run's bars
    /// and lines are then prefixed with its folder's name (default: a run's own).
    pub progress: Option<MultiProgress>,
}

impl RunOptions {
    /// Whether this run should stop after its current generation: Ctrl-C, or
    /// [`RunOptions::stop`].
    pub fn stopping(&self) -> bool {
        stop_requested() || self.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst))
    }
}

/// The evaluator a run uses: this machine's threads, or the cluster's workers.
fn evaluator(cfg: &Config, dir: &Path, opts: &RunOptions) -> Result<Box<dyn Evaluator>, RunError> {
    Ok(match &opts.cluster {
        None => Box::new(LocalEvaluator::new(
            &cfg.env,
            &cfg.net,
            opts.threads.unwrap_or(cfg.ga.threads),
            cfg.ga.lockstep,
        )?),
        Some(c) => {
            let run_id = dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| dir.display().to_string());
            Box::new(RedisEvaluator::new(cfg, &run_id, c)?)
        }
    })
}

fn json<T: serde::Serialize>(what: &'static str, v: &T, pretty: bool) -> Result<String, RunError> {
    let r = if pretty {
        serde_json::to_string_pretty(v)
    } else {
        serde_json::to_string(v)
    };
    r.map_err(|e| RunError::Serialise {
        what,
        msg: e.to_string(),
    })
}

/// The folder name of a new run: `<task>-<arch>-<seed>-<time>` (`<arch>-rs` for random
/// search).
pub fn run_name(cfg: &Config) -> String {
    format!(
        "{}-{}-{}-{}",
        cfg.env.name(),
        run_tag(cfg),
        cfg.seed,
        timestamp()
    )
}

/// The network's tag, with the algorithm's suffix (`-rs` for random search, `-es`, ...;
/// none for the GA).
pub fn run_tag(cfg: &Config) -> String {
    format!("{}{}", cfg.net.tag(), cfg.ga.algorithm.folder_suffix())
}

/// Starts a new run in a fresh folder (`dir`, or a new one under `root`); returns it.
pub fn train(
    cfg: Config,
    root: &Path,
    dir: Option<&Path>,
    opts: &RunOptions,
) -> Result<PathBuf, RunError> {
    let dir = dir
        .map(Path::to_path_buf)
        .unwrap_or_else(|| root.join(run_name(&cfg)));
    if dir.exists() {
        return Err(FileError::Exists(dir).into());
    }
    // The evaluator and the strategy first: an unreachable cluster, a missing ROM or
    // settings the strategy refuses (a noise table too small for the net) leave no
    // folder.
    let mut eval = evaluator(&cfg, &dir, opts)?;
    let ga = strategy(GaState::new(cfg.clone()), Tensors::new(), eval.layout())?;
    create_new_dir(&dir)?;
    let _lock = FolderLock::acquire(&dir)?;
    crate::provenance::record(&dir, &session_command("train", opts))?;
    write_atomic(&dir.join(CONFIG_FILE), cfg.to_toml().as_bytes())?;
    start_logs(&dir)?;
    run_loop(ga, &dir, eval.as_mut(), opts).inspect_err(|e| record_error(&dir, e))?;
    Ok(dir)
}

/// What a session of a run folder did, for `provenance.json`.
fn session_command(what: &str, opts: &RunOptions) -> String {
    match &opts.cluster {
        None => what.to_string(),
        Some(c) => format!("{what} --redis {}", crate::cluster::redacted(&c.url)),
    }
}

/// Empty logs (the CSV with its header) and the elites folder.
fn start_logs(dir: &Path) -> Result<(), RunError> {
    write_atomic(
        &dir.join(LOG_CSV),
        format!("{}\n", LOG_COLUMNS.join(",")).as_bytes(),
    )?;
    write_atomic(&dir.join(LOG_JSONL), b"")?;
    write_atomic(&dir.join(JOBS_CSV), jobs_header().as_bytes())?;
    let elites = dir.join(ELITES_DIR);
    std::fs::create_dir_all(&elites).map_err(|source| FileError::Write {
        path: elites,
        source,
    })?;
    Ok(())
}

/// The state to continue a run folder from: its checkpoint, or generation 0 of its
/// `config.toml` when it was stopped before its first checkpoint.
pub fn load_state(dir: &Path) -> Result<GaState, RunError> {
    let path = dir.join(CHECKPOINT_FILE);
    if !path.is_file() {
        let config = dir.join(CONFIG_FILE);
        if !config.is_file() {
            return Err(RunError::NotARun(dir.to_path_buf()));
        }
        return Ok(GaState::new(Config::load(&config, &[])?));
    }
    let malformed = |msg: String| RunError::Checkpoint {
        path: path.clone(),
        msg,
    };
    let state: GaState =
        serde_json::from_str(&read_text(&path)?).map_err(|e| malformed(e.to_string()))?;
    state.validate().map_err(malformed)?;
    Ok(state)
}

/// The vectors of a checkpoint's sidecar (none when the strategy keeps none), checked
/// against the hash the checkpoint recorded.
pub fn load_tensors(dir: &Path, state: &GaState) -> Result<Tensors, RunError> {
    match &state.tensors {
        None => Ok(Tensors::new()),
        Some(t) => {
            let path = dir.join(&t.file);
            tensors::read(&path, Some(&t.hash)).map_err(|e| RunError::Checkpoint {
                path: dir.join(CHECKPOINT_FILE),
                msg: e.to_string(),
            })
        }
    }
}

/// The checkpoint sidecar's file of generation `g` (the state before generation `g`).
fn tensors_file_name(g: u64) -> String {
    format!("checkpoint-{g:05}.safetensors")
}

/// Removes the sidecars other than `keep` (older checkpoints').
fn remove_old_sidecars(dir: &Path, keep: Option<&str>) -> Result<(), RunError> {
    let rd = std::fs::read_dir(dir).map_err(|source| FileError::Read {
        path: dir.to_path_buf(),
        source,
    })?;
    for entry in rd.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let sidecar = name.starts_with("checkpoint-") && name.ends_with(".safetensors");
        if sidecar && Some(name.as_str()) != keep {
            std::fs::remove_file(entry.path()).map_err(|source| FileError::Write {
                path: entry.path(),
                source,
            })?;
        }
    }
    Ok(())
}

/// Continues a run from its checkpoint (or from generation 0, see [`load_state`]).
pub fn resume(dir: &Path, opts: &RunOptions) -> Result<(), RunError> {
    let state = load_state(dir)?;
    let vectors = load_tensors(dir, &state)?;
    // One writer per folder: a second `resume` (or a study) on it is refused here,
    // before anything is truncated or removed.
    let _lock = FolderLock::acquire(dir)?;
    crate::provenance::record(dir, &session_command("resume", opts))?;
    // A process killed inside an atomic write left its temporary file behind.
    remove_stale_temps(dir)?;
    let elites = dir.join(ELITES_DIR);
    if elites.is_dir() {
        remove_stale_temps(&elites)?;
    }
    if state.generation == 0 {
        start_logs(dir)?;
    } else {
        truncate_logs(dir, state.generation)?;
        truncate_jobs(dir, state.generation, dir.join(EVAL_FILE).exists())?;
    }
    // The event files keep what the checkpoint covers (step = frames), and the final
    // evaluation's event only if its eval.json was written: no step twice, none missing.
    let (frames, evaluated) = (state.frames as i64, dir.join(EVAL_FILE).is_file());
    truncate_events(&dir.join(TB_DIR), |e| {
        state.generation > 0 && e.step <= frames && (evaluated || !is_final_event(e))
    })?;
    let mut eval = evaluator(&state.config, dir, opts).inspect_err(|e| record_error(dir, e))?;
    let ga = strategy(state, vectors, eval.layout())?;
    run_loop(ga, dir, eval.as_mut(), opts).inspect_err(|e| record_error(dir, e))
}

/// Appends the error a run stops on to its `error.txt` (for `deepga status`); a failure
/// to write it is ignored, since the error itself is what the caller reports.
fn record_error(dir: &Path, e: &RunError) {
    let path = dir.join(ERROR_FILE);
    let line = format!("{} {e}", timestamp());
    if !path.exists() {
        let _ = write_atomic(&path, b"");
    }
    let _ = append_line(&path, &line.replace('\n', " "));
}

/// The TensorBoard tag of the final evaluation's mean.
pub const TB_FINAL: &str = "final/eval_mean";

fn is_final_event(e: &crate::output::tensorboard::Event) -> bool {
    e.summary
        .as_ref()
        .is_some_and(|s| s.value.iter().any(|v| v.tag == TB_FINAL))
}

/// Appends one event to the session's event file, creating the file on first use.
fn tb_write(
    tb: &mut Option<EventWriter>,
    dir: &Path,
    step: u64,
    values: Vec<SummaryValue>,
) -> Result<(), RunError> {
    if tb.is_none() {
        *tb = Some(EventWriter::create(&dir.join(TB_DIR))?);
    }
    if let Some(w) = tb.as_mut() {
        w.write(step as i64, values)?;
    }
    Ok(())
}

/// A generation's TensorBoard values (the log row, the phase times in seconds, the
/// population's training returns as a histogram).
fn tb_values(log: &GenerationLog, phases: &[(&str, f64)], returns: &[f64]) -> Vec<SummaryValue> {
    let mut v = vec![
        SummaryValue::scalar("elite/validation_mean", log.elite_validation_mean),
        SummaryValue::scalar("train/best", log.train_best),
        SummaryValue::scalar("train/mean", log.train_mean),
        SummaryValue::scalar("train/median", log.train_median),
        SummaryValue::scalar("speed/frames_per_second", log.frames_per_second),
        SummaryValue::scalar("time/generation_seconds", log.wall_seconds),
        SummaryValue::scalar("generation", log.generation as f64),
    ];
    for (phase, secs) in phases {
        v.push(SummaryValue::scalar(
            &format!("time/{phase}_seconds"),
            *secs,
        ));
    }
    v.push(SummaryValue::histogram("train/returns", returns));
    v
}

/// Keeps the header and the rows of generations `< keep`.
fn truncate_logs(dir: &Path, keep: u64) -> Result<(), RunError> {
    let csv = read_text(&dir.join(LOG_CSV))?;
    let mut out = String::new();
    for (i, line) in csv.lines().enumerate() {
        let g = line.split(',').next().and_then(|s| s.parse::<u64>().ok());
        if i == 0 || g.is_some_and(|g| g < keep) {
            out.push_str(line);
            out.push('\n');
        }
    }
    write_atomic(&dir.join(LOG_CSV), out.as_bytes())?;
    let jsonl = read_text(&dir.join(LOG_JSONL))?;
    let mut out = String::new();
    for line in jsonl.lines() {
        if let Ok(row) = serde_json::from_str::<GenerationLog>(line) {
            if row.generation < keep {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    write_atomic(&dir.join(LOG_JSONL), out.as_bytes())?;
    Ok(())
}

fn jobs_header() -> String {
    format!("{}\n", JOBS_COLUMNS.join(","))
}

/// Keeps the header and the rows of generations `< keep` (and the final evaluation's
/// when `keep_final`, its `eval.json` being written): the rows the checkpoint covers,
/// so a resumed run (also after SIGKILL) has no duplicate or missing rows. A folder
/// without `jobs.csv` (written by an older deepga) gets an empty one.
fn truncate_jobs(dir: &Path, keep: u64, keep_final: bool) -> Result<(), RunError> {
    let path = dir.join(JOBS_CSV);
    let mut out = jobs_header();
    if path.is_file() {
        for line in read_text(&path)?.lines().skip(1) {
            let mut cols = line.split(',');
            let g = cols.next().and_then(|s| s.parse::<u64>().ok());
            let phase = cols.next();
            // A row cut short by a kill has fewer than 8 columns: dropped.
            let whole = line.split(',').count() == JOBS_COLUMNS.len();
            let covered = g.is_some_and(|g| g < keep) || (keep_final && phase == Some("final"));
            if whole && covered {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    write_atomic(&path, out.as_bytes())?;
    Ok(())
}

/// A row of `jobs.csv`. Worker names are the user's (`--name`): a comma, quote or line
/// break in one is written as `_`, so the file stays plain CSV that splits on commas.
fn job_row(generation: u64, phase: Phase, time: &JobTime, episodes: &[Episode]) -> String {
    let frames = episodes.iter().map(|e| e.frames).sum();
    job_row_of(generation, phase, time, episodes.len(), frames)
}

/// A row of `jobs.csv` from a job's episode count and frames.
fn job_row_of(
    generation: u64,
    phase: Phase,
    time: &JobTime,
    episodes: usize,
    frames: u64,
) -> String {
    let worker: String = time
        .worker
        .chars()
        .map(|c| {
            if matches!(c, ',' | '"' | '\n' | '\r') {
                '_'
            } else {
                c
            }
        })
        .collect();
    format!(
        "{generation},{},{},{},{},{worker},{:.6},{:.6}\n",
        phase.label(),
        time.job,
        episodes,
        frames,
        time.start,
        time.end
    )
}

/// A played batch's rows of `jobs.csv`, numbered as played: in the order of the batch's
/// jobs and, within a job a cluster split, of its episodes ([`crate::eval::split_jobs`]'s
/// order, so a batch played in one go keeps its numbers). A batch resumed from the
/// journal numbers its journaled and its new parts alike, so `cluster-plan` reads jobs
/// 0 to n-1 either way.
fn batch_rows(generation: u64, phase: Phase, mut rows: Vec<(JobTime, usize, u64)>) -> String {
    rows.sort_by_key(|(t, _, _)| (t.of_job, t.first_episode));
    rows.into_iter()
        .enumerate()
        .map(|(k, (time, episodes, frames))| {
            job_row_of(
                generation,
                phase,
                &JobTime { job: k, ..time },
                episodes,
                frames,
            )
        })
        .collect()
}

enum JobsMsg {
    Rows(String),
    Sync(mpsc::Sender<Result<(), FileError>>),
}

/// Appends `jobs.csv` rows off the run's critical path: a thread of its own writes each
/// batch's rows (one append and fsync per batch) while the next batch plays; the run
/// waits for it ([`JobsLog::sync`]) only before its checkpoint.
struct JobsLog {
    tx: Option<mpsc::Sender<JobsMsg>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl JobsLog {
    fn start(path: PathBuf) -> Self {
        let (tx, rx) = mpsc::channel::<JobsMsg>();
        let handle = std::thread::spawn(move || {
            let mut failed: Option<FileError> = None;
            for msg in rx {
                match msg {
                    JobsMsg::Rows(rows) => {
                        if failed.is_some() || rows.is_empty() {
                            continue;
                        }
                        let r = std::fs::OpenOptions::new()
                            .append(true)
                            .open(&path)
                            .and_then(|mut f| {
                                f.write_all(rows.as_bytes())?;
                                f.sync_data()
                            });
                        if let Err(source) = r {
                            failed = Some(FileError::Write {
                                path: path.clone(),
                                source,
                            });
                        }
                    }
                    JobsMsg::Sync(reply) => {
                        let _ = reply.send(match failed.take() {
                            Some(e) => Err(e),
                            None => Ok(()),
                        });
                    }
                }
            }
        });
        Self {
            tx: Some(tx),
            handle: Some(handle),
        }
    }

    fn append(&self, rows: String) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(JobsMsg::Rows(rows));
        }
    }

    /// Waits until every row sent so far is on disk.
    fn sync(&self) -> Result<(), RunError> {
        let (reply, done) = mpsc::channel();
        if let Some(tx) = &self.tx {
            let _ = tx.send(JobsMsg::Sync(reply));
        }
        match done.recv() {
            Ok(r) => Ok(r?),
            Err(_) => Ok(()),
        }
    }
}

impl Drop for JobsLog {
    fn drop(&mut self) {
        self.tx.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// The elite file of the current state.
pub fn elite_file(state: &GaState, params: &[f32], io: IoShape) -> Option<EliteFile> {
    let e = state.elite.as_ref()?;
    Some(EliteFile {
        format: ELITE_FORMAT.into(),
        version: ELITE_VERSION,
        env: state.config.env.clone(),
        net: state.config.net.clone(),
        io,
        sigma: state.config.ga.sigma,
        genome: e.genome.clone(),
        generation: e.generation,
        frames: state.frames,
        validation_mean: e.validation_mean,
        num_params: params.len(),
        param_hash: format!("{:016x}", param_hash(params)),
        config_hash: state.config.hash(),
        run_seed: state.config.seed,
        params: None,
    })
}

/// The name of a dense elite's parameter file beside `gen_NNNNN.json`.
fn elite_params_name(g: u64) -> String {
    format!("gen_{g:05}.safetensors")
}

/// Writes the current elite's files (`elites/gen_NNNNN.json` and `elite.json`, and a
/// dense elite's parameters beside them).
fn write_elite(
    ga: &dyn Strategy,
    eval: &mut dyn Evaluator,
    dir: &Path,
    generation: u64,
    io: IoShape,
) -> Result<(), RunError> {
    let state = ga.state();
    let Some(elite) = &state.elite else {
        return Ok(());
    };
    let sigma = state.config.ga.sigma;
    let params = match ga.elite_params() {
        Some(p) => p,
        None => eval.params(&elite.genome, sigma)?,
    };
    let Some(mut file) = elite_file(state, &params, io) else {
        return Ok(());
    };
    let name = elite_file_name(generation);
    let (mut kept, mut current) = (None, None);
    if elite.dense.is_some() {
        let pname = elite_params_name(generation);
        tensors::write(
            &dir.join(ELITES_DIR).join(&pname),
            &[(PARAMS_TENSOR, params.as_slice())],
        )?;
        kept = Some(pname.clone());
        current = Some(format!("{ELITES_DIR}/{pname}"));
    }
    file.params = kept;
    let text = json("the elite", &file, true)?;
    write_atomic(&dir.join(ELITES_DIR).join(name), text.as_bytes())?;
    file.params = current;
    let text = json("the elite", &file, true)?;
    write_atomic(&dir.join(ELITE_FILE), text.as_bytes())?;
    Ok(())
}

/// Writes the checkpoint: the strategy's vectors to a sidecar first (named with its
/// hash in the JSON), then the JSON atomically, then removes older sidecars.
fn write_checkpoint(ga: &dyn Strategy, dir: &Path) -> Result<(), RunError> {
    let vectors = ga.tensors();
    if vectors.is_empty() {
        write_atomic(
            &dir.join(CHECKPOINT_FILE),
            json("the checkpoint", ga.state(), false)?.as_bytes(),
        )?;
        return Ok(());
    }
    let mut state = ga.state().clone();
    let file = tensors_file_name(state.generation);
    let refs: Vec<(&str, &[f32])> = vectors
        .iter()
        .map(|(n, v)| (n.as_str(), v.as_slice()))
        .collect();
    let hash = tensors::write(&dir.join(&file), &refs)?;
    state.tensors = Some(TensorsRef {
        file: file.clone(),
        hash,
    });
    write_atomic(
        &dir.join(CHECKPOINT_FILE),
        json("the checkpoint", &state, false)?.as_bytes(),
    )?;
    remove_old_sidecars(dir, Some(&file))
}

/// Prints a line above the progress bars, or to stderr when they are hidden.
fn say(multi: &MultiProgress, line: String) {
    if multi.is_hidden() {
        eprintln!("{line}");
    } else {
        let _ = multi.println(line);
    }
}

fn style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar())
}

/// Drives `ga` with `eval` until the budget is spent, a stop is requested or
/// `opts.stop_after` generations ran; writes logs, elites and the checkpoint after every
/// generation, and the final evaluation at the end.
pub fn run_loop(
    mut ga: Box<dyn Strategy>,
    dir: &Path,
    eval: &mut dyn Evaluator,
    opts: &RunOptions,
) -> Result<(), RunError> {
    let io = eval.io();
    let cfg = ga.state().config.clone();
    // A shared MultiProgress (a study with several runs in flight) gets each run's bars
    // and lines prefixed with the run's folder name, so K runs stay readable.
    let multi = opts.progress.clone().unwrap_or_else(|| {
        let m = MultiProgress::new();
        if opts.quiet {
            m.set_draw_target(ProgressDrawTarget::hidden());
        }
        m
    });
    let tag = match &opts.progress {
        Some(_) => format!(
            "{} ",
            dir.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        ),
        None => String::new(),
    };
    say(
        &multi,
        format!(
            "run {} | {} | {} ({} params) | N={} T={} sigma={} | {} | budget {} frames",
            dir.display(),
            cfg.env.name(),
            cfg.net.tag(),
            eval.layout().total(),
            cfg.ga.population,
            cfg.ga.truncation,
            cfg.ga.sigma,
            eval.describe(),
            cfg.ga.frame_budget
        ),
    );
    // The budget bar counts frames as jobs finish, so it moves (and its ETA means
    // something) within a generation; at each generation's end it is set to the exact
    // count. With no budget it counts generations against the cap.
    let by_frames = cfg.ga.frame_budget > 0;
    let (total, done) = if by_frames {
        (cfg.ga.frame_budget, ga.state().frames)
    } else {
        (cfg.ga.max_generations, ga.state().generation)
    };
    let budget = multi.add(ProgressBar::new(total.max(1)).with_prefix(tag.clone()));
    budget.set_style(style(if by_frames {
        "{prefix}frames [{bar:40}] {human_pos}/{human_len} ({percent}%) {elapsed} eta {eta}"
    } else {
        "{prefix}generations [{bar:40}] {pos}/{len} {elapsed} eta {eta}"
    }));
    budget.set_position(done.min(total));
    budget.reset_eta();
    let jobs_log = JobsLog::start(dir.join(JOBS_CSV));
    let mut journal = Journal::open(dir)?;
    let mut ran = 0u64;
    let mut tb: Option<EventWriter> = None;
    while !ga.finished() && !opts.stopping() && opts.stop_after.is_none_or(|n| ran < n) {
        let start = std::time::Instant::now();
        // The part of this generation an earlier session played (its journaled jobs):
        // from the first one's start to the last one's end, added to this session's wall.
        let (mut earlier_start, mut earlier_end) = (f64::INFINITY, f64::NEG_INFINITY);
        let frames_before = ga.state().frames;
        let mut phases: Vec<(&str, f64)> = Vec::new();
        let mut returns: Vec<f64> = Vec::new();
        let log = loop {
            let batch = ga.ask();
            // The jobs of this batch a stopped session finished are in the journal: they
            // are not played again (their episodes are the same bits).
            let key = BatchTag::of(&batch);
            let mut played = journal.played(&key, &batch);
            let missing: Vec<usize> = (0..batch.jobs.len())
                .filter(|i| !played.contains_key(i))
                .collect();
            let sub = (!played.is_empty()).then(|| Batch {
                jobs: missing.iter().map(|&i| batch.jobs[i].clone()).collect(),
                ..batch.clone()
            });
            // The bar counts episodes (a cluster may split the batch's jobs), right below
            // its run's budget bar, wherever the other runs' bars are.
            let episodes: usize = batch.jobs.iter().map(|j| j.episode_seeds.len()).sum();
            let bar = multi.insert_after(
                &budget,
                ProgressBar::new(episodes as u64).with_prefix(tag.clone()),
            );
            bar.set_style(style(&format!(
                "  {{prefix}}gen {:>4} {:<8} [{{bar:30}}] {{pos}}/{{len}} episodes {{elapsed}}",
                batch.generation,
                batch.phase.label()
            )));
            if !played.is_empty() {
                let eps = played.values().map(|(e, _)| e);
                bar.inc(eps.clone().map(|e| e.len() as u64).sum());
                if by_frames {
                    budget.inc(eps.flatten().map(|e| e.frames).sum());
                }
                say(
                    &multi,
                    format!(
                        "{tag}gen {:>4} {}: {} of {} jobs from {JOURNAL_FILE}, {} to play",
                        batch.generation,
                        batch.phase.label(),
                        played.len(),
                        batch.jobs.len(),
                        missing.len()
                    ),
                );
            }
            let rows = Mutex::new(Vec::<(JobTime, usize, u64)>::new());
            let on_job = |time: &JobTime, episodes: &[Episode]| {
                // In the whole batch's numbering when only the missing jobs are played.
                let time = match &sub {
                    Some(_) => JobTime {
                        of_job: missing.get(time.of_job).copied().unwrap_or(usize::MAX),
                        ..time.clone()
                    },
                    None => time.clone(),
                };
                journal.record(&key, &time, episodes);
                bar.inc(episodes.len() as u64);
                let frames = episodes.iter().map(|e| e.frames).sum();
                if by_frames {
                    budget.inc(frames);
                }
                if let Ok(mut r) = rows.lock() {
                    r.push((time, episodes.len(), frames));
                }
            };
            let phase_start = std::time::Instant::now();
            let got = eval.evaluate(sub.as_ref().unwrap_or(&batch), &on_job)?;
            journal.check()?;
            phases.push((batch.phase.label(), phase_start.elapsed().as_secs_f64()));
            let mut rows = rows.into_inner().unwrap_or_default();
            let results: Vec<Vec<Episode>> = if sub.is_none() {
                got
            } else {
                let mut got = got.into_iter();
                (0..batch.jobs.len())
                    .map(|i| match played.remove(&i) {
                        Some((eps, parts)) => {
                            for r in &parts {
                                earlier_start = earlier_start.min(r.time.start);
                                earlier_end = earlier_end.max(r.time.end);
                            }
                            rows.extend(parts.into_iter().map(|r| {
                                let frames = r.episodes.iter().map(|e| e.frames).sum();
                                (r.time, r.episodes.len(), frames)
                            }));
                            eps
                        }
                        None => got.next().unwrap_or_default(),
                    })
                    .collect()
            };
            if batch.phase == crate::eval::Phase::Train {
                // Each individual's training return (its episodes' mean), for the histogram.
                returns = results
                    .iter()
                    .map(|eps| eps.iter().map(|e| e.ret).sum::<f64>() / eps.len().max(1) as f64)
                    .collect();
            }
            jobs_log.append(batch_rows(batch.generation, batch.phase, rows));
            bar.finish_and_clear();
            if let Some(log) = ga.tell(results)? {
                break log;
            }
            // The evolution strategies' update: its sum over the noise table on the
            // evaluator (a cluster's workers), then the optimiser here. Its jobs go to
            // `jobs.csv` as phase `update` (no episodes), for `deepga cluster-plan`.
            if let Some(sum) = ga.pending_sum() {
                let jobs = sum.jobs().len();
                let bar = multi.insert_after(
                    &budget,
                    ProgressBar::new(jobs as u64).with_prefix(tag.clone()),
                );
                bar.set_style(style(&format!(
                    "  {{prefix}}gen {:>4} update   [{{bar:30}}] {{pos}}/{{len}} blocks {{elapsed}}",
                    sum.generation
                )));
                let rows = Mutex::new(String::new());
                let on_job = |time: &JobTime, episodes: &[Episode]| {
                    bar.inc(1);
                    if let Ok(mut r) = rows.lock() {
                        r.push_str(&job_row(sum.generation, Phase::Update, time, episodes));
                    }
                };
                let phase_start = std::time::Instant::now();
                let values = eval.noise_sum(&sum, &on_job)?;
                let told = ga.tell_sum(values)?;
                phases.push((Phase::Update.label(), phase_start.elapsed().as_secs_f64()));
                jobs_log.append(rows.into_inner().unwrap_or_default());
                bar.finish_and_clear();
                if let Some(log) = told {
                    break log;
                }
            }
        };
        let wall = start.elapsed().as_secs_f64() + (earlier_end - earlier_start).max(0.0);
        let log = GenerationLog {
            wall_seconds: wall,
            frames_per_second: (log.frames - frames_before) as f64 / wall.max(1e-9),
            ..log
        };
        ga.add_wall_seconds(wall);
        ran += 1;
        append_line(&dir.join(LOG_CSV), &log.csv_row())?;
        append_line(&dir.join(LOG_JSONL), &json("a log row", &log, false)?)?;
        write_elite(ga.as_ref(), eval, dir, log.generation, io)?;
        // Before the checkpoint, like the logs: a resume drops what it does not cover.
        let mut values = tb_values(&log, &phases, &returns);
        values.extend(
            ga.scalars()
                .iter()
                .map(|(tag, v)| SummaryValue::scalar(tag, *v)),
        );
        tb_write(&mut tb, dir, log.frames, values)?;
        // Every row of this generation is on disk before the checkpoint covers it.
        jobs_log.sync()?;
        write_checkpoint(ga.as_ref(), dir)?;
        // The checkpoint covers the generation: its journal is done with.
        journal.clear()?;
        let state = ga.state();
        budget.set_position(
            if by_frames {
                state.frames
            } else {
                state.generation
            }
            .min(total),
        );
        say(&multi, format!(
            "{tag}gen {:>4} | frames {:>12} | elite {:>9.1} (val) | train best {:>8.1} mean {:>8.1} median {:>8.1} | {:>6.1} s | {:>7.0} frames/s",
            log.generation, log.frames, log.elite_validation_mean, log.train_best, log.train_mean, log.train_median, log.wall_seconds, log.frames_per_second
        ));
    }
    budget.finish_and_clear();
    if opts.stopping() {
        eprintln!(
            "stopped after generation {}: checkpoint written; continue with `deepga resume {}`",
            ga.state().generation.saturating_sub(1),
            dir.display()
        );
        return Ok(());
    }
    if ga.finished() && cfg.ga.final_eval_episodes > 0 && !dir.join(EVAL_FILE).exists() {
        let (frames, generation) = (ga.state().frames, ga.state().generation);
        final_evaluation(
            dir, &cfg, opts, eval, &jobs_log, generation, &mut tb, frames, &multi,
        )?;
    }
    Ok(())
}

/// Scores the run's last elite over the configured episodes into `eval.json`: on this
/// machine's threads, or on a cluster as a batch of one-episode jobs (phase `final`;
/// the workers play it under the same protocol, so the scores are the same bits).
/// Its mean goes to the event file first: a resume re-evaluates (and drops that event)
/// when `eval.json` is missing.
#[allow(clippy::too_many_arguments)]
fn final_evaluation(
    dir: &Path,
    cfg: &Config,
    opts: &RunOptions,
    eval: &mut dyn Evaluator,
    jobs_log: &JobsLog,
    generation: u64,
    tb: &mut Option<EventWriter>,
    frames: u64,
    multi: &MultiProgress,
) -> Result<(), RunError> {
    let path = dir.join(ELITE_FILE);
    let (file, params) = EliteFile::load(&path)?;
    let eval_opts = EvalOptions {
        protocol: Protocol::Thesis,
        episodes: cfg.ga.final_eval_episodes,
        eval_seed: DEFAULT_EVAL_SEED,
        threads: opts.threads.unwrap_or(cfg.ga.threads),
        lockstep: cfg.ga.lockstep,
        // The evaluation's own bar would draw over a shared MultiProgress.
        show_progress: !opts.quiet && opts.progress.is_none(),
    };
    if opts.progress.is_some() {
        say(
            multi,
            format!(
                "{}: final evaluation, {} episodes",
                dir.display(),
                eval_opts.episodes
            ),
        );
    }
    let label = path.display().to_string();
    let rows = Mutex::new(String::new());
    let on_job = |time: &JobTime, episodes: &[Episode]| {
        if let Ok(mut r) = rows.lock() {
            r.push_str(&job_row(generation, Phase::Final, time, episodes));
        }
    };
    let report = if eval.plays_final() {
        eval_opts.check()?;
        let (_, cap) = protocol_env(&file.env, eval_opts.protocol);
        let seeds = episode_seeds(eval_opts.eval_seed, eval_opts.episodes);
        // A dense elite (an evolution strategy's mean) is the batch's one dense member.
        let (pool, dense) = match file.params {
            Some(_) => (Vec::new(), vec![Dense::new(Arc::new(params.to_vec()))]),
            None => (vec![file.genome.clone()], Vec::new()),
        };
        let batch = Batch {
            generation,
            phase: Phase::Final,
            sigma: file.sigma,
            pool,
            dense,
            noise: None,
            jobs: seeds
                .iter()
                .map(|&s| Job {
                    recipe: Recipe::Cached(0),
                    episode_seeds: vec![s],
                    frame_cap: cap,
                    behaviour: false,
                })
                .collect(),
        };
        let eps: Vec<Episode> = eval
            .evaluate(&batch, &on_job)?
            .into_iter()
            .flatten()
            .collect();
        EvalReport::new(&label, &file, file.net.tag(), &eval_opts, cap, seeds, &eps)
    } else {
        evaluate_timed(&file, &params, &label, &eval_opts, &on_job)?
    };
    jobs_log.append(rows.into_inner().unwrap_or_default());
    jobs_log.sync()?;
    tb_write(
        tb,
        dir,
        frames,
        vec![SummaryValue::scalar(TB_FINAL, report.mean)],
    )?;
    write_atomic(
        &dir.join(EVAL_FILE),
        json("the evaluation", &report, true)?.as_bytes(),
    )?;
    let line = format!(
        "final elite (generation {}): {:.1} +- {:.1} over {} episodes (min {}, max {}) -> {}",
        file.generation,
        report.mean,
        report.std,
        report.scores.len(),
        report.min,
        report.max,
        dir.join(EVAL_FILE).display()
    );
    // Above the other runs' bars when they share the terminal; stdout otherwise.
    if opts.progress.is_some() && !multi.is_hidden() {
        let _ = multi.println(line);
    } else {
        println!("{line}");
    }
    Ok(())
}
