//! Helpers shared by the CLI integration tests (each test binary uses a subset).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `astra` with `args` and no standard input.
pub fn astra(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_astra"))
        .args(args)
        .output()
        .expect("astra runs")
}

/// The standard output of a run that must succeed (its standard error in the panic if not).
pub fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).expect("UTF-8 output")
}

/// The path of an example scene.
pub fn scene(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/scenes")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

/// A file name in this test run's temporary folder.
pub fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("astra-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temporary folder");
    dir.join(name)
}

/// Starts `astra` with `args` on one thread, its output discarded (a run to kill part-way).
pub fn spawn_quiet(args: &[String]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_astra"))
        .args(args)
        .env("RAYON_NUM_THREADS", "1")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start astra")
}
