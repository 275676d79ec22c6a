//! Small-batch inference kernels: the transformer blocks of a decision without burn.
//!
//! A decision feeds about twenty new tokens per episode through the 19M model. At that row
//! count a general matrix multiply is memory- and packing-bound (burn's flex backend, through
//! the `gemm` crate, reaches about 40 GFLOPS here, so the 0.76 GFLOP of a decision took
//! 20 ms). [`Engine`] holds the weights of the blocks, the final norm and the action heads
//! packed once into column blocks of [`BLOCK`] contiguous columns (each block `[k][BLOCK]`,
//! read front to back), multiplies with register tiles of [`ROWS`] rows × [`BLOCK`] columns,
//! splits the column blocks over rayon's threads, and keeps the KV cache as immutable
//! [`Segment`]s (one per fed chunk of tokens), so forking a session copies no cache.
//!
//! The kernels are written once, generically, and compiled three times: for AVX-512, for
//! AVX2 + FMA, and for the baseline target; the CPU is asked once at run time. On other
//! architectures the baseline version is used (with fused multiply-adds where the target has
//! them).
//!
//! Numerically the engine computes what [`crate::model::Block::forward`] computes, in another
//! summation order and with a rational approximation of `erf` in GELU (Eigen's, a few ulp
//! from libm's on [-4, 4]; exact ±1 beyond). `tests/model.rs` checks that every decision of a
//! session agrees with burn's full forward pass to 1e-5 for all four attention/decoding
//! combinations.

use std::ops::Range;
use std::sync::{Arc, OnceLock};

use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::tensor::Tensor;
use rayon::prelude::*;

use crate::model::Astra;

/// Columns per packed weight block.
pub const BLOCK: usize = 64;
/// Rows per register tile.
pub const ROWS: usize = 6;
/// Multiply-accumulates below which a product stays on the calling thread.
const PARALLEL_MACS: usize = 1 << 18;

/// The instruction set the kernels run with, chosen once per process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// x86-64 with AVX-512F and FMA.
    Avx512,
    /// x86-64 with AVX2 and FMA.
    Avx2,
    /// The compilation target's baseline.
    Baseline,
}

/// The instruction set this CPU gives the kernels.
pub fn isa() -> Isa {
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx2;
            }
        }
        Isa::Baseline
    })
}

/// `a * b + c`, fused where the instruction set has it.
#[inline(always)]
fn fmadd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Whether the baseline target has fused multiply-adds (so `mul_add` is an instruction,
/// not a library call).
const BASELINE_FMA: bool = cfg!(any(target_feature = "fma", target_arch = "aarch64"));

/// Defines `$name(isa, args…)`, which runs `$body` (an `#[inline(always)]` generic function
/// whose first const parameter says whether `mul_add` is fused) compiled for the best
/// instruction set; `[$c512, $c256, $cbase]` are further const arguments per instruction set
/// (the register tile of the matrix kernel), if the body takes any.
macro_rules! dispatch {
    ($name:ident, $body:ident $([$c512:expr, $c256:expr, $cbase:expr])?, ($($arg:ident: $ty:ty),*) -> $ret:ty) => {
        fn $name(isa: Isa, $($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                unsafe fn avx512($($arg: $ty),*) -> $ret {
                    $body::<true $(, $c512)?>($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) -> $ret {
                    $body::<true $(, $c256)?>($($arg),*)
                }
                match isa {
                    // SAFETY: `isa()` returns these only where the CPU has the features.
                    Isa::Avx512 => return unsafe { avx512($($arg),*) },
                    Isa::Avx2 => return unsafe { avx2($($arg),*) },
                    Isa::Baseline => {}
                }
            }
            let _ = isa;
            $body::<BASELINE_FMA $(, $cbase)?>($($arg),*)
        }
    };
}

/// Rows `r0..r0 + R` of one column block: `C` columns from `c0` of `x · W + b`.
#[inline(always)]
fn tile<const FMA: bool, const C: usize, const R: usize>(
    x: &[f32],
    r0: usize,
    k: usize,
    w: &[f32],
    bias: &[f32],
    c0: usize,
    out: &mut [f32],
) {
    let b: &[f32; C] = first::<C>(&bias[c0..]);
    let mut acc = [*b; R];
    let x = &x[r0 * k..(r0 + R) * k];
    for kk in 0..k {
        let wr = first::<C>(&w[kk * BLOCK + c0..]);
        for (r, a) in acc.iter_mut().enumerate() {
            let xv = x[r * k + kk];
            for c in 0..C {
                a[c] = fmadd::<FMA>(xv, wr[c], a[c]);
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        let o = (r0 + r) * BLOCK + c0;
        out[o..o + C].copy_from_slice(a);
    }
}

/// The first `C` values of `v` as an array reference (`v` is a packed block, long enough by
/// construction).
#[inline(always)]
fn first<const C: usize>(v: &[f32]) -> &[f32; C] {
    v.first_chunk::<C>()
        .expect("a packed block holds BLOCK columns per row")
}

/// One column block of `x · W + b` for every row: `x` `[rows][k]`, `w` the block `[k][BLOCK]`,
/// `bias` `[BLOCK]`; writes `out` `[rows][BLOCK]`. `C` columns per register tile: the
/// `ROWS × C` accumulators have to fit the instruction set's registers.
#[inline(always)]
fn block_kernel<const FMA: bool, const C: usize>(
    x: &[f32],
    rows: usize,
    k: usize,
    w: &[f32],
    bias: &[f32],
    out: &mut [f32],
) {
    for c0 in (0..BLOCK).step_by(C) {
        let mut r0 = 0;
        while r0 + ROWS <= rows {
            tile::<FMA, C, ROWS>(x, r0, k, w, bias, c0, out);
            r0 += ROWS;
        }
        match rows - r0 {
            1 => tile::<FMA, C, 1>(x, r0, k, w, bias, c0, out),
            2 => tile::<FMA, C, 2>(x, r0, k, w, bias, c0, out),
            3 => tile::<FMA, C, 3>(x, r0, k, w, bias, c0, out),
            4 => tile::<FMA, C, 4>(x, r0, k, w, bias, c0, out),
            5 => tile::<FMA, C, 5>(x, r0, k, w, bias, c0, out),
            _ => {}
        }
    }
}

// [`block_kernel`] for the best instruction set: 64 columns (4 registers) per row with
// AVX-512, 16 (2) with AVX2, 8 on the baseline.
dispatch!(block_product, block_kernel [64, 16, 8], (x: &[f32], rows: usize, k: usize, w: &[f32], bias: &[f32], out: &mut [f32]) -> ());

/// A linear layer `y = x · W + b` packed into column blocks.
#[derive(Clone, Debug)]
pub struct Packed {
    k: usize,
    n: usize,
    /// `[ceil(n / BLOCK)][k][BLOCK]`, zero past column `n`.
    w: Vec<f32>,
    /// `[ceil(n / BLOCK) · BLOCK]`, zero past `n`.
    bias: Vec<f32>,
}

/// A tensor's values as `f32`, in row-major order.
/// The softmax of `x`.
fn softmax(x: &[f32]) -> Vec<f32> {
    let max = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = x.iter().map(|v| (v - max).exp()).collect();
    let sum: f32 = e.iter().sum();
    e.into_iter().map(|v| v / sum).collect()
}

pub(crate) fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap_or_default()
}

impl Packed {
    /// Packs `weights` (`[k][n]` row-major, as burn's `Linear` stores it) and `bias` (`[n]`).
    pub fn new(weights: &[f32], bias: &[f32], k: usize, n: usize) -> Self {
        assert_eq!(weights.len(), k * n, "weights are not [k, n]");
        assert_eq!(bias.len(), n, "bias is not [n]");
        let blocks = n.div_ceil(BLOCK);
        let mut w = vec![0f32; blocks * k * BLOCK];
        for kk in 0..k {
            for j in 0..n {
                w[(j / BLOCK) * k * BLOCK + kk * BLOCK + j % BLOCK] = weights[kk * n + j];
            }
        }
        let mut b = vec![0f32; blocks * BLOCK];
        b[..n].copy_from_slice(bias);
        Self { k, n, w, bias: b }
    }

    /// Packs burn linear layers side by side (their outputs concatenated).
    pub(crate) fn from_linears(layers: &[&Linear]) -> Self {
        let mut k = 0;
        let mut parts = Vec::new();
        for l in layers {
            let [kk, n] = l.weight.dims();
            k = kk;
            let w = values(l.weight.val());
            let b = l
                .bias
                .as_ref()
                .map_or_else(|| vec![0.0; n], |b| values(b.val()));
            parts.push((w, b, n));
        }
        let n: usize = parts.iter().map(|p| p.2).sum();
        let mut w = vec![0f32; k * n];
        let mut b = Vec::with_capacity(n);
        let mut off = 0;
        for (pw, pb, pn) in &parts {
            for kk in 0..k {
                w[kk * n + off..kk * n + off + pn].copy_from_slice(&pw[kk * pn..(kk + 1) * pn]);
            }
            b.extend_from_slice(pb);
            off += pn;
        }
        Self::new(&w, &b, k, n)
    }

    /// Inputs per row.
    pub fn inputs(&self) -> usize {
        self.k
    }

    /// Outputs per row.
    pub fn outputs(&self) -> usize {
        self.n
    }

    /// `x` `[rows][k]` → `[rows][n]`.
    pub fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        self.forward_with(isa(), x, rows)
    }

    /// [`Self::forward`] with the kernels of `isa` (which the CPU must have).
    fn forward_with(&self, isa: Isa, x: &[f32], rows: usize) -> Vec<f32> {
        assert_eq!(x.len(), rows * self.k, "input is not [rows, k]");
        let (k, n) = (self.k, self.n);
        let blocks = n.div_ceil(BLOCK);
        let one = |bi: usize| {
            let mut out = vec![0f32; rows * BLOCK];
            let w = &self.w[bi * k * BLOCK..(bi + 1) * k * BLOCK];
            let bias = &self.bias[bi * BLOCK..(bi + 1) * BLOCK];
            block_product(isa, x, rows, k, w, bias, &mut out);
            out
        };
        let outs: Vec<Vec<f32>> = if rows * k * n >= PARALLEL_MACS && blocks > 1 {
            (0..blocks).into_par_iter().map(one).collect()
        } else {
            (0..blocks).map(one).collect()
        };
        let mut y = vec![0f32; rows * n];
        for (bi, out) in outs.iter().enumerate() {
            let j0 = bi * BLOCK;
            let cols = BLOCK.min(n - j0);
            for r in 0..rows {
                y[r * n + j0..r * n + j0 + cols].copy_from_slice(&out[r * BLOCK..r * BLOCK + cols]);
            }
        }
        y
    }
}

/// Layer normalisation over the last axis.
#[derive(Clone, Debug)]
pub struct Norm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
    epsilon: f32,
}

impl Norm {
    /// burn's layer norm (the model builds every norm with [`LayerNormConfig`]'s epsilon).
    pub(crate) fn from_layer_norm(l: &LayerNorm) -> Self {
        let gamma = values(l.gamma.val());
        let beta = l
            .beta
            .as_ref()
            .map_or_else(|| vec![0.0; gamma.len()], |b| values(b.val()));
        Self {
            epsilon: LayerNormConfig::new(gamma.len()).epsilon as f32,
            gamma,
            beta,
        }
    }

    /// Normalises every row of `x` (`[rows][width]`).
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        let w = self.gamma.len();
        let mut y = vec![0f32; x.len()];
        for (row, out) in x.chunks_exact(w).zip(y.chunks_exact_mut(w)) {
            let mean = lane_sum(row) / w as f32;
            let mut sq = [0f32; 16];
            for chunk in row.chunks(16) {
                for (s, v) in sq.iter_mut().zip(chunk) {
                    *s += (v - mean) * (v - mean);
                }
            }
            let var = sq.iter().sum::<f32>() / w as f32;
            let inv = 1.0 / (var + self.epsilon).sqrt();
            for (((o, v), g), b) in out.iter_mut().zip(row).zip(&self.gamma).zip(&self.beta) {
                *o = (v - mean) * inv * g + b;
            }
        }
        y
    }
}

/// Sum with 16 independent lanes (vectorisable).
fn lane_sum(v: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    for chunk in v.chunks(16) {
        for (a, x) in acc.iter_mut().zip(chunk) {
            *a += x;
        }
    }
    acc.iter().sum()
}

/// `erf(x)`: Eigen's rational approximation on [-4, 4] (±1 outside); Eigen's coefficients as
/// published (f32 rounds them).
#[inline(always)]
#[allow(clippy::excessive_precision)]
fn erf<const FMA: bool>(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let mut p = -2.72614225801306e-10_f32;
    for c in [
        2.77068142495902e-08,
        -2.10102402082508e-06,
        -5.69250639462346e-05,
        -7.34990630326855e-04,
        -2.95459980854025e-03,
        -1.60960333262415e-02,
    ] {
        p = fmadd::<FMA>(p, x2, c);
    }
    let mut q = -1.45660718464996e-05_f32;
    for c in [
        -2.13374055278905e-04,
        -1.68282697438203e-03,
        -7.37332916720468e-03,
        -1.42647390514189e-02,
    ] {
        q = fmadd::<FMA>(q, x2, c);
    }
    x * p / q
}

/// GELU with the exact (erf) form, in place.
#[inline(always)]
fn gelu_kernel<const FMA: bool>(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = 0.5 * *v * (1.0 + erf::<FMA>(*v * std::f32::consts::FRAC_1_SQRT_2));
    }
}

dispatch!(gelu_in_place, gelu_kernel, (x: &mut [f32]) -> ());

/// `GELU(x) = x/2 · (1 + erf(x/√2))` in place.
pub fn gelu(x: &mut [f32]) {
    gelu_in_place(isa(), x);
}

/// `erf` as the engine's GELU computes it (for tests).
pub fn erf_approx(x: f32) -> f32 {
    erf::<BASELINE_FMA>(x)
}

/// Keys and values of a chunk of fed tokens, per layer `[B][len][W]` each. Immutable once
/// made: sessions share them.
#[derive(Debug)]
pub struct Segment {
    len: usize,
    kv: Vec<(Vec<f32>, Vec<f32>)>,
}

impl Segment {
    /// Tokens per episode.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether it holds no token.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// New tokens for [`Engine::feed`].
#[derive(Debug)]
pub struct Chunk<'a> {
    /// Their embeddings, `[B][n][W]`.
    pub x: Vec<f32>,
    /// Episodes `B`.
    pub episodes: usize,
    /// New tokens per episode `n`.
    pub tokens: usize,
    /// Additive attention mask `[B][n][S]`, S = cached + n tokens (0 allowed, very negative
    /// masked).
    pub mask: &'a [f32],
    /// The tokens whose final hidden states are wanted.
    pub read: Range<usize>,
    /// The leading tokens that stay in the cache.
    pub commit: usize,
}

struct EngineBlock {
    norm1: Norm,
    qkv: Packed,
    output: Packed,
    norm2: Norm,
    fc1: Packed,
    fc2: Packed,
}

/// The model's blocks, final norm and action heads packed for inference, plus the model
/// itself (for the token embeddings). Build it once per set of weights and share it
/// ([`crate::Session::start`]); packing the 19M model takes a few tens of milliseconds.
pub struct Engine {
    model: Astra,
    blocks: Vec<EngineBlock>,
    norm: Norm,
    heads: Vec<Packed>,
    copy: Option<CopyWeights>,
    width: usize,
    head_count: usize,
}

/// A copy head's weights as plain rows ([`crate::model::CopyHead`]; linear weights
/// `[in][out]` as burn stores them).
struct CopyWeights {
    query: Vec<f32>,
    query_bias: Vec<f32>,
    key: Vec<f32>,
    key_bias: Vec<f32>,
    /// `[object_bins.len()][W]`.
    feature: Vec<f32>,
    gate: Vec<f32>,
    gate_bias: f32,
}

/// `x·W + b` of one row `x` (`[k]`), `W` `[k][n]`.
fn affine(x: &[f32], w: &[f32], b: &[f32]) -> Vec<f32> {
    let n = b.len();
    let mut out = b.to_vec();
    for (xi, row) in x.iter().zip(w.chunks_exact(n)) {
        for (o, wij) in out.iter_mut().zip(row) {
            *o += xi * wij;
        }
    }
    out
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("layers", &self.blocks.len())
            .field("width", &self.width)
            .field("heads", &self.head_count)
            .finish_non_exhaustive()
    }
}

/// Dot product with 16 independent lanes.
#[inline(always)]
fn dot<const FMA: bool>(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..16 {
            acc[l] = fmadd::<FMA>(x[l], y[l], acc[l]);
        }
    }
    let mut s = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        s = fmadd::<FMA>(*x, *y, s);
    }
    acc.iter().sum::<f32>() + s
}

/// What one head of one episode attends with.
struct HeadJob<'a> {
    /// Query vectors, `[rows][d]` gathered.
    queries: Vec<&'a [f32]>,
    /// Key/value vectors of every key in sequence order.
    keys: Vec<&'a [f32]>,
    values: Vec<&'a [f32]>,
    /// Additive mask rows, one per query, each over the keys.
    mask: Vec<&'a [f32]>,
    scale: f32,
    d: usize,
}

/// Softmax attention of one head: `[rows][d]` context vectors.
#[inline(always)]
fn head_kernel<const FMA: bool>(job: &HeadJob<'_>) -> Vec<f32> {
    let s = job.keys.len();
    let mut out = vec![0f32; job.queries.len() * job.d];
    let mut scores = vec![0f32; s];
    for (qi, q) in job.queries.iter().enumerate() {
        let mut max = f32::NEG_INFINITY;
        for ((sc, k), m) in scores.iter_mut().zip(&job.keys).zip(job.mask[qi]) {
            *sc = if m.is_finite() {
                dot::<FMA>(q, k) * job.scale + m
            } else {
                f32::NEG_INFINITY
            };
            max = max.max(*sc);
        }
        if max == f32::NEG_INFINITY {
            // A row that may read nothing (the model never builds one): attend uniformly
            // rather than divide by zero.
            scores.fill(0.0);
            max = 0.0;
        }
        let mut sum = 0.0;
        for sc in &mut scores {
            *sc = (*sc - max).exp();
            sum += *sc;
        }
        let o = &mut out[qi * job.d..(qi + 1) * job.d];
        for (p, v) in scores.iter().zip(&job.values) {
            let p = p / sum;
            if p != 0.0 {
                for (oo, vv) in o.iter_mut().zip(v.iter()) {
                    *oo = fmadd::<FMA>(p, *vv, *oo);
                }
            }
        }
    }
    out
}

dispatch!(attend_head, head_kernel, (job: &HeadJob<'_>) -> Vec<f32>);

impl Engine {
    /// Packs `model`'s weights (any backend; the engine keeps an inference copy).
    pub fn new(model: &Astra) -> Self {
        let model = model.valid();
        let c = model.config().clone();
        let blocks = model
            .blocks
            .iter()
            .map(|b| EngineBlock {
                norm1: Norm::from_layer_norm(&b.norm1),
                qkv: Packed::from_linears(&[
                    &b.attention.query,
                    &b.attention.key,
                    &b.attention.value,
                ]),
                output: Packed::from_linears(&[&b.attention.output]),
                norm2: Norm::from_layer_norm(&b.norm2),
                fc1: Packed::from_linears(&[&b.fc1]),
                fc2: Packed::from_linears(&[&b.fc2]),
            })
            .collect();
        let norm = Norm::from_layer_norm(&model.norm);
        let heads = model
            .heads
            .iter()
            .enumerate()
            .map(|(d, h)| {
                if !c.tie_heads {
                    return Packed::from_linears(&[h]);
                }
                // logits = h·W + b + h·E_dᵀ: one packed matrix W + E_dᵀ.
                let [k, n] = h.weight.dims();
                let mut w = values(h.weight.val());
                let e = values(model.action_rows(d));
                for kk in 0..k {
                    for j in 0..n {
                        w[kk * n + j] += e[j * k + kk];
                    }
                }
                let b = h
                    .bias
                    .as_ref()
                    .map_or_else(|| vec![0.0; n], |b| values(b.val()));
                Packed::new(&w, &b, k, n)
            })
            .collect();
        let copy = model.copy.as_ref().map(|h| {
            let bias = |l: &Linear| {
                l.bias
                    .as_ref()
                    .map_or_else(|| vec![0.0; l.weight.dims()[1]], |b| values(b.val()))
            };
            CopyWeights {
                query: values(h.query.weight.val()),
                query_bias: bias(&h.query),
                key: values(h.key.weight.val()),
                key_bias: bias(&h.key),
                feature: values(h.feature.val()),
                gate: values(h.gate.weight.val()),
                gate_bias: bias(&h.gate).first().copied().unwrap_or(0.0),
            }
        });
        Self {
            model,
            blocks,
            norm,
            heads,
            copy,
            width: c.width,
            head_count: c.heads,
        }
    }

    /// The model (inference copy) whose weights these are.
    pub fn model(&self) -> &Astra {
        &self.model
    }

    /// Logits of action dimension `dim` for final hidden rows `h` (`[rows][W]`).
    pub fn head(&self, dim: usize, h: &[f32]) -> Vec<f32> {
        let rows = h.len() / self.width;
        self.heads[dim].forward(h, rows)
    }

    /// Whether the model has copy heads ([`crate::config::ModelConfig::copy_heads`]): a
    /// decision then reads its state's object rows too, for [`Self::copy_mix`].
    pub fn has_copy_heads(&self) -> bool {
        self.copy.is_some()
    }

    /// The copy heads' keys of one state's object tokens from their final hidden rows
    /// `objects` (`[O][W]`), shared by every dimension's [`Self::copy_mix`] (empty without
    /// copy heads).
    pub fn copy_keys(&self, objects: &[f32]) -> Vec<Vec<f32>> {
        let Some(cw) = &self.copy else {
            return Vec::new();
        };
        objects
            .chunks_exact(self.width)
            .map(|h| affine(h, &cw.key, &cw.key_bias))
            .collect()
    }

    /// One episode's dimension `dim` through its copy head ([`crate::model::CopyHead`], what
    /// the model's forward pass computes): `logits` (from [`Self::head`]) become the log of
    /// the mixture, from the query's final hidden row `q` (`[W]`), the objects' copy keys
    /// `keys` ([`Self::copy_keys`]), their numeric features `numeric` (`[O][features]`) and
    /// validity. Unchanged without copy heads or for a dimension no feature maps onto.
    pub fn copy_mix(
        &self,
        dim: usize,
        logits: &mut [f32],
        q: &[f32],
        keys: &[Vec<f32>],
        numeric: &[f32],
        valid: &[bool],
    ) {
        let Some(cw) = &self.copy else { return };
        let c = self.model.config();
        let rows = c.copy_rows(dim);
        if rows.is_empty() {
            return;
        }
        let w = self.width;
        let o = valid.len();
        let query = affine(q, &cw.query, &cw.query_bias);
        let scale = 1.0 / (w as f32).sqrt();
        let mut scores = Vec::with_capacity(rows.len() * o);
        for &r in &rows {
            let e = &cw.feature[r * w..(r + 1) * w];
            for (k, &ok) in keys.iter().zip(valid) {
                let dot: f32 = query
                    .iter()
                    .zip(k.iter().zip(e))
                    .map(|(qi, (ki, ei))| qi * (ki + ei))
                    .sum();
                scores.push(dot * scale + if ok { 0.0 } else { -1e4 });
            }
        }
        let p = softmax(&scores);
        let targets = crate::model::copy_targets(c, dim, &rows, numeric, valid, o);
        let bins = logits.len();
        let mut copied = vec![0f32; bins];
        for (pi, row) in p.iter().zip(targets.chunks_exact(bins)) {
            for (ci, t) in copied.iter_mut().zip(row) {
                *ci += pi * t;
            }
        }
        let g: f32 = q.iter().zip(&cw.gate).map(|(a, b)| a * b).sum::<f32>() + cw.gate_bias;
        let gate = 1.0 / (1.0 + (-g).exp());
        let generated = softmax(logits);
        for ((l, pg), pc) in logits.iter_mut().zip(&generated).zip(&copied) {
            *l = (pg * (1.0 - gate) + pc * gate + crate::model::COPY_FLOOR).ln();
        }
    }

    /// Feeds a [`Chunk`] of new tokens after the cached `segments`. Returns the new segment
    /// holding the keys and values of the chunk's first `commit` tokens, and the final
    /// (normalised) hidden states of its `read` tokens, `[B][read.len()][W]`. Only what those
    /// outputs need is computed: the last layer runs its attention, output projection and MLP
    /// for the `read` rows alone.
    pub fn feed(&self, segments: &[Arc<Segment>], chunk: Chunk<'_>) -> (Segment, Vec<f32>) {
        let Chunk {
            x,
            episodes: b,
            tokens: n,
            mask,
            read,
            commit,
        } = chunk;
        let w = self.width;
        let heads = self.head_count;
        let d = w / heads;
        let cached: usize = segments.iter().map(|s| s.len).sum();
        let s = cached + n;
        assert_eq!(x.len(), b * n * w, "x is not [B, n, W]");
        assert_eq!(mask.len(), b * n * s, "mask is not [B, n, S]");
        let isa = isa();
        let scale = 1.0 / (d as f32).sqrt();
        let layers = self.blocks.len();
        let mut x = x;
        let mut kv = Vec::with_capacity(layers);
        // Every layer computes keys and values for all n rows; the last one goes on with the
        // `read` rows only.
        let all: Vec<usize> = (0..n).collect();
        let last: Vec<usize> = read.collect();
        for (li, block) in self.blocks.iter().enumerate() {
            let next = if li + 1 == layers { &last } else { &all };
            let nn = next.len();
            let h = block.norm1.forward(&x);
            let qkv = block.qkv.forward(&h, b * n);
            let row = |bi: usize, i: usize| &qkv[(bi * n + i) * 3 * w..(bi * n + i + 1) * 3 * w];
            let jobs: Vec<HeadJob<'_>> = (0..b)
                .flat_map(|bi| (0..heads).map(move |hh| (bi, hh)))
                .map(|(bi, hh)| {
                    let (lo, hi) = (hh * d, (hh + 1) * d);
                    let mut keys = Vec::with_capacity(s);
                    let mut values = Vec::with_capacity(s);
                    for seg in segments {
                        let (sk, sv) = &seg.kv[li];
                        for t in 0..seg.len {
                            let o = (bi * seg.len + t) * w;
                            keys.push(&sk[o + lo..o + hi]);
                            values.push(&sv[o + lo..o + hi]);
                        }
                    }
                    for i in 0..n {
                        let r = row(bi, i);
                        keys.push(&r[w + lo..w + hi]);
                        values.push(&r[2 * w + lo..2 * w + hi]);
                    }
                    HeadJob {
                        queries: next.iter().map(|&i| &row(bi, i)[lo..hi]).collect(),
                        keys,
                        values,
                        mask: next
                            .iter()
                            .map(|&i| &mask[(bi * n + i) * s..(bi * n + i + 1) * s])
                            .collect(),
                        scale,
                        d,
                    }
                })
                .collect();
            let parts: Vec<Vec<f32>> = if nn * s * d * heads * b >= PARALLEL_MACS / 4 {
                jobs.par_iter().map(|j| attend_head(isa, j)).collect()
            } else {
                jobs.iter().map(|j| attend_head(isa, j)).collect()
            };
            let mut ctx = vec![0f32; b * nn * w];
            for (ji, part) in parts.iter().enumerate() {
                let (bi, hh) = (ji / heads, ji % heads);
                for q in 0..nn {
                    let o = (bi * nn + q) * w + hh * d;
                    ctx[o..o + d].copy_from_slice(&part[q * d..(q + 1) * d]);
                }
            }
            // The committed tokens' keys and values stay.
            let mut keys = Vec::with_capacity(b * commit * w);
            let mut values = Vec::with_capacity(b * commit * w);
            for bi in 0..b {
                for i in 0..commit {
                    let r = row(bi, i);
                    keys.extend_from_slice(&r[w..2 * w]);
                    values.extend_from_slice(&r[2 * w..3 * w]);
                }
            }
            kv.push((keys, values));
            // The residual stream of the rows that go on.
            let mut xn = Vec::with_capacity(b * nn * w);
            for bi in 0..b {
                for &i in next {
                    xn.extend_from_slice(&x[(bi * n + i) * w..(bi * n + i + 1) * w]);
                }
            }
            let rows = b * nn;
            let attn = block.output.forward(&ctx, rows);
            for (xv, a) in xn.iter_mut().zip(&attn) {
                *xv += a;
            }
            let h2 = block.norm2.forward(&xn);
            let mut f = block.fc1.forward(&h2, rows);
            gelu_in_place(isa, &mut f);
            let m = block.fc2.forward(&f, rows);
            for (xv, a) in xn.iter_mut().zip(&m) {
                *xv += a;
            }
            x = xn;
        }
        (Segment { len: commit, kv }, self.norm.forward(&x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_product_equals_the_definition() {
        // Odd sizes: a partial column block and a partial row tile.
        for (rows, k, n) in [(1, 3, 5), (7, 33, 70), (13, 64, 128), (20, 17, 2)] {
            let wt: Vec<f32> = (0..k * n)
                .map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0)
                .collect();
            let bias: Vec<f32> = (0..n).map(|i| i as f32 * 0.01).collect();
            let x: Vec<f32> = (0..rows * k)
                .map(|i| ((i * 13 % 29) as f32 - 14.0) / 7.0)
                .collect();
            let p = Packed::new(&wt, &bias, k, n);
            for isa in available() {
                let y = p.forward_with(isa, &x, rows);
                for r in 0..rows {
                    for j in 0..n {
                        let e: f64 = bias[j] as f64
                            + (0..k)
                                .map(|kk| x[r * k + kk] as f64 * wt[kk * n + j] as f64)
                                .sum::<f64>();
                        let got = y[r * n + j] as f64;
                        assert!((got - e).abs() < 1e-4, "{isa:?} {rows}x{k}x{n} [{r},{j}]");
                    }
                }
            }
        }
    }

    /// The instruction sets this CPU can run (the baseline always).
    fn available() -> Vec<Isa> {
        let mut v = vec![Isa::Baseline];
        if matches!(isa(), Isa::Avx2 | Isa::Avx512) {
            v.push(Isa::Avx2);
        }
        if isa() == Isa::Avx512 {
            v.push(Isa::Avx512);
        }
        v
    }

    #[test]
    fn attention_and_gelu_agree_across_instruction_sets() {
        let d = 40; // two 16-lane chunks and a remainder of 8
        let keys: Vec<Vec<f32>> = (0..23)
            .map(|j| {
                (0..d)
                    .map(|c| ((j * 7 + c * 3) % 11) as f32 / 11.0 - 0.5)
                    .collect()
            })
            .collect();
        let vals: Vec<Vec<f32>> = (0..23)
            .map(|j| (0..d).map(|c| ((j * 5 + c) % 13) as f32 / 13.0).collect())
            .collect();
        let qs: Vec<Vec<f32>> = (0..3)
            .map(|i| {
                (0..d)
                    .map(|c| ((i + c * 2) % 7) as f32 / 7.0 - 0.3)
                    .collect()
            })
            .collect();
        // The last key is masked for every query.
        let mask: Vec<Vec<f32>> = (0..3)
            .map(|_| {
                (0..23)
                    .map(|j| if j == 22 { -1.0e9 } else { 0.0 })
                    .collect()
            })
            .collect();
        let job = HeadJob {
            queries: qs.iter().map(Vec::as_slice).collect(),
            keys: keys.iter().map(Vec::as_slice).collect(),
            values: vals.iter().map(Vec::as_slice).collect(),
            mask: mask.iter().map(Vec::as_slice).collect(),
            scale: 0.25,
            d,
        };
        // Reference in f64.
        let mut want = Vec::new();
        for q in &qs {
            let sc: Vec<f64> = keys[..22]
                .iter()
                .map(|k| q.iter().zip(k).map(|(a, b)| (a * b) as f64).sum::<f64>() * 0.25)
                .collect();
            let m = sc.iter().cloned().fold(f64::MIN, f64::max);
            let e: Vec<f64> = sc.iter().map(|s| (s - m).exp()).collect();
            let z: f64 = e.iter().sum();
            for c in 0..d {
                want.push(
                    e.iter()
                        .zip(&vals)
                        .map(|(p, v)| p / z * v[c] as f64)
                        .sum::<f64>(),
                );
            }
        }
        let xs: Vec<f32> = (-300..300).map(|i| i as f32 / 50.0).collect();
        for isa in available() {
            let got = attend_head(isa, &job);
            for (g, w) in got.iter().zip(&want) {
                assert!((*g as f64 - w).abs() < 1e-6, "{isa:?}: {g} vs {w}");
            }
            let mut y = xs.clone();
            gelu_in_place(isa, &mut y);
            for (x, y) in xs.iter().zip(&y) {
                let exact = 0.5 * x * (1.0 + libm::erff(x / std::f32::consts::SQRT_2));
                assert!(
                    (y - exact).abs() < 1e-5,
                    "{isa:?}: gelu({x}) = {y}, want {exact}"
                );
            }
        }
    }

    #[test]
    fn erf_approximation_is_within_a_few_ulp_of_libm() {
        let mut worst = 0f32;
        for i in -6000..=6000 {
            let x = i as f32 / 1000.0;
            worst = worst.max((erf_approx(x) - libm::erff(x)).abs());
        }
        assert!(worst < 2e-6, "worst {worst}");
    }
}
