//! The binary finds libtorch relative to itself (`$ORIGIN/../../.deps/libtorch/lib`), so
//! a clone moved to another folder runs without rebuilding and without environment
//! variables; and `deepga --version` names the build.
use std::path::Path;
use std::process::Command;

#[test]
fn a_moved_clone_finds_libtorch_beside_it() {
    let bin = Path::new(env!("CARGO_BIN_EXE_deepga"));
    let libtorch = Path::new(env!("CARGO_MANIFEST_DIR")).join(".deps/libtorch");
    let real = std::fs::canonicalize(&libtorch).expect("scripts/setup.sh makes .deps/libtorch");
    // A clone moved elsewhere keeps its layout: target/release/deepga and .deps/libtorch
    // (a link into the download cache, as setup.sh makes it).
    let moved = std::env::temp_dir().join(format!("deepga-moved-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&moved);
    std::fs::create_dir_all(moved.join("target/release")).unwrap();
    std::fs::create_dir_all(moved.join(".deps")).unwrap();
    std::os::unix::fs::symlink(&real, moved.join(".deps/libtorch")).unwrap();
    let copy = moved.join("target/release/deepga");
    std::fs::copy(bin, &copy).unwrap();
    let out = Command::new(&copy)
        .arg("--version")
        .env_remove("LD_LIBRARY_PATH")
        .env("LD_DEBUG", "libs")
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stderr}");
    // The loader tried, and found, libtorch under the moved clone first.
    let beside = format!(
        "trying file={}/target/release/../../.deps/libtorch/lib/libtorch_cpu.so",
        moved.display()
    );
    assert!(
        stderr.contains(&beside),
        "{beside} not in the loader's trace"
    );
    let first = stderr
        .lines()
        .find(|l| l.contains("trying file=") && l.contains("libtorch_cpu.so"))
        .unwrap();
    assert!(first.contains(&beside[7..]), "{first}");
    assert!(stdout.contains("(build "), "{stdout}");
    assert!(stdout.contains("commit "), "{stdout}");
    std::fs::remove_dir_all(&moved).unwrap();
}
