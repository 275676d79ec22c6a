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

/// The example scenes folder.
pub fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/scenes")
}
