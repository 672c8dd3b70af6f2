//! `deepga train`, `deepga resume` and `deepga study`.
use anyhow::{Context, Result};
use deepga::cluster::ClusterOptions;
use deepga::config::{Config, DEFAULT_CONFIG};
use deepga::ga::run::RunOptions;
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
    };
    install_ctrlc();
    deepga::ga::run::resume(run_dir, &opts)
        .with_context(|| format!("resuming {}", run_dir.display()))
}

/// Runs a study plan one run after another, then prints its table.
pub fn study(plan_path: &Path, quiet: bool, cluster: &ClusterArgs) -> Result<()> {
    let plan = deepga::study::load_plan(plan_path)?;
    // Each run is evaluated locally, or on the cluster's workers with `--redis`
    // (`ga::run::train` / `resume`, called for each run by `study::run_one`).
    let opts = RunOptions {
        quiet,
        stop_after: None,
        cluster: cluster.options()?,
    };
    install_ctrlc();
    let rep = deepga::study::run_study(&plan, plan_path, &opts, |i, n, run, act| {
        println!(
            "study [{}/{n}] {} {} seed {}: {} ({})",
            i + 1,
            run.game,
            run.variant,
            run.seed,
            act.label(),
            run.dir.display()
        );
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
    Ok(())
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
