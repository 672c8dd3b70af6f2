//! The Robustness Test: fixed, machine-independent worlds and a deterministic report.

use deepga::rc::agents::{AgentAction, RcAgent};
use deepga::rc::robustness::{robustness_world, robustness_world_seed, run_robustness};
use deepga::rc::world::{AgentState, Move, World};

#[test]
fn robustness_seeds_and_worlds_are_pinned() {
    // If this fails the Robustness Test has changed: results are no longer comparable.
    assert_eq!(robustness_world_seed(0), PINNED_SEED_0);
    let mut h = 0u64;
    for i in 0..16 {
        let w = robustness_world(i);
        assert_eq!(w.width(), 3);
        h = h.rotate_left(7) ^ w.fingerprint();
    }
    assert_eq!(h, PINNED_HASH, "hash of the first 16 worlds");
}

const PINNED_SEED_0: u64 = 0xbf1d_d802_1441_59f3;
const PINNED_HASH: u64 = 0xe4fa_af0c_c3a5_6be5;

/// Walks right and never acts: dies in the river (or on a trap, or at the resource row).
struct Walker;
impl RcAgent for Walker {
    fn reset(&mut self) {}
    fn act(&mut self, _: &World, _: &AgentState) -> AgentAction {
        AgentAction::Step(Move::Right, false)
    }
}

#[test]
fn a_walker_never_completes_and_the_report_is_thread_count_independent() {
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let a = one.install(|| run_robustness(|| Walker, 1000, 100, |_| {}));
    let b = two.install(|| run_robustness(|| Walker, 1000, 100, |_| {}));
    assert_eq!(a, b);
    assert_eq!(a.completed, 0);
    assert_eq!(a.deaths.water + a.deaths.trap, 1000);
    // About a quarter of the rows hold a trap before the river.
    assert!(
        a.deaths.water > 600 && a.deaths.trap > 100,
        "{:?}",
        a.deaths
    );
}

/// Waits forever: every world ends by age.
struct Waiter;
impl RcAgent for Waiter {
    fn reset(&mut self) {}
    fn act(&mut self, _: &World, _: &AgentState) -> AgentAction {
        AgentAction::Step(Move::Stay, false)
    }
}

#[test]
fn a_waiter_dies_of_age_and_a_quitter_is_stuck() {
    let r = run_robustness(|| Waiter, 200, 100, |_| {});
    assert_eq!(r.deaths.age, 200);
    struct Quitter;
    impl RcAgent for Quitter {
        fn reset(&mut self) {}
        fn act(&mut self, _: &World, _: &AgentState) -> AgentAction {
            AgentAction::Stuck
        }
    }
    let r = run_robustness(|| Quitter, 150, 100, |_| {});
    assert_eq!(r.deaths.stuck, 150);
    assert_eq!(r.mean_age, 0.0);
}
