//! The demonstration datasets `astra generate` writes and the policy trains on, as types: one
//! definition of the format that the writer (`astra_scenarios::dataset`, `astra generate`) and
//! the readers (the policy's trainer, the LeRobot export) share. It depends on serde only, so
//! the policy crate reads it without the simulation and the export without burn.
//!
//! A dataset is a folder:
//!
//! - `dataset.json` ([`Header`]): the format, who acted and who labelled, the suite, split,
//!   seed and size, the action space's bins, the names of the object and proprioception
//!   features and the vocabulary's file. Every shard writes the same file, so shards merge by
//!   copying their folders together.
//! - `vocab.txt`: the tokenizer's vocabulary, one word a line.
//! - `episodes/NNNNNN.json` ([`Episode`]), one per episode (its global index, six digits): the
//!   task, prompt and outcome, and per decision ([`Step`]) the object tokens, the
//!   proprioception, the executed action's bins, the motion's outcome and, in format
//!   `astra-demos-v2` (labelled data: DART, DAgger), the expert's label and who acted.
//! - `summary-I-of-N.json` ([`Summary`]) per shard.
//!
//! Files hold no wall-clock times, so the same suite, seed and options give byte-identical
//! datasets; every file is written whole or not at all ([`astra_fs::write_atomic`]). Keys are
//! written in alphabetical order (the [`serde_json::Value`] of each struct), the episodes
//! compact on one line, the header and summaries indented.
//!
//! ```
//! use astra_dataset::{Episode, Step};
//! let episode = Episode {
//!     index: 0,
//!     task: "red_cube_into_blue_bin".into(),
//!     split: "train".into(),
//!     seed: 7,
//!     prompt: "put the red cube into the blue bin".into(),
//!     prompt_tokens: vec![2, 3, 4],
//!     success: true,
//!     grasp_attempts: 1,
//!     regrasps: 0,
//!     steps: vec![Step {
//!         objects: vec![vec![1.0, 2.0]],
//!         proprio: vec![0.5],
//!         action: vec![10, 20, 30, 0, 36, 36, 1],
//!         outcome: "reached".into(),
//!         label: None,
//!         actor: None,
//!     }],
//! };
//! let text = episode.to_text();
//! assert!(text.starts_with(r#"{"grasp_attempts":1,"index":0,"#));
//! assert_eq!(Episode::from_text(&text, "000000.json").unwrap(), episode);
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Unlabelled demonstrations: the actor's actions are the training targets.
pub const FORMAT_V1: &str = "astra-demos-v1";
/// Labelled data (DART, DAgger): every step also carries the expert's label and its actor.
pub const FORMAT_V2: &str = "astra-demos-v2";
/// The formats this version reads and writes.
pub const FORMATS: [&str; 2] = [FORMAT_V1, FORMAT_V2];
/// The header's file name in a dataset folder.
pub const HEADER_FILE: &str = "dataset.json";
/// The folder of the episode files.
pub const EPISODES_DIR: &str = "episodes";
/// The vocabulary's file name.
pub const VOCAB_FILE: &str = "vocab.txt";
/// What a dataset generated before its header named the runner was run with.
pub const OLD_RUNNER: &str = "open-loop";

/// Errors reading or writing a dataset: each names the file.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        message: String,
    },
    /// The file is not the format's JSON (a missing or mistyped field, named).
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A header of a format this version does not read.
    #[error("{path}: format {found:?}, this version reads {FORMATS:?}")]
    Format {
        /// The header.
        path: PathBuf,
        /// The format it names.
        found: String,
    },
}

fn io(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn parse(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The JSON text of `v` with its keys in alphabetical order: `pretty` indented (with a final
/// newline), otherwise on one line (and the newline).
fn text(v: &impl Serialize, pretty: bool) -> String {
    // Through a Value: its maps keep keys sorted, whatever the fields' order. The format's
    // types have string keys and numbers only: they always serialise.
    let v = serde_json::to_value(v).expect("the dataset types serialise to JSON");
    if pretty {
        format!("{v:#}\n")
    } else {
        format!("{v}\n")
    }
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, DatasetError> {
    let t = astra_fs::read_text(path).map_err(|e| io(path, e))?;
    serde_json::from_str(&t).map_err(|e| parse(path, e))
}

fn write(path: &Path, text: &str) -> Result<(), DatasetError> {
    astra_fs::write_atomic(path, text.as_bytes()).map_err(|e| io(path, e))
}

/// The action space of a dataset: the workspace box, its bins and the bins per dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionBins {
    /// Lower corner of the workspace box (m, base frame).
    pub lo: [f64; 3],
    /// Upper corner (m).
    pub hi: [f64; 3],
    /// Bins along x, y, z.
    pub position_bins: [usize; 3],
    /// Bins per rotation axis over `[-π, π)`.
    pub rotation_bins: usize,
    /// Bins of every action dimension (x, y, z, roll, pitch, yaw, gripper).
    pub bins: Vec<usize>,
}

/// `dataset.json`. Every field is required (`astra generate` has written them all since the
/// format began) but those from `actor` to `runner`, which came with labelled data and the
/// Controller runner: older datasets lack them (read as `None`). Unknown fields are ignored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`FORMAT_V1`] or [`FORMAT_V2`].
    pub format: String,
    /// Who acted: `expert` or `astra`.
    #[serde(default)]
    pub actor: Option<String>,
    /// Who labelled the visited observations (`expert`), or nobody (`null`: format v1).
    #[serde(default)]
    pub labels: Option<String>,
    /// The share of decisions where the label was executed instead (DAgger's β).
    #[serde(default)]
    pub beta: Option<f64>,
    /// Grasps forced beside the object at the start of each episode.
    #[serde(default)]
    pub miss_first: Option<usize>,
    /// The episode runner (`controller`; absent: [`OLD_RUNNER`]).
    #[serde(default)]
    pub runner: Option<String>,
    /// The suite's name.
    pub suite: String,
    /// The split the episodes come from.
    pub split: String,
    /// The dataset's seed (every episode's seed derives from it and the episode's index).
    pub seed: u64,
    /// Episodes in the whole dataset (over all shards).
    pub episodes: usize,
    /// The standard deviation of the expert's grasp position (m).
    pub grasp_noise_m: f64,
    /// The action space.
    pub action_space: ActionBins,
    /// Names of the object-token features.
    pub object_features: Vec<String>,
    /// Names of the proprioception features.
    pub proprio_features: Vec<String>,
    /// The vocabulary's file, relative to the folder ([`VOCAB_FILE`]).
    pub vocab: String,
}

impl Header {
    /// Reads `dir/dataset.json`, refusing a format this version does not read.
    pub fn read(dir: &Path) -> Result<Self, DatasetError> {
        let path = dir.join(HEADER_FILE);
        // The format first, so that another version is named as such rather than by the
        // first field it lacks.
        let v: serde_json::Value = read_json(&path)?;
        let format = v.get("format").and_then(serde_json::Value::as_str);
        if !format.is_some_and(|f| FORMATS.contains(&f)) {
            return Err(DatasetError::Format {
                path,
                found: format.unwrap_or("").to_string(),
            });
        }
        serde_json::from_value(v).map_err(|e| parse(&path, e))
    }

    /// Writes `dir/dataset.json`.
    pub fn write(&self, dir: &Path) -> Result<(), DatasetError> {
        write(&dir.join(HEADER_FILE), &self.to_text())
    }

    /// The file's text.
    pub fn to_text(&self) -> String {
        text(self, true)
    }

    /// Whether the steps carry the expert's labels (the training targets).
    pub fn labelled(&self) -> bool {
        self.labels.as_deref() == Some("expert")
    }

    /// The runner the episodes ran with ([`OLD_RUNNER`] where the header does not say).
    pub fn runner(&self) -> &str {
        self.runner.as_deref().unwrap_or(OLD_RUNNER)
    }
}

/// One decision of an episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// One token per object in the scene (target, distractors and container, in scene order),
    /// the header's `object_features`.
    pub objects: Vec<Vec<f64>>,
    /// The proprioception token, the header's `proprio_features`.
    pub proprio: Vec<f64>,
    /// The executed keypose's bins, one per action dimension; empty for a keypose outside the
    /// action space (readers skip such steps).
    pub action: Vec<usize>,
    /// How the motion to it ended (`reached`, `preempted`, ...).
    pub outcome: String,
    /// Format v2: the expert's keypose for the observation (the training target); empty like
    /// `action`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<Vec<usize>>,
    /// Format v2: who chose the executed action (`expert` or `learner`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actor: Option<String>,
}

/// `episodes/NNNNNN.json`. Every field is required but a step's `label` and `actor`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Its index in the dataset.
    pub index: usize,
    /// The task's name.
    pub task: String,
    /// The split it comes from.
    pub split: String,
    /// The episode's seed.
    pub seed: u64,
    /// The instruction.
    pub prompt: String,
    /// The instruction's vocabulary ids.
    pub prompt_tokens: Vec<u32>,
    /// Whether the task was done.
    pub success: bool,
    /// Grasps tried.
    pub grasp_attempts: usize,
    /// Grasps after the first.
    pub regrasps: usize,
    /// The decisions.
    pub steps: Vec<Step>,
}

impl Episode {
    /// Reads an episode file.
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        read_json(path)
    }

    /// Parses an episode file's text (`name` names it in errors).
    pub fn from_text(text: &str, name: &str) -> Result<Self, DatasetError> {
        serde_json::from_str(text).map_err(|e| parse(Path::new(name), e))
    }

    /// Writes it to `path`.
    pub fn write(&self, path: &Path) -> Result<(), DatasetError> {
        write(path, &self.to_text())
    }

    /// The file's text: one line.
    pub fn to_text(&self) -> String {
        text(self, false)
    }

    /// The file name of episode `index` in the episodes folder.
    pub fn file_name(index: usize) -> String {
        format!("{index:06}.json")
    }
}

/// `summary-I-of-N.json`: what one shard wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The shard, `[I, N]`.
    pub shard: [usize; 2],
    /// Episodes it wrote.
    pub episodes: usize,
    /// Of them successful.
    pub successes: usize,
    /// Grasps tried over them.
    pub grasp_attempts: usize,
    /// Regrasps over them.
    pub regrasps: usize,
    /// The indices of its episodes.
    pub indices: Vec<usize>,
}

impl Summary {
    /// The file name of shard `i` of `n`.
    pub fn file_name(i: usize, n: usize) -> String {
        format!("summary-{i}-of-{n}.json")
    }

    /// Writes it into the dataset folder `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), DatasetError> {
        write(
            &dir.join(Self::file_name(self.shard[0], self.shard[1])),
            &text(self, true),
        )
    }
}

/// The episode files of the dataset in `dir`, in name order (none is an error).
pub fn episode_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let episodes = dir.join(EPISODES_DIR);
    let files = astra_fs::files_with_extension(&episodes, "json").map_err(|e| io(&episodes, e))?;
    if files.is_empty() {
        return Err(io(&episodes, "no episode files (*.json)"));
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            format: FORMAT_V2.into(),
            actor: Some("astra".into()),
            labels: Some("expert".into()),
            beta: Some(0.2),
            miss_first: Some(0),
            runner: Some("controller".into()),
            suite: "train".into(),
            split: "train".into(),
            seed: 30,
            episodes: 4,
            grasp_noise_m: 0.01,
            action_space: ActionBins {
                lo: [0.2, -0.5, 0.0],
                hi: [0.8, 0.5, 0.5],
                position_bins: [100, 100, 50],
                rotation_bins: 72,
                bins: vec![100, 100, 50, 72, 72, 72, 2],
            },
            object_features: vec!["kind_id".into(), "x".into()],
            proprio_features: vec!["q1".into()],
            vocab: VOCAB_FILE.into(),
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("astra-dataset-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    /// The header is written with its keys in alphabetical order, indented, and reads back;
    /// one from before labelled data (no actor, labels, beta, miss_first, runner) reads with
    /// `None` there and the old runner; another format is refused, naming it and the file; a
    /// missing field is named.
    #[test]
    fn headers_round_trip_read_old_ones_and_name_what_is_wrong() {
        let dir = tmp("header");
        let h = header();
        h.write(&dir).expect("writes");
        let t = std::fs::read_to_string(dir.join(HEADER_FILE)).expect("written");
        assert!(t.starts_with("{\n  \"action_space\": {\n"), "{t}");
        let at = |k: &str| t.find(&format!("\"{k}\"")).expect(k);
        assert!(at("actor") < at("beta") && t.ends_with("}\n"));
        assert_eq!(Header::read(&dir).expect("reads"), h);
        assert!(h.labelled());

        let mut v: serde_json::Value = serde_json::from_str(&t).expect("json");
        let o = v.as_object_mut().expect("object");
        for k in ["actor", "labels", "beta", "miss_first", "runner"] {
            o.remove(k);
        }
        o.insert("format".into(), FORMAT_V1.into());
        std::fs::write(dir.join(HEADER_FILE), v.to_string()).expect("writes");
        let old = Header::read(&dir).expect("an old header reads");
        assert_eq!((old.actor.clone(), old.labelled()), (None, false));
        assert_eq!(old.runner(), OLD_RUNNER);

        v["format"] = "astra-demos-v9".into();
        std::fs::write(dir.join(HEADER_FILE), v.to_string()).expect("writes");
        let e = Header::read(&dir).unwrap_err().to_string();
        assert!(
            e.contains("astra-demos-v9") && e.contains(HEADER_FILE),
            "{e}"
        );

        v["format"] = FORMAT_V1.into();
        v.as_object_mut().expect("object").remove("split");
        std::fs::write(dir.join(HEADER_FILE), v.to_string()).expect("writes");
        let e = Header::read(&dir).unwrap_err().to_string();
        assert!(e.contains("split") && e.contains(HEADER_FILE), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Unlabelled steps are written without `label` and `actor` (format v1's steps), labelled
    /// ones with both; episodes and summaries round-trip; a mistyped field is named.
    #[test]
    fn episodes_and_summaries_round_trip() {
        let step = |label: Option<Vec<usize>>| Step {
            objects: vec![vec![3.0, 0.125], vec![4.0, -0.5]],
            proprio: vec![0.04],
            action: vec![1, 2, 3, 4, 5, 6, 1],
            outcome: "reached".into(),
            actor: label.as_ref().map(|_| "learner".into()),
            label,
        };
        let mut e = Episode {
            index: 12,
            task: "t".into(),
            split: "train".into(),
            seed: 2_657_108_672_858_753_974,
            prompt: "pick the red cube".into(),
            prompt_tokens: vec![18, 3],
            success: false,
            grasp_attempts: 2,
            regrasps: 1,
            steps: vec![step(None), step(Some(vec![1, 2, 3, 4, 5, 6, 0]))],
        };
        let t = e.to_text();
        assert_eq!(t.lines().count(), 1);
        assert!(t.ends_with("}\n"));
        let first = &t[t.find("\"steps\"").expect("steps")..];
        let (s0, s1) = first.split_at(first.find("},{").expect("two steps"));
        assert!(!s0.contains("label") && !s0.contains("actor"), "{s0}");
        assert!(s1.contains("\"label\":[1,2,3,4,5,6,0]") && s1.contains("\"actor\":\"learner\""));
        assert_eq!(Episode::from_text(&t, "x.json").expect("reads"), e);
        e.steps.clear();
        let dir = tmp("episode");
        let path = dir.join(Episode::file_name(e.index));
        e.write(&path).expect("writes");
        assert_eq!(Episode::read(&path).expect("reads"), e);
        assert!(path.ends_with("000012.json"));
        let bad = t.replace("\"success\":false", "\"success\":3");
        let err = Episode::from_text(&bad, "000012.json")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("000012.json") && err.contains("boolean"),
            "{err}"
        );

        let s = Summary {
            shard: [1, 2],
            episodes: 1,
            successes: 0,
            grasp_attempts: 2,
            regrasps: 1,
            indices: vec![1],
        };
        s.write(&dir).expect("writes");
        let t = std::fs::read_to_string(dir.join("summary-1-of-2.json")).expect("written");
        assert!(t.starts_with("{\n  \"episodes\": 1,\n"), "{t}");
        assert_eq!(serde_json::from_str::<Summary>(&t).expect("reads"), s);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
