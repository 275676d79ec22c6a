//! Attention masks over a trajectory's token sequence (astra-paper.tex §3.2, appendix
//! "Trajectory Attention Matrix").
//!
//! The sequence is `p_{1:L}, s_{1:M,1}, [q_{1:N,1}], a_{1:N,1}, …, s_{1:M,T}, [q_{1:N,T}], a_{1:N,T}`:
//! the prompt, then per step its state segment, its action queries (decoding matrix only) and
//! its action segment. Entry `[i][j]` is `true` when token `i` may attend to token `j` (row =
//! output, column = input, as in the paper's figure).
//!
//! - **Trajectory attention**: a token reads every token of earlier segments and every token
//!   of its own segment (bidirectional inside a segment, the prompt too).
//! - **Causal attention** (baseline): a token reads the tokens at or before its position.
//! - **Action queries**: the queries of step `t` read every token up to and including the state
//!   segment `s_t`. Queries of one step also read each other, under the same rule as any other
//!   segment (all of them with trajectory attention, the earlier ones with causal attention):
//!   they are a segment of their own, and since nothing but their own group reads them this
//!   changes no other token and keeps segment-level decoding one pass. **No other token reads a
//!   query**, so the trajectory tokens' outputs are the same under the decoding and the
//!   encoding matrix.
//! - **Autoregressive decoding** (baseline, no queries): inside an action segment attention is
//!   causal even under trajectory attention, because action token `i` predicts dimension
//!   `i + 1` and must not see it.
//!
//! Padding (prompts of different lengths, a varying number of object tokens) is a separate
//! key mask applied by the model; these matrices are the structure only.

use serde::Serialize;

use crate::config::{Attention, Decoding};

/// What a token is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TokenKind {
    /// A prompt word.
    Prompt,
    /// A state token (objects, then proprioception last).
    State,
    /// An action query.
    Query,
    /// An action dimension.
    Action,
}

/// One token of the sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Token {
    /// What it is.
    pub kind: TokenKind,
    /// Its decision step (0-based), `None` for the prompt.
    pub step: Option<usize>,
    /// Its index inside its segment.
    pub index: usize,
}

/// The shape of a trajectory and the attention variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// L: prompt tokens.
    pub prompt_len: usize,
    /// M: tokens per state segment.
    pub state_len: usize,
    /// N: tokens per action segment (= queries per step).
    pub action_len: usize,
    /// T: decision steps.
    pub steps: usize,
    /// Trajectory or causal attention.
    pub attention: Attention,
    /// Action queries or autoregressive decoding.
    pub decoding: Decoding,
}

/// A square boolean matrix, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    /// Side length.
    pub n: usize,
    /// `n * n` entries, `data[i * n + j]` = token `i` may read token `j`.
    pub data: Vec<bool>,
}

impl Mask {
    /// Entry `(i, j)`.
    pub fn get(&self, i: usize, j: usize) -> bool {
        self.data[i * self.n + j]
    }

    /// Number of `true` entries.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }

    /// Rows of 0/1 (for JSON).
    pub fn rows(&self) -> Vec<Vec<u8>> {
        self.data
            .chunks(self.n.max(1))
            .take(self.n)
            .map(|r| r.iter().map(|&b| u8::from(b)).collect())
            .collect()
    }
}

/// Segment of a token: its ordinal in the sequence of segments, and whether it is the query
/// group.
fn segment(t: &Token) -> usize {
    match (t.kind, t.step) {
        (TokenKind::Prompt, _) => 0,
        (TokenKind::State, Some(s)) => 1 + 3 * s,
        (TokenKind::Query, Some(s)) => 2 + 3 * s,
        (TokenKind::Action, Some(s)) => 3 + 3 * s,
        _ => 0,
    }
}

impl Layout {
    /// Whether this layout has action queries.
    pub fn has_queries(&self) -> bool {
        self.decoding == Decoding::Queries
    }

    /// The tokens in sequence order; queries only when `with_queries` (the decoding matrix)
    /// and the decoding uses them.
    pub fn tokens(&self, with_queries: bool) -> Vec<Token> {
        let mut v = Vec::with_capacity(self.len(with_queries));
        let seg = |v: &mut Vec<Token>, kind, step, n| {
            for index in 0..n {
                v.push(Token { kind, step, index });
            }
        };
        seg(&mut v, TokenKind::Prompt, None, self.prompt_len);
        for t in 0..self.steps {
            seg(&mut v, TokenKind::State, Some(t), self.state_len);
            if with_queries && self.has_queries() {
                seg(&mut v, TokenKind::Query, Some(t), self.action_len);
            }
            seg(&mut v, TokenKind::Action, Some(t), self.action_len);
        }
        v
    }

    /// Sequence length.
    pub fn len(&self, with_queries: bool) -> usize {
        let q = if with_queries && self.has_queries() {
            self.action_len
        } else {
            0
        };
        self.prompt_len + self.steps * (self.state_len + q + self.action_len)
    }

    /// Whether token `i` (at sequence position `pi`) may read token `j` (at `pj`).
    pub fn allowed(&self, i: &Token, pi: usize, j: &Token, pj: usize) -> bool {
        if j.kind == TokenKind::Query {
            // Only the queries of the same step read a query.
            if i.kind != TokenKind::Query || i.step != j.step {
                return false;
            }
            return match self.attention {
                Attention::Trajectory => true,
                Attention::Causal => j.index <= i.index,
            };
        }
        if i.kind == TokenKind::Query {
            // Everything up to and including this step's state segment.
            return segment(j) < segment(i);
        }
        let (si, sj) = (segment(i), segment(j));
        match self.attention {
            Attention::Causal => pj <= pi,
            Attention::Trajectory => {
                if sj < si {
                    true
                } else if sj > si {
                    false
                } else if i.kind == TokenKind::Action && self.decoding == Decoding::Autoregressive {
                    j.index <= i.index
                } else {
                    true
                }
            }
        }
    }

    fn build(&self, with_queries: bool) -> Mask {
        let tokens = self.tokens(with_queries);
        let n = tokens.len();
        let mut data = vec![false; n * n];
        // Positions in the sequence without queries, so causal attention orders the
        // trajectory tokens the same way in both matrices.
        let mut pos = Vec::with_capacity(n);
        let mut p = 0;
        for t in &tokens {
            pos.push(p);
            if t.kind != TokenKind::Query {
                p += 1;
            }
        }
        for (a, ti) in tokens.iter().enumerate() {
            for (b, tj) in tokens.iter().enumerate() {
                data[a * n + b] = self.allowed(ti, pos[a], tj, pos[b]);
            }
        }
        Mask { n, data }
    }

    /// The decoding matrix (with action queries when the decoding uses them): behaviour
    /// cloning and inference.
    pub fn decoding(&self) -> Mask {
        self.build(true)
    }

    /// The encoding matrix (no queries): contrastive dynamics learning.
    pub fn encoding(&self) -> Mask {
        self.build(false)
    }
}
