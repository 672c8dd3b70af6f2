//! `deepga study PLAN.toml`: a plan of runs (games x variants x seeds) expanded into run
//! folders under one results tree, run one after another (or K at a time with
//! `--concurrent K`, see [`run_study`]), then tabulated and plotted.
//!
//! A plan (`configs/chapter7/study.toml` is the thesis' chapter 7):
//!
//! ```toml
//! results = "results/chapter7"      # the results tree, relative to the working folder
//! games = ["frostbite", "alien"]
//! seeds = [1, 2, 3, 4, 5]
//! set = []                          # overrides for every run (`--set` syntax)
//! published = true                  # add the thesis' numbers to the table
//!
//! [[variant]]
//! name = "standard"                 # the folder name of the variant's runs
//! config = "{game}-standard.toml"   # relative to the plan's folder; `{game}` replaced
//!
//! [[variant]]
//! name = "released"
//! config = "{game}-released.toml"
//! set = []                          # overrides for this variant only
//! ```
//!
//! A variant without `config` starts from the embedded default. Every run's config is
//! that file with the plan's `set`, the variant's `set`, `env.game = <game>` and
//! `seed = <seed>` applied, in that order. Its folder is (the last part alone unique in
//! the study, for anything that names a run by its folder's name)
//! `<results>/<game>/<variant>/<game>-<variant>-seed-<seed>`, so the same command finds its runs again:
//! a run whose `eval.json` exists is finished and skipped, a run folder without it is
//! resumed ([`crate::ga::run::resume`]), a missing one is trained
//! ([`crate::ga::run::train`]) — the functions `deepga train` and `deepga resume` use.
//! A run folder made from another config is refused (the message names it): a study
//! never mixes configs in one folder. `ga.threads` and `ga.lockstep` may differ, since
//! they never change a result.
//!
//! The report goes to `<results>/report/`: `table.csv`, `table.md`, one PNG per game
//! and network size and the HTML page `index.html` ([`report::html`]), replaced at each invocation (the study owns those files; nothing
//! else in the folder is touched).
use crate::config::{Config, ConfigError, DEFAULT_CONFIG};
use crate::ga::log::{CONFIG_FILE, EVAL_FILE};
use crate::ga::run::{load_state, resume, train, RunError, RunOptions};
use crate::output::{FileError, FolderLock};
use crate::report::{self, ReportError, TableReport};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// Errors of a study; each displays as one line naming the file and the fix.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("cannot read plan {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("malformed plan {path}: {msg}")]
    Parse { path: PathBuf, msg: String },
    #[error("invalid plan {path}: {msg}")]
    Invalid { path: PathBuf, msg: String },
    #[error("plan {plan}, game {game}, variant {variant}: {source}")]
    Config {
        plan: PathBuf,
        game: String,
        variant: String,
        source: Box<ConfigError>,
    },
    #[error("{}: made by another config than the plan's (first difference: {line}); move the folder away or restore the plan", .dir.display())]
    Differs { dir: PathBuf, line: String },
    #[error("{}: exists but is not a run folder (no {CONFIG_FILE}); move it away", .0.display())]
    NotARun(PathBuf),
    #[error("{}: {source}", .dir.display())]
    Run { dir: PathBuf, source: Box<RunError> },
    #[error(transparent)]
    Report(#[from] ReportError),
    #[error("cannot start a thread for a run: {0}; run fewer at once (--concurrent)")]
    Spawn(String),
    #[error("cannot clear the old report file {}: {source}", .path.display())]
    Clear {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// A plan as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// The results tree, relative to the working folder.
    pub results: PathBuf,
    /// Games (any name `env.game` takes).
    pub games: Vec<String>,
    /// Run seeds.
    pub seeds: Vec<u64>,
    /// Overrides for every run.
    #[serde(default)]
    pub set: Vec<String>,
    /// Add the thesis' published numbers to the table.
    #[serde(default)]
    pub published: bool,
    /// The variants, each compared with the one named `standard` in the table.
    #[serde(rename = "variant")]
    pub variants: Vec<PlanVariant>,
}

/// One variant of a plan.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanVariant {
    /// Folder name of its runs (letters, digits, `-`, `_`).
    pub name: String,
    /// Config file, relative to the plan's folder, `{game}` replaced by the game.
    #[serde(default)]
    pub config: Option<String>,
    /// Overrides for this variant.
    #[serde(default)]
    pub set: Vec<String>,
}

/// One run of an expanded plan.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedRun {
    pub game: String,
    pub variant: String,
    pub seed: u64,
    /// `<results>/<game>/<variant>/<game>-<variant>-seed-<seed>`.
    pub dir: PathBuf,
    pub config: Config,
}

/// What a study does with a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// `eval.json` exists: nothing to do.
    Skip,
    /// The folder exists without `eval.json`: continue it.
    Resume,
    /// No folder yet: train.
    Train,
    /// Another process (a second study, a `deepga resume`) is writing the folder: left
    /// to it.
    Held,
}

impl Action {
    pub fn label(self) -> &'static str {
        match self {
            Action::Skip => "finished, skipped",
            Action::Resume => "resuming",
            Action::Train => "training",
            Action::Held => "held by another process, skipped",
        }
    }
}

/// Reads a plan file.
pub fn load_plan(path: &Path) -> Result<Plan, StudyError> {
    let text = std::fs::read_to_string(path).map_err(|source| StudyError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    toml::from_str(&text).map_err(|e: toml::de::Error| StudyError::Parse {
        path: path.to_path_buf(),
        msg: e.message().split_whitespace().collect::<Vec<_>>().join(" "),
    })
}

/// Expands a plan (read from `plan_path`) into its runs, games outermost, then
/// variants, then seeds. Every config is built and validated before any run starts.
pub fn expand(plan: &Plan, plan_path: &Path) -> Result<Vec<PlannedRun>, StudyError> {
    let invalid = |msg: String| StudyError::Invalid {
        path: plan_path.to_path_buf(),
        msg,
    };
    if plan.games.is_empty() || plan.seeds.is_empty() || plan.variants.is_empty() {
        return Err(invalid(
            "games, seeds and [[variant]] must each list at least one entry".into(),
        ));
    }
    let mut names: Vec<&str> = Vec::new();
    for v in &plan.variants {
        let ok = !v.name.is_empty()
            && v.name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !ok || v.name == "report" {
            return Err(invalid(format!(
                "variant name {:?}: use letters, digits, - and _ (it names a folder; not `report`)",
                v.name
            )));
        }
        if names.contains(&v.name.as_str()) {
            return Err(invalid(format!("variant {:?} is listed twice", v.name)));
        }
        names.push(&v.name);
    }
    let mut seen = std::collections::HashSet::new();
    for &s in &plan.seeds {
        if !seen.insert(s) {
            return Err(invalid(format!("seed {s} is listed twice")));
        }
    }
    let base = plan_path.parent().unwrap_or(Path::new("."));
    let mut runs = Vec::new();
    for game in &plan.games {
        let rom = crate::atari::games::parse_game(game)
            .map_err(|e| invalid(format!("game {game:?}: {e}")))?
            .rom;
        crate::atari::games::find_rom(&crate::atari::games::rom_dir(), &rom)
            .map_err(|e| invalid(format!("game {game:?}: {e}")))?;
        if plan.games.iter().filter(|g| *g == game).count() > 1 {
            return Err(invalid(format!("game {game:?} is listed twice")));
        }
        for v in &plan.variants {
            for &seed in &plan.seeds {
                let mut overrides = plan.set.clone();
                overrides.extend(v.set.iter().cloned());
                overrides.push(format!("env.game={}", toml_string(game)));
                overrides.push(format!("seed={seed}"));
                let err = |source| StudyError::Config {
                    plan: plan_path.to_path_buf(),
                    game: game.clone(),
                    variant: v.name.clone(),
                    source: Box::new(source),
                };
                let config = match &v.config {
                    Some(c) => {
                        let path = base.join(c.replace("{game}", game));
                        Config::load(&path, &overrides).map_err(err)?
                    }
                    None => Config::from_str_with(DEFAULT_CONFIG, "<embedded default>", &overrides)
                        .map_err(err)?,
                };
                runs.push(PlannedRun {
                    game: rom.clone(),
                    variant: v.name.clone(),
                    seed,
                    dir: plan
                        .results
                        .join(&rom)
                        .join(&v.name)
                        .join(format!("{rom}-{}-seed-{seed}", v.name)),
                    config,
                });
            }
        }
    }
    Ok(runs)
}

fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// The config as compared between a plan and a run folder: thread count and lockstep
/// width never change a result, so they do not count.
fn comparable(c: &Config) -> String {
    let mut c = c.clone();
    c.ga.threads = 0;
    c.ga.lockstep = 1;
    c.to_toml()
}

/// What the study will do with `run` (checking that an existing folder holds the plan's
/// config).
pub fn action(run: &PlannedRun) -> Result<Action, StudyError> {
    if run.dir.join(EVAL_FILE).is_file() {
        return Ok(Action::Skip);
    }
    if !run.dir.exists() {
        return Ok(Action::Train);
    }
    if FolderLock::holder(&run.dir).is_some() {
        return Ok(Action::Held);
    }
    if !run.dir.join(CONFIG_FILE).is_file() {
        return Err(StudyError::NotARun(run.dir.clone()));
    }
    let state = load_state(&run.dir).map_err(|source| StudyError::Run {
        dir: run.dir.clone(),
        source: Box::new(source),
    })?;
    let (have, want) = (comparable(&state.config), comparable(&run.config));
    if have != want {
        let line = have
            .lines()
            .zip(want.lines())
            .find(|(a, b)| a != b)
            .map(|(a, b)| format!("folder `{a}`, plan `{b}`"))
            .unwrap_or_else(|| "the number of keys".into());
        return Err(StudyError::Differs {
            dir: run.dir.clone(),
            line,
        });
    }
    Ok(Action::Resume)
}

/// Plays one run of the plan locally. This is the seam for other executors (a cluster
/// evaluator): the run goes through the same [`train`] and [`resume`] as `deepga train`
/// and `deepga resume`, whose evaluator is the only part that changes.
pub fn run_one(run: &PlannedRun, action: Action, opts: &RunOptions) -> Result<(), StudyError> {
    let wrap = |source| StudyError::Run {
        dir: run.dir.clone(),
        source: Box::new(source),
    };
    match action {
        Action::Skip | Action::Held => Ok(()),
        Action::Resume => resume(&run.dir, opts).map_err(wrap),
        Action::Train => {
            let root = run.dir.parent().unwrap_or(Path::new("."));
            train(run.config.clone(), root, Some(&run.dir), opts)
                .map(|_| ())
                .map_err(wrap)
        }
    }
}

/// What a study did.
#[derive(Debug, Clone)]
pub struct StudyReport {
    /// Each run with what was done to it, in plan order.
    pub runs: Vec<(PlannedRun, Action)>,
    /// Whether a stop was requested before every run finished.
    pub stopped: bool,
    /// The table over the results tree (when every run finished).
    pub table: Option<TableReport>,
    /// The charts written.
    pub charts: Vec<PathBuf>,
}

impl StudyReport {
    /// The report of a study stopped (Ctrl-C) after the runs `done`: no table, no charts.
    fn stopped(done: Vec<(PlannedRun, Action)>) -> Self {
        Self {
            runs: done,
            stopped: true,
            table: None,
            charts: Vec::new(),
        }
    }
}

/// Whether another process holds `dir`, allowing it a second to take the lock of the
/// folder it has just created (`train` creates the folder, then locks it).
fn held_by_another(dir: &Path) -> bool {
    (0..20).any(|i| {
        if i > 0 {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        FolderLock::holder(dir).is_some()
    })
}

/// Runs a plan: its runs in plan order, `concurrent` of them in flight at once (each
/// on its own thread of this process, through [`run_one`]; the rest queued), then the
/// table and the plots over the results tree. `on_run` is told each run as it leaves
/// the queue (in plan order). A stop request (Ctrl-C) ends every run in flight after
/// its current generation's checkpoint and starts no other, without the report; so
/// does a run that fails, whose error is then returned once the others have stopped.
///
/// Locally (`opts.cluster` is `None`) runs in flight split their threads: with K runs
/// at once, slot `s` of K gets `T / K` threads (one more for the first `T % K` slots,
/// at least one), where T is the run's `ga.threads` (0 = one per core). A run's results
/// never depend on its thread count, so the study equals the sequential one. On a
/// cluster each run in flight gets its own evaluator on the workers, as
/// `deepga train --redis` does.
pub fn run_study(
    plan: &Plan,
    plan_path: &Path,
    opts: &RunOptions,
    concurrent: usize,
    on_run: impl FnMut(usize, usize, &PlannedRun, Action) + Send,
) -> Result<StudyReport, StudyError> {
    let planned = expand(plan, plan_path)?;
    // Check every existing folder before spending any time.
    let actions: Vec<Action> = planned.iter().map(action).collect::<Result<_, _>>()?;
    let n = planned.len();
    let k = concurrent.clamp(1, n.max(1));
    let queue = Mutex::new((planned.into_iter().zip(actions).enumerate(), on_run));
    let done: Mutex<Vec<(usize, PlannedRun, Action)>> = Mutex::new(Vec::new());
    let first_error: Mutex<Option<StudyError>> = Mutex::new(None);
    // Set by a failed run: the others stop after their checkpoints.
    let failed = Arc::new(AtomicBool::new(false));
    let stopping = || crate::ga::stop_requested() || failed.load(Ordering::SeqCst);
    std::thread::scope(|s| {
        for slot in 0..k {
            let (queue, done, first_error, failed) = (&queue, &done, &first_error, &failed);
            let stopping = &stopping;
            // The main thread's stack size, not a spawned thread's 2 MiB default.
            let builder = std::thread::Builder::new()
                .name(format!("study-{slot}"))
                .stack_size(8 << 20);
            let spawned = builder.spawn_scoped(s, move || loop {
                // Taken and announced under one lock, so the queue leaves in plan order.
                let next = {
                    let Ok(mut q) = queue.lock() else { return };
                    if stopping() {
                        return;
                    }
                    let (iter, on_run) = &mut *q;
                    let Some((i, (run, act))) = iter.next() else {
                        return;
                    };
                    // Another study on the same plan may have taken or finished the run
                    // since.
                    let act = if act == Action::Skip {
                        act
                    } else {
                        match action(&run) {
                            Ok(a) => a,
                            Err(e) => {
                                failed.store(true, Ordering::SeqCst);
                                if let Ok(mut f) = first_error.lock() {
                                    f.get_or_insert(e);
                                }
                                return;
                            }
                        }
                    };
                    on_run(i, n, &run, act);
                    (i, run, act)
                };
                let (i, run, act) = next;
                let mut o = opts.clone();
                o.stop = Some(failed.clone());
                if o.cluster.is_none() && k > 1 {
                    o.threads = Some(slot_threads(
                        resolve_threads(run.config.ga.threads),
                        k,
                        slot,
                    ));
                }
                let result = match run_one(&run, act, &o) {
                    // Taken by another process between the check and the start: its lock
                    // (`resume`) or its new folder (`train`).
                    Err(StudyError::Run { source, .. })
                        if matches!(
                            *source,
                            RunError::File(FileError::Locked { .. } | FileError::Exists(_))
                        ) && held_by_another(&run.dir) =>
                    {
                        if let Ok(mut q) = queue.lock() {
                            (q.1)(i, n, &run, Action::Held);
                        }
                        Ok(Action::Held)
                    }
                    r => r.map(|()| act),
                };
                match result {
                    Ok(act) => {
                        if let Ok(mut d) = done.lock() {
                            d.push((i, run, act));
                        }
                    }
                    Err(e) => {
                        failed.store(true, Ordering::SeqCst);
                        if let Ok(mut f) = first_error.lock() {
                            f.get_or_insert(e);
                        }
                        return;
                    }
                }
            });
            if let Err(e) = spawned {
                failed.store(true, Ordering::SeqCst);
                if let Ok(mut f) = first_error.lock() {
                    f.get_or_insert(StudyError::Spawn(e.to_string()));
                }
            }
        }
    });
    if let Some(e) = first_error.into_inner().ok().flatten() {
        return Err(e);
    }
    let mut done = done.into_inner().unwrap_or_default();
    done.sort_by_key(|(i, _, _)| *i);
    let done: Vec<(PlannedRun, Action)> = done.into_iter().map(|(_, r, a)| (r, a)).collect();
    // The report waits for every run: the runs other processes hold are not finished.
    if crate::ga::stop_requested() || done.len() < n || done.iter().any(|(_, a)| *a == Action::Held)
    {
        return Ok(StudyReport::stopped(done));
    }
    let out = plan.results.join("report");
    clear_report(&out)?;
    let table = report::table(&plan.results, &out, plan.published)?;
    let charts = report::plot(&plan.results, &out, 1)?;
    report::html::write_report(
        &plan.results,
        &out,
        plan.published,
        &report::seeds::SeedOptions::default(),
    )?;
    Ok(StudyReport {
        runs: done,
        stopped: false,
        table: Some(table),
        charts,
    })
}

/// A config's `ga.threads` as a count (0 = one per core).
fn resolve_threads(threads: usize) -> usize {
    if threads > 0 {
        return threads;
    }
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// The threads of slot `slot` when `k` runs share `total`: `total / k`, one more for
/// the first `total % k` slots, at least one (more runs than threads oversubscribe).
pub fn slot_threads(total: usize, k: usize, slot: usize) -> usize {
    let k = k.max(1);
    (total / k + usize::from(slot < total % k)).max(1)
}

/// Removes the files a previous study report wrote (`table.csv`, `table.md`, `*.png`).
fn clear_report(out: &Path) -> Result<(), StudyError> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Ok(());
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().to_string();
        let ours = name == report::TABLE_CSV
            || name == report::TABLE_MD
            || report::SEEDS_FILES.contains(&name.as_str())
            || name == report::html::REPORT_HTML
            || p.extension().is_some_and(|x| x == "png");
        if ours && p.is_file() {
            std::fs::remove_file(&p).map_err(|source| StudyError::Clear { path: p, source })?;
        }
    }
    Ok(())
}
