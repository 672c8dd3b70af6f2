//! Finding and reading the trainer's run folders.
//!
//! A run folder is any directory below the results root that holds both `config.toml`
//! and `log.csv` (folders inside a run folder are not searched). From it we read:
//!
//! - `config.toml`: `seed`, `[env] game`, `[net] arch` (`large` / `small`),
//!   `[net] recurrent` (`false`, `true` or a variant name) and `[ga] algorithm`; other
//!   keys are ignored. They give the run's variant ([`RunRecord::variant`]). The game is normalised to its snake_case
//!   ROM id (`ALE/CrazyClimber-v5` and `CrazyClimberNoFrameskip-v4` -> `crazy_climber`).
//! - `log.csv`: columns are found by header name; the learning curve is
//!   `(frames, elite_validation_mean)` per generation. Rows whose elite score is not
//!   finite (a failed validation) are left out of the curve on purpose; `frames` must
//!   not decrease.
//! - `eval.json` (optional): the final elite's 30-episode scores. Its `game` and `arch`
//!   must agree with `config.toml` and its `mean` with its `scores`.
//!
//! Every malformed file gives a one-line [`ReportError::Parse`] naming the file.

use std::fs;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::ReportError;

use crate::ga::log::{COL_ELITE, COL_FRAMES, CONFIG_FILE, EVAL_FILE, LOG_CSV as LOG_FILE};

/// The final elite's evaluation episodes (from `eval.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct EvalScores {
    /// One score per episode (30 in the thesis protocol).
    pub scores: Vec<f64>,
    /// Mean of `scores`.
    pub mean: f64,
    /// `thesis` or `v5`.
    pub protocol: String,
}

/// One training run, as read from its folder.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRecord {
    /// The run folder.
    pub dir: PathBuf,
    /// Snake_case ROM id, e.g. `crazy_climber`.
    pub game: String,
    /// Network size: `large` or `small`.
    pub arch: String,
    /// The run's variant: `standard` (no recurrent layer), `recurrent` (the thesis
    /// text's layer), `released`, `iotas`, `iotas-linear`, `evolvable`, and
    /// `random_search` (standard net) or `random_search-<variant>` for random search.
    pub variant: String,
    /// The run's seed.
    pub seed: u64,
    /// `(cumulative frames, elite score)` per generation, frames non-decreasing.
    pub curve: Vec<(u64, f64)>,
    /// The final elite's evaluation, when `eval.json` exists.
    pub eval: Option<EvalScores>,
}

impl RunRecord {
    /// The run's variant (see the field).
    pub fn variant(&self) -> &str {
        &self.variant
    }

    /// Whether the run is the standard network trained by the GA.
    pub fn is_standard(&self) -> bool {
        self.variant == STANDARD
    }
}

/// The variant of the standard network trained by the GA, which every other variant is
/// compared with.
pub const STANDARD: &str = "standard";

/// The order variants are shown in: the GA's networks in the docs' order, then random
/// search, then anything else alphabetically.
pub fn variant_order(v: &str) -> (usize, String) {
    const ORDER: [&str; 7] = [
        STANDARD,
        "thesis",
        "released",
        "iotas",
        "iotas-linear",
        "evolvable",
        "random_search",
    ];
    let i = ORDER
        .iter()
        .position(|o| *o == v)
        .unwrap_or(if v.starts_with("random_search") {
            ORDER.len()
        } else {
            ORDER.len() + 1
        });
    (i, v.to_string())
}

#[derive(Deserialize)]
struct RawConfig {
    seed: u64,
    env: RawEnv,
    net: RawNet,
    #[serde(default)]
    ga: Option<RawGa>,
}

#[derive(Deserialize)]
struct RawGa {
    #[serde(default)]
    algorithm: Option<String>,
}

#[derive(Deserialize)]
struct RawEnv {
    #[serde(default)]
    kind: Option<String>,
    #[serde(default)]
    game: Option<String>,
    #[serde(default)]
    colour: Option<String>,
}

impl RawEnv {
    /// The task's name as the trainer writes it (`EnvConfig::name`): a ROM id for Atari,
    /// `rc_task-grey` / `rc_task-rgb` for the pixel RC Task.
    fn task(&self) -> Option<String> {
        if self.kind.as_deref() == Some("rc_pixel") {
            let c = match self.colour.as_deref() {
                Some("rgb") => "rgb",
                _ => "grey",
            };
            return Some(format!("rc_task-{c}"));
        }
        normalize_game(self.game.as_deref()?)
    }
}

#[derive(Deserialize)]
struct RawNet {
    arch: String,
    #[serde(default)]
    recurrent: RawRecurrent,
}

/// `[net] recurrent` as written: `false`, `true` or a variant name.
#[derive(Deserialize)]
#[serde(untagged)]
enum RawRecurrent {
    Bool(bool),
    Name(String),
}

impl Default for RawRecurrent {
    fn default() -> Self {
        RawRecurrent::Bool(false)
    }
}

impl RawRecurrent {
    /// The variant name of the network (`None` for no recurrent layer, `thesis` for
    /// `true`), as `nn::Recurrent::name` spells it.
    fn name(&self) -> Option<&str> {
        match self {
            RawRecurrent::Bool(false) => None,
            RawRecurrent::Bool(true) => Some("thesis"),
            RawRecurrent::Name(n) if n == "none" || n == "false" => None,
            RawRecurrent::Name(n) if n == "true" => Some("thesis"),
            RawRecurrent::Name(n) => Some(n.as_str()),
        }
    }

    /// The network's tag after the arch, as `NetConfig::tag` writes it into `eval.json`.
    fn tag(&self, arch: &str) -> String {
        match self.name() {
            None => arch.to_string(),
            Some(v) => format!("{arch}-rec-{v}"),
        }
    }

    /// Whether `tag` is this network's, as written now or before every recurrent tag
    /// named its variant (`large-rec` for the `thesis` layer).
    fn matches_tag(&self, arch: &str, tag: &str) -> bool {
        tag == self.tag(arch) || (self.name() == Some("thesis") && tag == format!("{arch}-rec"))
    }

    /// The table's variant label of the network: `standard` or the variant's name
    /// (`thesis`, `released`, ...), the same name the config takes.
    fn label(&self) -> String {
        match self.name() {
            None => STANDARD.to_string(),
            Some(v) => v.to_string(),
        }
    }
}

#[derive(Deserialize)]
struct RawEval {
    game: String,
    arch: String,
    protocol: String,
    scores: Vec<f64>,
    mean: f64,
}

fn parse_err(path: &Path, msg: impl Into<String>) -> ReportError {
    ReportError::Parse {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

fn read_text(path: &Path) -> Result<String, ReportError> {
    fs::read_to_string(path).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Normalises a game name to its snake_case ROM id: `frostbite`, `ALE/Frostbite-v5` and
/// `FrostbiteNoFrameskip-v4` all give `frostbite`. `None` for any other form.
pub fn normalize_game(name: &str) -> Option<String> {
    crate::atari::games::parse_game(name).ok().map(|g| g.rom)
}

/// The display name of a ROM id: `crazy_climber` -> `Crazy Climber`.
pub fn display_game(rom: &str) -> String {
    if let Some(colour) = rom.strip_prefix("rc_task-") {
        return format!("RC Task ({colour})");
    }
    rom.split('_')
        .filter(|w| !w.is_empty())
        .map(|w| {
            let mut cs = w.chars();
            match cs.next() {
                Some(c) => c.to_ascii_uppercase().to_string() + cs.as_str(),
                None => String::new(),
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// Whether `dir` is a run folder (holds `config.toml` and `log.csv`).
pub fn is_run_dir(dir: &Path) -> bool {
    dir.join(CONFIG_FILE).is_file() && dir.join(LOG_FILE).is_file()
}

/// All run folders at or below `root`, sorted by path. Symbolic links to folders are
/// not followed, and folders inside a run folder are not searched.
pub fn discover_runs(root: &Path) -> Result<Vec<PathBuf>, ReportError> {
    if !root.is_dir() {
        return Err(ReportError::NotADirectory(root.to_path_buf()));
    }
    let mut found = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        if is_run_dir(&dir) {
            found.push(dir);
            continue;
        }
        let io = |source| ReportError::Io {
            path: dir.clone(),
            source,
        };
        for entry in fs::read_dir(&dir).map_err(io)? {
            let entry = entry.map_err(io)?;
            if entry.file_type().map_err(io)?.is_dir() {
                stack.push(entry.path());
            }
        }
    }
    found.sort();
    Ok(found)
}

/// Reads one run folder.
pub fn load_run(dir: &Path) -> Result<RunRecord, ReportError> {
    let config_path = dir.join(CONFIG_FILE);
    let raw: RawConfig = toml::from_str(&read_text(&config_path)?)
        .map_err(|e| parse_err(&config_path, one_line(e.message())))?;
    let game = raw.env.task().ok_or_else(|| {
        parse_err(
            &config_path,
            format!(
                "env.game = {:?} is not a game name (expected e.g. `frostbite`, \
                 `ALE/Frostbite-v5` or `FrostbiteNoFrameskip-v4`)",
                raw.env.game.as_deref().unwrap_or("")
            ),
        )
    })?;
    if raw.net.arch != "large" && raw.net.arch != "small" {
        return Err(parse_err(
            &config_path,
            format!(
                "net.arch = {:?}: expected \"large\" or \"small\"",
                raw.net.arch
            ),
        ));
    }
    let curve = read_curve(&dir.join(LOG_FILE))?;
    let eval_path = dir.join(EVAL_FILE);
    let eval = if eval_path.is_file() {
        let e = read_eval(&eval_path)?;
        let eval_game = normalize_game(&e.game).or_else(|| Some(e.game.clone()));
        if eval_game.as_deref() != Some(game.as_str()) {
            return Err(parse_err(
                &eval_path,
                format!("game {:?} differs from config.toml's {:?}", e.game, game),
            ));
        }
        let expected = raw.net.recurrent.tag(&raw.net.arch);
        if !raw.net.recurrent.matches_tag(&raw.net.arch, &e.arch) {
            return Err(parse_err(
                &eval_path,
                format!(
                    "arch {:?} differs from config.toml's (expected {expected:?})",
                    e.arch
                ),
            ));
        }
        Some(EvalScores {
            scores: e.scores,
            mean: e.mean,
            protocol: e.protocol,
        })
    } else {
        None
    };
    let net = raw.net.recurrent.label();
    let algorithm = raw.ga.and_then(|g| g.algorithm);
    let variant = match algorithm.as_deref() {
        None | Some("ga") => net,
        Some("random_search") if net == STANDARD => "random_search".to_string(),
        Some("random_search") => format!("random_search-{net}"),
        Some(other) => {
            return Err(parse_err(
                &config_path,
                format!("ga.algorithm = {other:?}: expected \"ga\" or \"random_search\""),
            ))
        }
    };
    Ok(RunRecord {
        dir: dir.to_path_buf(),
        game,
        arch: raw.net.arch,
        variant,
        seed: raw.seed,
        curve,
        eval,
    })
}

/// Discovers and reads every run folder below `root`, sorted by path.
pub fn load_runs(root: &Path) -> Result<Vec<RunRecord>, ReportError> {
    discover_runs(root)?.iter().map(|d| load_run(d)).collect()
}

/// Reads one evaluation file on its own (`eval.json`, `*.eval-thesis.json`,
/// `*.eval-v5.json`), with the same checks as [`load_run`] except the comparison with a
/// `config.toml`.
pub fn load_eval(path: &Path) -> Result<EvalScores, ReportError> {
    let e = read_eval(path)?;
    Ok(EvalScores {
        scores: e.scores,
        mean: e.mean,
        protocol: e.protocol,
    })
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Reads an evaluation file (`eval.json`, `*.eval-thesis.json`, `*.eval-v5.json`) and
/// checks it: non-empty finite scores, protocol `thesis` or `v5`, `mean` equal to the
/// scores' mean (to 1e-6 relative).
fn read_eval(path: &Path) -> Result<RawEval, ReportError> {
    let e: RawEval = serde_json::from_str(&read_text(path)?)
        .map_err(|err| parse_err(path, one_line(&err.to_string())))?;
    if e.scores.is_empty() {
        return Err(parse_err(path, "`scores` is empty"));
    }
    if e.protocol != "thesis" && e.protocol != "v5" {
        return Err(parse_err(
            path,
            format!("protocol {:?}: expected \"thesis\" or \"v5\"", e.protocol),
        ));
    }
    let m = e.scores.iter().sum::<f64>() / e.scores.len() as f64;
    if !m.is_finite() || (m - e.mean).abs() > 1e-6 * m.abs().max(1.0) {
        return Err(parse_err(
            path,
            format!(
                "`mean` = {} but the {} scores average {m}",
                e.mean,
                e.scores.len()
            ),
        ));
    }
    Ok(e)
}

/// Reads the learning curve from `log.csv`.
fn read_curve(path: &Path) -> Result<Vec<(u64, f64)>, ReportError> {
    let text = read_text(path)?;
    let mut lines = text.lines().enumerate();
    let header = match lines.next() {
        Some((_, h)) if !h.trim().is_empty() => h,
        _ => return Err(parse_err(path, "empty file: expected a header line")),
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let col = |name: &str| {
        names.iter().position(|n| *n == name).ok_or_else(|| {
            parse_err(
                path,
                format!("header has no `{name}` column (header: {header:?})"),
            )
        })
    };
    let (fc, ec) = (col(COL_FRAMES)?, col(COL_ELITE)?);
    let mut curve: Vec<(u64, f64)> = Vec::new();
    let mut last_frames = 0u64;
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let lineno = i + 1;
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(parse_err(
                path,
                format!(
                    "line {lineno}: {} fields, header has {}",
                    fields.len(),
                    names.len()
                ),
            ));
        }
        let frames: u64 = fields[fc].parse().map_err(|_| {
            parse_err(
                path,
                format!("line {lineno}: frames {:?} is not an integer", fields[fc]),
            )
        })?;
        let score: f64 = fields[ec].parse().map_err(|_| {
            parse_err(
                path,
                format!(
                    "line {lineno}: elite_validation_mean {:?} is not a number",
                    fields[ec]
                ),
            )
        })?;
        if frames < last_frames {
            return Err(parse_err(
                path,
                format!(
                    "line {lineno}: frames {frames} is less than the previous row's {last_frames}"
                ),
            ));
        }
        last_frames = frames;
        if score.is_finite() {
            curve.push((frames, score));
        }
    }
    Ok(curve)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn game_names() {
        assert_eq!(normalize_game("frostbite").as_deref(), Some("frostbite"));
        assert_eq!(
            normalize_game("ALE/CrazyClimber-v5").as_deref(),
            Some("crazy_climber")
        );
        assert_eq!(
            normalize_game("PrivateEyeNoFrameskip-v4").as_deref(),
            Some("private_eye")
        );
        assert_eq!(normalize_game("Frostbite"), None);
        assert_eq!(normalize_game("ALE/Frostbite-v4"), None);
        assert_eq!(normalize_game(""), None);
        assert_eq!(display_game("crazy_climber"), "Crazy Climber");
        assert_eq!(display_game("alien"), "Alien");
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("deepga-runs-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    const HEADER: &str = "generation,frames,elite_validation_mean,elite_individual,elite_mutations,train_best,train_mean,train_median,wall_seconds,frames_per_second";

    fn write_run(dir: &Path, config: &str, log: &str) {
        fs::create_dir_all(dir).unwrap();
        fs::write(dir.join(CONFIG_FILE), config).unwrap();
        fs::write(dir.join(LOG_FILE), log).unwrap();
    }

    const CONFIG: &str = "seed = 3\nextra = 1\n[env]\ngame = \"ALE/Frostbite-v5\"\n[net]\narch = \"large\"\nrecurrent = true\n";

    #[test]
    fn reads_a_run_without_eval() {
        let d = tmp("noeval");
        let log = format!("{HEADER}\n0,100,1.5,0,1,2,1,1,0.1,10\n1,250,NaN,0,1,2,1,1,0.1,10\n2,400,3.0,0,1,2,1,1,0.1,10\n");
        write_run(&d.join("a/b/run1"), CONFIG, &log);
        let runs = load_runs(&d).unwrap();
        assert_eq!(runs.len(), 1);
        let r = &runs[0];
        assert_eq!(
            (r.game.as_str(), r.arch.as_str(), r.is_standard(), r.seed),
            ("frostbite", "large", false, 3)
        );
        assert_eq!(r.curve, vec![(100, 1.5), (400, 3.0)]);
        assert_eq!(r.eval, None);
        assert_eq!(r.variant(), "thesis");
        // Variant names and random search.
        let cases = [
            ("recurrent = \"released\"\n", "", "released"),
            ("recurrent = \"iotas-linear\"\n", "", "iotas-linear"),
            (
                "recurrent = false\n",
                "[ga]\nalgorithm = \"random_search\"\n",
                "random_search",
            ),
            ("", "[ga]\nalgorithm = \"ga\"\n", "standard"),
            (
                "recurrent = \"evolvable\"\n",
                "[ga]\nalgorithm = \"random_search\"\n",
                "random_search-evolvable",
            ),
        ];
        for (i, (net, ga, want)) in cases.into_iter().enumerate() {
            let cfg = format!(
                "seed = 3\n[env]\ngame = \"frostbite\"\n[net]\narch = \"large\"\n{net}{ga}"
            );
            let dir = d.join(format!("v{i}"));
            write_run(&dir, &cfg, &log);
            assert_eq!(load_run(&dir).unwrap().variant(), want, "{cfg}");
        }
    }

    #[test]
    fn malformed_files_name_the_file() {
        let d = tmp("bad");
        let log = format!("{HEADER}\n0,100,1.5,0,1,2,1,1,0.1,10\n");
        write_run(&d.join("r"), "seed = \"x\"\n", &log);
        let e = load_run(&d.join("r")).unwrap_err().to_string();
        assert!(e.contains("config.toml") && !e.contains('\n'), "{e}");

        write_run(&d.join("r"), CONFIG, &format!("{HEADER}\n0,100,1.5\n"));
        let e = load_run(&d.join("r")).unwrap_err().to_string();
        assert!(e.contains("log.csv") && e.contains("line 2"), "{e}");

        write_run(
            &d.join("r"),
            CONFIG,
            &format!("{HEADER}\n0,200,1,0,1,2,1,1,0.1,10\n1,100,1,0,1,2,1,1,0.1,10\n"),
        );
        let e = load_run(&d.join("r")).unwrap_err().to_string();
        assert!(e.contains("less than"), "{e}");

        write_run(&d.join("r"), CONFIG, &log);
        fs::write(d.join("r").join(EVAL_FILE), "{\"scores\": [1.0]}").unwrap();
        let e = load_run(&d.join("r")).unwrap_err().to_string();
        assert!(e.contains("eval.json") && !e.contains('\n'), "{e}");

        let eval = r#"{"elite":"e","game":"frostbite","arch":"large","protocol":"thesis","frame_cap":1,"eval_seed":1,"episode_seeds":[1],"scores":[2.0],"frames":[1],"mean":2.0,"std":0.0,"min":2.0,"max":2.0}"#;
        fs::write(d.join("r").join(EVAL_FILE), eval).unwrap();
        let e = load_run(&d.join("r")).unwrap_err().to_string();
        assert!(e.contains("large-rec"), "{e}");
        assert_eq!(load_eval(&d.join("r").join(EVAL_FILE)).unwrap().mean, 2.0);

        let eval = eval
            .replace("\"large\"", "\"large-rec\"")
            .replace("\"mean\":2.0", "\"mean\":3.0");
        fs::write(d.join("r").join(EVAL_FILE), eval).unwrap();
        let e = load_run(&d.join("r")).unwrap_err().to_string();
        assert!(e.contains("average"), "{e}");
    }
}
