//! The GA: seeded and deterministic across thread counts, with the real RC fitness.

use std::path::Path;

use deepga::rc::config::ExperimentConfig;
use deepga::rc::experiment::genome_fitness;
use deepga::rc::ga::{evolve, GaSettings};

fn small() -> (ExperimentConfig, GaSettings) {
    let cfg = ExperimentConfig::load(Path::new("configs/rc_task/static_sm.toml")).unwrap();
    let ga = GaSettings {
        population: 16,
        max_generations: 4,
        runs: 3,
        ..cfg.ga
    };
    (cfg, ga)
}

fn run(threads: usize, seed: u64) -> deepga::rc::ga::GaOutcome {
    let (cfg, ga) = small();
    let t = cfg.template().unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        evolve(
            &ga,
            t.genome_len(),
            seed,
            |g, s, runs| genome_fitness(&t, g, s, runs, cfg.world.step_limit),
            |_| {},
        )
    })
}

#[test]
fn same_seed_same_run_on_one_and_two_threads() {
    let a = run(1, 17);
    let b = run(2, 17);
    assert_eq!(a, b);
    assert_eq!(a.best_genome.len(), 44);
    let c = run(2, 18);
    assert_ne!(a.best_genome, c.best_genome, "the seed matters");
}

#[test]
fn fitness_is_a_pure_function_of_genome_and_seed() {
    let (cfg, _) = small();
    let t = cfg.template().unwrap();
    let g: Vec<f32> = (0..44).map(|i| ((i * 7 % 11) as f32 / 5.5) - 1.0).collect();
    let f1 = genome_fitness(&t, &g, 99, 10, 100);
    let f2 = genome_fitness(&t, &g, 99, 10, 100);
    assert_eq!(f1, f2);
    assert!((0.0..=4.0).contains(&f1));
    // A wrong-length genome cannot be built: NaN, ranked last by the GA.
    assert!(genome_fitness(&t, &g[..40], 99, 10, 100).is_nan());
}
