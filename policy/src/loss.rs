//! The training objectives (astra-paper.tex §3.2–3.3).
//!
//! - **Behaviour cloning**: `L_BC = Σ_t −log π(a_t | p, s_≤t, a_<t)`: the sum over action
//!   dimensions of each dimension's cross-entropy, averaged over the batch's real steps.
//! - **Contrastive dynamics learning**: `L_CDL = −log s(τ, τ⁺) / (s(τ, τ⁺) + Σ_i s(τ, τ⁻_i))`
//!   with `s(x, y) = exp(f(x)·f(y))`, averaged over the anchors of a batch. The positive is the
//!   anchor with state augmentation (object position jitter, feature noise, object-token
//!   dropout) and action perturbation (bins shifted by a little). A negative is the anchor
//!   with some of its state and action segments replaced by the segments of *other*
//!   trajectories of the batch at the same timestep, and then augmented like the positive.
//!   This follows the paper's three rules: (1) only states and actions that occur in the data,
//!   never random ones; (2) negatives are augmented too, so augmentation does not give the
//!   positive away; (3) no segment is taken from another time of the anchor itself, so a
//!   negative is never a mere shuffle along time.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Int, Tensor, TensorData};
use rand::Rng;

use crate::batch::{Batch, Trajectory};
use crate::config::{ModelConfig, TrainConfig};
use crate::init::rand_distr_lite::normal;
use crate::model::Output;

/// Per-dimension accuracy counts of one batch.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Accuracy {
    /// Correct argmax predictions per dimension.
    pub correct: Vec<usize>,
    /// Real steps counted.
    pub steps: usize,
}

impl Accuracy {
    /// Adds another batch's counts.
    pub fn add(&mut self, other: &Accuracy) {
        if self.correct.len() < other.correct.len() {
            self.correct.resize(other.correct.len(), 0);
        }
        for (a, b) in self.correct.iter_mut().zip(&other.correct) {
            *a += b;
        }
        self.steps += other.steps;
    }

    /// Accuracy per dimension in [0, 1].
    pub fn rates(&self) -> Vec<f64> {
        self.correct
            .iter()
            .map(|&c| c as f64 / self.steps.max(1) as f64)
            .collect()
    }

    /// The mean of the per-dimension rates.
    pub fn mean(&self) -> f64 {
        let r = self.rates();
        r.iter().sum::<f64>() / r.len().max(1) as f64
    }
}

/// `L_BC` of a decoding pass and the accuracy of its argmax predictions, against one-hot
/// targets (see [`behaviour_cloning_smoothed`]).
pub fn behaviour_cloning(out: &Output, batch: &Batch) -> (Tensor<1>, Accuracy) {
    behaviour_cloning_smoothed(out, batch, &[], &[])
}

/// The target distribution of one dimension: a Gaussian of `sigma` bins around `target`
/// (wrapping around when `circular`), normalised; one-hot when `sigma` is 0.
///
/// ```
/// let p = astra_policy::loss::smoothed_target(3, 10, 1.0, false);
/// assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-6);
/// assert!(p[3] > p[2] && (p[2] - p[4]).abs() < 1e-7 && p[2] > p[1]);
/// let w = astra_policy::loss::smoothed_target(0, 10, 1.0, true);
/// assert!((w[1] - w[9]).abs() < 1e-7); // bin 9 neighbours bin 0
/// assert_eq!(astra_policy::loss::smoothed_target(3, 10, 0.0, false)[3], 1.0);
/// ```
pub fn smoothed_target(target: usize, bins: usize, sigma: f64, circular: bool) -> Vec<f32> {
    let mut p = vec![0f32; bins];
    if sigma <= 0.0 || bins <= 1 {
        if let Some(x) = p.get_mut(target) {
            *x = 1.0;
        }
        return p;
    }
    let mut sum = 0.0;
    for (i, x) in p.iter_mut().enumerate() {
        let mut d = (i as f64 - target as f64).abs();
        if circular {
            d = d.min(bins as f64 - d);
        }
        let v = (-0.5 * (d / sigma).powi(2)).exp();
        *x = v as f32;
        sum += v;
    }
    for x in &mut p {
        *x /= sum as f32;
    }
    p
}

/// `L_BC` with each dimension's one-hot target replaced by [`smoothed_target`] of
/// `sigma[d]` bins (a dimension without an entry, or 0, stays one-hot): the cross-entropy
/// `−Σ_k p_k log π_k`, summed over dimensions and averaged over real steps. The targets are
/// [`Batch::targets`] (an expert's labels where the data has them). Accuracy counts exact
/// argmax hits of the targets.
pub fn behaviour_cloning_smoothed(
    out: &Output,
    batch: &Batch,
    sigma: &[f64],
    circular: &[usize],
) -> (Tensor<1>, Accuracy) {
    let dev = out.hidden.device();
    let (b, t) = (batch.batch, batch.steps);
    let n = out.logits.len();
    let valid: Vec<f32> = batch
        .step_valid
        .iter()
        .map(|&v| f32::from(u8::from(v)))
        .collect();
    let steps = batch.valid_steps().max(1);
    let valid = Tensor::<2>::from_data(TensorData::new(valid, [b, t]), &dev);
    let mut total: Option<Tensor<1>> = None;
    let mut acc = Accuracy {
        correct: vec![0; n],
        steps: batch.valid_steps(),
    };
    for (d, logits) in out.logits.iter().enumerate() {
        let targets: Vec<i64> = (0..b * t).map(|i| batch.targets[i * n + d]).collect();
        let s = sigma.get(d).copied().unwrap_or(0.0);
        let nll = if s > 0.0 {
            let bins = logits.dims()[2];
            let mut p = Vec::with_capacity(b * t * bins);
            for (i, &tg) in targets.iter().enumerate() {
                if batch.step_valid[i] {
                    p.extend(smoothed_target(tg as usize, bins, s, circular.contains(&d)));
                } else {
                    p.extend(std::iter::repeat_n(0.0, bins));
                }
            }
            let p = Tensor::<3>::from_data(TensorData::new(p, [b, t, bins]), &dev);
            (log_softmax(logits.clone(), 2) * p).sum().neg()
        } else {
            let tt = Tensor::<3, Int>::from_data(TensorData::new(targets.clone(), [b, t, 1]), &dev);
            let logp = log_softmax(logits.clone(), 2).gather(2, tt).reshape([b, t]);
            (logp * valid.clone()).sum().neg()
        };
        total = Some(match total {
            Some(x) => x + nll,
            None => nll,
        });
        let pred = logits.clone().argmax(2).into_data();
        let pred: Vec<i64> = pred
            .convert::<i64>()
            .try_into_vec::<i64>()
            .unwrap_or_default();
        acc.correct[d] = (0..b * t)
            .filter(|&i| batch.step_valid[i] && pred.get(i) == Some(&targets[i]))
            .count();
    }
    let loss = total
        .unwrap_or_else(|| Tensor::<1>::zeros([1], &dev))
        .div_scalar(steps as f64);
    (loss, acc)
}

/// The state augmentation and action perturbation of CDL, applied to a copy of `tr`.
pub fn augment(
    tr: &Trajectory,
    m: &ModelConfig,
    c: &TrainConfig,
    rng: &mut impl Rng,
) -> Trajectory {
    let mut out = tr.clone();
    for step in &mut out.steps {
        step.objects
            .retain(|_| rng.random::<f64>() >= c.cdl_token_dropout);
        for o in &mut step.objects {
            for (f, x) in o.iter_mut().enumerate().skip(m.object_id_features) {
                let sigma = if m.object_position_features.contains(&f) {
                    c.cdl_pose_jitter
                } else {
                    c.cdl_feature_noise
                };
                *x += (sigma * normal(rng)) as f32;
            }
        }
        for x in &mut step.proprio {
            *x += (c.cdl_feature_noise * normal(rng)) as f32;
        }
        for (a, &bins) in step.action.iter_mut().zip(&m.action_bins) {
            if bins > 2 && c.cdl_action_shift > 0 {
                let k = c.cdl_action_shift as i64;
                let shifted = i64::from(*a) + rng.random_range(-k..=k);
                *a = shifted.clamp(0, bins as i64 - 1) as u32;
            }
        }
    }
    out
}

/// A negative for anchor `index` of `batch`: some of its state and action segments replaced
/// by other trajectories' segments at the same timestep, then augmented. `None` when no other
/// trajectory has a step to lend (a batch of one, or only empty trajectories).
pub fn negative(
    batch: &[&Trajectory],
    index: usize,
    m: &ModelConfig,
    c: &TrainConfig,
    rng: &mut impl Rng,
) -> Option<Trajectory> {
    let anchor = batch[index];
    let mut neg = anchor.clone();
    let t = anchor.steps.len();
    // Every (step, part) that some other trajectory can replace; part 0 = state, 1 = action.
    let donors = |step: usize| -> Vec<usize> {
        (0..batch.len())
            .filter(|&j| j != index && batch[j].steps.len() > step)
            .collect()
    };
    let slots: Vec<(usize, usize)> = (0..t)
        .filter(|&s| !donors(s).is_empty())
        .flat_map(|s| [(s, 0), (s, 1)])
        .collect();
    if slots.is_empty() {
        return None;
    }
    // Replace each slot with probability 1/2, and at least one.
    let mut chosen: Vec<(usize, usize)> = slots
        .iter()
        .copied()
        .filter(|_| rng.random::<bool>())
        .collect();
    if chosen.is_empty() {
        chosen.push(slots[rng.random_range(0..slots.len())]);
    }
    for (s, part) in chosen {
        let d = donors(s);
        let j = d[rng.random_range(0..d.len())];
        let src = &batch[j].steps[s];
        if part == 0 {
            neg.steps[s].objects = src.objects.clone();
            neg.steps[s].proprio = src.proprio.clone();
        } else {
            neg.steps[s].action = src.action.clone();
        }
    }
    Some(augment(&neg, m, c, rng))
}

/// The positives and negatives of a batch of anchors: `(positives[B], negatives[B][K])`, or
/// `None` when the batch cannot form negatives.
pub fn contrastive_samples(
    anchors: &[&Trajectory],
    m: &ModelConfig,
    c: &TrainConfig,
    rng: &mut impl Rng,
) -> Option<(Vec<Trajectory>, Vec<Vec<Trajectory>>)> {
    let mut pos = Vec::with_capacity(anchors.len());
    let mut neg = Vec::with_capacity(anchors.len());
    for i in 0..anchors.len() {
        pos.push(augment(anchors[i], m, c, rng));
        let mut v = Vec::with_capacity(c.cdl_negatives);
        for _ in 0..c.cdl_negatives {
            v.push(negative(anchors, i, m, c, rng)?);
        }
        neg.push(v);
    }
    Some((pos, neg))
}

/// InfoNCE over `f(τ)` of the anchors `[B, D]`, positives `[B, D]` and negatives `[B·K, D]`
/// (anchor-major).
pub fn info_nce(anchor: Tensor<2>, positive: Tensor<2>, negatives: Tensor<2>) -> Tensor<1> {
    let [b, d] = anchor.dims();
    let k = negatives.dims()[0] / b.max(1);
    let pos = (anchor.clone() * positive).sum_dim(1); // [B, 1]
    let neg = (anchor.reshape([b, 1, d]) * negatives.reshape([b, k, d]))
        .sum_dim(2)
        .reshape([b, k]);
    let logits = Tensor::cat(vec![pos, neg], 1);
    log_softmax(logits, 1).narrow(1, 0, 1).mean().neg()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::data::synthetic;
    use crate::{Astra, configs, device};

    fn logsoftmax(row: &[f32]) -> Vec<f64> {
        let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        let z: f64 = row.iter().map(|&x| (x as f64 - m).exp()).sum::<f64>().ln() + m;
        row.iter().map(|&x| x as f64 - z).collect()
    }

    /// The smoothed loss is `−Σ_d Σ_k p_dk log π_dk` over real steps, divided by their count,
    /// with the targets taken from the labels where the steps have them.
    #[test]
    fn smoothed_behaviour_cloning_is_the_cross_entropy_against_labels() {
        let c = Config::from_toml(configs::TINY, "tiny")
            .expect("tiny")
            .model;
        let mut trs = synthetic(&c, 3, 4, 7);
        trs[1].steps.truncate(2); // padding
        // Labels that differ from the executed actions on two steps.
        trs[0].steps[1].label = Some(vec![3, 4, 1, 0, 7, 2, 1]);
        trs[2].steps[3].label = Some(vec![9, 0, 4, 5, 1, 6, 0]);
        let refs: Vec<&Trajectory> = trs.iter().collect();
        let batch = Batch::new(&refs, &c).expect("batch");
        let model = Astra::seeded(&c, 2, &device()).expect("model");
        let out = model.forward(&batch, true);
        let sigma = [1.0, 0.5, 0.0, 2.0, 1.0, 1.0, 0.0];
        let circular = [3, 4, 5];
        let (loss, acc) = behaviour_cloning_smoothed(&out, &batch, &sigma, &circular);
        let n = c.action_dims();
        let mut want = 0.0;
        let mut steps = 0;
        for (bi, tr) in trs.iter().enumerate() {
            for (ti, s) in tr.steps.iter().enumerate() {
                steps += 1;
                for (d, &bins) in c.action_bins.iter().enumerate().take(n) {
                    let v = engine_values(out.logits[d].clone());
                    let at = (bi * batch.steps + ti) * bins;
                    let lp = logsoftmax(&v[at..at + bins]);
                    let p = smoothed_target(
                        s.target()[d] as usize,
                        bins,
                        sigma[d],
                        circular.contains(&d),
                    );
                    want -= p.iter().zip(&lp).map(|(p, l)| *p as f64 * l).sum::<f64>();
                }
            }
        }
        want /= steps as f64;
        let got = f64::from(loss.into_scalar::<f32>());
        assert!(
            (got - want).abs() < 1e-4 * want.abs().max(1.0),
            "{got} vs {want}"
        );
        assert_eq!(acc.steps, steps);
        // One-hot (all sigmas 0) is the plain BC loss.
        let (a, _) = behaviour_cloning_smoothed(&out, &batch, &[0.0; 7], &[]);
        let (b, _) = behaviour_cloning(&out, &batch);
        assert_eq!(a.into_scalar::<f32>(), b.into_scalar::<f32>());
    }

    fn engine_values(t: Tensor<3>) -> Vec<f32> {
        crate::engine::values(t)
    }
}
