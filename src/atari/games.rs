//! Game names, ROM files and their verification.
//!
//! A game is named as `frostbite`, `ALE/Frostbite-v5` or `FrostbiteNoFrameskip-v4`.
//! The last two also fix the sticky-action protocol: `-v5` means sticky actions with
//! p = 0.25 (Machado et al. 2018), `NoFrameskip-v4` means none. ROMs live in
//! `ale_roms/` (or `$DEEPGA_ROMS`), each checked against the `md5.json` installed beside
//! them and then by ALE itself.
use md5::{Digest, Md5};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The 12 games of thesis chapter 7, as ROM ids.
pub const CHAPTER7_GAMES: [&str; 12] = [
    "asteroids",
    "crazy_climber",
    "skiing",
    "kangaroo",
    "seaquest",
    "krull",
    "alien",
    "amidar",
    "frostbite",
    "solaris",
    "private_eye",
    "venture",
];

/// Sticky-action probability of the ALE v5 protocol.
pub const V5_STICKY: f64 = 0.25;

/// Errors about games and ROMs.
#[derive(Debug, thiserror::Error)]
pub enum GameError {
    #[error("unknown game {0:?}: `deepga games` lists the installed ROMs")]
    Unknown(String),
    #[error("ROM for {game} not found at {path}: run `bash scripts/setup.sh` to install the ROMs")]
    Missing { game: String, path: PathBuf },
    #[error("ROM {path} has MD5 {actual}, expected {expected}: reinstall it with `bash scripts/setup.sh`")]
    Md5Mismatch {
        path: PathBuf,
        actual: String,
        expected: String,
    },
    #[error(
        "cannot read ROM folder {path}: {source} (set DEEPGA_ROMS or run `bash scripts/setup.sh`)"
    )]
    Folder {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot read ROM {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("malformed {path}: {msg}: reinstall the ROMs with `bash scripts/setup.sh`")]
    Md5Table { path: PathBuf, msg: String },
}

/// A parsed game name.
#[derive(Debug, Clone, PartialEq)]
pub struct GameSpec {
    /// ROM id, e.g. `crazy_climber`.
    pub rom: String,
    /// Sticky-action probability implied by the name (`None` for a plain name).
    pub sticky: Option<f64>,
}

/// Parses `frostbite`, `ALE/Frostbite-v5` or `FrostbiteNoFrameskip-v4`.
pub fn parse_game(name: &str) -> Result<GameSpec, GameError> {
    let unknown = || GameError::Unknown(name.to_string());
    if let Some(rest) = name.strip_prefix("ALE/") {
        let camel = rest.strip_suffix("-v5").ok_or_else(unknown)?;
        return Ok(GameSpec {
            rom: camel_to_snake(camel).ok_or_else(unknown)?,
            sticky: Some(V5_STICKY),
        });
    }
    if let Some(camel) = name.strip_suffix("NoFrameskip-v4") {
        return Ok(GameSpec {
            rom: camel_to_snake(camel).ok_or_else(unknown)?,
            sticky: Some(0.0),
        });
    }
    let ok = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
    if !ok {
        return Err(unknown());
    }
    Ok(GameSpec {
        rom: name.to_string(),
        sticky: None,
    })
}

fn camel_to_snake(camel: &str) -> Option<String> {
    if camel.is_empty() || !camel.chars().all(|c| c.is_ascii_alphanumeric()) {
        return None;
    }
    let mut out = String::new();
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    Some(out)
}

/// The ROM folder: `$DEEPGA_ROMS`, else `./ale_roms`, else the crate's own `ale_roms/`.
pub fn rom_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("DEEPGA_ROMS") {
        return PathBuf::from(dir);
    }
    let local = PathBuf::from("ale_roms");
    if local.join("md5.json").is_file() {
        return local;
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("ale_roms")
}

fn md5_table(dir: &Path) -> Result<Option<BTreeMap<String, String>>, GameError> {
    let path = dir.join("md5.json");
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(|source| GameError::Read {
        path: path.clone(),
        source,
    })?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| GameError::Md5Table {
            path,
            msg: e.to_string(),
        })
}

/// MD5 of a file, lowercase hex.
pub fn file_md5(path: &Path) -> Result<String, GameError> {
    let bytes = std::fs::read(path).map_err(|source| GameError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(format!("{:x}", Md5::digest(&bytes)))
}

/// Finds and verifies the ROM of a game in `dir`.
pub fn find_rom(dir: &Path, rom: &str) -> Result<PathBuf, GameError> {
    if !dir.is_dir() {
        return Err(GameError::Folder {
            path: dir.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such folder"),
        });
    }
    let file = format!("{rom}.bin");
    let path = dir.join(&file);
    let table = md5_table(dir)?;
    if !path.is_file() {
        let known = table.as_ref().is_some_and(|t| t.contains_key(&file));
        if known || CHAPTER7_GAMES.contains(&rom) {
            return Err(GameError::Missing {
                game: rom.to_string(),
                path,
            });
        }
        return Err(GameError::Unknown(rom.to_string()));
    }
    if let Some(expected) = table.as_ref().and_then(|t| t.get(&file)) {
        let actual = file_md5(&path)?;
        if &actual != expected {
            return Err(GameError::Md5Mismatch {
                path,
                actual,
                expected: expected.clone(),
            });
        }
    }
    Ok(path)
}

/// ROM ids installed in `dir`, sorted.
pub fn installed_games(dir: &Path) -> Result<Vec<String>, GameError> {
    let entries = std::fs::read_dir(dir).map_err(|source| GameError::Folder {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut games: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_suffix(".bin").map(str::to_string)
        })
        .collect();
    games.sort();
    Ok(games)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_in_three_forms() {
        assert_eq!(parse_game("frostbite").unwrap().rom, "frostbite");
        let v5 = parse_game("ALE/CrazyClimber-v5").unwrap();
        assert_eq!((v5.rom.as_str(), v5.sticky), ("crazy_climber", Some(0.25)));
        let v4 = parse_game("PrivateEyeNoFrameskip-v4").unwrap();
        assert_eq!((v4.rom.as_str(), v4.sticky), ("private_eye", Some(0.0)));
        assert!(parse_game("Frostbite").is_err());
        assert!(parse_game("ALE/Frostbite-v4").is_err());
        assert!(parse_game("").is_err());
    }
}
