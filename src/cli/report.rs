//! `deepga table`, `plot`, `status` and `report` over a tree of run folders, and
//! `deepga cluster-plan` over recorded job times.
use anyhow::{bail, Result};
use deepga::report::plan;
use deepga::report::published::Sources;
use std::path::{Path, PathBuf};

/// The sources of `--published [SOURCE]` (`None`: the flag was not given; `--published`
/// alone is `thesis`); `such2017` and unknown names are one-line errors.
pub fn published_sources(name: Option<&str>) -> Result<Sources> {
    Ok(match name {
        None => Sources::NONE,
        Some(n) => Sources::parse(n)?,
    })
}

/// Thesis Table 7.2 and the across-seeds comparison (text on stdout, CSV, Markdown and
/// JSON files).
pub fn table(
    results: &Path,
    out: Option<PathBuf>,
    published: Sources,
    seeds: &deepga::report::seeds::SeedOptions,
    baseline: Option<&str>,
) -> Result<()> {
    let out = out.unwrap_or_else(|| results.join("report"));
    let t = deepga::report::table_with(results, &out, published, seeds, baseline)?;
    print!("{}", t.text);
    let [a, b, c, d] = &t.seeds_paths;
    println!(
        "wrote {}, {}, {}, {}, {} and {}",
        t.csv_path.display(),
        t.md_path.display(),
        a.display(),
        b.display(),
        c.display(),
        d.display()
    );
    Ok(())
}

/// Thesis Figure 7.2, one PNG per game.
pub fn plot(results: &Path, out: Option<PathBuf>, seed: u64, baseline: Option<&str>) -> Result<()> {
    let out = out.unwrap_or_else(|| results.join("report"));
    for p in deepga::report::plot_with(results, &out, seed, baseline)? {
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// `deepga status`: the table once, or with `watch` redrawn in place every `interval`
/// seconds until Ctrl-C (the screen is cleared with the ANSI sequence that `clear`
/// uses; the table is text, not a progress bar, so indicatif has nothing to add here).
pub fn status(results: &Path, watch: bool, interval: f64) -> Result<()> {
    if !(interval.is_finite() && interval >= 0.2) {
        anyhow::bail!("--interval {interval} must be at least 0.2 seconds");
    }
    loop {
        let text = deepga::report::status::render_text(&deepga::report::status::status(results)?);
        if !watch {
            print!("{text}");
            return Ok(());
        }
        print!(
            "\x1b[H\x1b[2J{}\n{}  (every {interval} s; Ctrl-C to stop)\n",
            text,
            results.display()
        );
        use std::io::Write;
        std::io::stdout().flush()?;
        std::thread::sleep(std::time::Duration::from_secs_f64(interval));
    }
}

/// `deepga report`: the HTML page.
pub fn html(
    results: &Path,
    out: Option<PathBuf>,
    published: Sources,
    seeds: &deepga::report::seeds::SeedOptions,
    baseline: Option<&str>,
) -> Result<()> {
    let out = out.unwrap_or_else(|| results.join("report"));
    let path = deepga::report::html::write_report(results, &out, published, seeds, baseline)?;
    println!("wrote {}", path.display());
    Ok(())
}

/// `deepga cluster-plan`: the table of [`plan::cluster_plan`] on stdout, CSV and JSON
/// into `out`.
#[allow(clippy::too_many_arguments)]
pub fn cluster_plan(
    run_dirs: &[PathBuf],
    workers: &[usize],
    concurrent: &[usize],
    plan_path: Option<PathBuf>,
    budget: Option<String>,
    out: &Path,
    split_validation: Option<f64>,
    node: Option<&str>,
    master_bandwidth: Option<f64>,
) -> Result<()> {
    if let Some(w) = workers.iter().find(|w| **w == 0) {
        bail!("--workers {w}: give worker thread counts of at least 1");
    }
    if let Some(k) = concurrent.iter().find(|k| **k == 0) {
        bail!("--concurrent {k}: give runs in flight of at least 1");
    }
    if let Some(g) = split_validation.filter(|g| !(g.is_finite() && *g > 0.0)) {
        bail!("--split-validation {g}: give the lockstep gain as a positive number (1 = none, e.g. 1.15)");
    }
    if let Some(g) = master_bandwidth.filter(|g| !(g.is_finite() && *g > 0.0)) {
        bail!("--master-bandwidth {g}: give the master's read bandwidth in GB/s as a positive number (e.g. 100)");
    }
    let node = node
        .map(|s| s.parse::<plan::Node>())
        .transpose()
        .map_err(anyhow::Error::msg)?;
    let mut runs = run_dirs
        .iter()
        .map(|d| plan::load_recorded(d))
        .collect::<Result<Vec<_>, _>>()?;
    // The ES family's update on the master, from each run's config.
    let gbps = master_bandwidth.unwrap_or(plan::DEFAULT_MASTER_GBPS);
    let mut master_update: Option<plan::MasterUpdate> = None;
    for (r, d) in runs.iter_mut().zip(run_dirs) {
        if let Some((pairs, params)) = plan::load_update_shape(d)? {
            let m = plan::master_update(r, pairs, params, gbps);
            r.master_seconds = m.seconds;
            if master_update.is_none_or(|o| m.seconds > o.seconds) {
                master_update = Some(m);
            }
        }
    }
    if let Some(gain) = split_validation {
        for r in &mut runs {
            plan::split_validation(r, gain);
        }
    }
    // `--node`: the memory bound from the runs' recorded rates, applied before the replay.
    let node_bound = match node {
        None => None,
        Some(n) => {
            let bytes = run_dirs
                .iter()
                .map(|d| plan::load_step_bytes(d))
                .collect::<Result<Vec<_>, _>>()?;
            let b = plan::node_bound(&runs, &bytes, n);
            for r in &mut runs {
                plan::apply_node(r, &b);
            }
            Some(b)
        }
    };
    let budget = match budget.as_deref() {
        None => plan::CHAPTER7_BUDGET,
        Some("config") => {
            let b = runs[0].frame_budget;
            if let Some(r) = runs
                .iter()
                .find(|r| r.frame_budget != b || r.frame_budget == 0)
            {
                bail!(
                    "--budget config: {} has ga.frame_budget = {} (the first run folder {}): give --budget FRAMES",
                    r.dir.display(),
                    r.frame_budget,
                    b
                );
            }
            b
        }
        Some(s) => match s.parse::<f64>() {
            Ok(f) if f.is_finite() && f >= 1.0 && f <= u64::MAX as f64 && f.fract() == 0.0 => {
                f as u64
            }
            _ => bail!("--budget {s:?}: give a whole number of frames (e.g. 4e9) or `config`"),
        },
    };
    let study_runs = match &plan_path {
        None => plan::CHAPTER7_RUNS,
        Some(p) => {
            let plan = deepga::study::load_plan(p)?;
            deepga::study::expand(&plan, p)?.len()
        }
    };
    // Every (W, K) asked for, plus the K `deepga study` would pick for each W.
    let population = runs[0].population;
    let mut settings: Vec<(usize, usize)> = Vec::new();
    for &w in workers {
        let picked = plan::pick_concurrency(w, population, study_runs).0;
        for k in concurrent.iter().copied().chain([picked]) {
            if !settings.contains(&(w, k)) {
                settings.push((w, k));
            }
        }
    }
    settings.sort();
    let mut p = plan::cluster_plan(&runs, &settings, budget, study_runs);
    p.split_validation = split_validation;
    p.node = node_bound;
    p.master_update = master_update;
    // The files first: a file deepga did not write is refused before anything is printed.
    let (csv, json) = plan::write_plan(&p, out)?;
    print!("{}", plan::render_text(&p));
    println!("wrote {} and {}", csv.display(), json.display());
    Ok(())
}
