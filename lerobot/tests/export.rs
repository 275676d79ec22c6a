//! The LeRobot v3.0 export, read back with the parquet crate's Arrow reader: every frame's
//! values against the source episode, LeRobot's index rules, the tasks' pandas index, the
//! statistics against their definitions, and bad input as named errors with nothing written.

use std::fs;
use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Int64Type};
use arrow_array::{Array, RecordBatch};
use astra_lerobot::{ExportError, ExportOptions, export, quantile};
use astra_scenarios::action::ActionSpace;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::{Value, json};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("astra-lerobot-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    fs::create_dir_all(&d).unwrap();
    d
}

const PROPRIO: usize = 17;
const FEATURES: usize = 14;

/// A labelled dataset in `astra generate`'s format: three episodes (two and three objects per
/// step, different prompts), and one without a decision.
fn dataset(dir: &Path) -> Vec<Value> {
    let space = ActionSpace::default();
    let header = json!({
        "format": "astra-demos-v2", "suite": "train", "split": "train", "seed": 3,
        "episodes": 4, "labels": "expert", "actor": "expert", "beta": 0.0,
        "grasp_noise_m": 0.01, "miss_first": 0, "runner": "controller", "vocab": "vocab.txt",
        "action_space": {"lo": space.lo, "hi": space.hi, "position_bins": space.position_bins,
            "rotation_bins": space.rotation_bins, "bins": space.bins()},
        "object_features": astra_scenarios::dataset::OBJECT_FEATURES,
        "proprio_features": astra_scenarios::dataset::PROPRIO_FEATURES,
    });
    fs::create_dir_all(dir.join("episodes")).unwrap();
    fs::write(dir.join("dataset.json"), header.to_string()).unwrap();
    let mut episodes = Vec::new();
    let prompts = [
        "put the red apple into the blue bin",
        "place the green cube onto the white plate",
        "put the red apple into the blue bin",
        "put the red apple into the blue bin",
    ];
    for (e, prompt) in prompts.iter().enumerate() {
        let steps: Vec<Value> = (0..[3, 2, 0, 4][e])
            .map(|t| {
                let n_obj = 2 + (e + t) % 2;
                let objects: Vec<Vec<f64>> = (0..n_obj)
                    .map(|k| {
                        (0..FEATURES)
                            .map(|i| (100 * e + 10 * k + i) as f64 + 0.25 * t as f64)
                            .collect()
                    })
                    .collect();
                let proprio: Vec<f64> = (0..PROPRIO)
                    .map(|i| 0.01 * i as f64 - 0.1 * t as f64)
                    .collect();
                json!({
                    "objects": objects, "proprio": proprio,
                    "action": [10 + t, 20 + e, 5, 36, 0, 71, t % 2],
                    "label": [11 + t, 21 + e, 6, 35, 1, 70, (t + 1) % 2],
                    "outcome": "reached", "actor": "expert",
                })
            })
            .collect();
        // The last episode ends with a keypose outside the action space (`[]`), which the
        // trainer and the export leave out.
        let mut steps = steps;
        if e == 3 {
            let mut bad = steps[0].clone();
            bad["action"] = json!([]);
            bad["label"] = json!([]);
            steps.push(bad);
        }
        let ep = json!({
            "index": e, "task": "t", "split": "train", "seed": u64::MAX - e as u64,
            "prompt": prompt, "prompt_tokens": [1, 2], "success": e != 1,
            "grasp_attempts": 1, "regrasps": 0, "steps": steps,
        });
        fs::write(dir.join(format!("episodes/{e:06}.json")), ep.to_string()).unwrap();
        episodes.push(ep);
    }
    episodes
}

/// A file's key-value metadata entries.
type KeyValues = Option<Vec<(String, Option<String>)>>;

fn read(path: &Path) -> (RecordBatch, KeyValues) {
    let f = fs::File::open(path).unwrap();
    let b = ParquetRecordBatchReaderBuilder::try_new(f).unwrap();
    let kv = b.metadata().file_metadata().key_value_metadata().map(|kv| {
        kv.iter()
            .map(|k| (k.key.clone(), k.value.clone()))
            .collect::<Vec<_>>()
    });
    let batches: Vec<RecordBatch> = b.build().unwrap().map(Result::unwrap).collect();
    assert_eq!(batches.len(), 1, "{}", path.display());
    (batches.into_iter().next().unwrap(), kv)
}

/// The schema metadata stored in the file's `ARROW:schema` alone (what pyarrow restores).
fn embedded_metadata(path: &Path) -> std::collections::HashMap<String, String> {
    let f = fs::File::open(path).unwrap();
    let b = ParquetRecordBatchReaderBuilder::try_new(f).unwrap();
    let md = b.metadata().file_metadata();
    let only: Vec<parquet::file::metadata::KeyValue> = md
        .key_value_metadata()
        .map(|kv| {
            kv.iter()
                .filter(|k| k.key == "ARROW:schema")
                .cloned()
                .collect()
        })
        .unwrap_or_default();
    assert_eq!(only.len(), 1, "{}: no ARROW:schema", path.display());
    parquet::arrow::parquet_to_arrow_schema(md.schema_descr(), Some(&only))
        .unwrap()
        .metadata()
        .clone()
        .into()
}

fn f32_rows(batch: &RecordBatch, name: &str) -> Vec<Vec<f32>> {
    let col = batch.column_by_name(name).unwrap().as_fixed_size_list();
    (0..col.len())
        .map(|i| col.value(i).as_primitive::<Float32Type>().values().to_vec())
        .collect()
}

fn i64s(batch: &RecordBatch, name: &str) -> Vec<i64> {
    batch
        .column_by_name(name)
        .unwrap()
        .as_primitive::<Int64Type>()
        .values()
        .to_vec()
}

#[test]
fn every_frame_matches_its_source_and_follows_lerobots_rules() {
    let dir = scratch("src");
    let source = dataset(&dir.join("ds"));
    let out = dir.join("out");
    let s = export(
        &dir.join("ds"),
        &out,
        &ExportOptions {
            fps: 5,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(
        (s.episodes, s.empty_episodes, s.frames, s.tasks),
        (3, 1, 9, 2)
    );
    assert_eq!(s.skipped_steps, 1);
    assert_eq!((s.object_slots, s.state_dim), (3, PROPRIO + 3 * FEATURES));
    assert!(s.labelled);

    let info: Value =
        serde_json::from_str(&fs::read_to_string(out.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(
        (
            info["total_episodes"].as_u64(),
            info["total_frames"].as_u64()
        ),
        (Some(3), Some(9))
    );
    assert_eq!(info["total_tasks"], 2);
    assert_eq!(info["fps"], 5);
    assert_eq!(info["splits"]["train"], "0:3");
    assert_eq!(
        info["features"]["observation.state"]["shape"],
        json!([PROPRIO + 3 * FEATURES])
    );
    let names = info["features"]["observation.state"]["names"]
        .as_array()
        .unwrap();
    assert_eq!(names[0], "q1");
    assert_eq!(names[PROPRIO], "object0.kind_id");
    assert_eq!(names.last().unwrap(), "object2.bottom_z");
    assert_eq!(
        info["features"]["index"],
        json!({"dtype": "int64", "shape": [1], "names": null})
    );

    let (data, _) = read(&out.join(astra_lerobot::DATA_FILE));
    // The columns are exactly the features (LeRobot casts the file to them).
    let mut cols: Vec<String> = data
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    let mut feats: Vec<String> = info["features"]
        .as_object()
        .unwrap()
        .keys()
        .cloned()
        .collect();
    cols.sort();
    feats.sort();
    assert_eq!(cols, feats);
    assert_eq!(data.num_rows(), 9);
    assert_eq!(i64s(&data, "index"), (0..9).collect::<Vec<i64>>());
    assert_eq!(i64s(&data, "frame_index"), [0, 1, 2, 0, 1, 0, 1, 2, 3]);
    assert_eq!(i64s(&data, "episode_index"), [0, 0, 0, 1, 1, 2, 2, 2, 2]);
    assert_eq!(i64s(&data, "task_index"), [0, 0, 0, 1, 1, 0, 0, 0, 0]);
    let ts = data
        .column_by_name("timestamp")
        .unwrap()
        .as_primitive::<Float32Type>()
        .values()
        .to_vec();
    for (t, f) in ts.iter().zip(i64s(&data, "frame_index")) {
        assert!((t - f as f32 / 5.0).abs() < 1e-6);
    }
    let done = data
        .column_by_name("next.done")
        .unwrap()
        .as_boolean()
        .clone();
    let done: Vec<bool> = (0..9).map(|i| done.value(i)).collect();
    assert_eq!(
        done,
        [false, false, true, false, true, false, false, false, true]
    );
    let reward = data
        .column_by_name("next.reward")
        .unwrap()
        .as_primitive::<Float32Type>()
        .values()
        .to_vec();
    // Episode 1 failed: its last frame earns nothing.
    assert_eq!(reward, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);

    let space = ActionSpace::default();
    let (state, mask) = (
        f32_rows(&data, "observation.state"),
        f32_rows(&data, "observation.object_mask"),
    );
    let (action, executed) = (
        f32_rows(&data, "action"),
        f32_rows(&data, "action.executed"),
    );
    let bins = data
        .column_by_name("action.bins")
        .unwrap()
        .as_fixed_size_list()
        .clone();
    let mut row = 0;
    for ep in source
        .iter()
        .filter(|e| !e["steps"].as_array().unwrap().is_empty())
    {
        let kept = ep["steps"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| !s["action"].as_array().unwrap().is_empty());
        for s in kept {
            let p: Vec<f64> = serde_json::from_value(s["proprio"].clone()).unwrap();
            let o: Vec<Vec<f64>> = serde_json::from_value(s["objects"].clone()).unwrap();
            for (i, x) in p.iter().enumerate() {
                assert_eq!(state[row][i], *x as f32);
            }
            for k in 0..3 {
                assert_eq!(mask[row][k], if k < o.len() { 1.0 } else { 0.0 });
                for i in 0..FEATURES {
                    let want = o.get(k).map_or(0.0, |v| v[i] as f32);
                    assert_eq!(
                        state[row][PROPRIO + k * FEATURES + i],
                        want,
                        "row {row} object {k}"
                    );
                }
            }
            let label: [usize; 7] = serde_json::from_value(s["label"].clone()).unwrap();
            let act: [usize; 7] = serde_json::from_value(s["action"].clone()).unwrap();
            let want = space.values(&label).unwrap().map(|x| x as f32);
            assert_eq!(action[row], want, "row {row}: the label is the action");
            assert_eq!(executed[row], space.values(&act).unwrap().map(|x| x as f32));
            let b = bins
                .value(row)
                .as_primitive::<Int64Type>()
                .values()
                .to_vec();
            assert_eq!(b, label.map(|x| x as i64));
            row += 1;
        }
    }
    assert_eq!(row, 9);

    // Tasks: `task` is the pandas index (row i has task_index i).
    let (tasks, kv) = read(&out.join("meta/tasks.parquet"));
    assert_eq!(i64s(&tasks, "task_index"), [0, 1]);
    let t = tasks
        .column_by_name("task")
        .unwrap()
        .as_string::<i32>()
        .clone();
    assert_eq!(t.value(0), "put the red apple into the blue bin");
    assert_eq!(t.value(1), "place the green cube onto the white plate");
    let pandas = kv
        .unwrap()
        .into_iter()
        .find(|(k, _)| k == "pandas")
        .and_then(|(_, v)| v)
        .unwrap();
    // pyarrow (hence pandas and LeRobot) restores the schema's metadata from `ARROW:schema`:
    // it must be there, not only among the file's key-value entries.
    assert_eq!(
        embedded_metadata(&out.join("meta/tasks.parquet")).get("pandas"),
        Some(&pandas)
    );
    let pandas: Value = serde_json::from_str(&pandas).unwrap();
    assert_eq!(pandas["index_columns"], json!(["task"]));
    assert!(
        pandas["columns"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c["field_name"] == "task")
    );

    // Episodes: contiguous, half-open ranges of `index`; the source's index and seed kept.
    let (eps, _) = read(&out.join(astra_lerobot::EPISODES_FILE));
    assert_eq!(i64s(&eps, "episode_index"), [0, 1, 2]);
    assert_eq!(i64s(&eps, "length"), [3, 2, 4]);
    assert_eq!(i64s(&eps, "dataset_from_index"), [0, 3, 5]);
    assert_eq!(i64s(&eps, "dataset_to_index"), [3, 5, 9]);
    assert_eq!(i64s(&eps, "astra/index"), [0, 1, 3]);
    let seeds = eps
        .column_by_name("astra/seed")
        .unwrap()
        .as_string::<i32>()
        .clone();
    assert_eq!(seeds.value(2), (u64::MAX - 3).to_string());
    let lists = eps
        .column_by_name("tasks")
        .unwrap()
        .as_list::<i32>()
        .clone();
    assert_eq!(
        lists.value(1).as_string::<i32>().value(0),
        "place the green cube onto the white plate"
    );

    // Statistics by their definitions.
    let stats: Value =
        serde_json::from_str(&fs::read_to_string(out.join("meta/stats.json")).unwrap()).unwrap();
    let xs: Vec<f64> = action.iter().map(|r| f64::from(r[0])).collect();
    let mean = xs.iter().sum::<f64>() / 9.0;
    let std = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 9.0).sqrt();
    let a = &stats["action"];
    assert!((a["mean"][0].as_f64().unwrap() - mean).abs() < 1e-9);
    assert!((a["std"][0].as_f64().unwrap() - std).abs() < 1e-9);
    assert_eq!(a["count"], json!([9]));
    let done = &stats["next.done"];
    assert!(
        (done["mean"][0].as_f64().unwrap() - 3.0 / 9.0).abs() < 1e-12,
        "{done}"
    );
    let mut sorted = xs.clone();
    sorted.sort_by(f64::total_cmp);
    assert_eq!(a["min"][0].as_f64(), sorted.first().copied());
    assert_eq!(a["max"][0].as_f64(), sorted.last().copied());
    for q in ["q01", "q10", "q50", "q90", "q99"] {
        assert_eq!(a[q].as_array().unwrap().len(), 7, "{q}");
    }
    assert_eq!(
        stats["observation.state"]["mean"].as_array().unwrap().len(),
        PROPRIO + 3 * FEATURES
    );
    // numpy.quantile([1, 2, 3, 4], q) (the linear method).
    let v = [1.0, 2.0, 3.0, 4.0];
    assert!((quantile(&v, 0.1) - 1.3).abs() < 1e-12);
    assert!((quantile(&v, 0.5) - 2.5).abs() < 1e-12);
    assert_eq!((quantile(&v, 0.0), quantile(&v, 1.0)), (1.0, 4.0));
}

#[test]
fn bad_input_is_a_named_error_and_writes_nothing() {
    let dir = scratch("bad");
    let ds = dir.join("ds");
    dataset(&ds);
    let opts = ExportOptions::default();
    // An existing output folder is refused, its file untouched.
    let out = dir.join("exists");
    fs::create_dir_all(&out).unwrap();
    fs::write(out.join("keep.txt"), "mine").unwrap();
    assert!(matches!(
        export(&ds, &out, &opts),
        Err(ExportError::Exists(_))
    ));
    assert_eq!(fs::read_to_string(out.join("keep.txt")).unwrap(), "mine");
    let fresh = dir.join("fresh");
    let e = export(
        &ds,
        &fresh,
        &ExportOptions {
            fps: 0,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("--fps"), "{e}");
    // A bin out of range names the file and the step; nothing appears.
    let ep = ds.join("episodes/000001.json");
    let good = fs::read_to_string(&ep).unwrap();
    fs::write(&ep, good.replacen("\"label\":[11,", "\"label\":[100,", 1)).unwrap();
    let e = export(&ds, &fresh, &opts).unwrap_err().to_string();
    assert!(
        e.contains("000001.json") && e.contains("steps[0].label") && e.contains("out of range"),
        "{e}"
    );
    fs::write(&ep, good.replacen("\"proprio\":[", "\"proprio\":[1.0,", 1)).unwrap();
    let e = export(&ds, &fresh, &opts).unwrap_err().to_string();
    assert!(
        e.contains("steps[0].proprio has 18 numbers, the dataset says 17"),
        "{e}"
    );
    fs::write(&ep, "{not json").unwrap();
    let e = export(&ds, &fresh, &opts).unwrap_err().to_string();
    assert!(e.contains("000001.json"), "{e}");
    fs::write(&ep, &good).unwrap();
    let header = ds.join("dataset.json");
    let text = fs::read_to_string(&header).unwrap();
    fs::write(&header, text.replace("astra-demos-v2", "astra-demos-v9")).unwrap();
    let e = export(&ds, &fresh, &opts).unwrap_err().to_string();
    assert!(
        e.contains("dataset.json") && e.contains("astra-demos-v9"),
        "{e}"
    );
    assert!(!fresh.exists());
    // No partial folder is left beside it either.
    let left: Vec<String> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    fs::write(&header, text).unwrap();
    export(&ds, &fresh, &opts).unwrap();
    assert!(fresh.join("meta/info.json").exists());
}
