//! NEAT genomes: node and link genes, the innovation table, the structural and weight
//! mutations, aligned crossover, the compatibility distance, and the compiled network.

use std::collections::HashMap;

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// What a node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NodeKind {
    /// A constant input (HyperNEAT's bias, 0.3).
    Bias,
    Input,
    Output,
    Hidden,
}

/// A node's activation function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `1 / (1 + e^(-4.924273 x))`, NEAT 1.2.1's steepened sigmoid (direct NEAT).
    SteepSigmoid,
    /// `1 / (1 + e^-x)`.
    Sigmoid,
    /// `2 / (1 + e^-x) - 1` (the CPPN's output, the substrate's nodes).
    SignedSigmoid,
    /// `sin(x)`.
    Sine,
    /// `exp(-x^2)`.
    Gaussian,
    /// `clamp(x, -3, 3) / 3`.
    Linear,
    /// The identity (inputs).
    Identity,
}

impl Activation {
    /// Applies the function.
    #[inline]
    pub fn apply(self, x: f64) -> f64 {
        match self {
            Activation::SteepSigmoid => 1.0 / (1.0 + (-4.924273 * x).exp()),
            Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
            Activation::SignedSigmoid => 2.0 / (1.0 + (-x).exp()) - 1.0,
            Activation::Sine => x.sin(),
            Activation::Gaussian => (-x * x).exp(),
            Activation::Linear => x.clamp(-3.0, 3.0) / 3.0,
            Activation::Identity => x,
        }
    }
}

/// A node gene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NodeGene {
    pub id: u32,
    pub kind: NodeKind,
    pub activation: Activation,
}

/// A link gene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinkGene {
    /// Innovation number (historical marking).
    pub innovation: u64,
    pub from: u32,
    pub to: u32,
    pub weight: f64,
    pub enabled: bool,
    /// Generation the gene first appeared (HyperNEAT mutates young links more).
    pub born: u32,
}

/// The innovation table: numbers for new links and new nodes. Within one generation
/// (between two [`Innovations::new_generation`] calls) the same structural mutation gets
/// the same numbers in every genome, as in Stanley's NEAT.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Innovations {
    next_innovation: u64,
    next_node: u32,
    #[serde(skip)]
    links: HashMap<(u32, u32), u64>,
    #[serde(skip)]
    splits: HashMap<u64, (u32, u64, u64)>,
}

impl Innovations {
    /// A table whose next numbers are `next_innovation` and `next_node`.
    pub fn new(next_innovation: u64, next_node: u32) -> Innovations {
        Innovations {
            next_innovation,
            next_node,
            links: HashMap::new(),
            splits: HashMap::new(),
        }
    }
    /// Forgets this generation's innovations (numbers keep counting up).
    pub fn new_generation(&mut self) {
        self.links.clear();
        self.splits.clear();
    }
    /// Next innovation number that would be given.
    pub fn next_innovation(&self) -> u64 {
        self.next_innovation
    }
    /// Next node id that would be given.
    pub fn next_node(&self) -> u32 {
        self.next_node
    }
    /// The innovation of a new link `from -> to`.
    pub fn link(&mut self, from: u32, to: u32) -> u64 {
        let next = &mut self.next_innovation;
        *self.links.entry((from, to)).or_insert_with(|| {
            *next += 1;
            *next - 1
        })
    }
    /// The node and the two link innovations of splitting link `innovation`.
    pub fn split(&mut self, innovation: u64) -> (u32, u64, u64) {
        if let Some(&s) = self.splits.get(&innovation) {
            return s;
        }
        let s = self.fresh_split();
        self.splits.insert(innovation, s);
        s
    }
    /// A split with numbers never given before.
    pub fn fresh_split(&mut self) -> (u32, u64, u64) {
        let s = (
            self.next_node,
            self.next_innovation,
            self.next_innovation + 1,
        );
        self.next_node += 1;
        self.next_innovation += 2;
        s
    }
}

/// Disjoint, excess and matching genes of two genomes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    pub matching: usize,
    pub disjoint: usize,
    pub excess: usize,
    /// Sum of `|w_a - w_b|` over matching genes.
    pub weight_diff: f64,
}

/// Coefficients of the compatibility distance `c1 E / N + c2 D / N + c3 avgW`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DistanceCoefficients {
    pub excess: f64,
    pub disjoint: f64,
    pub weight: f64,
    /// Divide by the larger genome's size (`true`) or by 1 (`false`, as both Stanley's
    /// NEAT 1.2.1 code and Gauci's HyperNEAT do).
    pub normalise: bool,
}

/// A NEAT genome. Nodes sorted by id, links by innovation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Genome {
    pub nodes: Vec<NodeGene>,
    pub links: Vec<LinkGene>,
}

impl Genome {
    /// `inputs` inputs (a bias first if `bias`), `outputs` outputs, every input linked
    /// to every output (innovation `i * outputs + o`, node ids inputs first), weights
    /// `U(-range, range)` from `rng`.
    pub fn fully_connected<R: Rng + ?Sized>(
        inputs: usize,
        outputs: usize,
        bias: bool,
        output_activation: Activation,
        range: f64,
        rng: &mut R,
    ) -> Genome {
        let mut nodes = Vec::with_capacity(inputs + outputs);
        for i in 0..inputs {
            let kind = if bias && i == 0 {
                NodeKind::Bias
            } else {
                NodeKind::Input
            };
            nodes.push(NodeGene {
                id: i as u32,
                kind,
                activation: Activation::Identity,
            });
        }
        for o in 0..outputs {
            nodes.push(NodeGene {
                id: (inputs + o) as u32,
                kind: NodeKind::Output,
                activation: output_activation,
            });
        }
        let mut links = Vec::with_capacity(inputs * outputs);
        for i in 0..inputs {
            for o in 0..outputs {
                links.push(LinkGene {
                    innovation: (i * outputs + o) as u64,
                    from: i as u32,
                    to: (inputs + o) as u32,
                    weight: rng.random_range(-range..=range),
                    enabled: true,
                    born: 0,
                });
            }
        }
        Genome { nodes, links }
    }

    /// The innovation table that goes with [`Genome::fully_connected`].
    pub fn initial_innovations(inputs: usize, outputs: usize) -> Innovations {
        Innovations::new((inputs * outputs) as u64, (inputs + outputs) as u32)
    }

    fn node(&self, id: u32) -> Option<&NodeGene> {
        self.nodes
            .binary_search_by_key(&id, |n| n.id)
            .ok()
            .map(|i| &self.nodes[i])
    }

    fn insert_node(&mut self, n: NodeGene) {
        if let Err(i) = self.nodes.binary_search_by_key(&n.id, |m| m.id) {
            self.nodes.insert(i, n);
        }
    }

    fn insert_link(&mut self, l: LinkGene) {
        match self
            .links
            .binary_search_by_key(&l.innovation, |m| m.innovation)
        {
            Ok(i) => self.links[i] = l,
            Err(i) => self.links.insert(i, l),
        }
    }

    /// Hidden nodes.
    pub fn hidden_count(&self) -> usize {
        self.nodes
            .iter()
            .filter(|n| n.kind == NodeKind::Hidden)
            .count()
    }

    /// Enabled links.
    pub fn enabled_count(&self) -> usize {
        self.links.iter().filter(|l| l.enabled).count()
    }

    /// Add-node: splits a random enabled link `a -> b` into `a -> new` (weight 1) and
    /// `new -> b` (the old weight); the old link is disabled. Returns false if there is
    /// no enabled link.
    pub fn add_node<R: Rng + ?Sized>(
        &mut self,
        rng: &mut R,
        innovations: &mut Innovations,
        generation: u32,
        activation: Activation,
    ) -> bool {
        let enabled: Vec<usize> = (0..self.links.len())
            .filter(|&i| self.links[i].enabled)
            .collect();
        if enabled.is_empty() {
            return false;
        }
        let k = enabled[rng.random_range(0..enabled.len())];
        self.split_link(k, innovations, generation, activation);
        true
    }

    /// Splits link number `k` (index into `links`), see [`Genome::add_node`].
    pub fn split_link(
        &mut self,
        k: usize,
        innovations: &mut Innovations,
        generation: u32,
        activation: Activation,
    ) -> u32 {
        let old = self.links[k];
        self.links[k].enabled = false;
        let mut s = innovations.split(old.innovation);
        if self.node(s.0).is_some() {
            // This genome split the same (re-enabled) link already this generation.
            s = innovations.fresh_split();
        }
        let (node, in_innov, out_innov) = s;
        self.insert_node(NodeGene {
            id: node,
            kind: NodeKind::Hidden,
            activation,
        });
        self.insert_link(LinkGene {
            innovation: in_innov,
            from: old.from,
            to: node,
            weight: 1.0,
            enabled: true,
            born: generation,
        });
        self.insert_link(LinkGene {
            innovation: out_innov,
            from: node,
            to: old.to,
            weight: old.weight,
            enabled: true,
            born: generation,
        });
        node
    }

    /// Whether `to` reaches `from` through enabled or disabled links (so `from -> to`
    /// would close a cycle).
    fn reaches(&self, to: u32, from: u32) -> bool {
        if to == from {
            return true;
        }
        let mut stack = vec![to];
        let mut seen = std::collections::HashSet::new();
        while let Some(n) = stack.pop() {
            if n == from {
                return true;
            }
            if !seen.insert(n) {
                continue;
            }
            for l in &self.links {
                if l.from == n {
                    stack.push(l.to);
                }
            }
        }
        false
    }

    /// Add-link: up to `tries` random pairs (source any node, target a hidden or
    /// output node); with probability `recur_prob` the new link must be recurrent
    /// (closes a cycle, self-loops included), otherwise it must not. Weight
    /// `U(-range, range)`. Returns false if no new pair was found.
    pub fn add_link<R: Rng + ?Sized>(
        &mut self,
        rng: &mut R,
        innovations: &mut Innovations,
        generation: u32,
        recur_prob: f64,
        range: f64,
        tries: usize,
    ) -> bool {
        let targets: Vec<u32> = self
            .nodes
            .iter()
            .filter(|n| matches!(n.kind, NodeKind::Output | NodeKind::Hidden))
            .map(|n| n.id)
            .collect();
        if targets.is_empty() {
            return false;
        }
        let recurrent = rng.random_bool(recur_prob.clamp(0.0, 1.0));
        for _ in 0..tries {
            let from = self.nodes[rng.random_range(0..self.nodes.len())].id;
            let to = targets[rng.random_range(0..targets.len())];
            if self.links.iter().any(|l| l.from == from && l.to == to) {
                continue;
            }
            if self.reaches(to, from) != recurrent {
                continue;
            }
            let innovation = innovations.link(from, to);
            self.insert_link(LinkGene {
                innovation,
                from,
                to,
                weight: rng.random_range(-range..=range),
                enabled: true,
                born: generation,
            });
            return true;
        }
        false
    }

    /// Toggle-enable: flips a random link; a link is not disabled if its target would
    /// be left with no enabled input.
    pub fn toggle_enable<R: Rng + ?Sized>(&mut self, rng: &mut R) {
        if self.links.is_empty() {
            return;
        }
        let k = rng.random_range(0..self.links.len());
        let l = self.links[k];
        if l.enabled {
            let others = self
                .links
                .iter()
                .enumerate()
                .any(|(i, m)| i != k && m.enabled && m.to == l.to);
            if !others {
                return;
            }
        }
        self.links[k].enabled = !l.enabled;
    }

    /// Re-enable: enables the first disabled link (Stanley's `mutate_gene_reenable`).
    pub fn reenable(&mut self) {
        if let Some(l) = self.links.iter_mut().find(|l| !l.enabled) {
            l.enabled = true;
        }
    }

    /// Aligns the link genes of `a` and `b` by innovation number.
    pub fn align(a: &Genome, b: &Genome) -> Alignment {
        let (mut i, mut j) = (0, 0);
        let mut al = Alignment {
            matching: 0,
            disjoint: 0,
            excess: 0,
            weight_diff: 0.0,
        };
        let (la, lb) = (&a.links, &b.links);
        while i < la.len() && j < lb.len() {
            let (x, y) = (la[i].innovation, lb[j].innovation);
            if x == y {
                al.matching += 1;
                al.weight_diff += (la[i].weight - lb[j].weight).abs();
                i += 1;
                j += 1;
            } else if x < y {
                al.disjoint += 1;
                i += 1;
            } else {
                al.disjoint += 1;
                j += 1;
            }
        }
        al.excess = (la.len() - i) + (lb.len() - j);
        al
    }

    /// The compatibility distance `c1 E / N + c2 D / N + c3 avgW`.
    pub fn distance(a: &Genome, b: &Genome, c: &DistanceCoefficients) -> f64 {
        let al = Genome::align(a, b);
        let n = if c.normalise {
            a.links.len().max(b.links.len()).max(1) as f64
        } else {
            1.0
        };
        let avg_w = if al.matching > 0 {
            al.weight_diff / al.matching as f64
        } else {
            0.0
        };
        c.excess * al.excess as f64 / n + c.disjoint * al.disjoint as f64 / n + c.weight * avg_w
    }

    /// Aligned crossover. `a` is the fitter parent (or equal): matching genes come from
    /// either parent at random (or, if `average`, with the two weights averaged),
    /// disjoint and excess genes from `a` only; a matching gene disabled in either parent
    /// stays disabled with probability 0.75.
    pub fn crossover<R: Rng + ?Sized>(
        a: &Genome,
        b: &Genome,
        average: bool,
        rng: &mut R,
    ) -> Genome {
        let mut links = Vec::with_capacity(a.links.len());
        let mut j = 0;
        for la in &a.links {
            while j < b.links.len() && b.links[j].innovation < la.innovation {
                j += 1;
            }
            let mut g = *la;
            if j < b.links.len() && b.links[j].innovation == la.innovation {
                let lb = b.links[j];
                if average {
                    g.weight = (la.weight + lb.weight) / 2.0;
                } else if rng.random_bool(0.5) {
                    g = lb;
                }
                g.enabled = if !la.enabled || !lb.enabled {
                    !rng.random_bool(0.75)
                } else {
                    true
                };
            }
            links.push(g);
        }
        let mut nodes: Vec<NodeGene> = a
            .nodes
            .iter()
            .filter(|n| n.kind != NodeKind::Hidden)
            .copied()
            .collect();
        let mut child = Genome {
            nodes: Vec::new(),
            links,
        };
        for l in &child.links {
            for id in [l.from, l.to] {
                if let Some(n) = a.node(id).or_else(|| b.node(id)) {
                    if n.kind == NodeKind::Hidden {
                        nodes.push(*n);
                    }
                }
            }
        }
        nodes.sort_by_key(|n| n.id);
        nodes.dedup_by_key(|n| n.id);
        child.nodes = nodes;
        child
    }

    /// Compiles the enabled links into a network.
    pub fn network(&self) -> Network {
        Network::new(self)
    }
}

/// A genome's phenotype. Every non-input node is `act(sum of w * source)`; inputs hold
/// the given values. [`Network::activate`] relaxes the network for a number of passes
/// from zero (synchronous updates; what Gauci's HyperNEAT calls extra activation
/// updates); for an acyclic network whose depth is at most the pass count this equals
/// one feed-forward pass in topological order, which is what is computed then.
#[derive(Debug, Clone)]
pub struct Network {
    inputs: usize,
    outputs: Vec<usize>,
    /// Per node (compact index): activation and incoming `(source, weight)`.
    act: Vec<Activation>,
    incoming: Vec<Vec<(usize, f64)>>,
    /// Topological order of non-input nodes, if acyclic, and the depth.
    order: Option<(Vec<usize>, usize)>,
}

impl Network {
    fn new(g: &Genome) -> Network {
        let index: HashMap<u32, usize> =
            g.nodes.iter().enumerate().map(|(i, n)| (n.id, i)).collect();
        let n = g.nodes.len();
        let mut incoming = vec![Vec::new(); n];
        for l in g.links.iter().filter(|l| l.enabled) {
            if let (Some(&f), Some(&t)) = (index.get(&l.from), index.get(&l.to)) {
                incoming[t].push((f, l.weight));
            }
        }
        let is_input = |i: usize| matches!(g.nodes[i].kind, NodeKind::Input | NodeKind::Bias);
        let inputs = g
            .nodes
            .iter()
            .filter(|n| matches!(n.kind, NodeKind::Input | NodeKind::Bias))
            .count();
        // Kahn's algorithm over non-input nodes; depth = longest path in links.
        let mut indeg = vec![0usize; n];
        let mut out_edges = vec![Vec::new(); n];
        for (t, inc) in incoming.iter().enumerate() {
            for &(f, _) in inc {
                if !is_input(f) {
                    indeg[t] += 1;
                    out_edges[f].push(t);
                }
            }
        }
        let mut depth = vec![1usize; n];
        let mut ready: Vec<usize> = (0..n).filter(|&i| !is_input(i) && indeg[i] == 0).collect();
        let mut order = Vec::new();
        while let Some(i) = ready.pop() {
            order.push(i);
            for &t in &out_edges[i] {
                depth[t] = depth[t].max(depth[i] + 1);
                indeg[t] -= 1;
                if indeg[t] == 0 {
                    ready.push(t);
                }
            }
        }
        let non_inputs = (0..n).filter(|&i| !is_input(i)).count();
        let order = (order.len() == non_inputs).then(|| {
            let d = order.iter().map(|&i| depth[i]).max().unwrap_or(0);
            (order, d)
        });
        Network {
            inputs,
            outputs: (0..n)
                .filter(|&i| g.nodes[i].kind == NodeKind::Output)
                .collect(),
            act: g.nodes.iter().map(|n| n.activation).collect(),
            incoming,
            order,
        }
    }

    /// Input count (bias included).
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Whether the network has no cycle.
    pub fn is_acyclic(&self) -> bool {
        self.order.is_some()
    }

    /// Sets the inputs (in node order: the bias, if any, is `input[0]`), relaxes for
    /// `passes` passes, writes the outputs (in node order) to `out`. `values` is scratch.
    pub fn activate(&self, input: &[f64], passes: usize, values: &mut Vec<f64>, out: &mut [f64]) {
        let n = self.act.len();
        values.clear();
        values.resize(n, 0.0);
        values[..self.inputs].copy_from_slice(&input[..self.inputs]);
        match &self.order {
            Some((order, depth)) if *depth <= passes => {
                for &i in order {
                    let s: f64 = self.incoming[i].iter().map(|&(f, w)| w * values[f]).sum();
                    values[i] = self.act[i].apply(s);
                }
            }
            _ => self.relax_values(values, passes),
        }
        for (o, &i) in out.iter_mut().zip(&self.outputs) {
            *o = values[i];
        }
    }

    /// [`Network::activate`] for `b` input vectors at once, with the same bits: input
    /// `j` of vector `k` is `inputs[j * b + k]`, output `o` of vector `k` is written to
    /// `out[o * b + k]`. `values` is scratch.
    ///
    /// An acyclic network is evaluated node by node over the whole batch (each sum in
    /// the same order as [`Network::activate`]'s, from the same neutral element, so
    /// every vector gets exactly the bits of its own call); HyperNEAT queries the CPPN
    /// for the `N^2` links of an output node this way, without an allocation per link.
    pub fn activate_batch(
        &self,
        inputs: &[f64],
        b: usize,
        passes: usize,
        values: &mut Vec<f64>,
        out: &mut [f64],
    ) {
        let n = self.act.len();
        let Some((order, _)) = self.order.as_ref().filter(|(_, depth)| *depth <= passes) else {
            // A recurrent (or too deep) network: vector by vector.
            let mut one = vec![0.0; self.inputs];
            let mut res = vec![0.0; self.outputs.len()];
            for k in 0..b {
                for (j, v) in one.iter_mut().enumerate() {
                    *v = inputs[j * b + k];
                }
                self.activate(&one, passes, values, &mut res);
                for (o, &r) in res.iter().enumerate() {
                    out[o * b + k] = r;
                }
            }
            return;
        };
        // `f64`'s `Sum` folds from its neutral element (-0.0 in today's std); use the
        // same one so that an empty or all-zero sum keeps its sign.
        let neutral: f64 = std::iter::empty::<f64>().sum();
        values.clear();
        values.resize((n + 1) * b, 0.0);
        values[..self.inputs * b].copy_from_slice(&inputs[..self.inputs * b]);
        let (nodes, acc) = values.split_at_mut(n * b);
        for &i in order {
            acc.fill(neutral);
            for &(f, w) in &self.incoming[i] {
                for (a, &v) in acc.iter_mut().zip(&nodes[f * b..(f + 1) * b]) {
                    *a += w * v;
                }
            }
            let act = self.act[i];
            for (d, &a) in nodes[i * b..(i + 1) * b].iter_mut().zip(acc.iter()) {
                *d = act.apply(a);
            }
        }
        for (o, &i) in self.outputs.iter().enumerate() {
            out[o * b..(o + 1) * b].copy_from_slice(&nodes[i * b..(i + 1) * b]);
        }
    }

    /// `passes` synchronous updates of every non-input node, from `values`.
    fn relax_values(&self, values: &mut [f64], passes: usize) {
        let mut next = values.to_vec();
        for _ in 0..passes {
            for (i, slot) in next.iter_mut().enumerate().skip(self.inputs) {
                let s: f64 = self.incoming[i].iter().map(|&(f, w)| w * values[f]).sum();
                *slot = self.act[i].apply(s);
            }
            values[self.inputs..].copy_from_slice(&next[self.inputs..]);
        }
    }

    /// The relaxation without the feed-forward shortcut (for tests).
    pub fn relax(&self, input: &[f64], passes: usize, out: &mut [f64]) {
        let mut values = vec![0.0; self.act.len()];
        values[..self.inputs].copy_from_slice(&input[..self.inputs]);
        self.relax_values(&mut values, passes);
        for (o, &i) in out.iter_mut().zip(&self.outputs) {
            *o = values[i];
        }
    }
}
