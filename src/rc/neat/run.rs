//! Chapter 4's evolution runs: NEAT, HyperNEAT or the random baseline on `N x N`
//! worlds, from one TOML config (`configs/rc_task/neat/*.toml`).
//!
//! Generation `g`, individual `i` is evaluated on the fitness seed
//! `derive_chain(seed, [EVAL, g, i])` (a fresh seed every evaluation, as in the author's
//! code), in parallel, collected by index: a run is a pure function of its seed.

use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::rc::agents::{fitness_sized, DnParams};
use crate::rc::config::{range, AgentFile, ConfigError, WorldConfig};
use crate::rc::dn::{DnTable, ObjectDn, OBJECT_DN_WEIGHTS};
use crate::rc::neat::genome::{Activation, Genome};
use crate::rc::neat::hyperneat::{CppnSettings, Substrate, CPPN_ACTIVATIONS};
use crate::rc::neat::population::{NeatGenerationStats, NeatSettings, Population};
use crate::rc::neat::{DirectSheet, InputMode, LandscapeAgent, Movement, SheetNet, ROAM};
use crate::seed::derive_chain;

const EVAL: u64 = 0x4E45_4154_4556_414C; // "NEATEVAL"
const RANDOM: u64 = 0x4E45_4154_5241_4E44; // "NEATRAND"
const ROBUSTNESS: u64 = 0x4E45_4154_524F_4255; // "NEATROBU"

/// Which method evolves the landscape network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Direct encoding: the `N^2 -> N^2` network is the genome.
    Neat,
    /// Indirect encoding: the genome is a CPPN that paints a sandwich substrate.
    Hyperneat,
    /// Random search: every individual is a fresh random value matrix `U(0, 1)`.
    Random,
}

/// A chapter-4 config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeatConfig {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub method: Method,
    #[serde(default)]
    pub seed: u64,
    /// Repetitions of `rc experiment` (seeds `seed, seed + 1, ...`).
    #[serde(default = "ten")]
    pub repeats: usize,
    pub max_generations: u32,
    #[serde(default = "four")]
    pub target_fitness: f64,
    /// Go on to `max_generations` after the best reaches `target_fitness`, and make the
    /// champion the best of the last generation (the protocol of the thesis' Figure
    /// 4.7: every run to generation 200, its best then tested). `false` (the default)
    /// stops at the first generation that reaches the target, with the best so far.
    /// Either way a run's "generations" are those to the first generation at target.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub run_to_cap: bool,
    /// Runs per fitness evaluation: 1 = the original fitness, 10 = the modification.
    pub fitness_runs: usize,
    #[serde(default)]
    pub world: WorldConfig,
    /// Genome file with the fixed, pre-evolved Object DN.
    pub dn: PathBuf,
    /// Input sheet values: `iota` (thesis) or `positive_only` (HyperNEAT code).
    pub input: InputMode,
    /// Relaxation passes of the direct NEAT network.
    #[serde(default = "twenty")]
    pub passes: usize,
    /// Where no neighbour is higher: `static` (wait or stuck) or `random_step` (the
    /// author's code). Left out of written configs when static.
    #[serde(default, skip_serializing_if = "Movement::is_static")]
    pub movement: Movement,
    pub neat: NeatSettings,
    #[serde(default)]
    pub cppn: CppnSettings,
    /// A copy of the DN the `dn` file held when the run started. Run folders and
    /// champion files carry it, so they resume and replay on any machine, wherever the
    /// file is; when present it is used instead of `dn`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dn_copy: Option<DnCopy>,
    #[serde(skip)]
    pub base_dir: PathBuf,
}

/// The fixed Object DN of a chapter-4 run: its weights and its threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DnCopy {
    pub weights: Vec<f32>,
    pub threshold: f32,
}

fn ten() -> usize {
    10
}
fn four() -> f64 {
    4.0
}
fn twenty() -> usize {
    20
}

impl NeatConfig {
    /// Reads, parses and validates.
    pub fn load(path: &Path) -> Result<NeatConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut cfg: NeatConfig = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.message().to_string(),
        })?;
        cfg.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.world.validate()?;
        let s = &self.neat;
        range(
            "neat.pop_size",
            s.pop_size,
            (2..=100_000).contains(&s.pop_size),
            "2..=100000",
        )?;
        range(
            "max_generations",
            self.max_generations,
            self.max_generations >= 1,
            ">= 1",
        )?;
        range(
            "fitness_runs",
            self.fitness_runs,
            (1..=1000).contains(&self.fitness_runs),
            "1..=1000",
        )?;
        range("repeats", self.repeats, self.repeats >= 1, ">= 1")?;
        range(
            "neat.survival_thresh",
            s.survival_thresh,
            s.survival_thresh > 0.0 && s.survival_thresh <= 1.0,
            "0 < survival_thresh <= 1",
        )?;
        for (k, v) in [
            ("neat.mutate_only_prob", s.mutate_only_prob),
            ("neat.mate_only_prob", s.mate_only_prob),
            ("neat.interspecies_mate_rate", s.interspecies_mate_rate),
            ("neat.mutate_link_weights_prob", s.mutate_link_weights_prob),
            ("neat.mutate_add_node_prob", s.mutate_add_node_prob),
            ("neat.mutate_add_link_prob", s.mutate_add_link_prob),
            ("neat.recur_prob", s.recur_prob),
        ] {
            range(k, v, (0.0..=1.0).contains(&v), "a probability in 0..=1")?;
        }
        range(
            "neat.hidden_activations",
            s.hidden_activations.len(),
            !s.hidden_activations.is_empty(),
            "at least one activation",
        )?;
        Ok(())
    }

    /// The DN table: of [`NeatConfig::dn_copy`] if the config has one, else of the
    /// configured genome file.
    pub fn dn_table(&self) -> Result<DnTable, ConfigError> {
        let copy = match &self.dn_copy {
            Some(c) => c.clone(),
            None => self.read_dn()?,
        };
        let dn = ObjectDn::new(&copy.weights).ok_or_else(|| ConfigError::Parse {
            path: self.dn_path(),
            message: format!(
                "dn_copy: needs the Object DN's 44 weights, has {}",
                copy.weights.len()
            ),
        })?;
        Ok(DnTable::from_object(&dn, copy.threshold))
    }

    /// Reads the DN of the `dn` file into [`NeatConfig::dn_copy`] (done when a run
    /// starts, so that the run's files carry it).
    pub fn embed_dn(&mut self) -> Result<(), ConfigError> {
        self.dn_copy = Some(self.read_dn()?);
        Ok(())
    }

    fn dn_path(&self) -> PathBuf {
        if self.dn.is_absolute() {
            self.dn.clone()
        } else {
            self.base_dir.join(&self.dn)
        }
    }

    fn read_dn(&self) -> Result<DnCopy, ConfigError> {
        let path = self.dn_path();
        let f = AgentFile::load(&path)?;
        match &f.agent.dn {
            DnParams::Object { weights } if weights.len() == OBJECT_DN_WEIGHTS => Ok(DnCopy {
                weights: weights.clone(),
                threshold: f.agent.settings.dn_threshold,
            }),
            _ => Err(ConfigError::Parse {
                path,
                message: "dn: needs an Object DN (44 weights)".into(),
            }),
        }
    }

    /// The CPPN settings' activations (for the config's neat section in HyperNEAT).
    pub fn default_cppn_activations() -> Vec<Activation> {
        CPPN_ACTIVATIONS.to_vec()
    }
}

/// A fixed matrix (the random baseline).
pub struct ValueSheet(pub Vec<f64>);

impl SheetNet for ValueSheet {
    fn sheet(&self, _input: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.0);
    }
}

/// The sheet map of a genome under `cfg`'s method.
pub fn sheet_of(cfg: &NeatConfig, g: &Genome) -> Box<dyn SheetNet> {
    match cfg.method {
        Method::Neat => Box::new(DirectSheet {
            net: g.network(),
            passes: cfg.passes,
        }),
        Method::Hyperneat | Method::Random => {
            Box::new(Substrate::build(g, &cfg.cppn, cfg.world.size))
        }
    }
}

/// The config's landscape agent for `net`; `roam_seed` roots its random steps.
pub fn landscape_agent<'a>(
    cfg: &NeatConfig,
    table: &DnTable,
    net: &'a dyn SheetNet,
    roam_seed: u64,
) -> LandscapeAgent<'a> {
    LandscapeAgent::new(net, *table, cfg.input, cfg.world.size)
        .with_movement(cfg.movement, roam_seed)
}

/// The random-step root of the Robustness Test at river width `width` (the same for
/// every genome, like the test's world list).
pub fn robustness_roam_seed(width: u8) -> u64 {
    derive_chain(ROAM, &[ROBUSTNESS, width as u64])
}

/// Fitness of one sheet map on the evaluation seed (random steps from
/// `derive_chain(eval_seed, [ROAM])`).
pub fn sheet_fitness(cfg: &NeatConfig, table: &DnTable, net: &dyn SheetNet, eval_seed: u64) -> f64 {
    let shape = cfg.world.shape();
    let mut agent = landscape_agent(cfg, table, net, derive_chain(eval_seed, &[ROAM]));
    fitness_sized(
        &mut agent,
        eval_seed,
        cfg.fitness_runs,
        cfg.world.step_limit,
        shape,
    )
}

/// The state of a run between generations (what a checkpoint holds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    pub seed: u64,
    pub generation: u32,
    /// `None` for the random baseline.
    pub population: Option<Population>,
    pub history: Vec<NeatGenerationStats>,
    /// The best genome so far (NEAT / HyperNEAT) and its fitness.
    pub champion: Option<(Genome, f64)>,
    /// The best random matrix so far (random baseline).
    pub champion_values: Option<(Vec<f64>, f64)>,
    pub solved: bool,
    /// The generation count at which the best first reached the target (`None` in
    /// checkpoints written before it was recorded: those runs stopped there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solved_at: Option<u32>,
}

impl RunState {
    /// Generation 0 of a run with `seed`.
    pub fn new(cfg: &NeatConfig, seed: u64) -> RunState {
        let n2 = cfg.world.size * cfg.world.size;
        let population = match cfg.method {
            Method::Neat => Some(Population::new(
                cfg.neat.clone(),
                seed,
                n2,
                n2,
                false,
                Activation::SteepSigmoid,
            )),
            Method::Hyperneat => Some(Population::new(
                cfg.neat.clone(),
                seed,
                cfg.cppn.inputs(),
                1,
                true,
                Activation::SignedSigmoid,
            )),
            Method::Random => None,
        };
        RunState {
            seed,
            generation: 0,
            population,
            history: Vec::new(),
            champion: None,
            champion_values: None,
            solved: false,
            solved_at: None,
        }
    }

    /// Whether the run is over.
    pub fn done(&self, cfg: &NeatConfig) -> bool {
        (self.solved && !cfg.run_to_cap) || self.generation >= cfg.max_generations
    }

    /// Evaluates and breeds one generation.
    pub fn step(&mut self, cfg: &NeatConfig, table: &DnTable) -> NeatGenerationStats {
        let g = self.generation;
        let seed = self.seed;
        let stats = match &mut self.population {
            Some(pop) => {
                let fit: Vec<f64> = pop
                    .genomes
                    .par_iter()
                    .enumerate()
                    .map(|(i, genome)| {
                        let net = sheet_of(cfg, genome);
                        sheet_fitness(
                            cfg,
                            table,
                            net.as_ref(),
                            derive_chain(seed, &[EVAL, g as u64, i as u64]),
                        )
                    })
                    .collect();
                let best = (0..fit.len())
                    .max_by(|&a, &b| fit[a].total_cmp(&fit[b]).then(b.cmp(&a)))
                    .unwrap_or(0);
                if cfg.run_to_cap || self.champion.as_ref().is_none_or(|c| fit[best] > c.1) {
                    self.champion = Some((pop.genomes[best].clone(), fit[best]));
                }
                pop.epoch(&fit)
            }
            None => {
                let n2 = cfg.world.size * cfg.world.size;
                let results: Vec<(Vec<f64>, f64)> = (0..cfg.neat.pop_size)
                    .into_par_iter()
                    .map(|i| {
                        let mut rng = Xoshiro256PlusPlus::seed_from_u64(derive_chain(
                            seed,
                            &[RANDOM, g as u64, i as u64],
                        ));
                        let v: Vec<f64> = (0..n2).map(|_| rng.random_range(0.0..1.0)).collect();
                        let sheet = ValueSheet(v);
                        let f = sheet_fitness(
                            cfg,
                            table,
                            &sheet,
                            derive_chain(seed, &[EVAL, g as u64, i as u64]),
                        );
                        (sheet.0, f)
                    })
                    .collect();
                let fit: Vec<f64> = results.iter().map(|r| r.1).collect();
                let best = (0..fit.len())
                    .max_by(|&a, &b| fit[a].total_cmp(&fit[b]).then(b.cmp(&a)))
                    .unwrap_or(0);
                if cfg.run_to_cap
                    || self
                        .champion_values
                        .as_ref()
                        .is_none_or(|c| fit[best] > c.1)
                {
                    self.champion_values = Some(results[best].clone());
                }
                NeatGenerationStats {
                    generation: g,
                    best: fit[best],
                    mean: fit.iter().sum::<f64>() / fit.len() as f64,
                    species: 0,
                    species_created: 0,
                    compat_thresh: 0.0,
                    best_added_nodes: 0,
                    best_added_links: 0,
                    best_species_age: 0,
                }
            }
        };
        self.history.push(stats);
        self.generation += 1;
        if stats.best >= cfg.target_fitness {
            self.solved = true;
            self.solved_at.get_or_insert(self.generation);
        }
        stats
    }
}
