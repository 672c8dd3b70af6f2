//! `deepga rc ...` for thesis chapter 4: NEAT, HyperNEAT and the random baseline
//! (`docs/neat-hyperneat.md`). `rc evolve` and `rc experiment` come here when the config
//! names a `method`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use deepga::output::{create_new_dir as create_out_dir, write_atomic, FolderLock};
use deepga::rc::hyperneat::{Substrate, WEIGHT_SCALE};
use deepga::rc::neat::genome::Genome;
use deepga::rc::neat::run::{
    landscape_agent, robustness_roam_seed, sheet_of, Method, NeatConfig, RunState, ValueSheet,
};
use deepga::rc::neat::{NeatGenerationStats, SheetNet};
use deepga::rc::render::{heatmap_n, hstack, save_png, substrate_image, world_image};
use deepga::rc::robustness::{
    play_robustness_worlds_sized, robustness_world_sized, RobustnessReport,
};
use deepga::report::stats::welch_t_test;
use serde::{Deserialize, Serialize};

use super::rc::{bar, print_robustness};

/// Format tag of a chapter-4 champion file.
pub const NEAT_FILE_FORMAT: &str = "deepga-rc-neat";

/// Whether the TOML file at `path` is a chapter-4 config (it has a `method` key).
pub fn is_neat_config(path: &Path) -> bool {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .is_some_and(|t| t.contains_key("method"))
}

/// Loads a config, applies `--size` and `--max-generations`, resolves the DN path.
pub fn load(path: &Path, size: Option<usize>, max_generations: Option<u32>) -> Result<NeatConfig> {
    let mut cfg = NeatConfig::load(path)?;
    if let Some(n) = size {
        cfg.world.size = n;
    }
    if let Some(g) = max_generations {
        cfg.max_generations = g;
    }
    cfg.validate()?;
    if !cfg.dn.is_absolute() {
        let p = cfg.base_dir.join(&cfg.dn);
        cfg.dn = std::fs::canonicalize(&p)
            .with_context(|| format!("dn = {}: not found", p.display()))?;
    }
    // The run's files carry the DN itself; `dn` stays as the record of where it came from.
    cfg.embed_dn()?;
    Ok(cfg)
}

/// A champion: the config it was evolved with and its genome (or random matrix).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NeatFile {
    pub format: String,
    pub config: NeatConfig,
    pub seed: u64,
    pub fitness: f64,
    pub genome: Option<Genome>,
    pub values: Option<Vec<f64>>,
}

impl NeatFile {
    fn of(cfg: &NeatConfig, st: &RunState) -> NeatFile {
        NeatFile {
            format: NEAT_FILE_FORMAT.into(),
            config: cfg.clone(),
            seed: st.seed,
            fitness: st
                .champion
                .as_ref()
                .map(|c| c.1)
                .or(st.champion_values.as_ref().map(|c| c.1))
                .unwrap_or(0.0),
            genome: st.champion.as_ref().map(|c| c.0.clone()),
            values: st.champion_values.as_ref().map(|c| c.0.clone()),
        }
    }

    fn load(path: &Path) -> Result<NeatFile> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let f: NeatFile = serde_json::from_str(&text).with_context(|| {
            format!(
                "{}: not a chapter-4 champion file (best_genome.json of a NEAT run)",
                path.display()
            )
        })?;
        if f.format != NEAT_FILE_FORMAT {
            bail!(
                "{}: format {:?}, expected {NEAT_FILE_FORMAT:?}",
                path.display(),
                f.format
            );
        }
        Ok(f)
    }

    fn sheet(&self) -> Result<Box<dyn SheetNet>> {
        match (&self.genome, &self.values) {
            (Some(g), _) => Ok(sheet_of(&self.config, g)),
            (None, Some(v)) => Ok(Box::new(ValueSheet(v.clone()))),
            _ => bail!("champion file has neither a genome nor values"),
        }
    }
}

fn history_csv(h: &[NeatGenerationStats]) -> String {
    let mut s = String::from(
        "generation,best,mean,species,species_created,compat_thresh,best_added_nodes,best_added_links,best_species_age\n",
    );
    for g in h {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}\n",
            g.generation,
            g.best,
            g.mean,
            g.species,
            g.species_created,
            g.compat_thresh,
            g.best_added_nodes,
            g.best_added_links,
            g.best_species_age
        ));
    }
    s
}

/// Robustness per river width 0..=3 (Figure 4.7).
fn robustness_by_width(f: &NeatFile, worlds: usize) -> Result<Vec<RobustnessReport>> {
    let cfg = &f.config;
    let table = cfg.dn_table()?;
    let sheet = f.sheet()?;
    let shape = cfg.world.shape();
    let mut out = Vec::new();
    for w in 0..=3u8 {
        let pb = bar(worlds as u64, &format!("robustness w={w}"));
        let results = play_robustness_worlds_sized(
            || landscape_agent(cfg, &table, sheet.as_ref(), robustness_roam_seed(w)),
            worlds,
            w,
            shape,
            cfg.world.step_limit,
            |n| pb.inc(n),
        );
        pb.finish_and_clear();
        out.push(RobustnessReport::from_results(
            &results,
            cfg.world.step_limit,
        ));
    }
    Ok(out)
}

fn run_to_end(cfg: &NeatConfig, st: &mut RunState, dir: &Path, quiet: bool) -> Result<()> {
    let table = cfg.dn_table()?;
    let pb = bar(cfg.max_generations as u64, "generations");
    pb.set_position(st.generation as u64);
    if quiet {
        pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    while !st.done(cfg) {
        let s = st.step(cfg, &table);
        pb.set_position(st.generation as u64);
        pb.set_message(format!(
            "best {:.2} mean {:.3} species {}",
            s.best, s.mean, s.species
        ));
        write_atomic(
            &dir.join("checkpoint.json"),
            serde_json::to_string(&st)?.as_bytes(),
        )?;
        write_atomic(
            &dir.join("history.csv"),
            history_csv(&st.history).as_bytes(),
        )?;
    }
    pb.finish_and_clear();
    Ok(())
}

/// One run's Table 4.3 row.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct RunRow {
    pub seed: u64,
    pub solved: bool,
    pub generations: u32,
    pub best_fitness: f64,
    pub added_nodes: usize,
    pub added_links: usize,
    pub species_age: u32,
    pub species_created: u32,
}

fn row_of(st: &RunState) -> RunRow {
    let last = st.history.last().copied();
    RunRow {
        seed: st.seed,
        solved: st.solved,
        // To the first generation at target (with `run_to_cap` the run goes on).
        generations: st.solved_at.unwrap_or(st.generation),
        best_fitness: st.history.iter().map(|h| h.best).fold(0.0, f64::max),
        added_nodes: last.map_or(0, |l| l.best_added_nodes),
        added_links: last.map_or(0, |l| l.best_added_links),
        species_age: last.map_or(0, |l| l.best_species_age),
        species_created: last.map_or(0, |l| l.species_created),
    }
}

fn finish_run(
    cfg: &NeatConfig,
    st: &RunState,
    dir: &Path,
    worlds: usize,
) -> Result<Vec<RobustnessReport>> {
    let f = NeatFile::of(cfg, st);
    write_atomic(
        &dir.join("best_genome.json"),
        serde_json::to_string_pretty(&f)?.as_bytes(),
    )?;
    let rob = robustness_by_width(&f, worlds)?;
    write_atomic(
        &dir.join("robustness.json"),
        serde_json::to_string_pretty(&rob)?.as_bytes(),
    )?;
    write_atomic(
        &dir.join("result.json"),
        serde_json::to_string_pretty(&row_of(st))?.as_bytes(),
    )?;
    Ok(rob)
}

fn print_run(cfg: &NeatConfig, st: &RunState, rob: &[RobustnessReport]) {
    let r = row_of(st);
    println!(
        "{} seed {} ({}x{}): solved = {} after {} generations (best {}), added nodes {} links {}, species age {}, species created {}",
        cfg.name, st.seed, cfg.world.size, cfg.world.size, r.solved, r.generations, r.best_fitness,
        r.added_nodes, r.added_links, r.species_age, r.species_created
    );
    for (w, x) in rob.iter().enumerate() {
        print!("width {w}: ");
        print_robustness(x, 0.0);
    }
}

/// `rc evolve` with a chapter-4 config.
pub fn cmd_evolve(
    config: &Path,
    seed: Option<u64>,
    out: Option<PathBuf>,
    size: Option<usize>,
    max_generations: Option<u32>,
    worlds: usize,
) -> Result<()> {
    let cfg = load(config, size, max_generations)?;
    let seed = seed.unwrap_or(cfg.seed);
    let dir = out.unwrap_or_else(|| {
        PathBuf::from(format!(
            "results/rc/{}/n{}_seed_{}",
            cfg.name, cfg.world.size, seed
        ))
    });
    create_out_dir(&dir)?;
    let _lock = FolderLock::acquire(&dir)?;
    deepga::provenance::record(&dir, "rc evolve")?;
    write_atomic(&dir.join("config.toml"), toml::to_string(&cfg)?.as_bytes())?;
    eprintln!(
        "rc evolve: {} ({:?}) seed {seed} on {n}x{n}, population {}, cap {} -> {}",
        cfg.name,
        cfg.method,
        cfg.neat.pop_size,
        cfg.max_generations,
        dir.display(),
        n = cfg.world.size
    );
    let mut st = RunState::new(&cfg, seed);
    run_to_end(&cfg, &mut st, &dir, false)?;
    let rob = finish_run(&cfg, &st, &dir, worlds)?;
    print_run(&cfg, &st, &rob);
    println!("wrote {}", dir.display());
    Ok(())
}

/// A finished run of an experiment folder (its `result.json` and `robustness.json`).
fn read_finished_run(dir: &Path) -> Result<Option<(RunRow, Vec<RobustnessReport>)>> {
    let (res, rob) = (dir.join("result.json"), dir.join("robustness.json"));
    if !res.exists() || !rob.exists() {
        return Ok(None);
    }
    let read = |p: &Path| {
        std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))
    };
    let row: RunRow = serde_json::from_str(&read(&res)?)
        .with_context(|| format!("{}: malformed", res.display()))?;
    let reports: Vec<RobustnessReport> = serde_json::from_str(&read(&rob)?)
        .with_context(|| format!("{}: malformed", rob.display()))?;
    Ok(Some((row, reports)))
}

/// `rc resume DIR`: continues a chapter-4 run from its checkpoint, or an interrupted
/// `rc experiment` folder (it has `experiment.json`) from its runs' results and
/// checkpoints.
pub fn cmd_resume(dir: &Path, worlds: usize) -> Result<()> {
    let cfg_path = dir.join("config.toml");
    let text = std::fs::read_to_string(&cfg_path)
        .with_context(|| format!("{}: not a run folder (no config.toml)", dir.display()))?;
    let cfg: NeatConfig =
        toml::from_str(&text).with_context(|| format!("{}", cfg_path.display()))?;
    cfg.validate()?;
    let _lock = FolderLock::acquire(dir)?;
    deepga::provenance::record(dir, "rc resume")?;
    // A process killed inside an atomic write left its temporary file behind.
    deepga::output::remove_stale_temps(dir)?;
    let plan_path = dir.join(EXPERIMENT_FILE);
    if plan_path.exists() {
        let plan: ExperimentPlan = serde_json::from_str(&std::fs::read_to_string(&plan_path)?)
            .with_context(|| format!("{}: malformed", plan_path.display()))?;
        eprintln!(
            "rc resume: experiment {} seeds {}..={}",
            cfg.name,
            plan.first,
            plan.first + plan.seeds as u64 - 1
        );
        // The experiment's own Robustness-Test size, whatever `--robustness-worlds` says.
        return run_experiment(&cfg, plan, dir, plan.robustness_worlds);
    }
    let ck = dir.join("checkpoint.json");
    let mut st: RunState = match std::fs::read_to_string(&ck) {
        Ok(t) => serde_json::from_str(&t)
            .with_context(|| format!("{}: malformed checkpoint", ck.display()))?,
        Err(_) => RunState::new(&cfg, cfg.seed),
    };
    eprintln!(
        "rc resume: {} seed {} from generation {}",
        cfg.name, st.seed, st.generation
    );
    run_to_end(&cfg, &mut st, dir, false)?;
    let rob = finish_run(&cfg, &st, dir, worlds)?;
    print_run(&cfg, &st, &rob);
    Ok(())
}

fn rows_csv(rows: &[RunRow]) -> String {
    let mut s = String::from("seed,solved,generations,best_fitness,added_nodes,added_links,species_age,species_created\n");
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            r.seed,
            r.solved,
            r.generations,
            r.best_fitness,
            r.added_nodes,
            r.added_links,
            r.species_age,
            r.species_created
        ));
    }
    s
}

/// `rc experiment` with a chapter-4 config: `repeats` (or `--seeds`) runs, Table 4.3's
/// columns per run (`runs.csv`), their means (`table.md`), robustness per width.
pub fn cmd_experiment(
    config: &Path,
    seeds: Option<usize>,
    first: Option<u64>,
    out: Option<PathBuf>,
    size: Option<usize>,
    max_generations: Option<u32>,
    worlds: usize,
) -> Result<()> {
    let cfg = load(config, size, max_generations)?;
    let seeds = seeds.unwrap_or(cfg.repeats);
    if seeds == 0 {
        bail!("--seeds 0 is out of range: expected >= 1");
    }
    let first = first.unwrap_or(cfg.seed);
    let dir = out.unwrap_or_else(|| {
        PathBuf::from(format!(
            "results/rc/{}/n{}_experiment_{}x_from_{}",
            cfg.name, cfg.world.size, seeds, first
        ))
    });
    create_out_dir(&dir)?;
    let _lock = FolderLock::acquire(&dir)?;
    deepga::provenance::record(&dir, "rc experiment")?;
    write_atomic(&dir.join("config.toml"), toml::to_string(&cfg)?.as_bytes())?;
    let plan = ExperimentPlan {
        first,
        seeds,
        robustness_worlds: worlds,
    };
    write_atomic(
        &dir.join(EXPERIMENT_FILE),
        serde_json::to_string_pretty(&plan)?.as_bytes(),
    )?;
    run_experiment(&cfg, plan, &dir, worlds)
}

/// What `rc experiment` was asked for (`experiment.json`, read by `rc resume`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct ExperimentPlan {
    first: u64,
    seeds: usize,
    /// Robustness-Test worlds per river width (a resume uses the same).
    robustness_worlds: usize,
}

/// The file that marks an experiment folder.
const EXPERIMENT_FILE: &str = "experiment.json";

/// Plays (or, after an interruption, finishes) the runs of an experiment folder and
/// writes its tables. A run with a `result.json` is done and read back; one with a
/// checkpoint continues from it; any other starts afresh.
fn run_experiment(cfg: &NeatConfig, plan: ExperimentPlan, dir: &Path, worlds: usize) -> Result<()> {
    let ExperimentPlan { first, seeds, .. } = plan;
    let pb = bar(seeds as u64, "runs");
    let mut rows = Vec::new();
    let mut robs: Vec<Vec<RobustnessReport>> = Vec::new();
    for k in 0..seeds {
        let seed = first + k as u64;
        let run_dir = dir.join(format!("seed_{seed}"));
        let (r, rob) = match read_finished_run(&run_dir)? {
            Some(done) => done,
            None => {
                std::fs::create_dir_all(&run_dir)
                    .with_context(|| format!("cannot create {}", run_dir.display()))?;
                deepga::output::remove_stale_temps(&run_dir)?;
                write_atomic(
                    &run_dir.join("config.toml"),
                    toml::to_string(&NeatConfig {
                        seed,
                        ..cfg.clone()
                    })?
                    .as_bytes(),
                )?;
                let ck = run_dir.join("checkpoint.json");
                let mut st = match std::fs::read_to_string(&ck) {
                    Ok(t) => serde_json::from_str(&t)
                        .with_context(|| format!("{}: malformed checkpoint", ck.display()))?,
                    Err(_) => RunState::new(cfg, seed),
                };
                run_to_end(cfg, &mut st, &run_dir, true)?;
                let rob = finish_run(cfg, &st, &run_dir, worlds)?;
                (row_of(&st), rob)
            }
        };
        pb.suspend(|| {
            println!(
                "seed {seed}: solved = {} generations {} nodes {} links {} species age {} created {} robustness w0..3 {}",
                r.solved, r.generations, r.added_nodes, r.added_links, r.species_age, r.species_created,
                rob.iter().map(|x| format!("{:.2} %", x.completion * 100.0)).collect::<Vec<_>>().join(" / ")
            )
        });
        rows.push(r);
        robs.push(rob);
        write_atomic(&dir.join("runs.csv"), rows_csv(&rows).as_bytes())?;
        pb.inc(1);
    }
    pb.finish_and_clear();
    let mean = |f: &dyn Fn(&RunRow) -> f64| rows.iter().map(f).sum::<f64>() / rows.len() as f64;
    let mut md = format!(
        "| set | N | runs | solved | added nodes | added links | species age | generations | species created |\n|---|---|---|---|---|---|---|---|---|\n| {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |\n",
        cfg.name,
        cfg.world.size,
        rows.len(),
        rows.iter().filter(|r| r.solved).count(),
        mean(&|r| r.added_nodes as f64),
        mean(&|r| r.added_links as f64),
        mean(&|r| r.species_age as f64),
        mean(&|r| r.generations as f64),
        mean(&|r| r.species_created as f64),
    );
    md.push_str("\n| width | completion mean | min | max | mean age |\n|---|---|---|---|---|\n");
    for w in 0..4 {
        let c: Vec<f64> = robs.iter().map(|r| r[w].completion).collect();
        let a: Vec<f64> = robs.iter().map(|r| r[w].mean_age).collect();
        md.push_str(&format!(
            "| {w} | {:.2} % | {:.2} % | {:.2} % | {:.2} |\n",
            100.0 * c.iter().sum::<f64>() / c.len() as f64,
            100.0 * c.iter().cloned().fold(f64::INFINITY, f64::min),
            100.0 * c.iter().cloned().fold(0.0, f64::max),
            a.iter().sum::<f64>() / a.len() as f64
        ));
    }
    let mut rob_csv = String::from("seed,width,completion,mean_age\n");
    for (r, rob) in rows.iter().zip(&robs) {
        for (w, x) in rob.iter().enumerate() {
            rob_csv.push_str(&format!("{},{w},{},{}\n", r.seed, x.completion, x.mean_age));
        }
    }
    write_atomic(&dir.join("robustness.csv"), rob_csv.as_bytes())?;
    write_atomic(&dir.join("table.md"), md.as_bytes())?;
    print!("{md}");
    println!("wrote {}", dir.display());
    Ok(())
}

/// The data rows of `dir/name`, each split at commas and checked to have `fields`
/// fields; `missing` says what the folder lacks when the file is not there.
fn read_rows(dir: &Path, name: &str, fields: usize, missing: &str) -> Result<Vec<Vec<String>>> {
    let p = dir.join(name);
    let text =
        std::fs::read_to_string(&p).with_context(|| format!("{}: {missing}", dir.display()))?;
    text.lines()
        .skip(1)
        .map(|line| {
            let f: Vec<String> = line.split(',').map(str::to_string).collect();
            if f.len() != fields {
                bail!("{}: malformed row {line:?}", p.display());
            }
            Ok(f)
        })
        .collect()
}

fn read_runs(dir: &Path) -> Result<Vec<Vec<f64>>> {
    let mut cols = vec![Vec::new(); 6];
    for f in read_rows(dir, "runs.csv", 8, "not an experiment folder (no runs.csv)")? {
        // added nodes, added links, species age, generations, species created, best fitness
        for (c, k) in [4, 5, 6, 2, 7, 3].iter().enumerate() {
            cols[c].push(
                f[*k]
                    .parse::<f64>()
                    .with_context(|| format!("{}/runs.csv: {f:?}", dir.display()))?,
            );
        }
    }
    Ok(cols)
}

fn read_robustness(dir: &Path) -> Result<Vec<Vec<f64>>> {
    let mut by_w = vec![Vec::new(); 4];
    for f in read_rows(dir, "robustness.csv", 4, "no robustness.csv")? {
        let w: usize = f[1].parse()?;
        if w < 4 {
            by_w[w].push(f[2].parse::<f64>()?);
        }
    }
    Ok(by_w)
}

/// An experiment folder: its name, Table 4.3's columns, robustness per width.
type Set = (String, Vec<Vec<f64>>, Vec<Vec<f64>>);

/// `rc compare DIR...`: Table 4.3's means per experiment folder and Welch's t-test p for
/// every pair of folders and column; Table 4.4's p of the robustness per width.
pub fn cmd_compare(dirs: &[PathBuf], out: Option<PathBuf>) -> Result<()> {
    if dirs.len() < 2 {
        bail!("rc compare needs at least two experiment folders");
    }
    let names = [
        "added nodes",
        "added links",
        "species age",
        "generations",
        "species created",
        "best fitness",
    ];
    let sets: Vec<Set> = dirs
        .iter()
        .map(|d| {
            let name = d
                .file_name()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default();
            let parent = d
                .parent()
                .and_then(|p| p.file_name())
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default();
            let label = if parent.is_empty() {
                name
            } else {
                format!("{parent}/{name}")
            };
            Ok((label, read_runs(d)?, read_robustness(d)?))
        })
        .collect::<Result<_>>()?;
    let m = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let mut md = String::from("| set | runs | added nodes | added links | species age | generations | species created | best fitness |\n|---|---|---|---|---|---|---|---|\n");
    for (n, c, _) in &sets {
        md.push_str(&format!(
            "| {n} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |\n",
            c[0].len(),
            m(&c[0]),
            m(&c[1]),
            m(&c[2]),
            m(&c[3]),
            m(&c[4]),
            m(&c[5])
        ));
    }
    md.push_str("\nWelch's t-test p:\n\n| pair | ");
    md.push_str(&names.join(" | "));
    md.push_str(
        " | robustness w0 | w1 | w2 | w3 |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let p = |a: &[f64], b: &[f64]| match welch_t_test(a, b) {
        Ok(t) => format!("{:.4}", t.p_two_sided),
        Err(_) => "n/a".into(),
    };
    for i in 0..sets.len() {
        for j in i + 1..sets.len() {
            let (a, b) = (&sets[i], &sets[j]);
            let cols: Vec<String> = (0..6).map(|k| p(&a.1[k], &b.1[k])).collect();
            let rob: Vec<String> = (0..4).map(|w| p(&a.2[w], &b.2[w])).collect();
            md.push_str(&format!(
                "| {} vs {} | {} | {} |\n",
                a.0,
                b.0,
                cols.join(" | "),
                rob.join(" | ")
            ));
        }
    }
    print!("{md}");
    if let Some(o) = out {
        write_atomic(&o, md.as_bytes())?;
        println!("wrote {}", o.display());
    }
    Ok(())
}

/// `rc robustness` with a chapter-4 champion: the test at every river width.
pub fn cmd_robustness(genome: &Path, worlds: usize) -> Result<()> {
    let f = NeatFile::load(genome)?;
    for (w, r) in robustness_by_width(&f, worlds)?.iter().enumerate() {
        print!("width {w}: ");
        print_robustness(r, 0.0);
    }
    Ok(())
}

/// Whether a JSON file is a chapter-4 champion.
pub fn is_neat_file(path: &Path) -> bool {
    std::fs::read_to_string(path)
        .is_ok_and(|t| t.contains(&format!("\"format\": \"{NEAT_FILE_FORMAT}\"")))
}

/// `rc picture` with a chapter-4 champion: the world, the landscape at the start, and
/// (HyperNEAT) the substrate's weights.
pub fn cmd_picture(genome: &Path, seed: u64, width: u8, cell_px: u32, out: &Path) -> Result<()> {
    if out.exists() {
        bail!(
            "output file {} already exists: pass --out NEW_FILE or remove it",
            out.display()
        );
    }
    let f = NeatFile::load(genome)?;
    let cfg = &f.config;
    let table = cfg.dn_table()?;
    let sheet = f.sheet()?;
    let world = robustness_world_sized(0, width, cfg.world.shape());
    let world = if seed == 0 {
        world
    } else {
        deepga::rc::world::World::generate_sized(seed, width, cfg.world.shape())?
    };
    let n = cfg.world.size;
    // The random steps of the Robustness Test at this width (its world 0 is the default).
    let mut agent = landscape_agent(cfg, &table, sheet.as_ref(), robustness_roam_seed(width));
    let mut w2 = world.clone();
    let mut path = Vec::new();
    let res =
        deepga::rc::agents::play_world(&mut agent, &mut w2, cfg.world.step_limit, Some(&mut path));
    let state = world.start_state();
    let land = agent.landscape(&world, &state).to_vec();
    let mut panels = vec![
        world_image(&world, Some(&state), &path, cell_px),
        heatmap_n(&land, n, cell_px),
    ];
    if cfg.method == Method::Hyperneat {
        if let Some(g) = &f.genome {
            let sub = Substrate::build(g, &cfg.cppn, n);
            let px = (cell_px * n as u32 / (n as u32 * n as u32 + 1)).max(1);
            panels.push(substrate_image(
                n,
                |i, o| sub.weight(i, o),
                WEIGHT_SCALE,
                px,
            ));
        }
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    save_png(&hstack(&panels), out)?;
    println!("outcome of the episode: {res:?}; wrote {}", out.display());
    Ok(())
}
