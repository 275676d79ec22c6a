//! Export of an `astra generate` dataset as a [LeRobot](https://github.com/huggingface/lerobot)
//! **v3.0** dataset, state-only (no images or videos), for `LeRobotDataset(repo_id, root=OUT)`.
//!
//! One frame per decision (a keypose), so `fps` is decisions per second of the timeline
//! (`timestamp = frame_index / fps`), not a control rate. The files, in one chunk:
//!
//! - `meta/info.json`: `codebase_version` "v3.0", `robot_type`, `fps`, totals, `splits`
//!   (`train`: every episode), `data_path`, `features` (dtype, shape, names).
//! - `meta/stats.json`: min, max, mean, std, count and the 1/10/50/90/99 % quantiles of every
//!   feature (`next.done` as 0/1); those of `observation.state` include the zero padding of
//!   absent object slots (`observation.object_mask` says which).
//! - `meta/tasks.parquet`: `task_index` and the prompt string `task`, with the pandas
//!   metadata that makes `task` the index (as LeRobot reads it with `pd.read_parquet`).
//! - `meta/episodes/chunk-000/file-000.parquet`: one row per episode (`episode_index`,
//!   `tasks`, `length`, the data file's chunk and index, `dataset_from_index` and
//!   `dataset_to_index`) plus the source episode's `astra/index`, `astra/seed` and
//!   `astra/success`.
//! - `data/chunk-000/file-000.parquet`, one row per frame:
//!   - `observation.state` (float32 × P + K·F): the proprioception features, then the
//!     object tokens of [`astra_scenarios::dataset::OBJECT_FEATURES`] of up to K objects (K the
//!     most any frame of the dataset has), zero-padded; `observation.object_mask`
//!     (float32 × K) says which are real;
//!   - `action` (float32 × 7): what the trainer learns, the label when the dataset is
//!     labelled (DART, DAgger) and the executed keypose otherwise, as bin centres (x, y, z in
//!     m; roll, pitch, yaw in rad; gripper 0 close, 1 open); `action.bins` (int64 × 7) the
//!     same as the action space's bins; `action.executed` (float32 × 7) the keypose that ran;
//!   - `next.reward` (float32: 1 on the last frame of a successful episode) and `next.done`
//!     (bool: the last frame);
//!   - `timestamp` (float32), `frame_index`, `episode_index`, `index`, `task_index` (int64).
//!
//! Episodes without a decision are left out (LeRobot's episodes have frames), and so are steps
//! whose keypose has no bins (stored as `[]`), as the trainer leaves them out. The output is
//! written to a temporary folder beside `OUT` and renamed into place, so `OUT` is either the
//! whole export or absent; an existing `OUT` is refused, not overwritten.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch, StringArray,
};
use arrow_schema::{DataType, Field, Schema};
use astra_dataset::{self as format, Header};
use astra_scenarios::action::{ACTION_DIMS, ACTION_NAMES, ActionSpace, Bins};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde_json::{Value, json};

/// The LeRobot dataset version written.
pub const CODEBASE_VERSION: &str = "v3.0";

/// The dataset formats read (those `astra generate` writes: [`astra_dataset`]).
pub const FORMATS: [&str; 2] = astra_dataset::FORMATS;

/// The data file of the one chunk (LeRobot's `data_path` with chunk and file 0).
pub const DATA_FILE: &str = "data/chunk-000/file-000.parquet";

/// The episodes file of the one chunk.
pub const EPISODES_FILE: &str = "meta/episodes/chunk-000/file-000.parquet";

/// The quantiles LeRobot's statistics carry (`q01` ... `q99`).
pub const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// What can go wrong.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The dataset folder is unreadable or malformed; names the file and the problem.
    #[error("{path}: {message}")]
    Dataset {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The output folder exists already.
    #[error("{0}: exists (the export does not overwrite; remove it or choose another folder)")]
    Exists(PathBuf),
    /// The options are unusable.
    #[error("{0}")]
    Options(String),
    /// Writing failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The parquet writer failed.
    #[error("{path}: {source}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The error.
        source: parquet::errors::ParquetError,
    },
    /// An Arrow array could not be built.
    #[error("{0}")]
    Arrow(#[from] arrow_schema::ArrowError),
}

/// Export options.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// Frames (decisions) per second of the timeline (> 0).
    pub fps: u32,
    /// `robot_type` in `meta/info.json`.
    pub robot_type: String,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            fps: 1,
            robot_type: "franka_panda".into(),
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    /// Episodes written.
    pub episodes: usize,
    /// Source episodes left out because they have no decision.
    pub empty_episodes: usize,
    /// Steps left out because their keypose has no bins (stored as `[]`: outside the action
    /// space), as the trainer leaves them out.
    pub skipped_steps: usize,
    /// Frames written.
    pub frames: usize,
    /// Distinct task strings (prompts).
    pub tasks: usize,
    /// Object slots per frame (K).
    pub object_slots: usize,
    /// Length of `observation.state`.
    pub state_dim: usize,
    /// Whether `action` holds the dataset's labels (else the executed keypose).
    pub labelled: bool,
}

/// One source frame.
struct Frame {
    state: Vec<f32>,
    mask: Vec<f32>,
    action: [f32; ACTION_DIMS],
    bins: [i64; ACTION_DIMS],
    executed: [f32; ACTION_DIMS],
}

/// One source episode.
struct Episode {
    index: i64,
    seed: u64,
    success: bool,
    prompt: String,
    frames: Vec<Frame>,
}

fn bad(path: &Path, message: impl Into<String>) -> ExportError {
    ExportError::Dataset {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

fn numbers(v: &[f64], what: &str, len: usize, path: &Path) -> Result<Vec<f64>, ExportError> {
    if v.len() != len {
        return Err(bad(
            path,
            format!("{what} has {} numbers, the dataset says {len}", v.len()),
        ));
    }
    Ok(v.to_vec())
}

fn bins_of(v: &[usize], what: &str, space: &ActionSpace, path: &Path) -> Result<Bins, ExportError> {
    let b: Bins = v.try_into().map_err(|_| {
        bad(
            path,
            format!("{what} has {} bins, an action has {ACTION_DIMS}", v.len()),
        )
    })?;
    space
        .values(&b)
        .map_err(|e| bad(path, format!("{what}: {e}")))?;
    Ok(b)
}

fn format_err(e: astra_dataset::DatasetError) -> ExportError {
    use astra_dataset::DatasetError as E;
    let (path, message) = match e {
        E::Io { path, message } | E::Parse { path, message } => (path, message),
        E::Format { path, found } => (
            path,
            format!("format {found:?}: this export reads {}", FORMATS.join(", ")),
        ),
    };
    ExportError::Dataset { path, message }
}

/// The header, the action space and every episode of an `astra generate` dataset folder.
type Source = (Header, ActionSpace, Vec<(PathBuf, format::Episode)>);

fn read(dir: &Path) -> Result<Source, ExportError> {
    let header = Header::read(dir).map_err(format_err)?;
    let a = &header.action_space;
    let space = ActionSpace {
        lo: a.lo,
        hi: a.hi,
        position_bins: a.position_bins,
        rotation_bins: a.rotation_bins,
    };
    space
        .validate()
        .map_err(|e| bad(&dir.join(astra_dataset::HEADER_FILE), e.to_string()))?;
    let files = astra_dataset::episode_files(dir).map_err(format_err)?;
    let mut episodes = Vec::with_capacity(files.len());
    for f in files {
        let e = format::Episode::read(&f).map_err(format_err)?;
        episodes.push((f, e));
    }
    Ok((header, space, episodes))
}

type Parsed = (Episode, Vec<Vec<Vec<f64>>>, Vec<Vec<f64>>, usize);

fn episode(
    path: &Path,
    v: &format::Episode,
    proprio: usize,
    features: usize,
    labelled: bool,
    space: &ActionSpace,
) -> Result<Parsed, ExportError> {
    let mut frames = Vec::with_capacity(v.steps.len());
    let (mut all_objects, mut all_proprio) = (Vec::new(), Vec::new());
    let mut skipped = 0;
    for (t, s) in v.steps.iter().enumerate() {
        let p = numbers(&s.proprio, &format!("steps[{t}].proprio"), proprio, path)?;
        let objs = s
            .objects
            .iter()
            .enumerate()
            .map(|(k, o)| numbers(o, &format!("steps[{t}].objects[{k}]"), features, path))
            .collect::<Result<Vec<_>, _>>()?;
        // A keypose the action space could not discretise is stored as `[]`; the trainer
        // skips such steps (policy::data), and so does the export.
        if s.action.is_empty() || (labelled && s.label.as_ref().is_some_and(Vec::is_empty)) {
            skipped += 1;
            continue;
        }
        let executed = bins_of(&s.action, &format!("steps[{t}].action"), space, path)?;
        let target = match &s.label {
            Some(l) if labelled => bins_of(l, &format!("steps[{t}].label"), space, path)?,
            _ if labelled => {
                return Err(bad(
                    path,
                    format!("steps[{t}] has no label in a labelled dataset"),
                ));
            }
            _ => executed,
        };
        let f32s = |b: &Bins| -> [f32; ACTION_DIMS] {
            let v = space.values(b).unwrap_or([0.0; ACTION_DIMS]);
            v.map(|x| x as f32)
        };
        frames.push(Frame {
            state: Vec::new(),
            mask: Vec::new(),
            action: f32s(&target),
            bins: target.map(|b| b as i64),
            executed: f32s(&executed),
        });
        all_objects.push(objs);
        all_proprio.push(p);
    }
    Ok((
        Episode {
            index: v.index as i64,
            seed: v.seed,
            success: v.success,
            prompt: v.prompt.clone(),
            frames,
        },
        all_objects,
        all_proprio,
        skipped,
    ))
}

/// Per-dimension statistics of `rows` (each of length `dim`), as LeRobot's `stats.json`
/// writes them: min, max, mean, std (population), count, and the quantiles of
/// [`QUANTILES`] (linear interpolation between order statistics, numpy's default).
pub fn stats(rows: &[Vec<f64>], dim: usize) -> Value {
    let n = rows.len();
    let mut out = serde_json::Map::new();
    let column = |d: usize| -> Vec<f64> {
        let mut c: Vec<f64> = rows.iter().map(|r| r[d]).collect();
        c.sort_by(f64::total_cmp);
        c
    };
    let cols: Vec<Vec<f64>> = (0..dim).map(column).collect();
    let per = |f: &dyn Fn(&[f64]) -> f64| -> Value {
        json!(cols.iter().map(|c| f(c)).collect::<Vec<f64>>())
    };
    out.insert("min".into(), per(&|c| c.first().copied().unwrap_or(0.0)));
    out.insert("max".into(), per(&|c| c.last().copied().unwrap_or(0.0)));
    let mean = |c: &[f64]| c.iter().sum::<f64>() / c.len().max(1) as f64;
    out.insert("mean".into(), per(&mean));
    out.insert(
        "std".into(),
        per(&|c| {
            let m = mean(c);
            (c.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / c.len().max(1) as f64).sqrt()
        }),
    );
    out.insert("count".into(), json!([n]));
    for (name, q) in QUANTILES {
        out.insert(name.into(), per(&|c| quantile(c, q)));
    }
    Value::Object(out)
}

/// The `q` quantile of sorted `c` (numpy's linear method); 0 for an empty slice.
pub fn quantile(c: &[f64], q: f64) -> f64 {
    if c.is_empty() {
        return 0.0;
    }
    let h = (c.len() - 1) as f64 * q;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    c[lo] + (h - lo as f64) * (c[hi] - c[lo])
}

fn fixed_list(values: Vec<f32>, size: usize) -> Result<ArrayRef, ExportError> {
    let item = Arc::new(Field::new("item", DataType::Float32, true));
    Ok(Arc::new(FixedSizeListArray::try_new(
        item,
        size as i32,
        Arc::new(Float32Array::from(values)),
        None,
    )?))
}

fn fixed_list_i64(values: Vec<i64>, size: usize) -> Result<ArrayRef, ExportError> {
    let item = Arc::new(Field::new("item", DataType::Int64, true));
    Ok(Arc::new(FixedSizeListArray::try_new(
        item,
        size as i32,
        Arc::new(Int64Array::from(values)),
        None,
    )?))
}

fn write_parquet(
    path: &Path,
    batch: &RecordBatch,
    pandas: Option<String>,
) -> Result<(), ExportError> {
    if let Some(dir) = path.parent() {
        fs::create_dir_all(dir).map_err(|source| ExportError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_key_value_metadata(pandas.map(|p| vec![KeyValue::new("pandas".into(), p)]))
        .build();
    let pq = |source| ExportError::Parquet {
        path: path.to_path_buf(),
        source,
    };
    // Into memory, then written whole and synced (the files are small: one chunk).
    let mut w = ArrowWriter::try_new(Vec::new(), batch.schema(), Some(props)).map_err(pq)?;
    w.write(batch).map_err(pq)?;
    let bytes = w.into_inner().map_err(pq)?;
    astra_fs::write_atomic(path, &bytes).map_err(|source| ExportError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn feature(dtype: &str, names: Option<Vec<String>>, dim: usize) -> Value {
    json!({"dtype": dtype, "shape": [dim], "names": names})
}

/// The pandas metadata of `meta/tasks.parquet`: `task` is the index, `task_index` the one
/// column (what `pd.DataFrame({"task_index": ...}, index=pd.Index(tasks, name="task"))`
/// writes).
pub fn tasks_pandas_metadata() -> String {
    json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
                "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "astra-lerobot", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.3"
    })
    .to_string()
}

/// Exports the dataset folder `dataset` to `out` (which must not exist).
pub fn export(
    dataset: &Path,
    out: &Path,
    options: &ExportOptions,
) -> Result<ExportSummary, ExportError> {
    if options.fps == 0 {
        return Err(ExportError::Options("--fps must be at least 1".into()));
    }
    if out.exists() {
        return Err(ExportError::Exists(out.to_path_buf()));
    }
    let (header, space, raw) = read(dataset)?;
    let labelled = header.labelled();
    let (proprio_names, object_names) = (&header.proprio_features, &header.object_features);
    let (p, f) = (proprio_names.len(), object_names.len());
    let mut episodes = Vec::new();
    let (mut empty, mut skipped_steps) = (0, 0);
    let mut parts = Vec::new();
    for (path, v) in &raw {
        let (e, objects, proprio, skipped) = episode(path, v, p, f, labelled, &space)?;
        skipped_steps += skipped;
        if e.frames.is_empty() {
            empty += 1;
            continue;
        }
        episodes.push(e);
        parts.push((objects, proprio));
    }
    if episodes.is_empty() {
        return Err(bad(dataset, "no episode has a decision: nothing to export"));
    }
    let k = parts
        .iter()
        .flat_map(|(o, _)| o.iter().map(Vec::len))
        .max()
        .unwrap_or(0);
    for (e, (objects, proprio)) in episodes.iter_mut().zip(&parts) {
        for (t, fr) in e.frames.iter_mut().enumerate() {
            let mut state: Vec<f32> = proprio[t].iter().map(|&x| x as f32).collect();
            state.resize(p + k * f, 0.0);
            let mut mask = vec![0.0f32; k];
            for (j, o) in objects[t].iter().enumerate() {
                for (i, x) in o.iter().enumerate() {
                    state[p + j * f + i] = *x as f32;
                }
                mask[j] = 1.0;
            }
            fr.state = state;
            fr.mask = mask;
        }
    }
    let state_dim = p + k * f;
    // Tasks in order of first appearance.
    let mut task_of: HashMap<String, i64> = HashMap::new();
    let mut tasks: Vec<String> = Vec::new();
    for e in &episodes {
        if !task_of.contains_key(&e.prompt) {
            task_of.insert(e.prompt.clone(), tasks.len() as i64);
            tasks.push(e.prompt.clone());
        }
    }
    let frames: usize = episodes.iter().map(|e| e.frames.len()).sum();

    let parent = out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    fs::create_dir_all(parent).map_err(|source| ExportError::Io {
        path: parent.to_path_buf(),
        source,
    })?;
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .ok_or_else(|| ExportError::Options(format!("{}: not a folder name", out.display())))?;
    let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(|source| ExportError::Io {
            path: tmp.clone(),
            source,
        })?;
    }
    let result = write_all(
        &tmp,
        &episodes,
        &tasks,
        &task_of,
        proprio_names,
        object_names,
        k,
        options,
    )
    .and_then(|()| {
        fs::rename(&tmp, out)
            // The rename itself survives a crash once the folder is synced.
            .and_then(|()| fs::File::open(parent)?.sync_all())
            .map_err(|source| ExportError::Io {
                path: out.to_path_buf(),
                source,
            })
    });
    if result.is_err() {
        let _ = fs::remove_dir_all(&tmp);
    }
    result?;
    Ok(ExportSummary {
        episodes: episodes.len(),
        empty_episodes: empty,
        skipped_steps,
        frames,
        tasks: tasks.len(),
        object_slots: k,
        state_dim,
        labelled,
    })
}

#[allow(clippy::too_many_arguments)]
fn write_all(
    root: &Path,
    episodes: &[Episode],
    tasks: &[String],
    task_of: &HashMap<String, i64>,
    proprio_names: &[String],
    object_names: &[String],
    k: usize,
    options: &ExportOptions,
) -> Result<(), ExportError> {
    let (p, f) = (proprio_names.len(), object_names.len());
    let state_dim = p + k * f;
    let fps = options.fps as f64;
    // The data file.
    let (mut state, mut mask, mut action, mut bins, mut executed) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut reward, mut done, mut timestamp) = (Vec::new(), Vec::new(), Vec::new());
    let (mut frame_index, mut episode_index, mut index, mut task_index) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut rows: HashMap<&str, Vec<Vec<f64>>> = HashMap::new();
    let mut g = 0i64;
    for (ei, e) in episodes.iter().enumerate() {
        let n = e.frames.len();
        for (t, fr) in e.frames.iter().enumerate() {
            let last = t + 1 == n;
            let r = if last && e.success { 1.0f32 } else { 0.0 };
            state.extend_from_slice(&fr.state);
            mask.extend_from_slice(&fr.mask);
            action.extend_from_slice(&fr.action);
            bins.extend_from_slice(&fr.bins);
            executed.extend_from_slice(&fr.executed);
            reward.push(r);
            done.push(last);
            let ts = (t as f64 / fps) as f32;
            timestamp.push(ts);
            frame_index.push(t as i64);
            episode_index.push(ei as i64);
            index.push(g);
            task_index.push(task_of[&e.prompt]);
            let to64 = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
            rows.entry("observation.state")
                .or_default()
                .push(to64(&fr.state));
            rows.entry("observation.object_mask")
                .or_default()
                .push(to64(&fr.mask));
            rows.entry("action").or_default().push(to64(&fr.action));
            rows.entry("action.bins")
                .or_default()
                .push(fr.bins.iter().map(|&b| b as f64).collect());
            rows.entry("action.executed")
                .or_default()
                .push(to64(&fr.executed));
            rows.entry("next.reward")
                .or_default()
                .push(vec![f64::from(r)]);
            rows.entry("next.done")
                .or_default()
                .push(vec![if last { 1.0 } else { 0.0 }]);
            rows.entry("timestamp")
                .or_default()
                .push(vec![f64::from(ts)]);
            rows.entry("frame_index").or_default().push(vec![t as f64]);
            rows.entry("episode_index")
                .or_default()
                .push(vec![ei as f64]);
            rows.entry("index").or_default().push(vec![g as f64]);
            rows.entry("task_index")
                .or_default()
                .push(vec![task_of[&e.prompt] as f64]);
            g += 1;
        }
    }
    let object_slot_names: Vec<String> = (0..k)
        .flat_map(|j| object_names.iter().map(move |n| format!("object{j}.{n}")))
        .collect();
    let mut state_names: Vec<String> = proprio_names.to_vec();
    state_names.extend(object_slot_names);
    let action_names: Vec<String> = ACTION_NAMES.iter().map(|s| s.to_string()).collect();
    // (name, dtype, names, dim) in column order.
    let features: Vec<(&str, &str, Option<Vec<String>>, usize)> = vec![
        ("observation.state", "float32", Some(state_names), state_dim),
        (
            "observation.object_mask",
            "float32",
            Some((0..k).map(|j| format!("object{j}")).collect()),
            k,
        ),
        ("action", "float32", Some(action_names.clone()), ACTION_DIMS),
        (
            "action.bins",
            "int64",
            Some(action_names.clone()),
            ACTION_DIMS,
        ),
        (
            "action.executed",
            "float32",
            Some(action_names),
            ACTION_DIMS,
        ),
        ("next.reward", "float32", None, 1),
        ("next.done", "bool", None, 1),
        ("timestamp", "float32", None, 1),
        ("frame_index", "int64", None, 1),
        ("episode_index", "int64", None, 1),
        ("index", "int64", None, 1),
        ("task_index", "int64", None, 1),
    ];
    let list_type = |t: DataType, d: usize| {
        DataType::FixedSizeList(Arc::new(Field::new("item", t, true)), d as i32)
    };
    let schema = Arc::new(Schema::new(vec![
        Field::new(
            "observation.state",
            list_type(DataType::Float32, state_dim),
            false,
        ),
        Field::new(
            "observation.object_mask",
            list_type(DataType::Float32, k),
            false,
        ),
        Field::new("action", list_type(DataType::Float32, ACTION_DIMS), false),
        Field::new(
            "action.bins",
            list_type(DataType::Int64, ACTION_DIMS),
            false,
        ),
        Field::new(
            "action.executed",
            list_type(DataType::Float32, ACTION_DIMS),
            false,
        ),
        Field::new("next.reward", DataType::Float32, false),
        Field::new("next.done", DataType::Boolean, false),
        Field::new("timestamp", DataType::Float32, false),
        Field::new("frame_index", DataType::Int64, false),
        Field::new("episode_index", DataType::Int64, false),
        Field::new("index", DataType::Int64, false),
        Field::new("task_index", DataType::Int64, false),
    ]));
    let columns: Vec<ArrayRef> = vec![
        fixed_list(state, state_dim)?,
        fixed_list(mask, k)?,
        fixed_list(action, ACTION_DIMS)?,
        fixed_list_i64(bins, ACTION_DIMS)?,
        fixed_list(executed, ACTION_DIMS)?,
        Arc::new(Float32Array::from(reward)),
        Arc::new(BooleanArray::from(done)),
        Arc::new(Float32Array::from(timestamp)),
        Arc::new(Int64Array::from(frame_index)),
        Arc::new(Int64Array::from(episode_index)),
        Arc::new(Int64Array::from(index)),
        Arc::new(Int64Array::from(task_index)),
    ];
    let batch = RecordBatch::try_new(schema, columns)?;
    write_parquet(&root.join(DATA_FILE), &batch, None)?;

    // The tasks. The pandas metadata goes on the Arrow schema (which pyarrow restores from
    // the file's `ARROW:schema`, ignoring the other key-value entries) and beside it.
    let schema = Arc::new(Schema::new_with_metadata(
        vec![
            Field::new("task_index", DataType::Int64, false),
            Field::new("task", DataType::Utf8, false),
        ],
        HashMap::from([("pandas".to_string(), tasks_pandas_metadata())]),
    ));
    let batch = RecordBatch::try_new(
        schema,
        vec![
            Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64)),
            Arc::new(StringArray::from_iter_values(tasks)),
        ],
    )?;
    write_parquet(
        &root.join("meta/tasks.parquet"),
        &batch,
        Some(tasks_pandas_metadata()),
    )?;

    // The episodes.
    let mut task_lists = ListBuilder::new(StringBuilder::new());
    let (mut from, mut to, mut length) = (Vec::new(), Vec::new(), Vec::new());
    let mut at = 0i64;
    for e in episodes {
        task_lists.values().append_value(&e.prompt);
        task_lists.append(true);
        let n = e.frames.len() as i64;
        from.push(at);
        to.push(at + n);
        length.push(n);
        at += n;
    }
    let n = episodes.len();
    let zeros = || Arc::new(Int64Array::from(vec![0i64; n])) as ArrayRef;
    let schema = Arc::new(Schema::new(vec![
        Field::new("episode_index", DataType::Int64, false),
        Field::new(
            "tasks",
            DataType::List(Arc::new(Field::new("item", DataType::Utf8, true))),
            false,
        ),
        Field::new("length", DataType::Int64, false),
        Field::new("data/chunk_index", DataType::Int64, false),
        Field::new("data/file_index", DataType::Int64, false),
        Field::new("dataset_from_index", DataType::Int64, false),
        Field::new("dataset_to_index", DataType::Int64, false),
        Field::new("meta/episodes/chunk_index", DataType::Int64, false),
        Field::new("meta/episodes/file_index", DataType::Int64, false),
        Field::new("astra/index", DataType::Int64, false),
        Field::new("astra/seed", DataType::Utf8, false),
        Field::new("astra/success", DataType::Boolean, false),
    ]));
    let batch = RecordBatch::try_new(
        schema,
        vec![
            Arc::new(Int64Array::from_iter_values(0..n as i64)),
            Arc::new(task_lists.finish()),
            Arc::new(Int64Array::from(length)),
            zeros(),
            zeros(),
            Arc::new(Int64Array::from(from)),
            Arc::new(Int64Array::from(to)),
            zeros(),
            zeros(),
            Arc::new(Int64Array::from_iter_values(
                episodes.iter().map(|e| e.index),
            )),
            // As a string: a u64 seed does not fit int64.
            Arc::new(StringArray::from_iter_values(
                episodes.iter().map(|e| e.seed.to_string()),
            )),
            Arc::new(BooleanArray::from(
                episodes.iter().map(|e| e.success).collect::<Vec<_>>(),
            )),
        ],
    )?;
    write_parquet(&root.join(EPISODES_FILE), &batch, None)?;

    // Statistics and info.
    let mut stats_json = serde_json::Map::new();
    let mut features_json = serde_json::Map::new();
    for (name, dtype, names, dim) in &features {
        features_json.insert((*name).to_string(), feature(dtype, names.clone(), *dim));
        if let Some(r) = rows.get(name) {
            stats_json.insert((*name).to_string(), stats(r, *dim));
        }
    }
    let total = g;
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": options.robot_type,
        "total_episodes": n,
        "total_frames": total,
        "total_tasks": tasks.len(),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": options.fps,
        "splits": {"train": format!("0:{n}")},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": null,
        "features": Value::Object(features_json),
    });
    let write_json = |rel: &str, v: &Value| -> Result<(), ExportError> {
        let path = root.join(rel);
        let text = serde_json::to_string_pretty(v).unwrap_or_default();
        astra_fs::write_atomic(&path, format!("{text}\n").as_bytes())
            .map_err(|source| ExportError::Io { path, source })
    };
    write_json("meta/info.json", &info)?;
    write_json("meta/stats.json", &Value::Object(stats_json))?;
    Ok(())
}
