//! The physical lower bound of an agent step: the emulator's 4 raw frames, plus reading
//! the fully connected weights once at this core's measured bandwidth for a buffer that
//! size, plus the convolutions' multiply-adds at the measured peak FMA rate. The bench
//! reports each network's measured step (agent step + batch-1 forward) against it. A
//! batch-1 pass reads only the fc weights of the non-zero features
//! (`Dense::apply_sparse`), so a measured step can beat this bound.
use super::{time, Row};
use anyhow::Result;
use deepga::atari::ale::AleBuilder;
use deepga::atari::{AtariEnv, AtariSettings};
use deepga::environment::Environment;
use deepga::nn::{layout, IoShape, NetConfig};

/// Multiply-adds of a network's convolutions (conv1, [recurrent], conv2, ...).
fn conv_macs(cfg: &NetConfig, io: IoShape) -> f64 {
    let (geoms, _) = deepga::nn::layout::geometry(cfg, io);
    let convs: f64 = geoms
        .iter()
        .map(|g| (g.out_h * g.out_w * g.spec.out * g.in_c * g.spec.k * g.spec.k) as f64)
        .sum();
    // The recurrent layer: the weight tensor's size times its iterations, per map cell.
    let (c, h, w) = deepga::nn::conv1_shape(cfg, io);
    let rec: f64 = layout(cfg, io)
        .entries()
        .iter()
        .filter(|e| e.name.starts_with("recurrent.weight"))
        .map(|e| {
            let per_cell = e.len as f64 / c as f64;
            per_cell * (c * h * w) as f64 * deepga::nn::recurrent_iters(cfg, io) as f64
        })
        .sum();
    convs + rec
}

/// Microseconds of the emulator's 4 raw frames (no preprocessing).
fn raw_frames_us(game: &str, steps: usize) -> Result<f64> {
    let env = AtariEnv::new(game, AtariSettings::default())?;
    let mut ale = AleBuilder::new(env.rom_path()).build()?;
    let actions: Vec<i32> = ale.minimal_actions().to_vec();
    let mut t = 0usize;
    time(steps, || {
        for _ in 0..4 {
            t += 1;
            ale.act(actions[t % actions.len()])?;
            if ale.game_over()? {
                ale.reset_game()?;
            }
        }
        Ok(())
    })
}

/// Seconds to read `bytes` of f32 weights once, warm (the measured read bandwidth of a
/// buffer that size: the Large net's 16.2 MB fit in L3). The buffer is read as 8
/// interleaved streams, as the fully connected kernel reads 8 weight rows at a time
/// (more streams keep more reads in flight than one).
fn stream_secs(bytes: usize) -> Result<f64> {
    const STREAMS: usize = 8;
    let v: Vec<f32> = (0..bytes / 4).map(|i| (i % 7) as f32).collect();
    let part = v.len() / STREAMS / 16 * 16;
    let us = time(70, || {
        let mut acc = [[0f32; 16]; STREAMS];
        for off in (0..part).step_by(16) {
            for (s, a) in acc.iter_mut().enumerate() {
                let c = &v[s * part + off..s * part + off + 16];
                for (x, y) in a.iter_mut().zip(c) {
                    *x += y;
                }
            }
        }
        std::hint::black_box(acc);
        Ok(())
    })?;
    Ok(us * 1e-6)
}

/// One network's bound per agent step, in microseconds, by part.
#[derive(Debug, Clone)]
pub struct Bound {
    pub cfg: NetConfig,
    /// The emulator's 4 raw frames.
    pub raw: f64,
    /// Reading the fully connected weights once.
    pub stream: f64,
    /// The convolutions at the peak FMA rate.
    pub conv: f64,
    /// The fully connected layers' multiply-adds for one input at the peak FMA rate.
    pub fc_compute: f64,
}

impl Bound {
    /// The bound of one step of each of `lanes` episodes played in lockstep, per
    /// episode: the weights are read once for the whole batch, and each lane still does
    /// its own multiply-adds, so the fc part is the larger of the two.
    pub fn per_lane(&self, lanes: usize) -> f64 {
        self.raw + self.fc_lane(lanes) + self.conv
    }

    /// The fc part of [`Bound::per_lane`].
    pub fn fc_lane(&self, lanes: usize) -> f64 {
        (self.stream / lanes as f64).max(self.fc_compute)
    }
}

/// Rows and lines for the bound of each network; `measured` are (net, step + forward us).
pub fn section(
    game: &str,
    steps: usize,
    measured: &[(NetConfig, f64)],
    rows: &mut Vec<Row>,
) -> Result<Vec<Bound>> {
    let probe = AtariEnv::new(game, AtariSettings::default())?;
    let [c, h, w] = probe.obs_shape();
    let io = IoShape {
        channels: c,
        height: h,
        width: w,
        actions: probe.num_actions(),
    };
    drop(probe);
    let raw = raw_frames_us(game, steps)?;
    let peak = (0..5)
        .filter_map(|_| deepga::nn::peak_fma_rate(20_000_000))
        .fold(0f64, f64::max);
    println!();
    println!(
        "physical bound per step: raw emulator (4 frames) {raw:.0} us; peak FMA rate {:.1} G multiply-adds/s per core",
        peak * 1e-9
    );
    println!(
        "  (the bound reads all fc weights; a batch-1 pass reads only those of the non-zero features, about half, so a step can pass it)"
    );
    let mut bounds = Vec::new();
    for (cfg, step_us) in measured {
        let l = layout(cfg, io);
        let fc_bytes: usize = l
            .entries()
            .iter()
            .filter(|e| e.name.starts_with("fc.") || e.name.starts_with("out."))
            .map(|e| e.len * 4)
            .sum();
        let stream_us = stream_secs(fc_bytes)? * 1e6;
        let fc_compute = if peak > 0.0 {
            (fc_bytes / 4) as f64 / peak * 1e6
        } else {
            0.0
        };
        let macs = conv_macs(cfg, io);
        let conv_us = if peak > 0.0 { macs / peak * 1e6 } else { 0.0 };
        let bound = raw + stream_us + conv_us;
        println!(
            "  {:<22} measured {:>7.0} us, bound {:>6.0} us (raw {raw:.0} + fc {:.1} MB read {stream_us:.0} + {:.1} M conv MACs {conv_us:.0}): {:.0} % of the bound reached",
            super::name(cfg),
            step_us,
            bound,
            fc_bytes as f64 / 1e6,
            macs / 1e6,
            100.0 * bound / step_us
        );
        rows.push(Row {
            component: format!("{} step vs physical bound", super::name(cfg)),
            micros: *step_us,
            note: format!("bound {bound:.0} us ({:.0} %)", 100.0 * bound / step_us),
        });
        bounds.push(Bound {
            cfg: cfg.clone(),
            raw,
            stream: stream_us,
            conv: conv_us,
            fc_compute,
        });
    }
    Ok(bounds)
}
