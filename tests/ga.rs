//! The deep GA end to end on a real game: determinism and exact resume.
use deepga::config::{Config, DEFAULT_CONFIG};
use deepga::ga::log::LOG_CSV;
use deepga::ga::run::{train, RunOptions};
use std::path::Path;
use std::process::Command;

#[path = "support/kill.rs"]
mod kill;
use kill::{log_body, tempdir};

fn tiny(threads: usize) -> Vec<String> {
    [
        "ga.population=6",
        "ga.truncation=3",
        "ga.elite_candidates=2",
        "ga.validation_episodes=2",
        "ga.max_generations=4",
        "ga.frame_budget=0",
        "ga.final_eval_episodes=2",
        "env.train_frame_cap=600",
        "env.eval_frame_cap=600",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([format!("ga.threads={threads}")])
    .collect()
}

fn elite_seeds(dir: &Path) -> Vec<u64> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("elite.json")).unwrap()).unwrap();
    v["genome"]["seeds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_u64().unwrap())
        .collect()
}

fn eval_scores(dir: &Path) -> (Vec<f64>, Vec<u64>) {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    let f = |k: &str| v[k].as_array().unwrap().clone();
    (
        f("scores").iter().map(|x| x.as_f64().unwrap()).collect(),
        f("frames").iter().map(|x| x.as_u64().unwrap()).collect(),
    )
}

/// One thread playing one episode at a time, and two threads playing each candidate's
/// validation episodes and the final evaluation in lockstep (the default width).
#[test]
fn same_run_on_one_and_two_threads_with_and_without_lockstep() {
    let opts = RunOptions {
        quiet: true,
        ..Default::default()
    };
    let d1 = tempdir("t1");
    let d2 = tempdir("t2");
    let mut one_at_a_time = tiny(1);
    one_at_a_time.push("ga.lockstep=1".into());
    let c1 = Config::from_str_with(DEFAULT_CONFIG, "d", &one_at_a_time).unwrap();
    assert_eq!(c1.ga.lockstep, 1);
    let zero = Config::from_str_with(DEFAULT_CONFIG, "d", &["ga.lockstep=0".to_string()]);
    assert!(zero.unwrap_err().to_string().contains("ga.lockstep"));
    let c2 = Config::from_str_with(DEFAULT_CONFIG, "d", &tiny(2)).unwrap();
    train(c1, Path::new("."), Some(&d1), &opts).unwrap();
    train(c2, Path::new("."), Some(&d2), &opts).unwrap();
    let (l1, l2) = (log_body(&d1), log_body(&d2));
    assert_eq!(l1.len(), 5, "header + 4 generations");
    assert_eq!(l1, l2);
    assert_eq!(elite_seeds(&d1), elite_seeds(&d2));
    assert_eq!(
        eval_scores(&d1),
        eval_scores(&d2),
        "final evaluation identical"
    );
    // A different seed gives a different run.
    let mut o = tiny(2);
    o.push("seed=99".into());
    let d3 = tempdir("t3");
    train(
        Config::from_str_with(DEFAULT_CONFIG, "d", &o).unwrap(),
        Path::new("."),
        Some(&d3),
        &opts,
    )
    .unwrap();
    assert_ne!(elite_seeds(&d1)[0], elite_seeds(&d3)[0]);
    // The run folder is never reused.
    let again = train(
        Config::from_str_with(DEFAULT_CONFIG, "d", &tiny(1)).unwrap(),
        Path::new("."),
        Some(&d1),
        &opts,
    );
    assert!(again.unwrap_err().to_string().contains("already exists"));
}

/// The direct convolutions: the same run on 1 thread one at a time and on 2 threads in
/// lockstep, with the key kept in the run's config.
#[test]
fn direct_convolutions_give_the_same_run_on_any_thread_count_and_lockstep() {
    let opts = RunOptions {
        quiet: true,
        ..Default::default()
    };
    let (d1, d2) = (tempdir("direct1"), tempdir("direct2"));
    let mut a = tiny(1);
    a.extend(["ga.lockstep=1".into(), "net.conv_impl=\"direct\"".into()]);
    let mut b = tiny(2);
    b.push("net.conv_impl=\"direct\"".into());
    for (o, d) in [(a, &d1), (b, &d2)] {
        let c = Config::from_str_with(DEFAULT_CONFIG, "d", &o).unwrap();
        train(c, Path::new("."), Some(d), &opts).unwrap();
    }
    assert_eq!(log_body(&d1), log_body(&d2));
    assert_eq!(elite_seeds(&d1), elite_seeds(&d2));
    assert_eq!(eval_scores(&d1), eval_scores(&d2));
    let written = std::fs::read_to_string(d1.join("config.toml")).unwrap();
    assert!(written.contains("conv_impl = \"direct\""), "{written}");
}

/// `jobs.csv` without its timing and worker columns, sorted: (generation, phase, job,
/// episodes, frames) per row of the training and validation batches; the final
/// evaluation's rows (one per thread's share, which depends on timing) summed to
/// (episodes, frames).
fn jobs_rows(dir: &Path) -> (Vec<String>, (u64, u64)) {
    let text = std::fs::read_to_string(dir.join("jobs.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("generation,phase,job,episodes,frames,worker,start,end")
    );
    let mut rows = Vec::new();
    let mut fin = (0, 0);
    for l in lines {
        let c: Vec<&str> = l.split(',').collect();
        assert_eq!(c.len(), 8, "{l}");
        if c[1] == "final" {
            fin.0 += c[3].parse::<u64>().unwrap();
            fin.1 += c[4].parse::<u64>().unwrap();
        } else {
            rows.push(c[..5].join(","));
        }
    }
    let n = rows.len();
    rows.sort();
    rows.dedup();
    assert_eq!(rows.len(), n, "duplicate rows in {}", dir.display());
    (rows, fin)
}

fn deepga(args: &[String]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

fn train_args(dir: &Path) -> Vec<String> {
    let mut a = vec![
        "train".to_string(),
        "--quiet".into(),
        "--run-dir".into(),
        dir.display().to_string(),
    ];
    for o in tiny(2) {
        a.push("--set".into());
        a.push(o);
    }
    a
}

#[test]
fn killed_with_sigkill_and_resumed_equals_uninterrupted() {
    let full = tempdir("full");
    assert!(deepga(&train_args(&full)).wait().unwrap().success());

    // Kill at several points: after the first checkpoint, and mid-generation.
    let cut = tempdir("cut");
    let mut child = deepga(&train_args(&cut));
    let ckpt = cut.join("checkpoint.json");
    let t0 = std::time::Instant::now();
    while !ckpt.exists() && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(ckpt.exists(), "a checkpoint was written before the kill");
    // Resume, kill again shortly after, resume to the end.
    let mut child = deepga(&["resume".into(), "--quiet".into(), cut.display().to_string()]);
    std::thread::sleep(std::time::Duration::from_millis(700));
    let _ = child.kill();
    child.wait().unwrap();
    // What a kill inside an atomic write leaves: the resume removes it.
    std::fs::write(cut.join("elites/gen_00000.json.4000000000.7.tmp"), "{").unwrap();
    std::fs::write(cut.join("checkpoint.json.4000000000.8.tmp"), "{").unwrap();
    let status = deepga(&["resume".into(), "--quiet".into(), cut.display().to_string()])
        .wait()
        .unwrap();
    assert!(status.success());
    let names = |d: &Path| {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        v.sort();
        v
    };
    assert_eq!(names(&full), names(&cut), "the same files");
    assert_eq!(names(&full.join("elites")), names(&cut.join("elites")));

    assert_eq!(log_body(&full), log_body(&cut));
    assert_eq!(
        jobs_rows(&full),
        jobs_rows(&cut),
        "jobs.csv: no row lost or doubled"
    );
    assert_eq!(elite_seeds(&full), elite_seeds(&cut));
    assert_eq!(eval_scores(&full), eval_scores(&cut));
    let c1 = std::fs::read_to_string(full.join("checkpoint.json")).unwrap();
    let c2 = std::fs::read_to_string(cut.join("checkpoint.json")).unwrap();
    let strip = |s: &str| {
        let mut v: serde_json::Value = serde_json::from_str(s).unwrap();
        v["wall_seconds"] = serde_json::Value::Null;
        v
    };
    assert_eq!(strip(&c1), strip(&c2));
}

/// Complete lines of a run folder's `journal.jsonl` (none when it is gone).
fn journal_lines(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join(deepga::ga::journal::JOURNAL_FILE))
        .map(|t| t.lines().filter(|l| l.ends_with('}')).count())
        .unwrap_or(0)
}

/// `jobs.csv` rows of generation `g` that a player finished before `t` (Unix seconds).
fn rows_before(dir: &Path, g: u64, t: f64) -> usize {
    let text = std::fs::read_to_string(dir.join("jobs.csv")).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| {
            let c: Vec<&str> = l.split(',').collect();
            c[0] == g.to_string() && c[7].parse::<f64>().unwrap() < t
        })
        .count()
}

/// Waits until `ready` holds (or 120 s pass), then SIGKILLs `child`; returns the Unix
/// time of the kill.
fn kill_when(mut child: std::process::Child, ready: impl Fn() -> bool) -> f64 {
    let t0 = std::time::Instant::now();
    while !ready() && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    deepga::eval::unix_seconds()
}

/// A generation killed halfway keeps what it played: the resume takes the finished jobs
/// from the journal (their `jobs.csv` rows keep the times of the killed session) and
/// plays the rest, and the run equals the uninterrupted one. Killed twice: in generation
/// 0 (before any checkpoint) and in generation 1.
#[test]
fn killed_mid_generation_resumes_from_the_journal_and_equals_uninterrupted() {
    let args = |dir: &Path| {
        let mut a = train_args(dir);
        for o in [
            "ga.population=120",
            "ga.max_generations=2",
            "ga.validation_episodes=4",
        ] {
            a.push("--set".into());
            a.push(o.into());
        }
        a
    };
    let full = tempdir("jfull");
    assert!(deepga(&args(&full)).wait().unwrap().success());
    assert_eq!(journal_lines(&full), 0, "a finished run leaves no journal");

    let cut = tempdir("jcut");
    let ckpt = cut.join("checkpoint.json");
    let t1 = kill_when(deepga(&args(&cut)), || {
        journal_lines(&cut) >= 3 && !ckpt.exists()
    });
    assert!(!ckpt.exists(), "killed inside generation 0");
    let k1 = journal_lines(&cut);
    let resume = || deepga(&["resume".into(), "--quiet".into(), cut.display().to_string()]);
    // The journal is removed once the checkpoint covers generation 0: lines after
    // that are generation 1's.
    let t2 = kill_when(resume(), || ckpt.exists() && journal_lines(&cut) >= 3);
    let k2 = journal_lines(&cut);
    assert!(k1 >= 3 && k2 >= 3, "{k1} and {k2} jobs journaled");
    assert!(resume().wait().unwrap().success());

    assert!(
        rows_before(&cut, 0, t1) >= k1,
        "generation 0: the {k1} jobs journaled before the kill were not played again"
    );
    assert!(
        rows_before(&cut, 1, t2) >= k2,
        "generation 1: the {k2} jobs journaled before the kill were not played again"
    );
    assert_eq!(journal_lines(&cut), 0);
    // Generation 0's wall time adds the killed session's share (its jobs' span) to the
    // resumed session's (at least the span of the jobs it played).
    let span = |before: bool| {
        let text = std::fs::read_to_string(cut.join("jobs.csv")).unwrap();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for l in text.lines().skip(1).filter(|l| l.starts_with("0,")) {
            let c: Vec<f64> = l.split(',').skip(6).map(|x| x.parse().unwrap()).collect();
            if (c[1] < t1) == before {
                (lo, hi) = (lo.min(c[0]), hi.max(c[1]));
            }
        }
        hi - lo
    };
    let log = std::fs::read_to_string(cut.join(LOG_CSV)).unwrap();
    let wall: f64 = log
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(8)
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        wall >= span(true) + span(false) - 0.01,
        "generation 0: {wall} s, jobs {} s before the kill and {} s after",
        span(true),
        span(false)
    );
    assert_eq!(log_body(&full), log_body(&cut));
    assert_eq!(
        jobs_rows(&full),
        jobs_rows(&cut),
        "jobs.csv: every job once, numbered as in one go"
    );
    assert_eq!(elite_seeds(&full), elite_seeds(&cut));
    assert_eq!(eval_scores(&full), eval_scores(&cut));
    for d in [full, cut] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn resume_of_a_folder_that_is_not_a_run_is_a_clear_error() {
    let d = tempdir("nock");
    std::fs::create_dir_all(&d).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(["resume", d.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("checkpoint.json") && err.contains("config.toml") && err.lines().count() == 1,
        "{err}"
    );
    std::fs::write(d.join("checkpoint.json"), "{ not json").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(["resume", d.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("malformed"));
}

#[test]
fn a_run_killed_before_its_first_checkpoint_resumes_from_generation_0() {
    let full = tempdir("nock-full");
    assert!(deepga(&train_args(&full)).wait().unwrap().success());
    // What a run killed during generation 0 leaves: its config, empty logs, no checkpoint.
    let cut = tempdir("nock-cut");
    std::fs::create_dir_all(&cut).unwrap();
    std::fs::copy(full.join("config.toml"), cut.join("config.toml")).unwrap();
    std::fs::write(cut.join(LOG_CSV), "generation\n0,garbage\n").unwrap();
    let status = deepga(&["resume".into(), "--quiet".into(), cut.display().to_string()])
        .wait()
        .unwrap();
    assert!(status.success());
    assert_eq!(log_body(&full), log_body(&cut));
    assert_eq!(elite_seeds(&full), elite_seeds(&cut));
    assert_eq!(eval_scores(&full), eval_scores(&cut));
}

#[test]
fn chapter7_configs_hold_the_spec_values() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/chapter7");
    for g in deepga::atari::games::CHAPTER7_GAMES {
        use deepga::nn::Recurrent;
        for (v, rec) in [
            ("standard", Recurrent::None),
            ("released", Recurrent::Released),
        ] {
            let c = Config::load(&dir.join(format!("{g}-{v}.toml")), &[]).unwrap();
            assert_eq!(
                (c.ga.population, c.ga.truncation, c.ga.sigma),
                (1000, 20, 0.002)
            );
            assert_eq!((c.ga.elite_candidates, c.ga.validation_episodes), (10, 30));
            assert_eq!(c.ga.frame_budget, 4_000_000_000);
            assert_eq!(c.net.arch, deepga::nn::Arch::Large);
            assert_eq!(c.net.recurrent, rec);
            // The released layer's convolutions by Winograd (docs/networks.md).
            let conv = if rec == Recurrent::None {
                deepga::nn::RecurrentConv::Direct
            } else {
                deepga::nn::RecurrentConv::Winograd
            };
            assert_eq!(c.net.recurrent_conv, conv);
            assert_eq!(c.env.name(), g);
        }
    }
}

#[test]
fn rc_task_deep_ga_configs_load_with_the_thesis_values() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/rc_task");
    let mut n = 0;
    for arch in ["large", "small"] {
        for colour in ["grey", "rgb"] {
            let c = Config::load(&dir.join(format!("deep_ga_{arch}_{colour}.toml")), &[]).unwrap();
            assert_eq!(
                (c.ga.population, c.ga.truncation, c.ga.sigma),
                (1000, 100, 0.002)
            );
            assert!(matches!(c.env, deepga::config::EnvConfig::RcPixel(_)));
            n += 1;
        }
    }
    assert_eq!(n, 4);
}

#[test]
fn the_deep_ga_trains_on_the_pixel_rc_task() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/rc_task/deep_ga_small_rgb.toml");
    let o: Vec<String> = [
        "ga.population=6",
        "ga.truncation=3",
        "ga.elite_candidates=2",
        "ga.validation_episodes=2",
        "ga.training_episodes=1",
        "ga.max_generations=2",
        "ga.final_eval_episodes=2",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let c = Config::load(&dir, &o).unwrap();
    let d = tempdir("rcpixel");
    train(
        c,
        Path::new("."),
        Some(&d),
        &RunOptions {
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(log_body(&d).len(), 3);
    let (scores, frames) = eval_scores(&d);
    assert_eq!(scores.len(), 2);
    assert!(scores.iter().all(|s| (0.0..=4.0).contains(s)));
    assert!(frames.iter().all(|&f| f > 0 && f <= 400), "{frames:?}");
}

/// Random search with the `evolvable` layer (its recurrent dropout drawn per episode):
/// the same run on one thread one episode at a time and on two threads in lockstep, and
/// a run stopped after two generations and resumed equals the uninterrupted one.
#[test]
fn random_search_with_evolvable_recurrence_is_reproducible_and_resumes_exactly() {
    let opts = RunOptions {
        quiet: true,
        ..Default::default()
    };
    let with = |threads: usize, extra: &[&str]| {
        let mut o = tiny(threads);
        o.push("ga.algorithm=\"random_search\"".into());
        o.push("net.recurrent=\"evolvable\"".into());
        o.push("net.recurrent_dropout=0.3".into());
        o.extend(extra.iter().map(|s| s.to_string()));
        Config::from_str_with(DEFAULT_CONFIG, "d", &o).unwrap()
    };
    let (d1, d2, d3) = (tempdir("rs1"), tempdir("rs2"), tempdir("rs3"));
    train(
        with(1, &["ga.lockstep=1"]),
        Path::new("."),
        Some(&d1),
        &opts,
    )
    .unwrap();
    train(with(2, &[]), Path::new("."), Some(&d2), &opts).unwrap();
    let (l1, l2) = (log_body(&d1), log_body(&d2));
    assert_eq!(l1.len(), 5, "header + 4 generations");
    assert_eq!(l1, l2);
    assert_eq!(elite_seeds(&d1), elite_seeds(&d2));
    assert_eq!(elite_seeds(&d1).len(), 1, "random search never mutates");
    assert_eq!(eval_scores(&d1), eval_scores(&d2));
    let stop = RunOptions {
        quiet: true,
        stop_after: Some(2),
        ..Default::default()
    };
    train(with(2, &[]), Path::new("."), Some(&d3), &stop).unwrap();
    assert!(!d3.join("eval.json").exists());
    deepga::ga::run::resume(&d3, &opts).unwrap();
    assert_eq!(log_body(&d3), l2);
    assert_eq!(eval_scores(&d3), eval_scores(&d2));
    for d in [d1, d2, d3] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// The shipped study plans expand into valid run configs: chapter 7's 120 runs (12 games
/// x {standard, released} x 5 seeds, the released ones on the author's layer) and the
/// README's small plan.
#[test]
fn shipped_study_plans_expand_into_valid_runs() {
    use deepga::nn::Recurrent;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let plan_path = root.join("configs/chapter7/study.toml");
    let plan = deepga::study::load_plan(&plan_path).unwrap();
    let runs = deepga::study::expand(&plan, &plan_path).unwrap();
    assert_eq!(runs.len(), 120);
    let released = runs
        .iter()
        .filter(|r| r.config.net.recurrent == Recurrent::Released)
        .count();
    assert_eq!(released, 60);
    let plan_path = root.join("configs/try-study.toml");
    let plan = deepga::study::load_plan(&plan_path).unwrap();
    let runs = deepga::study::expand(&plan, &plan_path).unwrap();
    assert_eq!(runs.len(), 4);
    assert!(runs.iter().all(|r| r.config.ga.frame_budget == 200_000));
}
