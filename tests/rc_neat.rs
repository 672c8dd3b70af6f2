//! NEAT and HyperNEAT (thesis chapter 4) on hand-made genomes, the CPPN against
//! hand-computed values, HyperNEAT solving 4 x 4, determinism across thread counts, the
//! random-step movement on hand-made landscapes and worlds.

use std::path::Path;

use deepga::rc::neat::genome::{
    Activation, DistanceCoefficients, Genome, Innovations, LinkGene, NodeGene, NodeKind,
};
use deepga::rc::neat::hyperneat::{
    coordinate, cppn_input, normalise_node, raw_weight, CppnSettings, DeltaSign, Substrate,
    WeakLinks,
};
use std::collections::BTreeSet;

use deepga::rc::agents::{play_world, AgentAction, RcAgent, WorldResult};
use deepga::rc::neat::run::{landscape_agent, NeatConfig, RunState, ValueSheet};
use deepga::rc::neat::{landscape_move_n, random_step_n, static_move_n, Movement, SheetNet};
use deepga::rc::world::{Cell, Death, Move, Shape, StepOutcome, World};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

fn node(id: u32, kind: NodeKind, activation: Activation) -> NodeGene {
    NodeGene {
        id,
        kind,
        activation,
    }
}

fn link(innovation: u64, from: u32, to: u32, weight: f64) -> LinkGene {
    LinkGene {
        innovation,
        from,
        to,
        weight,
        enabled: true,
        born: 0,
    }
}

/// Inputs 0, 1, output 2, hidden 3.. as needed; links with the given innovations.
fn genome(links: &[(u64, u32, u32, f64)]) -> Genome {
    let mut nodes = vec![
        node(0, NodeKind::Input, Activation::Identity),
        node(1, NodeKind::Input, Activation::Identity),
        node(2, NodeKind::Output, Activation::Sigmoid),
    ];
    for &(_, f, t, _) in links {
        for id in [f, t] {
            if id > 2 && !nodes.iter().any(|n| n.id == id) {
                nodes.push(node(id, NodeKind::Hidden, Activation::Sigmoid));
            }
        }
    }
    nodes.sort_by_key(|n| n.id);
    Genome {
        nodes,
        links: links.iter().map(|&(i, f, t, w)| link(i, f, t, w)).collect(),
    }
}

fn pair() -> (Genome, Genome) {
    let a = genome(&[
        (0, 0, 2, 0.5),
        (1, 1, 2, 1.0),
        (2, 0, 3, 1.0),
        (4, 3, 2, 0.2),
        (5, 1, 3, 0.1),
    ]);
    let b = genome(&[
        (0, 0, 2, -0.5),
        (1, 1, 2, 1.5),
        (3, 1, 4, 1.0),
        (6, 4, 2, 1.0),
        (7, 0, 4, 1.0),
        (8, 4, 4, 1.0),
    ]);
    (a, b)
}

#[test]
fn alignment_counts_matching_disjoint_and_excess_genes() {
    let (a, b) = pair();
    let al = Genome::align(&a, &b);
    assert_eq!(al.matching, 2);
    // a's 2, 4, 5 and b's 3 lie inside the other's range; b's 6, 7, 8 beyond a's last (5).
    assert_eq!(al.disjoint, 4);
    assert_eq!(al.excess, 3);
    assert!((al.weight_diff - 1.5).abs() < 1e-12);
    assert_eq!(Genome::align(&b, &a), al);
}

#[test]
fn compatibility_distance_by_hand() {
    let (a, b) = pair();
    let mut c = DistanceCoefficients {
        excess: 1.0,
        disjoint: 2.0,
        weight: 0.4,
        normalise: false,
    };
    // 1 * 3 + 2 * 4 + 0.4 * (1.5 / 2)
    assert!((Genome::distance(&a, &b, &c) - 11.3).abs() < 1e-12);
    c.normalise = true;
    assert!((Genome::distance(&a, &b, &c) - (3.0 / 6.0 + 8.0 / 6.0 + 0.3)).abs() < 1e-12);
    assert_eq!(Genome::distance(&a, &a, &c), 0.0);
}

#[test]
fn add_node_splits_a_link_and_disables_it() {
    let mut g = genome(&[(0, 0, 2, 0.5), (1, 1, 2, 0.7)]);
    let mut inn = Innovations::new(2, 3);
    let id = g.split_link(1, &mut inn, 4, Activation::Sine);
    assert_eq!(id, 3);
    assert!(!g.links[1].enabled, "old link disabled");
    let (i, o) = (g.links[2], g.links[3]);
    assert_eq!(
        (i.innovation, i.from, i.to, i.weight, i.born),
        (2, 1, 3, 1.0, 4)
    );
    assert_eq!((o.innovation, o.from, o.to, o.weight), (3, 3, 2, 0.7));
    assert_eq!(g.hidden_count(), 1);
    assert_eq!(
        g.nodes.iter().find(|n| n.id == 3).unwrap().activation,
        Activation::Sine
    );
    assert_eq!(g.enabled_count(), 3);
}

#[test]
fn identical_mutations_in_one_generation_share_innovation_numbers() {
    let base = genome(&[(0, 0, 2, 0.5), (1, 1, 2, 0.7)]);
    let mut inn = Innovations::new(2, 3);
    let (mut a, mut b) = (base.clone(), base.clone());
    a.split_link(1, &mut inn, 1, Activation::Sigmoid);
    b.split_link(1, &mut inn, 1, Activation::Sigmoid);
    assert_eq!(a, b, "same split, same node id and innovations");
    assert_eq!(inn.link(0, 3), inn.link(0, 3));
    let l = inn.link(0, 3);
    // A new generation: the same split gets new numbers.
    inn.new_generation();
    let mut c = base.clone();
    c.split_link(1, &mut inn, 2, Activation::Sigmoid);
    assert_eq!(c.links[2].innovation, l + 1);
    assert_eq!(c.nodes.last().unwrap().id, 4);
    assert_ne!(inn.link(0, 3), l);
}

#[test]
fn crossover_takes_disjoint_and_excess_genes_from_the_fitter_parent() {
    use rand::SeedableRng;
    let (a, b) = pair();
    for seed in 0..20 {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        let child = Genome::crossover(&a, &b, false, &mut rng);
        let innovs: Vec<u64> = child.links.iter().map(|l| l.innovation).collect();
        assert_eq!(innovs, vec![0, 1, 2, 4, 5]);
        // Matching genes come from one parent or the other.
        assert!([0.5, -0.5].contains(&child.links[0].weight));
        assert!([1.0, 1.5].contains(&child.links[1].weight));
        assert!(child.nodes.iter().any(|n| n.id == 3) && !child.nodes.iter().any(|n| n.id == 4));
        let avg = Genome::crossover(&a, &b, true, &mut rng);
        assert_eq!(avg.links[0].weight, 0.0);
        assert_eq!(avg.links[1].weight, 1.25);
    }
}

#[test]
fn the_network_computes_by_hand_and_relaxation_agrees() {
    // out = sigmoid(0.5 x0 + 0.2 * sigmoid(1.0 x0 + 0.1 x1)); x1 -> out 1.0.
    let g = genome(&[
        (0, 0, 2, 0.5),
        (1, 1, 2, 1.0),
        (2, 0, 3, 1.0),
        (4, 3, 2, 0.2),
        (5, 1, 3, 0.1),
    ]);
    let net = g.network();
    assert!(net.is_acyclic());
    let s = |x: f64| 1.0 / (1.0 + (-x).exp());
    let (x0, x1) = (0.8, -0.3);
    let want = s(0.5 * x0 + x1 + 0.2 * s(x0 + 0.1 * x1));
    let mut out = [0.0];
    net.activate(&[x0, x1], 20, &mut Vec::new(), &mut out);
    assert!((out[0] - want).abs() < 1e-12);
    let mut relaxed = [0.0];
    net.relax(&[x0, x1], 20, &mut relaxed);
    assert_eq!(out, relaxed);
    // One pass is not enough for a depth-2 network.
    net.relax(&[x0, x1], 1, &mut relaxed);
    assert!((relaxed[0] - s(0.5 * x0 + x1 + 0.2 * 0.0)).abs() < 1e-12);
}

#[test]
fn cppn_weights_match_hand_computed_values() {
    // CPPN: bias(0), x1, y1, x2, y2 -> output 5 (signed sigmoid); weights 1, 0, 0, 2, 0.
    let mut nodes = vec![node(0, NodeKind::Bias, Activation::Identity)];
    for i in 1..5 {
        nodes.push(node(i, NodeKind::Input, Activation::Identity));
    }
    nodes.push(node(5, NodeKind::Output, Activation::SignedSigmoid));
    let links = vec![link(0, 0, 5, 1.0), link(3, 3, 5, 2.0)];
    let cppn = Genome { nodes, links };
    let s = CppnSettings {
        deltas: false,
        delta_sign: DeltaSign::Code,
        weak_links: WeakLinks::Keep,
    };
    let sub = Substrate::build(&cppn, &s, 2);
    let ss = |x: f64| 2.0 / (1.0 + (-x).exp()) - 1.0;
    // Output cell 0 is x2 = -1, cell 1 is x2 = +1 (row y = 0).
    assert!((sub.weight(3, 0) - 3.0 * ss(0.3 - 2.0)).abs() < 1e-12);
    assert!((sub.weight(2, 1) - 3.0 * ss(0.3 + 2.0)).abs() < 1e-12);
    // The thresholded rule.
    assert_eq!(raw_weight(0.2, WeakLinks::Drop), 0.0);
    assert_eq!(raw_weight(-0.1, WeakLinks::Drop), 0.0);
    assert!((raw_weight(0.6, WeakLinks::Drop) - 1.5).abs() < 1e-12);
    assert!((raw_weight(-1.0, WeakLinks::Drop) + 3.0).abs() < 1e-12);
    // Per-node normalisation: [3, 4] -> norm 3; [0.01, 1] -> the small one dropped.
    let mut w = [3.0, 4.0];
    normalise_node(&mut w);
    assert!((w[0] - 1.8).abs() < 1e-12 && (w[1] - 2.4).abs() < 1e-12);
    let mut w = [0.01, 1.0];
    normalise_node(&mut w);
    assert_eq!(w, [0.0, 3.0]);
    // Inputs and coordinates.
    assert_eq!(coordinate(0, 4), -1.0);
    assert_eq!(coordinate(3, 4), 1.0);
    let d = CppnSettings { deltas: true, ..s };
    assert_eq!(
        cppn_input(&d, 0.5, 0.0, -1.0, 1.0),
        vec![0.3, 0.5, 0.0, -1.0, 1.0, -1.5, 1.0]
    );
    let t = CppnSettings {
        delta_sign: DeltaSign::Thesis,
        ..d
    };
    assert_eq!(cppn_input(&t, 0.5, 0.0, -1.0, 1.0)[5..], [1.5, -1.0]);
    // The substrate: output = signed sigmoid of the weighted sum.
    let mut out = [0.0; 4];
    sub.sheet(&[1.0, 0.0, 0.0, 0.0], &mut out);
    assert!((out[1] - ss(sub.weight(0, 1))).abs() < 1e-12);
}

/// A CPPN with every hidden activation, deltas wired in, and optionally a cycle.
fn rich_cppn(deltas: bool, cycle: bool) -> Genome {
    let inputs = if deltas { 7 } else { 5 };
    let mut nodes = vec![node(0, NodeKind::Bias, Activation::Identity)];
    for i in 1..inputs {
        nodes.push(node(i, NodeKind::Input, Activation::Identity));
    }
    let out = inputs;
    nodes.push(node(out, NodeKind::Output, Activation::SignedSigmoid));
    let hidden = [
        Activation::Sigmoid,
        Activation::Sine,
        Activation::Gaussian,
        Activation::Linear,
    ];
    for (h, &a) in hidden.iter().enumerate() {
        nodes.push(node(out + 1 + h as u32, NodeKind::Hidden, a));
    }
    let mut links = Vec::new();
    let mut innovation = 0;
    let mut add = |from: u32, to: u32, weight: f64| {
        links.push(link(innovation, from, to, weight));
        innovation += 1;
    };
    // Every input into every hidden node, hidden nodes in a chain, all into the output.
    for h in 0..4u32 {
        for i in 0..inputs {
            add(
                i,
                out + 1 + h,
                0.7 * (i as f64 + 1.0) * (-1.0f64).powi((i + h) as i32),
            );
        }
        if h > 0 {
            add(out + h, out + 1 + h, 1.3 - 0.4 * h as f64);
        }
        add(out + 1 + h, out, 1.1 * (h as f64 - 1.5));
    }
    add(1, out, 0.9);
    if cycle {
        add(out + 4, out + 1, 0.5);
    }
    Genome { nodes, links }
}

#[test]
fn the_batched_substrate_query_equals_one_query_per_link_bit_for_bit() {
    for (deltas, delta_sign, weak_links, cycle) in [
        (true, DeltaSign::Code, WeakLinks::Drop, false),
        (true, DeltaSign::Thesis, WeakLinks::Keep, false),
        (false, DeltaSign::Code, WeakLinks::Drop, false),
        (true, DeltaSign::Code, WeakLinks::Drop, true),
    ] {
        let s = CppnSettings {
            deltas,
            delta_sign,
            weak_links,
        };
        let cppn = rich_cppn(deltas, cycle);
        let net = cppn.network();
        assert_eq!(net.is_acyclic(), !cycle);
        let n = 5;
        let sub = Substrate::build(&cppn, &s, n);
        let n2 = n * n;
        let (mut values, mut out) = (Vec::new(), [0.0]);
        let mut links = 0;
        for o in 0..n2 {
            let (x2, y2) = (coordinate(o % n, n), coordinate(o / n, n));
            let mut column: Vec<f64> = (0..n2)
                .map(|i| {
                    let (x1, y1) = (coordinate(i % n, n), coordinate(i / n, n));
                    net.activate(&cppn_input(&s, x1, y1, x2, y2), 20, &mut values, &mut out);
                    raw_weight(out[0], weak_links)
                })
                .collect();
            if weak_links == WeakLinks::Drop {
                normalise_node(&mut column);
            }
            for (i, &c) in column.iter().enumerate() {
                assert_eq!(sub.weight(i, o).to_bits(), c.to_bits(), "link {i} -> {o}");
                links += (c != 0.0) as usize;
            }
        }
        // The genome is not degenerate: some links kept, some dropped.
        assert!(links > n2 && (weak_links == WeakLinks::Keep || links < n2 * n2));
    }
}

fn config(name: &str) -> NeatConfig {
    NeatConfig::load(Path::new(&format!("configs/rc_task/neat/{name}.toml"))).unwrap()
}

fn run(cfg: &NeatConfig, seed: u64, gens: u32) -> RunState {
    let table = cfg.dn_table().unwrap();
    let mut st = RunState::new(cfg, seed);
    while !st.done(cfg) && st.generation < gens {
        st.step(cfg, &table);
    }
    st
}

#[test]
fn runs_are_identical_on_one_and_two_threads() {
    for (name, movement) in [
        ("exp1_neat04", Movement::Static),
        ("exp1_neat04", Movement::RandomStep),
        ("exp1_hyperneat", Movement::Static),
    ] {
        let mut cfg = config(name);
        cfg.movement = movement;
        cfg.neat.pop_size = 60;
        cfg.target_fitness = 4.1; // never stops early
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let a = one.install(|| run(&cfg, 7, 4));
        let b = two.install(|| run(&cfg, 7, 4));
        assert_eq!(a, b, "{name} {movement:?}");
        if movement == Movement::RandomStep {
            let mut s = cfg.clone();
            s.movement = Movement::Static;
            assert_ne!(a, run(&s, 7, 4), "the random steps change the run");
        }
        assert_ne!(a, run(&cfg, 8, 4), "{name}: another seed differs");
    }
}

#[test]
fn hyperneat_solves_four_by_four_within_a_hundred_generations() {
    // The experiment-1 config as shipped (population 1000, modified fitness).
    let mut cfg = config("exp1_hyperneat");
    cfg.max_generations = 100;
    for seed in [1, 2] {
        let st = run(&cfg, seed, 100);
        assert!(
            st.solved,
            "seed {seed}: best {:?}",
            st.history.last().map(|h| h.best)
        );
    }
}

/// `run_to_cap`: the run is the same up to the target, goes on to `max_generations` (2
/// more here, where the last best is below the best so far), records the generation at
/// which it first reached the target, and keeps the last generation's best as its
/// champion.
#[test]
fn a_run_to_the_cap_goes_on_after_the_target_and_keeps_the_last_best() {
    let mut cfg = config("exp1_neat04");
    cfg.neat.pop_size = 60;
    cfg.target_fitness = 2.0; // reached within a few generations at this size
    cfg.max_generations = 40;
    let stop = run(&cfg, 3, 40);
    assert!(
        stop.solved,
        "best {:?}",
        stop.history.last().map(|h| h.best)
    );
    let at = stop.generation;
    assert_eq!(stop.solved_at, Some(at));
    let mut to_cap = cfg.clone();
    to_cap.run_to_cap = true;
    to_cap.max_generations = at + 2;
    let cap = run(&to_cap, 3, 40);
    assert_eq!(cap.generation, at + 2, "it goes on to the cap");
    assert!(cap.solved);
    assert_eq!(cap.solved_at, Some(at), "the first generation at target");
    assert_eq!(
        cap.history[..at as usize],
        stop.history[..],
        "the same run until then"
    );
    let last = cap.history.last().unwrap().best;
    // Below the best so far, so the champion tells the two rules apart.
    let best = cap.history.iter().map(|h| h.best).fold(0.0, f64::max);
    assert!(last < best, "last {last}, best {best}: pick another cap");
    assert_eq!(
        cap.champion.as_ref().map(|c| c.1),
        Some(last),
        "the last generation's best"
    );
    // The option stays out of written configs unless it is on.
    assert!(!toml::to_string(&cfg).unwrap().contains("run_to_cap"));
    assert!(toml::to_string(&to_cap)
        .unwrap()
        .contains("run_to_cap = true"));
}

#[test]
fn out_of_range_world_size_is_one_clear_line() {
    let text = std::fs::read_to_string("configs/rc_task/neat/exp1_neat04.toml").unwrap();
    let dir = std::env::temp_dir().join(format!("rc_neat_size_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("bad.toml");
    std::fs::write(&p, text.replace("size = 4", "size = 3")).unwrap();
    let e = NeatConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("world.size = 3") && e.contains("4..=20"), "{e}");
    assert_eq!(e.lines().count(), 1);
}

#[test]
fn a_run_resumed_from_its_json_checkpoint_equals_an_uninterrupted_one() {
    for (name, movement) in [
        ("exp1_neat04", Movement::Static),
        ("exp1_neat04", Movement::RandomStep),
        ("exp1_hyperneat", Movement::Static),
    ] {
        let mut cfg = config(name);
        cfg.movement = movement;
        cfg.neat.pop_size = 40;
        cfg.target_fitness = 4.1;
        let table = cfg.dn_table().unwrap();
        let whole = run(&cfg, 3, 5);
        let mut st = run(&cfg, 3, 2);
        let text = serde_json::to_string(&st).unwrap();
        st = serde_json::from_str(&text).unwrap();
        while st.generation < 5 {
            st.step(&cfg, &table);
        }
        assert!(st == whole, "{name}: the resumed run differs");
    }
}

/// The destination of `mv` from `(x, y)`, which must stay on the `n x n` grid.
fn dest(n: usize, x: usize, y: usize, mv: Move) -> (usize, usize) {
    let (dx, dy) = mv.delta();
    let (nx, ny) = (x as i32 + dx, y as i32 + dy);
    assert!(
        (0..n as i32).contains(&nx) && (0..n as i32).contains(&ny),
        "{mv:?} from ({x}, {y}) leaves the {n} x {n} grid"
    );
    (nx as usize, ny as usize)
}

#[test]
fn random_step_replaces_exactly_waiting_and_stuck_and_stays_on_the_grid() {
    let n = 4;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    // A flat landscape: static movement is stuck everywhere; the random step reaches
    // every on-grid cell of the 3 x 3 block around the agent (staying included), nothing else.
    let flat = vec![0.5; n * n];
    for (x, y) in [(0, 0), (3, 0), (1, 2), (3, 3), (0, 2)] {
        assert_eq!(static_move_n(&flat, n, x, y), None);
        let mut seen = BTreeSet::new();
        for _ in 0..400 {
            let mv = landscape_move_n(&flat, n, x, y, Movement::RandomStep, &mut rng).unwrap();
            seen.insert(dest(n, x, y, mv));
        }
        let mut block = BTreeSet::new();
        for nx in x.saturating_sub(1)..=(x + 1).min(n - 1) {
            for ny in y.saturating_sub(1)..=(y + 1).min(n - 1) {
                block.insert((nx, ny));
            }
        }
        assert_eq!(seen, block, "from ({x}, {y})");
    }
    // A strictly higher neighbour: both rules take it, whatever the random numbers.
    let mut hill = vec![0.0; n * n];
    hill[2 * n + 2] = 1.0; // (2, 2)
    for (x, y) in [(1, 1), (3, 3), (2, 1)] {
        let s = static_move_n(&hill, n, x, y).unwrap();
        assert_ne!(s, Move::Stay);
        for _ in 0..50 {
            let r = landscape_move_n(&hill, n, x, y, Movement::RandomStep, &mut rng);
            assert_eq!(r, Some(s));
        }
    }
    // Only the 5 x 5 ring is higher: static waits; the random step moves at random (the
    // author's code has no waiting: it roams wherever no Moore neighbour is higher).
    assert_eq!(static_move_n(&hill, n, 0, 0), Some(Move::Stay));
    let moves: BTreeSet<_> = (0..100)
        .map(|_| landscape_move_n(&hill, n, 0, 0, Movement::RandomStep, &mut rng).unwrap() as usize)
        .collect();
    assert!(moves.len() > 1, "{moves:?}");
    // Static movement never draws a random number.
    assert_eq!(
        landscape_move_n(&flat, n, 1, 1, Movement::Static, &mut rng),
        None
    );
    // The same seed gives the same steps, another seed other steps.
    let steps = |seed| {
        let mut r = Xoshiro256PlusPlus::seed_from_u64(seed);
        (0..40)
            .map(|_| random_step_n(&mut r, n, 1, 1))
            .collect::<Vec<_>>()
    };
    assert_eq!(steps(9), steps(9));
    assert_ne!(steps(9), steps(10));
}

/// A hand-made 4 x 4 world: grass, a trap at (1, 1), the resource at (3, 3), start (0, 3).
fn flat_world(shape: Shape) -> World {
    let mut w = World::empty_sized(shape);
    w.set(1, 1, Cell::Trap);
    w.set(3, 3, Cell::Resource);
    w.set_start(0, 3);
    w
}

#[test]
fn landscape_agent_random_steps_only_where_static_movement_would_not_climb() {
    let mut cfg = config("exp1_neat04");
    let table = cfg.dn_table().unwrap();
    // The network's output is flat, so the landscape is the iota grid: the resource is
    // +1, the trap -1, grass 0. From (0, 3) nothing is higher within 5 x 5 at first.
    let net = ValueSheet(vec![0.0; 16]);
    let world = flat_world(cfg.world.shape());
    let mut agent = landscape_agent(&cfg, &table, &net, 1);
    assert_eq!(
        play_world(&mut agent, &mut world.clone(), 200, None),
        WorldResult::Failed {
            death: Death::Stuck,
            age: 0
        },
        "static movement is stuck at the start"
    );
    cfg.movement = Movement::RandomStep;
    let (mut random_steps, mut climbs, mut trap_deaths, mut completed) = (0, 0, 0, 0);
    for seed in 0..200u64 {
        let mut w = world.clone();
        let mut agent = landscape_agent(&cfg, &table, &net, seed);
        agent.reset();
        let mut state = w.start_state();
        loop {
            let land = agent.landscape(&w, &state).to_vec();
            let stat = static_move_n(&land, 4, state.x, state.y);
            let AgentAction::Step(mv, act) = agent.act(&w, &state) else {
                panic!("random-step movement is never stuck");
            };
            dest(4, state.x, state.y, mv);
            match stat {
                Some(m) if m != Move::Stay => {
                    assert_eq!(mv, m, "a strictly higher neighbour is always climbed");
                    climbs += 1;
                }
                _ => random_steps += 1,
            }
            match w.step(&mut state, mv, act, 200) {
                StepOutcome::Continue => {}
                StepOutcome::Completed => {
                    completed += 1;
                    break;
                }
                StepOutcome::Died(d) => {
                    // The trap is not excluded from a random step (the author's rule).
                    if d == Death::Trap {
                        trap_deaths += 1;
                    }
                    break;
                }
            }
        }
    }
    assert!(random_steps > 0 && climbs > 0 && completed > 0 && trap_deaths > 0);
    // Deterministic per seed: the same agent seed plays the same path; seeds differ.
    let path = |seed| {
        let mut agent = landscape_agent(&cfg, &table, &net, seed);
        let mut p = Vec::new();
        let r = play_world(&mut agent, &mut world.clone(), 200, Some(&mut p));
        (r, p)
    };
    assert_eq!(path(3), path(3));
    assert!((0..20).any(|s| path(s) != path(3)));
}

#[test]
fn chapter_4_configs_load_and_name_their_movement() {
    let mut n = 0;
    for e in std::fs::read_dir("configs/rc_task/neat").unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let c = NeatConfig::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let random = p.to_string_lossy().ends_with("_random_step.toml");
            let want = if random {
                Movement::RandomStep
            } else {
                Movement::Static
            };
            assert_eq!(c.movement, want, "{}", p.display());
            n += 1;
        }
    }
    assert!(n >= 12);
    // Static movement is the default and is left out of a written config.
    let c = config("exp1_neat04");
    assert!(!toml::to_string(&c).unwrap().contains("movement"));
    let mut r = c.clone();
    r.movement = Movement::RandomStep;
    assert!(toml::to_string(&r)
        .unwrap()
        .contains("movement = \"random_step\""));
}
