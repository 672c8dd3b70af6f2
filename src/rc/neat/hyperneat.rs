//! HyperNEAT on the RC Task (thesis chapter 4, as in the author's code unless an option
//! says otherwise; `docs/neat-hyperneat.md`).
//!
//! - CPPN: a NEAT genome with inputs bias (constant 0.3), `x1, y1, x2, y2` and, with
//!   `deltas`, `dx, dy` (`x2 - x1, y2 - y1` in the code; `x1 - x2` as in the thesis is
//!   [`DeltaSign::Thesis`]); one signed-sigmoid output; hidden nodes draw sigmoid, sine,
//!   Gaussian or linear; relaxed [`CPPN_PASSES`] passes.
//! - Substrate ("sandwich"): an `N x N` input sheet fully linked to an `N x N` output
//!   sheet, no hidden layer, no biases, coordinates `-1 + 2 i / (N - 1)`; an output node
//!   is the signed sigmoid of its weighted sum.
//! - Weights ([`WeakLinks::Drop`], the code): CPPN output `o`, `|o| <= 0.2` -> no link,
//!   else `sign(o) (|o| - 0.2) / 0.8 * 3`; then per output node the incoming weights are
//!   scaled to L2 norm 3, those below 0.05 in magnitude dropped, and the rest rescaled to
//!   norm 3. [`WeakLinks::Keep`] (the thesis, which keeps the weak links): `w = 3 o` for
//!   every pair, no normalisation.

use serde::{Deserialize, Serialize};

use crate::rc::neat::genome::{Activation, Genome, Network};
use crate::rc::neat::SheetNet;

/// The CPPN's bias input.
pub const CPPN_BIAS: f64 = 0.3;
/// Relaxation passes of the CPPN (`ExtraActivationUpdates 19` + 1).
pub const CPPN_PASSES: usize = 20;
/// Weight threshold.
pub const THRESHOLD: f64 = 0.2;
/// Largest weight magnitude, and the per-node norm.
pub const WEIGHT_SCALE: f64 = 3.0;
/// Weights smaller than this are dropped during normalisation.
pub const DROP_BELOW: f64 = 0.05;
/// The hidden activations of the CPPN (thesis Table 4.2).
pub const CPPN_ACTIVATIONS: [Activation; 4] = [
    Activation::Sigmoid,
    Activation::Sine,
    Activation::Gaussian,
    Activation::Linear,
];

/// Weak links (`|o| <= 0.2`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeakLinks {
    /// Dropped, and weights normalised per output node (the code).
    #[default]
    Drop,
    /// Kept: `w = 3 o`, no normalisation (the thesis).
    Keep,
}

/// Sign of the delta inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeltaSign {
    /// `x2 - x1` (the code).
    #[default]
    Code,
    /// `x1 - x2` (the thesis).
    Thesis,
}

/// How the CPPN is queried.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CppnSettings {
    /// Feed `dx, dy` too.
    pub deltas: bool,
    pub delta_sign: DeltaSign,
    pub weak_links: WeakLinks,
}

impl CppnSettings {
    /// CPPN inputs, the bias included.
    pub fn inputs(&self) -> usize {
        if self.deltas {
            7
        } else {
            5
        }
    }
}

/// Coordinate of cell `i` of `n`: `-1 + 2 i / (n - 1)`.
pub fn coordinate(i: usize, n: usize) -> f64 {
    -1.0 + 2.0 * i as f64 / (n - 1) as f64
}

/// The CPPN's input vector for the link `(x1, y1) -> (x2, y2)` (coordinates).
pub fn cppn_input(s: &CppnSettings, x1: f64, y1: f64, x2: f64, y2: f64) -> Vec<f64> {
    let mut v = vec![CPPN_BIAS, x1, y1, x2, y2];
    if s.deltas {
        v.extend(deltas(s.delta_sign, x1, y1, x2, y2));
    }
    v
}

/// The delta inputs `dx, dy` of the link `(x1, y1) -> (x2, y2)`.
fn deltas(sign: DeltaSign, x1: f64, y1: f64, x2: f64, y2: f64) -> [f64; 2] {
    match sign {
        DeltaSign::Code => [x2 - x1, y2 - y1],
        DeltaSign::Thesis => [x1 - x2, y1 - y2],
    }
}

/// The weight of one link from the CPPN output `o` before normalisation.
pub fn raw_weight(o: f64, weak: WeakLinks) -> f64 {
    match weak {
        WeakLinks::Keep => WEIGHT_SCALE * o,
        WeakLinks::Drop => {
            if o.abs() <= THRESHOLD {
                0.0
            } else {
                o.signum() * (o.abs() - THRESHOLD) / (1.0 - THRESHOLD) * WEIGHT_SCALE
            }
        }
    }
}

/// Per-node normalisation: to L2 norm 3, drop `|w| < 0.05`, back to norm 3.
pub fn normalise_node(w: &mut [f64]) {
    let scale = |w: &mut [f64]| {
        let norm = w.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm > 0.0 {
            for v in w.iter_mut() {
                *v *= WEIGHT_SCALE / norm;
            }
        }
    };
    scale(w);
    for v in w.iter_mut() {
        if v.abs() < DROP_BELOW {
            *v = 0.0;
        }
    }
    scale(w);
}

/// A sandwich substrate `N x N -> N x N`.
#[derive(Debug, Clone, PartialEq)]
pub struct Substrate {
    n: usize,
    /// `w[i * n^2 + o]`: input cell `i` to output cell `o` (both `y * n + x`).
    w: Vec<f64>,
}

impl Substrate {
    /// Queries `cppn` for every link: the `N^2` links into one output node at a time,
    /// as one batch ([`Network::activate_batch`]: the same bits as one query per link).
    pub fn build(cppn: &Genome, settings: &CppnSettings, n: usize) -> Substrate {
        let net = cppn.network();
        let n2 = n * n;
        let k = settings.inputs();
        let mut w = vec![0.0; n2 * n2];
        let mut values = Vec::new();
        let mut column = vec![0.0; n2];
        // Input rows (`cppn_input`'s order); the source cells' rows never change.
        let mut inputs = vec![0.0; k * n2];
        inputs[..n2].fill(CPPN_BIAS);
        for i in 0..n2 {
            inputs[n2 + i] = coordinate(i % n, n);
            inputs[2 * n2 + i] = coordinate(i / n, n);
        }
        for o in 0..n2 {
            let (x2, y2) = (coordinate(o % n, n), coordinate(o / n, n));
            inputs[3 * n2..4 * n2].fill(x2);
            inputs[4 * n2..5 * n2].fill(y2);
            if settings.deltas {
                for i in 0..n2 {
                    let (x1, y1) = (inputs[n2 + i], inputs[2 * n2 + i]);
                    let [dx, dy] = deltas(settings.delta_sign, x1, y1, x2, y2);
                    inputs[5 * n2 + i] = dx;
                    inputs[6 * n2 + i] = dy;
                }
            }
            net.activate_batch(&inputs, n2, CPPN_PASSES, &mut values, &mut column);
            for c in column.iter_mut() {
                *c = raw_weight(*c, settings.weak_links);
            }
            if settings.weak_links == WeakLinks::Drop {
                normalise_node(&mut column);
            }
            for (i, &c) in column.iter().enumerate() {
                w[i * n2 + o] = c;
            }
        }
        Substrate { n, w }
    }

    /// Side `N`.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Weight from input cell `i` to output cell `o`.
    pub fn weight(&self, i: usize, o: usize) -> f64 {
        self.w[i * self.n * self.n + o]
    }

    /// Links with a non-zero weight.
    pub fn links(&self) -> usize {
        self.w.iter().filter(|&&v| v != 0.0).count()
    }
}

impl SheetNet for Substrate {
    fn sheet(&self, input: &[f64], out: &mut [f64]) {
        let n2 = self.n * self.n;
        out[..n2].fill(0.0);
        for (i, &v) in input.iter().enumerate().take(n2) {
            if v != 0.0 {
                let row = &self.w[i * n2..(i + 1) * n2];
                for (o, &w) in out.iter_mut().zip(row) {
                    *o += w * v;
                }
            }
        }
        for o in out[..n2].iter_mut() {
            *o = Activation::SignedSigmoid.apply(*o);
        }
    }
}

/// The CPPN network (compiled) of a genome, for tools.
pub fn cppn_network(g: &Genome) -> Network {
    g.network()
}
