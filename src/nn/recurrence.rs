//! The recurrent layers in Rust: the thesis text's depthwise layer as one fused kernel
//! over the feature maps' memory, and the author's full 3 x 3 variants ([`FullRecurrence`]).
use super::kernels;
pub use super::kernels::ConvKernel;
use super::layout::RecurrentConv;
use super::winograd::{self, Winograd};

/// Scratch floats [`recurrence`] needs for maps of `h x w`.
pub fn recurrence_scratch_len(h: usize, w: usize) -> usize {
    3 * (h + 2) * (w + 2)
}

/// The fused recurrence `p(0) = o, p(t+1) = max(o + dw3x3(p(t)), 0)` over `planes`
/// maps of `h x w` (plane `i` uses kernel `i % channels`), zero padding 1, result in
/// `out`; `scratch` holds at least [`recurrence_scratch_len`] floats.
///
/// Each map lives in a zero-bordered `(h + 2) x (w + 2)` buffer, so an iteration is one
/// contiguous pass over the interior span (nine multiply-adds per cell, which
/// vectorise; AVX2 where the CPU has it, never FMA, so every CPU computes the same
/// bits), then re-zeroing of the border cells the span crosses. A map that reaches an
/// exact fixed point (`p(t+1) == p(t)` bit for bit) stops early: further iterations
/// could only reproduce it.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn recurrence(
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
    kernels::recurrence(o, kernel, planes, channels, h, w, iters, scratch, out);
}

/// A full 3 x 3 convolution `c -> c`, stride 1, zero padding 1, no bias, channels last:
/// `out[(y * w + x) * c + o] = sum over (ky, kx, i), in that order, of
/// wp[((ky * 3 + kx) * c + i) * c + o] * xp[((y + ky) * (w + 2) + x + kx) * c + i]`,
/// each term one fused multiply-add onto the running sum (from 0). `xp` is the input
/// with a zero border, `(h + 2) x (w + 2) x c`; `wp` the weights `[ky][kx][in][out]`.
///
/// Panics if a slice is too short or the path cannot run here ([`ConvKernel::available`]).
#[allow(clippy::too_many_arguments)]
pub fn conv3x3(
    kernel: ConvKernel,
    xp: &[f32],
    wp: &[f32],
    c: usize,
    h: usize,
    w: usize,
    out: &mut [f32],
) {
    assert!(xp.len() >= (h + 2) * (w + 2) * c && wp.len() >= 9 * c * c);
    assert!(out.len() >= h * w * c && kernel.available(c));
    match kernel {
        ConvKernel::Portable => conv3x3_portable(xp, wp, c, h, w, out),
        simd => kernels::conv3x3(simd, xp, wp, c, h, w, out),
    }
}

fn conv3x3_portable(xp: &[f32], wp: &[f32], c: usize, h: usize, w: usize, out: &mut [f32]) {
    let pw = w + 2;
    for y in 0..h {
        for x in 0..w {
            let o = &mut out[(y * w + x) * c..(y * w + x + 1) * c];
            o.fill(0.0);
            for ky in 0..3 {
                for kx in 0..3 {
                    let at = ((y + ky) * pw + x + kx) * c;
                    let px = &xp[at..at + c];
                    let wk = &wp[(ky * 3 + kx) * c * c..(ky * 3 + kx + 1) * c * c];
                    for (i, &v) in px.iter().enumerate() {
                        for (s, &wv) in o.iter_mut().zip(&wk[i * c..(i + 1) * c]) {
                            *s = wv.mul_add(v, *s);
                        }
                    }
                }
            }
        }
    }
}

/// The order of the maps [`FullRecurrence::run_maps`] reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapOrder {
    /// `[c][h][w]` (libtorch's feature maps).
    ChannelMajor,
    /// `[h][w][c]` (the `direct` convolutions' layout).
    ChannelsLast,
}

/// How the author's variants combine the convolution with the previous state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FullRule {
    /// `r = r + conv(r)` (`released`; `evolvable` for its active features).
    Residual,
    /// `r = ReLU(conv(r) + t)` (`iotas`).
    Iotas,
    /// `r = conv(r) + t` (`iotas-linear`).
    IotasLinear,
}

/// `max(v, 0)` as the vector code computes it (`v > 0 ? v : 0`, NaN gives 0).
#[inline(always)]
fn relu(v: f32) -> f32 {
    if v > 0.0 {
        v
    } else {
        0.0
    }
}

/// The author's recurrent layers on one input's conv1 maps, with the buffers they need
/// (allocated once).
pub struct FullRecurrence {
    c: usize,
    h: usize,
    w: usize,
    /// The padded state's columns: `w + 2` (direct) or whole Winograd tiles plus 2.
    pw: usize,
    /// Current and next state, channels last with a zero border.
    cur: Vec<f32>,
    nxt: Vec<f32>,
    /// The convolution's output, channels last.
    acc: Vec<f32>,
    /// `t = m * o`, channels last (`iotas`).
    base: Vec<f32>,
    /// The weights repacked `[ky][kx][in][out]` (direct).
    wp: Vec<f32>,
    /// The weights `wp` or `wino` was last prepared from (`[out][in][3][3]`): a forward
    /// pass with the same weights (every step of an individual's episodes) reuses them.
    loaded: Vec<f32>,
    /// The Winograd buffers and transformed weights (`RecurrentConv::Winograd`).
    wino: Option<Winograd>,
    kernel: ConvKernel,
}

impl FullRecurrence {
    /// Buffers for `c` maps of `h x w`, computed with the direct convolution and the
    /// fastest path of this CPU.
    pub fn new(c: usize, h: usize, w: usize) -> Self {
        Self::with_conv(c, h, w, RecurrentConv::Direct)
    }

    /// As [`FullRecurrence::new`] with the convolution algorithm `conv`.
    pub fn with_conv(c: usize, h: usize, w: usize, conv: RecurrentConv) -> Self {
        let (ph, pw) = match conv {
            RecurrentConv::Direct => (h + 2, w + 2),
            RecurrentConv::Winograd => winograd::padded(h, w),
        };
        let padded = ph * pw * c;
        Self {
            c,
            h,
            w,
            pw,
            cur: vec![0.0; padded],
            nxt: vec![0.0; padded],
            acc: vec![0.0; h * w * c],
            base: vec![0.0; h * w * c],
            wp: vec![0.0; 9 * c * c],
            loaded: Vec::new(),
            wino: (conv == RecurrentConv::Winograd).then(|| Winograd::new(c, h, w)),
            kernel: ConvKernel::best(c),
        }
    }

    /// The convolution algorithm.
    pub fn conv(&self) -> RecurrentConv {
        if self.wino.is_some() {
            RecurrentConv::Winograd
        } else {
            RecurrentConv::Direct
        }
    }

    /// Prepares `weight` (`[out][in][3][3]`) for the convolutions unless it is the one
    /// prepared last (compared bit for bit: 9 C^2 floats, against the Winograd transform's
    /// 25 C^2 f64 sums or the repacking).
    fn load(&mut self, weight: &[f32]) {
        let c = self.c;
        let weight = &weight[..9 * c * c];
        let same = self.loaded.len() == weight.len()
            && self
                .loaded
                .iter()
                .zip(weight)
                .all(|(a, b)| a.to_bits() == b.to_bits());
        if same {
            return;
        }
        match self.wino.as_mut() {
            Some(wg) => wg.load(weight),
            None => {
                for co in 0..c {
                    for ci in 0..c {
                        for k in 0..9 {
                            self.wp[(k * c + ci) * c + co] = weight[(co * c + ci) * 9 + k];
                        }
                    }
                }
            }
        }
        self.loaded.clear();
        self.loaded.extend_from_slice(weight);
    }

    /// Uses `kernel` from now on (tests and the bench); panics if it cannot run here.
    pub fn set_kernel(&mut self, kernel: ConvKernel) {
        assert!(
            kernel.available(self.c),
            "{kernel:?} cannot run on this CPU"
        );
        self.kernel = kernel;
    }

    /// The path in use.
    pub fn kernel(&self) -> ConvKernel {
        self.kernel
    }

    /// Runs the layer on `o` (`[c][h][w]`, one input) into `out` (same shape):
    /// [`FullRecurrence::run_maps`] in channel-major order.
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &mut self,
        rule: FullRule,
        o: &[f32],
        weight: &[f32],
        mult: &[f32],
        counts: Option<&[usize]>,
        iters: usize,
        out: &mut [f32],
    ) {
        self.run_maps(
            MapOrder::ChannelMajor,
            rule,
            o,
            weight,
            mult,
            counts,
            iters,
            out,
        );
    }

    /// Runs the layer on `o` (one input's `c` maps of `h x w`, in the order `maps`) into
    /// `out` (same shape and order), with the final ReLU: `iters` convolutions of `weight`
    /// (`[out][in][3][3]`) combined by `rule` (`mult`: the multiplier `m` of the iotas
    /// rules). With `counts` (`evolvable`), iteration `i` updates only the features `f`
    /// with `counts[f] > i` (the others' weights are zero in the author's code, so they
    /// keep their value), and the loop stops once no feature is active. Both orders
    /// compute the same operations, so the same bits: channels last (the direct
    /// convolutions' layout) saves moving the maps to channel-major order and back.
    #[allow(clippy::too_many_arguments)]
    pub fn run_maps(
        &mut self,
        maps: MapOrder,
        rule: FullRule,
        o: &[f32],
        weight: &[f32],
        mult: &[f32],
        counts: Option<&[usize]>,
        iters: usize,
        out: &mut [f32],
    ) {
        let hwc = maps == MapOrder::ChannelsLast;
        let (c, h, w) = (self.c, self.h, self.w);
        let pw = self.pw;
        let plane = h * w;
        assert!(o.len() >= plane * c && out.len() >= plane * c);
        self.load(weight);
        // Only the interiors are ever written: the borders (and Winograd's extension to
        // whole tiles) of both states stay zero from their allocation.
        let at_of = |p: usize| ((p / w + 1) * pw + p % w + 1) * c;
        for p in 0..plane {
            let at = at_of(p);
            let dst = &mut self.cur[at..at + c];
            if hwc {
                dst.copy_from_slice(&o[p * c..(p + 1) * c]);
            } else {
                for (f, v) in dst.iter_mut().enumerate() {
                    *v = o[f * plane + p];
                }
            }
        }
        if rule != FullRule::Residual {
            for p in 0..plane {
                let at = at_of(p);
                let src = &self.cur[at..at + c];
                for ((b, &m), &v) in self.base[p * c..(p + 1) * c].iter_mut().zip(mult).zip(src) {
                    *b = m * v;
                }
            }
        }
        for i in 0..iters {
            if let Some(n) = counts {
                if n.iter().all(|&k| k <= i) {
                    break;
                }
            }
            match self.wino.as_mut() {
                Some(wg) => wg.conv(self.kernel, &self.cur, &mut self.acc),
                None => conv3x3(self.kernel, &self.cur, &self.wp, c, h, w, &mut self.acc),
            }
            for y in 0..h {
                for x in 0..w {
                    let at = ((y + 1) * pw + x + 1) * c;
                    let p = (y * w + x) * c;
                    let prev = &self.cur[at..at + c];
                    let next = &mut self.nxt[at..at + c];
                    let acc = &self.acc[p..p + c];
                    match (rule, counts) {
                        (FullRule::Residual, None) => {
                            for f in 0..c {
                                next[f] = prev[f] + acc[f];
                            }
                        }
                        (FullRule::Residual, Some(n)) => {
                            for f in 0..c {
                                next[f] = if n[f] > i { prev[f] + acc[f] } else { prev[f] };
                            }
                        }
                        (FullRule::Iotas, _) => {
                            for f in 0..c {
                                next[f] = relu(acc[f] + self.base[p + f]);
                            }
                        }
                        (FullRule::IotasLinear, _) => {
                            for f in 0..c {
                                next[f] = acc[f] + self.base[p + f];
                            }
                        }
                    }
                }
            }
            std::mem::swap(&mut self.cur, &mut self.nxt);
        }
        for p in 0..plane {
            let at = at_of(p);
            let src = &self.cur[at..at + c];
            if hwc {
                for (d, &v) in out[p * c..(p + 1) * c].iter_mut().zip(src) {
                    *d = relu(v);
                }
            } else {
                for (f, &v) in src.iter().enumerate() {
                    out[f * plane + p] = relu(v);
                }
            }
        }
    }
}
