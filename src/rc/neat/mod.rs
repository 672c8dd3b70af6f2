//! NEAT (direct encoding) and the landscape agent of thesis chapter 4.
//!
//! No maintained Rust crate implements NEAT with speciation and innovation numbers, so
//! it is written here (`docs/neat-hyperneat.md`):
//! - [`genome`]: genes, the innovation table, add-node / add-link / weight / toggle /
//!   re-enable mutations, aligned crossover, the compatibility distance, the network;
//! - [`population`]: speciation, fitness sharing, stagnation, reproduction.
//!
//! [`LandscapeAgent`] is chapter 4's agent: the fixed DN gives every cell's iota, an
//! evolved network maps the `N x N` input sheet to an `N x N` activity landscape (it
//! replaces the SM), the iota grid is added to that output (so traps, -1, are never
//! climbed: they are not learnt), and the agent climbs the landscape with the static
//! movement rule of `docs/rc-task.md`.

pub mod genome;
pub mod population;
pub mod run;

pub use genome::{Activation, Genome, Innovations, LinkGene, NodeGene, NodeKind};
pub use population::{NeatGenerationStats, NeatSettings, Population};

use serde::{Deserialize, Serialize};

use crate::rc::agents::{AgentAction, RcAgent};
use crate::rc::dn::DnTable;
use crate::rc::world::{AgentState, Cell, Move, World, CELLS, SIZE};

/// What a cell feeds into the input sheet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputMode {
    /// The cell's iota, -1, 0 or 1 (the thesis).
    #[default]
    Iota,
    /// 1 if the cell's iota is +1, else 0 (the HyperNEAT author's code).
    PositiveOnly,
}

/// An `N x N -> N x N` map: a NEAT network, or a HyperNEAT substrate.
pub trait SheetNet: Send + Sync {
    /// Writes the `n * n` outputs (row-major `y * n + x`) for the `n * n` inputs.
    fn sheet(&self, input: &[f64], out: &mut [f64]);
}

/// A NEAT network as a sheet map: inputs are nodes `0 .. n*n` (no bias), outputs the
/// next `n * n`; relaxed `passes` times.
pub struct DirectSheet {
    pub net: genome::Network,
    pub passes: usize,
}

impl SheetNet for DirectSheet {
    fn sheet(&self, input: &[f64], out: &mut [f64]) {
        let mut values = Vec::new();
        self.net.activate(input, self.passes, &mut values, out);
    }
}

/// Chapter 4's agent (see the module docs).
pub struct LandscapeAgent<'a> {
    net: &'a dyn SheetNet,
    table: DnTable,
    mode: InputMode,
    n: usize,
    input: Vec<f64>,
    out: Vec<f64>,
    land: Vec<f64>,
    cache: Option<(bool, usize, [Cell; CELLS])>,
}

impl<'a> LandscapeAgent<'a> {
    /// The agent for worlds of side `n`.
    pub fn new(net: &'a dyn SheetNet, table: DnTable, mode: InputMode, n: usize) -> Self {
        LandscapeAgent {
            net,
            table,
            mode,
            n,
            input: vec![0.0; n * n],
            out: vec![0.0; n * n],
            land: vec![0.0; n * n],
            cache: None,
        }
    }

    /// The activity landscape (row-major `y * n + x`) for this world and state.
    pub fn landscape(&mut self, world: &World, state: &AgentState) -> &[f64] {
        let here = world.get(state.x, state.y).index();
        let key = (state.carrying, here, *world.cells());
        if self.cache.as_ref() != Some(&key) {
            let iota = &self.table.iota[state.carrying as usize][here];
            let n = self.n;
            for y in 0..n {
                for x in 0..n {
                    let v = iota[world.get(x, y).index()] as f64;
                    self.input[y * n + x] = match self.mode {
                        InputMode::Iota => v,
                        InputMode::PositiveOnly => (v > 0.0) as u8 as f64,
                    };
                }
            }
            self.net.sheet(&self.input, &mut self.out);
            for y in 0..n {
                for x in 0..n {
                    let i = y * n + x;
                    self.land[i] = self.out[i] + iota[world.get(x, y).index()] as f64;
                }
            }
            self.cache = Some(key);
        }
        &self.land
    }
}

/// Static movement on an `n x n` landscape (`docs/rc-task.md`): the highest strictly
/// higher Moore neighbour (ties: lowest `x`, then lowest `y`), else wait if something in
/// the 5 x 5 neighbourhood is higher, else stuck. `None` means stuck.
pub fn static_move_n(land: &[f64], n: usize, x: usize, y: usize) -> Option<Move> {
    let here = land[y * n + x];
    let mut best: Option<(f64, usize, usize)> = None;
    for nx in x.saturating_sub(1)..=(x + 1).min(n - 1) {
        for ny in y.saturating_sub(1)..=(y + 1).min(n - 1) {
            if (nx, ny) == (x, y) {
                continue;
            }
            let v = land[ny * n + nx];
            if best.is_none_or(|(b, _, _)| v > b) {
                best = Some((v, nx, ny));
            }
        }
    }
    if let Some((v, nx, ny)) = best {
        if v > here {
            return Some(Move::towards(x, y, nx, ny));
        }
    }
    for nx in x.saturating_sub(2)..=(x + 2).min(n - 1) {
        for ny in y.saturating_sub(2)..=(y + 2).min(n - 1) {
            if land[ny * n + nx] > here {
                return Some(Move::Stay);
            }
        }
    }
    None
}

impl RcAgent for LandscapeAgent<'_> {
    fn reset(&mut self) {
        self.cache = None;
    }

    fn act(&mut self, world: &World, state: &AgentState) -> AgentAction {
        let n = self.n;
        let (x, y) = (state.x, state.y);
        self.landscape(world, state);
        let Some(mv) = static_move_n(&self.land, n, x, y) else {
            return AgentAction::Stuck;
        };
        let (dx, dy) = mv.delta();
        let nx = (x as i32 + dx).clamp(0, n as i32 - 1) as usize;
        let ny = (y as i32 + dy).clamp(0, n as i32 - 1) as usize;
        let dest = world.get(nx, ny);
        let act = self.table.act[state.carrying as usize][dest.index()];
        let flag = matches!((dest, act), (Cell::Stone, 1) | (Cell::Water, -1));
        AgentAction::Step(mv, flag)
    }
}

const _: () = assert!(SIZE * SIZE == CELLS);
