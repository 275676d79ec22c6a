//! Training-time augmentation of trajectories, drawn afresh for every batch of every epoch
//! ([`crate::TrainConfig::permute_words`], [`crate::TrainConfig::reshuffle_objects`]).
//!
//! Both are label-preserving by construction:
//! - **Word permutation.** For each object id feature `f` in `permute_words` (1 is the colour
//!   word of `astra generate`'s datasets), the words seen at `f` in the *training*
//!   trajectories are permuted, the same permutation applied to the prompt's tokens and to
//!   every object's feature `f`, so "the red apple" among a green apple and a red cube becomes,
//!   say, "the blue apple" among a yellow apple and a blue cube: which object the prompt names,
//!   and so every action, is unchanged, but a policy can no longer tie a colour to a task or a
//!   kind; it has to match the prompt's word to the object's. Words that also occur at another
//!   id feature (a colour that is also a kind) are left alone, and no word outside the training
//!   data (an unseen colour of the evaluation suite) is ever introduced.
//! - **Object reshuffle.** The object tokens of a trajectory are put in a fresh random order,
//!   the same at every step (objects have no order; the index embedding must not carry which
//!   one is the target).

use std::collections::{BTreeMap, BTreeSet};

use rand::Rng;
use rand::seq::SliceRandom;

use crate::batch::Trajectory;
use crate::config::{ModelConfig, TrainConfig};

/// The augmentation of a training run: the permutable words per feature, from the training data.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Augment {
    /// `(feature, words)`: the word ids permuted among themselves at that id feature.
    words: Vec<(usize, Vec<u32>)>,
    probability: f64,
    reshuffle: bool,
}

impl Augment {
    /// The augmentation `train` asks for, with the word sets read off `data` (the training
    /// trajectories only, never the validation ones).
    pub fn new<'a>(
        model: &ModelConfig,
        train: &TrainConfig,
        data: impl IntoIterator<Item = &'a Trajectory>,
    ) -> Self {
        let k = model.object_id_features;
        let mut seen: Vec<BTreeSet<u32>> = vec![BTreeSet::new(); k];
        for t in data {
            for s in &t.steps {
                for o in &s.objects {
                    for (f, set) in seen.iter_mut().enumerate() {
                        if let Some(&v) = o.get(f)
                            && v > 0.0
                        {
                            set.insert(v as u32);
                        }
                    }
                }
            }
        }
        let words = train
            .permute_words
            .iter()
            .filter(|&&f| f < k)
            .map(|&f| {
                let own: Vec<u32> = seen[f]
                    .iter()
                    .copied()
                    .filter(|w| (0..k).all(|g| g == f || !seen[g].contains(w)))
                    .collect();
                (f, own)
            })
            .filter(|(_, w)| w.len() >= 2)
            .collect();
        Augment {
            words,
            probability: train.permute_probability,
            reshuffle: train.reshuffle_objects,
        }
    }

    /// Whether [`Self::apply`] can change anything.
    pub fn is_active(&self) -> bool {
        self.reshuffle || (self.probability > 0.0 && !self.words.is_empty())
    }

    /// The permutable words of id feature `f` (empty when it is not permuted).
    pub fn words(&self, f: usize) -> &[u32] {
        self.words
            .iter()
            .find(|(g, _)| *g == f)
            .map_or(&[], |(_, w)| w.as_slice())
    }

    /// An augmented copy of `t`.
    pub fn apply(&self, t: &Trajectory, rng: &mut impl Rng) -> Trajectory {
        let mut t = t.clone();
        for (f, words) in &self.words {
            if !rng.random_bool(self.probability.clamp(0.0, 1.0)) {
                continue;
            }
            let mut to = words.clone();
            to.shuffle(rng);
            let map: BTreeMap<u32, u32> = words.iter().copied().zip(to).collect();
            for id in &mut t.prompt {
                if let Some(&m) = map.get(id) {
                    *id = m;
                }
            }
            for s in &mut t.steps {
                for o in &mut s.objects {
                    if let Some(v) = o.get_mut(*f)
                        && *v > 0.0
                        && let Some(&m) = map.get(&(*v as u32))
                    {
                        *v = m as f32;
                    }
                }
            }
        }
        if self.reshuffle {
            let n = t.steps.first().map_or(0, |s| s.objects.len());
            if n > 1 && t.steps.iter().all(|s| s.objects.len() == n) {
                let mut order: Vec<usize> = (0..n).collect();
                order.shuffle(rng);
                for s in &mut t.steps {
                    s.objects = order.iter().map(|&k| s.objects[k].clone()).collect();
                }
            }
        }
        t
    }
}
