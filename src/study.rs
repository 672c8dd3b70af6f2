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
//!                                    # (`baseline = "NAME"` at the top: the variant the
//!                                    # report compares the others with; `standard` by default)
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
    #[error("cannot record the elite GIF {}: {msg}", .path.display())]
    Gif { path: PathBuf, msg: String },
    #[error("cannot write {}: {source}", .path.display())]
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
    /// The variant the others are compared with in the report (default `standard`);
    /// e.g. `"ga"` in a plan of algorithms.
    #[serde(default)]
    pub baseline: Option<String>,
    /// The variants, each compared with the baseline in the table.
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

/// What the command line changes in a plan (`deepga study PLAN --set ... --out DIR
/// --only ...`), applied by [`Steer::apply`] before the plan is expanded.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Steer {
    /// Overrides for every run, applied after the plan's and the variant's own `set`
    /// (so a pilot's `ga.frame_budget=...` wins).
    pub set: Vec<String>,
    /// The results tree instead of the plan's `results`.
    pub out: Option<PathBuf>,
    /// `--only`: `key=value` items, comma-separated; the keys `game`, `variant` and
    /// `seed` (a number or an inclusive range `A..B`); a key given twice keeps either
    /// value. The plan keeps only the games, variants and seeds that match.
    pub only: Vec<String>,
}

impl Steer {
    /// The plan with these changes; `plan_path` names the plan in errors.
    pub fn apply(&self, plan: &Plan, plan_path: &Path) -> Result<Plan, StudyError> {
        let invalid = |msg: String| StudyError::Invalid {
            path: plan_path.to_path_buf(),
            msg,
        };
        let mut plan = plan.clone();
        if let Some(out) = &self.out {
            plan.results = out.clone();
        }
        for v in &mut plan.variants {
            v.set.extend(self.set.iter().cloned());
        }
        let (mut games, mut variants, mut seeds): (Vec<String>, Vec<String>, Vec<(u64, u64)>) =
            Default::default();
        for item in self.only.iter().flat_map(|o| o.split(',')) {
            let item = item.trim();
            if item.is_empty() {
                continue;
            }
            let bad = || {
                invalid(format!(
                    "--only {item:?}: write game=NAME, variant=NAME or seed=N / seed=A..B, comma-separated"
                ))
            };
            let (k, v) = item.split_once('=').ok_or_else(bad)?;
            match k.trim() {
                "game" => games.push(
                    crate::atari::games::parse_game(v.trim())
                        .map_err(|e| invalid(format!("--only {item:?}: {e}")))?
                        .rom,
                ),
                "variant" => variants.push(v.trim().to_string()),
                "seed" => {
                    let v = v.trim();
                    let (a, b) = v.split_once("..").unwrap_or((v, v));
                    let a: u64 = a.trim().parse().map_err(|_| bad())?;
                    let b: u64 = b.trim().parse().map_err(|_| bad())?;
                    seeds.push((a.min(b), a.max(b)));
                }
                _ => return Err(bad()),
            }
        }
        if !games.is_empty() {
            plan.games.retain(|g| {
                crate::atari::games::parse_game(g).is_ok_and(|p| games.contains(&p.rom))
            });
        }
        if !variants.is_empty() {
            for v in &variants {
                if !plan.variants.iter().any(|p| &p.name == v) {
                    return Err(invalid(format!(
                        "--only variant={v}: the plan has no such variant (it has {})",
                        plan.variants
                            .iter()
                            .map(|p| p.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )));
                }
            }
            plan.variants.retain(|p| variants.contains(&p.name));
        }
        if !seeds.is_empty() {
            plan.seeds
                .retain(|s| seeds.iter().any(|(a, b)| (a..=b).contains(&s)));
        }
        if !self.only.is_empty() && (plan.games.is_empty() || plan.seeds.is_empty()) {
            return Err(invalid(format!(
                "--only {}: no run of the plan matches",
                self.only.join(",")
            )));
        }
        Ok(plan)
    }
}

/// Records the plan's variant name of each of `runs` in the results tree's
/// [`report::runs::STUDY_FILE`] (kept entries of other plans that share the tree), so
/// that `table`, `plot`, `report` and `status` name each column as the plan does.
pub fn record_variants(results: &Path, runs: &[PlannedRun]) -> Result<(), StudyError> {
    let path = results.join(report::runs::STUDY_FILE);
    let mut names = if path.is_file() {
        report::runs::read_study_file(&path)?
    } else {
        Default::default()
    };
    let before = names.clone();
    for r in runs {
        let rel = r.dir.strip_prefix(results).unwrap_or(&r.dir);
        names.insert(rel.to_string_lossy().to_string(), r.variant.clone());
    }
    if names == before && path.is_file() {
        return Ok(());
    }
    std::fs::create_dir_all(results).map_err(|source| StudyError::Clear {
        path: results.to_path_buf(),
        source,
    })?;
    crate::output::write_atomic(&path, report::runs::study_file_text(&names).as_bytes())
        .map_err(|e| StudyError::Report(e.into()))
}

/// One run of `deepga study --dry-run`: what would be done and what it would cost.
#[derive(Debug, Clone, PartialEq)]
pub struct DryRun {
    pub run: PlannedRun,
    pub action: Action,
    /// The run's frame budget (0: none, capped by generations).
    pub frames: u64,
    /// Frames already spent (from the folder's `log.csv`, and its journal's for the
    /// generation in flight).
    pub frames_done: u64,
    /// Frames per second assumed for the run on this machine.
    pub rate: f64,
    /// Where `rate` comes from.
    pub rate_source: String,
    /// Projected wall seconds of what is left (the runs one after another), in whole
    /// generations of the recorded (or assumed) frames per generation.
    pub seconds: f64,
    /// Projected disk of the finished run folder, bytes.
    pub disk_bytes: u64,
}

/// Per-core end-to-end frames/s of `deepga bench` on an AMD EPYC Zen 3 (AVX2) with 2
/// cores, 2026-12 (docs/performance.md, "What a chapter-7 study costs"; the libtorch
/// figures are the bench's ratio to the ale-py + PyTorch loop times the loop's rate):
/// the fallback of [`dry_run`] when the results tree has no recorded run of the variant.
/// The author's other variants are taken at `released`'s cost; a Small net with a
/// recurrent layer at the Small rate times the Large net's recurrent/standard ratio.
fn bench_rate(c: &Config) -> f64 {
    use crate::nn::{Arch, ConvImpl, Recurrent, RecurrentConv};
    let n = &c.net;
    let standard = match (n.arch, n.conv_impl) {
        (Arch::Large, ConvImpl::Direct) => 3548.0,
        (Arch::Large, _) => 2343.0,
        (_, ConvImpl::Direct) => 6742.0,
        _ => 4223.0,
    };
    let factor = match n.recurrent {
        Recurrent::None => 1.0,
        Recurrent::Thesis => 3047.0 / 3548.0,
        _ if n.recurrent_conv == RecurrentConv::Winograd => 2023.0 / 3548.0,
        _ => 1283.0 / 3548.0,
    };
    standard * factor
}

/// Frames of one episode assumed by [`dry_run`]'s disk estimate when no run of the
/// variant has been recorded (Atari episodes under the thesis protocol are mostly
/// 1,000 to 10,000 frames; a recorded run replaces it).
const ASSUMED_EPISODE_FRAMES: f64 = 2500.0;

/// Bytes a generation adds to a run folder besides its elite file: `jobs.csv` (about 60
/// bytes a job), `log.csv` and `log.jsonl` (about 400 bytes), TensorBoard (about 300).
fn generation_bytes(c: &Config) -> f64 {
    let jobs = c.ga.population + c.ga.elite_candidates;
    60.0 * jobs as f64 + 700.0
}

/// Bytes of a run's elite files and checkpoint vectors after `generations`. A seed-chain
/// elite grows by one seed (about 22 bytes) a generation. An algorithm without chains (the
/// ES family) writes its elite's whole vector every generation (`elites/gen_NNNNN
/// .safetensors`, 4 bytes a parameter) and keeps one checkpoint sidecar: each mean of its
/// meta-population with the optimiser's two moment vectors (Adam; docs/algorithms.md).
/// The parameter count is the Atari one (18 actions) the cluster plan also uses.
fn elite_bytes(c: &Config, generations: f64) -> f64 {
    use crate::config::Algorithm;
    if c.ga.algorithm.uses_chains() {
        return generations * (1000.0 + 11.0 * generations);
    }
    let vector = crate::nn::layout(&c.net, crate::report::plan::ATARI_IO).total() as f64 * 4.0;
    let means = match c.ga.algorithm {
        Algorithm::NsEs | Algorithm::NsrEs | Algorithm::NsraEs => c.ns.meta_population as f64,
        _ => 1.0,
    };
    generations * (vector + 1000.0) + 3.0 * vector * means
}

/// `deepga study PLAN --dry-run`: every run of the plan with what the study would do,
/// its frames, the projected wall time on this machine (from the recorded
/// `frames_per_second` of the tree's runs of the same variant and game when there are
/// any, else from [`bench_rate`] per core times this machine's logical CPUs) and the
/// disk it would take. Nothing is written.
pub fn dry_run(plan: &Plan, plan_path: &Path) -> Result<Vec<DryRun>, StudyError> {
    let planned = expand(plan, plan_path)?;
    let cpus = resolve_threads(0) as f64;
    let mut out = Vec::new();
    for run in planned {
        let action = action(&run)?;
        let own = recorded(&run.dir);
        // The rate of this run, or of another seed of its variant and game.
        let sibling = run
            .dir
            .parent()
            .and_then(|p| std::fs::read_dir(p).ok())
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| recorded(&e.path()))
            .find(|r| r.fps > 0.0);
        let (rate, rate_source) = match own.iter().chain(sibling.iter()).find(|r| r.fps > 0.0) {
            Some(r) => (r.fps, format!("recorded in {}", r.dir.display())),
            None => {
                let threads = if run.config.ga.threads > 0 {
                    run.config.ga.threads as f64
                } else {
                    cpus
                };
                (
                    bench_rate(&run.config) * threads,
                    format!("bench per core x {threads} threads"),
                )
            }
        };
        let frames = run.config.ga.frame_budget;
        let checkpointed = own.as_ref().map_or(0, |r| r.frames);
        // The generation in flight's jobs that its journal holds are not played again.
        let flight = match action {
            Action::Resume | Action::Held => crate::ga::journal::Journal::open(&run.dir)
                .map(|j| j.progress(own.as_ref().map_or(0, |r| r.generations)).frames)
                .unwrap_or(0),
            _ => 0,
        };
        let frames_done = checkpointed + flight;
        let left = if action == Action::Skip {
            0
        } else {
            frames.saturating_sub(checkpointed)
        };
        let per_generation = own
            .iter()
            .chain(sibling.iter())
            .find(|r| r.generations > 0)
            .map(|r| r.frames as f64 / r.generations as f64)
            .unwrap_or_else(|| {
                let c = &run.config.ga;
                ASSUMED_EPISODE_FRAMES
                    * (c.population * c.training_episodes
                        + c.elite_candidates * c.validation_episodes) as f64
            });
        let generations = if frames > 0 {
            frames as f64 / per_generation.max(1.0)
        } else {
            run.config.ga.max_generations as f64
        };
        let disk = generations * generation_bytes(&run.config)
            + elite_bytes(&run.config, generations)
            + 100_000.0;
        // The budget is checked between generations: what is left is played in whole
        // generations (one of a pilot's 5 M-frame runs is a 9 M-frame generation at
        // population 1000).
        let played = if left > 0 && frames > 0 {
            (left as f64 / per_generation.max(1.0)).ceil() * per_generation
        } else {
            left as f64
        };
        let played = (played - flight as f64).max(0.0);
        out.push(DryRun {
            seconds: played / rate.max(1e-9),
            disk_bytes: disk as u64,
            run,
            action,
            frames,
            frames_done,
            rate,
            rate_source,
        });
    }
    Ok(out)
}

/// What a run folder's `log.csv` says: frames, generations, mean frames/s.
struct Recorded {
    dir: PathBuf,
    frames: u64,
    generations: u64,
    fps: f64,
}

fn recorded(dir: &Path) -> Option<Recorded> {
    let text = std::fs::read_to_string(dir.join(crate::ga::log::LOG_CSV)).ok()?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next()?.split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n);
    let (fc, wc) = (col("frames")?, col("wall_seconds")?);
    let (mut frames, mut wall, mut generations) = (0u64, 0.0f64, 0u64);
    for l in lines.filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = l.split(',').collect();
        frames = f.get(fc)?.parse().ok()?;
        wall += f.get(wc)?.parse::<f64>().ok()?;
        generations += 1;
    }
    Some(Recorded {
        dir: dir.to_path_buf(),
        frames,
        generations,
        fps: if wall > 0.0 {
            frames as f64 / wall
        } else {
            0.0
        },
    })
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
    if let Some(b) = &plan.baseline {
        if !names.contains(&b.as_str()) {
            return Err(invalid(format!(
                "baseline {b:?} is none of the variants ({}): name one of them",
                names.join(", ")
            )));
        }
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
        // A finished run of another config (the plan or its `--set` changed) is not
        // this plan's run: refused, as an unfinished one is. A folder whose config no
        // longer parses (an older deepga's) is taken as finished.
        if let Ok(have) = Config::load(&run.dir.join(CONFIG_FILE), &[]) {
            differs(run, &have)?;
        }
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
    differs(run, &state.config)?;
    Ok(Action::Resume)
}

/// Fails with [`StudyError::Differs`] when the folder's config `have` is not the
/// plan's for `run` (up to the keys that never change a result).
fn differs(run: &PlannedRun, have: &Config) -> Result<(), StudyError> {
    let (have, want) = (comparable(have), comparable(&run.config));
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
    Ok(())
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
/// at least one), where T is the run's `ga.threads` (0 = one per logical CPU). A run's results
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
    run_study_with(plan, plan_path, opts, concurrent, &|| concurrent, on_run)
}

/// [`run_study`] whose K may change while it runs: at most `k_max` runs in flight, and a
/// run leaves the queue only while fewer than `k_now()` are in flight (`k_now` is asked
/// before each run starts and, while runs wait, every second). On a cluster this is
/// how a study whose workers register after it started, or whose pool grows, fills
/// the pool: `deepga study --redis` re-picks K from the live worker threads. Which K
/// ran never changes a run's results.
pub fn run_study_with(
    plan: &Plan,
    plan_path: &Path,
    opts: &RunOptions,
    k_max: usize,
    k_now: &(dyn Fn() -> usize + Sync),
    on_run: impl FnMut(usize, usize, &PlannedRun, Action) + Send,
) -> Result<StudyReport, StudyError> {
    let planned = expand(plan, plan_path)?;
    // Check every existing folder before spending any time.
    let actions: Vec<Action> = planned.iter().map(action).collect::<Result<_, _>>()?;
    record_variants(&plan.results, &planned)?;
    let n = planned.len();
    let k = k_max.clamp(1, n.max(1));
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
                // Slot `slot` plays only while K is above it: it waits while K is not,
                // and leaves once the queue is empty.
                while slot >= k_now() {
                    match queue.lock() {
                        Ok(q) if q.0.len() > 0 && !stopping() => {}
                        _ => return,
                    }
                    std::thread::sleep(std::time::Duration::from_secs(1));
                }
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
    let (baseline, seeds) = (
        plan.baseline.as_deref(),
        report::seeds::SeedOptions::default(),
    );
    let table = report::table_with(&plan.results, &out, plan.published, &seeds, baseline)?;
    let charts = report::plot_with(&plan.results, &out, 1, baseline)?;
    best_gifs(&plan.results)?;
    report::html::write_report(&plan.results, &out, plan.published, &seeds, baseline)?;
    Ok(StudyReport {
        runs: done,
        stopped: false,
        table: Some(table),
        charts,
    })
}

/// The memory one run of `config` needs when it plays on `threads` threads, in bytes:
/// libtorch's runtime (about 0.2 GB), the parameter cache's at most 2T + (elite
/// candidates) vectors, and about 86 MB per thread (its network, a transposed copy of
/// the fc weights, its vector, its lockstep emulators): docs/performance.md, "Memory".
pub fn run_memory_bytes(config: &Config, threads: usize) -> u64 {
    let io = crate::nn::IoShape {
        channels: 4,
        height: 84,
        width: 84,
        actions: 18,
    };
    let params = crate::nn::layout(&config.net, io).total() as u64;
    let vectors = (2 * config.ga.truncation + config.ga.elite_candidates) as u64;
    200_000_000 + vectors * params * 4 + threads.max(1) as u64 * 86_000_000
}

/// K for a local `deepga study` without `--concurrent`: the rule of a cluster
/// ([`report::plan::pick_concurrency`]: enough runs that each thread has 16 train jobs
/// in flight, `ceil(16 x threads / population)`), bounded by the runs left, by the
/// logical CPUs (each run in flight gets at least one of them) and by the memory
/// (`available` bytes over [`run_memory_bytes`] of a run on its share of the CPUs).
/// Returns K and the reason, one line to print.
pub fn local_concurrency(
    cpus: usize,
    available: Option<u64>,
    first: &Config,
    runs_left: usize,
) -> (usize, String) {
    let cpus = cpus.max(1);
    let (mut k, mut why) =
        report::plan::pick_concurrency(cpus, first.ga.population, runs_left.max(1));
    why = why.replace("live worker thread", "logical CPU");
    if k > cpus {
        k = cpus;
        why.push_str(&format!(", bounded by the {cpus} logical CPUs"));
    }
    if let Some(avail) = available {
        let need = |k: usize| run_memory_bytes(first, cpus.div_ceil(k)) * k as u64;
        while k > 1 && need(k) > avail {
            k -= 1;
            why = format!(
                "{why}, bounded by memory: {} runs need {:.1} GB of the {:.1} GB available",
                k + 1,
                need(k + 1) as f64 / 1e9,
                avail as f64 / 1e9
            );
        }
    }
    (k.max(1), why)
}

/// `MemAvailable` of `/proc/meminfo`, in bytes (`None` where there is none).
pub fn memory_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The name of the GIF a study records in each game's and variant's best run folder
/// (the report embeds every run folder's `*.gif`).
pub const ELITE_GIF: &str = "elite.gif";

/// GIF settings of [`best_gifs`]: one frame every 4 agent steps, at most 600 frames
/// (2,400 steps), the episode seed 1, the evaluation's frame cap.
const GIF_EVERY: usize = 4;
const GIF_MAX_FRAMES: usize = 600;
const GIF_SEED: u64 = 1;

/// Records, for each game, network and variant of the tree, its best run's elite
/// (highest `eval.json` mean) playing one episode under the thesis protocol into that
/// run's [`ELITE_GIF`], unless it exists; returns the GIFs written. A study calls it
/// before the report, which embeds them.
pub fn best_gifs(results: &Path) -> Result<Vec<PathBuf>, StudyError> {
    use crate::eval::score::{protocol_env, Protocol};
    let mut runs = report::runs::discover_runs(results)?
        .iter()
        .map(|d| report::runs::load_run(d))
        .collect::<Result<Vec<_>, _>>()?;
    report::runs::label_variants(&mut runs)?;
    let mut best: std::collections::BTreeMap<(String, String, String), (f64, PathBuf)> =
        Default::default();
    for r in &runs {
        let Some(e) = &r.eval else { continue };
        let key = (r.game.clone(), r.arch.clone(), r.variant.clone());
        if best.get(&key).is_none_or(|(m, _)| e.mean > *m) {
            best.insert(key, (e.mean, r.dir.clone()));
        }
    }
    let mut written = Vec::new();
    for (_, dir) in best.into_values() {
        let gif = dir.join(ELITE_GIF);
        let elite = dir.join(crate::ga::log::ELITE_FILE);
        if gif.exists() || !elite.is_file() {
            continue;
        }
        if let Some(missing) = missing_dense_params(&dir, &elite) {
            // A results tree kept without its dense elites' parameters (an ES mean's
            // safetensors, megabytes a generation): the report goes on without this GIF.
            eprintln!(
                "study: no GIF for {}: its elite's parameters {} are not there",
                dir.display(),
                missing.display()
            );
            continue;
        }
        let wrap = |e: String| StudyError::Gif {
            path: gif.clone(),
            msg: e,
        };
        let (file, params) =
            crate::genome::elite::EliteFile::load(&elite).map_err(|e| wrap(e.to_string()))?;
        let (env, _) = protocol_env(&file.env, Protocol::Thesis);
        let mut worker =
            crate::eval::Worker::for_elite(&file, &params, &env, 1, &elite.display().to_string())
                .map_err(|e| wrap(e.to_string()))?;
        let cap = file.env.eval_frame_cap();
        crate::eval::media::record_gif(&mut worker, GIF_SEED, cap, GIF_EVERY, GIF_MAX_FRAMES, &gif)
            .map_err(|e| wrap(e.to_string()))?;
        written.push(gif);
    }
    Ok(written)
}

/// The parameter file a dense elite (`"params"` in its JSON) names, when it is missing.
fn missing_dense_params(dir: &Path, elite: &Path) -> Option<PathBuf> {
    let text = std::fs::read_to_string(elite).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let p = dir.join(v.get("params")?.as_str()?);
    (!p.is_file()).then_some(p)
}

/// A config's `ga.threads` as a count (0 = one per logical CPU).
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dense_elite_without_its_parameters_is_named() {
        let dir = std::env::temp_dir().join(format!("deepga-study-dense-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("elites")).unwrap();
        let elite = dir.join("elite.json");
        std::fs::write(&elite, r#"{"params": "elites/gen_00003.safetensors"}"#).unwrap();
        assert_eq!(
            missing_dense_params(&dir, &elite),
            Some(dir.join("elites/gen_00003.safetensors"))
        );
        std::fs::write(dir.join("elites/gen_00003.safetensors"), b"x").unwrap();
        assert_eq!(missing_dense_params(&dir, &elite), None);
        // A GA elite (a seed chain) names no parameter file.
        std::fs::write(&elite, r#"{"genome": {"seeds": [1]}}"#).unwrap();
        assert_eq!(missing_dense_params(&dir, &elite), None);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
