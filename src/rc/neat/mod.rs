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
//! movement rule of `docs/rc-task.md`, or with the author's random step where that rule
//! finds no higher neighbour ([`Movement`]).

pub mod genome;
pub mod hyperneat;
pub mod population;
pub mod run;

pub use genome::{Activation, Genome, Innovations, LinkGene, NodeGene, NodeKind};
pub use population::{NeatGenerationStats, NeatSettings, Population};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::rc::agents::{AgentAction, RcAgent};
use crate::rc::dn::DnTable;
use crate::rc::world::{AgentState, Cell, Move, World, CELLS, SIZE};
use crate::seed::derive_chain;

/// Tag of the random-step streams: an agent's seed is `derive_chain(eval_seed, [ROAM])`,
/// and the `k`-th world it plays (1, 2, ...) is stepped from
/// `derive_chain(seed, [ROAM, k, fingerprint])`.
pub const ROAM: u64 = 0x4E45_4154_524F_414D; // "NEATROAM"

/// How the landscape agent moves where no Moore neighbour is strictly higher.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Movement {
    /// `docs/rc-task.md`'s static rule: wait if something in the 5 x 5 neighbourhood is
    /// higher, else fail the world as *stuck*.
    #[default]
    Static,
    /// The author's code (`shunting::move`, then `shunting::roam`): whenever no Moore
    /// neighbour is strictly higher (where the static rule waits *or* is stuck), a random
    /// step: `dx` uniform on the values of {-1, 0, 1} that stay on the grid, then `dy`
    /// likewise (so staying put is one of the outcomes, and an edge or corner has fewer).
    /// Traps and water are not excluded: a random step onto them is a death.
    RandomStep,
}

impl Movement {
    /// Whether this is the default (configs leave it out).
    pub fn is_static(&self) -> bool {
        *self == Movement::Static
    }
}

/// The author's random step from `(x, y)` on an `n x n` grid: `dx` and then `dy`, each
/// uniform on the values of {-1, 0, 1} that keep the coordinate on the grid (the author
/// redraws until it is on the grid, which is the same distribution).
pub fn random_step_n<R: RngExt + ?Sized>(rng: &mut R, n: usize, x: usize, y: usize) -> Move {
    let mut axis = |v: usize| -> usize {
        let lo = v.saturating_sub(1);
        let hi = (v + 1).min(n - 1);
        lo + rng.random_range(0..=hi - lo)
    };
    let nx = axis(x);
    let ny = axis(y);
    Move::towards(x, y, nx, ny)
}

/// One decision of the landscape agent: [`static_move_n`], and with
/// [`Movement::RandomStep`] a [`random_step_n`] wherever it would wait or be stuck.
/// `None` means stuck (static movement only).
pub fn landscape_move_n<R: RngExt + ?Sized>(
    land: &[f64],
    n: usize,
    x: usize,
    y: usize,
    movement: Movement,
    rng: &mut R,
) -> Option<Move> {
    let mv = static_move_n(land, n, x, y);
    match (movement, mv) {
        (Movement::Static, _) => mv,
        (Movement::RandomStep, None | Some(Move::Stay)) => Some(random_step_n(rng, n, x, y)),
        (Movement::RandomStep, Some(m)) => Some(m),
    }
}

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
    movement: Movement,
    roam_seed: u64,
    /// Worlds started (`reset` calls) since construction.
    worlds: u64,
    /// The current world's random-step stream (random-step movement only).
    roam: Option<Xoshiro256PlusPlus>,
}

impl<'a> LandscapeAgent<'a> {
    /// The agent for worlds of side `n`, with static movement.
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
            movement: Movement::Static,
            roam_seed: 0,
            worlds: 0,
            roam: None,
        }
    }

    /// The same agent with `movement`; `seed` is the root of its random steps (an
    /// evaluation uses `derive_chain(eval_seed, [ROAM])`). The random steps in the `k`-th
    /// world it plays come from `derive_chain(seed, [ROAM, k, world fingerprint])`, so
    /// an evaluation is a pure function of its seed on any thread count.
    pub fn with_movement(mut self, movement: Movement, seed: u64) -> Self {
        self.movement = movement;
        self.roam_seed = seed;
        self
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
        self.worlds += 1;
        self.roam = None;
    }

    fn act(&mut self, world: &World, state: &AgentState) -> AgentAction {
        let n = self.n;
        let (x, y) = (state.x, state.y);
        self.landscape(world, state);
        let decision = match self.movement {
            Movement::Static => static_move_n(&self.land, n, x, y),
            Movement::RandomStep => {
                // Seeded at the world's first step, from the world as it starts.
                let (seed, k) = (self.roam_seed, self.worlds);
                let rng = self.roam.get_or_insert_with(|| {
                    Xoshiro256PlusPlus::seed_from_u64(derive_chain(
                        seed,
                        &[ROAM, k, world.fingerprint()],
                    ))
                });
                landscape_move_n(&self.land, n, x, y, Movement::RandomStep, rng)
            }
        };
        let Some(mv) = decision else {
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
