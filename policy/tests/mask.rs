//! The attention matrices equal their definition (astra-paper.tex §3.2 and appendix).

use astra_policy::mask::{Layout, TokenKind};
use astra_policy::{Attention, Decoding};
use proptest::prelude::*;
use proptest::test_runner::{Config as PtConfig, RngAlgorithm, TestRng, TestRunner};

fn layout(l: usize, m: usize, n: usize, t: usize, a: Attention, d: Decoding) -> Layout {
    Layout {
        prompt_len: l,
        state_len: m,
        action_len: n,
        steps: t,
        attention: a,
        decoding: d,
    }
}

/// Segment ids built independently of the crate: 0 for the prompt, then one id per state,
/// query group and action segment in sequence order.
fn segments(l: &Layout, queries: bool) -> Vec<(usize, TokenKind)> {
    let mut v = vec![(0, TokenKind::Prompt); l.prompt_len];
    let mut id = 0;
    for _ in 0..l.steps {
        id += 1;
        v.extend(std::iter::repeat_n((id, TokenKind::State), l.state_len));
        id += 1;
        if queries {
            v.extend(std::iter::repeat_n((id, TokenKind::Query), l.action_len));
        }
        id += 1;
        v.extend(std::iter::repeat_n((id, TokenKind::Action), l.action_len));
    }
    v
}

fn runner() -> TestRunner {
    TestRunner::new_with_rng(
        PtConfig {
            cases: 200,
            ..PtConfig::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]),
    )
}

#[test]
fn trajectory_encoding_is_causal_between_and_bidirectional_within_segments() {
    runner()
        .run(
            &(1..7usize, 1..6usize, 1..6usize, 0..5usize),
            |(l, m, n, t)| {
                let lay = layout(l, m, n, t, Attention::Trajectory, Decoding::Queries);
                let enc = lay.encoding();
                let seg = segments(&lay, false);
                prop_assert_eq!(enc.n, seg.len());
                for i in 0..enc.n {
                    for j in 0..enc.n {
                        prop_assert_eq!(
                            enc.get(i, j),
                            seg[j].0 <= seg[i].0,
                            "entry ({}, {})",
                            i,
                            j
                        );
                    }
                }
                Ok(())
            },
        )
        .unwrap();
}

#[test]
fn extra_entries_over_causal_attention_match_the_paper() {
    runner()
        .run(
            &(1..9usize, 1..7usize, 1..8usize, 0..6usize),
            |(l, m, n, t)| {
                let traj = layout(l, m, n, t, Attention::Trajectory, Decoding::Queries).encoding();
                let causal = layout(l, m, n, t, Attention::Causal, Decoding::Queries).encoding();
                let lower = causal.n * (causal.n + 1) / 2;
                prop_assert_eq!(causal.count(), lower);
                // Causal entries are a subset of trajectory entries.
                for i in 0..causal.n {
                    for j in 0..causal.n {
                        prop_assert!(!causal.get(i, j) || traj.get(i, j));
                    }
                }
                let extra = l * (l - 1) / 2 + t * (m * (m - 1) / 2 + n * (n - 1) / 2);
                prop_assert_eq!(traj.count() - causal.count(), extra);
                Ok(())
            },
        )
        .unwrap();
}

#[test]
fn queries_read_up_to_their_state_and_nobody_reads_a_query() {
    for attention in [Attention::Trajectory, Attention::Causal] {
        runner()
            .run(
                &(1..6usize, 1..5usize, 1..5usize, 1..4usize),
                |(l, m, n, t)| {
                    let lay = layout(l, m, n, t, attention, Decoding::Queries);
                    let dec = lay.decoding();
                    let enc = lay.encoding();
                    let seg = segments(&lay, true);
                    let toks = lay.tokens(true);
                    prop_assert_eq!(toks.len(), seg.len());
                    for i in 0..dec.n {
                        for j in 0..dec.n {
                            let (si, ki) = seg[i];
                            let (sj, kj) = seg[j];
                            if kj == TokenKind::Query {
                                let same = ki == TokenKind::Query && si == sj;
                                let expect = same
                                    && (attention == Attention::Trajectory
                                        || toks[j].index <= toks[i].index);
                                prop_assert_eq!(
                                    dec.get(i, j),
                                    expect,
                                    "query column ({}, {})",
                                    i,
                                    j
                                );
                            } else if ki == TokenKind::Query {
                                // Up to and including this step's state segment (id si - 1).
                                prop_assert_eq!(dec.get(i, j), sj < si, "query row ({}, {})", i, j);
                            }
                        }
                    }
                    // Without the query rows and columns the decoding matrix is the encoding one.
                    let keep: Vec<usize> = (0..dec.n)
                        .filter(|&i| seg[i].1 != TokenKind::Query)
                        .collect();
                    prop_assert_eq!(keep.len(), enc.n);
                    for (a, &i) in keep.iter().enumerate() {
                        for (b, &j) in keep.iter().enumerate() {
                            prop_assert_eq!(dec.get(i, j), enc.get(a, b));
                        }
                    }
                    Ok(())
                },
            )
            .unwrap();
    }
}

#[test]
fn autoregressive_decoding_has_no_queries_and_causal_action_segments() {
    let lay = layout(3, 2, 3, 2, Attention::Trajectory, Decoding::Autoregressive);
    let dec = lay.decoding();
    assert_eq!(dec, lay.encoding());
    assert!(lay.tokens(true).iter().all(|t| t.kind != TokenKind::Query));
    let toks = lay.tokens(false);
    for (i, ti) in toks.iter().enumerate() {
        for (j, tj) in toks.iter().enumerate() {
            if ti.kind == TokenKind::Action && tj.kind == TokenKind::Action && ti.step == tj.step {
                assert_eq!(dec.get(i, j), tj.index <= ti.index, "({i}, {j})");
            }
        }
    }
    // The state and prompt segments stay bidirectional.
    assert!(dec.get(0, 2));
    assert!(dec.get(3, 4));
}

#[test]
fn sequence_order_is_prompt_then_state_queries_actions_per_step() {
    let lay = layout(2, 2, 1, 2, Attention::Trajectory, Decoding::Queries);
    let kinds: Vec<TokenKind> = lay.tokens(true).iter().map(|t| t.kind).collect();
    use TokenKind::*;
    assert_eq!(
        kinds,
        vec![
            Prompt, Prompt, State, State, Query, Action, State, State, Query, Action
        ]
    );
    assert_eq!(lay.len(true), 10);
    assert_eq!(lay.len(false), 8);
}
