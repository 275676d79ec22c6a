//! # astra-physics
//!
//! The Panda, its hand and tabletop objects simulated in rapier3d: where planned motions meet
//! contact: the world built from a [`RobotModel`](astra_robots::RobotModel) and a
//! [`Scene`](astra_control::Scene), the arm as a
//! reduced-coordinate multibody on a fixed base with the URDF inertials and collision shapes,
//! joint PD motors bounded by the effort limits with gravity compensation, fixed-step,
//! deterministic stepping with divergence detection, and joint-state / object-pose sensing.
//!
//! # Conventions
//!
//! Z up (rapier's default gravity is −Y; it is set to `(0, 0, −9.81)`), SI units, the robot's
//! base frame is the world frame. The simulation runs in f32 (rapier3d's default build); the
//! interface is f64 like the rest of the workspace.
//!
//! # Joint control
//!
//! Every movable joint has a force-based motor: `τ = k (q* − q) + d (q̇* − q̇)`, clamped to the
//! joint's effort limit. With gravity compensation the commanded position is shifted by
//! `τ_g(q)/k`, where `τ_g` is the torque that holds the arm against gravity, and with the
//! inertial feed-forward by the reference motion's `M(q) q̈* + C(q, q̇*) q̇*` as well (both from
//! the model's inertials each step, [`astra_robots::inverse_dynamics`] at the measured
//! positions), so the motor adds exactly that torque while it is not saturated and tracking
//! does not sag.
//!
//! # Modules
//!
//! [`Sim`] (module `sim`: the world, its parts and the fixed step) is built by `build` (the
//! multibody and its colliders from the model, then the scene), and is made of the `arm` (the
//! joints' motors, the feed-forward and joint sensing), the `gripper` (the Franka Hand's move
//! and grasp, its status, the fingers' stiffer contacts) and the `objects` (their bodies,
//! contacts, poses and the ones that fell out of the world); `disturb` pushes and moves
//! things, [`camera`] renders. [`SimOptions`] and [`default_gains`] are in `options`,
//! [`SimError`] in `error`.

mod arm;
mod build;
pub mod camera;
mod convert;
mod disturb;
mod error;
mod gripper;
mod objects;
mod options;
mod sim;

pub use camera::{Camera, Frame, ImageError, save_gif};
pub use error::SimError;
pub use gripper::GripperStatus;
pub use options::{SimOptions, default_gains};
pub use sim::Sim;
