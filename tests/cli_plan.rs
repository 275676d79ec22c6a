//! `astra plan` and `astra check-trajectory` as a user runs them.

mod common;
use common::*;

use serde_json::Value;

#[test]
fn plan_json_is_sampled_every_dt_and_ends_at_rest() {
    let out = astra(&[
        "plan",
        "--scene",
        &scene("tabletop.toml"),
        "--start",
        "ready",
        "--goal-q",
        "0.8,-0.5,0,-2.2,0,1.8,0.785",
        "--dt",
        "0.002",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["joint_names"].as_array().unwrap().len(), 8);
    let duration = v["duration"].as_f64().unwrap();
    assert!(v["plan_time_s"].as_f64().unwrap() > 0.0);
    let samples = v["samples"].as_array().unwrap();
    assert_eq!(samples[0]["t"].as_f64().unwrap(), 0.0);
    for (k, s) in samples.iter().enumerate().take(samples.len() - 1) {
        assert!((s["t"].as_f64().unwrap() - 0.002 * k as f64).abs() < 1e-12);
    }
    let last = samples.last().unwrap();
    assert_eq!(last["t"].as_f64().unwrap(), duration);
    for key in ["qd", "qdd"] {
        assert!(
            last[key]
                .as_array()
                .unwrap()
                .iter()
                .all(|x| x.as_f64().unwrap().abs() < 1e-8)
        );
    }
    let q_end: Vec<f64> = last["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!((q_end[0] - 0.8).abs() < 1e-8 && (q_end[3] + 2.2).abs() < 1e-8);
}

#[test]
fn planned_files_check_clean_and_tampered_ones_do_not() {
    let file = tmp("plan.json");
    let out = astra(&[
        "plan",
        "--scene",
        &scene("shelf.toml"),
        "--goal-pose",
        // Under the shelf board, the tool pointing forwards: RRT-Connect around the board.
        "0.5,0,0.15,0,0.7071068,0,0.7071068",
        "--out",
        file.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ok = astra(&[
        "check-trajectory",
        file.to_str().unwrap(),
        "--scene",
        &scene("shelf.toml"),
        "--json",
    ]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stdout)
    );
    let report: Value = serde_json::from_slice(&ok.stdout).unwrap();
    assert_eq!(report["ok"], true);
    // Tamper: double every velocity of one sample, and move another into the table.
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let n = v["samples"].as_array().unwrap().len();
    let mid = n / 2;
    for x in v["samples"][mid]["qd"].as_array_mut().unwrap() {
        *x = Value::from(x.as_f64().unwrap() * 2.0 + 3.0);
    }
    v["samples"][mid + 1]["q"] = serde_json::json!([0.0, 1.2, 0.0, -1.0, 0.0, 1.5, 0.78, 0.0]);
    let bad = tmp("bad.json");
    std::fs::write(&bad, serde_json::to_string(&v).unwrap()).unwrap();
    let out = astra(&[
        "check-trajectory",
        bad.to_str().unwrap(),
        "--scene",
        &scene("tabletop.toml"),
        "--json",
    ]);
    assert!(!out.status.success());
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["ok"], false);
    let kinds: Vec<&str> = report["problems"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["kind"].as_str().unwrap())
        .collect();
    assert!(kinds.contains(&"velocity"), "{kinds:?}");
    assert!(kinds.contains(&"collision"), "{kinds:?}");
    // A malformed file: a clear error naming it.
    std::fs::write(&bad, "{\"samples\": 3}").unwrap();
    let out = astra(&[
        "check-trajectory",
        bad.to_str().unwrap(),
        "--scene",
        &scene("tabletop.toml"),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.json"));
}

#[test]
fn infeasible_goals_exit_nonzero_with_the_reason() {
    let out = astra(&[
        "plan",
        "--scene",
        &scene("tabletop.toml"),
        "--goal-pose",
        "2.5,0,0.3,1,0,0,0",
        "--json",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("reach"));
    let out = astra(&[
        "plan",
        "--scene",
        &scene("tabletop.toml"),
        "--goal-q",
        "0,1.2,0,-1.0,0,1.5,0.78",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("in collision"));
    // An existing output file is left alone when planning fails.
    let file = tmp("keep.json");
    std::fs::write(&file, "precious").unwrap();
    let out = astra(&[
        "plan",
        "--scene",
        &scene("tabletop.toml"),
        "--goal-q",
        "0,1.2,0,-1.0,0,1.5,0.78",
        "--out",
        file.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "precious");
}
