//! Run folders and the loop that drives the GA: `results/<task>-<arch>-<seed>-<time>/`
//! with the resolved config, the per-generation logs (CSV and JSONL), the checkpoint,
//! every generation's elite and the final evaluation ([`super::log`] names the files).
//!
//! A run killed at any point and resumed ends exactly as one never interrupted: the
//! checkpoint is written atomically after the logs and elites, and a resume drops log
//! rows of generations the checkpoint does not cover. A folder killed before its first
//! checkpoint (its `config.toml` written, no `checkpoint.json`) resumes at generation 0.
use super::log::{
    elite_file_name, CHECKPOINT_FILE, CONFIG_FILE, ELITES_DIR, ELITE_FILE, EVAL_FILE, LOG_CSV,
    LOG_JSONL,
};
use super::{stop_requested, Ga, GaError, GaState, GenerationLog, LOG_COLUMNS};
use crate::cluster::master::RedisEvaluator;
use crate::cluster::{ClusterError, ClusterOptions};
use crate::config::{Config, ConfigError};
use crate::eval::score::{evaluate, EvalOptions, Protocol, DEFAULT_EVAL_SEED};
use crate::eval::{EvalError, Evaluator, LocalEvaluator};
use crate::genome::elite::{EliteError, EliteFile, ELITE_FORMAT, ELITE_VERSION};
use crate::genome::param_hash;
use crate::nn::IoShape;
use crate::output::{
    append_line, create_new_dir, read_text, remove_stale_temps, timestamp, write_atomic, FileError,
    FolderLock,
};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::{Path, PathBuf};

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
}

/// The evaluator a run uses: this machine's threads, or the cluster's workers.
fn evaluator(cfg: &Config, dir: &Path, opts: &RunOptions) -> Result<Box<dyn Evaluator>, RunError> {
    Ok(match &opts.cluster {
        None => Box::new(LocalEvaluator::new(
            &cfg.env,
            &cfg.net,
            cfg.ga.threads,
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

/// The network's tag, with `-rs` for random search.
pub fn run_tag(cfg: &Config) -> String {
    match cfg.ga.algorithm {
        crate::config::Algorithm::Ga => cfg.net.tag(),
        crate::config::Algorithm::RandomSearch => format!("{}-rs", cfg.net.tag()),
    }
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
    // The evaluator first: an unreachable cluster or a missing ROM leaves no folder.
    let mut eval = evaluator(&cfg, &dir, opts)?;
    create_new_dir(&dir)?;
    let _lock = FolderLock::acquire(&dir)?;
    crate::provenance::record(&dir, &session_command("train", opts))?;
    write_atomic(&dir.join(CONFIG_FILE), cfg.to_toml().as_bytes())?;
    start_logs(&dir)?;
    run_loop(GaState::new(cfg), &dir, eval.as_mut(), opts)?;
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

/// Continues a run from its checkpoint (or from generation 0, see [`load_state`]).
pub fn resume(dir: &Path, opts: &RunOptions) -> Result<(), RunError> {
    let state = load_state(dir)?;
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
    }
    let mut eval = evaluator(&state.config, dir, opts)?;
    run_loop(state, dir, eval.as_mut(), opts)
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
    })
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
    state: GaState,
    dir: &Path,
    eval: &mut dyn Evaluator,
    opts: &RunOptions,
) -> Result<(), RunError> {
    let io = eval.io();
    let cfg = state.config.clone();
    let multi = MultiProgress::new();
    if opts.quiet {
        multi.set_draw_target(ProgressDrawTarget::hidden());
    }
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
    let mut ga = Ga::new(state);
    // The budget bar counts frames as jobs finish, so it moves (and its ETA means
    // something) within a generation; at each generation's end it is set to the exact
    // count. With no budget it counts generations against the cap.
    let by_frames = cfg.ga.frame_budget > 0;
    let (total, done) = if by_frames {
        (cfg.ga.frame_budget, ga.state().frames)
    } else {
        (cfg.ga.max_generations, ga.state().generation)
    };
    let budget = multi.add(ProgressBar::new(total.max(1)));
    budget.set_style(style(if by_frames {
        "frames [{bar:40}] {human_pos}/{human_len} ({percent}%) {elapsed} eta {eta}"
    } else {
        "generations [{bar:40}] {pos}/{len} {elapsed} eta {eta}"
    }));
    budget.set_position(done.min(total));
    budget.reset_eta();
    let mut ran = 0u64;
    while !ga.finished() && !stop_requested() && opts.stop_after.is_none_or(|n| ran < n) {
        let start = std::time::Instant::now();
        let frames_before = ga.state().frames;
        let log = loop {
            let batch = ga.ask();
            let bar = multi.add(ProgressBar::new(batch.jobs.len() as u64));
            bar.set_style(style(&format!(
                "  gen {:>4} {:<8} [{{bar:30}}] {{pos}}/{{len}} {{elapsed}}",
                batch.generation,
                batch.phase.label()
            )));
            let on_job = |_time: &crate::eval::JobTime, episodes: &[crate::eval::Episode]| {
                bar.inc(1);
                if by_frames {
                    budget.inc(episodes.iter().map(|e| e.frames).sum());
                }
            };
            let results = eval.evaluate(&batch, &on_job)?;
            bar.finish_and_clear();
            if let Some(log) = ga.tell(results)? {
                break log;
            }
        };
        let wall = start.elapsed().as_secs_f64();
        let log = GenerationLog {
            wall_seconds: wall,
            frames_per_second: (log.frames - frames_before) as f64 / wall.max(1e-9),
            ..log
        };
        ga.add_wall_seconds(wall);
        ran += 1;
        append_line(&dir.join(LOG_CSV), &log.csv_row())?;
        append_line(&dir.join(LOG_JSONL), &json("a log row", &log, false)?)?;
        let state = ga.state();
        if let Some(elite) = &state.elite {
            let params = eval.params(&elite.genome, cfg.ga.sigma)?;
            if let Some(file) = elite_file(state, &params, io) {
                let text = json("the elite", &file, true)?;
                let name = elite_file_name(log.generation);
                write_atomic(&dir.join(ELITES_DIR).join(name), text.as_bytes())?;
                write_atomic(&dir.join(ELITE_FILE), text.as_bytes())?;
            }
        }
        write_atomic(
            &dir.join(CHECKPOINT_FILE),
            json("the checkpoint", state, false)?.as_bytes(),
        )?;
        budget.set_position(
            if by_frames {
                state.frames
            } else {
                state.generation
            }
            .min(total),
        );
        say(&multi, format!(
            "gen {:>4} | frames {:>12} | elite {:>9.1} (val) | train best {:>8.1} mean {:>8.1} median {:>8.1} | {:>6.1} s | {:>7.0} frames/s",
            log.generation, log.frames, log.elite_validation_mean, log.train_best, log.train_mean, log.train_median, log.wall_seconds, log.frames_per_second
        ));
    }
    budget.finish_and_clear();
    if stop_requested() {
        eprintln!(
            "stopped after generation {}: checkpoint written; continue with `deepga resume {}`",
            ga.state().generation.saturating_sub(1),
            dir.display()
        );
        return Ok(());
    }
    if ga.finished() && cfg.ga.final_eval_episodes > 0 && !dir.join(EVAL_FILE).exists() {
        final_evaluation(dir, &cfg, opts)?;
    }
    Ok(())
}

/// Scores the run's last elite over the configured episodes into `eval.json`.
fn final_evaluation(dir: &Path, cfg: &Config, opts: &RunOptions) -> Result<(), RunError> {
    let path = dir.join(ELITE_FILE);
    let (file, params) = EliteFile::load(&path)?;
    let eval_opts = EvalOptions {
        protocol: Protocol::Thesis,
        episodes: cfg.ga.final_eval_episodes,
        eval_seed: DEFAULT_EVAL_SEED,
        threads: cfg.ga.threads,
        lockstep: cfg.ga.lockstep,
        show_progress: !opts.quiet,
    };
    let report = evaluate(&file, &params, &path.display().to_string(), &eval_opts)?;
    write_atomic(
        &dir.join(EVAL_FILE),
        json("the evaluation", &report, true)?.as_bytes(),
    )?;
    println!(
        "final elite (generation {}): {:.1} +- {:.1} over {} episodes (min {}, max {}) -> {}",
        file.generation,
        report.mean,
        report.std,
        report.scores.len(),
        report.min,
        report.max,
        dir.join(EVAL_FILE).display()
    );
    Ok(())
}
