//! Helpers shared by the integration tests of astra-control (each test binary uses a subset).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use astra_robots::{KinematicsData, frame_pose};
use nalgebra::IsometryMatrix3;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// A proptest configuration with a fixed seed and no failure files.
pub fn config(cases: u32, seed: u64) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        ..Config::default()
    }
}

/// Random Panda configurations within the joint limits.
pub fn q_strategy() -> impl Strategy<Value = Vec<f64>> {
    let panda = astra_robots::panda();
    let (lo, hi) = panda.position_limits();
    (0..panda.nq()).map(|i| lo[i]..=hi[i]).collect::<Vec<_>>()
}

/// The Panda's `ready` configuration.
pub fn ready() -> Vec<f64> {
    astra_robots::panda()
        .configuration("ready")
        .expect("the Panda has `ready`")
        .to_vec()
}

/// The TCP pose at `q`.
pub fn tcp_pose(q: &[f64]) -> IsometryMatrix3<f64> {
    let panda = astra_robots::panda();
    let mut kin = KinematicsData::new(&panda);
    frame_pose(
        &panda,
        &mut kin,
        q,
        panda.tcp().expect("the Panda has a TCP"),
    )
    .expect("valid q")
}

/// `scenarios/scenes/wall.toml` and its two configurations on either side of the wall.
pub fn wall_scene() -> (astra_control::Scene, Vec<f64>, Vec<f64>) {
    let scene = astra_control::Scene::from_file(scenes_dir().join("wall.toml")).expect("wall.toml");
    let mut a = ready();
    a[0] = 0.6;
    a[1] = 0.5;
    a[3] = -1.8;
    a[5] = 2.3;
    let mut b = a.clone();
    b[0] = -0.6;
    (scene, a, b)
}

/// The example scenes folder.
pub fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes")
}
