//! The CLI layer: output folders are never overwritten; commands run end to end.

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rc_cli_test_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Runs `deepga ARGS` (the real binary) and returns (success, stdout + stderr).
fn deepga(args: &[&str]) -> (bool, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(args)
        .output()
        .expect("run deepga");
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn an_existing_output_folder_is_refused_with_the_fix_named() {
    let d = scratch("exists");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("keep.txt"), b"x").unwrap();
    let out = d.to_str().unwrap();
    let (ok, err) = deepga(&[
        "rc",
        "robustness",
        "configs/rc_task/pre_evolved_dn.json",
        "--worlds",
        "5",
        "--out",
        out,
    ]);
    assert!(!ok);
    assert!(
        err.contains("already exists") && err.contains("--out"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert_eq!(
        std::fs::read(d.join("keep.txt")).unwrap(),
        b"x",
        "nothing written is lost"
    );
    assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn robustness_and_picture_commands_run_on_the_shipped_genome() {
    let d = scratch("run");
    let (ok, text) = deepga(&[
        "rc",
        "robustness",
        "configs/rc_task/pre_evolved_dn.json",
        "--worlds",
        "200",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(ok, "{text}");
    let text = std::fs::read_to_string(d.join("robustness.json")).unwrap();
    let r: deepga::rc::robustness::RobustnessReport = serde_json::from_str(&text).unwrap();
    assert_eq!(r.worlds, 200);
    let csv = std::fs::read_to_string(d.join("worlds.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 200);
    assert!(rows[0].starts_with(&format!(
        "0,{},",
        deepga::rc::robustness::robustness_world_seed(0)
    )));
    let done = rows
        .iter()
        .filter(|l| l.split(',').nth(2) == Some("true"))
        .count();
    assert_eq!(done as u64, r.completed);
    assert!(
        r.completion > 0.9,
        "the shipped DN crosses width-3 rivers: {}",
        r.completion
    );
    let png = d.join("growth.png");
    let png_arg = png.to_str().unwrap();
    let (ok, text) = deepga(&[
        "rc",
        "picture",
        "configs/rc_task/pre_evolved_dn.json",
        "--kind",
        "growth",
        "--robustness",
        "1",
        "--cell-px",
        "4",
        "--iterations",
        "1,2,5,10,20,50",
        "--out",
        png_arg,
    ]);
    assert!(ok, "{text}");
    let img = image::open(&png).unwrap();
    assert_eq!(img.height(), 80);
    assert_eq!(img.width(), 7 * 80 + 6 * 8);
    // A second picture to the same file is refused.
    let (ok, again) = deepga(&[
        "rc",
        "picture",
        "configs/rc_task/pre_evolved_dn.json",
        "--kind",
        "landscape",
        "--cell-px",
        "4",
        "--iterations",
        "50",
        "--out",
        png_arg,
    ]);
    assert!(!ok && again.contains("already exists"), "{again}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn chapter_4_evolve_resume_robustness_picture_experiment_and_compare_run_end_to_end() {
    let d = scratch("neat");
    std::fs::create_dir_all(d.join("dn")).unwrap();
    let path = |s: &str| d.join(s).to_str().unwrap().to_string();
    // The config and its DN in a folder of their own, removed once the runs started.
    std::fs::copy(
        "configs/rc_task/pre_evolved_dn.json",
        d.join("dn/pre_evolved_dn.json"),
    )
    .unwrap();
    let shipped = std::fs::read_to_string("configs/rc_task/neat/exp1_hyperneat.toml").unwrap();
    assert!(shipped.contains("dn = \"../pre_evolved_dn.json\""));
    std::fs::write(
        d.join("hyperneat.toml"),
        shipped.replace("../pre_evolved_dn.json", "dn/pre_evolved_dn.json"),
    )
    .unwrap();
    let cfg = &path("hyperneat.toml");
    // Three generations in one go ...
    let (ok, out) = deepga(&[
        "rc",
        "evolve",
        cfg,
        "--max-generations",
        "3",
        "--robustness-worlds",
        "20",
        "--seed",
        "5",
        "--out",
        &path("whole"),
    ]);
    assert!(ok, "{out}");
    assert!(out.contains("width 3: robustness"), "{out}");
    // ... equal one, then two more after a resume.
    let (ok, out) = deepga(&[
        "rc",
        "evolve",
        cfg,
        "--max-generations",
        "1",
        "--robustness-worlds",
        "20",
        "--seed",
        "5",
        "--out",
        &path("part"),
    ]);
    assert!(ok, "{out}");
    let c = std::fs::read_to_string(d.join("part/config.toml")).unwrap();
    std::fs::write(
        d.join("part/config.toml"),
        c.replace("max_generations = 1", "max_generations = 3"),
    )
    .unwrap();
    // The run folder carries its DN: moved, and with the DN file gone, it resumes.
    std::fs::remove_dir_all(d.join("dn")).unwrap();
    std::fs::rename(d.join("part"), d.join("moved")).unwrap();
    let (ok, out) = deepga(&["rc", "resume", &path("moved"), "--robustness-worlds", "20"]);
    assert!(ok, "{out}");
    let h = |p: &str| std::fs::read_to_string(d.join(p).join("history.csv")).unwrap();
    assert_eq!(h("whole"), h("moved"));
    assert_eq!(h("whole").lines().count(), 4);
    // The champion file plays the Robustness Test at every width and draws a picture.
    let best = path("whole/best_genome.json");
    let (ok, out) = deepga(&["rc", "robustness", &best, "--worlds", "20"]);
    assert!(
        ok && out.contains("width 0:") && out.contains("width 3:"),
        "{out}"
    );
    let (ok, out) = deepga(&["rc", "picture", &best, "--out", &path("p.png")]);
    assert!(ok, "{out}");
    let img = image::open(d.join("p.png")).unwrap();
    assert!(img.width() > 2 * img.height(), "three panels side by side");
    // Two experiments (from the config, whose DN file is back) and their comparison.
    std::fs::create_dir_all(d.join("dn")).unwrap();
    std::fs::copy(
        "configs/rc_task/pre_evolved_dn.json",
        d.join("dn/pre_evolved_dn.json"),
    )
    .unwrap();
    for (name, seed) in [("ea", "1"), ("eb", "11")] {
        let (ok, out) = deepga(&[
            "rc",
            "experiment",
            cfg,
            "--seeds",
            "2",
            "--seed",
            seed,
            "--max-generations",
            "1",
            "--robustness-worlds",
            "10",
            "--out",
            &path(name),
        ]);
        assert!(ok, "{out}");
        assert_eq!(
            std::fs::read_to_string(d.join(name).join("runs.csv"))
                .unwrap()
                .lines()
                .count(),
            3
        );
    }
    let (ok, out) = deepga(&["rc", "compare", &path("ea"), &path("eb")]);
    assert!(
        ok && out.contains("Welch") && out.contains("species created"),
        "{out}"
    );
    // Relative folders are named as given.
    let rel = std::process::Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(["rc", "compare", "ea", "eb"])
        .current_dir(&d)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&rel.stdout);
    assert!(
        rel.status.success() && text.contains("| ea |") && !text.contains("/ea"),
        "{text}"
    );
    // A world size out of range is one line naming the key and the range.
    let (ok, err) = deepga(&["rc", "evolve", cfg, "--size", "21", "--out", &path("bad")]);
    assert!(!ok);
    assert!(
        err.contains("world.size = 21") && err.contains("4..=20"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn an_interrupted_chapter_4_experiment_resumes_to_the_same_tables() {
    let cfg = "configs/rc_task/neat/exp1_neat04_random_step.toml";
    let d = scratch("neat_exp_resume");
    std::fs::create_dir_all(&d).unwrap();
    let path = |s: &str| d.join(s).to_str().unwrap().to_string();
    let common = [
        "--max-generations",
        "3",
        "--robustness-worlds",
        "20",
        "--out",
    ];
    for name in ["whole", "cut"] {
        let mut args = vec!["rc", "experiment", cfg, "--seeds", "3", "--seed", "1"];
        args.extend(common);
        let p = path(name);
        args.push(&p);
        let (ok, out) = deepga(&args);
        assert!(ok, "{out}");
    }
    // Interrupt "cut": seed 3 never started, seed 2 stopped after its first generation
    // (the checkpoint a one-generation run of seed 2 leaves), the tables not yet written.
    let cut = d.join("cut");
    for f in ["runs.csv", "robustness.csv", "table.md"] {
        std::fs::remove_file(cut.join(f)).unwrap();
    }
    std::fs::remove_dir_all(cut.join("seed_3")).unwrap();
    for f in ["result.json", "robustness.json", "best_genome.json"] {
        std::fs::remove_file(cut.join("seed_2").join(f)).unwrap();
    }
    let mut args = vec!["rc", "evolve", cfg, "--seed", "2"];
    args.extend([
        "--max-generations",
        "1",
        "--robustness-worlds",
        "20",
        "--out",
    ]);
    let p = path("one");
    args.push(&p);
    let (ok, out) = deepga(&args);
    assert!(ok, "{out}");
    std::fs::copy(
        d.join("one/checkpoint.json"),
        cut.join("seed_2/checkpoint.json"),
    )
    .unwrap();
    // `rc experiment` refuses the folder; `rc resume` finishes it.
    let mut args = vec!["rc", "experiment", cfg, "--seeds", "3"];
    args.extend(common);
    let c = path("cut");
    args.push(&c);
    let (ok, _) = deepga(&args);
    assert!(!ok);
    // (It uses the experiment's 20 Robustness-Test worlds, not the flag's default.)
    let (ok, out) = deepga(&["rc", "resume", &c]);
    assert!(ok && out.contains("seed 3:"), "{out}");
    let read = |p: &str| std::fs::read_to_string(d.join(p)).unwrap();
    for f in [
        "runs.csv",
        "robustness.csv",
        "table.md",
        "seed_2/history.csv",
        "seed_3/history.csv",
    ] {
        assert_eq!(
            read(&format!("whole/{f}")),
            read(&format!("cut/{f}")),
            "{f}"
        );
    }
    // Resuming a finished experiment changes nothing.
    let (ok, out) = deepga(&["rc", "resume", &c, "--robustness-worlds", "20"]);
    assert!(ok, "{out}");
    assert_eq!(read("whole/runs.csv"), read("cut/runs.csv"));
    let _ = std::fs::remove_dir_all(&d);
}
