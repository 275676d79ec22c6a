//! Trajectories and padded batches of them.

use serde::{Deserialize, Serialize};

use crate::PolicyError;
use crate::config::ModelConfig;

/// One decision step: the state the policy saw and the action taken.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Object tokens, each with `object_features` numbers (ids first).
    pub objects: Vec<Vec<f32>>,
    /// The proprioception token.
    pub proprio: Vec<f32>,
    /// The action's bin per dimension: what was executed, the history later steps read.
    pub action: Vec<u32>,
    /// The bins the policy should have chosen, when they differ from what was executed (an
    /// expert's label for a state a noisy or learned actor reached: DART, DAgger). Training
    /// targets are the label where there is one, else the action.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<Vec<u32>>,
}

impl Step {
    /// The training target: the label, else the action.
    pub fn target(&self) -> &[u32] {
        self.label.as_deref().unwrap_or(&self.action)
    }
}

/// A prompt and its steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Prompt token ids.
    pub prompt: Vec<u32>,
    /// Decision steps in order.
    pub steps: Vec<Step>,
}

/// The state half of a step, for inference.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// Object tokens.
    pub objects: Vec<Vec<f32>>,
    /// The proprioception token.
    pub proprio: Vec<f32>,
}

impl Trajectory {
    /// Checks every token against the model's sizes; the error names the step and field.
    pub fn validate(&self, c: &ModelConfig) -> Result<(), PolicyError> {
        let bad = |what: String| Err(PolicyError::Data(what));
        if self.prompt.is_empty() {
            return bad("empty prompt".into());
        }
        if self.prompt.len() > c.max_prompt_len {
            return bad(format!(
                "prompt of {} tokens exceeds max_prompt_len {}",
                self.prompt.len(),
                c.max_prompt_len
            ));
        }
        if let Some(&id) = self.prompt.iter().find(|&&id| id as usize >= c.vocab_size) {
            return bad(format!(
                "prompt token id {id} >= vocab_size {}",
                c.vocab_size
            ));
        }
        if self.steps.len() > c.max_steps {
            return bad(format!(
                "{} steps exceed max_steps {}",
                self.steps.len(),
                c.max_steps
            ));
        }
        for (t, s) in self.steps.iter().enumerate() {
            validate_state(&s.objects, &s.proprio, c)
                .map_err(|e| e.context(&format!("step {t}")))?;
            validate_action(&s.action, c).map_err(|e| e.context(&format!("step {t}")))?;
            if let Some(l) = &s.label {
                validate_action(l, c).map_err(|e| e.context(&format!("step {t} label")))?;
            }
        }
        Ok(())
    }
}

/// Checks one state against the model's sizes.
pub fn validate_state(
    objects: &[Vec<f32>],
    proprio: &[f32],
    c: &ModelConfig,
) -> Result<(), PolicyError> {
    let bad = |what: String| Err(PolicyError::Data(what));
    if objects.len() > c.max_objects {
        return bad(format!(
            "{} objects exceed max_objects {}",
            objects.len(),
            c.max_objects
        ));
    }
    for (i, o) in objects.iter().enumerate() {
        if o.len() != c.object_features {
            return bad(format!(
                "object {i} has {} features, the model takes {}",
                o.len(),
                c.object_features
            ));
        }
        if let Some(x) = o.iter().find(|x| !x.is_finite()) {
            return bad(format!("object {i} has a non-finite feature {x}"));
        }
        for &id in &o[..c.object_id_features] {
            if id < 0.0 || id.fract() != 0.0 || id as usize >= c.vocab_size {
                return bad(format!(
                    "object {i} has id feature {id}, not an id below vocab_size {}",
                    c.vocab_size
                ));
            }
        }
    }
    if proprio.len() != c.proprio_features {
        return bad(format!(
            "proprio has {} features, the model takes {}",
            proprio.len(),
            c.proprio_features
        ));
    }
    if let Some(x) = proprio.iter().find(|x| !x.is_finite()) {
        return bad(format!("proprio has a non-finite feature {x}"));
    }
    Ok(())
}

/// Checks one action against the model's bins.
pub fn validate_action(action: &[u32], c: &ModelConfig) -> Result<(), PolicyError> {
    if action.len() != c.action_dims() {
        return Err(PolicyError::Data(format!(
            "action has {} dimensions, the model takes {}",
            action.len(),
            c.action_dims()
        )));
    }
    for (i, (&a, &n)) in action.iter().zip(&c.action_bins).enumerate() {
        if a as usize >= n {
            return Err(PolicyError::Data(format!(
                "action dimension {i} has bin {a}, the model has {n} bins"
            )));
        }
    }
    Ok(())
}

/// A padded batch in host memory (row-major, batch first).
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// B.
    pub batch: usize,
    /// L: longest prompt.
    pub prompt_len: usize,
    /// T: most steps.
    pub steps: usize,
    /// Most object tokens in a state (M = objects + 1 with the proprioception token).
    pub objects: usize,
    /// `[B, L]` ids (0 where padded).
    pub prompt: Vec<i64>,
    /// `[B, L]`.
    pub prompt_valid: Vec<bool>,
    /// `[B, T, O, K]` object id features.
    pub object_ids: Vec<i64>,
    /// `[B, T, O, F - K]` numeric object features.
    pub object_numeric: Vec<f32>,
    /// `[B, T, O]`.
    pub object_valid: Vec<bool>,
    /// `[B, T, P]`.
    pub proprio: Vec<f32>,
    /// `[B, T, N]` bins (0 where padded): the executed actions, embedded as the history.
    pub actions: Vec<i64>,
    /// `[B, T, N]` training targets ([`Step::target`]; 0 where padded).
    pub targets: Vec<i64>,
    /// `[B, T]`.
    pub step_valid: Vec<bool>,
    /// `[R, W]` embeddings of the word ids `vocab_size..vocab_size + R` (row-major; empty:
    /// none): the fresh random words of a training batch ([`crate::augment`]), constants that
    /// stand in for untrained rows of the word table.
    pub fresh: Vec<f32>,
}

impl Batch {
    /// Pads `trajectories` into one batch after validating them.
    pub fn new(trajectories: &[&Trajectory], c: &ModelConfig) -> Result<Self, PolicyError> {
        for (i, t) in trajectories.iter().enumerate() {
            t.validate(c)
                .map_err(|e| e.context(&format!("trajectory {i}")))?;
        }
        Ok(Self::build(trajectories, c))
    }

    /// Pads without validating (the trajectories are known good).
    pub(crate) fn build(trajectories: &[&Trajectory], c: &ModelConfig) -> Self {
        let b = trajectories.len();
        let l = trajectories
            .iter()
            .map(|t| t.prompt.len())
            .max()
            .unwrap_or(0);
        let t = trajectories
            .iter()
            .map(|t| t.steps.len())
            .max()
            .unwrap_or(0);
        let o = trajectories
            .iter()
            .flat_map(|t| t.steps.iter().map(|s| s.objects.len()))
            .max()
            .unwrap_or(0);
        let (k, f, p, n) = (
            c.object_id_features,
            c.object_numeric_features(),
            c.proprio_features,
            c.action_dims(),
        );
        let mut batch = Self {
            batch: b,
            prompt_len: l,
            steps: t,
            objects: o,
            prompt: vec![0; b * l],
            prompt_valid: vec![false; b * l],
            object_ids: vec![0; b * t * o * k],
            object_numeric: vec![0.0; b * t * o * f],
            object_valid: vec![false; b * t * o],
            proprio: vec![0.0; b * t * p],
            actions: vec![0; b * t * n],
            targets: vec![0; b * t * n],
            step_valid: vec![false; b * t],
            fresh: Vec::new(),
        };
        for (bi, tr) in trajectories.iter().enumerate() {
            for (i, &id) in tr.prompt.iter().enumerate() {
                batch.prompt[bi * l + i] = i64::from(id);
                batch.prompt_valid[bi * l + i] = true;
            }
            for (ti, s) in tr.steps.iter().enumerate() {
                let st = bi * t + ti;
                batch.step_valid[st] = true;
                batch.set_state(st, &s.objects, &s.proprio, c);
                for (d, &a) in s.action.iter().enumerate() {
                    batch.actions[st * n + d] = i64::from(a);
                }
                for (d, &a) in s.target().iter().enumerate() {
                    batch.targets[st * n + d] = i64::from(a);
                }
            }
        }
        batch
    }

    /// Writes a state into step slot `st` (= b * T + t).
    pub(crate) fn set_state(
        &mut self,
        st: usize,
        objects: &[Vec<f32>],
        proprio: &[f32],
        c: &ModelConfig,
    ) {
        let (o, k, f, p) = (
            self.objects,
            c.object_id_features,
            c.object_numeric_features(),
            c.proprio_features,
        );
        for (oi, feat) in objects.iter().enumerate() {
            let slot = st * o + oi;
            self.object_valid[slot] = true;
            for (dst, &id) in self.object_ids[slot * k..(slot + 1) * k]
                .iter_mut()
                .zip(feat)
            {
                *dst = id as i64;
            }
            self.object_numeric[slot * f..(slot + 1) * f].copy_from_slice(&feat[k..]);
        }
        self.proprio[st * p..(st + 1) * p].copy_from_slice(proprio);
    }

    /// A batch of `b` trajectories with `t` steps of `o` objects, everything invalid/zero and
    /// no prompt ([`Self::set_prompts`] adds one; used by inference to feed one step at a
    /// time).
    pub(crate) fn empty(b: usize, t: usize, o: usize, c: &ModelConfig) -> Self {
        let (k, f, p, n) = (
            c.object_id_features,
            c.object_numeric_features(),
            c.proprio_features,
            c.action_dims(),
        );
        Self {
            batch: b,
            prompt_len: 0,
            steps: t,
            objects: o,
            prompt: Vec::new(),
            prompt_valid: Vec::new(),
            object_ids: vec![0; b * t * o * k],
            object_numeric: vec![0.0; b * t * o * f],
            object_valid: vec![false; b * t * o],
            proprio: vec![0.0; b * t * p],
            actions: vec![0; b * t * n],
            targets: vec![0; b * t * n],
            step_valid: vec![true; b * t],
            fresh: Vec::new(),
        }
    }

    /// Sets the prompts, one per episode (padded to the longest), as [`Batch::new`] does.
    pub(crate) fn set_prompts(&mut self, prompts: &[Vec<u32>]) {
        let b = self.batch;
        let l = prompts.iter().map(Vec::len).max().unwrap_or(0);
        self.prompt_len = l;
        self.prompt = vec![0; b * l];
        self.prompt_valid = vec![false; b * l];
        for (bi, p) in prompts.iter().enumerate().take(b) {
            for (i, &id) in p.iter().enumerate() {
                self.prompt[bi * l + i] = i64::from(id);
                self.prompt_valid[bi * l + i] = true;
            }
        }
    }

    /// Number of real (unpadded) steps.
    pub fn valid_steps(&self) -> usize {
        self.step_valid.iter().filter(|&&v| v).count()
    }

    /// Number of real tokens in the decoding sequence (prompt, states, queries, actions).
    pub fn tokens(&self, c: &ModelConfig) -> usize {
        let n = c.action_dims();
        let q = if c.decoding == crate::config::Decoding::Queries {
            n
        } else {
            0
        };
        self.prompt_valid.iter().filter(|&&v| v).count()
            + self.object_valid.iter().filter(|&&v| v).count()
            + self.valid_steps() * (1 + q + n)
    }
}
