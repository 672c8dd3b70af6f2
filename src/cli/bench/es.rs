//! The evolution strategies' update: what a run computes between a generation's training
//! batch and its validation batch (`docs/algorithms.md`; on a cluster the workers sum it
//! in jobs of 32,768 parameters, the master runs Adam), timed for the Deep GA
//! repository's Atari setting: population 5000 (2500 mirrored pairs) on the Large net,
//! with the 1 GB shared noise table.
use super::Row;
use anyhow::Result;
use deepga::config::EsConfig;
use deepga::eval::{NoiseSpec, NoiseSum, SUM_JOB};
use deepga::ga::es::{centered_ranks, gradient, pair_weights, Optimizer};
use deepga::genome::{build, init_params, NoiseTable, Recipe};
use deepga::nn::{layout, Arch, NetConfig};
use deepga::seed::{derive, tags};
use std::sync::Arc;
use std::time::Instant;

/// Mirrored pairs of the timed update (the repository's population of 5000).
const PAIRS: usize = 2500;

/// Times three updates (centred ranks, the gradient over the pairs, Adam with L2) and
/// prints the median with the noise bytes it reads.
pub fn section(game: &str, rows: &mut Vec<Row>) -> Result<()> {
    let io = super::game_io(game)?;
    let l = layout(&NetConfig::new(Arch::Large, false), io);
    let n = l.total();
    let es = EsConfig::default();
    let t0 = Instant::now();
    let table = NoiseTable::new(es.noise_seed, es.noise_table);
    let made = t0.elapsed().as_secs_f64();
    println!();
    // The Large net, and the Small net of the repository's own Atari ES model
    // (`configs/es/<game>.toml`: Small with virtual batch normalisation, which adds no
    // parameters).
    for (arch, name) in [(Arch::Large, "Large net"), (Arch::Small, "Small net")] {
        let n = layout(&NetConfig::new(arch, false), io).total();
        let offsets: Vec<usize> = (0..PAIRS as u64)
            .map(|p| table.offset(derive(1, &[tags::PERTURB, 0, p]), n))
            .collect();
        // Returns with ties, as Atari gives them.
        let returns: Vec<f64> = (0..2 * PAIRS).map(|i| ((i * 7919) % 1000) as f64).collect();
        let mut opt = Optimizer::new(&es, n);
        let mut theta = vec![0.01f32; n];
        let mut secs = Vec::new();
        for _ in 0..3 {
            let t = Instant::now();
            let w = pair_weights(&centered_ranks(&returns));
            let g = gradient(table.data(), &offsets, &w, n, returns.len());
            opt.update(&mut theta, &g, es.l2coeff);
            secs.push(t.elapsed().as_secs_f64());
        }
        secs.sort_by(|a, b| a.total_cmp(b));
        let s = secs[1];
        let gb = (PAIRS * n * 4) as f64 / 1e9;
        println!(
            "es update, population {} ({PAIRS} mirrored pairs), {name} ({n} params), {} threads: {s:.2} s (centred ranks, gradient, Adam; median of 3), reading {gb:.1} GB of the noise table at {:.1} GB/s",
            2 * PAIRS,
            rayon::current_num_threads(),
            gb / s,
        );
        rows.push(Row {
            component: format!("es update (N = {}, {name})", 2 * PAIRS),
            micros: s * 1e6,
            note: format!("{gb:.1} GB of noise read at {:.1} GB/s", gb / s),
        });
    }
    println!(
        "the {:.0} MB noise table made in {made:.1} s",
        table.bytes() as f64 / 1e6
    );
    job_row(&table, n, rows)?;
    // What a worker does before an individual plays: the GA mutates its parent (one
    // Gaussian draw per parameter), ES adds sigma times a slice of the table.
    let mut parent = vec![0f32; n];
    init_params(&l, 1, &mut parent);
    let pool = vec![Arc::new(parent)];
    let mut out = vec![0f32; n];
    let mut k = 0u64;
    let mutate_us = super::time(21, || {
        k += 1;
        build(
            Recipe::Mutate { parent: 0, seed: k },
            &l,
            &pool,
            None,
            0.002,
            &mut out,
        )?;
        Ok(())
    })?;
    let noise_us = super::time(21, || {
        k += 1;
        let offset = table.offset(derive(1, &[tags::PERTURB, 1, k]), n) as u64;
        let recipe = Recipe::Noise {
            parent: 0,
            offset,
            negative: k % 2 == 1,
        };
        build(recipe, &l, &pool, Some(&table), 0.02, &mut out)?;
        Ok(())
    })?;
    println!(
        "an individual's parameters, Large net, 1 thread: GA mutation {:.2} ms, ES perturbation {:.2} ms ({:.1}x less); the play after it is the same",
        mutate_us / 1e3,
        noise_us / 1e3,
        mutate_us / noise_us
    );
    rows.push(Row {
        component: "es perturbation (Large net)".into(),
        micros: noise_us,
        note: format!("GA mutation {:.0} us", mutate_us),
    });
    vbn_rows(game, rows)
}

/// One job of the update as a cluster's worker computes it ([`NoiseSum`]: 32,768
/// parameters over the 2500 pairs, one thread), and the jobs of the Large net's update.
fn job_row(table: &NoiseTable, n: usize, rows: &mut Vec<Row>) -> Result<()> {
    let es = EsConfig::default();
    let returns: Vec<f64> = (0..2 * PAIRS).map(|i| ((i * 7919) % 1000) as f64).collect();
    let sum = NoiseSum {
        generation: 0,
        noise: NoiseSpec {
            seed: es.noise_seed,
            len: es.noise_table,
        },
        offsets: (0..PAIRS as u64)
            .map(|p| table.offset(derive(1, &[tags::PERTURB, 0, p]), n))
            .collect(),
        weights: pair_weights(&centered_ranks(&returns)),
        n,
        count: returns.len(),
    };
    let jobs = sum.jobs();
    // Jobs spread over the parameters, as a worker meets them (first touch included).
    let mut k = 0usize;
    let us = super::time(15, || {
        k = (k + 37) % jobs.len();
        std::hint::black_box(sum.compute(table, jobs[k].clone()));
        Ok(())
    })?;
    let gb = (PAIRS * SUM_JOB * 4) as f64 / 1e9;
    println!(
        "es update job on a worker ({SUM_JOB} params x {PAIRS} pairs, 1 thread): {:.1} ms, reading {gb:.2} GB at {:.1} GB/s; the Large net's update is {} such jobs, {:.2} s of one thread",
        us / 1e3,
        gb / (us / 1e6),
        jobs.len(),
        jobs.len() as f64 * us / 1e6
    );
    rows.push(Row {
        component: format!("es update job ({SUM_JOB} params, 1 thread)"),
        micros: us,
        note: format!("{} jobs for the Large net", jobs.len()),
    });
    Ok(())
}

/// Virtual batch normalisation's reference pass (`net.vbn`, `docs/algorithms.md`): what
/// loading an individual adds, against one forward step, for the Small (the
/// repository's `ModelVirtualBN`) and the Large net.
fn vbn_rows(game: &str, rows: &mut Vec<Row>) -> Result<()> {
    use deepga::genome::LoadParams;
    use deepga::nn::{ConvImpl, Network};
    let env = deepga::config::Config::from_str_with(
        deepga::config::DEFAULT_CONFIG,
        "default",
        &[format!("env.game=\"{game}\"")],
    )?
    .env;
    let reference = deepga::eval::reference_batch(&env)?;
    let io = super::game_io(game)?;
    for arch in [Arch::Small, Arch::Large] {
        let cfg = NetConfig {
            vbn: true,
            conv_impl: ConvImpl::Direct,
            ..NetConfig::new(arch, false)
        };
        let mut net = Network::new(&cfg, io, 1)?;
        net.set_reference(reference.clone())?;
        net.init(1);
        let obs = io.channels * io.height * io.width;
        net.input_mut(0).copy_from_slice(&reference[..obs]);
        net.forward(1)?;
        let step_us = super::time(51, || Ok(net.forward(1)?))?;
        let load_us = super::time(5, || {
            net.params_mut();
            Ok(net.forward(1)?)
        })? - step_us;
        println!(
            "vbn reference pass, {} net, 1 thread: {:.1} ms an individual = {:.0} forward steps of {:.2} ms",
            cfg.tag(),
            load_us / 1e3,
            load_us / step_us,
            step_us / 1e3
        );
        rows.push(Row {
            component: format!("vbn reference pass ({})", cfg.tag()),
            micros: load_us,
            note: format!("{:.0} forward steps", load_us / step_us),
        });
    }
    Ok(())
}
