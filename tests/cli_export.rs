//! `astra export lerobot` end to end: a generated (labelled) dataset becomes a LeRobot v3.0
//! folder whose counts are the source's; an existing folder and a non-dataset are refused
//! with one line naming them. (The frame-by-frame checks: lerobot/tests/export.rs; LeRobot
//! itself: scripts/check_lerobot.py.)
#![cfg(feature = "lerobot")]

mod common;

use common::*;
use serde_json::Value;

#[test]
fn a_generated_dataset_exports_with_the_sources_counts_and_bad_input_is_refused() {
    let suite = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/suites/train.toml")
        .to_string_lossy()
        .into_owned();
    let (ds, out) = (tmp("export_ds"), tmp("export_out"));
    let _ = std::fs::remove_dir_all(&ds);
    let _ = std::fs::remove_dir_all(&out);
    let (d, o) = (ds.to_str().unwrap(), out.to_str().unwrap());
    ok(&astra(&[
        "generate",
        "--suite",
        &suite,
        "--episodes",
        "2",
        "--seed",
        "9",
        "--label",
        "expert",
        "--out",
        d,
    ]));
    let s: Value = serde_json::from_str(&ok(&astra(&[
        "export", "lerobot", d, o, "--fps", "2", "--json",
    ])))
    .unwrap();
    let mut frames = 0;
    for e in ["000000", "000001"] {
        let ep: Value =
            serde_json::from_slice(&std::fs::read(ds.join(format!("episodes/{e}.json"))).unwrap())
                .unwrap();
        frames += ep["steps"].as_array().unwrap().len();
    }
    assert_eq!(s["frames"], frames);
    assert_eq!(s["episodes"], 2);
    assert_eq!(s["action"], "label");
    let info: Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["total_frames"], frames);
    assert_eq!(info["fps"], 2);
    for f in [
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // Again into the same folder: refused, one line naming it.
    let again = astra(&["export", "lerobot", d, o]);
    assert!(!again.status.success());
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(
        err.contains("export_out") && err.contains("exists"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // Not a dataset.
    let bad = astra(&["export", "lerobot", o, tmp("export_bad").to_str().unwrap()]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("dataset.json"), "{err}");
}
