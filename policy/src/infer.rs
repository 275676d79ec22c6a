//! Decisions with a KV cache across timesteps, batched over episodes.
//!
//! A [`Session`] holds, per layer, the keys and values of every token fed so far. Each
//! [`Session::act`] feeds only the new segments: the previous decision's action tokens, the
//! new state segment and the N action queries, reads the queries' outputs (segment-level
//! decoding: every dimension in one pass), and keeps the new trajectory tokens' keys and
//! values (never the queries': no token reads a query). Under autoregressive decoding it
//! feeds the state, then one action token at a time (N passes).
//!
//! The episodes of a session advance in lockstep (one state each per call); their object
//! counts may differ (padding), fixed by the first call's largest.
//!
//! The blocks run on [`crate::engine::Engine`] (packed weights and small-batch kernels, to
//! 1e-5 of burn's forward pass); the token embeddings are the model's own burn layers.

use std::ops::Range;
use std::sync::Arc;

use burn::tensor::Tensor;

use crate::PolicyError;
use crate::batch::{Batch, State, validate_state};
use crate::config::Decoding;
use crate::engine::{Chunk, Engine, Segment};
use crate::mask::{Token, TokenKind};
use crate::model::{Astra, MASKED};

/// One decision for every episode of the session.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// The chosen (argmax) bin per dimension, `[B][N]`.
    pub actions: Vec<Vec<u32>>,
    /// The logits, `[B][N][bins]`.
    pub logits: Vec<Vec<Vec<f32>>>,
}

/// An inference session over `B` episodes. Cloning it forks the episodes (the cached
/// segments are shared, never copied).
#[derive(Clone, Debug)]
pub struct Session {
    engine: Arc<Engine>,
    b: usize,
    objects: Option<usize>,
    tokens: Vec<Token>,
    positions: Vec<usize>,
    key_valid: Vec<Vec<bool>>,
    segments: Vec<Arc<Segment>>,
    step: usize,
    pending: Option<(Vec<Vec<u32>>, usize)>,
    /// The episodes' prompts (the word mentions of the object tokens read them).
    prompts: Vec<Vec<u32>>,
}

impl Session {
    /// Starts episodes with these prompts (one per episode) and feeds them. Packs the model's
    /// weights for this session alone; to start many sessions on the same weights pack them
    /// once ([`Engine::new`]) and use [`Session::start`].
    pub fn new(model: &Astra, prompts: &[Vec<u32>]) -> Result<Self, PolicyError> {
        Self::start(&Arc::new(Engine::new(model)), prompts)
    }

    /// Starts episodes with these prompts on packed weights shared with other sessions.
    pub fn start(engine: &Arc<Engine>, prompts: &[Vec<u32>]) -> Result<Self, PolicyError> {
        let model = engine.model();
        let c = model.config();
        if prompts.is_empty() {
            return Err(PolicyError::Session("no episodes".into()));
        }
        for (i, p) in prompts.iter().enumerate() {
            let t = crate::Trajectory {
                prompt: p.clone(),
                steps: Vec::new(),
            };
            t.validate(c)
                .map_err(|e| e.context(&format!("episode {i}")))?;
        }
        let b = prompts.len();
        let l = prompts.iter().map(Vec::len).max().unwrap_or(0);
        let mut s = Self {
            engine: Arc::clone(engine),
            b,
            objects: None,
            tokens: Vec::new(),
            positions: Vec::new(),
            key_valid: vec![Vec::new(); b],
            segments: Vec::new(),
            step: 0,
            pending: None,
            prompts: prompts.to_vec(),
        };
        let mut batch = Batch::empty(b, 0, 0, c);
        batch.set_prompts(prompts);
        let x = model.embed_prompt(&batch);
        let tokens = (0..l)
            .map(|index| Token {
                kind: TokenKind::Prompt,
                step: None,
                index,
            })
            .collect();
        let valid = (0..b)
            .map(|bi| batch.prompt_valid[bi * l..(bi + 1) * l].to_vec())
            .collect();
        s.feed(tokens, x, valid, l, 0..0);
        Ok(s)
    }

    /// Episodes in the session.
    pub fn episodes(&self) -> usize {
        self.b
    }

    /// Decisions made so far.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// Tokens held in the cache.
    pub fn cached_tokens(&self) -> usize {
        self.tokens.len()
    }

    /// Feeds `tokens` (embedded as `x` `[B, n, W]`) and returns the final hidden states of
    /// those in `read` (`[B][read.len()][W]`); the first `commit` of them stay in the cache.
    fn feed(
        &mut self,
        tokens: Vec<Token>,
        x: Tensor<3>,
        valid: Vec<Vec<bool>>,
        commit: usize,
        read: Range<usize>,
    ) -> Vec<f32> {
        let engine = Arc::clone(&self.engine);
        let c = engine.model().config();
        let layout = crate::mask::Layout {
            prompt_len: 0,
            state_len: 0,
            action_len: c.action_dims(),
            steps: 0,
            attention: c.attention,
            decoding: c.decoding,
        };
        let old = self.tokens.len();
        let n = tokens.len();
        let mut positions = self.positions.clone();
        // Causal positions count trajectory tokens only (queries never stay in the cache).
        let mut next = self.positions.last().map_or(0, |p| p + 1);
        for t in &tokens {
            positions.push(next);
            if t.kind != TokenKind::Query {
                next += 1;
            }
        }
        let all: Vec<Token> = self.tokens.iter().chain(tokens.iter()).copied().collect();
        let s = old + n;
        let mut mask = vec![0f32; self.b * n * s];
        for bi in 0..self.b {
            for i in 0..n {
                for j in 0..s {
                    let kv = if j < old {
                        self.key_valid[bi][j]
                    } else {
                        valid[bi][j - old]
                    };
                    let ok = kv
                        && layout.allowed(&all[old + i], positions[old + i], &all[j], positions[j]);
                    mask[(bi * n + i) * s + j] = if ok { 0.0 } else { MASKED };
                }
            }
        }
        let chunk = Chunk {
            x: crate::engine::values(x),
            episodes: self.b,
            tokens: n,
            mask: &mask,
            read,
            commit,
        };
        let (segment, hidden) = engine.feed(&self.segments, chunk);
        if commit > 0 {
            self.segments.push(Arc::new(segment));
        }
        self.tokens.extend(tokens.iter().take(commit).copied());
        self.positions
            .extend(positions[old..old + commit].iter().copied());
        for (bi, v) in valid.into_iter().enumerate() {
            self.key_valid[bi].extend(v.into_iter().take(commit));
        }
        hidden
    }

    /// Action tokens `from..to` of `step` for every episode's `actions`, embedded
    /// (`[B, to - from, W]`), with their token descriptions.
    fn action_tokens(
        &self,
        actions: &[Vec<u32>],
        step: usize,
        from: usize,
        to: usize,
    ) -> (Vec<Token>, Tensor<3>) {
        let c = self.engine.model().config();
        let n = c.action_dims();
        let mut batch = Batch::empty(self.b, 1, 0, c);
        for (bi, a) in actions.iter().enumerate() {
            for (d, &bin) in a.iter().enumerate() {
                batch.actions[bi * n + d] = i64::from(bin);
            }
        }
        let e = self
            .engine
            .model()
            .embed_actions(&batch, step)
            .reshape([self.b, n, c.width])
            .narrow(1, from, to - from);
        let tokens = (from..to)
            .map(|index| Token {
                kind: TokenKind::Action,
                step: Some(step),
                index,
            })
            .collect();
        (tokens, e)
    }

    /// The action tokens of the last decision that are not yet in the cache, embedded, to be
    /// fed in front of the next segment in the same pass.
    fn take_pending(&mut self) -> Option<(Vec<Token>, Tensor<3>)> {
        let (actions, from) = self.pending.take()?;
        let n = self.engine.model().config().action_dims();
        (from < n).then(|| self.action_tokens(&actions, self.step - 1, from, n))
    }

    /// Logits of dimension `d` from one final hidden row per episode (`[B][W]`).
    fn head(&self, d: usize, h: &[f32]) -> Vec<Vec<f32>> {
        let bins = self.engine.model().config().action_bins[d];
        self.engine
            .head(d, h)
            .chunks(bins)
            .map(<[f32]>::to_vec)
            .collect()
    }

    /// One decision: feeds each episode's new state and returns the actions.
    pub fn act(&mut self, states: &[State]) -> Result<Decision, PolicyError> {
        let engine = Arc::clone(&self.engine);
        let model = engine.model();
        let c = model.config();
        if states.len() != self.b {
            return Err(PolicyError::Session(format!(
                "{} states for {} episodes",
                states.len(),
                self.b
            )));
        }
        if self.step >= c.max_steps {
            return Err(PolicyError::Session(format!(
                "the history is full: max_steps {} decisions",
                c.max_steps
            )));
        }
        for (i, s) in states.iter().enumerate() {
            validate_state(&s.objects, &s.proprio, c)
                .map_err(|e| e.context(&format!("episode {i}")))?;
        }
        let most = states.iter().map(|s| s.objects.len()).max().unwrap_or(0);
        let o = *self.objects.get_or_insert(most);
        if most > o {
            return Err(PolicyError::Session(format!(
                "{most} objects, but the session's states hold {o} (fixed by the first decision)"
            )));
        }
        // The previous decision's action tokens go in the same pass as the new state.
        let pending = self.take_pending();
        let p = pending.as_ref().map_or(0, |(t, _)| t.len());
        let (b, w, n, m) = (self.b, c.width, c.action_dims(), o + 1);
        let step = self.step;
        let mut batch = Batch::empty(b, 1, o, c);
        for (bi, s) in states.iter().enumerate() {
            batch.set_state(bi, &s.objects, &s.proprio, c);
        }
        if c.word_mentions {
            batch.set_prompts(&self.prompts);
        }
        let mut states_e = model.embed_states(&batch, step).reshape([b, m, w]);
        let mut tokens: Vec<Token> = Vec::with_capacity(p + m + n);
        if let Some((t, e)) = pending {
            tokens.extend(t);
            states_e = Tensor::cat(vec![e, states_e], 1);
        }
        tokens.extend((0..m).map(|index| Token {
            kind: TokenKind::State,
            step: Some(step),
            index,
        }));
        let mut valid: Vec<Vec<bool>> = (0..b)
            .map(|bi| {
                let mut v = vec![true; p];
                v.extend_from_slice(&batch.object_valid[bi * o..(bi + 1) * o]);
                v.push(true);
                v
            })
            .collect();
        let m_all = p + m;
        let mut actions = vec![vec![0u32; n]; b];
        let mut logits = vec![vec![Vec::new(); n]; b];
        let mut take = |d: usize, l: Vec<Vec<f32>>, actions: &mut Vec<Vec<u32>>| {
            for (bi, row) in l.into_iter().enumerate() {
                let best = row
                    .iter()
                    .enumerate()
                    .fold(
                        (0, f32::NEG_INFINITY),
                        |acc, (i, &x)| if x > acc.1 { (i, x) } else { acc },
                    );
                actions[bi][d] = best.0 as u32;
                logits[bi][d] = row;
            }
        };
        // Copy heads read the state's object rows too (the p pending action tokens come first
        // in the chunk fed with the state): each episode's keys from the first `o` of its `per`
        // rows of the fed chunk's outputs `h`, and dimension `d`'s logits `l` (a row per
        // episode) mixed with its pointer, queried by that episode's row of `rows`.
        let copy = engine.has_copy_heads();
        let fnum = c.object_numeric_features();
        let keys_of = |h: &[f32], per: usize| -> Vec<Vec<Vec<f32>>> {
            (0..b)
                .map(|bi| {
                    if copy {
                        engine.copy_keys(&h[bi * per * w..(bi * per + o) * w])
                    } else {
                        Vec::new()
                    }
                })
                .collect()
        };
        let mix = |d: usize, l: &mut [Vec<f32>], rows: &[f32], keys: &[Vec<Vec<f32>>]| {
            if copy {
                for (bi, row) in l.iter_mut().enumerate() {
                    engine.copy_mix(
                        d,
                        row,
                        &rows[bi * w..(bi + 1) * w],
                        &keys[bi],
                        &batch.object_numeric[bi * o * fnum..(bi + 1) * o * fnum],
                        &batch.object_valid[bi * o..(bi + 1) * o],
                    );
                }
            }
        };
        match c.decoding {
            Decoding::Queries => {
                let q = model
                    .embed_queries(b, 1, step)
                    .map(|q| q.reshape([b, n, w]));
                let Some(q) = q else {
                    return Err(PolicyError::Session(
                        "the model has no action queries".into(),
                    ));
                };
                tokens.extend((0..n).map(|index| Token {
                    kind: TokenKind::Query,
                    step: Some(step),
                    index,
                }));
                for v in &mut valid {
                    v.extend(std::iter::repeat_n(true, n));
                }
                let first = if copy { p } else { m_all };
                let per = m_all + n - first;
                let h = self.feed(
                    tokens,
                    Tensor::cat(vec![states_e, q], 1),
                    valid,
                    m_all,
                    first..m_all + n,
                );
                let keys = keys_of(&h, per);
                for d in 0..n {
                    // Query d's output of every episode: rows per·bi + (m_all − first) + d.
                    let at = |bi: usize| (bi * per + m_all - first + d) * w;
                    let rows: Vec<f32> = (0..b)
                        .flat_map(|bi| h[at(bi)..at(bi) + w].iter().copied())
                        .collect();
                    let mut l = self.head(d, &rows);
                    mix(d, &mut l, &rows, &keys);
                    take(d, l, &mut actions);
                }
                self.step += 1;
                self.pending = Some((actions.clone(), 0));
            }
            Decoding::Autoregressive => {
                // Dimension 0 from the state's last token (with copy heads the object rows
                // before it too, whose keys every dimension's pointer reads).
                let first = if copy { p } else { m_all - 1 };
                let per = m_all - first;
                let h = self.feed(tokens, states_e, valid, m_all, first..m_all);
                let keys = keys_of(&h, per);
                let last: Vec<f32> = (0..b)
                    .flat_map(|bi| {
                        h[(bi * per + per - 1) * w..(bi * per + per) * w]
                            .iter()
                            .copied()
                    })
                    .collect();
                let mut l = self.head(0, &last);
                mix(0, &mut l, &last, &keys);
                take(0, l, &mut actions);
                self.step += 1;
                for d in 1..n {
                    // Feed action token d-1 only, read dimension d from its output.
                    let (tok, e) = self.action_tokens(&actions, step, d - 1, d);
                    let h = self.feed(tok, e, vec![vec![true]; b], 1, 0..1);
                    let mut l = self.head(d, &h);
                    mix(d, &mut l, &h, &keys);
                    take(d, l, &mut actions);
                }
                self.pending = Some((actions.clone(), n - 1));
            }
        }
        Ok(Decision { actions, logits })
    }

    /// Replaces the actions of the last decision, before the next one feeds them as history:
    /// what was executed instead of what the model chose (a DAgger β-mixture executing the
    /// expert's keypose). Only for segment-level decoding (the autoregressive baseline has
    /// already cached all but the last action token).
    pub fn replace_last_actions(&mut self, actions: &[Vec<u32>]) -> Result<(), PolicyError> {
        let c = self.engine.model().config();
        if actions.len() != self.b {
            return Err(PolicyError::Session(format!(
                "{} actions for {} episodes",
                actions.len(),
                self.b
            )));
        }
        for a in actions {
            crate::batch::validate_action(a, c)?;
        }
        match &mut self.pending {
            Some((pending, 0)) => {
                *pending = actions.to_vec();
                Ok(())
            }
            Some(_) => Err(PolicyError::Session(
                "the autoregressive decoding has cached the last actions already".into(),
            )),
            None => Err(PolicyError::Session("no decision to replace".into())),
        }
    }
}
