//! Bad input gets a one-line error and a non-zero exit.
use std::process::Command;

fn deepga(args: &[&str], roms: Option<&std::path::Path>) -> (i32, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_deepga"));
    // In a temporary folder: a default output (`results/`) never lands in the tree.
    c.current_dir(std::env::temp_dir()).args(args);
    if let Some(r) = roms {
        c.env("DEEPGA_ROMS", r);
    }
    let out = c.output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn one_line_error(code: i32, err: &str, needle: &str) {
    assert_ne!(code, 0);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    assert!(err.contains(needle), "{needle:?} in {err}");
}

fn roms() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("ale_roms")
}

#[test]
fn unknown_game() {
    let (code, err) = deepga(&["play", "not_a_game"], None);
    one_line_error(code, &err, "unknown game");
    let (code, err) = deepga(&["play", "ALE/Pong-v9"], None);
    one_line_error(code, &err, "unknown game");
}

#[test]
fn missing_rom() {
    let dir = tempdir("missing");
    std::fs::copy(roms().join("md5.json"), dir.join("md5.json")).unwrap();
    let (code, err) = deepga(&["play", "pong"], Some(&dir));
    one_line_error(code, &err, "not found");
    assert!(err.contains("setup.sh"), "names the fix: {err}");
}

#[test]
fn md5_mismatch() {
    let dir = tempdir("md5");
    std::fs::copy(roms().join("md5.json"), dir.join("md5.json")).unwrap();
    let mut bytes = std::fs::read(roms().join("pong.bin")).unwrap();
    bytes[100] ^= 0xff;
    std::fs::write(dir.join("pong.bin"), bytes).unwrap();
    let (code, err) = deepga(&["play", "pong"], Some(&dir));
    one_line_error(code, &err, "MD5");
}

#[test]
fn unsupported_rom_without_md5_table() {
    let dir = tempdir("unsupported");
    std::fs::write(dir.join("pong.bin"), vec![0u8; 4096]).unwrap();
    let (code, err) = deepga(&["play", "pong"], Some(&dir));
    one_line_error(code, &err, "not supported");
}

#[test]
fn unreadable_rom_folder() {
    let (code, err) = deepga(
        &["play", "pong"],
        Some(std::path::Path::new("/nonexistent/roms")),
    );
    one_line_error(code, &err, "ROM folder");
    let (code, err) = deepga(&["games"], Some(std::path::Path::new("/nonexistent/roms")));
    one_line_error(code, &err, "ROM folder");
}

#[test]
fn malformed_config_and_bad_override() {
    let dir = tempdir("cfg");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "seed = 1\n[ga]\npopulation = \"many\"\n").unwrap();
    let (code, err) = deepga(
        &[
            "train",
            bad.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ],
        None,
    );
    one_line_error(code, &err, "bad.toml");
    let (code, err) = deepga(
        &[
            "train",
            "--set",
            "ga.truncation=0",
            "--out",
            dir.to_str().unwrap(),
        ],
        None,
    );
    one_line_error(code, &err, "ga.truncation");
}

#[test]
fn unwritable_results_folder() {
    let (code, err) = deepga(
        &["train", "--out", "/proc/deepga-cannot-write", "--quiet"],
        None,
    );
    one_line_error(code, &err, "cannot write");
}

#[test]
fn games_lists_the_chapter7_games() {
    let out = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .arg("games")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for g in deepga::atari::games::CHAPTER7_GAMES {
        assert!(text.lines().any(|l| l == format!("* {g}")), "{g} marked");
    }
    assert!(text.contains("12 of the 12"));
}

fn tempdir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("deepga-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A shipped elite copied into a fresh folder (so nothing beside the original is written).
fn elite_copy(tag: &str) -> std::path::PathBuf {
    let dir = tempdir(tag);
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models/frostbite-small-standard.json");
    let dst = dir.join("elite.json");
    std::fs::copy(src, &dst).unwrap();
    dst
}

#[test]
fn eval_of_zero_episodes_is_refused_before_any_work() {
    let elite = elite_copy("eval0");
    let out = elite.with_file_name("report.json");
    let (code, err) = deepga(
        &[
            "eval",
            elite.to_str().unwrap(),
            "--episodes",
            "0",
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    one_line_error(code, &err, "--episodes 0");
    assert!(!out.exists(), "nothing is written");
}

#[test]
fn a_missing_config_prints_its_cause_once() {
    let (code, err) = deepga(&["train", "/nonexistent/x.toml"], None);
    one_line_error(code, &err, "/nonexistent/x.toml");
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
}

#[test]
fn a_malformed_eval_json_is_reported_not_swallowed() {
    let dir = tempdir("compare");
    let bad = dir.join("bad.eval.json");
    std::fs::write(&bad, r#"{"scores": "many"}"#).unwrap();
    let elite = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models/frostbite-small-standard.eval-thesis.json");
    let (code, err) = deepga(
        &["compare", bad.to_str().unwrap(), elite.to_str().unwrap()],
        None,
    );
    one_line_error(code, &err, "bad.eval.json");
    assert!(
        !err.contains("elite file"),
        "the eval error, not an elite error: {err}"
    );
}

#[test]
fn errors_about_an_elite_name_its_path() {
    let elite = elite_copy("robust");
    let (code, err) = deepga(
        &["robustness", elite.to_str().unwrap(), "--worlds", "3"],
        None,
    );
    one_line_error(code, &err, elite.to_str().unwrap());
    assert!(!err.contains("<elite>"), "{err}");
}

#[test]
fn export_without_out_writes_beside_the_elite() {
    let elite = elite_copy("export");
    let before = std::fs::read(&elite).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(["export", elite.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(elite.with_file_name("elite.export.safetensors").is_file());
    assert!(elite.with_file_name("elite.export.json").is_file());
    assert_eq!(
        std::fs::read(&elite).unwrap(),
        before,
        "the elite is untouched"
    );
    // A second export refuses to overwrite.
    let (code, err) = deepga(&["export", elite.to_str().unwrap()], None);
    one_line_error(code, &err, "already exists");
}

#[test]
fn a_checkpoint_with_an_empty_seed_chain_is_an_error_not_a_panic() {
    use deepga::config::{Config, DEFAULT_CONFIG};
    let dir = tempdir("emptychain");
    let cfg = Config::from_str_with(DEFAULT_CONFIG, "test", &[]).unwrap();
    std::fs::write(dir.join("config.toml"), cfg.to_toml()).unwrap();
    let mut state = deepga::ga::GaState::new(cfg);
    state.generation = 1;
    state.parents = vec![deepga::genome::Genome { seeds: vec![] }];
    std::fs::write(
        dir.join("checkpoint.json"),
        serde_json::to_string(&state).unwrap(),
    )
    .unwrap();
    let (code, err) = deepga(&["resume", dir.to_str().unwrap()], None);
    one_line_error(code, &err, "empty seed chain");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn compare_checks_what_it_compares_and_pairs_shared_episodes() {
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let std_eval = models.join("frostbite-small-standard.eval-thesis.json");
    let rec_eval = models.join("frostbite-small-thesis.eval-thesis.json");
    let (s, r) = (std_eval.to_str().unwrap(), rec_eval.to_str().unwrap());
    // The shipped evals share game, protocol, cap and seeds: paired tests beside the
    // thesis' unpaired ones, and the distinct scores of each side.
    let out = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(["compare", s, r])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("unpaired, as the thesis: Welch t-test p ="),
        "{text}"
    );
    assert!(
        text.contains("paired (the same episode seeds): paired t-test p ="),
        "{text}"
    );
    assert!(text.contains("Wilcoxon signed-rank p ="), "{text}");
    assert!(text.contains("distinct scores"), "{text}");
    // --episodes and --protocol mean nothing for two eval files.
    let (code, err) = deepga(&["compare", s, r, "--episodes", "10"], None);
    one_line_error(code, &err, "--episodes and --protocol apply to elites");
    // Another frame cap and other seeds: refused, naming both differences...
    let dir = tempdir("compare-mismatch");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&rec_eval).unwrap()).unwrap();
    v["frame_cap"] = serde_json::json!(18000);
    v["episode_seeds"][0] = serde_json::json!(12345);
    let other = dir.join("other.eval.json");
    std::fs::write(&other, serde_json::to_string(&v).unwrap()).unwrap();
    let o = other.to_str().unwrap();
    let (code, err) = deepga(&["compare", s, o], None);
    one_line_error(code, &err, "frame cap 108000 vs 18000");
    assert!(err.contains("episode seeds differ"), "{err}");
    // ...unless asked, and then without the paired tests.
    let out = Command::new(env!("CARGO_BIN_EXE_deepga"))
        .args(["compare", s, o, "--allow-mismatch"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    assert!(
        text.contains("compared anyway (--allow-mismatch): frame cap"),
        "{text}"
    );
    assert!(!text.contains("paired (the same episode seeds)"), "{text}");
}
