//! The River Crossing world: generation, the step rules and text rendering.
//!
//! Everything here follows the rules in `docs/rc-task.md`. The default world is 20 x 20;
//! chapter 4's smaller worlds (side `N` in 4..=20, [`World::generate_sized`]) scale the
//! counts and columns as [`Shape`] describes, and at `N = 20` every formula gives the
//! constants below, so the 20 x 20 world is unchanged:
//! - a 20 x 20 grid indexed `(x, y)`, `x` = column (west to east), `y` = row, stored
//!   row-major (`y * 20 + x`);
//! - world `k` has a river of width `w = k` in the columns `14 .. 14 + w`;
//! - generation order: traps (7 draws, redrawn on water or the resource's cell, repeats
//!   allowed), stones (`17 + w`, uniform on grass with `x <= 14`), the resource at
//!   `(19 - (5 - w) / 2, 10)` (placed last), the start at `x = 0`, `y` uniform, redrawn
//!   until grass;
//! - one time step: move, act, then resource / trap / water / age (see [`World::step`]).
//!
//! In a small world column 0 can fill up with stones and traps; then one of its cells,
//! drawn uniformly, is cleared to grass before the start is drawn (never at 20 x 20 in
//! practice; the check draws nothing, so 20 x 20 worlds are unchanged).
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

/// Smallest world side.
pub const MIN_SIZE: usize = 4;

/// Where the resource's row is: `N / 2` *(default; 10 at N = 20, as in `docs/rc-task.md`)*
/// or `N / 2 - 1` (the chapter-4 author's code, 9 at N = 20).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResourceRow {
    #[default]
    Half,
    HalfMinusOne,
}

/// The world's side and the layout rules that follow from it (chapter 4):
/// - river from column `N/2 + (N/2 - 2)/2` (`N - 3` when `N/2 + 2 == N`, i.e. 1 at N = 4);
/// - traps: `max(1, floor(0.0175 N^2))` draws (none at N = 4 with width 3, as in the
///   author's code);
/// - stones: `floor(0.0425 N^2) + w`, on grass with `x <=` the river column;
/// - resource column `N - 1 - floor((N - 1 - (river + w)) / 2)` (division truncating
///   towards zero, as in C), row per [`ResourceRow`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Shape {
    n: usize,
    row: ResourceRow,
}

impl Default for Shape {
    fn default() -> Self {
        Shape {
            n: SIZE,
            row: ResourceRow::Half,
        }
    }
}

impl Shape {
    /// A world of side `n` (4..=20).
    pub fn new(n: usize, row: ResourceRow) -> Result<Shape, WorldError> {
        if !(MIN_SIZE..=SIZE).contains(&n) {
            return Err(WorldError::Size(n));
        }
        Ok(Shape { n, row })
    }
    /// Side length `N`.
    pub fn n(&self) -> usize {
        self.n
    }
    /// Resource-row rule.
    pub fn resource_row_rule(&self) -> ResourceRow {
        self.row
    }
    /// First water column.
    pub fn river_x(&self) -> usize {
        let n = self.n;
        if n / 2 + 2 == n {
            n - 3
        } else {
            n / 2 + (n / 2 - 2) / 2
        }
    }
    /// Trap draws for width `w`.
    pub fn trap_draws(&self, w: u8) -> usize {
        if self.n == 4 && w == 3 {
            return 0;
        }
        (self.n * self.n * 175 / 10_000).max(1)
    }
    /// Stones for width `w`.
    pub fn stones(&self, w: u8) -> usize {
        self.n * self.n * 425 / 10_000 + w as usize
    }
    /// Resource column for width `w`.
    pub fn resource_x(&self, w: u8) -> usize {
        let last = self.n as i64 - 1;
        let gap = (last - (self.river_x() as i64 + w as i64)) / 2; // truncates like C
        (last - gap) as usize
    }
    /// Resource row.
    pub fn resource_y(&self) -> usize {
        match self.row {
            ResourceRow::Half => self.n / 2,
            ResourceRow::HalfMinusOne => self.n / 2 - 1,
        }
    }
}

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
    #[error("world size {0} is out of range: set it to 4..=20")]
    Size(usize),
}

/// One RC world: the grid, its river width and the agent's start cell.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct World {
    cells: [Cell; CELLS],
    width: u8,
    start: (usize, usize),
    shape: Shape,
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
            shape: Shape::default(),
        }
    }

    /// An all-grass world of the given shape (cells outside `N x N` are never used).
    pub fn empty_sized(shape: Shape) -> World {
        World {
            shape,
            ..World::empty()
        }
    }

    /// Generates the world of river width `width` and shape `shape` from `seed`.
    pub fn generate_sized(seed: u64, width: u8, shape: Shape) -> Result<World, WorldError> {
        let mut world = World::empty_sized(shape);
        world.regenerate(seed, width)?;
        Ok(world)
    }

    /// The world's shape.
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// Side length `N` (20 unless built by [`World::generate_sized`]).
    pub fn n(&self) -> usize {
        self.shape.n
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
        let shape = self.shape;
        let n = shape.n;
        let w = width as usize;
        let river = shape.river_x();
        for y in 0..n {
            for x in river..(river + w).min(n) {
                self.cells[idx(x, y)] = Cell::Water;
            }
        }
        let res = idx(shape.resource_x(width), shape.resource_y());
        for _ in 0..shape.trap_draws(width) {
            loop {
                let x = rng.random_range(0..n);
                let y = rng.random_range(0..n);
                let i = idx(x, y);
                if self.cells[i] != Cell::Water && i != res {
                    self.cells[i] = Cell::Trap;
                    break;
                }
            }
        }
        for _ in 0..shape.stones(width) {
            loop {
                let x = rng.random_range(0..=river);
                let y = rng.random_range(0..n);
                let i = idx(x, y);
                if self.cells[i] == Cell::Grass {
                    self.cells[i] = Cell::Stone;
                    break;
                }
            }
        }
        self.cells[res] = Cell::Resource;
        if (0..n).all(|y| self.cells[idx(0, y)] != Cell::Grass) {
            // Only possible in small worlds (column 0 filled with stones and traps): the
            // start cell is cleared to grass. No draw is spent on the check.
            let y = rng.random_range(0..n);
            self.cells[idx(0, y)] = Cell::Grass;
        }
        loop {
            let y = rng.random_range(0..n);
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
        self.start = (x.min(self.shape.n - 1), y.min(self.shape.n - 1));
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

    /// Number of cells holding `kind` (inside the `N x N` world).
    pub fn count(&self, kind: Cell) -> usize {
        let n = self.shape.n;
        (0..n)
            .map(|y| {
                self.cells[y * SIZE..y * SIZE + n]
                    .iter()
                    .filter(|&&c| c == kind)
                    .count()
            })
            .sum()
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
        let n = self.shape.n as i32;
        if (0..n).contains(&nx) && (0..n).contains(&ny) {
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
        let n = self.shape.n;
        let mut s = String::with_capacity(n * (n + 1));
        for y in 0..n {
            for x in 0..n {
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
        if self.shape != Shape::default() {
            // Smaller worlds (and the other resource row) hash differently; 20 x 20 as before.
            bytes.extend([self.shape.n as u8, self.shape.row as u8]);
        }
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
    fn shape_at_twenty_gives_the_fixed_constants() {
        let s = Shape::default();
        assert_eq!(s.river_x(), RIVER_X);
        for w in 0..=3 {
            assert_eq!(s.trap_draws(w), TRAP_DRAWS);
            assert_eq!(s.stones(w), BASE_STONES + w as usize);
            assert_eq!(s.resource_x(w), resource_x(w));
        }
        assert_eq!(s.resource_y(), RESOURCE_Y);
    }

    #[test]
    fn small_shapes_follow_the_chapter_4_rules() {
        let s4 = Shape::new(4, ResourceRow::HalfMinusOne).unwrap();
        assert_eq!(s4.river_x(), 1);
        assert_eq!(s4.trap_draws(3), 0);
        assert_eq!(s4.trap_draws(2), 1);
        assert_eq!(s4.stones(0), 0);
        assert_eq!(s4.resource_x(3), 3);
        assert_eq!(s4.resource_y(), 1);
        let s10 = Shape::new(10, ResourceRow::Half).unwrap();
        assert_eq!(s10.river_x(), 6);
        assert_eq!(s10.trap_draws(0), 1);
        assert_eq!(s10.stones(1), 5);
        assert_eq!(s10.resource_x(0), 8);
        assert_eq!(Shape::new(3, ResourceRow::Half), Err(WorldError::Size(3)));
        assert_eq!(Shape::new(21, ResourceRow::Half), Err(WorldError::Size(21)));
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
