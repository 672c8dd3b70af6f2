//! Activity landscapes: the Shunting Model (Static SM) and the ConvNet-SM.
//!
//! Both iterate synchronously on the 20 x 20 grid from `x = 0`, with zero padding
//! (out-of-grid neighbours count 0) and the cap `15`:
//! - Static SM: `x_i <- min(I_i + 1/8 * sum_{j in Moore(i)} max(x_j, 0), 15)`; a cell with
//!   a negative iota stays at its iota.
//! - ConvNet-SM: `p <- min(I + conv3x3(max(p, 0), h), 15)` with an evolved kernel `h`
//!   (9 weights); nothing is pinned. `h[(dx + 1) * 3 + (dy + 1)]` weights the neighbour at
//!   `(x + dx, y + dy)` (a cross-correlation, as in convnets), so `h[4]` is the centre.
//!   The spec does not fix the order of the 9 weights; this is the authors' (WatchJolley/
//!   rivercrossing, `CNN_filter`: `weights[x][y]` filled `x`-major, read as
//!   `getWeight(fx + 1, fy + 1)` for the offset `(fx, fy)`). Genome files of version 1
//!   stored `h[(dy + 1) * 3 + (dx + 1)]` and are converted on load.
//!
//! [`Landscape`] owns its buffers; [`Landscape::compute`] allocates nothing.

use crate::rc::world::{CELLS, SIZE};

/// Activity cap.
pub const CAP: f32 = 15.0;
/// Default iteration count.
pub const DEFAULT_ITERATIONS: u32 = 50;
/// ConvNet-SM kernel size (3 x 3).
pub const KERNEL_WEIGHTS: usize = 9;
/// The Static SM as a kernel: 1/8 on the 8 neighbours, 0 at the centre.
pub const STATIC_KERNEL: [f32; 9] = [
    0.125, 0.125, 0.125, //
    0.125, 0.0, 0.125, //
    0.125, 0.125, 0.125,
];

const P: usize = SIZE + 2;

/// `t[r * 3 + c] = h[c * 3 + r]`: swaps the `x`-major and `y`-major orders of a 3 x 3
/// kernel (its own inverse).
pub fn transpose3(h: &[f32; KERNEL_WEIGHTS]) -> [f32; KERNEL_WEIGHTS] {
    let mut t = [0.0; KERNEL_WEIGHTS];
    for r in 0..3 {
        for c in 0..3 {
            t[r * 3 + c] = h[c * 3 + r];
        }
    }
    t
}

/// Which landscape model to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SmModel {
    /// The Shunting Model (fixed 1/8 weights, negative cells pinned).
    Static,
    /// The recurrent convolution with an evolved kernel.
    Cnn([f32; KERNEL_WEIGHTS]),
}

impl SmModel {
    /// The kernel row-major (`k[(dy + 1) * 3 + (dx + 1)]`, as [`Landscape::compute`]
    /// reads it) and whether negative cells are pinned.
    fn kernel_and_pin(&self) -> ([f32; 9], bool) {
        match self {
            SmModel::Static => (STATIC_KERNEL, true),
            SmModel::Cnn(h) => (transpose3(h), false),
        }
    }
}

/// An activity landscape with its preallocated buffers.
#[derive(Debug, Clone)]
pub struct Landscape {
    values: [f32; CELLS],
    padded: [f32; P * P],
    largest: f32,
}

impl Default for Landscape {
    fn default() -> Self {
        Landscape::new()
    }
}

impl Landscape {
    /// An all-zero landscape.
    pub fn new() -> Landscape {
        Landscape {
            values: [0.0; CELLS],
            padded: [0.0; P * P],
            largest: 0.0,
        }
    }

    /// The activities, row-major.
    pub fn values(&self) -> &[f32; CELLS] {
        &self.values
    }

    /// Activity at `(x, y)`.
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.values[y * SIZE + x]
    }

    /// The largest activity of the last [`Landscape::compute`], over all its iterations
    /// and at least 0: the Mov network's divisor (the authors' `largestActivity`).
    pub fn largest(&self) -> f32 {
        self.largest
    }

    /// Runs `iterations` synchronous updates of `model` from zero on the iota grid.
    pub fn compute(&mut self, iota: &[f32; CELLS], model: &SmModel, iterations: u32) {
        self.values = [0.0; CELLS];
        self.iterate(iota, model, iterations);
    }

    /// Runs `iterations` synchronous updates of `model` from the current activities
    /// (the previous landscape) instead of from zero: the ConvNet-SM of the authors'
    /// code, whose `CNN_output` is never reset (see [`crate::rc::agents::CnnStart`]).
    pub fn iterate(&mut self, iota: &[f32; CELLS], model: &SmModel, iterations: u32) {
        let (h, pin) = model.kernel_and_pin();
        self.padded = [0.0; P * P];
        let mut largest = 0.0f32;
        for _ in 0..iterations {
            // padded holds max(x, 0) of the previous iterate, zero border.
            for y in 0..SIZE {
                let row = &mut self.padded[(y + 1) * P + 1..(y + 1) * P + 1 + SIZE];
                for (p, &v) in row.iter_mut().zip(&self.values[y * SIZE..(y + 1) * SIZE]) {
                    *p = v.max(0.0);
                }
            }
            for y in 0..SIZE {
                let r0 = &self.padded[y * P..y * P + P];
                let r1 = &self.padded[(y + 1) * P..(y + 1) * P + P];
                let r2 = &self.padded[(y + 2) * P..(y + 2) * P + P];
                for x in 0..SIZE {
                    let i = y * SIZE + x;
                    let io = iota[i];
                    if pin && io < 0.0 {
                        self.values[i] = io;
                        continue;
                    }
                    let s = h[0] * r0[x]
                        + h[1] * r0[x + 1]
                        + h[2] * r0[x + 2]
                        + h[3] * r1[x]
                        + h[4] * r1[x + 1]
                        + h[5] * r1[x + 2]
                        + h[6] * r2[x]
                        + h[7] * r2[x + 1]
                        + h[8] * r2[x + 2];
                    let v = (io + s).min(CAP);
                    // Pinned cells are negative and cannot raise `largest` (>= 0).
                    largest = largest.max(v);
                    self.values[i] = v;
                }
            }
        }
        self.largest = largest;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_single_source_spreads_one_cell_per_iteration() {
        let mut iota = [0.0; CELLS];
        iota[10 * SIZE + 10] = 1.0;
        let mut l = Landscape::new();
        l.compute(&iota, &SmModel::Static, 1);
        assert_eq!(l.get(10, 10), 1.0);
        assert_eq!(l.get(11, 10), 0.0);
        l.compute(&iota, &SmModel::Static, 2);
        assert_eq!(l.get(11, 11), 0.125);
        assert_eq!(l.get(12, 10), 0.0);
    }

    #[test]
    fn negative_cells_are_pinned_in_static_sm_and_never_spread() {
        let mut iota = [0.0; CELLS];
        iota[5 * SIZE + 5] = -1.0;
        iota[5 * SIZE + 7] = 1.0;
        let mut l = Landscape::new();
        l.compute(&iota, &SmModel::Static, 50);
        assert_eq!(l.get(5, 5), -1.0);
        assert!(l.get(4, 5) > 0.0, "positive activity flows around the trap");
        let mut neg_only = [0.0; CELLS];
        neg_only[0] = -1.0;
        l.compute(&neg_only, &SmModel::Static, 50);
        assert!(l.values()[1..].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn the_kernel_is_x_major() {
        // Only h[(dx + 1) * 3 + (dy + 1)] = h[5] (dx = 0, dy = +1): a cell reads the
        // neighbour below it, so a source's activity appears in the cell above.
        let mut h = [0.0f32; 9];
        h[5] = 1.0;
        let mut iota = [0.0; CELLS];
        iota[10 * SIZE + 10] = 1.0;
        let mut l = Landscape::new();
        l.compute(&iota, &SmModel::Cnn(h), 2);
        assert_eq!(l.get(10, 9), 1.0);
        assert_eq!(l.get(11, 10), 0.0);
        assert_eq!(l.get(10, 11), 0.0);
        assert_eq!(transpose3(&transpose3(&h)), h);
    }

    #[test]
    fn iterate_continues_from_the_previous_landscape() {
        let mut iota = [0.0; CELLS];
        iota[3 * SIZE + 3] = 1.0;
        let h = [0.1, 0.2, 0.1, 0.2, 0.3, 0.2, 0.1, 0.2, 0.1];
        let mut a = Landscape::new();
        a.compute(&iota, &SmModel::Cnn(h), 7);
        a.iterate(&iota, &SmModel::Cnn(h), 5);
        let mut b = Landscape::new();
        b.compute(&iota, &SmModel::Cnn(h), 12);
        assert_eq!(a.values(), b.values());
        // From a stale landscape the result differs from a fresh one.
        let mut moved = [0.0; CELLS];
        moved[15 * SIZE + 15] = 1.0;
        a.iterate(&moved, &SmModel::Cnn(h), 5);
        b.compute(&moved, &SmModel::Cnn(h), 5);
        assert!(a.get(3, 3) > 0.0 && b.get(3, 3) == 0.0);
    }

    #[test]
    fn the_cap_binds_at_15() {
        let iota = [1.0; CELLS];
        let mut l = Landscape::new();
        l.compute(&iota, &SmModel::Static, 50);
        assert!(l.values().iter().all(|&v| v <= CAP));
        assert_eq!(l.get(10, 10), CAP);
    }
}
