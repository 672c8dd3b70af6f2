//! Every SIMD kernel of the networks, the only `unsafe` code of `nn` besides the tensor
//! views: each function here is compiled for a target feature and may only be called
//! once the caller has checked at run time that the CPU has it (see the `# Safety`
//! section of each). Each kernel computes exactly the same operations as its portable
//! twin in `dense` or `recurrence` (tested there), so the dispatch never changes a bit.
//! The full 3 x 3 convolution kernels keep the portable path's order of fused
//! multiply-adds per output, so AVX-512, AVX2 and plain Rust agree bit for bit.
#[cfg(target_arch = "x86_64")]
pub use avx2::{gemm_nt, gemm_nt_pairs};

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

/// A driver of the full 3 x 3 convolution over one tile function: the channels in
/// blocks of two (or one) vectors, each row in tiles of `$p` pixels (then single ones).
#[cfg(target_arch = "x86_64")]
macro_rules! conv3x3_driver {
    ($(#[$doc:meta])* $name:ident, $feature:literal, $tile:ident, $lanes:literal, $p:literal) => {
        $(#[$doc])*
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        pub unsafe fn $name(xp: &[f32], wp: &[f32], c: usize, h: usize, w: usize, out: &mut [f32]) {
            let g = conv::Geom {
                xp: xp.as_ptr(),
                wp: wp.as_ptr(),
                out: out.as_mut_ptr(),
                c,
                w,
            };
            let mut cb = 0;
            while cb < c {
                let two = c - cb >= 2 * $lanes;
                for y in 0..h {
                    let mut x = 0;
                    while x < w {
                        let p = if w - x >= $p { $p } else { 1 };
                        // SAFETY (every call): pixels x..x + p of row y and channels
                        // cb..cb + lanes * NB exist (p <= w - x, NB blocks fit in c - cb).
                        match (p, two) {
                            ($p, true) => conv::$tile::<$p, 2>(&g, y, x, cb),
                            ($p, false) => conv::$tile::<$p, 1>(&g, y, x, cb),
                            (_, true) => conv::$tile::<1, 2>(&g, y, x, cb),
                            (_, false) => conv::$tile::<1, 1>(&g, y, x, cb),
                        }
                        x += p;
                    }
                }
                cb += if two { 2 * $lanes } else { $lanes };
            }
        }
    };
}

conv3x3_driver!(
    /// The full 3 x 3 convolution of [`super::recurrence::conv3x3`] with AVX-512F: tiles
    /// of 7 pixels of a row by 2 blocks of 16 output channels, one accumulator each; for
    /// each `(ky, kx, in)` in order, the weights' blocks are loaded once and each pixel's
    /// input broadcast, and one fused multiply-add per accumulator continues the sum.
    /// Every output is therefore the portable path's chain of `mul_add`s, bit for bit.
    ///
    /// # Safety
    /// The CPU must support AVX-512F, `c % 16 == 0`, and the slices must hold at least
    /// `(h + 2) * (w + 2) * c` (`xp`), `9 * c * c` (`wp`) and `h * w * c` (`out`) floats.
    conv3x3_avx512, "avx512f", tile512, 16, 7
);
conv3x3_driver!(
    /// As [`conv3x3_avx512`] with AVX2 and FMA: 8 lanes, tiles of 5 pixels by 2 blocks.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA, `c % 8 == 0`, and the slices must hold the
    /// sizes of [`conv3x3_avx512`].
    conv3x3_avx2, "avx2,fma", tile256, 8, 5
);

/// Picks the `direct::tile` instance for `$p` pixels by `$nb` channel blocks.
#[cfg(target_arch = "x86_64")]
macro_rules! direct_tile {
    ($f:ident, $p:expr, $nb:expr, $args:tt) => {
        match $nb {
            2 => direct_tile!(@p $f, 2, $p, $args; 1 2 3 4 5 6 7 8 9 10 11 12),
            _ => direct_tile!(@p $f, 1, $p, $args; 1 2 3 4 5 6 7 8 9 10 11 12),
        }
    };
    (@p $f:ident, $nb:literal, $p:expr, $args:tt; $($n:literal)*) => {
        match $p {
            $($n => direct::$f::<$n, $nb> $args,)*
            _ => unreachable!("tile sizes are bounded by the callers"),
        }
    };
}

/// [`super::direct::DirectConv::run`] with AVX-512F: tiles of up to 12 output pixels
/// by 1 or 2 blocks of 16 output channels, one accumulator each;
/// for each weight row the blocks are loaded once and each pixel's input broadcast, one
/// fused multiply-add per accumulator continuing the sum, in the portable path's order.
///
/// # Safety
/// The CPU must support AVX-512F, `conv.cout % 16 == 0`, `xp` must hold the padded
/// input and `out` the output of `conv`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub unsafe fn direct_avx512(conv: &super::direct::DirectConv, xp: &[f32], out: &mut [f32]) {
    let (nq, cout) = (conv.at.len(), conv.cout);
    let (xp, out) = (xp.as_ptr(), out.as_mut_ptr());
    let mut cb = 0;
    while cb < cout {
        // Two blocks by 12 pixels: 24 accumulators, and each weight vector loaded once
        // per 12 pixels (the weights of the larger layers live in L2).
        let nb = if cout - cb >= 32 { 2 } else { 1 };
        let most = 12;
        let mut q = 0;
        while q < nq {
            let p = (nq - q).min(most);
            // SAFETY: pixels q..q + p and channels cb..cb + 16 * nb exist.
            direct_tile!(tile512, p, nb, (conv, xp, out, q, cb));
            q += p;
        }
        cb += 16 * nb;
    }
}

/// As [`direct_avx512`] with AVX2 and FMA: 8 lanes, tiles of up to 6 pixels by 1 or 2
/// blocks.
///
/// # Safety
/// The CPU must support AVX2 and FMA, `conv.cout % 8 == 0`, and the slices must hold
/// the sizes of [`direct_avx512`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn direct_avx2(conv: &super::direct::DirectConv, xp: &[f32], out: &mut [f32]) {
    let (nq, cout) = (conv.at.len(), conv.cout);
    let (xp, out) = (xp.as_ptr(), out.as_mut_ptr());
    let mut cb = 0;
    while cb < cout {
        let nb = if cout - cb >= 16 { 2 } else { 1 };
        let mut q = 0;
        while q < nq {
            let p = (nq - q).min(6);
            // SAFETY: pixels q..q + p and channels cb..cb + 8 * nb exist.
            direct_tile!(tile256, p, nb, (conv, xp, out, q, cb));
            q += p;
        }
        cb += 8 * nb;
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(clippy::needless_range_loop)] // tiles index accumulators by (pixel, block)
mod direct {
    use crate::nn::direct::DirectConv;
    use std::arch::x86_64::*;

    /// One tile function per vector width: the same loop, other intrinsics.
    macro_rules! tile {
        ($(#[$doc:meta])* $name:ident, $feature:literal, $v:ty, $lanes:literal,
         $zero:ident, $load:ident, $set1:ident, $fmadd:ident, $add:ident, $max:ident, $store:ident) => {
            $(#[$doc])*
            #[target_feature(enable = $feature)]
            #[inline]
            pub unsafe fn $name<const P: usize, const NB: usize>(
                c: &DirectConv,
                xp: *const f32,
                out: *mut f32,
                q: usize,
                cb: usize,
            ) {
                let (k, cin, cout) = (c.k, c.cin, c.cout);
                let row = k * cin;
                let at: [*const f32; P] = std::array::from_fn(|p| xp.add(c.at[q + p]));
                let mut acc: [[$v; NB]; P] = [[$zero(); NB]; P];
                for ky in 0..k {
                    let xo = ky * c.pw * cin;
                    let wk = c.packed.as_ptr().add(ky * row * cout + cb);
                    for j in 0..row {
                        let wv: [$v; NB] =
                            std::array::from_fn(|b| $load(wk.add(j * cout + $lanes * b)));
                        for p in 0..P {
                            let xv = $set1(*at[p].add(xo + j));
                            for b in 0..NB {
                                acc[p][b] = $fmadd(wv[b], xv, acc[p][b]);
                            }
                        }
                    }
                }
                let zero = $zero();
                for b in 0..NB {
                    let bv = $load(c.bias.as_ptr().add(cb + $lanes * b));
                    for p in 0..P {
                        let v = $add(acc[p][b], bv);
                        $store(out.add((q + p) * cout + cb + $lanes * b), $max(v, zero));
                    }
                }
            }
        };
    }

    tile!(
        /// Outputs of pixels `q..q + P`, channels `cb..cb + 16 * NB`: one accumulator
        /// each; per weight row the blocks are loaded once and each pixel's input
        /// broadcast, one fused multiply-add per accumulator; then `+ bias`, ReLU.
        ///
        /// # Safety
        /// AVX-512F; those pixels and channels exist, `xp` and `out` hold `c`'s buffers.
        tile512, "avx512f", __m512, 16, _mm512_setzero_ps, _mm512_loadu_ps, _mm512_set1_ps,
        _mm512_fmadd_ps, _mm512_add_ps, _mm512_max_ps, _mm512_storeu_ps
    );
    tile!(
        /// As [`tile512`] with 8-lane blocks.
        ///
        /// # Safety
        /// AVX2 and FMA; those pixels and channels exist, `xp` and `out` hold `c`'s buffers.
        tile256, "avx2,fma", __m256, 8, _mm256_setzero_ps, _mm256_loadu_ps, _mm256_set1_ps,
        _mm256_fmadd_ps, _mm256_add_ps, _mm256_max_ps, _mm256_storeu_ps
    );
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

    /// One tile function per vector width: the same loop, other intrinsics.
    macro_rules! tile {
        ($(#[$doc:meta])* $name:ident, $feature:literal, $v:ty, $lanes:literal,
         $zero:ident, $load:ident, $set1:ident, $fmadd:ident, $store:ident) => {
            $(#[$doc])*
            #[target_feature(enable = $feature)]
            #[inline]
            pub unsafe fn $name<const P: usize, const NB: usize>(
                g: &Geom,
                y: usize,
                x: usize,
                cb: usize,
            ) {
                let (c, pw) = (g.c, g.w + 2);
                let mut acc: [[$v; NB]; P] = [[$zero(); NB]; P];
                for ky in 0..3 {
                    for kx in 0..3 {
                        let xrow = g.xp.add(((y + ky) * pw + x + kx) * c);
                        let wk = g.wp.add((ky * 3 + kx) * c * c + cb);
                        for i in 0..c {
                            let wv: [$v; NB] =
                                std::array::from_fn(|b| $load(wk.add(i * c + $lanes * b)));
                            for p in 0..P {
                                let xv = $set1(*xrow.add(p * c + i));
                                for b in 0..NB {
                                    acc[p][b] = $fmadd(wv[b], xv, acc[p][b]);
                                }
                            }
                        }
                    }
                }
                for p in 0..P {
                    for b in 0..NB {
                        $store(g.out.add((y * g.w + x + p) * c + cb + $lanes * b), acc[p][b]);
                    }
                }
            }
        };
    }

    tile!(
        /// Outputs of pixels `x..x + P` of row `y`, channels `cb..cb + 16 * NB`.
        ///
        /// # Safety
        /// AVX-512F; those pixels and channels exist in the buffers of `g`.
        tile512, "avx512f", __m512, 16, _mm512_setzero_ps, _mm512_loadu_ps, _mm512_set1_ps,
        _mm512_fmadd_ps, _mm512_storeu_ps
    );
    tile!(
        /// As [`tile512`] with 8-lane blocks.
        ///
        /// # Safety
        /// AVX2 and FMA; those pixels and channels exist in the buffers of `g`.
        tile256, "avx2,fma", __m256, 8, _mm256_setzero_ps, _mm256_loadu_ps, _mm256_set1_ps,
        _mm256_fmadd_ps, _mm256_storeu_ps
    );
}

#[cfg(target_arch = "x86_64")]
#[allow(clippy::needless_range_loop)] // tiles index accumulators by (row, column)
mod avx2 {
    use crate::nn::dense::{finish, Dense, L};
    use std::arch::x86_64::*;

    /// `m` inputs `a` through `d`, outputs `c`.
    ///
    /// Whole rows per tile: the hardware prefetchers stream the weights best along
    /// them, and a batch's inputs stay in L2. Blocks of `k` that keep the inputs in L1
    /// (carrying the lane sums between blocks) cut each row into short streams and
    /// measured about 1.9x slower at batch 8 on an AMD Zen 3. Tiles of 4 inputs by 3
    /// outputs (12 accumulators, 7 loads per 12 fused multiply-adds) for batches;
    /// 1 input by 8 outputs for one.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA and the slices must hold the dimensions.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn gemm_nt(d: &Dense, a: &[f32], m: usize, c: &mut [f32]) {
        let p = Pass {
            a,
            b: d.weight,
            bias: d.bias,
            n: d.outputs,
            k: d.inputs,
            relu: d.relu,
            k8: d.inputs - d.inputs % L,
        };
        let n = p.n;
        let mut j = 0;
        while j < n {
            let nb = (n - j).min(if m == 1 { 8 } else { 3 });
            let mut i = 0;
            while i < m {
                let ma = match m - i {
                    4.. => 4,
                    2 | 3 => 2,
                    _ => 1,
                };
                // SAFETY (every call): rows i..i+ma of `a` and j..j+nb of `b` exist
                // (ma <= m - i, nb <= n - j) and hold `k` floats each.
                match (ma, nb) {
                    (4, 3) => p.tile::<4, 3>(i, j, c),
                    (4, 2) => p.tile::<4, 2>(i, j, c),
                    (4, _) => p.tile::<4, 1>(i, j, c),
                    (2, 3) => p.tile::<2, 3>(i, j, c),
                    (2, 2) => p.tile::<2, 2>(i, j, c),
                    (2, _) => p.tile::<2, 1>(i, j, c),
                    (_, 8) => p.tile::<1, 8>(i, j, c),
                    (_, 4..=7) => {
                        p.tile::<1, 4>(i, j, c);
                        for jj in j + 4..j + nb {
                            p.tile::<1, 1>(i, jj, c);
                        }
                    }
                    (_, 3) => p.tile::<1, 3>(i, j, c),
                    (_, 2) => p.tile::<1, 2>(i, j, c),
                    _ => p.tile::<1, 1>(i, j, c),
                }
                i += ma;
            }
            j += nb;
        }
    }

    /// As [`gemm_nt`] with AVX-512F, two inputs per 16-lane register: the low half holds
    /// the eight lane sums of input `2r`, the high half those of input `2r + 1`, each lane
    /// continuing exactly the chain of fused multiply-adds that [`gemm_nt`] and the
    /// portable path compute for that output (the weights' 8 floats are broadcast to both
    /// halves), so the bits are the same; then each half is reduced as there. The pairs'
    /// inputs are first interleaved by 8 floats, so one load fills a register. Twice the
    /// multiply-adds per instruction of [`gemm_nt`], which a batch is bound by; whole
    /// rows per pass, so the weights stream once and the inputs stay in L2. An odd last
    /// input goes through [`gemm_nt`].
    ///
    /// # Safety
    /// The CPU must support AVX-512F, AVX2 and FMA and the slices must hold the
    /// dimensions.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub unsafe fn gemm_nt_pairs(d: &Dense, a: &[f32], m: usize, c: &mut [f32]) {
        let (n, k) = (d.outputs, d.inputs);
        let (pairs, k8) = (m / 2, k - k % L);
        if pairs > 0 {
            PACKED.with(|packed| {
                let mut packed = packed.borrow_mut();
                if packed.len() < 2 * pairs * k8 {
                    packed.resize(2 * pairs * k8, 0.0);
                }
                for r in 0..pairs {
                    let (x0, x1) = (&a[2 * r * k..], &a[(2 * r + 1) * k..]);
                    let dst = &mut packed[2 * r * k8..2 * (r + 1) * k8];
                    for (u, d16) in dst.chunks_exact_mut(2 * L).enumerate() {
                        d16[..L].copy_from_slice(&x0[u * L..(u + 1) * L]);
                        d16[L..].copy_from_slice(&x1[u * L..(u + 1) * L]);
                    }
                }
                let p = Pairs {
                    d,
                    a,
                    packed: packed.as_ptr(),
                    k8,
                };
                let mut j = 0;
                while j < n {
                    let nb = (n - j).min(6);
                    let mut i = 0;
                    while i < pairs {
                        let ma = (pairs - i).min(4);
                        // SAFETY (every call): pairs i..i+ma (inputs up to 2(i+ma) <= m)
                        // and outputs j..j+nb exist.
                        macro_rules! go {
                            ($($m:literal)*) => {
                                match (ma, nb) {
                                    $(($m, 6) => p.tile::<$m, 6>(i, j, c),
                                      ($m, 5) => p.tile::<$m, 5>(i, j, c),
                                      ($m, 4) => p.tile::<$m, 4>(i, j, c),
                                      ($m, 3) => p.tile::<$m, 3>(i, j, c),
                                      ($m, 2) => p.tile::<$m, 2>(i, j, c),
                                      ($m, _) => p.tile::<$m, 1>(i, j, c),)*
                                    _ => unreachable!("at most 4 pairs"),
                                }
                            };
                        }
                        go!(1 2 3 4);
                        i += ma;
                    }
                    j += nb;
                }
            });
        }
        if m % 2 == 1 {
            let last = m - 1;
            gemm_nt(d, &a[last * k..], 1, &mut c[last * n..]);
        }
    }

    /// The operands of [`gemm_nt_pairs`].
    struct Pairs<'s> {
        d: &'s Dense<'s>,
        a: &'s [f32],
        /// Pair `r`'s inputs interleaved by 8: `[a(2r)[t..t+8], a(2r+1)[t..t+8], ...]`.
        packed: *const f32,
        k8: usize,
    }

    impl Pairs<'_> {
        /// Outputs of inputs `2i..2i + 2MA` and outputs `j..j+NB`, one 16-lane
        /// accumulator per pair and output.
        ///
        /// # Safety
        /// AVX-512F, AVX2 and FMA; those inputs and outputs exist in the operands.
        #[target_feature(enable = "avx512f,avx2,fma")]
        #[inline]
        unsafe fn tile<const MA: usize, const NB: usize>(&self, i: usize, j: usize, c: &mut [f32]) {
            let (n, k, k8) = (self.d.outputs, self.d.inputs, self.k8);
            let bp: [*const f32; NB] =
                std::array::from_fn(|q| self.d.weight.as_ptr().add((j + q) * k));
            let xp: [*const f32; MA] = std::array::from_fn(|r| self.packed.add(2 * (i + r) * k8));
            let mut acc = [[_mm512_setzero_ps(); NB]; MA];
            let mut t = 0;
            while t < k8 {
                let bv: [__m512; NB] = std::array::from_fn(|q| {
                    let w = _mm256_castps_pd(_mm256_loadu_ps(bp[q].add(t)));
                    _mm512_castpd_ps(_mm512_broadcast_f64x4(w))
                });
                for r in 0..MA {
                    let av = _mm512_loadu_ps(xp[r].add(2 * t));
                    for q in 0..NB {
                        acc[r][q] = _mm512_fmadd_ps(av, bv[q], acc[r][q]);
                    }
                }
                t += L;
            }
            for r in 0..MA {
                for h in 0..2 {
                    let input = 2 * (i + r) + h;
                    let ap = self.a.as_ptr().add(input * k);
                    for q in 0..NB {
                        let v = _mm512_castps_pd(acc[r][q]);
                        let half = if h == 0 {
                            _mm512_castpd512_pd256(v)
                        } else {
                            _mm512_extractf64x4_pd::<1>(v)
                        };
                        let mut s = reduce(_mm256_castpd_ps(half));
                        for u in k8..k {
                            s = (*ap.add(u)).mul_add(*bp[q].add(u), s);
                        }
                        c[input * n + j + q] = finish(s, self.d.bias[j + q], self.d.relu);
                    }
                }
            }
        }
    }

    thread_local! {
        /// The interleaved inputs of [`gemm_nt_pairs`] (grown once, then reused).
        static PACKED: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    }

    /// The operands of [`gemm_nt`].
    struct Pass<'s> {
        a: &'s [f32],
        b: &'s [f32],
        bias: &'s [f32],
        n: usize,
        k: usize,
        relu: bool,
        k8: usize,
    }

    impl Pass<'_> {
        /// Outputs `c[i..i+MA][j..j+NB]`, one 8-lane accumulator each over the whole
        /// rows; then the reduction, the tail and the bias.
        ///
        /// # Safety
        /// AVX2 and FMA; rows `i..i+MA` of `a` and `j..j+NB` of `b` hold `k` floats
        /// each.
        #[target_feature(enable = "avx2,fma")]
        #[inline]
        unsafe fn tile<const MA: usize, const NB: usize>(&self, i: usize, j: usize, c: &mut [f32]) {
            let (n, k) = (self.n, self.k);
            let ap: [*const f32; MA] = std::array::from_fn(|r| self.a.as_ptr().add((i + r) * k));
            let bp: [*const f32; NB] = std::array::from_fn(|r| self.b.as_ptr().add((j + r) * k));
            let mut acc = [[_mm256_setzero_ps(); NB]; MA];
            let mut t = 0;
            while t < self.k8 {
                let bv: [__m256; NB] = std::array::from_fn(|q| _mm256_loadu_ps(bp[q].add(t)));
                for r in 0..MA {
                    let av = _mm256_loadu_ps(ap[r].add(t));
                    for q in 0..NB {
                        acc[r][q] = _mm256_fmadd_ps(av, bv[q], acc[r][q]);
                    }
                }
                t += L;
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

/// As [`fma_chains`] with AVX-512F: 12 independent 16-lane chains (enough to cover the
/// fused multiply-add latency on both FMA units).
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub unsafe fn fma_chains512(iters: usize, a: f32, b: f32) -> f32 {
    use std::arch::x86_64::*;
    let (va, vb) = (_mm512_set1_ps(a), _mm512_set1_ps(b));
    let mut acc = [_mm512_setzero_ps(); 12];
    for _ in 0..iters {
        for v in acc.iter_mut() {
            *v = _mm512_fmadd_ps(*v, va, vb);
        }
    }
    let mut s = 0.0;
    for v in acc {
        s += _mm512_reduce_add_ps(v);
    }
    s
}

/// The Winograd input transform ([`super::winograd::input_body`]) on the path `kernel`
/// (`tmp` is the portable path's scratch): the SIMD paths do its operations on 8 or 16
/// channels at a time with intrinsics, so every path computes the portable bits.
///
/// Panics if `kernel` cannot run here.
pub fn winograd_input(
    kernel: super::recurrence::ConvKernel,
    g: &super::winograd::Group,
    xp: &[f32],
    tmp: &mut [f32],
    v: &mut [f32],
) {
    use super::recurrence::ConvKernel;
    assert!(kernel.available(g.c), "{kernel:?} cannot run here");
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked AVX2, FMA and `c % 8 == 0`; the body asserts the
        // slices' lengths.
        ConvKernel::Avx2 => unsafe { wino_input_avx2(g, xp, v) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked AVX-512F and `c % 16 == 0`; lengths as above.
        ConvKernel::Avx512 => unsafe { wino_input_avx512(g, xp, v) },
        _ => super::winograd::input_body(g, xp, tmp, v),
    }
}

/// The Winograd output transform ([`super::winograd::output_body`]) on the path
/// `kernel`, as [`winograd_input`].
///
/// Panics if `kernel` cannot run here.
pub fn winograd_output(
    kernel: super::recurrence::ConvKernel,
    g: &super::winograd::Group,
    m: &[f32],
    tmp: &mut [f32],
    out: &mut [f32],
) {
    use super::recurrence::ConvKernel;
    assert!(kernel.available(g.c), "{kernel:?} cannot run here");
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked AVX2, FMA and `c % 8 == 0`; the body asserts the
        // slices' lengths.
        ConvKernel::Avx2 => unsafe { wino_output_avx2(g, m, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked AVX-512F and `c % 16 == 0`; lengths as above.
        ConvKernel::Avx512 => unsafe { wino_output_avx512(g, m, out) },
        _ => super::winograd::output_body(g, m, tmp, out),
    }
}

/// One Winograd input and output transform per vector width, with intrinsics (the
/// compiler does not vectorise the portable bodies): the operations of
/// [`super::winograd::bt`] and [`super::winograd::at`] in their order, on `$lanes`
/// channels at a time, so the portable bits.
#[cfg(target_arch = "x86_64")]
macro_rules! wino_transforms {
    ($input:ident, $output:ident, $feature:literal, $v:ty, $lanes:literal, $load:ident,
     $store:ident, $add:ident, $sub:ident, $mul:ident, $set1:ident) => {
        /// [`super::winograd::input_body`] on `$lanes` channels at a time.
        ///
        /// # Safety
        /// The CPU has the target features; `g.c` is a multiple of the lanes; the slices
        /// hold `g`'s window and transformed tiles.
        #[target_feature(enable = $feature)]
        unsafe fn $input(g: &super::winograd::Group, xp: &[f32], v: &mut [f32]) {
            use std::arch::x86_64::*;
            let c = g.c;
            assert!(xp.len() >= (g.pw * (3 * (g.t0 + g.n).div_ceil(g.tw) + 2)) * c);
            assert!(v.len() >= 25 * g.stride * c);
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

        /// [`super::winograd::output_body`] on `$lanes` channels at a time.
        ///
        /// # Safety
        /// As the input transform; `out` holds the `h x w x c` map.
        #[target_feature(enable = $feature)]
        unsafe fn $output(g: &super::winograd::Group, m: &[f32], out: &mut [f32]) {
            use std::arch::x86_64::*;
            let c = g.c;
            assert!(m.len() >= 25 * g.stride * c && out.len() >= g.h * g.w * c);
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

/// The Winograd products of one point: `m[r * c + o] = sum over i` (from 0, one fused
/// multiply-add each, in increasing `i`) `of u[i * c + o] * v[r * c + i]`, for `rows`
/// rows (tiles), on the path `kernel`. The SIMD paths vectorise across `o` only (tiles of
/// rows by one or two vectors of outputs, each row's input broadcast), so they give the
/// portable path's bits.
///
/// Panics if a slice is too short or `kernel` cannot run here.
pub fn winograd_gemm(
    kernel: super::recurrence::ConvKernel,
    v: &[f32],
    u: &[f32],
    rows: usize,
    c: usize,
    m: &mut [f32],
) {
    use super::recurrence::ConvKernel;
    assert!(v.len() >= rows * c && m.len() >= rows * c && u.len() >= c * c);
    assert!(kernel.available(c), "{kernel:?} cannot run here");
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked AVX2, FMA and `c % 8 == 0`; the lengths above.
        ConvKernel::Avx2 => unsafe { wino_gemm_avx2(v, u, rows, c, m) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked AVX-512F and `c % 16 == 0`; the lengths above.
        ConvKernel::Avx512 => unsafe { wino_gemm_avx512(v, u, rows, c, m) },
        _ => super::winograd::gemm_portable(v, u, rows, c, m),
    }
}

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
