//! `deepga study` end to end on a small plan: 2 games x 3 variants (standard, released,
//! random search) x 2 seeds at a tiny budget, with real ALE and libtorch. The second
//! invocation finds every run finished; an interrupted run is resumed.
#[path = "support/run.rs"]
mod run_support;

use run_support::{outcome, tempdir, BIN};
use std::path::{Path, PathBuf};
use std::process::Command;

fn deepga(args: &[&str]) -> (bool, String) {
    deepga_in(&std::env::temp_dir(), args)
}

/// Runs the binary in `cwd` (a temporary folder: a plan's relative `results` lands
/// there, never in the source tree).
fn deepga_in(cwd: &Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(BIN)
        .current_dir(cwd)
        .args(args)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

const SET: [&str; 12] = [
    "net.arch=\"small\"",
    "ga.population=4",
    "ga.truncation=2",
    "ga.elite_candidates=2",
    "ga.validation_episodes=2",
    "ga.frame_budget=0",
    "ga.max_generations=2",
    "ga.final_eval_episodes=2",
    "ga.threads=2",
    "env.train_frame_cap=200",
    "env.eval_frame_cap=300",
    "ga.lockstep=2",
];

fn write_plan(dir: &Path) -> PathBuf {
    let set: Vec<String> = SET.iter().map(|s| format!("{s:?}")).collect();
    let plan = format!(
        "results = {results:?}\ngames = [\"frostbite\", \"breakout\"]\nseeds = [1, 2]\nset = [{set}]\n\n\
         [[variant]]\nname = \"standard\"\n\n\
         [[variant]]\nname = \"released\"\nset = [\"net.recurrent=\\\"released\\\"\"]\n\n\
         [[variant]]\nname = \"rs\"\nset = [\"ga.algorithm=\\\"random_search\\\"\"]\n",
        results = dir.join("results").display().to_string(),
        set = set.join(", ")
    );
    let path = dir.join("plan.toml");
    std::fs::write(&path, plan).unwrap();
    path
}

/// The plan's run breakout / released / seed 2 under `results`, interrupted before its
/// first generation finished: its folder and config exist (as `deepga train` leaves
/// them), nothing else.
fn interrupted_run(results: &Path) -> PathBuf {
    let run = results.join("breakout/released/breakout-released-seed-2");
    let mut args = vec!["train", "--quiet", "--stop-after", "0", "--seed", "2"];
    let mut sets: Vec<String> = SET.iter().map(|s| s.to_string()).collect();
    sets.push("net.recurrent=\"released\"".into());
    sets.push("env.game=\"breakout\"".into());
    for s in &sets {
        args.extend(["--set", s.as_str()]);
    }
    let r = run.display().to_string();
    args.extend(["--run-dir", r.as_str()]);
    let (ok, text) = deepga(&args);
    assert!(ok, "{text}");
    run
}

#[test]
fn a_small_study_runs_skips_finished_runs_and_resumes_interrupted_ones() {
    let dir = tempdir("small");
    let plan = write_plan(&dir);
    let results = dir.join("results");
    let interrupted = interrupted_run(&results);
    assert!(!interrupted.join("eval.json").exists());

    let p = plan.display().to_string();
    let (ok, text) = deepga(&["study", "--quiet", &p]);
    assert!(ok, "{text}");
    assert_eq!(text.matches(": training (").count(), 11, "{text}");
    assert_eq!(text.matches(": resuming (").count(), 1, "{text}");
    assert!(
        text.contains("breakout released seed 2: resuming"),
        "{text}"
    );
    for game in ["frostbite", "breakout"] {
        for v in ["standard", "released", "rs"] {
            for s in [1, 2] {
                let run = results.join(format!("{game}/{v}/{game}-{v}-seed-{s}"));
                assert!(run.join("eval.json").is_file(), "{}", run.display());
            }
        }
    }
    // The runs' configs are what the plan says.
    let rs = std::fs::read_to_string(results.join("frostbite/rs/frostbite-rs-seed-2/config.toml"))
        .unwrap();
    assert!(
        rs.contains("algorithm = \"random_search\"") && rs.contains("seed = 2"),
        "{rs}"
    );
    let rel = std::fs::read_to_string(
        results.join("breakout/released/breakout-released-seed-1/config.toml"),
    )
    .unwrap();
    assert!(
        rel.contains("recurrent = \"released\"") && rel.contains("game = \"breakout\""),
        "{rel}"
    );
    // The table compares each variant with the standard net, per game, each column
    // named as the plan names the variant (`rs`, not the config's `random_search`).
    let csv = std::fs::read_to_string(results.join("report/table.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.contains("released_welch_p"), "{header}");
    assert!(header.contains("rs_mann_whitney_p"), "{header}");
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "{csv}");
    assert!(rows[0].starts_with("frostbite,small,thesis,2,2,"), "{csv}");
    assert!(rows[1].starts_with("breakout,small,thesis,2,2,"), "{csv}");
    assert!(results.join("report/frostbite-small.png").is_file());
    assert!(results.join("report/breakout-small.png").is_file());

    // The same command again: every run is finished, nothing is trained.
    let stamp = |p: &Path| std::fs::metadata(p).unwrap().modified().unwrap();
    let eval = results.join("frostbite/standard/frostbite-standard-seed-1/eval.json");
    let before = stamp(&eval);
    let (ok, text) = deepga(&["study", "--quiet", &p]);
    assert!(ok, "{text}");
    assert_eq!(text.matches(": finished, skipped (").count(), 12, "{text}");
    assert_eq!(stamp(&eval), before);
    assert_eq!(
        std::fs::read_to_string(results.join("report/table.csv")).unwrap(),
        csv
    );
    // The study ends with the HTML page too, replaced at each invocation.
    let page = std::fs::read_to_string(results.join("report/index.html")).unwrap();
    assert!(
        page.contains("Table 7.2") && page.contains("Breakout"),
        "{page}"
    );

    // An unfinished folder made by another config than the plan's is refused, naming it.
    let other = results.join("frostbite/standard/frostbite-standard-seed-1");
    std::fs::remove_file(other.join("eval.json")).unwrap();
    let text = std::fs::read_to_string(&plan).unwrap();
    std::fs::write(&plan, text.replace("ga.population=4", "ga.population=5")).unwrap();
    let (ok, text) = deepga(&["study", "--quiet", &p]);
    assert!(!ok);
    assert!(
        text.contains("frostbite/standard/frostbite-standard-seed-1")
            && text.contains("another config"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_plans_are_refused_with_the_problem_named() {
    let dir = tempdir("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("plan.toml");
    let p = path.display().to_string();
    for (plan, want) in [
        ("results = \"r\"\ngames = [\"nogame\"]\nseeds = [1]\n[[variant]]\nname = \"a\"\n", "nogame"),
        ("results = \"r\"\ngames = [\"pong\"]\nseeds = [1]\n[[variant]]\nname = \"a b\"\n", "variant name"),
        ("results = \"r\"\ngames = [\"pong\"]\nseeds = []\n[[variant]]\nname = \"a\"\n", "at least one"),
        ("results = \"r\"\ngames = [\"pong\"]\nseeds = [1]\n[[variant]]\nname = \"a\"\nset = [\"net.recurrent=\\\"nope\\\"\"]\n", "thesis, released"),
        ("results = \"r\"\ngames = [\"pong\"]\nseeds = [1]\nextra = 1\n[[variant]]\nname = \"a\"\n", "extra"),
        ("results = \"r\"\ngames = [\"pong\"]\nseeds = [1]\nbaseline = \"ga\"\n[[variant]]\nname = \"a\"\n", "baseline \"ga\" is none of the variants"),
    ] {
        std::fs::write(&path, plan).unwrap();
        let (ok, text) = deepga_in(&dir, &["study", "--quiet", &p]);
        assert!(!ok, "{plan}");
        assert!(text.contains(want), "{plan}: {text}");
        assert_eq!(text.trim().lines().count(), 1, "one line: {text}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The log rows' generations and the elite chains: what two writers would duplicate.
fn run_outcome(dir: &Path) -> (Vec<String>, String) {
    let log: Vec<String> = std::fs::read_to_string(dir.join("log.csv"))
        .unwrap()
        .lines()
        .map(|l| l.split(',').take(8).collect::<Vec<_>>().join(","))
        .collect();
    let eval = std::fs::read_to_string(dir.join("eval.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&eval).unwrap();
    (log, v["scores"].to_string())
}

#[test]
fn two_studies_on_one_plan_share_its_runs_and_never_write_one_folder_twice() {
    let dir = tempdir("two");
    let plan = write_plan(&dir);
    let p = plan.display().to_string();
    let spawn = || {
        Command::new(BIN)
            .args(["study", "--quiet", &p])
            .output()
            .unwrap()
    };
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(spawn);
        let b = s.spawn(spawn);
        (a.join().unwrap(), b.join().unwrap())
    });
    let text = |o: &std::process::Output| {
        format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    };
    let (ta, tb) = (text(&a), text(&b));
    assert!(a.status.success(), "{ta}");
    assert!(b.status.success(), "{tb}");
    assert!(
        ta.contains("held by another process") || tb.contains("held by another process"),
        "one study must find a run the other holds:\n{ta}\n{tb}"
    );
    // A third invocation finds every run finished and writes the report.
    let (ok, text) = deepga(&["study", "--quiet", &p]);
    assert!(ok, "{text}");
    assert_eq!(text.matches("finished, skipped").count(), 12, "{text}");
    // Every run equals the same run made alone, so no generation was written twice.
    let results = dir.join("results");
    let alone = tempdir("two-alone");
    for (game, variant, seed) in [("frostbite", "standard", 1), ("breakout", "rs", 2)] {
        let run = results.join(format!("{game}/{variant}/{game}-{variant}-seed-{seed}"));
        let mut args = vec![
            "train".to_string(),
            "--quiet".into(),
            "--seed".into(),
            seed.to_string(),
        ];
        let mut sets: Vec<String> = SET.iter().map(|s| s.to_string()).collect();
        sets.push(format!("env.game=\"{game}\""));
        if variant == "rs" {
            sets.push("ga.algorithm=\"random_search\"".into());
        }
        for s in sets {
            args.extend(["--set".into(), s]);
        }
        let d = alone.join(format!("{game}-{variant}"));
        args.extend(["--run-dir".into(), d.display().to_string()]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (ok, text) = deepga(&args);
        assert!(ok, "{text}");
        assert_eq!(run_outcome(&run), run_outcome(&d), "{}", run.display());
    }
}

#[test]
fn a_second_resume_of_a_folder_is_refused_and_the_run_is_unchanged() {
    let dir = tempdir("resume2");
    let run = dir.join("run");
    let d = run.display().to_string();
    let mut base = vec!["train", "--quiet", "--seed", "3"];
    for s in SET.iter() {
        base.extend(["--set", s]);
    }
    let mut args = base.clone();
    args.extend([
        "--set",
        "ga.max_generations=4",
        "--stop-after",
        "1",
        "--run-dir",
        &d,
    ]);
    let (ok, text) = deepga(&args);
    assert!(ok, "{text}");
    let spawn = || {
        Command::new(BIN)
            .args(["resume", "--quiet", &d])
            .output()
            .unwrap()
    };
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(spawn);
        let b = s.spawn(spawn);
        (a.join().unwrap(), b.join().unwrap())
    });
    let (ok, refused) = match (a.status.success(), b.status.success()) {
        (true, false) => (a, b),
        (false, true) => (b, a),
        _ => panic!(
            "exactly one resume must run: {}\n{}",
            String::from_utf8_lossy(&a.stderr),
            String::from_utf8_lossy(&b.stderr)
        ),
    };
    let err = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(
        err.contains("being written by another deepga process (pid "),
        "{err}"
    );
    assert!(ok.status.success());
    // The folder equals the same run made without interruption.
    let alone = dir.join("alone").display().to_string();
    let mut args = base.clone();
    args.extend(["--set", "ga.max_generations=4", "--run-dir", &alone]);
    let (ok, text) = deepga(&args);
    assert!(ok, "{text}");
    assert_eq!(run_outcome(&run), run_outcome(Path::new(&alone)));
    // Each process that wrote the folder is in its provenance, with this build's id.
    let prov: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("provenance.json")).unwrap())
            .unwrap();
    let sessions = prov["sessions"].as_array().unwrap();
    let commands: Vec<&str> = sessions
        .iter()
        .map(|s| s["command"].as_str().unwrap())
        .collect();
    assert_eq!(commands, ["train", "resume"]);
    assert_eq!(sessions[1]["build_id"], deepga::provenance::BUILD_ID);
    assert!(!sessions[1]["cpu"].as_str().unwrap().is_empty());
}

/// A plan of 4 tiny runs (frostbite and breakout, seeds 1 and 2, the standard net) of
/// `generations` generations each, 2 threads per run.
fn four_runs(dir: &Path, generations: u64) -> (PathBuf, Vec<PathBuf>) {
    let set: Vec<String> = SET
        .iter()
        .map(|s| {
            s.replace(
                "ga.max_generations=2",
                &format!("ga.max_generations={generations}"),
            )
        })
        .map(|s| format!("{s:?}"))
        .collect();
    let results = dir.join("results");
    let plan = format!(
        "results = {:?}\ngames = [\"frostbite\", \"breakout\"]\nseeds = [1, 2]\nset = [{}]\n\n[[variant]]\nname = \"standard\"\n",
        results.display().to_string(),
        set.join(", ")
    );
    let path = dir.join("plan.toml");
    std::fs::write(&path, plan).unwrap();
    let runs = ["frostbite", "breakout"]
        .iter()
        .flat_map(|g| {
            let results = results.clone();
            [1, 2].map(move |s| results.join(format!("{g}/standard/{g}-standard-seed-{s}")))
        })
        .collect();
    (path, runs)
}

fn log_rows(run: &Path) -> usize {
    std::fs::read_to_string(run.join("log.csv"))
        .map(|s| s.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

fn wait_for(what: &str, child: &mut std::process::Child, mut done: impl FnMut() -> bool) {
    let t = std::time::Instant::now();
    while !done() {
        if let Ok(Some(status)) = child.try_wait() {
            panic!("the study ended ({status}) before {what}");
        }
        assert!(
            t.elapsed() < std::time::Duration::from_secs(300),
            "timed out waiting for {what}"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

#[test]
fn a_concurrent_study_equals_the_sequential_one_through_ctrl_c_and_sigkill() {
    let gens = 6;
    // The reference: one run after another.
    let seq = tempdir("seq");
    let (plan, seq_runs) = four_runs(&seq, gens);
    let (ok, text) = deepga(&[
        "study",
        "--quiet",
        "--concurrent",
        "1",
        &plan.display().to_string(),
    ]);
    assert!(ok, "{text}");
    assert!(text.contains("study: 1 run(s) at a time"), "{text}");

    // Two at a time: each run gets 1 of its 2 threads.
    let con = tempdir("con");
    let (plan, con_runs) = four_runs(&con, gens);
    let p = plan.display().to_string();
    let (ok, text) = deepga(&["study", "--quiet", "--concurrent", "2", &p]);
    assert!(ok, "{text}");
    assert!(
        text.contains("study: 2 run(s) at a time: --concurrent 2"),
        "{text}"
    );
    assert_eq!(text.matches(" | 1 threads | ").count(), 4, "{text}");
    assert!(con.join("results/report/table.csv").is_file());
    for (a, b) in seq_runs.iter().zip(&con_runs) {
        assert_eq!(outcome(a), outcome(b), "{}", b.display());
    }

    // Ctrl-C with two runs in flight stops both after their checkpoints and starts no
    // other; SIGKILL later; the same command then finishes the study, equal to the
    // sequential one.
    let int = tempdir("int");
    let (plan, int_runs) = four_runs(&int, gens);
    let p = plan.display().to_string();
    let spawn = || {
        Command::new(BIN)
            .args(["study", "--quiet", "--concurrent", "2", &p])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let mut child = spawn();
    wait_for("a generation of both runs in flight", &mut child, || {
        log_rows(&int_runs[0]) >= 1 && log_rows(&int_runs[1]) >= 1
    });
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let out = child.wait_with_output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    assert!(text.contains("study stopped after"), "{text}");
    for run in &int_runs[..2] {
        assert!(run.join("checkpoint.json").is_file(), "{}", run.display());
        assert!(!run.join("eval.json").exists(), "{}: {text}", run.display());
        let rows = log_rows(run);
        assert!(
            (1..gens as usize).contains(&rows),
            "{}: {rows} rows",
            run.display()
        );
    }
    assert!(!int_runs[2].exists() && !int_runs[3].exists(), "{text}");

    let mut child = spawn();
    let before = log_rows(&int_runs[0]);
    wait_for("another generation", &mut child, || {
        log_rows(&int_runs[0]) > before
    });
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let (ok, text) = deepga(&["study", "--quiet", "--concurrent", "2", &p]);
    assert!(ok, "{text}");
    assert!(text.contains(": resuming ("), "{text}");
    for (a, b) in seq_runs.iter().zip(&int_runs) {
        assert_eq!(outcome(a), outcome(b), "{}", b.display());
    }
    // The table names each game's best run folder: the same runs, under each study.
    let table = |d: &Path| {
        std::fs::read_to_string(d.join("results/report/table.csv"))
            .unwrap()
            .replace(&d.display().to_string(), "STUDY")
    };
    assert_eq!(table(&seq), table(&int));
    for d in [seq, con, int] {
        let _ = std::fs::remove_dir_all(&d);
    }
}

#[test]
fn concurrent_zero_is_refused() {
    let dir = tempdir("zero");
    let (plan, _) = four_runs(&dir, 1);
    let (ok, text) = deepga(&[
        "study",
        "--quiet",
        "--concurrent",
        "0",
        &plan.display().to_string(),
    ]);
    assert!(!ok);
    assert!(text.contains("--concurrent 0"), "{text}");
    assert_eq!(text.trim().lines().count(), 1, "{text}");
    assert!(!dir.join("results").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `deepga study PLAN --dry-run --out OUT` of a shipped plan: its output, after
/// checking it succeeded and wrote nothing.
fn dry_run(plan: &str, out: &Path) -> String {
    let plan = Path::new(env!("CARGO_MANIFEST_DIR")).join(plan);
    let (ok, text) = deepga(&[
        "study",
        plan.to_str().unwrap(),
        "--dry-run",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{text}");
    assert!(!out.exists(), "a dry run writes nothing");
    text
}

#[test]
fn a_dry_run_of_chapter_7_lists_its_120_runs_and_writes_nothing() {
    let dir = tempdir("dry-run");
    let out = dir.join("ch7");
    let text = dry_run("configs/chapter7/study.toml", &out);
    let runs: Vec<&str> = text.lines().filter(|l| l.contains(" training ")).collect();
    assert_eq!(runs.len(), 120, "{text}");
    assert!(
        runs.iter().all(|l| l.contains("4000000000")),
        "each run's 4e9 frames: {text}"
    );
    let total = text
        .lines()
        .find(|l| l.starts_with("120 runs (120 to train or resume)"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(
        total.contains(" h (") && total.contains("days)") && total.contains("GB of disk"),
        "{total}"
    );
    assert!(!out.exists(), "a dry run writes nothing");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_study_is_steered_by_set_out_and_only_and_table_runs_after_it() {
    let dir = tempdir("steer");
    let plan = write_plan(&dir);
    let pilot = dir.join("pilot");
    let p = plan.to_str().unwrap();
    let o = pilot.to_str().unwrap();
    for bad in ["variant=nope", "colour=red", "seed=x"] {
        let (ok, text) = deepga(&["study", p, "--out", o, "--only", bad, "--dry-run"]);
        assert!(!ok, "{bad}: {text}");
        assert_eq!(text.trim().lines().count(), 1, "one line: {text}");
    }
    let only = "game=frostbite,variant=standard,variant=released,seed=2..2";
    let (ok, text) = deepga(&["study", p, "--out", o, "--only", only, "--dry-run"]);
    assert!(ok, "{text}");
    assert!(text.contains("2 runs (2 to train or resume)"), "{text}");
    let (ok, text) = deepga(&[
        "study",
        p,
        "--quiet",
        "--out",
        o,
        "--only",
        only,
        "--set",
        "ga.max_generations=1",
    ]);
    assert!(ok, "{text}");
    let mut dirs = Vec::new();
    for v in ["standard", "released"] {
        let run = pilot.join(format!("frostbite/{v}/frostbite-{v}-seed-2"));
        let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
        assert!(config.contains("max_generations = 1"), "{config}");
        assert!(run.join("eval.json").is_file());
        dirs.push(run);
    }
    assert!(
        !dir.join("results").exists(),
        "--out replaced the plan's results"
    );
    assert!(
        !pilot.join("breakout").exists(),
        "--only kept frostbite only"
    );
    assert!(
        !pilot.join("frostbite/rs").exists(),
        "--only kept two variants"
    );
    // Each variant's best run (here its one run) has its elite's GIF, in the report.
    for d in &dirs {
        assert!(d.join("elite.gif").is_file(), "{}", d.display());
    }
    let page = std::fs::read_to_string(pilot.join("report/index.html")).unwrap();
    assert_eq!(page.matches("data:image/gif;base64,").count(), 2);
    let names = std::fs::read_to_string(pilot.join("study.json")).unwrap();
    assert!(
        names.contains("frostbite/released/frostbite-released-seed-2"),
        "{names}"
    );
    // The study's report files are deepga's own: table, plot and report run again.
    for cmd in ["table", "plot", "report"] {
        let (ok, text) = deepga(&[cmd, o]);
        assert!(ok, "{cmd} after study: {text}");
    }
    // The same folder with another config is refused (the pilot's budget is its own).
    let (ok, text) = deepga(&["study", p, "--quiet", "--out", o, "--only", only]);
    assert!(!ok && text.contains("made by another config"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_local_study_fills_the_machine_within_its_cores_and_memory() {
    use deepga::config::{Config, DEFAULT_CONFIG};
    use deepga::study::{local_concurrency, run_memory_bytes};
    let ch7 = Config::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/chapter7/frostbite-standard.toml"),
        &[],
    )
    .unwrap();
    // A 64-core workstation, population 1000: 16 train jobs per thread need 2 runs.
    let (k, why) = local_concurrency(64, Some(256_000_000_000), &ch7, 120);
    assert_eq!(k, 2, "{why}");
    // A chapter-7 run on 32 threads: 0.2 GB + 50 vectors of 16.2 MB + 32 x 86 MB.
    let need = run_memory_bytes(&ch7, 32) as f64 / 1e9;
    assert!((3.7..3.9).contains(&need), "{need} GB");
    // Memory bounds K, and says so.
    let (k, why) = local_concurrency(64, Some(6_000_000_000), &ch7, 120);
    assert_eq!(k, 1, "{why}");
    assert!(why.contains("bounded by memory"), "{why}");
    // The try-study's population 16 on 2 cores: 2 runs, never more than the cores.
    let small = Config::from_str_with(DEFAULT_CONFIG, "d", &["ga.population=16".into()]).unwrap();
    assert_eq!(local_concurrency(2, None, &small, 4).0, 2);
    let (k, why) = local_concurrency(2, None, &small, 1);
    assert_eq!(k, 1, "one run left: {why}");
    let tiny = Config::from_str_with(
        DEFAULT_CONFIG,
        "d",
        &[
            "ga.population=2".into(),
            "ga.truncation=1".into(),
            "ga.elite_candidates=1".into(),
        ],
    )
    .unwrap();
    let (k, why) = local_concurrency(2, None, &tiny, 12);
    assert_eq!(k, 2, "bounded by the 2 CPUs: {why}");
    assert!(why.contains("logical CPUs"), "{why}");
}

#[test]
fn a_dry_run_counts_the_es_familys_dense_elites_on_disk() {
    // An ES run writes its mean (4 bytes a parameter, 1.0 M for the Small net) every
    // generation; a GA elite grows by one seed.
    let dir = tempdir("dry-run-es");
    let text = dry_run("configs/es/ga-vs-es-small.toml", &dir.join("ga-vs-es"));
    let disk_mb = |variant: &str| -> f64 {
        let line = text
            .lines()
            .find(|l| l.contains(&format!(" {variant} ")) && l.contains(" training "))
            .unwrap_or_else(|| panic!("{variant}: {text}"));
        line.split_whitespace().last().unwrap().parse().unwrap()
    };
    let (ga, es) = (disk_mb("ga"), disk_mb("es"));
    assert!(ga < 1.0, "a GA run's folder is small: {ga} MB\n{text}");
    // At least one generation's mean and the checkpoint's three vectors of 4 MB.
    assert!(es > 16.0, "an ES run's dense elites: {es} MB\n{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run killed inside a generation resumes it from its journal: the dry run counts the
/// journal's frames as done (here one journaled job of 12,345 frames in generation 0).
#[test]
fn a_dry_run_counts_the_generation_in_flight_from_its_journal() {
    use deepga::eval::{Episode, JobTime, Phase};
    use deepga::ga::journal::{BatchTag, Journal};
    let dir = tempdir("dry-run-journal");
    let plan = write_plan(&dir);
    let run = interrupted_run(&dir.join("results"));
    let journal = Journal::open(&run).unwrap();
    let tag = BatchTag {
        key: "0000000000000000".into(),
        generation: 0,
        phase: Phase::Train,
    };
    let time = JobTime {
        job: 0,
        worker: "local/0".into(),
        start: 1.0,
        end: 2.0,
        of_job: 0,
        first_episode: 0,
    };
    let episode = Episode {
        ret: 1.0,
        frames: 12_345,
        steps: 3_086,
        bc: Vec::new(),
    };
    journal.record(&tag, &time, &[episode]);
    journal.check().unwrap();
    let p = plan.display().to_string();
    let only = "game=breakout,variant=released,seed=2..2";
    let (ok, text) = deepga(&["study", &p, "--only", only, "--dry-run"]);
    assert!(ok, "{text}");
    let line = text
        .lines()
        .find(|l| l.contains(" resuming "))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(line.split_whitespace().any(|c| c == "12345"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
