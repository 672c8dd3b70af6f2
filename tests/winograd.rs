//! The Winograd F(3x3, 3x3) convolution of the author's variants
//! (`net.recurrent_conv = "winograd"`): one convolution and the whole layer against a naive
//! f64 implementation of the formulas (docs/networks.md), on the real initialisation and
//! after 1,000 mutations; every SIMD path against the portable one; a batch against each
//! input alone; lockstep episodes against episodes alone; recorded output bits; the
//! config key.
#[path = "support/naive.rs"]
mod naive;
use naive::{naive, naive_conv};

use deepga::config::{Config, DEFAULT_CONFIG};
use deepga::eval::{Episode, Worker};
use deepga::genome::{mutate, LoadParams};
use deepga::nn::recurrence::{FullRecurrence, FullRule};
use deepga::nn::winograd::{padded, Winograd};
use deepga::nn::{
    Arch, ConvImpl, ConvKernel, IoShape, NetConfig, Network, Recurrent, RecurrentConv,
};

const IO: IoShape = IoShape {
    channels: 4,
    height: 84,
    width: 84,
    actions: 18,
};

const FULL: [Recurrent; 4] = [
    Recurrent::Released,
    Recurrent::Iotas,
    Recurrent::IotasLinear,
    Recurrent::Evolvable,
];

const KERNELS: [ConvKernel; 3] = [ConvKernel::Portable, ConvKernel::Avx2, ConvKernel::Avx512];

fn cfg(arch: Arch, v: Recurrent) -> NetConfig {
    let mut c = NetConfig::new(arch, v);
    c.conv_impl = ConvImpl::Direct;
    c.recurrent_conv = RecurrentConv::Winograd;
    c.recurrent_dropout = 0.0;
    c
}

fn fill(x: &mut [f32], seed: u64) {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    for v in x.iter_mut() {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        *v = (s % 1000) as f32 / 1000.0;
    }
}

/// Worst absolute error over the largest |value| of the reference.
fn worst(a: &[f32], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0f64, |m, x| m.max(x.abs())).max(1e-30);
    a.iter()
        .zip(b)
        .fold(0f64, |m, (x, y)| m.max((f64::from(*x) - y).abs()))
        / scale
}

/// One convolution on several shapes (whole tiles and not): every path the same bits,
/// and within 1e-5 of the largest value of the f64 reference (weights uniform in
/// [-0.5, 0.5], inputs in [-1, 1]: measured 1.6e-6 at 32 x 21 x 21, where the outputs
/// are sums of 288 terms with much cancellation).
#[test]
fn one_convolution_matches_the_reference_on_every_path() {
    for (c, h, w) in [
        (32usize, 21usize, 21usize),
        (16, 21, 21),
        (16, 11, 9),
        (8, 5, 13),
    ] {
        let (ph, pw) = padded(h, w);
        let mut xp = vec![0f32; ph * pw * c];
        let mut chw = vec![0f64; c * h * w];
        for y in 0..h {
            for x in 0..w {
                for ch in 0..c {
                    let v = ((((y * 31 + x) * 17 + ch) * 7919) % 1000) as f32 / 500.0 - 1.0;
                    xp[((y + 1) * pw + x + 1) * c + ch] = v;
                    chw[(ch * h + y) * w + x] = f64::from(v);
                }
            }
        }
        let weight: Vec<f32> = (0..9 * c * c)
            .map(|i| ((i * 104_729) % 997) as f32 / 997.0 - 0.5)
            .collect();
        let want = naive_conv(&weight, &chw, c, h, w);
        let mut outs = Vec::new();
        for k in KERNELS {
            if !k.available(c) {
                continue;
            }
            let mut wg = Winograd::new(c, h, w);
            wg.load(&weight);
            let mut out = vec![f32::NAN; h * w * c];
            wg.conv(k, &xp, &mut out);
            outs.push((k, out));
        }
        assert!(
            outs.len() >= 2,
            "no SIMD path ran: this CPU lacks AVX2 + FMA"
        );
        for (k, out) in &outs {
            assert!(
                out.iter()
                    .zip(&outs[0].1)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{k:?} differs from the portable path at c={c} h={h} w={w}"
            );
        }
        let ours: Vec<f32> = (0..c * h * w)
            .map(|j| {
                let (ch, p) = (j / (h * w), j % (h * w));
                outs[0].1[p * c + ch]
            })
            .collect();
        let e = worst(&ours, &want);
        eprintln!("one convolution c={c} {h}x{w}: worst error / largest value {e:.2e}");
        assert!(e <= 1e-5, "c={c} {h}x{w}: {e:e}");
    }
}

/// The whole layer, every rule, every path: the same bits.
#[test]
fn the_layer_gives_the_same_bits_on_every_path() {
    let (c, side) = (32, 21);
    let (o, w, m, counts) = naive::layer_inputs(c, side);
    for (rule, cnt) in [
        (FullRule::Residual, None),
        (FullRule::Iotas, None),
        (FullRule::IotasLinear, None),
        (FullRule::Residual, Some(&counts[..])),
    ] {
        let mut outs = Vec::new();
        for k in KERNELS {
            if !k.available(c) {
                continue;
            }
            let mut f = FullRecurrence::with_conv(c, side, side, RecurrentConv::Winograd);
            f.set_kernel(k);
            let mut out = vec![0f32; o.len()];
            f.run(rule, &o, &w, &m, cnt, 21, &mut out);
            // A second pass reuses the transformed weights: the same bits.
            let mut again = vec![0f32; o.len()];
            f.run(rule, &o, &w, &m, cnt, 21, &mut again);
            assert_eq!(out, again, "{rule:?} {k:?}");
            outs.push(out);
        }
        assert!(outs.len() >= 2, "no SIMD path ran");
        assert!(outs.windows(2).all(|p| p[0] == p[1]), "{rule:?}");
    }
}

/// The layer after its K iterations against the naive f64 layer: on the real
/// initialisation and after 1,000 mutations (sigma 0.002, the chapter-7 value) of conv1
/// and the recurrent tensors, worst error within 1e-5 of the largest value. The direct
/// kernel's figure is printed beside it.
#[test]
fn the_layer_matches_the_naive_formulas_at_init_and_after_1000_mutations() {
    for v in FULL {
        let mut wino = Network::new(&cfg(Arch::Large, v), IO, 1).unwrap();
        let mut dcfg = cfg(Arch::Large, v);
        dcfg.recurrent_conv = RecurrentConv::Direct;
        let mut direct = Network::new(&dcfg, IO, 1).unwrap();
        wino.init(77);
        fill(wino.input_mut(0), 5);
        let l = wino.layout().clone();
        let we = l.get("recurrent.weight").unwrap().clone();
        // conv1 through the recurrent tensors: everything the layer's output depends on.
        let head = we.offset + we.len;
        for stage in ["init", "1000 mutations"] {
            if stage != "init" {
                for s in 0..1000u64 {
                    mutate(1_000 + s, 0.002, &mut wino.params_mut()[..head]);
                }
            }
            direct.params_mut().copy_from_slice(wino.params());
            direct.input_mut(0).copy_from_slice(wino.input_mut(0));
            let k = wino.recurrent_iters();
            let (o, maps) = wino.conv1_maps(&[k]).unwrap();
            let (o2, dmaps) = direct.conv1_maps(&[k]).unwrap();
            assert_eq!(o, o2);
            let p = wino.params();
            let extra = l
                .get("recurrent.multiplier")
                .or_else(|| l.get("recurrent.gate"))
                .map(|e| p[e.offset..e.offset + e.len].to_vec())
                .unwrap_or_default();
            let want = naive(v, &o, &p[we.offset..we.offset + we.len], &extra, k, 32, 21);
            let largest = want.iter().fold(0f64, |m, x| m.max(x.abs()));
            assert!(
                largest > 0.0 && largest.is_finite(),
                "{v:?} {stage}: {largest}"
            );
            let e = worst(&maps[0].1, &want);
            let ed = worst(&dmaps[0].1, &want);
            eprintln!(
                "{v:?}, {stage}: worst error / largest value {e:.2e} (direct kernel {ed:.2e}), largest value {largest:.3e}"
            );
            assert!(e <= 1e-5, "{v:?} {stage}: {e:e}");
        }
    }
}

fn outputs(n: &mut Network, batch: usize, episode: u64) -> Vec<Vec<u32>> {
    for i in 0..batch {
        n.start_episode(i, episode + i as u64);
    }
    n.forward(batch).unwrap();
    (0..batch)
        .map(|i| n.outputs(i).iter().map(|v| v.to_bits()).collect())
        .collect()
}

/// Whole networks: every SIMD path gives the portable bits, and a batch of 5 gives each
/// input the bits it gets alone (with dropout, `evolvable`'s per-episode stream).
#[test]
fn networks_give_the_same_bits_on_every_path_and_batch() {
    for arch in [Arch::Large, Arch::Small] {
        for v in FULL {
            let mut c = cfg(arch, v);
            c.recurrent_dropout = 0.3;
            let mut n = Network::new(&c, IO, 5).unwrap();
            n.init(21);
            mutate(22, 0.02, n.params_mut());
            for b in 0..5 {
                fill(n.input_mut(b), 21 + b as u64);
            }
            n.set_conv_kernel(ConvKernel::Portable);
            let want = outputs(&mut n, 5, 100);
            for k in [ConvKernel::Avx2, ConvKernel::Avx512] {
                if k.available(16) {
                    n.set_conv_kernel(k);
                    assert_eq!(outputs(&mut n, 5, 100), want, "{arch:?} {v:?} {k:?}");
                }
            }
            let mut one = Network::new(&c, IO, 1).unwrap();
            one.params_mut().copy_from_slice(n.params());
            for (b, w) in want.iter().enumerate() {
                fill(one.input_mut(0), 21 + b as u64);
                assert_eq!(
                    &outputs(&mut one, 1, 100 + b as u64)[0],
                    w,
                    "{arch:?} {v:?} {b}"
                );
            }
            // Not the direct kernel's bits (a different rounding of the same function).
            let mut d = c.clone();
            d.recurrent_conv = RecurrentConv::Direct;
            let mut dn = Network::new(&d, IO, 5).unwrap();
            dn.params_mut().copy_from_slice(n.params());
            for b in 0..5 {
                fill(dn.input_mut(b), 21 + b as u64);
            }
            let got = outputs(&mut dn, 5, 100);
            for (x, y) in got.iter().zip(&want) {
                let (x, y): (Vec<f32>, Vec<f32>) = (
                    x.iter().map(|&b| f32::from_bits(b)).collect(),
                    y.iter().map(|&b| f32::from_bits(b)).collect(),
                );
                let scale = x.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
                let diff = x
                    .iter()
                    .zip(&y)
                    .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(diff <= 1e-5 * scale, "{arch:?} {v:?}: {diff} vs {scale}");
            }
        }
    }
}

/// The Winograd released net's outputs hash to the value recorded on the AMD EPYC (AVX2)
/// host, with the fastest kernels and with the portable ones: an AVX-512 host is checked
/// against those bits.
#[test]
fn winograd_networks_give_recorded_bits_on_every_cpu() {
    let mut hashes = Vec::new();
    for kernel in [None, Some(ConvKernel::Portable)] {
        let mut net = Network::new(&cfg(Arch::Large, Recurrent::Released), IO, 3).unwrap();
        net.init(11);
        if let Some(k) = kernel {
            net.set_conv_kernel(k);
        }
        for b in 0..3 {
            fill(net.input_mut(b), 40 + b as u64);
        }
        let bits: Vec<u32> = outputs(&mut net, 3, 0).concat();
        let h = bits.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &v| {
            (h ^ u64::from(v)).wrapping_mul(0x0000_0100_0000_01b3)
        });
        hashes.push(format!("{h:016x}"));
    }
    assert_eq!(
        hashes, ["aae12992fa4d1ea0"; 2],
        "recorded on the AMD EPYC (AVX2) host"
    );
}

fn alone_and_together(net: &NetConfig, seeds: &[u64]) -> (Vec<Episode>, Vec<Episode>) {
    let cfg = Config::from_str_with(DEFAULT_CONFIG, "d", &[]).unwrap();
    let mut one = Worker::new(&cfg.env, net, 1).unwrap();
    let mut many = Worker::new(&cfg.env, net, 3).unwrap();
    one.net.init(7);
    many.net.init(7);
    let a: Vec<Episode> = seeds.iter().map(|&s| one.play(s, 1_500).unwrap()).collect();
    let b = many.play_all(seeds, 1_500).unwrap();
    (a, b)
}

#[test]
fn lockstep_episodes_equal_episodes_alone() {
    for v in [Recurrent::Released, Recurrent::Evolvable] {
        let mut c = cfg(Arch::Small, v);
        c.recurrent_dropout = 0.3;
        let seeds: Vec<u64> = (0..5).collect();
        let (a, b) = alone_and_together(&c, &seeds);
        assert_eq!(a, b, "{v:?}");
    }
}

#[test]
fn the_key_is_absent_when_direct_and_refused_where_it_does_nothing() {
    let d = NetConfig::new(Arch::Large, Recurrent::Released);
    let text = toml::to_string(&d).unwrap();
    assert!(!text.contains("recurrent_conv"), "{text}");
    let w = cfg(Arch::Large, Recurrent::Released);
    let text = toml::to_string(&w).unwrap();
    assert!(text.contains("recurrent_conv = \"winograd\""), "{text}");
    assert_eq!(toml::from_str::<NetConfig>(&text).unwrap(), w);
    let parse = |sets: &[&str]| {
        Config::from_str_with(
            DEFAULT_CONFIG,
            "d",
            &sets.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
        )
    };
    assert!(parse(&[
        "net.recurrent=\"released\"",
        "net.recurrent_conv=\"winograd\""
    ])
    .is_ok());
    for bad in [
        vec![
            "net.recurrent=\"thesis\"",
            "net.recurrent_conv=\"winograd\"",
        ],
        vec![
            "net.recurrent=\"released\"",
            "net.recurrent_impl=\"libtorch\"",
            "net.recurrent_conv=\"winograd\"",
        ],
    ] {
        let e = parse(&bad).unwrap_err().to_string();
        assert!(e.contains("net.recurrent_conv") && !e.contains('\n'), "{e}");
    }
    let e = parse(&["net.recurrent_conv=\"winogard\""])
        .unwrap_err()
        .to_string();
    assert!(e.contains("winogard") && e.contains("winograd"), "{e}");
}

/// The direct-convolution nets with the author's variants (both algorithms) hash to the
/// values recorded before their maps went straight from conv1 to the layer and on to
/// conv2 channels last (the same operations, so the same bits).
#[test]
fn recurrent_direct_networks_keep_their_recorded_bits() {
    let mut hashes = Vec::new();
    for conv in [RecurrentConv::Direct, RecurrentConv::Winograd] {
        for v in FULL {
            let mut c = cfg(Arch::Large, v);
            c.recurrent_conv = conv;
            c.recurrent_dropout = 0.3;
            let mut net = Network::new(&c, IO, 2).unwrap();
            net.init(13);
            mutate(14, 0.002, net.params_mut());
            for b in 0..2 {
                fill(net.input_mut(b), 60 + b as u64);
            }
            let mut bits = outputs(&mut net, 2, 7).concat();
            bits.extend(outputs(&mut net, 1, 9).concat());
            let h = bits.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &v| {
                (h ^ u64::from(v)).wrapping_mul(0x0000_0100_0000_01b3)
            });
            hashes.push(format!("{conv:?} {v:?} {h:016x}"));
        }
    }
    assert_eq!(
        hashes,
        [
            "Direct Released 38f1d0ad10c95782",
            "Direct Iotas fcd2ab7f46b50356",
            "Direct IotasLinear 0697ebcfc264703d",
            "Direct Evolvable d4c9231672630112",
            "Winograd Released f541ee5bd49ea406",
            "Winograd Iotas 53815c8e20278097",
            "Winograd IotasLinear 0aba664703fc245a",
            "Winograd Evolvable 5dd45dbdd6513b6e",
        ],
        "recorded on the AMD EPYC (AVX2) host"
    );
}
