//! Experiment configuration files (`configs/rc_task/*.toml`) and genome files.
//!
//! Two stages, as in ripgrep: [`ExperimentConfig`] is the file as written (serde, every
//! struct `deny_unknown_fields`, defaults filled in), [`ExperimentConfig::validate`]
//! checks every value and [`ExperimentConfig::template`] derives the typed
//! [`AgentTemplate`] (loading the pre-evolved genome file, if any). Every error is one
//! line naming the key, the value and what was expected.
//!
//! Relative `agent.pre_evolved` paths are resolved against the config file's folder.
//!
//! A genome file ([`AgentFile`], JSON) holds a complete modular agent plus the step limit
//! it was evolved with; `evolve` writes one, `robustness` and `picture` read one, and a
//! config's `agent.pre_evolved` names one. Version 2 stores the networks' weights in the
//! authors' source-major layout (see [`crate::rc::dn`], [`crate::rc::movement`],
//! [`crate::rc::shunting`]); version-1 files (target-major, the old Mov order, the
//! `y`-major kernel) are still read, and their weights are moved to the new layout on
//! load.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::rc::agents::{
    AgentParams, AgentSettings, AgentTemplate, DnKind, Module, MovementKind, SmKind, TemplateError,
};
use crate::rc::ga::GaSettings;
use crate::rc::robustness::ROBUSTNESS_WORLDS;
use crate::rc::world::DEFAULT_STEP_LIMIT;

/// Configuration errors.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{key} = {value} is out of range: expected {expected}")]
    OutOfRange {
        key: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error("agent.evolve: {0}")]
    Evolve(String),
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("agent: {0}")]
    Template(#[from] TemplateError),
    #[error("{path}: {source}")]
    Agent {
        path: PathBuf,
        source: crate::rc::agents::AgentError,
    },
}

/// World rules.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Steps per world before death by age (100; the authors' code used 200).
    pub step_limit: u32,
    /// World side `N` (4..=20; default 20). The modular agents of chapters 3, 5 and 6 need
    /// 20; chapter 4's NEAT and HyperNEAT agents take any size.
    pub size: usize,
    /// Resource row: `half` (`N / 2`, default) or `half_minus_one` (the chapter-4 code).
    pub resource_row: crate::rc::world::ResourceRow,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            step_limit: DEFAULT_STEP_LIMIT,
            size: crate::rc::world::SIZE,
            resource_row: crate::rc::world::ResourceRow::Half,
        }
    }
}

impl WorldConfig {
    /// Checks `step_limit` and `size`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        range(
            "world.step_limit",
            self.step_limit,
            (1..=100_000).contains(&self.step_limit),
            "1..=100000",
        )?;
        range(
            "world.size",
            self.size,
            (crate::rc::world::MIN_SIZE..=crate::rc::world::SIZE).contains(&self.size),
            "4..=20 (the world's side N)",
        )
    }

    /// The world shape.
    pub fn shape(&self) -> crate::rc::world::Shape {
        crate::rc::world::Shape::new(self.size, self.resource_row).unwrap_or_default()
    }
}

/// The agent's structure, what is evolved, and its fixed settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// `object` or `pixel`.
    pub dn: DnKind,
    /// `static` or `cnn`.
    pub sm: SmKind,
    /// `static` or `mov`.
    pub movement: MovementKind,
    /// Modules the GA evolves: any of `dn`, `sm` (needs `sm = "cnn"`), `mov` (needs
    /// `movement = "mov"`).
    pub evolve: Vec<Module>,
    /// Genome file that supplies the learned modules that are not evolved.
    #[serde(default)]
    pub pre_evolved: Option<PathBuf>,
    /// Iota scale: 1 *(default)* or 15.
    #[serde(default = "one")]
    pub iota_scale: f32,
    /// SM iterations (50).
    #[serde(default = "fifty")]
    pub sm_iterations: u32,
    /// DN output threshold (0.3).
    #[serde(default = "point_three")]
    pub dn_threshold: f32,
    /// ConvNet-SM start: `zero` *(default, the spec)* or `previous` (the authors' code,
    /// see [`crate::rc::agents::CnnStart`]).
    #[serde(default)]
    pub cnn_start: crate::rc::agents::CnnStart,
}

fn one() -> f32 {
    1.0
}
fn fifty() -> u32 {
    crate::rc::shunting::DEFAULT_ITERATIONS
}
fn point_three() -> f32 {
    crate::rc::dn::DEFAULT_THRESHOLD
}

/// Robustness-Test settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustnessConfig {
    /// How many of the fixed worlds to play (10,000; fewer plays a prefix of the list).
    pub worlds: usize,
}

impl Default for RobustnessConfig {
    fn default() -> Self {
        RobustnessConfig {
            worlds: ROBUSTNESS_WORLDS,
        }
    }
}

/// One experiment, as written in its TOML file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Name (letters, digits, `_`, `-`): the default output folder is
    /// `results/rc/<name>/...`.
    pub name: String,
    /// What the experiment is.
    #[serde(default)]
    pub description: String,
    /// GA seed of `evolve` (and of the first run of `experiment`, which uses
    /// `seed, seed + 1, ...`).
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub world: WorldConfig,
    pub agent: AgentConfig,
    #[serde(default)]
    pub ga: GaSettings,
    #[serde(default)]
    pub robustness: RobustnessConfig,
    /// Folder of the config file (not part of the file).
    #[serde(skip)]
    pub base_dir: PathBuf,
}

/// `Ok` when `ok`, else the out-of-range error for `key` (also used by the chapter-4
/// configs).
pub(crate) fn range<T: std::fmt::Display>(
    key: &'static str,
    value: T,
    ok: bool,
    expected: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            key,
            value: value.to_string(),
            expected,
        })
    }
}

impl ExperimentConfig {
    /// Parses TOML text (no validation).
    pub fn from_toml(text: &str, path: &Path) -> Result<ExperimentConfig, ConfigError> {
        let mut cfg: ExperimentConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.message().to_string(),
        })?;
        cfg.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Ok(cfg)
    }

    /// Reads, parses and validates a config file.
    pub fn load(path: &Path) -> Result<ExperimentConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let cfg = ExperimentConfig::from_toml(&text, path)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let name_ok = !self.name.is_empty()
            && self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        range(
            "name",
            format!("{:?}", self.name),
            name_ok,
            "a non-empty name of letters, digits, '_' and '-'",
        )?;
        self.world.validate()?;
        range(
            "world.size",
            self.world.size,
            self.world.size == crate::rc::world::SIZE,
            "20 for the modular agents (their SM works on the 20 x 20 grid; \
             smaller worlds are for the NEAT and HyperNEAT configs)",
        )?;
        let g = &self.ga;
        range(
            "ga.population",
            g.population,
            (2..=100_000).contains(&g.population),
            "2..=100000",
        )?;
        range(
            "ga.elite_fraction",
            g.elite_fraction,
            g.elite_fraction > 0.0 && g.elite_fraction < 1.0,
            "0 < elite_fraction < 1",
        )?;
        range(
            "ga.mutation_probability",
            g.mutation_probability,
            (0.0..=1.0).contains(&g.mutation_probability),
            "0..=1",
        )?;
        range(
            "ga.mutation_std",
            g.mutation_std,
            g.mutation_std > 0.0 && g.mutation_std <= 10.0,
            "0 < mutation_std <= 10",
        )?;
        range(
            "ga.max_generations",
            g.max_generations,
            g.max_generations >= 1,
            ">= 1",
        )?;
        range(
            "ga.target_fitness",
            g.target_fitness,
            g.target_fitness > 0.0 && g.target_fitness <= 4.0,
            "0 < target_fitness <= 4",
        )?;
        range("ga.runs", g.runs, (1..=1000).contains(&g.runs), "1..=1000")?;
        range(
            "ga.confirm_runs",
            g.confirm_runs,
            g.confirm_runs <= 100_000,
            "0 (off) ..=100000",
        )?;
        let a = &self.agent;
        range(
            "agent.iota_scale",
            a.iota_scale,
            a.iota_scale > 0.0 && a.iota_scale <= 15.0,
            "0 < iota_scale <= 15 (1 default, 15 as in the thesis text)",
        )?;
        range(
            "agent.sm_iterations",
            a.sm_iterations,
            (1..=1000).contains(&a.sm_iterations),
            "1..=1000",
        )?;
        range(
            "agent.dn_threshold",
            a.dn_threshold,
            (0.0..1.0).contains(&a.dn_threshold),
            "0 <= dn_threshold < 1",
        )?;
        range(
            "robustness.worlds",
            self.robustness.worlds,
            (1..=ROBUSTNESS_WORLDS).contains(&self.robustness.worlds),
            "1..=10000",
        )?;
        if a.evolve.is_empty() {
            return Err(ConfigError::Evolve(
                "empty: name at least one of \"dn\", \"sm\", \"mov\"".into(),
            ));
        }
        for m in &a.evolve {
            match m {
                Module::Sm if a.sm != SmKind::Cnn => {
                    return Err(ConfigError::Evolve(
                        "\"sm\" is evolvable only with sm = \"cnn\"".into(),
                    ))
                }
                Module::Mov if a.movement != MovementKind::Mov => {
                    return Err(ConfigError::Evolve(
                        "\"mov\" is evolvable only with movement = \"mov\"".into(),
                    ))
                }
                _ => {}
            }
        }
        let needs_file = !a.evolve.contains(&Module::Dn)
            || (a.sm == SmKind::Cnn && !a.evolve.contains(&Module::Sm))
            || (a.movement == MovementKind::Mov && !a.evolve.contains(&Module::Mov));
        if needs_file && a.pre_evolved.is_none() {
            return Err(ConfigError::Evolve(
                "a learned module is not evolved: set agent.pre_evolved to a genome file".into(),
            ));
        }
        Ok(())
    }

    /// The agent settings.
    pub fn settings(&self) -> AgentSettings {
        AgentSettings {
            iota_scale: self.agent.iota_scale,
            sm_iterations: self.agent.sm_iterations,
            dn_threshold: self.agent.dn_threshold,
            cnn_start: self.agent.cnn_start,
        }
    }

    /// Resolved path of the pre-evolved genome file.
    pub fn pre_evolved_path(&self) -> Option<PathBuf> {
        self.agent.pre_evolved.as_ref().map(|p| {
            if p.is_absolute() {
                p.clone()
            } else {
                self.base_dir.join(p)
            }
        })
    }

    /// The typed agent template (loads the pre-evolved genome, if any).
    pub fn template(&self) -> Result<AgentTemplate, ConfigError> {
        let fixed = match self.pre_evolved_path() {
            Some(p) => Some(AgentFile::load(&p)?.agent),
            None => None,
        };
        let t = AgentTemplate {
            dn: self.agent.dn,
            sm: self.agent.sm,
            movement: self.agent.movement,
            evolve_dn: self.agent.evolve.contains(&Module::Dn),
            evolve_sm: self.agent.evolve.contains(&Module::Sm),
            evolve_mov: self.agent.evolve.contains(&Module::Mov),
            fixed,
            settings: self.settings(),
        };
        t.check()?;
        Ok(t)
    }
}

/// Format tag of genome files.
pub const AGENT_FILE_FORMAT: &str = "deepga-rc-agent";
/// Version written by [`AgentFile::new`]; version 1 is read and converted.
pub const AGENT_FILE_VERSION: u32 = 2;

/// Converts a version-1 agent's weights to the version-2 layout in place. A module whose
/// weight count is wrong is left alone (validation reports it).
fn convert_v1(agent: &mut AgentParams) {
    use crate::rc::agents::{DnParams, MovementParams, SmParams};
    use crate::rc::dn::{convert_v1_layers, OBJECT_DN_LAYERS, PIXEL_DN_LAYERS};
    match &mut agent.dn {
        DnParams::Object { weights } => {
            if let Some(w) = convert_v1_layers(weights, &OBJECT_DN_LAYERS) {
                *weights = w;
            }
        }
        DnParams::Pixel { weights } => {
            if let Some(w) = convert_v1_layers(weights, &PIXEL_DN_LAYERS) {
                *weights = w;
            }
        }
    }
    if let SmParams::Cnn { kernel } = &mut agent.sm {
        if let Ok(h) = <[f32; 9]>::try_from(kernel.as_slice()) {
            *kernel = crate::rc::shunting::transpose3(&h).to_vec();
        }
    }
    if let MovementParams::Mov { weights } = &mut agent.movement {
        if let Some(w) = crate::rc::movement::convert_v1_mov(weights) {
            *weights = w;
        }
    }
}

/// A saved modular agent (JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentFile {
    /// Always [`AGENT_FILE_FORMAT`].
    pub format: String,
    /// Format version ([`AGENT_FILE_VERSION`]; 1 is converted on load).
    pub version: u32,
    /// Step limit the agent was evolved with.
    pub step_limit: u32,
    pub agent: AgentParams,
    /// Free text: where the agent comes from.
    #[serde(default)]
    pub note: String,
}

impl AgentFile {
    /// Wraps an agent.
    pub fn new(agent: AgentParams, step_limit: u32, note: String) -> AgentFile {
        AgentFile {
            format: AGENT_FILE_FORMAT.into(),
            version: AGENT_FILE_VERSION,
            step_limit,
            agent,
            note,
        }
    }

    /// Reads and checks a genome file (a version-1 file comes back converted, as
    /// version 2).
    pub fn load(path: &Path) -> Result<AgentFile, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut f: AgentFile = serde_json::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if f.format != AGENT_FILE_FORMAT || !(1..=AGENT_FILE_VERSION).contains(&f.version) {
            return Err(ConfigError::Parse {
                path: path.to_path_buf(),
                message: format!(
                    "not a genome file: expected format \"{AGENT_FILE_FORMAT}\" version 1 or {AGENT_FILE_VERSION}"
                ),
            });
        }
        if f.version == 1 {
            convert_v1(&mut f.agent);
            f.version = AGENT_FILE_VERSION;
        }
        f.agent.validate().map_err(|source| ConfigError::Agent {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
[agent]
dn = "object"
sm = "static"
movement = "static"
evolve = ["dn"]
"#;

    #[test]
    fn defaults_follow_the_spec() {
        let c = ExperimentConfig::from_toml(MINIMAL, Path::new("x.toml")).unwrap();
        c.validate().unwrap();
        assert_eq!(c.world.step_limit, 100);
        assert_eq!(c.ga.population, 100);
        assert_eq!(c.ga.runs, 10);
        assert_eq!(c.ga.mutation_probability, 0.25);
        assert_eq!(c.agent.iota_scale, 1.0);
        assert_eq!(c.agent.sm_iterations, 50);
        assert_eq!(c.robustness.worlds, 10_000);
        assert_eq!(c.template().unwrap().genome_len(), 44);
    }
}
