//! The result files of `astra eval --json` ([`EvalReport`]: the run, a [`Tally`] per split) as
//! JSON and back, the merge of shards' results into one, the lines of `astra eval --failures`
//! ([`FailureLine`]) and the journal of an evaluation ([`Journal`]); and the episode record as
//! `astra run --json` prints it ([`record_json`]).
//!
//! A result file is `{"policy", "checkpoint", "miss_first", "runner", "split_filter", "suite",
//! "suite_hash", "seed", "episodes_per_split", "model" (the learned policy's architecture,
//! [`ModelSummary`]; null for the expert), "shard": [I, N] | null, "split_order": [..],
//! "splits": {NAME: TALLY}, "overall": TALLY}` ([`EvalRun`]'s fields, then the tallies) with
//! each TALLY as [`tally_json`] writes it; a merge has `"merged_shards": N` in place of
//! `shard`. `policy`, `suite`, `seed`, `episodes_per_split` and `splits` must be there; the
//! other fields of the run are absent in files from before they existed and read as what
//! those runs did ([`EvalRun::from_json`]). [`EvalReport::merge`] reads such files, refuses what it cannot add up honestly
//! (another run: policy, checkpoint, suite, seed, runner, injected failures, episodes per split
//! or split filter; a shard given twice; a count that is not a count) with an error naming the
//! file and the field, and returns the merged report.

use std::collections::BTreeMap;

use nalgebra::{IsometryMatrix3, UnitQuaternion};
use serde::Serialize;
use serde_json::{Map, Value, json};

use crate::ActionSpace;
use crate::catalogue::Difficulty;
use crate::episode::{EpisodeRecord, Observation};
use crate::eval::{FailureCause, Latency, Tally, classify, first_grasp_error};

/// The largest count a result file may hold (2^40 episodes): far above any real run, and low
/// enough that no merge of result files can overflow.
pub const MAX_COUNT: u64 = 1 << 40;

/// A result file that cannot be read or merged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{source_name}: {reason}")]
pub struct ResultsError {
    /// The file (or `-`).
    pub source_name: String,
    /// What is wrong, with the field where there is one.
    pub reason: String,
}

/// A pose as records write it: position (m) and quaternion (x, y, z, w).
pub fn pose_json(x: &IsometryMatrix3<f64>) -> Value {
    let q = UnitQuaternion::from_rotation_matrix(&x.rotation);
    let t = x.translation.vector;
    json!({"position": [t.x, t.y, t.z], "quaternion_xyzw": [q.i, q.j, q.k, q.w]})
}

/// An observation as records write it.
pub fn observation_json(o: &Observation) -> Value {
    json!({
        "time": o.time,
        "q": o.q,
        "tcp": pose_json(&o.tcp),
        "gripper_width": o.gripper_width,
        "grasped": o.grasped,
        "held": o.held,
        "objects": o.objects.iter().map(|b| {
            let mut v = pose_json(&b.pose);
            v["name"] = json!(b.name);
            v["kind"] = json!(b.kind);
            v["color"] = json!(b.color);
            v["size"] = json!(format!("{:?}", b.size).to_lowercase());
            v["scale"] = json!(b.scale);
            v["stretch"] = json!(b.stretch);
            v["container"] = json!(b.is_container);
            v
        }).collect::<Vec<_>>(),
    })
}

/// The episode record as JSON (the schema `astra run --json` prints); `policy` names who
/// acted.
pub fn record_json(r: &EpisodeRecord, policy: &str) -> Value {
    let space = ActionSpace::default();
    json!({
        "policy": policy,
        "task": r.task,
        "split": r.split,
        "seed": r.seed,
        "prompt": r.prompt,
        "success": r.success,
        "decision_steps": r.decision_steps,
        "grasp_attempts": r.grasp_attempts,
        "regrasps": r.regrasps,
        "planning_failures": r.planning_failures,
        "sim_time_s": r.sim_time_s,
        "wall_time_s": r.wall_time_s,
        "failure": r.failure,
        "cause": classify(r).map(FailureCause::name),
        "first_grasp_error_m": first_grasp_error(r),
        "disturbance": r.disturbance.as_ref().map(|d| json!({
            "kind": d.kind,
            "at_s": d.at_s,
            "moved_m": d.moved_m,
            "recovered_s": d.recovered_s,
        })),
        "steps": r.steps.iter().map(|s| {
            let mut step = json!({
                "observation": observation_json(&s.observation),
                "action": {
                    "tcp": pose_json(&s.action.pose),
                    "gripper": format!("{:?}", s.action.gripper).to_lowercase(),
                    "bins": space.discretise(&s.action).ok(),
                },
                "outcome": match s.outcome.detail() {
                    None => json!(s.outcome.kind()),
                    Some(m) => json!({ s.outcome.kind(): m }),
                },
            });
            // Only where the executor raised the goal (`raise_grasps`).
            if let (Some(m), Some(o)) = (s.raised_m, step.as_object_mut()) {
                o.insert("raised_m".into(), json!(m));
            }
            step
        }).collect::<Vec<_>>(),
        "final_observation": observation_json(&r.final_observation),
    })
}

/// A tally as result files hold it.
pub fn tally_json(t: &Tally) -> Value {
    let (lo, hi) = t.ci95();
    json!({
        "episodes": t.episodes,
        "successes": t.successes,
        "success_rate": t.rate(),
        "ci95": [lo, hi],
        "grasp_attempts": t.grasp_attempts,
        "regrasps": t.regrasps,
        "decision_steps": t.decision_steps,
        "sim_time_s": t.sim_time_s,
        "wall_time_s": t.wall_time_s,
        "failures": FailureCause::ALL
            .iter()
            .map(|c| (c.name().to_string(), json!(t.causes.get(c).copied().unwrap_or(0))))
            .collect::<Map<String, Value>>(),
        "first_grasp": {
            "episodes": t.first_grasps,
            "error_sum_m": t.first_grasp_error_sum,
            "mean_error_m": t.mean_first_grasp_error(),
            "within_1cm": t.first_grasps_within_1cm,
            "within_2cm": t.first_grasps_within_2cm,
            "posed": t.first_grasps_posed,
            "height_within_1cm": t.first_grasps_height_within_1cm,
            "yaw_within_10deg": t.first_grasps_yaw_within_10deg,
            "yaw_error_sum_rad": t.first_grasp_yaw_error_sum,
        },
        "disturbance": {
            "episodes": t.disturbed,
            "recovered": t.recovered,
            "recovery_time_sum_s": t.recovery_time_sum,
            "mean_recovery_s": t.mean_recovery_s(),
        },
        "difficulty": t.by_difficulty.iter().map(|(d, (n, k))| {
            (d.name().to_string(), json!({"episodes": n, "successes": k}))
        }).collect::<Map<String, Value>>(),
        "decision_latency": latency_json(&t.latency),
    })
}

/// Decision latencies as result files hold them: `{"decisions", "sum_s", "max_s", "mean_ms",
/// "p50_ms", "p95_ms", "floor_s", "bins_per_octave", "counts": {BIN: N}}` (the quantiles are
/// derived from the bins; [`latency_from_json`] reads only the bins and the sums).
pub fn latency_json(l: &Latency) -> Value {
    let ms = |s: Option<f64>| s.map(|s| 1e3 * s);
    json!({
        "decisions": l.count(),
        "sum_s": l.sum_s,
        "max_s": l.max_s,
        "mean_ms": ms(l.mean()),
        "p50_ms": ms(l.quantile(0.5)),
        "p95_ms": ms(l.quantile(0.95)),
        "floor_s": Latency::FLOOR_S,
        "bins_per_octave": Latency::PER_OCTAVE,
        "counts": l.counts.iter().map(|(k, n)| (k.to_string(), json!(n))).collect::<Map<String, Value>>(),
    })
}

/// Reads [`latency_json`]'s object (absent: no decisions timed); a histogram of another bin
/// layout, a bin past [`Latency::MAX_BIN`] or a count that is not one is an error.
pub fn latency_from_json(v: &Value) -> Result<Latency, String> {
    let l = &v["decision_latency"];
    if l.is_null() {
        return Ok(Latency::default());
    }
    let floor = l["floor_s"].as_f64();
    let per_octave = l["bins_per_octave"].as_u64();
    if floor != Some(Latency::FLOOR_S) || per_octave != Some(u64::from(Latency::PER_OCTAVE)) {
        return Err(format!(
            "`decision_latency`: bins from {} s at {} per octave, not this binary's {} s at {}",
            l["floor_s"],
            l["bins_per_octave"],
            Latency::FLOOR_S,
            Latency::PER_OCTAVE
        ));
    }
    let counts = match &l["counts"] {
        Value::Object(m) => m
            .keys()
            .map(|k| {
                // Only the canonical spelling ("3", not "03" or "+3"): two spellings of one
                // bin would overwrite each other's count.
                let bin = k
                    .parse::<u32>()
                    .ok()
                    .filter(|b| *b <= Latency::MAX_BIN && b.to_string() == *k)
                    .ok_or_else(|| format!("`decision_latency.counts`: no bin `{k}`"))?;
                let n = count(l, &format!("counts.{k}"), None)
                    .map_err(|e| format!("`decision_latency.{}", &e[1..]))?;
                Ok((bin, n as u64))
            })
            .filter(|r| !matches!(r, Ok((_, 0))))
            .collect::<Result<_, String>>()?,
        x => return Err(format!("`decision_latency.counts` = {x} is not an object")),
    };
    Ok(Latency {
        counts,
        sum_s: amount(v, "decision_latency.sum_s", None)?,
        max_s: amount(v, "decision_latency.max_s", None)?,
    })
}

/// The first grasps measured against the clean grasp in a result's `first_grasp`: `posed`;
/// in results written before it, every first grasp where the height and yaw columns exist,
/// none where they do not.
pub fn posed_count(first_grasp: &Value) -> u64 {
    match first_grasp["posed"].as_u64() {
        Some(n) => n,
        None if first_grasp.get("height_within_1cm").is_some() => {
            first_grasp["episodes"].as_u64().unwrap_or(0)
        }
        None => 0,
    }
}

/// A count at `path` of `v` (absent: `default`, when given).
fn count(v: &Value, path: &str, default: Option<u64>) -> Result<usize, String> {
    let x = path.split('.').fold(v, |v, k| &v[k]);
    match (x, default) {
        (Value::Null, Some(d)) => Ok(d as usize),
        (Value::Null, None) => Err(format!("`{path}` is missing")),
        (x, _) => match x.as_u64() {
            Some(n) if n <= MAX_COUNT => Ok(n as usize),
            Some(n) => Err(format!("`{path}` = {n} is more than {MAX_COUNT}")),
            None => Err(format!("`{path}` = {x} is not a count")),
        },
    }
}

/// A non-negative finite number at `path` of `v` (absent: `default`, when given).
fn amount(v: &Value, path: &str, default: Option<f64>) -> Result<f64, String> {
    let x = path.split('.').fold(v, |v, k| &v[k]);
    match (x, default) {
        (Value::Null, Some(d)) => Ok(d),
        (Value::Null, None) => Err(format!("`{path}` is missing")),
        (x, _) => match x.as_f64() {
            Some(f) if (0.0..1e15).contains(&f) => Ok(f),
            _ => Err(format!("`{path}` = {x} is not a non-negative number")),
        },
    }
}

/// Reads a tally as [`tally_json`] writes it (older files lack the first-grasp, disturbance
/// and difficulty counts: zero). Every count is checked: a count is a whole number of at
/// most [`MAX_COUNT`], successes are at most the episodes.
pub fn tally_from_json(v: &Value) -> Result<Tally, String> {
    if !v.is_object() {
        return Err(format!("{v} is not a tally object"));
    }
    let causes = match &v["failures"] {
        Value::Null => BTreeMap::new(),
        Value::Object(m) => m
            .iter()
            .map(|(k, _)| {
                let c = FailureCause::from_name(k)
                    .ok_or_else(|| format!("unknown failure cause `{k}`"))?;
                Ok((c, count(v, &format!("failures.{k}"), None)?))
            })
            // As [`Tally::add`] counts them: a cause with no episode has no entry.
            .filter(|r| !matches!(r, Ok((_, 0))))
            .collect::<Result<_, String>>()?,
        x => return Err(format!("`failures` = {x} is not an object")),
    };
    let by_difficulty = match &v["difficulty"] {
        Value::Null => BTreeMap::new(),
        Value::Object(m) => m
            .iter()
            .map(|(k, _)| {
                let d =
                    Difficulty::from_name(k).ok_or_else(|| format!("unknown difficulty `{k}`"))?;
                let n = count(v, &format!("difficulty.{k}.episodes"), None)?;
                let s = count(v, &format!("difficulty.{k}.successes"), None)?;
                if s > n {
                    return Err(format!("`difficulty.{k}`: {s} successes of {n} episodes"));
                }
                Ok((d, (n, s)))
            })
            .collect::<Result<_, String>>()?,
        x => return Err(format!("`difficulty` = {x} is not an object")),
    };
    let t = Tally {
        episodes: count(v, "episodes", None)?,
        successes: count(v, "successes", None)?,
        grasp_attempts: count(v, "grasp_attempts", None)?,
        regrasps: count(v, "regrasps", None)?,
        decision_steps: count(v, "decision_steps", None)?,
        sim_time_s: amount(v, "sim_time_s", None)?,
        wall_time_s: amount(v, "wall_time_s", None)?,
        causes,
        first_grasps: count(v, "first_grasp.episodes", Some(0))?,
        first_grasp_error_sum: amount(v, "first_grasp.error_sum_m", Some(0.0))?,
        first_grasps_within_1cm: count(v, "first_grasp.within_1cm", Some(0))?,
        first_grasps_within_2cm: count(v, "first_grasp.within_2cm", Some(0))?,
        first_grasps_posed: posed_count(&v["first_grasp"]).min(MAX_COUNT) as usize,
        first_grasps_height_within_1cm: count(v, "first_grasp.height_within_1cm", Some(0))?,
        first_grasps_yaw_within_10deg: count(v, "first_grasp.yaw_within_10deg", Some(0))?,
        first_grasp_yaw_error_sum: amount(v, "first_grasp.yaw_error_sum_rad", Some(0.0))?,
        disturbed: count(v, "disturbance.episodes", Some(0))?,
        recovered: count(v, "disturbance.recovered", Some(0))?,
        recovery_time_sum: amount(v, "disturbance.recovery_time_sum_s", Some(0.0))?,
        by_difficulty,
        latency: latency_from_json(v)?,
    };
    if t.successes > t.episodes {
        return Err(format!(
            "{} successes of {} episodes",
            t.successes, t.episodes
        ));
    }
    Ok(t)
}

/// What an evaluation ran: the head of its result file. Written with serde; read field by
/// field ([`EvalRun::from_json`]) so an error names the field, and so that files from before a
/// field existed still read (their defaults are what those runs did).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalRun {
    /// Who acted (`expert` or `astra`).
    pub policy: String,
    /// The checkpoint folder, or how the built-in checkpoint is named (`None`: the expert).
    pub checkpoint: Option<String>,
    /// The actor's first grasps forced beside the object (`--miss-first`; absent: 0).
    pub miss_first: usize,
    /// The episode runner ([`crate::episode::RUNNER`]; absent in files from before it was
    /// named: `open-loop`).
    pub runner: String,
    /// The splits asked for (`--split`; empty: every split of the suite).
    pub split_filter: Vec<String>,
    /// The suite file as given.
    pub suite: String,
    /// The suite's content ([`crate::report::suite_hash`]; absent in older files).
    pub suite_hash: Option<String>,
    /// The simulator's settings ([`crate::episode::EpisodeParams::simulator`]); absent in
    /// files written before they were recorded (f47f83f), whose simulator is their binary's:
    /// no rolling resistance before 1020667, the robot with its planning margin before
    /// eab3c8c.
    pub simulator: Option<String>,
    /// The evaluation seed.
    pub seed: u64,
    /// Episodes per split of the whole run.
    pub episodes_per_split: usize,
    /// What the learned policy is (`None`: the expert, or a file from before it was
    /// recorded).
    pub model: Option<ModelSummary>,
}

/// The learned policy's architecture as a result file names it (the speed table of
/// `astra report` reads it).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct ModelSummary {
    /// `trajectory` or `causal`.
    pub attention: String,
    /// `queries` or `autoregressive`.
    pub decoding: String,
    /// Forward passes per decision (1 with action queries, one per action dimension
    /// autoregressively).
    pub passes_per_decision: usize,
    /// Transformer blocks.
    pub layers: usize,
    /// Model width.
    pub width: usize,
    /// Trainable scalars.
    pub parameters: usize,
    /// How the position dimensions are read (`centre` or `interpolated`: the checkpoint
    /// configuration's `readout`); files from before it was recorded read `centre`.
    #[serde(default = "centre")]
    pub readout: String,
}

fn centre() -> String {
    "centre".into()
}

/// The runner of result files from before they named one.
const OPEN_LOOP: &str = "open-loop";

impl EvalRun {
    /// Reads the head of a result file (errors name the field).
    pub fn from_json(v: &Value) -> Result<Self, String> {
        Ok(Self {
            policy: field(v, "policy", None)?,
            checkpoint: field(v, "checkpoint", Some(None))?,
            miss_first: field(v, "miss_first", Some(0))?,
            runner: field(v, "runner", Some(OPEN_LOOP.to_string()))?,
            split_filter: field(v, "split_filter", Some(Vec::new()))?,
            suite: field(v, "suite", None)?,
            suite_hash: field(v, "suite_hash", Some(None))?,
            simulator: field(v, "simulator", Some(None))?,
            seed: field(v, "seed", None)?,
            episodes_per_split: field(v, "episodes_per_split", None)?,
            model: field(v, "model", Some(None))?,
        })
    }

    /// The fields in which `other` differs from this run, named as files write them. `model`
    /// counts only where both name one (files from before it was recorded name none; the
    /// weights are the checkpoint's either way).
    pub fn differences(&self, other: &Self) -> Vec<String> {
        let (a, b) = (json!(self), json!(other));
        let keys = a.as_object().map(|m| m.keys().cloned().collect::<Vec<_>>());
        keys.unwrap_or_default()
            .into_iter()
            .filter(|k| a[k.as_str()] != b[k.as_str()])
            .filter(|k| k != "model" || (!a[k.as_str()].is_null() && !b[k.as_str()].is_null()))
            .map(|k| format!("{k}: {} vs {}", b[&k], a[&k]))
            .collect()
    }
}

/// The value of `v[key]` as a `T` (absent or null: `default`, when given).
fn field<T: serde::de::DeserializeOwned>(
    v: &Value,
    key: &str,
    default: Option<T>,
) -> Result<T, String> {
    match (&v[key], default) {
        (Value::Null, Some(d)) => Ok(d),
        (Value::Null, None) => Err(format!("`{key}` is missing")),
        (x, _) => serde_json::from_value(x.clone()).map_err(|e| format!("`{key}` = {x}: {e}")),
    }
}

/// A result file of `astra eval --json`, whole: the run, its tallies by split (in the run's
/// order) and which episodes they cover (a shard of the run, or the merge of several result
/// files). [`EvalReport::to_json`] writes the format the module's head describes and
/// [`EvalReport::from_json`] reads it back, with every count checked; [`EvalReport::merge`]
/// adds up shards.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalReport {
    /// What ran.
    pub run: EvalRun,
    /// Which of the run's episodes it holds.
    pub coverage: Coverage,
    /// The tallies by split, in the run's order.
    pub splits: Vec<(String, Tally)>,
}

/// Which of a run's episodes a report holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coverage {
    /// Every episode (`"shard": null`).
    Whole,
    /// Shard `I` of `N`: the episodes with index ≡ I mod N (`"shard": [I, N]`).
    Shard(u64, u64),
    /// The merge of this many result files (`"merged_shards": N`, no `shard`).
    Merged(usize),
}

impl EvalReport {
    /// Every split's tally added up.
    pub fn overall(&self) -> Tally {
        let mut t = Tally::default();
        for (_, s) in &self.splits {
            t.merge(s);
        }
        t
    }

    /// The report as result files hold it: the run's fields, then `shard` (a run) or
    /// `merged_shards` (a merge), `split_order`, `splits` and `overall`.
    pub fn to_json(&self) -> Value {
        let mut v = json!(self.run);
        let m = v.as_object_mut().expect("a struct serialises to an object");
        match self.coverage {
            Coverage::Merged(n) => m.insert("merged_shards".into(), json!(n)),
            Coverage::Whole => m.insert("shard".into(), Value::Null),
            Coverage::Shard(i, n) => m.insert("shard".into(), json!([i, n])),
        };
        m.insert(
            "split_order".into(),
            json!(self.splits.iter().map(|(n, _)| n).collect::<Vec<_>>()),
        );
        m.insert(
            "splits".into(),
            Value::Object(
                self.splits
                    .iter()
                    .map(|(n, t)| (n.clone(), tally_json(t)))
                    .collect(),
            ),
        );
        m.insert("overall".into(), tally_json(&self.overall()));
        v
    }

    /// Reads a result file (`name` names it in errors): the run, the shard and every split's
    /// tally, checked ([`tally_from_json`]); splits in the file's `split_order` (those it does
    /// not list after them, by name).
    pub fn from_json(name: &str, text: &str) -> Result<Self, ResultsError> {
        let bad = |reason: String| ResultsError {
            source_name: name.to_string(),
            reason,
        };
        let v: Value = serde_json::from_str(text.trim())
            .map_err(|e| bad(format!("not the JSON `astra eval --json` writes ({e})")))?;
        if !v.is_object() {
            return Err(bad("not the JSON object `astra eval --json` writes".into()));
        }
        let run = EvalRun::from_json(&v).map_err(bad)?;
        let shard = match &v["shard"] {
            Value::Null => None,
            Value::Array(s) => {
                let (Some(i), Some(n), 2) = (
                    s.first().and_then(Value::as_u64),
                    s.get(1).and_then(Value::as_u64),
                    s.len(),
                ) else {
                    return Err(bad(format!("`shard` = {} is not [I, N]", v["shard"])));
                };
                if n == 0 || i >= n {
                    return Err(bad(format!("`shard` = [{i}, {n}] is not a shard I of N")));
                }
                Some((i, n))
            }
            x => return Err(bad(format!("`shard` = {x} is not [I, N]"))),
        };
        let merged: Option<usize> = field(&v, "merged_shards", Some(None)).map_err(bad)?;
        let coverage = match (shard, merged) {
            (None, None) => Coverage::Whole,
            (Some((i, n)), None) => Coverage::Shard(i, n),
            (None, Some(n)) => Coverage::Merged(n),
            (Some(_), Some(_)) => {
                return Err(bad(
                    "both `shard` and `merged_shards`: a file is one shard or a merge".into(),
                ));
            }
        };
        let map = v["splits"]
            .as_object()
            .ok_or_else(|| bad("no `splits` object".into()))?;
        let mut splits = map
            .iter()
            .map(|(split, t)| {
                tally_from_json(t)
                    .map(|t| (split.clone(), t))
                    .map_err(|e| bad(format!("split {split}: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let order = crate::report::split_order(&v);
        splits.sort_by_key(|(n, _)| order.iter().position(|o| o == n).unwrap_or(usize::MAX));
        Ok(Self {
            run,
            coverage,
            splits,
        })
    }

    /// Merges the results of shards (`(file name, text)` each, as `astra eval --json` wrote
    /// them): the splits' tallies added, in the first file's split order. `runner` is the
    /// runner this version has ([`crate::episode::RUNNER`]): results of another are refused,
    /// and so are files of another run (policy, checkpoint, suite, seed, ...: any field of
    /// [`EvalRun`]), a shard given twice and shards that overlap.
    pub fn merge(files: &[(String, String)], runner: &str) -> Result<Self, ResultsError> {
        let mut merged: Option<(String, Self)> = None;
        let mut shards: Vec<(u64, u64)> = Vec::new();
        for (name, text) in files {
            let bad = |reason: String| ResultsError {
                source_name: name.clone(),
                reason,
            };
            let r = Self::from_json(name, text)?;
            // Results from before eval files named their runner ran open loop, a runner this
            // version no longer has: a merge of them would name the wrong one.
            if r.run.runner != runner {
                return Err(bad(format!(
                    "measured with the {} runner; this version runs every motion through the \
                     Controller (commit 034f5f4 has the open-loop runner): merge results of one \
                     runner",
                    r.run.runner
                )));
            }
            // A whole run (or a merge: its shards are not known) is shard 0 of 1: it overlaps
            // every other file.
            let (i, n) = match r.coverage {
                Coverage::Shard(i, n) => (i, n),
                Coverage::Whole | Coverage::Merged(_) => (0, 1),
            };
            if shards.contains(&(i, n)) {
                return Err(bad(if n == 1 {
                    "a whole run cannot be merged with another whole run (its episodes would \
                     count twice)"
                        .into()
                } else {
                    format!("shard {i}/{n} is given twice")
                }));
            }
            if let Some(&(j, m)) = shards.iter().find(|&&(_, m)| m != n) {
                return Err(bad(if m == 1 || n == 1 {
                    "a whole run cannot be merged with shards (its episodes would count twice)"
                        .into()
                } else {
                    format!(
                        "shard {i}/{n} against {j}/{m}: shards of one run share their N \
                         (others overlap)"
                    )
                }));
            }
            shards.push((i, n));
            match &mut merged {
                None => merged = Some((name.clone(), r)),
                Some((first_name, m)) => {
                    let differ = m.run.differences(&r.run);
                    if !differ.is_empty() {
                        return Err(bad(format!(
                            "another run than {first_name}: {}",
                            differ.join(", ")
                        )));
                    }
                    if m.run.model.is_none() {
                        m.run.model = r.run.model.clone();
                    }
                    for (split, t) in r.splits {
                        match m.splits.iter_mut().find(|(n, _)| *n == split) {
                            Some((_, acc)) => acc.merge(&t),
                            None => m.splits.push((split, t)),
                        }
                    }
                }
            }
        }
        let Some((_, mut m)) = merged else {
            return Err(ResultsError {
                source_name: "--merge".into(),
                reason: "no files to merge".into(),
            });
        };
        m.coverage = Coverage::Merged(shards.len());
        Ok(m)
    }
}

/// The line of an episode that failed in `astra eval --failures`: what the episode was and
/// where it went wrong.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FailureLine {
    /// The split.
    pub split: String,
    /// The episode's index in its split.
    pub index: usize,
    /// The task.
    pub task: String,
    /// The episode's seed.
    pub seed: u64,
    /// The runner's reason ([`EpisodeRecord::failure`]).
    pub failure: Option<String>,
    /// The cause ([`classify`], [`FailureCause::name`]).
    pub cause: Option<&'static str>,
    /// The first grasp's horizontal distance to the target's centre (m; [`first_grasp_error`]).
    pub first_grasp_error_m: Option<f64>,
    /// The first grasp against the clean grasp ([`crate::eval::first_grasp_errors`]).
    pub first_grasp: Option<FirstGrasp>,
    /// Each grasp's nearest object and its distance ([`crate::eval::grasp_objects`]).
    pub grasped_near: Vec<GraspedNear>,
    /// Decisions taken.
    pub decision_steps: usize,
    /// Grasps tried.
    pub grasp_attempts: usize,
    /// Regrasps.
    pub regrasps: usize,
    /// Motions that could not be planned.
    pub planning_failures: usize,
}

/// A first grasp against the clean grasp ([`crate::eval::GraspError`], in files' units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FirstGrasp {
    /// Horizontal distance (m).
    pub lateral_m: f64,
    /// Height above the clean grasp's (m).
    pub height_m: f64,
    /// Yaw from the clean grasp's (degrees).
    pub yaw_deg: f64,
}

/// The object nearest a grasp.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspedNear {
    /// The object's scene name.
    pub object: String,
    /// Its distance from the grasp (m).
    pub distance_m: f64,
}

impl FailureLine {
    /// The line of episode `index` of its split, `None` when it succeeded (`catalogue`: the
    /// suite's, for the clean grasp).
    pub fn of(r: &EpisodeRecord, index: usize, catalogue: &crate::Catalogue) -> Option<Self> {
        (!r.success).then(|| Self {
            split: r.split.clone(),
            index,
            task: r.task.clone(),
            seed: r.seed,
            failure: r.failure.clone(),
            cause: classify(r).map(FailureCause::name),
            first_grasp_error_m: first_grasp_error(r),
            first_grasp: crate::eval::first_grasp_errors(r, catalogue).map(|e| FirstGrasp {
                lateral_m: e.lateral,
                height_m: e.height,
                yaw_deg: e.yaw.to_degrees(),
            }),
            grasped_near: crate::eval::grasp_objects(r)
                .into_iter()
                .map(|(object, distance_m)| GraspedNear { object, distance_m })
                .collect(),
            decision_steps: r.decision_steps,
            grasp_attempts: r.grasp_attempts,
            regrasps: r.regrasps,
            planning_failures: r.planning_failures,
        })
    }

    /// The line as JSON (keys in name order, as the journal stores it).
    pub fn to_json(&self) -> Value {
        json!(self)
    }
}

/// The format name on a journal's first line.
pub const JOURNAL_FORMAT: &str = "astra-eval-journal-v1";

/// One finished episode as a journal holds it.
#[derive(Debug, Clone, PartialEq)]
pub struct JournalEntry {
    /// The episode alone, as a tally (adding these in index order gives the split's tally
    /// exactly as [`Tally::add`] on the records would).
    pub tally: Tally,
    /// The line `--failures` writes for it, when it failed.
    pub failure: Option<Value>,
}

/// The journal of an evaluation (`astra eval --journal FILE`): a first line naming the run
/// (format, and a header such as the command's policy, checkpoint, suite hash, seed, episodes,
/// shard, splits, injected misses), then one line per finished episode `{"split", "index",
/// "tally", "failure"}`, each appended, flushed and synced as the episode ends. Reopened with
/// the same header, the episodes it holds are not run again; a last line cut short by a kill
/// is dropped (the file is truncated to the lines before it).
#[derive(Debug)]
pub struct Journal {
    path: std::path::PathBuf,
    file: std::sync::Mutex<std::fs::File>,
    done: BTreeMap<(String, usize), JournalEntry>,
}

impl Journal {
    /// Opens (or starts) the journal at `path` for the run `header`: an existing journal of
    /// another run, or one with a malformed line before its last, is a named error.
    pub fn open(path: &std::path::Path, header: &Value) -> Result<Journal, ResultsError> {
        use std::io::Write;
        let name = path.display().to_string();
        let bad = |reason: String| ResultsError {
            source_name: name.clone(),
            reason,
        };
        let first = json!({"format": JOURNAL_FORMAT, "run": header}).to_string();
        let mut done = BTreeMap::new();
        let text = match astra_fs::read_bytes(path, astra_fs::MAX_DATA_BYTES) {
            Ok(bytes) => Some(bytes),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(bad(format!("cannot read it: {e}"))),
        };
        let mut keep = 0usize; // bytes of whole lines to keep
        if let Some(bytes) = &text {
            let mut offset = 0usize;
            let lines: Vec<&[u8]> = bytes.split_inclusive(|&b| b == b'\n').collect();
            for (i, raw) in lines.iter().enumerate() {
                let whole = raw.ends_with(b"\n");
                let line = std::str::from_utf8(raw).ok().map(str::trim);
                let v: Option<Value> = line.and_then(|l| serde_json::from_str(l).ok());
                let last = i + 1 == lines.len();
                match v {
                    // The header cut short by a kill: a journal that never held an episode.
                    _ if i == 0 && !whole => {
                        if first.as_bytes().starts_with(raw) {
                            break;
                        }
                        return Err(bad("line 1: not a journal of `astra eval`".into()));
                    }
                    // A line cut short by a kill: only the last one can be.
                    None | Some(_) if !whole && last => break,
                    None => return Err(bad(format!("line {}: not a journal line", i + 1))),
                    Some(v) if i == 0 => {
                        if v["format"] != JOURNAL_FORMAT {
                            return Err(bad(format!(
                                "line 1: not a journal of `astra eval` ({JOURNAL_FORMAT})"
                            )));
                        }
                        if v["run"] != *header {
                            return Err(bad(format!(
                                "it is the journal of another run ({} against this run's \
                                 {header}): give this run its own file",
                                v["run"]
                            )));
                        }
                    }
                    Some(v) => {
                        let split = v["split"]
                            .as_str()
                            .ok_or_else(|| bad(format!("line {}: no `split`", i + 1)))?;
                        let index = v["index"]
                            .as_u64()
                            .ok_or_else(|| bad(format!("line {}: no `index`", i + 1)))?;
                        let tally = tally_from_json(&v["tally"])
                            .map_err(|e| bad(format!("line {}: {e}", i + 1)))?;
                        if tally.episodes != 1 {
                            return Err(bad(format!(
                                "line {}: a journal line holds one episode, not {}",
                                i + 1,
                                tally.episodes
                            )));
                        }
                        if done.contains_key(&(split.to_string(), index as usize)) {
                            return Err(bad(format!(
                                "line {}: episode {index} of {split} is there twice",
                                i + 1
                            )));
                        }
                        let failure = Some(v["failure"].clone()).filter(|f| !f.is_null());
                        done.insert(
                            (split.to_string(), index as usize),
                            JournalEntry { tally, failure },
                        );
                    }
                }
                offset += raw.len();
                keep = offset;
            }
        }
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| bad(format!("cannot open it: {e}")))?;
        // One evaluation per journal: a second one would write between the first's lines.
        file.try_lock().map_err(|e| {
            bad(format!(
                "another evaluation is writing it ({e}): give each run its own journal"
            ))
        })?;
        let io = |e: std::io::Error| bad(format!("cannot write it: {e}"));
        // Drop a torn last line (appends go to the new end); start a new journal with its
        // header.
        file.set_len(keep as u64).map_err(io)?;
        if keep == 0 {
            done.clear();
            file.write_all(format!("{first}\n").as_bytes())
                .map_err(io)?;
            file.sync_data().map_err(io)?;
        }
        Ok(Journal {
            path: path.to_path_buf(),
            file: std::sync::Mutex::new(file),
            done,
        })
    }

    /// The finished episode `index` of `split`, if the journal holds it.
    pub fn done(&self, split: &str, index: usize) -> Option<&JournalEntry> {
        self.done.get(&(split.to_string(), index))
    }

    /// How many episodes the journal held when it was opened.
    pub fn len(&self) -> usize {
        self.done.len()
    }

    /// Whether it held none.
    pub fn is_empty(&self) -> bool {
        self.done.is_empty()
    }

    /// Appends a finished episode (flushed and synced before it returns).
    pub fn record(
        &self,
        split: &str,
        index: usize,
        tally: &Tally,
        failure: Option<&Value>,
    ) -> Result<(), ResultsError> {
        use std::io::Write;
        let line = json!({"split": split, "index": index, "tally": tally_json(tally),
            "failure": failure})
        .to_string()
            + "\n";
        let mut f = self.file.lock().unwrap_or_else(|e| e.into_inner());
        // One write: a kill leaves the line whole or torn, never two lines run together.
        f.write_all(line.as_bytes())
            .and_then(|()| f.sync_data())
            .map_err(|e| ResultsError {
                source_name: self.path.display().to_string(),
                reason: format!("cannot write it: {e}"),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tally() -> Tally {
        let mut t = Tally {
            episodes: 20,
            successes: 13,
            grasp_attempts: 31,
            regrasps: 9,
            decision_steps: 160,
            sim_time_s: 301.25,
            wall_time_s: 17.5,
            first_grasps: 19,
            first_grasp_error_sum: 0.37,
            first_grasps_within_1cm: 12,
            first_grasps_within_2cm: 15,
            first_grasps_posed: 18,
            first_grasps_height_within_1cm: 14,
            first_grasps_yaw_within_10deg: 16,
            first_grasp_yaw_error_sum: 1.5,
            disturbed: 4,
            recovered: 3,
            recovery_time_sum: 6.5,
            ..Tally::default()
        };
        t.causes.insert(FailureCause::WrongObject, 4);
        t.causes.insert(FailureCause::RegraspsExhausted, 3);
        t.by_difficulty.insert(Difficulty::Easy, (12, 9));
        t.by_difficulty.insert(Difficulty::Hard, (8, 4));
        for ms in [0.8, 3.1, 3.3, 45.0, 1200.0] {
            t.latency.add(ms * 1e-3);
        }
        t
    }

    fn file(shard: Value, t: &Tally) -> String {
        json!({"policy": "expert", "suite": "s.toml", "suite_hash": "h", "seed": 3,
            "runner": crate::episode::RUNNER, "miss_first": 0, "shard": shard,
            "episodes_per_split": 20,
            "split_order": ["b", "a"],
            "splits": {"a": tally_json(t), "b": tally_json(t)}, "overall": tally_json(t)})
        .to_string()
    }

    #[test]
    fn a_tally_reads_back_as_written() {
        let t = tally();
        assert_eq!(tally_from_json(&tally_json(&t)), Ok(t));
    }

    /// `model` tells runs apart only where both name one: a file from before it was recorded
    /// merges with one that names it (and the merge keeps the name); two different ones do
    /// not merge.
    #[test]
    fn the_model_differs_only_where_both_runs_name_one() {
        let run = |model: Option<&str>| EvalRun {
            policy: "astra".into(),
            checkpoint: Some("c".into()),
            miss_first: 0,
            runner: crate::episode::RUNNER.into(),
            split_filter: Vec::new(),
            suite: "s.toml".into(),
            suite_hash: None,
            simulator: None,
            seed: 1,
            episodes_per_split: 2,
            model: model.map(|d| ModelSummary {
                attention: "trajectory".into(),
                decoding: d.into(),
                passes_per_decision: 1,
                layers: 4,
                width: 128,
                parameters: 9,
                readout: "centre".into(),
            }),
        };
        let (old, new, other) = (run(None), run(Some("queries")), run(Some("autoregressive")));
        assert!(old.differences(&new).is_empty() && new.differences(&old).is_empty());
        let d = new.differences(&other);
        assert_eq!(d.len(), 1, "{d:?}");
        assert!(d[0].starts_with("model: "), "{d:?}");
        let t = tally();
        let text = |r: &EvalRun, shard: [usize; 2]| {
            let mut v: Value = serde_json::from_str(&file(json!(shard), &t)).expect("json");
            for (k, x) in json!(r).as_object().expect("run") {
                v[k] = x.clone();
            }
            v.to_string()
        };
        let files = [
            ("a.json".to_string(), text(&old, [0, 2])),
            ("b.json".to_string(), text(&new, [1, 2])),
        ];
        let merged = EvalReport::merge(&files, crate::episode::RUNNER).expect("merges");
        assert_eq!(merged.run.model, new.model);
        let files = [
            ("a.json".to_string(), text(&new, [0, 2])),
            ("b.json".to_string(), text(&other, [1, 2])),
        ];
        let e = EvalReport::merge(&files, crate::episode::RUNNER).expect_err("two models");
        assert!(e.reason.contains("model"), "{e}");
    }

    #[test]
    fn shards_merge_into_their_sum_in_the_files_split_order() {
        let t = tally();
        let files = [
            ("0.json".to_string(), file(json!([0, 2]), &t)),
            ("1.json".to_string(), file(json!([1, 2]), &t)),
        ];
        let v = EvalReport::merge(&files, crate::episode::RUNNER)
            .expect("merges")
            .to_json();
        let mut twice = t.clone();
        twice.merge(&t);
        assert_eq!(tally_from_json(&v["splits"]["a"]), Ok(twice.clone()));
        assert_eq!(v["split_order"], json!(["b", "a"]));
        assert_eq!(v["merged_shards"], 2);
        let mut four = twice.clone();
        four.merge(&twice);
        assert_eq!(tally_from_json(&v["overall"]), Ok(four));
    }

    #[test]
    fn a_report_reads_back_as_written_and_old_files_read_with_their_defaults() {
        let t = tally();
        let mut other = t.clone();
        other.successes = 2;
        let r = EvalReport {
            run: EvalRun {
                policy: "astra".into(),
                checkpoint: Some("work/x".into()),
                miss_first: 1,
                runner: crate::episode::RUNNER.into(),
                split_filter: vec!["b".into()],
                suite: "s.toml".into(),
                suite_hash: Some("h".into()),
                simulator: Some("rolling_resistance=0.001 robot_without_margin=true".into()),
                seed: 7,
                episodes_per_split: 20,
                model: Some(ModelSummary {
                    attention: "trajectory".into(),
                    decoding: "queries".into(),
                    passes_per_decision: 1,
                    layers: 4,
                    width: 128,
                    parameters: 1_000_000,
                    readout: "interpolated".into(),
                }),
            },
            coverage: Coverage::Shard(1, 3),
            splits: vec![("b".into(), t.clone()), ("a".into(), other.clone())],
        };
        let v = r.to_json();
        assert_eq!(v["shard"], json!([1, 3]));
        assert!(v.get("merged_shards").is_none(), "{v}");
        assert_eq!(v["split_order"], json!(["b", "a"]));
        let mut sum = t.clone();
        sum.merge(&other);
        assert_eq!(tally_from_json(&v["overall"]), Ok(sum));
        assert_eq!(
            EvalReport::from_json("r.json", &v.to_string()),
            Ok(r.clone())
        );
        // A whole run writes `"shard": null`, as result files always have.
        let whole = EvalReport {
            coverage: Coverage::Whole,
            ..r.clone()
        };
        assert_eq!(whole.to_json().get("shard"), Some(&Value::Null));
        // A file from before the runner, the suite's hash, forced misses and the split filter
        // were written: the open-loop runner, no hash, none, every split.
        let mut old = v.clone();
        for k in [
            "runner",
            "suite_hash",
            "miss_first",
            "split_filter",
            "checkpoint",
            "simulator",
        ] {
            old.as_object_mut().expect("object").remove(k);
        }
        let o = EvalReport::from_json("old.json", &old.to_string()).expect("reads");
        assert_eq!(o.run.runner, "open-loop");
        assert_eq!(o.run.simulator, None);
        assert_eq!((o.run.suite_hash, o.run.miss_first), (None, 0));
        assert!(o.run.split_filter.is_empty() && o.run.checkpoint.is_none());
        // A field of the wrong type or missing is named.
        let mut bad = v.clone();
        bad["seed"] = json!("seven");
        let e = EvalReport::from_json("r.json", &bad.to_string()).expect_err("a string seed");
        assert!(e.reason.starts_with("`seed` = \"seven\""), "{e}");
        bad.as_object_mut()
            .expect("object")
            .remove("episodes_per_split");
        bad["seed"] = json!(7);
        let e = EvalReport::from_json("r.json", &bad.to_string()).expect_err("missing");
        assert_eq!(e.reason, "`episodes_per_split` is missing");
        // Shards of two runs: the merge names every field that differs.
        let mut s0 = r.clone();
        s0.coverage = Coverage::Shard(0, 3);
        s0.run.seed = 8;
        s0.run.checkpoint = Some("work/y".into());
        let files = [
            ("1.json".to_string(), v.to_string()),
            ("0.json".to_string(), s0.to_json().to_string()),
        ];
        let e = EvalReport::merge(&files, crate::episode::RUNNER).expect_err("two runs");
        assert_eq!(e.source_name, "0.json");
        assert_eq!(
            e.reason,
            "another run than 1.json: checkpoint: \"work/y\" vs \"work/x\", seed: 8 vs 7"
        );
        // A merged report writes its count of files and no shard.
        s0.run = r.run.clone();
        let files = [
            ("1.json".to_string(), v.to_string()),
            ("0.json".to_string(), s0.to_json().to_string()),
        ];
        let m = EvalReport::merge(&files, crate::episode::RUNNER).expect("merges");
        assert_eq!(m.coverage, Coverage::Merged(2));
        let mv = m.to_json();
        assert!(
            mv.get("shard").is_none() && mv["merged_shards"] == 2,
            "{mv}"
        );
        assert_eq!(EvalReport::from_json("m.json", &mv.to_string()), Ok(m));
        // A file cannot be both.
        let mut both = mv.clone();
        both["shard"] = json!([0, 2]);
        let e = EvalReport::from_json("m.json", &both.to_string()).expect_err("both");
        assert!(e.reason.contains("both `shard` and `merged_shards`"), "{e}");
    }

    /// Each bad file is an error naming the file and what is wrong, never a panic.
    #[test]
    fn bad_result_files_are_named_errors() {
        let t = tally();
        let one =
            |text: String| EvalReport::merge(&[("r.json".into(), text)], crate::episode::RUNNER);
        let err = |text: String| one(text).expect_err("refused");
        for (shard, says) in [
            (json!([]), "is not [I, N]"),
            (json!([1]), "is not [I, N]"),
            (json!([0, 0]), "not a shard"),
            (json!([2, 2]), "not a shard"),
            (json!("0/2"), "is not [I, N]"),
        ] {
            let e = err(file(shard.clone(), &t));
            assert_eq!(e.source_name, "r.json");
            assert!(e.reason.contains(says), "{shard}: {e}");
        }
        let two = [
            ("a.json".to_string(), file(json!([0, 2]), &t)),
            ("b.json".to_string(), file(json!([0, 2]), &t)),
        ];
        let e = EvalReport::merge(&two, crate::episode::RUNNER).expect_err("twice");
        assert!(
            e.to_string()
                .starts_with("b.json: shard 0/2 is given twice"),
            "{e}"
        );
        let mut v: Value = serde_json::from_str(&file(Value::Null, &t)).expect("json");
        for (field, bad, says) in [
            ("episodes", json!(-1), "not a count"),
            ("episodes", json!(1.5), "not a count"),
            ("episodes", json!(u64::MAX), "more than"),
            ("successes", json!(21), "13"),
            ("sim_time_s", json!(-2.0), "non-negative"),
            (
                "failures",
                json!({"gremlins": 1}),
                "unknown failure cause `gremlins`",
            ),
            (
                "difficulty",
                json!({"easy": {"episodes": 1, "successes": 2}}),
                "2 successes",
            ),
            (
                "first_grasp",
                json!({"episodes": "x"}),
                "first_grasp.episodes",
            ),
            (
                "decision_latency",
                json!({"floor_s": 1e-3, "bins_per_octave": 16, "counts": {}, "sum_s": 0, "max_s": 0}),
                "not this binary's",
            ),
            (
                "decision_latency",
                json!({"floor_s": 1e-6, "bins_per_octave": 16, "counts": {"9999": 1}, "sum_s": 0, "max_s": 0}),
                "no bin `9999`",
            ),
            (
                "decision_latency",
                json!({"floor_s": 1e-6, "bins_per_octave": 16, "counts": {"3": 1, "03": 1}, "sum_s": 0, "max_s": 0}),
                "no bin `03`",
            ),
            (
                "decision_latency",
                json!({"floor_s": 1e-6, "bins_per_octave": 16, "counts": {"3": -1}, "sum_s": 0, "max_s": 0}),
                "`decision_latency.counts.3` = -1 is not a count",
            ),
            (
                "decision_latency",
                json!({"floor_s": 1e-6, "bins_per_octave": 16, "counts": {}, "max_s": 0}),
                "`decision_latency.sum_s` is missing",
            ),
        ] {
            let saved = v["splits"]["a"][field].clone();
            v["splits"]["a"][field] = bad.clone();
            let e = err(v.to_string());
            assert!(e.reason.starts_with("split a: "), "{field}: {e}");
            let says = if field == "successes" {
                "21 successes of 20"
            } else {
                says
            };
            assert!(e.reason.contains(says), "{field} = {bad}: {e}");
            v["splits"]["a"][field] = saved;
        }
        assert!(err("[1, 2]".into()).reason.contains("not the JSON object"));
        assert!(err("{".into()).reason.contains("not the JSON"));
        let mut old = v.clone();
        old["runner"] = Value::Null;
        assert!(err(old.to_string()).reason.contains("open-loop runner"));
        let e = EvalReport::merge(&[], crate::episode::RUNNER).expect_err("none");
        assert!(e.reason.contains("no files"), "{e}");
        // Files whose episodes overlap: a whole run with a shard or with another whole run,
        // shards of different N.
        for (a, b) in [
            (Value::Null, json!([0, 2])),
            (json!([1, 2]), Value::Null),
            (Value::Null, Value::Null),
            (json!([0, 2]), json!([1, 3])),
        ] {
            let files = [
                ("a.json".to_string(), file(a.clone(), &t)),
                ("b.json".to_string(), file(b.clone(), &t)),
            ];
            let e = EvalReport::merge(&files, crate::episode::RUNNER).expect_err("overlap");
            assert!(e.source_name == "b.json", "{a} + {b}: {e}");
        }
    }

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("astra-journal-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch");
        d.join("journal.jsonl")
    }

    fn one() -> Tally {
        let mut t = tally();
        t.episodes = 1;
        t.successes = 1;
        t.by_difficulty.clear();
        t.by_difficulty.insert(Difficulty::Easy, (1, 1));
        t
    }

    #[test]
    fn a_journal_keeps_its_episodes_and_drops_a_torn_line() {
        let p = scratch("keeps");
        let header = json!({"seed": 1});
        let j = Journal::open(&p, &header).expect("new");
        assert!(j.is_empty());
        j.record("a", 0, &one(), None).expect("write");
        j.record("a", 2, &one(), Some(&json!({"index": 2})))
            .expect("write");
        drop(j);
        let text = std::fs::read_to_string(&p).expect("journal");
        assert_eq!(text.lines().count(), 3);
        std::fs::write(&p, format!("{text}{{\"split\": \"a\", \"ind")).expect("tear");
        let j = Journal::open(&p, &header).expect("reopen");
        assert_eq!(j.len(), 2);
        assert_eq!(j.done("a", 0).map(|e| &e.tally), Some(&one()));
        assert_eq!(
            j.done("a", 2).and_then(|e| e.failure.clone()),
            Some(json!({"index": 2}))
        );
        assert!(j.done("a", 1).is_none());
        // The torn line is gone; a new line follows the whole ones.
        j.record("a", 1, &one(), None).expect("write");
        drop(j);
        let after = std::fs::read_to_string(&p).expect("journal");
        assert!(
            after.starts_with(&text) && after.lines().count() == 4,
            "{after}"
        );
        // A header cut short: a journal that held nothing starts again.
        let first = after.lines().next().expect("header").to_string();
        std::fs::write(&p, &first[..10]).expect("tear the header");
        assert!(Journal::open(&p, &header).expect("restart").is_empty());
    }

    #[test]
    fn a_file_that_is_not_this_runs_journal_is_refused_and_kept() {
        let p = scratch("refused");
        // Not a journal at all, with or without a newline: refused, not overwritten.
        for text in ["some notes without a newline", "{\"a\": 1}\n"] {
            std::fs::write(&p, text).expect("write");
            let e = Journal::open(&p, &json!({"seed": 1})).expect_err("not a journal");
            assert!(e.to_string().contains("journal.jsonl"), "{e}");
            assert_eq!(std::fs::read_to_string(&p).expect("kept"), text);
        }
        // Another run's journal.
        let _ = std::fs::remove_file(&p);
        drop(Journal::open(&p, &json!({"seed": 1})).expect("new"));
        let e = Journal::open(&p, &json!({"seed": 2})).expect_err("another run");
        assert!(e.reason.contains("journal of another run"), "{e}");
        // A line that holds more than one episode, or one episode twice.
        let j = Journal::open(&p, &json!({"seed": 1})).expect("open");
        j.record("a", 0, &tally(), None).expect("write");
        drop(j);
        let e = Journal::open(&p, &json!({"seed": 1})).expect_err("20 episodes");
        assert!(e.reason.contains("holds one episode, not 20"), "{e}");
        let _ = std::fs::remove_file(&p);
        let j = Journal::open(&p, &json!({"seed": 1})).expect("open");
        j.record("a", 0, &one(), None).expect("write");
        j.record("a", 0, &one(), None).expect("write");
        drop(j);
        let e = Journal::open(&p, &json!({"seed": 1})).expect_err("twice");
        assert!(e.reason.contains("there twice"), "{e}");
        // Two evaluations on one journal.
        let _ = std::fs::remove_file(&p);
        let j = Journal::open(&p, &json!({"seed": 1})).expect("open");
        let e = Journal::open(&p, &json!({"seed": 1})).expect_err("locked");
        assert!(e.reason.contains("another evaluation"), "{e}");
        drop(j);
    }
}
