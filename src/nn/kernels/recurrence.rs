//! The thesis's fused depthwise recurrence (`nn::recurrence::recurrence`): plain Rust,
//! compiled with AVX2 enabled where the CPU has it (the compiler vectorises it, without
//! fused multiply-adds, so it gives the portable path's bits).
use super::features;

/// `nn::recurrence::recurrence` (its doc has the contract): with AVX2 where the CPU has
/// it, else portable; the same operations either way.
///
/// Panics if a slice is shorter than the sizes (the body indexes them checked).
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
    #[cfg(target_arch = "x86_64")]
    {
        if features().avx2 {
            // SAFETY: the CPU supports AVX2 (detected); the function is safe Rust compiled
            // with AVX2 enabled and no other requirement.
            unsafe { recurrence_avx2(o, kernel, planes, channels, h, w, iters, scratch, out) };
            return;
        }
    }
    recurrence_body(o, kernel, planes, channels, h, w, iters, scratch, out);
}

/// The recurrence compiled with AVX2 enabled.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn recurrence_avx2(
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
    recurrence_body(o, kernel, planes, channels, h, w, iters, scratch, out);
}

/// The recurrence's operations, inlined into both paths.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn recurrence_body(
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
