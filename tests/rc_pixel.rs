//! The pixel environment: colours, the carrying colour, the frame stack, rewards.

use deepga::environment::Environment;
use deepga::rc::pixel::{ColourMode, PixelEnvConfig, RcPixelEnv, FRAME_STACK};
use deepga::rc::world::{world_seed, Cell, World, AGENT_CARRYING_RGB, AGENT_RGB};

fn rgb_env() -> (RcPixelEnv, Vec<f32>) {
    let env = RcPixelEnv::new(PixelEnvConfig {
        colour: ColourMode::Rgb,
        ..PixelEnvConfig::default()
    })
    .unwrap();
    let obs = vec![0.0; env.obs_len()];
    (env, obs)
}

/// RGB (0..255) of the newest frame at cell (x, y), read at the cell's centre pixel.
fn cell_rgb(obs: &[f32], x: usize, y: usize) -> [u8; 3] {
    let plane = 84 * 84;
    let (px, py) = (2 + 4 * x + 1, 2 + 4 * y + 2);
    let newest = 3 * 3 * plane;
    [0, 1, 2].map(|c| (obs[newest + c * plane + py * 84 + px] * 255.0).round() as u8)
}

#[test]
fn rgb_frames_use_the_spec_colours_and_a_black_border() {
    let (mut env, mut obs) = rgb_env();
    env.reset(5, &mut obs).unwrap();
    let world = World::generate(world_seed(5, 0), 0).unwrap();
    assert_eq!(env.world(), &world);
    let (sx, sy) = world.start();
    for y in 0..20 {
        for x in 0..20 {
            let want = if (x, y) == (sx, sy) {
                AGENT_RGB
            } else {
                world.get(x, y).rgb()
            };
            assert_eq!(cell_rgb(&obs, x, y), want, "cell {x},{y}");
        }
    }
    // The 2-pixel border and the three older frames are black.
    let plane = 84 * 84;
    for c in 0..12 {
        for i in 0..84 {
            for b in [0, 1, 82, 83] {
                assert_eq!(obs[c * plane + b * 84 + i], 0.0);
                assert_eq!(obs[c * plane + i * 84 + b], 0.0);
            }
        }
    }
    assert!(
        obs[..9 * plane].iter().all(|&v| v == 0.0),
        "zero-filled stack"
    );
    assert!(obs.iter().all(|v| (0.0..=1.0).contains(v)));
}

#[test]
fn the_agent_changes_colour_while_carrying_and_frames_shift() {
    let (mut env, mut obs) = rgb_env();
    // Find a seed whose world 0 has a stone next to the start.
    let mut found = None;
    for seed in 0..500u64 {
        let w = World::generate(world_seed(seed, 0), 0).unwrap();
        let (sx, sy) = w.start();
        if w.get(sx + 1, sy) == Cell::Stone {
            found = Some(seed);
            break;
        }
    }
    let seed = found.expect("a world with a stone right of the start");
    env.reset(seed, &mut obs).unwrap();
    let before = obs.clone();
    // Action 9 + 5 = act + move right: pick the stone up.
    let step = env.step(14, &mut obs).unwrap();
    assert_eq!(step.reward, 0.0);
    assert!(!step.done);
    assert!(env.agent().carrying);
    let (x, y) = (env.agent().x, env.agent().y);
    assert_eq!(cell_rgb(&obs, x, y), AGENT_CARRYING_RGB);
    // The previous newest frame is now the third.
    let f = 3 * 84 * 84;
    assert_eq!(&obs[2 * f..3 * f], &before[3 * f..4 * f]);
    assert_eq!(env.frames(), 1);
}

#[test]
fn greyscale_uses_the_luma_weights_and_4_channels() {
    let mut env = RcPixelEnv::new(PixelEnvConfig::native()).unwrap();
    assert_eq!(env.obs_shape(), [FRAME_STACK, 20, 20]);
    let mut obs = vec![0.0; env.obs_len()];
    env.reset(1, &mut obs).unwrap();
    let w = env.world().clone();
    let r = w.resource().unwrap();
    let v = obs[3 * 400 + r.1 * 20 + r.0];
    let want = (0.2989 * 255.0 + 0.587 * 255.0) / 255.0;
    assert!((v - want).abs() < 1e-6, "{v} vs {want}");
    let (sx, sy) = w.start();
    let agent = obs[3 * 400 + sy * 20 + sx];
    let want = (0.2989 * 255.0 + 0.114 * 102.0) / 255.0;
    assert!((agent - want).abs() < 1e-6);
}

#[test]
fn episode_rewards_follow_worlds_and_the_frame_cap_ends_it() {
    let mut env = RcPixelEnv::new(PixelEnvConfig::native()).unwrap();
    let mut obs = vec![0.0; env.obs_len()];
    assert!(env.step(18, &mut obs).is_err(), "18 actions only");
    env.reset(2, &mut obs).unwrap();
    // Walk right along the start row in world 0 (no river) until something happens.
    let mut total = 0.0;
    let mut steps = 0;
    loop {
        let s = env.step(5, &mut obs).unwrap();
        total += s.reward;
        steps += 1;
        if s.done || env.world_index() > 0 {
            break;
        }
    }
    assert_eq!(env.frames(), steps);
    assert!(total == 0.0 || total == 1.0);
    // Age: waiting ends the episode after step_limit steps.
    env.reset(3, &mut obs).unwrap();
    let mut n = 0;
    loop {
        n += 1;
        if env.step(0, &mut obs).unwrap().done {
            break;
        }
    }
    assert_eq!(n, 100);
    // The frame cap.
    env.set_frame_cap(7);
    env.reset(3, &mut obs).unwrap();
    let mut n = 0;
    while !env.step(0, &mut obs).unwrap().done {
        n += 1;
    }
    assert_eq!(n + 1, 7);
    assert_eq!(env.frames(), 7);
    // After the end, steps are no-ops.
    let s = env.step(0, &mut obs).unwrap();
    assert!(s.done && s.reward == 0.0 && env.frames() == 7);
}

#[test]
fn completing_a_world_pays_one_and_starts_the_next() {
    let mut env = RcPixelEnv::new(PixelEnvConfig::native()).unwrap();
    let mut obs = vec![0.0; env.obs_len()];
    // Seek a seed whose world 0 resource is reachable by walking right then vertically.
    for seed in 0..200u64 {
        env.reset(seed, &mut obs).unwrap();
        let mut reward = 0.0;
        for _ in 0..60 {
            let s = env.agent();
            let (x, y) = (s.x, s.y);
            let a = if x < 17 {
                5
            } else if y < 10 {
                2
            } else {
                7
            };
            let st = env.step(a, &mut obs).unwrap();
            reward += st.reward;
            if st.done || reward > 0.0 {
                break;
            }
        }
        if reward == 1.0 {
            assert_eq!(env.world_index(), 1);
            assert_eq!(env.world().width(), 1);
            assert!(!env.is_done());
            return;
        }
    }
    panic!("no seed in 0..200 allowed the straight walk");
}
