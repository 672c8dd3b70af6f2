//! `deepga train`, `deepga resume` and `deepga study`.
use anyhow::{bail, Context, Result};
use deepga::cluster::ClusterOptions;
use deepga::config::{Config, DEFAULT_CONFIG};
use deepga::ga::run::RunOptions;
use indicatif::{MultiProgress, ProgressDrawTarget};
use std::path::{Path, PathBuf};

/// Where a run evaluates: `--redis URL` and `--claim-timeout SECONDS`.
#[derive(Debug, Clone, clap::Args)]
pub struct ClusterArgs {
    /// Evaluate on the workers of this Redis (`redis://[user@]host:port`, or
    /// `rediss://` for TLS); the password comes from DEEPGA_REDIS_PASSWORD or the file
    /// DEEPGA_REDIS_PASSWORD_FILE names, never from the command line.
    #[arg(long, value_name = "URL")]
    pub redis: Option<String>,
    /// Seconds a worker may hold a job without a heartbeat before it is requeued.
    #[arg(long, default_value_t = 60.0)]
    pub claim_timeout: f64,
}

impl ClusterArgs {
    /// The cluster options, or `None` for this machine's threads.
    pub fn options(&self) -> Result<Option<ClusterOptions>> {
        let Some(url) = &self.redis else {
            return Ok(None);
        };
        if !(self.claim_timeout.is_finite() && self.claim_timeout >= 0.2) {
            anyhow::bail!(
                "--claim-timeout {} must be at least 0.2 seconds",
                self.claim_timeout
            );
        }
        let mut o = ClusterOptions::from_env(url)?;
        o.claim_timeout = std::time::Duration::from_secs_f64(self.claim_timeout);
        Ok(Some(o))
    }
}

/// A new run from CONFIG (or the embedded default) with `--set` overrides.
#[allow(clippy::too_many_arguments)]
pub fn train(
    config: Option<PathBuf>,
    mut overrides: Vec<String>,
    out: &Path,
    run_dir: Option<PathBuf>,
    seed: Option<u64>,
    quiet: bool,
    stop_after: Option<u64>,
    cluster: &ClusterArgs,
) -> Result<()> {
    if let Some(s) = seed {
        overrides.push(format!("seed={s}"));
    }
    let cfg = match &config {
        Some(p) => Config::load(p, &overrides)?,
        None => Config::from_str_with(DEFAULT_CONFIG, "<embedded default>", &overrides)?,
    };
    let opts = RunOptions {
        quiet,
        stop_after,
        cluster: cluster.options()?,
        ..Default::default()
    };
    install_ctrlc();
    let dir = deepga::ga::run::train(cfg, out, run_dir.as_deref(), &opts)?;
    println!("run folder: {}", dir.display());
    Ok(())
}

/// `--init-from PATH` as the override it stands for: `ga.init_from = "PATH"` (a TOML
/// basic string, quoted as JSON quotes it).
pub fn init_from_override(path: &Path) -> String {
    let quoted = serde_json::to_string(&path.display().to_string()).unwrap_or_default();
    format!("ga.init_from={quoted}")
}

/// Continues a run folder.
pub fn resume(
    run_dir: &Path,
    quiet: bool,
    stop_after: Option<u64>,
    cluster: &ClusterArgs,
) -> Result<()> {
    let opts = RunOptions {
        quiet,
        stop_after,
        cluster: cluster.options()?,
        ..Default::default()
    };
    install_ctrlc();
    deepga::ga::run::resume(run_dir, &opts)
        .with_context(|| format!("resuming {}", run_dir.display()))
}

/// Runs a study plan, `--concurrent K` runs at a time (see [`concurrency`]), then prints
/// its table.
pub fn study(
    plan_path: &Path,
    steer: &deepga::study::Steer,
    quiet: bool,
    concurrent: Option<usize>,
    cluster: &ClusterArgs,
) -> Result<()> {
    let plan = steer.apply(&deepga::study::load_plan(plan_path)?, plan_path)?;
    let multi = MultiProgress::new();
    if quiet {
        multi.set_draw_target(ProgressDrawTarget::hidden());
    }
    // Each run is evaluated locally, or on the cluster's workers with `--redis`
    // (`ga::run::train` / `resume`, called for each run by `study::run_one`).
    let mut opts = RunOptions {
        quiet,
        stop_after: None,
        cluster: cluster.options()?,
        ..Default::default()
    };
    // A bad plan or a changed run folder is its one-line error before anything else.
    for run in deepga::study::expand(&plan, plan_path)? {
        deepga::study::action(&run)?;
    }
    let (k, reason) = concurrency(&plan, plan_path, concurrent, opts.cluster.as_ref())?;
    println!("study: {k} run(s) at a time: {reason}");
    // On a cluster without --concurrent, K follows the pool: re-picked from the live
    // worker threads every REPICK seconds, so workers that register after the master
    // (a SLURM job's, seconds later) or join later are used.
    let auto = match (concurrent, opts.cluster.as_ref()) {
        (None, Some(c)) => Some((c.url.clone(), runs_left(&plan, plan_path)?)),
        _ => None,
    };
    let k_max = auto.as_ref().map_or(k, |(_, (left, _))| (*left).max(k));
    let current = std::sync::atomic::AtomicUsize::new(k);
    let checked = std::sync::Mutex::new(std::time::Instant::now());
    let k_now = || {
        use std::sync::atomic::Ordering::SeqCst;
        let Some((url, (left, population))) = &auto else {
            return k;
        };
        if let Ok(mut t) = checked.lock() {
            if t.elapsed().as_secs_f64() >= REPICK_SECONDS {
                *t = std::time::Instant::now();
                if let Ok(w) = deepga::cluster::live_threads(url) {
                    if w > 0 {
                        let (k2, why) =
                            deepga::report::plan::pick_concurrency(w, *population, *left);
                        if current.swap(k2, SeqCst) != k2 {
                            println!("study: now {k2} run(s) at a time: {why}");
                        }
                    }
                }
            }
        }
        current.load(SeqCst)
    };
    if k_max > 1 {
        // One terminal for K runs: their bars and lines share one MultiProgress, each
        // prefixed with its run's folder name.
        opts.progress = Some(multi.clone());
    }
    install_ctrlc();
    let rep =
        deepga::study::run_study_with(&plan, plan_path, &opts, k_max, &k_now, |i, n, run, act| {
            let line = format!(
                "study [{}/{n}] {} {} seed {}: {} ({})",
                i + 1,
                run.game,
                run.variant,
                run.seed,
                act.label(),
                run.dir.display()
            );
            if multi.is_hidden() || k_max == 1 {
                println!("{line}");
            } else {
                let _ = multi.println(line);
            }
        })?;
    let held = rep
        .runs
        .iter()
        .filter(|(_, a)| *a == deepga::study::Action::Held)
        .count();
    if held > 0 && !deepga::ga::stop_requested() {
        println!(
            "study: {held} runs are being written by other processes: run the same command when they have finished for the report"
        );
        return Ok(());
    }
    if rep.stopped {
        println!(
            "study stopped after {} runs: run the same command to continue",
            rep.runs.len()
        );
        return Ok(());
    }
    if let Some(t) = &rep.table {
        print!("{}", t.text);
        println!("wrote {} and {}", t.csv_path.display(), t.md_path.display());
    }
    for p in &rep.charts {
        println!("wrote {}", p.display());
    }
    if let Some(t) = &rep.table {
        if let Some(dir) = t.csv_path.parent() {
            println!(
                "wrote {}",
                dir.join(deepga::report::html::REPORT_HTML).display()
            );
        }
    }
    Ok(())
}

/// K, the runs in flight, and why: `--concurrent K` as given; otherwise 1 locally, and
/// on a cluster [`deepga::report::plan::pick_concurrency`] of the live worker threads,
/// the population of the first run left and the runs left.
/// `deepga study PLAN --dry-run`: one line per run, then the totals.
pub fn study_dry_run(plan_path: &Path, steer: &deepga::study::Steer) -> Result<()> {
    let plan = steer.apply(&deepga::study::load_plan(plan_path)?, plan_path)?;
    let rows = deepga::study::dry_run(&plan, plan_path)?;
    let hours = |s: f64| s / 3600.0;
    // Short runs in minutes and seconds, long ones in hours.
    let time = |s: f64| {
        if s < 3600.0 {
            format!("{}m{:02}s", (s / 60.0) as u64, (s % 60.0) as u64)
        } else {
            format!("{:.1} h", hours(s))
        }
    };
    let mut total = (0.0f64, 0u64, 0usize);
    let mut sources = std::collections::BTreeSet::new();
    println!(
        "{:<4} {:<16} {:<12} {:>5} {:<28} {:>14} {:>12} {:>10} {:>9}",
        "#", "game", "variant", "seed", "action", "frames", "done", "time", "disk MB"
    );
    for (i, r) in rows.iter().enumerate() {
        println!(
            "{:<4} {:<16} {:<12} {:>5} {:<28} {:>14} {:>12} {:>10} {:>9.1}",
            i + 1,
            r.run.game,
            r.run.variant,
            r.run.seed,
            r.action.label(),
            r.frames,
            r.frames_done,
            time(r.seconds),
            r.disk_bytes as f64 / 1e6
        );
        total.0 += r.seconds;
        total.1 += r.disk_bytes;
        if r.action != deepga::study::Action::Skip {
            total.2 += 1;
        }
        sources.insert(format!("{} ({:.0} frames/s)", r.rate_source, r.rate));
    }
    println!(
        "{} runs ({} to train or resume) into {}: {} ({:.1} days) one after another on this machine, {:.2} GB of disk",
        rows.len(),
        total.2,
        plan.results.display(),
        time(total.0),
        hours(total.0) / 24.0,
        total.1 as f64 / 1e9
    );
    for s in sources {
        println!("  rate: {s}");
    }
    println!("  (a dry run writes nothing; `deepga cluster-plan` projects a cluster from a recorded run)");
    Ok(())
}

fn concurrency(
    plan: &deepga::study::Plan,
    plan_path: &Path,
    concurrent: Option<usize>,
    cluster: Option<&ClusterOptions>,
) -> Result<(usize, String)> {
    let threads = |k: usize| {
        if cluster.is_none() && k > 1 {
            ", locally the runs in flight split each run's ga.threads"
        } else {
            ""
        }
    };
    match (concurrent, cluster) {
        (Some(0), _) => bail!("--concurrent 0: give at least 1 run in flight"),
        (Some(k), _) => Ok((k, format!("--concurrent {k}{}", threads(k)))),
        (None, None) => {
            // Locally K fills the machine: from its logical CPUs and memory.
            let left = left_runs(plan, plan_path)?;
            let Some(first) = left.first() else {
                return Ok((1, "every run is finished".into()));
            };
            let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
            let (k, why) = deepga::study::local_concurrency(
                cpus,
                deepga::study::memory_available(),
                &first.config,
                left.len(),
            );
            Ok((k, format!("{why}{}; --concurrent K overrides", threads(k))))
        }
        (None, Some(c)) => {
            let (left, population) = runs_left(plan, plan_path)?;
            match deepga::cluster::live_threads(&c.url)? {
                0 => Ok((
                    1,
                    format!("no worker is serving that Redis yet, so one run at a time until workers register (K is re-picked from the live worker threads every {REPICK_SECONDS} s; --concurrent K fixes it)"),
                )),
                w => {
                    let (k, why) = deepga::report::plan::pick_concurrency(w, population, left);
                    Ok((k, format!("{why}; re-picked every {REPICK_SECONDS} s as the pool changes")))
                }
            }
        }
    }
}

/// Seconds between two picks of K from the live worker threads (`deepga study
/// --redis` without `--concurrent`).
const REPICK_SECONDS: f64 = 2.0;

/// The runs of the plan left to train or resume.
fn left_runs(
    plan: &deepga::study::Plan,
    plan_path: &Path,
) -> Result<Vec<deepga::study::PlannedRun>> {
    let mut left = Vec::new();
    for r in deepga::study::expand(plan, plan_path)? {
        use deepga::study::Action;
        if !matches!(deepga::study::action(&r)?, Action::Skip | Action::Held) {
            left.push(r);
        }
    }
    Ok(left)
}

/// The runs of the plan left to train or resume, and the first one's population.
fn runs_left(plan: &deepga::study::Plan, plan_path: &Path) -> Result<(usize, usize)> {
    let left = left_runs(plan, plan_path)?;
    let population = left.first().map(|r| r.config.ga.population).unwrap_or(1);
    Ok((left.len(), population))
}

/// Ctrl-C stops after the current generation's checkpoint; a second one exits at once
/// (the journal keeps the generation's finished jobs, but for the last second's).
fn install_ctrlc() {
    let installed = ctrlc::set_handler(|| {
        if deepga::ga::STOP.swap(true, std::sync::atomic::Ordering::SeqCst) {
            eprintln!(
                "second Ctrl-C: exiting now (the last checkpoint is intact; the jobs this generation finished are in its journal.jsonl, all but the last second's: `deepga resume` does not play them again)"
            );
            std::process::exit(130);
        }
        eprintln!(
            "Ctrl-C: stopping after this generation's checkpoint (press again to exit now; the generation's finished jobs are kept in its journal)"
        );
    });
    if let Err(e) = installed {
        eprintln!(
            "warning: Ctrl-C will end the run at once ({e}); the last checkpoint stays intact"
        );
    }
}
