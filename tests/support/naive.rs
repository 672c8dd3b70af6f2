//! The naive f64 references of the recurrent layers (docs/networks.md's formulas), shared
//! by tests/recurrent_variants.rs and tests/winograd.rs.
use deepga::nn::Recurrent;

/// `conv(r)` from the formula, in f64: `sum_{i, dy, dx} W[o][i][dy][dx] r[i][y+dy-1][x+dx-1]`.
pub fn naive_conv(w: &[f32], r: &[f64], c: usize, h: usize, wd: usize) -> Vec<f64> {
    let mut out = vec![0f64; c * h * wd];
    for o in 0..c {
        for i in 0..c {
            for dy in 0..3 {
                for dx in 0..3 {
                    let k = f64::from(w[((o * c + i) * 3 + dy) * 3 + dx]);
                    for y in 0..h {
                        let yy = y as i64 + dy as i64 - 1;
                        if yy < 0 || yy as usize >= h {
                            continue;
                        }
                        for x in 0..wd {
                            let xx = x as i64 + dx as i64 - 1;
                            if xx >= 0 && (xx as usize) < wd {
                                out[(o * h + y) * wd + x] +=
                                    k * r[(i * h + yy as usize) * wd + xx as usize];
                            }
                        }
                    }
                }
            }
        }
    }
    out
}

/// The variants' rules as docs/networks.md writes them (no dropout), final ReLU included.
pub fn naive(
    v: Recurrent,
    o: &[f32],
    w: &[f32],
    extra: &[f32],
    k: usize,
    c: usize,
    side: usize,
) -> Vec<f64> {
    let plane = side * side;
    let o: Vec<f64> = o.iter().map(|&x| f64::from(x)).collect();
    let relu = |x: f64| x.max(0.0);
    let t: Vec<f64> = (0..o.len())
        .map(|j| f64::from(extra.get(j / plane).copied().unwrap_or(0.0)) * o[j])
        .collect();
    let n: Vec<usize> = extra
        .iter()
        .map(|&g| ((g * k as f32).abs().round_ties_even() as usize).min(k))
        .collect();
    let mut r = o.clone();
    for it in 0..k {
        let d = naive_conv(w, &r, c, side, side);
        r = match v {
            Recurrent::Released => r.iter().zip(&d).map(|(a, b)| a + b).collect(),
            Recurrent::Iotas => d.iter().zip(&t).map(|(a, b)| relu(a + b)).collect(),
            Recurrent::IotasLinear => d.iter().zip(&t).map(|(a, b)| a + b).collect(),
            Recurrent::Evolvable => (0..r.len())
                .map(|j| if n[j / plane] > it { r[j] + d[j] } else { r[j] })
                .collect(),
            _ => unreachable!(),
        };
    }
    r.into_iter().map(relu).collect()
}

/// Fixed inputs of a whole-layer test with `c` maps of `side x side`: conv1's output `o`,
/// the weights `W` (`[c][c][3][3]`, small), the iotas `m` and per-feature iteration counts
/// (0 to 21, for `evolvable`).
pub fn layer_inputs(c: usize, side: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<usize>) {
    let o: Vec<f32> = (0..c * side * side)
        .map(|i| ((i * 31) % 101) as f32 / 101.0)
        .collect();
    let w: Vec<f32> = (0..c * c * 9)
        .map(|i| (((i * 17) % 89) as f32 / 89.0 - 0.5) * 0.02)
        .collect();
    let m: Vec<f32> = (0..c).map(|i| i as f32 / 16.0 - 1.0).collect();
    let counts: Vec<usize> = (0..c).map(|i| i % 22).collect();
    (o, w, m, counts)
}
