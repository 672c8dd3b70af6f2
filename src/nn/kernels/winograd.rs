//! The Winograd F(3x3, 3x3) kernels of `nn::winograd`: the input and output transforms
//! ([`winograd_transform`]) and the products of one point ([`winograd_gemm`]), with
//! intrinsics (the compiler does not vectorise the portable bodies), in the portable
//! path's order of operations, so its bits.
use super::{floats, ConvKernel};

/// One group of tiles: `n` tiles from `t0` (row-major over `tw` tiles a row) of the
/// `h x w` maps of `c` channels.
pub struct Group {
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub tw: usize,
    /// The padded input's columns.
    pub pw: usize,
    pub t0: usize,
    pub n: usize,
    /// Tiles per point in `V` and `M` (the group size).
    pub stride: usize,
}

/// Which transform [`winograd_transform`] computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transform {
    /// `B^T d B` of each tile's window of the padded input `xp`, into `V`
    /// (`nn::winograd::input_body`).
    Input,
    /// `A^T M A` of each tile's products `M`, into the pixels of the `h x w x c` map
    /// (`nn::winograd::output_body`).
    Output,
}

/// The Winograd transform `t` of `g`'s tiles from `src` into `dst` on the SIMD path
/// `kernel`: the operations of the portable body on 8 or 16 channels at a time, so its
/// bits. `Input` reads the padded input and writes `V` (`[25][stride][c]`); `Output`
/// reads `M` (the same layout) and writes the map.
///
/// Panics if the tiles do not fit the map or the buffers, a slice is too short,
/// `kernel` cannot run here, or it is [`ConvKernel::Portable`] (the portable path is
/// the caller's).
#[inline]
pub fn winograd_transform(
    kernel: ConvKernel,
    t: Transform,
    g: &Group,
    src: &[f32],
    dst: &mut [f32],
) {
    // The tiles lie inside the map (whole tiles of 3 columns within the padded width)
    // and `V` and `M` hold `n` tiles per point.
    assert!(g.tw > 0 && 3 * (g.tw - 1) < g.w && 3 * g.tw + 2 <= g.pw && g.n <= g.stride);
    assert!(g.n == 0 || 3 * ((g.t0 + g.n - 1) / g.tw) < g.h);
    let points = floats(&[25, g.stride, g.c]);
    let (input, output) = match t {
        Transform::Input => (
            floats(&[g.pw, 3 * (g.t0 + g.n).div_ceil(g.tw) + 2, g.c]),
            points,
        ),
        Transform::Output => (points, floats(&[g.h, g.w, g.c])),
    };
    assert!(src.len() >= input && dst.len() >= output);
    assert!(kernel.available(g.c), "{kernel:?} cannot run here");
    match (kernel, t) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked AVX2, FMA and `c % 8 == 0`; the tiles and the
        // slices' lengths were asserted above.
        (ConvKernel::Avx2, Transform::Input) => unsafe { wino_input_avx2(g, src, dst) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (ConvKernel::Avx2, Transform::Output) => unsafe { wino_output_avx2(g, src, dst) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked AVX-512F and `c % 16 == 0`; tiles and lengths as
        // above.
        (ConvKernel::Avx512, Transform::Input) => unsafe { wino_input_avx512(g, src, dst) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (ConvKernel::Avx512, Transform::Output) => unsafe { wino_output_avx512(g, src, dst) },
        (ConvKernel::Portable, _) => panic!("the portable path is not a SIMD kernel"),
        #[cfg(not(target_arch = "x86_64"))]
        _ => unreachable!("checked by available"),
    }
}

/// The Winograd products of one point: `m[r * c + o] = sum over i` (from 0, one fused
/// multiply-add each, in increasing `i`) `of u[i * c + o] * v[r * c + i]`, for `rows`
/// rows (tiles), on the SIMD path `kernel`. They vectorise across `o` only (tiles of
/// rows by one or two vectors of outputs, each row's input broadcast), so they give the
/// portable path's bits.
///
/// Panics if a slice is too short, `kernel` cannot run here, or it is
/// [`ConvKernel::Portable`] (the portable path is the caller's).
#[inline]
pub fn winograd_gemm(
    kernel: ConvKernel,
    v: &[f32],
    u: &[f32],
    rows: usize,
    c: usize,
    m: &mut [f32],
) {
    let n = floats(&[rows, c]);
    assert!(v.len() >= n && m.len() >= n && u.len() >= floats(&[c, c]));
    assert!(kernel.available(c), "{kernel:?} cannot run here");
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked AVX2, FMA and `c % 8 == 0`; the lengths above.
        ConvKernel::Avx2 => unsafe { wino_gemm_avx2(v, u, rows, c, m) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked AVX-512F and `c % 16 == 0`; the lengths above.
        ConvKernel::Avx512 => unsafe { wino_gemm_avx512(v, u, rows, c, m) },
        ConvKernel::Portable => panic!("the portable path is not a SIMD kernel"),
        #[cfg(not(target_arch = "x86_64"))]
        _ => unreachable!("checked by available"),
    }
}

/// One Winograd input and output transform per vector width, with intrinsics (the
/// compiler does not vectorise the portable bodies): the operations of
/// `nn::winograd::bt` and `nn::winograd::at` in their order, on `$lanes`
/// channels at a time, so the portable bits.
#[cfg(target_arch = "x86_64")]
macro_rules! wino_transforms {
    ($input:ident, $output:ident, $feature:literal, $v:ty, $lanes:literal, $load:ident,
     $store:ident, $add:ident, $sub:ident, $mul:ident, $set1:ident) => {
        /// `nn::winograd::input_body` on `$lanes` channels at a time.
        ///
        /// # Safety
        /// The CPU has the target features; `g.c` is a multiple of the lanes; the tiles
        /// and the slices' lengths are those [`winograd_transform`] asserts.
        #[target_feature(enable = $feature)]
        unsafe fn $input(g: &Group, xp: &[f32], v: &mut [f32]) {
            use std::arch::x86_64::*;
            let c = g.c;
            let (two, three) = ($set1(2.0), $set1(3.0));
            macro_rules! bt {
                ($d:expr) => {{
                    let [d0, d1, d2, d3, d4] = $d;
                    [
                        $add($mul($sub(d0, d2), two), $sub(d1, d3)),
                        $add($add($mul(d1, two), $mul(d2, three)), d3),
                        $sub($add(d2, d3), $mul(d1, two)),
                        $sub(d1, d3),
                        $add($sub(d4, d2), $mul($sub(d3, d1), two)),
                    ]
                }};
            }
            let (xp, vp) = (xp.as_ptr(), v.as_mut_ptr());
            for k in 0..g.n {
                let t = g.t0 + k;
                let (ty, tx) = (t / g.tw, t % g.tw);
                let base = (3 * ty * g.pw + 3 * tx) * c;
                let mut ch = 0;
                while ch < c {
                    // Columns: cols[b][a] = (B^T d)[a] of column b.
                    let cols: [[$v; 5]; 5] = std::array::from_fn(|b| {
                        let d: [$v; 5] =
                            std::array::from_fn(|a| $load(xp.add(base + (a * g.pw + b) * c + ch)));
                        bt!(d)
                    });
                    for a in 0..5 {
                        let r: [$v; 5] =
                            bt!([cols[0][a], cols[1][a], cols[2][a], cols[3][a], cols[4][a]]);
                        for (b, x) in r.into_iter().enumerate() {
                            $store(vp.add(((a * 5 + b) * g.stride + k) * c + ch), x);
                        }
                    }
                    ch += $lanes;
                }
            }
        }

        /// `nn::winograd::output_body` on `$lanes` channels at a time.
        ///
        /// # Safety
        /// As the input transform.
        #[target_feature(enable = $feature)]
        unsafe fn $output(g: &Group, m: &[f32], out: &mut [f32]) {
            use std::arch::x86_64::*;
            let c = g.c;
            let (two, four) = ($set1(2.0), $set1(4.0));
            macro_rules! at {
                ($m:expr) => {{
                    let [m0, m1, m2, m3, m4] = $m;
                    let s = $add(m1, m2);
                    [
                        $add($add(m0, s), m3),
                        $sub($sub(m1, m2), $mul(m3, two)),
                        $add($add(s, $mul(m3, four)), m4),
                    ]
                }};
            }
            let (mp, op) = (m.as_ptr(), out.as_mut_ptr());
            for k in 0..g.n {
                let t = g.t0 + k;
                let (ty, tx) = (t / g.tw, t % g.tw);
                let (x0, y0) = (3 * tx, 3 * ty);
                let nx = (g.w - x0).min(3);
                let ny = (g.h - y0).min(3);
                let mut ch = 0;
                while ch < c {
                    // Columns: cols[b][i] = (A^T m)[i] of column b.
                    let cols: [[$v; 3]; 5] = std::array::from_fn(|b| {
                        let d: [$v; 5] = std::array::from_fn(|a| {
                            $load(mp.add(((a * 5 + b) * g.stride + k) * c + ch))
                        });
                        at!(d)
                    });
                    for i in 0..ny {
                        let r: [$v; 3] =
                            at!([cols[0][i], cols[1][i], cols[2][i], cols[3][i], cols[4][i]]);
                        for (j, x) in r.into_iter().enumerate().take(nx) {
                            $store(op.add(((y0 + i) * g.w + x0 + j) * c + ch), x);
                        }
                    }
                    ch += $lanes;
                }
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
wino_transforms!(
    wino_input_avx2,
    wino_output_avx2,
    "avx2,fma",
    __m256,
    8,
    _mm256_loadu_ps,
    _mm256_storeu_ps,
    _mm256_add_ps,
    _mm256_sub_ps,
    _mm256_mul_ps,
    _mm256_set1_ps
);
#[cfg(target_arch = "x86_64")]
wino_transforms!(
    wino_input_avx512,
    wino_output_avx512,
    "avx512f",
    __m512,
    16,
    _mm512_loadu_ps,
    _mm512_storeu_ps,
    _mm512_add_ps,
    _mm512_sub_ps,
    _mm512_mul_ps,
    _mm512_set1_ps
);

/// Picks the `wino::$f` instance for `$p` rows by one or two blocks.
#[cfg(target_arch = "x86_64")]
macro_rules! wino_tile {
    ($f:ident, $p:expr, $two:expr, $args:tt; $($n:literal)*) => {
        match ($p, $two) {
            $(($n, true) => wino::$f::<$n, 2> $args,
              ($n, false) => wino::$f::<$n, 1> $args,)*
            _ => unreachable!("tile sizes are bounded by the driver"),
        }
    };
}

/// A driver of the Winograd products over one tile function: the outputs in blocks of
/// two (or one) vectors, the rows in tiles of up to `$p`.
#[cfg(target_arch = "x86_64")]
macro_rules! wino_gemm_driver {
    ($(#[$doc:meta])* $name:ident, $feature:literal, $tile:ident, $lanes:literal, $p:literal; $($n:literal)*) => {
        $(#[$doc])*
        #[target_feature(enable = $feature)]
        unsafe fn $name(v: &[f32], u: &[f32], rows: usize, c: usize, m: &mut [f32]) {
            let (vp, up, mp) = (v.as_ptr(), u.as_ptr(), m.as_mut_ptr());
            let mut cb = 0;
            while cb < c {
                let two = c - cb >= 2 * $lanes;
                let mut r = 0;
                while r < rows {
                    let p = (rows - r).min($p);
                    // SAFETY: rows r..r + p and outputs cb..cb + lanes * NB exist.
                    wino_tile!($tile, p, two, (vp, up, mp, c, r, cb); $($n)*);
                    r += p;
                }
                cb += if two { 2 * $lanes } else { $lanes };
            }
        }
    };
}

wino_gemm_driver!(
    /// [`winograd_gemm`] with AVX2 + FMA: tiles of 6 rows by 2 blocks of 8 outputs.
    ///
    /// # Safety
    /// AVX2 and FMA, `c % 8 == 0`, `v` and `m` hold `rows * c` floats, `u` `c * c`.
    wino_gemm_avx2, "avx2,fma", tile256, 8, 6; 1 2 3 4 5 6
);
wino_gemm_driver!(
    /// [`winograd_gemm`] with AVX-512F: tiles of 12 rows by 2 blocks of 16 outputs.
    ///
    /// # Safety
    /// AVX-512F, `c % 16 == 0`, and the lengths of [`wino_gemm_avx2`].
    wino_gemm_avx512, "avx512f", tile512, 16, 12; 1 2 3 4 5 6 7 8 9 10 11 12
);

#[cfg(target_arch = "x86_64")]
#[allow(clippy::needless_range_loop)] // tiles index accumulators by (row, block)
mod wino {
    use std::arch::x86_64::*;

    /// One tile function per vector width: the same loop, other intrinsics.
    macro_rules! tile {
        ($(#[$doc:meta])* $name:ident, $feature:literal, $v:ty, $lanes:literal,
         $zero:ident, $load:ident, $set1:ident, $fmadd:ident, $store:ident) => {
            $(#[$doc])*
            #[target_feature(enable = $feature)]
            #[inline]
            pub unsafe fn $name<const P: usize, const NB: usize>(
                v: *const f32,
                u: *const f32,
                m: *mut f32,
                c: usize,
                r: usize,
                cb: usize,
            ) {
                let mut acc: [[$v; NB]; P] = [[$zero(); NB]; P];
                for i in 0..c {
                    let wv: [$v; NB] =
                        std::array::from_fn(|b| $load(u.add(i * c + cb + $lanes * b)));
                    for p in 0..P {
                        let xv = $set1(*v.add((r + p) * c + i));
                        for b in 0..NB {
                            acc[p][b] = $fmadd(wv[b], xv, acc[p][b]);
                        }
                    }
                }
                for p in 0..P {
                    for b in 0..NB {
                        $store(m.add((r + p) * c + cb + $lanes * b), acc[p][b]);
                    }
                }
            }
        };
    }

    tile!(
        /// Rows `r..r + P`, outputs `cb..cb + 16 * NB`: one accumulator each.
        ///
        /// # Safety
        /// AVX-512F; those rows and outputs exist in the buffers.
        tile512, "avx512f", __m512, 16, _mm512_setzero_ps, _mm512_loadu_ps, _mm512_set1_ps,
        _mm512_fmadd_ps, _mm512_storeu_ps
    );
    tile!(
        /// As [`tile512`] with 8-lane blocks.
        ///
        /// # Safety
        /// AVX2 and FMA; those rows and outputs exist in the buffers.
        tile256, "avx2,fma", __m256, 8, _mm256_setzero_ps, _mm256_loadu_ps, _mm256_set1_ps,
        _mm256_fmadd_ps, _mm256_storeu_ps
    );
}
