//! The thesis text's recurrent layer as one fused kernel over the feature maps' memory.
use super::kernels;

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
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked at run time just above); the function
            // is safe Rust compiled with AVX2 enabled and no other requirement.
            unsafe {
                kernels::recurrence_avx2(o, kernel, planes, channels, h, w, iters, scratch, out)
            };
            return;
        }
    }
    recurrence_body(o, kernel, planes, channels, h, w, iters, scratch, out);
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn recurrence_body(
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
    let pw = w + 2;
    let psize = (h + 2) * pw;
    let plane = h * w;
    // Interior span: from (row 1, col 1) to (row h, col w) in padded coordinates.
    let j0 = pw + 1;
    let n = (h - 1) * pw + w;
    let (opad, rest) = scratch[..3 * psize].split_at_mut(psize);
    let (pa, pb) = rest.split_at_mut(psize);
    for i in 0..planes {
        let k: [f32; 9] = std::array::from_fn(|t| kernel[(i % channels) * 9 + t]);
        let src = &o[i * plane..(i + 1) * plane];
        opad.fill(0.0);
        for y in 0..h {
            opad[(y + 1) * pw + 1..(y + 1) * pw + 1 + w].copy_from_slice(&src[y * w..(y + 1) * w]);
        }
        pa.copy_from_slice(opad);
        pb.fill(0.0);
        let mut cur_is_a = true;
        for _ in 0..iters {
            let (cur, nxt): (&[f32], &mut [f32]) = if cur_is_a {
                (&*pa, &mut *pb)
            } else {
                (&*pb, &mut *pa)
            };
            let top = &cur[j0 - pw - 1..j0 - pw - 1 + n + 2];
            let mid = &cur[j0 - 1..j0 - 1 + n + 2];
            let bot = &cur[j0 + pw - 1..j0 + pw - 1 + n + 2];
            let base = &opad[j0..j0 + n];
            let dst = &mut nxt[j0..j0 + n];
            for x in 0..n {
                let acc = base[x]
                    + k[0] * top[x]
                    + k[1] * top[x + 1]
                    + k[2] * top[x + 2]
                    + k[3] * mid[x]
                    + k[4] * mid[x + 1]
                    + k[5] * mid[x + 2]
                    + k[6] * bot[x]
                    + k[7] * bot[x + 1]
                    + k[8] * bot[x + 2];
                dst[x] = acc.max(0.0);
            }
            for y in 0..h - 1 {
                dst[y * pw + w] = 0.0;
                dst[y * pw + w + 1] = 0.0;
            }
            cur_is_a = !cur_is_a;
            let (now, before) = if cur_is_a { (&*pa, &*pb) } else { (&*pb, &*pa) };
            if now[j0..j0 + n] == before[j0..j0 + n] {
                break;
            }
        }
        let fin: &[f32] = if cur_is_a { pa } else { pb };
        let dst = &mut out[i * plane..(i + 1) * plane];
        for y in 0..h {
            dst[y * w..(y + 1) * w].copy_from_slice(&fin[(y + 1) * pw + 1..(y + 1) * pw + 1 + w]);
        }
    }
}
