//! `deepga study` end to end on a small plan: 2 games x 3 variants (standard, released,
//! random search) x 2 seeds at a tiny budget, with real ALE and libtorch. The second
//! invocation finds every run finished; an interrupted run is resumed.
use std::path::{Path, PathBuf};
use std::process::Command;

fn deepga(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_deepga"))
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

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("deepga-study-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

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

#[test]
fn a_small_study_runs_skips_finished_runs_and_resumes_interrupted_ones() {
    let dir = tmp("small");
    let plan = write_plan(&dir);
    let results = dir.join("results");
    // One run interrupted before its first generation finished: its folder and config
    // exist (as `deepga train` leaves them), nothing else.
    let interrupted = results.join("breakout/released/breakout-released-seed-2");
    let mut args = vec!["train", "--quiet", "--stop-after", "0", "--seed", "2"];
    let mut sets: Vec<String> = SET.iter().map(|s| s.to_string()).collect();
    sets.push("net.recurrent=\"released\"".into());
    sets.push("env.game=\"breakout\"".into());
    for s in &sets {
        args.extend(["--set", s.as_str()]);
    }
    let idir = interrupted.display().to_string();
    args.extend(["--run-dir", idir.as_str()]);
    let (ok, text) = deepga(&args);
    assert!(ok, "{text}");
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
    // The table compares each variant with the standard net, per game.
    let csv = std::fs::read_to_string(results.join("report/table.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.contains("released_welch_p"), "{header}");
    assert!(header.contains("random_search_mann_whitney_p"), "{header}");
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
    let dir = tmp("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("plan.toml");
    let p = path.display().to_string();
    for (plan, want) in [
        ("results = \"r\"\ngames = [\"nogame\"]\nseeds = [1]\n[[variant]]\nname = \"a\"\n", "nogame"),
        ("results = \"r\"\ngames = [\"pong\"]\nseeds = [1]\n[[variant]]\nname = \"a b\"\n", "variant name"),
        ("results = \"r\"\ngames = [\"pong\"]\nseeds = []\n[[variant]]\nname = \"a\"\n", "at least one"),
        ("results = \"r\"\ngames = [\"pong\"]\nseeds = [1]\n[[variant]]\nname = \"a\"\nset = [\"net.recurrent=\\\"nope\\\"\"]\n", "thesis, released"),
        ("results = \"r\"\ngames = [\"pong\"]\nseeds = [1]\nextra = 1\n[[variant]]\nname = \"a\"\n", "extra"),
    ] {
        std::fs::write(&path, plan).unwrap();
        let (ok, text) = deepga(&["study", "--quiet", &p]);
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
    let dir = tmp("two");
    let plan = write_plan(&dir);
    let p = plan.display().to_string();
    let spawn = || {
        Command::new(env!("CARGO_BIN_EXE_deepga"))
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
    let alone = tmp("two-alone");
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
    let dir = tmp("resume2");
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
        Command::new(env!("CARGO_BIN_EXE_deepga"))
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
