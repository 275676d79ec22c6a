//! The checkpoint built into the binary, as the Panda's description is: `astra run` and
//! `astra eval` act with it by default, from any directory, with nothing to download.
//!
//! It is `policy/checkpoints/astra-small/` (weights in half precision, the configuration, the
//! vocabulary of the data it was trained on, and `card.json`: how it was made and what it
//! measured). `policy/recipes/astra-small.sh` reproduces it from a fresh clone.
//!
//! ```
//! let (model, config) = astra_policy::builtin::load(&astra_policy::device())?;
//! assert_eq!(model.config(), &config.model);
//! assert!(astra_policy::builtin::VOCAB.starts_with("<pad>\n<unk>\n"));
//! let card: serde_json::Value = serde_json::from_str(astra_policy::builtin::CARD).unwrap();
//! assert_eq!(card["name"], astra_policy::builtin::NAME);
//! # Ok::<(), astra_policy::PolicyError>(())
//! ```

use burn::tensor::Device;

use crate::PolicyError;
use crate::config::Config;
use crate::model::Astra;

/// The built-in checkpoint's name.
pub const NAME: &str = "astra-small";
/// Its `config.json`.
pub const CONFIG_JSON: &str = include_str!("../checkpoints/astra-small/config.json");
/// Its `model.safetensors`.
pub const WEIGHTS: &[u8] = include_bytes!("../checkpoints/astra-small/model.safetensors");
/// The vocabulary of its training data (`vocab.txt`).
pub const VOCAB: &str = include_str!("../checkpoints/astra-small/vocab.txt");
/// `card.json`: its recipe, selection and measured success rates with their commands.
pub const CARD: &str = include_str!("../checkpoints/astra-small/card.json");

/// The built-in model and its configuration.
pub fn load(device: &Device) -> Result<(Astra, Config), PolicyError> {
    crate::checkpoint::load_from(CONFIG_JSON, WEIGHTS, &format!("built-in {NAME}"), device)
}
