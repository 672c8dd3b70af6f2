//! The River Crossing (RC) Task of the thesis' chapters 3 to 6 (`docs/rc-task.md`).
//!
//! How the parts fit together:
//! - [`world`]: the 20 x 20 world, its seeded generation, the step rules, text output.
//! - [`agents`]: the [`agents::RcAgent`] trait every player implements, the functions that
//!   play a world / a run / a fitness evaluation, and the modular agent of chapters 3, 5
//!   and 6 built from [`dn`] (Object or Pixel DN), [`shunting`] (Static SM or ConvNet-SM)
//!   and [`movement`] (static gradient ascent or the Mov network).
//! - [`pixel`]: the pixel task for the deep GA, [`pixel::RcPixelEnv`] implementing
//!   [`crate::environment::Environment`], and [`pixel::PixelPolicyAgent`], which lets any pixel
//!   policy (a deep-GA elite) play as an `RcAgent`.
//! - [`ga`]: the small seeded GA for the modular agents' weights.
//! - [`robustness`]: the Robustness Test (10,000 fixed worlds at river width 3).
//! - [`config`]: typed experiment configs (`configs/rc_task/*.toml`) and genome files.
//! - [`experiment`]: evolve once, or repeat over seeds and tabulate (thesis Table 5.1).
//! - [`render`]: PNG pictures (world + path, activity heatmaps, their growth).

pub mod agents;
pub mod config;
pub mod dn;
pub mod experiment;
pub mod ga;
pub mod movement;
pub mod neat;
pub mod pixel;
pub mod render;
pub mod robustness;
pub mod shunting;
pub mod world;

pub use agents::{AgentAction, AgentParams, ModularAgent, RcAgent};
pub use pixel::{PixelEnvConfig, RcPixelEnv};
pub use world::{AgentState, Cell, Move, World};
