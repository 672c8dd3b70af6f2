//! The `direct` convolutions against libtorch's, across their SIMD paths and batches.
use deepga::genome::{mutate, LoadParams};
use deepga::nn::{Arch, ConvImpl, ConvKernel, IoShape, NetConfig, Network, Recurrent};

const IO: IoShape = IoShape {
    channels: 4,
    height: 84,
    width: 84,
    actions: 18,
};

fn cfg(arch: Arch, rec: Recurrent, conv: ConvImpl) -> NetConfig {
    let mut c = NetConfig::new(arch, rec);
    c.conv_impl = conv;
    c
}

/// A network with individual `seed`'s parameters (initialised, then mutated twice so
/// the biases are not zero) and input `k` of the batch filled from `seed + k`.
fn net(c: &NetConfig, io: IoShape, batch: usize, seed: u64) -> Network {
    let mut n = Network::new(c, io, batch).unwrap();
    n.init(seed);
    mutate(seed + 1, 0.02, n.params_mut());
    mutate(seed + 2, 0.02, n.params_mut());
    for k in 0..batch {
        fill(n.input_mut(k), seed + k as u64);
    }
    n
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

/// The outputs of the first `batch` inputs, lane `i` starting an episode of seed
/// `episode + i` (the `evolvable` layer's dropout stream).
fn outputs_of(n: &mut Network, batch: usize, episode: u64) -> Vec<Vec<f32>> {
    for i in 0..batch {
        n.start_episode(i, episode + i as u64);
    }
    n.forward(batch).unwrap();
    (0..batch).map(|i| n.outputs(i).to_vec()).collect()
}

fn outputs(n: &mut Network, batch: usize) -> Vec<Vec<f32>> {
    outputs_of(n, batch, 100)
}

/// Largest difference relative to the largest magnitude of `a`.
fn rel_diff(a: &[f32], b: &[f32]) -> f64 {
    let scale = a.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6) as f64;
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .fold(0.0, f64::max)
        / scale
}

const VARIANTS: [(Arch, Recurrent); 6] = [
    (Arch::Large, Recurrent::None),
    (Arch::Small, Recurrent::None),
    (Arch::Large, Recurrent::Thesis),
    (Arch::Small, Recurrent::Thesis),
    (Arch::Large, Recurrent::Released),
    (Arch::Large, Recurrent::Evolvable),
];

#[test]
fn direct_convolutions_equal_libtorch_to_rounding() {
    for (arch, rec) in VARIANTS {
        for seed in [3u64, 11] {
            let mut t = net(&cfg(arch, rec, ConvImpl::Libtorch), IO, 1, seed);
            let mut d = net(&cfg(arch, rec, ConvImpl::Direct), IO, 1, seed);
            assert_eq!(t.params(), d.params());
            let (a, b) = (outputs(&mut t, 1), outputs(&mut d, 1));
            let r = rel_diff(&a[0], &b[0]);
            assert!(r <= 1e-5, "{arch:?} {rec:?} seed {seed}: relative {r:e}");
            // conv1's maps and the recurrent layer's, as the activation pictures read them.
            let (mt, rt) = t.conv1_maps(&[1, 5]).unwrap();
            let (md, rd) = d.conv1_maps(&[1, 5]).unwrap();
            assert!(rel_diff(&mt, &md) <= 1e-5, "{arch:?} {rec:?}: conv1");
            for ((_, x), (_, y)) in rt.iter().zip(&rd) {
                assert!(rel_diff(x, y) <= 1e-5, "{arch:?} {rec:?}: recurrent maps");
            }
        }
    }
}

/// SAME padding with the extra pad right and bottom, one input channel, odd sizes.
#[test]
fn asymmetric_padding_and_odd_sizes_equal_libtorch() {
    for (h, w, c) in [(84, 84, 1), (61, 77, 3), (9, 13, 2)] {
        let io = IoShape {
            channels: c,
            height: h,
            width: w,
            actions: 5,
        };
        for arch in [Arch::Large, Arch::Small] {
            let mut t = net(&cfg(arch, Recurrent::None, ConvImpl::Libtorch), io, 1, 5);
            let mut d = net(&cfg(arch, Recurrent::None, ConvImpl::Direct), io, 1, 5);
            let r = rel_diff(&outputs(&mut t, 1)[0], &outputs(&mut d, 1)[0]);
            assert!(r <= 1e-5, "{arch:?} {h}x{w}x{c}: relative {r:e}");
        }
    }
}

#[test]
fn every_simd_path_gives_the_same_bits() {
    for (arch, rec) in VARIANTS {
        let c = cfg(arch, rec, ConvImpl::Direct);
        let mut n = net(&c, IO, 1, 7);
        n.set_conv_kernel(ConvKernel::Portable);
        let want = outputs(&mut n, 1);
        // Every SIMD kernel this CPU can run: AVX2 on every x86-64 host of this kind,
        // AVX-512 where there is one (an AMD Zen 3 has none; the output hashes of
        // `tests/net.rs` pin every host to the same bits). A CPU without AVX2 fails.
        let mut ran = 0;
        for k in [ConvKernel::Avx2, ConvKernel::Avx512] {
            if !k.available(16) {
                continue;
            }
            n.set_conv_kernel(k);
            assert_eq!(outputs(&mut n, 1), want, "{arch:?} {rec:?} {k:?}");
            ran += 1;
        }
        assert!(
            ran > 0,
            "this machine lacks AVX2 + FMA: no SIMD kernel was tested"
        );
    }
}

#[test]
fn a_batch_gives_each_input_the_bits_it_gets_alone() {
    for (arch, rec) in VARIANTS {
        let c = cfg(arch, rec, ConvImpl::Direct);
        let mut batched = net(&c, IO, 5, 21);
        let all = outputs(&mut batched, 5);
        for (k, want) in all.iter().enumerate() {
            let mut one = net(&c, IO, 1, 21);
            fill(one.input_mut(0), 21 + k as u64);
            let got = outputs_of(&mut one, 1, 100 + k as u64);
            assert_eq!(&got[0], want, "{arch:?} {rec:?} input {k}");
        }
    }
}

#[test]
fn new_parameters_are_repacked_before_the_next_forward_pass() {
    let c = cfg(Arch::Small, Recurrent::None, ConvImpl::Direct);
    let mut n = net(&c, IO, 1, 1);
    let before = outputs(&mut n, 1);
    mutate(99, 0.05, n.params_mut());
    let after = outputs(&mut n, 1);
    assert_ne!(before, after);
    let mut fresh = net(&c, IO, 1, 1);
    mutate(99, 0.05, fresh.params_mut());
    assert_eq!(outputs(&mut fresh, 1), after);
}

#[test]
fn the_key_is_absent_from_a_libtorch_config_and_round_trips_as_direct() {
    let t = cfg(Arch::Large, Recurrent::None, ConvImpl::Libtorch);
    let text = toml::to_string(&t).unwrap();
    assert!(!text.contains("conv_impl"), "{text}");
    let back: NetConfig = toml::from_str(&text).unwrap();
    assert_eq!(back.conv_impl, ConvImpl::Libtorch);
    let d = cfg(Arch::Large, Recurrent::None, ConvImpl::Direct);
    let text = toml::to_string(&d).unwrap();
    assert!(text.contains("conv_impl = \"direct\""), "{text}");
    assert_eq!(toml::from_str::<NetConfig>(&text).unwrap(), d);
}
