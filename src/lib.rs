//! # Astra-MPC
//!
//! A model-predictive hybrid controller for robot manipulation: a learned transformer policy
//! (Astra) predicts discrete 6D end-effector keyposes, and an optimisation layer turns them into
//! smooth, feasible joint trajectories for a Franka Panda.
//!
//! This crate is the facade over the workspace crates; each is re-exported under a short name:
//!
//! - [`robots`]: robot descriptions (URDF + sidecar), kinematic trees, limits, collision
//!   geometry, forward kinematics and Jacobians.
//! - [`control`]: the optimisation layer: scenes, collision checking, pose and differential
//!   IK, jerk-limited trajectories, motion planning and the tracking controller.
//! - `scenarios` (feature `physics`): the object catalogue, pick-and-place task suites with seen/unseen splits,
//!   prompts and their tokenizer, and the discrete keypose action space.
//! - `policy` (feature `policy`, on by default): the Astra transformer policy in burn:
//!   trajectory attention, action queries, contrastive dynamics learning, training and
//!   KV-cached inference.
//! - [`dataset`]: the demonstration dataset format (`astra-demos-v1`/`-v2`) as types, what
//!   `astra generate` writes and `astra train` reads.
//! - `physics` (feature `physics`, on by default): the rapier3d simulation of the robot and
//!   its scene. Planning alone needs neither it nor its dependencies:
//!   `astra-mpc = { default-features = false }`.
//!
//! ```
//! use astra_mpc::robots::{frame_pose, KinematicsData};
//!
//! let panda = astra_mpc::robots::panda();
//! let mut data = KinematicsData::new(&panda);
//! let q = panda.parse_configuration("ready")?;
//! let x_wt = frame_pose(&panda, &mut data, &q, panda.tcp().unwrap())?;
//! assert!((x_wt.translation.vector.x - 0.3068906).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub use astra_control as control;
pub use astra_dataset as dataset;
#[cfg(feature = "lerobot")]
pub use astra_lerobot as lerobot;
#[cfg(feature = "physics")]
pub use astra_physics as physics;
#[cfg(feature = "policy")]
pub use astra_policy as policy;
pub use astra_robots as robots;
#[cfg(feature = "physics")]
pub use astra_scenarios as scenarios;
