//! A trained Astra checkpoint as a [`Policy`] of the episode runner.
//!
//! Each decision turns the observation into the tokens the dataset stores
//! ([`crate::dataset::object_tokens`], [`crate::dataset::proprio`]), feeds them to a KV-cached
//! [`astra_policy::Session`] (only the new segments are computed), and turns the predicted bins
//! back into a keypose with the suite's [`ActionSpace`] (every bin at its centre, or the
//! position dimensions between two bins: [`astra_policy::config::Readout`]).

use std::path::Path;
use std::sync::Arc;

use astra_policy::{Astra, Engine, PolicyError, Session, State};

use crate::action::{ActionSpace, Bins, Keypose};
use crate::catalogue::Catalogue;
use crate::dataset::{object_tokens, proprio};
use crate::episode::{Observation, Policy, StepRecord};
use crate::language::Tokenizer;

/// Astra acting through the runner.
pub struct AstraPolicy {
    model: Astra,
    /// The weights packed for inference, shared by every [`Self::fresh`] copy.
    engine: Arc<Engine>,
    vocab: Tokenizer,
    /// The shapes behind the `grasp_yaw`, `grasp_z` and `bottom_z` features.
    catalogue: Catalogue,
    space: ActionSpace,
    session: Result<Session, String>,
}

impl AstraPolicy {
    /// Wraps a loaded model; `vocab` must be the one its training data was tokenised with,
    /// `catalogue` the suite's (object shapes, for the `grasp_yaw`, `grasp_z` and `bottom_z`
    /// features). A model trained on an older layout
    /// ([`crate::dataset::OLDER_OBJECT_FEATURES`]: 11 or 12 object features) gets the first
    /// 11 or 12 features of each object token.
    pub fn new(
        model: Astra,
        vocab: Tokenizer,
        catalogue: Catalogue,
        space: ActionSpace,
    ) -> Result<Self, PolicyError> {
        let bins: Vec<usize> = space.bins().to_vec();
        if bins != model.config().action_bins {
            return Err(PolicyError::Config(format!(
                "the model's action bins {:?} differ from the action space's {bins:?}",
                model.config().action_bins
            )));
        }
        let c = model.config();
        let objects = crate::dataset::OBJECT_FEATURES.len();
        let older = crate::dataset::OLDER_OBJECT_FEATURES;
        for (what, have, want, accepted) in [
            (
                "object features",
                c.object_features,
                format!("{objects} (or an older {older:?})"),
                c.object_features == objects || older.contains(&c.object_features),
            ),
            (
                "proprioception features",
                c.proprio_features,
                crate::dataset::PROPRIO_FEATURES.len().to_string(),
                c.proprio_features == crate::dataset::PROPRIO_FEATURES.len(),
            ),
        ] {
            if !accepted {
                return Err(PolicyError::Config(format!(
                    "the model takes {have} {what}, the runner's observations have {want}"
                )));
            }
        }
        if vocab.len() > model.config().vocab_size {
            return Err(PolicyError::Config(format!(
                "the vocabulary has {} words, the model {}",
                vocab.len(),
                model.config().vocab_size
            )));
        }
        Ok(Self {
            engine: Arc::new(Engine::new(&model)),
            model,
            vocab,
            catalogue,
            space,
            session: Err("reset was not called".into()),
        })
    }

    /// Loads a checkpoint folder ([`astra_policy::checkpoint`]): its weights, configuration
    /// and `vocab.txt` (the vocabulary it was trained with, which tokenises the prompts; a
    /// checkpoint without one is an error), checked against the suite's vocabulary `vocab`.
    pub fn load(
        dir: &Path,
        vocab: Tokenizer,
        catalogue: Catalogue,
        space: ActionSpace,
    ) -> Result<Self, PolicyError> {
        let (model, _) = astra_policy::checkpoint::load(dir, &astra_policy::device())?;
        // Required (a named error when missing), then read as the tokenizer, whose errors
        // cite the file's own lines.
        astra_policy::Vocabulary::read(dir)?;
        let file = dir.join(astra_policy::vocab::FILE);
        let own = Tokenizer::from_file(&file)
            .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", file.display())))?;
        check_vocabulary(&own, &vocab, &file.display().to_string())?;
        Self::new(model, own, catalogue, space)
    }

    /// The checkpoint built into the binary ([`astra_policy::builtin`]), checked against the
    /// suite's vocabulary `vocab` and action space like any other.
    pub fn builtin(
        vocab: Tokenizer,
        catalogue: Catalogue,
        space: ActionSpace,
    ) -> Result<Self, PolicyError> {
        let (model, _) = astra_policy::builtin::load(&astra_policy::device())?;
        let source = format!("built-in {}", astra_policy::builtin::NAME);
        let own = Tokenizer::from_text(astra_policy::builtin::VOCAB, format!("{source}/vocab.txt"))
            .map_err(|e| PolicyError::Checkpoint(format!("{source}: {e}")))?;
        check_vocabulary(&own, &vocab, &source)?;
        Self::new(model, own, catalogue, space)
    }

    /// A new policy sharing this one's weights, with no episode started (for parallel
    /// episodes: one per episode).
    pub fn fresh(&self) -> Self {
        Self {
            model: self.model.clone(),
            engine: Arc::clone(&self.engine),
            vocab: self.vocab.clone(),
            catalogue: self.catalogue.clone(),
            space: self.space.clone(),
            session: Err("reset was not called".into()),
        }
    }

    /// The model.
    pub fn model(&self) -> &Astra {
        &self.model
    }

    fn state(&self, obs: &Observation) -> State {
        State {
            objects: object_tokens(obs, &self.vocab, &self.catalogue)
                .into_iter()
                .map(|o| {
                    o.into_iter()
                        .take(self.model.config().object_features)
                        .map(|x| x as f32)
                        .collect()
                })
                .collect(),
            proprio: proprio(obs).into_iter().map(|x| x as f32).collect(),
        }
    }
}

/// The checkpoint's vocabulary must hold every word of the suite's (`needed`): a word it
/// lacks would read as `<unk>`, so a prompt or object it was never trained on is refused
/// before any episode starts, naming the words on both sides.
fn check_vocabulary(own: &Tokenizer, needed: &Tokenizer, source: &str) -> Result<(), PolicyError> {
    let missing: Vec<&str> = needed
        .words()
        .iter()
        .filter(|w| own.id(w).is_none())
        .map(String::as_str)
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    Err(PolicyError::Config(format!(
        "{source}: the checkpoint's vocabulary ({} words) lacks {} word(s) of the suite's ({} words): {}",
        own.len(),
        missing.len(),
        needed.len(),
        missing.join(", ")
    )))
}

impl Policy for AstraPolicy {
    fn reset(&mut self, prompt: &str, _observation: &Observation) {
        let tokens = self.vocab.encode(prompt);
        self.session = Session::start(&self.engine, &[tokens]).map_err(|e| e.to_string());
    }

    fn act(
        &mut self,
        _history: &[StepRecord],
        observation: &Observation,
    ) -> Result<Keypose, String> {
        let state = self.state(observation);
        let session = self.session.as_mut().map_err(|e| e.clone())?;
        let decision = session.act(&[state]).map_err(|e| e.to_string())?;
        let chosen = decision.actions.first().ok_or("no decision")?;
        let logits = decision.logits.first().ok_or("no decision")?;
        let mut bins: Bins = [0; crate::ACTION_DIMS];
        for (b, &a) in bins.iter_mut().zip(chosen) {
            *b = a as usize;
        }
        let mut values = self.space.values(&bins).map_err(|e| e.to_string())?;
        // The position dimensions as the checkpoint reads them (a bin's centre by default).
        let readout = self.model.config().readout;
        let counts = self.space.bins();
        for d in 0..3 {
            let (lo, hi) = (self.space.lo[d], self.space.hi[d]);
            let at = readout.position(&logits[d], counts[d], bins[d]);
            values[d] = lo + (at + 0.5) * (hi - lo) / counts[d] as f64;
        }
        Ok(Keypose::from_values(&values))
    }

    fn executed_instead(&mut self, keypose: &Keypose) -> Result<(), String> {
        let bins = self.space.discretise(keypose).map_err(|e| e.to_string())?;
        let session = self.session.as_mut().map_err(|e| e.clone())?;
        session
            .replace_last_actions(&[bins.iter().map(|&b| b as u32).collect()])
            .map_err(|e| e.to_string())
    }
}
