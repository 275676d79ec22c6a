//! Checkpoints: a folder with `model.safetensors` (every parameter as f32, or f16 for a
//! shipped one, named by its path in the module tree, e.g. `blocks.0.attention.query.weight`),
//! `config.json` (the [`Config`] it was built from) and `vocab.txt` (the vocabulary it was
//! trained with, [`crate::vocab`]). Training adds `optimizer.bpk` (burn's AdamW state) and
//! `state.json` (epoch and step) so a run can resume.
//!
//! Loading checks every tensor: a missing or unexpected name, a shape that differs from the
//! configuration's, a truncated or corrupt file: each is a [`PolicyError::Checkpoint`] naming
//! the tensor and the file. Each file is written to a temporary name and renamed, so an
//! interrupted save never leaves a half-written file behind (the guarantee is per file: a
//! save interrupted between two files leaves the newer vocabulary beside older weights, which
//! only a resumed run reads, and then checks).

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::tensor::{Device, Tensor, TensorData};
use safetensors::tensor::{Dtype, View};

use crate::PolicyError;
use crate::config::Config;
use crate::model::Astra;
use crate::vocab::Vocabulary;

/// File names inside a checkpoint folder.
pub const WEIGHTS: &str = "model.safetensors";
/// The configuration.
pub const CONFIG: &str = "config.json";

struct Owned {
    shape: Vec<usize>,
    bytes: Vec<u8>,
    dtype: Dtype,
}

impl View for &Owned {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

#[derive(Default)]
struct Collect {
    path: Vec<String>,
    tensors: BTreeMap<String, Owned>,
    ids: BTreeMap<String, String>,
}

impl ModuleVisitor for Collect {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        let shape = t.shape().to_vec();
        let data = crate::engine::values(t);
        let bytes = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        let name = self.path.join(".");
        self.ids.insert(name.clone(), param.id.val().to_string());
        self.tensors.insert(
            name,
            Owned {
                shape,
                bytes,
                dtype: Dtype::F32,
            },
        );
    }
}

/// Every parameter of `model` by name.
pub fn named_parameters(model: &Astra) -> BTreeMap<String, Vec<usize>> {
    let mut c = Collect::default();
    model.visit(&mut c);
    c.tensors.into_iter().map(|(k, v)| (k, v.shape)).collect()
}

/// Writes `bytes` to `path` whole or not at all ([`astra_fs::write_atomic`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PolicyError> {
    astra_fs::write_atomic(path, bytes)
        .map_err(|e| PolicyError::Io(format!("{}: {e}", path.display())))
}

/// Saves `model`, `config` and the vocabulary it was trained with into `dir` (created if
/// needed), each file whole or not at all.
pub fn save(
    model: &Astra,
    config: &Config,
    vocab: &Vocabulary,
    dir: &Path,
) -> Result<(), PolicyError> {
    save_as(model, config, vocab, dir, false)
}

/// [`save`] with every parameter rounded to IEEE half precision (`f16`: half the bytes, for
/// a checkpoint that ships; [`load`] reads both). No optimiser state is involved.
pub fn save_f16(
    model: &Astra,
    config: &Config,
    vocab: &Vocabulary,
    dir: &Path,
) -> Result<(), PolicyError> {
    save_as(model, config, vocab, dir, true)
}

fn save_as(
    model: &Astra,
    config: &Config,
    vocab: &Vocabulary,
    dir: &Path,
    f16: bool,
) -> Result<(), PolicyError> {
    if vocab.len() > config.model.vocab_size {
        return Err(PolicyError::Checkpoint(format!(
            "{}: a vocabulary of {} words for a word table of {} rows",
            dir.display(),
            vocab.len(),
            config.model.vocab_size
        )));
    }
    std::fs::create_dir_all(dir).map_err(|e| PolicyError::Io(format!("{}: {e}", dir.display())))?;
    write_atomic(&dir.join(crate::vocab::FILE), vocab.text().as_bytes())?;
    let mut c = Collect::default();
    model.visit(&mut c);
    if f16 {
        for t in c.tensors.values_mut() {
            t.bytes = t
                .bytes
                .chunks_exact(4)
                .flat_map(|b| {
                    half::f16::from_f32(f32::from_le_bytes([b[0], b[1], b[2], b[3]])).to_le_bytes()
                })
                .collect();
            t.dtype = Dtype::F16;
        }
    }
    let mut info = std::collections::HashMap::new();
    info.insert("format".to_string(), "astra-policy-v1".to_string());
    // Parameter ids, so a resumed optimiser (whose state is keyed by them) finds its moments.
    info.insert(
        "param_ids".to_string(),
        serde_json::to_string(&c.ids).map_err(|e| PolicyError::Checkpoint(e.to_string()))?,
    );
    let bytes =
        safetensors::serialize(c.tensors.iter().map(|(k, v)| (k.clone(), v)), Some(info))
            .map_err(|e| PolicyError::Checkpoint(format!("serialising {}: {e}", dir.display())))?;
    let bytes = in_fixed_order(bytes)
        .map_err(|e| PolicyError::Checkpoint(format!("serialising {}: {e}", dir.display())))?;
    write_atomic(&dir.join(WEIGHTS), &bytes)?;
    let json = serde_json::to_string_pretty(config)
        .map_err(|e| PolicyError::Checkpoint(format!("config: {e}")))?;
    write_atomic(&dir.join(CONFIG), json.as_bytes())
}

/// A safetensors header with its entries in a fixed order (names sorted).
#[derive(serde::Serialize, serde::Deserialize)]
struct Header {
    #[serde(rename = "__metadata__", default)]
    metadata: BTreeMap<String, String>,
    #[serde(flatten)]
    tensors: BTreeMap<String, serde_json::Value>,
}

/// `bytes` (a safetensors file) with its header rewritten in a fixed order, the same length
/// and the same data: the crate writes the metadata from a `HashMap`, whose order changes from
/// one run to the next, so the same weights would not give the same file.
fn in_fixed_order(bytes: Vec<u8>) -> Result<Vec<u8>, String> {
    let n = bytes
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(u64::from_le_bytes)
        .ok_or("no header length")?;
    let end = usize::try_from(n)
        .ok()
        .and_then(|n| n.checked_add(8))
        .filter(|&end| end <= bytes.len())
        .ok_or("a header longer than the file")?;
    let header: Header = serde_json::from_slice(&bytes[8..end]).map_err(|e| e.to_string())?;
    let mut text = serde_json::to_vec(&header).map_err(|e| e.to_string())?;
    if text.len() > end - 8 {
        return Err("the header grew when reordered".into());
    }
    // Padded as the crate pads it (spaces, to the same length).
    text.resize(end - 8, b' ');
    let mut out = Vec::with_capacity(bytes.len());
    out.extend_from_slice(&bytes[..8]);
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[end..]);
    Ok(out)
}

struct Load<'a> {
    path: Vec<String>,
    file: &'a safetensors::SafeTensors<'a>,
    source: String,
    /// How errors name the configuration the shapes come from ("the configuration", or
    /// "the configuration DIR/config.json" where there is a file).
    config: String,
    error: Option<PolicyError>,
    seen: Vec<String>,
    ids: BTreeMap<String, String>,
    /// Parameters under these prefixes may be missing from the file (they keep the model's).
    optional: Vec<&'static str>,
}

impl ModuleMapper for Load<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if self.error.is_some() {
            return param;
        }
        let name = self.path.join(".");
        self.seen.push(name.clone());
        let view = match self.file.tensor(&name) {
            Ok(v) => v,
            Err(_) if self.optional.iter().any(|p| name.starts_with(p)) => return param,
            Err(_) => {
                self.error = Some(PolicyError::Checkpoint(format!(
                    "{}: tensor {name} is missing ({} has it)",
                    self.source, self.config
                )));
                return param;
            }
        };
        let expected = param.val().shape().to_vec();
        if !matches!(view.dtype(), Dtype::F32 | Dtype::F16) {
            self.error = Some(PolicyError::Checkpoint(format!(
                "{}: tensor {name} is {:?}, expected F32 or F16",
                self.source,
                view.dtype()
            )));
            return param;
        }
        if view.shape() != expected.as_slice() {
            self.error = Some(PolicyError::Checkpoint(format!(
                "{}: tensor {name} has shape {:?}, {} gives {:?}",
                self.source,
                view.shape(),
                self.config,
                expected
            )));
            return param;
        }
        let values: Vec<f32> = if view.dtype() == Dtype::F16 {
            view.data()
                .chunks_exact(2)
                .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
                .collect()
        } else {
            view.data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect()
        };
        if let Some(x) = values.iter().find(|x| !x.is_finite()) {
            self.error = Some(PolicyError::Checkpoint(format!(
                "{}: tensor {name} holds a non-finite value {x}",
                self.source
            )));
            return param;
        }
        let id = self.ids.get(&name).and_then(|s| s.parse::<u64>().ok());
        let (old_id, t, mapper) = param.consume();
        let device: Device = t.device();
        let mut fresh = Tensor::<D>::from_data(TensorData::new(values, expected), &device);
        if t.is_require_grad() {
            fresh = fresh.require_grad();
        }
        Param::from_mapped_value(id.map_or(old_id, ParamId::from), fresh, mapper)
    }
}

/// Loads the weights of `dir/model.safetensors` into `model` (built from the same config).
pub fn load_weights(model: Astra, dir: &Path) -> Result<Astra, PolicyError> {
    let path = dir.join(WEIGHTS);
    let bytes = astra_fs::read_bytes(&path, astra_fs::MAX_DATA_BYTES)
        .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", path.display())))?;
    load_weights_from(model, &bytes, &path.display().to_string())
}

/// Loads the weights of a safetensors file's `bytes` (named `source` in errors) into `model`.
pub fn load_weights_from(model: Astra, bytes: &[u8], source: &str) -> Result<Astra, PolicyError> {
    weights_into(model, bytes, source, "the configuration")
}

/// Loads the weights of `dir/model.safetensors` into `model`, the parameters whose names start
/// with one of `added` allowed to be missing from the file (they keep `model`'s weights;
/// [`crate::config::ModelConfig::added_parameters`]); every other tensor must be there as for
/// [`load_weights`].
pub fn load_weights_adding(
    model: Astra,
    dir: &Path,
    added: &[&'static str],
) -> Result<Astra, PolicyError> {
    let path = dir.join(WEIGHTS);
    let bytes = astra_fs::read_bytes(&path, astra_fs::MAX_DATA_BYTES)
        .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", path.display())))?;
    let source = path.display().to_string();
    weights_with(model, &bytes, &source, "the configuration", added.to_vec())
}

/// [`load_weights_from`], its errors naming the configuration as `config`.
fn weights_into(
    model: Astra,
    bytes: &[u8],
    source: &str,
    config: &str,
) -> Result<Astra, PolicyError> {
    weights_with(model, bytes, source, config, Vec::new())
}

/// [`weights_into`], the parameters under the prefixes `optional` allowed to be missing from
/// the file.
fn weights_with(
    model: Astra,
    bytes: &[u8],
    source: &str,
    config: &str,
    optional: Vec<&'static str>,
) -> Result<Astra, PolicyError> {
    let path = source;
    let file = safetensors::SafeTensors::deserialize(bytes).map_err(|e| {
        PolicyError::Checkpoint(format!("{path}: not a readable safetensors file ({e})"))
    })?;
    let ids = safetensors::SafeTensors::read_metadata(bytes)
        .ok()
        .and_then(|(_, meta)| meta.metadata().as_ref()?.get("param_ids").cloned())
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or_default();
    let mut m = Load {
        path: Vec::new(),
        file: &file,
        source: path.to_string(),
        config: config.to_string(),
        error: None,
        seen: Vec::new(),
        ids,
        optional,
    };
    let model = model.map(&mut m);
    if let Some(e) = m.error {
        return Err(e);
    }
    if let Some(extra) = file
        .names()
        .into_iter()
        .find(|n| !m.seen.iter().any(|s| s == n))
    {
        return Err(PolicyError::Checkpoint(format!(
            "{path}: tensor {extra} is not a parameter of {config}"
        )));
    }
    Ok(model)
}

/// Loads a checkpoint from memory: the bytes of its `config.json` and `model.safetensors`
/// (a checkpoint built into a binary with `include_bytes!`), `source` naming it in errors.
pub fn load_from(
    config_json: &str,
    weights: &[u8],
    source: &str,
    device: &Device,
) -> Result<(Astra, Config), PolicyError> {
    let cname = format!("{source}/{CONFIG}");
    let wname = format!("{source}/{WEIGHTS}");
    let config = Config::from_json(config_json, &cname)?;
    let named = format!("the configuration {cname}");
    fits(&config, weights.len() as u64, &wname, &named)?;
    let model = Astra::new(&config.model, device)?;
    Ok((weights_into(model, weights, &wname, &named)?, config))
}

/// Loads a checkpoint folder: its configuration and the model with its weights. An error
/// from the weights that the configuration decides (a shape, a missing or extra tensor, a
/// file too small for the model) names both files.
pub fn load(dir: &Path, device: &Device) -> Result<(Astra, Config), PolicyError> {
    let cpath = dir.join(CONFIG);
    let text = astra_fs::read_text(&cpath)
        .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", cpath.display())))?;
    let config = Config::from_json(&text, &cpath.display().to_string())?;
    let named = format!("the configuration {}", cpath.display());
    let wpath = dir.join(WEIGHTS);
    let wname = wpath.display().to_string();
    let bytes = astra_fs::read_bytes(&wpath, astra_fs::MAX_DATA_BYTES)
        .map_err(|e| PolicyError::Checkpoint(format!("{wname}: {e}")))?;
    fits(&config, bytes.len() as u64, &wname, &named)?;
    let model = Astra::new(&config.model, device)?;
    Ok((weights_into(model, &bytes, &wname, &named)?, config))
}

/// Refuses a configuration whose model cannot be in a weights file of `size` bytes (at least
/// two bytes per parameter), before the model is built: a damaged `config.json` must not
/// allocate a model the file could never fill.
fn fits(config: &Config, size: u64, weights: &str, named: &str) -> Result<(), PolicyError> {
    let need = config.model.min_parameters().saturating_mul(2);
    if need > size {
        return Err(PolicyError::Checkpoint(format!(
            "{weights}: {size} bytes, but {named} describes a model of at least {} \
             parameters ({need} bytes in half precision)",
            config.model.min_parameters()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::in_fixed_order;

    /// A safetensors file of one f32 tensor with `header` (padded to 8 bytes) and its data.
    fn file(header: &str) -> Vec<u8> {
        let mut h = header.as_bytes().to_vec();
        h.resize(h.len().div_ceil(8) * 8, b' ');
        let mut out = (h.len() as u64).to_le_bytes().to_vec();
        out.extend_from_slice(&h);
        out.extend_from_slice(&1.5f32.to_le_bytes());
        out
    }

    #[test]
    fn a_header_in_either_order_is_written_the_same() {
        let t = r#""w":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}"#;
        let a = file(&format!(
            r#"{{"__metadata__":{{"param_ids":"{{}}","format":"astra-policy-v1"}},{t}}}"#
        ));
        let b = file(&format!(
            r#"{{{t},"__metadata__":{{"format":"astra-policy-v1","param_ids":"{{}}"}}}}"#
        ));
        assert_ne!(a, b);
        let (fa, fb) = (
            in_fixed_order(a.clone()).unwrap(),
            in_fixed_order(b).unwrap(),
        );
        assert_eq!(fa, fb);
        assert_eq!(fa.len(), a.len());
        let st = safetensors::SafeTensors::deserialize(&fa).unwrap();
        assert_eq!(st.tensor("w").unwrap().data(), 1.5f32.to_le_bytes());
        let (_, meta) = safetensors::SafeTensors::read_metadata(&fa).unwrap();
        let m = meta.metadata().as_ref().unwrap();
        assert_eq!(m["format"], "astra-policy-v1");
        assert_eq!(m["param_ids"], "{}");
        // A header length past the file is an error, not a panic.
        let mut bad = fa.clone();
        bad[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(in_fixed_order(bad).is_err());
    }
}
