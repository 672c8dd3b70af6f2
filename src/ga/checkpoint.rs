//! The checkpoint: everything needed to continue a run after a finished generation,
//! written atomically by the run loop. Versioned data: seed chains, the elite, the frame
//! count and the generation counter (which is the whole "RNG state", seeds being
//! counter-based).
use crate::config::Config;
use crate::genome::Genome;
use serde::{Deserialize, Serialize};

/// Checkpoint format version.
pub const CHECKPOINT_VERSION: u32 = 1;

/// The elite of a generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Elite {
    pub genome: Genome,
    pub generation: u64,
    /// Index of the elite in its generation.
    pub individual: usize,
    pub validation_mean: f64,
    pub validation_scores: Vec<f64>,
}

/// Everything needed to continue a run (after a generation has finished).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaState {
    pub version: u32,
    pub config: Config,
    /// Next generation to run.
    pub generation: u64,
    /// Frames of agent steps spent so far (training + validation), the budget's count.
    pub frames: u64,
    /// Parents of the next generation; `parents[0]` is the elite.
    pub parents: Vec<Genome>,
    pub elite: Option<Elite>,
    /// Wall seconds of the finished generations (informational only).
    pub wall_seconds: f64,
}

impl GaState {
    pub fn new(config: Config) -> Self {
        Self {
            version: CHECKPOINT_VERSION,
            config,
            generation: 0,
            frames: 0,
            parents: Vec::new(),
            elite: None,
            wall_seconds: 0.0,
        }
    }

    /// Whether the run has reached its frame budget or generation cap.
    pub fn finished(&self) -> bool {
        let g = &self.config.ga;
        (g.frame_budget > 0 && self.frames >= g.frame_budget)
            || (g.max_generations > 0 && self.generation >= g.max_generations)
    }

    /// Checks what the type system cannot: the version, the config's ranges and that
    /// every seed chain holds at least its initial seed. The message names the problem.
    pub fn validate(&self) -> Result<(), String> {
        if self.version != CHECKPOINT_VERSION {
            return Err(format!(
                "version {} (this build reads {CHECKPOINT_VERSION})",
                self.version
            ));
        }
        self.config
            .validate()
            .map_err(|m| format!("invalid config inside: {m}"))?;
        let elite = self.elite.iter().map(|e| &e.genome);
        if self.parents.iter().chain(elite).any(|g| g.seeds.is_empty()) {
            return Err("a genome has an empty seed chain".into());
        }
        if self.generation > 0 && self.parents.is_empty() {
            return Err(format!("generation {} has no parents", self.generation));
        }
        Ok(())
    }
}
