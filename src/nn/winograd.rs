//! Winograd F(3x3, 3x3) for the author's variants' full 3 x 3, stride-1, C -> C
//! convolutions (`net.recurrent_conv = "winograd"`, `docs/networks.md`).
//!
//! The map is cut into tiles of 3 x 3 outputs (21 = 7 x 3, so the Large and Small nets'
//! 21 x 21 maps have 49 tiles and no waste); each tile reads a 5 x 5 window of the
//! zero-bordered input. With the interpolation points 0, 1, -1, -2 and infinity
//! (Toom-Cook; of the five-point sets tried these gave the smallest f32 error per
//! convolution), a tile's 9 outputs of one channel pair cost 25 multiplies instead of 81:
//!
//! ```text
//! U = G g G^T (per out, in; once per weight change, in f64, rounded once to f32)
//! V = B^T d B (per tile, in)           M[p] = sum_in U[p][in][out] * V[p][in]   (p < 25)
//! Y = A^T M A (per tile, out)
//! ```
//!
//! Every operation is a correctly rounded IEEE operation in a fixed order (the formulas
//! of [`bt`], [`at`] and [`gt`], each sum of `M` one chain of fused multiply-adds over
//! `in` from 0), and the SIMD paths vectorise across channels only, so every output is
//! the same bits on every CPU (AVX-512F, AVX2 + FMA, portable), at every batch size and
//! lockstep width. It is not the direct kernel's bits: the same function with other
//! rounding, which is why it is a config value of its own.
pub use super::kernels::Group;
use super::kernels::{self, ConvKernel, Transform};

/// Outputs per tile side (F(3x3, 3x3)).
pub const M: usize = 3;
/// Inputs per tile side.
pub const N: usize = 5;
/// Transform points per tile.
pub const P: usize = N * N;

/// `B^T d` for one column or row of a window (the points 0, 1, -1, -2, infinity):
/// `B^T = [[2, 1, -2, -1, 0], [0, 2, 3, 1, 0], [0, -2, 1, 1, 0], [0, 1, 0, -1, 0],
/// [0, -2, -1, 2, 1]]`, each row in the order written here.
#[inline(always)]
pub fn bt(d: [f32; 5]) -> [f32; 5] {
    let [d0, d1, d2, d3, d4] = d;
    [
        (d0 - d2) * 2.0 + (d1 - d3),
        (d1 * 2.0 + d2 * 3.0) + d3,
        (d2 + d3) - d1 * 2.0,
        d1 - d3,
        (d4 - d2) + (d3 - d1) * 2.0,
    ]
}

/// `A^T m`: `A^T = [[1, 1, 1, 1, 0], [0, 1, -1, -2, 0], [0, 1, 1, 4, 1]]`, in this order.
#[inline(always)]
pub fn at(m: [f32; 5]) -> [f32; 3] {
    let [m0, m1, m2, m3, m4] = m;
    let s = m1 + m2;
    [(m0 + s) + m3, (m1 - m2) - m3 * 2.0, (s + m3 * 4.0) + m4]
}

/// `G g` in f64: `G = [[1/2, 0, 0], [1/6, 1/6, 1/6], [1/2, -1/2, 1/2], [1/6, -1/3, 2/3],
/// [0, 0, 1]]`.
#[inline(always)]
pub fn gt(g: [f64; 3]) -> [f64; 5] {
    let [g0, g1, g2] = g;
    [
        g0 / 2.0,
        ((g0 + g1) + g2) / 6.0,
        ((g0 - g1) + g2) / 2.0,
        ((g0 - 2.0 * g1) + 4.0 * g2) / 6.0,
        g2,
    ]
}

/// The transformed weights `U = G g G^T` of `weight` (`[out][in][3][3]`) into `u`
/// (`[p][in][out]`, `25 c c` floats): in f64 (columns first, then rows), each rounded
/// once to f32.
pub fn transform_weights(weight: &[f32], c: usize, u: &mut [f32]) {
    assert!(weight.len() >= 9 * c * c && u.len() >= P * c * c);
    for o in 0..c {
        for i in 0..c {
            let g = &weight[(o * c + i) * 9..(o * c + i + 1) * 9];
            // Columns: G applied to each kernel column.
            let cols: [[f64; 5]; 3] =
                std::array::from_fn(|kx| gt(std::array::from_fn(|ky| f64::from(g[ky * 3 + kx]))));
            for a in 0..N {
                let row = gt([cols[0][a], cols[1][a], cols[2][a]]);
                for (b, &v) in row.iter().enumerate() {
                    u[((a * N + b) * c + i) * c + o] = v as f32;
                }
            }
        }
    }
}

/// Tiles per map side.
pub fn tiles(n: usize) -> usize {
    n.div_ceil(M)
}

/// The padded input's `(rows, columns)` for maps of `h x w`: one zero border, extended to
/// whole tiles (the extension is zero too).
pub fn padded(h: usize, w: usize) -> (usize, usize) {
    (M * tiles(h) + 2, M * tiles(w) + 2)
}

/// The convolution's transform buffers for `c` channels of `h x w`, tiles in groups.
pub struct Winograd {
    c: usize,
    h: usize,
    w: usize,
    /// Tiles per group: the transformed inputs and products of one group stay in L2.
    group: usize,
    /// `U`, `[p][in][out]`.
    u: Vec<f32>,
    /// `V` of a group, `[p][tile][in]`.
    v: Vec<f32>,
    /// `M` of a group, `[p][tile][out]`.
    m: Vec<f32>,
    /// One tile's half-transformed window, `[25][c]`.
    tmp: Vec<f32>,
}

impl Winograd {
    /// Buffers for `c` maps of `h x w`.
    pub fn new(c: usize, h: usize, w: usize) -> Self {
        // Groups of at most GROUP tiles, of equal sizes (49 tiles: 17, 17, 15).
        let total = tiles(h) * tiles(w);
        let group = total.div_ceil(total.div_ceil(GROUP));
        Self {
            c,
            h,
            w,
            group,
            u: vec![0.0; P * c * c],
            v: vec![0.0; P * group * c],
            m: vec![0.0; P * group * c],
            tmp: vec![0.0; P * c],
        }
    }

    /// Transforms `weight` (`[out][in][3][3]`) for the following convolutions.
    pub fn load(&mut self, weight: &[f32]) {
        transform_weights(weight, self.c, &mut self.u);
    }

    /// `out[(y * w + x) * c + o] = conv(xp)` (channels last, unpadded) of the padded,
    /// channels-last input `xp` ([`padded`] rows and columns, zero outside the map), with
    /// the weights of the last [`Winograd::load`].
    ///
    /// Panics if a slice is too short or `kernel` cannot run here.
    pub fn conv(&mut self, kernel: ConvKernel, xp: &[f32], out: &mut [f32]) {
        let (c, h, w) = (self.c, self.h, self.w);
        let (ph, pw) = padded(h, w);
        assert!(xp.len() >= ph * pw * c && out.len() >= h * w * c);
        assert!(kernel.available(c), "{kernel:?} cannot run here");
        let (th, tw) = (tiles(h), tiles(w));
        let total = th * tw;
        let mut t0 = 0;
        while t0 < total {
            let n = (total - t0).min(self.group);
            let g = Group {
                c,
                h,
                w,
                tw,
                pw,
                t0,
                n,
                stride: self.group,
            };
            transform(kernel, Transform::Input, &g, xp, &mut self.tmp, &mut self.v);
            for p in 0..P {
                let at = p * self.group * c;
                gemm(
                    kernel,
                    &self.v[at..at + n * c],
                    &self.u[p * c * c..(p + 1) * c * c],
                    n,
                    c,
                    &mut self.m[at..at + n * c],
                );
            }
            transform(kernel, Transform::Output, &g, &self.m, &mut self.tmp, out);
            t0 += n;
        }
    }
}

/// Most tiles per group (a Large net's group of 17: 25 x 17 x 32 floats, 54 KB, for `V`
/// and `M` each, beside `U`'s 102 KB and the two states' 68 KB each in a 512 KB L2; the
/// whole map at once would not fit).
const GROUP: usize = 24;

/// The transform `t` of `g`'s tiles (`Input`: [`input_body`], `Output`:
/// [`output_body`]) on the path `kernel`.
#[inline]
fn transform(
    kernel: ConvKernel,
    t: Transform,
    g: &Group,
    src: &[f32],
    tmp: &mut [f32],
    dst: &mut [f32],
) {
    match (kernel, t) {
        (ConvKernel::Portable, Transform::Input) => input_body(g, src, tmp, dst),
        (ConvKernel::Portable, Transform::Output) => output_body(g, src, tmp, dst),
        (simd, t) => kernels::winograd_transform(simd, t, g, src, dst),
    }
}

/// The products of one point ([`gemm_portable`]) on the path `kernel`.
#[inline]
fn gemm(kernel: ConvKernel, v: &[f32], u: &[f32], rows: usize, c: usize, m: &mut [f32]) {
    match kernel {
        ConvKernel::Portable => gemm_portable(v, u, rows, c, m),
        simd => kernels::winograd_gemm(simd, v, u, rows, c, m),
    }
}

/// `K` disjoint slices of `len` floats of `s`, the first at `first`, then every `step`
/// (`step >= len`).
#[inline(always)]
fn split<const K: usize>(s: &mut [f32], first: usize, step: usize, len: usize) -> [&mut [f32]; K] {
    let mut rest: &mut [f32] = &mut s[first..];
    std::array::from_fn(|k| {
        let r = std::mem::take(&mut rest);
        let (head, tail) = if k + 1 < K {
            r.split_at_mut(step)
        } else {
            r.split_at_mut(len)
        };
        rest = tail;
        &mut head[..len]
    })
}

/// The input transform of `g`'s tiles: `v[(p * stride + k) * c + i] = (B^T d B)[p]` of tile
/// `t0 + k`'s window, channel `i`: columns first (`bt` of each window column), then rows
/// (`tmp` holds the columns' results, `[column][row][c]`).
#[inline(always)]
pub fn input_body(g: &Group, xp: &[f32], tmp: &mut [f32], v: &mut [f32]) {
    let c = g.c;
    for k in 0..g.n {
        let t = g.t0 + k;
        let (ty, tx) = (t / g.tw, t % g.tw);
        let base = (M * ty * g.pw + M * tx) * c;
        for b in 0..N {
            let d: [&[f32]; 5] = std::array::from_fn(|a| &xp[base + (a * g.pw + b) * c..][..c]);
            let o: [&mut [f32]; 5] = split(tmp, b * N * c, c, c);
            let [o0, o1, o2, o3, o4] = o;
            for ch in 0..c {
                let r = bt([d[0][ch], d[1][ch], d[2][ch], d[3][ch], d[4][ch]]);
                o0[ch] = r[0];
                o1[ch] = r[1];
                o2[ch] = r[2];
                o3[ch] = r[3];
                o4[ch] = r[4];
            }
        }
        for a in 0..N {
            let d: [&[f32]; 5] = std::array::from_fn(|b| &tmp[(b * N + a) * c..][..c]);
            let o: [&mut [f32]; 5] = split(v, (a * N * g.stride + k) * c, g.stride * c, c);
            let [o0, o1, o2, o3, o4] = o;
            for ch in 0..c {
                let r = bt([d[0][ch], d[1][ch], d[2][ch], d[3][ch], d[4][ch]]);
                o0[ch] = r[0];
                o1[ch] = r[1];
                o2[ch] = r[2];
                o3[ch] = r[3];
                o4[ch] = r[4];
            }
        }
    }
}

/// The output transform of `g`'s tiles: `A^T M A` (columns first, then rows; `tmp` holds
/// the columns' results, `[column][row][c]`) into the pixels of the map
/// (`out[(y * w + x) * c + o]`; a tile's pixels outside the map are dropped).
#[inline(always)]
pub fn output_body(g: &Group, m: &[f32], tmp: &mut [f32], out: &mut [f32]) {
    let c = g.c;
    for k in 0..g.n {
        let t = g.t0 + k;
        let (ty, tx) = (t / g.tw, t % g.tw);
        for b in 0..N {
            let d: [&[f32]; 5] =
                std::array::from_fn(|a| &m[((a * N + b) * g.stride + k) * c..][..c]);
            let o: [&mut [f32]; 3] = split(tmp, b * M * c, c, c);
            let [o0, o1, o2] = o;
            for ch in 0..c {
                let r = at([d[0][ch], d[1][ch], d[2][ch], d[3][ch], d[4][ch]]);
                o0[ch] = r[0];
                o1[ch] = r[1];
                o2[ch] = r[2];
            }
        }
        let x0 = M * tx;
        let nx = (g.w - x0).min(M);
        for i in 0..M {
            let y = M * ty + i;
            if y >= g.h {
                break;
            }
            let d: [&[f32]; 5] = std::array::from_fn(|b| &tmp[(b * M + i) * c..][..c]);
            let at0 = (y * g.w + x0) * c;
            if nx == M {
                let o: [&mut [f32]; 3] = split(out, at0, c, c);
                let [o0, o1, o2] = o;
                for ch in 0..c {
                    let r = at([d[0][ch], d[1][ch], d[2][ch], d[3][ch], d[4][ch]]);
                    o0[ch] = r[0];
                    o1[ch] = r[1];
                    o2[ch] = r[2];
                }
            } else {
                for ch in 0..c {
                    let r = at([d[0][ch], d[1][ch], d[2][ch], d[3][ch], d[4][ch]]);
                    for (j, &x) in r.iter().take(nx).enumerate() {
                        out[at0 + j * c + ch] = x;
                    }
                }
            }
        }
    }
}

/// `m[r * c + o] = sum over i (from 0, one fused multiply-add each) of u[i * c + o] *
/// v[r * c + i]`, for `rows` rows: the portable path.
pub fn gemm_portable(v: &[f32], u: &[f32], rows: usize, c: usize, m: &mut [f32]) {
    for r in 0..rows {
        let o = &mut m[r * c..(r + 1) * c];
        o.fill(0.0);
        for (i, &x) in v[r * c..(r + 1) * c].iter().enumerate() {
            for (s, &wv) in o.iter_mut().zip(&u[i * c..(i + 1) * c]) {
                *s = wv.mul_add(x, *s);
            }
        }
    }
}
