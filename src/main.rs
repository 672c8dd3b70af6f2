//! The `deepga` command line.
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use deepga::config::Config;
use deepga::elite::EliteFile;
use deepga::env::Environment;
use deepga::files::write_new;
use deepga::games::{installed_games, rom_dir, CHAPTER7_GAMES};
use deepga::run::{resume, train, RunOptions};
use deepga::score::{evaluate, EvalOptions, Protocol, DEFAULT_EVAL_SEED};
use rand::{RngExt, SeedableRng};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "deepga",
    version,
    about = "Deep GA on Atari and the River Crossing Task, with recurrent convolution"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// List the installed ROMs; the 12 games of thesis chapter 7 are marked with *.
    Games,
    /// Play one episode with a random policy, or with an elite (optionally as a GIF).
    Play {
        /// Game name (frostbite, ALE/Frostbite-v5, FrostbiteNoFrameskip-v4); ignored with --elite.
        #[arg(default_value = "frostbite")]
        game: String,
        /// Play this elite instead of a random policy.
        #[arg(long)]
        elite: Option<PathBuf>,
        /// Episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Frame cap.
        #[arg(long, default_value_t = 108_000)]
        frame_cap: u64,
        /// Write the episode as a GIF (with --elite).
        #[arg(long)]
        gif: Option<PathBuf>,
        /// Keep one GIF frame every N agent steps.
        #[arg(long, default_value_t = 1)]
        every: usize,
        /// At most this many GIF frames.
        #[arg(long, default_value_t = 2_500)]
        max_frames: usize,
    },
    /// Activation pictures of an elite: the observation, conv1's maps, the recurrent
    /// layer's maps after iterations 0, 1, 5, 10 and K (thesis Figures 7.3 to 7.5).
    Viz {
        elite: PathBuf,
        /// Episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Agent steps to play before taking the pictures.
        #[arg(long, default_value_t = 100)]
        step: u64,
        /// Output folder (default: next to the elite).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Compare two elites (or two eval JSONs): means, difference, Welch and Mann-Whitney p.
    Compare {
        /// Standard elite or its eval JSON.
        a: PathBuf,
        /// Recurrent elite or its eval JSON.
        b: PathBuf,
        /// Episodes when an elite has to be evaluated.
        #[arg(long, default_value_t = 30)]
        episodes: usize,
        #[arg(long, value_enum, default_value_t = Protocol::Thesis)]
        protocol: Protocol,
    },
    /// The RC Task's Robustness Test for a deep-GA elite trained on the pixel RC Task.
    Robustness {
        elite: PathBuf,
        /// Number of fixed worlds (the test uses 10,000).
        #[arg(long, default_value_t = 10_000)]
        worlds: usize,
    },
    /// Thesis Table 7.2 from a tree of run folders (text, CSV and Markdown).
    Table {
        results: PathBuf,
        /// Output folder (default: RESULTS/report).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Add the thesis' published numbers.
        #[arg(long)]
        published: bool,
    },
    /// Thesis Figure 7.2 per game from a tree of run folders (PNG).
    Plot {
        results: PathBuf,
        /// Output folder (default: RESULTS/report).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Seed of the bootstrap.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Train with the deep GA. Without CONFIG, the embedded default (a short Frostbite run).
    Train {
        /// TOML configuration file (see configs/).
        config: Option<PathBuf>,
        /// Override a key, e.g. --set ga.population=64 --set net.recurrent=true.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Root folder of run folders.
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// Exact run folder (default: <out>/<task>-<arch>-<seed>-<time>).
        #[arg(long)]
        run_dir: Option<PathBuf>,
        /// Override the run seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Hide progress bars.
        #[arg(long)]
        quiet: bool,
        /// Stop after this many generations (the run can be resumed).
        #[arg(long)]
        stop_after: Option<u64>,
    },
    /// Continue a run from its checkpoint.
    Resume {
        run_dir: PathBuf,
        #[arg(long)]
        quiet: bool,
        #[arg(long)]
        stop_after: Option<u64>,
    },
    /// Export an elite's weights (safetensors, PyTorch layout) and a JSON architecture file.
    Export {
        elite: PathBuf,
        /// Output path without extension (default: next to the elite).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The River Crossing Task: modular agents, their GA, the Robustness Test, pictures.
    Rc {
        #[command(subcommand)]
        cmd: deepga::rc::RcCommand,
    },
    /// Measure environment steps, forward passes and end-to-end training throughput.
    Bench {
        /// Game to measure on.
        #[arg(long, default_value = "frostbite")]
        game: String,
        /// Agent steps for the environment measurement.
        #[arg(long, default_value_t = 3000)]
        steps: usize,
        /// Forward passes per network.
        #[arg(long, default_value_t = 300)]
        forwards: usize,
        /// Individuals per end-to-end measurement.
        #[arg(long, default_value_t = 8)]
        individuals: usize,
    },
    /// Score an elite over independent no-op episodes; writes a JSON report.
    Eval {
        /// Elite file (a run's elite.json, or one in models/).
        elite: PathBuf,
        /// Number of episodes.
        #[arg(long, default_value_t = 30)]
        episodes: usize,
        /// thesis (no sticky actions) or v5 (sticky actions 0.25).
        #[arg(long, value_enum, default_value_t = Protocol::Thesis)]
        protocol: Protocol,
        /// Seed of the episode seeds (the same for every elite by default).
        #[arg(long, default_value_t = DEFAULT_EVAL_SEED)]
        eval_seed: u64,
        /// Worker threads (0 = one per core); never changes the scores.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Episodes each thread plays in lockstep, batching the forward passes; never
        /// changes the scores.
        #[arg(long, default_value_t = deepga::eval::DEFAULT_LOCKSTEP)]
        lockstep: usize,
        /// Output JSON (default: <elite>.eval-<protocol>.json; never overwritten).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Score a uniform-random policy on the elite's game, protocol and episode seeds
        /// instead (the baseline); written to <elite>.random-<protocol>.json.
        #[arg(long)]
        random: bool,
    },
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", chain.join(": "));
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Games => {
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
        }
        Cmd::Play {
            elite: Some(elite),
            seed,
            frame_cap,
            gif,
            every,
            max_frames,
            ..
        } => {
            let (file, params) = EliteFile::load(&elite)?;
            let (env, _) = deepga::score::protocol_env(&file.env, Protocol::Thesis);
            let mut worker = file.worker(&env, &params, 1)?;
            match gif {
                Some(path) => {
                    let r = deepga::media::record_gif(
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
        }
        Cmd::Play {
            game,
            elite: None,
            seed,
            frame_cap,
            gif,
            ..
        } => {
            if gif.is_some() {
                anyhow::bail!("--gif needs --elite: a GIF records an elite playing");
            }
            play_random(&game, seed, frame_cap)?;
        }
        Cmd::Viz {
            elite,
            seed,
            step,
            out,
        } => {
            let (file, params) = EliteFile::load(&elite)?;
            let (env, _) = deepga::score::protocol_env(&file.env, Protocol::Thesis);
            let mut worker = file.worker(&env, &params, 1)?;
            let dir = out.unwrap_or_else(|| elite.with_extension("viz"));
            for p in deepga::media::activation_pictures(&file, &mut worker, seed, step, &dir)? {
                println!("wrote {}", p.display());
            }
        }
        Cmd::Compare {
            a,
            b,
            episodes,
            protocol,
        } => {
            let sa = scores_of(&a, episodes, protocol)?;
            let sb = scores_of(&b, episodes, protocol)?;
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
        }
        Cmd::Robustness { elite, worlds } => {
            let (file, params) = EliteFile::load(&elite)?;
            let t = std::time::Instant::now();
            let r = deepga::score::elite_robustness(&file, &params, worlds)?;
            deepga::rc::cli::print_robustness(&r, t.elapsed().as_secs_f64());
        }
        Cmd::Table {
            results,
            out,
            published,
        } => {
            let out = out.unwrap_or_else(|| results.join("report"));
            let t = deepga::report::table(&results, &out, published)?;
            print!("{}", t.text);
            println!("wrote {} and {}", t.csv_path.display(), t.md_path.display());
        }
        Cmd::Plot { results, out, seed } => {
            let out = out.unwrap_or_else(|| results.join("report"));
            for p in deepga::report::plot(&results, &out, seed)? {
                println!("wrote {}", p.display());
            }
        }
        Cmd::Train {
            config,
            overrides,
            out,
            run_dir,
            seed,
            quiet,
            stop_after,
        } => {
            let mut overrides = overrides;
            if let Some(s) = seed {
                overrides.push(format!("seed={s}"));
            }
            let cfg = match &config {
                Some(p) => Config::load(p, &overrides)?,
                None => Config::from_str_with(
                    deepga::config::DEFAULT_CONFIG,
                    "<embedded default>",
                    &overrides,
                )?,
            };
            install_ctrlc();
            let dir = train(
                cfg,
                &out,
                run_dir.as_deref(),
                &RunOptions { quiet, stop_after },
            )?;
            println!("run folder: {}", dir.display());
        }
        Cmd::Resume {
            run_dir,
            quiet,
            stop_after,
        } => {
            install_ctrlc();
            resume(&run_dir, &RunOptions { quiet, stop_after })?;
        }
        Cmd::Export { elite, out } => {
            let (file, params) = EliteFile::load(&elite)?;
            let stem = out.unwrap_or_else(|| elite.with_extension("export"));
            let (st, js) = deepga::export::export(&file, &params, &stem)?;
            println!("wrote {} and {}", st.display(), js.display());
        }
        Cmd::Rc { cmd } => deepga::rc::run(cmd)?,
        Cmd::Bench {
            game,
            steps,
            forwards,
            individuals,
        } => {
            deepga::bench::run(&deepga::bench::BenchOptions {
                game,
                steps,
                forwards,
                individuals,
            })?;
        }
        Cmd::Eval {
            elite,
            episodes,
            protocol,
            eval_seed,
            threads,
            lockstep,
            out,
            random,
        } => {
            if !(1..=256).contains(&lockstep) {
                anyhow::bail!("--lockstep {lockstep} must be in 1..=256");
            }
            let (file, params) = EliteFile::load(&elite)?;
            let opts = EvalOptions {
                protocol,
                episodes,
                eval_seed,
                threads,
                lockstep,
                show_progress: true,
            };
            let label = elite.display().to_string();
            let report = if random {
                deepga::score::evaluate_random(&file, &label, &opts)?
            } else {
                evaluate(&file, &params, &label, &opts)?
            };
            let proto = match protocol {
                Protocol::Thesis => "thesis",
                Protocol::V5 => "v5",
            };
            let kind = if random { "random" } else { "eval" };
            let out = out.unwrap_or_else(|| elite.with_extension(format!("{kind}-{proto}.json")));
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
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Scores from an eval JSON, or by evaluating an elite file.
fn scores_of(path: &std::path::Path, episodes: usize, protocol: Protocol) -> Result<Vec<f64>> {
    if let Ok(e) = deepga::report::runs::load_eval(path) {
        return Ok(e.scores);
    }
    let (file, params) = EliteFile::load(path)?;
    let opts = EvalOptions {
        protocol,
        episodes,
        show_progress: true,
        ..Default::default()
    };
    Ok(evaluate(&file, &params, &path.display().to_string(), &opts)?.scores)
}

fn play_random(game: &str, seed: u64, frame_cap: u64) -> Result<()> {
    let settings = deepga::atari::AtariSettings {
        frame_cap,
        ..Default::default()
    };
    let mut env = deepga::atari::AtariEnv::new(game, settings)?;
    let mut obs = vec![0f32; env.obs_len()];
    env.reset(seed, &mut obs)?;
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed ^ 0xA5A5);
    let (mut ret, mut steps) = (0.0, 0u64);
    loop {
        let a = rng.random_range(0..env.num_actions());
        let s = env.step(a, &mut obs)?;
        ret += s.reward;
        steps += 1;
        if s.done {
            break;
        }
    }
    println!(
        "{}: random policy, episode seed {seed}: score {ret} in {steps} steps ({} frames, {} actions, ALE {})",
        env.game(),
        env.frames(),
        env.num_actions(),
        deepga::ale::linked_version()
    );
    Ok(())
}

fn install_ctrlc() {
    let _ = ctrlc::set_handler(|| {
        if deepga::ga::STOP.swap(true, std::sync::atomic::Ordering::SeqCst) {
            eprintln!("second Ctrl-C: exiting now (the last checkpoint is intact)");
            std::process::exit(130);
        }
        eprintln!("Ctrl-C: stopping after this generation's checkpoint (press again to exit now)");
    });
}
