//! `RcPixelEnv::step` allocates nothing (its own test binary: the counting allocator is
//! global, so no other test may run beside it).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use deepga::environment::Environment;
use deepga::rc::pixel::{ColourMode, PixelEnvConfig, RcPixelEnv};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: forwards the caller's layout to the system allocator unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steps_and_resets_do_not_allocate() {
    let mut env = RcPixelEnv::new(PixelEnvConfig {
        colour: ColourMode::Rgb,
        ..PixelEnvConfig::default()
    })
    .unwrap();
    let mut obs = vec![0.0f32; env.obs_len()];
    let before = ALLOCS.load(Ordering::SeqCst);
    let mut steps = 0u32;
    for seed in 0..20u64 {
        env.reset(seed, &mut obs).unwrap();
        for t in 0..300usize {
            // A fixed action pattern that moves, acts and sometimes completes worlds.
            let a = [5, 14, 5, 8, 2, 17, 5, 11][t % 8];
            steps += 1;
            if env.step(a, &mut obs).unwrap().done {
                break;
            }
        }
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert!(steps > 100);
    assert_eq!(
        after - before,
        0,
        "{} allocations in {steps} steps",
        after - before
    );
}
