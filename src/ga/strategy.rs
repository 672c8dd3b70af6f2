//! One shape for every search algorithm: a [`Strategy`] is an ask/tell state machine
//! (as evosax's) with no I/O. The run loop ([`super::run`]), the checkpoint, the
//! evaluators, the cluster and the reports drive any strategy through this trait and
//! know none of them by name; [`strategy`] is the one place that maps
//! `ga.algorithm` to a type, so a new algorithm is one file and one line there.
//!
//! A generation is one or more batches (`ask`, evaluate, `tell`), and for the evolution
//! strategies a sum over the noise table (`pending_sum`, the evaluator's
//! [`noise_sum`](crate::eval::Evaluator::noise_sum), `tell_sum`), which a cluster's
//! workers compute so that the master reads no noise; `tell` or `tell_sum` returns the
//! generation's log row once it is finished, after which [`Strategy::state`] is what the
//! checkpoint holds: the common fields of [`GaState`] (generation, frames, elite), the
//! strategy's small state as JSON (`search`) and its vectors ([`Strategy::tensors`]),
//! which the run loop writes to the checkpoint's sidecar.
use super::checkpoint::GaState;
use super::es::Es;
use super::log::GenerationLog;
use super::nses::NsEs;
use super::warm::{self, Start};
use super::{Ga, GaError};
use crate::config::Algorithm;
use crate::eval::{Batch, Episode, NoiseSum};
use crate::genome::tensors::Tensors;
use crate::nn::Layout;
use std::sync::Arc;

/// A search algorithm as ask/tell.
pub trait Strategy: Send {
    /// The next batch to evaluate.
    fn ask(&self) -> Batch;
    /// The results of the batch `ask` returned (one entry per job, in job order);
    /// `Some(row)` once a generation is finished (timing columns zero: the caller
    /// measures them). A result list of the wrong length is refused and leaves the
    /// state unchanged.
    fn tell(&mut self, results: Vec<Vec<Episode>>) -> Result<Option<GenerationLog>, GaError>;
    /// A sum the strategy needs before it can go on (the evolution strategies' gradient
    /// estimate, after the training batch was told); the driver computes it with the
    /// evaluator's [`noise_sum`](crate::eval::Evaluator::noise_sum) and hands it to
    /// [`Strategy::tell_sum`] before the next `ask`. `None` (the default): none.
    fn pending_sum(&self) -> Option<NoiseSum> {
        None
    }
    /// The result of [`Strategy::pending_sum`]; `Some(row)` once a generation is
    /// finished. A sum of the wrong length, or one nobody asked for, is refused.
    fn tell_sum(&mut self, sum: Vec<f32>) -> Result<Option<GenerationLog>, GaError> {
        Err(GaError::Sequence {
            generation: self.state().generation,
            msg: format!(
                "a sum of {} numbers was told, and none was pending",
                sum.len()
            ),
        })
    }
    /// The state after the last finished generation (what the checkpoint holds).
    fn state(&self) -> &GaState;
    /// Adds wall-clock seconds to the state (informational).
    fn add_wall_seconds(&mut self, seconds: f64);
    /// Whether the budget or the generation cap is reached, between generations.
    fn finished(&self) -> bool;
    /// The elite's parameters when it is dense (an evolution strategy's mean); `None`
    /// when they are rebuilt from the elite's seed chain.
    fn elite_params(&self) -> Option<Arc<Vec<f32>>> {
        None
    }
    /// The vectors the checkpoint keeps beside its JSON (a mean, optimiser moments).
    fn tensors(&self) -> Vec<(String, Arc<Vec<f32>>)> {
        Vec::new()
    }
    /// Values for TensorBoard beyond the log row's (sigma, norms, novelty), under
    /// their tags.
    fn scalars(&self) -> Vec<(String, f64)> {
        Vec::new()
    }
}

/// The strategy of `state.config.ga.algorithm`, continuing from `state` (a fresh
/// `GaState::new` or a checkpoint) and the vectors of its checkpoint's sidecar.
/// `layout` is the parameter layout of the run's networks (an ES initialises its mean
/// from it).
pub fn strategy(
    mut state: GaState,
    tensors: Tensors,
    layout: &Layout,
) -> Result<Box<dyn Strategy>, GaError> {
    // A warm start (`ga.init_from`) applies to a run that has not started yet.
    let fresh = state.generation == 0
        && state.tensors.is_none()
        && state.parents.is_empty()
        && state.search.is_null();
    let start = if fresh {
        warm::load(&state.config, layout)?
    } else {
        None
    };
    let (parents, mean) = match start {
        Some(Start::Parents(p)) => (Some(p), None),
        Some(Start::Mean(m)) => (None, Some(m)),
        None => (None, None),
    };
    Ok(match state.config.ga.algorithm {
        Algorithm::Es => Box::new(Es::new(state, tensors, layout, mean)?),
        Algorithm::NsEs | Algorithm::NsrEs | Algorithm::NsraEs => {
            Box::new(NsEs::new(state, tensors, layout, mean)?)
        }
        Algorithm::Ga | Algorithm::RandomSearch | Algorithm::GaNs => {
            if let Some(p) = parents {
                state.parents = p;
            }
            Box::new(Ga::resumed(state)?)
        }
    })
}

impl Strategy for Ga {
    fn ask(&self) -> Batch {
        Ga::ask(self)
    }
    fn tell(&mut self, results: Vec<Vec<Episode>>) -> Result<Option<GenerationLog>, GaError> {
        Ga::tell(self, results)
    }
    fn state(&self) -> &GaState {
        Ga::state(self)
    }
    fn add_wall_seconds(&mut self, seconds: f64) {
        Ga::add_wall_seconds(self, seconds)
    }
    fn finished(&self) -> bool {
        Ga::finished(self)
    }
    fn scalars(&self) -> Vec<(String, f64)> {
        match self.novelty_mean() {
            Some(m) => vec![
                ("ns/novelty_mean".to_string(), m),
                ("ns/archive_size".to_string(), self.archive_len() as f64),
            ],
            None => Vec::new(),
        }
    }
}
