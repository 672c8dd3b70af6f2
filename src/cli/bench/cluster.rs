//! `deepga bench --redis URL`: the cluster's costs, measured against a real Redis.
//!
//! 1. the overhead per job: one batch played by one in-process worker thread over Redis
//!    against the same batch on one local thread;
//! 2. the master's dispatch capacity: no-op jobs answered at once by simulated workers
//!    (a lower bound: the simulated workers share this machine's two cores), for one run
//!    and for 4 live runs sharing the workers;
//! 3. from those, the projected overhead of a population-1000 Large-net generation on
//!    720 worker cores, against the compute time of that generation;
//! 4. the scaling from one to two `deepga worker` processes on this machine;
//! 5. an evolution strategy's update summed on the workers (population 5000, the Large
//!    net: 124 jobs of 32,768 parameters) against the same sum on this machine's
//!    threads, and its projection on 720 worker cores.
use super::{verdict, Row};
use anyhow::{Context, Result};
use deepga::cluster::master::RedisEvaluator;
use deepga::cluster::worker::{serve, WorkerOptions};
use deepga::cluster::ClusterOptions;
use deepga::config::{Config, DEFAULT_CONFIG};
use deepga::eval::{Batch, Evaluator, Job, LocalEvaluator, Phase};
use deepga::genome::{Genome, Recipe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Population and worker cores of the projection (Such et al.'s scale).
const POPULATION: usize = 1000;
const CORES: usize = 720;

fn config(game: &str, arch: &str) -> Result<Config> {
    let o = [
        format!("net.arch={arch}"),
        "ga.threads=1".to_string(),
        "ga.lockstep=1".to_string(),
    ];
    let mut cfg = Config::from_str_with(DEFAULT_CONFIG, "bench", &o)?;
    if let deepga::config::EnvConfig::Atari(a) = &mut cfg.env {
        a.game = game.to_string();
    }
    Ok(cfg)
}

/// `n` training jobs: children of one parent, one episode each.
fn batch(generation: u64, n: usize, frame_cap: u64) -> Batch {
    Batch::of_chains(
        generation,
        Phase::Train,
        0.002,
        vec![Genome::new(1)],
        (0..n as u64)
            .map(|i| Job {
                recipe: Recipe::Mutate {
                    parent: 0,
                    seed: 100 + i,
                },
                episode_seeds: vec![i],
                frame_cap,
                behaviour: false,
            })
            .collect(),
    )
}

/// In-process workers until the returned flag is set.
fn spawn_workers(
    opts: &ClusterOptions,
    threads: usize,
    simulate: bool,
) -> (Arc<AtomicBool>, std::thread::JoinHandle<()>) {
    let stop = Arc::new(AtomicBool::new(false));
    let w = WorkerOptions {
        cluster: opts.clone(),
        threads,
        name: Some(format!("bench-{}", if simulate { "sim" } else { "real" })),
        simulate,
        quiet: true,
        stop: Some(stop.clone()),
        cache_mb: None,
        allow_other_build: false,
    };
    let handle = std::thread::spawn(move || {
        if let Err(e) = serve(&w) {
            eprintln!("bench worker: {e}");
        }
    });
    (stop, handle)
}

fn timed(eval: &mut dyn Evaluator, b: &Batch) -> Result<(f64, u64)> {
    let t = Instant::now();
    let r = eval.evaluate(b, &|_, _| {})?;
    Ok((
        t.elapsed().as_secs_f64(),
        r.iter().flatten().map(|e| e.frames).sum(),
    ))
}

/// The cluster section of the bench.
pub fn section(game: &str, url: &str, rows: &mut Vec<Row>) -> Result<()> {
    let mut opts = ClusterOptions::from_env(url)?;
    opts.claim_timeout = std::time::Duration::from_secs(60);
    println!();
    println!("cluster (Redis at {}):", deepga::cluster::redacted(url));

    // 1. Overhead per job: the same batch, one thread, locally and over Redis.
    let small = config(game, "small")?;
    let jobs = 48;
    let b = batch(0, jobs, 400);
    let mut local = LocalEvaluator::new(&small.env, &small.net, 1, 1)?;
    timed(&mut local, &batch(0, 2, 400))?; // warm-up
    let (t_local, f_local) = timed(&mut local, &b)?;
    let mut master = RedisEvaluator::new(&small, "bench-overhead", &opts)?;
    let (stop, h) = spawn_workers(&opts, 1, false);
    timed(&mut master, &batch(0, 2, 400))?; // warm-up (the worker builds its pool)
    let (t_redis, f_redis) = timed(&mut master, &batch(1, jobs, 400))?;
    stop.store(true, Ordering::Relaxed);
    h.join().ok();
    anyhow::ensure!(
        f_local == f_redis,
        "the same batch played different frames over Redis"
    );
    let per_job = (t_redis - t_local) / jobs as f64;
    println!(
        "  overhead per job (small net, {jobs} jobs of one {:.0}-frame episode, 1 thread): {:.2} ms ({:.1} ms local vs {:.1} ms over Redis per job)",
        f_local as f64 / jobs as f64,
        per_job * 1e3,
        t_local * 1e3 / jobs as f64,
        t_redis * 1e3 / jobs as f64
    );
    rows.push(Row {
        component: "cluster overhead per job".into(),
        micros: per_job * 1e6,
        note: format!("{:.2}x local time", t_redis / t_local),
    });

    // 2. Dispatch capacity: no-op jobs, simulated workers; one run alone, then 4 live
    // runs sharing the workers (each master publishes and collects its own batch).
    let sim_threads = 4;
    let n_sim = 4 * POPULATION;
    let mut master = RedisEvaluator::new(&small, "bench-dispatch", &opts)?;
    let (stop, h) = spawn_workers(&opts, sim_threads, true);
    timed(&mut master, &batch(0, 50, 400))?;
    let (t_sim, _) = timed(&mut master, &batch(1, n_sim, 400))?;
    drop(master);
    let capacity = n_sim as f64 / t_sim;
    let runs = 4;
    let mut masters = (0..runs)
        .map(|r| RedisEvaluator::new(&small, &format!("bench-dispatch-{r}"), &opts))
        .collect::<Result<Vec<_>, _>>()?;
    for m in &mut masters {
        timed(m, &batch(0, 50, 400))?;
    }
    let t = Instant::now();
    std::thread::scope(|s| -> Result<()> {
        let handles: Vec<_> = masters
            .iter_mut()
            .map(|m| s.spawn(move || timed(m, &batch(1, POPULATION, 400)).map(|_| ())))
            .collect();
        for h in handles {
            h.join()
                .map_err(|_| anyhow::anyhow!("a bench master panicked"))??;
        }
        Ok(())
    })?;
    let t_shared = t.elapsed().as_secs_f64();
    drop(masters);
    stop.store(true, Ordering::Relaxed);
    h.join().ok();
    let shared_capacity = (runs * POPULATION) as f64 / t_shared;
    println!(
        "  dispatch capacity: {capacity:.0} jobs/s one run ({n_sim} no-op jobs), {shared_capacity:.0} jobs/s with {runs} live runs ({runs} x {POPULATION} jobs at once; target >= 10,000: {}); {sim_threads} simulated worker threads on this machine: a lower bound",
        verdict(shared_capacity >= 10_000.0)
    );
    rows.push(Row {
        component: "cluster dispatch (no-op jobs)".into(),
        micros: 1e6 / capacity,
        note: format!("{capacity:.0} jobs/s"),
    });
    rows.push(Row {
        component: format!("cluster dispatch, {runs} live runs"),
        micros: 1e6 / shared_capacity,
        note: format!("{shared_capacity:.0} jobs/s"),
    });

    // 3. Projection: a population-1000 Large-net generation on 720 worker cores.
    let large = config(game, "large")?;
    let mut l = LocalEvaluator::new(&large.env, &large.net, 1, 1)?;
    timed(&mut l, &batch(0, 1, 20_000))?;
    let probe = 4;
    let (t_large, f_large) = timed(&mut l, &batch(0, probe, 20_000))?;
    let t_episode = t_large / probe as f64;
    let episodes = POPULATION + 10 * 30;
    let jobs_per_gen = POPULATION + 10 * 4; // validation in lockstep runs of 8
    let compute = episodes as f64 * t_episode / CORES as f64;
    let overhead = jobs_per_gen as f64 / capacity + 2.0 * per_job.max(0.0);
    let share = overhead / compute;
    println!(
        "  projected, population {POPULATION} Large net on {CORES} cores: {:.2} s compute per generation ({episodes} episodes of {:.0} frames, {:.2} s each), {:.3} s dispatch: {:.1} % overhead (target <= 5 %: {})",
        compute,
        f_large as f64 / probe as f64,
        t_episode,
        overhead,
        100.0 * share,
        verdict(share <= 0.05)
    );
    // Short episodes make the generation cheaper and the dispatch share larger: the
    // episode length at which it reaches 5 %.
    let frames_per_s = f_large as f64 / t_large;
    let break_even = overhead / 0.05 * CORES as f64 / episodes as f64 * frames_per_s;
    println!(
        "  the dispatch share reaches 5 % for episodes of {break_even:.0} frames (Large net at {frames_per_s:.0} frames/s per core)"
    );
    rows.push(Row {
        component: "cluster projected overhead (1000 x Large, 720 cores)".into(),
        micros: overhead * 1e6,
        note: format!("{:.1} % of a generation", 100.0 * share),
    });

    // 4. Scaling: one and two worker processes on this machine.
    let exe = std::env::current_exe().context("the deepga binary")?;
    let mut rate = [0f64; 2];
    for (k, procs) in [1usize, 2].into_iter().enumerate() {
        let mut master = RedisEvaluator::new(&small, &format!("bench-scaling-{procs}"), &opts)?;
        let mut children = Vec::new();
        for i in 0..procs {
            children.push(
                std::process::Command::new(&exe)
                    .args(["worker", "--redis", url, "--threads", "1", "--quiet"])
                    .args(["--name", &format!("bench-{procs}-{i}")])
                    .stdout(std::process::Stdio::null())
                    .stderr(std::process::Stdio::null())
                    .spawn()
                    .context("starting a worker process")?,
            );
        }
        timed(&mut master, &batch(0, 2 * procs, 400))?;
        let (t, f) = timed(&mut master, &batch(1, 32, 2_000))?;
        for mut c in children {
            let _ = c.kill();
            let _ = c.wait();
        }
        rate[k] = f as f64 / t;
    }
    println!(
        "  scaling, small net: 2 worker processes {:.0} f/s vs 1 {:.0} f/s = {:.2}x",
        rate[1],
        rate[0],
        rate[1] / rate[0]
    );
    rows.push(Row {
        component: "cluster 2 worker processes".into(),
        micros: 1e6 / rate[1],
        note: format!("{:.2}x one process", rate[1] / rate[0]),
    });
    update_on_workers(&large, &opts, rows)
}

/// Item 5: the ES update of population 5000 on the Large net, summed by two in-process
/// worker threads over Redis and by two local threads: the same bits, and the cost of
/// the round trips (publishing the sum, 124 jobs, gathering 16 MB).
fn update_on_workers(large: &Config, opts: &ClusterOptions, rows: &mut Vec<Row>) -> Result<()> {
    use deepga::config::EsConfig;
    use deepga::eval::{NoiseSpec, NoiseSum};
    use deepga::ga::es::{centered_ranks, pair_weights};
    use deepga::seed::{derive, tags};
    let pairs = 2500usize;
    let es = EsConfig::default();
    let table = deepga::genome::NoiseTable::shared(es.noise_seed, es.noise_table);
    let mut local = LocalEvaluator::new(&large.env, &large.net, 2, 1)?;
    let n = local.layout().total();
    let returns: Vec<f64> = (0..2 * pairs).map(|i| ((i * 7919) % 1000) as f64).collect();
    let sum = |generation: u64| NoiseSum {
        generation,
        noise: NoiseSpec {
            seed: es.noise_seed,
            len: es.noise_table,
        },
        offsets: (0..pairs as u64)
            .map(|p| table.offset(derive(1, &[tags::PERTURB, generation, p]), n))
            .collect(),
        weights: pair_weights(&centered_ranks(&returns)),
        n,
        count: returns.len(),
    };
    let time = |eval: &mut dyn Evaluator, s: &NoiseSum| -> Result<(f64, Vec<f32>)> {
        let t = Instant::now();
        let v = eval.noise_sum(s, &|_, _| {})?;
        Ok((t.elapsed().as_secs_f64(), v))
    };
    time(&mut local, &sum(0))?;
    let (t_local, v_local) = time(&mut local, &sum(1))?;
    let mut master = RedisEvaluator::new(large, "bench-update", opts)?;
    let (stop, h) = spawn_workers(opts, 2, false);
    time(&mut master, &sum(0))?; // warm-up: the workers learn the run
    let (t_redis, v_redis) = time(&mut master, &sum(1))?;
    stop.store(true, Ordering::Relaxed);
    h.join().ok();
    drop(master);
    anyhow::ensure!(
        v_local
            .iter()
            .map(|x| x.to_bits())
            .eq(v_redis.iter().map(|x| x.to_bits())),
        "the update summed on the workers differs from the local one"
    );
    let jobs = sum(1).jobs().len();
    // On 720 cores every job runs at once: one job's time (a thread's share of the local
    // sum) plus the round trips measured here.
    let per_job = t_local * 2.0 / jobs as f64;
    let overhead = (t_redis - t_local).max(0.0);
    let projected = per_job * jobs.div_ceil(CORES) as f64 + overhead;
    println!(
        "  es update on the workers (population {}, Large net {n} params, {jobs} jobs): {t_redis:.2} s on 2 worker threads over Redis vs {t_local:.2} s on 2 local threads (the same bits), {overhead:.2} s of round trips; projected on {CORES} cores: {projected:.3} s (one wave of {:.0} ms jobs)",
        2 * pairs,
        per_job * 1e3
    );
    rows.push(Row {
        component: "cluster es update (N = 5000, Large net, 2 workers)".into(),
        micros: t_redis * 1e6,
        note: format!(
            "{:.2} s local; {projected:.3} s projected on {CORES} cores",
            t_local
        ),
    });
    Ok(())
}
