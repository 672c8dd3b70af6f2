//! The Atari environment on real ROMs through the real ALE.
use deepga::atari::{AtariEnv, AtariSettings, Resizer, OBS_SIDE};
use deepga::environment::Environment;
use deepga::seed::mix64;

fn env(game: &str, settings: AtariSettings) -> AtariEnv {
    AtariEnv::new(game, settings).expect("ROMs are installed by scripts/setup.sh")
}

fn hash_obs(obs: &[f32]) -> u64 {
    obs.iter()
        .fold(0u64, |h, x| mix64(h ^ u64::from(x.to_bits())))
}

/// Plays `steps` steps of a fixed action pattern; returns (frame hashes, rewards).
fn trace(e: &mut AtariEnv, seed: u64, steps: usize) -> (Vec<u64>, Vec<f64>) {
    let mut obs = vec![0f32; e.obs_len()];
    e.reset(seed, &mut obs).unwrap();
    let mut hashes = vec![hash_obs(&obs)];
    let mut rewards = Vec::new();
    for t in 0..steps {
        let s = e.step((t * 7 + 3) % e.num_actions(), &mut obs).unwrap();
        hashes.push(hash_obs(&obs));
        rewards.push(s.reward);
        if s.done {
            break;
        }
    }
    (hashes, rewards)
}

#[test]
fn linked_ale_is_the_expected_version() {
    assert_eq!(
        deepga::atari::ale::linked_version(),
        deepga::atari::ale::EXPECTED_ALE_VERSION
    );
}

#[test]
fn same_seed_same_episode_whatever_was_played_before() {
    let mut e = env("frostbite", AtariSettings::default());
    let a = trace(&mut e, 11, 300);
    let _ = trace(&mut e, 12, 123);
    let b = trace(&mut e, 11, 300);
    assert_eq!(a, b);
    let mut fresh = env("frostbite", AtariSettings::default());
    assert_eq!(a, trace(&mut fresh, 11, 300));
    assert!(a.1.iter().sum::<f64>() > 0.0 || a.0.len() > 10);
}

#[test]
fn noop_counts_span_1_to_30_and_depend_on_the_seed() {
    let mut e = env("pong", AtariSettings::default());
    let mut obs = vec![0f32; e.obs_len()];
    let mut seen = [0u32; 31];
    for seed in 0..600 {
        e.reset(seed, &mut obs).unwrap();
        let n = e.last_noops() as usize;
        assert!((1..=30).contains(&n), "no-op count {n}");
        seen[n] += 1;
    }
    assert!(
        seen[1..].iter().all(|&c| c > 0),
        "every count in 1..=30 appears: {seen:?}"
    );
    // Roughly uniform: 600 / 30 = 20 expected per count.
    assert!(seen[1..].iter().all(|&c| c < 45), "{seen:?}");
}

#[test]
fn an_agent_step_is_four_frames_and_the_cap_ends_at_exactly_20000() {
    let mut e = env("montezuma_revenge", AtariSettings::default());
    let mut obs = vec![0f32; e.obs_len()];
    e.reset(5, &mut obs).unwrap();
    // The reset's frames are played but not counted (the budget counts agent steps).
    let reset_frames = e.emulator_frames();
    assert!(reset_frames >= 1);
    assert_eq!(e.frames(), 0);
    for _ in 0..10 {
        e.step(0, &mut obs).unwrap();
    }
    assert_eq!(e.emulator_frames() - reset_frames, 40);
    assert_eq!((e.step_frames(), e.frames()), (40, 40));
    // NOOP never dies in Montezuma's Revenge: the episode ends by the cap.
    let mut steps = 10;
    loop {
        steps += 1;
        if e.step(0, &mut obs).unwrap().done {
            break;
        }
    }
    assert_eq!(e.step_frames(), 20_000);
    assert_eq!(steps, 5_000);
    assert_eq!(e.frames(), 20_000);
    assert_eq!(e.emulator_frames(), reset_frames + 20_000);
}

/// Naive f64 reference: max-pool, bilinear with half-pixel centres, scale to 0..1.
fn reference(a: &[u8], b: &[u8], h: usize, w: usize) -> Vec<f64> {
    let pooled: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| f64::from(x.max(y)))
        .collect();
    let mut out = vec![0.0; OBS_SIDE * OBS_SIDE];
    for oy in 0..OBS_SIDE {
        for ox in 0..OBS_SIDE {
            let sy = ((oy as f64 + 0.5) * h as f64 / OBS_SIDE as f64 - 0.5).max(0.0);
            let sx = ((ox as f64 + 0.5) * w as f64 / OBS_SIDE as f64 - 0.5).max(0.0);
            let (y0, x0) = (sy.floor() as usize, sx.floor() as usize);
            let (y1, x1) = ((y0 + 1).min(h - 1), (x0 + 1).min(w - 1));
            let (fy, fx) = (sy - y0 as f64, sx - x0 as f64);
            let p = |y: usize, x: usize| pooled[y * w + x];
            let v = (1.0 - fy) * ((1.0 - fx) * p(y0, x0) + fx * p(y0, x1))
                + fy * ((1.0 - fx) * p(y1, x0) + fx * p(y1, x1));
            out[oy * OBS_SIDE + ox] = v / 255.0;
        }
    }
    out
}

#[test]
fn observation_is_max_pooled_resized_and_stacked() {
    let mut e = env("breakout", AtariSettings::default());
    let (h, w) = e.screen_dims();
    assert_eq!((h, w), (210, 160));
    let mut obs = vec![0f32; e.obs_len()];
    e.reset(3, &mut obs).unwrap();
    let plane = OBS_SIDE * OBS_SIDE;
    // At reset only the newest frame is filled; older ones are zero.
    assert!(obs[..3 * plane].iter().all(|&x| x == 0.0));
    let mut prev_newest = obs[3 * plane..].to_vec();
    for t in 0..40 {
        e.step(t % e.num_actions(), &mut obs).unwrap();
        let (a, b) = e.raw_screens();
        let want = reference(a, b, h, w);
        let newest = &obs[3 * plane..];
        let err = newest
            .iter()
            .zip(&want)
            .map(|(&x, &y)| (f64::from(x) - y).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-5, "step {t}: max error {err}");
        assert!(
            obs[2 * plane..3 * plane] == prev_newest[..],
            "the stack shifts by one frame"
        );
        prev_newest = newest.to_vec();
        assert!(newest.iter().all(|&x| (0.0..=1.0).contains(&x)));
    }
}

#[test]
fn resizer_maps_a_constant_image_to_the_same_constant() {
    let r = Resizer::new(210, 160, 84, 84);
    let src = vec![200u8; 210 * 160];
    let mut dst = vec![0f32; 84 * 84];
    r.apply(&src, &mut dst);
    assert!(dst.iter().all(|&x| (x - 200.0 / 255.0).abs() < 1e-6));
}

#[test]
fn sticky_actions_repeat_at_the_configured_rate() {
    for (p, lo, hi) in [(0.25, 0.235, 0.265), (0.0, 0.0, 0.0)] {
        let mut e = env(
            "breakout",
            AtariSettings {
                sticky: p,
                ..Default::default()
            },
        );
        let mut obs = vec![0f32; e.obs_len()];
        let mut acted = 0u64;
        for ep in 0..4 {
            e.reset(ep, &mut obs).unwrap();
            for t in 0..1500 {
                let before = e.frames();
                let s = e.step(t % e.num_actions(), &mut obs).unwrap();
                acted += e.frames() - before;
                if s.done {
                    break;
                }
            }
        }
        let rate = e.sticky_repeats() as f64 / acted as f64;
        assert!(
            rate >= lo && rate <= hi,
            "p = {p}: repeat rate {rate} over {acted} frames"
        );
    }
    // The v5 name implies p = 0.25; NoFrameskip-v4 implies 0.
    assert_eq!(
        env("ALE/Breakout-v5", AtariSettings::default())
            .settings()
            .sticky,
        0.25
    );
    assert_eq!(
        env(
            "BreakoutNoFrameskip-v4",
            AtariSettings {
                sticky: 0.25,
                ..Default::default()
            }
        )
        .settings()
        .sticky,
        0.0
    );
}

#[test]
fn fire_at_reset_only_where_the_game_needs_it() {
    // Breakout's second minimal action is FIRE; Skiing's minimal set has no FIRE.
    let mut breakout = env("breakout", AtariSettings::default());
    let mut skiing = env("skiing", AtariSettings::default());
    assert!(breakout.fires_at_reset());
    assert!(!skiing.fires_at_reset());
    // The FIRE steps show in the reset's emulator frames: no-ops plus two 4-frame
    // steps (action indices 1 and 2, as Uber's reset); none counts as an agent frame.
    for e in [&mut breakout, &mut skiing] {
        for seed in [17, 18, 19] {
            let mut obs = vec![0f32; e.obs_len()];
            e.reset(seed, &mut obs).unwrap();
            let fire = if e.fires_at_reset() { 8 } else { 0 };
            assert_eq!(
                e.emulator_frames(),
                u64::from(e.last_noops()) + fire,
                "{}",
                e.game()
            );
            assert_eq!(e.frames(), 0);
        }
    }
}

#[test]
fn invalid_action_is_an_error() {
    let mut e = env("pong", AtariSettings::default());
    let mut obs = vec![0f32; e.obs_len()];
    e.reset(0, &mut obs).unwrap();
    let n = e.num_actions();
    assert!(e.step(n, &mut obs).is_err());
}

#[test]
fn the_shims_greyscale_is_ales_own() {
    use deepga::atari::ale::AleBuilder;
    use deepga::atari::games::{find_rom, rom_dir};
    for game in [
        "frostbite",
        "pong",
        "ms_pacman",
        "seaquest",
        "venture",
        "zaxxon",
    ] {
        let rom = find_rom(&rom_dir(), game).unwrap();
        let mut ale = AleBuilder::new(rom).random_seed(3).build().unwrap();
        let (mut ours, mut theirs) = (vec![0u8; 210 * 160], vec![0u8; 210 * 160]);
        let mut shades = std::collections::BTreeSet::new();
        for t in 0..600usize {
            ale.act([0, 1, 3, 4, 11][t % 5]).unwrap();
            if t % 20 == 0 {
                ale.screen_grayscale(&mut ours).unwrap();
                ale.screen_grayscale_by_ale(&mut theirs).unwrap();
                assert!(ours == theirs, "{game}, frame {t}");
                shades.extend(ours.iter().copied());
            }
        }
        assert!(shades.len() > 3, "{game}: {shades:?}");
    }
}
