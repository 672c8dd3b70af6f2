//! `nn/` is safe code outside its kernels module: every `unsafe` of the networks (the
//! SIMD kernels and the libtorch tensor views) lives under `src/nn/kernels/`, behind safe
//! functions (docs/architecture.md). The compiler enforces it too (`nn/mod.rs` denies
//! `unsafe_code` for every module but `kernels`); this test keeps the rule visible in
//! the sources, so that a new file or an `allow` cannot quietly undo it.
use std::path::{Path, PathBuf};

/// The `.rs` files under `dir`, recursively.
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The lines (1-based) of `text` with the keyword `unsafe` in code (comments dropped;
/// `unsafe_code`, the lint's name, is another word).
fn unsafe_lines(text: &str) -> Vec<usize> {
    let mut found = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or("");
        let bytes = code.as_bytes();
        let word = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
        let hit = code.match_indices("unsafe").any(|(at, _)| {
            let before = at.checked_sub(1).map(|j| bytes[j]);
            let after = bytes.get(at + "unsafe".len()).copied();
            !before.is_some_and(word) && !after.is_some_and(word)
        });
        if hit {
            found.push(i + 1);
        }
    }
    found
}

#[test]
fn unsafe_code_of_nn_lives_in_the_kernels_module() {
    let nn = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/nn");
    let kernels = nn.join("kernels");
    let mut files = Vec::new();
    sources(&nn, &mut files);
    files.sort();
    let mut outside = Vec::new();
    let mut inside = 0;
    for f in &files {
        let lines = unsafe_lines(&std::fs::read_to_string(f).unwrap());
        if f.starts_with(&kernels) {
            inside += lines.len();
        } else {
            for l in lines {
                outside.push(format!("{}:{l}", f.strip_prefix(&nn).unwrap().display()));
            }
        }
    }
    // The walk saw the layer modules and the kernels (a moved tree would pass vacuously).
    for name in [
        "mod.rs",
        "dense.rs",
        "direct.rs",
        "recurrence.rs",
        "winograd.rs",
    ] {
        assert!(files.contains(&nn.join(name)), "src/nn/{name} not found");
    }
    assert!(
        inside > 0,
        "no unsafe found under src/nn/kernels/: was the module moved?"
    );
    assert!(
        outside.is_empty(),
        "`unsafe` outside src/nn/kernels/ (move it behind a safe function there): {}",
        outside.join(", ")
    );
    let root = std::fs::read_to_string(nn.join("mod.rs")).unwrap();
    assert!(
        root.contains("#![deny(unsafe_code)]")
            && root.contains("#[allow(unsafe_code)]\nmod kernels;"),
        "src/nn/mod.rs must deny unsafe_code and allow it for `mod kernels` only"
    );
    assert_eq!(
        root.matches("allow(unsafe_code)").count(),
        1,
        "one allow, on `mod kernels`"
    );
}

#[test]
fn the_scan_sees_unsafe_code_and_ignores_comments_and_the_lint_name() {
    let text = "fn a() {}\nlet x = unsafe { f() };\n// unsafe in a comment\n#![deny(unsafe_code)]\nunsafe fn g() {}\n";
    assert_eq!(unsafe_lines(text), vec![2, 5]);
}
