//! `deepga status` on a results tree holding a finished, a running, a stalled and a
//! failed run (real runs of the real game; the stalled and failed ones are copies of a
//! stopped run whose files are made old, or given the error a run records).
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, SystemTime};

const TINY: [&str; 9] = [
    "ga.population=4",
    "ga.truncation=2",
    "ga.elite_candidates=2",
    "ga.validation_episodes=2",
    "ga.frame_budget=0",
    "ga.final_eval_episodes=2",
    "ga.threads=1",
    "env.train_frame_cap=300",
    "env.eval_frame_cap=300",
];

fn tempdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("deepga-status-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn train_args(dir: &Path, seed: u64, gens: u64, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = ["train", "--quiet", "--seed"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    a.push(seed.to_string());
    a.push("--run-dir".into());
    a.push(dir.display().to_string());
    for o in TINY
        .iter()
        .map(|s| s.to_string())
        .chain([format!("ga.max_generations={gens}")])
    {
        a.push("--set".into());
        a.push(o);
    }
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

fn deepga(args: &[String]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

/// Sets every file's modification time in `dir` (recursively) `secs` into the past.
fn age(dir: &Path, secs: u64) {
    let t = SystemTime::now() - Duration::from_secs(secs);
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            age(&p, secs);
        } else {
            let f = std::fs::File::options().append(true).open(&p).unwrap();
            f.set_modified(t).unwrap();
        }
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// The `i`-th run's row (1-based) in the status text (rows in game, variant, seed,
/// folder order: the failed copy has seed 2 like the stalled one, in a later folder).
/// The row whose state is `state` (the rows are grouped by variant, and these runs'
/// configs differ in their budgets: `standard max_generations=N` are different
/// variants, so the rows' order is not the seeds').
fn row<'a>(text: &'a str, state: &str) -> &'a str {
    text.lines()
        .skip(1)
        .find(|l| l.contains(state))
        .unwrap_or_else(|| panic!("no row {state}: {text}"))
}

#[test]
fn status_shows_finished_running_stalled_and_failed_runs() {
    let root = tempdir("tree");
    let results = root.join("results");
    let run = |seed: u64, variant: &str| {
        results
            .join("frostbite")
            .join(variant)
            .join(format!("frostbite-{variant}-seed-{seed}"))
    };
    // Finished: a whole run with its eval.json.
    let (ok, text) = deepga(&train_args(&run(1, "standard"), 1, 2, &[]));
    assert!(ok, "{text}");
    // Stopped after one of three generations (as Ctrl-C leaves it), copied twice.
    let stopped = root.join("stopped");
    let (ok, text) = deepga(&train_args(&stopped, 2, 3, &["--stop-after", "1"]));
    assert!(ok, "{text}");
    // Stalled: no checkpoint for two hours.
    copy_dir(&stopped, &run(2, "standard"));
    age(&run(2, "standard"), 7200);
    // Failed: the run recorded an error after its last checkpoint.
    let failed = run(3, "standard");
    copy_dir(&stopped, &failed);
    age(&failed, 600);
    std::fs::write(
        failed.join("error.txt"),
        "20260101-000000 cannot write /x/log.csv: No space left on device\n",
    )
    .unwrap();
    // Running: a real run in progress (many generations), seen after its first checkpoint.
    let running = run(4, "standard");
    let mut child = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(train_args(&running, 4, 1000, &[]))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !running.join("checkpoint.json").exists() && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(Duration::from_millis(50));
    }
    let (ok, text) = deepga(&["status".into(), results.display().to_string()]);
    // A watch redraws in place.
    let mut watch = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(["status", "--watch", "--interval", "0.3"])
        .arg(&results)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // (The binary takes a while to start on a loaded machine: libtorch loads first.)
    std::thread::sleep(Duration::from_millis(5000));
    watch.kill().unwrap();
    let out = watch.wait_with_output().unwrap();
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(ok, "{text}");
    assert!(row(&text, "finished").contains("finished"), "{text}");
    assert!(row(&text, "finished").contains("(final)"), "{text}");
    assert!(row(&text, "stalled").contains("stalled"), "{text}");
    let f = row(&text, "failed");
    assert!(
        f.contains("failed") && f.contains("No space left on device"),
        "{text}"
    );
    let r = row(&text, "running");
    assert!(r.contains("running") && r.contains("/1000"), "{text}");
    assert_eq!(
        r.split_whitespace().nth(3),
        Some("4"),
        "seed 4 after its variant: {text}"
    );
    let totals = text.lines().last().unwrap();
    assert!(
        totals.starts_with("4 runs: 1 finished, 1 running, 1 stalled, 1 failed"),
        "{text}"
    );
    let watched = String::from_utf8_lossy(&out.stdout);
    assert!(watched.matches("\x1b[H\x1b[2J").count() >= 2, "{watched}");
    // One run folder on its own, and a folder with no runs (one line naming it).
    let (ok, text) = deepga(&["status".into(), run(1, "standard").display().to_string()]);
    assert!(
        ok && text.starts_with("game") && text.contains("1 runs: 1 finished"),
        "{text}"
    );
    let empty = root.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let (ok, text) = deepga(&["status".into(), empty.display().to_string()]);
    assert!(!ok && text.contains("no run folders"), "{text}");
    assert_eq!(text.trim().lines().count(), 1, "{text}");
    let _ = std::fs::remove_dir_all(&root);
}

/// A generation an hour long (the chapter-7 pilot's on a laptop) is not "stalled" while
/// its jobs finish: status reads the journal of the generation in flight for its jobs,
/// frames and liveness. Killed, and its files made two hours old, the run is stalled;
/// a journal written just now (a run that goes on) makes it running again.
#[test]
fn status_reads_the_generation_in_flight_from_its_journal() {
    let root = tempdir("journal");
    let dir = root.join("frostbite-long");
    let journal = dir.join(deepga::ga::journal::JOURNAL_FILE);
    let lines = || {
        std::fs::read_to_string(&journal)
            .map(|t| t.lines().filter(|l| l.ends_with('}')).count())
            .unwrap_or(0)
    };
    let mut child = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(train_args(&dir, 5, 1, &["--set", "ga.population=2000"]))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while lines() < 3 && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(Duration::from_millis(20));
    }
    let (ok, text) = deepga(&["status".into(), dir.display().to_string()]);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(ok, "{text}");
    assert!(
        !dir.join("checkpoint.json").exists(),
        "still in generation 0"
    );
    let r = text.lines().nth(1).unwrap();
    assert!(
        r.contains("running (gen 0: ") && r.contains(" jobs played)"),
        "{text}"
    );
    // game, variant, seed, gen, `F fr, gen 0/1`, the bar, elite, frames/s, ...
    let cells: Vec<&str> = r.split_whitespace().collect();
    assert_eq!(
        &cells[3..8],
        &[cells[3], cells[4], "fr,", "gen", "0/1"],
        "{text}"
    );
    assert_ne!(cells[4], "0", "the journal's frames are counted: {text}");
    assert!(
        cells[10].parse::<f64>().is_ok_and(|f| f > 0.0),
        "a pace: {text}"
    );

    age(&dir, 7200);
    let (_, text) = deepga(&["status".into(), dir.display().to_string()]);
    assert!(text.lines().nth(1).unwrap().contains("stalled"), "{text}");
    let f = std::fs::File::options()
        .append(true)
        .open(&journal)
        .unwrap();
    f.set_modified(SystemTime::now()).unwrap();
    let (_, text) = deepga(&["status".into(), dir.display().to_string()]);
    assert!(text.lines().nth(1).unwrap().contains("running"), "{text}");
    let _ = std::fs::remove_dir_all(&root);
}
