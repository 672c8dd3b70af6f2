//! What a network is: its architecture choices, input/output shape, convolution
//! geometry (TF-style SAME padding) and the explicit, ordered layout of its parameters in
//! one flat vector.
use serde::{Deserialize, Serialize};

/// Network family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arch {
    /// Nature-DQN layout (about 4.05 M parameters with 18 actions).
    Large,
    /// A3C layout (about 1.0 M parameters with 18 actions).
    Small,
}

/// How the recurrent layer is computed (both give the same function; see tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RecurrentImpl {
    /// A fused 3x3 depthwise recurrence in Rust over the feature maps' memory.
    #[default]
    Fused,
    /// K libtorch depthwise convolutions.
    Libtorch,
}

/// Architecture choices of a network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// `large` (Nature DQN) or `small` (A3C).
    pub arch: Arch,
    /// Add the recurrent convolution layer after conv1.
    #[serde(default)]
    pub recurrent: bool,
    /// Iterations K of the recurrent layer (default: conv1's output width, 21 on 84x84).
    #[serde(default)]
    pub recurrent_iters: Option<usize>,
    /// Standard deviation of the recurrent kernel's initial weights.
    #[serde(default = "default_rec_std")]
    pub recurrent_init_std: f32,
    /// Implementation of the recurrent layer.
    #[serde(default)]
    pub recurrent_impl: RecurrentImpl,
}

fn default_rec_std() -> f32 {
    DEFAULT_REC_INIT_STD
}

/// Default initial std of the recurrent kernel: the fan-in rule (1/sqrt(9)) scaled by
/// 0.1 as for the output layer, so that the initial recurrence is a contraction.
pub const DEFAULT_REC_INIT_STD: f32 = 0.1 / 3.0;

impl NetConfig {
    pub fn new(arch: Arch, recurrent: bool) -> Self {
        Self {
            arch,
            recurrent,
            recurrent_iters: None,
            recurrent_init_std: DEFAULT_REC_INIT_STD,
            recurrent_impl: RecurrentImpl::Fused,
        }
    }

    /// Short name used in run folders: `large`, `large-rec`, `small`, `small-rec`.
    pub fn tag(&self) -> String {
        let a = match self.arch {
            Arch::Large => "large",
            Arch::Small => "small",
        };
        if self.recurrent {
            format!("{a}-rec")
        } else {
            a.to_string()
        }
    }
}

/// Input and output sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct IoShape {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub actions: usize,
}

/// How a parameter tensor is initialised.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    Zero,
    Normal { std: f32 },
}

/// One parameter tensor in the flat vector.
#[derive(Debug, Clone)]
pub struct Entry {
    pub name: String,
    pub shape: Vec<usize>,
    pub offset: usize,
    pub len: usize,
    pub init: Init,
}

/// The explicit, ordered parameter layout.
#[derive(Debug, Clone)]
pub struct Layout {
    entries: Vec<Entry>,
    total: usize,
}

impl Layout {
    fn push(&mut self, name: &str, shape: Vec<usize>, init: Init) {
        let len = shape.iter().product();
        self.entries.push(Entry {
            name: name.to_string(),
            shape,
            offset: self.total,
            len,
            init,
        });
        self.total += len;
    }
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }
    pub fn total(&self) -> usize {
        self.total
    }
    pub fn get(&self, name: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.name == name)
    }
}

#[derive(Debug, Clone, Copy)]
pub struct ConvSpec {
    pub out: usize,
    pub k: usize,
    pub stride: usize,
}

/// TF SAME: output size and (before, after) padding.
pub fn same_pad(input: usize, k: usize, stride: usize) -> (usize, usize, usize) {
    let out = input.div_ceil(stride);
    let total = ((out - 1) * stride + k).saturating_sub(input);
    (out, total / 2, total - total / 2)
}

struct Plan {
    convs: Vec<ConvSpec>,
    hidden: usize,
}

fn plan(arch: Arch) -> Plan {
    let c = |out, k, stride| ConvSpec { out, k, stride };
    match arch {
        Arch::Large => Plan {
            convs: vec![c(32, 8, 4), c(64, 4, 2), c(64, 3, 1)],
            hidden: 512,
        },
        Arch::Small => Plan {
            convs: vec![c(16, 8, 4), c(32, 4, 2)],
            hidden: 256,
        },
    }
}

/// Geometry of one conv layer on its input.
#[derive(Debug, Clone, Copy)]
pub struct ConvGeom {
    pub spec: ConvSpec,
    pub in_c: usize,
    pub out_h: usize,
    pub out_w: usize,
    /// (top, bottom, left, right)
    pub pad: (usize, usize, usize, usize),
}

/// Every convolution's geometry on its input, and the flattened size of the last one's
/// output (the fully connected layer's inputs).
pub fn geometry(cfg: &NetConfig, io: IoShape) -> (Vec<ConvGeom>, usize) {
    let p = plan(cfg.arch);
    let (mut c, mut h, mut w) = (io.channels, io.height, io.width);
    let mut out = Vec::new();
    for spec in p.convs {
        let (oh, pt, pb) = same_pad(h, spec.k, spec.stride);
        let (ow, pl, pr) = same_pad(w, spec.k, spec.stride);
        out.push(ConvGeom {
            spec,
            in_c: c,
            out_h: oh,
            out_w: ow,
            pad: (pt, pb, pl, pr),
        });
        c = spec.out;
        h = oh;
        w = ow;
    }
    (out, c * h * w)
}

/// conv1's output: `(channels, height, width)`, the recurrent layer's feature maps.
pub fn conv1_shape(cfg: &NetConfig, io: IoShape) -> (usize, usize, usize) {
    let g = geometry(cfg, io).0[0];
    (g.spec.out, g.out_h, g.out_w)
}

/// Iterations K of the recurrent layer: `net.recurrent_iters`, by default conv1's output
/// width (21 for the Large net on 84 x 84), the thesis' choice.
pub fn recurrent_iters(cfg: &NetConfig, io: IoShape) -> usize {
    cfg.recurrent_iters.unwrap_or(conv1_shape(cfg, io).2)
}

/// The parameter layout of a network (creation order: conv1, [recurrent], conv2.., fc, out).
pub fn layout(cfg: &NetConfig, io: IoShape) -> Layout {
    let (geoms, flat) = geometry(cfg, io);
    let hidden = plan(cfg.arch).hidden;
    let mut l = Layout {
        entries: Vec::new(),
        total: 0,
    };
    for (i, g) in geoms.iter().enumerate() {
        let s = g.spec;
        let fan_in = g.in_c * s.k * s.k;
        let std = 1.0 / (fan_in as f32).sqrt();
        l.push(
            &format!("conv{}.weight", i + 1),
            vec![s.out, g.in_c, s.k, s.k],
            Init::Normal { std },
        );
        l.push(&format!("conv{}.bias", i + 1), vec![s.out], Init::Zero);
        if i == 0 && cfg.recurrent {
            l.push(
                "recurrent.weight",
                vec![s.out, 1, 3, 3],
                Init::Normal {
                    std: cfg.recurrent_init_std,
                },
            );
        }
    }
    let std = 1.0 / (flat as f32).sqrt();
    l.push("fc.weight", vec![hidden, flat], Init::Normal { std });
    l.push("fc.bias", vec![hidden], Init::Zero);
    let std = 0.1 / (hidden as f32).sqrt();
    l.push("out.weight", vec![io.actions, hidden], Init::Normal { std });
    l.push("out.bias", vec![io.actions], Init::Zero);
    l
}
