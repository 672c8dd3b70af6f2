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
    /// Play one episode with a random policy (or an elite) and print its score.
    Play {
        /// Game name (frostbite, ALE/Frostbite-v5, FrostbiteNoFrameskip-v4).
        #[arg(default_value = "frostbite")]
        game: String,
        /// Episode seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Frame cap.
        #[arg(long, default_value_t = 108_000)]
        frame_cap: u64,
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
        /// Output JSON (default: <elite>.eval-<protocol>.json; never overwritten).
        #[arg(long)]
        out: Option<PathBuf>,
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
            game,
            seed,
            frame_cap,
        } => {
            let settings = deepga::atari::AtariSettings {
                frame_cap,
                ..Default::default()
            };
            let mut env = deepga::atari::AtariEnv::new(&game, settings)?;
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
            out,
        } => {
            let (file, params) = EliteFile::load(&elite)?;
            let opts = EvalOptions {
                protocol,
                episodes,
                eval_seed,
                threads,
                show_progress: true,
            };
            let report = evaluate(&file, &params, &elite.display().to_string(), &opts)?;
            let proto = match protocol {
                Protocol::Thesis => "thesis",
                Protocol::V5 => "v5",
            };
            let out = out.unwrap_or_else(|| elite.with_extension(format!("eval-{proto}.json")));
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

fn install_ctrlc() {
    let _ = ctrlc::set_handler(|| {
        if deepga::ga::STOP.swap(true, std::sync::atomic::Ordering::SeqCst) {
            eprintln!("second Ctrl-C: exiting now (the last checkpoint is intact)");
            std::process::exit(130);
        }
        eprintln!("Ctrl-C: stopping after this generation's checkpoint (press again to exit now)");
    });
}
