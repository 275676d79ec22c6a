//! The network: queries are invisible, encoding equals decoding, every parameter learns,
//! the KV cache agrees with a full pass, seeds reproduce.

use astra_policy::batch::{Batch, State, Trajectory};
use astra_policy::data::synthetic;
use astra_policy::loss::{behaviour_cloning, contrastive_samples, info_nce};
use astra_policy::mask::TokenKind;
use astra_policy::{Astra, Attention, Config, Decoding, ModelConfig, Session, configs, device};
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Tensor, TensorData};
use rand::SeedableRng;

mod common;
use common::unit_bins;

fn tiny() -> Config {
    Config::from_toml(configs::TINY, "tiny.toml").expect("tiny config")
}

fn variant(attention: Attention, decoding: Decoding) -> ModelConfig {
    let mut c = tiny().model;
    c.attention = attention;
    c.decoding = decoding;
    c
}

fn values(t: Tensor<3>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32")
}

fn data(c: &ModelConfig, n: usize, steps: usize, seed: u64) -> Vec<Trajectory> {
    synthetic(c, n, steps, seed)
}

#[test]
fn perturbing_a_query_changes_no_other_token() {
    let c = tiny().model;
    let dev = device();
    let model = Astra::seeded(&c, 1, &dev).unwrap();
    let trs = data(&c, 3, 4, 2);
    let refs: Vec<&Trajectory> = trs.iter().collect();
    let batch = Batch::new(&refs, &c).unwrap();
    let before = model.forward(&batch, true);
    let mut other = model.clone();
    let q = other.queries.take().unwrap();
    let noise = Tensor::<2>::from_data(
        TensorData::new(
            (0..q.val().shape().num_elements())
                .map(|i| (i as f32).sin())
                .collect::<Vec<f32>>(),
            q.val().shape(),
        ),
        &dev,
    );
    other.queries = Some(Param::from_tensor(q.val() + noise));
    let after = other.forward(&batch, true);
    let toks = before.layout.tokens(true);
    let (h0, h1) = (values(before.hidden), values(after.hidden));
    let w = c.width;
    let (mut changed, mut same) = (0.0f32, 0.0f32);
    for b in 0..batch.batch {
        for (p, t) in toks.iter().enumerate() {
            let base = (b * toks.len() + p) * w;
            let d = (0..w)
                .map(|k| (h0[base + k] - h1[base + k]).abs())
                .fold(0.0, f32::max);
            if t.kind == TokenKind::Query {
                changed = changed.max(d);
            } else {
                same = same.max(d);
            }
        }
    }
    assert_eq!(same, 0.0, "a trajectory token's output moved");
    assert!(
        changed > 1e-3,
        "the queries' own outputs must move ({changed})"
    );
}

#[test]
fn encoding_and_decoding_give_the_same_trajectory_embedding() {
    for (a, d) in [
        (Attention::Trajectory, Decoding::Queries),
        (Attention::Causal, Decoding::Queries),
    ] {
        let c = variant(a, d);
        let model = Astra::seeded(&c, 3, &device()).unwrap();
        let trs = data(&c, 4, 5, 4);
        let refs: Vec<&Trajectory> = trs.iter().collect();
        let batch = Batch::new(&refs, &c).unwrap();
        let dec = model.forward(&batch, true);
        let enc = model.forward(&batch, false);
        assert_eq!(
            dec.hidden.dims()[1],
            enc.hidden.dims()[1] + 5 * c.action_dims()
        );
        let fd = model.trajectory_embedding(&dec, &batch).into_data();
        let fe = model.trajectory_embedding(&enc, &batch).into_data();
        let (fd, fe) = (
            fd.convert::<f32>().try_into_vec::<f32>().unwrap(),
            fe.convert::<f32>().try_into_vec::<f32>().unwrap(),
        );
        let diff = fd
            .iter()
            .zip(&fe)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(diff <= 1e-5, "{a:?}: embeddings differ by {diff}");
    }
}

struct GradCheck<'a> {
    grads: &'a burn::tensor::Gradients,
    path: Vec<String>,
    missing: Vec<String>,
    checked: usize,
}

impl ModuleVisitor for GradCheck<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.checked += 1;
        let ok = param
            .val()
            .grad(self.grads)
            .map(|g| g.abs().sum().into_scalar::<f32>() > 0.0)
            .unwrap_or(false);
        if !ok {
            self.missing.push(self.path.join("."));
        }
    }
}

/// A seeded model of `c` on the autodiff device and the gradients of its behaviour-cloning
/// loss on three synthetic trajectories.
fn bc_gradients(c: &ModelConfig) -> (Astra, burn::tensor::Gradients) {
    let dev = device().autodiff();
    let model = Astra::seeded(c, 5, &dev).unwrap();
    let trs = data(c, 3, 4, 6);
    let refs: Vec<&Trajectory> = trs.iter().collect();
    let batch = Batch::new(&refs, c).unwrap();
    let (bc, _) = behaviour_cloning(&model.forward(&batch, true), &batch);
    let grads = bc.backward();
    (model, grads)
}

/// Which parameters of `model` got no (or an all-zero) gradient.
fn gradient_check<'a>(model: &Astra, grads: &'a burn::tensor::Gradients) -> GradCheck<'a> {
    let mut v = GradCheck {
        grads,
        path: Vec::new(),
        missing: Vec::new(),
        checked: 0,
    };
    model.visit(&mut v);
    v
}

#[test]
fn every_parameter_receives_a_gradient() {
    for (a, d) in [
        (Attention::Trajectory, Decoding::Queries),
        (Attention::Causal, Decoding::Autoregressive),
    ] {
        let mut cfg = tiny();
        cfg.model.attention = a;
        cfg.model.decoding = d;
        cfg.model.dropout = 0.1;
        cfg.model.position_frequencies = 3;
        cfg.train.cdl_alpha = 0.5;
        let c = &cfg.model;
        let dev = device().autodiff();
        let model = Astra::seeded(c, 5, &dev).unwrap();
        let trs = data(c, 4, 4, 6);
        let refs: Vec<&Trajectory> = trs.iter().collect();
        let batch = Batch::new(&refs, c).unwrap();
        let out = model.forward(&batch, true);
        let (bc, _) = behaviour_cloning(&out, &batch);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let (pos, neg) = contrastive_samples(&refs, c, &cfg.train, &mut rng).unwrap();
        let pn: Vec<&Trajectory> = pos.iter().chain(neg.iter().flatten()).collect();
        let pn_batch = Batch::new(&pn, c).unwrap();
        let pn_out = model.forward(&pn_batch, false);
        let f = model.trajectory_embedding(&pn_out, &pn_batch);
        let fa = model.trajectory_embedding(&out, &batch);
        let cdl = info_nce(
            fa,
            f.clone().narrow(0, 0, 4),
            f.narrow(0, 4, 4 * cfg.train.cdl_negatives),
        );
        let loss = bc + cdl.mul_scalar(cfg.train.cdl_alpha);
        let grads = loss.backward();
        let v = gradient_check(&model, &grads);
        assert!(v.checked > 20, "{} parameters visited", v.checked);
        assert!(
            v.missing.is_empty(),
            "{a:?}/{d:?}: no gradient for {:?}",
            v.missing
        );
        assert_eq!(model.queries.is_some(), d == Decoding::Queries);
    }
}

fn cache_agrees(c: &ModelConfig) {
    cache_agrees_with(c, |_| {});
}

/// [`cache_agrees`] for the seeded model changed by `prepare`.
fn cache_agrees_with(c: &ModelConfig, prepare: impl Fn(&mut Astra)) {
    let mut model = Astra::seeded(c, 9, &device()).unwrap();
    prepare(&mut model);
    let mut trs = data(c, 3, 6, 10);
    // One episode with an object fewer: its state is padded in the session's batch.
    for s in &mut trs[1].steps {
        s.objects.pop();
    }
    let prompts: Vec<Vec<u32>> = trs.iter().map(|t| t.prompt.clone()).collect();
    let mut session = Session::new(&model, &prompts).unwrap();
    let mut chosen: Vec<Vec<Vec<u32>>> = vec![Vec::new(); 3];
    for t in 0..6 {
        let states: Vec<State> = trs
            .iter()
            .map(|tr| State {
                objects: tr.steps[t].objects.clone(),
                proprio: tr.steps[t].proprio.clone(),
            })
            .collect();
        let decision = session.act(&states).unwrap();
        // The uncached pass over the history the session has seen: its own earlier actions.
        for (b, a) in decision.actions.iter().enumerate() {
            chosen[b].push(a.clone());
        }
        let hist: Vec<Trajectory> = trs
            .iter()
            .enumerate()
            .map(|(b, tr)| {
                let mut h = tr.clone();
                h.steps.truncate(t + 1);
                for (s, a) in h.steps.iter_mut().zip(&chosen[b]) {
                    s.action = a.clone();
                }
                h
            })
            .collect();
        let refs: Vec<&Trajectory> = hist.iter().collect();
        let batch = Batch::new(&refs, c).unwrap();
        let out = model.forward(&batch, true);
        let mut worst = 0.0f32;
        for (d, logits) in out.logits.iter().enumerate() {
            let bins = c.action_bins[d];
            let v = values(logits.clone());
            for b in 0..3 {
                let row = &v[(b * (t + 1) + t) * bins..(b * (t + 1) + t + 1) * bins];
                for (x, y) in row.iter().zip(&decision.logits[b][d]) {
                    worst = worst.max((x - y).abs());
                }
            }
        }
        assert!(
            worst <= 1e-5,
            "{:?}/{:?} step {t}: cached and full logits differ by {worst}",
            c.attention,
            c.decoding
        );
    }
    assert_eq!(session.steps(), 6);
}

#[test]
fn kv_cache_matches_the_full_pass() {
    for (a, d) in [
        (Attention::Trajectory, Decoding::Queries),
        (Attention::Causal, Decoding::Queries),
        (Attention::Trajectory, Decoding::Autoregressive),
        (Attention::Causal, Decoding::Autoregressive),
    ] {
        cache_agrees(&variant(a, d));
    }
    let mut fourier = variant(Attention::Trajectory, Decoding::Queries);
    fourier.position_frequencies = 4;
    cache_agrees(&fourier);
}

/// The tiny configuration with object and proprioception positions binned onto the action
/// table and tied heads (synthetic objects lie in the unit square).
fn binned() -> ModelConfig {
    let mut c = variant(Attention::Trajectory, Decoding::Queries);
    c.object_bins = vec![unit_bins(4, 0), unit_bins(5, 1)];
    c.proprio_bins = vec![unit_bins(0, 2)];
    c.tie_heads = true;
    c.validate().expect("valid");
    c
}

/// A session's decisions with copy heads (the engine's pointer and mixture, reading the
/// state's object rows) agree with burn's full pass, padded objects included, under every
/// attention and decoding (autoregressively, each dimension's pointer queried by the output
/// that predicts it); and every parameter, the copy heads' too, gets a gradient.
#[test]
fn kv_cache_matches_the_full_pass_with_copy_heads() {
    let mut c = binned();
    c.object_bins.push(unit_bins(6, 0));
    c.copy_heads = true;
    c.validate().expect("valid");
    for (a, d) in [
        (Attention::Trajectory, Decoding::Queries),
        (Attention::Causal, Decoding::Queries),
        (Attention::Trajectory, Decoding::Autoregressive),
        (Attention::Causal, Decoding::Autoregressive),
    ] {
        let mut v = c.clone();
        v.attention = a;
        v.decoding = d;
        v.validate().expect("valid");
        cache_agrees(&v);
    }
    let (model, grads) = bc_gradients(&c);
    let mut v = gradient_check(&model, &grads);
    v.missing.retain(|m| !m.starts_with("cdl"));
    assert!(v.missing.is_empty(), "no gradient for {:?}", v.missing);
    assert!(v.checked > 30, "{} parameters visited", v.checked);
}

/// Word mentions: a session (which keeps the prompts it started with for the state tokens'
/// mentions) agrees with burn's full pass, under both decodings, with rows that matter; they
/// move the decision, and they receive a gradient.
#[test]
fn kv_cache_matches_the_full_pass_with_word_mentions() {
    let dev = device();
    for d in [Decoding::Queries, Decoding::Autoregressive] {
        let mut c = variant(Attention::Trajectory, d);
        c.word_mentions = true;
        c.validate().expect("valid");
        let (k, w) = (c.object_id_features, c.width);
        let rows = move |m: &mut Astra| {
            let v: Vec<f32> = (0..k * w)
                .map(|i| ((i * 13 % 9) as f32 - 4.0) / 3.0)
                .collect();
            m.mention = Some(Param::from_tensor(Tensor::<2>::from_data(
                TensorData::new(v, [k, w]),
                &device(),
            )));
        };
        cache_agrees_with(&c, rows);
        let trs = data(&c, 3, 2, 10);
        let refs: Vec<&Trajectory> = trs.iter().collect();
        let batch = Batch::new(&refs, &c).unwrap();
        let mut model = Astra::seeded(&c, 9, &dev).unwrap();
        let before = values(model.forward(&batch, true).logits[0].clone());
        rows(&mut model);
        let after = values(model.forward(&batch, true).logits[0].clone());
        assert_ne!(before, after, "{d:?}: the rows move the logits");
    }
    let mut c = variant(Attention::Trajectory, Decoding::Queries);
    c.word_mentions = true;
    let (model, grads) = bc_gradients(&c);
    let g = model
        .mention
        .as_ref()
        .and_then(|m| m.val().grad(&grads))
        .expect("a gradient for the mention rows");
    let g: Vec<f32> = g
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap();
    assert!(g.iter().any(|x| *x != 0.0), "the zero rows still learn");
}

/// Mention positions ([`ModelConfig::mention_positions`]): a session agrees with burn's full
/// pass under both decodings with position rows that matter; they move the decision, and the
/// zero rows they start from receive a gradient.
#[test]
fn kv_cache_matches_the_full_pass_with_mention_positions() {
    let dev = device();
    for d in [Decoding::Queries, Decoding::Autoregressive] {
        let mut c = variant(Attention::Trajectory, d);
        c.word_mentions = true;
        c.mention_positions = true;
        c.validate().expect("valid");
        let (l, w) = (c.max_prompt_len, c.width);
        let rows = move |m: &mut Astra| {
            let v: Vec<f32> = (0..l * w)
                .map(|i| ((i * 7 % 13) as f32 - 6.0) / 4.0)
                .collect();
            m.mention_position = Some(Param::from_tensor(Tensor::<2>::from_data(
                TensorData::new(v, [l, w]),
                &device(),
            )));
        };
        cache_agrees_with(&c, rows);
        let trs = data(&c, 3, 2, 10);
        let refs: Vec<&Trajectory> = trs.iter().collect();
        let batch = Batch::new(&refs, &c).unwrap();
        let mut model = Astra::seeded(&c, 9, &dev).unwrap();
        let before = values(model.forward(&batch, true).logits[0].clone());
        rows(&mut model);
        let after = values(model.forward(&batch, true).logits[0].clone());
        assert_ne!(before, after, "{d:?}: the position rows move the logits");
    }
    let mut c = variant(Attention::Trajectory, Decoding::Queries);
    c.word_mentions = true;
    c.mention_positions = true;
    let (model, grads) = bc_gradients(&c);
    let g = model
        .mention_position
        .as_ref()
        .and_then(|m| m.val().grad(&grads))
        .expect("a gradient for the position rows");
    let g: Vec<f32> = g
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap();
    assert!(g.iter().any(|x| *x != 0.0), "the zero rows still learn");
    let mut alone = c.clone();
    alone.word_mentions = false;
    let e = alone
        .validate()
        .expect_err("positions without mentions")
        .to_string();
    assert!(e.contains("mention_positions"), "{e}");
}

#[test]
fn kv_cache_matches_the_full_pass_with_binned_positions_and_tied_heads() {
    // The engine packs head + action-table rows into one matrix; burn adds the two products.
    cache_agrees(&binned());
}

#[test]
fn binned_positions_and_tied_heads_receive_gradients_and_change_the_output() {
    let c = binned();
    let dev = device();
    let model = Astra::seeded(&c, 5, &dev).unwrap();
    let trs = data(&c, 3, 4, 6);
    let refs: Vec<&Trajectory> = trs.iter().collect();
    let batch = Batch::new(&refs, &c).unwrap();
    // The same seed and shapes give the same weights; without the binned embeddings, or
    // without the tie, the logits differ, so neither option is silently ignored.
    let logits = |c: &ModelConfig| {
        let m = Astra::seeded(c, 5, &dev).unwrap();
        values(m.forward(&batch, true).logits[0].clone())
    };
    let a = values(model.forward(&batch, true).logits[0].clone());
    assert_eq!(a, logits(&c), "seeded weights are not reproducible");
    let mut plain = c.clone();
    plain.object_bins.clear();
    plain.proprio_bins.clear();
    let mut notie = c.clone();
    notie.tie_heads = false;
    for (what, other) in [("the binned embeddings", plain), ("the tie", notie)] {
        let b = logits(&other);
        let diff = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(diff > 1e-4, "{what} changed nothing ({diff})");
    }
    // Gradients reach every parameter (the action table through both paths).
    let dev = device().autodiff();
    let model = Astra::seeded(&c, 5, &dev).unwrap();
    let out = model.forward(&batch, true);
    let (bc, _) = behaviour_cloning(&out, &batch);
    let grads = bc.backward();
    let mut v = gradient_check(&model, &grads);
    // The CDL head gets no gradient from BC alone.
    v.missing.retain(|m| !m.starts_with("cdl"));
    assert!(v.missing.is_empty(), "no gradient for {:?}", v.missing);
}

#[test]
fn kv_cache_matches_the_full_pass_at_a_realistic_width() {
    // Several packed column blocks (width 192 = 3 blocks, MLP 768 = 12), heads of 48
    // (three 16-lane chunks), three layers: the engine's tiles and lanes without remainders
    // and with them.
    for decoding in [Decoding::Queries, Decoding::Autoregressive] {
        let mut c = variant(Attention::Trajectory, decoding);
        c.width = 192;
        c.heads = 4;
        c.layers = 3;
        cache_agrees(&c);
    }
}

/// `ModelConfig::min_parameters` is a lower bound of the real count for every shipped
/// configuration (a checkpoint's weights are refused when smaller than it).
#[test]
fn the_parameter_lower_bound_holds_for_every_configuration() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut n = 0;
    // The shipped configurations and the paper study's rows (configs/paper).
    let files: Vec<std::path::PathBuf> = [dir.clone(), dir.join("paper")]
        .iter()
        .flat_map(|d| std::fs::read_dir(d).unwrap().map(|e| e.unwrap().path()))
        .collect();
    for p in files {
        if p.extension().is_some_and(|x| x == "toml") {
            let c = astra_policy::Config::load(&p).unwrap();
            let m = astra_policy::Astra::new(&c.model, &astra_policy::device()).unwrap();
            let (lo, real) = (c.model.min_parameters(), m.parameters() as u64);
            assert!(
                lo <= real && lo * 2 > real / 2,
                "{}: {lo} vs {real}",
                p.display()
            );
            n += 1;
        }
    }
    assert!(n >= 20, "{n} configurations");
}
