//! The CLI layer: output folders are never overwritten; commands run end to end.

use deepga::rc::cli::{create_out_dir, run, write_atomic, RcCommand};

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rc_cli_test_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn an_existing_output_folder_is_refused_with_the_fix_named() {
    let d = scratch("exists");
    create_out_dir(&d).unwrap();
    let err = create_out_dir(&d).unwrap_err().to_string();
    assert!(
        err.contains("already exists") && err.contains("--out"),
        "{err}"
    );
    write_atomic(&d.join("a.txt"), b"x").unwrap();
    assert_eq!(std::fs::read(d.join("a.txt")).unwrap(), b"x");
    assert!(!d.join("a.txt.tmp").exists());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn robustness_and_picture_commands_run_on_the_shipped_genome() {
    let d = scratch("run");
    run(RcCommand::Robustness {
        genome: "configs/rc_task/pre_evolved_dn.json".into(),
        worlds: 200,
        step_limit: None,
        out: Some(d.clone()),
    })
    .unwrap();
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
    run(RcCommand::Picture {
        genome: "configs/rc_task/pre_evolved_dn.json".into(),
        kind: deepga::rc::cli::PictureKind::Growth,
        seed: 0,
        width: 3,
        robustness: Some(1),
        at_step: 0,
        cell_px: 4,
        iterations: vec![1, 2, 5, 10, 20, 50],
        out: png.clone(),
    })
    .unwrap();
    let img = image::open(&png).unwrap();
    assert_eq!(img.height(), 80);
    assert_eq!(img.width(), 7 * 80 + 6 * 8);
    // A second picture to the same file is refused.
    let again = run(RcCommand::Picture {
        genome: "configs/rc_task/pre_evolved_dn.json".into(),
        kind: deepga::rc::cli::PictureKind::Landscape,
        seed: 0,
        width: 3,
        robustness: None,
        at_step: 0,
        cell_px: 4,
        iterations: vec![50],
        out: png,
    });
    assert!(again.unwrap_err().to_string().contains("already exists"));
    std::fs::remove_dir_all(&d).unwrap();
}
