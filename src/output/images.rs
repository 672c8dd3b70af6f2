//! Picture helpers for videos and activation maps, without a font library.
//!
//! - [`write_gif`]: RGB frames to an endlessly looping GIF (each frame quantised to its
//!   own 256-colour palette by `gif::Frame::from_rgb_speed`).
//! - [`grid_png`]: float tiles (e.g. feature maps) to one greyscale PNG grid. Each tile
//!   is normalised on its own: its minimum maps to 0 and its maximum to 255. A constant
//!   tile is drawn mid-grey (128), so "no variation" is not mistaken for "all low".
//!   Non-finite values are ignored for the min/max and drawn magenta. Tiles sit at the
//!   top-left of equal cells (the largest tile's size times `scale`), with 1-pixel white
//!   separators between cells and optional row labels in a left margin.
//! - [`draw_text_5x7`]: a built-in 5 x 7 bitmap font (digits, A–Z with lower case drawn
//!   as upper case, and ` .,:;-+%/()=!?_#*<>'`) to draw e.g. a score on a frame.
//!
//! All files are written through [`super::write_new`]: never over an existing file.

use std::path::Path;

use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder};

use super::{write_new, FileError};

/// One RGB video frame, rows top to bottom, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbFrame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

/// One greyscale tile of float values, rows top to bottom.
#[derive(Debug, Clone, PartialEq)]
pub struct Tile {
    /// Width in values.
    pub width: u32,
    /// Height in values.
    pub height: u32,
    /// `width * height` values.
    pub values: Vec<f32>,
}

fn image_err(path: &Path, msg: impl Into<String>) -> FileError {
    FileError::Encode {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

/// Encodes an RGB buffer as PNG bytes.
pub fn encode_png_rgb(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    PngEncoder::new(&mut out)
        .write_image(rgb, width, height, ExtendedColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    Ok(out)
}

/// Writes `frames` as a looping GIF with `delay_cs` hundredths of a second per frame.
///
/// All frames must have the same size (at most 65535 x 65535) and `width * height * 3`
/// bytes; there must be at least one.
pub fn write_gif(path: &Path, frames: &[RgbFrame], delay_cs: u16) -> Result<(), FileError> {
    let first = frames
        .first()
        .ok_or_else(|| image_err(path, "no frames to write"))?;
    let (w, h) = (first.width, first.height);
    let (w16, h16) = match (u16::try_from(w), u16::try_from(h)) {
        (Ok(a), Ok(b)) if a > 0 && b > 0 => (a, b),
        _ => {
            return Err(image_err(
                path,
                format!("GIF frames must be 1..=65535 pixels wide and high, got {w} x {h}"),
            ))
        }
    };
    let mut bytes = Vec::new();
    {
        let gif_err = |e: gif::EncodingError| image_err(path, format!("GIF encoding: {e}"));
        let mut enc = gif::Encoder::new(&mut bytes, w16, h16, &[]).map_err(gif_err)?;
        enc.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
        for (i, f) in frames.iter().enumerate() {
            if (f.width, f.height) != (w, h) {
                return Err(image_err(
                    path,
                    format!(
                        "frame {i} is {} x {}, frame 0 is {w} x {h}",
                        f.width, f.height
                    ),
                ));
            }
            if f.rgb.len() != w as usize * h as usize * 3 {
                return Err(image_err(
                    path,
                    format!(
                        "frame {i} has {} bytes, expected {w} x {h} x 3 = {}",
                        f.rgb.len(),
                        w as usize * h as usize * 3
                    ),
                ));
            }
            let mut frame = gif::Frame::from_rgb_speed(w16, h16, &f.rgb, 10);
            frame.delay = delay_cs;
            enc.write_frame(&frame).map_err(gif_err)?;
        }
    }
    write_new(path, &bytes)
}

/// Magenta, for non-finite tile values.
const NON_FINITE: [u8; 3] = [255, 0, 255];
/// Separator and margin colour.
const BACKGROUND: [u8; 3] = [255, 255, 255];
/// Label colour.
const LABEL: [u8; 3] = [0, 0, 0];

/// Maps a tile's values to grey levels (see the module docs).
pub fn normalise_tile(values: &[f32]) -> Vec<Option<u8>> {
    let (lo, hi) = values
        .iter()
        .filter(|v| v.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    values
        .iter()
        .map(|&v| {
            if !v.is_finite() {
                None
            } else if hi > lo {
                Some((((v - lo) / (hi - lo)) * 255.0).round().clamp(0.0, 255.0) as u8)
            } else {
                Some(128)
            }
        })
        .collect()
}

/// The pixel size of the grid [`grid_png`] draws: `(width, height)`.
pub fn grid_size(
    tiles: &[Tile],
    cols: usize,
    scale: u32,
    row_labels: Option<&[&str]>,
) -> (u32, u32) {
    let cols = cols.max(1).min(tiles.len().max(1));
    let rows = tiles.len().div_ceil(cols).max(1);
    let cw = tiles.iter().map(|t| t.width).max().unwrap_or(1) * scale.max(1);
    let ch = tiles.iter().map(|t| t.height).max().unwrap_or(1) * scale.max(1);
    let margin = label_margin(row_labels);
    (
        margin + cols as u32 * cw + (cols as u32 - 1),
        rows as u32 * ch + (rows as u32 - 1),
    )
}

fn label_margin(row_labels: Option<&[&str]>) -> u32 {
    match row_labels {
        Some(labels) if !labels.is_empty() => {
            let chars = labels.iter().map(|l| l.chars().count()).max().unwrap_or(0) as u32;
            if chars == 0 {
                0
            } else {
                text_width_5x7(&"x".repeat(chars as usize)) + 4
            }
        }
        _ => 0,
    }
}

/// Writes `tiles` as a PNG grid of `cols` columns, each value drawn as a `scale` x
/// `scale` block; `row_labels[i]`, when given, is drawn left of row `i`.
pub fn grid_png(
    path: &Path,
    tiles: &[Tile],
    cols: usize,
    scale: u32,
    row_labels: Option<&[&str]>,
) -> Result<(), FileError> {
    if tiles.is_empty() {
        return Err(image_err(path, "no tiles to draw"));
    }
    if cols == 0 || scale == 0 {
        return Err(image_err(path, "cols and scale must be at least 1"));
    }
    for (i, t) in tiles.iter().enumerate() {
        if t.values.len() != t.width as usize * t.height as usize {
            return Err(image_err(
                path,
                format!(
                    "tile {i} has {} values, expected {} x {} = {}",
                    t.values.len(),
                    t.width,
                    t.height,
                    t.width as usize * t.height as usize
                ),
            ));
        }
    }
    let cols = cols.min(tiles.len());
    let (w, h) = grid_size(tiles, cols, scale, row_labels);
    let cw = tiles.iter().map(|t| t.width).max().unwrap_or(1) * scale;
    let ch = tiles.iter().map(|t| t.height).max().unwrap_or(1) * scale;
    let margin = label_margin(row_labels);
    let mut rgb: Vec<u8> = BACKGROUND.repeat(w as usize * h as usize);
    for (i, tile) in tiles.iter().enumerate() {
        let (r, c) = ((i / cols) as u32, (i % cols) as u32);
        let (x0, y0) = (margin + c * (cw + 1), r * (ch + 1));
        let grey = normalise_tile(&tile.values);
        for ty in 0..tile.height {
            for tx in 0..tile.width {
                let px = match grey[(ty * tile.width + tx) as usize] {
                    Some(g) => [g, g, g],
                    None => NON_FINITE,
                };
                for dy in 0..scale {
                    for dx in 0..scale {
                        let (x, y) = (x0 + tx * scale + dx, y0 + ty * scale + dy);
                        let k = (y as usize * w as usize + x as usize) * 3;
                        rgb[k..k + 3].copy_from_slice(&px);
                    }
                }
            }
        }
    }
    if let Some(labels) = row_labels {
        for (r, label) in labels.iter().enumerate() {
            let y = r as i64 * (ch as i64 + 1) + (ch as i64 - GLYPH_H as i64) / 2;
            draw_text_5x7(&mut rgb, w, 1, y.max(0) as i32, label, LABEL);
        }
    }
    let png = encode_png_rgb(&rgb, w, h).map_err(|m| image_err(path, m))?;
    write_new(path, &png)
}

const GLYPH_W: u32 = 5;
const GLYPH_H: u32 = 7;
/// Horizontal advance per character (glyph plus 1 pixel of spacing).
const ADVANCE: u32 = GLYPH_W + 1;

/// The 5 x 7 glyph of `c`: 7 rows, bit 4 the leftmost pixel. Lower case is drawn as
/// upper case; characters without a glyph are drawn as `?`.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        ' ' => [0; 7],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C],
        ',' => [0x00, 0x00, 0x00, 0x00, 0x0C, 0x04, 0x08],
        ':' => [0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00],
        ';' => [0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x04, 0x08],
        '-' => [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00],
        '+' => [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '/' => [0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '=' => [0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00],
        '!' => [0x04, 0x04, 0x04, 0x04, 0x04, 0x00, 0x04],
        '_' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F],
        '#' => [0x0A, 0x0A, 0x1F, 0x0A, 0x1F, 0x0A, 0x0A],
        '*' => [0x00, 0x04, 0x15, 0x0E, 0x15, 0x04, 0x00],
        '<' => [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02],
        '>' => [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08],
        '\'' => [0x04, 0x04, 0x08, 0x00, 0x00, 0x00, 0x00],
        _ => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04],
    }
}

/// The width in pixels of `text` in the 5 x 7 font (6 pixels per character, less the
/// trailing spacing).
pub fn text_width_5x7(text: &str) -> u32 {
    (text.chars().count() as u32 * ADVANCE).saturating_sub(1)
}

/// Draws `text` into the RGB buffer `rgb` (`width` pixels per row, 3 bytes per pixel)
/// with its top-left corner at `(x, y)`, in `colour`. Pixels outside the buffer are
/// clipped, so any position is safe. Characters are 5 x 7 pixels, 6 pixels apart.
pub fn draw_text_5x7(rgb: &mut [u8], width: u32, x: i32, y: i32, text: &str, colour: [u8; 3]) {
    draw_text_5x7_scaled(rgb, width, x, y, text, colour, 1);
}

/// [`draw_text_5x7`] with each font pixel drawn as a `scale` x `scale` block.
pub fn draw_text_5x7_scaled(
    rgb: &mut [u8],
    width: u32,
    x: i32,
    y: i32,
    text: &str,
    colour: [u8; 3],
    scale: u32,
) {
    if width == 0 {
        return;
    }
    let w = width as i64;
    let h = (rgb.len() / 3 / width as usize) as i64;
    let s = scale.max(1) as i64;
    for (i, c) in text.chars().enumerate() {
        let gx = x as i64 + i as i64 * ADVANCE as i64 * s;
        for (row, bits) in glyph(c).iter().enumerate() {
            for col in 0..GLYPH_W as i64 {
                if bits & (0x10 >> col) == 0 {
                    continue;
                }
                for dy in 0..s {
                    for dx in 0..s {
                        let px = gx + col * s + dx;
                        let py = y as i64 + row as i64 * s + dy;
                        if (0..w).contains(&px) && (0..h).contains(&py) {
                            let k = ((py * w + px) * 3) as usize;
                            rgb[k..k + 3].copy_from_slice(&colour);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation() {
        assert_eq!(
            normalise_tile(&[0.0, 0.5, 1.0, f32::NAN]),
            vec![Some(0), Some(128), Some(255), None]
        );
        assert_eq!(normalise_tile(&[3.0, 3.0]), vec![Some(128), Some(128)]);
    }

    #[test]
    fn text_is_drawn_and_clipped() {
        let (w, h) = (20u32, 10u32);
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        draw_text_5x7(&mut rgb, w, 1, 1, "1", [255, 255, 255]);
        // '1' row 0 is 0b00100: pixel (1 + 2, 1) is lit, (1, 1) is not.
        let at = |x: u32, y: u32| rgb[((y * w + x) * 3) as usize];
        assert_eq!(at(3, 1), 255);
        assert_eq!(at(1, 1), 0);
        // Far outside and partly outside: no panic.
        draw_text_5x7(&mut rgb, w, -3, -3, "SCORE 123", [9, 9, 9]);
        draw_text_5x7(&mut rgb, w, 1000, 1000, "X", [9, 9, 9]);
        assert_eq!(text_width_5x7("ab"), 11);
        assert_eq!(text_width_5x7(""), 0);
    }
}
