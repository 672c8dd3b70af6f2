//! Bad input gets a one-line error and a non-zero exit.
use std::process::Command;

fn deepga(args: &[&str], roms: Option<&std::path::Path>) -> (i32, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_deepga"));
    c.args(args);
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
