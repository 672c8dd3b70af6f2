//! Movement on an activity landscape.
//!
//! - [`static_move`]: move to the Moore neighbour with the highest activity if it is
//!   strictly higher than the agent's cell; ties go to the lowest `x`, then the lowest
//!   `y`. If no neighbour is higher the agent waits, unless nothing in its 5 x 5
//!   neighbourhood is higher either, in which case the world is failed as *stuck*.
//! - [`MovNet`]: 8 inputs (the 8 neighbours' activities in the order of
//!   [`Move::NEIGHBOURS`], divided by the largest absolute in-grid value so they lie in
//!   -1..1; an out-of-grid neighbour reads -1), a linear 8 x 8 layer (64 weights,
//!   `W[output][input]`, no bias; tanh is left out since it cannot change the argmax),
//!   argmax (lowest index on ties) picks the direction. It never waits and is never
//!   stuck; a move off the grid is ignored by the world.

use crate::rc::shunting::Landscape;
use crate::rc::world::{Move, SIZE};

/// Mov network weight count.
pub const MOV_WEIGHTS: usize = 64;

/// What static movement decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MoveDecision {
    Go(Move),
    Wait,
    Stuck,
}

/// Static movement (gradient ascent) from `(x, y)`.
pub fn static_move(land: &Landscape, x: usize, y: usize) -> MoveDecision {
    let here = land.get(x, y);
    let mut best: Option<(f32, usize, usize)> = None;
    for nx in x.saturating_sub(1)..=(x + 1).min(SIZE - 1) {
        for ny in y.saturating_sub(1)..=(y + 1).min(SIZE - 1) {
            if nx == x && ny == y {
                continue;
            }
            let v = land.get(nx, ny);
            if best.is_none_or(|(b, _, _)| v > b) {
                best = Some((v, nx, ny));
            }
        }
    }
    if let Some((v, nx, ny)) = best {
        if v > here {
            return MoveDecision::Go(Move::towards(x, y, nx, ny));
        }
    }
    for nx in x.saturating_sub(2)..=(x + 2).min(SIZE - 1) {
        for ny in y.saturating_sub(2)..=(y + 2).min(SIZE - 1) {
            if land.get(nx, ny) > here {
                return MoveDecision::Wait;
            }
        }
    }
    MoveDecision::Stuck
}

/// The Mov network.
#[derive(Debug, Clone, PartialEq)]
pub struct MovNet {
    w: [f32; MOV_WEIGHTS],
}

impl MovNet {
    /// Builds the network; `None` if `weights.len() != 64`.
    pub fn new(weights: &[f32]) -> Option<MovNet> {
        Some(MovNet {
            w: weights.try_into().ok()?,
        })
    }

    /// The normalised inputs at `(x, y)`.
    pub fn inputs(land: &Landscape, x: usize, y: usize) -> [f32; 8] {
        let mut v = [f32::NAN; 8];
        let mut scale = 0.0f32;
        for (k, m) in Move::NEIGHBOURS.iter().enumerate() {
            let (dx, dy) = m.delta();
            let nx = x as i32 + dx;
            let ny = y as i32 + dy;
            if (0..SIZE as i32).contains(&nx) && (0..SIZE as i32).contains(&ny) {
                let a = land.get(nx as usize, ny as usize);
                v[k] = a;
                scale = scale.max(a.abs());
            }
        }
        v.map(|a| {
            if a.is_nan() {
                -1.0
            } else if scale > 0.0 {
                a / scale
            } else {
                0.0
            }
        })
    }

    /// The chosen direction at `(x, y)`.
    pub fn choose(&self, land: &Landscape, x: usize, y: usize) -> Move {
        let input = MovNet::inputs(land, x, y);
        let mut best = (f32::NEG_INFINITY, 0);
        for (k, row) in self.w.chunks_exact(8).enumerate() {
            let s: f32 = row.iter().zip(&input).map(|(a, b)| a * b).sum();
            if s > best.0 {
                best = (s, k);
            }
        }
        Move::NEIGHBOURS[best.1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rc::shunting::SmModel;
    use crate::rc::world::CELLS;

    fn land_with(sources: &[(usize, usize, f32)], iters: u32) -> Landscape {
        let mut iota = [0.0; CELLS];
        for &(x, y, v) in sources {
            iota[y * SIZE + x] = v;
        }
        let mut l = Landscape::new();
        l.compute(&iota, &SmModel::Static, iters);
        l
    }

    #[test]
    fn climbs_towards_a_source() {
        let l = land_with(&[(10, 10, 1.0)], 50);
        assert_eq!(static_move(&l, 8, 10), MoveDecision::Go(Move::Right));
        assert_eq!(static_move(&l, 12, 12), MoveDecision::Go(Move::UpLeft));
    }

    #[test]
    fn ties_go_to_lowest_x_then_lowest_y() {
        // Two equal sources left and right of the agent: lowest x wins.
        let l = land_with(&[(4, 5, 1.0), (6, 5, 1.0)], 1);
        assert_eq!(static_move(&l, 5, 5), MoveDecision::Go(Move::Left));
        // Above and below: lowest y wins (up).
        let l = land_with(&[(5, 4, 1.0), (5, 6, 1.0)], 1);
        assert_eq!(static_move(&l, 5, 5), MoveDecision::Go(Move::Up));
    }

    #[test]
    fn waits_when_only_the_5x5_ring_is_higher_and_is_stuck_otherwise() {
        // After one iteration only the source itself is positive.
        let l = land_with(&[(7, 5, 1.0)], 1);
        assert_eq!(static_move(&l, 5, 5), MoveDecision::Wait);
        assert_eq!(static_move(&l, 4, 5), MoveDecision::Stuck);
        // A flat landscape: stuck.
        let l = land_with(&[], 50);
        assert_eq!(static_move(&l, 0, 0), MoveDecision::Stuck);
    }

    #[test]
    fn mov_net_takes_the_argmax_and_reads_walls_as_minus_one() {
        let l = land_with(&[(10, 10, 1.0)], 50);
        // Output k = input k (identity): the highest neighbour wins.
        let mut w = [0.0f32; 64];
        for k in 0..8 {
            w[k * 8 + k] = 1.0;
        }
        let net = MovNet::new(&w).unwrap();
        assert_eq!(net.choose(&l, 8, 10), Move::Right);
        let inp = MovNet::inputs(&l, 0, 0);
        // Down-left, left, up-left, up and up-right are off the grid at (0, 0).
        assert_eq!(inp[0], -1.0);
        assert_eq!(inp[3], -1.0);
        assert!(inp.iter().all(|v| (-1.0..=1.0).contains(v)));
    }
}
