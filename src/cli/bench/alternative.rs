//! The alternative a researcher would write, measured in the same run: a plain Python
//! loop (`scripts/alternative/loop.py`) with ale-py 0.12.1 and PyTorch 2.13 CPU on one
//! thread, the same preprocessing and networks as deepga (TF-style SAME padding), a
//! batch-1 forward and argmax per agent step, no mutation and no bookkeeping. It runs
//! with the python of its own venv, `<cache>/alt-venv` (`$DEEPGA_CACHE`, else
//! `~/.cache/deepga`), which `scripts/alternative/setup.sh` installs, and prints one line
//! of JSON that [`run`] reads.
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The alternative loop's figures for one net.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct Alternative {
    /// `large`, `small` or `released`.
    pub net: String,
    /// Frames of agent steps per second over the timed loop, resets included.
    pub frames_per_second: f64,
    /// Mean agent step: 4 emulator frames, max-pool, resize and stack (ms).
    pub env_step_ms: f64,
    /// Mean batch-1 forward pass with its argmax (ms).
    pub forward_ms: f64,
}

/// What to run when the loop is missing.
const INSTALL: &str = "run bash scripts/alternative/setup.sh";

/// The setup scripts' cache folder: `$DEEPGA_CACHE` if set and not empty, else
/// `$HOME/.cache/deepga`.
fn cache_dir() -> Result<PathBuf> {
    if let Some(dir) = std::env::var_os("DEEPGA_CACHE").filter(|d| !d.is_empty()) {
        return Ok(PathBuf::from(dir));
    }
    let home = std::env::var_os("HOME")
        .filter(|h| !h.is_empty())
        .context("neither DEEPGA_CACHE nor HOME is set: set DEEPGA_CACHE to the cache folder of scripts/setup.sh")?;
    Ok(PathBuf::from(home).join(".cache").join("deepga"))
}

/// Runs scripts/alternative/loop.py with the venv's python for `net` ("large", "small" or "released") on `game` for `frames` frames.
pub fn run(net: &str, game: &str, frames: u64) -> Result<Alternative> {
    let python = cache_dir()?.join("alt-venv").join("bin").join("python");
    if !python.is_file() {
        bail!("the alternative loop is not installed: {INSTALL}");
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/alternative/loop.py");
    if !script.is_file() {
        bail!(
            "{} not found: run the bench from a deepga source tree",
            script.display()
        );
    }
    let out = Command::new(&python)
        .arg(&script)
        .args([
            "--net",
            net,
            "--game",
            game,
            "--frames",
            &frames.to_string(),
        ])
        .args(["--seed", "0"])
        .env("OMP_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        // Only the venv's packages: no other torch ahead of it on the path.
        .env_remove("PYTHONPATH")
        .env_remove("PYTHONHOME")
        .stdin(Stdio::null())
        .output()
        .with_context(|| format!("could not start {}: {INSTALL}", python.display()))?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = stderr
            .lines()
            .rev()
            .map(str::trim)
            .find(|l| !l.is_empty())
            .unwrap_or("no message on stderr");
        bail!(
            "the alternative loop ({net}, {game}) failed ({}): {last}",
            out.status
        );
    }
    let alt = parse(&String::from_utf8_lossy(&out.stdout))?;
    if alt.net != net {
        bail!(
            "the alternative loop measured the {} net instead of {net}: is scripts/alternative/loop.py current?",
            alt.net
        );
    }
    Ok(alt)
}

/// The figures of the loop's output: its last line that is a JSON object.
fn parse(stdout: &str) -> Result<Alternative> {
    let Some(line) = stdout
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('{'))
    else {
        let start: String = stdout.chars().take(200).collect();
        bail!("the alternative loop printed no JSON line (stdout: {start:?}): {INSTALL} again");
    };
    let alt: Alternative = serde_json::from_str(line)
        .with_context(|| format!("cannot read the alternative loop's JSON line {line:?}"))?;
    for (name, v) in [
        ("frames_per_second", alt.frames_per_second),
        ("env_step_ms", alt.env_step_ms),
        ("forward_ms", alt.forward_ms),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("the alternative loop reported {name} = {v}, not a positive number");
        }
    }
    Ok(alt)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A line as loop.py prints it (the extra keys are ignored).
    const LINE: &str = r#"{"net": "large", "game": "frostbite", "frames": 8000, "seconds": 5.25, "frames_per_second": 1523.78, "env_step_ms": 0.7025, "forward_ms": 1.919, "torch": "2.13.0+cu130", "ale_py": "0.12.1", "steps": 2000, "episodes": 0, "distinct_actions": 3, "threads": 1}"#;

    #[test]
    fn parses_the_json_line() {
        let a = parse(&format!("{LINE}\n")).unwrap();
        assert_eq!(a.net, "large");
        assert_eq!(a.frames_per_second, 1523.78);
        assert_eq!(a.env_step_ms, 0.7025);
        assert_eq!(a.forward_ms, 1.919);
    }

    #[test]
    fn takes_the_last_json_line_after_other_output() {
        let small = LINE.replace("\"large\"", "\"small\"");
        let a = parse(&format!(
            "A.L.E: Arcade Learning Environment\n{LINE}\n{small}\n\n"
        ))
        .unwrap();
        assert_eq!(a.net, "small");
    }

    #[test]
    fn refuses_output_without_figures() {
        let e = parse("Traceback (most recent call last):\n").unwrap_err();
        assert!(e.to_string().contains("no JSON line"), "{e}");
        let e = parse(r#"{"net": "large", "frames_per_second": 1.0}"#).unwrap_err();
        assert!(format!("{e:#}").contains("env_step_ms"), "{e:#}");
        let bad = LINE.replace("1523.78", "0.0");
        assert!(parse(&bad).is_err());
    }
}
