//! Model and training configuration: serde structs read from TOML (or JSON) files.
//!
//! The paper's sizes are files in `policy/configs/`: `astra-19m.toml` (6 layers, 8 heads,
//! width 512), `astra-38m.toml` (12 layers, 16 heads, 512) and `tiny.toml` for tests. The
//! baselines of the paper's ablation are the same files with one flag changed
//! ([`Attention::Causal`], [`Decoding::Autoregressive`], or both for a Gato-like model).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::PolicyError;

/// Which attention matrix the transformer uses (astra-paper.tex §3.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Attention {
    /// Causal between segments, bidirectional inside every segment (the prompt too).
    Trajectory,
    /// Plain causal (lower-triangular) attention over the token sequence: the baseline.
    Causal,
}

/// How an action segment is decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decoding {
    /// N learnable action queries after each state segment; all dimensions from one pass.
    Queries,
    /// Token-level autoregressive decoding: dimension `i` is predicted from the token before
    /// it (the proprioception token for the first, action token `i-1` for the others); N passes
    /// at inference. Inside an action segment attention is then causal (under trajectory
    /// attention too): a token that predicts the next dimension must not see it.
    Autoregressive,
}

/// How the runner reads a position dimension's predicted distribution as a value
/// ([`ModelConfig::readout`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Readout {
    /// The most probable bin's centre.
    #[default]
    Centre,
    /// Between the most probable bin `k` and the likelier of its two neighbours `j`, in
    /// proportion to their probabilities: `k + (j − k)·p_j / (p_k + p_j)` in bins (a bin's
    /// centre at its index). The copy heads put a copied value's mass on the two bins around
    /// it with its interpolation weights ([`FeatureBins::interpolate`]): this reads that value
    /// back, where the centre of the bin it falls in is up to half a bin off.
    Interpolated,
}

impl Readout {
    /// The position read from a dimension's `logits` (its first `bins` entries; any beyond
    /// are masked slots of a shared classifier) with `chosen` the most probable bin, in bins:
    /// `chosen` itself for [`Readout::Centre`], and for a distribution whose logits are not
    /// finite.
    ///
    /// ```
    /// use astra_policy::config::Readout;
    /// // Bins 3 and 4 at probabilities 0.3 and 0.1 (the rest below): 3 + 0.1 / 0.4.
    /// let l = [0.01f32, 0.02, 0.05, 0.3, 0.1, 0.02].map(f32::ln);
    /// assert_eq!(Readout::Centre.position(&l, 6, 3), 3.0);
    /// assert!((Readout::Interpolated.position(&l, 6, 3) - 3.25).abs() < 1e-6);
    /// ```
    pub fn position(self, logits: &[f32], bins: usize, chosen: usize) -> f64 {
        let k = chosen as f64;
        let bins = bins.min(logits.len());
        if self == Readout::Centre || chosen >= bins || !logits[chosen].is_finite() {
            return k;
        }
        let neighbour = |j: Option<usize>| {
            j.filter(|&j| j < bins && logits[j].is_finite())
                .map(|j| (j, logits[j]))
        };
        let (j, lj) = match (
            neighbour(chosen.checked_sub(1)),
            neighbour(Some(chosen + 1)),
        ) {
            (Some(a), Some(b)) => {
                if b.1 > a.1 {
                    b
                } else {
                    a
                }
            }
            (Some(a), None) | (None, Some(a)) => a,
            (None, None) => return k,
        };
        // p_j / (p_k + p_j) = σ(l_j − l_k), in f64.
        let w = 1.0 / (1.0 + (f64::from(logits[chosen]) - f64::from(lj)).exp());
        k + (j as f64 - k) * w
    }
}

/// The model: sizes, token layout and the two switches of the ablation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Transformer blocks.
    pub layers: usize,
    /// Attention heads (must divide `width`).
    pub heads: usize,
    /// Embedding width.
    pub width: usize,
    /// Hidden width of the MLP as a multiple of `width`.
    #[serde(default = "default_mlp_ratio")]
    pub mlp_ratio: usize,
    /// Dropout probability (attention weights, residual branches, embeddings).
    #[serde(default = "default_dropout")]
    pub dropout: f64,
    /// Vocabulary size (prompt words; object ids index the same table).
    pub vocab_size: usize,
    /// Longest prompt in tokens.
    #[serde(default = "default_max_prompt")]
    pub max_prompt_len: usize,
    /// Most object tokens in a state segment (the proprioception token comes on top).
    #[serde(default = "default_max_objects")]
    pub max_objects: usize,
    /// Longest history in decision steps.
    #[serde(default = "default_max_steps")]
    pub max_steps: usize,
    /// Features of an object token. The first `object_id_features` are vocabulary ids
    /// (kind, colour, size words) and go through the word embedding; the rest are numbers.
    pub object_features: usize,
    /// How many of the leading object features are vocabulary ids.
    #[serde(default)]
    pub object_id_features: usize,
    /// Indices of the object features that hold its position (jittered by CDL's state
    /// augmentation).
    #[serde(default)]
    pub object_position_features: Vec<usize>,
    /// Fourier features of the object positions: with `k > 0`, each position feature `x` also
    /// enters the object embedding as `sin(2^j π x)` and `cos(2^j π x)` for `j < k`, so a small
    /// network can tell positions a bin apart (0: the raw numbers only).
    #[serde(default)]
    pub position_frequencies: usize,
    /// Features of the proprioception token.
    pub proprio_features: usize,
    /// Bins per action dimension (N = the number of entries).
    pub action_bins: Vec<usize>,
    /// Trajectory (Astra) or causal attention.
    #[serde(default = "default_attention")]
    pub attention: Attention,
    /// Action queries (Astra) or token-level autoregressive decoding.
    #[serde(default = "default_decoding")]
    pub decoding: Decoding,
    /// Width of the CDL trajectory embedding `f(τ)`.
    #[serde(default = "default_cdl_dim")]
    pub cdl_dim: usize,
    /// Numeric object features that also index the action table: each listed feature (an
    /// index into the whole object token, like `object_position_features`) is mapped onto the
    /// bins of action dimension `dim` over `[lo, hi)` and embeds as the linear interpolation
    /// of the two nearest bins' rows of the action table (the table previous actions are
    /// embedded with). An object at `x` then carries the very vector a keypose at `x`
    /// carries, so "go to the target" is a copy (see [`Self::tie_heads`]).
    #[serde(default)]
    pub object_bins: Vec<FeatureBins>,
    /// The same for proprioception features (the TCP position).
    #[serde(default)]
    pub proprio_bins: Vec<FeatureBins>,
    /// Adds the action table's rows of each dimension to that dimension's classifier
    /// (`logits_d = head_d(h) + h·E_dᵀ`): a query output that copied the target's binned
    /// embedding scores its bin highest.
    #[serde(default)]
    pub tie_heads: bool,
    /// A pointer over the object tokens beside each classifier (a pointer-generator head,
    /// [`crate::model::CopyHead`]): for every action dimension that [`Self::object_bins`]
    /// maps features onto, the query's output points at one (object, feature) pair of its
    /// step's state, and the dimension's distribution becomes
    /// `(1 − λ)·softmax(logits) + λ·Σ p(o, f)·bins(o, f)`, with `bins(o, f)` the two-bin
    /// interpolation of the feature's value and the gate `λ` learned from the query's output.
    /// A keypose at the target's height is then a choice of the target, whatever bin its
    /// height falls in, seen in training or not. Under either decoding: autoregressively, the
    /// output that predicts a dimension (the state's last token for the first, the previous
    /// dimension's action token after it) is its pointer's query.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub copy_heads: bool,
    /// Object features (indices into the whole token, as in [`Self::object_bins`]) that the
    /// copy heads do not point at although they are binned: a feature that the training data
    /// cannot tell apart from another one of the same dimension (an object's centre height
    /// from its grasp height, when every training object is small) would leave the pointer's
    /// choice between them to chance on the objects where they differ.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub copy_exclude: Vec<usize>,
    /// Marks on every object token which of its words the prompt names: for each id feature
    /// `f` (kind, colour, size) whose word the episode's prompt contains, a learned row
    /// `m_f` is added to the token's embedding ([`crate::model::Astra::mentions`]). Whether
    /// two words are the same is then an input, not a match the attention must learn between
    /// two vectors: an unseen word (an untrained row of the word table) marks the object that
    /// carries it as well as a seen one does. The rows start at zero, so a model warm-started
    /// with them added begins as the one it came from.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub word_mentions: bool,
    /// Where the prompt names an object's word, too ([`Self::word_mentions`] marks only that it
    /// does): each mention also adds a learned row `P_p` of the prompt position `p` of the
    /// word's first occurrence ([`crate::model::Astra::mention_positions`]). A mention is per
    /// prompt, so without it "the white ball into the blue bin" marks a blue ball (its kind
    /// named for the target, its colour for the container) exactly as the white one: every
    /// wrong object of the 3-hour recipe's checkpoint on the evaluation seeds was such a
    /// distractor (BENCHMARKS.md). With the position, the target's words (early in every
    /// template) tell apart from the container's. The rows start at zero, like the mentions'.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub mention_positions: bool,
    /// How the runner reads the position dimensions (x, y, z) of a decision: the most
    /// probable bin's centre (the default) or [`Readout::Interpolated`]. It owns no
    /// parameters: a checkpoint's weights read either way.
    #[serde(default, skip_serializing_if = "is_centre")]
    pub readout: Readout,
}

fn is_centre(r: &Readout) -> bool {
    *r == Readout::Centre
}

/// A numeric feature mapped onto the bins of an action dimension ([`ModelConfig::object_bins`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureBins {
    /// Index of the feature in its token.
    pub feature: usize,
    /// The action dimension whose bins it is measured in.
    pub dim: usize,
    /// Lower end of the dimension's range (bin 0 starts here).
    pub lo: f64,
    /// Upper end (the last bin ends here).
    pub hi: f64,
    /// The range wraps around (an angle over a full turn): beyond the last bin's centre the
    /// weight passes to bin 0, and values outside the range are taken modulo its length.
    #[serde(default)]
    pub circular: bool,
}

impl FeatureBins {
    /// The two bins around `x` (in the dimension's own numbering) and the weight of the
    /// second: bin centres sit at `lo + (i + ½)·(hi − lo)/n`, and outside the first and last
    /// centre the nearest bin takes all the weight (a [`Self::circular`] range wraps instead).
    ///
    /// ```
    /// use astra_policy::config::FeatureBins;
    /// let f = FeatureBins { feature: 0, dim: 0, lo: 0.0, hi: 1.0, circular: false };
    /// assert_eq!(f.interpolate(0.25, 10), (2, 3, 0.0)); // bin 2's centre
    /// let (a, b, w) = f.interpolate(0.30, 10);
    /// assert_eq!((a, b), (2, 3));
    /// assert!((w - 0.5).abs() < 1e-9);
    /// assert_eq!(f.interpolate(-5.0, 10), (0, 0, 0.0));
    /// assert_eq!(f.interpolate(5.0, 10), (9, 9, 0.0));
    /// // An angle: past the last centre it blends into bin 0, and it wraps.
    /// let yaw = FeatureBins { circular: true, ..f };
    /// let (a, b, w) = yaw.interpolate(1.0, 10);
    /// assert_eq!((a, b), (9, 0));
    /// assert!((w - 0.5).abs() < 1e-9);
    /// assert_eq!(yaw.interpolate(1.25, 10), (2, 3, 0.0)); // 0.25 + one turn
    /// let (a, b, w) = yaw.interpolate(0.97, 10); // past bin 9's centre (0.95)
    /// assert_eq!((a, b), (9, 0));
    /// assert!((w - 0.2).abs() < 1e-9);
    /// let (a, b, w) = yaw.interpolate(-0.02, 10); // 0.98, before bin 0's centre (0.05)
    /// assert_eq!((a, b), (9, 0));
    /// assert!((w - 0.3).abs() < 1e-9);
    /// ```
    pub fn interpolate(&self, x: f64, bins: usize) -> (usize, usize, f64) {
        let mut u = (x - self.lo) / (self.hi - self.lo) * bins as f64 - 0.5;
        let last = bins.saturating_sub(1);
        if self.circular && u.is_finite() && bins > 0 {
            // Into [-½, n - ½): between the last centre and the first one (across the wrap)
            // the two are interpolated.
            u = (u + 0.5).rem_euclid(bins as f64) - 0.5;
            if u < 0.0 {
                return (last, 0, u + 1.0);
            }
            if u >= last as f64 {
                return (last, 0, u - last as f64);
            }
        }
        if !u.is_finite() || u <= 0.0 {
            return (0, 0, 0.0);
        }
        if u >= last as f64 {
            return (last, last, 0.0);
        }
        let k = u.floor() as usize;
        (k, k + 1, u - k as f64)
    }
}

fn default_mlp_ratio() -> usize {
    4
}
fn default_dropout() -> f64 {
    0.1
}
fn default_max_prompt() -> usize {
    32
}
fn default_max_objects() -> usize {
    12
}
fn default_max_steps() -> usize {
    32
}
fn default_attention() -> Attention {
    Attention::Trajectory
}
fn default_decoding() -> Decoding {
    Decoding::Queries
}
fn default_cdl_dim() -> usize {
    128
}

impl ModelConfig {
    /// Forward passes over the model per decision with the KV cache
    /// ([`crate::infer::Session::act`]): 1 with action queries (every dimension from one
    /// pass), one per action dimension autoregressively.
    pub fn passes_per_decision(&self) -> usize {
        match self.decoding {
            Decoding::Queries => 1,
            Decoding::Autoregressive => self.action_bins.len(),
        }
    }

    /// Whether a model of `other` has this one's parameters and can start from its weights:
    /// the configurations are the same but for the binned input maps ([`Self::object_bins`],
    /// [`Self::proprio_bins`]), which add rows of the action table to a token's embedding and
    /// own no parameters, for the features the copy heads skip ([`Self::copy_exclude`]) and
    /// for the [`Self::readout`]. A warm start across such a change re-maps the inputs of trained
    /// weights (e.g. one feature no longer binned) and lets the training adapt them.
    pub fn same_parameters(&self, other: &Self) -> bool {
        let strip = |c: &Self| Self {
            object_bins: Vec::new(),
            proprio_bins: Vec::new(),
            copy_exclude: Vec::new(),
            readout: Readout::Centre,
            ..c.clone()
        };
        strip(self) == strip(other)
    }

    /// The parameters a model of `self` adds to one of `other` when it starts from its
    /// weights, as the prefixes of their names in a checkpoint (`copy.` for the copy heads,
    /// which start from their seeded initialisation with the gate nearly closed; `mention` for
    /// [`Self::word_mentions`], which start at zero), or `None` when it cannot start from
    /// them: the configurations differ in more than [`Self::same_parameters`] allows and the
    /// parts `self` adds. Empty: the same parameters.
    pub fn added_parameters(&self, other: &Self) -> Option<Vec<&'static str>> {
        let mut base = self.clone();
        let mut added = Vec::new();
        if self.copy_heads && !other.copy_heads {
            base.copy_heads = false;
            added.push("copy.");
        }
        if self.word_mentions && !other.word_mentions {
            base.word_mentions = false;
            added.push("mention");
        }
        if self.mention_positions && !other.mention_positions {
            base.mention_positions = false;
            added.push("mention_position");
        }
        base.same_parameters(other).then_some(added)
    }

    /// The indices into [`Self::object_bins`] of the features a copy head of action
    /// dimension `dim` points at, in order (empty without [`Self::copy_heads`]; the rows of
    /// [`crate::model::CopyHead`]'s feature table they use).
    pub fn copy_rows(&self, dim: usize) -> Vec<usize> {
        if !self.copy_heads {
            return Vec::new();
        }
        (0..self.object_bins.len())
            .filter(|&i| {
                let f = &self.object_bins[i];
                f.dim == dim && !self.copy_exclude.contains(&f.feature)
            })
            .collect()
    }

    /// N: the number of action dimensions.
    pub fn action_dims(&self) -> usize {
        self.action_bins.len()
    }

    /// Number of numeric (non-id) object features.
    pub fn object_numeric_features(&self) -> usize {
        self.object_features - self.object_id_features
    }

    /// Width of the numeric object input after the Fourier features.
    pub fn object_input_width(&self) -> usize {
        self.object_numeric_features()
            + 2 * self.position_frequencies * self.object_position_features.len()
    }

    /// A lower bound on the model's parameter count: the attention and MLP matrices of its
    /// layers, its word table and its proprioception projection (what a checkpoint's weights
    /// file must at least hold).
    pub fn min_parameters(&self) -> u64 {
        let (l, w, r, v, p) = (
            self.layers as u64,
            self.width as u64,
            self.mlp_ratio as u64,
            self.vocab_size as u64,
            self.proprio_features as u64,
        );
        l.saturating_mul(w.saturating_mul(w))
            .saturating_mul(4u64.saturating_add(r.saturating_mul(2)))
            .saturating_add(v.saturating_add(p).saturating_mul(w))
    }

    /// Checks sizes and indices; the error names the field.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |field: &str, why: String| Err(PolicyError::Config(format!("{field}: {why}")));
        if self.layers == 0 {
            return bad("layers", "must be at least 1".into());
        }
        if self.heads == 0 || !self.width.is_multiple_of(self.heads) {
            return bad(
                "heads",
                format!("{} heads do not divide width {}", self.heads, self.width),
            );
        }
        if self.mlp_ratio == 0 {
            return bad("mlp_ratio", "must be at least 1".into());
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout", format!("{} is not in [0, 1)", self.dropout));
        }
        if self.vocab_size == 0 {
            return bad("vocab_size", "must be at least 1".into());
        }
        for (f, v) in [
            ("max_prompt_len", self.max_prompt_len),
            ("max_objects", self.max_objects),
            ("max_steps", self.max_steps),
            ("proprio_features", self.proprio_features),
            ("cdl_dim", self.cdl_dim),
        ] {
            if v == 0 {
                return bad(f, "must be at least 1".into());
            }
        }
        if self.object_id_features > self.object_features {
            return bad(
                "object_id_features",
                format!(
                    "{} > object_features {}",
                    self.object_id_features, self.object_features
                ),
            );
        }
        if let Some(i) = self
            .object_position_features
            .iter()
            .find(|&&i| i < self.object_id_features || i >= self.object_features)
        {
            return bad(
                "object_position_features",
                format!("index {i} is not a numeric object feature"),
            );
        }
        if self.position_frequencies > 16 {
            return bad(
                "position_frequencies",
                format!("{} is more than 16", self.position_frequencies),
            );
        }
        if self.action_bins.is_empty() {
            return bad("action_bins", "needs at least one dimension".into());
        }
        // Sizes no machine trains: a mistyped number must not become a request for terabytes.
        for (f, v, max) in [
            ("layers", self.layers, 1 << 10),
            ("width", self.width, 1 << 16),
            ("mlp_ratio", self.mlp_ratio, 64),
            ("vocab_size", self.vocab_size, 1 << 24),
            ("max_prompt_len", self.max_prompt_len, 1 << 16),
            ("max_objects", self.max_objects, 1 << 12),
            ("max_steps", self.max_steps, 1 << 16),
            ("object_features", self.object_features, 1 << 12),
            ("proprio_features", self.proprio_features, 1 << 12),
            ("cdl_dim", self.cdl_dim, 1 << 16),
        ] {
            if v > max {
                return bad(f, format!("{v} is more than {max}"));
            }
        }
        if let Some(b) = self.action_bins.iter().find(|&&b| b > 1 << 20) {
            return bad("action_bins", format!("{b} bins are more than {}", 1 << 20));
        }
        if self.min_parameters() > MAX_PARAMETERS {
            return bad(
                "width",
                format!(
                    "the model would have at least {} parameters, more than {MAX_PARAMETERS}",
                    self.min_parameters()
                ),
            );
        }
        if self.action_bins.contains(&0) {
            return bad(
                "action_bins",
                "every dimension needs at least one bin".into(),
            );
        }
        for (field, list, lo_idx, width) in [
            (
                "object_bins",
                &self.object_bins,
                self.object_id_features,
                self.object_features,
            ),
            ("proprio_bins", &self.proprio_bins, 0, self.proprio_features),
        ] {
            for (i, f) in list.iter().enumerate() {
                if f.feature < lo_idx || f.feature >= width {
                    return bad(
                        &format!("{field}[{i}].feature"),
                        format!("{} is not a numeric feature (0..{width})", f.feature),
                    );
                }
                if f.dim >= self.action_bins.len() {
                    return bad(
                        &format!("{field}[{i}].dim"),
                        format!(
                            "{} is not an action dimension (0..{})",
                            f.dim,
                            self.action_bins.len()
                        ),
                    );
                }
                if !(f.lo.is_finite() && f.hi.is_finite() && f.lo < f.hi) {
                    return bad(
                        &format!("{field}[{i}]"),
                        format!("lo {} must be below hi {}", f.lo, f.hi),
                    );
                }
            }
        }
        if self.mention_positions && !self.word_mentions {
            return bad(
                "mention_positions",
                "needs word mentions (word_mentions = true)".into(),
            );
        }
        if self.word_mentions && self.object_id_features == 0 {
            return bad(
                "word_mentions",
                "needs object id features (object_id_features > 0)".into(),
            );
        }
        if self.copy_heads && self.object_bins.is_empty() {
            return bad(
                "copy_heads",
                "needs object_bins (the features the heads point at)".into(),
            );
        }
        if let Some(f) = self
            .copy_exclude
            .iter()
            .find(|&&f| !self.object_bins.iter().any(|b| b.feature == f))
        {
            return bad(
                "copy_exclude",
                format!("feature {f} is not one of object_bins' features"),
            );
        }
        Ok(())
    }
}

/// The most parameters a configuration may describe (2^34, 64 GiB of f32 weights).
pub const MAX_PARAMETERS: u64 = 1 << 34;

/// Training hyper-parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Passes over the training set.
    #[serde(default = "default_epochs")]
    pub epochs: usize,
    /// Trajectories per batch.
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    /// Peak learning rate.
    #[serde(default = "default_lr")]
    pub learning_rate: f64,
    /// Learning rate at the end of the cosine decay.
    #[serde(default)]
    pub min_learning_rate: f64,
    /// Linear warm-up steps.
    #[serde(default = "default_warmup")]
    pub warmup_steps: usize,
    /// AdamW's decoupled weight decay.
    #[serde(default = "default_wd")]
    pub weight_decay: f64,
    /// Clip the global gradient norm to this (0 disables).
    #[serde(default = "default_clip")]
    pub grad_clip_norm: f64,
    /// Weight α of the CDL loss (0 disables CDL; the baselines use 0).
    #[serde(default)]
    pub cdl_alpha: f64,
    /// Negatives per anchor.
    #[serde(default = "default_negatives")]
    pub cdl_negatives: usize,
    /// Standard deviation of the object position jitter (m).
    #[serde(default = "default_pose_jitter")]
    pub cdl_pose_jitter: f64,
    /// Standard deviation of the noise added to every numeric object and proprio feature.
    #[serde(default = "default_feature_noise")]
    pub cdl_feature_noise: f64,
    /// Probability that an object token is dropped from a state segment.
    #[serde(default = "default_token_dropout")]
    pub cdl_token_dropout: f64,
    /// Largest bin shift of the action perturbation (dimensions with more than two bins).
    #[serde(default = "default_action_shift")]
    pub cdl_action_shift: usize,
    /// Fraction of the trajectories held out for validation.
    #[serde(default = "default_val")]
    pub validation_fraction: f64,
    /// Train on successful episodes only.
    #[serde(default = "default_true")]
    pub only_successful: bool,
    /// Seed of initialisation, shuffling, augmentation and dropout.
    #[serde(default)]
    pub seed: u64,
    /// Write a checkpoint every this many epochs (and at the end).
    #[serde(default = "default_ckpt")]
    pub checkpoint_every: usize,
    /// Standard deviation, in bins, of a Gaussian over the neighbouring bins that replaces the
    /// one-hot target of each action dimension's cross-entropy (one per dimension; empty or 0:
    /// one-hot). A one-bin miss then costs little and a fifty-bin miss a lot.
    #[serde(default)]
    pub label_sigma: Vec<f64>,
    /// Dimensions whose bins wrap around (angles), for [`Self::label_sigma`].
    #[serde(default)]
    pub circular_dims: Vec<usize>,
    /// Length bucketing of the training batches ([`crate::train::bucketed`]): runs of this
    /// many batches are sorted by trajectory length before they are cut, so short episodes
    /// are not padded to the longest of the data (0 or 1: plain shuffled batches).
    #[serde(default)]
    pub length_buckets: usize,
    /// Object id features whose words are permuted during training, the same permutation in
    /// the prompt and in every object token ([`crate::augment`]; `[1]`, the colour word of
    /// `astra generate`'s datasets; empty: none). The kind word (0) is tied to the shape the
    /// numeric features describe; permuting it teaches words that contradict them.
    #[serde(default)]
    pub permute_words: Vec<usize>,
    /// The chance that a trajectory's words of each feature in [`Self::permute_words`] are
    /// permuted, drawn afresh for every batch (the rest train as they are).
    #[serde(default = "default_permute_probability")]
    pub permute_probability: f64,
    /// Puts the object tokens of every training trajectory in a fresh random order for every
    /// batch ([`crate::augment`]), where the loader shuffles them once.
    #[serde(default)]
    pub reshuffle_objects: bool,
    /// Object id features (`[0, 1]`: the kind and the colour word of `astra generate`'s
    /// datasets) whose words stand in for words the policy has never seen
    /// ([`crate::augment`]): each word the prompt names at one of them is, with
    /// [`Self::fresh_probability`], replaced in the prompt and in every object token by a
    /// fresh random vector drawn like an untrained embedding row, so that the policy learns to
    /// find the object whose word *is* the prompt's, whatever the word. Empty: none.
    #[serde(default)]
    pub fresh_words: Vec<usize>,
    /// The chance, per prompt word and batch, of [`Self::fresh_words`]' replacement.
    #[serde(default = "default_fresh_probability")]
    pub fresh_probability: f64,
    /// Words at [`Self::fresh_words`]' features that no training prompt names (the colours and
    /// kinds that occur only on distractors) are a fresh random vector in every training
    /// trajectory, so their embedding rows never train and stay as drawn at initialisation:
    /// when an evaluation prompt names one, it is as new to the policy as the words it learned
    /// to match by [`Self::fresh_probability`], not a word it learned never to pick. (Rows a
    /// warm start's checkpoint already trained stay as it left them; weight decay still
    /// shrinks every row a little.)
    #[serde(default)]
    pub fresh_unnamed: bool,
    /// The chance, per word and batch, that a word at [`Self::fresh_words`]' features which
    /// the objects carry but the prompt does not name (a distractor's kind or colour, or the
    /// target's colour when the prompt names only its kind) is a fresh random vector too,
    /// each word its own. Without it every fresh word in training
    /// marks the target or the container, and "go for the word you do not know" is a shortcut
    /// that the evaluation's distractors, which carry unseen words as well, punish. 0: never.
    #[serde(default)]
    pub fresh_distractor_probability: f64,
    /// The chance, per trajectory and batch, that *every* word at [`Self::fresh_words`]'
    /// features which the prompt names is fresh at once (the target's kind and colour and the
    /// container's words together), on top of [`Self::fresh_probability`]'s word-by-word
    /// draw, which makes that rare (0.2 per word: 0.04 for a kind and a colour together). It
    /// is what an evaluation task of only unseen words (`unseen_all`) looks like: without it
    /// the policy picks among the objects at random there. 0: never.
    #[serde(default)]
    pub fresh_all_probability: f64,
}

fn default_fresh_probability() -> f64 {
    0.2
}

fn default_permute_probability() -> f64 {
    0.5
}

fn default_epochs() -> usize {
    5
}
fn default_batch() -> usize {
    16
}
fn default_lr() -> f64 {
    1e-4
}
fn default_warmup() -> usize {
    100
}
fn default_wd() -> f64 {
    1e-4
}
fn default_clip() -> f64 {
    1.0
}
fn default_negatives() -> usize {
    2
}
fn default_pose_jitter() -> f64 {
    0.005
}
fn default_feature_noise() -> f64 {
    0.01
}
fn default_token_dropout() -> f64 {
    0.1
}
fn default_action_shift() -> usize {
    1
}
fn default_val() -> f64 {
    0.1
}
fn default_true() -> bool {
    true
}
fn default_ckpt() -> usize {
    1
}

impl Default for TrainConfig {
    fn default() -> Self {
        toml::from_str("").unwrap_or_else(|_| unreachable!("every field has a default"))
    }
}

impl TrainConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |field: &str, why: String| Err(PolicyError::Config(format!("{field}: {why}")));
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1".into());
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad(
                "learning_rate",
                format!("{} is not positive", self.learning_rate),
            );
        }
        if !(0.0..=self.learning_rate).contains(&self.min_learning_rate) {
            return bad(
                "min_learning_rate",
                format!("{} is not in [0, learning_rate]", self.min_learning_rate),
            );
        }
        if !(0.0..1.0).contains(&self.validation_fraction) {
            return bad(
                "validation_fraction",
                format!("{} is not in [0, 1)", self.validation_fraction),
            );
        }
        if !(0.0..1.0).contains(&self.cdl_token_dropout) {
            return bad(
                "cdl_token_dropout",
                format!("{} is not in [0, 1)", self.cdl_token_dropout),
            );
        }
        for (f, v) in [
            ("weight_decay", self.weight_decay),
            ("grad_clip_norm", self.grad_clip_norm),
            ("cdl_alpha", self.cdl_alpha),
            ("cdl_pose_jitter", self.cdl_pose_jitter),
            ("cdl_feature_noise", self.cdl_feature_noise),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(f, format!("{v} is not a non-negative number"));
            }
        }
        if self.cdl_alpha > 0.0 && self.cdl_negatives == 0 {
            return bad("cdl_negatives", "CDL needs at least one negative".into());
        }
        if self.checkpoint_every == 0 {
            return bad("checkpoint_every", "must be at least 1".into());
        }
        if let Some(s) = self
            .label_sigma
            .iter()
            .find(|s| !(s.is_finite() && **s >= 0.0))
        {
            return bad("label_sigma", format!("{s} is not a non-negative number"));
        }
        for (f, v) in [
            ("permute_probability", self.permute_probability),
            ("fresh_probability", self.fresh_probability),
            (
                "fresh_distractor_probability",
                self.fresh_distractor_probability,
            ),
            ("fresh_all_probability", self.fresh_all_probability),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(f, format!("{v} is not in [0, 1]"));
            }
        }
        Ok(())
    }
}

/// A configuration file: `[model]` and optional `[train]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The model.
    pub model: ModelConfig,
    /// Training (defaults when absent).
    #[serde(default)]
    pub train: TrainConfig,
}

impl Config {
    /// Parses TOML text (`source` names the file in errors).
    pub fn from_toml(text: &str, source: &str) -> Result<Self, PolicyError> {
        let c: Config =
            toml::from_str(text).map_err(|e| PolicyError::Config(format!("{source}: {e}")))?;
        c.validate().map_err(|e| e.context(source))?;
        Ok(c)
    }

    /// Parses JSON text (a checkpoint's `config.json`).
    pub fn from_json(text: &str, source: &str) -> Result<Self, PolicyError> {
        let c: Config = serde_json::from_str(text)
            .map_err(|e| PolicyError::Config(format!("{source}: {e}")))?;
        c.validate().map_err(|e| e.context(source))?;
        Ok(c)
    }

    /// Reads a `.toml` or `.json` file.
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let text = astra_fs::read_text(path)
            .map_err(|e| PolicyError::Io(format!("{}: {e}", path.display())))?;
        let name = path.display().to_string();
        if path.extension().is_some_and(|e| e == "json") {
            Self::from_json(&text, &name)
        } else {
            Self::from_toml(&text, &name)
        }
    }

    /// Both parts validated.
    pub fn validate(&self) -> Result<(), PolicyError> {
        self.model.validate()?;
        self.train.validate()?;
        for (name, list) in [
            ("permute_words", &self.train.permute_words),
            ("fresh_words", &self.train.fresh_words),
        ] {
            if let Some(f) = list.iter().find(|&&f| f >= self.model.object_id_features) {
                return Err(PolicyError::Config(format!(
                    "train.{name}: {f} is not an object id feature (the model has {})",
                    self.model.object_id_features
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The readout against its definition on seeded random distributions: the softmax
    /// probabilities of the chosen bin and its likelier neighbour, weighted.
    #[test]
    fn interpolated_readout_is_the_two_bin_probability_mean() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..2000 {
            let bins = rng.random_range(2..60);
            let logits: Vec<f32> = (0..bins).map(|_| rng.random_range(-6.0..6.0)).collect();
            let k = (0..bins)
                .max_by(|&a, &b| logits[a].total_cmp(&logits[b]))
                .unwrap();
            let z: f64 = logits.iter().map(|&l| f64::from(l).exp()).sum();
            let p = |i: usize| f64::from(logits[i]).exp() / z;
            let j = match (k.checked_sub(1), (k + 1 < bins).then_some(k + 1)) {
                (Some(a), Some(b)) => {
                    if p(b) > p(a) {
                        b
                    } else {
                        a
                    }
                }
                (Some(a), None) | (None, Some(a)) => a,
                (None, None) => unreachable!(),
            };
            let want = (p(k) * k as f64 + p(j) * j as f64) / (p(k) + p(j));
            let got = Readout::Interpolated.position(&logits, bins, k);
            assert!((got - want).abs() < 1e-9, "{got} vs {want} ({logits:?})");
            // Never past half a bin from the chosen one's centre, toward the neighbour.
            assert!((got - k as f64).abs() <= 0.5 + 1e-12);
            assert_eq!(Readout::Centre.position(&logits, bins, k), k as f64);
        }
    }

    /// What the copy heads put on a dimension (a copied value's two-bin interpolation) reads
    /// back as that value; the bin centre is up to half a bin off.
    #[test]
    fn interpolated_readout_recovers_a_copied_value() {
        let z = FeatureBins {
            feature: 6,
            dim: 2,
            lo: 0.0,
            hi: 0.5,
            circular: false,
        };
        let (n, width) = (50, 0.01);
        for x in [0.0100, 0.0149, 0.0151, 0.2237, 0.2263, 0.4949] {
            let (a, b, w) = z.interpolate(x, n);
            // A little mass elsewhere, as a trained classifier leaves it.
            let mut p = vec![1e-4f64; n];
            p[a] += 1.0 - w;
            p[b] += w;
            let logits: Vec<f32> = p.iter().map(|v| v.ln() as f32).collect();
            let k = if w > 0.5 { b } else { a };
            let read = z.lo + (Readout::Interpolated.position(&logits, n, k) + 0.5) * width;
            let centre = z.lo + (k as f64 + 0.5) * width;
            assert!((read - x).abs() < 2e-5, "{x}: read {read}");
            assert!((centre - x).abs() <= 0.005 + 1e-12, "{x}: centre {centre}");
        }
    }

    #[test]
    fn readout_edges_masked_slots_and_bad_logits() {
        // The first and last bins have one neighbour; slots past `bins` are never read.
        let l = [2.0f32, 1.0, -3.0, 50.0];
        let w = 1.0 / (1.0 + 1f64.exp());
        assert!((Readout::Interpolated.position(&l, 3, 0) - w).abs() < 1e-9);
        let l = [-3.0f32, 1.0, 2.0, 50.0];
        assert!((Readout::Interpolated.position(&l, 3, 2) - (2.0 - w)).abs() < 1e-9);
        // One bin, non-finite logits, a chosen bin out of range: the chosen bin itself.
        assert_eq!(Readout::Interpolated.position(&[1.0], 1, 0), 0.0);
        assert_eq!(
            Readout::Interpolated.position(&[f32::NAN, 1.0, 0.0], 3, 0),
            0.0
        );
        assert_eq!(
            Readout::Interpolated.position(&[0.0, f32::NEG_INFINITY, 1.0], 3, 2),
            2.0
        );
        let r = Readout::Interpolated.position(&[0.0, 1.0, f32::NAN], 3, 1);
        assert!((r - (1.0 - w)).abs() < 1e-9, "{r}");
        assert_eq!(Readout::Interpolated.position(&[0.0, 1.0], 2, 7), 7.0);
    }

    #[test]
    fn readout_is_read_from_the_config_and_owns_no_parameters() {
        let text = crate::configs::TINY;
        let base = crate::Config::from_toml(text, "tiny.toml").unwrap().model;
        assert_eq!(base.readout, Readout::Centre);
        let json = serde_json::to_value(&base).unwrap();
        assert!(json.get("readout").is_none(), "{json}");
        let mut v = json.clone();
        v["readout"] = serde_json::json!("interpolated");
        let read: ModelConfig = serde_json::from_value(v).unwrap();
        assert_eq!(read.readout, Readout::Interpolated);
        assert!(read.same_parameters(&base));
        assert_eq!(read.added_parameters(&base), Some(Vec::new()));
        let mut bad = json;
        bad["readout"] = serde_json::json!("mean");
        let e = serde_json::from_value::<ModelConfig>(bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mean") && e.contains("interpolated"), "{e}");
    }
}
