//! Training data: the `astra-demos-v1`/`-v2` datasets `astra generate` writes (the format:
//! [`astra_dataset`]), and a synthetic generator for tests and smoke runs.
//!
//! The loader reads `dataset.json` (checks the format, the feature counts and the action
//! bins against the model), then every `episodes/*.json` in name order. Each episode becomes
//! a [`Trajectory`]; its object tokens are put in a seeded random order that is the same at
//! every step of the episode (the generator writes the target first, and a policy must find
//! it from the prompt, not from its slot).

use std::path::Path;

use astra_dataset::{Episode, Header};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::PolicyError;
use crate::batch::{Step, Trajectory};
use crate::config::ModelConfig;
use crate::vocab::Vocabulary;

/// The dataset formats the loader reads: `astra-demos-v2` is v1 plus an optional `label`
/// (the expert's bins for the state, when another actor acted) and `actor` per step.
pub const FORMATS: [&str; 2] = astra_dataset::FORMATS;

/// A loaded dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// The trajectories, in file order.
    pub trajectories: Vec<Trajectory>,
    /// Whether each episode succeeded.
    pub success: Vec<bool>,
    /// Each episode's task name.
    pub tasks: Vec<String>,
    /// Whether each episode's steps carry expert labels (DART or DAgger data: every step is a
    /// lesson, successful episode or not).
    pub labelled: Vec<bool>,
    /// The dataset's `vocab.txt` (a dataset without one is an error).
    pub vocab: Vocabulary,
}

fn ds_err(path: &Path, what: impl std::fmt::Display) -> PolicyError {
    PolicyError::Dataset(format!("{}: {what}", path.display()))
}

fn format_err(e: astra_dataset::DatasetError) -> PolicyError {
    PolicyError::Dataset(e.to_string())
}

impl Dataset {
    /// Reads the dataset in `dir` for a model of `config`; `seed` orders object tokens.
    pub fn load(dir: &Path, config: &ModelConfig, seed: u64) -> Result<Self, PolicyError> {
        let meta_path = dir.join(astra_dataset::HEADER_FILE);
        let meta = Header::read(dir).map_err(format_err)?;
        if meta.object_features.len() != config.object_features {
            return Err(ds_err(
                &meta_path,
                format!(
                    "{} object features, the model takes {}",
                    meta.object_features.len(),
                    config.object_features
                ),
            ));
        }
        if meta.proprio_features.len() != config.proprio_features {
            return Err(ds_err(
                &meta_path,
                format!(
                    "{} proprio features, the model takes {}",
                    meta.proprio_features.len(),
                    config.proprio_features
                ),
            ));
        }
        if meta.action_space.bins != config.action_bins {
            return Err(ds_err(
                &meta_path,
                format!(
                    "action bins {:?}, the model has {:?}",
                    meta.action_space.bins, config.action_bins
                ),
            ));
        }
        let vocab_path = dir.join(crate::vocab::FILE);
        let vocab_text = astra_fs::read_text(&vocab_path).map_err(|e| ds_err(&vocab_path, e))?;
        let vocab = Vocabulary::from_text(&vocab_text, &vocab_path.display().to_string())?;
        if vocab.len() > config.vocab_size {
            return Err(ds_err(
                &vocab_path,
                format!(
                    "{} words, the model's vocab_size is {}",
                    vocab.len(),
                    config.vocab_size
                ),
            ));
        }
        let files = astra_dataset::episode_files(dir).map_err(format_err)?;
        let mut out = Self {
            trajectories: Vec::with_capacity(files.len()),
            success: Vec::with_capacity(files.len()),
            tasks: Vec::with_capacity(files.len()),
            labelled: Vec::with_capacity(files.len()),
            vocab,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for f in &files {
            let e = Episode::read(f).map_err(format_err)?;
            let t = trajectory(&e, &mut rng)
                .map_err(|b| ds_err(f, format!("bin {b} is beyond any action dimension's bins")))?;
            t.validate(config).map_err(|e| ds_err(f, e))?;
            out.labelled.push(t.steps.iter().any(|s| s.label.is_some()));
            out.trajectories.push(t);
            out.success.push(e.success);
            out.tasks.push(e.task);
        }
        Ok(out)
    }
}

/// The trajectory of an episode: its object tokens in an order drawn from `rng` (the same at
/// every step), the steps without an action (or with an empty label: a keypose outside the
/// action space) left out. A bin too large for a `u32` is an error (the bin).
fn trajectory(e: &Episode, rng: &mut ChaCha8Rng) -> Result<Trajectory, usize> {
    let mut steps = Vec::with_capacity(e.steps.len());
    let mut order: Option<Vec<usize>> = None;
    let bins = |b: &[usize]| {
        b.iter()
            .map(|&x| u32::try_from(x).map_err(|_| x))
            .collect::<Result<Vec<u32>, usize>>()
    };
    for s in &e.steps {
        let mut objects: Vec<Vec<f32>> = s
            .objects
            .iter()
            .map(|o| o.iter().map(|&x| x as f32).collect())
            .collect();
        let ord = order.get_or_insert_with(|| {
            let mut o: Vec<usize> = (0..objects.len()).collect();
            o.shuffle(rng);
            o
        });
        if ord.len() == objects.len() {
            objects = ord.iter().map(|&k| objects[k].clone()).collect();
        }
        let label = s.label.as_deref().map(bins).transpose()?;
        if s.action.is_empty() || label.as_ref().is_some_and(Vec::is_empty) {
            // The generator writes an empty action for a keypose outside the action space.
            continue;
        }
        steps.push(Step {
            objects,
            proprio: s.proprio.iter().map(|&x| x as f32).collect(),
            action: bins(&s.action)?,
            label,
        });
    }
    Ok(Trajectory {
        prompt: e.prompt_tokens.clone(),
        steps,
    })
}

/// Synthetic trajectories with the layout of `config`, for tests and smoke runs.
///
/// Each prompt is `[1, colour]` plus filler words; each state holds 2..=`max_objects` objects
/// with random colours (one of them the prompt's colour), positions in the unit square and
/// yaw; the action at step `t` is the prompt-coloured object's position, quantised over the
/// first two dimensions' bins, `t` modulo the third dimension's bins, the object's yaw in the
/// rotation dimensions, and `t ≥ T/2` as the gripper. A policy must read the prompt and find
/// the object among the tokens to act right. Ids: word 1 is "pick", colours are 2..10.
pub fn synthetic(
    config: &ModelConfig,
    trajectories: usize,
    steps: usize,
    seed: u64,
) -> Vec<Trajectory> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let c = config;
    let colours = 2..(10.min(c.vocab_size as u32).max(3));
    let max_obj = c.max_objects.max(2);
    let steps = steps.min(c.max_steps);
    (0..trajectories)
        .map(|_| {
            let colour = rng.random_range(colours.clone());
            let mut prompt = vec![1.min(c.vocab_size as u32 - 1), colour];
            let extra = rng.random_range(0..3usize);
            for _ in 0..extra.min(c.max_prompt_len.saturating_sub(2)) {
                prompt.push(rng.random_range(0..c.vocab_size as u32));
            }
            let n_obj = rng.random_range(2..=max_obj);
            let target = rng.random_range(0..n_obj);
            let mut objs: Vec<(u32, f32, f32, f32)> = (0..n_obj)
                .map(|i| {
                    let col = if i == target {
                        colour
                    } else {
                        loop {
                            let k = rng.random_range(colours.clone());
                            if k != colour {
                                break k;
                            }
                        }
                    };
                    (
                        col,
                        rng.random::<f32>(),
                        rng.random::<f32>(),
                        rng.random::<f32>(),
                    )
                })
                .collect();
            let steps_v = (0..steps)
                .map(|t| {
                    for o in objs.iter_mut() {
                        o.1 = (o.1 + 0.01 * (rng.random::<f32>() - 0.5)).clamp(0.0, 0.999);
                    }
                    let objects = objs
                        .iter()
                        .map(|&(col, x, y, yaw)| {
                            let mut f = vec![0f32; c.object_features];
                            for (k, v) in f.iter_mut().enumerate().take(c.object_id_features) {
                                *v = if k == 1 % c.object_id_features.max(1) {
                                    col as f32
                                } else {
                                    0.0
                                };
                            }
                            let num = &mut f[c.object_id_features..];
                            for (k, v) in num.iter_mut().enumerate() {
                                *v = match k {
                                    0 => x,
                                    1 => y,
                                    2 => yaw,
                                    _ => 0.0,
                                };
                            }
                            f
                        })
                        .collect();
                    let (_, x, y, yaw) = objs[target];
                    let q = |v: f32, bins: usize| ((v * bins as f32) as usize).min(bins - 1) as u32;
                    let action = c
                        .action_bins
                        .iter()
                        .enumerate()
                        .map(|(d, &bins)| match d {
                            0 => q(x, bins),
                            1 => q(y, bins),
                            2 => (t % bins) as u32,
                            _ if d + 1 == c.action_bins.len() => {
                                u32::from(2 * t >= steps) % bins as u32
                            }
                            _ => q(yaw, bins),
                        })
                        .collect();
                    let mut proprio = vec![0f32; c.proprio_features];
                    proprio[0] = t as f32 / steps.max(1) as f32;
                    Step {
                        objects,
                        proprio,
                        action,
                        label: None,
                    }
                })
                .collect();
            Trajectory {
                prompt,
                steps: steps_v,
            }
        })
        .collect()
}
