//! Training data: the `astra-demos-v1`/`-v2` datasets `astra generate` writes (format documented in
//! `scenarios/src/dataset.rs`), and a synthetic generator for tests and smoke runs.
//!
//! The loader reads `dataset.json` (checks the format, the feature counts and the action
//! bins against the model), then every `episodes/*.json` in name order. Each episode becomes
//! a [`Trajectory`]; its object tokens are put in a seeded random order that is the same at
//! every step of the episode (the generator writes the target first, and a policy must find
//! it from the prompt, not from its slot).

use std::path::Path;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

use crate::PolicyError;
use crate::batch::{Step, Trajectory};
use crate::config::ModelConfig;
use crate::vocab::Vocabulary;

/// The dataset formats the loader reads: `astra-demos-v2` is v1 plus an optional `label`
/// (the expert's bins for the state, when another actor acted) and `actor` per step.
pub const FORMATS: [&str; 2] = ["astra-demos-v1", "astra-demos-v2"];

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

fn read_json(path: &Path) -> Result<Value, PolicyError> {
    let text = std::fs::read_to_string(path).map_err(|e| ds_err(path, e))?;
    serde_json::from_str(&text).map_err(|e| ds_err(path, e))
}

fn numbers(v: &Value, path: &Path, what: &str) -> Result<Vec<f64>, PolicyError> {
    v.as_array()
        .ok_or_else(|| ds_err(path, format!("{what} is not an array")))?
        .iter()
        .map(|x| {
            x.as_f64()
                .ok_or_else(|| ds_err(path, format!("{what} holds a non-number {x}")))
        })
        .collect()
}

impl Dataset {
    /// Reads the dataset in `dir` for a model of `config`; `seed` orders object tokens.
    pub fn load(dir: &Path, config: &ModelConfig, seed: u64) -> Result<Self, PolicyError> {
        let meta_path = dir.join("dataset.json");
        let meta = read_json(&meta_path)?;
        let format = meta.get("format").and_then(Value::as_str).unwrap_or("");
        if !FORMATS.contains(&format) {
            return Err(ds_err(
                &meta_path,
                format!("format {format:?}, this version reads {FORMATS:?}"),
            ));
        }
        let count = |key: &str| meta.get(key).and_then(Value::as_array).map_or(0, Vec::len);
        if count("object_features") != config.object_features {
            return Err(ds_err(
                &meta_path,
                format!(
                    "{} object features, the model takes {}",
                    count("object_features"),
                    config.object_features
                ),
            ));
        }
        if count("proprio_features") != config.proprio_features {
            return Err(ds_err(
                &meta_path,
                format!(
                    "{} proprio features, the model takes {}",
                    count("proprio_features"),
                    config.proprio_features
                ),
            ));
        }
        let bins: Vec<usize> = numbers(
            meta.pointer("/action_space/bins").unwrap_or(&Value::Null),
            &meta_path,
            "action_space.bins",
        )?
        .into_iter()
        .map(|b| b as usize)
        .collect();
        if bins != config.action_bins {
            return Err(ds_err(
                &meta_path,
                format!(
                    "action bins {bins:?}, the model has {:?}",
                    config.action_bins
                ),
            ));
        }
        let vocab_path = dir.join(crate::vocab::FILE);
        let vocab_text =
            std::fs::read_to_string(&vocab_path).map_err(|e| ds_err(&vocab_path, e))?;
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
        let ep_dir = dir.join("episodes");
        let files =
            astra_fs::files_with_extension(&ep_dir, "json").map_err(|e| ds_err(&ep_dir, e))?;
        if files.is_empty() {
            return Err(ds_err(&ep_dir, "no episode files"));
        }
        let mut out = Self {
            trajectories: Vec::with_capacity(files.len()),
            success: Vec::with_capacity(files.len()),
            tasks: Vec::with_capacity(files.len()),
            labelled: Vec::with_capacity(files.len()),
            vocab,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for f in &files {
            let (t, ok, task) = read_episode(f, config, &mut rng)?;
            out.labelled.push(t.steps.iter().any(|s| s.label.is_some()));
            out.trajectories.push(t);
            out.success.push(ok);
            out.tasks.push(task);
        }
        Ok(out)
    }
}

fn read_episode(
    path: &Path,
    config: &ModelConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(Trajectory, bool, String), PolicyError> {
    let v = read_json(path)?;
    let prompt: Vec<u32> = numbers(
        v.get("prompt_tokens").unwrap_or(&Value::Null),
        path,
        "prompt_tokens",
    )?
    .into_iter()
    .map(|x| x as u32)
    .collect();
    let success = v.get("success").and_then(Value::as_bool).unwrap_or(false);
    let task = v
        .get("task")
        .and_then(Value::as_str)
        .unwrap_or("")
        .to_string();
    let steps_v = v
        .get("steps")
        .and_then(Value::as_array)
        .ok_or_else(|| ds_err(path, "steps is not an array"))?;
    let mut steps = Vec::with_capacity(steps_v.len());
    let mut order: Option<Vec<usize>> = None;
    for (i, s) in steps_v.iter().enumerate() {
        let what = |f: &str| format!("steps[{i}].{f}");
        let objects_v = s
            .get("objects")
            .and_then(Value::as_array)
            .ok_or_else(|| ds_err(path, format!("{} is not an array", what("objects"))))?;
        let mut objects = Vec::with_capacity(objects_v.len());
        for (j, o) in objects_v.iter().enumerate() {
            let f = numbers(o, path, &what(&format!("objects[{j}]")))?;
            objects.push(f.into_iter().map(|x| x as f32).collect::<Vec<f32>>());
        }
        let ord = order.get_or_insert_with(|| {
            let mut o: Vec<usize> = (0..objects.len()).collect();
            o.shuffle(rng);
            o
        });
        if ord.len() == objects.len() {
            objects = ord.iter().map(|&k| objects[k].clone()).collect();
        }
        let proprio: Vec<f32> = numbers(
            s.get("proprio").unwrap_or(&Value::Null),
            path,
            &what("proprio"),
        )?
        .into_iter()
        .map(|x| x as f32)
        .collect();
        let action: Vec<u32> = numbers(
            s.get("action").unwrap_or(&Value::Null),
            path,
            &what("action"),
        )?
        .into_iter()
        .map(|x| x as u32)
        .collect();
        let label: Option<Vec<u32>> = match s.get("label") {
            None | Some(Value::Null) => None,
            Some(l) => Some(
                numbers(l, path, &what("label"))?
                    .into_iter()
                    .map(|x| x as u32)
                    .collect(),
            ),
        };
        if action.is_empty() || label.as_ref().is_some_and(Vec::is_empty) {
            // The generator writes an empty action for a keypose outside the action space.
            continue;
        }
        steps.push(Step {
            objects,
            proprio,
            action,
            label,
        });
    }
    let t = Trajectory { prompt, steps };
    t.validate(config).map_err(|e| ds_err(path, e))?;
    Ok((t, success, task))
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
