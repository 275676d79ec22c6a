//! # astra-control
//!
//! The optimisation layer of Astra-MPC. So far: scenes read from TOML ([`Scene`]) and a
//! collision checker ([`CollisionChecker`]) over a robot model and a scene: in-collision tests,
//! signed distances with witness points and normals for QP constraints, attached objects and
//! continuous checks of joint-space motions with a documented resolution guarantee.

pub mod collision;
pub mod controller;
pub mod dense;
pub mod diffik;
pub mod ik;
mod narrow;
pub mod planner;
pub mod scene;
pub mod trajectory;

pub use collision::{Body, CollisionChecker, CollisionData, CollisionError, Proximity};
pub use ik::{IkError, IkOptions, IkSolution, PoseIk, pose_error};
pub use scene::{PALETTE, Scene, SceneBody, SceneError, palette_color};
