//! PNG pictures: a world with an agent's path, activity landscapes as heatmaps beside
//! the world (thesis Figures 3.1 and 5.5), and the landscape's growth over iterations
//! (Figure 3.4).
//!
//! Heatmap colours: activity `v > 0` runs black -> red -> yellow -> white on a log
//! scale, `t = ln(1 + v / 1e-3) / ln(1 + 15 / 1e-3)` (the landscape spans many orders of
//! magnitude below the cap 15); `v < 0` is blue with intensity `min(-v, 1)`; 0 is black.
//! Panels are separated by an 8-pixel white gap. Files are written to a temporary file
//! in the same folder and renamed.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::rc::agents::ModularAgent;
use crate::rc::shunting::{Landscape, CAP};
use crate::rc::world::{AgentState, World, AGENT_CARRYING_RGB, AGENT_RGB, CELLS, SIZE};

/// Gap between panels, in pixels.
pub const GAP: u32 = 8;

/// Errors of picture output.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("cannot write {path}: {message}")]
    Write { path: String, message: String },
}

/// The world (cells `cell_px` wide), the agent's `path` as dots, the agent at `agent`.
pub fn world_image(
    world: &World,
    agent: Option<&AgentState>,
    path: &[(usize, usize)],
    cell_px: u32,
) -> RgbImage {
    let n = world.n();
    let side = n as u32 * cell_px;
    let mut img = RgbImage::new(side, side);
    for y in 0..n {
        for x in 0..n {
            fill_cell(&mut img, x, y, cell_px, world.get(x, y).rgb(), 0);
        }
    }
    let inset = cell_px / 3;
    for &(x, y) in path {
        fill_cell(&mut img, x, y, cell_px, [255, 255, 255], inset);
    }
    if let Some(a) = agent {
        let c = if a.carrying {
            AGENT_CARRYING_RGB
        } else {
            AGENT_RGB
        };
        fill_cell(&mut img, a.x, a.y, cell_px, c, 0);
    }
    img
}

fn fill_cell(img: &mut RgbImage, x: usize, y: usize, cell_px: u32, rgb: [u8; 3], inset: u32) {
    let x0 = x as u32 * cell_px;
    let y0 = y as u32 * cell_px;
    for py in inset..cell_px.saturating_sub(inset) {
        for px in inset..cell_px.saturating_sub(inset) {
            img.put_pixel(x0 + px, y0 + py, Rgb(rgb));
        }
    }
}

/// Heatmap colour of an activity.
pub fn heat(v: f32) -> [u8; 3] {
    if v < 0.0 {
        let b = (v.abs().min(1.0) * 255.0) as u8;
        return [0, 0, b.max(60)];
    }
    if v == 0.0 {
        return [0, 0, 0];
    }
    let t = ((1.0 + v / 1e-3).ln() / (1.0 + CAP / 1e-3).ln()).clamp(0.0, 1.0);
    let r = (t * 3.0).min(1.0);
    let g = (t * 3.0 - 1.0).clamp(0.0, 1.0);
    let b = (t * 3.0 - 2.0).clamp(0.0, 1.0);
    [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8]
}

/// A landscape as a heatmap.
pub fn heatmap_image(values: &[f32; CELLS], cell_px: u32) -> RgbImage {
    let side = SIZE as u32 * cell_px;
    let mut img = RgbImage::new(side, side);
    for y in 0..SIZE {
        for x in 0..SIZE {
            fill_cell(&mut img, x, y, cell_px, heat(values[y * SIZE + x]), 0);
        }
    }
    img
}

/// An `n x n` landscape (row-major `y * n + x`) as a heatmap.
pub fn heatmap_n(values: &[f64], n: usize, cell_px: u32) -> RgbImage {
    let side = n as u32 * cell_px;
    let mut img = RgbImage::new(side, side);
    for y in 0..n {
        for x in 0..n {
            fill_cell(&mut img, x, y, cell_px, heat(values[y * n + x] as f32), 0);
        }
    }
    img
}

/// A signed weight as a colour: red positive, blue negative, black 0 (`scale` = full).
pub fn signed_colour(w: f64, scale: f64) -> [u8; 3] {
    let t = (w.abs() / scale).clamp(0.0, 1.0);
    let v = (t * 255.0) as u8;
    if w > 0.0 {
        [v, 0, 0]
    } else {
        [0, v / 2, v]
    }
}

/// A HyperNEAT substrate's weights: an `n x n` grid of blocks, block `(x2, y2)` showing
/// the incoming weights of output cell `(x2, y2)` from every input cell, arranged as the
/// input sheet; `weight(i, o)` with cells row-major. One pixel per weight times `px`.
pub fn substrate_image(
    n: usize,
    weight: impl Fn(usize, usize) -> f64,
    scale: f64,
    px: u32,
) -> RgbImage {
    let block = n as u32 * px + 1;
    let side = n as u32 * block;
    let mut img = RgbImage::from_pixel(side, side, Rgb([255, 255, 255]));
    for o in 0..n * n {
        let (bx, by) = ((o % n) as u32 * block, (o / n) as u32 * block);
        for i in 0..n * n {
            let c = signed_colour(weight(i, o), scale);
            let (x0, y0) = (bx + (i % n) as u32 * px, by + (i / n) as u32 * px);
            for dy in 0..px {
                for dx in 0..px {
                    img.put_pixel(x0 + dx, y0 + dy, Rgb(c));
                }
            }
        }
    }
    img
}

/// Panels side by side with a white gap.
pub fn hstack(panels: &[RgbImage]) -> RgbImage {
    let h = panels.iter().map(|p| p.height()).max().unwrap_or(0);
    let w: u32 =
        panels.iter().map(|p| p.width()).sum::<u32>() + GAP * panels.len().saturating_sub(1) as u32;
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let mut x0 = 0;
    for p in panels {
        for (x, y, px) in p.enumerate_pixels() {
            img.put_pixel(x0 + x, y, *px);
        }
        x0 += p.width() + GAP;
    }
    img
}

/// Figure 3.1 / 5.5: the world with the path beside the agent's landscape at `state`.
pub fn landscape_picture(
    agent: &mut ModularAgent,
    world: &World,
    state: &AgentState,
    path: &[(usize, usize)],
    cell_px: u32,
) -> RgbImage {
    let w = world_image(world, Some(state), path, cell_px);
    let land = agent.landscape(world, state);
    let h = heatmap_image(land.values(), cell_px);
    hstack(&[w, h])
}

/// Figure 3.4: the landscape after each number of `iterations`, beside the world.
pub fn growth_picture(
    agent: &ModularAgent,
    world: &World,
    state: &AgentState,
    iterations: &[u32],
    cell_px: u32,
) -> RgbImage {
    let iota = agent.iota_grid(world, state);
    let mut panels = vec![world_image(world, Some(state), &[], cell_px)];
    let mut land = Landscape::new();
    for &n in iterations {
        land.compute(&iota, agent.sm_model(), n);
        panels.push(heatmap_image(land.values(), cell_px));
    }
    hstack(&panels)
}

/// Writes `img` as PNG through a temporary file and a rename.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<(), RenderError> {
    let err = |m: String| RenderError::Write {
        path: path.display().to_string(),
        message: m,
    };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    img.save_with_format(&tmp, image::ImageFormat::Png)
        .map_err(|e| err(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heat_is_monotone_and_signed() {
        assert_eq!(heat(0.0), [0, 0, 0]);
        assert_eq!(heat(15.0), [255, 255, 255]);
        assert!(heat(-1.0)[2] == 255 && heat(-1.0)[0] == 0);
        let a = heat(0.01);
        let b = heat(1.0);
        assert!(a.iter().map(|&v| v as u32).sum::<u32>() < b.iter().map(|&v| v as u32).sum());
    }

    #[test]
    fn world_image_shows_the_cells_and_the_agent() {
        let mut w = World::empty();
        w.set(3, 4, crate::rc::world::Cell::Trap);
        let s = AgentState {
            x: 0,
            y: 0,
            carrying: true,
            age: 0,
        };
        let img = world_image(&w, Some(&s), &[], 5);
        assert_eq!(img.dimensions(), (100, 100));
        assert_eq!(img.get_pixel(3 * 5 + 2, 4 * 5 + 2).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(2, 2).0, AGENT_CARRYING_RGB);
        let two = hstack(&[img.clone(), img]);
        assert_eq!(two.width(), 200 + GAP);
    }
}
