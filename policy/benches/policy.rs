//! Policy speed: decision latency with the KV cache (19M, 10-step history), the same without
//! the cache, segment-level vs autoregressive decoding, the matrix products of a decision
//! (burn's matmul against the inference engine's packed kernels), and training throughput
//! (tokens/s) of the tiny and 19M configurations. `cargo bench -p astra-policy --bench policy`.

use std::hint::black_box;

use astra_policy::batch::{Batch, State, Trajectory};
use astra_policy::data::synthetic;
use astra_policy::engine::Packed;
use astra_policy::loss::behaviour_cloning;
use astra_policy::train::clip_global_norm;
use astra_policy::{Astra, Config, Decoding, ModelConfig, Session, configs, device};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Distribution, Tensor};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn config(text: &str) -> Config {
    Config::from_toml(text, "bench").expect("config")
}

fn states(t: &Trajectory, k: usize) -> State {
    State {
        objects: t.steps[k].objects.clone(),
        proprio: t.steps[k].proprio.clone(),
    }
}

/// A session that has made `history` decisions; returns it and the next state.
fn primed(model: &Astra, c: &ModelConfig, history: usize) -> (Session, State) {
    let mut m = c.clone();
    m.max_objects = 5;
    let t = &synthetic(&m, 1, history + 1, 3)[0];
    let mut s = Session::new(model, std::slice::from_ref(&t.prompt)).expect("session");
    for k in 0..history {
        s.act(&[states(t, k)]).expect("act");
    }
    (s, states(t, history))
}

fn decision(c: &mut Criterion) {
    let mut g = c.benchmark_group("decision_19m");
    g.sample_size(20);
    let cfg = config(configs::ASTRA_19M);
    for decoding in [Decoding::Queries, Decoding::Autoregressive] {
        let mut m = cfg.model.clone();
        m.decoding = decoding;
        let model = Astra::seeded(&m, 0, &device()).expect("model");
        let (session, next) = primed(&model, &m, 9);
        let name = match decoding {
            Decoding::Queries => "kv_cache_queries_step10",
            Decoding::Autoregressive => "kv_cache_autoregressive_step10",
        };
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut s = session.clone();
                black_box(s.act(std::slice::from_ref(&next)).expect("act"))
            })
        });
    }
    // Without the cache: the whole 10-step sequence through the model for one decision.
    let model = Astra::seeded(&cfg.model, 0, &device()).expect("model");
    let mut m = cfg.model.clone();
    m.max_objects = 5;
    let t = synthetic(&m, 1, 10, 3);
    let refs: Vec<&Trajectory> = t.iter().collect();
    let batch = Batch::new(&refs, &cfg.model).expect("batch");
    g.bench_function("uncached_queries_step10", |b| {
        b.iter(|| black_box(model.forward(&batch, true).logits.len()))
    });
    // Autoregressive decoding without a cache: one full pass per action dimension.
    let mut ar = cfg.model.clone();
    ar.decoding = Decoding::Autoregressive;
    let ar_model = Astra::seeded(&ar, 0, &device()).expect("model");
    g.bench_function("uncached_autoregressive_step10", |b| {
        b.iter(|| {
            for _ in 0..ar.action_dims() {
                black_box(ar_model.forward(&batch, true).logits.len());
            }
        })
    });
    g.finish();
}

/// The 36 weight matrices of the 19M model's blocks (per layer Q, K, V, output 512×512,
/// MLP 512×2048 and 2048×512) applied to 20 rows, the new tokens of one decision: burn's
/// matmul (gemm) against the engine's packed kernels.
fn products(c: &mut Criterion) {
    let mut g = c.benchmark_group("products_19m_20rows");
    g.sample_size(20);
    let dev = device();
    let shapes: Vec<(usize, usize)> = (0..6)
        .flat_map(|_| {
            [
                (512, 512),
                (512, 512),
                (512, 512),
                (512, 512),
                (512, 2048),
                (2048, 512),
            ]
        })
        .collect();
    let flops: usize = shapes.iter().map(|(k, n)| 2 * 20 * k * n).sum();
    g.throughput(Throughput::Elements(flops as u64));
    let weights: Vec<Tensor<2>> = shapes
        .iter()
        .map(|&(k, n)| Tensor::<2>::random([k, n], Distribution::Uniform(-0.05, 0.05), &dev))
        .collect();
    let inputs: Vec<Tensor<2>> = [512, 2048]
        .iter()
        .map(|&k| Tensor::<2>::random([20, k], Distribution::Uniform(-1.0, 1.0), &dev))
        .collect();
    g.bench_function("burn_matmul", |b| {
        b.iter(|| {
            for w in &weights {
                let x = &inputs[usize::from(w.dims()[0] == 2048)];
                black_box(x.clone().matmul(w.clone()).into_data());
            }
        })
    });
    let packed: Vec<Packed> = weights
        .iter()
        .map(|w| {
            let [k, n] = w.dims();
            let v = w
                .to_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("f32");
            Packed::new(&v, &vec![0.0; n], k, n)
        })
        .collect();
    let xs: Vec<Vec<f32>> = inputs
        .iter()
        .map(|x| {
            x.to_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("f32")
        })
        .collect();
    g.bench_function("engine_packed", |b| {
        b.iter(|| {
            for p in &packed {
                let x = &xs[usize::from(p.inputs() == 2048)];
                black_box(p.forward(x, 20));
            }
        })
    });
    g.finish();
}

fn training(c: &mut Criterion) {
    let mut g = c.benchmark_group("train_step");
    g.sample_size(10);
    // The shipped astra-small configuration at the length of the training data's episodes
    // (about 8-12 decisions, up to 20; 5 objects), dropout 0.1 as configured.
    const SMALL: &str = include_str!("../configs/astra-small-binned-fresh-all.toml");
    for (name, text, batch_size, steps) in [
        ("tiny", configs::TINY, 16, 8),
        ("19m", configs::ASTRA_19M, 16, 8),
        ("small", SMALL, 16, 16),
    ] {
        let cfg = config(text);
        // The synthetic trajectories' layout (5 objects); the model as configured (tiny:
        // dropout 0, 19m and small: 0.1).
        let mut m = cfg.model.clone();
        m.max_objects = m.max_objects.min(5);
        let dev = device().autodiff();
        let data = synthetic(&m, batch_size, steps, 1);
        let refs: Vec<&Trajectory> = data.iter().collect();
        let batch = Batch::new(&refs, &cfg.model).expect("batch");
        let mut model = Some(Astra::seeded(&cfg.model, 0, &dev).expect("model"));
        let mut optim = AdamWConfig::new().init();
        g.throughput(Throughput::Elements(batch.tokens(&cfg.model) as u64));
        g.bench_function(format!("{name}_bc_batch16_{steps}steps"), |b| {
            b.iter(|| {
                let mdl = model.take().expect("model");
                let out = mdl.forward(&batch, true);
                let (loss, _) = behaviour_cloning(&out, &batch);
                let mut grads = GradientsParams::from_grads(loss.backward(), &mdl);
                clip_global_norm(&mdl, &mut grads, 1.0);
                model = Some(optim.step(1e-4, mdl, grads));
            })
        });
    }
    g.finish();
}

criterion_group!(benches, decision, products, training);
criterion_main!(benches);
