//! The Astra transformer (astra-paper.tex §3): embeddings, pre-LN blocks with an additive
//! attention mask, per-dimension action heads and the CDL head.
//!
//! One forward pass over a [`Batch`] builds the token sequence of [`crate::mask`] (prompt,
//! then per step the state segment, the action queries and the action segment), adds the
//! token-type, timestep and position-in-segment embeddings, runs the blocks under the
//! decoding or encoding matrix combined with the batch's key-padding mask, and reads:
//!
//! - the action logits of every step: from the query outputs (segment-level decoding, all N
//!   dimensions in one pass), or from the preceding token's output under autoregressive
//!   decoding;
//! - the trajectory embedding `f(τ)`: the mean of the outputs of the last valid step's action
//!   segment, through a linear layer.

use burn::module::{Module, Param};
use burn::nn::{
    Dropout, DropoutConfig, Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear,
    LinearConfig,
};
use burn::tensor::activation::{gelu, sigmoid, softmax};
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::PolicyError;
use crate::batch::Batch;
use crate::config::{Decoding, ModelConfig};
use crate::mask::{Layout, Mask, TokenKind};

/// Additive value of a masked attention entry: `-inf`, whose `exp` is an exact 0 on the fast
/// path of libm's `expf` (a large finite value such as -1e9 underflows through its slow,
/// errno-setting path: a quarter of the tiny model's training time went there). No row is
/// masked entirely (every token reads the first prompt token, and prompts are never empty:
/// `Trajectory::validate`), so the softmax never sees a row of `-inf` alone.
pub(crate) const MASKED: f32 = f32::NEG_INFINITY;

thread_local! {
    /// The random stream of [`dropout`]'s masks, one per thread: seeded by [`seed_dropout`]
    /// (the training loop, at each epoch's start, beside the device's seed), 0 until then.
    static DROPOUT_RNG: std::cell::RefCell<rand_chacha::ChaCha8Rng> =
        std::cell::RefCell::new(rand::SeedableRng::seed_from_u64(0));
}

/// Restarts this thread's [`dropout`] stream from `seed`: training is deterministic by its
/// seed and an epoch's masks do not depend on what ran before it (a resumed run draws the
/// same ones).
pub fn seed_dropout(seed: u64) {
    DROPOUT_RNG.with(|r| *r.borrow_mut() = rand::SeedableRng::seed_from_u64(seed));
}

/// burn's [`Dropout`] with its mask drawn here: each element kept with probability `1 - p` and
/// scaled by `1 / (1 - p)`, while training (`d.training` and an autodiff device), else the
/// input. burn draws the mask through its per-element `Distribution` sampler on ChaCha20,
/// which was a fifth of a training step for the attention weights' dropout (batch × heads ×
/// tokens² elements per layer; BENCHMARKS.md "Training throughput"); this draws 24-bit
/// uniforms from ChaCha8 words, two per 64-bit word.
pub(crate) fn dropout<const D: usize>(d: &Dropout, input: Tensor<D>) -> Tensor<D> {
    use rand::RngCore;
    if !d.training.is_enabled() || !input.device().is_autodiff() || d.prob == 0.0 {
        return input;
    }
    let keep = 1.0 - d.prob;
    let scale = (1.0 / keep) as f32;
    // An element is kept when its uniform u in [0, 2^24) is below keep * 2^24.
    let below = (keep * (1u64 << 24) as f64).round() as u64;
    let shape = input.shape();
    let n = shape.num_elements();
    let mut mask = vec![0.0f32; n];
    DROPOUT_RNG.with(|r| {
        let rng = &mut *r.borrow_mut();
        let mut pairs = mask.chunks_exact_mut(2);
        for pair in &mut pairs {
            let w = rng.next_u64();
            pair[0] = if (w & 0xff_ffff) < below { scale } else { 0.0 };
            pair[1] = if ((w >> 32) & 0xff_ffff) < below {
                scale
            } else {
                0.0
            };
        }
        if let [last] = pairs.into_remainder() {
            *last = if (rng.next_u64() & 0xff_ffff) < below {
                scale
            } else {
                0.0
            };
        }
    });
    let mask = Tensor::<D>::from_data(TensorData::new(mask, shape), &input.device());
    input * mask
}

/// Token types (the row of the type embedding).
pub(crate) mod kind {
    pub const PROMPT: i64 = 0;
    pub const OBJECT: i64 = 1;
    pub const PROPRIO: i64 = 2;
    pub const QUERY: i64 = 3;
    pub const ACTION: i64 = 4;
}

/// Multi-head self-attention with an additive mask.
#[derive(Module, Debug)]
pub struct SelfAttention {
    pub(crate) query: Linear,
    pub(crate) key: Linear,
    pub(crate) value: Linear,
    pub(crate) output: Linear,
    dropout: Dropout,
    heads: usize,
    head_dim: usize,
}

impl SelfAttention {
    fn new(width: usize, heads: usize, dropout: f64, device: &Device) -> Self {
        let lin = || LinearConfig::new(width, width).init(device);
        Self {
            query: lin(),
            key: lin(),
            value: lin(),
            output: lin(),
            dropout: DropoutConfig::new(dropout).init(),
            heads,
            head_dim: width / heads,
        }
    }

    /// `[B, S, W]` → `[B, H, S, W/H]`.
    fn split(&self, x: Tensor<3>) -> Tensor<4> {
        let [b, s, _] = x.dims();
        x.reshape([b, s, self.heads, self.head_dim]).swap_dims(1, 2)
    }

    /// Keys and values of `x`, `[B, H, S, W/H]` each.
    pub(crate) fn keys_values(&self, x: &Tensor<3>) -> (Tensor<4>, Tensor<4>) {
        (
            self.split(self.key.forward(x.clone())),
            self.split(self.value.forward(x.clone())),
        )
    }

    /// Attention of the queries of `x` over `keys`/`values` (which include `x`'s own),
    /// `mask` `[B or 1, 1, S_x, S_k]` additive.
    pub(crate) fn attend(
        &self,
        x: Tensor<3>,
        keys: Tensor<4>,
        values: Tensor<4>,
        mask: Tensor<4>,
    ) -> Tensor<3> {
        let [b, s, w] = x.dims();
        let q = self.split(self.query.forward(x));
        let scale = 1.0 / (self.head_dim as f64).sqrt();
        let scores = q.matmul(keys.swap_dims(2, 3)).mul_scalar(scale) + mask;
        let weights = dropout(&self.dropout, softmax(scores, 3));
        let ctx = weights.matmul(values).swap_dims(1, 2).reshape([b, s, w]);
        self.output.forward(ctx)
    }
}

/// A pre-LN transformer block: `x + Attn(LN(x))`, then `x + MLP(LN(x))` with GELU.
#[derive(Module, Debug)]
pub struct Block {
    pub(crate) norm1: LayerNorm,
    pub(crate) attention: SelfAttention,
    pub(crate) norm2: LayerNorm,
    pub(crate) fc1: Linear,
    pub(crate) fc2: Linear,
    dropout: Dropout,
}

impl Block {
    fn new(c: &ModelConfig, device: &Device) -> Self {
        Self {
            norm1: LayerNormConfig::new(c.width).init(device),
            attention: SelfAttention::new(c.width, c.heads, c.dropout, device),
            norm2: LayerNormConfig::new(c.width).init(device),
            fc1: LinearConfig::new(c.width, c.width * c.mlp_ratio).init(device),
            fc2: LinearConfig::new(c.width * c.mlp_ratio, c.width).init(device),
            dropout: DropoutConfig::new(c.dropout).init(),
        }
    }

    /// Normalised input of the attention (what keys and values are computed from).
    pub(crate) fn attention_input(&self, x: &Tensor<3>) -> Tensor<3> {
        self.norm1.forward(x.clone())
    }

    /// The block on `x` whose attention reads `keys`/`values` (computed from
    /// [`Self::attention_input`] of the context and of `x`).
    pub(crate) fn forward_with(
        &self,
        x: Tensor<3>,
        h: Tensor<3>,
        keys: Tensor<4>,
        values: Tensor<4>,
        mask: Tensor<4>,
    ) -> Tensor<3> {
        let x = x + dropout(&self.dropout, self.attention.attend(h, keys, values, mask));
        let m = self
            .fc2
            .forward(gelu(self.fc1.forward(self.norm2.forward(x.clone()))));
        x + dropout(&self.dropout, m)
    }

    /// The block over a whole sequence.
    pub fn forward(&self, x: Tensor<3>, mask: Tensor<4>) -> Tensor<3> {
        let h = self.attention_input(&x);
        let (k, v) = self.attention.keys_values(&h);
        self.forward_with(x, h, k, v, mask)
    }
}

/// The Astra policy network.
#[derive(Module, Debug)]
pub struct Astra {
    /// Prompt words and the id features of object tokens.
    pub(crate) word: Embedding,
    /// Numeric object features.
    pub(crate) object: Option<Linear>,
    /// Proprioception.
    pub(crate) proprio: Linear,
    /// Action bins of every dimension (one table, dimension `i` starting at `offset[i]`).
    pub(crate) action: Embedding,
    /// Token type.
    pub(crate) token_type: Embedding,
    /// Decision step.
    pub(crate) timestep: Embedding,
    /// Position inside a segment.
    pub(crate) position: Embedding,
    /// The N learnable action queries (absent with autoregressive decoding).
    pub queries: Option<Param<Tensor<2>>>,
    pub(crate) dropout: Dropout,
    pub(crate) blocks: Vec<Block>,
    pub(crate) norm: LayerNorm,
    /// One classifier per action dimension.
    pub(crate) heads: Vec<Linear>,
    /// CDL head: linear layer after pooling the final action segment.
    pub(crate) cdl: Linear,
    /// The pointer over the object tokens ([`ModelConfig::copy_heads`]).
    pub(crate) copy: Option<CopyHead>,
    /// The rows of [`ModelConfig::word_mentions`], `[object_id_features, W]`: row `f` is added
    /// to an object token whose word at id feature `f` the prompt names ([`Astra::mentions`]).
    pub mention: Option<Param<Tensor<2>>>,
    /// The rows of [`ModelConfig::mention_positions`], `[max_prompt_len, W]`: row `p` is added
    /// to an object token for each of its words whose first occurrence in the prompt is at `p`
    /// ([`Astra::mention_positions`]).
    pub mention_position: Option<Param<Tensor<2>>>,
    #[module(skip)]
    pub(crate) config: ModelConfig,
}

/// The gate bias a copy head starts from: `λ = sigmoid(-2) ≈ 0.12`, so a model warm-started
/// with new copy heads begins close to the one it came from.
pub const COPY_GATE_BIAS: f32 = -2.0;

/// Added to a floored mixture's probabilities before the log, so a bin neither part gives
/// any mass scores `ln 1e-7 ≈ -16` instead of `-inf`.
pub const COPY_FLOOR: f32 = 1e-7;

/// The pointer-generator head of [`ModelConfig::copy_heads`], shared by every action
/// dimension: the query output `h_d` of dimension `d` scores the pair (object `o`, feature
/// `f`) of its step's state as `(Q h_d)·(K h_o + e_f) / √W` (`h_o` the object token's final
/// hidden state, `e_f` a learned row per [`ModelConfig::object_bins`] entry), softmaxed over
/// the valid objects and the features mapped onto `d`; the copy distribution puts each pair's
/// probability on the two bins around the feature's value ([`crate::config::FeatureBins`]),
/// and the gate `λ = sigmoid(G h_d)` mixes it with the classifier's softmax.
#[derive(Module, Debug)]
pub struct CopyHead {
    pub(crate) query: Linear,
    pub(crate) key: Linear,
    /// `[object_bins.len(), W]`.
    pub(crate) feature: Param<Tensor<2>>,
    pub(crate) gate: Linear,
}

impl CopyHead {
    fn new(c: &ModelConfig, device: &Device) -> Self {
        Self {
            query: LinearConfig::new(c.width, c.width).init(device),
            key: LinearConfig::new(c.width, c.width).init(device),
            feature: burn::nn::Initializer::Normal {
                mean: 0.0,
                std: 0.02,
            }
            .init([c.object_bins.len(), c.width], device),
            gate: LinearConfig::new(c.width, 1).init(device),
        }
    }
}

/// The copy distribution's weights of one state: `[rows · objects, bins_d]`, row
/// `f · objects + o` the interpolation of object `o`'s value of the feature
/// `object_bins[rows[f]]` (`rows`: [`ModelConfig::copy_rows`] of `d`; zero for an invalid
/// object). `numeric` holds the state's `objects` rows of numeric object features.
pub(crate) fn copy_targets(
    c: &ModelConfig,
    d: usize,
    rows: &[usize],
    numeric: &[f32],
    valid: &[bool],
    objects: usize,
) -> Vec<f32> {
    let bins = c.action_bins[d];
    let width = c.object_numeric_features();
    let mut out = vec![0f32; rows.len() * objects * bins];
    for (fi, f) in rows.iter().map(|&r| &c.object_bins[r]).enumerate() {
        for o in 0..objects {
            if !valid.get(o).copied().unwrap_or(false) {
                continue;
            }
            let x = numeric
                .get(o * width + f.feature - c.object_id_features)
                .copied()
                .unwrap_or(0.0);
            let (a, b, wb) = f.interpolate(f64::from(x), bins);
            let row = (fi * objects + o) * bins;
            out[row + a] += (1.0 - wb) as f32;
            out[row + b] += wb as f32;
        }
    }
    out
}

/// What one forward pass returns.
#[derive(Debug, Clone)]
pub struct Output {
    /// Logits per action dimension, `[B, T, bins_i]`.
    pub logits: Vec<Tensor<3>>,
    /// Final hidden states `[B, S, W]` of the whole sequence.
    pub hidden: Tensor<3>,
    /// The sequence layout.
    pub layout: Layout,
}

impl Astra {
    /// A freshly initialised model (weights from `device`'s random generator; see
    /// [`crate::init::reinitialise`] for seeded, reproducible weights).
    pub fn new(config: &ModelConfig, device: &Device) -> Result<Self, PolicyError> {
        config.validate()?;
        let c = config;
        let emb = |n, w| EmbeddingConfig::new(n, w).init(device);
        let total_bins: usize = c.action_bins.iter().sum();
        let max_segment = c.max_prompt_len.max(c.max_objects + 1).max(c.action_dims());
        let numeric = c.object_input_width();
        Ok(Self {
            word: emb(c.vocab_size, c.width),
            object: (numeric > 0).then(|| LinearConfig::new(numeric, c.width).init(device)),
            proprio: LinearConfig::new(c.proprio_features, c.width).init(device),
            action: emb(total_bins, c.width),
            token_type: emb(5, c.width),
            timestep: emb(c.max_steps, c.width),
            position: emb(max_segment, c.width),
            queries: (c.decoding == Decoding::Queries).then(|| {
                burn::nn::Initializer::Normal {
                    mean: 0.0,
                    std: 0.02,
                }
                .init([c.action_dims(), c.width], device)
            }),
            dropout: DropoutConfig::new(c.dropout).init(),
            blocks: (0..c.layers).map(|_| Block::new(c, device)).collect(),
            norm: LayerNormConfig::new(c.width).init(device),
            heads: c
                .action_bins
                .iter()
                .map(|&b| LinearConfig::new(c.width, b).init(device))
                .collect(),
            cdl: LinearConfig::new(c.width, c.cdl_dim).init(device),
            copy: c.copy_heads.then(|| CopyHead::new(c, device)),
            // Zeros (no draw, so the other parameters' seeded values are unchanged).
            mention: c.word_mentions.then(|| {
                Param::from_tensor(Tensor::<2>::zeros([c.object_id_features, c.width], device))
            }),
            mention_position: (c.word_mentions && c.mention_positions).then(|| {
                Param::from_tensor(Tensor::<2>::zeros([c.max_prompt_len, c.width], device))
            }),
            config: c.clone(),
        })
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Number of trainable scalars.
    pub fn parameters(&self) -> usize {
        self.num_params()
    }

    /// The embedding (row of the word table) of word `id`, `None` past the vocabulary.
    pub fn word_embedding(&self, id: usize) -> Option<Vec<f32>> {
        (id < self.config.vocab_size).then(|| {
            self.word
                .weight
                .val()
                .narrow(0, id, 1)
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap_or_default()
        })
    }

    /// First bin of every action dimension in the shared action table.
    pub(crate) fn action_offsets(&self) -> Vec<i64> {
        let mut o = Vec::with_capacity(self.config.action_bins.len());
        let mut acc = 0i64;
        for &b in &self.config.action_bins {
            o.push(acc);
            acc += b as i64;
        }
        o
    }

    /// Position embedding index of the proprioception token (fixed, after every object slot).
    pub(crate) fn proprio_position(&self) -> i64 {
        self.config.max_objects as i64
    }

    pub(crate) fn device(&self) -> Device {
        self.proprio.weight.val().device()
    }

    /// Embeddings `[B, n, W]` of `ids` `[B, n]` in a table, plus type/step/position.
    fn extras(&self, b: usize, n: usize, ty: i64, steps: Option<&[i64]>, pos: &[i64]) -> Tensor<3> {
        let dev = self.device();
        let ints = |v: Vec<i64>| Tensor::<2, Int>::from_data(TensorData::new(v, [b, n]), &dev);
        let mut e = self.token_type.forward(ints(vec![ty; b * n]));
        e = e + self
            .position
            .forward(ints(pos.iter().copied().cycle().take(b * n).collect()));
        if let Some(s) = steps {
            e = e + self.timestep.forward(ints(s.to_vec()));
        }
        e
    }

    /// Embeds the prompt, `[B, L, W]`.
    pub(crate) fn embed_prompt(&self, batch: &Batch) -> Tensor<3> {
        let (b, l) = (batch.batch, batch.prompt_len);
        let pos: Vec<i64> = (0..l as i64).collect();
        self.words(batch.prompt.clone(), b, l, batch) + self.extras(b, l, kind::PROMPT, None, &pos)
    }

    /// Word embeddings `[b, n, W]` of `ids` (`[b, n]`): rows of the word table, and for ids
    /// from `vocab_size` on the batch's fresh words ([`Batch::fresh`]), constants that no
    /// gradient reaches.
    fn words(&self, ids: Vec<i64>, b: usize, n: usize, batch: &Batch) -> Tensor<3> {
        let dev = self.device();
        let w = self.config.width;
        let ids = Tensor::<2, Int>::from_data(TensorData::new(ids, [b, n]), &dev);
        if batch.fresh.is_empty() {
            return self.word.forward(ids);
        }
        let rows = batch.fresh.len() / w;
        let fresh = Tensor::<2>::from_data(
            TensorData::new(batch.fresh[..rows * w].to_vec(), [rows, w]),
            &dev,
        );
        Tensor::cat(vec![self.word.weight.val(), fresh], 0)
            .select(0, ids.reshape([b * n]))
            .reshape([b, n, w])
    }

    /// Embeds the state segments of steps `first..first + batch.steps`: `[B, T, M, W]`
    /// (objects, then the proprioception token).
    pub(crate) fn embed_states(&self, batch: &Batch, first: usize) -> Tensor<4> {
        let c = &self.config;
        let dev = self.device();
        let (b, t, o, w) = (batch.batch, batch.steps, batch.objects, c.width);
        let steps_of = |per: usize| -> Vec<i64> {
            (0..b * t * per)
                .map(|i| ((i / per) % t + first) as i64)
                .collect()
        };
        let prop = {
            let x = Tensor::<3>::from_data(
                TensorData::new(batch.proprio.clone(), [b, t, c.proprio_features]),
                &dev,
            );
            let mut e = self.proprio.forward(x).reshape([b, t, w]);
            if !c.proprio_bins.is_empty() {
                let rows = binned_rows(&batch.proprio, c.proprio_features, 0, &c.proprio_bins, c);
                e = e + self.binned(rows, b * t).reshape([b, t, w]);
            }
            let ex = self.extras(
                b,
                t,
                kind::PROPRIO,
                Some(&steps_of(1)),
                &[self.proprio_position()],
            );
            (e + ex).reshape([b, t, 1, w])
        };
        if o == 0 {
            return prop;
        }
        let n = t * o;
        let mut e = Tensor::<3>::zeros([b, n, w], &dev);
        let k = c.object_id_features;
        for f in 0..k {
            let ids: Vec<i64> = (0..b * n).map(|i| batch.object_ids[i * k + f]).collect();
            e = e + self.words(ids, b, n, batch);
        }
        if let Some(rows) = &self.mention {
            let x =
                Tensor::<2>::from_data(TensorData::new(Self::mentions(batch, k), [b * n, k]), &dev);
            e = e + x.matmul(rows.val()).reshape([b, n, w]);
        }
        if let Some(table) = &self.mention_position {
            let l = batch.prompt_len.min(c.max_prompt_len);
            if l > 0 {
                let x = Tensor::<2>::from_data(
                    TensorData::new(Self::mention_positions(batch, k), [b * n, batch.prompt_len]),
                    &dev,
                )
                .narrow(1, 0, l);
                e = e + x.matmul(table.val().narrow(0, 0, l)).reshape([b, n, w]);
            }
        }
        if let Some(lin) = &self.object {
            let x = Tensor::<3>::from_data(
                TensorData::new(self.object_inputs(batch), [b, n, c.object_input_width()]),
                &dev,
            );
            e = e + lin.forward(x);
        }
        if !c.object_bins.is_empty() {
            let rows = binned_rows(
                &batch.object_numeric,
                c.object_numeric_features(),
                c.object_id_features,
                &c.object_bins,
                c,
            );
            e = e + self.binned(rows, b * n).reshape([b, n, w]);
        }
        let pos: Vec<i64> = (0..o as i64).collect();
        e = e + self.extras(b, n, kind::OBJECT, Some(&steps_of(o)), &pos);
        Tensor::cat(vec![e.reshape([b, t, o, w]), prop], 2)
    }

    /// The mentions of [`ModelConfig::word_mentions`], `[B·T·O][k]` (`k` id features per
    /// object): 1 where the object token's word at id feature `f` is one of its episode's
    /// valid prompt tokens, 0 elsewhere and for `<pad>` (0) and `<unk>` (1), which name no
    /// word. A fresh word ([`Batch::fresh`]) is the same id in the prompt and on the objects,
    /// so it is mentioned like any other.
    pub(crate) fn mentions(batch: &Batch, k: usize) -> Vec<f32> {
        let (b, l) = (batch.batch, batch.prompt_len);
        let per = batch.steps * batch.objects;
        let mut out = vec![0.0; batch.object_ids.len()];
        for bi in 0..b {
            let prompt: Vec<i64> = (0..l)
                .filter(|&i| batch.prompt_valid.get(bi * l + i).copied().unwrap_or(false))
                .filter_map(|i| batch.prompt.get(bi * l + i).copied())
                .collect();
            let n = out.len();
            for j in (bi * per * k..(bi + 1) * per * k).take_while(|&j| j < n) {
                let id = batch.object_ids[j];
                if id > 1 && prompt.contains(&id) {
                    out[j] = 1.0;
                }
            }
        }
        out
    }

    /// The prompt positions of [`ModelConfig::mention_positions`], `[B·T·O][prompt_len]`: for
    /// each object token, one count at the position of the first valid prompt token equal to
    /// each of its mentioned words ([`Self::mentions`]: not `<pad>` or `<unk>`); a word named
    /// at two places counts at the first.
    pub(crate) fn mention_positions(batch: &Batch, k: usize) -> Vec<f32> {
        let (b, l) = (batch.batch, batch.prompt_len);
        let per = batch.steps * batch.objects;
        let rows = batch.object_ids.len() / k.max(1);
        let mut out = vec![0.0; rows * l];
        for bi in 0..b {
            let first = |id: i64| {
                (0..l).find(|&i| {
                    batch.prompt_valid.get(bi * l + i).copied().unwrap_or(false)
                        && batch.prompt.get(bi * l + i) == Some(&id)
                })
            };
            for r in (bi * per..(bi + 1) * per).take_while(|&r| r < rows) {
                for f in 0..k {
                    let id = batch.object_ids[r * k + f];
                    if id > 1
                        && let Some(p) = first(id)
                    {
                        out[r * l + p] += 1.0;
                    }
                }
            }
        }
        out
    }

    /// `[rows, W]`: the interpolation weights `rows` (`[rows][total bins]`, from
    /// [`binned_rows`]) times the action table.
    fn binned(&self, weights: Vec<f32>, rows: usize) -> Tensor<2> {
        let total: usize = self.config.action_bins.iter().sum();
        Tensor::<2>::from_data(TensorData::new(weights, [rows, total]), &self.device())
            .matmul(self.action.weight.val())
    }

    /// The rows of the action table of dimension `d`, `[bins_d, W]`.
    pub(crate) fn action_rows(&self, d: usize) -> Tensor<2> {
        let off = self.action_offsets();
        self.action
            .weight
            .val()
            .narrow(0, off[d] as usize, self.config.action_bins[d])
    }

    /// The numeric object inputs `[B·T·O, object_input_width]`: the features, then the
    /// Fourier features of the position features.
    fn object_inputs(&self, batch: &Batch) -> Vec<f32> {
        let c = &self.config;
        let f = c.object_numeric_features();
        let k = c.position_frequencies;
        if k == 0 {
            return batch.object_numeric.clone();
        }
        let pos: Vec<usize> = c
            .object_position_features
            .iter()
            .map(|&i| i - c.object_id_features)
            .collect();
        let mut out =
            Vec::with_capacity(batch.object_numeric.len() / f.max(1) * c.object_input_width());
        for row in batch.object_numeric.chunks(f.max(1)) {
            out.extend_from_slice(row);
            for &p in &pos {
                let x = row.get(p).copied().unwrap_or(0.0);
                for j in 0..k {
                    let a = std::f32::consts::PI * (1u32 << j) as f32 * x;
                    out.push(a.sin());
                    out.push(a.cos());
                }
            }
        }
        out
    }

    /// Embeds action segments `[B, T, N, W]` of steps `first..`.
    pub(crate) fn embed_actions(&self, batch: &Batch, first: usize) -> Tensor<4> {
        let c = &self.config;
        let dev = self.device();
        let (b, t, n, w) = (batch.batch, batch.steps, c.action_dims(), c.width);
        let off = self.action_offsets();
        let ids: Vec<i64> = batch
            .actions
            .iter()
            .enumerate()
            .map(|(i, &a)| a + off[i % n])
            .collect();
        let e = self.action.forward(Tensor::<2, Int>::from_data(
            TensorData::new(ids, [b, t * n]),
            &dev,
        ));
        let steps: Vec<i64> = (0..b * t * n)
            .map(|i| ((i / n) % t + first) as i64)
            .collect();
        let pos: Vec<i64> = (0..n as i64).collect();
        (e + self.extras(b, t * n, kind::ACTION, Some(&steps), &pos)).reshape([b, t, n, w])
    }

    /// The action queries of steps `first..first + t`, `[B, T, N, W]`.
    pub(crate) fn embed_queries(&self, b: usize, t: usize, first: usize) -> Option<Tensor<4>> {
        let q = self.queries.as_ref()?.val();
        let [n, w] = q.dims();
        let steps: Vec<i64> = (0..b * t * n)
            .map(|i| ((i / n) % t + first) as i64)
            .collect();
        let pos: Vec<i64> = (0..n as i64).collect();
        let ex = self.extras(b, t * n, kind::QUERY, Some(&steps), &pos);
        let q = q.reshape([1, 1, n, w]).expand([b, t, n, w]);
        Some(q + ex.reshape([b, t, n, w]))
    }

    /// The layout of a batch's sequence.
    pub fn layout(&self, batch: &Batch) -> Layout {
        Layout {
            prompt_len: batch.prompt_len,
            state_len: batch.objects + 1,
            action_len: self.config.action_dims(),
            steps: batch.steps,
            attention: self.config.attention,
            decoding: self.config.decoding,
        }
    }

    /// Key validity of every token of the sequence (`with_queries`: decoding order).
    pub(crate) fn key_valid(&self, batch: &Batch, with_queries: bool) -> Vec<bool> {
        let layout = self.layout(batch);
        let tokens = layout.tokens(with_queries);
        let mut v = Vec::with_capacity(batch.batch * tokens.len());
        for b in 0..batch.batch {
            for tok in &tokens {
                v.push(match (tok.kind, tok.step) {
                    (TokenKind::Prompt, _) => batch.prompt_valid[b * batch.prompt_len + tok.index],
                    (_, Some(s)) => {
                        batch.step_valid[b * batch.steps + s]
                            && (tok.kind != TokenKind::State
                                || tok.index == batch.objects
                                || batch.object_valid
                                    [(b * batch.steps + s) * batch.objects + tok.index])
                    }
                    _ => false,
                });
            }
        }
        v
    }

    /// Additive mask `[B, 1, S, S]`: the structural matrix plus key padding.
    pub(crate) fn additive_mask(
        &self,
        structure: &Mask,
        key_valid: &[bool],
        b: usize,
    ) -> Tensor<4> {
        let dev = self.device();
        let n = structure.n;
        let s: Vec<f32> = structure
            .data
            .iter()
            .map(|&ok| if ok { 0.0 } else { MASKED })
            .collect();
        let k: Vec<f32> = key_valid
            .iter()
            .map(|&ok| if ok { 0.0 } else { MASKED })
            .collect();
        Tensor::<4>::from_data(TensorData::new(s, [1, 1, n, n]), &dev)
            + Tensor::<4>::from_data(TensorData::new(k, [b, 1, 1, n]), &dev)
    }

    /// Token embeddings of the whole sequence `[B, S, W]`.
    pub(crate) fn embed(&self, batch: &Batch, with_queries: bool) -> Tensor<3> {
        let (b, t, w) = (batch.batch, batch.steps, self.config.width);
        let prompt = self.embed_prompt(batch);
        if t == 0 {
            return dropout(&self.dropout, prompt);
        }
        let mut parts = vec![self.embed_states(batch, 0)];
        if with_queries && let Some(q) = self.embed_queries(b, t, 0) {
            parts.push(q);
        }
        parts.push(self.embed_actions(batch, 0));
        let steps = Tensor::cat(parts, 2);
        let per = steps.dims()[2];
        let x = Tensor::cat(vec![prompt, steps.reshape([b, t * per, w])], 1);
        dropout(&self.dropout, x)
    }

    /// The transformer over the whole batch. `decode`: the decoding matrix (with queries) and
    /// the action logits; otherwise the encoding matrix and no logits.
    pub fn forward(&self, batch: &Batch, decode: bool) -> Output {
        let layout = self.layout(batch);
        let structure = if decode {
            layout.decoding()
        } else {
            layout.encoding()
        };
        let mask = self.additive_mask(&structure, &self.key_valid(batch, decode), batch.batch);
        let mut x = self.embed(batch, decode);
        for block in &self.blocks {
            x = block.forward(x, mask.clone());
        }
        let hidden = self.norm.forward(x);
        let logits = if decode {
            self.read_logits(&hidden, &layout, batch)
        } else {
            Vec::new()
        };
        Output {
            logits,
            hidden,
            layout,
        }
    }

    /// Sequence positions whose outputs predict each action dimension, `[T][N]`.
    pub(crate) fn predictor_positions(&self, layout: &Layout) -> Vec<Vec<usize>> {
        let with_q = layout.has_queries();
        let tokens = layout.tokens(true);
        let mut out = vec![vec![0; layout.action_len]; layout.steps];
        for (p, tok) in tokens.iter().enumerate() {
            let Some(s) = tok.step else { continue };
            match (with_q, tok.kind) {
                (true, TokenKind::Query) => out[s][tok.index] = p,
                (false, TokenKind::State) if tok.index + 1 == layout.state_len => out[s][0] = p,
                (false, TokenKind::Action) if tok.index + 1 < layout.action_len => {
                    out[s][tok.index + 1] = p
                }
                _ => {}
            }
        }
        out
    }

    /// Logits `[B, T, bins_i]` of every dimension from the final hidden states (with copy
    /// heads, the log of each dimension's mixture: [`CopyHead`]).
    fn read_logits(&self, hidden: &Tensor<3>, layout: &Layout, batch: &Batch) -> Vec<Tensor<3>> {
        let [b, _, w] = hidden.dims();
        let (t, n) = (layout.steps, layout.action_len);
        if t == 0 {
            return Vec::new();
        }
        let pos: Vec<i64> = self
            .predictor_positions(layout)
            .into_iter()
            .flatten()
            .map(|p| p as i64)
            .collect();
        let idx = Tensor::<1, Int>::from_data(TensorData::new(pos, [t * n]), &hidden.device());
        let h = hidden.clone().select(1, idx).reshape([b, t, n, w]);
        // The copy heads' keys of every object token, [B, T, O, W].
        let keys = self.copy.as_ref().and_then(|copy| {
            let o = batch.objects;
            if o == 0 {
                return None;
            }
            let tokens = layout.tokens(true);
            let mut at = vec![0i64; t * o];
            for (p, tok) in tokens.iter().enumerate() {
                if let (TokenKind::State, Some(s)) = (tok.kind, tok.step)
                    && tok.index < o
                {
                    at[s * o + tok.index] = p as i64;
                }
            }
            let idx = Tensor::<1, Int>::from_data(TensorData::new(at, [t * o]), &hidden.device());
            let objects = hidden.clone().select(1, idx).reshape([b, t, o, w]);
            Some((copy, copy.key.forward(objects)))
        });
        self.heads
            .iter()
            .enumerate()
            .map(|(i, head)| {
                let hi = h.clone().narrow(2, i, 1).reshape([b, t, w]);
                let logits = head.forward(hi.clone());
                let logits = if self.config.tie_heads {
                    let bins = self.config.action_bins[i];
                    let tied = hi
                        .clone()
                        .reshape([b * t, w])
                        .matmul(self.action_rows(i).transpose())
                        .reshape([b, t, bins]);
                    logits + tied
                } else {
                    logits
                };
                match &keys {
                    Some((copy, k)) => self.copy_mix(copy, logits, hi, k.clone(), i, batch),
                    None => logits,
                }
            })
            .collect()
    }

    /// The log of dimension `d`'s pointer-generator mixture ([`CopyHead`]) from its
    /// classifier `logits` `[B, T, bins]`, its query outputs `q` `[B, T, W]` and the copy
    /// keys `k` `[B, T, O, W]` of the objects; `logits` unchanged for a dimension no feature is
    /// mapped onto.
    fn copy_mix(
        &self,
        copy: &CopyHead,
        logits: Tensor<3>,
        q: Tensor<3>,
        k: Tensor<4>,
        d: usize,
        batch: &Batch,
    ) -> Tensor<3> {
        let c = &self.config;
        let rows = c.copy_rows(d);
        if rows.is_empty() {
            return logits;
        }
        let [b, t, bins] = logits.dims();
        let [_, _, o, w] = k.dims();
        let (f, bt) = (rows.len(), b * t);
        let dev = logits.device();
        let keys = Tensor::cat(
            rows.iter()
                .map(|&r| {
                    let e = copy.feature.val().narrow(0, r, 1).reshape([1, 1, 1, w]);
                    k.clone() + e
                })
                .collect(),
            2,
        )
        .reshape([bt, f * o, w]);
        let query = copy.query.forward(q.clone()).reshape([bt, w, 1]);
        let mut add = Vec::with_capacity(bt * f * o);
        let mut targets = Vec::with_capacity(bt * f * o * bins);
        let width = c.object_numeric_features();
        for r in 0..bt {
            let valid = &batch.object_valid[r * o..(r + 1) * o];
            for _ in 0..f {
                add.extend(valid.iter().map(|&v| if v { 0.0 } else { -1e4 }));
            }
            let numeric = &batch.object_numeric[r * o * width..(r + 1) * o * width];
            targets.extend(copy_targets(c, d, &rows, numeric, valid, o));
        }
        let add = Tensor::<2>::from_data(TensorData::new(add, [bt, f * o]), &dev);
        let scores = keys
            .matmul(query)
            .reshape([bt, f * o])
            .mul_scalar(1.0 / (w as f64).sqrt())
            + add;
        let p = softmax(scores, 1).reshape([bt, 1, f * o]);
        let targets = Tensor::<3>::from_data(TensorData::new(targets, [bt, f * o, bins]), &dev);
        let copied = p.matmul(targets).reshape([b, t, bins]);
        let gate = sigmoid(copy.gate.forward(q)); // [B, T, 1]
        let mixed = softmax(logits, 2) * gate.clone().neg().add_scalar(1.0) + copied * gate;
        mixed.add_scalar(COPY_FLOOR).log()
    }

    /// `f(τ)`, `[B, cdl_dim]`: the mean of the final hidden states of each trajectory's last
    /// valid action segment through the CDL head. Works on the outputs of either matrix (the
    /// queries are never read, so the trajectory tokens' outputs agree).
    pub fn trajectory_embedding(&self, out: &Output, batch: &Batch) -> Tensor<2> {
        let tokens = out
            .layout
            .tokens(out.hidden.dims()[1] == out.layout.len(true));
        let (b, s) = (batch.batch, tokens.len());
        let n = out.layout.action_len as f32;
        let mut wts = vec![0f32; b * s];
        for bi in 0..b {
            let last = (0..batch.steps)
                .rev()
                .find(|&t| batch.step_valid[bi * batch.steps + t]);
            for (p, tok) in tokens.iter().enumerate() {
                if tok.kind == TokenKind::Action && tok.step.is_some() && tok.step == last {
                    wts[bi * s + p] = 1.0 / n;
                }
            }
        }
        let w = Tensor::<3>::from_data(TensorData::new(wts, [b, 1, s]), &out.hidden.device());
        let pooled = w.matmul(out.hidden.clone());
        let [_, _, width] = pooled.dims();
        self.cdl.forward(pooled.reshape([b, width]))
    }
}

/// Interpolation weights `[rows][total bins]` of the binned features of `values` (rows of
/// `width` numbers whose first entry is feature `first` of the token): for each
/// [`FeatureBins`] its two nearest bins of its dimension, at that dimension's offset in the
/// shared action table.
pub(crate) fn binned_rows(
    values: &[f32],
    width: usize,
    first: usize,
    features: &[crate::config::FeatureBins],
    c: &ModelConfig,
) -> Vec<f32> {
    let total: usize = c.action_bins.iter().sum();
    let mut offsets = Vec::with_capacity(c.action_bins.len());
    let mut acc = 0;
    for &b in &c.action_bins {
        offsets.push(acc);
        acc += b;
    }
    let rows = values.len() / width.max(1);
    let mut out = vec![0f32; rows * total];
    for (r, row) in values.chunks(width.max(1)).enumerate() {
        for f in features {
            let x = row.get(f.feature - first).copied().unwrap_or(0.0);
            let bins = c.action_bins[f.dim];
            let (a, b, wb) = f.interpolate(f64::from(x), bins);
            let base = r * total + offsets[f.dim];
            out[base + a] += (1.0 - wb) as f32;
            out[base + b] += wb as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Attention, Config};
    use crate::data::synthetic;
    use crate::{Trajectory, configs, device};

    /// [`dropout`] while training: every element either 0 or scaled by 1 / (1 - p), kept in
    /// the share 1 - p (within 5 binomial sd), the same mask again after the same seed and a
    /// new one after it, its gradient the mask; the input itself at inference and at p = 0.
    #[test]
    fn dropout_keeps_the_share_it_should_scaled_and_seeded() {
        let dev = device().autodiff();
        let d = DropoutConfig::new(0.25).init();
        let n = 200 * 501; // odd: the last element from a word of its own
        let x = Tensor::<2>::ones([200, 501], &dev).require_grad();
        seed_dropout(7);
        let out = dropout(&d, x.clone());
        let a = values(out.clone());
        let scale = 1.0 / 0.75;
        assert!(a.iter().all(|&v| v == 0.0 || (v - scale).abs() < 1e-6));
        let kept = a.iter().filter(|&&v| v != 0.0).count() as f64;
        let sd = (n as f64 * 0.75 * 0.25).sqrt();
        assert!(
            (kept - 0.75 * n as f64).abs() < 5.0 * sd,
            "{kept} of {n} kept"
        );
        let grad = out.sum().backward();
        let g = values(x.grad(&grad).expect("gradient"));
        assert_eq!(g, a, "the gradient is the mask");
        let again = values(dropout(&d, x.clone()));
        assert_ne!(again, a, "the stream goes on");
        seed_dropout(7);
        assert_eq!(
            values(dropout(&d, x.clone())),
            a,
            "the same seed, the same mask"
        );
        let plain = Tensor::<2>::ones([3, 5], &device());
        assert_eq!(values(dropout(&d, plain)), vec![1.0; 15], "inference");
        let none = DropoutConfig::new(0.0).init();
        assert_eq!(values(dropout(&none, x)), vec![1.0; n], "p = 0");
    }

    /// Word mentions against their definition: an object token gains row `f` exactly where
    /// its word at id feature `f` is one of its episode's valid prompt tokens (padding and
    /// `<unk>` never), and nothing else changes; the rows start at zero.
    #[test]
    fn word_mentions_add_their_row_where_the_prompt_names_the_word() {
        let mut c = Config::from_toml(configs::TINY, "tiny")
            .expect("tiny")
            .model;
        let plain_c = c.clone();
        c.word_mentions = true;
        c.validate().expect("valid");
        let mut trs = synthetic(&c, 3, 4, 8);
        // A shorter prompt (padding), and an object whose word is the prompt's `<unk>`.
        trs[0].prompt.truncate(1);
        trs[1].prompt.push(1);
        for s in &mut trs[1].steps {
            s.objects[0][0] = 1.0;
        }
        let refs: Vec<&Trajectory> = trs.iter().collect();
        let mut batch = Batch::new(&refs, &c).expect("batch");
        let k = c.object_id_features;
        // A padded prompt slot holding an object's word (not valid: never a mention).
        let l = batch.prompt_len;
        assert!(!batch.prompt_valid[l - 1], "episode 0's prompt is padded");
        let unnamed = trs[0].steps[0]
            .objects
            .iter()
            .flat_map(|o| o[..k].iter().map(|&v| v as u32))
            .find(|&id| id > 1 && !trs[0].prompt.contains(&id))
            .expect("an object word the cut prompt does not name");
        batch.prompt[l - 1] = i64::from(unnamed);
        let got = Astra::mentions(&batch, k);
        let (t, o) = (batch.steps, batch.objects);
        let mut want = vec![0.0f32; got.len()];
        for (bi, tr) in trs.iter().enumerate() {
            for (ti, s) in tr.steps.iter().enumerate() {
                for (oi, obj) in s.objects.iter().enumerate() {
                    for f in 0..k {
                        let id = obj[f] as u32;
                        if id > 1 && tr.prompt.contains(&id) {
                            want[((bi * t + ti) * o + oi) * k + f] = 1.0;
                        }
                    }
                }
            }
        }
        assert_eq!(got, want);
        let named = want.iter().filter(|&&m| m > 0.0).count();
        assert!(named > 0 && named < want.len(), "{named} of {}", want.len());
        let dev = device();
        let mut model = Astra::seeded(&c, 4, &dev).expect("model");
        // The same seed draws the same other weights: the rows come last and draw nothing.
        let plain = Astra::seeded(&plain_c, 4, &dev).expect("plain");
        let same = values(model.embed_states(&batch, 0)) == values(plain.embed_states(&batch, 0));
        assert!(same, "zero rows: the model without them");
        let w = c.width;
        let rows: Vec<f32> = (0..k * w)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) / 7.0)
            .collect();
        model.mention = Some(Param::from_tensor(Tensor::<2>::from_data(
            TensorData::new(rows.clone(), [k, w]),
            &dev,
        )));
        let (with, without) = (
            values(model.embed_states(&batch, 0)),
            values(plain.embed_states(&batch, 0)),
        );
        let m = o + 1;
        for bi in 0..batch.batch {
            for ti in 0..t {
                for tok in 0..m {
                    for x in 0..w {
                        let i = ((bi * t + ti) * m + tok) * w + x;
                        let added: f32 = if tok < o {
                            (0..k)
                                .map(|f| want[((bi * t + ti) * o + tok) * k + f] * rows[f * w + x])
                                .sum()
                        } else {
                            0.0
                        };
                        assert!(
                            (with[i] - without[i] - added).abs() < 1e-5,
                            "episode {bi} step {ti} token {tok}"
                        );
                    }
                }
            }
        }
    }

    /// Mention positions against their definition: an object token gains row `p` of the
    /// position table once for each of its mentioned words whose first valid occurrence in the
    /// prompt is at `p`, and nothing else changes; two objects with the same mentions, one
    /// named by the target's phrase and one by the container's (a word at another position),
    /// get different embeddings; the rows start at zero.
    #[test]
    fn mention_positions_add_the_row_of_each_words_first_place() {
        let mut c = Config::from_toml(configs::TINY, "tiny")
            .expect("tiny")
            .model;
        c.word_mentions = true;
        let plain_c = c.clone();
        c.mention_positions = true;
        c.validate().expect("valid");
        let mut trs = synthetic(&c, 3, 4, 8);
        trs[0].prompt.truncate(2);
        // A word named twice counts at its first place.
        let again = trs[1].prompt[0];
        trs[1].prompt.push(again);
        let refs: Vec<&Trajectory> = trs.iter().collect();
        let batch = Batch::new(&refs, &c).expect("batch");
        let k = c.object_id_features;
        let (l, t, o) = (batch.prompt_len, batch.steps, batch.objects);
        let got = Astra::mention_positions(&batch, k);
        let mut want = vec![0.0f32; batch.batch * t * o * l];
        for (bi, tr) in trs.iter().enumerate() {
            for (ti, s) in tr.steps.iter().enumerate() {
                for (oi, obj) in s.objects.iter().enumerate() {
                    for &v in &obj[..k] {
                        let id = v as u32;
                        if id > 1
                            && let Some(p) = tr.prompt.iter().position(|&w| w == id)
                        {
                            want[((bi * t + ti) * o + oi) * l + p] += 1.0;
                        }
                    }
                }
            }
        }
        assert_eq!(got, want);
        assert!(want.iter().any(|&x| x > 0.0));
        let dev = device();
        let mut model = Astra::seeded(&c, 4, &dev).expect("model");
        let plain = Astra::seeded(&plain_c, 4, &dev).expect("plain");
        assert_eq!(
            values(model.embed_states(&batch, 0)),
            values(plain.embed_states(&batch, 0)),
            "zero rows: the model without them"
        );
        let w = c.width;
        let rows: Vec<f32> = (0..c.max_prompt_len * w)
            .map(|i| ((i * 29 % 17) as f32 - 8.0) / 9.0)
            .collect();
        model.mention_position = Some(Param::from_tensor(Tensor::<2>::from_data(
            TensorData::new(rows.clone(), [c.max_prompt_len, w]),
            &dev,
        )));
        let (with, without) = (
            values(model.embed_states(&batch, 0)),
            values(plain.embed_states(&batch, 0)),
        );
        let m = o + 1;
        for bi in 0..batch.batch {
            for ti in 0..t {
                for tok in 0..m {
                    for x in 0..w {
                        let i = ((bi * t + ti) * m + tok) * w + x;
                        let added: f32 = if tok < o {
                            (0..l)
                                .map(|p| want[((bi * t + ti) * o + tok) * l + p] * rows[p * w + x])
                                .sum()
                        } else {
                            0.0
                        };
                        assert!(
                            (with[i] - without[i] - added).abs() < 1e-4,
                            "episode {bi} step {ti} token {tok}"
                        );
                    }
                }
            }
        }
        // The same mentions at other places: different embeddings, the same without positions.
        let mut swapped = batch.clone();
        for (bi, tr) in trs.iter().enumerate() {
            let row = &mut swapped.prompt[bi * l..(bi + 1) * l];
            let n = tr.prompt.len().min(l);
            row[..n].reverse();
        }
        assert_ne!(
            values(model.embed_states(&swapped, 0)),
            values(model.embed_states(&batch, 0)),
            "positions tell a word's place"
        );
        let plain_m = Astra::seeded(&plain_c, 4, &dev).expect("plain");
        assert_eq!(
            values(plain_m.embed_states(&swapped, 0)),
            values(plain_m.embed_states(&batch, 0)),
            "mentions alone do not"
        );
    }

    /// With `-inf` as the masked value a row that reads nothing would turn the softmax into
    /// NaN: every row of the additive mask, padded tokens' included, must allow a key, and a
    /// forward pass over a padded batch stays finite everywhere.
    #[test]
    fn no_mask_row_is_empty_and_padded_batches_stay_finite() {
        for attention in [Attention::Trajectory, Attention::Causal] {
            for decoding in [Decoding::Queries, Decoding::Autoregressive] {
                let mut c = Config::from_toml(configs::TINY, "tiny")
                    .expect("tiny")
                    .model;
                c.attention = attention;
                c.decoding = decoding;
                let mut trs = synthetic(&c, 3, 5, 4);
                // Different prompt lengths, object counts and step counts: padding of each kind.
                trs[0].prompt.truncate(1);
                trs[1].steps.truncate(2);
                for s in &mut trs[2].steps {
                    s.objects.truncate(1);
                }
                let refs: Vec<&Trajectory> = trs.iter().collect();
                let batch = Batch::new(&refs, &c).expect("batch");
                let model = Astra::seeded(&c, 3, &device()).expect("model");
                for decode in [true, false] {
                    let layout = model.layout(&batch);
                    let structure = if decode {
                        layout.decoding()
                    } else {
                        layout.encoding()
                    };
                    let mask = model.additive_mask(
                        &structure,
                        &model.key_valid(&batch, decode),
                        batch.batch,
                    );
                    let [b, _, n, s] = mask.dims();
                    let v = mask
                        .into_data()
                        .convert::<f32>()
                        .try_into_vec::<f32>()
                        .expect("f32");
                    for (r, row) in v.chunks(s).enumerate() {
                        assert!(
                            row.iter().any(|x| x.is_finite()),
                            "{attention:?}/{decoding:?} decode {decode}: row {} of episode {} reads nothing",
                            r % n,
                            r / n
                        );
                    }
                    assert_eq!(v.len(), b * n * s);
                    let out = model.forward(&batch, decode);
                    let h = out
                        .hidden
                        .into_data()
                        .convert::<f32>()
                        .try_into_vec::<f32>()
                        .expect("f32");
                    assert!(h.iter().all(|x| x.is_finite()), "non-finite hidden state");
                }
            }
        }
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32")
    }

    /// A fresh word (an id past the vocabulary, [`Batch::fresh`]) embeds as its given vector:
    /// with the vector of word `w`'s table row in place of `w` everywhere, the forward pass is
    /// the same; and no gradient reaches the row of a word the batch only holds as fresh,
    /// while the rows of the words it still holds get one.
    #[test]
    fn a_fresh_word_embeds_as_its_vector_and_no_gradient_reaches_its_row() {
        use burn::optim::GradientsParams;
        let c = Config::from_toml(configs::TINY, "tiny")
            .expect("tiny")
            .model;
        let mut trs = synthetic(&c, 2, 3, 5);
        // Word 5 in the prompt and as the colour of the first object of every step.
        for t in &mut trs {
            t.prompt[1] = 5;
            for s in &mut t.steps {
                s.objects[0][1] = 5.0;
            }
        }
        let kept = trs[0].prompt[0] as usize;
        assert_ne!(kept, 5);
        let refs: Vec<&Trajectory> = trs.iter().collect();
        let batch = Batch::new(&refs, &c).expect("batch");
        let dev = device().autodiff();
        let model = Astra::seeded(&c, 4, &dev).expect("model");
        let row5 = values(model.word.weight.val().narrow(0, 5, 1));
        let mut fresh = batch.clone();
        let id = c.vocab_size as i64;
        for v in fresh.prompt.iter_mut().chain(fresh.object_ids.iter_mut()) {
            if *v == 5 {
                *v = id;
            }
        }
        assert_ne!(fresh.prompt, batch.prompt);
        assert_ne!(fresh.object_ids, batch.object_ids);
        fresh.fresh = row5;
        let a = values(model.forward(&batch, true).logits[0].clone());
        let out = model.forward(&fresh, true);
        let b = values(out.logits[0].clone());
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
        // A vector other than the row changes the output (the fresh table is read).
        let mut other = fresh.clone();
        other.fresh = vec![0.5; c.width];
        let o = values(model.forward(&other, true).logits[0].clone());
        assert!(a.iter().zip(&o).any(|(x, y)| (x - y).abs() > 1e-4));
        let loss = out
            .logits
            .into_iter()
            .map(|l| l.sum())
            .reduce(|x, y| x + y)
            .expect("heads");
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let g = values(
            grads
                .get::<2>(model.word.weight.id)
                .expect("the word table has a gradient"),
        );
        let w = c.width;
        assert!(
            g[5 * w..6 * w].iter().all(|&x| x == 0.0),
            "the fresh word's row trained"
        );
        assert!(
            g[kept * w..(kept + 1) * w].iter().any(|&x| x != 0.0),
            "a word still in the batch has no gradient"
        );
    }

    /// The tiny configuration with copy heads: dimension 0 points at two features (4 and 6),
    /// dimension 1 at one (5), the rest have none.
    fn copying() -> ModelConfig {
        let mut c = Config::from_toml(configs::TINY, "tiny")
            .expect("tiny")
            .model;
        let fb = |feature, dim| crate::config::FeatureBins {
            feature,
            dim,
            lo: 0.0,
            hi: 1.0,
            circular: false,
        };
        c.object_bins = vec![fb(4, 0), fb(6, 0), fb(5, 1)];
        c.tie_heads = true;
        c.copy_heads = true;
        c.validate().expect("valid");
        c
    }

    fn set_gate(model: &mut Astra, bias: f32) {
        let dev = model.device();
        let copy = model.copy.as_mut().expect("copy heads");
        copy.gate.bias = Some(Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(vec![bias], [1]),
            &dev,
        )));
    }

    /// The copy heads against their definition on a padded batch: the dimensions no feature
    /// maps onto are the plain model's logits exactly; with the gate closed each mixed
    /// dimension is the plain classifier's softmax; with the gate open and a pointer that
    /// cannot tell pairs apart (zero keys, no feature rows) it is the mean of the valid
    /// objects' two-bin interpolations of the features, nothing on a padded object's.
    #[test]
    fn copy_heads_mix_the_classifier_with_the_bins_of_the_pointed_features() {
        let c = copying();
        let mut plain_c = c.clone();
        plain_c.copy_heads = false;
        let mut trs = synthetic(&c, 3, 4, 11);
        trs[2].steps.truncate(2);
        let refs: Vec<&Trajectory> = trs.iter().collect();
        let batch = Batch::new(&refs, &c).expect("batch");
        assert!(
            batch.object_valid.iter().any(|v| !v),
            "no padded object to ignore"
        );
        let dev = device();
        let plain = Astra::seeded(&plain_c, 3, &dev).expect("plain");
        let base = plain.forward(&batch, true);
        let mut model = Astra::seeded(&c, 3, &dev).expect("copying");
        let exp = |v: Vec<f32>| -> Vec<f32> { v.into_iter().map(f32::exp).collect() };
        let (b, t, o) = (batch.batch, batch.steps, batch.objects);
        let nf = c.object_numeric_features();
        // Unmixed dimensions: the very same numbers (the copy heads draw their weights last).
        let out = model.forward(&batch, true);
        for d in 2..c.action_dims() {
            assert_eq!(
                values(out.logits[d].clone()),
                values(base.logits[d].clone()),
                "dim {d}"
            );
        }
        set_gate(&mut model, -60.0);
        let closed = model.forward(&batch, true);
        for d in 0..2 {
            let p = values(softmax(base.logits[d].clone(), 2));
            let q = exp(values(closed.logits[d].clone()));
            for (x, y) in p.iter().zip(&q) {
                assert!((x + COPY_FLOOR - y).abs() < 1e-5, "dim {d}: {x} vs {y}");
            }
        }
        set_gate(&mut model, 60.0);
        let copy = model.copy.as_mut().expect("copy heads");
        let w = c.width;
        copy.key.weight = Param::from_tensor(Tensor::<2>::zeros([w, w], &dev));
        copy.key.bias = Some(Param::from_tensor(Tensor::<1>::zeros([w], &dev)));
        copy.feature = Param::from_tensor(Tensor::<2>::zeros([3, w], &dev));
        let open = model.forward(&batch, true);
        // Feature 6 excluded: dimension 0 points at feature 4 alone.
        model.config.copy_exclude = vec![6];
        let skipping = model.forward(&batch, true);
        for (d, feats, open) in [
            (0usize, vec![4usize, 6], &open),
            (1, vec![5], &open),
            (0, vec![4], &skipping),
        ] {
            let bins = c.action_bins[d];
            let q = exp(values(open.logits[d].clone()));
            for r in 0..b * t {
                let valid = &batch.object_valid[r * o..(r + 1) * o];
                let n = valid.iter().filter(|&&v| v).count() * feats.len();
                let mut want = vec![COPY_FLOOR; bins];
                for (oi, _) in valid.iter().enumerate().filter(|(_, v)| **v) {
                    for &f in &feats {
                        let x = batch.object_numeric[(r * o + oi) * nf + f - c.object_id_features];
                        let fb = c.object_bins.iter().find(|g| g.feature == f).expect("f");
                        let (a1, a2, wb) = fb.interpolate(f64::from(x), bins);
                        want[a1] += (1.0 - wb) as f32 / n as f32;
                        want[a2] += wb as f32 / n as f32;
                    }
                }
                let got = &q[r * bins..(r + 1) * bins];
                for (x, y) in want.iter().zip(got) {
                    assert!((x - y).abs() < 1e-5, "dim {d} row {r}: {want:?} vs {got:?}");
                }
            }
        }
    }

    /// Every copy parameter learns from behaviour cloning, under either decoding, and the
    /// copy heads need binned features.
    #[test]
    fn copy_heads_learn_and_are_refused_where_they_cannot_work() {
        use burn::optim::GradientsParams;
        for decoding in [Decoding::Queries, Decoding::Autoregressive] {
            let mut c = copying();
            c.decoding = decoding;
            c.validate().expect("copy heads under either decoding");
            let trs = synthetic(&c, 3, 4, 12);
            let refs: Vec<&Trajectory> = trs.iter().collect();
            let batch = Batch::new(&refs, &c).expect("batch");
            let dev = device().autodiff();
            let model = Astra::seeded(&c, 5, &dev).expect("model");
            let (bc, _) = crate::loss::behaviour_cloning(&model.forward(&batch, true), &batch);
            let grads = GradientsParams::from_grads(bc.backward(), &model);
            let copy = model.copy.as_ref().expect("copy heads");
            let nonzero =
                |g: Option<Tensor<2>>| g.is_some_and(|g| values(g).iter().any(|x| *x != 0.0));
            for (name, g) in [
                ("query", grads.get::<2>(copy.query.weight.id)),
                ("key", grads.get::<2>(copy.key.weight.id)),
                ("feature", grads.get::<2>(copy.feature.id)),
                ("gate", grads.get::<2>(copy.gate.weight.id)),
            ] {
                assert!(nonzero(g), "{decoding:?}: no gradient for copy.{name}");
            }
        }
        let c = copying();
        let mut unbinned = c.clone();
        unbinned.copy_exclude = vec![7];
        let e = unbinned.validate().expect_err("not binned").to_string();
        assert!(e.contains("copy_exclude") && e.contains("feature 7"), "{e}");
        let mut nobins = c;
        nobins.object_bins.clear();
        let e = nobins.validate().expect_err("no bins").to_string();
        assert!(e.contains("copy_heads") && e.contains("object_bins"), "{e}");
    }
}
