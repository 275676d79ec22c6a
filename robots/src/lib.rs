//! # astra-robots
//!
//! Robot descriptions for Astra-MPC: load any fixed-base URDF (plus an optional TOML sidecar
//! with acceleration and jerk limits, named configurations, the TCP and the allowed-collision
//! pairs) into an immutable [`RobotModel`], and compute forward kinematics and geometric
//! Jacobians of any frame through a preallocated [`KinematicsData`] workspace, and the
//! rigid-body dynamics (inverse dynamics, gravity torques, the mass matrix, the energies;
//! [`dynamics`]) through a [`DynamicsData`].
//!
//! Conventions: SI units; frames are named as in the URDF; `X_AB` is the pose of frame B in
//! frame A, and poses returned here are `X_WF` with W the root link. Kinematics is f64
//! (nalgebra); collision shapes are also given as parry3d (f32) shapes.
//!
//! ```
//! use astra_robots::{frame_jacobian, JacobianFrame, KinematicsData};
//! use nalgebra::Matrix6xX;
//!
//! let panda = astra_robots::panda();
//! let mut data = KinematicsData::new(&panda);
//! let mut jacobian = Matrix6xX::zeros(panda.nq());
//! let q = panda.parse_configuration("ready")?;
//! let tcp = panda.link_id("panda_hand_tcp")?;
//! let x_wt = frame_jacobian(&panda, &mut data, &q, tcp, JacobianFrame::WorldAligned, &mut jacobian)?;
//! println!("TCP at {:?}", x_wt.translation.vector);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod dynamics;
pub mod error;
pub mod geometry;
pub mod kinematics;
pub mod model;
mod panda;
mod sidecar;
pub mod urdf;

pub use dynamics::{
    DynamicsData, GRAVITY, gravity_torques, inverse_dynamics, kinetic_energy, mass_matrix,
    potential_energy,
};
pub use error::{DynamicsError, KinematicsError, Location, LookupError, RobotError};
pub use geometry::Geometry;
pub use kinematics::{
    JacobianFrame, KinematicsData, forward_kinematics, frame_jacobian, frame_pose,
};
pub use model::{
    Chain, CollisionShape, Inertial, Joint, JointId, JointKind, JointLimits, Link, LinkId, Mimic,
    RobotModel, VisualShape,
};
pub use panda::{PANDA_SIDECAR, PANDA_URDF, panda, panda_meshes};
pub use urdf::{LoadOptions, SidecarSource};
