//! `astra policy mask`, `astra policy info` and `astra train` as a user runs them.

use std::path::PathBuf;
use std::process::Command;

fn astra(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_astra"))
        .args(args)
        .output()
        .expect("run astra")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("astra-cli-policy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn config(name: &str) -> String {
    format!("{}/policy/configs/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn mask_json_lists_tokens_and_both_matrices() {
    let out = astra(&[
        "policy",
        "mask",
        "--prompt-len",
        "3",
        "--state-len",
        "2",
        "--action-len",
        "2",
        "--steps",
        "2",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let tokens = v["tokens"].as_array().unwrap();
    assert_eq!(tokens.len(), 3 + 2 * (2 + 2 + 2));
    assert_eq!(tokens[0]["kind"], "prompt");
    assert!(tokens[0]["step"].is_null());
    assert_eq!(tokens[5]["kind"], "query");
    assert_eq!(tokens[5]["step"], 0);
    let dec = v["decoding"].as_array().unwrap();
    let enc = v["encoding"].as_array().unwrap();
    assert_eq!(dec.len(), 15);
    assert_eq!(enc.len(), 11);
    // L(L-1)/2 + T(M(M-1)/2 + N(N-1)/2) = 3 + 2 * (1 + 1).
    assert_eq!(v["extra_entries"], 7);
    // No token other than a query reads a query column (5, 6).
    for (i, row) in dec.iter().enumerate() {
        let kind = tokens[i]["kind"].as_str().unwrap();
        for j in [5, 6] {
            if kind != "query" {
                assert_eq!(row[j], 0, "row {i} reads query {j}");
            }
        }
    }
    let causal = astra(&[
        "policy",
        "mask",
        "--prompt-len",
        "3",
        "--state-len",
        "2",
        "--action-len",
        "2",
        "--steps",
        "2",
        "--json",
        "--causal",
    ]);
    let c: serde_json::Value = serde_json::from_slice(&causal.stdout).unwrap();
    let ones = |m: &serde_json::Value| -> u64 {
        m.as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap())
            .map(|x| x.as_u64().unwrap())
            .sum()
    };
    assert_eq!(ones(&v["encoding"]) - ones(&c["encoding"]), 7);
}

#[test]
fn mask_png_and_bad_layouts() {
    let dir = tmp("mask");
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("mask.png");
    let out = astra(&[
        "policy",
        "mask",
        "--prompt-len",
        "4",
        "--state-len",
        "3",
        "--action-len",
        "7",
        "--steps",
        "3",
        "--png",
        png.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let info = dec.read_info().unwrap().info().clone();
    assert!(info.width > info.height && info.height > 50);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("decoding matrix") && text.contains("q7_3"),
        "{text}"
    );
    let bad = astra(&[
        "policy",
        "mask",
        "--prompt-len",
        "0",
        "--state-len",
        "3",
        "--action-len",
        "7",
        "--steps",
        "3",
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--prompt-len"));
}

#[test]
fn info_counts_the_paper_sizes() {
    for (file, lo, hi) in [
        ("astra-19m.toml", 18.5e6, 20.5e6),
        ("astra-38m.toml", 37.5e6, 39.5e6),
    ] {
        let out = astra(&["policy", "info", "--config", &config(file), "--json"]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let p = v["parameters"].as_f64().unwrap();
        assert!(p > lo && p < hi, "{file}: {p} parameters");
    }
}

#[test]
fn train_writes_checkpoints_resumes_and_reports_bad_input() {
    let dir = tmp("train");
    let cfg = config("tiny.toml");
    let out = astra(&[
        "train",
        "--config",
        &cfg,
        "--synthetic",
        "24",
        "--out",
        dir.to_str().unwrap(),
        "--epochs",
        "3",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["epochs"].as_array().unwrap().len(), 3);
    assert_eq!(v["val_trajectories"], 2);
    for f in [
        "last/model.safetensors",
        "last/config.json",
        "last/optimizer.bpk",
        "best/config.json",
        "metrics.jsonl",
        "curves.png",
    ] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    // Resume to 5 epochs: two more.
    let out = astra(&[
        "train",
        "--config",
        &cfg,
        "--synthetic",
        "24",
        "--out",
        dir.to_str().unwrap(),
        "--epochs",
        "5",
        "--resume",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let epochs: Vec<u64> = v["epochs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["epoch"].as_u64().unwrap())
        .collect();
    assert_eq!(epochs, vec![3, 4]);
    // A truncated checkpoint is named, nothing panics.
    let w = dir.join("last/model.safetensors");
    let bytes = std::fs::read(&w).unwrap();
    std::fs::write(&w, &bytes[..100]).unwrap();
    let out = astra(&[
        "train",
        "--config",
        &cfg,
        "--synthetic",
        "24",
        "--out",
        dir.to_str().unwrap(),
        "--epochs",
        "6",
        "--resume",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("model.safetensors") && !err.contains("panicked"),
        "{err}"
    );
    // A malformed configuration names the field.
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[model]\nlayers = 2\nheads = 3\nwidth = 32\nvocab_size = 8\nobject_features = 4\nproprio_features = 2\naction_bins = [4]\n").unwrap();
    let out = astra(&[
        "train",
        "--config",
        bad.to_str().unwrap(),
        "--synthetic",
        "4",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("heads"));
    // A missing dataset.
    let out = astra(&[
        "train",
        "--config",
        &cfg,
        "--data",
        "/nonexistent/dir",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("dataset.json"));
    // A device this build lacks, or no device at all, is named before anything is written.
    let fresh = dir.join("never");
    for (device, says) in [
        ("wgpu:0", "wgpu"),
        ("tpu", "unknown device"),
        ("wgpu:x", "index"),
    ] {
        if device == "wgpu:0" && cfg!(feature = "wgpu") {
            continue;
        }
        let out = astra(&[
            "train",
            "--config",
            &cfg,
            "--synthetic",
            "4",
            "--out",
            fresh.to_str().unwrap(),
            "--device",
            device,
        ]);
        assert!(!out.status.success(), "{device}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(says) && !err.contains("panicked"),
            "{device}: {err}"
        );
        assert!(!fresh.exists(), "{device}: wrote {}", fresh.display());
    }
}

#[test]
fn run_with_a_trained_checkpoint() {
    let dir = tmp("run");
    std::fs::create_dir_all(&dir).unwrap();
    // The shipped 19M layout (the dataset's features and bins) at a test size.
    let text = std::fs::read_to_string(config("astra-19m.toml"))
        .unwrap()
        .replace("layers = 6", "layers = 1")
        .replace("heads = 8", "heads = 2")
        .replace("width = 512", "width = 32")
        .replace("cdl_dim = 128", "cdl_dim = 8");
    let cfg = dir.join("small.toml");
    std::fs::write(&cfg, text).unwrap();
    let out_dir = dir.join("out");
    let out = astra(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--synthetic",
        "8",
        "--vocab",
        &format!("{}/scenarios/vocab.txt", env!("CARGO_MANIFEST_DIR")),
        "--epochs",
        "1",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let suite = format!("{}/scenarios/suites/train.toml", env!("CARGO_MANIFEST_DIR"));
    let ckpt = out_dir.join("best");
    let out = astra(&[
        "run",
        &suite,
        "--policy",
        "astra",
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--seed",
        "2",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["policy"], "astra");
    assert!(v["decision_steps"].as_u64().unwrap() >= 1);
    // `eval --failures` lists every failed episode, and each line replays with `run`.
    let eval_suite = format!("{}/scenarios/suites/eval.toml", env!("CARGO_MANIFEST_DIR"));
    let failures = dir.join("failures.jsonl");
    let out = astra(&[
        "eval",
        &eval_suite,
        "--policy",
        "astra",
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--episodes",
        "1",
        "--split",
        "seen_0",
        "--failures",
        failures.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let split = &e["splits"]["seen_0"];
    // The result names the architecture as the checkpoint's configuration does, and times
    // every decision.
    let trained: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ckpt.join("config.json")).unwrap()).unwrap();
    for k in ["layers", "width", "attention", "decoding"] {
        assert_eq!(e["model"][k], trained["model"][k], "{k}");
    }
    let passes = if trained["model"]["decoding"] == "queries" {
        1
    } else {
        trained["model"]["action_bins"].as_array().unwrap().len()
    };
    assert_eq!(e["model"]["passes_per_decision"], passes);
    assert!(e["model"]["parameters"].as_u64().unwrap() > 0);
    let latency = &split["decision_latency"];
    assert_eq!(latency["decisions"], split["decision_steps"]);
    let (p50, p95) = (
        latency["p50_ms"].as_f64().unwrap(),
        latency["p95_ms"].as_f64().unwrap(),
    );
    assert!(0.0 < p50 && p50 <= p95 && p95 <= 1e3 * latency["max_s"].as_f64().unwrap());
    let failed = split["episodes"].as_u64().unwrap() - split["successes"].as_u64().unwrap();
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&failures)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len() as u64, failed);
    for f in &lines {
        assert_eq!(f["split"], "seen_0");
        assert!(f["failure"].is_string(), "{f}");
        let replay = astra(&[
            "run",
            &eval_suite,
            "--policy",
            "astra",
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--split",
            "seen_0",
            "--task",
            f["task"].as_str().unwrap(),
            "--seed",
            &f["seed"].to_string(),
            "--json",
        ]);
        let r: serde_json::Value = serde_json::from_slice(&replay.stdout).unwrap();
        assert_eq!(r["success"], false);
        assert_eq!(r["decision_steps"], f["decision_steps"], "{f}");
        // `grasped_near`: per grasp (a close reached after the hand was open; the record's
        // own count of grasp attempts), the nearest object as the replay observed it.
        let mut open = true;
        let mut closes: Vec<&serde_json::Value> = Vec::new();
        for s in r["steps"].as_array().unwrap() {
            if s["outcome"] != "reached" {
                continue;
            }
            let close = s["action"]["gripper"] == "close";
            if close && open {
                closes.push(s);
            }
            open = !close;
        }
        let near = f["grasped_near"].as_array().unwrap();
        assert_eq!(near.len(), closes.len(), "{f}");
        assert_eq!(
            near.len() as u64,
            r["grasp_attempts"].as_u64().unwrap(),
            "{f}"
        );
        for (n, s) in near.iter().zip(&closes) {
            let p = &s["action"]["tcp"]["position"];
            let d = |o: &serde_json::Value| {
                let q = &o["position"];
                let dx = q[0].as_f64().unwrap() - p[0].as_f64().unwrap();
                let dy = q[1].as_f64().unwrap() - p[1].as_f64().unwrap();
                dx.hypot(dy)
            };
            let nearest = s["observation"]["objects"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|o| o["container"] == false)
                .min_by(|a, b| d(a).total_cmp(&d(b)))
                .unwrap();
            assert_eq!(n["object"], nearest["name"], "{f}");
            assert!((n["distance_m"].as_f64().unwrap() - d(nearest)).abs() < 1e-6);
        }
    }
    // The expert takes no checkpoint, and a checkpoint of another layout is refused.
    let out = astra(&[
        "run",
        &suite,
        "--policy",
        "expert",
        "--checkpoint",
        ckpt.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--checkpoint"));
    let tiny_dir = dir.join("tiny");
    let out = astra(&[
        "train",
        "--config",
        &config("tiny.toml"),
        "--synthetic",
        "4",
        "--vocab",
        &format!("{}/scenarios/vocab.txt", env!("CARGO_MANIFEST_DIR")),
        "--epochs",
        "1",
        "--out",
        tiny_dir.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let refused = || {
        let out = astra(&[
            "run",
            &suite,
            "--policy",
            "astra",
            "--checkpoint",
            tiny_dir.join("last").to_str().unwrap(),
        ]);
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    assert!(refused().contains("action bins"));
    // A checkpoint without its vocabulary is refused, not run with the suite's.
    std::fs::remove_file(tiny_dir.join("last").join("vocab.txt")).unwrap();
    let err = refused();
    assert!(
        err.contains("vocab.txt") && err.contains("trained with"),
        "{err}"
    );
}

/// With no policy named, `run` acts with the built-in checkpoint from any directory; `policy
/// info` names it with its recipe; `policy export` writes a half-precision copy that loads
/// and decides exactly like the built-in one (the built-in weights are f16 already).
#[test]
fn the_builtin_checkpoint_is_the_default_policy() {
    let suite = format!("{}/scenarios/suites/train.toml", env!("CARGO_MANIFEST_DIR"));
    let dir = tmp("builtin");
    std::fs::create_dir_all(&dir).unwrap();
    let run = |extra: &[&str]| -> serde_json::Value {
        let mut a = vec!["run", &suite, "--seed", "1", "--json"];
        a.extend_from_slice(extra);
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_astra"))
            .args(&a)
            .current_dir(&dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let v = run(&[]);
    assert_eq!(v["policy"], "astra");
    let info = astra(&["policy", "info", "--json"]);
    assert!(info.status.success());
    let i: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(i["builtin"], "astra-small");
    assert!(
        i["card"]["recipe"]
            .as_str()
            .unwrap()
            .contains("policy/recipes/astra-small.sh")
    );
    // Export the shipped folder again (f16 of f16 is the same numbers) and run from the copy:
    // the same decisions, step for step.
    let shipped = format!(
        "{}/policy/checkpoints/astra-small",
        env!("CARGO_MANIFEST_DIR")
    );
    let copy = dir.join("copy");
    let out = astra(&[
        "policy",
        "export",
        "--checkpoint",
        &shipped,
        "--out",
        copy.to_str().unwrap(),
        "--f16",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The card names the checkpoint after its folder, or as --name says.
    let named = dir.join("named");
    let out = astra(&[
        "policy",
        "export",
        "--checkpoint",
        &shipped,
        "--out",
        named.to_str().unwrap(),
        "--recipe",
        "a test",
        "--name",
        "astra-small",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(named.join("card.json")).unwrap()).unwrap();
    assert_eq!(card["name"], "astra-small");
    assert_eq!(card["recipe"], "a test");
    let w = run(&["--checkpoint", copy.to_str().unwrap()]);
    let bins = |v: &serde_json::Value| -> Vec<serde_json::Value> {
        v["steps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["action"]["bins"].clone())
            .collect()
    };
    assert_eq!(bins(&v), bins(&w));
    // A checkpoint whose vocabulary lacks a word of the suite's is refused before the
    // episode starts, naming the word and both sizes.
    let vocab = std::fs::read_to_string(copy.join("vocab.txt")).unwrap();
    let last = vocab.lines().last().unwrap().to_string();
    let fewer: String = vocab
        .lines()
        .filter(|l| *l != last)
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(copy.join("vocab.txt"), fewer).unwrap();
    let out = astra(&["run", &suite, "--checkpoint", copy.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("lacks 1 word") && err.contains(&last), "{err}");
}

/// The card's evaluation commands say how each result was measured: a result run open loop
/// (or one from before results named their runner) names that runner and the commit that has
/// it, one run through the controller, the only runner now, names none.
#[test]
fn the_card_names_the_runner_a_result_was_measured_with() {
    let root = env!("CARGO_MANIFEST_DIR");
    let shipped = format!("{root}/policy/checkpoints/astra-small");
    let dir = tmp("card-runner");
    std::fs::create_dir_all(&dir).unwrap();
    let open_loop = format!("{root}/scenarios/results/astra-round5-eval-openloop.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&open_loop).unwrap()).unwrap();
    assert_eq!(v["runner"], "open-loop");
    v["runner"] = "controller".into();
    let controller = dir.join("controller.json");
    std::fs::write(&controller, v.to_string()).unwrap();
    v.as_object_mut().unwrap().remove("runner");
    let unnamed = dir.join("unnamed.json");
    std::fs::write(&unnamed, v.to_string()).unwrap();
    let out_dir = dir.join("out");
    let out = astra(&[
        "policy",
        "export",
        "--checkpoint",
        &shipped,
        "--out",
        out_dir.to_str().unwrap(),
        "--recipe",
        "a test",
        "--eval",
        &open_loop,
        "--eval",
        controller.to_str().unwrap(),
        "--eval",
        unnamed.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("card.json")).unwrap()).unwrap();
    let mut commands = vec![card["eval"]["command"].as_str().unwrap().to_string()];
    for e in card["more_evals"].as_array().into_iter().flatten() {
        commands.push(e["command"].as_str().unwrap().to_string());
    }
    assert_eq!(commands.len(), 3, "{card}");
    let old = " --runner open-loop (at commit 034f5f4, which has that runner)";
    assert!(commands[0].ends_with(old), "{}", commands[0]);
    assert!(!commands[1].contains("--runner"), "{}", commands[1]);
    assert!(commands[2].ends_with(old), "{}", commands[2]);
    assert_eq!(card["eval"]["runner"], "open-loop");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `astra train` killed with SIGKILL part-way, then started again with `--resume`: the weights
/// and the metrics equal an uninterrupted run's, and the checkpoint on disk was never partial
/// (issue 18, part 3).
#[test]
fn a_killed_train_resumes_to_the_same_weights() {
    let cfg = config("tiny.toml");
    let args = |out: &std::path::Path| -> Vec<String> {
        [
            "train",
            "--config",
            &cfg,
            "--synthetic",
            "400",
            "--epochs",
            "4",
            "--out",
            out.to_str().unwrap(),
        ]
        .iter()
        .map(|a| a.to_string())
        .collect()
    };
    let run = |a: &[String]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_astra"))
            .args(a)
            .output()
            .expect("run astra");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let whole = tmp("killed-train-whole");
    run(&args(&whole));

    let part = tmp("killed-train-part");
    let a = args(&part);
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_astra"))
        .args(&a)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start astra train");
    // Kill it a moment after its first checkpoint is on disk.
    let state = part.join("last/state.json");
    let start = std::time::Instant::now();
    while !state.is_file() && start.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    std::thread::sleep(std::time::Duration::from_millis(150));
    child.kill().expect("kill");
    let _ = child.wait();
    let saved: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&state).expect("state.json")).expect("whole JSON");
    let epoch = saved["epoch"].as_u64().expect("epoch");
    assert!((1..4).contains(&epoch), "killed after epoch {epoch}");
    // What is on disk is a whole checkpoint.
    if let Err(e) =
        astra_mpc::policy::checkpoint::load(&part.join("last"), &astra_mpc::policy::device())
    {
        panic!("the checkpoint left by the kill does not load: {e}");
    }
    let mut a = a;
    a.push("--resume".into());
    run(&a);
    for f in ["last/model.safetensors", "best/model.safetensors"] {
        let (a, b) = (tensors(&whole.join(f)), tensors(&part.join(f)));
        assert_eq!(a.len(), b.len(), "{f}");
        for (name, bytes) in &a {
            assert!(b.get(name) == Some(bytes), "{f}: tensor {name} differs");
        }
    }
    // The metrics without their wall-clock fields.
    let lines = |d: &std::path::Path| {
        std::fs::read_to_string(d.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                if let Some(o) = v.as_object_mut() {
                    o.remove("seconds");
                    o.remove("tokens_per_second");
                }
                v
            })
            .collect::<Vec<_>>()
    };
    let (a, b) = (lines(&whole), lines(&part));
    let first = a.iter().zip(&b).position(|(x, y)| x != y);
    assert!(
        a.len() == b.len() && first.is_none(),
        "metrics.jsonl: {} lines against {}, first difference at line {first:?}",
        a.len(),
        b.len()
    );
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&part);
}

/// The tensors of a safetensors file by name, as bytes (the header's key order may differ
/// between two writes of the same weights).
fn tensors(path: &std::path::Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    header
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| *k != "__metadata__")
        .map(|(k, v)| {
            let o = &v["data_offsets"];
            let (a, b) = (
                o[0].as_u64().unwrap() as usize,
                o[1].as_u64().unwrap() as usize,
            );
            (k.clone(), data[a..b].to_vec())
        })
        .collect()
}
