//! The test suite leaves the source tree as it found it: every test writes under a
//! temporary folder, never into the repository (a committed `r/nogame/` was once the
//! output of a test that wrote into the working folder).
//!
//! How it stays robust when test targets run in parallel or in any order:
//! - `cargo test` runs the integration-test targets one after another in name order, so
//!   this one (`zz_`) runs last; a runner that starts targets side by side (nextest, or
//!   several `cargo test` commands) is covered by first waiting until no other test
//!   binary of the same build folder (`target/<profile>/deps`) is running;
//! - only files made during the suite count: untracked or ignored files (outside
//!   `target/`, `.deps/` and `ale_roms/`, which setup and cargo own) modified after this
//!   binary was built, so a developer's own untracked notes from before the build are
//!   not taken for test output.
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

/// The other running processes whose executable lies in `deps` (this build's test
/// binaries).
fn sibling_test_processes(deps: &Path) -> Vec<(u32, PathBuf)> {
    let me = std::process::id();
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    procs
        .flatten()
        .filter_map(|e| {
            let pid: u32 = e.file_name().to_str()?.parse().ok()?;
            let exe = std::fs::read_link(e.path().join("exe")).ok()?;
            (pid != me && exe.parent() == Some(deps)).then_some((pid, exe))
        })
        .collect()
}

#[test]
fn the_tests_leave_the_tree_clean() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap().to_path_buf();
    let built: SystemTime = std::fs::metadata(&exe).unwrap().modified().unwrap();
    let t0 = Instant::now();
    loop {
        let others = sibling_test_processes(&deps);
        if others.is_empty() {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(3 * 3600),
            "other test binaries still running after 3 h: {others:?}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    let out = std::process::Command::new("git")
        .current_dir(root)
        .args([
            "status",
            "--porcelain",
            "--untracked-files=all",
            "--ignored",
            "-z",
        ])
        .output()
        .expect("git is needed to check the tree");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let owned = ["target/", ".deps/", "ale_roms/"];
    let new: Vec<&str> = text
        .split('\0')
        .filter(|e| e.starts_with("?? ") || e.starts_with("!! "))
        .map(|e| &e[3..])
        .filter(|p| !owned.iter().any(|o| p.starts_with(o)))
        .filter(|p| {
            std::fs::symlink_metadata(root.join(p))
                .and_then(|m| m.modified())
                .is_ok_and(|m| m >= built)
        })
        .collect();
    assert!(
        new.is_empty(),
        "the tests wrote into the source tree (write under std::env::temp_dir() instead): {new:?}"
    );
}
