//! The River Crossing world: generation, the step rules and text rendering.
//!
//! Everything here follows the rules in `docs/rc-task.md`:
//! - a 20 x 20 grid indexed `(x, y)`, `x` = column (west to east), `y` = row, stored
//!   row-major (`y * 20 + x`);
//! - world `k` has a river of width `w = k` in the columns `14 .. 14 + w`;
//! - generation order: traps (7 draws, redrawn on water or the resource's cell, repeats
//!   allowed), stones (`17 + w`, uniform on grass with `x <= 14`), the resource at
//!   `(19 - (5 - w) / 2, 10)` (placed last), the start at `x = 0`, `y` uniform, redrawn
//!   until grass;
//! - one time step: move, act, then resource / trap / water / age (see [`World::step`]).
//!
//! # Seeds
//! A world is a pure function of `(world seed, w)`: [`World::generate`] seeds a
//! `Xoshiro256PlusPlus` with `seed_from_u64(world_seed)` and draws every position from it
//! with `random_range`. A run's four world seeds come from its run seed through
//! [`world_seed`] = `derive_seed(run_seed, &[WORLD_TAG, k])`, where [`derive_seed`] is a
//! SplitMix64 chain: `h = mix64(seed)`, then `h = mix64(h ^ x)` for each `x`.

use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

/// Grid side length.
pub const SIZE: usize = 20;
/// Number of cells.
pub const CELLS: usize = SIZE * SIZE;
/// Widest river (world 3).
pub const MAX_WIDTH: u8 = 3;
/// First water column.
pub const RIVER_X: usize = 14;
/// Number of trap draws: `floor(400 * 0.0175)`.
pub const TRAP_DRAWS: usize = 7;
/// Stones on the agent's bank before the river width is added: `floor(400 * 0.0425)`.
pub const BASE_STONES: usize = 17;
/// Row of the resource.
pub const RESOURCE_Y: usize = 10;
/// Default `step_limit` (the spec's *(default)*).
pub const DEFAULT_STEP_LIMIT: u32 = 100;
/// Worlds per run (widths 0, 1, 2, 3).
pub const WORLDS_PER_RUN: usize = 4;

/// Tag mixed into a run seed to get its world seeds.
const WORLD_TAG: u64 = 0x5743_574F_524C_4400; // "WCWORLD"

/// What a cell holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum Cell {
    Grass = 0,
    Resource = 1,
    Stone = 2,
    Water = 3,
    Trap = 4,
}

impl Cell {
    /// All kinds, in index order (the Object DN's input order).
    pub const ALL: [Cell; 5] = [
        Cell::Grass,
        Cell::Resource,
        Cell::Stone,
        Cell::Water,
        Cell::Trap,
    ];

    /// Index 0..5 (grass, resource, stone, water, trap).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The spec's colour (R, G, B).
    pub fn rgb(self) -> [u8; 3] {
        match self {
            Cell::Grass => [0, 0, 0],
            Cell::Resource => [255, 255, 0],
            Cell::Stone => [128, 128, 128],
            Cell::Water => [0, 128, 255],
            Cell::Trap => [255, 0, 0],
        }
    }

    /// One character for text rendering.
    pub fn glyph(self) -> char {
        match self {
            Cell::Grass => '.',
            Cell::Resource => 'R',
            Cell::Stone => 'o',
            Cell::Water => '~',
            Cell::Trap => 'X',
        }
    }
}

/// The agent's colour (R, G, B).
pub const AGENT_RGB: [u8; 3] = [255, 0, 102];
/// The agent's colour while it carries a stone.
pub const AGENT_CARRYING_RGB: [u8; 3] = [102, 0, 255];

/// One of the 9 moves, numbered as the pixel task's `a % 9` (down = `y + 1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Move {
    Stay = 0,
    DownLeft = 1,
    Down = 2,
    DownRight = 3,
    Left = 4,
    Right = 5,
    UpLeft = 6,
    Up = 7,
    UpRight = 8,
}

impl Move {
    /// All moves in index order.
    pub const ALL: [Move; 9] = [
        Move::Stay,
        Move::DownLeft,
        Move::Down,
        Move::DownRight,
        Move::Left,
        Move::Right,
        Move::UpLeft,
        Move::Up,
        Move::UpRight,
    ];
    /// The 8 real moves (Moore neighbours) in index order (1..=8).
    pub const NEIGHBOURS: [Move; 8] = [
        Move::DownLeft,
        Move::Down,
        Move::DownRight,
        Move::Left,
        Move::Right,
        Move::UpLeft,
        Move::Up,
        Move::UpRight,
    ];

    /// The move numbered `i % 9`.
    pub fn from_index(i: usize) -> Move {
        Move::ALL[i % 9]
    }

    /// `(dx, dy)` of the move.
    pub fn delta(self) -> (i32, i32) {
        match self {
            Move::Stay => (0, 0),
            Move::DownLeft => (-1, 1),
            Move::Down => (0, 1),
            Move::DownRight => (1, 1),
            Move::Left => (-1, 0),
            Move::Right => (1, 0),
            Move::UpLeft => (-1, -1),
            Move::Up => (0, -1),
            Move::UpRight => (1, -1),
        }
    }

    /// The move from `(x, y)` to the neighbour `(nx, ny)` (or `Stay`).
    pub fn towards(x: usize, y: usize, nx: usize, ny: usize) -> Move {
        let dx = (nx as i32 - x as i32).signum();
        let dy = (ny as i32 - y as i32).signum();
        Move::ALL
            .iter()
            .copied()
            .find(|m| m.delta() == (dx, dy))
            .unwrap_or(Move::Stay)
    }
}

/// Why a world was failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Death {
    Trap,
    Water,
    Age,
    Stuck,
}

/// Result of one time step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepOutcome {
    /// The world goes on.
    Continue,
    /// The agent reached the resource.
    Completed,
    /// The world is failed.
    Died(Death),
}

/// The agent's own state inside one world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct AgentState {
    pub x: usize,
    pub y: usize,
    pub carrying: bool,
    /// Time steps survived in this world (see [`World::step`]).
    pub age: u32,
}

/// Errors of world construction.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum WorldError {
    #[error("river width {0} is out of range: expected 0..=3")]
    Width(u8),
}

/// One RC world: the grid, its river width and the agent's start cell.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct World {
    cells: [Cell; CELLS],
    width: u8,
    start: (usize, usize),
}

/// The RC Task's seed derivation ([`crate::seed::derive_chain`]).
pub use crate::seed::derive_chain as derive_seed;

/// Seed of world `k` (0..4) of the run with seed `run_seed`.
pub fn world_seed(run_seed: u64, k: usize) -> u64 {
    derive_seed(run_seed, &[WORLD_TAG, k as u64])
}

/// Index of `(x, y)`.
#[inline]
pub fn idx(x: usize, y: usize) -> usize {
    y * SIZE + x
}

/// Resource column for river width `w`: `19 - floor((5 - w) / 2)`.
pub fn resource_x(w: u8) -> usize {
    19 - (5 - w as usize) / 2
}

impl World {
    /// An all-grass world with no river and the start at `(0, 0)` (for tests and tools).
    pub fn empty() -> World {
        World {
            cells: [Cell::Grass; CELLS],
            width: 0,
            start: (0, 0),
        }
    }

    /// Generates the world of river width `width` from `seed` (a pure function).
    pub fn generate(seed: u64, width: u8) -> Result<World, WorldError> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        World::generate_with(&mut rng, width)
    }

    /// Generates a world drawing every position from `rng`.
    pub fn generate_with<R: Rng + ?Sized>(rng: &mut R, width: u8) -> Result<World, WorldError> {
        let mut world = World::empty();
        world.regenerate_with(rng, width)?;
        Ok(world)
    }

    /// Regenerates this world in place (no allocation) from `seed`.
    pub fn regenerate(&mut self, seed: u64, width: u8) -> Result<(), WorldError> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        self.regenerate_with(&mut rng, width)
    }

    /// Regenerates this world in place drawing from `rng`.
    pub fn regenerate_with<R: Rng + ?Sized>(
        &mut self,
        rng: &mut R,
        width: u8,
    ) -> Result<(), WorldError> {
        if width > MAX_WIDTH {
            return Err(WorldError::Width(width));
        }
        self.width = width;
        self.cells = [Cell::Grass; CELLS];
        let w = width as usize;
        for y in 0..SIZE {
            for x in RIVER_X..RIVER_X + w {
                self.cells[idx(x, y)] = Cell::Water;
            }
        }
        let res = idx(resource_x(width), RESOURCE_Y);
        for _ in 0..TRAP_DRAWS {
            loop {
                let x = rng.random_range(0..SIZE);
                let y = rng.random_range(0..SIZE);
                let i = idx(x, y);
                if self.cells[i] != Cell::Water && i != res {
                    self.cells[i] = Cell::Trap;
                    break;
                }
            }
        }
        for _ in 0..BASE_STONES + w {
            loop {
                let x = rng.random_range(0..=RIVER_X);
                let y = rng.random_range(0..SIZE);
                let i = idx(x, y);
                if self.cells[i] == Cell::Grass {
                    self.cells[i] = Cell::Stone;
                    break;
                }
            }
        }
        self.cells[res] = Cell::Resource;
        loop {
            let y = rng.random_range(0..SIZE);
            if self.cells[idx(0, y)] == Cell::Grass {
                self.start = (0, y);
                break;
            }
        }
        Ok(())
    }

    /// River width.
    pub fn width(&self) -> u8 {
        self.width
    }

    /// The start cell `(x, y)`.
    pub fn start(&self) -> (usize, usize) {
        self.start
    }

    /// Sets the start cell (tools and tests).
    pub fn set_start(&mut self, x: usize, y: usize) {
        self.start = (x.min(SIZE - 1), y.min(SIZE - 1));
    }

    /// The agent's state at the start of this world.
    pub fn start_state(&self) -> AgentState {
        AgentState {
            x: self.start.0,
            y: self.start.1,
            carrying: false,
            age: 0,
        }
    }

    /// The cell at `(x, y)` (`x`, `y` < 20).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> Cell {
        self.cells[idx(x, y)]
    }

    /// Sets the cell at `(x, y)` (tools and tests).
    pub fn set(&mut self, x: usize, y: usize, cell: Cell) {
        self.cells[idx(x, y)] = cell;
    }

    /// All cells, row-major.
    pub fn cells(&self) -> &[Cell; CELLS] {
        &self.cells
    }

    /// Number of cells holding `kind`.
    pub fn count(&self, kind: Cell) -> usize {
        self.cells.iter().filter(|&&c| c == kind).count()
    }

    /// The resource's position, if there is one.
    pub fn resource(&self) -> Option<(usize, usize)> {
        self.cells
            .iter()
            .position(|&c| c == Cell::Resource)
            .map(|i| (i % SIZE, i / SIZE))
    }

    /// Plays one time step:
    /// 1. move (a move off the grid is ignored);
    /// 2. if `act`: on a stone and not carrying, pick it up (the cell becomes grass); on
    ///    water and carrying, put the stone down (the cell becomes grass, the agent
    ///    survives); otherwise nothing;
    /// 3. on the resource -> [`StepOutcome::Completed`] (the age is not incremented by
    ///    the completing step); on a trap or water -> death; then `age += 1`, and
    ///    `age >= step_limit` -> death by age.
    pub fn step(
        &mut self,
        state: &mut AgentState,
        mv: Move,
        act: bool,
        step_limit: u32,
    ) -> StepOutcome {
        let (dx, dy) = mv.delta();
        let nx = state.x as i32 + dx;
        let ny = state.y as i32 + dy;
        if (0..SIZE as i32).contains(&nx) && (0..SIZE as i32).contains(&ny) {
            state.x = nx as usize;
            state.y = ny as usize;
        }
        let i = idx(state.x, state.y);
        if act {
            match self.cells[i] {
                Cell::Stone if !state.carrying => {
                    self.cells[i] = Cell::Grass;
                    state.carrying = true;
                }
                Cell::Water if state.carrying => {
                    self.cells[i] = Cell::Grass;
                    state.carrying = false;
                }
                _ => {}
            }
        }
        match self.cells[i] {
            Cell::Resource => return StepOutcome::Completed,
            Cell::Trap => return StepOutcome::Died(Death::Trap),
            Cell::Water => return StepOutcome::Died(Death::Water),
            _ => {}
        }
        state.age += 1;
        if state.age >= step_limit {
            return StepOutcome::Died(Death::Age);
        }
        StepOutcome::Continue
    }

    /// Text rendering: one line per row, `.` grass, `R` resource, `o` stone, `~` water,
    /// `X` trap, `@` the agent (`&` while carrying).
    pub fn render_text(&self, agent: Option<&AgentState>) -> String {
        let mut s = String::with_capacity(CELLS + SIZE);
        for y in 0..SIZE {
            for x in 0..SIZE {
                let c = match agent {
                    Some(a) if a.x == x && a.y == y => {
                        if a.carrying {
                            '&'
                        } else {
                            '@'
                        }
                    }
                    _ => self.get(x, y).glyph(),
                };
                s.push(c);
            }
            s.push('\n');
        }
        s
    }

    /// A stable 64-bit hash of the world (cells, width, start): FNV-1a.
    pub fn fingerprint(&self) -> u64 {
        let mut bytes: Vec<u8> = self.cells.iter().map(|&c| c as u8).collect();
        bytes.extend([self.width, self.start.0 as u8, self.start.1 as u8]);
        crate::seed::fnv1a(&bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resource_column_follows_the_spec() {
        assert_eq!(resource_x(0), 17);
        assert_eq!(resource_x(1), 17);
        assert_eq!(resource_x(2), 18);
        assert_eq!(resource_x(3), 18);
    }

    #[test]
    fn same_seed_same_world_and_width_is_checked() {
        let a = World::generate(42, 3).unwrap();
        let b = World::generate(42, 3).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, World::generate(43, 3).unwrap());
        assert_eq!(World::generate(1, 4), Err(WorldError::Width(4)));
    }

    #[test]
    fn moves_off_grid_are_ignored() {
        let mut w = World::empty();
        let mut s = w.start_state();
        assert_eq!(
            w.step(&mut s, Move::UpLeft, false, 100),
            StepOutcome::Continue
        );
        assert_eq!((s.x, s.y, s.age), (0, 0, 1));
        assert_eq!(
            w.step(&mut s, Move::DownRight, false, 100),
            StepOutcome::Continue
        );
        assert_eq!((s.x, s.y), (1, 1));
    }

    #[test]
    fn move_towards_is_the_inverse_of_delta() {
        for m in Move::ALL {
            let (dx, dy) = m.delta();
            let (x, y) = ((5 + dx) as usize, (5 + dy) as usize);
            assert_eq!(Move::towards(5, 5, x, y), m);
        }
    }

    #[test]
    fn derive_seed_depends_on_every_part() {
        let a = derive_seed(1, &[2, 3]);
        assert_ne!(a, derive_seed(1, &[3, 2]));
        assert_ne!(a, derive_seed(2, &[2, 3]));
        assert_eq!(a, derive_seed(1, &[2, 3]));
    }
}
