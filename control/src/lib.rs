//! # astra-control
//!
//! The optimisation layer of Astra-MPC: it turns a goal, from any source (a learned policy, a
//! script, a user), into a smooth motion that is within every limit and collision-free, fast
//! enough to re-plan every control tick.
//!
//! - [`scene`]: scenes read from TOML ([`Scene`]).
//! - [`collision`]: a [`CollisionChecker`] over a robot and a scene: in-collision tests (~1 µs),
//!   signed distances with witness points and normals, attached objects, continuous checks of
//!   joint-space motions with a documented resolution guarantee.
//! - [`ik`]: pose IK ([`PoseIk`]): Levenberg–Marquardt with exact box-QP steps at the joint
//!   limits and seeded restarts; typed failures.
//! - [`diffik`]: differential IK as one clarabel QP per step (frame and posture tasks; position,
//!   velocity, acceleration limits; velocity-damper collision avoidance).
//! - [`trajectory`]: jerk-limited motions from ruckig held as exact constant-jerk pieces
//!   ([`trajectory::JointTrajectory`]), straight-line profiles, via-point paths, analytic limit
//!   checks.
//! - [`planner`]: plans to configurations and poses (direct, RRT-Connect with shortcutting,
//!   Cartesian tool-axis lines), every plan validated.
//! - [`controller`]: the 1 kHz tracking controller: re-plans from the measured state every
//!   tick, checks every command, stops safely.
//!
//! **Joint states.** Four types hold positions, velocities and accelerations of every joint
//! (full configuration length), each for a job the others cannot do without extra fields:
//! [`trajectory::JointState`] is a state and nothing else (a motion's start and goal, the
//! measured state the controller re-plans from); [`trajectory::TrajectoryPoint`] is a point of
//! a trajectory evaluated at a time, so it has `t` and the jerk, and it is a buffer that
//! `JointTrajectory::sample_into` fills without allocating; [`controller::Command`] is what the
//! controller sends for the next tick, so it carries the controller's status with it, also a
//! reused buffer; [`sampled::Sample`] is a trajectory file's record (serde, no jerk: files do
//! not carry it). The simulator's drive takes plain slices (`Sim::command_with_acceleration`),
//! so it needs none of them.
//!
//! Planning to a learned goal pose and tracking it:
//!
//! ```
//! use astra_control::controller::{Command, Controller, ControllerOptions};
//! use astra_control::planner::{PlanOptions, Planner};
//! use astra_control::trajectory::JointState;
//! use astra_control::Scene;
//! use nalgebra::{IsometryMatrix3, Rotation3, Translation3, Vector3};
//!
//! let panda = astra_robots::panda();
//! let scene = Scene::from_toml_str(r#"
//!     [[obstacle]]
//!     name = "table"
//!     shape = "box"
//!     size = [1.4, 1.8, 0.04]
//!     position = [0.35, 0.0, -0.02]
//! "#, "<example>", None)?;
//! // A grasp pose, e.g. from the policy: 20 cm above the table, the tool pointing down.
//! let goal = IsometryMatrix3::from_parts(
//!     Translation3::new(0.45, -0.1, 0.2),
//!     Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
//! );
//! let mut planner = Planner::new(&panda, &scene, PlanOptions::default())?;
//! let start = JointState::at_rest(panda.configuration("ready").unwrap());
//! let plan = planner.plan_to_pose(&start, &goal)?;
//! // Then 10 cm down along the tool axis for the grasp.
//! let goal_q = plan.path.last().unwrap().clone();
//! let approach = planner.cartesian(&goal_q, 0.1)?;
//! assert!(approach.trajectory.duration() > 0.0);
//!
//! // Execute with the tracking controller (here on a perfect robot).
//! let mut ctl = Controller::new(&panda, &scene, ControllerOptions::default())?;
//! ctl.set_goal(&goal_q)?;
//! let mut state = start.clone();
//! let mut cmd = Command::new(panda.nq());
//! for _ in 0..3000 {
//!     ctl.tick(&state, &mut cmd)?;
//!     state = JointState { q: cmd.q.clone(), qd: cmd.qd.clone(), qdd: cmd.qdd.clone() };
//! }
//! assert!((state.q[0] - goal_q[0]).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod collision;
pub mod controller;
pub mod dense;
pub mod diffik;
pub mod ik;
mod narrow;
pub mod planner;
pub mod pose;
pub mod sampled;
pub mod scene;
pub mod trajectory;

pub use collision::{Body, CollisionChecker, CollisionData, CollisionError, Proximity};
pub use ik::{IkError, IkOptions, IkSolution, PoseIk, pose_error};
pub use scene::{PALETTE, Scene, SceneBody, SceneError, palette_color};
