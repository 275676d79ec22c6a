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
//! - **Fresh words** ([`crate::TrainConfig::fresh_words`]). A word the prompt names at one of
//!   these features (the target's or the container's kind or colour) is, with
//!   [`crate::TrainConfig::fresh_probability`], replaced everywhere in the trajectory (prompt
//!   and every object token that carries it) by a word id past the vocabulary whose embedding
//!   is a fresh random vector, drawn for that batch like an untrained row of the word table
//!   ([`crate::Batch::fresh`]). Which object the prompt names is unchanged, but the word means
//!   nothing the policy could have learned: it can only find the object whose word is the
//!   prompt's. With [`crate::TrainConfig::fresh_unnamed`], every word of those features that no
//!   training prompt names (colours and kinds seen only on distractors) is always fresh, so
//!   its row never trains: an evaluation prompt that names it then names a word as new as
//!   the fresh ones, not one the policy learned never to pick. With
//!   [`crate::TrainConfig::fresh_distractor_probability`], a word the objects carry but the
//!   prompt does not name is fresh too, with that probability (its own vector): otherwise every
//!   fresh word in training marks the target or the container, and the policy can learn to go
//!   for the unfamiliar word, which the evaluation's distractors (drawn from the whole
//!   catalogue) carry as well. With [`crate::TrainConfig::fresh_all_probability`], every word
//!   the prompt names at those features is fresh at once in that share of the trajectories:
//!   a task of only unseen words.

use std::collections::{BTreeMap, BTreeSet};

use rand::Rng;
use rand::seq::SliceRandom;

use crate::batch::Trajectory;
use crate::config::{ModelConfig, TrainConfig};
use crate::init::{INIT_STD, rand_distr_lite::normal};

/// The augmentation of a training run: the permutable words per feature, from the training data.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Augment {
    /// `(feature, words)`: the word ids permuted among themselves at that id feature.
    words: Vec<(usize, Vec<u32>)>,
    probability: f64,
    reshuffle: bool,
    /// The id features of the fresh words.
    fresh: Vec<usize>,
    fresh_probability: f64,
    /// The chance per trajectory that every prompt word at the fresh features is fresh.
    all_probability: f64,
    /// The chance of a fresh word for each word at the fresh features that the objects carry
    /// but the prompt does not name.
    distractor_probability: f64,
    /// Words at the fresh features that no training prompt names: always fresh.
    unnamed: BTreeSet<u32>,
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
        let mut named: BTreeSet<u32> = BTreeSet::new();
        for t in data {
            named.extend(t.prompt.iter().copied());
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
        let fresh: Vec<usize> = train
            .fresh_words
            .iter()
            .copied()
            .filter(|&f| f < k)
            .collect();
        let unnamed = if train.fresh_unnamed {
            fresh
                .iter()
                .flat_map(|&f| seen[f].iter().copied())
                .filter(|w| !named.contains(w))
                .collect()
        } else {
            BTreeSet::new()
        };
        Augment {
            words,
            probability: train.permute_probability,
            reshuffle: train.reshuffle_objects,
            fresh,
            fresh_probability: train.fresh_probability,
            all_probability: train.fresh_all_probability,
            distractor_probability: train.fresh_distractor_probability,
            unnamed,
        }
    }

    /// Whether [`Self::apply`] can change anything.
    pub fn is_active(&self) -> bool {
        self.reshuffle || (self.probability > 0.0 && !self.words.is_empty())
    }

    /// Whether [`Self::apply_batch`] draws fresh words.
    pub fn draws_fresh(&self) -> bool {
        !self.unnamed.is_empty()
            || ((self.fresh_probability > 0.0
                || self.distractor_probability > 0.0
                || self.all_probability > 0.0)
                && !self.fresh.is_empty())
    }

    /// The words no training prompt names, always fresh (empty without `fresh_unnamed`).
    pub fn unnamed(&self) -> &BTreeSet<u32> {
        &self.unnamed
    }

    /// The augmented copies of a batch's trajectories ([`Self::apply`], then the fresh words)
    /// and the embeddings of their fresh words ([`crate::Batch::fresh`], `width` per row): the
    /// `j`-th fresh word of the batch has the id `vocab_size + j`, each word of a trajectory
    /// its own, the same in its prompt and at every step.
    pub fn apply_batch(
        &self,
        trajectories: &[&Trajectory],
        model: &ModelConfig,
        rng: &mut impl Rng,
    ) -> (Vec<Trajectory>, Vec<f32>) {
        let (k, w) = (model.object_id_features, model.width);
        let mut fresh: Vec<f32> = Vec::new();
        let mut rows = 0usize;
        let out = trajectories
            .iter()
            .map(|t| {
                let mut t = if self.is_active() {
                    self.apply(t, rng)
                } else {
                    (*t).clone()
                };
                if !self.draws_fresh() {
                    return t;
                }
                // The words at the fresh features of this trajectory's objects.
                let mut present: BTreeSet<u32> = BTreeSet::new();
                for s in &t.steps {
                    for o in &s.objects {
                        for &f in &self.fresh {
                            if let Some(&v) = o.get(f)
                                && v > 0.0
                            {
                                present.insert(v as u32);
                            }
                        }
                    }
                }
                let mut map: BTreeMap<u32, u32> = BTreeMap::new();
                let mut prompt_words: Vec<u32> = Vec::new();
                for &id in &t.prompt {
                    if present.contains(&id) && !prompt_words.contains(&id) {
                        prompt_words.push(id);
                    }
                }
                let p = self.fresh_probability.clamp(0.0, 1.0);
                for &id in &prompt_words {
                    if rng.random_bool(p) {
                        map.insert(id, 0);
                    }
                }
                // Now and then all of them at once: a task of only unseen words. (Drawn only
                // when asked for, so that other configurations keep their streams.)
                let pa = self.all_probability.clamp(0.0, 1.0);
                if pa > 0.0 && rng.random_bool(pa) {
                    for &id in &prompt_words {
                        map.insert(id, 0);
                    }
                }
                // Unfamiliar words on the objects the prompt does not name, so that a word the
                // policy never learned does not mark the target.
                let pd = self.distractor_probability.clamp(0.0, 1.0);
                if pd > 0.0 {
                    for &id in present.difference(&self.unnamed) {
                        if !prompt_words.contains(&id) && rng.random_bool(pd) {
                            map.insert(id, 0);
                        }
                    }
                }
                for &id in present.intersection(&self.unnamed) {
                    map.insert(id, 0);
                }
                for to in map.values_mut() {
                    *to = (model.vocab_size + rows) as u32;
                    rows += 1;
                    fresh.extend((0..w).map(|_| (INIT_STD * normal(rng)) as f32));
                }
                rename(&mut t, &map, 0..k);
                t
            })
            .collect();
        (out, fresh)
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
            rename(&mut t, &map, *f..*f + 1);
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

/// Renames the words of `map` in `t`'s prompt and at the object id features `features` of
/// every step.
fn rename(t: &mut Trajectory, map: &BTreeMap<u32, u32>, features: std::ops::Range<usize>) {
    for id in &mut t.prompt {
        if let Some(&m) = map.get(id) {
            *id = m;
        }
    }
    for s in &mut t.steps {
        for o in &mut s.objects {
            for v in o.iter_mut().take(features.end).skip(features.start) {
                if *v > 0.0
                    && let Some(&m) = map.get(&(*v as u32))
                {
                    *v = m as f32;
                }
            }
        }
    }
}
