//! Experiments: evolve an agent once, or repeat over seeds and tabulate.
//!
//! [`evolve_agent`] runs the GA of a config with one seed and then the Robustness Test on
//! the best genome. [`run_experiment`] does that for the seeds `seed, seed + 1, ...,
//! seed + R - 1` (so any one run can be repeated with `evolve --seed`), and
//! [`Table51`] summarises the generations to solve as in thesis Table 5.1: best, worst,
//! mean and sample standard deviation over the runs that solved, and the success rate.
//! A generation count is 1-based: 1 means the random initial population already solved.

use serde::{Deserialize, Serialize};

use crate::rc::agents::{
    fitness, AgentParams, AgentTemplate, ModularAgent, TemplateError, WorldResult,
};
use crate::rc::config::ExperimentConfig;
use crate::rc::ga::{evolve, GaOutcome, GenerationStats};
use crate::rc::robustness::{play_robustness_worlds, RobustnessReport};

/// Errors of an experiment.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error(transparent)]
    Template(#[from] TemplateError),
    #[error(transparent)]
    Agent(#[from] crate::rc::agents::AgentError),
}

/// The fitness of `genome` under `template` (0 for a genome that cannot be built).
pub fn genome_fitness(
    template: &AgentTemplate,
    genome: &[f32],
    eval_seed: u64,
    runs: usize,
    step_limit: u32,
) -> f64 {
    let agent = template
        .params(genome)
        .ok()
        .and_then(|p| ModularAgent::new(&p).ok());
    match agent {
        Some(mut a) => fitness(&mut a, eval_seed, runs, step_limit),
        None => f64::NAN,
    }
}

/// One evolved agent and its Robustness Test.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvolveResult {
    pub seed: u64,
    pub ga: GaOutcome,
    pub agent: AgentParams,
    pub robustness: RobustnessReport,
    pub ga_seconds: f64,
    pub robustness_seconds: f64,
}

/// Robustness Test of a modular agent.
pub fn robustness_of(
    params: &AgentParams,
    worlds: usize,
    step_limit: u32,
    progress: impl Fn(u64) + Sync,
) -> Result<RobustnessReport, ExperimentError> {
    let results = robustness_worlds_of(params, worlds, step_limit, progress)?;
    Ok(RobustnessReport::from_results(&results, step_limit))
}

/// The per-world results of [`robustness_of`], by world index.
pub fn robustness_worlds_of(
    params: &AgentParams,
    worlds: usize,
    step_limit: u32,
    progress: impl Fn(u64) + Sync,
) -> Result<Vec<WorldResult>, ExperimentError> {
    let proto = ModularAgent::new(params)?;
    Ok(play_robustness_worlds(
        || proto.clone(),
        worlds,
        step_limit,
        progress,
    ))
}

/// Evolves with `seed`, then runs the Robustness Test on the best genome.
pub fn evolve_agent(
    cfg: &ExperimentConfig,
    template: &AgentTemplate,
    seed: u64,
    on_generation: impl FnMut(&GenerationStats),
    robustness_progress: impl Fn(u64) + Sync,
) -> Result<EvolveResult, ExperimentError> {
    template.check()?;
    let t0 = std::time::Instant::now();
    let limit = cfg.world.step_limit;
    let ga = evolve(
        &cfg.ga,
        template.genome_len(),
        seed,
        |g, s, runs| genome_fitness(template, g, s, runs, limit),
        on_generation,
    );
    let ga_seconds = t0.elapsed().as_secs_f64();
    let agent = template.params(&ga.best_genome)?;
    let t1 = std::time::Instant::now();
    let robustness = robustness_of(&agent, cfg.robustness.worlds, limit, robustness_progress)?;
    Ok(EvolveResult {
        seed,
        ga,
        agent,
        robustness,
        ga_seconds,
        robustness_seconds: t1.elapsed().as_secs_f64(),
    })
}

/// Thesis Table 5.1 over a set of runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table51 {
    pub runs: usize,
    pub solved: usize,
    pub success_rate: f64,
    /// Over solved runs; `None` if none solved.
    pub best: Option<u32>,
    pub worst: Option<u32>,
    pub mean: Option<f64>,
    pub stdev: Option<f64>,
    pub generation_cap: u32,
}

impl Table51 {
    /// From `(solved, generations)` per run.
    pub fn from_runs(runs: &[(bool, u32)], generation_cap: u32) -> Table51 {
        let g: Vec<u32> = runs.iter().filter(|r| r.0).map(|r| r.1).collect();
        let n = g.len();
        let mean = (n > 0).then(|| g.iter().map(|&v| v as f64).sum::<f64>() / n as f64);
        let stdev = mean.map(|m| {
            if n < 2 {
                0.0
            } else {
                (g.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
            }
        });
        Table51 {
            runs: runs.len(),
            solved: n,
            success_rate: if runs.is_empty() {
                0.0
            } else {
                n as f64 / runs.len() as f64
            },
            best: g.iter().copied().min(),
            worst: g.iter().copied().max(),
            mean,
            stdev,
            generation_cap,
        }
    }

    fn cells(&self) -> [String; 6] {
        let o = |v: Option<u32>| v.map_or("-".into(), |v| v.to_string());
        let f = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
        [
            o(self.best),
            o(self.worst),
            f(self.mean),
            f(self.stdev),
            format!("{:.1}", self.success_rate * 100.0),
            format!("{}/{}", self.solved, self.runs),
        ]
    }

    /// CSV with a header line.
    pub fn to_csv(&self, experiment: &str) -> String {
        let c = self.cells();
        format!(
            "experiment,best,worst,mean,stdev,success_rate_percent,solved,generation_cap\n{experiment},{},{},{},{},{},{},{}\n",
            c[0], c[1], c[2], c[3], c[4], c[5].replace('/', " of "), self.generation_cap
        )
    }

    /// A Markdown table.
    pub fn to_markdown(&self, experiment: &str) -> String {
        let c = self.cells();
        format!(
            "| experiment | best | worst | mean | stdev | success rate (%) | solved |\n|---|---|---|---|---|---|---|\n| {experiment} | {} | {} | {} | {} | {} | {} |\n\nGenerations to solve (1 = the initial population), over solved runs; generation cap {}.\n",
            c[0], c[1], c[2], c[3], c[4], c[5], self.generation_cap
        )
    }
}

/// Summary statistics of a list of values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub n: usize,
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    pub stdev: f64,
}

impl Summary {
    pub fn of(v: &[f64]) -> Summary {
        let n = v.len();
        if n == 0 {
            return Summary {
                n,
                mean: 0.0,
                min: 0.0,
                max: 0.0,
                stdev: 0.0,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = if n > 1 {
            v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64
        } else {
            0.0
        };
        Summary {
            n,
            mean,
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            stdev: var.sqrt(),
        }
    }
}

/// The robustness distribution over an experiment's runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustnessDistribution {
    pub completion: Summary,
    /// Over runs, of each run's mean age over completed worlds.
    pub mean_age: Summary,
    pub per_run: Vec<(u64, RobustnessReport)>,
}

impl RobustnessDistribution {
    pub fn from_results(results: &[EvolveResult]) -> RobustnessDistribution {
        let c: Vec<f64> = results.iter().map(|r| r.robustness.completion).collect();
        let a: Vec<f64> = results.iter().map(|r| r.robustness.mean_age).collect();
        RobustnessDistribution {
            completion: Summary::of(&c),
            mean_age: Summary::of(&a),
            per_run: results
                .iter()
                .map(|r| (r.seed, r.robustness.clone()))
                .collect(),
        }
    }
}

/// Per-run CSV (one line per seed).
pub fn runs_csv(results: &[EvolveResult]) -> String {
    let mut s = String::from(
        "seed,solved,generations,best_fitness,confirm_fitness,ga_seconds,robustness_completion,robustness_mean_age,deaths_trap,deaths_water,deaths_age,deaths_stuck\n",
    );
    for r in results {
        let d = r.robustness.deaths;
        s.push_str(&format!(
            "{},{},{},{},{},{:.2},{:.6},{:.3},{},{},{},{}\n",
            r.seed,
            r.ga.solved,
            r.ga.generations,
            r.ga.best_fitness,
            r.ga.confirm_fitness
                .map_or(String::new(), |c| c.to_string()),
            r.ga_seconds,
            r.robustness.completion,
            r.robustness.mean_age,
            d.trap,
            d.water,
            d.age,
            d.stuck
        ));
    }
    s
}

/// A GA history as CSV.
pub fn history_csv(history: &[GenerationStats]) -> String {
    let mut s = String::from("generation,best,mean,best_index,confirmed,confirm_best\n");
    for h in history {
        s.push_str(&format!(
            "{},{},{:.4},{},{},{}\n",
            h.generation,
            h.best,
            h.mean,
            h.best_index,
            h.confirmed,
            h.confirm_best.map_or(String::new(), |c| c.to_string())
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_statistics() {
        let t = Table51::from_runs(&[(true, 1), (true, 3), (false, 100), (true, 5)], 100);
        assert_eq!(t.best, Some(1));
        assert_eq!(t.worst, Some(5));
        assert_eq!(t.mean, Some(3.0));
        assert_eq!(t.stdev, Some(2.0));
        assert_eq!(t.solved, 3);
        assert_eq!(t.success_rate, 0.75);
        assert!(t
            .to_markdown("x")
            .contains("| x | 1 | 5 | 3.00 | 2.00 | 75.0 | 3/4 |"));
        let none = Table51::from_runs(&[(false, 9)], 9);
        assert_eq!(none.best, None);
        assert!(none.to_csv("y").contains("y,-,-,-,-,0.0,0 of 1,9"));
    }
}
