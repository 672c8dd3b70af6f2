//! Commands on one elite (or a game): `games`, `play`, `eval`, `compare`, `viz`,
//! `export`, `robustness`.
use anyhow::{Context, Result};
use deepga::atari::games::{installed_games, rom_dir, CHAPTER7_GAMES};
use deepga::atari::{AtariEnv, AtariSettings};
use deepga::environment::Environment;
use deepga::eval::score::{evaluate, protocol_env, EvalOptions, Protocol};
use deepga::eval::{play_random, Worker};
use deepga::genome::elite::{EliteFile, ELITE_FORMAT};
use deepga::output::write_new;
use std::path::{Path, PathBuf};

/// Loads an elite file; errors name the file.
fn load(path: &Path) -> Result<(EliteFile, Vec<f32>)> {
    Ok(EliteFile::load(path)?)
}

/// A one-lane worker playing `file` under the thesis protocol.
fn worker(path: &Path, file: &EliteFile, params: &[f32]) -> Result<Worker> {
    let (env, _) = protocol_env(&file.env, Protocol::Thesis);
    Ok(Worker::for_elite(
        file,
        params,
        &env,
        1,
        &path.display().to_string(),
    )?)
}

/// Lists the installed ROMs, marking the 12 games of thesis chapter 7.
pub fn games() -> Result<()> {
    let dir = rom_dir();
    let games = installed_games(&dir)?;
    for g in &games {
        let mark = if CHAPTER7_GAMES.contains(&g.as_str()) {
            "*"
        } else {
            " "
        };
        println!("{mark} {g}");
    }
    let found = CHAPTER7_GAMES
        .iter()
        .filter(|g| games.iter().any(|x| x == *g))
        .count();
    println!(
        "{} ROMs in {} ({found} of the 12 chapter-7 games, marked *)",
        games.len(),
        dir.display()
    );
    Ok(())
}

/// One episode: an elite's (optionally as a GIF) or a random policy's.
#[allow(clippy::too_many_arguments)]
pub fn play(
    game: String,
    elite: Option<PathBuf>,
    seed: u64,
    frame_cap: u64,
    gif: Option<PathBuf>,
    every: usize,
    max_frames: usize,
) -> Result<()> {
    let Some(elite) = elite else {
        if gif.is_some() {
            anyhow::bail!("--gif needs --elite: a GIF records an elite playing");
        }
        return play_random_game(&game, seed, frame_cap);
    };
    let (file, params) = load(&elite)?;
    let mut worker = worker(&elite, &file, &params)?;
    match gif {
        Some(path) => {
            let r = deepga::eval::media::record_gif(
                &mut worker,
                seed,
                frame_cap,
                every,
                max_frames,
                &path,
            )?;
            println!(
                "score {} in {} steps; {} frames -> {}",
                r.score,
                r.steps,
                r.frames,
                path.display()
            );
        }
        None => {
            let ep = worker.play(seed, frame_cap)?;
            println!(
                "score {} in {} steps ({} frames)",
                ep.ret, ep.steps, ep.frames
            );
        }
    }
    Ok(())
}

fn play_random_game(game: &str, seed: u64, frame_cap: u64) -> Result<()> {
    let settings = AtariSettings {
        frame_cap,
        ..Default::default()
    };
    let mut env = AtariEnv::new(game, settings)?;
    let ep = play_random(&mut env, seed, seed ^ 0xA5A5, frame_cap)?;
    println!(
        "{}: random policy, episode seed {seed}: score {} in {} steps ({} frames, {} actions, ALE {})",
        env.game(),
        ep.ret,
        ep.steps,
        ep.frames,
        env.num_actions(),
        deepga::atari::ale::linked_version()
    );
    Ok(())
}

/// Activation pictures.
pub fn viz(elite: &Path, seed: u64, step: u64, out: Option<PathBuf>) -> Result<()> {
    let (file, params) = load(elite)?;
    let mut worker = worker(elite, &file, &params)?;
    let dir = out.unwrap_or_else(|| elite.with_extension("viz"));
    for p in deepga::eval::media::activation_pictures(&file, &mut worker, seed, step, &dir)? {
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// Standard (A) against recurrent (B): means, difference, Welch and Mann-Whitney p.
pub fn compare(a: &Path, b: &Path, episodes: usize, protocol: Protocol) -> Result<()> {
    let sa = scores_of(a, episodes, protocol)?;
    let sb = scores_of(b, episodes, protocol)?;
    let c = deepga::report::compare(&sa, &sb);
    let f = |x: Option<f64>| x.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into());
    let g = |x: Option<f64>| x.map(|v| format!("{v:.3e}")).unwrap_or_else(|| "-".into());
    println!("A {}: mean {} (n = {})", a.display(), f(c.mean_a), c.n_a);
    println!("B {}: mean {} (n = {})", b.display(), f(c.mean_b), c.n_b);
    let pair = c
        .mean_a
        .zip(c.mean_b)
        .map(|(x, y)| deepga::report::stats::percent_difference_vs_pair_mean(x, y));
    println!(
        "difference: {} % of A ({} % of the pair mean, the thesis' convention)",
        f(c.diff_percent),
        f(pair)
    );
    println!(
        "Welch t-test p = {}; Mann-Whitney U p = {}",
        g(c.welch_p),
        g(c.mann_whitney_p)
    );
    Ok(())
}

/// Scores from an eval JSON, or by evaluating an elite file (told apart by the elite
/// file's `format` field, so a malformed eval JSON reports its own error).
fn scores_of(path: &Path, episodes: usize, protocol: Protocol) -> Result<Vec<f64>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let is_elite = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| {
            v.get("format")
                .and_then(|f| f.as_str())
                .map(|f| f == ELITE_FORMAT)
        })
        .unwrap_or(false);
    if !is_elite {
        return Ok(deepga::report::runs::load_eval(path)?.scores);
    }
    let (file, params) = load(path)?;
    let opts = EvalOptions {
        protocol,
        episodes,
        show_progress: true,
        ..Default::default()
    };
    Ok(evaluate(&file, &params, &path.display().to_string(), &opts)?.scores)
}

/// Weights as safetensors plus a JSON architecture file.
pub fn export(elite: &Path, out: Option<PathBuf>) -> Result<()> {
    let (file, params) = load(elite)?;
    let stem = out.unwrap_or_else(|| elite.with_extension("export"));
    let (st, js) = deepga::genome::export::export(&file, &params, &stem)?;
    println!("wrote {} and {}", st.display(), js.display());
    Ok(())
}

/// The RC Task's Robustness Test for a pixel-RC elite.
pub fn robustness(elite: &Path, worlds: usize) -> Result<()> {
    let (file, params) = load(elite)?;
    let t = std::time::Instant::now();
    let label = elite.display().to_string();
    let r = deepga::eval::score::elite_robustness(&file, &params, worlds, &label)?;
    super::rc_common::print_robustness(&r, t.elapsed().as_secs_f64());
    Ok(())
}

/// The arguments of `deepga eval`.
pub struct EvalArgs {
    pub elite: PathBuf,
    pub episodes: usize,
    pub protocol: Protocol,
    pub eval_seed: u64,
    pub threads: usize,
    pub lockstep: usize,
    pub out: Option<PathBuf>,
    pub random: bool,
}

/// Scores an elite (or a random policy on its seeds) into a new JSON report.
pub fn eval(a: EvalArgs) -> Result<()> {
    let opts = EvalOptions {
        protocol: a.protocol,
        episodes: a.episodes,
        eval_seed: a.eval_seed,
        threads: a.threads,
        lockstep: a.lockstep,
        show_progress: true,
    };
    opts.check()?;
    let proto = match a.protocol {
        Protocol::Thesis => "thesis",
        Protocol::V5 => "v5",
    };
    let kind = if a.random { "random" } else { "eval" };
    let out = a
        .out
        .unwrap_or_else(|| a.elite.with_extension(format!("{kind}-{proto}.json")));
    if out.exists() {
        anyhow::bail!(
            "{} already exists: nothing was overwritten (remove it or pass --out)",
            out.display()
        );
    }
    let (file, params) = load(&a.elite)?;
    let label = a.elite.display().to_string();
    let report = if a.random {
        deepga::eval::score::evaluate_random(&file, &label, &opts)?
    } else {
        evaluate(&file, &params, &label, &opts)?
    };
    write_new(&out, serde_json::to_string_pretty(&report)?.as_bytes())
        .context("writing the eval report")?;
    println!(
        "{} {} ({proto}): mean {:.1}, std {:.1}, min {}, max {} over {} episodes -> {}",
        report.game,
        report.arch,
        report.mean,
        report.std,
        report.min,
        report.max,
        report.scores.len(),
        out.display()
    );
    Ok(())
}
