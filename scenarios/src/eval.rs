//! Evaluation over suites: episodes per split, success rates with 95 % confidence intervals.
//!
//! Episode `i` of a split runs the split's task `i mod (number of tasks)` (so every task is
//! covered evenly) with the seed [`episode_seed`]`(seed, split, i)`; episodes run in
//! parallel (rayon) and the results come back in episode order, so the same seed gives the
//! same numbers on any number of threads. Confidence intervals are Wilson score intervals.

use rayon::prelude::*;

use crate::episode::{EpisodeError, EpisodeRecord, Policy, run_episode};
use crate::sample::{Placement, SampleError, draw};
use crate::suite::{Split, Suite};

/// An evaluation failure.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The split is not in the suite.
    #[error("the suite has no split \"{0}\"")]
    UnknownSplit(String),
    /// An episode could not be drawn.
    #[error(transparent)]
    Sample(#[from] SampleError),
    /// An episode could not run.
    #[error("{task} (seed {seed}): {source}")]
    Episode {
        /// The task.
        task: String,
        /// Its seed.
        seed: u64,
        /// What failed.
        source: EpisodeError,
    },
}

/// The seed of episode `index` of `split` under the evaluation seed `seed` (SplitMix64 of
/// their combination: well spread, stable across versions).
pub fn episode_seed(seed: u64, split: &str, index: usize) -> u64 {
    let mut h = seed ^ 0x9E37_79B9_7F4A_7C15;
    for b in split.bytes() {
        h = splitmix(h ^ b as u64);
    }
    splitmix(h ^ index as u64)
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The Wilson score interval (95 %) of `k` successes in `n` trials.
///
/// ```
/// let (lo, hi) = astra_scenarios::eval::wilson(97, 100);
/// assert!((lo - 0.9155).abs() < 1e-3 && (hi - 0.9897).abs() < 1e-3);
/// assert_eq!(astra_scenarios::eval::wilson(0, 0), (0.0, 1.0));
/// ```
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    ((c - h).max(0.0), (c + h).min(1.0))
}

/// Draws the episode of `task` in `split` from `seed` and runs it with `policy` under the
/// suite's limits: what `astra run`, `astra eval` and `astra generate` each do per episode.
pub fn run_task(
    model: &astra_robots::RobotModel,
    suite: &Suite,
    split: &Split,
    task: &crate::suite::Task,
    seed: u64,
    policy: &mut dyn Policy,
    on_step: &mut dyn FnMut(&mut astra_physics::Sim),
) -> Result<EpisodeRecord, EvalError> {
    let setup = draw(suite, split, task, seed, &Placement::default())?;
    let interior = suite
        .catalogue
        .container(&task.container.object)
        .map(|c| c.interior())
        .ok_or_else(|| SampleError::Build {
            task: task.name.clone(),
            message: "unknown container".into(),
        })?;
    run_episode(
        model,
        &setup,
        interior,
        policy,
        suite.max_decision_steps,
        suite.time_limit_s,
        on_step,
    )
    .map_err(|source| EvalError::Episode {
        task: task.name.clone(),
        seed,
        source,
    })
}

/// Runs the episodes `indices` of `split` (`0..n` for all of n; a shard `I/N` takes the
/// indices `≡ I mod N`) with policies from `make_policy` (one per episode, given the episode's
/// seed), calling `progress` after each. Records come back in the order of `indices`.
pub fn evaluate_split(
    suite: &Suite,
    split: &str,
    indices: &[usize],
    seed: u64,
    make_policy: &(dyn Fn(u64) -> Box<dyn Policy> + Sync),
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeRecord>, EvalError> {
    let split: &Split = suite
        .split(split)
        .ok_or_else(|| EvalError::UnknownSplit(split.to_string()))?;
    let tasks: Vec<_> = suite.split_tasks(split).collect();
    let model = astra_robots::panda();
    indices
        .par_iter()
        .map(|&i| {
            let task = tasks[i % tasks.len()];
            let s = episode_seed(seed, &split.name, i);
            let mut policy = make_policy(s);
            let record = run_task(&model, suite, split, task, s, policy.as_mut(), &mut |_| {})?;
            progress();
            Ok(record)
        })
        .collect()
}

/// Episode counts of a split or overall.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Tally {
    /// Episodes run.
    pub episodes: usize,
    /// Successful ones.
    pub successes: usize,
    /// Grasp attempts, summed.
    pub grasp_attempts: usize,
    /// Regrasps, summed.
    pub regrasps: usize,
    /// Decisions, summed.
    pub decision_steps: usize,
    /// Simulated seconds, summed.
    pub sim_time_s: f64,
    /// Wall seconds, summed over episodes (not elapsed time: episodes run in parallel).
    pub wall_time_s: f64,
}

impl Tally {
    /// Adds an episode.
    pub fn add(&mut self, r: &EpisodeRecord) {
        self.episodes += 1;
        self.successes += usize::from(r.success);
        self.grasp_attempts += r.grasp_attempts;
        self.regrasps += r.regrasps;
        self.decision_steps += r.decision_steps;
        self.sim_time_s += r.sim_time_s;
        self.wall_time_s += r.wall_time_s;
    }

    /// Adds another tally (merging shards).
    pub fn merge(&mut self, o: &Tally) {
        self.episodes += o.episodes;
        self.successes += o.successes;
        self.grasp_attempts += o.grasp_attempts;
        self.regrasps += o.regrasps;
        self.decision_steps += o.decision_steps;
        self.sim_time_s += o.sim_time_s;
        self.wall_time_s += o.wall_time_s;
    }

    /// Success rate (0 for no episodes).
    pub fn rate(&self) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            self.successes as f64 / self.episodes as f64
        }
    }

    /// Wilson 95 % interval of the success rate.
    pub fn ci95(&self) -> (f64, f64) {
        wilson(self.successes, self.episodes)
    }
}
