//! World generation invariants and the step rules, with a scripted bridge builder.

use std::collections::VecDeque;

use deepga::rc::agents::{play_run, play_world, AgentAction, RcAgent, WorldResult};
use deepga::rc::world::{
    resource_x, world_seed, AgentState, Cell, Death, Move, StepOutcome, World, RESOURCE_Y, SIZE,
};

#[test]
fn generation_invariants_hold_over_thousands_of_seeds() {
    for seed in 0..3000u64 {
        for w in 0..=3u8 {
            let world = World::generate(seed.wrapping_mul(0x9E37) ^ w as u64, w).unwrap();
            let wu = w as usize;
            // Water: exactly the columns 14 .. 14 + w, full height.
            for y in 0..SIZE {
                for x in 0..SIZE {
                    let water = (14..14 + wu).contains(&x);
                    assert_eq!(world.get(x, y) == Cell::Water, water, "seed {seed} w {w}");
                }
            }
            assert_eq!(world.count(Cell::Water), 20 * wu);
            assert_eq!(world.count(Cell::Stone), 17 + wu, "seed {seed} w {w}");
            let traps = world.count(Cell::Trap);
            assert!((1..=7).contains(&traps), "seed {seed}: {traps} traps");
            assert_eq!(world.count(Cell::Resource), 1);
            assert_eq!(world.resource(), Some((resource_x(w), RESOURCE_Y)));
            for y in 0..SIZE {
                for x in 0..SIZE {
                    if world.get(x, y) == Cell::Stone {
                        assert!(x <= 14, "stone at x = {x}");
                    }
                }
            }
            let (sx, sy) = world.start();
            assert_eq!(sx, 0);
            assert_eq!(world.get(sx, sy), Cell::Grass, "start on grass");
            // Counts add up: no overlaps.
            let total: usize = Cell::ALL.iter().map(|&c| world.count(c)).sum();
            assert_eq!(total, 400);
        }
    }
}

#[test]
fn traps_may_repeat_so_fewer_than_seven_occur_sometimes() {
    let fewer = (0..5000u64)
        .filter(|&s| World::generate(s, 0).unwrap().count(Cell::Trap) < 7)
        .count();
    // P(a repeat among 7 draws on ~400 cells) is about 5 %.
    assert!(fewer > 50 && fewer < 600, "{fewer} worlds with repeats");
}

fn state(x: usize, y: usize, carrying: bool) -> AgentState {
    AgentState {
        x,
        y,
        carrying,
        age: 0,
    }
}

#[test]
fn death_by_trap_water_and_age() {
    let mut w = World::empty();
    w.set(1, 0, Cell::Trap);
    w.set(0, 1, Cell::Water);
    let mut s = state(0, 0, false);
    assert_eq!(
        w.clone().step(&mut s, Move::Right, false, 100),
        StepOutcome::Died(Death::Trap)
    );
    let mut s = state(0, 0, false);
    assert_eq!(
        w.clone().step(&mut s, Move::Down, true, 100),
        StepOutcome::Died(Death::Water)
    );
    // Carrying but without the act flag: drowns too.
    let mut s = state(0, 0, true);
    assert_eq!(
        w.clone().step(&mut s, Move::Down, false, 100),
        StepOutcome::Died(Death::Water)
    );
    // Age: 99 waits survive, the 100th fails.
    let mut s = state(5, 5, false);
    let mut ww = World::empty();
    for i in 1..100 {
        assert_eq!(
            ww.step(&mut s, Move::Stay, false, 100),
            StepOutcome::Continue,
            "step {i}"
        );
    }
    assert_eq!(
        ww.step(&mut s, Move::Stay, false, 100),
        StepOutcome::Died(Death::Age)
    );
    assert_eq!(s.age, 100);
}

#[test]
fn pick_up_then_put_down_on_water_survives_and_bridges() {
    let mut w = World::empty();
    w.set(1, 0, Cell::Stone);
    w.set(2, 0, Cell::Water);
    w.set(3, 0, Cell::Resource);
    let mut s = state(0, 0, false);
    assert_eq!(
        w.step(&mut s, Move::Right, true, 100),
        StepOutcome::Continue
    );
    assert!(s.carrying);
    assert_eq!(w.get(1, 0), Cell::Grass);
    // A second act on grass does nothing; carrying stays.
    assert_eq!(w.step(&mut s, Move::Stay, true, 100), StepOutcome::Continue);
    assert!(s.carrying);
    assert_eq!(
        w.step(&mut s, Move::Right, true, 100),
        StepOutcome::Continue
    );
    assert!(!s.carrying);
    assert_eq!(w.get(2, 0), Cell::Grass, "the stone fills the water");
    assert_eq!(s.age, 3);
    assert_eq!(
        w.step(&mut s, Move::Right, false, 100),
        StepOutcome::Completed
    );
    assert_eq!(s.age, 3, "the completing step does not age the agent");
}

#[test]
fn standing_on_a_stone_is_allowed_and_only_one_stone_is_carried() {
    let mut w = World::empty();
    w.set(1, 0, Cell::Stone);
    w.set(2, 0, Cell::Stone);
    let mut s = state(0, 0, false);
    assert_eq!(
        w.step(&mut s, Move::Right, false, 100),
        StepOutcome::Continue
    );
    assert_eq!(w.get(1, 0), Cell::Stone);
    assert_eq!(
        w.step(&mut s, Move::Right, true, 100),
        StepOutcome::Continue
    );
    assert!(s.carrying);
    assert_eq!(w.step(&mut s, Move::Left, true, 100), StepOutcome::Continue);
    assert_eq!(
        w.get(1, 0),
        Cell::Stone,
        "a carrying agent cannot take a second stone"
    );
}

/// A planner that plays by breadth-first search: walk to the resource if a safe path
/// exists; otherwise fetch the nearest stone, then lay it in the easternmost reachable
/// water cell.
struct BridgeBuilder;

/// Breadth-first search over grass and stones from `from`; among the reachable cells
/// that satisfy `goal`, picks the one with the smallest `rank` (then the nearest) and
/// returns the first move towards it.
fn bfs(
    world: &World,
    from: (usize, usize),
    goal: impl Fn(usize, usize) -> bool,
    rank: impl Fn(usize, usize) -> i64,
) -> Option<Move> {
    let mut prev = [[None::<(usize, usize)>; SIZE]; SIZE];
    let mut seen = [[false; SIZE]; SIZE];
    let mut q = VecDeque::new();
    let mut best: Option<(i64, usize, (usize, usize))> = None;
    let mut dist = [[0usize; SIZE]; SIZE];
    seen[from.1][from.0] = true;
    q.push_back(from);
    while let Some((x, y)) = q.pop_front() {
        for m in Move::NEIGHBOURS {
            let (dx, dy) = m.delta();
            let (nx, ny) = (x as i32 + dx, y as i32 + dy);
            if !(0..SIZE as i32).contains(&nx) || !(0..SIZE as i32).contains(&ny) {
                continue;
            }
            let (nx, ny) = (nx as usize, ny as usize);
            if seen[ny][nx] {
                continue;
            }
            seen[ny][nx] = true;
            prev[ny][nx] = Some((x, y));
            dist[ny][nx] = dist[y][x] + 1;
            if goal(nx, ny) {
                let key = (rank(nx, ny), dist[ny][nx]);
                if best.is_none_or(|(r, d, _)| key < (r, d)) {
                    best = Some((key.0, key.1, (nx, ny)));
                }
            }
            if matches!(world.get(nx, ny), Cell::Grass | Cell::Stone) {
                q.push_back((nx, ny));
            }
        }
    }
    // Walk back from the chosen target to the first step.
    let (_, _, mut cur) = best?;
    while let Some(p) = prev[cur.1][cur.0] {
        if p == from {
            return Some(Move::towards(from.0, from.1, cur.0, cur.1));
        }
        cur = p;
    }
    None
}

impl RcAgent for BridgeBuilder {
    fn reset(&mut self) {}
    fn act(&mut self, world: &World, s: &AgentState) -> AgentAction {
        let here = (s.x, s.y);
        if let Some(m) = bfs(
            world,
            here,
            |x, y| world.get(x, y) == Cell::Resource,
            |_, _| 0,
        ) {
            return AgentAction::Step(m, false);
        }
        let target = if s.carrying { Cell::Water } else { Cell::Stone };
        // Lay stones as far east as possible (a bridge, not a wall along the bank),
        // nearest to the resource's row among those.
        let rank = |x: usize, y: usize| {
            if s.carrying {
                -(x as i64) * 100 + (y as i64 - 10).abs()
            } else {
                0
            }
        };
        match bfs(world, here, |x, y| world.get(x, y) == target, rank) {
            Some(m) => AgentAction::Step(m, true),
            None => AgentAction::Stuck,
        }
    }
}

#[test]
fn a_scripted_agent_builds_bridges_and_completes_all_four_worlds() {
    let mut full = 0;
    for run in 0..50u64 {
        let score = play_run(&mut BridgeBuilder, run, 100);
        if score == 4 {
            full += 1;
        }
    }
    // A world can be unsolvable only if traps wall in the start or the resource.
    assert!(full >= 48, "only {full} of 50 runs completed");
    // One run in detail: the width-3 world needs a three-stone bridge.
    let mut w = World::generate(world_seed(0, 3), 3).unwrap();
    let water_before = w.count(Cell::Water);
    let res = play_world(&mut BridgeBuilder, &mut w, 100, None);
    assert!(res.completed(), "{res:?}");
    assert!(
        water_before - w.count(Cell::Water) >= 3,
        "three stones laid"
    );
}

#[test]
fn the_bridge_builder_drowns_without_the_act_flag() {
    // Same plan, but the put-down is never requested: the agent walks into the river.
    struct NoAct(BridgeBuilder);
    impl RcAgent for NoAct {
        fn reset(&mut self) {}
        fn act(&mut self, world: &World, s: &AgentState) -> AgentAction {
            match self.0.act(world, s) {
                AgentAction::Step(m, _) if s.carrying => AgentAction::Step(m, false),
                a => a,
            }
        }
    }
    let mut w = World::generate(world_seed(0, 1), 1).unwrap();
    let res = play_world(&mut NoAct(BridgeBuilder), &mut w, 100, None);
    assert!(
        matches!(
            res,
            WorldResult::Failed {
                death: Death::Water,
                ..
            }
        ),
        "{res:?}"
    );
}

#[test]
fn small_worlds_follow_the_scaling_rules_for_every_size() {
    use deepga::rc::world::{ResourceRow, Shape};
    for n in 4..=20usize {
        for row in [ResourceRow::Half, ResourceRow::HalfMinusOne] {
            let shape = Shape::new(n, row).unwrap();
            let river = shape.river_x();
            for seed in 0..200u64 {
                for w in 0..=3u8 {
                    let world = World::generate_sized(seed, w, shape).unwrap();
                    let wu = w as usize;
                    let (rx, ry) = (shape.resource_x(w), shape.resource_y());
                    assert_eq!(world.resource(), Some((rx, ry)), "n {n} w {w}");
                    for y in 0..SIZE {
                        for x in 0..SIZE {
                            let c = world.get(x, y);
                            if x >= n || y >= n {
                                assert_eq!(c, Cell::Grass, "outside the {n} x {n} world");
                                continue;
                            }
                            let water = (river..river + wu).contains(&x) && (x, y) != (rx, ry);
                            assert_eq!(c == Cell::Water, water, "n {n} seed {seed} w {w}");
                            if c == Cell::Stone {
                                assert!(x <= river);
                            }
                        }
                    }
                    // All stones, unless column 0 was full and one of its cells was cleared.
                    let stones = world.count(Cell::Stone);
                    let want = n * n * 425 / 10_000 + wu;
                    assert!(
                        stones == want || stones + 1 == want,
                        "n {n} w {w}: {stones} stones"
                    );
                    let traps = world.count(Cell::Trap);
                    assert!(traps <= shape.trap_draws(w));
                    let (sx, sy) = world.start();
                    assert_eq!((sx, world.get(sx, sy)), (0, Cell::Grass));
                    assert!(sy < n);
                }
            }
        }
    }
    // Moves stop at the small world's edge.
    let shape = Shape::new(4, ResourceRow::Half).unwrap();
    let mut world = World::empty_sized(shape);
    let mut s = AgentState {
        x: 3,
        y: 3,
        carrying: false,
        age: 0,
    };
    world.step(&mut s, Move::DownRight, false, 100);
    assert_eq!((s.x, s.y), (3, 3));
    assert_eq!(world.render_text(None).lines().count(), 4);
}
