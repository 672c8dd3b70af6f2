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
    quiet: bool,
    concurrent: Option<usize>,
    cluster: &ClusterArgs,
) -> Result<()> {
    let plan = deepga::study::load_plan(plan_path)?;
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
    if k > 1 {
        // One terminal for K runs: their bars and lines share one MultiProgress, each
        // prefixed with its run's folder name.
        opts.progress = Some(multi.clone());
    }
    install_ctrlc();
    let rep = deepga::study::run_study(&plan, plan_path, &opts, k, |i, n, run, act| {
        let line = format!(
            "study [{}/{n}] {} {} seed {}: {} ({})",
            i + 1,
            run.game,
            run.variant,
            run.seed,
            act.label(),
            run.dir.display()
        );
        if multi.is_hidden() || k == 1 {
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
        (None, None) => Ok((
            1,
            "a local study runs one at a time unless --concurrent K is given".into(),
        )),
        (None, Some(c)) => {
            let runs = deepga::study::expand(plan, plan_path)?;
            let mut left = Vec::new();
            for r in &runs {
                use deepga::study::Action;
                if !matches!(deepga::study::action(r)?, Action::Skip | Action::Held) {
                    left.push(r);
                }
            }
            let population = left.first().map(|r| r.config.ga.population).unwrap_or(1);
            match deepga::cluster::live_threads(&c.url)? {
                0 => Ok((
                    1,
                    "no worker is serving that Redis yet, so one run at a time: start the workers first, or pass --concurrent K".into(),
                )),
                w => Ok(deepga::report::plan::pick_concurrency(
                    w,
                    population,
                    left.len(),
                )),
            }
        }
    }
}

/// Ctrl-C stops after the current generation's checkpoint; a second one exits at once.
fn install_ctrlc() {
    let installed = ctrlc::set_handler(|| {
        if deepga::ga::STOP.swap(true, std::sync::atomic::Ordering::SeqCst) {
            eprintln!("second Ctrl-C: exiting now (the last checkpoint is intact)");
            std::process::exit(130);
        }
        eprintln!("Ctrl-C: stopping after this generation's checkpoint (press again to exit now)");
    });
    if let Err(e) = installed {
        eprintln!(
            "warning: Ctrl-C will end the run at once ({e}); the last checkpoint stays intact"
        );
    }
}
