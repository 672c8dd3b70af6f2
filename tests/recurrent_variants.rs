//! The author's recurrent layers (`released`, `iotas`, `iotas-linear`, `evolvable`):
//! parameter counts, initialisation, forward passes against a naive implementation
//! written from the formulas in docs/networks.md and against libtorch's conv2d, the
//! kernels' bit-identity, and the recurrent dropout's per-episode stream.
#[path = "support/naive.rs"]
mod naive;
use naive::naive;

use deepga::config::{Config, DEFAULT_CONFIG};
use deepga::genome::LoadParams;
use deepga::nn::recurrence::{conv3x3, FullRecurrence, FullRule};
use deepga::nn::{Arch, ConvKernel, Init, IoShape, NetConfig, Network, Recurrent, RecurrentImpl};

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

fn net(arch: Arch, v: Recurrent, dropout: f32, imp: RecurrentImpl) -> Network {
    let mut cfg = NetConfig::new(arch, v);
    cfg.recurrent_dropout = dropout;
    cfg.recurrent_impl = imp;
    Network::new(&cfg, IO, 2).unwrap()
}

fn fill_inputs(n: &mut Network) {
    for b in 0..n.batch() {
        for (i, x) in n.input_mut(b).iter_mut().enumerate() {
            *x = (((i + 31 * b) * 7919) % 1000) as f32 / 1000.0;
        }
    }
}

#[test]
fn parameter_counts_initialisation_and_iterations() {
    let count = |v| net(Arch::Large, v, 0.1, RecurrentImpl::Fused).num_params();
    assert_eq!(count(Recurrent::Released), 4_061_874);
    assert_eq!(count(Recurrent::Iotas), 4_061_906);
    assert_eq!(count(Recurrent::IotasLinear), 4_061_906);
    assert_eq!(count(Recurrent::Evolvable), 4_061_906);
    let std_of = |n: &Network, name: &str| match n.layout().get(name).unwrap().init {
        Init::Normal { std } => std,
        Init::Zero => 0.0,
    };
    let scale = (9.0f32 * 32.0).sqrt();
    let r = net(Arch::Large, Recurrent::Released, 0.1, RecurrentImpl::Fused);
    assert_eq!(
        r.layout().get("recurrent.weight").unwrap().shape,
        [32, 32, 3, 3]
    );
    assert_eq!(std_of(&r, "recurrent.weight"), 0.1 / scale);
    assert_eq!(r.recurrent_iters(), 20);
    let i = net(Arch::Large, Recurrent::Iotas, 0.1, RecurrentImpl::Fused);
    assert_eq!(std_of(&i, "recurrent.weight"), 1.0 / scale);
    assert_eq!(std_of(&i, "recurrent.multiplier"), 1.0);
    assert_eq!(
        i.layout().get("recurrent.multiplier").unwrap().shape,
        [1, 32]
    );
    assert_eq!(i.recurrent_iters(), 20);
    let e = net(Arch::Large, Recurrent::Evolvable, 0.1, RecurrentImpl::Fused);
    assert_eq!(std_of(&e, "recurrent.weight"), 0.1 / scale);
    assert_eq!(std_of(&e, "recurrent.gate"), 0.5);
    assert_eq!(e.recurrent_iters(), 21);
    let s = net(Arch::Small, Recurrent::Released, 0.1, RecurrentImpl::Fused);
    assert_eq!(s.num_params(), 1_008_450 + 16 * 16 * 9);
    // The initial weights have the std the layout names.
    let mut r = r;
    r.init(5);
    let w = r.layout().get("recurrent.weight").unwrap().clone();
    let v = &r.params()[w.offset..w.offset + w.len];
    let sd = (v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
    assert!((sd / f64::from(0.1 / scale) - 1.0).abs() < 0.05, "{sd}");
}

fn close(a: &[f32], b: &[f64], rel: f64) -> f64 {
    let scale = b.iter().fold(0f64, |m, x| m.max(x.abs())).max(1e-12);
    let err = a
        .iter()
        .zip(b)
        .fold(0f64, |m, (x, y)| m.max((f64::from(*x) - y).abs()));
    assert!(
        err <= rel * scale,
        "max error {err} against max |value| {scale}"
    );
    err / scale
}

#[test]
fn every_variant_matches_the_naive_formulas_and_libtorch() {
    for v in FULL {
        let mut fused = net(Arch::Large, v, 0.0, RecurrentImpl::Fused);
        let mut torch = net(Arch::Large, v, 0.0, RecurrentImpl::Libtorch);
        fused.init(77);
        torch.params_mut().copy_from_slice(fused.params());
        fill_inputs(&mut fused);
        fill_inputs(&mut torch);
        let k = fused.recurrent_iters();
        let (o, maps) = fused.conv1_maps(&[k]).unwrap();
        let (_, tmaps) = torch.conv1_maps(&[k]).unwrap();
        let l = fused.layout().clone();
        let w = l.get("recurrent.weight").unwrap();
        let w = &fused.params()[w.offset..w.offset + w.len];
        let extra = l
            .get("recurrent.multiplier")
            .or_else(|| l.get("recurrent.gate"))
            .map(|e| fused.params()[e.offset..e.offset + e.len].to_vec())
            .unwrap_or_default();
        let want = naive(v, &o, w, &extra, k, 32, 21);
        assert!(
            want.iter().any(|&x| x > 0.0),
            "{v:?}: the layer is not all zero"
        );
        let rel = close(&maps[0].1, &want, 1e-5);
        let t64: Vec<f64> = tmaps[0].1.iter().map(|&x| f64::from(x)).collect();
        close(&maps[0].1, &t64, 1e-5);
        // The layer changes conv1's maps (the recurrence does something).
        let o64: Vec<f64> = o.iter().map(|&x| f64::from(x).max(0.0)).collect();
        assert!(
            want.iter().zip(&o64).any(|(a, b)| (a - b).abs() > 1e-3),
            "{v:?}"
        );
        eprintln!("{v:?}: max error / max value vs naive = {rel:.2e}");
        // Whole networks agree too.
        fused.forward(2).unwrap();
        torch.forward(2).unwrap();
        for b in 0..2 {
            let t: Vec<f64> = torch.outputs(b).iter().map(|&x| f64::from(x)).collect();
            close(fused.outputs(b), &t, 1e-5);
        }
    }
}

#[test]
fn kernels_give_the_same_bits_and_match_libtorch_conv2d() {
    for (c, h, w) in [
        (32usize, 21usize, 21usize),
        (16, 21, 21),
        (16, 11, 9),
        (8, 5, 13),
    ] {
        let xp: Vec<f32> = (0..(h + 2) * (w + 2) * c)
            .map(|i| {
                let (p, _) = (i / c, i % c);
                let (y, x) = (p / (w + 2), p % (w + 2));
                if y == 0 || x == 0 || y == h + 1 || x == w + 1 {
                    0.0
                } else {
                    ((i * 7919) % 1000) as f32 / 500.0 - 1.0
                }
            })
            .collect();
        let wp: Vec<f32> = (0..9 * c * c)
            .map(|i| ((i * 104_729) % 997) as f32 / 997.0 - 0.5)
            .collect();
        let mut portable = vec![0f32; h * w * c];
        conv3x3(ConvKernel::Portable, &xp, &wp, c, h, w, &mut portable);
        for k in [ConvKernel::Avx2, ConvKernel::Avx512] {
            if !k.available(c) {
                continue;
            }
            let mut out = vec![1f32; h * w * c];
            conv3x3(k, &xp, &wp, c, h, w, &mut out);
            assert!(
                out.iter()
                    .zip(&portable)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{k:?} differs from the portable path at c={c} h={h} w={w}"
            );
        }
        // libtorch's conv2d on the same data (NCHW, OIHW), 1e-5 relative.
        let x: Vec<f32> = (0..c * h * w)
            .map(|j| {
                let (ch, p) = (j / (h * w), j % (h * w));
                let (y, xx) = (p / w, p % w);
                xp[((y + 1) * (w + 2) + xx + 1) * c + ch]
            })
            .collect();
        let wt: Vec<f32> = (0..c * c * 9)
            .map(|j| {
                let (o, rest) = (j / (c * 9), j % (c * 9));
                let (i, kk) = (rest / 9, rest % 9);
                wp[(kk * c + i) * c + o]
            })
            .collect();
        let xt = tch::Tensor::from_slice(&x).view([1, c as i64, h as i64, w as i64]);
        let wtt = tch::Tensor::from_slice(&wt).view([c as i64, c as i64, 3, 3]);
        let y = xt.conv2d::<&tch::Tensor>(&wtt, None, [1, 1], [1, 1], [1, 1], 1);
        let mut yv = vec![0f32; c * h * w];
        y.contiguous().copy_data(&mut yv, c * h * w);
        let scale = yv.iter().fold(0f32, |m, v| m.max(v.abs()));
        for (j, &want) in yv.iter().enumerate() {
            let (ch, p) = (j / (h * w), j % (h * w));
            let ours = portable[p * c + ch];
            assert!((ours - want).abs() <= 1e-5 * scale, "{ours} vs {want}");
        }
    }
    // The whole layer: every path the same bits.
    let (c, side) = (32, 21);
    let (o, w, m, counts) = naive::layer_inputs(c, side);
    for (rule, cnt) in [
        (FullRule::Residual, None),
        (FullRule::Iotas, None),
        (FullRule::IotasLinear, None),
        (FullRule::Residual, Some(&counts[..])),
    ] {
        let mut outs = Vec::new();
        for k in [ConvKernel::Portable, ConvKernel::Avx2, ConvKernel::Avx512] {
            if !k.available(c) {
                continue;
            }
            let mut f = FullRecurrence::new(c, side, side);
            f.set_kernel(k);
            let mut out = vec![0f32; o.len()];
            f.run(rule, &o, &w, &m, cnt, 21, &mut out);
            outs.push(out);
        }
        assert!(outs.windows(2).all(|p| p[0] == p[1]), "{rule:?}");
    }
}

#[test]
fn recurrent_dropout_is_drawn_from_the_episode_stream() {
    let mut a = net(Arch::Small, Recurrent::Evolvable, 0.5, RecurrentImpl::Fused);
    a.init(3);
    fill_inputs(&mut a);
    let mut b = net(Arch::Small, Recurrent::Evolvable, 0.5, RecurrentImpl::Fused);
    b.params_mut().copy_from_slice(a.params());
    fill_inputs(&mut b);
    // b plays lane 1's episode on lane 0 and lane 0's on lane 1: same draws per episode.
    a.start_episode(0, 11);
    a.start_episode(1, 12);
    b.start_episode(0, 12);
    b.start_episode(1, 11);
    let inp0 = a.input_mut(0).to_vec();
    let inp1 = a.input_mut(1).to_vec();
    b.input_mut(0).copy_from_slice(&inp1);
    b.input_mut(1).copy_from_slice(&inp0);
    let mut differs = false;
    for _ in 0..6 {
        a.forward(2).unwrap();
        b.forward(2).unwrap();
        assert_eq!(a.outputs(0), b.outputs(1));
        assert_eq!(a.outputs(1), b.outputs(0));
        differs |= a.outputs(0) != a.outputs(1) || a.outputs(0) != b.outputs(0);
    }
    // Same input, different episode seeds: the draws differ (p = 0.5, 16 features).
    let mut c = net(Arch::Small, Recurrent::Evolvable, 0.5, RecurrentImpl::Fused);
    c.params_mut().copy_from_slice(a.params());
    let x = a.input_mut(0).to_vec();
    c.input_mut(0).copy_from_slice(&x);
    c.input_mut(1).copy_from_slice(&x);
    c.start_episode(0, 1);
    c.start_episode(1, 2);
    let mut seen = false;
    for _ in 0..6 {
        c.forward(2).unwrap();
        seen |= c.outputs(0) != c.outputs(1);
    }
    assert!(seen && differs, "dropout has an effect");
    // Without dropout both lanes agree.
    let mut d = net(Arch::Small, Recurrent::Evolvable, 0.0, RecurrentImpl::Fused);
    d.params_mut().copy_from_slice(a.params());
    d.input_mut(0).copy_from_slice(&x);
    d.input_mut(1).copy_from_slice(&x);
    d.start_episode(0, 1);
    d.start_episode(1, 2);
    d.forward(2).unwrap();
    assert_eq!(d.outputs(0), d.outputs(1));
}

#[test]
fn config_names_the_variants() {
    let parse =
        |v: &str| Config::from_str_with(DEFAULT_CONFIG, "d", &[format!("net.recurrent={v}")]);
    // The old bare `true` is the thesis layer, and everything it makes says so: the
    // config written back, the run folder's tag, the error text.
    let old = parse("true").unwrap();
    assert_eq!(old.net.recurrent, Recurrent::Thesis);
    assert!(
        old.to_toml().contains("recurrent = \"thesis\""),
        "{}",
        old.to_toml()
    );
    assert_eq!(old.net.tag(), "small-rec-thesis");
    let e = parse("\"recurrent\"").unwrap_err().to_string();
    assert!(e.contains("released") && e.contains("thesis"), "{e}");
    assert_eq!(parse("false").unwrap().net.recurrent, Recurrent::None);
    for v in Recurrent::ALL {
        let c = parse(&format!("\"{}\"", v.name())).unwrap();
        assert_eq!(c.net.recurrent, v);
        // Written back and read again.
        let again = Config::from_str_with(&c.to_toml(), "again", &[]).unwrap();
        assert_eq!(again.net.recurrent, v);
    }
    let e = parse("\"relased\"").unwrap_err().to_string();
    assert!(
        e.contains("relased") && e.contains("thesis, released, iotas, iotas-linear, evolvable"),
        "{e}"
    );
    assert!(!e.contains('\n'), "{e}");
    let e = parse("\"evolvable\"")
        .and_then(|_| {
            Config::from_str_with(DEFAULT_CONFIG, "d", &["net.recurrent_dropout=1.5".into()])
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("net.recurrent_dropout"), "{e}");
    let tags: Vec<String> = Recurrent::ALL
        .iter()
        .map(|&v| NetConfig::new(Arch::Large, v).tag())
        .collect();
    assert_eq!(
        tags,
        [
            "large",
            "large-rec-thesis",
            "large-rec-released",
            "large-rec-iotas",
            "large-rec-iotas-linear",
            "large-rec-evolvable"
        ]
    );
}
