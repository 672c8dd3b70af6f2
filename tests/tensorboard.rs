//! TensorBoard event files read by the real `tensorboard` package (its
//! `EventAccumulator`, in the project's venv that `scripts/setup.sh` makes): a tiny run's
//! scalars equal its `log.csv`, and a run killed with SIGKILL (with a torn record) and
//! resumed holds every generation's step exactly once.
use deepga::config::{Config, DEFAULT_CONFIG};
use deepga::ga::run::{train, RunOptions};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const TINY: [&str; 10] = [
    "ga.population=4",
    "ga.truncation=2",
    "ga.elite_candidates=2",
    "ga.validation_episodes=2",
    "ga.max_generations=4",
    "ga.frame_budget=0",
    "ga.final_eval_episodes=2",
    "ga.threads=2",
    "env.train_frame_cap=400",
    "env.eval_frame_cap=400",
];

fn tempdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("deepga-tb-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The venv `scripts/setup.sh` links at `.deps/venv`.
fn python() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(".deps/venv/bin/python");
    assert!(
        p.is_file(),
        "{} is missing: run `bash scripts/setup.sh` (it installs tensorboard)",
        p.display()
    );
    p
}

/// Every scalar `(step, value)` and every histogram `(step, count)` per tag, as
/// TensorBoard's `EventAccumulator` reads the folder (all its files, in name order).
/// Orphan purging is off, so a step written twice would show twice.
struct Read {
    scalars: BTreeMap<String, Vec<(u64, f64)>>,
    histograms: BTreeMap<String, Vec<(u64, f64)>>,
}

const READER: &str = r#"
import sys, json
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
ea = EventAccumulator(sys.argv[1], size_guidance={"scalars": 0, "histograms": 0}, purge_orphaned_data=False)
ea.Reload()
tags = ea.Tags()
print(json.dumps({
    "scalars": {t: [[e.step, e.value] for e in ea.Scalars(t)] for t in tags["scalars"]},
    "histograms": {t: [[e.step, e.histogram_value.num] for e in ea.Histograms(t)] for t in tags["histograms"]},
}))
"#;

fn read_tb(dir: &Path) -> Read {
    let out = Command::new(python())
        .args(["-c", READER])
        .arg(dir.join("tb"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let parse = |k: &str| {
        v[k].as_object()
            .unwrap()
            .iter()
            .map(|(t, rows)| {
                let rows = rows
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|r| (r[0].as_u64().unwrap(), r[1].as_f64().unwrap()))
                    .collect();
                (t.clone(), rows)
            })
            .collect()
    };
    Read {
        scalars: parse("scalars"),
        histograms: parse("histograms"),
    }
}

/// `log.csv` as columns by name.
fn log_columns(dir: &Path) -> BTreeMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(dir.join("log.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut cols: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for line in lines {
        for (h, x) in header.iter().zip(line.split(',')) {
            cols.entry(h.clone()).or_default().push(x.parse().unwrap());
        }
    }
    cols
}

/// TensorBoard's scalars equal the log's columns (as f32, TensorBoard's type; the
/// rounded timing columns to their printed precision), with the frames as the steps.
fn assert_matches_log(dir: &Path, read: &Read) {
    let log = log_columns(dir);
    let frames: Vec<u64> = log["frames"].iter().map(|&f| f as u64).collect();
    assert!(frames.len() >= 2, "{frames:?}");
    for (tag, col, tol) in [
        ("elite/validation_mean", "elite_validation_mean", 0.0f64),
        ("train/best", "train_best", 0.0),
        ("train/mean", "train_mean", 0.0),
        ("train/median", "train_median", 0.0),
        ("generation", "generation", 0.0),
        ("speed/frames_per_second", "frames_per_second", 0.051),
        ("time/generation_seconds", "wall_seconds", 0.00051),
    ] {
        let got = &read.scalars[tag];
        let steps: Vec<u64> = got.iter().map(|r| r.0).collect();
        assert_eq!(
            steps, frames,
            "{tag}: one step per generation, the frames so far"
        );
        for ((_, v), want) in got.iter().zip(&log[col]) {
            let want32 = *want as f32 as f64;
            assert!(
                (v - want32).abs() <= tol.max(want32.abs() * 1e-6),
                "{tag}: {v} against log.csv {want}"
            );
        }
    }
    for tag in ["time/train_seconds", "time/validate_seconds"] {
        let steps: Vec<u64> = read.scalars[tag].iter().map(|r| r.0).collect();
        assert_eq!(steps, frames, "{tag}");
    }
    let h = &read.histograms["train/returns"];
    assert_eq!(h.iter().map(|r| r.0).collect::<Vec<_>>(), frames);
    assert!(
        h.iter().all(|r| r.1 == 4.0),
        "one return per individual: {h:?}"
    );
    // The final evaluation's mean, at the last step.
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    let fin = &read.scalars["final/eval_mean"];
    assert_eq!(fin.len(), 1, "{fin:?}");
    assert_eq!(fin[0].0, *frames.last().unwrap());
    assert_eq!(fin[0].1, eval["mean"].as_f64().unwrap() as f32 as f64);
}

#[test]
fn a_tiny_runs_event_files_equal_its_log() {
    let dir = tempdir("tiny");
    let cfg = Config::from_str_with(DEFAULT_CONFIG, "d", &TINY.map(String::from)).unwrap();
    let opts = RunOptions {
        quiet: true,
        ..Default::default()
    };
    train(cfg, Path::new("."), Some(&dir), &opts).unwrap();
    let files = deepga::output::tensorboard::event_files(&dir.join("tb")).unwrap();
    assert_eq!(files.len(), 1, "{files:?}");
    let read = read_tb(&dir);
    assert_matches_log(&dir, &read);
    let _ = std::fs::remove_dir_all(&dir);
}

fn deepga(args: &[String]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn a_run_killed_and_resumed_has_every_step_once() {
    let dir = tempdir("killed");
    let mut args = vec![
        "train".to_string(),
        "--quiet".into(),
        "--run-dir".into(),
        dir.display().to_string(),
    ];
    for o in TINY {
        args.push("--set".into());
        args.push(o.into());
    }
    // SIGKILL once the first generation's events are written (maybe its checkpoint too).
    let mut child = deepga(&args);
    let tb = dir.join("tb");
    let t0 = std::time::Instant::now();
    let written = || {
        deepga::output::tensorboard::event_files(&tb)
            .ok()
            .and_then(|f| {
                f.first()
                    .map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0))
            })
            .is_some_and(|len| len > 100)
    };
    while !written() && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(written(), "the first generation's events were written");
    // A kill inside a write leaves half a record: append one.
    let files = deepga::output::tensorboard::event_files(&tb).unwrap();
    let last = files.last().unwrap();
    let mut bytes = std::fs::read(last).unwrap();
    bytes.extend_from_slice(&[7, 0, 0, 0, 0, 0, 0, 0, 1, 2]);
    std::fs::write(last, &bytes).unwrap();
    // Resume one generation, then to the end: three sessions, three files.
    let resume = |extra: &[&str]| {
        let mut a = vec![
            "resume".to_string(),
            "--quiet".into(),
            dir.display().to_string(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        assert!(deepga(&a).wait().unwrap().success());
    };
    resume(&["--stop-after", "1"]);
    resume(&[]);
    let files = deepga::output::tensorboard::event_files(&tb).unwrap();
    assert_eq!(files.len(), 3, "one file per session: {files:?}");
    let read = read_tb(&dir);
    assert_matches_log(&dir, &read);
    let _ = std::fs::remove_dir_all(&dir);
}

fn deepga_ok(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{:?}: {}",
        args,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `history.csv`'s `(generation, best)` rows.
fn history_best(dir: &Path) -> Vec<(u64, f64)> {
    std::fs::read_to_string(dir.join("history.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[0].parse().unwrap(), c[1].parse().unwrap())
        })
        .collect()
}

fn assert_rc_matches_history(dir: &Path) {
    let read = read_tb(dir);
    let want = history_best(dir);
    assert!(!want.is_empty());
    let got = &read.scalars["rc/best_fitness"];
    assert_eq!(got.len(), want.len(), "one step per generation: {got:?}");
    for ((gs, gv), (ws, wv)) in got.iter().zip(&want) {
        assert_eq!(gs, ws, "step = generation");
        assert_eq!(*gv, *wv as f32 as f64, "generation {ws}");
    }
}

#[test]
fn rc_task_runs_write_events_with_the_generation_as_step() {
    let d = tempdir("rc");
    std::fs::create_dir_all(&d).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let p = |s: &str| d.join(s).display().to_string();
    // Chapters 3, 5, 6: `rc evolve` of a modular agent.
    let cfg = root.join("configs/rc_task/static_sm.toml");
    deepga_ok(&[
        "rc",
        "evolve",
        cfg.to_str().unwrap(),
        "--max-generations",
        "3",
        "--robustness-worlds",
        "20",
        "--out",
        &p("modular"),
    ]);
    assert_rc_matches_history(&d.join("modular"));
    // Chapter 4: one generation, then resumed to three (two sessions, no step twice).
    let shipped =
        std::fs::read_to_string(root.join("configs/rc_task/neat/exp1_hyperneat.toml")).unwrap();
    let dn = root.join("configs/rc_task/pre_evolved_dn.json");
    std::fs::write(
        d.join("hyperneat.toml"),
        shipped.replace("../pre_evolved_dn.json", dn.to_str().unwrap()),
    )
    .unwrap();
    deepga_ok(&[
        "rc",
        "evolve",
        &p("hyperneat.toml"),
        "--max-generations",
        "1",
        "--robustness-worlds",
        "20",
        "--out",
        &p("neat"),
    ]);
    let c = std::fs::read_to_string(d.join("neat/config.toml")).unwrap();
    std::fs::write(
        d.join("neat/config.toml"),
        c.replace("max_generations = 1", "max_generations = 3"),
    )
    .unwrap();
    deepga_ok(&["rc", "resume", &p("neat"), "--robustness-worlds", "20"]);
    let files = deepga::output::tensorboard::event_files(&d.join("neat/tb")).unwrap();
    assert_eq!(files.len(), 2, "{files:?}");
    assert_rc_matches_history(&d.join("neat"));
    assert_eq!(history_best(&d.join("neat")).len(), 3);
    let _ = std::fs::remove_dir_all(&d);
}
