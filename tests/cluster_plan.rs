//! `deepga cluster-plan` on run folders with a synthetic `jobs.csv`, whose answers are
//! worked out by hand in the comments.
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_deepga");

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("deepga-cluster-plan-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn deepga(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(BIN).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A run folder of population 4 and budget 5,000 frames whose two recorded generations
/// are each train jobs of [3, 1, 1, 1] s and one validate job of 2 s, 100 frames each
/// (500 frames a generation, as its log.csv says).
fn run_folder(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(
        dir.join("config.toml"),
        "seed = 1\n[env]\ngame = \"frostbite\"\n[net]\narch = \"small\"\n[ga]\npopulation = 4\nframe_budget = 5000\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("log.csv"),
        "generation,frames,elite_validation_mean,elite_individual,elite_mutations,train_best,train_mean,train_median,wall_seconds,frames_per_second\n\
         0,500,1,0,1,1,1,1,5.0,100\n1,1000,1,0,1,1,1,1,5.0,100\n",
    )
    .unwrap();
    let mut jobs = String::from("generation,phase,job,episodes,frames,worker,start,end\n");
    for g in 0..2 {
        let t = 1_700_000_000.0 + 10.0 * g as f64;
        for (j, d) in [3.0, 1.0, 1.0, 1.0].iter().enumerate() {
            jobs.push_str(&format!(
                "{g},train,{j},1,100,local/0,{t:.6},{:.6}\n",
                t + d
            ));
        }
        jobs.push_str(&format!(
            "{g},validate,0,2,100,local/1,{:.6},{:.6}\n",
            t + 3.0,
            t + 5.0
        ));
    }
    std::fs::write(dir.join("jobs.csv"), jobs).unwrap();
}

#[test]
fn the_table_replays_the_recorded_jobs() {
    let d = tmp("table");
    let run = d.join("run");
    run_folder(&run);
    let out = d.join("out");
    let (r, o) = (run.display().to_string(), out.display().to_string());
    let (ok, stdout, stderr) = deepga(&[
        "cluster-plan",
        &r,
        "--workers",
        "2",
        "--concurrent",
        "1,2",
        "--budget",
        "5000",
        "--out",
        &o,
    ]);
    assert!(ok, "{stderr}");
    let csv = std::fs::read_to_string(out.join("cluster-plan.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(
        rows[0],
        "workers,concurrent,picked,busy,idle_train_barrier_seconds,idle_validate_barrier_seconds,generation_seconds,frames_per_core_second,run_seconds,study_seconds"
    );
    // K = 1 on 2 threads: train 0-3 | 0-1, 1-2, 2-3; validate 3-5 while the other
    // thread waits: a generation takes 5 s, 8 of 10 thread-seconds busy, no idle at
    // the train barrier, 2 thread-s = 1 s of the pool at the validate barrier, 500
    // frames / 5 s / 2 threads = 50 frames/s per thread. 5,000 frames = 10 generations
    // = 50 s a run; the chapter-7 study's 120 runs one at a time: 6,000 s.
    assert_eq!(
        rows[1], "2,1,false,0.8000,0.000,1.000,5.000,50.0,50,6000",
        "{csv}"
    );
    // K = 2: both runs' train jobs in turn on the two threads (0-3, 3-4, 4-5, 5-6),
    // then both validate jobs (6-8): 8 s a generation, never idle, 1,000 frames / 8 s
    // / 2 = 62.5 frames/s per thread; 80 s a run; 60 waves of 2: 4,800 s.
    assert_eq!(
        rows[2], "2,2,false,1.0000,0.000,0.000,8.000,62.5,80,4800",
        "{csv}"
    );
    // The K `deepga study` picks, ceil(16 x 2 / 4) = 8, is added and marked.
    assert!(rows[3].starts_with("2,8,true,"), "{csv}");
    assert_eq!(rows.len(), 4, "{csv}");
    assert!(stdout.contains("8*"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("cluster-plan.json")).unwrap())
            .unwrap();
    assert_eq!(json["budget"], 5000);
    assert_eq!(json["study_runs"], 120);
    assert_eq!(json["rows"][0]["generation_seconds"], 5.0);

    // Run again, it regenerates its own files: the same bytes, exit 0.
    let again = [
        "cluster-plan",
        &r,
        "--workers",
        "2",
        "--concurrent",
        "1,2",
        "--budget",
        "5000",
        "--out",
        &o,
    ];
    let json_before = std::fs::read(out.join("cluster-plan.json")).unwrap();
    for _ in 0..2 {
        let (ok, _, stderr) = deepga(&again);
        assert!(ok, "{stderr}");
        assert_eq!(
            std::fs::read_to_string(out.join("cluster-plan.csv")).unwrap(),
            csv
        );
        assert_eq!(
            std::fs::read(out.join("cluster-plan.json")).unwrap(),
            json_before
        );
    }
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [".deepga-written", "cluster-plan.csv", "cluster-plan.json"]
    );
    // Other settings replace them (deepga wrote them).
    let (ok, _, stderr) = deepga(&["cluster-plan", &r, "--workers", "3", "--out", &o]);
    assert!(ok, "{stderr}");
    assert!(std::fs::read_to_string(out.join("cluster-plan.csv"))
        .unwrap()
        .contains("\n3,"));

    // A file of the same name deepga did not write is never overwritten: one line
    // naming it, and the folder's other files untouched.
    let foreign = d.join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("cluster-plan.json"), b"mine").unwrap();
    let f = foreign.display().to_string();
    let (ok, _, stderr) = deepga(&["cluster-plan", &r, "--workers", "2", "--out", &f]);
    assert!(!ok);
    assert!(
        stderr.contains("cluster-plan.json: exists and is not a file deepga cluster-plan wrote")
            && stderr.contains("--out DIR"),
        "{stderr}"
    );
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert_eq!(
        std::fs::read(foreign.join("cluster-plan.json")).unwrap(),
        b"mine"
    );
    assert_eq!(
        std::fs::read_dir(&foreign).unwrap().count(),
        1,
        "nothing written"
    );
    // Nor is one of deepga's files edited since it wrote it.
    std::fs::write(out.join("cluster-plan.csv"), "edited\n").unwrap();
    let (ok, _, stderr) = deepga(&["cluster-plan", &r, "--workers", "2", "--out", &o]);
    assert!(
        !ok && stderr.contains("cluster-plan.csv: exists"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("cluster-plan.csv")).unwrap(),
        "edited\n"
    );

    // Without --out, beside the (first) run folder, whatever the current folder is.
    let elsewhere = d.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    for _ in 0..2 {
        let st = Command::new(BIN)
            .args(["cluster-plan", &r, &r, "--workers", "2"])
            .current_dir(&elsewhere)
            .output()
            .unwrap();
        assert!(
            st.status.success(),
            "{}",
            String::from_utf8_lossy(&st.stderr)
        );
    }
    assert!(run.join("cluster-plan/cluster-plan.csv").is_file());
    assert_eq!(std::fs::read_dir(&elsewhere).unwrap().count(), 0);

    // `--budget config` is the folder's ga.frame_budget (5,000 here), and `--plan`
    // counts a plan's runs: 2 games x 1 variant x 3 seeds = 6 runs, 6 x 50 s at K = 1.
    let plan = d.join("plan.toml");
    std::fs::write(
        &plan,
        "results = \"r\"\ngames = [\"frostbite\", \"breakout\"]\nseeds = [1, 2, 3]\n[[variant]]\nname = \"standard\"\n",
    )
    .unwrap();
    let o2 = d.join("out2").display().to_string();
    let p = plan.display().to_string();
    let (ok, _, stderr) = deepga(&[
        "cluster-plan",
        &r,
        "--workers",
        "2",
        "--concurrent",
        "1",
        "--budget",
        "config",
        "--plan",
        &p,
        "--out",
        &o2,
    ]);
    assert!(ok, "{stderr}");
    let csv = std::fs::read_to_string(d.join("out2/cluster-plan.csv")).unwrap();
    assert!(csv.lines().nth(1).unwrap().ends_with(",50,300"), "{csv}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_input_is_one_line_naming_the_fix() {
    let d = tmp("bad");
    let run = d.join("run");
    run_folder(&run);
    let r = run.display().to_string();
    let o = d.join("out").display().to_string();
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = empty.display().to_string();
    for (args, want) in [
        (vec!["cluster-plan", &e, "--out", &o], "jobs.csv: missing"),
        (
            vec!["cluster-plan", &r, "--workers", "0", "--out", &o],
            "--workers 0",
        ),
        (
            vec!["cluster-plan", &r, "--concurrent", "0", "--out", &o],
            "--concurrent 0",
        ),
        (
            vec!["cluster-plan", &r, "--budget", "lots", "--out", &o],
            "--budget \"lots\"",
        ),
    ] {
        let (ok, _, stderr) = deepga(&args);
        assert!(!ok, "{args:?}");
        assert!(stderr.contains(want), "{args:?}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    }
    // A malformed jobs.csv names the file and the line.
    std::fs::write(
        run.join("jobs.csv"),
        "generation,phase,job,episodes,frames,worker,start,end\n0,train,0,1,100,w,5,4\n",
    )
    .unwrap();
    let (ok, _, stderr) = deepga(&["cluster-plan", &r, "--out", &o]);
    assert!(!ok);
    assert!(stderr.contains("jobs.csv: line 2: end"), "{stderr}");
    assert!(!d.join("out").exists(), "nothing written");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn split_validation_replays_one_episode_validation_jobs() {
    let d = tmp("split");
    let run = d.join("run");
    run_folder(&run);
    let r = run.display().to_string();
    let row = |out: &Path, extra: &[&str]| {
        let o = out.display().to_string();
        let mut args = vec![
            "cluster-plan",
            &r,
            "--workers",
            "2",
            "--concurrent",
            "1",
            "--budget",
            "5000",
            "--out",
            &o,
        ];
        args.extend_from_slice(extra);
        let (ok, stdout, stderr) = deepga(&args);
        assert!(ok, "{stderr}");
        let csv = std::fs::read_to_string(out.join("cluster-plan.csv")).unwrap();
        (csv.lines().nth(1).unwrap().to_string(), stdout)
    };
    // The validate job of 2 episodes in 2 s becomes 2 jobs of 1 s: on 2 threads, train
    // 0-3 | 0-1, 1-2, 2-3, validate 3-4 on both: 4 s a generation, 8 of 8 thread-s
    // busy, nothing idle, 500 frames / 4 s / 2 = 62.5 frames/s per thread; 10
    // generations = 40 s a run, 120 runs one at a time 4,800 s.
    let (plain, stdout) = row(&d.join("out-1"), &["--split-validation"]);
    assert_eq!(plain, "2,1,false,1.0000,0.000,0.000,4.000,62.5,40,4800");
    assert!(
        stdout.contains("validation split into one-episode jobs"),
        "{stdout}"
    );
    // A lockstep gain of 1.5: each one-episode job takes 1.5 s, validate 3-4.5: 4.5 s a
    // generation, 9 of 9 thread-s busy, 500 / 4.5 / 2 = 55.6 frames/s; 45 s a run.
    let (slow, _) = row(&d.join("out-2"), &["--split-validation", "1.5"]);
    assert_eq!(slow, "2,1,false,1.0000,0.000,0.000,4.500,55.6,45,5400");
    // A gain that is not a positive number is a one-line error.
    let o = d.join("out-3").display().to_string();
    let (ok, _, stderr) = deepga(&["cluster-plan", &r, "--out", &o, "--split-validation=0"]);
    assert!(!ok && stderr.contains("--split-validation 0"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}

/// A run folder of the Large net (direct convolutions) whose two recorded generations
/// are each 4 train jobs of 4,000 frames (1,000 agent steps) in 1.2 s: 833 steps/s per
/// busy thread, as the Large net plays on one core.
fn large_run_folder(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(
        dir.join("config.toml"),
        "seed = 1\n[env]\nkind = \"atari\"\ngame = \"frostbite\"\n[net]\narch = \"large\"\nconv_impl = \"direct\"\n[ga]\npopulation = 4\nframe_budget = 160000\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("log.csv"),
        "generation,frames,elite_validation_mean,elite_individual,elite_mutations,train_best,train_mean,train_median,wall_seconds,frames_per_second\n\
         0,16000,1,0,1,1,1,1,2.4,6667\n1,32000,1,0,1,1,1,1,2.4,6667\n",
    )
    .unwrap();
    let mut jobs = String::from("generation,phase,job,episodes,frames,worker,start,end\n");
    for g in 0..2 {
        let t = 1_700_000_000.0 + 10.0 * g as f64;
        for j in 0..4 {
            jobs.push_str(&format!(
                "{g},train,{j},1,4000,local/0,{t:.6},{:.6}\n",
                t + 1.2
            ));
        }
    }
    std::fs::write(dir.join("jobs.csv"), jobs).unwrap();
}

#[test]
fn a_node_caps_each_thread_at_its_share_of_the_memory_bandwidth() {
    let d = tmp("node");
    let run = d.join("run");
    large_run_folder(&run);
    let r = run.display().to_string();
    let plan = |name: &str, extra: &[&str]| {
        let o = d.join(name).display().to_string();
        let mut args = vec![
            "cluster-plan",
            &r,
            "--workers",
            "2",
            "--concurrent",
            "1",
            "--budget",
            "160000",
            "--out",
            &o,
        ];
        args.extend_from_slice(extra);
        let (ok, stdout, stderr) = deepga(&args);
        assert!(ok, "{args:?}: {stderr}");
        let csv = std::fs::read_to_string(d.join(name).join("cluster-plan.csv")).unwrap();
        let row: Vec<f64> = csv
            .lines()
            .nth(1)
            .unwrap()
            .split(',')
            .map(|c| c.parse().unwrap_or(-1.0))
            .collect();
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(d.join(name).join("cluster-plan.json")).unwrap(),
        )
        .unwrap();
        (row, stdout, json)
    };
    // K = 1 on 2 threads: the 4 jobs of 1.2 s two at a time, 2.4 s a generation, 16,000
    // frames / 2.4 s / 2 threads = 3,333 frames/s per thread; 10 generations, 24 s a run.
    let (plain, stdout, json) = plan("plain", &[]);
    assert!((plain[6] - 2.4).abs() < 1e-9, "{plain:?}");
    assert!((plain[7] - 3333.3).abs() < 0.1, "{plain:?}");
    assert!(!stdout.contains("node:"), "{stdout}");
    assert!(json["node"].is_null());
    // The Large net's weights: fc.weight 512 x 7744 f32 = 15,859,712 bytes, of which a
    // batch-1 step reads half (7,929,856); the other parameters (conv1-3, biases, the
    // output layer for 18 actions) 87,730 x 4 = 350,920: 8,280,776 bytes a step. At
    // 4 x 1,000 steps in 4 x 1.2 s a busy thread reads 6.90 GB/s.
    let need: f64 = 8_280_776.0 * 4000.0 / 4.8 / 1e9;
    // 460 GB/s over 64 threads = 7.19 GB/s each: more than a thread needs, so the
    // recorded rate holds and the table is the plain one.
    let (fast, stdout, json) = plan("fast", &["--node", "64:460"]);
    assert_eq!(fast, plain);
    assert!(
        stdout.contains("bound: compute and the emulator, not memory"),
        "{stdout}"
    );
    assert!(stdout.contains("6.90 GB/s per thread"), "{stdout}");
    assert!(
        stdout.contains("8.3 MB of weights a training step"),
        "{stdout}"
    );
    assert_eq!(json["node"]["memory_bound"], false);
    assert_eq!(json["node"]["bytes"]["fc"], 15_859_712.0);
    assert_eq!(json["node"]["batch1_bytes_per_step"], 8_280_776.0);
    // 200 GB/s over 64 threads = 3.125 GB/s each: memory-bound, every job 6.90 / 3.125
    // = 2.21x longer: 5.30 s a generation, 1,509 frames/s per thread.
    let (slow, stdout, json) = plan("slow", &["--node", "64:200"]);
    let f = need / 3.125;
    assert!((f - 2.208).abs() < 1e-3, "{f}");
    assert!((slow[6] - 2.4 * f).abs() < 1e-3, "{slow:?}");
    assert!((slow[7] - 3333.33 / f).abs() < 0.1, "{slow:?}");
    assert!((slow[8] - 24.0 * f).abs() < 1.0, "{slow:?}");
    assert!(
        stdout.contains("bound: memory bandwidth (442 > 200 GB/s)")
            && stdout.contains("0.45x its recorded rate")
            && stdout.contains("2.21x longer"),
        "{stdout}"
    );
    assert!(stdout.contains("at the recorded rate)"), "{stdout}");
    assert_eq!(json["node"]["memory_bound"], true);
    assert!((json["node"]["slowdown"].as_f64().unwrap() - f).abs() < 1e-6);
    // A malformed --node is one line naming the form, and nothing is written.
    for bad in ["64", "64:", "0:200", "64:-1", "x:200", "64:nan"] {
        let o = d.join("bad").display().to_string();
        let (ok, _, stderr) = deepga(&["cluster-plan", &r, "--node", bad, "--out", &o]);
        assert!(!ok, "{bad}");
        assert!(
            stderr.contains(&format!("--node {bad:?}: give CORES:GBPS")),
            "{bad}: {stderr}"
        );
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(!d.join("bad").exists(), "nothing written");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn an_evolution_strategys_master_update_is_added_to_each_generation() {
    // The Large run folder relabelled as OpenAI-ES with N = 5000: each update reads
    // 2,500 noise slices of the Large net's 4,052,658 parameters (18 actions), 40.5 GB,
    // 1.55 s at the default 26.1 GB/s, 0.41 s at 100 GB/s.
    let d = tmp("master");
    let run = d.join("run");
    large_run_folder(&run);
    let cfg = std::fs::read_to_string(run.join("config.toml")).unwrap();
    let cfg = cfg.replace("population = 4", "population = 5000\nalgorithm = \"es\"");
    std::fs::write(run.join("config.toml"), cfg).unwrap();
    let r = run.display().to_string();
    let row = |text: &str, w: &str| -> f64 {
        let l = text
            .lines()
            .find(|l| l.split_whitespace().next() == Some(w) && l.contains('%'))
            .unwrap_or_else(|| panic!("{text}"));
        // The generation column: the first "N.NN s" after the two idle columns.
        let cells: Vec<&str> = l.split("  ").filter(|c| !c.trim().is_empty()).collect();
        cells[5].trim().trim_end_matches(" s").parse().unwrap()
    };
    let plan = |out: &str, extra: &[&str]| {
        let out = d.join(out).display().to_string();
        let mut args = vec![
            "cluster-plan",
            &r,
            "--workers",
            "4",
            "--concurrent",
            "1",
            "--out",
        ];
        args.push(&out);
        args.extend_from_slice(extra);
        let (ok, text, err) = deepga(&args);
        assert!(ok, "{err}");
        text
    };
    let text = plan("a", &[]);
    assert!(
        text.contains("40.5 GB of noise per generation at 26.1 GB/s = 1.55 s"),
        "{text}"
    );
    let slow = row(&text, "4");
    let text = plan("b", &["--master-bandwidth", "100"]);
    assert!(text.contains("at 100 GB/s = 0.41 s"), "{text}");
    let fast = row(&text, "4");
    // One run in flight: the generation is its 1.2 s of jobs plus the update.
    assert!((slow - (1.2 + 1.55)).abs() < 0.02, "{slow}\n{text}");
    assert!((fast - (1.2 + 0.41)).abs() < 0.02, "{fast}\n{text}");
    let out = d.join("bad").display().to_string();
    let (ok, _, err) = deepga(&["cluster-plan", &r, "--master-bandwidth", "0", "--out", &out]);
    assert!(!ok && err.contains("--master-bandwidth 0"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // Recorded with the update on the workers: 124 update jobs of 0.025 s a generation
    // (the Large net's 4,052,658 parameters in jobs of 32,768). They replay between the
    // train batch and the next generation: 31 waves on 4 threads = 0.775 s, and the
    // master adds only Adam's pass, 7 x 4 bytes x 4,052,658 = 113.5 MB at 26.1 GB/s =
    // 0.004 s; on 720 threads one wave, 0.025 s.
    let mut jobs = std::fs::read_to_string(run.join("jobs.csv")).unwrap();
    for g in 0..2 {
        let t = 1_700_000_000.0 + 10.0 * g as f64 + 1.2;
        for j in 0..124 {
            jobs.push_str(&format!(
                "{g},update,{j},0,0,w{},{t:.6},{:.6}\n",
                j % 4,
                t + 0.025
            ));
        }
    }
    std::fs::write(run.join("jobs.csv"), jobs).unwrap();
    let text = plan("d", &[]);
    assert!(
        text.contains("recorded update jobs") && text.contains("113.5 MB at 26.1 GB/s = 0.004 s"),
        "{text}"
    );
    let on_workers = row(&text, "4");
    assert!(
        (on_workers - (1.2 + 0.775 + 0.004)).abs() < 0.002,
        "{on_workers}\n{text}"
    );
    let out = d.join("e").display().to_string();
    let (ok, text, err) = deepga(&[
        "cluster-plan",
        &r,
        "--workers",
        "720",
        "--concurrent",
        "1",
        "--out",
        &out,
    ]);
    assert!(ok, "{err}");
    let wide = row(&text, "720");
    assert!(
        (wide - (1.2 + 0.025 + 0.004)).abs() < 0.002,
        "{wide}\n{text}"
    );
    // The update column: 0.029 s of the 1.229 s generation.
    assert!(text.contains("0.03 s (2.4 %)"), "{text}");
    // The GA folder has no such term.
    large_run_folder(&d.join("ga"));
    let out = d.join("c").display().to_string();
    let g = d.join("ga").display().to_string();
    let (ok, text, _) = deepga(&["cluster-plan", &g, "--out", &out]);
    assert!(ok && !text.contains("master update"), "{text}");
    let _ = std::fs::remove_dir_all(&d);
}
