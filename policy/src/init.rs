//! Seeded, reproducible initialisation.
//!
//! burn draws initial weights from a per-device generator that other threads share; to make
//! "same seed, same model" hold whatever else runs, [`reinitialise`] overwrites every parameter
//! from a ChaCha generator in module order, GPT-2 style: linear weights and embeddings
//! `N(0, 0.02²)`, biases 0 (a copy head's gate: [`crate::model::COPY_GATE_BIAS`]), layer-norm
//! scales 1 and shifts 0, action queries `N(0, 0.02²)`, word-mention rows 0.

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr_lite::normal;

use crate::PolicyError;
use crate::config::ModelConfig;
use crate::model::Astra;

/// A standard normal sample by Box–Muller (rand 0.9 has no `Normal` without rand_distr).
pub(crate) mod rand_distr_lite {
    use rand::Rng;

    /// One `N(0, 1)` sample.
    pub fn normal(rng: &mut impl Rng) -> f64 {
        let u1: f64 = rng.random::<f64>().max(1e-300);
        let u2: f64 = rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The standard deviation of every initial weight drawn from a normal (and of the fresh
/// words of [`crate::augment`], which stand in for untrained word rows).
pub(crate) const INIT_STD: f64 = 0.02;

struct Reinit {
    rng: ChaCha8Rng,
    path: Vec<String>,
}

impl ModuleMapper for Reinit {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let last = self.path.last().map(String::as_str).unwrap_or("");
        let parent = self
            .path
            .iter()
            .rev()
            .nth(1)
            .map(String::as_str)
            .unwrap_or("");
        let rng = &mut self.rng;
        param.map(|t| {
            let shape = t.shape();
            let n = shape.num_elements();
            let values: Vec<f32> = match (parent, last) {
                (p, "gamma") if p.starts_with("norm") => vec![1.0; n],
                (p, "beta") if p.starts_with("norm") => vec![0.0; n],
                // A copy head's gate starts nearly closed (crate::model::COPY_GATE_BIAS).
                ("gate", "bias") => vec![crate::model::COPY_GATE_BIAS; n],
                // The word-mention rows and their position rows start at zero
                // (crate::ModelConfig::word_mentions, mention_positions).
                (_, "mention" | "mention_position") => vec![0.0; n],
                (_, "bias") => vec![0.0; n],
                _ => (0..n).map(|_| (INIT_STD * normal(rng)) as f32).collect(),
            };
            let device: Device = t.device();
            let fresh = Tensor::<D>::from_data(TensorData::new(values, shape), &device);
            if t.is_require_grad() {
                fresh.require_grad()
            } else {
                fresh
            }
        })
    }
}

/// Overwrites every parameter of `model` from `seed`.
pub fn reinitialise(model: Astra, seed: u64) -> Astra {
    let mut m = Reinit {
        rng: ChaCha8Rng::seed_from_u64(seed),
        path: Vec::new(),
    };
    model.map(&mut m)
}

/// `model` with the rows of the word table at `ids` drawn again from `seed` like an
/// untrained row (`N(0, 0.02²)`), every other parameter unchanged; ids past the table are
/// ignored. A warm start uses it for the words [`crate::augment`] keeps fresh: their rows
/// never train, so they must hold what an untrained row holds, not what an earlier run
/// learned for them.
pub fn redraw_word_rows(
    mut model: Astra,
    ids: &std::collections::BTreeSet<u32>,
    seed: u64,
) -> Result<Astra, PolicyError> {
    if ids.is_empty() {
        return Ok(model);
    }
    let width = model.config.width;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7265_6472_6177);
    let table = model.word.weight.val();
    let (shape, device, grad) = (table.shape(), table.device(), table.is_require_grad());
    let mut values: Vec<f32> = table
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| PolicyError::Checkpoint(format!("word table: {e:?}")))?;
    let rows = values.len() / width.max(1);
    for &id in ids {
        let id = id as usize;
        if id < rows {
            for v in &mut values[id * width..(id + 1) * width] {
                *v = (INIT_STD * normal(&mut rng)) as f32;
            }
        }
    }
    let fresh = Tensor::<2>::from_data(TensorData::new(values, shape), &device);
    let fresh = if grad { fresh.require_grad() } else { fresh };
    model.word.weight = model.word.weight.map(|_| fresh);
    Ok(model)
}

impl Astra {
    /// A model whose weights depend only on `config` and `seed`.
    pub fn seeded(config: &ModelConfig, seed: u64, device: &Device) -> Result<Self, PolicyError> {
        Ok(reinitialise(Astra::new(config, device)?, seed))
    }
}
