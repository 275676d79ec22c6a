//! `astra run` and `astra eval` as a user runs them: an expert episode with its JSON record,
//! a small evaluation, shards that merge into the whole, bad inputs.
#![cfg(feature = "physics")]

mod common;
use common::*;

use serde_json::Value;

fn suite(name: &str) -> String {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/suites")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

#[test]
fn run_prints_the_episode_record() {
    let out = astra(&[
        "run",
        &suite("train.toml"),
        "--policy",
        "expert",
        "--task",
        "red_apple_into_blue_bin",
        "--seed",
        "3",
        "--json",
    ]);
    let v: Value = serde_json::from_str(&ok(&out)).unwrap();
    assert_eq!(v["success"], Value::Bool(true), "{v}");
    assert_eq!(v["task"], "red_apple_into_blue_bin");
    for key in [
        "decision_steps",
        "grasp_attempts",
        "regrasps",
        "sim_time_s",
        "wall_time_s",
    ] {
        assert!(v[key].is_number(), "{key}");
    }
    let steps = v["steps"].as_array().unwrap();
    assert_eq!(steps.len() as u64, v["decision_steps"].as_u64().unwrap());
    assert_eq!(steps[0]["action"]["bins"].as_array().unwrap().len(), 7);
    assert!(v["prompt"].as_str().unwrap().contains("red apple"));
    // The readable form.
    let text = ok(&astra(&[
        "run",
        &suite("train.toml"),
        "--policy",
        "expert",
        "--task",
        "red_apple_into_blue_bin",
        "--seed",
        "3",
    ]));
    assert!(text.contains("success after"), "{text}");
    assert!(text.contains("gripper"));
}

#[test]
fn eval_shards_merge_into_the_whole_run() {
    let args = |extra: &[&str]| {
        let mut a = vec![
            "eval".to_string(),
            suite("eval.toml"),
            "--policy".into(),
            "expert".into(),
            "--episodes".into(),
            "2".into(),
            "--seed".into(),
            "9".into(),
            "--split".into(),
            "seen_0".into(),
            "--json".into(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let run = |extra: &[&str]| -> Value {
        let a = args(extra);
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        serde_json::from_str(&ok(&astra(&refs))).unwrap()
    };
    let whole = run(&[]);
    // Every motion runs through the Controller, and the result says so.
    assert_eq!(whole["runner"], "controller");
    let s = &whole["splits"]["seen_0"];
    assert_eq!(s["episodes"], 2);
    let (lo, hi) = (
        s["ci95"][0].as_f64().unwrap(),
        s["ci95"][1].as_f64().unwrap(),
    );
    let rate = s["success_rate"].as_f64().unwrap();
    assert!(lo <= rate && rate <= hi);
    // The expert's decisions are timed too, one per decision; the expert is no model.
    let latency = &s["decision_latency"];
    assert_eq!(latency["decisions"], s["decision_steps"]);
    assert!(latency["p50_ms"].as_f64().unwrap() > 0.0);
    assert_eq!(whole["model"], Value::Null);
    let a = run(&["--shard", "0/2"]);
    let b = run(&["--shard", "1/2"]);
    assert_eq!(a["splits"]["seen_0"]["episodes"], 1);
    let (fa, fb) = (tmp("shard0.json"), tmp("shard1.json"));
    std::fs::write(&fa, a.to_string()).unwrap();
    std::fs::write(&fb, b.to_string()).unwrap();
    let merged: Value = serde_json::from_str(&ok(&astra(&[
        "eval",
        "--merge",
        fa.to_str().unwrap(),
        fb.to_str().unwrap(),
        "--json",
    ])))
    .unwrap();
    assert_eq!(merged["runner"], "controller", "the merge names the runner");
    // Every episode is counted once by its target's difficulty, and the merge keeps them.
    let levels = whole["overall"]["difficulty"].as_object().unwrap();
    let counted: u64 = levels
        .values()
        .map(|c| c["episodes"].as_u64().unwrap())
        .sum();
    assert_eq!(counted, whole["overall"]["episodes"].as_u64().unwrap());
    assert_eq!(
        merged["overall"]["difficulty"],
        whole["overall"]["difficulty"]
    );
    for key in [
        "episodes",
        "successes",
        "grasp_attempts",
        "regrasps",
        "decision_steps",
    ] {
        assert_eq!(
            merged["splits"]["seen_0"][key], whole["splits"]["seen_0"][key],
            "{key}"
        );
    }
    // The shards' decision-time histograms add up.
    let decisions = |v: &Value| {
        v["overall"]["decision_latency"]["decisions"]
            .as_u64()
            .unwrap()
    };
    assert_eq!(decisions(&merged), decisions(&a) + decisions(&b));
    assert_eq!(decisions(&merged), decisions(&whole));
    // Results measured with the open-loop runner (which this version no longer has), or from
    // before results named their runner, are refused.
    for runner in [Some("open-loop"), None] {
        let mut open = b.clone();
        match runner {
            Some(r) => open["runner"] = r.into(),
            None => {
                open.as_object_mut().unwrap().remove("runner");
            }
        }
        let fo = tmp("shard1-open.json");
        std::fs::write(&fo, open.to_string()).unwrap();
        let out = astra(&[
            "eval",
            "--merge",
            fa.to_str().unwrap(),
            fo.to_str().unwrap(),
        ]);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("measured with the open-loop runner"), "{err}");
    }
    // The same shard twice is refused.
    let out = astra(&[
        "eval",
        "--merge",
        fa.to_str().unwrap(),
        fa.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("given twice"));
}

/// With a split and no task, `run` draws the task among the split's tasks (it used to draw
/// among the suite's and fail when the draw fell outside the split).
#[test]
fn run_with_a_split_draws_among_its_tasks() {
    let out = astra(&[
        "run",
        &suite("eval.toml"),
        "--split",
        "unseen_shape",
        "--seed",
        "0",
        "--policy",
        "expert",
        "--json",
    ]);
    let v: Value = serde_json::from_str(&ok(&out)).unwrap();
    assert_eq!(v["split"], "unseen_shape");
    let shapes = [
        "green_can_into_blue_bin",
        "yellow_lemon_into_gray_box",
        "gray_spatula_onto_white_plate",
        "blue_bottle_into_blue_bin",
    ];
    assert!(
        shapes.contains(&v["task"].as_str().unwrap()),
        "{}",
        v["task"]
    );
}

#[test]
fn bad_inputs_exit_nonzero_with_a_reason() {
    for (args, needle) in [
        (vec!["run", "/no/such/suite.toml"], "/no/such/suite.toml"),
        (
            vec!["run", &suite("train.toml"), "--task", "juggle"],
            "no task \"juggle\"",
        ),
        (
            vec!["eval", &suite("eval.toml"), "--split", "nope"],
            "no split \"nope\"",
        ),
        (
            vec!["run", &suite("eval.toml"), "--split", "nope"],
            "no split \"nope\" (splits: seen_0, seen_2_4,",
        ),
        (
            vec![
                "run",
                &suite("eval.toml"),
                "--split",
                "seen_0",
                "--task",
                "green_can_into_blue_bin",
            ],
            "split \"seen_0\" does not run task \"green_can_into_blue_bin\" (group unseen_shape)",
        ),
        (
            vec!["eval", &suite("eval.toml"), "--shard", "3/2"],
            "need 0 <= I < N",
        ),
    ] {
        let out = astra(&args);
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// The same seed gives byte-identical datasets, and two shards together are the whole.
#[test]
fn generate_is_byte_identical_and_shards_merge() {
    let generate = |out: &std::path::Path, extra: &[&str]| {
        let mut a = vec![
            "generate",
            "--suite",
            "",
            "--episodes",
            "2",
            "--seed",
            "4",
            "--grasp-noise",
            "0.01",
            "--out",
            out.to_str().unwrap(),
        ];
        let s = suite("train.toml");
        a[2] = &s;
        a.extend_from_slice(extra);
        ok(&astra(&a));
    };
    let (a, b, c) = (tmp("ds_a"), tmp("ds_b"), tmp("ds_c"));
    generate(&a, &[]);
    generate(&b, &[]);
    generate(&c, &["--shard", "0/2"]);
    generate(&c, &["--shard", "1/2"]);
    for f in [
        "dataset.json",
        "vocab.txt",
        "episodes/000000.json",
        "episodes/000001.json",
    ] {
        let x = std::fs::read(a.join(f)).unwrap();
        assert_eq!(x, std::fs::read(b.join(f)).unwrap(), "{f}");
        assert_eq!(x, std::fs::read(c.join(f)).unwrap(), "{f} (sharded)");
    }
    let header: Value =
        serde_json::from_slice(&std::fs::read(a.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(header["format"], "astra-demos-v1");
    let ep: Value =
        serde_json::from_slice(&std::fs::read(a.join("episodes/000001.json")).unwrap()).unwrap();
    let steps = ep["steps"].as_array().unwrap();
    assert!(!steps.is_empty());
    let features = header["object_features"].as_array().unwrap().len();
    for s in steps {
        assert_eq!(s["action"].as_array().unwrap().len(), 7);
        assert!(
            s["objects"]
                .as_array()
                .unwrap()
                .iter()
                .all(|o| o.as_array().unwrap().len() == features)
        );
        assert_eq!(
            s["proprio"].as_array().unwrap().len(),
            header["proprio_features"].as_array().unwrap().len()
        );
    }
    assert!(!ep["prompt_tokens"].as_array().unwrap().is_empty());
    let s0: Value =
        serde_json::from_slice(&std::fs::read(c.join("summary-0-of-2.json")).unwrap()).unwrap();
    assert_eq!(s0["indices"], serde_json::json!([0]));
}

/// `--label expert` writes astra-demos-v2 with the expert's clean label and the actor on every
/// step; `--resume` keeps finished episodes (a deleted one is regenerated byte for byte) and
/// refuses a folder another command wrote.
#[test]
fn labelled_generation_resumes_and_refuses_another_commands_folder() {
    let s = suite("train.toml");
    let out = tmp("ds_labelled");
    let _ = std::fs::remove_dir_all(&out);
    // `generate` of 2 labelled episodes with seed `seed` into `out`, plus `extra`.
    let generate = |seed: &str, extra: &[&str]| {
        let mut a = vec![
            "generate",
            "--suite",
            &s,
            "--episodes",
            "2",
            "--seed",
            seed,
            "--label",
            "expert",
            "--grasp-noise",
            "0.02",
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        astra(&a)
    };
    let args = |extra: &[&str]| ok(&generate("5", extra));
    args(&[]);
    let header: Value =
        serde_json::from_slice(&std::fs::read(out.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(header["format"], "astra-demos-v2");
    assert_eq!(header["labels"], "expert");
    let first = std::fs::read(out.join("episodes/000001.json")).unwrap();
    let ep: Value = serde_json::from_slice(&first).unwrap();
    let mut differ = 0;
    for st in ep["steps"].as_array().unwrap() {
        assert_eq!(st["label"].as_array().unwrap().len(), 7);
        assert_eq!(st["actor"], "expert");
        differ += usize::from(st["label"] != st["action"]);
    }
    assert!(
        differ > 0,
        "2 cm of grasp noise changed no executed keypose"
    );
    // Resume: the kept episode is untouched, the removed one comes back the same.
    std::fs::remove_file(out.join("episodes/000001.json")).unwrap();
    args(&["--resume"]);
    assert_eq!(
        std::fs::read(out.join("episodes/000001.json")).unwrap(),
        first
    );
    // Another seed into the same folder is refused, naming the field.
    let other = generate("6", &["--resume"]);
    assert!(!other.status.success());
    assert!(String::from_utf8_lossy(&other.stderr).contains("seed"));
    // A folder of an older layout (11 object features, before `grasp_yaw`) is refused too.
    let mut old = header.clone();
    old["object_features"].as_array_mut().unwrap().truncate(11);
    std::fs::write(out.join("dataset.json"), old.to_string()).unwrap();
    let older = generate("5", &["--resume"]);
    assert!(!older.status.success());
    assert!(String::from_utf8_lossy(&older.stderr).contains("object_features"));
    // So is one generated open loop (named, or from before dataset.json named its runner).
    assert_eq!(header["runner"], "controller");
    for runner in [Some("open-loop"), None] {
        let mut open = header.clone();
        match runner {
            Some(r) => open["runner"] = r.into(),
            None => {
                open.as_object_mut().unwrap().remove("runner");
            }
        }
        std::fs::write(out.join("dataset.json"), open.to_string()).unwrap();
        let refused = generate("5", &["--resume"]);
        assert!(!refused.status.success());
        let err = String::from_utf8_lossy(&refused.stderr);
        assert!(err.contains("runner = \"open-loop\""), "{err}");
    }
    // DAgger needs labels; beta must be a probability.
    for (a, needle) in [
        (
            vec![
                "generate",
                "--suite",
                &s,
                "--episodes",
                "1",
                "--out",
                "/tmp/x",
                "--policy",
                "astra",
            ],
            "--label expert",
        ),
        (
            vec![
                "generate",
                "--suite",
                &s,
                "--episodes",
                "1",
                "--out",
                "/tmp/x",
                "--label",
                "expert",
                "--beta",
                "2",
            ],
            "--beta",
        ),
    ] {
        let o = astra(&a);
        assert!(!o.status.success(), "{a:?}");
        assert!(String::from_utf8_lossy(&o.stderr).contains(needle), "{a:?}");
    }
}

/// `astra eval --json` counts failures by cause per split (every cause present, summing to
/// the failures) and how close the first grasps came; the table names them.
#[test]
fn eval_reports_the_failure_taxonomy() {
    let e = suite("eval.toml");
    // Two seen_0 episodes of the expert whose first grasp is forced beside the target.
    let eval = |extra: &[&str]| {
        let mut a = vec![
            "eval",
            &e,
            "--policy",
            "expert",
            "--episodes",
            "2",
            "--seed",
            "9",
            "--split",
            "seen_0",
            "--miss-first",
            "1",
        ];
        a.extend_from_slice(extra);
        ok(&astra(&a))
    };
    let v: Value = serde_json::from_str(&eval(&["--json"])).unwrap();
    let s = &v["splits"]["seen_0"];
    let failures: u64 = s["failures"]
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    assert_eq!(
        failures,
        s["episodes"].as_u64().unwrap() - s["successes"].as_u64().unwrap()
    );
    assert_eq!(s["failures"].as_object().unwrap().len(), 10);
    // Every episode closed its hand; the forced misses are centimetres off.
    assert_eq!(s["first_grasp"]["episodes"], 2);
    assert!(s["first_grasp"]["mean_error_m"].as_f64().unwrap() > 0.02);
    assert_eq!(s["first_grasp"]["within_1cm"], 0);
    assert_eq!(s["first_grasp"]["posed"], 2);
    let text = eval(&[]);
    assert!(text.contains("failures by cause"), "{text}");
    assert!(text.contains("1st grasp mm"), "{text}");
    // Merged results written before the height and yaw columns show "-" there, not 0 %; those
    // written before `posed` count every first grasp as measured.
    let seen_0_row = |json: &Value| {
        let file = tmp("taxonomy-old.json");
        std::fs::write(&file, json.to_string()).unwrap();
        let text = ok(&astra(&["eval", "--merge", file.to_str().unwrap()]));
        let table = text.split("failures by cause").nth(1).unwrap().to_string();
        let row = table
            .lines()
            .find(|l| l.starts_with("seen_0"))
            .unwrap()
            .to_string();
        row.split_whitespace()
            .map(str::to_string)
            .collect::<Vec<_>>()
    };
    let now = seen_0_row(&v);
    let strip = |v: &Value, keys: &[&str]| {
        let mut v = v.clone();
        for path in [["splits", "seen_0"], ["overall", ""]] {
            let mut at = &mut v[path[0]];
            if !path[1].is_empty() {
                at = &mut at[path[1]];
            }
            let o = at["first_grasp"].as_object_mut().unwrap();
            for k in keys {
                o.remove(*k);
            }
        }
        v
    };
    let before_posed = strip(&v, &["posed"]);
    let before_columns = strip(
        &v,
        &[
            "posed",
            "height_within_1cm",
            "yaw_within_10deg",
            "yaw_error_sum_rad",
        ],
    );
    assert_eq!(seen_0_row(&before_posed), now);
    let old = seen_0_row(&before_columns);
    assert_eq!(&old[old.len() - 2..], ["-", "-"], "{old:?}");
    assert_ne!(&now[now.len() - 2..], ["-", "-"], "{now:?}");
}

/// Two threads burning CPU beside the test until dropped (a busy machine).
struct Load(
    std::sync::Arc<std::sync::atomic::AtomicBool>,
    Vec<std::thread::JoinHandle<()>>,
);

impl Load {
    fn start() -> Self {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let threads = (0..2)
            .map(|k| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = k as u64 + 1;
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                        std::hint::black_box(x);
                    }
                })
            })
            .collect();
        Self(stop, threads)
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.1.drain(..) {
            let _ = t.join();
        }
    }
}

/// The episode record without its wall-clock times.
fn without_wall_times(mut v: Value) -> Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("wall_time_s");
    }
    v
}

/// Same seed, same episode, however busy the machine: planning and IK budgets are counts
/// (tree nodes, attempts), not wall time, so `astra run --json` of a seeded episode with
/// regrasps and `astra generate` give identical records and byte-identical files with two
/// CPU-burning threads beside them.
#[test]
fn the_same_seed_gives_the_same_episode_on_a_busy_machine() {
    let run = || {
        let out = astra(&[
            "run",
            &suite("eval.toml"),
            "--policy",
            "expert",
            "--split",
            "seen_2_4",
            "--task",
            "green_banana_into_blue_bin",
            "--seed",
            "14348234124173436420",
            "--json",
        ]);
        without_wall_times(serde_json::from_str(&ok(&out)).unwrap())
    };
    let generate = |out: &std::path::Path| {
        ok(&astra(&[
            "generate",
            "--suite",
            &suite("train.toml"),
            "--episodes",
            "2",
            "--seed",
            "4",
            "--out",
            out.to_str().unwrap(),
        ]));
        std::fs::read(out.join("episodes/000001.json")).unwrap()
    };
    let (idle, idle_data) = (run(), generate(&tmp("busy-idle")));
    let load = Load::start();
    let (busy, busy_data) = (run(), generate(&tmp("busy-loaded")));
    drop(load);
    assert_eq!(idle, busy, "the record changed under load");
    assert!(idle["decision_steps"].as_u64().unwrap() >= 4);
    assert_eq!(idle_data, busy_data, "the dataset changed under load");
}

/// A `generate` killed with SIGKILL part-way, then started again with `--resume`, ends with
/// the same files as an uninterrupted run: episodes already written are kept (not redone: their
/// modification times do not change), no partial file is left to be read as a whole one, and
/// the rest is generated.
#[test]
fn a_killed_generate_resumes_to_the_same_dataset() {
    let s = suite("train.toml");
    let args = |out: &std::path::Path| -> Vec<String> {
        let out = out.to_str().unwrap();
        [
            "generate",
            "--suite",
            &s,
            "--episodes",
            "6",
            "--seed",
            "11",
            "--out",
            out,
        ]
        .iter()
        .map(|a| a.to_string())
        .collect()
    };
    let whole = tmp("killed-whole");
    ok(&astra(
        &args(&whole).iter().map(String::as_str).collect::<Vec<_>>(),
    ));

    let part = tmp("killed-part");
    let mut a = args(&part);
    let mut child = spawn_quiet(&a);
    // Kill it once the first episode is on disk (or after 60 s).
    let episodes = part.join("episodes");
    // The episode files written so far (temporary names are not `.json`).
    let written = || -> Vec<std::fs::DirEntry> {
        std::fs::read_dir(&episodes)
            .map(|d| {
                d.filter_map(Result::ok)
                    .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
                    .collect()
            })
            .unwrap_or_default()
    };
    let start = std::time::Instant::now();
    while start.elapsed().as_secs() < 60 {
        if !written().is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    let _ = child.wait();
    let kept: Vec<(std::path::PathBuf, std::time::SystemTime)> = written()
        .into_iter()
        .map(|e| (e.path(), e.metadata().unwrap().modified().unwrap()))
        .collect();
    assert!(
        !kept.is_empty() && kept.len() < 6,
        "{} episodes before the kill",
        kept.len()
    );
    // Whatever is there whole parses (a file is written to a temporary name and renamed).
    for (p, _) in &kept {
        let v: Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
        assert!(v["steps"].is_array(), "{}", p.display());
    }
    a.push("--resume".into());
    ok(&astra(&a.iter().map(String::as_str).collect::<Vec<_>>()));
    for (p, t) in &kept {
        assert_eq!(
            std::fs::metadata(p).unwrap().modified().unwrap(),
            *t,
            "{} was redone",
            p.display()
        );
    }
    for k in 0..6 {
        let f = format!("episodes/{k:06}.json");
        assert_eq!(
            std::fs::read(whole.join(&f)).unwrap(),
            std::fs::read(part.join(&f)).unwrap(),
            "{f}"
        );
    }
    for f in ["dataset.json", "summary-0-of-1.json"] {
        assert_eq!(
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(part.join(f)).unwrap(),
            "{f}"
        );
    }
}

/// `astra report` tables the committed results: every eval result a row, Markdown or JSON; a
/// folder that is not there is a named error.
#[test]
fn report_tables_the_committed_results() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/results");
    let md = ok(&astra(&["report", dir]));
    assert!(md.contains("| `astra-small-eval` |"), "{md}");
    assert!(
        md.contains("| row | seen_0 | seen_2_4 | seen_6_8 |"),
        "{md}"
    );
    let v: Value = serde_json::from_str(&ok(&astra(&["report", dir, "--json"]))).unwrap();
    let rows = v["rows"].as_array().unwrap();
    let shipped = rows
        .iter()
        .find(|r| r["name"] == "astra-small-eval")
        .unwrap();
    let file: Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{dir}/astra-small-eval.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        shipped["overall"]["successes"],
        file["overall"]["successes"]
    );
    let png = tmp("report.png");
    ok(&astra(&["report", dir, "--png", png.to_str().unwrap()]));
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    let out = astra(&["report", "/no/such/results"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read /no/such/results"));
}

/// `--render-failures DIR`: a GIF per failed episode, annotated, and a page that shows them
/// with their causes and the command that replays each; the replay ends as the evaluated
/// episode did.
#[test]
fn eval_renders_its_failures_into_a_gallery() {
    let e = suite("eval.toml");
    let dir = std::env::temp_dir().join(format!("astra-gallery-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Every grasp of the expert forced beside the target: each episode fails.
    let out = ok(&astra(&[
        "eval",
        &e,
        "--policy",
        "expert",
        "--episodes",
        "1",
        "--seed",
        "9",
        "--split",
        "seen_0",
        "--miss-first",
        "20",
        "--json",
        "--render-failures",
        dir.to_str().unwrap(),
    ]));
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["overall"]["successes"], 0);
    let gifs: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|f| f.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".gif"))
        .collect();
    assert_eq!(gifs.len(), 1, "{gifs:?}");
    assert!(gifs[0].starts_with("seen_0-"), "{}", gifs[0]);
    let html = std::fs::read_to_string(dir.join("index.html")).unwrap();
    assert!(
        html.contains(&format!("<img src=\"{}\"", gifs[0])),
        "{html}"
    );
    assert!(html.contains("FAILURE: "), "{html}");
    assert!(html.contains("--miss-first 20"), "{html}");
    assert!(!html.contains("replay differs"), "{html}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn refs(a: &[String]) -> Vec<&str> {
    a.iter().map(String::as_str).collect()
}

/// The wall-clock fields of a result dropped, everywhere in it.
fn without_wall_time(v: &mut Value) {
    match v {
        Value::Object(m) => {
            m.remove("wall_time_s");
            // The decision times: wall-clock too (their count stays, as `decision_steps`).
            m.remove("decision_latency");
            m.values_mut().for_each(without_wall_time);
        }
        Value::Array(a) => a.iter_mut().for_each(without_wall_time),
        _ => {}
    }
}

/// `astra eval --journal` killed with SIGKILL part-way, then started again with the same
/// arguments: the episodes the journal holds are not run again, and the result (and the
/// `--failures` file) equal an uninterrupted run's (issue 18, part 3). A journal of another
/// run is refused by name, and a torn last line is dropped.
#[test]
fn a_killed_eval_resumes_from_its_journal() {
    let failures = |name: &str| tmp(&format!("journal-{name}-failures.jsonl"));
    let args = |journal: Option<&std::path::Path>, name: &str| -> Vec<String> {
        let mut a: Vec<String> = [
            "eval",
            &suite("eval.toml"),
            "--policy",
            "expert",
            "--episodes",
            "4",
            "--seed",
            "21",
            "--split",
            "seen_0",
            "--split",
            "unseen_color",
            "--grasp-noise",
            "0.03",
            "--json",
            "--failures",
            failures(name).to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        if let Some(j) = journal {
            a.extend(["--journal".to_string(), j.display().to_string()]);
        }
        a
    };
    let mut whole: Value = serde_json::from_str(&ok(&astra(&refs(&args(None, "whole"))))).unwrap();
    without_wall_time(&mut whole);

    let journal = tmp("eval-journal.jsonl");
    let _ = std::fs::remove_file(&journal);
    let a = args(Some(&journal), "part");
    let mut child = spawn_quiet(&a);
    let lines = || {
        std::fs::read_to_string(&journal)
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    let start = std::time::Instant::now();
    // The header and at least two episodes.
    while lines() < 3 && start.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    let _ = child.wait();
    let kept = std::fs::read_to_string(&journal).unwrap();
    let n = kept.lines().count();
    assert!((3..9).contains(&n), "{n} journal lines at the kill");
    // A torn last line (a kill half-way through a write) is dropped, not read.
    let whole_lines: String = kept.lines().map(|l| format!("{l}\n")).collect();
    std::fs::write(
        &journal,
        format!("{whole_lines}{{\"split\": \"seen_0\", \"ind"),
    )
    .unwrap();
    let mut resumed: Value = serde_json::from_str(&ok(&astra(&refs(&a)))).unwrap();
    without_wall_time(&mut resumed);
    assert_eq!(resumed, whole, "the resumed evaluation differs");
    let after = std::fs::read_to_string(&journal).unwrap();
    assert!(
        after.starts_with(&whole_lines),
        "the journal's episodes were rewritten"
    );
    // One line per episode: none run twice.
    assert_eq!(after.lines().count(), 1 + 2 * 4);
    let failed = std::fs::read_to_string(failures("whole")).unwrap();
    assert!(
        !failed.is_empty(),
        "no episode failed: the journal's failure lines are not tested"
    );
    assert_eq!(std::fs::read_to_string(failures("part")).unwrap(), failed);
    // Run again: nothing left to run, the same result.
    let mut again: Value = serde_json::from_str(&ok(&astra(&refs(&a)))).unwrap();
    without_wall_time(&mut again);
    assert_eq!(again, whole);
    assert_eq!(std::fs::read_to_string(&journal).unwrap(), after);
    // Another run's journal is refused, by name.
    let mut other = a.clone();
    let seed = other.iter().position(|x| x == "21").unwrap();
    other[seed] = "22".into();
    let out = astra(&refs(&other));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("eval-journal.jsonl") && err.contains("journal of another run"),
        "{err}"
    );
}
