//! Training: AdamW with linear warm-up and cosine decay, global-norm gradient clipping,
//! seeded shuffling, padded batches of variable-length trajectories, per-dimension validation
//! accuracy, checkpoints with resume, JSON-lines metrics and a PNG of the curves.
//!
//! Output folder:
//! - `last/`: the checkpoint after the latest finished epoch ([`crate::checkpoint`] plus
//!   `optimizer.bpk` and `state.json`); `--resume` continues from it.
//! - `best/`: the checkpoint with the best validation accuracy (mean over dimensions).
//! - `metrics.jsonl`: one JSON object per line: `{"kind": "step", "epoch", "step", "lr",
//!   "loss", "bc", "cdl", "grad_norm", "tokens"}` every step, and `{"kind": "epoch", "epoch",
//!   "step", "train_loss", "train_accuracy": [..], "val_loss", "val_accuracy": [..],
//!   "seconds", "tokens_per_second"}` after every epoch.
//! - `curves.png`: loss (left: training per step in blue, validation per epoch in red) and
//!   mean accuracy (right: training blue, validation red) per epoch.
//!
//! Determinism: the split, the order of every epoch, the CDL samples and dropout depend only
//! on the seed and the epoch, so a run resumed at an epoch boundary continues exactly as the
//! uninterrupted run would.

use std::io::Write;
use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use crate::PolicyError;
use crate::augment::Augment;
use crate::batch::{Batch, Trajectory};
use crate::checkpoint;
use crate::config::Config;
use crate::loss::{
    Accuracy, behaviour_cloning, behaviour_cloning_smoothed, contrastive_samples, info_nce,
};
use crate::model::Astra;
use crate::plot::{Panel, Series, write_png};
use crate::vocab::Vocabulary;

/// The learning rate at optimiser step `step` of `total`: linear warm-up to the peak over
/// `warmup_steps`, then a cosine decay to `min_learning_rate` at `total`.
pub fn learning_rate(step: usize, total: usize, c: &crate::TrainConfig) -> f64 {
    let (peak, floor) = (c.learning_rate, c.min_learning_rate);
    if step < c.warmup_steps {
        return peak * (step + 1) as f64 / c.warmup_steps as f64;
    }
    let span = total.saturating_sub(c.warmup_steps).max(1) as f64;
    let p = ((step - c.warmup_steps) as f64 / span).min(1.0);
    floor + 0.5 * (peak - floor) * (1.0 + (std::f64::consts::PI * p).cos())
}

struct Norm<'a> {
    grads: &'a GradientsParams,
    sum: f64,
    ids: Vec<(ParamId, usize)>,
}

impl ModuleVisitor for Norm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.sum += f64::from(g.powf_scalar(2.0).sum().into_scalar::<f32>());
            self.ids.push((param.id, D));
        }
    }
}

fn scale<const D: usize>(grads: &mut GradientsParams, id: ParamId, s: f64) {
    if let Some(g) = grads.remove::<D>(id) {
        grads.register::<D>(id, g.mul_scalar(s));
    }
}

/// Scales `grads` so their global L2 norm is at most `max` (0: no clipping); returns the
/// norm before clipping.
pub fn clip_global_norm(model: &Astra, grads: &mut GradientsParams, max: f64) -> f64 {
    let mut v = Norm {
        grads,
        sum: 0.0,
        ids: Vec::new(),
    };
    model.visit(&mut v);
    let norm = v.sum.sqrt();
    let ids = v.ids;
    if max > 0.0 && norm > max {
        let s = max / (norm + 1e-6);
        for (id, d) in ids {
            match d {
                1 => scale::<1>(grads, id, s),
                2 => scale::<2>(grads, id, s),
                3 => scale::<3>(grads, id, s),
                4 => scale::<4>(grads, id, s),
                _ => {}
            }
        }
    }
    norm
}

/// What the progress callback sees after each optimiser step.
#[derive(Clone, Debug)]
pub struct Progress {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Steps done in total.
    pub step: usize,
    /// Steps in the whole run.
    pub total_steps: usize,
    /// Loss of this step.
    pub loss: f64,
}

/// One epoch's summary.
#[derive(Clone, Debug, PartialEq)]
pub struct EpochReport {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean training loss.
    pub train_loss: f64,
    /// Training accuracy per dimension.
    pub train_accuracy: Vec<f64>,
    /// Validation loss (BC), `NaN` without a validation set.
    pub val_loss: f64,
    /// Validation accuracy per dimension (empty without a validation set).
    pub val_accuracy: Vec<f64>,
    /// Tokens per second of training.
    pub tokens_per_second: f64,
}

/// The whole run.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Trainable scalars.
    pub parameters: usize,
    /// Trajectories trained on / validated on.
    pub train_trajectories: usize,
    /// Held out.
    pub val_trajectories: usize,
    /// Every epoch of this invocation (a resumed run lists the epochs it ran).
    pub epochs: Vec<EpochReport>,
    /// Whether the progress callback stopped the run.
    pub interrupted: bool,
}

fn state_path(dir: &Path) -> std::path::PathBuf {
    dir.join("state.json")
}

/// The training/validation split: a seeded permutation, the last `fraction` held out.
pub fn split(n: usize, fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..n).collect();
    idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_5EED));
    let val = if fraction > 0.0 && n >= 2 {
        ((n as f64 * fraction).round() as usize).clamp(1, n - 1)
    } else {
        0
    };
    let v = idx.split_off(n - val);
    (idx, v)
}

/// The batches of an epoch from the shuffled `order`: with `buckets` > 1, each run of
/// `buckets · batch_size` trajectories is sorted by length before it is cut into batches, and
/// the batches are shuffled, so a batch pads to a length near its members' own (a few
/// 20-step episodes no longer pad every batch of 7-step ones). Deterministic given `rng`.
pub fn bucketed(
    order: &[usize],
    data: &[Trajectory],
    batch_size: usize,
    buckets: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<usize>> {
    let batch_size = batch_size.max(1);
    if buckets <= 1 {
        return order.chunks(batch_size).map(<[usize]>::to_vec).collect();
    }
    let mut batches: Vec<Vec<usize>> = Vec::new();
    for run in order.chunks(batch_size * buckets) {
        let mut run = run.to_vec();
        run.sort_by_key(|&i| data[i].steps.len());
        batches.extend(run.chunks(batch_size).map(<[usize]>::to_vec));
    }
    batches.shuffle(rng);
    batches
}

fn epoch_rng(seed: u64, epoch: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ epoch as u64)
}

/// Behaviour-cloning loss and accuracy of `model` (no gradients) over `data`.
pub fn evaluate(model: &Astra, data: &[&Trajectory], batch_size: usize) -> (f64, Accuracy) {
    let c = model.config();
    let (mut loss, mut steps, mut acc) = (0.0, 0usize, Accuracy::default());
    for chunk in data.chunks(batch_size.max(1)) {
        let batch = Batch::build(chunk, c);
        let out = model.forward(&batch, true);
        let (l, a) = behaviour_cloning(&out, &batch);
        let n = batch.valid_steps();
        loss += f64::from(l.into_scalar::<f32>()) * n as f64;
        steps += n;
        acc.add(&a);
    }
    (loss / steps.max(1) as f64, acc)
}

/// Trains a model of `config` on `data` on the CPU, writing into `out`. With `resume`,
/// continues from `out/last`. `progress` is called after every optimiser step; returning
/// `ControlFlow::Break` stops the run there (what was checkpointed stays, the partial epoch
/// is lost, and a resume repeats it exactly).
pub fn train(
    config: &Config,
    data: &[Trajectory],
    vocab: &Vocabulary,
    out: &Path,
    resume: bool,
    progress: impl FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Report, PolicyError> {
    train_on(&crate::device(), config, data, vocab, out, resume, progress)
}

/// [`train`] on `device` (from [`crate::device_named`]; the checkpoints are the same files
/// whatever the device).
pub fn train_on(
    device: &Device,
    config: &Config,
    data: &[Trajectory],
    vocab: &Vocabulary,
    out: &Path,
    resume: bool,
    progress: impl FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Report, PolicyError> {
    train_from(device, config, data, vocab, out, resume, None, progress)
}

/// [`train_on`], starting (unless resuming) from the weights of the checkpoint `init` instead
/// of a seeded initialisation: a warm start, e.g. the next DAgger round from the last one's
/// model. The optimiser starts fresh; `init`'s model configuration must equal `config`'s but
/// for the binned input maps ([`crate::config::ModelConfig::same_parameters`]: the model then
/// runs with `config`'s) and for copy heads and word mentions `config` adds
/// ([`crate::config::ModelConfig::added_parameters`]: they start from the seeded
/// initialisation, the mention rows at zero), and its vocabulary must equal `vocab`. With
/// `fresh_unnamed`, the rows of the always-fresh words are drawn again
/// ([`crate::init::redraw_word_rows`]) instead of taken from `init`.
#[allow(clippy::too_many_arguments)]
pub fn train_from(
    device: &Device,
    config: &Config,
    data: &[Trajectory],
    vocab: &Vocabulary,
    out: &Path,
    resume: bool,
    init: Option<&Path>,
    mut progress: impl FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Report, PolicyError> {
    config.validate()?;
    let (m, c) = (&config.model, &config.train);
    for (i, t) in data.iter().enumerate() {
        t.validate(m)
            .map_err(|e| e.context(&format!("trajectory {i}")))?;
    }
    if data.is_empty() {
        return Err(PolicyError::Data("no trajectories to train on".into()));
    }
    if vocab.len() > m.vocab_size {
        return Err(PolicyError::Data(format!(
            "a vocabulary of {} words for a word table of {} rows (the model's vocab_size)",
            vocab.len(),
            m.vocab_size
        )));
    }
    // Row i of the word table embeds word i: a checkpoint trained with other words cannot
    // be continued with these.
    if resume {
        Vocabulary::read(&out.join("last"))?.expect_same(
            vocab,
            &out.join("last").display().to_string(),
            "the training data",
        )?;
    } else if let Some(dir) = init {
        Vocabulary::read(dir)?.expect_same(
            vocab,
            &dir.display().to_string(),
            "the training data",
        )?;
    }
    std::fs::create_dir_all(out).map_err(|e| PolicyError::Io(format!("{}: {e}", out.display())))?;
    let (train_idx, val_idx) = split(data.len(), c.validation_fraction, c.seed);
    let device: Device = device.clone().autodiff();
    let last = out.join("last");
    let mut optim = AdamWConfig::new()
        .with_weight_decay(c.weight_decay as f32)
        .with_epsilon(1e-8)
        .init();
    let (mut model, first_epoch, mut step) = if resume {
        let (model, saved) = checkpoint::load(&last, &device)?;
        if saved.model != *m {
            return Err(PolicyError::Checkpoint(format!(
                "{}: the checkpoint's model configuration differs from the one given",
                last.display()
            )));
        }
        let bytes = std::fs::read(last.join("optimizer.bpk")).map_err(|e| {
            PolicyError::Checkpoint(format!("{}: {e}", last.join("optimizer.bpk").display()))
        })?;
        optim = optim
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
            .map_err(|e| PolicyError::Checkpoint(format!("optimizer.bpk: {e:?}")))?;
        let st = std::fs::read_to_string(state_path(&last)).map_err(|e| {
            PolicyError::Checkpoint(format!("{}: {e}", state_path(&last).display()))
        })?;
        let st: serde_json::Value = serde_json::from_str(&st)
            .map_err(|e| PolicyError::Checkpoint(format!("state.json: {e}")))?;
        let epoch = st
            .get("epoch")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0) as usize;
        let step = st
            .get("step")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0) as usize;
        (model, epoch, step)
    } else {
        let model = match init {
            Some(dir) => {
                let (mut model, saved) = checkpoint::load(dir, &device)?;
                // The binned input maps may change (they own no parameters), and copy heads
                // and word mentions may be added (from their seeded initialisation); nothing
                // else.
                let added = m.added_parameters(&saved.model);
                if let Some(added) = added.as_ref().filter(|a| !a.is_empty()) {
                    model = checkpoint::load_weights_adding(
                        Astra::seeded(m, c.seed, &device)?,
                        dir,
                        added,
                    )?;
                } else if added.is_none() {
                    return Err(PolicyError::Checkpoint(format!(
                        "{}: the checkpoint's model configuration differs from the one given \
                         (beyond object_bins, proprio_bins and added copy_heads, word_mentions or mention_positions)",
                        dir.display()
                    )));
                }
                // The model runs (and is saved) with the configuration given, not the one the
                // weights were trained with.
                model.config = m.clone();
                model
            }
            None => Astra::seeded(m, c.seed, &device)?,
        };
        (model, 0, 0)
    };
    let batches_per_epoch = train_idx.len().div_ceil(c.batch_size);
    let total_steps = batches_per_epoch * c.epochs;
    if resume {
        // Drop what an interrupted epoch wrote after the checkpoint.
        let path = out.join("metrics.jsonl");
        let text = std::fs::read_to_string(&path).unwrap_or_default();
        let kept: String = text
            .lines()
            .filter(|l| {
                serde_json::from_str::<serde_json::Value>(l)
                    .ok()
                    .and_then(|v| v.get("step").and_then(serde_json::Value::as_u64))
                    .is_some_and(|s| s as usize <= step)
            })
            .map(|l| format!("{l}\n"))
            .collect();
        checkpoint::write_atomic(&path, kept.as_bytes())?;
    }
    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(resume)
        .write(true)
        .truncate(!resume)
        .open(out.join("metrics.jsonl"))
        .map_err(|e| PolicyError::Io(format!("{}: {e}", out.join("metrics.jsonl").display())))?;
    let mut write_line = |v: serde_json::Value| -> Result<(), PolicyError> {
        writeln!(metrics, "{v}").map_err(|e| PolicyError::Io(format!("metrics.jsonl: {e}")))
    };
    let mut report = Report {
        parameters: model.parameters(),
        train_trajectories: train_idx.len(),
        val_trajectories: val_idx.len(),
        epochs: Vec::new(),
        interrupted: false,
    };
    let val: Vec<&Trajectory> = val_idx.iter().map(|&i| &data[i]).collect();
    let augment = Augment::new(m, c, train_idx.iter().map(|&i| &data[i]));
    if init.is_some() && !resume {
        // The words kept fresh never train: a warm start must not carry what the initial
        // checkpoint learned for them (e.g. "never the target" for a distractor-only colour).
        model = crate::init::redraw_word_rows(model, augment.unnamed(), c.seed)?;
    }
    let mut best = f64::NEG_INFINITY;
    for epoch in first_epoch..c.epochs {
        let mut rng = epoch_rng(c.seed, epoch);
        device.seed(c.seed ^ (epoch as u64 + 1));
        crate::model::seed_dropout(c.seed ^ (epoch as u64 + 1));
        let mut order = train_idx.clone();
        order.shuffle(&mut rng);
        let batches = bucketed(&order, data, c.batch_size, c.length_buckets, &mut rng);
        let started = Instant::now();
        let (mut sum_loss, mut tokens, mut acc) = (0.0, 0usize, Accuracy::default());
        for chunk in &batches {
            let augmented: Vec<Trajectory>;
            let mut fresh = Vec::new();
            let trs: Vec<&Trajectory> = if augment.is_active() || augment.draws_fresh() {
                let originals: Vec<&Trajectory> = chunk.iter().map(|&i| &data[i]).collect();
                (augmented, fresh) = augment.apply_batch(&originals, m, &mut rng);
                augmented.iter().collect()
            } else {
                chunk.iter().map(|&i| &data[i]).collect()
            };
            let mut batch = Batch::build(&trs, m);
            batch.fresh.clone_from(&fresh);
            let out_d = model.forward(&batch, true);
            let (bc, a) =
                behaviour_cloning_smoothed(&out_d, &batch, &c.label_sigma, &c.circular_dims);
            acc.add(&a);
            let batch_tokens = batch.tokens(m);
            tokens += batch_tokens;
            let mut cdl_value = 0.0;
            let loss = if c.cdl_alpha > 0.0
                && let Some((pos, neg)) = contrastive_samples(&trs, m, c, &mut rng)
            {
                let b = trs.len();
                let pn: Vec<&Trajectory> = pos.iter().chain(neg.iter().flatten()).collect();
                let mut pn_batch = Batch::build(&pn, m);
                pn_batch.fresh = fresh;
                let pn_out = model.forward(&pn_batch, false);
                tokens += pn_batch.tokens(m);
                let f = model.trajectory_embedding(&pn_out, &pn_batch);
                let fa = model.trajectory_embedding(&out_d, &batch);
                let cdl = info_nce(
                    fa,
                    f.clone().narrow(0, 0, b),
                    f.narrow(0, b, b * c.cdl_negatives),
                );
                cdl_value = f64::from(cdl.clone().into_scalar::<f32>());
                bc.clone() + cdl.mul_scalar(c.cdl_alpha)
            } else {
                bc.clone()
            };
            let loss_value = f64::from(loss.clone().into_scalar::<f32>());
            if !loss_value.is_finite() {
                return Err(PolicyError::Data(format!(
                    "the loss became {loss_value} at step {step} (epoch {epoch}); lower the learning rate"
                )));
            }
            let mut grads = GradientsParams::from_grads(loss.backward(), &model);
            let grad_norm = clip_global_norm(&model, &mut grads, c.grad_clip_norm);
            let lr = learning_rate(step, total_steps, c);
            model = optim.step(lr, model, grads);
            step += 1;
            sum_loss += loss_value * trs.len() as f64;
            write_line(json!({
                "kind": "step", "epoch": epoch, "step": step, "lr": lr, "loss": loss_value,
                "bc": f64::from(bc.into_scalar::<f32>()), "cdl": cdl_value,
                "grad_norm": grad_norm, "tokens": batch_tokens,
            }))?;
            if progress(&Progress {
                epoch,
                step,
                total_steps,
                loss: loss_value,
            })
            .is_break()
            {
                report.interrupted = true;
                return Ok(report);
            }
        }
        let seconds = started.elapsed().as_secs_f64();
        let (val_loss, val_acc) = if val.is_empty() {
            (f64::NAN, Vec::new())
        } else {
            let (l, a) = evaluate(&model.valid(), &val, c.batch_size);
            (l, a.rates())
        };
        let e = EpochReport {
            epoch,
            train_loss: sum_loss / train_idx.len().max(1) as f64,
            train_accuracy: acc.rates(),
            val_loss,
            val_accuracy: val_acc,
            tokens_per_second: tokens as f64 / seconds.max(1e-9),
        };
        write_line(json!({
            "kind": "epoch", "epoch": epoch, "step": step, "train_loss": e.train_loss,
            "train_accuracy": e.train_accuracy,
            "val_loss": if e.val_loss.is_finite() { json!(e.val_loss) } else { json!(null) },
            "val_accuracy": e.val_accuracy, "seconds": seconds,
            "tokens_per_second": e.tokens_per_second,
        }))?;
        let finished = epoch + 1 == c.epochs;
        if (epoch + 1) % c.checkpoint_every == 0 || finished {
            checkpoint::save(&model, config, vocab, &last)?;
            let bytes = optim
                .into_bytes()
                .map_err(|e| PolicyError::Checkpoint(format!("optimizer state: {e:?}")))?;
            checkpoint::write_atomic(&last.join("optimizer.bpk"), &bytes)?;
            checkpoint::write_atomic(
                &state_path(&last),
                json!({"epoch": epoch + 1, "step": step})
                    .to_string()
                    .as_bytes(),
            )?;
        }
        let score = if e.val_accuracy.is_empty() {
            e.train_accuracy.iter().sum::<f64>() / e.train_accuracy.len().max(1) as f64
        } else {
            e.val_accuracy.iter().sum::<f64>() / e.val_accuracy.len().max(1) as f64
        };
        if score > best {
            best = score;
            checkpoint::save(&model, config, vocab, &out.join("best"))?;
        }
        report.epochs.push(e);
        plot_curves(out)?;
    }
    Ok(report)
}

/// Redraws `curves.png` from `metrics.jsonl`.
pub fn plot_curves(out: &Path) -> Result<(), PolicyError> {
    let text = std::fs::read_to_string(out.join("metrics.jsonl"))
        .map_err(|e| PolicyError::Io(format!("{}: {e}", out.join("metrics.jsonl").display())))?;
    let (mut train_loss, mut val_loss, mut train_acc, mut val_acc) =
        (vec![], vec![], vec![], vec![]);
    let mean = |v: &serde_json::Value| -> Option<f64> {
        let a = v.as_array()?;
        (!a.is_empty())
            .then(|| a.iter().filter_map(serde_json::Value::as_f64).sum::<f64>() / a.len() as f64)
    };
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let step = v
            .get("step")
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(0.0);
        match v.get("kind").and_then(serde_json::Value::as_str) {
            Some("step") => {
                if let Some(l) = v.get("loss").and_then(serde_json::Value::as_f64) {
                    train_loss.push((step, l));
                }
            }
            Some("epoch") => {
                if let Some(l) = v.get("val_loss").and_then(serde_json::Value::as_f64) {
                    val_loss.push((step, l));
                }
                if let Some(a) = v.get("train_accuracy").and_then(&mean) {
                    train_acc.push((step, a));
                }
                if let Some(a) = v.get("val_accuracy").and_then(&mean) {
                    val_acc.push((step, a));
                }
            }
            _ => {}
        }
    }
    let (blue, red) = ([40, 90, 200], [210, 40, 40]);
    write_png(
        &out.join("curves.png"),
        &[
            Panel {
                series: vec![
                    Series {
                        color: blue,
                        points: train_loss,
                    },
                    Series {
                        color: red,
                        points: val_loss,
                    },
                ],
            },
            Panel {
                series: vec![
                    Series {
                        color: blue,
                        points: train_acc,
                    },
                    Series {
                        color: red,
                        points: val_acc,
                    },
                ],
            },
        ],
    )
}
