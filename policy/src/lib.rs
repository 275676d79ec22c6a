//! # Astra: a transformer policy for embodied instruction following
//!
//! An implementation of the Astra architecture (astra-paper.tex §3) in
//! [burn](https://burn.dev): **trajectory attention** (causal between segments, bidirectional
//! inside a segment), **action queries** (segment-level decoding of all action dimensions in
//! one pass) and **contrastive dynamics learning** (an InfoNCE objective on whole
//! trajectories), with the paper's baselines (causal attention, token-level autoregressive
//! decoding, both) selected by configuration only.
//!
//! The crate knows nothing of robots or simulators: its inputs are token sequences
//! ([`Trajectory`]: prompt ids, per-step object tokens and proprioception, discrete actions).
//!
//! - [`mask`]: the decoding and encoding attention matrices, inspectable as data.
//! - [`model`]: the network ([`Astra`]).
//! - [`loss`]: behaviour cloning and CDL (augmentation, positives, negatives).
//! - [`train`]: AdamW with warm-up and cosine decay, clipping, validation, checkpoints.
//! - [`infer`]: decisions with a KV cache across timesteps, batched over episodes.
//! - [`engine`]: the small-batch CPU kernels decisions run on (packed weights, AVX-512/AVX2
//!   chosen at run time; equal to burn's forward pass to 1e-5).
//! - [`device_named`]: where to train (`cpu`, or `wgpu` with the `wgpu` feature).
//! - [`checkpoint`]: safetensors weights (f32, or f16 for shipping) plus a JSON config.
//! - [`builtin`]: the checkpoint built into the binary (`policy/checkpoints/astra-small/`).
//! - [`data`]: the `astra-demos-v1`/`-v2` datasets written by `astra generate`, and synthetic data.
//!
//! ```
//! use astra_policy::{Astra, Config, Session, State, device};
//!
//! let config = Config::from_toml(astra_policy::configs::TINY, "tiny.toml")?;
//! let dev = device();
//! let model = Astra::seeded(&config.model, 7, &dev)?;
//! let mut session = Session::new(&model, &[vec![3, 4, 5]])?;
//! let c = &config.model;
//! let state = State {
//!     objects: vec![vec![1.0; c.object_features]; 2],
//!     proprio: vec![0.0; c.proprio_features],
//! };
//! let decision = session.act(&[state])?;
//! assert_eq!(decision.actions[0].len(), c.action_bins.len());
//! # Ok::<(), astra_policy::PolicyError>(())
//! ```

pub mod augment;
pub mod batch;
pub mod builtin;
pub mod checkpoint;
pub mod config;
pub mod data;
pub mod engine;
pub mod infer;
pub mod init;
pub mod loss;
pub mod mask;
pub mod model;
pub mod plot;
pub mod train;
pub mod vocab;

pub use batch::{Batch, State, Step, Trajectory};
pub use config::{Attention, Config, Decoding, ModelConfig, TrainConfig};
pub use engine::Engine;
pub use infer::Session;
pub use model::Astra;
pub use vocab::Vocabulary;

/// The configuration files shipped with the crate (`policy/configs/`).
pub mod configs {
    /// A tiny model for tests (2 layers, width 32).
    pub const TINY: &str = include_str!("../configs/tiny.toml");
    /// The paper's 19M configuration (6 layers, 8 heads, width 512).
    pub const ASTRA_19M: &str = include_str!("../configs/astra-19m.toml");
    /// The paper's 38M configuration (12 layers, 16 heads, width 512).
    pub const ASTRA_38M: &str = include_str!("../configs/astra-38m.toml");
}

/// The CPU device (burn's flex backend).
pub fn device() -> burn::tensor::Device {
    burn::tensor::Device::flex()
}

/// The device names [`device_named`] takes in this build.
pub fn device_names() -> Vec<&'static str> {
    let mut v = vec!["cpu"];
    if cfg!(feature = "wgpu") {
        v.push("wgpu[:N]");
    }
    v
}

/// A device by name, for training: `cpu` (burn's flex backend, always built), `wgpu` or
/// `wgpu:N` (the crate feature `wgpu`: burn's cubecl backend over wgpu, so Vulkan on Linux and
/// Windows, Metal on macOS; the default adapter, or discrete GPU N). Decisions ([`Session`])
/// always run on the CPU engine.
///
/// (burn's CUDA backend is not offered: its build downloads a bundled LLVM, which a build
/// without network access cannot do.)
pub fn device_named(name: &str) -> Result<burn::tensor::Device, PolicyError> {
    let (kind, index) = match name.split_once(':') {
        Some((k, i)) => {
            let i: usize = i.parse().map_err(|_| {
                PolicyError::Config(format!("device {name:?}: {i:?} is not a device index"))
            })?;
            (k, Some(i))
        }
        None => (name, None),
    };
    match (kind, index) {
        ("cpu" | "flex", None) => Ok(device()),
        ("wgpu", i) => wgpu_device(name, i),
        _ => Err(PolicyError::Config(format!(
            "unknown device {name:?}; devices here: {}",
            device_names().join(", ")
        ))),
    }
}

#[cfg(feature = "wgpu")]
fn wgpu_device(_name: &str, index: Option<usize>) -> Result<burn::tensor::Device, PolicyError> {
    use burn::tensor::DeviceKind;
    Ok(burn::tensor::Device::wgpu(index.map_or(
        DeviceKind::DefaultDevice,
        DeviceKind::DiscreteGpu,
    )))
}

#[cfg(not(feature = "wgpu"))]
fn wgpu_device(name: &str, _index: Option<usize>) -> Result<burn::tensor::Device, PolicyError> {
    Err(PolicyError::Config(format!(
        "device {name:?}: this build has no wgpu backend (rebuild with `--features wgpu`); devices here: {}",
        device_names().join(", ")
    )))
}

/// Everything that can go wrong, with what and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    /// A configuration value is invalid (names the field).
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A trajectory or state does not fit the model (names the step and field).
    #[error("invalid input: {0}")]
    Data(String),
    /// A dataset file is missing or malformed (names the file).
    #[error("dataset: {0}")]
    Dataset(String),
    /// A checkpoint is missing, truncated or does not match the model (names the tensor).
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// A file could not be read or written.
    #[error("i/o: {0}")]
    Io(String),
    /// The inference session cannot take this call.
    #[error("session: {0}")]
    Session(String),
}

impl PolicyError {
    /// The same error with `what` (a file, a step) in front of the message.
    pub fn context(self, what: &str) -> Self {
        match self {
            Self::Config(m) => Self::Config(format!("{what}: {m}")),
            Self::Data(m) => Self::Data(format!("{what}: {m}")),
            Self::Dataset(m) => Self::Dataset(format!("{what}: {m}")),
            Self::Checkpoint(m) => Self::Checkpoint(format!("{what}: {m}")),
            Self::Io(m) => Self::Io(format!("{what}: {m}")),
            Self::Session(m) => Self::Session(format!("{what}: {m}")),
        }
    }
}
