//! Every SIMD kernel of the networks, the only `unsafe` code of `nn` besides the tensor
//! views: each function here is compiled for a target feature and may only be called
//! once the caller has checked at run time that the CPU has it (see the `# Safety`
//! section of each). Each kernel computes exactly the same operations as its portable
//! twin in `dense` or `recurrence` (tested there), so the dispatch never changes a bit.
//! The full 3 x 3 convolution kernels keep the portable path's order of fused
//! multiply-adds per output, so AVX-512, AVX2 and plain Rust agree bit for bit.
#[cfg(target_arch = "x86_64")]
pub use avx2::gemm_nt;

/// The recurrence compiled with AVX2 enabled (plain Rust: the compiler vectorises it,
/// without fused multiply-adds, so it gives the portable path's bits).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn recurrence_avx2(
    o: &[f32],
    kernel: &[f32],
    planes: usize,
    channels: usize,
    h: usize,
    w: usize,
    iters: usize,
    scratch: &mut [f32],
    out: &mut [f32],
) {
    super::recurrence::recurrence_body(o, kernel, planes, channels, h, w, iters, scratch, out);
}

/// The full 3 x 3 convolution of [`super::recurrence::conv3x3`] with AVX-512F: tiles of
/// `P` pixels of a row by `NB` blocks of 16 output channels, one accumulator each; for
/// each `(ky, kx, in)` in order, the weights' blocks are loaded once and each pixel's
/// input broadcast, and one fused multiply-add per accumulator continues the sum. Every
/// output is therefore the portable path's chain of `mul_add`s, bit for bit.
///
/// # Safety
/// The CPU must support AVX-512F, `c % 16 == 0`, and the slices must hold at least
/// `(h + 2) * (w + 2) * c` (`xp`), `9 * c * c` (`wp`) and `h * w * c` (`out`) floats.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub unsafe fn conv3x3_avx512(
    xp: &[f32],
    wp: &[f32],
    c: usize,
    h: usize,
    w: usize,
    out: &mut [f32],
) {
    let g = conv::Geom {
        xp: xp.as_ptr(),
        wp: wp.as_ptr(),
        out: out.as_mut_ptr(),
        c,
        w,
    };
    let mut cb = 0;
    while cb < c {
        let two = c - cb >= 32;
        for y in 0..h {
            let mut x = 0;
            while x < w {
                let p = if w - x >= 7 { 7 } else { 1 };
                // SAFETY (every call): pixels x..x + p of row y and channels
                // cb..cb + 16 * NB exist (p <= w - x, NB blocks fit in c - cb).
                match (p, two) {
                    (7, true) => conv::tile512::<7, 2>(&g, y, x, cb),
                    (7, false) => conv::tile512::<7, 1>(&g, y, x, cb),
                    (_, true) => conv::tile512::<1, 2>(&g, y, x, cb),
                    (_, false) => conv::tile512::<1, 1>(&g, y, x, cb),
                }
                x += p;
            }
        }
        cb += if two { 32 } else { 16 };
    }
}

/// As [`conv3x3_avx512`] with AVX2 and FMA: 8 lanes, tiles of 5 pixels by 2 blocks.
///
/// # Safety
/// The CPU must support AVX2 and FMA, `c % 8 == 0`, and the slices must hold the sizes
/// of [`conv3x3_avx512`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn conv3x3_avx2(xp: &[f32], wp: &[f32], c: usize, h: usize, w: usize, out: &mut [f32]) {
    let g = conv::Geom {
        xp: xp.as_ptr(),
        wp: wp.as_ptr(),
        out: out.as_mut_ptr(),
        c,
        w,
    };
    let mut cb = 0;
    while cb < c {
        let two = c - cb >= 16;
        for y in 0..h {
            let mut x = 0;
            while x < w {
                let p = if w - x >= 5 { 5 } else { 1 };
                // SAFETY (every call): as in `conv3x3_avx512`, with blocks of 8.
                match (p, two) {
                    (5, true) => conv::tile256::<5, 2>(&g, y, x, cb),
                    (5, false) => conv::tile256::<5, 1>(&g, y, x, cb),
                    (_, true) => conv::tile256::<1, 2>(&g, y, x, cb),
                    (_, false) => conv::tile256::<1, 1>(&g, y, x, cb),
                }
                x += p;
            }
        }
        cb += if two { 16 } else { 8 };
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(clippy::needless_range_loop)] // tiles index accumulators by (pixel, block)
mod conv {
    use std::arch::x86_64::*;

    /// The convolution's buffers (see `conv3x3_avx512` for their sizes).
    pub struct Geom {
        pub xp: *const f32,
        pub wp: *const f32,
        pub out: *mut f32,
        pub c: usize,
        pub w: usize,
    }

    /// Outputs of pixels `x..x + P` of row `y`, channels `cb..cb + 16 * NB`.
    ///
    /// # Safety
    /// AVX-512F; those pixels and channels exist in the buffers of `g`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub unsafe fn tile512<const P: usize, const NB: usize>(
        g: &Geom,
        y: usize,
        x: usize,
        cb: usize,
    ) {
        let (c, pw) = (g.c, g.w + 2);
        let mut acc = [[_mm512_setzero_ps(); NB]; P];
        for ky in 0..3 {
            for kx in 0..3 {
                let xrow = g.xp.add(((y + ky) * pw + x + kx) * c);
                let wk = g.wp.add((ky * 3 + kx) * c * c + cb);
                for i in 0..c {
                    let wv: [__m512; NB] =
                        std::array::from_fn(|b| _mm512_loadu_ps(wk.add(i * c + 16 * b)));
                    for p in 0..P {
                        let xv = _mm512_set1_ps(*xrow.add(p * c + i));
                        for b in 0..NB {
                            acc[p][b] = _mm512_fmadd_ps(wv[b], xv, acc[p][b]);
                        }
                    }
                }
            }
        }
        for p in 0..P {
            for b in 0..NB {
                _mm512_storeu_ps(g.out.add((y * g.w + x + p) * c + cb + 16 * b), acc[p][b]);
            }
        }
    }

    /// As [`tile512`] with 8-lane blocks.
    ///
    /// # Safety
    /// AVX2 and FMA; those pixels and channels exist in the buffers of `g`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub unsafe fn tile256<const P: usize, const NB: usize>(
        g: &Geom,
        y: usize,
        x: usize,
        cb: usize,
    ) {
        let (c, pw) = (g.c, g.w + 2);
        let mut acc = [[_mm256_setzero_ps(); NB]; P];
        for ky in 0..3 {
            for kx in 0..3 {
                let xrow = g.xp.add(((y + ky) * pw + x + kx) * c);
                let wk = g.wp.add((ky * 3 + kx) * c * c + cb);
                for i in 0..c {
                    let wv: [__m256; NB] =
                        std::array::from_fn(|b| _mm256_loadu_ps(wk.add(i * c + 8 * b)));
                    for p in 0..P {
                        let xv = _mm256_set1_ps(*xrow.add(p * c + i));
                        for b in 0..NB {
                            acc[p][b] = _mm256_fmadd_ps(wv[b], xv, acc[p][b]);
                        }
                    }
                }
            }
        }
        for p in 0..P {
            for b in 0..NB {
                _mm256_storeu_ps(g.out.add((y * g.w + x + p) * c + cb + 8 * b), acc[p][b]);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(clippy::needless_range_loop)] // tiles index accumulators by (row, column)
mod avx2 {
    use crate::nn::dense::{finish, Dense, L};
    use std::arch::x86_64::*;

    /// `m` inputs `a` through `d`, outputs `c`.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA and the slices must hold the dimensions.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn gemm_nt(d: &Dense, a: &[f32], m: usize, c: &mut [f32]) {
        let (b, bias, n, k, relu) = (d.weight, d.bias, d.outputs, d.inputs, d.relu);
        ACC.with(|acc| {
            let mut acc = acc.borrow_mut();
            if acc.len() < m * n * L {
                acc.resize(m * n * L, 0.0);
            }
            let acc = acc.as_mut_ptr();
            let k8 = k - k % L;
            // Sums run over `k` in blocks of KC (the inputs' block then stays in L1),
            // weights outside inputs within a block; each output's lane sums are stored
            // between blocks and continue in the same order, so blocking changes no bit.
            let mut t0 = 0;
            loop {
                let t1 = (t0 + KC).min(k8);
                let mut j = 0;
                while j < n {
                    let nb = if m == 1 {
                        (n - j).min(8)
                    } else {
                        (n - j).min(2)
                    };
                    let mut i = 0;
                    while i < m {
                        let ma = if m - i >= 6 {
                            6
                        } else if m - i >= 4 {
                            4
                        } else if m - i >= 2 {
                            2
                        } else {
                            1
                        };
                        let p = Pass {
                            a,
                            b,
                            bias,
                            n,
                            k,
                            relu,
                            acc,
                            t0,
                            t1,
                            k8,
                        };
                        // SAFETY (every call): rows i..i+ma of `a` and j..j+nb of `b`
                        // exist (ma <= m - i, nb <= n - j) and hold `k` floats each;
                        // `acc` holds m * n * L floats.
                        match (ma, nb) {
                            (6, 2) => p.tile::<6, 2>(i, j, c),
                            (6, _) => p.tile::<6, 1>(i, j, c),
                            (4, 2) => p.tile::<4, 2>(i, j, c),
                            (4, _) => p.tile::<4, 1>(i, j, c),
                            (2, 2) => p.tile::<2, 2>(i, j, c),
                            (2, _) => p.tile::<2, 1>(i, j, c),
                            (_, 8) => p.tile::<1, 8>(i, j, c),
                            (_, 4..=7) => {
                                p.tile::<1, 4>(i, j, c);
                                for jj in j + 4..j + nb {
                                    p.tile::<1, 1>(i, jj, c);
                                }
                            }
                            (_, 2) => p.tile::<1, 2>(i, j, c),
                            (_, 3) => {
                                p.tile::<1, 2>(i, j, c);
                                p.tile::<1, 1>(i, j + 2, c);
                            }
                            _ => p.tile::<1, 1>(i, j, c),
                        }
                        i += ma;
                    }
                    j += nb;
                }
                if t1 >= k8 {
                    break;
                }
                t0 = t1;
            }
        });
    }

    /// Floats of `k` per block.
    const KC: usize = 512;

    thread_local! {
        /// Lane sums carried between blocks of `k` (grown once, then reused).
        static ACC: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    }

    /// One block `t0..t1` of `k` for a tile of outputs.
    struct Pass<'s> {
        a: &'s [f32],
        b: &'s [f32],
        bias: &'s [f32],
        n: usize,
        k: usize,
        relu: bool,
        acc: *mut f32,
        t0: usize,
        t1: usize,
        k8: usize,
    }

    impl Pass<'_> {
        /// Outputs `c[i..i+MA][j..j+NB]`, one 8-lane accumulator each: starts the lane
        /// sums at `t0 == 0`, else continues the stored ones; at the last block reduces,
        /// adds the tail and the bias and writes `c`, else stores the sums.
        ///
        /// # Safety
        /// AVX2 and FMA; rows `i..i+MA` of `a` and `j..j+NB` of `b` hold `k` floats
        /// each, and `acc` holds `L` floats for every output of `c`.
        #[target_feature(enable = "avx2,fma")]
        #[inline]
        unsafe fn tile<const MA: usize, const NB: usize>(&self, i: usize, j: usize, c: &mut [f32]) {
            let (n, k) = (self.n, self.k);
            let ap: [*const f32; MA] = std::array::from_fn(|r| self.a.as_ptr().add((i + r) * k));
            let bp: [*const f32; NB] = std::array::from_fn(|r| self.b.as_ptr().add((j + r) * k));
            let slot = |r: usize, q: usize| self.acc.add(((i + r) * n + j + q) * L);
            let mut acc = [[_mm256_setzero_ps(); NB]; MA];
            if self.t0 > 0 {
                for r in 0..MA {
                    for q in 0..NB {
                        acc[r][q] = _mm256_loadu_ps(slot(r, q));
                    }
                }
            }
            let mut t = self.t0;
            while t < self.t1 {
                let bv: [__m256; NB] = std::array::from_fn(|q| _mm256_loadu_ps(bp[q].add(t)));
                for r in 0..MA {
                    let av = _mm256_loadu_ps(ap[r].add(t));
                    for q in 0..NB {
                        acc[r][q] = _mm256_fmadd_ps(av, bv[q], acc[r][q]);
                    }
                }
                t += L;
            }
            if self.t1 < self.k8 {
                for r in 0..MA {
                    for q in 0..NB {
                        _mm256_storeu_ps(slot(r, q), acc[r][q]);
                    }
                }
                return;
            }
            for r in 0..MA {
                for q in 0..NB {
                    let mut s = reduce(acc[r][q]);
                    for u in self.k8..k {
                        s = (*ap[r].add(u)).mul_add(*bp[q].add(u), s);
                    }
                    c[(i + r) * n + j + q] = finish(s, self.bias[j + q], self.relu);
                }
            }
        }
    }

    /// `((s0 + s4) + (s2 + s6)) + ((s1 + s5) + (s3 + s7))`, as `super::reduce`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn reduce(v: __m256) -> f32 {
        let q = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let h = _mm_add_ps(q, _mm_movehl_ps(q, q));
        let s = _mm_add_ss(h, _mm_shuffle_ps::<1>(h, h));
        _mm_cvtss_f32(s)
    }
}

/// `iters` rounds of 8 independent 8-lane fused multiply-add chains (the peak FMA rate
/// of one core, for the bench's lower bound); returns a sum so the work is kept.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn fma_chains(iters: usize, a: f32, b: f32) -> f32 {
    let mut acc = [[0f32; 8]; 8];
    for _ in 0..iters {
        for chain in acc.iter_mut() {
            for v in chain.iter_mut() {
                *v = v.mul_add(a, b);
            }
        }
    }
    acc.iter().flatten().sum()
}
